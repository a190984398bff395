//! Episodic control tasks with a continuous action and a parametric policy class: the setting
//! of the paper's §3.4 (cart-pole swing-up), shared by Algorithm 1 and its baselines.

use crate::error::SearchError;

/// One executed episode: `steps` transitions `(s_k, a_k, r_k, s_{k+1})`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Rollout {
    /// Length of an observation.
    pub obs_dim: usize,
    /// The states at which actions were taken, row-major, `steps × obs_dim`.
    pub states: Vec<f64>,
    /// The successor states, row-major, `steps × obs_dim`.
    pub next_states: Vec<f64>,
    /// The actions taken (after the task's action bound).
    pub actions: Vec<f64>,
    /// The rewards received.
    pub rewards: Vec<f64>,
    /// Whether the last transition is terminal (no bootstrap from its successor).
    pub terminated: bool,
    /// The episode length the task allows; `reward_per_step` divides by it.
    pub horizon: usize,
}

impl Rollout {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// Whether no step was taken.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// State `k`.
    pub fn state(&self, k: usize) -> &[f64] {
        &self.states[k * self.obs_dim..(k + 1) * self.obs_dim]
    }

    /// Successor of state `k`.
    pub fn next_state(&self, k: usize) -> &[f64] {
        &self.next_states[k * self.obs_dim..(k + 1) * self.obs_dim]
    }

    /// Whether transition `k` is terminal (only the last one can be).
    pub fn is_terminal(&self, k: usize) -> bool {
        self.terminated && k + 1 == self.len()
    }

    /// Undiscounted return.
    pub fn ret(&self) -> f64 {
        self.rewards.iter().sum()
    }

    /// Average reward per time step over the horizon (steps after a termination count 0).
    pub fn reward_per_step(&self) -> f64 {
        if self.horizon == 0 {
            0.0
        } else {
            self.ret() / self.horizon as f64
        }
    }

    /// Checks that the rollout is what a task of observations `obs_dim` long must return: a
    /// positive `obs_dim` equal to the task's, `states` and `next_states` of `len × obs_dim`
    /// entries, one reward per action, at most `horizon` steps, and finite numbers everywhere.
    /// The searches call it on every rollout a task returns, so a faulty task is an error,
    /// not a panic or a silently corrupted fit.
    pub fn validate(&self, obs_dim: usize) -> Result<(), SearchError> {
        if obs_dim == 0 {
            return Err(SearchError::param(
                "obs_dim",
                0,
                "a task's observations have at least one entry",
            ));
        }
        if self.obs_dim != obs_dim {
            return Err(SearchError::len(
                "entries per observation of a rollout",
                obs_dim,
                self.obs_dim,
            ));
        }
        let n = self.actions.len();
        let rows = n.checked_mul(obs_dim).ok_or_else(|| {
            SearchError::param("rollout length", n, "too long for its observations")
        })?;
        if self.states.len() != rows {
            return Err(SearchError::len(
                "state entries of a rollout (steps × obs_dim)",
                rows,
                self.states.len(),
            ));
        }
        if self.next_states.len() != rows {
            return Err(SearchError::len(
                "successor entries of a rollout (steps × obs_dim)",
                rows,
                self.next_states.len(),
            ));
        }
        if self.rewards.len() != n {
            return Err(SearchError::len(
                "rewards of a rollout (one per action)",
                n,
                self.rewards.len(),
            ));
        }
        if n > self.horizon {
            return Err(SearchError::param(
                "rollout length",
                n,
                "a rollout has at most `horizon` steps",
            ));
        }
        for (what, values) in [
            ("rollout state", &self.states),
            ("rollout successor", &self.next_states),
            ("rollout action", &self.actions),
            ("rollout reward", &self.rewards),
        ] {
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(SearchError::NonFinite {
                    what,
                    at: format!("entry {i}"),
                    value: values[i],
                });
            }
        }
        Ok(())
    }
}

/// An episodic task with a scalar continuous action and a policy class `u = π_Θ(s)` over
/// parameters `Θ ∈ ℝᵈ` (paper §3.4: `u = Σ_i p_i q_i(s)`, bounded).
///
/// The task owns everything that depends on what the state means: the policy features, the
/// MRF kernel `K((s, a), (s′, a′))` of Eq. 2, the state-action features of LSTD-Q and the
/// scales that make coordinates comparable. Methods must be deterministic given their
/// arguments (the only randomness of a rollout comes from `seed`), so that a trial is
/// reproducible whatever the thread count.
pub trait ContinuousTask: Sync {
    /// A short name for reports (`"cartpole-swingup"`).
    fn name(&self) -> String;
    /// Length of an observation.
    fn obs_dim(&self) -> usize;
    /// Number of policy parameters `d = |Θ|`.
    fn param_dim(&self) -> usize;
    /// Episode length `H`.
    fn horizon(&self) -> usize;
    /// The action bound: actions lie in `[−bound, bound]`.
    fn action_bound(&self) -> f64;
    /// The policy: `π_Θ(s)`, already bounded. `obs` is `obs_dim` long (the searches pass rows
    /// of validated rollouts only); an implementation may panic otherwise, as slice indexing
    /// does.
    fn action(&self, theta: &[f64], obs: &[f64]) -> f64;
    /// Executes `π_Θ` for one episode from the task's start state; `seed` fixes whatever is
    /// random in the episode (start-state noise, sensor noise), and is ignored by a
    /// deterministic task.
    fn rollout(&self, theta: &[f64], seed: u64) -> Result<Rollout, SearchError>;
    /// The MRF kernel `K((s, a), (s′, a′))` of Eq. 2 (symmetric, `K((s, a), (s, a)) = 1`).
    fn kernel(&self, s: &[f64], a: f64, s2: &[f64], a2: f64) -> f64;
    /// The action part of the kernel: `K` can only be non-zero when `|a − a′| ≤` this width
    /// (used to keep the logged transitions of `T̂`, docs/design.md §3).
    fn action_width(&self) -> f64;
    /// Per-coordinate scales of an observation, for distances between states (building the
    /// dictionary of representative states).
    fn state_scale(&self) -> Vec<f64>;
    /// `Θ₀`, where every search starts (its mean).
    fn initial_params(&self) -> Vec<f64>;
    /// Per-parameter exploration scales (proposal widths, initial standard deviations).
    fn param_scale(&self) -> Vec<f64>;
    /// Number of state-action features of LSTD-Q.
    fn q_dim(&self) -> usize;
    /// The state-action features `φ(s, a)` of LSTD-Q, written into `out` (`q_dim` long).
    fn q_features(&self, s: &[f64], a: f64, out: &mut [f64]);
}

/// A policy-search method that runs one trial of a given number of episodes on a task.
pub trait ContinuousSearch: Sync {
    /// The method's name in reports and JSON (`"mrf-eps-0.1"`, `"values-only"`, `"cem"`).
    fn name(&self) -> String;
    /// Runs one trial of `episodes` episodes, seeded by `seed`, reporting every episode to
    /// `observer`; returns the records in order.
    fn run_trial(
        &self,
        task: &dyn ContinuousTask,
        episodes: usize,
        seed: u64,
        observer: &mut dyn SearchObserver,
    ) -> Result<Vec<EpisodeRecord>, SearchError>;
}

use crate::observer::{EpisodeRecord, SearchObserver};
