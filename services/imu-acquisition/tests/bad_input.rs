//! Bad input: errors name the file and line, never panic, and the binary exits non-zero.
#![allow(clippy::unwrap_used)]

mod common;

use std::process::Command;

use common::*;
use kinefuse_imu_acquisition::{Error, run};
use kinefuse_pipeline::config::PipelineConfig;

/// The bundled CSV cut in the middle of its 5th line (header + 3 rows + half a row, no newline).
fn truncated_csv(dir: &std::path::Path) -> std::path::PathBuf {
    cut_in_line(&bundled("imu.csv"), &dir.join("imu.csv"), 5)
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
    assert_failed(&out, &format!("{}:5: ", file.display()));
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
    let stderr = assert_failed(&out, &path.display().to_string());
    assert!(stderr.contains("line 2"), "{stderr}");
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
