//! `kinefuse-soak-probe --pipeline <pipeline.toml> --out <latency.csv>`: the soak test's latency meter
//! (scripts/soak.sh). Subscribes to `<prefix>/estimate` (one more consumer beside the recorder) and, per
//! minute of wall clock from its first estimate, writes one CSV row with percentiles of
//!
//! * `total` = received here − `input_host_receive_ns` (the newest input of the step: published by the
//!   producer → estimate received by a consumer),
//! * `publish` = `host_publish_ns` − `input_host_receive_ns` (inside the estimator: waiting + assembly + step),
//! * `compute` = `compute_ns` (the filter step alone),
//!
//! plus the count of estimates, of sequence gaps and of estimates with status bits ≥ 16 set (pipeline
//! faults). Memory is constant (the per-minute buffers are reused). Ends on the estimator's
//! END_OF_STREAM or on SIGINT/SIGTERM.

use std::io::Write as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use kinefuse_msgs::{StateEstimate, StreamEvent, monotonic_ns, stream_event, topic};
use kinefuse_pipeline::bus::Bus;
use kinefuse_pipeline::config::PipelineConfig;

#[derive(Default)]
struct Minute {
    total_us: Vec<f64>,
    publish_us: Vec<f64>,
    compute_us: Vec<f64>,
    gaps: u64,
    faults: u64,
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let i = ((p / 100.0) * (v.len() - 1) as f64).round() as usize;
    v[i.min(v.len() - 1)]
}

impl Minute {
    fn flush(&mut self, index: usize, out: &mut impl std::io::Write) -> std::io::Result<()> {
        let n = self.total_us.len();
        let (t, p, c) = (&mut self.total_us, &mut self.publish_us, &mut self.compute_us);
        writeln!(
            out,
            "{index},{n},{:.0},{:.0},{:.0},{:.0},{:.0},{:.0},{:.0},{:.0},{:.0},{:.0},{},{}",
            pct(t, 50.0),
            pct(t, 99.0),
            pct(t, 99.9),
            pct(t, 100.0),
            pct(p, 50.0),
            pct(p, 99.0),
            pct(p, 100.0),
            pct(c, 50.0),
            pct(c, 99.0),
            pct(c, 100.0),
            self.gaps,
            self.faults
        )?;
        out.flush()?;
        t.clear();
        p.clear();
        c.clear();
        (self.gaps, self.faults) = (0, 0);
        Ok(())
    }
}

fn main() -> anyhow::Result<()> {
    kinefuse_pipeline::log::init_service("kinefuse-soak-probe", kinefuse_pipeline::log::LogArgs::default());
    let mut pipeline = None;
    let mut out = PathBuf::from("latency.csv");
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--pipeline" => pipeline = args.next().map(PathBuf::from),
            "--out" => out = args.next().context("--out FILE")?.into(),
            _ => bail!("unknown argument {a} (--pipeline FILE --out FILE)"),
        }
    }
    let cfg = PipelineConfig::load(&pipeline.context("--pipeline FILE is required")?)?;
    let bus = Bus::open("kinefuse-soak-probe", &cfg.prefix, cfg.mode, cfg.buffer)?;
    let estimates = bus.subscriber::<StateEstimate>(topic::ESTIMATE)?;
    let events = bus.subscriber::<StreamEvent>(topic::EVENTS)?;
    let mut file = std::io::BufWriter::new(std::fs::File::create(&out).with_context(|| out.display().to_string())?);
    writeln!(
        file,
        "minute,estimates,total_p50_us,total_p99_us,total_p999_us,total_max_us,publish_p50_us,publish_p99_us,\
         publish_max_us,compute_p50_us,compute_p99_us,compute_max_us,sequence_gaps,fault_status"
    )?;
    file.flush()?;
    let mut minute = Minute::default();
    let (mut index, mut start, mut last_seq, mut count) = (0usize, None::<Instant>, None::<u64>, 0u64);
    let mut ended = false;
    while !ended {
        if !bus.wait(Duration::from_millis(100))? {
            break; // SIGINT / SIGTERM
        }
        while let Some(s) = estimates.receive().map_err(|e| anyhow::anyhow!("receive estimate: {e:?}"))? {
            let now = monotonic_ns();
            let e = *s.payload();
            let t0 = *start.get_or_insert_with(Instant::now);
            while t0.elapsed() >= Duration::from_secs(60 * (index as u64 + 1)) {
                minute.flush(index, &mut file)?;
                index += 1;
            }
            if last_seq.is_some_and(|l| e.sequence != l + 1) {
                minute.gaps += 1;
            }
            last_seq = Some(e.sequence);
            if e.status >> 16 != 0 {
                minute.faults += 1;
            }
            minute.total_us.push((now - e.input_host_receive_ns) as f64 * 1e-3);
            minute.publish_us.push((e.host_publish_ns - e.input_host_receive_ns) as f64 * 1e-3);
            minute.compute_us.push(e.compute_ns as f64 * 1e-3);
            count += 1;
        }
        while let Some(ev) = events.receive().map_err(|e| anyhow::anyhow!("receive event: {e:?}"))? {
            let ev = ev.payload();
            ended |= ev.kind == stream_event::END_OF_STREAM && ev.stream.as_str() == topic::ESTIMATE;
        }
    }
    if !minute.total_us.is_empty() {
        minute.flush(index, &mut file)?;
    }
    tracing::info!("{count} estimates, {} minute rows in {}", index + 1, out.display());
    Ok(())
}
