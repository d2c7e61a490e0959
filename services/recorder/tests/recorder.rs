//! End-to-end tests of the recorder and echo over real iceoryx2 services (unique prefix per test).
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use kinefuse_batch::output::{StateRow, states_table_from_rows};
use kinefuse_msgs::{
    ImuSample, JointSample, Marker, MarkerFrameHeader, Name, SCHEMA_VERSION, StateEstimate, StreamEvent, monotonic_ns,
    stream_event, topic,
};
use kinefuse_pipeline::bus::Bus;
use kinefuse_pipeline::config::{Mode, PipelineConfig};
use kinefuse_recorder::json::{ImuSampleJson, MarkerFrameJson, StateEstimateJson, StreamEventJson};
use kinefuse_recorder::stats::GapStats;
use kinefuse_recorder::{EchoEnd, EndReason, RecorderStats};
use kinefuse_test_support::repo_root;
use kinefuse_test_support::wait::wait_until;

const BUFFER: usize = 64;
const FLUSH_S: f64 = 0.05;

fn prefix(test: &str) -> String {
    kinefuse_test_support::prefix(&format!("recorder-{test}"))
}

fn out_dir(test: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("recorder-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A pipeline config anchored in `config/pipeline/` (so `pendulum-estimator.toml` resolves).
fn pipeline(prefix: &str, sections: &str) -> PipelineConfig {
    let text = format!("prefix = \"{prefix}\"\nmode = \"lossless\"\nbuffer = {BUFFER}\n{sections}");
    PipelineConfig::parse(&text, &repo_root().join("config/pipeline/recorder-test.toml")).unwrap()
}

const PRODUCERS: &str = "[imu]\nsource = \"replay\"\nfile = \"unused.csv\"\n\
                         [mocap]\nsource = \"replay\"\nfile = \"unused.trc\"\n\
                         [estimator]\nconfig = \"pendulum-estimator.toml\"\n";

struct Running {
    handle: JoinHandle<anyhow::Result<RecorderStats>>,
    stop: Arc<AtomicBool>,
    tid: std::sync::mpsc::Receiver<String>,
}

/// Starts `run` on its own thread (which creates the recorder's ports).
fn start(cfg: PipelineConfig, out: PathBuf) -> Running {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let (tx, tid) = std::sync::mpsc::channel();
    let handle = std::thread::spawn(move || {
        // "<pid>/task/<tid>", for the CPU time of this thread.
        let me = std::fs::read_link("/proc/thread-self").map(|p| p.display().to_string()).unwrap_or_default();
        let _ = tx.send(me);
        kinefuse_recorder::run(&cfg, &out, &|| s.load(Ordering::Relaxed))
    });
    Running { handle, stop, tid }
}

/// Joins a thread, failing (not hanging) when it has not ended within `timeout`.
fn join_within<T>(h: JoinHandle<T>, timeout: Duration, what: &str) -> T {
    assert!(wait_until(timeout, || h.is_finished()), "{what} still running after {timeout:?}");
    h.join().unwrap()
}

fn join(r: Running, timeout: Duration) -> RecorderStats {
    let finished = wait_until(timeout, || r.handle.is_finished());
    if !finished {
        r.stop.store(true, Ordering::Relaxed);
    }
    let stats = join_within(r.handle, Duration::from_secs(2), "the recorder (asked to stop)").unwrap();
    assert!(finished, "the recorder did not end by itself within {timeout:?} (ended by {:?})", stats.ended_by);
    stats
}

fn wait_for_subscribers(bus: &Bus, n: usize, topics: &[&str]) {
    for &t in topics {
        let ok = wait_until(Duration::from_secs(5), || {
            let c = match t {
                topic::IMU => bus.subscriber_count::<ImuSample>(t),
                topic::MOCAP => bus.slice_subscriber_count::<Marker, MarkerFrameHeader>(t),
                topic::JOINTS => bus.subscriber_count::<JointSample>(t),
                topic::ESTIMATE => bus.subscriber_count::<StateEstimate>(t),
                _ => bus.subscriber_count::<StreamEvent>(t),
            };
            c >= n
        });
        assert!(ok, "fewer than {n} subscribers on {t}");
    }
}

const SENSORS: [&str; 3] = ["imu_upper", "imu_middle", "imu_lower"];

fn imu(seq: u64) -> ImuSample {
    let k = seq as f64;
    let t = k / 128.0;
    ImuSample {
        schema_version: SCHEMA_VERSION,
        status: (seq % 3) as u32,
        sequence: seq,
        epoch: seq / 3,
        time_s: t,
        device_time_ns: (t * 1e9) as i64,
        host_receive_ns: monotonic_ns(),
        sensor: Name::new(SENSORS[(seq % 3) as usize]).unwrap(),
        gyro_radps: [0.1 * k, -1.0 / (k + 3.0), (k * 0.7).sin()],
        specific_force_mps2: [9.81 + 1e-9 * k, -0.003 * k, 1.0 / 3.0],
    }
}

fn frame(seq: u64) -> (MarkerFrameHeader, Vec<Marker>) {
    let k = seq as f64;
    let markers: Vec<Marker> = ["StaticO", "UpperO", "LowerO"]
        .iter()
        .enumerate()
        .map(|(i, n)| {
            // The middle marker is occluded in odd frames.
            let occluded = i == 1 && seq % 2 == 1;
            Marker {
                name: Name::new(n).unwrap(),
                position_m: if occluded { [f64::NAN; 3] } else { [0.1 * i as f64, 0.2 + 0.001 * k, -0.05 * k] },
                valid: u32::from(!occluded),
                reserved: 0,
            }
        })
        .collect();
    let h = MarkerFrameHeader {
        schema_version: SCHEMA_VERSION,
        n_markers: markers.len() as u32,
        sequence: seq,
        frame_number: 100 + seq,
        time_s: k / 100.0,
        host_receive_ns: monotonic_ns(),
    };
    (h, markers)
}

fn estimate(seq: u64) -> StateEstimate {
    let k = seq as f64;
    let mut e = StateEstimate::empty(3);
    e.sequence = seq;
    e.status = if seq == 2 { 1 } else { 8 };
    e.time_s = 0.1 + k * 0.0078125;
    e.input_host_receive_ns = monotonic_ns();
    e.host_publish_ns = e.input_host_receive_ns + 1000;
    e.compute_ns = 12_345 + seq as i64;
    e.rows = if seq == 2 { 0 } else { 57 };
    e.nis = if seq == 2 { f64::NAN } else { 50.0 + k / 7.0 };
    for j in 0..3 {
        let jf = j as f64;
        e.q_rad[j] = 0.01 * k + 0.1 * jf;
        e.qd_radps[j] = -0.2 * k + jf / 3.0;
        e.tau_nm[j] = 1e-3 * k * (jf + 1.0);
        e.sd_q_rad[j] = 1e-3 / (k + 1.0);
        e.sd_qd_radps[j] = 2e-3 + jf;
        e.sd_tau_nm[j] = if seq == 3 && j == 1 { f64::NAN } else { 0.5 + jf };
    }
    e
}

fn eos(stream: &str, last_sequence: u64, count: u64) -> StreamEvent {
    StreamEvent {
        schema_version: SCHEMA_VERSION,
        kind: stream_event::END_OF_STREAM,
        stream: Name::new(stream).unwrap(),
        last_sequence,
        count,
    }
}

fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

/// Messages of an MCAP prefix read leniently (no footer / end magic needed), stopping at the first error.
fn lenient_messages(bytes: &[u8]) -> (Vec<mcap::Message<'static>>, Option<String>) {
    let opts = mcap::sans_io::LinearReaderOptions::default().with_skip_end_magic(true);
    let mut out = Vec::new();
    for m in mcap::io::MessageReader::new_with_options(bytes, opts) {
        match m {
            Ok(m) => out.push(m),
            Err(e) => return (out, Some(e.to_string())),
        }
    }
    (out, None)
}

fn by_topic<'a>(msgs: &'a [mcap::Message<'a>]) -> BTreeMap<String, Vec<&'a mcap::Message<'a>>> {
    let mut m: BTreeMap<String, Vec<&mcap::Message<'_>>> = BTreeMap::new();
    for x in msgs {
        m.entry(x.channel.topic.clone()).or_default().push(x);
    }
    m
}

#[test]
fn records_topics_gaps_states_and_survives_a_cut() {
    let t_start = Instant::now();
    let prefix = prefix("full");
    let out = out_dir("full");
    let cfg = pipeline(&prefix, &format!("{PRODUCERS}[recorder]\nflush-interval-s = {FLUSH_S}\n"));
    // The estimator's joint order, from the same estimator config the recorder reads.
    let ecfg = kinefuse_config::load(repo_root().join("config/pipeline/pendulum-estimator.toml")).unwrap();
    let names = kinefuse_config::build(&ecfg, None).unwrap().joint_names;
    assert_eq!(names, ["q1", "q2", "q3"]);

    let t0 = monotonic_ns();
    // Publishers first: a subscriber attaches to the publishers that exist when it is created, so once
    // the recorder's subscribers are counted, lossless delivery holds from the first sample.
    let bus = Bus::open("recorder-test", &prefix, Mode::Lossless, BUFFER).unwrap();
    let imu_pub = bus.publisher::<ImuSample>(topic::IMU).unwrap();
    let mocap_pub = bus.slice_publisher::<Marker, MarkerFrameHeader>(topic::MOCAP, 8).unwrap();
    let est_pub = bus.publisher::<StateEstimate>(topic::ESTIMATE).unwrap();
    let ev_pub = bus.publisher::<StreamEvent>(topic::EVENTS).unwrap();
    let rec = start(cfg, out.clone());
    wait_for_subscribers(&bus, 1, &[topic::IMU, topic::MOCAP, topic::JOINTS, topic::ESTIMATE, topic::EVENTS]);

    // Phase 1: ten IMU samples, then the file must show them (flushed) while the recorder still runs.
    let mut sent_imu = Vec::new();
    for s in 0..10 {
        let m = imu(s);
        assert_eq!(imu_pub.loan_uninit().unwrap().write_payload(m).send().unwrap(), 1);
        sent_imu.push(m);
    }
    bus.notify();
    let mcap_path = out.join(kinefuse_recorder::MCAP_FILE);
    let copy_path = out.join("copy-mid-run.mcap");
    let t_copy = Instant::now();
    let mut copy_msgs = Vec::new();
    let seen = wait_until(Duration::from_secs(5), || {
        std::fs::copy(&mcap_path, &copy_path).unwrap();
        copy_msgs = lenient_messages(&std::fs::read(&copy_path).unwrap()).0;
        copy_msgs.len() >= 10
    });
    let copy_latency = t_copy.elapsed();
    assert!(seen, "the mid-run copy shows {} of 10 messages", copy_msgs.len());
    assert!(!rec.handle.is_finished());
    let copy = std::fs::read(&copy_path).unwrap();
    // It really is a cut file: no data end / footer, the strict reader fails on it ...
    assert!(mcap::MessageStream::new(&copy).unwrap().any(|m| m.is_err()), "copy is complete?");
    // ... and the lenient one reads exactly what was flushed, bit for bit.
    let (flushed, _) = lenient_messages(&copy);
    assert_eq!(flushed.len(), 10);
    for (m, s) in flushed.iter().zip(&sent_imu) {
        assert_eq!(m.channel.topic, "imu");
        let j: ImuSampleJson = serde_json::from_slice(&m.data).unwrap();
        assert_eq!(j.to_msg().unwrap(), *s);
    }

    // Phase 2: IMU 10..=19 without 13 and 14 (one gap), marker frames, estimates, then the ends.
    for s in (10..20).filter(|s| !(13..=14).contains(s)) {
        let m = imu(s);
        imu_pub.loan_uninit().unwrap().write_payload(m).send().unwrap();
        sent_imu.push(m);
    }
    let frames: Vec<_> = (0..4).map(frame).collect();
    for (h, mk) in &frames {
        let mut sample = mocap_pub.loan_slice_uninit(mk.len()).unwrap();
        *sample.user_header_mut() = *h;
        sample.write_from_slice(mk).send().unwrap();
    }
    let ests: Vec<StateEstimate> = (0..5).map(estimate).collect();
    for e in &ests {
        est_pub.loan_uninit().unwrap().write_payload(*e).send().unwrap();
    }
    bus.notify();
    for ev in [eos("imu", 19, 20), eos("mocap", 3, 4), eos("estimate", 4, 5)] {
        ev_pub.loan_uninit().unwrap().write_payload(ev).send().unwrap();
    }
    bus.notify();
    let stats = join(rec, Duration::from_secs(5));
    let t1 = monotonic_ns();

    // Summary.
    assert_eq!(stats.ended_by, EndReason::EndOfStream);
    assert_eq!(stats.expected_end_of_stream, ["imu", "mocap", "estimate"]);
    let imu_st = &stats.topics["imu"];
    assert_eq!(imu_st.count, 18);
    assert_eq!(imu_st.gaps, GapStats { jumps: 1, missing: 2, first_missing: Some(13), last_missing: Some(14) });
    assert_eq!((imu_st.first_sequence, imu_st.last_sequence), (Some(0), Some(19)));
    assert_eq!((imu_st.first_time_s, imu_st.last_time_s), (Some(0.0), Some(19.0 / 128.0)));
    assert_eq!((imu_st.missing_at_start, imu_st.missing_at_end, imu_st.publishers), (0, Some(0), 1));
    for (t, n) in [("mocap", 4), ("estimate", 5), ("events", 3), ("joints", 0)] {
        assert_eq!(stats.topics[t].count, n, "{t}");
        assert_eq!(stats.topics[t].gaps, GapStats::default(), "{t}");
    }
    assert_eq!(stats.topics["estimate"].last_time_s, Some(ests[4].time_s));
    assert!(stats.flushes >= 2, "{}", stats.flushes);
    assert!(stats.warnings.is_empty(), "{:?}", stats.warnings);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join(kinefuse_recorder::SUMMARY_JSON)).unwrap()).unwrap();
    assert_eq!(json, serde_json::to_value(&stats).unwrap());
    assert_eq!(json["topics"]["imu"]["gaps"]["first_missing"], 13);

    // The finished log: strictly readable, one channel per topic, counts, schemas, exact JSON.
    let bytes = std::fs::read(&mcap_path).unwrap();
    let all: Vec<mcap::Message<'_>> = mcap::MessageStream::new(&bytes).unwrap().map(Result::unwrap).collect();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let topics: BTreeMap<&str, &str> =
        summary.channels.values().map(|c| (c.topic.as_str(), c.schema.as_ref().unwrap().name.as_str())).collect();
    // The five pipeline topics, and (on by default with an estimator) the two Foxglove ones.
    assert_eq!(topics.len(), 7, "{topics:?}");
    assert_eq!(topics["imu"], "kinefuse::ImuSample/1");
    assert_eq!((topics["/tf"], topics["/joint_states"]), ("foxglove.FrameTransforms", "foxglove.JointStates"));
    for c in summary.channels.values() {
        assert_eq!(c.message_encoding, "json");
        let s = c.schema.as_ref().unwrap();
        assert_eq!(s.encoding, "jsonschema");
        if c.topic.starts_with('/') {
            assert_eq!(c.metadata["source"], format!("{prefix}/estimate"), "{}", c.topic);
            continue; // Foxglove's schemas (tests/foxglove.rs)
        }
        let schema: serde_json::Value = serde_json::from_slice(&s.data).unwrap();
        assert!(schema["properties"]["schema_version"].is_object(), "{}", c.topic);
        assert_eq!(c.metadata["service"], format!("{prefix}/{}", c.topic));
    }
    let grouped = by_topic(&all);
    let count = |t: &str| grouped.get(t).map_or(0, Vec::len);
    assert_eq!((count("imu"), count("mocap"), count("estimate"), count("events"), count("joints")), (18, 4, 5, 3, 0));
    assert_eq!((count("/tf"), count("/joint_states")), (5, 5));
    assert_eq!(summary.stats.as_ref().unwrap().message_count, 40);
    for (m, s) in grouped["imu"].iter().zip(&sent_imu) {
        let j: ImuSampleJson = serde_json::from_slice(&m.data).unwrap();
        assert_eq!(j.to_msg().unwrap(), *s);
        assert_eq!(m.publish_time, (s.time_s * 1e9).round() as u64);
        assert_eq!(m.sequence as u64, s.sequence);
        assert!(m.log_time >= t0 as u64 && m.log_time <= t1 as u64);
    }
    for (m, (h, mk)) in grouped["mocap"].iter().zip(&frames) {
        let j: MarkerFrameJson = serde_json::from_slice(&m.data).unwrap();
        let (h2, mk2) = j.to_msg().unwrap();
        assert_eq!(h2, *h);
        assert_eq!(mk2.len(), mk.len());
        for (a, b) in mk2.iter().zip(mk) {
            assert_eq!((a.name, a.valid, a.reserved), (b.name, b.valid, b.reserved));
            assert!((0..3).all(|i| same(a.position_m[i], b.position_m[i])));
        }
    }
    assert!(std::str::from_utf8(&grouped["mocap"][1].data).unwrap().contains("\"position_m\":[null,null,null]"));
    for (m, e) in grouped["estimate"].iter().zip(&ests) {
        let j: StateEstimateJson = serde_json::from_slice(&m.data).unwrap();
        assert_eq!(j.q_rad.len(), 3);
        let d = j.to_msg().unwrap();
        assert_eq!(
            (d.sequence, d.status, d.rows, d.n_joints, d.compute_ns),
            (e.sequence, e.status, e.rows, 3, e.compute_ns)
        );
        assert!(same(d.time_s, e.time_s) && same(d.nis, e.nis));
        for (a, b) in
            [(&d.q_rad, &e.q_rad), (&d.qd_radps, &e.qd_radps), (&d.tau_nm, &e.tau_nm), (&d.sd_tau_nm, &e.sd_tau_nm)]
        {
            assert!((0..3).all(|i| same(a[i], b[i])));
        }
    }
    let streams: Vec<String> =
        grouped["events"].iter().map(|m| serde_json::from_slice::<StreamEventJson>(&m.data).unwrap().stream).collect();
    assert_eq!(streams, ["imu", "mocap", "estimate"]);

    // states.csv is exactly what `kinefuse estimate` would write for these rows.
    let xs: Vec<Vec<f64>> = ests.iter().map(|e| [&e.q_rad[..3], &e.qd_radps[..3], &e.tau_nm[..3]].concat()).collect();
    let sds: Vec<Vec<f64>> =
        ests.iter().map(|e| [&e.sd_q_rad[..3], &e.sd_qd_radps[..3], &e.sd_tau_nm[..3]].concat()).collect();
    let rows: Vec<StateRow<'_>> = ests
        .iter()
        .enumerate()
        .map(|(k, e)| StateRow {
            t_s: e.time_s,
            x: &xs[k],
            sd: &sds[k],
            rows: e.rows as usize,
            nis: e.nis,
            status: e.status,
        })
        .collect();
    let csv = out.join(kinefuse_recorder::STATES_CSV);
    let want = states_table_from_rows(&names, &rows, &csv);
    let got = kinefuse_io::read_csv_table(&csv).unwrap();
    assert_eq!(got.names, want.names);
    assert_eq!(got.names[..4], ["time_s", "q_q1", "q_q2", "q_q3"]);
    assert_eq!(got.names[got.names.len() - 3..], ["rows", "nis", "status"]);
    assert_eq!(got.n_rows(), 5);
    for (a, b) in got.columns.iter().zip(&want.columns) {
        assert!(a.iter().zip(b).all(|(x, y)| same(*x, *y)), "{a:?} != {b:?}");
    }
    let mot = kinefuse_io::read_sto(&out.join(kinefuse_recorder::STATES_MOT)).unwrap();
    assert!(mot.in_degrees);
    let q2 = mot.table.column("q2").unwrap();
    assert!(q2.iter().zip(&ests).all(|(d, e)| same(*d, e.q_rad[1].to_degrees())));

    eprintln!(
        "mid-run copy readable after {:.0} ms (flush interval {:.0} ms); whole test {:.2} s",
        copy_latency.as_secs_f64() * 1e3,
        FLUSH_S * 1e3,
        t_start.elapsed().as_secs_f64()
    );
}

/// utime + stime of a thread, s (`/proc/<pid>/task/<tid>/stat`, clock ticks of 10 ms).
fn thread_cpu_s(task: &str) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{task}/stat")).unwrap();
    let after = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = after.split(' ').collect();
    // Fields 14 and 15 of stat(5); `after` starts at field 3.
    (f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap()) / 100.0
}

#[test]
fn stop_ends_an_open_recording_without_spinning() {
    let prefix = prefix("stop");
    let out = out_dir("stop");
    // No producers configured: nothing to wait for, only stop() ends it.
    let cfg = pipeline(&prefix, "[recorder]\ntopics = [\"imu\"]\nflush-interval-s = 0.02\n");
    let bus = Bus::open("recorder-test", &prefix, Mode::Lossless, BUFFER).unwrap();
    let p = bus.publisher::<ImuSample>(topic::IMU).unwrap();
    let rec = start(cfg, out.clone());
    let task = rec.tid.recv().unwrap();
    wait_for_subscribers(&bus, 1, &[topic::IMU]);
    assert_eq!(bus.subscriber_count::<StreamEvent>(topic::EVENTS), 0, "events are not needed");
    // More than a buffer's worth (lossless: the publisher waits for the recorder), one gap (3, 4).
    let n = 3 * BUFFER as u64;
    let t_flood = Instant::now();
    for s in (0..n).filter(|s| !(3..=4).contains(s)) {
        assert_eq!(p.loan_uninit().unwrap().write_payload(imu(s)).send().unwrap(), 1, "sample {s} not delivered");
        bus.notify();
    }
    let flood = t_flood.elapsed();
    // Idle for a second: the recorder waits (woken by timeouts for flushes and stop checks), it does not spin.
    let cpu0 = thread_cpu_s(&task);
    std::thread::sleep(Duration::from_secs(1));
    let cpu = thread_cpu_s(&task) - cpu0;
    assert!(cpu < 0.25, "recorder thread used {cpu:.2} s of CPU in 1 s idle");
    assert!(!rec.handle.is_finished());
    rec.stop.store(true, Ordering::Relaxed);
    let stats = join(rec, Duration::from_secs(3));
    assert_eq!(stats.ended_by, EndReason::Stop);
    assert_eq!(stats.topics.keys().collect::<Vec<_>>(), ["imu"]);
    assert_eq!(stats.topics["imu"].count, n - 2);
    assert_eq!(
        stats.topics["imu"].gaps,
        GapStats { jumps: 1, missing: 2, first_missing: Some(3), last_missing: Some(4) }
    );
    assert!(stats.states.is_none() && !out.join(kinefuse_recorder::STATES_CSV).exists());
    let bytes = std::fs::read(out.join(kinefuse_recorder::MCAP_FILE)).unwrap();
    assert_eq!(mcap::MessageStream::new(&bytes).unwrap().map(Result::unwrap).count() as u64, n - 2);
    eprintln!(
        "{} samples through a {BUFFER}-sample buffer in {:.1} ms; idle recorder thread CPU: {cpu:.2} s per s",
        n - 2,
        flood.as_secs_f64() * 1e3
    );
}

#[test]
fn echo_prints_every_sample_without_disturbing_the_recorder() {
    let prefix = prefix("echo");
    let out = out_dir("echo");
    let cfg = pipeline(
        &prefix,
        "[imu]\nsource = \"replay\"\nfile = \"unused.csv\"\n[recorder]\ntopics = [\"imu\", \"events\"]\n",
    );
    let bus = Bus::open("recorder-test", &prefix, Mode::Lossless, BUFFER).unwrap();
    let p = bus.publisher::<ImuSample>(topic::IMU).unwrap();
    let e = bus.publisher::<StreamEvent>(topic::EVENTS).unwrap();
    let rec = start(cfg, out.clone());
    let echo_thread = |max: Option<usize>| {
        let p = prefix.clone();
        std::thread::spawn(move || {
            let mut text = Vec::new();
            let s = kinefuse_recorder::echo_with_buffer(&p, Mode::Lossless, BUFFER, "imu", max, &mut text, &|| false)
                .unwrap();
            (s, String::from_utf8(text).unwrap())
        })
    };
    let all = echo_thread(None);
    let two = echo_thread(Some(2));
    wait_for_subscribers(&bus, 3, &[topic::IMU, topic::EVENTS]);
    let sent: Vec<ImuSample> = (0..6).map(imu).collect();
    // A subscriber counted in the service's dynamic config may be connected to the publisher one send later
    // (seen on a loaded CI machine: the first sample reached 2 of 3); the topic's history then hands it the
    // sample on connection. What counts is what each one printed or recorded, checked below.
    for m in &sent {
        let reached = p.loan_uninit().unwrap().write_payload(*m).send().unwrap();
        assert!((1..=3).contains(&reached), "sample {} reached {reached} subscribers", m.sequence);
        bus.notify();
    }
    e.loan_uninit().unwrap().write_payload(eos("imu", 5, 6)).send().unwrap();
    bus.notify();

    let (s_all, text_all) = join_within(all, Duration::from_secs(5), "echo");
    let (s_two, text_two) = join_within(two, Duration::from_secs(5), "echo --max 2");
    let stats = join(rec, Duration::from_secs(5));
    assert_eq!(s_all.lines, 6);
    assert_eq!(s_all.ended_by, EchoEnd::EndOfStream);
    let lines: Vec<&str> = text_all.lines().collect();
    assert_eq!(lines.len(), 6);
    assert!(
        lines[0].starts_with("time_s=0.000000 seq=0 imu_upper gyro_radps=[0.000000, -0.333333, 0.000000]"),
        "{}",
        lines[0]
    );
    assert!(lines[5].starts_with("time_s=0.0390") && lines[5].contains(" seq=5 imu_lower "), "{}", lines[5]);
    assert_eq!((s_two.lines, s_two.ended_by), (2, EchoEnd::Max));
    assert_eq!(text_two.lines().collect::<Vec<_>>(), lines[..2]);
    // The recorder saw everything, in order, as if echo were not there.
    assert_eq!(stats.ended_by, EndReason::EndOfStream);
    assert_eq!(stats.topics["imu"].count, 6);
    assert_eq!(stats.topics["imu"].gaps, GapStats::default());
    let bytes = std::fs::read(out.join(kinefuse_recorder::MCAP_FILE)).unwrap();
    let got: Vec<ImuSample> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == "imu")
        .map(|m| serde_json::from_slice::<ImuSampleJson>(&m.data).unwrap().to_msg().unwrap())
        .collect();
    assert_eq!(got, sent);
}

#[test]
fn bad_recorder_settings_are_reported_before_subscribing() {
    let cfg = pipeline(&prefix("bad"), "[recorder]\ntopics = [\"imu\", \"markers\"]\n");
    let e = kinefuse_recorder::run(&cfg, &out_dir("bad"), &|| true).unwrap_err();
    assert!(format!("{e:#}").contains("unknown topic 'markers'"), "{e:#}");
    let cfg = pipeline(&prefix("bad2"), "[estimator]\nconfig = \"no-such-estimator.toml\"\n");
    let e = kinefuse_recorder::check(&cfg).unwrap_err();
    assert!(format!("{e:#}").contains("no-such-estimator.toml"), "{e:#}");
}
