//! The covariance updates against each other on a synthetic pendulum run: the Joseph form (the
//! reference), the simple form, the symmetric rank-k update `P̌ − WᵀW` and the information form
//! `(P̌⁻¹ + HᵀR⁻¹H)⁻¹`, with rows ≫ states (26 rows, 9 states) and with fewer rows than twice the states;
//! `auto` must pick the information form in the first case and the symmetric one in the second. A
//! non-positive-definite innovation covariance must skip the update in every form.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use kinefuse_estimator::{CovarianceUpdate, FilterOptions, FilterSetup, Iekf, Observation, StepStatus};
use nalgebra::{DMatrix, DVector};

const DT: f64 = 1.0 / 128.0;
const STEPS: usize = 60;
/// The covariance forms agree with the Joseph form to ~1e-13 on this case. The information form inverts
/// `M = I + BᵀB`, so its rounding grows with cond(M) (precise accelerometer rows against a wide τ prior):
/// observed worst 2.1e-9 over the 60 updates (the first, from P₀), 1e-15–1e-10 on most.
const INFORMATION_BOUND: f64 = 5e-9;

fn setup(update: CovarianceUpdate) -> Arc<FilterSetup> {
    let model = common::pendulum();
    let sensors = common::full_sensors(&model);
    let mut o = FilterOptions::new(3, DT);
    o.covariance_update = update;
    o.process_noise = DVector::from_vec(vec![1e-8, 2e-8, 3e-8, 1e-6, 2e-6, 3e-6, 0.5, 0.7, 0.9]);
    Arc::new(FilterSetup::new(model, sensors, o).unwrap())
}

fn x0() -> DVector<f64> {
    DVector::from_vec(vec![0.3, -0.5, 0.8, 1.0, -0.7, 0.4, 0.5, -0.3, 0.1])
}

fn p0() -> DMatrix<f64> {
    let s = DVector::from_vec(vec![0.05, 0.05, 0.05, 0.3, 0.3, 0.3, 2.0, 2.0, 2.0]);
    let c = DMatrix::from_fn(9, 9, |i, j| if i == j { 1.0 } else { 0.2 / (1.0 + (i as f64 - j as f64).abs()) });
    DMatrix::from_diagonal(&s) * c * DMatrix::from_diagonal(&s)
}

/// Readings of `sensors` along a truth run from a perturbed state (predicted by a filter without
/// updates), with small deterministic errors; one observation list per step.
fn run_data(sensors: &[usize]) -> Vec<Vec<Observation>> {
    let s = setup(CovarianceUpdate::Joseph);
    let truth0 = &x0() + DVector::from_vec(vec![0.02, -0.03, 0.01, 0.1, -0.05, 0.08, 0.3, -0.2, 0.1]);
    let mut truth = Iekf::new(Arc::clone(&s), truth0.as_slice(), &DMatrix::identity(9, 9), 0.0).unwrap();
    let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
    let mut noise = move || {
        seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let mut data = Vec::new();
    for k in 1..=STEPS {
        truth.step(k as f64 * DT, &[]).unwrap();
        let mut y = Vec::new();
        truth.predict_readings(sensors, &mut y).unwrap();
        let mut obs = Vec::new();
        let mut off = 0;
        for &i in sensors {
            let d = s.sensors[i].kind.dim();
            let mut v = [0.0; 3];
            for (j, vj) in v.iter_mut().enumerate().take(d) {
                *vj = y[off + j] + 1e-3 * noise();
            }
            obs.push(Observation { sensor: i, values: v });
            off += d;
        }
        data.push(obs);
    }
    data
}

struct Run {
    x: Vec<DVector<f64>>,
    p: Vec<DMatrix<f64>>,
    nis: Vec<f64>,
}

/// The Joseph-form run over `data`, and, from each of its steps' priors, one update with `update`:
/// every form is compared on the same prior and the same linearisation (over a whole run the rounding
/// differences would move the linearisation points too).
fn run(update: CovarianceUpdate, data: &[Vec<Observation>]) -> (Run, Run) {
    let (joseph, this) = (setup(CovarianceUpdate::Joseph), setup(update));
    let mut f = Iekf::new(Arc::clone(&joseph), x0().as_slice(), &p0(), 0.0).unwrap();
    let mut reference = Run { x: vec![], p: vec![], nis: vec![] };
    let mut other = Run { x: vec![], p: vec![], nis: vec![] };
    for (k, obs) in data.iter().enumerate() {
        let (t0, t1) = (k as f64 * DT, (k + 1) as f64 * DT);
        let mut g = Iekf::new(Arc::clone(&this), f.state().as_slice(), f.covariance(), t0).unwrap();
        let rep = g.step(t1, obs).unwrap();
        assert_eq!(rep.status, StepStatus(0), "{update:?} step {k}: {rep:?}");
        other.x.push(g.state().clone());
        other.p.push(g.covariance().clone());
        other.nis.push(rep.nis);
        let rep = f.step(t1, obs).unwrap();
        assert_eq!(rep.status, StepStatus(0), "Joseph step {k}: {rep:?}");
        reference.x.push(f.state().clone());
        reference.p.push(f.covariance().clone());
        reference.nis.push(rep.nis);
    }
    (reference, other)
}

/// Worst relative difference over the steps: states against the state scale, covariances against each
/// step's largest entry, NIS against itself.
fn worst(a: &Run, b: &Run) -> (f64, f64, f64) {
    let mut w = (0.0f64, 0.0f64, 0.0f64);
    for k in 0..a.x.len() {
        w.0 = w.0.max((&a.x[k] - &b.x[k]).amax() / a.x[k].amax().max(1.0));
        w.1 = w.1.max((&a.p[k] - &b.p[k]).amax() / a.p[k].amax());
        w.2 = w.2.max((a.nis[k] - b.nis[k]).abs() / a.nis[k].abs().max(1e-300));
    }
    w
}

fn bit_identical(a: &Run, b: &Run) -> bool {
    a.x == b.x && a.p == b.p && a.nis.iter().zip(&b.nis).all(|(x, y)| x.to_bits() == y.to_bits())
}

#[test]
fn every_form_gives_the_joseph_posterior_with_rows_much_more_than_states() {
    let all: Vec<usize> = (0..setup(CovarianceUpdate::Joseph).sensors.len()).collect();
    let data = run_data(&all);
    assert_eq!(data[0].iter().map(|o| if o.sensor < 8 { 3 } else { 1 }).sum::<usize>(), 26);
    let mut runs = Vec::new();
    for (form, bound) in [
        (CovarianceUpdate::Joseph, 0.0),
        (CovarianceUpdate::Symmetric, 1e-9),
        (CovarianceUpdate::Information, INFORMATION_BOUND),
        // (I − KH)P̌ is not symmetric in rounding: symmetrised, it is the least accurate form.
        (CovarianceUpdate::Simple, 1e-8),
        (CovarianceUpdate::Auto, INFORMATION_BOUND),
    ] {
        let (joseph, other) = run(form, &data);
        let (dx, dp, dnis) = worst(&joseph, &other);
        println!("{form:?} vs Joseph, {STEPS} updates: |Δx| {dx:.1e}, |ΔP| {dp:.1e}, |ΔNIS| {dnis:.1e} (relative)");
        assert!(dx <= bound && dp <= bound && dnis <= bound, "{form:?}: {dx:e} {dp:e} {dnis:e}");
        runs.push(other);
    }
    // The information form against the covariance form it replaces.
    let (dx, dp, dnis) = worst(&runs[1], &runs[2]);
    println!("Information vs Symmetric: |Δx| {dx:.1e}, |ΔP| {dp:.1e}, |ΔNIS| {dnis:.1e}");
    assert!(dx < INFORMATION_BOUND && dp < INFORMATION_BOUND && dnis < INFORMATION_BOUND);
    // 26 rows > 2 × 9 states: auto is the information form.
    assert!(bit_identical(&runs[4], &runs[2]));
    // The updates did something (the comparison is not vacuous).
    assert!((&runs[0].x[STEPS - 1] - x0()).amax() > 1e-2);
    assert!(runs[0].p[STEPS - 1][(6, 6)] < 0.5 * p0()[(6, 6)]);
}

#[test]
fn with_few_rows_auto_is_the_symmetric_update() {
    // One IMU and the encoder: 7 rows ≤ 2 × 9 states.
    let data = run_data(&[0, 1, 8]);
    let (joseph, symmetric) = run(CovarianceUpdate::Symmetric, &data);
    assert!(bit_identical(&run(CovarianceUpdate::Auto, &data).1, &symmetric));
    let (dx, dp, dnis) = worst(&joseph, &symmetric);
    println!("7 rows, Symmetric vs Joseph: |Δx| {dx:.1e}, |ΔP| {dp:.1e}, |ΔNIS| {dnis:.1e}");
    assert!(dx < 1e-9 && dp < 1e-9 && dnis < 1e-9);
    let (dx, dp, dnis) = worst(&symmetric, &run(CovarianceUpdate::Information, &data).1);
    println!("7 rows, Information vs Symmetric: |Δx| {dx:.1e}, |ΔP| {dp:.1e}, |ΔNIS| {dnis:.1e}");
    assert!(dx < INFORMATION_BOUND && dp < INFORMATION_BOUND && dnis < INFORMATION_BOUND);
}

#[test]
fn an_indefinite_innovation_covariance_skips_the_update_in_every_form() {
    // An indefinite P̌ (positive diagonal, correlation > 1 between q1 and q̇1): S = H P̌ Hᵀ + R is not
    // positive definite, and the information form cannot factorise P̌ and falls back to the covariance form.
    let mut p = DMatrix::identity(9, 9) * 1e-2;
    p[(0, 3)] = 0.5;
    p[(3, 0)] = 0.5;
    let all: Vec<usize> = (0..10).collect();
    let data = run_data(&all);
    for form in [
        CovarianceUpdate::Joseph,
        CovarianceUpdate::Simple,
        CovarianceUpdate::Symmetric,
        CovarianceUpdate::Information,
        CovarianceUpdate::Auto,
    ] {
        let s = setup(form);
        let mut f = Iekf::new(Arc::clone(&s), x0().as_slice(), &p, 0.0).unwrap();
        let rep = f.step(DT, &data[0]).unwrap();
        assert!(rep.status.has(StepStatus::UPDATE_SKIPPED), "{form:?}: {rep:?}");
        let mut pred = Iekf::new(s, x0().as_slice(), &p, 0.0).unwrap();
        pred.step(DT, &[]).unwrap();
        assert_eq!(f.state(), pred.state(), "{form:?}: the estimate is the prediction");
        assert_eq!(f.covariance(), pred.covariance(), "{form:?}");
    }
}
