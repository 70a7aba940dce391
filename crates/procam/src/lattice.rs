//! The projector lattice: an index `(i, j)` for every centre-high-pixel and the
//! continuous lattice coordinates of every camera pixel (section 5.4).
//!
//! The thesis builds each centre's 4-neighbourhood from the frequency and direction
//! of its block, then the 8-neighbourhood from the neighbours' neighbours. Here the
//! same information indexes the whole lattice at once: from a seed (the centre nearest
//! the image centre) a breadth-first walk visits every centre within
//! [`LatticeConfig::search_periods`] periods of an indexed one; the block's frequency
//! vectors give the lattice offset of the step, `(v1 · d, v2 · d) / 2 pi` for a camera
//! displacement `d`, which is accepted when it is within [`LatticeConfig::tolerance`]
//! of an integer pair. Steps of more than one period bridge centres that were not
//! found (dark projected pixels, section 5.6). Indices are shifted so that the
//! smallest `i` and `j` are 0: `i` grows along the line set closer to the `x` axis
//! (to the right), `j` along the other (down). Only the absolute origin is unknown —
//! the capture does not show which projector pixel is which — so the index of a
//! pixel is its projector column and row up to one constant offset for the lattice.
//!
//! Each indexed centre gets a local affine frame from its indexed neighbours
//! (`(c(i+1, j) - c(i-1, j)) / 2` and likewise along `j`, one-sided at gaps, the
//! block's basis where none exist), so a camera point near centre `c` has lattice
//! coordinates `(i_c, j_c) + F_c⁻¹ (x - c)`: the quadrilaterals of section 5.4.1 are
//! the cells where these coordinates round to the same integers.

use std::collections::{HashMap, VecDeque};

use crate::error::{Error, Result, positive};
use crate::locate::{LineSets, Localisation};

/// A centre-high-pixel with its lattice index (DESIGN.md's `CENTERS.csv` row
/// `x,y,i,j`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Centre {
    /// Camera pixel coordinates of the centre (`x` right, `y` down, origin at the centre
    /// of the top-left pixel).
    pub x: f64,
    /// See `x`.
    pub y: f64,
    /// Lattice column (projector column up to a constant).
    pub i: i64,
    /// Lattice row (projector row up to a constant).
    pub j: i64,
}

/// Parameters of [`index_lattice`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatticeConfig {
    /// Longest step of the indexing walk, in lattice periods (`> 0`). Default 2.5:
    /// bridges one missing centre in any direction.
    pub search_periods: f64,
    /// Largest distance of a step's lattice offset from an integer pair, periods, in
    /// `(0, 0.5)`. Default 0.3.
    pub tolerance: f64,
    /// Radius `R` of the index neighbourhood each centre is smoothed over (0: the
    /// centres as located). Default 2: each centre becomes the value at its own index
    /// of an affine map (see [`LatticeConfig::quadratic_smoothing`]) fitted by least
    /// squares to the `(2R + 1)²` centres around it
    /// (those farther than [`LatticeConfig::outlier`] from the first fit left out of a
    /// second). A projected lattice is locally smooth on any smooth surface, so this
    /// averages out the random part of the localisation error; centres with fewer than
    /// six neighbours keep their located position.
    pub smoothing_radius: usize,
    /// Fit a quadratic instead of an affine map where the whole `(2R + 1)²`
    /// neighbourhood is indexed. Default false. A quadratic follows a curved surface
    /// (`cargo xtask tables`, case `curved`: 0.121 -> 0.098 px RMS) but averages less
    /// noise out on planar ones (case `focus`: 0.073 -> 0.082 px).
    pub quadratic_smoothing: bool,
    /// Distance from the first local fit beyond which a centre is left out of its
    /// neighbours' second fit, camera pixels (`> 0`). Default 0.5: a depth edge or a
    /// misplaced centre, not localisation noise.
    pub outlier: f64,
    /// Passes of lattice completion (0: none). Default 8. A projected pixel that shows
    /// (nearly) black cannot be seen, but its place in the lattice can: each pass adds
    /// every missing index that has indexed centres on both sides along `i` or along `j`
    /// within [`LatticeConfig::smoothing_radius`] + 1 and enough neighbours for the local
    /// affine fit, at the fit's position. Holes up to about twice this many cells wide
    /// close; the lattice is not extended past its outer edge.
    pub fill_passes: usize,
}

impl Default for LatticeConfig {
    fn default() -> Self {
        Self {
            search_periods: 2.5,
            tolerance: 0.3,
            smoothing_radius: 2,
            quadratic_smoothing: false,
            outlier: 0.5,
            fill_passes: 8,
        }
    }
}

/// Fewest indexed centres that make a lattice (one cell and its neighbours).
const MIN_CENTRES: usize = 4;

/// A 2x2 matrix, row-major.
type Mat2 = [[f64; 2]; 2];

fn inverse(m: &Mat2) -> Option<Mat2> {
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    if !det.is_finite() || det.abs() < f64::EPSILON {
        return None;
    }
    Some([[m[1][1] / det, -m[0][1] / det], [-m[1][0] / det, m[0][0] / det]])
}

/// Centres bucketed on a square grid of cell side `cell` pixels, for radius queries.
#[derive(Debug, Clone)]
struct Buckets {
    cell: f64,
    cols: usize,
    rows: usize,
    cells: Vec<Vec<usize>>,
}

impl Buckets {
    fn new(points: &[(f64, f64)], dim: (usize, usize), cell: f64) -> Self {
        let cols = (dim.1 as f64 / cell).ceil() as usize + 2;
        let rows = (dim.0 as f64 / cell).ceil() as usize + 2;
        let mut b = Self {
            cell,
            cols,
            rows,
            cells: vec![Vec::new(); cols * rows],
        };
        for (k, &(x, y)) in points.iter().enumerate() {
            if let Some(c) = b.cell_of(x, y) {
                b.cells[c.1 * cols + c.0].push(k);
            }
        }
        b
    }

    fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let (cx, cy) = ((x / self.cell).floor() + 1.0, (y / self.cell).floor() + 1.0);
        if cx < 0.0 || cy < 0.0 || cx >= self.cols as f64 || cy >= self.rows as f64 {
            return None;
        }
        Some((cx as usize, cy as usize))
    }

    /// Indices of points within `radius` of `(x, y)` (a superset: whole cells).
    fn near(&self, x: f64, y: f64, radius: f64, out: &mut Vec<usize>) {
        out.clear();
        let r = (radius / self.cell).ceil() as i64;
        let (cx, cy) = (
            (x / self.cell).floor() as i64 + 1,
            (y / self.cell).floor() as i64 + 1,
        );
        for gy in (cy - r).max(0)..=(cy + r).min(self.rows as i64 - 1) {
            for gx in (cx - r).max(0)..=(cx + r).min(self.cols as i64 - 1) {
                out.extend_from_slice(&self.cells[gy as usize * self.cols + gx as usize]);
            }
        }
    }
}

/// The indexed projector lattice.
#[derive(Debug, Clone)]
pub struct Lattice {
    /// Indexed centres, in the order the walk reached them.
    pub centres: Vec<Centre>,
    /// Located projected pixels the walk could not index (isolated, or a second
    /// detection of an indexed pixel).
    pub unindexed: usize,
    /// Centres added by lattice completion (dark projected pixels), included in
    /// [`Lattice::centres`] after the located ones.
    pub filled: usize,
    /// Median lattice period, camera pixels.
    pub period: f64,
    /// Per centre: camera displacement -> lattice offset.
    to_lattice: Vec<Mat2>,
    /// Dense index -> centre table, `grid_cols` per row (`u32::MAX`: no centre).
    grid: Vec<u32>,
    grid_cols: usize,
    buckets: Buckets,
}

impl Lattice {
    /// The centre with lattice index `(i, j)`.
    pub fn get(&self, i: i64, j: i64) -> Option<&Centre> {
        self.position(i, j).and_then(|k| self.centres.get(k))
    }

    /// Position in [`Lattice::centres`] of the centre with index `(i, j)`.
    #[inline]
    pub fn position(&self, i: i64, j: i64) -> Option<usize> {
        if i < 0 || j < 0 || i as usize >= self.grid_cols {
            return None;
        }
        match self.grid.get(j as usize * self.grid_cols + i as usize) {
            Some(&k) if k != u32::MAX => Some(k as usize),
            _ => None,
        }
    }

    /// The indexed centre nearest to camera point `(x, y)` within two periods.
    pub fn nearest(&self, x: f64, y: f64) -> Option<usize> {
        let mut near = Vec::new();
        self.buckets.near(x, y, 2.0 * self.period, &mut near);
        near.into_iter()
            .filter_map(|k| {
                self.centres
                    .get(k)
                    .map(|c| (k, (c.x - x).powi(2) + (c.y - y).powi(2)))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(k, _)| k)
    }

    /// Continuous lattice coordinates `(u, v)` of camera point `(x, y)` (integers at the
    /// centres), through the local frame of the nearest centre; `None` farther than two
    /// periods from every centre.
    pub fn coordinates(&self, x: f64, y: f64) -> Option<[f64; 2]> {
        let k = self.nearest(x, y)?;
        let (c, f) = (self.centres.get(k)?, self.to_lattice.get(k)?);
        let (dx, dy) = (x - c.x, y - c.y);
        Some([
            c.i as f64 + f[0][0] * dx + f[0][1] * dy,
            c.j as f64 + f[1][0] * dx + f[1][1] * dy,
        ])
    }
}

/// Indexes the located projected pixels (see the module docs). Errors: invalid
/// parameters; no block with two distinct line sets.
pub fn index_lattice(loc: &Localisation, config: &LatticeConfig) -> Result<Lattice> {
    positive("search_periods", config.search_periods)?;
    positive("outlier", config.outlier)?;
    if !(config.tolerance > 0.0 && config.tolerance < 0.5) {
        return Err(Error::InvalidParameter {
            name: "tolerance",
            value: config.tolerance,
            reason: "must be in (0, 0.5)",
        });
    }
    let period = loc
        .median_period()
        .ok_or(Error::NoLattice("no block shows two distinct line sets"))?;
    let dim = loc.high.dim();
    let points: Vec<(f64, f64)> = loc.pixels.iter().map(|p| (p.x, p.y)).collect();
    let buckets = Buckets::new(&points, dim, period);
    let (cx, cy) = (0.5 * dim.1 as f64, 0.5 * dim.0 as f64);
    let seed = points
        .iter()
        .enumerate()
        .min_by(|a, b| {
            let d = |p: &(f64, f64)| (p.0 - cx).powi(2) + (p.1 - cy).powi(2);
            d(a.1).total_cmp(&d(b.1))
        })
        .map(|(k, _)| k)
        .ok_or(Error::NoLattice("no projected pixels to index"))?;

    // breadth-first walk; index[k] is the lattice index of pixel k
    let mut index: Vec<Option<(i64, i64)>> = vec![None; points.len()];
    let mut taken: HashMap<(i64, i64), usize> = HashMap::new();
    let mut order = Vec::new();
    let mut queue = VecDeque::new();
    index[seed] = Some((0, 0));
    taken.insert((0, 0), seed);
    queue.push_back(seed);
    let radius = config.search_periods * period;
    let mut near = Vec::new();
    let mut candidates: Vec<(f64, usize, (i64, i64))> = Vec::new();
    while let Some(p) = queue.pop_front() {
        order.push(p);
        let (Some(px), Some(pi)) = (loc.pixels.get(p), index[p]) else {
            continue;
        };
        buckets.near(px.x, px.y, radius, &mut near);
        candidates.clear();
        for &q in &near {
            let Some(qx) = loc.pixels.get(q) else { continue };
            let d = [qx.x - px.x, qx.y - px.y];
            let dist = d[0].hypot(d[1]);
            if index[q].is_some() || dist > radius {
                continue;
            }
            let off = px.lines.lattice_offset(d);
            let r = [off[0].round(), off[1].round()];
            if r == [0.0, 0.0]
                || (off[0] - r[0]).abs() > config.tolerance
                || (off[1] - r[1]).abs() > config.tolerance
            {
                continue;
            }
            candidates.push((dist, q, (pi.0 + r[0] as i64, pi.1 + r[1] as i64)));
        }
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
        for &(_, q, idx) in &candidates {
            if index[q].is_none() && !taken.contains_key(&idx) {
                index[q] = Some(idx);
                taken.insert(idx, q);
                queue.push_back(q);
            }
        }
    }

    let (mi, mj) = order
        .iter()
        .filter_map(|&k| index[k])
        .fold((i64::MAX, i64::MAX), |(a, b), (i, j)| (a.min(i), b.min(j)));
    let mut centres: Vec<Centre> = order
        .iter()
        .filter_map(|&k| {
            let (i, j) = index[k]?;
            let p = loc.pixels.get(k)?;
            Some(Centre {
                x: p.x,
                y: p.y,
                i: i - mi,
                j: j - mj,
            })
        })
        .collect();
    if centres.len() < MIN_CENTRES {
        return Err(Error::NoLattice(
            "fewer than four projected pixels could be indexed",
        ));
    }
    let by_index: HashMap<(i64, i64), usize> =
        centres.iter().enumerate().map(|(k, c)| ((c.i, c.j), k)).collect();
    if config.smoothing_radius > 0 {
        centres = smoothed(&centres, &by_index, config);
    }
    let located = centres.len();
    let mut by_index = by_index;
    complete(&mut centres, &mut by_index, dim, config);
    let filled = centres.len() - located;
    let block_frames: Vec<Option<Mat2>> = order
        .iter()
        .map(|&k| loc.pixels.get(k).and_then(|p| frame_of(&p.lines)))
        .collect();
    let to_lattice = centres
        .iter()
        .zip(&block_frames)
        .map(|(c, fallback)| {
            let step = |di: i64, dj: i64| -> Option<[f64; 2]> {
                let ahead = by_index.get(&(c.i + di, c.j + dj)).and_then(|&k| centres.get(k));
                let behind = by_index.get(&(c.i - di, c.j - dj)).and_then(|&k| centres.get(k));
                match (ahead, behind) {
                    (Some(a), Some(b)) => Some([0.5 * (a.x - b.x), 0.5 * (a.y - b.y)]),
                    (Some(a), None) => Some([a.x - c.x, a.y - c.y]),
                    (None, Some(b)) => Some([c.x - b.x, c.y - b.y]),
                    (None, None) => None,
                }
            };
            let fb = fallback.unwrap_or([[1.0 / period, 0.0], [0.0, 1.0 / period]]);
            // camera frame F = [a1 a2] (columns); fall back column by column
            let block = inverse(&fb).unwrap_or([[period, 0.0], [0.0, period]]);
            let a1 = step(1, 0).unwrap_or([block[0][0], block[1][0]]);
            let a2 = step(0, 1).unwrap_or([block[0][1], block[1][1]]);
            inverse(&[[a1[0], a2[0]], [a1[1], a2[1]]]).unwrap_or(fb)
        })
        .collect();
    let (min_i, min_j) = centres.iter().fold((0, 0), |(a, b), c| (a.min(c.i), b.min(c.j)));
    if min_i < 0 || min_j < 0 {
        // completion never reaches below the located minimum; keep the indices >= 0 anyway
        for c in &mut centres {
            c.i -= min_i;
            c.j -= min_j;
        }
    }
    let grid_cols = centres.iter().map(|c| c.i + 1).max().unwrap_or(0) as usize;
    let grid_rows = centres.iter().map(|c| c.j + 1).max().unwrap_or(0) as usize;
    let mut grid = vec![u32::MAX; grid_cols * grid_rows];
    for (k, c) in centres.iter().enumerate() {
        if let Some(g) = grid.get_mut(c.j as usize * grid_cols + c.i as usize) {
            *g = k as u32;
        }
    }
    Ok(Lattice {
        unindexed: points.len() - located,
        filled,
        period,
        buckets: Buckets::new(
            &centres.iter().map(|c| (c.x, c.y)).collect::<Vec<_>>(),
            dim,
            period,
        ),
        centres,
        to_lattice,
        grid,
        grid_cols,
    })
}

/// Fewest neighbours of a local affine fit (twice its three parameters per coordinate).
const MIN_FIT_POINTS: usize = 6;

/// Least-squares polynomial fit of `(x, y)` over lattice offsets `(a, b)` — affine
/// (`1, a, b`) or, with `quadratic`, also `a², ab, b²` — evaluated at `(0, 0)`, with the
/// residual of each point; `None` if singular.
fn fit_at_origin(points: &[(f64, f64, f64, f64)], quadratic: bool) -> Option<((f64, f64), Vec<f64>)> {
    let n = if quadratic { 6 } else { 3 };
    let basis = |a: f64, b: f64| [1.0, a, b, a * a, a * b, b * b];
    let mut m = [[0.0f64; 6]; 6];
    let (mut rx, mut ry) = ([0.0f64; 6], [0.0f64; 6]);
    for &(a, b, x, y) in points {
        let f = basis(a, b);
        for r in 0..n {
            for c in 0..n {
                m[r][c] += f[r] * f[c];
            }
            rx[r] += f[r] * x;
            ry[r] += f[r] * y;
        }
    }
    let px = solve(m, rx, n)?;
    let py = solve(m, ry, n)?;
    let eval =
        |p: &[f64; 6], a: f64, b: f64| basis(a, b).iter().zip(p).take(n).map(|(f, c)| f * c).sum::<f64>();
    let res = points
        .iter()
        .map(|&(a, b, x, y)| (eval(&px, a, b) - x).hypot(eval(&py, a, b) - y))
        .collect();
    Some(((px[0], py[0]), res))
}

/// Solves the leading `n x n` block of `m x = r` by Gaussian elimination with partial
/// pivoting; `None` if (near) singular.
fn solve(mut m: [[f64; 6]; 6], mut r: [f64; 6], n: usize) -> Option<[f64; 6]> {
    for col in 0..n {
        let piv = (col..n).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        if !m[piv][col].is_finite() || m[piv][col].abs() < SINGULAR_PIVOT {
            return None;
        }
        m.swap(col, piv);
        r.swap(col, piv);
        let (pivot, pivot_r) = (m[col], r[col]);
        for row in col + 1..n {
            let f = m[row][col] / pivot[col];
            for (v, p) in m[row].iter_mut().zip(pivot).take(n).skip(col) {
                *v -= f * p;
            }
            r[row] -= f * pivot_r;
        }
    }
    let mut x = [0.0; 6];
    for row in (0..n).rev() {
        let s: f64 = (row + 1..n).map(|c| m[row][c] * x[c]).sum();
        x[row] = (r[row] - s) / m[row][row];
    }
    Some(x)
}

/// Pivot below which the normal equations of a local fit count as singular (their
/// entries are counts and squared offsets of order 1–100).
const SINGULAR_PIVOT: f64 = 1e-9;

/// Each centre replaced by its local fit (see [`LatticeConfig::smoothing_radius`]):
/// affine, or quadratic where asked and the whole neighbourhood is indexed.
fn smoothed(
    centres: &[Centre],
    by_index: &HashMap<(i64, i64), usize>,
    config: &LatticeConfig,
) -> Vec<Centre> {
    let r = config.smoothing_radius as i64;
    let full = ((2 * r + 1) * (2 * r + 1)) as usize;
    let quadratic = |n: usize| config.quadratic_smoothing && n >= full.max(2 * MIN_FIT_POINTS);
    centres
        .iter()
        .map(|c| {
            let mut pts: Vec<(f64, f64, f64, f64)> = Vec::new();
            for b in -r..=r {
                for a in -r..=r {
                    if let Some(n) = by_index.get(&(c.i + a, c.j + b)).and_then(|&k| centres.get(k)) {
                        pts.push((a as f64, b as f64, n.x, n.y));
                    }
                }
            }
            if pts.len() < MIN_FIT_POINTS {
                return *c;
            }
            let Some((_, res)) = fit_at_origin(&pts, quadratic(pts.len())) else {
                return *c;
            };
            let kept: Vec<_> = pts
                .iter()
                .zip(&res)
                .filter(|(_, r)| **r <= config.outlier)
                .map(|(p, _)| *p)
                .collect();
            match (kept.len() >= MIN_FIT_POINTS)
                .then(|| fit_at_origin(&kept, quadratic(kept.len())))
                .flatten()
            {
                Some(((x, y), _)) => Centre { x, y, ..*c },
                None => *c,
            }
        })
        .collect()
}

/// Lattice completion (see [`LatticeConfig::fill_passes`]).
fn complete(
    centres: &mut Vec<Centre>,
    by_index: &mut HashMap<(i64, i64), usize>,
    dim: (usize, usize),
    config: &LatticeConfig,
) {
    let r = config.smoothing_radius.max(1) as i64 + 1;
    let inside =
        |x: f64, y: f64| x >= -0.5 && y >= -0.5 && x <= dim.1 as f64 - 0.5 && y <= dim.0 as f64 - 0.5;
    for _ in 0..config.fill_passes {
        let mut missing: Vec<(i64, i64)> = Vec::new();
        for c in centres.iter() {
            for (di, dj) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                let k = (c.i + di, c.j + dj);
                if !by_index.contains_key(&k) {
                    missing.push(k);
                }
            }
        }
        missing.sort_unstable();
        missing.dedup();
        let mut added = Vec::new();
        for (i, j) in missing {
            let has = |a: i64, b: i64| by_index.contains_key(&(i + a, j + b));
            let along_i = (1..=r).any(|d| has(d, 0)) && (1..=r).any(|d| has(-d, 0));
            let along_j = (1..=r).any(|d| has(0, d)) && (1..=r).any(|d| has(0, -d));
            if !(along_i || along_j) {
                continue;
            }
            let mut pts = Vec::new();
            for b in -r..=r {
                for a in -r..=r {
                    if let Some(n) = by_index.get(&(i + a, j + b)).and_then(|&k| centres.get(k)) {
                        pts.push((a as f64, b as f64, n.x, n.y));
                    }
                }
            }
            if pts.len() < MIN_FIT_POINTS {
                continue;
            }
            if let Some(((x, y), _)) = fit_at_origin(&pts, false)
                && inside(x, y)
            {
                added.push(Centre { x, y, i, j });
            }
        }
        if added.is_empty() {
            break;
        }
        for c in added {
            by_index.insert((c.i, c.j), centres.len());
            centres.push(c);
        }
    }
}

/// The block's camera-displacement -> lattice-offset matrix `[v1ᵀ; v2ᵀ] / 2 pi`.
fn frame_of(lines: &LineSets) -> Option<Mat2> {
    let k = 1.0 / (2.0 * std::f64::consts::PI);
    let m = [
        [k * lines.first[0], k * lines.first[1]],
        [k * lines.second[0], k * lines.second[1]],
    ];
    inverse(&m).map(|_| m)
}
