//! A streaming framer shared by the binary protocols.
//!
//! Feed it byte chunks of any size with [`StreamFramer::push`], take complete frames out with
//! [`StreamFramer::next_frame`] (or iterate), and call [`StreamFramer::finish`] at the end of the input.
//! Garbage is skipped by searching for the next preamble byte; a frame whose checksum fails costs only
//! that frame (the search restarts one byte after its preamble, so a good frame hidden inside a cut-off
//! one is still found). The internal buffer never holds more than a few maximum-size frames.

use std::collections::VecDeque;

use crate::frame::DecodeStats;

/// What a [`FrameFormat`] found at the start of a buffer that begins with its preamble.
#[derive(Debug)]
pub enum Parsed<F> {
    /// A complete frame of `len` bytes with a valid checksum.
    Frame {
        /// The decoded frame.
        frame: F,
        /// Bytes it occupied, preamble and checksum included.
        len: usize,
    },
    /// More bytes are needed to decide.
    Incomplete,
    /// The header cannot start a frame (impossible length, unknown layout): this preamble is garbage.
    BadHeader,
    /// A complete candidate of `len` bytes whose checksum does not match.
    BadChecksum {
        /// Bytes the candidate claimed.
        len: usize,
    },
}

/// A binary frame layout the [`StreamFramer`] can synchronise on.
pub trait FrameFormat {
    /// The owned frame handed out by the framer.
    type Frame;
    /// First byte of every frame.
    const PREAMBLE: u8;
    /// Largest frame the format allows, in bytes (bounds the framer's buffer).
    const MAX_FRAME_LEN: usize;
    /// Looks at `buf`, which starts with [`Self::PREAMBLE`].
    fn parse(buf: &[u8]) -> Parsed<Self::Frame>;
}

/// Streaming framer for one [`FrameFormat`]; see the module documentation.
#[derive(Debug)]
pub struct StreamFramer<P: FrameFormat> {
    buf: Vec<u8>,
    start: usize,
    out: VecDeque<P::Frame>,
    stats: DecodeStats,
    in_garbage: bool,
}

impl<P: FrameFormat> Default for StreamFramer<P> {
    fn default() -> Self {
        Self::new()
    }
}

impl<P: FrameFormat> StreamFramer<P> {
    /// An empty framer.
    #[must_use]
    pub fn new() -> Self {
        Self { buf: Vec::new(), start: 0, out: VecDeque::new(), stats: DecodeStats::default(), in_garbage: false }
    }

    /// Framing statistics so far; `frames` counts valid frames (of any message type).
    #[must_use]
    pub fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// Bytes currently held waiting for the rest of a frame.
    #[must_use]
    pub fn buffered_len(&self) -> usize {
        self.buf.len() - self.start
    }

    /// Appends received bytes and frames as much as possible.
    pub fn push(&mut self, data: &[u8]) {
        for piece in data.chunks(P::MAX_FRAME_LEN.max(1)) {
            self.buf.extend_from_slice(piece);
            self.process(false);
        }
    }

    /// Declares the end of the input: a frame still incomplete is counted as truncated, and any complete
    /// frames behind it are recovered.
    pub fn finish(&mut self) {
        self.process(true);
    }

    /// The next complete frame, if any.
    pub fn next_frame(&mut self) -> Option<P::Frame> {
        self.out.pop_front()
    }

    fn skip(&mut self, n: usize, garbage: bool) {
        self.start += n;
        if garbage {
            self.stats.bytes_skipped += n as u64;
            if !self.in_garbage {
                self.stats.resyncs += 1;
                self.in_garbage = true;
            }
        }
    }

    fn process(&mut self, eof: bool) {
        loop {
            let view = &self.buf[self.start..];
            if view.is_empty() {
                break;
            }
            if view[0] != P::PREAMBLE {
                let n = view.iter().position(|&b| b == P::PREAMBLE).unwrap_or(view.len());
                self.skip(n, true);
                continue;
            }
            match P::parse(view) {
                Parsed::Frame { frame, len } => {
                    self.out.push_back(frame);
                    self.stats.frames += 1;
                    self.in_garbage = false;
                    self.start += len.max(1);
                }
                Parsed::Incomplete if !eof => break,
                Parsed::Incomplete => {
                    // End of input inside a frame: it is truncated; look for frames behind its preamble.
                    self.stats.truncated += 1;
                    self.start += 1;
                    self.in_garbage = true;
                }
                Parsed::BadHeader => self.skip(1, true),
                Parsed::BadChecksum { len } => match Self::inner_frame_start(view, len, eof) {
                    InnerScan::Found(i) => {
                        // A valid frame starts inside the candidate: the candidate was cut short by it.
                        self.stats.truncated += 1;
                        self.start += i;
                        self.in_garbage = false;
                    }
                    InnerScan::Undecided => break,
                    InnerScan::None => {
                        self.stats.bad_checksums += 1;
                        self.start += 1;
                        self.stats.resyncs += 1;
                        self.in_garbage = true;
                    }
                },
            }
        }
        if self.start > 0 && (self.start >= self.buf.len() || self.start > 4 * P::MAX_FRAME_LEN) {
            self.buf.drain(..self.start.min(self.buf.len()));
            self.start = 0;
        }
    }

    fn inner_frame_start(view: &[u8], len: usize, eof: bool) -> InnerScan {
        let mut undecided = false;
        for i in 1..len.min(view.len()) {
            if view[i] != P::PREAMBLE {
                continue;
            }
            match P::parse(&view[i..]) {
                Parsed::Frame { .. } => return if undecided { InnerScan::Undecided } else { InnerScan::Found(i) },
                Parsed::Incomplete if !eof => undecided = true,
                _ => {}
            }
        }
        if undecided { InnerScan::Undecided } else { InnerScan::None }
    }
}

enum InnerScan {
    Found(usize),
    Undecided,
    None,
}

impl<P: FrameFormat> Iterator for StreamFramer<P> {
    type Item = P::Frame;
    fn next(&mut self) -> Option<P::Frame> {
        self.next_frame()
    }
}
