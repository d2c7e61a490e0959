//! `kinefuse echo` on a producer's topic and `kinefuse view --imu` announce READY (the start-up handshake),
//! so a producer that waits for them as subscribers starts at once instead of after its READY timeout with
//! a warning (found by the tutorial).

use crate::common;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::time::{Duration, Instant};

use common::{PipelineToml, kinefuse, pendulum_estimator, pendulum_trial, prefix, temp_dir};

/// An IMU replay (as fast as possible) that waits for `wait` subscribers, and `more` (TOML sections).
fn pipeline(dir: &Path, tag: &str, mode: &str, wait: usize, more: &str) -> PathBuf {
    PipelineToml::new(&prefix(tag), mode).replay("imu", &pendulum_trial("imu.csv"), wait).raw(more).write(dir)
}

/// `kinefuse run` of the replay: it succeeds without the fallback warning, well within the READY timeout.
fn run_without_waiting(dir: &Path, p: &Path) -> Output {
    let t0 = Instant::now();
    let run = kinefuse(dir).args(["run"]).arg(p).output().unwrap();
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    assert!(!err.contains("announced READY"), "the producer waited for the observer's READY:\n{err}");
    assert!(t0.elapsed() < Duration::from_secs(10), "{:?}\n{err}", t0.elapsed());
    run
}

#[test]
fn echo_announces_itself_to_a_waiting_producer() {
    let dir = temp_dir("echo-ready");
    let p = pipeline(&dir, "echo-ready", "lossless", 1, "");
    let echo = kinefuse(&dir)
        .args(["echo", "imu", "-n", "8", "--pipeline"])
        .arg(&p)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    run_without_waiting(&dir, &p);
    let out = echo.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(String::from_utf8_lossy(&out.stdout).lines().count(), 8);
}

#[test]
fn view_with_imu_announces_itself_to_a_waiting_producer() {
    let dir = temp_dir("view-ready");
    // The viewer needs the estimator's model; the estimator announces itself, the viewer must too.
    let est = format!("[estimator]\nconfig = \"{}\"\n", pendulum_estimator().display());
    let p = pipeline(&dir, "view-ready", "live", 2, &est);
    let mut view = kinefuse(&dir)
        .args(["view", "--imu", "--port", "0", "--pipeline"])
        .arg(&p)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Its URL comes once the consumer's ports are open.
    let mut line = String::new();
    BufReader::new(view.stdout.take().unwrap()).read_line(&mut line).unwrap();
    assert!(line.contains("http://127.0.0.1:"), "{line}");
    let run = std::panic::catch_unwind(|| run_without_waiting(&dir, &p));
    let pid = view.id().to_string();
    let _ = std::process::Command::new("kill").args(["-TERM", &pid]).status();
    let _ = view.wait();
    run.unwrap();
}
