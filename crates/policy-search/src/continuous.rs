//! Algorithm 1 for continuous policies (paper §3.4, Figure 1): episodic policy search with the
//! MRF prior of Eq. 2, in the dictionary reading of docs/design.md §3 ("Continuous policies").
//!
//! # The distribution over Θ
//!
//! The policy is one stationary parametric controller `u = π_Θ(s)` used at every step, so the
//! MRF of Eq. 2 is a distribution over the parameters Θ. States of a continuous task never
//! recur, so the Lagrange multipliers λ and the value weights w live on a fixed **dictionary**
//! of `m` representative states `c_1, …, c_m` ([`Dictionary`]) and the value extends to any
//! state through the kernel, `V_Θ(s) = Σ_j K((s, π_Θ(s)), (c_j, π_Θ(c_j))) w_j`. For a
//! candidate Θ, with `a_i = π_Θ(c_i)`,
//!
//! ```text
//! log P(Θ) = (1/τ) [ (1/m) Σ_i Q̂(c_i, a_i) + (1/m) Σ_i λ_i f_i(Θ) ] + const,       (Eq. 2)
//! f(Θ) = K_Θ w − γ T̂_Θ K′_Θ w,
//! ```
//!
//! where `(K_Θ)_ij = K((c_i, a_i), (c_j, a_j))` (the task's kernel), `T̂_Θ` row i averages the
//! logged transitions assigned to `c_i` (nearest centre in the task's `state_scale`) whose
//! logged action lies within the task's `action_width` of `a_i` ("kept" transitions; docs/design.md
//! §3), and `(K′_Θ w)(s′) = V_Θ(s′)` is the value of a successor (0 for a terminal one: no
//! bootstrap). A centre without kept transitions has no estimable constraint at `a_i`: its
//! λ-term is 0. The sums are **means** over the `m` centres, not the paper's sums: then the
//! bracket is an average Q-value, in reward units whatever `m`, and τ is a temperature on the
//! reward scale (τ = 0.1 means that a policy whose average Q̂ is 0.1 higher is `e` times more
//! likely). `Q̂` is LSTD-Q's estimate for the executed policy, so the Q-term scores a one-step
//! policy improvement evaluated on the dictionary.
//!
//! # One episode k (Algorithm 1)
//!
//! 1. **Sample** Θ by Metropolis–Hastings ([`crate::MetropolisHastings`]) with λ, w and Q̂
//!    fixed, from the current Θ (the last executed one): `mh_adaptation_steps` steps that
//!    adapt the global proposal scale, then `mh_steps` steps at a frozen scale; the candidate is
//!    the chain's last state. The adapted scale carries over to the next chain and episode.
//! 2. **Discard** a candidate whose own minimum regularised Bellman error per transition
//!    exceeds ε (below), and continue the chain from it for another candidate, up to
//!    `max_candidates`. When every candidate is discarded, the **least bad** (smallest error)
//!    is executed and the episode records `kept_least_bad`: the trial must go on, and the least
//!    bad candidate is the one closest to satisfying the constraint. A candidate with no
//!    kept transition at all (every centre's action far from the data) has no estimable error
//!    and passes.
//! 3. **Execute** one episode, `task.rollout(Θ, episode_seed(seed, k))`.
//! 4. **LSTD-Q** (ridge, `rl_core::lstd`) over `task.q_features` on the transitions of the last
//!    `window` episodes, evaluating the executed policy: next features `φ(s′, π_Θ(s′))`,
//!    terminal transitions not bootstrapped, discount γ.
//! 5. **Dual step** (§3.3, [`crate::dual_step`]): with w the Bellman-fit weights of the executed
//!    policy on the new data, `λ ← S_{η_k ε}(λ − η_k (f̂ − R̂))`, where `f̂ − R̂` is the fit's
//!    residual at the centres with kept transitions (`R̂_i` the mean reward of c_i's kept
//!    transitions) and 0 elsewhere (no constraint), and `η_k = η₀ / (k + 1)^κ` (`lambda_step`,
//!    `lambda_decay`). Then w ← those weights for the next episode's score. The episode's
//!    record carries this fit's error per transition (`bellman_error`), `‖λ‖₁` after the step,
//!    the number of candidates drawn and discarded, and the acceptance rate over all the
//!    episode's chains (the sampling and the adaptation steps).
//! 6. **Cool**: `τ ← max(cooling · τ, ε_τ)`. One temperature for the whole policy (§3.4: the
//!    policy is stationary, there is no per-step distribution).
//!
//! Episode 0 has no data, hence no score: it executes the task's initial parameters Θ₀.
//!
//! # The Bellman-error test (step 2)
//!
//! For a candidate Θ, with `A` the centres with kept transitions, `B = (K_Θ − γ T̂_Θ K′_Θ)[A, :]`
//! and `R̂ = R̂[A]`, the regularised L2 Bellman fit with the RKHS penalty (docs/design.md §3, "a
//! pitfall in the Bellman error") is the closed form
//!
//! ```text
//! w = argmin ‖B w − R̂‖² + ρ wᵀ G w   ⇔   (BᵀB + ρG) w = BᵀR̂,   G = K_Θ,
//! ```
//!
//! and the error compared with ε is the mean absolute residual `(1/|A|) Σ_{i∈A} |(Bw − R̂)_i|`,
//! in reward units per transition (each row is an average of transitions). This is
//! `rl_core::dictionary_bellman_error` with the rows restricted to `A`; it is solved here
//! because rl-core's version requires at least as many rows as centres (`|A| < m` is common)
//! and a positive semi-definite Gram, which a threshold kernel's `K_Θ` need not be. When
//! `BᵀB + ρG` is not positive definite (an indefinite G), the penalty is shifted to
//! `ρ wᵀ(G + σI)w` with the smallest σ in `σ₀·10ᵏ` (`σ₀ = 10⁻⁸` times the mean diagonal) for
//! which the Cholesky factorisation succeeds: the fit is then the unique minimiser of a
//! strictly convex objective, and equal to the RKHS closed form whenever that one exists.
//!
//! # The dictionary
//!
//! The `m` centres are chosen by farthest-point sampling (Gonzalez 1985) over the states of the
//! data window, in coordinates divided by the task's `state_scale`, starting from the oldest
//! logged state: deterministic, and it covers the visited region evenly, which a threshold
//! kernel needs (k-means would put centres where the data are dense, i.e. near the start
//! state). It is built after episode 0 and refreshed every `refresh_every` episodes, because
//! improving policies visit new states (a swing-up reaches the top only later); on a refresh
//! each new centre takes the λ of its nearest old centre. Fewer than `m` distinct states give
//! fewer centres.
//!
//! # Defaults and how they were tuned
//!
//! Defaults ([`MrfSearchParams::default`]): τ₀ = 10⁻³, cooling 0.99, ε_τ = 10⁻⁴ (not reached
//! within 200 episodes: 10⁻³ · 0.99²⁰⁰ ≈ 1.3 · 10⁻⁴), ε = 0.1, γ = 0.95, η₀ = 1, κ = 0.5,
//! ρ = 0.1, m = 100, refresh every 10 episodes, a window of 20 episodes, 10 + 20 MH steps per
//! candidate (target acceptance 0.3, initial scale 1, largest scale 4), 5 candidates, LSTD
//! ridge 10⁻³. The λ = 0 comparison has its own ([`MrfSearchParams::values_only_defaults`]):
//! the same with cooling 0.97 and m = 200 (what its own tuning chose; λ, ρ, ε and the
//! candidates play no part in it).
//!
//! **Protocol**, the baselines' (the module docs of [`crate::Cem`], "Tuning") for each of Algorithm 1 at
//! ε = 0.1 and values-only separately: the cart-pole task ([`crate::CartPoleTask`], default
//! plant, the paper's features); a configuration's score is the mean over 10 trials of the
//! mean reward per step of the last 20 of 200 episodes, trial seeds `episode_seed(1000, i)`
//! (the report's are `episode_seed(0, i)`); 60 distinct configurations per method in three
//! rounds (one parameter at a time from the previous defaults; a grid over the parameters
//! that helped; a refinement), then the four best rescored on 40 fresh trials (seeds
//! `episode_seed(2000, i)`), the defaults being the best rescored. Rounds 2 of both methods
//! repeated a few round-1 configurations (grid corners equal to a round-1 point, or ε_τ below
//! a τ that never reaches it); those are not counted, and round 3 was lengthened to make up 60
//! distinct ones (Algorithm 1: 24 + 18 + 18, values-only: 24 + 23 + 13). Before, the defaults
//! came from 12 configurations × 2 seeds × 100 episodes (cooling 0.97, otherwise as now).
//!
//! Scores (10 trials; standard errors 0.01–0.05, typically 0.03), each configuration given by
//! its changes from the previous defaults (cooling 0.97, m = 100, …); a τ₀ written alone keeps
//! ε_τ = 10⁻⁴, `τ₀ a/b` means τ₀ = a, ε_τ = b; `W` window, `MH a+s` adaptation + sampling
//! steps, `σ₀`, `σ_max` the initial and largest proposal scale, `C` candidates, `r` LSTD ridge:
//!
//! ```text
//! Algorithm 1, ε = 0.1
//! round 1: previous defaults .083 | τ₀ 3e-4/3e-5 .105 | τ₀ 3e-3/3e-4 .096 | cooling 0.9 .094
//!   cooling 0.99 .135 | ε_τ 1e-5 .106 | η₀ 0.1 .064 | η₀ 10 .088 | κ 0 .043 | κ 1 .094
//!   ρ 0.01 .106 | ρ 1 .125 | m 50 .079 | m 200 .079 | W 10 .117 | W 40 .064 | MH 5+10 .033
//!   MH 10+40 .009 | σ₀ 0.3 .042 | σ₀ 3 .099 | σ_max 8 .058 | C 2 .072 | γ 0.99 .110 | r 0.1 .050
//! round 2 (grid cooling {0.97, 0.99} × ρ {0.1, 1} × W {10, 20} × γ {0.95, 0.99}, new corners):
//!   W 10 γ .99 .073 | ρ 1 W 10 .072 | ρ 1 W 10 γ .99 .115 | ρ 1 γ .99 .077
//!   c .99 W 10 .059 | c .99 W 10 γ .99 .137 | c .99 γ .99 .038 | c .99 ρ 1 W 10 .071
//!   c .99 ρ 1 W 10 γ .99 .043 | c .99 ρ 1 .070 | c .99 ρ 1 γ .99 .069
//!   and: cooling 0.995 .127 | ρ 3 .102 | c .99 τ₀ 3e-4/3e-5 .083 | η₀ 3 .132 | κ 0.75 .077
//!   MH 20+20 .085 | C 10 .092
//! round 3 (around cooling 0.99): c .99 η₀ 3 .085 | c .99 η₀ 3 W 10 γ .99 .059
//!   c .995 η₀ 3 .116 | c .98 .088 | c .98 η₀ 3 .125 | c .99 W 15 .075 | c .99 W 10 γ .98 .070
//!   c .99 γ .98 .124 | c .99 ρ 0.3 .067 | c .99 τ₀ 2e-3 .067 | c .99 σ₀ 2 .078
//!   c .99 η₀ 10 .063 | c .99 C 10 .085 | c .995 W 10 γ .99 .109 | c .99 m 75 .114
//!   c .99 η₀ 2 .094 | c .99 σ_max 3 .071 | c .99 τ₀ 5e-4/5e-5 .043
//! rescored (40 trials): cooling 0.99 0.093 ± 0.015 (chosen) | cooling 0.995 0.081 ± 0.020
//!   c .99 W 10 γ .99 0.063 ± 0.015 | η₀ 3 0.062 ± 0.013 | [previous defaults 0.046 ± 0.009]
//!
//! values-only
//! round 1: previous defaults .099 | τ₀ 1e-4/1e-5 .062 | τ₀ 3e-4/3e-5 .102 | τ₀ 3e-3/3e-4 .105
//!   τ₀ 1e-2/1e-3 .092 | cooling 0.9 .080 | cooling 0.99 .114 | ε_τ 1e-5 .083 | m 25 .053
//!   m 50 .071 | m 200 .133 | W 5 .035 | W 10 .108 | W 40 .070 | MH 5+10 .065 | MH 10+40 .047
//!   σ₀ 0.3 .082 | σ₀ 3 .075 | σ_max 2 .056 | σ_max 8 .092 | γ 0.9 .046 | γ 0.99 .069
//!   r 1e-5 .056 | r 0.1 .075
//! round 2 (grid m {200, 400} × cooling {0.97, 0.99} × W {10, 20} × τ₀ {1e-3/1e-4, τ₀'},
//!   τ₀' = τ₀ 3e-3/3e-4, new corners): m 200 W 10 .082 | m 200 W 10 τ₀' .095 | m 200 τ₀' .096 | m 200 c .99 W 10 .093
//!   m 200 c .99 W 10 τ₀' .061 | m 200 c .99 .052 | m 200 c .99 τ₀' .124 | m 400 W 10 .076
//!   m 400 W 10 τ₀' .102 | m 400 .078 | m 400 τ₀' .135 | m 400 c .99 W 10 .095
//!   m 400 c .99 W 10 τ₀' .088 | m 400 c .99 .067 | m 400 c .99 τ₀' .081
//!   and: m 300 .094 | m 200 c .995 .080 | m 200 MH 10+10 .038 | m 200 MH 20+20 .075
//!   m 200 σ_max 8 .083 | m 200 γ .98 .068 | m 200 ε_τ 3e-4 .111 | m 200 r 1e-2 .086
//! round 3: m 400 τ₀' c .98 .101 | m 300 τ₀' .086 | m 400 τ₀ 1e-2/1e-3 .081
//!   m 400 τ₀ 3e-3/1e-3 .117 | m 200 ε_τ 3e-4 c .98 .088 | m 200 W 15 .088 | m 400 τ₀' W 15 .061
//!   m 400 τ₀' W 30 .082 | m 200 σ_max 3 .080 | m 200 MH 5+20 .063 | m 200 γ .97 .082
//!   m 200 τ₀ 2e-3/2e-4 .099 | m 200 c .98 τ₀' .115
//! rescored (40 trials): m 200 0.079 ± 0.016 (chosen) | m 400 τ₀' 0.068 ± 0.014
//!   m 400 τ₀ 3e-3/1e-3 0.064 ± 0.013 | m 200 c .99 τ₀' 0.053 ± 0.010
//!   [previous defaults 0.076 ± 0.013]
//! ```
//!
//! The rescoring shows the winner's curse of a best-of-60 on scores this noisy (every
//! rescored mean is below its 10-trial score). For Algorithm 1 the slower cooling is a real
//! gain (0.093 ± 0.015 against the previous defaults' 0.046 ± 0.009 on the same 40 trials);
//! for values-only the choice of m = 200 over m = 100 is within the noise (0.079 ± 0.016
//! against 0.076 ± 0.013). On the same fresh trials Algorithm 1 at its defaults is ahead of
//! values-only at its own by 0.014, also within the noise.
//!
//! One-at-a-time sensitivity of Algorithm 1 (ε = 0.1; 10-trial scores from the rounds above):
//! the score when one parameter leaves the chosen defaults (0.135 on these trials), and, for
//! the parameters not varied around them, when it left the previous defaults (0.083):
//!
//! ```text
//! parameter       from the chosen defaults (0.135)           from the previous (0.083)
//! cooling         0.97 .083, 0.98 .088, 0.995 .127           0.9 .094
//! τ₀ (ε_τ)        3e-4/3e-5 .083, 5e-4/5e-5 .043, 2e-3 .067  3e-4 .105, 3e-3 .096
//! η₀              2 .094, 3 .085, 10 .063                    0.1 .064, 3 .132, 10 .088
//! κ               –                                          0 .043, 0.75 .077, 1 .094
//! ρ               0.3 .067, 1 .070                           0.01 .106, 1 .125, 3 .102
//! m               75 .114                                    50 .079, 200 .079
//! window          10 .059, 15 .075                           10 .117, 40 .064
//! γ               0.98 .124, 0.99 .038                       0.99 .110
//! MH steps        –                                          5+10 .033, 10+40 .009, 20+20 .085
//! σ₀ / σ_max      σ₀ 2 .078, σ_max 3 .071                    σ₀ 0.3 .042, 3 .099; σ_max 8 .058
//! candidates      10 .085                                    2 .072, 10 .092
//! LSTD ridge      –                                          0.1 .050
//! ```
//!
//! What stands out beyond the noise: the MH chain length (both shorter and longer chains are
//! much worse; the candidate is the chain's last state, so the length sets how far Θ can move
//! in an episode), a small initial proposal scale, κ = 0 (a constant dual step) and a large
//! LSTD ridge. Interactions are strong on this noise (γ = 0.99 helps at a window of 10 and
//! hurts at 20), so the table is a guide, not a model.
//! The harness is the ignored test `cartpole_mrf_tuning` of `tests/continuous.rs` (its knobs
//! are changes from the current defaults: prefix `cooling=0.97` to reproduce the rows above).
//!
//! # Cost
//!
//! A score evaluation costs `m` policy evaluations and Q-feature rows, plus, only for centres
//! with `λ_i ≠ 0` (soft thresholding keeps λ sparse), `m` kernel values for `(K_Θ w)_i` and `m`
//! per kept non-terminal transition; no allocation. A Bellman fit is `O(|A| m² + m³/3)`.
//! Everything runs sequentially (faer with `Par::Seq`), so a trial is bit-reproducible
//! whatever the thread count.

use std::collections::VecDeque;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{
    LltRegularization, cholesky_in_place, cholesky_in_place_scratch,
};
use faer::linalg::cholesky::llt::solve::solve_in_place_with_conj;
use faer::linalg::matmul::matmul;
use faer::{Accum, Conj, Mat, Par};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rl_core::{LstdParams, ValidLstdParams, episode_seed, lstd};

use crate::dual::dual_step;
use crate::error::SearchError;
use crate::mh::{MetropolisHastings, MhParams};
use crate::observer::{EpisodeRecord, ExecutedPolicy, SearchObserver};
use crate::task::{ContinuousSearch, ContinuousTask, Rollout};

/// Unchecked hyper-parameters of [`EpisodicMrfSearch`]; [`MrfSearchParams::check`] validates
/// them. The fields are public; the defaults are the cart-pole tuning of the module docs
/// ("Defaults and how they were tuned").
#[derive(Debug, Clone, PartialEq)]
pub struct MrfSearchParams {
    /// Initial temperature τ₀ > 0 (reward units, see the module docs).
    pub tau0: f64,
    /// Cooling factor per episode, in (0, 1].
    pub cooling: f64,
    /// Final temperature ε_τ, in (0, τ₀].
    pub tau_min: f64,
    /// Bellman-error threshold ε per transition (reward units), > 0.
    pub eps: f64,
    /// Discount γ ∈ [0, 1) of LSTD-Q and of the Bellman error.
    pub gamma: f64,
    /// Dual step size η₀ > 0.
    pub lambda_step: f64,
    /// Dual step decay κ ≥ 0: `η_k = η₀ / (k + 1)^κ`.
    pub lambda_decay: f64,
    /// RKHS penalty ρ > 0 of the Bellman fit.
    pub rho: f64,
    /// Dictionary size m ≥ 1.
    pub dictionary_size: usize,
    /// Episodes between dictionary refreshes, ≥ 1.
    pub refresh_every: usize,
    /// Data window in episodes, ≥ 1.
    pub window: usize,
    /// Metropolis–Hastings sampling steps per candidate.
    pub mh_steps: usize,
    /// Metropolis–Hastings adaptation steps per candidate (before the sampling steps).
    pub mh_adaptation_steps: usize,
    /// Target acceptance rate of the adaptation.
    pub target_acceptance: f64,
    /// Initial global proposal scale (times the task's `param_scale`).
    pub initial_scale: f64,
    /// Largest global proposal scale the adaptation may reach (its smallest is 10⁻³).
    pub max_scale: f64,
    /// Most candidates drawn per episode (≥ 1).
    pub max_candidates: usize,
    /// Ridge of LSTD-Q, ≥ 0.
    pub lstd_ridge: f64,
    /// `λ = 0` throughout and no discard test: sampling by estimated values alone.
    pub values_only: bool,
}

impl Default for MrfSearchParams {
    fn default() -> Self {
        MrfSearchParams {
            tau0: 1e-3,
            cooling: 0.99,
            tau_min: 1e-4,
            eps: 0.1,
            gamma: 0.95,
            lambda_step: 1.0,
            lambda_decay: 0.5,
            rho: 0.1,
            dictionary_size: 100,
            refresh_every: 10,
            window: 20,
            mh_steps: 20,
            mh_adaptation_steps: 10,
            target_acceptance: 0.3,
            initial_scale: 1.0,
            max_scale: 4.0,
            max_candidates: 5,
            lstd_ridge: 1e-3,
            values_only: false,
        }
    }
}

impl MrfSearchParams {
    /// The defaults (see [`MrfSearchParams`]).
    pub fn new() -> Self {
        Self::default()
    }

    /// The same with ε set.
    pub fn eps(mut self, eps: f64) -> Self {
        self.eps = eps;
        self
    }

    /// The defaults of the λ = 0 comparison, from its own tuning (module docs, "Defaults and
    /// how they were tuned"): [`MrfSearchParams::default`] with cooling 0.97, m = 200 and
    /// `values_only` set.
    pub fn values_only_defaults() -> Self {
        MrfSearchParams {
            cooling: 0.97,
            dictionary_size: 200,
            values_only: true,
            ..Self::default()
        }
    }

    /// The λ = 0 comparison of the paper: λ pinned to 0, no discard test; the other fields are
    /// kept (its tuned defaults are [`MrfSearchParams::values_only_defaults`]).
    pub fn values_only(mut self) -> Self {
        self.values_only = true;
        self
    }

    /// Checks every field's domain (see the field docs).
    pub fn check(&self) -> Result<ValidMrfSearchParams, SearchError> {
        let positive = |name: &'static str, v: f64| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(SearchError::param(name, v, "must be finite and > 0"))
            }
        };
        positive("tau0", self.tau0)?;
        if !(self.cooling > 0.0 && self.cooling <= 1.0) {
            return Err(SearchError::param(
                "cooling",
                self.cooling,
                "must lie in (0, 1]",
            ));
        }
        if !(self.tau_min > 0.0 && self.tau_min <= self.tau0) {
            return Err(SearchError::param(
                "tau_min",
                self.tau_min,
                "must lie in (0, tau0]",
            ));
        }
        positive("eps", self.eps)?;
        if !(self.gamma >= 0.0 && self.gamma < 1.0) {
            return Err(SearchError::param(
                "gamma",
                self.gamma,
                "must lie in [0, 1)",
            ));
        }
        positive("lambda_step", self.lambda_step)?;
        if !(self.lambda_decay >= 0.0 && self.lambda_decay.is_finite()) {
            return Err(SearchError::param(
                "lambda_decay",
                self.lambda_decay,
                "must be finite and ≥ 0",
            ));
        }
        positive("rho", self.rho)?;
        for (name, v) in [
            ("dictionary_size", self.dictionary_size),
            ("refresh_every", self.refresh_every),
            ("window", self.window),
            ("max_candidates", self.max_candidates),
        ] {
            if v == 0 {
                return Err(SearchError::param(name, v, "must be ≥ 1"));
            }
        }
        if !(self.lstd_ridge >= 0.0 && self.lstd_ridge.is_finite()) {
            return Err(SearchError::param(
                "lstd_ridge",
                self.lstd_ridge,
                "must be finite and ≥ 0",
            ));
        }
        let mh = MhParams::new()
            .steps(self.mh_steps)
            .adaptation_steps(self.mh_adaptation_steps)
            .target_acceptance(self.target_acceptance)
            .initial_scale(self.initial_scale)
            .scale_bounds(1e-3, self.max_scale)
            .check()?;
        let lstd = LstdParams::new(self.gamma).ridge(self.lstd_ridge).check()?;
        Ok(ValidMrfSearchParams {
            params: self.clone(),
            mh: mh.get().clone(),
            lstd,
        })
    }
}

/// Checked hyper-parameters of [`EpisodicMrfSearch`] (from [`MrfSearchParams::check`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ValidMrfSearchParams {
    params: MrfSearchParams,
    mh: MhParams,
    lstd: ValidLstdParams,
}

impl ValidMrfSearchParams {
    /// The checked values.
    pub fn get(&self) -> &MrfSearchParams {
        &self.params
    }
}

/// Algorithm 1 of the paper for a [`ContinuousTask`] (module docs), or its λ = 0 comparison.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodicMrfSearch {
    params: ValidMrfSearchParams,
}

impl EpisodicMrfSearch {
    /// The search with checked parameters.
    pub fn new(params: ValidMrfSearchParams) -> Self {
        EpisodicMrfSearch { params }
    }

    /// Its parameters.
    pub fn params(&self) -> &ValidMrfSearchParams {
        &self.params
    }
}

/// `ε` written compactly for names: `0.05 → "0.05"`, `0.1 → "0.1"`, `1 → "1"`.
fn compact(x: f64) -> String {
    let s = format!("{x}");
    if s.len() <= 8 { s } else { format!("{x:.3e}") }
}

/// The shapes the search relies on: observations of at least one entry, one positive finite
/// state scale per entry, and at least one LSTD-Q feature.
fn check_task_shapes(task: &dyn ContinuousTask) -> Result<(), SearchError> {
    let obs_dim = task.obs_dim();
    if obs_dim == 0 {
        return Err(SearchError::param(
            "obs_dim",
            0,
            "a task's observations have at least one entry",
        ));
    }
    let scale = task.state_scale();
    if scale.len() != obs_dim {
        return Err(SearchError::len(
            "state scales (one per observation entry)",
            obs_dim,
            scale.len(),
        ));
    }
    if let Some(i) = scale.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
        return Err(SearchError::param(
            "state_scale",
            scale[i],
            "every state scale must be finite and > 0",
        ));
    }
    if task.q_dim() == 0 {
        return Err(SearchError::param(
            "q_dim",
            0,
            "LSTD-Q needs at least one state-action feature",
        ));
    }
    Ok(())
}

impl ContinuousSearch for EpisodicMrfSearch {
    fn name(&self) -> String {
        let p = self.params.get();
        if p.values_only {
            "values-only".into()
        } else {
            format!("mrf-eps-{}", compact(p.eps))
        }
    }

    fn run_trial(
        &self,
        task: &dyn ContinuousTask,
        episodes: usize,
        seed: u64,
        observer: &mut dyn SearchObserver,
    ) -> Result<Vec<EpisodeRecord>, SearchError> {
        let p = &self.params.params;
        let d = task.param_dim();
        let mut theta = task.initial_params();
        if theta.len() != d {
            return Err(SearchError::len("initial parameters", d, theta.len()));
        }
        check_task_shapes(task)?;
        let mh = MetropolisHastings::new(
            self.params
                .mh
                .check()
                .expect("checked with the search params"),
            task.param_scale(),
        )?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut scale = p.initial_scale;
        let mut tau = p.tau0;
        let mut window: VecDeque<Rollout> = VecDeque::with_capacity(p.window + 1);
        let mut dict: Option<Dictionary> = None;
        let mut lambda: Vec<f64> = Vec::new();
        let mut w: Vec<f64> = Vec::new();
        let mut wq = vec![0.0; task.q_dim()];
        let mut records = Vec::new();
        let mut scratch = Scratch::default();
        for k in 0..episodes {
            let (mut candidates, mut discarded, mut kept_least_bad) = (1, 0, false);
            let mut acceptance = None;
            if let Some(dict) = dict.as_ref() {
                // Steps 1–2: sample, test, continue the chain.
                let lambda_active = !p.values_only && lambda.iter().any(|l| *l != 0.0);
                let (mut accepted, mut proposed) = (0.0, 0usize);
                let mut start = theta.clone();
                let mut least_bad: Option<(f64, Vec<f64>)> = None;
                let mut chosen = None;
                candidates = 0;
                for _ in 0..p.max_candidates {
                    candidates += 1;
                    let chain = mh.run_from(
                        &start,
                        scale,
                        |th: &[f64]| {
                            dict.score(
                                task,
                                th,
                                &wq,
                                lambda_active.then_some((&lambda[..], &w[..])),
                                p.gamma,
                                &mut scratch,
                            ) / tau
                        },
                        &mut rng,
                        |_, _| {},
                    )?;
                    scale = chain.scale;
                    // Accepted moves of both phases (the rates are per phase).
                    if p.mh_steps > 0 {
                        accepted += chain.acceptance * p.mh_steps as f64;
                    }
                    if p.mh_adaptation_steps > 0 {
                        accepted += chain.adaptation_acceptance * p.mh_adaptation_steps as f64;
                    }
                    proposed += p.mh_steps + p.mh_adaptation_steps;
                    if p.values_only {
                        chosen = Some(chain.last);
                        break;
                    }
                    let error = dict
                        .bellman_fit(task, &chain.last, p.gamma, p.rho)?
                        .map_or(0.0, |f| f.per_transition);
                    if error <= p.eps {
                        chosen = Some(chain.last);
                        break;
                    }
                    discarded += 1;
                    if least_bad.as_ref().is_none_or(|(e, _)| error < *e) {
                        least_bad = Some((error, chain.last.clone()));
                    }
                    start = chain.last;
                }
                theta = match chosen {
                    Some(t) => t,
                    None => {
                        kept_least_bad = true;
                        least_bad.expect("at least one candidate").1
                    }
                };
                acceptance = Some(accepted / proposed as f64);
            }
            // Step 3: execute.
            let rollout = task.rollout(&theta, episode_seed(seed, k as u64))?;
            rollout.validate(task.obs_dim())?;
            let mut record = EpisodeRecord::new(
                k,
                rollout.ret(),
                rollout.horizon,
                rollout.len(),
                rollout.terminated,
            );
            record.tau = Some(tau);
            record.acceptance = acceptance;
            record.candidates = candidates;
            record.discarded = discarded;
            record.kept_least_bad = kept_least_bad;
            if window.len() == p.window {
                window.pop_front();
            }
            window.push_back(rollout);
            // The dictionary: built after episode 0, refreshed every `refresh_every` episodes.
            let refresh = dict.is_none() || k.is_multiple_of(p.refresh_every);
            let data = WindowData::from_window(&window, task.obs_dim());
            if data.len() > 0 {
                let new_dict = if refresh {
                    let centres = farthest_points(
                        &data.states,
                        task.obs_dim(),
                        &task.state_scale(),
                        p.dictionary_size,
                    );
                    if let Some(old) = dict.as_ref() {
                        lambda = remap(
                            &old.centres,
                            &lambda,
                            &centres,
                            task.obs_dim(),
                            &task.state_scale(),
                        );
                    } else {
                        lambda = vec![0.0; centres.len() / task.obs_dim()];
                    }
                    centres
                } else {
                    dict.take().expect("present when not refreshed").centres
                };
                let built = Dictionary::new(task, new_dict, data)?;
                // Step 4: LSTD-Q of the executed policy.
                wq = built.lstd_q(task, &theta, &self.params.lstd)?;
                // Step 5: the Bellman fit of the executed policy and the dual step.
                if !p.values_only {
                    match built.bellman_fit(task, &theta, p.gamma, p.rho)? {
                        Some(fit) => {
                            record.bellman_error = Some(fit.per_transition);
                            let mut grad = vec![0.0; built.len()];
                            for (&i, r) in fit.rows.iter().zip(&fit.residual) {
                                grad[i] = *r;
                            }
                            let eta = p.lambda_step / ((k + 1) as f64).powf(p.lambda_decay);
                            dual_step(&mut lambda, &grad, p.eps, eta)?;
                            w = fit.weights;
                        }
                        None => w = vec![0.0; built.len()],
                    }
                    record.lambda_norm = Some(lambda.iter().map(|l| l.abs()).sum());
                } else {
                    record.lambda_norm = Some(0.0);
                }
                dict = Some(built);
            }
            // Step 6: cool.
            tau = (p.cooling * tau).max(p.tau_min);
            observer.executed(k, ExecutedPolicy::Params(&theta));
            observer.episode(&record);
            records.push(record);
        }
        Ok(records)
    }
}

/// The transitions of the data window, flat.
#[derive(Debug, Clone, Default, PartialEq)]
struct WindowData {
    obs_dim: usize,
    states: Vec<f64>,
    next_states: Vec<f64>,
    actions: Vec<f64>,
    rewards: Vec<f64>,
    terminal: Vec<bool>,
}

impl WindowData {
    fn from_window<'a>(window: impl IntoIterator<Item = &'a Rollout>, obs_dim: usize) -> Self {
        let mut data = WindowData {
            obs_dim,
            ..Default::default()
        };
        for r in window {
            data.states.extend_from_slice(&r.states);
            data.next_states.extend_from_slice(&r.next_states);
            data.actions.extend_from_slice(&r.actions);
            data.rewards.extend_from_slice(&r.rewards);
            data.terminal.extend((0..r.len()).map(|t| r.is_terminal(t)));
        }
        data
    }

    fn len(&self) -> usize {
        self.actions.len()
    }

    fn state(&self, t: usize) -> &[f64] {
        &self.states[t * self.obs_dim..(t + 1) * self.obs_dim]
    }

    fn next_state(&self, t: usize) -> &[f64] {
        &self.next_states[t * self.obs_dim..(t + 1) * self.obs_dim]
    }
}

/// Squared distance in scaled coordinates.
fn dist2(a: &[f64], b: &[f64], inv_scale: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .zip(inv_scale)
        .map(|((x, y), s)| ((x - y) * s).powi(2))
        .sum()
}

fn inverse(scale: &[f64]) -> Vec<f64> {
    scale
        .iter()
        .map(|s| {
            if *s > 0.0 && s.is_finite() {
                1.0 / s
            } else {
                1.0
            }
        })
        .collect()
}

/// Farthest-point sampling of up to `m` centres among `states` (row-major, `obs_dim` wide),
/// from the first state; stops early when every state coincides with a centre.
fn farthest_points(states: &[f64], obs_dim: usize, scale: &[f64], m: usize) -> Vec<f64> {
    let inv = inverse(scale);
    let n = states.len() / obs_dim;
    let row = |t: usize| &states[t * obs_dim..(t + 1) * obs_dim];
    let mut centres = Vec::with_capacity(m * obs_dim);
    let mut nearest = vec![f64::INFINITY; n];
    let mut next = 0;
    for _ in 0..m.min(n) {
        centres.extend_from_slice(row(next));
        let c = row(next);
        let (mut far, mut far_d) = (0, -1.0);
        for (t, d) in nearest.iter_mut().enumerate() {
            *d = d.min(dist2(row(t), c, &inv));
            if *d > far_d {
                far_d = *d;
                far = t;
            }
        }
        if far_d <= 0.0 {
            break;
        }
        next = far;
    }
    centres
}

/// Each new centre takes the value of its nearest old centre.
fn remap(old: &[f64], values: &[f64], new: &[f64], obs_dim: usize, scale: &[f64]) -> Vec<f64> {
    let inv = inverse(scale);
    new.chunks(obs_dim)
        .map(|c| {
            old.chunks(obs_dim)
                .zip(values)
                .min_by(|(a, _), (b, _)| dist2(a, c, &inv).total_cmp(&dist2(b, c, &inv)))
                .map_or(0.0, |(_, v)| *v)
        })
        .collect()
}

/// Reusable buffers of the score (no allocation per evaluation once grown).
#[derive(Debug, Default)]
struct Scratch {
    actions: CentreActions,
    phi: Vec<f64>,
}

/// The centres' actions `a_j = π_Θ(c_j)`, and the centres sorted by action: the kernel
/// vanishes beyond the action width (the trait's contract), so the centres that can meet an
/// action `a` are one contiguous run of the sorted order, found by binary search.
#[derive(Debug, Default)]
struct CentreActions {
    actions: Vec<f64>,
    order: Vec<usize>,
    sorted: Vec<f64>,
}

impl CentreActions {
    fn fill(&mut self, dict: &Dictionary, task: &dyn ContinuousTask, theta: &[f64]) {
        let m = dict.len();
        self.actions.clear();
        self.actions
            .extend((0..m).map(|i| task.action(theta, dict.centre(i))));
        self.order.clear();
        self.order.extend(0..m);
        let actions = &self.actions;
        self.order
            .sort_unstable_by(|&a, &b| actions[a].total_cmp(&actions[b]).then(a.cmp(&b)));
        self.sorted.clear();
        self.sorted.extend(self.order.iter().map(|&j| actions[j]));
    }

    /// The centres whose action may lie within `width` of `a` (a slightly wider run, so that
    /// rounding never drops one; the kernel decides the rest), in increasing action order.
    fn near(&self, a: f64, width: f64) -> &[usize] {
        let slack = 1e-9 * (1.0 + a.abs() + width);
        let lo = self.sorted.partition_point(|&x| x < a - width - slack);
        let hi = self.sorted.partition_point(|&x| x <= a + width + slack);
        &self.order[lo..hi.max(lo)]
    }
}

/// A dictionary of representative states with the data window's transitions assigned to
/// their nearest centre: the support of λ and w in the continuous reading of Eq. 2 (module
/// docs). Public so that its terms can be inspected and checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Dictionary {
    centres: Vec<f64>,
    data: WindowData,
    /// CSR: the transitions assigned to centre i are `members[offsets[i]..offsets[i + 1]]`.
    offsets: Vec<usize>,
    members: Vec<usize>,
}

/// The regularised Bellman fit of one policy on the dictionary (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct DictionaryFit {
    /// The weights `w` (one per centre).
    pub weights: Vec<f64>,
    /// The centres with kept transitions (the rows `A` of the fit), increasing.
    pub rows: Vec<usize>,
    /// The residual `(B w − R̂)_i` for each row of `rows`.
    pub residual: Vec<f64>,
    /// `R̂_i`, the mean reward of the kept transitions, for each row of `rows`.
    pub rewards: Vec<f64>,
    /// The mean absolute residual: the Bellman error per transition compared with ε.
    pub per_transition: f64,
    /// The shift σ added to the Gram in the penalty (0 when the RKHS closed form exists).
    pub shift: f64,
}

impl Dictionary {
    /// A dictionary with the given centres (row-major, `task.obs_dim()` wide) over the logged
    /// transitions of `rollouts`, each assigned to its nearest centre in the task's
    /// `state_scale`. Errors: no centre, centres not a whole number of observations, a rollout
    /// of another observation length.
    pub fn from_rollouts(
        task: &dyn ContinuousTask,
        centres: Vec<f64>,
        rollouts: &[Rollout],
    ) -> Result<Dictionary, SearchError> {
        let obs_dim = task.obs_dim();
        for r in rollouts {
            r.validate(obs_dim)?;
        }
        Dictionary::new(task, centres, WindowData::from_window(rollouts, obs_dim))
    }

    fn new(
        task: &dyn ContinuousTask,
        centres: Vec<f64>,
        data: WindowData,
    ) -> Result<Dictionary, SearchError> {
        let obs_dim = task.obs_dim();
        if centres.is_empty() || !centres.len().is_multiple_of(obs_dim) {
            return Err(SearchError::param(
                "centres",
                centres.len(),
                "a dictionary is a non-empty whole number of observations",
            ));
        }
        let inv = inverse(&task.state_scale());
        let m = centres.len() / obs_dim;
        let owner: Vec<usize> =
            (0..data.len())
                .map(|t| {
                    let s = data.state(t);
                    (0..m)
                        .min_by(|&a, &b| {
                            dist2(s, &centres[a * obs_dim..(a + 1) * obs_dim], &inv).total_cmp(
                                &dist2(s, &centres[b * obs_dim..(b + 1) * obs_dim], &inv),
                            )
                        })
                        .expect("m ≥ 1")
                })
                .collect();
        let mut offsets = vec![0; m + 1];
        for &o in &owner {
            offsets[o + 1] += 1;
        }
        for i in 0..m {
            offsets[i + 1] += offsets[i];
        }
        let mut fill = offsets.clone();
        let mut members = vec![0; owner.len()];
        for (t, &o) in owner.iter().enumerate() {
            members[fill[o]] = t;
            fill[o] += 1;
        }
        Ok(Dictionary {
            centres,
            data,
            offsets,
            members,
        })
    }

    /// Number of centres m.
    pub fn len(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Whether there is no centre (never, for a constructed dictionary).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Centre i.
    pub fn centre(&self, i: usize) -> &[f64] {
        let d = self.data.obs_dim;
        &self.centres[i * d..(i + 1) * d]
    }

    /// The indices (into the logged transitions, in order) assigned to centre i.
    pub fn members(&self, i: usize) -> &[usize] {
        &self.members[self.offsets[i]..self.offsets[i + 1]]
    }

    /// `V_Θ(s) = Σ_j K((s, π_Θ(s)), (c_j, a_j)) w_j`.
    fn value(
        &self,
        task: &dyn ContinuousTask,
        theta: &[f64],
        s: &[f64],
        actions: &CentreActions,
        w: &[f64],
    ) -> f64 {
        let a = task.action(theta, s);
        actions
            .near(a, task.action_width())
            .iter()
            .filter(|&&j| w[j] != 0.0)
            .map(|&j| task.kernel(s, a, self.centre(j), actions.actions[j]) * w[j])
            .sum()
    }

    /// `f_i(Θ) = (K_Θ w)_i − γ (T̂_Θ K′_Θ w)_i` at centre i (`actions` = the centres'
    /// actions), or `None` where centre i has no kept transition.
    fn constraint_at(
        &self,
        task: &dyn ContinuousTask,
        theta: &[f64],
        i: usize,
        actions: &CentreActions,
        w: &[f64],
        gamma: f64,
    ) -> Option<f64> {
        let (c, a) = (self.centre(i), actions.actions[i]);
        let width = task.action_width();
        let (mut kept, mut next_value) = (0usize, 0.0);
        for &t in self.members(i) {
            if (self.data.actions[t] - a).abs() <= width {
                kept += 1;
                if !self.data.terminal[t] {
                    next_value += self.value(task, theta, self.data.next_state(t), actions, w);
                }
            }
        }
        if kept == 0 {
            return None;
        }
        let kw: f64 = actions
            .near(a, width)
            .iter()
            .map(|&j| task.kernel(c, a, self.centre(j), actions.actions[j]) * w[j])
            .sum();
        Some(kw - gamma * next_value / kept as f64)
    }

    /// `f(Θ) = K_Θ w − γ T̂_Θ K′_Θ w` at every centre (`None` where no transition is kept);
    /// Errors: `w` not one entry per centre.
    pub fn constraint(
        &self,
        task: &dyn ContinuousTask,
        theta: &[f64],
        w: &[f64],
        gamma: f64,
    ) -> Result<Vec<Option<f64>>, SearchError> {
        if w.len() != self.len() {
            return Err(SearchError::len(
                "value weights (one per centre)",
                self.len(),
                w.len(),
            ));
        }
        let mut actions = CentreActions::default();
        actions.fill(self, task, theta);
        Ok((0..self.len())
            .map(|i| self.constraint_at(task, theta, i, &actions, w, gamma))
            .collect())
    }

    /// The bracket of Eq. 2 (module docs): `mean_i Q̂(c_i, a_i) + mean_i λ_i f_i(Θ)`, with
    /// `Q̂ = φ·wq`; the λ-term only where `dual = Some((λ, w))`.
    fn score(
        &self,
        task: &dyn ContinuousTask,
        theta: &[f64],
        wq: &[f64],
        dual: Option<(&[f64], &[f64])>,
        gamma: f64,
        scratch: &mut Scratch,
    ) -> f64 {
        let m = self.len();
        let q_dim = wq.len();
        scratch.actions.fill(self, task, theta);
        scratch.phi.resize(q_dim, 0.0);
        let mut q = 0.0;
        for i in 0..m {
            task.q_features(self.centre(i), scratch.actions.actions[i], &mut scratch.phi);
            q += scratch.phi.iter().zip(wq).map(|(a, b)| a * b).sum::<f64>();
        }
        let mut dual_term = 0.0;
        if let Some((lambda, w)) = dual {
            for i in 0..m {
                if lambda[i] != 0.0
                    && let Some(f) = self.constraint_at(task, theta, i, &scratch.actions, w, gamma)
                {
                    dual_term += lambda[i] * f;
                }
            }
        }
        (q + dual_term) / m as f64
    }

    /// The regularised L2 Bellman fit of `π_Θ` on the dictionary (module docs, "the
    /// Bellman-error test"), or `None` when no centre has a kept transition.
    pub fn bellman_fit(
        &self,
        task: &dyn ContinuousTask,
        theta: &[f64],
        gamma: f64,
        rho: f64,
    ) -> Result<Option<DictionaryFit>, SearchError> {
        let m = self.len();
        let mut centre_actions = CentreActions::default();
        centre_actions.fill(self, task, theta);
        let actions = &centre_actions.actions;
        let width = task.action_width();
        // The Gram K_Θ, evaluated on one triangle (the kernel is symmetric by contract).
        let mut gram = Mat::<f64>::zeros(m, m);
        for i in 0..m {
            for j in 0..=i {
                if (actions[i] - actions[j]).abs() > width {
                    continue;
                }
                let v = task.kernel(self.centre(i), actions[i], self.centre(j), actions[j]);
                gram[(i, j)] = v;
                gram[(j, i)] = v;
            }
        }
        // Rows A, their mean rewards, and the rows of B = K_Θ − γ T̂_Θ K′_Θ.
        let mut rows = Vec::new();
        let mut rewards = Vec::new();
        let mut b_rows: Vec<f64> = Vec::new();
        let mut next_row = vec![0.0; m];
        for i in 0..m {
            let a = actions[i];
            next_row.iter_mut().for_each(|v| *v = 0.0);
            let (mut kept, mut reward) = (0usize, 0.0);
            for &t in self.members(i) {
                if (self.data.actions[t] - a).abs() > width {
                    continue;
                }
                kept += 1;
                reward += self.data.rewards[t];
                if !self.data.terminal[t] {
                    let s = self.data.next_state(t);
                    let u = task.action(theta, s);
                    for &j in centre_actions.near(u, width) {
                        next_row[j] += task.kernel(s, u, self.centre(j), actions[j]);
                    }
                }
            }
            if kept == 0 {
                continue;
            }
            let scale = gamma / kept as f64;
            b_rows.extend((0..m).map(|j| gram[(i, j)] - scale * next_row[j]));
            rows.push(i);
            rewards.push(reward / kept as f64);
        }
        if rows.is_empty() {
            return Ok(None);
        }
        let n = rows.len();
        let b = Mat::from_fn(n, m, |r, j| b_rows[r * m + j]);
        if let Some((r, j)) = (0..n)
            .flat_map(|r| (0..m).map(move |j| (r, j)))
            .find(|&(r, j)| !b[(r, j)].is_finite())
        {
            return Err(SearchError::NonFinite {
                what: "Bellman fit matrix K − γT̂K′",
                at: format!("centre {}, column {j}", rows[r]),
                value: b[(r, j)],
            });
        }
        let mut normal = Mat::<f64>::zeros(m, m);
        matmul(
            normal.as_mut(),
            Accum::Replace,
            b.transpose(),
            b.as_ref(),
            1.0,
            Par::Seq,
        );
        let rhs_r = Mat::from_fn(n, 1, |r, _| rewards[r]);
        let mut rhs = Mat::<f64>::zeros(m, 1);
        matmul(
            rhs.as_mut(),
            Accum::Replace,
            b.transpose(),
            rhs_r.as_ref(),
            1.0,
            Par::Seq,
        );
        let mean_diag = (0..m)
            .map(|i| normal[(i, i)] + rho * gram[(i, i)])
            .sum::<f64>()
            / m as f64;
        let mut scratch = MemBuffer::new(cholesky_in_place_scratch::<f64>(
            m,
            Par::Seq,
            Default::default(),
        ));
        let mut shift = 0.0;
        let mut factor = Mat::<f64>::zeros(m, m);
        for attempt in 0..=24 {
            factor.copy_from(&normal);
            for i in 0..m {
                for j in 0..m {
                    factor[(i, j)] += rho * gram[(i, j)];
                }
                factor[(i, i)] += rho * shift;
            }
            let ok = cholesky_in_place(
                factor.as_mut(),
                LltRegularization {
                    dynamic_regularization_delta: 0.0,
                    dynamic_regularization_epsilon: 0.0,
                },
                Par::Seq,
                MemStack::new(&mut scratch),
                Default::default(),
            )
            .is_ok();
            if ok {
                break;
            }
            if attempt == 24 {
                return Err(SearchError::NonFinite {
                    what: "Bellman fit (no positive-definite shift of the normal equations)",
                    at: format!("shift {shift}"),
                    value: mean_diag,
                });
            }
            shift = if shift == 0.0 {
                1e-8 * mean_diag.max(f64::MIN_POSITIVE) / rho
            } else {
                shift * 10.0
            };
        }
        let mut sol = rhs;
        solve_in_place_with_conj(
            factor.as_ref(),
            Conj::No,
            sol.as_mut(),
            Par::Seq,
            MemStack::new(&mut MemBuffer::new(faer::dyn_stack::StackReq::EMPTY)),
        );
        let weights: Vec<f64> = (0..m).map(|j| sol[(j, 0)]).collect();
        let mut bw = Mat::<f64>::zeros(n, 1);
        matmul(
            bw.as_mut(),
            Accum::Replace,
            b.as_ref(),
            sol.as_ref(),
            1.0,
            Par::Seq,
        );
        let residual: Vec<f64> = (0..n).map(|r| bw[(r, 0)] - rewards[r]).collect();
        let per_transition = residual.iter().map(|r| r.abs()).sum::<f64>() / n as f64;
        Ok(Some(DictionaryFit {
            weights,
            rows,
            residual,
            rewards,
            per_transition,
            shift,
        }))
    }

    /// LSTD-Q of `π_Θ` on the logged transitions (step 4): `φ(s, a)` against
    /// `φ(s′, π_Θ(s′))`, terminal transitions not bootstrapped.
    fn lstd_q(
        &self,
        task: &dyn ContinuousTask,
        theta: &[f64],
        params: &ValidLstdParams,
    ) -> Result<Vec<f64>, SearchError> {
        let (n, q) = (self.data.len(), task.q_dim());
        let mut phi = Mat::<f64>::zeros(n, q);
        let mut phi_next = Mat::<f64>::zeros(n, q);
        let mut row = vec![0.0; q];
        for t in 0..n {
            task.q_features(self.data.state(t), self.data.actions[t], &mut row);
            for (j, v) in row.iter().enumerate() {
                phi[(t, j)] = *v;
            }
            if !self.data.terminal[t] {
                let s = self.data.next_state(t);
                task.q_features(s, task.action(theta, s), &mut row);
                for (j, v) in row.iter().enumerate() {
                    phi_next[(t, j)] = *v;
                }
            }
        }
        Ok(lstd(
            phi.as_ref(),
            phi_next.as_ref(),
            &self.data.rewards,
            &self.data.terminal,
            params,
        )?
        .weights)
    }
}
