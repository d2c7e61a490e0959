//! # kinefuse-sim
//!
//! Synthetic trials with exact ground truth, for testing the estimator: the forward dynamics of a
//! [`kinefuse_model::Model`] driven by known joint torques, sampled by simulated IMUs and markers with
//! seeded noise, biases, time offsets, dropouts and occlusions.
//!
//! ```
//! use kinefuse_model::parse_urdf;
//! use kinefuse_sim::{ImuSpec, SimConfig, TorqueProfile, simulate};
//! let model = parse_urdf(r#"<robot name="p"><link name="base"/>
//!   <link name="arm"><inertial><origin xyz="0 0 -0.5"/><mass value="1"/>
//!     <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.001"/></inertial></link>
//!   <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="1 0 0"/>
//!     <limit lower="-3" upper="3" effort="10" velocity="10"/></joint></robot>"#).unwrap();
//! let cfg = SimConfig {
//!     torque: TorqueProfile::Constant(vec![0.5]),
//!     imus: vec![ImuSpec { gyro_noise_sd_radps: 0.01, ..ImuSpec::ideal("imu", "arm", 100.0) }],
//!     ..SimConfig::new(0.5, vec![0.3], vec![0.0])
//! };
//! let trial = simulate(&model, &cfg).unwrap();
//! assert_eq!(trial.truth.n_samples(), 51); // truth at the first IMU's rate, t = 0 … 0.5 s
//! assert_eq!(trial.imu.n_samples(), 51);
//! ```
//!
//! # Units and conventions
//!
//! * SI units: s, m, kg, rad, rad/s, rad/s², N m; joint vectors in model velocity order
//!   ([`Model::velocity_names`](kinefuse_model::Model::velocity_names)); gravity is the model's
//!   ([`Model::with_gravity`](kinefuse_model::Model::with_gravity)).
//! * Dynamics: `q̈ = aba(q, q̇, τ(t) − d ∘ q̇)` (damping `d` = URDF `<dynamics damping>`, only with
//!   [`SimConfig::joint_damping`]), classical RK4 on the fixed grid `t_n = n · integration_dt_s`, `τ`
//!   evaluated at the stage times. A sample time off the grid is reached by one extra, partial RK4 step
//!   from the preceding grid state, which is not fed back into the grid (so adding a sensor never changes
//!   the trajectory); a sample within min(1e-9 s, 1e-6 · dt) of a grid point takes the grid state.
//! * IMUs: gyroscope = angular velocity of the IMU frame in IMU axes (rad/s); accelerometer = specific
//!   force `R_world_imuᵀ (a_origin − g)` in IMU axes (m/s², +9.81 "up" at rest), from
//!   [`kinefuse_model::imu_reading`] after `aba` at the sample's state and torque. Sample `k` is stamped
//!   `k / rate_hz` and measures the state at `k / rate_hz + time_offset_s` (see [`ImuSpec`]).
//!   Recorded = ideal + bias + `N(0, sd²)` per sample and axis; a dropout makes the whole sample NaN.
//! * Markers: world position of the frame origin (m) at `t = k / rate_hz`, + `N(0, sd²)` per coordinate;
//!   NaN inside occlusion intervals.
//! * Ground truth ([`Truth`]) at `k / truth_rate` (default: the first IMU's rate; see [`simulate`]),
//!   fields indexed `[sample][joint]`.
//! * Several sensors with different stamps: [`Trial::imu`] / [`Trial::markers`] are on the sorted union
//!   of the stamps with NaN where a sensor has no sample; [`Trial::imu_per_sensor`] keeps each IMU on its
//!   own stamps.
//! * Randomness: every draw comes from [`Rng`] (xoshiro256\*\* seeded through SplitMix64, normals by the
//!   polar method with a libm-free logarithm), one independent stream per sensor and purpose: the same
//!   seed gives bit-identical noise on every platform, and adding a sensor or changing a dropout
//!   probability leaves the other sensors' noise unchanged. (The noiseless trajectory uses `sin`/`cos` of
//!   the platform and may differ in the last bits across platforms.)
//! * Files ([`Trial::write_dir`]): `imu.csv` (wide IMU CSV), `markers.trc` (TRC v4, metres),
//!   `truth.csv` (`time_s, q_<joint>…, qd_<joint>…, qdd_<joint>…, tau_<joint>…`), written with
//!   kinefuse-io at full precision.

mod config;
mod energy;
mod error;
pub mod rng;
mod simulate;
mod torque;
mod trial;

pub use config::{ImuSpec, MarkerSpec, SimConfig};
pub use energy::{Energy, mechanical_energy};
pub use error::SimError;
pub use rng::Rng;
pub use simulate::{DEFAULT_TRUTH_RATE_HZ, simulate, simulate_with_truth_rate};
pub use torque::TorqueProfile;
pub use trial::{Trial, Truth};
