//! Shared test helpers: locating the bundled data, comparing with tolerances, seeded random states.
#![allow(dead_code, unused_imports, clippy::unwrap_used)]

use std::path::PathBuf;

pub use kinefuse_test_support::paths::tcma_model;
pub use kinefuse_test_support::{data, data_dir};

/// The Pinocchio reference (`data/reference/iiwa_reference.json`), or the file named by
/// `KINEFUSE_REFERENCE_JSON` (another file of the same schema; its URDF is looked up beside it).
pub fn reference_json() -> PathBuf {
    std::env::var_os("KINEFUSE_REFERENCE_JSON")
        .map(PathBuf::from)
        .unwrap_or_else(|| data("reference/iiwa_reference.json"))
}

/// |a − b| ≤ tol · max(1, |b|), with a message naming what failed.
#[track_caller]
pub fn assert_close(what: &str, a: f64, b: f64, tol: f64) {
    assert!((a - b).abs() <= tol * b.abs().max(1.0), "{what}: got {a:.17e}, expected {b:.17e} (tol {tol:e})");
}

#[track_caller]
pub fn assert_slice_close(what: &str, a: &[f64], b: &[f64], tol: f64) {
    assert_eq!(a.len(), b.len(), "{what}: length");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert_close(&format!("{what}[{i}]"), *x, *y, tol);
    }
}

/// SplitMix64: tiny deterministic generator for test inputs.
#[derive(Debug)]
pub struct Rng(pub u64);
impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
    pub fn vec(&mut self, n: usize, lo: f64, hi: f64) -> Vec<f64> {
        (0..n).map(|_| self.uniform(lo, hi)).collect()
    }
}
