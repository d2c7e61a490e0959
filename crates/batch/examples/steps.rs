//! Runs `STEPS` IEKF steps of a config (its own Jacobians: exact in the shipped configs) after 200 warm-up
//! steps, for an A/B of the step's CPU time with `perf stat`: `task-clock` (CPU time, which a loaded
//! machine changes less than wall time), or `instructions:u` where the machine has hardware counters.
//! The step's cost is the difference between a run of `STEPS` and a run of 0 (setup and warm-up only):
//!
//! ```sh
//! cargo build --release -p kinefuse-batch --example steps
//! perf stat -e task-clock target/release/examples/steps config/human/human38-imu.toml 600
//! perf stat -e task-clock target/release/examples/steps config/human/human38-imu.toml 0
//! ```
#![allow(clippy::unwrap_used, missing_docs)]

#[path = "../benches/common/prepared.rs"]
mod prepared;

use std::path::Path;
use std::time::Instant;

use kinefuse_estimator::Iekf;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (Some(config), Some(Ok(steps))) = (args.get(1), args.get(2).map(|s| s.parse::<usize>())) else {
        eprintln!("usage: steps CONFIG STEPS   (STEPS = 0: setup and warm-up only)");
        std::process::exit(2);
    };
    let prepared::Prepared { setup, x0, p0, epochs, t0 } = prepared::prepare(Path::new(config), |_| {});
    let mut f = Iekf::new(setup, &x0, &p0, t0).unwrap();
    let start = 200.min(epochs.len());
    for e in &epochs[..start] {
        f.step(e.t_s, &e.obs).unwrap();
    }
    if steps == 0 {
        return;
    }
    let t = Instant::now();
    let (mut done, mut iterations) = (0, 0);
    for e in epochs[start..].iter().take(steps) {
        iterations += std::hint::black_box(f.step(e.t_s, &e.obs).unwrap()).iterations;
        done += 1;
    }
    let wall_us = t.elapsed().as_secs_f64() * 1e6 / done as f64;
    eprintln!("{done} steps, {iterations} Gauss–Newton iterations, {wall_us:.1} µs per step (wall)");
}
