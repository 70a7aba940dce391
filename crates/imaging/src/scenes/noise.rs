//! Seeded 2-D gradient noise and its fractal sums (fBm), the natural-texture primitive
//! of the scenes.
//!
//! Gradient noise is Perlin's construction: a pseudo-random unit gradient at every
//! integer lattice point (from a hash of the point and a seed, so the field is a pure
//! function with no tables or state), dot products with the offsets to the four corners
//! of the cell, blended with the quintic fade `6t⁵ − 15t⁴ + 10t³`. Its spectrum is
//! concentrated around one cycle per lattice cell, so an octave of frequency `f`
//! (cycles per pixel) is close to band-limited at `f`.

/// 16 unit gradients at multiples of 22.5° (cos, sin).
const GRADIENTS: [(f64, f64); 16] = [
    (1.0, 0.0),
    (0.923_879_532_511_286_7, 0.382_683_432_365_089_8),
    (std::f64::consts::FRAC_1_SQRT_2, std::f64::consts::FRAC_1_SQRT_2),
    (0.382_683_432_365_089_8, 0.923_879_532_511_286_7),
    (0.0, 1.0),
    (-0.382_683_432_365_089_8, 0.923_879_532_511_286_7),
    (-std::f64::consts::FRAC_1_SQRT_2, std::f64::consts::FRAC_1_SQRT_2),
    (-0.923_879_532_511_286_7, 0.382_683_432_365_089_8),
    (-1.0, 0.0),
    (-0.923_879_532_511_286_7, -0.382_683_432_365_089_8),
    (-std::f64::consts::FRAC_1_SQRT_2, -std::f64::consts::FRAC_1_SQRT_2),
    (-0.382_683_432_365_089_8, -0.923_879_532_511_286_7),
    (0.0, -1.0),
    (0.382_683_432_365_089_8, -0.923_879_532_511_286_7),
    (std::f64::consts::FRAC_1_SQRT_2, -std::f64::consts::FRAC_1_SQRT_2),
    (0.923_879_532_511_286_7, -0.382_683_432_365_089_8),
];

/// The peak of raw 2-D gradient noise is `√0.5`; this maps it to about ±1.
const NOISE_GAIN: f64 = std::f64::consts::SQRT_2;

/// A 64-bit mix of a lattice point and a seed (SplitMix64 finaliser).
#[inline]
fn hash(ix: i64, iy: i64, seed: u64) -> u64 {
    let mut h = seed
        ^ (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h = (h ^ (h >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h = (h ^ (h >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    h ^ (h >> 31)
}

#[inline]
fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

#[inline]
fn corner(ix: i64, iy: i64, seed: u64, dx: f64, dy: f64) -> f64 {
    // the top bits are the best mixed
    let (gx, gy) = GRADIENTS[(hash(ix, iy, seed) >> 60) as usize];
    gx * dx + gy * dy
}

/// Gradient noise at `(x, y)` (lattice units), roughly in `[-1, 1]`, zero at lattice
/// points.
#[inline]
pub(crate) fn gradient_noise(x: f64, y: f64, seed: u64) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i64, fy as i64);
    let (tx, ty) = (x - fx, y - fy);
    let n00 = corner(ix, iy, seed, tx, ty);
    let n10 = corner(ix + 1, iy, seed, tx - 1.0, ty);
    let n01 = corner(ix, iy + 1, seed, tx, ty - 1.0);
    let n11 = corner(ix + 1, iy + 1, seed, tx - 1.0, ty - 1.0);
    let (u, v) = (fade(tx), fade(ty));
    let a = n00 + u * (n10 - n00);
    let b = n01 + u * (n11 - n01);
    NOISE_GAIN * (a + v * (b - a))
}

/// Fractional Brownian motion: a sum of gradient-noise octaves, each `lacunarity` times
/// the frequency and `gain` times the amplitude of the previous one, normalised so the
/// result is roughly in `[-1, 1]`. Each octave's lattice is rotated and offset so the
/// octaves' grids do not line up.
#[derive(Debug, Clone)]
pub(crate) struct Fbm {
    /// Frequency of the first octave, cycles per pixel.
    pub base_frequency: f64,
    /// Number of octaves (≥ 1).
    pub octaves: usize,
    /// Frequency ratio between octaves.
    pub lacunarity: f64,
    /// Amplitude ratio between octaves.
    pub gain: f64,
    /// Seed of the lattice gradients.
    pub seed: u64,
}

/// Rotation between successive octaves (radians): irrational-looking so that octave
/// grids never align.
const OCTAVE_ROTATION: f64 = 0.6435;

impl Fbm {
    /// `octaves` octaves from `base_frequency` with the usual lacunarity 2 and gain 0.5,
    /// but never above `max_frequency` (cycles/pixel): octaves whose frequency would
    /// alias on the pixel grid are left out.
    pub(crate) fn band_limited(base_frequency: f64, octaves: usize, max_frequency: f64, seed: u64) -> Self {
        let mut n = 1;
        let mut f = base_frequency * 2.0;
        while n < octaves && f <= max_frequency {
            n += 1;
            f *= 2.0;
        }
        Self {
            base_frequency,
            octaves: n,
            lacunarity: 2.0,
            gain: 0.5,
            seed,
        }
    }

    /// The field at `(x, y)` pixels.
    pub(crate) fn at(&self, x: f64, y: f64) -> f64 {
        let (rs, rc) = OCTAVE_ROTATION.sin_cos();
        let (mut px, mut py) = (x * self.base_frequency, y * self.base_frequency);
        let mut amp = 1.0;
        let mut sum = 0.0;
        let mut norm = 0.0;
        for k in 0..self.octaves {
            let seed = self.seed.wrapping_add(k as u64);
            sum += amp * gradient_noise(px + 17.3 * k as f64, py - 9.1 * k as f64, seed);
            norm += amp;
            amp *= self.gain;
            // rotate and scale the domain for the next octave
            let (qx, qy) = (rc * px - rs * py, rs * px + rc * py);
            px = qx * self.lacunarity;
            py = qy * self.lacunarity;
        }
        if norm > 0.0 { sum / norm } else { 0.0 }
    }

    /// Ridged variant: `1 − 2|noise|` per octave (sharp creases, rock- or bark-like),
    /// roughly in `[-1, 1]`.
    pub(crate) fn ridged_at(&self, x: f64, y: f64) -> f64 {
        let (rs, rc) = OCTAVE_ROTATION.sin_cos();
        let (mut px, mut py) = (x * self.base_frequency, y * self.base_frequency);
        let mut amp = 1.0;
        let mut sum = 0.0;
        let mut norm = 0.0;
        for k in 0..self.octaves {
            let seed = self.seed.wrapping_add(0x5EED + k as u64);
            let n = gradient_noise(px - 3.7 * k as f64, py + 11.9 * k as f64, seed);
            sum += amp * (1.0 - 2.0 * n.abs());
            norm += amp;
            amp *= self.gain;
            let (qx, qy) = (rc * px - rs * py, rs * px + rc * py);
            px = qx * self.lacunarity;
            py = qy * self.lacunarity;
        }
        if norm > 0.0 { sum / norm } else { 0.0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_zero_on_the_lattice_bounded_and_seeded() {
        for ix in -3..3 {
            for iy in -3..3 {
                assert!(gradient_noise(ix as f64, iy as f64, 5).abs() < 1e-12);
            }
        }
        let mut max = 0.0f64;
        let mut differs = false;
        for k in 0..2000 {
            let (x, y) = (k as f64 * 0.137, k as f64 * 0.071 - 40.0);
            let v = gradient_noise(x, y, 1);
            max = max.max(v.abs());
            differs |= (v - gradient_noise(x, y, 2)).abs() > 1e-6;
        }
        assert!(max <= 1.0 + 1e-9 && max > 0.3, "{max}");
        assert!(differs);
    }

    #[test]
    fn band_limited_fbm_drops_aliasing_octaves() {
        let f = Fbm::band_limited(1.0 / 32.0, 10, 0.3, 0);
        // 1/32, 1/16, 1/8, 1/4 fit under 0.3; 1/2 does not
        assert_eq!(f.octaves, 4);
    }
}
