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
    /// More nodes (or points) than `u32` ids can name.
    #[error("{nodes} nodes do not fit in u32 node ids")]
    TooManyNodes {
        /// The requested number of nodes.
        nodes: usize,
    },
    /// A flat coordinate buffer whose length is not a multiple of the dimension.
    #[error("{len} coordinates do not split into points of dimension {dim}")]
    DimensionMismatch {
        /// Length of the coordinate buffer.
        len: usize,
        /// The dimension asked for.
        dim: usize,
    },
    /// Two inputs that must have the same length do not.
    #[error("{what}: expected {expected}, got {got}")]
    LengthMismatch {
        /// What was measured.
        what: &'static str,
        /// The length required.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// A node id (a source, a state) that is not in the graph.
    #[error("node {node} is not in a graph with {nodes} nodes")]
    NodeNotInGraph {
        /// The node id.
        node: usize,
        /// Number of nodes.
        nodes: usize,
    },
    /// A negative edge weight where weights are used as lengths.
    #[error("edge ({i}, {j}) has negative length {weight}")]
    NegativeLength {
        /// One end.
        i: usize,
        /// The other end.
        j: usize,
        /// The weight.
        weight: f64,
    },
    /// Fewer than `k` other nodes can be reached from a node.
    #[error("node {node} reaches only {found} other nodes, fewer than k = {k}")]
    NotEnoughNeighbors {
        /// The node.
        node: usize,
        /// How many other nodes it reaches.
        found: usize,
        /// The number asked for.
        k: usize,
    },
    /// An action that the action similarity cannot compare.
    #[error("action {index}: {reason}")]
    InvalidAction {
        /// Index of the action (the state it was chosen in).
        index: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// An input too large for a dense, quadratic-size result.
    #[error("{what}: {size} exceeds the limit of {limit}")]
    TooLarge {
        /// What would be too large.
        what: &'static str,
        /// The size asked for.
        size: usize,
        /// The largest size allowed.
        limit: usize,
    },
    /// The k-d tree could not be built.
    #[error("k-d tree construction failed: {0}")]
    KdTree(String),
}
