//! Arbitrary bytes into the mocap packet decoders: NatNet (every version's layout: frames, model
//! definitions, server info) and QTM (data packets, the 3D label XML).
#![no_main]
use kinefuse_protocols::{natnet, qtm};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = natnet::split_packet(data);
    let _ = natnet::decode_server_info(data);
    for (major, minor) in [(2, 5), (2, 9), (3, 0), (3, 1), (4, 0), (4, 1)] {
        let v = natnet::Version::new(major, minor);
        let _ = natnet::decode_frame(data, v);
        let _ = natnet::decode_model_defs(data, v);
    }
    let _ = qtm::decode_data_packet(data);
    let _ = qtm::parse_3d_labels(&String::from_utf8_lossy(data));
});
