//! Maximum-likelihood fitting of [`StepMrf`] parameters with L-BFGS (argmin), paper §4.5.
//!
//! Several labelled models (one per step and demonstration, say) share one parameter vector
//! `w`; the objective minimised is the weighted, L2-regularised negative log-likelihood
//!
//! ```text
//! J(w) = − Σ_k c_k · ℓ_k(w) + ½ Σ_p ρ_p w_p²,      ∇J(w) = − Σ_k c_k ∇ℓ_k(w) + ρ ⊙ w
//! ```
//!
//! with `ℓ_k` the log-likelihood of Eq. 3 (or its pseudo-likelihood / mean-field counterpart
//! on large components, [`crate::likelihood`]), `c_k ≥ 0` the problems' weights and `ρ_p ≥ 0`
//! one regularisation weight per parameter (all zero allowed). With exact or pseudo-likelihood
//! terms `J` is convex, so L-BFGS reaches its unique minimum whenever `ρ > 0` or the data pin
//! the optimum down (at `ρ = 0` the optimum matches moments: `Σ_k c_k E_w[s_k] = Σ_k c_k s_k(x_k)`).
//!
//! Evaluation: every problem is cut into fixed work units ([`crate::likelihood`]); all units of
//! all problems run in parallel on rayon's pool, and their results are summed in problem then
//! unit order, so `J` and `∇J` are bit-identical whatever the thread count. The component
//! decomposition (and pseudo-likelihood's neighbour terms) are prepared once per fit
//! ([`PreparedObjective`] offers the same to callers). argmin asks for the cost and the
//! gradient separately at the same point; the last evaluation is cached so each point costs
//! one pass.
//!
//! Stopping: `‖∇J‖₂ ≤ tol · max(1, |J|)` — relative to the objective's scale, so that summing
//! rather than averaging over thousands of nodes does not make the test unreachable in double
//! precision — or the iteration budget; a failed line search restarts L-BFGS with an empty
//! memory while the runs still progress ([`fit`]).

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use argmin::core::{CostFunction, Executor, Gradient, State, TerminationReason};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use rayon::prelude::*;

use crate::error::{ApprenticeError, Result};
use crate::likelihood::{Acc, ComponentReport, Plan, ValidLikelihoodParams};
use crate::step::StepMrf;

/// Restarts of L-BFGS with an empty memory after failed line searches (see [`fit`]).
const MAX_RESTARTS: usize = 5;

/// Parameters of [`fit`], unchecked; [`FitParams::check`] validates them.
#[derive(Debug, Clone, PartialEq)]
pub struct FitParams {
    /// Most L-BFGS iterations (≥ 1; default 2,000: a cap, not a budget — the default grasp
    /// fit of `mfp grasp` converges in fewer, see its `metrics.json`).
    pub max_iterations: u64,
    /// Converged when `‖∇J(w)‖₂ ≤ gradient_tolerance · max(1, |J(w)|)` (> 0, finite; default
    /// `1e-6`). Relative to the objective's scale, so that rescaling all problem weights
    /// (summing or averaging over thousands of nodes) does not change when the fit stops: an
    /// absolute `1e-6` on an objective of `10⁴` asks for more than the line search can
    /// resolve in double precision.
    pub gradient_tolerance: f64,
    /// L-BFGS memory: correction pairs kept (≥ 1; default 10).
    pub memory: usize,
    /// Stagnation test: the fit also stops when an iteration lowers `J` by less than
    /// `cost_tolerance · max(|J|, 1)` (≥ 0, finite; default 0, off: near the optimum L-BFGS
    /// still makes progress through the gradient where `J` changes by less than its rounding).
    pub cost_tolerance: f64,
}

impl Default for FitParams {
    fn default() -> Self {
        FitParams {
            max_iterations: 2000,
            gradient_tolerance: 1e-6,
            memory: 10,
            cost_tolerance: 0.0,
        }
    }
}

impl FitParams {
    /// The defaults (field docs).
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets the most L-BFGS iterations.
    pub fn max_iterations(mut self, n: u64) -> Self {
        self.max_iterations = n;
        self
    }

    /// Sets the gradient-norm tolerance.
    pub fn gradient_tolerance(mut self, tol: f64) -> Self {
        self.gradient_tolerance = tol;
        self
    }

    /// Sets the L-BFGS memory.
    pub fn memory(mut self, m: usize) -> Self {
        self.memory = m;
        self
    }

    /// Sets the relative stagnation tolerance on `J`.
    pub fn cost_tolerance(mut self, tol: f64) -> Self {
        self.cost_tolerance = tol;
        self
    }

    /// Validates the parameters.
    pub fn check(self) -> Result<ValidFitParams> {
        if !(self.cost_tolerance.is_finite() && self.cost_tolerance >= 0.0) {
            return Err(ApprenticeError::param(
                "cost_tolerance",
                self.cost_tolerance,
                "must be non-negative and finite",
            ));
        }
        if self.max_iterations == 0 {
            return Err(ApprenticeError::param(
                "max_iterations",
                0,
                "at least one iteration",
            ));
        }
        if !(self.gradient_tolerance.is_finite() && self.gradient_tolerance > 0.0) {
            return Err(ApprenticeError::param(
                "gradient_tolerance",
                self.gradient_tolerance,
                "must be positive and finite",
            ));
        }
        if self.memory == 0 {
            return Err(ApprenticeError::param(
                "memory",
                0,
                "at least one correction pair",
            ));
        }
        Ok(ValidFitParams(self))
    }
}

/// Checked [`FitParams`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ValidFitParams(FitParams);

impl ValidFitParams {
    /// The checked parameters.
    pub fn get(&self) -> &FitParams {
        &self.0
    }
}

/// One labelled model: its log-likelihood enters the objective with weight `weight` (≥ 0).
#[derive(Debug, Clone, Copy)]
pub struct FitProblem<'a> {
    /// The model.
    pub mrf: &'a StepMrf,
    /// The expert's labelling (one label per node).
    pub labels: &'a [u32],
    /// The weight `c_k` of this problem's log-likelihood.
    pub weight: f64,
}

/// What [`fit`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct FitResult {
    /// The last iterate (where the gradient test was made; the line search's sufficient
    /// decrease makes it the lowest objective seen, up to rounding).
    pub w: Vec<f64>,
    /// `J(w)`.
    pub objective: f64,
    /// L-BFGS iterations run.
    pub iterations: u64,
    /// Evaluations of `J` and `∇J` (the line search's included).
    pub evaluations: u64,
    /// `‖∇J(w)‖₂`.
    pub gradient_norm: f64,
    /// `‖∇J(w)‖₂ ≤` [`FitParams::gradient_tolerance`] `· max(1, |J(w)|)`.
    pub converged: bool,
    /// Why the optimiser stopped (argmin's termination reason).
    pub termination: String,
    /// The methods the components used, over all problems.
    pub report: ComponentReport,
    /// Wall time of the fit.
    pub seconds: f64,
}

/// `J(w)` and `∇J(w)` (module docs).
///
/// Errors: no problem ([`ApprenticeError::NoData`]); problems with different parameter counts,
/// `w` or `l2` of the wrong length, labels of the wrong length or out of range; non-finite `w`,
/// `l2` or weights, negative `l2` or weights.
pub fn objective(
    problems: &[FitProblem<'_>],
    w: &[f64],
    l2: &[f64],
    lik: &ValidLikelihoodParams,
) -> Result<(f64, Vec<f64>)> {
    validate(problems, w, l2)?;
    let plans = plans(problems, lik);
    let (j, g, _) = evaluate(problems, &plans, w, l2, lik);
    Ok((j, g))
}

/// [`objective`] with the per-problem preparation done once — the component decomposition,
/// the work units and pseudo-likelihood's neighbour terms at the problems' labellings — as
/// [`fit`] does: repeated evaluations then pay for the evaluation alone.
#[derive(Debug)]
pub struct PreparedObjective<'a> {
    problems: &'a [FitProblem<'a>],
    plans: Vec<Plan>,
    l2: &'a [f64],
    lik: ValidLikelihoodParams,
}

impl<'a> PreparedObjective<'a> {
    /// Prepares `J` for `problems` and `l2`. Errors: as [`objective`], except those about `w`.
    pub fn new(
        problems: &'a [FitProblem<'a>],
        l2: &'a [f64],
        lik: &ValidLikelihoodParams,
    ) -> Result<PreparedObjective<'a>> {
        let n = problems.first().map_or(0, |p| p.mrf.num_params());
        validate(problems, &vec![0.0; n], l2)?;
        Ok(PreparedObjective {
            problems,
            plans: plans(problems, lik),
            l2,
            lik: lik.clone(),
        })
    }

    /// Number of parameters.
    pub fn num_params(&self) -> usize {
        self.l2.len()
    }

    /// The methods the components use, over all problems.
    pub fn report(&self) -> ComponentReport {
        let mut report = ComponentReport::default();
        for p in &self.plans {
            report.merge(&p.report());
        }
        report
    }

    /// `J(w)` and `∇J(w)`, bit-identical to [`objective`]. Errors: `w` of the wrong length or
    /// not finite.
    pub fn evaluate(&self, w: &[f64]) -> Result<(f64, Vec<f64>)> {
        if w.len() != self.num_params() {
            return Err(ApprenticeError::len(
                "parameters w",
                self.num_params(),
                w.len(),
            ));
        }
        validate_params(w, "w")?;
        let (j, g, _) = evaluate(self.problems, &self.plans, w, self.l2, &self.lik);
        Ok((j, g))
    }
}

/// Minimises `J` (module docs) with L-BFGS and the Moré–Thuente line search, from `w0`.
///
/// Stops when `‖∇J‖₂ ≤` [`FitParams::gradient_tolerance`] `· max(1, |J|)` (then
/// [`FitResult::converged`]),
/// after [`FitParams::max_iterations`], or on stagnation ([`FitParams::cost_tolerance`]).
/// When the line search fails first (near the optimum, rounding can make a stored curvature
/// pair give an ascent direction), L-BFGS restarts from the last iterate with an empty memory
/// (steepest descent first), at most 5 times and only while each run still lowers `J` or
/// `‖∇J‖₂`.
/// Iterations count over all restarts.
///
/// Errors: as [`objective`] (with `w0` for `w`), and [`ApprenticeError::Optimizer`] when
/// argmin itself fails.
pub fn fit(
    problems: &[FitProblem<'_>],
    w0: &[f64],
    l2: &[f64],
    lik: &ValidLikelihoodParams,
    params: &ValidFitParams,
) -> Result<FitResult> {
    let start = Instant::now();
    validate(problems, w0, l2)?;
    let params = params.get();
    let plans = plans(problems, lik);
    let mut report = ComponentReport::default();
    for p in &plans {
        report.merge(&p.report());
    }
    let evaluations = AtomicU64::new(0);
    // A fresh objective per run (argmin drops the problem when a line search fails), its
    // cache primed with the starting point so that argmin's first request costs nothing.
    let new_cost = |w: &[f64], j: f64, g: &[f64]| Objective {
        problems,
        plans: &plans,
        l2,
        lik,
        cache: Mutex::new(Some((w.to_vec(), j, g.to_vec()))),
        evaluations: &evaluations,
    };
    let optimizer = |e: argmin::core::Error| ApprenticeError::Optimizer(e.to_string());
    let mut w = w0.to_vec();
    let (mut j, mut grad, _) = evaluate(problems, &plans, &w, l2, lik);
    evaluations.fetch_add(1, Ordering::Relaxed);
    let mut iterations = 0u64;
    let mut restarts = 0usize;
    let norm_of = |g: &[f64]| g.iter().map(|v| v * v).sum::<f64>().sqrt();
    let done = |w, j, iterations, norm, termination: &str| {
        Ok(finish(
            w,
            j,
            iterations,
            &evaluations,
            norm,
            termination,
            report,
            start,
            params,
        ))
    };
    loop {
        // The tests at the current J: ‖∇J‖ ≤ tol · max(1, |J|) and the stagnation threshold.
        let scale = j.abs().max(1.0);
        let tol_grad = params.gradient_tolerance * scale;
        let tol_cost = params.cost_tolerance * scale;
        let norm = norm_of(&grad);
        if norm <= tol_grad {
            return done(w, j, iterations, norm, "gradient below tolerance");
        }
        if iterations >= params.max_iterations {
            return done(
                w,
                j,
                iterations,
                norm,
                "maximum number of iterations reached",
            );
        }
        let solver = LBFGS::new(MoreThuenteLineSearch::new(), params.memory)
            .with_tolerance_grad(tol_grad)
            .and_then(|s| s.with_tolerance_cost(tol_cost))
            .map_err(optimizer)?;
        let remaining = params.max_iterations - iterations;
        let (start_w, start_j) = (std::mem::take(&mut w), j);
        let start_g = std::mem::take(&mut grad);
        let start_norm = norm;
        let res = Executor::new(new_cost(&start_w, start_j, &start_g), solver)
            .configure(|s| s.param(start_w.clone()).max_iters(remaining))
            .ctrlc(false)
            .run()
            .map_err(optimizer)?;
        let state = res.state();
        let run_iterations = state.get_iter();
        iterations += run_iterations;
        let reason = state.get_termination_reason().cloned();
        match (state.get_param(), state.get_gradient()) {
            (Some(p), Some(g)) if run_iterations > 0 => {
                w = p.clone();
                grad = g.clone();
                j = state.get_cost();
            }
            _ => {
                // A failed line search leaves no current iterate in argmin's state: take the
                // best one (the last accepted step) and evaluate there.
                match state.get_best_param() {
                    Some(p) if run_iterations > 0 && state.get_best_cost() <= start_j => {
                        w = p.clone();
                        validate_params(&w, "fitted w")?;
                        (j, grad, _) = evaluate(problems, &plans, &w, l2, lik);
                        evaluations.fetch_add(1, Ordering::Relaxed);
                    }
                    _ => {
                        w = start_w;
                        grad = start_g;
                    }
                }
            }
        }
        validate_params(&w, "fitted w")?;
        let norm = norm_of(&grad);
        if norm <= params.gradient_tolerance * j.abs().max(1.0) {
            return done(w, j, iterations, norm, "gradient below tolerance");
        }
        let progress = start_j > j || norm < start_norm;
        let (restart, text) = match &reason {
            // The gradient test passed at the run's (larger) J: go on at the new scale.
            Some(TerminationReason::SolverConverged) if norm <= tol_grad => (
                true,
                "argmin's gradient test passed at a larger scale of J".to_string(),
            ),
            Some(TerminationReason::SolverConverged) => (
                false,
                "no further progress (cost change below tolerance)".to_string(),
            ),
            // A failed line search (near the optimum, rounding can make a stored curvature
            // pair give an ascent direction): restart from the last iterate with an empty
            // memory, whose first direction is steepest descent.
            Some(TerminationReason::SolverExit(text)) => (true, text.clone()),
            Some(r) => (false, r.text().to_string()),
            None => (false, "not terminated".to_string()),
        };
        if !restart {
            return done(w, j, iterations, norm, &text);
        }
        if !progress {
            return done(
                w,
                j,
                iterations,
                norm,
                &format!("{text}; no progress since the last restart"),
            );
        }
        if restarts == MAX_RESTARTS {
            return done(
                w,
                j,
                iterations,
                norm,
                &format!("{text}; restarts exhausted"),
            );
        }
        restarts += 1;
    }
}

/// The result of a fit ended at `w`.
fn finish(
    w: Vec<f64>,
    objective: f64,
    iterations: u64,
    evaluations: &AtomicU64,
    grad_norm: f64,
    termination: &str,
    report: ComponentReport,
    start: Instant,
    params: &FitParams,
) -> FitResult {
    FitResult {
        w,
        objective,
        iterations,
        evaluations: evaluations.load(Ordering::Relaxed),
        gradient_norm: grad_norm,
        converged: grad_norm <= params.gradient_tolerance * objective.abs().max(1.0),
        termination: termination.to_string(),
        report,
        seconds: start.elapsed().as_secs_f64(),
    }
}

/// Shapes, finiteness and signs of the inputs.
fn validate(problems: &[FitProblem<'_>], w: &[f64], l2: &[f64]) -> Result<()> {
    let Some(first) = problems.first() else {
        return Err(ApprenticeError::NoData("no labelled model to fit".into()));
    };
    let n = first.mrf.num_params();
    for (k, p) in problems.iter().enumerate() {
        if p.mrf.num_params() != n {
            return Err(ApprenticeError::len(
                format!("parameters of problem {k} (as problem 0)"),
                n,
                p.mrf.num_params(),
            ));
        }
        if !p.weight.is_finite() {
            return Err(ApprenticeError::NonFinite {
                what: "problem weight",
                at: format!("problem {k}"),
                value: p.weight,
            });
        }
        if p.weight < 0.0 {
            return Err(ApprenticeError::param(
                "weight",
                p.weight,
                format!("problem {k}: weights must be non-negative"),
            ));
        }
        p.mrf.check_labels(p.labels)?;
    }
    if w.len() != n {
        return Err(ApprenticeError::len("parameters w", n, w.len()));
    }
    validate_params(w, "w")?;
    if l2.len() != n {
        return Err(ApprenticeError::len("L2 weights", n, l2.len()));
    }
    if let Some(p) = l2.iter().position(|v| !v.is_finite()) {
        return Err(ApprenticeError::NonFinite {
            what: "L2 weight",
            at: format!("l2[{p}]"),
            value: l2[p],
        });
    }
    if let Some(p) = l2.iter().position(|&v| v < 0.0) {
        return Err(ApprenticeError::param(
            "l2",
            l2[p],
            format!("l2[{p}] must be non-negative"),
        ));
    }
    Ok(())
}

fn validate_params(w: &[f64], what: &'static str) -> Result<()> {
    match w.iter().position(|v| !v.is_finite()) {
        Some(k) => Err(ApprenticeError::NonFinite {
            what,
            at: format!("w[{k}]"),
            value: w[k],
        }),
        None => Ok(()),
    }
}

fn plans(problems: &[FitProblem<'_>], lik: &ValidLikelihoodParams) -> Vec<Plan> {
    problems
        .par_iter()
        .map(|p| Plan::new(p.mrf, lik.get(), Some(p.labels)))
        .collect()
}

/// `J`, `∇J` and the report at a checked `w`: all work units of all problems in parallel,
/// summed in problem then unit order.
fn evaluate(
    problems: &[FitProblem<'_>],
    plans: &[Plan],
    w: &[f64],
    l2: &[f64],
    lik: &ValidLikelihoodParams,
) -> (f64, Vec<f64>, ComponentReport) {
    let tasks: Vec<(usize, usize)> = plans
        .iter()
        .enumerate()
        .flat_map(|(k, p)| (0..p.num_units()).map(move |u| (k, u)))
        .collect();
    let parts: Vec<Acc> = tasks
        .par_iter()
        .map(|&(k, u)| {
            let pr = &problems[k];
            plans[k].eval_unit(pr.mrf, w, Some(pr.labels), lik.get(), u)
        })
        .collect();
    let n = w.len();
    // ½ Σ_p ρ_p w_p² and ρ ⊙ w.
    let mut j = 0.5 * l2.iter().zip(w).map(|(r, x)| r * x * x).sum::<f64>();
    let mut grad: Vec<f64> = l2.iter().zip(w).map(|(r, x)| r * x).collect();
    let mut report = ComponentReport::default();
    let mut at = 0;
    let mut g_k = vec![0.0; n];
    for (k, plan) in plans.iter().enumerate() {
        let mut v_k = 0.0;
        g_k.iter_mut().for_each(|g| *g = 0.0);
        for a in &parts[at..at + plan.num_units()] {
            v_k += a.value;
            g_k.iter_mut().zip(&a.grad).for_each(|(g, v)| *g += v);
        }
        at += plan.num_units();
        let c = problems[k].weight;
        j -= c * v_k;
        grad.iter_mut().zip(&g_k).for_each(|(g, v)| *g -= c * v);
        report.merge(&plan.report());
    }
    (j, grad, report)
}

/// A point `w` with `J(w)` and `∇J(w)`.
type Evaluation = (Vec<f64>, f64, Vec<f64>);

/// argmin's view of `J`, caching the last point.
struct Objective<'a, 'b> {
    problems: &'a [FitProblem<'b>],
    plans: &'a [Plan],
    l2: &'a [f64],
    lik: &'a ValidLikelihoodParams,
    cache: Mutex<Option<Evaluation>>,
    /// Evaluations made (cache misses).
    evaluations: &'a AtomicU64,
}

impl Objective<'_, '_> {
    fn at(&self, w: &[f64]) -> std::result::Result<(f64, Vec<f64>), argmin::core::Error> {
        let mut cache = self
            .cache
            .lock()
            .map_err(|_| argmin::core::Error::msg("objective cache poisoned"))?;
        if let Some((cw, j, g)) = cache.as_ref()
            && cw.as_slice() == w
        {
            return Ok((*j, g.clone()));
        }
        if w.iter().any(|v| !v.is_finite()) {
            return Err(argmin::core::Error::msg(
                "the line search proposed non-finite parameters",
            ));
        }
        let (j, g, _) = evaluate(self.problems, self.plans, w, self.l2, self.lik);
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        *cache = Some((w.to_vec(), j, g.clone()));
        Ok((j, g))
    }
}

impl CostFunction for Objective<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, w: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        self.at(w).map(|(j, _)| j)
    }
}

impl Gradient for Objective<'_, '_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;

    fn gradient(&self, w: &Vec<f64>) -> std::result::Result<Vec<f64>, argmin::core::Error> {
        self.at(w).map(|(_, g)| g)
    }
}
