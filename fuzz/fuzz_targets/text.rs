//! Arbitrary bytes into the text-line decoder (default and a CSV configuration).
#![no_main]
use kinefuse_protocols::text::{TextConfig, TextDecoder, TimeUnit};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let csv = TextConfig {
        separator: Some(",".into()),
        prefix: None,
        time_column: Some(0),
        time_unit: TimeUnit::Micros,
        accel_columns: Some([1, 2, 3]),
        gyro_columns: Some([4, 5, 6]),
        ..TextConfig::default()
    };
    for cfg in [TextConfig::default(), csv] {
        let mut d = TextDecoder::new(cfg);
        d.push(data);
        d.finish();
        let _ = d.by_ref().count();
    }
});
