//! The viewer against estimates this test publishes on a live pipeline prefix: `/state` carries the newest
//! estimate and link positions equal to the model's forward kinematics of its q; `/history`, `/model` and the
//! page are served; only loopback addresses are bound; lossless pipelines and non-loopback `Host`s are refused.
#![allow(clippy::unwrap_used)]

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use kinefuse_msgs::{StateEstimate, estimate_status, topic};
use kinefuse_pipeline::bus::Bus;
use kinefuse_pipeline::config::Mode;
use kinefuse_test_support::pipeline::PipelineToml;
use kinefuse_test_support::repo_root as repo;
use kinefuse_viewer::{ViewOptions, Viewer};

fn estimator_config() -> PathBuf {
    repo().join("config/pipeline/pendulum-estimator.toml")
}

/// A pipeline config with only an `[estimator]` (nothing is started from it; this test publishes).
fn pipeline(tag: &str, mode: &str) -> (PathBuf, String) {
    let dir = std::env::temp_dir().join(format!("kinefuse-viewer-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let prefix = kinefuse_test_support::prefix(&format!("view-{tag}"));
    let p = PipelineToml::new(&prefix, mode).key("buffer", 64).estimator(&estimator_config()).write(&dir);
    (p, prefix)
}

fn options(pipeline: &Path) -> ViewOptions {
    ViewOptions {
        pipeline: pipeline.to_path_buf(),
        bind: "127.0.0.1".parse().unwrap(),
        port: 0,
        imu: false,
        delay_per_estimate: Duration::ZERO,
    }
}

/// `GET path` with `Host: host` and the access token `token` (as a bearer header; none when empty):
/// (status code, body).
fn get_with(addr: SocketAddr, path: &str, host: &str, token: &str) -> (u16, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let auth = if token.is_empty() { String::new() } else { format!("Authorization: Bearer {token}\r\n") };
    write!(s, "GET {path} HTTP/1.1\r\nHost: {host}\r\n{auth}Connection: close\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let code = text.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    let body = text.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default();
    (code, body)
}

/// A running viewer's address and access token.
struct At {
    addr: SocketAddr,
    token: String,
}

fn at(v: &Viewer) -> At {
    At { addr: v.local_addr(), token: v.token().to_string() }
}

/// `GET path` with `Host: host` and the viewer's token: (status code, body).
fn get(at: &At, path: &str, host: &str) -> (u16, String) {
    get_with(at.addr, path, host, &at.token)
}

fn get_json(at: &At, path: &str) -> serde_json::Value {
    let (code, body) = get(at, path, &at.addr.to_string());
    assert_eq!(code, 200, "{path}: {body}");
    serde_json::from_str(&body).unwrap()
}

fn estimate(seq: u64, q: [f64; 3]) -> StateEstimate {
    let mut e = StateEstimate::empty(3);
    e.sequence = seq;
    e.time_s = 0.1 + seq as f64 / 128.0;
    e.q_rad[..3].copy_from_slice(&q);
    e.qd_radps[..3].copy_from_slice(&[0.0; 3]);
    e.tau_nm[..3].copy_from_slice(&[0.5, -0.25, seq as f64]);
    e.status = if seq == 3 { estimate_status::BRIDGED | estimate_status::RESTARTED } else { 0 };
    e.host_publish_ns = kinefuse_msgs::monotonic_ns();
    e.input_host_receive_ns = e.host_publish_ns - 2_000_000;
    e
}

/// Waits until `/state` reports sequence `seq`.
fn wait_for_seq(at: &At, seq: u64) -> serde_json::Value {
    let end = Instant::now() + Duration::from_secs(20);
    loop {
        let st = get_json(at, "/state");
        if st["estimate"]["seq"].as_u64() == Some(seq) {
            return st;
        }
        assert!(Instant::now() < end, "the viewer never showed estimate {seq}: {st}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn state_has_the_forward_kinematics_of_the_estimate() {
    let (p, prefix) = pipeline("fk", "live");
    let viewer = Viewer::start(&options(&p)).unwrap();
    let at = at(&viewer);
    let addr = at.addr;
    assert!(addr.ip().is_loopback(), "{addr}");
    let bus = Bus::open("kinefuse-test-view-pub", &prefix, Mode::Live, 64).unwrap();
    let publisher = bus.publisher::<StateEstimate>(topic::ESTIMATE).unwrap();
    let qs = [[0.0, 0.0, 0.086], [0.3, -0.5, 0.8], [-1.2, 0.7, 0.1], [0.9, 1.1, -0.4]];
    for (k, q) in qs.iter().enumerate() {
        publisher.send_copy(estimate(k as u64, *q)).unwrap();
        bus.notify();
    }
    let st = wait_for_seq(&at, 3);

    // The reference: the estimator config's model, its forward kinematics of the last q.
    let cfg = kinefuse_config::load(estimator_config()).unwrap();
    let model = kinefuse_config::load_model(&cfg).unwrap();
    let mut data = kinefuse_model::Data::new(&model);
    kinefuse_model::forward_kinematics(&model, &mut data, &qs[3]).unwrap();
    let points = st["points_m"].as_array().unwrap();
    assert!(points.len() >= model.njoints() - 1, "{st}");
    for i in 1..model.njoints() {
        let want = data.o_m_i[i].translation;
        let got: Vec<f64> = points[i - 1].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert!(got.iter().all(|v| v.is_finite()), "{got:?}");
        for c in 0..3 {
            assert!((got[c] - want[c]).abs() < 1e-12, "joint {i} axis {c}: {} vs {}", got[c], want[c]);
        }
    }
    assert!(points.iter().flat_map(|p| p.as_array().unwrap()).all(|v| v.as_f64().is_some_and(f64::is_finite)));

    // The estimate in page units, its flags, the latency and counts.
    let e = &st["estimate"];
    assert!((e["q"][1].as_f64().unwrap() - 1.1f64.to_degrees()).abs() < 1e-9, "{e}");
    assert_eq!(e["q_rad"][1].as_f64(), Some(1.1));
    assert_eq!(e["flags"], serde_json::json!(["BRIDGED", "RESTARTED"]));
    assert!((st["latency"]["input_to_estimate_ms"].as_f64().unwrap() - 2.0).abs() < 1e-9, "{st}");
    assert_eq!((st["received"].as_u64(), st["dropped"].as_u64()), (Some(4), Some(0)), "{st}");

    // History: everything, then only what is new.
    let h = get_json(&at, "/history");
    assert_eq!(h["seq"], serde_json::json!([0, 1, 2, 3]));
    assert_eq!(h["tau_nm"][2], serde_json::json!([0.0, 1.0, 2.0, 3.0]));
    let run = h["run"].as_u64().unwrap();
    let h = get_json(&at, &format!("/history?run={run}&since=2"));
    assert_eq!(h["seq"], serde_json::json!([3]));
    // A skipped sequence number counts as dropped.
    publisher.send_copy(estimate(6, qs[1])).unwrap();
    bus.notify();
    let st = wait_for_seq(&at, 6);
    assert_eq!(st["dropped"].as_u64(), Some(2), "{st}");

    let m = get_json(&at, "/model");
    let names: Vec<&str> = m["joints"].as_array().unwrap().iter().map(|j| j["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["q1", "q2", "q3"]);
    assert_eq!(m["joints"][0]["q_unit"], "deg");
    assert_eq!(m["up"], serde_json::json!([0.0, 1.0, 0.0]));
    assert_eq!(m["flags"].as_array().unwrap().len(), estimate_status::ALL.len());
    viewer.shutdown().unwrap();
}

#[test]
fn the_page_and_http_errors() {
    let (p, _prefix) = pipeline("http", "live");
    let viewer = Viewer::start(&options(&p)).unwrap();
    let at = at(&viewer);
    let addr = at.addr;
    let host = addr.to_string();
    let (code, page) = get(&at, "/", &host);
    assert_eq!(code, 200);
    assert!(page.contains("<canvas id=\"figure\"") && page.contains("/view.js"), "{page}");
    assert!(!page.contains("http://") && !page.contains("https://"), "the page must not load anything external");
    let (code, js) = get(&at, "/view.js", "localhost");
    assert_eq!(code, 200);
    assert!(js.contains("/state") && js.contains("/history"));
    assert_eq!(get(&at, "/view.css", &host).0, 200);
    assert_eq!(get(&at, "/nope", &host).0, 404);
    // DNS rebinding: a page of another origin that points its name at 127.0.0.1.
    assert_eq!(get(&at, "/state", "evil.example:8750").0, 403);
    // The access token: without it (or with another) nothing is served; the printed URL's query sets the
    // cookie the page's own requests then carry.
    for path in ["/", "/state", "/model", "/history", "/view.js"] {
        let (code, body) = get_with(addr, path, &host, "");
        assert_eq!(code, 403, "{path}: {body}");
        assert!(body.contains("open the URL kinefuse view printed"), "{body}");
        assert_eq!(get_with(addr, path, &host, "0123456789abcdef0123456789abcdef").0, 403, "{path}");
    }
    assert_eq!(at.token.len(), 32, "{}", at.token);
    assert!(viewer.url().ends_with(&format!("/?token={}", at.token)), "{}", viewer.url());
    let mut s = TcpStream::connect(addr).unwrap();
    write!(s, "GET /?token={} HTTP/1.1\r\nHost: {host}\r\n\r\n", at.token).unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let cookie = format!("Set-Cookie: kinefuse_view_{}={}; Path=/; HttpOnly; SameSite=Strict", addr.port(), at.token);
    assert!(text.starts_with("HTTP/1.1 200") && text.contains(&cookie), "{text}");
    let mut s = TcpStream::connect(addr).unwrap();
    write!(s, "GET /state HTTP/1.1\r\nHost: {host}\r\nCookie: kinefuse_view_{}={}\r\n\r\n", addr.port(), at.token)
        .unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    assert!(text.starts_with("HTTP/1.1 200"), "{text}");
    // No estimate yet: a valid answer with nulls.
    let st = get_json(&at, "/state");
    assert!(st["estimate"].is_null() && st["points_m"].is_null(), "{st}");
    // Garbage and other methods.
    let mut s = TcpStream::connect(addr).unwrap();
    s.write_all(b"\x00\x01garbage\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    assert!(text.starts_with("HTTP/1.1 400"), "{text}");
    let mut s = TcpStream::connect(addr).unwrap();
    write!(s, "POST /state HTTP/1.1\r\nHost: {host}\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    assert!(text.starts_with("HTTP/1.1 405"), "{text}");
    viewer.shutdown().unwrap();
}

#[test]
fn only_loopback_and_live_pipelines() {
    let (p, _) = pipeline("bind", "live");
    for bad in ["0.0.0.0", "::", "192.0.2.1"] {
        let mut o = options(&p);
        o.bind = bad.parse().unwrap();
        let e = Viewer::start(&o).unwrap_err().to_string();
        assert!(e.contains("refusing to listen on") && e.contains("loopback only"), "{bad}: {e}");
    }
    let (p, _) = pipeline("lossless", "lossless");
    let e = format!("{:#}", Viewer::start(&options(&p)).unwrap_err());
    assert!(e.contains("needs a live pipeline"), "{e}");
}
