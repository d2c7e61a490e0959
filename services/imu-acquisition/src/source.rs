//! The [`Source`] trait: where IMU readings come from (a recording, serial devices, a CAN log or bus).

use kinefuse_msgs::{Name, imu_status};

use crate::Error;

/// One IMU's reading at an [`Epoch`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    /// Sensor name (the estimator config's `[[imu]] name`).
    pub sensor: Name,
    /// Angular velocity in sensor axes, rad/s (NaN = missing).
    pub gyro_radps: [f64; 3],
    /// Specific force in sensor axes, m/s² (NaN = missing).
    pub specific_force_mps2: [f64; 3],
    /// [`imu_status`] bits.
    pub status: u32,
}

impl Reading {
    /// A reading with the status bits derived from the values: [`imu_status::GYRO_INVALID`] /
    /// [`imu_status::ACCEL_INVALID`] when any component of that channel is NaN or infinite.
    #[must_use]
    pub fn new(sensor: Name, gyro_radps: [f64; 3], specific_force_mps2: [f64; 3]) -> Self {
        let mut status = 0;
        if gyro_radps.iter().any(|v| !v.is_finite()) {
            status |= imu_status::GYRO_INVALID;
        }
        if specific_force_mps2.iter().any(|v| !v.is_finite()) {
            status |= imu_status::ACCEL_INVALID;
        }
        Self { sensor, gyro_radps, specific_force_mps2, status }
    }
}

/// The readings of one instant: a row of a recording, or one device sample (of one or several IMUs).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Epoch {
    /// Row index (replays) or unwrapped device sample counter; becomes [`kinefuse_msgs::ImuSample::epoch`].
    pub index: u64,
    /// Common time base, s (replays: the file's time value, bit for bit).
    pub time_s: f64,
    /// Sensor clock, ns (replays: [`seconds_to_ns`] of `time_s`).
    pub device_time_ns: i64,
    /// Host `CLOCK_MONOTONIC` when the epoch was read, ns; `None` = stamp each sample at publication
    /// (replays).
    pub host_receive_ns: Option<i64>,
    /// The recording time the replay pacing follows, s, when it is not `time_s` (candump logs: the log's
    /// receive time, common to every node, while `time_s` is each device's own clock).
    pub replay_time_s: Option<f64>,
    /// The readings, in publication order.
    pub readings: Vec<Reading>,
}

/// What [`Source::next_epoch`] produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Next {
    /// The epoch buffer holds a new epoch.
    Epoch,
    /// Nothing arrived yet (a live source's read timed out): the caller checks for a stop request and
    /// asks again. Sources should return this at least every ~100 ms while idle.
    Pending,
    /// The stream has ended (end of file, device closed): nothing more will come.
    End,
}

/// A producer of timestamped IMU readings, one [`Epoch`] at a time.
///
/// Implemented by [`crate::ReplaySource`] (recorded files), [`crate::SerialSource`] (Xbus, VectorNav and
/// text devices on serial ports), [`crate::CandumpSource`] (candump logs and live `candump -L` streams) and
/// `SocketCanSource` (a SocketCAN interface, Linux); [`crate::run_source`] publishes any of them.
pub trait Source {
    /// What this source reads, for logs and stats (e.g. the file path or the device).
    fn describe(&self) -> String;

    /// True when the timestamps are a recording that the configured timing paces (replays); false for
    /// live devices, which are published as soon as they are read.
    fn is_replay(&self) -> bool;

    /// Number of IMUs per epoch, when known up front.
    fn sensor_count(&self) -> Option<usize> {
        None
    }

    /// Reads the next epoch into `epoch` (the implementation overwrites every field and clears
    /// `readings` first, so the buffer is reused without allocating).
    fn next_epoch(&mut self, epoch: &mut Epoch) -> Result<Next, Error>;

    /// What the source counted on its input (decoding statistics of live devices), for the run summary.
    fn summary(&self) -> Option<String> {
        None
    }
}

/// `round(t_s · 1e9)` as an integer (saturating; NaN gives 0).
#[must_use]
pub fn seconds_to_ns(t_s: f64) -> i64 {
    (t_s * 1e9).round() as i64
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn status_bits_follow_non_finite_channels() {
        let n = Name::new("a").unwrap();
        assert_eq!(Reading::new(n, [0.0; 3], [1.0; 3]).status, 0);
        assert_eq!(Reading::new(n, [0.0, f64::NAN, 0.0], [1.0; 3]).status, imu_status::GYRO_INVALID);
        assert_eq!(Reading::new(n, [0.0; 3], [f64::INFINITY, 0.0, 0.0]).status, imu_status::ACCEL_INVALID);
        assert_eq!(
            Reading::new(n, [f64::NAN; 3], [f64::NAN; 3]).status,
            imu_status::GYRO_INVALID | imu_status::ACCEL_INVALID
        );
    }

    #[test]
    fn seconds_to_ns_rounds() {
        assert_eq!(seconds_to_ns(0.0074576254), 7_457_625);
        assert_eq!(seconds_to_ns(1.5e-9), 2);
        assert_eq!(seconds_to_ns(-1.5e-9), -2);
        assert_eq!(seconds_to_ns(f64::NAN), 0);
        assert_eq!(seconds_to_ns(1e300), i64::MAX);
    }
}
