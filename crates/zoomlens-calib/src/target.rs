//! Simulated captures of a planar checkerboard through a [`ThinLensZoom`].
//!
//! The board stands fronto-parallel at distance `d`, centred on the optical axis. A
//! camera pixel `(x, y)` sees the board point `X = (x - c_x) p / m` mm (likewise `Y`),
//! `c` the principal point, `p` the pixel pitch, `m` the magnification; each pixel
//! integrates its area (supersampled box), the lens blurs by its focused blur and the
//! defocus disc, then Gaussian noise and 8-bit rounding follow.

use imaging::Image;
use ndarray::Array2;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Result, non_negative, positive};
use crate::lens::ThinLensZoom;

/// A simulated capture's target and sensor. `Default`: 25 mm squares, grey levels 40
/// and 210, a 320 x 240 sensor, noise σ 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CaptureConfig {
    /// Image size `(rows, cols)` (default (240, 320)).
    pub dim: (usize, usize),
    /// Checkerboard square side, mm on the board (default 25).
    pub square_mm: f64,
    /// Grey level of the dark squares, 0..255 (default 40).
    pub dark: f32,
    /// Grey level of the light squares, 0..255 (default 210).
    pub light: f32,
    /// Supersampling per pixel axis for the area integration (default 4).
    pub supersample: usize,
    /// Additive Gaussian noise σ, grey levels (default 1).
    pub noise_sigma: f64,
    /// Noise seed (default 0).
    pub seed: u64,
}

impl Default for CaptureConfig {
    fn default() -> Self {
        Self {
            dim: (240, 320),
            square_mm: 25.0,
            dark: 40.0,
            light: 210.0,
            supersample: 4,
            noise_sigma: 1.0,
            seed: 0,
        }
    }
}

impl CaptureConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if self.dim.0 == 0 || self.dim.1 == 0 {
            return Err(crate::Error::Empty { what: "capture size" });
        }
        positive("square_mm", self.square_mm)?;
        positive("supersample", self.supersample as f64)?;
        non_negative("noise_sigma", self.noise_sigma)?;
        crate::error::finite("dark", self.dark as f64)?;
        crate::error::finite("light", self.light as f64)?;
        Ok(())
    }
}

/// Renders the checkerboard at `distance_m` metres seen with the lens at
/// `(zoom, focus)` (motor positions).
///
/// ```
/// use zoomlens_calib::lens::ThinLensZoom;
/// use zoomlens_calib::target::{CaptureConfig, render_capture};
/// let lens = ThinLensZoom::default();
/// let t = lens.focus_position(0.0, 2.0)?;
/// let img = render_capture(&lens, &CaptureConfig::default(), 2.0, 0.0, t)?;
/// assert_eq!(img.dim(), (240, 320));
/// # Ok::<(), zoomlens_calib::Error>(())
/// ```
pub fn render_capture(
    lens: &ThinLensZoom,
    cfg: &CaptureConfig,
    distance_m: f64,
    zoom: f64,
    focus: f64,
) -> Result<Image> {
    lens.validate()?;
    cfg.validate()?;
    crate::error::finite("zoom", zoom)?;
    crate::error::finite("focus", focus)?;
    let m = lens.magnification(distance_m, zoom, focus)?;
    positive("magnification (focus past the lens's range)", m)?;
    let blur = lens.blur_px(distance_m, zoom, focus)?;
    let (rows, cols) = cfg.dim;
    let (ox, oy) = lens.principal_point_offset(zoom);
    // pixel centres at integers (DESIGN.md); the image centre at ((cols-1)/2, (rows-1)/2)
    let cx = (cols as f64 - 1.0) / 2.0 + ox;
    let cy = (rows as f64 - 1.0) / 2.0 + oy;
    // board mm per sensor pixel
    let mm_per_px = lens.pixel_pitch_mm / m;
    let n = cfg.supersample;
    let step = 1.0 / n as f64;
    let offsets: Vec<f64> = (0..n).map(|k| (k as f64 + 0.5) * step - 0.5).collect();
    let mut sharp = Array2::<f32>::zeros(cfg.dim);
    sharp
        .axis_iter_mut(ndarray::Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut row)| {
            for (x, v) in row.iter_mut().enumerate() {
                let mut light = 0usize;
                for &dy in &offsets {
                    let by = (y as f64 + dy - cy) * mm_per_px / cfg.square_mm;
                    for &dx in &offsets {
                        let bx = (x as f64 + dx - cx) * mm_per_px / cfg.square_mm;
                        let parity = (bx.floor() as i64 + by.floor() as i64).rem_euclid(2);
                        light += parity as usize;
                    }
                }
                let frac = light as f32 / (n * n) as f32;
                *v = cfg.dark + (cfg.light - cfg.dark) * frac;
            }
        });
    let blurred = imaging::blur::gaussian_blur(sharp.view(), blur)?;
    let noisy = imaging::noise::add_gaussian_noise(blurred.view(), cfg.noise_sigma, cfg.seed)?;
    Ok(imaging::noise::quantize_u8(noisy.view()))
}
