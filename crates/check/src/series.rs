//! Time columns: order, sample period, gaps (shared by every stream).

use crate::report::{Finding, Report, Severity};

/// A gap is an interval longer than this many sample periods.
pub(crate) const GAP_PERIODS: f64 = 1.5;

/// Which stream a time column belongs to (selects the symptoms).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Stream {
    /// IMU samples: the filter's epochs.
    Imu,
    /// Marker frames.
    Markers,
    /// Encoder / joint-torque rows.
    Joints,
    /// A reference (truth) file.
    Reference,
}

impl Stream {
    fn order_symptom(self) -> &'static str {
        match self {
            Stream::Reference => {
                "the reference is interpolated as if sorted: the RMSDs (and q0 with q-from-truth) use wrong values \
                 around these rows"
            }
            _ => {
                "`kinefuse estimate` stops at this sample (\"time must increase strictly\"); the live estimator \
                 drops every out-of-order or repeated sample and counts it as an input fault"
            }
        }
    }

    fn gap_symptom(self) -> &'static str {
        match self {
            Stream::Imu => {
                "each gap is bridged by prediction alone: the angles follow the dynamics with the torques held, \
                 the standard deviations (sd_q_*, sd_tau_* in states.csv) grow, and at fast motion the filter can \
                 lose track after a long gap"
            }
            Stream::Markers | Stream::Joints => {
                "nothing corrects the IMU-driven estimate during the gaps: the drift the markers or encoders \
                 should remove accumulates there"
            }
            Stream::Reference => "the RMSD skips the epochs next to a missing reference sample",
        }
    }
}

/// How messages name sample `i` of a column.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Rows<'a> {
    /// A CSV table: data row `i + 1`, file line `i + 2` (header on line 1).
    Csv,
    /// Data row `i + 1` (no line numbers known).
    Plain,
    /// TRC frames: the `Frame#` of each row.
    Frames(&'a [u64]),
}

impl Rows<'_> {
    fn name(self, i: usize) -> String {
        match self {
            Rows::Csv => format!("data row {} (line {})", i + 1, i + 2),
            Rows::Plain => format!("data row {}", i + 1),
            Rows::Frames(f) => match f.get(i) {
                Some(fr) => format!("frame {fr} (data row {})", i + 1),
                None => format!("data row {}", i + 1),
            },
        }
    }
}

/// The sampling of a time column.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct TimeBase {
    /// Samples.
    pub n: usize,
    /// First time, s.
    pub first_s: f64,
    /// Last time, s.
    pub last_s: f64,
    /// Median positive interval, s.
    pub period_s: f64,
}

impl TimeBase {
    /// Sample rate, Hz.
    pub fn rate_hz(&self) -> f64 {
        1.0 / self.period_s
    }

    /// `1024 samples at 128.0 Hz, t = 0.007–7.99 s`.
    pub fn describe(&self) -> String {
        format!("{} samples at {:.1} Hz, t = {:.3}–{:.3} s", self.n, self.rate_hz(), self.first_s, self.last_s)
    }
}

/// Median of the strictly positive intervals of `t`.
pub(crate) fn median_period(t: &[f64]) -> Option<f64> {
    let mut d: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).filter(|d| *d > 0.0 && d.is_finite()).collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(d[d.len() / 2])
}

/// Checks that `t` is finite and strictly increasing and reports its gaps; returns its sampling (None when
/// the column has fewer than two usable samples).
pub(crate) fn check_time(
    report: &mut Report,
    place: &str,
    stream: Stream,
    t: &[f64],
    rows: Rows<'_>,
) -> Option<TimeBase> {
    if let Some(i) = t.iter().position(|v| !v.is_finite()) {
        report.push(
            Finding::new(
                Severity::Error,
                "time-order",
                place,
                format!("time is missing or not a number at {}", rows.name(i)),
            )
            .symptom(stream.order_symptom())
            .fix("give every row a time stamp"),
        );
        return None;
    }
    let bad: Vec<usize> = (1..t.len()).filter(|&i| !(t[i] > t[i - 1])).collect();
    if let Some(&i) = bad.first() {
        let how = if t[i] == t[i - 1] { "repeats" } else { "goes back" };
        report.push(
            Finding::new(
                Severity::Error,
                "time-order",
                place,
                format!(
                    "time {how} at {}: t = {} s after t = {} s ({})",
                    rows.name(i),
                    t[i],
                    t[i - 1],
                    if bad.len() == 1 {
                        "the only such row".to_string()
                    } else {
                        format!("{} such rows in all", bad.len())
                    }
                ),
            )
            .symptom(stream.order_symptom())
            .fix("sort the rows by time and remove repeated rows (or fix the clock that stamped them)"),
        );
    }
    let period_s = median_period(t)?;
    let base = TimeBase { n: t.len(), first_s: t[0], last_s: t[t.len() - 1], period_s };
    if bad.is_empty() {
        // Out-of-order rows make spurious "gaps"; they are reported once sorted.
        report_gaps(report, place, stream, t, period_s, rows);
    }
    Some(base)
}

fn report_gaps(report: &mut Report, place: &str, stream: Stream, t: &[f64], period_s: f64, rows: Rows<'_>) {
    let (mut gaps, mut dropped, mut largest) = (0usize, 0usize, (0.0f64, 0usize));
    let mut first = None;
    for i in 1..t.len() {
        let d = t[i] - t[i - 1];
        if d > GAP_PERIODS * period_s {
            gaps += 1;
            dropped += ((d / period_s).round() as usize).saturating_sub(1).max(1);
            first.get_or_insert(i);
            if d > largest.0 {
                largest = (d, i);
            }
        }
    }
    let Some(first) = first else { return };
    report.push(
        Finding::new(
            Severity::Warning,
            "dropped-samples",
            place,
            format!(
                "{dropped} samples missing in {gaps} gap{} of the {:.1} Hz stream; the first before {} \
                 (t = {:.4} s), the longest {:.3} s before t = {:.4} s",
                if gaps == 1 { "" } else { "s" },
                1.0 / period_s,
                rows.name(first),
                t[first],
                largest.0,
                t[largest.1]
            ),
        )
        .symptom(stream.gap_symptom())
        .fix("check the recording for lost packets (USB latency, radio range, a full buffer); re-record or cut the session at the gap"),
    );
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use std::path::Path;

    #[test]
    fn order_and_gaps() {
        let mut r = Report::new(Path::new("c"));
        let t: Vec<f64> = (0..100).map(|i| i as f64 * 0.01).filter(|&x| !(0.3..0.35).contains(&x)).collect();
        let b = check_time(&mut r, "f", Stream::Imu, &t, Rows::Csv).unwrap();
        assert!((b.rate_hz() - 100.0).abs() < 1e-6);
        let f = r.with_code("dropped-samples").next().unwrap();
        assert!(f.message.starts_with("5 samples missing in 1 gap"), "{}", f.message);
        let mut r = Report::new(Path::new("c"));
        let t = [0.0, 0.01, 0.03, 0.02, 0.04];
        check_time(&mut r, "f", Stream::Imu, &t, Rows::Csv);
        let f = r.with_code("time-order").next().unwrap();
        assert!(f.message.contains("data row 4 (line 5)"), "{}", f.message);
    }
}
