//! Finite Markov decision processes with sparse transitions.

use crate::error::{RlError, check_finite, check_gamma};

/// Default tolerance on `|Σ_{s′} T(s, a, s′) − 1|` and `|Σ_s d₀(s) − 1|`: loose enough for
/// probabilities stored in single precision (as peers such as `imitation` store them), tight
/// enough to catch a missing entry.
pub const DEFAULT_TOLERANCE: f64 = 1e-6;

/// Where rewards live.
#[derive(Debug, Clone, PartialEq)]
pub enum Reward {
    /// `r(s)`, one per state, received for every action taken in `s`.
    State(Vec<f64>),
    /// `r(s, a)`, row-major `S × A` (entry `s · A + a`).
    StateAction(Vec<f64>),
}

/// A finite MDP `(S, A, T, r, γ, H, d₀)`.
///
/// Conventions (used by every dynamic-programming routine of the crate):
/// - the horizon `H` counts decisions: actions are taken at `t = 0, …, H − 1`, states are visited
///   at `t = 0, …, H`, and the state at `t = H` earns nothing (`V_H = 0`);
/// - the reward of taking `a` in `s` is [`FiniteMdp::reward`]`(s, a)`; with [`Reward::State`] it is
///   `r(s)` for every `a`;
/// - the return of an episode is `Σ_{t<H} γᵗ r(s_t, a_t)`; `γ ∈ [0, 1]`, and the
///   infinite-horizon routines require `γ < 1` and ignore `H`;
/// - transitions are stored sparsely: row `(s, a)` lists the successors `s′` with
///   `T(s, a, s′) > 0` in increasing order. Probabilities are kept exactly as given (not
///   renormalised) once each row sums to 1 within the builder's tolerance.
#[derive(Debug, Clone, PartialEq)]
pub struct FiniteMdp {
    n_states: usize,
    n_actions: usize,
    /// `offsets[s·A + a] .. offsets[s·A + a + 1]` indexes `next` / `prob`.
    offsets: Vec<usize>,
    next: Vec<u32>,
    prob: Vec<f64>,
    reward: Reward,
    gamma: f64,
    horizon: usize,
    init: Vec<f64>,
}

impl FiniteMdp {
    /// A builder for an MDP with `n_states` states and `n_actions` actions.
    pub fn builder(n_states: usize, n_actions: usize) -> FiniteMdpBuilder {
        FiniteMdpBuilder {
            n_states,
            n_actions,
            triplets: Vec::new(),
            reward: None,
            gamma: 1.0,
            horizon: 1,
            init: None,
            tolerance: DEFAULT_TOLERANCE,
        }
    }

    /// An MDP from a dense row-major tensor `T[s][a][s′]` (`S · A · S` entries; zeros are not
    /// stored). Validated like [`FiniteMdpBuilder::build`].
    pub fn from_dense(
        n_states: usize,
        n_actions: usize,
        transitions: &[f64],
        reward: Reward,
        gamma: f64,
        horizon: usize,
        init: Vec<f64>,
    ) -> Result<FiniteMdp, RlError> {
        let expected = n_states
            .checked_mul(n_actions)
            .and_then(|x| x.checked_mul(n_states))
            .ok_or_else(|| RlError::param("n_states", n_states, "S · A · S overflows"))?;
        if transitions.len() != expected {
            return Err(RlError::len(
                "entries in the dense transition tensor (S·A·S)",
                expected,
                transitions.len(),
            ));
        }
        let mut b = FiniteMdp::builder(n_states, n_actions)
            .reward(reward)
            .gamma(gamma)
            .horizon(horizon)
            .init(init);
        for (k, &p) in transitions.iter().enumerate() {
            if p != 0.0 {
                let (sa, s2) = (k / n_states, k % n_states);
                b = b.transition(sa / n_actions, sa % n_actions, s2, p);
            }
        }
        b.build()
    }

    /// Number of states `S`.
    pub fn num_states(&self) -> usize {
        self.n_states
    }

    /// Number of actions `A`.
    pub fn num_actions(&self) -> usize {
        self.n_actions
    }

    /// The discount factor γ.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// The horizon `H` (number of decisions).
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The initial state distribution `d₀`.
    pub fn init(&self) -> &[f64] {
        &self.init
    }

    /// The rewards as given.
    pub fn rewards(&self) -> &Reward {
        &self.reward
    }

    /// `r(s, a)`.
    ///
    /// # Panics
    /// If `s ≥ S` or `a ≥ A`, like slice indexing.
    pub fn reward(&self, s: usize, a: usize) -> f64 {
        match &self.reward {
            Reward::State(r) => r[s],
            Reward::StateAction(r) => r[s * self.n_actions + a],
        }
    }

    /// The row-major `S × A` table of `r(s, a)`.
    pub fn reward_table(&self) -> Vec<f64> {
        match &self.reward {
            Reward::State(r) => r
                .iter()
                .flat_map(|&x| std::iter::repeat_n(x, self.n_actions))
                .collect(),
            Reward::StateAction(r) => r.clone(),
        }
    }

    /// The successors of `(s, a)` and their probabilities, in increasing order of `s′`.
    ///
    /// # Panics
    /// If `s ≥ S` or `a ≥ A`, like slice indexing.
    pub fn successors(&self, s: usize, a: usize) -> (&[u32], &[f64]) {
        let row = s * self.n_actions + a;
        let r = self.offsets[row]..self.offsets[row + 1];
        (&self.next[r.clone()], &self.prob[r])
    }

    /// `T(s, a, s′)`, 0 where nothing is stored or out of range.
    pub fn transition_prob(&self, s: usize, a: usize, s_next: usize) -> f64 {
        if s >= self.n_states || a >= self.n_actions || s_next >= self.n_states {
            return 0.0;
        }
        let (next, prob) = self.successors(s, a);
        next.binary_search(&(s_next as u32))
            .map_or(0.0, |k| prob[k])
    }

    /// The CSR arrays of the transition tensor, rows indexed by `s · A + a`:
    /// `(offsets (S·A + 1 entries), successors, probabilities)`.
    pub fn transitions_csr(&self) -> (&[usize], &[u32], &[f64]) {
        (&self.offsets, &self.next, &self.prob)
    }

    /// Number of stored transitions (`T(s, a, s′) > 0`).
    pub fn nnz(&self) -> usize {
        self.next.len()
    }

    /// The dense row-major tensor `T[s][a][s′]` (`S · A · S` entries; for small MDPs and tests).
    pub fn transition_dense(&self) -> Vec<f64> {
        let s_count = self.n_states;
        let mut dense = vec![0.0; self.n_states * self.n_actions * s_count];
        for row in 0..self.n_states * self.n_actions {
            for k in self.offsets[row]..self.offsets[row + 1] {
                dense[row * s_count + self.next[k] as usize] = self.prob[k];
            }
        }
        dense
    }

    /// The same MDP with another discount factor.
    pub fn with_gamma(mut self, gamma: f64) -> Result<FiniteMdp, RlError> {
        check_gamma(gamma)?;
        self.gamma = gamma;
        Ok(self)
    }

    /// The same MDP with another horizon (`H ≥ 1`).
    pub fn with_horizon(mut self, horizon: usize) -> Result<FiniteMdp, RlError> {
        check_horizon(horizon)?;
        self.horizon = horizon;
        Ok(self)
    }

    /// The same MDP with other rewards (validated).
    pub fn with_reward(mut self, reward: Reward) -> Result<FiniteMdp, RlError> {
        check_reward(&reward, self.n_states, self.n_actions)?;
        self.reward = reward;
        Ok(self)
    }

    /// The same MDP with another initial distribution (validated with
    /// [`DEFAULT_TOLERANCE`]).
    pub fn with_init(mut self, init: Vec<f64>) -> Result<FiniteMdp, RlError> {
        check_init(&init, self.n_states, DEFAULT_TOLERANCE)?;
        self.init = init;
        Ok(self)
    }
}

/// Builds and validates a [`FiniteMdp`]; see [`FiniteMdp::builder`].
///
/// Defaults: γ = 1, H = 1, tolerance [`DEFAULT_TOLERANCE`]; rewards and the initial
/// distribution are required. Repeated `(s, a, s′)` entries are summed.
#[derive(Debug, Clone)]
pub struct FiniteMdpBuilder {
    n_states: usize,
    n_actions: usize,
    triplets: Vec<(usize, usize, usize, f64)>,
    reward: Option<Reward>,
    gamma: f64,
    horizon: usize,
    init: Option<Vec<f64>>,
    tolerance: f64,
}

impl FiniteMdpBuilder {
    /// Adds `T(s, a, s′) += p`.
    pub fn transition(mut self, s: usize, a: usize, s_next: usize, p: f64) -> Self {
        self.triplets.push((s, a, s_next, p));
        self
    }

    /// Adds the successors `(s′, p)` of `(s, a)`.
    pub fn transitions_from(mut self, s: usize, a: usize, successors: &[(usize, f64)]) -> Self {
        self.triplets
            .extend(successors.iter().map(|&(s2, p)| (s, a, s2, p)));
        self
    }

    /// Sets the rewards.
    pub fn reward(mut self, reward: Reward) -> Self {
        self.reward = Some(reward);
        self
    }

    /// Sets the discount factor γ ∈ [0, 1].
    pub fn gamma(mut self, gamma: f64) -> Self {
        self.gamma = gamma;
        self
    }

    /// Sets the horizon `H ≥ 1`.
    pub fn horizon(mut self, horizon: usize) -> Self {
        self.horizon = horizon;
        self
    }

    /// Sets the initial state distribution.
    pub fn init(mut self, init: Vec<f64>) -> Self {
        self.init = Some(init);
        self
    }

    /// Sets the tolerance on row sums (finite, ≥ 0).
    pub fn tolerance(mut self, tolerance: f64) -> Self {
        self.tolerance = tolerance;
        self
    }

    /// Validates and builds. Errors name the offending state and action: sizes of 0 or beyond
    /// `u32`, indices out of range, non-finite or negative probabilities, rows `(s, a)` with no
    /// successor or whose sum is not 1, non-finite rewards, γ ∉ [0, 1], `H = 0`, a bad initial
    /// distribution.
    pub fn build(self) -> Result<FiniteMdp, RlError> {
        let FiniteMdpBuilder {
            n_states,
            n_actions,
            mut triplets,
            reward,
            gamma,
            horizon,
            init,
            tolerance,
        } = self;
        if n_states == 0 || n_states > u32::MAX as usize {
            return Err(RlError::param(
                "n_states",
                n_states,
                "must be in 1..=u32::MAX",
            ));
        }
        if n_actions == 0 || n_actions > u32::MAX as usize {
            return Err(RlError::param(
                "n_actions",
                n_actions,
                "must be in 1..=u32::MAX",
            ));
        }
        let rows = n_states
            .checked_mul(n_actions)
            .ok_or_else(|| RlError::param("n_actions", n_actions, "S · A overflows"))?;
        if !(tolerance.is_finite() && tolerance >= 0.0) {
            return Err(RlError::param(
                "tolerance",
                tolerance,
                "must be finite and ≥ 0",
            ));
        }
        check_gamma(gamma)?;
        check_horizon(horizon)?;
        let reward = reward.ok_or(RlError::Empty { what: "the reward" })?;
        check_reward(&reward, n_states, n_actions)?;
        let init = init.ok_or(RlError::Empty {
            what: "the initial state distribution",
        })?;
        check_init(&init, n_states, tolerance)?;

        for &(s, a, s2, p) in &triplets {
            let at = || format!("T(s={s}, a={a}, s'={s2})");
            if s >= n_states {
                return Err(RlError::IndexOutOfRange {
                    what: "state",
                    index: s,
                    bound: n_states,
                });
            }
            if a >= n_actions {
                return Err(RlError::IndexOutOfRange {
                    what: "action",
                    index: a,
                    bound: n_actions,
                });
            }
            if s2 >= n_states {
                return Err(RlError::IndexOutOfRange {
                    what: "successor state",
                    index: s2,
                    bound: n_states,
                });
            }
            check_finite("transition probability", p, at)?;
            if p < 0.0 {
                return Err(RlError::NegativeProbability {
                    what: "the transition tensor",
                    at: at(),
                    value: p,
                });
            }
        }
        triplets.sort_by_key(|&(s, a, s2, _)| (s * n_actions + a, s2));
        let mut offsets = Vec::with_capacity(rows + 1);
        let mut next: Vec<u32> = Vec::with_capacity(triplets.len());
        let mut prob: Vec<f64> = Vec::with_capacity(triplets.len());
        offsets.push(0);
        let mut k = 0;
        for row in 0..rows {
            while k < triplets.len() && triplets[k].0 * n_actions + triplets[k].1 == row {
                let (_, _, s2, p) = triplets[k];
                if p > 0.0 {
                    if next.len() > *offsets.last().unwrap_or(&0)
                        && next.last() == Some(&(s2 as u32))
                    {
                        *prob.last_mut().unwrap_or(&mut 0.0) += p;
                    } else {
                        next.push(s2 as u32);
                        prob.push(p);
                    }
                }
                k += 1;
            }
            let start = offsets[row];
            let (s, a) = (row / n_actions, row % n_actions);
            if next.len() == start {
                return Err(RlError::NotStochastic {
                    what: "transition row",
                    at: format!("state {s}, action {a}"),
                    sum: 0.0,
                    tolerance,
                });
            }
            let sum: f64 = prob[start..].iter().sum();
            if (sum - 1.0).abs() > tolerance {
                return Err(RlError::NotStochastic {
                    what: "transition row",
                    at: format!("state {s}, action {a}"),
                    sum,
                    tolerance,
                });
            }
            offsets.push(next.len());
        }
        Ok(FiniteMdp {
            n_states,
            n_actions,
            offsets,
            next,
            prob,
            reward,
            gamma,
            horizon,
            init,
        })
    }
}

fn check_horizon(horizon: usize) -> Result<(), RlError> {
    if horizon == 0 {
        Err(RlError::param("horizon", horizon, "must be ≥ 1"))
    } else {
        Ok(())
    }
}

fn check_reward(reward: &Reward, n_states: usize, n_actions: usize) -> Result<(), RlError> {
    let (values, per_state) = match reward {
        Reward::State(r) => {
            if r.len() != n_states {
                return Err(RlError::len("state rewards", n_states, r.len()));
            }
            (r, true)
        }
        Reward::StateAction(r) => {
            if r.len() != n_states * n_actions {
                return Err(RlError::len(
                    "state–action rewards (S·A)",
                    n_states * n_actions,
                    r.len(),
                ));
            }
            (r, false)
        }
    };
    for (k, &x) in values.iter().enumerate() {
        check_finite("reward", x, || {
            if per_state {
                format!("state {k}")
            } else {
                format!("state {}, action {}", k / n_actions, k % n_actions)
            }
        })?;
    }
    Ok(())
}

/// Validates a distribution over `n` outcomes: length, finite, ≥ 0, sums to 1 within `tolerance`.
pub(crate) fn check_distribution(
    what: &'static str,
    p: &[f64],
    n: usize,
    tolerance: f64,
    at: impl Fn() -> String,
) -> Result<(), RlError> {
    if p.len() != n {
        return Err(RlError::len(what, n, p.len()));
    }
    for (k, &x) in p.iter().enumerate() {
        check_finite(what, x, || format!("{}, entry {k}", at()))?;
        if x < 0.0 {
            return Err(RlError::NegativeProbability {
                what,
                at: format!("{}, entry {k}", at()),
                value: x,
            });
        }
    }
    let sum: f64 = p.iter().sum();
    if (sum - 1.0).abs() > tolerance {
        return Err(RlError::NotStochastic {
            what,
            at: at(),
            sum,
            tolerance,
        });
    }
    Ok(())
}

fn check_init(init: &[f64], n_states: usize, tolerance: f64) -> Result<(), RlError> {
    check_distribution(
        "initial state distribution",
        init,
        n_states,
        tolerance,
        || "d₀".to_string(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_state() -> FiniteMdpBuilder {
        FiniteMdp::builder(2, 2)
            .transition(0, 0, 0, 1.0)
            .transition(0, 1, 1, 1.0)
            .transition(1, 0, 0, 0.5)
            .transition(1, 0, 1, 0.5)
            .transition(1, 1, 1, 1.0)
            .reward(Reward::State(vec![0.0, 1.0]))
            .init(vec![1.0, 0.0])
            .horizon(3)
    }

    #[test]
    fn builds_and_reads_back() {
        let mdp = two_state().gamma(0.9).build().unwrap();
        assert_eq!(mdp.nnz(), 5);
        assert_eq!(mdp.successors(1, 0), (&[0u32, 1][..], &[0.5, 0.5][..]));
        assert_eq!(mdp.transition_prob(0, 1, 1), 1.0);
        assert_eq!(mdp.transition_prob(0, 1, 0), 0.0);
        assert_eq!(mdp.reward(1, 0), 1.0);
        assert_eq!(mdp.reward_table(), vec![0.0, 0.0, 1.0, 1.0]);
        let dense = mdp.transition_dense();
        let again =
            FiniteMdp::from_dense(2, 2, &dense, mdp.rewards().clone(), 0.9, 3, vec![1.0, 0.0])
                .unwrap();
        assert_eq!(again, mdp);
    }

    #[test]
    fn duplicates_are_summed() {
        let mdp = FiniteMdp::builder(1, 1)
            .transition(0, 0, 0, 0.25)
            .transition(0, 0, 0, 0.75)
            .reward(Reward::State(vec![0.0]))
            .init(vec![1.0])
            .build()
            .unwrap();
        assert_eq!(mdp.successors(0, 0), (&[0u32][..], &[1.0][..]));
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        let missing = FiniteMdp::builder(2, 2)
            .transition(0, 0, 0, 1.0)
            .reward(Reward::State(vec![0.0, 1.0]))
            .init(vec![1.0, 0.0])
            .build();
        assert!(
            matches!(missing, Err(RlError::NotStochastic { ref at, .. }) if at == "state 0, action 1")
        );
        let short = two_state().transition(1, 1, 0, 0.1).build();
        assert!(
            matches!(short, Err(RlError::NotStochastic { ref at, sum, .. }) if at == "state 1, action 1" && (sum - 1.1).abs() < 1e-12)
        );
        let nan = two_state()
            .reward(Reward::StateAction(vec![0.0, f64::NAN, 0.0, 0.0]))
            .build();
        assert!(matches!(nan, Err(RlError::NonFinite { ref at, .. }) if at == "state 0, action 1"));
        assert!(matches!(
            two_state().gamma(1.5).build(),
            Err(RlError::InvalidParameter { name: "gamma", .. })
        ));
        assert!(matches!(
            two_state().transition(0, 2, 0, 1.0).build(),
            Err(RlError::IndexOutOfRange { what: "action", .. })
        ));
        assert!(matches!(
            two_state().transition(0, 0, 1, -0.5).build(),
            Err(RlError::NegativeProbability { .. })
        ));
        assert!(matches!(
            two_state().init(vec![0.5, 0.4]).build(),
            Err(RlError::NotStochastic { .. })
        ));
        assert!(matches!(
            two_state().horizon(0).build(),
            Err(RlError::InvalidParameter {
                name: "horizon",
                ..
            })
        ));
        assert!(matches!(
            FiniteMdp::from_dense(
                2,
                2,
                &[0.0; 7],
                Reward::State(vec![0.0; 2]),
                1.0,
                1,
                vec![1.0, 0.0]
            ),
            Err(RlError::LengthMismatch { .. })
        ));
    }
}
