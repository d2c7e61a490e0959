//! A DBC-driven signal decoder. The DBC is parsed with `can-dbc`; the bit extraction is done here.
//!
//! Bit numbering follows the DBC convention: bit `i` is bit `i % 8` (0 = LSB) of byte `i / 8`.
//! - Intel (`@1`, little-endian): the start bit is the signal's least significant bit, and the signal
//!   runs upward through the bit numbers.
//! - Motorola (`@0`, big-endian): the start bit is the signal's most significant bit; the signal runs
//!   down within a byte and continues at bit 7 of the next byte (`7|16@0-` is a big-endian int16 in
//!   bytes 0–1).
//!
//! Physical value = raw × factor + offset. `SIG_VALTYPE_` float (32-bit) and double (64-bit) signals and
//! simple multiplexing (`M` / `m<n>`) are supported.

use std::collections::HashMap;

use can_dbc::{ByteOrder, Dbc, MessageId, MultiplexIndicator, SignalExtendedValueType, ValueType};

use super::CanFrame;

/// How a signal's raw bits become a number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RawKind {
    /// Unsigned integer.
    Unsigned,
    /// Two's-complement signed integer.
    Signed,
    /// IEEE-754 binary32 (size 32).
    Float32,
    /// IEEE-754 binary64 (size 64).
    Float64,
}

/// Multiplexing role of a signal.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mux {
    /// Always present.
    Plain,
    /// The multiplexor switch.
    Switch,
    /// Present when the switch has this value.
    When(u64),
}

/// One signal, ready for extraction.
#[derive(Clone, Debug, PartialEq)]
pub struct SignalSpec {
    /// Signal name.
    pub name: String,
    /// DBC start bit.
    pub start_bit: u32,
    /// Size in bits (1–64).
    pub size_bits: u32,
    /// Motorola (big-endian) when true, Intel otherwise.
    pub big_endian: bool,
    /// Integer or float interpretation.
    pub kind: RawKind,
    /// Scale.
    pub factor: f64,
    /// Offset.
    pub offset: f64,
    /// Unit text from the DBC.
    pub unit: String,
    /// Multiplexing role.
    pub mux: Mux,
}

/// One message of the DBC.
#[derive(Clone, Debug, PartialEq)]
pub struct MessageSpec {
    /// Message name.
    pub name: String,
    /// Identifier without flags.
    pub id: u32,
    /// 29-bit identifier.
    pub extended: bool,
    /// Declared size in bytes.
    pub size_bytes: u64,
    /// Its signals.
    pub signals: Vec<SignalSpec>,
}

/// A DBC that cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DbcLoadError {
    /// The text does not parse as DBC.
    #[error("DBC parse error: {0}")]
    Parse(String),
    /// A signal cannot be decoded as declared.
    #[error("DBC message {message} (0x{id:X}) signal {signal}: {why}")]
    Signal {
        /// Message name.
        message: String,
        /// Message id.
        id: u32,
        /// Signal name.
        signal: String,
        /// What is wrong.
        why: String,
    },
}

/// A frame that does not fit its DBC message.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DbcDecodeError {
    /// The frame is too short for a signal.
    #[error("CAN id 0x{id:X} ({message}): signal {signal} needs byte {byte} but the frame has {len} bytes")]
    SignalOutOfFrame {
        /// Message id.
        id: u32,
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
        /// First byte index that is missing.
        byte: usize,
        /// Frame length.
        len: usize,
    },
}

/// A decoded signal value.
#[derive(Clone, Debug, PartialEq)]
pub struct SignalValue<'a> {
    /// Signal name.
    pub name: &'a str,
    /// Physical value (raw × factor + offset).
    pub value: f64,
    /// Unit text.
    pub unit: &'a str,
}

/// Extracts `size` bits at DBC `start_bit` from `data`; `None` if a bit lies beyond `data` (the first
/// missing byte index is returned in the error) or `size` is not 1–64.
///
/// # Errors
/// `Err(byte)`: the first byte index needed that `data` lacks; `Err(usize::MAX)` for a bad size.
pub fn extract_raw(data: &[u8], start_bit: u32, size: u32, big_endian: bool) -> Result<u64, usize> {
    if !(1..=64).contains(&size) {
        return Err(usize::MAX);
    }
    let bit_at = |pos: u32| -> Result<u64, usize> {
        let byte = (pos / 8) as usize;
        data.get(byte).map(|b| u64::from((b >> (pos % 8)) & 1)).ok_or(byte)
    };
    let mut raw = 0u64;
    if big_endian {
        let mut pos = start_bit;
        for k in 0..size {
            raw = (raw << 1) | bit_at(pos)?;
            if k + 1 < size {
                pos = if pos.is_multiple_of(8) { pos + 15 } else { pos - 1 };
            }
        }
    } else {
        for k in 0..size {
            raw |= bit_at(start_bit + k)? << k;
        }
    }
    Ok(raw)
}

impl SignalSpec {
    /// Decodes this signal's physical value from frame data.
    ///
    /// # Errors
    /// `Err(byte)` as in [`extract_raw`].
    pub fn decode(&self, data: &[u8]) -> Result<f64, usize> {
        let raw = extract_raw(data, self.start_bit, self.size_bits, self.big_endian)?;
        let v = match self.kind {
            RawKind::Unsigned => raw as f64,
            RawKind::Signed => {
                let shift = 64 - self.size_bits;
                (((raw << shift) as i64) >> shift) as f64
            }
            RawKind::Float32 => f64::from(f32::from_bits(raw as u32)),
            RawKind::Float64 => f64::from_bits(raw),
        };
        Ok(v * self.factor + self.offset)
    }
}

/// Messages by (id, extended), decoded by their DBC signals.
#[derive(Clone, Debug, Default)]
pub struct DbcDecoder {
    messages: HashMap<(u32, bool), MessageSpec>,
}

impl DbcDecoder {
    /// Parses DBC text.
    ///
    /// # Errors
    /// [`DbcLoadError::Parse`] (the parser's message, with line and column), or
    /// [`DbcLoadError::Signal`] for a signal of size 0 or > 64, or a float signal of the wrong size.
    pub fn parse(text: &str) -> Result<Self, DbcLoadError> {
        let dbc = Dbc::try_from(text).map_err(|e| DbcLoadError::Parse(e.to_string()))?;
        let mut messages = HashMap::new();
        for m in &dbc.messages {
            let (id, extended) = match m.id {
                MessageId::Standard(i) => (u32::from(i), false),
                MessageId::Extended(i) => (i, true),
            };
            let mut signals = Vec::new();
            for s in &m.signals {
                let err =
                    |why: String| DbcLoadError::Signal { message: m.name.clone(), id, signal: s.name.clone(), why };
                let size_bits = u32::try_from(s.size).ok().filter(|n| (1..=64).contains(n));
                let size_bits = size_bits.ok_or_else(|| err(format!("size {} is not 1-64 bits", s.size)))?;
                let start_bit = u32::try_from(s.start_bit)
                    .ok()
                    .filter(|&b| b < 512)
                    .ok_or_else(|| err(format!("start bit {} is beyond 64 bytes", s.start_bit)))?;
                let ext = dbc.extended_value_type_for_signal(m.id, &s.name);
                let kind = match (ext, s.value_type) {
                    (Some(SignalExtendedValueType::IEEEfloat32Bit), _) if size_bits == 32 => RawKind::Float32,
                    (Some(SignalExtendedValueType::IEEEdouble64bit), _) if size_bits == 64 => RawKind::Float64,
                    (Some(SignalExtendedValueType::IEEEfloat32Bit | SignalExtendedValueType::IEEEdouble64bit), _) => {
                        return Err(err(format!("float value type with size {size_bits}")));
                    }
                    (_, ValueType::Signed) => RawKind::Signed,
                    (_, ValueType::Unsigned) => RawKind::Unsigned,
                };
                let mux = match s.multiplexer_indicator {
                    MultiplexIndicator::Plain => Mux::Plain,
                    MultiplexIndicator::Multiplexor => Mux::Switch,
                    MultiplexIndicator::MultiplexedSignal(n)
                    | MultiplexIndicator::MultiplexorAndMultiplexedSignal(n) => Mux::When(n),
                };
                signals.push(SignalSpec {
                    name: s.name.clone(),
                    start_bit,
                    size_bits,
                    big_endian: matches!(s.byte_order, ByteOrder::BigEndian),
                    kind,
                    factor: s.factor,
                    offset: s.offset,
                    unit: s.unit.clone(),
                    mux,
                });
            }
            messages.insert(
                (id, extended),
                MessageSpec { name: m.name.clone(), id, extended, size_bytes: m.size, signals },
            );
        }
        Ok(Self { messages })
    }

    /// The message for an id, if the DBC has it.
    #[must_use]
    pub fn message(&self, id: u32, extended: bool) -> Option<&MessageSpec> {
        self.messages.get(&(id, extended))
    }

    /// True when some message of the DBC has a signal of this name.
    #[must_use]
    pub fn has_signal(&self, name: &str) -> bool {
        self.messages.values().any(|m| m.signals.iter().any(|s| s.name == name))
    }

    /// Number of messages.
    #[must_use]
    pub fn len(&self) -> usize {
        self.messages.len()
    }

    /// True when the DBC has no messages.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.messages.is_empty()
    }

    /// Decodes every signal of the frame's message (for multiplexed messages: the switch, the plain
    /// signals and those selected by the switch). `Ok(None)` when the DBC does not know the id, or the
    /// frame is a remote request.
    ///
    /// # Errors
    /// [`DbcDecodeError::SignalOutOfFrame`] when the frame is shorter than a signal needs.
    pub fn decode(&self, frame: &CanFrame) -> Result<Option<Vec<SignalValue<'_>>>, DbcDecodeError> {
        let Some(m) = self.message(frame.id, frame.extended) else { return Ok(None) };
        if frame.rtr {
            return Ok(None);
        }
        let out_of_frame = |s: &SignalSpec, byte: usize| DbcDecodeError::SignalOutOfFrame {
            id: m.id,
            message: m.name.clone(),
            signal: s.name.clone(),
            byte,
            len: frame.data.len(),
        };
        let mut switch = None;
        for s in m.signals.iter().filter(|s| s.mux == Mux::Switch) {
            let raw =
                extract_raw(&frame.data, s.start_bit, s.size_bits, s.big_endian).map_err(|b| out_of_frame(s, b))?;
            switch = Some(raw);
        }
        let mut out = Vec::with_capacity(m.signals.len());
        for s in &m.signals {
            if let Mux::When(n) = s.mux
                && switch != Some(n)
            {
                continue;
            }
            let value = s.decode(&frame.data).map_err(|b| out_of_frame(s, b))?;
            out.push(SignalValue { name: &s.name, value, unit: &s.unit });
        }
        Ok(Some(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motorola_and_intel_layouts() {
        let d = [0x12, 0x34, 0x56, 0x78, 0x9A, 0xBC, 0xDE, 0xF0];
        // Motorola 7|16@0: bytes 0-1 big-endian.
        assert_eq!(extract_raw(&d, 7, 16, true), Ok(0x1234));
        // Motorola 23|16@0: bytes 2-3.
        assert_eq!(extract_raw(&d, 23, 16, true), Ok(0x5678));
        // Motorola 7|32@0: bytes 0-3.
        assert_eq!(extract_raw(&d, 7, 32, true), Ok(0x1234_5678));
        // Motorola 4 bits starting at bit 3 (low nibble of byte 0).
        assert_eq!(extract_raw(&d, 3, 4, true), Ok(0x2));
        // Motorola 12 bits from bit 3: low nibble of byte 0 then byte 1.
        assert_eq!(extract_raw(&d, 3, 12, true), Ok(0x234));
        // Intel 0|16@1: bytes 0-1 little-endian.
        assert_eq!(extract_raw(&d, 0, 16, false), Ok(0x3412));
        // Intel 4|8@1: high nibble of byte 0, low nibble of byte 1.
        assert_eq!(extract_raw(&d, 4, 8, false), Ok(0x41));
        // Intel 64 bits.
        assert_eq!(extract_raw(&d, 0, 64, false), Ok(u64::from_le_bytes(d)));
        // Out of frame: names the missing byte.
        assert_eq!(extract_raw(&d[..1], 7, 16, true), Err(1));
    }

    #[test]
    fn signed_factor_offset_float_and_mux() {
        let dbc = r#"VERSION ""

BU_: N

BO_ 256 Test: 8 N
 SG_ be_s16 : 7|16@0- (0.5,1) [0|0] "u" N
 SG_ le_u8 : 16|8@1+ (1,-10) [0|0] "" N
 SG_ le_f32 : 32|32@1- (1,0) [0|0] "" N

BO_ 2147483905 Ext: 8 N
 SG_ sel M : 0|8@1+ (1,0) [0|0] "" N
 SG_ a m1 : 8|8@1+ (1,0) [0|0] "" N
 SG_ b m2 : 8|8@1- (1,0) [0|0] "" N

SIG_VALTYPE_ 256 le_f32 : 1;
"#;
        let d = DbcDecoder::parse(dbc).expect("parses");
        let mut data = vec![0xFF, 0xFE, 20, 0];
        data.extend_from_slice(&1.25f32.to_le_bytes());
        let f = CanFrame { id: 256, extended: false, rtr: false, rtr_len: 0, fd: false, fd_flags: 0, data };
        let v = d.decode(&f).expect("fits").expect("known");
        assert_eq!(v.iter().map(|s| s.value).collect::<Vec<_>>(), [-2.0 * 0.5 + 1.0, 10.0, 1.25]);
        let ext = CanFrame { id: 0x101, extended: true, data: vec![2, 0xFF], ..f.clone() };
        let v = d.decode(&ext).expect("fits").expect("known");
        assert_eq!(v.iter().map(|s| (s.name, s.value)).collect::<Vec<_>>(), [("sel", 2.0), ("b", -1.0)]);
        let short = CanFrame { data: vec![0xFF], ..f };
        let e = d.decode(&short).expect_err("too short").to_string();
        assert!(e.contains("be_s16") && e.contains("byte 1"), "{e}");
        assert!(DbcDecoder::parse("BO_ nonsense").is_err());
    }
}
