//! Every shipped config parses and builds against its model: a typo in a config file or a renamed URDF
//! frame fails here, not in a user's lab.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

fn configs(dir: &str) -> Vec<PathBuf> {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(dir);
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

#[test]
fn pipeline_configs_parse_and_point_at_existing_files() {
    let files = configs("config/pipeline");
    let pipelines: Vec<_> = files.iter().filter(|p| p.to_string_lossy().ends_with("-replay.toml")).collect();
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
