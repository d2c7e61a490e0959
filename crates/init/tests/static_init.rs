//! The static initialisation through its public API (`kinefuse_init::static_init`): window
//! detection, the solver and its diagnostics (observability, gyro biases, ambiguous minima, input
//! checks), on exact and noisy synthetic data and on the TCMA trials. The gradient check of the solver's
//! internal problem stays a unit test (`src/static_init/tests.rs`).
#![allow(clippy::unwrap_used)]
use std::ops::Range;
use std::path::Path;

use kinefuse_init::static_init::{
    JointPrior, StaticImu, StaticInit, StaticInitError, StaticInitOptions, StaticMinimum, detect_static_window,
    solve_static_init,
};
use kinefuse_model::{FrameIndex, Mat3, Model, Vec3, load_urdf, parse_urdf};

#[path = "common/kuka.rs"]
mod kuka;
use kuka::{G_Y_DOWN, Q_TRUE, exact_forces, kuka_frames, kuka_model, tcma};

/// xorshift64* + Box–Muller.
struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
    fn vec3(&mut self, std: f64) -> Vec3 {
        Vec3::new(self.normal(), self.normal(), self.normal()) * std
    }
}

/// Minimal CSV reader: header + numeric rows, empty field = NaN.
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(|s| s.trim().to_string()).collect();
    let rows = lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|s| s.trim().parse().unwrap_or(f64::NAN)).collect())
        .collect();
    (header, rows)
}

fn column(header: &[String], name: &str) -> usize {
    header.iter().position(|h| h == name).unwrap_or_else(|| panic!("column {name} missing"))
}

/// `(times_s, gyro per IMU, accel per IMU)` of an imu.csv for the given IMU names.
fn read_imus(path: &Path, names: &[String]) -> (Vec<f64>, Vec<Vec<Vec3>>, Vec<Vec<Vec3>>) {
    let (h, rows) = read_csv(path);
    let t = rows.iter().map(|r| r[column(&h, "time_s")]).collect();
    let series = |name: &str, kind: char| -> Vec<Vec3> {
        let c: Vec<usize> = ['x', 'y', 'z'].iter().map(|a| column(&h, &format!("{name}_{kind}{a}"))).collect();
        rows.iter().map(|r| Vec3::new(r[c[0]], r[c[1]], r[c[2]])).collect()
    };
    let gyro = names.iter().map(|n| series(n, 'g')).collect();
    let acc = names.iter().map(|n| series(n, 'a')).collect();
    (t, gyro, acc)
}

fn static_imus(frames: &[FrameIndex], gyro: &[Vec<Vec3>], acc: &[Vec<Vec3>], w: &Range<usize>) -> Vec<StaticImu> {
    frames
        .iter()
        .enumerate()
        .map(|(k, &f)| StaticImu::from_samples(f, &gyro[k][w.clone()], &acc[k][w.clone()]).unwrap())
        .collect()
}

/// `x` wrapped to (−π, π].
fn wrap_pi(x: f64) -> f64 {
    let y = (x + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if y <= -std::f64::consts::PI { y + std::f64::consts::TAU } else { y }
}

#[test]
fn static_init_kuka_exact_recovers_q() {
    let Some(root) = tcma() else { return };
    let model = kuka_model(&root.join("models/iiwa7.urdf"));
    let frames = kuka_frames(&model);
    let f = exact_forces(&model, &Q_TRUE, &frames);
    let imus: Vec<StaticImu> = frames.iter().zip(&f).map(|(&fr, &fm)| StaticImu::new(fr, fm)).collect();
    let mut q_prior = vec![0.0; 6];
    q_prior[0] = Q_TRUE[0];
    let prior = JointPrior::uniform(q_prior, 1.0);
    let opts = StaticInitOptions { force_floor_std_mps2: 1e-3, ..Default::default() };
    let r = solve_static_init(&model, &imus, &prior, &opts).unwrap();
    for j in 0..6 {
        assert!((r.q0_rad[j] - Q_TRUE[j]).abs() < 1e-6, "joint {j}: {} vs {}", r.q0_rad[j], Q_TRUE[j]);
    }
    assert_eq!(r.observable_by_gravity, [false, true, true, true, true, true], "{:?}", r.information_ratio);
    assert!(r.information_ratio[0] < 1e-9);
    assert!((r.std_rad[0] - 1.0).abs() < 1e-9, "unobservable joint keeps the prior std");
    assert!(r.residuals.iter().all(|x| x.residual_mps2.norm() < 1e-6 && x.tilt_error_rad < 1e-6));
    assert!(r.ambiguity.is_none(), "{:?}", r.ambiguity);
    assert!(r.gyro_biases.iter().all(Option::is_none));
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
}

#[test]
fn static_init_kuka_noisy_recovers_q_and_gyro_bias() {
    let Some(root) = tcma() else { return };
    let model = kuka_model(&root.join("models/iiwa7.urdf"));
    let frames = kuka_frames(&model);
    let f = exact_forces(&model, &Q_TRUE, &frames);
    let mut rng = Rng(0x1234_5678_9abc_def1);
    let bias: Vec<Vec3> = (0..6).map(|_| rng.vec3(0.005)).collect();
    let imus: Vec<StaticImu> = (0..6)
        .map(|k| {
            let acc: Vec<Vec3> = (0..200).map(|_| f[k] + rng.vec3(0.01)).collect();
            let gyro: Vec<Vec3> = (0..200).map(|_| bias[k] + rng.vec3(0.002)).collect();
            StaticImu::from_samples(frames[k], &gyro, &acc).unwrap()
        })
        .collect();
    let mut q_prior = vec![0.0; 6];
    q_prior[0] = Q_TRUE[0];
    let prior = JointPrior::uniform(q_prior, 1.0);
    let r = solve_static_init(&model, &imus, &prior, &StaticInitOptions::default()).unwrap();
    let err_deg: Vec<f64> = (0..6).map(|j| (r.q0_rad[j] - Q_TRUE[j]).to_degrees()).collect();
    eprintln!(
        "noisy: error {err_deg:.4?} deg, std {:.4?} deg",
        r.std_rad.iter().map(|s| s.to_degrees()).collect::<Vec<_>>()
    );
    assert!(err_deg.iter().all(|e| e.abs() < 0.2), "{err_deg:?}");
    assert!(!r.observable_by_gravity[0] && r.observable_by_gravity[1..].iter().all(|&o| o));
    for k in 0..6 {
        let b = r.gyro_biases[k].as_ref().unwrap();
        let s = b.std_radps.unwrap();
        assert!((s - Vec3::repeat(0.002 / 200f64.sqrt())).amax() < 5e-5, "{s:?}");
        assert!((b.bias_radps - bias[k]).amax() < 5.0 * s.amax());
    }
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
}

#[test]
fn static_init_reports_ambiguous_minima() {
    // Joint a about x, joint b about z, one IMU on link b: (qa, qb) and (−qa, qb + π) give the same tilt.
    let urdf = r#"<robot name="amb"><link name="base"/>
      <link name="l1"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
      <link name="l2"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
      <link name="imu"/>
      <joint name="a" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="1 0 0"/>
        <limit lower="-3.1" upper="3.1" effort="1" velocity="1"/></joint>
      <joint name="b" type="revolute"><parent link="l1"/><child link="l2"/><axis xyz="0 0 1"/>
        <limit lower="-3.1" upper="3.1" effort="1" velocity="1"/></joint>
      <joint name="imu_j" type="fixed"><parent link="l2"/><child link="imu"/><origin rpy="0.1 0.2 0.3"/></joint>
    </robot>"#;
    let model = parse_urdf(urdf).unwrap();
    let frame = model.frame_id("imu").unwrap();
    let q = [0.5, 1.4];
    let f = exact_forces(&model, &q, &[frame]);
    let prior = JointPrior::uniform(vec![0.0, 0.0], 2.0);
    let opts = StaticInitOptions { force_floor_std_mps2: 1e-3, ..Default::default() };
    let r = solve_static_init(&model, &[StaticImu::new(frame, f[0])], &prior, &opts).unwrap();
    assert!(r.minima.len() >= 2, "{:?}", r.minima);
    let near =
        |m: &StaticMinimum, a: f64, b: f64| (m.q_rad[0] - a).abs() < 1e-5 && wrap_pi(m.q_rad[1] - b).abs() < 1e-5;
    assert!(r.minima.iter().any(|m| near(m, 0.5, 1.4)), "{:?}", r.minima);
    assert!(r.minima.iter().any(|m| near(m, -0.5, 1.4 - std::f64::consts::PI)), "{:?}", r.minima);
    // The prior (σ 2 rad) prefers |qb| = 1.4 over 1.74; both fit the data exactly.
    assert!((r.q0_rad[0] - 0.5).abs() < 1e-4 && (r.q0_rad[1] - 1.4).abs() < 1e-4, "{:?}", r.q0_rad);
    let msg = r.ambiguity.expect("ambiguity reported");
    assert!(msg.contains("ambiguous") && msg.contains("a, b"), "{msg}");
}

#[test]
fn static_init_rejects_bad_input() {
    let model = parse_urdf(
        r#"<robot name="p"><link name="base"/>
        <link name="arm"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.001"/></inertial></link>
        <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="1 0 0"/>
        <limit lower="-3" upper="3" effort="10" velocity="10"/></joint></robot>"#,
    )
    .unwrap();
    let imu = StaticImu::new(1, Vec3::new(0.0, 0.0, 9.81));
    let opts = StaticInitOptions::default();
    assert!(matches!(
        solve_static_init(&model, std::slice::from_ref(&imu), &JointPrior::uniform(vec![0.0; 2], 1.0), &opts),
        Err(StaticInitError::InvalidInput(_))
    ));
    assert!(matches!(
        solve_static_init(&model, std::slice::from_ref(&imu), &JointPrior::uniform(vec![0.0], 0.0), &opts),
        Err(StaticInitError::InvalidInput(_))
    ));
    assert!(matches!(
        solve_static_init(&model, &[StaticImu::new(99, Vec3::z())], &JointPrior::uniform(vec![0.0], 1.0), &opts),
        Err(StaticInitError::Model(_))
    ));
    let zero_floor = StaticInitOptions { force_floor_std_mps2: 0.0, ..Default::default() };
    assert!(matches!(
        solve_static_init(&model, std::slice::from_ref(&imu), &JointPrior::uniform(vec![0.0], 1.0), &zero_floor),
        Err(StaticInitError::InvalidInput(_))
    ));
    let r = solve_static_init(&model, &[imu], &JointPrior::uniform(vec![0.0], 1.0), &opts).unwrap();
    assert!(r.q0_rad[0].abs() < 1e-9 && r.observable_by_gravity[0]);
}

#[test]
fn static_init_detects_synthetic_window() {
    let dt = 0.01;
    let n = 300;
    let t: Vec<f64> = (0..n).map(|i| i as f64 * dt).collect();
    let mut rng = Rng(7);
    // Samples 0..20 moving, 20..150 at rest, then moving again.
    let moving = |i: usize| !(20..150).contains(&i);
    let gyro: Vec<Vec<Vec3>> = (0..2)
        .map(|_| {
            (0..n)
                .map(|i| if moving(i) { Vec3::new(0.5, 0.0, 0.0) } else { Vec3::repeat(0.003) + rng.vec3(0.002) })
                .collect()
        })
        .collect();
    let acc: Vec<Vec<Vec3>> =
        (0..2).map(|_| (0..n).map(|_| Vec3::new(0.0, 9.81, 0.0) + rng.vec3(0.01)).collect()).collect();
    assert_eq!(detect_static_window(&t, &gyro, &acc, 0.03, 0.5).unwrap(), 20..150);
    // A translation without rotation (accel norm jump) inside the rest breaks the window.
    let mut acc2 = acc.clone();
    for a in &mut acc2[1][60..70] {
        *a += Vec3::new(0.0, 1.0, 0.0);
    }
    assert_eq!(detect_static_window(&t, &gyro, &acc2, 0.03, 0.5).unwrap(), 70..150);
    // NaN samples count as not static.
    let mut gyro3 = gyro.clone();
    gyro3[0][100] = Vec3::new(f64::NAN, 0.0, 0.0);
    assert_eq!(detect_static_window(&t, &gyro3, &acc, 0.03, 0.5).unwrap(), 20..100);
    // Too long a window required: the error names the threshold and the best candidate.
    let err = detect_static_window(&t, &gyro, &acc, 0.03, 2.0).unwrap_err();
    let msg = err.to_string();
    eprintln!("{msg}");
    assert!(msg.contains("0.03 rad/s") && msg.contains("samples 20..150"), "{msg}");
    let err = detect_static_window(&t, &gyro, &acc, 0.001, 0.5).unwrap_err();
    assert!(err.to_string().contains("no sample had every gyro norm below"), "{err}");
    assert!(matches!(detect_static_window(&t[1..], &gyro, &acc, 0.03, 0.5), Err(StaticInitError::InvalidInput(_))));
}

/// Solves one real trial from its detected static window; returns (window, result, error vs truth, rad).
fn real_trial(
    model: &Model,
    imu_names: &[String],
    imu_csv: &Path,
    threshold_radps: f64,
    min_duration_s: f64,
    window_override: Option<Range<usize>>,
) -> (Vec<f64>, Range<usize>, Result<StaticInit, StaticInitError>) {
    let frames: Vec<FrameIndex> = imu_names.iter().map(|n| model.frame_id(n).unwrap()).collect();
    let (t, gyro, acc) = read_imus(imu_csv, imu_names);
    let w = match window_override {
        Some(w) => w,
        None => detect_static_window(&t, &gyro, &acc, threshold_radps, min_duration_s).unwrap(),
    };
    let imus = static_imus(&frames, &gyro, &acc, &w);
    let prior = JointPrior::uniform(vec![0.0; model.nq], 1.0);
    let r = solve_static_init(model, &imus, &prior, &StaticInitOptions::default());
    (t, w, r)
}

fn print_result(trial: &str, t: &[f64], w: &Range<usize>, r: &StaticInit, truth_rad: &[f64]) -> Vec<f64> {
    let err_deg: Vec<f64> = (0..truth_rad.len()).map(|j| (r.q0_rad[j] - truth_rad[j]).to_degrees()).collect();
    eprintln!(
        "{trial}: window {}..{} (t {:.3}..{:.3} s)\n  q0     {:8.3?} deg\n  truth  {:8.3?} deg\n  error  {:8.3?} deg\n  \
         std    {:8.3?} deg\n  observable {:?}  info ratio {:?}\n  tilt residual per IMU {:.2?} deg\n  \
         gyro bias norms {:.4?} rad/s\n  ambiguity {:?}\n  warnings {:#?}",
        w.start,
        w.end,
        t[w.start],
        t[w.end - 1],
        r.q0_rad.iter().map(|x| x.to_degrees()).collect::<Vec<_>>(),
        truth_rad.iter().map(|x| x.to_degrees()).collect::<Vec<_>>(),
        err_deg,
        r.std_rad.iter().map(|x| x.to_degrees()).collect::<Vec<_>>(),
        r.observable_by_gravity,
        r.information_ratio.iter().map(|x| format!("{x:.2e}")).collect::<Vec<_>>(),
        r.residuals.iter().map(|x| x.tilt_error_rad.to_degrees()).collect::<Vec<_>>(),
        r.gyro_biases.iter().map(|b| b.as_ref().map_or(f64::NAN, |b| b.bias_radps.norm())).collect::<Vec<_>>(),
        r.ambiguity,
        r.warnings
    );
    err_deg
}

/// `R_body_sensor_fitted` of one IMU from validation/kuka_imu_registration_check.json (tiny ad-hoc
/// extraction: the object's keys appear in a fixed order).
fn fitted_r_body_sensor(json: &str, trial: &str, imu: &str) -> Mat3 {
    let at = json.find(&format!("\"{trial}\"")).unwrap();
    let at = at + json[at..].find(&format!("\"{imu}\"")).unwrap();
    let at = at + json[at..].find("\"R_body_sensor_fitted\"").unwrap();
    let body = &json[at + json[at..].find('[').unwrap()..];
    let nums: Vec<f64> = body
        .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == 'e' || c == 'E' || c == '+'))
        .filter(|x| !x.is_empty())
        .take(9)
        .map(|x| x.parse().unwrap())
        .collect();
    Mat3::from_row_slice(&nums)
}

#[test]
fn static_init_kuka_real_trials() {
    let Some(root) = tcma() else { return };
    let names: Vec<String> = (1..=6).map(|k| format!("imu_link_{k}")).collect();
    for trial in ["kuka_T2", "kuka_T3", "kuka_T1"] {
        let dir = root.join("trials").join(trial);
        let urdf = if trial == "kuka_T1" { "models/iiwa7_markers.urdf" } else { "models/iiwa7.urdf" };
        let model = kuka_model(&root.join(urdf));
        let (eh, erows) = read_csv(&dir.join("encoders.csv"));
        let truth: Vec<f64> = (1..=6).map(|j| erows[0][column(&eh, &format!("q{j}"))]).collect();
        if trial == "kuka_T1" {
            // T1 moves from the first sample (link 1 at ~0.18 rad/s) and comes to rest at the end.
            let (t, gyro, acc) = read_imus(&dir.join("imu.csv"), &names);
            let w = detect_static_window(&t, &gyro, &acc, 0.03, 0.02).unwrap();
            assert!(t[w.start] > 10.0, "{trial}: {w:?}");
            let err = detect_static_window(
                &t[..100],
                &gyro.iter().map(|g| &g[..100]).collect::<Vec<_>>(),
                &acc.iter().map(|a| &a[..100]).collect::<Vec<_>>(),
                0.03,
                0.02,
            )
            .unwrap_err();
            eprintln!("{trial}, first second: {err}");
            assert!(matches!(err, StaticInitError::NoStaticWindow { best: None, .. }), "{err}");
            // Truth: encoder mean over the window.
            let (t0, t1) = (t[w.start], t[w.end - 1]);
            let sel: Vec<&Vec<f64>> =
                erows.iter().filter(|r| r[column(&eh, "time_s")] >= t0 && r[column(&eh, "time_s")] <= t1).collect();
            let truth: Vec<f64> = (1..=6)
                .map(|j| sel.iter().map(|r| r[column(&eh, &format!("q{j}"))]).sum::<f64>() / sel.len() as f64)
                .collect();
            let (t, w, r) = real_trial(&model, &names, &dir.join("imu.csv"), 0.0, 0.0, Some(w));
            let r = r.unwrap();
            let err = print_result(&format!("{trial} (final rest)"), &t, &w, &r, &truth);
            for j in 1..6 {
                assert!(!r.observable_by_gravity[j] || err[j].abs() < 5.0, "{trial}: joint {}: {} deg", j + 1, err[j]);
            }
            continue;
        }
        let (t, w, r) = real_trial(&model, &names, &dir.join("imu.csv"), 0.03, 0.02, None);
        let r = r.unwrap();
        let err = print_result(trial, &t, &w, &r, &truth);
        assert_eq!(w.start, 0, "{trial}: the robot is at rest at the start");
        assert!(!r.observable_by_gravity[0], "{trial}: vertical joint 1 cannot be observed");
        assert!(r.q0_rad[0].abs() < 1e-9, "{trial}: joint 1 keeps its prior");
        // Joints 2, 4 and 6 (horizontal axes near the home pose) are well observed; the published IMU
        // registration is off by several degrees on these trials (README caveat), so the bound is loose.
        for j in [1, 3, 5] {
            assert!(r.observable_by_gravity[j] && err[j].abs() < 20.0, "{trial}: joint {}: {} deg", j + 1, err[j]);
        }
        // Diagnostic only (the fitted registration was derived with the encoders): re-express links 2-6's
        // forces from the fitted sensor frames S' into the registered frames S, f_S = R_BSᵀ R_BS' f_S'.
        let check = std::fs::read_to_string(root.join("validation/kuka_imu_registration_check.json")).unwrap();
        let frames = kuka_frames(&model);
        let (t, gyro, acc) = read_imus(&dir.join("imu.csv"), &names);
        let mut imus = static_imus(&frames, &gyro, &acc, &w);
        for k in 1..6 {
            let r_fit = fitted_r_body_sensor(&check, trial, &names[k]);
            let r_reg = model.frames[frames[k]].placement.rotation;
            let c = r_reg.transpose() * r_fit;
            imus[k].specific_force_mean_mps2 = c * imus[k].specific_force_mean_mps2;
        }
        let prior = JointPrior::uniform(vec![0.0; 6], 1.0);
        let rc = solve_static_init(&model, &imus, &prior, &StaticInitOptions::default()).unwrap();
        print_result(&format!("{trial} with the encoder-fitted IMU registration (diagnostic)"), &t, &w, &rc, &truth);
    }
}

#[test]
fn static_init_pendulum_real_trials() {
    let Some(root) = tcma() else { return };
    let model = load_urdf(root.join("models/pendulum.urdf")).unwrap().with_gravity(Vec3::from(G_Y_DOWN));
    let names: Vec<String> = ["imu_upper", "imu_middle", "imu_lower"].iter().map(|s| s.to_string()).collect();
    for trial in ["pendulum_T1", "pendulum_T2", "pendulum_T3"] {
        let dir = root.join("trials").join(trial);
        let (t, w, r) = real_trial(&model, &names, &dir.join("imu.csv"), 0.04, 0.2, None);
        let r = r.unwrap();
        // Truth: marker IK (degrees, mocap clock = IMU clock) averaged over the window.
        let text = std::fs::read_to_string(dir.join("ik.mot")).unwrap();
        let body = text.split("endheader").nth(1).unwrap();
        let mut lines = body.lines().filter(|l| !l.trim().is_empty());
        let header: Vec<String> = lines.next().unwrap().split_whitespace().map(str::to_string).collect();
        let cols: Vec<usize> = (1..=3).map(|j| column(&header, &format!("q{j}"))).collect();
        let (t0, t1) = (t[w.start], t[w.end - 1]);
        let mut sum = [0.0; 3];
        let mut count = 0.0;
        for l in lines {
            let v: Vec<f64> = l.split_whitespace().map(|s| s.parse().unwrap()).collect();
            if v[0] >= t0 && v[0] <= t1 {
                for j in 0..3 {
                    sum[j] += v[cols[j]].to_radians();
                }
                count += 1.0;
            }
        }
        let truth: Vec<f64> = sum.iter().map(|s| s / count).collect();
        let err = print_result(trial, &t, &w, &r, &truth);
        assert!(r.observable_by_gravity.iter().all(|&o| o), "{trial}: every pendulum axis is horizontal");
        assert!(err.iter().all(|e| e.abs() < 5.0), "{trial}: {err:?}");
    }
}
