//! `kinefuse report` on a live run folder (the recorder's: states.csv and recorder.json, no summary.json):
//! the estimator config comes from the pipeline config recorder.json names, so `--truth` maps its columns
//! and, without it, the config's own references are drawn (found by the tutorial: `--truth` failed for
//! want of a summary.json). A folder with neither file gets an error that says what is needed.

use crate::common;
use common::{PipelineToml, kinefuse, pendulum_estimator, prefix, repo, temp_dir};

#[test]
fn report_of_a_live_run_folder_draws_the_reference() {
    let r = repo();
    let dir = temp_dir("report-live");
    let imu = std::fs::read_to_string(r.join("data/tcma/trials/pendulum_T1/imu.csv")).unwrap();
    let rows: Vec<&str> = imu.lines().take(301).collect();
    std::fs::write(dir.join("imu.csv"), rows.join("\n") + "\n").unwrap();
    let p = PipelineToml::lossless(&prefix("report-live"))
        .replay("imu", &dir.join("imu.csv"), 2)
        .estimator(&pendulum_estimator())
        .recorder(&dir.join("rec"))
        .write(&dir);
    assert!(kinefuse(&dir).args(["run", "-q"]).arg(&p).status().unwrap().success());
    let rec = dir.join("rec");
    assert!(!rec.join("summary.json").exists() && rec.join("recorder.json").exists());
    let trial = r.join("data/tcma/trials/pendulum_T1");
    for (page, truth) in [("own.html", vec![]), ("given.html", vec![trial.join("ik.mot"), trial.join("id.sto")])] {
        let mut c = kinefuse(&dir);
        c.arg("report").arg(&rec).arg("--out").arg(dir.join(page));
        for t in &truth {
            c.arg("--truth").arg(t);
        }
        let out = c.output().unwrap();
        assert!(out.status.success(), "{page}: {}", String::from_utf8_lossy(&out.stderr));
        let html = std::fs::read_to_string(dir.join(page)).unwrap();
        assert!(html.matches("reference").count() > 2, "{page}: no reference drawn");
        assert!(html.contains("ik.mot"), "{page}: the reference file is not named");
    }
    let bare = dir.join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    std::fs::copy(rec.join("states.csv"), bare.join("states.csv")).unwrap();
    let out = kinefuse(&dir).arg("report").arg(&bare).arg("--truth").arg(trial.join("ik.mot")).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("neither a summary.json") && err.contains("recorder.json"), "{err}");
}
