//! Findings and the report that lists them.

use std::fmt;
use std::path::{Component, Path, PathBuf};

/// How bad a finding is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Severity {
    /// The run would fail, or its estimates would be wrong.
    Error,
    /// Plausible but suspicious: the estimates may be degraded.
    Warning,
    /// A check that could not be made (no data for it), or a fact worth knowing.
    Note,
}

impl Severity {
    /// `error`, `warning` or `note`.
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            Severity::Error => "error",
            Severity::Warning => "warning",
            Severity::Note => "note",
        }
    }
}

/// One problem found.
#[derive(Clone, Debug, PartialEq)]
pub struct Finding {
    /// Severity.
    pub severity: Severity,
    /// Stable short name of the check, e.g. `gyro-units` (docs/troubleshooting.md lists them).
    pub code: &'static str,
    /// Where: the file and the column, frame, IMU or config key.
    pub place: String,
    /// What is wrong (with the numbers that show it).
    pub message: String,
    /// What the mistake would do to the estimates (or to the run).
    pub symptom: String,
    /// How to fix it.
    pub fix: String,
}

impl Finding {
    /// A finding; `symptom` and `fix` are added with [`Finding::symptom`] and [`Finding::fix`].
    pub fn new(severity: Severity, code: &'static str, place: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            severity,
            code,
            place: place.into(),
            message: message.into(),
            symptom: String::new(),
            fix: String::new(),
        }
    }

    /// Sets what the mistake does to the estimates.
    #[must_use]
    pub fn symptom(mut self, s: impl Into<String>) -> Self {
        self.symptom = s.into();
        self
    }

    /// Sets how to fix it.
    #[must_use]
    pub fn fix(mut self, s: impl Into<String>) -> Self {
        self.fix = s.into();
        self
    }
}

impl fmt::Display for Finding {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}[{}]: {}: {}", self.severity.label(), self.code, self.place, self.message)?;
        if !self.symptom.is_empty() {
            write!(f, "\n    in the estimates: {}", self.symptom)?;
        }
        if !self.fix.is_empty() {
            write!(f, "\n    fix: {}", self.fix)?;
        }
        Ok(())
    }
}

/// Everything `kinefuse check` found for one config.
#[derive(Clone, Debug, Default)]
pub struct Report {
    /// The config checked.
    pub target: PathBuf,
    /// What was read (one line each: the model, every data file with its size and rate).
    pub inputs: Vec<String>,
    /// The findings, in the order the checks ran.
    pub findings: Vec<Finding>,
}

impl Report {
    /// An empty report for `target`.
    #[must_use]
    pub fn new(target: &Path) -> Self {
        Self { target: target.to_path_buf(), ..Self::default() }
    }

    /// Adds a finding.
    pub fn push(&mut self, f: Finding) {
        self.findings.push(f);
    }

    /// Records an input that was read.
    pub fn input(&mut self, kind: &str, text: impl fmt::Display) {
        self.inputs.push(format!("{kind:<8} {text}"));
    }

    /// Number of findings of severity `s`.
    #[must_use]
    pub fn count(&self, s: Severity) -> usize {
        self.findings.iter().filter(|f| f.severity == s).count()
    }

    /// Number of errors.
    #[must_use]
    pub fn errors(&self) -> usize {
        self.count(Severity::Error)
    }

    /// Whether some finding has this code.
    #[must_use]
    pub fn has(&self, code: &str) -> bool {
        self.findings.iter().any(|f| f.code == code)
    }

    /// The findings with this code.
    pub fn with_code<'a>(&'a self, code: &'a str) -> impl Iterator<Item = &'a Finding> + 'a {
        self.findings.iter().filter(move |f| f.code == code)
    }

    /// The last line: `summary: <config>: 2 errors, 1 warning, 0 notes`.
    #[must_use]
    pub fn summary(&self) -> String {
        let n = |s: Severity, one: &str| {
            let k = self.count(s);
            format!("{k} {one}{}", if k == 1 { "" } else { "s" })
        };
        let verdict = if self.errors() > 0 {
            "fix the errors before a session"
        } else if self.count(Severity::Warning) > 0 {
            "no errors; read the warnings"
        } else {
            "ready"
        };
        format!(
            "summary: {}: {}, {}, {} ({verdict})",
            display_path(&self.target),
            n(Severity::Error, "error"),
            n(Severity::Warning, "warning"),
            n(Severity::Note, "note")
        )
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "checking {}", display_path(&self.target))?;
        for i in &self.inputs {
            writeln!(f, "  {i}")?;
        }
        for x in &self.findings {
            writeln!(f, "{x}")?;
        }
        write!(f, "{}", self.summary())
    }
}

/// `path` without `.` and with `dir/..` pairs removed (`config/tcma/../../data/x` → `data/x`), for messages.
#[must_use]
pub fn display_path(path: &Path) -> String {
    let mut out: Vec<Component<'_>> = Vec::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir if matches!(out.last(), Some(Component::Normal(_))) => {
                out.pop();
            }
            c => out.push(c),
        }
    }
    let p: PathBuf = out.iter().collect();
    if p.as_os_str().is_empty() { ".".to_string() } else { p.display().to_string() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_are_shortened_lexically() {
        assert_eq!(display_path(Path::new("config/tcma/../../data/x.csv")), "data/x.csv");
        assert_eq!(display_path(Path::new("../a/./b")), "../a/b");
        assert_eq!(display_path(Path::new("/r/c/../d")), "/r/d");
    }

    #[test]
    fn summary_counts_and_verdict() {
        let mut r = Report::new(Path::new("c.toml"));
        assert!(r.summary().ends_with("0 errors, 0 warnings, 0 notes (ready)"), "{}", r.summary());
        r.push(Finding::new(Severity::Error, "x", "p", "m").symptom("s").fix("f"));
        r.push(Finding::new(Severity::Warning, "y", "p", "m"));
        assert_eq!(r.summary(), "summary: c.toml: 1 error, 1 warning, 0 notes (fix the errors before a session)");
        assert_eq!(r.findings[0].to_string(), "error[x]: p: m\n    in the estimates: s\n    fix: f");
    }
}
