//! Estimator integrity: innovation gating of measurement blocks and divergence checks with recovery.
//!
//! * **Gating.** At the first Gauss–Newton iteration every gated block `b` (a marker, an IMU channel, an
//!   encoder …) is tested on its own: `d² = ν_bᵀ S_bb⁻¹ ν_b` with the prior innovation `ν = y − h(x̌)` and its
//!   block of `S = H P̌ Hᵀ + R`. A block with `d²` above the χ² quantile of its dimension at the configured
//!   probability is left out of the step (a swapped or ghost marker, a corrupted IMU sample), the step is
//!   flagged [`crate::StepStatus::GATED`] and [`crate::StepReport::rejected`] counts the blocks.
//! * **Covariance.** A posterior covariance with a non-positive or non-finite diagonal is replaced by the
//!   prediction's ([`crate::StepStatus::COVARIANCE_REPAIRED`]).
//! * **Joint limits.** An angle outside the model's finite limits is clamped and its variance inflated by
//!   the square of the violation ([`crate::StepStatus::LIMIT_CLAMPED`]).
//! * **Innovation statistics.** When the mean NIS per row over a window exceeds a bound, the covariance of
//!   the joint states is reset to the initial one, keeping the state ([`crate::StepStatus::RESET`]): the
//!   filter trusts the measurements again instead of following its own prediction off.

use crate::sensor::SensorKind;

/// When a block fails the gate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GateThreshold {
    /// `d²` above the χ² quantile of the block's dimension at this probability (e.g. 0.9999).
    Probability(f64),
    /// The Mahalanobis distance `d` above this many standard deviations, whatever the dimension. For IMU
    /// blocks, whose residuals carry model error (d up to ≈ 30 on the TCMA pendulum while the model is
    /// wrong), while a corrupted sample is off by hundreds.
    Distance(f64),
}

/// Innovation gating per sensor kind (`None`: not gated).
#[derive(Clone, Debug, PartialEq)]
pub struct Gate {
    /// Markers.
    pub markers: Option<GateThreshold>,
    /// Gyroscopes and accelerometers.
    pub imus: Option<GateThreshold>,
    /// Encoders and torque sensors.
    pub joint_sensors: Option<GateThreshold>,
    /// Steps before gating starts (the filter converges first).
    pub after_steps: u64,
}

impl Gate {
    /// The threshold for blocks of this kind (virtual zero-torque rows are never gated).
    #[must_use]
    pub fn threshold_of(&self, kind: &SensorKind) -> Option<GateThreshold> {
        match kind {
            SensorKind::Marker { .. } => self.markers,
            SensorKind::Gyroscope { .. } | SensorKind::Accelerometer { .. } => self.imus,
            SensorKind::Encoder { .. } | SensorKind::TorqueSensor { .. } => self.joint_sensors,
            SensorKind::ZeroTorque { .. } => None,
        }
    }

    /// χ² thresholds `[kind][dim]` for kinds marker, imu, joint and block dimensions 0..=3 (∞: not gated).
    #[must_use]
    pub fn thresholds(&self) -> [[f64; 4]; 3] {
        let row = |t: Option<GateThreshold>| match t {
            Some(GateThreshold::Probability(p)) => {
                [f64::INFINITY, chi2_quantile(1, p), chi2_quantile(2, p), chi2_quantile(3, p)]
            }
            Some(GateThreshold::Distance(d)) => [f64::INFINITY, d * d, d * d, d * d],
            None => [f64::INFINITY; 4],
        };
        [row(self.markers), row(self.imus), row(self.joint_sensors)]
    }

    /// Index of a kind in [`Gate::thresholds`], `None` for ungated kinds.
    #[must_use]
    pub fn kind_index(kind: &SensorKind) -> Option<usize> {
        match kind {
            SensorKind::Marker { .. } => Some(0),
            SensorKind::Gyroscope { .. } | SensorKind::Accelerometer { .. } => Some(1),
            SensorKind::Encoder { .. } | SensorKind::TorqueSensor { .. } => Some(2),
            SensorKind::ZeroTorque { .. } => None,
        }
    }
}

/// Reset of the joint-state covariance on persistently large innovations.
#[derive(Clone, Debug, PartialEq)]
pub struct NisReset {
    /// Window of steps over which the NIS per row is averaged.
    pub window_steps: usize,
    /// Reset when the window's mean NIS per row exceeds this (≈ 1 for a consistent filter).
    pub max_mean_nis_per_row: f64,
}

/// Integrity options (all off by default).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Integrity {
    /// Innovation gating.
    pub gate: Option<Gate>,
    /// Clamp joint angles to the model's finite limits.
    pub clamp_to_limits: bool,
    /// Covariance reset on large innovations.
    pub nis_reset: Option<NisReset>,
}

/// Regularised lower incomplete gamma `P(a, x)` (series below `a + 1`, continued fraction above).
fn gamma_p(a: f64, x: f64, ln_gamma_a: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let front = (a * x.ln() - x - ln_gamma_a).exp();
    if x < a + 1.0 {
        let (mut term, mut sum, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..500 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-15 {
                break;
            }
        }
        (sum * front).min(1.0)
    } else {
        // Lentz's continued fraction for Q(a, x).
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..500 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-15 {
                break;
            }
        }
        (1.0 - front * h).max(0.0)
    }
}

/// `ln Γ(k/2)` for a positive integer `k`, exactly by the recursion from Γ(1/2) = √π and Γ(1) = 1.
fn ln_gamma_half(k: usize) -> f64 {
    let (mut v, mut a) = if k % 2 == 1 { (0.5 * std::f64::consts::PI.ln(), 0.5) } else { (0.0, 1.0) };
    while a + 1e-9 < k as f64 / 2.0 {
        v += a.ln();
        a += 1.0;
    }
    v
}

/// The χ² CDF with `dof` degrees of freedom at `x`.
#[must_use]
pub fn chi2_cdf(dof: usize, x: f64) -> f64 {
    let a = dof as f64 / 2.0;
    gamma_p(a, x / 2.0, ln_gamma_half(dof))
}

/// The `p` quantile of the χ² distribution with `dof` degrees of freedom (bisection on the CDF).
#[must_use]
pub fn chi2_quantile(dof: usize, p: f64) -> f64 {
    let dof = dof.max(1);
    let p = p.clamp(1e-12, 1.0 - 1e-15);
    let (mut lo, mut hi) = (0.0, 10.0 + 10.0 * dof as f64);
    while chi2_cdf(dof, hi) < p {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi2_cdf(dof, mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-10 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi2_quantiles_match_tables() {
        // Standard table values.
        for (dof, p, want) in [
            (1, 0.95, 3.841_458_8),
            (1, 0.999, 10.827_566),
            (3, 0.95, 7.814_727_9),
            (3, 0.999, 16.266_236),
            (3, 0.9999, 21.107_513),
            (2, 0.99, 9.210_340_4),
            (6, 0.5, 5.348_120_6),
        ] {
            let got = chi2_quantile(dof, p);
            assert!((got - want).abs() < 1e-5 * want, "χ²({dof}) quantile {p}: {got} vs {want}");
        }
    }
}
