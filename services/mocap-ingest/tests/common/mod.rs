//! Helpers of the mocap-ingest tests: unique prefixes and scratch folders, pipeline configs, and a probe
//! that subscribes (before the publisher starts) and collects every frame until END_OF_STREAM.
#![allow(clippy::unwrap_used, dead_code)]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use kinefuse_io::MarkerTrial;
use kinefuse_msgs::{Marker, MarkerFrameHeader, SCHEMA_VERSION, StreamEvent, stream_event, topic};
use kinefuse_pipeline::bus::{Bus, Ipc};
use kinefuse_pipeline::config::PipelineConfig;
use kinefuse_pipeline::ready::{Announcer, now_ns};

/// Longest a test waits for END_OF_STREAM.
pub const DEADLINE: Duration = Duration::from_secs(10);

/// A bundled file of the TCMA pendulum trial 1.
pub fn bundled(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/tcma/trials/pendulum_T1").join(name)
}

/// A scratch folder, removed when dropped.
pub struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A fresh scratch folder for `test`.
pub fn scratch(test: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("kinefuse-mocap-ingest-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

/// A pipeline prefix unique to this process and test.
pub fn prefix(test: &str) -> String {
    format!("kinefuse-test/mocap-ingest-{}-{test}", std::process::id())
}

/// The text of a lossless pipeline config replaying `file` (`timing` is a TOML value).
pub fn config_text(test: &str, file: &Path, timing: &str, wait_for: usize) -> String {
    format!(
        "prefix = \"{}\"\nmode = \"lossless\"\n\n[mocap]\nsource = \"replay\"\nfile = '{}'\ntiming = {timing}\n\
         wait-for-subscribers = {wait_for}\n",
        prefix(test),
        file.display()
    )
}

/// Writes the config to `<dir>/pipeline.toml` and loads it.
pub fn config(dir: &Path, test: &str, file: &Path, timing: &str, wait_for: usize) -> (PathBuf, PipelineConfig) {
    let path = dir.join("pipeline.toml");
    std::fs::write(&path, config_text(test, file, timing, wait_for)).unwrap();
    (path.clone(), PipelineConfig::load(&path).unwrap())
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

/// What a probe received.
#[derive(Debug, Default)]
pub struct Received {
    pub frames: Vec<(MarkerFrameHeader, Vec<Marker>)>,
    pub events: Vec<StreamEvent>,
}

impl Received {
    /// The END_OF_STREAM events of the `mocap` stream.
    pub fn ends(&self) -> Vec<StreamEvent> {
        self.events
            .iter()
            .filter(|e| e.kind == stream_event::END_OF_STREAM && e.stream.as_str() == topic::MOCAP)
            .copied()
            .collect()
    }
}

/// Subscribers of `mocap` and `events`, created before the publisher starts.
pub struct Probe {
    bus: Bus,
    frames: Subscriber<Ipc, [Marker], MarkerFrameHeader>,
    events: Subscriber<Ipc, StreamEvent, ()>,
    /// READY for the start-up handshake, as the pipeline's consumers send it.
    events_out: Publisher<Ipc, StreamEvent, ()>,
}

impl Probe {
    pub fn new(cfg: &PipelineConfig) -> Self {
        let bus = Bus::open("kinefuse-test-probe", &cfg.prefix, cfg.mode, cfg.buffer).unwrap();
        let events = bus.subscriber::<StreamEvent>(topic::EVENTS).unwrap();
        let frames = bus.slice_subscriber::<Marker, MarkerFrameHeader>(topic::MOCAP).unwrap();
        let events_out = bus.publisher::<StreamEvent>(topic::EVENTS).unwrap();
        Self { bus, frames, events, events_out }
    }

    fn drain(&self, r: &mut Received) {
        while let Some(s) = self.frames.receive().unwrap() {
            r.frames.push((*s.user_header(), s.payload().to_vec()));
        }
    }

    fn drain_events(&self, r: &mut Received) {
        while let Some(e) = self.events.receive().unwrap() {
            r.events.push(*e.payload());
        }
    }

    /// Receives until END_OF_STREAM of `mocap` (or until `finished()`), calling `progress(frames so far)`
    /// after each batch; drops the subscribers before returning so that the publisher stops lingering.
    pub fn receive(self, mut progress: impl FnMut(usize), mut finished: impl FnMut() -> bool) -> Received {
        let mut r = Received::default();
        let start = Instant::now();
        let mut announcer = Announcer::new(&[topic::MOCAP]);
        loop {
            let pass_ns = now_ns();
            self.drain(&mut r);
            if r.frames.is_empty() {
                announcer.announce(&self.bus, &self.events_out, pass_ns);
            }
            progress(r.frames.len());
            self.drain_events(&mut r);
            if !r.ends().is_empty() {
                self.drain(&mut r);
                break;
            }
            if finished() {
                self.drain(&mut r);
                self.drain_events(&mut r);
                break;
            }
            assert!(start.elapsed() < DEADLINE, "no END_OF_STREAM within {DEADLINE:?} ({} frames)", r.frames.len());
            // Only the publisher's notifications wake the probe in practice (no reliance on polling).
            let _ = self.bus.wait(Duration::from_secs(1)).unwrap();
        }
        r
    }
}

/// Equal bit for bit (NaN included).
pub fn same3(a: [f64; 3], b: [f64; 3]) -> bool {
    a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits())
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
pub fn assert_end_of_stream(r: &Received, n: u64) {
    let ends = r.ends();
    assert_eq!(ends.len(), 1, "END_OF_STREAM events: {ends:?}");
    assert_eq!(ends[0].schema_version, SCHEMA_VERSION);
    assert_eq!((ends[0].count, ends[0].last_sequence), (n, n.saturating_sub(1)), "count, last_sequence");
}
