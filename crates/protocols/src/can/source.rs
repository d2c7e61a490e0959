//! Frame sources: the [`CanSource`] trait, a candump-log replay and (feature `socketcan`) a live reader.

use std::io::BufRead;

use super::CanRecord;
use super::candump::{CandumpError, parse_line};

/// Why a source could not give the next frame.
#[derive(Debug, thiserror::Error)]
pub enum CanSourceError {
    /// Reading failed.
    #[error("reading CAN frames: {0}")]
    Io(#[from] std::io::Error),
    /// A log line did not parse (the error names the line).
    #[error(transparent)]
    Parse(#[from] CandumpError),
}

/// Anything that yields CAN records one by one (a live bus or a replayed log).
pub trait CanSource {
    /// The next record; `None` at the end of a log. A parse error does not end the source: the caller
    /// may count it and call again.
    fn next_record(&mut self) -> Option<Result<CanRecord, CanSourceError>>;
}

/// Replays a candump log (`candump -l` format) from any reader.
#[derive(Debug)]
pub struct CandumpReplay<R> {
    reader: R,
    line_no: u64,
    line: String,
}

impl<R: BufRead> CandumpReplay<R> {
    /// Replay from `reader`.
    pub fn new(reader: R) -> Self {
        Self { reader, line_no: 0, line: String::new() }
    }
}

impl<R: BufRead> CanSource for CandumpReplay<R> {
    fn next_record(&mut self) -> Option<Result<CanRecord, CanSourceError>> {
        loop {
            self.line.clear();
            self.line_no += 1;
            // Read bytes, not a String, so a non-UTF-8 line is a parse error on that line, not an I/O error.
            let mut bytes = Vec::new();
            match self.reader.read_until(b'\n', &mut bytes) {
                Ok(0) => return None,
                Ok(_) => {}
                Err(e) => return Some(Err(e.into())),
            }
            self.line.push_str(&String::from_utf8_lossy(&bytes));
            match parse_line(&self.line, self.line_no) {
                Ok(Some(r)) => return Some(Ok(r)),
                Ok(None) => {}
                Err(e) => return Some(Err(e.into())),
            }
        }
    }
}

#[cfg(feature = "socketcan")]
pub use live::SocketCanSource;

#[cfg(feature = "socketcan")]
mod live {
    use std::time::{Duration, SystemTime, UNIX_EPOCH};

    use socketcan::{CanAnyFrame, CanFdSocket, EmbeddedFrame, Socket};

    use super::{CanSource, CanSourceError};
    use crate::can::{CanFrame, CanRecord};

    /// A live SocketCAN interface (classic and FD frames), stamped with the host wall clock on receipt.
    #[derive(Debug)]
    pub struct SocketCanSource {
        socket: CanFdSocket,
        interface: String,
    }

    impl SocketCanSource {
        /// Opens `interface` (e.g. `can0`) with a read timeout, after which `next_record` returns `None`.
        ///
        /// # Errors
        /// The interface does not exist or cannot be opened.
        pub fn open(interface: &str, timeout: Duration) -> Result<Self, CanSourceError> {
            let socket = CanFdSocket::open(interface)?;
            socket.set_read_timeout(timeout)?;
            Ok(Self { socket, interface: interface.to_string() })
        }
    }

    fn convert<F: EmbeddedFrame>(f: &F, fd: bool) -> CanFrame {
        let (id, extended) = match f.id() {
            socketcan::Id::Standard(s) => (u32::from(s.as_raw()), false),
            socketcan::Id::Extended(e) => (e.as_raw(), true),
        };
        CanFrame {
            id,
            extended,
            rtr: f.is_remote_frame(),
            rtr_len: if f.is_remote_frame() { f.dlc().min(8) as u8 } else { 0 },
            fd,
            fd_flags: 0,
            data: if f.is_remote_frame() { Vec::new() } else { f.data().to_vec() },
        }
    }

    impl CanSource for SocketCanSource {
        fn next_record(&mut self) -> Option<Result<CanRecord, CanSourceError>> {
            loop {
                let frame = match self.socket.read_frame() {
                    Ok(f) => f,
                    Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                        return None;
                    }
                    Err(e) => return Some(Err(e.into())),
                };
                let time_us = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_micros() as u64);
                let frame = match &frame {
                    CanAnyFrame::Normal(f) => convert(f, false),
                    CanAnyFrame::Remote(f) => convert(f, false),
                    CanAnyFrame::Fd(f) => convert(f, true),
                    CanAnyFrame::Error(_) => continue,
                };
                return Some(Ok(CanRecord { time_us, interface: self.interface.clone(), frame }));
            }
        }
    }
}
