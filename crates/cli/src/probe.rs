//! `kinefuse link-probe`: one-way latency and loss of a pipeline's transport, on a topic of its own
//! (`<prefix>/probe`), for scripts/two_hosts.sh and docs/performance.md. The sender publishes `ImuSample`s
//! stamped with the pipeline clock at a fixed rate (first a second of warm-up the receiver ignores, while
//! the tunnel discovers the topic); the receiver takes arrival − stamp per sample. On one host that is
//! iceoryx2 alone; with the sender on one host and the receiver on another, the tunnel between them.

use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use kinefuse_msgs::{ImuSample, Name, SCHEMA_VERSION, monotonic_ns};
use kinefuse_pipeline::bus::Bus;
use kinefuse_pipeline::config::PipelineConfig;

const TOPIC: &str = "probe";
/// `status` of the warm-up samples.
const WARM_UP: u32 = 1 << 31;

fn sample(sequence: u64, status: u32) -> ImuSample {
    ImuSample {
        schema_version: SCHEMA_VERSION,
        status,
        sequence,
        epoch: sequence,
        time_s: 0.0,
        device_time_ns: 0,
        host_receive_ns: monotonic_ns(),
        sensor: Name::new("probe").unwrap_or(Name::EMPTY),
        gyro_radps: [0.0; 3],
        specific_force_mps2: [0.0; 3],
    }
}

/// Publishes a second of warm-up, then `count` samples at `rate_hz`.
pub fn send(cfg: &PipelineConfig, rate_hz: f64, count: u64) -> Result<()> {
    if !(rate_hz > 0.0 && rate_hz <= 100_000.0) {
        bail!("--rate {rate_hz}: give a rate in (0, 100000] Hz");
    }
    let bus = Bus::open("kinefuse-link-probe-tx", &cfg.prefix, cfg.mode, cfg.buffer)?;
    let publisher = bus.publisher::<ImuSample>(TOPIC)?;
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let warm_up = rate_hz.ceil() as u64;
    let start = Instant::now();
    for k in 0..warm_up + count {
        let due = start + period.mul_f64(k as f64);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let (sequence, status) = if k < warm_up { (k, WARM_UP) } else { (k - warm_up, 0) };
        publisher.send_copy(sample(sequence, status)).map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
        bus.notify();
    }
    // Let the last samples leave before the publisher goes.
    std::thread::sleep(Duration::from_millis(500));
    Ok(())
}

/// Receives until the `count`th measured sample or `timeout` without one; prints one line.
pub fn receive(cfg: &PipelineConfig, count: u64, timeout: Duration) -> Result<()> {
    let bus = Bus::open("kinefuse-link-probe-rx", &cfg.prefix, cfg.mode, cfg.buffer)?;
    let subscriber = bus.subscriber::<ImuSample>(TOPIC)?;
    let mut latency_us: Vec<f64> = Vec::with_capacity(count as usize);
    let mut last = Instant::now();
    let mut done = false;
    while !done && last.elapsed() < timeout {
        if !bus.wait(Duration::from_millis(10))? {
            break;
        }
        while let Some(s) = subscriber.receive().map_err(|e| anyhow::anyhow!("receive: {e:?}"))? {
            let now = monotonic_ns();
            last = Instant::now();
            if s.status & WARM_UP == 0 {
                latency_us.push((now - s.host_receive_ns) as f64 * 1e-3);
                done |= s.sequence + 1 >= count;
            }
        }
    }
    latency_us.sort_by(f64::total_cmp);
    let q = |p: f64| latency_us.get(((latency_us.len().saturating_sub(1)) as f64 * p).round() as usize).copied();
    let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.0}"));
    println!(
        "received {} of {count}, lost {}, latency p50 {} us, p99 {} us",
        latency_us.len(),
        count.saturating_sub(latency_us.len() as u64),
        f(q(0.5)),
        f(q(0.99))
    );
    Ok(())
}
