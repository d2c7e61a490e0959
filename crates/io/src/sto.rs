//! OpenSim storage files (`.mot`, `.sto`) and OpenSense IMU tables.

use std::path::Path;

use crate::IoError;
use crate::table::Table;
use crate::text::{BlankLines, Line, check_name, lines, parse_number, push_f64, read_text, write_text};

/// An OpenSim `.mot`/`.sto` file of numbers.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Storage {
    /// All labelled columns, including the time column (usually called `time`), in file order.
    pub table: Table,
    /// The header's `inDegrees` (false if absent). It applies to the rotational coordinates only:
    /// translational coordinates (e.g. `_xTranslation`) are in metres either way.
    pub in_degrees: bool,
    /// `key=value` lines before `endheader`, in file order (also the old `datarows N` /
    /// `datacolumns N` form, stored as `("datarows", "N")`). Free-text lines are not kept.
    pub header: Vec<(String, String)>,
    /// The name line (first line, when it is not a `key=value` line), e.g. `Coordinates`.
    pub name: Option<String>,
}

impl Storage {
    /// Value of a header key (case-insensitive).
    pub fn header_value(&self, key: &str) -> Option<&str> {
        self.header.iter().find(|(k, _)| k.eq_ignore_ascii_case(key)).map(|(_, v)| v.as_str())
    }
}

/// An OpenSense table whose cells are 3-vectors `x,y,z` (`DataType=Vec3`, e.g. `imu_gyro.sto`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Vec3Table {
    /// The `time` column (s).
    pub time_s: Vec<f64>,
    /// Labels of the vector columns (without `time`), e.g. `link1_imu`.
    pub names: Vec<String>,
    /// `data[j][i]` = row `i` of column `names[j]`; an empty cell is `[NaN; 3]`.
    pub data: Vec<Vec<[f64; 3]>>,
}

/// An OpenSense table whose cells are quaternions `w,x,y,z` (`DataType=Quaternion`, e.g.
/// `imu_orientations.sto`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct QuatTable {
    /// The `time` column (s).
    pub time_s: Vec<f64>,
    /// Labels of the quaternion columns (without `time`).
    pub names: Vec<String>,
    /// `data[j][i]` = quaternion `[w, x, y, z]` at row `i` of column `names[j]`; an empty cell is
    /// `[NaN; 4]`. Stored as in the file (not renormalised).
    pub data: Vec<Vec<[f64; 4]>>,
}

impl Vec3Table {
    /// The column called `name`.
    pub fn column(&self, name: &str) -> Option<&[[f64; 3]]> {
        let j = self.names.iter().position(|n| n == name)?;
        self.data.get(j).map(Vec::as_slice)
    }
}

impl QuatTable {
    /// The column called `name`.
    pub fn column(&self, name: &str) -> Option<&[[f64; 4]]> {
        let j = self.names.iter().position(|n| n == name)?;
        self.data.get(j).map(Vec::as_slice)
    }
}

/// The parsed header of a storage file.
#[derive(Debug)]
pub(crate) struct StoHead {
    name: Option<String>,
    header: Vec<(String, String)>,
    /// Line number of each `header` entry.
    header_lines: Vec<usize>,
    labels: Vec<String>,
    labels_line: usize,
}

impl StoHead {
    fn get(&self, keys: &[&str]) -> Option<(&str, usize)> {
        self.header
            .iter()
            .zip(&self.header_lines)
            .find(|((k, _), _)| keys.iter().any(|key| k.eq_ignore_ascii_case(key)))
            .map(|((_, v), l)| (v.as_str(), *l))
    }

    fn get_count(&self, path: &Path, keys: &[&str]) -> Result<Option<(usize, usize)>, IoError> {
        match self.get(keys) {
            None => Ok(None),
            Some((v, line)) => v.parse::<usize>().map(|n| Some((n, line))).map_err(|_| {
                IoError::value(path, Some(line), keys.first().copied().unwrap_or(""), "a row/column count", v)
            }),
        }
    }
}

fn is_time_label(s: &str) -> bool {
    s.trim().eq_ignore_ascii_case("time")
}

fn split_fields<'a>(text: &'a str, out: &mut Vec<&'a str>) {
    out.clear();
    if text.contains('\t') {
        out.extend(text.split('\t'));
    } else {
        out.extend(text.split_whitespace());
    }
}

/// Parses the header and the column-label line of a storage file.
pub(crate) fn parse_sto_head<'a>(it: &mut impl Iterator<Item = Line<'a>>, path: &Path) -> Result<StoHead, IoError> {
    let mut name = None;
    let mut header = Vec::new();
    let mut header_lines = Vec::new();
    let mut last_line = None;
    let mut ended = false;
    for l in it.by_ref() {
        last_line = Some(l.no);
        let t = l.text.trim();
        if t.eq_ignore_ascii_case("endheader") {
            ended = true;
            break;
        }
        if let Some((k, v)) = t.split_once('=') {
            let k = k.trim();
            if !k.is_empty() && !k.contains(char::is_whitespace) {
                header.push((k.to_string(), v.trim().to_string()));
                header_lines.push(l.no);
                continue;
            }
        }
        let mut ws = t.split_whitespace();
        if let (Some(k), Some(v), None) = (ws.next(), ws.next(), ws.next())
            && (k.eq_ignore_ascii_case("datarows") || k.eq_ignore_ascii_case("datacolumns"))
        {
            header.push((k.to_string(), v.to_string()));
            header_lines.push(l.no);
            continue;
        }
        if l.text.contains('\t') && l.text.split('\t').next().is_some_and(is_time_label) {
            return Err(IoError::format(path, Some(l.no), "expected an `endheader` line before the column labels"));
        }
        if l.no == 1 && !t.is_empty() {
            name = Some(t.to_string());
        }
    }
    if !ended {
        return Err(IoError::format(
            path,
            last_line,
            "file ends before the `endheader` line (expected an OpenSim header terminated by `endheader`)",
        ));
    }
    let labels_l = loop {
        match it.next() {
            Some(l) if l.is_blank() => last_line = Some(l.no),
            Some(l) => break l,
            None => {
                return Err(IoError::format(
                    path,
                    last_line,
                    "expected a line of column labels after `endheader`, found end of file",
                ));
            }
        }
    };
    let mut fields = Vec::new();
    split_fields(labels_l.text, &mut fields);
    while fields.len() > 1 && fields.last().is_some_and(|f| f.trim().is_empty()) {
        fields.pop();
    }
    let head = StoHead {
        name,
        header,
        header_lines,
        labels: fields.iter().map(|f| f.trim().to_string()).collect(),
        labels_line: labels_l.no,
    };
    let n = head.labels.len();
    if let Some((nc, line)) = head.get_count(path, &["nColumns", "datacolumns"])?
        && nc != n
    {
        return Err(IoError::format(
            path,
            Some(head.labels_line),
            format!("expected {nc} column labels (nColumns={nc} on line {line}), found {n}"),
        ));
    }
    Ok(head)
}

/// Parses the data rows after [`parse_sto_head`]; `on_row` gets each row's line and exactly
/// `head.labels.len()` fields. Checks the declared row count; returns the number of rows.
pub(crate) fn parse_sto_rows<'a>(
    it: impl Iterator<Item = Line<'a>>,
    path: &Path,
    head: &StoHead,
    mut on_row: impl FnMut(&Line<'a>, &[&'a str]) -> Result<(), IoError>,
) -> Result<usize, IoError> {
    let n = head.labels.len();
    let mut fields = Vec::with_capacity(n + 1);
    let mut rows = 0usize;
    let mut blanks = BlankLines::default();
    for l in it {
        if l.is_blank() {
            blanks.push(l.no);
            continue;
        }
        if let Some(b) = blanks.take().first() {
            return Err(IoError::format(
                path,
                Some(*b),
                format!("expected a row of {n} fields, found a blank line inside the data"),
            ));
        }
        split_fields(l.text, &mut fields);
        while fields.len() > n && fields.last().is_some_and(|f| f.trim().is_empty()) {
            fields.pop();
        }
        if fields.len() != n {
            let found = fields.len();
            let msg = if !l.terminated && found < n {
                format!("file ends in the middle of a row (truncated?): expected {n} fields, found {found}")
            } else {
                format!("expected {n} fields, found {found}")
            };
            return Err(IoError::format(path, Some(l.no), msg));
        }
        on_row(&l, &fields)?;
        rows += 1;
    }
    if let Some((nr, line)) = head.get_count(path, &["nRows", "datarows"])?
        && nr != rows
    {
        return Err(IoError::format(
            path,
            Some(line),
            format!("header says {nr} data rows, but the file has {rows} (truncated?)"),
        ));
    }
    Ok(rows)
}

fn parse_yes_no(path: &Path, head: &StoHead, key: &str) -> Result<bool, IoError> {
    match head.get(&[key]) {
        None => Ok(false),
        Some((v, line)) => match v.to_ascii_lowercase().as_str() {
            "yes" | "true" => Ok(true),
            "no" | "false" => Ok(false),
            _ => Err(IoError::value(path, Some(line), key, "`yes` or `no`", v)),
        },
    }
}

/// Fails unless the header's `DataType` (if present) is one of `allowed`.
fn check_data_type(path: &Path, head: &StoHead, allowed: &str, hint: &str) -> Result<(), IoError> {
    match head.get(&["DataType"]) {
        Some((dt, line)) if !dt.eq_ignore_ascii_case(allowed) => {
            Err(IoError::value(path, Some(line), "DataType", format!("`{allowed}`{hint}"), dt))
        }
        _ => Ok(()),
    }
}

/// Reads an OpenSim `.mot`/`.sto` file of numbers (e.g. `ik.mot`, `id.sto`, `coordinates.mot`).
///
/// Header: an optional name line, `key=value` lines (version 1 with `nRows=`/`nColumns=`,
/// version 3 with `DataType=double`, or the old `datarows N`/`datacolumns N`), free text, then
/// `endheader`; next the column labels and the data rows, tab separated (whitespace separated
/// when a line has no tab). Declared row/column counts are checked. An empty cell is `NaN`.
/// A file whose `DataType` is not `double` (e.g. `Vec3`) is rejected: see
/// [`read_opensense_vec3_sto`] and [`read_opensense_quat_sto`].
pub fn read_sto(path: &Path) -> Result<Storage, IoError> {
    let text = read_text(path)?;
    parse_sto(&text, path)
}

pub(crate) fn parse_sto(text: &str, path: &Path) -> Result<Storage, IoError> {
    let mut it = lines(text);
    let head = parse_sto_head(&mut it, path)?;
    check_data_type(
        path,
        &head,
        "double",
        " (use read_opensense_vec3_sto / read_opensense_quat_sto for Vec3 / Quaternion tables)",
    )?;
    let in_degrees = parse_yes_no(path, &head, "inDegrees")?;
    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); head.labels.len()];
    parse_sto_rows(it, path, &head, |l, fields| {
        for ((f, col), label) in fields.iter().zip(columns.iter_mut()).zip(&head.labels) {
            let v = parse_number(f).ok_or_else(|| IoError::value(path, Some(l.no), label, "a number", f))?;
            col.push(v);
        }
        Ok(())
    })?;
    Ok(Storage {
        table: Table { names: head.labels, columns, source: path.to_path_buf() },
        in_degrees,
        header: head.header,
        name: head.name,
    })
}

fn parse_vecn<const N: usize>(cell: &str) -> Option<[f64; N]> {
    let t = cell.trim();
    if t.is_empty() {
        return Some([f64::NAN; N]);
    }
    let mut out = [f64::NAN; N];
    let mut parts = t.split(',');
    for slot in &mut out {
        *slot = parse_number(parts.next()?)?;
    }
    if parts.next().is_some() {
        return None;
    }
    Some(out)
}

/// An OpenSense table read from text: header, time, columns and each row's line number.
#[derive(Debug)]
pub(crate) struct VecTable<const N: usize> {
    pub time_s: Vec<f64>,
    pub names: Vec<String>,
    pub data: Vec<Vec<[f64; N]>>,
    pub row_lines: Vec<usize>,
}

pub(crate) fn parse_vecn_sto<const N: usize>(
    text: &str,
    path: &Path,
    data_type: &str,
    cell_desc: &str,
) -> Result<VecTable<N>, IoError> {
    let mut it = lines(text);
    let head = parse_sto_head(&mut it, path)?;
    check_data_type(path, &head, data_type, "")?;
    match head.labels.first() {
        Some(first) if is_time_label(first) => {}
        other => {
            return Err(IoError::format(
                path,
                Some(head.labels_line),
                format!("expected the first column label to be `time`, found `{}`", other.map_or("", String::as_str)),
            ));
        }
    }
    let names: Vec<String> = head.labels.iter().skip(1).cloned().collect();
    let mut time_s = Vec::new();
    let mut data: Vec<Vec<[f64; N]>> = vec![Vec::new(); names.len()];
    let mut row_lines = Vec::new();
    parse_sto_rows(it, path, &head, |l, fields| {
        let (t, cells) = fields.split_first().unwrap_or((&"", &[]));
        let t = parse_number(t).ok_or_else(|| IoError::value(path, Some(l.no), "time", "a number", t))?;
        for ((cell, col), name) in cells.iter().zip(data.iter_mut()).zip(&names) {
            let v = parse_vecn::<N>(cell).ok_or_else(|| IoError::value(path, Some(l.no), name, cell_desc, cell))?;
            col.push(v);
        }
        time_s.push(t);
        row_lines.push(l.no);
        Ok(())
    })?;
    Ok(VecTable { time_s, names, data, row_lines })
}

/// Reads an OpenSense `DataType=Vec3` table (e.g. `imu_gyro.sto`, `imu_accel.sto`): a `time`
/// column, then one column per sensor whose cells are `x,y,z`. Same header rules as
/// [`read_sto`]; a `DataType` other than `Vec3` is an error.
pub fn read_opensense_vec3_sto(path: &Path) -> Result<Vec3Table, IoError> {
    let text = read_text(path)?;
    let t = parse_vecn_sto::<3>(&text, path, "Vec3", "3 comma-separated numbers `x,y,z`")?;
    Ok(Vec3Table { time_s: t.time_s, names: t.names, data: t.data })
}

/// Reads an OpenSense `DataType=Quaternion` table (e.g. `imu_orientations.sto`): a `time`
/// column, then one column per sensor whose cells are `w,x,y,z`.
pub fn read_opensense_quat_sto(path: &Path) -> Result<QuatTable, IoError> {
    let text = read_text(path)?;
    let t = parse_vecn_sto::<4>(&text, path, "Quaternion", "4 comma-separated numbers `w,x,y,z`")?;
    Ok(QuatTable { time_s: t.time_s, names: t.names, data: t.data })
}

/// Writes an OpenSim motion file (version 1 header: `name`, `version=1`, `nRows=`,
/// `nColumns=`, `inDegrees=yes|no`, `endheader`), then the tab-separated labels `time ...` and
/// the rows. The time column is the table's `time_s`/`time`/`t` column, written first and
/// labelled `time`; the other columns follow in table order. `NaN` is written as `NaN`.
/// `in_degrees` only labels the data: values are written as given.
/// Column names must be non-empty without spaces or tabs (OpenSim's legacy `Storage` reader
/// splits labels on whitespace).
pub fn write_mot(path: &Path, name: &str, table: &Table, in_degrees: bool) -> Result<(), IoError> {
    table.check_shape(path)?;
    if name.trim().is_empty() || name.contains('=') || name.trim().eq_ignore_ascii_case("endheader") {
        return Err(IoError::invalid_input(
            path,
            format!("motion name `{}` must be non-empty and contain no `=`", name.escape_debug()),
        ));
    }
    check_name(path, "motion name", name, &[])?;
    let Some(ti) = table.time_index() else {
        return Err(IoError::invalid_input(
            path,
            format!("table has no time column (`time_s`, `time` or `t`); it has: {}", table.names.join(", ")),
        ));
    };
    let order: Vec<usize> = std::iter::once(ti).chain((0..table.n_columns()).filter(|&j| j != ti)).collect();
    for &j in order.iter().skip(1) {
        let label = table.names.get(j).map_or("", String::as_str);
        check_name(path, "column name", label, &['\t'])?;
        if label.trim().is_empty() || label.contains(' ') {
            return Err(IoError::invalid_input(
                path,
                format!("column name `{label}` must be non-empty and contain no spaces"),
            ));
        }
    }
    let n = table.n_rows();
    let mut out = String::with_capacity(20 * (n + 1) * order.len() + 200);
    out.push_str(name.trim());
    out.push('\n');
    out.push_str("version=1\n");
    out.push_str(&format!("nRows={n}\nnColumns={}\n", order.len()));
    out.push_str(if in_degrees { "inDegrees=yes\n" } else { "inDegrees=no\n" });
    out.push_str("endheader\n");
    out.push_str("time");
    for &j in order.iter().skip(1) {
        out.push('\t');
        out.push_str(table.names.get(j).map_or("", String::as_str));
    }
    out.push('\n');
    for i in 0..n {
        for (k, &j) in order.iter().enumerate() {
            if k > 0 {
                out.push('\t');
            }
            let v = table.columns.get(j).and_then(|c| c.get(i)).copied().unwrap_or(f64::NAN);
            push_f64(&mut out, v, "NaN");
        }
        out.push('\n');
    }
    write_text(path, &out)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn p() -> &'static Path {
        Path::new("x.sto")
    }

    #[test]
    fn version1_and_free_text() {
        let s = "Coordinates\nversion=1\nnRows=2\nnColumns=3\ninDegrees=yes\n\nUnits are S.I. units (second, ...)\nendheader\ntime\tq1\tq2\n   0.0\t 1.0\t2\n 0.1\tnan\t\n";
        let st = parse_sto(s, p()).unwrap();
        assert_eq!(st.name.as_deref(), Some("Coordinates"));
        assert!(st.in_degrees);
        assert_eq!(st.header_value("nrows"), Some("2"));
        assert_eq!(st.table.names, ["time", "q1", "q2"]);
        assert_eq!(st.table.time().unwrap(), [0.0, 0.1]);
        assert!(st.table.column("q2").unwrap()[1].is_nan());
    }

    #[test]
    fn old_forms() {
        let s = "walk\ndatacolumns 2\ndatarows 1\nrange 0 1\nendheader\ntime q1\n0 1\n";
        let st = parse_sto(s, p()).unwrap();
        assert!(!st.in_degrees);
        assert_eq!(st.table.column("q1").unwrap(), [1.0]);
        let e = parse_sto("walk\ndatarows 2\nendheader\ntime q1\n0 1\n", p()).unwrap_err();
        assert_eq!(e.line(), Some(2), "{e}");
        let e = parse_sto("a\nnRows=1\nnColumns=3\nendheader\ntime\tq\n0\t1\n", p()).unwrap_err();
        assert_eq!(e.line(), Some(5), "{e}");
    }

    #[test]
    fn errors() {
        let e = parse_sto("x\nversion=1\ntime\tq\n0\t1\n", p()).unwrap_err();
        assert_eq!(e.line(), Some(3), "{e}");
        let e = parse_sto("x\nversion=1\n", p()).unwrap_err();
        assert_eq!(e.line(), Some(2), "{e}");
        assert!(e.to_string().contains("endheader"));
        let e = parse_sto("inDegrees=maybe\nendheader\ntime\tq\n", p()).unwrap_err();
        assert_eq!(e.line(), Some(1), "{e}");
        let e = parse_sto("endheader\ntime\tq\n0\tzz\n", p()).unwrap_err();
        assert_eq!(e.to_string(), "x.sto:3: column `q`: expected a number, found `zz`");
        let e = parse_sto("endheader\ntime\tq\n0\t1\n1", p()).unwrap_err();
        assert!(e.to_string().starts_with("x.sto:4: file ends in the middle of a row"), "{e}");
        let e = parse_sto("DataType=Vec3\nendheader\ntime\ta\n0\t1,2,3\n", p()).unwrap_err();
        assert_eq!(e.line(), Some(1), "{e}");
    }

    #[test]
    fn vec3_cells() {
        let s = "DataType=Vec3\nendheader\ntime\ta\tb\n0\t1,2,3\t\n0.1\tnan,nan,nan\t4,5,6\n";
        let t = parse_vecn_sto::<3>(s, p(), "Vec3", "x,y,z").unwrap();
        assert_eq!(t.names, ["a", "b"]);
        assert_eq!(t.data[0][0], [1.0, 2.0, 3.0]);
        assert!(t.data[1][0][2].is_nan());
        assert_eq!(t.row_lines, [4, 5]);
        let e = parse_vecn_sto::<3>("endheader\ntime\ta\n0\t1,2\n", p(), "Vec3", "x,y,z").unwrap_err();
        assert_eq!(e.line(), Some(3));
        let e = parse_vecn_sto::<4>("DataType=Vec3\nendheader\ntime\ta\n", p(), "Quaternion", "q").unwrap_err();
        assert_eq!(e.line(), Some(1));
    }
}
