//! The environment interface (shaped like gymnasium's), spaces, the time-limit wrapper, and a
//! finite MDP as an environment.

use rand::rngs::ChaCha8Rng;
use rand::{Rng, RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};

use crate::error::RlError;
use crate::mdp::FiniteMdp;
use crate::policy::sample_index;

/// A set of values that can be sampled uniformly (or by gymnasium's rule for unbounded boxes)
/// and tested for membership.
pub trait Space {
    /// The element type.
    type Value;
    /// A random element.
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> Self::Value;
    /// Whether `value` belongs to the space.
    fn contains(&self, value: &Self::Value) -> bool;
}

/// The finite set `{0, …, n − 1}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Discrete {
    n: usize,
}

impl Discrete {
    /// `{0, …, n − 1}` with `n ≥ 1`.
    pub fn new(n: usize) -> Result<Self, RlError> {
        if n == 0 {
            return Err(RlError::param("n", n, "a discrete space needs n ≥ 1"));
        }
        Ok(Discrete { n })
    }

    /// The number of elements.
    pub fn n(&self) -> usize {
        self.n
    }
}

impl Space for Discrete {
    type Value = usize;
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> usize {
        rng.random_range(0..self.n)
    }
    fn contains(&self, value: &usize) -> bool {
        *value < self.n
    }
}

/// The box `[low_1, high_1] × … × [low_d, high_d]`; bounds may be infinite.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxSpace {
    low: Vec<f64>,
    high: Vec<f64>,
}

impl BoxSpace {
    /// From per-coordinate bounds with `low_i ≤ high_i`, none NaN.
    pub fn new(low: Vec<f64>, high: Vec<f64>) -> Result<Self, RlError> {
        if low.len() != high.len() {
            return Err(RlError::len(
                "upper bounds (one per lower bound)",
                low.len(),
                high.len(),
            ));
        }
        if low.is_empty() {
            return Err(RlError::Empty {
                what: "a box space",
            });
        }
        for (i, (&l, &h)) in low.iter().zip(&high).enumerate() {
            if l.is_nan() || h.is_nan() || l > h {
                return Err(RlError::InvalidParameter {
                    name: "low",
                    value: format!("[{l}, {h}] in coordinate {i}"),
                    reason: "box bounds need low ≤ high and no NaN",
                });
            }
        }
        Ok(BoxSpace { low, high })
    }

    /// The dimension.
    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// Lower bounds.
    pub fn low(&self) -> &[f64] {
        &self.low
    }

    /// Upper bounds.
    pub fn high(&self) -> &[f64] {
        &self.high
    }
}

impl Space for BoxSpace {
    type Value = Vec<f64>;
    /// Uniform on bounded coordinates; like gymnasium, `N(0, 1)` on unbounded ones and a shifted
    /// exponential on half-bounded ones.
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> Vec<f64> {
        self.low
            .iter()
            .zip(&self.high)
            .map(|(&l, &h)| match (l.is_finite(), h.is_finite()) {
                (true, true) => {
                    if l == h {
                        l
                    } else {
                        l + (h - l) * rng.random::<f64>()
                    }
                }
                (false, false) => StandardNormal.sample(rng),
                (true, false) => l - (1.0 - rng.random::<f64>()).ln(),
                (false, true) => h + (1.0 - rng.random::<f64>()).ln(),
            })
            .collect()
    }
    fn contains(&self, value: &Vec<f64>) -> bool {
        value.len() == self.low.len()
            && value
                .iter()
                .zip(self.low.iter().zip(&self.high))
                .all(|(&x, (&l, &h))| x >= l && x <= h)
    }
}

/// The outcome of one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Step<O, I = ()> {
    /// The next observation.
    pub obs: O,
    /// The reward of the transition.
    pub reward: f64,
    /// The episode ended in a terminal state: the value after it is 0 (no bootstrap).
    pub terminated: bool,
    /// The episode was cut short (time limit): the next state still has a value (bootstrap).
    pub truncated: bool,
    /// Diagnostic information.
    pub info: I,
}

/// An environment, shaped like gymnasium's `Env`.
///
/// # Seeding
/// Every environment owns one random stream. `reset(Some(seed))` restarts it from `seed`
/// (`ChaCha8Rng::seed_from_u64(seed)` in this crate's environments); `reset(None)` continues
/// it, so a sequence of episodes started by one seeded reset and then unseeded resets is
/// reproducible. An environment never reset with a seed starts from seed 0: nothing draws OS
/// entropy. To run episodes in parallel reproducibly, give episode `k` its own stream with
/// `reset(Some(episode_seed(seed, k)))` ([`episode_seed`]); that is what
/// [`crate::sample_episodes`] does.
pub trait Env {
    /// Observations.
    type Obs: Clone;
    /// Actions.
    type Action: Clone;
    /// Diagnostic information returned by `reset` and `step`.
    type Info;
    /// The observation space.
    type ObsSpace: Space<Value = Self::Obs>;
    /// The action space.
    type ActionSpace: Space<Value = Self::Action>;

    /// The observation space.
    fn observation_space(&self) -> &Self::ObsSpace;
    /// The action space.
    fn action_space(&self) -> &Self::ActionSpace;
    /// Starts an episode; `Some(seed)` restarts the environment's random stream.
    fn reset(&mut self, seed: Option<u64>) -> (Self::Obs, Self::Info);
    /// Applies `action`. Errors: an action outside the action space, or a step after the
    /// episode ended (or before the first reset).
    fn step(&mut self, action: &Self::Action) -> Result<Step<Self::Obs, Self::Info>, RlError>;
}

/// The seed of episode `k` of a run seeded with `seed`: a SplitMix64 mix, so nearby seeds and
/// episodes give unrelated streams.
pub fn episode_seed(seed: u64, episode: u64) -> u64 {
    let mut z = seed
        ^ episode
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Truncates episodes after `max_steps` steps (`truncated = true`, unless the last step also
/// terminated), like gymnasium's `TimeLimit`.
#[derive(Debug, Clone)]
pub struct TimeLimit<E> {
    env: E,
    max_steps: usize,
    elapsed: usize,
}

impl<E: Env> TimeLimit<E> {
    /// Wraps `env` with a limit of `max_steps ≥ 1` steps per episode.
    pub fn new(env: E, max_steps: usize) -> Result<Self, RlError> {
        if max_steps == 0 {
            return Err(RlError::param("max_steps", 0, "must be ≥ 1"));
        }
        Ok(TimeLimit {
            env,
            max_steps,
            elapsed: 0,
        })
    }

    /// The wrapped environment.
    pub fn inner(&self) -> &E {
        &self.env
    }

    /// The wrapped environment, mutably.
    pub fn inner_mut(&mut self) -> &mut E {
        &mut self.env
    }

    /// The step limit.
    pub fn max_steps(&self) -> usize {
        self.max_steps
    }

    /// Steps taken in the current episode.
    pub fn elapsed(&self) -> usize {
        self.elapsed
    }
}

impl<E: Env> Env for TimeLimit<E> {
    type Obs = E::Obs;
    type Action = E::Action;
    type Info = E::Info;
    type ObsSpace = E::ObsSpace;
    type ActionSpace = E::ActionSpace;

    fn observation_space(&self) -> &E::ObsSpace {
        self.env.observation_space()
    }
    fn action_space(&self) -> &E::ActionSpace {
        self.env.action_space()
    }
    fn reset(&mut self, seed: Option<u64>) -> (E::Obs, E::Info) {
        self.elapsed = 0;
        self.env.reset(seed)
    }
    fn step(&mut self, action: &E::Action) -> Result<Step<E::Obs, E::Info>, RlError> {
        if self.elapsed >= self.max_steps {
            return Err(RlError::NeedsReset("after the time limit"));
        }
        let mut step = self.env.step(action)?;
        self.elapsed += 1;
        if self.elapsed >= self.max_steps && !step.terminated {
            step.truncated = true;
        }
        Ok(step)
    }
}

/// An exact copy of a ChaCha8 generator, positioned at the same word of the same stream (the
/// generator itself does not implement `Clone`); environments use it to implement `Clone`.
pub fn clone_rng(rng: &ChaCha8Rng) -> ChaCha8Rng {
    let mut copy = ChaCha8Rng::from_seed(rng.get_seed());
    copy.set_stream(rng.get_stream());
    copy.set_word_pos(rng.get_word_pos());
    copy
}

/// A [`FiniteMdp`] as an environment: observations and actions are indices, `reset` draws
/// `s₀ ~ d₀`, `step(a)` pays `r(s, a)` and draws `s′ ~ T(s, a, ·)`. Entering a state marked
/// terminal ends the episode with `terminated = true`; the MDP's horizon is not enforced here
/// (wrap in [`TimeLimit`] for that).
#[derive(Debug)]
pub struct MdpEnv<M = FiniteMdp> {
    mdp: M,
    terminal: Vec<bool>,
    obs_space: Discrete,
    action_space: Discrete,
    rng: ChaCha8Rng,
    state: Option<usize>,
}

impl<M: AsRef<FiniteMdp>> MdpEnv<M> {
    /// The environment of `mdp` (any owner of one: the MDP, a reference, an `Arc`), with no
    /// terminal state.
    pub fn new(mdp: M) -> Self {
        let m = mdp.as_ref();
        let (s, a) = (m.num_states(), m.num_actions());
        MdpEnv {
            terminal: vec![false; s],
            // A FiniteMdp has at least one state and one action.
            obs_space: Discrete { n: s },
            action_space: Discrete { n: a },
            mdp,
            rng: ChaCha8Rng::seed_from_u64(0),
            state: None,
        }
    }

    /// Marks states as terminal (`terminal.len()` = number of states).
    pub fn with_terminal(mut self, terminal: Vec<bool>) -> Result<Self, RlError> {
        if terminal.len() != self.mdp.as_ref().num_states() {
            return Err(RlError::len(
                "terminal flags (one per state)",
                self.mdp.as_ref().num_states(),
                terminal.len(),
            ));
        }
        self.terminal = terminal;
        Ok(self)
    }

    /// The MDP.
    pub fn mdp(&self) -> &FiniteMdp {
        self.mdp.as_ref()
    }

    /// The current state, if an episode is running.
    pub fn state(&self) -> Option<usize> {
        self.state
    }
}

impl<M: Clone> Clone for MdpEnv<M> {
    fn clone(&self) -> Self {
        MdpEnv {
            mdp: self.mdp.clone(),
            terminal: self.terminal.clone(),
            obs_space: self.obs_space,
            action_space: self.action_space,
            rng: clone_rng(&self.rng),
            state: self.state,
        }
    }
}

impl AsRef<FiniteMdp> for FiniteMdp {
    fn as_ref(&self) -> &FiniteMdp {
        self
    }
}

impl<M: AsRef<FiniteMdp>> Env for MdpEnv<M> {
    type Obs = usize;
    type Action = usize;
    type Info = ();
    type ObsSpace = Discrete;
    type ActionSpace = Discrete;

    fn observation_space(&self) -> &Discrete {
        &self.obs_space
    }
    fn action_space(&self) -> &Discrete {
        &self.action_space
    }
    fn reset(&mut self, seed: Option<u64>) -> (usize, ()) {
        if let Some(seed) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(seed);
        }
        let s = sample_index(self.mdp.as_ref().init(), &mut self.rng);
        self.state = Some(s);
        (s, ())
    }
    fn step(&mut self, action: &usize) -> Result<Step<usize, ()>, RlError> {
        let s = self.state.ok_or(RlError::NeedsReset(
            "before reset or after a terminal state",
        ))?;
        let mdp = self.mdp.as_ref();
        if *action >= mdp.num_actions() {
            return Err(RlError::InvalidAction {
                reason: format!("action {action} ≥ {} actions", mdp.num_actions()),
            });
        }
        let reward = mdp.reward(s, *action);
        let (next, prob) = mdp.successors(s, *action);
        let s2 = next[sample_index(prob, &mut self.rng)] as usize;
        let terminated = self.terminal[s2];
        self.state = if terminated { None } else { Some(s2) };
        Ok(Step {
            obs: s2,
            reward,
            terminated,
            truncated: false,
            info: (),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mdp::Reward;

    fn chain() -> FiniteMdp {
        // 0 → 1 → 2 (terminal) whatever the action.
        FiniteMdp::builder(3, 2)
            .transition(0, 0, 1, 1.0)
            .transition(0, 1, 1, 1.0)
            .transition(1, 0, 2, 1.0)
            .transition(1, 1, 2, 1.0)
            .transition(2, 0, 2, 1.0)
            .transition(2, 1, 2, 1.0)
            .reward(Reward::State(vec![1.0, 2.0, 0.0]))
            .init(vec![1.0, 0.0, 0.0])
            .horizon(5)
            .build()
            .unwrap()
    }

    #[test]
    fn terminated_and_truncated() {
        let mut env = MdpEnv::new(chain())
            .with_terminal(vec![false, false, true])
            .unwrap();
        assert!(matches!(env.step(&0), Err(RlError::NeedsReset(_))));
        assert_eq!(env.reset(Some(1)).0, 0);
        assert!(matches!(env.step(&2), Err(RlError::InvalidAction { .. })));
        let s = env.step(&0).unwrap();
        assert_eq!((s.obs, s.reward, s.terminated), (1, 1.0, false));
        let s = env.step(&1).unwrap();
        assert_eq!((s.obs, s.reward, s.terminated), (2, 2.0, true));
        assert!(env.step(&0).is_err());

        let mut limited = TimeLimit::new(MdpEnv::new(chain()), 1).unwrap();
        limited.reset(None);
        let s = limited.step(&0).unwrap();
        assert!(s.truncated && !s.terminated);
        assert!(limited.step(&0).is_err());
    }

    #[test]
    fn spaces_sample_inside() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let b = BoxSpace::new(
            vec![-1.0, 0.0, f64::NEG_INFINITY],
            vec![1.0, f64::INFINITY, 2.0],
        )
        .unwrap();
        for _ in 0..100 {
            assert!(b.contains(&b.sample(&mut rng)));
        }
        assert!(!b.contains(&vec![0.0, 0.0]));
        assert!(BoxSpace::new(vec![1.0], vec![0.0]).is_err());
        let d = Discrete::new(3).unwrap();
        assert!(d.contains(&d.sample(&mut rng)) && !d.contains(&3));
        assert!(Discrete::new(0).is_err());
    }

    #[test]
    fn clones_continue_the_same_stream() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        rng.set_stream(3);
        let _: u64 = rng.random();
        let mut copy = clone_rng(&rng);
        let a: Vec<u32> = (0..5).map(|_| rng.random()).collect();
        let b: Vec<u32> = (0..5).map(|_| copy.random()).collect();
        assert_eq!(a, b);
    }

    #[test]
    fn episode_seeds_differ() {
        let seeds: std::collections::HashSet<u64> =
            (0..1000).map(|k| episode_seed(42, k)).collect();
        assert_eq!(seeds.len(), 1000);
        assert_ne!(episode_seed(1, 0), episode_seed(0, 1));
    }
}
