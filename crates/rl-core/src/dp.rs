//! Exact and soft dynamic programming on finite MDPs.
//!
//! Every routine follows the conventions of [`FiniteMdp`]: actions at `t = 0, …, H − 1`, states
//! at `t = 0, …, H`, `V_H = 0`, return `Σ_{t<H} γᵗ r(s_t, a_t)`. Tables are row-major: values
//! `V_t` are `S` numbers, action values `Q_t` are `S × A` (entry `s · A + a`), and the
//! time-indexed tables stack them with `t` slowest.
//!
//! - [`evaluate_policy`], [`backward_induction`]: finite-horizon Bellman recursions
//!   `Q_t = r + γ T V_{t+1}`, with `V_t = Σ_a π_t(a | s) Q_t(s, a)` or `V_t = max_a Q_t(s, a)`.
//! - [`evaluate_discounted`], [`value_iteration`]: the infinite-horizon discounted problem
//!   (`γ < 1`, `H` ignored), by an exact linear solve and by successive approximation.
//! - [`soft_backward_induction`]: maximum causal entropy backward induction (Ziebart 2010, the
//!   forward pass of MaxEnt IRL, paper §4.1 and docs/design.md §3).
//! - [`state_occupancy`], [`state_action_occupancy`], [`feature_expectations`]: the forward
//!   quantities, `d_t` and the feature expectations `φ^{π_{t:H}}` of paper §4.1.
//!
//! The transition tensor is applied through a [`Dynamics`], built once from the MDP, which
//! stores `T` as a CSR matrix or as a dense faer matrix (when it is dense enough for
//! matrix–vector products to win). The `*_with` variants take a prepared [`Dynamics`] and a
//! reward table, for callers that change the reward and keep the dynamics (MaxEnt IRL
//! changes θ every iteration). The `&FiniteMdp` functions are thin wrappers around them.

use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Accum, Mat, MatMut, MatRef, Par};

use crate::error::{RlError, check_finite, check_gamma};
use crate::mdp::FiniteMdp;
use crate::policy::{
    DeterministicPolicy, NonStationaryPolicy, StochasticPolicy, TabularPolicy, check_policy,
};

/// Fill ratio `nnz / (S · A · S)` from which [`Dynamics::new`] stores `T` densely. A dense
/// mat-vec streams 8 bytes per entry through SIMD kernels; CSR streams 12 bytes per stored entry
/// with an indirect load, so dense wins well before the tensor is full (measured in
/// `benches/benches/soft_dp.rs`).
pub const DENSE_FILL_RATIO: f64 = 0.25;

/// Largest number of states for which [`evaluate_discounted`] factorises `I − γ P_π` as a
/// dense matrix; beyond it the sparse LU of faer is used.
const DENSE_SOLVE_LIMIT: usize = 2048;

/// How a [`Dynamics`] stores the transition tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Representation {
    /// CSR rows `(s, a)`, as in the MDP.
    Sparse,
    /// A dense column-major faer matrix with `S · A` rows and `S` columns.
    Dense,
}

#[derive(Debug, Clone)]
enum Storage {
    Sparse {
        offsets: Vec<usize>,
        next: Vec<u32>,
        prob: Vec<f64>,
    },
    Dense(Mat<f64>),
}

/// The transition operator of a finite MDP with its discount, horizon and initial
/// distribution, prepared once for repeated dynamic programming with changing rewards.
///
/// Viewing `T` as an `(S · A) × S` matrix (row `s · A + a` is `T(s, a, ·)`), backups are
/// `T v` and forward passes are `Tᵀ w`.
#[derive(Debug, Clone)]
pub struct Dynamics {
    n_states: usize,
    n_actions: usize,
    gamma: f64,
    horizon: usize,
    init: Vec<f64>,
    storage: Storage,
}

impl Dynamics {
    /// Prepares the MDP's dynamics, dense when at least [`DENSE_FILL_RATIO`] of the tensor is
    /// stored, sparse otherwise.
    pub fn new(mdp: &FiniteMdp) -> Dynamics {
        let full = (mdp.num_states() * mdp.num_actions()) as f64 * mdp.num_states() as f64;
        let repr = if mdp.nnz() as f64 >= DENSE_FILL_RATIO * full {
            Representation::Dense
        } else {
            Representation::Sparse
        };
        Dynamics::with_representation(mdp, repr)
    }

    /// Prepares the MDP's dynamics in the representation asked for.
    pub fn with_representation(mdp: &FiniteMdp, repr: Representation) -> Dynamics {
        let (offsets, next, prob) = mdp.transitions_csr();
        let (s_count, a_count) = (mdp.num_states(), mdp.num_actions());
        let storage = match repr {
            Representation::Sparse => Storage::Sparse {
                offsets: offsets.to_vec(),
                next: next.to_vec(),
                prob: prob.to_vec(),
            },
            Representation::Dense => {
                let mut t = Mat::<f64>::zeros(s_count * a_count, s_count);
                for row in 0..s_count * a_count {
                    for k in offsets[row]..offsets[row + 1] {
                        t[(row, next[k] as usize)] = prob[k];
                    }
                }
                Storage::Dense(t)
            }
        };
        Dynamics {
            n_states: s_count,
            n_actions: a_count,
            gamma: mdp.gamma(),
            horizon: mdp.horizon(),
            init: mdp.init().to_vec(),
            storage,
        }
    }

    /// The representation chosen.
    pub fn representation(&self) -> Representation {
        match self.storage {
            Storage::Sparse { .. } => Representation::Sparse,
            Storage::Dense(_) => Representation::Dense,
        }
    }

    /// Number of states `S`.
    pub fn num_states(&self) -> usize {
        self.n_states
    }

    /// Number of actions `A`.
    pub fn num_actions(&self) -> usize {
        self.n_actions
    }

    /// The discount factor γ (the MDP's).
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// The horizon `H` (the MDP's).
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The initial distribution `d₀` (the MDP's).
    pub fn init(&self) -> &[f64] {
        &self.init
    }

    /// The same dynamics with another discount factor γ ∈ [0, 1].
    pub fn with_gamma(mut self, gamma: f64) -> Result<Dynamics, RlError> {
        check_gamma(gamma)?;
        self.gamma = gamma;
        Ok(self)
    }

    /// `dst += alpha · T src`, with `src` row-major `S × d` and `dst` row-major `(S·A) × d`.
    fn backup_add(&self, src: &[f64], dst: &mut [f64], d: usize, alpha: f64) {
        debug_assert_eq!(src.len(), self.n_states * d);
        debug_assert_eq!(dst.len(), self.n_states * self.n_actions * d);
        match &self.storage {
            Storage::Dense(t) => matmul(
                MatMut::from_row_major_slice_mut(dst, t.nrows(), d),
                Accum::Add,
                t.as_ref(),
                MatRef::from_row_major_slice(src, self.n_states, d),
                alpha,
            ),
            Storage::Sparse {
                offsets,
                next,
                prob,
            } => {
                if d == 1 {
                    for (row, out) in dst.iter_mut().enumerate() {
                        let r = offsets[row]..offsets[row + 1];
                        let acc: f64 = next[r.clone()]
                            .iter()
                            .zip(&prob[r])
                            .map(|(&s2, &p)| p * src[s2 as usize])
                            .sum();
                        *out += alpha * acc;
                    }
                } else {
                    for (row, out) in dst.chunks_exact_mut(d).enumerate() {
                        for k in offsets[row]..offsets[row + 1] {
                            let w = alpha * prob[k];
                            let s2 = next[k] as usize;
                            for (o, &x) in out.iter_mut().zip(&src[s2 * d..(s2 + 1) * d]) {
                                *o += w * x;
                            }
                        }
                    }
                }
            }
        }
    }

    /// `dst = Tᵀ src`, with `src` of `S · A` entries and `dst` of `S`: pushes a state–action
    /// measure one step forward.
    fn push_forward(&self, src: &[f64], dst: &mut [f64]) {
        debug_assert_eq!(src.len(), self.n_states * self.n_actions);
        debug_assert_eq!(dst.len(), self.n_states);
        match &self.storage {
            Storage::Dense(t) => matmul(
                MatMut::from_column_major_slice_mut(dst, self.n_states, 1),
                Accum::Replace,
                t.transpose(),
                MatRef::from_column_major_slice(src, t.nrows(), 1),
                1.0,
            ),
            Storage::Sparse {
                offsets,
                next,
                prob,
            } => {
                dst.fill(0.0);
                for (row, &w) in src.iter().enumerate() {
                    if w != 0.0 {
                        let r = offsets[row]..offsets[row + 1];
                        for (&s2, &p) in next[r.clone()].iter().zip(&prob[r]) {
                            dst[s2 as usize] += w * p;
                        }
                    }
                }
            }
        }
    }

    fn check_reward(&self, reward: &[f64]) -> Result<(), RlError> {
        let n = self.n_states * self.n_actions;
        if reward.len() != n {
            return Err(RlError::len("rewards (S·A)", n, reward.len()));
        }
        for (k, &x) in reward.iter().enumerate() {
            check_finite("reward", x, || {
                format!(
                    "state {}, action {}",
                    k / self.n_actions,
                    k % self.n_actions
                )
            })?;
        }
        Ok(())
    }

    /// The shape checks of [`check_policy`] against the prepared dynamics.
    fn check_policy<P: TabularPolicy + ?Sized>(&self, policy: &P) -> Result<(), RlError> {
        if policy.num_states() != self.n_states {
            return Err(RlError::len(
                "policy states (the MDP's states)",
                self.n_states,
                policy.num_states(),
            ));
        }
        if policy.num_actions() != self.n_actions {
            return Err(RlError::len(
                "policy actions (the MDP's actions)",
                self.n_actions,
                policy.num_actions(),
            ));
        }
        if let Some(h) = policy.steps()
            && h != self.horizon
        {
            return Err(RlError::HorizonMismatch {
                expected: self.horizon,
                got: h,
            });
        }
        Ok(())
    }
}

/// Sequential faer product: the problems are small enough that threading costs more than it
/// saves, and callers parallelise over problems.
fn matmul(
    dst: MatMut<'_, f64>,
    beta: Accum,
    lhs: MatRef<'_, f64>,
    rhs: MatRef<'_, f64>,
    alpha: f64,
) {
    faer::linalg::matmul::matmul(dst, beta, lhs, rhs, alpha, Par::Seq);
}

/// Finite-horizon values `V_t` (`t = 0, …, H`, with `V_H = 0`) and action values `Q_t`
/// (`t = 0, …, H − 1`).
#[derive(Debug, Clone, PartialEq)]
pub struct FiniteValues {
    n_states: usize,
    n_actions: usize,
    horizon: usize,
    v: Vec<f64>,
    q: Vec<f64>,
}

impl FiniteValues {
    fn zeros(n_states: usize, n_actions: usize, horizon: usize) -> FiniteValues {
        FiniteValues {
            n_states,
            n_actions,
            horizon,
            v: vec![0.0; (horizon + 1) * n_states],
            q: vec![0.0; horizon * n_states * n_actions],
        }
    }

    /// `V_t`, `S` numbers; `V_H = 0`.
    ///
    /// # Panics
    /// If `t > H`.
    pub fn v(&self, t: usize) -> &[f64] {
        &self.v[t * self.n_states..(t + 1) * self.n_states]
    }

    /// `Q_t`, row-major `S × A`.
    ///
    /// # Panics
    /// If `t ≥ H`.
    pub fn q(&self, t: usize) -> &[f64] {
        let sa = self.n_states * self.n_actions;
        &self.q[t * sa..(t + 1) * sa]
    }

    /// The horizon `H`.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Number of states `S`.
    pub fn num_states(&self) -> usize {
        self.n_states
    }

    /// Number of actions `A`.
    pub fn num_actions(&self) -> usize {
        self.n_actions
    }

    /// All values, `(H + 1) × S`, `V_0` first.
    pub fn v_table(&self) -> &[f64] {
        &self.v
    }

    /// All action values, `H × S × A`, `Q_0` first.
    pub fn q_table(&self) -> &[f64] {
        &self.q
    }

    /// The tables `(V, Q)`, consumed.
    pub fn into_tables(self) -> (Vec<f64>, Vec<f64>) {
        (self.v, self.q)
    }

    /// `Q_t = r + γ T V_{t+1}` into the table of step `t`.
    fn backup(&mut self, dynamics: &Dynamics, reward: &[f64], t: usize) {
        let (s_count, sa) = (self.n_states, self.n_states * self.n_actions);
        let q = &mut self.q[t * sa..(t + 1) * sa];
        q.copy_from_slice(reward);
        // V_H = 0: the last step's action values are the rewards.
        if t + 1 < self.horizon && dynamics.gamma != 0.0 {
            let v_next = &self.v[(t + 1) * s_count..(t + 2) * s_count];
            dynamics.backup_add(v_next, q, 1, dynamics.gamma);
        }
    }
}

/// Finite-horizon evaluation of `policy` (stationary or non-stationary, shapes checked with
/// [`check_policy`]) with the MDP's γ and `H`:
/// `Q_t(s, a) = r(s, a) + γ Σ_{s′} T(s, a, s′) V_{t+1}(s′)`, `V_t(s) = Σ_a π_t(a | s) Q_t(s, a)`.
pub fn evaluate_policy<P: TabularPolicy + ?Sized>(
    mdp: &FiniteMdp,
    policy: &P,
) -> Result<FiniteValues, RlError> {
    check_policy(mdp, policy)?;
    evaluate_policy_with(&Dynamics::new(mdp), &mdp.reward_table(), policy)
}

/// [`evaluate_policy`] on prepared dynamics with the reward table `reward` (row-major `S × A`).
pub fn evaluate_policy_with<P: TabularPolicy + ?Sized>(
    dynamics: &Dynamics,
    reward: &[f64],
    policy: &P,
) -> Result<FiniteValues, RlError> {
    dynamics.check_reward(reward)?;
    dynamics.check_policy(policy)?;
    let (s_count, a_count, h) = (dynamics.n_states, dynamics.n_actions, dynamics.horizon);
    let mut out = FiniteValues::zeros(s_count, a_count, h);
    let mut probs = vec![0.0; a_count];
    for t in (0..h).rev() {
        out.backup(dynamics, reward, t);
        let sa = s_count * a_count;
        let (v, q) = (
            &mut out.v[t * s_count..(t + 1) * s_count],
            &out.q[t * sa..(t + 1) * sa],
        );
        for (s, (vs, qs)) in v.iter_mut().zip(q.chunks_exact(a_count)).enumerate() {
            policy.probs_into(t, s, &mut probs);
            *vs = probs.iter().zip(qs).map(|(p, q)| p * q).sum();
        }
    }
    Ok(out)
}

/// The optimal finite-horizon values and a non-stationary deterministic policy attaining them.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimalPolicy {
    /// `V*_t` and `Q*_t`.
    pub values: FiniteValues,
    /// `π*_t(s) = argmax_a Q*_t(s, a)`, the lowest action index among exact ties.
    pub policy: NonStationaryPolicy<DeterministicPolicy>,
}

/// Index of the first maximum of a non-empty row (exact ties go to the lowest index).
fn argmax(row: &[f64]) -> (usize, f64) {
    let mut best = (0, row[0]);
    for (a, &x) in row.iter().enumerate().skip(1) {
        if x > best.1 {
            best = (a, x);
        }
    }
    best
}

/// Backward induction (finite-horizon Bellman optimality, the MDP's γ and `H`):
/// `Q*_t = r + γ T V*_{t+1}`, `V*_t(s) = max_a Q*_t(s, a)`, `V*_H = 0`. Among actions with
/// exactly equal `Q*_t(s, a)` the policy takes the lowest index.
pub fn backward_induction(mdp: &FiniteMdp) -> Result<OptimalPolicy, RlError> {
    backward_induction_with(&Dynamics::new(mdp), &mdp.reward_table())
}

/// [`backward_induction`] on prepared dynamics with the reward table `reward` (row-major
/// `S × A`).
pub fn backward_induction_with(
    dynamics: &Dynamics,
    reward: &[f64],
) -> Result<OptimalPolicy, RlError> {
    dynamics.check_reward(reward)?;
    let (s_count, a_count, h) = (dynamics.n_states, dynamics.n_actions, dynamics.horizon);
    let mut values = FiniteValues::zeros(s_count, a_count, h);
    let mut rules = Vec::with_capacity(h);
    for t in (0..h).rev() {
        values.backup(dynamics, reward, t);
        let sa = s_count * a_count;
        let (v, q) = (
            &mut values.v[t * s_count..(t + 1) * s_count],
            &values.q[t * sa..(t + 1) * sa],
        );
        let mut actions = Vec::with_capacity(s_count);
        for (vs, qs) in v.iter_mut().zip(q.chunks_exact(a_count)) {
            let (a, best) = argmax(qs);
            *vs = best;
            actions.push(a as u32);
        }
        rules.push(DeterministicPolicy::new(a_count, actions)?);
    }
    rules.reverse();
    Ok(OptimalPolicy {
        values,
        policy: NonStationaryPolicy::new(rules)?,
    })
}

fn check_discounted(gamma: f64) -> Result<(), RlError> {
    if gamma < 1.0 {
        Ok(())
    } else {
        Err(RlError::param(
            "gamma",
            gamma,
            "the infinite-horizon discounted solvers need γ < 1",
        ))
    }
}

/// The infinite-horizon discounted values `V^π` of a stationary policy, by the exact linear
/// solve `(I − γ P_π) V = r_π` with `P_π(s, s′) = Σ_a π(a | s) T(s, a, s′)` and
/// `r_π(s) = Σ_a π(a | s) r(s, a)` (LU with partial pivoting; dense up to 2048 states, faer's
/// sparse LU beyond). `H` is ignored. Errors: γ = 1 (the system may be singular), a
/// non-stationary policy, shapes that do not fit.
pub fn evaluate_discounted<P: TabularPolicy + ?Sized>(
    mdp: &FiniteMdp,
    policy: &P,
) -> Result<Vec<f64>, RlError> {
    check_discounted(mdp.gamma())?;
    if let Some(h) = policy.steps() {
        return Err(RlError::param(
            "policy",
            format!("non-stationary with {h} steps"),
            "the discounted evaluation needs a stationary policy",
        ));
    }
    check_policy(mdp, policy)?;
    let (s_count, a_count, gamma) = (mdp.num_states(), mdp.num_actions(), mdp.gamma());
    let mut probs = vec![0.0; a_count];
    let mut r_pi = vec![0.0; s_count];
    // Rows of −γ P_π, merged per state: (s, s′, value).
    let mut entries: Vec<(usize, usize, f64)> = Vec::with_capacity(mdp.nnz() + s_count);
    for (s, r_s) in r_pi.iter_mut().enumerate() {
        policy.probs_into(0, s, &mut probs);
        entries.push((s, s, 1.0));
        for (a, &p) in probs.iter().enumerate() {
            if p != 0.0 {
                *r_s += p * mdp.reward(s, a);
                let (next, prob) = mdp.successors(s, a);
                entries.extend(
                    next.iter()
                        .zip(prob)
                        .map(|(&s2, &t)| (s, s2 as usize, -gamma * p * t)),
                );
            }
        }
    }
    let v = if s_count <= DENSE_SOLVE_LIMIT {
        let mut m = Mat::<f64>::zeros(s_count, s_count);
        for &(i, j, x) in &entries {
            m[(i, j)] += x;
        }
        let lu = m.partial_piv_lu();
        let rhs = MatRef::from_column_major_slice(&r_pi, s_count, 1);
        let x = lu.solve(rhs);
        x.col(0).iter().copied().collect::<Vec<f64>>()
    } else {
        let triplets: Vec<Triplet<usize, usize, f64>> = entries
            .iter()
            .map(|&(i, j, x)| Triplet::new(i, j, x))
            .collect();
        let m = SparseColMat::<usize, f64>::try_new_from_triplets(s_count, s_count, &triplets)
            .map_err(|_| RlError::Singular {
                what: "I − γ P_π (sparse assembly)",
            })?;
        let lu = m.sp_lu().map_err(|_| RlError::Singular {
            what: "I − γ P_π"
        })?;
        let rhs = MatRef::from_column_major_slice(&r_pi, s_count, 1);
        let x = lu.solve(rhs);
        x.col(0).iter().copied().collect::<Vec<f64>>()
    };
    if v.iter().any(|x| !x.is_finite()) {
        return Err(RlError::Singular {
            what: "I − γ P_π"
        });
    }
    Ok(v)
}

/// Hyper-parameters of [`value_iteration`]; [`ValueIterationParams::check`] validates them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValueIterationParams {
    /// Stop when the sup-norm residual `‖V_{k+1} − V_k‖∞` is at most this (finite, > 0).
    /// Default `1e-10`.
    pub tolerance: f64,
    /// Stop after this many sweeps (≥ 1). Default `100_000`.
    pub max_iterations: usize,
}

impl Default for ValueIterationParams {
    fn default() -> Self {
        ValueIterationParams {
            tolerance: 1e-10,
            max_iterations: 100_000,
        }
    }
}

impl ValueIterationParams {
    /// Validates: `tolerance` finite and > 0, `max_iterations ≥ 1`.
    pub fn check(&self) -> Result<ValidValueIterationParams, RlError> {
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(RlError::param(
                "tolerance",
                self.tolerance,
                "must be finite and > 0",
            ));
        }
        if self.max_iterations == 0 {
            return Err(RlError::param("max_iterations", 0, "must be ≥ 1"));
        }
        Ok(ValidValueIterationParams(*self))
    }
}

/// Validated [`ValueIterationParams`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidValueIterationParams(ValueIterationParams);

impl ValidValueIterationParams {
    /// The residual tolerance.
    pub fn tolerance(&self) -> f64 {
        self.0.tolerance
    }

    /// The sweep limit.
    pub fn max_iterations(&self) -> usize {
        self.0.max_iterations
    }
}

/// The result of [`value_iteration`].
///
/// With `ε` = [`ValueIteration::residual`] `= ‖V_{k+1} − V_k‖∞` of the last sweep, the
/// γ-contraction of the Bellman operator gives (Puterman 1994, Thm. 6.3.1)
/// `‖v − V*‖∞ ≤ γ ε / (1 − γ)` and, for the greedy policy, `‖V^π − v‖∞ ≤ γ ε / (1 − γ)`, hence
/// `‖V^π − V*‖∞ ≤ 2 γ ε / (1 − γ)`.
#[derive(Debug, Clone, PartialEq)]
pub struct ValueIteration {
    /// `V_{k+1} = max_a q`, `S` numbers.
    pub v: Vec<f64>,
    /// The last sweep's `q = r + γ T V_k`, row-major `S × A`.
    pub q: Vec<f64>,
    /// The greedy policy `argmax_a q(s, a)` (lowest index among exact ties).
    pub policy: DeterministicPolicy,
    /// Number of sweeps done.
    pub iterations: usize,
    /// `‖V_{k+1} − V_k‖∞` of the last sweep.
    pub residual: f64,
    /// Whether the residual reached the tolerance within the sweep limit.
    pub converged: bool,
}

impl ValueIteration {
    /// The guaranteed bound `γ ε / (1 − γ)` on `‖v − V*‖∞` and on `‖V^π − v‖∞` for the greedy
    /// policy π, given the discount γ the iteration ran with.
    pub fn error_bound(&self, gamma: f64) -> f64 {
        gamma * self.residual / (1.0 - gamma)
    }
}

/// Value iteration for the infinite-horizon discounted problem (γ < 1, `H` ignored), from
/// `V_0 = 0`: `V_{k+1}(s) = max_a [r(s, a) + γ Σ_{s′} T(s, a, s′) V_k(s′)]` until
/// `‖V_{k+1} − V_k‖∞ ≤ tolerance` or the sweep limit; see [`ValueIteration`] for the bounds.
/// Not converging within the limit is reported by [`ValueIteration::converged`], not as an
/// error.
pub fn value_iteration(
    mdp: &FiniteMdp,
    params: &ValidValueIterationParams,
) -> Result<ValueIteration, RlError> {
    check_discounted(mdp.gamma())?;
    let dynamics = Dynamics::new(mdp);
    let reward = mdp.reward_table();
    let (s_count, a_count, gamma) = (mdp.num_states(), mdp.num_actions(), mdp.gamma());
    let mut v = vec![0.0; s_count];
    let mut q = vec![0.0; s_count * a_count];
    let mut actions = vec![0u32; s_count];
    let (mut iterations, mut residual, mut converged) = (0, f64::INFINITY, false);
    while iterations < params.max_iterations() {
        q.copy_from_slice(&reward);
        dynamics.backup_add(&v, &mut q, 1, gamma);
        residual = 0.0;
        for ((vs, act), qs) in v.iter_mut().zip(&mut actions).zip(q.chunks_exact(a_count)) {
            let (a, best) = argmax(qs);
            residual = f64::max(residual, (best - *vs).abs());
            *vs = best;
            *act = a as u32;
        }
        iterations += 1;
        if residual <= params.tolerance() {
            converged = true;
            break;
        }
    }
    Ok(ValueIteration {
        v,
        q,
        policy: DeterministicPolicy::new(a_count, actions)?,
        iterations,
        residual,
        converged,
    })
}

/// The solution of maximum causal entropy (soft) backward induction: soft values, soft
/// action values and the log-policy of every step. It is itself a non-stationary
/// [`TabularPolicy`] (`π_t(a | s) = exp(log π_t(a | s))`).
#[derive(Debug, Clone, PartialEq)]
pub struct SoftSolution {
    values: FiniteValues,
    temperature: f64,
    log_pi: Vec<f64>,
    pi: Vec<f64>,
}

impl SoftSolution {
    /// Soft `V_t`, `S` numbers (`V_H = 0`).
    pub fn v(&self, t: usize) -> &[f64] {
        self.values.v(t)
    }

    /// Soft `Q_t`, row-major `S × A`.
    pub fn q(&self, t: usize) -> &[f64] {
        self.values.q(t)
    }

    /// `log π_t(a | s) = (Q_t(s, a) − V_t(s)) / τ`, row-major `S × A`.
    ///
    /// # Panics
    /// If `t ≥ H`.
    pub fn log_pi(&self, t: usize) -> &[f64] {
        let sa = self.values.n_states * self.values.n_actions;
        &self.log_pi[t * sa..(t + 1) * sa]
    }

    /// `π_t(a | s)`, row-major `S × A`.
    ///
    /// # Panics
    /// If `t ≥ H`.
    pub fn pi(&self, t: usize) -> &[f64] {
        let sa = self.values.n_states * self.values.n_actions;
        &self.pi[t * sa..(t + 1) * sa]
    }

    /// The soft values and action values.
    pub fn values(&self) -> &FiniteValues {
        &self.values
    }

    /// The temperature τ.
    pub fn temperature(&self) -> f64 {
        self.temperature
    }

    /// The horizon `H`.
    pub fn horizon(&self) -> usize {
        self.values.horizon
    }

    /// The soft policy as `π_{0:H}` of stationary stochastic rules.
    pub fn policy(&self) -> NonStationaryPolicy<StochasticPolicy> {
        let (s, a) = (self.values.n_states, self.values.n_actions);
        let rules = (0..self.values.horizon)
            .map(|t| StochasticPolicy::new(s, a, self.pi(t).to_vec()))
            .collect::<Result<Vec<_>, _>>();
        // Each row is a softmax, normalised to rounding: the rules are valid by construction.
        match rules.and_then(NonStationaryPolicy::new) {
            Ok(p) => p,
            Err(e) => unreachable!("soft policy rows are distributions: {e}"),
        }
    }
}

impl TabularPolicy for SoftSolution {
    fn num_states(&self) -> usize {
        self.values.n_states
    }
    fn num_actions(&self) -> usize {
        self.values.n_actions
    }
    fn steps(&self) -> Option<usize> {
        Some(self.values.horizon)
    }
    fn probs_into(&self, t: usize, s: usize, out: &mut [f64]) {
        let a = self.values.n_actions;
        out.copy_from_slice(&self.pi(t)[s * a..(s + 1) * a]);
    }
}

fn check_temperature(temperature: f64) -> Result<(), RlError> {
    if temperature.is_finite() && temperature > 0.0 {
        Ok(())
    } else {
        Err(RlError::param(
            "temperature",
            temperature,
            "must be finite and > 0",
        ))
    }
}

/// Maximum causal entropy backward induction (Ziebart 2010, eqs. 9.1–9.3; the forward model of
/// MaxEnt IRL, paper §4.1 and docs/design.md §3) at temperature τ, with the MDP's γ and `H`, in the
/// convention of `imitation` 1.0.1's `mce_partition_fh` (which has τ = 1):
///
/// ```text
/// Q_{H−1}(s, a) = r(s, a)
/// V_t(s)        = τ · log Σ_a exp(Q_t(s, a) / τ)
/// Q_t(s, a)     = r(s, a) + γ Σ_{s′} T(s, a, s′) V_{t+1}(s′)      (t < H − 1)
/// π_t(a | s)    = exp((Q_t(s, a) − V_t(s)) / τ)
/// ```
///
/// The log-sum-exp subtracts the row maximum, so large rewards and small τ do not overflow.
/// As τ → 0 the soft values decrease to the optimal ones, with
/// `0 ≤ V^soft_t − V*_t ≤ τ (H − t) log A`.
pub fn soft_backward_induction(mdp: &FiniteMdp, temperature: f64) -> Result<SoftSolution, RlError> {
    check_temperature(temperature)?;
    soft_backward_induction_with(&Dynamics::new(mdp), &mdp.reward_table(), temperature)
}

/// [`soft_backward_induction`] on prepared dynamics with the reward table `reward` (row-major
/// `S × A`; a state reward `r(s)` is repeated over the actions).
pub fn soft_backward_induction_with(
    dynamics: &Dynamics,
    reward: &[f64],
    temperature: f64,
) -> Result<SoftSolution, RlError> {
    check_temperature(temperature)?;
    dynamics.check_reward(reward)?;
    let (s_count, a_count, h) = (dynamics.n_states, dynamics.n_actions, dynamics.horizon);
    let sa = s_count * a_count;
    let mut values = FiniteValues::zeros(s_count, a_count, h);
    let mut log_pi = vec![0.0; h * sa];
    let mut pi = vec![0.0; h * sa];
    let inv_tau = 1.0 / temperature;
    for t in (0..h).rev() {
        values.backup(dynamics, reward, t);
        let v = &mut values.v[t * s_count..(t + 1) * s_count];
        let q = &values.q[t * sa..(t + 1) * sa];
        let log_pi_t = &mut log_pi[t * sa..(t + 1) * sa];
        let pi_t = &mut pi[t * sa..(t + 1) * sa];
        for (((vs, qs), lp), p) in v
            .iter_mut()
            .zip(q.chunks_exact(a_count))
            .zip(log_pi_t.chunks_exact_mut(a_count))
            .zip(pi_t.chunks_exact_mut(a_count))
        {
            // τ log Σ exp(q/τ) = m + τ log Σ exp((q − m)/τ) with m = max q.
            let m = qs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let mut z = 0.0;
            for (pa, &qa) in p.iter_mut().zip(qs) {
                *pa = ((qa - m) * inv_tau).exp();
                z += *pa;
            }
            let log_z = z.ln();
            *vs = m + temperature * log_z;
            let inv_z = 1.0 / z;
            for ((la, pa), &qa) in lp.iter_mut().zip(p.iter_mut()).zip(qs) {
                *la = (qa - m) * inv_tau - log_z;
                *pa *= inv_z;
            }
        }
    }
    Ok(SoftSolution {
        values,
        temperature,
        log_pi,
        pi,
    })
}

/// The state–action measures `w_t(s, a) = d_t(s) π_t(a | s)` and the state distributions
/// `d_t`, filled forward: `d_0 = init`, `d_{t+1} = Tᵀ w_t`.
fn forward<P: TabularPolicy + ?Sized>(
    dynamics: &Dynamics,
    policy: &P,
    d: &mut [f64],
    mut w_out: Option<&mut [f64]>,
) {
    let (s_count, a_count, h) = (dynamics.n_states, dynamics.n_actions, dynamics.horizon);
    let sa = s_count * a_count;
    d[..s_count].copy_from_slice(&dynamics.init);
    let mut scratch = if w_out.is_some() {
        Vec::new()
    } else {
        vec![0.0; sa]
    };
    for t in 0..h {
        let w: &mut [f64] = match w_out.as_deref_mut() {
            Some(all) => &mut all[t * sa..(t + 1) * sa],
            None => &mut scratch,
        };
        let (cur, rest) = d[t * s_count..].split_at_mut(s_count);
        for (s, (ws, &ds)) in w.chunks_exact_mut(a_count).zip(cur.iter()).enumerate() {
            if ds == 0.0 {
                ws.fill(0.0);
            } else {
                policy.probs_into(t, s, ws);
                ws.iter_mut().for_each(|x| *x *= ds);
            }
        }
        dynamics.push_forward(w, &mut rest[..s_count]);
    }
}

/// The state distributions `d_t` of `policy` from the MDP's `d₀`, `t = 0, …, H`, as an
/// `(H + 1) × S` row-major table: `d_0 = d₀`,
/// `d_{t+1}(s′) = Σ_{s,a} d_t(s) π_t(a | s) T(s, a, s′)`.
///
/// Every row is a distribution, so the whole table sums to `H + 1` (the state at `t = H` is
/// counted, as in `imitation`'s `mce_occupancy_measures`).
pub fn state_occupancy<P: TabularPolicy + ?Sized>(
    mdp: &FiniteMdp,
    policy: &P,
) -> Result<Vec<f64>, RlError> {
    check_policy(mdp, policy)?;
    state_occupancy_with(&Dynamics::new(mdp), policy)
}

/// [`state_occupancy`] on prepared dynamics.
pub fn state_occupancy_with<P: TabularPolicy + ?Sized>(
    dynamics: &Dynamics,
    policy: &P,
) -> Result<Vec<f64>, RlError> {
    dynamics.check_policy(policy)?;
    let mut d = vec![0.0; (dynamics.horizon + 1) * dynamics.n_states];
    forward(dynamics, policy, &mut d, None);
    Ok(d)
}

/// The state–action occupancies `d_t(s) π_t(a | s)`, `t = 0, …, H − 1`, as an `H × S × A`
/// row-major table (each step sums to 1, the table to `H`).
pub fn state_action_occupancy<P: TabularPolicy + ?Sized>(
    mdp: &FiniteMdp,
    policy: &P,
) -> Result<Vec<f64>, RlError> {
    check_policy(mdp, policy)?;
    state_action_occupancy_with(&Dynamics::new(mdp), policy)
}

/// [`state_action_occupancy`] on prepared dynamics.
pub fn state_action_occupancy_with<P: TabularPolicy + ?Sized>(
    dynamics: &Dynamics,
    policy: &P,
) -> Result<Vec<f64>, RlError> {
    dynamics.check_policy(policy)?;
    let (s_count, sa, h) = (
        dynamics.n_states,
        dynamics.n_states * dynamics.n_actions,
        dynamics.horizon,
    );
    let mut d = vec![0.0; (h + 1) * s_count];
    let mut w = vec![0.0; h * sa];
    forward(dynamics, policy, &mut d, Some(&mut w));
    Ok(w)
}

/// The discounted visitation `Σ_{t=0}^{H} γᵗ d_t(s)` of a [`state_occupancy`] table
/// (`(H + 1) × S`; the state at `t = H` counts, as in `imitation`'s `Dcum`). γ ∈ [0, 1].
///
/// The occupancy recursion itself is never discounted; γ enters through the policy and
/// here. `imitation`'s `mce_occupancy_measures(env, discount=γ)` recomputes the soft policy
/// with γ = 1 unless one is passed; the discounted `Dcum` of its golden file
/// (`tests/golden.rs`) is that of the soft policy computed *with* γ, i.e.
/// `discounted_visitation(&state_occupancy(mdp, &soft_backward_induction(mdp, τ)?)?, S, γ)`.
pub fn discounted_visitation(
    occupancy: &[f64],
    n_states: usize,
    gamma: f64,
) -> Result<Vec<f64>, RlError> {
    check_gamma(gamma)?;
    if n_states == 0 || occupancy.is_empty() || !occupancy.len().is_multiple_of(n_states) {
        return Err(RlError::param(
            "n_states",
            n_states,
            "must be ≥ 1 and divide the occupancy table's length",
        ));
    }
    let mut out = vec![0.0; n_states];
    let mut g = 1.0;
    for row in occupancy.chunks_exact(n_states) {
        out.iter_mut().zip(row).for_each(|(o, &x)| *o += g * x);
        g *= gamma;
    }
    Ok(out)
}

/// A table of features on states or on state–action pairs, row-major.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FeatureTable<'a> {
    /// `φ(s)`, `S × dim`, received for every action taken in `s`.
    State {
        /// Number of features `d ≥ 1`.
        dim: usize,
        /// Row `s` is `φ(s)`.
        table: &'a [f64],
    },
    /// `φ(s, a)`, `(S · A) × dim`.
    StateAction {
        /// Number of features `d ≥ 1`.
        dim: usize,
        /// Row `s · A + a` is `φ(s, a)`.
        table: &'a [f64],
    },
}

impl FeatureTable<'_> {
    /// The number of features `d`.
    pub fn dim(&self) -> usize {
        match *self {
            FeatureTable::State { dim, .. } | FeatureTable::StateAction { dim, .. } => dim,
        }
    }

    /// Validates against `S` states and `A` actions; returns the `(S · A) × d` table of
    /// `φ(s, a)` (a state table repeated over the actions).
    fn state_action_table(&self, n_states: usize, n_actions: usize) -> Result<Vec<f64>, RlError> {
        let d = self.dim();
        if d == 0 {
            return Err(RlError::param("dim", 0, "feature tables need ≥ 1 feature"));
        }
        let (table, rows) = match *self {
            FeatureTable::State { table, .. } => (table, n_states),
            FeatureTable::StateAction { table, .. } => (table, n_states * n_actions),
        };
        if table.len() != rows * d {
            return Err(RlError::len("feature table entries", rows * d, table.len()));
        }
        for (k, &x) in table.iter().enumerate() {
            check_finite("feature", x, || format!("row {}, feature {}", k / d, k % d))?;
        }
        Ok(match self {
            FeatureTable::State { .. } => table
                .chunks_exact(d)
                .flat_map(|row| std::iter::repeat_n(row, n_actions).flatten().copied())
                .collect(),
            FeatureTable::StateAction { .. } => table.to_vec(),
        })
    }
}

/// The feature expectations of a policy (paper §4.1): per step and state,
/// `φ^{π_{t:H}}(s) = E[Σ_{k=t}^{H−1} γ^{k−t} φ(s_k, a_k) | s_t = s]`, and their expectation
/// under the initial distribution.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureExpectations {
    n_states: usize,
    dim: usize,
    horizon: usize,
    per_step: Vec<f64>,
    initial: Vec<f64>,
}

impl FeatureExpectations {
    /// `φ^{π_{t:H}}`, row-major `S × d` (zero at `t = H`).
    ///
    /// # Panics
    /// If `t > H`.
    pub fn at(&self, t: usize) -> &[f64] {
        let n = self.n_states * self.dim;
        &self.per_step[t * n..(t + 1) * n]
    }

    /// `Σ_s d₀(s) φ^{π_{0:H}}(s)`, `d` numbers.
    pub fn initial(&self) -> &[f64] {
        &self.initial
    }

    /// The number of features `d`.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The horizon `H`.
    pub fn horizon(&self) -> usize {
        self.horizon
    }
}

/// The feature expectations `φ^{π_{t:H}}` of `policy` for `t = 0, …, H` (paper §4.1) with the
/// MDP's γ, `H` and `d₀`, by the vector-valued policy evaluation
/// `Ψ_t(s, a) = φ(s, a) + γ Σ_{s′} T(s, a, s′) φ^{π_{t+1:H}}(s′)`,
/// `φ^{π_{t:H}}(s) = Σ_a π_t(a | s) Ψ_t(s, a)`, `φ^{π_{H:H}} = 0` (one matrix product with
/// `d` columns per step).
pub fn feature_expectations<P: TabularPolicy + ?Sized>(
    mdp: &FiniteMdp,
    policy: &P,
    features: FeatureTable<'_>,
) -> Result<FeatureExpectations, RlError> {
    check_policy(mdp, policy)?;
    feature_expectations_with(&Dynamics::new(mdp), policy, features)
}

/// [`feature_expectations`] on prepared dynamics.
pub fn feature_expectations_with<P: TabularPolicy + ?Sized>(
    dynamics: &Dynamics,
    policy: &P,
    features: FeatureTable<'_>,
) -> Result<FeatureExpectations, RlError> {
    dynamics.check_policy(policy)?;
    let (s_count, a_count, h) = (dynamics.n_states, dynamics.n_actions, dynamics.horizon);
    let phi = features.state_action_table(s_count, a_count)?;
    let d = features.dim();
    let n = s_count * d;
    let mut per_step = vec![0.0; (h + 1) * n];
    let mut psi = vec![0.0; s_count * a_count * d];
    let mut probs = vec![0.0; a_count];
    for t in (0..h).rev() {
        psi.copy_from_slice(&phi);
        let (cur, next) = per_step[t * n..(t + 2) * n].split_at_mut(n);
        if t + 1 < h && dynamics.gamma != 0.0 {
            dynamics.backup_add(next, &mut psi, d, dynamics.gamma);
        }
        for (s, (out, block)) in cur
            .chunks_exact_mut(d)
            .zip(psi.chunks_exact(a_count * d))
            .enumerate()
        {
            policy.probs_into(t, s, &mut probs);
            // Φ_t(s, ·) = Σ_a π_t(a | s) Ψ_t(s, a, ·): a 1 × A by A × d product.
            matmul(
                MatMut::from_row_major_slice_mut(out, 1, d),
                Accum::Replace,
                MatRef::from_row_major_slice(&probs, 1, a_count),
                MatRef::from_row_major_slice(block, a_count, d),
                1.0,
            );
        }
    }
    let mut initial = vec![0.0; d];
    matmul(
        MatMut::from_row_major_slice_mut(&mut initial, 1, d),
        Accum::Replace,
        MatRef::from_row_major_slice(&dynamics.init, 1, s_count),
        MatRef::from_row_major_slice(&per_step[..n], s_count, d),
        1.0,
    );
    Ok(FeatureExpectations {
        n_states: s_count,
        dim: d,
        horizon: h,
        per_step,
        initial,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mdp::Reward;

    fn chain() -> FiniteMdp {
        // Three states in a line; action 0 stays, action 1 moves right w.p. 0.8.
        FiniteMdp::builder(3, 2)
            .transition(0, 0, 0, 1.0)
            .transitions_from(0, 1, &[(0, 0.2), (1, 0.8)])
            .transition(1, 0, 1, 1.0)
            .transitions_from(1, 1, &[(1, 0.2), (2, 0.8)])
            .transition(2, 0, 2, 1.0)
            .transition(2, 1, 2, 1.0)
            .reward(Reward::StateAction(vec![0.1, 0.0, 0.2, 0.0, 1.0, 0.5]))
            .init(vec![0.5, 0.5, 0.0])
            .gamma(0.9)
            .horizon(4)
            .build()
            .unwrap()
    }

    #[test]
    fn dense_and_sparse_operators_agree() {
        let mdp = chain();
        let sparse = Dynamics::with_representation(&mdp, Representation::Sparse);
        let dense = Dynamics::with_representation(&mdp, Representation::Dense);
        let src = [1.0, -2.0, 0.5, 3.0, 0.25, -1.0];
        for d in [1, 2] {
            let mut a = vec![1.0; 6 * d];
            let mut b = a.clone();
            sparse.backup_add(&src[..3 * d], &mut a, d, 0.5);
            dense.backup_add(&src[..3 * d], &mut b, d, 0.5);
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).abs() < 1e-15);
            }
        }
        // Row (1, 1) = 0.2 e_1 + 0.8 e_2 applied to (1, −2, 0.5).
        let mut a = vec![0.0; 6];
        sparse.backup_add(&src[..3], &mut a, 1, 1.0);
        assert!((a[3] - (0.2 * -2.0 + 0.8 * 0.5)).abs() < 1e-15);
        let (mut x, mut y) = (vec![0.0; 3], vec![0.0; 3]);
        sparse.push_forward(&src, &mut x);
        dense.push_forward(&src, &mut y);
        for (a, b) in x.iter().zip(&y) {
            assert!((a - b).abs() < 1e-15);
        }
        // Mass into state 2: 0.8 · w(1, 1) + w(2, 0) + w(2, 1).
        assert!((x[2] - (0.8 * 3.0 + 0.25 - 1.0)).abs() < 1e-15);
    }

    #[test]
    fn auto_representation_follows_the_fill() {
        assert_eq!(
            Dynamics::new(&chain()).representation(),
            Representation::Dense
        );
        let n = 40;
        let mut b = FiniteMdp::builder(n, 1);
        for s in 0..n {
            b = b.transition(s, 0, (s + 1) % n, 1.0);
        }
        let ring = b
            .reward(Reward::State(vec![0.0; n]))
            .init(vec![1.0 / n as f64; n])
            .build()
            .unwrap();
        assert_eq!(
            Dynamics::new(&ring).representation(),
            Representation::Sparse
        );
    }

    #[test]
    fn soft_policy_rows_are_distributions() {
        let sol = soft_backward_induction(&chain(), 0.3).unwrap();
        for t in 0..4 {
            for (row, lrow) in sol.pi(t).chunks(2).zip(sol.log_pi(t).chunks(2)) {
                assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-14);
                for (p, l) in row.iter().zip(lrow) {
                    assert!((p.ln() - l).abs() < 1e-12);
                }
            }
        }
        assert_eq!(sol.policy().horizon(), 4);
    }
}
