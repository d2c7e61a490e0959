//! QTM RT client ↔ our loopback mock server on 127.0.0.1 (ephemeral port): streaming, disconnects,
//! malformed packets, and a whole pipeline run with `[mocap] source = "qtm"`.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;
use kinefuse_io::MarkerTrial;
use kinefuse_mocap_ingest::qtm::mock::{Behaviour, MockQtmServer};
use kinefuse_mocap_ingest::qtm::{QtmClient, QtmOptions, encode_packet};
use kinefuse_mocap_ingest::{Error, Frame, FrameSource, Next};

/// A synthetic 2-marker trial (B occluded in frame index 3), read back through the TRC reader.
fn trial(test: &str, frames: usize) -> MarkerTrial {
    let dir = scratch(test);
    let file = dir.join("markers.trc");
    write_trc(&file, frames, 100.0, Some(3));
    kinefuse_io::read_trc(&file).unwrap()
}

fn opts(reconnect_attempts: u32) -> QtmOptions {
    QtmOptions {
        timeout: Duration::from_secs(2),
        reconnect_attempts,
        backoff: Duration::from_millis(20),
        ..QtmOptions::default()
    }
}

/// All frames until `End` (or the first error).
fn drain(c: &mut QtmClient) -> Result<Vec<Frame>, Error> {
    let mut out = Vec::new();
    let mut f = Frame::default();
    let start = std::time::Instant::now();
    loop {
        assert!(start.elapsed() < DEADLINE, "stream did not end");
        match c.next_frame(&mut f)? {
            Next::Frame => out.push(f.clone()),
            Next::Pending => {}
            Next::End => return Ok(out),
        }
    }
}

/// The frames are the trial's: numbers, times (µs), names, positions to f32-mm precision, occlusions.
fn assert_frames(frames: &[Frame], trial: &MarkerTrial, from: usize) {
    for (j, f) in frames.iter().enumerate() {
        let i = from + j;
        assert_eq!(f.frame_number, trial.frame[i]);
        assert!((f.time_s - trial.time_s[i]).abs() < 1e-6, "{} vs {}", f.time_s, trial.time_s[i]);
        assert!(f.host_receive_ns.is_some());
        assert_eq!(f.markers.len(), 2);
        for (k, m) in f.markers.iter().enumerate() {
            assert_eq!(m.name.as_str(), trial.marker_names[k]);
            let p = trial.positions_m[i][k];
            if p[0].is_nan() {
                assert_eq!(m.valid, 0);
                assert!(m.position_m.iter().all(|c| c.is_nan()));
            } else {
                assert_eq!(m.valid, 1);
                for (a, b) in m.position_m.iter().zip(&p) {
                    assert!((a - b).abs() < 1e-7, "{a} vs {b}");
                }
            }
        }
    }
}

#[test]
fn client_streams_every_frame_of_the_mock() {
    let t = trial("qtm_stream", 40);
    let server = MockQtmServer::start(t.clone(), Behaviour::default()).unwrap();
    let a = server.addr();
    let mut c = QtmClient::connect(&a.ip().to_string(), a.port(), opts(0)).unwrap();
    assert_eq!(c.labels(), ["A", "B"]);
    assert_eq!(c.describe(), format!("QTM 127.0.0.1:{}", a.port()));
    assert!(!c.is_replay());
    let frames = drain(&mut c).unwrap();
    assert_eq!(frames.len(), 40);
    assert_frames(&frames, &t, 0);
    assert_eq!(frames[3].markers[1].valid, 0);
    assert_eq!(c.malformed_packets(), 0);
}

#[test]
fn a_lost_connection_is_an_error_naming_host_and_port() {
    let t = trial("qtm_lost", 20);
    let server = MockQtmServer::start(t, Behaviour { disconnect_after: Some(5), ..Behaviour::default() }).unwrap();
    let a = server.addr();
    let mut c = QtmClient::connect("127.0.0.1", a.port(), opts(0)).unwrap();
    let e = drain(&mut c).unwrap_err().to_string();
    assert!(e.starts_with(&format!("QTM 127.0.0.1:{}: connection closed by the server", a.port())), "{e}");
    assert!(e.contains("after 5 frames"), "{e}");
}

#[test]
fn the_client_reconnects_with_backoff_and_goes_on() {
    let t = trial("qtm_reconnect", 20);
    let server =
        MockQtmServer::start(t.clone(), Behaviour { disconnect_after: Some(7), ..Behaviour::default() }).unwrap();
    let a = server.addr();
    let mut c = QtmClient::connect("127.0.0.1", a.port(), opts(3)).unwrap();
    let frames = drain(&mut c).unwrap();
    // The mock resumes where it stopped: nothing lost here.
    assert_eq!(frames.len(), 20);
    assert_frames(&frames, &t, 0);
    assert_eq!(c.reconnects(), 1);
    assert_eq!(server.connections(), 2);
}

#[test]
fn bad_size_fields_end_the_connection_with_the_byte_offset() {
    let t = trial("qtm_bad_size", 10);
    for (size, what) in [(3u32, "too small"), (0x7FFF_FFFF, "huge")] {
        let mut bad = size.to_le_bytes().to_vec();
        bad.extend(3u32.to_le_bytes());
        bad.extend([0u8; 16]);
        let b = Behaviour { inject_after: Some((4, bad)), ..Behaviour::default() };
        let server = MockQtmServer::start(t.clone(), b).unwrap();
        let mut c = QtmClient::connect("127.0.0.1", server.addr().port(), opts(0)).unwrap();
        let e = drain(&mut c).unwrap_err().to_string();
        assert!(e.contains(&format!("packet size field {size} (type 3) is outside")), "{what}: {e}");
        assert!(e.contains("byte ") && e.contains("of the stream"), "{what}: {e}");
    }
}

#[test]
fn inconsistent_data_packets_are_skipped_and_counted() {
    let t = trial("qtm_skip", 10);
    // A data packet whose only component claims more bytes than the packet has.
    let mut p = Vec::new();
    p.extend(0i64.to_le_bytes());
    p.extend(1u32.to_le_bytes());
    p.extend(1u32.to_le_bytes());
    p.extend(500u32.to_le_bytes());
    p.extend(1u32.to_le_bytes());
    let mut bad = encode_packet(3, &p);
    // ...followed by the normal stream on a new connection (the mock closes after injecting).
    bad.extend(encode_packet(6, &[1])); // an event packet is ignored
    let b = Behaviour { inject_after: Some((2, bad)), ..Behaviour::default() };
    let server = MockQtmServer::start(t.clone(), b).unwrap();
    let mut c = QtmClient::connect("127.0.0.1", server.addr().port(), opts(2)).unwrap();
    let frames = drain(&mut c).unwrap();
    assert_eq!(c.malformed_packets(), 1);
    assert_eq!(frames.len(), 10);
    assert_frames(&frames, &t, 0);
}

#[test]
fn a_silent_server_times_out_and_a_closed_port_is_refused() {
    let t = trial("qtm_silent", 3);
    let server = MockQtmServer::start(t, Behaviour { silent: true, ..Behaviour::default() }).unwrap();
    let o = QtmOptions { timeout: Duration::from_millis(300), ..QtmOptions::default() };
    let e = QtmClient::connect("127.0.0.1", server.addr().port(), o.clone()).unwrap_err().to_string();
    assert!(e.contains("timed out after 0.3 s waiting for the greeting"), "{e}");
    drop(server);
    // A port nobody listens on (bound then released).
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let e = QtmClient::connect("127.0.0.1", port, o).unwrap_err().to_string();
    assert!(e.starts_with(&format!("QTM 127.0.0.1:{port}: cannot connect")), "{e}");
}

#[test]
fn pipeline_with_a_qtm_source_publishes_the_stream() {
    let test = "qtm_pipeline";
    let t = trial(test, 30);
    let server =
        MockQtmServer::start(t.clone(), Behaviour { frame_interval: Duration::from_millis(2), ..Behaviour::default() })
            .unwrap();
    let dir = scratch(test);
    let text = format!(
        "prefix = \"{}\"\nmode = \"lossless\"\n\n[mocap]\nsource = \"qtm\"\nhost = \"127.0.0.1\"\nport = {}\ntimeout-s = 2\n",
        prefix(test),
        server.addr().port()
    );
    let (_, cfg) = load_config(&dir, &text);
    let (r, stats) = run_lingering(&cfg);
    assert_eq!(stats.frames, 30);
    assert_eq!(stats.source, format!("QTM 127.0.0.1:{}", server.addr().port()));
    assert_eq!(r.items.len(), 30);
    for (i, (h, m)) in r.items.iter().enumerate() {
        assert_eq!((h.sequence, h.frame_number), (i as u64, t.frame[i]));
        assert_eq!(m[0].name.as_str(), "A");
    }
    assert_end_of_stream(&r, 30);
}
