//! Live SocketCAN reading (Linux): one raw CAN socket on one interface, classic and FD data frames and the
//! kernel's error frames.
//!
//! The reader is thin on purpose: [`SocketCanReader::read`] takes one frame off the socket and
//! [`classify`] (a pure function, tested on the frames of a capture) turns it into a [`SocketRead`]:
//! a [`CanRecord`] for the same decoding path as a candump log, or a [`BusErrorFrame`] (bus-off,
//! controller problems, protocol violations, …) that the caller counts.
//!
//! The bitrate is a property of the interface, set with `ip link` before the interface is brought up
//! (`ip link set can0 type can bitrate 1000000 restart-ms 100 && ip link set can0 up`); a socket cannot set
//! it. [`check_interface`] tells a missing, down or non-CAN interface apart before the socket is opened.

use std::time::Duration;

/// The frame type of the socket (socketcan's), re-exported for callers of [`classify`].
pub use socketcan::CanAnyFrame;
use socketcan::id::FdFlags;
use socketcan::{
    CanDataFrame, CanError, CanFdFrame, CanFdSocket, CanRemoteFrame, EmbeddedFrame, ExtendedId, Id, Socket,
    SocketOptions, StandardId,
};

use super::{CanFrame, CanRecord};

/// `ARPHRD_CAN`, the link type of CAN interfaces in `/sys/class/net/<if>/type`.
const ARPHRD_CAN: u32 = 280;

/// An error frame the kernel reported on the interface.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BusErrorFrame {
    /// The error class bits of its id (`CAN_ERR_BUSOFF`, `CAN_ERR_CRTL`, …; `linux/can/error.h`).
    pub classes: u32,
    /// Its causes in words (socketcan's decoding, e.g. `bus off` or `controller problem: …`).
    pub description: String,
}

impl BusErrorFrame {
    /// The controller went bus-off (too many errors): it receives nothing until it restarts.
    #[must_use]
    pub fn is_bus_off(&self) -> bool {
        self.classes & socketcan::errors::CAN_ERR_BUSOFF != 0
    }

    /// The controller restarted after a bus-off.
    #[must_use]
    pub fn is_restarted(&self) -> bool {
        self.classes & socketcan::errors::CAN_ERR_RESTARTED != 0
    }

    /// A controller problem (error warning / passive, buffer overflow).
    #[must_use]
    pub fn is_controller(&self) -> bool {
        self.classes & socketcan::errors::CAN_ERR_CRTL != 0
    }

    /// A protocol violation (bit, stuff, form, CRC errors).
    #[must_use]
    pub fn is_protocol(&self) -> bool {
        self.classes & socketcan::errors::CAN_ERR_PROT != 0
    }

    /// A frame this node sent was not acknowledged (no other node on the bus, or a wrong bitrate).
    #[must_use]
    pub fn is_no_ack(&self) -> bool {
        self.classes & socketcan::errors::CAN_ERR_ACK != 0
    }
}

/// What one read from the socket gave.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SocketRead {
    /// A data or remote frame, as a candump log would record it.
    Frame(CanRecord),
    /// An error frame.
    BusError(BusErrorFrame),
}

/// Why the interface cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum SocketCanError {
    /// No network interface of this name.
    #[error(
        "CAN interface `{interface}` does not exist; list the CAN interfaces with `ip -details link show type can` \
         (a virtual one for tests: `ip link add dev vcan0 type vcan && ip link set vcan0 up`)"
    )]
    NoInterface {
        /// The interface name.
        interface: String,
    },
    /// The interface exists but is no CAN interface.
    #[error("`{interface}` is not a CAN interface (link type {link_type}, CAN is {ARPHRD_CAN})")]
    NotCan {
        /// The interface name.
        interface: String,
        /// Its `/sys/class/net/<if>/type`.
        link_type: u32,
    },
    /// The interface is down.
    #[error(
        "CAN interface `{interface}` is down: set its bitrate and bring it up first (`ip link set {interface} type \
         can bitrate 1000000 restart-ms 100 && ip link set {interface} up`)"
    )]
    Down {
        /// The interface name.
        interface: String,
    },
    /// Creating or binding the socket failed (no CAN support in the kernel: `modprobe can_raw`).
    #[error("CAN interface `{interface}`: cannot open a raw CAN socket: {source} (is the can_raw module loaded?)")]
    Open {
        /// The interface name.
        interface: String,
        /// The socket error.
        source: std::io::Error,
    },
    /// The interface went down while it was read.
    #[error("CAN interface `{interface}` went down while reading ({source})")]
    WentDown {
        /// The interface name.
        interface: String,
        /// The read error.
        source: std::io::Error,
    },
    /// Reading or writing failed otherwise.
    #[error("CAN interface `{interface}`: {what}: {source}")]
    Io {
        /// The interface name.
        interface: String,
        /// What was being done.
        what: &'static str,
        /// The error.
        source: std::io::Error,
    },
}

/// Checks that `interface` exists, is a CAN interface and is up (from `/sys/class/net`).
///
/// # Errors
/// [`SocketCanError::NoInterface`], [`SocketCanError::NotCan`] or [`SocketCanError::Down`]
/// ([`SocketCanError::Io`] if `/sys/class/net` cannot be read).
pub fn check_interface(interface: &str) -> Result<(), SocketCanError> {
    let no_interface = || SocketCanError::NoInterface { interface: interface.to_string() };
    if interface.is_empty() || interface.contains('/') || interface.len() > 15 {
        return Err(no_interface());
    }
    let dir = std::path::Path::new("/sys/class/net").join(interface);
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name)).map_err(|source| match source.kind() {
            std::io::ErrorKind::NotFound => no_interface(),
            _ => SocketCanError::Io { interface: interface.to_string(), what: "reading /sys/class/net", source },
        })
    };
    let link_type = read("type")?;
    let link_type = link_type.trim().parse::<u32>().unwrap_or(0);
    if link_type != ARPHRD_CAN {
        return Err(SocketCanError::NotCan { interface: interface.to_string(), link_type });
    }
    // IFF_UP is bit 0 of the flags (hexadecimal, `0x1003`).
    let flags = read("flags")?;
    let flags = u32::from_str_radix(flags.trim().trim_start_matches("0x"), 16).unwrap_or(0);
    if flags & 1 == 0 {
        return Err(SocketCanError::Down { interface: interface.to_string() });
    }
    Ok(())
}

/// Turns a frame read from `interface` at `time_us` into a record or a bus error; pure.
#[must_use]
pub fn classify(frame: &CanAnyFrame, interface: &str, time_us: u64) -> SocketRead {
    let record = |frame| SocketRead::Frame(CanRecord { time_us, interface: interface.to_string(), frame });
    match frame {
        CanAnyFrame::Normal(f) => record(convert(f, false, 0)),
        CanAnyFrame::Remote(f) => record(convert(f, false, 0)),
        CanAnyFrame::Fd(f) => record(convert(f, true, f.flags().bits() & 0x03)),
        CanAnyFrame::Error(e) => {
            let description = CanError::from(*e).to_string();
            SocketRead::BusError(BusErrorFrame { classes: e.error_bits(), description })
        }
    }
}

fn convert<F: EmbeddedFrame>(f: &F, fd: bool, fd_flags: u8) -> CanFrame {
    let (id, extended) = match f.id() {
        Id::Standard(s) => (u32::from(s.as_raw()), false),
        Id::Extended(e) => (e.as_raw(), true),
    };
    let rtr = f.is_remote_frame();
    CanFrame {
        id,
        extended,
        rtr,
        rtr_len: if rtr { f.dlc().min(8) as u8 } else { 0 },
        fd,
        fd_flags,
        data: if rtr { Vec::new() } else { f.data().to_vec() },
    }
}

/// The socket frame of a [`CanFrame`] (the inverse of [`classify`] for data and remote frames); `None` when
/// the id or the length is impossible.
#[must_use]
pub fn to_socket_frame(f: &CanFrame) -> Option<CanAnyFrame> {
    let id: Id =
        if f.extended { ExtendedId::new(f.id)?.into() } else { StandardId::new(u16::try_from(f.id).ok()?)?.into() };
    if f.fd {
        let flags = FdFlags::from_bits_truncate(f.fd_flags & 0x03);
        return CanFdFrame::with_flags(id, &f.data, flags).map(CanAnyFrame::Fd);
    }
    if f.rtr {
        return CanRemoteFrame::new_remote(id, usize::from(f.rtr_len)).map(CanAnyFrame::Remote);
    }
    CanDataFrame::new(id, &f.data).map(CanAnyFrame::Normal)
}

/// A raw CAN socket on one interface (classic and FD frames, every error frame); see the module
/// documentation.
#[derive(Debug)]
pub struct SocketCanReader {
    socket: CanFdSocket,
    interface: String,
}

impl SocketCanReader {
    /// Checks the interface ([`check_interface`]) and opens a socket on it that receives every frame and every
    /// error frame; a read returns `Ok(None)` after `timeout` without a frame.
    ///
    /// # Errors
    /// See [`SocketCanError`]; every message names the interface.
    pub fn open(interface: &str, timeout: Duration) -> Result<Self, SocketCanError> {
        check_interface(interface)?;
        let io = |what, source| SocketCanError::Io { interface: interface.to_string(), what, source };
        let socket = CanFdSocket::open(interface)
            .map_err(|source| SocketCanError::Open { interface: interface.to_string(), source })?;
        socket.set_error_filter_accept_all().map_err(|e| io("enabling error frames", e))?;
        socket.set_read_timeout(timeout).map_err(|e| io("setting the read timeout", e))?;
        Ok(Self { socket, interface: interface.to_string() })
    }

    /// The interface name.
    #[must_use]
    pub fn interface(&self) -> &str {
        &self.interface
    }

    /// Reads one frame, stamped by `now_us()` right after the read returned; `Ok(None)` when the timeout
    /// passed without a frame.
    ///
    /// # Errors
    /// [`SocketCanError::WentDown`] when the interface goes down (`ENETDOWN`), [`SocketCanError::Io`]
    /// otherwise.
    pub fn read(&self, now_us: impl FnOnce() -> u64) -> Result<Option<SocketRead>, SocketCanError> {
        match self.socket.read_frame() {
            Ok(frame) => Ok(Some(classify(&frame, &self.interface, now_us()))),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => Ok(None),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => Ok(None),
            Err(e) if e.raw_os_error() == Some(ENETDOWN) => {
                Err(SocketCanError::WentDown { interface: self.interface.clone(), source: e })
            }
            Err(source) => Err(SocketCanError::Io { interface: self.interface.clone(), what: "read", source }),
        }
    }

    /// Sends a frame (tests on `vcan`, or a node that talks back).
    ///
    /// # Errors
    /// [`SocketCanError::Io`]; an impossible frame is `InvalidInput`.
    pub fn write(&self, frame: &CanFrame) -> Result<(), SocketCanError> {
        let io = |source| SocketCanError::Io { interface: self.interface.clone(), what: "write", source };
        let f = to_socket_frame(frame)
            .ok_or_else(|| io(std::io::Error::new(std::io::ErrorKind::InvalidInput, "impossible CAN frame")))?;
        self.socket.write_frame(&f).map_err(io)
    }
}

/// `ENETDOWN` on Linux.
const ENETDOWN: i32 = 100;

#[cfg(test)]
mod tests {
    use socketcan::CanErrorFrame;
    use socketcan::errors::{CAN_ERR_BUSOFF, CAN_ERR_CRTL};

    use super::*;

    #[test]
    fn data_remote_and_fd_frames_round_trip() {
        let frames = [
            CanFrame {
                id: 0x034,
                extended: false,
                rtr: false,
                rtr_len: 0,
                fd: false,
                fd_flags: 0,
                data: vec![1, 2, 3],
            },
            CanFrame { id: 0x1ABC_DEF0, extended: true, rtr: false, rtr_len: 0, fd: false, fd_flags: 0, data: vec![] },
            CanFrame { id: 0x123, extended: false, rtr: true, rtr_len: 4, fd: false, fd_flags: 0, data: vec![] },
            CanFrame { id: 0x7FF, extended: false, rtr: false, rtr_len: 0, fd: true, fd_flags: 1, data: vec![9; 12] },
        ];
        for f in frames {
            let s = to_socket_frame(&f).expect("possible");
            let SocketRead::Frame(r) = classify(&s, "vcan0", 42) else { panic!("{f:?} is no data frame") };
            assert_eq!((r.time_us, r.interface.as_str(), &r.frame), (42, "vcan0", &f));
        }
        let bad = CanFrame { id: 0x800, extended: false, rtr: false, rtr_len: 0, fd: false, fd_flags: 0, data: vec![] };
        assert!(to_socket_frame(&bad).is_none());
        assert!(to_socket_frame(&CanFrame { id: 1, data: vec![0; 9], ..bad }).is_none());
    }

    #[test]
    fn error_frames_are_bus_errors() {
        let off = CanErrorFrame::new_error(CAN_ERR_BUSOFF, &[]).expect("frame");
        let SocketRead::BusError(e) = classify(&CanAnyFrame::Error(off), "can0", 0) else { panic!("not an error") };
        assert!(e.is_bus_off() && !e.is_controller(), "{e:?}");
        assert_eq!(e.description, "bus off");
        // Controller problem: RX error passive (data[1] = 0x10).
        let passive = CanErrorFrame::new_error(CAN_ERR_CRTL, &[0, 0x10]).expect("frame");
        let SocketRead::BusError(e) = classify(&CanAnyFrame::Error(passive), "can0", 0) else { panic!("no error") };
        assert!(e.is_controller() && !e.is_bus_off(), "{e:?}");
        assert!(e.description.contains("controller problem"), "{}", e.description);
    }

    #[test]
    fn missing_interfaces_are_named() {
        let e = check_interface("kfnosuch0").expect_err("no such interface").to_string();
        assert!(e.contains("`kfnosuch0` does not exist"), "{e}");
        let e = check_interface("../x").expect_err("not a name").to_string();
        assert!(e.contains("does not exist"), "{e}");
        if std::path::Path::new("/sys/class/net/lo").exists() {
            let e = check_interface("lo").expect_err("loopback is no CAN interface").to_string();
            assert!(e.contains("not a CAN interface (link type 772"), "{e}");
        }
        let e = SocketCanReader::open("kfnosuch0", Duration::from_millis(10)).expect_err("missing").to_string();
        assert!(e.contains("kfnosuch0"), "{e}");
    }
}
