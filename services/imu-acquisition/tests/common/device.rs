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
    let cfg_path = dir.join("pipeline.toml");
    let text = format!("prefix = \"{}\"\nmode = \"lossless\"\n\n[imu]\n{}", super::prefix(test), imu_section(&path));
    std::fs::write(&cfg_path, text).unwrap();
    let cfg = kinefuse_pipeline::config::PipelineConfig::load(&cfg_path).unwrap();
    let probe = super::Probe::new(&cfg);
    let opts = kinefuse_imu_acquisition::Options {
        subscriber_timeout: Duration::from_secs(10),
        linger: Duration::from_secs(2),
        connect_grace: Duration::from_millis(100),
        verbose: false,
    };
    let runner = std::thread::spawn(move || kinefuse_imu_acquisition::run_with(&cfg, &opts, &|| false));
    let writer = play(master, bytes, Duration::from_millis(500), Duration::from_millis(500));
    let r = probe.receive(|_| {}, || runner.is_finished());
    writer.join().unwrap();
    let stats = runner.join().unwrap().unwrap();
    drop(slave);
    (r, stats, path)
}
