//! Column-major numeric tables and the comma-separated text format.

use std::path::{Path, PathBuf};

use crate::IoError;
use crate::text::{BlankLines, check_name, lines, parse_number, push_f64, read_text, write_text};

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
/// * Fields are split by the `csv` crate (a field in double quotes may hold commas) and trimmed; an empty
///   field is a missing value (`NaN`); `nan`/`NaN`/`inf` are accepted. One record per line (a quoted
///   field cannot span lines).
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
    let mut records = csv_records(text);
    let Some((_, header)) = records.next() else {
        return Err(IoError::format(path, None, "empty file: expected a header row of comma-separated column names"));
    };
    let names: Vec<String> = header.iter().map(str::to_string).collect();
    let n = names.len();
    let last_line = lines(text).last().map(|l| (l.no, l.terminated));
    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); n];
    let mut blanks = BlankLines::default();
    for (no, record) in records {
        if record.len() == 1 && record[0].is_empty() {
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
        for ((field, col), name) in record.iter().zip(columns.iter_mut()).zip(&names) {
            let v = parse_number(field).ok_or_else(|| IoError::value(path, Some(no), name, "a number", field))?;
            col.push(v);
        }
    }
    Ok(Table { names, columns, source: path.to_path_buf() })
}

/// The records of `text` with their 1-based line numbers, split by the `csv` crate (RFC 4180 quoting:
/// a quoted field may hold commas; fields trimmed). Lines that are empty or only blanks come out as one
/// empty field, so that the caller sees them (the crate itself skips empty lines).
fn csv_records(text: &str) -> impl Iterator<Item = (usize, csv::StringRecord)> + '_ {
    lines(text).filter_map(|l| {
        if l.is_blank() {
            return Some((l.no, csv::StringRecord::from(vec![""])));
        }
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(csv::Trim::All)
            .buffer_capacity(l.text.len() + 1)
            .from_reader(l.text.as_bytes());
        // A line of text always yields one record (a reader error on an in-memory &str cannot happen;
        // a malformed quote is read leniently, as the crate does).
        reader.records().next().and_then(Result::ok).map(|r| (l.no, r))
    })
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
