//! Arbitrary text as a candump log, through the Xsens CAN assembler.
#![no_main]
use kinefuse_protocols::can::candump::parse_log;
use kinefuse_protocols::can::xsens::XsensCanAssembler;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let Ok(mut asm) = XsensCanAssembler::xsens_default() else { return };
    for r in parse_log(&text).flatten() {
        let _ = asm.push(&r);
    }
    let _ = asm.finish();
});
