//! Qualisys Track Manager (QTM) real-time protocol 1.25 over TCP: the streaming client [`QtmClient`] (a
//! [`FrameSource`]) and a loopback mock server ([`mock::MockQtmServer`]) for tests. The wire format is
//! [`kinefuse_protocols::qtm`], re-exported here.
//!
//! Disconnects: with `reconnect-attempts = 0` the run ends with an error naming `host:port`; otherwise the
//! client reconnects with exponential backoff (0.2 s doubling up to 5 s), negotiates again and goes on
//! streaming (the frames sent while disconnected are lost; frame numbers show the gap).
//! Framing errors (a size field smaller than the header or larger than [`MAX_PACKET_BYTES`]) end the
//! connection (the stream cannot be resynchronised) and are reported with the byte offset in the stream;
//! a data packet whose components are inconsistent is skipped and counted ([`QtmClient::malformed_packets`]).

use crate::Error;
use crate::source::{Frame, FrameSource, Next, marker};
use kinefuse_msgs::{Name, monotonic_ns};
use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

pub use kinefuse_protocols::qtm::*;

/// Why reading a packet failed.
#[derive(Debug)]
enum ReadFail {
    /// The server closed the connection or the socket failed (reconnect may help).
    Lost(String),
    /// The byte stream is not QTM framing (reconnect may help).
    Framing(String),
}

/// A buffered packet reader over a TCP stream.
#[derive(Debug)]
struct Connection {
    stream: TcpStream,
    buf: Vec<u8>,
    /// Bytes of the stream consumed as whole packets before `buf`.
    consumed: u64,
}

impl Connection {
    fn send(&mut self, bytes: &[u8]) -> Result<(), ReadFail> {
        self.stream.write_all(bytes).map_err(|e| ReadFail::Lost(format!("send failed: {e}")))
    }

    /// A whole packet, `None` when none arrived before `deadline` (the read timeout is ~100 ms).
    fn packet(&mut self, deadline: Instant) -> Result<Option<(u32, Vec<u8>)>, ReadFail> {
        let mut chunk = [0u8; 64 * 1024];
        loop {
            if self.buf.len() >= HEADER_BYTES {
                let size = u32::from_le_bytes([self.buf[0], self.buf[1], self.buf[2], self.buf[3]]);
                let kind = u32::from_le_bytes([self.buf[4], self.buf[5], self.buf[6], self.buf[7]]);
                if (size as usize) < HEADER_BYTES || size > MAX_PACKET_BYTES {
                    return Err(ReadFail::Framing(format!(
                        "byte {} of the stream: packet size field {size} (type {kind}) is outside 8..={MAX_PACKET_BYTES}: \
                         not a QTM RT little-endian stream, or corrupted",
                        self.consumed
                    )));
                }
                if self.buf.len() >= size as usize {
                    let p: Vec<u8> = self.buf.drain(..size as usize).collect();
                    self.consumed += u64::from(size);
                    return Ok(Some((kind, p)));
                }
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
            match self.stream.read(&mut chunk) {
                Ok(0) => {
                    let partial = if self.buf.is_empty() {
                        String::new()
                    } else {
                        format!(" in the middle of a packet ({} bytes of it received)", self.buf.len())
                    };
                    return Err(ReadFail::Lost(format!(
                        "connection closed by the server at byte {} of the stream{partial}",
                        self.consumed + self.buf.len() as u64
                    )));
                }
                Ok(n) => self.buf.extend_from_slice(&chunk[..n]),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) => {}
                Err(e) => return Err(ReadFail::Lost(format!("receive failed: {e}"))),
            }
        }
    }
}

/// Settings of a [`QtmClient`].
#[derive(Clone, Debug, PartialEq)]
pub struct QtmOptions {
    /// Longest wait for the connection and each command reply.
    pub timeout: Duration,
    /// Reconnection attempts after a lost connection (0 = error).
    pub reconnect_attempts: u32,
    /// Delay before the first reconnection (doubles, at most [`QtmOptions::backoff_max`]).
    pub backoff: Duration,
    /// Longest reconnection delay.
    pub backoff_max: Duration,
}

impl Default for QtmOptions {
    fn default() -> Self {
        Self {
            timeout: Duration::from_secs(5),
            reconnect_attempts: 0,
            backoff: Duration::from_millis(200),
            backoff_max: Duration::from_secs(5),
        }
    }
}

/// Poll interval of the streaming loop (a stop request is seen within this time).
const POLL: Duration = Duration::from_millis(100);

/// A QTM real-time client streaming 3D frames (a live [`FrameSource`]).
///
/// Frames: `frame_number` = QTM frame, `time_s` = QTM timestamp / 10⁶, `host_receive_ns` = `CLOCK_MONOTONIC`
/// when the packet was complete, positions in m (mm / 1000), NaN and `valid = 0` for occluded markers. Marker
/// names are the labels of `GetParameters 3D` (`M001`, … for unlabelled trajectories or names longer than
/// 32 bytes).
#[derive(Debug)]
pub struct QtmClient {
    host_port: String,
    addrs: Vec<SocketAddr>,
    opts: QtmOptions,
    conn: Option<Connection>,
    labels: Vec<String>,
    names: Vec<Name>,
    frames: u64,
    malformed: u64,
    reconnects: u32,
}

impl QtmClient {
    /// Connects to `host:port`, negotiates protocol 1.25, reads the 3D labels and starts streaming.
    pub fn connect(host: &str, port: u16, opts: QtmOptions) -> Result<Self, Error> {
        let host_port = if host.contains(':') { format!("[{host}]:{port}") } else { format!("{host}:{port}") };
        let addrs: Vec<SocketAddr> = (host, port)
            .to_socket_addrs()
            .map_err(|e| Error::Device { device: host_port.clone(), message: format!("cannot resolve: {e}") })?
            .collect();
        let mut c = Self {
            host_port,
            addrs,
            opts,
            conn: None,
            labels: Vec::new(),
            names: Vec::new(),
            frames: 0,
            malformed: 0,
            reconnects: 0,
        };
        c.open()?;
        Ok(c)
    }

    /// The marker labels sent by the server.
    #[must_use]
    pub fn labels(&self) -> &[String] {
        &self.labels
    }

    /// Data packets skipped because their content was inconsistent.
    #[must_use]
    pub fn malformed_packets(&self) -> u64 {
        self.malformed
    }

    /// Reconnections made so far.
    #[must_use]
    pub fn reconnects(&self) -> u32 {
        self.reconnects
    }

    fn device_error(&self, message: impl Into<String>) -> Error {
        Error::Device { device: format!("QTM {}", self.host_port), message: message.into() }
    }

    /// Connects and negotiates (greeting, version, labels, stream start).
    fn open(&mut self) -> Result<(), Error> {
        let t = self.opts.timeout;
        let mut last = String::from("no address");
        let mut stream = None;
        for a in &self.addrs {
            match TcpStream::connect_timeout(a, t) {
                Ok(s) => {
                    stream = Some(s);
                    break;
                }
                Err(e) => last = format!("cannot connect to {a}: {e}"),
            }
        }
        let stream = stream.ok_or_else(|| self.device_error(last))?;
        let _ = stream.set_nodelay(true);
        stream.set_read_timeout(Some(POLL)).map_err(|e| self.device_error(format!("socket setup: {e}")))?;
        let mut conn = Connection { stream, buf: Vec::new(), consumed: 0 };
        let fail = |s: &Self, e: ReadFail| match e {
            ReadFail::Lost(m) | ReadFail::Framing(m) => s.device_error(m),
        };
        let greeting = self.reply(&mut conn, "the greeting `QTM RT Interface connected`")?;
        if !greeting.contains("QTM RT Interface connected") {
            return Err(
                self.device_error(format!("expected the greeting `QTM RT Interface connected`, got `{greeting}`"))
            );
        }
        conn.send(&encode_string(packet::COMMAND, &format!("Version {PROTOCOL_VERSION}")))
            .map_err(|e| fail(self, e))?;
        let v = self.reply(&mut conn, "the reply to `Version 1.25`")?;
        if !v.starts_with("Version set to") {
            return Err(self.device_error(format!("expected `Version set to {PROTOCOL_VERSION}`, got `{v}`")));
        }
        conn.send(&encode_string(packet::COMMAND, "GetParameters 3D")).map_err(|e| fail(self, e))?;
        let xml = self.reply(&mut conn, "the XML reply to `GetParameters 3D`")?;
        let labels = parse_3d_labels(&xml);
        if !self.labels.is_empty() && labels != self.labels {
            tracing::warn!("{}: the marker labels changed on reconnection", self.host_port);
        }
        self.labels = labels;
        self.names =
            self.labels.iter().enumerate().map(|(k, l)| Name::new(l).unwrap_or_else(|| fallback_name(k))).collect();
        conn.send(&encode_string(packet::COMMAND, "StreamFrames AllFrames 3D")).map_err(|e| fail(self, e))?;
        self.conn = Some(conn);
        Ok(())
    }

    /// The next command/XML reply string (events are skipped; an error packet is an error).
    fn reply(&self, conn: &mut Connection, what: &str) -> Result<String, Error> {
        let deadline = Instant::now() + self.opts.timeout;
        loop {
            let p = conn.packet(deadline).map_err(|e| match e {
                ReadFail::Lost(m) | ReadFail::Framing(m) => self.device_error(format!("waiting for {what}: {m}")),
            })?;
            let Some((kind, p)) = p else {
                return Err(self.device_error(format!(
                    "timed out after {:.1} s waiting for {what}",
                    self.opts.timeout.as_secs_f64()
                )));
            };
            let text = || String::from_utf8_lossy(&p[HEADER_BYTES..]).trim_end_matches('\0').trim().to_string();
            match kind {
                packet::COMMAND | packet::XML => return Ok(text()),
                packet::ERROR => return Err(self.device_error(format!("server error instead of {what}: `{}`", text()))),
                _ => continue,
            }
        }
    }

    /// After a lost connection: reconnects with backoff, or the error.
    fn recover(&mut self, why: String) -> Result<(), Error> {
        self.conn = None;
        let mut delay = self.opts.backoff;
        let mut last = why.clone();
        for attempt in 1..=self.opts.reconnect_attempts {
            tracing::warn!(
                "{}: {last}; reconnecting in {:.1} s (attempt {attempt} of {})",
                self.host_port,
                delay.as_secs_f64(),
                self.opts.reconnect_attempts
            );
            std::thread::sleep(delay);
            match self.open() {
                Ok(()) => {
                    self.reconnects += 1;
                    return Ok(());
                }
                Err(e) => last = e.to_string(),
            }
            delay = (delay * 2).min(self.opts.backoff_max);
        }
        let tried = if self.opts.reconnect_attempts > 0 {
            format!(" (gave up after {} reconnection attempts: {last})", self.opts.reconnect_attempts)
        } else {
            String::new()
        };
        Err(self.device_error(format!("{why} after {} frames{tried}", self.frames)))
    }
}

fn fallback_name(k: usize) -> Name {
    Name::new(&format!("M{:03}", k + 1)).unwrap_or(Name::EMPTY)
}

impl FrameSource for QtmClient {
    fn describe(&self) -> String {
        format!("QTM {}", self.host_port)
    }

    fn is_replay(&self) -> bool {
        false
    }

    fn max_markers(&self) -> usize {
        self.names.len().max(1)
    }

    fn next_frame(&mut self, frame: &mut Frame) -> Result<Next, Error> {
        let deadline = Instant::now() + POLL;
        loop {
            let Some(conn) = self.conn.as_mut() else {
                self.recover("not connected".into())?;
                continue;
            };
            let (kind, p) = match conn.packet(deadline) {
                Ok(Some(p)) => p,
                Ok(None) => return Ok(Next::Pending),
                Err(ReadFail::Lost(m) | ReadFail::Framing(m)) => {
                    self.recover(m)?;
                    continue;
                }
            };
            match kind {
                packet::DATA => {}
                packet::NO_MORE_DATA => return Ok(Next::End),
                packet::ERROR => {
                    let text = String::from_utf8_lossy(&p[HEADER_BYTES..]).trim_end_matches('\0').to_string();
                    return Err(self.device_error(format!("server error: `{text}`")));
                }
                _ => continue, // command replies, events, XML
            }
            let d = match decode_data_packet(&p) {
                Ok(d) => d,
                Err(e) => {
                    if self.malformed == 0 {
                        tracing::warn!("{}: skipping a malformed data packet: {e}", self.host_port);
                    }
                    self.malformed += 1;
                    continue;
                }
            };
            if !d.has_3d {
                continue;
            }
            frame.frame_number = u64::from(d.frame);
            frame.time_s = d.timestamp_us as f64 * 1e-6;
            frame.host_receive_ns = Some(monotonic_ns());
            frame.markers.clear();
            for (k, m) in d.markers_mm.iter().enumerate() {
                let name = self.names.get(k).copied().unwrap_or_else(|| fallback_name(k));
                frame.markers.push(marker(name, m.map(|c| f64::from(c) * 1e-3)));
            }
            self.frames += 1;
            return Ok(Next::Frame);
        }
    }
}

pub mod mock {
    //! A loopback QTM RT server of our own for tests: speaks protocol 1.25 (greeting, `Version`,
    //! `GetParameters 3D`, `StreamFrames AllFrames 3D`) and streams the frames of a [`MarkerTrial`]
    //! (positions m → f32 mm, NaN kept), then `NoMoreData`. Connections are served one after the other;
    //! streaming resumes where the previous connection stopped.

    use std::io::{ErrorKind, Read, Write};
    use std::net::{SocketAddr, TcpListener, TcpStream};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    use std::thread::JoinHandle;
    use std::time::Duration;

    use kinefuse_io::MarkerTrial;

    use super::{HEADER_BYTES, encode_data_3d, encode_string, labels_xml, packet};

    /// What the mock does besides streaming.
    #[derive(Clone, Debug, Default)]
    pub struct Behaviour {
        /// Close the first connection abruptly after this many frames.
        pub disconnect_after: Option<usize>,
        /// After this many frames (on the first connection), send these raw bytes (e.g. a bad size field)
        /// and close the connection.
        pub inject_after: Option<(usize, Vec<u8>)>,
        /// Pause between frames.
        pub frame_interval: Duration,
        /// Do not send the greeting (a server that is not QTM).
        pub silent: bool,
    }

    /// A running mock server (stopped and joined on drop).
    #[derive(Debug)]
    pub struct MockQtmServer {
        addr: SocketAddr,
        stop: Arc<AtomicBool>,
        connections: Arc<AtomicUsize>,
        thread: Option<JoinHandle<()>>,
    }

    impl MockQtmServer {
        /// Listens on 127.0.0.1 with an ephemeral port and serves `trial`.
        pub fn start(trial: MarkerTrial, behaviour: Behaviour) -> std::io::Result<Self> {
            let listener = TcpListener::bind("127.0.0.1:0")?;
            listener.set_nonblocking(true)?;
            let addr = listener.local_addr()?;
            let stop = Arc::new(AtomicBool::new(false));
            let connections = Arc::new(AtomicUsize::new(0));
            let (s, c) = (stop.clone(), connections.clone());
            let thread = std::thread::spawn(move || serve(&listener, &trial, &behaviour, &s, &c));
            Ok(Self { addr, stop, connections, thread: Some(thread) })
        }

        /// The address to connect to.
        #[must_use]
        pub fn addr(&self) -> SocketAddr {
            self.addr
        }

        /// Connections accepted so far.
        #[must_use]
        pub fn connections(&self) -> usize {
            self.connections.load(Ordering::SeqCst)
        }
    }

    impl Drop for MockQtmServer {
        fn drop(&mut self) {
            self.stop.store(true, Ordering::SeqCst);
            if let Some(t) = self.thread.take() {
                let _ = t.join();
            }
        }
    }

    fn serve(listener: &TcpListener, trial: &MarkerTrial, b: &Behaviour, stop: &AtomicBool, count: &AtomicUsize) {
        let mut next = 0usize;
        while !stop.load(Ordering::SeqCst) {
            match listener.accept() {
                Ok((s, _)) => {
                    let first = count.fetch_add(1, Ordering::SeqCst) == 0;
                    let _ = session(s, trial, b, first, &mut next, stop);
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => std::thread::sleep(Duration::from_millis(5)),
                Err(_) => return,
            }
        }
    }

    /// Reads one command packet (its text).
    fn command(s: &mut TcpStream, stop: &AtomicBool) -> std::io::Result<Option<String>> {
        let mut head = [0u8; HEADER_BYTES];
        loop {
            match s.read_exact(&mut head) {
                Ok(()) => break,
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    if stop.load(Ordering::SeqCst) {
                        return Ok(None);
                    }
                }
                Err(e) => return Err(e),
            }
        }
        let size = u32::from_le_bytes([head[0], head[1], head[2], head[3]]) as usize;
        let mut body = vec![0u8; size.saturating_sub(HEADER_BYTES).min(1 << 16)];
        s.read_exact(&mut body)?;
        Ok(Some(String::from_utf8_lossy(&body).trim_end_matches('\0').to_string()))
    }

    fn session(
        mut s: TcpStream,
        trial: &MarkerTrial,
        b: &Behaviour,
        first: bool,
        next: &mut usize,
        stop: &AtomicBool,
    ) -> std::io::Result<()> {
        s.set_nonblocking(false)?;
        s.set_read_timeout(Some(Duration::from_millis(50)))?;
        if b.silent {
            while !stop.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(10));
            }
            return Ok(());
        }
        s.write_all(&encode_string(packet::COMMAND, "QTM RT Interface connected"))?;
        loop {
            let Some(cmd) = command(&mut s, stop)? else { return Ok(()) };
            if let Some(v) = cmd.strip_prefix("Version ") {
                s.write_all(&encode_string(packet::COMMAND, &format!("Version set to {v}")))?;
            } else if cmd.starts_with("GetParameters") {
                s.write_all(&encode_string(packet::XML, &labels_xml(&trial.marker_names)))?;
            } else if cmd.starts_with("StreamFrames") {
                break;
            } else {
                s.write_all(&encode_string(packet::ERROR, &format!("Parse error: {cmd}")))?;
            }
        }
        let mut sent = 0usize;
        while *next < trial.time_s.len() {
            if stop.load(Ordering::SeqCst) {
                return Ok(());
            }
            if first && b.disconnect_after == Some(sent) {
                return Ok(()); // dropping the stream closes it
            }
            if let Some((after, bytes)) = &b.inject_after
                && first
                && *after == sent
            {
                s.write_all(bytes)?;
                std::thread::sleep(Duration::from_millis(50));
                return Ok(());
            }
            let i = *next;
            let row = trial.positions_m.get(i).map_or(&[][..], Vec::as_slice);
            let mm: Vec<[f32; 3]> = (0..trial.marker_names.len())
                .map(|k| row.get(k).copied().unwrap_or([f64::NAN; 3]).map(|c| (c * 1e3) as f32))
                .collect();
            let frame = trial.frame.get(i).copied().unwrap_or(i as u64 + 1);
            let t_us = (trial.time_s[i] * 1e6).round() as i64;
            s.write_all(&encode_data_3d(t_us, u32::try_from(frame).unwrap_or(u32::MAX), &mm))?;
            *next += 1;
            sent += 1;
            if !b.frame_interval.is_zero() {
                std::thread::sleep(b.frame_interval);
            }
        }
        s.write_all(&super::encode_packet(packet::NO_MORE_DATA, &[]))?;
        // Wait for the client to close.
        let mut sink = [0u8; 256];
        while !stop.load(Ordering::SeqCst) {
            match s.read(&mut sink) {
                Ok(0) => return Ok(()),
                Ok(_) => {}
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// The QTM test vector of PROTOCOLS.md §4.
    const VECTOR: &str = "400000000300000015CD5B07000000002A00000001000000280000000100000002000000000000000000C84200004843000096430000C07F0000C07F0000C07F";

    fn hex(s: &str) -> Vec<u8> {
        (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap()).collect()
    }

    #[test]
    fn decodes_the_protocol_test_vector() {
        let b = hex(VECTOR);
        assert_eq!(b.len(), 64);
        let d = decode_data_packet(&b).unwrap();
        assert_eq!(d.timestamp_us, 123_456_789);
        assert_eq!(d.frame, 42);
        assert!(d.has_3d);
        assert_eq!((d.drop_rate, d.out_of_sync_rate), (0, 0));
        assert_eq!(d.markers_mm.len(), 2);
        assert_eq!(d.markers_mm[0], [100.0, 200.0, 300.0]);
        assert!(d.markers_mm[1].iter().all(|c| c.is_nan()));
        // Our encoder produces the same bytes.
        assert_eq!(encode_data_3d(123_456_789, 42, &[[100.0, 200.0, 300.0], [f32::NAN; 3]]), b);
    }

    #[test]
    fn malformed_data_packets_are_errors_with_offsets() {
        let b = hex(VECTOR);
        let e = decode_data_packet(&b[..63]).unwrap_err();
        assert_eq!(e.offset, 0);
        let mut c = b.clone();
        c[24] = 0xFF; // component size 255 runs past the end
        assert_eq!(decode_data_packet(&c).unwrap_err().offset, 24);
        let mut c = b.clone();
        c[32] = 9; // 9 markers do not fit in 40 bytes
        let e = decode_data_packet(&c).unwrap_err();
        assert_eq!(e.offset, 32, "{e}");
        assert!(e.to_string().starts_with("byte 32 of the packet: 9 markers need 124 bytes"), "{e}");
        let mut c = b.clone();
        c[24] = 7; // smaller than the component header
        assert!(decode_data_packet(&c).is_err());
        for cut in 0..b.len() {
            let mut t = b[..cut].to_vec();
            if t.len() >= 4 {
                t[..4].copy_from_slice(&(cut as u32).to_le_bytes());
            }
            assert!(decode_data_packet(&t).is_err());
        }
        for pos in 0..b.len() {
            for v in [0u8, 1, 0x7F, 0xFF] {
                let mut t = b.clone();
                t[pos] = v;
                let _ = decode_data_packet(&t);
            }
        }
    }

    #[test]
    fn labels_round_trip_through_xml() {
        let labels = vec!["RASI".to_string(), "a<b&c".to_string()];
        assert_eq!(parse_3d_labels(&labels_xml(&labels)), labels);
        assert!(parse_3d_labels("<QTM_Parameters_Ver_1.25/>").is_empty());
    }
}
