//! Turning long time series into what a plot needs: runs of finite samples (a gap breaks the line), thinned
//! to at most a few points per pixel column while keeping every peak (minimum and maximum per bucket).

/// Buckets across the whole time span of a panel (about one per pixel column of the plot area).
pub const BUCKETS: usize = 480;

/// Splits `(t, v)` into runs of finite values, each thinned to the minimum and maximum of every time
/// bucket (`BUCKETS` across `[t_lo, t_hi]`), in time order.
#[must_use]
pub fn line_segments(t: &[f64], v: &[f64], t_lo: f64, t_hi: f64) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    for (a, b) in finite_runs(t, &[v]) {
        out.push(drop_flat_runs(thin(&t[a..b], &v[a..b], t_lo, t_hi)));
    }
    out
}

/// The band `lo ≤ · ≤ hi` as closed polygons (upper edge forwards, lower edge back), one per run of finite
/// samples, thinned per bucket to the band's extreme edges.
#[must_use]
pub fn band_polygons(t: &[f64], lo: &[f64], hi: &[f64], t_lo: f64, t_hi: f64) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    for (a, b) in finite_runs(t, &[lo, hi]) {
        let upper = bucket_extreme(&t[a..b], &hi[a..b], t_lo, t_hi, f64::max);
        let lower = bucket_extreme(&t[a..b], &lo[a..b], t_lo, t_hi, f64::min);
        let mut poly = upper;
        poly.extend(lower.into_iter().rev());
        out.push(poly);
    }
    out
}

/// Drops the inner points of runs of equal values (a constant bound becomes its two ends): the same
/// line with far fewer points.
#[must_use]
pub fn drop_flat_runs(points: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    let n = points.len();
    if n <= 2 {
        return points;
    }
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let inner = i > 0 && i + 1 < n && points[i - 1].1 == points[i].1 && points[i + 1].1 == points[i].1;
        if !inner {
            out.push(points[i]);
        }
    }
    out
}

/// `[a, b)` index ranges where `t` and every series are finite.
fn finite_runs(t: &[f64], series: &[&[f64]]) -> Vec<(usize, usize)> {
    let n = series.iter().map(|s| s.len()).fold(t.len(), usize::min);
    let ok = |i: usize| t[i].is_finite() && series.iter().all(|s| s[i].is_finite());
    let mut runs = Vec::new();
    let mut start = None;
    for i in 0..n {
        match (ok(i), start) {
            (true, None) => start = Some(i),
            (false, Some(a)) => {
                runs.push((a, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(a) = start {
        runs.push((a, n));
    }
    runs
}

fn bucket_of(t: f64, t_lo: f64, t_hi: f64) -> usize {
    let span = (t_hi - t_lo).max(f64::MIN_POSITIVE);
    (((t - t_lo) / span * BUCKETS as f64).floor().max(0.0) as usize).min(BUCKETS - 1)
}

/// Minimum and maximum of each bucket (in their time order), or every sample when few.
fn thin(t: &[f64], v: &[f64], t_lo: f64, t_hi: f64) -> Vec<(f64, f64)> {
    if t.len() <= 2 * BUCKETS {
        return t.iter().copied().zip(v.iter().copied()).collect();
    }
    let mut out = Vec::with_capacity(2 * BUCKETS + 2);
    let mut i = 0;
    while i < t.len() {
        let b = bucket_of(t[i], t_lo, t_hi);
        let (mut lo, mut hi) = (i, i);
        let mut j = i + 1;
        while j < t.len() && bucket_of(t[j], t_lo, t_hi) == b {
            if v[j] < v[lo] {
                lo = j;
            }
            if v[j] > v[hi] {
                hi = j;
            }
            j += 1;
        }
        let (first, second) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        out.push((t[first], v[first]));
        if second != first {
            out.push((t[second], v[second]));
        }
        i = j;
    }
    out
}

/// One point per bucket: the bucket's mean time and the `pick` (max or min) of its values.
fn bucket_extreme(t: &[f64], v: &[f64], t_lo: f64, t_hi: f64, pick: fn(f64, f64) -> f64) -> Vec<(f64, f64)> {
    if t.len() <= 2 * BUCKETS {
        return t.iter().copied().zip(v.iter().copied()).collect();
    }
    let mut out = Vec::with_capacity(BUCKETS + 1);
    let mut i = 0;
    while i < t.len() {
        let b = bucket_of(t[i], t_lo, t_hi);
        let (mut value, mut t_sum, mut count) = (v[i], t[i], 1.0);
        let mut j = i + 1;
        while j < t.len() && bucket_of(t[j], t_lo, t_hi) == b {
            value = pick(value, v[j]);
            t_sum += t[j];
            count += 1.0;
            j += 1;
        }
        out.push((t_sum / count, value));
        i = j;
    }
    out
}

/// Moving mean over the last `window` finite samples of `num` divided by the matching sum of `den` (NaN
/// `num` skipped), and the summed `den` of each window (for its χ² bounds).
#[must_use]
pub fn moving_ratio(num: &[f64], den: &[f64], window: usize) -> (Vec<f64>, Vec<f64>) {
    let window = window.max(1);
    let n = num.len().min(den.len());
    let (mut s_num, mut s_den) = (0.0, 0.0);
    let (mut mean, mut dof) = (Vec::with_capacity(n), Vec::with_capacity(n));
    let ok = |i: usize| num[i].is_finite() && den[i].is_finite() && den[i] > 0.0;
    for i in 0..n {
        if ok(i) {
            s_num += num[i];
            s_den += den[i];
        }
        if i >= window && ok(i - window) {
            s_num -= num[i - window];
            s_den -= den[i - window];
        }
        // Sums of a window restarted from scratch now and then, so that cancellation never piles up.
        if i % 4096 == 4095 {
            let a = (i + 1).saturating_sub(window);
            s_num = (a..=i).filter(|&k| ok(k)).map(|k| num[k]).sum();
            s_den = (a..=i).filter(|&k| ok(k)).map(|k| den[k]).sum();
        }
        let full = i + 1 >= window;
        if full && s_den > 0.5 {
            mean.push(s_num / s_den);
            dof.push(s_den);
        } else {
            mean.push(f64::NAN);
            dof.push(f64::NAN);
        }
    }
    (mean, dof)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_split_lines_and_peaks_survive_thinning() {
        let n = 10_000;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 1e-3).collect();
        let mut v: Vec<f64> = t.iter().map(|t| t.sin()).collect();
        v[5000] = f64::NAN;
        v[7000] = 50.0;
        let segs = line_segments(&t, &v, 0.0, 10.0);
        assert_eq!(segs.len(), 2);
        assert!(segs.iter().map(Vec::len).sum::<usize>() <= 2 * BUCKETS + 4);
        assert!(segs[1].iter().any(|p| p.1 == 50.0), "the peak is kept");
        assert!(segs.iter().all(|s| s.windows(2).all(|w| w[0].0 <= w[1].0)), "time order");
    }

    #[test]
    fn flat_runs_keep_their_ends() {
        let p = vec![(0.0, 1.0), (1.0, 1.0), (2.0, 1.0), (3.0, 2.0), (4.0, 2.0)];
        assert_eq!(drop_flat_runs(p), vec![(0.0, 1.0), (2.0, 1.0), (3.0, 2.0), (4.0, 2.0)]);
    }

    #[test]
    fn band_polygon_goes_out_along_the_top_and_back_along_the_bottom() {
        let t = [0.0, 1.0, 2.0];
        let p = band_polygons(&t, &[-1.0, -2.0, -1.0], &[1.0, 2.0, 1.0], 0.0, 2.0);
        assert_eq!(p, vec![vec![(0.0, 1.0), (1.0, 2.0), (2.0, 1.0), (2.0, -1.0), (1.0, -2.0), (0.0, -1.0)]]);
    }

    #[test]
    fn moving_ratio_is_the_windowed_mean_per_row() {
        let num = [2.0, 4.0, f64::NAN, 6.0];
        let den = [1.0, 1.0, 1.0, 2.0];
        let (m, dof) = moving_ratio(&num, &den, 2);
        assert!(m[0].is_nan());
        assert_eq!(m[1], 3.0);
        assert_eq!((m[2], dof[2]), (4.0, 1.0));
        assert_eq!((m[3], dof[3]), (3.0, 2.0));
    }
}
