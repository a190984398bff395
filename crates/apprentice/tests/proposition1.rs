//! Proposition 1, our reading (module docs of `apprentice::almrf`): the maximum-likelihood
//! general AL-MRF matches the expert's moments `E[K_π]`, `E[T_π K_{π′} T_πᵀ]`, `E[R_π]`
//! entrywise, and therefore has the expert's minimum regularised RKHS Bellman error
//! `min_c E[BE_c(π)]`, `BE_c(π) = cᵀ(K_π + γ² T_π K_{π′} T_πᵀ)c − 2cᵀR_π + ρ‖c‖²`.
//!
//! What can fail: `BE_c` is linear in the three moments, so once they match, the equal minima
//! follow algebraically — the tests' content is that maximum likelihood of the general
//! parametrisation does match every entry (to 1e-6) while the fitted distribution differs from
//! the expert's (total variation > 0.05), that the minima computed from the two distributions'
//! own samples agree, and that a distribution that does not match the moments (uniform) has a
//! clearly different minimum.

use apprentice::{
    AlMrf, AlMrfParams, ExpertLabels, FitParams, Layer, LayeredMdp, LikelihoodParams,
    Parametrisation,
};
use mrf_graph::Graph;
use nalgebra::{DMatrix, DVector};
use rand::rngs::ChaCha8Rng;
use rand::{Rng, RngExt, SeedableRng};

use crate::almrf::{labellings, tkt};

/// Two layers: `n0` states with 2–3 actions, then `n1`; features `φ(s, a) = e_a ∈ R^3` (so the
/// per-state θ blocks can pin every state's action marginal); random graphs and successors.
fn two_layer_mdp<R: Rng + ?Sized>(rng: &mut R, n0: usize, n1: usize, gamma: f64) -> LayeredMdp {
    let d = 3;
    let layer = |rng: &mut R, n: usize, next: Option<usize>| -> Layer {
        let labels: Vec<u32> = (0..n).map(|_| rng.random_range(2..=3)).collect();
        let mut features = Vec::new();
        let mut successors = Vec::new();
        for &l in &labels {
            for a in 0..l as usize {
                let mut f = [0.0; 3];
                f[a] = 1.0;
                features.extend_from_slice(&f);
                successors.push(match next {
                    None => vec![],
                    Some(n2) => {
                        let s = rng.random_range(0..n2 as u32);
                        if rng.random::<f64>() < 0.5 {
                            vec![(s, 1.0)]
                        } else {
                            let s2 = (s + 1 + rng.random_range(0..n2 as u32 - 1)) % n2 as u32;
                            let p = rng.random_range(0.2..0.8);
                            vec![(s, p), (s2, 1.0 - p)]
                        }
                    }
                });
            }
        }
        let mut edges = Vec::new();
        for i in 0..n as u32 {
            for j in i + 1..n as u32 {
                if rng.random::<f64>() < 0.6 {
                    edges.push((i, j, rng.random_range(0.2..1.0)));
                }
            }
        }
        Layer::new(
            &labels,
            d,
            features,
            successors,
            Graph::from_edges(n, &edges).unwrap(),
        )
        .unwrap()
    };
    let l0 = layer(rng, n0, Some(n1));
    let l1 = layer(rng, n1, None);
    LayeredMdp::new(d, gamma, vec![l0, l1], vec![1.0 / n0 as f64; n0]).unwrap()
}

/// The moments of a distribution `p` over the labellings `xs` of layer 0, with π′ on layer 1
/// and the reward table `r` (rows of layer 0): `(E[K_π], E[T_π K_{π′} T_πᵀ], E[R_π])`, from the
/// definitions.
fn moments(
    mdp: &LayeredMdp,
    pi1: &[u32],
    r: &[f64],
    xs: &[Vec<u32>],
    p: &[f64],
) -> (DMatrix<f64>, DMatrix<f64>, DVector<f64>) {
    let l = mdp.layer(0);
    let n = l.num_states();
    let mut k = DMatrix::zeros(n, n);
    let mut m = DMatrix::zeros(n, n);
    let mut rv = DVector::zeros(n);
    for (x, &px) in xs.iter().zip(p) {
        for i in 0..n {
            rv[i] += px * r[l.row(i, x[i] as usize)];
            for j in 0..n {
                let kij = if i == j {
                    1.0
                } else if x[i] == x[j] {
                    l.graph().weight(i, j).unwrap_or(0.0)
                } else {
                    0.0
                };
                k[(i, j)] += px * kij;
                m[(i, j)] += px * tkt(mdp, 0, pi1, i, x[i] as usize, j, x[j] as usize);
            }
        }
    }
    (k, m, rv)
}

/// `min_c cᵀ(K + γ² M + ρI)c − 2cᵀR = −Rᵀ(K + γ² M + ρI)⁻¹R` (Cholesky solve).
fn min_bellman_error(
    k: &DMatrix<f64>,
    m: &DMatrix<f64>,
    r: &DVector<f64>,
    gamma: f64,
    rho: f64,
) -> f64 {
    let n = k.nrows();
    let a = k + m * (gamma * gamma) + DMatrix::identity(n, n) * rho;
    let chol = a
        .cholesky()
        .expect("K + γ²M + ρI is positive definite by the choice of ρ");
    let c = chol.solve(r);
    -r.dot(&c)
}

fn normalise(v: Vec<f64>) -> Vec<f64> {
    let z: f64 = v.iter().sum();
    v.into_iter().map(|x| x / z).collect()
}

fn params_without_lambda() -> apprentice::ValidAlMrfParams {
    AlMrfParams::al_mrf()
        .lambda(false)
        .parametrisation(Parametrisation::General)
        .l2_theta(0.0)
        .layers(Some(vec![0]))
        .fit(
            FitParams::new()
                .gradient_tolerance(1e-11)
                .max_iterations(5000),
        )
        .check()
        .unwrap()
}

#[test]
fn maximum_likelihood_matches_the_experts_moments_and_minimum_bellman_error() {
    let mut rng = ChaCha8Rng::seed_from_u64(61);
    for trial in 0..3 {
        let gamma = 0.9;
        let mdp = two_layer_mdp(&mut rng, 5, 4, gamma);
        let l0 = mdp.layer(0);
        let l1 = mdp.layer(1);
        let pi1: Vec<u32> = (0..l1.num_states())
            .map(|s| rng.random_range(0..l1.num_labels(s) as u32))
            .collect();
        let r: Vec<f64> = (0..l0.num_rows())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let xs = labellings(&l0.label_counts());
        // The expert: a random full-support distribution over labellings, outside the model's
        // family (each labelling its own log-weight), so the fit cannot just reproduce it.
        let expert = normalise(
            xs.iter()
                .map(|_| (2.0 * rng.random_range(-1.0..1.0f64)).exp())
                .collect(),
        );
        let labels: Vec<ExpertLabels> = xs
            .iter()
            .map(|x| ExpertLabels {
                labels: vec![
                    x.iter().map(|&a| Some(a)).collect(),
                    pi1.iter().map(|&a| Some(a)).collect(),
                ],
            })
            .collect();
        let data: Vec<(&LayeredMdp, &ExpertLabels, f64)> = labels
            .iter()
            .zip(&expert)
            .map(|(l, &p)| (&mdp, l, p))
            .collect();
        let params = AlMrfParams::al_mrf()
            .parametrisation(Parametrisation::General)
            .l2_theta(0.0)
            .l2_lambda(0.0)
            .l2_mu(0.0)
            .layers(Some(vec![0]))
            .likelihood(LikelihoodParams::new().exact_limit(1 << 12))
            .fit(
                FitParams::new()
                    .gradient_tolerance(1e-11)
                    .max_iterations(5000),
            )
            .check()
            .unwrap();
        let model = AlMrf::learn_weighted(&data, &params).unwrap();
        assert_eq!(model.report().mean_field_components, 0);
        assert_eq!(model.report().pseudo_likelihood_components, 0);
        // The model's distribution over layer 0's labellings, by enumeration.
        let step = model
            .step_mrf(&mdp, 0, Some(std::slice::from_ref(&pi1)), &[0, 1, 2, 3, 4])
            .unwrap();
        let scores: Vec<f64> = xs.iter().map(|x| step.score(model.weights(), x)).collect();
        let top = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let fitted = normalise(scores.iter().map(|s| (s - top).exp()).collect());
        let uniform = vec![1.0 / xs.len() as f64; xs.len()];

        let (ke, me, re) = moments(&mdp, &pi1, &r, &xs, &expert);
        let (kp, mp, rp) = moments(&mdp, &pi1, &r, &xs, &fitted);
        let (ku, mu, ru) = moments(&mdp, &pi1, &r, &xs, &uniform);
        let diff = |a: &DMatrix<f64>, b: &DMatrix<f64>| (a - b).abs().max();
        assert!(
            diff(&ke, &kp) < 1e-6,
            "trial {trial}: E[K_π] {}",
            diff(&ke, &kp)
        );
        assert!(
            diff(&me, &mp) < 1e-6,
            "trial {trial}: E[TKT] {}",
            diff(&me, &mp)
        );
        assert!((&re - &rp).abs().max() < 1e-6, "trial {trial}: E[R_π]");
        // The fit is not the expert itself (the test is not trivial).
        let tv: f64 = expert
            .iter()
            .zip(&fitted)
            .map(|(a, b)| (a - b).abs())
            .sum::<f64>()
            / 2.0;
        assert!(tv > 0.05, "trial {trial}: fitted = expert (TV {tv})");
        // ρ by Gershgorin: |K_ij| ≤ 1 and |(TKTᵀ)_ij| ≤ n1 for every policy, so this ρ makes
        // K + γ²M + ρI positive definite for every distribution.
        let n = l0.num_states() as f64;
        let rho = 1.0 + n * (1.0 + gamma * gamma * l1.num_states() as f64);
        let be_e = min_bellman_error(&ke, &me, &re, gamma, rho);
        let be_p = min_bellman_error(&kp, &mp, &rp, gamma, rho);
        let be_u = min_bellman_error(&ku, &mu, &ru, gamma, rho);
        assert!(
            (be_e - be_p).abs() < 1e-6,
            "trial {trial}: {be_e} vs {be_p}"
        );
        assert!(
            (be_e - be_u).abs() > 1e-2 * be_e.abs(),
            "trial {trial}: uniform {be_u} vs expert {be_e}"
        );
        // Without the pairwise multipliers (λ switched off) the fit matches the marginals,
        // hence E[R_π], but not the pairwise moments: they are what λ_ij and μ_ij buy.
        let unary_only = AlMrf::learn_weighted(&data, &params_without_lambda()).unwrap();
        let step_u = unary_only
            .step_mrf(&mdp, 0, Some(std::slice::from_ref(&pi1)), &[0, 1, 2, 3, 4])
            .unwrap();
        let su: Vec<f64> = xs
            .iter()
            .map(|x| step_u.score(unary_only.weights(), x))
            .collect();
        let top_u = su.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let product = normalise(su.iter().map(|s| (s - top_u).exp()).collect());
        let (k1, m1, r1) = moments(&mdp, &pi1, &r, &xs, &product);
        assert!((&re - &r1).abs().max() < 1e-6, "trial {trial}: marginals");
        assert!(
            diff(&ke, &k1).max(diff(&me, &m1)) > 1e-3,
            "trial {trial}: pairwise moments matched without λ, μ"
        );
        eprintln!(
            "trial {trial}: BE expert {be_e:.6}, fitted {be_p:.6}, uniform {be_u:.6}, TV {tv:.3}"
        );
    }
}
