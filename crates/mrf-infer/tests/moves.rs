//! α-expansion, α-β swap and the parallel component solver against brute force.
//!
//! Oracles: enumeration of all labellings (the optimum), of all 2ⁿ binary choices of one move
//! (the move optimum), and a direct scan of the move's edge terms (submodularity), all
//! computed from [`PairwiseMrf::energy`] / [`PairwiseMrf::pairwise`] alone.

use mrf_infer::{
    Edge, Expansion, FlowCapacity, InferError, Label, MinimizeParams, MoveParams, MoveStep,
    NonSubmodular, PairwiseCost, PairwiseMrf, SUBMODULARITY_TOLERANCE, Swap, Termination, minimize,
    minimize_components,
};
use proptest::prelude::*;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

// ---------------------------------------------------------------- random models

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Potts,
    TruncLinear,
    TruncQuadratic,
    Table,
    PerEdge,
}

const KINDS: [Kind; 5] = [
    Kind::Potts,
    Kind::TruncLinear,
    Kind::TruncQuadratic,
    Kind::Table,
    Kind::PerEdge,
];

#[derive(Debug, Clone, Copy)]
struct Spec {
    seed: u64,
    sites: usize,
    max_labels: u32,
    kind: Kind,
    /// Edge weights (and table entries) may be negative.
    negative: bool,
    /// Sites have between 1 and `max_labels` labels.
    varied_labels: bool,
    /// Every cost is an integer (exercises the integer capacities).
    integral: bool,
}

fn spec_strategy(max_sites: usize) -> impl Strategy<Value = Spec> {
    (
        any::<u64>(),
        2..=max_sites,
        2u32..=4,
        0..KINDS.len(),
        any::<bool>(),
        any::<bool>(),
        any::<bool>(),
    )
        .prop_map(
            |(seed, sites, max_labels, k, negative, varied_labels, integral)| Spec {
                seed,
                sites,
                max_labels,
                kind: KINDS[k],
                negative,
                varied_labels,
                integral,
            },
        )
}

fn build(spec: &Spec) -> PairwiseMrf {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let round = |v: f64| if spec.integral { v.round() } else { v };
    let n = spec.sites;
    let l = spec.max_labels;
    let mut counts: Vec<u32> = (0..n)
        .map(|_| {
            if spec.varied_labels {
                rng.random_range(1..=l)
            } else {
                l
            }
        })
        .collect();
    counts[0] = l;
    let unary: Vec<f64> = counts
        .iter()
        .flat_map(|&c| {
            (0..c)
                .map(|_| round(rng.random_range(0.0..10.0)))
                .collect::<Vec<_>>()
        })
        .collect();
    let m = rng.random_range(1..=2 * n);
    let edges: Vec<Edge> = (0..m)
        .map(|_| {
            let i = rng.random_range(0..n as u32);
            let mut j = rng.random_range(0..n as u32 - 1);
            if j >= i {
                j += 1;
            }
            let lo = if spec.negative { -2.0 } else { 0.2 };
            Edge::new(i, j, round(rng.random_range(lo..3.0)))
        })
        .collect();
    let lo = if spec.negative { -2.0 } else { 0.0 };
    let cost = match spec.kind {
        Kind::Potts => PairwiseCost::Potts {
            lambda: round(rng.random_range(0.5..4.0)),
        },
        Kind::TruncLinear => PairwiseCost::TruncatedLinear {
            lambda: round(rng.random_range(0.5..4.0)),
            truncation: [1.0, 2.0, f64::INFINITY][rng.random_range(0..3usize)],
        },
        Kind::TruncQuadratic => PairwiseCost::TruncatedQuadratic {
            lambda: round(rng.random_range(0.5..4.0)),
            truncation: [1.0, 4.0, f64::INFINITY][rng.random_range(0..3usize)],
        },
        Kind::Table => PairwiseCost::Table {
            labels: l as usize,
            values: (0..l * l)
                .map(|_| round(rng.random_range(lo..5.0)))
                .collect(),
        },
        Kind::PerEdge => {
            let mut offsets = vec![0];
            let mut values = Vec::new();
            for e in &edges {
                let size = counts[e.i as usize] * counts[e.j as usize];
                values.extend((0..size).map(|_| round(rng.random_range(lo..5.0))));
                offsets.push(values.len());
            }
            PairwiseCost::PerEdge { offsets, values }
        }
    };
    PairwiseMrf::new(counts, unary, edges, cost).expect("valid random model")
}

fn random_labels(mrf: &PairwiseMrf, seed: u64) -> Vec<Label> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xa5a5);
    (0..mrf.num_sites())
        .map(|p| rng.random_range(0..mrf.num_labels(p) as u32))
        .collect()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()))
}

// ---------------------------------------------------------------- brute-force oracles

/// Calls `f` on every labelling of the given per-site choices.
fn for_each_choice(
    choices: &[Vec<Label>],
    base: &[Label],
    sites: &[usize],
    f: &mut impl FnMut(&[Label]),
) {
    let mut x = base.to_vec();
    let mut idx = vec![0usize; sites.len()];
    loop {
        for (k, &p) in sites.iter().enumerate() {
            x[p] = choices[k][idx[k]];
        }
        f(&x);
        let mut k = 0;
        while k < sites.len() {
            idx[k] += 1;
            if idx[k] < choices[k].len() {
                break;
            }
            idx[k] = 0;
            k += 1;
        }
        if k == sites.len() {
            return;
        }
    }
}

/// Minimum energy over all labellings, and a minimiser.
fn brute_optimum(mrf: &PairwiseMrf) -> (f64, Vec<Label>) {
    let sites: Vec<usize> = (0..mrf.num_sites()).collect();
    let choices: Vec<Vec<Label>> = sites
        .iter()
        .map(|&p| (0..mrf.num_labels(p) as u32).collect())
        .collect();
    let mut best = (f64::INFINITY, Vec::new());
    for_each_choice(&choices, &vec![0; sites.len()], &sites, &mut |x| {
        let e = mrf.energy(x).unwrap();
        if e < best.0 {
            best = (e, x.to_vec());
        }
    });
    best
}

/// Sites that are variables of the expansion move of `alpha`.
fn expansion_variables(mrf: &PairwiseMrf, x: &[Label], alpha: Label) -> Vec<usize> {
    (0..mrf.num_sites())
        .filter(|&p| x[p] != alpha && (alpha as usize) < mrf.num_labels(p))
        .collect()
}

/// Sites that are variables of the swap move of `(alpha, beta)`.
fn swap_variables(mrf: &PairwiseMrf, x: &[Label], alpha: Label, beta: Label) -> Vec<usize> {
    (0..mrf.num_sites())
        .filter(|&p| {
            (x[p] == alpha || x[p] == beta) && (alpha.max(beta) as usize) < mrf.num_labels(p)
        })
        .collect()
}

/// Minimum energy over every labelling a move can reach: each variable picks one of two
/// labels, `two(p)`.
fn move_optimum(
    mrf: &PairwiseMrf,
    x: &[Label],
    vars: &[usize],
    two: impl Fn(usize) -> [Label; 2],
) -> f64 {
    let choices: Vec<Vec<Label>> = vars.iter().map(|&p| two(p).to_vec()).collect();
    let mut best = f64::INFINITY;
    for_each_choice(&choices, x, vars, &mut |y| {
        best = best.min(mrf.energy(y).unwrap())
    });
    best
}

/// The edges whose binary move term is non-submodular beyond the documented tolerance:
/// `B + C − A − D < −ε (|A| + |B| + |C| + |D|)`.
fn violating_edges(
    mrf: &PairwiseMrf,
    vars: &[usize],
    two: impl Fn(usize) -> [Label; 2],
) -> Vec<usize> {
    let mut is_var = vec![false; mrf.num_sites()];
    for &p in vars {
        is_var[p] = true;
    }
    let mut bad = Vec::new();
    for (e, edge) in mrf.edges().iter().enumerate() {
        let (i, j) = (edge.i as usize, edge.j as usize);
        if !(is_var[i] && is_var[j]) {
            continue;
        }
        let ([i0, i1], [j0, j1]) = (two(i), two(j));
        let a = mrf.pairwise(e, i0, j0);
        let b = mrf.pairwise(e, i0, j1);
        let c = mrf.pairwise(e, i1, j0);
        let d = mrf.pairwise(e, i1, j1);
        if b + c - a - d < -SUBMODULARITY_TOLERANCE * (a.abs() + b.abs() + c.abs() + d.abs()) {
            bad.push(e);
        }
    }
    bad
}

// ---------------------------------------------------------------- properties

fn check_expansion_move(mrf: &PairwiseMrf, x: &[Label], alpha: Label) -> Result<(), TestCaseError> {
    let vars = expansion_variables(mrf, x, alpha);
    let two = |p: usize| [x[p], alpha];
    let bad = violating_edges(mrf, &vars, two);
    let before = mrf.energy(x).unwrap();

    let mut y = x.to_vec();
    let truncated = Expansion::new(NonSubmodular::Truncate)
        .expand(mrf, &mut y, alpha)
        .unwrap();
    let after = mrf.energy(&y).unwrap();
    prop_assert!(
        after <= before + 1e-9 * (1.0 + before.abs()),
        "{after} > {before}"
    );
    prop_assert!(close(after - before, truncated.delta));
    // Only labels of variables may change, and only to α.
    for p in 0..x.len() {
        prop_assert!(y[p] == x[p] || (y[p] == alpha && vars.contains(&p)));
    }
    if bad.is_empty() {
        // Exact move: the cut reaches the best of all 2^n keep/switch choices.
        let best = move_optimum(mrf, x, &vars, two);
        prop_assert!(
            close(after, best),
            "move {alpha}: got {after}, optimum {best}"
        );
    }

    let mut z = x.to_vec();
    match Expansion::new(NonSubmodular::Error).expand(mrf, &mut z, alpha) {
        Ok(_) => {
            prop_assert!(
                bad.is_empty(),
                "accepted a move with non-submodular edges {bad:?}"
            );
            prop_assert_eq!(&z, &y);
        }
        Err(InferError::NotSubmodular {
            kind,
            label,
            edge,
            i,
            j,
            violation,
        }) => {
            prop_assert!(
                bad.contains(&edge),
                "edge {edge} reported, oracle says {bad:?}"
            );
            prop_assert_eq!(kind, "expansion");
            prop_assert_eq!(label, alpha as usize);
            let ed = mrf.edges()[edge];
            prop_assert_eq!((i, j), (ed.i as usize, ed.j as usize));
            prop_assert!(violation < 0.0);
            prop_assert_eq!(&z, x, "the labelling must be untouched on error");
        }
        Err(e) => return Err(TestCaseError::fail(format!("unexpected error {e}"))),
    }
    Ok(())
}

fn check_swap_move(
    mrf: &PairwiseMrf,
    x: &[Label],
    alpha: Label,
    beta: Label,
) -> Result<(), TestCaseError> {
    let vars = swap_variables(mrf, x, alpha, beta);
    let two = |_: usize| [alpha, beta];
    let bad = violating_edges(mrf, &vars, two);
    let before = mrf.energy(x).unwrap();

    let mut y = x.to_vec();
    Swap::new(NonSubmodular::Truncate)
        .swap(mrf, &mut y, alpha, beta)
        .unwrap();
    let after = mrf.energy(&y).unwrap();
    prop_assert!(
        after <= before + 1e-9 * (1.0 + before.abs()),
        "{after} > {before}"
    );
    for p in 0..x.len() {
        prop_assert!(y[p] == x[p] || vars.contains(&p));
    }
    if bad.is_empty() {
        let best = move_optimum(mrf, x, &vars, two);
        prop_assert!(
            close(after, best),
            "swap ({alpha}, {beta}): got {after}, optimum {best}"
        );
    }

    let mut z = x.to_vec();
    match Swap::new(NonSubmodular::Error).swap(mrf, &mut z, alpha, beta) {
        Ok(_) => {
            prop_assert!(
                bad.is_empty(),
                "accepted a swap with non-submodular edges {bad:?}"
            );
            prop_assert_eq!(&z, &y);
        }
        Err(InferError::NotSubmodular {
            kind, label, edge, ..
        }) => {
            prop_assert!(bad.contains(&edge));
            prop_assert_eq!(kind, "swap");
            prop_assert_eq!(label, alpha as usize);
            prop_assert_eq!(&z, x);
        }
        Err(e) => return Err(TestCaseError::fail(format!("unexpected error {e}"))),
    }
    Ok(())
}

/// The model's pairwise cost is a metric with non-negative weights (every expansion move is
/// submodular).
fn metric_spec(max_sites: usize) -> impl Strategy<Value = Spec> {
    spec_strategy(max_sites).prop_map(|mut s| {
        s.kind = if s.seed % 2 == 0 {
            Kind::Potts
        } else {
            Kind::TruncLinear
        };
        s.negative = false;
        s
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Every single expansion and swap move: never raises the energy, reaches the move's
    /// optimum when it is submodular, and under `Error` fails exactly when it is not.
    #[test]
    fn single_moves_against_enumeration(spec in spec_strategy(7), start in any::<u64>()) {
        let mrf = build(&spec);
        let x = random_labels(&mrf, start);
        let l = mrf.max_labels() as Label;
        for alpha in 0..l {
            check_expansion_move(&mrf, &x, alpha)?;
            for beta in alpha + 1..l {
                check_swap_move(&mrf, &x, alpha, beta)?;
            }
        }
    }

    /// Whole sweeps never raise the energy, whatever the model, policy or capacity type
    /// (sweeps driven directly, without the driver's safety net), and neither do runs.
    #[test]
    fn sweeps_never_raise_the_energy(spec in spec_strategy(8), start in any::<u64>(), shuffle in any::<bool>()) {
        let mrf = build(&spec);
        let x0 = random_labels(&mrf, start);
        let e0 = mrf.energy(&x0).unwrap();
        let mut order: Vec<Label> = (0..mrf.max_labels() as Label).collect();
        if shuffle {
            order.reverse();
            let r = (start % order.len() as u64) as usize;
            order.rotate_left(r);
        }
        let params = MinimizeParams::default().max_sweeps(20).check().unwrap();
        for policy in [NonSubmodular::Truncate, NonSubmodular::Error] {
            for capacity in [FlowCapacity::Auto, FlowCapacity::Float, FlowCapacity::Int64] {
                let mp = MoveParams::default().non_submodular(policy).capacity(capacity);
                let steps: [Box<dyn MoveStep>; 2] = [Box::new(Expansion::with_params(mp)), Box::new(Swap::with_params(mp))];
                for mut step in steps {
                    let mut x = x0.clone();
                    let mut e = e0;
                    for _ in 0..4 {
                        let before = x.clone();
                        match step.sweep(&mrf, &mut x, &order) {
                            Ok(()) => {
                                let e1 = mrf.energy(&x).unwrap();
                                prop_assert!(e1 <= e + 1e-9 * (1.0 + e.abs()), "{} sweep: {e} → {e1}", step.name());
                                e = e1;
                            }
                            Err(InferError::NotSubmodular { .. }) => {
                                prop_assert_eq!(policy, NonSubmodular::Error);
                                // Moves before the failing one may have been applied; they
                                // too must not have raised the energy.
                                prop_assert!(mrf.energy(&x).unwrap() <= mrf.energy(&before).unwrap() + 1e-9 * (1.0 + e.abs()));
                                break;
                            }
                            Err(err) => return Err(TestCaseError::fail(format!("unexpected error {err}"))),
                        }
                    }
                    match minimize(&mrf, step.as_mut(), Some(&x0), &params, &mut ()) {
                        Ok(sol) => {
                            prop_assert!(close(sol.energy, mrf.energy(&sol.labels).unwrap()));
                            prop_assert!(sol.energy <= e0 + 1e-9 * (1.0 + e0.abs()));
                        }
                        Err(InferError::NotSubmodular { .. }) => prop_assert_eq!(policy, NonSubmodular::Error),
                        Err(err) => return Err(TestCaseError::fail(format!("unexpected error {err}"))),
                    }
                }
            }
        }
    }

    /// On integer models the integer and float capacities are exact, so they take the same
    /// moves and end at the same labelling.
    #[test]
    fn integer_and_float_capacities_agree(mut spec in metric_spec(8), start in any::<u64>()) {
        spec.integral = true;
        let mrf = build(&spec);
        let x = random_labels(&mrf, start);
        let params = MinimizeParams::default().check().unwrap();
        let run = |capacity| {
            let mut step = Expansion::with_params(MoveParams::default().capacity(capacity));
            minimize(&mrf, &mut step, Some(&x), &params, &mut ()).unwrap()
        };
        let f = run(FlowCapacity::Float);
        prop_assert_eq!(&run(FlowCapacity::Auto), &f);
        prop_assert_eq!(&run(FlowCapacity::Int64), &f);
    }

    /// Flow recycling is exact on integer costs: the recycled sweeps take the same moves as
    /// fresh graphs, and one `Expansion` reused across different models, labellings and
    /// budgets behaves like a fresh one each time.
    #[test]
    fn recycling_matches_fresh_graphs(mut a in spec_strategy(8), mut b in spec_strategy(8), start in any::<u64>()) {
        a.integral = true;
        b.integral = true;
        b.sites = a.sites;
        b.max_labels = a.max_labels;
        let (ma, mb) = (build(&a), build(&b));
        let params = MinimizeParams::default().max_sweeps(30).check().unwrap();
        let fresh = |m: &PairwiseMrf, x: &[Label]| {
            let mut step = Expansion::with_params(MoveParams::default().recycle_budget(0));
            minimize(m, &mut step, Some(x), &params, &mut ())
        };
        let mut shared = Expansion::new(NonSubmodular::Truncate);
        let xa = random_labels(&ma, start);
        let xb = random_labels(&mb, start ^ 1);
        for (m, x) in [(&ma, &xa), (&mb, &xb), (&ma, &xa), (&ma, &xb), (&mb, &xb)] {
            if m.check_labels(x).is_err() {
                continue;
            }
            let want = fresh(m, x).unwrap();
            let got = minimize(m, &mut shared, Some(x), &params, &mut ()).unwrap();
            prop_assert_eq!(&got, &want);
        }
        // Under `Error`, the same move fails (moves before it are the same).
        let strict = |budget| {
            let mut step = Expansion::with_params(
                MoveParams::default().non_submodular(NonSubmodular::Error).recycle_budget(budget),
            );
            minimize(&mb, &mut step, Some(&xb), &params, &mut ())
        };
        match (strict(0), strict(1 << 30)) {
            (Ok(x), Ok(y)) => prop_assert_eq!(x, y),
            (
                Err(InferError::NotSubmodular { label: l0, kind: k0, .. }),
                Err(InferError::NotSubmodular { label: l1, kind: k1, .. }),
            ) => prop_assert_eq!((l0, k0), (l1, k1)),
            (x, y) => return Err(TestCaseError::fail(format!("fresh {x:?} vs recycled {y:?}"))),
        }
        // A budget that keeps only some graphs.
        let mut tight = Expansion::with_params(MoveParams::default().recycle_budget(1));
        prop_assert_eq!(minimize(&ma, &mut tight, Some(&xa), &params, &mut ()).unwrap(), fresh(&ma, &xa).unwrap());
    }

    /// BVZ 2001, Thm. 6.1: with a metric `c`, non-negative weights and unaries, the
    /// expansion fixed point x̂ satisfies `E(x̂) ≤ E_data(x*) + 2c·E_smooth(x*) ≤ 2c·E(x*)`,
    /// `c = max_{a≠b} c(a,b) / min_{a≠b} c(a,b)` (1 for Potts, `min(L−1, T)` for truncated
    /// linear with integer T).
    #[test]
    fn expansion_within_2c_of_the_optimum(spec in metric_spec(8), start in any::<u64>()) {
        let mrf = build(&spec);
        let (opt, x_star) = brute_optimum(&mrf);
        let params = MinimizeParams::default().check().unwrap();
        let x0 = random_labels(&mrf, start);
        let sol = minimize(&mrf, &mut Expansion::new(NonSubmodular::Error), Some(&x0), &params, &mut ()).unwrap();
        prop_assert_eq!(sol.termination, Termination::Converged);
        let c = match *mrf.cost() {
            PairwiseCost::Potts { .. } => 1.0,
            PairwiseCost::TruncatedLinear { truncation, .. } => truncation.min(mrf.max_labels() as f64 - 1.0),
            _ => unreachable!(),
        };
        let data: f64 = (0..mrf.num_sites()).map(|p| mrf.unary(p)[x_star[p] as usize]).sum();
        let smooth = opt - data;
        prop_assert!(sol.energy >= opt - 1e-9);
        prop_assert!(sol.energy <= data + 2.0 * c * smooth + 1e-9, "{} vs bound {}", sol.energy, data + 2.0 * c * smooth);
        prop_assert!(sol.energy <= 2.0 * c * opt + 1e-9);
    }

    /// A converged expansion labelling is a local optimum: no expansion move (enumerated)
    /// lowers its energy. Likewise for swap with swap moves.
    #[test]
    fn converged_labellings_are_local_optima(spec in metric_spec(7), start in any::<u64>()) {
        let mrf = build(&spec);
        let x0 = random_labels(&mrf, start);
        let params = MinimizeParams::default().check().unwrap();
        let l = mrf.max_labels() as Label;

        let ex = minimize(&mrf, &mut Expansion::new(NonSubmodular::Error), Some(&x0), &params, &mut ()).unwrap();
        prop_assert_eq!(ex.termination, Termination::Converged);
        for alpha in 0..l {
            let vars = expansion_variables(&mrf, &ex.labels, alpha);
            let best = move_optimum(&mrf, &ex.labels, &vars, |p| [ex.labels[p], alpha]);
            prop_assert!(best >= ex.energy - 1e-9 * (1.0 + ex.energy.abs()), "α = {alpha} lowers {} to {best}", ex.energy);
        }

        let sw = minimize(&mrf, &mut Swap::new(NonSubmodular::Error), Some(&x0), &params, &mut ()).unwrap();
        prop_assert_eq!(sw.termination, Termination::Converged);
        for alpha in 0..l {
            for beta in alpha + 1..l {
                let vars = swap_variables(&mrf, &sw.labels, alpha, beta);
                let best = move_optimum(&mrf, &sw.labels, &vars, |_| [alpha, beta]);
                prop_assert!(best >= sw.energy - 1e-9 * (1.0 + sw.energy.abs()));
            }
        }
    }
}

// ---------------------------------------------------------------- components

/// Merges several models into one whose components they are. Sites and edges of the parts
/// are riffled together at random, keeping each part's own order, so each component of the
/// union, extracted in increasing site order, is exactly its part.
fn riffle(parts: &[PairwiseMrf], seed: u64) -> (PairwiseMrf, Vec<Vec<usize>>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let total: usize = parts.iter().map(|m| m.num_sites()).sum();
    let mut next = vec![0usize; parts.len()];
    let mut global: Vec<Vec<usize>> = parts
        .iter()
        .map(|m| Vec::with_capacity(m.num_sites()))
        .collect();
    let mut counts = Vec::with_capacity(total);
    let mut unary = Vec::new();
    for g in 0..total {
        let open: Vec<usize> = (0..parts.len())
            .filter(|&c| next[c] < parts[c].num_sites())
            .collect();
        let c = open[rng.random_range(0..open.len())];
        let p = next[c];
        next[c] += 1;
        global[c].push(g);
        counts.push(parts[c].num_labels(p) as u32);
        unary.extend_from_slice(parts[c].unary(p));
    }
    let mut next_edge = vec![0usize; parts.len()];
    let total_edges: usize = parts.iter().map(|m| m.edges().len()).sum();
    let mut edges = Vec::with_capacity(total_edges);
    let mut offsets = vec![0usize];
    let mut values = Vec::new();
    for _ in 0..total_edges {
        let open: Vec<usize> = (0..parts.len())
            .filter(|&c| next_edge[c] < parts[c].edges().len())
            .collect();
        let c = open[rng.random_range(0..open.len())];
        let e = next_edge[c];
        next_edge[c] += 1;
        let ed = parts[c].edges()[e];
        edges.push(Edge::new(
            global[c][ed.i as usize] as u32,
            global[c][ed.j as usize] as u32,
            ed.weight,
        ));
        if let PairwiseCost::PerEdge {
            offsets: o,
            values: v,
        } = parts[c].cost()
        {
            values.extend_from_slice(&v[o[e]..o[e + 1]]);
            offsets.push(values.len());
        }
    }
    let cost = match parts[0].cost() {
        PairwiseCost::PerEdge { .. } => PairwiseCost::PerEdge { offsets, values },
        shared => shared.clone(),
    };
    (
        PairwiseMrf::new(counts, unary, edges, cost).unwrap(),
        global,
    )
}

/// A connected random model: a random spanning tree plus extra edges.
fn connected_part(spec: &Spec, shared: &PairwiseCost) -> PairwiseMrf {
    let mut m = build(spec);
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ 0x77);
    let n = m.num_sites();
    let mut edges: Vec<Edge> = (1..n as u32)
        .map(|j| {
            Edge::new(
                rng.random_range(0..j),
                j,
                rng.random_range(0.2..3.0f64).round(),
            )
        })
        .collect();
    edges.extend_from_slice(m.edges());
    let counts = m.label_counts().to_vec();
    let unary = m.unary_all().to_vec();
    m = PairwiseMrf::new(counts, unary, edges, shared.clone()).unwrap();
    m
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// The parallel component solve equals solving each component on its own, and does not
    /// depend on the number of threads.
    #[test]
    fn components_match_separate_solves(seed in any::<u64>(), parts in 2usize..6, use_swap in any::<bool>()) {
        let shared = if seed % 3 == 0 {
            PairwiseCost::TruncatedLinear { lambda: 2.0, truncation: 2.0 }
        } else {
            PairwiseCost::Potts { lambda: 3.0 }
        };
        let models: Vec<PairwiseMrf> = (0..parts)
            .map(|c| {
                let spec = Spec {
                    seed: seed.wrapping_add(c as u64 * 7919),
                    sites: 2 + (seed as usize + 3 * c) % 8,
                    max_labels: 4,
                    kind: Kind::Potts,
                    negative: false,
                    varied_labels: c % 2 == 1,
                    integral: true,
                };
                connected_part(&spec, &shared)
            })
            .collect::<Vec<_>>();
        let mut models = models;
        if seed % 2 == 0 {
            // An isolated site is a component of its own.
            models.push(PairwiseMrf::uniform(1, 4, vec![3.0, 1.0, 2.0, 0.0], vec![], shared.clone()).unwrap());
        }
        let (union, global) = riffle(&models, seed);
        let init = random_labels(&union, seed);
        let params = MinimizeParams::default().check().unwrap();
        let solve = |m: &PairwiseMrf, x: &[Label]| {
            if use_swap {
                minimize(m, &mut Swap::new(NonSubmodular::Error), Some(x), &params, &mut ()).unwrap()
            } else {
                minimize(m, &mut Expansion::new(NonSubmodular::Error), Some(x), &params, &mut ()).unwrap()
            }
        };
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                if use_swap {
                    minimize_components(&union, || Swap::new(NonSubmodular::Error), Some(&init), &params)
                } else {
                    minimize_components(&union, || Expansion::new(NonSubmodular::Error), Some(&init), &params)
                }
                .unwrap()
            })
        };
        let one = run(1);
        prop_assert_eq!(&run(2), &one);

        let mut sweeps = 0;
        for (m, sites) in models.iter().zip(&global) {
            let x: Vec<Label> = sites.iter().map(|&g| init[g]).collect();
            let sol = solve(m, &x);
            sweeps = sweeps.max(sol.sweeps);
            for (k, &g) in sites.iter().enumerate() {
                prop_assert_eq!(one.labels[g], sol.labels[k]);
            }
        }
        prop_assert_eq!(one.sweeps, sweeps);
        prop_assert_eq!(one.energy, union.energy(&one.labels).unwrap());
        prop_assert_eq!(one.trace.len(), sweeps + 1);
        prop_assert!(close(one.trace[0], union.energy(&init).unwrap()));
        prop_assert!(close(*one.trace.last().unwrap(), one.energy));
    }
}

#[test]
fn single_component_is_solved_directly() {
    let spec = Spec {
        seed: 5,
        sites: 8,
        max_labels: 3,
        kind: Kind::Potts,
        negative: false,
        varied_labels: false,
        integral: true,
    };
    let m = connected_part(&spec, &PairwiseCost::Potts { lambda: 2.0 });
    let params = MinimizeParams::default().check().unwrap();
    let whole = minimize(
        &m,
        &mut Expansion::new(NonSubmodular::Error),
        None,
        &params,
        &mut (),
    )
    .unwrap();
    let split =
        minimize_components(&m, || Expansion::new(NonSubmodular::Error), None, &params).unwrap();
    assert_eq!(split, whole);
}

#[test]
fn non_submodular_run_errors_under_error_policy() {
    // A frustrated triangle with negative Potts weights: the first expansion move from all-0
    // has every edge non-submodular.
    let mrf = PairwiseMrf::uniform(
        3,
        2,
        vec![0.0, 0.1, 0.0, 0.1, 0.0, 0.1],
        vec![
            Edge::new(0, 1, -1.0),
            Edge::new(1, 2, -1.0),
            Edge::new(0, 2, -1.0),
        ],
        PairwiseCost::Potts { lambda: 1.0 },
    )
    .unwrap();
    let params = MinimizeParams::default().check().unwrap();
    let err = minimize(
        &mrf,
        &mut Expansion::new(NonSubmodular::Error),
        None,
        &params,
        &mut (),
    )
    .unwrap_err();
    assert!(matches!(
        err,
        InferError::NotSubmodular {
            kind: "expansion",
            label: 1,
            edge: 0,
            i: 0,
            j: 1,
            ..
        }
    ));
    let sol = minimize(
        &mrf,
        &mut Expansion::new(NonSubmodular::Truncate),
        None,
        &params,
        &mut (),
    )
    .unwrap();
    // All-0 costs 0; any labelling with both labels has two cut edges (−2) plus ≤ 0.2 unary.
    assert!(sol.energy <= 0.0);
    let (opt, _) = brute_optimum(&mrf);
    assert!(sol.energy >= opt);
}
