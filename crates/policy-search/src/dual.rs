//! The dual of the Bellman-error constraint (paper §3.3) and its stochastic proximal update
//! (Algorithm 1, step 5).
//!
//! The primal problem of §3.3 is a maximum-entropy problem over policies,
//!
//! ```text
//! max_P  E_P[Q̂(π)] + τ H(P)   subject to   |E_P[f_s(π)] − R_s| ≤ ε  for every state s,
//! f(π) = K_π w − γ T̂_π K_{π′} w′,
//! ```
//!
//! with per-state box constraints: their dual carries the paper's `ε‖λ‖₁` (Dudík, Phillips &
//! Schapire 2004), whereas the single constraint `‖E_P f − R‖₁ ≤ ε` as the paper writes it
//! would carry `ε‖λ‖_∞` (docs/design.md §3). We take the box reading, the one whose dual the paper
//! states. With multipliers `α⁺, α⁻ ≥ 0` for the two sides and `λ = α⁻ − α⁺`, maximising the
//! Lagrangian over `P` gives the Gibbs distribution of Eq. 2,
//!
//! ```text
//! P_λ(π) ∝ exp( (Q̂(π) + λᵀ f(π)) / τ ),
//! ```
//!
//! and the dual function (convex in λ)
//!
//! ```text
//! g(λ) = τ log Σ_π exp((Q̂(π) + λᵀ f(π)) / τ) − λᵀ R + ε ‖λ‖₁,
//! ∇ (smooth part) = E_{P_λ}[f(π)] − R.
//! ```
//!
//! Algorithm 1 estimates the expectation with the policies it sampled and executed, so step 5
//! is one stochastic proximal-gradient step (the proximal map of `ηε‖·‖₁` is soft
//! thresholding):
//!
//! ```text
//! λ ← S_{ηε}( λ − η (f̂ − R̂) ),      S_c(x) = sign(x) max(|x| − c, 0).
//! ```
//!
//! A state whose constraint is satisfied with slack keeps `λ_s = 0`: only states whose
//! Bellman residual exceeds `ε` on average pull the policy distribution towards smoother
//! policies, which is the paper's intent.

use crate::error::SearchError;

/// Soft thresholding `S_c(x) = sign(x) max(|x| − c, 0)`, the proximal map of `c |x|`.
pub fn soft_threshold(x: f64, c: f64) -> f64 {
    if x > c {
        x - c
    } else if x < -c {
        x + c
    } else {
        0.0
    }
}

/// One stochastic proximal-gradient step on the dual of §3.3:
/// `λ ← S_{ηε}(λ − η ĝ)` with `ĝ = f̂ − R̂` the estimated constraint gradient (module docs).
///
/// Errors: `gradient` of another length than `lambda`, a non-finite gradient entry, or
/// `eps < 0`, `step ≤ 0` (or non-finite).
pub fn dual_step(
    lambda: &mut [f64],
    gradient: &[f64],
    eps: f64,
    step: f64,
) -> Result<(), SearchError> {
    if gradient.len() != lambda.len() {
        return Err(SearchError::len(
            "dual gradient entries (one per constrained state)",
            lambda.len(),
            gradient.len(),
        ));
    }
    if !(eps >= 0.0 && eps.is_finite()) {
        return Err(SearchError::param("eps", eps, "must be finite and ≥ 0"));
    }
    if !(step > 0.0 && step.is_finite()) {
        return Err(SearchError::param("step", step, "must be finite and > 0"));
    }
    if let Some(i) = gradient.iter().position(|g| !g.is_finite()) {
        return Err(SearchError::NonFinite {
            what: "dual gradient",
            at: format!("state {i}"),
            value: gradient[i],
        });
    }
    for (l, g) in lambda.iter_mut().zip(gradient) {
        *l = soft_threshold(*l - step * g, step * eps);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The proximal step is the exact minimiser of `½‖λ − v‖² + ηε‖λ‖₁`, checked against a
    /// fine grid search coordinate by coordinate.
    #[test]
    fn prox_step_minimises_the_proximal_objective() {
        let (eps, step) = (0.3, 0.5);
        let start = [0.4, -1.0, 0.05, 2.0];
        let grad = [1.0, -0.5, 0.0, 0.2];
        let mut lambda = start;
        dual_step(&mut lambda, &grad, eps, step).unwrap();
        for i in 0..4 {
            let v = start[i] - step * grad[i];
            let objective = |x: f64| 0.5 * (x - v) * (x - v) + step * eps * x.abs();
            let best = (-40_000..=40_000)
                .map(|k| k as f64 * 1e-4)
                .min_by(|a, b| objective(*a).total_cmp(&objective(*b)))
                .unwrap();
            assert!(
                (lambda[i] - best).abs() <= 1e-4,
                "{i}: {} vs {best}",
                lambda[i]
            );
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let mut l = [0.0; 2];
        assert!(dual_step(&mut l, &[1.0], 0.1, 0.1).is_err());
        assert!(dual_step(&mut l, &[1.0, f64::NAN], 0.1, 0.1).is_err());
        assert!(dual_step(&mut l, &[1.0, 1.0], -0.1, 0.1).is_err());
        assert!(dual_step(&mut l, &[1.0, 1.0], 0.1, 0.0).is_err());
    }
}
