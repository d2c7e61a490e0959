//! Recorded per-block prior innovations (`Iekf::record_innovations`): they change nothing in the
//! estimates, a block's NIS is `ν² / S` (and the step NIS for a lone block), gated blocks are marked, a step
//! without rows records none. A 1-DoF slider with two encoders.
#![allow(clippy::unwrap_used)]

use std::sync::Arc;

use kinefuse_estimator::integrity::{Gate, GateThreshold, Integrity};
use kinefuse_estimator::*;
use kinefuse_model::{Vec3, parse_urdf};
use kinefuse_test_support::models::slider_urdf;
use nalgebra::{DMatrix, DVector};

fn slider(gate: bool) -> Iekf {
    let model = parse_urdf(&slider_urdf(1.5, -2.0, 2.0)).unwrap().with_gravity(Vec3::new(0.0, 0.0, -9.81));
    let enc = |name: &str, var: f64| {
        SensorSpec::new(name, SensorKind::Encoder { joint: 0 }, DMatrix::from_element(1, 1, var))
    };
    let mut opts = FilterOptions::new(1, 0.01);
    opts.process_noise = DVector::from_vec(vec![1e-8, 1e-5, 0.02]);
    if gate {
        let g =
            Gate { markers: None, imus: None, joint_sensors: Some(GateThreshold::Probability(0.999)), after_steps: 20 };
        opts.integrity = Integrity { gate: Some(g), ..Integrity::default() };
    }
    let setup = Arc::new(FilterSetup::new(model, vec![enc("a", 1e-6), enc("b", 4e-6)], opts).unwrap());
    Iekf::new(setup, &[0.0; 3], &DMatrix::from_diagonal(&DVector::from_vec(vec![1e-4, 1e-2, 1.0])), 0.0).unwrap()
}

fn position(k: usize) -> f64 {
    0.02 * (0.01 * k as f64).sin()
}

fn observations(k: usize) -> Vec<Observation> {
    match k {
        30 => vec![],
        45 => vec![Observation::scalar(0, position(k)), Observation::scalar(1, position(k) + 0.5)],
        _ => vec![Observation::scalar(0, position(k)), Observation::scalar(1, position(k) + 1e-3)],
    }
}

#[test]
fn recording_changes_nothing_and_records_each_block() {
    let mut plain = slider(true);
    let mut rec = slider(true);
    assert!(rec.innovations().is_none());
    rec.record_innovations();
    for k in 1..=80 {
        let t = k as f64 * 0.01;
        let obs = observations(k);
        let a = plain.step(t, &obs).unwrap();
        let b = rec.step(t, &obs).unwrap();
        assert_eq!((a.status.0, a.rows, a.nis.to_bits()), (b.status.0, b.rows, b.nis.to_bits()), "step {k}");
        let bits = |f: &Iekf| f.state().iter().chain(f.covariance().iter()).map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&plain), bits(&rec), "step {k}");
        let blocks = rec.innovations().unwrap();
        if k == 30 {
            assert!(blocks.is_empty(), "a step without rows records no block");
            continue;
        }
        assert_eq!(blocks.iter().map(|b| b.sensor).collect::<Vec<_>>(), [0, 1], "step {k}");
        for blk in blocks {
            assert_eq!(blk.dim, 1);
            let z = blk.nu[0] / blk.sd[0];
            assert!((blk.nis - z * z).abs() <= 1e-9 * blk.nis.max(1.0), "step {k}: {} vs {}", blk.nis, z * z);
        }
        let gated: Vec<bool> = blocks.iter().map(|b| b.gated).collect();
        assert_eq!(gated.iter().filter(|g| **g).count(), b.rejected, "step {k}");
        if k == 45 {
            assert_eq!(gated, [false, true], "the 0.5 m outlier of encoder b is gated");
            assert!(blocks[1].nu[0] > 0.4);
        }
    }
}

#[test]
fn a_lone_block_has_the_step_nis() {
    let mut f = slider(false);
    f.record_innovations();
    for k in 1..=20 {
        let r = f.step(k as f64 * 0.01, &[Observation::scalar(0, position(k))]).unwrap();
        let blocks = f.innovations().unwrap();
        assert_eq!(blocks.len(), 1);
        assert!((blocks[0].nis - r.nis).abs() <= 1e-9 * r.nis.max(1.0), "step {k}: {} vs {}", blocks[0].nis, r.nis);
        assert!(!blocks[0].gated);
    }
}
