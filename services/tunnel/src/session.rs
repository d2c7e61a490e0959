//! The tunnel's Zenoh session from a `[hosts.<name>]` section: a peer that listens and connects on the
//! configured endpoints only (no multicast scouting, so a lab network sees no discovery traffic and a
//! test's namespaces stay apart), and that keeps retrying a peer that is not up yet or went away. Only
//! `tcp/` endpoints: the tunnel is built with Zenoh's TCP transport alone.

use kinefuse_pipeline::hosts::HostSection;
use zenoh::Wait as _;

/// The only transport this build of Zenoh has.
const TRANSPORT: &str = "tcp/";

/// The session's config. Errors name the host section and the endpoint or the key Zenoh refused.
pub fn config(host: &str, h: &HostSection) -> Result<zenoh::Config, String> {
    if let Some(e) = h.listen.iter().chain(&h.connect).find(|e| !e.starts_with(TRANSPORT)) {
        return Err(format!(
            "[hosts.{host}]: endpoint {e:?}: the tunnel supports {TRANSPORT}<address>:<port> endpoints only \
             (it is built with Zenoh's TCP transport alone)"
        ));
    }
    let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    let settings = [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", json(&h.listen)),
        ("connect/endpoints", json(&h.connect)),
        // A peer that is not up yet is retried in the background (a zero timeout would try once only):
        // every 0.1 s, backing off to 1 s.
        ("connect/timeout_ms", "-1".into()),
        ("connect/exit_on_failure", "false".into()),
        ("connect/retry", "{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }".into()),
        ("scouting/multicast/enabled", "false".into()),
    ];
    let mut c = zenoh::Config::default();
    for (key, value) in settings {
        c.insert_json5(key, &value).map_err(|e| format!("[hosts.{host}]: zenoh {key} = {value}: {e}"))?;
    }
    Ok(c)
}

/// Opens the session (a listen endpoint that cannot be bound is an error here).
pub fn open(host: &str, h: &HostSection) -> Result<zenoh::Session, String> {
    let c = config(host, h)?;
    zenoh::open(c).wait().map_err(|e| {
        format!("[hosts.{host}]: cannot open the Zenoh session (listen {:?}, connect {:?}): {e}", h.listen, h.connect)
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn an_endpoint_that_cannot_be_bound_is_named() {
        // 203.0.113.1 (TEST-NET-3) is no address of this machine.
        let h = HostSection { listen: vec!["tcp/203.0.113.1:7447".into()], ..Default::default() };
        assert!(config("rig", &h).is_ok());
        let e = open("rig", &h).err().unwrap();
        assert!(e.starts_with("[hosts.rig]: cannot open the Zenoh session (listen [\"tcp/203.0.113.1:7447\"]"), "{e}");
    }

    #[test]
    fn only_tcp_endpoints_are_taken() {
        for (listen, connect) in [("udp/127.0.0.1:7447", "tcp/127.0.0.1:7448"), ("tcp/127.0.0.1:7447", "quic/h:1")] {
            let h = HostSection { listen: vec![listen.into()], connect: vec![connect.into()], ..Default::default() };
            let e = config("desk", &h).err().unwrap();
            assert!(
                e.starts_with("[hosts.desk]: endpoint \"") && e.contains("tcp/<address>:<port> endpoints only"),
                "{e}"
            );
        }
    }
}
