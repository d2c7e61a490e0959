//! The Foxglove topics of the recording: per estimate a `foxglove.FrameTransforms` message on `/tf` whose
//! chained transforms are the model's forward kinematics of the recorded q, and a `foxglove.JointStates`
//! message on `/joint_states` with the joint names and values; `[recorder] foxglove = false` turns both
//! off; building and serialising them allocates nothing per estimate.
#![allow(clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use kinefuse_model::{Data, Mat3, Model, Se3, Vec3, forward_kinematics, frame_placement};
use kinefuse_msgs::{Name, SCHEMA_VERSION, StateEstimate, StreamEvent, monotonic_ns, stream_event, topic};
use kinefuse_pipeline::bus::Bus;
use kinefuse_pipeline::config::{Mode, PipelineConfig};
use kinefuse_recorder::RecorderStats;
use kinefuse_recorder::foxglove::{self, LinkPoses};
use kinefuse_recorder::json::StateEstimateJson;
use kinefuse_test_support::repo_root;
use kinefuse_test_support::rotation::quaternion_matrix;
use kinefuse_test_support::wait::wait_until;
use serde_json::Value;

/// Counts the allocations made per thread, so tests running in parallel do not disturb each other.
struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
}

// The workspace denies unsafe code; a global allocator cannot be written without it (test only).
// SAFETY: every call is forwarded to the system allocator unchanged; only a thread-local counter is updated.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        // SAFETY: same layout, as the caller guarantees for `alloc`.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: `p` came from `System` with layout `l`.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        count();
        // SAFETY: forwarded as received.
        unsafe { System.realloc(p, l, new) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

fn allocations() -> u64 {
    ALLOCS.with(Cell::get)
}

const BUFFER: usize = 64;
const KUKA: &str = "kuka-estimator.toml";

fn out_dir(test: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("foxglove-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A pipeline whose only producer is the estimator (config anchored in `config/pipeline/`).
fn pipeline(test: &str, estimator: &str, recorder: &str) -> PipelineConfig {
    let prefix = kinefuse_test_support::prefix(&format!("foxglove-{test}"));
    let text = format!(
        "prefix = \"{prefix}\"\nmode = \"lossless\"\nbuffer = {BUFFER}\n[estimator]\nconfig = \"{estimator}\"\n\
         [recorder]\nflush-interval-s = 0.05\n{recorder}"
    );
    PipelineConfig::parse(&text, &repo_root().join("config/pipeline/foxglove-test.toml")).unwrap()
}

/// The model as the estimator builds it, from the same config (independently of the recorder).
fn model(estimator: &str) -> Model {
    let cfg = kinefuse_config::load(repo_root().join("config/pipeline").join(estimator)).unwrap();
    kinefuse_config::build(&cfg, None).unwrap().setup.model
}

/// Estimate `k` of `n` joints: large, different angles per joint and step.
fn estimate(k: u64, n: usize) -> StateEstimate {
    let mut e = StateEstimate::empty(n);
    e.sequence = k;
    e.time_s = 0.1 + k as f64 / 128.0;
    e.input_host_receive_ns = monotonic_ns();
    e.host_publish_ns = e.input_host_receive_ns;
    e.rows = 10;
    e.nis = 3.0;
    for j in 0..n {
        let x = (k as f64 * 0.37 + j as f64 * 1.3).sin();
        e.q_rad[j] = 2.5 * x;
        e.qd_radps[j] = -x / 3.0;
        e.tau_nm[j] = 10.0 * x * x;
    }
    e
}

/// Runs the recorder on `cfg` while `ests` are published on `estimate`, then END_OF_STREAM.
fn record(cfg: PipelineConfig, out: &Path, ests: &[StateEstimate]) -> RecorderStats {
    let bus = Bus::open("foxglove-test", &cfg.prefix, Mode::Lossless, BUFFER).unwrap();
    let est_pub = bus.publisher::<StateEstimate>(topic::ESTIMATE).unwrap();
    let ev_pub = bus.publisher::<StreamEvent>(topic::EVENTS).unwrap();
    let o = out.to_path_buf();
    let rec = std::thread::spawn(move || kinefuse_recorder::run(&cfg, &o, &|| false));
    let ok = wait_until(Duration::from_secs(10), || {
        bus.subscriber_count::<StateEstimate>(topic::ESTIMATE) >= 1
            && bus.subscriber_count::<StreamEvent>(topic::EVENTS) >= 1
    });
    assert!(ok, "the recorder did not subscribe");
    for e in ests {
        assert_eq!(est_pub.loan_uninit().unwrap().write_payload(*e).send().unwrap(), 1);
        bus.notify();
    }
    let n = ests.len() as u64;
    let eos = StreamEvent {
        schema_version: SCHEMA_VERSION,
        kind: stream_event::END_OF_STREAM,
        stream: Name::new(topic::ESTIMATE).unwrap(),
        last_sequence: n.saturating_sub(1),
        count: n,
    };
    ev_pub.loan_uninit().unwrap().write_payload(eos).send().unwrap();
    bus.notify();
    assert!(wait_until(Duration::from_secs(20), || rec.is_finished()), "the recorder did not end");
    rec.join().unwrap().unwrap()
}

/// The finished log's messages by topic, and its channels' (schema name, schema encoding, message encoding).
type Messages = BTreeMap<String, Vec<mcap::Message<'static>>>;

fn read_log(out: &Path) -> (Messages, BTreeMap<String, (String, String, String)>) {
    let bytes = std::fs::read(out.join(kinefuse_recorder::MCAP_FILE)).unwrap();
    let mut by_topic: Messages = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        by_topic.entry(m.channel.topic.clone()).or_default().push(m);
    }
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let channels = summary
        .channels
        .values()
        .map(|c| {
            let s = c.schema.as_ref().unwrap();
            (c.topic.clone(), (s.name.clone(), s.encoding.clone(), c.message_encoding.clone()))
        })
        .collect();
    (by_topic, channels)
}

/// Rotation matrix of a unit quaternion (the textbook formula, not the recorder's code).
fn rotation(q: &Value) -> Mat3 {
    let [x, y, z, w] = ["x", "y", "z", "w"].map(|k| q[k].as_f64().unwrap());
    let n = x * x + y * y + z * z + w * w;
    assert!((n - 1.0).abs() < 1e-12, "quaternion norm² {n}");
    Mat3::from_row_slice(&quaternion_matrix(x, y, z, w))
}

/// `world_M_child` of every child frame of a `/tf` message, by chaining the transforms up to `world`.
fn world_poses(msg: &Value) -> BTreeMap<String, Se3> {
    let mut local: BTreeMap<String, (String, Se3)> = BTreeMap::new();
    for t in msg["transforms"].as_array().unwrap() {
        let p = &t["translation"];
        let m = Se3::new(
            rotation(&t["rotation"]),
            Vec3::new(p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap(), p["z"].as_f64().unwrap()),
        );
        let child = t["child_frame_id"].as_str().unwrap().to_string();
        let parent = t["parent_frame_id"].as_str().unwrap().to_string();
        assert!(local.insert(child.clone(), (parent, m)).is_none(), "{child} twice");
    }
    let mut world = BTreeMap::new();
    for child in local.keys() {
        let (mut parent, mut m) = local[child].clone();
        for _ in 0..local.len() {
            if parent == foxglove::WORLD_FRAME {
                break;
            }
            let (pp, pm) = &local[&parent];
            m = pm.compose(&m);
            parent = pp.clone();
        }
        assert_eq!(parent, foxglove::WORLD_FRAME, "{child} does not reach the world frame");
        world.insert(child.clone(), m);
    }
    world
}

fn stamp_ns(v: &Value) -> u64 {
    v["sec"].as_u64().unwrap() * 1_000_000_000 + v["nsec"].as_u64().unwrap()
}

#[test]
fn link_poses_and_joint_states_follow_the_recorded_estimates() {
    let model = model(KUKA);
    let names = model.velocity_names();
    let n = names.len();
    assert_eq!(n, 6, "the iiwa's 7th joint is locked in the TCMA configs (its links are fixed frames)");
    let mut ests: Vec<StateEstimate> = (0..150).map(|k| estimate(k, n)).collect();
    // One estimate with a joint angle lost: joint values without it, and no link poses.
    ests[100].q_rad[3] = f64::NAN;
    let out = out_dir("kuka");
    let stats = record(pipeline("kuka", KUKA, ""), &out, &ests);

    let fx = stats.foxglove.as_ref().unwrap();
    assert_eq!((fx.tf_topic.as_str(), fx.joint_states_topic.as_str()), ("/tf", "/joint_states"));
    assert_eq!((fx.frame_transforms, fx.joint_states, fx.skipped), (149, 150, 1));
    assert_eq!(fx.links, model.frames.len(), "one transform per frame (the root link 'ground' in 'world')");
    assert_eq!(stats.warnings.len(), 1, "{:?}", stats.warnings);
    assert!(stats.warnings[0].contains("sequence 100") && stats.warnings[0].contains("not finite"));

    let (msgs, channels) = read_log(&out);
    let ch = |t: &str| channels[t].clone();
    let want = |s: &str| (s.to_string(), "jsonschema".to_string(), "json".to_string());
    assert_eq!(ch("/tf"), want("foxglove.FrameTransforms"));
    assert_eq!(ch("/joint_states"), want("foxglove.JointStates"));
    assert_eq!(msgs["estimate"].len(), 150);
    assert_eq!(msgs["/tf"].len(), 149);
    assert_eq!(msgs["/joint_states"].len(), 150);

    let mut data = Data::new(&model);
    let mut tf = msgs["/tf"].iter();
    let mut worst = 0.0f64;
    for (em, jm) in msgs["estimate"].iter().zip(&msgs["/joint_states"]) {
        let e = serde_json::from_slice::<StateEstimateJson>(&em.data).unwrap().to_msg().unwrap();
        let js: Value = serde_json::from_slice(&jm.data).unwrap();
        assert_eq!((jm.sequence, jm.log_time, jm.publish_time), (em.sequence, em.log_time, em.publish_time));
        assert_eq!(stamp_ns(&js["timestamp"]), (e.time_s * 1e9).round() as u64);
        let joints = js["joints"].as_array().unwrap();
        let got: Vec<&str> = joints.iter().map(|j| j["name"].as_str().unwrap()).collect();
        assert_eq!(got, names);
        for (j, v) in joints.iter().enumerate() {
            if e.q_rad[j].is_finite() {
                assert_eq!(v["position"].as_f64(), Some(e.q_rad[j]), "{}", names[j]);
            } else {
                assert!(v.get("position").is_none(), "{v}");
            }
            assert_eq!((v["velocity"].as_f64(), v["effort"].as_f64()), (Some(e.qd_radps[j]), Some(e.tau_nm[j])));
        }
        if e.sequence == 100 {
            continue;
        }
        let tm = tf.next().unwrap();
        assert_eq!((tm.sequence, tm.log_time, tm.publish_time), (em.sequence, em.log_time, em.publish_time));
        let msg: Value = serde_json::from_slice(&tm.data).unwrap();
        let transforms = msg["transforms"].as_array().unwrap();
        assert_eq!(transforms.len(), model.frames.len());
        assert!(transforms.iter().all(|t| stamp_ns(&t["timestamp"]) == tm.publish_time));
        forward_kinematics(&model, &mut data, &e.q_rad[..n]).unwrap();
        let world = world_poses(&msg);
        for (f, frame) in model.frames.iter().enumerate() {
            let want = frame_placement(&model, &data, f).unwrap();
            let got = &world[&frame.name];
            let d = (got.rotation - want.rotation).amax().max((got.translation - want.translation).amax());
            assert!(d < 1e-9, "estimate {}: frame {}: {d:e}", e.sequence, frame.name);
            worst = worst.max(d);
        }
    }
    assert!(tf.next().is_none());
    eprintln!("{} frames per /tf message; largest pose difference {worst:.1e}", model.frames.len());
}

#[test]
fn foxglove_false_leaves_the_topics_out() {
    let ests: Vec<StateEstimate> = (0..5).map(|k| estimate(k, 3)).collect();
    let out = out_dir("off");
    let stats = record(pipeline("off", "pendulum-estimator.toml", "foxglove = false\n"), &out, &ests);
    assert!(stats.foxglove.is_none());
    let (msgs, channels) = read_log(&out);
    assert!(!channels.contains_key("/tf") && !channels.contains_key("/joint_states"), "{channels:?}");
    assert_eq!(msgs["estimate"].len(), 5);
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join(kinefuse_recorder::SUMMARY_JSON)).unwrap()).unwrap();
    assert!(summary["foxglove"].is_null());
}

#[test]
fn link_poses_allocate_nothing_per_estimate() {
    let model = model(KUKA);
    let n = model.nv;
    let mut poses = LinkPoses::new(model).unwrap();
    let mut buf: Vec<u8> = Vec::with_capacity(64 * 1024);
    let step = |poses: &mut LinkPoses, buf: &mut Vec<u8>, k: u64| {
        let e = estimate(k, n);
        poses.update(&e.q_rad[..n]).unwrap();
        buf.clear();
        serde_json::to_writer(&mut *buf, &poses.transforms(e.time_s)).unwrap();
        buf.clear();
        serde_json::to_writer(&mut *buf, &poses.joint_states(&e)).unwrap();
    };
    for k in 0..10 {
        step(&mut poses, &mut buf, k);
    }
    let before = allocations();
    let t = Instant::now();
    for k in 10..10_010 {
        step(&mut poses, &mut buf, k);
    }
    let per_estimate_us = t.elapsed().as_secs_f64() * 1e6 / 10_000.0;
    assert_eq!(allocations() - before, 0, "allocations in 10 000 estimates");
    eprintln!("forward kinematics + both messages as JSON: {per_estimate_us:.1} µs per estimate (debug build)");
}
