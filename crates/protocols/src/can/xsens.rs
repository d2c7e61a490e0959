//! Xsens MTi CAN output: the shipped default DBC and a sample assembler.
//!
//! The MTi sends each sample as a group of messages (SampleTime 0x005 first, then GroupCounter 0x006,
//! StatusWord 0x011, Quaternion 0x021, RateOfTurn 0x032, Acceleration 0x034, …). The assembler starts a
//! new sample on every SampleTime message, fills it from the following messages by signal name, emits it
//! when the next SampleTime arrives (or at [`XsensCanAssembler::finish`]), and counts GroupCounter gaps.

use std::collections::HashMap;

use serde::Deserialize;

use super::CanRecord;
use super::dbc::{DbcDecoder, DbcLoadError};
use crate::frame::{DecodeStats, DeviceTime, ImuFrame};

/// The shipped default DBC (`config/can/xsens-mti.dbc`).
pub const XSENS_MTI_DBC: &str = include_str!("../../../../config/can/xsens-mti.dbc");

/// Which DBC signals fill which [`ImuFrame`] fields.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct CanImuMapping {
    /// CAN id (11-bit) whose arrival starts a new sample. Default 0x005.
    pub sample_start_id: u32,
    /// SampleTimeFine signal (10 kHz ticks). Default `SampleTimeFine`.
    pub sample_time: String,
    /// GroupCounter signal (u16). Default `GroupCounter`.
    pub counter: String,
    /// StatusWord signal. Default `StatusWord`.
    pub status: String,
    /// Rate of turn x, y, z (rad/s after the DBC scale). Default `gyrX`, `gyrY`, `gyrZ`.
    pub gyro: [String; 3],
    /// Acceleration x, y, z (m/s² after the DBC scale). Default `accX`, `accY`, `accZ`.
    pub accel: [String; 3],
    /// Quaternion w, x, y, z. Default `q0` … `q3`.
    pub quaternion_wxyz: [String; 4],
    /// Sensor id written into every frame. Default 0.
    pub sensor: u32,
}

impl Default for CanImuMapping {
    fn default() -> Self {
        let s = |v: &str| v.to_string();
        Self {
            sample_start_id: 0x005,
            sample_time: s("SampleTimeFine"),
            counter: s("GroupCounter"),
            status: s("StatusWord"),
            gyro: [s("gyrX"), s("gyrY"), s("gyrZ")],
            accel: [s("accX"), s("accY"), s("accZ")],
            quaternion_wxyz: [s("q0"), s("q1"), s("q2"), s("q3")],
            sensor: 0,
        }
    }
}

/// A mapping configuration error (from TOML).
#[derive(Debug, thiserror::Error)]
#[error("CAN mapping config: {0}")]
pub struct MappingError(#[from] toml::de::Error);

impl CanImuMapping {
    /// Parses a TOML mapping (kebab-case keys as the fields; missing keys take the Xsens defaults).
    ///
    /// # Errors
    /// Unknown keys, wrong types.
    pub fn from_toml(text: &str) -> Result<Self, MappingError> {
        Ok(toml::from_str(text)?)
    }
}

/// The DBC does not have what the mapping needs (the device's output, the DBC and the mapping disagree).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("the DBC does not match the signal mapping: {0}")]
pub struct DbcMismatch(pub String);

impl CanImuMapping {
    /// Checks the mapping against a DBC: the DBC must have the sample-start message (`sample-start-id`), the
    /// sample-time signal and the three gyro and three accelerometer signals. The counter, status and
    /// quaternion signals are optional.
    ///
    /// # Errors
    /// [`DbcMismatch`] listing what is missing.
    pub fn check_dbc(&self, dbc: &DbcDecoder) -> Result<(), DbcMismatch> {
        let mut problems = Vec::new();
        if dbc.message(self.sample_start_id, false).is_none() {
            problems.push(format!("no message with id 0x{:03X} (sample-start-id)", self.sample_start_id));
        }
        if !dbc.has_signal(&self.sample_time) {
            problems.push(format!("no signal `{}` (sample-time)", self.sample_time));
        }
        for (what, names) in [("gyro", &self.gyro), ("accel", &self.accel)] {
            let missing: Vec<&str> = names.iter().filter(|n| !dbc.has_signal(n)).map(String::as_str).collect();
            if !missing.is_empty() {
                problems.push(format!("{what} signals {} missing", missing.join(", ")));
            }
        }
        if problems.is_empty() { Ok(()) } else { Err(DbcMismatch(problems.join("; "))) }
    }
}

#[derive(Clone, Copy, Debug)]
enum Slot {
    SampleTime,
    Counter,
    Status,
    Gyro(usize),
    Accel(usize),
    Quat(usize),
}

#[derive(Debug, Default)]
struct Pending {
    host_time_us: u64,
    time: Option<u32>,
    counter: Option<u16>,
    status: Option<u32>,
    gyro: [Option<f64>; 3],
    accel: [Option<f64>; 3],
    quat: [Option<f64>; 4],
}

fn all<const N: usize>(v: [Option<f64>; N]) -> Option<[f64; N]> {
    if v.iter().all(Option::is_some) { Some(v.map(|x| x.unwrap_or(f64::NAN))) } else { None }
}

/// One assembled sample with the host time of its SampleTime message.
#[derive(Clone, Debug, PartialEq)]
pub struct CanSample {
    /// Host receive time of the message that started the sample, µs.
    pub host_time_us: u64,
    /// The sample.
    pub frame: ImuFrame,
}

/// Assembles [`CanSample`]s from CAN records; see the module documentation.
#[derive(Debug)]
pub struct XsensCanAssembler {
    dbc: DbcDecoder,
    mapping: CanImuMapping,
    slots: HashMap<String, Slot>,
    pending: Option<Pending>,
    last_counter: Option<u16>,
    stats: DecodeStats,
    last_error: Option<String>,
    length_mismatches: u64,
    last_mismatch: Option<String>,
}

impl XsensCanAssembler {
    /// The Xsens default: shipped DBC, default mapping.
    ///
    /// # Errors
    /// Only if the shipped DBC were broken (it is tested).
    pub fn xsens_default() -> Result<Self, DbcLoadError> {
        Ok(Self::new(DbcDecoder::parse(XSENS_MTI_DBC)?, CanImuMapping::default()))
    }

    /// An assembler over any DBC whose signal names are given by `mapping`.
    #[must_use]
    pub fn new(dbc: DbcDecoder, mapping: CanImuMapping) -> Self {
        let mut slots = HashMap::new();
        slots.insert(mapping.sample_time.clone(), Slot::SampleTime);
        slots.insert(mapping.counter.clone(), Slot::Counter);
        slots.insert(mapping.status.clone(), Slot::Status);
        for i in 0..3 {
            slots.insert(mapping.gyro[i].clone(), Slot::Gyro(i));
            slots.insert(mapping.accel[i].clone(), Slot::Accel(i));
        }
        for i in 0..4 {
            slots.insert(mapping.quaternion_wxyz[i].clone(), Slot::Quat(i));
        }
        Self {
            dbc,
            mapping,
            slots,
            pending: None,
            last_counter: None,
            stats: DecodeStats::default(),
            last_error: None,
            length_mismatches: 0,
            last_mismatch: None,
        }
    }

    fn emit(&mut self) -> Option<CanSample> {
        let p = self.pending.take()?;
        self.stats.frames += 1;
        Some(CanSample {
            host_time_us: p.host_time_us,
            frame: ImuFrame {
                device_time: p.time.map(DeviceTime::XsensFine10kHz),
                counter: p.counter.map(u64::from),
                sensor: self.mapping.sensor,
                gyro_radps: all(p.gyro),
                specific_force_mps2: all(p.accel),
                free_acceleration_mps2: None,
                quaternion_wxyz: all(p.quat),
                status: p.status,
            },
        })
    }

    /// Feeds one record; returns the previous sample when this record starts a new one.
    pub fn push(&mut self, rec: &CanRecord) -> Option<CanSample> {
        self.check_length(rec);
        let values = match self.dbc.decode(&rec.frame) {
            Ok(Some(v)) => v.iter().filter_map(|v| self.slots.get(v.name).map(|s| (*s, v.value))).collect::<Vec<_>>(),
            Ok(None) => {
                self.stats.other_messages += 1;
                return None;
            }
            Err(e) => {
                self.stats.malformed += 1;
                self.last_error = Some(e.to_string());
                return None;
            }
        };
        let starts = !rec.frame.extended && rec.frame.id == self.mapping.sample_start_id;
        let done = if starts { self.emit() } else { None };
        if starts {
            self.pending = Some(Pending { host_time_us: rec.time_us, ..Pending::default() });
        }
        let Some(p) = self.pending.as_mut() else {
            // Data before the first SampleTime belongs to no sample.
            self.stats.other_messages += 1;
            return done;
        };
        let mut counter = None;
        for (slot, v) in values {
            match slot {
                Slot::SampleTime => p.time = Some(v as u32),
                Slot::Counter => {
                    p.counter = Some(v as u16);
                    counter = p.counter;
                }
                Slot::Status => p.status = Some(v as u32),
                Slot::Gyro(i) => p.gyro[i] = Some(v),
                Slot::Accel(i) => p.accel[i] = Some(v),
                Slot::Quat(i) => p.quat[i] = Some(v),
            }
        }
        if let Some(c) = counter {
            if let Some(last) = self.last_counter {
                let step = c.wrapping_sub(last);
                if step > 1 && step < 0x8000 {
                    self.stats.counter_gaps += u64::from(step - 1);
                }
            }
            self.last_counter = Some(c);
        }
        done
    }

    /// Counts a data frame whose length is not its DBC message's (a shorter one is also dropped as
    /// `malformed` by the decoding; a longer one is decoded).
    fn check_length(&mut self, rec: &CanRecord) {
        let f = &rec.frame;
        let Some(m) = self.dbc.message(f.id, f.extended) else { return };
        if f.rtr || f.data.len() as u64 == m.size_bytes {
            return;
        }
        self.length_mismatches += 1;
        self.last_mismatch = Some(format!(
            "CAN id 0x{:03X} ({}): {} data bytes, the DBC declares {}",
            f.id,
            m.name,
            f.data.len(),
            m.size_bytes
        ));
    }

    /// Data frames whose length differs from their DBC message's, and the last of them in words.
    #[must_use]
    pub fn length_mismatches(&self) -> (u64, Option<&str>) {
        (self.length_mismatches, self.last_mismatch.as_deref())
    }

    /// Emits the last sample at the end of the input.
    pub fn finish(&mut self) -> Option<CanSample> {
        self.emit()
    }

    /// Statistics: `frames` = samples emitted, `other_messages` = ids not in the DBC (or before the first
    /// SampleTime), `malformed` = frames too short for their DBC message, `counter_gaps` = missing
    /// GroupCounter values.
    #[must_use]
    pub fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// The last decode error, for a diagnostic.
    #[must_use]
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::candump::parse_line;

    #[test]
    fn the_shipped_dbc_fits_the_default_mapping_and_others_are_named() {
        let dbc = DbcDecoder::parse(XSENS_MTI_DBC).expect("shipped DBC");
        assert_eq!(CanImuMapping::default().check_dbc(&dbc), Ok(()));
        let renamed = CanImuMapping {
            sample_start_id: 0x105,
            gyro: ["gx".into(), "gyrY".into(), "gyrZ".into()],
            ..CanImuMapping::default()
        };
        let e = renamed.check_dbc(&dbc).expect_err("mismatch").to_string();
        assert!(e.contains("no message with id 0x105") && e.contains("gyro signals gx missing"), "{e}");
        let none = CanImuMapping {
            sample_time: "t".into(),
            gyro: ["a".into(), "b".into(), "c".into()],
            accel: ["d".into(), "e".into(), "f".into()],
            ..CanImuMapping::default()
        };
        let e = none.check_dbc(&dbc).expect_err("mismatch").to_string();
        assert!(
            e.contains("no signal `t`") && e.contains("gyro signals a, b, c missing; accel signals d, e, f"),
            "{e}"
        );
    }

    #[test]
    fn frames_of_another_length_than_the_dbc_are_counted() {
        let mut asm = XsensCanAssembler::xsens_default().expect("shipped DBC");
        for (n, line) in
            ["(1.0) can0 005#00000001", "(1.0) can0 034#FFECFFD509D20000", "(1.0) can0 032#FFFD"].iter().enumerate()
        {
            let rec = parse_line(line, n as u64 + 1).expect("line").expect("record");
            assert!(asm.push(&rec).is_none());
        }
        let s = asm.finish().expect("one sample");
        // The long acceleration frame is decoded, the short rate-of-turn frame is not.
        assert!(s.frame.specific_force_mps2.is_some() && s.frame.gyro_radps.is_none());
        let (n, last) = asm.length_mismatches();
        assert_eq!(n, 2);
        assert_eq!(last, Some("CAN id 0x032 (RateOfTurn): 2 data bytes, the DBC declares 6"));
        assert_eq!(asm.stats().malformed, 1);
    }
}
