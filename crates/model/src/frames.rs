//! Quantities of frames (links, IMUs, markers) read after a kinematics pass, and frame Jacobians.
//!
//! Each function documents which pass must have run for the current state: placements need
//! [`forward_kinematics`](crate::forward_kinematics) (or any algorithm), velocities need `data.v`
//! ([`forward_kinematics_vel`](crate::forward_kinematics_vel), [`rnea`](crate::rnea), [`aba`](crate::aba)),
//! accelerations need `data.a` ([`forward_kinematics_acc`](crate::forward_kinematics_acc),
//! [`rnea`](crate::rnea), [`aba`](crate::aba)).

use nalgebra::Matrix6xX;

use crate::data::Data;
use crate::error::ModelError;
use crate::model::{FrameIndex, Model};
use crate::spatial::{Motion, Se3, Vec3};

/// Coordinates in which a frame quantity is returned (Pinocchio's `ReferenceFrame`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReferenceFrame {
    /// Frame axes, at the frame origin.
    Local,
    /// World axes, at the frame origin.
    LocalWorldAligned,
    /// World axes, at the world origin (spatial vectors only).
    World,
}

/// Ideal strapdown IMU reading of a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuReading {
    /// Angular velocity of the frame in frame axes, rad/s.
    pub gyro_radps: Vec3,
    /// Specific force `R_world_frameᵀ (a_origin − g)` in frame axes, m/s² (+|g| up at rest).
    pub specific_force_mps2: Vec3,
    /// Angular acceleration of the frame in frame axes, rad/s² (with `gyro_radps` it moves the specific force
    /// to another point of the body: `+ α × r + ω × (ω × r)`).
    pub angular_acceleration_radps2: Vec3,
}

#[inline]
fn frame(model: &Model, id: FrameIndex) -> Result<&crate::model::Frame, ModelError> {
    model.frames.get(id).ok_or_else(|| ModelError::UnknownFrame { name: format!("#{id}"), candidates: vec![] })
}

/// `world_M_frame`. Needs placements.
pub fn frame_placement(model: &Model, data: &Data, id: FrameIndex) -> Result<Se3, ModelError> {
    let f = frame(model, id)?;
    Ok(data.o_m_i[f.parent_joint].compose(&f.placement))
}

fn express(m_local: Motion, o_m_f: &Se3, rf: ReferenceFrame) -> Motion {
    match rf {
        ReferenceFrame::Local => m_local,
        ReferenceFrame::LocalWorldAligned => {
            Motion::new(o_m_f.rotation * m_local.angular, o_m_f.rotation * m_local.linear)
        }
        ReferenceFrame::World => o_m_f.act_motion(&m_local),
    }
}

/// A joint-frame motion of the frame's parent joint (`per_joint` = `data.v` or `data.a`) moved to the frame
/// and expressed in `rf`.
fn frame_motion(
    model: &Model,
    data: &Data,
    per_joint: &[Motion],
    id: FrameIndex,
    rf: ReferenceFrame,
) -> Result<Motion, ModelError> {
    let f = frame(model, id)?;
    let local = f.placement.act_inv_motion(&per_joint[f.parent_joint]);
    Ok(express(local, &data.o_m_i[f.parent_joint].compose(&f.placement), rf))
}

/// Spatial velocity of a frame. Needs velocities.
pub fn frame_velocity(model: &Model, data: &Data, id: FrameIndex, rf: ReferenceFrame) -> Result<Motion, ModelError> {
    frame_motion(model, data, &data.v, id, rf)
}

/// Spatial (Featherstone) acceleration of a frame, without gravity. Needs accelerations.
pub fn frame_acceleration(
    model: &Model,
    data: &Data,
    id: FrameIndex,
    rf: ReferenceFrame,
) -> Result<Motion, ModelError> {
    frame_motion(model, data, &data.a, id, rf)
}

/// Classical acceleration of a frame: angular = ω̇, linear = d²/dt² of the frame origin (no gravity), in
/// `Local` or `LocalWorldAligned` axes (`World` is treated as `LocalWorldAligned`: a classical acceleration
/// belongs to a point, the frame origin). Needs accelerations.
pub fn frame_classical_acceleration(
    model: &Model,
    data: &Data,
    id: FrameIndex,
    rf: ReferenceFrame,
) -> Result<Motion, ModelError> {
    let f = frame(model, id)?;
    let v = f.placement.act_inv_motion(&data.v[f.parent_joint]);
    let a = f.placement.act_inv_motion(&data.a[f.parent_joint]);
    let local = Motion::new(a.angular, a.linear + v.angular.cross(&v.linear));
    let o_m_f = data.o_m_i[f.parent_joint].compose(&f.placement);
    Ok(match rf {
        ReferenceFrame::Local => local,
        _ => Motion::new(o_m_f.rotation * local.angular, o_m_f.rotation * local.linear),
    })
}

/// Ideal gyroscope and accelerometer of a frame. Needs velocities and accelerations (e.g. after [`aba`]
/// with the state's torques, or [`rnea`] / [`forward_kinematics_acc`] with a given q̈).
///
/// [`aba`]: crate::aba
/// [`rnea`]: crate::rnea
/// [`forward_kinematics_acc`]: crate::forward_kinematics_acc
#[inline]
pub fn imu_reading(model: &Model, data: &Data, id: FrameIndex) -> Result<ImuReading, ModelError> {
    let f = frame(model, id)?;
    let j = f.parent_joint;
    let v = f.placement.act_inv_motion(&data.v[j]);
    let a = f.placement.act_inv_motion(&data.a[j]);
    // R_world_frameᵀ g = R_joint_frameᵀ (R_world_jointᵀ g)
    let g_frame = f.placement.rotation.tr_mul(&data.o_m_i[j].rotation.tr_mul(&data.gravity));
    Ok(ImuReading {
        gyro_radps: v.angular,
        specific_force_mps2: a.linear + v.angular.cross(&v.linear) - g_frame,
        angular_acceleration_radps2: a.angular,
    })
}

/// Frame Jacobian (6×nv, rows `[linear; angular]`, Pinocchio's layout) in `Local` or
/// `LocalWorldAligned` axes, written to `out`. Needs placements.
pub fn frame_jacobian(
    model: &Model,
    data: &Data,
    id: FrameIndex,
    rf: ReferenceFrame,
    out: &mut Matrix6xX<f64>,
) -> Result<(), ModelError> {
    let f = frame(model, id)?;
    if out.ncols() != model.nv {
        return Err(ModelError::SizeMismatch { what: "jacobian columns", expected: model.nv, found: out.ncols() });
    }
    out.fill(0.0);
    let o_m_f = data.o_m_i[f.parent_joint].compose(&f.placement);
    for &j in &model.supports[f.parent_joint] {
        let s = model.joints[j].motion(1.0);
        // S_j expressed at the frame origin, in frame (Local) or world (aligned) axes.
        let f_m_j = o_m_f.inverse_compose(&data.o_m_i[j]);
        let col = f_m_j.act_motion(&s);
        let col = match rf {
            ReferenceFrame::Local => col,
            _ => Motion::new(o_m_f.rotation * col.angular, o_m_f.rotation * col.linear),
        };
        let c = model.idx_v[j];
        for r in 0..3 {
            out[(r, c)] = col.linear[r];
            out[(r + 3, c)] = col.angular[r];
        }
    }
    Ok(())
}
