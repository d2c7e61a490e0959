//! The candump source end to end: a candump log generated from the whole bundled recording (four Xsens
//! MTi nodes at CAN id bases 0x000 … 0x300: SampleTime 0x005, GroupCounter 0x006, RateOfTurn 0x032 at
//! 2^-9 rad/s and Acceleration 0x034 at 2^-8 m/s², big-endian i16) is published by `run` and every
//! sample arrives with the file's values within the CAN quantisation; one dropped sample group is
//! counted as a GroupCounter gap, one garbage line as a bad line.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::device::{hex, i16s, stf};

use std::collections::HashMap;
use std::fmt::Write as _;
use std::time::Duration;

use kinefuse_imu_acquisition::run_with;
use kinefuse_io::read_imu_csv;

/// The sample group left out of the log: node 1 (`imu_middle`), row 300.
const DROPPED: (usize, usize) = (1, 300);

/// The log: one group per node and row, nodes interleaved, a garbage line and an unknown id.
fn candump_log(rec: &kinefuse_io::ImuRecording) -> String {
    let mut s = String::new();
    for (i, &t) in rec.time_s.iter().enumerate() {
        for (k, imu) in rec.imus.iter().enumerate() {
            if (k, i) == DROPPED {
                continue;
            }
            let base = 0x100 * k as u32;
            let ts = 1_700_000_000.0 + t + k as f64 * 1e-4;
            let mut line = |id: u32, data: &[u8]| {
                writeln!(s, "({ts:.6}) can0 {:03X}#{}", base + id, hex(data)).unwrap();
            };
            line(0x005, &stf(t).to_be_bytes());
            line(0x006, &(i as u16).to_be_bytes());
            line(0x032, &i16s(imu.gyro_radps[i], 2f64.powi(-9)));
            line(0x034, &i16s(imu.accel_mps2[i], 2f64.powi(-8)));
        }
        if i == 100 {
            s.push_str("this is not a candump line\n");
            writeln!(s, "(1700000000.500000) can0 3FF#0102").unwrap();
        }
    }
    s
}

#[test]
fn candump_log_of_the_bundled_trial_is_published_within_can_quantisation() {
    let rec = read_imu_csv(&common::bundled("imu.csv")).unwrap();
    let names: Vec<String> = rec.imus.iter().map(|m| m.name.clone()).collect();
    assert_eq!(names.len(), 4);
    let dir = common::scratch("candump-run");
    std::fs::write(dir.join("bus.log"), candump_log(&rec)).unwrap();
    let nodes: Vec<String> =
        names.iter().enumerate().map(|(k, n)| format!("{{ imu = \"{n}\", id-base = {} }}", 0x100 * k)).collect();
    let text = format!(
        "prefix = \"{}\"\nmode = \"lossless\"\n\n[imu]\nsource = \"candump\"\nfile = \"bus.log\"\nnodes = [{}]\n\
         timing = {{ speed = 40.0 }}\nwait-for-subscribers = 1\n",
        common::prefix("candump-run"),
        nodes.join(", ")
    );
    let (_, cfg) = common::load_config(&dir, &text);
    let probe = common::subscribe(&cfg);
    let run_cfg = cfg.clone();
    let opts = common::device_options(Duration::from_secs(10));
    let runner = std::thread::spawn(move || run_with(&run_cfg, &opts, &|| false));
    let r = probe.receive(|_| {}, || runner.is_finished());
    let stats = runner.join().unwrap().unwrap();

    let n = rec.n_samples();
    let want = 4 * n - 1;
    assert_eq!(r.items.len(), want, "{stats}");
    common::assert_end_of_stream(&r, want as u64);
    // Paced on the log's receive times: ~8 s of log at 40× ≥ 0.19 s.
    let span = rec.time_s[n - 1] - rec.time_s[0];
    assert!(stats.duration.as_secs_f64() >= 0.95 * span / 40.0, "{:?} for {span} s at 40×", stats.duration);

    let mut seen = HashMap::new();
    let (g_lsb, a_lsb) = (2f64.powi(-9), 2f64.powi(-8));
    for (j, s) in r.items.iter().enumerate() {
        assert_eq!(s.sequence, j as u64);
        let k = names.iter().position(|m| m == s.sensor.as_str()).expect("a configured node");
        let i = usize::try_from(s.epoch).unwrap();
        assert_ne!((k, i), DROPPED, "the dropped group cannot arrive");
        assert!(seen.insert((k, i), ()).is_none(), "{} row {i} twice", names[k]);
        let imu = &rec.imus[k];
        assert_eq!(s.status, 0);
        assert_eq!(s.device_time_ns, i64::from(stf(rec.time_s[i])) * 100_000, "SampleTimeFine of row {i}");
        assert!((s.time_s - rec.time_s[i]).abs() <= 0.5e-4 + 1e-9);
        for c in 0..3 {
            let (g, a) = (imu.gyro_radps[i][c], imu.accel_mps2[i][c]);
            assert!((s.gyro_radps[c] - g).abs() <= g_lsb / 2.0 + 1e-12, "{} row {i} gyro {c}", names[k]);
            assert!((s.specific_force_mps2[c] - a).abs() <= a_lsb / 2.0 + 1e-12, "{} row {i} accel {c}", names[k]);
            assert_eq!(s.gyro_radps[c] / g_lsb, (s.gyro_radps[c] / g_lsb).round(), "a multiple of the LSB");
        }
    }
    assert_eq!(seen.len(), want);
    let report = stats.source_report.clone().unwrap();
    assert!(report.contains(&format!("imu_middle @ 0x100: {} samples", n - 1)), "{report}");
    assert!(report.contains("counter gaps 1"), "{report}");
    assert!(report.contains("1 bad log lines"), "{report}");
}
