//! Example-based super-resolution after Freeman et al. (thesis 2.4.3).
//!
//! The LR image is interpolated to the HR grid and cut into overlapping `hr_patch` patches
//! (nodes of a 4-connected MRF, Fig 2.6). Each node gets the `k` training examples whose
//! mid-band feature is nearest to its own (the candidates), with
//!
//! - unary cost `|f_i − f_c|² / (2σ_i²)` (`−log Φ`, eq 2.43), `f` contrast-normalised features;
//! - pairwise cost `|d_ij^l − d_ji^m|² / (2σ_s²)` (`−log Ψ`, eq 2.42): squared differences of
//!   the two candidates' high-band patches (in grey levels) where the patches overlap.
//!
//! Min-sum loopy BP (`mrf-bp`) picks one candidate per node; the result is the interpolated
//! image plus the chosen high-band patches, averaged where they overlap.

use imaging::Image;
use mrf_bp::{BpOptions, Grid, MrfBuilder, PairwiseTerm, Schedule, min_sum};
use ndarray::{Array2, ArrayView2};
use rayon::prelude::*;

use super::SingleImageSr;
use super::bands::{feature, positions};
use super::database::{PatchDatabase, SearchScratch, lr_bands};
use super::error::{Error, Result};

/// How the candidate of each patch is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Selection {
    /// Joint choice by min-sum loopy BP over the patch MRF (Freeman).
    #[default]
    Mrf,
    /// Each patch takes its nearest example on its own (no compatibility between patches).
    NearestNeighbour,
}

/// Inference parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct ExampleBasedConfig {
    /// Candidates per patch (Freeman uses 10–30).
    pub candidates: usize,
    /// The tree search fetches `candidates · search_multiplier` examples in PCA space and
    /// re-ranks them by full distance.
    pub search_multiplier: usize,
    /// σ_i of eq 2.43, in contrast-normalised feature units.
    pub feature_sigma: f32,
    /// σ_s of eq 2.42, grey levels.
    pub overlap_sigma: f32,
    /// Joint (MRF) or independent choice.
    pub selection: Selection,
    /// Loopy-BP options.
    pub bp: BpOptions,
}

impl Default for ExampleBasedConfig {
    fn default() -> Self {
        Self {
            candidates: 16,
            search_multiplier: 4,
            feature_sigma: 1.0,
            overlap_sigma: 8.0,
            selection: Selection::Mrf,
            bp: BpOptions {
                max_iterations: 30,
                schedule: Schedule::Checkerboard,
                ..BpOptions::default()
            },
        }
    }
}

/// Result of one inference.
#[derive(Debug, Clone)]
pub struct Inference {
    /// The super-resolved image.
    pub image: Image,
    /// MRF energy of the chosen candidates (eq 2.24).
    pub energy: f64,
    /// BP iterations (0 for nearest-neighbour selection).
    pub iterations: usize,
    /// Whether BP converged (true for nearest-neighbour selection).
    pub converged: bool,
}

/// Example-based SR with a trained [`PatchDatabase`].
#[derive(Debug)]
pub struct ExampleBased {
    database: PatchDatabase,
    config: ExampleBasedConfig,
}

impl ExampleBased {
    /// Wraps a database with inference parameters.
    pub fn new(database: PatchDatabase, config: ExampleBasedConfig) -> Result<Self> {
        let bad = |name, value: f64, reason| Err(Error::InvalidParameter { name, value, reason });
        if config.candidates == 0 {
            return bad("candidates", 0.0, "must be >= 1");
        }
        if config.search_multiplier == 0 {
            return bad("search_multiplier", 0.0, "must be >= 1");
        }
        for (name, s) in [
            ("feature_sigma", config.feature_sigma),
            ("overlap_sigma", config.overlap_sigma),
        ] {
            if !s.is_finite() || s <= 0.0 {
                return bad(name, f64::from(s), "must be finite and > 0");
            }
        }
        Ok(Self { database, config })
    }

    /// The database.
    pub fn database(&self) -> &PatchDatabase {
        &self.database
    }

    /// The inference parameters.
    pub fn config(&self) -> &ExampleBasedConfig {
        &self.config
    }

    /// Sets how candidates are chosen.
    pub fn set_selection(&mut self, selection: Selection) {
        self.config.selection = selection;
    }

    /// Super-resolves `lr` by the database's scale.
    pub fn infer(&self, lr: ArrayView2<'_, f32>) -> Result<Inference> {
        imaging::image::validate(lr, "low-resolution image")?;
        let tc = self.database.config();
        let (interpolated, mid) = lr_bands(&lr.to_owned(), tc)?;
        let (h, w) = interpolated.dim();
        let (p, step) = (tc.hr_patch, tc.hr_patch - tc.overlap);
        let ys = positions(h, p, step);
        let xs = positions(w, p, step);
        if ys.is_empty() || xs.is_empty() {
            return Err(Error::BadImage("smaller than one patch on the HR grid"));
        }
        let (rows, cols) = (ys.len(), xs.len());
        let k = self.config.candidates.min(self.database.len());
        // Candidates per node: (distance, example) nearest first, and the contrast norm.
        let nodes: Vec<(Vec<(f32, u32)>, f32)> = (0..rows * cols)
            .into_par_iter()
            .map_init(
                || (vec![0.0f32; tc.feature_len()], SearchScratch::new()),
                |(buf, scratch), i| {
                    let (y0, x0) = (ys[i / cols], xs[i % cols]);
                    let norm = feature(mid.view(), y0, x0, p, tc.feature_window, tc.contrast_epsilon, buf);
                    let mut found = Vec::with_capacity(k);
                    self.database
                        .search(buf, k, self.config.search_multiplier, scratch, &mut found);
                    (found, norm)
                },
            )
            .collect();
        if nodes.iter().any(|(c, _)| c.is_empty()) {
            return Err(Error::NoTrainingData("empty database"));
        }
        let (labels, energy, iterations, converged) = self.select(&nodes, &ys, &xs)?;
        // Compose: interpolated + averaged high-band patches.
        let mut high = Array2::<f32>::zeros((h, w));
        let mut weight = Array2::<f32>::zeros((h, w));
        for (i, (cands, norm)) in nodes.iter().enumerate() {
            let (y0, x0) = (ys[i / cols], xs[i % cols]);
            let t = self.database.target(cands[labels[i]].1 as usize);
            for dy in 0..p {
                for dx in 0..p {
                    high[[y0 + dy, x0 + dx]] += norm * t[dy * p + dx];
                    weight[[y0 + dy, x0 + dx]] += 1.0;
                }
            }
        }
        let mut image = interpolated;
        ndarray::Zip::from(&mut image)
            .and(&high)
            .and(&weight)
            .for_each(|v, &hf, &wt| *v += if wt > 0.0 { hf / wt } else { 0.0 });
        Ok(Inference {
            image,
            energy,
            iterations,
            converged,
        })
    }

    /// Builds the patch MRF and picks a candidate per node.
    fn select(
        &self,
        nodes: &[(Vec<(f32, u32)>, f32)],
        ys: &[usize],
        xs: &[usize],
    ) -> Result<(Vec<usize>, f64, usize, bool)> {
        let cols = xs.len();
        let grid = Grid::new(cols, ys.len())?;
        let unary_scale = 1.0 / (2.0 * self.config.feature_sigma * self.config.feature_sigma);
        let pair_scale = 1.0 / (2.0 * self.config.overlap_sigma * self.config.overlap_sigma);
        let mut builder = MrfBuilder::new();
        for (cands, _) in nodes {
            let unary: Vec<f32> = cands.iter().map(|&(d, _)| d * unary_scale).collect();
            builder.add_node(&unary)?;
        }
        let edges: Vec<(usize, usize)> = grid.edges().map(|(a, b, _)| (a, b)).collect();
        let p = self.database.config().hr_patch;
        let matrices: Vec<Vec<f32>> = edges
            .par_iter()
            .map(|&(a, b)| {
                let (ya, xa) = (ys[a / cols], xs[a % cols]);
                let (yb, xb) = (ys[b / cols], xs[b % cols]);
                // Overlap rectangle in HR pixels (b is right of or below a).
                let (oy0, oy1) = (ya.max(yb), (ya + p).min(yb + p));
                let (ox0, ox1) = (xa.max(xb), (xa + p).min(xb + p));
                let (ca, na) = (&nodes[a].0, nodes[a].1);
                let (cb, nb) = (&nodes[b].0, nodes[b].1);
                let mut m = Vec::with_capacity(ca.len() * cb.len());
                for &(_, ea) in ca {
                    let ta = self.database.target(ea as usize);
                    for &(_, eb) in cb {
                        let tb = self.database.target(eb as usize);
                        let mut ssd = 0.0f32;
                        for y in oy0..oy1 {
                            for x in ox0..ox1 {
                                let va = na * ta[(y - ya) * p + (x - xa)];
                                let vb = nb * tb[(y - yb) * p + (x - xb)];
                                ssd += (va - vb) * (va - vb);
                            }
                        }
                        m.push(ssd * pair_scale);
                    }
                }
                m
            })
            .collect();
        for (&(a, b), m) in edges.iter().zip(matrices) {
            let t = builder.add_term(PairwiseTerm::matrix(nodes[a].0.len(), nodes[b].0.len(), m)?)?;
            builder.add_edge(a, b, t)?;
        }
        let mrf = builder.build()?;
        match self.config.selection {
            Selection::NearestNeighbour => {
                let labels = vec![0; nodes.len()];
                let energy = mrf.energy(&labels)?;
                Ok((labels, energy, 0, true))
            }
            Selection::Mrf => {
                let r = min_sum(&mrf, &self.config.bp)?;
                Ok((r.labels, r.energy, r.iterations, r.converged))
            }
        }
    }
}

impl SingleImageSr for ExampleBased {
    fn name(&self) -> &'static str {
        match self.config.selection {
            Selection::Mrf => "example-based (MRF)",
            Selection::NearestNeighbour => "example-based (nearest neighbour)",
        }
    }

    fn super_resolve(&self, lr: ArrayView2<'_, f32>, scale: f64) -> Result<Image> {
        let trained = self.database.config().scale;
        if (scale - trained).abs() > 1e-9 {
            return Err(Error::InvalidParameter {
                name: "scale",
                value: scale,
                reason: "differs from the scale the database was trained for",
            });
        }
        Ok(self.infer(lr)?.image)
    }
}
