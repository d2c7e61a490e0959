//! Diagnostics through `tracing`: `-q` keeps errors only, `-v` adds debug lines, `RUST_LOG` sets levels,
//! and in `kinefuse run` every service line starts with the service's name and pid (the pid the launcher
//! reports for it), also with the flags forwarded to the services.

use crate::common;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;

use common::{PipelineToml, kinefuse, pendulum_estimator, pendulum_trial, prefix, repo, temp_dir};

fn text_capture() -> PathBuf {
    repo().join("crates/protocols/tests/fixtures/mpu6050-capture.txt")
}

fn stderr(o: &Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

#[test]
fn quiet_keeps_errors_only_and_rust_log_sets_the_level() {
    let dir = temp_dir("log-decode");
    let decode = |pre: &[&str], env: Option<&str>| {
        let mut c = kinefuse(&dir);
        c.env_remove("RUST_LOG").args(pre).args(["decode", "--protocol", "text"]).arg(text_capture());
        if let Some(v) = env {
            c.env("RUST_LOG", v);
        }
        c.output().unwrap()
    };
    let normal = stderr(&decode(&[], None));
    assert!(normal.lines().any(|l| l.starts_with("kinefuse: frames decoded 3")), "{normal}");
    assert!(normal.lines().any(|l| l.starts_with("kinefuse: warning: last problem: ")), "{normal}");
    let out = decode(&["-q"], None);
    assert_eq!(stderr(&out), "", "-q leaves warnings and info out");
    assert_eq!(String::from_utf8_lossy(&out.stdout).lines().count(), 4, "the CSV is the product: kept");
    let warn = stderr(&decode(&[], Some("warn")));
    assert!(!warn.contains("frames decoded") && warn.contains("warning: last problem"), "{warn}");
    let flag_wins = stderr(&decode(&["-q"], Some("debug")));
    assert_eq!(flag_wins, "", "an explicit -q wins over RUST_LOG's level");
    let failed = kinefuse(&dir).args(["-q", "decode", "--protocol", "xbus", "/nonexistent.bin"]).output().unwrap();
    let err = String::from_utf8_lossy(&failed.stderr);
    assert!(!failed.status.success() && err.starts_with("kinefuse: error: reading capture /nonexistent.bin"), "{err}");
}

/// A lossless replay of the first 300 rows of the pendulum trial with one IMU name misspelt (the estimator
/// warns about it).
fn pipeline(dir: &Path) -> PathBuf {
    let imu = std::fs::read_to_string(pendulum_trial("imu.csv")).unwrap();
    let mut lines = imu.lines();
    let head = lines.next().unwrap().replace("imu_upper_", "imu_uper_");
    let rows: Vec<&str> = lines.take(300).collect();
    std::fs::write(dir.join("imu.csv"), format!("{head}\n{}\n", rows.join("\n"))).unwrap();
    PipelineToml::lossless(&prefix("logging"))
        .replay("imu", &dir.join("imu.csv"), 2)
        .estimator(&pendulum_estimator())
        .recorder(&dir.join("rec"))
        .write(dir)
}

/// The pids the launcher reported: `kinefuse run: started <name> (pid <n>)`.
fn started(log: &str) -> BTreeMap<String, u32> {
    let pid = |rest: &str| rest.trim_start_matches("(pid ").trim_end_matches(')').parse().ok();
    log.lines()
        .filter_map(|l| l.strip_prefix("kinefuse run: started "))
        .filter_map(|l| l.split_once(' ').and_then(|(name, rest)| Some((name.to_string(), pid(rest)?))))
        .collect()
}

#[test]
fn service_lines_name_service_and_pid_and_follow_the_flags() {
    let dir = temp_dir("log-run");
    let p = pipeline(&dir);
    let run = |flag: &str| {
        let out = kinefuse(&dir).env_remove("RUST_LOG").args(["run", flag]).arg(&p).output().unwrap();
        stderr(&out)
    };
    let verbose = run("-v");
    let pids = started(&verbose);
    assert_eq!(pids.len(), 3, "{verbose}");
    let est = format!("kinefuse-estimator[{}]: ", pids["kinefuse-estimator"]);
    let step = format!("{est}debug: kinefuse_estimator_service::node: estimate seq=0 t_s=");
    assert!(verbose.lines().any(|l| l.starts_with(&step)), "no per-step debug line {step:?}:\n{verbose}");
    let warned = format!("{est}warning: samples of IMU 'imu_uper' are ignored");
    assert!(verbose.lines().any(|l| l.starts_with(&warned)), "{verbose}");
    let imu = format!("kinefuse-imu-acquisition[{}]: published 1200 samples", pids["kinefuse-imu-acquisition"]);
    assert!(verbose.lines().any(|l| l.starts_with(&imu)), "{verbose}");
    for l in verbose.lines() {
        let named = l.starts_with("kinefuse run: ")
            || pids.iter().any(|(name, pid)| l.starts_with(&format!("{name}[{pid}]: ")));
        assert!(named, "a line without its service and pid: {l:?}");
    }
    assert_eq!(run("-q"), "", "-q reaches the services: no warning, no lifecycle line");
}
