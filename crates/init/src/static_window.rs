//! q0 from a static window of the IMU data (`[initial.static]`), without any reference.

use crate::static_init::{
    JointPrior, StaticImu, StaticInitError, StaticInitOptions, detect_static_window_with_band, solve_static_init,
};
use kinefuse_config::{AugmentKind, Built};
use kinefuse_estimator::SensorKind;
use kinefuse_io::ImuRecording;
use kinefuse_model::{FrameIndex, Vec3};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use kinefuse_epochs::Window;

use crate::InitError;

/// A first joint within this angle of vertical is the yaw gauge of `[base-tilt]` (see
/// [`kinefuse_estimator::BaseTilt::yaw_gauge_joints`]).
const YAW_GAUGE_MAX_ANGLE_RAD: f64 = 0.087; // 5°

/// What the static initialisation found (in `summary.json`).
#[derive(Clone, Debug, Serialize)]
pub struct StaticInitReport {
    /// Window used, s.
    pub window_s: [f64; 2],
    /// Samples averaged.
    pub samples: usize,
    /// q0 per joint, rad.
    pub q0_rad: Vec<f64>,
    /// Its standard deviation per joint, rad (the prior's for joints gravity cannot observe).
    pub sd_rad: Vec<f64>,
    /// Per joint: whether gravity observes it (else it kept `[initial] q-rad`).
    pub observable_by_gravity: Vec<bool>,
    /// Per IMU: angle between measured and predicted gravity at q0, degrees (a registration check).
    pub tilt_residual_deg: Vec<(String, f64)>,
}

/// The static solution assumed the model's gravity, but the base tilt θ (prior Σθ, in `p0`) is unknown: q0
/// depends on it, `q0(θ) ≈ q0 + J θ` with `J = ∂q0/∂θ` by central differences of the static solution under
/// gravity tilted by ±1 mrad about each tilt axis. Adds `J Σθ Jᵀ` to the q block of `p0` and `J Σθ` as
/// the q–θ cross-covariance, so the filter knows that q0 moves with the tilt.
fn tilt_sensitivity(
    model: &kinefuse_model::Model,
    tilt: &kinefuse_estimator::BaseTilt,
    imus: &[StaticImu],
    prior: &JointPrior,
    opts: &StaticInitOptions,
    p0: &mut DMatrix<f64>,
) -> Result<(), crate::static_init::StaticInitError> {
    const H: f64 = 1e-3;
    let n = model.nv;
    let mut jac = DMatrix::zeros(n, 2);
    let mut tilted = model.clone();
    for k in 0..2 {
        let mut q = [vec![0.0; n], vec![0.0; n]];
        for (side, sign) in [(0usize, 1.0), (1, -1.0)] {
            tilted.gravity = kinefuse_estimator::so3::exp_so3(&(tilt.axes[k] * (sign * H))) * model.gravity;
            q[side] = solve_static_init(&tilted, imus, prior, opts)?.q0_rad;
        }
        for j in 0..n {
            // Angles near ±π could wrap between the two solutions: take the short way.
            let d = (q[0][j] - q[1][j] + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
                - std::f64::consts::PI;
            jac[(j, k)] = d / (2.0 * H);
        }
    }
    let st = tilt.state;
    let sigma = p0.view((st, st), (2, 2)).into_owned();
    let js = &jac * &sigma;
    let jsj = &js * jac.transpose();
    for i in 0..n {
        for j in 0..n {
            p0[(i, j)] += jsj[(i, j)];
        }
        for k in 0..2 {
            p0[(i, st + k)] = js[(i, k)];
            p0[(st + k, i)] = js[(i, k)];
        }
    }
    Ok(())
}

/// The samples the static rule looks at: those inside the filter window, of every configured IMU with an
/// accelerometer (with its frame), in `built.imus` order.
struct StaticSeries<'a> {
    times: &'a [f64],
    names: Vec<String>,
    frames: Vec<FrameIndex>,
    gyro: Vec<Vec<Vec3>>,
    accel: Vec<Vec<Vec3>>,
}

/// Index range of `rec`'s samples inside the filter window (empty when none).
fn window_rows(rec: &ImuRecording, window: Window) -> std::ops::Range<usize> {
    let first = rec.time_s.iter().position(|t| window.start_s.is_none_or(|s| *t >= s)).unwrap_or(rec.time_s.len());
    let last = rec.time_s.iter().rposition(|t| window.end_s.is_none_or(|e| *t <= e)).map_or(0, |i| i + 1);
    first..last.max(first)
}

fn static_series<'a>(
    built: &Built,
    rec: &'a ImuRecording,
    window: Window,
    err: &dyn Fn(String) -> InitError,
) -> Result<StaticSeries<'a>, InitError> {
    // Samples inside the filter window (and starting before latest-start-s).
    let rows = window_rows(rec, window);
    let (first, last) = (rows.start, rows.end);
    if first >= last {
        return Err(err("no IMU samples inside the filter window".into()));
    }
    let times = &rec.time_s[first..last];
    // Every configured IMU with an accelerometer, with its frame.
    let mut names = Vec::new();
    let mut frames = Vec::new();
    let (mut gyro, mut accel): (Vec<Vec<Vec3>>, Vec<Vec<Vec3>>) = (Vec::new(), Vec::new());
    for (name, _gyro_sensor, ai) in &built.imus {
        let Some(ai) = ai else { continue };
        let SensorKind::Accelerometer { frame } = built.setup.sensors[*ai].kind else { continue };
        let Some(ch) = rec.imu(name) else { return Err(err(format!("IMU '{name}' is not in the data"))) };
        if ch.accel_mps2.len() != rec.time_s.len() {
            return Err(err(format!(
                "IMU '{name}': {} accelerometer samples for {} times",
                ch.accel_mps2.len(),
                rec.time_s.len()
            )));
        }
        let v = |a: &[[f64; 3]]| a[first..last].iter().map(|s| Vec3::new(s[0], s[1], s[2])).collect::<Vec<_>>();
        accel.push(v(&ch.accel_mps2));
        // Without a gyroscope sensor the window rule still needs a rate: use the data's (it is read anyway).
        gyro.push(if ch.gyro_radps.len() == rec.time_s.len() {
            v(&ch.gyro_radps)
        } else {
            vec![Vec3::zeros(); times.len()]
        });
        names.push(name.clone());
        frames.push(frame);
    }
    if names.is_empty() {
        return Err(err("no configured IMU has an accelerometer".into()));
    }
    Ok(StaticSeries { times, names, frames, gyro, accel })
}

/// Whether the static window of a recording that is still growing (the live estimator's buffer) is decided,
/// i.e. whether [`apply_static_init_recording`] on it now gives what it gives on the whole recording.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StaticWindowState {
    /// More samples could still change the window (none has qualified yet, or the qualifying one is still
    /// being extended).
    Pending,
    /// The window (or the error the whole recording would give) is known: apply the static init now.
    Decided,
}

/// Decides, on the samples of a growing recording `rec` (complete rows, time-ordered), whether the first
/// static window of `[initial.static]` is final. `ended`: no more samples will come (the stream ended or
/// passed the window's end).
///
/// The detector ([`detect_static_window_with_band`]) is a forward scan whose decision at sample `i` depends
/// on samples `..=i` only, and which returns at the first sample breaking the rule once a window qualified.
/// So when it returns a window ending before the buffer's last sample, the whole recording gives the same
/// window; it is [`StaticWindowState::Decided`] then, when `ended`, and when the window found (qualified,
/// still growing) starts after `latest-start-s` (the offline error). Errors when no window qualifies and
/// the buffer reaches `min-duration-s` past `latest-start-s`: a window starting before that would have
/// qualified by now, so the offline run fails too (with "no static window" or "starts after
/// latest-start-s").
pub fn static_window_state(
    built: &Built,
    rec: &ImuRecording,
    source: &str,
    window: Window,
    ended: bool,
) -> Result<StaticWindowState, InitError> {
    let Some((rule, _)) = &built.initial.static_window else { return Ok(StaticWindowState::Decided) };
    if ended {
        return Ok(StaticWindowState::Decided);
    }
    if window_rows(rec, window).is_empty() {
        return Ok(StaticWindowState::Pending);
    }
    let err = |m: String| InitError::Data(format!("[initial.static] on {source}: {m}"));
    // Input errors are the whole recording's too: let `apply_static_init_recording` report them.
    let Ok(s) = static_series(built, rec, window, &err) else { return Ok(StaticWindowState::Decided) };
    match detect_static_window_with_band(
        s.times,
        &s.gyro,
        &s.accel,
        rule.gyro_threshold_radps,
        rule.min_duration_s,
        rule.accel_band_mps2,
    ) {
        Ok(r) if r.end < s.times.len() => Ok(StaticWindowState::Decided),
        Ok(r) if rule.latest_start_s.is_some_and(|l| s.times[r.start] > l) => Ok(StaticWindowState::Decided),
        Ok(_) => Ok(StaticWindowState::Pending),
        Err(StaticInitError::NoStaticWindow { .. }) => {
            let newest = s.times[s.times.len() - 1];
            match rule.latest_start_s {
                Some(l) if newest - l >= rule.min_duration_s => Err(InitError::NotAtRest(format!(
                    "[initial.static] on {source}: no static window (every gyro norm < {} rad/s, accelerometer norms \
                     within {} m/s^2, at least {} s long) starts before latest-start-s = {l} s (samples up to {newest} s)",
                    rule.gyro_threshold_radps, rule.accel_band_mps2, rule.min_duration_s
                ))),
                _ => Ok(StaticWindowState::Pending),
            }
        }
        Err(_) => Ok(StaticWindowState::Decided),
    }
}

/// Replaces `x0[..nv]` (and the gyro-bias states, when estimated) from the first static window of the IMU
/// recording `rec` (the offline run's file, or the live estimator's buffer: with the same samples, the same
/// bits), and the q block of `p0` by the static solution's variances; `source` names the recording in the
/// errors. Returns the report and the solver's warnings.
pub fn apply_static_init_recording(
    built: &Built,
    rec: &ImuRecording,
    source: &str,
    window: Window,
    x0: &mut DVector<f64>,
    p0: &mut DMatrix<f64>,
) -> Result<Option<(StaticInitReport, Vec<String>)>, InitError> {
    let Some((rule, prior_sd)) = &built.initial.static_window else { return Ok(None) };
    let model = &built.setup.model;
    let n = model.nv;
    let err = |m: String| InitError::Data(format!("[initial.static] on {source}: {m}"));
    let StaticSeries { times, names, frames, gyro, accel } = static_series(built, rec, window, &err)?;
    let (range, mut warnings) = static_range(rule, source, times, &gyro, &accel, &err)?;
    let mut imus = Vec::new();
    for k in 0..names.len() {
        imus.push(
            StaticImu::from_samples(frames[k], &gyro[k][range.clone()], &accel[k][range.clone()])
                .map_err(|e| err(format!("IMU '{}': {e}", names[k])))?,
        );
    }
    let prior = JointPrior { q_rad: x0.as_slice()[..n].to_vec(), std_rad: prior_sd.clone() };
    let opts = StaticInitOptions {
        force_floor_std_mps2: rule.force_floor_mps2,
        fix_unobservable_to_prior: rule.hold_unobservable,
        ..StaticInitOptions::default()
    };
    let sol = solve_static_init(model, &imus, &prior, &opts).map_err(|e| err(e.to_string()))?;
    // With the base tilt estimated, a vertical first joint is the yaw gauge: it is held (below), or its
    // angle and the tilt azimuth would drift together.
    let gauge: Vec<usize> = if built.setup.base_tilt.is_some() {
        yaw_gauge_joints(built).into_iter().filter(|&j| !sol.observable_by_gravity[j]).collect()
    } else {
        Vec::new()
    };
    // The tighter of the [initial.p0] variance and the static prior's.
    let gauge_var: Vec<f64> = gauge.iter().map(|&j| p0[(j, j)].min(prior_sd[j] * prior_sd[j])).collect();
    x0.as_mut_slice()[..n].copy_from_slice(&sol.q0_rad);
    p0.view_mut((0, 0), (n, n)).copy_from(&sol.covariance_rad2);
    if let Some(t) = &built.setup.base_tilt {
        tilt_sensitivity(model, t, &imus, &prior, &opts, p0).map_err(|e| err(e.to_string()))?;
    }
    hold_gauges(p0, &gauge, &gauge_var);
    if rule.gyro_bias {
        set_gyro_biases(built, &names, &sol, x0);
    }
    for (&j, &v) in gauge.iter().zip(&gauge_var) {
        warnings.push(format!(
            "[initial.static]: joint '{}' is vertical, so with [base-tilt] it fixes the yaw: held at {:.4} rad \
             ± {:.4} rad (the tighter of [initial.p0] q and prior-sd-rad), not left free",
            built.joint_names[j],
            x0[j],
            v.sqrt()
        ));
    }
    warnings.extend(sol.warnings.iter().map(|w| format!("[initial.static]: {w}")));
    if let Some(a) = &sol.ambiguity {
        warnings.push(format!("[initial.static]: {a}"));
    }
    let report = StaticInitReport {
        window_s: [times[range.start], times[range.end - 1]],
        samples: range.len(),
        q0_rad: sol.q0_rad.clone(),
        sd_rad: sol.std_rad.clone(),
        observable_by_gravity: sol.observable_by_gravity.clone(),
        tilt_residual_deg: names
            .iter()
            .zip(&sol.residuals)
            .map(|(n, r)| (n.clone(), r.tilt_error_rad.to_degrees()))
            .collect(),
    };
    Ok(Some((report, warnings)))
}

/// The static window's sample range, checked against `latest-start-s` (a later start is
/// [`InitError::NotAtRest`]), and a warning when it starts more than a second after the first sample.
fn static_range(
    rule: &kinefuse_config::StaticWindowSection,
    source: &str,
    times: &[f64],
    gyro: &[Vec<Vec3>],
    accel: &[Vec<Vec3>],
    err: &dyn Fn(String) -> InitError,
) -> Result<(std::ops::Range<usize>, Vec<String>), InitError> {
    let range = detect_static_window_with_band(
        times,
        gyro,
        accel,
        rule.gyro_threshold_radps,
        rule.min_duration_s,
        rule.accel_band_mps2,
    )
    .map_err(|e| match e {
        StaticInitError::NoStaticWindow { .. } => InitError::NotAtRest(format!("[initial.static] on {source}: {e}")),
        _ => err(e.to_string()),
    })?;
    if let Some(latest) = rule.latest_start_s
        && times[range.start] > latest
    {
        return Err(InitError::NotAtRest(format!(
            "[initial.static] on {source}: {}",
            format_args!(
                "the first static window starts at {} s, after latest-start-s = {latest} s",
                times[range.start]
            )
        )));
    }
    let mut late = Vec::new();
    if times[range.start] > times[0] + 1.0 {
        late.push(format!(
            "[initial.static]: the static window starts at {:.3} s, {:.3} s after the first sample: q0 is the pose \
             there, not at the start (set latest-start-s to make this an error)",
            times[range.start],
            times[range.start] - times[0]
        ));
    }
    Ok((range, late))
}

/// Vertical first joints (within 5° of gravity) whose angle no marker or encoder observes: the yaw gauge of
/// a start from gravity (the static start with `[base-tilt]`, the moving start), whose angle the start
/// leaves at its configured value.
pub(crate) fn yaw_gauge_joints(built: &Built) -> Vec<usize> {
    kinefuse_estimator::BaseTilt::yaw_gauge_joints(&built.setup.model, YAW_GAUGE_MAX_ANGLE_RAD)
        .into_iter()
        .filter(|&j| !kinefuse_estimator::BaseTilt::angle_observed_directly(&built.setup.sensors, j))
        .collect()
}

/// Each gauge joint's row and column of `p0` cleared, its variance set to `var`.
fn hold_gauges(p0: &mut DMatrix<f64>, gauge: &[usize], var: &[f64]) {
    for (&j, &v) in gauge.iter().zip(var) {
        p0.row_mut(j).fill(0.0);
        p0.column_mut(j).fill(0.0);
        p0[(j, j)] = v;
    }
}

/// The gyroscope biases of the static window as the initial values of the augmented bias states.
fn set_gyro_biases(built: &Built, names: &[String], sol: &crate::static_init::StaticInit, x0: &mut DVector<f64>) {
    for a in built.augmented.iter().filter(|a| a.kind == AugmentKind::GyroBias) {
        if let Some(k) = names.iter().position(|n| *n == a.imu)
            && let Some(b) = &sol.gyro_biases[k]
        {
            for c in 0..3 {
                x0[a.state + c] = b.bias_radps[c];
            }
        }
    }
}
