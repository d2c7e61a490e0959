//! The shipped OpenSim pendulum job end to end: `config/opensim_pendulum.toml` → `run::estimate` → RMSD
//! against OpenSim's ground truth → `output::write` (`states.csv`, `states.mot`, `tau.sto`, `summary.json`),
//! every file read back with the kinefuse-io readers and compared with the in-memory result.
#![allow(clippy::unwrap_used)]

mod common;

use common::{TempDir, repo, same_bits};
use kinefuse_batch::run::{EstimateOptions, estimate};

/// The model's joints, in model order (pendulum3.urdf: ground → link1 → link2 → link3).
const JOINTS: [&str; 3] = ["joint1", "joint2", "joint3"];

#[test]
fn opensim_pendulum_estimate_and_outputs() {
    let config = repo("config/opensim_pendulum.toml");
    let mut calls = 0usize;
    let o = estimate(&config, &EstimateOptions::default(), &mut |done, total| {
        assert!(done <= total);
        calls += 1;
    })
    .unwrap();
    assert!(calls > 0, "progress was never reported");
    let r = &o.result;
    let steps = r.t_s.len();
    assert_eq!(steps, 501, "one epoch per IMU sample (100 Hz, 0 … 5 s)");
    assert_eq!(o.built.joint_names, JOINTS);
    // The model's own order, from the URDF (independent of the batch crate).
    let model = kinefuse_model::load_urdf(repo("data/opensim_pendulum/pendulum3.urdf")).unwrap();
    assert_eq!(model.velocity_names(), JOINTS);

    // Accuracy against the OpenSim simulation (README: ≈ 0.03° and 0.01 N m in release; the same code
    // in debug). The brief's bounds: 0.5° and 0.05 N m per joint.
    let rmsd = o.rmsd.as_ref().expect("truth.csv gives a reference");
    for (j, name) in JOINTS.iter().enumerate() {
        let q = rmsd.q_deg[j].unwrap_or_else(|| panic!("{name}: no angle reference"));
        let tau = rmsd.tau_nm[j].unwrap_or_else(|| panic!("{name}: no torque reference"));
        println!("{name}: q RMSD {q:.4}°, τ RMSD {tau:.4} N m");
        assert!(q < 0.5, "{name}: q RMSD {q}°");
        assert!(tau < 0.05, "{name}: τ RMSD {tau} N m");
        assert_eq!((rmsd.q_samples[j], rmsd.tau_samples[j]), (steps, steps), "every epoch has a reference");
    }
    for rep in &r.reports {
        assert_eq!(rep.rows, 18, "3 IMUs × (gyro + accel) at every step");
        assert_eq!(rep.status.0, 0, "{rep:?}");
        assert!(rep.nis.is_finite() && rep.nis > 0.0);
    }

    // Independent RMSD from the truth file (linear interpolation at the epoch times).
    let truth = kinefuse_io::read_csv_table(&repo("data/opensim_pendulum/truth.csv")).unwrap();
    let tt = truth.time().unwrap().to_vec();
    let interp = |col: &[f64], t: f64| {
        let i = tt.partition_point(|&x| x <= t).clamp(1, tt.len() - 1);
        let w = (t - tt[i - 1]) / (tt[i] - tt[i - 1]);
        col[i - 1] * (1.0 - w) + col[i] * w
    };
    for j in 0..3 {
        let (qc, tc) =
            (truth.require(&format!("q{}", j + 1)).unwrap(), truth.require(&format!("tau{}", j + 1)).unwrap());
        let (mut sq, mut st) = (0.0, 0.0);
        for (t, x) in r.t_s.iter().zip(&r.x) {
            sq += (x[j] - interp(qc, *t)).to_degrees().powi(2);
            st += (x[6 + j] - interp(tc, *t)).powi(2);
        }
        let (q, tau) = ((sq / steps as f64).sqrt(), (st / steps as f64).sqrt());
        let (bq, bt) = (rmsd.q_deg[j].unwrap(), rmsd.tau_nm[j].unwrap());
        assert!((q - bq).abs() <= 1e-9 * bq.max(1e-3), "joint {j}: q RMSD {q} here vs {bq} from the batch crate");
        assert!((tau - bt).abs() <= 1e-9 * bt.max(1e-3), "joint {j}: τ RMSD {tau} here vs {bt}");
    }

    // --- Outputs.
    let dir = TempDir::new("opensim_pendulum");
    let summary = kinefuse_batch::output::write(&dir, &o).unwrap();

    // states.csv: the exact header, in model joint order and grouped by quantity.
    let mut header = vec!["time_s".to_string()];
    for prefix in ["q", "qd", "tau", "sd_q", "sd_qd", "sd_tau"] {
        header.extend(JOINTS.iter().map(|j| format!("{prefix}_{j}")));
    }
    header.extend(["rows", "nis", "status"].map(String::from));
    let text = std::fs::read_to_string(dir.join("states.csv")).unwrap();
    assert_eq!(text.lines().next().unwrap(), header.join(","), "states.csv header line");
    let csv = kinefuse_io::read_csv_table(&dir.join("states.csv")).unwrap();
    assert_eq!(csv.names, header);
    assert_eq!(csv.n_rows(), steps);
    // Values read back bit for bit (the writer uses the shortest round-trip form).
    assert!(same_bits(csv.require("time_s").unwrap(), &r.t_s));
    for (k, group) in ["q", "qd", "tau"].into_iter().enumerate() {
        for (j, name) in JOINTS.iter().enumerate() {
            let col = csv.require(&format!("{group}_{name}")).unwrap();
            let want: Vec<f64> = r.x.iter().map(|x| x[3 * k + j]).collect();
            assert!(same_bits(col, &want), "{group}_{name}");
            let sd = csv.require(&format!("sd_{group}_{name}")).unwrap();
            let want: Vec<f64> = r.sd.iter().map(|s| s[3 * k + j]).collect();
            assert!(same_bits(sd, &want), "sd_{group}_{name}");
            assert!(sd.iter().all(|v| v.is_finite() && *v > 0.0), "sd_{group}_{name} must be positive");
        }
    }
    assert!(csv.require("rows").unwrap().iter().all(|&v| v == 18.0));
    assert!(csv.require("status").unwrap().iter().all(|&v| v == 0.0));
    let nis: Vec<f64> = r.reports.iter().map(|p| p.nis).collect();
    assert!(same_bits(csv.require("nis").unwrap(), &nis));

    // states.mot: OpenSim motion, angles in degrees, equal to states.csv in radians.
    let mot = kinefuse_io::read_sto(&dir.join("states.mot")).unwrap();
    assert!(mot.in_degrees, "states.mot must say inDegrees=yes");
    assert_eq!(mot.header_value("inDegrees"), Some("yes"));
    assert_eq!(mot.table.names, ["time", "joint1", "joint2", "joint3"]);
    assert_eq!(mot.table.n_rows(), steps);
    assert!(same_bits(mot.table.time().unwrap(), &r.t_s));
    for name in JOINTS {
        let deg = mot.table.require(name).unwrap();
        let rad = csv.require(&format!("q_{name}")).unwrap();
        for (d, q) in deg.iter().zip(rad) {
            assert!((d - q.to_degrees()).abs() <= 1e-12 * d.abs().max(1.0), "{name}: {d}° vs {q} rad");
        }
    }

    // tau.sto: `<joint>_moment`, not in degrees, equal to the tau_ columns.
    let sto = kinefuse_io::read_sto(&dir.join("tau.sto")).unwrap();
    assert!(!sto.in_degrees);
    assert_eq!(sto.table.names, ["time", "joint1_moment", "joint2_moment", "joint3_moment"]);
    for name in JOINTS {
        assert!(same_bits(
            sto.table.require(&format!("{name}_moment")).unwrap(),
            csv.require(&format!("tau_{name}")).unwrap()
        ));
    }

    // summary.json: the RMSD fields (and the bookkeeping) as computed. serde_json writes the shortest
    // round-trip form but, without its `float_roundtrip` feature, may parse the last bit differently:
    // numbers are compared to 1e-15 relative.
    let close = |v: &serde_json::Value, want: Option<f64>| match (v.as_f64(), want) {
        (Some(a), Some(b)) => (a - b).abs() <= 1e-15 * b.abs(),
        (None, None) => v.is_null(),
        _ => false,
    };
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(json["steps"], 501);
    let list = json["rmsd"].as_array().expect("rmsd is a list");
    assert_eq!(list.len(), 3);
    for (j, e) in list.iter().enumerate() {
        assert_eq!(e["joint"], JOINTS[j]);
        assert!(close(&e["q_deg"], rmsd.q_deg[j]), "{e} vs {:?}", rmsd.q_deg[j]);
        assert!(close(&e["tau_nm"], rmsd.tau_nm[j]), "{e} vs {:?}", rmsd.tau_nm[j]);
    }
    let max_q = rmsd.q_deg.iter().flatten().copied().fold(f64::NEG_INFINITY, f64::max);
    let max_tau = rmsd.tau_nm.iter().flatten().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!(close(&json["max_q_rmsd_deg"], Some(max_q)), "{}", json["max_q_rmsd_deg"]);
    assert!(close(&json["max_tau_rmsd_nm"], Some(max_tau)), "{}", json["max_tau_rmsd_nm"]);
    assert!(max_q < 0.5 && max_tau < 0.05);
    for flag in ["predict_only", "dropped_non_finite", "update_skipped"] {
        assert_eq!(json["flags"][flag], 0, "flags.{flag}");
    }
    assert_eq!(json["inputs"]["imu_rows"], 501);
    assert!(json["zero_torque_tightened_from_s"].is_null());
    let x0: Vec<f64> = json["x0"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(x0, [0.6, -0.4, 0.8, 0.0, 1.0, -0.5, 0.0, 0.0, 0.0]);
    assert!((json["duration_s"].as_f64().unwrap() - 5.01).abs() < 1e-9, "last − first epoch + dt");
    assert_eq!(summary.steps, 501);
}
