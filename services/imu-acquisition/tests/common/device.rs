//! Fake devices for the serial and CAN tests: rows of the bundled recording, Xsens MTData2 frames, and a
//! writer that plays bytes into a pseudo-terminal master in uneven chunks.
#![allow(clippy::unwrap_used, dead_code)]

use std::io::Write;
use std::time::Duration;

use serialport::{SerialPort, TTYPort};

/// One row of the recording for one IMU: time (s), gyro (rad/s), specific force (m/s²).
#[derive(Clone, Copy, Debug)]
pub struct Row {
    pub t: f64,
    pub g: [f64; 3],
    pub a: [f64; 3],
}

/// The first `n` rows of `imu` in the bundled recording.
pub fn rows(imu: &str, n: usize) -> Vec<Row> {
    let text = std::fs::read_to_string(super::bundled("imu.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| h.trim() == name).unwrap();
    let t = col("time_s");
    let g = ["gx", "gy", "gz"].map(|c| col(&format!("{imu}_{c}")));
    let a = ["ax", "ay", "az"].map(|c| col(&format!("{imu}_{c}")));
    lines
        .take(n)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.trim().parse().unwrap()).collect();
            Row { t: v[t], g: g.map(|i| v[i]), a: a.map(|i| v[i]) }
        })
        .collect()
}

/// SampleTimeFine ticks (10 kHz) of a time.
pub fn stf(t: f64) -> u32 {
    (t * 1e4).round() as u32
}

fn item(out: &mut Vec<u8>, xdi: u16, data: &[u8]) {
    out.extend_from_slice(&xdi.to_be_bytes());
    out.push(data.len() as u8);
    out.extend_from_slice(data);
}

fn f32s(v: [f64; 3]) -> Vec<u8> {
    v.iter().flat_map(|x| (*x as f32).to_be_bytes()).collect()
}

/// An MTData2 frame: PacketCounter, SampleTimeFine, Acceleration (f32), RateOfTurn (f32), checksum.
pub fn xbus_frame(counter: u16, t: f64, g: [f64; 3], a: [f64; 3]) -> Vec<u8> {
    let mut p = Vec::new();
    item(&mut p, 0x1020, &counter.to_be_bytes());
    item(&mut p, 0x1060, &stf(t).to_be_bytes());
    item(&mut p, 0x4020, &f32s(a));
    item(&mut p, 0x8020, &f32s(g));
    let mut f = vec![0xFA, 0xFF, 0x36, p.len() as u8];
    f.extend_from_slice(&p);
    let sum = f[1..].iter().fold(0u8, |s, &b| s.wrapping_add(b));
    f.push(0u8.wrapping_sub(sum));
    f
}

/// Writes `bytes` to the master after `start_after` in uneven chunks (frames split across writes), then
/// waits `hold` before closing it (the slave reads a hang-up once the master is gone).
pub fn play(mut master: TTYPort, bytes: Vec<u8>, start_after: Duration, hold: Duration) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        master.set_timeout(Duration::from_secs(2)).unwrap();
        std::thread::sleep(start_after);
        let sizes = [7usize, 61, 3, 130, 1, 45, 250];
        let mut at = 0;
        let mut k = 0;
        while at < bytes.len() {
            let n = sizes[k % sizes.len()].min(bytes.len() - at);
            master.write_all(&bytes[at..at + n]).unwrap();
            master.flush().unwrap();
            at += n;
            k += 1;
            if k % 5 == 0 {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        std::thread::sleep(hold);
        drop(master);
    })
}

/// Runs imu-acquisition (`run_with`, lossless, one subscriber) on a PTY pair: `imu_section(slave path)` is
/// the `[imu]` section's body, `files` are written beside the pipeline config first; a device plays `bytes`
/// into the master after 0.5 s. Returns what a probe subscriber received, the run's statistics and the
/// slave's path.
pub fn run_over_pty(
    test: &str,
    imu_section: impl Fn(&str) -> String,
    files: &[(&str, &str)],
    bytes: Vec<u8>,
) -> (super::Received, kinefuse_imu_acquisition::RunStats, String) {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let path = slave.name().unwrap();
    let dir = super::scratch(test);
    for (name, text) in files {
        std::fs::write(dir.join(name), text).unwrap();
    }
    let text = format!("prefix = \"{}\"\nmode = \"lossless\"\n\n[imu]\n{}", super::prefix(test), imu_section(&path));
    let (_, cfg) = super::load_config(&dir, &text);
    let probe = super::subscribe(&cfg);
    let opts = super::device_options(Duration::from_secs(10));
    let runner = std::thread::spawn(move || kinefuse_imu_acquisition::run_with(&cfg, &opts, &|| false));
    let writer = play(master, bytes, Duration::from_millis(500), Duration::from_millis(500));
    let r = probe.receive(|_| {}, || runner.is_finished());
    writer.join().unwrap();
    let stats = runner.join().unwrap().unwrap();
    drop(slave);
    (r, stats, path)
}

/// Upper-case hex digits of bytes (candump data).
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02X}")).collect()
}

/// Three values as big-endian i16 of `lsb` each (Xsens CAN RateOfTurn / Acceleration), rounded and clamped.
pub fn i16s(v: [f64; 3], lsb: f64) -> Vec<u8> {
    v.iter().flat_map(|x| ((x / lsb).round().clamp(-32768.0, 32767.0) as i16).to_be_bytes()).collect()
}

/// The shipped capture: `data/can/pendulum_T1_xsens_can.log`.
pub fn shipped_capture() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/can/pendulum_T1_xsens_can.log")
}

/// The IMUs of the shipped capture with their CAN id bases, in node order.
pub const CAPTURE_NODES: [(&str, u32); 4] =
    [("imu_upper", 0x000), ("imu_middle", 0x100), ("imu_lower", 0x200), ("imu_static", 0x300)];

/// The bundled recording as four Xsens MTi CAN nodes in `candump -L` format (how the shipped capture is
/// made): per row and node (id bases of [`CAPTURE_NODES`]) SampleTime 0x005 (SampleTimeFine of the row's
/// time), GroupCounter 0x006 (the row index), StatusWord 0x011, RateOfTurn 0x032 (2⁻⁹ rad/s) and
/// Acceleration 0x034 (2⁻⁸ m/s²); the nodes follow each other by 0.6 ms, the frames of a group by 0.13 ms
/// (1 Mbit/s), on receive times from 1 700 000 000 s.
pub fn xsens_can_capture(rec: &kinefuse_io::ImuRecording) -> String {
    use std::fmt::Write as _;
    let mut s = String::from(
        "# kinefuse test capture: data/tcma/trials/pendulum_T1/imu.csv as four Xsens MTi CAN nodes (id bases \
         0x000 imu_upper, 0x100 imu_middle, 0x200 imu_lower, 0x300 imu_static), candump -L format\n",
    );
    for (i, &t) in rec.time_s.iter().enumerate() {
        for (k, (name, base)) in CAPTURE_NODES.iter().enumerate() {
            let imu = rec.imus.iter().find(|m| m.name == *name).unwrap();
            let frames: [(u32, Vec<u8>); 5] = [
                (0x005, stf(t).to_be_bytes().to_vec()),
                (0x006, (i as u16).to_be_bytes().to_vec()),
                (0x011, 3u32.to_be_bytes().to_vec()),
                (0x032, i16s(imu.gyro_radps[i], 2f64.powi(-9))),
                (0x034, i16s(imu.accel_mps2[i], 2f64.powi(-8))),
            ];
            for (m, (id, data)) in frames.iter().enumerate() {
                let us = 1_700_000_000_000_000 + (t * 1e6).round() as u64 + 600 * k as u64 + 130 * m as u64;
                writeln!(s, "({}.{:06}) can0 {:03X}#{}", us / 1_000_000, us % 1_000_000, base + id, hex(data)).unwrap();
            }
        }
    }
    s
}
