//! Every shipped config parses and builds against its model: a typo in a config file or a renamed URDF
//! frame fails here, not in a user's lab.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

fn configs_dir(dir: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(dir)
}

fn configs(dir: &str) -> Vec<PathBuf> {
    let d = configs_dir(dir);
    let mut v: Vec<PathBuf> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn estimator_configs_build() {
    let mut files = configs("config");
    files.extend(configs("config/tcma"));
    files.extend(configs("config/human"));
    // docs/tutorial.md's estimator configs (its pipeline configs are checked below).
    files.extend(configs("config/tutorial").into_iter().filter(|p| !is_pipeline(p)));
    files.retain(|p| !p.ends_with("iceoryx2.toml"));
    files.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/pipeline/pendulum-estimator.toml"));
    assert!(files.len() >= 7, "{files:?}");
    for f in files {
        let cfg = kinefuse_config::load(&f).unwrap_or_else(|e| panic!("{e}"));
        let built = kinefuse_config::build(&cfg, None).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert!(!built.imus.is_empty(), "{}: no IMU", f.display());
        assert!(cfg.filter.dt_s > 0.0);
    }
}

/// A pipeline config (a `prefix` and a `mode`) rather than an estimator config.
fn is_pipeline(p: &std::path::Path) -> bool {
    let text = std::fs::read_to_string(p).unwrap_or_default();
    text.lines().any(|l| l.starts_with("prefix ") || l.starts_with("prefix=")) && text.contains("\nmode")
}

#[test]
fn pipeline_configs_parse_and_point_at_existing_files() {
    let mut files = configs("config/pipeline");
    files.extend(configs("config/tutorial").into_iter().filter(|p| is_pipeline(p)));
    let pipelines: Vec<_> = files
        .iter()
        .filter(|p| p.to_string_lossy().ends_with("-replay.toml") || p.starts_with(configs_dir("config/tutorial")))
        .collect();
    assert!(!pipelines.is_empty());
    for f in pipelines {
        let p = kinefuse_pipeline::config::PipelineConfig::load(f).unwrap_or_else(|e| panic!("{e}"));
        let est = p.estimator.as_ref().unwrap();
        assert!(p.resolve(&est.config).is_file(), "{}: estimator config missing", f.display());
        let replays = [p.imu.as_ref().and_then(|s| s.replay()), p.mocap.as_ref().and_then(|s| s.replay())];
        for r in replays.into_iter().flatten() {
            assert!(p.resolve(&r.file).is_file(), "{}: {} missing", f.display(), r.file.display());
        }
    }
}
