//! The crate's error type.

/// Everything that can go wrong in `mrf-graph`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GraphError {
    /// A node index outside `0..nodes`.
    #[error("edge {edge}: node {node} out of range for a graph with {nodes} nodes")]
    NodeOutOfRange {
        /// Edge index in the input list.
        edge: usize,
        /// The offending node id.
        node: usize,
        /// Number of nodes.
        nodes: usize,
    },
    /// An edge from a node to itself.
    #[error("edge {edge} is a self loop at node {node}")]
    SelfLoop {
        /// Edge index in the input list.
        edge: usize,
        /// The node.
        node: usize,
    },
    /// The same undirected edge given twice.
    #[error("edge {edge} duplicates edge {first} between nodes {i} and {j}")]
    DuplicateEdge {
        /// Index of the repeated edge.
        edge: usize,
        /// Index of its first occurrence.
        first: usize,
        /// One end.
        i: usize,
        /// The other end.
        j: usize,
    },
    /// A NaN or infinite weight or coordinate.
    #[error("{what} is not finite ({value})")]
    NonFinite {
        /// Where.
        what: String,
        /// The value.
        value: f64,
    },
    /// A parameter outside its domain.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Why it is invalid.
        reason: String,
    },
}
