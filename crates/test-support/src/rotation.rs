//! Rotations written out by the textbook formula, to check the code under test against.

/// The rotation matrix of a unit quaternion `(x, y, z, w)`, row-major.
pub fn quaternion_matrix(x: f64, y: f64, z: f64, w: f64) -> [f64; 9] {
    [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - z * w),
        2.0 * (x * z + y * w),
        2.0 * (x * y + z * w),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - x * w),
        2.0 * (x * z - y * w),
        2.0 * (y * z + x * w),
        1.0 - 2.0 * (x * x + y * y),
    ]
}
