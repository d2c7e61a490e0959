//! The VectorNav and text serial sources over pseudo-terminals: a writer thread plays the device
//! (frames / lines generated from the bundled recording, with garbage and one corrupted frame or line)
//! on the master side; the source reads the slave side.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::device::{Row, play, rows, run_over_pty};

use std::time::{Duration, Instant};

use kinefuse_imu_acquisition::{Epoch, Next, PortSpec, SerialProtocol, SerialSource, Source};
use kinefuse_pipeline::config::{PipelineConfig, SourceSection};
use kinefuse_protocols::text::TextConfig;
use kinefuse_protocols::vectornav;
use serialport::{SerialPort, TTYPort};

/// Rows of the recording played.
const ROWS: usize = 200;
/// The row whose frame / line is corrupted.
const BAD: usize = 57;

fn startup_ns(t: f64) -> u64 {
    (t * 1e9).round() as u64
}

/// A VectorNav binary frame: Common group, TimeStartup + AngularRate + Accel (little-endian), CRC.
fn vn_frame(r: &Row) -> Vec<u8> {
    let mask: u16 =
        1 << vectornav::common::TIME_STARTUP | 1 << vectornav::common::ANGULAR_RATE | 1 << vectornav::common::ACCEL;
    let mut p = startup_ns(r.t).to_le_bytes().to_vec();
    for v in r.g.iter().chain(&r.a) {
        p.extend_from_slice(&(*v as f32).to_le_bytes());
    }
    vectornav::build_frame(0x01, &[mask], &p)
}

/// The VectorNav byte stream: garbage, frames (row `BAD` corrupted), noise in the middle.
fn vn_stream(rows: &[Row]) -> Vec<u8> {
    let mut out = b"\x00VN-100 boot\xFA\x01".to_vec();
    for (i, r) in rows.iter().enumerate() {
        let mut f = vn_frame(r);
        if i == BAD {
            f[12] ^= 0x20;
        }
        out.extend_from_slice(&f);
        if i == 120 {
            out.extend_from_slice(b"\xFA\x01noise");
        }
    }
    out
}

fn micros(t: f64) -> u32 {
    (t * 1e6).round() as u32
}

/// Text lines `micros,ax,ay,az,gx,gy,gz` (values printed exactly), a boot banner, row `BAD` garbled.
fn text_stream(rows: &[Row]) -> Vec<u8> {
    let mut out = String::from("MPU6050 ready\r\n");
    for (i, r) in rows.iter().enumerate() {
        if i == BAD {
            out.push_str(&format!("{},{},x{},{}\r\n", micros(r.t), r.a[0], r.a[1], r.a[2]));
            continue;
        }
        out.push_str(&format!("{},{},{},{},{},{},{}\r\n", micros(r.t), r.a[0], r.a[1], r.a[2], r.g[0], r.g[1], r.g[2]));
    }
    out.into_bytes()
}

/// The text format of [`text_stream`] (the TOML of `kinefuse decode --protocol text --config`).
const TEXT_FORMAT: &str = "separator = \",\"\nprefix = \"\"\ntime-column = 0\ntime-unit = \"micros\"\naccel-columns = [1, 2, 3]\n\
                           gyro-columns = [4, 5, 6]\naccel-scale-mps2 = [1.0, 1.0, 1.0]\ngyro-scale-radps = [1.0, 1.0, 1.0]\n";

/// Reads `src` to its end.
fn read_all(src: &mut SerialSource) -> Vec<Epoch> {
    let mut got = Vec::new();
    let mut e = Epoch::default();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        assert!(Instant::now() < deadline, "only {} epochs", got.len());
        match src.next_epoch(&mut e).unwrap() {
            Next::Epoch => got.push(e.clone()),
            Next::Pending => {}
            Next::End => return got,
        }
    }
}

/// The good rows, in order (the bad one missing), each as the epoch `k` of `got`.
fn good_rows(rows: &[Row]) -> Vec<(usize, Row)> {
    rows.iter().copied().enumerate().filter(|(i, _)| *i != BAD).collect()
}

#[test]
fn vectornav_frames_over_a_pty_arrive_and_the_bad_one_is_lost_alone() {
    let rows = rows("imu_middle", ROWS);
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let path = slave.name().unwrap();
    let spec = PortSpec { path: path.clone(), imu: "imu_middle".into(), baud: 115_200 };
    let mut src = SerialSource::open_protocol(&[spec], &SerialProtocol::Vectornav).unwrap();
    assert!(src.describe().starts_with("vectornav "), "{}", src.describe());
    let writer = play(master, vn_stream(&rows), Duration::ZERO, Duration::from_millis(300));
    let got = read_all(&mut src);
    writer.join().unwrap();
    let want = good_rows(&rows);
    assert_eq!(got.len(), want.len(), "every good frame, the bad one alone missing");
    for (k, (e, (i, r))) in got.iter().zip(&want).enumerate() {
        assert_eq!(e.index, k as u64, "VectorNav has no counter: the sample count");
        let rd = &e.readings[0];
        assert_eq!(rd.sensor.as_str(), "imu_middle");
        assert_eq!(rd.status, 0);
        for c in 0..3 {
            assert_eq!(rd.gyro_radps[c], f64::from(r.g[c] as f32), "row {i} gyro {c}");
            assert_eq!(rd.specific_force_mps2[c], f64::from(r.a[c] as f32), "row {i} accel {c}");
        }
        assert_eq!(e.device_time_ns, startup_ns(r.t) as i64, "row {i}: TimeStartup is the device time");
        assert!((e.time_s - r.t).abs() < 1e-9, "row {i}");
        assert!(e.host_receive_ns.is_some_and(|h| h > 0));
    }
    let s = src.stats()[0].1;
    assert_eq!(s.frames, ROWS as u64 - 1);
    assert_eq!(s.bad_checksums, 1, "{s}");
    assert!(s.bytes_skipped > 0, "{s}");
    assert!(src.summary().unwrap().contains("bad checksums 1"));
    drop(slave);
}

#[test]
fn text_lines_without_a_time_column_are_stamped_with_the_host_clock() {
    let rows = rows("imu_middle", ROWS);
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let path = slave.name().unwrap();
    let cfg = TextConfig {
        time_column: None,
        accel_columns: Some([1, 2, 3]),
        gyro_columns: Some([4, 5, 6]),
        ..TextConfig::from_toml(TEXT_FORMAT).unwrap()
    };
    let spec = PortSpec { path, imu: "imu_middle".into(), baud: 115_200 };
    let mut src = SerialSource::open_protocol(&[spec], &SerialProtocol::Text(cfg)).unwrap();
    let before = kinefuse_msgs::monotonic_ns();
    let writer = play(master, text_stream(&rows[..60]), Duration::ZERO, Duration::from_millis(300));
    let got = read_all(&mut src);
    writer.join().unwrap();
    assert_eq!(got.len(), 59);
    let mut last = 0;
    for e in &got {
        let host = e.host_receive_ns.unwrap();
        assert!(host >= before && host >= last);
        assert_eq!(e.device_time_ns, host, "no time column: the host receive time");
        assert!((e.time_s - host as f64 * 1e-9).abs() < 1e-6);
        last = host;
    }
    let s = src.stats()[0].1;
    assert_eq!(s.malformed, 2, "banner + garbled line: {s}");
    let summary = src.summary().unwrap();
    assert!(summary.contains("last bad input: line"), "{summary}");
    drop(slave);
}

#[test]
fn full_text_run_over_a_pty_publishes_every_good_line() {
    let rows = rows("imu_middle", ROWS);
    let (r, stats, path) = run_over_pty(
        "text-pty-run",
        |path| {
            format!(
                "source = \"text\"\nports = [{{ path = '{path}', imu = \"imu_middle\" }}]\n\
                 format-file = \"mpu.toml\"\nwait-for-subscribers = 1\n"
            )
        },
        &[("mpu.toml", TEXT_FORMAT)],
        text_stream(&rows),
    );

    let want = good_rows(&rows);
    assert_eq!(r.items.len(), want.len(), "{stats}");
    for (j, (s, (i, row))) in r.items.iter().zip(&want).enumerate() {
        assert_eq!(s.sequence, j as u64);
        assert_eq!(s.sensor.as_str(), "imu_middle");
        assert_eq!(s.device_time_ns, i64::from(micros(row.t)) * 1000, "row {i}: the time column");
        assert!((s.time_s - row.t).abs() <= 0.5e-6 + 1e-12, "row {i}");
        assert_eq!(s.gyro_radps, row.g, "row {i}: printed exactly, scale 1");
        assert_eq!(s.specific_force_mps2, row.a, "row {i}");
    }
    common::assert_end_of_stream(&r, want.len() as u64);
    let report = stats.source_report.clone().unwrap();
    assert!(report.starts_with(&format!("{path} (imu_middle): {} samples", want.len())), "{report}");
    assert!(report.contains("malformed 2"), "{report}");
}

#[test]
fn serial_and_candump_sections_parse_with_defaults_and_reject_unknown_keys() {
    let p = std::path::Path::new("pipeline.toml");
    let cfg = PipelineConfig::parse(
        "prefix = \"x\"\n[imu]\nsource = \"vectornav\"\nports = [{ path = \"/dev/ttyUSB0\", imu = \"a\" }]\n",
        p,
    )
    .unwrap();
    let Some(SourceSection::Vectornav(v)) = &cfg.imu else { panic!("{:?}", cfg.imu) };
    assert_eq!(v.ports[0].baud, 115_200);
    assert_eq!(v.wait_for_subscribers, 0);

    let cfg = PipelineConfig::parse(
        "prefix = \"x\"\n[imu]\nsource = \"text\"\nports = [{ path = \"/dev/ttyACM0\", imu = \"a\", baud = 57600 \
         }]\n[imu.format]\nseparator = \",\"\ntime-column = 0\n",
        p,
    )
    .unwrap();
    let Some(SourceSection::Text(t)) = &cfg.imu else { panic!("{:?}", cfg.imu) };
    let f = t.format.clone().unwrap();
    assert_eq!((f.separator.as_deref(), f.time_column), (Some(","), Some(0)));
    assert_eq!(f.prefix, TextConfig::default().prefix, "unset keys keep the decoder's defaults");
    assert!(
        PipelineConfig::parse("prefix = \"x\"\n[imu]\nsource = \"text\"\nports = []\nformat = { time-colum = 0 }\n", p)
            .is_err()
    );
    let both = PipelineConfig::parse(
        "prefix = \"x\"\n[imu]\nsource = \"text\"\nports = [{ path = \"/dev/null\", imu = \"a\" }]\nformat = \
         {}\nformat-file = \"f.toml\"\n",
        p,
    )
    .unwrap();
    let e = kinefuse_imu_acquisition::open_source(&both).err().expect("both").to_string();
    assert!(e.contains("not both"), "{e}");

    let cfg = PipelineConfig::parse(
        "prefix = \"x\"\n[imu]\nsource = \"candump\"\nfile = \"bus.log\"\nnodes = [{ imu = \"a\" }, { imu = \"b\", \
         id-base = 0x100, interface = \"can1\" }]\ntiming = \"realtime\"\n",
        p,
    )
    .unwrap();
    let Some(SourceSection::Candump(c)) = &cfg.imu else { panic!("{:?}", cfg.imu) };
    assert_eq!(c.dbc, None);
    assert_eq!(c.nodes[1].id_base, 0x100);
    assert_eq!(c.nodes[1].interface.as_deref(), Some("can1"));
    assert!(
        PipelineConfig::parse(
            "prefix = \"x\"\n[imu]\nsource = \"candump\"\nfile = \"b.log\"\nnodes = [{ imu = \"a\", base = 1 }]\n",
            p
        )
        .is_err()
    );
    let e = kinefuse_imu_acquisition::open_source(&cfg).err().expect("missing log").to_string();
    assert!(e.contains("bus.log"), "{e}");
}
