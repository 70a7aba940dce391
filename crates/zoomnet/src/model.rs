//! The training database (section 4.3.4, Fig 4.3) and its file format.
//!
//! Each training image `I` — one a user "believes can be super-resolved further by a
//! single-frame algorithm" — gets its resolution rear ([`crate::rear`]); it is then
//! down-sampled by every zoom factor `k` of `D_g`, the resolution front of each
//! down-sampled patch follows from eq 4.9 ([`crate::front`]), and each patch is stored
//! as its weighted vector ([`crate::patch`]) with the *5-value tuple*: its own front
//! value and those of its north, south, west and east neighbours. The vectors are
//! searched in a [`PCA_DIMS`]-dimensional principal subspace with a k-d tree (`kiddo`),
//! candidates re-ranked by their full distance.
//!
//! The randomness measure's proportionality constant (section 4.3.6: "the zoom value
//! is directly proportional to the randomness measure") is fitted on the same patches:
//! the least-squares slope of `f - 1` on `P`.

use std::io::{Read, Write};
use std::num::NonZero;
use std::path::Path;

use imaging::Image;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use ndarray::{Array2, ArrayView2};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use srrecon::single::pca::{pca, project};

use crate::error::{Error, Result};
use crate::front::resolution_front;
use crate::patch::{PatchConfig, PatchGrid, context_features, patch_vector};
use crate::randomness::{RandomnessConfig, patch_randomness};
use crate::rear::{RearConfig, ZOOM_STEP, downsample, resolution_rear};

/// Dimensions of the principal subspace searched by the k-d tree.
pub const PCA_DIMS: usize = 12;

/// Parameters of the training. `Default`: zooms 1 ... 5 every 0.25 (the thesis
/// predicts "up to 5X at intervals of 0.25"), the default patch, rear and randomness.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Patch representation.
    pub patch: PatchConfig,
    /// Resolution rear (algorithm `A`, `D_m`, `ε`).
    pub rear: RearConfig,
    /// Zoom factors `D_g` the training images are down-sampled by (each `>= 1`).
    pub zooms: Vec<f64>,
    /// Randomness measure.
    pub randomness: RandomnessConfig,
    /// Largest number of stored examples (evenly thinned beyond; default 200 000).
    pub max_examples: usize,
    /// Store as many examples of every zoom (default true): an image down-sampled by
    /// `k` has `1/k²` of the patches, so without balancing the low zooms dominate every
    /// neighbourhood and the high fronts are under-predicted. Patches of zoom `k` are
    /// kept one in `round((k_max / k)²)`.
    pub balance_zooms: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            patch: PatchConfig::default(),
            rear: RearConfig::default(),
            zooms: (0..=16).map(|k| 1.0 + ZOOM_STEP * k as f64).collect(),
            randomness: RandomnessConfig::default(),
            max_examples: 200_000,
            balance_zooms: true,
        }
    }
}

impl TrainConfig {
    /// The largest zoom the model can predict.
    pub fn max_zoom(&self) -> f64 {
        self.zooms.iter().copied().fold(1.0, f64::max)
    }
}

/// Seeds of the built-in training scenes ([`ZoomModel::train_builtin`]).
pub const BUILTIN_SEEDS: std::ops::Range<u64> = 0..2;
/// Side of the built-in training scenes, pixels.
pub const BUILTIN_SIDE: usize = 192;

/// Index of the tuple entries.
pub(crate) const OWN: usize = 0;
pub(crate) const NORTH: usize = 1;
pub(crate) const SOUTH: usize = 2;
pub(crate) const WEST: usize = 3;
pub(crate) const EAST: usize = 4;

/// A trained zoom model: the patch database and the randomness calibration.
pub struct ZoomModel {
    config: TrainConfig,
    /// Patch vectors, back to back.
    vectors: Vec<f32>,
    /// 5-value tuples (own, north, south, west, east).
    tuples: Vec<[f32; 5]>,
    mean: Vec<f32>,
    basis: Vec<f32>,
    tree: ImmutableKdTree<f32, PCA_DIMS>,
    /// Slope of `f - 1` on the patch randomness.
    randomness_slope: f32,
}

impl std::fmt::Debug for ZoomModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZoomModel")
            .field("examples", &self.tuples.len())
            .field("randomness_slope", &self.randomness_slope)
            .field("config", &self.config)
            .finish()
    }
}

/// One training image's examples.
struct Examples {
    vectors: Vec<f32>,
    tuples: Vec<[f32; 5]>,
    randomness: Vec<f32>,
}

/// The 5-value tuples of a front: each patch's value and its 4 neighbours' (a missing
/// neighbour repeats the patch's own).
pub(crate) fn tuples(front: ArrayView2<'_, f32>) -> Vec<[f32; 5]> {
    let (rows, cols) = front.dim();
    let mut out = Vec::with_capacity(rows * cols);
    for r in 0..rows {
        for c in 0..cols {
            let own = front[[r, c]];
            let at = |rr: Option<usize>, cc: Option<usize>| match (rr, cc) {
                (Some(rr), Some(cc)) if rr < rows && cc < cols => front[[rr, cc]],
                _ => own,
            };
            let mut t = [0.0; 5];
            t[OWN] = own;
            t[NORTH] = at(r.checked_sub(1), Some(c));
            t[SOUTH] = at(Some(r + 1), Some(c));
            t[WEST] = at(Some(r), c.checked_sub(1));
            t[EAST] = at(Some(r), Some(c + 1));
            out.push(t);
        }
    }
    out
}

/// The resolution front an image down-sampled by `k` needs, from the original: the
/// ground truth of training and of the synthetic evaluation (Table 4.2).
pub fn true_front(original: ArrayView2<'_, f32>, k: f64, cfg: &TrainConfig) -> Result<(Image, Array2<f32>)> {
    let rear = resolution_rear(original, cfg.patch.size, &cfg.rear)?;
    front_for(original, rear.view(), k, cfg)
}

/// The down-sampled image and its front, for a rear already computed.
fn front_for(
    original: ArrayView2<'_, f32>,
    rear: ArrayView2<'_, f32>,
    k: f64,
    cfg: &TrainConfig,
) -> Result<(Image, Array2<f32>)> {
    let lr = if k > 1.0 {
        downsample(original, k)?
    } else {
        original.to_owned()
    };
    let grid = PatchGrid::new(lr.dim(), cfg.patch.size)?;
    let front = resolution_front(rear, cfg.patch.size, k, grid)?;
    Ok((lr, front))
}

impl ZoomModel {
    /// Trains a model from `images` (grey, 0..255), each large enough for the largest
    /// rear factor (see the module doc).
    ///
    /// Errors: no images, an invalid configuration, images too small, no examples.
    pub fn train(images: &[Image], config: &TrainConfig) -> Result<Self> {
        if images.is_empty() {
            return Err(Error::Empty {
                what: "training images",
            });
        }
        config.patch.validate()?;
        config.rear.validate()?;
        for &k in &config.zooms {
            if !(k.is_finite() && k >= 1.0) {
                return Err(Error::InvalidParameter {
                    name: "zooms",
                    value: k,
                    reason: "must be finite and >= 1",
                });
            }
        }
        if config.zooms.is_empty() {
            return Err(Error::Empty {
                what: "training zooms",
            });
        }
        let sqrt_w = config.patch.sqrt_weights();
        let d = config.patch.len();
        let per_image: Vec<Examples> = images
            .par_iter()
            .map(|img| {
                let rear = resolution_rear(img.view(), config.patch.size, &config.rear)?;
                let mut ex = Examples {
                    vectors: Vec::new(),
                    tuples: Vec::new(),
                    randomness: Vec::new(),
                };
                let k_max = config.max_zoom();
                for &k in &config.zooms {
                    let (lr, front) = front_for(img.view(), rear.view(), k, config)?;
                    let grid = PatchGrid::new(lr.dim(), config.patch.size)?;
                    let p = patch_randomness(lr.view(), grid, &config.randomness)?;
                    let ctx = (config.patch.context_weight > 0.0)
                        .then(|| context_features(&lr.view(), grid, &config.patch));
                    let mut buf = vec![0.0f32; d];
                    let every = if config.balance_zooms {
                        ((k_max / k).powi(2).round() as usize).max(1)
                    } else {
                        1
                    };
                    // a stride coprime to the grid's width spreads the kept patches
                    for (i, t) in tuples(front.view())
                        .into_iter()
                        .enumerate()
                        .skip(k_max as usize % every)
                        .step_by(every)
                    {
                        let (r, c) = (i / grid.cols, i % grid.cols);
                        let cx = ctx.as_ref().map(|a| a[[r, c]]);
                        patch_vector(&lr.view(), r, c, &config.patch, &sqrt_w, cx, &mut buf);
                        ex.vectors.extend_from_slice(&buf);
                        ex.tuples.push(t);
                        ex.randomness.push(p[[r, c]]);
                    }
                }
                Ok(ex)
            })
            .collect::<Result<_>>()?;
        let mut vectors = Vec::new();
        let mut tuples_all = Vec::new();
        let mut randomness = Vec::new();
        for ex in per_image {
            vectors.extend(ex.vectors);
            tuples_all.extend(ex.tuples);
            randomness.extend(ex.randomness);
        }
        if tuples_all.is_empty() {
            return Err(Error::NoTrainingData("no patches"));
        }
        // the randomness calibration on every example, before any thinning
        let (num, den) = randomness
            .iter()
            .zip(&tuples_all)
            .fold((0.0f64, 0.0f64), |(n, dd), (&p, t)| {
                (
                    n + f64::from(p) * f64::from(t[OWN] - 1.0),
                    dd + f64::from(p).powi(2),
                )
            });
        let randomness_slope = if den > 0.0 { (num / den) as f32 } else { 0.0 };
        let n = tuples_all.len();
        if n > config.max_examples {
            let keep: Vec<usize> = (0..config.max_examples)
                .map(|i| i * n / config.max_examples)
                .collect();
            vectors = keep
                .iter()
                .flat_map(|&i| vectors[i * d..(i + 1) * d].iter().copied())
                .collect();
            tuples_all = keep.iter().map(|&i| tuples_all[i]).collect();
        }
        Self::assemble(config.clone(), vectors, tuples_all, randomness_slope)
    }

    fn assemble(
        config: TrainConfig,
        vectors: Vec<f32>,
        tuples: Vec<[f32; 5]>,
        randomness_slope: f32,
    ) -> Result<Self> {
        let d = config.patch.len();
        let n = tuples.len();
        let (mean, basis) = pca(&vectors, d, n, PCA_DIMS.min(d))?;
        let mut basis = basis;
        // fewer vector entries than subspace dimensions: pad the basis with zero rows
        basis.resize(PCA_DIMS * d, 0.0);
        let projected: Vec<[f32; PCA_DIMS]> = vectors
            .par_chunks_exact(d)
            .map(|v| project::<PCA_DIMS>(v, &mean, &basis))
            .collect();
        let tree = ImmutableKdTree::<f32, PCA_DIMS>::new_from_slice(&projected)
            .map_err(|e| Error::Tree(format!("{e:?}")))?;
        Ok(Self {
            config,
            vectors,
            tuples,
            mean,
            basis,
            tree,
            randomness_slope,
        })
    }

    /// A model trained on the built-in procedural scenes (`imaging::scenes`: every
    /// scene, [`BUILTIN_SEEDS`] seeds, [`BUILTIN_SIDE`] pixels square): what `hqimage
    /// zoom` uses without a model file. About 2–3 s on 2 cores.
    pub fn train_builtin(config: &TrainConfig) -> Result<Self> {
        let mut images = Vec::new();
        for scene in imaging::scenes::Scene::ALL {
            for seed in BUILTIN_SEEDS {
                images.push(imaging::scenes::render(
                    scene,
                    (BUILTIN_SIDE, BUILTIN_SIDE),
                    seed,
                )?);
            }
        }
        Self::train(&images, config)
    }

    /// The training configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// Number of stored examples.
    pub fn len(&self) -> usize {
        self.tuples.len()
    }

    /// True if the model holds no examples (never, for a trained one).
    pub fn is_empty(&self) -> bool {
        self.tuples.is_empty()
    }

    /// The fitted slope of `f - 1` on the randomness measure.
    pub fn randomness_slope(&self) -> f32 {
        self.randomness_slope
    }

    /// The 5-value tuple of example `i`.
    pub(crate) fn tuple(&self, i: usize) -> [f32; 5] {
        self.tuples[i]
    }

    /// The `k` nearest examples to the patch vector `query`: `(squared weighted distance,
    /// example)`, nearest first; `multiplier · k` tree candidates re-ranked by the full
    /// distance.
    pub(crate) fn search(&self, query: &[f32], k: usize, multiplier: usize, out: &mut Vec<(f32, u32)>) {
        out.clear();
        let Some(want) = NonZero::new((k * multiplier).min(self.len())) else {
            return;
        };
        let d = self.config.patch.len();
        let q = project::<PCA_DIMS>(query, &self.mean, &self.basis);
        let found = self
            .tree
            .query(&q)
            .nearest_n::<SquaredEuclidean<f32>>(want)
            .execute();
        out.extend(found.iter().map(|r| {
            let i = r.item as usize;
            let dist: f32 = self.vectors[i * d..(i + 1) * d]
                .iter()
                .zip(query)
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
            (dist, r.item)
        }));
        out.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        out.truncate(k);
    }

    /// Writes the model (a small binary format: a magic tag, the configuration as JSON,
    /// the calibration, the vectors and tuples; the tree is rebuilt on load).
    pub fn save(&self, path: &Path) -> Result<()> {
        let io = |e: std::io::Error| Error::ModelFile(format!("{}: {e}", path.display()));
        let config = serde_json::to_vec(&self.config).map_err(|e| Error::ModelFile(e.to_string()))?;
        let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
        f.write_all(MAGIC).map_err(io)?;
        f.write_all(&(config.len() as u64).to_le_bytes()).map_err(io)?;
        f.write_all(&config).map_err(io)?;
        f.write_all(&self.randomness_slope.to_le_bytes()).map_err(io)?;
        f.write_all(&(self.tuples.len() as u64).to_le_bytes())
            .map_err(io)?;
        for v in &self.vectors {
            f.write_all(&v.to_le_bytes()).map_err(io)?;
        }
        for t in &self.tuples {
            for v in t {
                f.write_all(&v.to_le_bytes()).map_err(io)?;
            }
        }
        f.flush().map_err(io)
    }

    /// Reads a model written by [`ZoomModel::save`].
    ///
    /// Errors: an unreadable file, a wrong tag or a truncated or inconsistent body.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::ModelFile(format!("{}: {e}", path.display())))?;
        let mut r = Reader { bytes: &bytes, at: 0 };
        if r.take(MAGIC.len())? != MAGIC {
            return Err(Error::ModelFile(format!(
                "{}: not a zoomnet model",
                path.display()
            )));
        }
        let len = r.u64()? as usize;
        let config: TrainConfig = serde_json::from_slice(r.take(len)?)
            .map_err(|e| Error::ModelFile(format!("configuration: {e}")))?;
        config.patch.validate()?;
        let slope = r.f32s(1)?[0];
        let n = r.u64()? as usize;
        let d = config.patch.len();
        let vectors = r.f32s(
            n.checked_mul(d)
                .ok_or_else(|| Error::ModelFile("size overflow".into()))?,
        )?;
        let flat = r.f32s(
            n.checked_mul(5)
                .ok_or_else(|| Error::ModelFile("size overflow".into()))?,
        )?;
        if r.at != bytes.len() {
            return Err(Error::ModelFile("trailing bytes".into()));
        }
        if n == 0 || vectors.iter().chain(&flat).any(|v| !v.is_finite()) {
            return Err(Error::ModelFile("empty or non-finite examples".into()));
        }
        let tuples = flat
            .chunks_exact(5)
            .map(|c| [c[0], c[1], c[2], c[3], c[4]])
            .collect();
        Self::assemble(config, vectors, tuples, slope)
    }
}

/// File tag and version of the model format.
const MAGIC: &[u8] = b"HQZOOMNET\x01";

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len());
        let end = end.ok_or_else(|| Error::ModelFile("truncated file".into()))?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn u64(&mut self) -> Result<u64> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }

    fn f32s(&mut self, n: usize) -> Result<Vec<f32>> {
        let b = self.take(
            n.checked_mul(4)
                .ok_or_else(|| Error::ModelFile("size overflow".into()))?,
        )?;
        let mut buf = std::io::Cursor::new(b);
        let mut out = Vec::with_capacity(n);
        let mut w = [0u8; 4];
        for _ in 0..n {
            buf.read_exact(&mut w)
                .map_err(|e| Error::ModelFile(e.to_string()))?;
            out.push(f32::from_le_bytes(w));
        }
        Ok(out)
    }
}
