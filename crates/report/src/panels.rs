//! What each panel shows, from the run's data: joint estimates with ±2σ and the reference, prior
//! innovations with ±2√S, NIS against χ² bounds, and the status lanes. Units for display: angles in
//! degrees, translations in m, torques in N m, forces in N.

use plotters::style::RGBColor;

use crate::chi2::Bounds95;
use crate::plot::{Band, Lane, Line, Panel};
use crate::run::{JointKind, Run, SensorInnovations};
use crate::series::{band_polygons, line_segments, moving_ratio};
use crate::{Truth, TruthSeries};

const ESTIMATE: RGBColor = RGBColor(31, 119, 180);
const REFERENCE: RGBColor = RGBColor(214, 39, 40);
const AXES: [RGBColor; 3] = [RGBColor(31, 119, 180), RGBColor(44, 160, 44), RGBColor(148, 103, 189)];
const STEP_NIS: RGBColor = RGBColor(160, 160, 160);
const UPPER: RGBColor = RGBColor(214, 39, 40);
const MEAN_BOUNDS: RGBColor = RGBColor(44, 160, 44);
const LANES: [RGBColor; 6] = [
    RGBColor(214, 39, 40),
    RGBColor(255, 127, 14),
    RGBColor(31, 119, 180),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(44, 160, 44),
];

/// Consistency figures of one NIS panel.
#[derive(Clone, Debug)]
pub struct NisStats {
    /// Sensor or group.
    pub name: String,
    /// Kind.
    pub kind: String,
    /// Steps with rows.
    pub steps: usize,
    /// Mean NIS per degree of freedom (1 when consistent).
    pub mean_per_dof: f64,
    /// Fraction of steps above the per-step 97.5 % bound (0.025 when consistent).
    pub above: f64,
    /// Fraction of steps below the per-step 2.5 % bound (0.025 when consistent).
    pub below: f64,
    /// Steps gated.
    pub gated: usize,
}

/// Display scale and unit of a quantity in SI `unit`: radians become degrees.
fn display(unit: &str) -> (f64, String) {
    let deg = 180.0 / std::f64::consts::PI;
    match unit {
        "rad" => (deg, "deg".into()),
        "rad/s" => (deg, "deg/s".into()),
        "m/s^2" => (1.0, "m/s²".into()),
        "" => (1.0, "sensor units".into()),
        u => (1.0, u.to_string()),
    }
}

fn scaled(v: &[f64], k: f64) -> Vec<f64> {
    v.iter().map(|x| x * k).collect()
}

/// The run's time span, s.
pub fn span(run: &Run) -> (f64, f64) {
    let t = &run.states.t_s;
    let lo = t.iter().copied().filter(|v| v.is_finite()).fold(f64::INFINITY, f64::min);
    let hi = t.iter().copied().filter(|v| v.is_finite()).fold(f64::NEG_INFINITY, f64::max);
    (lo, hi)
}

/// Steps of about one second (the moving-mean window of the NIS panels), at least 5.
pub fn window_steps(t: &[f64]) -> usize {
    let mut dt: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).filter(|d| d.is_finite() && *d > 0.0).collect();
    if dt.is_empty() {
        return 50;
    }
    dt.sort_by(f64::total_cmp);
    let median = dt[dt.len() / 2];
    ((1.0 / median).round() as usize).clamp(5, 1000)
}

fn estimate_with_band(label: &str, t: &[f64], v: &[f64], sd: &[f64], k: f64, span: (f64, f64)) -> (Line, Band) {
    let v = scaled(v, k);
    let lo: Vec<f64> = v.iter().zip(sd).map(|(v, s)| v - 2.0 * s * k).collect();
    let hi: Vec<f64> = v.iter().zip(sd).map(|(v, s)| v + 2.0 * s * k).collect();
    let line = Line {
        label: label.into(),
        color: ESTIMATE,
        dashed: false,
        width: 1,
        segments: line_segments(t, &v, span.0, span.1),
    };
    let band = Band { label: "±2σ".into(), color: ESTIMATE, polygons: band_polygons(t, &lo, &hi, span.0, span.1) };
    (line, band)
}

fn reference_line(r: &TruthSeries, k: f64, span: (f64, f64)) -> Line {
    // Only the part inside the run's span (a reference usually covers the whole recording).
    let keep: Vec<usize> =
        (0..r.t_s.len().min(r.v.len())).filter(|&i| r.t_s[i] >= span.0 && r.t_s[i] <= span.1).collect();
    let t: Vec<f64> = keep.iter().map(|&i| r.t_s[i]).collect();
    let v: Vec<f64> = keep.iter().map(|&i| r.v[i] * k).collect();
    Line {
        label: "reference".into(),
        color: REFERENCE,
        dashed: false,
        width: 1,
        segments: line_segments(&t, &v, span.0, span.1),
    }
}

/// The three panels of joint `j`: q, q̇, τ, each with ±2σ and, for q and τ, the reference when given.
pub fn joint_panels(run: &Run, truth: Option<&Truth>, j: usize) -> [Panel; 3] {
    let js = &run.states.joints[j];
    let t = &run.states.t_s;
    let sp = span(run);
    let (kind, _) = run.joint_kind(&js.name);
    let deg = 180.0 / std::f64::consts::PI;
    let (k, qu, qdu, tu) = match kind {
        JointKind::Revolute => (deg, "deg", "deg/s", "N m"),
        JointKind::Prismatic => (1.0, "m", "m/s", "N"),
    };
    let panel =
        |kind_id: &'static str, sym: &str, unit: &str, v: &[f64], sd: &[f64], k: f64, r: Option<&TruthSeries>| {
            let (line, band) = estimate_with_band("estimate", t, v, sd, k, sp);
            // The reference under the estimate (a noisy reference would hide it otherwise).
            let mut lines: Vec<Line> = r.map(|r| reference_line(r, k, sp)).into_iter().collect();
            lines.push(line);
            Panel {
                kind: kind_id,
                title: format!("{} — {sym}", js.name),
                y_desc: format!("{sym} ({unit})"),
                log_y: false,
                x_range: sp,
                bands: vec![band],
                lines,
            }
        };
    let rq = truth.and_then(|tr| tr.q.get(&js.name));
    let rt = truth.and_then(|tr| tr.tau.get(&js.name));
    let tau_sym = if kind == JointKind::Prismatic { "f" } else { "τ" };
    [
        panel("q", "q", qu, &js.q, &js.sd_q, k, rq),
        panel("qd", "q̇", qdu, &js.qd, &js.sd_qd, k, None),
        panel("tau", tau_sym, tu, &js.tau, &js.sd_tau, 1.0, rt),
    ]
}

/// The prior innovations of one sensor, per axis, with their ±2√S_ii bands.
pub fn innovation_panel(t: &[f64], s: &SensorInnovations, sp: (f64, f64)) -> Panel {
    let (k, unit) = display(&s.unit);
    let axes = ["x", "y", "z"];
    let mut lines = Vec::new();
    let mut bands = Vec::new();
    for a in 0..s.dim() {
        let name = if s.dim() == 1 { "ν".to_string() } else { format!("ν {}", axes[a]) };
        let v = scaled(&s.nu[a], k);
        let sd = &s.sd[a];
        let lo: Vec<f64> = sd.iter().map(|s| -2.0 * s * k).collect();
        let hi: Vec<f64> = sd.iter().map(|s| 2.0 * s * k).collect();
        bands.push(Band {
            label: format!("±2√S {}", if s.dim() == 1 { "" } else { axes[a] }),
            color: AXES[a],
            polygons: band_polygons(t, &lo, &hi, sp.0, sp.1),
        });
        lines.push(Line {
            label: name,
            color: AXES[a],
            dashed: false,
            width: 1,
            segments: line_segments(t, &v, sp.0, sp.1),
        });
    }
    Panel {
        kind: "innovation",
        title: format!("{} ({}) — prior innovation", s.name, s.kind),
        y_desc: format!("ν ({unit})"),
        log_y: false,
        x_range: sp,
        bands,
        lines,
    }
}

/// A NIS panel: per-step NIS (or NIS per row), its moving mean over `window` steps, the per-step 97.5 %
/// bound and the 95 % interval of the moving mean, all on a log axis. `dof[k]` = degrees of freedom at
/// step `k` (NaN or 0 where there were no rows). With `per_row`, values are divided by their dof.
pub fn nis_panel(
    kind_id: &'static str,
    title: String,
    t: &[f64],
    nis: &[f64],
    dof: &[f64],
    per_row: bool,
    window: usize,
    sp: (f64, f64),
    bounds: &mut Bounds95,
) -> (Panel, NisStats) {
    let n = t.len().min(nis.len()).min(dof.len());
    let floor = 1e-4;
    let log = |v: f64| {
        if v.is_finite() {
            v.max(floor).log10()
        } else if v > 0.0 {
            6.0
        } else {
            f64::NAN
        }
    };
    let mut step = vec![f64::NAN; n];
    let mut upper = vec![f64::NAN; n];
    let (mut count, mut above, mut below, mut sum, mut dof_sum) = (0usize, 0usize, 0usize, 0.0, 0.0);
    for k in 0..n {
        let d = dof[k];
        if !(d.is_finite() && d >= 1.0 && !nis[k].is_nan()) {
            continue;
        }
        let (lo, hi) = bounds.of(d.round() as u64);
        let scale = if per_row { 1.0 / d } else { 1.0 };
        step[k] = log(nis[k] * scale);
        upper[k] = log(hi * scale);
        count += 1;
        above += usize::from(nis[k] > hi);
        below += usize::from(nis[k] < lo);
        if nis[k].is_finite() {
            sum += nis[k];
            dof_sum += d;
        }
    }
    let (mean, mean_dof) = moving_ratio(&nis[..n], &dof[..n], window);
    let mut mean_lo = vec![f64::NAN; n];
    let mut mean_hi = vec![f64::NAN; n];
    let mut mean_log = vec![f64::NAN; n];
    for k in 0..n {
        if mean_dof[k].is_finite() {
            let d = mean_dof[k];
            let (lo, hi) = bounds.of(d.round() as u64);
            // The windowed mean per row; without `per_row` back to the NIS of one step's dof.
            let per_step = if per_row { 1.0 } else { dof[k].max(1.0) };
            mean_log[k] = log(mean[k] * per_step);
            mean_lo[k] = log(lo / d * per_step);
            mean_hi[k] = log(hi / d * per_step);
        }
    }
    let seg = |v: &[f64]| line_segments(&t[..n], v, sp.0, sp.1);
    let what = if per_row { "NIS / rows" } else { "NIS" };
    let lines = vec![
        Line { label: format!("{what} per step"), color: STEP_NIS, dashed: false, width: 1, segments: seg(&step) },
        Line {
            label: format!("moving mean ({window} steps)"),
            color: ESTIMATE,
            dashed: false,
            width: 2,
            segments: seg(&mean_log),
        },
        Line {
            label: "per-step 97.5 % χ² bound".into(), color: UPPER, dashed: true, width: 1, segments: seg(&upper)
        },
        Line {
            label: "95 % interval of the moving mean".into(),
            color: MEAN_BOUNDS,
            dashed: true,
            width: 1,
            segments: seg(&mean_lo),
        },
        Line { label: String::new(), color: MEAN_BOUNDS, dashed: true, width: 1, segments: seg(&mean_hi) },
    ];
    let frac = |x: usize| if count > 0 { x as f64 / count as f64 } else { f64::NAN };
    let stats = NisStats {
        name: String::new(),
        kind: String::new(),
        steps: count,
        mean_per_dof: if dof_sum > 0.0 { sum / dof_sum } else { f64::NAN },
        above: frac(above),
        below: frac(below),
        gated: 0,
    };
    let panel = Panel {
        kind: kind_id,
        title,
        y_desc: format!("{what} (log scale)"),
        log_y: true,
        x_range: sp,
        bands: vec![],
        lines,
    };
    (panel, stats)
}

/// The summed block NIS and dof of several sensors per step (a marker set, the zero-torque rows).
pub fn group_nis(sensors: &[&SensorInnovations], steps: usize) -> (Vec<f64>, Vec<f64>, usize) {
    let mut nis = vec![f64::NAN; steps];
    let mut dof = vec![f64::NAN; steps];
    let mut gated = 0;
    for k in 0..steps {
        let (mut s, mut d) = (0.0, 0.0);
        for x in sensors {
            let v = x.nis.get(k).copied().unwrap_or(f64::NAN);
            if x.gated.get(k).is_some_and(|g| *g > 0.5) {
                gated += 1;
            }
            if !v.is_nan() {
                s += v;
                d += x.dim() as f64;
            }
        }
        if d > 0.0 {
            nis[k] = s;
            dof[k] = d;
        }
    }
    (nis, dof, gated)
}

/// `INPUT_GAP` → `input gap`.
fn flag_label(name: &str) -> String {
    name.to_ascii_lowercase().replace('_', " ")
}

/// Status lanes: one per flag set at least once, in the flag table's order, with the intervals merged
/// where they are closer than a pixel column.
pub fn status_lanes(run: &Run) -> Vec<Lane> {
    let t = &run.states.t_s;
    let st = &run.states.status;
    let sp = span(run);
    let merge_gap = (sp.1 - sp.0).max(0.0) / crate::series::BUCKETS as f64;
    let half = |k: usize| {
        let prev = if k > 0 { t[k] - t[k - 1] } else { f64::NAN };
        let next = if k + 1 < t.len() { t[k + 1] - t[k] } else { f64::NAN };
        0.5 * if prev.is_finite() {
            prev
        } else if next.is_finite() {
            next
        } else {
            0.0
        }
    };
    let mut lanes = Vec::new();
    for (bit, name) in kinefuse_msgs::estimate_status::ALL {
        let mut spans: Vec<(f64, f64)> = Vec::new();
        for k in 0..t.len().min(st.len()) {
            if st[k] & bit == 0 || !t[k].is_finite() {
                continue;
            }
            let (a, b) = (t[k] - half(k), t[k] + half(k));
            match spans.last_mut() {
                Some(last) if a - last.1 <= merge_gap => last.1 = b,
                _ => spans.push((a, b)),
            }
        }
        if !spans.is_empty() {
            let color = LANES[lanes.len() % LANES.len()];
            lanes.push(Lane { name: flag_label(name), color, spans });
        }
    }
    lanes
}

/// Steps with each flag set (for the table beside the lanes).
pub fn status_counts(run: &Run) -> Vec<(String, usize)> {
    kinefuse_msgs::estimate_status::ALL
        .iter()
        .map(|(bit, name)| (flag_label(name), run.states.status.iter().filter(|s| *s & bit != 0).count()))
        .filter(|(_, c)| *c > 0)
        .collect()
}
