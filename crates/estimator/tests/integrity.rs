//! Divergence checks: joint-limit clamping, the NIS covariance reset, and gating of a single outlier, on a
//! 1-DoF slider with an encoder (limits ±0.5 m).
#![allow(clippy::unwrap_used)]

use std::sync::Arc;

use kinefuse_estimator::integrity::{Gate, GateThreshold, Integrity, NisReset, chi2_quantile};
use kinefuse_estimator::*;
use kinefuse_model::{Vec3, parse_urdf};
use kinefuse_test_support::models::slider_urdf;
use nalgebra::{DMatrix, DVector};

fn filter(integrity: Integrity) -> Iekf {
    let model = parse_urdf(&slider_urdf(2.0, -0.5, 0.5)).unwrap().with_gravity(Vec3::new(0.0, 0.0, -9.81));
    let sensors = vec![SensorSpec::new("enc", SensorKind::Encoder { joint: 0 }, DMatrix::from_element(1, 1, 1e-6))];
    let mut opts = FilterOptions::new(1, 0.01);
    opts.process_noise = DVector::from_vec(vec![1e-8, 1e-6, 0.01]);
    opts.integrity = integrity;
    let setup = Arc::new(FilterSetup::new(model, sensors, opts).unwrap());
    Iekf::new(setup, &[0.0; 3], &DMatrix::from_diagonal(&DVector::from_vec(vec![1e-4, 1e-4, 1.0])), 0.0).unwrap()
}

#[test]
fn angles_beyond_the_limits_are_clamped_and_flagged() {
    let mut f = filter(Integrity { clamp_to_limits: true, ..Integrity::default() });
    let mut clamped = false;
    for k in 1..=50 {
        // The encoder claims the cart moves to 0.8 m, past the 0.5 m limit.
        let r = f.step(k as f64 * 0.01, &[Observation::scalar(0, 0.8)]).unwrap();
        clamped |= r.status.has(StepStatus::LIMIT_CLAMPED);
        assert!(f.state()[0] <= 0.5 + 1e-12, "q = {} past the limit", f.state()[0]);
    }
    assert!(clamped);
    // Without the option the state follows the encoder.
    let mut g = filter(Integrity::default());
    for k in 1..=50 {
        g.step(k as f64 * 0.01, &[Observation::scalar(0, 0.8)]).unwrap();
    }
    assert!(g.state()[0] > 0.7);
}

#[test]
fn persistent_large_innovations_reset_the_covariance() {
    let reset = NisReset { window_steps: 10, max_mean_nis_per_row: 50.0 };
    let mut f = filter(Integrity { nis_reset: Some(reset), ..Integrity::default() });
    for k in 1..=100 {
        f.step(k as f64 * 0.01, &[Observation::scalar(0, 0.0)]).unwrap();
    }
    let settled = f.covariance()[(0, 0)];
    // Readings that jump by 3 cm every step: far outside what the filter expects.
    let mut resets = 0;
    for k in 101..=140 {
        let y = if k % 2 == 0 { 0.03 } else { -0.03 };
        let r = f.step(k as f64 * 0.01, &[Observation::scalar(0, y)]).unwrap();
        resets += usize::from(r.status.has(StepStatus::RESET));
    }
    assert!(resets >= 1, "no reset");
    assert!(f.state().iter().all(|v| v.is_finite()));
    assert!(settled < 1e-6);
}

#[test]
fn a_single_outlier_is_gated_and_the_rest_used() {
    let gate =
        Gate { markers: None, imus: None, joint_sensors: Some(GateThreshold::Probability(0.9999)), after_steps: 5 };
    let mut f = filter(Integrity { gate: Some(gate), ..Integrity::default() });
    for k in 1..=60 {
        let y = if k == 40 { 0.3 } else { 0.0 };
        let r = f.step(k as f64 * 0.01, &[Observation::scalar(0, y)]).unwrap();
        if k == 40 {
            assert_eq!(r.rejected, 1);
            assert!(r.status.has(StepStatus::GATED) && r.status.has(StepStatus::PREDICT_ONLY));
        } else {
            assert_eq!(r.rejected, 0, "step {k}");
        }
    }
    assert!(f.state()[0].abs() < 1e-3, "the outlier moved the state to {}", f.state()[0]);
    assert!((chi2_quantile(1, 0.9999) - 15.1367).abs() < 1e-3);
}
