//! Arbitrary bytes into the VectorNav framer and parser.
#![no_main]
use kinefuse_protocols::vectornav::{VnDecoder, decode, parse_frame};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok((f, _)) = parse_frame(data) {
        let _ = decode(&f);
    }
    let cut = data.first().map_or(0, |&b| usize::from(b)).min(data.len());
    let mut d = VnDecoder::new(0);
    d.push(&data[..cut]);
    let _ = d.by_ref().count();
    d.push(&data[cut..]);
    d.finish();
    let _ = d.by_ref().count();
});
