//! Algorithm 1 (episodic policy search with Markov field policies, paper §3) on finite-horizon
//! tabular problems such as gridworlds, where the optimum is known and regret can be reported.
//!
//! The sites of the MRF at step t are all `n` states of the MDP, the labels its `L` actions and
//! the kernel `K((s,a),(s′,b)) = k(s, s′)·[a = b]` the state graph's Potts kernel (a
//! gridworld's 4-neighbour graph). A candidate is a deterministic non-stationary policy
//! `π_{0:H}`. One episode runs the six steps of Algorithm 1:
//!
//! 1. **Sample** `π_{H−1}, …, π_0` backwards from Eq. 2 ([`MrfPolicy`]) at the temperature τ,
//!    `π_{t+1}` fixed when `π_t` is drawn: every site starts from its unary conditional and the
//!    chain runs `sweeps` Gibbs sweeps.
//! 2. **Discard** a candidate whose regularised Bellman error (relative, see below) exceeds ε and
//!    draw another, up to `max_candidates`; if every one fails, the least bad is executed and
//!    the record says so (`kept_least_bad`, with `discarded = candidates`).
//! 3. **Execute** the policy for one episode of `H` steps on the MDP (start `s₀ ~ d₀`,
//!    successors from `T`), from the episode's own random stream.
//! 4. **Estimate** `T̂` and `r̂` from the counts of all episodes so far, and with them `Q̂ᵗ`.
//! 5. **Update** λ by one proximal step on the dual of §3.3 ([`dual_step`]) and w by the Bellman
//!    fit of the executed policy.
//! 6. **Cool** `τ ← max(cooling · τ, ε_τ)`.
//!
//! One episode is one iteration (Algorithm 1 as written): the statistics of steps 4–6 are
//! updated after every executed episode, so there is no episodes-per-iteration parameter.
//!
//! # Choices
//!
//! - **Kernel scale.** The RKHS penalty `ρ wᵀ K_π w` is a norm only for a positive
//!   semi-definite `K_π` (docs/design.md §3). A gridworld's graph has unit weights, and `I + A∘S`
//!   is indefinite (a 4-cycle of equal actions has the eigenvalue −1). The search therefore
//!   divides the graph weights by the largest absolute weighted degree when it exceeds 1
//!   ([`unit_degree_kernel`]): every `K_π` is then diagonally dominant with unit diagonal, so
//!   PSD by Gershgorin's theorem, whatever the policy. A kernel that is already diagonally
//!   dominant is used as given. Only the scale of K changes; λ and w absorb it in Eq. 2.
//! - **Temperature.** One τ for every step of an episode (§3.4 allows either); the energies
//!   are τ-free and τ stays in the Gibbs sampler ([`MrfPolicy`]).
//! - **Model and `Q̂ᵗ` (step 4).** A [`FiniteMdp`] is time-homogeneous, so the counts are pooled
//!   over steps: `T̂(s,a,·) = N(s,a,·)/N(s,a)`, `r̂(s,a)` the mean observed reward. `Q̂ᵗ` is
//!   LSTD-Q with one-hot features per step, which on tabular data is exactly the empirical
//!   model's backward evaluation. The policy it evaluates is the candidate's own future:
//!   when `π_t` is drawn with `π_{t+1:H}` fixed, `Q̂ᵗ(s,a) = r̂(s,a) + γ Σ_{s′} T̂(s,a,s′)
//!   Q̂^{t+1}(s′, π_{t+1}(s′))`, `Q̂^H = 0` — the action value that the conditional of Eq. 2
//!   given `π′` calls for (as τ → 0 the backward draw becomes backward induction on the
//!   empirical model).
//! - **Unvisited pairs.** A pair `(s, a)` never tried has `Q̂ᵗ(s,a) = unvisited_value` and
//!   no row in the Bellman error (there is nothing to fit), and `T̂` has no row for it in
//!   Eq. 2 (its bootstrap term is 0). The default, 1, is optimism in the R-max spirit on the
//!   scale of the gridworld families (goal rewards in [1, 2], cell rewards in [−1, 1]): an
//!   untried action looks as good as a nearby goal until it is tried. On 8×8 grids (100
//!   episodes, 10 seeds, values-only) it lowers the final regret from 0.29 to 0.17 (smooth)
//!   and from 0.24 to 0.05 (rough) against the neutral value 0 (the measurement below, with
//!   `MFP_UNVISITED=0` for the neutral value).
//! - **Bellman error (step 2).** For `t = H−1, …, 0` the L2 kernel Bellman error of step t
//!   with the RKHS penalty, in closed form (a dense Cholesky of `AᵀA + ρK_{π_t}` up to 256
//!   states, rl-core's [`minimize_residual`] beyond; the tests check the two agree):
//!   `w_t = argmin ‖K_{π_t}[O_t,:] w − (r̂ + γ T̂_{π_t} K_{π_{t+1}} w_{t+1})[O_t]‖² + ρ wᵀK_{π_t}w`,
//!   `w_H = 0`, over the rows `O_t` of the states whose action `π_t(s)` has been observed
//!   (the weights live on every state). This is the backward sequential form of the
//!   horizon error (rl-core's `sequential_bellman_error`) restricted to observed rows.
//! - **The discard score is relative.** The test compares with ε the *relative* error
//!   `Σ|residual| / Σ|target|` over all observed rows of all steps (the fraction of the Bellman
//!   targets `r̂ + γ T̂_π V_{t+1}` the smooth value cannot explain; a candidate without an
//!   observed row scores 0), not the mean absolute residual per transition of docs/design.md §3.
//!   The residual of the penalised fit scales with the size of the values, so the absolute
//!   score favours policies whose values are small, i.e. bad ones: on 6×6 and 8×8 smooth
//!   grids and 6×6 rough ones (10 seeds each, exact model, ρ = 0.1) the optimal policy scores
//!   a *higher* absolute error than the same actions shuffled among states in 9–10 of 10 grids
//!   (its values are about twice as large), and a lower relative one in 10 of 10 (mean relative
//!   errors 0.056–0.075 against 0.073–0.090; `cargo test --release -p policy-search --test
//!   integration tabular::measure_absolute_against_relative -- --ignored --nocapture`). The relative score ranks smoothness, as the paper intends, and is
//!   dimensionless: ε ≈ 0.05–0.08 separates the two at ρ = 0.1. The record's `bellman_error`
//!   is this score; [`TabularBellmanFit`] also reports the absolute `per_transition`.
//! - **Which states carry λ (step 5).** λ is indexed like the constraints of §3.3: one
//!   multiplier per (step, state), `λ_t(s)`. The stochastic gradient `f̂ − R̂` at the executed
//!   policy, with the current w and the re-estimated model, is the Bellman residual
//!   `(K_{π_t} w_t − γ T̂_{π_t} K_{π_{t+1}} w_{t+1})(s) − r̂(s, π_t(s))` at the states whose
//!   action has been observed, and 0 elsewhere (no evidence about the constraint), so those
//!   multipliers only shrink by the soft threshold. The step size is
//!   `η_k = lambda_step / (1 + lambda_decay · k)` in episode k (Robbins–Monro), and the box
//!   half-width of the proximal step is the discard test's ε in the same relative sense,
//!   `ε · b̄` with `b̄` the mean absolute Bellman target of the executed policy's fit.
//! - **w (step 5).** `w ← ` the weights of the Bellman fit of the executed policy on the
//!   re-estimated model (the fit of step 2, redone with the new data).
//! - **Values only** ([`TabularSearchParams::values_only`], the paper's comparison): λ pinned
//!   to 0 (Eq. 2 reduces to a Boltzmann draw over `Q̂ᵗ`, independent per state), one
//!   candidate per episode, no Bellman fit at all (`bellman_error: None`).
//! - **Randomness.** Episode k draws its candidates from `ChaCha8Rng::seed_from_u64(
//!   episode_seed(seed, k))` (stream 0) and executes on stream 1 of the same seed, so the
//!   execution noise does not depend on how many candidates were drawn.
//!
//! # Measured (8×8 grids, 100 episodes, 10 seeds, release build)
//!
//! `cargo test --release -p policy-search --test integration tabular::measure -- --ignored
//! --nocapture`; one grid per seed shared by all methods, defaults otherwise; final regret =
//! mean over the last 10 episodes, ± standard error over seeds.
//!
//! | family | values-only | ε = 0.06 | ε = 0.08 | ε = 0.1 | ε = 0.15 |
//! |---|---|---|---|---|---|
//! | smooth, final regret | 0.172 ± 0.020 | 0.109 ± 0.016 | 0.092 ± 0.011 | 0.113 ± 0.013 | 0.102 ± 0.013 |
//! | smooth, mean regret over 100 | 0.309 ± 0.020 | 0.309 ± 0.018 | 0.305 ± 0.018 | 0.305 ± 0.016 | 0.290 ± 0.016 |
//! | rough, final regret | 0.047 ± 0.007 | 0.087 ± 0.011 | 0.065 ± 0.007 | 0.058 ± 0.012 | 0.041 ± 0.010 |
//! | rough, mean regret over 100 | 0.257 ± 0.011 | 0.346 ± 0.011 | 0.324 ± 0.011 | 0.342 ± 0.018 | 0.303 ± 0.015 |
//! | discarded per episode (smooth / rough) | 0 / 0 | 7.7 / 7.9 | 1.8 / 1.4 | 0 / 0 | 0 / 0 |
//! | ms per episode (smooth) | 0.3 | 11.3 | 3.6 | 1.3 | 1.3 |
//!
//! On the smooth family the MRF search ends with 35–45 % less regret than values-only, at
//! every ε, including those at which nothing is discarded (the λ terms of Eq. 2 alone); the area
//! under the regret curve is the same within the errors. On the rough family the prior does
//! not help, and a tight ε (most candidates discarded, the least bad executed) hurts.

use faer::{Col, Mat};
use mrf_graph::{ActionSimilarity, Graph, Potts, SparseGram, StateActionKernel, policy_gram};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rl_core::{
    BellmanNorm, BellmanParams, DeterministicPolicy, FiniteMdp, NonStationaryPolicy, Regularizer,
    SparseMatrix, ValidBellmanParams, backward_induction, episode_seed, evaluate_policy,
    minimize_residual,
};

use crate::dual::dual_step;
use crate::error::SearchError;
use crate::mrf_policy::{ActionTransitions, MrfPolicy, MrfPolicyInputs};
use crate::observer::{EpisodeRecord, ExecutedPolicy, SearchObserver};

const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<TabularMrfSearch>();
    send_sync::<ValidTabularSearchParams>();
    send_sync::<TabularBellmanFit>();
};

/// Hyper-parameters of [`TabularMrfSearch`], unchecked; [`TabularSearchParams::check`]
/// validates them. The defaults are those of [`TabularSearchParams::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct TabularSearchParams {
    /// Initial temperature τ₀ (> 0). Default 0.3.
    pub tau0: f64,
    /// Cooling factor in (0, 1]: `τ ← max(cooling · τ, tau_min)` after each episode. Default
    /// 0.95.
    pub cooling: f64,
    /// The temperature floor ε_τ (> 0, ≤ τ₀). Default 0.005.
    pub tau_min: f64,
    /// The threshold ε (> 0) on the relative Bellman error `Σ|residual| / Σ|target|` (module
    /// docs), also the relative box half-width of the dual step. Ignored by the values-only
    /// baseline. Given to [`TabularSearchParams::new`]; 0.08 did best on the 8×8 smooth grids
    /// (module docs).
    pub eps: f64,
    /// The λ step size η₀ (> 0). Default 1.
    pub lambda_step: f64,
    /// Its decay κ ≥ 0: `η_k = η₀ / (1 + κ k)`. Default 0.05.
    pub lambda_decay: f64,
    /// ρ ≥ 0 of the RKHS penalty `ρ wᵀ K_π w` of the Bellman error. Default 0.1.
    pub rho: f64,
    /// Gibbs sweeps per step and candidate. Default 5.
    pub sweeps: usize,
    /// The most candidates drawn per episode (≥ 1). Default 8.
    pub max_candidates: usize,
    /// `Q̂ᵗ(s, a)` of a pair never tried (finite). Default 1 (optimistic, module docs).
    pub unvisited_value: f64,
    /// λ pinned to 0 and no discard test (the values-only baseline).
    pub values_only: bool,
}

impl TabularSearchParams {
    /// Algorithm 1 with threshold `eps` and the documented defaults.
    pub fn new(eps: f64) -> Self {
        TabularSearchParams {
            tau0: 0.3,
            cooling: 0.95,
            tau_min: 0.005,
            eps,
            lambda_step: 1.0,
            lambda_decay: 0.05,
            rho: 0.1,
            sweeps: 5,
            max_candidates: 8,
            unvisited_value: 1.0,
            values_only: false,
        }
    }

    /// The values-only baseline (λ = 0, no discard test), with the same temperature schedule.
    pub fn values_only() -> Self {
        TabularSearchParams {
            values_only: true,
            max_candidates: 1,
            ..TabularSearchParams::new(0.06)
        }
    }

    /// Sets τ₀.
    pub fn tau0(mut self, tau0: f64) -> Self {
        self.tau0 = tau0;
        self
    }

    /// Sets the cooling factor.
    pub fn cooling(mut self, cooling: f64) -> Self {
        self.cooling = cooling;
        self
    }

    /// Sets the temperature floor ε_τ.
    pub fn tau_min(mut self, tau_min: f64) -> Self {
        self.tau_min = tau_min;
        self
    }

    /// Sets ε.
    pub fn eps(mut self, eps: f64) -> Self {
        self.eps = eps;
        self
    }

    /// Sets the λ step size η₀.
    pub fn lambda_step(mut self, step: f64) -> Self {
        self.lambda_step = step;
        self
    }

    /// Sets the λ step decay κ.
    pub fn lambda_decay(mut self, decay: f64) -> Self {
        self.lambda_decay = decay;
        self
    }

    /// Sets ρ.
    pub fn rho(mut self, rho: f64) -> Self {
        self.rho = rho;
        self
    }

    /// Sets the Gibbs sweeps.
    pub fn sweeps(mut self, sweeps: usize) -> Self {
        self.sweeps = sweeps;
        self
    }

    /// Sets the candidate limit.
    pub fn max_candidates(mut self, n: usize) -> Self {
        self.max_candidates = n;
        self
    }

    /// Sets the value of unvisited pairs.
    pub fn unvisited_value(mut self, value: f64) -> Self {
        self.unvisited_value = value;
        self
    }

    /// Validates every field (see each field's domain).
    pub fn check(self) -> Result<ValidTabularSearchParams, SearchError> {
        let positive = |name, x: f64| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(SearchError::param(name, x, "must be finite and > 0"))
            }
        };
        positive("tau0", self.tau0)?;
        positive("tau_min", self.tau_min)?;
        positive("eps", self.eps)?;
        positive("lambda_step", self.lambda_step)?;
        if self.tau_min > self.tau0 {
            return Err(SearchError::param(
                "tau_min",
                self.tau_min,
                "the temperature floor must not exceed τ₀",
            ));
        }
        if !(self.cooling > 0.0 && self.cooling <= 1.0) {
            return Err(SearchError::param(
                "cooling",
                self.cooling,
                "must lie in (0, 1]",
            ));
        }
        for (name, x) in [("lambda_decay", self.lambda_decay), ("rho", self.rho)] {
            if !(x.is_finite() && x >= 0.0) {
                return Err(SearchError::param(name, x, "must be finite and ≥ 0"));
            }
        }
        if self.max_candidates == 0 {
            return Err(SearchError::param(
                "max_candidates",
                0,
                "must be at least 1",
            ));
        }
        if !self.unvisited_value.is_finite() {
            return Err(SearchError::param(
                "unvisited_value",
                self.unvisited_value,
                "must be finite",
            ));
        }
        Ok(ValidTabularSearchParams(self))
    }
}

/// Checked [`TabularSearchParams`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidTabularSearchParams(TabularSearchParams);

impl ValidTabularSearchParams {
    /// The checked parameters.
    pub fn get(&self) -> &TabularSearchParams {
        &self.0
    }
}

/// The kernel with its graph weights divided by `max_i Σ_j |k(s_i, s_j)|` where that exceeds
/// 1, so that every Gram `K_π` is diagonally dominant with unit diagonal and hence positive
/// semi-definite (Gershgorin), as the RKHS penalty needs (module docs). Errors: a graph the
/// rescaling cannot rebuild (none for a valid graph).
pub fn unit_degree_kernel<S: ActionSimilarity + Clone>(
    kernel: &StateActionKernel<S>,
) -> Result<StateActionKernel<S>, SearchError> {
    let graph = kernel.graph();
    let degree = max_abs_degree(graph);
    if degree <= 1.0 {
        return Ok(kernel.clone());
    }
    let edges: Vec<(u32, u32, f64)> = graph.edges().map(|(i, j, w)| (i, j, w / degree)).collect();
    Ok(StateActionKernel::new(
        Graph::from_edges(graph.num_nodes(), &edges)?,
        kernel.similarity().clone(),
    ))
}

/// `max_i Σ_j |k(s_i, s_j)|`: at most 1 makes every `K_π` diagonally dominant.
fn max_abs_degree(graph: &Graph) -> f64 {
    (0..graph.num_nodes())
        .map(|i| graph.weights(i).iter().map(|w| w.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// The regularised kernel Bellman error of a deterministic non-stationary policy on a
/// tabular model (module docs, "Bellman error").
#[derive(Debug, Clone, PartialEq)]
pub struct TabularBellmanFit {
    /// Mean absolute residual over the observed rows of all steps (0 without any row).
    pub per_transition: f64,
    /// The mean absolute Bellman target `Σ|target| / rows` over the observed rows (0 without
    /// any row).
    pub mean_target: f64,
    /// `Σ|residual| / Σ|target|` over the observed rows: the fraction of the Bellman targets
    /// `r̂ + γ T̂_π V_{t+1}` left unexplained (0 without any row or with all-zero targets).
    pub relative: f64,
    /// The fitted weights `w_t`, `H × n` row-major (`w_t` of step t at `t·n..(t+1)·n`).
    pub weights: Vec<f64>,
    /// Number of observed rows over all steps.
    pub rows: usize,
}

/// The backward sequential L2 Bellman error of `policy` (`H × n` actions, step after step)
/// with the RKHS penalty ρ, over the rows whose action is observed in `transitions` (module
/// docs). `rewards` is `r̂(s, a)`, row-major `n × L`.
///
/// Errors: shapes that disagree with the kernel's `n` states and the model's `L` actions, a
/// policy length that is not a multiple of `n`, an indefinite Gram (use
/// [`unit_degree_kernel`]), or a failure of the fit.
pub fn tabular_bellman_error<S: ActionSimilarity<Action = u32>>(
    kernel: &StateActionKernel<S>,
    transitions: &ActionTransitions,
    rewards: &[f64],
    policy: &[u32],
    gamma: f64,
    regularizer: Regularizer,
    rho: f64,
) -> Result<TabularBellmanFit, SearchError> {
    let n = kernel.graph().num_nodes();
    let labels = transitions.num_actions();
    if transitions.num_states() != n || transitions.num_next() != n {
        return Err(SearchError::len(
            "states of T̂ (rows and successors, the kernel's states)",
            n,
            transitions.num_states(),
        ));
    }
    if rewards.len() != n * labels {
        return Err(SearchError::len(
            "entries of r̂ (states × actions)",
            n * labels,
            rewards.len(),
        ));
    }
    if n == 0 || policy.is_empty() || !policy.len().is_multiple_of(n) {
        return Err(SearchError::len(
            "policy actions (H × states)",
            n,
            policy.len(),
        ));
    }
    if let Some(p) = policy.iter().position(|&a| a as usize >= labels) {
        return Err(SearchError::param(
            "policy",
            p,
            "an action index is out of range",
        ));
    }
    let params = BellmanParams::new()
        .gamma(gamma)
        .norm(BellmanNorm::L2)
        .regularizer(regularizer)
        .rho(rho)
        .check()?;
    let mut fitter = BellmanFitter::new(n, max_abs_degree(kernel.graph()) <= 1.0);
    fitter.fit(kernel, transitions, rewards, policy, &params)
}

/// Above this many states a step's fit goes through rl-core's sparse solver.
const DENSE_FIT_MAX_STATES: usize = 256;

/// The penalties the dense closed form handles.
#[derive(Debug, Clone, Copy)]
enum DensePenalty {
    Rkhs,
    Ridge,
}

/// The dense closed form applies to L2 with a positive RKHS or ridge penalty on small grids.
fn dense_penalty(params: &ValidBellmanParams, n: usize) -> Option<DensePenalty> {
    if n > DENSE_FIT_MAX_STATES || params.norm() != BellmanNorm::L2 || params.rho() == 0.0 {
        return None;
    }
    match params.regularizer() {
        Regularizer::Rkhs => Some(DensePenalty::Rkhs),
        Regularizer::Ridge => Some(DensePenalty::Ridge),
        _ => None,
    }
}

/// Buffers of the backward Bellman fit, reused across candidates.
struct BellmanFitter {
    n: usize,
    /// Whether every `K_π` is known to be PSD (a diagonally dominant kernel), so that the
    /// dense closed form may skip rl-core's PSD check.
    dense: bool,
    v_next: Vec<f64>,
    rows: Vec<usize>,
    targets: Vec<f64>,
    triplets: Vec<(usize, usize, f64)>,
}

impl BellmanFitter {
    fn new(n: usize, dense: bool) -> Self {
        BellmanFitter {
            n,
            dense,
            v_next: vec![0.0; n],
            rows: Vec::with_capacity(n),
            targets: Vec::with_capacity(n),
            triplets: Vec::new(),
        }
    }

    /// The closed form `(AᵀA + ρG) w = Aᵀb` of one step with a dense Cholesky, `A` the
    /// observed rows of `K_π` and `G = K_π` (RKHS) or `I` (ridge): the same minimiser as
    /// rl-core's [`minimize_residual`] (checked in the tests), without its sparse symbolic
    /// analysis, which dominates at the few dozen states of a gridworld. Writes `w` and returns
    /// `Σ|A w − b|`, or `None` if the system is not numerically positive definite (the caller
    /// then falls back on rl-core, which handles singular systems).
    fn dense_fit(
        &mut self,
        gram: &SparseGram,
        penalty: DensePenalty,
        rho: f64,
        w: &mut [f64],
    ) -> Option<f64> {
        let n = self.n;
        let mut m = Mat::<f64>::zeros(n, n);
        let mut rhs = Col::<f64>::zeros(n);
        for (&s, &b) in self.rows.iter().zip(&self.targets) {
            let (cols, values) = gram.row(s);
            for (&j, &kj) in cols.iter().zip(values) {
                rhs[j as usize] += kj * b;
                for (&l, &kl) in cols.iter().zip(values) {
                    m[(j as usize, l as usize)] += kj * kl;
                }
            }
        }
        match penalty {
            DensePenalty::Rkhs => {
                for i in 0..n {
                    let (cols, values) = gram.row(i);
                    for (&j, &k) in cols.iter().zip(values) {
                        m[(i, j as usize)] += rho * k;
                    }
                }
            }
            DensePenalty::Ridge => (0..n).for_each(|i| m[(i, i)] += rho),
        }
        let x = crate::linalg::cholesky_solve(m, rhs.as_mat().to_owned())?;
        for (i, wi) in w.iter_mut().enumerate() {
            *wi = x[(i, 0)];
        }
        if w.iter().any(|x| !x.is_finite()) {
            return None;
        }
        let mut residual = 0.0;
        for (&s, &b) in self.rows.iter().zip(&self.targets) {
            let (cols, values) = gram.row(s);
            let kw: f64 = cols
                .iter()
                .zip(values)
                .map(|(&j, &k)| k * w[j as usize])
                .sum();
            residual += (kw - b).abs();
        }
        Some(residual)
    }

    fn fit<S: ActionSimilarity<Action = u32>>(
        &mut self,
        kernel: &StateActionKernel<S>,
        transitions: &ActionTransitions,
        rewards: &[f64],
        policy: &[u32],
        params: &ValidBellmanParams,
    ) -> Result<TabularBellmanFit, SearchError> {
        let n = self.n;
        let labels = transitions.num_actions();
        let horizon = policy.len() / n;
        let mut weights = vec![0.0; horizon * n];
        self.v_next.iter_mut().for_each(|v| *v = 0.0);
        let (mut abs_sum, mut target_sum, mut total_rows) = (0.0, 0.0, 0usize);
        for t in (0..horizon).rev() {
            let actions = &policy[t * n..(t + 1) * n];
            self.rows.clear();
            self.targets.clear();
            for (s, &a) in actions.iter().enumerate() {
                if transitions.is_observed(s, a as usize) {
                    self.rows.push(s);
                    self.targets.push(
                        rewards[s * labels + a as usize]
                            + params.gamma() * transitions.expected(s, a as usize, &self.v_next),
                    );
                }
            }
            let gram = policy_gram(kernel, actions)?;
            let w_t = &mut weights[t * n..(t + 1) * n];
            if !self.rows.is_empty() {
                let penalty = dense_penalty(params, n).filter(|_| self.dense);
                let residual_abs = match penalty {
                    Some(penalty) => self.dense_fit(&gram, penalty, params.rho(), w_t),
                    None => None,
                };
                let residual_abs = match residual_abs {
                    Some(r) => r,
                    None => {
                        self.triplets.clear();
                        for (r, &s) in self.rows.iter().enumerate() {
                            let (cols, values) = gram.row(s);
                            self.triplets
                                .extend(cols.iter().zip(values).map(|(&j, &k)| (r, j as usize, k)));
                        }
                        let a = SparseMatrix::from_triplets(self.rows.len(), n, &self.triplets)?;
                        let g = SparseMatrix::from(&gram);
                        let fit = minimize_residual(&a, &self.targets, Some(&g), params)?;
                        w_t.copy_from_slice(&fit.weights);
                        fit.residual.iter().map(|r| r.abs()).sum::<f64>()
                    }
                };
                abs_sum += residual_abs;
                target_sum += self.targets.iter().map(|b| b.abs()).sum::<f64>();
                total_rows += self.rows.len();
            }
            gram.apply_into(w_t, &mut self.v_next)?;
        }
        Ok(TabularBellmanFit {
            per_transition: if total_rows == 0 {
                0.0
            } else {
                abs_sum / total_rows as f64
            },
            mean_target: if total_rows == 0 {
                0.0
            } else {
                target_sum / total_rows as f64
            },
            relative: if target_sum > 0.0 {
                abs_sum / target_sum
            } else {
                0.0
            },
            weights,
            rows: total_rows,
        })
    }
}

/// The empirical model of step 4: counts pooled over steps (module docs).
struct EmpiricalModel {
    n: usize,
    labels: usize,
    /// Observed successors and counts of each pair `(s, a)` at `s·L + a`.
    successors: Vec<Vec<(u32, u32)>>,
    visits: Vec<u32>,
    reward_sums: Vec<f64>,
    transitions: ActionTransitions,
    rewards: Vec<f64>,
}

impl EmpiricalModel {
    fn new(n: usize, labels: usize) -> Result<Self, SearchError> {
        Ok(EmpiricalModel {
            n,
            labels,
            successors: vec![Vec::new(); n * labels],
            visits: vec![0; n * labels],
            reward_sums: vec![0.0; n * labels],
            transitions: ActionTransitions::from_counts(n, labels, n, &[])?,
            rewards: vec![0.0; n * labels],
        })
    }

    fn observe(&mut self, s: usize, a: usize, reward: f64, next: usize) {
        let k = s * self.labels + a;
        self.visits[k] += 1;
        self.reward_sums[k] += reward;
        let row = &mut self.successors[k];
        match row.iter_mut().find(|(j, _)| *j as usize == next) {
            Some((_, c)) => *c += 1,
            None => row.push((next as u32, 1)),
        }
    }

    /// Rebuilds `T̂` and `r̂` from the counts.
    fn refresh(&mut self) -> Result<(), SearchError> {
        let mut counts = Vec::new();
        for s in 0..self.n {
            for a in 0..self.labels {
                let k = s * self.labels + a;
                counts.extend(
                    self.successors[k]
                        .iter()
                        .map(|&(j, c)| (s, a, j as usize, f64::from(c))),
                );
                self.rewards[k] = if self.visits[k] == 0 {
                    0.0
                } else {
                    self.reward_sums[k] / f64::from(self.visits[k])
                };
            }
        }
        self.transitions = ActionTransitions::from_counts(self.n, self.labels, self.n, &counts)?;
        Ok(())
    }
}

/// Algorithm 1 on a finite-horizon tabular MDP (module docs), or its values-only baseline.
#[derive(Debug, Clone, PartialEq)]
pub struct TabularMrfSearch {
    params: ValidTabularSearchParams,
}

impl TabularMrfSearch {
    /// A search with checked parameters.
    pub fn new(params: ValidTabularSearchParams) -> Self {
        TabularMrfSearch { params }
    }

    /// The parameters.
    pub fn params(&self) -> &TabularSearchParams {
        self.params.get()
    }

    /// `"mrf-eps-<ε>"`, or `"values-only"` for the baseline.
    pub fn name(&self) -> String {
        let p = self.params.get();
        if p.values_only {
            "values-only".to_string()
        } else {
            format!("mrf-eps-{}", p.eps)
        }
    }

    /// Runs `episodes` episodes of the search on `mdp` with the state kernel `kernel` (one
    /// node per state; rescaled by [`unit_degree_kernel`]), seeded by `seed`, reporting every
    /// episode to `observer` and returning the records.
    ///
    /// Each record has `value` = the exact value of the executed policy from `d₀`
    /// ([`evaluate_policy`]) and `regret` = `V*(d₀) − value` ([`backward_induction`]).
    ///
    /// Errors: a kernel over another number of states, a horizon of 0, and the errors of the
    /// steps (Bellman fits, sampling).
    pub fn run_trial(
        &self,
        mdp: &FiniteMdp,
        kernel: &StateActionKernel<Potts>,
        episodes: usize,
        seed: u64,
        observer: &mut dyn SearchObserver,
    ) -> Result<Vec<EpisodeRecord>, SearchError> {
        let p = self.params.get();
        let (n, labels, horizon, gamma) = (
            mdp.num_states(),
            mdp.num_actions(),
            mdp.horizon(),
            mdp.gamma(),
        );
        if kernel.graph().num_nodes() != n {
            return Err(SearchError::len(
                "kernel graph nodes (one per MDP state)",
                n,
                kernel.graph().num_nodes(),
            ));
        }
        if horizon == 0 {
            return Err(SearchError::param(
                "horizon",
                0,
                "the MDP needs at least one step",
            ));
        }
        let kernel = unit_degree_kernel(kernel)?;
        let optimal = backward_induction(mdp)?;
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let best = dot(optimal.values.v(0), mdp.init());
        let bellman = BellmanParams::new()
            .gamma(gamma)
            .norm(BellmanNorm::L2)
            .regularizer(Regularizer::Rkhs)
            .rho(p.rho)
            .check()?;

        let mut state = SearchState {
            kernel: &kernel,
            actions: (0..labels as u32).collect(),
            n,
            labels,
            horizon,
            gamma,
            model: EmpiricalModel::new(n, labels)?,
            lambda: vec![0.0; horizon * n],
            w: vec![0.0; horizon * n],
            fitter: BellmanFitter::new(n, true),
            q: vec![0.0; n * labels],
            v_hat: vec![0.0; n],
            v_next: vec![0.0; n],
        };
        let mut tau = p.tau0;
        let mut records = Vec::new();
        for k in 0..episodes {
            let mut rng = ChaCha8Rng::seed_from_u64(episode_seed(seed, k as u64));
            // Steps 1–2: draw candidates until one passes the Bellman-error test.
            let (mut candidates, mut discarded) = (0usize, 0usize);
            let mut chosen: Option<(Vec<u32>, Option<f64>)> = None;
            let mut least_bad: Option<(Vec<u32>, f64)> = None;
            while candidates < p.max_candidates {
                candidates += 1;
                let policy = state.sample(tau, p, &mut rng)?;
                if p.values_only {
                    chosen = Some((policy, None));
                    break;
                }
                let error = state.bellman(&policy, &bellman)?.relative;
                if error <= p.eps {
                    chosen = Some((policy, Some(error)));
                    break;
                }
                discarded += 1;
                if least_bad.as_ref().is_none_or(|(_, e)| error < *e) {
                    least_bad = Some((policy, error));
                }
            }
            let kept_least_bad = chosen.is_none();
            let (policy, bellman_error) = match chosen {
                Some(c) => c,
                None => {
                    let (policy, e) = least_bad.expect("at least one candidate was drawn");
                    (policy, Some(e))
                }
            };

            // Step 3: execute, on its own stream.
            let mut exec = ChaCha8Rng::seed_from_u64(episode_seed(seed, k as u64));
            exec.set_stream(1);
            let mut s = draw(mdp.init().iter().copied(), &mut exec);
            let mut ret = 0.0;
            let mut visited = Vec::with_capacity(horizon);
            for t in 0..horizon {
                let a = policy[t * n + s] as usize;
                let r = mdp.reward(s, a);
                let (next, prob) = mdp.successors(s, a);
                let s_next = next[draw(prob.iter().copied(), &mut exec)] as usize;
                ret += r;
                visited.push((s, a, r, s_next));
                s = s_next;
            }

            // Step 4: the model.
            for &(s, a, r, s_next) in &visited {
                state.model.observe(s, a, r, s_next);
            }
            state.model.refresh()?;

            // Step 5: λ by the dual step with the current w, then w by the new fit.
            if !p.values_only {
                let step = p.lambda_step / (1.0 + p.lambda_decay * k as f64);
                let refit = state.bellman(&policy, &bellman)?;
                state.dual_update(&policy, p.eps * refit.mean_target, step)?;
                state.w = refit.weights;
            }

            // The record: the exact value of the executed policy.
            let value = policy_value(mdp, &policy)?;
            let mut record = EpisodeRecord::new(k, ret, horizon, horizon, false);
            record.tau = Some(tau);
            record.candidates = candidates;
            record.discarded = discarded;
            record.kept_least_bad = kept_least_bad;
            record.bellman_error = bellman_error;
            record.lambda_norm = Some(state.lambda.iter().map(|l| l.abs()).sum());
            record.value = Some(value);
            record.regret = Some(best - value);
            observer.executed(
                k,
                ExecutedPolicy::Actions {
                    horizon,
                    states: n,
                    actions: &policy,
                },
            );
            observer.episode(&record);
            records.push(record);

            // Step 6: cooling.
            tau = (p.cooling * tau).max(p.tau_min);
        }
        Ok(records)
    }
}

/// Index drawn from a discrete distribution given by its (non-negative) weights.
/// The exact value `Σ_s d₀(s) V^π_0(s)` from the start distribution of the deterministic
/// non-stationary policy `actions[t * states + s]` (`t < horizon`, the table a
/// [`crate::ExecutedPolicy::Actions`] reports), by [`evaluate_policy`]. Errors: a table of
/// another size than `horizon × states` of `mdp`, an action out of range.
pub fn policy_value(mdp: &FiniteMdp, actions: &[u32]) -> Result<f64, SearchError> {
    let (n, horizon) = (mdp.num_states(), mdp.horizon());
    if actions.len() != horizon * n {
        return Err(SearchError::len(
            "actions (horizon × states)",
            horizon * n,
            actions.len(),
        ));
    }
    let rules = actions
        .chunks(n.max(1))
        .map(|row| DeterministicPolicy::new(mdp.num_actions(), row.to_vec()))
        .collect::<Result<Vec<_>, _>>()?;
    let values = evaluate_policy(mdp, &NonStationaryPolicy::new(rules)?)?;
    Ok(values.v(0).iter().zip(mdp.init()).map(|(v, p)| v * p).sum())
}

fn draw(weights: impl Iterator<Item = f64> + Clone, rng: &mut ChaCha8Rng) -> usize {
    let total: f64 = weights.clone().sum();
    let target = rng.random::<f64>() * total;
    let mut cum = 0.0;
    let mut last = 0;
    for (i, w) in weights.enumerate() {
        cum += w;
        if w > 0.0 {
            last = i;
        }
        if target < cum {
            return i;
        }
    }
    last
}

/// What the search carries from episode to episode, and its buffers.
struct SearchState<'k> {
    kernel: &'k StateActionKernel<Potts>,
    actions: Vec<u32>,
    n: usize,
    labels: usize,
    horizon: usize,
    gamma: f64,
    model: EmpiricalModel,
    /// `λ_t(s)`, `H × n`.
    lambda: Vec<f64>,
    /// `w_t(s)`, `H × n`.
    w: Vec<f64>,
    fitter: BellmanFitter,
    q: Vec<f64>,
    v_hat: Vec<f64>,
    v_next: Vec<f64>,
}

impl SearchState<'_> {
    /// Step 1: `π_{H−1}, …, π_0` drawn backwards from Eq. 2 (module docs).
    fn sample(
        &mut self,
        tau: f64,
        p: &TabularSearchParams,
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<u32>, SearchError> {
        let (n, labels) = (self.n, self.labels);
        let mut policy = vec![0u32; self.horizon * n];
        // Q̂^{t+1}(s′, π_{t+1}(s′)) and K_{π_{t+1}} w_{t+1}; both 0 at t + 1 = H.
        self.v_hat.iter_mut().for_each(|v| *v = 0.0);
        self.v_next.iter_mut().for_each(|v| *v = 0.0);
        let transitions = &self.model.transitions;
        for t in (0..self.horizon).rev() {
            for s in 0..n {
                for a in 0..labels {
                    self.q[s * labels + a] = if transitions.is_observed(s, a) {
                        self.model.rewards[s * labels + a]
                            + self.gamma * transitions.expected(s, a, &self.v_hat)
                    } else {
                        p.unvisited_value
                    };
                }
            }
            let drawn = {
                let mrf = MrfPolicy::new(
                    self.kernel,
                    &self.actions,
                    MrfPolicyInputs {
                        q: &self.q,
                        lambda: &self.lambda[t * n..(t + 1) * n],
                        w: &self.w[t * n..(t + 1) * n],
                        next_values: &self.v_next,
                        transitions,
                        gamma: self.gamma,
                    },
                )?;
                mrf.sample(tau, p.sweeps, rng)?
            };
            for (s, &a) in drawn.iter().enumerate() {
                self.v_hat[s] = self.q[s * labels + a as usize];
            }
            if t > 0 && !p.values_only {
                policy_gram(self.kernel, &drawn)?
                    .apply_into(&self.w[t * n..(t + 1) * n], &mut self.v_next)?;
            }
            policy[t * n..(t + 1) * n].copy_from_slice(&drawn);
        }
        Ok(policy)
    }

    /// Step 2's score of a candidate on the current model.
    fn bellman(
        &mut self,
        policy: &[u32],
        params: &ValidBellmanParams,
    ) -> Result<TabularBellmanFit, SearchError> {
        self.fitter.fit(
            self.kernel,
            &self.model.transitions,
            &self.model.rewards,
            policy,
            params,
        )
    }

    /// Step 5's λ update: the Bellman residual of the executed policy with the current w at
    /// the observed rows, 0 elsewhere, through the proximal dual step.
    fn dual_update(&mut self, policy: &[u32], eps: f64, step: f64) -> Result<(), SearchError> {
        let (n, labels) = (self.n, self.labels);
        let transitions = &self.model.transitions;
        let mut k_w = vec![0.0; n];
        let mut gradient = vec![0.0; n];
        self.v_next.iter_mut().for_each(|v| *v = 0.0);
        for t in (0..self.horizon).rev() {
            let actions = &policy[t * n..(t + 1) * n];
            let gram = policy_gram(self.kernel, actions)?;
            gram.apply_into(&self.w[t * n..(t + 1) * n], &mut k_w)?;
            for (s, &a) in actions.iter().enumerate() {
                let a = a as usize;
                gradient[s] = if transitions.is_observed(s, a) {
                    k_w[s]
                        - self.gamma * transitions.expected(s, a, &self.v_next)
                        - self.model.rewards[s * labels + a]
                } else {
                    0.0
                };
            }
            dual_step(&mut self.lambda[t * n..(t + 1) * n], &gradient, eps, step)?;
            self.v_next.copy_from_slice(&k_w);
        }
        Ok(())
    }
}
