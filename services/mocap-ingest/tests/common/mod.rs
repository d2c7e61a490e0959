//! Helpers of the mocap-ingest tests: unique prefixes and scratch folders, pipeline configs, and a probe
//! of `mocap` that subscribes (before the publisher starts) and collects every frame until END_OF_STREAM
//! (the generic parts are kinefuse-test-support's).
#![allow(clippy::unwrap_used, dead_code, unused_imports)]

use std::path::{Path, PathBuf};
use std::time::Duration;

use kinefuse_io::{MarkerTrial, read_trc};
use kinefuse_msgs::{Marker, MarkerFrameHeader, SCHEMA_VERSION, topic};
use kinefuse_pipeline::config::PipelineConfig;
use kinefuse_test_support::TempDir;
pub use kinefuse_test_support::bits::same3;
pub use kinefuse_test_support::probe::{DEADLINE, assert_no_subscribers, load_config, quick};
pub use kinefuse_test_support::temp::cut_in_line;
pub use kinefuse_test_support::wait::assert_failed;
pub use kinefuse_test_support::wait::wait_for_exit as wait_for_exit_within;
use kinefuse_test_support::{pipeline, probe};

/// What a probe received (`items`: the frames, header and markers).
pub type Received = probe::Received<(MarkerFrameHeader, Vec<Marker>)>;
/// Subscribers of `mocap` and `events`: [`probe::Probe`].
pub type Probe = probe::Probe<(MarkerFrameHeader, Vec<Marker>)>;

/// A probe of `mocap`, created before the publisher starts.
pub fn subscribe(cfg: &PipelineConfig) -> Probe {
    Probe::new(cfg, topic::MOCAP, |bus| {
        let frames = bus.slice_subscriber::<Marker, MarkerFrameHeader>(topic::MOCAP).unwrap();
        Box::new(move |out| {
            while let Some(s) = frames.receive().unwrap() {
                out.push((*s.user_header(), s.payload().to_vec()));
            }
        })
    })
}

/// A bundled file of the TCMA pendulum trial 1.
pub fn bundled(name: &str) -> PathBuf {
    kinefuse_test_support::data_dir().join("tcma/trials/pendulum_T1").join(name)
}

/// A fresh scratch folder for `test` (kept if the test panics).
pub fn scratch(test: &str) -> TempDir {
    TempDir::new(&format!("mocap-ingest-{test}"))
}

/// A pipeline prefix unique to this process and test.
pub fn prefix(test: &str) -> String {
    kinefuse_test_support::prefix(&format!("mocap-ingest-{test}"))
}

/// The text of a lossless pipeline config replaying `file` (`timing` is a TOML value).
pub fn config_text(test: &str, file: &Path, timing: &str, wait_for: usize) -> String {
    pipeline::replay_config(&prefix(test), "mocap", file, timing, wait_for)
}

/// Writes the config to `<dir>/pipeline.toml` and loads it.
pub fn config(dir: &Path, test: &str, file: &Path, timing: &str, wait_for: usize) -> (PathBuf, PipelineConfig) {
    probe::replay_pipeline(dir, &prefix(test), "mocap", file, timing, wait_for)
}

/// Writes a TRC (mm) with markers `A` and `B`, `frames` frames at `rate_hz`; `B` is occluded in frame
/// index `occluded`.
pub fn write_trc(path: &Path, frames: usize, rate_hz: f64, occluded: Option<usize>) {
    let mut s = format!(
        "PathFileType\t4\t(X/Y/Z)\tsynthetic.trc\n\
         DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n\
         {rate_hz}\t{rate_hz}\t{frames}\t2\tmm\t{rate_hz}\t1\t{frames}\n\
         Frame#\tTime\tA\t\t\tB\t\t\n\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n\n"
    );
    for i in 0..frames {
        let t = i as f64 / rate_hz;
        let v = |c: usize| format!("{:.3}", ((i * 7 + c) as f64 * 0.31).sin() * 1000.0);
        if occluded == Some(i) {
            s.push_str(&format!("{}\t{t}\t{}\t{}\t{}\t\t\t\n", i + 1, v(0), v(1), v(2)));
        } else {
            s.push_str(&format!("{}\t{t}\t{}\t{}\t{}\t{}\t{}\t{}\n", i + 1, v(0), v(1), v(2), v(3), v(4), v(5)));
        }
    }
    std::fs::write(path, s).unwrap();
}

/// The service's binary on the pipeline config `path`, its stderr piped.
pub fn binary(path: &Path) -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_kinefuse-mocap-ingest"));
    c.arg("--pipeline").arg(path).stderr(std::process::Stdio::piped());
    c
}

/// Runs the service's library on `cfg` on a thread (200 ms of linger, never stopped) and receives what it
/// publishes.
pub fn run_lingering(cfg: &PipelineConfig) -> (Received, kinefuse_mocap_ingest::RunStats) {
    let lingering = kinefuse_mocap_ingest::Options { linger: Duration::from_millis(200), ..Default::default() };
    subscribe(cfg).run(cfg, lingering, None, kinefuse_mocap_ingest::run_with)
}

/// A synthetic trial for `test`: a scratch folder with `markers.trc` ([`write_trc`]: `frames` frames at
/// 100 Hz, `B` occluded in frame index `occluded`), its replay config (`timing`, one subscriber) and the
/// trial as kinefuse-io reads it.
pub fn synthetic(test: &str, frames: usize, occluded: Option<usize>, timing: &str) -> probe::Synthetic<MarkerTrial> {
    let prefix = prefix(test);
    let write = |f: &Path| write_trc(f, frames, 100.0, occluded);
    probe::synthetic_replay(scratch(test), (&prefix, "mocap", "markers.trc", timing), write, |f| read_trc(f).unwrap())
}

/// The first `n` frames of a trial.
pub fn first_frames(trial: &MarkerTrial, n: usize) -> MarkerTrial {
    let mut t = trial.clone();
    t.frame.truncate(n);
    t.time_s.truncate(n);
    t.positions_m.truncate(n);
    t
}

/// Every frame is the trial's, in order, with consecutive sequence numbers.
pub fn assert_matches_trial(frames: &[(MarkerFrameHeader, Vec<Marker>)], trial: &MarkerTrial) {
    assert_eq!(frames.len(), trial.n_frames(), "frames");
    let k = trial.marker_names.len();
    let mut last_host = 0;
    for (i, (h, markers)) in frames.iter().enumerate() {
        assert_eq!(h.schema_version, SCHEMA_VERSION);
        assert_eq!(h.sequence, i as u64, "sequence of frame {i}");
        assert_eq!(h.frame_number, trial.frame[i], "frame number of frame {i}");
        assert_eq!(h.time_s.to_bits(), trial.time_s[i].to_bits(), "time of frame {i}");
        assert_eq!(h.n_markers as usize, k, "n_markers of frame {i}");
        assert!(h.host_receive_ns > 0 && h.host_receive_ns >= last_host, "host clock of frame {i}");
        last_host = h.host_receive_ns;
        assert_eq!(markers.len(), k, "slice length of frame {i}");
        for (m, (marker, name)) in markers.iter().zip(&trial.marker_names).enumerate() {
            let p = trial.positions_m[i].get(m).copied().unwrap_or([f64::NAN; 3]);
            assert_eq!(marker.name.as_str(), name, "name of marker {m}");
            assert!(same3(marker.position_m, p), "{name} in frame {i}: {:?} vs {p:?}", marker.position_m);
            let seen = p.iter().all(|c| !c.is_nan());
            assert_eq!(marker.valid, u32::from(seen), "valid of {name} in frame {i}");
            assert_eq!(marker.reserved, 0);
        }
    }
}

/// Exactly one END_OF_STREAM of `mocap`, counting `n` frames.
#[track_caller]
pub fn assert_end_of_stream(r: &Received, n: u64) {
    r.assert_end_of_stream(n);
}
