//! Markov field policies learned by forward reinforcement learning (Boularias, Kroemer &
//! Peters, "Algorithms for Learning Markov Field Policies", §3; DESIGN.md §2–§3).
//!
//! A Markov field policy is a distribution over policies that prefers those agreeing with a
//! state-similarity graph. Its pieces:
//!
//! - the dual of the Bellman-error constraint and its proximal update ([`dual_step`], §3.3);
//! - the observer of a search ([`EpisodeRecord`], [`SearchObserver`]) and the continuous task
//!   interface shared by every method ([`ContinuousTask`], [`Rollout`], [`ContinuousSearch`]).

mod dual;
mod error;
mod linalg;
mod observer;
mod task;

pub use dual::{dual_step, soft_threshold};
pub use error::SearchError;
pub use observer::{EpisodeRecord, FnObserver, SearchObserver};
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
    tabular_bellman_error, unit_degree_kernel,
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
