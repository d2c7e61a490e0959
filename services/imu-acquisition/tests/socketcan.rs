//! `source = "socketcan"`: the socket path's decoding on the frames of the shipped capture, and a real
//! socket on a `vcan` interface where one can be had.
//!
//! 1. Every frame of `data/can/pendulum_T1_xsens_can.log` becomes the socket frame SocketCAN would deliver
//!    (`to_socket_frame`), goes through the reader thread's pure step (`socket_event`: `classify` and the
//!    event) into a [`SocketCanSource`] (`from_events`), with error frames (a controller problem, a bus-off,
//!    the restart) and a frame of an unknown id among them: the epochs equal those of the candump file
//!    replay of the capture, and the error frames are counted by kind.
//! 2. On a `vcan` interface (an existing one, `KINEFUSE_VCAN=<name>`, or one this test creates, as root with
//!    the vcan module), a writer socket sends the first rows of the capture and the source reads them off
//!    its own socket. Without vcan (this project's build machine has no vcan module) the test says why on
//!    stderr and returns.
#![cfg(target_os = "linux")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::device::{CAPTURE_NODES, shipped_capture};

use std::process::Command;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use kinefuse_imu_acquisition::socketcan::socket_event;
use kinefuse_imu_acquisition::{CanNodeSpec, CandumpSource, Epoch, Next, SocketCanSource, Source, TimeBase};
use kinefuse_protocols::can::CanRecord;
use kinefuse_protocols::can::candump::parse_log;
use kinefuse_protocols::can::socket::{CanAnyFrame, SocketCanReader, to_socket_frame};
use socketcan::CanErrorFrame;
use socketcan::errors::{CAN_ERR_BUSOFF, CAN_ERR_CRTL, CAN_ERR_RESTARTED};

fn nodes() -> Vec<CanNodeSpec> {
    CAPTURE_NODES
        .iter()
        .map(|(imu, base)| CanNodeSpec { imu: imu.to_string(), id_base: *base, interface: None })
        .collect()
}

fn capture_records() -> Vec<CanRecord> {
    let text = std::fs::read_to_string(shipped_capture()).unwrap();
    parse_log(&text).map(|r| r.unwrap()).collect()
}

/// Every epoch of a source until it ends (or, for a live source that never ends, until `want` epochs or the
/// deadline).
fn epochs(source: &mut dyn Source, want: usize, deadline: Duration) -> Vec<Epoch> {
    let start = Instant::now();
    let mut out = Vec::new();
    let mut e = Epoch::default();
    while out.len() < want && start.elapsed() < deadline {
        match source.next_epoch(&mut e).unwrap() {
            Next::Epoch => out.push(e.clone()),
            Next::Pending => {}
            Next::End => break,
        }
    }
    out
}

/// The live epochs carry the replay's device data (index, times, readings) and their own arrival stamps.
fn assert_same_epochs(live: &[Epoch], file: &[Epoch]) {
    assert_eq!(live.len(), file.len(), "epoch counts");
    for (j, (a, b)) in live.iter().zip(file).enumerate() {
        assert_eq!(
            (a.index, a.time_s.to_bits(), a.device_time_ns),
            (b.index, b.time_s.to_bits(), b.device_time_ns),
            "{j}"
        );
        assert_eq!(a.readings, b.readings, "readings of epoch {j}");
        assert!(a.host_receive_ns.is_some() && a.replay_time_s.is_none(), "epoch {j} is not stamped as live");
    }
}

fn file_epochs() -> Vec<Epoch> {
    let mut file = CandumpSource::open(&shipped_capture(), None, None, &nodes()).unwrap();
    epochs(&mut file, usize::MAX, Duration::from_secs(60))
}

fn error_frame(classes: u32, data: &[u8]) -> CanAnyFrame {
    CanAnyFrame::Error(CanErrorFrame::new_error(classes, data).unwrap())
}

#[test]
fn socket_frames_of_the_capture_decode_as_the_file_replay_does() {
    let (tx, rx) = mpsc::channel();
    let records = capture_records();
    for (i, rec) in records.iter().enumerate() {
        let frame = to_socket_frame(&rec.frame).expect("a frame SocketCAN can carry");
        // Arrival stamps on the host monotonic clock: here the capture's receive times.
        tx.send(socket_event(&frame, "can0", rec.time_us)).unwrap();
        let t = rec.time_us;
        match i {
            1000 => tx.send(socket_event(&error_frame(CAN_ERR_CRTL, &[0, 0x10]), "can0", t)).unwrap(),
            2000 => {
                tx.send(socket_event(&error_frame(CAN_ERR_BUSOFF, &[]), "can0", t)).unwrap();
                tx.send(socket_event(&error_frame(CAN_ERR_RESTARTED, &[]), "can0", t)).unwrap();
            }
            3000 => {
                let unknown = to_socket_frame(&kinefuse_protocols::can::CanFrame { id: 0x7F0, ..rec.frame.clone() });
                tx.send(socket_event(&unknown.unwrap(), "can0", t)).unwrap();
            }
            _ => {}
        }
    }
    drop(tx);
    let mut live = SocketCanSource::from_events("can0", rx, None, None, &nodes(), TimeBase::Device).unwrap();
    let got = epochs(&mut live, usize::MAX, Duration::from_secs(60));
    let file = file_epochs();
    assert_eq!(file.len(), 4 * 1024);
    assert_same_epochs(&got, &file);
    let report = live.summary().unwrap();
    assert!(
        report.contains("3 error frames (bus-off 1, restarted 1, controller 1, protocol 0, no-ack 0; last: restarted)"),
        "{report}"
    );
    assert!(report.contains("1 frames with ids not in the DBC (0x7F0 ×1)"), "{report}");
    assert!(report.contains("imu_static @ 0x300: 1024 samples; frames decoded 1024"), "{report}");
}

/// A vcan interface to use and whether this test created it; `Err(why)` when there is none.
fn vcan() -> Result<(String, bool), String> {
    if let Ok(name) = std::env::var("KINEFUSE_VCAN") {
        return Ok((name, false));
    }
    let name = format!("kfvcan{}", std::process::id() % 10_000);
    let ip = |args: &[&str]| -> Result<(), String> {
        let out = Command::new("ip").args(args).output().map_err(|e| format!("cannot run `ip`: {e}"))?;
        if out.status.success() {
            Ok(())
        } else {
            Err(format!("`ip {}`: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim()))
        }
    };
    ip(&["link", "add", "dev", &name, "type", "vcan"])?;
    if let Err(e) = ip(&["link", "set", "up", &name]) {
        let _ = ip(&["link", "del", &name]);
        return Err(e);
    }
    Ok((name, true))
}

#[test]
fn a_vcan_interface_carries_the_capture_through_the_socket() {
    let (iface, created) = match vcan() {
        Ok(v) => v,
        Err(why) => {
            eprintln!("SKIPPED (no vcan interface: {why}); set KINEFUSE_VCAN=<an up vcan interface> to run it");
            return;
        }
    };
    let rows = 200;
    let mut live = SocketCanSource::open(&iface, None, None, &nodes(), TimeBase::Device).unwrap();
    let writer = SocketCanReader::open(&iface, Duration::from_millis(50)).unwrap();
    let records = capture_records();
    let sender = std::thread::spawn(move || {
        for chunk in records[..rows * 20].chunks(20) {
            for r in chunk {
                writer.write(&r.frame).unwrap();
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    // The last sample of each node stays open until a next SampleTime that never comes.
    let want = 4 * (rows - 1);
    let got = epochs(&mut live, want, Duration::from_secs(20));
    sender.join().unwrap();
    let report = live.summary().unwrap();
    drop(live);
    if created {
        let _ = Command::new("ip").args(["link", "del", &iface]).status();
    }
    assert_same_epochs(&got, &file_epochs()[..want]);
    assert!(report.contains("0 frames of no node"), "{report}");
}
