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
