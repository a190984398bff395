//! The dual of relative entropy policy search (REPS; Peters, Mülling & Altün 2010), the closest
//! published relative of the λ update of Algorithm 1, step 5 (docs/design.md §3, "The dual of §3.3").
//!
//! REPS reweights samples by the distribution closest to the sampling one that improves the
//! objective under a KL bound `KL(p ‖ q) ≤ ε`. Its dual is one convex problem:
//!
//! **Episodic** (one return `J_i` per sample, as mushroom-rl's `REPS`):
//!
//! ```text
//! g(η) = η ε + η log( (1/N) Σ_i exp((J_i − J_max)/η) ) + J_max,      η > 0,
//! g′(η) = ε + log mean exp(z/η) − E_p[z]/η,      g″(η) = Var_p(z)/η³ ≥ 0,
//! ```
//!
//! with `z = J − J_max` and `p_i ∝ exp(z_i/η)`, the normalised weights. Subtracting `J_max`
//! keeps every exponent ≤ 0. At the minimiser `g′(η*) = 0`, i.e. `KL(p ‖ uniform) = ε`.
//!
//! **Step-based** (rllab's average-reward REPS): Bellman errors `δ_i = r_i + (φ′_i − φ_i)ᵀ v`
//! with a value-function parameter `v`, and
//!
//! ```text
//! g(η, v) = η ε + η log( (1/N) Σ_i exp(δ_i/η) ),
//! ∇_v g = Fᵀp,  ∂_η g = ε + log mean exp(δ/η) − E_p[δ]/η,
//! ∇²_vv g = Cov_p(F)/η,  ∂_η∇_v g = −Cov_p(F, δ)/η²,  ∂²_ηη g = Var_p(δ)/η³,
//! ```
//!
//! jointly convex in `(η, v)` (a perspective of log-sum-exp plus a linear term).
//!
//! # Solvers
//!
//! The episodic dual is one-dimensional: Newton's method on `g′ = 0` inside a bracket
//! `[lo, hi]` with `g′(lo) < 0 < g′(hi)`, falling back on bisection (in log η) whenever a
//! Newton step leaves the bracket, until the bracket or the step is below `tolerance · η`.
//! As `η → 0`, `g′ → ε − log(N/k)` (`k` samples attain `J_max`): if that is `≥ 0` (e.g. all
//! returns equal) the dual has no interior minimiser and the solver returns the limit `η* = 0`,
//! the weights uniform over the maximisers and the dual value `J_max`.
//!
//! The step-based dual is solved by damped Newton on `(η, v)`: a Cholesky solve of the
//! Hessian (with a Levenberg shift if it is not numerically positive definite), a
//! fraction-to-boundary rule keeping `η > 0` and Armijo backtracking, until the gradient is
//! below `tolerance`.

use faer::linalg::matmul::matmul;
use faer::{Accum, Col, Mat, Par};

use crate::error::SearchError;

const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<ValidRepsParams>();
    send_sync::<EpisodicReps>();
    send_sync::<StepReps>();
};

/// REPS solver parameters, unchecked; [`RepsParams::check`] validates them.
#[derive(Debug, Clone, PartialEq)]
pub struct RepsParams {
    /// The KL bound ε (> 0).
    pub eps: f64,
    /// Relative tolerance on η (episodic) or on the gradient (step-based); default 1e-10.
    pub tolerance: f64,
    /// Iteration limit; default 200.
    pub max_iterations: usize,
}

impl RepsParams {
    /// KL bound `eps`, tolerance 1e-10, 200 iterations.
    pub fn new(eps: f64) -> Self {
        RepsParams {
            eps,
            tolerance: 1e-10,
            max_iterations: 200,
        }
    }

    /// Sets the tolerance.
    pub fn tolerance(mut self, tolerance: f64) -> Self {
        self.tolerance = tolerance;
        self
    }

    /// Sets the iteration limit.
    pub fn max_iterations(mut self, n: usize) -> Self {
        self.max_iterations = n;
        self
    }

    /// Validates: ε finite and > 0, tolerance finite and > 0, at least one iteration.
    pub fn check(self) -> Result<ValidRepsParams, SearchError> {
        if !(self.eps.is_finite() && self.eps > 0.0) {
            return Err(SearchError::param(
                "eps",
                self.eps,
                "must be finite and > 0",
            ));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(SearchError::param(
                "tolerance",
                self.tolerance,
                "must be finite and > 0",
            ));
        }
        if self.max_iterations == 0 {
            return Err(SearchError::param(
                "max_iterations",
                0,
                "must be at least 1",
            ));
        }
        Ok(ValidRepsParams(self))
    }
}

/// Checked [`RepsParams`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidRepsParams(RepsParams);

impl ValidRepsParams {
    /// The checked parameters.
    pub fn get(&self) -> &RepsParams {
        &self.0
    }
}

/// The solution of the episodic REPS dual.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodicReps {
    /// The minimising temperature η* (0 in the degenerate case, module docs).
    pub eta: f64,
    /// The dual value `g(η*)`.
    pub dual: f64,
    /// The normalised weights `p_i ∝ exp((J_i − J_max)/η*)`.
    pub weights: Vec<f64>,
    /// Newton or bisection iterations used.
    pub iterations: usize,
}

/// The solution of the step-based REPS dual.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReps {
    /// The minimising temperature η*.
    pub eta: f64,
    /// The minimising value-function parameters v*.
    pub v: Vec<f64>,
    /// The dual value `g(η*, v*)`.
    pub dual: f64,
    /// The normalised weights `p_i ∝ exp(δ_i/η*)`.
    pub weights: Vec<f64>,
    /// Newton iterations used.
    pub iterations: usize,
}

/// `KL(p ‖ uniform) = Σ_i p_i log(N p_i)` of normalised weights (0 log 0 = 0).
pub fn kl_from_uniform(weights: &[f64]) -> f64 {
    let n = weights.len() as f64;
    weights
        .iter()
        .filter(|&&p| p > 0.0)
        .map(|&p| p * (n * p).ln())
        .sum()
}

fn check_samples(what: &'static str, values: &[f64]) -> Result<(), SearchError> {
    if values.is_empty() {
        return Err(SearchError::len(what, 1, 0));
    }
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(SearchError::NonFinite {
            what,
            at: format!("sample {i}"),
            value: values[i],
        }),
        None => Ok(()),
    }
}

/// For `x ≤ 0` with max 0 and `η > 0`: `(log mean exp(x/η), E_p[x], Var_p(x))`, `p ∝ exp(x/η)`.
fn tilted_moments(x: &[f64], eta: f64) -> (f64, f64, f64) {
    let (mut total, mut first) = (0.0, 0.0);
    for &xi in x {
        let e = (xi / eta).exp();
        total += e;
        first += e * xi;
    }
    let mean = first / total;
    let var = x
        .iter()
        .map(|&xi| (xi / eta).exp() * (xi - mean) * (xi - mean))
        .sum::<f64>()
        / total;
    ((total / x.len() as f64).ln(), mean, var)
}

/// The episodic REPS dual `g(η)` (module docs) at one η > 0, for checks and plots.
pub fn episodic_dual(returns: &[f64], eps: f64, eta: f64) -> Result<f64, SearchError> {
    check_samples("returns", returns)?;
    if !(eta.is_finite() && eta > 0.0) {
        return Err(SearchError::param("eta", eta, "must be finite and > 0"));
    }
    let max = returns.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let z: Vec<f64> = returns.iter().map(|j| j - max).collect();
    let (lme, _, _) = tilted_moments(&z, eta);
    Ok(eta * eps + eta * lme + max)
}

/// Minimises the episodic REPS dual over η > 0 (safeguarded Newton, module docs).
///
/// Errors: no returns, a non-finite return, or no convergence within the iteration limit.
pub fn episodic_reps(
    returns: &[f64],
    params: &ValidRepsParams,
) -> Result<EpisodicReps, SearchError> {
    check_samples("returns", returns)?;
    let RepsParams {
        eps,
        tolerance,
        max_iterations,
    } = *params.get();
    let n = returns.len();
    let max = returns.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let z: Vec<f64> = returns.iter().map(|j| j - max).collect();
    let at_max = z.iter().filter(|&&x| x == 0.0).count();
    if eps >= (n as f64 / at_max as f64).ln() {
        // g′ > 0 everywhere: the infimum is the limit η → 0.
        let weights = z
            .iter()
            .map(|&x| if x == 0.0 { 1.0 / at_max as f64 } else { 0.0 })
            .collect();
        return Ok(EpisodicReps {
            eta: 0.0,
            dual: max,
            weights,
            iterations: 0,
        });
    }
    let derivative = |eta: f64| {
        let (lme, mean, var) = tilted_moments(&z, eta);
        (eps + lme - mean / eta, var / (eta * eta * eta))
    };
    // Bracket: g′ → ε > 0 as η → ∞ and g′ → ε − log(N/k) < 0 as η → 0.
    let scale = z
        .iter()
        .map(|x| x.abs())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let (mut lo, mut hi) = (scale, scale);
    let mut iterations = 0;
    while derivative(hi).0 <= 0.0 {
        hi *= 2.0;
        iterations += 1;
        if iterations > 2 * max_iterations {
            return Err(no_convergence("the upper bracket of η"));
        }
    }
    while derivative(lo).0 >= 0.0 {
        lo *= 0.5;
        iterations += 1;
        if iterations > 2 * max_iterations || lo < 1e-300 {
            return Err(no_convergence("the lower bracket of η"));
        }
    }
    let mut eta = (lo * hi).sqrt();
    let mut converged = false;
    for _ in 0..max_iterations {
        iterations += 1;
        let (d1, d2) = derivative(eta);
        if d1 == 0.0 {
            converged = true;
            break;
        }
        if d1 < 0.0 {
            lo = eta;
        } else {
            hi = eta;
        }
        let newton = eta - d1 / d2;
        let next = if d2 > 0.0 && newton > lo && newton < hi {
            newton
        } else {
            (lo * hi).sqrt()
        };
        let step = (next - eta).abs();
        eta = next;
        if step <= tolerance * eta || hi - lo <= tolerance * eta {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(no_convergence("the episodic REPS dual"));
    }
    let (lme, _, _) = tilted_moments(&z, eta);
    let mut weights: Vec<f64> = z.iter().map(|&x| (x / eta).exp()).collect();
    let total: f64 = weights.iter().sum();
    weights.iter_mut().for_each(|w| *w /= total);
    Ok(EpisodicReps {
        eta,
        dual: eta * eps + eta * lme + max,
        weights,
        iterations,
    })
}

fn no_convergence(what: &'static str) -> SearchError {
    SearchError::param("max_iterations", what, "the solver did not converge")
}

/// The step-based REPS dual `g(η, v)` (module docs); `features` holds the feature differences
/// `φ′_i − φ_i`, row-major `N × d`.
pub fn step_dual(
    rewards: &[f64],
    features: &[f64],
    eps: f64,
    eta: f64,
    v: &[f64],
) -> Result<f64, SearchError> {
    check_step_inputs(rewards, features, v.len())?;
    if !(eta.is_finite() && eta > 0.0) {
        return Err(SearchError::param("eta", eta, "must be finite and > 0"));
    }
    let delta = bellman_errors(rewards, features, v);
    let max = delta.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let shifted: Vec<f64> = delta.iter().map(|d| d - max).collect();
    let (lme, _, _) = tilted_moments(&shifted, eta);
    Ok(eta * eps + max + eta * lme)
}

fn check_step_inputs(rewards: &[f64], features: &[f64], dim: usize) -> Result<(), SearchError> {
    check_samples("rewards", rewards)?;
    if features.len() != rewards.len() * dim {
        return Err(SearchError::len(
            "feature-difference entries (samples × dimension)",
            rewards.len() * dim,
            features.len(),
        ));
    }
    match features.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(SearchError::NonFinite {
            what: "feature difference",
            at: format!("sample {}, feature {}", i / dim.max(1), i % dim.max(1)),
            value: features[i],
        }),
        None => Ok(()),
    }
}

/// `δ = r + F v`.
fn bellman_errors(rewards: &[f64], features: &[f64], v: &[f64]) -> Vec<f64> {
    let d = v.len();
    rewards
        .iter()
        .enumerate()
        .map(|(i, &r)| {
            r + features[i * d..(i + 1) * d]
                .iter()
                .zip(v)
                .map(|(f, x)| f * x)
                .sum::<f64>()
        })
        .collect()
}

/// The value, gradient and Hessian of the step-based dual at `(η, v)`; unknowns ordered
/// `(η, v_1, …, v_d)`.
fn step_model(
    rewards: &[f64],
    features: &[f64],
    eps: f64,
    eta: f64,
    v: &[f64],
) -> (f64, Vec<f64>, Mat<f64>, Vec<f64>) {
    let (n, d) = (rewards.len(), v.len());
    let delta = bellman_errors(rewards, features, v);
    let max = delta.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut p: Vec<f64> = delta.iter().map(|x| ((x - max) / eta).exp()).collect();
    let total: f64 = p.iter().sum();
    p.iter_mut().for_each(|x| *x /= total);
    let lme = (total / n as f64).ln();
    let value = eta * eps + max + eta * lme;
    let mean_delta: f64 = p.iter().zip(&delta).map(|(p, x)| p * x).sum();
    // E_p[F] and the centred quantities.
    let mut mean_f = vec![0.0; d];
    for (i, &pi) in p.iter().enumerate() {
        for (m, f) in mean_f.iter_mut().zip(&features[i * d..(i + 1) * d]) {
            *m += pi * f;
        }
    }
    let centred_f = Mat::from_fn(n, d, |i, k| features[i * d + k] - mean_f[k]);
    let centred_delta = Col::from_fn(n, |i| delta[i] - mean_delta);
    let weighted_f = Mat::from_fn(n, d, |i, k| p[i] * centred_f[(i, k)]);
    // Sequential products (faer's `*` would use the global parallelism).
    let mut cov_ff = Mat::<f64>::zeros(d, d);
    matmul(
        cov_ff.as_mut(),
        Accum::Replace,
        weighted_f.transpose(),
        centred_f.as_ref(),
        1.0,
        Par::Seq,
    );
    let mut cov_fd = Mat::<f64>::zeros(d, 1);
    matmul(
        cov_fd.as_mut(),
        Accum::Replace,
        weighted_f.transpose(),
        centred_delta.as_mat(),
        1.0,
        Par::Seq,
    );
    let var_d: f64 = (0..n)
        .map(|i| p[i] * centred_delta[i] * centred_delta[i])
        .sum();

    let mut gradient = Vec::with_capacity(d + 1);
    // ∂_η g = ε + log mean exp(δ/η) − E_p[δ]/η, with the shift by max δ taken out.
    gradient.push(eps + lme - (mean_delta - max) / eta);
    gradient.extend_from_slice(&mean_f);
    let hessian = Mat::from_fn(d + 1, d + 1, |a, b| match (a, b) {
        (0, 0) => var_d / (eta * eta * eta),
        (0, k) | (k, 0) => -cov_fd[(k - 1, 0)] / (eta * eta),
        (j, k) => cov_ff[(j - 1, k - 1)] / eta,
    });
    (value, gradient, hessian, p)
}

/// Minimises the step-based REPS dual over `(η > 0, v)` by damped Newton (module docs).
/// `features` holds the feature differences `φ′_i − φ_i`, row-major `N × dim`.
///
/// Errors: no samples, misshapen or non-finite inputs, or no convergence within the limit.
pub fn step_reps(
    rewards: &[f64],
    features: &[f64],
    dim: usize,
    params: &ValidRepsParams,
) -> Result<StepReps, SearchError> {
    check_step_inputs(rewards, features, dim)?;
    let RepsParams {
        eps,
        tolerance,
        max_iterations,
    } = *params.get();
    let spread = {
        let mean = rewards.iter().sum::<f64>() / rewards.len() as f64;
        (rewards.iter().map(|r| (r - mean) * (r - mean)).sum::<f64>() / rewards.len() as f64).sqrt()
    };
    let mut eta = spread.max(1e-3);
    let mut v = vec![0.0; dim];
    let (mut value, mut gradient, mut hessian, mut p) = step_model(rewards, features, eps, eta, &v);
    for iteration in 1..=max_iterations {
        let g_norm = gradient.iter().fold(0.0f64, |m, g| m.max(g.abs()));
        if g_norm <= tolerance * value.abs().max(1.0) {
            return Ok(StepReps {
                eta,
                v,
                dual: value,
                weights: p,
                iterations: iteration - 1,
            });
        }
        let step = newton_direction(&hessian, &gradient)?;
        // Fraction to the boundary η > 0, then Armijo backtracking on g.
        let mut alpha: f64 = 1.0;
        if step[0] < 0.0 {
            alpha = alpha.min(-0.99 * eta / step[0]);
        }
        let slope: f64 = gradient.iter().zip(&step).map(|(g, s)| g * s).sum();
        let mut accepted = false;
        for _ in 0..60 {
            let trial_eta = eta + alpha * step[0];
            let trial_v: Vec<f64> = v
                .iter()
                .zip(&step[1..])
                .map(|(x, s)| x + alpha * s)
                .collect();
            let trial = step_model(rewards, features, eps, trial_eta, &trial_v);
            if trial.0 <= value + 1e-4 * alpha * slope
                || (trial.0 - value).abs() <= 1e-15 * value.abs()
            {
                eta = trial_eta;
                v = trial_v;
                (value, gradient, hessian, p) = trial;
                accepted = true;
                break;
            }
            alpha *= 0.5;
        }
        if !accepted {
            return Err(no_convergence("the step-based REPS line search"));
        }
    }
    Err(no_convergence("the step-based REPS dual"))
}

/// Solves `H s = −g` by Cholesky, shifting `H` by a growing multiple of its scale while it is
/// not numerically positive definite.
fn newton_direction(hessian: &Mat<f64>, gradient: &[f64]) -> Result<Vec<f64>, SearchError> {
    let m = gradient.len();
    let rhs = Col::from_fn(m, |i| -gradient[i]);
    let scale = (0..m)
        .fold(0.0f64, |s, i| s.max(hessian[(i, i)].abs()))
        .max(1e-300);
    let mut shift = 0.0;
    for _ in 0..40 {
        let mut h = hessian.clone();
        for i in 0..m {
            h[(i, i)] += shift;
        }
        if let Some(s) = crate::linalg::cholesky_solve(h, rhs.as_mat().to_owned()) {
            let s: Vec<f64> = (0..m).map(|i| s[(i, 0)]).collect();
            if s.iter().all(|x| x.is_finite()) {
                return Ok(s);
            }
        }
        shift = if shift == 0.0 {
            1e-12 * scale
        } else {
            shift * 10.0
        };
    }
    Err(no_convergence(
        "the Newton system of the step-based REPS dual",
    ))
}
