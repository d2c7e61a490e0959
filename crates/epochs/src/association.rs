//! Merging recorded streams into time-ordered measurement epochs.
//!
//! IMU samples drive the filter: each IMU row inside the window is an epoch. Samples of the other streams
//! (marker frames, encoder rows) within `association_window_s` of an IMU epoch are fused at that epoch —
//! the nearest one per stream and epoch; the others of a faster stream are not used and are counted in
//! [`EpochStats`]. Samples with no IMU epoch that close become epochs of their own (asynchronous updates).
//! With a window of 0 every distinct timestamp is its own epoch.

use kinefuse_estimator::Observation;

/// Measurements taken at one time.
#[derive(Clone, Debug, PartialEq)]
pub struct Epoch {
    /// Time, s.
    pub t_s: f64,
    /// Observations (non-finite values are dropped by the filter).
    pub obs: Vec<Observation>,
}

/// What happened to the input samples.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct EpochStats {
    /// IMU rows used.
    pub imu_rows: usize,
    /// Marker frames fused at an IMU epoch.
    pub marker_frames_fused: usize,
    /// Marker frames given their own epoch.
    pub marker_frames_own_epoch: usize,
    /// Marker frames not used because a nearer frame of the same stream was fused at that IMU epoch.
    pub marker_frames_unused: usize,
    /// Encoder rows fused at an IMU epoch.
    pub encoder_rows_fused: usize,
    /// Encoder rows given their own epoch.
    pub encoder_rows_own_epoch: usize,
    /// Encoder rows not used (a nearer row was fused).
    pub encoder_rows_unused: usize,
}

/// Time window of the run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Window {
    /// First time used, s.
    pub start_s: Option<f64>,
    /// Last time used, s.
    pub end_s: Option<f64>,
}

impl Window {
    /// Whether `t` is inside the window.
    #[must_use]
    pub fn contains(&self, t: f64) -> bool {
        self.start_s.is_none_or(|s| t >= s) && self.end_s.is_none_or(|e| t <= e)
    }
}

/// One sample of a secondary stream: time and its observations.
pub type Sample = (f64, Vec<Observation>);

/// What became of a secondary-stream sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fate {
    /// Fused at IMU epoch `k` (index into the IMU epochs given to [`associate`]).
    Fused(usize),
    /// Not used: a nearer sample of the same stream was fused at IMU epoch `k`.
    Unused(usize),
    /// An epoch of its own.
    Own,
}

/// The association rule shared by offline runs and the live estimator: IMU `epochs` (time-ordered) plus
/// secondary `streams` (`(is_marker, samples)`, each time-ordered) → merged, time-ordered epochs, and the
/// fate of every sample. Observation order inside an epoch: the IMU's, then fused samples stream by
/// stream, then own-epoch samples merged at equal times.
pub fn associate(
    mut epochs: Vec<Epoch>,
    streams: &[(bool, Vec<Sample>)],
    association_window_s: f64,
    stats: &mut EpochStats,
) -> (Vec<Epoch>, Vec<Vec<Fate>>) {
    let imu_times: Vec<f64> = epochs.iter().map(|e| e.t_s).collect();
    let mut own: Vec<Epoch> = Vec::new();
    let mut fates = Vec::with_capacity(streams.len());
    for (is_marker, samples) in streams {
        // Nearest sample per IMU epoch.
        let mut best: Vec<Option<(f64, usize)>> = vec![None; imu_times.len()];
        let mut fate = vec![Fate::Own; samples.len()];
        for (i, (t, _)) in samples.iter().enumerate() {
            if let Some(k) = nearest(&imu_times, *t) {
                let d = (imu_times[k] - t).abs();
                // A window of 0 fuses only samples taken at exactly an IMU time.
                if d <= association_window_s.max(0.0) {
                    match best[k] {
                        Some((bd, _)) if bd <= d => fate[i] = Fate::Unused(k),
                        Some((_, bi)) => {
                            fate[bi] = Fate::Unused(k);
                            best[k] = Some((d, i));
                        }
                        None => best[k] = Some((d, i)),
                    }
                }
            }
        }
        let (mut fused, mut own_n, mut unused) = (0, 0, 0);
        for (k, b) in best.iter().enumerate() {
            if let Some((_, i)) = b {
                epochs[k].obs.extend_from_slice(&samples[*i].1);
                fate[*i] = Fate::Fused(k);
                fused += 1;
            }
        }
        for (i, f) in fate.iter().enumerate() {
            match f {
                Fate::Own => {
                    own.push(Epoch { t_s: samples[i].0, obs: samples[i].1.clone() });
                    own_n += 1;
                }
                Fate::Unused(_) => unused += 1,
                Fate::Fused(_) => {}
            }
        }
        if *is_marker {
            stats.marker_frames_fused += fused;
            stats.marker_frames_own_epoch += own_n;
            stats.marker_frames_unused += unused;
        } else {
            stats.encoder_rows_fused += fused;
            stats.encoder_rows_own_epoch += own_n;
            stats.encoder_rows_unused += unused;
        }
        fates.push(fate);
    }
    epochs.extend(own);
    epochs.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    // Merge identical times.
    let mut merged: Vec<Epoch> = Vec::with_capacity(epochs.len());
    for e in epochs {
        match merged.last_mut() {
            Some(last) if last.t_s == e.t_s => last.obs.extend(e.obs),
            _ => merged.push(e),
        }
    }
    (merged, fates)
}

fn nearest(sorted: &[f64], t: f64) -> Option<usize> {
    if sorted.is_empty() {
        return None;
    }
    let i = sorted.partition_point(|&x| x < t);
    if i == 0 {
        return Some(0);
    }
    if i == sorted.len() {
        return Some(sorted.len() - 1);
    }
    Some(if (sorted[i] - t).abs() < (t - sorted[i - 1]).abs() { i } else { i - 1 })
}
