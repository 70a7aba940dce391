//! Prediction of the resolution front: the MAP-MRF of eq 4.7 solved by loopy belief
//! propagation (sections 4.3.2, 4.3.5, 4.3.6).
//!
//! Each patch `i` of the input is a node; its labels are its `K` nearest training
//! examples (`K` = 20–30 in the thesis), each carrying a 5-value tuple. The energy is
//!
//! ```text
//! E = Σ_i d²(y_i, x_l) / (2 s_i²)  +  Σ_i (f_l − f̂_i)² / (2 σ₀²)
//!   + Σ_(i,j) [(f_i − f_j^i)² + (f_j − f_i^j)²] / (2 σ₂²)
//! ```
//!
//! The first term is eq 4.3's weighted patch distance, scaled by the mean distance
//! `s_i²` of the node's candidates (so it is comparable across patches of different
//! contrast). The second is the robust initialisation (4.3.6): the randomness
//! measure's zoom `f̂_i` as a prior, which keeps BP out of the local minima the thesis
//! warns of (`σ₀ = ∞` removes it). The last is eq 4.5's compatibility: `f_j^i` is the
//! value neighbour `j`'s example predicts for `i`. Min-sum BP (`mrf-bp`) minimises `E`;
//! the front is the chosen examples' own values, rounded to the zoom step.

use imaging::Image;
use mrf_bp::{BpOptions, CostMatrix, MrfBuilder, PairwiseTerm, SumProductOptions, min_sum, sum_product};
use ndarray::{Array2, ArrayView2};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::model::{EAST, NORTH, OWN, SOUTH, WEST, ZoomModel};
use crate::patch::{PatchGrid, context_features, patch_vector};
use crate::randomness::patch_randomness;
use crate::rear::ZOOM_STEP;

/// Which estimate of the MRF's posterior becomes the front.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Estimate {
    /// The MAP labelling (eq 4.1), min-sum BP.
    Map,
    /// The posterior mean of each patch's value, from sum-product BP's marginals:
    /// the estimate of least expected squared error.
    #[default]
    PosteriorMean,
}

/// Parameters of the prediction.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictConfig {
    /// Candidate examples per patch `K` (default 30, the thesis's 20–30).
    pub candidates: usize,
    /// Tree candidates per kept one, re-ranked by the full distance (default 4).
    pub search_multiplier: usize,
    /// `σ₂` of the neighbour compatibility, zoom units (default 8). Chosen on
    /// validation images (procedural scenes of other seeds than the tables'): stronger
    /// compatibility (0.5–2) pulls the fronts of busy regions down to their neighbours'
    /// and costs accuracy; with the posterior mean the term matters little.
    pub sigma_pair: f32,
    /// `σ₀` of the randomness prior, zoom units (default `f32::INFINITY`: off; on the
    /// validation images a prior of 1–2 cost accuracy, as the measure's zoom is far
    /// from the truth at high zooms).
    pub sigma_prior: f32,
    /// The estimate read off the MRF (default the posterior mean).
    pub estimate: Estimate,
    /// The belief propagation (min-sum for [`Estimate::Map`]; its iteration cap,
    /// tolerance and damping also drive sum-product for the posterior mean).
    pub bp: BpOptions,
    /// The front's quantisation step (default 0.25; 0 keeps the raw values).
    pub step: f32,
}

impl Default for PredictConfig {
    fn default() -> Self {
        Self {
            candidates: 30,
            search_multiplier: 4,
            sigma_pair: 8.0,
            sigma_prior: f32::INFINITY,
            estimate: Estimate::default(),
            bp: BpOptions::default(),
            step: ZOOM_STEP as f32,
        }
    }
}

/// A predicted resolution front.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// The patch grid of the input.
    pub grid: PatchGrid,
    /// MAP-MRF resolution front, one value per patch (`>= 1`).
    pub front: Array2<f32>,
    /// The robust initialisation alone: the randomness measure's zoom in whole levels.
    pub initial: Array2<f32>,
    /// The nearest example's value alone (no context, no prior).
    pub nearest: Array2<f32>,
    /// Energy (eq 4.7) of the chosen labelling: the MAP one, or each patch's most
    /// probable candidate for the posterior mean.
    pub energy: f64,
    /// Whether BP (the one giving the front) converged.
    pub converged: bool,
}

/// Rounds `v` to a multiple of `step` (no rounding for `step = 0`), within `[1, max]`.
fn quantise(v: f32, step: f32, max: f32) -> f32 {
    let v = if step > 0.0 { (v / step).round() * step } else { v };
    v.clamp(1.0, max)
}

impl ZoomModel {
    /// The randomness measure's zoom of each patch, in whole levels within the model's
    /// range (the thesis's initialisation).
    pub fn initial_front(&self, img: ArrayView2<'_, f32>) -> Result<Array2<f32>> {
        let grid = PatchGrid::new(img.dim(), self.config().patch.size)?;
        let max = self.config().max_zoom() as f32;
        let p = patch_randomness(img, grid, &self.config().randomness)?;
        Ok(p.mapv(|v| quantise(1.0 + self.randomness_slope() * v, 1.0, max)))
    }

    /// Predicts the resolution front of `img` (grey, 0..255).
    ///
    /// Errors: an empty or non-finite image, a bad configuration, a failed BP solve.
    pub fn predict(&self, img: ArrayView2<'_, f32>, cfg: &PredictConfig) -> Result<Prediction> {
        imaging::image::validate(img, "image")?;
        if cfg.candidates == 0 || cfg.search_multiplier == 0 {
            return Err(Error::InvalidParameter {
                name: "candidates",
                value: cfg.candidates.min(cfg.search_multiplier) as f64,
                reason: "candidates and search multiplier must be at least 1",
            });
        }
        crate::error::positive("sigma_pair", cfg.sigma_pair as f64)?;
        if cfg.sigma_prior <= 0.0 || cfg.sigma_prior.is_nan() {
            return Err(Error::InvalidParameter {
                name: "sigma_prior",
                value: cfg.sigma_prior as f64,
                reason: "must be > 0 (infinity turns the prior off)",
            });
        }
        if !(cfg.step >= 0.0 && cfg.step.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "step",
                value: cfg.step as f64,
                reason: "must be finite and >= 0",
            });
        }
        let patch = self.config().patch;
        let grid = PatchGrid::new(img.dim(), patch.size)?;
        let max = self.config().max_zoom() as f32;
        let initial = self.initial_front(img)?;
        let sqrt_w = patch.sqrt_weights();
        let ctx = (patch.context_weight > 0.0).then(|| context_features(&img, grid, &patch));
        // candidates per node
        let candidates: Vec<Vec<(f32, u32)>> = (0..grid.len())
            .into_par_iter()
            .map_init(
                || (vec![0.0f32; patch.len()], Vec::new()),
                |(buf, found), i| {
                    let (r, c) = (i / grid.cols, i % grid.cols);
                    patch_vector(&img, r, c, &patch, &sqrt_w, ctx.as_ref().map(|a| a[[r, c]]), buf);
                    self.search(buf, cfg.candidates, cfg.search_multiplier, found);
                    found.clone()
                },
            )
            .collect();
        let tuples: Vec<Vec<[f32; 5]>> = candidates
            .iter()
            .map(|c| c.iter().map(|&(_, e)| self.tuple(e as usize)).collect())
            .collect();
        let prior = 1.0 / (2.0 * cfg.sigma_prior * cfg.sigma_prior);
        let pair = 1.0 / (2.0 * cfg.sigma_pair * cfg.sigma_pair);
        let mut builder = MrfBuilder::new();
        for (i, (cand, tup)) in candidates.iter().zip(&tuples).enumerate() {
            let mean = cand.iter().map(|c| c.0).sum::<f32>() / cand.len().max(1) as f32;
            let scale = 1.0 / (2.0 * mean.max(f32::MIN_POSITIVE));
            let f0 = initial[[i / grid.cols, i % grid.cols]];
            let unary: Vec<f32> = cand
                .iter()
                .zip(tup)
                .map(|(c, t)| c.0 * scale + prior * (t[OWN] - f0).powi(2))
                .collect();
            builder.add_node(&unary)?;
        }
        // eq 4.5 between 4-neighbours: (f_i - f_j^i)² + (f_j - f_i^j)²
        let compat = |a: &[[f32; 5]], b: &[[f32; 5]], a_to_b: usize, b_to_a: usize| -> Result<PairwiseTerm> {
            let data = a
                .iter()
                .flat_map(|ta| {
                    b.iter().map(move |tb| {
                        pair * ((ta[OWN] - tb[b_to_a]).powi(2) + (tb[OWN] - ta[a_to_b]).powi(2))
                    })
                })
                .collect();
            Ok(PairwiseTerm::Matrix(CostMatrix::new(a.len(), b.len(), data)?))
        };
        for r in 0..grid.rows {
            for c in 0..grid.cols {
                let i = r * grid.cols + c;
                if c + 1 < grid.cols {
                    let t = builder.add_term(compat(&tuples[i], &tuples[i + 1], EAST, WEST)?)?;
                    builder.add_edge(i, i + 1, t)?;
                }
                if r + 1 < grid.rows {
                    let j = i + grid.cols;
                    let t = builder.add_term(compat(&tuples[i], &tuples[j], SOUTH, NORTH)?)?;
                    builder.add_edge(i, j, t)?;
                }
            }
        }
        let mrf = builder.build()?;
        let value = |i: usize, l: usize| tuples[i].get(l).map_or(1.0, |t| t[OWN]);
        let (raw, labels, converged): (Vec<f32>, Vec<usize>, bool) = match cfg.estimate {
            Estimate::Map => {
                let bp = min_sum(&mrf, &cfg.bp)?;
                let raw = (0..grid.len()).map(|i| value(i, bp.labels[i])).collect();
                (raw, bp.labels, bp.converged)
            }
            Estimate::PosteriorMean => {
                let sp = SumProductOptions {
                    max_iterations: cfg.bp.max_iterations,
                    tolerance: cfg.bp.tolerance,
                    damping: cfg.bp.damping,
                    schedule: cfg.bp.schedule,
                    ..SumProductOptions::default()
                };
                let m = sum_product(&mrf, &sp)?;
                let mut labels = Vec::with_capacity(grid.len());
                let mean = (0..grid.len())
                    .map(|i| {
                        let p = m.node(i);
                        let best = p
                            .iter()
                            .enumerate()
                            .max_by(|a, b| a.1.total_cmp(b.1))
                            .map_or(0, |(l, _)| l);
                        labels.push(best);
                        let total: f32 = p.iter().sum();
                        if total > 0.0 {
                            p.iter().enumerate().map(|(l, &q)| q * value(i, l)).sum::<f32>() / total
                        } else {
                            value(i, best)
                        }
                    })
                    .collect();
                (mean, labels, m.converged)
            }
        };
        let energy = mrf.energy(&labels)?;
        let front = Array2::from_shape_fn((grid.rows, grid.cols), |(r, c)| {
            quantise(raw[r * grid.cols + c], cfg.step, max)
        });
        let nearest = Array2::from_shape_fn((grid.rows, grid.cols), |(r, c)| {
            quantise(value(r * grid.cols + c, 0), cfg.step, max)
        });
        Ok(Prediction {
            grid,
            front,
            initial,
            nearest,
            energy,
            converged,
        })
    }
}

/// Mean squared error between two fronts of the same grid (Table 4.2's measure).
///
/// Errors: different shapes or empty fronts.
pub fn front_mse(a: ArrayView2<'_, f32>, b: ArrayView2<'_, f32>) -> Result<f64> {
    if a.dim() != b.dim() || a.is_empty() {
        return Err(Error::InvalidParameter {
            name: "front shapes",
            value: a.len() as f64,
            reason: "must be equal and non-empty",
        });
    }
    Ok(a.iter()
        .zip(b)
        .map(|(x, y)| f64::from(x - y).powi(2))
        .sum::<f64>()
        / a.len() as f64)
}

/// A front as an 8-bit picture: grey `48 f` (so the 0.25 steps are 12 levels apart and
/// 5x is 240), upscaled by the patch size to the image's pixels.
pub fn front_image(front: ArrayView2<'_, f32>, patch: usize, dim: (usize, usize)) -> Image {
    Array2::from_shape_fn(dim, |(y, x)| {
        let (r, c) = (
            (y / patch).min(front.nrows().saturating_sub(1)),
            (x / patch).min(front.ncols().saturating_sub(1)),
        );
        front
            .get((r, c))
            .map_or(0.0, |f| (FRONT_GREY_PER_ZOOM * f).min(255.0))
    })
}

/// Grey level per unit of zoom in [`front_image`].
pub const FRONT_GREY_PER_ZOOM: f32 = 48.0;
