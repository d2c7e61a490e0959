//! Text-line IMU output (Arduino sketches): configurable columns, scales, separator and prefix.
//!
//! The default configuration reads the i2cdevlib `MPU6050_raw` output,
//! `a/g:\t-1788\t-512\t15148\t-263\t212\t-183`: raw int16 accel x y z then gyro x y z, ±2 g
//! (16384 LSB/g) and ±250 °/s (131 LSB per °/s), with no time column. Lines that do not parse (boot
//! messages, partial lines, garbage) are counted as malformed and skipped.

use serde::Deserialize;

use crate::frame::{DecodeStats, DeviceTime, ImuFrame};

/// Standard gravity, m/s² per g.
pub const STANDARD_GRAVITY_MPS2: f64 = 9.80665;
/// Longest line kept, in bytes; longer lines are counted as malformed.
pub const MAX_LINE_LEN: usize = 1024;

/// Unit of the device time column.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TimeUnit {
    /// Arduino `micros()`, an unsigned 32-bit count that wraps.
    #[default]
    Micros,
    /// Arduino `millis()`, an unsigned 32-bit count that wraps.
    Millis,
    /// Seconds as a decimal number.
    Seconds,
}

/// How to read a text line. Column indices count the fields after the prefix, from 0.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct TextConfig {
    /// Field separator; absent = any run of spaces/tabs. Default: absent.
    pub separator: Option<String>,
    /// Text every data line starts with (stripped before splitting); lines without it are malformed.
    /// Default `"a/g:"`.
    pub prefix: Option<String>,
    /// Column of the device time. Default: none.
    pub time_column: Option<usize>,
    /// Unit of the time column. Default `micros`.
    pub time_unit: TimeUnit,
    /// Columns of accel x, y, z. Default `[0, 1, 2]`.
    pub accel_columns: Option<[usize; 3]>,
    /// Columns of gyro x, y, z. Default `[3, 4, 5]`.
    pub gyro_columns: Option<[usize; 3]>,
    /// m/s² per raw unit, per axis. Default 9.80665/16384 (±2 g).
    pub accel_scale_mps2: [f64; 3],
    /// rad/s per raw unit, per axis. Default (π/180)/131 (±250 °/s).
    pub gyro_scale_radps: [f64; 3],
    /// Sensor id written into every frame. Default 0.
    pub sensor: u32,
}

impl Default for TextConfig {
    fn default() -> Self {
        let a = STANDARD_GRAVITY_MPS2 / 16384.0;
        let g = std::f64::consts::PI / 180.0 / 131.0;
        Self {
            separator: None,
            prefix: Some("a/g:".to_string()),
            time_column: None,
            time_unit: TimeUnit::Micros,
            accel_columns: Some([0, 1, 2]),
            gyro_columns: Some([3, 4, 5]),
            accel_scale_mps2: [a; 3],
            gyro_scale_radps: [g; 3],
            sensor: 0,
        }
    }
}

/// A configuration error (from TOML).
#[derive(Debug, thiserror::Error)]
#[error("text protocol config: {0}")]
pub struct ConfigError(#[from] toml::de::Error);

impl TextConfig {
    /// Parses a TOML configuration (keys as the fields, kebab-case; missing keys take the defaults).
    ///
    /// # Errors
    /// Unknown keys, wrong types.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        Ok(toml::from_str(text)?)
    }
}

/// Why one line did not decode. `column` counts fields after the prefix, from 0.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LineError {
    /// The line does not start with the configured prefix.
    #[error("line {line}: does not start with the prefix {prefix:?}")]
    NoPrefix {
        /// Line number (from 1).
        line: u64,
        /// The prefix expected.
        prefix: String,
    },
    /// A configured column is missing.
    #[error("line {line}: column {column} missing ({found} fields)")]
    MissingColumn {
        /// Line number.
        line: u64,
        /// Column index.
        column: usize,
        /// Number of fields found.
        found: usize,
    },
    /// A field is not a finite number.
    #[error("line {line}: column {column} {text:?} is not a number")]
    NotANumber {
        /// Line number.
        line: u64,
        /// Column index.
        column: usize,
        /// The field text (cut to 32 bytes).
        text: String,
    },
    /// The line is not UTF-8 or is too long.
    #[error("line {line}: not UTF-8 text or longer than {MAX_LINE_LEN} bytes")]
    NotText {
        /// Line number.
        line: u64,
    },
}

/// Parses one line (without its line ending). Empty lines return `Ok(None)`.
///
/// # Errors
/// See [`LineError`].
pub fn parse_line(cfg: &TextConfig, line: &str, line_no: u64) -> Result<Option<ImuFrame>, LineError> {
    let mut rest = line.trim_end_matches(['\r', '\n']).trim();
    if rest.is_empty() {
        return Ok(None);
    }
    if let Some(p) = cfg.prefix.as_deref().filter(|p| !p.is_empty()) {
        rest = rest
            .strip_prefix(p)
            .ok_or_else(|| LineError::NoPrefix { line: line_no, prefix: p.to_string() })?
            .trim_start();
    }
    let fields: Vec<&str> = match cfg.separator.as_deref().filter(|s| !s.is_empty()) {
        Some(sep) => rest.split(sep).map(str::trim).collect(),
        None => rest.split_whitespace().collect(),
    };
    let field = |column: usize| -> Result<&str, LineError> {
        fields.get(column).copied().ok_or(LineError::MissingColumn { line: line_no, column, found: fields.len() })
    };
    let number = |column: usize| -> Result<f64, LineError> {
        let t = field(column)?;
        t.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| LineError::NotANumber {
            line: line_no,
            column,
            text: t.chars().take(32).collect(),
        })
    };
    let vec3 = |cols: [usize; 3], scale: [f64; 3]| -> Result<[f64; 3], LineError> {
        Ok([number(cols[0])? * scale[0], number(cols[1])? * scale[1], number(cols[2])? * scale[2]])
    };
    let mut f = ImuFrame { sensor: cfg.sensor, ..ImuFrame::default() };
    if let Some(c) = cfg.time_column {
        let t = field(c)?;
        let bad = || LineError::NotANumber { line: line_no, column: c, text: t.chars().take(32).collect() };
        f.device_time = Some(match cfg.time_unit {
            TimeUnit::Micros => DeviceTime::Micros32(t.parse().map_err(|_| bad())?),
            TimeUnit::Millis => DeviceTime::Millis32(t.parse().map_err(|_| bad())?),
            TimeUnit::Seconds => DeviceTime::Seconds(t.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(bad)?),
        });
    }
    if let Some(c) = cfg.accel_columns {
        f.specific_force_mps2 = Some(vec3(c, cfg.accel_scale_mps2)?);
    }
    if let Some(c) = cfg.gyro_columns {
        f.gyro_radps = Some(vec3(c, cfg.gyro_scale_radps)?);
    }
    Ok(Some(f))
}

/// Streaming line decoder: push byte chunks, iterate frames; bad lines are counted, the last error kept.
#[derive(Debug)]
pub struct TextDecoder {
    cfg: TextConfig,
    line: Vec<u8>,
    overlong: bool,
    line_no: u64,
    out: std::collections::VecDeque<ImuFrame>,
    stats: DecodeStats,
    last_error: Option<LineError>,
}

impl TextDecoder {
    /// A decoder with this configuration.
    #[must_use]
    pub fn new(cfg: TextConfig) -> Self {
        Self {
            cfg,
            line: Vec::new(),
            overlong: false,
            line_no: 0,
            out: Default::default(),
            stats: DecodeStats::default(),
            last_error: None,
        }
    }

    /// Appends received bytes.
    pub fn push(&mut self, data: &[u8]) {
        for &b in data {
            if b == b'\n' {
                self.end_line();
            } else if self.line.len() < MAX_LINE_LEN {
                self.line.push(b);
            } else {
                self.overlong = true;
            }
        }
    }

    /// Declares the end of the input (a last line without a newline is still decoded).
    pub fn finish(&mut self) {
        if !self.line.is_empty() || self.overlong {
            self.end_line();
        }
    }

    fn end_line(&mut self) {
        self.line_no += 1;
        let r = match std::str::from_utf8(&self.line) {
            Ok(s) if !self.overlong => parse_line(&self.cfg, s, self.line_no),
            _ => Err(LineError::NotText { line: self.line_no }),
        };
        match r {
            Ok(Some(f)) => {
                self.stats.frames += 1;
                self.out.push_back(f);
            }
            Ok(None) => {}
            Err(e) => {
                self.stats.malformed += 1;
                self.last_error = Some(e);
            }
        }
        self.line.clear();
        self.overlong = false;
    }

    /// Statistics (`malformed` = lines rejected).
    #[must_use]
    pub fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// The most recent line error, for a diagnostic.
    #[must_use]
    pub fn last_error(&self) -> Option<&LineError> {
        self.last_error.as_ref()
    }
}

impl Iterator for TextDecoder {
    type Item = ImuFrame;
    fn next(&mut self) -> Option<ImuFrame> {
        self.out.pop_front()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_toml_overrides_and_rejects_typos() {
        let c = TextConfig::from_toml(
            "separator = \",\"\nprefix = \"\"\ntime-column = 0\naccel-columns = [1, 2, 3]\ngyro-columns = [4, 5, 6]\n",
        )
        .expect("valid config");
        assert_eq!(c.time_column, Some(0));
        assert_eq!(c.accel_scale_mps2, TextConfig::default().accel_scale_mps2);
        let f = parse_line(&c, "1000,0,0,16384,0,0,131", 1).expect("parses").expect("a frame");
        assert_eq!(f.device_time, Some(DeviceTime::Micros32(1000)));
        assert!((f.specific_force_mps2.expect("accel")[2] - STANDARD_GRAVITY_MPS2).abs() < 1e-12);
        assert!((f.gyro_radps.expect("gyro")[2] - 1f64.to_radians()).abs() < 1e-12);
        assert!(TextConfig::from_toml("time_colum = 1").is_err());
    }

    #[test]
    fn errors_name_line_and_column() {
        let e = parse_line(&TextConfig::default(), "a/g:\t1\t2\tx\t4\t5\t6", 7).expect_err("bad number");
        assert_eq!(e.to_string(), "line 7: column 2 \"x\" is not a number");
        let e = parse_line(&TextConfig::default(), "a/g:\t1\t2", 3).expect_err("short");
        assert_eq!(e, LineError::MissingColumn { line: 3, column: 2, found: 2 });
    }
}
