//! Issue #16, access: a pipeline started by one user is closed to every other local user. The test creates
//! a second user (`kinefuse-other`, a system account without home or shell), starts a paced live replay as
//! root, and shows that the other user cannot subscribe to (`kinefuse echo`), publish to (`kinefuse service
//! imu-acquisition`) or list (`kinefuse topics`) its services, nor read its shared memory, and that the error
//! names the cause; the pipeline itself runs on undisturbed. The live view (`kinefuse view`) refuses the
//! other user without the access token its URL carries. Needs root (to create the user); says so and
//! passes vacuously otherwise.

use crate::common;
use common::{PipelineToml, pendulum_trial, prefix, repo, temp_dir};

use std::os::unix::fs::{MetadataExt as _, PermissionsExt as _};
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const OTHER: &str = "kinefuse-other";

/// Creates the second user when missing; `false` when that is impossible here (not root, no useradd).
fn other_user() -> bool {
    if std::fs::metadata("/proc/self").map(|m| m.uid()).unwrap_or(1) != 0 {
        eprintln!("access test skipped: it must run as root to create a second user");
        return false;
    }
    let exists = Command::new("id").arg(OTHER).stdout(Stdio::null()).stderr(Stdio::null()).status();
    if exists.is_ok_and(|s| s.success()) {
        return true;
    }
    let made =
        Command::new("useradd").args(["--system", "--no-create-home", "--shell", "/usr/sbin/nologin", OTHER]).status();
    if !made.is_ok_and(|s| s.success()) {
        eprintln!("access test skipped: useradd {OTHER} failed");
        return false;
    }
    true
}

/// `kinefuse <args>` as the other user, at most `timeout`.
fn as_other(dir: &Path, args: &[&str], timeout_s: u32) -> Output {
    Command::new("timeout")
        .arg(timeout_s.to_string())
        .args(["runuser", "-u", OTHER, "--", env!("CARGO_BIN_EXE_kinefuse")])
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

#[test]
fn another_user_cannot_subscribe_publish_list_or_read_a_running_pipeline() {
    if !other_user() {
        return;
    }
    let dir = temp_dir("access");
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let pipeline = PipelineToml::new(&prefix("access"), "live")
        .replay_timed("imu", &pendulum_trial("imu.csv"), "{ speed = 1.0 }", 1)
        .recorder(&dir.join("rec"))
        .key("flush-interval-s", 0.05)
        .write(&dir);
    std::fs::set_permissions(&pipeline, std::fs::Permissions::from_mode(0o644)).unwrap();
    let mut run = common::kinefuse(&dir)
        .args(["run", "-q"])
        .arg(&pipeline)
        .arg("--out")
        .arg(dir.join("rec"))
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mcap = dir.join("rec/pipeline.mcap");
    let end = Instant::now() + Duration::from_secs(30);
    while std::fs::metadata(&mcap).map(|m| m.len()).unwrap_or(0) < 20_000 {
        assert!(Instant::now() < end, "the pipeline never started flowing");
        std::thread::sleep(Duration::from_millis(20));
    }
    let p = pipeline.to_str().unwrap();
    for (what, args) in [
        ("subscribe", vec!["echo", "imu", "--pipeline", p]),
        ("publish", vec!["service", "imu-acquisition", "--pipeline", p]),
        ("list", vec!["topics", "--pipeline", p]),
    ] {
        let out = as_other(&dir, &args, 10);
        let err = String::from_utf8_lossy(&out.stderr);
        println!("{what} as {OTHER}: exit {:?}: {}", out.status.code(), err.trim());
        assert!(!out.status.success(), "{what} as another user succeeded: {err}");
        assert!(err.contains("belongs to uid 0") && err.contains("only the user who started a pipeline"), "{err}");
    }
    // The shared memory itself: owner-only, unreadable for the other user.
    let segments: Vec<_> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|f| f.to_string_lossy().contains("iox2_") && f.extension().is_some_and(|x| x == "data"))
        .collect();
    assert!(!segments.is_empty(), "no iceoryx2 data segments");
    for f in &segments {
        let Ok(meta) = std::fs::metadata(f) else { continue };
        if meta.uid() != 0 {
            continue;
        }
        assert_eq!(meta.mode() & 0o077, 0, "{} is open to group or others", f.display());
        let read = Command::new("runuser").args(["-u", OTHER, "--", "cat"]).arg(f).output().unwrap();
        assert!(!read.status.success(), "{OTHER} read {}", f.display());
    }
    // The pipeline ran on: stop it and check its log is whole.
    let _ = Command::new("kill").arg("-TERM").arg(run.id().to_string()).status();
    let _ = run.wait();
    let bytes = std::fs::read(&mcap).unwrap();
    assert!(mcap::MessageStream::new(&bytes).unwrap().all(|m| m.is_ok()), "the MCAP is not complete");
}

/// One HTTP GET of `path` on 127.0.0.1:`port` as the other user (bash's /dev/tcp; no tool needed), with
/// `extra` header lines: the status line.
fn get_as_other(dir: &Path, port: u16, path: &str, extra: &str) -> String {
    let script = format!(
        "exec 3<>/dev/tcp/127.0.0.1/{port} && printf 'GET {path} HTTP/1.1\\r\\nHost: 127.0.0.1:{port}\\r\\n{extra}\\r\\n' >&3 \
         && head -n 1 <&3"
    );
    let out = Command::new("timeout")
        .args(["10", "runuser", "-u", OTHER, "--", "bash", "-c", &script])
        .current_dir(dir)
        .output()
        .unwrap();
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

/// The live view of root's pipeline on a loopback port: another local user reaches the port but is refused
/// without the access token the URL carries (printed only to root), on every path.
#[test]
fn another_user_cannot_read_the_live_view() {
    if !other_user() {
        return;
    }
    let dir = temp_dir("access-view");
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let pipeline = dir.join("pipeline.toml");
    let text = format!(
        "prefix = \"kinefuse/test-access-view-{pid}\"\nmode = \"live\"\n[estimator]\nconfig = \"{est}\"\n",
        pid = std::process::id(),
        est = repo().join("config/pipeline/pendulum-estimator.toml").display(),
    );
    std::fs::write(&pipeline, text).unwrap();
    let mut view = common::kinefuse(&dir)
        .args(["view", "--port", "0", "--pipeline"])
        .arg(&pipeline)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(&mut std::io::BufReader::new(view.stdout.take().unwrap()), &mut line).unwrap();
    let url = line.split_whitespace().find(|w| w.starts_with("http://")).unwrap_or_else(|| panic!("{line}"));
    let (host_port, token) = url.trim_start_matches("http://").split_once("/?token=").unwrap();
    let port: u16 = host_port.rsplit_once(':').unwrap().1.parse().unwrap();
    for path in ["/", "/state", "/model", "/history"] {
        let status = get_as_other(&dir, port, path, "");
        println!("GET {path} as {OTHER} without the token: {status}");
        assert!(status.starts_with("HTTP/1.1 403"), "{path}: {status:?}");
    }
    let guessed = get_as_other(&dir, port, "/state", "Authorization: Bearer 00000000000000000000000000000000\\r\\n");
    assert!(guessed.starts_with("HTTP/1.1 403"), "{guessed:?}");
    // The owner's URL works (the same request with the token), so the refusal is the token's doing.
    let owner = get_as_other(&dir, port, &format!("/state?token={token}"), "");
    assert!(owner.starts_with("HTTP/1.1 200"), "{owner:?}");
    let _ = Command::new("kill").arg("-TERM").arg(view.id().to_string()).status();
    let _ = view.wait();
}
