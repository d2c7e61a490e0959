//! Latency benchmark of the live pipeline (see docs/performance.md):
//!
//! * **bare**: an iceoryx2 publisher → subscriber pair of `ImuSample`s with the pipeline's notify/wait
//!   wake-up, in two threads: the transport floor of this machine;
//! * **kinefuse**: KUKA T1 IMU rows (6 IMUs each) published at the same rate into the real estimator
//!   (`kinefuse_estimator_service::run`, live mode), estimates received by a third thread. Latency = estimate
//!   received − newest input published; compute = the filter step's own time (in the message); transport =
//!   latency − compute.
//!
//! `kinefuse-latency [--rates 100,1000] [--seconds 5] [--tcma data/tcma]` (from the repository root)
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use clap::Parser;
use kinefuse_msgs::{ImuSample, Name, SCHEMA_VERSION, StateEstimate, StreamEvent, monotonic_ns, stream_event, topic};
use kinefuse_pipeline::bus::Bus;
use kinefuse_pipeline::config::{Mode, PipelineConfig};

#[derive(Parser)]
struct Args {
    /// Publication rates, Hz.
    #[arg(long, value_delimiter = ',', default_value = "100,1000")]
    rates: Vec<f64>,
    /// Seconds per measurement.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// The TCMA dataset folder (default: the bundled copy, relative to the repository root).
    #[arg(long, default_value = "data/tcma")]
    tcma: PathBuf,
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((p / 100.0) * (v.len() - 1) as f64).round() as usize]
}

fn sleep_until(t: Instant) {
    let now = Instant::now();
    if t > now {
        std::thread::sleep(t - now);
    }
}

fn bare(prefix: &str, rate: f64, n: usize) -> Vec<f64> {
    let lat = Arc::new(Mutex::new(Vec::with_capacity(n)));
    let ready = Arc::new(AtomicBool::new(false));
    let (l2, r2, p2) = (Arc::clone(&lat), Arc::clone(&ready), prefix.to_string());
    let sub = std::thread::spawn(move || {
        let bus = Bus::open("lat-bare-sub", &p2, Mode::Live, 1024).unwrap();
        let s = bus.subscriber::<ImuSample>("bare").unwrap();
        r2.store(true, Ordering::SeqCst);
        let mut got = 0;
        while got < n {
            bus.wait(Duration::from_millis(200)).unwrap();
            while let Some(m) = s.receive().unwrap() {
                l2.lock().unwrap().push((monotonic_ns() - m.host_receive_ns) as f64 / 1e3);
                got += 1;
            }
        }
    });
    let bus = Bus::open("lat-bare-pub", prefix, Mode::Live, 1024).unwrap();
    let p = bus.publisher::<ImuSample>("bare").unwrap();
    while !ready.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(50));
    let start = Instant::now();
    for k in 0..n {
        sleep_until(start + Duration::from_secs_f64(k as f64 / rate));
        let mut m = sample(k as u64, k as f64 / rate, "bare", [0.0; 3], [0.0; 3]);
        m.host_receive_ns = monotonic_ns();
        p.send_copy(m).unwrap();
        bus.notify();
    }
    sub.join().unwrap();
    Arc::try_unwrap(lat).unwrap().into_inner().unwrap()
}

fn sample(seq: u64, t: f64, name: &str, g: [f64; 3], a: [f64; 3]) -> ImuSample {
    ImuSample {
        schema_version: SCHEMA_VERSION,
        status: 0,
        sequence: seq,
        epoch: seq,
        time_s: t,
        device_time_ns: (t * 1e9) as i64,
        host_receive_ns: 0,
        sensor: Name::new(name).unwrap(),
        gyro_radps: g,
        specific_force_mps2: a,
    }
}

fn kinefuse(prefix: &str, rate: f64, n: usize, tcma: &std::path::Path) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap();
    let text = format!(
        "prefix = \"{prefix}\"\nmode = \"live\"\n[estimator]\nconfig = \"{}\"\ntruth = [\"{}\"]\n",
        repo.join("config/tcma/kuka-imu.toml").display(),
        tcma.join("trials/kuka_T1/encoders.csv").canonicalize().unwrap().display()
    );
    let pcfg = PipelineConfig::parse(&text, &repo.join("bench.toml")).unwrap();
    let est = std::thread::spawn(move || kinefuse_estimator_service::run(&pcfg, &|| false).unwrap());
    let out = Arc::new(Mutex::new((Vec::new(), Vec::new(), Vec::new())));
    let ready = Arc::new(AtomicBool::new(false));
    let (o2, r2, p2) = (Arc::clone(&out), Arc::clone(&ready), prefix.to_string());
    let rx = std::thread::spawn(move || {
        let bus = Bus::open("lat-est-sub", &p2, Mode::Live, 1024).unwrap();
        let s = bus.subscriber::<StateEstimate>(topic::ESTIMATE).unwrap();
        let ev = bus.subscriber::<StreamEvent>(topic::EVENTS).unwrap();
        r2.store(true, Ordering::SeqCst);
        loop {
            bus.wait(Duration::from_millis(200)).unwrap();
            while let Some(m) = s.receive().unwrap() {
                let total = (monotonic_ns() - m.input_host_receive_ns) as f64 / 1e3;
                let compute = m.compute_ns as f64 / 1e3;
                let mut o = o2.lock().unwrap();
                o.0.push(total);
                o.1.push(compute);
                o.2.push(total - compute);
            }
            let mut done = false;
            while let Some(e) = ev.receive().unwrap() {
                done |= e.kind == stream_event::END_OF_STREAM && e.stream.as_str() == topic::ESTIMATE;
            }
            if done {
                break;
            }
        }
    });
    let rec = kinefuse_io::read_imu_csv(&tcma.join("trials/kuka_T1/imu.csv")).unwrap();
    let bus = Bus::open("lat-est-pub", prefix, Mode::Live, 1024).unwrap();
    let p = bus.publisher::<ImuSample>(topic::IMU).unwrap();
    let evp = bus.publisher::<StreamEvent>(topic::EVENTS).unwrap();
    while !ready.load(Ordering::SeqCst) || bus.subscriber_count::<ImuSample>(topic::IMU) < 1 {
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(100));
    let start = Instant::now();
    let mut seq = 0;
    let rows = n.min(rec.n_samples());
    for k in 0..rows {
        sleep_until(start + Duration::from_secs_f64(k as f64 / rate));
        for ch in &rec.imus {
            let mut m = sample(seq, rec.time_s[k], &ch.name, ch.gyro_radps[k], ch.accel_mps2[k]);
            m.epoch = k as u64;
            m.host_receive_ns = monotonic_ns();
            p.send_copy(m).unwrap();
            seq += 1;
        }
        bus.notify();
    }
    let e = StreamEvent::end_of_stream(topic::IMU, seq);
    evp.send_copy(e).unwrap();
    bus.notify();
    est.join().unwrap();
    rx.join().unwrap();
    Arc::try_unwrap(out).unwrap().into_inner().unwrap()
}

fn main() {
    let a = Args::parse();
    println!("| case | rate | samples | p50 µs | p99 µs | compute p50 / p99 µs | transport p50 / p99 µs |");
    println!("|---|---|---|---|---|---|---|");
    for &rate in &a.rates {
        let n = (rate * a.seconds) as usize;
        let prefix = format!("kinefuse/latency-{}-{}", std::process::id(), rate as u64);
        let mut b = bare(&prefix, rate, n);
        println!(
            "| bare iceoryx2 pair | {rate} Hz | {} | {:.1} | {:.1} | - | - |",
            b.len(),
            percentile(&mut b, 50.0),
            percentile(&mut b, 99.0)
        );
        let (mut tot, mut comp, mut tr) = kinefuse(&prefix, rate, n, &a.tcma);
        println!(
            "| kinefuse KUKA IMU-only | {rate} Hz | {} | {:.1} | {:.1} | {:.1} / {:.1} | {:.1} / {:.1} |",
            tot.len(),
            percentile(&mut tot, 50.0),
            percentile(&mut tot, 99.0),
            percentile(&mut comp, 50.0),
            percentile(&mut comp, 99.0),
            percentile(&mut tr, 50.0),
            percentile(&mut tr, 99.0)
        );
    }
}
