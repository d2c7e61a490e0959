//! Clock offsets between the IMU and the other streams, from the recordings alone.
//!
//! The magnitude of an angular velocity does not depend on the axes it is expressed in, so each gyroscope's
//! `|ω|` can be compared with the angular speed of its segment computed from another stream *without* the
//! IMU's registration: from the markers on the same segment (a least-squares rotation fit per frame) or
//! from the joint encoders and the model's kinematics, differentiated by a least-squares slope over ±25 ms
//! (rounded to whole samples, at least two each side) from symmetric sample pairs only, so it adds no lag
//! of its own even where samples are missing.
//! The lag `d` that maximises the correlation of `|ω_gyro|(t)` with `|ω_ref|(t − d)` is the offset to add to
//! that stream's timestamps (`[time-offset] markers-s` / `joints-s`): positive when the IMU stamps an event
//! later. Per-IMU lags are searched on a grid, refined with a parabola through the peak, and averaged; the
//! spread between IMUs gives the standard error. Reference data is never used.

use kinefuse_config::Built;
use kinefuse_estimator::SensorKind;
use kinefuse_estimator::so3::log_so3;
use kinefuse_model::{Data, FrameIndex, Mat3, ReferenceFrame, Vec3, forward_kinematics_vel, frame_velocity};

use crate::BatchError;
use crate::inputs::Inputs;
use kinefuse_epochs::Window;

/// Search settings.
#[derive(Clone, Copy, Debug)]
pub struct LagSearch {
    /// Largest lag searched, s (both signs).
    pub max_s: f64,
    /// Grid step, s (the peak is refined below it).
    pub step_s: f64,
    /// Smallest peak correlation accepted for an IMU.
    pub min_correlation: f64,
}

impl Default for LagSearch {
    fn default() -> Self {
        Self { max_s: 0.1, step_s: 0.0005, min_correlation: 0.9 }
    }
}

/// Largest `max_s` accepted, s: the configs refuse offsets beyond 1 s (a unit mistake or another recording).
pub const MAX_SEARCH_S: f64 = 1.0;

impl LagSearch {
    /// Checks the settings (`step_s < max_s ≤ 1 s`, finite, correlation in (0, 1]).
    pub fn validate(&self) -> Result<(), String> {
        if !(self.step_s.is_finite() && self.step_s > 0.0) {
            return Err(format!("time-offset search step {} s must be positive", self.step_s));
        }
        if !(self.max_s.is_finite() && self.max_s > self.step_s && self.max_s <= MAX_SEARCH_S) {
            return Err(format!(
                "largest time offset searched {} s must be above the step ({} s) and at most {MAX_SEARCH_S} s (seconds, not ms)",
                self.max_s, self.step_s
            ));
        }
        if !(self.min_correlation > 0.0 && self.min_correlation <= 1.0) {
            return Err(format!("minimum correlation {} must be in (0, 1]", self.min_correlation));
        }
        Ok(())
    }
}

/// One IMU's lag.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ImuLag {
    /// `[[imu]]` name.
    pub imu: String,
    /// Lag to add to the other stream's timestamps, s.
    pub lag_s: f64,
    /// Correlation at the peak.
    pub correlation: f64,
    /// IMU samples compared at the peak.
    pub samples: usize,
}

/// The offset of one stream.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct StreamOffset {
    /// IMUs that gave a lag.
    pub per_imu: Vec<ImuLag>,
    /// IMUs that did not, and why.
    pub skipped: Vec<(String, String)>,
    /// Mean of the per-IMU lags, s (`None` if no IMU gave one).
    pub offset_s: Option<f64>,
    /// Standard error of the mean, s (two or more IMUs).
    pub sigma_s: Option<f64>,
}

/// A sampled scalar signal with NaN for missing samples.
struct Signal {
    t_s: Vec<f64>,
    v: Vec<f64>,
}

impl Signal {
    /// Linear interpolation at `t` between two finite neighbours at most `max_gap_s` apart.
    fn at(&self, t: f64, max_gap_s: f64) -> Option<f64> {
        let i = self.t_s.partition_point(|&x| x <= t);
        if i == 0 || i >= self.t_s.len() {
            return None;
        }
        let (t0, t1, v0, v1) = (self.t_s[i - 1], self.t_s[i], self.v[i - 1], self.v[i]);
        if !(v0.is_finite() && v1.is_finite()) || t1 - t0 > max_gap_s {
            return None;
        }
        Some(v0 + (v1 - v0) * (t - t0) / (t1 - t0))
    }
}

/// Median sample interval of a time column, s (NaN for fewer than two samples).
fn median_step_s(t_s: &[f64]) -> f64 {
    let mut d: Vec<f64> = t_s.windows(2).map(|w| w[1] - w[0]).collect();
    if d.is_empty() {
        return f64::NAN;
    }
    d.sort_by(f64::total_cmp);
    d[d.len() / 2]
}

/// Pearson correlation of `gyro(t)` with `reference(t − lag)` over the samples where both exist.
fn correlation(gyro: &Signal, reference: &Signal, lag_s: f64, max_gap_s: f64) -> (f64, usize) {
    let (mut n, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0usize, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (&t, &x) in gyro.t_s.iter().zip(&gyro.v) {
        if !x.is_finite() {
            continue;
        }
        let Some(y) = reference.at(t - lag_s, max_gap_s) else { continue };
        n += 1;
        sx += x;
        sy += y;
        sxx += x * x;
        syy += y * y;
        sxy += x * y;
    }
    if n < 3 {
        return (f64::NAN, n);
    }
    let nf = n as f64;
    let cov = sxy - sx * sy / nf;
    let vx = sxx - sx * sx / nf;
    let vy = syy - sy * sy / nf;
    if vx <= 0.0 || vy <= 0.0 {
        return (f64::NAN, n);
    }
    (cov / (vx * vy).sqrt(), n)
}

/// The lag maximising the correlation, or why there is none.
fn best_lag(gyro: &Signal, reference: &Signal, search: &LagSearch) -> Result<(f64, f64, usize), String> {
    search.validate()?;
    let step = search.step_s;
    let max_gap = 3.0 * median_step_s(&reference.t_s);
    let k_max = (search.max_s / step).round() as i64;
    let grid: Vec<(f64, f64, usize)> = (-k_max..=k_max)
        .map(|k| {
            let d = k as f64 * step;
            let (c, n) = correlation(gyro, reference, d, max_gap);
            (d, c, n)
        })
        .collect();
    let (i, &(d, c, n)) = grid
        .iter()
        .enumerate()
        .filter(|(_, g)| g.1.is_finite())
        .max_by(|a, b| a.1.1.total_cmp(&b.1.1))
        .ok_or("no overlap between the two signals (or no motion)")?;
    // A peak at the grid's end, or beside lags with no correlation (too little overlap there), is not a
    // maximum that was bracketed.
    if i == 0 || i + 1 == grid.len() || !grid[i - 1].1.is_finite() || !grid[i + 1].1.is_finite() {
        return Err(format!("the correlation peaks at the search limit ({d:+.4} s); widen the search"));
    }
    if c < search.min_correlation {
        return Err(format!("peak correlation {c:.3} is below {} (too little motion?)", search.min_correlation));
    }
    // Parabola through the peak and its neighbours.
    let (cm, cp) = (grid[i - 1].1, grid[i + 1].1);
    let den = cm - 2.0 * c + cp;
    let shift = if den < 0.0 { 0.5 * (cm - cp) / den } else { 0.0 };
    Ok((d + shift.clamp(-0.5, 0.5) * step, c, n))
}

/// `|ω|` of every configured gyroscope inside `window`: `(imu name, frame, signal)`; IMUs without one go to
/// `skipped` with the reason.
fn gyro_speeds(
    built: &Built,
    inputs: &Inputs,
    window: Window,
    skipped: &mut Vec<(String, String)>,
) -> Vec<(String, FrameIndex, Signal)> {
    let rec = &inputs.imu;
    let mut out = Vec::new();
    for (name, gi, _) in &built.imus {
        let Some(gi) = gi else {
            skipped.push((name.clone(), "no gyroscope configured".into()));
            continue;
        };
        let SensorKind::Gyroscope { frame } = built.setup.sensors[*gi].kind else { continue };
        let Some(ch) = rec.imus.iter().find(|c| &c.name == name) else {
            skipped.push((name.clone(), format!("not in {}", inputs.imu_path.display())));
            continue;
        };
        let (mut t, mut v) = (Vec::new(), Vec::new());
        for (row, &ts) in rec.time_s.iter().enumerate() {
            if window.contains(ts) {
                t.push(ts);
                let g = ch.gyro_radps[row];
                v.push(Vec3::new(g[0], g[1], g[2]).norm());
            }
        }
        out.push((name.clone(), frame, Signal { t_s: t, v }));
    }
    out
}

fn combine(mut per: StreamOffset) -> StreamOffset {
    let n = per.per_imu.len();
    if n > 0 {
        let mean = per.per_imu.iter().map(|l| l.lag_s).sum::<f64>() / n as f64;
        per.offset_s = Some(mean);
        if n >= 2 {
            let var = per.per_imu.iter().map(|l| (l.lag_s - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            per.sigma_s = Some((var / n as f64).sqrt());
        }
    }
    per
}

/// Rotation `R` minimising `Σ |R (b_i − b̄) − (w_i − w̄)|²` (Kabsch), or `None` for fewer than three
/// points or a near-collinear set (second singular value of the body spread below 1 cm²).
fn fit_rotation(body: &[Vec3], world: &[Vec3]) -> Option<Mat3> {
    if body.len() < 3 {
        return None;
    }
    let nb = body.len() as f64;
    let bc = body.iter().sum::<Vec3>() / nb;
    let wc = world.iter().sum::<Vec3>() / nb;
    let mut h = Mat3::zeros();
    let mut spread = Mat3::zeros();
    for (b, w) in body.iter().zip(world) {
        h += (b - bc) * (w - wc).transpose();
        spread += (b - bc) * (b - bc).transpose();
    }
    let e = spread.symmetric_eigenvalues();
    let mut ev = [e[0], e[1], e[2]];
    ev.sort_by(f64::total_cmp);
    if !(ev[1] >= 1e-4) {
        return None;
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let v = vt.transpose();
    let d = (v * u.transpose()).determinant().signum();
    Some(v * Mat3::from_diagonal(&Vec3::new(1.0, 1.0, d)) * u.transpose())
}

/// Least-squares slope at sample `i` of increments `inc(j)` (value at `j` minus value at `i`, `None` =
/// missing) over the pairs `i ± k`, `k ∈ 1..=half`, where both samples exist: `Σ Δt inc / Σ Δt²`. A
/// first-derivative Savitzky–Golay filter; using only complete pairs keeps it zero phase (no lag of its own)
/// and exact for a quadratic on a uniform grid when samples are missing. Needs two pairs.
fn slope<V>(t_s: &[f64], i: usize, half: usize, mut inc: impl FnMut(usize) -> Option<V>) -> Option<V>
where
    V: std::ops::Mul<f64, Output = V> + std::ops::Add<Output = V>,
{
    let (mut acc, mut den, mut pairs) = (None::<V>, 0.0, 0);
    for k in 1..=half {
        let (Some(a), b) = (i.checked_sub(k), i + k) else { break };
        if b >= t_s.len() {
            break;
        }
        let (Some(va), Some(vb)) = (inc(a), inc(b)) else { continue };
        let (da, db) = (t_s[a] - t_s[i], t_s[b] - t_s[i]);
        den += da * da + db * db;
        let term = va * da + vb * db;
        acc = Some(match acc {
            None => term,
            Some(x) => x + term,
        });
        pairs += 1;
    }
    (pairs >= 2 && den > 0.0).then(|| acc.map(|a| a * (1.0 / den))).flatten()
}

/// Angular speed from rotations sampled at `t_s` (`None` = not available): the least-squares slope of the
/// body-frame increments `log(R_iᵀ R_{i+k})` over `±half` samples.
fn speed_from_rotations(t_s: &[f64], r: &[Option<Mat3>], half: usize) -> Signal {
    let v = (0..t_s.len())
        .map(|i| {
            let Some(ri) = &r[i] else { return f64::NAN };
            slope(t_s, i, half, |j| r[j].as_ref().map(|rj| log_so3(&(ri.transpose() * rj))))
                .map_or(f64::NAN, |w: Vec3| w.norm())
        })
        .collect();
    Signal { t_s: t_s.to_vec(), v }
}

/// Samples each side of the ±25 ms differentiation window at `step_s` (rounded; at least 2).
fn half_window(step_s: f64) -> usize {
    ((0.025 / step_s).round() as usize).max(2)
}

/// The offset to add to marker timestamps (`[time-offset] markers-s`), `None` without markers in the config
/// and the data.
pub fn marker_offset(
    built: &Built,
    inputs: &Inputs,
    window: Window,
    search: &LagSearch,
) -> Result<Option<StreamOffset>, BatchError> {
    let Some(trial) = &inputs.markers else { return Ok(None) };
    if built.markers.is_empty() {
        return Ok(None);
    }
    let model = &built.setup.model;
    // (column in the trial, parent joint, position in the parent joint frame).
    let mut cols = Vec::new();
    for (name, s) in &built.markers {
        let SensorKind::Marker { frame, .. } = built.setup.sensors[*s].kind else { continue };
        let Some(k) = trial.marker_index(name) else {
            return Err(BatchError::Data(format!("{}: no marker '{name}'", trial.source.display())));
        };
        let f = &model.frames[frame];
        cols.push((k, f.parent_joint, f.placement.translation));
    }
    crate::epochs::check_increasing(&inputs.imu_path.display().to_string(), &inputs.imu.time_s)?;
    crate::epochs::check_increasing(&trial.source.display().to_string(), &trial.time_s)?;
    let step = median_step_s(&trial.time_s);
    if !(step > 0.0) {
        return Err(BatchError::Data(format!("{}: fewer than two marker frames", trial.source.display())));
    }
    let mut out = StreamOffset::default();
    let (mut b, mut w) = (Vec::new(), Vec::new());
    for (imu, frame, gyro) in gyro_speeds(built, inputs, window, &mut out.skipped) {
        let body_joint = model.frames[frame].parent_joint;
        let on_body: Vec<_> = cols.iter().filter(|c| c.1 == body_joint).collect();
        if on_body.len() < 3 {
            out.skipped.push((imu, format!("{} marker(s) on its segment (3 needed)", on_body.len())));
            continue;
        }
        let mut rotations: Vec<Option<Mat3>> = Vec::with_capacity(trial.positions_m.len());
        for frame_pos in &trial.positions_m {
            b.clear();
            w.clear();
            for (k, _, p) in &on_body {
                let m = frame_pos[*k];
                if m.iter().all(|v| v.is_finite()) {
                    b.push(*p);
                    w.push(Vec3::new(m[0], m[1], m[2]));
                }
            }
            rotations.push(fit_rotation(&b, &w));
        }
        let reference = speed_from_rotations(&trial.time_s, &rotations, half_window(step));
        match best_lag(&gyro, &reference, search) {
            Ok((lag_s, correlation, samples)) => out.per_imu.push(ImuLag { imu, lag_s, correlation, samples }),
            Err(why) => out.skipped.push((imu, why)),
        }
    }
    Ok(Some(combine(out)))
}

/// The offset to add to encoder timestamps (`[time-offset] joints-s`), from the encoder angles through the
/// model; `None` without encoders in the config and the data. An IMU is used when every joint that moves
/// its segment has an encoder.
pub fn joint_offset(
    built: &Built,
    inputs: &Inputs,
    window: Window,
    search: &LagSearch,
) -> Result<Option<StreamOffset>, BatchError> {
    let Some(table) = &inputs.encoders else { return Ok(None) };
    let model = &built.setup.model;
    // Velocity index → encoder column.
    let mut enc: Vec<Option<&[f64]>> = vec![None; model.nv];
    for (column, s) in &built.joint_sensors {
        if let SensorKind::Encoder { joint } = built.setup.sensors[*s].kind {
            enc[joint] = Some(table.require(column)?);
        }
    }
    if enc.iter().all(Option::is_none) {
        return Ok(None);
    }
    let t = table.time()?.to_vec();
    crate::epochs::check_increasing(&inputs.imu_path.display().to_string(), &inputs.imu.time_s)?;
    crate::epochs::check_increasing(&table.source.display().to_string(), &t)?;
    let step = median_step_s(&t);
    if !(step > 0.0) {
        return Err(BatchError::Data(format!("{}: fewer than two encoder rows", table.source.display())));
    }
    let half = half_window(step);
    let mut data = Data::new(model);
    let mut out = StreamOffset::default();
    for (imu, frame, gyro) in gyro_speeds(built, inputs, window, &mut out.skipped) {
        let body_joint = model.frames[frame].parent_joint;
        let support = &model.supports[body_joint];
        if model.nq != model.nv {
            out.skipped.push((imu, "the model has multi-variable joints (encoders are per angle)".into()));
            continue;
        }
        if let Some(&j) = support.iter().find(|&&j| enc[model.idx_v[j]].is_none()) {
            out.skipped.push((imu, format!("joint '{}' moves its segment and has no encoder", model.joint_names[j])));
            continue;
        }
        let mut v = vec![f64::NAN; t.len()];
        let mut q = vec![0.0; model.nq];
        let mut qd = vec![0.0; model.nv];
        for i in 0..t.len() {
            let mut ok = true;
            for &j in support {
                let iv = model.idx_v[j];
                let Some(c) = enc[iv] else { continue };
                q[iv] = c[i];
                let rate = slope(&t, i, half, |k| Some(c[k] - c[i]).filter(|d| d.is_finite()));
                qd[iv] = rate.unwrap_or(f64::NAN);
                ok &= q[iv].is_finite() && qd[iv].is_finite();
            }
            if !ok {
                continue;
            }
            let model_err = |e: kinefuse_model::ModelError| BatchError::Data(format!("time offset: {e}"));
            forward_kinematics_vel(model, &mut data, &q, &qd).map_err(model_err)?;
            v[i] = frame_velocity(model, &data, frame, ReferenceFrame::Local).map_err(model_err)?.angular.norm();
        }
        let reference = Signal { t_s: t.clone(), v };
        match best_lag(&gyro, &reference, search) {
            Ok((lag_s, correlation, samples)) => out.per_imu.push(ImuLag { imu, lag_s, correlation, samples }),
            Err(why) => out.skipped.push((imu, why)),
        }
    }
    Ok(Some(combine(out)))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn sig(t: &[f64], f: impl Fn(f64) -> f64) -> Signal {
        Signal { t_s: t.to_vec(), v: t.iter().map(|&t| f(t)).collect() }
    }

    #[test]
    fn a_known_lag_between_differently_sampled_signals_is_found_below_the_grid_step() {
        let f = |t: f64| (2.0 * t).sin().abs() * 3.0 + 0.3 * (7.0 * t).cos();
        let tg: Vec<f64> = (0..1200).map(|k| k as f64 / 128.0).collect();
        let tr: Vec<f64> = (0..4000).map(|k| k as f64 / 400.0 - 0.5).collect();
        for d in [0.0073, -0.0121, 0.0] {
            // gyro(t) = reference(t − d): the gyro stamps events d later.
            let gyro = sig(&tg, |t| f(t - d));
            let reference = sig(&tr, f);
            let (lag, c, n) = best_lag(&gyro, &reference, &LagSearch { step_s: 0.002, ..LagSearch::default() })
                .unwrap_or_else(|e| panic!("{e}"));
            assert!((lag - d).abs() < 3e-4, "lag {lag} for {d}");
            assert!(c > 0.999 && n > 1000, "{c} {n}");
        }
    }

    #[test]
    fn no_motion_and_a_peak_at_the_limit_are_reported_not_guessed() {
        let tg: Vec<f64> = (0..500).map(|k| k as f64 / 100.0).collect();
        let flat = sig(&tg, |_| 1.0);
        let e = best_lag(&flat, &flat, &LagSearch::default()).unwrap_err();
        assert_eq!(e, "no overlap between the two signals (or no motion)");
        // Overlap only near one end of the search: the peak there is not bracketed.
        let short: Vec<f64> = (0..40).map(|k| 10.0 + k as f64 / 100.0).collect();
        let f = |t: f64| (3.0 * t).sin();
        let e = best_lag(&sig(&short, f), &sig(&tg, f), &LagSearch::default()).unwrap_err();
        assert!(e.contains("no overlap") || e.contains("search limit"), "{e}");
        let gyro = sig(&tg, |t| f(t - 0.3));
        let e = best_lag(&gyro, &sig(&tg, f), &LagSearch::default()).unwrap_err();
        assert!(e.contains("search limit"), "{e}");
    }

    #[test]
    fn the_rotation_fit_recovers_a_rotation_and_refuses_collinear_markers() {
        let r = kinefuse_estimator::so3::exp_so3(&Vec3::new(0.3, -1.1, 0.7));
        let body = [Vec3::new(0.1, 0.0, 0.0), Vec3::new(0.0, 0.2, 0.0), Vec3::new(0.0, 0.0, 0.15), Vec3::zeros()];
        let world: Vec<Vec3> = body.iter().map(|b| r * b + Vec3::new(1.0, 2.0, 3.0)).collect();
        let fit = fit_rotation(&body, &world).unwrap_or_else(|| panic!("no fit"));
        assert!((fit - r).norm() < 1e-12);
        let line = [Vec3::zeros(), Vec3::new(0.1, 0.0, 0.0), Vec3::new(0.2, 0.0, 0.0)];
        let wl: Vec<Vec3> = line.iter().map(|b| r * b).collect();
        assert!(fit_rotation(&line, &wl).is_none());
    }

    #[test]
    fn the_mean_and_its_standard_error_combine_the_imus() {
        let lag = |l: f64| ImuLag { imu: "a".into(), lag_s: l, correlation: 1.0, samples: 10 };
        let c = combine(StreamOffset { per_imu: vec![lag(0.006), lag(0.008)], ..StreamOffset::default() });
        assert!((c.offset_s.unwrap_or(0.0) - 0.007).abs() < 1e-15);
        assert!((c.sigma_s.unwrap_or(0.0) - 0.001).abs() < 1e-12);
        let one = combine(StreamOffset { per_imu: vec![lag(0.006)], ..StreamOffset::default() });
        assert_eq!((one.offset_s, one.sigma_s), (Some(0.006), None));
    }

    #[test]
    fn the_slope_has_no_lag_of_its_own_when_samples_are_missing() {
        // A quadratic sampled at 100 Hz with holes on one side only: the slope is still exact.
        let t: Vec<f64> = (0..41).map(|k| k as f64 * 0.01).collect();
        let f = |t: f64| 2.0 * t * t - 3.0 * t + 1.0;
        let i = 20;
        let missing = [17usize, 18, 24];
        let d = slope(&t, i, 5, |j| (!missing.contains(&j)).then(|| f(t[j]) - f(t[i]))).unwrap();
        assert!((d - (4.0 * t[i] - 3.0)).abs() < 1e-9, "{d}");
        // Fewer than two complete pairs: no slope.
        assert!(slope(&t, i, 5, |j| (j == 19 || j == 21).then_some(0.0)).is_none());
        assert!(slope(&t, 1, 5, |j| Some(t[j] - t[1])).is_none());
    }

    #[test]
    fn search_settings_outside_their_range_are_refused() {
        for bad in [
            LagSearch { max_s: f64::NAN, ..LagSearch::default() },
            LagSearch { max_s: f64::INFINITY, ..LagSearch::default() },
            LagSearch { max_s: 5.0, ..LagSearch::default() },
            LagSearch { max_s: 0.0004, ..LagSearch::default() },
            LagSearch { step_s: 0.0, ..LagSearch::default() },
            LagSearch { min_correlation: 1.5, ..LagSearch::default() },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
        assert!(LagSearch::default().validate().is_ok());
    }
}
