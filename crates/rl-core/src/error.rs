//! The crate's error type.

use mrf_graph::GraphError;

/// Everything that can go wrong in `rl-core`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RlError {
    /// A hyper-parameter or model constant outside its domain (γ > 1, a negative temperature…).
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
    /// An index outside its range.
    #[error("{what} {index} out of range (must be < {bound})")]
    IndexOutOfRange {
        /// What the index names.
        what: &'static str,
        /// The index.
        index: usize,
        /// The exclusive upper bound.
        bound: usize,
    },
    /// A NaN or infinite number.
    #[error("{what} is not finite ({value}) at {at}")]
    NonFinite {
        /// Which quantity.
        what: &'static str,
        /// Where, e.g. `"state 3, action 1"`.
        at: String,
        /// The value.
        value: f64,
    },
    /// A negative probability.
    #[error("{what} has a negative probability {value} at {at}")]
    NegativeProbability {
        /// Which distribution.
        what: &'static str,
        /// Where, e.g. `"T(s=3, a=1, s'=4)"`.
        at: String,
        /// The value.
        value: f64,
    },
    /// A distribution whose probabilities do not sum to 1 within the tolerance.
    #[error("{what} at {at} sums to {sum}, not 1 (tolerance {tolerance})")]
    NotStochastic {
        /// Which distribution.
        what: &'static str,
        /// Where, e.g. `"state 3, action 1"`.
        at: String,
        /// The sum.
        sum: f64,
        /// The tolerance used.
        tolerance: f64,
    },
    /// A policy's horizon that differs from the MDP's.
    #[error("the policy has {got} steps, the MDP's horizon is {expected}")]
    HorizonMismatch {
        /// The MDP's horizon.
        expected: usize,
        /// The policy's number of steps.
        got: usize,
    },
    /// An input that must not be empty is.
    #[error("{what} is empty")]
    Empty {
        /// What is empty.
        what: &'static str,
    },
    /// An action outside the environment's action space.
    #[error("action outside the action space: {reason}")]
    InvalidAction {
        /// What is wrong with it.
        reason: String,
    },
    /// `step` called on an episode that has ended, or before the first `reset`.
    #[error("step called {0}; call reset first")]
    NeedsReset(&'static str),
    /// A linear system with no unique solution.
    #[error("{what} is singular or not positive definite")]
    Singular {
        /// Which system.
        what: &'static str,
    },
    /// A matrix that must be positive semi-definite is not (an RKHS penalty on an indefinite
    /// graph kernel).
    #[error(
        "{what} is not positive semi-definite (no Cholesky factorisation after a shift of {shift})"
    )]
    NotPositiveSemidefinite {
        /// Which matrix.
        what: &'static str,
        /// The diagonal shift τ tried: the smallest eigenvalue is below about `−τ`.
        shift: f64,
    },
    /// An optimisation problem the solver could not solve.
    #[error("{what}: the solver stopped with status {status}")]
    Solver {
        /// Which problem.
        what: &'static str,
        /// The solver's status.
        status: String,
    },
    /// An error in the data or the system of step `step` of a finite-horizon problem.
    #[error("step {step}: {source}")]
    AtStep {
        /// The step `t`.
        step: usize,
        /// What went wrong at that step.
        source: Box<RlError>,
    },
    /// An error from the graph layer.
    #[error(transparent)]
    Graph(#[from] GraphError),
}

impl RlError {
    /// Shorthand for [`RlError::InvalidParameter`].
    pub(crate) fn param(name: &'static str, value: impl ToString, reason: &'static str) -> Self {
        RlError::InvalidParameter {
            name,
            value: value.to_string(),
            reason,
        }
    }

    /// Shorthand for [`RlError::LengthMismatch`].
    pub(crate) fn len(what: &'static str, expected: usize, got: usize) -> Self {
        RlError::LengthMismatch {
            what,
            expected,
            got,
        }
    }
}

/// `Ok(())` when `value` is finite, else [`RlError::NonFinite`] naming it.
pub(crate) fn check_finite(
    what: &'static str,
    value: f64,
    at: impl FnOnce() -> String,
) -> Result<(), RlError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(RlError::NonFinite {
            what,
            at: at(),
            value,
        })
    }
}

/// Checks that a discount factor lies in `[0, 1]`.
pub(crate) fn check_gamma(gamma: f64) -> Result<(), RlError> {
    if (0.0..=1.0).contains(&gamma) {
        Ok(())
    } else {
        Err(RlError::param(
            "gamma",
            gamma,
            "a discount factor lies in [0, 1]",
        ))
    }
}
