//! Merging recorded streams into time-ordered measurement epochs.
//!
//! IMU samples drive the filter: each IMU row inside the window is an epoch. Samples of the other streams
//! (marker frames, encoder rows) within `association_window_s` of an IMU epoch are fused at that epoch —
//! the nearest one per stream and epoch; the others of a faster stream are not used and are counted in
//! [`EpochStats`]. Samples with no IMU epoch that close become epochs of their own (asynchronous updates).
//! With a window of 0 every distinct timestamp is its own epoch.

use kinefuse_config::{Built, ReleaseDetect};
use kinefuse_estimator::Observation;

use crate::BatchError;
use crate::inputs::Inputs;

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

/// `t` increases strictly, else an error naming `what` and the sample.
pub(crate) fn check_increasing(what: &str, t: &[f64]) -> Result<(), BatchError> {
    for (i, w) in t.windows(2).enumerate() {
        if !(w[1] > w[0]) {
            return Err(BatchError::Data(format!(
                "{what}: time must increase strictly, but sample {} (t = {}) follows t = {}",
                i + 1,
                w[1],
                w[0]
            )));
        }
    }
    Ok(())
}

/// One sample of a secondary stream: time and its observations.
pub type Sample = (f64, Vec<Observation>);

/// Builds the epochs for `built`'s sensors from `inputs`.
pub fn build(
    built: &Built,
    inputs: &Inputs,
    window: Window,
    association_window_s: f64,
) -> Result<(Vec<Epoch>, EpochStats), BatchError> {
    let mut stats = EpochStats::default();
    let imu = &inputs.imu;
    check_increasing(&format!("{}", inputs.imu_path.display()), &imu.time_s)?;
    // Resolve every configured IMU in the recording.
    let mut channels = Vec::new();
    for (name, gi, ai) in &built.imus {
        let ch = imu.imus.iter().position(|c| &c.name == name).ok_or_else(|| {
            BatchError::Data(format!(
                "{}: no IMU '{name}' (the config's [[imu]] name); the file has: {}",
                inputs.imu_path.display(),
                imu.names().join(", ")
            ))
        })?;
        channels.push((ch, *gi, *ai));
    }
    let mut epochs: Vec<Epoch> = Vec::new();
    for (row, &t) in imu.time_s.iter().enumerate() {
        if !window.contains(t) {
            continue;
        }
        let mut obs = Vec::with_capacity(2 * channels.len());
        for &(ch, gi, ai) in &channels {
            let c = &imu.imus[ch];
            if let Some(g) = gi {
                obs.push(Observation::vec3(g, c.gyro_radps[row]));
            }
            if let Some(a) = ai {
                obs.push(Observation::vec3(a, c.accel_mps2[row]));
            }
        }
        stats.imu_rows += 1;
        epochs.push(Epoch { t_s: t, obs });
    }
    // Secondary streams: (time, observations) per sample.
    // (is a marker stream, samples as (time, observations)).
    let mut streams: Vec<(bool, Vec<Sample>)> = Vec::new();
    if let (Some(trial), false) = (&inputs.markers, built.markers.is_empty()) {
        check_increasing(&format!("{}", trial.source.display()), &trial.time_s)?;
        let mut cols = Vec::new();
        for (name, sensor) in &built.markers {
            let k = trial.marker_index(name).ok_or_else(|| {
                BatchError::Data(format!(
                    "{}: no marker '{name}' (named in the config); the file has: {}",
                    trial.source.display(),
                    trial.marker_names.join(", ")
                ))
            })?;
            cols.push((k, *sensor));
        }
        // On the IMU clock.
        let dt = built.marker_time_offset_s;
        let samples = trial
            .time_s
            .iter()
            .enumerate()
            .map(|(f, &t)| (f, t + dt))
            .filter(|(_, t)| window.contains(*t))
            .map(|(f, t)| (t, cols.iter().map(|&(k, s)| Observation::vec3(s, trial.positions_m[f][k])).collect()))
            .collect();
        streams.push((true, samples));
    }
    if let (Some(table), false) = (&inputs.encoders, built.joint_sensors.is_empty()) {
        let t = table.time()?;
        check_increasing(&format!("{}", table.source.display()), t)?;
        let mut cols = Vec::new();
        for (column, sensor) in &built.joint_sensors {
            cols.push((table.require(column)?, *sensor));
        }
        let dt = built.joint_time_offset_s;
        let samples = t
            .iter()
            .enumerate()
            .map(|(r, &t)| (r, t + dt))
            .filter(|(_, t)| window.contains(*t))
            .map(|(r, t)| (t, cols.iter().map(|&(c, s)| Observation::scalar(s, c[r])).collect()))
            .collect();
        streams.push((false, samples));
    }

    let (merged, _) = associate(epochs, &streams, association_window_s, &mut stats);
    Ok((merged, stats))
}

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

/// The published script's release rule on the IMU samples inside `window`: the first zero crossing of
/// the accelerometer axis after its first sample above `peak_fraction` × its maximum. With `z` the first
/// sample of changed sign, the script tightens the prior for steps after `Zero_T_update`, which in its
/// (zero-padded) indexing is the sample `z + 1`: the first tightened sample is `z + 2`, and this returns
/// its time (the dataset's `meta.json: release.zero_torque_R_from_time_s`). `None` if no crossing exists.
pub fn detect_release(inputs: &Inputs, rule: &ReleaseDetect, window: Window) -> Result<Option<f64>, BatchError> {
    let ch = inputs.imu.imu(&rule.imu).ok_or_else(|| {
        BatchError::Data(format!("{}: release detection: no IMU '{}'", inputs.imu_path.display(), rule.imu))
    })?;
    let rows: Vec<usize> = (0..inputs.imu.time_s.len()).filter(|&r| window.contains(inputs.imu.time_s[r])).collect();
    let a: Vec<f64> = rows.iter().map(|&r| ch.accel_mps2[r][rule.axis]).collect();
    let max = a.iter().copied().filter(|v| v.is_finite()).fold(f64::NEG_INFINITY, f64::max);
    let Some(p) = a.iter().position(|&v| v > rule.peak_fraction * max) else { return Ok(None) };
    let sign = a[p].signum();
    let Some(z) = (p + 1..a.len()).find(|&i| a[i].is_finite() && a[i].signum() != sign) else { return Ok(None) };
    Ok(rows.get(z + 2).map(|&r| inputs.imu.time_s[r]))
}
