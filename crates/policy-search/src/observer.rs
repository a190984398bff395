//! What a policy search reports after every episode: the learning curve and its diagnostics.

use serde::Serialize;

/// One episode of a policy search: the policy it executed and how the search got there.
///
/// Every method fills `episode`, `ret`, `reward_per_step`, `steps` and `terminated`; the other
/// fields are the diagnostics of the methods that have them (`None` elsewhere).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct EpisodeRecord {
    /// Episode index, from 0.
    pub episode: usize,
    /// Undiscounted return of the executed episode.
    pub ret: f64,
    /// `ret / horizon`: the average reward per time step of the executed policy, the y axis of
    /// the paper's Figure 1. Steps after an early termination count as 0.
    pub reward_per_step: f64,
    /// Steps actually taken (fewer than the horizon after a termination).
    pub steps: usize,
    /// Whether the episode ended by termination (a track limit, an absorbing state).
    pub terminated: bool,
    /// Temperature τ under which the executed policy was sampled.
    pub tau: Option<f64>,
    /// Acceptance rate of the Metropolis–Hastings chain that produced the executed policy.
    pub acceptance: Option<f64>,
    /// Candidates drawn for this episode (1 when the first was kept).
    pub candidates: usize,
    /// Candidates discarded by the Bellman-error test (Algorithm 1, step 2).
    pub discarded: usize,
    /// Every candidate failed the test and the least bad one was executed.
    pub kept_least_bad: bool,
    /// Regularised Bellman error per transition of the executed policy.
    pub bellman_error: Option<f64>,
    /// `‖λ‖₁` after this episode's dual update.
    pub lambda_norm: Option<f64>,
    /// Exact value of the executed policy from the start distribution (tabular problems).
    pub value: Option<f64>,
    /// `V*(start) − value`, where the optimum is known (tabular problems).
    pub regret: Option<f64>,
}

impl EpisodeRecord {
    /// A record with the fields every method fills and no diagnostics.
    pub fn new(episode: usize, ret: f64, horizon: usize, steps: usize, terminated: bool) -> Self {
        EpisodeRecord {
            episode,
            ret,
            reward_per_step: if horizon == 0 {
                0.0
            } else {
                ret / horizon as f64
            },
            steps,
            terminated,
            tau: None,
            acceptance: None,
            candidates: 1,
            discarded: 0,
            kept_least_bad: false,
            bellman_error: None,
            lambda_norm: None,
            value: None,
            regret: None,
        }
    }
}

/// The policy an episode executed, as [`SearchObserver::executed`] sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ExecutedPolicy<'a> {
    /// The parameters Θ of a continuous task's policy ([`crate::ContinuousTask::rollout`]
    /// runs them again).
    Params(&'a [f64]),
    /// A deterministic non-stationary policy of a finite MDP: `actions[t * states + s]` is the
    /// action at step `t` in state `s`, for `t < horizon`.
    Actions {
        /// Steps of the policy.
        horizon: usize,
        /// States of the MDP.
        states: usize,
        /// The actions, row-major `horizon × states`.
        actions: &'a [u32],
    },
}

/// Receives every episode of a search as it happens.
pub trait SearchObserver {
    /// Called once per executed episode, in order.
    fn episode(&mut self, record: &EpisodeRecord);

    /// Called once per executed episode with the policy it executed, just before
    /// [`SearchObserver::episode`] with its record. By default ignored: an observer that keeps
    /// the last one has the trial's learned policy.
    fn executed(&mut self, episode: usize, policy: ExecutedPolicy<'_>) {
        let _ = (episode, policy);
    }
}

/// Observes nothing.
impl SearchObserver for () {
    fn episode(&mut self, _record: &EpisodeRecord) {}
}

/// Keeps every record.
impl SearchObserver for Vec<EpisodeRecord> {
    fn episode(&mut self, record: &EpisodeRecord) {
        self.push(record.clone());
    }
}

/// Adapts a closure into an observer.
pub struct FnObserver<F>(pub F);

impl<F: FnMut(&EpisodeRecord)> SearchObserver for FnObserver<F> {
    fn episode(&mut self, record: &EpisodeRecord) {
        (self.0)(record)
    }
}
