//! Reference (ground-truth) series per joint and RMSD of the estimates against them.

use kinefuse_config::{Built, Config, TruthClock};
use kinefuse_model::JointModel;

use crate::BatchError;
use crate::inputs::TruthFile;

/// One reference signal, linearly interpolated.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Sample times, s (increasing).
    pub t_s: Vec<f64>,
    /// Values (SI).
    pub v: Vec<f64>,
    /// `file:column`.
    pub source: String,
}

impl Series {
    /// Linear interpolation at `t`; NaN outside the samples or next to a missing one.
    #[must_use]
    pub fn at(&self, t: f64) -> f64 {
        let n = self.t_s.len();
        if n == 0 || t < self.t_s[0] || t > self.t_s[n - 1] {
            return f64::NAN;
        }
        let i = self.t_s.partition_point(|&x| x <= t);
        if i == 0 {
            return self.v[0];
        }
        if i >= n {
            return self.v[n - 1];
        }
        let (t0, t1) = (self.t_s[i - 1], self.t_s[i]);
        let w = (t - t0) / (t1 - t0);
        self.v[i - 1] * (1.0 - w) + self.v[i] * w
    }

    /// Value at `t`, clamped to the first/last sample outside the range.
    #[must_use]
    pub fn at_clamped(&self, t: f64) -> f64 {
        match (self.t_s.first(), self.t_s.last()) {
            (Some(&a), _) if t < a => self.v[0],
            (_, Some(&b)) if t > b => self.v[self.v.len() - 1],
            _ => self.at(t),
        }
    }
}

/// Reference angle and torque per joint (state order); `None` where no file has the column.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Reference {
    /// Joint angles, rad (or m).
    pub q: Vec<Option<Series>>,
    /// Joint torques in the model's sign, N m.
    pub tau: Vec<Option<Series>>,
    /// Per joint: revolute (angle RMSD reported in degrees) or not (metres).
    pub revolute: Vec<bool>,
}

impl Reference {
    /// Whether any reference exists.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.q.iter().chain(&self.tau).all(Option::is_none)
    }
}

/// The first file with `column`: its index, times on the IMU clock (`+ offset_s`) and values.
fn find(files: &[TruthFile], column: &str, offset_s: f64) -> Option<(usize, Vec<f64>, Vec<f64>)> {
    files.iter().enumerate().find_map(|(i, f)| {
        let t = f.table.time().ok()?;
        let v = f.table.column(column)?;
        Some((i, t.iter().map(|t| t + offset_s).collect(), v.to_vec()))
    })
}

/// Maps the truth files onto the state with the config's `[truth]` rules.
pub fn build(cfg: &Config, built: &Built, files: &[TruthFile]) -> Result<Reference, BatchError> {
    let model = &built.setup.model;
    // The stream offsets were checked when the config was built; the reference's own one is checked here.
    let own = cfg.truth.time_offset_s;
    if !own.is_finite() || own.abs() > 1.0 {
        return Err(BatchError::Data(format!(
            "{}: [truth] time-offset-s = {own}: must be finite and at most 1 s in magnitude (seconds, not ms)",
            cfg.source.display()
        )));
    }
    let off = match cfg.truth.clock {
        _ if own != 0.0 && cfg.truth.clock != TruthClock::Imu => {
            return Err(BatchError::Data(format!(
                "{}: [truth] sets both clock and time-offset-s; keep one of them",
                cfg.source.display()
            )));
        }
        TruthClock::Imu => own,
        TruthClock::Markers => built.marker_time_offset_s,
        TruthClock::Joints => built.joint_time_offset_s,
    };
    let mut r = Reference::default();
    for (k, joint) in built.joint_names.iter().enumerate() {
        let jid = k + 1;
        let rotational = matches!(model.joints.get(jid), Some(JointModel::Revolute { .. }));
        r.revolute.push(rotational);
        let explicit = cfg.truth.q_columns.get(joint);
        let col = explicit.cloned().unwrap_or_else(|| joint.clone());
        r.q.push(match find(files, &col, off) {
            Some((i, t, mut v)) => {
                if files[i].in_degrees && rotational {
                    v.iter_mut().for_each(|x| *x = x.to_radians());
                }
                Some(Series { t_s: t, v, source: format!("{}:{col}", files[i].table.source.display()) })
            }
            None if explicit.is_some() && !files.is_empty() => {
                return Err(BatchError::Data(format!(
                    "{}: [truth] q-columns.{joint} = '{col}' is in none of the reference files",
                    cfg.source.display()
                )));
            }
            None => None,
        });
        let explicit = cfg.truth.tau_columns.get(joint);
        let candidates: Vec<String> = match explicit {
            Some(c) => vec![c.clone()],
            None => vec![format!("{joint}_moment"), format!("{joint}_force")],
        };
        let found = candidates.iter().find_map(|c| find(files, c, off).map(|f| (c.clone(), f)));
        r.tau.push(match found {
            Some((col, (i, t, mut v))) => {
                v.iter_mut().for_each(|x| *x *= cfg.truth.tau_sign);
                Some(Series { t_s: t, v, source: format!("{}:{col}", files[i].table.source.display()) })
            }
            None if explicit.is_some() && !files.is_empty() => {
                return Err(BatchError::Data(format!(
                    "{}: [truth] tau-columns.{joint} = '{}' is in none of the reference files",
                    cfg.source.display(),
                    candidates[0]
                )));
            }
            None => None,
        });
    }
    Ok(r)
}

/// Root-mean-square differences per joint.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Rmsd {
    /// Joint angle RMSD, degrees (revolute joints; metres for prismatic) — `None` without a reference.
    pub q_deg: Vec<Option<f64>>,
    /// Joint angle RMSD after removing the mean error (its standard deviation), as `q_deg`.
    pub q_offset_removed_deg: Vec<Option<f64>>,
    /// Joint torque RMSD, N m.
    pub tau_nm: Vec<Option<f64>>,
    /// Samples compared per joint (angles).
    pub q_samples: Vec<usize>,
    /// Samples compared per joint (torques).
    pub tau_samples: Vec<usize>,
}

/// RMSD of estimates `x[k] = (q, q̇, τ)` at `t_s[k]` against `reference` (NaN references skipped).
#[must_use]
pub fn rmsd(reference: &Reference, t_s: &[f64], x: &[Vec<f64>]) -> Rmsd {
    let n = reference.q.len();
    // (RMSD, RMSD after removing the mean error, samples).
    let one = |s: &Option<Series>, idx: usize, scale: f64| -> (Option<f64>, Option<f64>, usize) {
        let Some(s) = s else { return (None, None, 0) };
        let (mut sum, mut sum2, mut count) = (0.0, 0.0, 0usize);
        for (t, xk) in t_s.iter().zip(x) {
            let r = s.at(*t);
            if r.is_finite() && xk[idx].is_finite() {
                let e = (xk[idx] - r) * scale;
                sum += e;
                sum2 += e.powi(2);
                count += 1;
            }
        }
        if count == 0 {
            return (None, None, 0);
        }
        let (mean, mean2) = (sum / count as f64, sum2 / count as f64);
        (Some(mean2.sqrt()), Some((mean2 - mean * mean).max(0.0).sqrt()), count)
    };
    let mut out = Rmsd::default();
    for j in 0..n {
        let scale = if reference.revolute.get(j).copied().unwrap_or(true) { 180.0 / std::f64::consts::PI } else { 1.0 };
        let (q, q_centred, qn) = one(&reference.q[j], j, scale);
        let (tau, _, tn) = one(&reference.tau[j], 2 * n + j, 1.0);
        out.q_deg.push(q);
        out.q_offset_removed_deg.push(q_centred);
        out.q_samples.push(qn);
        out.tau_nm.push(tau);
        out.tau_samples.push(tn);
    }
    out
}

/// The reference of a run from its config's `[truth]` rules (columns, sign, clock) and `files` (the
/// config's `[data] truth` when empty), without reading the run's other inputs: what `kinefuse report`
/// draws for a run folder. Returns the reference and the joint names in state order.
pub fn reference_from_files(
    config_path: &std::path::Path,
    files: &[std::path::PathBuf],
) -> Result<(Reference, Vec<String>), BatchError> {
    let cfg = kinefuse_config::load(config_path)?;
    let built = kinefuse_config::build(&cfg, None)?;
    let paths: Vec<std::path::PathBuf> =
        if files.is_empty() { cfg.data.truth.iter().map(|p| cfg.resolve(p)).collect() } else { files.to_vec() };
    let truth = paths.iter().map(|p| crate::inputs::read_truth(p)).collect::<Result<Vec<_>, _>>()?;
    let reference = build(&cfg, &built, &truth)?;
    Ok((reference, built.joint_names))
}
