//! The seeded random source of the scene builders.
//!
//! A thin wrapper over `Xoshiro256PlusPlus` (a fixed, portable algorithm, so a seed
//! gives the same stream on every platform and release) whose range helpers never
//! panic, even on an empty range.

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

/// Seeded random numbers for scene layout.
pub(crate) struct Dice {
    rng: Xoshiro256PlusPlus,
}

impl Dice {
    /// A stream determined by `seed` and a per-use `salt` (so that different scenes
    /// rendered with the same seed do not share random numbers).
    pub(crate) fn new(seed: u64, salt: u64) -> Self {
        Self {
            rng: Xoshiro256PlusPlus::seed_from_u64(seed ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15)),
        }
    }

    /// Uniform in `[lo, hi)` (`lo` when the range is empty).
    pub(crate) fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let u: f64 = self.rng.random();
        if hi > lo { lo + (hi - lo) * u } else { lo }
    }

    /// Log-uniform in `[lo, hi)` for positive bounds: every scale equally likely.
    pub(crate) fn log_uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.uniform(lo.ln(), hi.ln()).exp()
    }

    /// Uniform integer in `lo..=hi` (`lo` when `hi < lo`).
    pub(crate) fn int(&mut self, lo: usize, hi: usize) -> usize {
        if hi <= lo {
            return lo;
        }
        let span = (hi - lo + 1) as u64;
        lo + (self.rng.random::<u64>() % span) as usize
    }

    /// `true` with probability `p`.
    pub(crate) fn chance(&mut self, p: f64) -> bool {
        self.rng.random::<f64>() < p
    }

    /// A standard normal deviate (Box–Muller).
    pub(crate) fn normal(&mut self) -> f64 {
        let u1: f64 = 1.0 - self.rng.random::<f64>(); // (0, 1]: log is finite
        let u2: f64 = self.rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// A fresh 64-bit seed for a sub-component (noise field, sub-scene).
    pub(crate) fn seed(&mut self) -> u64 {
        self.rng.random()
    }

    /// One element of `items`, or `fallback` if it is empty.
    pub(crate) fn pick<T: Copy>(&mut self, items: &[T], fallback: T) -> T {
        if items.is_empty() {
            return fallback;
        }
        items[self.int(0, items.len() - 1)]
    }

    /// Shuffles a slice in place (Fisher–Yates).
    pub(crate) fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = self.int(0, i);
            items.swap(i, j);
        }
    }
}
