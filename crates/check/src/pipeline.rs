//! A pipeline config (`kinefuse run`): its estimator config against the files its replay sources publish,
//! plus what a live estimator needs beyond `kinefuse estimate`.

use std::path::Path;

use kinefuse_batch::inputs::Overrides;
use kinefuse_pipeline::config::{MocapSection, PipelineConfig, SourceSection};

use crate::inputs::Skip;
use crate::report::{Finding, Report, Severity, display_path};
use crate::{DataArgs, check_estimator};

/// A pipeline config has a `prefix` (and usually an `[estimator]`); an estimator config has a `[model]`.
pub(crate) fn is_pipeline(path: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(path) else { return false };
    let Ok(t) = text.parse::<toml::Table>() else { return false };
    !t.contains_key("model") && (t.contains_key("prefix") || t.contains_key("estimator"))
}

fn replay_file(pc: &PipelineConfig, s: &Option<SourceSection>) -> Option<std::path::PathBuf> {
    s.as_ref().and_then(SourceSection::replay).map(|r| pc.resolve(&r.file))
}

/// Checks `path` as a pipeline config.
pub(crate) fn check(report: &mut Report, path: &Path, data: &DataArgs) {
    let pc = match PipelineConfig::load(path) {
        Ok(p) => p,
        Err(e) => {
            report.push(
                Finding::new(Severity::Error, "config", display_path(path), e.to_string())
                    .symptom("the pipeline does not start")
                    .fix("docs/config.md, \"The pipeline config\""),
            );
            return;
        }
    };
    let place = display_path(path);
    let Some(est) = &pc.estimator else {
        report.push(
            Finding::new(
                Severity::Error,
                "pipeline",
                place,
                "no [estimator] section: nothing to check (and no estimates)",
            )
            .fix("add [estimator] config = \"…-estimator.toml\""),
        );
        return;
    };
    let cfg_path = pc.resolve(&est.config);
    report.input("pipeline", format!("{place}: estimator config {}", display_path(&cfg_path)));
    let Ok(cfg) = kinefuse_config::load(&cfg_path) else {
        check_estimator(report, &cfg_path, data, None);
        return;
    };
    let mut skip = Skip::default();
    if pc.imu.is_none() {
        report.push(
            Finding::new(Severity::Error, "pipeline", format!("{place}, [imu]"), "no [imu] source")
                .symptom("no estimates: the estimator has no IMU epochs to step on")
                .fix("add an [imu] section (source = \"replay\" with file, or a device source)"),
        );
    }
    skip.imu = pc.imu.as_ref().is_some_and(|s| s.replay().is_none());
    let mocap_file = pc.mocap.as_ref().and_then(MocapSection::replay).map(|r| pc.resolve(&r.file));
    skip.markers = pc.mocap.as_ref().is_some_and(|m| m.replay().is_none());
    if let Some(ms) = &cfg.markers {
        if pc.mocap.is_none() {
            skip.markers = true;
            report.push(
                Finding::new(
                    Severity::Warning,
                    "no-marker-data",
                    format!("{place}, [mocap]"),
                    "the estimator config has [markers] but the pipeline has no [mocap] source",
                )
                .symptom("the live run is IMU-only: no marker frame arrives")
                .fix("add a [mocap] source, or use an estimator config without [markers]"),
            );
        } else if ms.names.is_none() {
            report.push(Finding::new(Severity::Error, "live-marker-names", format!("{}, [markers]", display_path(&cfg_path)), "a live run needs [markers] names (the marker list of the stream is not known in advance)").symptom("the estimator service stops at start-up (\"[markers] names must list the markers for a live run\")").fix("list the markers in [markers] names"));
        }
    } else if pc.mocap.is_some() {
        report.push(
            Finding::new(
                Severity::Warning,
                "markers-unused",
                format!("{place}, [mocap]"),
                "the pipeline publishes markers but the estimator config has no [markers] section",
            )
            .symptom("the marker frames are recorded but never fused")
            .fix("add [markers] to the estimator config, or drop [mocap]"),
        );
    }
    let joint_sensors = !cfg.encoders.is_empty() || !cfg.torque_sensors.is_empty();
    if joint_sensors && pc.joints.is_none() {
        report.push(Finding::new(Severity::Error, "pipeline", format!("{place}, [joints]"), "the estimator config has [[encoder]] / [[torque-sensor]] entries but the pipeline has no [joints] source").symptom("no encoder or torque-sensor row ever arrives: the estimator waits for the stream or runs without it").fix("add [joints] source = \"replay\", file = \"…/encoders.csv\""));
    }
    if cfg.initial.q_from_truth && est.truth.is_empty() {
        report.push(Finding::new(Severity::Error, "no-reference", format!("{place}, [estimator] truth"), "the estimator config takes q0 from the reference (q-from-truth), but [estimator] truth lists no file (the live estimator does not read the config's [data] truth)").symptom("the estimator service stops at start-up (\"q-from-truth needs reference angles\")").fix("list the reference files in [estimator] truth"));
    }
    let live_release = cfg
        .zero_torque
        .as_ref()
        .and_then(|z| z.tighten.as_ref())
        .is_some_and(|t| t.detect.is_some() && t.from_s.is_none());
    if live_release {
        report.push(Finding::new(Severity::Warning, "live-release", format!("{}, [zero-torque.tighten]", display_path(&cfg_path)), "release detection needs the whole recording and is not available live").symptom("the zero-torque prior is never tightened in the live run (offline it is): live and offline torques differ after the release").fix("give [zero-torque.tighten] from-s"));
    }
    let ov = Overrides {
        imu: replay_file(&pc, &pc.imu),
        markers: mocap_file,
        encoders: replay_file(&pc, &pc.joints),
        truth: est.truth.iter().map(|p| pc.resolve(p)).collect(),
    };
    check_estimator(report, &cfg_path, data, Some((ov, skip)));
}
