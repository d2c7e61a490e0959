//! A shipped config's filter, ready to step: its setup, initial state and epochs (q0 from the truth's first
//! sample where the config asks for it). Shared by the `iekf_step` bench and the `steps` example.

use std::path::Path;
use std::sync::Arc;

use kinefuse_batch::inputs::{Overrides, load};
use kinefuse_epochs::{Epoch, Window};
use kinefuse_estimator::FilterSetup;

pub struct Prepared {
    pub setup: Arc<FilterSetup>,
    pub x0: Vec<f64>,
    pub p0: nalgebra::DMatrix<f64>,
    pub epochs: Vec<Epoch>,
    pub t0: f64,
}

/// Loads `config` and its data; `adjust` changes the setup before it is shared (threads, Jacobians).
pub fn prepare(config: &Path, adjust: impl FnOnce(&mut FilterSetup)) -> Prepared {
    let cfg = kinefuse_config::load(config).unwrap();
    let inputs = load(&cfg, &Overrides::default()).unwrap();
    let names = inputs.markers.as_ref().map(|m| m.marker_names.clone());
    let mut built = kinefuse_config::build(&cfg, names.as_deref()).unwrap();
    adjust(&mut built.setup);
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
    Prepared { setup: Arc::new(built.setup), x0, p0: built.initial.p0, epochs, t0 }
}
