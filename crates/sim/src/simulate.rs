//! Fixed-step RK4 forward dynamics and sensor sampling.

use kinefuse_io::{ImuChannels, ImuRecording, MarkerTrial};
use kinefuse_model::{Data, Model, aba, frame_placement, imu_reading};

use crate::config::{Resolved, SimConfig, validate};
use crate::error::SimError;
use crate::rng::Rng;
use crate::torque::TorqueProfile;
use crate::trial::{Trial, Truth};

/// Truth rate used by [`simulate`] when there are neither IMUs nor markers, Hz.
pub const DEFAULT_TRUTH_RATE_HZ: f64 = 100.0;

/// Two times closer than this (s) are the same instant (grid landing, union of stamps).
const TIME_TOL_S: f64 = 1e-9;

/// Stream tags of the random draws (see [`Rng::stream`]).
const STREAM_IMU_NOISE: u64 = 1 << 32;
const STREAM_IMU_DROPOUT: u64 = 2 << 32;
const STREAM_MARKER_NOISE: u64 = 3 << 32;

/// Simulates `cfg` on `model`, with ground truth at the first IMU's rate (else the first marker's rate,
/// else [`DEFAULT_TRUTH_RATE_HZ`]); see [`simulate_with_truth_rate`].
pub fn simulate(model: &Model, cfg: &SimConfig) -> Result<Trial, SimError> {
    let rate = cfg
        .imus
        .first()
        .map(|i| i.rate_hz)
        .or_else(|| cfg.markers.first().map(|m| m.rate_hz))
        .unwrap_or(DEFAULT_TRUTH_RATE_HZ);
    simulate_with_truth_rate(model, cfg, rate)
}

/// Simulates `cfg` on `model` with ground truth at `t = k / truth_rate_hz`, `k = 0, 1, …` up to
/// `duration_s`.
///
/// Dynamics: `q̈ = aba(q, q̇, τ(t) − d ∘ q̇)` (the damping term only with `joint_damping`), integrated by
/// classical RK4 on the fixed grid `t_n = n · integration_dt_s` from `(q0, qd0)` at `t = 0`, with `τ`
/// evaluated at the stage times `t_n`, `t_n + h/2`, `t_n + h`.
///
/// Sample times: a sample whose time is within min(1e-9 s, 1e-6 · dt) of a grid point takes that grid
/// state; any other sample time `t` is reached by one extra RK4 step of length `t − t_n` from the
/// preceding grid state (the grid trajectory itself is not altered, so the trajectory and every sensor's
/// truth do not depend on which sensors are configured). IMU readings come from [`imu_reading`] after
/// [`aba`] at that state and the torque at that time (so the accelerometer sees the true `q̈`).
pub fn simulate_with_truth_rate(model: &Model, cfg: &SimConfig, truth_rate_hz: f64) -> Result<Trial, SimError> {
    let resolved = validate(model, cfg)?;
    if !(truth_rate_hz.is_finite() && truth_rate_hz > 0.0) {
        return Err(SimError::NonPositive { what: "truth rate".into(), value: truth_rate_hz });
    }

    // Schedules: (stamp, measuring time) per sensor.
    let truth_sched = schedule(truth_rate_hz, 0.0, cfg.duration_s, "truth")?;
    let imu_sched: Vec<Schedule> = cfg
        .imus
        .iter()
        .map(|s| schedule(s.rate_hz, s.time_offset_s, cfg.duration_s, &format!("IMU '{}'", s.name)))
        .collect::<Result<_, _>>()?;
    let marker_sched: Vec<Schedule> = cfg
        .markers
        .iter()
        .map(|s| schedule(s.rate_hz, 0.0, cfg.duration_s, &format!("marker '{}'", s.name)))
        .collect::<Result<_, _>>()?;

    let Ideal { truth, gyro: ideal_gyro, accel: ideal_accel, pos: ideal_pos } =
        integrate(model, cfg, &resolved, &truth_sched, &imu_sched, &marker_sched)?;
    let (imu_per_sensor, ideal_imu_per_sensor) = imu_recordings(cfg, &imu_sched, ideal_gyro, ideal_accel);
    let imu = merge_imus(&imu_per_sensor);
    let ideal_imu = merge_imus(&ideal_imu_per_sensor);
    let (markers, ideal_markers) = marker_trials(cfg, &marker_sched, &ideal_pos);

    Ok(Trial { truth, imu, ideal_imu, imu_per_sensor, ideal_imu_per_sensor, markers, ideal_markers })
}

/// The truth and the ideal (noise-free) sensor readings at their sample times.
struct Ideal {
    truth: Truth,
    /// `gyro[s][k]`: IMU `s`'s angular velocity at its sample `k`, rad/s.
    gyro: Vec<Vec<[f64; 3]>>,
    /// `accel[s][k]`: IMU `s`'s specific force at its sample `k`, m/s².
    accel: Vec<Vec<[f64; 3]>>,
    /// `pos[m][k]`: marker `m`'s position at its sample `k`, m.
    pos: Vec<Vec<[f64; 3]>>,
}

/// Integrates the dynamics through every sample time (in time order; samples at the same instant share
/// one state) and records the truth and the ideal readings there.
fn integrate(
    model: &Model,
    cfg: &SimConfig,
    resolved: &Resolved,
    truth_sched: &Schedule,
    imu_sched: &[Schedule],
    marker_sched: &[Schedule],
) -> Result<Ideal, SimError> {
    let nv = model.nv;
    let joint_names = model.velocity_names();
    let mut events: Vec<(f64, Consumer)> = Vec::new();
    events.extend(truth_sched.time.iter().enumerate().map(|(k, &t)| (t, Consumer::Truth(k))));
    for (s, sch) in imu_sched.iter().enumerate() {
        events.extend(sch.time.iter().enumerate().map(|(k, &t)| (t, Consumer::Imu(s, k))));
    }
    for (m, sch) in marker_sched.iter().enumerate() {
        events.extend(sch.time.iter().enumerate().map(|(k, &t)| (t, Consumer::Marker(m, k))));
    }
    events.sort_by(|a, b| a.0.total_cmp(&b.0));

    // Outputs.
    let nt = truth_sched.time.len();
    let mut truth = Truth {
        joint_names: joint_names.clone(),
        time_s: truth_sched.stamp.clone(),
        q: vec![Vec::new(); nt],
        qd: vec![Vec::new(); nt],
        qdd: vec![Vec::new(); nt],
        tau: vec![Vec::new(); nt],
        tau_damping: vec![Vec::new(); nt],
    };
    let mut ideal_gyro: Vec<Vec<[f64; 3]>> = imu_sched.iter().map(|s| vec![[0.0; 3]; s.time.len()]).collect();
    let mut ideal_accel = ideal_gyro.clone();
    let mut ideal_pos: Vec<Vec<[f64; 3]>> = marker_sched.iter().map(|s| vec![[0.0; 3]; s.time.len()]).collect();

    let damping: Vec<f64> = if cfg.joint_damping { model.damping.clone() } else { vec![0.0; nv] };
    let mut integ = Integrator::new(model, &cfg.torque, damping, cfg.integration_dt_s, &cfg.q0, &cfg.qd0);
    let mut q = vec![0.0; nv];
    let mut qd = vec![0.0; nv];
    let mut tau_in = vec![0.0; nv];
    let mut tau_damp = vec![0.0; nv];
    let mut tau_tot = vec![0.0; nv];
    let mut i = 0;
    while i < events.len() {
        let t = events[i].0;
        let mut j = i;
        while j < events.len() && events[j].0 == t {
            j += 1;
        }
        integ.state_at(t, &mut q, &mut qd)?;
        cfg.torque.eval_into(t, &mut tau_in);
        for k in 0..nv {
            tau_damp[k] = -integ.dynamics.damping[k] * qd[k];
            tau_tot[k] = tau_in[k] + tau_damp[k];
        }
        let data = &mut integ.dynamics.data;
        let qdd = aba(model, data, &q, &qd, &tau_tot)?.as_slice().to_vec();
        check_finite(t, "q̈", &qdd, &joint_names)?;
        for (_, c) in &events[i..j] {
            match *c {
                Consumer::Truth(k) => {
                    truth.q[k] = q.clone();
                    truth.qd[k] = qd.clone();
                    truth.qdd[k] = qdd.clone();
                    truth.tau[k] = tau_in.clone();
                    truth.tau_damping[k] = tau_damp.clone();
                }
                Consumer::Imu(s, k) => {
                    let r = imu_reading(model, data, resolved.imu_frames[s])?;
                    ideal_gyro[s][k] = r.gyro_radps.into();
                    ideal_accel[s][k] = r.specific_force_mps2.into();
                }
                Consumer::Marker(m, k) => {
                    let p = frame_placement(model, data, resolved.marker_frames[m])?.translation;
                    ideal_pos[m][k] = p.into();
                }
            }
        }
        i = j;
    }
    Ok(Ideal { truth, gyro: ideal_gyro, accel: ideal_accel, pos: ideal_pos })
}

/// IMUs: noise, bias, dropouts; the per-sensor recordings, measured and ideal.
fn imu_recordings(
    cfg: &SimConfig,
    imu_sched: &[Schedule],
    mut ideal_gyro: Vec<Vec<[f64; 3]>>,
    mut ideal_accel: Vec<Vec<[f64; 3]>>,
) -> (Vec<ImuRecording>, Vec<ImuRecording>) {
    let mut imu_per_sensor = Vec::with_capacity(cfg.imus.len());
    let mut ideal_imu_per_sensor = Vec::with_capacity(cfg.imus.len());
    for (s, spec) in cfg.imus.iter().enumerate() {
        let mut noise = Rng::stream(cfg.seed, STREAM_IMU_NOISE + s as u64);
        let mut drop = Rng::stream(cfg.seed, STREAM_IMU_DROPOUT + s as u64);
        let n = imu_sched[s].stamp.len();
        let mut gyro = Vec::with_capacity(n);
        let mut accel = Vec::with_capacity(n);
        for k in 0..n {
            let mut g = [0.0; 3];
            let mut a = [0.0; 3];
            for (c, gc) in g.iter_mut().enumerate() {
                *gc = ideal_gyro[s][k][c] + spec.gyro_bias_radps[c] + spec.gyro_noise_sd_radps * noise.normal();
            }
            for (c, ac) in a.iter_mut().enumerate() {
                *ac = ideal_accel[s][k][c] + spec.accel_bias_mps2[c] + spec.accel_noise_sd_mps2 * noise.normal();
            }
            // Always draw, so that the dropout pattern does not depend on the probability's history.
            let u = drop.uniform();
            if u < spec.dropout_probability {
                g = [f64::NAN; 3];
                a = [f64::NAN; 3];
            }
            gyro.push(g);
            accel.push(a);
        }
        let stamps = imu_sched[s].stamp.clone();
        imu_per_sensor.push(ImuRecording {
            time_s: stamps.clone(),
            imus: vec![ImuChannels { name: spec.name.clone(), gyro_radps: gyro, accel_mps2: accel }],
        });
        ideal_imu_per_sensor.push(ImuRecording {
            time_s: stamps,
            imus: vec![ImuChannels {
                name: spec.name.clone(),
                gyro_radps: std::mem::take(&mut ideal_gyro[s]),
                accel_mps2: std::mem::take(&mut ideal_accel[s]),
            }],
        });
    }
    (imu_per_sensor, ideal_imu_per_sensor)
}

/// Markers: noise, occlusions; the union tables, measured and ideal (`None` without markers).
fn marker_trials(
    cfg: &SimConfig,
    marker_sched: &[Schedule],
    ideal_pos: &[Vec<[f64; 3]>],
) -> (Option<MarkerTrial>, Option<MarkerTrial>) {
    if cfg.markers.is_empty() {
        return (None, None);
    }
    let mut noisy = Vec::with_capacity(cfg.markers.len());
    for (m, spec) in cfg.markers.iter().enumerate() {
        let mut noise = Rng::stream(cfg.seed, STREAM_MARKER_NOISE + m as u64);
        let track: Vec<[f64; 3]> = ideal_pos[m]
            .iter()
            .zip(&marker_sched[m].stamp)
            .map(|(p, &t)| {
                let mut out = [0.0; 3];
                for (c, o) in out.iter_mut().enumerate() {
                    *o = p[c] + spec.noise_sd_m * noise.normal();
                }
                if spec.occlusion.iter().any(|&(a, b)| a <= t && t <= b) { [f64::NAN; 3] } else { out }
            })
            .collect();
        noisy.push(track);
    }
    let names: Vec<String> = cfg.markers.iter().map(|m| m.name.clone()).collect();
    let rate = cfg.markers.iter().map(|m| m.rate_hz).fold(0.0, f64::max);
    let stamps: Vec<&[f64]> = marker_sched.iter().map(|s| s.stamp.as_slice()).collect();
    (Some(merge_markers(&names, &stamps, &noisy, rate)), Some(merge_markers(&names, &stamps, ideal_pos, rate)))
}

#[derive(Clone, Copy, Debug)]
enum Consumer {
    Truth(usize),
    Imu(usize, usize),
    Marker(usize, usize),
}

/// Stamps and measuring times of one sensor.
#[derive(Debug)]
struct Schedule {
    stamp: Vec<f64>,
    time: Vec<f64>,
}

/// Samples `k / rate` measured at `k / rate + offset`, for the measuring times in `[0, duration]`.
fn schedule(rate: f64, offset: f64, duration: f64, what: &str) -> Result<Schedule, SimError> {
    const MAX_SAMPLES: f64 = 1e8;
    let k_min = ((-offset) * rate - 1e-6).ceil().max(0.0);
    let k_max = ((duration - offset) * rate + 1e-6).floor();
    if k_max - k_min > MAX_SAMPLES {
        return Err(SimError::Invalid {
            what: what.to_string(),
            message: format!("{} samples requested (more than {MAX_SAMPLES:e})", k_max - k_min + 1.0),
        });
    }
    let mut stamp = Vec::new();
    let mut time = Vec::new();
    if k_max >= k_min {
        for k in (k_min as u64)..=(k_max as u64) {
            let s = k as f64 / rate;
            let t = s + offset;
            if t < -TIME_TOL_S || t > duration + TIME_TOL_S {
                continue;
            }
            stamp.push(s);
            time.push(t.clamp(0.0, duration));
        }
    }
    Ok(Schedule { stamp, time })
}

fn check_finite(t: f64, what: &str, v: &[f64], names: &[String]) -> Result<(), SimError> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(SimError::NonFinite {
            time_s: t,
            what: format!("{what} of joint {}", names.get(i).map_or("?", String::as_str)),
        }),
    }
}

/// Sorted union of stamp lists (instants closer than [`TIME_TOL_S`] merged) and, per list, the union
/// index of each of its stamps.
fn union_grid(lists: &[&[f64]]) -> (Vec<f64>, Vec<Vec<usize>>) {
    let mut all: Vec<f64> = lists.iter().flat_map(|l| l.iter().copied()).collect();
    all.sort_by(f64::total_cmp);
    let mut grid: Vec<f64> = Vec::with_capacity(all.len());
    for t in all {
        if grid.last().is_none_or(|&g| t - g > TIME_TOL_S) {
            grid.push(t);
        }
    }
    let index = lists
        .iter()
        .map(|l| {
            let mut j = 0;
            l.iter()
                .map(|&t| {
                    while j + 1 < grid.len() && grid[j + 1] <= t + TIME_TOL_S {
                        j += 1;
                    }
                    j
                })
                .collect()
        })
        .collect();
    (grid, index)
}

fn merge_imus(per_sensor: &[ImuRecording]) -> ImuRecording {
    if per_sensor.is_empty() {
        return ImuRecording::default();
    }
    let lists: Vec<&[f64]> = per_sensor.iter().map(|r| r.time_s.as_slice()).collect();
    let (grid, index) = union_grid(&lists);
    let n = grid.len();
    let mut imus = Vec::new();
    for (rec, idx) in per_sensor.iter().zip(&index) {
        for ch in &rec.imus {
            let mut g = vec![[f64::NAN; 3]; n];
            let mut a = vec![[f64::NAN; 3]; n];
            for (k, &u) in idx.iter().enumerate() {
                g[u] = ch.gyro_radps[k];
                a[u] = ch.accel_mps2[k];
            }
            imus.push(ImuChannels { name: ch.name.clone(), gyro_radps: g, accel_mps2: a });
        }
    }
    ImuRecording { time_s: grid, imus }
}

fn merge_markers(names: &[String], stamps: &[&[f64]], tracks: &[Vec<[f64; 3]>], rate_hz: f64) -> MarkerTrial {
    let (grid, index) = union_grid(stamps);
    let n = grid.len();
    let mut positions_m = vec![vec![[f64::NAN; 3]; names.len()]; n];
    for (m, (track, idx)) in tracks.iter().zip(&index).enumerate() {
        for (k, &u) in idx.iter().enumerate() {
            positions_m[u][m] = track[k];
        }
    }
    MarkerTrial {
        marker_names: names.to_vec(),
        frame: (1..=n as u64).collect(),
        time_s: grid,
        positions_m,
        data_rate_hz: rate_hz,
        source: std::path::PathBuf::new(),
    }
}

/// `q̈ = aba(q, q̇, τ(t) − d ∘ q̇)` with its buffers.
struct Dynamics<'m> {
    model: &'m Model,
    torque: &'m TorqueProfile,
    damping: Vec<f64>,
    data: Data,
    tau: Vec<f64>,
}

impl Dynamics<'_> {
    fn accel(&mut self, t: f64, q: &[f64], qd: &[f64], out: &mut [f64]) -> Result<(), SimError> {
        self.torque.eval_into(t, &mut self.tau);
        for ((tau, d), v) in self.tau.iter_mut().zip(&self.damping).zip(qd) {
            *tau -= d * v;
        }
        let qdd = aba(self.model, &mut self.data, q, qd, &self.tau)?;
        out.copy_from_slice(qdd.as_slice());
        Ok(())
    }
}

#[derive(Debug, Default)]
struct Scratch {
    k1: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    k4: Vec<f64>,
    v2: Vec<f64>,
    v3: Vec<f64>,
    v4: Vec<f64>,
    qt: Vec<f64>,
}

/// One classical RK4 step of length `h` from `(q, qd)` at `t` into `(q_out, qd_out)`.
#[allow(clippy::too_many_arguments)]
fn rk4_step(
    dy: &mut Dynamics<'_>,
    s: &mut Scratch,
    t: f64,
    h: f64,
    q: &[f64],
    qd: &[f64],
    q_out: &mut [f64],
    qd_out: &mut [f64],
) -> Result<(), SimError> {
    let n = q.len();
    let hh = 0.5 * h;
    dy.accel(t, q, qd, &mut s.k1)?;
    for i in 0..n {
        s.qt[i] = q[i] + hh * qd[i];
        s.v2[i] = qd[i] + hh * s.k1[i];
    }
    dy.accel(t + hh, &s.qt, &s.v2, &mut s.k2)?;
    for i in 0..n {
        s.qt[i] = q[i] + hh * s.v2[i];
        s.v3[i] = qd[i] + hh * s.k2[i];
    }
    dy.accel(t + hh, &s.qt, &s.v3, &mut s.k3)?;
    for i in 0..n {
        s.qt[i] = q[i] + h * s.v3[i];
        s.v4[i] = qd[i] + h * s.k3[i];
    }
    dy.accel(t + h, &s.qt, &s.v4, &mut s.k4)?;
    let h6 = h / 6.0;
    for i in 0..n {
        q_out[i] = q[i] + h6 * (qd[i] + 2.0 * s.v2[i] + 2.0 * s.v3[i] + s.v4[i]);
        qd_out[i] = qd[i] + h6 * (s.k1[i] + 2.0 * s.k2[i] + 2.0 * s.k3[i] + s.k4[i]);
    }
    Ok(())
}

/// The grid trajectory `t_n = n · dt`, advanced on demand.
struct Integrator<'m> {
    dynamics: Dynamics<'m>,
    scratch: Scratch,
    dt: f64,
    n: u64,
    q: Vec<f64>,
    qd: Vec<f64>,
    q_next: Vec<f64>,
    qd_next: Vec<f64>,
    names: Vec<String>,
}

impl<'m> Integrator<'m> {
    fn new(model: &'m Model, torque: &'m TorqueProfile, damping: Vec<f64>, dt: f64, q0: &[f64], qd0: &[f64]) -> Self {
        let nv = model.nv;
        let z = vec![0.0; nv];
        Self {
            dynamics: Dynamics { model, torque, damping, data: Data::new(model), tau: z.clone() },
            scratch: Scratch {
                k1: z.clone(),
                k2: z.clone(),
                k3: z.clone(),
                k4: z.clone(),
                v2: z.clone(),
                v3: z.clone(),
                v4: z.clone(),
                qt: z.clone(),
            },
            dt,
            n: 0,
            q: q0.to_vec(),
            qd: qd0.to_vec(),
            q_next: z.clone(),
            qd_next: z,
            names: model.velocity_names(),
        }
    }

    fn grid_time(&self, n: u64) -> f64 {
        n as f64 * self.dt
    }

    /// State at `t ≥` the current grid time into `(q, qd)` (see [`simulate_with_truth_rate`]).
    fn state_at(&mut self, t: f64, q: &mut [f64], qd: &mut [f64]) -> Result<(), SimError> {
        let tol = TIME_TOL_S.min(1e-6 * self.dt);
        while self.grid_time(self.n + 1) <= t + tol {
            let t0 = self.grid_time(self.n);
            rk4_step(
                &mut self.dynamics,
                &mut self.scratch,
                t0,
                self.dt,
                &self.q,
                &self.qd,
                &mut self.q_next,
                &mut self.qd_next,
            )?;
            std::mem::swap(&mut self.q, &mut self.q_next);
            std::mem::swap(&mut self.qd, &mut self.qd_next);
            self.n += 1;
            let t1 = self.grid_time(self.n);
            check_finite(t1, "q", &self.q, &self.names)?;
            check_finite(t1, "q̇", &self.qd, &self.names)?;
        }
        let tn = self.grid_time(self.n);
        let h = t - tn;
        if h.abs() <= tol {
            q.copy_from_slice(&self.q);
            qd.copy_from_slice(&self.qd);
        } else {
            rk4_step(&mut self.dynamics, &mut self.scratch, tn, h, &self.q, &self.qd, q, qd)?;
            check_finite(t, "q", q, &self.names)?;
            check_finite(t, "q̇", qd, &self.names)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_bounds_and_offsets() {
        let s = schedule(100.0, 0.0, 1.0, "x").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.stamp.len(), 101);
        assert_eq!(s.stamp[100], 1.0);
        let s = schedule(100.0, 0.003, 1.0, "x").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.stamp.len(), 100);
        assert!((s.time[0] - 0.003).abs() < 1e-15);
        let s = schedule(100.0, -0.003, 1.0, "x").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.stamp.len(), 100);
        assert!((s.stamp[0] - 0.01).abs() < 1e-15);
        let s = schedule(3.0, 0.0, 1.0, "x").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.stamp, [0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0]);
    }

    #[test]
    fn union_grid_merges() {
        let a = [0.0, 0.01, 0.02, 0.03, 0.04];
        let b = [0.0, 0.025, 0.05];
        let (g, idx) = union_grid(&[&a, &b]);
        assert_eq!(g, [0.0, 0.01, 0.02, 0.025, 0.03, 0.04, 0.05]);
        assert_eq!(idx[0], [0, 1, 2, 4, 5]);
        assert_eq!(idx[1], [0, 3, 6]);
    }
}
