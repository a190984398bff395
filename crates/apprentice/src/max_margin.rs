//! Max-margin training of the associative Markov network (Taskar, Chatalbashev & Koller 2004),
//! the AMN baseline of the paper's Table 1 trained as Taskar's AMN rather than by likelihood
//! (docs/design.md §3, Table 1 paragraph).
//!
//! # The objective
//!
//! Over the same [`StepMrf`] models as the likelihood-trained AMN (γ = 0: the unary `θ·φ(s, a)`
//! and the edge term `λ k(s_i, s_j)[a = b]`, [`AlMrfParams::amn`]), with training labellings
//! `x^k` and weights `c_k`,
//!
//! ```text
//! J(w) = ½ ρ ‖w‖² + Σ_k c_k [ max_x ( score_w(x) + Δ(x, x^k) ) − score_w(x^k) ]
//! Δ(x, y) = s · Σ_i [x_i ≠ y_i],   s = 1 (HammingLoss::Count) or 1/N (HammingLoss::PerNode)
//! ```
//!
//! subject to `w_p ≥ 0` for the constrained parameters (λ). The bracket is the structured hinge
//! (Taskar et al. 2004, with each slack at its optimum): it is ≥ 0 (take `x = x^k`), convex
//! and piecewise linear in `w`, so `J` is ρ-strongly convex. Normalising Δ by the node count is
//! a reparametrisation, not a different model: `J(w; ρ, Δ/N) = J(N w; ρ/N², Δ)/N` for one
//! problem; it only makes ρ comparable across problems of different sizes.
//!
//! **Loss-augmented inference.** Δ is a sum over nodes, so `score_w(x) + Δ(x, x^k)` is the
//! score of the same MRF with `s·[a ≠ x^k_i]` added to every unary: its maximiser is the MAP of
//! a modified model, found by [`map_labelling`] (exact enumeration on components of at most
//! [`crate::EXACT_MAP_LABELLINGS`] labellings, α-expansion elsewhere). With λ ≥ 0 and kernel
//! weights `k ≥ 0` the edge energies `−λ k [a = b]` are Potts with non-negative weight
//! (associative), so for two labels the expansion move is one exact graph cut and the MAP is
//! exact; with more labels α-expansion is within a factor 2 of it (Boykov et al. 2001). This is
//! why λ is constrained ≥ 0 (Taskar's associative condition). If the inference returns a
//! labelling worse than `x^k` itself (only possible where it is approximate), `x^k` is used,
//! which keeps the hinge ≥ 0.
//!
//! **Subgradient.** With `x̂^k` the loss-augmented maximiser,
//! `g(w) = ρ w + Σ_k c_k [ s(x̂^k) − s(x^k) ] ∈ ∂J(w)` (`s` the sufficient statistics,
//! [`StepMrf::add_statistics`]); it is the gradient where every maximiser is unique.
//!
//! # The optimisers
//!
//! **1-slack cutting plane** ([`MaxMarginSolver::CuttingPlane`], the default; Joachims, Finley
//! & Yu 2009, with Taskar's associative constraint). `J(w) = ½ρ‖w‖² + max_c (b_c − a_c·w)` over
//! all joint choices `c` of labellings, with `b_c = Σ_k c_k Δ(x^{c,k}, x^k)` and
//! `a_c = Σ_k c_k [s(x^k) − s(x^{c,k})]`. Each iteration evaluates `J` at the current `w` with
//! the loss-augmented MAPs, which are also the most violated cut `(b_t, a_t)`; the cut joins the
//! working set (which starts with `(0, 0)`, i.e. ξ ≥ 0), and the next `w` solves the working
//! set's problem through its dual over the simplex,
//!
//! ```text
//! D(α) = Σ_c α_c b_c − ½ρ‖w(α)‖²,   w(α) = Π₊(Σ_c α_c a_c / ρ),   α ≥ 0, Σ_c α_c = 1
//! ```
//!
//! (`Π₊` clips the constrained entries at 0: the inner minimum over `w ≥ 0` of a separable
//! quadratic), maximised by accelerated projected gradient (FISTA) warm-started at the last α.
//! `D(α)` is a lower bound on `min J` (the working set is a subset of the constraints), and
//! the lowest evaluated `J_best` an upper bound. **Stopping rule:** stop when
//! `J_best − D ≤ tol · max(1, |J_best|)` — a certified duality gap, reported — or after
//! [`MaxMarginParams::max_iterations`] cuts. The number of cuts for a gap ε is `O(1/(ρε))`,
//! independent of the number of nodes; on the tests' toy problems a relative gap of 1e-6 takes
//! about ten.
//!
//! **Projected subgradient** ([`MaxMarginSolver::Subgradient`]): the strongly convex schedule
//! and weighted averaging of Lacoste-Julien, Schmidt & Bach (2012), a Pegasos-style
//! (Shalev-Shwartz et al. 2007) `O(1/(ρ t))` step:
//!
//! ```text
//! w_{t+1} = Π( w_t − η_t g(w_t) ),   η_t = 2 / (ρ (t + 1)),   t = 1, 2, …
//! w̄_t     = Σ_{u ≤ t} u·w_u / Σ_{u ≤ t} u       (online: w̄_t = (t−1)/(t+1) w̄_{t−1} + 2/(t+1) w_t)
//! ```
//!
//! which gives `J(w̄_T) − J* ≤ 2G²/(ρ(T+1))` for subgradients bounded by G. `Π` projects onto
//! `{w : w_p ≥ 0 for p constrained, ‖w‖ ≤ r_t}` with `r_t = √(2 J_best/ρ)`, `J_best` the
//! lowest of `J(0)` and the `J` seen so far: the minimiser lies in that ball
//! (`½ρ‖w*‖² ≤ J(w*) ≤ J_best`), so the projection never moves an iterate away from it and the
//! bound holds; the projection onto an orthant face intersected with a ball centred at 0 is
//! clipping followed by radial scaling. With a small ρ the first steps `2/ρ` are long, and the
//! shrinking ball is what keeps them near the optimum. The iterate's `J(w_t)` comes free with
//! its subgradient; the averaged iterate's `J(w̄_t)` is evaluated every
//! [`MaxMarginParams::check_every`] iterations. **Stopping rule:** at most
//! [`MaxMarginParams::max_iterations`] steps; at a check, stop when `J(w̄)` changed by at most
//! `tol · max(1, |J(w̄)|)` since the previous check, or earlier when a projected step does not
//! move `w` (`0 ∈ ∂J(w) + N(w)`: optimal). There is no lower bound, hence no certified gap;
//! on small ρ it is much slower than the cutting plane (the tests' toy problem: 3000 steps
//! still 6 % above the optimum the cutting plane certifies in ten cuts), which is why it is
//! not the default.
//!
//! Both return the evaluated weights of the lowest `J`. Everything is deterministic: the
//! per-problem inferences run in parallel, their results are collected and summed in order.

use std::time::Instant;

use mrf_infer::{Edge, PairwiseCost, PairwiseMrf};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::almrf::{AlMrf, AlMrfParams};
use crate::error::{ApprenticeError, Result};
use crate::fit::FitProblem;
use crate::layered::{ExpertLabels, LayeredMdp};
use crate::plan::map_labelling;
use crate::step::StepMrf;

/// The scale `s` of the Hamming loss `Δ(x, y) = s · Σ_i [x_i ≠ y_i]` (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum HammingLoss {
    /// `s = 1`: the number of wrongly labelled nodes (Taskar et al. 2004).
    #[default]
    Count,
    /// `s = 1/N`: the fraction of wrongly labelled nodes of the problem (`N` its node count).
    PerNode,
}

impl HammingLoss {
    /// The per-node scale `s` for a problem of `n` nodes.
    pub fn scale(self, n: usize) -> f64 {
        match self {
            HammingLoss::Count => 1.0,
            HammingLoss::PerNode => 1.0 / n.max(1) as f64,
        }
    }
}

/// How [`train_max_margin`] minimises `J` (module docs, "The optimisers").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum MaxMarginSolver {
    /// The 1-slack cutting-plane method (Joachims, Finley & Yu 2009) with a certified
    /// duality gap.
    #[default]
    CuttingPlane,
    /// Projected subgradient descent with weighted averaging (Lacoste-Julien et al. 2012).
    Subgradient,
}

/// Hyper-parameters of [`train_max_margin`] and [`learn_amn_max_margin`], unchecked;
/// [`MaxMarginParams::check`] validates them.
///
/// Defaults: the cutting plane, `rho = 1e-2` (the likelihood-trained AMN's ridge,
/// [`AlMrfParams::amn`]; both objectives sum over nodes, so the scales agree),
/// [`HammingLoss::Count`], 300 iterations, `tol = 1e-4`, a check every 25 subgradient steps,
/// every layer contributing.
#[derive(Debug, Clone, PartialEq)]
pub struct MaxMarginParams {
    solver: MaxMarginSolver,
    rho: f64,
    loss: HammingLoss,
    max_iterations: usize,
    check_every: usize,
    tol: f64,
    layers: Option<Vec<usize>>,
}

impl Default for MaxMarginParams {
    fn default() -> Self {
        MaxMarginParams {
            solver: MaxMarginSolver::CuttingPlane,
            rho: 1e-2,
            loss: HammingLoss::Count,
            max_iterations: 300,
            check_every: 25,
            tol: 1e-4,
            layers: None,
        }
    }
}

impl MaxMarginParams {
    /// The defaults.
    pub fn new() -> Self {
        Self::default()
    }

    /// The optimiser.
    pub fn solver(mut self, solver: MaxMarginSolver) -> Self {
        self.solver = solver;
        self
    }

    /// The ridge weight ρ (> 0: both optimisers need strong convexity).
    pub fn rho(mut self, v: f64) -> Self {
        self.rho = v;
        self
    }

    /// The Hamming loss's scale.
    pub fn loss(mut self, loss: HammingLoss) -> Self {
        self.loss = loss;
        self
    }

    /// The most iterations (≥ 1): cuts (cutting plane) or steps (subgradient).
    pub fn max_iterations(mut self, n: usize) -> Self {
        self.max_iterations = n;
        self
    }

    /// Subgradient: steps between checks of the averaged iterate and the stopping rule (≥ 1).
    pub fn check_every(mut self, n: usize) -> Self {
        self.check_every = n;
        self
    }

    /// The relative tolerance of the stopping rule (finite, ≥ 0; module docs): on the duality
    /// gap (cutting plane) or on the averaged iterate's change (subgradient).
    pub fn tol(mut self, v: f64) -> Self {
        self.tol = v;
        self
    }

    /// The contributing layers of [`learn_amn_max_margin`] (`None`: all).
    pub fn layers(mut self, layers: Option<Vec<usize>>) -> Self {
        self.layers = layers;
        self
    }

    /// Validates: finite ρ > 0, at least one iteration and a positive check interval, a finite
    /// tolerance ≥ 0, a non-empty list of distinct layers.
    pub fn check(self) -> Result<ValidMaxMarginParams> {
        if !(self.rho.is_finite() && self.rho > 0.0) {
            return Err(ApprenticeError::param(
                "rho",
                self.rho,
                "must be finite and > 0",
            ));
        }
        if self.max_iterations == 0 {
            return Err(ApprenticeError::param(
                "max_iterations",
                0,
                "at least one iteration",
            ));
        }
        if self.check_every == 0 {
            return Err(ApprenticeError::param("check_every", 0, "must be ≥ 1"));
        }
        if !(self.tol.is_finite() && self.tol >= 0.0) {
            return Err(ApprenticeError::param(
                "tol",
                self.tol,
                "must be finite and ≥ 0",
            ));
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
        Ok(ValidMaxMarginParams { params: self })
    }
}

/// Checked [`MaxMarginParams`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidMaxMarginParams {
    params: MaxMarginParams,
}

impl ValidMaxMarginParams {
    /// The optimiser.
    pub fn solver(&self) -> MaxMarginSolver {
        self.params.solver
    }

    /// ρ.
    pub fn rho(&self) -> f64 {
        self.params.rho
    }

    /// The Hamming loss's scale.
    pub fn loss(&self) -> HammingLoss {
        self.params.loss
    }

    /// The most iterations.
    pub fn max_iterations(&self) -> usize {
        self.params.max_iterations
    }

    /// Iterations between checks.
    pub fn check_every(&self) -> usize {
        self.params.check_every
    }

    /// The stopping rule's relative tolerance.
    pub fn tol(&self) -> f64 {
        self.params.tol
    }

    /// The contributing layers (`None`: all).
    pub fn layers(&self) -> Option<&[usize]> {
        self.params.layers.as_deref()
    }
}

/// What [`train_max_margin`] did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MaxMarginReport {
    /// `J` of the returned weights (the lowest seen, module docs).
    pub objective: f64,
    /// `J(w_0)` at the start (`w_0` projected onto the constraints).
    pub start_objective: f64,
    /// Subgradient: `J(w̄)` of the last averaged iterate evaluated (`None` for the cutting
    /// plane).
    pub averaged_objective: Option<f64>,
    /// Subgradient: whether the returned weights are an averaged iterate (else a plain one).
    pub returned_average: bool,
    /// Cutting plane: the certified bound `J(w) − min J ≤ duality_gap` of the returned
    /// weights (`None` for the subgradient method, which has no lower bound).
    pub duality_gap: Option<f64>,
    /// Iterations: cuts added (cutting plane) or subgradient steps.
    pub iterations: usize,
    /// Whether the stopping rule ended the run before the iteration limit.
    pub converged: bool,
    /// Why the run ended, in words.
    pub termination: String,
    /// The ridge ρ.
    pub rho: f64,
    /// Nodes wrongly labelled by the returned weights' (plain) MAP, over all problems.
    pub training_errors: usize,
    /// Nodes over all problems.
    pub training_nodes: usize,
    /// `training_errors / training_nodes`: the training Hamming error.
    pub training_error_rate: f64,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// What [`train_max_margin`] found: the weights and the report.
#[derive(Debug, Clone, PartialEq)]
pub struct MaxMarginResult {
    /// The weights of the lowest `J` seen.
    pub w: Vec<f64>,
    /// The run's numbers.
    pub report: MaxMarginReport,
}

/// The loss-augmented MAP `x̂ = argmax_x score_w(x) + Δ(x, labels)` of `mrf` (module docs),
/// with its value `score_w(x̂) + Δ(x̂, labels)`. Exact where [`map_labelling`] is (small
/// components; binary labels with associative edges); elsewhere never below the value of
/// `labels` itself (0 loss). Errors: `w` or `labels` that do not fit `mrf`, and the engine's.
pub fn loss_augmented_map(
    mrf: &StepMrf,
    w: &[f64],
    labels: &[u32],
    loss: HammingLoss,
) -> Result<(Vec<u32>, f64)> {
    mrf.check_params(w)?;
    mrf.check_labels(labels)?;
    let n = mrf.num_nodes();
    let s = loss.scale(n);
    let energy = augmented_energy(mrf, w, labels, s)?;
    let (x, e) = map_labelling(&energy, None)?;
    let y_value = mrf.score(w, labels);
    // E(x) = −score(x) − Δ(x, y), so the found value is −e; keep y where inference fell short.
    if -e <= y_value {
        Ok((labels.to_vec(), y_value))
    } else {
        Ok((x, -e))
    }
}

/// The energy form `E(x) = −score_w(x) − s·Σ_i [x_i ≠ y_i]` of the loss-augmented problem.
fn augmented_energy(mrf: &StepMrf, w: &[f64], y: &[u32], s: f64) -> Result<PairwiseMrf> {
    let n = mrf.num_nodes();
    let counts = mrf.label_counts();
    let mut unary = Vec::with_capacity(counts.iter().map(|&l| l as usize).sum());
    let mut buf = Vec::new();
    for i in 0..n {
        buf.resize(counts[i] as usize, 0.0);
        mrf.unary_scores(w, i, &mut buf);
        unary.extend(
            buf.iter()
                .enumerate()
                .map(|(a, &u)| -u - if a as u32 != y[i] { s } else { 0.0 }),
        );
    }
    let mut offsets = Vec::with_capacity(mrf.num_edges() + 1);
    offsets.push(0usize);
    let mut values = Vec::new();
    let mut edges = Vec::with_capacity(mrf.num_edges());
    for e in 0..mrf.num_edges() {
        let (i, j) = mrf.edge(e);
        buf.resize(
            counts[i as usize] as usize * counts[j as usize] as usize,
            0.0,
        );
        mrf.edge_scores(w, e, &mut buf);
        values.extend(buf.iter().map(|v| -v));
        offsets.push(values.len());
        edges.push(Edge::new(i, j, 1.0));
    }
    Ok(PairwiseMrf::new(
        counts,
        unary,
        edges,
        PairwiseCost::PerEdge { offsets, values },
    )?)
}

/// `J(w)` and the subgradient `g(w)` of the module docs over `problems` (each `labels` the
/// training labelling, `weight` its `c_k`). Errors: no problems, a non-finite or non-positive
/// weight, a non-finite or negative ρ, problems over different parameter counts, `w` or labels
/// that do not fit, and the engine's.
pub fn margin_objective(
    problems: &[FitProblem<'_>],
    w: &[f64],
    rho: f64,
    loss: HammingLoss,
) -> Result<(f64, Vec<f64>)> {
    check_problems(problems, w.len())?;
    if !(rho.is_finite() && rho >= 0.0) {
        return Err(ApprenticeError::param("rho", rho, "must be finite and ≥ 0"));
    }
    for p in problems {
        p.mrf.check_params(w)?;
        p.mrf.check_labels(p.labels)?;
    }
    evaluate(problems, w, rho, loss)
}

/// `J` and `g` without the input checks (done once by the callers).
fn evaluate(
    problems: &[FitProblem<'_>],
    w: &[f64],
    rho: f64,
    loss: HammingLoss,
) -> Result<(f64, Vec<f64>)> {
    let parts: Vec<Result<(f64, Vec<u32>)>> = problems
        .par_iter()
        .map(|p| {
            let (x, value) = loss_augmented_map(p.mrf, w, p.labels, loss)?;
            Ok((value - p.mrf.score(w, p.labels), x))
        })
        .collect();
    let mut j = 0.5 * rho * w.iter().map(|v| v * v).sum::<f64>();
    let mut g: Vec<f64> = w.iter().map(|v| rho * v).collect();
    for (p, part) in problems.iter().zip(parts) {
        let (hinge, x) = part?;
        j += p.weight * hinge;
        if x.as_slice() != p.labels {
            p.mrf.add_statistics(&x, p.weight, &mut g);
            p.mrf.add_statistics(p.labels, -p.weight, &mut g);
        }
    }
    Ok((j, g))
}

fn check_problems(problems: &[FitProblem<'_>], n_params: usize) -> Result<()> {
    if problems.is_empty() {
        return Err(ApprenticeError::NoData("no training problem".into()));
    }
    for (k, p) in problems.iter().enumerate() {
        if p.mrf.num_params() != n_params {
            return Err(ApprenticeError::len(
                format!("parameters of problem {k}"),
                n_params,
                p.mrf.num_params(),
            ));
        }
        if !(p.weight.is_finite() && p.weight > 0.0) {
            return Err(ApprenticeError::param(
                "weight",
                p.weight,
                format!("problem {k}: must be finite and > 0"),
            ));
        }
    }
    Ok(())
}

/// Projects onto `{w_p ≥ 0 for p ∈ nonneg} ∩ {‖w‖ ≤ radius}` (clip, then scale: exact for an
/// orthant face and a ball centred at 0).
fn project(w: &mut [f64], nonneg: &[usize], radius: f64) {
    for &p in nonneg {
        if w[p] < 0.0 {
            w[p] = 0.0;
        }
    }
    let norm = w.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm > radius {
        let f = radius / norm;
        w.iter_mut().for_each(|v| *v *= f);
    }
}

/// Minimises `J` (module docs) from `w0` with `w_p ≥ 0` for `p ∈ nonneg`, with the solver of
/// `params` ([`MaxMarginSolver`]); reports the objective, the iterations and the training
/// Hamming error of the returned weights' MAP. `w0` is projected onto the constraints first.
/// Errors: those of [`margin_objective`], a constrained index out of range.
pub fn train_max_margin(
    problems: &[FitProblem<'_>],
    w0: &[f64],
    nonneg: &[usize],
    params: &ValidMaxMarginParams,
) -> Result<MaxMarginResult> {
    let start = Instant::now();
    let n = w0.len();
    check_problems(problems, n)?;
    for p in problems {
        p.mrf.check_params(w0)?;
        p.mrf.check_labels(p.labels)?;
    }
    if let Some(&p) = nonneg.iter().find(|&&p| p >= n) {
        return Err(ApprenticeError::range(
            "constrained parameter",
            p,
            n,
            "nonneg",
        ));
    }
    let mut w = w0.to_vec();
    for &p in nonneg {
        w[p] = w[p].max(0.0);
    }
    let mut report = match params.solver() {
        MaxMarginSolver::CuttingPlane => cutting_plane(problems, &mut w, nonneg, params)?,
        MaxMarginSolver::Subgradient => subgradient(problems, &mut w, nonneg, params)?,
    };
    let errors: Vec<Result<(usize, usize)>> = problems
        .par_iter()
        .map(|p| {
            let (x, _) = map_labelling(&p.mrf.to_pairwise_mrf(&w)?, None)?;
            let wrong = x.iter().zip(p.labels).filter(|(a, b)| a != b).count();
            Ok((wrong, x.len()))
        })
        .collect();
    for e in errors {
        let (wrong, nodes) = e?;
        report.training_errors += wrong;
        report.training_nodes += nodes;
    }
    report.training_error_rate =
        report.training_errors as f64 / report.training_nodes.max(1) as f64;
    report.rho = params.rho();
    report.seconds = start.elapsed().as_secs_f64();
    Ok(MaxMarginResult { w, report })
}

/// The 1-slack cutting-plane method (module docs); `w` holds the start and receives the best
/// iterate.
fn cutting_plane(
    problems: &[FitProblem<'_>],
    w: &mut [f64],
    nonneg: &[usize],
    params: &ValidMaxMarginParams,
) -> Result<MaxMarginReport> {
    let n = w.len();
    let (rho, loss) = (params.rho(), params.loss());
    let mut constrained = vec![false; n];
    for &p in nonneg {
        constrained[p] = true;
    }
    // The cut ξ ≥ 0 (b = 0, a = 0), then one per iteration.
    let mut b: Vec<f64> = vec![0.0];
    let mut a: Vec<f64> = vec![0.0; n];
    let mut alpha: Vec<f64> = vec![1.0];
    let mut report = MaxMarginReport {
        termination: format!("iteration limit ({})", params.max_iterations()),
        ..MaxMarginReport::default()
    };
    let mut best_w = w.to_vec();
    let mut best_j = f64::INFINITY;
    let mut current = w.to_vec();
    let mut lower = f64::NEG_INFINITY;
    for t in 1..=params.max_iterations() {
        let (bt, at) = cut(problems, &current, loss)?;
        let j = 0.5 * rho * dot(&current, &current) + bt - dot(&at, &current);
        if t == 1 {
            report.start_objective = j;
        }
        if j < best_j {
            best_j = j;
            best_w.copy_from_slice(&current);
        }
        report.iterations = t;
        let gap = best_j - lower;
        if gap <= params.tol() * best_j.abs().max(1.0) {
            report.converged = true;
            report.termination = format!("duality gap {gap:e} ≤ {:e} (relative)", params.tol());
            report.duality_gap = Some(gap.max(0.0));
            break;
        }
        b.push(bt);
        a.extend_from_slice(&at);
        alpha.push(0.0);
        lower = solve_cut_dual(
            &b,
            &a,
            &mut alpha,
            &mut current,
            &constrained,
            rho,
            params.tol(),
        )
        .max(lower);
        report.duality_gap = Some((best_j - lower).max(0.0));
    }
    report.objective = best_j;
    w.copy_from_slice(&best_w);
    Ok(report)
}

/// The cut `(b, a)` at `w`: `Σ_k c_k Δ(x̂^k, x^k)` and `Σ_k c_k [s(x^k) − s(x̂^k)]`, so that
/// the hinge sum is `b − a·w` (module docs).
fn cut(problems: &[FitProblem<'_>], w: &[f64], loss: HammingLoss) -> Result<(f64, Vec<f64>)> {
    let parts: Vec<Result<Vec<u32>>> = problems
        .par_iter()
        .map(|p| Ok(loss_augmented_map(p.mrf, w, p.labels, loss)?.0))
        .collect();
    let mut b = 0.0;
    let mut a = vec![0.0; w.len()];
    for (p, part) in problems.iter().zip(parts) {
        let x = part?;
        if x.as_slice() != p.labels {
            let s = loss.scale(x.len());
            let wrong = x.iter().zip(p.labels).filter(|(u, v)| u != v).count();
            b += p.weight * s * wrong as f64;
            p.mrf.add_statistics(p.labels, p.weight, &mut a);
            p.mrf.add_statistics(&x, -p.weight, &mut a);
        }
    }
    Ok((b, a))
}

fn dot(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(u, v)| u * v).sum()
}

/// The most FISTA steps per working-set dual (see [`solve_cut_dual`]).
const INNER_STEPS: usize = 20_000;

/// Maximises the working set's dual `D(α) = α·b − ½ρ‖w(α)‖²` over the simplex, with
/// `w(α) = Π(Aᵀα/ρ)` (constrained entries clipped at 0), by accelerated projected gradient
/// (FISTA with step `ρ/‖A‖²`, `‖A‖²/ρ` the gradient's Lipschitz constant, [`gram_norm`]),
/// warm-started at `alpha`, until the working set's duality gap `max_c g_c − α·g`
/// (`g_c = b_c − a_c·w`) is at most `max(tol/10, 1e-12) · max(1, |D|)` or after
/// [`INNER_STEPS`] steps (any α gives a valid bound; an inexact one costs cuts: a cap of
/// 2 000 needed more than 300 cuts on a grasp view where 20 000 needs 90). Writes `w(α)` into
/// `w`; returns `D(α)`, a lower bound on `min J` (the working set is a subset of `J`'s cuts).
fn solve_cut_dual(
    b: &[f64],
    a: &[f64],
    alpha: &mut [f64],
    w: &mut [f64],
    constrained: &[bool],
    rho: f64,
    tol: f64,
) -> f64 {
    let (c, n) = (b.len(), w.len());
    let lip = gram_norm(a, n) / rho;
    let weights = |al: &[f64], out: &mut [f64]| {
        out.iter_mut().for_each(|o| *o = 0.0);
        for (row, &x) in a.chunks(n).zip(al) {
            if x != 0.0 {
                for (o, r) in out.iter_mut().zip(row) {
                    *o += x * r;
                }
            }
        }
        for (o, &k) in out.iter_mut().zip(constrained) {
            *o /= rho;
            if k && *o < 0.0 {
                *o = 0.0;
            }
        }
    };
    let mut grad = vec![0.0; c];
    let gradient = |wv: &[f64], out: &mut [f64]| {
        for ((o, row), &bc) in out.iter_mut().zip(a.chunks(n)).zip(b) {
            *o = bc - dot(row, wv);
        }
    };
    let mut beta = alpha.to_vec();
    let mut prev = alpha.to_vec();
    let mut wb = vec![0.0; n];
    let mut momentum = 1.0f64;
    let mut value = f64::NEG_INFINITY;
    for _ in 0..INNER_STEPS {
        // Gap at α.
        weights(alpha, w);
        gradient(w, &mut grad);
        value = dot(alpha, b) - 0.5 * rho * dot(w, w);
        let max_g = grad.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if lip == 0.0 || max_g - dot(alpha, &grad) <= (0.1 * tol).max(1e-12) * value.abs().max(1.0)
        {
            return value;
        }
        // FISTA step from β.
        weights(&beta, &mut wb);
        gradient(&wb, &mut grad);
        prev.copy_from_slice(alpha);
        for ((x, &y), &g) in alpha.iter_mut().zip(&beta).zip(&grad) {
            *x = y + g / lip;
        }
        project_simplex(alpha);
        let next = 0.5 * (1.0 + (1.0 + 4.0 * momentum * momentum).sqrt());
        let f = (momentum - 1.0) / next;
        momentum = next;
        for ((y, &x), &p) in beta.iter_mut().zip(alpha.iter()).zip(&prev) {
            *y = x + f * (x - p);
        }
    }
    weights(alpha, w);
    value.max(dot(alpha, b) - 0.5 * rho * dot(w, w))
}

/// An upper bound on `‖A‖² = λ_max(AᵀA)` for the cuts `A` (rows of length `n`): power
/// iteration on the `n × n` Gram matrix `AᵀA` (small: `n` is the parameter count) from the
/// all-ones vector, its Rayleigh quotient inflated by 1 % and capped by the trace (which is
/// always a bound). A too-small estimate would only slow FISTA's monotone gap test, never make
/// the lower bound invalid: every feasible α gives one.
fn gram_norm(a: &[f64], n: usize) -> f64 {
    let mut m = vec![0.0; n * n];
    for row in a.chunks(n) {
        for (i, &ri) in row.iter().enumerate() {
            if ri != 0.0 {
                for (mij, &rj) in m[i * n..(i + 1) * n].iter_mut().zip(row) {
                    *mij += ri * rj;
                }
            }
        }
    }
    let trace: f64 = (0..n).map(|i| m[i * n + i]).sum();
    let mut v = vec![1.0; n];
    let mut mv = vec![0.0; n];
    let mut estimate = 0.0;
    for _ in 0..100 {
        for (o, r) in mv.iter_mut().zip(m.chunks(n)) {
            *o = dot(r, &v);
        }
        let norm = dot(&mv, &mv).sqrt();
        if norm == 0.0 {
            return 0.0;
        }
        estimate = dot(&v, &mv) / dot(&v, &v);
        v.iter_mut().zip(&mv).for_each(|(x, &y)| *x = y / norm);
    }
    (1.01 * estimate).min(trace)
}

/// Euclidean projection onto the probability simplex (sort and threshold, Duchi et al. 2008).
fn project_simplex(v: &mut [f64]) {
    let mut u = v.to_vec();
    u.sort_by(|x, y| y.total_cmp(x));
    let mut cum = 0.0;
    let mut theta = 0.0;
    for (k, &x) in u.iter().enumerate() {
        cum += x;
        let t = (cum - 1.0) / (k + 1) as f64;
        if x - t > 0.0 {
            theta = t;
        }
    }
    v.iter_mut().for_each(|x| *x = (*x - theta).max(0.0));
}

/// Projected subgradient descent with weighted averaging (module docs); `w` holds the start
/// and receives the iterate of the lowest `J` seen.
fn subgradient(
    problems: &[FitProblem<'_>],
    w0: &mut [f64],
    nonneg: &[usize],
    params: &ValidMaxMarginParams,
) -> Result<MaxMarginReport> {
    let n = w0.len();
    let (rho, loss) = (params.rho(), params.loss());
    let zero = vec![0.0; n];
    let (j_zero, _) = evaluate(problems, &zero, rho, loss)?;
    let radius = (2.0 * j_zero / rho).sqrt();
    let mut w = w0.to_vec();
    project(&mut w, nonneg, radius);
    let mut j_start = f64::NAN;

    let mut best_w = w.clone();
    let mut best_j = f64::INFINITY;
    let mut returned_average = false;
    let mut avg = w.clone();
    let mut avg_j = f64::NAN;
    let mut last_avg_j = f64::INFINITY;
    let mut iterations = 0;
    let mut converged = false;
    let mut termination = format!("iteration limit ({})", params.max_iterations());
    let mut next = vec![0.0; n];
    for t in 1..=params.max_iterations() {
        let (j, g) = evaluate(problems, &w, rho, loss)?;
        if t == 1 {
            j_start = j;
        }
        if j < best_j {
            best_j = j;
            best_w.copy_from_slice(&w);
            returned_average = false;
        }
        // w̄_t = (t−1)/(t+1) w̄_{t−1} + 2/(t+1) w_t (weights u, Lacoste-Julien et al. 2012).
        let a = 2.0 / (t as f64 + 1.0);
        for (m, &v) in avg.iter_mut().zip(&w) {
            *m = (1.0 - a) * *m + a * v;
        }
        // η_t = 2/(ρ(t+1)).
        let eta = a / rho;
        // ½ρ‖w*‖² ≤ J(w*) ≤ J_best: the ball shrinks with the best objective seen.
        let radius = radius.min((2.0 * best_j / rho).sqrt());
        for ((nv, &v), &gv) in next.iter_mut().zip(&w).zip(&g) {
            *nv = v - eta * gv;
        }
        project(&mut next, nonneg, radius);
        iterations = t;
        let moved = next
            .iter()
            .zip(&w)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        let scale = w.iter().map(|v| v.abs()).fold(1.0, f64::max);
        if moved <= 1e-15 * scale {
            converged = true;
            termination = "stationary: the projected step does not move w".into();
            break;
        }
        std::mem::swap(&mut w, &mut next);
        if t % params.check_every() == 0 {
            let (ja, _) = evaluate(problems, &avg, rho, loss)?;
            avg_j = ja;
            if ja < best_j {
                best_j = ja;
                best_w.copy_from_slice(&avg);
                returned_average = true;
            }
            // The averaged iterate moves smoothly (weight 2/(t+1) per step) where the plain
            // iterates jump along the ball's surface: its J is the one to watch.
            if (last_avg_j - ja).abs() <= params.tol() * ja.abs().max(1.0) {
                converged = true;
                termination = format!(
                    "stagnation: J of the averaged iterate changed by at most {:e} (relative) over {} iterations",
                    params.tol(),
                    params.check_every()
                );
                break;
            }
            last_avg_j = ja;
        }
    }
    if avg_j.is_nan() {
        avg_j = evaluate(problems, &avg, rho, loss)?.0;
        if avg_j < best_j {
            best_j = avg_j;
            best_w.copy_from_slice(&avg);
            returned_average = true;
        }
    }
    w0.copy_from_slice(&best_w);
    Ok(MaxMarginReport {
        objective: best_j,
        start_objective: j_start,
        averaged_objective: Some(avg_j),
        returned_average,
        iterations,
        converged,
        termination,
        ..MaxMarginReport::default()
    })
}

/// Taskar's AMN by max margin on `(MDP, expert labels)` pairs: the step MRFs of the
/// likelihood-trained AMN ([`AlMrfParams::amn`], simplified parametrisation, `w = (θ, λ)`),
/// one per contributing layer of each datum over its labelled states, trained by
/// [`train_max_margin`] from `w = 0` with λ ≥ 0. Returns an [`AlMrf`] with the AMN's switches
/// (plan it, read θ and λ as for [`AlMrf::learn`]; its [`AlMrf::report`] is the default one)
/// and the max-margin report. Errors: no data or no labelled state in a contributing layer,
/// labels that do not fit their MDP, MDPs of different feature dimensions, a contributing
/// layer out of range, and the trainer's.
pub fn learn_amn_max_margin(
    data: &[(&LayeredMdp, &ExpertLabels)],
    params: &ValidMaxMarginParams,
) -> Result<(AlMrf, MaxMarginReport)> {
    let Some(&(first, _)) = data.first() else {
        return Err(ApprenticeError::NoData("no demonstrations".into()));
    };
    let d = first.dim();
    let amn = AlMrfParams::amn().check()?;
    let model = AlMrf::from_weights(d, &amn, vec![0.0; d + 1])?;
    let mut steps = Vec::new();
    let mut xs = Vec::new();
    for (k, &(mdp, labels)) in data.iter().enumerate() {
        labels.check(mdp)?;
        if mdp.dim() != d {
            return Err(ApprenticeError::len(
                format!("reward features of datum {k}"),
                d,
                mdp.dim(),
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
            steps.push(model.step_mrf(mdp, t, None, &nodes)?);
            xs.push(x);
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
        .map(|(mrf, labels)| FitProblem {
            mrf,
            labels,
            weight: 1.0,
        })
        .collect();
    // w = (θ, λ): λ is the last entry (AlMrf's simplified layout with the γ switch off).
    let res = train_max_margin(&problems, &vec![0.0; d + 1], &[d], params)?;
    Ok((model.with_weights(res.w)?, res.report))
}
