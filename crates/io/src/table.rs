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
/// * Fields are trimmed; an empty field is a missing value (`NaN`); `nan`/`NaN`/`inf` are
///   accepted. Header names may be wrapped in double quotes (quoted commas are not supported).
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
    let mut it = lines(text);
    let header = loop {
        match it.next() {
            None => {
                return Err(IoError::format(
                    path,
                    None,
                    "empty file: expected a header row of comma-separated column names",
                ));
            }
            Some(l) if l.is_blank() => continue,
            Some(l) => break l,
        }
    };
    let names: Vec<String> = header.text.split(',').map(header_name).collect();
    let n = names.len();
    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); n];
    let mut blanks = BlankLines::default();

    for l in it {
        if l.is_blank() {
            blanks.push(l.no);
            continue;
        }
        for b in blanks.take() {
            if n == 1 {
                if let Some(c) = columns.first_mut() {
                    c.push(f64::NAN);
                }
            } else {
                return Err(IoError::format(
                    path,
                    Some(b),
                    format!("expected {n} comma-separated fields, found a blank line"),
                ));
            }
        }
        let count = l.text.bytes().filter(|&b| b == b',').count() + 1;
        if count != n {
            return Err(field_count_error(path, &l, n, count, &names));
        }
        for ((field, col), name) in l.text.split(',').zip(columns.iter_mut()).zip(&names) {
            let v = parse_number(field).ok_or_else(|| IoError::value(path, Some(l.no), name, "a number", field))?;
            col.push(v);
        }
    }
    Ok(Table { names, columns, source: path.to_path_buf() })
}

fn header_name(raw: &str) -> String {
    let t = raw.trim();
    t.strip_prefix('"').and_then(|s| s.strip_suffix('"')).unwrap_or(t).to_string()
}

fn field_count_error(path: &Path, l: &crate::text::Line<'_>, n: usize, count: usize, names: &[String]) -> IoError {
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
    if !l.terminated && count < n {
        IoError::format(
            path,
            Some(l.no),
            format!("file ends in the middle of a row (truncated?): expected {n} fields, found {count}{detail}"),
        )
    } else {
        IoError::format(path, Some(l.no), format!("expected {n} fields, found {count}{detail}"))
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
