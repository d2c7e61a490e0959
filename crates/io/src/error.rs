//! The crate's error type.

use std::path::{Path, PathBuf};

/// Everything that can go wrong while reading or writing a data file.
///
/// Every variant names the file (`path`) and, when the problem is tied to one line of it, the
/// 1-based line number (`line`). `Display` renders as `path:line: what was expected`, e.g.
/// `trials/kuka_T1/markers.trc:123: expected 86 fields, found 88`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IoError {
    /// The operating system refused to open, read or write the file.
    #[error("{}: {message}: {source}", loc(.path, .line))]
    Io {
        path: PathBuf,
        line: Option<usize>,
        /// What was attempted, e.g. `cannot read file`.
        message: String,
        #[source]
        source: std::io::Error,
    },
    /// The file's structure is not what the format requires (wrong number of fields, missing
    /// header line, truncated file, inconsistent header counts, ...).
    #[error("{}: {message}", loc(.path, .line))]
    Format { path: PathBuf, line: Option<usize>, message: String },
    /// One field could not be interpreted (not a number, unknown unit, ...).
    #[error("{}: column `{column}`: expected {expected}, found `{found}`", loc(.path, .line))]
    Value {
        path: PathBuf,
        line: Option<usize>,
        /// Column label (or header key) the field belongs to.
        column: String,
        /// What the field should have been, e.g. `a number`.
        expected: String,
        /// The offending text (trimmed, possibly shortened).
        found: String,
    },
    /// A column that the caller needs is not in the file.
    #[error("{}: missing column `{column}` (the file has: {})", loc(.path, .line), list(.available))]
    MissingColumn { path: PathBuf, line: Option<usize>, column: String, available: Vec<String> },
    /// Two files (or two parts of one file) that must agree do not, e.g. the time columns of a
    /// gyroscope and an accelerometer file.
    #[error("{}: {message}", loc(.path, .line))]
    Mismatch { path: PathBuf, line: Option<usize>, message: String },
    /// A writer was given data it cannot represent (ragged columns, a name containing the
    /// delimiter, ...). Nothing was written.
    #[error("{}: cannot write: {message}", loc(.path, .line))]
    InvalidInput { path: PathBuf, line: Option<usize>, message: String },
}

impl IoError {
    /// The file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            IoError::Io { path, .. }
            | IoError::Format { path, .. }
            | IoError::Value { path, .. }
            | IoError::MissingColumn { path, .. }
            | IoError::Mismatch { path, .. }
            | IoError::InvalidInput { path, .. } => path,
        }
    }

    /// The 1-based line of the file the error is about, if it is tied to one.
    pub fn line(&self) -> Option<usize> {
        match self {
            IoError::Io { line, .. }
            | IoError::Format { line, .. }
            | IoError::Value { line, .. }
            | IoError::MissingColumn { line, .. }
            | IoError::Mismatch { line, .. }
            | IoError::InvalidInput { line, .. } => *line,
        }
    }

    pub(crate) fn io(path: &Path, message: &str, source: std::io::Error) -> Self {
        IoError::Io { path: path.to_path_buf(), line: None, message: message.to_string(), source }
    }

    pub(crate) fn format(path: &Path, line: Option<usize>, message: impl Into<String>) -> Self {
        IoError::Format { path: path.to_path_buf(), line, message: message.into() }
    }

    pub(crate) fn value(
        path: &Path,
        line: Option<usize>,
        column: impl Into<String>,
        expected: impl Into<String>,
        found: &str,
    ) -> Self {
        IoError::Value {
            path: path.to_path_buf(),
            line,
            column: column.into(),
            expected: expected.into(),
            found: shorten(found.trim()),
        }
    }

    pub(crate) fn invalid_input(path: &Path, message: impl Into<String>) -> Self {
        IoError::InvalidInput { path: path.to_path_buf(), line: None, message: message.into() }
    }
}

fn loc(path: &Path, line: &Option<usize>) -> String {
    match line {
        Some(l) => format!("{}:{l}", path.display()),
        None => path.display().to_string(),
    }
}

fn list(names: &[String]) -> String {
    const MAX: usize = 40;
    if names.is_empty() {
        return "no columns".to_string();
    }
    let mut s = names.iter().take(MAX).map(|n| format!("`{n}`")).collect::<Vec<_>>().join(", ");
    if names.len() > MAX {
        s.push_str(&format!(", ... ({} in total)", names.len()));
    }
    s
}

/// Keeps error messages readable when a whole garbage line ends up in `found`.
fn shorten(s: &str) -> String {
    const MAX: usize = 60;
    if s.chars().count() <= MAX {
        s.to_string()
    } else {
        let mut out: String = s.chars().take(MAX).collect();
        out.push_str("...");
        out
    }
}
