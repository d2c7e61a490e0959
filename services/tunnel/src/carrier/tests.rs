//! The carrier between two Zenoh sessions of this process over TCP on 127.0.0.1.

#![allow(clippy::unwrap_used)]

use iceoryx2::prelude::*;
use iceoryx2_link_backend::{Reactive, WakeHandle, WakeService};
use iceoryx2_link_carrier::{Announcement, Carrier, Channel, Frame, Offer};

use super::testing::{event_descriptor, eventually, pair};
use super::{FrameChannel, TunnelCarrier};

fn listed(c: &TunnelCarrier) -> Vec<Offer> {
    let mut v = Vec::new();
    c.offers(&mut |o| v.push(o)).unwrap();
    v
}

fn send(c: &mut FrameChannel, payload: &[u8]) {
    c.send(Frame { header: &[], payload }).unwrap();
}

fn receive(c: &mut FrameChannel) -> Option<Vec<u8>> {
    c.receive(<[u8]>::to_vec).unwrap()
}

/// Sends from `from` until a frame arrives at `to` (the declarations propagated), then empties `to`.
fn first_frame(from: &mut FrameChannel, to: &mut FrameChannel) {
    eventually("the first frame", || {
        send(from, b"hello");
        std::thread::sleep(std::time::Duration::from_millis(20));
        receive(to)
    });
    // A greeting still in flight lands within this wait.
    std::thread::sleep(std::time::Duration::from_millis(100));
    while receive(to).is_some() {}
}

/// Channels on both sides, each having heard the other.
fn joined(a: &mut TunnelCarrier, b: &mut TunnelCarrier, name: &str) -> (FrameChannel, FrameChannel) {
    let d = event_descriptor(name);
    let (mut ca, mut cb) = (a.open_channel(&d).unwrap(), b.open_channel(&d).unwrap());
    first_frame(&mut ca, &mut cb);
    first_frame(&mut cb, &mut ca);
    (ca, cb)
}

#[test]
fn offers_are_discovered_and_withdrawn() {
    let (mut a, b) = pair(16);
    let d = event_descriptor("kinefuse/test/carrier/offers");
    let before = b.generation();
    assert!(listed(&a).is_empty() && listed(&b).is_empty());
    a.announce(Announcement::Offered { descriptor: d.clone() }).unwrap();
    let offer = eventually("the offer", || listed(&b).pop());
    assert_eq!(offer, Offer { peer: a.id(), descriptor: d.clone() });
    assert!(!b.generation().unchanged_since(before), "the generation moved");
    assert!(listed(&a).is_empty(), "a carrier does not list its own offers");
    a.announce(Announcement::Withdrawn { hash: d.hash }).unwrap();
    eventually("the withdrawal", || listed(&b).is_empty().then_some(()));
}

#[test]
fn frames_cross_both_ways_in_order() {
    let (mut a, mut b) = pair(256);
    let (mut ca, mut cb) = joined(&mut a, &mut b, "kinefuse/test/carrier/frames");
    for i in 0u32..200 {
        send(&mut ca, &i.to_le_bytes());
    }
    let mut got = Vec::new();
    eventually("200 frames", || {
        while let Some(f) = receive(&mut cb) {
            got.push(u32::from_le_bytes(f.try_into().unwrap()));
        }
        (got.len() >= 200).then_some(())
    });
    assert_eq!(got, (0..200).collect::<Vec<_>>());
    send(&mut cb, b"back");
    assert_eq!(eventually("the reply", || receive(&mut ca)), b"back");
    assert_eq!(receive(&mut ca), None, "nothing else arrived: a side never hears itself");
    assert_eq!(a.drops().total() + b.drops().total(), 0);
}

#[test]
fn a_full_receive_buffer_counts_its_drops() {
    let (mut a, mut b) = pair(4);
    let (mut ca, mut cb) = joined(&mut a, &mut b, "kinefuse/test/carrier/overflow");
    for i in 0u8..10 {
        send(&mut ca, &[i]);
    }
    let drops = b.drops();
    eventually("10 frames queued or dropped", || (drops.total() == 6).then_some(()));
    let got: Vec<Vec<u8>> = std::iter::from_fn(|| receive(&mut cb)).collect();
    assert_eq!(got, vec![vec![0], vec![1], vec![2], vec![3]], "the oldest are kept");
    assert_eq!(drops.since_last_report(), 6);
}

/// `Some` when `l` was notified since the last call.
fn woken(l: &iceoryx2::port::listener::Listener<WakeService>) -> Option<()> {
    (l.try_wait(|_| {}).unwrap() > 0).then_some(())
}

#[test]
fn arrivals_and_offers_wake_the_tunnel() {
    let node = NodeBuilder::new().create::<WakeService>().unwrap();
    let event = node.service_builder(&"kinefuse/test/carrier/wake".try_into().unwrap()).event().create().unwrap();
    let listener = event.listener_builder().create().unwrap();
    let (mut a, mut b) = pair(16);
    b.attach(WakeHandle::new(event.notifier_builder().create().unwrap()));
    let (mut ca, _cb) = joined(&mut a, &mut b, "kinefuse/test/carrier/wake-frames");
    woken(&listener);
    send(&mut ca, b"wake up");
    eventually("a wake for the frame", || woken(&listener));
    woken(&listener);
    let d = event_descriptor("kinefuse/test/carrier/wake-offer");
    a.announce(Announcement::Offered { descriptor: d }).unwrap();
    eventually("a wake for the offer", || woken(&listener));
}
