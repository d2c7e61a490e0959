//! Helpers shared by the check tests: the bundled data, doctored copies in a temporary folder.
#![allow(dead_code, unused_imports, clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use kinefuse_check::{DataArgs, Report, Severity};
pub use kinefuse_test_support::{TempDir, data, data_dir, repo};

/// A shipped config copied into `dir` with its relative paths made absolute (so that it still finds the
/// model and data) and the text replacements `edits` applied (each must match).
pub fn copy_config(dir: &TempDir, rel: &str, edits: &[(&str, &str)]) -> PathBuf {
    let src = repo(rel);
    let base = src.parent().unwrap().canonicalize().unwrap();
    let mut text = std::fs::read_to_string(&src).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{rel} has no `{from}`");
        text = text.replacen(from, to, 1);
    }
    // Every quoted relative path ("../…" or "x.toml") becomes absolute.
    let mut out = String::new();
    for line in text.lines() {
        let mut l = line.to_string();
        for q in line.split('"').skip(1).step_by(2) {
            if q.starts_with("../") {
                let abs = base.join(q);
                l = l.replace(&format!("\"{q}\""), &format!("{:?}", abs.display().to_string()));
            }
        }
        out.push_str(&l);
        out.push('\n');
    }
    let name = Path::new(rel).file_name().unwrap().to_str().unwrap();
    dir.write(name, &out)
}

/// Runs the check on a config with data files given on the command line.
pub fn check(config: &Path, files: &[PathBuf]) -> Report {
    kinefuse_check::check(config, &DataArgs { files: files.to_vec(), ..DataArgs::default() })
}

/// The report's findings of severity `s` as text (for assertion messages).
pub fn listing(r: &Report) -> String {
    r.to_string()
}

/// Asserts that `r` has an error with `code` and returns it.
pub fn error<'a>(r: &'a Report, code: &'a str) -> &'a kinefuse_check::Finding {
    r.with_code(code).find(|f| f.severity == Severity::Error).unwrap_or_else(|| panic!("no error [{code}] in:\n{r}"))
}

/// A wide CSV table read, changed by `f` and written to `dir/name`.
pub fn doctor_csv(dir: &TempDir, src: &Path, name: &str, f: impl FnOnce(&mut kinefuse_io::Table)) -> PathBuf {
    let mut t = kinefuse_io::read_csv_table(src).unwrap();
    f(&mut t);
    let p = dir.join(name);
    kinefuse_io::write_csv_table(&p, &t).unwrap();
    p
}
