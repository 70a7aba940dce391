//! A tiny, version-independent deterministic sampler (SplitMix64) for data-set
//! parameters, so the generated benchmarks do not change when a `rand` upgrade changes
//! its generators. Noise inside images still comes from `imaging::noise` (seeded).

/// SplitMix64 (Steele, Lea, Flood 2014): a full-period 64-bit generator.
#[derive(Debug, Clone)]
pub struct Sampler(u64);

impl Sampler {
    /// A sampler from a seed and a path of integers (set, model, level, pair...), so that
    /// each item gets an independent stream no matter the order items are made in.
    pub fn new(seed: u64, path: &[u64]) -> Self {
        let mut s = Sampler(seed);
        for &p in path {
            s.0 ^= p.wrapping_mul(0x9E37_79B9_7F4A_7C15);
            s.next_u64();
        }
        s
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in `[a, b)`.
    pub fn uniform(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.unit()
    }

    /// Uniform in `[-r, r)`.
    pub fn symmetric(&mut self, r: f64) -> f64 {
        self.uniform(-r, r)
    }

    /// Uniform integer in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        (self.unit() * n as f64) as usize % n.max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<u64> = (0..4).map(|_| Sampler::new(1, &[2, 3]).next_u64()).collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]));
        assert_ne!(
            Sampler::new(1, &[2, 3]).next_u64(),
            Sampler::new(1, &[3, 2]).next_u64()
        );
        let mut s = Sampler::new(7, &[]);
        let mean = (0..20000).map(|_| s.unit()).sum::<f64>() / 20000.0;
        assert!((mean - 0.5).abs() < 0.01);
    }
}
