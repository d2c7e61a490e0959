//! Marker files: the names the config uses, the header's rate, visibility and the length unit.
//!
//! Unit rule: the distance between two markers on one rigid body is fixed by the model (their frames on
//! the same body). The median over frames and marker pairs of measured / model distance is ≈ 1 when the
//! file's `Units` is right, ≈ 1000 when millimetres are labelled metres (≈ 0.001 the other way), ≈ 10 or
//! 0.1 for centimetres.

use kinefuse_config::{Config, MarkerSection};
use kinefuse_io::MarkerTrial;
use kinefuse_model::Model;

use crate::report::{Finding, Report, Severity, display_path};
use crate::series::{Rows, Stream, TimeBase, check_time};

/// Most frames sampled for the distances.
const MAX_FRAMES: usize = 500;

/// The markers the run would fuse: `(index in the file, name, model frame)`.
fn used<'a>(trial: &'a MarkerTrial, ms: &MarkerSection, model: &Model) -> Vec<(usize, &'a str, usize)> {
    trial
        .marker_names
        .iter()
        .enumerate()
        .filter(|(_, n)| ms.names.as_ref().is_none_or(|l| l.contains(n)))
        .filter_map(|(k, n)| {
            let frame = ms.frames.get(n).cloned().unwrap_or_else(|| format!("{}{n}", ms.frame_prefix));
            model.frame_id(&frame).ok().map(|f| (k, n.as_str(), f))
        })
        .collect()
}

/// Checks `trial` against `[markers]` and the model; returns its time base.
pub(crate) fn check(report: &mut Report, cfg: &Config, model: &Model, trial: &MarkerTrial) -> Option<TimeBase> {
    let ms = cfg.markers.as_ref()?;
    let file = display_path(&trial.source);
    for name in ms.names.iter().flatten() {
        if trial.marker_index(name).is_none() {
            report.push(
                Finding::new(
                    Severity::Error,
                    "marker-missing",
                    format!("{file}, marker '{name}'"),
                    format!(
                        "the file has no marker '{name}' (named in [markers] names; the file has: {})",
                        trial.marker_names.join(", ")
                    ),
                )
                .symptom("no estimates: `kinefuse estimate` stops (\"no marker '…' (named in the config)\")")
                .fix("use the TRC's marker label in [markers] names (labels are case-sensitive)"),
            );
        }
    }
    let base = check_time(report, &file, Stream::Markers, &trial.time_s, Rows::Frames(&trial.frame));
    if let Some(b) = base
        && trial.data_rate_hz > 0.0
        && (trial.data_rate_hz * b.period_s - 1.0).abs() > 0.02
    {
        report.push(
            Finding::new(Severity::Warning, "marker-rate", format!("{file}, header DataRate"), format!("DataRate = {} Hz, but the Time column advances at {:.2} Hz", trial.data_rate_hz, b.rate_hz()))
                .symptom("kinefuse uses the Time column, so the fusion is right if the times are; a wrong DataRate usually means an export with wrong times, and markers on a wrong clock pull the angles towards poses from another instant")
                .fix("re-export the TRC with consistent DataRate and Time"),
        );
    }
    let markers = used(trial, ms, model);
    occlusion(report, &file, trial, &markers);
    units(report, &file, trial, model, &markers);
    base
}

fn occlusion(report: &mut Report, file: &str, trial: &MarkerTrial, markers: &[(usize, &str, usize)]) {
    let n = trial.n_frames();
    if n == 0 {
        return;
    }
    let mostly: Vec<String> = markers
        .iter()
        .filter_map(|&(k, name, _)| {
            let missing =
                trial.positions_m.iter().filter(|f| f.get(k).is_none_or(|p| !p.iter().all(|x| x.is_finite()))).count();
            (missing * 2 > n).then(|| format!("{name} ({:.0} %)", 100.0 * missing as f64 / n as f64))
        })
        .collect();
    if !mostly.is_empty() {
        report.push(
            Finding::new(Severity::Warning, "marker-occluded", file.to_string(), format!("missing in more than half of the frames: {}", mostly.join(", ")))
                .symptom("those markers rarely correct the estimate; their segments drift as with IMUs alone while they are hidden")
                .fix("check the labelling / gap filling of the mocap export, or leave them out of [markers] names"),
        );
    }
}

fn units(report: &mut Report, file: &str, trial: &MarkerTrial, model: &Model, markers: &[(usize, &str, usize)]) {
    let step = (trial.n_frames() / MAX_FRAMES).max(1);
    let mut ratios = Vec::new();
    for (a, &(ka, _, fa)) in markers.iter().enumerate() {
        for &(kb, _, fb) in &markers[a + 1..] {
            let (fa, fb) = (&model.frames[fa], &model.frames[fb]);
            let d_model = (fa.placement.translation - fb.placement.translation).norm();
            if fa.parent_joint != fb.parent_joint || d_model < 0.01 {
                continue;
            }
            let mut d: Vec<f64> = trial
                .positions_m
                .iter()
                .step_by(step)
                .filter_map(|f| {
                    let (p, q) = (f.get(ka)?, f.get(kb)?);
                    let v = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
                    v.is_finite().then_some(v)
                })
                .collect();
            if d.len() >= 3 {
                d.sort_by(f64::total_cmp);
                ratios.push(d[d.len() / 2] / d_model);
            }
        }
    }
    if ratios.is_empty() {
        return;
    }
    ratios.sort_by(f64::total_cmp);
    let r = ratios[ratios.len() / 2];
    report.input(
        "",
        format!("marker distances on rigid bodies: measured / model {r:.3} (median of {} pairs)", ratios.len()),
    );
    if r > 0.7 && r < 1.4 {
        return;
    }
    let near = |h: f64| r / h > 0.5 && r / h < 2.0;
    let (sev, what) = if near(1000.0) {
        (Severity::Error, "the coordinates are millimetres but the `Units` header makes them metres")
    } else if near(0.001) {
        (Severity::Error, "the coordinates are metres but the `Units` header makes them millimetres")
    } else if near(10.0) || near(0.1) {
        (Severity::Error, "the `Units` header is off by 10 (centimetres?)")
    } else {
        (
            Severity::Warning,
            "the markers are not where the model puts them (marker names mapped to the wrong frames, or a model of another size)",
        )
    };
    report.push(
        Finding::new(sev, "trc-units", format!("{file}, header Units"), format!("distances between markers on one rigid body are {}× the model's ({} pairs): {what}", if r >= 10.0 { format!("{r:.0}") } else { format!("{r:.3}") }, ratios.len()))
            .symptom("the marker rows ask for a body scaled by that factor: the filter cannot fit them, so it distorts the angles, the marker innovations stay huge and the estimate may diverge")
            .fix("set the TRC's `Units` header to the unit its numbers are in (mm, cm or m); the reader converts to metres"),
    );
}
