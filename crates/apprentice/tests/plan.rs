//! Algorithm 2: MAP against exhaustive search, the λ = μ = 0 limit, the Gibbs variant, speed.

use std::time::Instant;

use apprentice::{
    AlMrf, AlMrfParams, ExpertLabels, Layer, LayeredMdp, map_labelling, sample_labelling,
};
use mrf_graph::Graph;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

use crate::almrf::{labellings, random_layered};

fn all_nodes(mdp: &LayeredMdp, t: usize) -> Vec<u32> {
    (0..mdp.layer(t).num_states() as u32).collect()
}

#[test]
fn each_planned_layer_is_the_exhaustive_map_given_the_next() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let params = AlMrfParams::al_mrf().check().unwrap();
    for trial in 0..12 {
        let mdp = random_layered(&mut rng, &[4, 5, 4], 3, 2, 0.9, 0.6);
        let w = vec![
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(0.0..2.0),
            rng.random_range(0.0..2.0),
        ];
        let model = AlMrf::from_weights(2, &params, w).unwrap();
        let plan = model.plan(&mdp).unwrap();
        mdp.check_policy(&plan.policy).unwrap();
        for t in 0..mdp.horizon() {
            let step = model
                .step_mrf(&mdp, t, Some(&plan.policy[t + 1..]), &all_nodes(&mdp, t))
                .unwrap();
            let best = labellings(&mdp.layer(t).label_counts())
                .iter()
                .map(|x| step.score(model.weights(), x))
                .fold(f64::NEG_INFINITY, f64::max);
            let got = step.score(model.weights(), &plan.policy[t]);
            assert!(
                (got - best).abs() < 1e-9,
                "trial {trial} layer {t}: planned score {got}, best {best}"
            );
            assert!((plan.energy[t] + got).abs() < 1e-9);
            // Q rows: the hard Q under the planned π′ (the crate's policy_q on θ's rewards).
            let q = mdp
                .policy_q(&mdp.rewards(model.theta()).unwrap(), &plan.policy)
                .unwrap();
            for (a, b) in plan.q[t].iter().zip(&q[t]) {
                assert!((a - b).abs() < 1e-10);
            }
        }
    }
}

#[test]
fn without_pairwise_terms_the_plan_is_backward_induction() {
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let params = AlMrfParams::al_mrf().check().unwrap();
    for _ in 0..10 {
        let mdp = random_layered(&mut rng, &[6, 8, 7, 5], 4, 3, 0.95, 0.5);
        let theta = vec![
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ];
        let mut w = theta.clone();
        w.extend([0.0, 0.0]);
        let model = AlMrf::from_weights(3, &params, w).unwrap();
        let plan = model.plan(&mdp).unwrap();
        let (pi, q) = mdp.optimal_policy(&mdp.rewards(&theta).unwrap()).unwrap();
        assert_eq!(plan.policy, pi);
        for (a, b) in plan.q.iter().flatten().zip(q.iter().flatten()) {
            assert!((a - b).abs() < 1e-10);
        }
        // And the λ switch off gives the same plan whatever λ would have been.
        let no_lambda =
            AlMrf::from_weights(3, &AlMrfParams::no_lambda().check().unwrap(), theta.clone())
                .unwrap();
        assert_eq!(no_lambda.plan(&mdp).unwrap().policy, pi);
    }
}

#[test]
fn clamped_map_is_the_exhaustive_conditional_map() {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let params = AlMrfParams::al_mrf().check().unwrap();
    for _ in 0..10 {
        let mdp = random_layered(&mut rng, &[6, 4], 3, 2, 0.9, 0.6);
        let model = AlMrf::from_weights(2, &params, vec![0.5, -1.0, 1.5, 0.8]).unwrap();
        let next = crate::almrf::random_policy(&mut rng, &mdp, 1);
        let step = model
            .step_mrf(&mdp, 0, Some(&next), &all_nodes(&mdp, 0))
            .unwrap();
        let pm = step.to_pairwise_mrf(model.weights()).unwrap();
        let l = mdp.layer(0);
        let fixed: Vec<Option<u32>> = (0..l.num_states())
            .map(|s| {
                (rng.random::<f64>() < 0.4).then(|| rng.random_range(0..l.num_labels(s) as u32))
            })
            .collect();
        let (x, e) = map_labelling(&pm, Some(&fixed)).unwrap();
        for (s, f) in fixed.iter().enumerate() {
            if let Some(a) = f {
                assert_eq!(x[s], *a);
            }
        }
        let best = labellings(&l.label_counts())
            .into_iter()
            .filter(|y| fixed.iter().zip(y).all(|(f, a)| f.is_none_or(|f| f == *a)))
            .map(|y| pm.energy(&y).unwrap())
            .fold(f64::INFINITY, f64::min);
        assert!((e - best).abs() < 1e-9, "{e} vs {best}");
        assert!((pm.energy(&x).unwrap() - e).abs() < 1e-12);
    }
    let mdp = random_layered(&mut rng, &[3, 2], 2, 2, 0.9, 0.6);
    let model = AlMrf::from_weights(2, &params, vec![0.5, -1.0, 1.5, 0.8]).unwrap();
    let next = crate::almrf::random_policy(&mut rng, &mdp, 1);
    let pm = model
        .step_mrf(&mdp, 0, Some(&next), &all_nodes(&mdp, 0))
        .unwrap()
        .to_pairwise_mrf(model.weights())
        .unwrap();
    assert!(map_labelling(&pm, Some(&[None, None])).is_err());
    assert!(map_labelling(&pm, Some(&[Some(7), None, None])).is_err());
    // Clamped planning keeps the labels it is given.
    let labels = ExpertLabels {
        labels: vec![vec![Some(1), None, None], vec![None, Some(0)]],
    };
    let plan = model.plan_clamped(&mdp, Some(&labels)).unwrap();
    assert_eq!(plan.policy[0][0], 1);
    assert_eq!(plan.policy[1][1], 0);
}

#[test]
fn gibbs_plans_draw_each_layer_from_its_distribution() {
    // Two layers: the last (4 states) is drawn first, then the first given it. The empirical
    // frequency of each (layer-0 labelling restricted to one state, last layer's labelling)
    // approaches the exact joint of the two steps.
    let mut rng = ChaCha8Rng::seed_from_u64(24);
    let mdp = random_layered(&mut rng, &[3, 4], 2, 2, 0.9, 0.9);
    let params = AlMrfParams::al_mrf().check().unwrap();
    let model = AlMrf::from_weights(2, &params, vec![0.6, -0.4, 0.9, 0.7]).unwrap();
    let last = model.step_mrf(&mdp, 1, None, &all_nodes(&mdp, 1)).unwrap();
    assert!(last.num_edges() > 0);
    let xs1 = labellings(&mdp.layer(1).label_counts());
    let xs0 = labellings(&mdp.layer(0).label_counts());
    // Exact joint P(π_0, π_1) = P(π_1) P(π_0 | π_1).
    let softmax = |s: Vec<f64>| {
        let m = s.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let e: Vec<f64> = s.iter().map(|v| (v - m).exp()).collect();
        let z: f64 = e.iter().sum();
        e.into_iter().map(|v| v / z).collect::<Vec<f64>>()
    };
    let p1 = softmax(xs1.iter().map(|x| last.score(model.weights(), x)).collect());
    let mut exact = vec![0.0; xs0.len() * xs1.len()];
    for (k1, x1) in xs1.iter().enumerate() {
        let step0 = model
            .step_mrf(&mdp, 0, Some(std::slice::from_ref(x1)), &all_nodes(&mdp, 0))
            .unwrap();
        let p0 = softmax(
            xs0.iter()
                .map(|x| step0.score(model.weights(), x))
                .collect(),
        );
        for (k0, p) in p0.iter().enumerate() {
            exact[k0 * xs1.len() + k1] = p1[k1] * p;
        }
    }
    let draws = 20_000;
    let mut counts = vec![0usize; exact.len()];
    for _ in 0..draws {
        let plan = model.sample_plan(&mdp, 8, &mut rng).unwrap();
        let k0 = xs0.iter().position(|x| *x == plan.policy[0]).unwrap();
        let k1 = xs1.iter().position(|x| *x == plan.policy[1]).unwrap();
        counts[k0 * xs1.len() + k1] += 1;
    }
    let tv: f64 = counts
        .iter()
        .zip(&exact)
        .map(|(&c, &p)| (c as f64 / draws as f64 - p).abs())
        .sum::<f64>()
        / 2.0;
    // Sampling noise alone: E[TV] ≈ Σ sqrt(p(1−p)/n)/2·sqrt(2/π) ≲ 0.04 for ≤ 64 cells.
    assert!(tv < 0.05, "total variation {tv}");
    // Without sweeps the draw is from the unary conditionals alone: a different distribution.
    let mut counts0 = vec![0usize; xs1.len()];
    for _ in 0..draws {
        let pm = last.to_pairwise_mrf(model.weights()).unwrap();
        let (x, _) = sample_labelling(&pm, 0, &mut rng).unwrap();
        counts0[xs1.iter().position(|y| *y == x).unwrap()] += 1;
    }
    let tv0: f64 = counts0
        .iter()
        .zip(&p1)
        .map(|(&c, &p)| (c as f64 / draws as f64 - p).abs())
        .sum::<f64>()
        / 2.0;
    assert!(tv0 > 0.05, "the pairwise terms should matter here: {tv0}");
}

/// A model with one chain-plus-chords component over `big` binary sites (tables from
/// `table(rng)`) and, if `small`, a separate triangle of 3-label sites with random tables.
fn two_part_model(
    rng: &mut ChaCha8Rng,
    big: usize,
    small: bool,
    attractive: bool,
) -> mrf_infer::PairwiseMrf {
    let mut counts = vec![2u32; big];
    if small {
        counts.extend([3, 3, 3]);
    }
    let unary: Vec<f64> = counts
        .iter()
        .flat_map(|&l| {
            (0..l)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect::<Vec<_>>()
        })
        .collect();
    let mut pairs: Vec<(u32, u32)> = (0..big as u32 - 1).map(|i| (i, i + 1)).collect();
    for i in 0..big as u32 {
        let j = rng.random_range(0..big as u32);
        if j > i + 1 && !pairs.contains(&(i, j)) {
            pairs.push((i, j));
        }
    }
    if small {
        let b = big as u32;
        pairs.extend([(b, b + 1), (b + 1, b + 2), (b, b + 2)]);
    }
    let mut edges = Vec::new();
    let mut offsets = vec![0usize];
    let mut values = Vec::new();
    for &(i, j) in &pairs {
        let (li, lj) = (counts[i as usize], counts[j as usize]);
        let k = rng.random_range(0.2..1.5);
        for a in 0..li {
            for b in 0..lj {
                values.push(if attractive {
                    // Potts with a positive coupling: −k on agreement (energy form).
                    if a == b { -k } else { 0.0 }
                } else {
                    rng.random_range(-1.0..1.0)
                });
            }
        }
        offsets.push(values.len());
        edges.push(mrf_infer::Edge::new(i, j, 1.0));
    }
    mrf_infer::PairwiseMrf::new(
        counts,
        unary,
        edges,
        mrf_infer::PairwiseCost::PerEdge { offsets, values },
    )
    .unwrap()
}

// The 14-site component is above the exact limit, so α-expansion solves it.
const _: () = assert!(1u64 << 14 > apprentice::EXACT_MAP_LABELLINGS);

#[test]
fn large_binary_attractive_components_are_solved_exactly_by_expansion() {
    // 2^14 labellings: above the exact limit, so α-expansion runs; binary Potts with positive
    // couplings is submodular, so one expansion is a global minimum.
    let mut rng = ChaCha8Rng::seed_from_u64(25);
    for _ in 0..3 {
        let mrf = two_part_model(&mut rng, 14, false, true);
        assert_eq!(mrf_infer::site_components(&mrf).unwrap().0, 1);
        let (x, e) = map_labelling(&mrf, None).unwrap();
        let best = labellings(mrf.label_counts())
            .iter()
            .map(|y| mrf.energy(y).unwrap())
            .fold(f64::INFINITY, f64::min);
        assert!((e - best).abs() < 1e-9, "{e} vs {best}");
        assert!((mrf.energy(&x).unwrap() - e).abs() < 1e-12);
    }
}

#[test]
fn mixed_models_are_exact_on_small_components_and_never_worse_than_greedy() {
    let mut rng = ChaCha8Rng::seed_from_u64(26);
    for _ in 0..5 {
        // Non-submodular tables on the large component.
        let mrf = two_part_model(&mut rng, 14, true, false);
        let (x, e) = map_labelling(&mrf, None).unwrap();
        let greedy = apprentice::unary_argmin(&mrf);
        assert!(e <= mrf.energy(&greedy).unwrap() + 1e-12);
        // The small component (sites 14..17) is at its exact minimum given the rest.
        for y in labellings(&[3, 3, 3]) {
            let mut z = x.clone();
            z[14..].copy_from_slice(&y);
            assert!(mrf.energy(&z).unwrap() >= e - 1e-12);
        }
    }
}

/// A grasp-sized layered MDP: one start state choosing among `P` points (or restart), `P`
/// points × (`O` orientations + restart) on a lattice graph with diagonals (≈ k-NN, k = 6–8),
/// `P·O` (point, orientation) pairs × {close, restart} on the product graph.
fn grasp_sized(p_side: (usize, usize), o: usize, d: usize, seed: u64) -> LayeredMdp {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (wx, wy) = p_side;
    let p = wx * wy;
    let feat = |rng: &mut ChaCha8Rng, rows: usize| -> Vec<f64> {
        (0..rows * d).map(|_| rng.random_range(-1.0..1.0)).collect()
    };
    // Layer 0.
    let l0 = Layer::new(
        &[p as u32 + 1],
        d,
        feat(&mut rng, p + 1),
        (0..=p)
            .map(|a| if a < p { vec![(a as u32, 1.0)] } else { vec![] })
            .collect(),
        Graph::empty(1).unwrap(),
    )
    .unwrap();
    // Layer 1: the point lattice.
    let mut edges = Vec::new();
    for y in 0..wy {
        for x in 0..wx {
            let i = (y * wx + x) as u32;
            for (dx, dy) in [(1isize, 0isize), (0, 1), (1, 1), (-1, 1)] {
                let (x2, y2) = (x as isize + dx, y as isize + dy);
                if x2 >= 0 && (x2 as usize) < wx && (y2 as usize) < wy {
                    let j = (y2 as usize * wx + x2 as usize) as u32;
                    edges.push((i, j, rng.random_range(0.3..1.0)));
                }
            }
        }
    }
    let g1 = Graph::from_edges(p, &edges).unwrap();
    let l1 = Layer::new(
        &vec![o as u32 + 1; p],
        d,
        feat(&mut rng, p * (o + 1)),
        (0..p)
            .flat_map(|s| {
                (0..=o).map(move |a| {
                    if a < o {
                        vec![((s * o + a) as u32, 1.0)]
                    } else {
                        vec![]
                    }
                })
            })
            .collect(),
        g1,
    )
    .unwrap();
    // Layer 2: the product graph (p, o) ~ (p′, o), (p, o) ~ (p, o ± 1).
    let mut e2 = Vec::new();
    for &(i, j, k) in &edges {
        for a in 0..o {
            e2.push((i * o as u32 + a as u32, j * o as u32 + a as u32, k));
        }
    }
    for s in 0..p {
        for a in 0..o {
            let b = (a + 1) % o;
            if b != a && !(o == 2 && a == 1) {
                e2.push(((s * o + a) as u32, (s * o + b) as u32, 1.0));
            }
        }
    }
    let g2 = Graph::from_edges(p * o, &e2).unwrap();
    let l2 = Layer::new(
        &vec![2; p * o],
        d,
        feat(&mut rng, p * o * 2),
        vec![vec![]; p * o * 2],
        g2,
    )
    .unwrap();
    LayeredMdp::new(d, 1.0, vec![l0, l1, l2], vec![1.0]).unwrap()
}

#[test]
fn plans_a_small_grasp_shaped_problem() {
    // Structure check of the timing problem at a small size: every layer is planned, the
    // start state picks a point, and the plan is a valid policy.
    let mdp = grasp_sized((6, 5), 4, 5, 1);
    let params = AlMrfParams::al_mrf().check().unwrap();
    let model = AlMrf::from_weights(5, &params, vec![0.3, -0.2, 0.5, 0.1, -0.4, 0.8, 0.6]).unwrap();
    let plan = model.plan(&mdp).unwrap();
    mdp.check_policy(&plan.policy).unwrap();
    assert_eq!(plan.q[0].len(), 31);
    // The start state's MAP is the argmax of its Q row plus its μ unary (singleton layer).
    let step0 = model
        .step_mrf(&mdp, 0, Some(&plan.policy[1..]), &[0])
        .unwrap();
    let best = (0..31)
        .max_by(|&a, &b| {
            let sa = step0.score(model.weights(), &[a]);
            let sb = step0.score(model.weights(), &[b]);
            sa.total_cmp(&sb).then(b.cmp(&a))
        })
        .unwrap();
    assert_eq!(plan.policy[0][0], best);
}

/// Planning time at the grasp's size (≈ 2,000 points × 9 labels, ≈ 16,000 × 2). Run with
/// `cargo test --release -p apprentice --test integration plan::planning_time -- --ignored --nocapture`.
#[test]
#[ignore]
fn planning_time_at_grasp_size() {
    let mdp = grasp_sized((50, 40), 8, 60, 2);
    let params = AlMrfParams::al_mrf().check().unwrap();
    let mut w: Vec<f64> = (0..60).map(|k| ((k as f64) * 0.37).sin()).collect();
    w.extend([0.8, 0.5]);
    let model = AlMrf::from_weights(60, &params, w).unwrap();
    let _ = model.plan(&mdp).unwrap();
    let runs = 5;
    let start = Instant::now();
    for _ in 0..runs {
        let plan = model.plan(&mdp).unwrap();
        assert_eq!(plan.policy[2].len(), 16_000);
    }
    let per = start.elapsed().as_secs_f64() / runs as f64;
    eprintln!(
        "plan: {} + {} × 9 + {} × 2 states, {:.3} s per plan ({} threads)",
        1,
        mdp.layer(1).num_states(),
        mdp.layer(2).num_states(),
        per,
        rayon::current_num_threads()
    );
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let start = Instant::now();
    let _ = model.sample_plan(&mdp, 10, &mut rng).unwrap();
    eprintln!(
        "sample_plan (10 sweeps): {:.3} s",
        start.elapsed().as_secs_f64()
    );
    assert!(per < 1.0, "{per} s per plan");
}
