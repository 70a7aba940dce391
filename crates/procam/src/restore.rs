//! Depixelation and deblurring (section 5.4.1) and high-resolution projector
//! virtualisation (section 5.4.2).
//!
//! **Values.** Each indexed projected pixel gets the brightness its cell would have
//! without gaps and defocus: by default fitted with the re-formation model
//! ([`CellValues::ModelFit`], [`crate::cellfit`]: depixelation and deblurring at once),
//! or, as in the thesis, the mean of the capture over a `(2r + 1) x (2r + 1)` window at
//! the centre-high-pixel ([`CellValues::CentreWindow`], 3 x 3 there), which the gaps
//! and the defocus bias low.
//!
//! **Depixelation** ([`RestoreConfig::virtualize`] = 1). Every point of the camera's
//! image takes the value of the projected pixel whose quadrilateral holds it: the
//! lattice cell its continuous lattice coordinates
//! ([`crate::lattice::Lattice::coordinates`]) round to. This is the capture of eq 5.2,
//! where each projector pixel lights its whole cell; a camera pixel integrates it over
//! its area ([`RestoreConfig::pixel_samples`] points a side), so a pixel on a cell
//! border gets the cells' mean weighted by how much of it each covers (`cargo xtask
//! tables`: 5–14 % lower ε on every case but the strongly defocused one, whose error
//! is the unobservable fill factor's).
//!
//! **Virtualisation** (`virtualize = K > 1`). A projector with `K x K` pixels in each
//! cell is simulated: the new pixels sit uniformly in the cell, at lattice coordinates
//! `(m + 0.5) / K - 0.5` from its centre, `m = 0..K-1`, and take values interpolated
//! bilinearly between the four surrounding centre-high-pixels (missing ones left out of
//! the weights). Every camera pixel takes the value of the new pixel whose sub-cell
//! holds it: a smoother restoration with the same brightness.
//!
//! **Textured scenes.** The restoration above is that of a uniform screen. On a scene
//! of albedo `a(p)` the capture is `a(p) M(p)`, with `M` the model capture of the fit;
//! with [`RestoreConfig::texture`] `t > 0` the albedo is estimated by weighted least
//! squares over a Gaussian window, `â = G * (y M) / G * (M²)` (the gaps, where `M` is
//! small, count little), and the restoration becomes `v (1 - t + t â)`: the scene's
//! texture under a projector without gaps. With the centre-window values (no model)
//! a high-pixel instead keeps `t` of its own value, `(1 - t) v + t y` (the thesis's
//! "weighted mean of its original value and the corresponding center-high-pixel
//! value"), and low-pixels take `v`.
//!
//! Camera pixels farther than two periods from every indexed centre (outside the
//! projection) keep their captured value.

use imaging::blur::gaussian_blur;
use imaging::{ColorImage, Image};
use ndarray::{Array2, ArrayView2, ArrayView3, Axis, Zip};

use crate::cellfit::{CellFitConfig, Footprint, fit_cells, fit_footprint, model_image};
use crate::error::{Error, Result, positive, validate_image};
use crate::lattice::Lattice;

/// How the cell values are obtained.
#[derive(Debug, Clone, PartialEq)]
pub enum CellValues {
    /// Mean of the capture over the `(2 radius + 1)²` window at the centre (the thesis:
    /// radius 1).
    CentreWindow {
        /// Window radius, pixels.
        radius: usize,
    },
    /// Least-squares fit of the re-formation model (default).
    ModelFit(CellFitConfig),
}

impl Default for CellValues {
    fn default() -> Self {
        CellValues::ModelFit(CellFitConfig::default())
    }
}

/// Parameters of [`restore`].
#[derive(Debug, Clone, PartialEq)]
pub struct RestoreConfig {
    /// Cell values. Default [`CellValues::ModelFit`].
    pub values: CellValues,
    /// New projector pixels per cell side, `K >= 1` (1: plain depixelation). Default 1.
    pub virtualize: usize,
    /// Share of the scene texture restored, in `[0, 1]` (0: a uniform screen, every
    /// pixel of a cell the same). Default 1: real scenes have texture, and the albedo
    /// estimate also absorbs part of what the model fit leaves (`cargo xtask tables`,
    /// column "texture 0": 11.94 -> 10.46 grey levels RMS on the textured case, 10.82
    /// -> 10.67 on the untextured `focus` case, 7 of 9 cases better; `curved` and `dim`
    /// 3–4 % worse).
    pub texture: f32,
    /// Standard deviation of the albedo window, lattice periods (`> 0`). Default 0.2:
    /// fine texture inside a cell, while the gaps still borrow from the lit parts.
    pub texture_window: f64,
    /// Samples per camera pixel side of the area integral (`>= 1`; 1: each pixel the
    /// value at its centre). Default 4. A camera pixel integrates the light over its
    /// area, so one that straddles a cell border sees both cells, as in the capture of
    /// eq 5.2; with a few camera pixels per period most pixels touch a border (module
    /// docs, "Depixelation").
    pub pixel_samples: usize,
}

impl Default for RestoreConfig {
    fn default() -> Self {
        Self {
            values: CellValues::default(),
            virtualize: 1,
            texture: 1.0,
            texture_window: 0.2,
            pixel_samples: 4,
        }
    }
}

impl RestoreConfig {
    fn validate(&self) -> Result<()> {
        if self.virtualize == 0 {
            return Err(Error::InvalidParameter {
                name: "virtualize",
                value: 0.0,
                reason: "must be >= 1",
            });
        }
        if self.pixel_samples == 0 {
            return Err(Error::InvalidParameter {
                name: "pixel_samples",
                value: 0.0,
                reason: "must be >= 1",
            });
        }
        if !(0.0..=1.0).contains(&self.texture) {
            return Err(Error::InvalidParameter {
                name: "texture",
                value: self.texture as f64,
                reason: "must be in [0, 1]",
            });
        }
        positive("texture_window", self.texture_window)
    }
}

/// A restored capture.
#[derive(Debug, Clone)]
pub struct Restored<I> {
    /// The restored image.
    pub image: I,
    /// The footprint of the model fit (`None` with centre-window values).
    pub footprint: Option<Footprint>,
    /// The ambient light of the model fit, per channel (empty with centre-window values).
    pub ambient: Vec<f64>,
}

/// The mean of `img` over the window of radius `r` at `(x, y)`, clipped to the image.
fn window_mean(img: ArrayView2<'_, f32>, x: f64, y: f64, r: usize) -> f32 {
    let (h, w) = img.dim();
    let (cx, cy) = (
        x.round().clamp(0.0, (w - 1) as f64) as usize,
        y.round().clamp(0.0, (h - 1) as f64) as usize,
    );
    let (x0, x1) = (cx.saturating_sub(r), (cx + r + 1).min(w));
    let (y0, y1) = (cy.saturating_sub(r), (cy + r + 1).min(h));
    let win = img.slice(ndarray::s![y0..y1, x0..x1]);
    win.sum() / win.len() as f32
}

/// The lattice coordinates of every camera pixel (NaN where no centre is near).
pub(crate) fn coordinates(lattice: &Lattice, dim: (usize, usize)) -> Array2<[f32; 2]> {
    let mut out = Array2::from_elem(dim, [f32::NAN; 2]);
    Zip::indexed(&mut out).par_for_each(|(y, x), c| {
        if let Some([u, v]) = lattice.coordinates(x as f64, y as f64) {
            *c = [u as f32, v as f32];
        }
    });
    out
}

/// The cell-filled image: each pixel the mean over `samples x samples` points of its
/// area of the value of the cell (or, with `virtualize > 1`, of the sub-cell
/// interpolated between centres) each point lies in (NaN off the lattice). The points'
/// lattice coordinates come from the pixel's through the local Jacobian of `coords`
/// (central differences); where a neighbour is off the lattice the pixel takes the
/// value at its centre.
fn fill_cells(
    lattice: &Lattice,
    coords: &Array2<[f32; 2]>,
    values: &[f32],
    virtualize: usize,
    samples: usize,
) -> Image {
    let value = |i: i64, j: i64| lattice.position(i, j).and_then(|k| values.get(k).copied());
    let k = virtualize as f32;
    // the value a projector with K x K pixels per cell shows at (u, v)
    let at = |u: f32, v: f32| -> Option<f32> {
        let own = value(u.round() as i64, v.round() as i64)?;
        if virtualize == 1 {
            return Some(own);
        }
        // the sub-cell centre holding (u, v), then bilinear between centres
        let sub = |c: f32| ((c + 0.5) * k).floor().mul_add(1.0 / k, 0.5 / k - 0.5);
        let (su, sv) = (sub(u), sub(v));
        let (i0, j0) = (su.floor() as i64, sv.floor() as i64);
        let (fu, fv) = (su - i0 as f32, sv - j0 as f32);
        let mut acc = 0.0f32;
        let mut wsum = 0.0f32;
        for (di, dj, w) in [
            (0, 0, (1.0 - fu) * (1.0 - fv)),
            (1, 0, fu * (1.0 - fv)),
            (0, 1, (1.0 - fu) * fv),
            (1, 1, fu * fv),
        ] {
            if let Some(val) = value(i0 + di, j0 + dj) {
                acc += w * val;
                wsum += w;
            }
        }
        Some(if wsum > ALL_CORNERS_MISSING {
            acc / wsum
        } else {
            own
        })
    };
    let (h, w) = coords.dim();
    let lattice_at = |y: usize, x: usize| coords.get([y, x]).copied().filter(|c| c[0].is_finite());
    // d(u, v) / d(x, y) by central differences; None at the lattice's edge
    let jacobian = |y: usize, x: usize| -> Option<[[f32; 2]; 2]> {
        if x == 0 || y == 0 || x + 1 >= w || y + 1 >= h {
            return None;
        }
        let (l, r) = (lattice_at(y, x - 1)?, lattice_at(y, x + 1)?);
        let (t, b) = (lattice_at(y - 1, x)?, lattice_at(y + 1, x)?);
        Some([
            [0.5 * (r[0] - l[0]), 0.5 * (b[0] - t[0])],
            [0.5 * (r[1] - l[1]), 0.5 * (b[1] - t[1])],
        ])
    };
    let n = samples.max(1);
    let offsets: Vec<f32> = (0..n).map(|m| (m as f32 + 0.5) / n as f32 - 0.5).collect();
    let mut out = Image::from_elem(coords.dim(), f32::NAN);
    Zip::indexed(&mut out)
        .and(coords)
        .par_for_each(|(y, x), o, &[u, v]| {
            if !u.is_finite() {
                return;
            }
            // a pixel outside every indexed cell (past the projection's edge) is left alone
            let Some(centre) = at(u, v) else {
                return;
            };
            *o = match jacobian(y, x).filter(|_| n > 1) {
                None => centre,
                Some(jac) => {
                    let (mut acc, mut count) = (0.0f32, 0usize);
                    for &dy in &offsets {
                        for &dx in &offsets {
                            let su = u + jac[0][0] * dx + jac[0][1] * dy;
                            let sv = v + jac[1][0] * dx + jac[1][1] * dy;
                            if let Some(val) = at(su, sv) {
                                acc += val;
                                count += 1;
                            }
                        }
                    }
                    if count > 0 { acc / count as f32 } else { centre }
                }
            };
        });
    out
}

/// Interpolation weight below which no corner of a sub-cell counts as present.
const ALL_CORNERS_MISSING: f32 = 1e-6;

/// The albedo estimate `G * (y M) / G * (M²)` (1 off the lattice).
fn albedo(img: ArrayView2<'_, f32>, model: &Image, sigma: f64) -> Result<Image> {
    let ym = Zip::from(img)
        .and(model)
        .map_collect(|&y, &m| if m.is_finite() { y * m } else { 0.0 });
    let mm = model.mapv(|m| if m.is_finite() { m * m } else { 0.0 });
    let (num, den) = (gaussian_blur(ym.view(), sigma)?, gaussian_blur(mm.view(), sigma)?);
    Ok(Zip::from(&num)
        .and(&den)
        .map_collect(|&n, &d| if d > f32::EPSILON { n / d } else { 1.0 }))
}

/// Restores one channel; `footprint` is the model's (fitted once per capture).
fn restore_channel(
    img: ArrayView2<'_, f32>,
    high: ArrayView2<'_, bool>,
    lattice: &Lattice,
    coords: &Array2<[f32; 2]>,
    footprint: Option<Footprint>,
    config: &RestoreConfig,
) -> Result<(Image, Option<f64>)> {
    let t = config.texture;
    let (values, model, ambient) = match (&config.values, footprint) {
        (CellValues::ModelFit(cf), Some(fp)) => {
            let fit = fit_cells(img, coords, lattice, fp, cf)?;
            let model = (t > 0.0).then(|| model_image(coords, lattice, &fit));
            (fit.values, model, Some(fit.ambient))
        }
        (CellValues::CentreWindow { radius }, _) => {
            let v = lattice
                .centres
                .iter()
                .map(|c| window_mean(img, c.x, c.y, *radius))
                .collect();
            (v, None, None)
        }
        (CellValues::ModelFit(_), None) => return Err(Error::NoLattice("the model fit needs a footprint")),
    };
    let filled = fill_cells(lattice, coords, &values, config.virtualize, config.pixel_samples);
    let mut out = img.to_owned();
    match model {
        Some(m) => {
            let a = albedo(img, &m, config.texture_window * lattice.period)?;
            Zip::from(&mut out)
                .and(&filled)
                .and(&a)
                .par_for_each(|o, &v, &al| {
                    if v.is_finite() {
                        *o = v * (1.0 - t + t * al);
                    }
                });
        }
        None => {
            Zip::from(&mut out)
                .and(&filled)
                .and(high)
                .par_for_each(|o, &v, &is_high| {
                    if v.is_finite() {
                        *o = if is_high { (1.0 - t) * v + t * *o } else { v };
                    }
                });
        }
    }
    Ok((out, ambient))
}

fn check_dims(dim: (usize, usize), high: ArrayView2<'_, bool>) -> Result<()> {
    if high.dim() != dim {
        return Err(Error::SizeMismatch {
            what: "high-pixel map vs image",
            expected: dim,
            got: high.dim(),
        });
    }
    Ok(())
}

/// The footprint for `grey` when the config asks for the model fit.
fn footprint_for(
    grey: ArrayView2<'_, f32>,
    coords: &Array2<[f32; 2]>,
    lattice: &Lattice,
    config: &RestoreConfig,
) -> Result<Option<Footprint>> {
    match &config.values {
        CellValues::ModelFit(cf) => Ok(Some(fit_footprint(grey, coords, lattice, cf)?)),
        CellValues::CentreWindow { .. } => Ok(None),
    }
}

/// Restores a grey capture (see the module docs): `high` is the high-pixel map of the
/// localisation ([`crate::locate::Localisation::high`]). Errors: empty or non-finite
/// image, a map of another size, invalid parameters, a model fit that finds no cell.
pub fn restore(
    captured: ArrayView2<'_, f32>,
    high: ArrayView2<'_, bool>,
    lattice: &Lattice,
    config: &RestoreConfig,
) -> Result<Restored<Image>> {
    validate_image(captured, "captured image")?;
    check_dims(captured.dim(), high)?;
    config.validate()?;
    let coords = coordinates(lattice, captured.dim());
    let footprint = footprint_for(captured, &coords, lattice, config)?;
    let (image, ambient) = restore_channel(captured, high, lattice, &coords, footprint, config)?;
    Ok(Restored {
        image,
        footprint,
        ambient: ambient.into_iter().collect(),
    })
}

/// [`restore`] for a colour capture `[y, x, channel]`, every channel through the same
/// lattice (and the same model footprint, fitted on the channels' mean).
pub fn restore_color(
    captured: ArrayView3<'_, f32>,
    high: ArrayView2<'_, bool>,
    lattice: &Lattice,
    config: &RestoreConfig,
) -> Result<Restored<ColorImage>> {
    let (h, w, c) = captured.dim();
    if h == 0 || w == 0 || c == 0 {
        return Err(Error::Empty {
            what: "captured image",
        });
    }
    for ch in captured.axis_iter(Axis(2)) {
        validate_image(ch, "captured image")?;
    }
    check_dims((h, w), high)?;
    config.validate()?;
    let coords = coordinates(lattice, (h, w));
    let grey = captured.mean_axis(Axis(2)).ok_or(Error::Empty {
        what: "captured image",
    })?;
    let footprint = footprint_for(grey.view(), &coords, lattice, config)?;
    let mut out = ColorImage::zeros((h, w, c));
    let mut ambient = Vec::new();
    for (k, ch) in captured.axis_iter(Axis(2)).enumerate() {
        let (img, amb) = restore_channel(ch, high, lattice, &coords, footprint, config)?;
        out.index_axis_mut(Axis(2), k).assign(&img);
        ambient.extend(amb);
    }
    Ok(Restored {
        image: out,
        footprint,
        ambient,
    })
}
