//! IMU units from the signals alone: gyroscope in rad/s (not °/s), accelerometer in m/s² (not g, not free
//! acceleration). The accelerometer's sign needs the model and a pose: see `pose.rs`.
//!
//! Rules (the numbers are documented in docs/troubleshooting.md):
//!
//! * **Gyroscope range.** A reading above [`GYRO_FULL_SCALE_RADPS`] (35 rad/s = 2000 °/s, the full scale of
//!   common MEMS gyroscopes) in more than 1 % of the samples cannot be rad/s: °/s.
//! * **Gyroscope against the accelerometer.** Where the specific force is quasi-static (|f| within 5 % of
//!   its median), it is gravity seen from the sensor, whose direction turns as `d f̂/dt = f̂ × ω`. A least-
//!   squares fit of `d f̂/dt` (differences over ±50 ms) against `f̂ × ω_reading` gives the scale `s` of the
//!   readings in rad/s: 1 for rad/s, π/180 = 0.01745 for °/s, −1 when the gyroscope's sign is flipped
//!   against the accelerometer's. Decided only when the fit's standard error is small (slow, tilting
//!   motion: robots, people); fast swinging alone leaves it undecided and the range rule decides. The
//!   relation does not change when the accelerometer's sign is flipped.
//! * **Accelerometer magnitude.** In the quietest 0.25 s (smallest mean |ω|, if it is at rest: |ω| < 0.1
//!   rad/s and |f| steady to 5 %) the magnitude must be within a factor 1.15 of |g|. Without a rest window
//!   the median over the recording is used, within a factor 1.6, and only the unit mistakes are decided (a
//!   moving segment's median exceeds |g|). About 1 is g, about 1000 is mg, below 0.3 |g| is free
//!   acceleration (gravity removed); another value at rest is a scale error.

use crate::inputs::ImuData;
use crate::report::{Finding, Report, Severity, display_path};

/// Largest angular speed a reading in rad/s plausibly has, rad/s (2000 °/s).
pub(crate) const GYRO_FULL_SCALE_RADPS: f64 = 35.0;
const DEG: f64 = std::f64::consts::PI / 180.0;
/// Half-length of the differences of the gravity direction, s.
const TRACK_HALF_S: f64 = 0.05;
/// The quietest window's length, s.
const REST_S: f64 = 0.25;

/// What the signals say about the units, for the checks that follow.
#[derive(Clone, Debug, Default)]
pub(crate) struct ImuFacts {
    /// The gyroscope readings (the whole file) are in °/s.
    pub gyro_in_degps: bool,
    /// The gravity-tracking fit confirmed rad/s.
    pub gyro_radps_confirmed: bool,
    /// The gyroscopes' sign is flipped against the accelerometers'.
    pub gyro_flipped: bool,
    /// IMUs whose accelerometer magnitude is wrong (g, mg, free acceleration, other scale).
    pub accel_scale_wrong: Vec<String>,
}

/// Sums of the fit `d f̂/dt = s · (f̂ × ω)`.
#[derive(Clone, Copy, Debug, Default)]
struct Track {
    num: f64,
    den: f64,
    dd: f64,
    n: usize,
}

impl Track {
    fn add(&mut self, o: Track) {
        self.num += o.num;
        self.den += o.den;
        self.dd += o.dd;
        self.n += o.n;
    }

    /// `(s, standard error of s)`.
    fn scale(&self) -> Option<(f64, f64)> {
        if self.den <= 0.0 || self.n < 20 {
            return None;
        }
        let s = self.num / self.den;
        let rss = (self.dd - self.num * self.num / self.den).max(0.0);
        let sigma2 = rss / (3 * self.n - 1) as f64;
        Some((s, (sigma2 / self.den).sqrt()))
    }
}

/// What the fit says.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Scale {
    RadPerS,
    DegPerS,
    Flipped,
    Undecided,
}

fn classify(s: f64, se: f64) -> Scale {
    let near = |h: f64| (s / h) > 0.4 && (s / h) < 2.5 && se < 0.2 * h.abs();
    if near(1.0) {
        Scale::RadPerS
    } else if near(DEG) {
        Scale::DegPerS
    } else if near(-1.0) {
        Scale::Flipped
    } else {
        Scale::Undecided
    }
}

fn norm(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// The gravity-tracking sums of one IMU (non-overlapping ±`k`-sample differences).
fn track(t: &[f64], w: &[[f64; 3]], f: &[[f64; 3]], k: usize, f_median: f64) -> Track {
    let mut tr = Track::default();
    let quiet = |i: usize| (norm(&f[i]) - f_median).abs() < 0.05 * f_median;
    let unit = |v: &[f64; 3]| {
        let n = norm(v);
        [v[0] / n, v[1] / n, v[2] / n]
    };
    let mut c = k;
    while c + k < t.len() {
        let (a, b) = (c - k, c + k);
        let centre = c;
        c += 2 * k;
        let dt = t[b] - t[a];
        if !(quiet(a) && quiet(centre) && quiet(b) && dt > 0.0) {
            continue;
        }
        let (fa, fb, fc) = (unit(&f[a]), unit(&f[b]), unit(&f[centre]));
        let mut wm = [0.0; 3];
        for row in &w[a..=b] {
            for (m, x) in wm.iter_mut().zip(row) {
                *m += x / (b - a + 1) as f64;
            }
        }
        let cr = cross(&fc, &wm);
        let d = [(fb[0] - fa[0]) / dt, (fb[1] - fa[1]) / dt, (fb[2] - fa[2]) / dt];
        if cr.iter().chain(&d).all(|x| x.is_finite()) {
            tr.num += d[0] * cr[0] + d[1] * cr[1] + d[2] * cr[2];
            tr.den += cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2];
            tr.dd += d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            tr.n += 1;
        }
    }
    tr
}

/// The quietest window: `(first sample, last sample, mean |ω|, mean |f|, sd |f|)`.
fn quietest(w: &[[f64; 3]], f: &[[f64; 3]], len: usize) -> Option<(usize, usize, f64, f64, f64)> {
    let wn: Vec<f64> = w.iter().map(norm).collect();
    let mut best: Option<(usize, f64)> = None;
    let mut i = 0;
    while i + len <= wn.len() {
        let m: f64 = wn[i..i + len].iter().sum::<f64>() / len as f64;
        if m.is_finite() && best.is_none_or(|(_, b)| m < b) {
            best = Some((i, m));
        }
        i += (len / 4).max(1);
    }
    let (i, mw) = best?;
    let fl: Vec<f64> = f[i..i + len].iter().map(norm).collect();
    let mf = fl.iter().sum::<f64>() / len as f64;
    let sf = (fl.iter().map(|x| (x - mf).powi(2)).sum::<f64>() / len as f64).sqrt();
    mf.is_finite().then_some((i, i + len - 1, mw, mf, sf))
}

/// Checks the units of every configured IMU of `imu`; `g_mps2` is the model's |gravity|.
pub(crate) fn check(report: &mut Report, imu: &ImuData, period_s: f64, g_mps2: f64) -> ImuFacts {
    let mut facts = ImuFacts::default();
    let rec = &imu.rec;
    let file = display_path(&imu.path);
    let k = ((TRACK_HALF_S / period_s).round() as usize).max(1);
    let mut pooled = Track::default();
    let mut fast: Vec<(String, f64, f64)> = Vec::new();
    let mut per_imu = Vec::new();
    for ch in &rec.imus {
        let wn: Vec<f64> = ch.gyro_radps.iter().map(norm).filter(|x| x.is_finite()).collect();
        let above = wn.iter().filter(|&&x| x > GYRO_FULL_SCALE_RADPS).count();
        let max = wn.iter().copied().fold(0.0, f64::max);
        if wn.len() >= 10 && above as f64 > 0.01 * wn.len() as f64 && above >= 3 {
            fast.push((ch.name.clone(), 100.0 * above as f64 / wn.len() as f64, max));
        }
        let fmed = median(ch.accel_mps2.iter().map(norm).collect()).unwrap_or(f64::NAN);
        let tr = track(&rec.time_s, &ch.gyro_radps, &ch.accel_mps2, k, fmed);
        pooled.add(tr);
        per_imu.push((ch.name.clone(), tr));
    }
    let fit = pooled.scale();
    let verdict = fit.map_or(Scale::Undecided, |(s, se)| classify(s, se));
    if let Some((s, se)) = fit {
        let v = match verdict {
            Scale::RadPerS => "rad/s",
            Scale::DegPerS => "°/s",
            Scale::Flipped => "sign flipped",
            Scale::Undecided => "undecided",
        };
        report.input(
            "",
            format!(
                "gyroscope scale against the gravity direction: {s:.4} ± {se:.4} ({v}; {} quasi-static intervals)",
                pooled.n
            ),
        );
    }
    facts.gyro_radps_confirmed = verdict == Scale::RadPerS && fast.is_empty();
    gyro_verdict(report, &mut facts, &file, &fast, verdict, fit);
    let unit = if facts.gyro_in_degps { DEG } else { 1.0 };
    let len = ((REST_S / period_s).round() as usize).max(10);
    let g = if g_mps2 > 0.0 { g_mps2 } else { 9.81 };
    let wrong: Vec<WrongScale> = rec.imus.iter().filter_map(|ch| accel_scale(ch, &rec.time_s, len, unit, g)).collect();
    facts.accel_scale_wrong = wrong.iter().map(|w| w.imu.clone()).collect();
    for kind in [AccelScale::G, AccelScale::MilliG, AccelScale::Free, AccelScale::Other] {
        let these: Vec<&WrongScale> = wrong.iter().filter(|w| w.kind == kind).collect();
        if !these.is_empty() {
            report.push(accel_finding(&file, kind, &these, g));
        }
    }
    facts
}

/// The gyroscope unit / sign finding, from the range rule (`fast`: IMUs, % of samples, max) and the fit.
fn gyro_verdict(
    report: &mut Report,
    facts: &mut ImuFacts,
    file: &str,
    fast: &[(String, f64, f64)],
    verdict: Scale,
    fit: Option<(f64, f64)>,
) {
    let place = format!("{file}, columns <imu>_gx, _gy, _gz");
    if !fast.is_empty() || verdict == Scale::DegPerS {
        facts.gyro_in_degps = true;
        let mut evidence = Vec::new();
        if !fast.is_empty() {
            let list: Vec<String> =
                fast.iter().map(|(n, pct, max)| format!("{n}: {pct:.1} % of samples, max {max:.0}")).collect();
            evidence.push(format!(
                "|ω| exceeds {GYRO_FULL_SCALE_RADPS} rad/s (2000 °/s, a MEMS gyroscope's full scale) in {}",
                list.join("; ")
            ));
        }
        if let (Scale::DegPerS, Some((s, se))) = (verdict, fit) {
            evidence.push(format!(
                "the readings turn the measured gravity direction {:.0}× faster than the accelerometer sees it turn \
                 (fitted scale {s:.4} ± {se:.4} rad/s per reading unit: 1 for rad/s, 0.01745 for °/s)",
                1.0 / s
            ));
        }
        report.push(
            Finding::new(Severity::Error, "gyro-units", place, format!("gyroscope readings look like °/s, not rad/s: {}", evidence.join("; and ")))
                .symptom("the filter sees every rotation 57.3× too fast: the angles spin off (RMSDs of hundreds of degrees), the torques chase the implied accelerations, and at a fast motion the prediction becomes non-finite, which stops `kinefuse estimate`")
                .fix("convert the gyroscope columns to rad/s (× π/180 = 0.0174533)"),
        );
    } else if verdict == Scale::Flipped {
        facts.gyro_flipped = true;
        let (s, se) = fit.unwrap_or_default();
        report.push(
            Finding::new(Severity::Error, "gyro-sign", place,
                format!("the gyroscopes turn the opposite way to the gravity direction the accelerometers measure (fitted scale {s:.2} ± {se:.2}, +1 expected): the gyroscope axes are negated relative to the accelerometer's"))
                .symptom("gyroscope and accelerometer rows pull the joint speeds in opposite directions: the angles drift off (KUKA trial 2: RMSDs 21–107° instead of 2–16°), the torques with them, a large NIS")
                .fix("negate the gyroscope columns (or fix the axis conversion that negated them)"),
        );
    }
}

/// What an accelerometer magnitude away from |g| means.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum AccelScale {
    G,
    MilliG,
    Free,
    Other,
}

/// One IMU whose accelerometer magnitude is not |g|.
#[derive(Debug)]
struct WrongScale {
    imu: String,
    kind: AccelScale,
    /// The magnitude, in the file's unit.
    magnitude: f64,
    /// Where it was measured.
    when: String,
}

/// The accelerometer magnitude of `ch` when it is not |g| (`unit`: rad/s per gyro reading unit).
fn accel_scale(ch: &kinefuse_io::ImuChannels, t: &[f64], len: usize, unit: f64, g: f64) -> Option<WrongScale> {
    let rest = quietest(&ch.gyro_radps, &ch.accel_mps2, len)
        .filter(|&(_, _, mw, mf, sf)| mw * unit < 0.1 && sf < 0.05 * mf.abs().max(1e-9));
    // A moving segment's median |f| exceeds |g| (centripetal, impacts): without a rest window only the unit
    // mistakes are decided, with a wider band.
    let (m, tol, when) = match rest {
        Some((a, b, mw, mf, _)) => {
            (mf, 1.15, format!("at rest, t = {:.2}–{:.2} s, |ω| {:.3} rad/s", t[a], t[b], mw * unit))
        }
        None => (median(ch.accel_mps2.iter().map(norm).collect())?, 1.6, "median; no rest window".to_string()),
    };
    let near = |h: f64| m / h > 1.0 / tol && m / h < tol;
    let kind = if near(g) {
        return None;
    } else if near(1.0) {
        AccelScale::G
    } else if near(1000.0) {
        AccelScale::MilliG
    } else if m < 0.3 * g {
        AccelScale::Free
    } else if rest.is_some() {
        AccelScale::Other
    } else {
        return None;
    };
    Some(WrongScale { imu: ch.name.clone(), kind, magnitude: m, when })
}

fn accel_finding(file: &str, kind: AccelScale, imus: &[&WrongScale], g: f64) -> Finding {
    let (what, symptom, fix) = match kind {
        AccelScale::G => (
            "the readings are in g",
            "the filter sees a gravity of 1 m/s² instead of 9.81: to explain it the segments turn away from their true tilt (angle RMSDs of hundreds of degrees), the torques lose the gravity load and the NIS per row is about 100× its usual value",
            "multiply the accelerometer columns by 9.80665 (standard gravity)",
        ),
        AccelScale::MilliG => (
            "the readings are in mg",
            "the filter sees a gravity 100× too large: angles and torques are nonsense and the filter diverges",
            "multiply the accelerometer columns by 0.00980665",
        ),
        AccelScale::Free => (
            "this looks like free acceleration (gravity removed, e.g. Xsens FreeAcceleration), not specific force",
            "the filter sees no gravity: it loses the segments' tilt (angle RMSDs of hundreds of degrees) and the torques miss the gravity load",
            "record the accelerometer's specific force (Xsens: Acceleration 0x4020, never FreeAcceleration 0x4030)",
        ),
        AccelScale::Other => (
            "a scale error or an uncalibrated sensor?",
            "the gravity the filter explains is off by the same factor: tilted segments, biased torques",
            "calibrate the accelerometer or fix its scale to m/s²",
        ),
    };
    let place = match imus {
        [one] => format!("{file}, columns {0}_ax, {0}_ay, {0}_az", one.imu),
        _ => format!("{file}, columns <imu>_ax, _ay, _az"),
    };
    let list: Vec<String> = imus.iter().map(|w| format!("{} {:.3} ({})", w.imu, w.magnitude, w.when)).collect();
    Finding::new(
        Severity::Error,
        "accel-units",
        place,
        format!("the accelerometer magnitude is not {g:.2} m/s² but {}: {what}", list.join(", ")),
    )
    .symptom(symptom)
    .fix(fix)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classify_scales() {
        assert_eq!(classify(1.02, 0.01), Scale::RadPerS);
        assert_eq!(classify(0.0175, 0.0004), Scale::DegPerS);
        assert_eq!(classify(-0.97, 0.05), Scale::Flipped);
        assert_eq!(classify(0.11, 0.01), Scale::Undecided);
        assert_eq!(classify(1.0, 0.5), Scale::Undecided);
    }
}
