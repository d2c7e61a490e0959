//! Lossless start-up is a guarantee with the READY handshake: a consumer whose subscriber exists (so the
//! producer's subscriber count is satisfied) but who drains it only later loses the first samples of a
//! lossless producer that starts without a grace period; with the handshake it loses none.
#![allow(clippy::unwrap_used)]

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Barrier};
use std::time::Duration;

use kinefuse_msgs::{ImuSample, Name, SCHEMA_VERSION, StreamEvent, stream_event, topic};
use kinefuse_pipeline::bus::Bus;
use kinefuse_pipeline::config::Mode;
use kinefuse_pipeline::ready::{Announcer, Ready, now_ns, wait_ready};

const SAMPLES: u64 = 200;
const BUFFER: usize = 4;

fn sample(k: u64) -> ImuSample {
    ImuSample {
        schema_version: SCHEMA_VERSION,
        status: 0,
        sequence: k,
        epoch: k,
        time_s: k as f64 * 0.01,
        device_time_ns: 0,
        host_receive_ns: 0,
        sensor: Name::new("imu").unwrap(),
        gyro_radps: [0.0; 3],
        specific_force_mps2: [0.0; 3],
    }
}

/// A consumer that subscribes at once, waits `late` before its first drain, then counts samples until
/// END_OF_STREAM (announcing READY after each pass when `announce`).
fn consumer(prefix: String, late: Duration, announce: bool, got: Arc<AtomicUsize>, up: Arc<Barrier>) {
    let bus = Bus::open("handshake-consumer", &prefix, Mode::Lossless, BUFFER).unwrap();
    let imu = bus.subscriber::<ImuSample>(topic::IMU).unwrap();
    let events = bus.subscriber::<StreamEvent>(topic::EVENTS).unwrap();
    let events_out = bus.publisher::<StreamEvent>(topic::EVENTS).unwrap();
    let mut ann = Announcer::new(&[topic::IMU]);
    up.wait();
    std::thread::sleep(late);
    loop {
        let pass_ns = now_ns();
        while let Some(s) = imu.receive().unwrap() {
            drop(s);
            got.fetch_add(1, Ordering::SeqCst);
            ann.started(topic::IMU);
        }
        let mut ended = false;
        while let Some(e) = events.receive().unwrap() {
            ended |= e.kind == stream_event::END_OF_STREAM;
        }
        if ended {
            while imu.receive().unwrap().is_some() {
                got.fetch_add(1, Ordering::SeqCst);
            }
            return;
        }
        if announce {
            ann.announce(&bus, &events_out, pass_ns);
        }
        let _ = bus.wait(Duration::from_millis(5));
    }
}

/// Publishes SAMPLES losslessly once the consumer's subscriber exists (and, with `handshake`, once it
/// announced itself); returns what the consumer received.
fn run(tag: &str, handshake: bool) -> usize {
    let prefix = format!("kinefuse/test-handshake-{tag}-{}", std::process::id());
    let got = Arc::new(AtomicUsize::new(0));
    let up = Arc::new(Barrier::new(2));
    let (p, g, u) = (prefix.clone(), Arc::clone(&got), Arc::clone(&up));
    let t = std::thread::spawn(move || consumer(p, Duration::from_millis(300), handshake, g, u));
    up.wait();
    let bus = Bus::open("handshake-producer", &prefix, Mode::Lossless, BUFFER).unwrap();
    let imu = bus.publisher::<ImuSample>(topic::IMU).unwrap();
    let events = bus.subscriber::<StreamEvent>(topic::EVENTS).unwrap();
    let events_out = bus.publisher::<StreamEvent>(topic::EVENTS).unwrap();
    let created = now_ns();
    while bus.subscriber_count::<ImuSample>(topic::IMU) < 1 {
        std::thread::sleep(Duration::from_millis(1));
    }
    if handshake {
        let r = wait_ready(&bus, &events, topic::IMU, 1, created, Duration::from_secs(10), &mut || false);
        assert_eq!(r, Ready::All);
    }
    for k in 0..SAMPLES {
        imu.send_copy(sample(k)).unwrap();
        bus.notify();
    }
    let end = StreamEvent {
        schema_version: SCHEMA_VERSION,
        kind: stream_event::END_OF_STREAM,
        stream: Name::new(topic::IMU).unwrap(),
        last_sequence: SAMPLES - 1,
        count: SAMPLES,
    };
    events_out.send_copy(end).unwrap();
    bus.notify();
    t.join().unwrap();
    got.load(Ordering::SeqCst)
}

#[test]
fn without_the_handshake_a_late_drain_loses_samples_with_it_none() {
    let without = run("off", false);
    let with = run("on", true);
    println!("received without the handshake: {without} of {SAMPLES}; with: {with}");
    assert!(without < SAMPLES as usize, "the race did not show: {without} of {SAMPLES}");
    assert_eq!(with, SAMPLES as usize);
}
