//! χ² bounds for the NIS consistency panels, from the estimator's χ² quantile (the one its innovation gate
//! uses), cached per degree-of-freedom count.

use std::collections::HashMap;

/// The `p` quantile of χ² with `dof` degrees of freedom.
#[must_use]
pub fn quantile(p: f64, dof: u64) -> f64 {
    kinefuse_estimator::integrity::chi2_quantile(usize::try_from(dof).unwrap_or(usize::MAX), p)
}

/// Two-sided 95 % χ² bounds per degree-of-freedom count, cached (the bounds of a NIS of `dof` rows, and
/// of a windowed NIS sum).
#[derive(Debug, Default)]
pub struct Bounds95 {
    cache: HashMap<u64, (f64, f64)>,
}

impl Bounds95 {
    /// `(χ²_dof(0.025), χ²_dof(0.975))`; NaN for `dof = 0`.
    pub fn of(&mut self, dof: u64) -> (f64, f64) {
        if dof == 0 {
            return (f64::NAN, f64::NAN);
        }
        *self.cache.entry(dof).or_insert_with(|| (quantile(0.025, dof), quantile(0.975, dof)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_match_the_tables_also_for_long_windows() {
        // Table values, and for large dof the Wilson–Hilferty approximation (relative error < 1e-5 there).
        let wh = |p_z: f64, k: f64| k * (1.0 - 2.0 / (9.0 * k) + p_z * (2.0 / (9.0 * k)).sqrt()).powi(3);
        let mut b = Bounds95::default();
        for (k, lo, hi) in [
            (1, 0.000_982_069, 5.023_886),
            (3, 0.215_795, 9.348_404),
            (100, 74.221_93, 129.561_2),
            (3600, wh(-1.959_964, 3600.0), wh(1.959_964, 3600.0)),
            (20_000, wh(-1.959_964, 20_000.0), wh(1.959_964, 20_000.0)),
        ] {
            let (l, h) = b.of(k);
            assert!((l - lo).abs() <= 1e-4 * lo.max(1e-3), "dof {k}: lower {l} vs {lo}");
            assert!((h - hi).abs() <= 1e-4 * hi, "dof {k}: upper {h} vs {hi}");
        }
        assert!(b.of(0).0.is_nan());
    }
}
