//! AL-MRF, the apprenticeship-learning Markov field policy of the paper's Eq. 3 (§4), learned by
//! maximum likelihood of the expert's policy, planned with Algorithm 2 ([`crate::plan`]).
//!
//! # The model (Eq. 3 in pairwise form, docs/design.md §3)
//!
//! At step `t`, with the next-step policy `π′ = π_{t+1}` fixed, the policy of the layer's states
//! is the pairwise MRF
//!
//! ```text
//! log P(π_t | π′) = Σ_i u_i(a_i) + Σ_{i<j} p_ij(a_i, a_j) − log Z
//! u_i(a)     = Q_θᵗ(s_i, a) + μ Σ_{s′,s″} T(s_i,a,s′) T(s_i,a,s″) K_{π′}(s′,s″)
//! p_ij(a, b) = λ K((s_i,a),(s_j,b)) + μ Σ_{s′,s″} T(s_i,a,s′) T(s_j,b,s″) K_{π′}(s′,s″)
//! ```
//!
//! with `K((s,a),(s′,b)) = k(s,s′)·κ(a,b)` (the layer graph's weights, `k(s,s) = 1`; κ is Potts
//! `[a = b]` unless the layer has an action table, [`crate::Layer::with_action_kernel`]) and
//! `K_{π′}(s′,s″) = K((s′,π′(s′)),(s″,π′(s″)))` on the next layer's graph. The `i = j` part of
//! the μ term depends on `a_i` alone and is a unary term. `Q_θᵗ(s,a) = θ·Φᵗ(s,a)` with the
//! feature expectations `Φᵗ` of [`LayeredMdp::feature_expectations`] under `π_{t+1:H}`, so the
//! score is linear in `w = (θ, λ, μ)` ([`StepMrf`]). The paper writes `μ = γλξ`; we
//! parametrise by μ itself, because the score is linear in μ but not in ξ (with every state
//! labelled the log-likelihood is then concave in `w`).
//!
//! **Edge set** (the paper's §4.4): the layer's state-graph edges (`k ≠ 0`), plus the pairs
//! whose possible successors (under any actions) are equal or neighbours in the next layer's
//! graph. A pair whose tables all vanish under the current π′ is left out (it does not change
//! the distribution).
//!
//! **Switches** (the paper's Table 1): `future = false` is γ = 0 — the unary is `θ·φ(s, a)`
//! (the reward, no look-ahead) and there is no μ: an associative Markov network trained by
//! likelihood (a CRF); `lambda = false` removes every pairwise term (λ = 0 ⇒ μ = 0): a
//! per-state Boltzmann model over the hard Q-values (with `future`), or multinomial logistic
//! regression on φ (without). Each switch removes exactly its parameters from `w`.
//!
//! **Parametrisations.** [`Parametrisation::Simplified`] (the paper's default): one θ ∈ R^d,
//! one λ, one μ shared by all steps and pairs; `w = (θ, λ, μ)` in this order, omitting what the
//! switches remove. [`Parametrisation::General`] (§4.4, for small problems): a θ block per
//! (layer, state), a λ_ij per (layer, state-graph edge), a μ_ij per (layer, pair of the edge
//! set, `i = j` included); `w` = all θ blocks (layer-major, state-minor), then all λ's, then all
//! μ's, each list in lexicographic pair order. The general model is tied to the shape of the MDP
//! it was learned on (same states and edge sets, checked).
//!
//! # Learning
//!
//! Data are `(MDP, expert labels)` pairs; several MDPs (the grasp's training views) add their
//! log-likelihoods with one shared `w` (simplified parametrisation). The objective, minimised
//! with L-BFGS by [`crate::fit()`], is
//! `J(w) = −Σ_data weight · Σ_{t ∈ layers} log P(π_t^E | π′) + ½ Σ_p l2_p w_p²`.
//!
//! - **Every state labelled** (the grasp): `π′` is the expert's policy, each contributing
//!   layer is one [`StepMrf`] over all its states, and `J` is convex: one fit.
//! - **Partial labels** (the gridworld's demonstrated states, docs/design.md §5 "Gridworlds"): the
//!   StepMrf of layer `t` is over the labelled states of layer `t` and the edges among them
//!   (unlabelled states are not marginalised, which keeps each fit concave). `π′` at the
//!   unlabelled states of later layers is unknown; we take it from Algorithm 2 under the current
//!   parameters, with the labelled states clamped to the expert's actions (the conditional MAP).
//!   Round 0 uses the greedy policy of θ = 0 there (every Q-value is 0; ties go to the smaller
//!   label, so action 0). Then fit and plan alternate for at most
//!   [`AlMrfParams::rounds`] rounds, stopping early when π′ no longer changes. This alternation
//!   is coordinate ascent on (w, π′) — each fit is concave in w, but the joint problem is not,
//!   so the result can depend on the start. [`LearnReport`] records the rounds and how many
//!   unlabelled states changed action in each.
//!
//! # Proposition 1, our reading
//!
//! At step `t` with `π′` fixed, for coefficient vectors `c` over the layer's states, let
//!
//! ```text
//! BE_c(π) = cᵀ (K_π + γ² T_π K_{π′} T_πᵀ) c − 2 cᵀ R_π + ρ ‖c‖²,
//! (K_π)_ij = K((s_i,π(s_i)),(s_j,π(s_j))),  (T_π K_{π′} T_πᵀ)_ij = Σ_{s′,s″} T(s_i,π(s_i),s′) T(s_j,π(s_j),s″) K_{π′}(s′,s″),
//! R_π[i] = R(s_i, π(s_i)).
//! ```
//!
//! It is the squared RKHS norm of the embedded Bellman residual
//! `Σ_i c_i [φ_K(s_i,π(s_i)) − γ E_{s′} φ_K(s′,π′(s′))]` (the cross term vanishes because the
//! kernel relates no states of different steps), minus the reward alignment `2cᵀR_π`, plus a
//! ridge `ρ‖c‖²`. It is linear in `(K_π, T_π K_{π′} T_πᵀ, R_π)`, so any distribution `P` over
//! step-`t` policies with `E_P[K_π] = E_E[K_π]`, `E_P[T_π K_{π′} T_πᵀ] = E_E[T_π K_{π′} T_πᵀ]`
//! and `E_P[R_π] = E_E[R_π]` has `min_c E_P[BE_c(π)] = min_c E_E[BE_c(π)]`: the expert's
//! minimum Bellman error. The maximum-likelihood model of the general parametrisation matches
//! exactly these moments (the gradient of the log-likelihood is "expert statistics minus model
//! statistics": λ_ij's statistic is `(K_π)_ij`, μ_ij's is `(T_π K_{π′} T_πᵀ)_ij`, and the
//! per-state θ blocks pin each state's action marginal when `Φ` separates actions, hence
//! `E[R_π]`), so it is the maximum-entropy distribution with the expert's Bellman error.
//! `tests/proposition1.rs` checks this numerically.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::error::{ApprenticeError, Result};
use crate::fit::{FitParams, FitProblem, ValidFitParams, fit};
use crate::layered::{ExpertLabels, LayeredMdp, dot};
use crate::likelihood::{LikelihoodParams, ValidLikelihoodParams};
use crate::plan::{Plan, PlannedStep, map_labelling, plan_layers, sample_labelling};
use crate::step::{StepMrf, StepMrfBuilder};

/// How the parameters are shared (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Parametrisation {
    /// One θ (d), one λ, one μ for all steps and pairs: the paper's default.
    #[default]
    Simplified,
    /// θ per (layer, state), λ_ij and μ_ij per (layer, pair), §4.4: meant for small problems.
    General,
}

/// Hyper-parameters of [`AlMrf::learn`], unchecked; [`AlMrfParams::check`] validates them.
///
/// Defaults ([`AlMrfParams::al_mrf`]): both switches on, the simplified parametrisation,
/// `l2_theta = l2_lambda = l2_mu = 1e-2` (a weak ridge that keeps the optimum finite when the
/// expert's statistics lie on the boundary, e.g. one action everywhere), the default likelihood
/// and fit parameters, every layer contributing, 3 rounds.
#[derive(Debug, Clone)]
pub struct AlMrfParams {
    future: bool,
    lambda: bool,
    parametrisation: Parametrisation,
    l2_theta: f64,
    l2_lambda: f64,
    l2_mu: f64,
    likelihood: LikelihoodParams,
    fit: FitParams,
    layers: Option<Vec<usize>>,
    rounds: usize,
    independent: Vec<usize>,
}

impl Default for AlMrfParams {
    fn default() -> Self {
        AlMrfParams {
            future: true,
            lambda: true,
            parametrisation: Parametrisation::Simplified,
            l2_theta: 1e-2,
            l2_lambda: 1e-2,
            l2_mu: 1e-2,
            likelihood: LikelihoodParams::new(),
            fit: FitParams::new(),
            layers: None,
            rounds: 3,
            independent: Vec::new(),
        }
    }
}

impl AlMrfParams {
    /// The defaults (= [`AlMrfParams::al_mrf`]).
    pub fn new() -> Self {
        Self::default()
    }

    /// AL-MRF with both switches on (Eq. 3).
    pub fn al_mrf() -> Self {
        Self::default()
    }

    /// The associative Markov network of Table 1: γ = 0 (`future = false`).
    pub fn amn() -> Self {
        Self::default().future(false)
    }

    /// Logistic regression of Table 1: γ = 0, λ = 0.
    pub fn logistic() -> Self {
        Self::default().future(false).lambda(false)
    }

    /// The ablation "AL-MRF, λ = 0": hard-Q Boltzmann steps without pairwise terms.
    pub fn no_lambda() -> Self {
        Self::default().lambda(false)
    }

    /// The γ switch: `false` makes the unary `θ·φ` alone and removes μ.
    pub fn future(mut self, on: bool) -> Self {
        self.future = on;
        self
    }

    /// The λ switch: `false` removes every pairwise term (λ = 0 ⇒ μ = 0).
    pub fn lambda(mut self, on: bool) -> Self {
        self.lambda = on;
        self
    }

    /// The parametrisation.
    pub fn parametrisation(mut self, p: Parametrisation) -> Self {
        self.parametrisation = p;
        self
    }

    /// L2 weight on the θ entries (≥ 0).
    pub fn l2_theta(mut self, v: f64) -> Self {
        self.l2_theta = v;
        self
    }

    /// L2 weight on the λ entries (≥ 0).
    pub fn l2_lambda(mut self, v: f64) -> Self {
        self.l2_lambda = v;
        self
    }

    /// L2 weight on the μ entries (≥ 0).
    pub fn l2_mu(mut self, v: f64) -> Self {
        self.l2_mu = v;
        self
    }

    /// How the log-likelihood is evaluated (exact per component, or its approximations).
    pub fn likelihood(mut self, p: LikelihoodParams) -> Self {
        self.likelihood = p;
        self
    }

    /// The optimiser's parameters.
    pub fn fit(mut self, p: FitParams) -> Self {
        self.fit = p;
        self
    }

    /// Which layers contribute likelihood terms (`None`: all). AMN and logistic regression
    /// learn the grasp's R1 at `t = 1` only.
    pub fn layers(mut self, layers: Option<Vec<usize>>) -> Self {
        self.layers = layers;
        self
    }

    /// Layers whose states are independent draws of one state rather than distinct states
    /// (default none): their step MRF gets no pairwise terms, only the unaries (including the
    /// `i = j` part of the μ term). The grasp's training MDP has one start state per
    /// demonstration — k observations of the one start state — and without this, two copies
    /// reaching the same points would be coupled by μ, a term that does not exist at test time
    /// (one start state).
    pub fn independent_layers(mut self, layers: Vec<usize>) -> Self {
        self.independent = layers;
        self
    }

    /// Partial labels: the most fit ↔ plan alternations (≥ 1).
    pub fn rounds(mut self, n: usize) -> Self {
        self.rounds = n;
        self
    }

    /// Validates: finite non-negative L2 weights, at least one round, the nested parameters,
    /// distinct layer indices (their range is checked against the data).
    pub fn check(self) -> Result<ValidAlMrfParams> {
        for (name, v) in [
            ("l2_theta", self.l2_theta),
            ("l2_lambda", self.l2_lambda),
            ("l2_mu", self.l2_mu),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ApprenticeError::param(name, v, "must be finite and ≥ 0"));
            }
        }
        if self.rounds == 0 {
            return Err(ApprenticeError::param("rounds", 0, "at least one round"));
        }
        if let Some(layers) = &self.layers {
            if layers.is_empty() {
                return Err(ApprenticeError::param(
                    "layers",
                    "[]",
                    "at least one contributing layer (or None for all)",
                ));
            }
            let mut sorted = layers.clone();
            sorted.sort_unstable();
            if sorted.windows(2).any(|w| w[0] == w[1]) {
                return Err(ApprenticeError::param(
                    "layers",
                    format!("{layers:?}"),
                    "a layer is listed twice",
                ));
            }
        }
        let likelihood = self.likelihood.clone().check()?;
        let fit = self.fit.clone().check()?;
        Ok(ValidAlMrfParams {
            params: self,
            likelihood,
            fit,
        })
    }
}

/// Checked [`AlMrfParams`].
#[derive(Debug, Clone)]
pub struct ValidAlMrfParams {
    params: AlMrfParams,
    likelihood: ValidLikelihoodParams,
    fit: ValidFitParams,
}

impl ValidAlMrfParams {
    /// The γ switch.
    pub fn future(&self) -> bool {
        self.params.future
    }

    /// The λ switch.
    pub fn lambda(&self) -> bool {
        self.params.lambda
    }

    /// The parametrisation.
    pub fn parametrisation(&self) -> Parametrisation {
        self.params.parametrisation
    }

    /// The contributing layers (`None`: all).
    pub fn layers(&self) -> Option<&[usize]> {
        self.params.layers.as_deref()
    }

    /// The most fit ↔ plan rounds.
    pub fn rounds(&self) -> usize {
        self.params.rounds
    }

    /// The checked likelihood parameters.
    pub fn likelihood(&self) -> &ValidLikelihoodParams {
        &self.likelihood
    }

    /// The checked fit parameters.
    pub fn fit(&self) -> &ValidFitParams {
        &self.fit
    }

    /// The L2 weights `(θ, λ, μ)`.
    pub fn l2(&self) -> (f64, f64, f64) {
        (
            self.params.l2_theta,
            self.params.l2_lambda,
            self.params.l2_mu,
        )
    }
}

/// What [`AlMrf::learn`] did (the last fit's numbers, the rounds of the alternation).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnReport {
    /// The last fit's objective `J(w)` (module docs).
    pub objective: f64,
    /// L-BFGS iterations of the last fit.
    pub iterations: u64,
    /// L-BFGS iterations over all rounds.
    pub total_iterations: u64,
    /// Whether the last fit met its gradient tolerance.
    pub converged: bool,
    /// The last fit's termination reason, printed.
    pub termination: String,
    /// Components whose log-partition was exact (last fit, at the optimum).
    pub exact_components: usize,
    /// Components evaluated by pseudo-likelihood.
    pub pseudo_likelihood_components: usize,
    /// Components evaluated by mean field.
    pub mean_field_components: usize,
    /// The largest component (nodes).
    pub largest_component: usize,
    /// Wall-clock seconds of the whole learning (fits and plans).
    pub seconds: f64,
    /// Fits run (1 with every state labelled, or when π′ does not matter).
    pub rounds: usize,
    /// With re-planning (partial labels at later layers, γ on): after each fit, how many
    /// unlabelled states of layers `1..H` changed action when π′ was re-planned under the new
    /// weights. Empty without re-planning.
    pub policy_changes: Vec<usize>,
    /// `true` if the last re-plan changed nothing, or nothing needed re-planning; `false` if the
    /// round limit came first (the weights are then those fitted under the π′ before the last
    /// re-plan).
    pub settled: bool,
    /// Nodes (labelled states) per layer in the likelihood, summed over the data.
    pub nodes_per_layer: Vec<usize>,
}

/// The index layout of [`Parametrisation::General`] (module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct GeneralLayout {
    /// States per layer (the shape the model is tied to).
    states: Vec<usize>,
    /// Start of each layer's θ blocks.
    theta_off: Vec<usize>,
    /// λ pairs `(i, j)`, `i < j`, per layer (state-graph edges).
    lambda_pairs: Vec<Vec<(u32, u32)>>,
    lambda_off: Vec<usize>,
    /// μ pairs `(i, j)`, `i ≤ j`, per layer.
    mu_pairs: Vec<Vec<(u32, u32)>>,
    mu_off: Vec<usize>,
    len: usize,
}

/// Where a step's terms read their parameters.
#[derive(Clone, Copy)]
enum Index<'a> {
    /// One θ block at offset `theta`, one λ, one μ.
    Shared {
        n: usize,
        theta: usize,
        lambda: Option<u32>,
        mu: Option<u32>,
    },
    /// Per (layer, state) and (layer, pair).
    General(&'a GeneralLayout, usize),
}

impl Index<'_> {
    fn n_params(&self) -> usize {
        match self {
            Index::Shared { n, .. } => *n,
            Index::General(g, _) => g.len,
        }
    }

    fn theta(&self, t: usize, s: usize) -> usize {
        match self {
            Index::Shared { theta, .. } => *theta,
            Index::General(g, d) => g.theta_off[t] + s * d,
        }
    }

    fn lambda(&self, t: usize, i: u32, j: u32) -> Option<u32> {
        match self {
            Index::Shared { lambda, .. } => *lambda,
            Index::General(g, _) => {
                let k = g.lambda_pairs.get(t)?.binary_search(&(i, j)).ok()?;
                Some((g.lambda_off[t] + k) as u32)
            }
        }
    }

    fn mu(&self, t: usize, i: u32, j: u32) -> Option<u32> {
        match self {
            Index::Shared { mu, .. } => *mu,
            Index::General(g, _) => {
                let k = g.mu_pairs.get(t)?.binary_search(&(i, j)).ok()?;
                Some((g.mu_off[t] + k) as u32)
            }
        }
    }
}

/// The π′-independent pair structure of one layer (module docs, "Edge set").
struct LayerPairs {
    /// `(i, j, k_ij)`, `i < j`: the state graph.
    graph: Vec<(u32, u32, f64)>,
    /// `(i, j)`, `i < j`: pairs whose possible successors are equal or neighbours.
    mu: Vec<(u32, u32)>,
    /// States with at least one possible successor (their `i = j` μ term).
    has_successor: Vec<bool>,
}

fn layer_pairs(mdp: &LayeredMdp, t: usize, with_mu: bool) -> LayerPairs {
    let layer = mdp.layer(t);
    let n = layer.num_states();
    let graph: Vec<(u32, u32, f64)> = layer.graph().edges().collect();
    let mut has_successor = vec![false; n];
    let mut mu = Vec::new();
    if with_mu && t + 1 < mdp.horizon() {
        let next = mdp.layer(t + 1);
        let n2 = next.num_states();
        // Reach sets R_i (possible successors under any action) and their inverse.
        let offs = layer.label_offsets();
        let mut reach: Vec<Vec<u32>> = Vec::with_capacity(n);
        let mut preds: Vec<Vec<u32>> = vec![Vec::new(); n2];
        for i in 0..n {
            let mut r: Vec<u32> = Vec::new();
            for row in offs[i]..offs[i + 1] {
                let (to, p) = layer.successors(row);
                r.extend(to.iter().zip(p).filter(|(_, p)| **p > 0.0).map(|(s, _)| *s));
            }
            r.sort_unstable();
            r.dedup();
            has_successor[i] = !r.is_empty();
            for &s in &r {
                preds[s as usize].push(i as u32);
            }
            reach.push(r);
        }
        let mut mark = vec![u32::MAX; n];
        let g2 = next.graph();
        let mut cand = Vec::new();
        for i in 0..n {
            cand.clear();
            for &s in &reach[i] {
                let around = std::iter::once(s).chain(g2.neighbors(s as usize).iter().copied());
                for s2 in around {
                    for &j in &preds[s2 as usize] {
                        if j as usize > i && mark[j as usize] != i as u32 {
                            mark[j as usize] = i as u32;
                            cand.push(j);
                        }
                    }
                }
            }
            cand.sort_unstable();
            mu.extend(cand.iter().map(|&j| (i as u32, j)));
        }
    }
    LayerPairs {
        graph,
        mu,
        has_successor,
    }
}

fn general_layout(mdp: &LayeredMdp, future: bool, lambda: bool) -> GeneralLayout {
    let h = mdp.horizon();
    let d = mdp.dim();
    let states: Vec<usize> = mdp.layers().iter().map(|l| l.num_states()).collect();
    let mut len = 0;
    let mut theta_off = Vec::with_capacity(h);
    for &n in &states {
        theta_off.push(len);
        len += n * d;
    }
    let pairs: Vec<LayerPairs> = (0..h)
        .map(|t| layer_pairs(mdp, t, future && lambda))
        .collect();
    let mut lambda_pairs = Vec::with_capacity(h);
    let mut lambda_off = Vec::with_capacity(h);
    for p in &pairs {
        lambda_off.push(len);
        let list: Vec<(u32, u32)> = if lambda {
            p.graph.iter().map(|&(i, j, _)| (i, j)).collect()
        } else {
            Vec::new()
        };
        len += list.len();
        lambda_pairs.push(list);
    }
    let mut mu_pairs = Vec::with_capacity(h);
    let mut mu_off = Vec::with_capacity(h);
    for p in &pairs {
        mu_off.push(len);
        let mut list: Vec<(u32, u32)> = Vec::new();
        if future && lambda {
            list.extend(
                p.has_successor
                    .iter()
                    .enumerate()
                    .filter(|(_, h)| **h)
                    .map(|(i, _)| (i as u32, i as u32)),
            );
            list.extend_from_slice(&p.mu);
            list.sort_unstable();
        }
        len += list.len();
        mu_pairs.push(list);
    }
    GeneralLayout {
        states,
        theta_off,
        lambda_pairs,
        lambda_off,
        mu_pairs,
        mu_off,
        len,
    }
}

/// Scratch for the μ tables: the dense row `K_{π′} v_{(i,a)}` over the next layer.
struct MuScratch {
    dense: Vec<f64>,
    touched: Vec<u32>,
}

impl MuScratch {
    fn new(n_next: usize) -> Self {
        MuScratch {
            dense: vec![0.0; n_next],
            touched: Vec::new(),
        }
    }

    /// Scatters `g = K_{π′} v_r`, `v_r = Σ_{s′} T(r, s′) δ_{s′}`, of row `r` of layer `t`.
    fn scatter(&mut self, mdp: &LayeredMdp, t: usize, r: usize, next_pi: &[u32]) {
        let g2 = mdp.layer(t + 1).graph();
        let (to, p) = mdp.layer(t).successors(r);
        for (&s, &pr) in to.iter().zip(p) {
            if pr == 0.0 {
                continue;
            }
            let l2 = mdp.layer(t + 1);
            let a = next_pi[s as usize] as usize;
            // K_{π′}(s′, s″) = k(s′, s″)·κ(π′(s′), π′(s″)), k(s′, s′) = 1.
            let diag = l2.action_similarity(a, a);
            if diag != 0.0 {
                self.add(s, pr * diag);
            }
            for (&s2, &k) in g2.neighbors(s as usize).iter().zip(g2.weights(s as usize)) {
                let kk = k * l2.action_similarity(next_pi[s2 as usize] as usize, a);
                if kk != 0.0 {
                    self.add(s2, pr * kk);
                }
            }
        }
    }

    fn add(&mut self, s: u32, v: f64) {
        if self.dense[s as usize] == 0.0 {
            self.touched.push(s);
        }
        self.dense[s as usize] += v;
        // A sum that cancels to exactly 0 would be pushed twice: harmless (cleared twice).
    }

    /// `Σ_{s″} T(r, s″) g(s″)` for row `r` of layer `t`.
    fn read(&self, mdp: &LayeredMdp, t: usize, r: usize) -> f64 {
        let (to, p) = mdp.layer(t).successors(r);
        to.iter()
            .zip(p)
            .map(|(&s, &pr)| pr * self.dense[s as usize])
            .sum()
    }

    fn clear(&mut self) {
        for &s in &self.touched {
            self.dense[s as usize] = 0.0;
        }
        self.touched.clear();
    }
}

/// The learned model (module docs): its switches, parametrisation and weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlMrf {
    dim: usize,
    future: bool,
    lambda_on: bool,
    parametrisation: Parametrisation,
    layout: Option<GeneralLayout>,
    w: Vec<f64>,
    report: LearnReport,
    /// [`AlMrfParams::independent_layers`].
    #[serde(default)]
    independent: Vec<usize>,
}

impl AlMrf {
    /// Learns from `(MDP, expert labels)` pairs (module docs, "Learning"), each weighted 1.
    /// Errors: no data or no labelled state in a contributing layer of any datum, labels that
    /// do not fit their MDP, MDPs of different feature dimensions, a contributing layer out of
    /// range, general parametrisation over MDPs of different shapes, and the fit's errors.
    pub fn learn(
        data: &[(&LayeredMdp, &ExpertLabels)],
        params: &ValidAlMrfParams,
    ) -> Result<AlMrf> {
        let weighted: Vec<(&LayeredMdp, &ExpertLabels, f64)> =
            data.iter().map(|&(m, l)| (m, l, 1.0)).collect();
        Self::learn_weighted(&weighted, params)
    }

    /// [`AlMrf::learn`] with a weight per datum (finite, > 0): `J` sums `weight · log P`.
    /// A distribution over labellings is learned from exactly by giving each labelling its
    /// probability (the Proposition 1 test).
    pub fn learn_weighted(
        data: &[(&LayeredMdp, &ExpertLabels, f64)],
        params: &ValidAlMrfParams,
    ) -> Result<AlMrf> {
        let start = Instant::now();
        let Some(&(first, _, _)) = data.first() else {
            return Err(ApprenticeError::NoData("no demonstrations".into()));
        };
        let d = first.dim();
        for (k, &(mdp, labels, weight)) in data.iter().enumerate() {
            labels.check(mdp)?;
            if mdp.dim() != d {
                return Err(ApprenticeError::len(
                    format!("reward features of datum {k}"),
                    d,
                    mdp.dim(),
                ));
            }
            if !(weight.is_finite() && weight > 0.0) {
                return Err(ApprenticeError::param(
                    "weight",
                    weight,
                    format!("datum {k}: must be finite and > 0"),
                ));
            }
            if let Some(layers) = params.layers()
                && let Some(&t) = layers.iter().find(|&&t| t >= mdp.horizon())
            {
                return Err(ApprenticeError::range(
                    "contributing layer",
                    t,
                    mdp.horizon(),
                    format!("datum {k}"),
                ));
            }
        }
        let (future, lambda_on) = (params.future(), params.lambda());
        let layout = match params.parametrisation() {
            Parametrisation::Simplified => None,
            Parametrisation::General => {
                let g = general_layout(first, future, lambda_on);
                for (k, &(mdp, _, _)) in data.iter().enumerate().skip(1) {
                    if general_layout(mdp, future, lambda_on) != g {
                        return Err(ApprenticeError::param(
                            "data",
                            k,
                            "the general parametrisation needs MDPs of one shape (states and edge sets)",
                        ));
                    }
                }
                Some(g)
            }
        };
        let n_params = match &layout {
            Some(g) => g.len,
            None => d + usize::from(lambda_on) + usize::from(lambda_on && future),
        };
        let mut model = AlMrf {
            dim: d,
            future,
            lambda_on,
            parametrisation: params.parametrisation(),
            layout,
            w: vec![0.0; n_params],
            report: LearnReport::default(),
            independent: params.params.independent.clone(),
        };
        let l2 = model.l2_vector(params);

        // π′ everywhere: the expert where labelled, action 0 (θ = 0's greedy policy) elsewhere.
        let mut policies: Vec<Vec<Vec<u32>>> = data
            .iter()
            .map(|(_, labels, _)| merge(labels, None))
            .collect();
        let unlabelled_later = data
            .iter()
            .any(|(_, l, _)| l.labels.iter().skip(1).flatten().any(Option::is_none));
        let replan = unlabelled_later && future;

        let mut report = LearnReport::default();
        let h_max = data.iter().map(|(m, _, _)| m.horizon()).max().unwrap_or(0);
        for round in 0..params.rounds() {
            let mut steps: Vec<StepMrf> = Vec::new();
            let mut xs: Vec<Vec<u32>> = Vec::new();
            let mut weights: Vec<f64> = Vec::new();
            let mut nodes_per_layer = vec![0usize; h_max];
            for (k, &(mdp, labels, weight)) in data.iter().enumerate() {
                let phi = if future {
                    Some(mdp.feature_expectations(&policies[k])?)
                } else {
                    None
                };
                for t in 0..mdp.horizon() {
                    if params.layers().is_some_and(|ls| !ls.contains(&t)) {
                        continue;
                    }
                    let (nodes, x): (Vec<u32>, Vec<u32>) = labels.labels[t]
                        .iter()
                        .enumerate()
                        .filter_map(|(s, a)| a.map(|a| (s as u32, a)))
                        .unzip();
                    if nodes.is_empty() {
                        continue;
                    }
                    nodes_per_layer[t] += nodes.len();
                    let feats: &[f64] = match &phi {
                        Some(p) => &p[t],
                        None => mdp.layer(t).features(),
                    };
                    let next = policies[k].get(t + 1).map(Vec::as_slice);
                    steps.push(model.build_step(mdp, t, feats, d, model.index(), next, &nodes)?);
                    xs.push(x);
                    weights.push(weight);
                }
            }
            if steps.is_empty() {
                return Err(ApprenticeError::NoData(
                    "no labelled state in any contributing layer".into(),
                ));
            }
            let problems: Vec<FitProblem<'_>> = steps
                .iter()
                .zip(&xs)
                .zip(&weights)
                .map(|((mrf, labels), &weight)| FitProblem {
                    mrf,
                    labels,
                    weight,
                })
                .collect();
            let res = fit(&problems, &model.w, &l2, params.likelihood(), params.fit())?;
            model.w = res.w;
            report.objective = res.objective;
            report.iterations = res.iterations;
            report.total_iterations += res.iterations;
            report.converged = res.converged;
            report.termination = res.termination;
            report.exact_components = res.report.exact;
            report.pseudo_likelihood_components = res.report.pseudo_likelihood;
            report.mean_field_components = res.report.mean_field;
            report.largest_component = res.report.largest;
            report.rounds = round + 1;
            report.nodes_per_layer = nodes_per_layer;
            if !replan {
                report.settled = true;
                break;
            }
            let mut changes = 0;
            let mut new_policies = Vec::with_capacity(data.len());
            for (k, &(mdp, labels, _)) in data.iter().enumerate() {
                let plan = model.plan_clamped(mdp, Some(labels))?;
                let merged = merge(labels, Some(&plan.policy));
                changes += merged
                    .iter()
                    .zip(&policies[k])
                    .skip(1)
                    .map(|(a, b)| a.iter().zip(b).filter(|(x, y)| x != y).count())
                    .sum::<usize>();
                new_policies.push(merged);
            }
            report.policy_changes.push(changes);
            policies = new_policies;
            if changes == 0 {
                report.settled = true;
                break;
            }
        }
        report.seconds = start.elapsed().as_secs_f64();
        model.report = report;
        Ok(model)
    }

    /// A simplified-parametrisation model with the given weights `w = (θ, λ, μ)` (omitting what
    /// the switches of `params` remove) over `dim` reward features. Errors: the general
    /// parametrisation, a wrong length, a non-finite weight.
    pub fn from_weights(dim: usize, params: &ValidAlMrfParams, w: Vec<f64>) -> Result<AlMrf> {
        if params.parametrisation() != Parametrisation::Simplified {
            return Err(ApprenticeError::param(
                "parametrisation",
                "General",
                "from_weights builds simplified models only (a general one is tied to its MDP)",
            ));
        }
        let (future, lambda_on) = (params.future(), params.lambda());
        let n = dim + usize::from(lambda_on) + usize::from(lambda_on && future);
        if w.len() != n {
            return Err(ApprenticeError::len("weights (θ, λ, μ)", n, w.len()));
        }
        if let Some(k) = w.iter().position(|v| !v.is_finite()) {
            return Err(ApprenticeError::NonFinite {
                what: "weight",
                at: format!("w[{k}]"),
                value: w[k],
            });
        }
        Ok(AlMrf {
            dim,
            future,
            lambda_on,
            parametrisation: Parametrisation::Simplified,
            layout: None,
            w,
            report: LearnReport::default(),
            independent: params.params.independent.clone(),
        })
    }

    /// The same model (switches, parametrisation, layout, report) with other weights, in the
    /// layout of [`AlMrf::weights`]. Errors: a wrong length, a non-finite weight.
    pub fn with_weights(&self, w: Vec<f64>) -> Result<AlMrf> {
        if w.len() != self.w.len() {
            return Err(ApprenticeError::len("weights", self.w.len(), w.len()));
        }
        if let Some(k) = w.iter().position(|v| !v.is_finite()) {
            return Err(ApprenticeError::NonFinite {
                what: "weight",
                at: format!("w[{k}]"),
                value: w[k],
            });
        }
        Ok(AlMrf { w, ..self.clone() })
    }

    /// θ: the reward weights (simplified), or all per-(layer, state) blocks (general).
    pub fn theta(&self) -> &[f64] {
        match &self.layout {
            None => &self.w[..self.dim],
            Some(g) => &self.w[..g.lambda_off.first().copied().unwrap_or(g.len)],
        }
    }

    /// λ (simplified; 0 when switched off). For the general parametrisation, the mean of the
    /// λ_ij (0 if there are none).
    pub fn lambda(&self) -> f64 {
        match &self.layout {
            None if self.lambda_on => self.w[self.dim],
            None => 0.0,
            Some(g) => mean(&self.w[g.lambda_off[0]..g.mu_off[0]]),
        }
    }

    /// μ (simplified; 0 when switched off). For the general parametrisation, the mean of the
    /// μ_ij (0 if there are none).
    pub fn mu(&self) -> f64 {
        match &self.layout {
            None if self.lambda_on && self.future => self.w[self.dim + 1],
            None => 0.0,
            Some(g) => mean(&self.w[g.mu_off[0]..g.len]),
        }
    }

    /// All weights, in the layout of the module docs.
    pub fn weights(&self) -> &[f64] {
        &self.w
    }

    /// Reward feature dimension `d`.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The parametrisation.
    pub fn parametrisation(&self) -> Parametrisation {
        self.parametrisation
    }

    /// The γ switch.
    pub fn future(&self) -> bool {
        self.future
    }

    /// The λ switch.
    pub fn lambda_on(&self) -> bool {
        self.lambda_on
    }

    /// What learning did (default for [`AlMrf::from_weights`]).
    pub fn report(&self) -> &LearnReport {
        &self.report
    }

    /// The model's step MRF at layer `t` of `mdp` over the states `nodes` (node `k` = state
    /// `nodes[k]`; edges among them only), read against [`AlMrf::weights`]. `next` is the policy
    /// of layers `t+1..H` (`next[0] = π′`), needed when the γ switch is on and `t < H−1`
    /// (otherwise ignored). Errors: `t` out of range, a feature dimension or (general) shape
    /// that does not match the model, an invalid `next`, repeated or out-of-range nodes.
    pub fn step_mrf(
        &self,
        mdp: &LayeredMdp,
        t: usize,
        next: Option<&[Vec<u32>]>,
        nodes: &[u32],
    ) -> Result<StepMrf> {
        self.check_mdp(mdp)?;
        let h = mdp.horizon();
        if t >= h {
            return Err(ApprenticeError::range("layer", t, h, "step_mrf"));
        }
        let needs_next = self.future && t + 1 < h;
        let next = if needs_next {
            let next = next.ok_or_else(|| {
                ApprenticeError::param(
                    "next",
                    "None",
                    format!("layer {t} needs the policy of layers {}..{h}", t + 1),
                )
            })?;
            if next.len() != h - t - 1 {
                return Err(ApprenticeError::len(
                    format!("policy layers after layer {t}"),
                    h - t - 1,
                    next.len(),
                ));
            }
            Some(next)
        } else {
            None
        };
        let feats: Vec<f64> = match next {
            Some(next) => {
                // Φᵗ under π_{t+1:H}: the full-policy recursion with layers ≤ t set to 0.
                let mut full: Vec<Vec<u32>> = (0..=t)
                    .map(|u| vec![0; mdp.layer(u).num_states()])
                    .collect();
                full.extend(next.iter().cloned());
                mdp.check_policy(&full)?;
                mdp.feature_expectations(&full)?.swap_remove(t)
            }
            None => mdp.layer(t).features().to_vec(),
        };
        let n_t = mdp.layer(t).num_states();
        let mut seen = vec![false; n_t];
        for &s in nodes {
            if s as usize >= n_t {
                return Err(ApprenticeError::range(
                    "node state",
                    s as usize,
                    n_t,
                    format!("layer {t}"),
                ));
            }
            if std::mem::replace(&mut seen[s as usize], true) {
                return Err(ApprenticeError::param(
                    "nodes",
                    s,
                    format!("state {s} of layer {t} listed twice"),
                ));
            }
        }
        let next_pi = next.map(|n| n[0].as_slice());
        self.build_step(mdp, t, &feats, self.dim, self.index(), next_pi, nodes)
    }

    /// Algorithm 2 (module docs of [`crate::plan`]): the MAP policy of every step, backwards,
    /// by α-expansion (exactly on small components), with the Q-rows under the planned π′ in
    /// [`Plan::q`]: `Q_θᵗ(s, a) = θ·Φᵗ(s, a)` (simplified), `θ^{t,s}·Φᵗ(s, a)` (general), and
    /// `θ·φ(s, a)` with the γ switch off (Q at γ = 0). Errors: an MDP that does not match the
    /// model, and the inference engine's.
    pub fn plan(&self, mdp: &LayeredMdp) -> Result<Plan> {
        self.plan_clamped(mdp, None)
    }

    /// Algorithm 2 with some states' actions fixed (`labels`, e.g. the expert's): each step's
    /// MAP is conditional on them. Used by partial-label learning.
    pub fn plan_clamped(&self, mdp: &LayeredMdp, labels: Option<&ExpertLabels>) -> Result<Plan> {
        self.check_mdp(mdp)?;
        if let Some(l) = labels {
            l.check(mdp)?;
        }
        self.plan_with(mdp, |t, mrf, w| {
            let pm = mrf.to_pairwise_mrf(w)?;
            map_labelling(&pm, labels.map(|l| l.labels[t].as_slice()))
        })
    }

    /// The sampling variant of Algorithm 2: each step's policy drawn from its distribution
    /// given the π′ drawn before, by `sweeps` Gibbs sweeps from an independent unary draw
    /// ([`crate::plan::sample_labelling`]); `energy` holds the drawn labellings' energies.
    pub fn sample_plan<R: rand::Rng + ?Sized>(
        &self,
        mdp: &LayeredMdp,
        sweeps: usize,
        rng: &mut R,
    ) -> Result<Plan> {
        self.check_mdp(mdp)?;
        self.plan_with(mdp, |_, mrf, w| {
            let pm = mrf.to_pairwise_mrf(w)?;
            sample_labelling(&pm, sweeps, rng)
        })
    }

    fn plan_with<S>(&self, mdp: &LayeredMdp, solve: S) -> Result<Plan>
    where
        S: FnMut(usize, &StepMrf, &[f64]) -> Result<(Vec<u32>, f64)>,
    {
        let h = mdp.horizon();
        let all = |t: usize| -> Vec<u32> { (0..mdp.layer(t).num_states() as u32).collect() };
        match &self.layout {
            None => {
                // Simplified: the step collapses to one Q-feature per row, Q_θᵗ(s, a), read
                // against w = (1, λ, μ) — the same scores without carrying d features.
                let rewards = mdp.rewards(self.theta())?;
                let (lam, mu) = (self.lambda(), self.mu());
                let mut w = vec![1.0];
                let lambda = self.lambda_on.then(|| {
                    w.push(lam);
                    1u32
                });
                let mu_idx = (self.lambda_on && self.future).then(|| {
                    w.push(mu);
                    2u32
                });
                let index = Index::Shared {
                    n: w.len(),
                    theta: 0,
                    lambda,
                    mu: mu_idx,
                };
                let mut q_next: Vec<f64> = Vec::new();
                let future = self.future;
                let gamma = mdp.gamma();
                plan_layers(
                    h,
                    |t, planned| {
                        let layer = mdp.layer(t);
                        let mut q = rewards[t].clone();
                        let next_pi = planned.first().map(Vec::as_slice);
                        if future && let Some(pi) = next_pi {
                            let nl = mdp.layer(t + 1);
                            let v: Vec<f64> = (0..nl.num_states())
                                .map(|s| q_next[nl.row(s, pi[s] as usize)])
                                .collect();
                            for (r, qr) in q.iter_mut().enumerate() {
                                let (to, p) = layer.successors(r);
                                let f: f64 =
                                    to.iter().zip(p).map(|(&s, &pr)| pr * v[s as usize]).sum();
                                *qr += gamma * f;
                            }
                        }
                        let mrf = self.build_step(mdp, t, &q, 1, index, next_pi, &all(t))?;
                        q_next = q.clone();
                        Ok(PlannedStep {
                            mrf,
                            w: w.clone(),
                            q,
                        })
                    },
                    solve,
                )
            }
            Some(_) => {
                let d = self.dim;
                let mut phi_next: Vec<f64> = Vec::new();
                plan_layers(
                    h,
                    |t, planned| {
                        let layer = mdp.layer(t);
                        let next_pi = planned.first().map(Vec::as_slice);
                        let phi = if self.future {
                            phi_step(mdp, t, next_pi.map(|pi| (phi_next.as_slice(), pi)))
                        } else {
                            layer.features().to_vec()
                        };
                        let index = self.index();
                        let offs = layer.label_offsets();
                        let mut q = vec![0.0; layer.num_rows()];
                        for s in 0..layer.num_states() {
                            let th = &self.w[index.theta(t, s)..index.theta(t, s) + d];
                            for r in offs[s]..offs[s + 1] {
                                q[r] = dot(&phi[r * d..(r + 1) * d], th);
                            }
                        }
                        let mrf = self.build_step(mdp, t, &phi, d, index, next_pi, &all(t))?;
                        phi_next = phi;
                        Ok(PlannedStep {
                            mrf,
                            w: self.w.clone(),
                            q,
                        })
                    },
                    solve,
                )
            }
        }
    }

    fn index(&self) -> Index<'_> {
        match &self.layout {
            None => Index::Shared {
                n: self.w.len(),
                theta: 0,
                lambda: self.lambda_on.then_some(self.dim as u32),
                mu: (self.lambda_on && self.future).then_some(self.dim as u32 + 1),
            },
            Some(g) => Index::General(g, self.dim),
        }
    }

    fn check_mdp(&self, mdp: &LayeredMdp) -> Result<()> {
        if mdp.dim() != self.dim {
            return Err(ApprenticeError::len(
                "reward features of the MDP",
                self.dim,
                mdp.dim(),
            ));
        }
        if let Some(g) = &self.layout
            && general_layout(mdp, self.future, self.lambda_on) != *g
        {
            return Err(ApprenticeError::param(
                "mdp",
                "shape",
                "a general-parametrisation model plans and scores only MDPs of the shape it was learned on",
            ));
        }
        Ok(())
    }

    fn l2_vector(&self, params: &ValidAlMrfParams) -> Vec<f64> {
        let (lt, ll, lm) = params.l2();
        let mut l2 = vec![lt; self.w.len()];
        match &self.layout {
            None => {
                if self.lambda_on {
                    l2[self.dim] = ll;
                }
                if self.lambda_on && self.future {
                    l2[self.dim + 1] = lm;
                }
            }
            Some(g) => {
                l2[g.lambda_off[0]..g.mu_off[0]].fill(ll);
                l2[g.mu_off[0]..g.len].fill(lm);
            }
        }
        l2
    }

    /// The step MRF of layer `t` over `nodes` with Q-features `feats` (`rows × fd`, the
    /// layer's row order), π′ = `next_pi` (unchecked: callers validate).
    #[allow(clippy::too_many_arguments)]
    fn build_step(
        &self,
        mdp: &LayeredMdp,
        t: usize,
        feats: &[f64],
        fd: usize,
        index: Index<'_>,
        next_pi: Option<&[u32]>,
        nodes: &[u32],
    ) -> Result<StepMrf> {
        let layer = mdp.layer(t);
        let n_t = layer.num_states();
        let offs = layer.label_offsets();
        // μ = γλξ: no μ term where the MDP does not discount the future in (γ = 0).
        let with_mu = self.lambda_on
            && self.future
            && mdp.gamma() > 0.0
            && t + 1 < mdp.horizon()
            && next_pi.is_some();
        let mut b = StepMrfBuilder::new(index.n_params(), fd);
        let mut local = vec![u32::MAX; n_t];
        for &s in nodes {
            let s = s as usize;
            local[s] = b.add_node(
                layer.num_labels(s) as u32,
                &feats[offs[s] * fd..offs[s + 1] * fd],
                index.theta(t, s) as u32,
            );
        }
        if !self.lambda_on {
            return b.build();
        }
        let pairs = layer_pairs(mdp, t, with_mu);
        let mut scratch = MuScratch::new(if with_mu {
            mdp.layer(t + 1).num_states()
        } else {
            0
        });
        let pi = next_pi.unwrap_or(&[]);
        // The i = j part of the μ term: Σ_{s′,s″} T(s_i,a,s′) T(s_i,a,s″) K_{π′}(s′,s″).
        if with_mu {
            for &s in nodes {
                let s = s as usize;
                if !pairs.has_successor[s] {
                    continue;
                }
                let values: Vec<f64> = (offs[s]..offs[s + 1])
                    .map(|r| {
                        scratch.scatter(mdp, t, r, pi);
                        let v = scratch.read(mdp, t, r);
                        scratch.clear();
                        v
                    })
                    .collect();
                if let Some(p) = index.mu(t, s as u32, s as u32)
                    && values.iter().any(|&v| v != 0.0)
                {
                    b.add_unary_term(local[s], p, values);
                }
            }
        }
        if self.independent.contains(&t) {
            return b.build();
        }
        // Merge the graph edges and the μ pairs (both lexicographic).
        let (mut gi, mut mi) = (0, 0);
        let mut table = Vec::new();
        loop {
            let g = pairs.graph.get(gi).map(|&(i, j, k)| ((i, j), k));
            let m = pairs.mu.get(mi).copied();
            let (pair, k, is_mu) = match (g, m) {
                (None, None) => break,
                (Some((gp, k)), Some(mp)) if gp == mp => {
                    gi += 1;
                    mi += 1;
                    (gp, Some(k), true)
                }
                (Some((gp, k)), Some(mp)) if gp < mp => {
                    gi += 1;
                    (gp, Some(k), false)
                }
                (Some((gp, k)), None) => {
                    gi += 1;
                    (gp, Some(k), false)
                }
                (_, Some(mp)) => {
                    mi += 1;
                    (mp, None, true)
                }
            };
            let (i, j) = (pair.0 as usize, pair.1 as usize);
            if local[i] == u32::MAX || local[j] == u32::MAX {
                continue;
            }
            let (li, lj) = (layer.num_labels(i), layer.num_labels(j));
            let mut terms: Vec<(u32, Vec<f64>)> = Vec::with_capacity(2);
            // λ K((s_i,a),(s_j,b)) = λ k_ij κ(a, b) (Potts: [a = b]).
            if let Some(k) = k.filter(|&k| k != 0.0)
                && let Some(p) = index.lambda(t, pair.0, pair.1)
            {
                let mut tab = vec![0.0; li * lj];
                if layer.has_potts_actions() {
                    for a in 0..li.min(lj) {
                        tab[a * lj + a] = k;
                    }
                } else {
                    for a in 0..li {
                        for bb in 0..lj {
                            tab[a * lj + bb] = k * layer.action_similarity(a, bb);
                        }
                    }
                }
                terms.push((p, tab));
            }
            // μ Σ_{s′,s″} T(s_i,a,s′) T(s_j,b,s″) K_{π′}(s′,s″).
            if is_mu
                && with_mu
                && let Some(p) = index.mu(t, pair.0, pair.1)
            {
                table.clear();
                table.resize(li * lj, 0.0);
                for a in 0..li {
                    scratch.scatter(mdp, t, offs[i] + a, pi);
                    for bb in 0..lj {
                        table[a * lj + bb] = scratch.read(mdp, t, offs[j] + bb);
                    }
                    scratch.clear();
                }
                if table.iter().any(|&v| v != 0.0) {
                    terms.push((p, table.clone()));
                }
            }
            if !terms.is_empty() {
                b.add_edge(local[i], local[j], terms);
            }
        }
        b.build()
    }
}

/// `Φᵗ = φ + γ Σ T Φ^{t+1}(s′, π′(s′))` for one layer, given the next layer's `Φ` and π′.
fn phi_step(mdp: &LayeredMdp, t: usize, next: Option<(&[f64], &[u32])>) -> Vec<f64> {
    let layer = mdp.layer(t);
    let d = mdp.dim();
    let mut out = layer.features().to_vec();
    if let Some((phi_next, pi)) = next {
        let nl = mdp.layer(t + 1);
        for r in 0..layer.num_rows() {
            let (to, p) = layer.successors(r);
            let row = &mut out[r * d..(r + 1) * d];
            for (&s2, &pr) in to.iter().zip(p) {
                let r2 = nl.row(s2 as usize, pi[s2 as usize] as usize);
                let g = mdp.gamma() * pr;
                for (o, x) in row.iter_mut().zip(&phi_next[r2 * d..(r2 + 1) * d]) {
                    *o += g * x;
                }
            }
        }
    }
    out
}

/// The expert's labels where given, `fill` elsewhere (action 0 without `fill`).
fn merge(labels: &ExpertLabels, fill: Option<&[Vec<u32>]>) -> Vec<Vec<u32>> {
    labels
        .labels
        .iter()
        .enumerate()
        .map(|(t, lab)| {
            lab.iter()
                .enumerate()
                .map(|(s, a)| a.unwrap_or_else(|| fill.map_or(0, |f| f[t][s])))
                .collect()
        })
        .collect()
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}
