//! The live estimator's online epoch assembly releases exactly the epochs of the offline run, whatever the
//! interleaving of the streams, so lossless live runs reproduce `kinefuse estimate` bit for bit.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use kinefuse_batch::epochs::build;
use kinefuse_batch::inputs::{Overrides, load};
use kinefuse_epochs::{Assembler, Epoch, Window};

fn setup() -> (kinefuse_config::Built, kinefuse_batch::inputs::Inputs, Window, f64) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let cfg = kinefuse_config::load(root.join("config/pipeline/pendulum-estimator.toml")).unwrap();
    let inputs = load(&cfg, &Overrides::default()).unwrap();
    let built = kinefuse_config::build(&cfg, None).unwrap();
    let w = Window { start_s: cfg.filter.start_s, end_s: cfg.filter.end_s };
    (built, inputs, w, 0.5 * cfg.filter.dt_s)
}

/// Feeds IMU rows and marker frames in time order, the marker stream lagging by `lag` samples (negative:
/// the IMU stream lags by `-lag` rows), draining after every push.
fn online(
    built: &kinefuse_config::Built,
    inputs: &kinefuse_batch::inputs::Inputs,
    w: Window,
    assoc: f64,
    lag: i64,
) -> Vec<Epoch> {
    let mut a = Assembler::new(built, w, assoc, true, false);
    let imu = &inputs.imu;
    let trc = inputs.markers.as_ref().unwrap();
    let mut out = Vec::new();
    let (mut i, mut f) = (0usize, 0usize);
    let (ni, nf) = (imu.time_s.len(), trc.time_s.len());
    while i < ni || f < nf {
        // The marker stream runs `lag` frames behind the IMU stream's time.
        let imu_next = if lag >= 0 {
            i < ni && (f >= nf || imu.time_s[i] <= trc.time_s[(f + lag as usize).min(nf - 1)])
        } else {
            f >= nf || (i < ni && imu.time_s[(i + (-lag) as usize).min(ni - 1)] <= trc.time_s[f])
        };
        if imu_next {
            for ch in &imu.imus {
                a.push_imu(i as u64, imu.time_s[i], &ch.name, ch.gyro_radps[i], ch.accel_mps2[i]);
                // Drain between the IMUs of a row too: epochs must not be released past an incomplete row.
                out.extend(a.pop_ready());
            }
            i += 1;
            if i == ni {
                a.end_imu();
            }
        } else {
            let names = trc.marker_names.iter().map(String::as_str);
            a.push_markers(trc.time_s[f], names.zip(trc.positions_m[f].iter().copied()));
            f += 1;
            if f == nf {
                a.end_markers();
            }
        }
        out.extend(a.pop_ready());
    }
    out.extend(a.pop_ready());
    assert!(a.is_drained());
    out
}

fn assert_same(live: &[Epoch], batch: &[Epoch], what: &str) {
    assert_eq!(live.len(), batch.len(), "{what}");
    for (k, (a, b)) in live.iter().zip(batch).enumerate() {
        assert_eq!(a.t_s.to_bits(), b.t_s.to_bits(), "{what} epoch {k}");
        assert_eq!(a.obs.len(), b.obs.len(), "{what} epoch {k} at {}", a.t_s);
        for (x, y) in a.obs.iter().zip(&b.obs) {
            assert_eq!(x.sensor, y.sensor, "{what} epoch {k}");
            for c in 0..3 {
                assert_eq!(x.values[c].to_bits(), y.values[c].to_bits(), "{what} epoch {k}");
            }
        }
    }
}

#[test]
fn online_assembly_equals_batch_epochs() {
    let (built, inputs, w, assoc) = setup();
    let (batch, stats) = build(&built, &inputs, w, assoc).unwrap();
    assert!(stats.marker_frames_fused > 900, "{stats:?}");
    for lag in [0, 3, 50, -1, -4, -40] {
        let live = online(&built, &inputs, w, assoc, lag);
        assert_same(&live, &batch, &format!("lag {lag}"));
    }
}

/// With a clock offset between the mocap and IMU clocks (`[time-offset] markers-s`), live assembly shifts the
/// marker stamps exactly as the batch run does, so the two still agree bit for bit — and the offset moves
/// which IMU epoch each marker frame joins.
#[test]
fn online_assembly_equals_batch_with_a_marker_clock_offset() {
    let (mut built, inputs, w, assoc) = setup();
    let (plain, _) = build(&built, &inputs, w, assoc).unwrap();
    // Mocap at 400 Hz, IMU at 128 Hz: a 4 ms offset changes the nearest IMU epoch of many frames.
    for offset_s in [0.004, -0.0075] {
        built.marker_time_offset_s = offset_s;
        let (batch, stats) = build(&built, &inputs, w, assoc).unwrap();
        assert!(stats.marker_frames_fused > 900, "{stats:?}");
        let moved = batch
            .iter()
            .zip(&plain)
            .filter(|(a, b)| a.obs.len() != b.obs.len() || a.obs.iter().zip(&b.obs).any(|(x, y)| x.values != y.values))
            .count();
        assert!(moved > 100, "offset {offset_s}: only {moved} epochs changed");
        for lag in [0, 7, -3] {
            let live = online(&built, &inputs, w, assoc, lag);
            assert_same(&live, &batch, &format!("offset {offset_s} lag {lag}"));
        }
    }
}

/// The same for the joint stream (`[time-offset] joints-s`): the bundled KUKA trial's encoders and torque
/// sensors, fed interleaved with the IMU rows in stamp order.
#[test]
fn online_assembly_equals_batch_with_a_joint_clock_offset() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let cfg = kinefuse_config::load(root.join("config/pipeline/kuka-encoders-estimator.toml")).unwrap();
    let inputs = load(&cfg, &Overrides::default()).unwrap();
    let mut built = kinefuse_config::build(&cfg, None).unwrap();
    let w = Window { start_s: cfg.filter.start_s, end_s: cfg.filter.end_s };
    let assoc = 0.5 * cfg.filter.dt_s;
    let table = inputs.encoders.as_ref().unwrap();
    let tj = table.time().unwrap();
    let cols: Vec<(&str, &[f64])> =
        built.joint_sensors.iter().map(|(c, _)| (c.as_str(), table.require(c).unwrap())).collect();
    let (plain, _) = build(&built, &inputs, w, assoc).unwrap();
    for offset_s in [0.0213, -0.0094] {
        built.joint_time_offset_s = offset_s;
        let (batch, stats) = build(&built, &inputs, w, assoc).unwrap();
        assert!(stats.encoder_rows_fused + stats.encoder_rows_own_epoch > 1000, "{stats:?}");
        let moved = batch
            .iter()
            .zip(&plain)
            .filter(|(a, b)| {
                a.t_s != b.t_s
                    || a.obs.len() != b.obs.len()
                    || a.obs.iter().zip(&b.obs).any(|(x, y)| x.values != y.values)
            })
            .count();
        assert!(moved > 100, "offset {offset_s}: only {moved} epochs changed");
        let mut a = Assembler::new(&built, w, assoc, false, true);
        let imu = &inputs.imu;
        let mut live = Vec::new();
        let (mut i, mut r) = (0usize, 0usize);
        while i < imu.time_s.len() || r < tj.len() {
            if r >= tj.len() || (i < imu.time_s.len() && imu.time_s[i] <= tj[r]) {
                for ch in &imu.imus {
                    a.push_imu(i as u64, imu.time_s[i], &ch.name, ch.gyro_radps[i], ch.accel_mps2[i]);
                    live.extend(a.pop_ready());
                }
                i += 1;
                if i == imu.time_s.len() {
                    a.end_imu();
                }
            } else {
                a.push_joints(tj[r], cols.iter().map(|(c, v)| (*c, v[r])));
                r += 1;
                if r == tj.len() {
                    a.end_joints();
                }
            }
            live.extend(a.pop_ready());
        }
        live.extend(a.pop_ready());
        assert!(a.is_drained());
        assert_same(&live, &batch, &format!("joints offset {offset_s}"));
    }
}
