//! The estimator's checkpoint file: the filter's whole running state ([`kinefuse_estimator::Checkpoint`]),
//! the number of estimates published and a hash of the config, written atomically (a temporary file
//! renamed over the last one) every `checkpoint-interval-s` of stream time, so that an estimator restarted
//! after `kill -9` carries on from where the killed one was instead of from the configured initial state.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use kinefuse_estimator::{Checkpoint, Iekf};

const MAGIC: &[u8; 8] = b"KFESTCK1";

/// What a restarted estimator reads back.
#[derive(Debug)]
pub struct Saved {
    /// Hash of the config the checkpoint was taken with.
    pub config_hash: u64,
    /// Estimates published before it (the next estimate's sequence number).
    pub estimates: u64,
    /// The filter.
    pub filter: Checkpoint,
}

/// Writes the checkpoint file; one buffer reused for every write.
#[derive(Debug)]
pub struct Writer {
    path: PathBuf,
    tmp: PathBuf,
    config_hash: u64,
    interval_s: f64,
    last_t_s: f64,
    state: Checkpoint,
    bytes: Vec<u8>,
    /// Files written.
    pub written: u64,
}

impl Writer {
    /// A writer of `path` (its folder is created) for a config with hash `config_hash`.
    pub fn new(path: &Path, config_hash: u64, interval_s: f64) -> Result<Self> {
        if !(interval_s >= 0.0 && interval_s.is_finite()) {
            bail!("[estimator] checkpoint-interval-s must be a finite number ≥ 0 (got {interval_s})");
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".tmp");
        Ok(Self {
            path: path.to_path_buf(),
            tmp: PathBuf::from(tmp),
            config_hash,
            interval_s,
            last_t_s: f64::NEG_INFINITY,
            state: Checkpoint::default(),
            bytes: Vec::new(),
            written: 0,
        })
    }

    /// Writes the checkpoint of `filter` after `estimates` estimates when `interval_s` of stream time passed
    /// since the last write.
    pub fn maybe_write(&mut self, filter: &Iekf, estimates: u64) -> Result<()> {
        // A nanosecond's slack: stream times are sums of periods with rounding.
        if filter.time_s() - self.last_t_s < self.interval_s - 1e-9 {
            return Ok(());
        }
        filter.checkpoint_into(&mut self.state);
        self.bytes.clear();
        self.bytes.extend_from_slice(MAGIC);
        self.bytes.extend_from_slice(&self.config_hash.to_le_bytes());
        self.bytes.extend_from_slice(&estimates.to_le_bytes());
        self.state.write_bytes(&mut self.bytes);
        std::fs::write(&self.tmp, &self.bytes).with_context(|| format!("writing {}", self.tmp.display()))?;
        std::fs::rename(&self.tmp, &self.path)
            .with_context(|| format!("renaming {} to {}", self.tmp.display(), self.path.display()))?;
        self.last_t_s = filter.time_s();
        self.written += 1;
        Ok(())
    }
}

/// Reads a checkpoint file; `Ok(None)` when there is none.
pub fn read(path: &Path) -> Result<Option<Saved>> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let what = || format!("{}: not an estimator checkpoint (or of another kinefuse version)", path.display());
    if bytes.len() < 24 || &bytes[..8] != MAGIC {
        bail!(what());
    }
    let word = |k: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&bytes[k..k + 8]);
        u64::from_le_bytes(b)
    };
    let (filter, used) = Checkpoint::read_bytes(&bytes[24..]).with_context(|| path.display().to_string())?;
    if 24 + used != bytes.len() {
        bail!("{}: trailing bytes after the checkpoint", path.display());
    }
    Ok(Some(Saved { config_hash: word(8), estimates: word(16), filter }))
}

/// FNV-1a (64 bit) of the estimator config's text and the filter's shape: a checkpoint is resumed only by
/// an estimator with the same config.
#[must_use]
pub fn config_hash(config_text: &[u8], state_dim: usize, sensors: usize) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let shape = [(state_dim as u64).to_le_bytes(), (sensors as u64).to_le_bytes()];
    for b in config_text.iter().chain(shape.iter().flatten()) {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}
