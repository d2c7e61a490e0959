//! The Xbus serial source over a pseudo-terminal: a writer thread plays an Xsens MTi (MTData2 frames
//! encoded from the bundled recording, with garbage and one corrupted frame in between) on the master
//! side; the source reads the slave side.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::device::{Row, play, rows, run_over_pty, stf, xbus_frame};

use std::time::{Duration, Instant};

use kinefuse_imu_acquisition::{Epoch, Next, PortSpec, Source, XbusSerialSource};
use kinefuse_pipeline::config::PipelineConfig;
use serialport::{SerialPort, TTYPort};

/// Rows of the recording played.
const ROWS: usize = 200;
/// The row whose frame is corrupted (one payload byte flipped: bad checksum).
const BAD: usize = 57;

/// The byte stream the fake device sends: garbage, frames (row `BAD` corrupted), more garbage.
fn stream(rows: &[Row]) -> Vec<u8> {
    let mut out = b"\x00\x13boot banner\xFA\x01\xFA".to_vec();
    for (i, r) in rows.iter().enumerate() {
        let mut f = xbus_frame(i as u16, r.t, r.g, r.a);
        if i == BAD {
            f[20] ^= 0x40;
        }
        out.extend_from_slice(&f);
        if i == 120 {
            out.extend_from_slice(b"\xFA\xFF\x36noise\x00\x00");
        }
    }
    out
}

fn check_epoch(e: &Epoch, rows: &[Row]) {
    let i = usize::try_from(e.index).unwrap();
    assert_ne!(i, BAD, "the corrupted frame must not be decoded");
    let r = &rows[i];
    assert_eq!(e.readings.len(), 1);
    let rd = &e.readings[0];
    assert_eq!(rd.sensor.as_str(), "imu_upper");
    assert_eq!(rd.status, 0);
    for k in 0..3 {
        assert_eq!(rd.gyro_radps[k], f64::from(r.g[k] as f32), "row {i} gyro {k}");
        assert_eq!(rd.specific_force_mps2[k], f64::from(r.a[k] as f32), "row {i} accel {k}");
    }
    assert!((e.time_s - r.t).abs() <= 0.5e-4 + 1e-9, "row {i}: time {} vs {}", e.time_s, r.t);
    assert_eq!(e.device_time_ns, i64::from(stf(r.t)) * 100_000);
    assert!(e.host_receive_ns.is_some_and(|h| h > 0));
}

#[test]
fn xbus_frames_over_a_pty_arrive_and_the_bad_one_is_lost_alone() {
    let rows = rows("imu_upper", ROWS);
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let path = slave.name().unwrap();
    let spec = PortSpec { path: path.clone(), imu: "imu_upper".into(), baud: 921_600 };
    let mut src = XbusSerialSource::open(&[spec], None).unwrap();
    assert!(!src.is_replay());
    assert!(src.describe().contains(&path));

    // Idle: Pending comes back within ~100 ms.
    let mut e = Epoch::default();
    let t0 = Instant::now();
    assert_eq!(src.next_epoch(&mut e).unwrap(), Next::Pending);
    assert!(t0.elapsed() < Duration::from_millis(400), "pending after {:?}", t0.elapsed());

    let writer = play(master, stream(&rows), Duration::ZERO, Duration::from_millis(300));
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        assert!(Instant::now() < deadline, "only {} epochs", got.len());
        match src.next_epoch(&mut e).unwrap() {
            Next::Epoch => {
                check_epoch(&e, &rows);
                got.push(e.index);
            }
            Next::Pending => {}
            Next::End => break,
        }
    }
    writer.join().unwrap();
    let want: Vec<u64> = (0..ROWS as u64).filter(|&i| i != BAD as u64).collect();
    assert_eq!(got, want, "every good frame, in order, the bad one alone missing");

    let stats = src.stats();
    assert_eq!(stats.len(), 1);
    let s = stats[0].1;
    assert_eq!(s.frames, ROWS as u64 - 1);
    assert_eq!(s.bad_checksums, 1, "{s}");
    assert!(s.resyncs >= 2, "{s}");
    assert!(s.bytes_skipped > 0, "{s}");
    assert_eq!(s.counter_gaps, 1, "{s}");
    let summary = src.summary().unwrap();
    assert!(summary.contains("bad checksums 1"), "{summary}");
    drop(slave);
}

#[test]
fn full_run_over_a_pty_publishes_every_good_frame() {
    let rows = rows("imu_upper", ROWS);
    let (r, stats, _) = run_over_pty(
        "serial-pty-run",
        |path| {
            format!(
                "source = \"xbus\"\nports = [{{ path = '{path}', imu = \"imu_upper\", baud = 921600 }}]\n\
                 wait-for-subscribers = 1\n"
            )
        },
        &[],
        stream(&rows),
    );

    assert_eq!(r.items.len(), ROWS - 1, "{stats}");
    for (j, s) in r.items.iter().enumerate() {
        assert_eq!(s.sequence, j as u64);
        let i = usize::try_from(s.epoch).unwrap();
        assert_eq!(i, if j < BAD { j } else { j + 1 });
        let row = &rows[i];
        assert_eq!(s.sensor.as_str(), "imu_upper");
        assert!((s.time_s - row.t).abs() <= 0.5e-4 + 1e-9);
        for k in 0..3 {
            assert_eq!(s.gyro_radps[k], f64::from(row.g[k] as f32));
            assert_eq!(s.specific_force_mps2[k], f64::from(row.a[k] as f32));
        }
    }
    common::assert_end_of_stream(&r, ROWS as u64 - 1);
    assert_eq!(stats.samples, ROWS as u64 - 1);
    let report = stats.source_report.clone().unwrap();
    assert!(report.contains("bad checksums 1"), "{report}");
    assert!(stats.to_string().contains("bad checksums 1"), "{stats}");
}

#[test]
fn xbus_config_parses_with_defaults_and_rejects_unknown_keys() {
    use kinefuse_pipeline::config::{SourceSection, XbusPort};
    let p = std::path::Path::new("pipeline.toml");
    let cfg = PipelineConfig::parse(
        "prefix = \"x\"\n[imu]\nsource = \"xbus\"\nports = [{ path = \"/dev/ttyUSB0\", imu = \"imu_upper\", baud = \
         921600 }, { path = \"/dev/ttyUSB1\", imu = \"imu_lower\" }]\n",
        p,
    )
    .unwrap();
    let Some(SourceSection::Xbus(x)) = &cfg.imu else { panic!("not xbus: {:?}", cfg.imu) };
    assert_eq!(
        x.ports,
        [
            XbusPort { path: "/dev/ttyUSB0".into(), imu: "imu_upper".into(), baud: 921_600 },
            XbusPort { path: "/dev/ttyUSB1".into(), imu: "imu_lower".into(), baud: 921_600 },
        ]
    );
    assert!(!x.configure);
    assert_eq!(x.wait_for_subscribers, 0);
    let bad =
        "prefix = \"x\"\n[imu]\nsource = \"xbus\"\nports = [{ path = \"/dev/ttyUSB0\", imu = \"a\", bauds = 1 }]\n";
    assert!(PipelineConfig::parse(bad, p).is_err());
    // A port that does not exist is an error naming it.
    let missing =
        "prefix = \"x\"\n[imu]\nsource = \"xbus\"\nports = [{ path = \"/dev/kinefuse-no-such-tty\", imu = \"a\" }]\n";
    let cfg = PipelineConfig::parse(missing, p).unwrap();
    let err = kinefuse_imu_acquisition::open_source(&cfg).err().expect("open must fail").to_string();
    assert!(err.contains("/dev/kinefuse-no-such-tty"), "{err}");
}

/// Two devices whose clocks differ by 5 s and 200 ppm, sampled at the same instants: with
/// `time-base = "host"` their samples land on one time base (the host's, through each port's clock fit);
/// with the default device time base they stay 5 s apart.
#[test]
fn two_devices_land_on_one_host_time_base() {
    use kinefuse_imu_acquisition::TimeBase;
    use std::io::Write;
    let rows = rows("imu_upper", 150);
    let run = |time_base: TimeBase| -> Vec<(String, u64, f64)> {
        let (ma, sa) = TTYPort::pair().expect("pty pair");
        let (mb, sb) = TTYPort::pair().expect("pty pair");
        let ports: Vec<(String, String, Box<dyn SerialPort>)> = vec![
            ("pty-a".into(), "imu_upper".into(), Box::new(sa)),
            ("pty-b".into(), "imu_lower".into(), Box::new(sb)),
        ];
        let mut src = XbusSerialSource::from_ports(ports).unwrap().with_time_base(time_base);
        let rows2 = rows.clone();
        let writer = std::thread::spawn(move || {
            let (mut ma, mut mb) = (ma, mb);
            // Written at the recording's own rate (the device clocks tick in real time).
            let start = Instant::now();
            let t0 = rows2[0].t;
            for (i, r) in rows2.iter().enumerate() {
                let due = start + Duration::from_secs_f64(r.t - t0);
                std::thread::sleep(due.saturating_duration_since(Instant::now()));
                let t_b = 5.0 + r.t * (1.0 + 200e-6);
                ma.write_all(&xbus_frame(i as u16, r.t, r.g, r.a)).unwrap();
                mb.write_all(&xbus_frame(i as u16, t_b, r.g, r.a)).unwrap();
            }
            std::thread::sleep(Duration::from_millis(300));
            drop((ma, mb));
        });
        let mut got = Vec::new();
        let mut e = Epoch::default();
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            assert!(Instant::now() < deadline);
            match src.next_epoch(&mut e).unwrap() {
                Next::Epoch => got.push((e.readings[0].sensor.as_str().to_string(), e.index, e.time_s)),
                Next::Pending => {}
                Next::End => break,
            }
        }
        writer.join().unwrap();
        got
    };
    let pairs = |got: &[(String, u64, f64)]| -> Vec<f64> {
        let a: std::collections::BTreeMap<u64, f64> =
            got.iter().filter(|g| g.0 == "imu_upper").map(|g| (g.1, g.2)).collect();
        got.iter().filter(|g| g.0 == "imu_lower").filter_map(|g| a.get(&g.1).map(|ta| g.2 - ta)).collect()
    };
    let device = pairs(&run(TimeBase::Device));
    assert_eq!(device.len(), rows.len());
    assert!(device.iter().all(|d| (d - 5.0).abs() < 0.01), "device clocks are 5 s apart");
    let host = pairs(&run(TimeBase::Host));
    assert_eq!(host.len(), rows.len());
    // After the fits have a few points, both devices' samples of one instant agree to within the
    // scheduling latency the lower-envelope fit removes: observed 0.15–2.6 ms here; the bound is one
    // sample period at 100 Hz, against the 5 s of the device clocks.
    let worst = host[20..].iter().fold(0.0f64, |m, d| m.max(d.abs()));
    println!("host time base: worst |Δt| after 20 samples {:.3} ms", worst * 1e3);
    assert!(worst < 0.010, "host time base: samples of one instant {worst} s apart");
}
