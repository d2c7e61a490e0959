//! Helpers shared by the estimator integration tests: the bundled pendulum and its sensor sets (paths and
//! the inline slider model are in kinefuse-test-support).
#![allow(dead_code, clippy::unwrap_used)]

pub use kinefuse_test_support::data;

use kinefuse_estimator::{SensorKind, SensorSpec};
use kinefuse_model::{Model, Vec3, load_urdf};
use nalgebra::DMatrix;

/// The pendulum's three IMU frames, top to bottom.
pub const PENDULUM_IMUS: [&str; 3] = ["imu_upper", "imu_middle", "imu_lower"];

/// The bundled TCMA pendulum (`tcma/models/pendulum.urdf`), gravity along −y.
pub fn pendulum() -> Model {
    load_urdf(data("tcma/models/pendulum.urdf")).unwrap().with_gravity(Vec3::new(0.0, -9.81, 0.0))
}

/// A gyroscope (`<name>.gyro`, covariance `gyro_var · I`) and an accelerometer (`<name>.accel`,
/// `accel_var · I`) at each IMU frame of `names`, in that order.
pub fn imu_sensors(model: &Model, names: &[&str], gyro_var: f64, accel_var: f64) -> Vec<SensorSpec> {
    let mut s = Vec::new();
    for &name in names {
        let frame = model.frame_id(name).unwrap();
        s.push(SensorSpec::new(
            format!("{name}.gyro"),
            SensorKind::Gyroscope { frame },
            DMatrix::identity(3, 3) * gyro_var,
        ));
        s.push(SensorSpec::new(
            format!("{name}.accel"),
            SensorKind::Accelerometer { frame },
            DMatrix::identity(3, 3) * accel_var,
        ));
    }
    s
}

/// The pendulum's three IMUs with full (non-diagonal) covariances of the TCMA noise levels, so that the
/// block placement of R matters, two markers, an encoder and a torque sensor: 26 rows.
pub fn full_sensors(model: &Model) -> Vec<SensorSpec> {
    let mut s = Vec::new();
    for (k, name) in ["imu_upper", "imu_middle", "imu_lower"].into_iter().enumerate() {
        let frame = model.frame_id(name).unwrap();
        let g = DMatrix::from_row_slice(3, 3, &[3.1e-4, 2e-5, -1e-5, 2e-5, 3.5e-4, 1e-5, -1e-5, 1e-5, 3.3e-4]);
        let a = DMatrix::from_row_slice(3, 3, &[2.8e-2, 1e-3, 5e-4, 1e-3, 4.0e-2, 2e-4, 5e-4, 2e-4, 5.8e-2]);
        let f = 1.0 + 0.1 * k as f64;
        s.push(SensorSpec::new(format!("{name}.gyro"), SensorKind::Gyroscope { frame }, g * f));
        s.push(SensorSpec::new(format!("{name}.accel"), SensorKind::Accelerometer { frame }, a * f));
    }
    for m in ["marker_UpperX", "marker_Lower6"] {
        let frame = model.frame_id(m).unwrap();
        s.push(SensorSpec::new(
            m,
            SensorKind::Marker { frame, camera_m_world: kinefuse_model::Se3::IDENTITY },
            DMatrix::identity(3, 3) * 4e-5,
        ));
    }
    s.push(SensorSpec::new("encoder.q2", SensorKind::Encoder { joint: 1 }, DMatrix::from_element(1, 1, 1e-6)));
    s.push(SensorSpec::new(
        "torque.q3",
        SensorKind::TorqueSensor { joint: 2, sign: -1.0 },
        DMatrix::from_element(1, 1, 0.5),
    ));
    s
}
