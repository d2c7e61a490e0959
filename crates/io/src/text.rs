//! Shared low-level helpers: reading text files, iterating lines with their numbers, parsing and
//! formatting numbers.

use std::fmt::Write as _;
use std::path::Path;

use crate::IoError;

/// Reads a whole file as UTF-8 text (a leading byte-order mark is dropped).
pub(crate) fn read_text(path: &Path) -> Result<String, IoError> {
    let bytes = std::fs::read(path).map_err(|e| IoError::io(path, "cannot read file", e))?;
    match String::from_utf8(bytes) {
        Ok(mut s) => {
            if s.starts_with('\u{feff}') {
                s.drain(..'\u{feff}'.len_utf8());
            }
            Ok(s)
        }
        Err(e) => {
            let valid = e.utf8_error().valid_up_to();
            let line = e.as_bytes().get(..valid).map_or(0, |b| b.iter().filter(|&&c| c == b'\n').count()) + 1;
            Err(IoError::format(path, Some(line), "expected UTF-8 text, found invalid bytes"))
        }
    }
}

/// Writes `text` to `path`, replacing the file.
pub(crate) fn write_text(path: &Path, text: &str) -> Result<(), IoError> {
    std::fs::write(path, text).map_err(|e| IoError::io(path, "cannot write file", e))
}

/// One line of a text file.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Line<'a> {
    /// 1-based line number.
    pub no: usize,
    /// Content without the line terminator (`\n` or `\r\n`).
    pub text: &'a str,
    /// False only for a last line that is not followed by a newline.
    pub terminated: bool,
}

impl Line<'_> {
    pub fn is_blank(&self) -> bool {
        self.text.trim().is_empty()
    }
}

/// Iterates over the lines of `text`. A final newline does not produce an extra empty line.
pub(crate) fn lines(text: &str) -> impl Iterator<Item = Line<'_>> {
    let mut rest = Some(text);
    let mut no = 0usize;
    std::iter::from_fn(move || {
        let r = rest?;
        if r.is_empty() {
            rest = None;
            return None;
        }
        no += 1;
        match r.split_once('\n') {
            Some((line, tail)) => {
                rest = Some(tail);
                Some(Line { no, text: line.strip_suffix('\r').unwrap_or(line), terminated: true })
            }
            None => {
                rest = None;
                Some(Line { no, text: r.strip_suffix('\r').unwrap_or(r), terminated: false })
            }
        }
    })
}

/// Parses one numeric field: surrounding whitespace is ignored, an empty field is NaN (missing),
/// `nan`/`NaN`/`inf`/`-inf`/`infinity` are accepted (case-insensitive). `None` = not a number.
pub(crate) fn parse_number(field: &str) -> Option<f64> {
    let t = field.trim();
    if t.is_empty() { Some(f64::NAN) } else { t.parse::<f64>().ok() }
}

/// Appends `v` so that parsing it back gives the identical `f64` (shortest round-trip form;
/// scientific notation for very small or very large magnitudes). NaN is written as `nan_text`.
pub(crate) fn push_f64(out: &mut String, v: f64, nan_text: &str) {
    if v.is_nan() {
        out.push_str(nan_text);
    } else if v.is_infinite() {
        out.push_str(if v > 0.0 { "inf" } else { "-inf" });
    } else {
        let a = v.abs();
        // `{}` never uses an exponent: 1e-300 would become 300 digits. Both forms round-trip.
        let _ = if a != 0.0 && !(1e-5..1e16).contains(&a) { write!(out, "{v:e}") } else { write!(out, "{v}") };
    }
}

/// Fails if a name to be written into a delimited header contains one of `forbidden` or a line
/// break.
pub(crate) fn check_name(path: &Path, what: &str, name: &str, forbidden: &[char]) -> Result<(), IoError> {
    if let Some(c) = name.chars().find(|c| *c == '\n' || *c == '\r' || forbidden.contains(c)) {
        return Err(IoError::invalid_input(
            path,
            format!("{what} `{}` contains the character {c:?}, which the format cannot hold", name.escape_debug()),
        ));
    }
    Ok(())
}

/// Tracks blank lines in the data part of a file: blank lines after the last row are ignored, a
/// blank line followed by more rows is reported by the caller.
#[derive(Debug, Default)]
pub(crate) struct BlankLines {
    pending: Vec<usize>,
}

impl BlankLines {
    pub fn push(&mut self, line: usize) {
        self.pending.push(line);
    }

    /// Blank lines seen since the previous row (taken: the caller decides what they mean).
    pub fn take(&mut self) -> Vec<usize> {
        std::mem::take(&mut self.pending)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn lines_numbers_and_termination() {
        let v: Vec<_> = lines("a\r\nb\n\nc").map(|l| (l.no, l.text, l.terminated)).collect();
        assert_eq!(v, vec![(1, "a", true), (2, "b", true), (3, "", true), (4, "c", false)]);
        let v: Vec<_> = lines("a\n").map(|l| (l.no, l.text, l.terminated)).collect();
        assert_eq!(v, vec![(1, "a", true)]);
        assert_eq!(lines("").count(), 0);
    }

    #[test]
    fn numbers() {
        assert!(parse_number("").unwrap().is_nan());
        assert!(parse_number(" nan ").unwrap().is_nan());
        assert!(parse_number("NaN").unwrap().is_nan());
        assert_eq!(parse_number(" -1.5e3").unwrap(), -1500.0);
        assert_eq!(parse_number("-0.00000000").unwrap(), 0.0);
        assert!(parse_number("1.2.3").is_none());
        assert!(parse_number("abc").is_none());
    }

    #[test]
    fn formatting_round_trips() {
        for v in [
            0.0,
            -0.0,
            1.0,
            0.1,
            -6.00676259678275e-18,
            1e-300,
            1.7976931348623157e308,
            123456.789,
            5e-324,
            0.3633877274816821,
            1e16,
            9.999999999999998e15,
        ] {
            let mut s = String::new();
            push_f64(&mut s, v, "");
            assert!(s.len() < 30, "{s}");
            let back: f64 = s.parse().unwrap();
            assert_eq!(back.to_bits(), v.to_bits(), "{v} -> {s}");
        }
        let mut s = String::new();
        push_f64(&mut s, f64::NAN, "NaN");
        push_f64(&mut s, f64::NEG_INFINITY, "");
        assert_eq!(s, "NaN-inf");
    }
}
