//! Maximum causal entropy inverse reinforcement learning (Ziebart, Bagnell & Dey 2010; Ziebart
//! et al. 2008): the `maxent-irl` baseline of the paper's Table 1, in its genuine form (soft
//! backups and visitation weights, docs/design.md §3), on a [`LayeredMdp`].
//!
//! # The model
//! With the reward `R_θ(s, a) = θ·φ(s, a)`, the soft (maximum causal entropy) backward induction
//! is, layer by layer from the last (`t = H − 1, …, 0`, Ziebart 2010 eqs. 9.1–9.3),
//!
//! ```text
//! Q^t(s, a) = θ·φ(s, a) + γ Σ_{s′} T(s, a, s′) V^{t+1}(s′)      (V^H = 0; missing mass ends)
//! V^t(s)    = log Σ_a exp Q^t(s, a)
//! π^t(a|s)  = exp(Q^t(s, a) − V^t(s))
//! ```
//!
//! the convention of `imitation` 1.0.1's `mce_partition_fh` (temperature 1; on a stationary MDP
//! unrolled by [`LayeredMdp::from_finite_mdp`] the last layer has no successors, so
//! `Q^{H−1} = r` as there). [`soft_backward`] computes it; [`visitation`] pushes a start
//! distribution forward through a (soft) policy: `D^0(s, a) = d₀(s) π^0(a|s)`,
//! `D^{t+1}(s′, a′) = π^{t+1}(a′|s′) Σ_{s,a} D^t(s, a) T(s, a, s′)`, each layer weighted by `γᵗ`
//! when discounted.
//!
//! # Learning
//! The demonstrations `ζ_k = (s_0^k, a_0^k, …)` of every MDP of the data set share θ. The
//! objective (minimised) is the dual of maximum discounted causal entropy under discounted
//! feature matching, per demonstration, with an L2 penalty:
//!
//! ```text
//! f(θ) = (1/N) Σ_m [ n_m Σ_s ρ_m(s) V_m^0(s) − θ·μ̂_m ] + (l2/2) ‖θ‖²
//! μ̂_m  = Σ_{k ∈ m} Σ_t γᵗ φ(s_t^k, a_t^k)                (empirical discounted feature counts)
//! ∇f   = (1/N) Σ_m [ n_m Σ_t γᵗ Σ_{s,a} D_m^t(s, a) φ(s, a) − μ̂_m ] + l2 θ
//! ```
//!
//! `N` is the number of demonstrations in all, `n_m` those of MDP `m`, and `ρ_m` their
//! **empirical initial distribution**: the frequencies of the demonstrations' first states (not
//! the MDP's `init`). With it, the gradient is the difference between empirical and expected
//! feature counts of the same start states, and for deterministic dynamics `f` *is* the
//! negative log-likelihood of the demonstrations — telescoping `V^t(s_t) − γ V^{t+1}(s_{t+1})`,
//! `Σ_t γᵗ θ·φ(s_t, a_t) − V^0(s_0) = Σ_t γᵗ log π^t(a_t | s_t)` — so the learning is maximum
//! likelihood, with each step's log-likelihood weighted by `γᵗ` (unweighted for γ = 1). With
//! stochastic dynamics the two differ by a term of zero mean under the true dynamics
//! (`Σ_t γ^{t+1} (E_T V^{t+1} − V^{t+1}(s_{t+1}))`), and `f` is the causal-entropy dual.
//!
//! **Discounting** follows the golden file's `gamma09` case (`imitation`'s
//! `mce_occupancy_measures` with the soft policy computed *with* γ): the policy is that of the
//! discounted soft backup, and the visitation of layer `t` is weighted by `γᵗ` (the
//! `discounted` flag of [`visitation`]), on both sides of the gradient. `f` is convex (the soft
//! value is a log-sum-exp of affine functions of θ composed with non-negative sums); it is
//! minimised by L-BFGS (argmin) with a Moré–Thuente line search from θ = 0.
//!
//! A demonstration must be a complete episode: it runs to the horizon, or it stops at a pair
//! whose successor mass is below 1 (an episode that can end there); a demonstration cut short
//! elsewhere would break the identity between feature matching and likelihood, and is an error.

use std::sync::Mutex;
use std::time::Instant;

use argmin::core::{CostFunction, Executor, Gradient, State, TerminationReason};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use nalgebra::{DMatrixView, DVectorView};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{ApprenticeError, Result};
use crate::layered::{LayeredMdp, Trajectory};

/// History length of L-BFGS.
const LBFGS_MEMORY: usize = 10;
/// Tolerance on a distribution's sum (policy rows, start distributions).
const SUM_TOLERANCE: f64 = 1e-9;

/// The soft backward induction of one [`LayeredMdp`] (module docs): per layer `t`, `q[t]` and
/// `pi[t]` have one entry per state–action row ([`crate::Layer::row`]), `v[t]` one per state.
#[derive(Debug, Clone, PartialEq)]
pub struct SoftSolution {
    /// Soft state–action values `Q^t(s, a)`, rows per layer.
    pub q: Vec<Vec<f64>>,
    /// Soft state values `V^t(s) = log Σ_a exp Q^t(s, a)`, states per layer.
    pub v: Vec<Vec<f64>>,
    /// The soft policy `π^t(a|s) = exp(Q^t(s, a) − V^t(s))`, rows per layer.
    pub pi: Vec<Vec<f64>>,
}

/// The shapes (as [`LayeredMdp`] checks them) and finite entries.
fn check_rewards(mdp: &LayeredMdp, rewards: &[Vec<f64>]) -> Result<()> {
    mdp.check_rewards(rewards)?;
    for (t, r) in rewards.iter().enumerate() {
        if let Some(k) = r.iter().position(|x| !x.is_finite()) {
            return Err(ApprenticeError::NonFinite {
                what: "reward",
                at: format!("layer {t}, row {k}"),
                value: r[k],
            });
        }
    }
    Ok(())
}

/// Maximum causal entropy backward induction under the row rewards `rewards` (one vector of
/// `R(s, a)` per layer, as [`LayeredMdp::rewards`] returns them), with the MDP's γ (module docs;
/// Ziebart 2010 eqs. 9.1–9.3). The log-sum-exp subtracts each state's largest `Q`, so large
/// rewards do not overflow.
pub fn soft_backward(mdp: &LayeredMdp, rewards: &[Vec<f64>]) -> Result<SoftSolution> {
    check_rewards(mdp, rewards)?;
    let h = mdp.horizon();
    let gamma = mdp.gamma();
    let mut q: Vec<Vec<f64>> = vec![Vec::new(); h];
    let mut v: Vec<Vec<f64>> = vec![Vec::new(); h];
    let mut pi: Vec<Vec<f64>> = vec![Vec::new(); h];
    for t in (0..h).rev() {
        let layer = mdp.layer(t);
        let next_v: &[f64] = if t + 1 < h { &v[t + 1] } else { &[] };
        // Q^t(s, a) = R(s, a) + γ Σ_{s′} T(s, a, s′) V^{t+1}(s′).
        let qt: Vec<f64> = rewards[t]
            .iter()
            .enumerate()
            .map(|(r, &rew)| {
                let (to, p) = layer.successors(r);
                let future: f64 = to
                    .iter()
                    .zip(p)
                    .map(|(&s2, &pr)| pr * next_v[s2 as usize])
                    .sum();
                rew + gamma * future
            })
            .collect();
        let mut vt = Vec::with_capacity(layer.num_states());
        let mut pit = vec![0.0; qt.len()];
        for w in layer.label_offsets().windows(2) {
            let (a, b) = (w[0], w[1]);
            let qs = &qt[a..b];
            // log Σ exp q = m + log Σ exp(q − m), m = max q.
            let m = qs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let ps = &mut pit[a..b];
            let mut z = 0.0;
            for (p, &x) in ps.iter_mut().zip(qs) {
                *p = (x - m).exp();
                z += *p;
            }
            let inv = 1.0 / z;
            ps.iter_mut().for_each(|p| *p *= inv);
            vt.push(m + z.ln());
        }
        q[t] = qt;
        v[t] = vt;
        pi[t] = pit;
    }
    Ok(SoftSolution { q, v, pi })
}

fn check_distribution(what: &'static str, at: String, p: &[f64]) -> Result<()> {
    if let Some(k) = p.iter().position(|x| !x.is_finite()) {
        return Err(ApprenticeError::NonFinite {
            what,
            at: format!("{at}, entry {k}"),
            value: p[k],
        });
    }
    let sum: f64 = p.iter().sum();
    if p.iter().any(|x| !(0.0..=1.0).contains(x)) || (sum - 1.0).abs() > SUM_TOLERANCE {
        return Err(ApprenticeError::param(
            what,
            sum,
            format!("{at}: must be a probability distribution (entries in [0, 1] summing to 1)"),
        ));
    }
    Ok(())
}

/// The state–action visitation of the stochastic policy `pi` (rows per layer, each state's rows
/// a distribution) from the start distribution `start` over layer 0:
/// `D^0(s, a) = start(s) π^0(a|s)`, `D^{t+1}(s′, a′) = π^{t+1}(a′|s′) Σ_{s,a} D^t(s, a) T(s, a,
/// s′)`, multiplied by `γᵗ` when `discounted` (the convention of the golden file's `gamma09`,
/// module docs). One vector of rows per layer; undiscounted, layer `t` sums to the probability
/// that the episode is still running at step `t`.
pub fn visitation(
    mdp: &LayeredMdp,
    pi: &[Vec<f64>],
    start: &[f64],
    discounted: bool,
) -> Result<Vec<Vec<f64>>> {
    let h = mdp.horizon();
    if pi.len() != h {
        return Err(ApprenticeError::len("policy layers", h, pi.len()));
    }
    for (t, (l, p)) in mdp.layers().iter().zip(pi).enumerate() {
        if p.len() != l.num_rows() {
            return Err(ApprenticeError::len(
                format!("policy rows of layer {t}"),
                l.num_rows(),
                p.len(),
            ));
        }
        for (s, w) in l.label_offsets().windows(2).enumerate() {
            check_distribution(
                "policy row",
                format!("layer {t}, state {s}"),
                &p[w[0]..w[1]],
            )?;
        }
    }
    if start.len() != mdp.layer(0).num_states() {
        return Err(ApprenticeError::len(
            "start probabilities",
            mdp.layer(0).num_states(),
            start.len(),
        ));
    }
    check_distribution("start distribution", "layer 0".into(), start)?;
    Ok(visitation_unchecked(mdp, pi, start, discounted))
}

/// [`visitation`] without the checks (inputs produced here).
fn visitation_unchecked(
    mdp: &LayeredMdp,
    pi: &[Vec<f64>],
    start: &[f64],
    discounted: bool,
) -> Vec<Vec<f64>> {
    let h = mdp.horizon();
    let gamma = mdp.gamma();
    let mut out: Vec<Vec<f64>> = Vec::with_capacity(h);
    let mut d = start.to_vec();
    let mut weight = 1.0;
    for t in 0..h {
        let layer = mdp.layer(t);
        let mut dt = vec![0.0; layer.num_rows()];
        for (s, w) in layer.label_offsets().windows(2).enumerate() {
            let ds = d[s];
            if ds != 0.0 {
                for (o, &p) in dt[w[0]..w[1]].iter_mut().zip(&pi[t][w[0]..w[1]]) {
                    *o = ds * p;
                }
            }
        }
        if t + 1 < h {
            // d_{t+1}(s′) = Σ_r D^t(r) T(r, s′), undiscounted; the weight is applied on output.
            let mut next = vec![0.0; mdp.layer(t + 1).num_states()];
            for (r, &x) in dt.iter().enumerate() {
                if x != 0.0 {
                    let (to, p) = layer.successors(r);
                    for (&s2, &pr) in to.iter().zip(p) {
                        next[s2 as usize] += x * pr;
                    }
                }
            }
            d = next;
        }
        if discounted && weight != 1.0 {
            dt.iter_mut().for_each(|x| *x *= weight);
        }
        weight *= gamma;
        out.push(dt);
    }
    out
}

/// A deterministic non-stationary policy (`policy[t][s]`, the action at state `s` of layer
/// `t`) with its state–action values (rows per layer), as [`LayeredMdp::optimal_policy`]
/// returns them.
pub type PolicyAndValues = (Vec<Vec<u32>>, Vec<Vec<f64>>);

/// Hyper-parameters of [`MaxEntIrl::learn`] (builder; [`MaxEntParams::check`] validates).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MaxEntParams {
    l2: f64,
    max_iterations: u64,
    gradient_tolerance: f64,
}

impl Default for MaxEntParams {
    fn default() -> Self {
        MaxEntParams {
            l2: 1e-2,
            max_iterations: 200,
            gradient_tolerance: 1e-6,
        }
    }
}

impl MaxEntParams {
    /// The defaults: `l2 = 1e-2`, 200 iterations, gradient tolerance `1e-6`.
    pub fn new() -> Self {
        Self::default()
    }

    /// The L2 penalty `(l2/2)‖θ‖²` on the per-demonstration objective (≥ 0; with 0 the optimum
    /// may be at infinity, e.g. when the expert is deterministic).
    pub fn l2(mut self, l2: f64) -> Self {
        self.l2 = l2;
        self
    }

    /// L-BFGS iterations at most (≥ 1).
    pub fn max_iterations(mut self, n: u64) -> Self {
        self.max_iterations = n;
        self
    }

    /// Stop when `‖∇f‖₂` falls below this (> 0).
    pub fn gradient_tolerance(mut self, tol: f64) -> Self {
        self.gradient_tolerance = tol;
        self
    }

    /// Validates the parameters.
    pub fn check(self) -> Result<ValidMaxEntParams> {
        if !(self.l2.is_finite() && self.l2 >= 0.0) {
            return Err(ApprenticeError::param(
                "l2",
                self.l2,
                "must be finite and ≥ 0",
            ));
        }
        if self.max_iterations == 0 {
            return Err(ApprenticeError::param("max_iterations", 0, "must be ≥ 1"));
        }
        if !(self.gradient_tolerance.is_finite() && self.gradient_tolerance > 0.0) {
            return Err(ApprenticeError::param(
                "gradient_tolerance",
                self.gradient_tolerance,
                "must be finite and > 0",
            ));
        }
        Ok(ValidMaxEntParams(self))
    }
}

/// [`MaxEntParams`] that passed [`MaxEntParams::check`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ValidMaxEntParams(MaxEntParams);

impl ValidMaxEntParams {
    /// The L2 penalty weight.
    pub fn l2(&self) -> f64 {
        self.0.l2
    }
    /// L-BFGS iterations at most.
    pub fn max_iterations(&self) -> u64 {
        self.0.max_iterations
    }
    /// Gradient-norm tolerance.
    pub fn gradient_tolerance(&self) -> f64 {
        self.0.gradient_tolerance
    }
}

/// How the learning went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaxEntReport {
    /// The objective `f(θ)` at the returned θ (module docs, penalty included).
    pub objective: f64,
    /// `‖∇f(θ)‖₂` at the returned θ.
    pub gradient_norm: f64,
    /// L-BFGS iterations.
    pub iterations: u64,
    /// Whether the gradient (or cost change) test stopped the optimiser.
    pub converged: bool,
    /// Why the optimiser stopped, in words.
    pub termination: String,
    /// Wall-clock seconds of the learning.
    pub seconds: f64,
}

/// Maximum causal entropy IRL learned from demonstrations (module docs): the reward weights θ
/// and a report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaxEntIrl {
    theta: Vec<f64>,
    report: MaxEntReport,
}

/// One MDP's demonstrations, reduced to what the objective needs.
struct Prepared<'a> {
    mdp: &'a LayeredMdp,
    /// Number of demonstrations `n_m`.
    count: f64,
    /// The empirical initial distribution `ρ_m` over layer 0.
    start: Vec<f64>,
    /// `μ̂_m = Σ_k Σ_t γᵗ φ(s_t^k, a_t^k)`.
    counts: Vec<f64>,
}

fn prepare<'a>(data: &[(&'a LayeredMdp, &[Trajectory])]) -> Result<(Vec<Prepared<'a>>, usize)> {
    let Some(&(first, _)) = data.first() else {
        return Err(ApprenticeError::NoData(
            "MaxEnt IRL needs at least one MDP with demonstrations".into(),
        ));
    };
    let d = first.dim();
    let mut out = Vec::with_capacity(data.len());
    let mut total = 0usize;
    for (m, &(mdp, trajs)) in data.iter().enumerate() {
        if mdp.dim() != d {
            return Err(ApprenticeError::len(
                format!("reward features of MDP {m} (the dimension of MDP 0)"),
                d,
                mdp.dim(),
            ));
        }
        let mut start = vec![0.0; mdp.layer(0).num_states()];
        let mut counts = vec![0.0; d];
        for (k, tr) in trajs.iter().enumerate() {
            tr.check(mdp)?;
            let Some(&(s0, _)) = tr.steps.first() else {
                return Err(ApprenticeError::param(
                    "trajectory",
                    k,
                    format!("MDP {m}: a demonstration needs at least one step"),
                ));
            };
            let &(sl, al) = tr.steps.last().unwrap_or(&(s0, 0));
            let tl = tr.steps.len() - 1;
            if tr.steps.len() < mdp.horizon() {
                let l = mdp.layer(tl);
                let mass: f64 = l.successors(l.row(sl as usize, al as usize)).1.iter().sum();
                if mass >= 1.0 - SUM_TOLERANCE {
                    return Err(ApprenticeError::param(
                        "trajectory",
                        k,
                        format!(
                            "MDP {m}: stops at step {tl} although ({sl}, {al}) always continues \
                             (demonstrations must be complete episodes)"
                        ),
                    ));
                }
            }
            start[s0 as usize] += 1.0;
            let mut g = 1.0;
            for (t, &(s, a)) in tr.steps.iter().enumerate() {
                let l = mdp.layer(t);
                let f = l.row_features(l.row(s as usize, a as usize), d);
                counts.iter_mut().zip(f).for_each(|(c, &x)| *c += g * x);
                g *= mdp.gamma();
            }
        }
        if trajs.is_empty() {
            continue;
        }
        let n = trajs.len() as f64;
        start.iter_mut().for_each(|p| *p /= n);
        total += trajs.len();
        out.push(Prepared {
            mdp,
            count: n,
            start,
            counts,
        });
    }
    if total == 0 {
        return Err(ApprenticeError::NoData(
            "MaxEnt IRL: no demonstration in any MDP".into(),
        ));
    }
    Ok((out, total))
}

/// Row rewards `Φθ` of every layer, as a matrix–vector product per layer (the row-major
/// `rows × d` features are the column-major `d × rows` matrix Φᵀ).
fn layer_rewards(mdp: &LayeredMdp, theta: &[f64]) -> Vec<Vec<f64>> {
    let d = mdp.dim();
    let th = DVectorView::from_slice(theta, d);
    mdp.layers()
        .iter()
        .map(|l| {
            let rows = l.num_rows();
            if d == 0 {
                return vec![0.0; rows];
            }
            let phi_t = DMatrixView::from_slice(l.features(), d, rows);
            phi_t.tr_mul(&th).as_slice().to_vec()
        })
        .collect()
}

/// One MDP's share of `N·(f − penalty)` and of its gradient: `n_m ρ·V^0 − θ·μ̂` and
/// `n_m Σ_t Φᵀ D^t − μ̂` (module docs).
fn evaluate_one(p: &Prepared<'_>, theta: &[f64]) -> Result<(f64, Vec<f64>)> {
    let mdp = p.mdp;
    let d = mdp.dim();
    let rewards = layer_rewards(mdp, theta);
    // A finite θ can still give rewards that overflow (an unregularised fit extrapolating far):
    // soft_backward's error, not a panic.
    let sol = soft_backward(mdp, &rewards)?;
    let value: f64 = p.start.iter().zip(&sol.v[0]).map(|(r, v)| r * v).sum();
    let cost = p.count * value - theta.iter().zip(&p.counts).map(|(a, b)| a * b).sum::<f64>();
    let visits = visitation_unchecked(mdp, &sol.pi, &p.start, true);
    let mut grad = nalgebra::DVector::<f64>::zeros(d);
    if d > 0 {
        for (l, w) in mdp.layers().iter().zip(&visits) {
            let phi_t = DMatrixView::from_slice(l.features(), d, l.num_rows());
            // grad += Φᵀ D^t (expected discounted feature counts of layer t).
            grad.gemv(1.0, &phi_t, &DVectorView::from_slice(w, w.len()), 1.0);
        }
    }
    let grad = grad
        .iter()
        .zip(&p.counts)
        .map(|(e, c)| p.count * e - c)
        .collect();
    Ok((cost, grad))
}

/// The objective over all prepared data (module docs): `(f(θ), ∇f(θ))`. The MDPs are evaluated
/// in parallel and their shares summed in order, so the result does not depend on the number
/// of threads.
fn evaluate(
    prepared: &[Prepared<'_>],
    total: usize,
    theta: &[f64],
    l2: f64,
) -> Result<(f64, Vec<f64>)> {
    let parts: Vec<(f64, Vec<f64>)> = prepared
        .par_iter()
        .map(|p| evaluate_one(p, theta))
        .collect::<Result<_>>()?;
    let n = total as f64;
    let mut cost = 0.0;
    let mut grad = vec![0.0; theta.len()];
    for (c, g) in &parts {
        cost += c;
        grad.iter_mut().zip(g).for_each(|(a, b)| *a += b);
    }
    cost /= n;
    grad.iter_mut().for_each(|g| *g /= n);
    cost += 0.5 * l2 * theta.iter().map(|x| x * x).sum::<f64>();
    grad.iter_mut().zip(theta).for_each(|(g, &x)| *g += l2 * x);
    Ok((cost, grad))
}

/// The objective `f(θ)` of MaxEnt IRL and its gradient (module docs) on `data`, with the L2
/// weight `l2`: what [`MaxEntIrl::learn`] minimises, exposed for checks.
pub fn maxent_objective(
    data: &[(&LayeredMdp, &[Trajectory])],
    theta: &[f64],
    l2: f64,
) -> Result<(f64, Vec<f64>)> {
    if !(l2.is_finite() && l2 >= 0.0) {
        return Err(ApprenticeError::param("l2", l2, "must be finite and ≥ 0"));
    }
    let (prepared, total) = prepare(data)?;
    prepared[0].mdp.check_theta(theta)?;
    evaluate(&prepared, total, theta, l2)
}

/// A point with its cost and gradient.
type Evaluated = (Vec<f64>, f64, Vec<f64>);

/// The argmin problem. The line search asks for the cost and the gradient of the same point
/// separately; both come from one evaluation, cached.
struct Problem<'a> {
    prepared: Vec<Prepared<'a>>,
    total: usize,
    l2: f64,
    /// The last point evaluated, with its cost and gradient.
    last: Mutex<Option<Evaluated>>,
    /// The best point evaluated (lowest cost), for an optimiser that fails late.
    best: Mutex<Option<Evaluated>>,
}

impl Problem<'_> {
    fn eval(&self, theta: &[f64]) -> std::result::Result<(f64, Vec<f64>), argmin::core::Error> {
        if let Some(k) = theta.iter().position(|x| !x.is_finite()) {
            return Err(argmin::core::Error::msg(format!(
                "the line search proposed a non-finite θ[{k}]"
            )));
        }
        let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((x, c, g)) = last.as_ref()
            && x.as_slice() == theta
        {
            return Ok((*c, g.clone()));
        }
        let (c, g) = evaluate(&self.prepared, self.total, theta, self.l2)
            .map_err(|e| argmin::core::Error::msg(e.to_string()))?;
        *last = Some((theta.to_vec(), c, g.clone()));
        let mut best = self.best.lock().unwrap_or_else(|e| e.into_inner());
        if c.is_finite() && best.as_ref().is_none_or(|(_, b, _)| c < *b) {
            *best = Some((theta.to_vec(), c, g.clone()));
        }
        Ok((c, g))
    }
}

impl CostFunction for &Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        Ok(self.eval(p)?.0)
    }
}

impl Gradient for &Problem<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, p: &Vec<f64>) -> std::result::Result<Vec<f64>, argmin::core::Error> {
        Ok(self.eval(p)?.1)
    }
}

fn norm(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum::<f64>().sqrt()
}

impl MaxEntIrl {
    /// Learns θ from the demonstrations of every `(mdp, demonstrations)` pair (they share θ; an
    /// MDP without demonstrations contributes nothing) by minimising the objective of the module
    /// docs with L-BFGS from θ = 0. Errors: no demonstration at all, MDPs of different feature
    /// dimensions, an invalid or incomplete demonstration, an optimiser failure before any
    /// finite evaluation. If the optimiser fails after some progress (a line search that cannot
    /// decrease the cost any more), the best point evaluated is returned with `converged =
    /// false` and the failure in [`MaxEntReport::termination`].
    pub fn learn(
        data: &[(&LayeredMdp, &[Trajectory])],
        params: &ValidMaxEntParams,
    ) -> Result<MaxEntIrl> {
        let clock = Instant::now();
        let (prepared, total) = prepare(data)?;
        let d = prepared[0].mdp.dim();
        let problem = Problem {
            prepared,
            total,
            l2: params.l2(),
            last: Mutex::new(None),
            best: Mutex::new(None),
        };
        let theta0 = vec![0.0; d];
        let (c0, g0) = problem
            .eval(&theta0)
            .map_err(|e| ApprenticeError::Optimizer(e.to_string()))?;
        if !c0.is_finite() {
            return Err(ApprenticeError::NonFinite {
                what: "MaxEnt IRL objective",
                at: "θ = 0".into(),
                value: c0,
            });
        }
        if d == 0 || norm(&g0) < params.gradient_tolerance() {
            return Ok(MaxEntIrl {
                theta: theta0,
                report: MaxEntReport {
                    objective: c0,
                    gradient_norm: norm(&g0),
                    iterations: 0,
                    converged: true,
                    termination: "gradient below tolerance at θ = 0".into(),
                    seconds: clock.elapsed().as_secs_f64(),
                },
            });
        }
        let solver = LBFGS::new(MoreThuenteLineSearch::new(), LBFGS_MEMORY)
            .with_tolerance_grad(params.gradient_tolerance())
            .and_then(|s| s.with_tolerance_cost(0.0))
            .map_err(|e| ApprenticeError::Optimizer(e.to_string()))?;
        let run = Executor::new(&problem, solver)
            .configure(|state| state.param(theta0).max_iters(params.max_iterations()))
            .run();
        let (theta, iterations, converged, termination) = match run {
            Ok(res) => {
                let state = res.state();
                let reason = state
                    .get_termination_reason()
                    .cloned()
                    .unwrap_or(TerminationReason::SolverExit("no reason".into()));
                let converged = reason == TerminationReason::SolverConverged;
                let theta = state
                    .get_best_param()
                    .or_else(|| state.get_param())
                    .cloned();
                (
                    theta,
                    state.get_iter(),
                    converged,
                    reason.text().to_string(),
                )
            }
            Err(e) => (None, 0, false, format!("optimiser stopped: {e}")),
        };
        let theta = match theta {
            Some(t) => t,
            None => {
                let best = problem.best.lock().unwrap_or_else(|e| e.into_inner());
                match best.as_ref() {
                    Some((t, _, _)) => t.clone(),
                    None => return Err(ApprenticeError::Optimizer(termination)),
                }
            }
        };
        let (objective, grad) = evaluate(&problem.prepared, problem.total, &theta, params.l2())?;
        Ok(MaxEntIrl {
            theta,
            report: MaxEntReport {
                objective,
                gradient_norm: norm(&grad),
                iterations,
                converged,
                termination,
                seconds: clock.elapsed().as_secs_f64(),
            },
        })
    }

    /// A model with the given reward weights (no learning; the report is empty).
    pub fn from_theta(theta: Vec<f64>) -> MaxEntIrl {
        MaxEntIrl {
            theta,
            report: MaxEntReport {
                objective: f64::NAN,
                gradient_norm: f64::NAN,
                iterations: 0,
                converged: false,
                termination: "not learned".into(),
                seconds: 0.0,
            },
        }
    }

    /// The learned reward weights θ.
    pub fn theta(&self) -> &[f64] {
        &self.theta
    }

    /// How the learning went.
    pub fn report(&self) -> &MaxEntReport {
        &self.report
    }

    /// The optimal deterministic policy under the learned reward `θ·φ` on `mdp` (hard backward
    /// induction, [`LayeredMdp::optimal_policy`]) and its state–action values.
    pub fn plan(&self, mdp: &LayeredMdp) -> Result<PolicyAndValues> {
        mdp.optimal_policy(&mdp.rewards(&self.theta)?)
    }

    /// The soft (maximum causal entropy) policy under the learned reward on `mdp`.
    pub fn soft_policy(&self, mdp: &LayeredMdp) -> Result<SoftSolution> {
        soft_backward(mdp, &mdp.rewards(&self.theta)?)
    }
}
