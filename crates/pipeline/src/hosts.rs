//! A pipeline split across hosts: `[hosts.<name>]` sections say which services run where and how the
//! hosts' tunnels meet over Zenoh; `[tunnel]` tunes the tunnel. `kinefuse run --host <name>` starts that
//! host's services plus the tunnel (`kinefuse service tunnel`); without `--host` the whole pipeline runs on
//! one machine and the `[hosts]` sections are ignored.
//!
//! ```toml
//! mode = "live"                 # lossless cannot span hosts (refused)
//! [hosts.rig]
//! services = ["imu-acquisition", "mocap-ingest"]
//! listen = ["tcp/10.0.0.2:7447"]
//! [hosts.desk]
//! services = ["estimator", "recorder"]
//! connect = ["tcp/10.0.0.2:7447"]
//! ```

use std::collections::BTreeMap;

use serde::Deserialize;

use crate::config::{Mode, PipelineConfig, ServiceKind};

/// `[hosts.<name>]`: one machine of a pipeline split across hosts.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct HostSection {
    /// The services this host runs (`imu-acquisition`, `mocap-ingest`, `estimator`, `recorder`); the
    /// tunnel is implied.
    #[serde(default)]
    pub services: Vec<ServiceKind>,
    /// Zenoh endpoints this host's tunnel listens on, e.g. `tcp/10.0.0.2:7447`.
    #[serde(default)]
    pub listen: Vec<String>,
    /// Zenoh endpoints of other hosts' tunnels this one connects to.
    #[serde(default)]
    pub connect: Vec<String>,
}

/// `[tunnel]`: the Zenoh tunnel between the hosts (`kinefuse service tunnel`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct TunnelSection {
    /// Longest time between two discovery and propagation rounds, ms (the tunnel also wakes on local
    /// publications and on data from the peer).
    #[serde(default = "default_poll_ms")]
    pub poll_ms: u64,
    /// Time between two discoveries of services and peers, ms (a discovery lists every local service, a
    /// few ms: done at every poll it would delay the samples).
    #[serde(default = "default_discovery_ms")]
    pub discovery_ms: u64,
    /// Largest clock offset between two hosts, s, measured by the tunnels' clock probe: a larger offset
    /// stops the tunnel (no stream of that host is fused) with an error naming the hosts.
    #[serde(default = "default_max_clock_offset")]
    pub max_clock_offset_s: f64,
    /// Time between two clock probes, s.
    #[serde(default = "default_probe_interval")]
    pub probe_interval_s: f64,
    /// Frames each bridged topic buffers on arrival from the peers until the tunnel's thread publishes
    /// them; an overflow is dropped and counted (`KINEFUSE_TUNNEL_RECEIVE_BUFFER` overrides it).
    #[serde(default = "default_receive_buffer")]
    pub receive_buffer: usize,
}

impl Default for TunnelSection {
    fn default() -> Self {
        Self {
            poll_ms: default_poll_ms(),
            discovery_ms: default_discovery_ms(),
            max_clock_offset_s: default_max_clock_offset(),
            probe_interval_s: default_probe_interval(),
            receive_buffer: default_receive_buffer(),
        }
    }
}

fn default_poll_ms() -> u64 {
    10
}
fn default_discovery_ms() -> u64 {
    200
}
fn default_max_clock_offset() -> f64 {
    0.001
}
fn default_probe_interval() -> f64 {
    0.2
}
/// 1.7 s of the KUKA's IMU samples replayed at 4× (2400 frames/s).
fn default_receive_buffer() -> usize {
    4096
}

/// The services a config has sections for, in start order (consumers first).
#[must_use]
pub fn configured_services(c: &PipelineConfig) -> Vec<ServiceKind> {
    let present = [
        (ServiceKind::Recorder, c.recorder.is_some()),
        (ServiceKind::Estimator, c.estimator.is_some()),
        (ServiceKind::MocapIngest, c.mocap.is_some()),
        (ServiceKind::ImuAcquisition, c.imu.is_some()),
    ];
    present.into_iter().filter(|(_, p)| *p).map(|(k, _)| k).collect()
}

/// Checks the `[hosts]` and `[tunnel]` sections; the message names the section at fault.
pub(crate) fn validate(c: &PipelineConfig) -> Result<(), String> {
    validate_tunnel(&c.tunnel)?;
    if c.hosts.is_empty() {
        return Ok(());
    }
    if c.mode == Mode::Lossless {
        return Err("mode = \"lossless\" cannot span hosts: back-pressure and the start-up handshake end at the \
                    Zenoh tunnel, so nothing guarantees delivery across it. Use mode = \"live\" (replays paced \
                    with timing = \"realtime\" or { speed = … }); losses across the link are then counted"
            .into());
    }
    let mut owner: BTreeMap<ServiceKind, &str> = BTreeMap::new();
    for (name, h) in &c.hosts {
        validate_host(name, h)?;
        for k in &h.services {
            if let Some(other) = owner.insert(*k, name) {
                return Err(format!("[hosts.{name}]: {} already runs on host '{other}'", k.key()));
            }
        }
    }
    let configured = configured_services(c);
    for k in &configured {
        if !owner.contains_key(k) {
            return Err(format!(
                "[hosts]: the configured service {} runs on no host (add it to a host's services)",
                k.key()
            ));
        }
    }
    for (k, name) in &owner {
        if !configured.contains(k) {
            return Err(format!("[hosts.{name}]: {} has no section in this config", k.key()));
        }
    }
    Ok(())
}

fn validate_host(name: &str, h: &HostSection) -> Result<(), String> {
    if name.is_empty() || !name.chars().all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_') {
        return Err(format!("[hosts.{name}]: host names are letters, digits, '-' and '_'"));
    }
    if h.services.contains(&ServiceKind::Tunnel) {
        return Err(format!("[hosts.{name}]: the tunnel runs on every host by itself: leave it out of services"));
    }
    if h.listen.is_empty() && h.connect.is_empty() {
        return Err(format!(
            "[hosts.{name}]: give the tunnel a `listen` or a `connect` endpoint (e.g. tcp/10.0.0.2:7447)"
        ));
    }
    for e in h.listen.iter().chain(&h.connect) {
        let ok = e.split_once('/').is_some_and(|(proto, addr)| !proto.is_empty() && !addr.is_empty());
        if !ok {
            return Err(format!("[hosts.{name}]: endpoint '{e}' is not <protocol>/<address>, e.g. tcp/10.0.0.2:7447"));
        }
    }
    Ok(())
}

fn validate_tunnel(t: &TunnelSection) -> Result<(), String> {
    for (key, v) in [("poll-ms", t.poll_ms), ("discovery-ms", t.discovery_ms)] {
        if !(1..=10_000).contains(&v) {
            return Err(format!("[tunnel]: {key} = {v} must be in 1..=10000"));
        }
    }
    if !(1..=1_000_000).contains(&t.receive_buffer) {
        return Err(format!("[tunnel]: receive-buffer = {} must be in 1..=1000000 frames", t.receive_buffer));
    }
    let seconds = |v: f64| v.is_finite() && v > 0.0 && v < 1e6;
    if !seconds(t.max_clock_offset_s) || !seconds(t.probe_interval_s) {
        return Err("[tunnel]: max-clock-offset-s and probe-interval-s must be positive seconds".into());
    }
    Ok(())
}

impl PipelineConfig {
    /// The `[hosts.<name>]` section, or an error listing the hosts there are.
    pub fn host(&self, name: &str) -> Result<&HostSection, crate::PipelineError> {
        self.hosts.get(name).ok_or_else(|| {
            let known: Vec<&str> = self.hosts.keys().map(String::as_str).collect();
            let message = if known.is_empty() {
                format!("--host {name}: this pipeline has no [hosts.<name>] sections")
            } else {
                format!("--host {name}: no [hosts.{name}] section (hosts: {})", known.join(", "))
            };
            crate::PipelineError::Config { path: self.source.clone(), message }
        })
    }

    /// The services to start: on `host` those it lists (plus the tunnel, last in this list but started
    /// first by the launcher), on one machine (`None`) every configured one.
    pub fn services_on(&self, host: Option<&str>) -> Result<Vec<ServiceKind>, crate::PipelineError> {
        let all = configured_services(self);
        let Some(name) = host else { return Ok(all) };
        let h = self.host(name)?;
        let mut here: Vec<ServiceKind> = all.into_iter().filter(|k| h.services.contains(k)).collect();
        here.push(ServiceKind::Tunnel);
        Ok(here)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use std::path::Path;

    use super::*;

    const SPLIT: &str = r#"
prefix = "kinefuse/t"
mode = "live"
[imu]
source = "replay"
file = "imu.csv"
[estimator]
config = "e.toml"
[recorder]
[hosts.rig]
services = ["imu-acquisition"]
listen = ["tcp/10.0.0.2:7447"]
[hosts.desk]
services = ["estimator", "recorder"]
connect = ["tcp/10.0.0.2:7447"]
"#;

    fn parse(text: &str) -> Result<PipelineConfig, String> {
        PipelineConfig::parse(text, Path::new("p.toml")).map_err(|e| e.to_string())
    }

    #[test]
    fn each_host_runs_its_services_and_the_tunnel() {
        let c = parse(SPLIT).unwrap();
        assert_eq!(c.services_on(Some("rig")).unwrap(), vec![ServiceKind::ImuAcquisition, ServiceKind::Tunnel]);
        assert_eq!(
            c.services_on(Some("desk")).unwrap(),
            vec![ServiceKind::Recorder, ServiceKind::Estimator, ServiceKind::Tunnel]
        );
        assert_eq!(c.services_on(None).unwrap().len(), 3);
        assert_eq!(c.tunnel, TunnelSection::default());
        let e = c.services_on(Some("lab")).unwrap_err().to_string();
        assert!(e.contains("no [hosts.lab] section (hosts: desk, rig)"), "{e}");
    }

    #[test]
    fn mistakes_name_the_section() {
        let cases = [
            (SPLIT.replace("mode = \"live\"", "mode = \"lossless\""), "cannot span hosts"),
            (SPLIT.replace("[\"estimator\", \"recorder\"]", "[\"recorder\"]"), "estimator runs on no host"),
            (SPLIT.replace("[\"imu-acquisition\"]", "[\"imu-acquisition\", \"recorder\"]"), "already runs on host"),
            (SPLIT.replace("[\"imu-acquisition\"]", "[\"imu-acquisition\", \"mocap-ingest\"]"), "no section"),
            (SPLIT.replace("[\"imu-acquisition\"]", "[\"imu-acquisition\", \"tunnel\"]"), "leave it out"),
            (SPLIT.replace("listen = [\"tcp/10.0.0.2:7447\"]", ""), "[hosts.rig]: give the tunnel"),
            (SPLIT.replace("connect = [\"tcp/10.0.0.2:7447\"]", "connect = [\"10.0.0.2\"]"), "not <protocol>/"),
            (SPLIT.replace("[hosts.rig]", "[hosts.\"r ig\"]"), "host names"),
            (format!("{SPLIT}[tunnel]\npoll-ms = 0\n"), "poll-ms"),
            (format!("{SPLIT}[tunnel]\nmax-clock-offset-s = -1\n"), "max-clock-offset-s"),
            (format!("{SPLIT}[tunnel]\nreceive-buffer = 0\n"), "receive-buffer = 0 must be in 1..=1000000"),
            (SPLIT.replace("listen =", "lisen ="), "unknown field"),
        ];
        for (text, want) in cases {
            let e = parse(&text).unwrap_err();
            assert!(e.contains(want), "want '{want}' in: {e}");
        }
    }
}
