//! AL-MRF (Eq. 3): the step MRF against the definition, the switches, learning.

use apprentice::{
    AlMrf, AlMrfParams, ApprenticeError, ExpertLabels, FitParams, FitProblem, Layer, LayeredMdp,
    LikelihoodParams, Parametrisation, log_likelihood, objective,
};
use mrf_graph::Graph;
use rand::rngs::ChaCha8Rng;
use rand::{Rng, RngExt, SeedableRng};

/// A random layered MDP: `sizes[t]` states in layer `t`, 2 to `max_labels` actions each, `d`
/// Gaussian-ish features, 1–2 successors per row (some mass ends the episode), random state
/// graphs with weights in (0.2, 1).
pub(crate) fn random_layered<R: Rng + ?Sized>(
    rng: &mut R,
    sizes: &[usize],
    max_labels: u32,
    d: usize,
    gamma: f64,
    edge_prob: f64,
) -> LayeredMdp {
    let h = sizes.len();
    let mut layers = Vec::with_capacity(h);
    for t in 0..h {
        let n = sizes[t];
        let labels: Vec<u32> = (0..n).map(|_| rng.random_range(2..=max_labels)).collect();
        let rows: usize = labels.iter().map(|&l| l as usize).sum();
        let features: Vec<f64> = (0..rows * d)
            .map(|_| rng.random::<f64>() * 2.0 - 1.0)
            .collect();
        let successors: Vec<Vec<(u32, f64)>> = (0..rows)
            .map(|_| {
                if t + 1 == h {
                    return Vec::new();
                }
                let n2 = sizes[t + 1] as u32;
                let a = rng.random_range(0..n2);
                let mass = if rng.random::<f64>() < 0.2 { 0.7 } else { 1.0 };
                if rng.random::<f64>() < 0.5 || n2 == 1 {
                    vec![(a, mass)]
                } else {
                    let mut b = rng.random_range(0..n2);
                    while b == a {
                        b = rng.random_range(0..n2);
                    }
                    let p = rng.random_range(0.2..0.8) * mass;
                    vec![(a, p), (b, mass - p)]
                }
            })
            .collect();
        let mut edges = Vec::new();
        for i in 0..n as u32 {
            for j in i + 1..n as u32 {
                if rng.random::<f64>() < edge_prob {
                    edges.push((i, j, rng.random_range(0.2..1.0)));
                }
            }
        }
        let graph = Graph::from_edges(n, &edges).unwrap();
        layers.push(Layer::new(&labels, d, features, successors, graph).unwrap());
    }
    let n0 = sizes[0];
    LayeredMdp::new(d, gamma, layers, vec![1.0 / n0 as f64; n0]).unwrap()
}

/// Every labelling of states with `counts` labels, the first state varying slowest.
pub(crate) fn labellings(counts: &[u32]) -> Vec<Vec<u32>> {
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

/// A random policy of layers `from..H`.
pub(crate) fn random_policy<R: Rng + ?Sized>(
    rng: &mut R,
    mdp: &LayeredMdp,
    from: usize,
) -> Vec<Vec<u32>> {
    (from..mdp.horizon())
        .map(|t| {
            let l = mdp.layer(t);
            (0..l.num_states())
                .map(|s| rng.random_range(0..l.num_labels(s) as u32))
                .collect()
        })
        .collect()
}

/// `T(s_i, a, s′)` of layer `t` as a dense vector over layer `t + 1`.
pub(crate) fn t_dense(mdp: &LayeredMdp, t: usize, s: usize, a: usize) -> Vec<f64> {
    let n2 = mdp.layer(t + 1).num_states();
    let l = mdp.layer(t);
    let mut v = vec![0.0; n2];
    let (to, p) = l.successors(l.row(s, a));
    for (&s2, &pr) in to.iter().zip(p) {
        v[s2 as usize] += pr;
    }
    v
}

/// `K_{π′}(s′, s″) = k(s′, s″)[π′(s′) = π′(s″)]`, `k(s, s) = 1`, on layer `t`.
pub(crate) fn k_next(mdp: &LayeredMdp, t: usize, pi: &[u32], a: usize, b: usize) -> f64 {
    if a == b {
        return 1.0;
    }
    match mdp.layer(t).graph().weight(a, b) {
        Some(k) if pi[a] == pi[b] => k,
        _ => 0.0,
    }
}

/// `Σ_{s′,s″} T(s_i,a,s′) T(s_j,b,s″) K_{π′}(s′,s″)` straight from the definition.
pub(crate) fn tkt(
    mdp: &LayeredMdp,
    t: usize,
    pi: &[u32],
    i: usize,
    a: usize,
    j: usize,
    b: usize,
) -> f64 {
    if t + 1 >= mdp.horizon() {
        return 0.0;
    }
    let (ti, tj) = (t_dense(mdp, t, i, a), t_dense(mdp, t, j, b));
    let n2 = ti.len();
    let mut s = 0.0;
    for s1 in 0..n2 {
        for s2 in 0..n2 {
            s += ti[s1] * tj[s2] * k_next(mdp, t + 1, pi, s1, s2);
        }
    }
    s
}

/// `Q_θᵗ(s, a)` rows of layer `t` under the policy `next` of layers `t+1..H`, by its own
/// recursion (independent of the crate's feature expectations).
pub(crate) fn q_rows(mdp: &LayeredMdp, theta: &[f64], t: usize, next: &[Vec<u32>]) -> Vec<f64> {
    let d = mdp.dim();
    let l = mdp.layer(t);
    let r: Vec<f64> = (0..l.num_rows())
        .map(|row| {
            l.row_features(row, d)
                .iter()
                .zip(theta)
                .map(|(f, w)| f * w)
                .sum()
        })
        .collect();
    if t + 1 >= mdp.horizon() {
        return r;
    }
    let qn = q_rows(mdp, theta, t + 1, &next[1..]);
    let nl = mdp.layer(t + 1);
    (0..l.num_rows())
        .map(|row| {
            let (to, p) = l.successors(row);
            let f: f64 = to
                .iter()
                .zip(p)
                .map(|(&s, &pr)| pr * qn[nl.row(s as usize, next[0][s as usize] as usize)])
                .sum();
            r[row] + mdp.gamma() * f
        })
        .collect()
}

/// The Eq. 3 score of labelling `x` of layer `t` (all states), straight from the definition:
/// `Σ_i Q(s_i, x_i) + Σ_{i<j} [λ K((s_i,x_i),(s_j,x_j)) + μ TKT_ij] + μ Σ_i TKT_ii`.
pub(crate) fn eq3_score(
    mdp: &LayeredMdp,
    t: usize,
    next: &[Vec<u32>],
    (theta, lambda, mu): (&[f64], f64, f64),
    x: &[u32],
) -> f64 {
    let l = mdp.layer(t);
    let q = q_rows(mdp, theta, t, next);
    let n = l.num_states();
    let pi = next.first().map(Vec::as_slice).unwrap_or(&[]);
    let mut s = 0.0;
    for i in 0..n {
        s += q[l.row(i, x[i] as usize)];
        s += mu * tkt(mdp, t, pi, i, x[i] as usize, i, x[i] as usize);
        for j in i + 1..n {
            let k = if x[i] == x[j] {
                l.graph().weight(i, j).unwrap_or(0.0)
            } else {
                0.0
            };
            s += lambda * k + mu * tkt(mdp, t, pi, i, x[i] as usize, j, x[j] as usize);
        }
    }
    s
}

fn all_nodes(mdp: &LayeredMdp, t: usize) -> Vec<u32> {
    (0..mdp.layer(t).num_states() as u32).collect()
}

#[test]
fn step_mrf_matches_the_definition_of_eq3_for_every_labelling() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for trial in 0..6 {
        let mdp = random_layered(&mut rng, &[4, 4, 3], 3, 2, 0.9, 0.5);
        let params = AlMrfParams::al_mrf().check().unwrap();
        let (lambda, mu) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let theta = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        let model = AlMrf::from_weights(2, &params, vec![theta[0], theta[1], lambda, mu]).unwrap();
        for t in 0..mdp.horizon() {
            let next = random_policy(&mut rng, &mdp, t + 1);
            let step = model
                .step_mrf(&mdp, t, Some(&next), &all_nodes(&mdp, t))
                .unwrap();
            for x in labellings(&mdp.layer(t).label_counts()) {
                let want = eq3_score(&mdp, t, &next, (&theta, lambda, mu), &x);
                let got = step.score(model.weights(), &x);
                assert!(
                    (want - got).abs() < 1e-10,
                    "trial {trial} layer {t} x {x:?}: {got} vs {want}"
                );
            }
        }
    }
}

#[test]
fn a_step_over_some_states_keeps_only_their_edges() {
    // The step over a subset equals the definition restricted to that subset.
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mdp = random_layered(&mut rng, &[5, 4], 2, 2, 0.8, 0.6);
    let params = AlMrfParams::al_mrf().check().unwrap();
    let model = AlMrf::from_weights(2, &params, vec![0.3, -0.7, 0.9, 0.4]).unwrap();
    let next = random_policy(&mut rng, &mdp, 1);
    let nodes = [4u32, 1, 3];
    let step = model.step_mrf(&mdp, 0, Some(&next), &nodes).unwrap();
    // Reference: the definition with every term touching a state outside the subset dropped.
    let counts: Vec<u32> = nodes
        .iter()
        .map(|&s| mdp.layer(0).num_labels(s as usize) as u32)
        .collect();
    let restricted = |y: &[u32]| {
        let l = mdp.layer(0);
        let q = q_rows(&mdp, &[0.3, -0.7], 0, &next);
        let mut s = 0.0;
        for (a, &i) in nodes.iter().enumerate() {
            let i = i as usize;
            s += q[l.row(i, y[a] as usize)];
            s += 0.4 * tkt(&mdp, 0, &next[0], i, y[a] as usize, i, y[a] as usize);
            for (b, &j) in nodes.iter().enumerate().skip(a + 1) {
                let j = j as usize;
                let k = if y[a] == y[b] {
                    l.graph().weight(i, j).unwrap_or(0.0)
                } else {
                    0.0
                };
                s += 0.9 * k + 0.4 * tkt(&mdp, 0, &next[0], i, y[a] as usize, j, y[b] as usize);
            }
        }
        s
    };
    for y in labellings(&counts) {
        let got = step.score(model.weights(), &y);
        assert!((got - restricted(&y)).abs() < 1e-10, "{y:?}");
    }
}

#[test]
fn general_parametrisation_with_tied_weights_is_the_simplified_model() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let mdp = random_layered(&mut rng, &[3, 4, 3], 3, 2, 0.9, 0.6);
    let expert = ExpertLabels::full(&random_policy(&mut rng, &mdp, 0));
    let params = AlMrfParams::al_mrf()
        .parametrisation(Parametrisation::General)
        .fit(FitParams::new().max_iterations(1))
        .check()
        .unwrap();
    let general = AlMrf::learn(&[(&mdp, &expert)], &params).unwrap();
    let n = general.weights().len();
    let d = 2;
    let n_theta = (3 + 4 + 3) * d;
    assert_eq!(general.theta().len(), n_theta);
    let (theta, lambda, mu) = ([0.4, -0.9], 0.7, -0.3);
    // Tied weights: every θ block = θ; then the λ's, then the μ's.
    let n_lambda: usize = (0..3).map(|t| mdp.layer(t).graph().num_edges()).sum();
    let mut w = Vec::with_capacity(n);
    for _ in 0..n_theta / d {
        w.extend_from_slice(&theta);
    }
    w.extend(std::iter::repeat_n(lambda, n_lambda));
    w.extend(std::iter::repeat_n(mu, n - n_theta - n_lambda));
    let tied = general.with_weights(w).unwrap();
    assert!((tied.lambda() - lambda).abs() < 1e-12 && (tied.mu() - mu).abs() < 1e-12);
    let simple_params = AlMrfParams::al_mrf().check().unwrap();
    let simple =
        AlMrf::from_weights(2, &simple_params, vec![theta[0], theta[1], lambda, mu]).unwrap();
    for t in 0..3 {
        let next = random_policy(&mut rng, &mdp, t + 1);
        let nodes = all_nodes(&mdp, t);
        let a = tied.step_mrf(&mdp, t, Some(&next), &nodes).unwrap();
        let b = simple.step_mrf(&mdp, t, Some(&next), &nodes).unwrap();
        for x in labellings(&mdp.layer(t).label_counts()) {
            let (sa, sb) = (a.score(tied.weights(), &x), b.score(simple.weights(), &x));
            assert!((sa - sb).abs() < 1e-10, "layer {t}: {sa} vs {sb}");
        }
    }
    // Tied to the MDP's shape.
    let other = random_layered(&mut rng, &[3, 5, 3], 3, 2, 0.9, 0.6);
    assert!(general.plan(&other).is_err());
    assert!(
        general
            .step_mrf(&other, 0, Some(&random_policy(&mut rng, &other, 1)), &[0])
            .is_err()
    );
}

#[test]
fn without_lambda_the_likelihood_is_a_sum_of_softmaxes_of_the_hard_q() {
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let mdp = random_layered(&mut rng, &[6, 5, 4], 3, 3, 0.85, 0.7);
    let theta = vec![0.8, -1.1, 0.5];
    let params = AlMrfParams::no_lambda().check().unwrap();
    let model = AlMrf::from_weights(3, &params, theta.clone()).unwrap();
    let lik = LikelihoodParams::new().check().unwrap();
    let policy = random_policy(&mut rng, &mdp, 0);
    for t in 0..mdp.horizon() {
        let next = &policy[t + 1..];
        let step = model
            .step_mrf(&mdp, t, Some(next), &all_nodes(&mdp, t))
            .unwrap();
        assert_eq!(step.num_edges(), 0);
        let got = log_likelihood(&step, model.weights(), &policy[t], &lik).unwrap();
        // Independent: the crate's policy_q under the full policy, then log-softmaxes.
        let q = mdp
            .policy_q(&mdp.rewards(&theta).unwrap(), &policy)
            .unwrap();
        let l = mdp.layer(t);
        let want: f64 = (0..l.num_states())
            .map(|s| {
                let rows = &q[t][l.label_offsets()[s]..l.label_offsets()[s + 1]];
                let m = rows.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let lse = m + rows.iter().map(|v| (v - m).exp()).sum::<f64>().ln();
                rows[policy[t][s] as usize] - lse
            })
            .sum();
        assert!(
            (got.value - want).abs() < 1e-10,
            "layer {t}: {} vs {want}",
            got.value
        );
    }
}

#[test]
fn switches_remove_exactly_their_parameters() {
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    let mdp = random_layered(&mut rng, &[4, 4, 3], 3, 2, 0.9, 0.7);
    let expert = ExpertLabels::full(&random_policy(&mut rng, &mdp, 0));
    let next = random_policy(&mut rng, &mdp, 1);
    let nodes = all_nodes(&mdp, 0);
    let d = 2;
    for (name, p, len) in [
        ("al-mrf", AlMrfParams::al_mrf(), d + 2),
        ("amn", AlMrfParams::amn(), d + 1),
        ("no-lambda", AlMrfParams::no_lambda(), d),
        ("logistic", AlMrfParams::logistic(), d),
    ] {
        let params = p.check().unwrap();
        let model = AlMrf::learn(&[(&mdp, &expert)], &params).unwrap();
        assert_eq!(model.weights().len(), len, "{name}");
        assert_eq!(model.theta().len(), d, "{name}");
        let step = model.step_mrf(&mdp, 0, Some(&next), &nodes).unwrap();
        // Which parameters the step's terms read.
        let mut used = vec![false; len];
        for e in 0..step.num_edges() {
            for (p, _) in step.edge_terms(e) {
                used[p] = true;
            }
        }
        for i in 0..step.num_nodes() {
            for (p, _) in step.unary_terms(i) {
                used[p] = true;
            }
        }
        match name {
            "al-mrf" => assert!(used[d] && used[d + 1]),
            "amn" => {
                assert!(used[d]);
                assert!(model.mu() == 0.0);
                // γ = 0: the unary is θ·φ, whatever π′.
                let other = random_policy(&mut rng, &mdp, 1);
                let s2 = model.step_mrf(&mdp, 0, Some(&other), &nodes).unwrap();
                assert_eq!(step, s2);
                for i in 0..step.num_nodes() {
                    for a in 0..step.num_labels(i) {
                        let l = mdp.layer(0);
                        assert_eq!(step.features(i, a), l.row_features(l.row(i, a), d));
                    }
                }
            }
            _ => {
                assert_eq!(step.num_edges(), 0, "{name}");
                assert!(used.iter().all(|u| !u), "{name}");
                assert_eq!(model.lambda(), 0.0);
            }
        }
    }
}

/// One exact draw of a full policy from the model, layer by layer backwards, by enumeration.
fn draw_policy<R: Rng + ?Sized>(model: &AlMrf, mdp: &LayeredMdp, rng: &mut R) -> Vec<Vec<u32>> {
    let h = mdp.horizon();
    let mut policy: Vec<Vec<u32>> = vec![Vec::new(); h];
    for t in (0..h).rev() {
        let step = model
            .step_mrf(mdp, t, Some(&policy[t + 1..]), &all_nodes(mdp, t))
            .unwrap();
        let xs = labellings(&mdp.layer(t).label_counts());
        let scores: Vec<f64> = xs.iter().map(|x| step.score(model.weights(), x)).collect();
        let m = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let p: Vec<f64> = scores.iter().map(|s| (s - m).exp()).collect();
        let mut u = rng.random::<f64>() * p.iter().sum::<f64>();
        let mut k = 0;
        while k + 1 < p.len() && u >= p[k] {
            u -= p[k];
            k += 1;
        }
        policy[t] = xs[k].clone();
    }
    policy
}

#[test]
fn learning_recovers_the_parameters_of_the_sampling_model() {
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let mdp = random_layered(&mut rng, &[4, 5, 4], 3, 2, 0.9, 0.6);
    let params = AlMrfParams::al_mrf()
        .l2_theta(1e-6)
        .l2_lambda(1e-6)
        .l2_mu(1e-6)
        .check()
        .unwrap();
    let truth = vec![1.2, -0.8, 0.9, 0.7];
    let model = AlMrf::from_weights(2, &params, truth.clone()).unwrap();
    let samples: Vec<ExpertLabels> = (0..400)
        .map(|_| ExpertLabels::full(&draw_policy(&model, &mdp, &mut rng)))
        .collect();
    let data: Vec<(&LayeredMdp, &ExpertLabels)> = samples.iter().map(|e| (&mdp, e)).collect();
    let learned = AlMrf::learn(&data, &params).unwrap();
    let r = learned.report();
    assert_eq!(r.rounds, 1);
    assert!(r.settled);
    assert_eq!(r.nodes_per_layer, vec![4 * 400, 5 * 400, 4 * 400]);
    assert!(
        r.exact_components > 0 && r.pseudo_likelihood_components + r.mean_field_components == 0
    );
    let err: f64 = learned
        .weights()
        .iter()
        .zip(&truth)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    eprintln!("recovery error {err}: {:?}", learned.weights());
    assert!(
        err < 0.25,
        "learned {:?} vs truth {truth:?}",
        learned.weights()
    );
    // A model far from the truth fits the data clearly worse than the learned one.
    assert!(learned.lambda() > 0.4 && learned.mu() > 0.3);
}

#[test]
fn full_label_learning_reaches_one_optimum_from_any_start() {
    // Concavity with every state labelled: the objective's gradient vanishes at the result,
    // and a restart from a far point finds the same weights.
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let mdp = random_layered(&mut rng, &[4, 4, 3], 3, 2, 0.9, 0.7);
    let policies: Vec<ExpertLabels> = (0..5)
        .map(|_| ExpertLabels::full(&random_policy(&mut rng, &mdp, 0)))
        .collect();
    let data: Vec<(&LayeredMdp, &ExpertLabels)> = policies.iter().map(|e| (&mdp, e)).collect();
    let params = AlMrfParams::al_mrf()
        .fit(
            FitParams::new()
                .gradient_tolerance(1e-9)
                .max_iterations(500),
        )
        .check()
        .unwrap();
    let model = AlMrf::learn(&data, &params).unwrap();
    // Evaluate J's gradient independently of the learner: rebuild the problems.
    let lik = LikelihoodParams::new().check().unwrap();
    let steps: Vec<(apprentice::StepMrf, Vec<u32>)> = policies
        .iter()
        .flat_map(|e| {
            let pi: Vec<Vec<u32>> = e
                .labels
                .iter()
                .map(|l| l.iter().map(|a| a.unwrap()).collect())
                .collect();
            (0..3)
                .map(|t| {
                    let s = model
                        .step_mrf(&mdp, t, Some(&pi[t + 1..]), &all_nodes(&mdp, t))
                        .unwrap();
                    (s, pi[t].clone())
                })
                .collect::<Vec<_>>()
        })
        .collect();
    let problems: Vec<FitProblem<'_>> = steps
        .iter()
        .map(|(mrf, labels)| FitProblem {
            mrf,
            labels,
            weight: 1.0,
        })
        .collect();
    let l2 = vec![1e-2; 4];
    let (j, g) = objective(&problems, model.weights(), &l2, &lik).unwrap();
    assert!(
        g.iter().map(|x| x * x).sum::<f64>().sqrt() < 1e-6,
        "gradient {g:?}"
    );
    assert!((j - model.report().objective).abs() < 1e-9);
    for start in [[5.0, -5.0, 3.0, -3.0], [-4.0, 4.0, -2.0, 6.0]] {
        let fitted = apprentice::fit(
            &problems,
            &start,
            &l2,
            &lik,
            &FitParams::new()
                .gradient_tolerance(1e-9)
                .max_iterations(500)
                .check()
                .unwrap(),
        )
        .unwrap();
        for (a, b) in fitted.w.iter().zip(model.weights()) {
            assert!(
                (a - b).abs() < 1e-5,
                "{:?} vs {:?}",
                fitted.w,
                model.weights()
            );
        }
    }
}

#[test]
fn partial_label_learning_alternates_and_settles_at_a_fixed_point() {
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let mdp = random_layered(&mut rng, &[5, 6, 6, 5], 3, 2, 0.9, 0.5);
    let truth = AlMrf::from_weights(
        2,
        &AlMrfParams::al_mrf().check().unwrap(),
        vec![1.5, -1.0, 0.8, 0.5],
    )
    .unwrap();
    let plan = truth.plan(&mdp).unwrap();
    // Label about half of the states with the planned policy.
    let labels = ExpertLabels {
        labels: plan
            .policy
            .iter()
            .map(|l| {
                l.iter()
                    .map(|&a| (rng.random::<f64>() < 0.5).then_some(a))
                    .collect()
            })
            .collect(),
    };
    let counts: Vec<usize> = labels
        .labels
        .iter()
        .map(|l| l.iter().filter(|a| a.is_some()).count())
        .collect();
    let params = AlMrfParams::al_mrf().rounds(6).check().unwrap();
    let model = AlMrf::learn(&[(&mdp, &labels)], &params).unwrap();
    let r = model.report();
    assert!(r.rounds >= 1 && r.rounds <= 6, "{r:?}");
    assert_eq!(r.policy_changes.len(), r.rounds);
    assert_eq!(r.nodes_per_layer, counts);
    assert_eq!(r.settled, *r.policy_changes.last().unwrap() == 0);
    assert!(r.total_iterations >= r.iterations);
    // This problem settles within the rounds (seeded); the check below needs it.
    assert!(r.settled, "{r:?}");
    // π′ changed after the first fit (round 0 guessed action 0 at the unlabelled states).
    assert!(r.rounds >= 2 && r.policy_changes[0] > 0, "{r:?}");
    {
        // A fixed point: π′ re-planned under the learned w is the π′ it was fitted with, so
        // the objective rebuilt on it has zero gradient at w.
        let replanned = model.plan_clamped(&mdp, Some(&labels)).unwrap().policy;
        let merged: Vec<Vec<u32>> = labels
            .labels
            .iter()
            .zip(&replanned)
            .map(|(l, p)| l.iter().zip(p).map(|(a, b)| a.unwrap_or(*b)).collect())
            .collect();
        let lik = LikelihoodParams::new().check().unwrap();
        let mut steps = Vec::new();
        for t in 0..mdp.horizon() {
            let (nodes, x): (Vec<u32>, Vec<u32>) = labels.labels[t]
                .iter()
                .enumerate()
                .filter_map(|(s, a)| a.map(|a| (s as u32, a)))
                .unzip();
            if nodes.is_empty() {
                continue;
            }
            steps.push((
                model
                    .step_mrf(&mdp, t, Some(&merged[t + 1..]), &nodes)
                    .unwrap(),
                x,
            ));
        }
        let problems: Vec<FitProblem<'_>> = steps
            .iter()
            .map(|(mrf, labels)| FitProblem {
                mrf,
                labels,
                weight: 1.0,
            })
            .collect();
        let (_, g) = objective(&problems, model.weights(), &[1e-2; 4], &lik).unwrap();
        assert!(g.iter().map(|x| x * x).sum::<f64>().sqrt() < 1e-5, "{g:?}");
    }
    // With γ off, π′ does not matter: one fit.
    let amn = AlMrf::learn(&[(&mdp, &labels)], &AlMrfParams::amn().check().unwrap()).unwrap();
    assert_eq!(amn.report().rounds, 1);
    assert!(amn.report().settled && amn.report().policy_changes.is_empty());
}

#[test]
fn invalid_inputs_are_typed_errors() {
    let mut rng = ChaCha8Rng::seed_from_u64(19);
    let mdp = random_layered(&mut rng, &[3, 3], 2, 2, 0.9, 0.5);
    let good = AlMrfParams::al_mrf().check().unwrap();
    assert!(matches!(
        AlMrf::learn(&[], &good),
        Err(ApprenticeError::NoData(_))
    ));
    let empty = ExpertLabels {
        labels: vec![vec![None; 3], vec![None; 3]],
    };
    assert!(matches!(
        AlMrf::learn(&[(&mdp, &empty)], &good),
        Err(ApprenticeError::NoData(_))
    ));
    let bad_shape = ExpertLabels {
        labels: vec![vec![Some(0); 3]],
    };
    assert!(AlMrf::learn(&[(&mdp, &bad_shape)], &good).is_err());
    let full = ExpertLabels::full(&random_policy(&mut rng, &mdp, 0));
    let out_of_range = AlMrfParams::al_mrf().layers(Some(vec![2])).check().unwrap();
    assert!(matches!(
        AlMrf::learn(&[(&mdp, &full)], &out_of_range),
        Err(ApprenticeError::OutOfRange { .. })
    ));
    assert!(AlMrf::learn_weighted(&[(&mdp, &full, -1.0)], &good).is_err());
    for p in [
        AlMrfParams::al_mrf().l2_theta(-1.0),
        AlMrfParams::al_mrf().l2_mu(f64::NAN),
        AlMrfParams::al_mrf().rounds(0),
        AlMrfParams::al_mrf().layers(Some(vec![])),
        AlMrfParams::al_mrf().layers(Some(vec![1, 1])),
    ] {
        assert!(matches!(
            p.check(),
            Err(ApprenticeError::InvalidParameter { .. })
        ));
    }
    assert!(AlMrf::from_weights(2, &good, vec![0.0; 3]).is_err());
    assert!(AlMrf::from_weights(2, &good, vec![0.0, 0.0, f64::INFINITY, 0.0]).is_err());
    let general = AlMrfParams::al_mrf()
        .parametrisation(Parametrisation::General)
        .check()
        .unwrap();
    assert!(AlMrf::from_weights(2, &general, vec![0.0; 4]).is_err());
    let model = AlMrf::from_weights(2, &good, vec![0.1, 0.2, 0.3, 0.4]).unwrap();
    assert!(model.step_mrf(&mdp, 2, None, &[0]).is_err());
    assert!(model.step_mrf(&mdp, 0, None, &[0]).is_err());
    let next = random_policy(&mut rng, &mdp, 1);
    assert!(model.step_mrf(&mdp, 0, Some(&next), &[0, 0]).is_err());
    assert!(model.step_mrf(&mdp, 0, Some(&next), &[3]).is_err());
    assert!(model.step_mrf(&mdp, 0, Some(&[vec![0, 0]]), &[0]).is_err());
    assert!(
        model
            .step_mrf(&mdp, 0, Some(&[vec![0, 0, 9]]), &[0])
            .is_err()
    );
    let other_dim = random_layered(&mut rng, &[3, 3], 2, 3, 0.9, 0.5);
    assert!(model.plan(&other_dim).is_err());
    // Serialisation round trip.
    let json = serde_json::to_string(&model).unwrap();
    let back: AlMrf = serde_json::from_str(&json).unwrap();
    assert_eq!(back, model);
}

#[test]
fn several_mdps_share_one_weight_vector() {
    // Two different MDPs (the grasp's training views): the learned w is the optimum of the
    // summed objective, which is neither MDP's own optimum.
    let mut rng = ChaCha8Rng::seed_from_u64(20);
    let a = random_layered(&mut rng, &[4, 4, 3], 3, 2, 0.9, 0.6);
    let b = random_layered(&mut rng, &[5, 3, 4], 3, 2, 0.8, 0.6);
    let ea = ExpertLabels::full(&random_policy(&mut rng, &a, 0));
    let eb = ExpertLabels::full(&random_policy(&mut rng, &b, 0));
    let params = AlMrfParams::al_mrf()
        .fit(
            FitParams::new()
                .gradient_tolerance(1e-9)
                .max_iterations(500),
        )
        .check()
        .unwrap();
    let both = AlMrf::learn(&[(&a, &ea), (&b, &eb)], &params).unwrap();
    let only_a = AlMrf::learn(&[(&a, &ea)], &params).unwrap();
    let only_b = AlMrf::learn(&[(&b, &eb)], &params).unwrap();
    let lik = LikelihoodParams::new().check().unwrap();
    let mut steps = Vec::new();
    for (mdp, e) in [(&a, &ea), (&b, &eb)] {
        let pi: Vec<Vec<u32>> = e
            .labels
            .iter()
            .map(|l| l.iter().map(|x| x.unwrap()).collect())
            .collect();
        for t in 0..3 {
            let s = both
                .step_mrf(mdp, t, Some(&pi[t + 1..]), &all_nodes(mdp, t))
                .unwrap();
            steps.push((s, pi[t].clone()));
        }
    }
    let problems: Vec<FitProblem<'_>> = steps
        .iter()
        .map(|(mrf, labels)| FitProblem {
            mrf,
            labels,
            weight: 1.0,
        })
        .collect();
    // The l2 term is counted once for the shared w.
    let (j, g) = objective(&problems, both.weights(), &[1e-2; 4], &lik).unwrap();
    assert!(g.iter().map(|x| x * x).sum::<f64>().sqrt() < 1e-6, "{g:?}");
    assert!((j - both.report().objective).abs() < 1e-9);
    let dist = |x: &AlMrf, y: &AlMrf| {
        x.weights()
            .iter()
            .zip(y.weights())
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max)
    };
    assert!(dist(&both, &only_a) > 1e-3 && dist(&both, &only_b) > 1e-3);
    // The general parametrisation needs one shape.
    let general = AlMrfParams::al_mrf()
        .parametrisation(Parametrisation::General)
        .check()
        .unwrap();
    assert!(matches!(
        AlMrf::learn(&[(&a, &ea), (&b, &eb)], &general),
        Err(ApprenticeError::InvalidParameter { .. })
    ));
}

/// A two-layer MDP whose layer 0 holds `copies` copies of one start state (each can reach every
/// state of layer 1, a path graph), as the grasp's training MDP does for its demonstrations.
fn start_copies(copies: usize, n1: usize) -> LayeredMdp {
    let d = 3;
    let labels0 = vec![n1 as u32; copies];
    let succ0: Vec<Vec<(u32, f64)>> = (0..copies)
        .flat_map(|_| (0..n1).map(|p| vec![(p as u32, 1.0)]))
        .collect();
    let l0 = Layer::new(
        &labels0,
        d,
        vec![0.0; copies * n1 * d],
        succ0,
        Graph::empty(copies).unwrap(),
    )
    .unwrap();
    let labels1 = vec![2u32; n1];
    let feats1: Vec<f64> = (0..n1 * 2 * d)
        .map(|k| ((k * 7919) % 13) as f64 / 13.0 - 0.4)
        .collect();
    let edges: Vec<(u32, u32, f64)> = (1..n1 as u32).map(|i| (i - 1, i, 1.0)).collect();
    let l1 = Layer::new(
        &labels1,
        d,
        feats1,
        vec![Vec::new(); n1 * 2],
        Graph::from_edges(n1, &edges).unwrap(),
    )
    .unwrap();
    LayeredMdp::new(d, 0.9, vec![l0, l1], vec![1.0 / copies as f64; copies]).unwrap()
}

#[test]
fn independent_start_copies_equal_separate_one_start_views() {
    let n1 = 5;
    let expert1: Vec<Option<u32>> = (0..n1).map(|p| Some((p % 2) as u32)).collect();
    let chosen = [1u32, 2, 4];
    let copies = start_copies(chosen.len(), n1);
    let labels = ExpertLabels {
        labels: vec![chosen.iter().map(|&p| Some(p)).collect(), expert1.clone()],
    };
    let base = AlMrfParams::al_mrf()
        .layers(Some(vec![0]))
        .likelihood(LikelihoodParams::new());
    let indep = base.clone().independent_layers(vec![0]).check().unwrap();
    let coupled = base.check().unwrap();
    // Without the option the copies are coupled by the μ term (they reach neighbouring states).
    let m_coupled = AlMrf::learn(&[(&copies, &labels)], &coupled).unwrap();
    let next = vec![(0..n1).map(|p| (p % 2) as u32).collect::<Vec<u32>>()];
    let nodes: Vec<u32> = (0..chosen.len() as u32).collect();
    assert!(
        m_coupled
            .step_mrf(&copies, 0, Some(&next), &nodes)
            .unwrap()
            .num_edges()
            > 0
    );
    let m_indep = AlMrf::learn(&[(&copies, &labels)], &indep).unwrap();
    assert_eq!(
        m_indep
            .step_mrf(&copies, 0, Some(&next), &nodes)
            .unwrap()
            .num_edges(),
        0
    );
    // The same data as three one-start MDPs: the same likelihood, so the same optimum.
    let single = start_copies(1, n1);
    let views: Vec<ExpertLabels> = chosen
        .iter()
        .map(|&p| ExpertLabels {
            labels: vec![vec![Some(p)], expert1.clone()],
        })
        .collect();
    let data: Vec<(&LayeredMdp, &ExpertLabels)> = views.iter().map(|l| (&single, l)).collect();
    let m_sep = AlMrf::learn(&data, &coupled).unwrap();
    for (a, b) in m_indep.weights().iter().zip(m_sep.weights()) {
        assert!(
            (a - b).abs() < 1e-5,
            "{:?} vs {:?}",
            m_indep.weights(),
            m_sep.weights()
        );
    }
}

/// A two-layer MDP with `n` states of `l` labels per layer, random features, 1–2 successors
/// per row, random state graphs, and a random symmetric action table on both layers.
fn kernel_mdp(rng: &mut ChaCha8Rng, n: usize, l: usize, d: usize) -> (LayeredMdp, Vec<f64>) {
    let mut kappa = vec![0.0; l * l];
    for a in 0..l {
        kappa[a * l + a] = 1.0;
        for b in 0..a {
            let v = rng.random::<f64>() * 0.8 - 0.2;
            kappa[a * l + b] = v;
            kappa[b * l + a] = v;
        }
    }
    let mut layers = Vec::new();
    for t in 0..2 {
        let labels = vec![l as u32; n];
        let features: Vec<f64> = (0..n * l * d).map(|_| rng.random::<f64>() - 0.5).collect();
        let successors: Vec<Vec<(u32, f64)>> = (0..n * l)
            .map(|_| {
                if t == 1 {
                    return Vec::new();
                }
                let a = rng.random_range(0..n as u32);
                let b = rng.random_range(0..n as u32);
                if a == b {
                    vec![(a, 1.0)]
                } else {
                    vec![(a, 0.6), (b, 0.4)]
                }
            })
            .collect();
        let mut edges = Vec::new();
        for i in 0..n as u32 {
            for j in i + 1..n as u32 {
                if rng.random::<f64>() < 0.5 {
                    edges.push((i, j, 0.3 + 0.7 * rng.random::<f64>()));
                }
            }
        }
        let graph = Graph::from_edges(n, &edges).unwrap();
        layers.push(
            Layer::new(&labels, d, features, successors, graph)
                .unwrap()
                .with_action_kernel(kappa.clone())
                .unwrap(),
        );
    }
    (
        LayeredMdp::new(d, 0.8, layers, vec![1.0 / n as f64; n]).unwrap(),
        kappa,
    )
}

#[test]
fn a_pluggable_action_kernel_enters_both_terms_of_eq3() {
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let (n, l, d) = (3, 3, 2);
    let (mdp, kappa) = kernel_mdp(&mut rng, n, l, d);
    let next: Vec<u32> = (0..n).map(|_| rng.random_range(0..l as u32)).collect();
    let theta: Vec<f64> = (0..d).map(|_| rng.random::<f64>() - 0.5).collect();
    let (lambda, mu) = (0.7, -0.4);
    let mut w = theta.clone();
    w.extend([lambda, mu]);
    let params = AlMrfParams::al_mrf().check().unwrap();
    let model = AlMrf::from_weights(d, &params, w.clone()).unwrap();
    let nodes: Vec<u32> = (0..n as u32).collect();
    let step = model
        .step_mrf(&mdp, 0, Some(std::slice::from_ref(&next)), &nodes)
        .unwrap();
    let (l0, l1) = (mdp.layer(0), mdp.layer(1));
    let k = |layer: &Layer, i: usize, j: usize| -> f64 {
        if i == j {
            1.0
        } else {
            layer.graph().weight(i, j).unwrap_or(0.0)
        }
    };
    // K_{π′}(s′, s″) on layer 1, straight from the definition.
    let kp =
        |s1: usize, s2: usize| k(l1, s1, s2) * kappa[next[s1] as usize * l + next[s2] as usize];
    let tkt = |i: usize, a: usize, j: usize, b: usize| -> f64 {
        let (ti, pi) = l0.successors(l0.row(i, a));
        let (tj, pj) = l0.successors(l0.row(j, b));
        let mut v = 0.0;
        for (&s1, &p1) in ti.iter().zip(pi) {
            for (&s2, &p2) in tj.iter().zip(pj) {
                v += p1 * p2 * kp(s1 as usize, s2 as usize);
            }
        }
        v
    };
    let phi0 = mdp
        .feature_expectations(&[vec![0; n], next.clone()])
        .unwrap();
    let mut x = vec![0u32; n];
    for code in 0..l.pow(n as u32) {
        let mut c = code;
        for xi in x.iter_mut() {
            *xi = (c % l) as u32;
            c /= l;
        }
        let mut want = 0.0;
        for i in 0..n {
            let a = x[i] as usize;
            let r = l0.row(i, a);
            want += (0..d).map(|q| theta[q] * phi0[0][r * d + q]).sum::<f64>();
            want += mu * tkt(i, a, i, a);
            for j in i + 1..n {
                let b = x[j] as usize;
                want += lambda * k(l0, i, j) * kappa[a * l + b] + mu * tkt(i, a, j, b);
            }
        }
        let got = step.score(&w, &x);
        assert!(
            (got - want).abs() < 1e-10,
            "labelling {x:?}: {got} vs {want}"
        );
    }
}

#[test]
fn action_kernel_errors_are_typed() {
    let l0 = Layer::new(
        &[2, 3],
        1,
        vec![0.0; 5],
        vec![Vec::new(); 5],
        Graph::empty(2).unwrap(),
    )
    .unwrap();
    assert!(matches!(
        l0.clone().with_action_kernel(vec![1.0; 4]),
        Err(ApprenticeError::InvalidParameter { .. })
    ));
    let l1 = Layer::new(
        &[2, 2],
        1,
        vec![0.0; 4],
        vec![Vec::new(); 4],
        Graph::empty(2).unwrap(),
    )
    .unwrap();
    assert!(matches!(
        l1.clone().with_action_kernel(vec![1.0; 3]),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    assert!(matches!(
        l1.clone().with_action_kernel(vec![1.0, 0.2, 0.3, 1.0]),
        Err(ApprenticeError::InvalidParameter { .. })
    ));
    assert!(matches!(
        l1.with_action_kernel(vec![1.0, f64::NAN, f64::NAN, 1.0]),
        Err(ApprenticeError::NonFinite { .. })
    ));
}

/// Measurement (ignored; run with `cargo test --release -p apprentice --test integration
/// measure_full_label_gridworld -- --ignored --nocapture`): AL-MRF learned from *every* state
/// of smooth 8 × 8 grids labelled by the optimal policy, then planned with Algorithm 2, as the
/// fraction of V* its plan reaches, for three likelihood settings: pseudo-likelihood at
/// l2 = 0.1 for θ, λ, μ; pseudo-likelihood with l2 = 10 on λ and μ; mean field at l2 = 0.1.
#[test]
#[ignore]
fn measure_full_label_gridworld_plans() {
    use apprentice::LargeComponents;
    use envs::GridFamilyParams;
    let fam = GridFamilyParams::smooth(8, 8).check().unwrap();
    let settings = [
        (
            "pseudo-likelihood, l2 0.1",
            LargeComponents::PseudoLikelihood,
            0.1,
        ),
        (
            "pseudo-likelihood, l2 10 on λ, μ",
            LargeComponents::PseudoLikelihood,
            10.0,
        ),
        ("mean field, l2 0.1", LargeComponents::MeanField, 0.1),
    ];
    for seed in 0..6u64 {
        let grid = fam.sample(&mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
        let fm = grid.mdp();
        let (s_n, a_n) = (fm.num_states(), fm.num_actions());
        let mut phi = vec![0.0; s_n * a_n * s_n];
        for s in (0..s_n).filter(|&s| !grid.terminal()[s]) {
            for a in 0..a_n {
                let (to, p) = fm.successors(s, a);
                for (&s2, &pr) in to.iter().zip(p) {
                    phi[(s * a_n + a) * s_n + s2 as usize] += pr;
                }
            }
        }
        let mdp = LayeredMdp::from_finite_mdp(fm, s_n, &phi, grid.graph()).unwrap();
        let truth = vec![fm.reward_table(); mdp.horizon()];
        let (expert, _) = mdp.optimal_policy(&truth).unwrap();
        let v_star = mdp.policy_value(&truth, &expert).unwrap();
        let labels = ExpertLabels::full(&expert);
        for (name, large, l2_pair) in settings {
            let params = AlMrfParams::al_mrf()
                .l2_theta(0.1)
                .l2_lambda(l2_pair)
                .l2_mu(l2_pair)
                .likelihood(LikelihoodParams::new().large(large))
                .check()
                .unwrap();
            let model = AlMrf::learn(&[(&mdp, &labels)], &params).unwrap();
            let plan = model.plan(&mdp).unwrap();
            let v = mdp.policy_value(&truth, &plan.policy).unwrap();
            println!(
                "grid {seed}, {name}: V/V* = {:.3} (λ = {:.3}, μ = {:.3})",
                v / v_star,
                model.lambda(),
                model.mu()
            );
        }
    }
}
