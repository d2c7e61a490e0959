//! The IMU rows held back while the static window of `[initial.static]` is being decided.

use kinefuse_epochs::Window;
use kinefuse_io::{ImuChannels, ImuRecording};

/// A row being received: (row id, time, per configured IMU: (gyro, accel) once it arrived).
type PendingRow = (u64, f64, Vec<Option<([f64; 3], [f64; 3])>>);

/// The IMU rows the live estimator buffers until the static window of `[initial.static]` is decided: an
/// [`ImuRecording`] with the configured IMUs (in config order) and the rows inside the filter window.
/// Rows are grouped by their row id like [`kinefuse_epochs::Assembler::push_imu`] does (a missing reading is NaN); samples
/// with a non-finite time, of an older row or not later than the last row are ignored.
#[derive(Debug)]
pub struct StaticBuffer {
    rec: ImuRecording,
    window: Window,
    current: Option<PendingRow>,
    last_row: Option<(u64, f64)>,
    /// A row after the filter window's end arrived: no later sample can matter.
    past_end: bool,
    gyro_threshold_radps: f64,
    /// Rows at the last decision check.
    checked_rows: usize,
    /// The newest row broke the gyro threshold (a likely end of the window: check now).
    moving: bool,
}

impl StaticBuffer {
    /// A buffer for `built`'s IMUs, or `None` when `built` has no `[initial.static]` (or takes q0 from the
    /// truth).
    #[must_use]
    pub fn new(built: &kinefuse_config::Built, window: Window) -> Option<Self> {
        let (rule, _) = built.initial.static_window.as_ref()?;
        if built.initial.q_from_truth {
            return None;
        }
        let imus =
            built.imus.iter().map(|(n, _, _)| ImuChannels { name: n.clone(), ..ImuChannels::default() }).collect();
        Some(Self {
            rec: ImuRecording { time_s: Vec::new(), imus },
            window,
            current: None,
            last_row: None,
            past_end: false,
            gyro_threshold_radps: rule.gyro_threshold_radps,
            checked_rows: 0,
            moving: false,
        })
    }

    /// One IMU reading (as given to [`kinefuse_epochs::Assembler::push_imu`]).
    pub fn push(&mut self, row: u64, t_s: f64, sensor: &str, gyro: [f64; 3], accel: [f64; 3]) {
        let Some(i) = self.rec.imus.iter().position(|c| c.name == sensor) else { return };
        if !t_s.is_finite() || self.last_row.is_some_and(|(r, _)| row <= r) {
            return;
        }
        if !matches!(self.current, Some((r, _, _)) if r == row) {
            if self.current.as_ref().is_some_and(|(_, t, _)| t_s <= *t) {
                return;
            }
            self.close_row();
        }
        let n = self.rec.imus.len();
        let cur = self.current.get_or_insert_with(|| (row, t_s, vec![None; n]));
        cur.2[i] = Some((gyro, accel));
        if cur.2.iter().all(Option::is_some) {
            self.close_row();
        }
    }

    /// The IMU stream ended (closes the row being received).
    pub fn end(&mut self) {
        self.close_row();
    }

    fn close_row(&mut self) {
        let Some((row, t, vals)) = self.current.take() else { return };
        if self.last_row.is_some_and(|(_, l)| t <= l) {
            return;
        }
        self.last_row = Some((row, t));
        if self.window.end_s.is_some_and(|e| t > e) {
            self.past_end = true;
        }
        if !self.window.contains(t) {
            return;
        }
        self.rec.time_s.push(t);
        let mut moving = false;
        for (c, v) in self.rec.imus.iter_mut().zip(vals) {
            let (g, a) = v.unwrap_or(([f64::NAN; 3], [f64::NAN; 3]));
            let w = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
            moving |= !(w < self.gyro_threshold_radps);
            c.gyro_radps.push(g);
            c.accel_mps2.push(a);
        }
        self.moving = moving;
    }

    /// The rows buffered (inside the filter window).
    #[must_use]
    pub fn recording(&self) -> &ImuRecording {
        &self.rec
    }

    /// Whether no later sample can matter any more (the stream passed the filter window's end).
    #[must_use]
    pub fn past_end(&self) -> bool {
        self.past_end
    }

    /// Whether a decision check is due: the newest row broke the gyro threshold, or the buffer grew by a
    /// sixteenth since the last check (the detector re-scans the buffer, so this keeps the total cost linear).
    pub(crate) fn check_due(&mut self) -> bool {
        let rows = self.rec.time_s.len();
        let due = rows > self.checked_rows && (self.moving || rows - self.checked_rows >= (rows / 16).max(1));
        if due {
            self.checked_rows = rows;
        }
        due
    }

    /// Time span buffered, s.
    pub(crate) fn span_s(&self) -> f64 {
        match (self.rec.time_s.first(), self.rec.time_s.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }
}
