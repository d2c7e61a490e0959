//! The text of pipeline configs (`pipeline.toml`, docs/config.md), built key by key so that a test
//! names only what it changes.

use std::fmt::Display;
use std::path::{Path, PathBuf};

use crate::paths::toml_path;

/// A pipeline config's text: `prefix` and `mode` first, then sections and keys in the order they are
/// added (top-level keys must come before the first [`section`](Self::section)).
#[derive(Debug, Clone)]
pub struct PipelineToml(String);

impl PipelineToml {
    /// `prefix = "<prefix>"` and `mode = "<mode>"` (`"lossless"` or `"live"`).
    pub fn new(prefix: &str, mode: &str) -> Self {
        PipelineToml(format!("prefix = \"{prefix}\"\nmode = \"{mode}\"\n"))
    }

    /// [`new`](Self::new) in lossless mode.
    pub fn lossless(prefix: &str) -> Self {
        Self::new(prefix, "lossless")
    }

    /// A table header, `[name]` (e.g. `imu`, `estimator`, `recorder`).
    pub fn section(mut self, name: &str) -> Self {
        self.0.push_str(&format!("[{name}]\n"));
        self
    }

    /// `key = <value>`, the value written as it is (a TOML value: `2`, `"live"`, `{ rate = 2.0 }`).
    pub fn key(mut self, key: &str, value: impl Display) -> Self {
        self.0.push_str(&format!("{key} = {value}\n"));
        self
    }

    /// `key = "<path>"`.
    pub fn path(self, key: &str, p: &Path) -> Self {
        let v = toml_path(p);
        self.key(key, v)
    }

    /// Raw text (e.g. the lines of another section), followed by a line break if it has none.
    pub fn raw(mut self, text: &str) -> Self {
        self.0.push_str(text);
        if !text.is_empty() && !text.ends_with('\n') {
            self.0.push('\n');
        }
        self
    }

    /// A producer replaying `file`: `[section]`, `source = "replay"`, `file`, and `wait-for-subscribers`
    /// (the lossless start-up waits for that many consumers).
    pub fn replay(self, section: &str, file: &Path, wait_for: usize) -> Self {
        self.section(section).key("source", "\"replay\"").path("file", file).key("wait-for-subscribers", wait_for)
    }

    /// [`replay`](Self::replay) paced by `timing` (a TOML value: `"realtime"`, `{ speed = 4.0 }`).
    pub fn replay_timed(self, section: &str, file: &Path, timing: &str, wait_for: usize) -> Self {
        self.replay(section, file, wait_for).key("timing", timing)
    }

    /// `[estimator]` with `config = "<config>"`.
    pub fn estimator(self, config: &Path) -> Self {
        self.section("estimator").path("config", config)
    }

    /// `[recorder]` with `out = "<out>"`.
    pub fn recorder(self, out: &Path) -> Self {
        self.section("recorder").path("out", out)
    }

    /// The text.
    pub fn text(&self) -> &str {
        &self.0
    }

    /// Writes the text to `<dir>/pipeline.toml` and returns its path.
    pub fn write(&self, dir: &Path) -> PathBuf {
        self.write_as(&dir.join("pipeline.toml"))
    }

    /// Writes the text to `path` and returns it.
    pub fn write_as(&self, path: &Path) -> PathBuf {
        std::fs::write(path, &self.0).unwrap();
        path.to_path_buf()
    }
}

impl Display for PipelineToml {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// The text of a lossless pipeline config with one producer, `[section]`, replaying `file` with `timing`
/// (a TOML value, e.g. `"as-fast-as-possible"`) and waiting for `wait_for` subscribers.
pub fn replay_config(prefix: &str, section: &str, file: &Path, timing: &str, wait_for: usize) -> String {
    PipelineToml::lossless(prefix)
        .section(section)
        .key("source", "\"replay\"")
        .path("file", file)
        .key("timing", timing)
        .key("wait-for-subscribers", wait_for)
        .0
}

/// `config/pipeline/pendulum-estimator.toml` without its markers (the `[markers]` section and the
/// `markers =` data key) and with absolute data paths, written to `<dir>/pendulum-imu-only.toml`: the
/// pendulum estimated from its IMUs alone.
pub fn pendulum_imu_only_estimator(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(crate::repo("config/pipeline/pendulum-estimator.toml")).unwrap();
    assert!(text.contains("[markers]"), "the shipped config uses markers: they are removed here");
    let mut out = String::new();
    let mut in_markers = false;
    for line in crate::paths::absolute_data_paths(&text).lines() {
        if line.starts_with('[') {
            in_markers = line.trim() == "[markers]";
        }
        if in_markers || line.starts_with("markers =") {
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    let path = dir.join("pendulum-imu-only.toml");
    std::fs::write(&path, out).unwrap();
    path
}
