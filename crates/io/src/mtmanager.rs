//! Xsens MT Manager ASCII exports (`.txt`, one IMU per file), e.g. the MTw files of OpenSense's examples.
//!
//! Layout: `// key: value` comment lines (`// Update Rate: 100.0Hz`, `// DeviceId: 00B421E6`, ...), then a
//! tab-separated header line (`PacketCounter  SampleTimeFine  Acc_X  Acc_Y  Acc_Z  Gyr_X ...  Mat[1][1]
//! Mat[2][1] ...`), then one tab-separated row per sample. The counter is zero-padded (`00472`). Absent
//! values are empty fields (newer exports write `NaN`): both become `NaN`.
//!
//! Units as exported by MT Manager: `Acc_*` specific force in m/s² (the accelerometer reading, +9.81 up at
//! rest; `FreeAcc_*` is gravity-removed and deliberately **not** accepted as accelerometer data), `Gyr_*` in
//! rad/s, `Mat[i][j]` = element (row i, column j) of the sensor-to-global rotation matrix (1-based; the
//! columns appear column-major, but each is read by its name).

use std::path::Path;

use crate::IoError;
use crate::imu::{ImuChannels, ImuRecording};
use crate::text::{Line, lines, parse_number, read_text};

/// SampleTimeFine ticks per second.
pub const SAMPLE_TIME_FINE_HZ: f64 = 10_000.0;

/// Everything read from one MT Manager export.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MtManagerExport {
    /// `// key: value` comment lines, in file order (keys and values trimmed).
    pub header: Vec<(String, String)>,
    /// The column names of the header line.
    pub columns: Vec<String>,
    /// `PacketCounter` per sample, unwrapped past 65535 (`None` without the column).
    pub packet_counter: Option<Vec<u64>>,
    /// The sample rate from the header (`Update Rate` or `Sample rate`), Hz.
    pub rate_hz: Option<f64>,
    /// The IMU (gyro rad/s, accel m/s²) and the sample times, s from the first sample: from
    /// `SampleTimeFine` (10 kHz ticks, unwrapped past 2³²) when present, else `PacketCounter / rate`.
    pub recording: ImuRecording,
    /// `orientation[i][r][c]` = sensor-to-global rotation matrix of sample `i` (`Mat[r+1][c+1]`), when the
    /// file has all nine `Mat` columns; missing entries are `NaN`.
    pub orientation: Option<Vec<[[f64; 3]; 3]>>,
    /// The 1-based line of each sample.
    pub row_lines: Vec<usize>,
}

impl MtManagerExport {
    /// Value of a header key (case-insensitive).
    #[must_use]
    pub fn header_value(&self, key: &str) -> Option<&str> {
        self.header.iter().find(|(k, _)| k.eq_ignore_ascii_case(key)).map(|(_, v)| v.as_str())
    }
}

/// Reads an MT Manager export as an [`ImuRecording`] of one IMU called `name` (default: the file stem).
pub fn read_mtmanager_imu(path: &Path, name: Option<&str>) -> Result<ImuRecording, IoError> {
    let mut export = read_mtmanager(path)?;
    if let (Some(n), Some(imu)) = (name, export.recording.imus.first_mut()) {
        imu.name = n.to_string();
    }
    Ok(export.recording)
}

/// Reads an MT Manager export (see the module docs); the IMU is named after the file stem.
pub fn read_mtmanager(path: &Path) -> Result<MtManagerExport, IoError> {
    let text = read_text(path)?;
    let name = path.file_stem().map_or_else(|| "imu".to_string(), |s| s.to_string_lossy().into_owned());
    parse_mtmanager(&text, path, &name)
}

/// Parses the text of an export (`path` names it in errors, `name` names the IMU).
pub fn parse_mtmanager(text: &str, path: &Path, name: &str) -> Result<MtManagerExport, IoError> {
    let mut it = lines(text);
    let mut out = MtManagerExport::default();
    let header_line = read_header(&mut it, path, &mut out)?;
    let cols = find_columns(&header_line, path, &mut out)?;
    let rows = read_rows(it, path, &cols, &mut out)?;
    let time_s = sample_times(&rows, path, &out)?;
    out.packet_counter = cols.counter.map(|_| rows.counters);
    out.orientation = cols.mat.map(|_| rows.orientation);
    out.recording = ImuRecording {
        time_s,
        imus: vec![ImuChannels { name: name.to_string(), gyro_radps: rows.gyro, accel_mps2: rows.accel }],
    };
    Ok(out)
}

/// The columns a sample row is read from.
struct Columns {
    acc: [usize; 3],
    gyr: [usize; 3],
    counter: Option<usize>,
    stf: Option<usize>,
    /// The nine `Mat[r][c]` columns, row-major, when all are present.
    mat: Option<Vec<usize>>,
}

/// The values of the sample rows, before they are timed.
#[derive(Default)]
struct Rows {
    /// Unwrapped `PacketCounter` per row (empty without the column).
    counters: Vec<u64>,
    /// Unwrapped `SampleTimeFine` per row (`None` without the column or the value).
    ticks: Vec<Option<u64>>,
    gyro: Vec<[f64; 3]>,
    accel: Vec<[f64; 3]>,
    orientation: Vec<[[f64; 3]; 3]>,
}

/// Reads the `// key: value` comment lines into `out.header` and returns the column header line.
fn read_header<'a>(
    it: &mut impl Iterator<Item = Line<'a>>,
    path: &Path,
    out: &mut MtManagerExport,
) -> Result<Line<'a>, IoError> {
    loop {
        let Some(l) = it.next() else {
            return Err(IoError::format(
                path,
                None,
                "file ends before the column header line (`PacketCounter  SampleTimeFine  Acc_X ...`)",
            ));
        };
        let t = l.text.trim();
        if t.is_empty() {
            continue;
        }
        if let Some(c) = t.strip_prefix("//") {
            if let Some((k, v)) = c.split_once(':') {
                out.header.push((k.trim().to_string(), v.trim().to_string()));
            }
            continue;
        }
        return Ok(l);
    }
}

/// Sets `out.columns` and `out.rate_hz` from the header line and the header, and finds the columns to read;
/// an error when the accelerometer or gyroscope columns, or what times the samples, are missing.
fn find_columns(header_line: &Line<'_>, path: &Path, out: &mut MtManagerExport) -> Result<Columns, IoError> {
    out.columns = header_line.text.split('\t').map(|s| s.trim().to_string()).collect();
    while out.columns.last().is_some_and(String::is_empty) {
        out.columns.pop();
    }
    let col = |n: &str| out.columns.iter().position(|c| c == n);
    let missing = |n: &str| IoError::MissingColumn {
        path: path.to_path_buf(),
        line: Some(header_line.no),
        column: n.to_string(),
        available: out.columns.clone(),
    };
    let req = |n: &str| col(n).ok_or_else(|| missing(n));
    let acc = [req("Acc_X")?, req("Acc_Y")?, req("Acc_Z")?];
    let gyr = [req("Gyr_X")?, req("Gyr_Y")?, req("Gyr_Z")?];
    let counter_col = col("PacketCounter");
    let stf_col = col("SampleTimeFine");
    let mat_cols: Option<Vec<usize>> =
        (1..=3).flat_map(|r| (1..=3).map(move |c| format!("Mat[{r}][{c}]"))).map(|n| col(&n)).collect();
    out.rate_hz = ["Update Rate", "Sample rate", "Sample Rate", "Output Rate"]
        .iter()
        .find_map(|k| out.header_value(k))
        .and_then(leading_number)
        .filter(|r| r.is_finite() && *r > 0.0);
    if stf_col.is_none() && (counter_col.is_none() || out.rate_hz.is_none()) {
        return Err(IoError::format(
            path,
            Some(header_line.no),
            "expected a `SampleTimeFine` column, or a `PacketCounter` column and an `// Update Rate: <Hz>` header line, to time the samples",
        ));
    }
    Ok(Columns { acc, gyr, counter: counter_col, stf: stf_col, mat: mat_cols })
}

/// Reads the sample rows after the header line (their line numbers into `out.row_lines`).
fn read_rows<'a>(
    it: impl Iterator<Item = Line<'a>>,
    path: &Path,
    cols: &Columns,
    out: &mut MtManagerExport,
) -> Result<Rows, IoError> {
    let width = out.columns.len();
    let mut rows = Rows::default();
    let mut fields: Vec<&str> = Vec::with_capacity(width + 1);
    let mut last_counter: Option<(u64, u64)> = None; // (raw, unwrapped)
    let mut last_stf: Option<(u64, u64)> = None;
    for l in it {
        if l.is_blank() {
            continue;
        }
        fields.clear();
        fields.extend(l.text.split('\t'));
        while fields.len() > width && fields.last().is_some_and(|f| f.trim().is_empty()) {
            fields.pop();
        }
        if fields.len() != width {
            let cut = if l.terminated { "" } else { " (file ends in the middle of a row: truncated?)" };
            return Err(IoError::format(
                path,
                Some(l.no),
                format!("expected {width} tab-separated fields like the header, found {}{cut}", fields.len()),
            ));
        }
        let num = |j: usize| -> Result<f64, IoError> {
            let f = fields.get(j).copied().unwrap_or("");
            parse_number(f).ok_or_else(|| {
                IoError::value(path, Some(l.no), out.columns.get(j).map_or("?", String::as_str), "a number", f)
            })
        };
        let int = |j: usize, modulus: u64| -> Result<Option<u64>, IoError> {
            let f = fields.get(j).copied().unwrap_or("").trim();
            if f.is_empty() || f.eq_ignore_ascii_case("nan") {
                return Ok(None);
            }
            f.parse::<u64>().ok().filter(|v| *v < modulus).map(Some).ok_or_else(|| {
                IoError::value(
                    path,
                    Some(l.no),
                    out.columns.get(j).map_or("?", String::as_str),
                    format!("an integer in 0..{modulus}"),
                    f,
                )
            })
        };
        if let Some(j) = cols.counter {
            let raw = int(j, 1 << 16)?
                .ok_or_else(|| IoError::value(path, Some(l.no), "PacketCounter", "a packet counter (integer)", ""))?;
            let unwrapped = unwrap(&mut last_counter, raw, 1 << 16);
            rows.counters.push(unwrapped);
        }
        match cols.stf {
            Some(j) => rows.ticks.push(int(j, 1 << 32)?.map(|raw| unwrap(&mut last_stf, raw, 1 << 32))),
            None => rows.ticks.push(None),
        }
        let (acc, gyr) = (cols.acc, cols.gyr);
        rows.gyro.push([num(gyr[0])?, num(gyr[1])?, num(gyr[2])?]);
        rows.accel.push([num(acc[0])?, num(acc[1])?, num(acc[2])?]);
        if let Some(m) = &cols.mat {
            let mut r = [[f64::NAN; 3]; 3];
            for (k, &j) in m.iter().enumerate() {
                r[k / 3][k % 3] = num(j)?;
            }
            rows.orientation.push(r);
        }
        out.row_lines.push(l.no);
    }
    Ok(rows)
}

/// The sample times: SampleTimeFine where present; rows without it from the packet counter and the rate.
/// An error when a sample cannot be timed or is not after the previous one.
fn sample_times(rows: &Rows, path: &Path, out: &MtManagerExport) -> Result<Vec<f64>, IoError> {
    let (counters, ticks) = (&rows.counters, &rows.ticks);
    let n = rows.gyro.len();
    let mut time_s = Vec::with_capacity(n);
    let t0_ticks = ticks.iter().flatten().next().copied();
    let c0 = counters.first().copied();
    for i in 0..n {
        let from_counter = |anchor_ticks: Option<(u64, u64)>| -> Option<f64> {
            let rate = out.rate_hz?;
            let c = *counters.get(i)?;
            match anchor_ticks {
                // Relative to a row that has both: keeps the two time bases aligned.
                Some((ac, at)) => {
                    Some((at as f64 - t0_ticks? as f64) / SAMPLE_TIME_FINE_HZ + (c as f64 - ac as f64) / rate)
                }
                None => Some((c - c0?) as f64 / rate),
            }
        };
        let t = match (ticks.get(i).copied().flatten(), t0_ticks) {
            (Some(t), Some(t0)) => Some((t - t0) as f64 / SAMPLE_TIME_FINE_HZ),
            _ => {
                // The nearest earlier sample that has both, else the first later one.
                let both = |k: usize| Some((*counters.get(k)?, ticks.get(k).copied().flatten()?));
                let anchor = (0..i).rev().find_map(both).or_else(|| (i..n).find_map(both));
                from_counter(anchor)
            }
        };
        let t = t.ok_or_else(|| {
            IoError::format(
                path,
                out.row_lines.get(i).copied(),
                "expected a SampleTimeFine value (or a PacketCounter and an `Update Rate` header) to time this sample",
            )
        })?;
        time_s.push(t);
    }
    if let Some(i) = (1..n).find(|&i| time_s[i] <= time_s[i - 1]) {
        return Err(IoError::format(
            path,
            out.row_lines.get(i).copied(),
            format!("sample time {} s is not after the previous one ({} s)", time_s[i], time_s[i - 1]),
        ));
    }
    Ok(time_s)
}

/// Unwraps a counter that wraps at `modulus` (each step forward is taken as less than one wrap).
fn unwrap(last: &mut Option<(u64, u64)>, raw: u64, modulus: u64) -> u64 {
    let v = match *last {
        None => raw,
        Some((prev_raw, prev)) => prev + (raw + modulus - prev_raw) % modulus,
    };
    *last = Some((raw, v));
    v
}

/// `100.0Hz` → 100.
fn leading_number(s: &str) -> Option<f64> {
    let t = s.trim();
    let end =
        t.find(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == '+' || c == 'e')).unwrap_or(t.len());
    t.get(..end)?.parse().ok()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const FILE: &str = "// Start Time: Unknown\n// Update Rate: 100.0Hz\n// Filter Profile: human (46.1)\n\
        // Firmware Version: 4.0.2\n\
        PacketCounter\tSampleTimeFine\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\tMat[1][1]\tMat[2][1]\tMat[3][1]\tMat[1][2]\tMat[2][2]\tMat[3][2]\tMat[1][3]\tMat[2][3]\tMat[3][3]\t\n\
        65535\t4294967250\t0.1\t0.2\t9.81\t0.01\t0.02\t0.03\t1\t0\t0\t0\t1\t0\t0\t0\t1\t\n\
        00000\t54\t\t0.2\t9.8\t0.01\tNaN\t0.03\t0\t1\t0\t-1\t0\t0\t0\t0\t1\t\n\
        00001\t\t0.1\t0.2\t9.8\t0.01\t0.02\t0.03\t1\t0\t0\t0\t1\t0\t0\t0\t1\n";

    fn parse(s: &str) -> Result<MtManagerExport, IoError> {
        parse_mtmanager(s, Path::new("mt.txt"), "pelvis_imu")
    }

    #[test]
    fn parses_rows_wraps_and_missing_values() {
        let e = parse(FILE).unwrap();
        assert_eq!(e.header_value("update rate"), Some("100.0Hz"));
        assert_eq!(e.rate_hz, Some(100.0));
        assert_eq!(e.packet_counter.as_deref(), Some(&[65535, 65536, 65537][..]));
        let r = &e.recording;
        // STF wraps at 2^32: 4294967250 -> 54 is 100 ticks = 0.01 s; the third row has no STF and is timed
        // from its counter (one packet after the second row at 100 Hz).
        assert_eq!(r.time_s.len(), 3);
        assert!((r.time_s[1] - 0.01).abs() < 1e-12 && (r.time_s[2] - 0.02).abs() < 1e-12, "{:?}", r.time_s);
        let imu = &r.imus[0];
        assert_eq!(imu.name, "pelvis_imu");
        assert_eq!(imu.accel_mps2[0], [0.1, 0.2, 9.81]);
        assert!(imu.accel_mps2[1][0].is_nan() && imu.gyro_radps[1][1].is_nan());
        // Mat[i][j] = row i, column j, whatever the column order.
        let m = &e.orientation.as_ref().unwrap()[1];
        assert_eq!(m[0], [0.0, -1.0, 0.0]);
        assert_eq!(m[1], [1.0, 0.0, 0.0]);
        assert_eq!(e.row_lines, [6, 7, 8]);
    }

    #[test]
    fn errors_name_line_and_column() {
        let e = parse(&FILE.replace("\t9.81\t", "\tx\t")).unwrap_err().to_string();
        assert_eq!(e, "mt.txt:6: column `Acc_Z`: expected a number, found `x`");
        let e = parse(&FILE.replace("Gyr_Y", "FreeAcc_Y")).unwrap_err().to_string();
        assert!(e.starts_with("mt.txt:5: missing column `Gyr_Y`"), "{e}");
        let e = parse(&FILE[..FILE.len() - 5]).unwrap_err().to_string();
        assert!(e.starts_with("mt.txt:8: expected 17") && e.contains("truncated"), "{e}");
        let e = parse("// a: b\n").unwrap_err().to_string();
        assert!(e.contains("file ends before the column header"), "{e}");
        let no_time = "Acc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\n1\t2\t3\t4\t5\t6\n";
        assert!(parse(no_time).unwrap_err().to_string().contains("SampleTimeFine"));
        let e = parse(&FILE.replace("00001\t", "0000x\t")).unwrap_err().to_string();
        assert!(e.starts_with("mt.txt:8: column `PacketCounter`"), "{e}");
    }

    #[test]
    fn no_panic_on_corruption() {
        for cut in 0..FILE.len() {
            let _ = parse(&FILE[..cut]);
        }
        for pos in 0..FILE.len() {
            for j in ["\t", "\n", "", "x", "-", "9999999999"] {
                let _ = parse(&format!("{}{j}{}", &FILE[..pos], &FILE[pos + 1..]));
            }
        }
    }
}
