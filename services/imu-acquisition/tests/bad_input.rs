//! Bad input: errors name the file and line, never panic, and the binary exits non-zero.
#![allow(clippy::unwrap_used)]

mod common;

use std::process::Command;

use common::*;
use kinefuse_imu_acquisition::{Error, run};
use kinefuse_pipeline::config::PipelineConfig;

/// The bundled CSV cut in the middle of its 5th line (header + 3 rows + half a row, no newline).
fn truncated_csv(dir: &std::path::Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string(bundled("imu.csv")).unwrap();
    let lines: Vec<&str> = text.lines().take(5).collect();
    let cut = format!("{}\n{}", lines[..4].join("\n"), &lines[4][..lines[4].len() / 2]);
    let path = dir.join("imu.csv");
    std::fs::write(&path, cut).unwrap();
    path
}

#[test]
fn truncated_csv_is_an_error_naming_file_and_line() {
    let test = "truncated";
    let dir = scratch(test);
    let file = truncated_csv(&dir);
    let (_, cfg) = config(&dir, test, &file, "\"as-fast-as-possible\"", 0);
    let err = run(&cfg, &|| false).unwrap_err();
    assert!(matches!(err, Error::Io(_)), "{err:?}");
    let msg = err.to_string();
    assert!(msg.starts_with(&format!("{}:5: ", file.display())), "{msg}");
    assert!(msg.contains("truncated"), "{msg}");
}

#[test]
fn binary_reports_a_truncated_csv_and_exits_non_zero() {
    let test = "truncated_bin";
    let dir = scratch(test);
    let file = truncated_csv(&dir);
    let (path, _) = config(&dir, test, &file, "\"as-fast-as-possible\"", 0);
    let out =
        Command::new(env!("CARGO_BIN_EXE_kinefuse-imu-acquisition")).arg("--pipeline").arg(&path).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains(&format!("{}:5: ", file.display())), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn binary_reports_a_broken_pipeline_config() {
    let dir = scratch("bad_config");
    let path = dir.join("pipeline.toml");
    std::fs::write(
        &path,
        "prefix = \"kinefuse-test/x\"\n[imu]\nsource = \"replay\"\nfile = 'imu.csv'\ntimming = \"realtime\"\n",
    )
    .unwrap();
    let out =
        Command::new(env!("CARGO_BIN_EXE_kinefuse-imu-acquisition")).arg("--pipeline").arg(&path).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains(&path.display().to_string()) && stderr.contains("line 2"), "{stderr}");
    assert!(stderr.contains("timming"), "{stderr}");
}

#[test]
fn config_errors_name_the_pipeline_file() {
    let dir = scratch("config_errors");
    let path = dir.join("pipeline.toml");
    let no_imu = PipelineConfig::parse("prefix = \"kinefuse-test/x\"\n", &path).unwrap();
    let msg = run(&no_imu, &|| false).unwrap_err().to_string();
    assert!(msg.starts_with(&format!("{}: no [imu] section", path.display())), "{msg}");

    let text = config_text("config_errors", &bundled("imu.csv"), "{ speed = 0.0 }", 0);
    let zero_speed = PipelineConfig::parse(&text, &path).unwrap();
    let msg = run(&zero_speed, &|| false).unwrap_err().to_string();
    assert!(msg.starts_with(&format!("{}: [imu] timing: speed must be a positive factor", path.display())), "{msg}");

    let missing = dir.join("nope.csv");
    let text = config_text("config_errors", &missing, "\"realtime\"", 0);
    let msg = run(&PipelineConfig::parse(&text, &path).unwrap(), &|| false).unwrap_err().to_string();
    assert!(msg.starts_with(&missing.display().to_string()) && msg.contains("cannot read"), "{msg}");
}
