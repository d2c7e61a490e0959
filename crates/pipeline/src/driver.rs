//! The pieces of the producer runtime ([`crate::producer::runtime`], the publish loop of imu-acquisition
//! and mocap-ingest): stop requests, sleeping in slices, lossless start-up (waiting for subscribers, the
//! READY handshake), pacing and resumption after a restart, lingering after the end of stream.

use std::path::Path;
use std::time::{Duration, Instant};

use crate::bus::Bus;
use crate::config::Timing;
use crate::pace::Pacer;

/// Run-time knobs that are not part of the pipeline config.
#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    /// Longest wait for `wait-for-subscribers` subscribers before giving up with
    /// [`crate::producer::ProducerError::NoSubscribers`] (default 30 s).
    pub subscriber_timeout: Duration,
    /// Longest time the ports stay open after `END_OF_STREAM` while subscribers are still connected
    /// (default 2 s).
    pub linger: Duration,
    /// Lossless start-up: once the subscribers are there, how long to leave them to connect to the new
    /// publisher before the first sample (default 200 ms). A subscriber created before the publisher
    /// connects to it only in its next `receive()`; until then iceoryx2 discards, instead of blocking on,
    /// samples that find its buffer full. The service notifies `<prefix>/notify` first, so consumers
    /// that wait on it connect at once.
    pub connect_grace: Duration,
    /// Lossless start-up: how long to wait, once the subscribers are there, for each of them to announce
    /// itself ([`crate::ready`], the READY handshake) before falling back to [`Options::connect_grace`] with
    /// a warning (a consumer that does not announce, e.g. a foreign one; default 2 s).
    pub ready_timeout: Duration,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            subscriber_timeout: Duration::from_secs(30),
            linger: Duration::from_secs(2),
            connect_grace: Duration::from_millis(200),
            ready_timeout: Duration::from_secs(2),
        }
    }
}

/// How to publish a source (or frame source).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plan {
    /// Pacing (replays only; live sources publish as soon as they read).
    pub timing: Timing,
    /// Subscribers to wait for before the first sample.
    pub wait_for_subscribers: usize,
}

type Error = crate::producer::ProducerError;

/// Longest single sleep, so the caller's stop flag is seen promptly.
const SLICE: Duration = Duration::from_millis(50);
/// Poll interval while waiting for subscribers to come or go.
const POLL: Duration = Duration::from_millis(5);
/// How often (at most) the process' termination state is asked between samples.
const SIGNAL_CHECK: Duration = Duration::from_millis(2);
/// Recording spans beyond this (s, after the speed factor) are not paced (they would overflow `Duration`).
const MAX_SPAN_S: f64 = 1e12;

/// Stop requests: the caller's flag and SIGINT/SIGTERM (iceoryx2 reports those through `node.wait`).
pub struct Control<'a> {
    bus: &'a Bus,
    stop: &'a dyn Fn() -> bool,
    last_signal_check: Option<Instant>,
}

impl std::fmt::Debug for Control<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Control").field("bus", self.bus).finish_non_exhaustive()
    }
}

impl<'a> Control<'a> {
    pub fn new(bus: &'a Bus, stop: &'a dyn Fn() -> bool) -> Self {
        // The first `node.wait` installs iceoryx2's SIGINT/SIGTERM handling: from now on Ctrl-C is a stop
        // request instead of killing the process with its node left behind.
        let _ = bus.node().wait(Duration::ZERO);
        Self { bus, stop, last_signal_check: None }
    }

    fn signalled(&self) -> bool {
        self.bus.node().wait(Duration::ZERO).is_err()
    }

    /// True when a stop was requested. Cheap enough to call between samples: the flag every time, the
    /// signal state at most every `SIGNAL_CHECK` (2 ms).
    pub fn stop_requested(&mut self) -> bool {
        if (self.stop)() {
            return true;
        }
        let now = Instant::now();
        if self.last_signal_check.is_some_and(|t| now.duration_since(t) < SIGNAL_CHECK) {
            return false;
        }
        self.last_signal_check = Some(now);
        self.signalled()
    }

    /// Sleeps `d` (in slices, never spinning); false when a stop was requested meanwhile.
    pub fn sleep(&mut self, d: Duration) -> bool {
        let end = Instant::now() + d;
        loop {
            if (self.stop)() {
                return false;
            }
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return true;
            }
            if self.bus.node().wait(left.min(SLICE)).is_err() {
                return false;
            }
        }
    }

    /// Lossless start-up: waits until `count()` ≥ `wanted`. `Ok(true)` when they are there, `Ok(false)` on
    /// a stop request, an error after `timeout`.
    pub fn wait_for_subscribers(
        &mut self,
        service: &str,
        wanted: usize,
        timeout: Duration,
        count: &dyn Fn() -> usize,
    ) -> Result<bool, Error> {
        let start = Instant::now();
        loop {
            let connected = count();
            if connected >= wanted {
                return Ok(true);
            }
            if (self.stop)() || self.signalled() {
                return Ok(false);
            }
            let waited = start.elapsed();
            if waited >= timeout {
                return Err(Error::NoSubscribers { service: service.to_string(), wanted, connected, waited });
            }
            if !self.sleep(POLL.min(timeout - waited)) {
                return Ok(false);
            }
        }
    }

    /// Lossless start-up once the subscribers are there: the READY handshake ([`crate::ready`]) for each
    /// `(stream, consumers)`, counting announcements made after `publisher_created_ns`. A stream whose
    /// consumers do not all announce within [`Options::ready_timeout`] starts after
    /// [`Options::connect_grace`] instead, with a warning. A restarted producer
    /// (`KINEFUSE_RESTART_COUNT` > 0: its consumers run and drain already, and announced only at their start)
    /// waits the grace period. `Ok(false)` on a stop request.
    pub fn handshake(
        &mut self,
        streams: &[(&str, usize)],
        publisher_created_ns: i64,
        opts: &Options,
    ) -> Result<bool, Error> {
        if streams.iter().all(|(_, n)| *n == 0) {
            return Ok(true);
        }
        // A restarted producer joins consumers that are already running: they announced their streams once,
        // at the start, and drain continuously now, so the notification below connects them at once.
        if restart_count() > 0 {
            self.bus.notify();
            return Ok(self.sleep(opts.connect_grace));
        }
        let bus = self.bus;
        let events = bus.subscriber::<kinefuse_msgs::StreamEvent>(kinefuse_msgs::topic::EVENTS)?;
        for &(stream, wanted) in streams.iter().filter(|(_, n)| *n > 0) {
            let mut stop = || self.stop_requested();
            match crate::ready::wait_ready(
                bus,
                &events,
                stream,
                wanted,
                publisher_created_ns,
                opts.ready_timeout,
                &mut stop,
            ) {
                crate::ready::Ready::All => {}
                crate::ready::Ready::Stopped => return Ok(false),
                crate::ready::Ready::Partial(seen) => {
                    tracing::warn!(
                        "{} of {wanted} consumer(s) of `{stream}` announced READY within {:.1} s (a \
                         consumer that does not announce itself?); starting after the {:.0} ms grace period",
                        seen.len(),
                        opts.ready_timeout.as_secs_f64(),
                        opts.connect_grace.as_secs_f64() * 1e3
                    );
                    if !self.sleep(opts.connect_grace) {
                        return Ok(false);
                    }
                }
            }
        }
        Ok(true)
    }

    /// After the end of stream: keeps the publishers (and so the samples not yet taken by a subscriber
    /// that has not connected to them yet) alive until `count()` is 0, at most `max`, or a stop request.
    pub fn linger(&mut self, max: Duration, count: &dyn Fn() -> usize) {
        let start = Instant::now();
        while count() > 0 {
            let waited = start.elapsed();
            if waited >= max || !self.sleep(POLL.min(max - waited)) {
                return;
            }
        }
    }
}

/// Environment variable `kinefuse run` sets for each paced producer: a file that holds the pacing origin
/// of the service (`<CLOCK_MONOTONIC ns> <recording time s>`). The first run writes it at its first
/// paced sample; a restarted run reads it and resumes the recording where the wall clock says it should
/// be instead of starting over ([`Pace::overdue`] tells which samples to skip).
pub const RESUME_FILE_ENV: &str = "KINEFUSE_RESUME_FILE";

/// Environment variable `kinefuse run` sets to a service's restart count (absent or 0: the first run).
pub const RESTART_COUNT_ENV: &str = "KINEFUSE_RESTART_COUNT";

/// This process's restart count ([`RESTART_COUNT_ENV`]; 0 when absent or unreadable).
#[must_use]
pub fn restart_count() -> u32 {
    std::env::var(RESTART_COUNT_ENV).ok().and_then(|v| v.parse().ok()).unwrap_or(0)
}

/// The pacing of a replay: [`Pacer`] plus guards for times it cannot represent, and resumption after a
/// restart (see [`RESUME_FILE_ENV`]).
#[derive(Debug)]
pub struct Pace {
    pacer: Pacer,
    factor: Option<f64>,
    t0: Option<f64>,
    resume_file: Option<std::path::PathBuf>,
    resumed: bool,
}

impl Pace {
    /// Pacing for `timing`; resumes the origin of [`RESUME_FILE_ENV`] when it names an existing file.
    pub fn new(timing: Timing) -> Self {
        let file = std::env::var_os(RESUME_FILE_ENV).map(std::path::PathBuf::from);
        Self::with_resume_file(timing, file)
    }

    /// Pacing for `timing` with an explicit resume file (`None`: never resumes).
    pub fn with_resume_file(timing: Timing, resume_file: Option<std::path::PathBuf>) -> Self {
        let factor = match timing {
            Timing::AsFastAsPossible => None,
            Timing::Realtime => Some(1.0),
            Timing::Speed(f) => Some(f),
        };
        let mut pace = Self { pacer: Pacer::new(timing), factor, t0: None, resume_file: None, resumed: false };
        if factor.is_none() {
            return pace;
        }
        let origin = resume_file.as_deref().and_then(|f| std::fs::read_to_string(f).ok()).and_then(|text| {
            let mut it = text.split_whitespace();
            let ns: i64 = it.next()?.parse().ok()?;
            let t0: f64 = it.next()?.parse().ok()?;
            t0.is_finite().then_some((ns, t0))
        });
        if let Some((ns, t0)) = origin {
            let ago = Duration::from_nanos(kinefuse_msgs::monotonic_ns().saturating_sub(ns).max(0) as u64);
            if let Some(start) = Instant::now().checked_sub(ago) {
                pace.pacer = Pacer::with_origin(timing, start, t0);
                pace.t0 = Some(t0);
                pace.resumed = true;
            }
        }
        pace.resume_file = resume_file;
        pace
    }

    /// True when this run resumed the clock of an earlier run of the service.
    #[must_use]
    pub fn resumed(&self) -> bool {
        self.resumed
    }

    /// A resumed run: true when the sample stamped `t_s` was due before the restart (more than 10 ms
    /// ago); the caller skips it. Always false for a fresh run.
    pub fn overdue(&mut self, t_s: f64) -> bool {
        if !self.resumed || !t_s.is_finite() {
            return false;
        }
        let Some(factor) = self.factor else { return false };
        let Some((start, t0)) = self.pacer.origin() else { return false };
        let span = (t_s - t0) / factor;
        if !(span.abs() < MAX_SPAN_S) {
            return false;
        }
        let due = if span >= 0.0 { start + Duration::from_secs_f64(span) } else { start };
        due + Duration::from_millis(10) < Instant::now()
    }

    /// How long to sleep before publishing the epoch stamped `t_s`. Non-finite times, and times so far
    /// from the first that the wait would overflow, are published without waiting.
    pub fn delay(&mut self, t_s: f64) -> Duration {
        let Some(factor) = self.factor else { return Duration::ZERO };
        if !t_s.is_finite() {
            return Duration::ZERO;
        }
        let first = self.t0.is_none();
        let t0 = *self.t0.get_or_insert(t_s);
        let span = (t_s - t0) / factor;
        if !(span.abs() < MAX_SPAN_S) {
            return Duration::ZERO;
        }
        let d = self.pacer.delay(t_s);
        if first && let (Some(f), Some((start, t0))) = (&self.resume_file, self.pacer.origin()) {
            // Remember the origin for a restarted run (best effort: without it a restart starts over).
            let ns = kinefuse_msgs::monotonic_ns() - start.elapsed().as_nanos() as i64;
            let _ = std::fs::write(f, format!("{ns} {t0:?}\n"));
        }
        d
    }
}

/// Rejects timings the pacer cannot follow (`speed` must be a positive, finite factor).
pub fn check_timing(timing: Timing, config: &Path, section: &str) -> Result<(), Error> {
    match timing {
        Timing::Speed(f) if !(f.is_finite() && f > 0.0 && f < 1e9) => Err(Error::Config {
            path: config.to_path_buf(),
            message: format!("[{section}] timing: speed must be a positive factor, found {f}"),
        }),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pace_guards_non_finite_and_huge_times() {
        let mut p = Pace::new(Timing::Realtime);
        assert_eq!(p.delay(f64::NAN), Duration::ZERO);
        assert_eq!(p.delay(0.0), Duration::ZERO);
        assert_eq!(p.delay(f64::INFINITY), Duration::ZERO);
        assert_eq!(p.delay(1e300), Duration::ZERO);
        assert!(p.delay(10.0) > Duration::from_secs(9));
        let mut fast = Pace::new(Timing::AsFastAsPossible);
        assert_eq!(fast.delay(0.0), Duration::ZERO);
        assert_eq!(fast.delay(100.0), Duration::ZERO);
    }

    #[test]
    fn a_restarted_pace_resumes_the_clock_of_the_first_run() {
        let f = std::env::temp_dir().join(format!("kinefuse-pace-{}.origin", std::process::id()));
        let _ = std::fs::remove_file(&f);
        let mut first = Pace::with_resume_file(Timing::Speed(10.0), Some(f.clone()));
        assert!(!first.resumed());
        assert_eq!(first.delay(5.0), Duration::ZERO);
        assert!(f.exists());
        std::thread::sleep(Duration::from_millis(120));
        let mut again = Pace::with_resume_file(Timing::Speed(10.0), Some(f.clone()));
        assert!(again.resumed());
        // 120 ms at 10x = 1.2 s of recording have passed since t = 5.0.
        assert!(again.overdue(5.5));
        assert!(!again.overdue(7.0));
        let d = again.delay(7.0);
        assert!(d > Duration::from_millis(10) && d < Duration::from_millis(100), "{d:?}");
        // As fast as possible never resumes.
        let mut afap = Pace::with_resume_file(Timing::AsFastAsPossible, Some(f.clone()));
        assert!(!afap.resumed() && !afap.overdue(0.0));
        let _ = std::fs::remove_file(&f);
    }

    #[test]
    fn speed_must_be_positive() {
        let p = Path::new("p.toml");
        assert!(check_timing(Timing::Speed(2.0), p, "imu").is_ok());
        assert!(check_timing(Timing::Realtime, p, "imu").is_ok());
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = check_timing(Timing::Speed(bad), p, "imu").err().map(|e| e.to_string()).unwrap_or_default();
            assert!(e.starts_with("p.toml: [imu] timing: speed"), "{e}");
        }
    }
}
