//! The report of small synthetic run folders: self-contained, the expected panels, errors that name the
//! file for bad input.

#![allow(clippy::unwrap_used)]

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use kinefuse_report::{ReportOptions, Truth, TruthSeries, expected_panels, load_run, render, write_report};

const STEPS: usize = 300;
const DT_S: f64 = 0.01;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kinefuse-report-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// states.csv of a revolute joint `hinge` and a prismatic joint named `s<l&i>de` (to test escaping).
fn states_csv(joints: &[&str]) -> String {
    let mut s = String::from("time_s");
    for p in ["q", "qd", "tau", "sd_q", "sd_qd", "sd_tau"] {
        for j in joints {
            let _ = write!(s, ",{p}_{j}");
        }
    }
    s.push_str(",rows,nis,status\n");
    for k in 0..STEPS {
        let t = k as f64 * DT_S;
        let _ = write!(s, "{t}");
        for block in 0..6 {
            for (j, _) in joints.iter().enumerate() {
                let v =
                    if block < 3 { (t * (1.0 + j as f64) + block as f64).sin() } else { 0.01 * (1.0 + block as f64) };
                let _ = write!(s, ",{v}");
            }
        }
        // Step 100 has no rows (NaN NIS, predict only); steps 150–160 gated.
        let (rows, nis, status) = match k {
            100 => (0, String::new(), 1),
            150..=160 => (12, "30.5".to_string(), 16 | 8),
            _ => (14, format!("{}", 14.0 + (k as f64).sin()), 8),
        };
        let _ = writeln!(s, ",{rows},{nis},{status}");
    }
    s
}

/// Sensors: (name, kind, dim, unit).
const SENSORS: [(&str, &str, usize, &str); 6] = [
    ("imu.gyro", "gyroscope", 3, "rad/s"),
    ("imu.accel", "accelerometer", 3, "m/s^2"),
    ("marker.m1", "marker", 3, "m"),
    ("marker.m2", "marker", 3, "m"),
    ("zero_torque.hinge", "zero-torque", 1, "N m"),
    ("encoder.slide", "encoder", 1, "m"),
];

fn innovations_csv() -> String {
    let mut s = String::from("time_s");
    for (name, _, dim, _) in SENSORS {
        let axes: &[&str] = if dim == 3 { &["_x", "_y", "_z"] } else { &[""] };
        for p in ["nu", "sd_nu"] {
            for a in axes {
                let _ = write!(s, ",{p}_{name}{a}");
            }
        }
        let _ = write!(s, ",nis_{name},gated_{name}");
    }
    s.push('\n');
    for k in 0..STEPS {
        let _ = write!(s, "{}", k as f64 * DT_S);
        for (i, (_, _, dim, _)) in SENSORS.iter().enumerate() {
            let absent = k == 100 || (i == 3 && k % 7 == 0);
            for a in 0..2 * dim {
                if absent {
                    s.push(',');
                } else {
                    let _ = write!(s, ",{}", if a < *dim { 0.1 * ((k + a) as f64).cos() } else { 0.1 });
                }
            }
            if absent {
                s.push_str(",,");
            } else {
                let _ = write!(s, ",{},{}", *dim as f64 * (1.0 + 0.5 * (k as f64).sin()), u8::from(i == 0 && k == 155));
            }
        }
        s.push('\n');
    }
    s
}

fn summary_json(joints: &[&str]) -> String {
    let kinds = ["revolute", "prismatic"];
    let joints_json: Vec<String> =
        joints.iter().zip(kinds).map(|(j, k)| format!("{{\"name\": {j:?}, \"kind\": \"{k}\"}}")).collect();
    let sensors_json: Vec<String> = SENSORS
        .iter()
        .map(|(n, k, d, u)| format!("{{\"name\": \"{n}\", \"kind\": \"{k}\", \"dim\": {d}, \"unit\": \"{u}\"}}"))
        .collect();
    format!(
        r#"{{
  "config": "config/none.toml",
  "description": "synthetic <test> run",
  "warnings": ["a warning"],
  "imu": "imu.csv",
  "steps": {STEPS},
  "duration_s": 3.0,
  "wall_time_s": 0.5,
  "real_time_factor": 6.0,
  "mean_step_us": 1666.7,
  "flags": {{ "predict_only": 1 }},
  "smoothed": false,
  "rmsd": [
    {{ "joint": {:?}, "q_deg": 0.5, "tau_nm": 0.25, "q_unit": "deg", "tau_unit": "N m" }},
    {{ "joint": {:?}, "q_deg": 0.002, "tau_nm": null, "q_unit": "m", "tau_unit": "N" }}
  ],
  "filter_rmsd": null,
  "augmented": [],
  "kinefuse_version": "0.1.0",
  "truth": [],
  "joints": [{}],
  "sensors": [{}]
}}
"#,
        joints[0],
        joints[1],
        joints_json.join(", "),
        sensors_json.join(", ")
    )
}

const JOINTS: [&str; 2] = ["hinge", "s<l&i>de"];

fn full_run(name: &str) -> PathBuf {
    let d = scratch(name);
    std::fs::write(d.join("states.csv"), states_csv(&JOINTS)).unwrap();
    std::fs::write(d.join("summary.json"), summary_json(&JOINTS)).unwrap();
    std::fs::write(d.join("innovations.csv"), innovations_csv()).unwrap();
    d
}

fn count(html: &str, what: &str) -> usize {
    html.matches(what).count()
}

/// The page loads nothing: no URL of any scheme in a `src`/`href`, no script, stylesheet link, import,
/// or `url(…)`.
fn assert_self_contained(html: &str) {
    assert!(!html.contains("http://") && !html.contains("https://"), "a URL in the page");
    for bad in ["<script", "<link", "<img", "<iframe", "<object", "<embed", "@import", "url(", "src="] {
        assert!(!html.contains(bad), "the page contains {bad}");
    }
    for part in html.split("href=\"").skip(1) {
        assert!(part.starts_with('#'), "an href that is not an anchor on the page: {}", &part[..40.min(part.len())]);
    }
}

#[test]
fn page_is_self_contained_with_every_panel() {
    let dir = full_run("full");
    let run = load_run(&dir).unwrap();
    // 3 per joint + total NIS + status + 2 each for gyro, accel, encoder + markers + zero torque.
    assert_eq!(expected_panels(&run), 3 * 2 + 2 + 2 * 3 + 1 + 1);
    let out = dir.join("report.html");
    let w = write_report(&dir, &ReportOptions::default(), &out).unwrap();
    let html = std::fs::read_to_string(&out).unwrap();
    assert_eq!(w.panels, expected_panels(&run));
    assert_eq!(count(&html, "<svg class=\"plot\""), w.panels);
    assert_eq!(count(&html, "data-panel=\"q\""), 2);
    assert_eq!(count(&html, "data-panel=\"innovation\""), 3);
    assert_eq!(count(&html, "data-panel=\"nis\""), 5);
    assert_eq!(count(&html, "data-panel=\"nis-total\""), 1);
    assert_eq!(count(&html, "data-panel=\"status\""), 1);
    assert_self_contained(&html);
    // Units on the axes: degrees for the revolute joint, metres and newtons for the prismatic one.
    for unit in ["q (deg)", "q̇ (deg/s)", "τ (N m)", "q (m)", "q̇ (m/s)", "f (N)", "ν (deg/s)", "ν (m/s²)", "time (s)"]
    {
        assert!(html.contains(unit), "no axis '{unit}'");
    }
    // Metadata, tables, print style; names escaped.
    for text in ["1666.7 µs", "config/none.toml", "a warning", "@media print", "gated", "converged early"] {
        assert!(html.contains(text), "no '{text}'");
    }
    assert!(html.contains("s&lt;l&amp;i&gt;de") && !html.contains("s<l&i>de"));
    assert!(html.contains("synthetic &lt;test&gt; run"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn reference_is_drawn_when_given() {
    let dir = full_run("truth");
    let run = load_run(&dir).unwrap();
    let series = TruthSeries { t_s: (0..STEPS).map(|k| k as f64 * DT_S).collect(), v: vec![0.1; STEPS] };
    let mut truth = Truth { sources: vec!["ik.mot".into()], ..Truth::default() };
    truth.q.insert("hinge".into(), series.clone());
    truth.tau.insert("hinge".into(), series);
    let (without, _) = render(&run, &ReportOptions::default()).unwrap();
    let (with, panels) = render(&run, &ReportOptions { truth: Some(truth), notes: vec![] }).unwrap();
    assert_eq!(panels, expected_panels(&run));
    assert_eq!(count(&with, ">reference</span>"), 2, "q and τ of the hinge");
    assert_eq!(count(&without, ">reference</span>"), 0);
    assert!(with.contains("ik.mot"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn states_alone_make_a_page() {
    let dir = scratch("states-only");
    std::fs::write(dir.join("states.csv"), states_csv(&JOINTS)).unwrap();
    let run = load_run(&dir).unwrap();
    assert!(run.summary.is_none() && run.innovations.is_none());
    let (html, panels) = render(&run, &ReportOptions::default()).unwrap();
    assert_eq!(panels, 3 * 2 + 2);
    assert_eq!(count(&html, "<svg class=\"plot\""), panels);
    assert!(html.contains("joint kinds unknown"));
    assert_self_contained(&html);
    let _ = std::fs::remove_dir_all(&dir);
}

fn error_of(dir: &Path) -> String {
    match write_report(dir, &ReportOptions::default(), &dir.join("report.html")) {
        Ok(_) => panic!("a report from the bad folder {}", dir.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_inputs_are_errors_naming_the_file() {
    let dir = scratch("missing");
    let e = error_of(&dir);
    assert!(e.contains("states.csv") && e.contains("missing"), "{e}");

    let e = error_of(&dir.join("nope"));
    assert!(e.contains("nope") && e.contains("not a run folder"), "{e}");

    std::fs::write(dir.join("states.csv"), states_csv(&JOINTS)).unwrap();
    std::fs::write(dir.join("summary.json"), "{ \"steps\": 3, ").unwrap();
    let e = error_of(&dir);
    assert!(e.contains("summary.json"), "{e}");
    std::fs::write(dir.join("summary.json"), "{ \"steps\": \"many\" }").unwrap();
    let e = error_of(&dir);
    assert!(e.contains("summary.json") && e.contains("\"many\"") && e.contains("line 1"), "{e}");

    std::fs::write(dir.join("summary.json"), summary_json(&JOINTS)).unwrap();
    let mut bad = states_csv(&JOINTS);
    bad = bad.replacen("\n0.01,", "\n0.01x,", 1);
    std::fs::write(dir.join("states.csv"), bad).unwrap();
    let e = error_of(&dir);
    assert!(e.contains("states.csv") && e.contains("states.csv:3"), "{e}");

    std::fs::write(dir.join("states.csv"), "time_s,x\n0,1\n").unwrap();
    let e = error_of(&dir);
    assert!(e.contains("states.csv") && e.contains("q_"), "{e}");

    std::fs::write(dir.join("states.csv"), "time_s,q_a,qd_a,tau_a,sd_q_a,sd_qd_b\n0,1,2,3,4,5\n").unwrap();
    let e = error_of(&dir);
    assert!(e.contains("states.csv") && e.contains("sd_qd_a"), "{e}");

    std::fs::write(dir.join("states.csv"), states_csv(&JOINTS)).unwrap();
    std::fs::write(dir.join("innovations.csv"), "time_s,nu_a,nis_a,gated_a\n0,1,2,0\n").unwrap();
    let e = error_of(&dir);
    assert!(e.contains("innovations.csv") && e.contains("sd_nu_a"), "{e}");

    std::fs::write(dir.join("innovations.csv"), "").unwrap();
    let e = error_of(&dir);
    assert!(e.contains("innovations.csv"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unwritable_output_is_an_error_naming_it() {
    let dir = full_run("unwritable");
    let out = dir.join("states.csv").join("report.html");
    let e = write_report(&dir, &ReportOptions::default(), &out).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("states.csv"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
