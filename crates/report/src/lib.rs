//! # kinefuse-report
//!
//! One self-contained HTML page of a `kinefuse estimate` run folder: the run's metadata, the RMSD table,
//! per joint `q`, `q̇` and `τ` over time with their ±2σ bands and the reference, per sensor the prior
//! innovations with ±2√S and the NIS against its χ² bounds, the filter's total NIS, and the status flags
//! over time. Plots are SVG drawn in Rust (plotters' SVG backend, no fonts needed); the page loads
//! nothing (no scripts, styles, fonts or images from anywhere) and has a print style.
//!
//! Panels, each an `<svg class="plot" data-panel="KIND">` (see [`expected_panels`]):
//! * `q`, `qd`, `tau` — three per joint;
//! * `nis-total` — the step NIS of `states.csv` per row;
//! * `innovation` and `nis` — two per sensor of `innovations.csv` other than markers and zero-torque
//!   rows, one `nis` for all markers together and one for all zero-torque rows;
//! * `status` — one.

mod chi2;
mod html;
mod panels;
mod plot;
mod run;
mod series;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

pub use run::{
    Augmented, Innovations, JointInfo, JointKind, JointStates, RmsdRow, Run, SensorInfo, SensorInnovations, States,
    Summary, load_run, parse_innovations, parse_states, read_summary,
};

/// A failure to read a run folder or to draw it, naming the file (or panel) involved.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    /// A file of the run folder is missing or not what it should be.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A table could not be read.
    #[error(transparent)]
    Io(#[from] kinefuse_io::IoError),
    /// A panel could not be drawn.
    #[error("plot '{panel}': {message}")]
    Plot {
        /// Panel title.
        panel: String,
        /// Why.
        message: String,
    },
}

impl ReportError {
    pub(crate) fn file(path: &Path, message: impl Into<String>) -> Self {
        Self::File { path: path.to_path_buf(), message: message.into() }
    }
}

/// One reference signal: samples in SI units (rad or m, N m or N, the model's sign), times on the run's
/// clock.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TruthSeries {
    /// Sample times, s.
    pub t_s: Vec<f64>,
    /// Values.
    pub v: Vec<f64>,
}

/// The reference per joint name.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Truth {
    /// Joint angles (or translations).
    pub q: BTreeMap<String, TruthSeries>,
    /// Joint torques (or forces).
    pub tau: BTreeMap<String, TruthSeries>,
    /// Where it came from (`file:column` or file names), for the metadata table.
    pub sources: Vec<String>,
}

/// What the page shows beside the run folder.
#[derive(Clone, Debug, Default)]
pub struct ReportOptions {
    /// The reference to draw, if any.
    pub truth: Option<Truth>,
    /// Notes for the reader (shown with the run's warnings), e.g. why no reference is drawn.
    pub notes: Vec<String>,
}

/// What [`write_report`] wrote.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Written {
    /// Plot panels on the page.
    pub panels: usize,
    /// Size of the file, bytes.
    pub bytes: usize,
}

/// Whether the report gives a sensor its own innovation and NIS panels (markers and zero-torque rows are
/// shown as groups).
fn has_own_panels(s: &SensorInnovations) -> bool {
    s.kind != "marker" && s.kind != "zero-torque"
}

/// Panels the page of `run` holds: `3·joints + 2 + 2·(sensors with own panels) + [markers] + [zero
/// torque]`.
#[must_use]
pub fn expected_panels(run: &Run) -> usize {
    let mut n = 3 * run.states.joints.len() + 2;
    if let Some(inn) = &run.innovations {
        n += 2 * inn.sensors.iter().filter(|s| has_own_panels(s)).count();
        n += usize::from(inn.sensors.iter().any(|s| s.kind == "marker"));
        n += usize::from(inn.sensors.iter().any(|s| s.kind == "zero-torque"));
    }
    n
}

/// Renders the page of `run`. Returns the HTML and the number of panels.
pub fn render(run: &Run, options: &ReportOptions) -> Result<(String, usize), ReportError> {
    let mut body = String::new();
    let mut panels = 0usize;
    let mut push = |out: &mut String, p: &plot::Panel| -> Result<(), ReportError> {
        out.push_str(&html::figure(p, &plot::render(p)?));
        panels += 1;
        Ok(())
    };
    let truth = options.truth.as_ref();
    let mut notes = options.notes.clone();
    if run.states.joints.iter().any(|j| !run.joint_kind(&j.name).1) {
        notes.push("joint kinds unknown (no joints list in summary.json): every joint drawn as revolute".into());
    }
    let description = run.summary.as_ref().and_then(|s| s.description.clone()).unwrap_or_default();
    let _ = write!(
        body,
        "<h1>kinefuse run report</h1>\n<p class=\"lead\">{}</p>\n<nav><a href=\"#run\">Run</a><a href=\"#rmsd\">RMSD</a>\
         <a href=\"#joints\">Joints</a><a href=\"#consistency\">Consistency</a><a href=\"#status\">Status</a></nav>\n",
        html::escape(&description)
    );
    let sources = truth.map(|t| t.sources.clone()).unwrap_or_default();
    let _ = write!(body, "<h2 id=\"run\">Run</h2>\n{}", html::metadata(run, &sources, &notes));
    let _ = write!(body, "<h2 id=\"rmsd\">RMSD against the reference</h2>\n{}", html::rmsd(run.summary.as_ref()));
    body.push_str(
        "<h2 id=\"joints\">Joint estimates</h2>\n<p>Estimate with its ±2σ band (standard deviations of states.csv) \
         and the reference where one was given. Angles in degrees, translations in m, torques in N m, forces in N.</p>\n",
    );
    for j in 0..run.states.joints.len() {
        let (kind, _) = run.joint_kind(&run.states.joints[j].name);
        let kind = if kind == JointKind::Prismatic { "prismatic" } else { "revolute" };
        let _ = write!(
            body,
            "<h3>{} <small>({kind})</small></h3>\n<div class=\"grid3\">\n",
            html::escape(&run.states.joints[j].name)
        );
        for p in panels::joint_panels(run, truth, j) {
            push(&mut body, &p)?;
        }
        body.push_str("</div>\n");
    }
    consistency(run, &mut body, &mut push)?;
    let lanes = panels::status_lanes(run);
    let svg = plot::render_status("status flags", &lanes, panels::span(run))?;
    panels += 1;
    let _ = write!(
        body,
        "<h2 id=\"status\">Status flags over time</h2>\n<figure class=\"wide\"><figcaption><b>status flags</b> (bits of the status column of states.csv; a lane per flag that was set)</figcaption>{svg}</figure>\n"
    );
    let counts = panels::status_counts(run);
    if !counts.is_empty() {
        body.push_str("<table><tr><th>flag</th><th class=\"num\">steps</th></tr>\n");
        for (name, c) in counts {
            let _ = writeln!(body, "<tr><td>{name}</td><td class=\"num\">{c}</td></tr>");
        }
        body.push_str("</table>\n");
    }
    body.push_str(&html::augmented(run.summary.as_ref()));
    let title =
        if description.is_empty() { "kinefuse run report".to_string() } else { format!("kinefuse — {description}") };
    let page = format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{}</title>\n<style>{}</style>\n</head>\n<body>\n{body}<footer>Written by kinefuse-report {} from {}.</footer>\n</body>\n</html>\n",
        html::escape(&title),
        html::STYLE,
        env!("CARGO_PKG_VERSION"),
        html::escape(&run.dir.display().to_string())
    );
    Ok((page, panels))
}

/// The consistency section: total NIS, then per sensor (or group) innovations and NIS, and their table.
fn consistency(
    run: &Run,
    body: &mut String,
    push: &mut dyn FnMut(&mut String, &plot::Panel) -> Result<(), ReportError>,
) -> Result<(), ReportError> {
    let sp = panels::span(run);
    let window = panels::window_steps(&run.states.t_s);
    let mut bounds = chi2::Bounds95::default();
    body.push_str(
        "<h2 id=\"consistency\">Filter consistency</h2>\n<p>Normalised innovation squared (NIS) of the prior \
         innovation: χ² with as many degrees of freedom as rows when the filter's covariances are right. Dashed: \
         the per-step 97.5 % bound and the 95 % interval of the moving mean over about one second.</p>\n",
    );
    let st = &run.states;
    let title = "all rows — step NIS per row".to_string();
    let (p, mut total) =
        panels::nis_panel("nis-total", title, &st.t_s, &st.nis, &st.rows, true, window, sp, &mut bounds);
    total.name = "all rows".into();
    total.kind = "step".into();
    body.push_str("<div class=\"grid2\">\n");
    push(body, &p)?;
    body.push_str("</div>\n");
    let mut stats = vec![total];
    let Some(inn) = &run.innovations else {
        body.push_str(
            "<p>No innovations.csv in the run folder (run <code>kinefuse estimate --innovations</code> or \
                       <code>--report</code>): no per-sensor panels.</p>\n",
        );
        body.push_str(&html::nis_table(&stats));
        return Ok(());
    };
    let mut figures = String::new();
    for s in inn.sensors.iter().filter(|s| has_own_panels(s)) {
        figures.push_str("<div class=\"grid2\">\n");
        push(&mut figures, &panels::innovation_panel(&inn.t_s, s, sp))?;
        let dof = vec![s.dim() as f64; inn.t_s.len()];
        let present: Vec<f64> = s.nis.iter().zip(&dof).map(|(n, d)| if n.is_nan() { f64::NAN } else { *d }).collect();
        let title = format!("{} ({}) — NIS, {} dof", s.name, s.kind, s.dim());
        let (p, mut st) = panels::nis_panel("nis", title, &inn.t_s, &s.nis, &present, false, window, sp, &mut bounds);
        push(&mut figures, &p)?;
        figures.push_str("</div>\n");
        st.name = s.name.clone();
        st.kind = s.kind.clone();
        st.gated = s.gated.iter().filter(|g| **g > 0.5).count();
        stats.push(st);
    }
    let mut groups = String::new();
    for (kind, label) in [("marker", "markers"), ("zero-torque", "zero-torque rows")] {
        let members: Vec<&SensorInnovations> = inn.sensors.iter().filter(|s| s.kind == kind).collect();
        if members.is_empty() {
            continue;
        }
        let (nis, dof, gated) = panels::group_nis(&members, inn.t_s.len());
        let title = format!("{label} ({} sensors) — summed block NIS per row", members.len());
        let (p, mut st) = panels::nis_panel("nis", title, &inn.t_s, &nis, &dof, true, window, sp, &mut bounds);
        push(&mut groups, &p)?;
        st.name = label.into();
        st.kind = kind.into();
        st.gated = gated;
        stats.push(st);
    }
    body.push_str(&html::nis_table(&stats));
    body.push_str(&figures);
    if !groups.is_empty() {
        let _ = write!(body, "<div class=\"grid2\">\n{groups}</div>\n");
    }
    Ok(())
}

/// Reads the run folder `dir` and writes its page to `out`.
pub fn write_report(dir: &Path, options: &ReportOptions, out: &Path) -> Result<Written, ReportError> {
    let run = load_run(dir)?;
    let (page, panels) = render(&run, options)?;
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| ReportError::file(parent, format!("cannot create: {e}")))?;
    }
    std::fs::write(out, &page).map_err(|e| ReportError::file(out, format!("cannot write: {e}")))?;
    Ok(Written { panels, bytes: page.len() })
}
