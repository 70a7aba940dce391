//! Pairwise Markov random fields and loopy belief propagation (thesis section 2.3).
//!
//! A labelling problem on a graph `{S, G}` (eq 2.20–2.22) with energy
//!
//! `U(l) = Σ_i D_i(l_i) + Σ_(i,j)∈E V_ij(l_i, l_j)` (eq 2.24, cliques of size one and two),
//!
//! the negative log of the posterior `P(x|y) ∝ Π Φ(x_k, y_k) Π Ψ(x_i, x_j)` (eq 2.27–2.29)
//! with `D = −log Φ`, `V = −log Ψ`. Each node has its *own* finite candidate set
//! `0..K_i` (as in Freeman's example-based super-resolution, where the candidates of a patch
//! are its nearest training examples), so label counts may differ between nodes.
//!
//! - [`model`]: [`MrfBuilder`] / [`Mrf`]; pairwise terms as dense matrices, on-demand
//!   closures over `(node, label, node, label)`, or analytic costs on ordered labels
//!   (truncated linear, truncated quadratic, Potts); energy evaluation (eq 2.24).
//! - [`bp`]: min-sum loopy BP (the MAP rules eq 2.30–2.31 in the negative-log domain) with
//!   normalisation, damping, synchronous or checkerboard schedules, and a sum-product variant
//!   for marginals.
//! - [`distance_transform`]: Felzenszwalb–Huttenlocher O(K) message updates used for the
//!   ordered-label terms.
//! - [`icm`](mod@icm): iterated conditional modes, the greedy baseline.
//! - [`grid`]: 4-connected lattices.
//!
//! BP is exact on chains and trees; on loopy graphs it is an approximation that usually
//! reaches much lower energies than ICM.
//!
//! ```
//! use mrf_bp::{BpOptions, Grid, PairwiseTerm, icm, IcmOptions, min_sum};
//!
//! // Denoise a 1-D step on a 8x1 grid with 4 grey levels and a truncated linear prior.
//! let noisy = [0usize, 0, 3, 0, 3, 3, 0, 3];
//! let levels = 4;
//! let unary: Vec<f32> = noisy
//!     .iter()
//!     .flat_map(|&o| (0..levels).map(move |l| (l as f32 - o as f32).abs()))
//!     .collect();
//! let grid = Grid::new(8, 1)?;
//! let term = PairwiseTerm::TruncatedLinear { weight: 1.0, truncation: 2.5 };
//! let mrf = grid.uniform(&unary, levels, term)?;
//! let bp = min_sum(&mrf, &BpOptions::default())?;
//! assert!(bp.converged); // a chain is a tree: BP is exact
//! let greedy = icm(&mrf, None, &IcmOptions::default())?;
//! assert!(bp.energy <= greedy.energy);
//! assert_eq!(mrf.energy(&bp.labels)?, bp.energy);
//! # Ok::<(), mrf_bp::Error>(())
//! ```
#![warn(missing_docs)]

pub mod bp;
pub mod distance_transform;
pub mod error;
pub mod grid;
pub mod icm;
mod messages;
pub mod model;

pub use bp::{BpOptions, BpResult, LoopyBp, Marginals, Schedule, SumProductOptions, min_sum, sum_product};
pub use error::{Error, Result};
pub use grid::{Grid, Orientation};
pub use icm::{IcmOptions, IcmResult, icm};
pub use model::{CostMatrix, Edge, Mrf, MrfBuilder, Neighbour, PairwiseFn, PairwiseTerm, TermId};
