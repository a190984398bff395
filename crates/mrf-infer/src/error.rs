//! The crate's error type.

use std::fmt;
use std::path::PathBuf;

/// A malformed input file: which file, which line (1-based; 0 when the file as a whole is
/// at fault, e.g. it ends early) and what was expected there.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseError {
    /// The file name as given by the caller (or `<memory>` for in-memory input).
    pub file: String,
    /// 1-based line number; 0 for errors about the file as a whole.
    pub line: usize,
    /// What was wrong and what was expected.
    pub message: String,
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 {
            write!(f, "{}: {}", self.file, self.message)
        } else {
            write!(f, "{}:{}: {}", self.file, self.line, self.message)
        }
    }
}

impl std::error::Error for ParseError {}

/// Everything that can go wrong in `mrf-infer`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InferError {
    /// A site index outside `0..sites`.
    #[error("site {site} out of range for a model with {sites} sites")]
    SiteOutOfRange {
        /// The offending index.
        site: usize,
        /// Number of sites in the model.
        sites: usize,
    },
    /// A max-flow node id outside `0..nodes`.
    #[error("max-flow node {node} out of range for a graph with {nodes} nodes")]
    NodeOutOfRange {
        /// The offending id.
        node: usize,
        /// Number of nodes in the graph.
        nodes: usize,
    },
    /// A label outside the site's label set.
    #[error("label {label} at site {site} out of range: the site has {labels} labels")]
    LabelOutOfRange {
        /// The site.
        site: usize,
        /// The offending label.
        label: usize,
        /// Number of labels of that site.
        labels: usize,
    },
    /// A labelling, unary block or table of the wrong length.
    #[error("{what}: expected {expected} entries, got {got}")]
    WrongLength {
        /// What was being checked.
        what: String,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// An edge from a site to itself.
    #[error("edge {edge} is a self loop at site {site}")]
    SelfLoop {
        /// Edge index.
        edge: usize,
        /// The site.
        site: usize,
    },
    /// A NaN or infinite number where a finite one is required.
    #[error("{what} is not finite ({value})")]
    NonFinite {
        /// Where the number was found.
        what: String,
        /// The value.
        value: f64,
    },
    /// A negative capacity or other out-of-domain number.
    #[error("{what} must be non-negative, got {value}")]
    Negative {
        /// Where the number was found.
        what: String,
        /// The value.
        value: f64,
    },
    /// A hyper-parameter outside its domain.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Why it is invalid.
        reason: String,
    },
    /// An expansion (or swap) move that is not submodular, under
    /// [`NonSubmodular::Error`](crate::NonSubmodular::Error).
    #[error(
        "the {kind} move for label {label} is not submodular on edge {edge} (sites {i} and {j}): \
         B + C - A - D = {violation:.6e} < 0"
    )]
    NotSubmodular {
        /// "expansion" or "swap".
        kind: &'static str,
        /// The move's label α.
        label: usize,
        /// Edge index.
        edge: usize,
        /// First site of the edge.
        i: usize,
        /// Second site of the edge.
        j: usize,
        /// `B + C − A − D` of the binary move term (negative = not submodular).
        violation: f64,
    },
    /// A problem too large for an exact method.
    #[error("too large for exact inference: {reason}")]
    TooLarge {
        /// Why.
        reason: String,
    },
    /// A malformed input file.
    #[error(transparent)]
    Parse(#[from] ParseError),
    /// An operating-system I/O error, with the path involved.
    #[error("I/O error on {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// An error from the graph layer.
    #[error(transparent)]
    Graph(#[from] mrf_graph::GraphError),
}

/// Shorthand for `Result<T, InferError>`.
pub type Result<T, E = InferError> = std::result::Result<T, E>;
