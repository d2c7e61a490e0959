//! q0 from the first seconds of motion (`[initial.motion]`): for trials that do not start at rest.
//!
//! A first guess of the joint angles comes from the mean accelerometer readings of the first
//! `quasi-static-s` (gravity fitted as if the body were at rest: the static solver and its multi-start
//! search, good to the size of the accelerations over gravity). The filter then runs over the first
//! `window-s` from a wide prior around that guess (the augmented
//! states keep their configured priors), and the Rauch–Tung–Striebel smoother carries what it learnt back
//! to the start ([`kinefuse_estimator::smoother::smooth_to_start`]). Each further pass starts from the
//! previous pass's smoothed state with the same wide prior, so the linearisation moves to the solution
//! while the prior stays uninformative. The run then starts from the last smoothed state:
//! * (q, q̇, τ): the smoothed mean, with the smoothed covariance times `covariance-inflation` (the window's
//!   samples are used twice, by the initialisation and by the run);
//! * augmented states (registration, biases, tilt, lever arms): the smoothed mean as prior mean, with the
//!   configured prior covariance, for the same reason;
//! * a vertical first joint (the yaw gauge: a turn of the whole model about gravity changes no IMU
//!   reading) keeps its `[initial]` angle and `[initial.p0]` variance, unless an encoder or markers observe
//!   it. Its smoothed value would be linearisation noise, not information.

use std::sync::Arc;

use crate::static_init::{JointPrior, StaticImu, StaticInitOptions, solve_static_init};
use kinefuse_config::Built;
use kinefuse_config::MotionInitSection;
use kinefuse_estimator::{Iekf, SensorKind};
use kinefuse_model::Vec3;
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use kinefuse_epochs::Epoch;

use crate::InitError;

/// Fewest filter steps a window must hold.
const MIN_STEPS: usize = 10;

/// What the moving-start initialisation found (in `summary.json`).
#[derive(Clone, Debug, Serialize)]
pub struct MotionInitReport {
    /// Window filtered and smoothed, s (first and last epoch).
    pub window_s: [f64; 2],
    /// Filter steps in the window.
    pub steps: usize,
    /// Passes run.
    pub passes: usize,
    /// q0 per joint, rad.
    pub q0_rad: Vec<f64>,
    /// Its smoothed standard deviation per joint (before the inflation), rad.
    pub sd_rad: Vec<f64>,
    /// Largest change of any joint's q0 in each pass, rad: the last should be small.
    pub max_change_rad: Vec<f64>,
    /// Joints held as the yaw gauge.
    pub gauge_joints: Vec<String>,
    /// The passes' first q guess (quasi-static fit, or `q-rad`), rad.
    pub first_guess_rad: Vec<f64>,
}

/// Replaces `x0` (all of it) and the (q, q̇, τ) block of `p0` by the smoothed start of the first
/// `window-s` of `epochs` (filter from `t0_s`). Returns the report and warnings for the user.
pub fn apply_motion_init(
    built: &Built,
    epochs: &[Epoch],
    t0_s: f64,
    x0: &mut DVector<f64>,
    p0: &mut DMatrix<f64>,
) -> Result<Option<(MotionInitReport, Vec<String>)>, InitError> {
    let Some((rule, prior_sd)) = &built.initial.motion else { return Ok(None) };
    let err = |m: String| InitError::Data(format!("[initial.motion]: {m}"));
    let steps = epochs.iter().take_while(|e| e.t_s <= t0_s + rule.window_s).count();
    if steps < MIN_STEPS {
        return Err(err(format!(
            "the first window-s = {} s holds {steps} filter steps; at least {MIN_STEPS} are needed",
            rule.window_s
        )));
    }
    let window = &epochs[..steps];
    let setup = Arc::new(init_setup(built, rule));
    let nv = built.setup.model.nv;
    let gauge = crate::static_window::yaw_gauge_joints(built);
    let wide = wide_prior(p0, prior_sd, &gauge);
    let mut x = x0.clone();
    let mut notes = Vec::new();
    match quasi_static_guess(built, rule, prior_sd, window, x.as_slice()) {
        Ok(Some(q)) => x.as_mut_slice()[..nv].copy_from_slice(&q),
        Ok(None) => {}
        Err(why) => notes.push(format!("[initial.motion]: no quasi-static first guess ({why}); starting from q-rad")),
    }
    let first_guess = x.as_slice()[..nv].to_vec();
    let mut changes = Vec::with_capacity(rule.passes);
    let mut p_smoothed = wide.clone();
    for pass in 0..rule.passes {
        let (xs, ps) =
            forward_backward(&setup, &x, &wide, t0_s, window).map_err(|e| err(format!("pass {}: {e}", pass + 1)))?;
        changes.push((0..nv).map(|j| (xs[j] - x[j]).abs()).fold(0.0, f64::max));
        x = xs;
        p_smoothed = ps;
    }
    for &j in &gauge {
        x[j] = x0[j];
    }
    let sd_rad: Vec<f64> = (0..nv).map(|j| p_smoothed[(j, j)].max(0.0).sqrt()).collect();
    start_covariance(p0, &p_smoothed, 3 * nv, rule.covariance_inflation, &gauge);
    x0.copy_from(&x);
    let report = MotionInitReport {
        window_s: [window[0].t_s, window[steps - 1].t_s],
        steps,
        passes: rule.passes,
        q0_rad: x.as_slice()[..nv].to_vec(),
        sd_rad,
        max_change_rad: changes,
        gauge_joints: gauge.iter().map(|&j| built.joint_names[j].clone()).collect(),
        first_guess_rad: first_guess,
    };
    let mut w = notes;
    w.extend(warnings(built, rule, &report));
    Ok(Some((report, w)))
}

/// The joint angles that explain the mean accelerometer readings of the first `quasi-static-s` of `window`
/// as gravity (the static solver with the `[initial.motion]` prior, the multi-start search included);
/// `None` when switched off. Joints gravity cannot observe keep `x0`'s angle.
fn quasi_static_guess(
    built: &Built,
    rule: &MotionInitSection,
    prior_sd: &[f64],
    window: &[Epoch],
    x0: &[f64],
) -> Result<Option<Vec<f64>>, String> {
    let model = &built.setup.model;
    if rule.quasi_static_s <= 0.0 {
        return Ok(None);
    }
    if model.nq != model.nv {
        return Err("the model has a floating or multi-DoF joint".into());
    }
    let t_end = window[0].t_s + rule.quasi_static_s.min(rule.window_s);
    let first: Vec<&Epoch> = window.iter().take_while(|e| e.t_s <= t_end).collect();
    let mut imus = Vec::new();
    for (name, gyro, accel) in &built.imus {
        let Some(ai) = accel else { continue };
        let SensorKind::Accelerometer { frame } = built.setup.sensors[*ai].kind else { continue };
        let series = |s: usize| -> Vec<Vec3> {
            first
                .iter()
                .flat_map(|e| e.obs.iter().filter(move |o| o.sensor == s))
                .map(|o| Vec3::from(o.values))
                .collect()
        };
        let f = series(*ai);
        let w = gyro.map(series).filter(|w| w.len() == f.len()).unwrap_or_else(|| vec![Vec3::zeros(); f.len()]);
        if f.is_empty() {
            continue;
        }
        imus.push(StaticImu::from_samples(frame, &w, &f).map_err(|e| format!("IMU '{name}': {e}"))?);
    }
    if imus.is_empty() {
        return Err(format!("no accelerometer sample in the first {} s", rule.quasi_static_s));
    }
    let prior = JointPrior { q_rad: x0[..model.nv].to_vec(), std_rad: prior_sd.to_vec() };
    let opts = StaticInitOptions { fix_unobservable_to_prior: rule.hold_unobservable, ..StaticInitOptions::default() };
    let sol = solve_static_init(model, &imus, &prior, &opts).map_err(|e| e.to_string())?;
    Ok(Some(sol.q0_rad))
}

/// The filter setup of the passes: the run's, with at least `iterations` Gauss–Newton iterations and no
/// `tolerance-sigma`.
fn init_setup(built: &Built, rule: &MotionInitSection) -> kinefuse_estimator::FilterSetup {
    let mut setup = built.setup.clone();
    setup.options.max_iterations = rule.iterations.unwrap_or(setup.options.max_iterations.max(5));
    // Far from the solution every pass needs its iterations: the run's `tolerance-sigma` (a relinearisation
    // test sized for a filter that tracks) would stop nearly all of them after one.
    setup.options.tolerance_sigma = 0.0;
    setup
}

/// `p0` with the joint-angle variances set to `prior_sd²` (gauge joints keep theirs) and no q cross terms.
fn wide_prior(p0: &DMatrix<f64>, prior_sd: &[f64], gauge: &[usize]) -> DMatrix<f64> {
    let mut p = p0.clone();
    for (j, sd) in prior_sd.iter().enumerate().filter(|(j, _)| !gauge.contains(j)) {
        p.row_mut(j).fill(0.0);
        p.column_mut(j).fill(0.0);
        p[(j, j)] = sd * sd;
    }
    p
}

/// One filter pass over `window` from `(x, p)` at `t0_s` with the history kept, smoothed to the start.
fn forward_backward(
    setup: &Arc<kinefuse_estimator::FilterSetup>,
    x: &DVector<f64>,
    p: &DMatrix<f64>,
    t0_s: f64,
    window: &[Epoch],
) -> Result<(DVector<f64>, DMatrix<f64>), InitError> {
    let mut f = Iekf::new(Arc::clone(setup), x.as_slice(), p, t0_s)?;
    f.record_history();
    for (i, e) in window.iter().enumerate() {
        f.step(e.t_s, &e.obs).map_err(|err| InitError::Data(format!("step {i} (t = {} s): {err}", e.t_s)))?;
    }
    let history = f.take_history().ok_or_else(|| InitError::Data("no history recorded".into()))?;
    kinefuse_estimator::smoother::smooth_to_start(setup, &history).map_err(|e| InitError::Data(e.to_string()))
}

/// The run's P0: the (q, q̇, τ) block (`n_dyn` states) from the smoothed covariance times `inflation`,
/// the augmented block as configured, no cross terms between the two; gauge joints keep their row.
fn start_covariance(p0: &mut DMatrix<f64>, smoothed: &DMatrix<f64>, n_dyn: usize, inflation: f64, gauge: &[usize]) {
    let keep: Vec<f64> = gauge.iter().map(|&j| p0[(j, j)]).collect();
    for i in 0..n_dyn {
        for j in 0..p0.ncols() {
            let v = if j < n_dyn { smoothed[(i, j)] * inflation } else { 0.0 };
            p0[(i, j)] = v;
            p0[(j, i)] = v;
        }
    }
    for (&j, v) in gauge.iter().zip(keep) {
        p0.row_mut(j).fill(0.0);
        p0.column_mut(j).fill(0.0);
        p0[(j, j)] = v;
    }
}

/// A pass that still moved q0 by more than a degree, and the gauge joints held.
fn warnings(built: &Built, rule: &MotionInitSection, report: &MotionInitReport) -> Vec<String> {
    let mut w = Vec::new();
    if let Some(last) = report.max_change_rad.last()
        && rule.passes > 1
        && last.to_degrees() > 1.0
    {
        w.push(format!(
            "[initial.motion]: the last of {} passes still moved q0 by {:.2}° (not converged: more passes, a longer \
             window-s or a closer q-rad prior)",
            rule.passes,
            last.to_degrees()
        ));
    }
    for j in &report.gauge_joints {
        let k = built.joint_names.iter().position(|n| n == j).unwrap_or(0);
        w.push(format!(
            "[initial.motion]: joint '{j}' is vertical, a turn about gravity no IMU sees: held at its [initial] angle \
             {:.4} rad",
            report.q0_rad[k]
        ));
    }
    w
}
