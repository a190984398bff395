//! The reinforcement-learning core of Markov field policies.
//!
//! Both algorithms of Boularias, Kroemer & Peters, "Algorithms for Learning Markov Field
//! Policies", stand on the same machinery, which this crate provides (docs/design.md §2–§3):
//!
//! - the environment interface, shaped like gymnasium's: [`Env`], [`Space`] ([`Discrete`],
//!   [`BoxSpace`]), [`Step`] (`terminated` = no bootstrap, `truncated` = bootstrap), the
//!   [`TimeLimit`] wrapper and [`MdpEnv`] (a finite MDP as an environment), with per-episode
//!   seeding ([`episode_seed`]);
//! - finite MDPs with sparse transitions, validated ([`FiniteMdp`], [`Reward`]);
//! - policies: [`DeterministicPolicy`], [`StochasticPolicy`], non-stationary
//!   [`NonStationaryPolicy`] `π_{0:H}`, parametric ([`LinearPolicy`], [`SoftmaxPolicy`]);
//! - exact dynamic programming: policy evaluation, backward induction, value iteration, soft
//!   (maximum causal entropy) backward induction, occupancies and the feature expectations
//!   `φ^{π_{t:H}}` of inverse RL (paper §4.1);
//! - datasets of transitions ([`Dataset`], [`Transition`]) and a reproducible parallel sampler
//!   ([`sample_episodes`]);
//! - LSTD and LSTD-Q (ridge and nested), dense and sparse, per step over a finite horizon;
//! - kernel Bellman errors `BE(K, w_{t:t+1}, π_{t:t+1})` (paper §2 and §3.1), the "structure
//!   penalty" of Markov field policies, in L1 (a linear program) and L2 (closed form);
//! - versioned model files ([`persist`]): a learned model or policy saved with serde +
//!   postcard inside a header naming its kind and schema version, written atomically, and
//!   refused with a clear error when it comes from another version or is another kind.
//!
//! ```
//! use rl_core::{FiniteMdp, MdpEnv, Reward, StochasticPolicy, TimeLimit, sample_episodes};
//!
//! // Two states; action 1 moves to state 1, which pays 1 per step.
//! let mdp = FiniteMdp::builder(2, 2)
//!     .transition(0, 0, 0, 1.0)
//!     .transition(0, 1, 1, 1.0)
//!     .transition(1, 0, 0, 1.0)
//!     .transition(1, 1, 1, 1.0)
//!     .reward(Reward::State(vec![0.0, 1.0]))
//!     .init(vec![1.0, 0.0])
//!     .horizon(4)
//!     .build()?;
//! let env = TimeLimit::new(MdpEnv::new(mdp), 4)?;
//! let data = sample_episodes(&env, &StochasticPolicy::uniform(2, 2)?, 8, 100, 7)?;
//! assert_eq!(data.len(), 8 * 4);
//! # Ok::<(), rl_core::RlError>(())
//! ```

mod bellman;
mod dataset;
mod dp;
mod env;
mod error;
mod features;
mod lstd;
mod mdp;
pub mod persist;
mod policy;

pub use dataset::{Dataset, Episode, Transition, rollout, sample_episodes};
pub use env::{BoxSpace, Discrete, Env, MdpEnv, Space, Step, TimeLimit, clone_rng, episode_seed};
pub use error::RlError;
pub use features::{Features, FnFeatures, OneHot, TableFeatures};
pub use mdp::{DEFAULT_TOLERANCE, FiniteMdp, FiniteMdpBuilder, Reward};
pub use policy::{
    DeterministicPolicy, FnPolicy, LinearPolicy, NonStationaryPolicy, ParametricPolicy, Policy,
    SoftmaxPolicy, StochasticPolicy, TabularPolicy, check_policy,
};
// dp re-exports
pub use dp::{
    DENSE_FILL_RATIO, Dynamics, FeatureExpectations, FeatureTable, FiniteValues, OptimalPolicy,
    Representation, SoftSolution, ValidValueIterationParams, ValueIteration, ValueIterationParams,
    backward_induction, backward_induction_with, discounted_visitation, evaluate_discounted,
    evaluate_policy, evaluate_policy_with, feature_expectations, feature_expectations_with,
    soft_backward_induction, soft_backward_induction_with, state_action_occupancy,
    state_action_occupancy_with, state_occupancy, state_occupancy_with, value_iteration,
};
// lstd re-exports
pub use lstd::{
    DENSE_SOLVE_MAX_DIM, FnStateActionFeatures, LstdData, LstdDataRef, LstdParams, LstdRegularizer,
    LstdSolution, OneHotStateAction, StateActionFeatures, ValidLstdParams,
    fitted_backward_induction, lstd, lstd_sparse, td_residuals, td_residuals_sparse,
    transitions_by_step,
};
// bellman re-exports
pub use bellman::{
    BellmanFit, BellmanMethod, BellmanNorm, BellmanParams, EmpiricalTransitions, HorizonFit,
    HorizonStep, Regularizer, SparseMatrix, ValidBellmanParams, dictionary_bellman_error,
    horizon_bellman_error, minimize_residual, sequential_bellman_error, stationary_bellman_error,
    step_bellman_error,
};

/// Compile-time check that the public types can be shared across threads.
const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<FiniteMdp>();
    send_sync::<RlError>();
    send_sync::<DeterministicPolicy>();
    send_sync::<StochasticPolicy>();
    send_sync::<NonStationaryPolicy<StochasticPolicy>>();
    send_sync::<Dataset<usize, usize>>();
    send_sync::<MdpEnv>();
    send_sync::<Dynamics>();
    send_sync::<SoftSolution>();
    send_sync::<FiniteValues>();
    send_sync::<LstdSolution>();
    send_sync::<ValidLstdParams>();
    send_sync::<SparseMatrix>();
    send_sync::<EmpiricalTransitions>();
    send_sync::<ValidBellmanParams>();
    send_sync::<BellmanFit>();
};
