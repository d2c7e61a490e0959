//! The host/device clock fit on synthetic data: 50 ppm drift, exponential one-sided latency, a few
//! large positive stalls and two negative outliers. Prints the errors quoted in docs/timing.md
//! (`cargo test -p kinefuse-protocols --test clock_fit -- --nocapture`).

use kinefuse_protocols::clock::{ClockFit, ClockFitConfig};

/// SplitMix64: small, seeded, good enough for test noise.
struct Rng(u64);
impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn exp(&mut self, mean: f64) -> f64 {
        -mean * self.uniform().ln()
    }
}

struct Outcome {
    max_err_us: f64,
    rms_err_us: f64,
    naive_rms_us: f64,
    slope_ppm: f64,
}

/// 10 min at 100 Hz; host = 5 s + (1 + 50 ppm)·device + 100 µs + Exp(400 µs); 10 stalls of +20 ms,
/// 2 host-clock glitches of −3 ms. Errors are against the lower envelope (truth + 100 µs), measured on
/// the online estimate at each sample after the first window (60 s).
fn run(seed: u64) -> Outcome {
    let mut rng = Rng(seed);
    let mut fit = ClockFit::new(ClockFitConfig::default());
    let drift = 50e-6;
    let (n, period_ns) = (60_000u64, 10_000_000u64);
    let device0 = 123_456_789_000u64;
    let (mut sum2, mut max, mut count) = (0.0, 0.0f64, 0u64);
    let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
    let mut pts = Vec::new();
    for k in 0..n {
        let dev = device0 + k * period_ns;
        let truth = 5e9 + (1.0 + drift) * (dev - device0) as f64;
        let mut lat = 100_000.0 + rng.exp(400_000.0);
        if k % 6000 == 3000 {
            lat += 20e6;
        }
        if k == 20_000 || k == 45_000 {
            lat = -3e6;
        }
        let host = (truth + lat) as u64;
        fit.push(dev, host);
        let x = (dev - device0) as f64;
        pts.push((x, truth));
        (sx, sy, sxx, sxy) = (sx + x, sy + host as f64, sxx + x * x, sxy + x * host as f64);
        if k >= 6000 {
            let e = fit.host_ns(dev).expect("fitted") - (truth + 100_000.0);
            sum2 += e * e;
            max = max.max(e.abs());
            count += 1;
        }
    }
    // Naive least squares over all samples (what one gets without the min filter).
    let nf = n as f64;
    let b = (nf * sxy - sx * sy) / (nf * sxx - sx * sx);
    let a = (sy - b * sx) / nf;
    let naive_rms = (pts.iter().map(|(x, t)| (a + b * x - (t + 100_000.0)).powi(2)).sum::<f64>() / nf).sqrt();
    Outcome {
        max_err_us: max / 1e3,
        rms_err_us: (sum2 / count as f64).sqrt() / 1e3,
        naive_rms_us: naive_rms / 1e3,
        slope_ppm: (fit.slope() - 1.0) * 1e6,
    }
}

#[test]
fn min_filter_fit_tracks_drift_under_one_sided_latency() {
    for seed in [1u64, 2, 3] {
        let o = run(seed);
        println!(
            "seed {seed}: online fit error rms {:.1} µs, max {:.1} µs; slope {:.2} ppm (true 50); naive LS rms {:.1} µs",
            o.rms_err_us, o.max_err_us, o.slope_ppm, o.naive_rms_us
        );
        assert!(o.rms_err_us < 10.0, "rms {}", o.rms_err_us);
        assert!(o.max_err_us < 20.0, "max {}", o.max_err_us);
        assert!((o.slope_ppm - 50.0).abs() < 1.0, "slope {}", o.slope_ppm);
        assert!(o.naive_rms_us > 300.0, "the naive fit is biased by the mean latency");
    }
}

#[test]
fn fit_follows_a_drift_change() {
    let mut fit = ClockFit::new(ClockFitConfig::default());
    let mut rng = Rng(9);
    let mut host = 0.0;
    for k in 0..40_000u64 {
        let dev = k * 10_000_000;
        // Drift changes from +50 to −30 ppm at 200 s (a temperature step).
        let rate = if k < 20_000 { 1.0 + 50e-6 } else { 1.0 - 30e-6 };
        host += rate * 10_000_000.0;
        fit.push(dev, (host + 50_000.0 + rng.exp(300_000.0)) as u64);
    }
    assert!(((fit.slope() - 1.0) * 1e6 + 30.0).abs() < 1.0, "slope {} ppm", (fit.slope() - 1.0) * 1e6);
}
