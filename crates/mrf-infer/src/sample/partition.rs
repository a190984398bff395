//! Exact partition functions and marginals of the Gibbs distribution at a temperature.
//!
//! `P(x) = exp(−E(x)/τ) / Z`, `Z = Σ_x exp(−E(x)/τ)`, for `τ > 0`. The model is split into
//! connected components (edges of weight 0 do not connect), which are independent under `P`:
//! `ln Z = Σ_c ln Z_c` and each site's marginal is that of its component. Each component is
//! solved by enumeration or by sum-product variable elimination, per
//! [`ExactParams::method`](crate::ExactParams) and within its limits.
//!
//! * Enumeration visits the labellings in Gray-code order (one site changes per step, the
//!   energy is updated incrementally) and accumulates `w(x) = exp(−(E(x) − E₀)/τ)` for a
//!   reference energy `E₀` that is lowered whenever a labelling would otherwise overflow.
//!   Marginals cost `O(1)` amortised per labelling: in Gray-code order the labellings with the
//!   sites `k, k+1, …` fixed form consecutive blocks, so each block's total is added to
//!   `P(x_k)` once, when the block ends, and passed up to the enclosing block.
//! * Variable elimination runs the same bucket elimination as the min-sum solver
//!   ([`crate::VariableElimination`]) in the soft-min semiring on `E/τ`, so the root message
//!   is `−ln Z_c`; a calibration pass from the root back down gives every site's marginal.

use crate::error::{InferError, Result};
use crate::minimize::{
    ComponentPlan, ExactComponents, GrayVisitor, Keep, SoftMin, ValidExactParams,
    calibrate_sum_product, eliminate, gray_coords, gray_enumerate, per_component, plan_component,
};
use crate::model::{Label, PairwiseMrf};

/// Checks a temperature: finite and `> 0` (`τ = 0` is minimisation; use the minimisers), and
/// not so small that `1/τ` overflows (every routine scales energies by `1/τ`).
pub(crate) fn check_temperature(tau: f64) -> Result<f64> {
    if tau.is_finite() && tau > 0.0 && (1.0 / tau).is_finite() {
        Ok(tau)
    } else {
        Err(InferError::InvalidParameter {
            name: "tau",
            reason: format!(
                "the temperature must be finite, > 0 and have a finite reciprocal (got {tau}); \
                 for τ = 0 use a minimiser"
            ),
        })
    }
}

/// Per-site label distributions: `site(p)[a]` is the (estimated or exact) probability that
/// site `p` takes label `a`.
#[derive(Debug, Clone, PartialEq)]
pub struct Marginals {
    offsets: Vec<usize>,
    probs: Vec<f64>,
}

impl Marginals {
    /// Marginals laid out like `mrf`'s unaries, all zero.
    pub(crate) fn zeros(mrf: &PairwiseMrf) -> Self {
        Self {
            offsets: mrf.unary_offsets().to_vec(),
            probs: vec![0.0; mrf.unary_all().len()],
        }
    }

    /// Marginals from site-after-site probabilities laid out by `offsets` (`N + 1` entries).
    ///
    /// Fails unless `offsets` starts at 0, is non-decreasing, ends at `probs.len()`, and every
    /// entry is finite and non-negative. Each site's entries should sum to one; that is not
    /// enforced, so estimates can be stored as they are.
    pub fn new(offsets: Vec<usize>, probs: Vec<f64>) -> Result<Self> {
        if offsets.first() != Some(&0) || offsets.windows(2).any(|w| w[0] > w[1]) {
            return Err(InferError::InvalidParameter {
                name: "offsets",
                reason: "must start at 0 and be non-decreasing".into(),
            });
        }
        if offsets.last() != Some(&probs.len()) {
            return Err(InferError::WrongLength {
                what: "marginal probabilities".into(),
                expected: *offsets.last().unwrap_or(&0),
                got: probs.len(),
            });
        }
        for (k, &p) in probs.iter().enumerate() {
            if !p.is_finite() {
                return Err(InferError::NonFinite {
                    what: format!("marginal probability {k}"),
                    value: p,
                });
            }
            if p < 0.0 {
                return Err(InferError::Negative {
                    what: format!("marginal probability {k}"),
                    value: p,
                });
            }
        }
        Ok(Self { offsets, probs })
    }

    /// Number of sites.
    pub fn num_sites(&self) -> usize {
        self.offsets.len() - 1
    }

    /// The distribution of site `p` over its labels.
    #[inline]
    pub fn site(&self, p: usize) -> &[f64] {
        &self.probs[self.offsets[p]..self.offsets[p + 1]]
    }

    #[inline]
    pub(crate) fn site_mut(&mut self, p: usize) -> &mut [f64] {
        &mut self.probs[self.offsets[p]..self.offsets[p + 1]]
    }

    /// All probabilities, site after site (offsets as in [`PairwiseMrf::unary_offsets`]).
    pub fn as_slice(&self) -> &[f64] {
        &self.probs
    }

    /// Start of each site's block in [`Self::as_slice`]; `N + 1` entries.
    pub fn offsets(&self) -> &[usize] {
        &self.offsets
    }

    /// The largest absolute difference between corresponding entries, or `None` if the two
    /// are laid out differently.
    pub fn max_abs_diff(&self, other: &Marginals) -> Option<f64> {
        (self.offsets == other.offsets).then(|| {
            self.probs
                .iter()
                .zip(&other.probs)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        })
    }
}

/// Once a labelling is this many units of `τ` below the reference energy, the accumulators
/// are rescaled (`e^300` is far from overflowing even after 2^64 additions).
const RESCALE_EXPONENT: f64 = 300.0;

/// Accumulates `Σ_x exp(−(E(x) − E₀)/τ)` and, optionally, the per-label block sums.
struct PartitionVisitor<'a> {
    inv_tau: f64,
    shift: f64,
    coords: &'a [usize],
    /// Local layout: the labels of local site `k` occupy `offsets[k]..offsets[k+1]`.
    offsets: Vec<usize>,
    marg: Option<Vec<f64>>,
    /// `acc[k]` (k ≥ 1): total of the current block with coordinates `≥ k` fixed;
    /// `acc[n]` is the grand total (`acc[0]` is used only when there are no coordinates).
    acc: Vec<f64>,
}

impl PartitionVisitor<'_> {
    fn rescale(&mut self, new_shift: f64) {
        let factor = (-(self.shift - new_shift) * self.inv_tau).exp();
        for a in &mut self.acc {
            *a *= factor;
        }
        if let Some(m) = &mut self.marg {
            for v in m {
                *v *= factor;
            }
        }
        self.shift = new_shift;
    }

    /// Closes the blocks of levels `1..=level`.
    fn flush(&mut self, level: usize, x: &[Label]) {
        for k in 1..=level {
            let block = self.acc[k];
            if let Some(m) = &mut self.marg {
                let site = self.coords[k];
                m[self.offsets[site] + x[site] as usize] += block;
            }
            self.acc[k + 1] += block;
            self.acc[k] = 0.0;
        }
    }
}

impl GrayVisitor for PartitionVisitor<'_> {
    #[inline]
    fn visit(&mut self, energy: f64, x: &[Label]) {
        if (self.shift - energy) * self.inv_tau > RESCALE_EXPONENT {
            self.rescale(energy);
        }
        let w = (-(energy - self.shift) * self.inv_tau).exp();
        if self.coords.is_empty() {
            self.acc[0] += w;
            return;
        }
        if let Some(m) = &mut self.marg {
            let site = self.coords[0];
            m[self.offsets[site] + x[site] as usize] += w;
        }
        self.acc[1] += w;
    }

    #[inline]
    fn before_change(&mut self, coord: usize, x: &[Label]) {
        self.flush(coord, x);
    }
}

/// `ln Z_c` and, if asked, the local marginals of component `c` by enumeration.
fn enumerate_component(
    mrf: &PairwiseMrf,
    comps: &ExactComponents,
    c: usize,
    tau: f64,
    want_marginals: bool,
) -> (f64, Option<Vec<f64>>) {
    let sites = comps.sites(c);
    let coords = gray_coords(mrf, comps, c);
    let n = coords.len();
    let mut offsets = Vec::with_capacity(sites.len() + 1);
    offsets.push(0);
    for &p in sites {
        offsets.push(offsets.last().copied().unwrap_or(0) + mrf.num_labels(p as usize));
    }
    let zero = vec![0 as Label; sites.len()];
    let mut v = PartitionVisitor {
        inv_tau: 1.0 / tau,
        shift: comps.energy(mrf, c, &zero),
        coords: &coords,
        marg: want_marginals.then(|| vec![0.0; offsets[sites.len()]]),
        offsets,
        acc: vec![0.0; n + 1],
    };
    let last = gray_enumerate(mrf, comps, c, &coords, &mut v);
    let total = if n == 0 {
        v.acc[0]
    } else {
        // The blocks still open when the walk ends close with the final labelling.
        v.flush(n - 1, &last);
        v.acc[n]
    };
    let log_z = total.ln() - v.shift * v.inv_tau;
    let marg = v.marg.map(|mut m| {
        for (k, &p) in sites.iter().enumerate() {
            if mrf.num_labels(p as usize) == 1 {
                m[v.offsets[k]] = total;
            }
        }
        for x in &mut m {
            *x /= total;
        }
        m
    });
    (log_z, marg)
}

/// `ln Z_c` and, if asked, the local marginals of component `c` by sum-product elimination.
fn eliminate_component(
    mrf: &PairwiseMrf,
    comps: &ExactComponents,
    c: usize,
    order: &[u32],
    tau: f64,
    want_marginals: bool,
) -> (f64, Option<Vec<f64>>) {
    let keep = if want_marginals {
        Keep::Tables
    } else {
        Keep::Nothing
    };
    let (mut buckets, total) = eliminate::<SoftMin>(mrf, comps, c, order, 1.0 / tau, keep);
    let log_z = -total;
    if !want_marginals {
        return (log_z, None);
    }
    let sites = comps.sites(c);
    let mut offsets = Vec::with_capacity(sites.len() + 1);
    offsets.push(0);
    for &p in sites {
        offsets.push(offsets.last().copied().unwrap_or(0) + mrf.num_labels(p as usize));
    }
    let per_bucket = calibrate_sum_product(&mut buckets);
    let mut m = vec![0.0; offsets[sites.len()]];
    for (b, probs) in buckets.iter().zip(&per_bucket) {
        let k = b.var as usize;
        m[offsets[k]..offsets[k + 1]].copy_from_slice(probs);
    }
    (log_z, Some(m))
}

/// `out[a] = exp(−g[a]) / Σ_b exp(−g[b])`, shifted by `min g` so nothing overflows.
pub(crate) fn softmax_neg(g: &[f64], out: &mut [f64]) {
    let m = g.iter().copied().fold(f64::INFINITY, f64::min);
    let mut s = 0.0;
    for (o, &v) in out.iter_mut().zip(g) {
        *o = (-(v - m)).exp();
        s += *o;
    }
    for o in out.iter_mut() {
        *o /= s;
    }
}

/// `ln Σ_a exp(−g[a])`, stable.
pub(crate) fn log_sum_exp_neg(g: &[f64]) -> f64 {
    let m = g.iter().copied().fold(f64::INFINITY, f64::min);
    let s: f64 = g.iter().map(|&v| (-(v - m)).exp()).sum();
    s.ln() - m
}

fn exact_partition(
    mrf: &PairwiseMrf,
    tau: f64,
    params: &ValidExactParams,
    want_marginals: bool,
) -> Result<(f64, Option<Marginals>)> {
    let tau = check_temperature(tau)?;
    let params = params.get();
    let comps = ExactComponents::new(mrf);
    let parts = per_component(&comps, |c| {
        let sites = comps.sites(c);
        if sites.len() == 1 {
            let g: Vec<f64> = mrf
                .unary(sites[0] as usize)
                .iter()
                .map(|u| u / tau)
                .collect();
            let marg = want_marginals.then(|| {
                let mut m = vec![0.0; g.len()];
                softmax_neg(&g, &mut m);
                m
            });
            return Ok((log_sum_exp_neg(&g), marg));
        }
        Ok(
            match plan_component(mrf, &comps, c, params, params.method)? {
                ComponentPlan::Enumerate => {
                    enumerate_component(mrf, &comps, c, tau, want_marginals)
                }
                ComponentPlan::Eliminate(plan) => {
                    eliminate_component(mrf, &comps, c, &plan.order, tau, want_marginals)
                }
            },
        )
    })?;
    // Summed in component order, so the result does not depend on the thread count.
    let log_z = parts.iter().map(|(l, _)| l).sum();
    let marginals = want_marginals.then(|| {
        let mut out = Marginals::zeros(mrf);
        for (c, (_, m)) in parts.iter().enumerate() {
            let m = m.as_deref().unwrap_or(&[]);
            let mut at = 0;
            for &p in comps.sites(c) {
                let dst = out.site_mut(p as usize);
                dst.copy_from_slice(&m[at..at + dst.len()]);
                at += dst.len();
            }
        }
        out
    });
    Ok((log_z, marginals))
}

/// `ln Z` at temperature `tau`, `Z = Σ_x exp(−E(x)/τ)`, exactly.
///
/// Errors: an invalid temperature ([`InferError::InvalidParameter`]), or a component beyond
/// the limits of `params` ([`InferError::TooLarge`]).
pub fn log_partition(mrf: &PairwiseMrf, tau: f64, params: &ValidExactParams) -> Result<f64> {
    Ok(exact_partition(mrf, tau, params, false)?.0)
}

/// The exact marginals `P(x_p = a)` at temperature `tau`. Errors as for [`log_partition`];
/// memory as for [`log_partition_and_marginals`].
pub fn marginals(mrf: &PairwiseMrf, tau: f64, params: &ValidExactParams) -> Result<Marginals> {
    log_partition_and_marginals(mrf, tau, params).map(|(_, m)| m)
}

/// [`log_partition`] and [`marginals`] from one pass.
///
/// Marginals by variable elimination keep every bucket table of a component for the
/// calibration pass: `Σ_v |C_v|` entries of 8 bytes (each at most
/// [`ExactParams::max_table`](crate::ExactParams)), where `ln Z` alone keeps one at a time.
pub fn log_partition_and_marginals(
    mrf: &PairwiseMrf,
    tau: f64,
    params: &ValidExactParams,
) -> Result<(f64, Marginals)> {
    let (log_z, m) = exact_partition(mrf, tau, params, true)?;
    let m = m.ok_or_else(|| InferError::InvalidParameter {
        name: "marginals",
        reason: "internal: marginals were not computed".into(),
    })?;
    Ok((log_z, m))
}

const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<Marginals>();
};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Edge, PairwiseCost};
    use crate::{ExactMethod, ExactParams};

    #[test]
    fn temperature_is_checked() {
        let mrf = PairwiseMrf::uniform(
            1,
            2,
            vec![0.0, 1.0],
            vec![],
            PairwiseCost::Potts { lambda: 1.0 },
        )
        .unwrap();
        let p = ExactParams::default().check().unwrap();
        for tau in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e-310] {
            assert!(matches!(
                log_partition(&mrf, tau, &p),
                Err(InferError::InvalidParameter { name: "tau", .. })
            ));
        }
    }

    #[test]
    fn huge_energies_do_not_overflow() {
        // Energies around −1e6 at τ = 1: exp would overflow without the shifts.
        let mrf = PairwiseMrf::uniform(
            3,
            2,
            vec![-1e6, -1e6 + 1.0, 0.0, 1.0, -5e5, -5e5],
            vec![Edge::new(0, 1, 1.0), Edge::new(1, 2, 1.0)],
            PairwiseCost::Potts { lambda: 2.0 },
        )
        .unwrap();
        for method in [ExactMethod::Enumerate, ExactMethod::VariableElimination] {
            let p = ExactParams::default().method(method).check().unwrap();
            let (lz, m) = log_partition_and_marginals(&mrf, 1.0, &p).unwrap();
            assert!(lz.is_finite() && lz > 1.4e6);
            for s in 0..3 {
                assert!((m.site(s).iter().sum::<f64>() - 1.0).abs() < 1e-12);
            }
        }
    }
}
