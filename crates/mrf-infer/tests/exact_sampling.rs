//! Exact solvers, partition functions, mean field, Gibbs sampling and ICM against oracles
//! written here: brute-force enumeration, naive sums over labellings, a transfer-matrix
//! forward pass and Viterbi on chains.

use mrf_infer::Edge;
use mrf_infer::{
    EliminationOrder, Enumerate, Exact, ExactMethod, ExactParams, GibbsParams, GibbsSampler,
    GibbsSchedule, Icm, InferError, Label, Marginals, MeanFieldParams, MinimizeParams, MoveStep,
    PairwiseCost, PairwiseMrf, VariableElimination, gibbs_sweep, log_partition,
    log_partition_and_marginals, marginals, mean_field, minimize,
};
use proptest::prelude::*;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

// ---------------------------------------------------------------------------------------
// Random small models.

/// A random model with `n` sites. `graph`: 0 random multigraph, 1 tree, 2 cycle,
/// 3 disconnected (two pieces, an isolated site and a zero-weight bridge). `cost`: 0 Potts,
/// 1 truncated linear, 2 truncated quadratic, 3 shared table, 4 per-edge tables. Label counts
/// are per site in `1..=3` (uniform when `uniform`), weights and costs of either sign.
fn random_model(n: usize, graph: u8, cost: u8, uniform: bool, seed: u64) -> PairwiseMrf {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let counts: Vec<u32> = if uniform {
        vec![rng.random_range(1..=3u32); n]
    } else {
        (0..n).map(|_| rng.random_range(1..=3u32)).collect()
    };
    let mut pairs: Vec<(u32, u32)> = Vec::new();
    let tree = |rng: &mut ChaCha8Rng, lo: usize, hi: usize, pairs: &mut Vec<(u32, u32)>| {
        for i in lo + 1..hi {
            pairs.push((rng.random_range(lo..i) as u32, i as u32));
        }
    };
    match graph {
        0 => {
            if n >= 2 {
                for _ in 0..rng.random_range(0..=2 * n) {
                    let i = rng.random_range(0..n);
                    let mut j = rng.random_range(0..n - 1);
                    if j >= i {
                        j += 1;
                    }
                    pairs.push((i as u32, j as u32));
                }
            }
        }
        1 => tree(&mut rng, 0, n, &mut pairs),
        2 => {
            for i in 1..n {
                pairs.push((i as u32 - 1, i as u32));
            }
            if n >= 3 {
                pairs.push((n as u32 - 1, 0));
            }
        }
        _ => {
            let half = n / 2;
            tree(&mut rng, 0, half, &mut pairs);
            tree(&mut rng, half, n.saturating_sub(1), &mut pairs);
            if half >= 2 {
                pairs.push((half as u32 - 1, 0));
            }
        }
    }
    let mut edges: Vec<Edge> = pairs
        .iter()
        .map(|&(i, j)| {
            let w = if rng.random_range(0..10) == 0 {
                0.0
            } else {
                rng.random_range(-2.0..2.0)
            };
            Edge::new(i, j, w)
        })
        .collect();
    if graph == 3 && n >= 2 && n / 2 < n - 1 {
        edges.push(Edge::new(0, n as u32 / 2, 0.0));
    }
    let unary: Vec<f64> = counts
        .iter()
        .flat_map(|&l| {
            (0..l)
                .map(|_| rng.random_range(-3.0..3.0))
                .collect::<Vec<_>>()
        })
        .collect();
    let max_l = *counts.iter().max().unwrap_or(&1) as usize;
    let cost = match cost {
        0 => PairwiseCost::Potts {
            lambda: rng.random_range(-1.0..2.0),
        },
        1 => PairwiseCost::TruncatedLinear {
            lambda: rng.random_range(-1.0..2.0),
            truncation: rng.random_range(0.0..3.0),
        },
        2 => PairwiseCost::TruncatedQuadratic {
            lambda: rng.random_range(-1.0..2.0),
            truncation: rng.random_range(0.0..5.0),
        },
        3 => PairwiseCost::Table {
            labels: max_l,
            values: (0..max_l * max_l)
                .map(|_| rng.random_range(-2.0..2.0))
                .collect(),
        },
        _ => {
            let mut offsets = vec![0usize];
            let mut values = Vec::new();
            for e in &edges {
                let size = (counts[e.i as usize] * counts[e.j as usize]) as usize;
                values.extend((0..size).map(|_| rng.random_range(-2.0..2.0)));
                offsets.push(values.len());
            }
            PairwiseCost::PerEdge { offsets, values }
        }
    };
    PairwiseMrf::new(counts, unary, edges, cost).expect("valid random model")
}

fn model_strategy(max_sites: usize) -> impl Strategy<Value = PairwiseMrf> {
    (1..=max_sites, 0u8..4, 0u8..5, any::<bool>(), any::<u64>())
        .prop_map(|(n, g, c, u, seed)| random_model(n, g, c, u, seed))
}

/// Every labelling of `mrf`, in odometer order (site 0 fastest).
fn all_labellings(mrf: &PairwiseMrf) -> Vec<Vec<Label>> {
    let n = mrf.num_sites();
    let mut out = Vec::new();
    let mut x = vec![0 as Label; n];
    loop {
        out.push(x.clone());
        let mut i = 0;
        loop {
            if i == n {
                return out;
            }
            x[i] += 1;
            if (x[i] as usize) < mrf.num_labels(i) {
                break;
            }
            x[i] = 0;
            i += 1;
        }
    }
}

fn brute_min(mrf: &PairwiseMrf) -> f64 {
    all_labellings(mrf)
        .iter()
        .map(|x| mrf.energy(x).unwrap())
        .fold(f64::INFINITY, f64::min)
}

/// `ln Σ_x exp(−E(x)/τ)` and the marginals, summed naively over all labellings.
fn brute_partition(mrf: &PairwiseMrf, tau: f64) -> (f64, Vec<Vec<f64>>) {
    let xs = all_labellings(mrf);
    let e: Vec<f64> = xs.iter().map(|x| mrf.energy(x).unwrap()).collect();
    let emin = e.iter().copied().fold(f64::INFINITY, f64::min);
    let w: Vec<f64> = e.iter().map(|&v| (-(v - emin) / tau).exp()).collect();
    let z: f64 = w.iter().sum();
    let mut m: Vec<Vec<f64>> = (0..mrf.num_sites())
        .map(|p| vec![0.0; mrf.num_labels(p)])
        .collect();
    for (x, &wx) in xs.iter().zip(&w) {
        for (p, &a) in x.iter().enumerate() {
            m[p][a as usize] += wx / z;
        }
    }
    (z.ln() - emin / tau, m)
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1.0)
}

fn params(method: ExactMethod) -> mrf_infer::ValidExactParams {
    ExactParams::default().method(method).check().unwrap()
}

// ---------------------------------------------------------------------------------------
// Exact minimisation.

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn exact_minimisers_equal_brute_force(mrf in model_strategy(7), init_seed in any::<u64>()) {
        let want = brute_min(&mrf);
        let mut rng = ChaCha8Rng::seed_from_u64(init_seed);
        let init: Vec<Label> = (0..mrf.num_sites())
            .map(|p| rng.random_range(0..mrf.num_labels(p) as Label))
            .collect();
        let mut steps: Vec<Box<dyn MoveStep>> = vec![
            Box::new(Enumerate::new(&params(ExactMethod::Enumerate))),
            Box::new(VariableElimination::new(&params(ExactMethod::VariableElimination))),
            Box::new(VariableElimination::new(
                &ExactParams::default().order(EliminationOrder::MinDegree).check().unwrap(),
            )),
            Box::new(Exact::new(&params(ExactMethod::Auto))),
        ];
        for step in steps.iter_mut() {
            // One sweep, straight from the step: must reach the optimum on its own.
            let mut x = init.clone();
            step.sweep(&mrf, &mut x, &[]).unwrap();
            prop_assert!(close(mrf.energy(&x).unwrap(), want, 1e-9), "{}: {} vs {}", step.name(), mrf.energy(&x).unwrap(), want);
            let sol = minimize(&mrf, step.as_mut(), Some(&init), &MinimizeParams::default().check().unwrap(), &mut ()).unwrap();
            prop_assert!(close(sol.energy, want, 1e-9));
            prop_assert!(sol.sweeps <= 2);
        }
        let e = Enumerate::new(&params(ExactMethod::Enumerate)).solve(&mrf).unwrap();
        let v = VariableElimination::new(&params(ExactMethod::VariableElimination)).solve(&mrf).unwrap();
        prop_assert!(close(mrf.energy(&e).unwrap(), want, 1e-9));
        prop_assert!(close(mrf.energy(&v).unwrap(), want, 1e-9));
    }

    #[test]
    fn log_partition_and_marginals_equal_naive_sums(mrf in model_strategy(6), t in 0usize..3) {
        let tau = [0.3, 1.0, 2.5][t];
        let (want_lz, want_m) = brute_partition(&mrf, tau);
        for method in [ExactMethod::Enumerate, ExactMethod::VariableElimination, ExactMethod::Auto] {
            let p = params(method);
            let lz = log_partition(&mrf, tau, &p).unwrap();
            prop_assert!(close(lz, want_lz, 1e-9), "{method:?}: {lz} vs {want_lz}");
            let (lz2, m) = log_partition_and_marginals(&mrf, tau, &p).unwrap();
            prop_assert!(close(lz2, want_lz, 1e-9));
            prop_assert_eq!(m.num_sites(), mrf.num_sites());
            for s in 0..mrf.num_sites() {
                let total: f64 = m.site(s).iter().sum();
                prop_assert!((total - 1.0).abs() < 1e-12, "{method:?}: site {s} sums to {total}");
                for (a, (&got, &want)) in m.site(s).iter().zip(&want_m[s]).enumerate() {
                    prop_assert!((got - want).abs() < 1e-9, "{method:?}: P(x_{s} = {a}) = {got}, want {want}");
                }
            }
        }
    }

    #[test]
    fn mean_field_is_a_lower_bound(mrf in model_strategy(6), t in 0usize..3, damping in 0.0f64..0.9) {
        let tau = [0.3, 1.0, 2.5][t];
        let (exact, _) = brute_partition(&mrf, tau);
        let p = MeanFieldParams::default().tau(tau).damping(damping).max_iterations(500).check().unwrap();
        let mf = mean_field(&mrf, &p, None).unwrap();
        prop_assert!(mf.log_z_lower_bound <= exact + 1e-9 * exact.abs().max(1.0), "{} > {exact}", mf.log_z_lower_bound);
        for s in 0..mrf.num_sites() {
            prop_assert!((mf.marginals.site(s).iter().sum::<f64>() - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn icm_never_increases_the_energy_and_ends_locally_optimal(mrf in model_strategy(8), init_seed in any::<u64>()) {
        let mut rng = ChaCha8Rng::seed_from_u64(init_seed);
        let mut x: Vec<Label> = (0..mrf.num_sites())
            .map(|p| rng.random_range(0..mrf.num_labels(p) as Label))
            .collect();
        let scale = 1e-12 * (1.0 + mrf.unary_all().iter().map(|u| u.abs()).sum::<f64>()
            + mrf.edges().iter().map(|e| e.weight.abs()).sum::<f64>() * 10.0);
        let mut energy = mrf.energy(&x).unwrap();
        let mut icm = Icm::new();
        let mut fixed = false;
        for _ in 0..1000 {
            let before = x.clone();
            icm.sweep(&mrf, &mut x, &[]).unwrap();
            let e = mrf.energy(&x).unwrap();
            prop_assert!(e <= energy + scale, "sweep raised the energy {energy} → {e}");
            energy = e;
            if x == before {
                fixed = true;
                break;
            }
        }
        prop_assert!(fixed, "ICM did not reach a fixed point in 1000 sweeps");
        for p in 0..mrf.num_sites() {
            for a in 0..mrf.num_labels(p) as Label {
                let mut y = x.clone();
                y[p] = a;
                prop_assert!(mrf.energy(&y).unwrap() >= energy - scale, "site {p} → {a} lowers the energy");
            }
        }
    }
}

#[test]
fn icm_through_the_driver_converges() {
    let mrf = random_model(30, 0, 1, true, 11);
    let sol = minimize(
        &mrf,
        &mut Icm::new(),
        None,
        &MinimizeParams::default().tolerance(0.0).check().unwrap(),
        &mut (),
    )
    .unwrap();
    assert_eq!(sol.termination.as_str(), "converged");
    assert!(sol.trace.windows(2).all(|w| w[1] <= w[0]));
    assert!(sol.energy <= mrf.energy(&[0; 30]).unwrap());
}

#[test]
fn mean_field_is_exact_without_edges() {
    let mrf = random_model(6, 0, 0, false, 3);
    let no_edges = PairwiseMrf::new(
        mrf.label_counts().to_vec(),
        mrf.unary_all().to_vec(),
        vec![],
        PairwiseCost::Potts { lambda: 1.0 },
    )
    .unwrap();
    for tau in [0.2, 1.0, 4.0] {
        let p = MeanFieldParams::default().tau(tau).check().unwrap();
        let mf = mean_field(&no_edges, &p, None).unwrap();
        let (lz, m) = brute_partition(&no_edges, tau);
        assert!(
            close(mf.log_z_lower_bound, lz, 1e-12),
            "{} vs {lz}",
            mf.log_z_lower_bound
        );
        for s in 0..6 {
            for (got, want) in mf.marginals.site(s).iter().zip(&m[s]) {
                assert!((got - want).abs() < 1e-12);
            }
        }
        // Also from a uniform start, where the first sweep must do the work.
        let offsets = no_edges.unary_offsets().to_vec();
        let uniform = Marginals::new(offsets, vec![1.0; no_edges.unary_all().len()]).unwrap();
        let mf = mean_field(&no_edges, &p, Some(&uniform)).unwrap();
        assert!(close(mf.log_z_lower_bound, lz, 1e-12));
    }
}

// ---------------------------------------------------------------------------------------
// Limits, and large models that split or have small treewidth.

#[test]
fn limits_give_too_large() {
    // A 6-clique with 4 labels: 4096 labellings, elimination tables of 4^6.
    let mut edges = Vec::new();
    for i in 0..6 {
        for j in i + 1..6 {
            edges.push(Edge::new(i, j, 1.0));
        }
    }
    let mrf = PairwiseMrf::uniform(
        6,
        4,
        (0..24).map(|k| k as f64 * 0.1).collect(),
        edges,
        PairwiseCost::Potts { lambda: 1.0 },
    )
    .unwrap();
    let enum_small = ExactParams::default()
        .method(ExactMethod::Enumerate)
        .max_labellings(4095)
        .check()
        .unwrap();
    assert!(matches!(
        Enumerate::new(&enum_small).solve(&mrf),
        Err(InferError::TooLarge { .. })
    ));
    assert!(matches!(
        log_partition(&mrf, 1.0, &enum_small),
        Err(InferError::TooLarge { .. })
    ));
    let ve_small = ExactParams::default()
        .method(ExactMethod::VariableElimination)
        .max_table(4095)
        .check()
        .unwrap();
    assert!(matches!(
        VariableElimination::new(&ve_small).solve(&mrf),
        Err(InferError::TooLarge { .. })
    ));
    assert!(matches!(
        marginals(&mrf, 1.0, &ve_small),
        Err(InferError::TooLarge { .. })
    ));
    // Auto falls back to whichever method fits.
    let auto = ExactParams::default().max_table(4095).check().unwrap();
    let (want, _) = brute_partition(&mrf, 1.0);
    assert!(close(log_partition(&mrf, 1.0, &auto).unwrap(), want, 1e-9));
    let both_small = ExactParams::default()
        .max_table(4095)
        .max_labellings(4095)
        .check()
        .unwrap();
    assert!(log_partition(&mrf, 1.0, &both_small).is_err());
}

/// Chains `0–1–…–(n−1)` with a shared 3×3 table and varied weights.
fn chain(n: usize, seed: u64) -> PairwiseMrf {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    PairwiseMrf::uniform(
        n,
        3,
        (0..3 * n).map(|_| rng.random_range(-2.0..2.0)).collect(),
        (1..n as u32)
            .map(|i| Edge::new(i - 1, i, rng.random_range(-1.5..1.5)))
            .collect(),
        PairwiseCost::Table {
            labels: 3,
            values: vec![0.0, 1.0, 3.0, 0.5, -0.5, 1.0, 2.0, 0.0, 0.25],
        },
    )
    .unwrap()
}

#[test]
fn long_chain_against_forward_algorithm_and_viterbi() {
    let n = 400;
    let mrf = chain(n, 5);
    let tau = 0.8;
    // Forward pass in log space: α_i(b) = −U_i(b)/τ + ln Σ_a exp(α_{i−1}(a) − V(a, b)/τ).
    let mut alpha: Vec<f64> = mrf.unary(0).iter().map(|u| -u / tau).collect();
    // Viterbi: δ_i(b) = U_i(b) + min_a δ_{i−1}(a) + V(a, b).
    let mut delta: Vec<f64> = mrf.unary(0).to_vec();
    for i in 1..n {
        let e = i - 1;
        let mut na = vec![0.0; 3];
        let mut nd = vec![0.0; 3];
        for b in 0..3 {
            let terms: Vec<f64> = (0..3)
                .map(|a| alpha[a] - mrf.pairwise(e, a as Label, b as Label) / tau)
                .collect();
            let m = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            na[b] =
                -mrf.unary(i)[b] / tau + m + terms.iter().map(|t| (t - m).exp()).sum::<f64>().ln();
            nd[b] = mrf.unary(i)[b]
                + (0..3)
                    .map(|a| delta[a] + mrf.pairwise(e, a as Label, b as Label))
                    .fold(f64::INFINITY, f64::min);
        }
        alpha = na;
        delta = nd;
    }
    let m = alpha.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let want_lz = m + alpha.iter().map(|a| (a - m).exp()).sum::<f64>().ln();
    let want_min = delta.iter().copied().fold(f64::INFINITY, f64::min);

    let p = params(ExactMethod::Auto);
    assert!(close(log_partition(&mrf, tau, &p).unwrap(), want_lz, 1e-9));
    let x = VariableElimination::new(&p).solve(&mrf).unwrap();
    assert!(close(mrf.energy(&x).unwrap(), want_min, 1e-9));
    // 3^400 labellings: enumeration must refuse.
    assert!(matches!(
        log_partition(&mrf, tau, &params(ExactMethod::Enumerate)),
        Err(InferError::TooLarge { .. })
    ));
}

#[test]
fn narrow_grid_against_column_dynamic_programming() {
    // An h×w grid (h = 6 rows, w = 30 columns, 2 labels): a column has 2^6 states, so exact
    // min-sum and sum-product run column by column over 64×64 transitions. Elimination must
    // find the same minimum and ln Z with tables of at most 2^7 entries (a front across the
    // short side).
    let (h, w) = (6usize, 30usize);
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let id = |x: usize, y: usize| (y * w + x) as u32;
    let mut edges = Vec::new();
    for y in 0..h {
        for x in 0..w {
            if x + 1 < w {
                edges.push(Edge::new(
                    id(x, y),
                    id(x + 1, y),
                    rng.random_range(-1.0..1.5),
                ));
            }
            if y + 1 < h {
                edges.push(Edge::new(
                    id(x, y),
                    id(x, y + 1),
                    rng.random_range(-1.0..1.5),
                ));
            }
        }
    }
    let mrf = PairwiseMrf::uniform(
        h * w,
        2,
        (0..2 * h * w)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect(),
        edges,
        PairwiseCost::TruncatedQuadratic {
            lambda: 1.0,
            truncation: 4.0,
        },
    )
    .unwrap();
    let tau = 0.7;
    let bit = |s: usize, y: usize| ((s >> y) & 1) as Label;
    // Energy of column x in state s (unaries and vertical edges) and of the horizontal edges
    // between columns x−1 (state r) and x (state s), from the model's edge list.
    let column = |x: usize, s: usize| -> f64 {
        let mut e = 0.0;
        for y in 0..h {
            e += mrf.unary(id(x, y) as usize)[bit(s, y) as usize];
        }
        for (k, edge) in mrf.edges().iter().enumerate() {
            let (xi, yi) = (edge.i as usize % w, edge.i as usize / w);
            let (xj, yj) = (edge.j as usize % w, edge.j as usize / w);
            if xi == x && xj == x {
                e += mrf.pairwise(k, bit(s, yi), bit(s, yj));
            }
        }
        e
    };
    let between = |x: usize, r: usize, s: usize| -> f64 {
        let mut e = 0.0;
        for (k, edge) in mrf.edges().iter().enumerate() {
            let (xi, yi) = (edge.i as usize % w, edge.i as usize / w);
            let (xj, yj) = (edge.j as usize % w, edge.j as usize / w);
            if xi + 1 == x && xj == x {
                e += mrf.pairwise(k, bit(r, yi), bit(s, yj));
            }
        }
        e
    };
    let states = 1usize << h;
    let lse = |terms: &[f64]| {
        let m = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        m + terms.iter().map(|t| (t - m).exp()).sum::<f64>().ln()
    };
    let cols: Vec<Vec<f64>> = (0..w)
        .map(|x| (0..states).map(|s| column(x, s)).collect())
        .collect();
    // trans[x][r][s]: horizontal energy between column x−1 in state r and column x in state s.
    let trans: Vec<Vec<Vec<f64>>> = (0..w)
        .map(|x| {
            (0..states)
                .map(|r| {
                    (0..states)
                        .map(|s| if x == 0 { 0.0 } else { between(x, r, s) })
                        .collect()
                })
                .collect()
        })
        .collect();
    // Viterbi, forward (α) and backward (β) recursions in log space.
    let mut best: Vec<f64> = cols[0].clone();
    let mut alpha: Vec<Vec<f64>> = vec![cols[0].iter().map(|e| -e / tau).collect()];
    for x in 1..w {
        let prev = &alpha[x - 1];
        best = (0..states)
            .map(|s| {
                cols[x][s]
                    + (0..states)
                        .map(|r| best[r] + trans[x][r][s])
                        .fold(f64::INFINITY, f64::min)
            })
            .collect();
        let next: Vec<f64> = (0..states)
            .map(|s| {
                let terms: Vec<f64> = (0..states)
                    .map(|r| prev[r] - trans[x][r][s] / tau)
                    .collect();
                -cols[x][s] / tau + lse(&terms)
            })
            .collect();
        alpha.push(next);
    }
    let mut beta: Vec<Vec<f64>> = vec![vec![0.0; states]; w];
    for x in (0..w - 1).rev() {
        beta[x] = (0..states)
            .map(|r| {
                let terms: Vec<f64> = (0..states)
                    .map(|s| -(trans[x + 1][r][s] + cols[x + 1][s]) / tau + beta[x + 1][s])
                    .collect();
                lse(&terms)
            })
            .collect();
    }
    let want_min = best.iter().copied().fold(f64::INFINITY, f64::min);
    let want_lz = lse(&alpha[w - 1]);
    // P(x_{(x, y)} = 1) = Σ_{s: bit y set} exp(α_x(s) + β_x(s) − ln Z).
    let want_p1 = |x: usize, y: usize| -> f64 {
        (0..states)
            .filter(|&s| bit(s, y) == 1)
            .map(|s| (alpha[x][s] + beta[x][s] - want_lz).exp())
            .sum()
    };

    let p = ExactParams::default()
        .method(ExactMethod::VariableElimination)
        .max_table(1 << 7)
        .check()
        .unwrap();
    let x = VariableElimination::new(&p).solve(&mrf).unwrap();
    assert!(close(mrf.energy(&x).unwrap(), want_min, 1e-9));
    let (lz, marg) = log_partition_and_marginals(&mrf, tau, &p).unwrap();
    assert!(close(lz, want_lz, 1e-9), "{lz} vs {want_lz}");
    for y in 0..h {
        for x in 0..w {
            let got = marg.site(id(x, y) as usize);
            assert!((got[0] + got[1] - 1.0).abs() < 1e-12);
            assert!((got[1] - want_p1(x, y)).abs() < 1e-9, "site ({x}, {y})");
        }
    }
}

#[test]
fn fragmented_model_splits_into_components() {
    // 500 copies of small random pieces side by side: ln Z adds over pieces and the marginals
    // are the pieces' own.
    let pieces: Vec<PairwiseMrf> = (0..500)
        .map(|k| {
            random_model(
                1 + k % 6,
                (k % 4) as u8,
                (k % 5) as u8,
                k % 2 == 0,
                k as u64,
            )
        })
        .collect();
    let mut counts = Vec::new();
    let mut unary = Vec::new();
    let mut edges = Vec::new();
    let mut offsets = vec![0usize];
    let mut values = Vec::new();
    let mut want_lz = 0.0;
    let mut want_m: Vec<Vec<f64>> = Vec::new();
    let tau = 1.3;
    for piece in &pieces {
        let base = counts.len() as u32;
        // Re-express each piece with per-edge tables so that one cost type holds them all.
        for (e, edge) in piece.edges().iter().enumerate() {
            edges.push(Edge::new(edge.i + base, edge.j + base, 1.0));
            for a in 0..piece.num_labels(edge.i as usize) as Label {
                for b in 0..piece.num_labels(edge.j as usize) as Label {
                    values.push(piece.pairwise(e, a, b));
                }
            }
            offsets.push(values.len());
        }
        counts.extend_from_slice(piece.label_counts());
        unary.extend_from_slice(piece.unary_all());
        let (lz, m) = brute_partition(piece, tau);
        want_lz += lz;
        want_m.extend(m);
    }
    let big = PairwiseMrf::new(
        counts,
        unary,
        edges,
        PairwiseCost::PerEdge { offsets, values },
    )
    .unwrap();
    assert!(big.joint_label_space().is_none_or(|s| s > 1u128 << 40));
    for method in [ExactMethod::Enumerate, ExactMethod::VariableElimination] {
        let (lz, m) = log_partition_and_marginals(&big, tau, &params(method)).unwrap();
        assert!(close(lz, want_lz, 1e-9), "{method:?}: {lz} vs {want_lz}");
        for (s, want) in want_m.iter().enumerate() {
            for (got, want) in m.site(s).iter().zip(want) {
                assert!((got - want).abs() < 1e-9);
            }
        }
    }
    let want_min: f64 = pieces.iter().map(brute_min).sum();
    let x = Enumerate::new(&params(ExactMethod::Enumerate))
        .solve(&big)
        .unwrap();
    assert!(close(big.energy(&x).unwrap(), want_min, 1e-9));
}

// ---------------------------------------------------------------------------------------
// Gibbs sampling.

/// A 5-site model: a 4-cycle with a chord and a pendant site, mixed label counts and signs.
fn tiny_model() -> PairwiseMrf {
    PairwiseMrf::new(
        vec![3, 2, 3, 2, 2],
        vec![
            0.0, 0.4, -0.3, 0.2, 0.0, 0.5, 0.0, -0.2, 0.0, 0.3, -0.4, 0.1,
        ],
        vec![
            Edge::new(0, 1, 0.8),
            Edge::new(1, 2, -0.6),
            Edge::new(2, 3, 1.0),
            Edge::new(3, 0, 0.5),
            Edge::new(0, 2, 0.4),
            Edge::new(3, 4, -0.9),
        ],
        PairwiseCost::TruncatedLinear {
            lambda: 1.0,
            truncation: 1.5,
        },
    )
    .unwrap()
}

/// Checks Gibbs estimates against exact marginals. The standard error of each estimate is
/// taken from batch means (40 batches, which absorbs the chain's autocorrelation), but never
/// below the i.i.d. value `√(p(1−p)/n)`; the tolerance is 4 standard errors.
fn check_gibbs_against_exact(schedule: GibbsSchedule, tau: f64, seed: u64) {
    let mrf = tiny_model();
    let exact = marginals(&mrf, tau, &params(ExactMethod::Auto)).unwrap();
    let n = 40_000;
    let batches = 40;
    let p = GibbsParams::default()
        .tau(tau)
        .sweeps(n)
        .burn_in(500)
        .schedule(schedule)
        .check()
        .unwrap();
    let run = GibbsSampler::new(&mrf, p)
        .sample(None, &mut ChaCha8Rng::seed_from_u64(seed))
        .unwrap();
    assert_eq!(run.num_samples, n);
    let per_batch = n / batches;
    for s in 0..mrf.num_sites() {
        for a in 0..mrf.num_labels(s) {
            let want = exact.site(s)[a];
            let got = run.marginals.site(s)[a];
            let means: Vec<f64> = (0..batches)
                .map(|b| {
                    (b * per_batch..(b + 1) * per_batch)
                        .filter(|&k| run.sample(k).unwrap()[s] as usize == a)
                        .count() as f64
                        / per_batch as f64
                })
                .collect();
            let mean = means.iter().sum::<f64>() / batches as f64;
            let var =
                means.iter().map(|m| (m - mean) * (m - mean)).sum::<f64>() / (batches - 1) as f64;
            let se = (var / batches as f64)
                .sqrt()
                .max((want * (1.0 - want) / n as f64).sqrt());
            assert!(
                (got - want).abs() <= 4.0 * se,
                "{schedule:?} τ={tau}: P(x_{s} = {a}) ≈ {got}, exact {want}, 4 se = {}",
                4.0 * se
            );
        }
    }
}

#[test]
fn sequential_gibbs_matches_exact_marginals() {
    check_gibbs_against_exact(GibbsSchedule::Sequential, 1.0, 1);
    check_gibbs_against_exact(GibbsSchedule::Sequential, 0.4, 2);
}

#[test]
fn chromatic_gibbs_matches_exact_marginals() {
    check_gibbs_against_exact(GibbsSchedule::Chromatic, 1.0, 3);
    check_gibbs_against_exact(GibbsSchedule::Chromatic, 0.4, 4);
}

#[test]
fn chromatic_gibbs_is_identical_on_one_and_two_threads() {
    // A 40×40 grid: colour classes of 800 sites, split across threads.
    let w = 40u32;
    let mut edges = Vec::new();
    for y in 0..w {
        for x in 0..w {
            let p = y * w + x;
            if x + 1 < w {
                edges.push(Edge::new(p, p + 1, 1.0));
            }
            if y + 1 < w {
                edges.push(Edge::new(p, p + w, 0.7));
            }
        }
    }
    let n = (w * w) as usize;
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mrf = PairwiseMrf::uniform(
        n,
        4,
        (0..4 * n).map(|_| rng.random_range(-1.0..1.0)).collect(),
        edges,
        PairwiseCost::Potts { lambda: 0.8 },
    )
    .unwrap();
    let p = GibbsParams::default()
        .tau(0.9)
        .sweeps(20)
        .burn_in(3)
        .schedule(GibbsSchedule::Chromatic)
        .check()
        .unwrap();
    let run_on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sampler = GibbsSampler::new(&mrf, p.clone());
            assert_eq!(sampler.num_colours(), 2);
            sampler
                .sample(None, &mut ChaCha8Rng::seed_from_u64(123))
                .unwrap()
        })
    };
    let one = run_on(1);
    let two = run_on(2);
    assert_eq!(one.samples, two.samples);
    assert_eq!(one.last, two.last);
    assert_eq!(
        one.energies.iter().map(|e| e.to_bits()).collect::<Vec<_>>(),
        two.energies.iter().map(|e| e.to_bits()).collect::<Vec<_>>()
    );
    assert_ne!(one.last, vec![0; n], "the chain moved");
}

#[test]
fn one_sweep_function_samples_the_right_conditional() {
    // Two independent sites: one sweep draws each from softmax(−U/τ) exactly, so the
    // frequencies over many one-sweep runs from a fixed start match it.
    let mrf = PairwiseMrf::new(
        vec![3, 2],
        vec![0.0, 1.0, -0.5, 0.3, 0.0],
        vec![],
        PairwiseCost::Potts { lambda: 1.0 },
    )
    .unwrap();
    let tau = 0.7;
    let (_, exact) = brute_partition(&mrf, tau);
    let runs = 20_000;
    let mut counts = [[0usize; 3]; 2];
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    for _ in 0..runs {
        let mut x = vec![0, 0];
        gibbs_sweep(&mrf, &mut x, tau, &mut rng).unwrap();
        counts[0][x[0] as usize] += 1;
        counts[1][x[1] as usize] += 1;
    }
    for s in 0..2 {
        for a in 0..mrf.num_labels(s) {
            let p = exact[s][a];
            let got = counts[s][a] as f64 / runs as f64;
            assert!((got - p).abs() <= 4.0 * (p * (1.0 - p) / runs as f64).sqrt());
        }
    }
}
