//! Rotation-vector helpers for the registration states (SO(3) exponential, logarithm, right Jacobian).

use kinefuse_model::{Mat3, Vec3};

/// `[v]×`, the cross-product matrix.
#[must_use]
pub fn skew(v: &Vec3) -> Mat3 {
    Mat3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The rotation `Exp(w)` of the rotation vector `w` (rad), Rodrigues' formula (series near 0).
#[must_use]
pub fn exp_so3(w: &Vec3) -> Mat3 {
    let t2 = w.norm_squared();
    let (a, b) = if t2 < 1e-8 {
        (1.0 - t2 / 6.0, 0.5 - t2 / 24.0)
    } else {
        let t = t2.sqrt();
        (t.sin() / t, (1.0 - t.cos()) / t2)
    };
    let k = skew(w);
    Mat3::identity() + k * a + k * k * b
}

/// The rotation vector `w` with `Exp(w) = r` (angle in [0, π]).
#[must_use]
pub fn log_so3(r: &Mat3) -> Vec3 {
    let c = ((r.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    let t = c.acos();
    let v = Vec3::new(r[(2, 1)] - r[(1, 2)], r[(0, 2)] - r[(2, 0)], r[(1, 0)] - r[(0, 1)]);
    if t < 1e-6 {
        return v * 0.5;
    }
    if t > std::f64::consts::PI - 1e-6 {
        // Near π: the axis from the symmetric part.
        let s = (r + Mat3::identity()) * 0.5;
        let (mut k, mut best) = (0, s[(0, 0)]);
        for i in 1..3 {
            if s[(i, i)] > best {
                best = s[(i, i)];
                k = i;
            }
        }
        let axis = s.column(k) / best.max(1e-300).sqrt();
        return axis.normalize() * t;
    }
    v * (t / (2.0 * t.sin()))
}

/// The right Jacobian of SO(3): `Exp(w + ε) ≈ Exp(w) Exp(J_r(w) ε)`.
#[must_use]
pub fn right_jacobian_so3(w: &Vec3) -> Mat3 {
    let t2 = w.norm_squared();
    let k = skew(w);
    let (a, b) = if t2 < 1e-8 {
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let t = t2.sqrt();
        ((1.0 - t.cos()) / t2, (t - t.sin()) / (t2 * t))
    };
    Mat3::identity() - k * a + k * k * b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_log_round_trip_and_right_jacobian() {
        for w in [
            Vec3::new(0.3, -0.2, 0.1),
            Vec3::new(1e-9, 2e-9, -1e-9),
            Vec3::new(0.0, 3.0, 0.1),
            Vec3::new(-1.2, 0.4, 2.0),
        ] {
            let r = exp_so3(&w);
            assert!((r.transpose() * r - Mat3::identity()).amax() < 1e-14);
            assert!((r.determinant() - 1.0).abs() < 1e-14);
            assert!((log_so3(&r) - w).amax() < 1e-9, "log(exp({w:?}))");
            // Exp(w + ε e_k) ≈ Exp(w) Exp(J_r ε e_k): compare columns by central differences of log.
            let jr = right_jacobian_so3(&w);
            let h = 1e-6;
            for k in 0..3 {
                let mut e = Vec3::zeros();
                e[k] = h;
                let d = (log_so3(&(r.transpose() * exp_so3(&(w + e)))) - log_so3(&(r.transpose() * exp_so3(&(w - e)))))
                    / (2.0 * h);
                assert!((d - jr.column(k)).amax() < 1e-7, "J_r column {k} at {w:?}");
            }
        }
        // Near π the axis is recovered up to sign.
        let w = Vec3::new(0.0, 0.0, std::f64::consts::PI - 1e-8);
        let l = log_so3(&exp_so3(&w));
        assert!((l.abs() - w.abs()).amax() < 1e-6);
    }
}
