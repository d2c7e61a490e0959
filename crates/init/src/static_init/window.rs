//! Finding the first window of samples in which every IMU is at rest.

use std::ops::Range;

use kinefuse_model::Vec3;

use super::*;

pub(super) fn describe_candidate(best: &Option<WindowCandidate>, quietest: &Option<(usize, f64)>) -> String {
    match best {
        Some(c) => format!(
            "best candidate: samples {}..{} (t = {:.4} s, {:.4} s long, largest gyro norm {:.4} rad/s, largest \
             accel-norm spread {:.4} m/s^2)",
            c.range.start, c.range.end, c.start_s, c.duration_s, c.max_gyro_norm_radps, c.max_accel_spread_mps2
        ),
        None => match quietest {
            Some((i, w)) => format!(
                "no sample had every gyro norm below the threshold (quietest: sample {i}, largest gyro norm {w:.4} rad/s)"
            ),
            None => "no sample had finite gyro and accelerometer values".to_string(),
        },
    }
}

/// A window of samples considered by [`detect_static_window`].
#[derive(Clone, Debug, PartialEq)]
pub struct WindowCandidate {
    /// Sample index range (end exclusive).
    pub range: Range<usize>,
    /// Time of the first sample, s.
    pub start_s: f64,
    /// `t[end − 1] − t[start]`, s.
    pub duration_s: f64,
    /// Largest gyro norm of any IMU in the window, rad/s.
    pub max_gyro_norm_radps: f64,
    /// Largest `max ‖a‖ − min ‖a‖` of any IMU in the window, m/s².
    pub max_accel_spread_mps2: f64,
}

/// Finds the first static window with the default accelerometer band [`DEFAULT_ACCEL_BAND_MPS2`]; see
/// [`detect_static_window_with_band`] for the rule.
pub fn detect_static_window<G: AsRef<[Vec3]>, A: AsRef<[Vec3]>>(
    times_s: &[f64],
    gyro_radps: &[G],
    accel_mps2: &[A],
    threshold_radps: f64,
    min_duration_s: f64,
) -> Result<Range<usize>, StaticInitError> {
    detect_static_window_with_band(
        times_s,
        gyro_radps,
        accel_mps2,
        threshold_radps,
        min_duration_s,
        DEFAULT_ACCEL_BAND_MPS2,
    )
}

/// Finds the first static window in synchronised IMU recordings and returns its sample index range (end
/// exclusive).
///
/// `times_s[i]` is the time of sample `i` (s, non-decreasing); `gyro_radps[k][i]` and `accel_mps2[k][i]` are
/// IMU `k`'s angular velocity (rad/s) and specific force (m/s²) at sample `i`, in any sensor axes.
///
/// **Rule.** A window `[s, e)` is static when
/// 1. at every sample of the window, every IMU's gyro norm is finite and strictly below `threshold_radps`
///    (the gyro bias counts: choose the threshold above the largest bias norm), and every accelerometer
///    sample is finite;
/// 2. for every IMU, `max ‖a‖ − min ‖a‖` over the window is at most `accel_band_mps2` (catches translations
///    without rotation);
/// 3. `times_s[e − 1] − times_s[s] ≥ min_duration_s`.
///
/// The window returned starts at the earliest `s` for which such a window exists and is extended as far as
/// the rule allows (more samples give a better mean).
///
/// Errors: [`StaticInitError::InvalidInput`] for inconsistent lengths, no IMU, non-finite or decreasing
/// times or non-positive thresholds; [`StaticInitError::NoStaticWindow`] (naming the thresholds and the
/// longest too-short candidate) when no window qualifies.
pub fn detect_static_window_with_band<G: AsRef<[Vec3]>, A: AsRef<[Vec3]>>(
    times_s: &[f64],
    gyro_radps: &[G],
    accel_mps2: &[A],
    threshold_radps: f64,
    min_duration_s: f64,
    accel_band_mps2: f64,
) -> Result<Range<usize>, StaticInitError> {
    let n = times_s.len();
    let m = gyro_radps.len();
    check_window_series(times_s, gyro_radps, accel_mps2)?;
    check_window_thresholds(threshold_radps, min_duration_s, accel_band_mps2)?;
    let max_gyro = max_gyro_norms(n, gyro_radps, accel_mps2);
    let acc_norm = |k: usize, i: usize| accel_mps2[k].as_ref()[i].norm();

    let quietest = quietest_sample(&max_gyro);

    // Sliding window [s, i] with per-IMU monotone deques of accel norms (min and max).
    let mut mins: Vec<std::collections::VecDeque<usize>> = vec![Default::default(); m];
    let mut maxs: Vec<std::collections::VecDeque<usize>> = vec![Default::default(); m];
    let mut best: Option<WindowCandidate> = None;
    let mut s = 0usize;
    let mut found = false;
    let candidate =
        |s: usize, e: usize, mins: &[std::collections::VecDeque<usize>], maxs: &[std::collections::VecDeque<usize>]| {
            let spread = (0..m)
                .map(|k| match (mins[k].front(), maxs[k].front()) {
                    (Some(&lo), Some(&hi)) => acc_norm(k, hi) - acc_norm(k, lo),
                    _ => 0.0,
                })
                .fold(0.0, f64::max);
            WindowCandidate {
                range: s..e,
                start_s: times_s[s],
                duration_s: times_s[e - 1] - times_s[s],
                max_gyro_norm_radps: max_gyro[s..e].iter().copied().fold(0.0, f64::max),
                max_accel_spread_mps2: spread,
            }
        };
    for i in 0..n {
        if !(max_gyro[i] < threshold_radps) {
            if found {
                return Ok(s..i);
            }
            for k in 0..m {
                mins[k].clear();
                maxs[k].clear();
            }
            s = i + 1;
            continue;
        }
        for k in 0..m {
            let a = acc_norm(k, i);
            while mins[k].back().is_some_and(|&j| acc_norm(k, j) >= a) {
                mins[k].pop_back();
            }
            mins[k].push_back(i);
            while maxs[k].back().is_some_and(|&j| acc_norm(k, j) <= a) {
                maxs[k].pop_back();
            }
            maxs[k].push_back(i);
        }
        let spread_ok = |mins: &[std::collections::VecDeque<usize>], maxs: &[std::collections::VecDeque<usize>]| {
            (0..m).all(|k| match (mins[k].front(), maxs[k].front()) {
                (Some(&lo), Some(&hi)) => acc_norm(k, hi) - acc_norm(k, lo) <= accel_band_mps2,
                _ => true,
            })
        };
        if !spread_ok(&mins, &maxs) {
            if found {
                return Ok(s..i);
            }
            while !spread_ok(&mins, &maxs) {
                s += 1;
                for k in 0..m {
                    while mins[k].front().is_some_and(|&j| j < s) {
                        mins[k].pop_front();
                    }
                    while maxs[k].front().is_some_and(|&j| j < s) {
                        maxs[k].pop_front();
                    }
                }
            }
        }
        let c = candidate(s, i + 1, &mins, &maxs);
        if c.duration_s >= min_duration_s {
            found = true;
        }
        if best.as_ref().is_none_or(|b| c.duration_s > b.duration_s) {
            best = Some(c);
        }
    }
    if found {
        return Ok(s..n);
    }
    Err(StaticInitError::NoStaticWindow {
        threshold_radps,
        accel_band_mps2,
        min_duration_s,
        best,
        quietest_sample: quietest,
    })
}

/// The series checks of [`detect_static_window_with_band`]: as many gyro as accelerometer series (at least
/// one), each as long as the times, the times finite and non-decreasing.
pub(super) fn check_window_series<G: AsRef<[Vec3]>, A: AsRef<[Vec3]>>(
    times_s: &[f64],
    gyro_radps: &[G],
    accel_mps2: &[A],
) -> Result<(), StaticInitError> {
    let n = times_s.len();
    let m = gyro_radps.len();
    if m == 0 || accel_mps2.len() != m {
        return Err(StaticInitError::InvalidInput(format!(
            "detect_static_window: need the same non-zero number of gyro and accelerometer series (got {m} and {})",
            accel_mps2.len()
        )));
    }
    for k in 0..m {
        let (g, a) = (gyro_radps[k].as_ref().len(), accel_mps2[k].as_ref().len());
        if g != n || a != n {
            return Err(StaticInitError::InvalidInput(format!(
                "detect_static_window: IMU #{k} has {g} gyro and {a} accelerometer samples, but there are {n} times"
            )));
        }
    }
    if times_s.iter().any(|t| !t.is_finite()) || times_s.windows(2).any(|w| w[1] < w[0]) {
        return Err(StaticInitError::InvalidInput(
            "detect_static_window: times must be finite and non-decreasing".into(),
        ));
    }
    Ok(())
}

/// The threshold checks of [`detect_static_window_with_band`].
pub(super) fn check_window_thresholds(
    threshold_radps: f64,
    min_duration_s: f64,
    accel_band_mps2: f64,
) -> Result<(), StaticInitError> {
    if !(threshold_radps > 0.0) || !(accel_band_mps2 >= 0.0) || !(min_duration_s >= 0.0) {
        return Err(StaticInitError::InvalidInput(format!(
            "detect_static_window: threshold_radps ({threshold_radps}) must be > 0, accel_band_mps2 \
             ({accel_band_mps2}) and min_duration_s ({min_duration_s}) >= 0"
        )));
    }
    Ok(())
}

/// Per-sample largest gyro norm over the IMUs (NaN-safe: non-finite -> infinity) and accel norms.
pub(super) fn max_gyro_norms<G: AsRef<[Vec3]>, A: AsRef<[Vec3]>>(
    n: usize,
    gyro_radps: &[G],
    accel_mps2: &[A],
) -> Vec<f64> {
    let m = gyro_radps.len();
    (0..n)
        .map(|i| {
            (0..m)
                .map(|k| {
                    let w = gyro_radps[k].as_ref()[i].norm();
                    let a = accel_mps2[k].as_ref()[i].norm();
                    if w.is_finite() && a.is_finite() { w } else { f64::INFINITY }
                })
                .fold(0.0, f64::max)
        })
        .collect()
}

/// The sample with the smallest finite largest gyro norm (the first of equals), and that norm.
pub(super) fn quietest_sample(max_gyro: &[f64]) -> Option<(usize, f64)> {
    let mut quietest: Option<(usize, f64)> = None;
    for (i, &w) in max_gyro.iter().enumerate() {
        if w.is_finite() && quietest.is_none_or(|(_, b)| w < b) {
            quietest = Some((i, w));
        }
    }
    quietest
}
