//! Accuracy of located centres against a known projector lattice (for tests,
//! benchmarks and users with a calibration target).

use std::collections::HashMap;

use crate::error::{Error, Result, positive};
use crate::lattice::Centre;

/// How well a set of located centres matches the true lattice.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CentreAccuracy {
    /// True centres inside the evaluated region.
    pub truth: usize,
    /// Located centres.
    pub found: usize,
    /// True centres with a located centre within the matching radius (each located
    /// centre matched at most once, nearest first).
    pub matched: usize,
    /// Root-mean-square distance of the matched pairs, camera pixels.
    pub rmse: f64,
    /// Largest distance of a matched pair, camera pixels.
    pub max_error: f64,
    /// Share of matched pairs whose index difference `(i - i_true, j - j_true)` is the
    /// most common one: 1 means the lattice index is right up to one offset.
    pub index_consistency: f64,
}

impl CentreAccuracy {
    /// `matched / truth`.
    pub fn detection_rate(&self) -> f64 {
        if self.truth == 0 {
            0.0
        } else {
            self.matched as f64 / self.truth as f64
        }
    }
}

/// Matches `found` to `truth` (each located centre to the nearest unmatched true centre
/// within `radius` pixels). Only true centres at least `border` pixels inside the
/// `dim = (rows, cols)` image count. Errors: empty truth, `radius <= 0`.
pub fn centre_accuracy(
    found: &[Centre],
    truth: &[Centre],
    dim: (usize, usize),
    border: f64,
    radius: f64,
) -> Result<CentreAccuracy> {
    positive("radius", radius)?;
    let inside = |c: &&Centre| {
        c.x >= border - 0.5
            && c.y >= border - 0.5
            && c.x <= dim.1 as f64 - 0.5 - border
            && c.y <= dim.0 as f64 - 0.5 - border
    };
    let truth: Vec<&Centre> = truth.iter().filter(inside).collect();
    if truth.is_empty() {
        return Err(Error::Empty {
            what: "true centres inside the border",
        });
    }
    let cell = radius.max(1.0);
    let key = |x: f64, y: f64| ((x / cell).floor() as i64, (y / cell).floor() as i64);
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (k, t) in truth.iter().enumerate() {
        grid.entry(key(t.x, t.y)).or_default().push(k);
    }
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (f, c) in found.iter().enumerate() {
        let (kx, ky) = key(c.x, c.y);
        for gy in ky - 1..=ky + 1 {
            for gx in kx - 1..=kx + 1 {
                for &t in grid.get(&(gx, gy)).into_iter().flatten() {
                    let d = (truth[t].x - c.x).hypot(truth[t].y - c.y);
                    if d <= radius {
                        pairs.push((d, f, t));
                    }
                }
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut used_f, mut used_t) = (vec![false; found.len()], vec![false; truth.len()]);
    let mut sq = 0.0;
    let mut max_error = 0.0f64;
    let mut offsets: HashMap<(i64, i64), usize> = HashMap::new();
    let mut matched = 0;
    for (d, f, t) in pairs {
        if used_f[f] || used_t[t] {
            continue;
        }
        used_f[f] = true;
        used_t[t] = true;
        matched += 1;
        sq += d * d;
        max_error = max_error.max(d);
        *offsets
            .entry((found[f].i - truth[t].i, found[f].j - truth[t].j))
            .or_default() += 1;
    }
    let modal = offsets.values().copied().max().unwrap_or(0);
    Ok(CentreAccuracy {
        truth: truth.len(),
        found: found.len(),
        matched,
        rmse: if matched > 0 {
            (sq / matched as f64).sqrt()
        } else {
            f64::NAN
        },
        max_error,
        index_consistency: if matched > 0 {
            modal as f64 / matched as f64
        } else {
            0.0
        },
    })
}
