//! Shared synthetic data for the integration tests.
#![allow(dead_code)]

use imaging::Image;
use imaging::geometry::Transform;
use ndarray::Array2;

/// A deterministic xorshift generator (tests only).
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E3779B97F4A7C15) | 1)
    }
    pub fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn gauss(&mut self) -> f64 {
        let (u, v) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// A textured HR scene: sinusoids of several frequencies, a bright square and a disc.
pub fn scene(dim: (usize, usize)) -> Image {
    Array2::from_shape_fn(dim, |(y, x)| {
        let (xf, yf) = (x as f32, y as f32);
        let mut v = 110.0 + 40.0 * (0.35 * xf + 0.1 * yf).sin() + 30.0 * (0.22 * yf - 0.15 * xf).cos();
        v += 20.0 * (0.9 * xf).sin() * (0.7 * yf).sin();
        let (w, h) = (dim.1 as f32, dim.0 as f32);
        if (xf - 0.3 * w).abs() < 0.12 * w && (yf - 0.35 * h).abs() < 0.1 * h {
            v += 50.0;
        }
        if (xf - 0.7 * w).hypot(yf - 0.65 * h) < 0.12 * w {
            v -= 45.0;
        }
        v
    })
}

/// `n` small affine motions (about the LR centre) with sub-pixel shifts; frame 0 is
/// the identity.
pub fn motions(n: usize, lr: (usize, usize), seed: u64) -> Vec<Transform> {
    let mut rng = Rng::new(seed);
    let (cx, cy) = (lr.1 as f64 / 2.0, lr.0 as f64 / 2.0);
    (0..n)
        .map(|k| {
            if k == 0 {
                return Transform::identity();
            }
            let mut r = |a: f64| a * (2.0 * rng.uniform() - 1.0);
            let (ang, s, sh) = (r(0.03), 1.0 + r(0.02), r(0.01));
            let (c, si) = (ang.cos(), ang.sin());
            Transform::affine(s * c, -s * si + sh, s * si, s * c, r(1.5), r(1.5)).about_point(cx, cy)
        })
        .collect()
}

pub fn rmse(a: &Image, b: &Image) -> f64 {
    assert_eq!(a.dim(), b.dim());
    (a.iter()
        .zip(b.iter())
        .map(|(a, b)| ((a - b) as f64).powi(2))
        .sum::<f64>()
        / a.len() as f64)
        .sqrt()
}

/// RMSE over the interior (a border of `m` pixels left out).
pub fn rmse_inner(a: &Image, b: &Image, m: usize) -> f64 {
    let (h, w) = a.dim();
    let s = ndarray::s![m..h - m, m..w - m];
    rmse(&a.slice(s).to_owned(), &b.slice(s).to_owned())
}

pub fn add_noise(img: &Image, sigma: f64, seed: u64) -> Image {
    let mut rng = Rng::new(seed);
    img.mapv(|v| v + (sigma * rng.gauss()) as f32)
}

/// Every frame with its own white noise: frame `k` gets [`add_noise`] with `seed + k`.
pub fn add_noise_to_burst(frames: &[Image], sigma: f64, seed: u64) -> Vec<Image> {
    frames
        .iter()
        .enumerate()
        .map(|(k, f)| add_noise(f, sigma, seed + k as u64))
        .collect()
}
