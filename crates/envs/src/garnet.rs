//! Garnet random MDPs ("generic average reward non-stationary environment testbed";
//! Archibald, McKinnon & Thomas, "On the generation of Markov decision processes", 1995):
//! `n` states, `m` actions and a branching factor `b`, the usual generator of random tabular
//! MDPs on which exact answers are cheap.
//!
//! The generator is documented on [`garnet`].

use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};
use rl_core::{FiniteMdp, Reward};

use crate::error::EnvError;

/// Whether Garnet rewards depend on the state only or on the state and the action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GarnetReward {
    /// `r(s)`, one draw per state ([`Reward::State`]).
    PerState,
    /// `r(s, a)`, one draw per pair ([`Reward::StateAction`]).
    PerStateAction,
}

/// The distribution Garnet rewards are drawn from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RewardDistribution {
    /// Uniform on `[low, high)` (the constant `low` when `low = high`).
    Uniform {
        /// Lower bound.
        low: f64,
        /// Upper bound, `≥ low`.
        high: f64,
    },
    /// Normal with the given mean and standard deviation.
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation, `≥ 0`.
        std: f64,
    },
}

impl RewardDistribution {
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        match *self {
            RewardDistribution::Uniform { low, high } => low + (high - low) * rng.random::<f64>(),
            RewardDistribution::Normal { mean, std } => {
                let z: f64 = StandardNormal.sample(rng);
                mean + std * z
            }
        }
    }
}

/// The initial state distribution of a Garnet MDP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GarnetInit {
    /// Uniform over the states.
    Uniform,
    /// Always the given state.
    State(usize),
    /// Drawn uniformly on the simplex, like a transition row over all `n` states.
    Random,
}

/// Parameters of the Garnet generator, checked by [`GarnetParams::check`].
///
/// Defaults of [`GarnetParams::new`]: rewards per state–action pair from `U(0, 1)`, `γ = 0.95`,
/// `H = 100`, uniform initial distribution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GarnetParams {
    n_states: usize,
    n_actions: usize,
    branching: usize,
    reward: GarnetReward,
    distribution: RewardDistribution,
    gamma: f64,
    horizon: usize,
    init: GarnetInit,
}

/// Garnet parameters that passed [`GarnetParams::check`]; [`garnet`] draws an MDP from them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidGarnetParams(GarnetParams);

impl GarnetParams {
    /// `n_states` states, `n_actions` actions, `branching` successors per pair; see the type's
    /// docs for the defaults.
    pub fn new(n_states: usize, n_actions: usize, branching: usize) -> Self {
        GarnetParams {
            n_states,
            n_actions,
            branching,
            reward: GarnetReward::PerStateAction,
            distribution: RewardDistribution::Uniform {
                low: 0.0,
                high: 1.0,
            },
            gamma: 0.95,
            horizon: 100,
            init: GarnetInit::Uniform,
        }
    }

    /// Whether rewards are per state or per state–action pair.
    pub fn reward(mut self, reward: GarnetReward) -> Self {
        self.reward = reward;
        self
    }

    /// The reward distribution.
    pub fn distribution(mut self, distribution: RewardDistribution) -> Self {
        self.distribution = distribution;
        self
    }

    /// The discount factor `γ ∈ [0, 1]`.
    pub fn gamma(mut self, gamma: f64) -> Self {
        self.gamma = gamma;
        self
    }

    /// The horizon `H ≥ 1`.
    pub fn horizon(mut self, horizon: usize) -> Self {
        self.horizon = horizon;
        self
    }

    /// The initial state distribution.
    pub fn init(mut self, init: GarnetInit) -> Self {
        self.init = init;
        self
    }

    /// Validates. Errors ([`EnvError::InvalidParameter`]): `n = 0` or `n > u32::MAX`, `m = 0` or
    /// `m > u32::MAX`, `b ∉ [1, n]`, `n · m · b` overflowing, a reward distribution with
    /// non-finite parameters, `low > high` or `std < 0`, `γ ∉ [0, 1]`, `H = 0`, an initial state
    /// `≥ n`.
    pub fn check(self) -> Result<ValidGarnetParams, EnvError> {
        let (n, m, b) = (self.n_states, self.n_actions, self.branching);
        if n == 0 || n > u32::MAX as usize {
            return Err(EnvError::param("n_states", n, "must be in 1..=u32::MAX"));
        }
        if m == 0 || m > u32::MAX as usize {
            return Err(EnvError::param("n_actions", m, "must be in 1..=u32::MAX"));
        }
        if b == 0 || b > n {
            return Err(EnvError::param(
                "branching",
                b,
                format!("must be in 1..={n} (the number of states)"),
            ));
        }
        if n.checked_mul(m).and_then(|x| x.checked_mul(b)).is_none() {
            return Err(EnvError::param(
                "branching",
                b,
                "n_states · n_actions · branching overflows",
            ));
        }
        match self.distribution {
            RewardDistribution::Uniform { low, high } => {
                if !(low.is_finite() && high.is_finite() && low <= high) {
                    return Err(EnvError::param(
                        "distribution",
                        format!("Uniform [{low}, {high})"),
                        "needs finite bounds with low ≤ high",
                    ));
                }
            }
            RewardDistribution::Normal { mean, std } => {
                if !(mean.is_finite() && std.is_finite() && std >= 0.0) {
                    return Err(EnvError::param(
                        "distribution",
                        format!("Normal(mean {mean}, std {std})"),
                        "needs a finite mean and a finite std ≥ 0",
                    ));
                }
            }
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(EnvError::param(
                "gamma",
                self.gamma,
                "a discount factor lies in [0, 1]",
            ));
        }
        if self.horizon == 0 {
            return Err(EnvError::param("horizon", 0, "must be ≥ 1"));
        }
        if let GarnetInit::State(s) = self.init
            && s >= n
        {
            return Err(EnvError::param(
                "init",
                s,
                format!("the initial state must be < {n} (the number of states)"),
            ));
        }
        Ok(ValidGarnetParams(self))
    }
}

impl ValidGarnetParams {
    /// The parameters.
    pub fn params(&self) -> &GarnetParams {
        &self.0
    }
}

/// Draws a Garnet MDP. The same generator state gives the same MDP.
///
/// # The generator
/// For each state–action pair `(s, a)`, in the order `s = 0, …, n − 1`, then `a = 0, …, m − 1`:
///
/// 1. `b` distinct successors are drawn uniformly among the `n` states (a partial
///    Fisher–Yates shuffle: the `i`-th successor is uniform over the states not yet drawn);
/// 2. their probabilities are uniform on the simplex `{p ∈ ℝᵇ : p ≥ 0, Σ p = 1}`: `b − 1` cut
///    points `u_k ~ U(0, 1)` are sorted, `0 = u_(0) ≤ u_(1) ≤ … ≤ u_(b−1) ≤ u_(b) = 1`, and
///    `p_k = u_(k) − u_(k−1)` are the gaps (the flat Dirichlet `Dir(1, …, 1)`). Cut points that
///    leave an empty gap, an event of probability 0 that rounding makes merely tiny, are drawn
///    again, so that every pair has exactly `b` successors.
///
/// Then the rewards are drawn, `r(s)` for `s = 0, …` or `r(s, a)` row-major, i.i.d. from the
/// [`RewardDistribution`]; then, for [`GarnetInit::Random`], the initial distribution (uniform on
/// the simplex like a row). The whole MDP is a function of the generator's state: the same seed
/// gives the same MDP.
pub fn garnet<R: Rng + ?Sized>(
    params: &ValidGarnetParams,
    rng: &mut R,
) -> Result<FiniteMdp, EnvError> {
    let p = &params.0;
    let (n, m, b) = (p.n_states, p.n_actions, p.branching);
    // `perm` is the identity between rows: each row's swaps are undone after it, so drawing `b`
    // distinct successors costs O(b), not O(n).
    let mut perm: Vec<u32> = (0..n as u32).collect();
    let mut swaps = vec![0usize; b];
    let mut probs = vec![0.0; b];
    let mut row: Vec<(usize, f64)> = Vec::with_capacity(b);
    let mut builder = FiniteMdp::builder(n, m).gamma(p.gamma).horizon(p.horizon);
    for s in 0..n {
        for a in 0..m {
            for i in 0..b {
                let j = rng.random_range(i..n);
                perm.swap(i, j);
                swaps[i] = j;
            }
            uniform_simplex(&mut probs, rng);
            row.clear();
            row.extend(
                perm[..b]
                    .iter()
                    .zip(&probs)
                    .map(|(&s2, &q)| (s2 as usize, q)),
            );
            builder = builder.transitions_from(s, a, &row);
            for i in (0..b).rev() {
                perm.swap(i, swaps[i]);
            }
        }
    }
    let count = match p.reward {
        GarnetReward::PerState => n,
        GarnetReward::PerStateAction => n * m,
    };
    let values: Vec<f64> = (0..count).map(|_| p.distribution.sample(rng)).collect();
    let reward = match p.reward {
        GarnetReward::PerState => Reward::State(values),
        GarnetReward::PerStateAction => Reward::StateAction(values),
    };
    let init = match p.init {
        GarnetInit::Uniform => vec![1.0 / n as f64; n],
        GarnetInit::State(s0) => {
            let mut d = vec![0.0; n];
            d[s0] = 1.0;
            d
        }
        GarnetInit::Random => {
            let mut d = vec![0.0; n];
            uniform_simplex(&mut d, rng);
            d
        }
    };
    Ok(builder.reward(reward).init(init).build()?)
}

/// Fills `out` (length `k ≥ 1`) with a draw from the uniform distribution on the simplex: the
/// gaps between `k − 1` sorted `U(0, 1)` cut points and the ends 0 and 1. Redrawn until every gap
/// is positive.
fn uniform_simplex<R: Rng + ?Sized>(out: &mut [f64], rng: &mut R) {
    let k = out.len();
    loop {
        // The cut points are kept in `out[..k − 1]`, then turned into gaps in place from the
        // right: p_{k−1} = 1 − u_(k−1), p_i = u_(i) − u_(i−1), p_0 = u_(0).
        for u in &mut out[..k - 1] {
            *u = rng.random::<f64>();
        }
        out[..k - 1].sort_unstable_by(f64::total_cmp);
        let mut upper = 1.0;
        for i in (0..k).rev() {
            let lower = if i == 0 { 0.0 } else { out[i - 1] };
            out[i] = upper - lower;
            upper = lower;
        }
        if out.iter().all(|&q| q > 0.0) {
            return;
        }
    }
}
