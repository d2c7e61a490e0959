//! Broken or degenerate inputs give findings, never a panic.
#![allow(clippy::unwrap_used)]

mod common;

use common::{TempDir, check, copy_config, error, repo};

const PENDULUM: &str = "config/tcma/pendulum-imu.toml";

#[test]
fn a_config_that_does_not_parse() {
    let dir = TempDir::new("bad-config");
    let cfg = dir.write("c.toml", "[model]\nurdf = 3\n");
    let r = check(&cfg, &[]);
    assert!(error(&r, "config").message.contains("line"), "{r}");
}

#[test]
fn a_missing_config_and_a_missing_model() {
    let r = check(std::path::Path::new("/nonexistent/c.toml"), &[]);
    error(&r, "config");
    let dir = TempDir::new("no-model");
    let cfg = copy_config(&dir, PENDULUM, &[("models/pendulum.urdf", "models/nothing.urdf")]);
    let r = check(&cfg, &[]);
    error(&r, "model");
}

#[test]
fn degenerate_imu_files() {
    let dir = TempDir::new("degenerate");
    let header = std::fs::read_to_string(common::data("tcma/trials/pendulum_T1/imu.csv")).unwrap();
    let header = header.lines().next().unwrap().to_string();
    let n = header.split(',').count();
    let empty_fields = ",".repeat(n - 1);
    let cases = [
        ("empty.csv", String::new()),
        ("header.csv", format!("{header}\n")),
        ("one_row.csv", format!("{header}\n0{}\n", ",1".repeat(n - 1))),
        ("nan.csv", format!("{header}\n0{empty_fields}\n0.01{empty_fields}\n0.02{empty_fields}\n")),
        ("no_time.csv", "a_gx,a_gy,a_gz,a_ax,a_ay,a_az\n1,2,3,4,5,6\n".to_string()),
        ("garbage.csv", "\u{0}\u{1}\u{2}".to_string()),
    ];
    for (name, text) in cases {
        let f = dir.write(name, &text);
        let r = check(&repo(PENDULUM), &[f]);
        assert!(r.errors() + r.count(kinefuse_check::Severity::Warning) > 0, "{name} must not pass silently:\n{r}");
    }
}

#[test]
fn a_pipeline_without_estimator_and_a_missing_data_file() {
    let dir = TempDir::new("pipeline-bad");
    let p = dir.write("p.toml", "prefix = \"x\"\n[recorder]\nout = \"o\"\n[estimator]\nconfig = \"missing.toml\"\n");
    let r = check(&p, &[]);
    error(&r, "config");
    let r = check(&repo(PENDULUM), &[dir.join("nothing.csv")]);
    error(&r, "read");
}
