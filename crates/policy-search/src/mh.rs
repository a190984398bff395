//! Random-walk Metropolis–Hastings over continuous policy parameters (paper §3.4).
//!
//! For a continuous policy class `u = π_Θ(s)` the MRF distribution of Eq. 2 becomes a density
//! over the parameters, `P(Θ) ∝ exp(score(Θ) / τ)`, with the score estimated from samples
//! (§3.4, last paragraph; [`crate::EpisodicMrfSearch`] builds it). Its normaliser is out of
//! reach, so Θ is sampled by Metropolis–Hastings, which needs only density ratios. This module
//! is the sampler alone: it takes the log-density `log p(Θ) = score(Θ)/τ` as a closure.
//!
//! # The chain
//!
//! - **Proposal.** Gaussian random walk, `Θ′ = Θ + s · σ ∘ z`, `z ~ N(0, I)`, where `σ` is a
//!   per-coordinate scale (the task's `param_scale`, which makes the coordinates comparable)
//!   and `s` a global scale. The proposal is symmetric, so a move is accepted with probability
//!   `α = min(1, p(Θ′)/p(Θ))`.
//! - **Non-finite densities.** A proposal whose log-density is NaN or ±∞ is a rejected move
//!   (`α = 0`): `−∞` is a zero density, and NaN or `+∞` (a broken score, a policy that overflows)
//!   must not capture the chain. The start, on the other hand, must have a finite parameter
//!   vector and a finite log-density: there is nothing to fall back on, so either is an error.
//! - **Adaptation.** During the first `adaptation_steps` steps only, the global scale follows a
//!   Robbins–Monro recursion on its logarithm towards a target acceptance rate α*
//!   (Andrieu & Thoms 2008, §4.2):
//!
//!   ```text
//!   log s ← clamp( log s + η_t (α_t − α*), log s_min, log s_max ),   η_t = η₀ / √(t + 1),
//!   ```
//!
//!   with `α_t` the acceptance *probability* of step t (not the 0/1 outcome: same mean, less
//!   noise). The bounds keep a flat or almost flat density (which accepts everything) from
//!   sending the scale to infinity. Adapting the proposal from the chain's own history breaks
//!   the Markov property, so the scale is frozen after the adaptation phase: the remaining
//!   `steps` steps are an ordinary, time-homogeneous Metropolis–Hastings chain, which leaves
//!   the target invariant. Those are the chain's samples ([`MetropolisHastings::run_from`]
//!   visits them) and its reported acceptance rate.
//!
//! The default target acceptance 0.3 is near the optimal 0.234 of high-dimensional Gaussian
//! targets (Roberts, Gelman & Gilks 1997) and the 0.44 of one-dimensional ones.

use rand::Rng;
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

use crate::error::SearchError;

/// Unchecked hyper-parameters of [`MetropolisHastings`]; [`MhParams::check`] validates them.
///
/// Defaults: 30 sampling steps after 0 adaptation steps, target acceptance 0.3, initial global
/// scale 1, scale bounds `[1e-3, 10]`, Robbins–Monro gain η₀ = 1.
#[derive(Debug, Clone, PartialEq)]
pub struct MhParams {
    /// Steps after adaptation (the chain's samples).
    pub steps: usize,
    /// Steps of the adaptation phase, before the samples.
    pub adaptation_steps: usize,
    /// Target acceptance rate α* of the adaptation, in (0, 1).
    pub target_acceptance: f64,
    /// Initial global proposal scale `s`, > 0.
    pub initial_scale: f64,
    /// Smallest global scale the adaptation may reach, > 0.
    pub min_scale: f64,
    /// Largest global scale the adaptation may reach, ≥ `min_scale`.
    pub max_scale: f64,
    /// Robbins–Monro gain η₀ > 0 (step `t` moves `log s` by `η₀/√(t+1)` times the error).
    pub adaptation_gain: f64,
}

impl Default for MhParams {
    fn default() -> Self {
        MhParams {
            steps: 30,
            adaptation_steps: 0,
            target_acceptance: 0.3,
            initial_scale: 1.0,
            min_scale: 1e-3,
            max_scale: 10.0,
            adaptation_gain: 1.0,
        }
    }
}

impl MhParams {
    /// The defaults (see [`MhParams`]).
    pub fn new() -> Self {
        Self::default()
    }

    /// Sampling steps after adaptation.
    pub fn steps(mut self, steps: usize) -> Self {
        self.steps = steps;
        self
    }

    /// Adaptation steps before the samples.
    pub fn adaptation_steps(mut self, steps: usize) -> Self {
        self.adaptation_steps = steps;
        self
    }

    /// Target acceptance rate of the adaptation.
    pub fn target_acceptance(mut self, rate: f64) -> Self {
        self.target_acceptance = rate;
        self
    }

    /// Initial global proposal scale.
    pub fn initial_scale(mut self, scale: f64) -> Self {
        self.initial_scale = scale;
        self
    }

    /// Bounds of the adapted global scale.
    pub fn scale_bounds(mut self, min: f64, max: f64) -> Self {
        self.min_scale = min;
        self.max_scale = max;
        self
    }

    /// Robbins–Monro gain η₀.
    pub fn adaptation_gain(mut self, gain: f64) -> Self {
        self.adaptation_gain = gain;
        self
    }

    /// Checks: at least one step in all, α* ∈ (0, 1), `0 < min_scale ≤ initial_scale ≤
    /// max_scale` (all finite), η₀ finite and > 0.
    pub fn check(&self) -> Result<ValidMhParams, SearchError> {
        if self.steps + self.adaptation_steps == 0 {
            return Err(SearchError::param(
                "steps",
                self.steps,
                "a chain takes at least one step",
            ));
        }
        let a = self.target_acceptance;
        if !(a > 0.0 && a < 1.0) {
            return Err(SearchError::param(
                "target_acceptance",
                a,
                "must lie in (0, 1)",
            ));
        }
        if !(self.min_scale > 0.0 && self.min_scale.is_finite()) {
            return Err(SearchError::param(
                "min_scale",
                self.min_scale,
                "must be finite and > 0",
            ));
        }
        if !(self.max_scale >= self.min_scale && self.max_scale.is_finite()) {
            return Err(SearchError::param(
                "max_scale",
                self.max_scale,
                "must be finite and ≥ min_scale",
            ));
        }
        if !(self.initial_scale >= self.min_scale && self.initial_scale <= self.max_scale) {
            return Err(SearchError::param(
                "initial_scale",
                self.initial_scale,
                "must lie in [min_scale, max_scale]",
            ));
        }
        if !(self.adaptation_gain > 0.0 && self.adaptation_gain.is_finite()) {
            return Err(SearchError::param(
                "adaptation_gain",
                self.adaptation_gain,
                "must be finite and > 0",
            ));
        }
        Ok(ValidMhParams(self.clone()))
    }
}

/// Checked hyper-parameters of [`MetropolisHastings`] (from [`MhParams::check`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ValidMhParams(MhParams);

impl ValidMhParams {
    /// The checked values.
    pub fn get(&self) -> &MhParams {
        &self.0
    }
}

/// The outcome of one chain.
#[derive(Debug, Clone, PartialEq)]
pub struct MhChain {
    /// The chain's final state.
    pub last: Vec<f64>,
    /// `log p(last)`.
    pub last_log_density: f64,
    /// The state of highest log-density visited (the start included).
    pub best: Vec<f64>,
    /// `log p(best)`.
    pub best_log_density: f64,
    /// Fraction of accepted moves among the sampling steps (after adaptation); the fraction
    /// over the adaptation steps when there are no sampling steps.
    pub acceptance: f64,
    /// Fraction of accepted moves during the adaptation phase (NaN without one).
    pub adaptation_acceptance: f64,
    /// The global proposal scale at the end (frozen after adaptation).
    pub scale: f64,
    /// Calls of the log-density (the start included).
    pub evaluations: usize,
}

/// A random-walk Metropolis–Hastings sampler with per-coordinate proposal scales and an
/// adaptive global scale (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct MetropolisHastings {
    params: ValidMhParams,
    coordinate_scale: Vec<f64>,
}

impl MetropolisHastings {
    /// A sampler over `ℝᵈ`, `d = coordinate_scale.len()`, with proposal standard deviations
    /// `s · coordinate_scale`. Errors: no coordinate, a scale that is not finite and > 0.
    pub fn new(
        params: ValidMhParams,
        coordinate_scale: Vec<f64>,
    ) -> Result<MetropolisHastings, SearchError> {
        if coordinate_scale.is_empty() {
            return Err(SearchError::param(
                "coordinate_scale",
                "[]",
                "a chain needs at least one coordinate",
            ));
        }
        if let Some(&bad) = coordinate_scale
            .iter()
            .find(|s| !(**s > 0.0 && s.is_finite()))
        {
            return Err(SearchError::param(
                "coordinate_scale",
                bad,
                "every coordinate scale is finite and > 0",
            ));
        }
        Ok(MetropolisHastings {
            params,
            coordinate_scale,
        })
    }

    /// The hyper-parameters.
    pub fn params(&self) -> &ValidMhParams {
        &self.params
    }

    /// Dimension `d` of the parameter space.
    pub fn dim(&self) -> usize {
        self.coordinate_scale.len()
    }

    /// One chain from `start` at the initial global scale (see [`MetropolisHastings::run_from`]).
    pub fn run<F, R>(
        &self,
        start: &[f64],
        log_density: F,
        rng: &mut R,
    ) -> Result<MhChain, SearchError>
    where
        F: FnMut(&[f64]) -> f64,
        R: Rng + ?Sized,
    {
        let scale = self.params.0.initial_scale;
        self.run_from(start, scale, log_density, rng, |_, _| {})
    }

    /// One chain from `start` with global scale `scale` (clamped to the bounds): the
    /// adaptation phase, then the sampling steps, each of which calls `visit(state, log p)`
    /// with the chain's state after the step (repeated states included, as the chain's
    /// samples must be).
    ///
    /// Errors: `start` of the wrong length or with a non-finite entry, a non-finite
    /// `log_density(start)`, a scale that is not finite and > 0.
    pub fn run_from<F, R, V>(
        &self,
        start: &[f64],
        scale: f64,
        mut log_density: F,
        rng: &mut R,
        mut visit: V,
    ) -> Result<MhChain, SearchError>
    where
        F: FnMut(&[f64]) -> f64,
        R: Rng + ?Sized,
        V: FnMut(&[f64], f64),
    {
        let p = &self.params.0;
        let d = self.dim();
        if start.len() != d {
            return Err(SearchError::len("parameters in the start", d, start.len()));
        }
        if let Some(i) = start.iter().position(|v| !v.is_finite()) {
            return Err(SearchError::NonFinite {
                what: "start of the Metropolis–Hastings chain",
                at: format!("coordinate {i}"),
                value: start[i],
            });
        }
        if !(scale > 0.0 && scale.is_finite()) {
            return Err(SearchError::param("scale", scale, "must be finite and > 0"));
        }
        let mut current = start.to_vec();
        let mut current_lp = log_density(&current);
        if !current_lp.is_finite() {
            return Err(SearchError::NonFinite {
                what: "log-density at the start of the chain",
                at: "the start".into(),
                value: current_lp,
            });
        }
        let mut best = current.clone();
        let mut best_lp = current_lp;
        let mut proposal = vec![0.0; d];
        let (log_min, log_max) = (p.min_scale.ln(), p.max_scale.ln());
        let mut log_scale = scale.ln().clamp(log_min, log_max);
        let (mut accepted_adapt, mut accepted) = (0usize, 0usize);
        let total = p.adaptation_steps + p.steps;
        for t in 0..total {
            let s = log_scale.exp();
            for ((q, c), sigma) in proposal
                .iter_mut()
                .zip(&current)
                .zip(&self.coordinate_scale)
            {
                let z: f64 = StandardNormal.sample(rng);
                *q = c + s * sigma * z;
            }
            let lp = log_density(&proposal);
            // Non-finite proposals are rejected moves (module docs).
            let alpha = if lp.is_finite() {
                (lp - current_lp).min(0.0).exp()
            } else {
                0.0
            };
            // One uniform per step whatever α, so that the random stream is the same.
            let u: f64 = rng.random::<f64>();
            let accept = u < alpha;
            if accept {
                std::mem::swap(&mut current, &mut proposal);
                current_lp = lp;
                if lp > best_lp {
                    best.copy_from_slice(&current);
                    best_lp = lp;
                }
            }
            if t < p.adaptation_steps {
                accepted_adapt += accept as usize;
                let gain = p.adaptation_gain / ((t + 1) as f64).sqrt();
                log_scale =
                    (log_scale + gain * (alpha - p.target_acceptance)).clamp(log_min, log_max);
            } else {
                accepted += accept as usize;
                visit(&current, current_lp);
            }
        }
        let adaptation_acceptance = if p.adaptation_steps == 0 {
            f64::NAN
        } else {
            accepted_adapt as f64 / p.adaptation_steps as f64
        };
        let acceptance = if p.steps == 0 {
            adaptation_acceptance
        } else {
            accepted as f64 / p.steps as f64
        };
        Ok(MhChain {
            last: current,
            last_log_density: current_lp,
            best,
            best_log_density: best_lp,
            acceptance,
            adaptation_acceptance,
            scale: log_scale.exp(),
            evaluations: total + 1,
        })
    }
}
