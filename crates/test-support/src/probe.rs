//! The producer tests' probe (feature `probe`): subscribers of one producer's stream and of `events`,
//! created before the producer starts, that answer the lossless start-up handshake (READY, as the
//! pipeline's consumers send it) and collect everything until the stream's END_OF_STREAM.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use kinefuse_msgs::{SCHEMA_VERSION, StreamEvent, stream_event, topic};
use kinefuse_pipeline::bus::{Bus, Ipc};
use kinefuse_pipeline::config::PipelineConfig;
use kinefuse_pipeline::driver::Options;
use kinefuse_pipeline::producer::ProducerError;
use kinefuse_pipeline::ready::{Announcer, now_ns};

/// Longest a probe waits for END_OF_STREAM.
pub const DEADLINE: Duration = Duration::from_secs(10);

/// A producer service's `run_with` (`kinefuse_imu_acquisition::run_with`, `kinefuse_mocap_ingest::run_with`).
pub type RunWith<S> = fn(&PipelineConfig, &Options, &dyn Fn() -> bool) -> Result<S, ProducerError>;

/// The options of a test's run: 10 s for the subscribers to come, the rest the defaults.
pub fn quick() -> Options {
    Options { subscriber_timeout: Duration::from_secs(10), ..Options::default() }
}

/// The error of a start-up without its subscribers: [`ProducerError::NoSubscribers`] wanting `wanted`,
/// none connected, the message naming the service (`<prefix>/<stream>`) and the count.
#[track_caller]
pub fn assert_no_subscribers(err: &ProducerError, cfg: &PipelineConfig, stream: &str, wanted: usize) {
    assert!(matches!(err, ProducerError::NoSubscribers { wanted: w, connected: 0, .. } if *w == wanted), "{err:?}");
    let msg = err.to_string();
    assert!(msg.contains(&format!("{}/{stream}", cfg.prefix)), "{msg}");
    assert!(msg.contains(&format!("{wanted} subscriber(s)")), "{msg}");
}

/// Moves what a stream's subscriber holds into the vector (a closure owning the subscriber).
pub type Drain<T> = Box<dyn FnMut(&mut Vec<T>)>;

/// What a probe received: the stream's items in arrival order and every event.
#[derive(Debug)]
pub struct Received<T> {
    pub items: Vec<T>,
    pub events: Vec<StreamEvent>,
    stream: &'static str,
}

impl<T> Received<T> {
    /// The END_OF_STREAM events of the probed stream.
    pub fn ends(&self) -> Vec<StreamEvent> {
        self.events
            .iter()
            .filter(|e| e.kind == stream_event::END_OF_STREAM && e.stream.as_str() == self.stream)
            .copied()
            .collect()
    }

    /// Exactly one END_OF_STREAM of the probed stream, counting `n` items.
    #[track_caller]
    pub fn assert_end_of_stream(&self, n: u64) {
        let ends = self.ends();
        assert_eq!(ends.len(), 1, "END_OF_STREAM events: {ends:?}");
        let e = ends[0];
        assert_eq!(e.schema_version, SCHEMA_VERSION);
        assert_eq!(e.count, n, "count");
        assert_eq!(e.last_sequence, n.saturating_sub(1), "last_sequence");
    }
}

/// Subscribers of one stream and of `events`, created before the publisher starts.
pub struct Probe<T> {
    bus: Bus,
    stream: &'static str,
    drain: Drain<T>,
    events: Subscriber<Ipc, StreamEvent, ()>,
    /// READY for the start-up handshake, as the pipeline's consumers send it.
    events_out: Publisher<Ipc, StreamEvent, ()>,
}

impl<T> std::fmt::Debug for Probe<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Probe").field("stream", &self.stream).finish_non_exhaustive()
    }
}

impl<T> Probe<T> {
    /// Opens the bus of `cfg`, subscribes to `events`, then to `stream` by `subscribe` (which returns the
    /// drain of its subscriber), then opens the `events` publisher.
    pub fn new(cfg: &PipelineConfig, stream: &'static str, subscribe: impl FnOnce(&Bus) -> Drain<T>) -> Self {
        let bus = Bus::open("kinefuse-test-probe", &cfg.prefix, cfg.mode, cfg.buffer).unwrap();
        let events = bus.subscriber::<StreamEvent>(topic::EVENTS).unwrap();
        let drain = subscribe(&bus);
        let events_out = bus.publisher::<StreamEvent>(topic::EVENTS).unwrap();
        Self { bus, stream, drain, events, events_out }
    }

    fn drain_events(&self, r: &mut Received<T>) {
        while let Some(e) = self.events.receive().unwrap() {
            r.events.push(*e.payload());
        }
    }

    /// Receives until END_OF_STREAM of the stream (or until `finished()` says the publisher is gone),
    /// calling `progress(items so far)` after each batch; drops the subscribers before returning so that
    /// the publisher stops lingering. Panics after [`DEADLINE`].
    pub fn receive(mut self, mut progress: impl FnMut(usize), mut finished: impl FnMut() -> bool) -> Received<T> {
        let mut r = Received { items: Vec::new(), events: Vec::new(), stream: self.stream };
        let start = Instant::now();
        let mut announcer = Announcer::new(&[self.stream]);
        loop {
            let pass_ns = now_ns();
            (self.drain)(&mut r.items);
            if r.items.is_empty() {
                announcer.announce(&self.bus, &self.events_out, pass_ns);
            }
            progress(r.items.len());
            self.drain_events(&mut r);
            if !r.ends().is_empty() {
                (self.drain)(&mut r.items);
                break;
            }
            if finished() {
                (self.drain)(&mut r.items);
                self.drain_events(&mut r);
                break;
            }
            assert!(start.elapsed() < DEADLINE, "no END_OF_STREAM within {DEADLINE:?} ({} received)", r.items.len());
            // Long enough that, in practice, only the publisher's notifications wake the probe (and make it
            // connect): the lossless start-up must not rely on subscribers polling.
            let _ = self.bus.wait(Duration::from_secs(1)).unwrap();
        }
        r
    }

    /// Runs `run` (the producer, given its stop flag; it creates its bus inside: ports are `!Send`) on a
    /// thread and receives from it; `stop_after`: raises the stop flag once that many items have arrived.
    pub fn receive_from<R: Send + 'static>(
        self,
        stop_after: Option<usize>,
        run: impl FnOnce(Arc<AtomicBool>) -> R + Send + 'static,
    ) -> (Received<T>, R) {
        let stop = Arc::new(AtomicBool::new(false));
        let handle = {
            let stop = Arc::clone(&stop);
            std::thread::spawn(move || run(stop))
        };
        let received = self.receive(
            |n| {
                if stop_after.is_some_and(|m| n >= m) {
                    stop.store(true, Ordering::SeqCst);
                }
            },
            || handle.is_finished(),
        );
        (received, handle.join().unwrap())
    }

    /// [`receive_from`](Self::receive_from) a producer service's `run_with` on `cfg` with `opts`; panics
    /// when the run fails.
    pub fn run<S: Send + 'static>(
        self,
        cfg: &PipelineConfig,
        opts: Options,
        stop_after: Option<usize>,
        run_with: RunWith<S>,
    ) -> (Received<T>, S) {
        let cfg = cfg.clone();
        let (received, result) =
            self.receive_from(stop_after, move |stop| run_with(&cfg, &opts, &|| stop.load(Ordering::SeqCst)));
        (received, result.unwrap_or_else(|e| panic!("the producer failed: {e}")))
    }
}

/// Writes a lossless config with one producer, `[section]`, replaying `file`
/// ([`crate::pipeline::replay_config`]) to `<dir>/pipeline.toml`, and loads it.
pub fn replay_pipeline(
    dir: &std::path::Path,
    prefix: &str,
    section: &str,
    file: &std::path::Path,
    timing: &str,
    wait_for: usize,
) -> (std::path::PathBuf, PipelineConfig) {
    load_config(dir, &crate::pipeline::replay_config(prefix, section, file, timing, wait_for))
}

/// Writes the pipeline config `text` to `<dir>/pipeline.toml` and loads it.
pub fn load_config(dir: &std::path::Path, text: &str) -> (std::path::PathBuf, PipelineConfig) {
    let path = dir.join("pipeline.toml");
    std::fs::write(&path, text).unwrap();
    let cfg = PipelineConfig::load(&path).unwrap();
    (path, cfg)
}

/// What [`synthetic_replay`] returns: the scratch folder (keep it alive), the config's path, the config and
/// the data as read back.
pub type Synthetic<T> = (crate::TempDir, std::path::PathBuf, PipelineConfig, T);

/// A synthetic replay in `dir`: `write` writes the file `name` there, `[section]` of a lossless config
/// ([`replay_pipeline`], prefix `prefix`) replays it at `timing` for one subscriber, and `read` reads it
/// back.
pub fn synthetic_replay<T>(
    dir: crate::TempDir,
    (prefix, section, name, timing): (&str, &str, &str, &str),
    write: impl FnOnce(&std::path::Path),
    read: impl FnOnce(&std::path::Path) -> T,
) -> Synthetic<T> {
    let file = dir.join(name);
    write(&file);
    let (path, cfg) = replay_pipeline(&dir, prefix, section, &file, timing, 1);
    let data = read(&file);
    (dir, path, cfg, data)
}
