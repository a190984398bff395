//! The crate's error type.

use envs::EnvError;
use mrf_graph::GraphError;
use mrf_infer::InferError;
use rl_core::RlError;

/// Everything that can go wrong in `apprentice`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ApprenticeError {
    /// A hyper-parameter outside its domain (a negative regularisation weight, …).
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The rejected value, printed.
        value: String,
        /// Why it is invalid.
        reason: String,
    },
    /// Two inputs whose shapes disagree.
    #[error("expected {expected} {what}, got {got}")]
    LengthMismatch {
        /// What was counted.
        what: String,
        /// The expected count.
        expected: usize,
        /// The count given.
        got: usize,
    },
    /// An index (state, label, layer, node) out of its range.
    #[error("{what} {index} out of range (at most {bound} exclusive) at {at}")]
    OutOfRange {
        /// What was indexed.
        what: &'static str,
        /// The index given.
        index: usize,
        /// The exclusive bound.
        bound: usize,
        /// Where.
        at: String,
    },
    /// A NaN or infinite number where a finite one is needed.
    #[error("{what} is not finite ({value}) at {at}")]
    NonFinite {
        /// Which quantity.
        what: &'static str,
        /// Where.
        at: String,
        /// The value.
        value: f64,
    },
    /// The optimiser failed (argmin's error, printed).
    #[error("optimisation failed: {0}")]
    Optimizer(String),
    /// A learning problem without any labelled state.
    #[error("no labelled data: {0}")]
    NoData(String),
    /// An error of the RL core.
    #[error(transparent)]
    Rl(#[from] RlError),
    /// An error of the inference engine.
    #[error(transparent)]
    Infer(#[from] InferError),
    /// An error of the graph layer.
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// An error of an environment.
    #[error(transparent)]
    Env(#[from] EnvError),
}

impl ApprenticeError {
    /// Shorthand for [`ApprenticeError::InvalidParameter`].
    pub fn param(name: &'static str, value: impl ToString, reason: impl Into<String>) -> Self {
        ApprenticeError::InvalidParameter {
            name,
            value: value.to_string(),
            reason: reason.into(),
        }
    }

    /// Shorthand for [`ApprenticeError::LengthMismatch`].
    pub fn len(what: impl Into<String>, expected: usize, got: usize) -> Self {
        ApprenticeError::LengthMismatch {
            what: what.into(),
            expected,
            got,
        }
    }

    /// Shorthand for [`ApprenticeError::OutOfRange`].
    pub fn range(what: &'static str, index: usize, bound: usize, at: impl Into<String>) -> Self {
        ApprenticeError::OutOfRange {
            what,
            index,
            bound,
            at: at.into(),
        }
    }
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, ApprenticeError>;
