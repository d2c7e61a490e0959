//! Property tests: arbitrary bytes never panic any decoder, and valid frames survive arbitrary chunking
//! and garbage between them. (The CI smoke run has no nightly fuzzer; these cover each decoder.)

mod common;
use common::*;

use kinefuse_protocols::can::candump;
use kinefuse_protocols::can::dbc::DbcDecoder;
use kinefuse_protocols::can::xsens::{XSENS_MTI_DBC, XsensCanAssembler};
use kinefuse_protocols::text::{TextConfig, TextDecoder};
use kinefuse_protocols::vectornav::VnDecoder;
use kinefuse_protocols::xbus::{self, XbusDecoder};
use kinefuse_protocols::{natnet, qtm};
use proptest::prelude::*;

/// Splits `bytes` at the given cut points (taken modulo its length).
fn chunks(bytes: &[u8], cuts: &[usize]) -> Vec<Vec<u8>> {
    let mut at: Vec<usize> = cuts.iter().map(|c| c % (bytes.len() + 1)).collect();
    at.sort_unstable();
    let mut out = Vec::new();
    let mut prev = 0;
    for c in at.into_iter().chain([bytes.len()]) {
        out.push(bytes[prev..c].to_vec());
        prev = c;
    }
    out
}

/// Garbage that cannot contain a preamble (so it cannot hide a false frame).
fn garbage() -> impl Strategy<Value = Vec<u8>> {
    proptest::collection::vec(any::<u8>().prop_filter("no preamble", |b| *b != 0xFA), 0..40)
}

/// The NatNet versions whose layouts differ (2.x gates, 3.0 stamps, 4.1 section sizes).
const NATNET_VERSIONS: [(u8, u8); 7] = [(2, 5), (2, 9), (3, 0), (3, 1), (4, 0), (4, 1), (4, 2)];

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// Mocap packets (NatNet over UDP, QTM over TCP): arbitrary bytes never panic a decoder.
    #[test]
    fn mocap_decoders_never_panic(data in proptest::collection::vec(any::<u8>(), 0..2000)) {
        let _ = natnet::split_packet(&data);
        let _ = natnet::decode_server_info(&data);
        for (major, minor) in NATNET_VERSIONS {
            let v = natnet::Version::new(major, minor);
            let _ = natnet::decode_frame(&data, v);
            let _ = natnet::decode_model_defs(&data, v);
        }
        let _ = qtm::decode_data_packet(&data);
        let _ = qtm::parse_3d_labels(&String::from_utf8_lossy(&data));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn xbus_never_panics(data in proptest::collection::vec(any::<u8>(), 0..3000), cuts in proptest::collection::vec(any::<usize>(), 0..8)) {
        let mut d = XbusDecoder::new(0);
        for c in chunks(&data, &cuts) {
            d.push(&c);
            for f in d.by_ref() { let _ = f; }
        }
        d.finish();
        let _ = d.by_ref().count();
        let _ = xbus::parse_frame(&data);
        let _ = xbus::decode_mtdata2(&data);
        let st = d.stats();
        prop_assert!(st.bytes_skipped <= data.len() as u64);
    }

    #[test]
    fn xbus_frames_survive_chunking_and_garbage(
        n in 1usize..6, gaps in proptest::collection::vec(garbage(), 6), cuts in proptest::collection::vec(any::<usize>(), 0..12)
    ) {
        let x = hex(XBUS_VECTOR);
        let mut s = Vec::new();
        for g in gaps.iter().take(n) { s.extend_from_slice(g); s.extend_from_slice(&x); }
        let mut d = XbusDecoder::new(0);
        let mut got = 0;
        for c in chunks(&s, &cuts) { d.push(&c); got += d.by_ref().count(); }
        d.finish();
        got += d.by_ref().count();
        prop_assert_eq!(got, n);
        prop_assert_eq!(d.stats().bad_checksums + d.stats().truncated, 0);
    }

    #[test]
    fn vectornav_never_panics(data in proptest::collection::vec(any::<u8>(), 0..3000), cuts in proptest::collection::vec(any::<usize>(), 0..8)) {
        let mut d = VnDecoder::new(0);
        for c in chunks(&data, &cuts) { d.push(&c); let _ = d.by_ref().count(); }
        d.finish();
        let _ = d.by_ref().count();
        let _ = kinefuse_protocols::vectornav::parse_frame(&data);
    }

    #[test]
    fn vectornav_frames_survive_chunking_and_garbage(
        n in 1usize..6, gaps in proptest::collection::vec(garbage(), 6), cuts in proptest::collection::vec(any::<usize>(), 0..12)
    ) {
        let v = hex(VN_VECTOR);
        let mut s = Vec::new();
        for g in gaps.iter().take(n) { s.extend_from_slice(g); s.extend_from_slice(&v); }
        let mut d = VnDecoder::new(0);
        let mut got = 0;
        for c in chunks(&s, &cuts) { d.push(&c); got += d.by_ref().count(); }
        d.finish();
        got += d.by_ref().count();
        prop_assert_eq!(got, n);
    }

    #[test]
    fn text_never_panics(data in proptest::collection::vec(any::<u8>(), 0..3000), cuts in proptest::collection::vec(any::<usize>(), 0..8)) {
        let mut d = TextDecoder::new(TextConfig::default());
        for c in chunks(&data, &cuts) { d.push(&c); let _ = d.by_ref().count(); }
        d.finish();
        let _ = d.by_ref().count();
    }

    #[test]
    fn text_lines_survive_chunking(vals in proptest::collection::vec(proptest::array::uniform6(any::<i16>()), 1..20), cuts in proptest::collection::vec(any::<usize>(), 0..12)) {
        let text: String = vals.iter().map(|v| format!("a/g:\t{}\t{}\t{}\t{}\t{}\t{}\r\n", v[0], v[1], v[2], v[3], v[4], v[5])).collect();
        let mut d = TextDecoder::new(TextConfig::default());
        let mut got = Vec::new();
        for c in chunks(text.as_bytes(), &cuts) { d.push(&c); got.extend(d.by_ref()); }
        d.finish();
        got.extend(d.by_ref());
        prop_assert_eq!(got.len(), vals.len());
        let scale = 9.80665 / 16384.0;
        for (f, v) in got.iter().zip(&vals) {
            let a = f.specific_force_mps2.expect("accel");
            prop_assert!((a[0] - f64::from(v[0]) * scale).abs() < 1e-12);
        }
    }

    #[test]
    fn candump_and_dbc_never_panic(data in proptest::collection::vec(any::<u8>(), 0..2000)) {
        let text = String::from_utf8_lossy(&data);
        let mut asm = XsensCanAssembler::xsens_default().expect("DBC");
        for r in candump::parse_log(&text).flatten() { let _ = asm.push(&r); }
        let _ = asm.finish();
    }

    #[test]
    fn candump_lines_round_trip(id in 0u32..0x800, data in proptest::collection::vec(any::<u8>(), 0..=8), sec in 0u64..2_000_000_000, us in 0u64..1_000_000) {
        let hexdata: String = data.iter().map(|b| format!("{b:02X}")).collect();
        let line = format!("({sec}.{us:06}) can0 {id:03X}#{hexdata}");
        let r = candump::parse_line(&line, 1).expect("valid").expect("record");
        prop_assert_eq!(r.time_us, sec * 1_000_000 + us);
        prop_assert_eq!(r.frame.id, id);
        prop_assert_eq!(r.frame.data, data);
    }

    #[test]
    fn dbc_text_never_panics(data in "[ -~\n]{0,400}") {
        let _ = DbcDecoder::parse(&data);
        let mut spliced = XSENS_MTI_DBC.to_string();
        spliced.insert_str(spliced.len() / 2, &data);
        let _ = DbcDecoder::parse(&spliced);
    }

    #[test]
    fn dbc_decode_any_frame(id in 0u32..0x80, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
        let d = DbcDecoder::parse(XSENS_MTI_DBC).expect("DBC");
        let f = kinefuse_protocols::can::CanFrame { id, extended: false, rtr: false, rtr_len: 0, fd: false, fd_flags: 0, data };
        let _ = d.decode(&f);
    }
}
