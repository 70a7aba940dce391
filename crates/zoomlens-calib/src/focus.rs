//! Sharpness of a capture and the in-focus position of a focus sweep.
//!
//! The focus measure is the mean squared intensity gradient `E` (central differences,
//! both axes; a Tenengrad without the Sobel smoothing). For a scene of edges — a
//! checkerboard — blurred by a Gaussian of σ, the gradient energy of each edge is
//! `∝ 1/σ`, and a defocused lens has `σ² = σ₀² + κ² (t - t*)²` with the focus motor at
//! `t` and the sharp setting `t*` (the defocus disc grows linearly with the sensor's
//! distance from the image plane). So
//!
//! ```text
//! 1 / E²  ∝  σ₀² + κ² (t - t*)²
//! ```
//!
//! is a parabola in `t` whose vertex is the in-focus position. [`best_focus`] fits it by
//! least squares to the sweep's sharpest captures; a three-point parabola through `E`
//! itself (the usual peak interpolation) is biased whenever the peak falls between
//! samples, because `E` is not quadratic in `t`.

use faer::linalg::solvers::SolveLstsq;
use ndarray::ArrayView2;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Mean squared gradient of `img` (central differences over the interior), grey
/// levels² per pixel².
///
/// Errors: an image smaller than 3 x 3 or with non-finite pixels.
pub fn focus_measure(img: ArrayView2<'_, f32>) -> Result<f64> {
    imaging::image::validate(img, "capture")?;
    let (rows, cols) = img.dim();
    if rows < 3 || cols < 3 {
        return Err(Error::Insufficient(format!(
            "a {rows} x {cols} capture is too small for a focus measure (3 x 3 at least)"
        )));
    }
    let mut sum = 0.0f64;
    for y in 1..rows - 1 {
        let mut row_sum = 0.0f32;
        for x in 1..cols - 1 {
            let gx = 0.5 * (img[[y, x + 1]] - img[[y, x - 1]]);
            let gy = 0.5 * (img[[y + 1, x]] - img[[y - 1, x]]);
            row_sum += gx * gx + gy * gy;
        }
        sum += row_sum as f64;
    }
    Ok(sum / ((rows - 2) * (cols - 2)) as f64)
}

/// How [`best_focus`] reads the in-focus position off a sweep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum FocusMethod {
    /// Vertex of the least-squares parabola through `1/E²` (default; exact for a
    /// Gaussian-blurred edge scene, see the module doc).
    #[default]
    InverseSquare,
    /// Vertex of the parabola through `E` at the sharpest capture and its two
    /// neighbours: the common peak interpolation, for comparison.
    ThreePoint,
    /// The sharpest capture's position, uninterpolated.
    Sharpest,
}

/// Parameters of [`best_focus`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FocusConfig {
    /// Interpolation of the sweep (default [`FocusMethod::InverseSquare`]).
    pub method: FocusMethod,
    /// Sweep samples fitted around the sharpest one by
    /// [`FocusMethod::InverseSquare`] (default 5, at least 3).
    pub fit_points: usize,
}

impl Default for FocusConfig {
    fn default() -> Self {
        Self {
            method: FocusMethod::InverseSquare,
            fit_points: 5,
        }
    }
}

/// The in-focus motor position of a focus sweep from `(focus position, focus measure)`
/// pairs (any order; positions distinct): the vertex of the parabola `1/E²(t)` fitted
/// to the `cfg.fit_points` sweep samples nearest (in sweep order) to the sharpest one.
///
/// Errors: fewer than 3 samples, non-finite or non-positive measures, repeated
/// positions, or a sharpest sample at either end of the sweep (the sweep does not
/// bracket the sharp setting).
pub fn best_focus(samples: &[(f64, f64)], cfg: &FocusConfig) -> Result<f64> {
    if cfg.fit_points < 3 {
        return Err(Error::InvalidParameter {
            name: "fit_points",
            value: cfg.fit_points as f64,
            reason: "must be at least 3",
        });
    }
    if samples.len() < 3 {
        return Err(Error::Insufficient(format!(
            "a focus sweep needs 3 captures at least, got {}",
            samples.len()
        )));
    }
    let mut s: Vec<(f64, f64)> = samples.to_vec();
    for &(t, e) in &s {
        crate::error::finite("focus position", t)?;
        crate::error::positive("focus measure", e)?;
    }
    s.sort_by(|a, b| a.0.total_cmp(&b.0));
    if s.windows(2).any(|w| w[0].0 == w[1].0) {
        return Err(Error::Insufficient("repeated focus position in a sweep".into()));
    }
    let (peak, _) = s
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.1.total_cmp(&b.1.1))
        .ok_or(Error::Empty { what: "focus sweep" })?;
    if peak == 0 || peak == s.len() - 1 {
        return Err(Error::Insufficient(format!(
            "the sharpest capture (focus {}) is at the end of the sweep {}..{}: extend the sweep",
            s[peak].0,
            s[0].0,
            s[s.len() - 1].0
        )));
    }
    if cfg.method == FocusMethod::Sharpest {
        return Ok(s[peak].0);
    }
    let (n, power) = match cfg.method {
        FocusMethod::ThreePoint => (3, 1.0),
        _ => (cfg.fit_points.min(s.len()), -2.0),
    };
    let lo = peak.saturating_sub(n / 2).min(s.len() - n);
    let window = &s[lo..lo + n];
    // fit q(t) = a + b τ + c τ², τ = (t - t_peak) / spread, to (E / E_peak)^power:
    // 1/E² has its vertex at a minimum (c > 0), E at a maximum (c < 0)
    let t0 = s[peak].0;
    let spread = window.iter().map(|p| (p.0 - t0).abs()).fold(0.0, f64::max);
    let e0 = s[peak].1;
    let tau = |t: f64| (t - t0) / spread;
    let design = faer::Mat::<f64>::from_fn(n, 3, |k, j| tau(window[k].0).powi(j as i32));
    let rhs = faer::Mat::<f64>::from_fn(n, 1, |k, _| (window[k].1 / e0).powf(power));
    let x = design.col_piv_qr().solve_lstsq(&rhs);
    let (b, c) = (x[(1, 0)], x[(2, 0)]);
    if !(b.is_finite() && c.is_finite()) {
        return Err(Error::Singular("focus parabola"));
    }
    if c * -power <= 0.0 || c.is_nan() {
        return Err(Error::Insufficient(
            "the focus measure has no peak in the sweep (flat or noisy captures)".into(),
        ));
    }
    let vertex = -b / (2.0 * c);
    // the vertex stays within the fitted samples' span: beyond it the fit is a guess
    let tau_max = window.iter().map(|p| tau(p.0)).fold(f64::MIN, f64::max);
    let tau_min = window.iter().map(|p| tau(p.0)).fold(f64::MAX, f64::min);
    Ok(t0 + spread * vertex.clamp(tau_min, tau_max))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_the_vertex_of_an_edge_sweep() {
        // E ∝ 1 / sqrt(σ0² + κ² (t - t*)²), sampled off-centre
        let t_star = 103.3;
        let samples: Vec<(f64, f64)> = (0..9)
            .map(|k| {
                let t = 88.0 + 4.0 * k as f64;
                (t, 1.0 / (0.25 + 0.02 * (t - t_star).powi(2)).sqrt())
            })
            .collect();
        let t = best_focus(&samples, &FocusConfig::default()).unwrap();
        assert!((t - t_star).abs() < 1e-6, "{t}");
        // the three-point parabola through E is biased by the peak's shape, the
        // sharpest sample by the sampling
        let cfg = |method| FocusConfig {
            method,
            ..FocusConfig::default()
        };
        let three = best_focus(&samples, &cfg(FocusMethod::ThreePoint)).unwrap();
        assert!(
            (three - t_star).abs() > 0.01 && (three - t_star).abs() < 2.0,
            "{three}"
        );
        assert_eq!(best_focus(&samples, &cfg(FocusMethod::Sharpest)).unwrap(), 104.0);
    }

    #[test]
    fn a_sweep_that_does_not_bracket_focus_is_an_error() {
        let samples: Vec<(f64, f64)> = (0..5).map(|k| (k as f64, 1.0 + k as f64)).collect();
        assert!(matches!(
            best_focus(&samples, &FocusConfig::default()),
            Err(Error::Insufficient(_))
        ));
        assert!(best_focus(&samples[..2], &FocusConfig::default()).is_err());
    }
}
