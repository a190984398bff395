//! The black-box baselines of the cart-pole experiment: the cross-entropy method ([`Cem`]) and
//! PoWER ([`Power`]), searching the same policy parameters Θ as Algorithm 1 (paper §3.4,
//! `u = Σ_i p_i q_i(s)`) through the same [`ContinuousTask`] and reporting through the same
//! [`SearchObserver`], so that the learning curves of Figure 1 are comparable episode for
//! episode.
//!
//! # Common conventions
//!
//! - **One rollout per episode.** Every rollout is an executed episode and produces one
//!   [`EpisodeRecord`]; the policy executed in episode `k` is the sampled `Θ_k` (not the
//!   search distribution's mean), as for Algorithm 1, whose curve plots the sampled policy.
//!   No method gets evaluation rollouts that the curve does not count.
//! - **Seeds.** Trial seed `seed`: the rollout of episode `k` is seeded by
//!   `rl_core::episode_seed(seed, k)` (the same episode seeds Algorithm 1 gives the task), and
//!   the method's own sampling uses `ChaCha8Rng::seed_from_u64(seed)` on stream 1, so that it
//!   never shares a random stream with the task. A trial is sequential and hence
//!   bit-reproducible from `seed`.
//! - **Scales.** Exploration widths are given in units of the task's
//!   [`ContinuousTask::param_scale`] (a factor per method), so one setting means the same on
//!   every task and every parameter.
//!
//! # Cross-entropy method
//!
//! CEM (Rubinstein 1999; for policy search, Szita & Lőrincz 2006, "Learning Tetris using the
//! noisy cross-entropy method", Neural Computation 18) keeps a diagonal Gaussian
//! `N(μ, diag σ²)` over Θ, starting at `μ₀ = Θ₀` ([`ContinuousTask::initial_params`]) and
//! `σ₀ = init_std · param_scale`. Each generation draws `population` samples, runs one rollout
//! each, and keeps the `n_e = max(1, round(elite_fraction · population))` with the largest
//! returns (ties: the earlier sample). With smoothing `α`:
//!
//! ```text
//! μ ← α μ_e + (1 − α) μ,      σ ← α σ_e + (1 − α) σ,      σ² ← σ² + (z_g · scale)²,
//! z_g = extra_noise · max(1 − g / noise_decay, 0)     (z_g = extra_noise when noise_decay = 0)
//! ```
//!
//! where `μ_e`, `σ_e` are the per-coordinate mean and (population, 1/n_e) standard deviation
//! of the elites and `g` counts generations from 0. The added variance is Szita & Lőrincz's
//! remedy against the premature collapse of σ: without it the Gaussian narrows on whatever the
//! first elites share, which on a noisy or plateau-ridden return (cart-pole: many policies
//! score 0 until the pendulum first goes over the horizon) stops the search early. They use a
//! linearly decreasing `Z_t = max(5 − t/10, 0)` on Tetris' scale; the default here is a
//! constant (`noise_decay = 0`): the 200-episode budget of Figure 1 holds only 13 generations
//! of the default population, too few for a schedule to matter, and in long runs a constant
//! floor keeps exploring a return that is piecewise constant in Θ. Smoothing σ rather than
//! σ² follows the smoothed updates of de Boer et al.'s tutorial (2005). A last generation cut
//! short by the episode budget is executed but not used for an update (there is nothing after
//! it).
//!
//! Defaults ([`CemParams::default`]), tuned on the cart-pole task (below): `population = 15`,
//! `elite_fraction = 0.15` (2 elites), `init_std = 6` (90 N per weight with the task's 15 N
//! scale), `smoothing = 0.7`, `extra_noise = 0.1`, `noise_decay = 0`. The small population
//! buys generations (13 in 200 episodes); the wide start is what it takes to leave the 30 N
//! friction zone from Θ₀ = 0, where narrower Gaussians see returns of 0 only. For long runs a
//! larger population is better (population 100 with 10 elites reaches a reward per step of
//! 0.73 on average over 8 seeds in 5,000 episodes, against 0.40 for the default).
//!
//! # PoWER
//!
//! PoWER, Policy learning by Weighting Exploration with the Returns (Kober & Peters, "Policy
//! search for motor primitives in robotics", NIPS 2008 and Machine Learning 84, 2011), is an
//! EM-style update: with exploration `Θ_k = Θ + ε_k`, `ε_k ~ N(0, diag σ²)`, the lower bound
//! on the expected return is maximised by
//!
//! ```text
//! Θ ← Θ + E[ Σ_t ε_t Q^π(s_t, a_t, t) ] / E[ Σ_t Q^π(s_t, a_t, t) ]
//! ```
//!
//! (Kober & Peters 2011, the PoWER update, with the exploration held fixed over an episode:
//! the "episodic" variant). With one `ε` per episode the sums over t factor out and `Q^π` of the
//! first step is the return `R`, so the update is the return-weighted mean of the explorations,
//! estimated with the paper's importance sampler, the best `n` rollouts of all so far:
//!
//! ```text
//! Θ ← Θ + Σ_{i ∈ best n} (Θ_i − Θ) w_i / Σ_{i ∈ best n} w_i,     w_i = R_i − min(0, R_min),
//! ```
//!
//! where `Θ_i` is the executed parameter vector of rollout `i` (so `Θ_i − Θ` is its
//! exploration relative to the *current* mean, as in the authors' reference code) and `R_min`
//! the least return seen so far. One rollout per episode and an update after every rollout.
//! Optional variance adaptation (the return-weighted variance update of Kober & Peters 2011):
//! `σ_j² ← Σ (Θ_ij − Θ_j)² w_i / Σ w_i` over the same best n (with the `Θ` before the
//! update), floored at `min_std · scale_j` so exploration never stops.
//!
//! Deviations, all documented choices:
//! - PoWER needs non-negative returns (they are improper probabilities in the EM bound). The
//!   cart-pole returns are counts of steps above the horizon, hence `≥ 0` and unchanged;
//!   elsewhere a negative return shifts every weight by the least return seen
//!   (`w_i = R_i − R_min`), which keeps the ordering and makes the worst rollout weigh 0.
//! - When every weight of the best n is 0 (every rollout so far returned the least return, as
//!   on cart-pole before the pendulum first rises) the update is undefined and Θ is kept;
//!   exploration continues around it.
//! - The paper's `Q^π` per time step reduces to the return because the exploration does not
//!   change within an episode; the per-step ("state-dependent") exploration of the 2011 paper
//!   is not implemented.
//!
//! Defaults ([`PowerParams::default`]), tuned on the cart-pole task (below): `explore_std = 3`
//! (45 N), `best = 5`, `adapt_variance = true`, `min_std = 0.05`. On the toy bump of the tests
//! the adapted σ narrows quickly (the importance set's explorations shrink as the mean moves
//! onto them); on cart-pole it still beat every fixed σ tried.
//!
//! # Tuning
//!
//! Both methods got the same budget on the cart-pole task ([`crate::CartPoleTask`], default
//! non-uniform-friction plant, the paper's policy class), scored by the mean reward per step
//! of the last 20 of 200 episodes over 10 trials on tuning seeds (never the report's): 60
//! configurations each in three rounds (24, 24, 12: a coarse grid; a second one at wider
//! exploration, since every width up to one parameter scale stayed at 0; a refinement around
//! the best), then the four best of each rescored on 40 fresh trials, the defaults being the
//! best rescored. Grid: CEM population {10, 15, 20, 40}, elite fraction {0.1, 0.15, 0.2},
//! init_std {0.5, 1, 2, 4, 6, 8}, extra_noise {0.05, 0.1, 0.2, 0.3}, smoothing {0.5, 0.7, 1};
//! PoWER explore_std {0.25, …, 8}, best {5, 10, 20}, with and without variance adaptation,
//! min_std {0.05, 0.2, 0.5}. The rescored winners: CEM 0.174 ± 0.024, PoWER 0.130 ± 0.013
//! (40 trials). The measurement is the ignored test `cartpole_tuning` of
//! `tests/baselines.rs`.

use rand::rngs::ChaCha8Rng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};

use crate::error::SearchError;
use crate::observer::{EpisodeRecord, ExecutedPolicy, SearchObserver};
use crate::task::{ContinuousSearch, ContinuousTask};

/// The sampler of a trial: stream 1 of the trial seed, apart from the task's episode seeds.
fn method_rng(seed: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1);
    rng
}

/// `Θ₀` and the exploration scales of `task`, checked against `param_dim`.
fn task_params(task: &dyn ContinuousTask) -> Result<(Vec<f64>, Vec<f64>), SearchError> {
    let d = task.param_dim();
    let init = task.initial_params();
    if init.len() != d {
        return Err(SearchError::len("initial parameters", d, init.len()));
    }
    let scale = task.param_scale();
    if scale.len() != d {
        return Err(SearchError::len("parameter scales", d, scale.len()));
    }
    if let Some(j) = init.iter().position(|v| !v.is_finite()) {
        return Err(SearchError::NonFinite {
            what: "initial parameter",
            at: format!("index {j}"),
            value: init[j],
        });
    }
    if let Some(j) = scale.iter().position(|&s| !(s.is_finite() && s > 0.0)) {
        return Err(SearchError::param(
            "param_scale",
            format!("{} at index {j}", scale[j]),
            "task parameter scales must be finite and positive",
        ));
    }
    Ok((init, scale))
}

/// Runs episode `k` of a trial with parameters `theta`, reports it and returns its return.
fn execute(
    task: &dyn ContinuousTask,
    theta: &[f64],
    k: usize,
    seed: u64,
    observer: &mut dyn SearchObserver,
    records: &mut Vec<EpisodeRecord>,
) -> Result<f64, SearchError> {
    let rollout = task.rollout(theta, rl_core::episode_seed(seed, k as u64))?;
    rollout.validate(task.obs_dim())?;
    let ret = rollout.ret();
    if !ret.is_finite() {
        return Err(SearchError::NonFinite {
            what: "return",
            at: format!("episode {k}"),
            value: ret,
        });
    }
    let record = EpisodeRecord::new(k, ret, rollout.horizon, rollout.len(), rollout.terminated);
    observer.executed(k, ExecutedPolicy::Params(theta));
    observer.episode(&record);
    records.push(record);
    Ok(ret)
}

/// Writes `mean + std ⊙ z`, `z ~ N(0, I)`, into `out`.
fn sample_diag<R: Rng + ?Sized>(mean: &[f64], std: &[f64], rng: &mut R, out: &mut [f64]) {
    for ((o, &m), &s) in out.iter_mut().zip(mean).zip(std) {
        let z: f64 = StandardNormal.sample(rng);
        *o = m + s * z;
    }
}

/// Hyper-parameters of the cross-entropy method (module docs; checked by [`CemParams::check`]).
#[derive(Debug, Clone, PartialEq)]
pub struct CemParams {
    /// Samples (one rollout each) per generation, `≥ 2`. Default 15.
    pub population: usize,
    /// Fraction of a generation kept as elites, in `(0, 1]`; at least one elite. Default 0.15.
    pub elite_fraction: f64,
    /// Initial standard deviation in units of the task's parameter scale, `> 0`. Default 6.
    pub init_std: f64,
    /// Smoothing `α ∈ (0, 1]` of the mean and standard-deviation updates (1: no memory).
    /// Default 0.7.
    pub smoothing: f64,
    /// Standard deviation added (in variance) after every update, in units of the parameter
    /// scale, `≥ 0` (Szita & Lőrincz's noise against premature collapse). Default 0.1.
    pub extra_noise: f64,
    /// Generations over which the extra noise decays linearly to 0; 0 keeps it constant.
    /// Default 0.
    pub noise_decay: usize,
}

impl Default for CemParams {
    fn default() -> Self {
        CemParams {
            population: 15,
            elite_fraction: 0.15,
            init_std: 6.0,
            smoothing: 0.7,
            extra_noise: 0.1,
            noise_decay: 0,
        }
    }
}

/// [`CemParams`] that passed [`CemParams::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidCemParams {
    params: CemParams,
    elites: usize,
}

impl ValidCemParams {
    /// The checked parameters.
    pub fn params(&self) -> &CemParams {
        &self.params
    }

    /// Number of elites per generation, `max(1, round(elite_fraction · population))`.
    pub fn elites(&self) -> usize {
        self.elites
    }
}

impl CemParams {
    /// Checks every field (module docs give the domains).
    pub fn check(self) -> Result<ValidCemParams, SearchError> {
        if self.population < 2 {
            return Err(SearchError::param(
                "population",
                self.population,
                "CEM needs at least 2 samples per generation",
            ));
        }
        if !(self.elite_fraction > 0.0 && self.elite_fraction <= 1.0) {
            return Err(SearchError::param(
                "elite_fraction",
                self.elite_fraction,
                "must lie in (0, 1]",
            ));
        }
        if !(self.init_std.is_finite() && self.init_std > 0.0) {
            return Err(SearchError::param(
                "init_std",
                self.init_std,
                "must be finite and positive",
            ));
        }
        if !(self.smoothing > 0.0 && self.smoothing <= 1.0) {
            return Err(SearchError::param(
                "smoothing",
                self.smoothing,
                "must lie in (0, 1]",
            ));
        }
        if !(self.extra_noise.is_finite() && self.extra_noise >= 0.0) {
            return Err(SearchError::param(
                "extra_noise",
                self.extra_noise,
                "must be finite and non-negative",
            ));
        }
        let elites = ((self.elite_fraction * self.population as f64).round() as usize)
            .clamp(1, self.population);
        Ok(ValidCemParams {
            params: self,
            elites,
        })
    }
}

/// The cross-entropy method over Θ with a diagonal Gaussian (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Cem {
    params: ValidCemParams,
}

impl Cem {
    /// CEM with checked parameters.
    pub fn new(params: ValidCemParams) -> Self {
        Cem { params }
    }

    /// The parameters.
    pub fn params(&self) -> &ValidCemParams {
        &self.params
    }

    /// Runs one trial like [`ContinuousSearch::run_trial`] and also returns the search
    /// distribution's final mean (the CEM's estimate of the best Θ).
    pub fn run_with_mean(
        &self,
        task: &dyn ContinuousTask,
        episodes: usize,
        seed: u64,
        observer: &mut dyn SearchObserver,
    ) -> Result<(Vec<EpisodeRecord>, Vec<f64>), SearchError> {
        let p = &self.params.params;
        let n_e = self.params.elites;
        let (mut mean, scale) = task_params(task)?;
        let d = mean.len();
        let mut std: Vec<f64> = scale.iter().map(|s| p.init_std * s).collect();
        let mut rng = method_rng(seed);
        let mut records = Vec::new();
        // Samples of the current generation, row-major `population × d`, and their returns.
        let mut samples = vec![0.0; p.population * d];
        let mut returns = vec![0.0; p.population];
        let mut order: Vec<usize> = (0..p.population).collect();
        let mut generation = 0usize;
        let mut k = 0usize;
        while k < episodes {
            let size = p.population.min(episodes - k);
            for j in 0..size {
                let theta = &mut samples[j * d..(j + 1) * d];
                sample_diag(&mean, &std, &mut rng, theta);
                returns[j] = execute(task, theta, k, seed, observer, &mut records)?;
                k += 1;
            }
            if size < p.population {
                break;
            }
            // Largest returns first; from the identity, the stable sort keeps the earlier
            // sample on ties.
            for (j, o) in order.iter_mut().enumerate() {
                *o = j;
            }
            order.sort_by(|&a, &b| returns[b].total_cmp(&returns[a]));
            let elites = &order[..n_e];
            let alpha = p.smoothing;
            let z = if p.noise_decay == 0 {
                p.extra_noise
            } else {
                p.extra_noise * (1.0 - generation as f64 / p.noise_decay as f64).max(0.0)
            };
            for i in 0..d {
                let m_e = elites.iter().map(|&e| samples[e * d + i]).sum::<f64>() / n_e as f64;
                let v_e = elites
                    .iter()
                    .map(|&e| (samples[e * d + i] - m_e).powi(2))
                    .sum::<f64>()
                    / n_e as f64;
                mean[i] = alpha * m_e + (1.0 - alpha) * mean[i];
                let s = alpha * v_e.sqrt() + (1.0 - alpha) * std[i];
                std[i] = (s * s + (z * scale[i]).powi(2)).sqrt();
            }
            generation += 1;
        }
        Ok((records, mean))
    }
}

impl ContinuousSearch for Cem {
    fn name(&self) -> String {
        "cem".to_string()
    }

    fn run_trial(
        &self,
        task: &dyn ContinuousTask,
        episodes: usize,
        seed: u64,
        observer: &mut dyn SearchObserver,
    ) -> Result<Vec<EpisodeRecord>, SearchError> {
        self.run_with_mean(task, episodes, seed, observer)
            .map(|(records, _)| records)
    }
}

/// Hyper-parameters of PoWER (module docs; checked by [`PowerParams::check`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PowerParams {
    /// Exploration standard deviation `σ` in units of the task's parameter scale, `> 0`.
    /// Default 3.
    pub explore_std: f64,
    /// Rollouts of the importance sampler (the best `n` of all so far), `≥ 1`. Default 5.
    pub best: usize,
    /// Adapt `σ` from the best rollouts (Kober & Peters 2011). Default true.
    pub adapt_variance: bool,
    /// Floor of an adapted `σ`, in units of the parameter scale, `≥ 0`. Default 0.05.
    pub min_std: f64,
}

impl Default for PowerParams {
    fn default() -> Self {
        PowerParams {
            explore_std: 3.0,
            best: 5,
            adapt_variance: true,
            min_std: 0.05,
        }
    }
}

/// [`PowerParams`] that passed [`PowerParams::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidPowerParams(PowerParams);

impl ValidPowerParams {
    /// The checked parameters.
    pub fn params(&self) -> &PowerParams {
        &self.0
    }
}

impl PowerParams {
    /// Checks every field (module docs give the domains).
    pub fn check(self) -> Result<ValidPowerParams, SearchError> {
        if !(self.explore_std.is_finite() && self.explore_std > 0.0) {
            return Err(SearchError::param(
                "explore_std",
                self.explore_std,
                "must be finite and positive",
            ));
        }
        if self.best == 0 {
            return Err(SearchError::param(
                "best",
                self.best,
                "the importance sampler needs at least one rollout",
            ));
        }
        if !(self.min_std.is_finite() && self.min_std >= 0.0) {
            return Err(SearchError::param(
                "min_std",
                self.min_std,
                "must be finite and non-negative",
            ));
        }
        Ok(ValidPowerParams(self))
    }
}

/// Episodic PoWER (Kober & Peters 2008/2011) over Θ (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Power {
    params: ValidPowerParams,
}

impl Power {
    /// PoWER with checked parameters.
    pub fn new(params: ValidPowerParams) -> Self {
        Power { params }
    }

    /// The parameters.
    pub fn params(&self) -> &ValidPowerParams {
        &self.params
    }

    /// Runs one trial like [`ContinuousSearch::run_trial`] and also returns the final mean Θ.
    pub fn run_with_mean(
        &self,
        task: &dyn ContinuousTask,
        episodes: usize,
        seed: u64,
        observer: &mut dyn SearchObserver,
    ) -> Result<(Vec<EpisodeRecord>, Vec<f64>), SearchError> {
        let p = &self.params.0;
        let (mut mean, scale) = task_params(task)?;
        let d = mean.len();
        let mut std: Vec<f64> = scale.iter().map(|s| p.explore_std * s).collect();
        let floor: Vec<f64> = scale.iter().map(|s| p.min_std * s).collect();
        let mut rng = method_rng(seed);
        let mut records = Vec::new();
        // Every executed Θ_k, row-major, and its return: the importance sampler draws on all.
        let mut executed: Vec<f64> = Vec::new();
        let mut returns = Vec::new();
        // Indices of the best `n` rollouts so far, largest return first (earlier on ties).
        let mut best: Vec<usize> = Vec::with_capacity(p.best + 1);
        let mut least = f64::INFINITY;
        let mut step = vec![0.0; d];
        let mut second = vec![0.0; d];
        for k in 0..episodes {
            executed.resize((k + 1) * d, 0.0);
            let theta = &mut executed[k * d..];
            sample_diag(&mean, &std, &mut rng, theta);
            let ret = execute(task, theta, k, seed, observer, &mut records)?;
            returns.push(ret);
            least = least.min(ret);
            let at = best.partition_point(|&i| returns[i] >= ret);
            if at < p.best {
                best.insert(at, k);
                best.truncate(p.best);
            }
            // w_i = R_i − min(0, R_min): the shift of the module docs for negative returns.
            let shift = least.min(0.0);
            let mut total = 0.0;
            step.fill(0.0);
            second.fill(0.0);
            for &i in &best {
                let w = returns[i] - shift;
                total += w;
                let th = &executed[i * d..(i + 1) * d];
                for j in 0..d {
                    let e = th[j] - mean[j];
                    step[j] += w * e;
                    second[j] += w * e * e;
                }
            }
            if total > 0.0 {
                for j in 0..d {
                    mean[j] += step[j] / total;
                }
                if p.adapt_variance {
                    for j in 0..d {
                        std[j] = (second[j] / total).sqrt().max(floor[j]);
                    }
                }
            }
        }
        Ok((records, mean))
    }
}

impl ContinuousSearch for Power {
    fn name(&self) -> String {
        "power".to_string()
    }

    fn run_trial(
        &self,
        task: &dyn ContinuousTask,
        episodes: usize,
        seed: u64,
        observer: &mut dyn SearchObserver,
    ) -> Result<Vec<EpisodeRecord>, SearchError> {
        self.run_with_mean(task, episodes, seed, observer)
            .map(|(records, _)| records)
    }
}
