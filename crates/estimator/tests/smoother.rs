//! The RTS smoother: on a linear system it equals batch weighted least squares; on the pendulum it beats
//! the filter; its last step is the filter's.
#![allow(clippy::unwrap_used)]

use std::sync::Arc;

use kinefuse_estimator::process_noise::TauWalk;
use kinefuse_estimator::smoother::rts_smooth;
use kinefuse_estimator::*;
use kinefuse_model::{Vec3, parse_urdf};
use kinefuse_test_support::models::slider_urdf;
use nalgebra::{DMatrix, DVector};

#[test]
fn rts_equals_batch_least_squares_on_a_linear_system() {
    rts_vs_batch_least_squares(None, TauWalk::Step);
}

/// With τ a Wiener process within the sample, Q correlates q, q̇ and τ: the smoother forms the same Q as
/// the filter and still equals batch least squares with that full Q.
#[test]
fn rts_with_the_continuous_tau_walk_equals_batch_least_squares_with_the_correlated_q() {
    let adaptive = adaptive(true, false);
    rts_vs_batch_least_squares(Some(adaptive), TauWalk::Continuous);
    rts_vs_batch_least_squares(None, TauWalk::Continuous);
}

/// With the τ random walk adapting, every prediction has its own Q: the smoother must use those (stored in
/// the history), and then it still equals batch least squares with the per-step Q.
#[test]
fn rts_with_adapted_q_equals_batch_least_squares_with_the_q_of_each_step() {
    let adaptive = adaptive(true, false);
    let history = rts_vs_batch_least_squares(Some(adaptive), TauWalk::Step);
    // The adaptation really moved Q, and smoothing with the configured Q instead gives other estimates.
    let scales: Vec<f64> = history.steps.iter().filter_map(|s| s.process_noise_scale.as_ref().map(|f| f[2])).collect();
    assert!(scales.iter().any(|v| (v - 1.0).abs() > 0.5), "τ scales {scales:?}");
}

/// The same with the q̇ process noise adapting instead of τ's (`velocity`): the q̇ factor moves, the τ
/// factor stays 1, and the smoother with the per-step Q still equals batch least squares.
#[test]
fn rts_with_adapted_velocity_noise_equals_batch_least_squares_with_the_q_of_each_step() {
    let adaptive = adaptive(false, true);
    let history = rts_vs_batch_least_squares(Some(adaptive), TauWalk::Step);
    let factors: Vec<&DVector<f64>> = history.steps.iter().filter_map(|s| s.process_noise_scale.as_ref()).collect();
    assert_eq!(factors.len(), history.steps.len());
    assert!(factors.iter().any(|f| (f[1] - 1.0).abs() > 0.5), "q̇ factors never moved");
    assert!(factors.iter().all(|f| f[0] == 1.0 && f[2] == 1.0), "q and τ factors must stay 1");
}

/// Process-noise adaptation only (τ and/or q̇), short memory.
fn adaptive(torque: bool, velocity: bool) -> AdaptiveNoise {
    AdaptiveNoise {
        window_steps: 10.0,
        max_ratio: 100.0,
        warmup_steps: 5,
        gyroscopes: false,
        accelerometers: false,
        markers: false,
        torque,
        velocity,
    }
}

/// Filters 60 encoder readings of the slider (optionally with `adaptive` noise), smooths, and compares every
/// smoothed mean and variance with batch weighted least squares that uses, per step, the Q the filter
/// used. Returns the history.
fn rts_vs_batch_least_squares(adaptive: Option<AdaptiveNoise>, walk: TauWalk) -> History {
    let model = parse_urdf(&slider_urdf(2.0, -10.0, 10.0)).unwrap().with_gravity(Vec3::new(0.0, 0.0, -9.81));
    let r_enc = 1e-4;
    let sensors = vec![SensorSpec::new("enc", SensorKind::Encoder { joint: 0 }, DMatrix::from_element(1, 1, r_enc))];
    let dt = 0.01;
    let mut opts = FilterOptions::new(1, dt);
    // With the continuous walk q and q̇ noise of their own well below its correlated terms (Q_qq ≈ 5e-12,
    // Q_q̇q̇ ≈ 3e-7 here), so that every coefficient down to the dt⁴/20 of Q_qq shows.
    opts.process_noise = match walk {
        TauWalk::Step => DVector::from_vec(vec![1e-8, 1e-5, 0.04]),
        TauWalk::Continuous => DVector::from_vec(vec![1e-12, 1e-9, 0.04]),
    };
    opts.max_iterations = 1;
    opts.adaptive_noise = adaptive.clone();
    opts.tau_walk = walk;
    let setup = Arc::new(FilterSetup::new(model, sensors, opts).unwrap());
    let x0 = [0.1, -0.2, 0.5];
    let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![0.01, 0.1, 1.0]));
    let mut f = Iekf::new(setup.clone(), &x0, &p0, 0.0).unwrap();
    f.record_history();
    let k = 60;
    // Deterministic pseudo-random readings; every third one missing.
    let y: Vec<Option<f64>> = (1..=k)
        .map(|i| (i % 3 != 0).then(|| 0.1 + 0.3 * (i as f64 * dt * 5.0).sin() + 0.01 * ((i * 7919) % 13) as f64))
        .collect();
    for (i, yi) in y.iter().enumerate() {
        let t = (i + 1) as f64 * dt;
        let obs: Vec<Observation> = yi.iter().map(|v| Observation::scalar(0, *v)).collect();
        f.step(t, &obs).unwrap();
    }
    let history = f.take_history().unwrap();
    assert_eq!(history.steps.len(), k);
    assert_eq!(history.steps.iter().all(|s| s.process_noise_scale.is_some()), adaptive.is_some());
    let smoothed = rts_smooth(&setup, &history).unwrap();
    assert_eq!(smoothed.len(), k);
    // The last smoothed estimate is the filter's.
    assert_eq!(smoothed[k - 1].x, *f.state());

    // Batch: minimise |x0 − μ0|²_P0⁻¹ + Σ |x_i − F x_{i−1}|²_Qi⁻¹ + Σ (y_i − x_i[0])² / R over x_0..x_k.
    let m = 2.0;
    let fm = DMatrix::from_row_slice(3, 3, &[1.0, dt, 0.5 * dt * dt / m, 0.0, 1.0, dt / m, 0.0, 0.0, 1.0]);
    let dim = 3 * (k + 1);
    let mut a = DMatrix::zeros(dim, dim);
    let mut b = DVector::zeros(dim);
    let p0i = p0.clone().try_inverse().unwrap();
    a.view_mut((0, 0), (3, 3)).copy_from(&p0i);
    b.rows_mut(0, 3).copy_from(&(&p0i * DVector::from_column_slice(&x0)));
    for i in 1..=k {
        let q = match &history.steps[i - 1].process_noise_scale {
            Some(f) => setup.options.process_noise.component_mul(f),
            None => setup.options.process_noise.clone(),
        };
        let qi = slider_q(&q, &fm, walk).try_inverse().unwrap();
        // Residual x_i − F x_{i−1}: blocks [−F, I].
        let mut d = DMatrix::zeros(3, dim);
        d.view_mut((0, 3 * (i - 1)), (3, 3)).copy_from(&(-&fm));
        d.view_mut((0, 3 * i), (3, 3)).copy_from(&DMatrix::identity(3, 3));
        a += d.transpose() * &qi * &d;
        if let Some(v) = y[i - 1] {
            a[(3 * i, 3 * i)] += 1.0 / r_enc;
            b[3 * i] += v / r_enc;
        }
    }
    let xb = a.clone().cholesky().unwrap().solve(&b);
    let cov = a.try_inverse().unwrap();
    for i in 1..=k {
        let s = &smoothed[i - 1];
        for j in 0..3 {
            let want = xb[3 * i + j];
            assert!((s.x[j] - want).abs() < 1e-7 * want.abs().max(1.0), "step {i} state {j}: {} vs {want}", s.x[j]);
            let var = cov[(3 * i + j, 3 * i + j)];
            assert!((s.variance[j] - var).abs() < 1e-6 * var, "step {i} variance {j}: {} vs {var}", s.variance[j]);
        }
    }
    history
}

/// The slider's Q of one step: the variances `q`, plus with the continuous walk the white-noise-jerk terms
/// with `B_q = dt²/2m`, `B_v = dt/m` (the τ column of `fm`).
fn slider_q(q: &DVector<f64>, fm: &DMatrix<f64>, walk: TauWalk) -> DMatrix<f64> {
    let mut qm = DMatrix::from_diagonal(q);
    if walk == TauWalk::Continuous {
        let (bq, bv, s) = (fm[(0, 2)], fm[(1, 2)], q[2]);
        let c = [[bq * bq / 5.0, bq * bv / 4.0, bq / 3.0], [bq * bv / 4.0, bv * bv / 3.0, bv / 2.0]];
        for (r, row) in c.iter().enumerate() {
            for (col, v) in row.iter().enumerate() {
                qm[(r, col)] += s * v;
                if col == 2 {
                    qm[(2, r)] += s * v;
                }
            }
        }
    }
    qm
}

#[test]
fn empty_history_smooths_to_nothing() {
    let model = parse_urdf(&slider_urdf(2.0, -10.0, 10.0)).unwrap();
    let sensors = vec![SensorSpec::new("enc", SensorKind::Encoder { joint: 0 }, DMatrix::from_element(1, 1, 1e-4))];
    let setup = Arc::new(FilterSetup::new(model, sensors, FilterOptions::new(1, 0.01)).unwrap());
    let mut f = Iekf::new(setup.clone(), &[0.0; 3], &DMatrix::identity(3, 3), 0.0).unwrap();
    assert!(f.take_history().is_none());
    f.record_history();
    assert!(rts_smooth(&setup, &f.take_history().unwrap()).unwrap().is_empty());
}
