//! The JSON the page polls: `/model` (once), `/state` (the newest estimate, the figure's points, rates,
//! latencies, drop counts) and `/history?run=R&since=S` (the ring after sequence `S`, column-wise).
//! Non-finite numbers are `null`. Angles of revolute joints are in degrees (`q`), the raw state in `q_rad`.

use std::sync::{Arc, Mutex};

use kinefuse_msgs::{estimate_status, monotonic_ns};
use serde::Serialize;

use crate::consumer::{Entry, HISTORY_S, ImuCounts, Snapshot, lock};
use crate::scene::{JointInfo, Scene};

/// What the HTTP threads share (all read-only but the snapshot).
#[derive(Debug)]
pub struct App {
    /// The consumer's snapshot.
    pub shared: Arc<Mutex<Snapshot>>,
    /// The model and figure.
    pub scene: Scene,
    /// Pipeline prefix.
    pub prefix: String,
    /// The `/model` body, built once.
    pub model_json: Vec<u8>,
    /// The access token every request must carry ([`crate::http::access`]).
    pub token: String,
    /// The port served (names the token cookie).
    pub port: u16,
}

#[derive(Serialize)]
struct Flag {
    bit: u32,
    name: &'static str,
}

#[derive(Serialize)]
struct ModelJson<'a> {
    prefix: &'a str,
    model: &'a str,
    joints: &'a [JointInfo],
    point_names: &'a [String],
    segments: &'a [[usize; 2]],
    up: [f64; 3],
    flags: Vec<Flag>,
    history_s: f64,
}

impl App {
    /// The app over `shared`.
    pub fn new(shared: Arc<Mutex<Snapshot>>, scene: Scene, prefix: String, token: String, port: u16) -> Self {
        let body = ModelJson {
            prefix: &prefix,
            model: &scene.model_name,
            joints: &scene.joints,
            point_names: &scene.point_names,
            segments: &scene.segments,
            up: scene.up,
            flags: estimate_status::ALL.iter().map(|&(bit, name)| Flag { bit, name }).collect(),
            history_s: HISTORY_S,
        };
        let model_json = serde_json::to_vec(&body).unwrap_or_else(|_| b"{}".to_vec());
        Self { shared, scene, prefix, model_json, token, port }
    }
}

#[derive(Serialize)]
struct EstimateJson<'a> {
    seq: u64,
    time_s: f64,
    status: u32,
    flags: Vec<&'static str>,
    rows: u32,
    nis: f64,
    q: Vec<f64>,
    q_rad: &'a [f64],
    qd_radps: &'a [f64],
    tau_nm: &'a [f64],
    sd_q_rad: &'a [f64],
    compute_ms: f64,
}

#[derive(Serialize)]
struct LatencyJson {
    input_to_estimate_ms: f64,
    estimate_to_view_ms: f64,
    input_to_estimate_max_1s_ms: f64,
    estimate_to_view_max_1s_ms: f64,
}

#[derive(Serialize)]
struct ImuJson {
    received: u64,
    dropped: u64,
    rate_hz: Option<f64>,
    last_time_s: f64,
}

#[derive(Serialize)]
struct StateJson<'a> {
    prefix: &'a str,
    run: u64,
    ended: bool,
    received: u64,
    dropped: u64,
    rate_hz: Option<f64>,
    age_s: Option<f64>,
    latency: Option<LatencyJson>,
    imu: Option<ImuJson>,
    estimate: Option<EstimateJson<'a>>,
    points_m: Option<Vec<[f64; 3]>>,
    warning: Option<String>,
    error: Option<String>,
}

/// Names of the status bits set in `status`.
#[must_use]
pub fn flag_names(status: u32) -> Vec<&'static str> {
    estimate_status::ALL.iter().filter(|(bit, _)| status & bit != 0).map(|&(_, n)| n).collect()
}

fn ms(ns: i64) -> f64 {
    ns as f64 * 1e-6
}

/// The `/state` body.
pub fn state_json(app: &App) -> Vec<u8> {
    let now = monotonic_ns();
    // Copy out under the lock, build the JSON after it.
    let (run, ended, received, dropped, rate, latest, worst, imu, error) = {
        let s = lock(&app.shared);
        (
            s.run,
            s.ended,
            s.received,
            s.dropped,
            s.rate.rate_hz(now),
            s.latest(),
            s.max_latency_ns(now),
            s.imu,
            s.error.clone(),
        )
    };
    let mut warning = None;
    let (estimate, points_m, latency, age_s) = match &latest {
        Some(e) => {
            if e.q_rad.len() != app.scene.n_joints() {
                warning = Some(format!(
                    "the estimates have {} joints, the model of the estimator config {}: is the viewer's \
                     pipeline config the running one?",
                    e.q_rad.len(),
                    app.scene.n_joints()
                ));
            }
            let latency = LatencyJson {
                input_to_estimate_ms: ms(e.input_to_estimate_ns),
                estimate_to_view_ms: ms(e.estimate_to_view_ns),
                input_to_estimate_max_1s_ms: ms(worst.0),
                estimate_to_view_max_1s_ms: ms(worst.1),
            };
            let age = (now - e.received_ns) as f64 * 1e-9;
            (Some(estimate_of(app, e)), app.scene.points_m(&e.q_rad), Some(latency), Some(age))
        }
        None => (None, None, None, None),
    };
    let imu = imu.map(|c: ImuCounts| ImuJson {
        received: c.received,
        dropped: c.dropped,
        rate_hz: c.rate.rate_hz(now),
        last_time_s: c.last_time_s,
    });
    let body = StateJson {
        prefix: &app.prefix,
        run,
        ended,
        received,
        dropped,
        rate_hz: rate,
        age_s,
        latency,
        imu,
        estimate,
        points_m,
        warning,
        error,
    };
    serde_json::to_vec(&body).unwrap_or_else(|_| b"{}".to_vec())
}

fn estimate_of<'a>(app: &App, e: &'a Entry) -> EstimateJson<'a> {
    EstimateJson {
        seq: e.seq,
        time_s: e.time_s,
        status: e.status,
        flags: flag_names(e.status),
        rows: e.rows,
        nis: e.nis,
        q: e.q_rad.iter().enumerate().map(|(k, &q)| app.scene.q_display(k, q)).collect(),
        q_rad: &e.q_rad,
        qd_radps: &e.qd_radps,
        tau_nm: &e.tau_nm,
        sd_q_rad: &e.sd_q_rad,
        compute_ms: ms(e.compute_ns),
    }
}

#[derive(Serialize)]
struct HistoryJson {
    run: u64,
    seq: Vec<u64>,
    time_s: Vec<f64>,
    status: Vec<u32>,
    /// Per joint, page units.
    q: Vec<Vec<f64>>,
    /// Per joint, N m (N).
    tau_nm: Vec<Vec<f64>>,
}

/// The `/history` body: the entries after `since` when `run` is the current run, else all of them.
pub fn history_json(app: &App, run: Option<u64>, since: Option<u64>) -> Vec<u8> {
    let (current, entries) = {
        let s = lock(&app.shared);
        let since = if run == Some(s.run) { since } else { None };
        (s.run, s.since(since))
    };
    let n = app.scene.n_joints();
    let mut h = HistoryJson {
        run: current,
        seq: Vec::with_capacity(entries.len()),
        time_s: Vec::with_capacity(entries.len()),
        status: Vec::with_capacity(entries.len()),
        q: vec![Vec::with_capacity(entries.len()); n],
        tau_nm: vec![Vec::with_capacity(entries.len()); n],
    };
    for e in &entries {
        h.seq.push(e.seq);
        h.time_s.push(e.time_s);
        h.status.push(e.status);
        for k in 0..n {
            h.q[k].push(e.q_rad.get(k).map_or(f64::NAN, |&q| app.scene.q_display(k, q)));
            h.tau_nm[k].push(e.tau_nm.get(k).copied().unwrap_or(f64::NAN));
        }
    }
    serde_json::to_vec(&h).unwrap_or_else(|_| b"{}".to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_by_name() {
        let s = estimate_status::RESTARTED | estimate_status::BRIDGED | estimate_status::PREDICT_ONLY;
        assert_eq!(flag_names(s), ["PREDICT_ONLY", "BRIDGED", "RESTARTED"]);
        assert!(flag_names(0).is_empty());
    }
}
