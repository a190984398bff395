//! Naive mean field: a fully factorised approximation of the Gibbs distribution and the
//! lower bound on `ln Z` it certifies.
//!
//! For `Q(x) = Π_p q_p(x_p)`, Gibbs' inequality gives, for *every* such `Q`,
//!
//! ```text
//! ln Z ≥ H(Q) − E_Q[E]/τ,
//! H(Q)   = −Σ_p Σ_a q_p(a) ln q_p(a),
//! E_Q[E] = Σ_p Σ_a q_p(a) U_p(a) + Σ_{e=(i,j)} Σ_{a,b} q_i(a) q_j(b) V_e(a, b),
//! ```
//!
//! with equality iff `Q = P` (the right-hand side is minus the variational Gibbs free energy
//! over τ). Coordinate ascent on it in one `q_p` at a time gives the fixed-point update
//! `q_p(a) ∝ exp(−(U_p(a) + Σ_{q∈N(p)} Σ_b q_q(b) V_pq(a, b))/τ)`, applied here sequentially in
//! site order. Undamped, each update cannot lower the bound; damping
//! `q_p ← (1 − δ)·q_p^new + δ·q_p^old` trades that guarantee for stability on strongly coupled
//! models. On a model without edges one sweep is exact.

use crate::error::{InferError, Result};
use crate::minimize::{EdgeView, Termination};
use crate::model::{Label, PairwiseMrf};
use crate::sample::partition::{Marginals, check_temperature, softmax_neg};

/// Mean-field parameters, unchecked; [`MeanFieldParams::check`] validates them.
#[derive(Debug, Clone, PartialEq)]
pub struct MeanFieldParams {
    /// Temperature τ (finite, > 0).
    pub tau: f64,
    /// Damping δ ∈ [0, 1): the weight of the old `q_p` in each update (0 = none).
    pub damping: f64,
    /// Stop once a sweep changes no probability by more than this (finite, ≥ 0).
    pub tolerance: f64,
    /// Upper bound on the number of sweeps (≥ 1).
    pub max_iterations: usize,
}

impl Default for MeanFieldParams {
    fn default() -> Self {
        Self {
            tau: 1.0,
            damping: 0.0,
            tolerance: 1e-10,
            max_iterations: 1000,
        }
    }
}

impl MeanFieldParams {
    /// Sets the temperature.
    pub fn tau(mut self, tau: f64) -> Self {
        self.tau = tau;
        self
    }

    /// Sets the damping.
    pub fn damping(mut self, damping: f64) -> Self {
        self.damping = damping;
        self
    }

    /// Sets the convergence tolerance.
    pub fn tolerance(mut self, tolerance: f64) -> Self {
        self.tolerance = tolerance;
        self
    }

    /// Sets the sweep limit.
    pub fn max_iterations(mut self, n: usize) -> Self {
        self.max_iterations = n;
        self
    }

    /// Validates the parameters.
    pub fn check(self) -> Result<ValidMeanFieldParams> {
        check_temperature(self.tau)?;
        if !(0.0..1.0).contains(&self.damping) {
            return Err(InferError::InvalidParameter {
                name: "damping",
                reason: format!("must lie in [0, 1), got {}", self.damping),
            });
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return Err(InferError::InvalidParameter {
                name: "tolerance",
                reason: format!("must be finite and ≥ 0, got {}", self.tolerance),
            });
        }
        if self.max_iterations == 0 {
            return Err(InferError::InvalidParameter {
                name: "max_iterations",
                reason: "must be at least 1".into(),
            });
        }
        Ok(ValidMeanFieldParams(self))
    }
}

/// Checked [`MeanFieldParams`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidMeanFieldParams(MeanFieldParams);

impl ValidMeanFieldParams {
    /// The checked parameters.
    pub fn get(&self) -> &MeanFieldParams {
        &self.0
    }
}

/// The result of [`mean_field`].
#[derive(Debug, Clone, PartialEq)]
pub struct MeanField {
    /// The approximate marginals `q_p`.
    pub marginals: Marginals,
    /// `H(Q) − E_Q[E]/τ ≤ ln Z` for the returned `q` (a valid bound whether or not the
    /// iteration converged).
    pub log_z_lower_bound: f64,
    /// Sweeps performed.
    pub iterations: usize,
    /// Converged (the last sweep moved no probability by more than the tolerance) or ran out
    /// of sweeps.
    pub termination: Termination,
    /// The largest change of a probability in the last sweep.
    pub max_change: f64,
}

/// Adds `Σ_b q(b)·V(a, b)` to `field[a]` for every label `a` of the site whose neighbour list
/// holds `nb` (`q_other` = the neighbour's distribution); Potts in `O(L)` instead of `O(L²)`.
#[inline]
fn add_expected_pairwise(
    mrf: &PairwiseMrf,
    nb: &crate::model::Neighbor,
    q_other: &[f64],
    field: &mut [f64],
) {
    let view = EdgeView::new(mrf, nb);
    if let EdgeView::Potts { w, lambda } = view {
        // Σ_b q(b) λ [a ≠ b] = λ (1 − q(a)).
        for (a, f) in field.iter_mut().enumerate() {
            let same = q_other.get(a).copied().unwrap_or(0.0);
            *f += w * lambda * (1.0 - same);
        }
        return;
    }
    for (a, f) in field.iter_mut().enumerate() {
        let mut s = 0.0;
        for (b, &qb) in q_other.iter().enumerate() {
            s += qb * view.cost(a as Label, b as Label);
        }
        *f += s;
    }
}

/// The mean-field lower bound `H(Q) − E_Q[E]/τ` on `ln Z` for the factorised `q`.
pub fn mean_field_bound(mrf: &PairwiseMrf, q: &Marginals, tau: f64) -> Result<f64> {
    let tau = check_temperature(tau)?;
    check_layout(mrf, q)?;
    Ok(bound_unchecked(mrf, q, tau))
}

fn bound_unchecked(mrf: &PairwiseMrf, q: &Marginals, tau: f64) -> f64 {
    let mut entropy = 0.0;
    let mut expected = 0.0;
    for p in 0..mrf.num_sites() {
        for (&qa, &u) in q.site(p).iter().zip(mrf.unary(p)) {
            if qa > 0.0 {
                entropy -= qa * qa.ln();
                expected += qa * u;
            }
        }
    }
    for (e, edge) in mrf.edges().iter().enumerate() {
        let (qi, qj) = (q.site(edge.i as usize), q.site(edge.j as usize));
        for (a, &qa) in qi.iter().enumerate() {
            if qa == 0.0 {
                continue;
            }
            let mut row = 0.0;
            for (b, &qb) in qj.iter().enumerate() {
                row += qb * mrf.pairwise(e, a as Label, b as Label);
            }
            expected += qa * row;
        }
    }
    entropy - expected / tau
}

fn check_layout(mrf: &PairwiseMrf, q: &Marginals) -> Result<()> {
    if q.offsets() != mrf.unary_offsets() {
        return Err(InferError::WrongLength {
            what: "marginals laid out like the model's unaries".into(),
            expected: mrf.unary_all().len(),
            got: q.as_slice().len(),
        });
    }
    Ok(())
}

/// Runs damped sequential mean-field updates from `init` (normalised per site; by default
/// `q_p ∝ exp(−U_p/τ)`, the exact answer without edges) until a sweep changes no probability
/// by more than the tolerance.
///
/// Errors: `init` laid out unlike the model or with a site whose probabilities sum to zero.
pub fn mean_field(
    mrf: &PairwiseMrf,
    params: &ValidMeanFieldParams,
    init: Option<&Marginals>,
) -> Result<MeanField> {
    let params = params.get();
    let tau = params.tau;
    let mut q = match init {
        Some(m) => {
            check_layout(mrf, m)?;
            let mut q = m.clone();
            for p in 0..mrf.num_sites() {
                let site = q.site_mut(p);
                let s: f64 = site.iter().sum();
                if s <= 0.0 {
                    return Err(InferError::InvalidParameter {
                        name: "init",
                        reason: format!("the probabilities of site {p} sum to {s}, not > 0"),
                    });
                }
                for v in site {
                    *v /= s;
                }
            }
            q
        }
        None => {
            let mut q = Marginals::zeros(mrf);
            let mut g = vec![0.0; mrf.max_labels()];
            for p in 0..mrf.num_sites() {
                let g = &mut g[..mrf.num_labels(p)];
                for (gv, &u) in g.iter_mut().zip(mrf.unary(p)) {
                    *gv = u / tau;
                }
                softmax_neg(g, q.site_mut(p));
            }
            q
        }
    };

    let mut field = vec![0.0; mrf.max_labels()];
    let mut fresh = vec![0.0; mrf.max_labels()];
    let mut iterations = 0;
    let mut max_change = f64::INFINITY;
    let mut termination = Termination::MaxSweeps;
    while iterations < params.max_iterations {
        max_change = 0.0f64;
        for p in 0..mrf.num_sites() {
            let lp = mrf.num_labels(p);
            let field = &mut field[..lp];
            // h_p(a)/τ = (U_p(a) + Σ_{q∈N(p)} Σ_b q_q(b) V_pq(a, b)) / τ
            field.copy_from_slice(mrf.unary(p));
            for nb in mrf.neighbors(p) {
                add_expected_pairwise(mrf, nb, q.site(nb.site as usize), field);
            }
            for h in field.iter_mut() {
                *h /= tau;
            }
            let fresh = &mut fresh[..lp];
            softmax_neg(field, fresh);
            for (old, &new) in q.site_mut(p).iter_mut().zip(fresh.iter()) {
                let updated = (1.0 - params.damping) * new + params.damping * *old;
                max_change = max_change.max((updated - *old).abs());
                *old = updated;
            }
        }
        iterations += 1;
        if max_change <= params.tolerance {
            termination = Termination::Converged;
            break;
        }
    }
    let log_z_lower_bound = bound_unchecked(mrf, &q, tau);
    Ok(MeanField {
        marginals: q,
        log_z_lower_bound,
        iterations,
        termination,
        max_change,
    })
}

const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<MeanFieldParams>();
    send_sync::<ValidMeanFieldParams>();
    send_sync::<MeanField>();
};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Edge, PairwiseCost};

    #[test]
    fn params_are_checked() {
        let ok = MeanFieldParams::default();
        assert!(ok.clone().check().is_ok());
        assert!(ok.clone().tau(0.0).check().is_err());
        assert!(ok.clone().tau(f64::INFINITY).check().is_err());
        assert!(ok.clone().damping(1.0).check().is_err());
        assert!(ok.clone().damping(-0.1).check().is_err());
        assert!(ok.clone().tolerance(f64::NAN).check().is_err());
        assert!(ok.max_iterations(0).check().is_err());
    }

    #[test]
    fn undamped_sweeps_never_lower_the_bound() {
        // A frustrated triangle, where mean field is far from exact.
        let mrf = PairwiseMrf::uniform(
            3,
            3,
            vec![0.1, 0.0, 0.3, 0.2, 0.0, 0.1, 0.0, 0.4, 0.2],
            vec![
                Edge::new(0, 1, 1.0),
                Edge::new(1, 2, 1.0),
                Edge::new(0, 2, -1.5),
            ],
            PairwiseCost::Potts { lambda: 1.0 },
        )
        .unwrap();
        let mut last = f64::NEG_INFINITY;
        for iters in 1..10 {
            let p = MeanFieldParams::default()
                .tau(0.7)
                .max_iterations(iters)
                .check()
                .unwrap();
            let r = mean_field(&mrf, &p, None).unwrap();
            assert!(r.log_z_lower_bound >= last - 1e-12);
            last = r.log_z_lower_bound;
        }
    }

    #[test]
    fn potts_shortcut_matches_the_general_sum() {
        let cost = PairwiseCost::Potts { lambda: 1.3 };
        let table = PairwiseCost::Table {
            labels: 3,
            values: (0..9).map(|k| if k % 4 == 0 { 0.0 } else { 1.3 }).collect(),
        };
        let unary = vec![0.2, 0.1, 0.0, 0.5, 0.0, 0.3];
        let edges = vec![Edge::new(0, 1, 0.8)];
        let a = PairwiseMrf::new(vec![3, 3], unary.clone(), edges.clone(), cost).unwrap();
        let b = PairwiseMrf::new(vec![3, 3], unary, edges, table).unwrap();
        let p = MeanFieldParams::default().check().unwrap();
        let (ra, rb) = (
            mean_field(&a, &p, None).unwrap(),
            mean_field(&b, &p, None).unwrap(),
        );
        assert!(ra.marginals.max_abs_diff(&rb.marginals).unwrap() < 1e-12);
        assert!((ra.log_z_lower_bound - rb.log_z_lower_bound).abs() < 1e-12);
    }
}
