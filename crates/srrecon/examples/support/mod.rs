//! Bursts of the calibration scenes, shared by the calibration examples.

// each example uses part of this module
#![allow(dead_code)]

use imaging::Image;
use imaging::forward::ForwardModel;
use imaging::geometry::Transform;
use imaging::resample::Psf;
use imaging::scenes::{Scene, render};

/// One evaluation burst: scene, imaging set-up and noise.
#[derive(Debug, Clone, Copy)]
pub struct Setup {
    pub scene: Scene,
    /// Scene seed (the forward model's noise and motion use `seed + 100`).
    pub seed: u64,
    pub scale: f64,
    /// Gaussian PSF sigma, HR pixels.
    pub psf_sigma: f64,
    pub frames: usize,
    pub noise_sigma: f64,
}

impl Setup {
    /// The set-up's PSF.
    pub fn psf(&self) -> Psf {
        Psf::Gaussian {
            sigma: self.psf_sigma,
        }
    }

    /// The forward model of the set-up (no illumination, uniform blur).
    pub fn model(&self) -> ForwardModel {
        ForwardModel {
            frames: self.frames,
            scale: self.scale,
            psf: self.psf(),
            noise_sigma: self.noise_sigma,
            seed: self.seed + 100,
            ..Default::default()
        }
    }
}

/// The 24 evaluation bursts of the examples, on scenes that are not the thesis's:
/// `mixed`, `foliage`, `text`, `texture` x (magnification 1.8 with 8 frames and PSF
/// sigma √2, as in ch 3.7.3; 2 with 6 frames and PSF sigma 1) x noise sigma 1, 3, 6.
pub fn evaluation_setups() -> Vec<Setup> {
    let mut v = Vec::new();
    for (i, scene) in [Scene::Mixed, Scene::Foliage, Scene::Text, Scene::Texture]
        .into_iter()
        .enumerate()
    {
        for (scale, psf_sigma, frames) in [(1.8, std::f64::consts::SQRT_2, 8), (2.0, 1.0, 6)] {
            for noise_sigma in [1.0, 3.0, 6.0] {
                v.push(Setup {
                    scene,
                    seed: 7 + i as u64,
                    scale,
                    psf_sigma,
                    frames,
                    noise_sigma,
                });
            }
        }
    }
    v
}

/// HR border left out of `eps_re`.
pub const MARGIN: usize = 8;
/// HR size of the calibration scenes.
pub const HR: (usize, usize) = (240, 240);

/// A simulated burst and the HR truth on its grid.
pub struct Burst {
    pub truth: Image,
    pub frames: Vec<Image>,
    pub transforms: Vec<Transform>,
}

/// Renders `scene` (seed `seed`, [`HR`]) and images it with `model`.
pub fn simulate(scene: Scene, seed: u64, model: &ForwardModel) -> Burst {
    let hr = render(scene, HR, seed).expect("render");
    let sim = model.simulate(hr.view()).expect("simulate");
    let hd = srrecon::frames::hr_dim(sim.frames[0].dim(), model.scale).expect("grid");
    Burst {
        truth: hr
            .slice(ndarray::s![..hd.0.min(HR.0), ..hd.1.min(HR.1)])
            .to_owned(),
        frames: sim.frames,
        transforms: sim.truth.iter().map(|t| t.transform).collect(),
    }
}

/// RMSE of `a` against `b` without the [`MARGIN`] border.
pub fn eps(a: &Image, b: &Image) -> f64 {
    let (h, w) = a.dim();
    let s = ndarray::s![MARGIN..h - MARGIN, MARGIN..w - MARGIN];
    imaging::metrics::rmse(a.slice(s), b.slice(s)).unwrap_or(f64::NAN)
}
