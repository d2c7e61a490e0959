//! Every frame and joint the config names must exist in the model.

use kinefuse_config::Config;
use kinefuse_io::MarkerTrial;
use kinefuse_model::Model;

use crate::report::{Finding, Report, Severity, display_path};

/// Symptom of a sensor frame the model does not have.
const FRAME_SYMPTOM: &str = "no estimates: the config cannot be built (`kinefuse estimate` stops at the first \
    such name). Pointing it at another, existing frame instead is worse: the filter then predicts that \
    sensor's readings at the wrong place and biases the angles of its segment, the torques absorbing the rest \
    (with a reference, `gyro-frame` warns of that)";

/// Checks the names of `[[imu]]` frames, marker frames and sensor joints against `model`; returns the number
/// of errors found.
pub(crate) fn check(report: &mut Report, cfg: &Config, model: &Model, markers: Option<&MarkerTrial>) -> usize {
    let before = report.errors();
    let cfg_place = display_path(&cfg.source);
    for imu in &cfg.imus {
        let frame = imu.frame.as_deref().unwrap_or(&imu.name);
        if let Err(e) = model.frame_id(frame) {
            let key = if imu.frame.is_some() { "frame" } else { "name (no `frame` given, so the name is the frame)" };
            report.push(
                Finding::new(
                    Severity::Error,
                    "frame-missing",
                    format!("{cfg_place}, [[imu]] '{}'", imu.name),
                    format!("the IMU's {key} '{frame}' is not a frame of the model: {e}"),
                )
                .symptom(FRAME_SYMPTOM)
                .fix("set `frame` to the model's IMU frame (`kinefuse model <urdf|osim>` lists the frames)"),
            );
        }
    }
    if let Some(ms) = &cfg.markers {
        let frame_of =
            |name: &str| ms.frames.get(name).cloned().unwrap_or_else(|| format!("{}{name}", ms.frame_prefix));
        match (&ms.names, markers) {
            (Some(names), _) => {
                for name in names {
                    let frame = frame_of(name);
                    if let Err(e) = model.frame_id(&frame) {
                        report.push(
                            Finding::new(
                                Severity::Error,
                                "frame-missing",
                                format!("{cfg_place}, [markers] marker '{name}'"),
                                format!("its frame '{frame}' (frame-prefix \"{}\" + name, or `frames`) is not a frame of the model: {e}", ms.frame_prefix),
                            )
                            .symptom(FRAME_SYMPTOM)
                            .fix("fix `frame-prefix` / `frames`, or the marker's name; `kinefuse model` lists the model's frames"),
                        );
                    }
                }
            }
            (None, Some(trial)) => {
                let matched = trial.marker_names.iter().filter(|m| model.frame_id(&frame_of(m)).is_ok()).count();
                if matched == 0 {
                    report.push(
                        Finding::new(
                            Severity::Error,
                            "markers-unmatched",
                            format!("{cfg_place}, [markers]"),
                            format!(
                                "none of the {} markers of {} has a model frame '{}<name>' (e.g. '{}')",
                                trial.marker_names.len(),
                                display_path(&trial.source),
                                ms.frame_prefix,
                                frame_of(trial.marker_names.first().map_or("", String::as_str))
                            ),
                        )
                        .symptom("the run is IMU-only: no marker is fused, although the config asks for markers")
                        .fix("set `frame-prefix` (\"\" for an .osim, whose markers are frames named like the markers) or list `names` and `frames`"),
                    );
                }
            }
            (None, None) => {}
        }
    }
    let joints = model.velocity_names();
    let mut joint = |what: String, name: &str| {
        if model.joint_id(name).is_err() {
            report.push(
                Finding::new(
                    Severity::Error,
                    "joint-missing",
                    format!("{cfg_place}, {what}"),
                    format!("'{name}' is not an estimated joint of the model (its joints: {})", joints.join(", ")),
                )
                .symptom("no estimates: the config cannot be built (unknown movable joint)")
                .fix("use a joint name of the model (locked joints, those left out of [model] joints, are not estimated)"),
            );
        }
    };
    for e in &cfg.encoders {
        joint(format!("[[encoder]] column '{}'", e.column), &e.joint);
    }
    for e in &cfg.torque_sensors {
        joint(format!("[[torque-sensor]] column '{}'", e.column), &e.joint);
    }
    if let Some(zt) = &cfg.zero_torque {
        for j in zt.joints.iter().flatten() {
            joint("[zero-torque] joints".to_string(), j);
        }
    }
    report.errors() - before
}
