//! Issue #15, one front-end per service: `kinefuse service <name> …` and the `kinefuse-<name>` binary run
//! the same `Args` and `main_with` of the service's library, so on the same input they print the same
//! stdout and stderr, byte for byte, after masking what differs from run to run:
//! * the pid in `kinefuse-<name>[<pid>]:` (→ `[PID]`);
//! * timing numbers: every number with a decimal point (durations, waits, rates such as `498690.0 rows/s`)
//!   and every number whose next word is a rate or a per-step time (`1994760 samples/s`, `80 µs/step`),
//!   each → `T`. Counts (samples, frames, estimates, sequence numbers) stay as they are.
//!
//! Per service, on the bundled TCMA pendulum trial in lossless mode, each run on its own iceoryx2 prefix
//! (with the test's pid):
//! * imu-acquisition and mocap-ingest replay alone (`wait-for-subscribers = 0`);
//! * the recorder records an IMU replay (`kinefuse service imu-acquisition -q`, waiting for it);
//! * the estimator runs on an IMU and a marker replay (both `kinefuse service … -q`, waiting for it);
//! * the viewer serves until stopped, so only its `--help` is compared (as for every service above too),
//!   and the error of a missing `--pipeline`;
//! * the tunnel needs a second host: its `--help`, and its error without `--host`.
//!
//! The service binaries are not kinefuse-cli's: they are looked up beside the `kinefuse` binary (where
//! `cargo test --workspace` or `cargo build` puts them); a test whose binary is missing says so and passes.
#![allow(clippy::unwrap_used)]

use crate::common;
use common::{repo, temp_dir};

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

/// The `kinefuse-<name>` binary beside `kinefuse`, if built.
fn service_binary(name: &str) -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_BIN_EXE_kinefuse")).parent().unwrap();
    let bin = dir.join(format!("kinefuse-{name}"));
    if bin.exists() {
        Some(bin)
    } else {
        eprintln!(
            "skipped: {} is not built (cargo build -p <its crate>, or cargo test --workspace, builds it)",
            bin.display()
        );
        None
    }
}

/// The two front-ends of service `name`: its binary, then `kinefuse service <name>`.
fn front_ends(name: &str) -> Option<[Command; 2]> {
    let bin = service_binary(name)?;
    let mut inproc = Command::new(env!("CARGO_BIN_EXE_kinefuse"));
    inproc.args(["service", name]);
    Some([Command::new(bin), inproc])
}

/// The same environment for every run: no colour, no `RUST_LOG`, no launcher variables.
fn plain(c: &mut Command) -> &mut Command {
    c.env("NO_COLOR", "1")
        .env_remove("RUST_LOG")
        .env_remove(kinefuse_pipeline::driver::RESTART_COUNT_ENV)
        .env_remove(kinefuse_pipeline::driver::RESUME_FILE_ENV)
        .env_remove(kinefuse_pipeline::config::CHECKPOINT_FILE_ENV)
}

/// `kinefuse service <name> <args>` (a peer), quiet, with its output dropped.
fn peer(name: &str, pipeline: &Path) -> Child {
    plain(&mut Command::new(env!("CARGO_BIN_EXE_kinefuse")))
        .args(["service", name, "-q", "--pipeline"])
        .arg(pipeline)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// `kinefuse-<name>[<pid>]:` → `kinefuse-<name>[PID]:`.
fn mask_pid(line: &str) -> String {
    let (Some(open), Some(close)) = (line.find('['), line.find("]:")) else { return line.to_string() };
    if open < close && line[open + 1..close].bytes().all(|b| b.is_ascii_digit()) && close > open + 1 {
        format!("{}[PID]{}", &line[..open], &line[close + 1..])
    } else {
        line.to_string()
    }
}

/// Timing numbers → `T` (see the module docs): a number with a decimal point, or one whose next word is a
/// rate or per-step time (ends in `/s` or `/step`, after trailing punctuation).
fn mask_timing(line: &str) -> String {
    let b = line.as_bytes();
    let mut out = String::new();
    let mut i = 0;
    while i < b.len() {
        let starts_number =
            b[i].is_ascii_digit() && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'));
        if !starts_number {
            let c = line[i..].chars().next().unwrap();
            out.push(c);
            i += c.len_utf8();
            continue;
        }
        let mut j = i;
        while j < b.len() && (b[j].is_ascii_digit() || (b[j] == b'.' && j + 1 < b.len() && b[j + 1].is_ascii_digit())) {
            j += 1;
        }
        let number = &line[i..j];
        let next_word = line[j..].trim_start_matches(' ').split(' ').next().unwrap_or("");
        let next_word = next_word.trim_end_matches([',', ';', ')', ':']);
        let timing = number.contains('.') || next_word.ends_with("/s") || next_word.ends_with("/step");
        out.push_str(if timing { "T" } else { number });
        i = j;
    }
    out
}

fn masked(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).lines().map(|l| mask_timing(&mask_pid(l)) + "\n").collect()
}

/// The two runs print the same (masked) stdout and stderr, and exit alike.
fn assert_same(what: &str, a: &Output, b: &Output) {
    let (out_a, out_b) = (masked(&a.stdout), masked(&b.stdout));
    let (err_a, err_b) = (masked(&a.stderr), masked(&b.stderr));
    println!("{what}, binary:\n{out_a}{err_a}{what}, kinefuse service:\n{out_b}{err_b}");
    assert_eq!(a.status.code(), b.status.code(), "{what}: exit statuses differ");
    assert_eq!(out_a, out_b, "{what}: stdout differs");
    assert_eq!(err_a, err_b, "{what}: stderr differs");
}

/// `--help`, and the error without arguments, of both front-ends of `name`: identical, unmasked.
fn assert_same_help(name: &str) {
    for args in [&["--help"][..], &[][..]] {
        let Some([mut bin, mut inproc]) = front_ends(name) else { return };
        let a = plain(&mut bin).args(args).output().unwrap();
        let b = plain(&mut inproc).args(args).output().unwrap();
        let what = format!("{name} {args:?}");
        assert_eq!(a.status.code(), b.status.code(), "{what}: exit statuses differ");
        assert_eq!(String::from_utf8_lossy(&a.stdout), String::from_utf8_lossy(&b.stdout), "{what}: stdout differs");
        assert_eq!(String::from_utf8_lossy(&a.stderr), String::from_utf8_lossy(&b.stderr), "{what}: stderr differs");
        assert!(!a.stdout.is_empty() || !a.stderr.is_empty(), "{what}: printed nothing");
    }
}

/// A pipeline config on the pendulum trial: `sections` are among `imu`, `mocap`, `estimator`, `recorder`.
fn pipeline(dir: &Path, tag: &str, sections: &[&str], subscribers: usize) -> PathBuf {
    let r = repo();
    let trial = r.join("data/tcma/trials/pendulum_T1");
    let mut text = format!("prefix = \"kinefuse/test-frontends-{tag}-{}\"\nmode = \"lossless\"\n", std::process::id());
    for s in sections {
        text += &match *s {
            "imu" => format!(
                "[imu]\nsource = \"replay\"\nfile = \"{}\"\nwait-for-subscribers = {subscribers}\n",
                trial.join("imu.csv").display()
            ),
            "mocap" => format!(
                "[mocap]\nsource = \"replay\"\nfile = \"{}\"\nwait-for-subscribers = {subscribers}\n",
                trial.join("markers.trc").display()
            ),
            "estimator" => {
                format!("[estimator]\nconfig = \"{}\"\n", r.join("config/pipeline/pendulum-estimator.toml").display())
            }
            "recorder" => format!("[recorder]\nout = \"{}\"\n", dir.join("rec").display()),
            other => panic!("no section {other}"),
        };
    }
    let p = dir.join(format!("{tag}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

/// Runs both front-ends of `name` on `pipeline`, each with `peers` (`kinefuse service <peer>`) started
/// after it, and compares their output.
fn compare_runs(name: &str, pipeline: &Path, peers: &[&str]) {
    assert_same_help(name);
    let Some(runs) = front_ends(name) else { return };
    let outputs = runs.map(|mut c| {
        let child = plain(&mut c)
            .arg("--pipeline")
            .arg(pipeline)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let peers: Vec<Child> = peers.iter().map(|p| peer(p, pipeline)).collect();
        let out = child.wait_with_output().unwrap();
        for mut p in peers {
            assert!(p.wait().unwrap().success(), "a peer of {name} failed");
        }
        out
    });
    assert!(outputs[0].status.success(), "kinefuse-{name} failed: {}", masked(&outputs[0].stderr));
    assert_same(name, &outputs[0], &outputs[1]);
}

#[test]
fn imu_acquisition_replay_prints_the_same_from_both_front_ends() {
    let dir = temp_dir("frontends-imu");
    let p = pipeline(&dir, "imu", &["imu"], 0);
    compare_runs("imu-acquisition", &p, &[]);
}

#[test]
fn mocap_ingest_replay_prints_the_same_from_both_front_ends() {
    let dir = temp_dir("frontends-mocap");
    let p = pipeline(&dir, "mocap", &["mocap"], 0);
    compare_runs("mocap-ingest", &p, &[]);
}

#[test]
fn recorder_prints_the_same_summary_from_both_front_ends() {
    let dir = temp_dir("frontends-recorder");
    let p = pipeline(&dir, "recorder", &["imu", "recorder"], 1);
    compare_runs("recorder", &p, &["imu-acquisition"]);
}

#[test]
fn estimator_prints_the_same_stats_from_both_front_ends() {
    let dir = temp_dir("frontends-estimator");
    let p = pipeline(&dir, "estimator", &["imu", "mocap", "estimator"], 1);
    compare_runs("estimator", &p, &["imu-acquisition", "mocap-ingest"]);
}

#[test]
fn viewer_help_is_the_same_from_both_front_ends() {
    assert_same_help("viewer");
}

/// The tunnel joins hosts, which a test on one machine cannot stand for here (`scripts/two_hosts.sh` does,
/// in network namespaces): its help and its refusal without `--host` are compared.
#[test]
fn tunnel_help_and_its_missing_host_error_are_the_same_from_both_front_ends() {
    assert_same_help("tunnel");
    let p = repo().join("config/pipeline/kuka-two-hosts.toml");
    let Some([mut bin, mut inproc]) = front_ends("tunnel") else { return };
    let [a, b] = [&mut bin, &mut inproc].map(|c| plain(c).arg("--pipeline").arg(&p).output().unwrap());
    assert_eq!(a.status.code(), Some(1), "no --host: a failure exit");
    assert_eq!(a.status.code(), b.status.code(), "exit statuses differ");
    let (ea, eb) = (mask_pid(&String::from_utf8_lossy(&a.stderr)), mask_pid(&String::from_utf8_lossy(&b.stderr)));
    assert_eq!(ea, eb, "stderr differs");
    assert!(ea.contains("needs --host <name>"), "{ea}");
    assert_eq!(a.stdout, b.stdout, "stdout differs");
}

#[test]
fn the_masks_hide_pids_and_timings_only() {
    assert_eq!(mask_pid("kinefuse-recorder[123]: imu: 5 messages"), "kinefuse-recorder[PID]: imu: 5 messages");
    assert_eq!(mask_pid("kinefuse-recorder[x]: a"), "kinefuse-recorder[x]: a");
    assert_eq!(
        mask_timing("published 4096 samples (1024 rows × 4 IMUs) in 0.002 s (1994760 samples/s, 498690.0 rows/s)"),
        "published 4096 samples (1024 rows × 4 IMUs) in T s (T samples/s, T rows/s)"
    );
    assert_eq!(mask_timing("1011 estimates, 80 µs/step; imu_2 0 gaps"), "1011 estimates, T µs/step; imu_2 0 gaps");
}
