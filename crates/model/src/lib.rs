//! # kinefuse-model
//!
//! A rigid multibody model loaded from URDF, with the algorithms the estimator needs: forward kinematics,
//! frame velocities and accelerations, ideal IMU readings, RNEA (inverse dynamics), CRBA (mass matrix),
//! ABA and Cholesky forward dynamics, and frame Jacobians.
//!
//! The design follows Pinocchio's Model/Data split: [`Model`] is immutable (topology, placements,
//! inertias, frames, gravity); [`Data`] holds every buffer and is allocated once with [`Data::new`]. The
//! algorithms take `(&Model, &mut Data, …)`, check argument lengths once at entry, write into `Data` and
//! allocate nothing.
//!
//! Conventions: SI units (m, kg, rad, s); spatial vectors angular-first; `a_M_b` maps `b` coordinates to
//! `a` coordinates; gravity is a world-frame vector (`Model::gravity`, default `(0, 0, −9.81)`), copied into
//! `Data::gravity` by [`Data::new`]; the algorithms read the copy, so a caller can vary it per evaluation.
//!
//! ```
//! use kinefuse_model::{Data, aba, rnea, parse_urdf};
//! let urdf = r#"<robot name="p"><link name="base"/>
//!   <link name="arm"><inertial><origin xyz="0 0 -0.5"/><mass value="1"/>
//!     <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.001"/></inertial></link>
//!   <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="1 0 0"/>
//!     <limit lower="-3" upper="3" effort="10" velocity="10"/></joint></robot>"#;
//! let model = parse_urdf(urdf).unwrap();
//! let mut data = Data::new(&model);
//! let qdd = aba(&model, &mut data, &[0.3], &[0.1], &[0.5]).unwrap().clone();
//! let tau = rnea(&model, &mut data, &[0.3], &[0.1], qdd.as_slice()).unwrap();
//! assert!((tau[0] - 0.5).abs() < 1e-12);
//! ```

mod aba;
mod crba;
mod data;
mod derivatives;
mod error;
mod frames;
mod kinematics;
mod model;
mod osim;
mod rnea;
pub mod spatial;
mod urdf;

/// urdf-rs, re-exported for [`lock_joints`].
pub use urdf_rs;

pub use aba::{aba, cholesky_in_place, cholesky_solve_in_place, forward_dynamics_cholesky};
pub use crba::crba;
pub use data::Data;
pub use derivatives::{DerivativeData, FrameDerivatives, aba_derivatives, kinematics_derivatives, rnea_derivatives};
pub use error::ModelError;
pub use frames::{
    ImuReading, ReferenceFrame, frame_acceleration, frame_classical_acceleration, frame_jacobian, frame_placement,
    frame_velocity, imu_reading,
};
pub use kinematics::{forward_kinematics, forward_kinematics_acc, forward_kinematics_vel};
pub use model::{
    AxisAlignment, Frame, FrameIndex, FrameKind, JointIndex, JointModel, JointParams, Model, ModelBuilder,
};
pub use osim::{
    OsimCoordinate, OsimImu, OsimModel, import_osim, load_osim, load_osim_detailed, load_osim_locked, parse_osim,
};
pub use rnea::{generalized_gravity, nonlinear_effects, rnea};
pub use spatial::{Force, Inertia, Mat3, Motion, Se3, Vec3};
pub use urdf::{load_urdf, load_urdf_locked, lock_joints, parse_urdf};
