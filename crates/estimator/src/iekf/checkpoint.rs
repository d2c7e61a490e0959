//! A running filter's whole state as plain values ([`Checkpoint`]), so that another process can carry on
//! where this one stopped: the mean and covariance, the time and step count, the adaptive-noise scales
//! and the integrity monitor's NIS window and reset covariance. [`Iekf::resume`] from a checkpoint taken
//! by [`Iekf::checkpoint_into`] steps on bit for bit like the filter it was taken from.
//!
//! The byte form ([`Checkpoint::write_bytes`] / [`Checkpoint::read_bytes`]) is little-endian, versioned
//! by a magic word and checked on reading (lengths against each other and against the filter's setup on
//! resume); it is not meant to outlive a kinefuse version.

use std::sync::Arc;

use nalgebra::DMatrix;

use super::Iekf;
use crate::error::EstimatorError;
use crate::setup::FilterSetup;

const MAGIC: &[u8; 8] = b"KFCKPT01";

/// Everything a filter carries from one step to the next.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoint {
    /// Time of the estimate, s.
    pub t_s: f64,
    /// Steps taken so far.
    pub steps: u64,
    /// State mean (length N).
    pub x: Vec<f64>,
    /// State covariance, N × N column-major.
    pub p: Vec<f64>,
    /// The covariance a NIS reset returns to (the filter's P₀), N × N column-major.
    pub p0: Vec<f64>,
    /// Adaptive measurement noise: scale per sensor axis, and the updates counted per sensor.
    pub noise_scale: Vec<[f64; 3]>,
    pub noise_updates: Vec<u64>,
    /// Adaptive τ random walk: factor per state on Q, and the updates counted.
    pub q_scale: Vec<f64>,
    pub q_updates: u64,
    /// Integrity monitor: the NIS ring `(nis, rows)`, its head, its sums, and the run of fully gated steps.
    pub nis_ring: Vec<(f64, f64)>,
    pub nis_head: u64,
    pub nis_sum: (f64, f64),
    pub gated_run: u64,
}

impl Checkpoint {
    /// State dimension N.
    #[must_use]
    pub fn dim(&self) -> usize {
        self.x.len()
    }

    /// Appends the byte form to `out`.
    pub fn write_bytes(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(MAGIC);
        put_f64(out, self.t_s);
        put_u64(out, self.steps);
        put_f64s(out, &self.x);
        put_f64s(out, &self.p);
        put_f64s(out, &self.p0);
        put_u64(out, self.noise_scale.len() as u64);
        for s in &self.noise_scale {
            s.iter().for_each(|v| put_f64(out, *v));
        }
        put_u64(out, self.noise_updates.len() as u64);
        self.noise_updates.iter().for_each(|v| put_u64(out, *v));
        put_f64s(out, &self.q_scale);
        put_u64(out, self.q_updates);
        put_u64(out, self.nis_ring.len() as u64);
        for (a, b) in &self.nis_ring {
            put_f64(out, *a);
            put_f64(out, *b);
        }
        put_u64(out, self.nis_head);
        put_f64(out, self.nis_sum.0);
        put_f64(out, self.nis_sum.1);
        put_u64(out, self.gated_run);
    }

    /// Reads the byte form at the start of `bytes`; returns the checkpoint and the bytes it took.
    ///
    /// # Errors
    /// A wrong magic word, a truncated input or inconsistent lengths.
    pub fn read_bytes(bytes: &[u8]) -> Result<(Self, usize), EstimatorError> {
        let mut r = Reader { bytes, at: 0 };
        if r.take(MAGIC.len())? != MAGIC {
            return Err(bad("not a kinefuse filter checkpoint (or of another version)"));
        }
        let mut c = Checkpoint { t_s: r.f64()?, steps: r.u64()?, ..Default::default() };
        c.x = r.f64s()?;
        c.p = r.f64s()?;
        c.p0 = r.f64s()?;
        let sensors = r.len()?;
        c.noise_scale =
            (0..sensors).map(|_| Ok([r.f64()?, r.f64()?, r.f64()?])).collect::<Result<_, EstimatorError>>()?;
        let counted = r.len()?;
        c.noise_updates = (0..counted).map(|_| r.u64()).collect::<Result<_, _>>()?;
        c.q_scale = r.f64s()?;
        c.q_updates = r.u64()?;
        let ring = r.len()?;
        c.nis_ring = (0..ring).map(|_| Ok((r.f64()?, r.f64()?))).collect::<Result<_, EstimatorError>>()?;
        c.nis_head = r.u64()?;
        c.nis_sum = (r.f64()?, r.f64()?);
        c.gated_run = r.u64()?;
        let n = c.x.len();
        if c.p.len() != n * n || c.p0.len() != n * n || c.q_scale.len() != n || c.noise_updates.len() != sensors {
            return Err(bad("inconsistent lengths"));
        }
        Ok((c, r.at))
    }
}

impl Iekf {
    /// Writes the filter's whole running state into `c`, reusing its buffers (no allocation once they
    /// have grown to the filter's size).
    pub fn checkpoint_into(&self, c: &mut Checkpoint) {
        c.t_s = self.t_s;
        c.steps = self.steps;
        refill(&mut c.x, self.x.iter());
        refill(&mut c.p, self.p.iter());
        refill(&mut c.p0, self.monitor.p0.iter());
        self.noise.save(&mut c.noise_scale, &mut c.noise_updates, &mut c.q_scale, &mut c.q_updates);
        refill(&mut c.nis_ring, self.monitor.nis_ring.iter());
        c.nis_head = self.monitor.nis_head as u64;
        c.nis_sum = self.monitor.nis_sum;
        c.gated_run = self.monitor.gated_run as u64;
    }

    /// The filter's whole running state.
    #[must_use]
    pub fn checkpoint(&self) -> Checkpoint {
        let mut c = Checkpoint::default();
        self.checkpoint_into(&mut c);
        c
    }

    /// A filter that carries on from `c` with `setup` (which must be the setup `c` was taken with: the
    /// dimensions are checked, the values cannot be).
    ///
    /// # Errors
    /// Dimensions that do not fit `setup`, or a non-finite mean or covariance.
    pub fn resume(setup: Arc<FilterSetup>, c: &Checkpoint) -> Result<Self, EstimatorError> {
        let n = setup.state_dim();
        let sensors = setup.sensors.len();
        if c.dim() != n || c.noise_scale.len() != sensors {
            return Err(EstimatorError::Setup(format!(
                "the checkpoint has {} states and {} sensors, this filter {n} and {sensors}",
                c.dim(),
                c.noise_scale.len()
            )));
        }
        let window = setup.options.integrity.nis_reset.as_ref().map_or(0, |r| r.window_steps);
        if c.nis_ring.len() > window || (window > 0 && c.nis_head as usize >= window) {
            return Err(EstimatorError::Setup(format!(
                "the checkpoint's NIS window ({} entries) does not fit this filter's ({window} steps)",
                c.nis_ring.len()
            )));
        }
        let p0 = DMatrix::from_column_slice(n, n, &c.p0);
        let mut f = Iekf::new(setup, &c.x, &p0, c.t_s)?;
        f.p.copy_from_slice(&c.p);
        if f.p.iter().any(|v| !v.is_finite()) {
            return Err(EstimatorError::Setup("the checkpoint's covariance is not finite".into()));
        }
        f.steps = c.steps;
        f.noise.load(&c.noise_scale, &c.noise_updates, &c.q_scale, c.q_updates);
        f.monitor.nis_ring.extend_from_slice(&c.nis_ring);
        f.monitor.nis_head = c.nis_head as usize;
        f.monitor.nis_sum = c.nis_sum;
        f.monitor.gated_run = c.gated_run as usize;
        Ok(f)
    }
}

fn refill<'a, T: Copy + 'a>(v: &mut Vec<T>, from: impl Iterator<Item = &'a T>) {
    v.clear();
    v.extend(from.copied());
}

fn bad(what: &str) -> EstimatorError {
    EstimatorError::Setup(format!("filter checkpoint: {what}"))
}

fn put_u64(out: &mut Vec<u8>, v: u64) {
    out.extend_from_slice(&v.to_le_bytes());
}

fn put_f64(out: &mut Vec<u8>, v: f64) {
    out.extend_from_slice(&v.to_le_bytes());
}

fn put_f64s(out: &mut Vec<u8>, v: &[f64]) {
    put_u64(out, v.len() as u64);
    v.iter().for_each(|x| put_f64(out, *x));
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, k: usize) -> Result<&'a [u8], EstimatorError> {
        let end = self.at.checked_add(k).filter(|e| *e <= self.bytes.len()).ok_or_else(|| bad("truncated"))?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn u64(&mut self) -> Result<u64, EstimatorError> {
        let mut b = [0u8; 8];
        b.copy_from_slice(self.take(8)?);
        Ok(u64::from_le_bytes(b))
    }

    fn f64(&mut self) -> Result<f64, EstimatorError> {
        Ok(f64::from_bits(self.u64()?))
    }

    /// A length that the remaining bytes can hold (at least 8 bytes per entry).
    fn len(&mut self) -> Result<usize, EstimatorError> {
        let k = self.u64()?;
        let left = (self.bytes.len() - self.at) as u64 / 8;
        if k > left {
            return Err(bad("truncated (a length beyond the end)"));
        }
        Ok(k as usize)
    }

    fn f64s(&mut self) -> Result<Vec<f64>, EstimatorError> {
        let k = self.len()?;
        (0..k).map(|_| self.f64()).collect()
    }
}
