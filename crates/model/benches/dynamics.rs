//! Rigid-body algorithms on the iiwa reference URDF (the model Pinocchio's figures in docs/performance.md
//! were measured on). Inputs are seeded; `Data` is allocated outside the timed closure.
#![allow(clippy::unwrap_used, missing_docs)]

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use kinefuse_model::*;

fn inputs(n: usize, seed: u64) -> Vec<f64> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let urdf = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/reference/kuka_iiwa_model.urdf");
    let model = load_urdf(&urdf).unwrap();
    let mut data = Data::new(&model);
    let (q, v, a, tau) = (inputs(7, 1), inputs(7, 2), inputs(7, 3), inputs(7, 4));
    let mut g = c.benchmark_group("iiwa");
    g.bench_function("fk_q", |b| b.iter(|| forward_kinematics(&model, &mut data, black_box(&q)).unwrap()));
    g.bench_function("fk_q_v_a", |b| {
        b.iter(|| forward_kinematics_acc(&model, &mut data, black_box(&q), black_box(&v), black_box(&a)).unwrap())
    });
    g.bench_function("rnea", |b| {
        b.iter(|| {
            rnea(&model, &mut data, black_box(&q), black_box(&v), black_box(&a)).unwrap();
        })
    });
    g.bench_function("crba", |b| {
        b.iter(|| {
            crba(&model, &mut data, black_box(&q)).unwrap();
        })
    });
    g.bench_function("aba", |b| {
        b.iter(|| {
            aba(&model, &mut data, black_box(&q), black_box(&v), black_box(&tau)).unwrap();
        })
    });
    g.bench_function("fd_crba_cholesky", |b| {
        b.iter(|| {
            forward_dynamics_cholesky(&model, &mut data, black_box(&q), black_box(&v), black_box(&tau)).unwrap();
        })
    });
    // Analytic derivatives (Pinocchio 4.1 on this kind of machine: computeRNEADerivatives 2.9 µs,
    // computeABADerivatives 3.7 µs, ABA 1.6 µs; docs/performance.md).
    g.bench_function("rnea_derivatives", |b| {
        b.iter(|| {
            rnea_derivatives(&model, &mut data, black_box(&q), black_box(&v), black_box(&a)).unwrap();
        })
    });
    g.bench_function("aba_derivatives", |b| {
        b.iter(|| {
            aba_derivatives(&model, &mut data, black_box(&q), black_box(&v), black_box(&tau)).unwrap();
        })
    });
    let imu = model.frame_id("lbr_iiwa_link_7").unwrap();
    g.bench_function("aba_plus_imu_reading", |b| {
        b.iter(|| {
            aba(&model, &mut data, black_box(&q), black_box(&v), black_box(&tau)).unwrap();
            black_box(imu_reading(&model, &data, imu).unwrap());
        })
    });
    g.finish();
}

/// The 38-DoF OpenSim human (issue #13), where the `nv³` parts of the derivatives (`M⁻¹`, the two
/// products) outweigh the recursions; the iiwa's ABA is the anchor.
fn human(c: &mut Criterion) {
    let urdf = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/human_opensim/human38.urdf");
    let model = load_urdf(&urdf).unwrap();
    let mut data = Data::new(&model);
    let n = model.nv;
    let (q, v, tau) = (inputs(n, 1), inputs(n, 2), inputs(n, 4));
    let mut g = c.benchmark_group("human38");
    g.bench_function("aba", |b| {
        b.iter(|| {
            aba(&model, &mut data, black_box(&q), black_box(&v), black_box(&tau)).unwrap();
        })
    });
    g.bench_function("rnea_derivatives", |b| {
        b.iter(|| {
            rnea_derivatives(&model, &mut data, black_box(&q), black_box(&v), black_box(&tau)).unwrap();
        })
    });
    g.bench_function("aba_derivatives", |b| {
        b.iter(|| {
            aba_derivatives(&model, &mut data, black_box(&q), black_box(&v), black_box(&tau)).unwrap();
        })
    });
    g.finish();
}

criterion_group!(benches, bench, human);
criterion_main!(benches);
