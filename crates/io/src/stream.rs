//! Row-by-row writers: the same bytes as [`crate::write_csv_table`] / [`crate::write_mot`], in constant memory.
//!
//! Both keep their own buffer of **whole rows** and hand it to the inner writer only at row boundaries
//! (when it is full, on [`CsvRowWriter::flush`] and at the end), so a file written through them always
//! ends with a complete line, whenever the process stops. Give them an unbuffered inner writer (a
//! [`File`]): a `BufWriter` in between could write half a row out.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::IoError;
use crate::text::{check_name, push_f64};

/// Rows are handed to the inner writer once the buffer holds this many bytes.
const BUFFER_BYTES: usize = 64 * 1024;

/// Whole rows waiting for the inner writer.
#[derive(Debug)]
struct RowBuffer<W: Write> {
    inner: W,
    buf: String,
    path: PathBuf,
}

impl<W: Write> RowBuffer<W> {
    fn new(inner: W, path: &Path) -> Self {
        Self { inner, buf: String::with_capacity(BUFFER_BYTES + 1024), path: path.to_path_buf() }
    }

    /// Appends `values` as one row separated by `sep` (`nan` for non-finite values, see `push_f64`), then
    /// [`RowBuffer::row_done`].
    fn push_row(&mut self, values: &[f64], sep: char, nan: &str) -> Result<(), IoError> {
        for (j, v) in values.iter().enumerate() {
            if j > 0 {
                self.buf.push(sep);
            }
            push_f64(&mut self.buf, *v, nan);
        }
        self.buf.push('\n');
        self.row_done()
    }

    /// Call after each complete row.
    fn row_done(&mut self) -> Result<(), IoError> {
        if self.buf.len() >= BUFFER_BYTES { self.write_out() } else { Ok(()) }
    }

    fn write_out(&mut self) -> Result<(), IoError> {
        if !self.buf.is_empty() {
            self.inner.write_all(self.buf.as_bytes()).map_err(|e| IoError::io(&self.path, "cannot write file", e))?;
            self.buf.clear();
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), IoError> {
        self.write_out()?;
        self.inner.flush().map_err(|e| IoError::io(&self.path, "cannot write file", e))
    }
}

/// Writes a comma-separated table row by row: byte for byte what [`crate::write_csv_table`] writes for
/// the same names and rows (shortest round-trip numbers, `NaN` as an empty field), with memory that does
/// not grow with the number of rows.
#[derive(Debug)]
pub struct CsvRowWriter<W: Write> {
    out: RowBuffer<W>,
    n_columns: usize,
    rows: usize,
}

impl CsvRowWriter<File> {
    /// Creates (replaces) `path` and buffers the header row (on disk at the first [`CsvRowWriter::flush`]).
    pub fn create(path: &Path, names: &[String]) -> Result<Self, IoError> {
        check_csv_names(path, names)?;
        let file = File::create(path).map_err(|e| IoError::io(path, "cannot create file", e))?;
        Self::new(file, path, names)
    }
}

impl<W: Write> CsvRowWriter<W> {
    /// A writer into `inner` (`path` names it in errors); buffers the header row. Fails, writing nothing,
    /// if there are no names or a name contains `,`, `"` or a line break (as [`crate::write_csv_table`]).
    pub fn new(inner: W, path: &Path, names: &[String]) -> Result<Self, IoError> {
        check_csv_names(path, names)?;
        let mut out = RowBuffer::new(inner, path);
        out.buf.push_str(&names.join(","));
        out.buf.push('\n');
        Ok(Self { out, n_columns: names.len(), rows: 0 })
    }

    /// Appends one row: exactly one value per column.
    pub fn write_row(&mut self, values: &[f64]) -> Result<(), IoError> {
        if values.len() != self.n_columns {
            return Err(IoError::invalid_input(
                &self.out.path,
                format!("row has {} values, the table has {} columns", values.len(), self.n_columns),
            ));
        }
        self.rows += 1;
        self.out.push_row(values, ',', "")
    }

    /// Rows written so far (header not counted).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Hands every buffered row to the inner writer and flushes it.
    pub fn flush(&mut self) -> Result<(), IoError> {
        self.out.flush()
    }

    /// Flushes and returns the inner writer.
    pub fn finish(mut self) -> Result<W, IoError> {
        self.out.flush()?;
        Ok(self.out.inner)
    }
}

fn check_csv_names(path: &Path, names: &[String]) -> Result<(), IoError> {
    if names.is_empty() {
        return Err(IoError::invalid_input(path, "table has no columns"));
    }
    for name in names {
        check_name(path, "column name", name, &[',', '"'])?;
    }
    Ok(())
}

/// Writes an OpenSim `.mot` row by row: byte for byte what [`crate::write_mot`] writes for a table whose
/// first column is the time. The header holds `nRows`, so the row count is given upfront and
/// [`MotRowWriter::finish`] fails if a different number of rows was written.
#[derive(Debug)]
pub struct MotRowWriter<W: Write> {
    out: RowBuffer<W>,
    n_columns: usize,
    n_rows: usize,
    rows: usize,
}

impl MotRowWriter<File> {
    /// Creates (replaces) `path`; see [`MotRowWriter::new`].
    pub fn create(
        path: &Path,
        name: &str,
        labels: &[String],
        n_rows: usize,
        in_degrees: bool,
    ) -> Result<Self, IoError> {
        check_mot_names(path, name, labels)?;
        let file = File::create(path).map_err(|e| IoError::io(path, "cannot create file", e))?;
        Self::new(file, path, name, labels, n_rows, in_degrees)
    }
}

impl<W: Write> MotRowWriter<W> {
    /// A writer into `inner` (`path` names it in errors) of `n_rows` rows of `time` + `labels` (the
    /// columns after the time); buffers the header. Fails, writing nothing, on the names
    /// [`crate::write_mot`] refuses (empty motion name or one with `=`, labels empty or with spaces or tabs).
    pub fn new(
        inner: W,
        path: &Path,
        name: &str,
        labels: &[String],
        n_rows: usize,
        in_degrees: bool,
    ) -> Result<Self, IoError> {
        check_mot_names(path, name, labels)?;
        let mut out = RowBuffer::new(inner, path);
        let b = &mut out.buf;
        b.push_str(name.trim());
        b.push('\n');
        b.push_str("version=1\n");
        b.push_str(&format!("nRows={n_rows}\nnColumns={}\n", labels.len() + 1));
        b.push_str(if in_degrees { "inDegrees=yes\n" } else { "inDegrees=no\n" });
        b.push_str("endheader\n");
        b.push_str("time");
        for l in labels {
            b.push('\t');
            b.push_str(l);
        }
        b.push('\n');
        Ok(Self { out, n_columns: labels.len() + 1, n_rows, rows: 0 })
    }

    /// Appends one row: the time, then one value per label.
    pub fn write_row(&mut self, values: &[f64]) -> Result<(), IoError> {
        if values.len() != self.n_columns {
            return Err(IoError::invalid_input(
                &self.out.path,
                format!("row has {} values, the motion has {} columns", values.len(), self.n_columns),
            ));
        }
        if self.rows == self.n_rows {
            return Err(IoError::invalid_input(&self.out.path, format!("more rows than nRows={}", self.n_rows)));
        }
        self.rows += 1;
        self.out.push_row(values, '\t', "NaN")
    }

    /// Flushes and returns the inner writer; fails if fewer rows than `nRows` were written.
    pub fn finish(mut self) -> Result<W, IoError> {
        self.out.flush()?;
        if self.rows != self.n_rows {
            return Err(IoError::invalid_input(
                &self.out.path,
                format!("{} rows written, the header says nRows={}", self.rows, self.n_rows),
            ));
        }
        Ok(self.out.inner)
    }
}

fn check_mot_names(path: &Path, name: &str, labels: &[String]) -> Result<(), IoError> {
    if name.trim().is_empty() || name.contains('=') || name.trim().eq_ignore_ascii_case("endheader") {
        return Err(IoError::invalid_input(
            path,
            format!("motion name `{}` must be non-empty and contain no `=`", name.escape_debug()),
        ));
    }
    check_name(path, "motion name", name, &[])?;
    for label in labels {
        check_name(path, "column name", label, &['\t'])?;
        if label.trim().is_empty() || label.contains(' ') {
            return Err(IoError::invalid_input(
                path,
                format!("column name `{label}` must be non-empty and contain no spaces"),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::Table;

    fn values(n_rows: usize, n_cols: usize) -> Vec<Vec<f64>> {
        let special =
            [0.0, -0.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e-300, 5e-324, 1e16, 9.999999999999998e15];
        (0..n_cols)
            .map(|j| {
                (0..n_rows)
                    .map(|i| {
                        let k = i * n_cols + j;
                        if k % 7 == 3 {
                            special[k % special.len()]
                        } else {
                            ((k as f64) * 0.37).sin() * 10f64.powi((k % 9) as i32 - 4)
                        }
                    })
                    .collect()
            })
            .collect()
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("kinefuse-io-stream-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d.join(name)
    }

    #[test]
    fn csv_rows_are_write_csv_table_bytes() {
        // Enough rows to pass the buffer several times.
        for n_rows in [0, 1, 5000] {
            let names: Vec<String> = ["time_s", "a", "b", "c"].iter().map(|s| s.to_string()).collect();
            let cols = values(n_rows, names.len());
            let p = tmp(&format!("whole-{n_rows}.csv"));
            crate::write_csv_table(&p, &Table { names: names.clone(), columns: cols.clone(), source: p.clone() })
                .unwrap();
            let mut w = CsvRowWriter::new(Vec::new(), &p, &names).unwrap();
            let mut row = Vec::new();
            for i in 0..n_rows {
                row.clear();
                row.extend(cols.iter().map(|c| c[i]));
                w.write_row(&row).unwrap();
            }
            assert_eq!(w.rows(), n_rows);
            assert_eq!(w.finish().unwrap(), std::fs::read(&p).unwrap());
        }
    }

    #[test]
    fn csv_file_ends_with_whole_rows() {
        let names: Vec<String> = ["t", "x"].iter().map(|s| s.to_string()).collect();
        let p = tmp("partial.csv");
        let mut w = CsvRowWriter::create(&p, &names).unwrap();
        w.flush().unwrap();
        assert_eq!(crate::read_csv_table(&p).unwrap().n_rows(), 0);
        for i in 0..20_000 {
            w.write_row(&[i as f64 * 1e-3, 1.0 / (i as f64 + 1.0)]).unwrap();
            if i % 997 == 0 {
                // Whatever is on disk now (flushed or handed over with a full buffer) is whole rows.
                let t = crate::read_csv_table(&p).unwrap();
                assert!(t.n_rows() <= i + 1);
            }
        }
        w.flush().unwrap();
        assert_eq!(crate::read_csv_table(&p).unwrap().n_rows(), 20_000);
        assert!(CsvRowWriter::new(Vec::new(), &p, &names).unwrap().write_row(&[1.0]).is_err());
        assert!(CsvRowWriter::new(Vec::new(), &p, &["a,b".to_string()]).is_err());
        assert!(CsvRowWriter::new(Vec::new(), &p, &[]).is_err());
    }

    #[test]
    fn mot_rows_are_write_mot_bytes() {
        for (n_rows, deg) in [(0, true), (3, false), (4000, true)] {
            let names: Vec<String> = ["time", "q1", "q2"].iter().map(|s| s.to_string()).collect();
            let cols = values(n_rows, names.len());
            let p = tmp(&format!("whole-{n_rows}.mot"));
            let table = Table { names: names.clone(), columns: cols.clone(), source: p.clone() };
            crate::write_mot(&p, " kinefuse estimate", &table, deg).unwrap();
            let mut w = MotRowWriter::new(Vec::new(), &p, " kinefuse estimate", &names[1..], n_rows, deg).unwrap();
            for i in 0..n_rows {
                let row: Vec<f64> = cols.iter().map(|c| c[i]).collect();
                w.write_row(&row).unwrap();
            }
            assert_eq!(w.finish().unwrap(), std::fs::read(&p).unwrap());
        }
        let labels = vec!["q1".to_string()];
        let p = tmp("bad.mot");
        let mut w = MotRowWriter::new(Vec::new(), &p, "m", &labels, 1, true).unwrap();
        assert!(w.write_row(&[0.0]).is_err());
        w.write_row(&[0.0, 1.0]).unwrap();
        assert!(w.write_row(&[0.0, 1.0]).is_err(), "more rows than nRows");
        assert!(MotRowWriter::new(Vec::new(), &p, "m", &labels, 2, true).unwrap().finish().is_err());
        assert!(MotRowWriter::new(Vec::new(), &p, "a=b", &labels, 0, true).is_err());
        assert!(MotRowWriter::new(Vec::new(), &p, "m", &["q 1".to_string()], 0, true).is_err());
    }
}
