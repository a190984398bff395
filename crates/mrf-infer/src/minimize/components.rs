//! Independent connected components, minimised in parallel.
//!
//! The energy of a pairwise MRF is a sum over the weakly connected components of its edge
//! graph, `E(x) = Σ_c E_c(x_c)`, so minimising each component on its own and stitching the
//! labellings together is the same as minimising the whole model with a move-maker whose
//! moves act on one component at a time — and the components share nothing, so they run on
//! separate rayon tasks.

use rayon::prelude::*;

use crate::error::Result;
use crate::model::{Edge, Label, PairwiseCost, PairwiseMrf};

use super::{MoveStep, Solution, Termination, ValidMinimizeParams, minimize};

/// The weakly connected components of the model's edge graph: `(count, component of each
/// site)`, numbered in the order of their smallest site ([`mrf_graph::connected_components`]).
/// Edges alone define the components, so an isolated site is a component of its own.
pub fn site_components(mrf: &PairwiseMrf) -> Result<(usize, Vec<u32>)> {
    let c = mrf_graph::try_connected_components(
        mrf.num_sites(),
        mrf.edges().iter().map(|e| (e.i, e.j)),
    )?;
    Ok((c.count, c.labels))
}

/// One component as a model of its own, with the global ids of its sites.
struct Part {
    sites: Vec<u32>,
    mrf: PairwiseMrf,
}

/// Splits `mrf` into its components (in the order of [`site_components`]); sites and edges
/// keep their relative order inside each part.
fn split(mrf: &PairwiseMrf, count: usize, comp: &[u32]) -> Result<Vec<Part>> {
    let n = mrf.num_sites();
    let mut sites_of: Vec<Vec<u32>> = vec![Vec::new(); count];
    let mut local = vec![0u32; n];
    for p in 0..n {
        let c = comp[p] as usize;
        local[p] = sites_of[c].len() as u32;
        sites_of[c].push(p as u32);
    }
    let mut edges_of: Vec<Vec<u32>> = vec![Vec::new(); count];
    for (e, edge) in mrf.edges().iter().enumerate() {
        edges_of[comp[edge.i as usize] as usize].push(e as u32);
    }
    sites_of
        .into_par_iter()
        .zip(edges_of.into_par_iter())
        .map(|(sites, edge_ids)| {
            let counts: Vec<u32> = sites
                .iter()
                .map(|&p| mrf.label_counts()[p as usize])
                .collect();
            let mut unary = Vec::with_capacity(counts.iter().map(|&l| l as usize).sum());
            for &p in &sites {
                unary.extend_from_slice(mrf.unary(p as usize));
            }
            let all = mrf.edges();
            let edges: Vec<Edge> = edge_ids
                .iter()
                .map(|&e| {
                    let edge = all[e as usize];
                    Edge::new(local[edge.i as usize], local[edge.j as usize], edge.weight)
                })
                .collect();
            let cost = match mrf.cost() {
                PairwiseCost::PerEdge { offsets, values } => {
                    let mut new_offsets = Vec::with_capacity(edge_ids.len() + 1);
                    let mut new_values = Vec::new();
                    new_offsets.push(0);
                    for &e in &edge_ids {
                        let e = e as usize;
                        new_values.extend_from_slice(&values[offsets[e]..offsets[e + 1]]);
                        new_offsets.push(new_values.len());
                    }
                    PairwiseCost::PerEdge {
                        offsets: new_offsets,
                        values: new_values,
                    }
                }
                shared => shared.clone(),
            };
            let mrf = PairwiseMrf::new(counts, unary, edges, cost)?;
            Ok(Part { sites, mrf })
        })
        .collect::<Vec<Result<Part>>>()
        .into_iter()
        .collect()
}

/// Minimises every weakly connected component of `mrf` separately, in parallel, with a fresh
/// step from `make` per component, and stitches the labellings together.
///
/// The result does not depend on the number of threads: each component is solved by the
/// sequential [`minimize`] driver and the pieces are combined in component order. In the
/// combined [`Solution`]:
/// - `labels` are the components' labellings at their sites; `energy` is recomputed on the
///   full model;
/// - `sweeps` is the largest number of sweeps any component ran;
/// - `termination` is [`Termination::MaxSweeps`] if any component stopped at the sweep
///   limit, [`Termination::Converged`] otherwise;
/// - `trace[k]` is the sum over components of their energy after sweep `k` (a component
///   that finished earlier contributes its final energy), summed in component order.
///
/// With [`LabelOrder::Random`](super::LabelOrder::Random) each component draws its label
/// permutations from its own stream with the same seed. A model with a single component is
/// solved directly, without the split. If several components fail, the error of the first
/// (in component order) is returned.
pub fn minimize_components<S, F>(
    mrf: &PairwiseMrf,
    make: F,
    init: Option<&[Label]>,
    params: &ValidMinimizeParams,
) -> Result<Solution>
where
    F: Fn() -> S + Sync,
    S: MoveStep,
{
    if let Some(x) = init {
        mrf.check_labels(x)?;
    }
    let (count, comp) = site_components(mrf)?;
    if count <= 1 {
        return minimize(mrf, &mut make(), init, params, &mut ());
    }
    let parts = split(mrf, count, &comp)?;
    let solutions: Vec<Result<Solution>> = parts
        .par_iter()
        .map(|part| {
            let sub_init: Option<Vec<Label>> =
                init.map(|x| part.sites.iter().map(|&p| x[p as usize]).collect());
            minimize(&part.mrf, &mut make(), sub_init.as_deref(), params, &mut ())
        })
        .collect();
    let solutions: Vec<Solution> = solutions.into_iter().collect::<Result<_>>()?;

    let mut labels = vec![0 as Label; mrf.num_sites()];
    for (part, sol) in parts.iter().zip(&solutions) {
        for (&p, &x) in part.sites.iter().zip(&sol.labels) {
            labels[p as usize] = x;
        }
    }
    let sweeps = solutions.iter().map(|s| s.sweeps).max().unwrap_or(0);
    let termination = if solutions
        .iter()
        .any(|s| s.termination == Termination::MaxSweeps)
    {
        Termination::MaxSweeps
    } else {
        Termination::Converged
    };
    let trace = (0..=sweeps)
        .map(|k| {
            solutions
                .iter()
                .map(|s| s.trace[k.min(s.trace.len() - 1)])
                .sum()
        })
        .collect();
    let energy = mrf.energy_unchecked(&labels);
    Ok(Solution {
        labels,
        energy,
        sweeps,
        termination,
        trace,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn components_of_a_small_forest() {
        // 0-1, 3-4-2, 5 alone.
        let mrf = PairwiseMrf::uniform(
            6,
            2,
            vec![0.0; 12],
            vec![
                Edge::new(0, 1, 1.0),
                Edge::new(3, 4, 1.0),
                Edge::new(4, 2, 1.0),
            ],
            PairwiseCost::Potts { lambda: 1.0 },
        )
        .unwrap();
        let (count, comp) = site_components(&mrf).unwrap();
        assert_eq!(count, 3);
        assert_eq!(comp, vec![0, 0, 1, 1, 1, 2]);
        let parts = split(&mrf, count, &comp).unwrap();
        assert_eq!(parts[1].sites, vec![2, 3, 4]);
        // 3-4 → local 1-2, 4-2 → local 2-0.
        assert_eq!(
            parts[1].mrf.edges(),
            &[Edge::new(1, 2, 1.0), Edge::new(2, 0, 1.0)]
        );
        assert_eq!(parts[2].mrf.edges().len(), 0);
    }
}
