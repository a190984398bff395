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
//! graph cut; a connected component with at most [`EXACT_MAP_LABELLINGS`] joint labellings is
//! minimised exactly by enumeration (α-expansion is exact only for submodular binary moves,
//! which the μ tables need not give), the large components (the grasp's point and pair
//! layers, a gridworld) by α-expansion. The sampling variant draws each step from its distribution `∝ exp(score)` with
//! mrf-infer's [`GibbsSampler`] instead (a stochastic Markov field policy).
//!
//! The pieces are generic: [`plan_layers`] runs the backward loop over any step builder and any
//! per-step solver; [`map_labelling`] (optionally with clamped sites: the conditional MAP given
//! the clamped labels) and [`sample_labelling`] are the two solvers.

use mrf_infer::{
    Edge, Exact, ExactMethod, ExactParams, Expansion, GibbsParams, GibbsSampler, Label,
    MinimizeParams, NonSubmodular, PairwiseCost, PairwiseMrf, minimize, site_components,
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

/// Components of at most this many joint labellings are minimised exactly (enumeration in
/// Gray-code order, mrf-infer's [`Exact`]) instead of by α-expansion: `2^12` labellings of
/// `O(deg)` each cost less than a few expansion sweeps, and α-expansion with the non-metric μ
/// tables of Eq. 3 is only a local method.
pub const EXACT_MAP_LABELLINGS: u64 = 1 << 12;

/// The MAP labelling of `mrf` (minimum energy), with its energy: per connected component,
/// exactly where the component has at most [`EXACT_MAP_LABELLINGS`] joint labellings (a
/// singleton is its argmin), by α-expansion from the unary argmin elsewhere (module docs).
/// Sites with `fixed[p] = Some(a)` keep label `a`; the others get the MAP of the conditional
/// model (their unaries absorb the edges to clamped sites). Errors: `fixed` of the wrong
/// length or with a label out of range, and the engine's.
pub fn map_labelling(mrf: &PairwiseMrf, fixed: Option<&[Option<u32>]>) -> Result<(Vec<u32>, f64)> {
    let n = mrf.num_sites();
    let fixed = match fixed {
        Some(f) if f.iter().any(Option::is_some) => f,
        Some(f) if f.len() != n => return Err(ApprenticeError::len("clamped labels", n, f.len())),
        _ => {
            let labels = solve_map(mrf)?;
            let e = mrf.energy(&labels)?;
            return Ok((labels, e));
        }
    };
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
    let keep: Vec<bool> = fixed.iter().map(Option::is_none).collect();
    let mut labels: Vec<u32> = fixed.iter().map(|f| f.unwrap_or(0)).collect();
    if let Some((cond, sites)) = restrict(mrf, &keep, fixed)? {
        let x = solve_map(&cond)?;
        for (&p, &a) in sites.iter().zip(&x) {
            labels[p] = a;
        }
    }
    let e = mrf.energy(&labels)?;
    Ok((labels, e))
}

/// The model over the sites with `keep[p]`, each unary absorbing its edges to sites with a
/// `fixed` label (the conditional model given them); edges to sites neither kept nor fixed are
/// dropped (callers split along components, where there are none). `None` if nothing is kept.
fn restrict(
    mrf: &PairwiseMrf,
    keep: &[bool],
    fixed: &[Option<u32>],
) -> Result<Option<(PairwiseMrf, Vec<usize>)>> {
    let n = mrf.num_sites();
    let mut local = vec![u32::MAX; n];
    let mut sites = Vec::new();
    for p in 0..n {
        if keep[p] {
            local[p] = sites.len() as u32;
            sites.push(p);
        }
    }
    if sites.is_empty() {
        return Ok(None);
    }
    let mut counts = Vec::with_capacity(sites.len());
    let mut unary = Vec::new();
    for &p in &sites {
        let l = mrf.num_labels(p);
        counts.push(l as u32);
        let start = unary.len();
        unary.extend_from_slice(mrf.unary(p));
        for nb in mrf.neighbors(p) {
            if let Some(b) = fixed.get(nb.site as usize).copied().flatten() {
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
        if keep[i] && keep[j] {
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
    let cost = PairwiseCost::PerEdge { offsets, values };
    Ok(Some((PairwiseMrf::new(counts, unary, edges, cost)?, sites)))
}

/// Exact on small components, α-expansion on the rest (see [`map_labelling`]).
fn solve_map(mrf: &PairwiseMrf) -> Result<Vec<u32>> {
    if mrf.edges().is_empty() {
        return Ok(unary_argmin(mrf));
    }
    let (count, comp) = site_components(mrf)?;
    let mut size = vec![1u64; count];
    for p in 0..mrf.num_sites() {
        let c = comp[p] as usize;
        size[c] = size[c].saturating_mul(mrf.num_labels(p) as u64);
    }
    let small: Vec<bool> = size.iter().map(|&s| s <= EXACT_MAP_LABELLINGS).collect();
    let exact = || -> Result<Exact> {
        let p = ExactParams::default()
            .method(ExactMethod::Enumerate)
            .max_labellings(EXACT_MAP_LABELLINGS)
            .check()?;
        Ok(Exact::new(&p))
    };
    if small.iter().all(|&s| s) {
        return Ok(exact()?.solve(mrf)?);
    }
    if !small.iter().any(|&s| s) {
        return expansion_from_argmin(mrf);
    }
    let n = mrf.num_sites();
    let mut labels = vec![0u32; n];
    let none = vec![None; n];
    for part_small in [true, false] {
        let keep: Vec<bool> = (0..n)
            .map(|p| small[comp[p] as usize] == part_small)
            .collect();
        if let Some((part, sites)) = restrict(mrf, &keep, &none)? {
            let x = if part_small {
                exact()?.solve(&part)?
            } else {
                expansion_from_argmin(&part)?
            };
            for (&p, &a) in sites.iter().zip(&x) {
                labels[p] = a;
            }
        }
    }
    Ok(labels)
}

/// α-expansion ([`NonSubmodular::Truncate`]) from the unary argmin, as policy-search's
/// `MrfPolicy::map`: never worse than its start.
fn expansion_from_argmin(mrf: &PairwiseMrf) -> Result<Vec<u32>> {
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
