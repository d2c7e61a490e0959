//! The [`FrameSource`] trait (file replays, live QTM stream) and the TRC/C3D replay.

use std::path::{Path, PathBuf};

use kinefuse_io::c3d::read_c3d;
use kinefuse_io::{MarkerTrial, read_trc};
use kinefuse_msgs::{Marker, NAME_LEN, Name};

use crate::Error;

/// A marker of a frame: `valid` = 1 when all three coordinates are finite, else 0 (occluded); the
/// position is passed through as given (NaN when occluded).
#[must_use]
pub fn marker(name: Name, position_m: [f64; 3]) -> Marker {
    let valid = u32::from(position_m.iter().all(|c| c.is_finite()));
    Marker { name, position_m, valid, reserved: 0 }
}

/// One mocap frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Frame {
    /// Frame number of the mocap system (TRC: the `Frame#` column).
    pub frame_number: u64,
    /// Common time base, s (replays: the file's `Time`, bit for bit).
    pub time_s: f64,
    /// Host `CLOCK_MONOTONIC` at reception, ns; `None` = stamp at publication (replays).
    pub host_receive_ns: Option<i64>,
    /// The markers, in the source's order.
    pub markers: Vec<Marker>,
}

/// What [`FrameSource::next_frame`] produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Next {
    /// The frame buffer holds a new frame.
    Frame,
    /// Nothing arrived yet (live stream): the caller checks for a stop request and asks again. Sources
    /// should return this at least every ~100 ms while idle.
    Pending,
    /// The stream has ended.
    End,
}

/// A producer of timestamped marker frames.
///
/// Implemented by [`TrcReplay`]; live mocap clients (NatNet, QTM) implement the same trait and
/// [`crate::run_source`] publishes any of them.
pub trait FrameSource {
    /// What this source reads (file, server), for logs and stats.
    fn describe(&self) -> String;

    /// True when timestamps are a recording that the configured timing paces.
    fn is_replay(&self) -> bool;

    /// The largest number of markers a frame will carry (sizes the slice publisher; larger frames
    /// still work, the publisher reallocates).
    fn max_markers(&self) -> usize;

    /// Reads the next frame into `frame` (every field overwritten, `markers` cleared first).
    fn next_frame(&mut self, frame: &mut Frame) -> Result<Next, Error>;
}

/// A TRC (or C3D) file replayed frame by frame: names in file order, positions in m (as converted by
/// [`read_trc`] / [`read_c3d`]), NaN and `valid = 0` for occluded markers, `time_s` bit for bit (C3D:
/// `(frame - 1) / rate`).
#[derive(Debug)]
pub struct TrcReplay {
    path: PathBuf,
    trial: MarkerTrial,
    names: Vec<Name>,
    next: usize,
}

impl TrcReplay {
    /// Reads `path` with [`read_trc`] (errors name the file and line).
    pub fn open(path: &Path) -> Result<Self, Error> {
        Self::from_trial(read_trc(path)?, path)
    }

    /// Reads a C3D file with [`read_c3d`] (errors name the file and the c3dio error).
    pub fn open_c3d(path: &Path) -> Result<Self, Error> {
        Self::from_trial(read_c3d(path)?, path)
    }

    /// Reads `path` as TRC (`*.trc`) or C3D (`*.c3d`), by its extension (case-insensitive).
    pub fn open_by_extension(path: &Path) -> Result<Self, Error> {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("trc") => Self::open(path),
            Some("c3d") => Self::open_c3d(path),
            _ => Err(Error::Recording {
                path: path.to_path_buf(),
                message: "expected a TRC or C3D marker file (`*.trc`, `*.c3d`)".into(),
            }),
        }
    }

    /// Replays an already-read trial (`path` names it in errors and logs).
    pub fn from_trial(trial: MarkerTrial, path: &Path) -> Result<Self, Error> {
        let bad = |message: String| Error::Recording { path: path.to_path_buf(), message };
        let names = trial
            .marker_names
            .iter()
            .map(|n| Name::new(n).ok_or_else(|| bad(format!("marker name `{n}` is longer than {NAME_LEN} bytes"))))
            .collect::<Result<Vec<_>, _>>()?;
        if names.is_empty() {
            return Err(bad("the trial has no marker".into()));
        }
        let n = trial.time_s.len();
        if trial.frame.len() != n || trial.positions_m.len() != n {
            return Err(bad(format!(
                "{} frame numbers and {} position rows for {n} times",
                trial.frame.len(),
                trial.positions_m.len()
            )));
        }
        Ok(Self { path: path.to_path_buf(), trial, names, next: 0 })
    }

    /// The trial being replayed.
    #[must_use]
    pub fn trial(&self) -> &MarkerTrial {
        &self.trial
    }

    /// Number of frames.
    #[must_use]
    pub fn frames(&self) -> usize {
        self.trial.time_s.len()
    }
}

impl FrameSource for TrcReplay {
    fn describe(&self) -> String {
        self.path.display().to_string()
    }

    fn is_replay(&self) -> bool {
        true
    }

    fn max_markers(&self) -> usize {
        self.names.len()
    }

    fn next_frame(&mut self, frame: &mut Frame) -> Result<Next, Error> {
        let i = self.next;
        let Some(&time_s) = self.trial.time_s.get(i) else { return Ok(Next::End) };
        self.next += 1;
        frame.frame_number = self.trial.frame.get(i).copied().unwrap_or(i as u64 + 1);
        frame.time_s = time_s;
        frame.host_receive_ns = None;
        frame.markers.clear();
        let row = self.trial.positions_m.get(i).map_or(&[][..], Vec::as_slice);
        for (k, &name) in self.names.iter().enumerate() {
            frame.markers.push(marker(name, row.get(k).copied().unwrap_or([f64::NAN; 3])));
        }
        Ok(Next::Frame)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn occluded_markers_are_invalid() {
        let n = Name::new("m").unwrap();
        assert_eq!(marker(n, [1.0, 2.0, 3.0]).valid, 1);
        assert_eq!(marker(n, [f64::NAN; 3]).valid, 0);
        assert_eq!(marker(n, [1.0, f64::NAN, 3.0]).valid, 0);
    }

    #[test]
    fn frames_follow_the_trial() {
        let trial = MarkerTrial {
            marker_names: vec!["A".into(), "B".into()],
            frame: vec![7, 8],
            time_s: vec![0.0, 0.01],
            positions_m: vec![vec![[1.0, 2.0, 3.0], [f64::NAN; 3]], vec![[4.0, 5.0, 6.0]]],
            data_rate_hz: 100.0,
            source: PathBuf::from("t.trc"),
        };
        let mut src = TrcReplay::from_trial(trial, Path::new("t.trc")).unwrap();
        let mut f = Frame::default();
        assert_eq!(src.next_frame(&mut f).unwrap(), Next::Frame);
        assert_eq!((f.frame_number, f.markers.len(), f.markers[1].valid), (7, 2, 0));
        assert_eq!(src.next_frame(&mut f).unwrap(), Next::Frame);
        // A row that stops early (trailing markers missing) gives NaN + invalid.
        assert_eq!((f.frame_number, f.markers[0].valid, f.markers[1].valid), (8, 1, 0));
        assert!(f.markers[1].position_m[0].is_nan());
        assert_eq!(src.next_frame(&mut f).unwrap(), Next::End);
    }

    #[test]
    fn overlong_marker_names_are_rejected() {
        let trial = MarkerTrial { marker_names: vec!["x".repeat(33)], ..MarkerTrial::default() };
        let e = TrcReplay::from_trial(trial, Path::new("t.trc")).unwrap_err().to_string();
        assert!(e.starts_with("t.trc: marker name"), "{e}");
    }
}
