//! 4-connected lattices (the first-order neighbourhood `c = 1` of eq 2.21).
//!
//! Node `(x, y)` of a `width x height` grid has index `y * width + x` (row-major, as the
//! image arrays of the workspace). Each node is joined to its right and lower neighbours.

use crate::error::{Error, Result};
use crate::model::{Mrf, MrfBuilder, PairwiseTerm, TermId};

/// Orientation of a grid edge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Orientation {
    /// Between `(x, y)` and `(x + 1, y)`.
    Horizontal,
    /// Between `(x, y)` and `(x, y + 1)`.
    Vertical,
}

/// A `width x height` 4-connected grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Grid {
    /// Number of columns.
    pub width: usize,
    /// Number of rows.
    pub height: usize,
}

impl Grid {
    /// A grid; both sides must be positive.
    pub fn new(width: usize, height: usize) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(Error::InvalidParameter {
                name: "grid size",
                reason: "width and height must be positive",
            });
        }
        width.checked_mul(height).ok_or(Error::TooLarge {
            what: "grid node count",
        })?;
        Ok(Self { width, height })
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    /// Always false for a grid made by [`Grid::new`].
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Node index of `(x, y)`.
    pub fn node(&self, x: usize, y: usize) -> usize {
        y * self.width + x
    }

    /// `(x, y)` of node index `node`.
    pub fn coords(&self, node: usize) -> (usize, usize) {
        (node % self.width, node / self.width)
    }

    /// All edges `(first, second, orientation)`, `first` being the left/upper node.
    pub fn edges(&self) -> impl Iterator<Item = (usize, usize, Orientation)> + '_ {
        let (w, h) = (self.width, self.height);
        (0..h).flat_map(move |y| {
            (0..w).flat_map(move |x| {
                let a = y * w + x;
                let right = (x + 1 < w).then_some((a, a + 1, Orientation::Horizontal));
                let down = (y + 1 < h).then_some((a, a + w, Orientation::Vertical));
                right.into_iter().chain(down)
            })
        })
    }

    /// Adds this grid's edges to `builder`, whose nodes `0..len()` must already exist in
    /// row-major order; `term_for` picks the term of each edge `(first, second, orientation)`.
    pub fn connect(
        &self,
        builder: &mut MrfBuilder,
        mut term_for: impl FnMut(usize, usize, Orientation) -> TermId,
    ) -> Result<()> {
        if builder.num_nodes() != self.len() {
            return Err(Error::SizeMismatch {
                what: "builder nodes vs grid size",
                expected: self.len(),
                found: builder.num_nodes(),
            });
        }
        for (a, b, o) in self.edges() {
            builder.add_edge(a, b, term_for(a, b, o))?;
        }
        Ok(())
    }

    /// A grid MRF with `labels` candidates per node, row-major unary costs `unary`
    /// (`len() * labels` values, node-major) and one pairwise term on every edge.
    pub fn uniform(&self, unary: &[f32], labels: usize, term: PairwiseTerm) -> Result<Mrf> {
        let expected = self.len().checked_mul(labels).ok_or(Error::TooLarge {
            what: "grid unary size",
        })?;
        if unary.len() != expected {
            return Err(Error::SizeMismatch {
                what: "grid unary costs",
                expected,
                found: unary.len(),
            });
        }
        let mut builder = MrfBuilder::new();
        builder.add_nodes_uniform(unary, labels)?;
        let t = builder.add_term(term)?;
        self.connect(&mut builder, |_, _, _| t)?;
        builder.build()
    }
}
