//! Angle units of the reference files and encoders from their value ranges, and what q-from-truth needs.
//!
//! Rule: a revolute joint's angle read as radians (a `.mot`/`.sto` with `inDegrees=no`, a CSV, an encoder
//! column) beyond ±(2π + 0.5) is degrees. The other mistake, radians labelled `inDegrees=yes`, leaves values
//! inside ±2π that are plausible in degrees too: the gyroscopes decide it (`pose::gyro_ratio_verdict`);
//! without them a file whose every revolute angle stays inside ±2π° is a warning.

use kinefuse_batch::inputs::TruthFile;
use kinefuse_batch::reference::Reference;
use kinefuse_config::{Built, Config};
use kinefuse_io::Table;
use kinefuse_model::JointModel;

use crate::report::{Finding, Report, Severity, display_path};

/// Largest |angle| in radians not taken for degrees.
const MAX_RAD: f64 = 2.0 * std::f64::consts::PI + 0.5;

fn revolute(built: &Built, k: usize) -> bool {
    matches!(built.setup.model.joints.get(k + 1), Some(JointModel::Revolute { .. }))
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().filter(|x| x.is_finite()).fold(0.0, |m, x| m.max(x.abs()))
}

/// `(file index, column, max |value|)` of each revolute joint's reference angle column.
fn angle_columns(cfg: &Config, built: &Built, files: &[TruthFile]) -> Vec<(usize, String, f64)> {
    let mut out = Vec::new();
    for (k, joint) in built.joint_names.iter().enumerate() {
        if !revolute(built, k) {
            continue;
        }
        let col = cfg.truth.q_columns.get(joint).cloned().unwrap_or_else(|| joint.clone());
        if let Some((i, v)) = files.iter().enumerate().find_map(|(i, f)| f.table.column(&col).map(|v| (i, v))) {
            out.push((i, col, max_abs(v)));
        }
    }
    out
}

/// What the range checks found.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct RangeFacts {
    /// A file labelled in degrees holds only values inside ±2π (radians labelled degrees, or a small motion).
    pub small_in_degrees: bool,
    /// A file read as radians holds degrees (already reported).
    pub degrees_as_radians: bool,
}

/// Range checks of the reference files.
pub(crate) fn check_reference(report: &mut Report, cfg: &Config, built: &Built, files: &[TruthFile]) -> RangeFacts {
    let cols = angle_columns(cfg, built, files);
    let mut facts = RangeFacts::default();
    for (i, f) in files.iter().enumerate() {
        let mine: Vec<&(usize, String, f64)> = cols.iter().filter(|c| c.0 == i).collect();
        if mine.is_empty() {
            continue;
        }
        let label = if f.in_degrees {
            "inDegrees=yes"
        } else if is_storage(&f.table) {
            "inDegrees=no"
        } else {
            "a CSV (SI units: radians)"
        };
        let place = display_path(&f.table.source);
        if !f.in_degrees {
            let big: Vec<String> =
                mine.iter().filter(|c| c.2 > MAX_RAD).map(|c| format!("{} up to {:.1}", c.1, c.2)).collect();
            if !big.is_empty() {
                facts.degrees_as_radians = true;
                report.push(
                    Finding::new(Severity::Error, "reference-units", place, format!("{label}, but revolute joint angles exceed ±2π rad ({}): they are degrees", big.join(", ")))
                        .symptom("the reference angles are read 57.3× too large: the RMSDs are meaningless, and with q-from-truth the filter starts from a wildly wrong pose and may diverge")
                        .fix("set `inDegrees=yes` in the header (OpenSim .mot/.sto), or convert the angles to radians (CSV)"),
                );
            }
        } else if mine.iter().all(|c| c.2 <= MAX_RAD) {
            facts.small_in_degrees = true;
        }
    }
    facts
}

/// The warning for a degrees-labelled reference whose angles all stay inside ±2π when nothing else decides.
pub(crate) fn small_degrees_warning(report: &mut Report, files: &[TruthFile]) {
    for f in files.iter().filter(|f| f.in_degrees) {
        report.push(
            Finding::new(Severity::Warning, "reference-units", display_path(&f.table.source), "inDegrees=yes, but every revolute joint angle stays within ±6.8°: radians labelled as degrees? (no gyroscope comparison could decide)")
                .symptom("if they are radians, the reference is read 57.3× too small: meaningless RMSDs, and q-from-truth starts near the zero pose")
                .fix("if the values are radians, set `inDegrees=no`"),
        );
    }
}

fn is_storage(t: &Table) -> bool {
    t.source.extension().is_some_and(|e| e.eq_ignore_ascii_case("mot") || e.eq_ignore_ascii_case("sto"))
}

/// Encoder columns of revolute joints must be radians.
pub(crate) fn check_encoders(report: &mut Report, cfg: &Config, built: &Built, table: &Table) {
    let mut big = Vec::new();
    for e in &cfg.encoders {
        let Some(k) = built.joint_names.iter().position(|j| *j == e.joint) else { continue };
        let Some(v) = table.column(&e.column) else { continue };
        let m = max_abs(v);
        if revolute(built, k) && m > MAX_RAD {
            big.push(format!("{} ({}) up to {m:.1}", e.column, e.joint));
        }
    }
    if big.is_empty() {
        return;
    }
    report.push(
        Finding::new(Severity::Error, "encoder-units", display_path(&table.source), format!("encoders of revolute joints beyond ±2π rad: {}: degrees, not radians", big.join(", ")))
            .symptom("each encoder row pulls its joint towards 57.3× its angle against the IMUs: the angles and torques go wild and the prediction can become non-finite, which stops `kinefuse estimate`")
            .fix("convert the encoder columns to radians (× π/180)"),
    );
}

/// `q-from-truth` needs a reference angle for every joint, covering the first epoch.
pub(crate) fn check_q_from_truth(
    report: &mut Report,
    cfg: &Config,
    built: &Built,
    reference: &Reference,
    first_epoch_s: Option<f64>,
) {
    if !cfg.initial.q_from_truth {
        return;
    }
    let place = format!("{}, [initial] q-from-truth", display_path(&cfg.source));
    let missing: Vec<&str> =
        built.joint_names.iter().zip(&reference.q).filter(|(_, s)| s.is_none()).map(|(j, _)| j.as_str()).collect();
    if !missing.is_empty() {
        report.push(
            Finding::new(
                Severity::Error,
                "no-reference",
                place,
                format!(
                    "no reference angle for joint{} {} (columns: [truth] q-columns or the joint's name)",
                    if missing.len() == 1 { "" } else { "s" },
                    missing.join(", ")
                ),
            )
            .symptom("no estimates: `kinefuse estimate` stops (\"no reference angle for joint …\")")
            .fix("give the reference file (--truth / [data] truth) or map its columns with [truth] q-columns"),
        );
        return;
    }
    let (Some(t1), Some(s)) = (first_epoch_s, reference.q.iter().flatten().next()) else { return };
    let (a, b) = (s.t_s.first().copied().unwrap_or(f64::NAN), s.t_s.last().copied().unwrap_or(f64::NAN));
    let h = crate::series::median_period(&s.t_s).unwrap_or(0.0).max(cfg.filter.dt_s);
    // q0 is the reference at t0 = first epoch − dt-s (clamped to its range).
    let t0 = t1 - cfg.filter.dt_s;
    if !(t0 >= a - 2.0 * h && t0 <= b) {
        report.push(
            Finding::new(Severity::Warning, "reference-clock", place, format!("the first epoch (t = {t0:.3} s) is outside the reference's time range {a:.3}–{b:.3} s ({})", s.source))
                .symptom("q0 is the reference's first (or last) sample, not the pose at the first epoch: the filter starts from a wrong pose")
                .fix("check that the reference belongs to this recording and shares its clock ([truth] clock, time-offset-s)"),
        );
    }
}

/// A reference file none of whose columns maps to a joint is silently unused by `kinefuse estimate`.
pub(crate) fn check_used(report: &mut Report, reference: &Reference, files: &[TruthFile]) {
    for f in files {
        let prefix = format!("{}:", f.table.source.display());
        let used = reference.q.iter().chain(&reference.tau).flatten().any(|s| s.source.starts_with(&prefix));
        if !used {
            let why = if f.table.time().is_err() {
                "it has no time column (time_s, time or t)"
            } else {
                "none of its columns is a joint's angle or torque"
            };
            report.push(
                Finding::new(Severity::Warning, "reference-unused", display_path(&f.table.source), format!("the reference file is not used: {why} (its columns: {})", f.table.names.join(", ")))
                    .symptom("no RMSD against it (and no q0 from it with q-from-truth)")
                    .fix("name the columns like the model's joints (torques `<joint>_moment`), or map them with [truth] q-columns / tau-columns"),
            );
        }
    }
}
