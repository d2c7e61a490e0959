//! `kinefuse echo <topic>`: one text line per sample of a topic.
//!
//! The subscriber lives on its own thread and hands formatted lines to the caller's thread through an
//! unbounded queue, so a slow `out` (a terminal, a pipe into `less`) never leaves samples in the iceoryx2
//! buffer: in lossless mode a full subscriber buffer would hold back the publishers and with them every
//! other subscriber. Echo subscribes to the topic, and to `events` to see the topic's END_OF_STREAM; on a
//! producer's topic (imu, mocap, joints) it also announces READY on `events` until the first sample (the
//! start-up handshake, [`kinefuse_pipeline::ready`]), so a producer that waits for it does not wait out its
//! READY timeout (the only time it notifies).

use std::fmt::Write as _;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use anyhow::{Context, bail};
use kinefuse_msgs::{
    ImuSample, JointSample, Marker, MarkerFrameHeader, StateEstimate, StreamEvent, stream_event, topic,
};
use kinefuse_pipeline::bus::Bus;
use kinefuse_pipeline::config::Mode;
use kinefuse_pipeline::ready::{Announcer, now_ns};

use crate::TOPICS;

/// Subscriber buffer of [`echo`]: the pipeline config's default `buffer`. Echo must ask for no more than
/// the pipeline's services were created with (and, if it creates a service first, it fixes its size for
/// everyone), so pass the pipeline's `buffer` to [`echo_with_buffer`] when it is not the default.
pub const DEFAULT_BUFFER: usize = 1024;

/// Longest wait of either thread, so `stop()` and the end of the other side are seen promptly.
const POLL: Duration = Duration::from_millis(100);

/// Why an echo ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EchoEnd {
    /// `max` lines were printed.
    Max,
    /// The topic's producer sent END_OF_STREAM (everything before it was printed).
    EndOfStream,
    /// `stop()` returned true.
    Stop,
    /// SIGINT / SIGTERM.
    Signal,
}

/// What an echo printed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EchoStats {
    /// Lines printed (one per sample).
    pub lines: usize,
    /// Why it ended.
    pub ended_by: EchoEnd,
}

/// Prints one line per sample of `<prefix>/<topic>` to `out` until `max` lines, the topic's
/// END_OF_STREAM, `stop()` or SIGINT. Uses [`DEFAULT_BUFFER`]; see [`echo_with_buffer`].
///
/// Line formats (SI units, 6 decimals, `NaN` = missing):
/// * `imu`: `time_s=… seq=… <sensor> gyro_radps=[x, y, z] specific_force_mps2=[x, y, z] status=0x…`
/// * `mocap`: `time_s=… seq=… frame=… markers=<n> valid=<n> <label>=[x, y, z] …` (m)
/// * `joints`: `time_s=… seq=… <name>=<value> …`
/// * `estimate`: `time_s=… seq=… status=0x… rows=… nis=… q_rad=[…] qd_radps=[…] tau_nm=[…]`
/// * `events`: `event kind=END_OF_STREAM stream=… last_sequence=… count=…`
pub fn echo(
    cfg_prefix: &str,
    mode: Mode,
    topic: &str,
    max: Option<usize>,
    out: &mut dyn Write,
    stop: &dyn Fn() -> bool,
) -> anyhow::Result<EchoStats> {
    echo_with_buffer(cfg_prefix, mode, DEFAULT_BUFFER, topic, max, out, stop)
}

/// [`echo`] with the pipeline's subscriber buffer size (`buffer` of the pipeline config).
pub fn echo_with_buffer(
    cfg_prefix: &str,
    mode: Mode,
    buffer: usize,
    topic: &str,
    max: Option<usize>,
    out: &mut dyn Write,
    stop: &dyn Fn() -> bool,
) -> anyhow::Result<EchoStats> {
    let Some(&topic) = TOPICS.iter().find(|t| **t == topic) else {
        bail!("unknown topic '{topic}' (known: {})", TOPICS.join(", "));
    };
    if max == Some(0) {
        return Ok(EchoStats { lines: 0, ended_by: EchoEnd::Max });
    }
    let halt = AtomicBool::new(false);
    let (tx, rx) = mpsc::channel::<String>();
    std::thread::scope(|s| {
        let receiver = std::thread::Builder::new()
            .name("kinefuse-echo".into())
            .spawn_scoped(s, || receive(cfg_prefix, mode, buffer, topic, &halt, tx))
            .context("cannot start the echo thread")?;
        let printed = print(&rx, out, max, stop);
        halt.store(true, Ordering::Relaxed);
        drop(rx);
        let received = receiver.join().map_err(|_| anyhow::anyhow!("the echo thread panicked"))?;
        let (lines, printer_end) = printed?;
        let receiver_end = received?;
        Ok(EchoStats { lines, ended_by: printer_end.unwrap_or(receiver_end) })
    })
}

/// The caller's side: writes lines as they come; `Some(end)` when it stopped by itself.
fn print(
    rx: &mpsc::Receiver<String>,
    out: &mut dyn Write,
    max: Option<usize>,
    stop: &dyn Fn() -> bool,
) -> anyhow::Result<(usize, Option<EchoEnd>)> {
    let mut lines = 0;
    loop {
        if stop() {
            out.flush()?;
            return Ok((lines, Some(EchoEnd::Stop)));
        }
        let first = match rx.recv_timeout(POLL) {
            Ok(l) => l,
            Err(mpsc::RecvTimeoutError::Timeout) => continue,
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                out.flush()?;
                return Ok((lines, None));
            }
        };
        // Everything queued, then one flush.
        for line in std::iter::once(first).chain(rx.try_iter()) {
            writeln!(out, "{line}").context("writing the echo output")?;
            lines += 1;
            if max.is_some_and(|m| lines >= m) {
                out.flush()?;
                return Ok((lines, Some(EchoEnd::Max)));
            }
        }
        out.flush().context("writing the echo output")?;
    }
}

/// The subscriber's side (its own thread: iceoryx2 ports are `!Send`).
fn receive(
    prefix: &str,
    mode: Mode,
    buffer: usize,
    topic: &'static str,
    halt: &AtomicBool,
    tx: mpsc::Sender<String>,
) -> anyhow::Result<EchoEnd> {
    let bus = Bus::open("kinefuse-echo", prefix, mode, buffer)?;
    let port = match topic {
        topic::IMU => Port::Imu(bus.subscriber(topic)?),
        topic::MOCAP => Port::Mocap(bus.slice_subscriber(topic)?),
        topic::JOINTS => Port::Joints(bus.subscriber(topic)?),
        topic::ESTIMATE => Port::Estimate(bus.subscriber(topic)?),
        _ => Port::Events(bus.subscriber(topic)?),
    };
    let events = if topic == topic::EVENTS { None } else { Some(bus.subscriber::<StreamEvent>(topic::EVENTS)?) };
    let mut ready = Ready::open(&bus, topic)?;
    let mut sent = 0u64;
    loop {
        let pass_ns = now_ns();
        // A closed queue means the printer is done.
        if !port.drain(&tx, &mut sent)? {
            return Ok(EchoEnd::Max);
        }
        ready.after_pass(&bus, sent > 0, pass_ns);
        let mut ended = false;
        if let Some(ev) = &events {
            while let Some(s) = ev.receive().map_err(|e| anyhow::anyhow!("receiving on events: {e:?}"))? {
                let e = s.payload();
                ended |= e.kind == stream_event::END_OF_STREAM && e.stream.as_str() == topic;
            }
        }
        if ended {
            // The producer's samples precede its END_OF_STREAM.
            port.drain(&tx, &mut sent)?;
            return Ok(EchoEnd::EndOfStream);
        }
        if halt.load(Ordering::Relaxed) {
            return Ok(EchoEnd::Stop);
        }
        if !crate::wait(&bus, POLL)? {
            return Ok(EchoEnd::Signal);
        }
    }
}

enum Port {
    Imu(iceoryx2::port::subscriber::Subscriber<kinefuse_pipeline::bus::Ipc, ImuSample, ()>),
    Mocap(iceoryx2::port::subscriber::Subscriber<kinefuse_pipeline::bus::Ipc, [Marker], MarkerFrameHeader>),
    Joints(iceoryx2::port::subscriber::Subscriber<kinefuse_pipeline::bus::Ipc, JointSample, ()>),
    Estimate(iceoryx2::port::subscriber::Subscriber<kinefuse_pipeline::bus::Ipc, StateEstimate, ()>),
    Events(iceoryx2::port::subscriber::Subscriber<kinefuse_pipeline::bus::Ipc, StreamEvent, ()>),
}

impl Port {
    /// Sends a line per pending sample (counted in `sent`); `false` when the queue is closed.
    fn drain(&self, tx: &mpsc::Sender<String>, sent: &mut u64) -> anyhow::Result<bool> {
        let err = |e: &dyn std::fmt::Debug| anyhow::anyhow!("receiving: {e:?}");
        loop {
            let line = match self {
                Port::Imu(s) => s.receive().map_err(|e| err(&e))?.map(|x| imu_line(x.payload())),
                Port::Mocap(s) => s.receive().map_err(|e| err(&e))?.map(|x| mocap_line(x.user_header(), x.payload())),
                Port::Joints(s) => s.receive().map_err(|e| err(&e))?.map(|x| joints_line(x.payload())),
                Port::Estimate(s) => s.receive().map_err(|e| err(&e))?.map(|x| estimate_line(x.payload())),
                Port::Events(s) => s.receive().map_err(|e| err(&e))?.map(|x| event_line(x.payload())),
            };
            let Some(line) = line else { return Ok(true) };
            if tx.send(line).is_err() {
                return Ok(false);
            }
            *sent += 1;
        }
    }
}

/// Echo's READY announcements on a producer's topic (none on `estimate` and `events`).
struct Ready {
    topic: &'static str,
    announcer: Announcer,
    events: Option<iceoryx2::port::publisher::Publisher<kinefuse_pipeline::bus::Ipc, StreamEvent, ()>>,
}

impl Ready {
    fn open(bus: &Bus, topic: &'static str) -> anyhow::Result<Self> {
        let announces = matches!(topic, topic::IMU | topic::MOCAP | topic::JOINTS);
        let events = if announces { Some(bus.publisher::<StreamEvent>(topic::EVENTS)?) } else { None };
        let streams: &[&str] = if announces { &[topic] } else { &[] };
        Ok(Self { topic, announcer: Announcer::new(streams), events })
    }

    /// After a receive pass that began at `pass_ns`: READY until the first sample.
    fn after_pass(&mut self, bus: &Bus, received: bool, pass_ns: i64) {
        let Some(events) = &self.events else { return };
        if received {
            self.announcer.started(self.topic);
        }
        if !self.announcer.done() {
            self.announcer.announce(bus, events, pass_ns);
        }
    }
}

fn vec(out: &mut String, v: &[f64]) {
    out.push('[');
    for (i, x) in v.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        let _ = write!(out, "{x:.6}");
    }
    out.push(']');
}

/// The `imu` line.
pub(crate) fn imu_line(m: &ImuSample) -> String {
    let mut s = format!("time_s={:.6} seq={} {} gyro_radps=", m.time_s, m.sequence, m.sensor);
    vec(&mut s, &m.gyro_radps);
    s.push_str(" specific_force_mps2=");
    vec(&mut s, &m.specific_force_mps2);
    let _ = write!(s, " status={:#x}", m.status);
    s
}

/// The `mocap` line.
pub(crate) fn mocap_line(h: &MarkerFrameHeader, markers: &[Marker]) -> String {
    let valid = markers.iter().filter(|m| m.valid != 0).count();
    let mut s = format!(
        "time_s={:.6} seq={} frame={} markers={} valid={valid}",
        h.time_s,
        h.sequence,
        h.frame_number,
        markers.len()
    );
    for m in markers {
        let _ = write!(s, " {}=", m.name);
        vec(&mut s, &m.position_m);
    }
    s
}

/// The `joints` line.
pub(crate) fn joints_line(m: &JointSample) -> String {
    let mut s = format!("time_s={:.6} seq={}", m.time_s, m.sequence);
    let n = (m.n as usize).min(kinefuse_msgs::MAX_JOINTS);
    for (name, v) in m.names[..n].iter().zip(&m.values[..n]) {
        let _ = write!(s, " {name}={v:.6}");
    }
    s
}

/// The `estimate` line.
pub(crate) fn estimate_line(e: &StateEstimate) -> String {
    let n = (e.n_joints as usize).min(kinefuse_msgs::MAX_JOINTS);
    let mut s = format!(
        "time_s={:.6} seq={} status={:#x} rows={} nis={:.6} q_rad=",
        e.time_s, e.sequence, e.status, e.rows, e.nis
    );
    vec(&mut s, &e.q_rad[..n]);
    s.push_str(" qd_radps=");
    vec(&mut s, &e.qd_radps[..n]);
    s.push_str(" tau_nm=");
    vec(&mut s, &e.tau_nm[..n]);
    s
}

/// The `events` line.
pub(crate) fn event_line(e: &StreamEvent) -> String {
    let kind = match e.kind {
        stream_event::END_OF_STREAM => "END_OF_STREAM".to_string(),
        k => k.to_string(),
    };
    format!("event kind={kind} stream={} last_sequence={} count={}", e.stream, e.last_sequence, e.count)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use kinefuse_msgs::{Name, SCHEMA_VERSION};

    use super::*;

    #[test]
    fn lines() {
        let m = ImuSample {
            schema_version: SCHEMA_VERSION,
            status: 8,
            sequence: 4,
            epoch: 4,
            time_s: 0.125,
            device_time_ns: 0,
            host_receive_ns: 0,
            sensor: Name::new("imu_lower").unwrap(),
            gyro_radps: [0.5, f64::NAN, -1.0],
            specific_force_mps2: [0.0, 9.81, 0.0],
        };
        assert_eq!(
            imu_line(&m),
            "time_s=0.125000 seq=4 imu_lower gyro_radps=[0.500000, NaN, -1.000000] \
             specific_force_mps2=[0.000000, 9.810000, 0.000000] status=0x8"
        );
        let mut e = StateEstimate::empty(2);
        e.time_s = 1.0;
        e.q_rad[..2].copy_from_slice(&[0.1, 0.2]);
        assert!(
            estimate_line(&e).starts_with("time_s=1.000000 seq=0 status=0x0 rows=0 nis=NaN q_rad=[0.100000, 0.200000]")
        );
        let ev =
            StreamEvent { schema_version: 1, kind: 1, stream: Name::new("imu").unwrap(), last_sequence: 9, count: 10 };
        assert_eq!(event_line(&ev), "event kind=END_OF_STREAM stream=imu last_sequence=9 count=10");
    }

    #[test]
    fn unknown_topic_and_zero_max() {
        let mut out = Vec::new();
        let e = echo("p", Mode::Lossless, "nope", None, &mut out, &|| true).unwrap_err();
        assert!(e.to_string().contains("unknown topic 'nope'"));
        let s = echo("p", Mode::Lossless, "imu", Some(0), &mut out, &|| true).unwrap();
        assert_eq!(s, EchoStats { lines: 0, ended_by: EchoEnd::Max });
    }
}
