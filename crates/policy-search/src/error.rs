//! The crate's error type.

use envs::EnvError;
use mrf_graph::GraphError;
use mrf_infer::InferError;
use rl_core::RlError;

/// Everything that can go wrong in `policy-search`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SearchError {
    /// A hyper-parameter outside its domain (a negative temperature, ε ≤ 0, …).
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The rejected value, printed.
        value: String,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// Two inputs whose shapes disagree.
    #[error("expected {expected} {what}, got {got}")]
    LengthMismatch {
        /// What was counted.
        what: &'static str,
        /// The expected count.
        expected: usize,
        /// The count given.
        got: usize,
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
    /// An error of the RL core (LSTD, Bellman errors, MDPs).
    #[error(transparent)]
    Rl(#[from] RlError),
    /// An error of the inference engine (Gibbs sampling, α-expansion).
    #[error(transparent)]
    Infer(#[from] InferError),
    /// An error of the graph layer (kernels, graphs).
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// An error of an environment.
    #[error(transparent)]
    Env(#[from] EnvError),
}

impl SearchError {
    /// Shorthand for [`SearchError::InvalidParameter`].
    pub fn param(name: &'static str, value: impl ToString, reason: &'static str) -> SearchError {
        SearchError::InvalidParameter {
            name,
            value: value.to_string(),
            reason,
        }
    }

    /// Shorthand for [`SearchError::LengthMismatch`].
    pub fn len(what: &'static str, expected: usize, got: usize) -> SearchError {
        SearchError::LengthMismatch {
            what,
            expected,
            got,
        }
    }
}
