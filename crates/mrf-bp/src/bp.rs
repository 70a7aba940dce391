//! Loopy belief propagation: min-sum for MAP labellings (eq 2.30–2.31) and sum-product for
//! marginals, with message normalisation, damping and synchronous or checkerboard schedules.
//!
//! Messages live in one flat, preallocated buffer grouped by sender; a sweep over the nodes
//! is split into fixed chunks processed in parallel with rayon, each with its own scratch, so
//! the inner loops never allocate and results do not depend on the thread count.

use std::ops::Range;

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::messages::{self, BATCH, Scratch};
use crate::model::{Mrf, PairwiseTerm, TermId};

/// Nodes per parallel work item (large enough to amortise task overhead, small enough to
/// balance two to eight cores on 64k-node grids).
const CHUNK: usize = 512;

/// Order in which messages are updated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Schedule {
    /// Every message of iteration `t + 1` is computed from the messages of iteration `t`.
    #[default]
    Synchronous,
    /// Red-black: first all messages sent by colour-0 nodes, then those sent by colour-1 nodes
    /// using the fresh ones. Needs a bipartite graph (grids, chains, trees); converges in about
    /// half the iterations of the synchronous schedule and needs one message buffer.
    Checkerboard,
}

/// Options of min-sum loopy BP.
#[derive(Debug, Clone, PartialEq)]
pub struct BpOptions {
    /// Iteration cap (one iteration updates every directed message once).
    pub max_iterations: usize,
    /// Convergence threshold on the largest change of any message entry, in cost units.
    pub tolerance: f32,
    /// Fraction of the previous message kept in each update, in `[0, 1)`: `m ← (1−λ) m_new + λ m_old`.
    pub damping: f32,
    /// Update order.
    pub schedule: Schedule,
    /// Return the lowest-energy labelling decoded over all iterations rather than the last one
    /// (costs one decode and energy evaluation per iteration).
    pub keep_best: bool,
}

impl Default for BpOptions {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            tolerance: 1e-4,
            damping: 0.0,
            schedule: Schedule::Synchronous,
            keep_best: true,
        }
    }
}

/// Outcome of min-sum BP.
#[derive(Debug, Clone, PartialEq)]
pub struct BpResult {
    /// One label per node (argmin of the belief, eq 2.30).
    pub labels: Vec<usize>,
    /// Energy (eq 2.24) of `labels`.
    pub energy: f64,
    /// Iterations run.
    pub iterations: usize,
    /// Whether the largest message change fell below the tolerance.
    pub converged: bool,
    /// Largest message change in the last iteration.
    pub max_change: f32,
    /// Directed messages computed in total (`iterations × 2 × edges`).
    pub message_updates: u64,
}

/// Options of sum-product loopy BP.
#[derive(Debug, Clone, PartialEq)]
pub struct SumProductOptions {
    /// Iteration cap.
    pub max_iterations: usize,
    /// Convergence threshold on the largest change of a (negative-log) message entry.
    pub tolerance: f32,
    /// Fraction of the previous message kept, in `[0, 1)`.
    pub damping: f32,
    /// Update order.
    pub schedule: Schedule,
    /// Temperature `T` of the Gibbs distribution `exp(−U/T)/Z` (eq 2.23), > 0.
    pub temperature: f32,
}

impl Default for SumProductOptions {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            tolerance: 1e-5,
            damping: 0.0,
            schedule: Schedule::Synchronous,
            temperature: 1.0,
        }
    }
}

/// Approximate (exact on trees) marginal probabilities of every node's labels.
#[derive(Debug, Clone, PartialEq)]
pub struct Marginals {
    probabilities: Vec<f32>,
    offsets: Vec<usize>,
    /// Iterations run.
    pub iterations: usize,
    /// Whether the messages converged.
    pub converged: bool,
    /// Largest message change in the last iteration.
    pub max_change: f32,
}

impl Marginals {
    /// Marginal distribution of `node` (sums to 1; empty if out of range).
    pub fn node(&self, node: usize) -> &[f32] {
        match (self.offsets.get(node), self.offsets.get(node + 1)) {
            (Some(&a), Some(&b)) => &self.probabilities[a..b],
            _ => &[],
        }
    }

    /// The most probable label of each node (max-marginal decoding).
    pub fn argmax(&self) -> Vec<usize> {
        self.offsets
            .windows(2)
            .map(|w| {
                let p = &self.probabilities[w[0]..w[1]];
                let mut best = 0;
                for (i, &v) in p.iter().enumerate() {
                    if v > p[best] {
                        best = i;
                    }
                }
                best
            })
            .collect()
    }
}

/// Which message update rule a sweep applies.
#[derive(Debug, Clone, Copy)]
enum Mode {
    MinSum,
    SumProduct { temperature: f32 },
}

/// One directed adjacency entry of a sender, with the buffer offsets of both messages.
#[derive(Debug, Clone, Copy)]
struct Link {
    other: usize,
    other_labels: usize,
    term: usize,
    /// The sender is the edge's first endpoint.
    forward: bool,
    /// Offset of the message sender → other.
    out_off: usize,
    /// Offset of the message other → sender.
    in_off: usize,
}

/// Message buffer layout: senders in `order`, colour 0 first when the graph is bipartite.
#[derive(Debug, Clone)]
struct Layout {
    order: Vec<usize>,
    pos_of: Vec<usize>,
    link_start: Vec<usize>,
    links: Vec<Link>,
    out_start: Vec<usize>,
    /// Number of colour-0 senders (all of them if the graph is not bipartite).
    split: usize,
    bipartite: bool,
}

impl Layout {
    fn new(mrf: &Mrf) -> Result<Self> {
        let n = mrf.num_nodes();
        let (order, split, bipartite) = match mrf.colouring() {
            Some(colour) => {
                let mut order: Vec<usize> = (0..n).filter(|&i| colour[i] == 0).collect();
                let split = order.len();
                order.extend((0..n).filter(|&i| colour[i] == 1));
                (order, split, true)
            }
            None => ((0..n).collect(), n, false),
        };
        let mut pos_of = vec![0; n];
        for (p, &a) in order.iter().enumerate() {
            pos_of[a] = p;
        }
        let edges = mrf.edges();
        // msg_off[2e] = message first → second, msg_off[2e + 1] = second → first.
        let mut msg_off = vec![0usize; 2 * edges.len()];
        let mut out_start = Vec::with_capacity(n + 1);
        let mut cursor = 0usize;
        for &a in &order {
            out_start.push(cursor);
            for nb in mrf.neighbours(a) {
                let dir = usize::from(edges[nb.edge].first != a);
                msg_off[2 * nb.edge + dir] = cursor;
                cursor = cursor
                    .checked_add(mrf.num_labels(nb.node))
                    .ok_or(Error::TooLarge {
                        what: "message buffer",
                    })?;
            }
        }
        out_start.push(cursor);
        let mut link_start = Vec::with_capacity(n + 1);
        let mut links = Vec::with_capacity(2 * edges.len());
        for &a in &order {
            link_start.push(links.len());
            for nb in mrf.neighbours(a) {
                let e = edges[nb.edge];
                let forward = e.first == a;
                let dir = usize::from(!forward);
                links.push(Link {
                    other: nb.node,
                    other_labels: mrf.num_labels(nb.node),
                    term: e.term.index(),
                    forward,
                    out_off: msg_off[2 * nb.edge + dir],
                    in_off: msg_off[2 * nb.edge + (1 - dir)],
                });
            }
        }
        link_start.push(links.len());
        Ok(Self {
            order,
            pos_of,
            link_start,
            links,
            out_start,
            split,
            bipartite,
        })
    }

    fn total(&self) -> usize {
        self.out_start.last().copied().unwrap_or(0)
    }

    fn links(&self, pos: usize) -> &[Link] {
        &self.links[self.link_start[pos]..self.link_start[pos + 1]]
    }
}

/// Where the previous value of a message (for damping and the change measure) is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Previous {
    /// In the input buffer at the same offset (synchronous: old and new buffers share a layout).
    Input,
    /// In the output slot itself, before it is overwritten (checkerboard, in place).
    InPlace,
}

struct Sweep<'a> {
    mrf: &'a Mrf,
    layout: &'a Layout,
    mode: Mode,
    damping: f32,
    input: &'a [f32],
    input_base: usize,
    previous: Previous,
}

/// A reusable loopy-BP solver for one MRF: the message buffers and per-worker scratch are
/// allocated once in [`LoopyBp::new`] and reused by every solve.
#[derive(Debug)]
pub struct LoopyBp<'m> {
    mrf: &'m Mrf,
    layout: Layout,
    messages: Vec<f32>,
    previous: Vec<f32>,
    scratch: Vec<Scratch>,
    labels: Vec<usize>,
}

impl<'m> LoopyBp<'m> {
    /// Prepares buffers for `mrf`.
    pub fn new(mrf: &'m Mrf) -> Result<Self> {
        let layout = Layout::new(mrf)?;
        let total = layout.total();
        let workers = mrf.num_nodes().div_ceil(CHUNK).max(1);
        Ok(Self {
            mrf,
            messages: vec![0.0; total],
            previous: vec![0.0; total],
            scratch: vec![Scratch::new(mrf.max_labels()); workers],
            labels: vec![0; mrf.num_nodes()],
            layout,
        })
    }

    /// Number of directed messages (twice the number of edges).
    pub fn num_messages(&self) -> usize {
        self.layout.links.len()
    }

    /// Min-sum loopy BP for the MAP labelling (minimum energy, eq 2.25–2.31).
    pub fn min_sum(&mut self, options: &BpOptions) -> Result<BpResult> {
        validate_common(options.tolerance, options.damping)?;
        self.check_schedule(options.schedule)?;
        self.messages.fill(0.0);
        let mut iterations = 0;
        let mut converged = false;
        let mut max_change = 0.0f32;
        self.decode();
        let mut best_labels = self.labels.clone();
        let mut best_energy = self.mrf.energy(&best_labels)?;
        while iterations < options.max_iterations {
            max_change = self.iterate(Mode::MinSum, options.damping, options.schedule)?;
            iterations += 1;
            converged = max_change < options.tolerance;
            if options.keep_best || converged || iterations == options.max_iterations {
                self.decode();
                let energy = self.mrf.energy(&self.labels)?;
                if !options.keep_best || energy < best_energy {
                    best_energy = energy;
                    best_labels.copy_from_slice(&self.labels);
                }
            }
            if converged {
                break;
            }
        }
        Ok(BpResult {
            labels: best_labels,
            energy: best_energy,
            iterations,
            converged,
            max_change,
            message_updates: iterations as u64 * self.num_messages() as u64,
        })
    }

    /// Sum-product loopy BP for marginals at a temperature (exact on trees).
    pub fn sum_product(&mut self, options: &SumProductOptions) -> Result<Marginals> {
        validate_common(options.tolerance, options.damping)?;
        if !options.temperature.is_finite() || options.temperature <= 0.0 {
            return Err(Error::InvalidParameter {
                name: "temperature",
                reason: "must be finite and > 0",
            });
        }
        self.check_schedule(options.schedule)?;
        self.messages.fill(0.0);
        let mode = Mode::SumProduct {
            temperature: options.temperature,
        };
        let mut iterations = 0;
        let mut converged = false;
        let mut max_change = 0.0f32;
        while iterations < options.max_iterations {
            max_change = self.iterate(mode, options.damping, options.schedule)?;
            iterations += 1;
            if max_change < options.tolerance {
                converged = true;
                break;
            }
        }
        let offsets = self.mrf.label_offsets().to_vec();
        let mut probabilities = vec![0.0f32; offsets.last().copied().unwrap_or(0)];
        for a in 0..self.mrf.num_nodes() {
            let p = &mut probabilities[offsets[a]..offsets[a + 1]];
            self.belief_into(a, p);
            let lo = p.iter().copied().fold(f32::INFINITY, f32::min);
            let mut sum = 0.0f64;
            for v in p.iter_mut() {
                let e = f64::from(-(*v - lo) / options.temperature).exp();
                *v = e as f32;
                sum += e;
            }
            for v in p.iter_mut() {
                *v = (f64::from(*v) / sum) as f32;
            }
        }
        Ok(Marginals {
            probabilities,
            offsets,
            iterations,
            converged,
            max_change,
        })
    }

    fn check_schedule(&self, schedule: Schedule) -> Result<()> {
        if schedule == Schedule::Checkerboard && !self.layout.bipartite {
            return Err(Error::NotBipartite);
        }
        Ok(())
    }

    /// One full update of every message; returns the largest change.
    fn iterate(&mut self, mode: Mode, damping: f32, schedule: Schedule) -> Result<f32> {
        let n = self.mrf.num_nodes();
        match schedule {
            Schedule::Synchronous => {
                std::mem::swap(&mut self.messages, &mut self.previous);
                let sweep = Sweep {
                    mrf: self.mrf,
                    layout: &self.layout,
                    mode,
                    damping,
                    input: &self.previous,
                    input_base: 0,
                    previous: Previous::Input,
                };
                sweep.run(0..n, &mut self.messages, 0, &mut self.scratch)
            }
            Schedule::Checkerboard => {
                let split = self.layout.split;
                let boundary = self.layout.out_start[split];
                let (first, second) = self.messages.split_at_mut(boundary);
                let sweep0 = Sweep {
                    mrf: self.mrf,
                    layout: &self.layout,
                    mode,
                    damping,
                    input: second,
                    input_base: boundary,
                    previous: Previous::InPlace,
                };
                let c0 = sweep0.run(0..split, first, 0, &mut self.scratch)?;
                let sweep1 = Sweep {
                    mrf: self.mrf,
                    layout: &self.layout,
                    mode,
                    damping,
                    input: first,
                    input_base: 0,
                    previous: Previous::InPlace,
                };
                let c1 = sweep1.run(split..n, second, boundary, &mut self.scratch)?;
                Ok(c0.max(c1))
            }
        }
    }

    /// Belief (min-marginal energy) of node `a`: unary plus all incoming messages.
    fn belief_into(&self, a: usize, out: &mut [f32]) {
        out.copy_from_slice(self.mrf.unary(a));
        for l in self.layout.links(self.layout.pos_of[a]) {
            let m = &self.messages[l.in_off..l.in_off + out.len()];
            for (o, &v) in out.iter_mut().zip(m) {
                *o += v;
            }
        }
    }

    /// Labels = argmin of the beliefs (eq 2.30), in parallel over nodes.
    fn decode(&mut self) {
        let (mrf, layout, messages) = (self.mrf, &self.layout, &self.messages);
        self.labels
            .par_iter_mut()
            .enumerate()
            .with_min_len(CHUNK)
            .for_each(|(a, label)| {
                let links = layout.links(layout.pos_of[a]);
                let mut best = f32::INFINITY;
                let mut best_l = 0;
                for (la, &u) in mrf.unary(a).iter().enumerate() {
                    let mut b = u;
                    for l in links {
                        b += messages[l.in_off + la];
                    }
                    if b < best {
                        best = b;
                        best_l = la;
                    }
                }
                *label = best_l;
            });
    }
}

fn validate_common(tolerance: f32, damping: f32) -> Result<()> {
    if !tolerance.is_finite() || tolerance < 0.0 {
        return Err(Error::InvalidParameter {
            name: "tolerance",
            reason: "must be finite and >= 0",
        });
    }
    if !(0.0..1.0).contains(&damping) {
        return Err(Error::InvalidParameter {
            name: "damping",
            reason: "must be in [0, 1)",
        });
    }
    Ok(())
}

impl Sweep<'_> {
    /// Updates the messages sent by layout positions `pos` into `out` (which starts at global
    /// offset `out_base`), splitting the range over rayon tasks at chunk boundaries.
    fn run(
        &self,
        pos: Range<usize>,
        out: &mut [f32],
        out_base: usize,
        scratch: &mut [Scratch],
    ) -> Result<f32> {
        let chunks = pos.len().div_ceil(CHUNK);
        if chunks <= 1 || scratch.len() < 2 {
            let Some(s) = scratch.first_mut() else {
                return Ok(0.0);
            };
            return self.process(pos, out, out_base, s);
        }
        let left = chunks / 2;
        let mid = pos.start + left * CHUNK;
        let cut = self.layout.out_start[mid] - out_base;
        let (out_lo, out_hi) = out.split_at_mut(cut);
        let (s_lo, s_hi) = scratch.split_at_mut(left);
        let (a, b) = rayon::join(
            || self.run(pos.start..mid, out_lo, out_base, s_lo),
            || self.run(mid..pos.end, out_hi, out_base + cut, s_hi),
        );
        Ok(a?.max(b?))
    }

    fn process(&self, pos: Range<usize>, out: &mut [f32], out_base: usize, s: &mut Scratch) -> Result<f32> {
        let mut change = 0.0f32;
        for p in pos {
            let a = self.layout.order[p];
            let ka = self.mrf.num_labels(a);
            let links = self.layout.links(p);
            let belief = &mut s.belief[..ka];
            belief.copy_from_slice(self.mrf.unary(a));
            for l in links {
                let m = &self.input[l.in_off - self.input_base..][..ka];
                for (b, &v) in belief.iter_mut().zip(m) {
                    *b += v;
                }
            }
            if let Some((weight, truncation)) = self.linear_batch(links) {
                // All links truncated linear (so K_b = K_a): one batched distance transform.
                let hs = &mut s.batch[..ka];
                for (j, l) in links.iter().enumerate() {
                    let m_in = &self.input[l.in_off - self.input_base..][..ka];
                    for ((row, &b), &m) in hs.iter_mut().zip(s.belief.iter()).zip(m_in) {
                        row[j] = b - m;
                    }
                }
                messages::truncated_linear_batch(hs, &weight, &truncation);
                for (j, l) in links.iter().enumerate() {
                    let msg = &mut s.msg[..ka];
                    for (m, row) in msg.iter_mut().zip(hs.iter()) {
                        *m = row[j];
                    }
                    change = change.max(self.emit(l, msg, true, out, out_base)?);
                }
                continue;
            }
            for l in links {
                let m_in = &self.input[l.in_off - self.input_base..][..ka];
                let h = &mut s.h[..ka];
                for ((hv, &b), &m) in h.iter_mut().zip(s.belief.iter()).zip(m_in) {
                    *hv = b - m;
                }
                let msg = &mut s.msg[..l.other_labels];
                let term = self.term(l)?;
                let finite = match self.mode {
                    Mode::MinSum => messages::min_sum(
                        term,
                        l.forward,
                        a,
                        l.other,
                        h,
                        msg,
                        &mut s.envelope_roots,
                        &mut s.envelope_bounds,
                    ),
                    Mode::SumProduct { temperature } => {
                        messages::sum_product(term, l.forward, a, l.other, h, msg, temperature, &mut s.values)
                    }
                };
                change = change.max(self.emit(l, msg, finite, out, out_base)?);
            }
        }
        Ok(change)
    }

    fn term(&self, l: &Link) -> Result<&PairwiseTerm> {
        self.mrf.term(TermId(l.term)).ok_or(Error::TermOutOfRange {
            term: l.term,
            terms: 0,
        })
    }

    /// Weights and truncations if min-sum applies and every link is truncated linear.
    fn linear_batch(&self, links: &[Link]) -> Option<([f32; BATCH], [f32; BATCH])> {
        if !matches!(self.mode, Mode::MinSum) || links.is_empty() || links.len() > BATCH {
            return None;
        }
        let mut weight = [0.0f32; BATCH];
        let mut truncation = [f32::INFINITY; BATCH];
        for (j, l) in links.iter().enumerate() {
            match self.mrf.term(TermId(l.term)) {
                Some(&PairwiseTerm::TruncatedLinear {
                    weight: w,
                    truncation: t,
                }) => {
                    weight[j] = w;
                    truncation[j] = t;
                }
                _ => return None,
            }
        }
        Some((weight, truncation))
    }

    /// Normalises `msg`, damps it against the previous message and writes it to its slot.
    /// Returns the largest change.
    fn emit(&self, l: &Link, msg: &[f32], finite: bool, out: &mut [f32], out_base: usize) -> Result<f32> {
        // Messages are defined up to an additive constant: shift the minimum to zero. All
        // inputs were validated finite, so checking the extremes catches closures returning
        // non-finite values and overflow.
        let (lo, hi) = messages::min_max_of(msg);
        if !finite || !lo.is_finite() || !hi.is_finite() {
            return Err(Error::NonFiniteCost {
                what: "pairwise cost (message)",
            });
        }
        let keep = self.damping;
        let fresh = 1.0 - keep;
        let dst = &mut out[l.out_off - out_base..][..msg.len()];
        Ok(match self.previous {
            Previous::Input => {
                let prev = &self.input[l.out_off - self.input_base..][..msg.len()];
                messages::blend(dst, msg, prev, lo, fresh, keep)
            }
            Previous::InPlace => messages::blend_in_place(dst, msg, lo, fresh, keep),
        })
    }
}

/// Min-sum loopy BP on `mrf` (see [`LoopyBp::min_sum`]).
pub fn min_sum(mrf: &Mrf, options: &BpOptions) -> Result<BpResult> {
    LoopyBp::new(mrf)?.min_sum(options)
}

/// Sum-product loopy BP on `mrf` (see [`LoopyBp::sum_product`]).
pub fn sum_product(mrf: &Mrf, options: &SumProductOptions) -> Result<Marginals> {
    LoopyBp::new(mrf)?.sum_product(options)
}
