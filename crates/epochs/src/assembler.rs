//! Online epoch assembly for the live estimator: samples arrive one by one (IMU rows, marker frames,
//! joint rows), and epochs are released as soon as no later sample can change them. The association is
//! [`crate::associate`] itself, run on the buffered samples, so a lossless live run produces
//! exactly the epochs — and therefore exactly the estimates — of `kinefuse estimate` on the same files.
//!
//! An epoch at time `t` is final when (a) every IMU epoch up to `t + 2w` is complete and known (`w` =
//! association window; the next IMU epoch after that, or the end of the IMU stream, has been seen), so every
//! sample within `w` of `t` has its nearest IMU epoch decided, and (b) every other stream that has not ended
//! has delivered a sample later than `t + w`, so every candidate is known. The price is a latency of about
//! one IMU period plus `w`.

use std::collections::HashMap;

use kinefuse_config::Built;
use kinefuse_estimator::Observation;

use crate::{Epoch, EpochStats, Fate, Sample, Window, associate};

/// Faults of the input streams the assembler detected (counted since creation). None of them stops the
/// assembly: the offending sample is dropped (or, for non-finite values, passed on as missing data, which
/// the filter leaves out of the update).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StreamFaults {
    /// Samples with a NaN/±∞ time stamp (dropped).
    pub non_finite_time: u64,
    /// Samples of a row / time already seen (dropped).
    pub duplicate: u64,
    /// Samples older than the last one of their stream (dropped).
    pub out_of_order: u64,
    /// Samples that arrived after the epochs they belong to were released (dropped).
    pub late: u64,
    /// Samples with NaN/±∞ values (kept: the non-finite channels are missing data).
    pub non_finite_values: u64,
    /// Forward time jumps larger than the clock-jump threshold (kept; the estimator bridges them).
    pub clock_jumps: u64,
}

impl StreamFaults {
    /// Sum of all counts.
    #[must_use]
    pub fn total(&self) -> u64 {
        self.non_finite_time
            + self.duplicate
            + self.out_of_order
            + self.late
            + self.non_finite_values
            + self.clock_jumps
    }
}

/// Default forward time jump of a stream reported as a clock jump, s.
pub const DEFAULT_CLOCK_JUMP_S: f64 = 1.0;

/// A row being received: (row id, time, per configured IMU: (gyro, accel) once it arrived).
type PendingRow = (u64, f64, Vec<Option<([f64; 3], [f64; 3])>>);

#[derive(Debug, Default)]
struct Stream {
    is_marker: bool,
    samples: Vec<Sample>,
    last_t: Option<f64>,
    ended: bool,
    /// Not waited for since a live run's wait bound ran out ([`Assembler::give_up_on`]); cleared when the
    /// stream catches up.
    given_up: bool,
}

/// Buffers samples and releases final epochs in time order.
#[derive(Debug)]
pub struct Assembler {
    w: f64,
    window: Window,
    imus: Vec<(String, Option<usize>, Option<usize>)>,
    imu_index: HashMap<String, usize>,
    markers: Vec<(String, usize)>,
    joint_columns: Vec<(String, usize)>,
    /// Seconds added to marker / joint-sensor timestamps to put them on the IMU clock.
    marker_offset_s: f64,
    joint_offset_s: f64,
    /// Complete IMU rows not yet released.
    imu_epochs: Vec<Epoch>,
    /// The row being received.
    current: Option<PendingRow>,
    imu_ended: bool,
    closed_row: Option<u64>,
    late_imu_samples: usize,
    /// Secondary streams in the batch order: markers, then joints.
    streams: Vec<Stream>,
    marker_stream: Option<usize>,
    joint_stream: Option<usize>,
    stats: EpochStats,
    /// Time of the newest released epoch.
    released_t: Option<f64>,
    /// Time of the newest IMU row seen (closed or current).
    last_imu_t: Option<f64>,
    faults: StreamFaults,
    clock_jump_s: f64,
    readmitted: u64,
}

impl Assembler {
    /// An assembler for `built`'s sensors. `marker_stream` / `joint_stream`: whether those streams exist
    /// in this pipeline (the assembler waits for every stream that exists).
    #[must_use]
    pub fn new(
        built: &Built,
        window: Window,
        association_window_s: f64,
        marker_stream: bool,
        joint_stream: bool,
    ) -> Self {
        let mut streams = Vec::new();
        let mut ms = None;
        let mut js = None;
        if marker_stream && !built.markers.is_empty() {
            ms = Some(streams.len());
            streams.push(Stream { is_marker: true, ..Stream::default() });
        }
        if joint_stream && !built.joint_sensors.is_empty() {
            js = Some(streams.len());
            streams.push(Stream { is_marker: false, ..Stream::default() });
        }
        Self {
            w: association_window_s,
            window,
            imu_index: built.imus.iter().enumerate().map(|(i, (n, _, _))| (n.clone(), i)).collect(),
            imus: built.imus.clone(),
            markers: built.markers.clone(),
            joint_columns: built.joint_sensors.clone(),
            marker_offset_s: built.marker_time_offset_s,
            joint_offset_s: built.joint_time_offset_s,
            imu_epochs: Vec::new(),
            current: None,
            imu_ended: false,
            closed_row: None,
            late_imu_samples: 0,
            streams,
            marker_stream: ms,
            joint_stream: js,
            stats: EpochStats::default(),
            released_t: None,
            last_imu_t: None,
            faults: StreamFaults::default(),
            clock_jump_s: DEFAULT_CLOCK_JUMP_S,
            readmitted: 0,
        }
    }

    /// Sets the forward time step of a stream that counts as a clock jump (default
    /// [`DEFAULT_CLOCK_JUMP_S`]).
    #[must_use]
    pub fn with_clock_jump_s(mut self, s: f64) -> Self {
        self.clock_jump_s = s;
        self
    }

    /// The stream faults detected so far.
    #[must_use]
    pub fn faults(&self) -> &StreamFaults {
        &self.faults
    }

    /// Checks a secondary-stream sample's time: `false` = drop it (counted).
    fn accept_secondary(&mut self, si: usize, t_s: f64) -> bool {
        if !t_s.is_finite() {
            self.faults.non_finite_time += 1;
            return false;
        }
        let last = self.streams[si].last_t;
        if let Some(l) = last {
            if t_s == l {
                self.faults.duplicate += 1;
                return false;
            }
            if t_s < l {
                self.faults.out_of_order += 1;
                return false;
            }
            if t_s - l > self.clock_jump_s {
                self.faults.clock_jumps += 1;
            }
        }
        if self.released_t.is_some_and(|r| t_s <= r) {
            self.faults.late += 1;
            self.streams[si].last_t = Some(t_s);
            return false;
        }
        true
    }

    fn close_row(&mut self) {
        if let Some((row, t, vals)) = self.current.take() {
            self.closed_row = Some(row);
            if !self.window.contains(t) {
                return;
            }
            let mut obs = Vec::with_capacity(2 * self.imus.len());
            for ((_, gi, ai), v) in self.imus.iter().zip(&vals) {
                let (g, a) = v.unwrap_or(([f64::NAN; 3], [f64::NAN; 3]));
                if let Some(gi) = gi {
                    obs.push(Observation::vec3(*gi, g));
                }
                if let Some(ai) = ai {
                    obs.push(Observation::vec3(*ai, a));
                }
            }
            self.stats.imu_rows += 1;
            self.imu_epochs.push(Epoch { t_s: t, obs });
        }
    }

    /// One IMU reading of row `row` (all IMUs of a row share it and its time). IMUs the config does not
    /// use are ignored.
    pub fn push_imu(&mut self, row: u64, t_s: f64, sensor: &str, gyro: [f64; 3], accel: [f64; 3]) {
        let Some(&i) = self.imu_index.get(sensor) else { return };
        if !t_s.is_finite() {
            self.faults.non_finite_time += 1;
            return;
        }
        if self.closed_row.is_some_and(|r| row <= r) {
            // A reading of a row already released (duplicate or late): it cannot be used any more.
            self.late_imu_samples += 1;
            self.faults.duplicate += 1;
            return;
        }
        if gyro.iter().chain(&accel).any(|v| !v.is_finite()) && gyro.iter().chain(&accel).any(|v| !v.is_nan()) {
            // ±∞ (or a mix of NaN and numbers): missing data for the filter, but worth a count. All-NaN is
            // the normal "not measured" marker of a source and is not counted.
            self.faults.non_finite_values += 1;
        }
        let new_row = !matches!(self.current, Some((r, _, _)) if r == row);
        if new_row {
            // A new row must be later than every row before it.
            if let Some(l) = self.last_imu_t {
                if t_s <= l {
                    if t_s == l {
                        self.faults.duplicate += 1
                    } else {
                        self.faults.out_of_order += 1
                    }
                    self.late_imu_samples += 1;
                    return;
                }
                if t_s - l > self.clock_jump_s {
                    self.faults.clock_jumps += 1;
                }
            }
            self.close_row();
            self.last_imu_t = Some(t_s);
        }
        let n = self.imus.len();
        let cur = self.current.get_or_insert_with(|| (row, t_s, vec![None; n]));
        cur.2[i] = Some((gyro, accel));
        if cur.2.iter().all(Option::is_some) {
            self.close_row();
        }
    }

    /// The IMU stream ended.
    pub fn end_imu(&mut self) {
        self.close_row();
        self.imu_ended = true;
    }

    /// One marker frame: `(label, position in m)` pairs (NaN = occluded), `t_s` on the mocap clock.
    pub fn push_markers<'a>(&mut self, t_s: f64, markers: impl IntoIterator<Item = (&'a str, [f64; 3])>) {
        let Some(si) = self.marker_stream else { return };
        let t_s = t_s + self.marker_offset_s;
        if !self.accept_secondary(si, t_s) {
            return;
        }
        let frame: HashMap<&str, [f64; 3]> = markers.into_iter().collect();
        let obs = self
            .markers
            .iter()
            .map(|(n, s)| Observation::vec3(*s, frame.get(n.as_str()).copied().unwrap_or([f64::NAN; 3])))
            .collect();
        let st = &mut self.streams[si];
        st.last_t = Some(t_s);
        if self.window.contains(t_s) {
            st.samples.push((t_s, obs));
        }
    }

    /// One joint-sensor row: `(column, value)` pairs, `t_s` on the joint sensors' clock.
    pub fn push_joints<'a>(&mut self, t_s: f64, values: impl IntoIterator<Item = (&'a str, f64)>) {
        let Some(si) = self.joint_stream else { return };
        let t_s = t_s + self.joint_offset_s;
        if !self.accept_secondary(si, t_s) {
            return;
        }
        let row: HashMap<&str, f64> = values.into_iter().collect();
        if self.joint_columns.iter().any(|(c, _)| row.get(c.as_str()).is_some_and(|v| v.is_infinite())) {
            self.faults.non_finite_values += 1;
        }
        let obs = self
            .joint_columns
            .iter()
            .map(|(c, s)| Observation::scalar(*s, row.get(c.as_str()).copied().unwrap_or(f64::NAN)))
            .collect();
        let st = &mut self.streams[si];
        st.last_t = Some(t_s);
        if self.window.contains(t_s) {
            st.samples.push((t_s, obs));
        }
    }

    /// The marker stream ended.
    pub fn end_markers(&mut self) {
        if let Some(si) = self.marker_stream {
            (self.streams[si].ended, self.streams[si].given_up) = (true, false);
        }
    }

    /// The joint stream ended.
    pub fn end_joints(&mut self) {
        if let Some(si) = self.joint_stream {
            (self.streams[si].ended, self.streams[si].given_up) = (true, false);
        }
    }

    /// Gives up waiting for stream `is_marker` (live mode: a stream later than the wait bound). Its
    /// samples that arrive later than the released epochs are dropped (counted as late) until
    /// [`Self::readmit`].
    pub fn give_up_on(&mut self, is_marker: bool) {
        if let Some(si) = self.stream_index(is_marker)
            && !self.streams[si].ended
        {
            (self.streams[si].ended, self.streams[si].given_up) = (true, true);
        }
    }

    /// Waits for a given-up stream `is_marker` again (it caught up, see [`Self::lag_s`]); `false` when it was
    /// not given up (or has really ended).
    pub fn readmit(&mut self, is_marker: bool) -> bool {
        let Some(si) = self.stream_index(is_marker).filter(|&si| self.streams[si].given_up) else { return false };
        (self.streams[si].ended, self.streams[si].given_up) = (false, false);
        self.readmitted += 1;
        true
    }

    /// How far stream `is_marker`'s newest sample (used or late) is behind the newest IMU row, s, on the IMU
    /// clock; `None` before both have a sample.
    #[must_use]
    pub fn lag_s(&self, is_marker: bool) -> Option<f64> {
        let last = self.stream_index(is_marker).and_then(|si| self.streams[si].last_t)?;
        Some(self.last_imu_t? - last)
    }

    /// Whether stream `is_marker` is given up ([`Self::give_up_on`]) and not readmitted or ended since.
    #[must_use]
    pub fn given_up(&self, is_marker: bool) -> bool {
        self.stream_index(is_marker).is_some_and(|si| self.streams[si].given_up)
    }

    /// Whether stream `is_marker` exists, has not ended and is not given up: epochs wait for it.
    #[must_use]
    pub fn waits_for(&self, is_marker: bool) -> bool {
        self.stream_index(is_marker).is_some_and(|si| !self.streams[si].ended)
    }

    /// Whether the oldest buffered IMU epoch waits for stream `is_marker` (see [`Self::blocked_by_secondary`]).
    #[must_use]
    pub fn blocked_by(&self, is_marker: bool) -> bool {
        let Some(first) = self.imu_epochs.first() else { return false };
        let w = self.w.max(0.0);
        self.stream_index(is_marker)
            .map(|si| &self.streams[si])
            .is_some_and(|s| !s.ended && !s.last_t.is_some_and(|l| first.t_s + w < l))
    }

    /// How many times a given-up stream was waited for again.
    #[must_use]
    pub fn readmitted(&self) -> u64 {
        self.readmitted
    }

    fn stream_index(&self, is_marker: bool) -> Option<usize> {
        if is_marker { self.marker_stream } else { self.joint_stream }
    }

    /// Whether every stream ended and nothing is buffered.
    #[must_use]
    pub fn is_drained(&self) -> bool {
        self.imu_ended
            && self.current.is_none()
            && self.imu_epochs.is_empty()
            && self.streams.iter().all(|s| s.ended && s.samples.is_empty())
    }

    /// IMU readings that arrived for a row already released (not used).
    #[must_use]
    pub fn late_imu_samples(&self) -> usize {
        self.late_imu_samples
    }

    /// Input bookkeeping of the epochs released so far.
    #[must_use]
    pub fn stats(&self) -> &EpochStats {
        &self.stats
    }

    /// The IMU bound of [`Assembler::pop_ready`]: +∞ once the IMU stream has ended, else the time of the IMU
    /// epoch being filled, else that of the last buffered one (−∞ when there is none).
    fn imu_bound(&self) -> f64 {
        if self.imu_ended {
            f64::INFINITY
        } else if let Some((_, t, _)) = &self.current {
            *t
        } else {
            self.imu_epochs.last().map_or(f64::NEG_INFINITY, |e| e.t_s)
        }
    }

    /// True when the oldest buffered IMU epoch is final on the IMU side and only a secondary stream (markers,
    /// joints) that has not ended holds it back — the situation a live run's wait bound is for. False when
    /// the IMU stream itself is what is missing (a silent IMU must not make the other streams "late").
    #[must_use]
    pub fn blocked_by_secondary(&self) -> bool {
        let Some(first) = self.imu_epochs.first() else { return false };
        let imu_bound = self.imu_bound();
        let w = self.w.max(0.0);
        first.t_s + 2.0 * w < imu_bound
            && self.streams.iter().any(|s| !s.ended && !s.last_t.is_some_and(|l| first.t_s + w < l))
    }

    /// Releases every epoch that is final, in time order.
    pub fn pop_ready(&mut self) -> Vec<Epoch> {
        // (a) IMU bound: the first IMU epoch that is not (completely) known. Every epoch before it is in
        // `imu_epochs` (or was released).
        let imu_bound = self.imu_bound();
        let w = self.w.max(0.0);
        let is_final = |t: f64, streams: &[Stream]| {
            t + 2.0 * w < imu_bound && streams.iter().all(|s| s.ended || s.last_t.is_some_and(|l| t + w < l))
        };
        if self.imu_epochs.is_empty() && self.streams.iter().all(|s| s.samples.is_empty()) {
            return Vec::new();
        }
        let streams: Vec<(bool, Vec<Sample>)> = self.streams.iter().map(|s| (s.is_marker, s.samples.clone())).collect();
        let mut scratch = EpochStats::default();
        let (merged, fates) = associate(self.imu_epochs.clone(), &streams, self.w, &mut scratch);
        let ready: Vec<Epoch> = merged.into_iter().take_while(|e| is_final(e.t_s, &self.streams)).collect();
        let Some(last) = ready.last().map(|e| e.t_s) else { return Vec::new() };
        // Drop what was released: IMU epochs up to `last`, and the samples whose fate is settled by them.
        let n_imu = self.imu_epochs.iter().take_while(|e| e.t_s <= last).count();
        let mut fused_m = 0;
        let mut own_m = 0;
        let mut unused_m = 0;
        for (si, st) in self.streams.iter_mut().enumerate() {
            let fate = &fates[si];
            let mut keep = Vec::new();
            for (i, smp) in st.samples.drain(..).enumerate() {
                let done = match fate[i] {
                    Fate::Fused(k) | Fate::Unused(k) => k < n_imu,
                    Fate::Own => smp.0 <= last,
                };
                if done {
                    match fate[i] {
                        Fate::Fused(_) => fused_m += 1,
                        Fate::Unused(_) => unused_m += 1,
                        Fate::Own => own_m += 1,
                    }
                } else {
                    keep.push(smp);
                }
            }
            st.samples = keep;
            if st.is_marker {
                self.stats.marker_frames_fused += fused_m;
                self.stats.marker_frames_own_epoch += own_m;
                self.stats.marker_frames_unused += unused_m;
            } else {
                self.stats.encoder_rows_fused += fused_m;
                self.stats.encoder_rows_own_epoch += own_m;
                self.stats.encoder_rows_unused += unused_m;
            }
            (fused_m, own_m, unused_m) = (0, 0, 0);
        }
        self.imu_epochs.drain(..n_imu);
        self.released_t = Some(last);
        ready
    }
}
