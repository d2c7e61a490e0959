//! Column-major numeric tables and the comma-separated text format.

use std::path::{Path, PathBuf};

use crate::IoError;
use crate::text::{BlankLines, Line, check_name, lines, parse_number, push_f64, read_text, write_text};

/// Names of the time column, in order of preference (see [`Table::time`]).
pub const TIME_COLUMN_NAMES: [&str; 3] = ["time_s", "time", "t"];

/// A numeric table: one name and one column per field, column-major, `NaN` = missing value.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    /// Column names, in file order (duplicates are kept; lookups return the first).
    pub names: Vec<String>,
    /// `columns[j][i]` = row `i` of column `names[j]`; every column has [`Table::n_rows`] values.
    pub columns: Vec<Vec<f64>>,
    /// File the table was read from (used in error messages; empty for tables built in memory).
    pub source: PathBuf,
}

impl Table {
    /// Builds a table, checking that there is one name per column and that all columns have the
    /// same length.
    pub fn from_columns(
        names: Vec<String>,
        columns: Vec<Vec<f64>>,
        source: impl Into<PathBuf>,
    ) -> Result<Self, IoError> {
        let t = Table { names, columns, source: source.into() };
        t.check_shape(&t.source)?;
        Ok(t)
    }

    /// Number of rows (length of the first column; 0 for a table without columns).
    pub fn n_rows(&self) -> usize {
        self.columns.first().map_or(0, Vec::len)
    }

    /// Number of columns.
    pub fn n_columns(&self) -> usize {
        self.columns.len()
    }

    /// Index of the first column called `name`.
    pub fn column_index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// The first column called `name`.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.column_index(name).and_then(|j| self.columns.get(j)).map(Vec::as_slice)
    }

    /// Like [`Table::column`], but a missing column is an error naming the file, the column and
    /// the columns that do exist.
    pub fn require(&self, name: &str) -> Result<&[f64], IoError> {
        self.column(name).ok_or_else(|| IoError::MissingColumn {
            path: self.source.clone(),
            line: None,
            column: name.to_string(),
            available: self.names.clone(),
        })
    }

    /// The time column: the first of `time_s`, `time`, `t` that exists.
    pub fn time(&self) -> Result<&[f64], IoError> {
        TIME_COLUMN_NAMES.iter().find_map(|n| self.column(n)).ok_or_else(|| IoError::MissingColumn {
            path: self.source.clone(),
            line: None,
            column: "time_s` (or `time`, `t`".to_string(),
            available: self.names.clone(),
        })
    }

    /// Index of the time column (see [`Table::time`]).
    pub fn time_index(&self) -> Option<usize> {
        TIME_COLUMN_NAMES.iter().find_map(|n| self.column_index(n))
    }

    /// Checks one name per column and equal column lengths; errors mention `path`.
    pub(crate) fn check_shape(&self, path: &Path) -> Result<(), IoError> {
        if self.names.len() != self.columns.len() {
            return Err(IoError::invalid_input(
                path,
                format!("table has {} names but {} columns", self.names.len(), self.columns.len()),
            ));
        }
        let n = self.n_rows();
        if let Some((name, col)) = self.names.iter().zip(&self.columns).find(|(_, c)| c.len() != n) {
            return Err(IoError::invalid_input(
                path,
                format!("column `{name}` has {} values, the first column has {n}", col.len()),
            ));
        }
        Ok(())
    }
}

/// Reads a comma-separated table with a header row of column names.
///
/// * Fields are split as the `csv` crate splits them (by its parser `csv_core`: a field in double quotes
///   may hold commas) and trimmed; an empty field is a missing value (`NaN`); `nan`/`NaN`/`inf` are
///   accepted. One record per line (a quoted field cannot span lines).
/// * Every row must have exactly as many fields as the header, otherwise the error names the
///   1-based line; a field that is not a number names the line and the column.
/// * A last line without newline that is shorter than the header is reported as a truncated file.
/// * Blank lines at the end are ignored; a blank line between rows is an error for tables with
///   more than one column (for a single-column table it is a missing value).
pub fn read_csv_table(path: &Path) -> Result<Table, IoError> {
    let text = read_text(path)?;
    parse_csv_table(&text, path)
}

pub(crate) fn parse_csv_table(text: &str, path: &Path) -> Result<Table, IoError> {
    let mut record = LineRecord::new();
    let mut rows = lines(text);
    if !rows.by_ref().any(|l| record.read(&l)) {
        return Err(IoError::format(path, None, "empty file: expected a header row of comma-separated column names"));
    }
    let names: Vec<String> = record.fields().map(str::to_string).collect();
    let n = names.len();
    let last_line = lines(text).last().map(|l| (l.no, l.terminated));
    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); n];
    let mut blanks = BlankLines::default();
    for l in rows {
        if !record.read(&l) {
            continue;
        }
        let no = l.no;
        if record.is_one_empty_field() {
            blanks.push(no);
            continue;
        }
        for b in blanks.take() {
            if n == 1 {
                columns[0].push(f64::NAN);
            } else {
                return Err(IoError::format(
                    path,
                    Some(b),
                    format!("expected {n} comma-separated fields, found a blank line"),
                ));
            }
        }
        if record.len() != n {
            let terminated = last_line.is_none_or(|(last, t)| last != no || t);
            return Err(field_count_error(path, no, terminated, n, record.len(), &names));
        }
        for ((field, col), name) in record.fields().zip(columns.iter_mut()).zip(&names) {
            let v = parse_number(field).ok_or_else(|| IoError::value(path, Some(no), name, "a number", field))?;
            col.push(v);
        }
    }
    Ok(Table { names, columns, source: path.to_path_buf() })
}

/// The record of one line, split as the `csv` crate splits it (its parser `csv_core` with the `csv`
/// crate's defaults: `,`, RFC 4180 quoting, a quoted field may hold commas; fields trimmed of Unicode
/// white space like `csv::Trim::All`; only the line's first record, any number of fields). One
/// `csv_core` reader for the whole file, reset before each line: building one (its DFA) per line was
/// most of the time of reading a file. A line that is empty or only blanks is one empty field, so that
/// the caller sees it (the `csv` crate itself skips empty lines).
struct LineRecord {
    reader: csv_core::Reader,
    /// The unescaped field bytes of the line, back to back.
    bytes: Vec<u8>,
    /// End offset in `bytes` of each field (the first `len`).
    ends: Vec<usize>,
    len: usize,
    blank: bool,
}

impl LineRecord {
    fn new() -> Self {
        Self { reader: csv_core::Reader::new(), bytes: vec![0; 1024], ends: vec![0; 64], len: 0, blank: false }
    }

    /// Splits line `l`; false when it holds no record (as the `csv` crate yields none: nothing but record
    /// terminators). The fields are valid UTF-8: the parser only splits at and drops ASCII bytes (`,`,
    /// `"`) of a line that is a `&str`.
    fn read(&mut self, l: &Line<'_>) -> bool {
        self.blank = l.is_blank();
        if self.blank {
            return true;
        }
        self.reader.reset();
        let mut input = l.text.as_bytes();
        let (mut out, mut end) = (0, 0);
        loop {
            let (result, n_in, n_out, n_end) =
                self.reader.read_record(input, &mut self.bytes[out..], &mut self.ends[end..]);
            input = &input[n_in..];
            out += n_out;
            end += n_end;
            match result {
                // The line is used up: the next call, with empty input, ends the record.
                csv_core::ReadRecordResult::InputEmpty => {}
                csv_core::ReadRecordResult::OutputFull => self.bytes.resize(2 * self.bytes.len(), 0),
                csv_core::ReadRecordResult::OutputEndsFull => self.ends.resize(2 * self.ends.len(), 0),
                csv_core::ReadRecordResult::Record => {
                    self.len = end;
                    return true;
                }
                csv_core::ReadRecordResult::End => return false,
            }
        }
    }

    fn raw_fields(&self) -> impl Iterator<Item = &[u8]> + '_ {
        let ends = &self.ends[..self.len];
        ends.iter().enumerate().map(|(i, &e)| &self.bytes[if i == 0 { 0 } else { ends[i - 1] }..e])
    }

    /// Number of fields of the line read last.
    fn len(&self) -> usize {
        if self.blank { 1 } else { self.len }
    }

    /// The trimmed fields of the line read last (valid UTF-8, see [`LineRecord::read`]).
    fn fields(&self) -> impl Iterator<Item = &str> + '_ {
        let blank = self.blank.then_some("");
        let split =
            self.raw_fields().filter(|_| !self.blank).map(|f| std::str::from_utf8(f).unwrap_or_default().trim());
        blank.into_iter().chain(split)
    }

    /// Whether the line read last is one empty field (blank, or e.g. `""`).
    fn is_one_empty_field(&self) -> bool {
        self.len() == 1 && self.fields().next() == Some("")
    }
}

fn field_count_error(path: &Path, no: usize, terminated: bool, n: usize, count: usize, names: &[String]) -> IoError {
    let detail = if count < n {
        match names.get(count) {
            Some(first_missing) => format!(" (no value for column `{first_missing}` and after)"),
            None => String::new(),
        }
    } else {
        match names.last() {
            Some(last) => format!(" (extra fields after the last column `{last}`)"),
            None => String::new(),
        }
    };
    if !terminated && count < n {
        IoError::format(
            path,
            Some(no),
            format!("file ends in the middle of a row (truncated?): expected {n} fields, found {count}{detail}"),
        )
    } else {
        IoError::format(path, Some(no), format!("expected {n} fields, found {count}{detail}"))
    }
}

/// Writes a table as comma-separated text: a header row, then one line per row. Values are
/// written in the shortest form that reads back to the identical `f64`; `NaN` is written as an
/// empty field. Fails without writing if the columns are ragged or a name contains `,`, `"` or
/// a line break.
pub fn write_csv_table(path: &Path, table: &Table) -> Result<(), IoError> {
    table.check_shape(path)?;
    if table.names.is_empty() {
        return Err(IoError::invalid_input(path, "table has no columns"));
    }
    for name in &table.names {
        check_name(path, "column name", name, &[',', '"'])?;
    }
    let n = table.n_rows();
    let mut out = String::with_capacity(16 * (n + 1) * table.n_columns());
    out.push_str(&table.names.join(","));
    out.push('\n');
    for i in 0..n {
        for (j, col) in table.columns.iter().enumerate() {
            if j > 0 {
                out.push(',');
            }
            push_f64(&mut out, col.get(i).copied().unwrap_or(f64::NAN), "");
        }
        out.push('\n');
    }
    write_text(path, &out)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn parse(s: &str) -> Result<Table, IoError> {
        parse_csv_table(s, Path::new("x.csv"))
    }

    /// Quoting as the `csv` crate reads it: a quoted header may hold a comma, a quoted number is a number,
    /// and the field count of a row counts quoted commas as part of their field.
    #[test]
    fn quoted_fields_may_hold_commas() {
        let t = parse("time_s,\"q1, deg\",\"tau\"\n0,\"1.5\",2\n0.01, 2 ,\"\"\n").unwrap();
        assert_eq!(t.names, ["time_s", "q1, deg", "tau"]);
        assert_eq!(t.column("q1, deg").unwrap(), [1.5, 2.0]);
        assert!(t.column("tau").unwrap()[1].is_nan());
        let e = parse("time_s,\"a,b\"\n0,1,2\n").unwrap_err().to_string();
        assert!(e.contains("x.csv:2:") && e.contains("expected 2 fields, found 3"), "{e}");
        let e = parse("time_s,a\n0,\"x,y\"\n").unwrap_err().to_string();
        assert!(e.contains("x.csv:2") && e.contains("x,y"), "{e}");
    }

    /// The one reused `csv_core` reader splits every line as a fresh `csv` reader per line did (the
    /// reader of before): quotes, escaped quotes, an unterminated quote, a `\r` inside a line (only the
    /// first record counts), Unicode blanks, long lines and many fields (the buffers grow).
    #[test]
    fn line_record_splits_as_a_csv_reader_per_line() {
        fn reference(line: &str) -> Option<Vec<String>> {
            let mut reader = csv::ReaderBuilder::new()
                .has_headers(false)
                .flexible(true)
                .trim(csv::Trim::All)
                .from_reader(line.as_bytes());
            reader.records().next().and_then(Result::ok).map(|r| r.iter().map(str::to_string).collect())
        }
        let long_field = "x".repeat(5000);
        let many_fields = vec!["1"; 300].join(",");
        let cases = [
            "a,b,c",
            " a , b ,c ",
            "\"q1, deg\",\"tau\"",
            "\"a\"\"b\",c",
            "\"unterminated, x",
            " \"x\" ,y",
            "a,\rb,c",
            "\ra,b",
            "a\rb,c",
            "\u{a0}1\u{a0},\t2\u{2003}",
            "\"\"",
            ",,",
            "a,",
            "µ,é,日本",
            long_field.as_str(),
            many_fields.as_str(),
        ];
        let mut record = LineRecord::new();
        for (k, case) in cases.iter().enumerate() {
            let line = Line { no: k + 1, text: case, terminated: true };
            let got = record.read(&line).then(|| record.fields().map(str::to_string).collect::<Vec<_>>());
            if let Some(fields) = &got {
                assert_eq!(record.len(), fields.len(), "line {case:?}");
            }
            assert_eq!(got, reference(case), "line {case:?}");
        }
        // A blank line is one empty field (the csv crate would skip it).
        assert!(record.read(&Line { no: 1, text: " \t", terminated: true }) && record.is_one_empty_field());
    }

    /// A quoted field and blank lines: a blank (or white-space only) line between rows is an error on its
    /// own line number, one at the end is ignored, and a quoted empty field alone on a line counts as blank.
    #[test]
    fn quoted_fields_and_blank_lines() {
        let t = parse("time_s,\"a, b\"\n0,\"1,5\"\n").unwrap_err().to_string();
        assert!(t.contains("x.csv:2:") && t.contains("1,5"), "{t}");
        let t = parse("time_s,\"a, b\"\n0,\" 1.5 \"\n1,2\n \t\n\n").unwrap();
        assert_eq!(t.column("a, b").unwrap(), [1.5, 2.0]);
        let e = parse("time_s,\"a, b\"\n0,1\n  \n1,2\n").unwrap_err();
        assert_eq!(e.line(), Some(3));
        assert!(e.to_string().contains("found a blank line"), "{e}");
        let e = parse("time_s,a\n0,1\n\"\"\n1,2\n").unwrap_err();
        assert_eq!(e.line(), Some(3));
        // Single column: the blank line inside is a missing value.
        let t = parse("\"a\"\n1\n \n\"2\"\n").unwrap();
        assert_eq!(t.n_rows(), 3);
        assert!(t.columns[0][1].is_nan());
        // Truncated last line, with a quoted field.
        let e = parse("time_s,a,b\n0,\"1\",2\n1,\"2\"").unwrap_err();
        assert_eq!(e.line(), Some(3));
        assert!(e.to_string().contains("truncated"), "{e}");
    }

    #[test]
    fn basic_and_missing() {
        let t = parse("time_s,a,\"b\"\n0,1,\n1,nan, 3\n\n").unwrap();
        assert_eq!(t.names, ["time_s", "a", "b"]);
        assert_eq!(t.n_rows(), 2);
        assert_eq!(t.time().unwrap(), [0.0, 1.0]);
        assert!(t.column("b").unwrap()[0].is_nan());
        assert!(t.column("a").unwrap()[1].is_nan());
        assert_eq!(t.require("b").unwrap()[1], 3.0);
        let e = t.require("zz").unwrap_err().to_string();
        assert!(e.contains("x.csv") && e.contains("`zz`") && e.contains("`time_s`"), "{e}");
    }

    #[test]
    fn errors() {
        let e = parse("a,b\n1,2\n\n3,4\n").unwrap_err();
        assert_eq!(e.line(), Some(3));
        let e = parse("a,b\n1,2\n3").unwrap_err();
        assert_eq!(e.line(), Some(3));
        assert!(e.to_string().contains("truncated"), "{e}");
        let e = parse("a,b\n1,2,3\n").unwrap_err();
        assert_eq!(e.to_string(), "x.csv:2: expected 2 fields, found 3 (extra fields after the last column `b`)");
        let e = parse("").unwrap_err();
        assert_eq!(e.line(), None);
        // Single column: blank line inside = missing value, trailing blank lines ignored.
        let t = parse("a\n1\n\n2\n\n").unwrap();
        assert_eq!(t.n_rows(), 3);
        // Header only.
        assert_eq!(parse("a,b").unwrap().n_rows(), 0);
    }
}
