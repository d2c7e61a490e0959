//! # kinefuse-check
//!
//! `kinefuse check <config> [data…]`: validates an estimator config (or a pipeline config: its estimator
//! config and its replay files) against its model and its data before a session, and reports every
//! problem with the symptom it would produce in the estimates. The checks read the files with the
//! project's own loaders (`kinefuse-config`, `kinefuse-io`, `kinefuse-batch`), so what passes here is what
//! `kinefuse estimate` reads.
//!
//! | area | checks (finding codes) |
//! |---|---|
//! | names | IMU, marker and joint names against the model (`frame-missing`, `joint-missing`, `markers-unmatched`), IMU columns (`imu-missing`, `imu-column-missing`), markers in the TRC (`marker-missing`), encoder columns (`encoder-column-missing`) |
//! | time | order (`time-order`), gaps (`dropped-samples`), IMU rate against `dt-s` (`rate-mismatch`), the window (`window`), stream overlap (`clock-offset`), TRC header rate (`marker-rate`) |
//! | units | gyroscope °/s (`gyro-units`, `gyro-sign`), accelerometer g / mg / free acceleration (`accel-units`), accelerometer sign and axes against the model (`accel-sign`, `accel-frame`, `accel-axis`), reference angle units (`reference-units`), encoder degrees (`encoder-units`), TRC length unit (`trc-units`), markers against the model (`marker-offset`) |
//!
//! The rules and their thresholds are in each module's documentation and in `docs/troubleshooting.md`.

mod frames;
mod imu;
mod inputs;
mod markers;
mod pipeline;
mod pose;
mod report;
mod series;
mod truth;

use std::path::{Path, PathBuf};

pub use kinefuse_batch::inputs::Overrides;
pub use report::{Finding, Report, Severity, display_path};

use kinefuse_config::{Built, Config};
use kinefuse_epochs::Window;
use kinefuse_model::Model;

use inputs::{Loaded, Skip};
use series::{Rows, Stream, TimeBase, check_time};

/// The data to check instead of the files the config names.
#[derive(Clone, Debug, Default)]
pub struct DataArgs {
    /// Files sorted by kind (see [`classify`]): IMU (`.csv` with `<imu>_gx` columns, `*gyro*.sto`),
    /// markers (`.trc`, `.c3d`), encoders (a `.csv` with the config's encoder columns), references
    /// (`.mot`, other `.sto`, other `.csv`).
    pub files: Vec<PathBuf>,
    /// Files given by kind (`--imu`, `--markers`, `--encoders`, `--truth`); they win over `files`.
    pub overrides: Overrides,
}

/// Checks the config at `path` (an estimator config, or a pipeline config with an `[estimator]`).
#[must_use]
pub fn check(path: &Path, data: &DataArgs) -> Report {
    let mut report = Report::new(path);
    if pipeline::is_pipeline(path) {
        pipeline::check(&mut report, path, data);
    } else {
        check_estimator(&mut report, path, data, None);
    }
    report
}

/// Sorts `files` into the kinds of [`Overrides`] for `cfg` (first of each kind wins; references add up).
pub fn classify(report: &mut Report, cfg: &Config, files: &[PathBuf]) -> Overrides {
    let mut ov = Overrides::default();
    for f in files {
        let ext = f.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        let name = f.file_name().and_then(|n| n.to_str()).unwrap_or("").to_ascii_lowercase();
        let kind = match ext.as_str() {
            "trc" | "c3d" => "markers",
            "sto" if name.contains("gyro") => "imu",
            "sto" if name.contains("accel") => "accel",
            "mot" | "sto" => "truth",
            "csv" => csv_kind(cfg, f),
            _ => "unknown",
        };
        let slot = match kind {
            "imu" => Some(&mut ov.imu),
            "markers" => Some(&mut ov.markers),
            "encoders" | "encoders+truth" => Some(&mut ov.encoders),
            _ => None,
        };
        match slot {
            Some(s) if s.is_none() => *s = Some(f.clone()),
            Some(_) => {
                report.push(Finding::new(
                    Severity::Warning,
                    "data-args",
                    display_path(f),
                    format!("a second {kind} file: ignored (give one per kind, or use --{kind})"),
                ));
                continue;
            }
            None => {}
        }
        match kind {
            "truth" | "encoders+truth" => ov.truth.push(f.clone()),
            "accel" => {
                report.push(Finding::new(Severity::Note, "data-args", display_path(f), "an OpenSense accelerometer table: give the gyroscope table (`*gyro*.sto`); its accel sibling is found by name"));
                continue;
            }
            "unknown" => {
                report.push(Finding::new(
                    Severity::Warning,
                    "data-args",
                    display_path(f),
                    "unknown data file type (expected .csv, .sto, .mot, .trc or .c3d): ignored",
                ));
                continue;
            }
            _ => {}
        }
        report.input("data", format!("{} → {}", display_path(f), kind.replace('+', " and ")));
    }
    ov
}

/// A CSV is IMU data when it has `<imu>_gx` columns, encoders when it has the config's encoder columns
/// (and also a reference when it has reference columns), else a reference. An unreadable CSV is taken by
/// its name (`*imu*`, `*encoder*`, else a reference).
fn csv_kind(cfg: &Config, f: &Path) -> &'static str {
    let Ok(t) = kinefuse_io::read_csv_table(f) else {
        // Unreadable: the name decides, so that the read error is reported for the right kind of file.
        let name = f.file_name().and_then(|n| n.to_str()).unwrap_or("").to_ascii_lowercase();
        return if name.contains("imu") {
            "imu"
        } else if name.contains("encoder") {
            "encoders"
        } else {
            "truth"
        };
    };
    if t.names.iter().any(|n| n.ends_with("_gx")) {
        return "imu";
    }
    let sensors = cfg.encoders.iter().chain(&cfg.torque_sensors);
    let encoders = sensors.clone().count() > 0 && sensors.into_iter().any(|s| t.column(&s.column).is_some());
    let reference = cfg.truth.q_columns.values().any(|c| t.column(c).is_some());
    match (encoders, reference) {
        (true, true) => "encoders+truth",
        (true, false) => "encoders",
        _ => "truth",
    }
}

/// The measurement window `[start-s, end-s]` of `cfg`.
fn window(cfg: &Config) -> Window {
    Window { start_s: cfg.filter.start_s, end_s: cfg.filter.end_s }
}

/// Checks an estimator config; `skip` (pipelines) leaves out the streams that are not files.
pub(crate) fn check_estimator(report: &mut Report, path: &Path, data: &DataArgs, pipeline: Option<(Overrides, Skip)>) {
    let cfg = match kinefuse_config::load(path) {
        Ok(c) => c,
        Err(e) => {
            report.push(
                Finding::new(Severity::Error, "config", display_path(path), e.message)
                    .symptom("no estimates: the config cannot be read")
                    .fix("docs/config.md lists every key; unknown keys and snake_case spellings are errors"),
            );
            return;
        }
    };
    let model = match kinefuse_config::load_model(&cfg) {
        Ok(m) => m,
        Err(e) => {
            report.push(
                Finding::new(Severity::Error, "model", display_path(path), e.message)
                    .symptom("no estimates: the model cannot be loaded"),
            );
            return;
        }
    };
    describe_model(report, &cfg, &model);
    let (mut ov, skip) = pipeline.unwrap_or_default();
    let classified = classify(report, &cfg, &data.files);
    merge(&mut ov, &classified);
    merge(&mut ov, &data.overrides.clone());
    let loaded = inputs::load(report, &cfg, &ov, skip);
    let name_errors = frames::check(report, &cfg, &model, loaded.markers.as_ref());
    let built = if name_errors == 0 { build(report, &cfg, loaded.markers.as_ref()) } else { None };
    check_streams(report, &cfg, &model, built.as_ref(), &loaded);
}

/// `later` entries replace `ov`'s.
fn merge(ov: &mut Overrides, later: &Overrides) {
    if later.imu.is_some() {
        ov.imu.clone_from(&later.imu);
    }
    if later.markers.is_some() {
        ov.markers.clone_from(&later.markers);
    }
    if later.encoders.is_some() {
        ov.encoders.clone_from(&later.encoders);
    }
    if !later.truth.is_empty() {
        ov.truth.clone_from(&later.truth);
    }
}

fn describe_model(report: &mut Report, cfg: &Config, model: &Model) {
    let file = cfg.model.file().map(|(_, f)| display_path(&cfg.resolve(f))).unwrap_or_default();
    let g = model.gravity;
    report.input(
        "model",
        format!(
            "{file} ({} joints, {} frames, gravity ({}, {}, {}) m/s²)",
            model.nv,
            model.frames.len(),
            g.x,
            g.y,
            g.z
        ),
    );
}

fn build(report: &mut Report, cfg: &Config, markers: Option<&kinefuse_io::MarkerTrial>) -> Option<Built> {
    let names = markers.map(|m| m.marker_names.clone());
    match kinefuse_config::build(cfg, names.as_deref()) {
        Ok(b) => Some(b),
        Err(e) => {
            report.push(
                Finding::new(Severity::Error, "config", display_path(&e.path), e.message)
                    .symptom("no estimates: the filter setup cannot be built from the config")
                    .fix("docs/config.md, \"Tables and keys\""),
            );
            None
        }
    }
}

/// Everything about the data once the names are known.
fn check_streams(report: &mut Report, cfg: &Config, model: &Model, built: Option<&Built>, loaded: &Loaded) {
    let w = window(cfg);
    let g = model.gravity.norm();
    let mut imu_range = None;
    let mut facts = imu::ImuFacts::default();
    if let Some(imu) = &loaded.imu {
        let place = display_path(&imu.path);
        if let Some(base) = check_time(report, &place, Stream::Imu, &imu.rec.time_s, imu.rows()) {
            report.input("", format!("sampled: {}", base.describe()));
            check_rate(report, cfg, &place, &base);
            imu_range = check_window(report, cfg, &place, &imu.rec.time_s, w);
            facts = imu::check(report, imu, base.period_s, g);
        }
    }
    let mut marker_units_wrong = false;
    if let Some(trial) = &loaded.markers {
        let offset = built.map_or(0.0, |b| b.marker_time_offset_s);
        let before = report.findings.len();
        let base = markers::check(report, cfg, model, trial);
        marker_units_wrong =
            report.findings.iter().skip(before).any(|f| f.code == "trc-units" && f.severity == Severity::Error);
        if let Some(base) = base {
            overlap(report, &display_path(&trial.source), Stream::Markers, &base, offset, imu_range);
        }
    }
    if let Some(table) = &loaded.encoders {
        let place = display_path(&table.source);
        if let Ok(t) = table.time()
            && let Some(base) = check_time(report, &place, Stream::Joints, t, Rows::Csv)
        {
            overlap(report, &place, Stream::Joints, &base, built.map_or(0.0, |b| b.joint_time_offset_s), imu_range);
        }
        if let Some(b) = built {
            truth::check_encoders(report, cfg, b, table);
        }
    }
    for f in &loaded.truth {
        let place = display_path(&f.table.source);
        let rows = if f.table.source.extension().is_some_and(|e| e == "csv") { Rows::Csv } else { Rows::Plain };
        if let Ok(t) = f.table.time()
            && let Some(base) = check_time(report, &place, Stream::Reference, t, rows)
        {
            overlap(report, &place, Stream::Reference, &base, 0.0, imu_range);
        }
    }
    if let Some(b) = built {
        check_against_model(report, cfg, b, loaded, &facts, imu_range, marker_units_wrong);
    }
}

/// The checks that need the built setup: the reference mapping, q-from-truth, the poses.
fn check_against_model(
    report: &mut Report,
    cfg: &Config,
    built: &Built,
    loaded: &Loaded,
    facts: &imu::ImuFacts,
    imu_range: Option<(f64, f64)>,
    marker_units_wrong: bool,
) {
    let reference = match kinefuse_batch::reference::build(cfg, built, &loaded.truth) {
        Ok(r) => r,
        Err(e) => {
            report.push(
                Finding::new(Severity::Error, "reference", display_path(&cfg.source), e.to_string())
                    .symptom("no estimates: `kinefuse estimate` stops with this error"),
            );
            return;
        }
    };
    truth::check_used(report, &reference, &loaded.truth);
    let angle_units = truth::check_reference(report, cfg, built, &loaded.truth);
    truth::check_q_from_truth(report, cfg, built, &reference, imu_range.map(|r| r.0));
    let mut decided = false;
    if let (Some(imu), Some(range)) = (&loaded.imu, imu_range) {
        let not_checked = |why: &str| {
            Finding::new(
                Severity::Note,
                "no-pose",
                display_path(&cfg.source),
                format!(
                    "the accelerometer sign, the IMU frames and the markers were not checked against the model: {why}"
                ),
            )
        };
        if angle_units.degrees_as_radians {
            report.push(not_checked("the reference's angle units are wrong (above)"));
        } else {
            match pose::poses(cfg, built, &reference, imu, range) {
                Some(p) => {
                    let fits = pose::fit(cfg, built, imu, &p, loaded.markers.as_ref());
                    pose::describe(report, &p, &fits);
                    let mut blamed = false;
                    if let Some(ratio) = fits.gyro_ratio(&p) {
                        blamed = pose::gyro_ratio_verdict(report, imu, facts, ratio, angle_units.small_in_degrees, &p.source);
                        decided = true;
                    }
                    if blamed {
                        report.push(not_checked("the reference's angle units are wrong (above)"));
                    } else {
                        let markers = loaded.markers.as_ref().filter(|_| !marker_units_wrong);
                        pose::verdicts(report, cfg, imu, facts, &p, &fits, markers);
                    }
                }
                None => report.push(not_checked("no reference gives every joint's angle, and q0 is not given by [initial] q-rad (give the reference with --truth)")),
            }
        }
        release(report, cfg, built, imu);
    }
    if angle_units.small_in_degrees && !decided {
        truth::small_degrees_warning(report, &loaded.truth);
    }
}

/// `[zero-torque.tighten.detect]` must find a release in the data.
fn release(report: &mut Report, cfg: &Config, built: &Built, imu: &inputs::ImuData) {
    let (Some(rule), None) = (&built.release_detect, built.release_s) else { return };
    let inputs = kinefuse_batch::inputs::Inputs {
        imu: imu.rec.clone(),
        imu_path: imu.path.clone(),
        markers: None,
        encoders: None,
        truth: Vec::new(),
        warnings: Vec::new(),
    };
    if let Ok(None) = kinefuse_batch::epochs::detect_release(&inputs, rule, window(cfg)) {
        report.push(
            Finding::new(
                Severity::Warning,
                "no-release",
                format!("{}, [zero-torque.tighten.detect]", display_path(&cfg.source)),
                format!(
                    "the rule (IMU '{}', axis {}, peak-fraction {}) finds no release in the data",
                    rule.imu, rule.axis, rule.peak_fraction
                ),
            )
            .symptom("the zero-torque prior is never tightened: the torques after the release keep the loose prior")
            .fix("check the IMU and axis of the rule, or give [zero-torque.tighten] from-s"),
        );
    }
}

/// The IMU period against `[filter] dt-s`.
fn check_rate(report: &mut Report, cfg: &Config, place: &str, base: &TimeBase) {
    let dt = cfg.filter.dt_s;
    let ratio = base.period_s / dt;
    let off = (ratio - 1.0).abs();
    if off <= 0.005 || !dt.is_finite() || dt <= 0.0 {
        return;
    }
    report.push(
        Finding::new(Severity::Warning, "rate-mismatch", format!("{place}, time column"), format!(
            "the IMU samples every {:.4} ms ({:.2} Hz), but [filter] dt-s = {dt} s ({:.2} Hz)", base.period_s * 1e3, base.rate_hz(), 1.0 / dt))
            .symptom(format!("the filter steps at the IMU samples, but dt-s scales the process noise of each step (Q·Δt/dt-s: the torque random walk per step is {ratio:.2}× the tuned one, so the torques respond {} than tuned); it also sets the marker/encoder association window (dt-s/2) and the initial time", if ratio > 1.0 { "faster and noisier" } else { "more slowly" }))
            .fix(format!("set [filter] dt-s = {} (the IMU period)", base.period_s)),
    );
}

/// The IMU samples inside the window; returns the time range of the IMU epochs.
fn check_window(report: &mut Report, cfg: &Config, place: &str, t: &[f64], w: Window) -> Option<(f64, f64)> {
    let inside: Vec<f64> = t.iter().copied().filter(|&x| w.contains(x)).collect();
    match (inside.first(), inside.last()) {
        (Some(&a), Some(&b)) => Some((a, b)),
        _ => {
            report.push(
                Finding::new(
                    Severity::Error,
                    "window",
                    format!("{}, [filter] start-s / end-s", display_path(&cfg.source)),
                    format!(
                        "no IMU sample of {place} (t = {:.3}–{:.3} s) lies in [{:?}, {:?}] s",
                        t.first().copied().unwrap_or(f64::NAN),
                        t.last().copied().unwrap_or(f64::NAN),
                        w.start_s,
                        w.end_s
                    ),
                )
                .symptom("no estimates: `kinefuse estimate` stops (\"no measurements inside the window\")")
                .fix("set start-s / end-s inside the recording (seconds, on the IMU clock)"),
            );
            None
        }
    }
}

/// A secondary stream must overlap the IMU epochs.
fn overlap(report: &mut Report, place: &str, stream: Stream, base: &TimeBase, offset_s: f64, imu: Option<(f64, f64)>) {
    let Some((a, b)) = imu else { return };
    let (sa, sb) = (base.first_s + offset_s, base.last_s + offset_s);
    let common = (b.min(sb) - a.max(sa)).max(0.0);
    let span = (b - a).max(1e-9);
    if common / span >= 0.5 {
        return;
    }
    let what = match stream {
        Stream::Markers => "marker frames",
        Stream::Joints => "encoder rows",
        _ => "reference samples",
    };
    let (sev, symptom) = match (stream, common > 0.0) {
        (Stream::Reference, true) => (Severity::Warning, "the RMSD covers only the overlap".to_string()),
        (Stream::Reference, false) => {
            (Severity::Warning, "no RMSD (and q-from-truth takes the reference's first sample)".to_string())
        }
        (_, true) => (
            Severity::Warning,
            format!("{what} are fused only over the overlap: elsewhere the estimate runs on the IMUs alone"),
        ),
        (_, false) => (Severity::Error, format!("no {what} is ever fused: the run is IMU-only")),
    };
    report.push(
        Finding::new(sev, "clock-offset", place.to_string(), format!("the {what} (t = {sa:.3}–{sb:.3} s on the IMU clock) cover {:.0} % of the IMU epochs (t = {a:.3}–{b:.3} s)", 100.0 * common / span))
            .symptom(symptom)
            .fix("check that both files belong to the same recording and clock ([time-offset], [truth] clock / time-offset-s)"),
    );
}
