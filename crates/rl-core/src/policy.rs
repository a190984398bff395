//! Policies: tabular (deterministic, stochastic, non-stationary `π_{0:H}`) and parametric.

use rand::{Rng, RngExt};
use rand_distr::{Distribution, Normal};

use crate::error::{RlError, check_finite};
use crate::features::Features;
use crate::mdp::{DEFAULT_TOLERANCE, FiniteMdp, check_distribution};

/// A policy that acts in an environment: draws an action for an observation at step `t` of an
/// episode. Stochastic policies draw from `rng`; deterministic ones ignore it.
pub trait Policy<O: ?Sized, A> {
    /// The action for observation `obs` at step `t`.
    fn act<R: Rng + ?Sized>(&self, obs: &O, t: usize, rng: &mut R) -> A;
}

/// A policy over the states and actions of a finite MDP, possibly non-stationary:
/// `π_t(a | s)` for `t = 0, …, H − 1`.
pub trait TabularPolicy: Sync {
    /// Number of states it is defined on.
    fn num_states(&self) -> usize;
    /// Number of actions.
    fn num_actions(&self) -> usize;
    /// `Some(H)` for a non-stationary policy with `H` steps; `None` for a stationary one (the
    /// same rule at every step).
    fn steps(&self) -> Option<usize>;
    /// Writes `π_t(· | s)` into `out` (length [`TabularPolicy::num_actions`]).
    ///
    /// # Panics
    /// If `s`, `t` (for a non-stationary policy) or `out.len()` are out of range; callers check
    /// shapes once with [`check_policy`].
    fn probs_into(&self, t: usize, s: usize, out: &mut [f64]);
}

/// Checks that `policy` fits `mdp`: same numbers of states and actions, and a non-stationary
/// policy has exactly `H` steps.
pub fn check_policy<P: TabularPolicy + ?Sized>(mdp: &FiniteMdp, policy: &P) -> Result<(), RlError> {
    if policy.num_states() != mdp.num_states() {
        return Err(RlError::len(
            "policy states (the MDP's states)",
            mdp.num_states(),
            policy.num_states(),
        ));
    }
    if policy.num_actions() != mdp.num_actions() {
        return Err(RlError::len(
            "policy actions (the MDP's actions)",
            mdp.num_actions(),
            policy.num_actions(),
        ));
    }
    if let Some(h) = policy.steps()
        && h != mdp.horizon()
    {
        return Err(RlError::HorizonMismatch {
            expected: mdp.horizon(),
            got: h,
        });
    }
    Ok(())
}

/// Draws an index from the probabilities `p` (which sum to 1 up to rounding; the last index
/// with positive probability absorbs the rounding).
pub(crate) fn sample_index<R: Rng + ?Sized>(p: &[f64], rng: &mut R) -> usize {
    let u: f64 = rng.random();
    let mut acc = 0.0;
    let mut last = 0;
    for (k, &x) in p.iter().enumerate() {
        if x > 0.0 {
            acc += x;
            last = k;
            if u < acc {
                return k;
            }
        }
    }
    last
}

/// A stationary deterministic policy `π(s) = actions[s]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeterministicPolicy {
    n_actions: usize,
    actions: Vec<u32>,
}

impl DeterministicPolicy {
    /// The policy taking `actions[s]` in state `s`; every action must be `< n_actions`.
    pub fn new(n_actions: usize, actions: Vec<u32>) -> Result<Self, RlError> {
        if actions.is_empty() {
            return Err(RlError::Empty {
                what: "a deterministic policy's action table",
            });
        }
        if let Some((s, &a)) = actions
            .iter()
            .enumerate()
            .find(|&(_, &a)| a as usize >= n_actions)
        {
            return Err(RlError::InvalidParameter {
                name: "actions",
                value: format!("{a} in state {s}"),
                reason: "every action must be < n_actions",
            });
        }
        Ok(DeterministicPolicy { n_actions, actions })
    }

    /// The action of each state.
    pub fn actions(&self) -> &[u32] {
        &self.actions
    }

    /// `π(s)`.
    ///
    /// # Panics
    /// If `s` is out of range, like slice indexing.
    pub fn action(&self, s: usize) -> usize {
        self.actions[s] as usize
    }
}

impl TabularPolicy for DeterministicPolicy {
    fn num_states(&self) -> usize {
        self.actions.len()
    }
    fn num_actions(&self) -> usize {
        self.n_actions
    }
    fn steps(&self) -> Option<usize> {
        None
    }
    fn probs_into(&self, _t: usize, s: usize, out: &mut [f64]) {
        out.fill(0.0);
        out[self.actions[s] as usize] = 1.0;
    }
}

/// A stationary stochastic policy `π(a | s)`, row-major `S × A`.
#[derive(Debug, Clone, PartialEq)]
pub struct StochasticPolicy {
    n_states: usize,
    n_actions: usize,
    probs: Vec<f64>,
}

impl StochasticPolicy {
    /// From row-major probabilities (`S · A` entries, each row a distribution within
    /// [`DEFAULT_TOLERANCE`]).
    pub fn new(n_states: usize, n_actions: usize, probs: Vec<f64>) -> Result<Self, RlError> {
        if n_states == 0 || n_actions == 0 {
            return Err(RlError::Empty {
                what: "a stochastic policy's table",
            });
        }
        if probs.len() != n_states * n_actions {
            return Err(RlError::len(
                "policy probabilities (S·A)",
                n_states * n_actions,
                probs.len(),
            ));
        }
        for s in 0..n_states {
            check_distribution(
                "policy row",
                &probs[s * n_actions..(s + 1) * n_actions],
                n_actions,
                DEFAULT_TOLERANCE,
                || format!("state {s}"),
            )?;
        }
        Ok(StochasticPolicy {
            n_states,
            n_actions,
            probs,
        })
    }

    /// The uniform policy.
    pub fn uniform(n_states: usize, n_actions: usize) -> Result<Self, RlError> {
        let p = 1.0 / n_actions.max(1) as f64;
        StochasticPolicy::new(n_states, n_actions, vec![p; n_states * n_actions])
    }

    /// The Boltzmann policy `π(a | s) ∝ exp(q(s, a) / τ)` of a row-major `S × A` table, computed
    /// stably (the row maximum is subtracted first). `τ > 0`.
    pub fn softmax(
        n_states: usize,
        n_actions: usize,
        q: &[f64],
        temperature: f64,
    ) -> Result<Self, RlError> {
        if !(temperature.is_finite() && temperature > 0.0) {
            return Err(RlError::param(
                "temperature",
                temperature,
                "must be finite and > 0",
            ));
        }
        if q.len() != n_states * n_actions {
            return Err(RlError::len("values (S·A)", n_states * n_actions, q.len()));
        }
        let mut probs = vec![0.0; q.len()];
        for s in 0..n_states {
            let row = &q[s * n_actions..(s + 1) * n_actions];
            for (a, &x) in row.iter().enumerate() {
                check_finite("value", x, || format!("state {s}, action {a}"))?;
            }
            let m = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let out = &mut probs[s * n_actions..(s + 1) * n_actions];
            let mut z = 0.0;
            for (o, &x) in out.iter_mut().zip(row) {
                *o = ((x - m) / temperature).exp();
                z += *o;
            }
            out.iter_mut().for_each(|o| *o /= z);
        }
        StochasticPolicy::new(n_states, n_actions, probs)
    }

    /// `π(a | s)`.
    pub fn prob(&self, s: usize, a: usize) -> f64 {
        self.probs[s * self.n_actions + a]
    }

    /// `π(· | s)`.
    pub fn row(&self, s: usize) -> &[f64] {
        &self.probs[s * self.n_actions..(s + 1) * self.n_actions]
    }

    /// The row-major `S × A` table.
    pub fn table(&self) -> &[f64] {
        &self.probs
    }
}

impl TabularPolicy for StochasticPolicy {
    fn num_states(&self) -> usize {
        self.n_states
    }
    fn num_actions(&self) -> usize {
        self.n_actions
    }
    fn steps(&self) -> Option<usize> {
        None
    }
    fn probs_into(&self, _t: usize, s: usize, out: &mut [f64]) {
        out.copy_from_slice(self.row(s));
    }
}

/// A non-stationary policy `π_{0:H} = (π_0, …, π_{H−1})`: one stationary rule per step.
#[derive(Debug, Clone, PartialEq)]
pub struct NonStationaryPolicy<P> {
    steps: Vec<P>,
}

impl<P: TabularPolicy> NonStationaryPolicy<P> {
    /// From the rules of steps `0, …, H − 1`; they must be stationary and share their shapes.
    pub fn new(steps: Vec<P>) -> Result<Self, RlError> {
        let first = steps.first().ok_or(RlError::Empty {
            what: "a non-stationary policy's steps",
        })?;
        let (s, a) = (first.num_states(), first.num_actions());
        for p in &steps {
            if p.steps().is_some() {
                return Err(RlError::param(
                    "steps",
                    "non-stationary step",
                    "each step of π_{0:H} must be a stationary rule",
                ));
            }
            if p.num_states() != s {
                return Err(RlError::len("states in every step", s, p.num_states()));
            }
            if p.num_actions() != a {
                return Err(RlError::len("actions in every step", a, p.num_actions()));
            }
        }
        Ok(NonStationaryPolicy { steps })
    }

    /// The rule `π_t`.
    ///
    /// # Panics
    /// If `t ≥ H`, like slice indexing.
    pub fn step(&self, t: usize) -> &P {
        &self.steps[t]
    }

    /// All the rules, `π_0` first.
    pub fn rules(&self) -> &[P] {
        &self.steps
    }

    /// The number of steps `H`.
    pub fn horizon(&self) -> usize {
        self.steps.len()
    }

    /// The rules, consumed.
    pub fn into_rules(self) -> Vec<P> {
        self.steps
    }
}

impl<P: TabularPolicy> TabularPolicy for NonStationaryPolicy<P> {
    fn num_states(&self) -> usize {
        self.steps[0].num_states()
    }
    fn num_actions(&self) -> usize {
        self.steps[0].num_actions()
    }
    fn steps(&self) -> Option<usize> {
        Some(self.steps.len())
    }
    fn probs_into(&self, t: usize, s: usize, out: &mut [f64]) {
        self.steps[t].probs_into(0, s, out);
    }
}

impl TabularPolicy for Box<dyn TabularPolicy + Send> {
    fn num_states(&self) -> usize {
        (**self).num_states()
    }
    fn num_actions(&self) -> usize {
        (**self).num_actions()
    }
    fn steps(&self) -> Option<usize> {
        (**self).steps()
    }
    fn probs_into(&self, t: usize, s: usize, out: &mut [f64]) {
        (**self).probs_into(t, s, out)
    }
}

/// Tabular policies act in tabular environments (observations and actions are indices). A
/// non-stationary policy acting past its last step keeps its last rule.
impl<P: TabularPolicy> Policy<usize, usize> for P {
    fn act<R: Rng + ?Sized>(&self, obs: &usize, t: usize, rng: &mut R) -> usize {
        let t = self.steps().map_or(0, |h| t.min(h - 1));
        let mut p = [0.0; 16];
        if self.num_actions() <= p.len() {
            let p = &mut p[..self.num_actions()];
            self.probs_into(t, *obs, p);
            sample_index(p, rng)
        } else {
            let mut p = vec![0.0; self.num_actions()];
            self.probs_into(t, *obs, &mut p);
            sample_index(&p, rng)
        }
    }
}

/// A policy with continuous parameters `Θ` (the object of the paper's §3.4 search).
pub trait ParametricPolicy {
    /// Number of parameters.
    fn num_params(&self) -> usize;
    /// The parameters `Θ`.
    fn params(&self) -> &[f64];
    /// Replaces `Θ` (length and finiteness checked).
    fn set_params(&mut self, params: &[f64]) -> Result<(), RlError>;
}

fn check_params(params: &[f64], expected: usize) -> Result<(), RlError> {
    if params.len() != expected {
        return Err(RlError::len("policy parameters", expected, params.len()));
    }
    for (k, &x) in params.iter().enumerate() {
        check_finite("policy parameter", x, || format!("index {k}"))?;
    }
    Ok(())
}

/// The linear policy `u(s) = clip(Σ_i θ_i q_i(s), low, high)` (+ optional Gaussian exploration
/// noise of standard deviation σ before clipping): the form `u = Σ p_i q_i(s)` of the paper's
/// continuous policies (§3.4, §5), one scalar action.
#[derive(Debug, Clone)]
pub struct LinearPolicy<F> {
    features: F,
    theta: Vec<f64>,
    low: f64,
    high: f64,
    noise_std: f64,
}

impl<F: Features<[f64]>> LinearPolicy<F> {
    /// `u(s) = clip(θᵀ q(s), low, high)` with `θ` of length `features.dim()`, `low ≤ high`
    /// (infinite bounds allowed) and no exploration noise.
    pub fn new(features: F, theta: Vec<f64>, low: f64, high: f64) -> Result<Self, RlError> {
        check_params(&theta, features.dim())?;
        if low.is_nan() || high.is_nan() || low > high {
            return Err(RlError::param("low", low, "action bounds need low ≤ high"));
        }
        Ok(LinearPolicy {
            features,
            theta,
            low,
            high,
            noise_std: 0.0,
        })
    }

    /// Adds Gaussian exploration noise `N(0, σ²)` to the action before clipping (σ ≥ 0).
    pub fn with_noise(mut self, std: f64) -> Result<Self, RlError> {
        if !(std.is_finite() && std >= 0.0) {
            return Err(RlError::param("noise_std", std, "must be finite and ≥ 0"));
        }
        self.noise_std = std;
        Ok(self)
    }

    /// The features `q(s)`.
    pub fn features(&self) -> &F {
        &self.features
    }

    /// The noiseless action `clip(θᵀ q(s))`.
    pub fn mean_action(&self, obs: &[f64]) -> f64 {
        let mut q = vec![0.0; self.features.dim()];
        self.features.features_into(obs, &mut q);
        let u: f64 = q.iter().zip(&self.theta).map(|(a, b)| a * b).sum();
        u.clamp(self.low, self.high)
    }
}

impl<F: Features<[f64]>> ParametricPolicy for LinearPolicy<F> {
    fn num_params(&self) -> usize {
        self.theta.len()
    }
    fn params(&self) -> &[f64] {
        &self.theta
    }
    fn set_params(&mut self, params: &[f64]) -> Result<(), RlError> {
        check_params(params, self.theta.len())?;
        self.theta.copy_from_slice(params);
        Ok(())
    }
}

impl<F: Features<[f64]>> Policy<[f64], f64> for LinearPolicy<F> {
    fn act<R: Rng + ?Sized>(&self, obs: &[f64], _t: usize, rng: &mut R) -> f64 {
        let mut q = vec![0.0; self.features.dim()];
        self.features.features_into(obs, &mut q);
        let mut u: f64 = q.iter().zip(&self.theta).map(|(a, b)| a * b).sum();
        if self.noise_std > 0.0 {
            // σ was checked finite and positive, so the distribution exists.
            if let Ok(n) = Normal::new(0.0, self.noise_std) {
                u += n.sample(rng);
            }
        }
        u.clamp(self.low, self.high)
    }
}

impl<F: Features<[f64]>> Policy<Vec<f64>, f64> for LinearPolicy<F> {
    fn act<R: Rng + ?Sized>(&self, obs: &Vec<f64>, t: usize, rng: &mut R) -> f64 {
        <Self as Policy<[f64], f64>>::act(self, obs.as_slice(), t, rng)
    }
}

/// The Boltzmann policy over `A` discrete actions with state–action features:
/// `π(a | s) ∝ exp(θᵀ φ(s, a) / τ)`. The features map an observation to `A · d` numbers, row
/// `a` holding `φ(s, a)` (`d = features.dim() / A`).
#[derive(Debug, Clone)]
pub struct SoftmaxPolicy<F> {
    features: F,
    n_actions: usize,
    theta: Vec<f64>,
    temperature: f64,
}

impl<F> SoftmaxPolicy<F> {
    /// With `features.dim() = n_actions · theta.len()` and `τ > 0`.
    pub fn new<O: ?Sized>(
        features: F,
        n_actions: usize,
        theta: Vec<f64>,
        temperature: f64,
    ) -> Result<Self, RlError>
    where
        F: Features<O>,
    {
        if n_actions == 0 {
            return Err(RlError::param("n_actions", 0, "must be ≥ 1"));
        }
        if features.dim() != n_actions * theta.len() {
            return Err(RlError::len(
                "features (A · number of parameters)",
                n_actions * theta.len(),
                features.dim(),
            ));
        }
        check_params(&theta, theta.len())?;
        if !(temperature.is_finite() && temperature > 0.0) {
            return Err(RlError::param(
                "temperature",
                temperature,
                "must be finite and > 0",
            ));
        }
        Ok(SoftmaxPolicy {
            features,
            n_actions,
            theta,
            temperature,
        })
    }

    /// `π(· | obs)`.
    pub fn probs<O: ?Sized>(&self, obs: &O) -> Vec<f64>
    where
        F: Features<O>,
    {
        let d = self.theta.len();
        let mut phi = vec![0.0; self.features.dim()];
        self.features.features_into(obs, &mut phi);
        let logits: Vec<f64> = (0..self.n_actions)
            .map(|a| {
                phi[a * d..(a + 1) * d]
                    .iter()
                    .zip(&self.theta)
                    .map(|(x, t)| x * t)
                    .sum::<f64>()
                    / self.temperature
            })
            .collect();
        let m = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mut p: Vec<f64> = logits.iter().map(|&l| (l - m).exp()).collect();
        let z: f64 = p.iter().sum();
        p.iter_mut().for_each(|x| *x /= z);
        p
    }
}

impl<F> ParametricPolicy for SoftmaxPolicy<F> {
    fn num_params(&self) -> usize {
        self.theta.len()
    }
    fn params(&self) -> &[f64] {
        &self.theta
    }
    fn set_params(&mut self, params: &[f64]) -> Result<(), RlError> {
        check_params(params, self.theta.len())?;
        self.theta.copy_from_slice(params);
        Ok(())
    }
}

impl<O: ?Sized, F: Features<O>> Policy<O, usize> for SoftmaxPolicy<F> {
    fn act<R: Rng + ?Sized>(&self, obs: &O, _t: usize, rng: &mut R) -> usize {
        sample_index(&self.probs(obs), rng)
    }
}

/// A policy from a closure `f(obs, t, u)` where `u ∈ [0, 1)` is a uniform draw the closure may
/// use for randomisation.
#[derive(Debug, Clone)]
pub struct FnPolicy<F>(pub F);

impl<O: ?Sized, A, F: Fn(&O, usize, f64) -> A> Policy<O, A> for FnPolicy<F> {
    fn act<R: Rng + ?Sized>(&self, obs: &O, t: usize, rng: &mut R) -> A {
        (self.0)(obs, t, rng.random())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::ChaCha8Rng;

    #[test]
    fn sampling_follows_the_probabilities() {
        let pi = StochasticPolicy::new(1, 3, vec![0.2, 0.0, 0.8]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut counts = [0usize; 3];
        for _ in 0..20_000 {
            counts[pi.act(&0usize, 0, &mut rng)] += 1;
        }
        assert_eq!(counts[1], 0);
        assert!((counts[0] as f64 / 20_000.0 - 0.2).abs() < 0.015);
    }

    #[test]
    fn shapes_are_checked() {
        assert!(StochasticPolicy::new(2, 2, vec![0.5, 0.5, 0.3, 0.3]).is_err());
        assert!(DeterministicPolicy::new(2, vec![0, 2]).is_err());
        let a = DeterministicPolicy::new(2, vec![0, 1]).unwrap();
        let b = DeterministicPolicy::new(3, vec![0, 1]).unwrap();
        assert!(NonStationaryPolicy::new(vec![a.clone(), b]).is_err());
        let ns = NonStationaryPolicy::new(vec![a.clone(), a]).unwrap();
        assert!(NonStationaryPolicy::new(vec![ns]).is_err());
        assert!(StochasticPolicy::softmax(1, 2, &[0.0, 1.0], 0.0).is_err());
    }

    #[test]
    fn softmax_is_stable_for_large_values() {
        let pi = StochasticPolicy::softmax(1, 2, &[1000.0, 1000.0 + 2f64.ln()], 1.0).unwrap();
        assert!((pi.prob(0, 1) - 2.0 / 3.0).abs() < 1e-12);
    }
}
