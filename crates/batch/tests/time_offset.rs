//! Clock offsets between streams: a simulated pendulum whose IMUs stamp every sample `D` s late relative
//! to the mocap. The offset is recovered from the recordings alone (no reference), applying it brings the
//! IMU + marker RMSD back to that of the synchronised trial, `[time-offset] markers-s = 0` is the plain
//! filter bit for bit, and `calibrate` writes it where the estimator reads it. Also the IMU–encoder
//! offset of the bundled KUKA trial against the dataset README's independent estimate.
#![allow(clippy::unwrap_used)]

mod common;

use common::{TempDir, data, repo, same_bits, toml_path};
use kinefuse_batch::calibrate::{CalibrateOptions, calibrate};
use kinefuse_batch::inputs::{Overrides, load};
use kinefuse_batch::run::{EstimateOptions, estimate};
use kinefuse_batch::timing::{LagSearch, joint_offset, marker_offset};
use kinefuse_epochs::Window;
use kinefuse_model::{Vec3, load_urdf};
use kinefuse_sim::{ImuSpec, MarkerSpec, SimConfig, TorqueProfile, simulate};

/// IMU stamp minus event time, s.
const D: f64 = 0.0125;
const IMUS: [&str; 3] = ["imu_upper", "imu_middle", "imu_lower"];
const MARKERS: [&str; 12] = [
    "UpperO", "UpperX", "UpperY", "Upper4", "MiddleO", "MiddleX", "MiddleY", "Middle5", "LowerO", "LowerX", "LowerY",
    "Lower4",
];

/// Simulates the trial (IMUs late by `late_s`) into `dir`.
fn trial(dir: &TempDir, late_s: f64) {
    let model = load_urdf(data("tcma/models/pendulum.urdf")).unwrap().with_gravity(Vec3::new(0.0, -9.81, 0.0));
    let imus = IMUS
        .iter()
        .map(|n| ImuSpec {
            gyro_noise_sd_radps: 0.002,
            accel_noise_sd_mps2: 0.015,
            // Measuring time minus stamp.
            time_offset_s: -late_s,
            ..ImuSpec::ideal(n, n, 100.0)
        })
        .collect();
    let markers = MARKERS
        .iter()
        .map(|m| MarkerSpec { noise_sd_m: 0.0005, ..MarkerSpec::ideal(m, &format!("marker_{m}"), 200.0) })
        .collect();
    let cfg = SimConfig {
        integration_dt_s: 2.5e-4,
        // Smooth, so that no torque step falls between IMU samples in one trial and on them in the other.
        torque: TorqueProfile::Sines {
            amplitude: vec![2.0, 1.0, 0.25],
            omega_radps: vec![3.1, 4.3, 5.7],
            phase_rad: vec![0.0, 1.0, 2.0],
        },
        imus,
        markers,
        seed: 424_242,
        ..SimConfig::new(6.0, vec![0.3, -0.2, 0.4], vec![0.0; 3])
    };
    simulate(&model, &cfg).unwrap().write_dir(&**dir).unwrap();
}

fn config(dir: &TempDir, name: &str, extra: &str) -> std::path::PathBuf {
    let imus: String = IMUS
        .iter()
        .map(|n| format!("[[imu]]\nname = \"{n}\"\ngyro-covariance = 4e-6\naccel-covariance = 2.25e-4\n\n"))
        .collect();
    let names: Vec<String> = MARKERS.iter().map(|m| format!("\"{m}\"")).collect();
    let text = format!(
        r#"[model]
urdf = {urdf}
gravity-mps2 = [0.0, -9.81, 0.0]
[data]
imu = "imu.csv"
markers = "markers.trc"
truth = ["truth.csv"]
[filter]
dt-s = 0.01
start-s = 0.1
# Every marker frame at its own time: an offset that is no multiple of the frame period would otherwise leave
# the markers fused up to half a frame from their (corrected) time.
association-window-s = 0.0
[initial]
q-rad = [0.3, -0.2, 0.4]
p0 = {{ q = 1e-3, qd = 1e-2, tau = 1.0 }}
[process-noise]
tau = 1e-3
{imus}
[markers]
names = [{names}]
covariance = 2.5e-7
[truth]
q-columns = {{ q1 = "q_q1", q2 = "q_q2", q3 = "q_q3" }}
tau-columns = {{ q1 = "tau_q1", q2 = "tau_q2", q3 = "tau_q3" }}
{extra}
"#,
        urdf = toml_path(&data("tcma/models/pendulum.urdf")),
        names = names.join(", "),
    );
    dir.write(name, &text)
}

fn run(path: &std::path::Path) -> kinefuse_batch::run::Outcome {
    estimate(path, &EstimateOptions::default(), &mut |_, _| {}).unwrap()
}

#[test]
fn the_imu_to_mocap_offset_is_recovered_and_applying_it_restores_the_synchronised_accuracy() {
    let late = TempDir::new("time_offset_late");
    trial(&late, D);
    let cfg = kinefuse_config::load(config(&late, "plain.toml", "")).unwrap();
    let inputs = load(&cfg, &Overrides::default()).unwrap();
    let built = kinefuse_config::build(&cfg, None).unwrap();
    let window = Window { start_s: cfg.filter.start_s, end_s: None };
    let o = marker_offset(&built, &inputs, window, &LagSearch::default()).unwrap().unwrap();
    assert_eq!(o.per_imu.len(), 3, "{o:?}");
    let est = o.offset_s.unwrap();
    assert!((est - D).abs() < 1e-3, "estimated {est} s, true {D} s: {o:?}");
    for l in &o.per_imu {
        assert!((l.lag_s - D).abs() < 2e-3 && l.correlation > 0.99, "{l:?}");
    }
    // No encoders in this config: no joint stream to offset.
    assert!(joint_offset(&built, &inputs, window, &LagSearch::default()).unwrap().is_none());

    // The truth is on the true (= mocap) clock, the filter on the IMU clock: every run is scored on the IMU
    // clock — the unaligned one with the true D given by hand, the aligned one through `clock = "markers"`.
    let with_truth = |name: &str, extra: &str, truth_line: &str| {
        let p = config(&late, name, extra);
        let text = std::fs::read_to_string(&p).unwrap().replace("[truth]\n", &format!("[truth]\n{truth_line}\n"));
        std::fs::write(&p, text).unwrap();
        p
    };
    let unaligned = with_truth("unaligned.toml", "", &format!("time-offset-s = {D}"));
    let aligned = with_truth("aligned.toml", &format!("[time-offset]\nmarkers-s = {est}\n"), "clock = \"markers\"");
    // After the start transient (the initial state is the true one at t = 0, the first epoch is later).
    let q = |o: &kinefuse_batch::run::Outcome| -> Vec<f64> {
        let ks: Vec<usize> = (0..o.result.t_s.len()).filter(|&k| o.result.t_s[k] > 1.0).collect();
        (0..3)
            .map(|j| {
                let r = o.reference.q[j].as_ref().unwrap();
                let ss: f64 = ks.iter().map(|&k| (o.result.x[k][j] - r.at(o.result.t_s[k])).to_degrees().powi(2)).sum();
                (ss / ks.len() as f64).sqrt()
            })
            .collect()
    };
    let unaligned = q(&run(&unaligned));
    let fixed_run = run(&aligned);
    assert_eq!(fixed_run.built.marker_time_offset_s, est);
    let fixed = q(&fixed_run);
    let sync = TempDir::new("time_offset_sync");
    trial(&sync, 0.0);
    let ideal = q(&run(&config(&sync, "plain.toml", "")));
    for j in 0..3 {
        assert!(
            fixed[j] < 1.15 * ideal[j] + 0.002,
            "q{}: aligned {:.3}° vs synchronised {:.3}°",
            j + 1,
            fixed[j],
            ideal[j]
        );
        assert!(
            unaligned[j] > 5.0 * fixed[j],
            "q{}: the offset did not matter ({:.3}° vs {:.3}°)",
            j + 1,
            unaligned[j],
            fixed[j]
        );
    }
}

#[test]
fn a_zero_offset_is_the_plain_filter_bit_for_bit_and_calibrate_writes_what_the_estimator_loads() {
    let dir = TempDir::new("time_offset_zero");
    trial(&dir, D);
    let plain = run(&config(&dir, "plain.toml", ""));
    let zero = run(&config(&dir, "zero.toml", "[time-offset]\nmarkers-s = 0.0\njoints-s = 0.0\n"));
    assert_eq!(plain.result.t_s.len(), zero.result.t_s.len());
    assert!(same_bits(&plain.result.t_s, &zero.result.t_s));
    for (a, b) in plain.result.x.iter().zip(&zero.result.x) {
        assert!(same_bits(a, b));
    }

    let cfg = kinefuse_config::load(config(&dir, "cal.toml", "[registration]\nsigma0-deg = 2\n")).unwrap();
    let opts =
        CalibrateOptions { estimate: EstimateOptions::default(), passes: 1, time_offset: Some(LagSearch::default()) };
    let cal = calibrate(&cfg, &opts, &dir.join("scratch"), &mut |_, _, _| {}).unwrap();
    let t = cal.passes[0].registration.time_offset.clone().unwrap();
    let m = t.markers_s.unwrap();
    assert!((m - D).abs() < 1e-3 && t.joints_s.is_none() && t.markers_per_imu_s.len() == 3, "{t:?}");
    let imu = dir.join("imu.csv").canonicalize().unwrap();
    assert_eq!(t.measured_on_imu.as_deref(), Some(imu.display().to_string().as_str()));
    let file = dir.join("registration.toml");
    kinefuse_batch::calibrate::write_registration(&file, &cal.passes[0].registration).unwrap();
    let loads = config(&dir, "loads.toml", &format!("[registration]\nfile = {}\n", toml_path(&file)));
    assert_eq!(kinefuse_config::build(&kinefuse_config::load(&loads).unwrap(), None).unwrap().marker_time_offset_s, m);
    // Loaded for the recording it was measured on: no warning. For another recording (here a copy in another
    // folder): the run says that the offset belongs to a different one.
    let measured = |w: &[String]| w.iter().any(|m| m.contains("[time-offset]") && m.contains("measured on"));
    assert!(!measured(&run(&loads).warnings));
    let other = dir.join("other");
    std::fs::create_dir_all(&other).unwrap();
    for f in ["imu.csv", "markers.trc", "truth.csv"] {
        std::fs::copy(dir.join(f), other.join(f)).unwrap();
    }
    let ov = Overrides {
        imu: Some(other.join("imu.csv")),
        markers: Some(other.join("markers.trc")),
        encoders: None,
        truth: vec![other.join("truth.csv")],
    };
    let o = estimate(&loads, &EstimateOptions { overrides: ov, ..EstimateOptions::default() }, &mut |_, _| {}).unwrap();
    assert!(measured(&o.warnings), "{:#?}", o.warnings);

    // The config's own value wins over estimation, and stating it in both places is refused.
    let set = config(&dir, "set.toml", "[registration]\nsigma0-deg = 2\n[time-offset]\nmarkers-s = 0.004\n");
    let cal =
        calibrate(&kinefuse_config::load(&set).unwrap(), &opts, &dir.join("scratch2"), &mut |_, _, _| {}).unwrap();
    assert_eq!(cal.time_offsets_from_config, vec!["markers"]);
    assert!(cal.time_offsets.is_empty());
    // Nothing estimated, nothing written: the config's value stays the only one.
    assert!(cal.passes[0].registration.time_offset.as_ref().is_none_or(|t| t.markers_s.is_none()), "{cal:?}");
    let both = config(
        &dir,
        "both.toml",
        &format!("[registration]\nfile = {}\n[time-offset]\nmarkers-s = 0.004\n", toml_path(&file)),
    );
    let e = kinefuse_config::build(&kinefuse_config::load(&both).unwrap(), None).err().unwrap().to_string();
    assert!(e.contains("markers-s") && e.contains("remove one") && e.contains("registration.toml"), "{e}");
    // A search wider than any accepted offset is refused before anything runs.
    let wide = CalibrateOptions { time_offset: Some(LagSearch { max_s: 100.0, ..LagSearch::default() }), ..opts };
    let e = calibrate(&cfg, &wide, &dir.join("scratch3"), &mut |_, _, _| {}).err().unwrap().to_string();
    assert!(e.contains("not ms"), "{e}");
}

#[test]
fn offsets_in_milliseconds_by_mistake_and_a_doubly_given_truth_clock_are_refused() {
    let dir = TempDir::new("time_offset_bad");
    trial(&dir, 0.0);
    let ms = config(&dir, "ms.toml", "[time-offset]\nmarkers-s = 12.5\n");
    let e = kinefuse_config::build(&kinefuse_config::load(&ms).unwrap(), None).err().unwrap().to_string();
    assert!(e.contains("ms.toml") && e.contains("markers-s = 12.5") && e.contains("not ms"), "{e}");
    let typo = config(&dir, "typo.toml", "[time-offset]\nmarker-s = 0.01\n");
    let e = kinefuse_config::load(&typo).err().unwrap().to_string();
    assert!(e.contains("marker-s"), "{e}");
    let path = config(&dir, "clock.toml", "");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("[truth]\n", "[truth]\nclock = \"markers\"\ntime-offset-s = 0.01\n");
    std::fs::write(&path, text).unwrap();
    let e = estimate(&path, &EstimateOptions::default(), &mut |_, _| {}).err().unwrap().to_string();
    assert!(e.contains("clock") && e.contains("time-offset-s"), "{e}");
}

#[test]
fn the_bundled_kuka_trial_has_the_imu_to_encoder_delay_the_dataset_readme_reports() {
    // README (data/tcma/README.md): "Residual IMU-encoder delay (not applied): T1 +21 ms", from the gyro
    // residual after registration; this estimate uses only the angular speeds.
    let cfg = kinefuse_config::load(repo("config/pipeline/kuka-encoders-estimator.toml")).unwrap();
    let inputs = load(&cfg, &Overrides::default()).unwrap();
    let built = kinefuse_config::build(&cfg, None).unwrap();
    let window = Window { start_s: cfg.filter.start_s, end_s: cfg.filter.end_s };
    let o = joint_offset(&built, &inputs, window, &LagSearch::default()).unwrap().unwrap();
    assert_eq!(o.per_imu.len(), 6, "{o:?}");
    let d = o.offset_s.unwrap();
    assert!((d - 0.021).abs() < 0.002, "{d} s");
    assert!(o.sigma_s.unwrap() < 0.001, "{o:?}");
    // `[truth] clock = "joints"` (the shipped config) moves the encoder reference by that offset.
    assert_eq!(cfg.truth.clock, kinefuse_config::TruthClock::Joints);
    let plain = kinefuse_batch::reference::build(&cfg, &built, &inputs.truth).unwrap();
    let mut shifted_built = built.clone();
    shifted_built.joint_time_offset_s = d;
    let shifted = kinefuse_batch::reference::build(&cfg, &shifted_built, &inputs.truth).unwrap();
    let (a, b) = (plain.q[1].as_ref().unwrap(), shifted.q[1].as_ref().unwrap());
    assert_eq!(a.v, b.v);
    assert!(a.t_s.iter().zip(&b.t_s).all(|(x, y)| (y - x - d).abs() < 1e-12));
}

/// `--imu` of one trial with the markers / reference still taken from the config's `[data]` (another trial's
/// folder) would fuse or score two recordings against each other: the run says so. The same folder reached by
/// another path (`config/tcma/../../data/…` vs `crates/batch/../../data/…`) is not a mismatch.
#[test]
fn an_imu_file_from_another_trial_than_the_configs_markers_and_reference_is_warned_about() {
    let cfg = kinefuse_config::load(repo("config/tcma/pendulum-imu-markers.toml")).unwrap();
    let other = Overrides { imu: Some(data("tcma/trials/pendulum_T2/imu.csv")), ..Overrides::default() };
    let w = load(&cfg, &other).unwrap().warnings;
    assert_eq!(w.len(), 3, "{w:#?}");
    for what in ["markers", "truth"] {
        assert!(
            w.iter().any(|m| m.contains(&format!("the {what} file")) && m.contains(&format!("--{what}"))),
            "{w:#?}"
        );
    }
    assert!(w.iter().all(|m| m.contains("pendulum_T2/imu.csv") && m.contains("pendulum_T1")), "{w:#?}");
    let same = Overrides { imu: Some(repo("data/tcma/trials/pendulum_T1/imu.csv")), ..Overrides::default() };
    assert!(load(&cfg, &same).unwrap().warnings.is_empty());
    let all = Overrides {
        imu: Some(data("tcma/trials/pendulum_T2/imu.csv")),
        markers: Some(data("tcma/trials/pendulum_T2/markers.trc")),
        truth: vec![data("tcma/trials/pendulum_T2/ik.mot")],
        ..Overrides::default()
    };
    assert!(load(&cfg, &all).unwrap().warnings.is_empty());
}
