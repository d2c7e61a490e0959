//! A lab's start for the human: the subject stands still in a pose known only roughly (a calibration
//! pose), and `[initial.static]` finds q0 from the accelerometers' gravity. Simulated with the 38-DoF
//! OpenSim model (`data/human_opensim/human38.osim`) held still in the dataset's first pose by the torques
//! that balance gravity there (τ = g(q0): pelvis residual forces and joint moments), 17 noisy IMUs. The
//! prior `q-rad` is the true pose with every rotation 5° off. What gravity observes (a segment's tilt) is
//! recovered (every IMU's gravity explained to < 0.2°, the tilt-like joints within 1° on average); what it
//! cannot (turns about the vertical, the pelvis position) stays near the prior. That needs
//! `hold-unobservable = false`: holding the weakly observed joints at the prior misfits every IMU.
#![allow(clippy::unwrap_used)]

mod common;

use common::{TempDir, data, toml_path};
use kinefuse_batch::run::{EstimateOptions, estimate};
use kinefuse_model::{Data, load_osim, rnea};
use kinefuse_sim::{ImuSpec, SimConfig, TorqueProfile, simulate};

const OFF_DEG: f64 = 5.0;

/// The dataset's first pose in model order.
fn first_pose(names: &[String]) -> Vec<f64> {
    let t = kinefuse_io::read_csv_table(&data("human_opensim/truth.csv")).unwrap();
    names.iter().map(|n| t.column(&format!("q_{n}")).unwrap()[0]).collect()
}

#[test]
fn a_still_calibration_pose_gives_the_tilts_and_keeps_the_prior_elsewhere() {
    let osim = data("human_opensim/human38.osim");
    let model = load_osim(&osim).unwrap();
    let names = model.velocity_names();
    let q0 = first_pose(&names);
    let mut d = Data::new(&model);
    let hold_tau = rnea(&model, &mut d, &q0, &vec![0.0; 38], &vec![0.0; 38]).unwrap().as_slice().to_vec();
    // The model's IMU frames (the .osim's IMU components), one per segment.
    let imu_frames: Vec<&str> = model.frames.iter().map(|f| f.name.as_str()).filter(|n| n.ends_with("_imu")).collect();
    assert_eq!(imu_frames.len(), 17, "{imu_frames:?}");
    let imu = |name: &str| ImuSpec {
        gyro_noise_sd_radps: 0.005,
        accel_noise_sd_mps2: 0.05,
        ..ImuSpec::ideal(name, name, 100.0)
    };
    let cfg = SimConfig {
        integration_dt_s: 1e-3,
        torque: TorqueProfile::Constant(hold_tau.clone()),
        imus: imu_frames.iter().map(|name| imu(name)).collect(),
        seed: 38_017,
        ..SimConfig::new(1.0, q0.clone(), vec![0.0; 38])
    };
    let dir = TempDir::new("human_static");
    simulate(&model, &cfg).unwrap().write_dir(&*dir).unwrap();
    let prior: Vec<f64> =
        q0.iter().enumerate().map(|(j, q)| if j < 3 { *q } else { q + OFF_DEG.to_radians() }).collect();
    let config = |name: &str, hold: bool| {
        let list = |v: &[f64]| v.iter().map(|x| format!("{x:.12}")).collect::<Vec<_>>().join(", ");
        let imus: String = imu_frames
            .iter()
            .map(|s| format!("[[imu]]\nname = \"{s}\"\ngyro-covariance = 2.5e-5\naccel-covariance = 2.5e-3\n"))
            .collect();
        let text = format!(
            "[model]\nosim = {osim}\n{data}iterations = 2\njacobian = \"exact\"\n[initial]\nq-rad = [{prior}]\n\
             tau-nm = [{tau}]\np0 = {{ q = 1e-4, qd = 1e-4, tau = 1.0 }}\n[initial.static]\nprior-sd-rad = 0.5\n\
             hold-unobservable = {hold}\n[process-noise]\nqd = 1e-6\ntau = 0.01\n{imus}",
            osim = toml_path(&osim),
            data = common::SIM_DATA_AND_FILTER,
            prior = list(&prior),
            tau = list(&hold_tau),
        );
        dir.write(name, &text)
    };
    let run = |path: &std::path::Path| estimate(path, &EstimateOptions::default(), &mut |_, _| {}).unwrap();
    let worst_residual = |o: &kinefuse_batch::run::Outcome| {
        o.static_init.as_ref().unwrap().tilt_residual_deg.iter().map(|(_, r)| *r).fold(0.0, f64::max)
    };

    // Every joint solved, the prior anchoring the weak directions (the setting for a branched body).
    let o = run(&config("free.toml", false));
    let s = o.static_init.as_ref().expect("q0 from the static window");
    let mut failures = vec![];
    let (mut err_tilt, mut n_tilt) = (0.0, 0);
    for (j, name) in names.iter().enumerate().skip(3) {
        let (err, moved) = ((s.q0_rad[j] - q0[j]).to_degrees(), (s.q0_rad[j] - prior[j]).to_degrees());
        println!("{name:22} observable {:5}  q0 − truth {err:7.3}°  moved {moved:7.3}°", s.observable_by_gravity[j]);
        if s.observable_by_gravity[j] && err.abs() > 1.0 {
            failures.push(format!("{name}: observable by gravity but {err:.2}° off"));
        }
        if YAW_LIKE.contains(&name.as_str()) {
            // Gravity does not see a turn about the vertical: it stays near the prior (observed ≤ 1.3°).
            if moved.abs() > 2.0 {
                failures.push(format!("{name}: a turn about the vertical moved {moved:.2}° from the prior"));
            }
        } else {
            err_tilt += err.abs();
            n_tilt += 1;
        }
    }
    let mean_tilt_err = err_tilt / n_tilt as f64;
    println!("mean |q0 − truth| over the {n_tilt} joints that are not turns about the vertical: {mean_tilt_err:.3}°");
    println!("worst IMU tilt residual {:.3}°", worst_residual(&o));
    // The pose explains every IMU's gravity, and it is far closer to the truth than the 5° prior.
    assert!(worst_residual(&o) < 0.2, "residuals {:?}", s.tilt_residual_deg);
    assert!(mean_tilt_err < 1.0, "mean error {mean_tilt_err:.3}° over the tilt-like joints");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    // The filter then runs through the still second from that start.
    assert_eq!(o.result.t_s.len(), 100);

    // Holding the weakly observed joints at the wrong prior instead spreads the misfit over every IMU.
    let held = run(&config("held.toml", true));
    println!("hold-unobservable = true: worst IMU tilt residual {:.3}°", worst_residual(&held));
    assert!(worst_residual(&held) > 10.0 * worst_residual(&o));
}

/// Rotations about axes near the vertical in this pose: gravity does not see them (they keep the prior).
const YAW_LIKE: [&str; 7] = [
    "pelvis_rotation",
    "hip_rotation_r",
    "hip_rotation_l",
    "lumbar_rotation",
    "neck_rotation",
    "shoulder_rotation_r",
    "shoulder_rotation_l",
];
