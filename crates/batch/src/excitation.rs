//! Which IMU mounting rotations the motion can show (`[registration] hold-unexcited-ratio`).
//!
//! A rotation δ of an IMU's mounting changes its gyroscope reading by `δ × ω` (to first order): the
//! gyroscope sees δ only through the angular velocity perpendicular to it. Over a recording that is the
//! excitation matrix `W = Σₖ [ωₖ]×ᵀ [ωₖ]×` (IMU frame). Its eigenvalues are the squared angular
//! speeds about the directions perpendicular to each eigenvector; `√(λ_min / λ_max)` is the RMS angular
//! velocity off the weakest direction relative to the strongest. The accelerometer cannot take over:
//! its gravity reading turns with δ exactly as it turns with the joint angles, so about a direction the
//! gyroscope does not see, the mounting trades off against the joints (the pendulum's hinges, the KUKA's
//! vertical joint 1) and is separated only through lever-arm accelerations, where model errors bias it.
//! Such a direction is held at its prior (σ/100, as `lock-unobservable-axis` holds the last link's joint
//! axis) when the ratio is below `hold-unexcited-ratio`. Offline only: it needs the whole recording.

use kinefuse_config::{AugmentKind, Built};
use kinefuse_model::{Mat3, Vec3};
use serde::Serialize;

use crate::BatchError;
use crate::inputs::Inputs;
use kinefuse_epochs::Window;

/// What the excitation check found for one IMU's rotation block (in `summary.json`).
#[derive(Clone, Debug, Serialize)]
pub struct Excitation {
    /// IMU name.
    pub imu: String,
    /// `√(λ_min / λ_max)` of its gyroscope excitation matrix.
    pub ratio: f64,
    /// The weakest direction, IMU frame (unit).
    pub weakest_axis_imu: [f64; 3],
    /// Held by this check (it was below the ratio and no axis was held already).
    pub held: bool,
}

/// Applies `[registration] hold-unexcited-ratio` to `built` (the rotation blocks of `p0` and their
/// `locked_axis`) from the gyroscope samples of `inputs` inside `window`. Empty when the option is off.
pub fn hold_unexcited_axes(built: &mut Built, inputs: &Inputs, window: Window) -> Result<Vec<Excitation>, BatchError> {
    let Some(limit) = built.registration_hold_unexcited_ratio else { return Ok(Vec::new()) };
    let mut out = Vec::new();
    let blocks: Vec<(String, usize, bool)> = built
        .augmented
        .iter()
        .filter(|a| a.kind == AugmentKind::Rotation)
        .map(|a| (a.imu.clone(), a.state, a.locked_axis.is_some()))
        .collect();
    for (imu, state, locked) in blocks {
        let w = excitation_matrix(inputs, &imu, window)?;
        let eig = w.symmetric_eigen();
        let (kmin, kmax) = (eig.eigenvalues.imin(), eig.eigenvalues.imax());
        let (lmin, lmax) = (eig.eigenvalues[kmin].max(0.0), eig.eigenvalues[kmax]);
        let ratio = if lmax > 0.0 { (lmin / lmax).sqrt() } else { 0.0 };
        let axis: Vec3 = eig.eigenvectors.column(kmin).into_owned();
        let held = ratio < limit && !locked;
        if held {
            hold(built, state, &axis);
        }
        out.push(Excitation { imu, ratio, weakest_axis_imu: [axis.x, axis.y, axis.z], held });
    }
    Ok(out)
}

/// `Σ [ω]×ᵀ[ω]× = Σ (|ω|² I − ω ωᵀ)` over the IMU's gyroscope samples inside `window`.
fn excitation_matrix(inputs: &Inputs, imu: &str, window: Window) -> Result<Mat3, BatchError> {
    let rec = &inputs.imu;
    let ch = rec.imu(imu).ok_or_else(|| {
        BatchError::Data(format!(
            "[registration] hold-unexcited-ratio: IMU '{imu}' is not in {}",
            inputs.imu_path.display()
        ))
    })?;
    let mut w = Mat3::zeros();
    for (t, g) in rec.time_s.iter().zip(&ch.gyro_radps) {
        let inside = window.start_s.is_none_or(|s| *t >= s) && window.end_s.is_none_or(|e| *t <= e);
        let v = Vec3::from(*g);
        if inside && v.iter().all(|x| x.is_finite()) {
            w += Mat3::identity() * v.norm_squared() - v * v.transpose();
        }
    }
    Ok(w)
}

/// The rotation block at `state` becomes `σ²(I − a aᵀ) + (σ/100)² a aᵀ` (σ² its prior variance).
fn hold(built: &mut Built, state: usize, axis: &Vec3) {
    let p0 = &mut built.initial.p0;
    let v = p0[(state, state)];
    let block = (Mat3::identity() - axis * axis.transpose()) * v + axis * axis.transpose() * (v * 1e-4);
    for i in 0..3 {
        for j in 0..3 {
            p0[(state + i, state + j)] = block[(i, j)];
        }
    }
    if let Some(a) = built.augmented.iter_mut().find(|a| a.state == state) {
        a.locked_axis = Some([axis.x, axis.y, axis.z]);
    }
}
