//! `kinefuse view` beside a paced live pipeline: the viewer's consumer, made slower than the estimator
//! (a test hook sleeps after every estimate it takes) and faced with HTTP clients that stall (one that never
//! sends its request, one that stops half-way, several that request the history and never read), loses
//! estimates — counted by sequence gaps — instead of slowing the estimator: the recorder gets every estimate,
//! with no gap, at the replay's pace, while the viewer keeps answering `/state` with fresh estimates.
//! And the command itself: it prints its loopback URL, serves, stops cleanly on SIGTERM, and refuses to
//! listen on a non-loopback address.
#![allow(clippy::unwrap_used)]

mod common;
use common::{PipelineToml, kinefuse, pendulum_estimator, pendulum_trial, prefix, temp_dir};

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use kinefuse_viewer::{ViewOptions, Viewer};

/// The bundled pendulum trial (IMU only) at `speed` × real time in live mode.
fn pipeline(dir: &Path, tag: &str, speed: f64) -> PathBuf {
    PipelineToml::new(&prefix(tag), "live")
        .key("buffer", 1024)
        .replay_timed("imu", &pendulum_trial("imu.csv"), &format!("{{ speed = {speed} }}"), 2)
        .estimator(&pendulum_estimator())
        .recorder(&dir.join("rec"))
        .key("topics", r#"["imu", "estimate", "events"]"#)
        .write(dir)
}

/// `GET path`: (status, body, how long it took).
/// `GET path` with the viewer's access token (a bearer header): (status, body, how long it took).
fn get(addr: SocketAddr, token: &str, path: &str) -> (u16, String, Duration) {
    let t0 = Instant::now();
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {token}\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let code = text.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    let body = text.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default();
    (code, body, t0.elapsed())
}

fn state(addr: SocketAddr, token: &str) -> (serde_json::Value, Duration) {
    let (code, body, took) = get(addr, token, "/state");
    assert_eq!(code, 200, "{body}");
    (serde_json::from_str(&body).unwrap(), took)
}

/// Clients that never finish: an idle connection, a half-sent request, and `n` history requests whose
/// answers are never read. Kept open until dropped.
fn stalled_clients(addr: SocketAddr, token: &str, n: usize) -> Vec<TcpStream> {
    let mut v = vec![TcpStream::connect(addr).unwrap()];
    let mut half = TcpStream::connect(addr).unwrap();
    half.write_all(b"GET /state HT").unwrap();
    v.push(half);
    v.extend((0..n).map(|_| unread_history(addr, token)));
    v
}

/// A history request whose answer is never read.
fn unread_history(addr: SocketAddr, token: &str) -> TcpStream {
    let mut s = TcpStream::connect(addr).unwrap();
    write!(s, "GET /history HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {token}\r\n\r\n").unwrap();
    s
}

/// The recorder's summary of a finished run, checked: every estimate the estimator published, none
/// missing, states.csv complete. Returns (summary, estimates, span of their arrival in s).
fn recorded(dir: &Path) -> (serde_json::Value, u64, f64) {
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("rec/recorder.json")).unwrap()).unwrap();
    let est = &rec["topics"]["estimate"];
    let count = est["count"].as_u64().unwrap();
    assert!(count > 1000, "{est}");
    assert_eq!(est["end_of_stream"]["count"].as_u64(), Some(count), "{est}");
    assert_eq!(est["gaps"]["missing"].as_u64(), Some(0), "{est}");
    assert_eq!(est["missing_at_start"].as_u64(), Some(0), "{est}");
    assert_eq!(rec["states"]["rows"].as_u64(), Some(count), "{rec}");
    let csv_rows = std::fs::read_to_string(dir.join("rec/states.csv")).unwrap().lines().count() - 1;
    assert_eq!(csv_rows as u64, count);
    let span_s = (est["last_receive_ns"].as_i64().unwrap() - est["first_receive_ns"].as_i64().unwrap()) as f64 * 1e-9;
    (rec, count, span_s)
}

fn p50_us(rec: &serde_json::Value) -> f64 {
    rec["estimates"]["latency"]["p50_us"].as_f64().unwrap()
}

#[test]
fn a_slow_viewer_with_a_stalled_page_drops_estimates_and_slows_nothing() {
    // The same replay without a viewer first: the timing to compare with.
    let base_dir = temp_dir("view-baseline");
    let base = pipeline(&base_dir, "view-baseline", 4.0);
    let out = kinefuse(&base_dir).args(["run", "-q"]).arg(&base).stdout(Stdio::null()).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (base_rec, base_count, base_span_s) = recorded(&base_dir);

    let dir = temp_dir("view-stalled");
    let p = pipeline(&dir, "view-stalled", 4.0);
    let delay = Duration::from_millis(8);
    let opts = ViewOptions {
        pipeline: p.clone(),
        bind: "127.0.0.1".parse().unwrap(),
        port: 0,
        imu: false,
        delay_per_estimate: delay,
    };
    let viewer = Viewer::start(&opts).unwrap();
    let (addr, token) = (viewer.local_addr(), viewer.token().to_string());
    let mut stalled = stalled_clients(addr, &token, 4);
    let t0 = Instant::now();
    let mut run =
        kinefuse(&dir).args(["run", "-q"]).arg(&p).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    // A page that keeps polling, while more requests pile up unread.
    let (mut seqs, mut slowest) = (Vec::new(), Duration::ZERO);
    while run.try_wait().unwrap().is_none() {
        assert!(t0.elapsed() < Duration::from_secs(120), "kinefuse run did not finish");
        let (st, took) = state(addr, &token);
        slowest = slowest.max(took);
        if let Some(s) = st["estimate"]["seq"].as_u64() {
            seqs.push(s);
        }
        if stalled.len() < 24 {
            stalled.push(unread_history(addr, &token));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let wall = t0.elapsed();
    let out = run.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    // The recorder: every estimate, at the replay's pace (8 s / 4 = 2 s, as without the viewer); a viewer
    // that held the estimator back would have stretched it to count × delay.
    let (rec, count, span_s) = recorded(&dir);
    assert_eq!(count, base_count);
    let blocked_s = count as f64 * delay.as_secs_f64();
    assert!(span_s < 0.6 * blocked_s, "estimates spread over {span_s:.2} s (held back: {blocked_s:.1} s)");
    assert!(span_s < base_span_s + 0.5, "estimates over {span_s:.2} s, without the viewer {base_span_s:.2} s");
    // The latency of a shared machine varies from run to run: a generous bound (held back, it would be seconds).
    assert!(
        p50_us(&rec) < 3.0 * p50_us(&base_rec) + 2000.0,
        "latency p50 {} vs {} µs",
        p50_us(&rec),
        p50_us(&base_rec)
    );
    let est = &rec["topics"]["estimate"];

    // The viewer: it lost estimates (slow consumer, live mode) but gets to the last one, and kept serving.
    let last = est["last_sequence"].as_u64().unwrap();
    let end = Instant::now() + Duration::from_secs(20);
    let st = loop {
        let (st, _) = state(addr, &token);
        if st["estimate"]["seq"].as_u64() == Some(last) && st["ended"] == true {
            break st;
        }
        assert!(Instant::now() < end, "the viewer never showed the last estimate {last}: {st}");
        std::thread::sleep(Duration::from_millis(50));
    };
    let (received, dropped) = (st["received"].as_u64().unwrap(), st["dropped"].as_u64().unwrap());
    assert!(dropped > 0 && received + dropped == last + 1, "received {received}, dropped {dropped}, last {last}");
    seqs.dedup();
    assert!(seqs.len() >= 5 && seqs.windows(2).all(|w| w[0] < w[1]), "fresh states seen while running: {seqs:?}");
    assert!(slowest < Duration::from_secs(1), "a /state answer took {slowest:?}");
    let p99 = |r: &serde_json::Value| r["estimates"]["latency"]["p99_us"].as_f64().unwrap_or(f64::NAN);
    println!(
        "estimates {count} over {span_s:.2} s (without the viewer {base_span_s:.2} s; run {:.1} s); viewer \
         received {received}, dropped {dropped}; /state {} answers, slowest {slowest:?}; input→estimate latency \
         p50 {:.0} µs, p99 {:.0} µs (without the viewer {:.0}, {:.0} µs)",
        wall.as_secs_f64(),
        seqs.len(),
        p50_us(&rec),
        p99(&rec),
        p50_us(&base_rec),
        p99(&base_rec)
    );
    drop(stalled);
    viewer.shutdown().unwrap();
}

#[test]
fn kinefuse_view_prints_its_url_serves_and_stops_on_sigterm() {
    let dir = temp_dir("view-cli");
    let p = pipeline(&dir, "view-cli", 1.0);
    let mut child = kinefuse(&dir)
        .args(["view", "--port", "0", "--pipeline"])
        .arg(&p)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let url = line.split_whitespace().find(|w| w.starts_with("http://")).unwrap_or_else(|| panic!("{line}"));
    assert!(url.starts_with("http://127.0.0.1:") && line.contains("loopback only"), "{line}");
    let (host_port, token) =
        url.trim_start_matches("http://").split_once("/?token=").unwrap_or_else(|| panic!("{url}"));
    let addr: SocketAddr = host_port.parse().unwrap();
    assert_eq!(token.len(), 32, "{url}");
    assert_eq!(get(addr, "", "/state").0, 403, "served without the URL's token");
    let (code, page, _) = get(addr, token, "/");
    assert_eq!(code, 200);
    assert!(page.contains("kinefuse view"));
    let (st, _) = state(addr, token);
    assert!(st["estimate"].is_null() && st["prefix"].as_str().unwrap().contains("view-cli"), "{st}");
    let pid = child.id().to_string();
    assert!(std::process::Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    let end = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < end, "kinefuse view did not stop on SIGTERM");
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    assert!(status.success(), "{status}: {err}");
}

#[test]
fn kinefuse_view_refuses_other_addresses_and_lossless_pipelines() {
    let dir = temp_dir("view-refuse");
    let p = pipeline(&dir, "view-refuse", 1.0);
    for bad in ["0.0.0.0", "::", "192.0.2.7"] {
        let out = kinefuse(&dir).args(["view", "--bind", bad, "--port", "0", "--pipeline"]).arg(&p).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{bad}");
        assert!(err.contains(&format!("refusing to listen on {bad}")) && err.contains("loopback only"), "{err}");
    }
    let lossless = dir.join("lossless.toml");
    std::fs::write(&lossless, std::fs::read_to_string(&p).unwrap().replace("mode = \"live\"", "mode = \"lossless\""))
        .unwrap();
    let out = kinefuse(&dir).args(["view", "--port", "0", "--pipeline"]).arg(&lossless).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("needs a live pipeline"), "{err}");
}
