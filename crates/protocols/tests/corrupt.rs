//! Hand-made corrupt streams: each loses only its bad frames, and the statistics say why.

mod common;
use common::*;

use kinefuse_protocols::can::candump;
use kinefuse_protocols::can::xsens::XsensCanAssembler;
use kinefuse_protocols::text::{TextConfig, TextDecoder};
use kinefuse_protocols::vectornav::VnDecoder;
use kinefuse_protocols::xbus::{XbusDecoder, XbusError, parse_frame};

fn xbus_run(bytes: &[u8]) -> (usize, kinefuse_protocols::DecodeStats) {
    let mut d = XbusDecoder::new(0);
    d.push(bytes);
    d.finish();
    let n = d.by_ref().count();
    (n, d.stats())
}

#[test]
fn xbus_errors_name_offsets() {
    let x = hex(XBUS_VECTOR);
    assert_eq!(parse_frame(&x[..10]), Err(XbusError::Truncated { needed: 43, available: 10 }));
    let mut bad = x.clone();
    bad[42] ^= 1;
    assert_eq!(parse_frame(&bad), Err(XbusError::BadChecksum { offset: 42, sum: 1 }));
    assert!(parse_frame(&bad).expect_err("bad").to_string().contains("offset 42"));
    assert_eq!(parse_frame(&[0x00]), Err(XbusError::NoPreamble { found: 0 }));
    assert_eq!(parse_frame(&[0xFA, 0xFF, 0x36, 0xFF, 0x10, 0x00]), Err(XbusError::LengthTooLarge { len: 4096 }));
}

#[test]
fn xbus_garbage_between_frames() {
    let x = hex(XBUS_VECTOR);
    let mut s = b"\x00\x13garbage".to_vec();
    s.extend_from_slice(&x);
    s.extend_from_slice(&[0xFA, 0x00, 0xFA, 0xFA, 0x01]);
    s.extend_from_slice(&x);
    let (n, st) = xbus_run(&s);
    assert_eq!(n, 2);
    assert_eq!((st.bad_checksums, st.truncated, st.resyncs), (0, 0, 2));
    assert_eq!(st.bytes_skipped, 9 + 5);
}

#[test]
fn xbus_wrong_checksum_loses_one_frame() {
    let x = hex(XBUS_VECTOR);
    let mut bad = x.clone();
    bad[20] ^= 0x40;
    let s = [x.clone(), bad, x.clone()].concat();
    let (n, st) = xbus_run(&s);
    assert_eq!((n, st.bad_checksums, st.truncated), (2, 1, 0));
}

#[test]
fn xbus_truncated_frame_followed_by_good_one() {
    let x = hex(XBUS_VECTOR);
    let s = [x.clone(), x[..17].to_vec(), x.clone()].concat();
    let (n, st) = xbus_run(&s);
    assert_eq!((n, st.bad_checksums, st.truncated), (2, 0, 1));
}

#[test]
fn xbus_wrong_length_bytes() {
    let x = hex(XBUS_VECTOR);
    // Length byte too small (checksum fixed up so that only the length is wrong would be a valid
    // shorter frame; here the checksum is left as is).
    let mut short = x.clone();
    short[3] = 0x20;
    let (n, st) = xbus_run(&[x.clone(), short, x.clone()].concat());
    assert_eq!(n, 2);
    assert_eq!(st.bad_checksums + st.truncated, 1, "{st:?}");
    // Length byte too large: the claimed frame runs into the next one.
    let mut long = x.clone();
    long[3] = 0x40;
    let (n, st) = xbus_run(&[x.clone(), long, x.clone()].concat());
    assert_eq!(n, 2);
    assert_eq!(st.bad_checksums + st.truncated, 1, "{st:?}");
}

#[test]
fn xbus_length_claiming_more_than_available() {
    let x = hex(XBUS_VECTOR);
    let mut huge = x[..4].to_vec();
    huge[3] = 0xFE; // 254 bytes claimed, 39 follow before the end of the capture
    let s = [x.clone(), huge, x.clone()].concat();
    let (n, st) = xbus_run(&s);
    assert_eq!((n, st.truncated), (2, 1));
    // Extended length beyond the Xbus maximum is garbage right away.
    let s = [vec![0xFA, 0xFF, 0x36, 0xFF, 0xFF, 0xFF], x.clone()].concat();
    let (n, st) = xbus_run(&s);
    assert_eq!((n, st.truncated, st.bad_checksums), (1, 0, 0));
}

#[test]
fn xbus_counter_gaps_and_other_messages() {
    let x = hex(XBUS_VECTOR);
    let mut next = x.clone();
    // PacketCounter 18050 -> 18053 (two missing); fix the checksum.
    next[8] = next[8].wrapping_add(3);
    next[42] = next[42].wrapping_sub(3);
    let s = [x, hex("FAFF3100D0"), next].concat();
    let (n, st) = xbus_run(&s);
    assert_eq!((n, st.other_messages, st.counter_gaps), (2, 1, 2));
}

#[test]
fn vectornav_corruptions() {
    let v = hex(VN_VECTOR);
    let mut bad = v.clone();
    bad[30] ^= 0x01;
    let mut unknown_group = v.clone();
    unknown_group[1] = 0x80;
    let s =
        [b"$VNYMR,1,2,3*5F\r\n".to_vec(), v.clone(), bad, v[..20].to_vec(), unknown_group, v.clone(), v[..9].to_vec()]
            .concat();
    let mut d = VnDecoder::new(3);
    d.push(&s);
    d.finish();
    let frames: Vec<_> = d.by_ref().collect();
    assert_eq!(frames.len(), 2);
    assert!(frames.iter().all(|f| f.sensor == 3));
    let st = d.stats();
    // bad CRC; the 20-byte stub is cut by the unknown-group frame's preamble: its CRC fails and no
    // valid frame starts inside it (the next FA has an unsupported group) -> counted as a bad CRC too;
    // the 9-byte tail is truncated at the end.
    assert_eq!((st.bad_checksums, st.truncated), (2, 1), "{st:?}");
}

#[test]
fn text_partial_and_garbage_lines() {
    let mut d = TextDecoder::new(TextConfig::default());
    d.push(b"Initializing I2C devices...\r\na/g:\t1\t2\t3\t4\t5\t6\r\na/g:\t1\t2");
    d.push(b"\r\n\xff\xfe\r\n\r\na/g:\t1\t2\t3\t4\t5\tz\r\na/g:\t7\t8\t9\t1\t2\t3");
    d.finish();
    let n = d.by_ref().count();
    assert_eq!((n, d.stats().malformed), (2, 4));
    assert!(d.last_error().expect("an error").to_string().starts_with("line 6:"));
}

#[test]
fn can_gaps_unknown_ids_and_short_frames() {
    let text = std::fs::read_to_string(fixture("xsens-can.log")).expect("fixture");
    let mut asm = XsensCanAssembler::xsens_default().expect("DBC");
    let mut samples = Vec::new();
    let mut bad_lines = Vec::new();
    for r in candump::parse_log(&text) {
        match r {
            Ok(rec) => samples.extend(asm.push(&rec)),
            Err(e) => bad_lines.push(e.to_string()),
        }
    }
    samples.extend(asm.finish());
    assert_eq!(samples.len(), 3);
    assert_eq!(bad_lines.len(), 1);
    assert!(bad_lines[0].starts_with("line 14:"), "{}", bad_lines[0]);
    let st = asm.stats();
    assert_eq!((st.counter_gaps, st.other_messages, st.malformed), (1, 1, 1));
    assert!(asm.last_error().expect("short frame error").contains("byte 2"));
    assert_eq!(samples[2].frame.counter, Some(4));
    assert_eq!(samples[2].frame.specific_force_mps2, None, "short accel frame dropped");
    assert!(samples[1].frame.status.is_none());
}
