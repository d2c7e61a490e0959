//! `kinefuse decode` on the fixture captures of kinefuse-protocols.

use std::path::PathBuf;
use std::process::{Command, Output};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../protocols/tests/fixtures").join(name)
}

fn decode(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kinefuse")).arg("decode").args(args).output().expect("run kinefuse")
}

fn rows(o: &Output) -> Vec<Vec<String>> {
    let text = String::from_utf8_lossy(&o.stdout);
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("time_s,sensor,gx,gy,gz,ax,ay,az"));
    lines.map(|l| l.split(',').map(str::to_string).collect()).collect()
}

fn num(s: &str) -> f64 {
    s.parse().unwrap_or_else(|_| panic!("not a number: {s:?}"))
}

#[test]
fn xbus_capture() {
    let o = decode(&["--protocol", "xbus", fixture("xbus-capture.bin").to_str().expect("utf-8 path")]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = rows(&o);
    assert_eq!(r.len(), 3);
    assert!((num(&r[0][0]) - 2968.6846).abs() < 1e-9);
    assert_eq!(r[0][2..], ["", "", "", "", "", ""], "the golden packet has no gyro/accel");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("frames decoded 3, bad checksums 1, resyncs 2")
            && err.contains("truncated 1")
            && err.contains("other messages 1"),
        "{err}"
    );
}

#[test]
fn vectornav_capture() {
    let o = decode(&["--protocol", "vectornav", fixture("vectornav-capture.bin").to_str().expect("path")]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = rows(&o);
    assert_eq!(r.len(), 2);
    assert_eq!(num(&r[0][0]), 1.0);
    let v: Vec<f64> = r[0][2..].iter().map(|s| num(s)).collect();
    for (got, want) in v.iter().zip([0.01, -0.02, 0.03, 0.1, -0.2, -9.81]) {
        assert!((got - want).abs() < 1e-6, "{v:?}");
    }
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("frames decoded 2, bad checksums 1") && err.contains("truncated 1"), "{err}");
}

#[test]
fn mpu6050_text_capture() {
    let o = decode(&["--protocol", "text", fixture("mpu6050-capture.txt").to_str().expect("path")]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = rows(&o);
    assert_eq!(r.len(), 3);
    assert_eq!(r[0][0], "", "no time column in the i2cdevlib format");
    assert!((num(&r[0][7]) - 15148.0 / 16384.0 * 9.80665).abs() < 1e-9);
    assert!((num(&r[1][2]) - 1f64.to_radians()).abs() < 1e-12);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("frames decoded 3") && err.contains("malformed 5"), "{err}");
}

#[test]
fn text_capture_with_config_unwraps_micros() {
    let o = decode(&[
        "--protocol",
        "text",
        "--config",
        fixture("text-csv.toml").to_str().expect("path"),
        fixture("text-csv.txt").to_str().expect("path"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = rows(&o);
    assert_eq!(r.len(), 2);
    assert!((num(&r[1][0]) - num(&r[0][0]) - 796e-6).abs() < 1e-9, "{r:?}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("line 2:"));
}

#[test]
fn candump_capture() {
    let o = decode(&["--protocol", "candump", fixture("xsens-can.log").to_str().expect("path")]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = rows(&o);
    assert_eq!(r.len(), 3);
    assert!((num(&r[0][0]) - 2968.6846).abs() < 1e-9);
    assert_eq!(num(&r[0][7]), 9.8203125);
    assert_eq!(num(&r[0][2]), -3.0 / 512.0);
    assert_eq!(r[2][5], "", "short accel frame dropped");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("frames decoded 3") && err.contains("counter gaps 1") && err.contains("malformed 2"), "{err}");
}

#[test]
fn unreadable_file_fails_clearly() {
    let o = decode(&["--protocol", "xbus", "/nonexistent/capture.bin"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("reading capture /nonexistent/capture.bin"), "{err}");
    let o = decode(&[
        "--protocol",
        "candump",
        "--dbc",
        "/nonexistent.dbc",
        fixture("xsens-can.log").to_str().expect("path"),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("reading DBC /nonexistent.dbc"));
}

#[test]
fn candump_capture_of_several_devices_decodes_every_device() {
    // The shipped pendulum capture: four MTi at id bases 0x000, 0x100, 0x200, 0x300, 1024 samples each.
    let log = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/can/pendulum_T1_xsens_can.log");
    let o = decode(&["--protocol", "candump", log.to_str().expect("path")]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = rows(&o);
    let mut per_sensor = std::collections::BTreeMap::<String, Vec<(f64, f64)>>::new();
    for row in &r {
        let a: Vec<f64> = row[5..8].iter().map(|s| num(s)).collect();
        let norm = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        per_sensor.entry(row[1].clone()).or_default().push((num(&row[0]), norm));
    }
    assert_eq!(per_sensor.keys().collect::<Vec<_>>(), ["0", "1", "2", "3"]);
    for (sensor, v) in &per_sensor {
        assert_eq!(v.len(), 1024, "sensor {sensor}");
        assert!(v.windows(2).all(|w| w[1].0 > w[0].0), "sensor {sensor}: time not increasing");
    }
    // Sensor 3 sits on the fixed frame: gravity alone.
    let s3 = &per_sensor["3"];
    let mean = s3.iter().map(|(_, n)| n).sum::<f64>() / s3.len() as f64;
    assert!((mean - 9.81).abs() < 0.05 && s3.iter().all(|(_, n)| (n - 9.81).abs() < 0.5), "mean {mean}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("frames decoded 4096") && err.contains("other messages 0"), "{err}");
}
