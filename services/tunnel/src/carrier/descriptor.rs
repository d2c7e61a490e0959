//! A service descriptor on the wire: JSON bytes, named by a fingerprint (FNV-1a, 128 bits, as 32 hex
//! digits) that goes into the keys, so that two hosts whose services share a name but not the types never
//! exchange frames, and a descriptor that arrives is checked against the key it was asked for.

use iceoryx2_link_backend::service_description::ServiceDescriptor;

/// A descriptor as sent to the peers.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Encoded {
    /// The JSON encoding.
    pub bytes: Vec<u8>,
    /// The fingerprint of `bytes`.
    pub fingerprint: String,
}

/// Encodes `d`.
pub fn encode(d: &ServiceDescriptor) -> Result<Encoded, serde_json::Error> {
    let bytes = serde_json::to_vec(d)?;
    Ok(Encoded { fingerprint: fingerprint(&bytes), bytes })
}

/// The descriptor in `bytes` if they have `expected` for fingerprint and decode.
pub fn decode(bytes: &[u8], expected: &str) -> Option<ServiceDescriptor> {
    (fingerprint(bytes) == expected).then(|| serde_json::from_slice(bytes).ok()).flatten()
}

/// FNV-1a over `bytes`, 128 bits, as lowercase hex.
pub fn fingerprint(bytes: &[u8]) -> String {
    const OFFSET: u128 = 0x6c62_272e_07bb_0142_62b8_2175_6295_c58d;
    const PRIME: u128 = 0x0000_0000_0100_0000_0000_0000_0000_013b;
    let h = bytes.iter().fold(OFFSET, |h, &b| (h ^ u128::from(b)).wrapping_mul(PRIME));
    format!("{h:032x}")
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::carrier::testing::event_descriptor;

    #[test]
    fn the_fingerprint_is_fnv1a_128() {
        // Published test vectors of FNV-1a 128.
        assert_eq!(fingerprint(b""), "6c62272e07bb014262b821756295c58d");
        assert_eq!(fingerprint(b"a"), "d228cb696f1a8caf78912b704e4a8964");
    }

    #[test]
    fn a_descriptor_round_trips_only_under_its_fingerprint() {
        let d = event_descriptor("kinefuse/test/descriptor");
        let e = encode(&d).unwrap();
        assert_eq!(e.fingerprint.len(), 32);
        assert_eq!(decode(&e.bytes, &e.fingerprint), Some(d));
        assert_eq!(decode(&e.bytes, &fingerprint(b"other")), None);
        assert_eq!(decode(b"{", &fingerprint(b"{")), None, "fingerprint right, not a descriptor");
    }
}
