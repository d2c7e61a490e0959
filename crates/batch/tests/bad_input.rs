//! Bad input: every error names the place — the file, and the key, name, line or time involved — and
//! offers what would have been valid (accepted keys, the file's IMUs or markers, close frame names).
//! Scratch configs and data files go to a per-test temporary folder.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::{Path, PathBuf};

use common::{TempDir, data, repo, toml_path};
use kinefuse_batch::run::{EstimateOptions, estimate};

fn pendulum_urdf() -> PathBuf {
    data("tcma/models/pendulum.urdf")
}

fn pendulum_imu() -> PathBuf {
    data("tcma/trials/pendulum_T1/imu.csv")
}

/// A small valid IMU-only pendulum config; `imu_section` replaces the `[[imu]]` entries, `extra` is
/// appended.
fn config(imu: &Path, imu_section: &str, extra: &str) -> String {
    format!(
        r#"[model]
urdf = {urdf}
gravity-mps2 = [0.0, -9.81, 0.0]

[data]
imu = {imu}

[filter]
dt-s = 0.0078125
end-s = 0.3

[initial]
q-rad = [0.0, 0.0, 0.08618436]
p0 = {{ q = 1.0, qd = 1.0, tau = 1.0 }}

[process-noise]
tau = 1.0

{imu_section}
{extra}
"#,
        urdf = toml_path(&pendulum_urdf()),
        imu = toml_path(imu),
    )
}

const IMUS: &str = r#"[[imu]]
name = "imu_upper"
gyro-covariance = 3e-4
accel-covariance = 3e-2

[[imu]]
name = "imu_middle"
gyro-covariance = 3e-4
accel-covariance = 3e-2

[[imu]]
name = "imu_lower"
gyro-covariance = 3e-4
accel-covariance = 3e-2
"#;

fn err(config: &Path, opts: &EstimateOptions) -> String {
    match estimate(config, opts, &mut |_, _| {}) {
        Ok(o) => panic!("{}: expected an error, got {} steps", config.display(), o.result.t_s.len()),
        Err(e) => e.to_string(),
    }
}

fn has(msg: &str, parts: &[&str]) {
    println!("---\n{msg}");
    for p in parts {
        assert!(msg.contains(p), "error message lacks `{p}`:\n{msg}");
    }
}

#[test]
fn the_base_config_is_valid() {
    // Every case below changes one thing in this config; it must run as it is.
    let dir = TempDir::new("base");
    let cfg = dir.write("base.toml", &config(&pendulum_imu(), IMUS, ""));
    let o = estimate(&cfg, &EstimateOptions::default(), &mut |_, _| {}).unwrap();
    assert_eq!(o.result.t_s.len(), 38, "128 Hz samples up to 0.3 s");
}

#[test]
fn typo_key_names_the_key_the_file_and_the_line() {
    let dir = TempDir::new("typo");
    let imus = IMUS.replacen("gyro-covariance", "gyro-covarance", 1);
    let cfg = dir.write("typo.toml", &config(&pendulum_imu(), &imus, ""));
    let line =
        std::fs::read_to_string(&cfg).unwrap().lines().position(|l| l.starts_with("gyro-covarance")).unwrap() + 1;
    let msg = err(&cfg, &EstimateOptions::default());
    has(&msg, &["typo.toml", "gyro-covarance", "gyro-covariance", &format!("line {line}")]);
    // A snake_case spelling is an unknown key too.
    let text = config(&pendulum_imu(), IMUS, "").replace("dt-s = ", "dt_s = ");
    let cfg = dir.write("snake.toml", &text);
    let msg = err(&cfg, &EstimateOptions::default());
    has(&msg, &["snake.toml", "dt_s"]);
    // A missing required key.
    let text = config(&pendulum_imu(), IMUS, "").replace("dt-s = 0.0078125\n", "");
    let cfg = dir.write("missing.toml", &text);
    has(&err(&cfg, &EstimateOptions::default()), &["missing.toml", "dt-s"]);
}

#[test]
fn unknown_imu_name_lists_the_files_imus() {
    let dir = TempDir::new("imu_name");
    let imus = IMUS.replacen("name = \"imu_upper\"", "name = \"imu_uper\"\nframe = \"imu_upper\"", 1);
    let cfg = dir.write("imu_name.toml", &config(&pendulum_imu(), &imus, ""));
    let msg = err(&cfg, &EstimateOptions::default());
    has(&msg, &["imu_uper", "imu.csv", "imu_upper, imu_middle, imu_lower"]);
}

#[test]
fn unknown_frame_suggests_the_close_name() {
    let dir = TempDir::new("frame");
    let imus = IMUS.replacen("name = \"imu_middle\"", "name = \"imu_middle\"\nframe = \"imu_midle\"", 1);
    let cfg = dir.write("frame.toml", &config(&pendulum_imu(), &imus, ""));
    let msg = err(&cfg, &EstimateOptions::default());
    has(&msg, &["frame.toml", "imu_midle", "did you mean", "imu_middle"]);
    // The same for a marker whose frame comes from a wrong prefix.
    let markers = format!("[data]\nmarkers = {}\n", toml_path(&data("tcma/trials/pendulum_T1/markers.trc")));
    let text = config(
        &pendulum_imu(),
        IMUS,
        "[markers]\nnames = [\"UpperO\"]\nframe-prefix = \"markr_\"\ncovariance = 4e-5\n",
    )
    .replacen("[data]\n", &markers, 1);
    let cfg = dir.write("marker_frame.toml", &text);
    let msg = err(&cfg, &EstimateOptions::default());
    has(&msg, &["marker_frame.toml", "UpperO", "markr_UpperO", "did you mean", "marker_UpperO"]);
}

#[test]
fn configured_marker_missing_from_the_trc_lists_the_trcs_markers() {
    let dir = TempDir::new("marker");
    let trc = data("tcma/trials/pendulum_T1/markers.trc");
    // `Ghost` has a frame (so the config itself is valid) but no column in the TRC.
    let text = config(
        &pendulum_imu(),
        IMUS,
        "[markers]\nnames = [\"UpperO\", \"Ghost\"]\nframes = { Ghost = \"marker_UpperX\" }\ncovariance = 4e-5\n",
    )
    .replacen("[data]\n", &format!("[data]\nmarkers = {}\n", toml_path(&trc)), 1);
    let cfg = dir.write("ghost.toml", &text);
    let msg = err(&cfg, &EstimateOptions::default());
    has(&msg, &["markers.trc", "Ghost", "StaticO", "UpperO", "Lower6"]);
}

#[test]
fn zero_torque_from_needs_a_tighten_section() {
    // The shipped IMU-only config has [zero-torque] but no [zero-torque.tighten].
    let cfg = repo("config/tcma/pendulum-imu.toml");
    let opts = EstimateOptions { zero_torque_from_s: Some(3.937), ..EstimateOptions::default() };
    let msg = err(&cfg, &opts);
    has(&msg, &["--zero-torque-from", "pendulum-imu.toml", "[zero-torque.tighten]"]);
    // And a config without any [zero-torque].
    let dir = TempDir::new("zt");
    let cfg = dir.write("no_zt.toml", &config(&pendulum_imu(), IMUS, ""));
    has(&err(&cfg, &opts), &["--zero-torque-from", "no_zt.toml", "[zero-torque.tighten]"]);
}

#[test]
fn truncated_imu_csv_names_file_and_line() {
    let dir = TempDir::new("truncated");
    let full = std::fs::read_to_string(pendulum_imu()).unwrap();
    let lines: Vec<&str> = full.lines().collect();
    // Header + 40 rows, then line 42 cut in the middle (no newline): what a copy interrupted looks like.
    let cut = &lines[41][..lines[41].len() / 2];
    let text = format!("{}\n{cut}", lines[..41].join("\n"));
    let imu = dir.write("imu.csv", &text);
    let cfg = dir.write("cfg.toml", &config(&imu, IMUS, ""));
    let msg = err(&cfg, &EstimateOptions::default());
    let place = format!("{}:42", imu.display());
    has(&msg, &[&place, "truncated"]);
    // Overriding the config's IMU file with the truncated one gives the same place.
    let good = dir.write("good.toml", &config(&pendulum_imu(), IMUS, ""));
    let opts = EstimateOptions {
        overrides: kinefuse_batch::inputs::Overrides { imu: Some(imu.clone()), ..Default::default() },
        ..EstimateOptions::default()
    };
    has(&err(&good, &opts), &[&place, "truncated"]);
}

#[test]
fn time_going_backwards_in_the_imu_file_names_file_and_time() {
    let dir = TempDir::new("backwards");
    let full = std::fs::read_to_string(pendulum_imu()).unwrap();
    let mut lines: Vec<String> = full.lines().take(41).map(String::from).collect();
    // Swap the data rows on lines 21 and 22 (1-based): time goes back from line 21 to line 22.
    lines.swap(20, 21);
    let t_back: String = lines[21].split(',').next().unwrap().to_string();
    let t_before: String = lines[20].split(',').next().unwrap().to_string();
    let imu = dir.write("imu.csv", &(lines.join("\n") + "\n"));
    let cfg = dir.write("cfg.toml", &config(&imu, IMUS, ""));
    let msg = err(&cfg, &EstimateOptions::default());
    let (tb, tf): (f64, f64) = (t_back.parse().unwrap(), t_before.parse().unwrap());
    has(&msg, &[&imu.display().to_string(), "increase", &format!("{tb}"), &format!("{tf}")]);
}
