//! Arbitrary bytes (split at the first byte's value) into the Xbus framer, parser and MTData2 decoder.
#![no_main]
use kinefuse_protocols::xbus::{XbusDecoder, decode_mtdata2, parse_frame};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = parse_frame(data);
    let _ = decode_mtdata2(data);
    let cut = data.first().map_or(0, |&b| usize::from(b)).min(data.len());
    let mut d = XbusDecoder::new(0);
    d.push(&data[..cut]);
    let _ = d.by_ref().count();
    d.push(&data[cut..]);
    d.finish();
    let _ = d.by_ref().count();
    assert!(d.stats().bytes_skipped <= data.len() as u64);
});
