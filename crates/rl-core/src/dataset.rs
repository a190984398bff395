//! Datasets of transitions and the sampler that fills them by rolling out any [`Env`] with any
//! [`Policy`].

use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rayon::prelude::*;

use crate::env::{Env, episode_seed};
use crate::error::RlError;
use crate::policy::Policy;

/// One transition `(s, a, r, s′, terminated, truncated)`, with the step index `t` within its
/// episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition<O, A> {
    /// The state (observation) `s`.
    pub obs: O,
    /// The action `a`.
    pub action: A,
    /// The reward `r`.
    pub reward: f64,
    /// The successor `s′`.
    pub next_obs: O,
    /// `s′` is terminal: its value is 0 (LSTD zeroes `φ(s′)`).
    pub terminated: bool,
    /// The episode was cut after this step: `s′` keeps its value (bootstrap).
    pub truncated: bool,
    /// The step index `t` of `s` within its episode.
    pub t: usize,
}

/// Transitions grouped by episode (each episode contiguous, in order).
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset<O, A> {
    transitions: Vec<Transition<O, A>>,
    /// `episode_starts[k]` is the index of episode `k`'s first transition.
    episode_starts: Vec<usize>,
}

impl<O, A> Default for Dataset<O, A> {
    fn default() -> Self {
        Dataset {
            transitions: Vec::new(),
            episode_starts: Vec::new(),
        }
    }
}

impl<O, A> Dataset<O, A> {
    /// An empty dataset.
    pub fn new() -> Self {
        Self::default()
    }

    /// A dataset of one episode per inner vector (empty episodes are dropped).
    pub fn from_episodes(episodes: Vec<Vec<Transition<O, A>>>) -> Self {
        let mut d = Dataset::new();
        for e in episodes {
            d.push_episode(e);
        }
        d
    }

    /// Appends an episode (ignored if empty).
    pub fn push_episode(&mut self, episode: Vec<Transition<O, A>>) {
        if !episode.is_empty() {
            self.episode_starts.push(self.transitions.len());
            self.transitions.extend(episode);
        }
    }

    /// Appends another dataset's episodes.
    pub fn extend(&mut self, other: Dataset<O, A>) {
        let base = self.transitions.len();
        self.episode_starts
            .extend(other.episode_starts.iter().map(|&s| s + base));
        self.transitions.extend(other.transitions);
    }

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.transitions.len()
    }

    /// Whether there is no transition.
    pub fn is_empty(&self) -> bool {
        self.transitions.is_empty()
    }

    /// All transitions, episode after episode.
    pub fn transitions(&self) -> &[Transition<O, A>] {
        &self.transitions
    }

    /// Number of episodes.
    pub fn num_episodes(&self) -> usize {
        self.episode_starts.len()
    }

    /// Episode `k`'s transitions.
    ///
    /// # Panics
    /// If `k ≥ num_episodes()`.
    pub fn episode(&self, k: usize) -> &[Transition<O, A>] {
        let end = self
            .episode_starts
            .get(k + 1)
            .copied()
            .unwrap_or(self.transitions.len());
        &self.transitions[self.episode_starts[k]..end]
    }

    /// The episodes in order.
    pub fn episodes(&self) -> impl Iterator<Item = &[Transition<O, A>]> + '_ {
        (0..self.num_episodes()).map(move |k| self.episode(k))
    }

    /// The discounted return `Σ_t γᵗ r_t` of each episode.
    pub fn returns(&self, gamma: f64) -> Vec<f64> {
        self.episodes()
            .map(|e| e.iter().rev().fold(0.0, |g, tr| tr.reward + gamma * g))
            .collect()
    }

    /// `Ok(())` if non-empty, else [`RlError::Empty`] naming `what`.
    pub fn require_nonempty(&self, what: &'static str) -> Result<(), RlError> {
        if self.is_empty() {
            Err(RlError::Empty { what })
        } else {
            Ok(())
        }
    }
}

/// The transitions of one episode of environment `E`.
pub type Episode<E> = Vec<Transition<<E as Env>::Obs, <E as Env>::Action>>;

/// Rolls out one episode from `env.reset(seed)` until it terminates, is truncated, or
/// `max_steps` steps were taken (then the last transition is marked truncated). The policy draws
/// from `rng`.
pub fn rollout<E, P, R>(
    env: &mut E,
    policy: &P,
    seed: Option<u64>,
    max_steps: usize,
    rng: &mut R,
) -> Result<Episode<E>, RlError>
where
    E: Env,
    P: Policy<E::Obs, E::Action> + ?Sized,
    R: rand::Rng + ?Sized,
{
    if max_steps == 0 {
        return Err(RlError::param("max_steps", 0, "must be ≥ 1"));
    }
    let (mut obs, _) = env.reset(seed);
    let mut episode = Vec::new();
    for t in 0..max_steps {
        let action = policy.act(&obs, t, rng);
        let step = env.step(&action)?;
        let truncated = step.truncated || (t + 1 == max_steps && !step.terminated);
        let done = step.terminated || truncated;
        episode.push(Transition {
            obs,
            action,
            reward: step.reward,
            next_obs: step.obs.clone(),
            terminated: step.terminated,
            truncated,
            t,
        });
        if done {
            break;
        }
        obs = step.obs;
    }
    Ok(episode)
}

/// Samples `episodes` episodes of at most `max_steps` steps, in parallel, reproducibly: episode
/// `k` resets a clone of `env` with `episode_seed(seed, k)` and draws the policy's randomness
/// from `ChaCha8Rng::seed_from_u64(episode_seed(seed, k))` on stream 1, so the dataset is the
/// same whatever the number of threads.
pub fn sample_episodes<E, P>(
    env: &E,
    policy: &P,
    episodes: usize,
    max_steps: usize,
    seed: u64,
) -> Result<Dataset<E::Obs, E::Action>, RlError>
where
    E: Env + Clone + Send + Sync,
    E::Obs: Send,
    E::Action: Send,
    P: Policy<E::Obs, E::Action> + Sync + ?Sized,
{
    if episodes == 0 {
        return Err(RlError::param("episodes", 0, "must be ≥ 1"));
    }
    let rolled: Result<Vec<_>, RlError> = (0..episodes)
        .into_par_iter()
        .map(|k| {
            let s = episode_seed(seed, k as u64);
            let mut env = env.clone();
            let mut rng = ChaCha8Rng::seed_from_u64(s);
            rng.set_stream(1);
            rollout(&mut env, policy, Some(s), max_steps, &mut rng)
        })
        .collect();
    Ok(Dataset::from_episodes(rolled?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{MdpEnv, TimeLimit};
    use crate::mdp::{FiniteMdp, Reward};
    use crate::policy::StochasticPolicy;

    fn ring(n: usize) -> FiniteMdp {
        let mut b = FiniteMdp::builder(n, 2);
        for s in 0..n {
            b = b
                .transition(s, 0, (s + 1) % n, 0.8)
                .transition(s, 0, s, 0.2)
                .transition(s, 1, (s + n - 1) % n, 1.0);
        }
        b.reward(Reward::State((0..n).map(|s| s as f64).collect()))
            .init(vec![1.0 / n as f64; n])
            .horizon(10)
            .build()
            .unwrap()
    }

    #[test]
    fn parallel_sampling_is_reproducible() {
        let env = TimeLimit::new(MdpEnv::new(ring(7)), 6).unwrap();
        let pi = StochasticPolicy::uniform(7, 2).unwrap();
        let a = sample_episodes(&env, &pi, 40, 100, 9).unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let b = pool.install(|| sample_episodes(&env, &pi, 40, 100, 9).unwrap());
        assert_eq!(a, b);
        assert_eq!(a.num_episodes(), 40);
        assert_eq!(a.len(), 40 * 6);
        for e in a.episodes() {
            assert!(e.last().unwrap().truncated);
            assert!(
                e[..e.len() - 1]
                    .iter()
                    .all(|t| !t.truncated && !t.terminated)
            );
            for w in e.windows(2) {
                assert_eq!(w[0].next_obs, w[1].obs);
            }
            // Reward r(s) = s.
            assert!(e.iter().all(|t| t.reward == t.obs as f64));
        }
        let c = sample_episodes(&env, &pi, 40, 100, 10).unwrap();
        assert_ne!(a, c);
    }

    #[test]
    fn returns_discount_in_order() {
        let mut d: Dataset<usize, usize> = Dataset::new();
        d.push_episode(
            (0..3)
                .map(|t| Transition {
                    obs: 0,
                    action: 0,
                    reward: 1.0,
                    next_obs: 0,
                    terminated: t == 2,
                    truncated: false,
                    t,
                })
                .collect(),
        );
        assert!((d.returns(0.5)[0] - 1.75).abs() < 1e-15);
        assert!(
            Dataset::<usize, usize>::new()
                .require_nonempty("x")
                .is_err()
        );
    }
}
