//! Arbitrary DBC text (first part) and frame data (rest) through the DBC signal decoder.
#![no_main]
use kinefuse_protocols::can::CanFrame;
use kinefuse_protocols::can::dbc::DbcDecoder;
use kinefuse_protocols::can::xsens::XSENS_MTI_DBC;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let split = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    let (text, rest) = data.split_at(split);
    let text = String::from_utf8_lossy(text);
    let payload = rest.get(1..).unwrap_or(&[]);
    let frame_data: Vec<u8> = payload.iter().skip(2).take(64).copied().collect();
    let id = payload.first().map_or(0, |&b| u32::from(b)) | (payload.get(1).map_or(0, |&b| u32::from(b)) << 8);
    for d in [DbcDecoder::parse(&text), DbcDecoder::parse(XSENS_MTI_DBC)].into_iter().flatten() {
        for (id, extended) in [(id & 0x7FF, false), (id, true)] {
            let f = CanFrame { id, extended, rtr: false, rtr_len: 0, fd: true, fd_flags: 0, data: frame_data.clone() };
            let _ = d.decode(&f);
        }
    }
});
