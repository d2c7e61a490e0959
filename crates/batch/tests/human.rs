//! The 38-DoF OpenSim human (`data/human_opensim`, 17 IMUs, exact ground truth from OpenSim) through the
//! shipped config `config/human/human38-imu.toml`, IMU signals only, over the first seconds of the trial
//! (debug build, CI time). Bounds of issue #13 for the filter: every rotational coordinate except the yaw
//! gauge `pelvis_rotation` ≤ 1.0° RMSD, every joint torque outside the pelvis ≤ 1.0 N m, the three pelvis
//! residual forces ≤ 15 N (2 % of the body weight). The pelvis translations are gauges with IMUs alone:
//! they are reported, not bounded.
#![allow(clippy::unwrap_used)]

mod common;

use common::repo;
use kinefuse_batch::run::{EstimateOptions, estimate};
use kinefuse_epochs::Window;
use kinefuse_estimator::StepStatus;

const SECONDS: f64 = 2.0;

#[test]
fn human38_imu_only_meets_the_accuracy_bounds_over_the_first_seconds() {
    let opts = EstimateOptions { window: Window { start_s: None, end_s: Some(SECONDS) }, ..EstimateOptions::default() };
    let o = estimate(&repo("config/human/human38-imu.toml"), &opts, &mut |_, _| {}).unwrap();
    assert_eq!(o.built.setup.nv(), 38);
    for rep in &o.result.reports {
        assert!(!rep.status.has(StepStatus::UPDATE_SKIPPED), "update skipped at t = {} s", rep.t_s);
    }
    let steps = o.result.t_s.len();
    assert!(steps as f64 >= SECONDS * 100.0 - 1.0, "{steps} steps for {SECONDS} s at 100 Hz");
    let m = o.rmsd.as_ref().unwrap();
    let model = &o.built.setup.model;
    let mut failures = vec![];
    for (k, name) in model.velocity_names().iter().enumerate() {
        let (q, tau) = (m.q_deg[k].unwrap(), m.tau_nm[k].unwrap());
        println!(
            "{name:22} q {q:7.3} {}  tau {tau:7.3} {}",
            if k < 3 { "m  " } else { "deg" },
            if k < 3 { "N" } else { "N m" }
        );
        let translation = name.starts_with("pelvis_t") && name.len() == 9;
        let pelvis = name.starts_with("pelvis_");
        if !translation && name != "pelvis_rotation" && q > 1.0 {
            failures.push(format!("{name}: q RMSD {q:.3}° > 1.0°"));
        }
        if translation && tau > 15.0 {
            failures.push(format!("{name}: residual force RMSD {tau:.2} N > 15 N"));
        }
        if !pelvis && tau > 1.0 {
            failures.push(format!("{name}: torque RMSD {tau:.3} N m > 1.0 N m"));
        }
    }
    assert!(failures.is_empty(), "human38 IMU-only over {SECONDS} s:\n{}", failures.join("\n"));
}

/// `config/human/human38-imu.toml` with absolute data paths and `edit` applied, written into `dir`.
fn human_config(dir: &common::TempDir, name: &str, edit: impl Fn(String) -> String) -> std::path::PathBuf {
    let text = std::fs::read_to_string(repo("config/human/human38-imu.toml")).unwrap();
    dir.write(name, &edit(kinefuse_test_support::paths::absolute_data_paths(&text)))
}

fn first_seconds(seconds: f64) -> EstimateOptions {
    EstimateOptions { window: Window { start_s: None, end_s: Some(seconds) }, ..EstimateOptions::default() }
}

/// From the neutral pose with a wide prior (the trial starts 36–68° away in several joints) the first
/// Gauss–Newton steps overshoot and the prediction overflows within three steps; with `[filter]
/// line-search` the first steps are shortened and the filter runs on (docs/results.md, human section).
#[test]
fn step_control_keeps_a_wide_prior_start_finite() {
    let dir = common::TempDir::new("human_line_search");
    let neutral = |ls: bool| {
        move |t: String| {
            let zeros = format!("[{}]", vec!["0.0"; 38].join(", "));
            let mut out = String::new();
            for line in t.lines() {
                let line = if line == "q-from-truth = true" {
                    format!("q-rad = {zeros}")
                } else if line.starts_with("qd-radps = ") {
                    format!("qd-radps = {zeros}")
                } else if line.starts_with("p0 = { q = 1e-6, qd = 1e-4") {
                    line.replace("q = 1e-6, qd = 1e-4", "q = 0.01, qd = 0.01")
                } else if line.starts_with("iterations = ") {
                    format!("{line}\nline-search = {ls}")
                } else {
                    line.to_string()
                };
                out.push_str(&line);
                out.push('\n');
            }
            out
        }
    };
    let plain = estimate(&human_config(&dir, "plain.toml", neutral(false)), &first_seconds(0.2), &mut |_, _| {});
    let Err(e) = plain else { panic!("the plain filter should fail from this start") };
    let e = e.to_string();
    assert!(e.contains("non-finite"), "{e}");
    let o = estimate(&human_config(&dir, "ls.toml", neutral(true)), &first_seconds(0.2), &mut |_, _| {}).unwrap();
    assert_eq!(o.result.t_s.len(), 21);
    assert!(o.result.x.iter().flatten().all(|v| v.is_finite()));
    let shortened = o.result.reports.iter().filter(|r| r.status.has(StepStatus::STEP_SHORTENED)).count();
    assert!(shortened >= 1, "no step was shortened");
}

/// Near the solution the full Gauss–Newton step always lowers the cost: with step control on, the shipped
/// config's estimates are the same bits.
#[test]
fn step_control_changes_nothing_near_the_solution() {
    let dir = common::TempDir::new("human_line_search_same");
    let on =
        human_config(&dir, "on.toml", |t| t.replace("\niterations = 2\n", "\niterations = 2\nline-search = true\n"));
    let a = estimate(&on, &first_seconds(0.5), &mut |_, _| {}).unwrap();
    let b = estimate(&repo("config/human/human38-imu.toml"), &first_seconds(0.5), &mut |_, _| {}).unwrap();
    assert!(a.built.setup.options.line_search && !b.built.setup.options.line_search);
    // The search ran on every step (the neutral-start test above shows it shortening steps of this
    // model); here it never had to.
    assert!(a.result.reports.iter().all(|r| !r.status.has(StepStatus::STEP_SHORTENED)));
    assert!(!a.result.x.is_empty());
    assert_eq!(a.result.x.len(), b.result.x.len());
    for (x, y) in a.result.x.iter().zip(&b.result.x) {
        assert!(common::same_bits(x, y));
    }
}

/// With markers and the continuous τ walk (`config/human/human38-imu-markers.toml`), the RTS smoother
/// lowers every joint torque and pelvis residual force of the filter over the first seconds, and the
/// largest angle error. With the held τ walk the smoother was pulled half a sample late and raised 26 of
/// the 38 torque RMSDs over the same 2 s (28 over the whole trial: docs/results.md, human section).
#[test]
fn human38_with_markers_the_smoother_lowers_every_torque() {
    let opts = EstimateOptions { smooth: true, ..first_seconds(SECONDS) };
    let o = estimate(&repo("config/human/human38-imu-markers.toml"), &opts, &mut |_, _| {}).unwrap();
    let (smoothed, filter) = (o.rmsd.as_ref().unwrap(), o.filter_rmsd.as_ref().unwrap());
    let names = o.built.setup.model.velocity_names();
    let higher: Vec<String> = (0..names.len())
        .filter_map(|k| {
            let (s, f) = (smoothed.tau_nm[k].unwrap(), filter.tau_nm[k].unwrap());
            (s > f).then(|| format!("{}: smoothed {s:.3} > filter {f:.3}", names[k]))
        })
        .collect();
    assert!(higher.is_empty(), "torques the smoother raised:\n{}", higher.join("\n"));
    let worst = |r: &kinefuse_batch::reference::Rmsd| (3..names.len()).map(|k| r.q_deg[k].unwrap()).fold(0.0, f64::max);
    assert!(worst(smoothed) < worst(filter), "largest angle: smoothed {} vs filter {}", worst(smoothed), worst(filter));
    assert!(worst(filter) <= 0.3, "filter's largest angle {}° over the first {SECONDS} s", worst(filter));
}
