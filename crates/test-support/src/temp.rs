//! Temporary folders for tests.

use std::path::{Path, PathBuf};

/// A temporary folder that removes itself when the test passes and stays (its path printed) when the
/// test panics — or always with `KINEFUSE_KEEP_TEST_DIRS` set — so that a failure can be looked at and a
/// green run leaves nothing behind in the temporary directory.
#[derive(Debug)]
pub struct TempDir(PathBuf);

impl TempDir {
    /// A fresh, empty folder unique to this process and `tag` (a test's name): `kinefuse-<tag>-<pid>` in
    /// the system's temporary directory, emptied first if a previous run left it.
    pub fn new(tag: &str) -> Self {
        let d = std::env::temp_dir().join(format!("kinefuse-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.0
    }

    /// Writes `text` to `name` inside the folder and returns its path.
    pub fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.0.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }
}

/// A fresh temporary folder unique to this process and `tag`: [`TempDir::new`].
pub fn temp_dir(tag: &str) -> TempDir {
    TempDir::new(tag)
}

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TempDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::thread::panicking() || std::env::var_os("KINEFUSE_KEEP_TEST_DIRS").is_some() {
            eprintln!("test folder kept: {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Writes `src` to `dst` cut in the middle of its line `line` (1-based: the lines before it whole, then
/// the first half of that line, no line break), as a file whose writer stopped mid-row; returns `dst`.
pub fn cut_in_line(src: &Path, dst: &Path, line: usize) -> PathBuf {
    let text = std::fs::read_to_string(src).unwrap();
    let lines: Vec<&str> = text.lines().take(line).collect();
    assert_eq!(lines.len(), line, "{} has fewer than {line} lines", src.display());
    let last = lines[line - 1];
    let cut = format!("{}\n{}", lines[..line - 1].join("\n"), &last[..last.len() / 2]);
    std::fs::write(dst, cut).unwrap();
    dst.to_path_buf()
}
