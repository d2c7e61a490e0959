//! Supervision by `kinefuse run`: each service is killed with SIGKILL in turn during a paced live replay of
//! the bundled pendulum trial. With `restart = "on-failure"` the killed service comes back (the others keep
//! their pid), the run completes and the recorder's logs stay readable; without a restart policy the
//! launcher stops the rest cleanly and exits non-zero; SIGTERM to the launcher stops everything cleanly.
//!
//! Robust on a loaded machine: every wait polls a condition with a generous deadline, no fixed sleeps.
#![allow(clippy::unwrap_used)]

mod common;
use common::{PipelineToml, pendulum_estimator, pendulum_trial, prefix, repo, temp_dir};
use kinefuse_test_support::paths::toml_path;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A pipeline at `speed` × real time in live mode; `restart` for every service when set.
fn write_pipeline(dir: &Path, tag: &str, speed: f64, restart: bool) -> PathBuf {
    let timing = format!("{{ speed = {speed} }}");
    let mut p = PipelineToml::new(&prefix(tag), "live")
        .replay_timed("imu", &pendulum_trial("imu.csv"), &timing, 2)
        .replay_timed("mocap", &pendulum_trial("markers.trc"), &timing, 2)
        .estimator(&pendulum_estimator())
        .key("max-wait-s", 0.5)
        .recorder(&dir.join("rec"))
        .key("flush-interval-s", 0.05);
    if restart {
        for s in ["imu-acquisition", "mocap-ingest", "estimator", "recorder"] {
            p = p.raw(&format!(
                "[services.{s}]\nrestart = \"on-failure\"\nmax-restarts = 2\nbackoff-s = 0.1\nstop-timeout-s = 10\n"
            ));
        }
    }
    p.write(dir)
}

/// A running `kinefuse run` whose stderr is collected line by line.
struct Run {
    child: Child,
    lines: Arc<Mutex<Vec<String>>>,
}

impl Run {
    fn start(dir: &Path, pipeline: &Path) -> Self {
        let empty = dir.join("no-service-binaries");
        std::fs::create_dir_all(&empty).unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_kinefuse"))
            .env("KINEFUSE_BIN_DIR", empty)
            .arg("run")
            .arg(pipeline)
            .arg("--out")
            .arg(dir.join("rec"))
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let lines = Arc::new(Mutex::new(Vec::new()));
        let err = child.stderr.take().unwrap();
        let l = Arc::clone(&lines);
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                l.lock().unwrap().push(line);
            }
        });
        Self { child, lines }
    }

    fn text(&self) -> String {
        self.lines.lock().unwrap().join("\n")
    }

    /// Waits until `cond(stderr lines)` holds (panics after `timeout` with the log).
    fn wait_for(&self, what: &str, timeout: Duration, cond: impl Fn(&[String]) -> bool) {
        let end = Instant::now() + timeout;
        while !cond(&self.lines.lock().unwrap()) {
            assert!(Instant::now() < end, "timed out waiting for {what}; launcher log:\n{}", self.text());
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The pids the launcher reported per service (latest start last).
    fn pids(&self) -> BTreeMap<String, Vec<u32>> {
        let mut m: BTreeMap<String, Vec<u32>> = BTreeMap::new();
        for l in self.lines.lock().unwrap().iter() {
            // The services share the launcher's stderr: a line of theirs without its newline yet can precede
            // the launcher's (whole) line.
            let Some(at) = l.find("kinefuse run: ") else { continue };
            let rest = &l[at + "kinefuse run: ".len()..];
            let rest = rest.strip_prefix("started ").or_else(|| rest.strip_prefix("restarted "));
            let Some(rest) = rest else { continue };
            let mut it = rest.split_whitespace();
            let (Some(name), Some(pid)) = (it.next(), it.next()) else { continue };
            let pid: u32 =
                pid.trim_start_matches("(pid").trim_matches(|c: char| !c.is_ascii_digit()).parse().unwrap_or(0);
            let pid = if pid == 0 {
                it.next().and_then(|p| p.trim_matches(|c: char| !c.is_ascii_digit()).parse().ok()).unwrap_or(0)
            } else {
                pid
            };
            m.entry(name.to_string()).or_default().push(pid);
        }
        m
    }

    fn wait(mut self, timeout: Duration) -> (std::process::ExitStatus, String) {
        let end = Instant::now() + timeout;
        loop {
            if let Some(st) = self.child.try_wait().unwrap() {
                // Let the reader thread take the last lines.
                std::thread::sleep(Duration::from_millis(100));
                return (st, self.text());
            }
            if Instant::now() > end {
                let _ = self.child.kill();
                panic!("kinefuse run did not finish in {timeout:?}; log:\n{}", self.text());
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// `kill -<sig> <pid>`; true when the signal was delivered (`-0`: the process exists).
fn signal(pid: u32, sig: &str) -> bool {
    Command::new("kill").arg(format!("-{sig}")).arg(pid.to_string()).stderr(Stdio::null()).status().unwrap().success()
}

/// Waits until the recorder has flushed estimates (the log grows past its header) — the pipeline is flowing.
fn wait_until_flowing(run: &Run, dir: &Path) {
    let mcap = dir.join("rec/pipeline.mcap");
    let end = Instant::now() + Duration::from_secs(20);
    while std::fs::metadata(&mcap).map(|m| m.len()).unwrap_or(0) < 200_000 {
        assert!(Instant::now() < end, "the pipeline never started flowing; log:\n{}", run.text());
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Messages of an MCAP prefix read leniently (no footer needed), per topic.
fn mcap_counts(path: &Path) -> BTreeMap<String, usize> {
    let bytes = std::fs::read(path).unwrap();
    let opts = mcap::sans_io::LinearReaderOptions::default().with_skip_end_magic(true);
    let mut m = BTreeMap::new();
    for msg in mcap::io::MessageReader::new_with_options(&bytes[..], opts) {
        let Ok(msg) = msg else { break };
        *m.entry(msg.channel.topic.clone()).or_insert(0) += 1;
    }
    m
}

fn kill_and_restart(service: &str, tag: &str) {
    let dir = temp_dir(tag);
    let pipeline = write_pipeline(&dir, tag, 1.5, true);
    let run = Run::start(&dir, &pipeline);
    run.wait_for("all services started", Duration::from_secs(20), |l| {
        l.iter().filter(|l| l.contains("kinefuse run: started")).count() == 4
    });
    wait_until_flowing(&run, &dir);
    let before = run.pids();
    let victim = *before[service].last().unwrap();
    assert!(signal(victim, "KILL"));
    run.wait_for(&format!("{service} restarted"), Duration::from_secs(20), |l| {
        l.iter().any(|l| l.contains(&format!("restarted {service}")))
    });
    let (st, log) = run.wait(Duration::from_secs(60));
    assert!(st.success(), "kinefuse run failed after a restart of {service}: {st}\n{log}");
    assert!(log.contains(&format!("{service} exited (signal: 9")), "{log}");
    // The others kept running: started once, never restarted.
    let after = Run::pids_of(&log);
    for (name, pids) in &after {
        if name != service {
            assert_eq!(pids.len(), 1, "{name} was restarted too:\n{log}");
        } else {
            assert_eq!(pids.len(), 2, "{log}");
        }
    }
    let rec = dir.join("rec");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rec.join("recorder.json")).unwrap()).unwrap();
    assert_eq!(summary["ended_by"].as_str(), Some("end-of-stream"), "{summary}\n{log}");
    let counts = mcap_counts(&rec.join("pipeline.mcap"));
    assert!(counts.get("estimate").copied().unwrap_or(0) > 50, "{counts:?}\n{log}");
    if service == "kinefuse-imu-acquisition" {
        // The restarted replay resumed the clock (skipping what was due while it was down), and the
        // estimator bridged the silence by prediction.
        assert!(log.contains("resumed after a restart"), "{log}");
    }
    if service == "kinefuse-recorder" {
        // The killed recorder's log is kept and readable up to its last flush.
        let part = mcap_counts(&rec.join("pipeline.part1.mcap"));
        assert!(part.get("imu").copied().unwrap_or(0) > 100, "{part:?}");
    }
    // Estimates stay finite whatever happened.
    let states = kinefuse_io::read_csv_table(&rec.join("states.csv")).unwrap();
    for (name, col) in states.names.iter().zip(&states.columns) {
        if name.starts_with("q") || name.starts_with("tau") {
            assert!(col.iter().all(|v| v.is_finite()), "{name} has non-finite values");
        }
    }
}

impl Run {
    fn pids_of(log: &str) -> BTreeMap<String, Vec<u32>> {
        let r = Run { child: Command::new("true").spawn().unwrap(), lines: Arc::new(Mutex::new(Vec::new())) };
        r.lines.lock().unwrap().extend(log.lines().map(str::to_string));
        let m = r.pids();
        let mut c = r.child;
        let _ = c.wait();
        m
    }
}

#[test]
fn killed_imu_acquisition_is_restarted_and_resumes() {
    kill_and_restart("kinefuse-imu-acquisition", "kill-imu");
}

#[test]
fn killed_mocap_ingest_is_restarted() {
    kill_and_restart("kinefuse-mocap-ingest", "kill-mocap");
}

#[test]
fn killed_estimator_is_restarted() {
    kill_and_restart("kinefuse-estimator", "kill-est");
}

#[test]
fn killed_recorder_is_restarted_and_its_log_stays_readable() {
    kill_and_restart("kinefuse-recorder", "kill-rec");
}

#[test]
fn without_restart_a_killed_service_stops_the_pipeline_cleanly() {
    let dir = temp_dir("kill-norestart");
    let pipeline = write_pipeline(&dir, "kill-norestart", 1.5, false);
    let run = Run::start(&dir, &pipeline);
    run.wait_for("all services started", Duration::from_secs(20), |l| {
        l.iter().filter(|l| l.contains("kinefuse run: started")).count() == 4
    });
    wait_until_flowing(&run, &dir);
    let victim = *run.pids()["kinefuse-estimator"].last().unwrap();
    assert!(signal(victim, "KILL"));
    let (st, log) = run.wait(Duration::from_secs(40));
    assert!(!st.success(), "{log}");
    assert!(log.contains("kinefuse-estimator failed (signal: 9"), "{log}");
    assert!(log.contains("kinefuse-recorder stopped"), "{log}");
    // The recorder was stopped by SIGTERM: complete files.
    let rec = dir.join("rec");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rec.join("recorder.json")).unwrap()).unwrap();
    assert_eq!(summary["ended_by"].as_str(), Some("signal"), "{summary}");
    let bytes = std::fs::read(rec.join("pipeline.mcap")).unwrap();
    assert!(mcap::MessageStream::new(&bytes).unwrap().all(|m| m.is_ok()), "the MCAP is not complete");
}

#[test]
fn sigterm_to_the_launcher_stops_every_service() {
    let dir = temp_dir("sigterm");
    let pipeline = write_pipeline(&dir, "sigterm", 1.0, false);
    let run = Run::start(&dir, &pipeline);
    run.wait_for("all services started", Duration::from_secs(20), |l| {
        l.iter().filter(|l| l.contains("kinefuse run: started")).count() == 4
    });
    wait_until_flowing(&run, &dir);
    let pids = run.pids();
    assert!(signal(run.child.id(), "TERM"));
    let (st, log) = run.wait(Duration::from_secs(30));
    assert!(!st.success(), "{log}");
    assert!(log.contains("SIGINT/SIGTERM received"), "{log}");
    for (name, p) in pids {
        assert!(!signal(p[0], "0"), "{name} still alive\n{log}");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("rec/recorder.json")).unwrap()).unwrap();
    // A clean stop: the recorder either got the signal itself, or the producers (stopped first) ended their
    // streams and it finished on their end-of-stream — which one depends on how the children are scheduled.
    let ended = summary["ended_by"].as_str();
    assert!(matches!(ended, Some("signal" | "end-of-stream")), "{summary}");
}

/// The newest estimate time in a streamed `states.csv` (0 before the first flushed row).
fn last_time_s(states: &Path) -> f64 {
    let text = std::fs::read_to_string(states).unwrap_or_default();
    let whole = text.rfind('\n').map_or("", |e| &text[..e]);
    whole.lines().last().and_then(|l| l.split(',').next()).and_then(|t| t.parse().ok()).unwrap_or(0.0)
}

/// Issue #16's measure: kill −9 of the estimator during a real-time live replay of the bundled KUKA trial,
/// IMU only (`config/tcma/kuka-imu.toml`). The restarted estimator resumes from its checkpoint: at most
/// 0.5 s of estimates are missing, and over the 2 s after the restart every joint angle is within 0.5° RMS
/// and every torque within 1 N m RMS of an uninterrupted offline run of the same config.
#[test]
fn killed_estimator_resumes_from_its_checkpoint_on_the_kuka() {
    let r = repo();
    let dir = temp_dir("kuka-resume");
    let trial = r.join("data/tcma/trials/kuka_T2");
    let enc = trial.join("encoders.csv");
    let pipeline = PipelineToml::new(&prefix("kuka-resume"), "live")
        .replay_timed("imu", &trial.join("imu.csv"), "{ speed = 1.0 }", 2)
        .estimator(&r.join("config/tcma/kuka-imu.toml"))
        .key("truth", format!("[{}]", toml_path(&enc)))
        .recorder(&dir.join("rec"))
        .key("flush-interval-s", 0.05)
        .raw("[services.estimator]\nrestart = \"on-failure\"\nmax-restarts = 1\nbackoff-s = 0.05\n")
        .write(&dir);
    let run = Run::start(&dir, &pipeline);
    let states = dir.join("rec/states.csv");
    let end = Instant::now() + Duration::from_secs(60);
    while last_time_s(&states) < 6.0 {
        assert!(Instant::now() < end, "no estimates past 6 s; log:\n{}", run.text());
        std::thread::sleep(Duration::from_millis(10));
    }
    let victim = *run.pids()["kinefuse-estimator"].last().unwrap();
    assert!(signal(victim, "KILL"));
    // 2.5 s of the restarted estimator's estimates are enough: stop the run there (SIGTERM, a clean stop).
    while last_time_s(&states) < 9.0 {
        assert!(Instant::now() < end, "no estimates past 9 s; log:\n{}", run.text());
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(signal(run.child.id(), "TERM"));
    let (_, log) = run.wait(Duration::from_secs(30));
    assert!(log.contains("kinefuse-estimator exited (signal: 9"), "{log}");
    assert!(log.contains("resumed from the checkpoint"), "{log}");

    let offline = dir.join("offline");
    let out = common::kinefuse(&dir)
        .args(["estimate", "--config"])
        .arg(r.join("config/tcma/kuka-imu.toml"))
        .arg("--out")
        .arg(&offline)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let live = kinefuse_io::read_csv_table(&states).unwrap();
    let base = kinefuse_io::read_csv_table(&offline.join("states.csv")).unwrap();
    let (t_live, t_base) = (&live.columns[0], &base.columns[0]);
    // The first estimate of the restarted estimator (flagged RESTARTED), the hole before it, the 2 s after it.
    let status = &live.columns[live.names.iter().position(|c| c == "status").unwrap()];
    let restarted = u64::from(kinefuse_msgs::estimate_status::RESTARTED);
    let k = status.iter().position(|s| (*s as u64) & restarted != 0).expect("no estimate flagged RESTARTED");
    let restart_s = t_live[k];
    let hole_s = t_live[k] - t_live[k - 1] - 0.01;
    // The checkpoint follows every estimate: a kill between publishing and writing it repeats one estimate.
    let repeated = t_live.windows(2).filter(|w| w[1] <= w[0]).count();
    assert!(repeated <= 1, "{repeated} estimates not newer than the one before");
    let identical = t_live.iter().zip(&live.columns[1]).all(|(t, q)| {
        let b = t_base.iter().position(|tb| (tb - t).abs() < 1e-9);
        b.is_some_and(|b| base.columns[1][b].to_bits() == q.to_bits())
    });
    println!(
        "restarted at t = {restart_s:.2} s; estimates missing over {hole_s:.3} s; every q_1 bit for bit the \
         offline run's: {identical}"
    );
    assert!(hole_s <= 0.5, "{hole_s} s of estimates missing\n{log}");
    let joints: Vec<String> = live.names.iter().filter_map(|c| c.strip_prefix("q_")).map(str::to_string).collect();
    assert!(joints.len() == 6, "{:?}", live.names);
    let mut worst = (0.0f64, 0.0f64);
    for j in &joints {
        let (q, tau) = (format!("q_{j}"), format!("tau_{j}"));
        let col = |t: &kinefuse_io::Table, name: &str| t.names.iter().position(|c| c == name).unwrap();
        let (qa, qb, ta, tb) = (col(&live, &q), col(&base, &q), col(&live, &tau), col(&base, &tau));
        let (mut sq, mut st2, mut m) = (0.0, 0.0, 0usize);
        for (i, t) in t_live.iter().enumerate().filter(|(_, t)| **t >= restart_s && **t < restart_s + 2.0) {
            let b = t_base.iter().position(|tb| (tb - t).abs() < 1e-9).unwrap();
            sq += (live.columns[qa][i] - base.columns[qb][b]).powi(2);
            st2 += (live.columns[ta][i] - base.columns[tb][b]).powi(2);
            m += 1;
        }
        let (rq, rt) = ((sq / m as f64).sqrt().to_degrees(), (st2 / m as f64).sqrt());
        println!("{j}: q {rq:.3}° RMS, τ {rt:.3} N m RMS over the 2 s after the restart");
        worst = (worst.0.max(rq), worst.1.max(rt));
    }
    assert!(worst.0 <= 0.5 && worst.1 <= 1.0, "worst {worst:?} after the restart\n{log}");
}
