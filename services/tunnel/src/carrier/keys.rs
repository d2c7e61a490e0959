//! The carrier's Zenoh key expressions. Every key lives under `kinefuse/carrier/v1`:
//!
//! * `…/offer/<peer>/<service hash>/<fingerprint>`: a liveliness token, present while `<peer>` offers the
//!   service with the descriptor whose fingerprint is `<fingerprint>`.
//! * `…/describe/<peer>/<service hash>/<fingerprint>`: queried for that descriptor; `<peer>` answers.
//! * `…/frames/<service hash>/<fingerprint>`: the service's frames, every peer publishing and subscribing.
//!
//! `<peer>` is the 16-byte peer id as 32 lowercase hex digits; service hashes are base64url and
//! fingerprints hex, so no part holds a character Zenoh reserves (`/ * $ ? #`).

use iceoryx2::service::service_hash::ServiceHash;
use iceoryx2_link_carrier::PeerId;

/// The root of every key of this carrier (the version names the key scheme and the descriptor encoding).
pub const ROOT: &str = "kinefuse/carrier/v1";

/// The liveliness key of `peer`'s offer of a service.
pub fn offer(peer: &PeerId, hash: &ServiceHash, fingerprint: &str) -> String {
    format!("{ROOT}/offer/{peer}/{}/{fingerprint}", hash.as_str())
}

/// The key expression matching every peer's offers.
pub fn any_offer() -> String {
    format!("{ROOT}/offer/*/*/*")
}

/// The key to query `peer` for a descriptor at.
pub fn describe(peer: &PeerId, hash: &ServiceHash, fingerprint: &str) -> String {
    format!("{ROOT}/describe/{peer}/{}/{fingerprint}", hash.as_str())
}

/// The key expression `peer` answers descriptor queries on.
pub fn any_describe(peer: &PeerId) -> String {
    format!("{ROOT}/describe/{peer}/*/*")
}

/// The key a service's frames cross on.
pub fn frames(hash: &ServiceHash, fingerprint: &str) -> String {
    format!("{ROOT}/frames/{}/{fingerprint}", hash.as_str())
}

/// Peer, service hash and fingerprint of a key `section` built (`offer` or `describe`); `None` for a key
/// of another shape.
pub fn parse(section: &str, key: &str) -> Option<(PeerId, ServiceHash, String)> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?.strip_prefix(section)?.strip_prefix('/')?;
    let parts: Vec<&str> = rest.split('/').collect();
    let [peer, hash, fingerprint] = parts[..] else { return None };
    let hash = ServiceHash::try_from(hash).ok()?;
    Some((parse_peer(peer)?, hash, fingerprint.to_string()))
}

/// A peer id from its 32 hex digits.
fn parse_peer(text: &str) -> Option<PeerId> {
    if text.len() != 2 * PeerId::LENGTH || !text.is_ascii() {
        return None;
    }
    let mut bytes = [0u8; PeerId::LENGTH];
    for (i, b) in bytes.iter_mut().enumerate() {
        *b = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(PeerId::new(bytes))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn offer_and_describe_keys_parse_back() {
        let peer = PeerId::new([0xa5; PeerId::LENGTH]);
        let hash = ServiceHash::try_from("Ab-_09xyz").unwrap();
        let key = offer(&peer, &hash, "00ff");
        assert_eq!(parse("offer", &key), Some((peer, hash, "00ff".to_string())));
        assert_eq!(parse("describe", &describe(&peer, &hash, "00ff")), Some((peer, hash, "00ff".to_string())));
        assert_eq!(parse("describe", &key), None, "an offer key is no describe key");
    }

    #[test]
    fn keys_of_another_shape_do_not_parse() {
        for key in ["kinefuse/carrier/v1/offer/a/b", "kinefuse/carrier/v1/offer/zz/h/f", "other/offer/x/y/z"] {
            assert_eq!(parse("offer", key), None, "{key}");
        }
        let long = format!("{ROOT}/offer/{}/h/f/extra", "0".repeat(32));
        assert_eq!(parse("offer", &long), None);
    }
}
