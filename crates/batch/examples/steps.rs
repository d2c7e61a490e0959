//! Runs `STEPS` IEKF steps of a config on the exact path after 200 warm-up steps, for `perf stat`
//! (instructions and cycles of the step, which a loaded machine does not change as it changes wall time):
//!
//! ```sh
//! cargo build --release -p kinefuse-batch --example steps
//! perf stat -e instructions:u,cycles:u target/release/examples/steps config/human/human38-imu.toml 800
//! perf stat -e instructions:u,cycles:u target/release/examples/steps config/human/human38-imu.toml 0   # setup and warm-up only
//! ```
#![allow(clippy::unwrap_used, missing_docs)]

use std::sync::Arc;
use std::time::Instant;

use kinefuse_batch::inputs::{Overrides, load};
use kinefuse_epochs::Window;
use kinefuse_estimator::Iekf;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let config = args.get(1).expect("usage: steps CONFIG STEPS");
    let steps: usize = args.get(2).map_or(800, |s| s.parse().unwrap());
    let cfg = kinefuse_config::load(config).unwrap();
    let inputs = load(&cfg, &Overrides::default()).unwrap();
    let names = inputs.markers.as_ref().map(|m| m.marker_names.clone());
    let built = kinefuse_config::build(&cfg, names.as_deref()).unwrap();
    let w = Window { start_s: cfg.filter.start_s, end_s: cfg.filter.end_s };
    let (epochs, _) = kinefuse_batch::epochs::build(&built, &inputs, w, 0.5 * cfg.filter.dt_s).unwrap();
    let reference = kinefuse_batch::reference::build(&cfg, &built, &inputs.truth).unwrap();
    let t0 = epochs[0].t_s - cfg.filter.dt_s;
    let mut x0 = built.initial.x0.as_slice().to_vec();
    if built.initial.q_from_truth {
        for (j, s) in reference.q.iter().enumerate() {
            x0[j] = s.as_ref().unwrap().at_clamped(t0);
        }
    }
    let setup = Arc::new(built.setup);
    let mut f = Iekf::new(Arc::clone(&setup), &x0, &built.initial.p0, t0).unwrap();
    let start = 200.min(epochs.len());
    for e in &epochs[..start] {
        f.step(e.t_s, &e.obs).unwrap();
    }
    if steps == 0 {
        return;
    }
    let t = Instant::now();
    let (mut done, mut iterations) = (0, 0);
    for e in epochs[start..].iter().cycle().take(steps) {
        if done + start >= epochs.len() {
            break;
        }
        iterations += std::hint::black_box(f.step(e.t_s, &e.obs).unwrap()).iterations;
        done += 1;
    }
    let wall_us = t.elapsed().as_secs_f64() * 1e6 / done as f64;
    eprintln!("{done} steps, {iterations} Gauss–Newton iterations, {wall_us:.1} µs per step (wall)");
}
