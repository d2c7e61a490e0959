//! candump log lines: `(1469439874.299654) can1 701#7F`.
//!
//! Grammar (can-utils `lib.c`): `ID#HEX` classic (0–8 bytes), `ID#R` or `ID#R<len>` remote frame,
//! `ID##<flags>HEX` CAN FD (flags one hex digit, 0–64 bytes in the FD lengths). 3 hex digits are an
//! 11-bit id, 8 hex digits a 29-bit id. Data bytes may be separated by dots (`11.22.33`).

use super::{CanFrame, CanRecord};

/// Why a candump line did not parse. Every variant names the line (from 1).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CandumpError {
    /// Not `(sec.usec) iface frame`.
    #[error("line {line}: expected `(seconds.micros) interface ID#DATA`, got {text:?}")]
    Layout {
        /// Line number.
        line: u64,
        /// The line (cut to 64 characters).
        text: String,
    },
    /// Bad timestamp.
    #[error("line {line}: bad timestamp {text:?} (expected `(seconds.micros)`)")]
    Timestamp {
        /// Line number.
        line: u64,
        /// The timestamp field.
        text: String,
    },
    /// Bad identifier.
    #[error("line {line}: bad CAN id {text:?} (3 hex digits ≤ 7FF or 8 hex digits ≤ 1FFFFFFF)")]
    Id {
        /// Line number.
        line: u64,
        /// The id text.
        text: String,
    },
    /// Bad data.
    #[error("line {line}: bad frame data {text:?}: {why}")]
    Data {
        /// Line number.
        line: u64,
        /// The data text.
        text: String,
        /// What is wrong.
        why: &'static str,
    },
}

fn cut(s: &str, n: usize) -> String {
    s.chars().take(n).collect()
}

fn hex_bytes(s: &str) -> Option<Vec<u8>> {
    let digits: Vec<u8> = s.bytes().filter(|&b| b != b'.').collect();
    if !digits.len().is_multiple_of(2) {
        return None;
    }
    digits
        .chunks(2)
        .map(|p| {
            let h = (p[0] as char).to_digit(16)?;
            let l = (p[1] as char).to_digit(16)?;
            Some((h * 16 + l) as u8)
        })
        .collect()
}

/// Parses the frame part, e.g. `701#7F`, `12345678##1AABB`, `123#R`.
///
/// # Errors
/// [`CandumpError::Id`] or [`CandumpError::Data`] naming `line`.
pub fn parse_frame(text: &str, line: u64) -> Result<CanFrame, CandumpError> {
    let (id_text, rest) = text.split_once('#').ok_or_else(|| CandumpError::Layout { line, text: cut(text, 64) })?;
    let bad_id = || CandumpError::Id { line, text: cut(id_text, 16) };
    if !id_text.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(bad_id());
    }
    let id = u32::from_str_radix(id_text, 16).map_err(|_| bad_id())?;
    let extended = match id_text.len() {
        3 if id <= 0x7FF => false,
        8 if id <= 0x1FFF_FFFF => true,
        _ => return Err(bad_id()),
    };
    let data_err = |why| CandumpError::Data { line, text: cut(rest, 160), why };
    let mut f = CanFrame { id, extended, rtr: false, rtr_len: 0, fd: false, fd_flags: 0, data: Vec::new() };
    if let Some(fd) = rest.strip_prefix('#') {
        let mut chars = fd.chars();
        let flags = chars.next().and_then(|c| c.to_digit(16)).ok_or_else(|| data_err("missing FD flags digit"))?;
        let data = hex_bytes(chars.as_str()).ok_or_else(|| data_err("not hex byte pairs"))?;
        if !matches!(data.len(), 0..=8 | 12 | 16 | 20 | 24 | 32 | 48 | 64) {
            return Err(data_err("not a CAN FD length (0-8, 12, 16, 20, 24, 32, 48, 64)"));
        }
        f.fd = true;
        f.fd_flags = flags as u8;
        f.data = data;
    } else if let Some(r) = rest.strip_prefix(['R', 'r']) {
        f.rtr = true;
        if !r.is_empty() {
            let n = r.chars().next().and_then(|c| c.to_digit(16)).filter(|&n| n <= 8 && r.len() == 1);
            f.rtr_len = n.ok_or_else(|| data_err("RTR length must be one digit 0-8"))? as u8;
        }
    } else {
        let data = hex_bytes(rest).ok_or_else(|| data_err("not hex byte pairs"))?;
        if data.len() > 8 {
            return Err(data_err("more than 8 bytes in a classic CAN frame"));
        }
        f.data = data;
    }
    Ok(f)
}

/// Parses one log line. Blank lines and `#` comments give `Ok(None)`.
///
/// # Errors
/// See [`CandumpError`]; every error names `line`.
pub fn parse_line(text: &str, line: u64) -> Result<Option<CanRecord>, CandumpError> {
    let t = text.trim();
    if t.is_empty() || t.starts_with('#') {
        return Ok(None);
    }
    let layout = || CandumpError::Layout { line, text: cut(t, 64) };
    let mut parts = t.split_whitespace();
    let (Some(ts), Some(iface), Some(frame)) = (parts.next(), parts.next(), parts.next()) else {
        return Err(layout());
    };
    // Newer candump versions may append a direction flag (T/R); anything more is an error.
    match parts.next() {
        None | Some("T" | "R") if parts.next().is_none() => {}
        _ => return Err(layout()),
    }
    let bad_ts = || CandumpError::Timestamp { line, text: cut(ts, 32) };
    let inner = ts.strip_prefix('(').and_then(|s| s.strip_suffix(')')).ok_or_else(bad_ts)?;
    let (sec, frac) = inner.split_once('.').ok_or_else(bad_ts)?;
    if sec.is_empty()
        || frac.is_empty()
        || frac.len() > 9
        || !(sec.bytes().chain(frac.bytes()).all(|b| b.is_ascii_digit()))
    {
        return Err(bad_ts());
    }
    let sec: u64 = sec.parse().map_err(|_| bad_ts())?;
    let frac_num: u64 = frac.parse().map_err(|_| bad_ts())?;
    // Scale the fraction to microseconds whatever its number of digits.
    let us = if frac.len() >= 6 {
        frac_num / 10u64.pow(frac.len() as u32 - 6)
    } else {
        frac_num * 10u64.pow(6 - frac.len() as u32)
    };
    let time_us = sec.checked_mul(1_000_000).and_then(|s| s.checked_add(us)).ok_or_else(bad_ts)?;
    let frame = parse_frame(frame, line)?;
    Ok(Some(CanRecord { time_us, interface: iface.to_string(), frame }))
}

/// Parses a whole log: one result per non-blank, non-comment line.
pub fn parse_log(text: &str) -> impl Iterator<Item = Result<CanRecord, CandumpError>> + '_ {
    text.lines().zip(1u64..).filter_map(|(l, n)| parse_line(l, n).transpose())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grammar() {
        let r = parse_line("(1469439874.299654) can1 701#7F", 1).expect("ok").expect("record");
        assert_eq!(r.time_us, 1_469_439_874_299_654);
        assert_eq!(
            (r.interface.as_str(), r.frame.id, r.frame.extended, r.frame.data.as_slice()),
            ("can1", 0x701, false, &[0x7F][..])
        );
        let fd = parse_frame("1ABCDEF0##1112233", 2).expect("fd");
        assert!(fd.fd && fd.extended && fd.fd_flags == 1 && fd.data == [0x11, 0x22, 0x33]);
        let rtr = parse_frame("123#R4", 3).expect("rtr");
        assert!(rtr.rtr && rtr.rtr_len == 4 && rtr.data.is_empty());
        let dotted = parse_frame("123#11.22.33", 4).expect("dots");
        assert_eq!(dotted.data, [0x11, 0x22, 0x33]);
        assert_eq!(parse_frame("123#", 5).expect("empty").data, Vec::<u8>::new());
    }

    #[test]
    fn errors_name_the_line() {
        for (text, what) in [
            ("(1.0) can0 800#00", "bad CAN id"),
            ("(1.0) can0 123#0", "bad frame data"),
            ("(1.0) can0 123#001122334455667788", "more than 8"),
            ("(x) can0 123#00", "bad timestamp"),
            ("can0 123#00", "expected"),
            ("(1.0) can0 123##", "FD flags"),
            ("(1.0) can0 2000000000#00", "bad CAN id"),
        ] {
            let e = parse_line(text, 42).expect_err(text).to_string();
            assert!(e.starts_with("line 42:") && e.contains(what), "{text}: {e}");
        }
    }
}
