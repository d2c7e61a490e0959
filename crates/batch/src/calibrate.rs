//! `kinefuse calibrate`: each IMU's rotation relative to its segment, from the motion alone.
//!
//! The filter runs with a rotation-correction state δ per IMU (`R_segment_imu = R_model · Exp(δ)`, see
//! `[registration]` in docs/config.md) and the joint states; the joint constraints make δ observable
//! once the motion excites it: an IMU's angular velocity must be the sum of the joint rates about the
//! model's axes, and its specific force must agree with gravity and the kinematics of the chain. The
//! final estimate (a constant, so the last filtered one is also the smoothed one) and its standard
//! deviation are the result. Several passes re-linearise around the previous pass's registration,
//! which helps when the a-priori registration is off by tens of degrees. No reference data is used.

use std::fmt::Write as _;
use std::path::Path;

use kinefuse_config::{AugmentKind, BaseTiltEntry, Config, RegistrationEntry, RegistrationFile};
use kinefuse_estimator::so3::{exp_so3, log_so3};
use kinefuse_model::Vec3;

use crate::BatchError;
use crate::run::{EstimateOptions, Outcome, estimate_config};

/// Options of a calibration.
#[derive(Clone, Debug)]
pub struct CalibrateOptions {
    /// Inputs and window (the reference, if any, only scores the passes).
    pub estimate: EstimateOptions,
    /// Filter passes (≥ 1); pass k starts from pass k−1's registration.
    pub passes: usize,
}

/// One pass.
#[derive(Debug)]
pub struct CalibrationPass {
    /// The registration after this pass (relative to the URDF).
    pub registration: RegistrationFile,
    /// Largest joint-angle RMSD of the pass, degrees (when a reference was given).
    pub max_q_rmsd_deg: Option<f64>,
}

/// Runs the passes; the last one's registration is the result.
pub fn calibrate(
    config: &Config,
    opts: &CalibrateOptions,
    scratch_dir: &Path,
    progress: &mut dyn FnMut(usize, usize, usize),
) -> Result<Vec<CalibrationPass>, BatchError> {
    if opts.passes == 0 {
        return Err(BatchError::Data("calibrate: --passes must be at least 1".into()));
    }
    std::fs::create_dir_all(scratch_dir)
        .map_err(|e| BatchError::Output { path: scratch_dir.to_path_buf(), message: e.to_string() })?;
    let mut cfg = config.clone();
    cfg.registration.estimate = true;
    // The corrections already in the config's registration file are the starting point.
    let mut prior: Vec<(String, [f64; 3])> = Vec::new();
    let mut passes = Vec::new();
    for pass in 0..opts.passes {
        let outcome = estimate_config(cfg.clone(), &opts.estimate, &mut |d, t| progress(pass, d, t))?;
        if pass == 0 {
            prior = outcome.built.registration_applied.clone();
        }
        let mut registration = registration_of(&outcome, &prior, pass + 1);
        // IMUs whose registration was not estimated keep the correction they came with.
        for (name, d) in &prior {
            if !registration.imus.iter().any(|e| e.name == *name) {
                registration.imus.push(RegistrationEntry {
                    name: name.clone(),
                    rotation_vector_rad: *d,
                    angle_deg: Vec3::new(d[0], d[1], d[2]).norm().to_degrees(),
                    ..RegistrationEntry::default()
                });
            }
        }
        // A base tilt that came with the config's file and was not estimated is kept as it was.
        if registration.base_tilt.is_none()
            && let Some(r) = outcome.built.base_tilt_applied
        {
            registration.base_tilt = Some(BaseTiltEntry {
                rotation_vector_rad: r,
                angle_deg: Vec3::new(r[0], r[1], r[2]).norm().to_degrees(),
                ..BaseTiltEntry::default()
            });
        }
        let max_q = outcome.rmsd.as_ref().and_then(|m| m.q_deg.iter().flatten().copied().reduce(f64::max));
        // The next pass applies this registration and estimates what is left.
        let file = scratch_dir.join(format!("registration.pass{}.toml", pass + 1));
        write_registration(&file, &registration)?;
        cfg.registration.file = Some(std::path::absolute(&file).unwrap_or(file));
        prior = registration.imus.iter().map(|e| (e.name.clone(), e.rotation_vector_rad)).collect();
        passes.push(CalibrationPass { registration, max_q_rmsd_deg: max_q });
    }
    Ok(passes)
}

/// The total registration `Exp(δ_prior) Exp(δ_est)` per IMU after a run with `[registration] estimate`.
fn registration_of(o: &Outcome, prior: &[(String, [f64; 3])], pass: usize) -> RegistrationFile {
    let (Some(x), Some(sd)) = (o.result.x.last(), o.result.sd.last()) else { return RegistrationFile::default() };
    let mut file = RegistrationFile {
        description: format!(
            "kinefuse calibrate, pass {pass}: IMU registration estimated from {} ({} steps) without reference data",
            o.inputs.imu_path.display(),
            o.result.t_s.len()
        ),
        imus: Vec::new(),
        base_tilt: None,
    };
    let model = &o.built.setup.model;
    if let (Some(t), Some(a)) =
        (&o.built.setup.base_tilt, o.built.augmented.iter().find(|a| a.kind == AugmentKind::BaseTilt))
    {
        // The model's gravity already carries the prior correction: ρ_total = log(Exp(θ) Exp(ρ_prior)).
        let theta = t.axes[0] * x[a.state] + t.axes[1] * x[a.state + 1];
        let before = o.built.base_tilt_applied.map_or(Vec3::zeros(), |r| Vec3::new(r[0], r[1], r[2]));
        let total = log_so3(&(exp_so3(&theta) * exp_so3(&before)));
        let g = t.gravity(x);
        file.base_tilt = Some(BaseTiltEntry {
            rotation_vector_rad: [total.x, total.y, total.z],
            angle_deg: total.norm().to_degrees(),
            sigma_deg: [sd[a.state].to_degrees(), sd[a.state + 1].to_degrees()],
            gravity_mps2: Some([g.x, g.y, g.z]),
        });
    }
    for a in o.built.augmented.iter().filter(|a| a.kind == AugmentKind::Rotation) {
        let est = Vec3::new(x[a.state], x[a.state + 1], x[a.state + 2]);
        let before =
            prior.iter().find(|(n, _)| *n == a.imu).map_or(Vec3::zeros(), |(_, d)| Vec3::new(d[0], d[1], d[2]));
        let total = log_so3(&(exp_so3(&before) * exp_so3(&est)));
        let imu = o.config.imus.iter().find(|i| i.name == a.imu);
        let frame_name = imu.and_then(|i| i.frame.clone()).unwrap_or_else(|| a.imu.clone());
        // The model in `o` already carries `before`; R_segment_imu of the total is that frame times Exp(est).
        let r = model.frame_id(&frame_name).ok().map(|f| {
            let m = model.frames[f].placement.rotation * exp_so3(&est);
            [[m[(0, 0)], m[(0, 1)], m[(0, 2)]], [m[(1, 0)], m[(1, 1)], m[(1, 2)]], [m[(2, 0)], m[(2, 1)], m[(2, 2)]]]
        });
        let gyro_bias = o
            .built
            .augmented
            .iter()
            .find(|b| b.kind == AugmentKind::GyroBias && b.imu == a.imu)
            .map(|b| [x[b.state], x[b.state + 1], x[b.state + 2]]);
        file.imus.push(RegistrationEntry {
            name: a.imu.clone(),
            rotation_vector_rad: [total.x, total.y, total.z],
            angle_deg: total.norm().to_degrees(),
            sigma_deg: [sd[a.state].to_degrees(), sd[a.state + 1].to_degrees(), sd[a.state + 2].to_degrees()],
            r_segment_imu: r,
            gyro_bias_radps: gyro_bias,
        });
    }
    file
}

/// Writes a registration file with a comment header.
pub fn write_registration(path: &Path, r: &RegistrationFile) -> Result<(), BatchError> {
    let err = |e: String| BatchError::Output { path: path.to_path_buf(), message: e };
    let body = toml::to_string(r).map_err(|e| err(e.to_string()))?;
    let mut text = String::new();
    let _ = writeln!(text, "# IMU-to-segment registration corrections (kinefuse calibrate).");
    let _ = writeln!(text, "# R_segment_imu = R_segment_imu(URDF) · Exp(rotation-vector-rad); load it with");
    let _ = writeln!(text, "# [registration] file = \"<this file>\" in an estimator config.");
    text.push_str(&body);
    std::fs::write(path, text).map_err(|e| err(e.to_string()))
}
