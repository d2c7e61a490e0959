//! The must-show of the serial path: the whole bundled pendulum trial played as three Xsens MTi devices
//! (one pseudo-terminal per IMU, Xbus MTData2 frames: PacketCounter, SampleTimeFine, Acceleration and
//! RateOfTurn as f32), read and published by imu-acquisition's `run`, collected by a probe subscriber
//! and written back as a wide CSV. The estimator (IMU-only pendulum config) run on that CSV and on the
//! original file gives the same estimates within what the wire loses: f32 rounding of the values and
//! the 100 µs SampleTimeFine resolution of the times.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::device::xbus_frame;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;
use std::time::Duration;

use kinefuse_batch::inputs::Overrides;
use kinefuse_batch::run::{EstimateOptions, Outcome, estimate};
use kinefuse_imu_acquisition::run_with;
use kinefuse_io::read_imu_csv;
use kinefuse_msgs::ImuSample;
use kinefuse_test_support::pipeline::pendulum_imu_only_estimator;
use serialport::{SerialPort, TTYPort};

/// The IMUs of the pendulum estimator config.
const IMUS: [&str; 3] = ["imu_upper", "imu_middle", "imu_lower"];

/// Plays one device: a boot banner, then every row's frame, a few frames per write.
fn play(mut master: TTYPort, frames: Vec<Vec<u8>>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        master.set_timeout(Duration::from_secs(5)).unwrap();
        std::thread::sleep(Duration::from_millis(500));
        master.write_all(b"\x00MTi boot\xFA").unwrap();
        for chunk in frames.chunks(8) {
            master.write_all(&chunk.concat()).unwrap();
            master.flush().unwrap();
            std::thread::sleep(Duration::from_millis(1));
        }
        std::thread::sleep(Duration::from_millis(500));
        drop(master);
    })
}

/// One row being rebuilt: time, then (gyro, accel) per IMU of [`IMUS`].
type WideRow = (f64, [Option<([f64; 3], [f64; 3])>; 3]);

/// The samples as a wide IMU CSV (rows by PacketCounter; values printed exactly).
fn write_wide_csv(path: &Path, samples: &[ImuSample]) -> usize {
    let mut rows: BTreeMap<u64, WideRow> = BTreeMap::new();
    for s in samples {
        let k = IMUS.iter().position(|n| *n == s.sensor.as_str()).expect("a configured IMU");
        let row = rows.entry(s.epoch).or_insert((s.time_s, [None; 3]));
        assert_eq!(row.0.to_bits(), s.time_s.to_bits(), "the devices share the trial's clock");
        assert!(row.1[k].replace((s.gyro_radps, s.specific_force_mps2)).is_none(), "{} twice", s.epoch);
    }
    let mut text = String::from("time_s");
    for n in IMUS {
        for c in ["gx", "gy", "gz", "ax", "ay", "az"] {
            write!(text, ",{n}_{c}").unwrap();
        }
    }
    text.push('\n');
    for (t, imus) in rows.values() {
        write!(text, "{t}").unwrap();
        for m in imus {
            let (g, a) = m.expect("every IMU in every row");
            for v in g.iter().chain(&a) {
                write!(text, ",{v}").unwrap();
            }
        }
        text.push('\n');
    }
    std::fs::write(path, text).unwrap();
    rows.len()
}

fn run_estimator(config: &Path, imu: &Path) -> Outcome {
    let opts = EstimateOptions {
        overrides: Overrides { imu: Some(imu.to_path_buf()), ..Overrides::default() },
        ..EstimateOptions::default()
    };
    estimate(config, &opts, &mut |_, _| {}).unwrap()
}

#[test]
fn estimates_from_three_xbus_ptys_match_the_file_replay() {
    let rec = read_imu_csv(&common::bundled("imu.csv")).unwrap();
    let n = rec.n_samples();
    let dir = common::scratch("pty-estimate");
    let mut ports = Vec::new();
    let mut masters = Vec::new();
    for name in IMUS {
        let (master, slave) = TTYPort::pair().expect("pty pair");
        let imu = rec.imus.iter().find(|m| m.name == name).unwrap();
        let frames =
            (0..n).map(|i| xbus_frame(i as u16, rec.time_s[i], imu.gyro_radps[i], imu.accel_mps2[i])).collect();
        ports.push(format!("{{ path = '{}', imu = \"{name}\" }}", slave.name().unwrap()));
        masters.push((master, frames, slave));
    }
    let text = format!(
        "prefix = \"{}\"\nmode = \"lossless\"\nbuffer = 8192\n\n[imu]\nsource = \"xbus\"\nports = [{}]\n\
         wait-for-subscribers = 1\n",
        common::prefix("pty-estimate"),
        ports.join(", ")
    );
    let (_, cfg) = common::load_config(&dir, &text);
    let probe = common::subscribe(&cfg);
    let run_cfg = cfg.clone();
    let opts = common::device_options(Duration::from_secs(10));
    let runner = std::thread::spawn(move || run_with(&run_cfg, &opts, &|| false));
    let mut slaves = Vec::new();
    let writers: Vec<_> = masters
        .into_iter()
        .map(|(m, f, s)| {
            slaves.push(s);
            play(m, f)
        })
        .collect();
    let r = probe.receive(|_| {}, || runner.is_finished());
    for w in writers {
        w.join().unwrap();
    }
    let stats = runner.join().unwrap().unwrap();
    drop(slaves);
    assert_eq!(r.items.len(), 3 * n, "{stats}");
    common::assert_end_of_stream(&r, 3 * n as u64);

    let wire_csv = dir.join("imu-from-pty.csv");
    assert_eq!(write_wide_csv(&wire_csv, &r.items), n);
    let config = pendulum_imu_only_estimator(&dir);
    let a = run_estimator(&config, &common::bundled("imu.csv"));
    let b = run_estimator(&config, &wire_csv);
    assert!(a.built.markers.is_empty() && a.inputs.markers.is_none(), "IMU only");

    assert_eq!(a.result.t_s.len(), b.result.t_s.len(), "same epochs");
    assert!(a.result.t_s.len() > 1000);
    let joints = a.rmsd.as_ref().unwrap().q_deg.len();
    let mut max_dq = 0f64;
    let mut max_dt = 0f64;
    for (k, (xa, xb)) in a.result.x.iter().zip(&b.result.x).enumerate() {
        max_dt = max_dt.max((a.result.t_s[k] - b.result.t_s[k]).abs());
        for j in 0..joints {
            max_dq = max_dq.max((xa[j] - xb[j]).abs());
        }
    }
    let (ra, rb) = (a.rmsd.unwrap(), b.rmsd.unwrap());
    let mut max_drmsd = 0f64;
    for j in 0..joints {
        let (qa, qb) = (ra.q_deg[j].unwrap(), rb.q_deg[j].unwrap());
        max_drmsd = max_drmsd.max((qa - qb).abs());
        eprintln!("joint {j}: q RMSD file {qa:.6}° vs PTY {qb:.6}°");
    }
    eprintln!(
        "max |Δq| {:.3e} rad ({:.3e}°), max |Δt| {max_dt:.1e} s, max |ΔRMSD| {max_drmsd:.3e}°",
        max_dq,
        max_dq.to_degrees()
    );
    assert!(max_dt <= 0.5e-4 + 1e-9, "epoch times differ by at most the SampleTimeFine rounding: {max_dt}");
    assert!(max_dq.to_degrees() < 0.05, "max |Δq| {}°", max_dq.to_degrees());
    assert!(max_drmsd < 0.01, "RMSD differs by {max_drmsd}°");
}
