//! The recorded inputs as epochs: [`build`] runs the association rule of [`kinefuse_epochs`] on the files an
//! offline run reads; [`detect_release`] finds the release of a pendulum trial in them.

use kinefuse_config::{Built, ReleaseDetect};
use kinefuse_epochs::{Epoch, EpochStats, Sample, Window, associate};
use kinefuse_estimator::Observation;

use crate::BatchError;
use crate::inputs::Inputs;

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
