//! Test helpers shared by the static initialisation's unit test (`src/static_init/tests.rs`, through a
//! `#[path]` module) and its integration tests (`tests/static_init.rs`): the TCMA data, the KUKA model and
//! its IMU frames, exact specific forces at rest.
use std::path::{Path, PathBuf};

use kinefuse_model::{Data, FrameIndex, Model, Vec3, forward_kinematics_acc, imu_reading, load_urdf, load_urdf_locked};

pub const G_Y_DOWN: [f64; 3] = [0.0, -9.81, 0.0];
pub const Q_TRUE: [f64; 6] = [0.3, 0.5, -0.4, 0.8, 0.2, -0.6];

pub fn tcma() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/tcma");
    if p.is_dir() {
        Some(p)
    } else {
        eprintln!("skipping: {} not found", p.display());
        None
    }
}

/// The KUKA model as the config crate builds it: every joint but Rotation6_7 estimated, Rotation6_7
/// locked at 0 (already `fixed` in the TCMA URDFs), gravity (0, −9.81, 0).
pub fn kuka_model(urdf: &Path) -> Model {
    let full = load_urdf(urdf).unwrap();
    let model = if full.velocity_names().iter().any(|n| n == "Rotation6_7") {
        load_urdf_locked(urdf, &[("Rotation6_7".to_string(), 0.0)]).unwrap()
    } else {
        full
    };
    assert_eq!(model.nq, 6);
    model.with_gravity(Vec3::from(G_Y_DOWN))
}

pub fn kuka_frames(model: &Model) -> Vec<FrameIndex> {
    (1..=6).map(|k| model.frame_id(&format!("imu_link_{k}")).unwrap()).collect()
}

/// Ideal specific forces at rest through the model's own IMU model (`imu_reading`), independent of the
/// solver's `R_world_imuᵀ (−g)`.
pub fn exact_forces(model: &Model, q: &[f64], frames: &[FrameIndex]) -> Vec<Vec3> {
    let mut data = Data::new(model);
    let z = vec![0.0; model.nv];
    forward_kinematics_acc(model, &mut data, q, &z, &z).unwrap();
    frames.iter().map(|&f| imu_reading(model, &data, f).unwrap().specific_force_mps2).collect()
}
