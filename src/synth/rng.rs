//! The generator's random numbers: SplitMix64 (Steele, Lea & Flood 2014).
//!
//! Owned rather than taken from `rand`, because a study must be the same
//! bytes for the same seed on every machine and every future build, and
//! `rand` does not promise that its generators' streams stay fixed across
//! versions.

/// A SplitMix64 stream.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A stream for `seed`, further separated by `stream` (skater, trial, …)
    /// so that adding a trial does not shift every later one.
    pub fn new(seed: u64, stream: &[u64]) -> Rng {
        let mut r = Rng(seed ^ 0x6F64_6168_5F73_796E);
        for &s in stream {
            let m = r.next_u64();
            r = Rng(m ^ s.wrapping_mul(0xD1B5_4A32_D192_ED03));
        }
        r
    }

    /// The stream that continues from a raw SplitMix64 state, for a caller
    /// that derives the state itself (a hash of names); [`Rng::new`] is the
    /// way to start from a seed.
    pub fn from_state(state: u64) -> Rng {
        Rng(state)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Normal with mean `mu` and standard deviation `sd` (Box–Muller).
    pub fn normal(&mut self, mu: f64, sd: f64) -> f64 {
        let u1 = self.unit().max(1e-300);
        let u2 = self.unit();
        mu + sd * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// An index in `0..n` (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.unit() * n as f64) as usize).min(n.saturating_sub(1))
    }

    /// A unit vector, uniform on the sphere.
    pub fn direction(&mut self) -> [f64; 3] {
        loop {
            let v = [self.normal(0.0, 1.0), self.normal(0.0, 1.0), self.normal(0.0, 1.0)];
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if n > 1e-6 {
                return v.map(|x| x / n);
            }
        }
    }
}
