//! Seeded pseudo-random numbers that are bit-identical on every platform.
//!
//! [`SplitMix64`] expands a seed; [`Rng`] is xoshiro256\*\* with uniform and standard-normal draws.
//! Normals use Marsaglia's polar method, which needs only `+ − × ÷`, `sqrt` (all correctly rounded by
//! IEEE 754) and a logarithm: [`portable_ln`] is written with those operations only, so no platform
//! `libm` is involved and the same seed gives the same bits everywhere.

/// SplitMix64 (Steele, Lea, Flood 2014): a 64-bit seed expander.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// Starts from `seed`.
    #[must_use]
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

/// xoshiro256\*\* (Blackman, Vigna 2018) with uniform and normal draws.
#[derive(Clone, Debug, PartialEq)]
pub struct Rng {
    s: [u64; 4],
    spare_normal: Option<f64>,
}

impl Rng {
    /// A generator seeded from `seed` (expanded with [`SplitMix64`]).
    #[must_use]
    pub fn new(seed: u64) -> Self {
        let mut sm = SplitMix64::new(seed);
        let mut s = [sm.next_u64(), sm.next_u64(), sm.next_u64(), sm.next_u64()];
        if s == [0; 4] {
            s[0] = 1;
        }
        Self { s, spare_normal: None }
    }

    /// An independent stream `stream` of the seed `seed` (used to give each sensor and each purpose its
    /// own stream, so that adding a sensor or changing a dropout probability leaves the other draws alone).
    #[must_use]
    pub fn stream(seed: u64, stream: u64) -> Self {
        let a = SplitMix64::new(seed).next_u64();
        let b = SplitMix64::new(stream ^ 0xD1B5_4A32_D192_ED03).next_u64();
        Self::new(a ^ b.rotate_left(17))
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal `N(0, 1)` (Marsaglia's polar method; values come in pairs).
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare_normal.take() {
            return z;
        }
        loop {
            let u = 2.0 * self.uniform() - 1.0;
            let v = 2.0 * self.uniform() - 1.0;
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                let f = (-2.0 * portable_ln(s) / s).sqrt();
                self.spare_normal = Some(v * f);
                return u * f;
            }
        }
    }
}

/// Natural logarithm of a positive finite `x` using only IEEE-754 basic operations (so the result is
/// the same on every platform); within a couple of ulp of `f64::ln`. Returns NaN for `x ≤ 0` or NaN,
/// `+∞` for `+∞`.
#[must_use]
pub fn portable_ln(x: f64) -> f64 {
    // ln 2 split as in fdlibm: LN2_HI has trailing zero bits, so `e · LN2_HI` is exact.
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    if x.is_nan() || x <= 0.0 {
        return f64::NAN;
    }
    if x.is_infinite() {
        return f64::INFINITY;
    }
    let mut x = x;
    let mut e: i64 = 0;
    if x < f64::MIN_POSITIVE {
        x *= 18_014_398_509_481_984.0; // 2^54
        e -= 54;
    }
    let bits = x.to_bits();
    e += ((bits >> 52) & 0x7ff) as i64 - 1023;
    let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000); // [1, 2)
    if m > std::f64::consts::SQRT_2 {
        m *= 0.5;
        e += 1;
    }
    // ln m = 2 atanh(s) = 2 (s + s³/3 + s⁵/5 + …), |s| ≤ 0.1716.
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let mut p = 1.0 / 25.0;
    for k in (0..12).rev() {
        p = 1.0 / (2 * k + 1) as f64 + s2 * p;
    }
    let ef = e as f64;
    ef * LN2_HI + (ef * LN2_LO + 2.0 * s * p)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn ln_matches_std() {
        let mut r = Rng::new(7);
        for i in 0..20_000 {
            let x = match i % 4 {
                0 => r.uniform(),
                1 => r.uniform() * 1e-200,
                2 => 1.0 + (r.uniform() - 0.5) * 1e-6,
                _ => r.uniform() * 1e200,
            };
            if x == 0.0 || x == 1.0 {
                continue;
            }
            let (a, b) = (portable_ln(x), x.ln());
            assert!((a - b).abs() <= 4.0 * f64::EPSILON * b.abs(), "ln({x:e}): {a} vs {b}");
        }
        assert_eq!(portable_ln(1.0), 0.0);
        assert!(portable_ln(0.0).is_nan() && portable_ln(-1.0).is_nan() && portable_ln(f64::NAN).is_nan());
        assert_eq!(portable_ln(f64::INFINITY), f64::INFINITY);
        assert!((portable_ln(5e-324) - (5e-324_f64).ln()).abs() < 1e-12);
    }

    #[test]
    fn golden_values_pin_the_streams() {
        // Bit patterns of the first draws: any change of the generator (and so of every synthetic trial)
        // shows up here.
        let mut r = Rng::new(42);
        let u: Vec<u64> = (0..3).map(|_| r.next_u64()).collect();
        let mut r = Rng::stream(42, 3);
        let n: Vec<u64> = (0..3).map(|_| r.normal().to_bits()).collect();
        assert_eq!(u, GOLDEN_U64, "{u:#x?}");
        assert_eq!(n, GOLDEN_NORMAL, "{n:#x?}");
    }

    const GOLDEN_U64: [u64; 3] = [0x1578_0b2e_0c2e_c716, 0x6104_d986_6d11_3a7e, 0xae17_5332_39e4_99a1];
    const GOLDEN_NORMAL: [u64; 3] = [0xbfd4_e2ba_fe1f_70ef, 0x4000_536a_2bd8_0810, 0x3fe8_7d86_795c_1f84];

    #[test]
    fn uniform_range_and_streams_differ() {
        let mut a = Rng::stream(1, 0);
        let mut b = Rng::stream(1, 1);
        let mut c = Rng::stream(2, 0);
        let (x, y, z) = (a.next_u64(), b.next_u64(), c.next_u64());
        assert!(x != y && x != z && y != z);
        let mut r = Rng::new(3);
        for _ in 0..10_000 {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
        }
    }
}
