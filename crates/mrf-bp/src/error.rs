//! The crate's error type.

use thiserror::Error;

/// Everything that can go wrong when building or solving a pairwise MRF.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Error {
    /// A node was given no candidate labels.
    #[error("node {node} has an empty label set")]
    EmptyLabelSet {
        /// Index of the offending node.
        node: usize,
    },
    /// Two sizes that must agree do not.
    #[error("size mismatch in {what}: expected {expected}, found {found}")]
    SizeMismatch {
        /// What was being checked.
        what: &'static str,
        /// The size required.
        expected: usize,
        /// The size given.
        found: usize,
    },
    /// A cost (unary, pairwise matrix entry, closure result or term parameter) is NaN or infinite.
    #[error("non-finite cost in {what}")]
    NonFiniteCost {
        /// Where the value came from.
        what: &'static str,
    },
    /// A node index is not in the graph.
    #[error("node {node} out of range (graph has {nodes} nodes)")]
    NodeOutOfRange {
        /// The index given.
        node: usize,
        /// Number of nodes in the graph.
        nodes: usize,
    },
    /// A pairwise term id does not belong to this builder.
    #[error("pairwise term {term} out of range ({terms} terms registered)")]
    TermOutOfRange {
        /// The id given.
        term: usize,
        /// Number of terms registered.
        terms: usize,
    },
    /// An edge joins a node to itself.
    #[error("edge joins node {node} to itself")]
    SelfLoop {
        /// The node.
        node: usize,
    },
    /// A labelling names a label a node does not have.
    #[error("label {label} out of range at node {node} ({labels} labels)")]
    LabelOutOfRange {
        /// The node.
        node: usize,
        /// The label given.
        label: usize,
        /// Number of labels at the node.
        labels: usize,
    },
    /// The checkerboard schedule needs a two-colourable (bipartite) graph.
    #[error("the checkerboard schedule needs a bipartite graph; this graph has an odd cycle")]
    NotBipartite,
    /// A parameter is outside its valid range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// The problem is too large for the requested operation.
    #[error("problem too large: {what}")]
    TooLarge {
        /// What overflowed.
        what: &'static str,
    },
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, Error>;
