//! NatNet client ↔ our loopback server on 127.0.0.1 (ephemeral UDP ports), serving the bundled TCMA
//! pendulum TRC: every frame, positions to f32, occlusions, marker names, malformed datagrams, a whole
//! pipeline run with `[mocap] source = "natnet"`.
#![allow(clippy::unwrap_used)]

mod common;

use std::net::{IpAddr, Ipv4Addr, UdpSocket};
use std::time::{Duration, Instant};

use common::*;
use kinefuse_io::MarkerTrial;
use kinefuse_mocap_ingest::natnet::mock::{Behaviour, MockNatnetServer};
use kinefuse_mocap_ingest::natnet::{NatnetClient, NatnetOptions, Version, encode_packet, msg};
use kinefuse_mocap_ingest::{Frame, FrameSource, Next};
use kinefuse_pipeline::config::PipelineConfig;

/// The bundled pendulum trial with occlusions added (marker 3 in frames 10..20, marker 0 in frame 100).
fn pendulum(frames: Option<usize>) -> MarkerTrial {
    let mut t = kinefuse_io::read_trc(&bundled("markers.trc")).unwrap();
    if let Some(n) = frames {
        t = first_frames(&t, n);
    }
    for i in 10..20 {
        t.positions_m[i][3] = [f64::NAN; 3];
    }
    t.positions_m[100][0] = [f64::NAN; 3];
    t
}

fn opts(server: &MockNatnetServer, data_port: u16) -> NatnetOptions {
    NatnetOptions {
        command_port: server.addr().port(),
        data_port,
        local_address: IpAddr::V4(Ipv4Addr::LOCALHOST),
        timeout: Duration::from_secs(2),
        idle_timeout: Some(Duration::from_millis(700)),
        ..NatnetOptions::default()
    }
}

fn drain(c: &mut NatnetClient) -> Vec<Frame> {
    let mut out = Vec::new();
    let mut f = Frame::default();
    let start = Instant::now();
    loop {
        assert!(start.elapsed() < Duration::from_secs(60), "stream did not end");
        match c.next_frame(&mut f).unwrap() {
            Next::Frame => out.push(f.clone()),
            Next::Pending => {}
            Next::End => return out,
        }
    }
}

/// Every frame of the trial: number, time (f64, bit for bit), names, positions equal within f32, occlusions.
fn assert_frames(frames: &[Frame], trial: &MarkerTrial, names: &[String]) {
    assert_eq!(frames.len(), trial.time_s.len());
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.frame_number, trial.frame[i]);
        assert_eq!(f.time_s.to_bits(), trial.time_s[i].to_bits());
        assert!(f.host_receive_ns.is_some());
        assert_eq!(f.markers.len(), trial.marker_names.len());
        for (k, m) in f.markers.iter().enumerate() {
            assert_eq!(m.name.as_str(), names[k]);
            let p = trial.positions_m[i][k];
            if p[0].is_nan() {
                assert_eq!(m.valid, 0, "frame {i} marker {k}");
                assert!(m.position_m.iter().all(|c| c.is_nan()));
            } else {
                assert_eq!(m.valid, 1, "frame {i} marker {k}");
                for (a, b) in m.position_m.iter().zip(&p) {
                    assert_eq!(*a, f64::from(*b as f32), "frame {i} marker {k}");
                    assert!((a - b).abs() <= 1e-6 * b.abs().max(1.0));
                }
            }
        }
    }
}

#[test]
fn every_frame_of_the_pendulum_arrives_natnet_3_1() {
    let t = pendulum(None);
    let server = MockNatnetServer::start(t.clone(), Behaviour::default()).unwrap();
    let mut c = NatnetClient::connect("127.0.0.1", opts(&server, 0)).unwrap();
    assert_eq!(c.version(), Version::new(3, 1));
    assert_eq!(c.server_info().app_name, "Motive");
    assert_eq!(c.descriptions()["pendulum"], t.marker_names);
    assert_eq!(c.max_markers(), 22);
    assert_eq!(c.describe(), format!("NatNet 127.0.0.1:{} (NatNet 3.1, Motive 3.0.1)", server.addr().port()));
    assert!(!c.is_replay());
    let frames = drain(&mut c);
    assert_frames(&frames, &t, &t.marker_names);
    assert_eq!(c.malformed_packets(), 0);
}

#[test]
fn natnet_4_1_on_a_data_port_skips_malformed_datagrams() {
    let t = pendulum(Some(400));
    let v = Version::new(4, 1);
    let good = kinefuse_mocap_ingest::natnet::encode_frame(
        &kinefuse_mocap_ingest::natnet::mock::trial_frame(&t, 0, "pendulum"),
        v,
    );
    let mut truncated = good[..good.len() - 30].to_vec();
    let n = u16::try_from(truncated.len() - 4).unwrap();
    truncated[2..4].copy_from_slice(&n.to_le_bytes());
    let mut wrong_length = good.clone();
    wrong_length[2] ^= 0x10;
    let mut bad_count = good.clone();
    bad_count[8..12].copy_from_slice(&(-5i32).to_le_bytes());
    let behaviour = Behaviour {
        version: v,
        inject: vec![
            (0, truncated),
            (50, wrong_length),
            (51, vec![7, 0]),
            (200, bad_count),
            (300, encode_packet(msg::MESSAGE_STRING, b"hello\0")),
        ],
        ..Behaviour::default()
    };
    let server = MockNatnetServer::start(t.clone(), behaviour).unwrap();
    let port = UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let mut c = NatnetClient::connect("127.0.0.1", opts(&server, port)).unwrap();
    assert_eq!(c.version(), v);
    let frames = drain(&mut c);
    assert_frames(&frames, &t, &t.marker_names);
    // The message string is not a frame and not malformed.
    assert_eq!(c.malformed_packets(), 4);
}

#[test]
fn without_model_definitions_markers_are_named_after_the_set() {
    let t = pendulum(Some(120));
    let server = MockNatnetServer::start(t.clone(), Behaviour { model_defs: false, ..Behaviour::default() }).unwrap();
    let mut o = opts(&server, 0);
    o.version = Some(Version::new(3, 0)); // the override wins over the server's 3.1: same frame layout
    let mut c = NatnetClient::connect("127.0.0.1", o).unwrap();
    assert_eq!(c.version(), Version::new(3, 0));
    assert!(c.descriptions().is_empty());
    let names: Vec<String> = (1..=22).map(|k| format!("pendulum_{k}")).collect();
    assert_frames(&drain(&mut c), &t, &names);
}

#[test]
fn a_silent_server_is_an_error_naming_it() {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = sock.local_addr().unwrap().port();
    let o = NatnetOptions {
        command_port: port,
        local_address: IpAddr::V4(Ipv4Addr::LOCALHOST),
        timeout: Duration::from_millis(300),
        ..NatnetOptions::default()
    };
    let e = NatnetClient::connect("127.0.0.1", o).unwrap_err().to_string();
    assert!(e.starts_with(&format!("NatNet 127.0.0.1:{port}: no server-info reply")), "{e}");
}

#[test]
fn pipeline_with_a_natnet_source_publishes_the_stream() {
    let test = "natnet_pipeline";
    let t = pendulum(Some(200));
    // At a camera rate: the service publishes each frame into the pipeline as it arrives, and a loaded
    // machine must not make the kernel drop datagrams the test counts.
    let server = MockNatnetServer::start(t.clone(), Behaviour { rate_hz: 400.0, ..Behaviour::default() }).unwrap();
    let dir = scratch(test);
    let text = format!(
        "prefix = \"{}\"\nmode = \"lossless\"\n\n[mocap]\nsource = \"natnet\"\nhost = \"127.0.0.1\"\n\
         command-port = {}\nlocal-address = \"127.0.0.1\"\nnatnet-version = \"3.1\"\ntimeout-s = 2\n\
         idle-timeout-s = 0.7\n",
        prefix(test),
        server.addr().port()
    );
    let (_, cfg) = load_config(&dir, &text);
    let (r, stats) = run_lingering(&cfg);
    assert_eq!(stats.frames, 200);
    assert_eq!(stats.occluded, 11);
    assert_eq!(r.items.len(), 200);
    for (i, (h, m)) in r.items.iter().enumerate() {
        assert_eq!((h.sequence, h.frame_number, h.time_s), (i as u64, t.frame[i], t.time_s[i]));
        assert_eq!(m[0].name.as_str(), "StaticO");
        assert_eq!(m[3].valid, u32::from(!(10..20).contains(&i)));
    }
    assert_end_of_stream(&r, 200);
}

#[test]
fn bad_natnet_config_values_are_config_errors() {
    let test = "natnet_bad_config";
    let dir = scratch(test);
    for (key, want) in [
        ("local-address = \"nowhere\"", "local-address"),
        ("multicast = \"10.0.0.1\"", "multicast"),
        ("natnet-version = \"three\"", "natnet-version"),
        ("idle-timeout-s = -1", "idle-timeout-s"),
        ("timeout-s = 0", "timeout-s"),
    ] {
        let path = dir.join("pipeline.toml");
        let text =
            format!("prefix = \"{}\"\n\n[mocap]\nsource = \"natnet\"\nhost = \"127.0.0.1\"\n{key}\n", prefix(test));
        std::fs::write(&path, text).unwrap();
        let cfg = PipelineConfig::load(&path).unwrap();
        let e = kinefuse_mocap_ingest::open_source(&cfg).err().unwrap().to_string();
        assert!(e.contains(want), "{key}: {e}");
    }
}
