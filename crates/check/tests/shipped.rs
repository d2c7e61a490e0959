//! Every shipped config passes `kinefuse check` without errors (and without warnings: the checks raise no
//! false alarm on the bundled data).
#![allow(clippy::unwrap_used)]

mod common;

use common::{check, repo};
use kinefuse_check::Severity;

fn configs(folder: &str) -> Vec<std::path::PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(repo(folder))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

fn assert_clean(paths: &[std::path::PathBuf]) {
    let mut bad = Vec::new();
    for p in paths {
        let r = check(p, &[]);
        println!("{r}\n");
        if r.errors() > 0 || r.count(Severity::Warning) > 0 {
            bad.push(p.display().to_string());
        }
    }
    assert!(bad.is_empty(), "errors or warnings in {bad:?} (the reports are above)");
}

#[test]
fn tcma_configs_pass() {
    assert_clean(&configs("config/tcma"));
}

#[test]
fn human_configs_pass() {
    assert_clean(&configs("config/human"));
}

#[test]
fn opensim_pendulum_config_passes() {
    assert_clean(&[repo("config/opensim_pendulum.toml")]);
}

#[test]
fn pipeline_configs_pass() {
    assert_clean(&configs("config/pipeline"));
}

#[test]
fn tutorial_configs_pass() {
    // The configs docs/tutorial.md asks the reader to run (estimator and pipeline ones).
    assert_clean(&configs("config/tutorial"));
}
