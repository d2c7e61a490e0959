//! Joint torque inputs `τ(t)`.

use crate::config::state_vec;
use crate::error::SimError;

/// Generalized forces applied at the joints as a function of time (N m for revolute joints, N for
/// prismatic ones), one value per velocity variable in model order.
#[derive(Clone, Debug, PartialEq, Default)]
pub enum TorqueProfile {
    /// `τ = 0`.
    #[default]
    Zero,
    /// `τ_i = c_i`.
    Constant(Vec<f64>),
    /// `τ_i = A_i sin(ω_i t + φ_i)`.
    Sines {
        /// `A_i`, N m.
        amplitude: Vec<f64>,
        /// `ω_i`, rad/s.
        omega_radps: Vec<f64>,
        /// `φ_i`, rad.
        phase_rad: Vec<f64>,
    },
    /// Piecewise-linear interpolation of samples `tau[k]` (one vector over the joints) at strictly
    /// increasing `time_s[k]`; held constant before the first and after the last sample.
    Samples {
        /// Sample times, s, strictly increasing.
        time_s: Vec<f64>,
        /// `tau[k][i]` = torque of joint `i` at `time_s[k]`.
        tau: Vec<Vec<f64>>,
    },
}

impl TorqueProfile {
    /// Checks lengths (one value per joint; `names` are the joint names used in messages) and that every
    /// number is finite and sample times increase.
    pub fn validate(&self, names: &[String]) -> Result<(), SimError> {
        let nv = names.len();
        match self {
            TorqueProfile::Zero => Ok(()),
            TorqueProfile::Constant(c) => state_vec("torque Constant", c, nv, names),
            TorqueProfile::Sines { amplitude, omega_radps, phase_rad } => {
                state_vec("torque Sines.amplitude", amplitude, nv, names)?;
                state_vec("torque Sines.omega_radps", omega_radps, nv, names)?;
                state_vec("torque Sines.phase_rad", phase_rad, nv, names)
            }
            TorqueProfile::Samples { time_s, tau } => {
                if time_s.is_empty() {
                    return Err(SimError::Invalid {
                        what: "torque Samples.time_s".into(),
                        message: "needs at least one sample".into(),
                    });
                }
                if tau.len() != time_s.len() {
                    return Err(SimError::Length {
                        what: "torque Samples.tau".into(),
                        expected: time_s.len(),
                        found: tau.len(),
                        detail: "one torque vector per entry of time_s".into(),
                    });
                }
                state_vec("torque Samples.time_s", time_s, time_s.len(), &[])?; // finite, so `<=` below is total
                if let Some(k) = time_s.windows(2).position(|w| w[1] <= w[0]) {
                    return Err(SimError::Invalid {
                        what: format!("torque Samples.time_s[{}]", k + 1),
                        message: format!("must be strictly increasing, got {} after {}", time_s[k + 1], time_s[k]),
                    });
                }
                for (k, row) in tau.iter().enumerate() {
                    state_vec(&format!("torque Samples.tau[{k}]"), row, nv, names)?;
                }
                Ok(())
            }
        }
    }

    /// Writes `τ(t)` into `out` (length nv). Assumes [`TorqueProfile::validate`] passed for `out.len()`
    /// joints; missing entries count as zero.
    pub fn eval_into(&self, t: f64, out: &mut [f64]) {
        match self {
            TorqueProfile::Zero => out.fill(0.0),
            TorqueProfile::Constant(c) => {
                for (i, o) in out.iter_mut().enumerate() {
                    *o = c.get(i).copied().unwrap_or(0.0);
                }
            }
            TorqueProfile::Sines { amplitude, omega_radps, phase_rad } => {
                for (i, o) in out.iter_mut().enumerate() {
                    let (a, w, p) = (
                        amplitude.get(i).copied().unwrap_or(0.0),
                        omega_radps.get(i).copied().unwrap_or(0.0),
                        phase_rad.get(i).copied().unwrap_or(0.0),
                    );
                    *o = a * (w * t + p).sin();
                }
            }
            TorqueProfile::Samples { time_s, tau } => {
                // First index with time_s[j] > t.
                let j = time_s.partition_point(|&s| s <= t);
                let get = |k: usize, i: usize| tau.get(k).and_then(|r| r.get(i)).copied().unwrap_or(0.0);
                if j == 0 || j >= time_s.len() {
                    let k = if j == 0 { 0 } else { time_s.len() - 1 };
                    for (i, o) in out.iter_mut().enumerate() {
                        *o = get(k, i);
                    }
                } else {
                    let (t0, t1) = (time_s[j - 1], time_s[j]);
                    let w = (t - t0) / (t1 - t0);
                    for (i, o) in out.iter_mut().enumerate() {
                        let (a, b) = (get(j - 1, i), get(j, i));
                        *o = a + w * (b - a);
                    }
                }
            }
        }
    }

    /// `τ(t)` for `nv` joints (see [`TorqueProfile::eval_into`]).
    #[must_use]
    pub fn eval(&self, t: f64, nv: usize) -> Vec<f64> {
        let mut out = vec![0.0; nv];
        self.eval_into(t, &mut out);
        out
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn samples_interpolate_and_hold() {
        let p = TorqueProfile::Samples { time_s: vec![0.0, 1.0, 3.0], tau: vec![vec![0.0], vec![2.0], vec![-2.0]] };
        assert_eq!(p.eval(-1.0, 1), [0.0]);
        assert_eq!(p.eval(0.5, 1), [1.0]);
        assert_eq!(p.eval(1.0, 1), [2.0]);
        assert_eq!(p.eval(2.0, 1), [0.0]);
        assert_eq!(p.eval(5.0, 1), [-2.0]);
        let names = vec!["j".to_string()];
        p.validate(&names).unwrap();
        let bad = TorqueProfile::Samples { time_s: vec![0.0, 0.0], tau: vec![vec![0.0], vec![1.0]] };
        assert!(bad.validate(&names).unwrap_err().to_string().contains("time_s[1]"));
        let bad = TorqueProfile::Constant(vec![1.0, 2.0]);
        let e = bad.validate(&names).unwrap_err().to_string();
        assert!(e.contains("torque Constant") && e.contains("expected 1") && e.contains("got 2"), "{e}");
    }

    #[test]
    fn sines() {
        let p =
            TorqueProfile::Sines { amplitude: vec![1.5, 0.8], omega_radps: vec![2.0, 3.1], phase_rad: vec![0.0, 0.5] };
        let t = p.eval(0.25, 2);
        assert_eq!(t, [1.5 * (0.5_f64).sin(), 0.8 * (3.1_f64 * 0.25 + 0.5).sin()]);
    }
}
