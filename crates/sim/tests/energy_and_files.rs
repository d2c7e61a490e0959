//! Energy conservation of the integrator (TCMA triple pendulum) and the trial files.
#![allow(clippy::unwrap_used)]

use kinefuse_test_support as common;

use std::path::PathBuf;

use kinefuse_io::{ImuRecording, MarkerTrial, read_csv_table, read_imu_csv, read_trc};
use kinefuse_model::{Data, Model, Vec3, load_urdf};
use kinefuse_sim::{
    ImuSpec, MarkerSpec, SimConfig, TorqueProfile, Truth, mechanical_energy, simulate, simulate_with_truth_rate,
};

fn tcma_pendulum() -> Model {
    load_urdf(common::data("tcma/models/pendulum.urdf")).unwrap().with_gravity(Vec3::new(0.0, -9.81, 0.0))
}

/// Zero torque, no damping, dt = 1e-4, 2 s: the mechanical energy drifts by less than 1e-8 of the
/// largest kinetic energy reached (a scale independent of where the potential's zero is).
#[test]
fn zero_torque_conserves_energy() {
    let m = tcma_pendulum();
    assert_eq!(m.velocity_names(), ["q1", "q2", "q3"]);
    let cfg = SimConfig { integration_dt_s: 1e-4, ..SimConfig::new(2.0, vec![0.9, -0.6, 1.1], vec![0.5, 0.0, -1.0]) };
    let t = simulate_with_truth_rate(&m, &cfg, 500.0).unwrap();
    assert_eq!(t.truth.n_samples(), 1001);
    let mut data = Data::new(&m);
    let e: Vec<_> = (0..t.truth.n_samples())
        .map(|k| mechanical_energy(&m, &mut data, &t.truth.q[k], &t.truth.qd[k]).unwrap())
        .collect();
    let ke_max = e.iter().map(|x| x.kinetic_j).fold(0.0, f64::max);
    let ke_min = e.iter().map(|x| x.kinetic_j).fold(f64::INFINITY, f64::min);
    let e0 = e[0].total_j();
    let drift = e.iter().map(|x| (x.total_j() - e0).abs()).fold(0.0, f64::max);
    let rel = drift / ke_max;
    println!(
        "energy: E0 {e0:.6} J, KE in [{ke_min:.4}, {ke_max:.4}] J, max |E − E0| {drift:.2e} J, relative {rel:.2e}"
    );
    assert!(ke_max - ke_min > 1.0, "the pendulum must actually swing");
    assert!(rel < 1e-8, "relative energy drift {rel:e}");
}

/// With URDF damping `d` and zero torque, energy falls at the rate `Σ d_i q̇_i²` (power balance).
#[test]
fn damping_dissipates_energy_at_the_right_rate() {
    let urdf = std::fs::read_to_string(common::data("tcma/models/pendulum.urdf")).unwrap();
    let urdf = urdf.replace("<axis xyz=\"0 0 1\"/>", "<axis xyz=\"0 0 1\"/><dynamics damping=\"0.2\" friction=\"0\"/>");
    let m = kinefuse_model::parse_urdf(&urdf).unwrap().with_gravity(Vec3::new(0.0, -9.81, 0.0));
    let cfg = SimConfig {
        integration_dt_s: 1e-4,
        joint_damping: true,
        ..SimConfig::new(2.0, vec![0.9, -0.6, 1.1], vec![0.5, 0.0, -1.0])
    };
    let t = simulate_with_truth_rate(&m, &cfg, 2000.0).unwrap();
    let mut data = Data::new(&m);
    let e: Vec<f64> = (0..t.truth.n_samples())
        .map(|k| mechanical_energy(&m, &mut data, &t.truth.q[k], &t.truth.qd[k]).unwrap().total_j())
        .collect();
    let power: Vec<f64> = t.truth.qd.iter().map(|v| v.iter().map(|x| 0.2 * x * x).sum()).collect();
    let dt = 1.0 / 2000.0;
    let mut dissipated = 0.0;
    for k in 1..e.len() {
        dissipated += 0.5 * dt * (power[k] + power[k - 1]);
        assert!(e[k] <= e[k - 1] + 1e-12, "energy rose at sample {k}");
    }
    let lost = e[0] - e[e.len() - 1];
    println!("damping: lost {lost:.6} J, ∫ d q̇² dt {dissipated:.6} J");
    assert!(lost > 0.1);
    assert!((lost - dissipated).abs() < 1e-5 * lost, "{lost} vs {dissipated}");
}

/// The energy helper against ½ q̇ᵀ M q̇ from CRBA.
#[test]
fn kinetic_energy_matches_mass_matrix() {
    let m = tcma_pendulum();
    let mut data = Data::new(&m);
    let (q, qd) = ([0.3, -0.2, 0.5], [1.0, -0.5, 2.0]);
    let e = mechanical_energy(&m, &mut data, &q, &qd).unwrap();
    let mm = kinefuse_model::crba(&m, &mut data, &q).unwrap().clone();
    let mut ke = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            ke += 0.5 * qd[i] * mm[(i, j)] * qd[j];
        }
    }
    assert!((e.kinetic_j - ke).abs() < 1e-13 * ke, "{} vs {ke}", e.kinetic_j);
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kinefuse-sim-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

fn assert_imu_eq(a: &ImuRecording, b: &ImuRecording) {
    assert_eq!(a.names(), b.names());
    assert!(a.time_s.iter().zip(&b.time_s).all(|(x, y)| same(*x, *y)) && a.time_s.len() == b.time_s.len());
    for (x, y) in a.imus.iter().zip(&b.imus) {
        let fx = x.gyro_radps.iter().chain(&x.accel_mps2).flatten();
        let fy = y.gyro_radps.iter().chain(&y.accel_mps2).flatten();
        assert!(fx.zip(fy).all(|(p, q)| same(*p, *q)), "IMU {}", x.name);
    }
}

fn assert_markers_eq(a: &MarkerTrial, b: &MarkerTrial) {
    assert_eq!(a.marker_names, b.marker_names);
    assert_eq!(a.frame, b.frame);
    assert_eq!(a.time_s, b.time_s);
    assert_eq!(a.data_rate_hz, b.data_rate_hz);
    let (pa, pb): (Vec<f64>, Vec<f64>) = (
        a.positions_m.iter().flatten().flatten().copied().collect(),
        b.positions_m.iter().flatten().flatten().copied().collect(),
    );
    assert_eq!(pa.len(), pb.len());
    assert!(pa.iter().zip(&pb).all(|(x, y)| same(*x, *y)));
}

#[test]
fn write_dir_round_trips_through_kinefuse_io() {
    let urdf = std::fs::read_to_string(common::data("tcma/models/pendulum.urdf")).unwrap();
    let urdf =
        urdf.replace("<axis xyz=\"0 0 1\"/>", "<axis xyz=\"0 0 1\"/><dynamics damping=\"0.05\" friction=\"0\"/>");
    let m = kinefuse_model::parse_urdf(&urdf).unwrap().with_gravity(Vec3::new(0.0, -9.81, 0.0));
    for joint_damping in [false, true] {
        let cfg = SimConfig {
            integration_dt_s: 1e-3,
            torque: TorqueProfile::Sines {
                amplitude: vec![0.5, 0.3, 0.1],
                omega_radps: vec![1.0, 2.0, 3.0],
                phase_rad: vec![0.0; 3],
            },
            imus: vec![
                ImuSpec {
                    gyro_noise_sd_radps: 0.01,
                    accel_noise_sd_mps2: 0.1,
                    dropout_probability: 0.1,
                    ..ImuSpec::ideal("imu_upper", "imu_upper", 100.0)
                },
                ImuSpec { gyro_bias_radps: [0.1, 0.2, 0.3], ..ImuSpec::ideal("imu_lower", "imu_lower", 60.0) },
            ],
            markers: vec![
                MarkerSpec {
                    noise_sd_m: 1e-3,
                    occlusion: vec![(0.1, 0.2)],
                    ..MarkerSpec::ideal("StaticO", "marker_StaticO", 100.0)
                },
                MarkerSpec::ideal("upper_body", "upper_osim_body", 100.0),
            ],
            seed: 99,
            joint_damping,
            ..SimConfig::new(0.6, vec![0.2, -0.1, 0.3], vec![0.0; 3])
        };
        let t = simulate(&m, &cfg).unwrap();
        let dir = temp_dir(if joint_damping { "damped" } else { "plain" });
        t.write_dir(&dir).unwrap();
        let imu = read_imu_csv(&dir.join("imu.csv")).unwrap();
        assert_imu_eq(&imu, &t.imu);
        assert_eq!(imu.time_s.len(), 61 + 37 - 13, "union of 100 Hz and 60 Hz stamps on [0, 0.6]");
        let mk = read_trc(&dir.join("markers.trc")).unwrap();
        assert_markers_eq(&mk, t.markers.as_ref().unwrap());
        let table = read_csv_table(&dir.join("truth.csv")).unwrap();
        let mut expected = vec!["time_s".to_string()];
        let kinds: &[&str] =
            if joint_damping { &["q", "qd", "qdd", "tau", "tau_damping"] } else { &["q", "qd", "qdd", "tau"] };
        for k in kinds {
            for j in ["q1", "q2", "q3"] {
                expected.push(format!("{k}_{j}"));
            }
        }
        assert_eq!(table.names, expected);
        assert_eq!(Truth::from_table(&table).unwrap(), t.truth);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn write_dir_without_sensors_writes_truth_only() {
    let m = tcma_pendulum();
    let t = simulate(&m, &SimConfig { integration_dt_s: 1e-3, ..SimConfig::at_rest(&m, 0.1) }).unwrap();
    assert_eq!(t.truth.n_samples(), 11, "default truth rate 100 Hz");
    let dir = temp_dir("bare");
    t.write_dir(&dir).unwrap();
    let mut files: Vec<String> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    files.sort();
    assert_eq!(files, ["truth.csv"]);
    std::fs::remove_dir_all(&dir).unwrap();
}
