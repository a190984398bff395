//! Algorithm 2 of the paper (§4.3): backward planning in a Markov field policy, one MRF
//! problem per step.
//!
//! ```text
//! for t = H−1, …, 0:
//!     π_t = argmax_π  Σ_i u_i(π(s_i)) + Σ_{(i,j)} p_ij(π(s_i), π(s_j))     (π′ = π_{t+1} fixed)
//! ```
//!
//! with the step's unary and pairwise scores (for AL-MRF those of Eq. 3, built by
//! [`crate::AlMrf`]). Each step is a [`StepMrf`] converted to energy form
//! ([`StepMrf::to_pairwise_mrf`], `E = −score`) and minimised with mrf-infer's α-expansion
//! ([`Expansion`] with [`NonSubmodular::Truncate`]: the μ tables of Eq. 3 need not be metric,
//! and a truncated move is accepted only if the true energy does not rise), started from the
//! unary argmax, so the returned labelling is never worse than the per-state greedy one. A step
//! without edges (a singleton layer, or λ = 0) is solved exactly by the argmax and needs no
//! graph cut. The sampling variant draws each step from its distribution `∝ exp(score)` with
//! mrf-infer's [`GibbsSampler`] instead (a stochastic Markov field policy).
//!
//! The pieces are generic: [`plan_layers`] runs the backward loop over any step builder and any
//! per-step solver; [`map_labelling`] (optionally with clamped sites: the conditional MAP given
//! the clamped labels) and [`sample_labelling`] are the two solvers.

use mrf_infer::{
    Edge, Expansion, GibbsParams, GibbsSampler, Label, MinimizeParams, NonSubmodular, PairwiseCost,
    PairwiseMrf, minimize,
};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use crate::error::{ApprenticeError, Result};
use crate::step::StepMrf;

/// A planned non-stationary deterministic policy (Algorithm 2's output).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// `policy[t][s]`: the action at state `s` of layer `t`.
    pub policy: Vec<Vec<u32>>,
    /// `q[t]`: the unary Q-rows of step `t` (one per state–action row of the layer, in the
    /// layer's row order) under the planned `π_{t+1}`; for AL-MRF the hard `Q_θᵗ(s, a)` that
    /// Table 2 of the paper draws at `t = 0`.
    pub q: Vec<Vec<f64>>,
    /// `energy[t]`: the energy `−score` of the chosen labelling of step `t`.
    pub energy: Vec<f64>,
}

/// One step as [`plan_layers`] needs it: the model, its parameters, and the Q-rows to record.
#[derive(Debug, Clone)]
pub struct PlannedStep {
    /// The step's distribution, over every state of the layer (node `i` = state `i`).
    pub mrf: StepMrf,
    /// The parameter vector `mrf` is read against.
    pub w: Vec<f64>,
    /// The rows recorded in [`Plan::q`].
    pub q: Vec<f64>,
}

/// The backward loop of Algorithm 2: for `t = H−1, …, 0`, `build(t, planned)` returns the step
/// given the policy already planned for layers `t+1..H` (`planned[0]` is `π_{t+1}`; empty at
/// `t = H−1`), and `solve(t, mrf, w)` labels it (a MAP or a draw) and returns the labelling
/// with its energy. Errors: a builder or solver error, a labelling of the wrong length.
pub fn plan_layers<B, S>(horizon: usize, mut build: B, mut solve: S) -> Result<Plan>
where
    B: FnMut(usize, &[Vec<u32>]) -> Result<PlannedStep>,
    S: FnMut(usize, &StepMrf, &[f64]) -> Result<(Vec<u32>, f64)>,
{
    let mut policy: Vec<Vec<u32>> = vec![Vec::new(); horizon];
    let mut q: Vec<Vec<f64>> = vec![Vec::new(); horizon];
    let mut energy = vec![0.0; horizon];
    for t in (0..horizon).rev() {
        let step = build(t, &policy[t + 1..])?;
        let (labels, e) = solve(t, &step.mrf, &step.w)?;
        if labels.len() != step.mrf.num_nodes() {
            return Err(ApprenticeError::len(
                format!("planned labels of layer {t}"),
                step.mrf.num_nodes(),
                labels.len(),
            ));
        }
        policy[t] = labels;
        q[t] = step.q;
        energy[t] = e;
    }
    Ok(Plan { policy, q, energy })
}

/// The labelling maximising every site's unary score alone (lowest label among ties): the
/// exact MAP of a model without edges, and α-expansion's start.
pub fn unary_argmin(mrf: &PairwiseMrf) -> Vec<Label> {
    (0..mrf.num_sites())
        .map(|p| {
            let u = mrf.unary(p);
            let mut best = 0;
            for (a, &e) in u.iter().enumerate().skip(1) {
                if e < u[best] {
                    best = a;
                }
            }
            best as Label
        })
        .collect()
}

/// The MAP labelling of `mrf` (minimum energy) by α-expansion from the unary argmin (module
/// docs), with its energy. Sites with `fixed[p] = Some(a)` keep label `a`: the others get the
/// MAP of the conditional model (their unaries absorb the edges to clamped sites). A model
/// without edges (after clamping) is solved exactly by the argmin. Errors: `fixed` of the wrong
/// length or with a label out of range.
pub fn map_labelling(mrf: &PairwiseMrf, fixed: Option<&[Option<u32>]>) -> Result<(Vec<u32>, f64)> {
    let Some(fixed) = fixed.filter(|f| f.iter().any(Option::is_some)) else {
        let labels = minimize_from_argmin(mrf)?;
        let e = mrf.energy(&labels)?;
        return Ok((labels, e));
    };
    let n = mrf.num_sites();
    if fixed.len() != n {
        return Err(ApprenticeError::len("clamped labels", n, fixed.len()));
    }
    for (p, f) in fixed.iter().enumerate() {
        if let Some(a) = f
            && *a as usize >= mrf.num_labels(p)
        {
            return Err(ApprenticeError::range(
                "clamped label",
                *a as usize,
                mrf.num_labels(p),
                format!("site {p}"),
            ));
        }
    }
    let mut local = vec![u32::MAX; n];
    let mut free = Vec::new();
    for p in 0..n {
        if fixed[p].is_none() {
            local[p] = free.len() as u32;
            free.push(p);
        }
    }
    let mut labels: Vec<u32> = fixed.iter().map(|f| f.unwrap_or(0)).collect();
    if !free.is_empty() {
        // Conditional model: unary of a free site plus its edges to clamped sites at their
        // labels; edges among free sites unchanged.
        let mut counts = Vec::with_capacity(free.len());
        let mut unary = Vec::new();
        for &p in &free {
            let l = mrf.num_labels(p);
            counts.push(l as u32);
            let start = unary.len();
            unary.extend_from_slice(mrf.unary(p));
            for nb in mrf.neighbors(p) {
                if let Some(b) = fixed[nb.site as usize] {
                    for a in 0..l {
                        unary[start + a] += mrf.pairwise_from(nb, a as Label, b);
                    }
                }
            }
        }
        let mut edges = Vec::new();
        let mut offsets = vec![0usize];
        let mut values = Vec::new();
        for (e, edge) in mrf.edges().iter().enumerate() {
            let (i, j) = (edge.i as usize, edge.j as usize);
            if fixed[i].is_none() && fixed[j].is_none() {
                let (li, lj) = (mrf.num_labels(i), mrf.num_labels(j));
                for a in 0..li {
                    for b in 0..lj {
                        values.push(mrf.pairwise(e, a as Label, b as Label));
                    }
                }
                offsets.push(values.len());
                edges.push(Edge::new(local[i], local[j], 1.0));
            }
        }
        let cond = PairwiseMrf::new(
            counts,
            unary,
            edges,
            PairwiseCost::PerEdge { offsets, values },
        )?;
        let x = minimize_from_argmin(&cond)?;
        for (k, &p) in free.iter().enumerate() {
            labels[p] = x[k];
        }
    }
    let e = mrf.energy(&labels)?;
    Ok((labels, e))
}

fn minimize_from_argmin(mrf: &PairwiseMrf) -> Result<Vec<u32>> {
    let start = unary_argmin(mrf);
    if mrf.edges().is_empty() {
        return Ok(start);
    }
    let params = MinimizeParams::default().check()?;
    let mut step = Expansion::new(NonSubmodular::Truncate);
    Ok(minimize(mrf, &mut step, Some(&start), &params, &mut ())?.labels)
}

/// A draw from `P ∝ exp(−E)`: every site drawn independently from its unary conditional, then
/// `sweeps` sequential Gibbs sweeps (mrf-infer's [`GibbsSampler`]), the chain's last state,
/// with its energy. Without edges the first draw is exact and no sweep runs.
pub fn sample_labelling<R: Rng + ?Sized>(
    mrf: &PairwiseMrf,
    sweeps: usize,
    rng: &mut R,
) -> Result<(Vec<u32>, f64)> {
    let mut weights = Vec::with_capacity(mrf.max_labels());
    let start: Vec<Label> = (0..mrf.num_sites())
        .map(|p| {
            let u = mrf.unary(p);
            let min = u.iter().copied().fold(f64::INFINITY, f64::min);
            weights.clear();
            weights.extend(u.iter().map(|&e| (-(e - min)).exp()));
            let target = rng.random::<f64>() * weights.iter().sum::<f64>();
            let mut cum = 0.0;
            for (a, &wa) in weights.iter().enumerate() {
                cum += wa;
                if target < cum {
                    return a as Label;
                }
            }
            weights.iter().rposition(|&wa| wa > 0.0).unwrap_or(0) as Label
        })
        .collect();
    if sweeps == 0 || mrf.edges().is_empty() {
        let e = mrf.energy(&start)?;
        return Ok((start, e));
    }
    let params = GibbsParams::default()
        .tau(1.0)
        .burn_in(0)
        .sweeps(sweeps)
        .thinning(sweeps)
        .store_samples(false)
        .check()?;
    let samples = GibbsSampler::new(mrf, params).sample(Some(&start), rng)?;
    let e = mrf.energy(&samples.last)?;
    Ok((samples.last, e))
}
