//! The streamed estimate exports: `states.csv` row by row as estimates arrive, `states.mot` at the end.
//!
//! * `states.csv`: the header (columns of [`kinefuse_batch::output::states_columns`], joints in the
//!   estimator config's order) is written when the writer is created, at the start of the recording; each
//!   estimate is appended as it arrives ([`kinefuse_batch::output::state_row_values`] formatted by
//!   [`kinefuse_io::CsvRowWriter`], the same numbers as `kinefuse_io::write_csv_table`), whole rows only,
//!   and handed to the OS at every [`StatesWriter::flush`] (the recorder's MCAP flush schedule). Memory is a
//!   64 KiB buffer plus one row, whatever the length of the recording; after a crash the file holds every
//!   row up to the last flush (or the last full buffer), ending with a complete line.
//! * `states.mot`: its header carries `nRows`, unknown until the end, and must stay byte-identical to
//!   `kinefuse estimate`'s (no padded placeholder), so it is written by [`StatesWriter::finish`] from the
//!   closed `states.csv`, re-read line by line (constant memory). The angles are the CSV's values parsed
//!   back (exact: shortest round-trip text), converted to degrees for revolute joints as before. A crashed
//!   recorder leaves no `states.mot`; `states.csv` holds everything it would have.

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use kinefuse_batch::output::{StateRow, state_row_values, states_columns};
use kinefuse_io::{CsvRowWriter, MotRowWriter};
use kinefuse_msgs::StateEstimate;

use crate::{STATES_CSV, STATES_MOT, StatesStats};

/// Writes `states.csv` while the estimates arrive and `states.mot` at the end.
#[derive(Debug)]
pub struct StatesWriter {
    names: Vec<String>,
    revolute: Vec<bool>,
    csv_path: PathBuf,
    csv: CsvRowWriter<File>,
    /// `(q, q̇, τ)` and the standard deviations of the current estimate (reused).
    x: Vec<f64>,
    sd: Vec<f64>,
    /// The current row's values (reused).
    row: Vec<f64>,
    dirty: bool,
    skipped: u64,
}

impl StatesWriter {
    /// Creates `dir/states.csv` with its header row (on disk at the first [`StatesWriter::flush`]), for the
    /// joints `names` (`revolute[j]`: angles in degrees in `states.mot`).
    pub fn create(dir: &Path, names: Vec<String>, revolute: Vec<bool>) -> anyhow::Result<Self> {
        let csv_path = dir.join(STATES_CSV);
        let csv = CsvRowWriter::create(&csv_path, &states_columns(&names))?;
        let n3 = 3 * names.len();
        Ok(Self {
            row: Vec::with_capacity(2 * n3 + 4),
            x: Vec::with_capacity(n3),
            sd: Vec::with_capacity(n3),
            names,
            revolute,
            csv_path,
            csv,
            dirty: false,
            skipped: 0,
        })
    }

    /// Joint names.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Rows written so far.
    pub fn rows(&self) -> usize {
        self.csv.rows()
    }

    /// Estimates left out so far (`n_joints` differs from the config's joint count).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Whether rows were appended since the last flush.
    pub fn dirty(&self) -> bool {
        self.dirty
    }

    /// Appends `e` as a row; `Ok(false)` (and counted as skipped) when its joint count is not the config's.
    pub fn push(&mut self, e: &StateEstimate) -> anyhow::Result<bool> {
        let n = self.names.len();
        if e.n_joints as usize != n {
            self.skipped += 1;
            return Ok(false);
        }
        self.x.clear();
        self.sd.clear();
        for a in [&e.q_rad, &e.qd_radps, &e.tau_nm] {
            self.x.extend_from_slice(&a[..n]);
        }
        for a in [&e.sd_q_rad, &e.sd_qd_radps, &e.sd_tau_nm] {
            self.sd.extend_from_slice(&a[..n]);
        }
        let r =
            StateRow { t_s: e.time_s, x: &self.x, sd: &self.sd, rows: e.rows as usize, nis: e.nis, status: e.status };
        state_row_values(n, &r, &mut self.row);
        self.csv.write_row(&self.row)?;
        self.dirty = true;
        Ok(true)
    }

    /// Hands the rows written so far to the OS: `states.csv` is then readable up to here.
    pub fn flush(&mut self) -> anyhow::Result<()> {
        self.csv.flush()?;
        self.dirty = false;
        Ok(())
    }

    /// Closes `states.csv` and writes `states.mot` from it (both in `dir`, the folder given to
    /// [`StatesWriter::create`]).
    pub fn finish(self) -> anyhow::Result<StatesStats> {
        let rows = self.csv.rows();
        let file = self.csv.finish()?;
        file.sync_all().with_context(|| format!("{}: sync", self.csv_path.display()))?;
        drop(file);
        let mot = self.csv_path.with_file_name(STATES_MOT);
        write_mot_from_csv(&self.csv_path, &mot, &self.names, &self.revolute, rows)?;
        Ok(StatesStats { joint_names: self.names, rows, skipped: self.skipped })
    }
}

/// `states.mot` (time + joint angles, degrees for revolute joints) from the `rows` rows of `states.csv`,
/// one line at a time.
fn write_mot_from_csv(csv: &Path, mot: &Path, names: &[String], revolute: &[bool], rows: usize) -> anyhow::Result<()> {
    let n = names.len();
    let mut r = BufReader::new(File::open(csv).with_context(|| format!("cannot read {}", csv.display()))?);
    let mut w = MotRowWriter::create(mot, "kinefuse estimate", names, rows, true)?;
    let mut line = String::new();
    let mut values = Vec::with_capacity(n + 1);
    let mut no = 0usize;
    loop {
        line.clear();
        if r.read_line(&mut line).with_context(|| format!("cannot read {}", csv.display()))? == 0 {
            break;
        }
        no += 1;
        if no == 1 {
            continue; // the header
        }
        values.clear();
        // time_s, then q_<joint> for every joint (the first 1 + n columns).
        for (k, f) in line.trim_end_matches('\n').split(',').take(n + 1).enumerate() {
            let v = if f.is_empty() {
                f64::NAN
            } else {
                f.parse::<f64>().with_context(|| format!("{}:{no}: `{f}` is not a number", csv.display()))?
            };
            let angle = k > 0 && revolute.get(k - 1).copied().unwrap_or(false);
            values.push(if angle { v.to_degrees() } else { v });
        }
        if values.len() != n + 1 {
            bail!("{}:{no}: expected at least {} fields", csv.display(), n + 1);
        }
        w.write_row(&values).with_context(|| format!("{}:{no}", csv.display()))?;
    }
    w.finish()?;
    Ok(())
}
