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
//! decomposition is computed once per fit. argmin asks for the cost and the gradient
//! separately at the same point; the last evaluation is cached so each point costs one pass.

use std::sync::Mutex;
use std::time::Instant;

use argmin::core::{CostFunction, Executor, Gradient, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use rayon::prelude::*;

use crate::error::{ApprenticeError, Result};
use crate::likelihood::{Acc, ComponentReport, Plan, ValidLikelihoodParams};
use crate::step::StepMrf;

/// Parameters of [`fit`], unchecked; [`FitParams::check`] validates them.
#[derive(Debug, Clone, PartialEq)]
pub struct FitParams {
    /// Most L-BFGS iterations (≥ 1; default 200).
    pub max_iterations: u64,
    /// Converged when `‖∇J(w)‖₂` falls below this (> 0, finite; default `1e-6`).
    pub gradient_tolerance: f64,
    /// L-BFGS memory: correction pairs kept (≥ 1; default 10).
    pub memory: usize,
}

impl Default for FitParams {
    fn default() -> Self {
        FitParams {
            max_iterations: 200,
            gradient_tolerance: 1e-6,
            memory: 10,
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

    /// Validates the parameters.
    pub fn check(self) -> Result<ValidFitParams> {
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
    /// The parameters at the lowest objective seen.
    pub w: Vec<f64>,
    /// `J(w)`.
    pub objective: f64,
    /// L-BFGS iterations run.
    pub iterations: u64,
    /// `‖∇J(w)‖₂` is below [`FitParams::gradient_tolerance`].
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

/// Minimises `J` (module docs) with L-BFGS and the Moré–Thuente line search, from `w0`.
///
/// Errors: as [`objective`] (with `w0` for `w`), and [`ApprenticeError::Optimizer`] when
/// argmin itself fails. A line search that can make no further progress ends the fit (its
/// reason is in [`FitResult::termination`]; [`FitResult::converged`] tells whether the
/// gradient tolerance was met).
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
    let cost = Objective {
        problems,
        plans: &plans,
        l2,
        lik,
        cache: Mutex::new(None),
    };
    let optimizer = |e: argmin::core::Error| ApprenticeError::Optimizer(e.to_string());
    let solver = LBFGS::new(MoreThuenteLineSearch::new(), params.memory)
        .with_tolerance_grad(params.gradient_tolerance)
        .map_err(optimizer)?;
    let res = Executor::new(cost, solver)
        .configure(|s| s.param(w0.to_vec()).max_iters(params.max_iterations))
        .ctrlc(false)
        .run()
        .map_err(optimizer)?;
    let state = res.state();
    let w = state
        .get_best_param()
        .or_else(|| state.get_param())
        .cloned()
        .unwrap_or_else(|| w0.to_vec());
    let termination = state
        .get_termination_reason()
        .map(|r| r.text().to_string())
        .unwrap_or_else(|| "not terminated".to_string());
    let iterations = state.get_iter();
    validate_params(&w, "fitted w")?;
    let (objective, grad, _) = evaluate(problems, &plans, &w, l2, lik);
    let norm = grad.iter().map(|g| g * g).sum::<f64>().sqrt();
    Ok(FitResult {
        w,
        objective,
        iterations,
        converged: norm < params.gradient_tolerance,
        termination,
        report,
        seconds: start.elapsed().as_secs_f64(),
    })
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
        .map(|p| Plan::new(p.mrf, lik.get(), true))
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
