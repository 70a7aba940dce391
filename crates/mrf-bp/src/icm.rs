//! Iterated conditional modes (Besag): the greedy baseline for MAP labelling.
//!
//! Each sweep visits the nodes in order and gives each the label minimising its unary cost
//! plus the pairwise costs to its neighbours' current labels; the energy (eq 2.24) never
//! increases, and the process stops at a local minimum where no single change helps.

use crate::error::{Error, Result};
use crate::model::Mrf;

/// Options of ICM.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IcmOptions {
    /// Maximum number of sweeps over all nodes.
    pub max_sweeps: usize,
}

impl Default for IcmOptions {
    fn default() -> Self {
        Self { max_sweeps: 100 }
    }
}

/// Outcome of ICM.
#[derive(Debug, Clone, PartialEq)]
pub struct IcmResult {
    /// Final labelling.
    pub labels: Vec<usize>,
    /// Its energy (eq 2.24).
    pub energy: f64,
    /// Sweeps run.
    pub sweeps: usize,
    /// Whether a sweep changed nothing (a local minimum was reached).
    pub converged: bool,
}

/// Runs ICM from `initial` (or, if `None`, from each node's cheapest unary label).
pub fn icm(mrf: &Mrf, initial: Option<&[usize]>, options: &IcmOptions) -> Result<IcmResult> {
    let mut labels = match initial {
        Some(l) => {
            mrf.check_labelling(l)?;
            l.to_vec()
        }
        None => mrf.unary_argmin(),
    };
    let mut sweeps = 0;
    let mut converged = false;
    while sweeps < options.max_sweeps {
        sweeps += 1;
        let mut changed = false;
        for a in 0..mrf.num_nodes() {
            let mut best = labels[a];
            let mut best_cost = f32::INFINITY;
            for (la, &u) in mrf.unary(a).iter().enumerate() {
                let mut c = u;
                for nb in mrf.neighbours(a) {
                    c += mrf.edge_cost_from(nb.edge, a, la, labels[nb.node]);
                }
                if c.is_nan() {
                    return Err(Error::NonFiniteCost {
                        what: "pairwise cost",
                    });
                }
                // Strict improvement only, so ties keep the current label and ICM terminates.
                if c < best_cost || (c == best_cost && la == labels[a]) {
                    best_cost = c;
                    best = la;
                }
            }
            if best != labels[a] {
                labels[a] = best;
                changed = true;
            }
        }
        if !changed {
            converged = true;
            break;
        }
    }
    let energy = mrf.energy(&labels)?;
    Ok(IcmResult {
        labels,
        energy,
        sweeps,
        converged,
    })
}
