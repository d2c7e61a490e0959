//! The offline runner is the live code path: `run::estimate` / `run::run` over the epochs give exactly
//! (bit for bit) what stepping an `Iekf` by hand through the same epochs gives.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use common::{repo, same_bits};
use kinefuse_batch::epochs;
use kinefuse_batch::run::{EstimateOptions, RunResult, estimate, run};
use kinefuse_epochs::{Epoch, Window};
use kinefuse_estimator::{FilterSetup, Iekf, StepReport};
use nalgebra::{DMatrix, DVector};

/// Steps a fresh filter through `epochs` and records what `run` records.
fn by_hand(
    setup: Arc<FilterSetup>,
    x0: &[f64],
    p0: &DMatrix<f64>,
    t0: f64,
    epochs: &[Epoch],
) -> (Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<StepReport>) {
    let mut f = Iekf::new(setup, x0, p0, t0).unwrap();
    let (mut xs, mut sds, mut reps) = (Vec::new(), Vec::new(), Vec::new());
    for e in epochs {
        reps.push(f.step(e.t_s, &e.obs).unwrap());
        xs.push(f.state().as_slice().to_vec());
        sds.push(f.covariance().diagonal().iter().map(|v| v.max(0.0).sqrt()).collect());
    }
    (xs, sds, reps)
}

fn assert_same(r: &RunResult, epochs: &[Epoch], hand: &(Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<StepReport>)) {
    let (xs, sds, reps) = hand;
    assert_eq!(r.t_s.len(), epochs.len());
    for k in 0..epochs.len() {
        assert_eq!(r.t_s[k].to_bits(), epochs[k].t_s.to_bits(), "epoch {k} time");
        assert!(same_bits(&r.x[k], &xs[k]), "epoch {k}: x {:?} vs {:?}", r.x[k], xs[k]);
        assert!(same_bits(&r.sd[k], &sds[k]), "epoch {k}: sd");
        let (a, b) = (&r.reports[k], &reps[k]);
        assert_eq!(
            (a.t_s.to_bits(), a.rows, a.iterations, a.nis.to_bits(), a.status),
            (b.t_s.to_bits(), b.rows, b.iterations, b.nis.to_bits(), b.status),
            "epoch {k} report"
        );
    }
}

#[test]
fn estimate_and_run_equal_manual_stepping() {
    repo("data/tcma/trials/pendulum_T1/markers.trc");
    // IMU + markers + zero-torque rows + the tightened prior from a given time (schedules), with the
    // markers' own epochs at the start of the window: every kind of epoch the runner produces.
    let opts = EstimateOptions {
        window: Window { start_s: Some(0.1), end_s: Some(1.2) },
        zero_torque_from_s: Some(0.6),
        ..EstimateOptions::default()
    };
    let o = estimate(&repo("config/tcma/pendulum-imu-markers-0t.toml"), &opts, &mut |_, _| {}).unwrap();
    assert_eq!(o.release_s, Some(0.6));
    assert!(o.stats.marker_frames_own_epoch > 0, "{:?}", o.stats);

    // Rebuild the epochs from the same inputs with the public pieces.
    let window = Window { start_s: Some(0.1), end_s: Some(1.2) };
    let assoc = o.config.filter.association_window_s.unwrap_or(0.5 * o.config.filter.dt_s);
    let (eps, stats) = epochs::build(&o.built, &o.inputs, window, assoc).unwrap();
    assert_eq!(stats, o.stats);
    let t0 = eps[0].t_s - o.config.filter.dt_s;
    let setup = Arc::new(o.built.setup.clone());
    let p0 = &o.built.initial.p0;
    let hand = by_hand(Arc::clone(&setup), &o.x0, p0, t0, &eps);
    // The run shows the tightened prior (smaller zero-torque variance) from 0.6 s: the comparison covers
    // the covariance schedule, not just constant noise.
    assert!(hand.2.iter().any(|r| r.t_s >= 0.6) && hand.2.iter().any(|r| r.t_s < 0.6));

    assert_same(&o.result, &eps, &hand);
    let again = run(setup, &DVector::from_column_slice(&o.x0), p0, t0, &eps, &mut |_, _| {}).unwrap();
    assert_same(&again, &eps, &hand);

    // Sanity: the comparison is sensitive: a different start state changes every later estimate.
    let mut x0 = o.x0.clone();
    x0[2] += 1e-9;
    let other = by_hand(Arc::new(o.built.setup.clone()), &x0, p0, t0, &eps);
    assert!(!same_bits(&other.0[eps.len() - 1], &hand.0[eps.len() - 1]));
}
