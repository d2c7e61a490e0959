//! The CAN FIFO source through the whole pipeline (`kinefuse run`: imu-acquisition → estimator → recorder):
//! the shipped Xsens MTi CAN capture (`data/can/pendulum_T1_xsens_can.log`, the bundled pendulum trial as four
//! CAN nodes) written into a FIFO by a writer paced like the bus (the capture's receive times, 4× faster) and
//! read as a live `candump -L` stream gives the same estimates, bit for bit, as the candump file replay of
//! the same capture; both are within the CAN quantisation of `kinefuse estimate` on the original `imu.csv`
//! (2⁻⁹ rad/s, 2⁻⁸ m/s², 100 µs: q within 1.1 × 10⁻³ rad here, bound 2 × 10⁻³).

use crate::common;
use common::{PipelineToml, assert_tables_bitwise_equal, kinefuse, prefix, repo, temp_dir};
use kinefuse_test_support::pipeline::pendulum_imu_only_estimator;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How much faster than the capture the FIFO writer plays it.
const SPEED: f64 = 4.0;

/// A lossless pipeline whose `[imu]` is the candump `file` (a path or a FIFO).
fn write_pipeline(dir: &Path, name: &str, file: &Path) -> PathBuf {
    let nodes = ["imu_upper", "imu_middle", "imu_lower", "imu_static"]
        .iter()
        .enumerate()
        .map(|(k, imu)| format!("{{ imu = \"{imu}\", id-base = 0x{:03x} }}", k * 0x100))
        .collect::<Vec<_>>();
    PipelineToml::lossless(&prefix(&format!("can-{name}")))
        .section("imu")
        .key("source", "\"candump\"")
        .path("file", file)
        .key("nodes", format!("[{}]", nodes.join(", ")))
        .key("wait-for-subscribers", 2)
        .estimator(&pendulum_imu_only_estimator(dir))
        .recorder(&dir.join(name))
        .write_as(&dir.join(format!("{name}.toml")))
}

/// `kinefuse run` of `pipeline`; the recorded states.
fn run(dir: &Path, pipeline: &Path, out: &Path) -> kinefuse_io::Table {
    let run = kinefuse(dir).args(["run", "-q"]).arg(pipeline).arg("--out").arg(out).output().unwrap();
    assert!(run.status.success(), "kinefuse run failed: {}", String::from_utf8_lossy(&run.stderr));
    kinefuse_io::read_csv_table(&out.join("states.csv")).unwrap()
}

/// `O_NONBLOCK` (Linux): opening a FIFO for writing fails with ENXIO until a reader has it open.
const O_NONBLOCK: i32 = 0o4000;

/// Writes `text` into the FIFO like a bus: each line when its receive time (from the first, divided by
/// `speed`) is due. Gives up after 60 s without a reader (so a failed run cannot hang the test).
fn paced_writer(fifo: PathBuf, text: String, speed: f64) -> std::thread::JoinHandle<Result<Duration, String>> {
    use std::os::unix::fs::OpenOptionsExt as _;
    std::thread::spawn(move || {
        let deadline = Instant::now() + Duration::from_secs(60);
        let mut f = loop {
            match std::fs::OpenOptions::new().write(true).custom_flags(O_NONBLOCK).open(&fifo) {
                Ok(f) => break f,
                Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(10)),
                Err(e) => return Err(format!("no reader opened the FIFO: {e}")),
            }
        };
        let start = Instant::now();
        let mut t0 = None;
        for line in text.lines() {
            let t = line
                .strip_prefix('(')
                .and_then(|l| l.split(')').next())
                .and_then(|t| t.replace('.', "").parse::<u64>().ok());
            if let Some(t) = t {
                let due = Duration::from_secs_f64((t - *t0.get_or_insert(t)) as f64 * 1e-6 / speed);
                if let Some(wait) = due.checked_sub(start.elapsed()).filter(|w| *w > Duration::from_micros(500)) {
                    std::thread::sleep(wait);
                }
            }
            let mut rest = format!("{line}\n").into_bytes();
            while !rest.is_empty() {
                match f.write(&rest) {
                    Ok(n) => drop(rest.drain(..n)),
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                        std::thread::sleep(Duration::from_millis(1))
                    }
                    Err(e) => return Err(format!("write: {e}")),
                }
            }
        }
        Ok(start.elapsed())
    })
}

#[test]
fn can_fifo_stream_gives_the_estimates_of_the_candump_file_replay() {
    let dir = temp_dir("can-fifo");
    let capture = repo().join("data/can/pendulum_T1_xsens_can.log");
    let file_states = run(&dir, &write_pipeline(&dir, "file", &capture), &dir.join("file"));

    let fifo = dir.join("bus.fifo");
    let st = std::process::Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(st.success(), "mkfifo: {st}");
    let writer = paced_writer(fifo.clone(), std::fs::read_to_string(&capture).unwrap(), SPEED);
    let started = Instant::now();
    let fifo_states = run(&dir, &write_pipeline(&dir, "fifo", &fifo), &dir.join("fifo"));
    let wrote = writer.join().unwrap().unwrap();
    // The stream was paced by its writer (8 s of capture at 4×), not replayed as fast as possible.
    assert!(started.elapsed() >= Duration::from_secs_f64(0.9 * 8.0 / SPEED), "{:?}", started.elapsed());
    assert!(wrote >= Duration::from_secs_f64(0.9 * 8.0 / SPEED), "{wrote:?}");

    assert!(file_states.n_rows() > 1000, "{} estimates", file_states.n_rows());
    assert_tables_bitwise_equal(&fifo_states, &file_states);

    // Both within the CAN quantisation (2⁻⁹ rad/s, 2⁻⁸ m/s², 100 µs) of the estimates from the original file.
    let est = pendulum_imu_only_estimator(&dir);
    let opts = kinefuse_batch::run::EstimateOptions::default();
    let o = kinefuse_batch::run::estimate(&est, &opts, &mut |_, _| {}).unwrap();
    kinefuse_batch::output::write(&dir.join("offline"), &o).unwrap();
    let offline = kinefuse_io::read_csv_table(&dir.join("offline/states.csv")).unwrap();
    assert_eq!(offline.n_rows(), fifo_states.n_rows());
    for q in ["q_q1", "q_q2", "q_q3"] {
        let (a, b) = (fifo_states.column(q).unwrap(), offline.column(q).unwrap());
        let worst = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        eprintln!("{q}: largest difference to the estimates from imu.csv {worst:e} rad");
        assert!(worst < 2e-3, "{q}: the CAN stream's estimates differ from the file's by up to {worst} rad");
    }
}
