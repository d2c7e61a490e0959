//! `kinefuse report`: the HTML page of a run folder (`kinefuse-report`), or the Markdown RMSD table of
//! several `summary.json` files; and the page `estimate --report` writes beside states.csv.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use kinefuse_batch::reference::Reference;
use kinefuse_report::{ReportOptions, Truth, TruthSeries};

#[derive(Args)]
pub struct ReportArgs {
    /// A run folder (written by `kinefuse estimate --out DIR`) for an HTML report, or summary.json files
    /// for a Markdown table of their RMSDs.
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Reference file(s) to draw (`.mot`, `.sto`, `.csv`, as `estimate --truth`), mapped by the run's
    /// config's `[truth]` rules [default: the files the run was scored against].
    #[arg(long)]
    truth: Vec<PathBuf>,
    /// HTML output [default: report.html in the run folder].
    #[arg(long)]
    out: Option<PathBuf>,
}

/// `kinefuse report`.
pub fn run(a: &ReportArgs) -> Result<()> {
    match a.inputs.as_slice() {
        [dir] if dir.is_dir() => html(dir, &a.truth, a.out.as_deref()),
        inputs => {
            if let Some(dir) = inputs.iter().find(|p| p.is_dir()) {
                bail!("{}: a run folder is reported alone (one folder per HTML report)", dir.display());
            }
            if a.out.is_some() || !a.truth.is_empty() {
                bail!("--out and --truth apply to a run folder; summary.json files are tabulated on stdout");
            }
            markdown(inputs)
        }
    }
}

fn html(dir: &Path, truth_args: &[PathBuf], out: Option<&Path>) -> Result<()> {
    let out = out.map_or_else(|| dir.join("report.html"), Path::to_path_buf);
    if !out.extension().is_some_and(|e| e.eq_ignore_ascii_case("html") || e.eq_ignore_ascii_case("htm")) {
        bail!("--out {}: the report is an HTML file (give a name ending in .html)", out.display());
    }
    let summary_path = dir.join("summary.json");
    let summary = if summary_path.is_file() { Some(kinefuse_report::read_summary(&summary_path)?) } else { None };
    let (truth, notes) = match summary.as_ref().map_or_else(|| live_run(dir), |s| Ok(Some(recorded_run(s))))? {
        Some(run) => truth_for_folder(&run, truth_args)?,
        None if truth_args.is_empty() => (None, Vec::new()),
        None => bail!(
            "--truth: {} has neither a summary.json (kinefuse estimate) nor a recorder.json (kinefuse run) naming \
             the estimator config whose [truth] rules map the reference columns",
            dir.display()
        ),
    };
    let options = ReportOptions { truth, notes };
    let w = kinefuse_report::write_report(dir, &options, &out)?;
    println!("wrote {} ({} plot panels, {:.0} kB)", out.display(), w.panels, w.bytes as f64 / 1e3);
    Ok(())
}

/// The reference of a run folder: `--truth` files (an error when they cannot be mapped), else the files
/// the summary lists, else the config's `[data] truth` (a note when those cannot be read).
/// What a run folder says about its estimator config and reference: `truth` `None` = not recorded (draw it
/// from the config's own references), empty = the run had none.
struct RunRefs {
    config: Option<PathBuf>,
    truth: Option<Vec<PathBuf>>,
}

/// An offline run's summary.json.
fn recorded_run(s: &kinefuse_report::Summary) -> RunRefs {
    RunRefs {
        config: s.config.as_deref().map(PathBuf::from),
        truth: s.truth.as_ref().map(|t| t.iter().map(PathBuf::from).collect()),
    }
}

/// A live run folder (the recorder's): recorder.json names the pipeline config, whose `[estimator]` names
/// the estimator config; the references are the pipeline's `[estimator] truth`, else the config's own.
fn live_run(dir: &Path) -> Result<Option<RunRefs>> {
    let path = dir.join("recorder.json");
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let Some(pipeline) = v["pipeline_config"].as_str() else { return Ok(None) };
    let pcfg = kinefuse_pipeline::config::PipelineConfig::load(Path::new(pipeline))
        .with_context(|| format!("the pipeline config named by {}", path.display()))?;
    let Some(est) = &pcfg.estimator else { return Ok(None) };
    let truth = (!est.truth.is_empty()).then(|| est.truth.iter().map(|p| pcfg.resolve(p)).collect());
    Ok(Some(RunRefs { config: Some(pcfg.resolve(&est.config)), truth }))
}

/// The reference of a run: `--truth` files mapped by the run's config, else the run's own references.
fn truth_for_folder(run: &RunRefs, truth_args: &[PathBuf]) -> Result<(Option<Truth>, Vec<String>)> {
    let Some(config) = &run.config else {
        if truth_args.is_empty() {
            return Ok((None, Vec::new()));
        }
        bail!("--truth: the run folder names no config, whose [truth] rules map the columns");
    };
    if !truth_args.is_empty() {
        let (r, names) = kinefuse_batch::reference::reference_from_files(config, truth_args)
            .with_context(|| format!("--truth with the run's config {}", config.display()))?;
        return Ok((Some(truth_from_reference(&r, &names)), Vec::new()));
    }
    if run.truth.as_ref().is_some_and(Vec::is_empty) {
        return Ok((None, Vec::new()));
    }
    let recorded = run.truth.clone().unwrap_or_default();
    match kinefuse_batch::reference::reference_from_files(config, &recorded) {
        Ok((r, _)) if r.is_empty() => Ok((None, Vec::new())),
        Ok((r, names)) => Ok((Some(truth_from_reference(&r, &names)), Vec::new())),
        Err(e) => Ok((None, vec![format!("no reference drawn: {e:#}")])),
    }
}

/// The report's reference from the batch one (joint names in state order).
pub fn truth_from_reference(r: &Reference, joint_names: &[String]) -> Truth {
    let mut t = Truth::default();
    let mut add_source = |s: &str| {
        let file = s.rsplit_once(':').map_or(s, |(f, _)| f).to_string();
        if !t.sources.contains(&file) {
            t.sources.push(file);
        }
    };
    for (j, name) in joint_names.iter().enumerate() {
        if let Some(Some(s)) = r.q.get(j) {
            add_source(&s.source);
            t.q.insert(name.clone(), TruthSeries { t_s: s.t_s.clone(), v: s.v.clone() });
        }
        if let Some(Some(s)) = r.tau.get(j) {
            add_source(&s.source);
            t.tau.insert(name.clone(), TruthSeries { t_s: s.t_s.clone(), v: s.v.clone() });
        }
    }
    t
}

/// The page `estimate --report` writes beside states.csv, with the reference the run was scored against.
pub fn write_beside(out_dir: &Path, reference: &Reference, joint_names: &[String]) -> Result<PathBuf> {
    let truth = (!reference.is_empty()).then(|| truth_from_reference(reference, joint_names));
    let path = out_dir.join("report.html");
    kinefuse_report::write_report(out_dir, &ReportOptions { truth, notes: Vec::new() }, &path)?;
    Ok(path)
}

/// The Markdown table of several runs' RMSDs (one header per distinct joint list).
fn markdown(summaries: &[PathBuf]) -> Result<()> {
    let mut rows = Vec::new();
    for p in summaries {
        let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
        let v: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?;
        let run = p.parent().map_or_else(|| p.display().to_string(), |d| d.display().to_string());
        let rmsd = v["rmsd"].as_array().cloned().unwrap_or_default();
        let joints: Vec<String> = rmsd.iter().map(|j| j["joint"].as_str().unwrap_or("?").to_string()).collect();
        let fmt = |x: &serde_json::Value| x.as_f64().map_or("-".to_string(), |v| format!("{v:.2}"));
        let q: Vec<String> = rmsd.iter().map(|j| fmt(&j["q_deg"])).collect();
        let t: Vec<String> = rmsd.iter().map(|j| fmt(&j["tau_nm"])).collect();
        let us = v["mean_step_us"].as_f64().unwrap_or(f64::NAN);
        rows.push((run, joints, q, t, us));
    }
    let mut last_joints: Option<Vec<String>> = None;
    for (run, joints, q, t, us) in rows {
        if last_joints.as_ref() != Some(&joints) {
            println!();
            let head: Vec<String> = joints.iter().map(|j| format!("{j} q° / τ N m")).collect();
            println!("| run | {} | µs/step |", head.join(" | "));
            println!("|---|{}---|", "---|".repeat(joints.len()));
            last_joints = Some(joints.clone());
        }
        let cells: Vec<String> = q.iter().zip(&t).map(|(a, b)| format!("{a} / {b}")).collect();
        println!("| {run} | {} | {us:.0} |", cells.join(" | "));
    }
    Ok(())
}
