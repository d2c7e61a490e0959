//! Replay pacing: when to publish a sample stamped `t_s` of a recording.

use std::time::{Duration, Instant};

use crate::config::Timing;

/// Maps recording time to wall-clock deadlines.
#[derive(Debug)]
pub struct Pacer {
    timing: Timing,
    origin: Option<(Instant, f64)>,
}

impl Pacer {
    /// A pacer for `timing`.
    #[must_use]
    pub fn new(timing: Timing) -> Self {
        Self { timing, origin: None }
    }

    /// A pacer whose recording time `t0_s` is due at `start` (a restarted replay resuming the clock of the
    /// run it replaces).
    #[must_use]
    pub fn with_origin(timing: Timing, start: Instant, t0_s: f64) -> Self {
        Self { timing, origin: Some((start, t0_s)) }
    }

    /// The origin (wall-clock instant of the first paced sample, its recording time), once set.
    #[must_use]
    pub fn origin(&self) -> Option<(Instant, f64)> {
        self.origin
    }

    /// How long to sleep before publishing the sample at `t_s` (zero when it is due or pacing is off).
    pub fn delay(&mut self, t_s: f64) -> Duration {
        let factor = match self.timing {
            Timing::AsFastAsPossible => return Duration::ZERO,
            Timing::Realtime => 1.0,
            Timing::Speed(f) if f > 0.0 => f,
            Timing::Speed(_) => return Duration::ZERO,
        };
        let (start, t0) = *self.origin.get_or_insert((Instant::now(), t_s));
        let due = start + Duration::from_secs_f64(((t_s - t0) / factor).max(0.0));
        due.saturating_duration_since(Instant::now())
    }
}
