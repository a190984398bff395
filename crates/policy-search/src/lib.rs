//! Markov field policies learned by forward reinforcement learning (Boularias, Kroemer &
//! Peters, "Algorithms for Learning Markov Field Policies", §3; docs/design.md §2–§3).
//!
//! A Markov field policy is a distribution over policies that prefers those agreeing with a
//! state-similarity graph: Eq. 2 scores a joint action by its estimated values and by how well
//! a smooth value function over the graph explains it. Algorithm 1 samples policies from that
//! distribution, discards those whose regularised Bellman error exceeds ε, executes one, and
//! re-estimates. Its pieces:
//!
//! - the pairwise MRF of Eq. 2 for tabular problems ([`MrfPolicy`], sampled by Gibbs sweeps and
//!   maximised by α-expansion on mrf-infer) and Metropolis–Hastings over continuous policy
//!   parameters with the Eq. 2 score estimated from samples ([`MetropolisHastings`], §3.4);
//! - the dual of the Bellman-error constraint and its proximal update ([`dual_step`], §3.3);
//! - Algorithm 1 on finite-horizon tabular problems, with the exact regret of every episode
//!   ([`TabularMrfSearch`], and its λ = 0 baseline, sampling by estimated values alone), and
//!   for continuous policies such as the cart-pole swing-up of §5.1 ([`EpisodicMrfSearch`],
//!   the dictionary reading of §3.4, on a [`CartPoleTask`]);
//! - the baselines of Figure 1 in the same harness: the cross-entropy method ([`Cem`]) and
//!   PoWER ([`Power`]), and the REPS duals ([`episodic_reps`], [`step_reps`]);
//! - the observer of a search ([`EpisodeRecord`], [`SearchObserver`]) and the continuous task
//!   interface shared by every method ([`ContinuousTask`], [`Rollout`], [`ContinuousSearch`]);
//! - reproducible parallel trials and learning-curve statistics ([`run_trials`],
//!   [`LearningCurve`], [`MeanStderr`]): every trial seeded by its index alone, so the result
//!   is the same whatever the thread count.
//!
//! ```
//! use envs::GridworldParams;
//! use policy_search::{TabularMrfSearch, TabularSearchParams};
//!
//! // A 4 × 4 grid with a goal in the far corner, 10 % slip, 8 steps per episode.
//! let grid = GridworldParams::new(4, 4)
//!     .goal(3, 3, 1.0)
//!     .slip(0.1)
//!     .gamma(0.95)
//!     .horizon(8)
//!     .check()?
//!     .build()?;
//!
//! // Algorithm 1 with ε = 0.08 and the grid's 4-neighbour graph as the kernel: 20 episodes,
//! // seeded, one record per executed episode.
//! let search = TabularMrfSearch::new(TabularSearchParams::new(0.08).check()?);
//! let records = search.run_trial(grid.mdp(), &grid.kernel(), 20, 7, &mut ())?;
//! assert_eq!(records.len(), 20);
//! for r in &records {
//!     // The exact regret V*(d₀) − V^π(d₀) of the executed policy: never below 0.
//!     let regret = r.regret.expect("tabular problems know their optimum");
//!     assert!(regret.is_finite() && regret >= -1e-9);
//!     // Step 2 discards candidates, never more than it drew.
//!     assert!(r.candidates >= 1 && r.discarded <= r.candidates);
//! }
//!
//! // The same seed gives the same run.
//! assert_eq!(search.run_trial(grid.mdp(), &grid.kernel(), 20, 7, &mut ())?, records);
//! # Ok::<(), policy_search::SearchError>(())
//! ```

mod dual;
mod error;
mod linalg;
mod observer;
mod task;

pub use dual::{dual_step, soft_threshold};
pub use error::SearchError;
pub use observer::{EpisodeRecord, ExecutedPolicy, FnObserver, SearchObserver};
pub use task::{ContinuousSearch, ContinuousTask, Rollout};
// mrf_policy re-exports
mod mrf_policy;
pub use mrf_policy::{ActionTransitions, MrfPolicy, MrfPolicyInputs};
// reps re-exports
mod reps;
pub use reps::{
    EpisodicReps, RepsParams, StepReps, ValidRepsParams, episodic_dual, episodic_reps,
    kl_from_uniform, step_dual, step_reps,
};
// tabular re-exports
mod tabular;
pub use tabular::{
    TabularBellmanFit, TabularMrfSearch, TabularSearchParams, ValidTabularSearchParams,
    policy_value, tabular_bellman_error, unit_degree_kernel,
};
// mh re-exports
mod mh;
pub use mh::{MetropolisHastings, MhChain, MhParams, ValidMhParams};
// continuous re-exports
mod continuous;
pub use continuous::{
    Dictionary, DictionaryFit, EpisodicMrfSearch, MrfSearchParams, ValidMrfSearchParams,
};
// cartpole_task re-exports
mod cartpole_task;
pub use cartpole_task::{CartPoleTask, PARAM_SCALE};
// baselines re-exports
mod baselines;
pub use baselines::{Cem, CemParams, Power, PowerParams, ValidCemParams, ValidPowerParams};
// trials re-exports
mod trials;
pub use trials::{
    LearningCurve, MeanStderr, ReachSummary, moving_average, reward_per_step_series, run_parallel,
    run_trials,
};
