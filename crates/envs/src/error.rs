//! The crate's error type.

use mrf_graph::GraphError;
use rl_core::RlError;

/// Everything that can go wrong in `envs`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EnvError {
    /// A parameter outside its domain.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The rejected value, printed.
        value: String,
        /// Why it is invalid.
        reason: String,
    },
    /// An error from the RL core (building the MDP, a policy…).
    #[error(transparent)]
    Rl(#[from] RlError),
    /// An error from the graph layer.
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// A malformed input file.
    #[error("{file}{}: expected {expected}", .line.map(|l| format!(":{l}")).unwrap_or_default())]
    Parse {
        /// The file, as given.
        file: String,
        /// The 1-based line, for line-oriented text formats.
        line: Option<usize>,
        /// What was expected there.
        expected: String,
    },
    /// A file that could not be read.
    #[error("{file}: {message}")]
    Io {
        /// The file, as given.
        file: String,
        /// The operating system's message.
        message: String,
    },
}

impl EnvError {
    /// Shorthand for [`EnvError::InvalidParameter`].
    pub(crate) fn param(
        name: &'static str,
        value: impl ToString,
        reason: impl Into<String>,
    ) -> Self {
        EnvError::InvalidParameter {
            name,
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}
