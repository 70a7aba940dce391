//! Bursts of the calibration scenes, shared by the calibration examples.

use imaging::Image;
use imaging::forward::ForwardModel;
use imaging::geometry::Transform;
use imaging::scenes::{Scene, render};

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
