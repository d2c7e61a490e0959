//! One test per mistake: a doctored copy of bundled data (or of a shipped config) in a temporary folder,
//! and the finding `kinefuse check` must report for it.
#![allow(clippy::unwrap_used)]

mod common;

use common::{TempDir, check, copy_config, data, doctor_csv, error, repo};
use kinefuse_check::Severity;

const PENDULUM: &str = "config/tcma/pendulum-imu.toml";
const PENDULUM_IMU: &str = "tcma/trials/pendulum_T1/imu.csv";

/// The pendulum config with `imu` as its IMU file.
fn pendulum_with_imu(imu: &std::path::Path) -> kinefuse_check::Report {
    check(&repo(PENDULUM), &[imu.to_path_buf()])
}

/// Applies `f` to the named columns of a table.
fn map_columns(t: &mut kinefuse_io::Table, suffixes: &[&str], f: impl Fn(f64) -> f64) {
    for (name, col) in t.names.iter().zip(t.columns.iter_mut()) {
        if suffixes.iter().any(|s| name.ends_with(s)) {
            col.iter_mut().for_each(|v| *v = f(*v));
        }
    }
}

#[test]
fn wrong_frame_name() {
    let dir = TempDir::new("frame");
    let cfg = copy_config(&dir, PENDULUM, &[("name = \"imu_upper\"", "name = \"imu_upper\"\nframe = \"imu_uper\"")]);
    let r = check(&cfg, &[]);
    let f = error(&r, "frame-missing");
    assert!(f.place.ends_with("[[imu]] 'imu_upper'"), "{f}");
    assert!(
        f.message.contains("'imu_uper'") && f.message.contains("imu_upper"),
        "names the frame and a close one: {f}"
    );
    assert!(!f.symptom.is_empty() && !f.fix.is_empty());
}

#[test]
fn imu_mapped_to_the_neighbouring_frame() {
    let dir = TempDir::new("other-frame");
    let cfg = copy_config(&dir, PENDULUM, &[("name = \"imu_upper\"", "name = \"imu_upper\"\nframe = \"imu_middle\"")]);
    let r = check(&cfg, &[]);
    let f = r.with_code("gyro-frame").next().unwrap_or_else(|| panic!("{r}"));
    assert!(f.place.contains("imu_upper_gx") && f.message.contains("imu_upper → frame 'imu_middle'"), "{f}");
    assert!(!f.message.contains("imu_lower"), "only that IMU: {f}");
}

#[test]
fn missing_imu_column() {
    let dir = TempDir::new("column");
    let imu = doctor_csv(&dir, &data(PENDULUM_IMU), "imu.csv", |t| {
        let k = t.column_index("imu_upper_az").unwrap();
        t.names.remove(k);
        t.columns.remove(k);
    });
    let r = pendulum_with_imu(&imu);
    let f = error(&r, "imu-column-missing");
    assert!(f.message.contains("imu_upper_az") && f.place.contains("'imu_upper'"), "{f}");
}

#[test]
fn gyro_in_degrees_per_second_swinging_pendulum() {
    let dir = TempDir::new("gyro-deg");
    let imu =
        doctor_csv(&dir, &data(PENDULUM_IMU), "imu.csv", |t| map_columns(t, &["_gx", "_gy", "_gz"], f64::to_degrees));
    let r = pendulum_with_imu(&imu);
    let f = error(&r, "gyro-units");
    assert!(f.message.contains("°/s"), "{f}");
    assert!(!r.has("reference-units"), "the gyroscope, not the reference, is blamed:\n{r}");
}

#[test]
fn gyro_in_degrees_per_second_slow_robot() {
    // KUKA trial 3 is slow (|ω| < 0.7 rad/s, so < 40 °/s in °/s): the gravity-direction fit decides.
    let dir = TempDir::new("gyro-deg-kuka");
    let imu = doctor_csv(&dir, &data("tcma/trials/kuka_T3/imu.csv"), "imu.csv", |t| {
        map_columns(t, &["_gx", "_gy", "_gz"], f64::to_degrees)
    });
    let r = check(&repo("config/tcma/kuka-imu.toml"), &[imu, data("tcma/trials/kuka_T3/encoders.csv")]);
    let f = error(&r, "gyro-units");
    assert!(f.message.contains("fitted scale"), "decided by the gravity direction: {f}");
}

#[test]
fn accelerometer_in_g() {
    let dir = TempDir::new("accel-g");
    let imu =
        doctor_csv(&dir, &data(PENDULUM_IMU), "imu.csv", |t| map_columns(t, &["_ax", "_ay", "_az"], |v| v / 9.80665));
    let r = pendulum_with_imu(&imu);
    let f = error(&r, "accel-units");
    assert_eq!(r.with_code("accel-units").count(), 1, "one finding for the three IMUs:\n{r}");
    for imu in ["imu_upper 0.99", "imu_middle 1.00", "imu_lower 0.99"] {
        assert!(f.message.contains(imu), "{imu}: {f}");
    }
    assert!(f.message.contains("at rest") && f.message.ends_with("the readings are in g"), "{f}");
    assert!(!r.has("accel-sign"), "the sign is not judged on a wrong scale:\n{r}");
}

#[test]
fn accelerometer_sign_flipped() {
    let dir = TempDir::new("accel-sign");
    let imu = doctor_csv(&dir, &data(PENDULUM_IMU), "imu.csv", |t| map_columns(t, &["_ax", "_ay", "_az"], |v| -v));
    let r = pendulum_with_imu(&imu);
    let f = error(&r, "accel-sign");
    assert!(["imu_upper (-1.0", "imu_middle (-1.0", "imu_lower (-1.0"].iter().all(|i| f.message.contains(i)), "{f}");
    assert!(
        !r.has("accel-units") && !r.has("gyro-units") && !r.has("gyro-sign"),
        "magnitude and gyroscope are fine:\n{r}"
    );
}

#[test]
fn one_accelerometer_axis_flipped() {
    let dir = TempDir::new("accel-axis");
    let imu = doctor_csv(&dir, &data("tcma/trials/kuka_T2/imu.csv"), "imu.csv", |t| {
        map_columns(t, &["imu_link_4_ax"], |v| -v)
    });
    let r = check(&repo("config/tcma/kuka-imu.toml"), &[imu]);
    let f = error(&r, "accel-axis");
    assert!(f.place.contains("imu_link_4") && f.message.starts_with("axis x"), "{f}");
    assert!(!r.has("accel-sign"), "{r}");
}

#[test]
fn gyroscope_sign_flipped() {
    let dir = TempDir::new("gyro-sign");
    let imu = doctor_csv(&dir, &data("tcma/trials/kuka_T2/imu.csv"), "imu.csv", |t| {
        map_columns(t, &["_gx", "_gy", "_gz"], |v| -v)
    });
    let r = check(&repo("config/tcma/kuka-imu.toml"), &[imu]);
    error(&r, "gyro-sign");
    assert!(!r.has("gyro-frame"), "the consequence is not reported again:\n{r}");
}

/// The pendulum's ik.mot rewritten by `f` (text) into `dir`.
fn doctor_mot(dir: &TempDir, f: impl FnOnce(&mut kinefuse_io::Storage)) -> std::path::PathBuf {
    let mut s = kinefuse_io::read_sto(&data("tcma/trials/pendulum_T1/ik.mot")).unwrap();
    f(&mut s);
    let p = dir.join("ik.mot");
    kinefuse_io::write_mot(&p, "ik", &s.table, s.in_degrees).unwrap();
    p
}

#[test]
fn mot_in_degrees_labelled_radians() {
    let dir = TempDir::new("mot-deg");
    let mot = doctor_mot(&dir, |s| s.in_degrees = false);
    let r = check(&repo(PENDULUM), &[mot, data("tcma/trials/pendulum_T1/id.sto")]);
    let f = error(&r, "reference-units");
    assert!(f.message.contains("inDegrees=no") && f.message.contains("degrees"), "{f}");
    assert_eq!(r.with_code("reference-units").count(), 1, "reported once:\n{r}");
}

#[test]
fn mot_in_radians_labelled_degrees() {
    let dir = TempDir::new("mot-rad");
    let mot = doctor_mot(&dir, |s| {
        for (name, col) in s.table.names.iter().zip(s.table.columns.iter_mut()) {
            if ["q1", "q2", "q3"].contains(&name.as_str()) {
                col.iter_mut().for_each(|v| *v = v.to_radians());
            }
        }
    });
    let r = check(&repo(PENDULUM), &[mot, data("tcma/trials/pendulum_T1/id.sto")]);
    let f = error(&r, "reference-units");
    assert!(f.message.contains("radians labelled as degrees"), "{f}");
}

#[test]
fn trc_in_mm_labelled_m() {
    let dir = TempDir::new("trc-mm");
    let mut trial = kinefuse_io::read_trc(&data("tcma/trials/pendulum_T1/markers.trc")).unwrap();
    for frame in &mut trial.positions_m {
        for p in frame.iter_mut() {
            p.iter_mut().for_each(|x| *x *= 1000.0);
        }
    }
    let trc = dir.join("markers.trc");
    kinefuse_io::write_trc(&trc, &trial).unwrap();
    let r = check(&repo("config/tcma/pendulum-imu-markers.toml"), &[trc]);
    let f = error(&r, "trc-units");
    assert!(f.message.contains("1002× the model's") && f.message.contains("millimetres"), "{f}");
}

#[test]
fn trc_in_m_labelled_mm() {
    let dir = TempDir::new("trc-m");
    let text = std::fs::read_to_string(data("tcma/trials/pendulum_T1/markers.trc")).unwrap();
    let text = text.replacen("400\t400\t3201\t22\tm\t", "400\t400\t3201\t22\tmm\t", 1);
    let trc = dir.write("markers.trc", &text);
    let r = check(&repo("config/tcma/pendulum-imu-markers.toml"), &[trc]);
    let f = error(&r, "trc-units");
    assert!(f.message.contains("metres but"), "{f}");
}

#[test]
fn non_monotonic_time() {
    let dir = TempDir::new("time-order");
    let imu = doctor_csv(&dir, &data(PENDULUM_IMU), "imu.csv", |t| t.columns[0].swap(100, 101));
    let r = pendulum_with_imu(&imu);
    let f = error(&r, "time-order");
    assert!(f.message.contains("data row 102 (line 103)") && f.message.contains("goes back"), "{f}");
    assert!(!r.has("dropped-samples"), "no spurious gap:\n{r}");
}

#[test]
fn dropped_samples() {
    let dir = TempDir::new("dropped");
    let imu = doctor_csv(&dir, &data(PENDULUM_IMU), "imu.csv", |t| {
        for c in &mut t.columns {
            c.drain(500..520);
        }
    });
    let r = pendulum_with_imu(&imu);
    let f = r.with_code("dropped-samples").next().unwrap_or_else(|| panic!("{r}"));
    assert_eq!(f.severity, Severity::Warning);
    assert!(f.message.starts_with("20 samples missing in 1 gap"), "{f}");
    assert_eq!(r.errors(), 0, "{r}");
}

#[test]
fn sample_rate_differs_from_dt() {
    let dir = TempDir::new("rate");
    let cfg = copy_config(&dir, PENDULUM, &[("dt-s = 0.0078125", "dt-s = 0.01")]);
    let r = check(&cfg, &[]);
    let f = r.with_code("rate-mismatch").next().unwrap_or_else(|| panic!("{r}"));
    assert_eq!(f.severity, Severity::Warning, "the filter steps at the IMU samples anyway");
    assert!(f.message.contains("128.00 Hz") && f.message.contains("dt-s = 0.01"), "{f}");
    assert!(f.fix.contains("dt-s = 0.0078125"), "{f}");
}

#[test]
fn marker_name_not_in_trc() {
    let dir = TempDir::new("marker-name");
    let cfg = copy_config(&dir, "config/tcma/pendulum-imu-markers.toml", &[("\"UpperX\"", "\"UpperXX\"")]);
    let r = check(&cfg, &[]);
    // Not in the model either: the name checks stop before the data checks that need the filter setup.
    error(&r, "frame-missing");
    assert!(error(&r, "marker-missing").message.contains("'UpperXX'"));
}

#[test]
fn live_pipeline_needs_marker_names() {
    let dir = TempDir::new("pipeline");
    let est = copy_config(&dir, "config/pipeline/pendulum-estimator.toml", &[("names = [", "# names = [")]);
    let pipe = copy_config(&dir, "config/pipeline/pendulum-replay.toml", &[]);
    assert!(est.exists());
    let r = check(&pipe, &[]);
    error(&r, "live-marker-names");
}

#[test]
fn data_arguments_are_sorted_by_kind() {
    let r = check(
        &repo("config/tcma/kuka-imu-markers.toml"),
        &[
            data("tcma/trials/kuka_T1/imu.csv"),
            data("tcma/trials/kuka_T1/markers.trc"),
            data("tcma/trials/kuka_T1/encoders.csv"),
        ],
    );
    let text = r.to_string();
    assert!(
        text.contains("imu.csv → imu")
            && text.contains("markers.trc → markers")
            && text.contains("encoders.csv → truth"),
        "{text}"
    );
    assert_eq!(r.errors(), 0, "{r}");
}

#[test]
fn imu_name_not_in_the_file() {
    let dir = TempDir::new("imu-name");
    let imu = doctor_csv(&dir, &data(PENDULUM_IMU), "imu.csv", |t| {
        for n in &mut t.names {
            if let Some(rest) = n.strip_prefix("imu_upper_") {
                *n = format!("imu_top_{rest}");
            }
        }
    });
    let r = pendulum_with_imu(&imu);
    let f = error(&r, "imu-missing");
    assert!(f.place.ends_with("[[imu]] 'imu_upper'") && f.message.contains("imu_top"), "{f}");
}

#[test]
fn free_acceleration_instead_of_specific_force() {
    let dir = TempDir::new("free-acc");
    let imu = doctor_csv(&dir, &data(PENDULUM_IMU), "imu.csv", |t| {
        // Gravity removed: each accelerometer column minus its mean over the static first 0.3 s.
        let n0 = t.columns[0].iter().take_while(|&&x| x < 0.3).count();
        for (name, col) in t.names.iter().zip(t.columns.iter_mut()) {
            if name.ends_with("_ax") || name.ends_with("_ay") || name.ends_with("_az") {
                let m = col[..n0].iter().sum::<f64>() / n0 as f64;
                col.iter_mut().for_each(|v| *v -= m);
            }
        }
    });
    let r = pendulum_with_imu(&imu);
    assert!(error(&r, "accel-units").message.contains("free acceleration"), "{r}");
}

#[test]
fn encoders_in_degrees() {
    let dir = TempDir::new("encoders-deg");
    let enc = doctor_csv(&dir, &data("tcma/trials/kuka_T1/encoders.csv"), "encoders.csv", |t| {
        map_columns(t, &["q1", "q2", "q3", "q4", "q5", "q6"], f64::to_degrees)
    });
    let r = kinefuse_check::check(
        &repo("config/pipeline/kuka-encoders-estimator.toml"),
        &kinefuse_check::DataArgs {
            overrides: kinefuse_check::Overrides { encoders: Some(enc), ..Default::default() },
            ..Default::default()
        },
    );
    let f = error(&r, "encoder-units");
    assert!(f.message.contains("q1 (Rotation0_1) up to") && f.message.contains("q6 (Rotation5_6)"), "{f}");
}

#[test]
fn markers_in_another_world_frame() {
    let dir = TempDir::new("camera");
    let cfg = copy_config(
        &dir,
        "config/tcma/pendulum-imu-markers.toml",
        &[(
            "covariance = 4.0e-5\n",
            "covariance = 4.0e-5\ncamera-in-world = { xyz = [0.0, 0.0, 0.0], rpy = [1.5707963, 0.0, 0.0] }\n",
        )],
    );
    let r = check(&cfg, &[]);
    let f = r.with_code("marker-offset").next().unwrap_or_else(|| panic!("{r}"));
    assert_eq!(f.severity, Severity::Warning);
    assert!(f.message.contains("camera-in-world"), "{f}");
}
