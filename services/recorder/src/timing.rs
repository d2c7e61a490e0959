//! What the estimates say about the estimator's timing and health (`recorder.json` `estimates`): the
//! compute time of each filter step and the latency from the newest input to the estimate's arrival, as
//! percentiles from a fixed-size histogram (memory does not grow with the run), and how many estimates
//! carry each status flag (`LATE_STREAM`, `BRIDGED`, `RESTARTED`, …).

use std::collections::BTreeMap;

use kinefuse_msgs::{StateEstimate, estimate_status};
use serde::Serialize;

/// Relative width of a histogram bucket (1 %).
const RATIO: f64 = 1.01;
/// Buckets: 1 ns · 1.01^k for k < this covers up to ≈ 1e9 ns (1 s); longer values land in the last one.
const BUCKETS: usize = 2083;

/// Durations in nanoseconds, binned on a 1 % logarithmic scale.
#[derive(Clone, Debug)]
pub struct Histogram {
    counts: Vec<u64>,
    n: u64,
    max_ns: i64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self { counts: vec![0; BUCKETS], n: 0, max_ns: 0 }
    }
}

impl Histogram {
    /// Adds one duration (negative ones count as 0).
    pub fn add(&mut self, ns: i64) {
        let v = ns.max(1) as f64;
        let k = ((v.ln() / RATIO.ln()) as usize).min(BUCKETS - 1);
        self.counts[k] += 1;
        self.n += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    /// The `p`-quantile (0–1) in µs: the upper edge of its bucket (within 1 %), `None` when empty.
    #[must_use]
    pub fn quantile_us(&self, p: f64) -> Option<f64> {
        if self.n == 0 {
            return None;
        }
        let rank = ((p * self.n as f64).ceil() as u64).clamp(1, self.n);
        let mut seen = 0;
        for (k, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                let edge_ns = RATIO.powi(k as i32 + 1).min(self.max_ns.max(1) as f64);
                return Some(edge_ns * 1e-3);
            }
        }
        Some(self.max_ns as f64 * 1e-3)
    }

    /// p50, p99, p99.9 and the maximum, µs.
    #[must_use]
    pub fn summary(&self) -> Option<Percentiles> {
        Some(Percentiles {
            p50_us: self.quantile_us(0.5)?,
            p99_us: self.quantile_us(0.99)?,
            p999_us: self.quantile_us(0.999)?,
            max_us: self.max_ns as f64 * 1e-3,
        })
    }
}

/// Percentiles of a duration, µs (within 1 %).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Percentiles {
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

/// The estimates' timing and flags.
#[derive(Clone, Debug, Default)]
pub struct EstimateTiming {
    count: u64,
    compute: Histogram,
    latency: Histogram,
    flags: BTreeMap<&'static str, u64>,
}

/// `recorder.json` `estimates`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EstimateSummary {
    /// Estimates received.
    pub count: u64,
    /// The estimator's compute time per filter step.
    pub compute: Option<Percentiles>,
    /// From the newest input's publication to the estimate's arrival here (same host clock).
    pub latency: Option<Percentiles>,
    /// Estimates carrying each status flag (only flags seen).
    pub flags: BTreeMap<String, u64>,
}

impl EstimateTiming {
    /// One estimate received at `receive_ns` (monotonic clock).
    pub fn add(&mut self, m: &StateEstimate, receive_ns: i64) {
        self.count += 1;
        self.compute.add(m.compute_ns);
        if m.input_host_receive_ns > 0 {
            self.latency.add(receive_ns - m.input_host_receive_ns);
        }
        for (bit, name) in estimate_status::ALL {
            if m.status & bit != 0 {
                *self.flags.entry(name).or_insert(0) += 1;
            }
        }
    }

    /// The summary; `None` when no estimate arrived.
    #[must_use]
    pub fn summary(&self) -> Option<EstimateSummary> {
        (self.count > 0).then(|| EstimateSummary {
            count: self.count,
            compute: self.compute.summary(),
            latency: self.latency.summary(),
            flags: self.flags.iter().map(|(k, v)| ((*k).to_string(), *v)).collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn quantiles_are_within_one_percent() {
        let mut h = Histogram::default();
        for us in 1..=1000 {
            h.add(us * 1000);
        }
        for (p, want) in [(0.5, 500.0), (0.99, 990.0), (0.999, 999.0)] {
            let got = h.quantile_us(p).unwrap();
            assert!((got - want).abs() <= 0.011 * want, "p{p}: {got} vs {want}");
        }
        assert_eq!(h.summary().unwrap().max_us, 1000.0);
        assert!(Histogram::default().summary().is_none());
        // Out of range and negative values land in the end buckets.
        h.add(-5);
        h.add(10_000_000_000);
        assert_eq!(h.summary().unwrap().max_us, 1e7);
    }

    #[test]
    fn flags_are_counted_by_name() {
        let mut t = EstimateTiming::default();
        let mut m = StateEstimate::empty(3);
        m.compute_ns = 1_000_000;
        m.status = estimate_status::RESTARTED | estimate_status::BRIDGED;
        t.add(&m, 5);
        m.status = estimate_status::BRIDGED;
        t.add(&m, 5);
        let s = t.summary().unwrap();
        assert_eq!(s.count, 2);
        assert_eq!(s.flags["BRIDGED"], 2);
        assert_eq!(s.flags["RESTARTED"], 1);
        assert!((s.compute.unwrap().p99_us - 1000.0).abs() < 11.0);
        assert!(s.latency.is_none());
    }
}
