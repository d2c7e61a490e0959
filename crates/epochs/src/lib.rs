//! # kinefuse-epochs
//!
//! Turns timestamped streams into filter epochs, the same way offline and live: the epoch types
//! ([`Epoch`], [`Window`], [`EpochStats`]), the association rule [`associate`] (IMU rows drive the filter,
//! marker frames and encoder rows are fused at the nearest IMU epoch or become epochs of their own) and
//! the live [`assembler`], which runs that rule on samples arriving one by one and releases epochs as soon
//! as no later sample can change them. `kinefuse-batch` builds the epochs of recorded files with
//! [`associate`]; the live estimator feeds an [`Assembler`].

pub mod assembler;
mod association;

pub use assembler::{Assembler, DEFAULT_CLOCK_JUMP_S, StreamFaults};
pub use association::{Epoch, EpochStats, Fate, Sample, Window, associate};
