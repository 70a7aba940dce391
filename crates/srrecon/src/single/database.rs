//! The trained example database: mid-band feature windows ↔ high-band patches, a PCA
//! projection and a k-d tree for candidate search, and its file format.
//!
//! Search: the `k · search_multiplier` nearest examples in the PCA space (kiddo k-d tree
//! over [`PCA_DIM`] components) are re-ranked by their full-dimensional distance and the `k`
//! best kept. [`PatchDatabase::recall`] measures how many of the exact `k` nearest
//! neighbours (brute force in the full space) this finds.

use std::io::{Read, Write};
use std::num::NonZero;
use std::path::Path;

use imaging::Image;
use imaging::resample::{Psf, decimate, resize};
use imaging::warp::Interpolation;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use super::bands::{feature, mid_band, positions};
use super::error::{Error, Result};
use super::pca::{pca, project};

/// Dimension of the PCA space the k-d tree searches. k-d trees only beat brute force in
/// low dimension (the issue measured: no gain at 64-D, 1.5–8× at intrinsic dimension 4–8).
pub const PCA_DIM: usize = 8;

/// How training pairs are made and patches cut.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingConfig {
    /// Magnification the database is trained for (> 1).
    pub scale: f64,
    /// PSF of the simulated camera before down-sampling, in HR pixels.
    pub psf: Psf,
    /// Side of a high-frequency patch, HR pixels.
    pub hr_patch: usize,
    /// Pixels shared by neighbouring patches at inference (`< hr_patch`), HR pixels.
    pub overlap: usize,
    /// Side of the mid-frequency feature window centred on a patch (`>= hr_patch`, same
    /// parity), HR pixels.
    pub feature_window: usize,
    /// Standard deviation of the Gaussian whose output is the removed low band, HR pixels.
    pub low_cut_sigma: f64,
    /// Spacing of training patches, HR pixels (smaller: more examples).
    pub training_stride: usize,
    /// Added to the contrast norm so flat patches are not amplified, grey levels.
    pub contrast_epsilon: f32,
    /// Upper bound on stored examples (evenly subsampled beyond it).
    pub max_examples: usize,
}

impl Default for TrainingConfig {
    fn default() -> Self {
        Self {
            scale: 2.0,
            psf: Psf::Gaussian { sigma: 1.0 },
            hr_patch: 5,
            overlap: 2,
            feature_window: 7,
            low_cut_sigma: 2.0,
            training_stride: 2,
            contrast_epsilon: 1.0,
            max_examples: 200_000,
        }
    }
}

impl TrainingConfig {
    fn validate(&self) -> Result<()> {
        let bad = |name, value: f64, reason| Err(Error::InvalidParameter { name, value, reason });
        if !self.scale.is_finite() || self.scale <= 1.0 {
            return bad("scale", self.scale, "must be finite and > 1");
        }
        if self.hr_patch < 2 {
            return bad("hr_patch", self.hr_patch as f64, "must be >= 2");
        }
        if self.overlap == 0 || self.overlap >= self.hr_patch {
            return bad("overlap", self.overlap as f64, "must be in 1..hr_patch");
        }
        if self.feature_window < self.hr_patch || !(self.feature_window - self.hr_patch).is_multiple_of(2) {
            return bad(
                "feature_window",
                self.feature_window as f64,
                "must be >= hr_patch with the same parity",
            );
        }
        if self.feature_window * self.feature_window < PCA_DIM {
            return bad(
                "feature_window",
                self.feature_window as f64,
                "too small for the PCA dimension",
            );
        }
        if !self.low_cut_sigma.is_finite() || self.low_cut_sigma <= 0.0 {
            return bad("low_cut_sigma", self.low_cut_sigma, "must be finite and > 0");
        }
        if self.training_stride == 0 {
            return bad("training_stride", 0.0, "must be >= 1");
        }
        if !self.contrast_epsilon.is_finite() || self.contrast_epsilon <= 0.0 {
            return bad(
                "contrast_epsilon",
                f64::from(self.contrast_epsilon),
                "must be finite and > 0",
            );
        }
        if self.max_examples == 0 {
            return bad("max_examples", 0.0, "must be >= 1");
        }
        self.psf.validate()?;
        Ok(())
    }

    /// Length of a feature vector.
    pub fn feature_len(&self) -> usize {
        self.feature_window * self.feature_window
    }

    /// Length of a high-frequency patch vector.
    pub fn patch_len(&self) -> usize {
        self.hr_patch * self.hr_patch
    }
}

/// Interpolated image and mid band of a low-resolution image on the HR grid.
pub(crate) fn lr_bands(lr: &Image, config: &TrainingConfig) -> Result<(Image, Image)> {
    let interpolated = resize(lr.view(), config.scale, Interpolation::Bicubic)?;
    let mid = mid_band(interpolated.view(), config.low_cut_sigma)?;
    Ok((interpolated, mid))
}

/// The example database.
pub struct PatchDatabase {
    config: TrainingConfig,
    features: Vec<f32>,
    targets: Vec<f32>,
    mean: Vec<f32>,
    basis: Vec<f32>,
    projected: Vec<[f32; PCA_DIM]>,
    tree: ImmutableKdTree<f32, PCA_DIM>,
}

impl std::fmt::Debug for PatchDatabase {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PatchDatabase")
            .field("config", &self.config)
            .field("examples", &self.len())
            .finish_non_exhaustive()
    }
}

/// Search scratch: full and projected query, candidate list.
pub(crate) struct SearchScratch {
    candidates: Vec<(f32, u32)>,
}

impl SearchScratch {
    pub(crate) fn new() -> Self {
        Self {
            candidates: Vec::new(),
        }
    }
}

impl PatchDatabase {
    /// Trains from high-resolution `images`: each is blurred by the PSF, decimated by the
    /// scale, interpolated back (bicubic), and cut into (mid-band feature, high-band patch)
    /// pairs every `training_stride` pixels.
    pub fn train(images: &[Image], config: &TrainingConfig) -> Result<Self> {
        config.validate()?;
        if images.is_empty() {
            return Err(Error::NoTrainingData("no training images"));
        }
        let (d, p) = (config.feature_len(), config.patch_len());
        let mut features = Vec::new();
        let mut targets = Vec::new();
        let mut buf = vec![0.0f32; d];
        for hr in images {
            imaging::image::validate(hr.view(), "training image")?;
            let lr = decimate(hr.view(), config.scale, &config.psf)?;
            let (interpolated, mid) = lr_bands(&lr, config)?;
            // The HR image and the re-interpolated one can differ by a pixel when the size is
            // not a multiple of the scale: use the common part.
            let (h, w) = (hr.nrows().min(mid.nrows()), hr.ncols().min(mid.ncols()));
            for &y0 in &positions(h, config.hr_patch, config.training_stride) {
                for &x0 in &positions(w, config.hr_patch, config.training_stride) {
                    let norm = feature(
                        mid.view(),
                        y0,
                        x0,
                        config.hr_patch,
                        config.feature_window,
                        config.contrast_epsilon,
                        &mut buf,
                    );
                    features.extend_from_slice(&buf);
                    for dy in 0..config.hr_patch {
                        for dx in 0..config.hr_patch {
                            let (y, x) = (y0 + dy, x0 + dx);
                            targets.push((hr[[y, x]] - interpolated[[y, x]]) / norm);
                        }
                    }
                }
            }
        }
        let mut n = features.len() / d;
        if n == 0 {
            return Err(Error::NoTrainingData("images smaller than one patch"));
        }
        if n > config.max_examples {
            let keep: Vec<usize> = (0..config.max_examples)
                .map(|i| i * n / config.max_examples)
                .collect();
            let (mut f, mut t) = (
                Vec::with_capacity(keep.len() * d),
                Vec::with_capacity(keep.len() * p),
            );
            for &i in &keep {
                f.extend_from_slice(&features[i * d..(i + 1) * d]);
                t.extend_from_slice(&targets[i * p..(i + 1) * p]);
            }
            (features, targets) = (f, t);
            n = keep.len();
        }
        let (mean, basis) = pca(&features, d, n, PCA_DIM)?;
        Self::assemble(config.clone(), features, targets, mean, basis)
    }

    fn assemble(
        config: TrainingConfig,
        features: Vec<f32>,
        targets: Vec<f32>,
        mean: Vec<f32>,
        basis: Vec<f32>,
    ) -> Result<Self> {
        let d = config.feature_len();
        let projected: Vec<[f32; PCA_DIM]> = features
            .par_chunks_exact(d)
            .map(|f| project(f, &mean, &basis))
            .collect();
        let tree = ImmutableKdTree::<f32, PCA_DIM>::new_from_slice(&projected)
            .map_err(|e| Error::Tree(format!("{e:?}")))?;
        Ok(Self {
            config,
            features,
            targets,
            mean,
            basis,
            projected,
            tree,
        })
    }

    /// Number of stored examples.
    pub fn len(&self) -> usize {
        self.projected.len()
    }

    /// True if the database holds no examples (never, for a trained one).
    pub fn is_empty(&self) -> bool {
        self.projected.is_empty()
    }

    /// The training configuration.
    pub fn config(&self) -> &TrainingConfig {
        &self.config
    }

    /// High-frequency patch of example `i` (contrast-normalised, row-major).
    pub(crate) fn target(&self, i: usize) -> &[f32] {
        let p = self.config.patch_len();
        &self.targets[i * p..(i + 1) * p]
    }

    fn full_distance(&self, query: &[f32], i: usize) -> f32 {
        let d = self.config.feature_len();
        self.features[i * d..(i + 1) * d]
            .iter()
            .zip(query)
            .map(|(a, b)| (a - b) * (a - b))
            .sum()
    }

    /// The `k` nearest examples to `query` by the tree search in PCA space (`k · multiplier`
    /// candidates) re-ranked by full distance; `out` receives `(squared distance, index)`
    /// nearest first.
    pub(crate) fn search(
        &self,
        query: &[f32],
        k: usize,
        multiplier: usize,
        scratch: &mut SearchScratch,
        out: &mut Vec<(f32, u32)>,
    ) {
        out.clear();
        let Some(want) = NonZero::new((k * multiplier).min(self.len())) else {
            return;
        };
        let q = project(query, &self.mean, &self.basis);
        let found = self
            .tree
            .query(&q)
            .nearest_n::<SquaredEuclidean<f32>>(want)
            .execute();
        scratch.candidates.clear();
        scratch.candidates.extend(
            found
                .iter()
                .map(|r| (self.full_distance(query, r.item as usize), r.item)),
        );
        scratch
            .candidates
            .sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        out.extend(scratch.candidates.iter().take(k));
    }

    /// The exact `k` nearest examples by brute force in the full feature space.
    pub(crate) fn exact_search(&self, query: &[f32], k: usize, out: &mut Vec<(f32, u32)>) {
        out.clear();
        out.extend((0..self.len()).map(|i| (self.full_distance(query, i), i as u32)));
        let k = k.min(out.len());
        if k == 0 {
            out.clear();
            return;
        }
        out.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        out.truncate(k);
        out.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    }

    /// Recall@k of the PCA + k-d tree search against exact search, averaged over the mid-band
    /// features of `images` (low-resolution images, cut on the inference patch grid).
    pub fn recall(&self, images: &[Image], k: usize, multiplier: usize) -> Result<f64> {
        if k == 0 || multiplier == 0 {
            return Err(Error::InvalidParameter {
                name: "k / multiplier",
                value: 0.0,
                reason: "must be >= 1",
            });
        }
        let c = &self.config;
        let mut queries = Vec::new();
        let mut buf = vec![0.0f32; c.feature_len()];
        for lr in images {
            imaging::image::validate(lr.view(), "query image")?;
            let (_, mid) = lr_bands(lr, c)?;
            let step = c.hr_patch - c.overlap;
            for &y0 in &positions(mid.nrows(), c.hr_patch, step) {
                for &x0 in &positions(mid.ncols(), c.hr_patch, step) {
                    feature(
                        mid.view(),
                        y0,
                        x0,
                        c.hr_patch,
                        c.feature_window,
                        c.contrast_epsilon,
                        &mut buf,
                    );
                    queries.push(buf.clone());
                }
            }
        }
        if queries.is_empty() {
            return Err(Error::BadImage("no query patches"));
        }
        let hits: usize = queries
            .par_iter()
            .map_init(
                || (SearchScratch::new(), Vec::new(), Vec::new()),
                |(scratch, approx, exact), q| {
                    self.search(q, k, multiplier, scratch, approx);
                    self.exact_search(q, k, exact);
                    approx.iter().filter(|a| exact.iter().any(|e| e.1 == a.1)).count()
                },
            )
            .sum();
        Ok(hits as f64 / (queries.len() * k.min(self.len())) as f64)
    }

    /// Writes the database to `path` (little-endian binary; written to a temporary file
    /// beside it and renamed when complete).
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut bytes = Vec::new();
        bytes.extend_from_slice(MAGIC);
        let c = &self.config;
        let (psf_kind, psf_param) = match c.psf {
            Psf::None => (0u64, 0.0),
            Psf::Gaussian { sigma } => (1, sigma),
            Psf::Box { width } => (2, width),
        };
        for v in [
            psf_kind,
            c.hr_patch as u64,
            c.overlap as u64,
            c.feature_window as u64,
            c.training_stride as u64,
            c.max_examples as u64,
            self.len() as u64,
            PCA_DIM as u64,
        ] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        for v in [c.scale, psf_param, c.low_cut_sigma, f64::from(c.contrast_epsilon)] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        for arr in [&self.mean, &self.basis, &self.features, &self.targets] {
            for v in arr.iter() {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
        let tmp = path.with_extension("tmp-write");
        {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(&bytes)?;
            f.sync_all()?;
        }
        std::fs::rename(&tmp, path)?;
        Ok(())
    }

    /// Reads a database written by [`PatchDatabase::save`] and rebuilds its search tree.
    pub fn load(path: &Path) -> Result<Self> {
        let mut bytes = Vec::new();
        std::fs::File::open(path)?.read_to_end(&mut bytes)?;
        let mut r = Reader {
            bytes: &bytes,
            pos: 0,
        };
        if r.take(MAGIC.len())? != MAGIC {
            return Err(Error::Format("not an hqimage patch database"));
        }
        let mut u = [0u64; 8];
        for v in u.iter_mut() {
            *v = r.u64()?;
        }
        let mut f = [0f64; 4];
        for v in f.iter_mut() {
            *v = r.f64()?;
        }
        let [
            psf_kind,
            hr_patch,
            overlap,
            window,
            stride,
            max_examples,
            n,
            pca_dim,
        ] = u.map(|v| v as usize);
        let [scale, psf_param, low_cut_sigma, epsilon] = f;
        if pca_dim != PCA_DIM {
            return Err(Error::Format("PCA dimension differs from this build"));
        }
        let psf = match psf_kind {
            0 => Psf::None,
            1 => Psf::Gaussian { sigma: psf_param },
            2 => Psf::Box { width: psf_param },
            _ => return Err(Error::Format("unknown PSF kind")),
        };
        let config = TrainingConfig {
            scale,
            psf,
            hr_patch,
            overlap,
            feature_window: window,
            low_cut_sigma,
            training_stride: stride,
            contrast_epsilon: epsilon as f32,
            max_examples,
        };
        config
            .validate()
            .map_err(|_| Error::Format("invalid configuration"))?;
        if n == 0 {
            return Err(Error::Format("no examples"));
        }
        let (d, p) = (config.feature_len(), config.patch_len());
        let mean = r.f32s(d)?;
        let basis = r.f32s(PCA_DIM * d)?;
        let features = r.f32s(n.checked_mul(d).ok_or(Error::Format("size overflow"))?)?;
        let targets = r.f32s(n.checked_mul(p).ok_or(Error::Format("size overflow"))?)?;
        if r.pos != bytes.len() {
            return Err(Error::Format("trailing bytes"));
        }
        if [&mean, &basis, &features, &targets]
            .iter()
            .any(|a| a.iter().any(|v| !v.is_finite()))
        {
            return Err(Error::Format("non-finite values"));
        }
        Self::assemble(config, features, targets, mean, basis)
    }
}

const MAGIC: &[u8] = b"HQSRPDB1";

struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        let end = self.pos.checked_add(n).ok_or(Error::Format("truncated"))?;
        let s = self.bytes.get(self.pos..end).ok_or(Error::Format("truncated"))?;
        self.pos = end;
        Ok(s)
    }
    fn u64(&mut self) -> Result<u64> {
        let mut b = [0u8; 8];
        b.copy_from_slice(self.take(8)?);
        Ok(u64::from_le_bytes(b))
    }
    fn f64(&mut self) -> Result<f64> {
        let mut b = [0u8; 8];
        b.copy_from_slice(self.take(8)?);
        Ok(f64::from_le_bytes(b))
    }
    fn f32s(&mut self, n: usize) -> Result<Vec<f32>> {
        let raw = self.take(n.checked_mul(4).ok_or(Error::Format("size overflow"))?)?;
        Ok(raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }
}
