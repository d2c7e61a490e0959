//! The data against the model along a reference motion: the accelerometer's sign (specific force, +|g|
//! "up" at rest), the gyroscope against the model's IMU angular velocity (the reference's angle units) and
//! the markers against the model's marker frames (`camera-in-world`, the world frame).
//!
//! The poses come from the reference files when they give every joint's angle (speeds by central
//! differences), else from the config's `[initial] q-rad` over the first 0.1 s (no speeds). The predicted
//! accelerometer is gravity only, `−R_world_imuᵀ g`; over a motion the accelerations average out, so a
//! regression coefficient of the reading on it is ≈ +1 (right sign), ≈ −1 (flipped).

use kinefuse_batch::reference::Reference;
use kinefuse_config::{Built, Config};
use kinefuse_io::MarkerTrial;
use kinefuse_model::{Data, Se3, Vec3, forward_kinematics_vel, frame_placement, imu_reading};

use crate::imu::ImuFacts;
use crate::inputs::ImuData;
use crate::report::{Finding, Report, Severity, display_path};

/// Most poses compared.
const MAX_POSES: usize = 400;
const DEG: f64 = std::f64::consts::PI / 180.0;
/// Largest relative gyroscope misfit along the reference taken for the right frame.
const MAX_GYRO_MISFIT: f64 = 0.5;

/// Joint states at IMU samples.
pub(crate) struct Poses {
    /// IMU sample indices.
    pub rows: Vec<usize>,
    /// q per pose.
    pub q: Vec<Vec<f64>>,
    /// q̇ per pose (from the reference only).
    pub qd: Option<Vec<Vec<f64>>>,
    /// Where they came from, for messages.
    pub source: String,
}

/// Poses along the reference (every joint must have one), else at the config's q0, else none.
pub(crate) fn poses(
    cfg: &Config,
    built: &Built,
    reference: &Reference,
    imu: &ImuData,
    window: (f64, f64),
) -> Option<Poses> {
    let t = &imu.rec.time_s;
    let inside: Vec<usize> = (0..t.len()).filter(|&i| t[i] >= window.0 && t[i] <= window.1).collect();
    if reference.q.iter().all(Option::is_some) && !reference.q.is_empty() {
        let series: Vec<_> = reference.q.iter().flatten().collect();
        let step = (inside.len() / MAX_POSES).max(1);
        let (mut rows, mut q, mut qd) = (Vec::new(), Vec::new(), Vec::new());
        for &i in inside.iter().step_by(step) {
            let qi: Vec<f64> = series.iter().map(|s| s.at(t[i])).collect();
            let vi: Vec<f64> = series
                .iter()
                .map(|s| {
                    let h = crate::series::median_period(&s.t_s).unwrap_or(0.01);
                    (s.at(t[i] + h) - s.at(t[i] - h)) / (2.0 * h)
                })
                .collect();
            if qi.iter().chain(&vi).all(|x| x.is_finite()) {
                rows.push(i);
                q.push(qi);
                qd.push(vi);
            }
        }
        let files: Vec<String> = series
            .iter()
            .map(|s| s.source.rsplit_once(':').map_or(s.source.clone(), |(f, _)| display_path(std::path::Path::new(f))))
            .collect();
        let mut files = files;
        files.dedup();
        return (rows.len() >= 10).then(|| Poses {
            rows,
            q,
            qd: Some(qd),
            source: format!("the reference {}", files.join(", ")),
        });
    }
    let init = &cfg.initial;
    if init.q_rad.is_none() || init.q_from_truth || init.static_window.is_some() {
        return None;
    }
    let n = built.setup.model.nv;
    let x0 = built.initial.x0.as_slice();
    let t0 = inside.first().map(|&i| t[i])?;
    let rows: Vec<usize> = inside.iter().copied().take_while(|&i| t[i] <= t0 + 0.1).collect();
    let q = vec![x0[..n].to_vec(); rows.len()];
    Some(Poses { rows, q, qd: None, source: "[initial] q-rad (the first 0.1 s)".to_string() })
}

/// Regression sums of a reading on its prediction, whole vector and per axis.
#[derive(Clone, Copy, Debug, Default)]
struct Fit {
    mp: f64,
    pp: f64,
    mm: f64,
    axis_mp: [f64; 3],
    axis_pp: [f64; 3],
    n: usize,
}

impl Fit {
    fn add(&mut self, m: &[f64; 3], p: &Vec3) {
        if !m.iter().all(|x| x.is_finite()) {
            return;
        }
        for k in 0..3 {
            self.mm += m[k] * m[k];
            self.mp += m[k] * p[k];
            self.pp += p[k] * p[k];
            self.axis_mp[k] += m[k] * p[k];
            self.axis_pp[k] += p[k] * p[k];
        }
        self.n += 1;
    }

    fn b(&self) -> Option<f64> {
        (self.n > 0 && self.pp > 0.0).then(|| self.mp / self.pp)
    }

    /// `Σ|m − p|² / Σ|p|²`: 0 for a perfect match, ≈ 1 or more for an unrelated signal.
    fn misfit(&self) -> Option<f64> {
        (self.n > 0 && self.pp > 0.0).then(|| (self.mm - 2.0 * self.mp + self.pp).max(0.0) / self.pp)
    }
}

/// The data regressed on the model along the poses.
#[derive(Debug)]
pub(crate) struct Fits {
    /// Per `[[imu]]` (config order): accelerometer on `−R_world_imuᵀ g`.
    accel: Vec<Fit>,
    /// All gyroscopes on the model's IMU angular velocity (poses with speeds only).
    gyro: Fit,
    /// The same per `[[imu]]`.
    gyro_each: Vec<Fit>,
    /// Distances of the measured markers from the model's marker frames, m.
    marker_err: Vec<f64>,
}

impl Fits {
    /// The gyroscope ratio measured / model, when the poses have speeds and there is motion to compare (in
    /// the measurement or in the model: one of them may be 57× too small).
    pub fn gyro_ratio(&self, poses: &Poses) -> Option<f64> {
        let rms_w = (self.gyro.pp.max(self.gyro.mm) / self.gyro.n.max(1) as f64).sqrt();
        (poses.qd.is_some() && rms_w > 0.05).then_some(self.gyro.b()).flatten()
    }
}

/// Regresses the IMUs (and the markers) on the model along `poses`.
pub(crate) fn fit(cfg: &Config, built: &Built, imu: &ImuData, poses: &Poses, markers: Option<&MarkerTrial>) -> Fits {
    let model = &built.setup.model;
    let mut data = Data::new(model);
    let g = model.gravity;
    let zeros = vec![0.0; model.nv];
    let frames: Vec<Option<usize>> =
        cfg.imus.iter().map(|i| model.frame_id(i.frame.as_deref().unwrap_or(&i.name)).ok()).collect();
    let none = vec![Fit::default(); cfg.imus.len()];
    let mut fits = Fits { accel: none.clone(), gyro: Fit::default(), gyro_each: none, marker_err: Vec::new() };
    for (p, &row) in poses.rows.iter().enumerate() {
        let qd = poses.qd.as_ref().map_or(&zeros, |v| &v[p]);
        if forward_kinematics_vel(model, &mut data, &poses.q[p], qd).is_err() {
            continue;
        }
        for (k, imu_cfg) in cfg.imus.iter().enumerate() {
            let (Some(f), Some(ch)) = (frames[k], imu.rec.imu(&imu_cfg.name)) else { continue };
            let Ok(x) = frame_placement(model, &data, f) else { continue };
            fits.accel[k].add(&ch.accel_mps2[row], &(x.rotation.transpose() * (-g)));
            if poses.qd.is_some()
                && let Ok(r) = imu_reading(model, &data, f)
            {
                fits.gyro.add(&ch.gyro_radps[row], &r.gyro_radps);
                fits.gyro_each[k].add(&ch.gyro_radps[row], &r.gyro_radps);
            }
        }
        if let (Some(trial), Some(ms)) = (markers, &cfg.markers) {
            let t = imu.rec.time_s[row] - built.marker_time_offset_s;
            marker_errors(model, &data, trial, ms, t, &mut fits.marker_err);
        }
    }
    fits.marker_err.sort_by(f64::total_cmp);
    fits
}

/// One line on what the comparison found, for the report's inputs.
pub(crate) fn describe(report: &mut Report, poses: &Poses, fits: &Fits) {
    let bs: Vec<f64> = fits.accel.iter().filter_map(Fit::b).collect();
    if !bs.is_empty() {
        let (lo, hi) = bs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        let misfits: Vec<f64> = fits.gyro_each.iter().filter_map(Fit::misfit).collect();
        let worst = misfits.iter().copied().fold(0.0, f64::max);
        let w = fits
            .gyro_ratio(poses)
            .map_or(String::new(), |r| format!(", gyroscope measured/model {r:.3} (relative misfit ≤ {worst:.3})"));
        report.input(
            "",
            format!(
                "against {} ({} poses): accelerometer coefficients {lo:.2}–{hi:.2}{w}",
                poses.source,
                poses.rows.len()
            ),
        );
    }
    if let Some(m) = fits.marker_err.get(fits.marker_err.len() / 2) {
        report.input("", format!("markers against the model's marker frames: median distance {:.1} mm", m * 1e3));
    }
}

/// The accelerometer (sign, axes, frame), gyroscope frame and marker verdicts.
pub(crate) fn verdicts(
    report: &mut Report,
    cfg: &Config,
    imu: &ImuData,
    facts: &ImuFacts,
    poses: &Poses,
    fits: &Fits,
    markers: Option<&MarkerTrial>,
) {
    let file = display_path(&imu.path);
    let (mut flipped, mut unrelated) = (Vec::new(), Vec::new());
    for (k, imu_cfg) in cfg.imus.iter().enumerate() {
        if facts.accel_scale_wrong.contains(&imu_cfg.name) {
            continue;
        }
        match accel_axes(report, &file, &imu_cfg.name, &fits.accel[k], &poses.source) {
            Some(b) if b < -0.5 => flipped.push(format!("{} ({b:.2})", imu_cfg.name)),
            Some(b) if b < 0.5 => unrelated.push(format!("{} ({b:.2})", imu_cfg.name)),
            _ => {}
        }
    }
    let place = |names: &[String]| match names {
        [one] => format!("{file}, columns {0}_ax, {0}_ay, {0}_az", one.split(' ').next().unwrap_or("")),
        _ => format!("{file}, columns <imu>_ax, _ay, _az"),
    };
    if !flipped.is_empty() {
        report.push(
            Finding::new(Severity::Error, "accel-sign", place(&flipped), format!(
                "the accelerometers read gravity pointing down: regressed on the model's gravity reading −R_world_imuᵀ g at {}, their coefficients are {} (+1 for specific force, −1 for the opposite sign)", poses.source, flipped.join(", ")))
                .symptom("the filter explains a gravity pointing up: it turns the segments over (angle RMSDs of hundreds of degrees) or, held by other sensors, fights them; the torques change sign and the NIS per row is about 50× its usual value")
                .fix("negate the accelerometer columns: kinefuse expects specific force, +9.81 m/s² along the axis pointing up at rest (many drivers report acceleration = −specific force, or z down)"),
        );
    }
    if !unrelated.is_empty() {
        report.push(
            Finding::new(Severity::Warning, "accel-frame", place(&unrelated), format!(
                "the accelerometers do not follow the model's gravity direction in their frames at {} (regression coefficients {}, ≈ 1 expected)", poses.source, unrelated.join(", ")))
                .symptom("the IMU frame or name does not match the sensor (IMUs swapped, frame rotated, wrong registration): the filter tilts that segment to explain the readings, biasing its angles and torques")
                .fix("check the [[imu]] name/frame pairing and the IMU frame's orientation in the model (or estimate it: [registration] estimate = true)"),
        );
    }
    gyro_frames(report, cfg, &file, facts, poses, fits);
    marker_verdict(report, cfg, markers, &fits.marker_err, &poses.source);
}

/// Gyroscopes that do not follow their model frame's angular velocity.
fn gyro_frames(report: &mut Report, cfg: &Config, file: &str, facts: &ImuFacts, poses: &Poses, fits: &Fits) {
    if facts.gyro_in_degps || facts.gyro_flipped {
        return;
    }
    let bad: Vec<String> = cfg
        .imus
        .iter()
        .zip(&fits.gyro_each)
        .filter_map(|(i, f)| {
            let m = f.misfit().filter(|&m| m > MAX_GYRO_MISFIT)?;
            Some(format!("{} → frame '{}' ({m:.2})", i.name, i.frame.as_deref().unwrap_or(&i.name)))
        })
        .collect();
    if bad.is_empty() {
        return;
    }
    let place = match bad.as_slice() {
        [one] => format!("{file}, columns {0}_gx, {0}_gy, {0}_gz", one.split(' ').next().unwrap_or("")),
        _ => format!("{file}, columns <imu>_gx, _gy, _gz"),
    };
    report.push(
        Finding::new(Severity::Warning, "gyro-frame", place, format!(
            "gyroscopes that do not follow the angular velocity of their model frame along {}: {} (relative misfit Σ|ω − ω_model|²/Σ|ω_model|²; the shipped data stay below 0.1)", poses.source, bad.join(", ")))
            .symptom("the filter explains that IMU's readings with the wrong segment or orientation: the angles of the joints between them are biased, by over 100° when a pendulum IMU is mapped to its neighbour's frame")
            .fix("check the [[imu]] name/frame pairing (IMUs swapped?) and the frame's orientation; if the reference is another trial or on another clock, fix that instead ([truth] clock, time-offset-s)"),
    );
}

/// The single-axis check of one accelerometer (reported here); returns its whole-vector coefficient for the
/// sign and frame verdicts (`None` without data, or when an axis finding was made).
fn accel_axes(report: &mut Report, file: &str, name: &str, fit: &Fit, source: &str) -> Option<f64> {
    let b = fit.b()?;
    let axes = ["x", "y", "z"];
    // Axes that see enough of gravity along the motion to be judged on their own.
    let judged: Vec<(usize, f64)> =
        (0..3).filter(|&k| fit.axis_pp[k] > 0.1 * fit.pp).map(|k| (k, fit.axis_mp[k] / fit.axis_pp[k])).collect();
    let against: Vec<String> =
        judged.iter().filter(|a| a.1 < -0.3).map(|&(k, c)| format!("{} ({c:.2})", axes[k])).collect();
    let with: Vec<String> =
        judged.iter().filter(|a| a.1 > 0.3).map(|&(k, c)| format!("{} ({c:.2})", axes[k])).collect();
    if against.is_empty() || with.is_empty() {
        return Some(b);
    }
    report.push(
        Finding::new(Severity::Error, "accel-axis", format!("{file}, columns {name}_ax, {name}_ay, {name}_az"), format!(
            "axis {} of IMU '{name}' runs against the model's gravity reading at {source} while axis {} agrees: an axis negated (a left-handed frame: one or three axes), or the IMU frame turned by 180° (two axes)", against.join(", "), with.join(", ")))
            .symptom("the filter cannot rotate the segment to explain a mirrored axis: that segment's angles are biased and the error spreads to the other joints (KUKA trial 2, one axis of one IMU negated: RMSDs 59–177° instead of 2–16°)")
            .fix("negate that axis in the conversion (and the same gyroscope axis), or fix the IMU frame's orientation in the model"),
    );
    None
}

/// Distances between measured markers (in the world frame) and the model's marker frames at one pose.
fn marker_errors(
    model: &kinefuse_model::Model,
    data: &Data,
    trial: &MarkerTrial,
    ms: &kinefuse_config::MarkerSection,
    t: f64,
    out: &mut Vec<f64>,
) {
    let i = trial.time_s.partition_point(|&x| x < t);
    let near = [i.saturating_sub(1), i]
        .into_iter()
        .filter(|&k| k < trial.n_frames())
        .min_by(|&a, &b| (trial.time_s[a] - t).abs().total_cmp(&(trial.time_s[b] - t).abs()));
    let Some(fr) = near else { return };
    let period = crate::series::median_period(&trial.time_s).unwrap_or(f64::INFINITY);
    if (trial.time_s[fr] - t).abs() > period {
        return;
    }
    let world_m_camera = ms.camera_in_world.as_ref().map_or(Se3::IDENTITY, |p| Se3::from_xyz_rpy(p.xyz, p.rpy));
    for (k, name) in trial.marker_names.iter().enumerate() {
        if ms.names.as_ref().is_some_and(|n| !n.contains(name)) {
            continue;
        }
        let frame = ms.frames.get(name).cloned().unwrap_or_else(|| format!("{}{name}", ms.frame_prefix));
        let (Ok(f), Some(m)) = (model.frame_id(&frame), trial.positions_m[fr].get(k)) else { continue };
        let Ok(x) = frame_placement(model, data, f) else { continue };
        let p = world_m_camera.act_point(&Vec3::new(m[0], m[1], m[2]));
        let e = (p - x.translation).norm();
        if e.is_finite() {
            out.push(e);
        }
    }
}

fn marker_verdict(report: &mut Report, cfg: &Config, markers: Option<&MarkerTrial>, err: &[f64], source: &str) {
    let Some(trial) = markers else { return };
    if err.len() < 10 {
        return;
    }
    let med = err[err.len() / 2];
    if med > 0.05 {
        let cam = if cfg.markers.as_ref().is_some_and(|m| m.camera_in_world.is_some()) {
            "the [markers] camera-in-world pose"
        } else {
            "the model's world frame (no camera-in-world given)"
        };
        report.push(
            Finding::new(Severity::Warning, "marker-offset", display_path(&trial.source), format!(
                "the markers are a median {:.0} mm from the model's marker frames at {source}: the TRC coordinates are not in {cam}", med * 1e3))
                .symptom("the marker rows pull the model towards positions it cannot reach: biased angles (and torques), large marker innovations, possibly a divergence")
                .fix("give [markers] camera-in-world = { xyz = […], rpy = […] } (e.g. OpenSim Y up vs a Z-up lab), or export the markers in the model's world frame"),
        );
    }
}

/// The gyroscope ratio measured / model along the reference (pooled over the IMUs): 57.3 or 1/57.3 is a unit
/// mistake (gyroscope in °/s, or the reference's angles in the wrong unit). Returns whether it blamed the
/// reference's units.
pub(crate) fn gyro_ratio_verdict(
    report: &mut Report,
    imu: &ImuData,
    facts: &ImuFacts,
    ratio: f64,
    reference_in_degrees: bool,
    source: &str,
) -> bool {
    if facts.gyro_in_degps {
        return false;
    }
    let near = |h: f64| ratio / h > 0.5 && ratio / h < 2.0;
    let place = display_path(&imu.path);
    if near(1.0 / DEG) {
        let why = if facts.gyro_radps_confirmed || reference_in_degrees {
            "the gyroscopes agree with the accelerometers (rad/s), so the reference's angles are 57.3× too small: radians labelled as degrees (inDegrees=yes)"
        } else {
            "either the gyroscopes are in °/s or the reference's angles are radians labelled as degrees"
        };
        report.push(
            Finding::new(Severity::Error, "reference-units", format!("{place} against {source}"), format!("the measured angular speeds are {ratio:.1}× the model's along the reference: {why}"))
                .symptom("against a reference in the wrong unit the RMSDs are meaningless, and with q-from-truth the filter starts from a wrong pose")
                .fix("write the reference's unit correctly (OpenSim: `inDegrees=yes` for degrees, `no` for radians) or convert the gyroscopes to rad/s"),
        );
        return true;
    } else if near(DEG) {
        report.push(
            Finding::new(Severity::Error, "reference-units", format!("{place} against {source}"), format!("the model turns {:.1}× faster along the reference than the gyroscopes measure: the reference's angles are degrees read as radians (inDegrees=no, or a CSV, which is SI)", 1.0 / ratio))
                .symptom("the RMSDs are meaningless (errors of tens of degrees), and with q-from-truth the filter starts from a wildly wrong pose and may diverge")
                .fix("mark the file inDegrees=yes, or convert its angles to radians"),
        );
        return true;
    }
    false
}
