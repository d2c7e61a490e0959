//! Test helpers: descriptors and pairs of connected carriers.

use iceoryx2::prelude::ServiceName;
use iceoryx2::service::Service;
use iceoryx2::service::messaging_pattern::MessagingPattern;
use iceoryx2::service::service_hash::ServiceHash;
use iceoryx2_link_backend::service_description::{ServiceDescriptor, ServiceTypes};
use kinefuse_pipeline::hosts::HostSection;

use super::TunnelCarrier;

/// The descriptor of an event service `name`.
pub fn event_descriptor(name: &str) -> ServiceDescriptor {
    let name = ServiceName::new(name).expect("a valid service name");
    let hash = ServiceHash::new::<<iceoryx2::service::ipc::Service as Service>::ServiceNameHasher>(
        &name,
        MessagingPattern::Event,
    );
    ServiceDescriptor { name, hash, types: ServiceTypes::Event }
}

/// A TCP port on 127.0.0.1 that was free a moment ago.
fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind an ephemeral port");
    l.local_addr().expect("its address").port()
}

/// Two carriers on two sessions of this process, joined over TCP on 127.0.0.1 (one listens, the other
/// connects), each channel buffering `receive_buffer` frames.
pub fn pair(receive_buffer: usize) -> (TunnelCarrier, TunnelCarrier) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let listen = HostSection { listen: vec![endpoint.clone()], ..Default::default() };
    let connect = HostSection { connect: vec![endpoint], ..Default::default() };
    let a = crate::session::open("a", &listen).expect("session a");
    let b = crate::session::open("b", &connect).expect("session b");
    let a = TunnelCarrier::open(a, receive_buffer).expect("carrier a");
    let b = TunnelCarrier::open(b, receive_buffer).expect("carrier b");
    (a, b)
}

/// Polls `f` every 10 ms until it gives `Some`, for at most 10 s.
pub fn eventually<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let until = std::time::Instant::now() + std::time::Duration::from_secs(10);
    loop {
        if let Some(t) = f() {
            return t;
        }
        assert!(std::time::Instant::now() < until, "timed out waiting for {what}");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}
