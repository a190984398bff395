//! Max-margin AMN: loss-augmented inference against brute force, the subgradient against
//! finite differences, separable data reproduced, the objective decreasing, λ ≥ 0, typed
//! errors.

use apprentice::{
    AlMrfParams, ApprenticeError, ExpertLabels, FitProblem, HammingLoss, Layer, LayeredMdp,
    MaxMarginParams, MaxMarginSolver, StepMrf, StepMrfBuilder, learn_amn_max_margin,
    loss_augmented_map, margin_objective, train_max_margin,
};
use mrf_graph::Graph;
use rand::rngs::ChaCha8Rng;
use rand::{Rng, RngExt, SeedableRng};

/// Every labelling of nodes with `counts` labels.
fn labellings(counts: &[u32]) -> Vec<Vec<u32>> {
    let mut out = vec![Vec::new()];
    for &l in counts {
        out = out
            .into_iter()
            .flat_map(|x| {
                (0..l).map(move |a| {
                    let mut y = x.clone();
                    y.push(a);
                    y
                })
            })
            .collect();
    }
    out
}

/// A random AMN-shaped model: `n` nodes, 2–3 labels, `d` features read against `w[0..d]`,
/// Potts edges `k[a = b]` (k ∈ (0.2, 1)) on parameter `d` (λ), with probability `p_edge`.
fn random_amn<R: Rng + ?Sized>(rng: &mut R, n: usize, d: usize, p_edge: f64) -> StepMrf {
    let mut b = StepMrfBuilder::new(d + 1, d);
    let mut counts = Vec::new();
    for _ in 0..n {
        let l: u32 = rng.random_range(2..=3);
        let f: Vec<f64> = (0..l as usize * d)
            .map(|_| rng.random::<f64>() * 2.0 - 1.0)
            .collect();
        b.add_node(l, &f, 0);
        counts.push(l);
    }
    for i in 0..n {
        for j in i + 1..n {
            if rng.random::<f64>() < p_edge {
                let k = rng.random_range(0.2..1.0);
                let (li, lj) = (counts[i] as usize, counts[j] as usize);
                let table = (0..li * lj)
                    .map(|r| if r / lj == r % lj { k } else { 0.0 })
                    .collect();
                b.add_edge(i as u32, j as u32, vec![(d as u32, table)]);
            }
        }
    }
    b.build().unwrap()
}

fn hamming(x: &[u32], y: &[u32]) -> usize {
    x.iter().zip(y).filter(|(a, b)| a != b).count()
}

/// `max_x score + Δ` by enumeration, and the gap to the second-best value.
fn brute_force(mrf: &StepMrf, w: &[f64], y: &[u32], s: f64) -> (f64, f64) {
    let mut vals: Vec<f64> = labellings(&mrf.label_counts())
        .iter()
        .map(|x| mrf.score(w, x) + s * hamming(x, y) as f64)
        .collect();
    vals.sort_by(|a, b| b.partial_cmp(a).unwrap());
    (
        vals[0],
        vals[0] - vals.get(1).copied().unwrap_or(f64::NEG_INFINITY),
    )
}

#[test]
fn loss_augmented_map_matches_brute_force() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for case in 0..40 {
        let n = rng.random_range(1..=5);
        let mrf = random_amn(&mut rng, n, 2, 0.6);
        let mut w: Vec<f64> = (0..3).map(|_| rng.random::<f64>() * 4.0 - 2.0).collect();
        w[2] = rng.random::<f64>() * 3.0;
        let y: Vec<u32> = (0..n)
            .map(|i| rng.random_range(0..mrf.num_labels(i) as u32))
            .collect();
        for loss in [HammingLoss::Count, HammingLoss::PerNode] {
            let s = loss.scale(n);
            let (x, v) = loss_augmented_map(&mrf, &w, &y, loss).unwrap();
            let (best, _) = brute_force(&mrf, &w, &y, s);
            let own = mrf.score(&w, &x) + s * hamming(&x, &y) as f64;
            assert!((v - best).abs() < 1e-9, "case {case}: {v} vs {best}");
            assert!((own - v).abs() < 1e-9, "case {case}: value of x̂");
        }
    }
}

#[test]
fn loss_augmented_map_exact_on_binary_associative_grids_beyond_enumeration() {
    // 4 × 4 grids, binary labels, λ ≥ 0 Potts: 2^16 joint labellings, more than the planner
    // enumerates, so the graph-cut path runs; with associative edges it is exact.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let side = 4;
    let n = side * side;
    for case in 0..4 {
        let mut b = StepMrfBuilder::new(2, 1);
        for _ in 0..n {
            b.add_node(2, &[0.0, rng.random::<f64>() * 2.0 - 1.0], 0);
        }
        for r in 0..side {
            for c in 0..side {
                let i = (r * side + c) as u32;
                let k = rng.random_range(0.2..1.0);
                if c + 1 < side {
                    b.add_edge(i, i + 1, vec![(1, vec![k, 0.0, 0.0, k])]);
                }
                if r + 1 < side {
                    b.add_edge(i, i + side as u32, vec![(1, vec![k, 0.0, 0.0, k])]);
                }
            }
        }
        let mrf = b.build().unwrap();
        let w = [rng.random_range(0.5..2.0), rng.random_range(0.0..1.5)];
        let y: Vec<u32> = (0..n).map(|_| rng.random_range(0..2)).collect();
        let (x, v) = loss_augmented_map(&mrf, &w, &y, HammingLoss::Count).unwrap();
        let (best, _) = brute_force(&mrf, &w, &y, 1.0);
        assert!((v - best).abs() < 1e-9, "case {case}: {v} vs {best}");
        assert!((mrf.score(&w, &x) + hamming(&x, &y) as f64 - v).abs() < 1e-9);
    }
}

#[test]
fn subgradient_matches_finite_differences_where_differentiable() {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let mut checked = 0;
    for _ in 0..40 {
        let mrfs: Vec<StepMrf> = (0..2)
            .map(|_| {
                let n = rng.random_range(2..=4);
                random_amn(&mut rng, n, 2, 0.7)
            })
            .collect();
        let ys: Vec<Vec<u32>> = mrfs
            .iter()
            .map(|m| {
                (0..m.num_nodes())
                    .map(|i| rng.random_range(0..m.num_labels(i) as u32))
                    .collect()
            })
            .collect();
        let mut w: Vec<f64> = (0..3).map(|_| rng.random::<f64>() * 4.0 - 2.0).collect();
        w[2] = rng.random::<f64>() * 2.0;
        // Differentiable at w: every loss-augmented maximiser unique by a clear gap.
        if mrfs
            .iter()
            .zip(&ys)
            .any(|(m, y)| brute_force(m, &w, y, 1.0).1 < 1e-2)
        {
            continue;
        }
        let weights = [0.7, 1.3];
        let problems: Vec<FitProblem<'_>> = mrfs
            .iter()
            .zip(&ys)
            .zip(weights)
            .map(|((mrf, labels), weight)| FitProblem {
                mrf,
                labels,
                weight,
            })
            .collect();
        let rho = 0.3;
        let (j, g) = margin_objective(&problems, &w, rho, HammingLoss::Count).unwrap();
        // J against its definition by brute force.
        let mut j_bf = 0.5 * rho * w.iter().map(|v| v * v).sum::<f64>();
        for p in &problems {
            j_bf +=
                p.weight * (brute_force(p.mrf, &w, p.labels, 1.0).0 - p.mrf.score(&w, p.labels));
        }
        assert!((j - j_bf).abs() < 1e-9);
        let h = 1e-6;
        for k in 0..w.len() {
            let mut wp = w.clone();
            wp[k] += h;
            let mut wm = w.clone();
            wm[k] -= h;
            let jp = margin_objective(&problems, &wp, rho, HammingLoss::Count)
                .unwrap()
                .0;
            let jm = margin_objective(&problems, &wm, rho, HammingLoss::Count)
                .unwrap()
                .0;
            let fd = (jp - jm) / (2.0 * h);
            assert!((fd - g[k]).abs() < 1e-5, "∂J/∂w[{k}]: {} vs {fd}", g[k]);
        }
        checked += 1;
    }
    assert!(checked >= 10, "only {checked} differentiable cases");
}

/// A one-layer MDP on a path of `n` states, 2 actions, features `φ(s, 0) = 0`,
/// `φ(s, 1) = (f_s, 1)`, path edges of weight 1.
fn path_mdp(f: &[f64]) -> LayeredMdp {
    let n = f.len();
    let features: Vec<f64> = f.iter().flat_map(|&v| [0.0, 0.0, v, 1.0]).collect();
    let edges: Vec<(u32, u32, f64)> = (0..n as u32 - 1).map(|i| (i, i + 1, 1.0)).collect();
    let graph = Graph::from_edges(n, &edges).unwrap();
    let layer = Layer::new(&vec![2; n], 2, features, vec![Vec::new(); 2 * n], graph).unwrap();
    LayeredMdp::new(2, 0.0, vec![layer], vec![1.0 / n as f64; n]).unwrap()
}

/// Two path MDPs labelled 1 exactly where `f_s > 0`: separable by θ = (c, 0) with a margin.
fn separable_data() -> (Vec<LayeredMdp>, Vec<ExpertLabels>) {
    let f1 = [0.9, 0.7, -0.8, -0.6, 0.5, 0.8, -0.9, -0.7, 0.6, 0.9];
    let f2 = [-0.5, -0.9, 0.7, 0.8, 0.9, -0.6, -0.8, 0.6];
    let mdps = vec![path_mdp(&f1), path_mdp(&f2)];
    let labels = [&f1[..], &f2[..]]
        .iter()
        .map(|f| ExpertLabels::full(&[f.iter().map(|&v| u32::from(v > 0.0)).collect()]))
        .collect();
    (mdps, labels)
}

#[test]
fn separable_data_reproduced_by_both_solvers() {
    let (mdps, labels) = separable_data();
    let data: Vec<(&LayeredMdp, &ExpertLabels)> = mdps.iter().zip(&labels).collect();
    let nodes = 18;
    for solver in [MaxMarginSolver::CuttingPlane, MaxMarginSolver::Subgradient] {
        let params = MaxMarginParams::new()
            .solver(solver)
            .max_iterations(400)
            .check()
            .unwrap();
        let (model, report) = learn_amn_max_margin(&data, &params).unwrap();
        assert_eq!(report.training_errors, 0, "{solver:?}: {report:?}");
        assert_eq!(report.training_nodes, nodes);
        // J(0) = Σ_k N_k: at w = 0 the loss-augmented MAP flips every node.
        assert!((report.start_objective - nodes as f64).abs() < 1e-12);
        assert!(report.objective < report.start_objective);
        assert!(model.lambda() >= 0.0);
        assert!(!model.future());
        for (mdp, l) in &data {
            let plan = model.plan(mdp).unwrap();
            let truth: Vec<u32> = l.labels[0].iter().map(|a| a.unwrap()).collect();
            assert_eq!(plan.policy[0], truth, "{solver:?}");
        }
        match solver {
            MaxMarginSolver::CuttingPlane => {
                assert!(report.converged, "{report:?}");
                let gap = report.duality_gap.unwrap();
                assert!(gap <= 1e-4 * report.objective.max(1.0));
            }
            MaxMarginSolver::Subgradient => {
                // The averaged iterate's J below the start's.
                assert!(report.averaged_objective.unwrap() < report.start_objective);
            }
        }
    }
}

#[test]
fn cutting_plane_gap_certifies_a_lower_bound() {
    // No w, in particular neither the subgradient method's nor random perturbations of the
    // optimum, has J below J_best − gap.
    let (mdps, labels) = separable_data();
    let data: Vec<(&LayeredMdp, &ExpertLabels)> = mdps.iter().zip(&labels).collect();
    let cp = MaxMarginParams::new().tol(1e-6).check().unwrap();
    let (model, report) = learn_amn_max_margin(&data, &cp).unwrap();
    let bound = report.objective - report.duality_gap.unwrap();
    let sg = MaxMarginParams::new()
        .solver(MaxMarginSolver::Subgradient)
        .max_iterations(500)
        .tol(0.0)
        .check()
        .unwrap();
    let (_, sg_report) = learn_amn_max_margin(&data, &sg).unwrap();
    assert!(sg_report.objective >= bound - 1e-12);
    let steps: Vec<StepMrf> = mdps
        .iter()
        .map(|m| {
            model
                .step_mrf(
                    m,
                    0,
                    None,
                    &(0..m.layer(0).num_states() as u32).collect::<Vec<_>>(),
                )
                .unwrap()
        })
        .collect();
    let ys: Vec<Vec<u32>> = labels
        .iter()
        .map(|l| l.labels[0].iter().map(|a| a.unwrap()).collect())
        .collect();
    let problems: Vec<FitProblem<'_>> = steps
        .iter()
        .zip(&ys)
        .map(|(mrf, labels)| FitProblem {
            mrf,
            labels,
            weight: 1.0,
        })
        .collect();
    let w0 = model.weights().to_vec();
    let (j0, _) = margin_objective(&problems, &w0, 1e-2, HammingLoss::Count).unwrap();
    assert!((j0 - report.objective).abs() < 1e-12);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..200 {
        let scale = rng.random_range(1e-3..0.5);
        let mut w: Vec<f64> = w0
            .iter()
            .map(|v| v + scale * (rng.random::<f64>() * 2.0 - 1.0))
            .collect();
        w[2] = w[2].max(0.0);
        let (j, _) = margin_objective(&problems, &w, 1e-2, HammingLoss::Count).unwrap();
        assert!(j >= bound - 1e-12, "J = {j} below the bound {bound}");
    }
}

#[test]
fn lambda_stays_non_negative_on_anti_associative_labels() {
    // Alternating labels along a path with uninformative features: the likelihood would want
    // λ < 0; the constrained optimum is λ = 0.
    let f = [0.1; 9];
    let mdp = path_mdp(&f);
    let labels = ExpertLabels::full(&[(0..9).map(|s| (s % 2) as u32).collect()]);
    let params = MaxMarginParams::new().max_iterations(150).check().unwrap();
    for solver in [MaxMarginSolver::CuttingPlane, MaxMarginSolver::Subgradient] {
        let p = MaxMarginParams::new()
            .solver(solver)
            .max_iterations(150)
            .check()
            .unwrap();
        let (model, report) = learn_amn_max_margin(&[(&mdp, &labels)], &p).unwrap();
        assert!(model.lambda() >= 0.0, "{solver:?}: λ = {}", model.lambda());
        assert!(model.lambda() < 1e-6, "{solver:?}: λ = {}", model.lambda());
        assert!(report.objective <= report.start_objective);
    }
    let (model, _) = learn_amn_max_margin(&[(&mdp, &labels)], &params).unwrap();
    // The generic trainer, every iterate projected: a negative start is clipped.
    let mrf = model
        .step_mrf(&mdp, 0, None, &(0..9).collect::<Vec<_>>())
        .unwrap();
    let y: Vec<u32> = (0..9).map(|s| (s % 2) as u32).collect();
    let problems = [FitProblem {
        mrf: &mrf,
        labels: &y,
        weight: 1.0,
    }];
    let res = train_max_margin(&problems, &[0.0, 0.0, -3.0], &[2], &params).unwrap();
    assert!(res.w[2] >= 0.0);
}

#[test]
fn deterministic() {
    let f = [0.9, -0.7, 0.8, 0.3, -0.6, -0.2];
    let mdp = path_mdp(&f);
    let labels = ExpertLabels::full(&[vec![1, 0, 1, 1, 0, 0]]);
    for solver in [MaxMarginSolver::CuttingPlane, MaxMarginSolver::Subgradient] {
        let params = MaxMarginParams::new()
            .solver(solver)
            .max_iterations(50)
            .check()
            .unwrap();
        let a = learn_amn_max_margin(&[(&mdp, &labels)], &params).unwrap();
        let b = learn_amn_max_margin(&[(&mdp, &labels)], &params).unwrap();
        assert_eq!(a.0.weights(), b.0.weights());
        assert_eq!(a.1.objective, b.1.objective);
        assert_eq!(a.1.iterations, b.1.iterations);
    }
}

#[test]
fn typed_errors() {
    for p in [
        MaxMarginParams::new().rho(0.0),
        MaxMarginParams::new().rho(f64::NAN),
        MaxMarginParams::new().max_iterations(0),
        MaxMarginParams::new().check_every(0),
        MaxMarginParams::new().tol(-1.0),
        MaxMarginParams::new().layers(Some(vec![])),
        MaxMarginParams::new().layers(Some(vec![0, 0])),
    ] {
        assert!(matches!(
            p.check(),
            Err(ApprenticeError::InvalidParameter { .. })
        ));
    }
    let params = MaxMarginParams::new().check().unwrap();
    assert!(matches!(
        learn_amn_max_margin(&[], &params),
        Err(ApprenticeError::NoData(_))
    ));
    let mdp = path_mdp(&[0.5, -0.5, 0.2]);
    let labels = ExpertLabels::full(&[vec![1, 0, 1]]);
    let bad_layer = MaxMarginParams::new()
        .layers(Some(vec![3]))
        .check()
        .unwrap();
    assert!(matches!(
        learn_amn_max_margin(&[(&mdp, &labels)], &bad_layer),
        Err(ApprenticeError::OutOfRange { .. })
    ));
    let model =
        apprentice::AlMrf::from_weights(2, &AlMrfParams::amn().check().unwrap(), vec![0.0; 3])
            .unwrap();
    let mrf = model.step_mrf(&mdp, 0, None, &[0, 1, 2]).unwrap();
    let y = [1, 0, 1];
    assert!(matches!(
        loss_augmented_map(&mrf, &[0.0; 2], &y, HammingLoss::Count),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    assert!(matches!(
        loss_augmented_map(&mrf, &[0.0; 3], &[1, 0], HammingLoss::Count),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    assert!(matches!(
        loss_augmented_map(&mrf, &[0.0; 3], &[1, 2, 0], HammingLoss::Count),
        Err(ApprenticeError::OutOfRange { .. })
    ));
    let ok = [FitProblem {
        mrf: &mrf,
        labels: &y,
        weight: 1.0,
    }];
    assert!(matches!(
        train_max_margin(&ok, &[0.0; 3], &[3], &params),
        Err(ApprenticeError::OutOfRange { .. })
    ));
    assert!(matches!(
        train_max_margin(&[], &[0.0; 3], &[2], &params),
        Err(ApprenticeError::NoData(_))
    ));
    let bad_weight = [FitProblem {
        mrf: &mrf,
        labels: &y,
        weight: 0.0,
    }];
    assert!(matches!(
        margin_objective(&bad_weight, &[0.0; 3], 1.0, HammingLoss::Count),
        Err(ApprenticeError::InvalidParameter { .. })
    ));
    assert!(matches!(
        margin_objective(&ok, &[0.0, f64::INFINITY, 0.0], 1.0, HammingLoss::Count),
        Err(ApprenticeError::NonFinite { .. })
    ));
}

/// The grasp's classifier layer on one default view of a procedural mug (the layer the AMN
/// learns in the experiment): max margin against the likelihood-trained AMN, time and training
/// Hamming error. Run in release:
/// `cargo test --release -p apprentice --test integration -- --ignored max_margin::timing --nocapture`.
#[test]
#[ignore]
fn timing_on_a_grasp_classifier_layer() {
    use apprentice::{AlMrf, classifier_labels, classifier_mdp};
    use envs::grasp::{GraspMdp, GraspParams, GraspView, MugShape, SuccessParams, TrueMesh};
    let params = GraspParams::new().check().unwrap();
    let mug = MugShape::random(&mut ChaCha8Rng::seed_from_u64(5))
        .build()
        .unwrap();
    let view = GraspView::capture(&mug, 0, &params, &mut ChaCha8Rng::seed_from_u64(6)).unwrap();
    let mdp = GraspMdp::build(&view, &params).unwrap();
    let truth = TrueMesh::new(&mug, SuccessParams::default().check().unwrap()).unwrap();
    let expert = envs::grasp::expert_labels(
        &truth,
        params.hand(),
        mdp.poses(),
        mdp.num_orientations(),
        params.spread(),
    )
    .unwrap();
    let layer = classifier_mdp(&mdp).unwrap();
    let labels = classifier_labels(&mdp, &expert).unwrap();
    let data = [(&layer, &labels)];
    let t = std::time::Instant::now();
    let lik = AlMrf::learn(&data, &AlMrfParams::amn().check().unwrap()).unwrap();
    let lik_s = t.elapsed().as_secs_f64();
    let truth_x: Vec<u32> = labels.labels[0].iter().map(|a| a.unwrap()).collect();
    let lik_err = hamming(&lik.plan(&layer).unwrap().policy[0], &truth_x);
    eprintln!(
        "points {}, edges {}: likelihood AMN {lik_s:.3} s, training errors {lik_err}, λ {:.4}",
        layer.layer(0).num_states(),
        layer.layer(0).graph().num_edges(),
        lik.lambda()
    );
    for solver in [MaxMarginSolver::CuttingPlane, MaxMarginSolver::Subgradient] {
        let p = MaxMarginParams::new().solver(solver).check().unwrap();
        let (model, r) = learn_amn_max_margin(&data, &p).unwrap();
        eprintln!(
            "{solver:?}: {:.3} s, {} iterations, J {:.4} (start {:.1}), gap {:?}, training errors {} / {}, λ {:.4}; {}",
            r.seconds,
            r.iterations,
            r.objective,
            r.start_objective,
            r.duality_gap,
            r.training_errors,
            r.training_nodes,
            model.lambda(),
            r.termination
        );
    }
}
