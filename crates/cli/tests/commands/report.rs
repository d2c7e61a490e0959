//! `kinefuse estimate --report` and `kinefuse report`: the page beside states.csv (with innovations.csv),
//! the same page again from the run folder alone and with `--truth`, the Markdown table of summaries
//! kept, and clear errors for bad arguments.
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::{Command, Output};

use crate::common;
use common::{failed, ok};
use kinefuse_test_support::{repo_root as repo, temp_dir};

fn kinefuse(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kinefuse")).current_dir(repo()).args(args).output().unwrap()
}

fn panels(html: &Path) -> usize {
    std::fs::read_to_string(html).unwrap().matches("<svg class=\"plot\"").count()
}

#[test]
fn estimate_writes_the_report_and_report_rewrites_it() {
    let dir = temp_dir("pendulum");
    let run = dir.join("run");
    let run_s = run.to_str().unwrap();
    let out = kinefuse(&[
        "estimate",
        "--config",
        "config/tcma/pendulum-imu.toml",
        "--end",
        "1.0",
        "--out",
        run_s,
        "--report",
        "-q",
    ]);
    ok(&out);
    for f in ["states.csv", "summary.json", "innovations.csv", "report.html"] {
        assert!(run.join(f).is_file(), "no {f}");
    }
    // 3 joints × 3 + step NIS + status + 3 IMUs × (gyro, accel) × 2 + the zero-torque group.
    let want = 3 * 3 + 2 + 6 * 2 + 1;
    let first = std::fs::read_to_string(run.join("report.html")).unwrap();
    assert_eq!(panels(&run.join("report.html")), want);
    assert_eq!(first.matches(">reference</span>").count(), 6, "q and τ references of the 3 joints");

    // From the folder alone: the reference the summary names, the same panels.
    let page = dir.join("again.html");
    let stdout = ok(&kinefuse(&["report", run_s, "--out", page.to_str().unwrap()]));
    assert!(stdout.contains(&format!("{want} plot panels")), "{stdout}");
    assert_eq!(std::fs::read_to_string(&page).unwrap().matches(">reference</span>").count(), 6);
    // --truth with only the angles: q references, no τ ones.
    let ik = "data/tcma/trials/pendulum_T1/ik.mot";
    ok(&kinefuse(&["report", run_s, "--truth", ik, "--out", page.to_str().unwrap()]));
    assert_eq!(std::fs::read_to_string(&page).unwrap().matches(">reference</span>").count(), 3);

    // The Markdown table of summaries is kept.
    let table = ok(&kinefuse(&["report", run.join("summary.json").to_str().unwrap()]));
    assert!(table.contains("| run | q1 q° / τ N m"), "{table}");

    let e = failed(&kinefuse(&["report", run_s, "--out", dir.join("r.txt").to_str().unwrap()]));
    assert!(e.contains(".html"), "{e}");
    let e = failed(&kinefuse(&["report", run.join("summary.json").to_str().unwrap(), "--truth", ik]));
    assert!(e.contains("--truth"), "{e}");
    let e = failed(&kinefuse(&["report", run_s, "--truth", "data/none.mot"]));
    assert!(e.contains("data/none.mot"), "{e}");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = failed(&kinefuse(&["report", empty.to_str().unwrap()]));
    assert!(e.contains("states.csv"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
