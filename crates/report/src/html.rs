//! The page: metadata and RMSD tables, the panels in figures with HTML legends, one inline style sheet
//! with a print variant. Nothing is loaded from anywhere: no scripts, no fonts, no images.

use std::fmt::Write as _;

use crate::panels::NisStats;
use crate::plot::{Band, Line, Panel};
use crate::run::{RmsdRow, Run, Summary};

/// Escapes text for HTML content and attribute values.
#[must_use]
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '&' => out.push_str("&amp;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

pub const STYLE: &str = r#"
:root { color-scheme: light; }
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; margin: 0 auto;
  max-width: 1500px; padding: 1rem 1.5rem 3rem; color: #222; background: #fff; line-height: 1.4; }
h1 { font-size: 1.5rem; margin: 0.5rem 0 0.2rem; }
h2 { font-size: 1.2rem; margin: 1.6rem 0 0.5rem; border-bottom: 1px solid #ccc; padding-bottom: 0.2rem; }
h3 { font-size: 1rem; margin: 1rem 0 0.3rem; }
p.lead { margin: 0 0 0.8rem; color: #555; }
nav a { margin-right: 1rem; }
table { border-collapse: collapse; margin: 0.4rem 0 0.8rem; font-size: 0.9rem; }
th, td { border: 1px solid #ccc; padding: 0.2rem 0.5rem; text-align: left; vertical-align: top; }
td.num, th.num { text-align: right; font-variant-numeric: tabular-nums; }
table.meta th { background: #f4f4f4; font-weight: 600; white-space: nowrap; }
td.path { word-break: break-all; font-family: ui-monospace, "DejaVu Sans Mono", monospace; font-size: 0.85rem; }
.warn { color: #a40; }
.grid3, .grid2 { display: grid; gap: 0.6rem 1rem; }
.grid3 { grid-template-columns: repeat(3, minmax(0, 1fr)); }
.grid2 { grid-template-columns: repeat(2, minmax(0, 1fr)); }
@media (max-width: 1000px) { .grid3, .grid2 { grid-template-columns: minmax(0, 1fr); } }
figure { margin: 0; break-inside: avoid; page-break-inside: avoid; }
figure.wide { max-width: 1000px; }
figcaption { font-size: 0.85rem; margin-bottom: 0.1rem; }
figcaption b { display: block; }
.key { display: inline-block; margin-right: 0.8rem; white-space: nowrap; }
.key i { display: inline-block; width: 1.4rem; height: 0; border-top: 2px solid; vertical-align: middle; margin-right: 0.25rem; }
.key i.dash { border-top-style: dashed; }
.key i.band { height: 0.7rem; border: 0; opacity: 0.3; }
svg.plot { width: 100%; height: auto; display: block; }
footer { margin-top: 2rem; font-size: 0.8rem; color: #666; }
@page { size: A4 landscape; margin: 10mm; }
@media print {
  body { max-width: none; padding: 0; font-size: 9pt; }
  nav { display: none; }
  h2 { break-after: avoid; page-break-after: avoid; }
  h3 { break-after: avoid; page-break-after: avoid; }
  table { break-inside: avoid; page-break-inside: avoid; }
  .grid3 { grid-template-columns: repeat(3, minmax(0, 1fr)); }
  .grid2 { grid-template-columns: repeat(2, minmax(0, 1fr)); }
  a { color: inherit; text-decoration: none; }
}
"#;

fn rgb(c: plotters::style::RGBColor) -> String {
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

fn legend(lines: &[Line], bands: &[Band]) -> String {
    let mut s = String::new();
    for l in lines.iter().filter(|l| !l.label.is_empty()) {
        let class = if l.dashed { " class=\"dash\"" } else { "" };
        let _ = write!(
            s,
            "<span class=\"key\"><i{class} style=\"border-color:{}\"></i>{}</span>",
            rgb(l.color),
            escape(&l.label)
        );
    }
    for b in bands.iter().filter(|b| !b.label.is_empty()) {
        let _ = write!(
            s,
            "<span class=\"key\"><i class=\"band\" style=\"background:{}\"></i>{}</span>",
            rgb(b.color),
            escape(&b.label)
        );
    }
    s
}

/// A panel as a figure: title and legend above the SVG.
pub fn figure(p: &Panel, svg: &str) -> String {
    format!(
        "<figure><figcaption><b>{}</b>{}</figcaption>{svg}</figure>\n",
        escape(&p.title),
        legend(&p.lines, &p.bands)
    )
}

fn num(v: Option<f64>, digits: usize, unit: &str) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.digits$}{}{unit}", if unit.is_empty() { "" } else { " " }),
        _ => "–".into(),
    }
}

/// The run metadata table.
pub fn metadata(run: &Run, truth_sources: &[String], notes: &[String]) -> String {
    let mut rows: Vec<(&str, String, bool)> = vec![("run folder", escape(&run.dir.display().to_string()), true)];
    let s = run.summary.clone().unwrap_or_default();
    let text = |v: &Option<String>| v.as_deref().map_or("–".to_string(), escape);
    rows.push(("config", text(&s.config), true));
    rows.push(("description", text(&s.description), false));
    rows.push(("IMU input", text(&s.imu), true));
    let truth = if truth_sources.is_empty() {
        "none".into()
    } else {
        truth_sources.iter().map(|t| escape(t)).collect::<Vec<_>>().join("<br>")
    };
    rows.push(("reference", truth, true));
    rows.push(("kinefuse version (run)", text(&s.kinefuse_version), false));
    rows.push(("kinefuse version (report)", escape(env!("CARGO_PKG_VERSION")), false));
    let steps = s.steps.map_or_else(|| run.states.t_s.len().to_string(), |n| n.to_string());
    rows.push(("steps", steps, false));
    rows.push(("estimated span", num(s.duration_s, 3, "s"), false));
    rows.push(("filter wall time", num(s.wall_time_s, 3, "s"), false));
    rows.push(("real-time factor", num(s.real_time_factor, 1, "×"), false));
    rows.push(("mean step time (mean_step_us)", num(s.mean_step_us, 1, "µs"), false));
    rows.push(("smoothed (RTS)", s.smoothed.map_or("–".into(), |b| if b { "yes".into() } else { "no".into() }), false));
    if let Some(t) = s.zero_torque_tightened_from_s {
        rows.push(("zero-torque prior tightened from", num(Some(t), 4, "s"), false));
    }
    let mut out = String::from("<table class=\"meta\">\n");
    for (k, v, path) in rows {
        let class = if path { " class=\"path\"" } else { "" };
        let _ = writeln!(out, "<tr><th>{k}</th><td{class}>{v}</td></tr>");
    }
    out.push_str("</table>\n");
    let warnings: Vec<&String> = s.warnings.iter().chain(notes).collect();
    if !warnings.is_empty() {
        out.push_str("<ul class=\"warn\">\n");
        for w in warnings {
            let _ = writeln!(out, "<li>{}</li>", escape(w));
        }
        out.push_str("</ul>\n");
    }
    out
}

fn rmsd_rows(rows: &[RmsdRow]) -> String {
    let mut out = String::new();
    for r in rows {
        let qu = r.q_unit.as_deref().unwrap_or("deg");
        let tu = r.tau_unit.as_deref().unwrap_or("N m");
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
            escape(&r.joint),
            num(r.q_deg, 3, qu),
            num(r.tau_nm, 3, tu)
        );
    }
    out
}

/// The RMSD table(s) from `summary.json`.
pub fn rmsd(summary: Option<&Summary>) -> String {
    let Some(s) = summary else {
        return "<p>No summary.json in the run folder: no RMSD.</p>\n".into();
    };
    if s.rmsd.is_empty() {
        return "<p>The run had no reference: no RMSD.</p>\n".into();
    }
    let head = "<tr><th>joint</th><th class=\"num\">RMSD q</th><th class=\"num\">RMSD τ</th></tr>\n";
    let mut out = String::new();
    let title = if s.smoothed == Some(true) { "<h3>Smoothed estimates</h3>\n" } else { "" };
    let _ = write!(out, "{title}<table class=\"rmsd\">\n{head}{}</table>\n", rmsd_rows(&s.rmsd));
    if let Some(f) = &s.filter_rmsd {
        let _ = write!(out, "<h3>Filter alone</h3>\n<table class=\"rmsd\">\n{head}{}</table>\n", rmsd_rows(f));
    }
    out
}

/// The consistency table of the NIS panels.
pub fn nis_table(stats: &[NisStats]) -> String {
    let mut out = String::from(
        "<table class=\"nis\">\n<tr><th>sensor</th><th>kind</th><th class=\"num\">steps</th><th class=\"num\">mean NIS / dof</th>\
         <th class=\"num\">above 97.5 % bound</th><th class=\"num\">below 2.5 % bound</th><th class=\"num\">gated</th></tr>\n",
    );
    let pct = |v: f64| if v.is_finite() { format!("{:.1} %", 100.0 * v) } else { "–".into() };
    for s in stats {
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
            escape(&s.name),
            escape(&s.kind),
            s.steps,
            num(Some(s.mean_per_dof), 3, ""),
            pct(s.above),
            pct(s.below),
            s.gated
        );
    }
    out.push_str("</table>\n");
    out
}

/// The augmented states table (registration corrections, biases, base tilt), if any.
pub fn augmented(summary: Option<&Summary>) -> String {
    let Some(s) = summary.filter(|s| !s.augmented.is_empty()) else { return String::new() };
    let mut out = String::from(
        "<h2 id=\"augmented\">Augmented states at the end of the run</h2>\n<table>\n<tr><th>IMU</th><th>kind</th><th>value</th><th>1σ</th></tr>\n",
    );
    let list = |v: &[f64]| v.iter().map(|x| format!("{x:.4e}")).collect::<Vec<_>>().join(", ");
    for a in &s.augmented {
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            escape(&a.imu),
            escape(&a.kind),
            list(&a.value),
            list(&a.sd)
        );
    }
    out.push_str(
        "</table>\n<p>Units: rotation and base tilt in rad, gyro bias in rad/s, accelerometer bias in m/s².</p>\n",
    );
    out
}
