//! `source = "candump"` as a live stream, end to end, and the CAN config errors.
//!
//! The shipped capture (`data/can/pendulum_T1_xsens_can.log`: the bundled pendulum trial as four Xsens MTi
//! CAN nodes) is written into a FIFO by a writer paced like the bus (the capture's receive times, 4× faster),
//! read by imu-acquisition as a live `candump -L` stream and published: every sample equals the one the file
//! replay of the same capture publishes (values, times, counters, order), only the host stamps differ (those
//! of the stream follow the writer). Standard input (`file = "-"`) is read by the service binary until the
//! writer closes it.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::device::{CAPTURE_NODES, shipped_capture, xsens_can_capture};

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use kinefuse_imu_acquisition::{Options, RunStats, open_source, run_with};
use kinefuse_io::read_imu_csv;
use kinefuse_msgs::ImuSample;
use kinefuse_pipeline::config::PipelineConfig;

/// How much faster than the capture the FIFO writer plays it.
const SPEED: f64 = 4.0;

fn opts() -> Options {
    common::device_options(Duration::from_secs(20))
}

/// The `nodes = [...]` of the shipped capture.
fn nodes_toml() -> String {
    let n: Vec<String> =
        CAPTURE_NODES.iter().map(|(imu, base)| format!("{{ imu = \"{imu}\", id-base = {base:#x} }}")).collect();
    format!("[{}]", n.join(", "))
}

/// A lossless pipeline with a candump `[imu]` reading `file` plus `extra` keys, written to `<dir>/<test>.toml`.
fn candump_config(dir: &Path, test: &str, file: &str, extra: &str) -> PipelineConfig {
    let text = format!(
        "prefix = \"{}\"\nmode = \"lossless\"\nbuffer = 8192\n\n[imu]\nsource = \"candump\"\nfile = '{file}'\nnodes = \
         {}\nwait-for-subscribers = 1\n{extra}",
        common::prefix(test),
        nodes_toml()
    );
    let path = dir.join(format!("{test}.toml"));
    std::fs::write(&path, text).unwrap();
    PipelineConfig::load(&path).unwrap()
}

/// Runs imu-acquisition on `cfg` in a thread and collects what it publishes.
fn collect(cfg: &PipelineConfig) -> (common::Received, RunStats) {
    let probe = common::subscribe(cfg);
    let run_cfg = cfg.clone();
    let runner = std::thread::spawn(move || run_with(&run_cfg, &opts(), &|| false));
    let r = probe.receive(|_| {}, || runner.is_finished());
    let stats = runner.join().unwrap().unwrap();
    (r, stats)
}

/// `mkfifo <path>`.
fn mkfifo(path: &Path) {
    let st = Command::new("mkfifo").arg(path).status().expect("mkfifo runs");
    assert!(st.success(), "mkfifo {}: {st}", path.display());
}

/// The receive time of a candump line, µs (`None` for comments).
fn line_time_us(line: &str) -> Option<u64> {
    let ts = line.strip_prefix('(')?.split(')').next()?;
    let (s, us) = ts.split_once('.')?;
    Some(s.parse::<u64>().ok()? * 1_000_000 + us.parse::<u64>().ok()?)
}

/// Writes `text` into the FIFO like a bus: each line when its receive time (relative to the first, divided by
/// `speed`) is due. Returns how long the writing took.
fn paced_writer(fifo: PathBuf, text: String, speed: f64) -> std::thread::JoinHandle<Duration> {
    std::thread::spawn(move || {
        let mut f = std::fs::OpenOptions::new().write(true).open(&fifo).expect("open the FIFO for writing");
        let start = Instant::now();
        let mut t0 = None;
        for line in text.lines() {
            if let Some(t) = line_time_us(line) {
                let due = Duration::from_secs_f64((t - *t0.get_or_insert(t)) as f64 * 1e-6 / speed);
                if let Some(wait) = due.checked_sub(start.elapsed()).filter(|w| *w > Duration::from_micros(500)) {
                    std::thread::sleep(wait);
                }
            }
            f.write_all(line.as_bytes()).unwrap();
            f.write_all(b"\n").unwrap();
        }
        f.flush().unwrap();
        start.elapsed()
    })
}

/// The published samples agree except for the host stamps and the order of equal-time nodes.
fn assert_same_samples(live: &[ImuSample], file: &[ImuSample]) {
    assert_eq!(live.len(), file.len(), "sample counts");
    for (j, (a, b)) in live.iter().zip(file).enumerate() {
        assert_eq!((a.sequence, a.epoch, a.sensor, a.status), (b.sequence, b.epoch, b.sensor, b.status), "sample {j}");
        assert_eq!(a.time_s.to_bits(), b.time_s.to_bits(), "time_s of sample {j}");
        assert_eq!(a.device_time_ns, b.device_time_ns, "device time of sample {j}");
        assert!(common::same3(a.gyro_radps, b.gyro_radps), "gyro of sample {j}");
        assert!(common::same3(a.specific_force_mps2, b.specific_force_mps2), "accel of sample {j}");
    }
}

#[test]
fn the_shipped_capture_is_the_bundled_trial_on_four_can_nodes() {
    let rec = read_imu_csv(&common::bundled("imu.csv")).unwrap();
    let want = xsens_can_capture(&rec);
    if std::env::var_os("KINEFUSE_WRITE_CAPTURE").is_some() {
        std::fs::create_dir_all(shipped_capture().parent().unwrap()).unwrap();
        std::fs::write(shipped_capture(), &want).unwrap();
    }
    let got = std::fs::read_to_string(shipped_capture()).expect("the shipped capture");
    let diff = got.lines().zip(want.lines()).position(|(a, b)| a != b);
    assert!(diff.is_none(), "line {} differs (KINEFUSE_WRITE_CAPTURE=1 rewrites the file)", diff.unwrap_or(0) + 1);
    assert_eq!(got.lines().count(), want.lines().count());
    assert_eq!(got.lines().count(), 1 + rec.n_samples() * 4 * 5);
}

#[test]
fn fifo_stream_of_the_shipped_capture_publishes_what_the_file_replay_does() {
    let dir = common::scratch("can-fifo");
    let capture = shipped_capture().canonicalize().unwrap();
    let file_cfg = candump_config(&dir, "can-fifo-file", &capture.display().to_string(), "");
    let (file, file_stats) = collect(&file_cfg);
    let n = 4 * read_imu_csv(&common::bundled("imu.csv")).unwrap().n_samples();
    assert_eq!(file.items.len(), n, "{file_stats}");

    let fifo = dir.join("bus.fifo");
    mkfifo(&fifo);
    let live_cfg = candump_config(&dir, "can-fifo-live", "bus.fifo", "");
    let writer = paced_writer(fifo, std::fs::read_to_string(&capture).unwrap(), SPEED);
    let (live, stats) = collect(&live_cfg);
    let wrote = writer.join().unwrap();

    assert_same_samples(&live.items, &file.items);
    common::assert_end_of_stream(&live, n as u64);
    assert!(stats.source.starts_with("candump stream"), "{}", stats.source);
    let report = stats.source_report.clone().unwrap();
    assert!(report.contains("closed: end of stream (the writer closed it)"), "{report}");
    assert!(report.contains("imu_middle @ 0x100: 1024 samples"), "{report}");
    // Stamped on arrival: the host stamps follow the writer (the capture's span / SPEED), not a replay pacing.
    let span_s = 1023.0 / 128.0 / SPEED;
    let host = |s: &ImuSample| s.host_receive_ns as f64 * 1e-9;
    let stamped = host(&live.items[n - 1]) - host(&live.items[0]);
    assert!(
        stamped >= 0.9 * span_s && stamped <= wrote.as_secs_f64() + 0.1,
        "stamps span {stamped} s, wrote {wrote:?}"
    );
    assert!(live.items.windows(2).all(|w| w[1].host_receive_ns >= w[0].host_receive_ns - 2_000_000));
}

#[test]
fn standard_input_is_read_until_the_writer_closes_it() {
    let dir = common::scratch("can-stdin");
    let cfg = candump_config(&dir, "can-stdin", "-", "time-base = \"host\"\n");
    let text = std::fs::read_to_string(shipped_capture()).unwrap();
    // The first 128 rows (1 s), at the capture's own rate.
    let lines: Vec<String> = text.lines().take(1 + 128 * 20).map(str::to_string).collect();
    let probe = common::subscribe(&cfg);
    let mut child = Command::new(env!("CARGO_BIN_EXE_kinefuse-imu-acquisition"))
        .arg("--pipeline")
        .arg(&cfg.source)
        .args(["--wait-timeout-s", "20"])
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || {
        let start = Instant::now();
        let t0 = line_time_us(&lines[1]).unwrap();
        for l in &lines {
            if let Some(due) = line_time_us(l).map(|t| Duration::from_micros(t - t0))
                && let Some(w) = due.checked_sub(start.elapsed())
            {
                std::thread::sleep(w);
            }
            writeln!(stdin, "{l}").unwrap();
        }
        // Dropping stdin closes the stream: the writer is gone.
    });
    let r = probe.receive(|_| {}, || false);
    writer.join().unwrap();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert_eq!(r.items.len(), 4 * 128, "{stderr}");
    common::assert_end_of_stream(&r, 4 * 128);
    assert!(stderr.contains("candump stream standard input") && stderr.contains("closed: end of stream"), "{stderr}");
    // time-base = "host": time_s is host monotonic time through each node's clock fit, so it lies within a few
    // ms of the arrival stamp (the device clock starts at 0.0075 s); a reader descheduled under load only
    // delays some arrivals.
    let mut lags: Vec<f64> = r.items[40..].iter().map(|s| s.host_receive_ns as f64 * 1e-9 - s.time_s).collect();
    lags.sort_by(f64::total_cmp);
    let (median, worst) = (lags[lags.len() / 2], lags[0].abs().max(lags[lags.len() - 1].abs()));
    assert!(median.abs() < 0.02 && worst < 0.25, "arrival − time_s: median {median} s, worst {worst} s");
}

#[test]
fn unknown_ids_and_frames_of_another_length_are_counted_not_fatal() {
    let dir = common::scratch("can-ids");
    // One node at 0x000 only: the frames of the three others (0x105, 0x206, …) are ids the DBC does not know.
    let capture = shipped_capture().canonicalize().unwrap();
    let path = dir.join("one-node.toml");
    std::fs::write(
        &path,
        format!(
            "prefix = \"{}\"\n[imu]\nsource = \"candump\"\nfile = '{}'\nnodes = [{{ imu = \"imu_upper\" }}]\n",
            common::prefix("can-ids"),
            capture.display()
        ),
    )
    .unwrap();
    let (mut source, _) = open_source(&PipelineConfig::load(&path).unwrap()).unwrap();
    let mut epoch = kinefuse_imu_acquisition::Epoch::default();
    let mut n = 0;
    while source.next_epoch(&mut epoch).unwrap() == kinefuse_imu_acquisition::Next::Epoch {
        assert_eq!(epoch.readings[0].sensor.as_str(), "imu_upper");
        n += 1;
    }
    assert_eq!(n, 1024);
    let report = source.summary().unwrap();
    assert!(report.contains("15360 frames with ids not in the DBC (0x105 ×1024, 0x106 ×1024"), "{report}");

    // The protocols' fixture has a 2-byte Acceleration frame (the DBC declares 6).
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../crates/protocols/tests/fixtures/xsens-can.log");
    let path = dir.join("fixture.toml");
    std::fs::write(
        &path,
        format!(
            "prefix = \"x\"\n[imu]\nsource = \"candump\"\nfile = '{}'\nnodes = [{{ imu = \"a\" }}]\n",
            fixture.display()
        ),
    )
    .unwrap();
    let (mut source, _) = open_source(&PipelineConfig::load(&path).unwrap()).unwrap();
    while source.next_epoch(&mut epoch).unwrap() == kinefuse_imu_acquisition::Next::Epoch {}
    let report = source.summary().unwrap();
    assert!(
        report.contains(
            "1 frames of another length than the DBC (last: CAN id 0x034 (Acceleration): 2 data bytes, the DBC declares 6)"
        ),
        "{report}"
    );
    assert!(
        report.contains("frames with ids not in the DBC (0x7FF ×1)") && report.contains("1 bad log lines"),
        "{report}"
    );
}

/// The error of `open_source` on `[imu]` text `imu`.
fn open_error(dir: &Path, name: &str, imu: &str) -> String {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, format!("prefix = \"x\"\n[imu]\n{imu}")).unwrap();
    let cfg = PipelineConfig::load(&path).unwrap();
    open_source(&cfg).err().expect(name).to_string()
}

#[test]
fn can_config_errors_name_the_problem() {
    let dir = common::scratch("can-config");
    let capture = shipped_capture().canonicalize().unwrap().display().to_string();
    let fifo = dir.join("bus.fifo");
    mkfifo(&fifo);
    let nodes = "nodes = [{ imu = \"a\" }]\n";
    let cases = [
        (
            "timing",
            format!("source = \"candump\"\nfile = \"-\"\ntiming = \"realtime\"\n{nodes}"),
            "is paced by its writer",
        ),
        (
            "fifo-timing",
            format!("source = \"candump\"\nfile = \"bus.fifo\"\ntiming = {{ speed = 2.0 }}\n{nodes}"),
            "remove `timing`",
        ),
        (
            "host-replay",
            format!("source = \"candump\"\nfile = '{capture}'\ntime-base = \"host\"\n{nodes}"),
            "time-base = \"host\" needs a live stream",
        ),
        ("missing", format!("source = \"candump\"\nfile = \"nowhere.log\"\n{nodes}"), "nowhere.log: cannot open"),
        (
            "mapping",
            format!(
                "source = \"candump\"\nfile = '{capture}'\nsignals = {{ gyro = [\"gx\", \"gy\", \"gz\"] }}\n{nodes}"
            ),
            "the DBC does not match the signal mapping: gyro signals gx, gy, gz missing",
        ),
        (
            "bitrate",
            format!("source = \"socketcan\"\ninterface = \"can0\"\nbitrate = 1000000\n{nodes}"),
            "kinefuse does not set the CAN bitrate",
        ),
        (
            "no-interface",
            format!("source = \"socketcan\"\ninterface = \"kfnosuch0\"\n{nodes}"),
            "CAN interface `kfnosuch0` does not exist",
        ),
        (
            "node-interface",
            "source = \"socketcan\"\ninterface = \"can0\"\nnodes = [{ imu = \"a\", interface = \"can1\" }]\n"
                .to_string(),
            "node a has interface = \"can1\", but this source reads can0 only",
        ),
        (
            "no-nodes",
            "source = \"socketcan\"\ninterface = \"can0\"\nnodes = []\n".to_string(),
            "no CAN node configured",
        ),
    ];
    for (name, imu, want) in cases {
        let e = open_error(&dir, name, &imu);
        assert!(e.contains(want), "{name}: {e}");
    }
}
