//! Device clocks: unwrapping of wrapping counters, and an online fit `host_ns ≈ a + b·device_ns` that is
//! robust to one-sided (positive) transport latency. See `docs/timing.md` for the method and its
//! measured error.

use std::collections::VecDeque;

use crate::frame::DeviceTime;

/// Unwraps a counter of `bits` bits (u16 counters, u32 SampleTimeFine, Arduino `micros()`) into a u64.
///
/// Each new raw value is taken as the nearest one (modulo 2^bits) to the previous value: a step forward
/// of less than half the range is a forward step (across a wrap if needed), a larger step is a small
/// step backwards (a reordered sample), which never counts as a wrap.
#[derive(Clone, Copy, Debug)]
pub struct Unwrapper {
    bits: u32,
    last_raw: Option<u64>,
    value: u64,
}

impl Unwrapper {
    /// An unwrapper for a `bits`-bit counter (1–63).
    #[must_use]
    pub fn new(bits: u32) -> Self {
        Self { bits: bits.clamp(1, 63), last_raw: None, value: 0 }
    }

    /// For u16 counters (Xsens PacketCounter, CAN GroupCounter).
    #[must_use]
    pub fn u16() -> Self {
        Self::new(16)
    }

    /// For u32 counters (SampleTimeFine, Arduino `micros()`/`millis()`).
    #[must_use]
    pub fn u32() -> Self {
        Self::new(32)
    }

    /// The unwrapped value of `raw` (only its low `bits` bits are used). The first value is returned as
    /// is; later ones differ from it by the signed shortest distance.
    pub fn unwrap(&mut self, raw: u64) -> u64 {
        let modulus = 1u64 << self.bits;
        let raw = raw & (modulus - 1);
        match self.last_raw {
            None => self.value = raw,
            Some(last) => {
                let fwd = raw.wrapping_sub(last) & (modulus - 1);
                if fwd < modulus / 2 {
                    self.value = self.value.saturating_add(fwd);
                } else {
                    self.value = self.value.saturating_sub(modulus - fwd);
                }
            }
        }
        self.last_raw = Some(raw);
        self.value
    }
}

/// Xsens SampleTimeFine ticks (10 kHz) to nanoseconds.
#[must_use]
pub fn stf_ticks_to_ns(ticks: u64) -> u64 {
    ticks.saturating_mul(100_000)
}

/// Turns raw [`DeviceTime`]s of one device into unwrapped device nanoseconds.
#[derive(Clone, Copy, Debug)]
pub struct DeviceClock {
    wrap32: Unwrapper,
}

impl Default for DeviceClock {
    fn default() -> Self {
        Self { wrap32: Unwrapper::u32() }
    }
}

impl DeviceClock {
    /// A fresh clock (the first timestamp defines the start; u32 clocks are unwrapped from there).
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Unwrapped device time, ns. Feed the timestamps of one device in arrival order; mixing kinds of
    /// [`DeviceTime`] in one clock gives meaningless values.
    pub fn device_ns(&mut self, t: DeviceTime) -> u64 {
        match t {
            DeviceTime::XsensFine10kHz(v) => stf_ticks_to_ns(self.wrap32.unwrap(u64::from(v))),
            DeviceTime::Micros32(v) => self.wrap32.unwrap(u64::from(v)).saturating_mul(1_000),
            DeviceTime::Millis32(v) => self.wrap32.unwrap(u64::from(v)).saturating_mul(1_000_000),
            DeviceTime::StartupNs(v) => v,
            DeviceTime::Seconds(s) => (s.max(0.0) * 1e9) as u64,
        }
    }
}

/// Settings of [`ClockFit`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClockFitConfig {
    /// Device-time span of one min-filter bucket, ns. Default 1 s.
    pub bucket_ns: u64,
    /// Buckets kept in the regression window. Default 60 (one minute at the default bucket).
    pub window_buckets: usize,
    /// Bucket minima further than this many robust standard deviations (1.4826·MAD) from the line are
    /// dropped before the final fit. Default 4.
    pub outlier_sigmas: f64,
    /// Floor of the robust standard deviation, ns (keeps an almost perfect envelope from rejecting
    /// everything). Default 20 µs.
    pub min_sigma_ns: f64,
}

impl Default for ClockFitConfig {
    fn default() -> Self {
        Self { bucket_ns: 1_000_000_000, window_buckets: 60, outlier_sigmas: 4.0, min_sigma_ns: 20_000.0 }
    }
}

/// Online fit of `host_ns ≈ a + b·device_ns` for timestamps whose host side carries a one-sided, positive
/// latency (USB/serial buffering).
///
/// Samples are grouped in buckets of device time; per bucket only the sample closest to the lower
/// envelope (least `host − b·device`) is kept. A least-squares line through the last
/// `window_buckets` closed-bucket minima (the open bucket only during start-up) is fitted, minima far from it (negative
/// outliers: host-clock glitches) are rejected by a median/MAD test, and the line is refitted. The fit
/// estimates the clock relation plus the *minimum* latency, which no method can separate without a
/// hardware sync.
#[derive(Clone, Debug)]
pub struct ClockFit {
    cfg: ClockFitConfig,
    origin: Option<(u64, u64)>,
    slope: f64,
    bucket: Option<(u64, f64, f64, f64)>,
    minima: VecDeque<(f64, f64)>,
    line: Option<(f64, f64)>,
    rejected: u64,
}

impl ClockFit {
    /// An empty fit.
    #[must_use]
    pub fn new(cfg: ClockFitConfig) -> Self {
        Self {
            cfg: ClockFitConfig { bucket_ns: cfg.bucket_ns.max(1), window_buckets: cfg.window_buckets.max(2), ..cfg },
            origin: None,
            slope: 1.0,
            bucket: None,
            minima: VecDeque::new(),
            line: None,
            rejected: 0,
        }
    }

    /// Adds one (device, host) timestamp pair, both in ns. Samples with a device time before the first
    /// sample's are ignored.
    pub fn push(&mut self, device_ns: u64, host_ns: u64) {
        let (d0, h0) = *self.origin.get_or_insert((device_ns, host_ns));
        let Some(dx) = device_ns.checked_sub(d0) else { return };
        let x = dx as f64;
        let y = (i128::from(host_ns) - i128::from(h0)) as f64;
        let r = y - self.slope * x;
        let index = dx / self.cfg.bucket_ns;
        match self.bucket {
            Some((i, _, _, best)) if i == index => {
                if r < best {
                    self.bucket = Some((index, x, y, r));
                    if self.minima.len() < 2 {
                        self.refit();
                    }
                }
            }
            Some((i, bx, by, _)) if index > i => {
                self.minima.push_back((bx, by));
                while self.minima.len() >= self.cfg.window_buckets {
                    self.minima.pop_front();
                }
                self.bucket = Some((index, x, y, r));
                self.refit();
            }
            Some(_) => {} // a sample from an older bucket (reordered): ignore
            None => {
                self.bucket = Some((index, x, y, r));
                self.refit();
            }
        }
    }

    fn refit(&mut self) {
        let mut pts: Vec<(f64, f64)> = self.minima.iter().copied().collect();
        // The open bucket's minimum is noisy until the bucket has filled, and it sits at the edge of the
        // window where it tilts the line most: use it only while fewer than two buckets are closed.
        if pts.len() < 2
            && let Some((_, x, y, _)) = self.bucket
        {
            pts.push((x, y));
        }
        let Some(first) = line_fit(&pts, self.slope) else { return };
        let mut res: Vec<f64> = pts.iter().map(|&(x, y)| y - (first.0 + first.1 * x)).collect();
        let med = median(&mut res.clone());
        let mut dev: Vec<f64> = res.iter().map(|r| (r - med).abs()).collect();
        let sigma = (1.4826 * median(&mut dev)).max(self.cfg.min_sigma_ns);
        let keep: Vec<(f64, f64)> = pts
            .iter()
            .zip(res.iter_mut())
            .filter(|(_, r)| (**r - med).abs() <= self.cfg.outlier_sigmas * sigma)
            .map(|(p, _)| *p)
            .collect();
        self.rejected = (pts.len() - keep.len()) as u64;
        let fit = line_fit(&keep, self.slope).unwrap_or(first);
        if fit.0.is_finite() && fit.1.is_finite() {
            self.line = Some(fit);
            if keep.len() >= 2 {
                self.slope = fit.1;
            }
        }
    }

    /// Host time (ns) of a device time (ns), once at least one sample has been pushed.
    #[must_use]
    pub fn host_ns(&self, device_ns: u64) -> Option<f64> {
        let (d0, h0) = self.origin?;
        let (a, b) = self.line?;
        let x = (i128::from(device_ns) - i128::from(d0)) as f64;
        Some(h0 as f64 + a + b * x)
    }

    /// Current slope `b` (host ns per device ns): 1 + drift.
    #[must_use]
    pub fn slope(&self) -> f64 {
        self.slope
    }

    /// Bucket minima rejected as outliers in the last fit.
    #[must_use]
    pub fn rejected_minima(&self) -> u64 {
        self.rejected
    }
}

/// Least-squares line (a, b) through points, centred for accuracy; with one point (or no spread in x),
/// the line through it with `slope`.
fn line_fit(pts: &[(f64, f64)], slope: f64) -> Option<(f64, f64)> {
    let n = pts.len() as f64;
    if pts.is_empty() {
        return None;
    }
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let b = if pts.len() >= 2 && sxx > 0.0 { sxy / sxx } else { slope };
    Some((my - b * mx, b))
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 { v[m] } else { 0.5 * (v[m - 1] + v[m]) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwrap_u16_and_u32() {
        let mut u = Unwrapper::u16();
        let got: Vec<u64> = [65534u64, 65535, 0, 1, 0, 2].iter().map(|&r| u.unwrap(r)).collect();
        assert_eq!(got, [65534, 65535, 65536, 65537, 65536, 65538]);
        let mut c = DeviceClock::new();
        let a = c.device_ns(DeviceTime::XsensFine10kHz(u32::MAX));
        let b = c.device_ns(DeviceTime::XsensFine10kHz(9));
        assert_eq!(b - a, 10 * 100_000);
        let mut m = DeviceClock::new();
        let a = m.device_ns(DeviceTime::Micros32(u32::MAX - 499));
        let b = m.device_ns(DeviceTime::Micros32(500));
        assert_eq!(b - a, 1_000_000);
    }
}
