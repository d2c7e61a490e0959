//! OptiTrack NatNet over UDP: the streaming client [`NatnetClient`] (a [`FrameSource`]) and a loopback
//! server of our own ([`mock::MockNatnetServer`]). The wire format (packet decoding and encoding, the
//! NatNet versions and their layouts) is [`kinefuse_protocols::natnet`], re-exported here.

use crate::Error;
use crate::source::{Frame, FrameSource, Next, marker};
use kinefuse_msgs::{Name, monotonic_ns};
use std::collections::{HashMap, VecDeque};
use std::net::{IpAddr, Ipv4Addr, SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

pub use kinefuse_protocols::natnet::*;

/// Settings of a [`NatnetClient`].
#[derive(Clone, Debug, PartialEq)]
pub struct NatnetOptions {
    /// Command port of the server.
    pub command_port: u16,
    /// Local port the frames arrive on; 0 = the command socket (unicast) or [`DEFAULT_DATA_PORT`] (multicast).
    pub data_port: u16,
    /// Local address the sockets bind to (and the multicast interface).
    pub local_address: IpAddr,
    /// Multicast group to join; `None` = unicast.
    pub multicast: Option<Ipv4Addr>,
    /// Stream version instead of the server-info one.
    pub version: Option<Version>,
    /// Longest wait for the server-info and model-definition replies.
    pub timeout: Duration,
    /// End the stream after this long without a frame (`None` = never).
    pub idle_timeout: Option<Duration>,
}

impl Default for NatnetOptions {
    fn default() -> Self {
        Self {
            command_port: DEFAULT_COMMAND_PORT,
            data_port: 0,
            local_address: IpAddr::V4(Ipv4Addr::UNSPECIFIED),
            multicast: None,
            version: None,
            timeout: Duration::from_secs(5),
            idle_timeout: None,
        }
    }
}

/// Poll interval of the streaming loop (a stop request is seen within this time).
const POLL: Duration = Duration::from_millis(100);
/// Keep-alive interval of a unicast client.
const KEEP_ALIVE: Duration = Duration::from_secs(1);
/// Largest datagram.
const MAX_DATAGRAM: usize = 65_536;

/// A NatNet client streaming marker frames (a live [`FrameSource`]).
///
/// Session: a connect request from the command socket → the server-info reply (its NatNet version selects
/// the frame layout, unless [`NatnetOptions::version`] overrides it); unicast with a separate data port: a
/// keep-alive from the data socket tells the server where to send frames (repeated every second); a
/// model-definition request → marker-set descriptions (marker names). Frames that arrive during the
/// hand-shake on the command socket are kept and delivered first.
///
/// Frames: the markers of every named marker set except Motive's aggregate `all`, in stream order
/// (without marker sets: the labeled markers, named `L<model>_<marker>`). Names: the description's marker
/// name (prefixed `<set>:` when there are several sets and it fits in 32 bytes), else `<set>_<k>`
/// (1-based). `frame_number` = NatNet frame, `time_s` = NatNet timestamp (s), positions in m; a marker with
/// a non-finite coordinate or exactly at the origin (how marker-set data carries a marker without a
/// position) is NaN with `valid = 0`. Datagrams that do not decode are skipped and counted
/// ([`NatnetClient::malformed_packets`]).
#[derive(Debug)]
pub struct NatnetClient {
    server: SocketAddr,
    cmd: UdpSocket,
    data: Option<UdpSocket>,
    opts: NatnetOptions,
    info: ServerInfo,
    version: Version,
    descriptions: HashMap<String, Vec<String>>,
    described_markers: usize,
    layout: Vec<(String, usize)>,
    names: Vec<Name>,
    pending: VecDeque<(Vec<u8>, i64)>,
    buf: Vec<u8>,
    frames: u64,
    malformed: u64,
    last_keep_alive: Instant,
    last_frame: Instant,
}

impl NatnetClient {
    /// Connects to the NatNet server `host` (command port in `opts`), reads its version and marker names.
    pub fn connect(host: &str, opts: NatnetOptions) -> Result<Self, Error> {
        let hp = if host.contains(':') {
            format!("[{host}]:{}", opts.command_port)
        } else {
            format!("{host}:{}", opts.command_port)
        };
        let dev = |m: String| Error::Device { device: format!("NatNet {hp}"), message: m };
        let server = (host, opts.command_port)
            .to_socket_addrs()
            .map_err(|e| dev(format!("cannot resolve: {e}")))?
            .find(|a| a.is_ipv4() == opts.local_address.is_ipv4())
            .ok_or_else(|| dev(format!("no address of the family of local address {}", opts.local_address)))?;
        let cmd = UdpSocket::bind((opts.local_address, 0))
            .map_err(|e| dev(format!("cannot bind a command socket on {}: {e}", opts.local_address)))?;
        cmd.set_read_timeout(Some(POLL)).map_err(|e| dev(format!("socket setup: {e}")))?;
        let data = match opts.multicast {
            Some(group) => {
                let port = if opts.data_port == 0 { DEFAULT_DATA_PORT } else { opts.data_port };
                let s = UdpSocket::bind((Ipv4Addr::UNSPECIFIED, port))
                    .map_err(|e| dev(format!("cannot bind the data port {port}: {e}")))?;
                let iface = match opts.local_address {
                    IpAddr::V4(a) => a,
                    IpAddr::V6(_) => Ipv4Addr::UNSPECIFIED,
                };
                s.join_multicast_v4(&group, &iface)
                    .map_err(|e| dev(format!("cannot join the multicast group {group} on {iface}: {e}")))?;
                Some(s)
            }
            None if opts.data_port != 0 => Some(
                UdpSocket::bind((opts.local_address, opts.data_port))
                    .map_err(|e| dev(format!("cannot bind the data port {}: {e}", opts.data_port)))?,
            ),
            None => None,
        };
        if let Some(d) = &data {
            d.set_read_timeout(Some(POLL)).map_err(|e| dev(format!("socket setup: {e}")))?;
        }
        let now = Instant::now();
        let mut c = Self {
            server,
            cmd,
            data,
            version: Version::new(0, 0),
            opts,
            info: ServerInfo::default(),
            descriptions: HashMap::new(),
            described_markers: 0,
            layout: Vec::new(),
            names: Vec::new(),
            pending: VecDeque::new(),
            buf: vec![0u8; MAX_DATAGRAM],
            frames: 0,
            malformed: 0,
            last_keep_alive: now,
            last_frame: now,
        };
        c.handshake()?;
        Ok(c)
    }

    /// The server-info reply.
    #[must_use]
    pub fn server_info(&self) -> &ServerInfo {
        &self.info
    }

    /// The NatNet version frames are decoded with.
    #[must_use]
    pub fn version(&self) -> Version {
        self.version
    }

    /// Marker names per marker set, from the model definitions (empty when the server sent none).
    #[must_use]
    pub fn descriptions(&self) -> &HashMap<String, Vec<String>> {
        &self.descriptions
    }

    /// Datagrams skipped because they did not decode.
    #[must_use]
    pub fn malformed_packets(&self) -> u64 {
        self.malformed
    }

    fn device_error(&self, message: impl Into<String>) -> Error {
        Error::Device { device: self.describe(), message: message.into() }
    }

    fn send_cmd(&self, bytes: &[u8]) -> Result<(), Error> {
        self.cmd.send_to(bytes, self.server).map(|_| ()).map_err(|e| self.device_error(format!("send failed: {e}")))
    }

    fn keep_alive(&mut self) {
        self.last_keep_alive = Instant::now();
        if self.opts.multicast.is_some() {
            return;
        }
        let ka = encode_packet(msg::KEEP_ALIVE, &[]);
        let _ = match &self.data {
            Some(d) => d.send_to(&ka, self.server),
            None => self.cmd.send_to(&ka, self.server),
        };
    }

    /// Waits on the command socket for message `want` (resending `request` every second); frames arriving
    /// meanwhile are queued. `Ok(None)` on timeout or an unrecognized-request reply.
    fn await_reply(&mut self, want: u16, request: &[u8]) -> Result<Option<Vec<u8>>, Error> {
        let start = Instant::now();
        let mut sent = start;
        self.send_cmd(request)?;
        while start.elapsed() < self.opts.timeout {
            if sent.elapsed() >= Duration::from_secs(1) {
                self.send_cmd(request)?;
                sent = Instant::now();
            }
            let n = match self.cmd.recv_from(&mut self.buf) {
                Ok((n, from)) if from.ip() == self.server.ip() => n,
                Ok(_) => continue,
                Err(e) if is_timeout(&e) => continue,
                Err(e) => return Err(self.device_error(format!("receive failed: {e}"))),
            };
            let d = self.buf[..n].to_vec();
            match split_packet(&d) {
                Ok((id, _)) if id == want => return Ok(Some(d)),
                Ok((msg::UNRECOGNIZED, _)) => return Ok(None),
                Ok((msg::FRAME_OF_DATA, _)) => self.pending.push_back((d, monotonic_ns())),
                _ => {}
            }
        }
        Ok(None)
    }

    fn handshake(&mut self) -> Result<(), Error> {
        let Some(reply) = self.await_reply(msg::SERVER_INFO, &encode_connect())? else {
            return Err(self.device_error(format!(
                "no server-info reply to the connect request within {:.1} s (is Motive streaming, the command \
                 port right?)",
                self.opts.timeout.as_secs_f64()
            )));
        };
        self.info = decode_server_info(&reply).map_err(|e| self.device_error(format!("server info: {e}")))?;
        self.version = self.opts.version.unwrap_or_else(|| self.info.version());
        if !self.version.at_least(2, 0) {
            return Err(self.device_error(format!(
                "NatNet version {} is not supported (2.0 or later; set natnet-version to override)",
                self.version
            )));
        }
        self.keep_alive();
        self.request_model_defs(true)
    }

    /// Asks for the model definitions; `blocking` waits for them (else the reply is handled when it comes).
    fn request_model_defs(&mut self, blocking: bool) -> Result<(), Error> {
        let req = encode_packet(msg::REQUEST_MODEL_DEF, &[]);
        if !blocking {
            return self.send_cmd(&req);
        }
        match self.await_reply(msg::MODEL_DEF, &req)? {
            Some(d) => self.apply_model_defs(&d),
            None => {
                tracing::warn!("{}: no model definitions; markers are named after their marker sets", self.describe())
            }
        }
        Ok(())
    }

    fn apply_model_defs(&mut self, d: &[u8]) {
        match decode_model_defs(d, self.version) {
            Ok(m) => {
                self.described_markers =
                    m.marker_sets.iter().filter(|s| !s.name.eq_ignore_ascii_case("all")).map(|s| s.markers.len()).sum();
                self.descriptions = m.marker_sets.into_iter().map(|s| (s.name, s.markers)).collect();
                self.layout.clear();
            }
            Err(e) => {
                self.malformed += 1;
                tracing::warn!("{}: model definitions do not decode: {e}", self.describe());
            }
        }
    }

    /// The marker names of a frame with these sets (cached while the layout does not change).
    fn update_names(&mut self, sets: &[&MarkerSet]) {
        if self.layout.len() == sets.len()
            && self.layout.iter().zip(sets).all(|((n, k), s)| *n == s.name && *k == s.markers.len())
        {
            return;
        }
        self.layout = sets.iter().map(|s| (s.name.clone(), s.markers.len())).collect();
        self.names.clear();
        let several = sets.len() > 1;
        for s in sets {
            let labels = self.descriptions.get(&s.name);
            for k in 0..s.markers.len() {
                let label = labels.and_then(|l| l.get(k));
                let name = match label {
                    Some(l) if several => Name::new(&format!("{}:{l}", s.name)).or_else(|| Name::new(l)),
                    Some(l) => Name::new(l),
                    None => None,
                }
                .or_else(|| Name::new(&format!("{}_{}", s.name, k + 1)))
                .unwrap_or_else(|| fallback_name(self.names.len()));
                self.names.push(name);
            }
        }
    }

    /// Fills `frame` from a decoded frame.
    fn fill(&mut self, f: &FrameOfData, received_ns: i64, frame: &mut Frame) {
        frame.frame_number = u64::try_from(f.frame_number).unwrap_or(0);
        frame.time_s = f.timestamp_s;
        frame.host_receive_ns = Some(received_ns);
        frame.markers.clear();
        let sets: Vec<&MarkerSet> = f.marker_sets.iter().filter(|s| !s.name.eq_ignore_ascii_case("all")).collect();
        if sets.is_empty() {
            for m in &f.labeled_markers {
                let name = Name::new(&format!("L{}_{}", m.model_id(), m.marker_id())).unwrap_or(Name::EMPTY);
                let p = if m.occluded() { [f32::NAN; 3] } else { m.position };
                frame.markers.push(marker(name, to_m(p)));
            }
            return;
        }
        self.update_names(&sets);
        let mut k = 0;
        for s in sets {
            for p in &s.markers {
                let name = self.names.get(k).copied().unwrap_or_else(|| fallback_name(k));
                frame.markers.push(marker(name, to_m(*p)));
                k += 1;
            }
        }
    }
}

fn to_m(p: [f32; 3]) -> [f64; 3] {
    if p == [0.0; 3] { [f64::NAN; 3] } else { p.map(f64::from) }
}

fn fallback_name(k: usize) -> Name {
    Name::new(&format!("M{:03}", k + 1)).unwrap_or(Name::EMPTY)
}

fn is_timeout(e: &std::io::Error) -> bool {
    matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted)
}

impl FrameSource for NatnetClient {
    fn describe(&self) -> String {
        let mut s = format!("NatNet {}", self.server);
        if self.version.major > 0 {
            s.push_str(&format!(" (NatNet {}", self.version));
            if !self.info.app_name.is_empty() {
                let v = self.info.app_version;
                s.push_str(&format!(", {} {}.{}.{}", self.info.app_name, v[0], v[1], v[2]));
            }
            s.push(')');
        }
        s
    }

    fn is_replay(&self) -> bool {
        false
    }

    fn max_markers(&self) -> usize {
        self.described_markers.max(1)
    }

    fn next_frame(&mut self, frame: &mut Frame) -> Result<Next, Error> {
        let deadline = Instant::now() + POLL;
        loop {
            let (d, received_ns) = if let Some(p) = self.pending.pop_front() {
                p
            } else {
                if self.last_keep_alive.elapsed() >= KEEP_ALIVE {
                    self.keep_alive();
                }
                if let Some(idle) = self.opts.idle_timeout
                    && self.last_frame.elapsed() >= idle
                {
                    return Ok(Next::End);
                }
                if Instant::now() >= deadline {
                    return Ok(Next::Pending);
                }
                // Replies to a model-definition request made while streaming come on the command socket.
                if self.data.is_some() {
                    let _ = self.cmd.set_nonblocking(true);
                    let got = self.cmd.recv_from(&mut self.buf);
                    let _ = self.cmd.set_nonblocking(false);
                    if let Ok((n, _)) = got
                        && let Ok((msg::MODEL_DEF, _)) = split_packet(&self.buf[..n])
                    {
                        let d = self.buf[..n].to_vec();
                        self.apply_model_defs(&d);
                    }
                }
                let sock = self.data.as_ref().unwrap_or(&self.cmd);
                match sock.recv_from(&mut self.buf) {
                    Ok((n, _)) => (self.buf[..n].to_vec(), monotonic_ns()),
                    Err(e) if is_timeout(&e) => continue,
                    Err(e) => {
                        return Err(self.device_error(format!("receive failed after {} frames: {e}", self.frames)));
                    }
                }
            };
            let id = match split_packet(&d) {
                Ok((id, _)) => id,
                Err(e) => {
                    self.skip_malformed(&e);
                    continue;
                }
            };
            match id {
                msg::FRAME_OF_DATA => {}
                msg::MODEL_DEF => {
                    self.apply_model_defs(&d);
                    continue;
                }
                _ => continue,
            }
            let f = match decode_frame(&d, self.version) {
                Ok(f) => f,
                Err(e) => {
                    self.skip_malformed(&e);
                    continue;
                }
            };
            if f.models_changed() {
                self.request_model_defs(false)?;
            }
            self.fill(&f, received_ns, frame);
            self.frames += 1;
            self.last_frame = Instant::now();
            return Ok(Next::Frame);
        }
    }
}

impl NatnetClient {
    fn skip_malformed(&mut self, e: &DecodeError) {
        if self.malformed == 0 {
            tracing::warn!("{}: skipping a malformed datagram: {e}", self.describe());
        }
        self.malformed += 1;
    }
}

pub mod mock {
    //! A loopback NatNet server of our own for tests (UDP on 127.0.0.1, ephemeral command port): answers
    //! the connect request with a server info of the configured version, the model-definition request with
    //! one marker set (the trial's marker names), and then streams every frame of a [`MarkerTrial`]: one
    //! marker set (positions m as f32; occluded = NaN in the trial → `0, 0, 0`), Motive's aggregate `all`
    //! set, a labeled-marker list (`id` = `1 << 16 | k+1`, occluded bit set for occluded markers), one rigid
    //! body, timestamp = the trial time, frame number = the trial frame. Frames go to the address of the
    //! last keep-alive (else to the connect request's). Streaming starts once the model definitions were
    //! asked for.

    use std::net::{SocketAddr, UdpSocket};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::thread::JoinHandle;
    use std::time::{Duration, Instant};

    use kinefuse_io::MarkerTrial;

    use super::{
        FrameOfData, LabeledMarker, MarkerSet, MarkerSetDescription, RigidBody, Version, encode_frame,
        encode_model_defs, encode_packet, encode_server_info, marker_param, msg, split_packet,
    };

    /// What the server does besides streaming.
    #[derive(Clone, Debug)]
    pub struct Behaviour {
        /// NatNet version of the stream.
        pub version: Version,
        /// Name of the marker set.
        pub set_name: String,
        /// Answer the model-definition request (else: message 100, unrecognized).
        pub model_defs: bool,
        /// Raw datagrams sent before the frame of that index.
        pub inject: Vec<(usize, Vec<u8>)>,
        /// Frames sent per second (a camera system streams at its frame rate; 0 = as fast as possible; default
        /// 1000).
        pub rate_hz: f64,
    }

    impl Default for Behaviour {
        fn default() -> Self {
            Self {
                version: Version::new(3, 1),
                set_name: "pendulum".into(),
                model_defs: true,
                inject: Vec::new(),
                rate_hz: 1000.0,
            }
        }
    }

    /// A running server (stopped and joined on drop).
    #[derive(Debug)]
    pub struct MockNatnetServer {
        addr: SocketAddr,
        stop: Arc<AtomicBool>,
        done: Arc<AtomicBool>,
        thread: Option<JoinHandle<()>>,
    }

    impl MockNatnetServer {
        /// Binds 127.0.0.1 (ephemeral port) and serves `trial`.
        pub fn start(trial: MarkerTrial, behaviour: Behaviour) -> std::io::Result<Self> {
            let sock = UdpSocket::bind("127.0.0.1:0")?;
            sock.set_read_timeout(Some(Duration::from_millis(5)))?;
            let addr = sock.local_addr()?;
            let stop = Arc::new(AtomicBool::new(false));
            let done = Arc::new(AtomicBool::new(false));
            let (s, d) = (stop.clone(), done.clone());
            let thread = std::thread::spawn(move || {
                serve(&sock, &trial, &behaviour, &s);
                d.store(true, Ordering::SeqCst);
            });
            Ok(Self { addr, stop, done, thread: Some(thread) })
        }

        /// The command address.
        #[must_use]
        pub fn addr(&self) -> SocketAddr {
            self.addr
        }

        /// Every frame was sent.
        #[must_use]
        pub fn finished(&self) -> bool {
            self.done.load(Ordering::SeqCst)
        }
    }

    impl Drop for MockNatnetServer {
        fn drop(&mut self) {
            self.stop.store(true, Ordering::SeqCst);
            if let Some(t) = self.thread.take() {
                let _ = t.join();
            }
        }
    }

    /// The frame of trial row `i`.
    #[must_use]
    pub fn trial_frame(trial: &MarkerTrial, i: usize, set_name: &str) -> FrameOfData {
        let row = trial.positions_m.get(i).map_or(&[][..], Vec::as_slice);
        let pos: Vec<[f64; 3]> =
            (0..trial.marker_names.len()).map(|k| row.get(k).copied().unwrap_or([f64::NAN; 3])).collect();
        let occluded = |p: &[f64; 3]| p.iter().any(|c| !c.is_finite());
        let f32s = |p: &[f64; 3]| if occluded(p) { [0.0; 3] } else { p.map(|c| c as f32) };
        let markers: Vec<[f32; 3]> = pos.iter().map(f32s).collect();
        let visible: Vec<[f32; 3]> = pos.iter().filter(|p| !occluded(p)).map(f32s).collect();
        FrameOfData {
            frame_number: i32::try_from(trial.frame.get(i).copied().unwrap_or(i as u64 + 1)).unwrap_or(i32::MAX),
            marker_sets: vec![
                MarkerSet { name: set_name.into(), markers: markers.clone() },
                MarkerSet { name: "all".into(), markers: visible },
            ],
            rigid_bodies: vec![RigidBody {
                id: 1,
                position: markers.first().copied().unwrap_or_default(),
                orientation: [0.0, 0.0, 0.0, 1.0],
                mean_error: 0.0001,
                tracking_valid: true,
                ..RigidBody::default()
            }],
            labeled_markers: pos
                .iter()
                .zip(&markers)
                .enumerate()
                .map(|(k, (p, m))| LabeledMarker {
                    id: (1 << 16) | i32::try_from(k + 1).unwrap_or(0),
                    position: *m,
                    size: 0.014,
                    params: if occluded(p) { marker_param::OCCLUDED } else { marker_param::POINT_CLOUD_SOLVED },
                    residual: 0.0002,
                })
                .collect(),
            timestamp_s: trial.time_s.get(i).copied().unwrap_or_default(),
            stamps: Some([i as u64 * 10, i as u64 * 10 + 3, i as u64 * 10 + 5]),
            ..FrameOfData::default()
        }
    }

    fn serve(sock: &UdpSocket, trial: &MarkerTrial, b: &Behaviour, stop: &AtomicBool) {
        let v = b.version;
        let mut dest: Option<SocketAddr> = None;
        let mut streaming = false;
        let mut next = 0usize;
        let mut first_sent: Option<Instant> = None;
        let mut buf = vec![0u8; 65_536];
        let desc = MarkerSetDescription { name: b.set_name.clone(), markers: trial.marker_names.clone() };
        while !stop.load(Ordering::SeqCst) {
            // Requests: non-blocking while streaming (a read timeout of a microsecond is rounded up to a
            // scheduler tick, which paced the stream at one frame per tick), else a 5 ms wait.
            let _ = sock.set_nonblocking(streaming);
            if !streaming {
                let _ = sock.set_read_timeout(Some(Duration::from_millis(5)));
            }
            if let Ok((n, from)) = sock.recv_from(&mut buf) {
                match split_packet(&buf[..n]) {
                    Ok((msg::CONNECT, _)) => {
                        dest = Some(from);
                        let _ = sock.send_to(
                            &encode_server_info(
                                "Motive",
                                [3, 0, 1, 0],
                                [v.major, v.minor, 0, 0],
                                Some((1511, false, super::DEFAULT_MULTICAST_GROUP)),
                            ),
                            from,
                        );
                    }
                    Ok((msg::KEEP_ALIVE, _)) => dest = Some(from),
                    Ok((msg::REQUEST_MODEL_DEF, _)) => {
                        let reply = if b.model_defs {
                            encode_model_defs(std::slice::from_ref(&desc), v)
                        } else {
                            encode_packet(msg::UNRECOGNIZED, &[])
                        };
                        let _ = sock.send_to(&reply, from);
                        streaming = true;
                    }
                    Ok(_) => {
                        let _ = sock.send_to(&encode_packet(msg::UNRECOGNIZED, &[]), from);
                    }
                    Err(_) => {}
                }
                continue;
            }
            let Some(to) = dest.filter(|_| streaming) else { continue };
            if next >= trial.time_s.len() {
                return;
            }
            let started = *first_sent.get_or_insert_with(Instant::now);
            if b.rate_hz > 0.0 {
                let due = started + Duration::from_secs_f64(next as f64 / b.rate_hz);
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait.min(Duration::from_millis(1)));
                    continue;
                }
            }
            for (_, bytes) in b.inject.iter().filter(|(at, _)| *at == next) {
                let _ = sock.send_to(bytes, to);
            }
            let _ = sock.send_to(&encode_frame(&trial_frame(trial, next, &b.set_name), v), to);
            next += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const V31: Version = Version::new(3, 1);

    /// A NatNet 3.1 frame assembled byte by byte (independently of the encoder).
    fn hand_built_31() -> Vec<u8> {
        let mut p = Vec::new();
        let i = |p: &mut Vec<u8>, x: i32| p.extend(x.to_le_bytes());
        let f = |p: &mut Vec<u8>, x: f32| p.extend(x.to_le_bytes());
        i(&mut p, 42); // frame number
        i(&mut p, 1); // marker sets
        p.extend(b"ms\0");
        i(&mut p, 2);
        [0.1, 0.2, 0.3, 0.0, 0.0, 0.0].iter().for_each(|&x| f(&mut p, x));
        i(&mut p, 1); // unlabeled
        [1.0, 2.0, 3.0].iter().for_each(|&x| f(&mut p, x));
        i(&mut p, 1); // rigid bodies
        i(&mut p, 7);
        [0.5, 0.6, 0.7, 0.0, 0.0, 0.0, 1.0, 0.001].iter().for_each(|&x| f(&mut p, x));
        p.extend(1i16.to_le_bytes());
        i(&mut p, 0); // skeletons
        i(&mut p, 1); // labeled markers
        i(&mut p, (7 << 16) | 2);
        [0.1, 0.2, 0.3, 0.014].iter().for_each(|&x| f(&mut p, x));
        p.extend(1i16.to_le_bytes()); // occluded
        f(&mut p, 0.0005);
        i(&mut p, 1); // force plates
        i(&mut p, 3);
        i(&mut p, 1);
        i(&mut p, 2);
        f(&mut p, 9.5);
        f(&mut p, -1.0);
        i(&mut p, 0); // devices
        p.extend(0x0102_0304u32.to_le_bytes());
        p.extend(5u32.to_le_bytes());
        p.extend(12.5f64.to_le_bytes());
        p.extend([1u64, 2, 3].iter().flat_map(|s| s.to_le_bytes()));
        p.extend(3i16.to_le_bytes());
        i(&mut p, 0); // end of data
        let mut b = vec![7, 0];
        b.extend(u16::try_from(p.len()).unwrap().to_le_bytes());
        b.extend(p);
        b
    }

    #[test]
    fn decodes_a_hand_built_31_frame() {
        let b = hand_built_31();
        let f = decode_frame(&b, V31).unwrap();
        assert_eq!(f.frame_number, 42);
        assert_eq!(f.marker_sets, vec![MarkerSet { name: "ms".into(), markers: vec![[0.1, 0.2, 0.3], [0.0; 3]] }]);
        assert_eq!(f.unlabeled_markers, vec![[1.0, 2.0, 3.0]]);
        assert_eq!(f.rigid_bodies[0].id, 7);
        assert_eq!(f.rigid_bodies[0].orientation, [0.0, 0.0, 0.0, 1.0]);
        assert!(f.rigid_bodies[0].tracking_valid);
        let m = &f.labeled_markers[0];
        assert_eq!((m.model_id(), m.marker_id(), m.occluded(), m.size), (7, 2, true, 0.014));
        assert_eq!(f.force_plates, vec![Analog { id: 3, channels: vec![vec![9.5, -1.0]] }]);
        assert_eq!((f.timecode, f.timecode_sub, f.timestamp_s), (0x0102_0304, 5, 12.5));
        assert_eq!(f.stamps, Some([1, 2, 3]));
        assert!(f.recording() && f.models_changed());
        assert_eq!(f.trailing_bytes, 4);
        // Our encoder produces the same bytes.
        assert_eq!(encode_frame(&f, V31), b);
    }

    #[test]
    fn round_trips_across_versions() {
        let mut f = decode_frame(&hand_built_31(), V31).unwrap();
        f.skeletons = vec![Skeleton { id: 2, rigid_bodies: vec![f.rigid_bodies[0].clone()] }];
        f.devices = vec![Analog { id: 1, channels: vec![vec![1.0], vec![]] }];
        for v in [Version::new(3, 0), Version::new(4, 0), Version::new(4, 1)] {
            let mut g = f.clone();
            if v.at_least(4, 1) {
                g.precision_timestamp = Some((12, 1 << 31));
            }
            assert_eq!(decode_frame(&encode_frame(&g, v), v).unwrap(), g, "{v}");
        }
        // 2.9: rigid bodies carry their markers, labeled markers have no residual, no devices.
        let v = Version::new(2, 9);
        let mut g = f.clone();
        g.rigid_bodies[0].markers = vec![[1.0, 1.0, 1.0]];
        g.skeletons.clear();
        g.labeled_markers[0].residual = 0.0;
        g.devices.clear();
        g.stamps = None;
        assert_eq!(decode_frame(&encode_frame(&g, v), v).unwrap(), g);
    }

    #[test]
    fn malformed_frames_are_errors_with_offsets_never_panics() {
        let b = hand_built_31();
        // Cut anywhere (header fixed up): an error, never a panic.
        for cut in 4..b.len() - 4 {
            let mut t = b[..cut].to_vec();
            t[2..4].copy_from_slice(&u16::try_from(cut - 4).unwrap().to_le_bytes());
            let e = decode_frame(&t, V31).unwrap_err();
            assert!(e.offset <= cut, "{e}");
        }
        let e = decode_frame(&b[..b.len() - 1], V31).unwrap_err();
        assert_eq!(e.offset, 2, "{e}");
        let mut t = b.clone();
        t[8..12].copy_from_slice(&1000i32.to_le_bytes()); // 1000 marker sets
        let e = decode_frame(&t, V31).unwrap_err();
        assert_eq!(e.offset, 8, "{e}");
        assert!(e.to_string().starts_with("byte 8 of the packet: 1000 marker sets need at least"), "{e}");
        let mut t = b.clone();
        t[15..19].copy_from_slice(&(-1i32).to_le_bytes()); // negative marker count
        assert_eq!(decode_frame(&t, V31).unwrap_err().offset, 15);
        for pos in 0..b.len() {
            for x in [0u8, 1, 0x7F, 0x80, 0xFF] {
                let mut t = b.clone();
                t[pos] = x;
                let _ = decode_frame(&t, V31);
                for v in [Version::new(2, 5), Version::new(4, 1)] {
                    let _ = decode_frame(&t, v);
                    let _ = decode_model_defs(&t, v);
                }
            }
        }
        // 4.1 section sizes are checked.
        let v = Version::new(4, 1);
        let mut t = encode_frame(&decode_frame(&b, V31).unwrap(), v);
        t[12] ^= 1; // marker-set section size
        assert_eq!(decode_frame(&t, v).unwrap_err().offset, 12);
    }

    #[test]
    fn server_info_and_model_defs() {
        let b = encode_server_info("Motive", [3, 1, 0, 0], [4, 1, 0, 0], Some((1511, true, DEFAULT_MULTICAST_GROUP)));
        assert_eq!(b.len(), 4 + 279);
        let i = decode_server_info(&b).unwrap();
        assert_eq!((i.app_name.as_str(), i.version(), i.data_port), ("Motive", Version::new(4, 1), Some(1511)));
        assert_eq!(i.multicast, Some((true, DEFAULT_MULTICAST_GROUP)));
        let old = decode_server_info(&encode_server_info("NatNetLib", [2, 9, 0, 0], [2, 9, 0, 0], None)).unwrap();
        assert_eq!((old.version(), old.data_port), (Version::new(2, 9), None));
        assert_eq!(decode_server_info(&b[..100]).unwrap_err().offset, 2);

        let sets = vec![
            MarkerSetDescription { name: "pend".into(), markers: vec!["A".into(), "B".into()] },
            MarkerSetDescription { name: "all".into(), markers: vec![] },
        ];
        for v in [V31, Version::new(4, 1)] {
            let m = decode_model_defs(&encode_model_defs(&sets, v), v).unwrap();
            assert_eq!(m.marker_sets, sets);
            assert!(m.complete);
        }
        // A 3.x rigid-body description then a camera (type 5): the parse stops, marker sets kept.
        let mut p = Vec::new();
        p.extend(3i32.to_le_bytes());
        p.extend(0i32.to_le_bytes());
        p.extend(b"s\0");
        p.extend(1i32.to_le_bytes());
        p.extend(b"m1\0");
        p.extend(1i32.to_le_bytes());
        p.extend(b"rb\0");
        p.extend([5i32, -1].iter().flat_map(|x| x.to_le_bytes()));
        p.extend([0.0f32; 3].iter().flat_map(|x| x.to_le_bytes()));
        p.extend(0i32.to_le_bytes());
        p.extend(5i32.to_le_bytes());
        let m = decode_model_defs(&encode_packet(msg::MODEL_DEF, &p), V31).unwrap();
        assert_eq!(m.marker_sets[0].markers, ["m1"]);
        assert_eq!(m.rigid_bodies, vec![("rb".to_string(), 5)]);
        assert!(!m.complete);
    }

    #[test]
    fn versions_parse() {
        assert_eq!(Version::parse("3.1"), Some(V31));
        assert_eq!(Version::parse("4"), Some(Version::new(4, 0)));
        assert_eq!(Version::parse("3.1.0.0"), Some(V31));
        assert_eq!(Version::parse("x"), None);
        assert!(V31.at_least(2, 11) && !V31.at_least(4, 0));
    }

    #[test]
    fn split_packet_checks_the_header() {
        assert_eq!(split_packet(&[7, 0]).unwrap_err().offset, 0);
        assert_eq!(split_packet(&[7, 0, 1, 0]).unwrap_err().offset, 2);
        assert_eq!(split_packet(&[9, 0, 1, 0, 5]).unwrap(), (9, &[5u8][..]));
    }
}
