//! Marker trajectories in the OpenSim TRC format.

use std::path::{Path, PathBuf};

use crate::IoError;
use crate::text::{BlankLines, Line, check_name, lines, parse_number, push_f64, read_text, write_text};

/// Marker trajectories of one trial.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MarkerTrial {
    /// Marker names in file order.
    pub marker_names: Vec<String>,
    /// The `Frame#` column.
    pub frame: Vec<u64>,
    /// The `Time` column (s).
    pub time_s: Vec<f64>,
    /// `positions_m[i][k]` = position of marker `k` in frame `i` (m); a missing (occluded)
    /// coordinate is `NaN`.
    pub positions_m: Vec<Vec<[f64; 3]>>,
    /// `DataRate` of the header (Hz).
    pub data_rate_hz: f64,
    /// File the trial was read from.
    pub source: PathBuf,
}

impl MarkerTrial {
    /// Number of frames.
    pub fn n_frames(&self) -> usize {
        self.time_s.len()
    }

    /// Index of the marker called `name`.
    pub fn marker_index(&self, name: &str) -> Option<usize> {
        self.marker_names.iter().position(|n| n == name)
    }

    /// The trajectory of one marker (one position per frame).
    pub fn trajectory(&self, name: &str) -> Option<Vec<[f64; 3]>> {
        let k = self.marker_index(name)?;
        Some(self.positions_m.iter().map(|row| row.get(k).copied().unwrap_or([f64::NAN; 3])).collect())
    }

    /// Number of frames in which marker `k` has at least one missing coordinate.
    pub fn missing_frames(&self, k: usize) -> usize {
        self.positions_m.iter().filter(|row| row.get(k).is_none_or(|p| p.iter().any(|c| c.is_nan()))).count()
    }
}

const AXES: [&str; 3] = ["X", "Y", "Z"];

fn next_line<'a>(
    it: &mut impl Iterator<Item = Line<'a>>,
    path: &Path,
    after: Option<usize>,
    expected: &str,
) -> Result<Line<'a>, IoError> {
    it.next()
        .ok_or_else(|| IoError::format(path, after, format!("file ends inside the TRC header: expected {expected}")))
}

/// Reads an OpenSim TRC (v4) marker file.
///
/// Layout (tab separated): `PathFileType` line; header-keys line; header-values line (needs
/// `DataRate`, `NumFrames`, `NumMarkers`, `Units`); `Frame#  Time  name1 . . name2 ...` (each
/// name heads 3 columns); `X1 Y1 Z1 ...` line; optional blank line; data rows
/// `frame  time  x1 y1 z1 ...`. `Units` `mm`/`cm`/`m` are converted to metres; any other unit is
/// an error. An empty cell is a missing coordinate (`NaN`). Rows may stop early when their
/// trailing markers are missing; trailing empty cells (a final tab) are ignored; a row with extra
/// non-empty cells, a non-number, a truncated last line or a row count different from
/// `NumFrames` is an error naming the line.
pub fn read_trc(path: &Path) -> Result<MarkerTrial, IoError> {
    let text = read_text(path)?;
    parse_trc(&text, path)
}

pub(crate) fn parse_trc(text: &str, path: &Path) -> Result<MarkerTrial, IoError> {
    let mut it = lines(text);
    let head = read_header(&mut it, path)?;
    let marker_names = read_marker_names(&mut it, path, &head)?;
    let rows = read_rows(it, path, &head, &marker_names)?;
    let num_frames = head.num_frames;
    if rows.frame.len() != num_frames {
        return Err(IoError::format(
            path,
            Some(head.values_line),
            format!("header says NumFrames={num_frames}, but the file has {} data rows (truncated?)", rows.frame.len()),
        ));
    }
    let Rows { frame, time_s, positions_m } = rows;
    Ok(MarkerTrial {
        marker_names,
        frame,
        time_s,
        positions_m,
        data_rate_hz: head.data_rate_hz,
        source: path.to_path_buf(),
    })
}

/// What the first three lines of a TRC file say.
struct Header {
    data_rate_hz: f64,
    num_frames: usize,
    num_markers: usize,
    /// Metres per file unit.
    scale: f64,
    /// The 1-based line of the header values (errors about them, and about the frame count, name it).
    values_line: usize,
}

/// Reads the `PathFileType` line, the header-keys line and the header-values line.
fn read_header<'a>(it: &mut impl Iterator<Item = Line<'a>>, path: &Path) -> Result<Header, IoError> {
    let l1 = next_line(it, path, None, "a `PathFileType` line")?;
    if l1.text.split('\t').next().map(str::trim) != Some("PathFileType") {
        return Err(IoError::format(path, Some(l1.no), "expected a TRC file starting with a `PathFileType` line"));
    }
    let l2 = next_line(it, path, Some(l1.no), "the header-keys line (DataRate ...)")?;
    let l3 = next_line(it, path, Some(l2.no), "the header-values line")?;
    let keys: Vec<&str> = l2.text.split('\t').map(str::trim).collect();
    let values: Vec<&str> = l3.text.split('\t').map(str::trim).collect();
    let get = |key: &str| -> Result<&str, IoError> {
        let j = keys
            .iter()
            .position(|k| k.eq_ignore_ascii_case(key))
            .ok_or_else(|| IoError::format(path, Some(l2.no), format!("expected a `{key}` entry in the TRC header")))?;
        match values.get(j) {
            Some(v) if !v.is_empty() => Ok(v),
            _ => Err(IoError::format(path, Some(l3.no), format!("expected a value for `{key}` in the TRC header"))),
        }
    };
    let rate_s = get("DataRate")?;
    let data_rate_hz = rate_s
        .parse::<f64>()
        .ok()
        .filter(|r| r.is_finite() && *r > 0.0)
        .ok_or_else(|| IoError::value(path, Some(l3.no), "DataRate", "a positive number (Hz)", rate_s))?;
    let count = |key: &str| -> Result<usize, IoError> {
        let v = get(key)?;
        v.parse::<usize>().map_err(|_| IoError::value(path, Some(l3.no), key, "a non-negative integer", v))
    };
    let num_frames = count("NumFrames")?;
    let num_markers = count("NumMarkers")?;
    let units = get("Units")?;
    let scale = match units.to_ascii_lowercase().as_str() {
        "m" => 1.0,
        "cm" => 1e-2,
        "mm" => 1e-3,
        _ => return Err(IoError::value(path, Some(l3.no), "Units", "`m`, `cm` or `mm`", units)),
    };
    Ok(Header { data_rate_hz, num_frames, num_markers, scale, values_line: l3.no })
}

/// Reads the `Frame#  Time  <marker names>` line and checks the `X1  Y1  Z1 ...` line after it.
fn read_marker_names<'a>(
    it: &mut impl Iterator<Item = Line<'a>>,
    path: &Path,
    head: &Header,
) -> Result<Vec<String>, IoError> {
    let num_markers = head.num_markers;
    let l4 = next_line(it, path, Some(head.values_line), "the `Frame#  Time  <marker names>` line")?;
    let f4: Vec<&str> = l4.text.split('\t').map(str::trim).collect();
    if f4.first() != Some(&"Frame#") || !f4.get(1).is_some_and(|t| t.eq_ignore_ascii_case("Time")) {
        return Err(IoError::format(
            path,
            Some(l4.no),
            "expected the marker-name line to start with `Frame#` and `Time`",
        ));
    }
    let mut marker_names = Vec::with_capacity(num_markers);
    for (i, f) in f4.iter().enumerate().skip(2) {
        if f.is_empty() {
            continue;
        }
        if (i - 2) % 3 != 0 {
            return Err(IoError::format(
                path,
                Some(l4.no),
                format!(
                    "marker name `{f}` is in field {}, expected each name to head a group of 3 columns (fields 3, 6, 9, ...)",
                    i + 1
                ),
            ));
        }
        marker_names.push((*f).to_string());
    }
    if marker_names.len() != num_markers {
        return Err(IoError::format(
            path,
            Some(l4.no),
            format!("header says NumMarkers={num_markers}, but the marker-name line has {} names", marker_names.len()),
        ));
    }
    let l5 = next_line(it, path, Some(l4.no), "the `X1  Y1  Z1 ...` line")?;
    let first_coord = l5.text.split('\t').map(str::trim).find(|f| !f.is_empty());
    if num_markers > 0 && !first_coord.is_some_and(|f| f.starts_with(['X', 'x'])) {
        return Err(IoError::format(
            path,
            Some(l5.no),
            format!("expected the coordinate-label line `X1  Y1  Z1 ...`, found `{}`", first_coord.unwrap_or("")),
        ));
    }
    Ok(marker_names)
}

/// The data rows of a TRC file.
struct Rows {
    frame: Vec<u64>,
    time_s: Vec<f64>,
    positions_m: Vec<Vec<[f64; 3]>>,
}

/// Reads the data rows after the coordinate-label line.
fn read_rows<'a>(
    it: impl Iterator<Item = Line<'a>>,
    path: &Path,
    head: &Header,
    marker_names: &[String],
) -> Result<Rows, IoError> {
    let (num_frames, num_markers) = (head.num_frames, head.num_markers);
    let width = 2 + 3 * num_markers;
    let coord_names: Vec<String> =
        marker_names.iter().flat_map(|m| AXES.iter().map(move |a| format!("{m} {a}"))).collect();
    let mut frame = Vec::with_capacity(num_frames);
    let mut time_s = Vec::with_capacity(num_frames);
    let mut positions_m = Vec::with_capacity(num_frames);
    let mut blanks = BlankLines::default();
    let mut fields: Vec<&str> = Vec::with_capacity(width + 1);
    for l in it {
        if l.is_blank() {
            blanks.push(l.no);
            continue;
        }
        let pending = blanks.take();
        if let Some(b) = pending.first()
            && !frame.is_empty()
        {
            return Err(IoError::format(path, Some(*b), "expected a data row, found a blank line inside the data"));
        }
        fields.clear();
        fields.extend(l.text.split('\t'));
        while fields.len() > width && fields.last().is_some_and(|f| f.trim().is_empty()) {
            fields.pop();
        }
        check_row_width(&fields, &l, width, marker_names, path)?;
        let f0 = fields.first().copied().unwrap_or("");
        let fr = parse_frame(f0)
            .ok_or_else(|| IoError::value(path, Some(l.no), "Frame#", "a frame number (non-negative integer)", f0))?;
        let f1 = fields.get(1).copied().unwrap_or("");
        let t = parse_number(f1)
            .filter(|t| t.is_finite())
            .ok_or_else(|| IoError::value(path, Some(l.no), "Time", "a time (finite number)", f1))?;
        let mut row = vec![[f64::NAN; 3]; num_markers];
        let coords = fields.iter().skip(2).zip(&coord_names);
        for (c, (f, cname)) in coords.enumerate() {
            let v = parse_number(f).ok_or_else(|| IoError::value(path, Some(l.no), cname, "a number", f))?;
            if let Some(slot) = row.get_mut(c / 3).and_then(|p| p.get_mut(c % 3)) {
                *slot = v * head.scale;
            }
        }
        frame.push(fr);
        time_s.push(t);
        positions_m.push(row);
    }
    Ok(Rows { frame, time_s, positions_m })
}

/// A row of `fields.len()` fields (trailing empty ones dropped) is fine when it has `width`, or fewer that
/// stop at a marker's X/Y/Z group on a terminated line; else the error.
fn check_row_width(
    fields: &[&str],
    l: &Line<'_>,
    width: usize,
    marker_names: &[String],
    path: &Path,
) -> Result<(), IoError> {
    let found = fields.len();
    if found > width {
        return Err(IoError::format(path, Some(l.no), format!("expected {width} fields, found {found}")));
    }
    if found < width {
        if !l.terminated {
            return Err(IoError::format(
                path,
                Some(l.no),
                format!("file ends in the middle of a row (truncated?): expected {width} fields, found {found}"),
            ));
        }
        if found < 2 {
            return Err(IoError::format(
                path,
                Some(l.no),
                format!("expected {width} fields (at least `Frame#` and `Time`), found {found}"),
            ));
        }
        let partial = (found - 2) % 3;
        let partial_filled = fields.iter().skip(found - partial).any(|f| !f.trim().is_empty());
        if partial_filled {
            let k = (found - 2) / 3;
            return Err(IoError::format(
                path,
                Some(l.no),
                format!(
                    "row ends inside the X/Y/Z group of marker `{}`: expected {width} fields, found {found}",
                    marker_names.get(k).map_or("?", String::as_str)
                ),
            ));
        }
    }
    Ok(())
}

fn parse_frame(s: &str) -> Option<u64> {
    let t = s.trim();
    t.parse::<u64>().ok().or_else(|| {
        // Some writers store the frame number as a float (`12.0`).
        let v = t.parse::<f64>().ok()?;
        (v >= 0.0 && v.fract() == 0.0 && v < 9.0e15).then_some(v as u64)
    })
}

/// Writes a TRC v4 file in metres (`Units=m`) with full `f64` precision; `NaN` coordinates are
/// written as empty cells. `CameraRate`/`OrigDataRate` = `data_rate_hz`,
/// `OrigDataStartFrame` = the first frame number. Fails without writing if the lengths of
/// `frame`, `time_s` and `positions_m` differ, a row does not have one position per marker, or a
/// marker name is empty or contains a tab or line break.
pub fn write_trc(path: &Path, trial: &MarkerTrial) -> Result<(), IoError> {
    let n = trial.time_s.len();
    let m = trial.marker_names.len();
    if trial.frame.len() != n || trial.positions_m.len() != n {
        return Err(IoError::invalid_input(
            path,
            format!(
                "frame ({}), time_s ({n}) and positions_m ({}) must have the same length",
                trial.frame.len(),
                trial.positions_m.len()
            ),
        ));
    }
    if let Some(i) = trial.positions_m.iter().position(|r| r.len() != m) {
        return Err(IoError::invalid_input(
            path,
            format!(
                "frame index {i} has {} positions, expected one per marker ({m})",
                trial.positions_m.get(i).map_or(0, Vec::len)
            ),
        ));
    }
    if !(trial.data_rate_hz.is_finite() && trial.data_rate_hz > 0.0) {
        return Err(IoError::invalid_input(
            path,
            format!("data_rate_hz must be a positive number, found {}", trial.data_rate_hz),
        ));
    }
    if let Some(i) = trial.time_s.iter().position(|t| !t.is_finite()) {
        return Err(IoError::invalid_input(path, format!("time_s[{i}] is not finite")));
    }
    for name in &trial.marker_names {
        check_name(path, "marker name", name, &['\t'])?;
        if name.trim().is_empty() || name.trim() != name {
            return Err(IoError::invalid_input(
                path,
                format!("marker name `{name}` must be non-empty without surrounding spaces"),
            ));
        }
    }
    let file_name = path.file_name().map_or_else(String::new, |f| f.to_string_lossy().into_owned());
    let mut rate = String::new();
    push_f64(&mut rate, trial.data_rate_hz, "");
    let first_frame = trial.frame.first().copied().unwrap_or(1);

    let mut out = String::with_capacity(12 * (n + 5) * (3 * m + 2) + 500);
    out.push_str(&format!("PathFileType\t4\t(X/Y/Z)\t{file_name}\n"));
    out.push_str(
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n",
    );
    out.push_str(&format!("{rate}\t{rate}\t{n}\t{m}\tm\t{rate}\t{first_frame}\t{n}\n"));
    out.push_str("Frame#\tTime");
    for name in &trial.marker_names {
        out.push('\t');
        out.push_str(name);
        out.push_str("\t\t");
    }
    out.push_str("\n\t");
    for k in 1..=m {
        out.push_str(&format!("\tX{k}\tY{k}\tZ{k}"));
    }
    out.push_str("\n\n");
    for ((fr, t), row) in trial.frame.iter().zip(&trial.time_s).zip(&trial.positions_m) {
        out.push_str(&fr.to_string());
        out.push('\t');
        push_f64(&mut out, *t, "");
        for p in row {
            for c in p {
                out.push('\t');
                push_f64(&mut out, *c, "");
            }
        }
        out.push('\n');
    }
    write_text(path, &out)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const HEAD: &str = "PathFileType\t4\t(X/Y/Z)\tx.trc\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\n100\t100\t2\t2\tmm\nFrame#\tTime\tA\t\t\tB\t\t\n\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n\n";

    fn parse(s: &str) -> Result<MarkerTrial, IoError> {
        parse_trc(s, Path::new("x.trc"))
    }

    #[test]
    fn short_rows_and_units() {
        let s = format!("{HEAD}1\t0\t1\t2\t3\n2\t0.01\t\t\t\t4\t5\t6\t\n");
        let t = parse(&s).unwrap();
        assert_eq!(t.marker_names, ["A", "B"]);
        assert_eq!(t.frame, [1, 2]);
        assert_eq!(t.positions_m[0][0], [0.001, 0.002, 0.003]);
        assert!(t.positions_m[0][1][0].is_nan());
        assert!(t.positions_m[1][0][1].is_nan());
        assert_eq!(t.positions_m[1][1], [0.004, 0.005, 0.006]);
        assert_eq!(t.missing_frames(0), 1);
        assert_eq!(t.data_rate_hz, 100.0);
    }

    #[test]
    fn bad_rows() {
        let e = parse(&format!("{HEAD}1\t0\t1\t2\t3\t4\t5\t6\t7\n2\t0\n")).unwrap_err();
        assert_eq!(e.to_string(), "x.trc:7: expected 8 fields, found 9");
        let e = parse(&format!("{HEAD}1\t0\t1\t2\n2\t0\n")).unwrap_err();
        assert_eq!(e.line(), Some(7));
        let e = parse(&format!("{HEAD}1\t0\t1\t2\t3\n2\t0.01\t1")).unwrap_err();
        assert_eq!(e.line(), Some(8));
        assert!(e.to_string().contains("truncated"));
        let e = parse(&format!("{HEAD}1\t0\t1\t2\t3\n")).unwrap_err();
        assert_eq!(e.line(), Some(3), "{e}");
        let e = parse(&format!("{HEAD}1\t0\t1\tabc\t3\n2\t0\n")).unwrap_err();
        assert_eq!(e.to_string(), "x.trc:7: column `A Y`: expected a number, found `abc`");
        let e = parse(&format!("{HEAD}1.5\t0\t1\t2\t3\n2\t0\n")).unwrap_err();
        assert_eq!(e.line(), Some(7));
        let e = parse(&format!("{HEAD}1\t0\t1\t2\t3\n\n2\t0\n")).unwrap_err();
        assert_eq!(e.line(), Some(8));
        let e = parse(&HEAD.replace("\tmm\n", "\tin\n")).unwrap_err();
        assert_eq!(e.line(), Some(3));
        let e = parse(&HEAD.replace("A\t\t\tB", "A\t\tB\t")).unwrap_err();
        assert_eq!(e.line(), Some(4));
        assert!(parse("").is_err());
        assert!(parse("PathFileType\t4\n").is_err());
    }
}
