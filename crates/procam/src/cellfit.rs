//! Cell values by fitting the re-formation model (eq 5.1) to the capture: depixelation
//! *and deblurring* (section 5.4.1), beyond the thesis's centre-window mean.
//!
//! In lattice coordinates `(u, v)` ([`crate::lattice::Lattice::coordinates`]) every
//! projected pixel `c` lights the same footprint: the central `f x f` square of its
//! cell (the fill factor: the rest are the gaps between LCD cells), blurred by the
//! projector's defocus, a Gaussian of `s` periods (camera pixel integration folded
//! in). So the capture is, with `k` the ambient light,
//!
//! ```text
//! y(p) = k + Σ_c x_c B(u_p - i_c) B(v_p - j_c),
//! B(t) = ½ [erf((t + f/2) / (√2 s)) - erf((t - f/2) / (√2 s))]
//! ```
//!
//! linear in the cell values `x_c` and `k`. For a footprint `(f, s)` they are the
//! least-squares solution, with a small smoothness term `λ Σ (x_c - x_n)²` over
//! lattice neighbours that keeps heavily blurred lattices well-posed (conjugate
//! gradients on the normal equations, Jacobi-preconditioned; each cell couples to the
//! 5 x 5 cells around it). The footprint is chosen from a grid of candidates by the
//! residual on a central window of the capture. The value of a cell is then the
//! brightness of a projector without gaps or blur (eq 5.2): `k + x_c`. The centre-window
//! mean, by contrast, mixes gap and defocus into every value: its brightness is
//! biased low, and more so the more the projector is out of focus.

use imaging::Image;
use ndarray::{Array2, ArrayView2};
use rayon::prelude::*;

use crate::error::{Error, Result, non_negative, positive};
use crate::lattice::Lattice;

/// Parameters of [`fit_footprint`] and [`fit_cells`].
#[derive(Debug, Clone, PartialEq)]
pub struct CellFitConfig {
    /// Candidate fill factors `f` (lit share of a cell's side), in `(0, 1]`. Default
    /// 0.4, 0.5, ..., 1.0 (the best one is refined halfway to its neighbours).
    pub fill_factors: Vec<f64>,
    /// Candidate footprint blurs `s`, lattice periods (`> 0`; refined like the fill
    /// factors). Default 0.03, 0.06, 0.1, 0.14, 0.2, 0.28, 0.4 (from
    /// in focus to a defocus that nearly hides the gaps).
    pub blurs: Vec<f64>,
    /// Side of the central window the footprint is chosen on, camera pixels. Default
    /// 128 (some 500 cells at 5 pixels per period).
    pub fit_window: usize,
    /// The fill factor assumed where the capture does not decide it, in `(0, 1]`.
    /// Default 0.75 (LCD projectors: 0.6–0.9).
    pub prior_fill: f64,
    /// Largest footprint blur, periods, at which the capture decides the fill factor
    /// (`> 0`). Default 0.2. A defocused lattice only fixes the footprint's second
    /// moment `f²/12 + s²`: a smaller, brighter lit square blurred more fits as well as
    /// a larger, dimmer one, so when the best fit is blurred more than this the fill
    /// factor is [`CellFitConfig::prior_fill`] and only the blur is fitted; nearer focus
    /// the residual singles out one fill factor (the gaps are seen: the lattice's second
    /// harmonic keeps `exp(-8 π² s²)` of its amplitude, 4 % at 0.2). The camera pixel's
    /// own integration adds to `s` (about 0.08 periods at 3.5 pixels per period), so a
    /// lower bound leaves sharp but small projected pixels to the prior. Measured with
    /// an independent simulator (`xtask/studies/procam_opencv.py`) and on
    /// `cargo xtask tables`' `defocus1` case (blur 0.2: the fill 0.70 fitted, the
    /// truth, instead of the prior's 0.75; ε 14.41 -> 11.71 with the restoration's
    /// rendering of then); 0.15 before.
    pub focus_blur: f64,
    /// Weight of the neighbour-difference term relative to the mean diagonal of the
    /// normal matrix (`>= 0`). Default 1e-3.
    pub smoothness: f64,
    /// Relative residual at which conjugate gradients stop. Default 1e-5.
    pub tolerance: f64,
    /// Most conjugate-gradient iterations. Default 300.
    pub max_iterations: usize,
}

impl Default for CellFitConfig {
    fn default() -> Self {
        Self {
            fill_factors: (4..=10).map(|k| k as f64 / 10.0).collect(),
            blurs: vec![0.03, 0.06, 0.1, 0.14, 0.2, 0.28, 0.4],
            fit_window: 128,
            prior_fill: 0.75,
            focus_blur: 0.2,
            smoothness: 1e-3,
            tolerance: 1e-5,
            max_iterations: 300,
        }
    }
}

impl CellFitConfig {
    fn validate(&self) -> Result<()> {
        if self.fill_factors.is_empty() || self.blurs.is_empty() {
            return Err(Error::Empty {
                what: "footprint candidates",
            });
        }
        for &f in &self.fill_factors {
            if !(f > 0.0 && f <= 1.0) {
                return Err(Error::InvalidParameter {
                    name: "fill_factors",
                    value: f,
                    reason: "must be in (0, 1]",
                });
            }
        }
        for &s in &self.blurs {
            positive("blurs", s)?;
        }
        non_negative("smoothness", self.smoothness)?;
        positive("tolerance", self.tolerance)?;
        if !(self.prior_fill > 0.0 && self.prior_fill <= 1.0) {
            return Err(Error::InvalidParameter {
                name: "prior_fill",
                value: self.prior_fill,
                reason: "must be in (0, 1]",
            });
        }
        positive("focus_blur", self.focus_blur)?;
        Ok(())
    }
}

/// The footprint of a projected pixel in lattice units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// Fill factor `f`: lit share of the cell's side.
    pub fill: f64,
    /// Blur `s`, periods.
    pub blur: f64,
}

/// Cell values fitted to a capture.
#[derive(Debug, Clone, PartialEq)]
pub struct CellFit {
    /// Per centre of [`Lattice::centres`]: the brightness its cell would have without
    /// gaps and blur, `k + x_c` (0..255 scale).
    pub values: Vec<f32>,
    /// The ambient light `k`, grey levels.
    pub ambient: f64,
    /// The footprint used.
    pub footprint: Footprint,
    /// Root-mean-square residual of the fit over the modelled pixels, grey levels.
    pub residual_rms: f64,
    /// Conjugate-gradient iterations.
    pub iterations: usize,
}

/// Smallest ambient light `k` a fit returns, grey levels: light only adds.
const MIN_AMBIENT: f64 = 0.0;

/// Cells of the 5 x 5 neighbourhood a pixel's model sums over.
const REACH: i64 = 2;
const TAPS: usize = (2 * REACH + 1) as usize;

/// The error function (Abramowitz & Stegun 7.1.26, |error| < 1.5e-7).
fn erf(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let y = 1.0 - poly * (-x * x).exp();
    if x >= 0.0 { y } else { -y }
}

/// `B(t)` of the module docs.
fn profile(t: f64, fp: Footprint) -> f64 {
    let k = 1.0 / (std::f64::consts::SQRT_2 * fp.blur);
    0.5 * (erf((t + 0.5 * fp.fill) * k) - erf((t - 0.5 * fp.fill) * k))
}

/// One modelled pixel: its value, its own cell (in [`Problem::ids`]) and the separable
/// weights of its 5 x 5 neighbourhood. 56 bytes, so a large capture stays affordable.
struct Term {
    y: f32,
    /// Offset of the pixel from its own cell's centre, lattice units.
    offset: [f32; 2],
    /// Index of the own cell in [`Problem::ids`].
    base: u32,
    wu: [f32; TAPS],
    wv: [f32; TAPS],
}

/// The least-squares problem over a set of pixels.
struct Problem {
    terms: Vec<Term>,
    /// Lattice centre position of each local unknown.
    cells: Vec<usize>,
    /// Neighbour pairs (local ids) of the smoothness term.
    pairs: Vec<(u32, u32)>,
    /// Local unknown id of each lattice index in the box around the region's cells
    /// (row-major, `u32::MAX`: no indexed centre).
    ids: Vec<u32>,
    /// Offsets in `ids` of the 5 x 5 neighbourhood, tap `dj * TAPS + di`.
    taps: [isize; TAPS * TAPS],
}

/// Builds the problem over the pixels of `region` (`[y0, y1) x [x0, x1)`) whose own cell
/// is indexed.
fn build(
    img: ArrayView2<'_, f32>,
    coords: &Array2<[f32; 2]>,
    lattice: &Lattice,
    fp: Footprint,
    region: (usize, usize, usize, usize),
) -> Problem {
    let (y0, y1, x0, x1) = region;
    let own = |y: usize, x: usize| -> Option<(f32, f32, i64, i64)> {
        let [u, v] = *coords.get([y, x])?;
        if !u.is_finite() {
            return None;
        }
        let (ci, cj) = (u.round() as i64, v.round() as i64);
        lattice.position(ci, cj).map(|_| (u, v, ci, cj))
    };
    // the box of lattice indices the region's pixels reach
    let (mut lo, mut hi) = ((i64::MAX, i64::MAX), (i64::MIN, i64::MIN));
    for y in y0..y1 {
        for x in x0..x1 {
            if let Some((_, _, ci, cj)) = own(y, x) {
                lo = (lo.0.min(ci), lo.1.min(cj));
                hi = (hi.0.max(ci), hi.1.max(cj));
            }
        }
    }
    let (bi, bj) = (lo.0 - REACH, lo.1 - REACH);
    let bw = (hi.0 - lo.0 + 1 + 2 * REACH).max(0) as usize;
    let bh = (hi.1 - lo.1 + 1 + 2 * REACH).max(0) as usize;
    let mut ids = vec![u32::MAX; bw * bh];
    let mut cells = Vec::new();
    for (k, id) in ids.iter_mut().enumerate() {
        let (i, j) = (bi + (k % bw) as i64, bj + (k / bw) as i64);
        if let Some(pos) = lattice.position(i, j) {
            *id = cells.len() as u32;
            cells.push(pos);
        }
    }
    let mut taps = [0isize; TAPS * TAPS];
    for (k, t) in taps.iter_mut().enumerate() {
        let (di, dj) = (
            (k % TAPS) as isize - REACH as isize,
            (k / TAPS) as isize - REACH as isize,
        );
        *t = dj * bw as isize + di;
    }
    let mut terms = Vec::new();
    for y in y0..y1 {
        for x in x0..x1 {
            if let Some((u, v, ci, cj)) = own(y, x) {
                terms.push(Term {
                    y: img[[y, x]],
                    offset: [u - ci as f32, v - cj as f32],
                    base: ((cj - bj) as usize * bw + (ci - bi) as usize) as u32,
                    wu: [0.0; TAPS],
                    wv: [0.0; TAPS],
                });
            }
        }
    }
    let local = |i: i64, j: i64| -> Option<u32> {
        if i < bi || j < bj || i >= bi + bw as i64 {
            return None;
        }
        ids.get(((j - bj) as usize) * bw + (i - bi) as usize)
            .copied()
            .filter(|&id| id != u32::MAX)
    };
    let mut pairs = Vec::new();
    for (id, &pos) in cells.iter().enumerate() {
        if let Some(c) = lattice.centres.get(pos) {
            for (di, dj) in [(1, 0), (0, 1)] {
                if let Some(n) = local(c.i + di, c.j + dj) {
                    pairs.push((id as u32, n));
                }
            }
        }
    }
    let mut p = Problem {
        terms,
        cells,
        pairs,
        ids,
        taps,
    };
    p.set_footprint(fp);
    p
}

impl Problem {
    /// Local unknown id of tap `k` of a pixel (`u32::MAX`: no indexed centre).
    #[inline]
    fn id(&self, t: &Term, k: usize) -> u32 {
        let at = t.base as isize + self.taps[k];
        usize::try_from(at)
            .ok()
            .and_then(|a| self.ids.get(a))
            .copied()
            .unwrap_or(u32::MAX)
    }

    /// Recomputes the separable weights for footprint `fp` (the cells stay).
    fn set_footprint(&mut self, fp: Footprint) {
        self.terms.par_iter_mut().for_each(|t| {
            for d in 0..TAPS {
                let o = (d as i64 - REACH) as f64;
                t.wu[d] = profile(t.offset[0] as f64 - o, fp) as f32;
                t.wv[d] = profile(t.offset[1] as f64 - o, fp) as f32;
            }
        });
    }

    /// Unknowns: the cells, then the ambient light.
    fn unknowns(&self) -> usize {
        self.cells.len() + 1
    }

    /// Model value of one pixel.
    fn predict(&self, t: &Term, x: &[f64]) -> f64 {
        let mut acc = x[self.cells.len()];
        for dj in 0..TAPS {
            let mut row = 0.0;
            for di in 0..TAPS {
                let id = self.id(t, dj * TAPS + di);
                if id != u32::MAX {
                    row += t.wu[di] as f64 * x[id as usize];
                }
            }
            acc += t.wv[dj] as f64 * row;
        }
        acc
    }

    /// `Aᵀ r(x)` where `r = f(A x)` per pixel: scatters `g(pixel residual)`.
    fn adjoint<F>(&self, x: &[f64], g: F) -> Vec<f64>
    where
        F: Fn(&Term, f64) -> f64 + Sync,
    {
        let n = self.unknowns();
        let chunk = self
            .terms
            .len()
            .div_ceil(rayon::current_num_threads().max(1))
            .max(1);
        self.terms
            .par_chunks(chunk)
            .map(|ts| {
                let mut out = vec![0.0; n];
                for t in ts {
                    let r = g(t, self.predict(t, x));
                    if r == 0.0 {
                        continue;
                    }
                    out[n - 1] += r;
                    for dj in 0..TAPS {
                        for di in 0..TAPS {
                            let id = self.id(t, dj * TAPS + di);
                            if id != u32::MAX {
                                out[id as usize] += r * (t.wu[di] * t.wv[dj]) as f64;
                            }
                        }
                    }
                }
                out
            })
            .reduce(
                || vec![0.0; n],
                |mut a, b| {
                    a.iter_mut().zip(&b).for_each(|(p, q)| *p += q);
                    a
                },
            )
    }

    /// Diagonal of the normal matrix `AᵀA`.
    fn diagonal(&self) -> Vec<f64> {
        let n = self.unknowns();
        let mut d = vec![0.0; n];
        for t in &self.terms {
            d[n - 1] += 1.0;
            for dj in 0..TAPS {
                for di in 0..TAPS {
                    let id = self.id(t, dj * TAPS + di);
                    if id != u32::MAX {
                        d[id as usize] += ((t.wu[di] * t.wv[dj]) as f64).powi(2);
                    }
                }
            }
        }
        d
    }

    /// The least-squares fit with the ambient light held at or above
    /// [`MIN_AMBIENT`]: solved freely, then, if the ambient came out below it, again
    /// with the ambient fixed there. Light adds, so the ambient cannot be negative; a
    /// negative value is the near-degeneracy of the ambient with the mean cell value
    /// (see [`Problem::solve`]) absorbing a footprint the model does not quite match,
    /// and every restored value then carries `(1 - 1/f²)` times the error.
    fn solve_bounded(&self, config: &CellFitConfig) -> (Vec<f64>, usize) {
        let (x, it) = self.solve(self.start(), None, config);
        match x.last() {
            Some(&k) if k < MIN_AMBIENT => {
                let (x, more) = self.solve(x, Some(MIN_AMBIENT), config);
                (x, it + more)
            }
            _ => (x, it),
        }
    }

    /// Solves `(AᵀA + λ DᵀD + λ e eᵀ) x = Aᵀ y` by Jacobi-preconditioned CG, from `x0`;
    /// with `ambient = Some(k)` the ambient unknown is held at `k` and CG runs on the
    /// cells alone (its preconditioner entry zero, so no search direction moves it).
    fn solve(&self, mut x0: Vec<f64>, ambient: Option<f64>, config: &CellFitConfig) -> (Vec<f64>, usize) {
        let n = self.unknowns();
        let diag = self.diagonal();
        let lambda = config.smoothness * diag.iter().sum::<f64>() / n as f64;
        let normal = |p: &[f64]| -> Vec<f64> {
            let mut out = self.adjoint(p, |_, pred| pred);
            for &(a, b) in &self.pairs {
                let d = lambda * (p[a as usize] - p[b as usize]);
                out[a as usize] += d;
                out[b as usize] -= d;
            }
            // the ambient light is nearly degenerate with the mean cell value when the
            // cells fill the lattice; a ridge of the same weight pins it
            out[n - 1] += lambda * p[n - 1];
            out
        };
        let mut degree = vec![0.0f64; n];
        for &(a, b) in &self.pairs {
            degree[a as usize] += 1.0;
            degree[b as usize] += 1.0;
        }
        let mut precond: Vec<f64> = diag
            .iter()
            .zip(&degree)
            .map(|(d, g)| 1.0 / (d + lambda * g.max(1.0)).max(f64::MIN_POSITIVE))
            .collect();
        let rhs = self.adjoint(&vec![0.0; n], |t, _| t.y as f64);
        if let (Some(k), Some(xk), Some(pk)) = (ambient, x0.last_mut(), precond.last_mut()) {
            *xk = k;
            *pk = 0.0;
        }
        let mut x = x0;
        let ax = normal(&x);
        // a fixed ambient's equation is not solved, so its residual does not count
        let drop_fixed = |r: &mut [f64]| {
            if let (Some(_), Some(rk)) = (ambient, r.last_mut()) {
                *rk = 0.0;
            }
        };
        let mut r: Vec<f64> = rhs.iter().zip(&ax).map(|(b, a)| b - a).collect();
        drop_fixed(&mut r);
        let norm_b = rhs
            .iter()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt()
            .max(f64::MIN_POSITIVE);
        let mut z: Vec<f64> = r.iter().zip(&precond).map(|(a, m)| a * m).collect();
        let mut p = z.clone();
        let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
        let mut it = 0;
        while it < config.max_iterations {
            if r.iter().map(|v| v * v).sum::<f64>().sqrt() <= config.tolerance * norm_b {
                break;
            }
            let ap = normal(&p);
            let pap: f64 = p.iter().zip(&ap).map(|(a, b)| a * b).sum();
            if pap.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                break;
            }
            let alpha = rz / pap;
            x.iter_mut().zip(&p).for_each(|(xi, pi)| *xi += alpha * pi);
            r.iter_mut().zip(&ap).for_each(|(ri, api)| *ri -= alpha * api);
            drop_fixed(&mut r);
            z = r.iter().zip(&precond).map(|(a, m)| a * m).collect();
            let rz_new: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
            let beta = rz_new / rz;
            rz = rz_new;
            p.iter_mut().zip(&z).for_each(|(pi, zi)| *pi = zi + beta * *pi);
            it += 1;
        }
        (x, it)
    }

    fn residual_rms(&self, x: &[f64]) -> f64 {
        if self.terms.is_empty() {
            return f64::INFINITY;
        }
        let ss: f64 = self
            .terms
            .par_iter()
            .map(|t| (t.y as f64 - self.predict(t, x)).powi(2))
            .sum();
        (ss / self.terms.len() as f64).sqrt()
    }

    /// A start: each cell at the brightest value its pixels see, ambient 0.
    fn start(&self) -> Vec<f64> {
        let n = self.unknowns();
        let mut x = vec![0.0f64; n];
        let centre = (REACH as usize) * TAPS + REACH as usize;
        for t in &self.terms {
            let id = self.id(t, centre);
            if id != u32::MAX {
                x[id as usize] = x[id as usize].max(t.y as f64);
            }
        }
        x
    }
}

fn check(img: ArrayView2<'_, f32>, coords: &Array2<[f32; 2]>) -> Result<()> {
    if img.dim() != coords.dim() {
        return Err(Error::SizeMismatch {
            what: "lattice coordinates vs image",
            expected: img.dim(),
            got: coords.dim(),
        });
    }
    crate::error::validate_image(img, "captured image")
}

/// Chooses the footprint (fill factor and blur) whose least-squares fit leaves the
/// smallest residual on the central [`CellFitConfig::fit_window`] of the capture.
/// `coords` are the per-pixel lattice coordinates (NaN off the lattice). Errors: sizes
/// disagree, invalid parameters, no indexed cell in the window.
pub fn fit_footprint(
    img: ArrayView2<'_, f32>,
    coords: &Array2<[f32; 2]>,
    lattice: &Lattice,
    config: &CellFitConfig,
) -> Result<Footprint> {
    check(img, coords)?;
    config.validate()?;
    let (h, w) = img.dim();
    let side = config.fit_window.max(1);
    let (y0, x0) = (h.saturating_sub(side) / 2, w.saturating_sub(side) / 2);
    let region = (y0, (y0 + side).min(h), x0, (x0 + side).min(w));
    let first = Footprint {
        fill: config.prior_fill,
        blur: config.blurs.first().copied().unwrap_or(config.focus_blur),
    };
    let mut prob = build(img, coords, lattice, first, region);
    if prob.cells.is_empty() {
        return Err(Error::NoLattice("no indexed cell in the footprint window"));
    }
    let mut score = |fp: Footprint| -> Result<(f64, Footprint)> {
        prob.set_footprint(fp);
        let (x, _) = prob.solve_bounded(config);
        Ok((prob.residual_rms(&x), fp))
    };
    let mut scored: Vec<(f64, Footprint)> = Vec::new();
    for &fill in &config.fill_factors {
        for &blur in &config.blurs {
            scored.push(score(Footprint { fill, blur })?);
        }
    }
    // one refinement: halfway to the neighbouring candidates of the best one
    if let Some(&(_, best)) = scored
        .iter()
        .filter(|s| s.0.is_finite())
        .min_by(|a, b| a.0.total_cmp(&b.0))
    {
        for fill in halfway(&config.fill_factors, best.fill) {
            for blur in halfway(&config.blurs, best.blur) {
                if fill != best.fill || blur != best.blur {
                    scored.push(score(Footprint { fill, blur })?);
                }
            }
        }
    }
    let by_residual = |a: &&(f64, Footprint), b: &&(f64, Footprint)| a.0.total_cmp(&b.0);
    let finite = |s: &&(f64, Footprint)| s.0.is_finite();
    let best = scored
        .iter()
        .filter(finite)
        .min_by(by_residual)
        .map(|s| s.1)
        .ok_or(Error::NoLattice("no footprint candidate could be fitted"))?;
    if best.blur <= config.focus_blur {
        return Ok(best);
    }
    // defocused: the prior fill factor, its best blur
    let fill = config.prior_fill;
    let mut at_prior = config
        .blurs
        .iter()
        .map(|&blur| score(Footprint { fill, blur }))
        .collect::<Result<Vec<_>>>()?;
    if let Some(&(_, b)) = at_prior.iter().filter(finite).min_by(by_residual) {
        for blur in halfway(&config.blurs, b.blur).into_iter().skip(1) {
            at_prior.push(score(Footprint { fill, blur })?);
        }
    }
    Ok(at_prior
        .iter()
        .filter(finite)
        .min_by(by_residual)
        .map_or(best, |s| s.1))
}

/// `v` and the points halfway from it to its nearest smaller and larger neighbours in
/// `grid` (where they exist).
fn halfway(grid: &[f64], v: f64) -> Vec<f64> {
    let below = grid
        .iter()
        .copied()
        .filter(|&g| g < v)
        .fold(f64::NEG_INFINITY, f64::max);
    let above = grid
        .iter()
        .copied()
        .filter(|&g| g > v)
        .fold(f64::INFINITY, f64::min);
    let mut out = vec![v];
    if below.is_finite() {
        out.push(0.5 * (below + v));
    }
    if above.is_finite() {
        out.push(0.5 * (above + v));
    }
    out
}

/// Fits every indexed cell's value with footprint `fp` (see the module docs). Errors:
/// sizes disagree, invalid parameters, no indexed cell.
pub fn fit_cells(
    img: ArrayView2<'_, f32>,
    coords: &Array2<[f32; 2]>,
    lattice: &Lattice,
    fp: Footprint,
    config: &CellFitConfig,
) -> Result<CellFit> {
    check(img, coords)?;
    config.validate()?;
    let (h, w) = img.dim();
    let prob = build(img, coords, lattice, fp, (0, h, 0, w));
    if prob.cells.is_empty() {
        return Err(Error::NoLattice("no indexed cell to fit"));
    }
    let (x, iterations) = prob.solve_bounded(config);
    let ambient = x[prob.cells.len()];
    // cells no pixel constrains keep a centre-pixel value
    let mut values: Vec<f32> = lattice
        .centres
        .iter()
        .map(|c| {
            let (cx, cy) = (
                c.x.round().clamp(0.0, (w - 1) as f64) as usize,
                c.y.round().clamp(0.0, (h - 1) as f64) as usize,
            );
            img[[cy, cx]]
        })
        .collect();
    for (id, &pos) in prob.cells.iter().enumerate() {
        if let Some(v) = values.get_mut(pos) {
            *v = (ambient + x[id]) as f32;
        }
    }
    Ok(CellFit {
        values,
        ambient,
        footprint: fp,
        residual_rms: prob.residual_rms(&x),
        iterations,
    })
}

/// The model capture `k + Σ_c x_c B B` of a fit, for diagnostics and the texture
/// estimate (NaN off the lattice).
pub fn model_image(coords: &Array2<[f32; 2]>, lattice: &Lattice, fit: &CellFit) -> Image {
    let mut out = Image::from_elem(coords.dim(), f32::NAN);
    ndarray::Zip::from(&mut out)
        .and(coords)
        .par_for_each(|o, &[u, v]| {
            if !u.is_finite() {
                return;
            }
            let (ci, cj) = (u.round() as i64, v.round() as i64);
            let mut acc = fit.ambient;
            for dj in -REACH..=REACH {
                let bv = profile(v as f64 - (cj + dj) as f64, fit.footprint);
                for di in -REACH..=REACH {
                    if let Some(x) = lattice.position(ci + di, cj + dj).and_then(|p| fit.values.get(p)) {
                        acc += (*x as f64 - fit.ambient)
                            * bv
                            * profile(u as f64 - (ci + di) as f64, fit.footprint);
                    }
                }
            }
            *o = acc as f32;
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::{ProcamConfig, restore_capture};
    use crate::reformation::{ReformationConfig, simulate};
    use crate::restore::coordinates;

    /// A footprint wider than the lit square (no gaps where the capture has them) is
    /// fitted best with a negative ambient light, which the fit does not return.
    #[test]
    fn the_ambient_light_is_never_negative() {
        let cfg = ReformationConfig {
            ambient: 0.0,
            ..Default::default()
        };
        let display = Array2::from_shape_fn((60, 80), |(j, i)| 150.0 + 40.0 * ((i / 8 + j / 6) % 2) as f32);
        let cap = simulate(display.view(), None, &cfg).unwrap();
        let lattice = restore_capture(cap.captured.view(), &ProcamConfig::default())
            .unwrap()
            .lattice;
        let coords = coordinates(&lattice, cap.captured.dim());
        let wide = Footprint {
            fill: 1.0,
            blur: 0.03,
        };
        let config = CellFitConfig::default();
        let (h, w) = cap.captured.dim();
        let prob = build(cap.captured.view(), &coords, &lattice, wide, (0, h, 0, w));
        let (free, _) = prob.solve(prob.start(), None, &config);
        let free_ambient = free[prob.cells.len()];
        assert!(free_ambient < -5.0, "free ambient {free_ambient}");
        let fit = fit_cells(cap.captured.view(), &coords, &lattice, wide, &config).unwrap();
        assert_eq!(fit.ambient, MIN_AMBIENT);
        // the cells alone fitted with the ambient held: a least-squares optimum over
        // them, so no worse than the free fit's cells with that ambient
        let mut held = free.clone();
        held[prob.cells.len()] = MIN_AMBIENT;
        let (bounded, _) = prob.solve_bounded(&config);
        assert!(prob.residual_rms(&bounded) <= prob.residual_rms(&held) + 1e-9);
    }
}
