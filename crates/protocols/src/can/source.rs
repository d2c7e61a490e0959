//! Frame sources: the [`CanSource`] trait and a candump-log reader (a file, or a live `candump -L` stream on a
//! pipe). The live SocketCAN reader is [`super::socket`] (Linux).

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
