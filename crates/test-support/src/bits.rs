//! Bitwise comparisons of floats.

/// The same bits, element by element, and the same length (a NaN equals only the same NaN).
pub fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Equal bit for bit (NaN included): [`same_bits`] of two 3-vectors.
pub fn same3(a: [f64; 3], b: [f64; 3]) -> bool {
    same_bits(&a, &b)
}

/// Equal bit for bit, or both NaN (of any payload).
pub fn same_or_nan(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}
