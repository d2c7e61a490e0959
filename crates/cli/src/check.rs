//! `kinefuse check`: the arguments and the printing around `kinefuse-check`.

use std::path::PathBuf;

use anyhow::{Result, bail};
use kinefuse_check::{DataArgs, Overrides};

#[derive(clap::Args)]
pub struct CheckArgs {
    /// Estimator config (TOML), or a pipeline config (`kinefuse run`'s: its estimator config and the files its
    /// replay sources publish are checked).
    pub config: PathBuf,
    /// Data files to check instead of those the config names, sorted by kind: IMU (a `.csv` with `<imu>_gx`
    /// columns, an OpenSense `*gyro*.sto`), markers (`.trc`, `.c3d`), encoders (a `.csv` with the config's
    /// encoder columns), references (`.mot`, other `.sto` and `.csv`).
    pub data: Vec<PathBuf>,
    /// IMU recording (as `estimate --imu`); wins over the positional files.
    #[arg(long)]
    pub imu: Option<PathBuf>,
    /// Marker trajectories (as `estimate --markers`).
    #[arg(long)]
    pub markers: Option<PathBuf>,
    /// Encoders / joint-torque CSV (as `estimate --encoders`).
    #[arg(long)]
    pub encoders: Option<PathBuf>,
    /// Reference file(s) (as `estimate --truth`); repeat for several.
    #[arg(long)]
    pub truth: Vec<PathBuf>,
}

/// Runs the checks, prints the report (`quiet`, `-q`: only the findings and the summary line, not what was
/// read); an error (non-zero exit) when there are errors.
pub fn run(a: &CheckArgs, quiet: bool) -> Result<()> {
    let data = DataArgs {
        files: a.data.clone(),
        overrides: Overrides {
            imu: a.imu.clone(),
            markers: a.markers.clone(),
            encoders: a.encoders.clone(),
            truth: a.truth.clone(),
        },
    };
    let mut report = kinefuse_check::check(&a.config, &data);
    if quiet {
        report.inputs.clear();
    }
    println!("{report}");
    let n = report.errors();
    if n > 0 {
        bail!("kinefuse check: {n} error{} in {}", if n == 1 { "" } else { "s" }, a.config.display());
    }
    Ok(())
}
