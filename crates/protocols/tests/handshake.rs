//! The Xbus configuration handshake against an in-memory device.

use std::collections::VecDeque;
use std::io::{Read, Write};

use kinefuse_protocols::xbus::{self, Handshake, HandshakeAction, HandshakeError, run_handshake};

/// A fake MTi: acks each complete command it receives (MID + 1), optionally streaming data in between,
/// ignoring the first `drop_first` commands, or answering one MID with an Error.
struct FakeDevice {
    rx: Vec<u8>,
    tx: VecDeque<u8>,
    received: Vec<u8>,
    drop_first: usize,
    error_on: Option<u8>,
    silent: bool,
}

impl FakeDevice {
    fn new() -> Self {
        Self { rx: Vec::new(), tx: VecDeque::new(), received: Vec::new(), drop_first: 0, error_on: None, silent: false }
    }
}

impl Write for FakeDevice {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.rx.extend_from_slice(buf);
        while let Ok((f, n)) = xbus::parse_frame(&self.rx) {
            let mid = f.mid;
            self.received.push(mid);
            self.rx.drain(..n);
            // Some MTData2 noise first, as a device still measuring would send.
            self.tx.extend(xbus::build_message(0x36, &[0x10, 0x20, 0x02, 0x00, 0x07]));
            if self.silent {
                continue;
            }
            if self.drop_first > 0 {
                self.drop_first -= 1;
                continue;
            }
            if Some(mid) == self.error_on {
                self.tx.extend(xbus::build_message(0x42, &[0x04]));
            } else {
                self.tx.extend(xbus::build_message(mid + 1, &[]));
            }
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Read for FakeDevice {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        // Dribble the bytes out three at a time to exercise reassembly.
        let n = buf.len().min(self.tx.len()).min(3);
        for b in buf.iter_mut().take(n) {
            *b = self.tx.pop_front().unwrap_or(0);
        }
        Ok(n)
    }
}

#[test]
fn configure_sequence_is_acknowledged() {
    let mut dev = FakeDevice::new();
    run_handshake(&mut dev, Handshake::configure(&[(0x1020, 0xFFFF), (0x8020, 100)], 200, 1)).expect("handshake");
    assert_eq!(dev.received, [0x30, 0xC0, 0x10]);
}

#[test]
fn lost_ack_is_retried() {
    let mut hs = Handshake::configure(&[(0x4020, 100)], 100, 3);
    // Drive by hand with a fake clock: first attempt unanswered, retry at t=100 ms is acked.
    assert_eq!(hs.poll(0).expect("ok"), HandshakeAction::Send(xbus::go_to_config()));
    assert_eq!(hs.poll(50).expect("ok"), HandshakeAction::Wait);
    assert_eq!(hs.poll(100).expect("ok"), HandshakeAction::Send(xbus::go_to_config()));
    hs.on_bytes(&xbus::build_message(0x31, &[])[..3]);
    assert_eq!(hs.step(), 0, "half an ack is not an ack");
    hs.on_bytes(&xbus::build_message(0x31, &[])[3..]);
    assert_eq!(hs.step(), 1);
    assert!(matches!(hs.poll(101).expect("ok"), HandshakeAction::Send(m) if m[2] == 0xC0));
}

#[test]
fn silent_device_times_out_with_step_and_mid() {
    let mut hs = Handshake::configure(&[], 10, 2);
    assert!(matches!(hs.poll(0), Ok(HandshakeAction::Send(_))));
    assert!(matches!(hs.poll(10), Ok(HandshakeAction::Send(_))));
    let e = hs.poll(20).expect_err("timeout");
    assert!(matches!(e, HandshakeError::Timeout { step: 0, expected_mid: 0x31, attempts: 2, .. }));
    assert!(e.to_string().contains("0x31"));
    let mut dev = FakeDevice::new();
    dev.silent = true;
    assert!(run_handshake(&mut dev, Handshake::configure(&[], 5, 1)).is_err());
}

#[test]
fn device_error_is_reported() {
    let mut dev = FakeDevice::new();
    dev.error_on = Some(0xC0);
    let e = run_handshake(&mut dev, Handshake::configure(&[(0x4020, 100)], 200, 1)).expect_err("error");
    assert!(matches!(e, HandshakeError::DeviceError { step: 1, code: 0x04 }), "{e}");
    let mut dev = FakeDevice::new();
    dev.drop_first = 1;
    run_handshake(&mut dev, Handshake::configure(&[], 20, 2)).expect("retry succeeds");
}
