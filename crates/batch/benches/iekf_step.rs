//! One IEKF step (predict + update with the configured iterations) on real TCMA data: the pendulum
//! (3 IMUs), the KUKA with 6 IMUs, and the KUKA with 6 IMUs + 24 markers — the reference Jacobians
//! (central differences of the RK4 step and of h) sequential and with the columns on 2 threads, the fast
//! path (RK4 on the linearised dynamics, exact τ columns) and the exact path (analytic derivatives, the
//! default); the KUKA with its IMU registration estimated (augmented states); and the 38-DoF OpenSim human
//! with 17 IMUs (and + 51 markers). Filters are rebuilt and advanced to epoch 200 outside the timed region.
//!
//! The group `iekf_algebra` times the forms of the Kalman algebra (`covariance-update`) on the exact path,
//! where the algebra is the larger share of a step, and faer's parallelism (2 threads against 1) at the
//! largest sizes.
#![allow(clippy::unwrap_used, missing_docs)]

#[path = "common/prepared.rs"]
mod prepared;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use kinefuse_estimator::{CovarianceUpdate, Iekf};
use prepared::{Prepared, prepare};

struct Case {
    run: Prepared,
    /// Threads of the Kalman algebra ([`Iekf::set_algebra_threads`]).
    algebra_threads: usize,
}

/// Which Jacobians a case uses.
#[derive(Clone, Copy)]
enum JacobianPath {
    /// Central differences of Φ and h (`jacobian = "numeric"`).
    Reference,
    /// RK4 on the numerically linearised dynamics, exact τ columns.
    Fast,
    /// Analytic derivatives (`jacobian = "exact"`).
    Exact,
}

fn case(config: &str, threads: usize, path: JacobianPath) -> Case {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    use kinefuse_estimator::{MeasurementJacobian as M, ProcessJacobian as P};
    let (p, m) = match path {
        JacobianPath::Reference => (P::Flow, M::Numeric),
        JacobianPath::Fast => (P::Linearised, M::ExactTorque),
        JacobianPath::Exact => (P::Exact, M::Exact),
    };
    let run = prepare(&root.join(config), |setup| {
        setup.options.threads = threads;
        setup.options.process_jacobian = p;
        setup.options.measurement_jacobian = m;
    });
    Case { run, algebra_threads: 1 }
}

fn time_steps(case: &Case, iters: u64) -> Duration {
    const START: usize = 200;
    let c = &case.run;
    let mut total = Duration::ZERO;
    let mut left = iters as usize;
    while left > 0 {
        let mut f = Iekf::new(Arc::clone(&c.setup), &c.x0, &c.p0, c.t0).unwrap();
        f.set_algebra_threads(case.algebra_threads);
        for e in &c.epochs[..START] {
            f.step(e.t_s, &e.obs).unwrap();
        }
        let n = left.min(c.epochs.len() - START);
        let t = Instant::now();
        for e in &c.epochs[START..START + n] {
            std::hint::black_box(f.step(e.t_s, &e.obs).unwrap());
        }
        total += t.elapsed();
        left -= n;
    }
    total
}

fn bench(cr: &mut Criterion) {
    let tcma = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/tcma");
    assert!(tcma.is_dir(), "the benchmark reads the bundled TCMA trials in data/tcma");
    let mut g = cr.benchmark_group("iekf_step");
    for (name, config) in [
        ("pendulum_imu", "config/tcma/pendulum-imu.toml"),
        ("kuka_imu", "config/tcma/kuka-imu.toml"),
        ("kuka_imu_24_markers", "config/tcma/kuka-imu-markers.toml"),
        // 18 joint states + 6 × 3 registration states (issue #7).
        ("kuka_imu_registration", "config/tcma/kuka-imu-registration.toml"),
        // 38 DoF, 17 IMUs (issue #13): 114 states, 102 rows; with markers 255 rows.
        ("human38_imu", "config/human/human38-imu.toml"),
        ("human38_imu_51_markers", "config/human/human38-imu-markers.toml"),
    ] {
        let human = name.starts_with("human");
        let variants: &[(&str, usize, JacobianPath)] = if human {
            &[("fast", 1, JacobianPath::Fast), ("exact", 1, JacobianPath::Exact)]
        } else {
            &[
                ("reference", 1, JacobianPath::Reference),
                ("reference", 2, JacobianPath::Reference),
                ("fast", 1, JacobianPath::Fast),
                ("exact", 1, JacobianPath::Exact),
            ]
        };
        for &(variant, threads, path) in variants {
            let c = case(config, threads, path);
            g.bench_function(format!("{name}/{variant}/threads_{threads}"), |b| {
                b.iter_custom(|iters| time_steps(&c, iters))
            });
        }
    }
    g.finish();
}

fn algebra(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("iekf_algebra");
    g.sample_size(30).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(4));
    let forms = [
        ("joseph", CovarianceUpdate::Joseph),
        ("symmetric", CovarianceUpdate::Symmetric),
        ("information", CovarianceUpdate::Information),
    ];
    for (name, config, par) in [
        ("pendulum_imu", "config/tcma/pendulum-imu.toml", false),
        ("kuka_imu", "config/tcma/kuka-imu.toml", false),
        ("kuka_imu_24_markers", "config/tcma/kuka-imu-markers.toml", true),
        ("kuka_imu_registration", "config/tcma/kuka-imu-registration.toml", false),
        ("human38_imu", "config/human/human38-imu.toml", true),
        ("human38_imu_51_markers", "config/human/human38-imu-markers.toml", true),
    ] {
        for (form, update) in forms {
            let mut c = case(config, 1, JacobianPath::Exact);
            Arc::get_mut(&mut c.run.setup).unwrap().options.covariance_update = update;
            g.bench_function(format!("{name}/exact/{form}/algebra_threads_1"), |b| {
                b.iter_custom(|iters| time_steps(&c, iters))
            });
        }
        if par {
            // The default form (auto), its kernels on 2 threads.
            let mut c = case(config, 1, JacobianPath::Exact);
            c.algebra_threads = 2;
            g.bench_function(format!("{name}/exact/auto/algebra_threads_2"), |b| {
                b.iter_custom(|iters| time_steps(&c, iters))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench, algebra);
criterion_main!(benches);
