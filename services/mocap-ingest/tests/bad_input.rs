//! Bad input: errors name the file and line, never panic, and the binary exits non-zero.
#![allow(clippy::unwrap_used)]

mod common;

use std::process::Command;
use std::time::Duration;

use common::*;
use kinefuse_mocap_ingest::{Error, Options, run, run_with};
use kinefuse_pipeline::config::PipelineConfig;

/// The bundled TRC cut in the middle of its 10th line (6 header lines, 3 frames, half a frame).
fn truncated_trc(dir: &std::path::Path) -> std::path::PathBuf {
    cut_in_line(&bundled("markers.trc"), &dir.join("markers.trc"), 10)
}

#[test]
fn truncated_trc_is_an_error_naming_file_and_line() {
    let test = "truncated";
    let dir = scratch(test);
    let file = truncated_trc(&dir);
    let (_, cfg) = config(&dir, test, &file, "\"as-fast-as-possible\"", 0);
    let err = run(&cfg, &|| false).unwrap_err();
    assert!(matches!(err, Error::Io(_)), "{err:?}");
    let msg = err.to_string();
    assert!(msg.starts_with(&format!("{}:10: ", file.display())), "{msg}");
}

#[test]
fn binary_reports_a_truncated_trc_and_exits_non_zero() {
    let test = "truncated_bin";
    let dir = scratch(test);
    let file = truncated_trc(&dir);
    let (path, _) = config(&dir, test, &file, "\"as-fast-as-possible\"", 0);
    let out = Command::new(env!("CARGO_BIN_EXE_kinefuse-mocap-ingest")).arg("--pipeline").arg(&path).output().unwrap();
    assert_failed(&out, &format!("{}:10: ", file.display()));
}

#[test]
fn config_errors_name_the_pipeline_file() {
    let dir = scratch("config_errors");
    let path = dir.join("pipeline.toml");
    let none = PipelineConfig::parse("prefix = \"kinefuse-test/x\"\n", &path).unwrap();
    let msg = run(&none, &|| false).unwrap_err().to_string();
    assert!(msg.starts_with(&format!("{}: no [mocap] section", path.display())), "{msg}");

    let text = config_text("config_errors", &bundled("markers.trc"), "{ speed = -2.0 }", 0);
    let msg = run(&PipelineConfig::parse(&text, &path).unwrap(), &|| false).unwrap_err().to_string();
    assert!(msg.starts_with(&format!("{}: [mocap] timing: speed must be a positive factor", path.display())), "{msg}");

    let csv = bundled("imu.csv");
    let text = config_text("config_errors", &csv, "\"realtime\"", 0);
    let msg = run(&PipelineConfig::parse(&text, &path).unwrap(), &|| false).unwrap_err().to_string();
    assert!(msg.starts_with(&format!("{}: expected a TRC", csv.display())), "{msg}");
}

#[test]
fn without_subscribers_the_start_times_out_with_a_clear_error() {
    let test = "no_subscribers";
    let dir = scratch(test);
    let file = dir.join("markers.trc");
    write_trc(&file, 5, 100.0, None);
    let (_, cfg) = config(&dir, test, &file, "\"as-fast-as-possible\"", 1);
    let opts = Options { subscriber_timeout: Duration::from_millis(200), ..Options::default() };
    let err = run_with(&cfg, &opts, &|| false).unwrap_err();
    assert_no_subscribers(&err, &cfg, "mocap", 1);
}

#[test]
fn a_c3d_file_is_replayed_and_a_broken_one_names_the_file() {
    let test = "c3d_replay";
    let dir = scratch(test);
    let trc = dir.join("markers.trc");
    write_trc(&trc, 12, 100.0, Some(2));
    let trial = kinefuse_io::read_trc(&trc).unwrap();
    let c3d = dir.join("markers.C3D");
    kinefuse_io::c3d::write_c3d(&c3d, &trial).unwrap();
    let (_, cfg) = config(&dir, test, &c3d, "\"as-fast-as-possible\"", 0);
    let (mut source, _) = kinefuse_mocap_ingest::open_source(&cfg).unwrap();
    assert_eq!(source.max_markers(), 2);
    let mut f = kinefuse_mocap_ingest::Frame::default();
    let mut n = 0;
    while source.next_frame(&mut f).unwrap() == kinefuse_mocap_ingest::Next::Frame {
        assert_eq!(f.frame_number, trial.frame[n]);
        assert_eq!(f.markers[1].valid, u32::from(n != 2));
        n += 1;
    }
    assert_eq!(n, 12);

    std::fs::write(&c3d, vec![0u8; 2048]).unwrap();
    let msg = run(&cfg, &|| false).unwrap_err().to_string();
    assert!(msg.starts_with(&c3d.display().to_string()), "{msg}");
}
