//! Sensor sampling: determinism, noise statistics, biases, dropouts, occlusions, rates, time offsets,
//! consistency of the ideal readings with the ground truth, and configuration errors.
#![allow(clippy::unwrap_used)]

use kinefuse_test_support as common;

use kinefuse_model::{Data, Model, Vec3, forward_kinematics_acc, imu_reading, load_urdf, parse_urdf, rnea};
use kinefuse_sim::{
    ImuSpec, MarkerSpec, SimConfig, SimError, TorqueProfile, Trial, simulate, simulate_with_truth_rate,
};

fn pendulum3() -> Model {
    load_urdf(common::data("opensim_pendulum/pendulum3.urdf")).unwrap().with_gravity(Vec3::new(0.0, 0.0, -9.81))
}

fn torque() -> TorqueProfile {
    TorqueProfile::Sines {
        amplitude: vec![1.5, 0.8, 0.3],
        omega_radps: vec![2.0, 3.1, 4.3],
        phase_rad: vec![0.0, 0.5, 1.0],
    }
}

fn base(duration: f64) -> SimConfig {
    SimConfig {
        integration_dt_s: 5e-4,
        torque: torque(),
        ..SimConfig::new(duration, vec![0.6, -0.4, 0.8], vec![0.0, 1.0, -0.5])
    }
}

fn noisy_imu(name: &str, frame: &str, rate: f64) -> ImuSpec {
    ImuSpec {
        gyro_noise_sd_radps: 0.01,
        accel_noise_sd_mps2: 0.05,
        gyro_bias_radps: [0.001, -0.002, 0.003],
        accel_bias_mps2: [0.1, 0.0, -0.1],
        dropout_probability: 0.1,
        ..ImuSpec::ideal(name, frame, rate)
    }
}

fn full_config(seed: u64) -> SimConfig {
    SimConfig {
        imus: vec![noisy_imu("imu1", "link1_imu", 100.0), noisy_imu("imu3", "link3_imu", 100.0)],
        markers: vec![
            MarkerSpec { noise_sd_m: 1e-3, occlusion: vec![(0.2, 0.3)], ..MarkerSpec::ideal("m2", "link2", 50.0) },
            MarkerSpec { noise_sd_m: 1e-3, ..MarkerSpec::ideal("m3", "link3_imu", 50.0) },
        ],
        seed,
        ..base(1.0)
    }
}

/// Every number of a trial as bits (NaN-aware, exact).
fn bits(t: &Trial) -> Vec<u64> {
    let mut v = Vec::new();
    let mut push = |x: f64| v.push(x.to_bits());
    for rec in [&t.imu, &t.ideal_imu].into_iter().chain(&t.imu_per_sensor).chain(&t.ideal_imu_per_sensor) {
        rec.time_s.iter().for_each(|&x| push(x));
        for ch in &rec.imus {
            ch.gyro_radps.iter().chain(&ch.accel_mps2).flatten().for_each(|&x| push(x));
        }
    }
    for m in t.markers.iter().chain(&t.ideal_markers) {
        m.time_s.iter().for_each(|&x| push(x));
        m.positions_m.iter().flatten().flatten().for_each(|&x| push(x));
    }
    let tr = &t.truth;
    tr.time_s.iter().for_each(|&x| push(x));
    for f in [&tr.q, &tr.qd, &tr.qdd, &tr.tau, &tr.tau_damping] {
        f.iter().flatten().for_each(|&x| push(x));
    }
    v
}

fn rec_bits(r: &kinefuse_io::ImuRecording) -> Vec<u64> {
    bits(&Trial { imu: r.clone(), ..Trial::default() })
}

#[test]
fn same_seed_same_bits_other_seed_other_noise() {
    let m = pendulum3();
    let a = simulate(&m, &full_config(7)).unwrap();
    let b = simulate(&m, &full_config(7)).unwrap();
    assert!(bits(&a) == bits(&b), "same seed, different bits");
    let c = simulate(&m, &full_config(8)).unwrap();
    assert_eq!(a.truth, c.truth);
    assert_eq!(a.ideal_imu, c.ideal_imu);
    assert_eq!(a.ideal_markers, c.ideal_markers);
    // Noise differs in (almost) every sample that is present in both.
    let (ga, gc) = (&a.imu.imus[0].gyro_radps, &c.imu.imus[0].gyro_radps);
    let both: Vec<usize> = (0..ga.len()).filter(|&k| !ga[k][0].is_nan() && !gc[k][0].is_nan()).collect();
    assert!(both.len() > 50);
    assert!(both.iter().all(|&k| ga[k] != gc[k]));
    // Dropout pattern differs too.
    let nan_a: Vec<bool> = ga.iter().map(|g| g[0].is_nan()).collect();
    let nan_c: Vec<bool> = gc.iter().map(|g| g[0].is_nan()).collect();
    assert_ne!(nan_a, nan_c);
}

#[test]
fn streams_are_per_sensor() {
    // Adding a sensor or changing another sensor's dropout probability leaves a sensor's noise alone,
    // and the trajectory does not depend on the sensors.
    let m = pendulum3();
    let one = SimConfig { imus: vec![noisy_imu("imu1", "link1_imu", 100.0)], seed: 3, ..base(0.5) };
    let mut two = one.clone();
    two.imus.push(ImuSpec { dropout_probability: 0.9, ..noisy_imu("imu2", "link2_imu", 37.0) });
    let (a, b) = (simulate(&m, &one).unwrap(), simulate(&m, &two).unwrap());
    assert!(rec_bits(&a.imu_per_sensor[0]) == rec_bits(&b.imu_per_sensor[0]));
    assert_eq!(a.truth, b.truth);
}

/// Standard deviation, mean and fraction within ±1 sd of `x`.
fn stats(x: &[f64], sd: f64) -> (f64, f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let within = x.iter().filter(|v| v.abs() <= sd).count() as f64 / n;
    (var.sqrt(), mean, within)
}

#[test]
fn noise_statistics_match_configuration() {
    let m = pendulum3();
    let (sg, sa) = (0.02, 0.3);
    let spec =
        ImuSpec { gyro_noise_sd_radps: sg, accel_noise_sd_mps2: sa, ..ImuSpec::ideal("imu", "link2_imu", 2000.0) };
    let marker = MarkerSpec { noise_sd_m: 2e-3, ..MarkerSpec::ideal("mk", "link3", 2000.0) };
    let cfg = SimConfig { imus: vec![spec], markers: vec![marker], seed: 11, ..base(10.0) };
    let t = simulate(&m, &cfg).unwrap();
    let (noisy, ideal) = (&t.imu.imus[0], &t.ideal_imu.imus[0]);
    let n = noisy.gyro_radps.len();
    assert_eq!(n, 20_001);
    let mut report = String::new();
    let mut check = |what: &str, x: Vec<f64>, sd: f64| {
        let (s, mean, within) = stats(&x, sd);
        report += &format!("{what}: sd {s:.5} (cfg {sd}), mean {mean:+.2e}, within 1 sd {within:.4}\n");
        let nf = x.len() as f64;
        // sd of the sample sd ≈ sd/√(2n) = 0.5 % here: 3 % is > 5 sigma.
        assert!((s / sd - 1.0).abs() < 0.03, "{what}: sd {s} vs {sd}");
        assert!(mean.abs() < 5.0 * sd / nf.sqrt(), "{what}: mean {mean}");
        assert!((within - 0.682_689).abs() < 0.015, "{what}: fraction within 1 sd {within}");
    };
    for c in 0..3 {
        check(&format!("gyro[{c}]"), (0..n).map(|k| noisy.gyro_radps[k][c] - ideal.gyro_radps[k][c]).collect(), sg);
        check(&format!("accel[{c}]"), (0..n).map(|k| noisy.accel_mps2[k][c] - ideal.accel_mps2[k][c]).collect(), sa);
    }
    let (mk, mi) = (t.markers.as_ref().unwrap(), t.ideal_markers.as_ref().unwrap());
    for c in 0..3 {
        check(
            &format!("marker[{c}]"),
            (0..mk.n_frames()).map(|k| mk.positions_m[k][0][c] - mi.positions_m[k][0][c]).collect(),
            2e-3,
        );
    }
    // Axes are uncorrelated.
    let gx: Vec<f64> = (0..n).map(|k| noisy.gyro_radps[k][0] - ideal.gyro_radps[k][0]).collect();
    let gy: Vec<f64> = (0..n).map(|k| noisy.gyro_radps[k][1] - ideal.gyro_radps[k][1]).collect();
    let corr = gx.iter().zip(&gy).map(|(a, b)| a * b).sum::<f64>() / (n as f64 * sg * sg);
    assert!(corr.abs() < 0.03, "gyro x/y correlation {corr}");
    println!("{report}");
}

#[test]
fn bias_is_added_exactly() {
    let m = pendulum3();
    let spec = ImuSpec {
        gyro_bias_radps: [0.01, -0.02, 0.5],
        accel_bias_mps2: [-0.3, 0.2, 1.25],
        ..ImuSpec::ideal("imu", "link3_imu", 100.0)
    };
    let t = simulate(&m, &SimConfig { imus: vec![spec.clone()], ..base(0.5) }).unwrap();
    let (n, i) = (&t.imu.imus[0], &t.ideal_imu.imus[0]);
    for k in 0..n.gyro_radps.len() {
        for c in 0..3 {
            assert_eq!(n.gyro_radps[k][c], i.gyro_radps[k][c] + spec.gyro_bias_radps[c]);
            assert_eq!(n.accel_mps2[k][c], i.accel_mps2[k][c] + spec.accel_bias_mps2[c]);
        }
    }
}

#[test]
fn dropouts_make_whole_nan_rows_at_the_configured_rate() {
    let m = pendulum3();
    for p in [0.0, 0.2, 1.0] {
        let spec =
            ImuSpec { dropout_probability: p, gyro_noise_sd_radps: 0.01, ..ImuSpec::ideal("imu", "link1_imu", 2000.0) };
        let t = simulate(&m, &SimConfig { imus: vec![spec], seed: 5, ..base(10.0) }).unwrap();
        let ch = &t.imu.imus[0];
        let n = ch.gyro_radps.len();
        let mut dropped = 0usize;
        for k in 0..n {
            let vals: Vec<f64> = ch.gyro_radps[k].iter().chain(&ch.accel_mps2[k]).copied().collect();
            let nans = vals.iter().filter(|v| v.is_nan()).count();
            assert!(nans == 0 || nans == 6, "sample {k}: partial NaN row {vals:?}");
            dropped += usize::from(nans == 6);
        }
        let frac = dropped as f64 / n as f64;
        println!("p = {p}: {dropped}/{n} dropped ({frac:.4})");
        // Binomial sd at p = 0.2, n = 20001: 0.0028; 0.015 is > 5 sigma.
        assert!((frac - p).abs() < 0.015, "p = {p}: fraction {frac}");
        assert!(t.ideal_imu.imus[0].gyro_radps.iter().flatten().all(|v| v.is_finite()));
    }
}

#[test]
fn occlusions_make_nan_markers() {
    let m = pendulum3();
    let occ = vec![(0.2, 0.3), (0.71, 0.74)];
    let cfg = SimConfig {
        markers: vec![
            MarkerSpec { occlusion: occ.clone(), noise_sd_m: 1e-4, ..MarkerSpec::ideal("a", "link2", 100.0) },
            MarkerSpec::ideal("b", "link3_imu", 100.0),
        ],
        ..base(1.0)
    };
    let t = simulate(&m, &cfg).unwrap();
    let mk = t.markers.as_ref().unwrap();
    assert_eq!(mk.marker_names, ["a", "b"]);
    assert_eq!(mk.n_frames(), 101);
    assert_eq!(mk.frame, (1..=101).collect::<Vec<u64>>());
    assert_eq!(mk.data_rate_hz, 100.0);
    let mut hidden = 0;
    for (k, &tk) in mk.time_s.iter().enumerate() {
        let inside = occ.iter().any(|&(a, b)| a <= tk && tk <= b);
        hidden += usize::from(inside);
        assert_eq!(mk.positions_m[k][0][0].is_nan(), inside, "t = {tk}");
        assert!(mk.positions_m[k][0].iter().all(|v| v.is_nan() == inside));
        assert!(mk.positions_m[k][1].iter().all(|v| v.is_finite()));
    }
    assert_eq!(hidden, 11 + 4);
    assert_eq!(mk.missing_frames(0), 15);
    assert_eq!(mk.missing_frames(1), 0);
    assert!(t.ideal_markers.as_ref().unwrap().positions_m.iter().flatten().flatten().all(|v| v.is_finite()));
}

#[test]
fn different_rates_share_a_union_grid() {
    let m = pendulum3();
    let cfg = SimConfig {
        imus: vec![ImuSpec::ideal("fast", "link1_imu", 100.0), ImuSpec::ideal("slow", "link2_imu", 40.0)],
        ..base(1.0)
    };
    let t = simulate(&m, &cfg).unwrap();
    assert_eq!(t.truth.n_samples(), 101, "truth at the first IMU's rate");
    assert_eq!(t.imu_per_sensor[0].time_s.len(), 101);
    assert_eq!(t.imu_per_sensor[1].time_s.len(), 41);
    assert_eq!(t.imu_per_sensor[1].names(), ["slow"]);
    // Union of k/100 and k/40 on [0, 1]: 101 + 41 − 21 (common multiples of 1/20).
    assert_eq!(t.imu.time_s.len(), 121);
    assert!(t.imu.time_s.windows(2).all(|w| w[1] > w[0]));
    for (name, rec) in ["fast", "slow"].iter().zip(&t.imu_per_sensor) {
        let ch = t.imu.imu(name).unwrap();
        let mut j = 0;
        for (k, &tk) in t.imu.time_s.iter().enumerate() {
            let has = j < rec.time_s.len() && (rec.time_s[j] - tk).abs() < 1e-12;
            if has {
                assert_eq!(ch.gyro_radps[k], rec.imus[0].gyro_radps[j]);
                assert_eq!(ch.accel_mps2[k], rec.imus[0].accel_mps2[j]);
                j += 1;
            } else {
                assert!(ch.gyro_radps[k].iter().chain(&ch.accel_mps2[k]).all(|v| v.is_nan()), "{name} at {tk}");
            }
        }
        assert_eq!(j, rec.time_s.len(), "{name}: every sample placed");
    }
    assert!(rec_bits(&t.ideal_imu) == rec_bits(&t.imu), "ideal specs: noisy = ideal");
}

#[test]
fn ideal_readings_are_the_model_at_the_true_state() {
    // The accelerometer contains the q̈ of the true torque: the ideal readings equal imu_reading at
    // (q, q̇, q̈) of the truth, and rnea(q, q̇, q̈) = τ + τ_damping.
    let urdf = std::fs::read_to_string(common::data("opensim_pendulum/pendulum3.urdf")).unwrap();
    let damped =
        urdf.replace("<axis xyz=\"1 0 0\"/>", "<axis xyz=\"1 0 0\"/><dynamics damping=\"0.3\" friction=\"0\"/>");
    let m = parse_urdf(&damped).unwrap().with_gravity(Vec3::new(0.0, 0.0, -9.81));
    assert_eq!(m.damping, [0.3, 0.0, 0.3]);
    for joint_damping in [false, true] {
        let cfg = SimConfig {
            imus: IMU_FRAMES.iter().map(|f| ImuSpec::ideal(f, f, 100.0)).collect(),
            joint_damping,
            ..base(1.0)
        };
        let t = simulate(&m, &cfg).unwrap();
        let mut data = Data::new(&m);
        let mut worst = 0.0_f64;
        for k in 0..t.truth.n_samples() {
            let tr = &t.truth;
            for j in 0..3 {
                let expect = if joint_damping { -m.damping[j] * tr.qd[k][j] } else { 0.0 };
                assert_eq!(tr.tau_damping[k][j], expect);
            }
            let tau = rnea(&m, &mut data, &tr.q[k], &tr.qd[k], &tr.qdd[k]).unwrap().clone();
            for j in 0..3 {
                worst = worst.max((tau[j] - tr.tau[k][j] - tr.tau_damping[k][j]).abs());
            }
            forward_kinematics_acc(&m, &mut data, &tr.q[k], &tr.qd[k], &tr.qdd[k]).unwrap();
            for (s, f) in IMU_FRAMES.iter().enumerate() {
                let r = imu_reading(&m, &data, m.frame_id(f).unwrap()).unwrap();
                let ch = &t.ideal_imu.imus[s];
                for c in 0..3 {
                    assert!((ch.gyro_radps[k][c] - r.gyro_radps[c]).abs() < 1e-12);
                    assert!((ch.accel_mps2[k][c] - r.specific_force_mps2[c]).abs() < 1e-11);
                }
            }
        }
        assert!(worst < 1e-12, "rnea vs τ: {worst:e}");
    }
}

const IMU_FRAMES: [&str; 3] = ["link1_imu", "link2_imu", "link3_imu"];

#[test]
fn time_offset_shifts_the_measuring_instant() {
    // An IMU with offset δ stamps sample k at k/100 but measures the state at k/100 + δ: it equals a
    // 1 kHz offset-free IMU at stamp k/100 + δ.
    let m = pendulum3();
    let late = ImuSpec { time_offset_s: 0.003, ..ImuSpec::ideal("late", "link3_imu", 100.0) };
    let early = ImuSpec { time_offset_s: -0.004, ..ImuSpec::ideal("early", "link3_imu", 100.0) };
    let reference = ImuSpec::ideal("ref", "link3_imu", 1000.0);
    let cfg = SimConfig { imus: vec![reference, late, early], ..base(1.0) };
    let t = simulate(&m, &cfg).unwrap();
    let r = &t.imu_per_sensor[0];
    assert_eq!(r.time_s.len(), 1001);
    for (s, delta, first) in [(1, 0.003, 0.0), (2, -0.004, 0.01)] {
        let rec = &t.imu_per_sensor[s];
        assert_eq!(rec.time_s.len(), 100, "sensor {s}");
        assert!((rec.time_s[0] - first).abs() < 1e-15);
        for (k, &stamp) in rec.time_s.iter().enumerate() {
            let kr = ((stamp + delta) * 1000.0).round() as usize;
            assert!((r.time_s[kr] - (stamp + delta)).abs() < 1e-12);
            for c in 0..3 {
                assert!((rec.imus[0].gyro_radps[k][c] - r.imus[0].gyro_radps[kr][c]).abs() < 1e-12);
                assert!((rec.imus[0].accel_mps2[k][c] - r.imus[0].accel_mps2[kr][c]).abs() < 1e-11);
            }
        }
    }
    // Offset IMUs share the stamps of offset-free ones (union = 1 kHz grid).
    assert_eq!(t.imu.time_s.len(), 1001);
}

#[test]
fn off_grid_samples_use_a_partial_step() {
    // 30 Hz samples with dt = 1e-3 fall between grid points; they must agree with a run whose grid
    // contains them (dt = 1/30000) to RK4 accuracy, and the grid trajectory must not depend on them.
    let m = pendulum3();
    let cfg = |dt: f64| SimConfig { integration_dt_s: dt, ..base(2.0) };
    let coarse = simulate_with_truth_rate(&m, &cfg(1e-3), 30.0).unwrap();
    let fine = simulate_with_truth_rate(&m, &cfg(1.0 / 30_000.0), 30.0).unwrap();
    assert_eq!(coarse.truth.n_samples(), 61);
    let mut worst = 0.0_f64;
    for k in 0..61 {
        for j in 0..3 {
            worst = worst.max((coarse.truth.q[k][j] - fine.truth.q[k][j]).abs());
            worst = worst.max((coarse.truth.qd[k][j] - fine.truth.qd[k][j]).abs() * 0.1);
        }
    }
    println!("off-grid (dt 1e-3, 30 Hz) vs on-grid: {worst:.2e}");
    assert!(worst < 1e-9, "{worst:e}");
    // Same grid sampled at 100 Hz (on the grid) and 30 Hz (mostly off): at the common instants (every
    // 0.1 s, on the grid) both are the grid state, bit for bit: partial steps never feed back.
    let on = simulate_with_truth_rate(&m, &cfg(1e-3), 100.0).unwrap();
    for k in 0..=20 {
        let (a, b) = (&coarse.truth.q[3 * k], &on.truth.q[10 * k]);
        assert_eq!(a, b, "t = {}", k as f64 * 0.1);
    }
}

#[test]
fn torque_samples_are_interpolated() {
    let m = pendulum3();
    let profile = TorqueProfile::Samples {
        time_s: vec![0.0, 0.25, 1.0],
        tau: vec![vec![0.0, 0.0, 0.0], vec![1.0, -1.0, 0.5], vec![0.0, 2.0, 0.5]],
    };
    let t = simulate_with_truth_rate(&m, &SimConfig { torque: profile, ..base(1.0) }, 20.0).unwrap();
    let k = 3; // t = 0.15 → 0.6 of the first segment
    assert!((t.truth.time_s[k] - 0.15).abs() < 1e-15);
    let tau = &t.truth.tau[k];
    assert!((tau[0] - 0.6).abs() < 1e-14 && (tau[1] + 0.6).abs() < 1e-14 && (tau[2] - 0.3).abs() < 1e-14, "{tau:?}");
    assert_eq!(t.truth.tau[20], [0.0, 2.0, 0.5]);
}

fn err(m: &Model, cfg: &SimConfig) -> String {
    match simulate(m, cfg) {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn errors_name_the_bad_item() {
    let m = pendulum3();
    let e = err(&m, &SimConfig { imus: vec![ImuSpec::ideal("hip", "link_imu9", 100.0)], ..base(1.0) });
    assert!(e.contains("IMU 'hip'") && e.contains("link_imu9"), "{e}");
    let e = err(&m, &SimConfig { markers: vec![MarkerSpec::ideal("mk", "lnk2", 100.0)], ..base(1.0) });
    assert!(e.contains("marker 'mk'") && e.contains("lnk2") && e.contains("link2"), "{e}");
    let e = err(&m, &SimConfig { q0: vec![0.0; 2], ..base(1.0) });
    assert!(e.contains("q0") && e.contains("expected 3") && e.contains("got 2") && e.contains("joint3"), "{e}");
    let e = err(&m, &SimConfig { qd0: vec![0.0, f64::NAN, 0.0], ..base(1.0) });
    assert!(e.contains("qd0[1]") && e.contains("joint2"), "{e}");
    let e = err(&m, &SimConfig { torque: TorqueProfile::Constant(vec![1.0]), ..base(1.0) });
    assert!(e.contains("torque Constant") && e.contains("expected 3"), "{e}");
    let e = err(&m, &SimConfig { imus: vec![ImuSpec::ideal("a", "link1", 0.0)], ..base(1.0) });
    assert!(e.contains("IMU 'a' rate_hz") && e.contains("positive"), "{e}");
    let e = err(&m, &SimConfig { markers: vec![MarkerSpec::ideal("a", "link1", -5.0)], ..base(1.0) });
    assert!(e.contains("marker 'a' rate_hz"), "{e}");
    let e = err(&m, &SimConfig { integration_dt_s: 0.0, ..base(1.0) });
    assert!(e.contains("integration_dt_s"), "{e}");
    let e = err(&m, &SimConfig { duration_s: -1.0, ..base(1.0) });
    assert!(e.contains("duration_s"), "{e}");
    let e = err(
        &m,
        &SimConfig {
            imus: vec![ImuSpec { dropout_probability: 1.5, ..ImuSpec::ideal("a", "link1", 10.0) }],
            ..base(1.0)
        },
    );
    assert!(e.contains("IMU 'a' dropout_probability"), "{e}");
    let e = err(
        &m,
        &SimConfig {
            imus: vec![ImuSpec { accel_noise_sd_mps2: -1.0, ..ImuSpec::ideal("a", "link1", 10.0) }],
            ..base(1.0)
        },
    );
    assert!(e.contains("IMU 'a' accel_noise_sd_mps2"), "{e}");
    let e = err(
        &m,
        &SimConfig { imus: vec![ImuSpec::ideal("a", "link1", 10.0), ImuSpec::ideal("a", "link2", 10.0)], ..base(1.0) },
    );
    assert!(e.contains("'a'") && e.contains("twice"), "{e}");
    let e = err(
        &m,
        &SimConfig {
            markers: vec![MarkerSpec { occlusion: vec![(0.5, 0.1)], ..MarkerSpec::ideal("mk", "link1", 10.0) }],
            ..base(1.0)
        },
    );
    assert!(e.contains("marker 'mk' occlusion[0]"), "{e}");
    // A blow-up is reported with its time instead of producing NaN data.
    let r = simulate(&m, &SimConfig { torque: TorqueProfile::Constant(vec![1e300, 0.0, 0.0]), ..base(1.0) });
    match r {
        Err(SimError::NonFinite { time_s, what }) => {
            assert!(time_s < 0.01 && what.contains("joint"), "{time_s} {what}");
        }
        other => panic!("expected NonFinite, got {other:?}"),
    }
}
