//! LSTD and LSTD-Q against numpy's golden solutions, the projected Bellman equation, exact
//! tabular values, and each other (dense vs sparse, terminated vs zeroed rows).

use faer::linalg::solvers::Solve;
use faer::sparse::{SparseRowMat, Triplet};
use faer::{Col, ColRef, Mat, MatRef, Side};
use proptest::prelude::*;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rl_core::{
    Dataset, LstdData, LstdDataRef, LstdParams, OneHot, OneHotStateAction, RlError, Transition,
    fitted_backward_induction, lstd, lstd_sparse, td_residuals, transitions_by_step,
};

/// `max |a − b| / max |b|`.
fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b
        .iter()
        .fold(0.0f64, |m, x| m.max(x.abs()))
        .max(f64::MIN_POSITIVE);
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

fn rows_to_mat(rows: &[Vec<f64>]) -> Mat<f64> {
    Mat::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

fn to_csr(m: MatRef<'_, f64>) -> SparseRowMat<usize, f64> {
    let mut trip = Vec::new();
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            if m[(i, j)] != 0.0 {
                trip.push(Triplet::new(i, j, m[(i, j)]));
            }
        }
    }
    SparseRowMat::try_new_from_triplets(m.nrows(), m.ncols(), &trip).unwrap()
}

/// The golden data of `tests/data/lstd.json`: random Φ (300 × 6), Φ′ with 5 % absorbing rows
/// already zeroed, r, γ = 0.95, and numpy's solutions (see
/// `shared/data/golden/README.md`: "numpy, plain and nested (projected) LSTD").
struct Golden {
    gamma: f64,
    phi: Mat<f64>,
    phi_next: Mat<f64>,
    r: Vec<f64>,
    json: serde_json::Value,
}

fn golden() -> Golden {
    let json: serde_json::Value =
        serde_json::from_str(include_str!("data/lstd.json")).expect("lstd.json parses");
    let mat = |key: &str| {
        let rows: Vec<Vec<f64>> = serde_json::from_value(json[key].clone()).unwrap();
        rows_to_mat(&rows)
    };
    Golden {
        gamma: json["gamma"].as_f64().unwrap(),
        phi: mat("phi"),
        phi_next: mat("phi_next"),
        r: serde_json::from_value(json["r"].clone()).unwrap(),
        json,
    }
}

impl Golden {
    fn solution(&self, key: &str) -> Vec<f64> {
        serde_json::from_value(self.json[key].clone()).unwrap()
    }

    /// The absorbing rows (Φ′ row zero) as terminated flags.
    fn absorbing(&self) -> Vec<bool> {
        (0..self.phi_next.nrows())
            .map(|i| (0..self.phi_next.ncols()).all(|j| self.phi_next[(i, j)] == 0.0))
            .collect()
    }
}

/// `Φᵀ(r + γDΦ′w − Φw) − λw`, computed here with faer products from the raw data.
fn projected_bellman_residual(
    phi: MatRef<'_, f64>,
    phi_next: MatRef<'_, f64>,
    r: &[f64],
    terminated: &[bool],
    gamma: f64,
    lambda: f64,
    w: &[f64],
) -> Vec<f64> {
    let w = ColRef::from_slice(w);
    let v = phi * w;
    let next = phi_next * w;
    let delta = Col::<f64>::from_fn(r.len(), |i| {
        r[i] + if terminated[i] { 0.0 } else { gamma * next[i] } - v[i]
    });
    let g = phi.transpose() * &delta;
    (0..w.nrows()).map(|j| g[j] - lambda * w[j]).collect()
}

#[test]
fn golden_ridge_solutions() {
    let g = golden();
    let n = g.phi.nrows();
    let none = vec![false; n];
    let absorbing = g.absorbing();
    assert!(absorbing.iter().filter(|&&t| t).count() > 5);
    for (lambda, key) in [
        (0.0, "plain_ridge_0.0"),
        (1e-6, "plain_ridge_1e-06"),
        (1e-2, "plain_ridge_0.01"),
    ] {
        let expect = g.solution(key);
        let params = LstdParams::new(g.gamma).ridge(lambda).check().unwrap();
        let sol = lstd(g.phi.as_ref(), g.phi_next.as_ref(), &g.r, &none, &params).unwrap();
        assert!(
            rel_err(&sol.weights, &expect) < 1e-9,
            "{key}: {:?}",
            sol.weights
        );
        assert!(sol.system_residual < 1e-12);
        assert!(sol.pivot_ratio.unwrap() > 1e-6);
        // Flagging the absorbing rows as terminated changes nothing (they are zero already).
        let flagged = lstd(
            g.phi.as_ref(),
            g.phi_next.as_ref(),
            &g.r,
            &absorbing,
            &params,
        )
        .unwrap();
        assert!(rel_err(&flagged.weights, &expect) < 1e-9);
        // Nor does the sparse solver.
        let (p, q) = (to_csr(g.phi.as_ref()), to_csr(g.phi_next.as_ref()));
        let sparse = lstd_sparse(p.as_ref(), q.as_ref(), &g.r, &none, &params).unwrap();
        assert!(rel_err(&sparse.weights, &expect) < 1e-9, "sparse {key}");
        // The solution satisfies the regularised projected Bellman equation.
        let res = projected_bellman_residual(
            g.phi.as_ref(),
            g.phi_next.as_ref(),
            &g.r,
            &none,
            g.gamma,
            lambda,
            &sol.weights,
        );
        let scale = (g.phi.transpose() * ColRef::from_slice(&g.r)).norm_max();
        assert!(res.iter().all(|x| x.abs() < 1e-11 * scale), "{res:?}");
    }
}

#[test]
fn golden_nested_solution() {
    // README: "nested LSTD with λ₁ = 1e-8, λ₂ = 1e-6", key `nested_l1_1e-8_l2_1e-6`: λ₂ is the
    // projection (operator) ridge, λ₁ the fixed-point ridge.
    let g = golden();
    let expect = g.solution("nested_l1_1e-8_l2_1e-6");
    let none = vec![false; g.phi.nrows()];
    let params = LstdParams::new(g.gamma).nested(1e-6, 1e-8).check().unwrap();
    let sol = lstd(g.phi.as_ref(), g.phi_next.as_ref(), &g.r, &none, &params).unwrap();
    assert!(
        rel_err(&sol.weights, &expect) < 1e-9,
        "{:?} vs {expect:?}",
        sol.weights
    );
    let (p, q) = (to_csr(g.phi.as_ref()), to_csr(g.phi_next.as_ref()));
    let sparse = lstd_sparse(p.as_ref(), q.as_ref(), &g.r, &none, &params).unwrap();
    assert!(rel_err(&sparse.weights, &expect) < 1e-9);
    // The swapped placement is a different estimator (it misses the golden by ~3e-8).
    let swapped = LstdParams::new(g.gamma).nested(1e-8, 1e-6).check().unwrap();
    let other = lstd(g.phi.as_ref(), g.phi_next.as_ref(), &g.r, &none, &swapped).unwrap();
    assert!(rel_err(&other.weights, &expect) > 1e-9);
}

/// Random dense data with a few terminated rows.
fn random_data(seed: u64, n: usize, d: usize) -> (Mat<f64>, Mat<f64>, Vec<f64>, Vec<bool>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let phi = Mat::from_fn(n, d, |_, _| rng.random_range(-1.0..1.0));
    let phi_next = Mat::from_fn(n, d, |_, _| rng.random_range(-1.0..1.0));
    let r = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let term = (0..n).map(|_| rng.random_bool(0.15)).collect();
    (phi, phi_next, r, term)
}

fn zero_terminated(phi_next: &Mat<f64>, term: &[bool]) -> Mat<f64> {
    let mut z = phi_next.clone();
    for i in (0..z.nrows()).filter(|&i| term[i]) {
        z.row_mut(i).fill(0.0);
    }
    z
}

#[test]
fn nested_matches_the_explicit_two_level_problem() {
    // Independent derivation with the n × n ridge projection Π = Φ(ΦᵀΦ + λ_p I)⁻¹Φᵀ:
    // w = argmin ‖(Φ − γΠDΦ′)w − r‖² + λ_f‖w‖², solved by its normal equations.
    let (n, d, gamma) = (40, 5, 0.9);
    let (lp, lf) = (0.3, 0.05);
    let (phi, phi_next, r, term) = random_data(11, n, d);
    let dq = zero_terminated(&phi_next, &term);
    let c = phi.transpose() * &phi + Mat::<f64>::identity(d, d) * faer::Scale(lp);
    let c_inv_phit = c
        .llt(Side::Lower)
        .unwrap()
        .solve(phi.transpose().to_owned());
    let proj = &phi * &c_inv_phit;
    let b = &phi - (&proj * &dq) * faer::Scale(gamma);
    let lhs = b.transpose() * &b + Mat::<f64>::identity(d, d) * faer::Scale(lf);
    let rhs = b.transpose() * ColRef::from_slice(&r);
    let expect = lhs.llt(Side::Lower).unwrap().solve(rhs.as_mat());
    let expect: Vec<f64> = (0..d).map(|j| expect[(j, 0)]).collect();
    let params = LstdParams::new(gamma).nested(lp, lf).check().unwrap();
    let sol = lstd(phi.as_ref(), phi_next.as_ref(), &r, &term, &params).unwrap();
    assert!(
        rel_err(&sol.weights, &expect) < 1e-10,
        "{:?} vs {expect:?}",
        sol.weights
    );

    // Both ridges 0: nested LSTD is plain LSTD.
    let nested0 = LstdParams::new(gamma).nested(0.0, 0.0).check().unwrap();
    let plain0 = LstdParams::new(gamma).check().unwrap();
    let a = lstd(phi.as_ref(), phi_next.as_ref(), &r, &term, &nested0).unwrap();
    let p = lstd(phi.as_ref(), phi_next.as_ref(), &r, &term, &plain0).unwrap();
    assert!(rel_err(&a.weights, &p.weights) < 1e-9);
}

#[test]
fn td_residuals_are_the_bellman_residuals() {
    let (phi, phi_next, r, term) = random_data(5, 30, 4);
    let w = [0.5, -1.0, 0.25, 2.0];
    let data = LstdDataRef {
        phi: phi.as_ref(),
        phi_next: phi_next.as_ref(),
        rewards: &r,
        terminated: &term,
    };
    let delta = td_residuals(&data, 0.8, &w).unwrap();
    for i in 0..30 {
        let v: f64 = (0..4).map(|j| phi[(i, j)] * w[j]).sum();
        let vn: f64 = (0..4).map(|j| phi_next[(i, j)] * w[j]).sum();
        let expect = r[i] + if term[i] { 0.0 } else { 0.8 * vn } - v;
        assert!((delta[i] - expect).abs() < 1e-13);
    }
    assert!(matches!(
        td_residuals(&data, 0.8, &w[..3]),
        Err(RlError::LengthMismatch { .. })
    ));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Terminated rows of Φ′ are ignored: the same as zeroing them by hand and flagging
    /// nothing, whatever (even NaN) they hold; non-terminated (e.g. truncated) rows bootstrap.
    #[test]
    fn terminated_rows_are_zeroed(seed in any::<u64>(), n in 8usize..40, d in 1usize..6,
                                  lambda in 0.0f64..0.5, nested in any::<bool>()) {
        let (phi, phi_next, r, term) = random_data(seed, n, d);
        let gamma = 0.9;
        let params = if nested {
            LstdParams::new(gamma).nested(lambda + 1e-3, lambda)
        } else {
            LstdParams::new(gamma).ridge(lambda + 1e-3)
        }.check().unwrap();
        let flagged = lstd(phi.as_ref(), phi_next.as_ref(), &r, &term, &params).unwrap();
        let zeroed = zero_terminated(&phi_next, &term);
        let none = vec![false; n];
        let by_hand = lstd(phi.as_ref(), zeroed.as_ref(), &r, &none, &params).unwrap();
        prop_assert!(rel_err(&flagged.weights, &by_hand.weights) < 1e-10);
        let mut garbage = phi_next.clone();
        for i in (0..n).filter(|&i| term[i]) {
            garbage.row_mut(i).fill(f64::NAN);
        }
        let ignored = lstd(phi.as_ref(), garbage.as_ref(), &r, &term, &params).unwrap();
        prop_assert!(rel_err(&ignored.weights, &by_hand.weights) < 1e-10);
        // And the ridge solution satisfies Φᵀ(r + γDΦ′w − Φw) = λw.
        if !nested {
            let res = projected_bellman_residual(phi.as_ref(), phi_next.as_ref(), &r, &term,
                                                 gamma, lambda + 1e-3, &flagged.weights);
            let scale = (phi.transpose() * ColRef::from_slice(&r)).norm_max().max(1e-3);
            prop_assert!(res.iter().all(|x| x.abs() < 1e-9 * scale), "{:?}", res);
        }
    }

    /// Sparse and dense solvers agree, for ridge and nested LSTD.
    #[test]
    fn sparse_and_dense_agree(seed in any::<u64>(), n in 10usize..60, d in 1usize..10,
                              density in 0.1f64..0.8, nested in any::<bool>()) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let sparse = |rng: &mut ChaCha8Rng| Mat::<f64>::from_fn(n, d, |_, _| {
            if rng.random_bool(density) { rng.random_range(-1.0..1.0) } else { 0.0 }
        });
        let phi = sparse(&mut rng);
        let phi_next = sparse(&mut rng);
        let r: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let term: Vec<bool> = (0..n).map(|_| rng.random_bool(0.2)).collect();
        let params = if nested {
            LstdParams::new(0.95).nested(1e-2, 1e-4)
        } else {
            LstdParams::new(0.95).ridge(1e-2)
        }.check().unwrap();
        let dense = lstd(phi.as_ref(), phi_next.as_ref(), &r, &term, &params).unwrap();
        let (p, q) = (to_csr(phi.as_ref()), to_csr(phi_next.as_ref()));
        let sp = lstd_sparse(p.as_ref(), q.as_ref(), &r, &term, &params).unwrap();
        prop_assert!(rel_err(&sp.weights, &dense.weights) < 1e-9,
                     "{:?} vs {:?}", sp.weights, dense.weights);
    }
}

/// A small MDP whose transition probabilities are multiples of 1/4: `slots[s][a]` lists four
/// successors (`None` = the episode terminates), each with probability 1/4, so that a dataset
/// with one transition per slot has exactly the expected moments.
struct QuarterMdp {
    slots: Vec<Vec<[Option<usize>; 4]>>,
    reward: Vec<Vec<f64>>,
}

fn quarter_mdp(seed: u64, s: usize, a: usize) -> QuarterMdp {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let slots = (0..s)
        .map(|_| {
            (0..a)
                .map(|_| {
                    std::array::from_fn(|_| (!rng.random_bool(0.1)).then(|| rng.random_range(0..s)))
                })
                .collect()
        })
        .collect();
    let reward = (0..s)
        .map(|_| (0..a).map(|_| rng.random_range(-1.0..1.0)).collect())
        .collect();
    QuarterMdp { slots, reward }
}

impl QuarterMdp {
    /// One transition per slot of `(s, a)`, at step `t`.
    fn transitions(&self, s: usize, a: usize, t: usize) -> Vec<Transition<usize, usize>> {
        self.slots[s][a]
            .iter()
            .map(|&next| Transition {
                obs: s,
                action: a,
                reward: self.reward[s][a],
                next_obs: next.unwrap_or(0),
                terminated: next.is_none(),
                // Truncated transitions still bootstrap: mark a few to check it.
                truncated: next.is_some_and(|x| x % 2 == 1),
                t,
            })
            .collect()
    }

    /// `Σ_{s′} P(s′|s,a) f(s′)` (terminal successors count 0).
    fn expect(&self, s: usize, a: usize, f: impl Fn(usize) -> f64) -> f64 {
        self.slots[s][a]
            .iter()
            .flatten()
            .map(|&x| 0.25 * f(x))
            .sum()
    }
}

#[test]
fn tabular_lstd_and_lstd_q_equal_the_exact_values() {
    let (ns, na, gamma) = (6, 3, 0.9);
    let mdp = quarter_mdp(3, ns, na);
    let pi: Vec<usize> = (0..ns).map(|s| (s * 7 + 1) % na).collect();
    // Stochastic policy for the expected next features.
    let probs: Vec<Vec<f64>> = (0..ns)
        .map(|s| {
            let raw: Vec<f64> = (0..na).map(|a| 1.0 + ((s + 2 * a) % 3) as f64).collect();
            let z: f64 = raw.iter().sum();
            raw.iter().map(|x| x / z).collect()
        })
        .collect();

    // References by iterating the Bellman equations (contraction 0.9^2000 ≈ 1e-92).
    let mut v = vec![0.0; ns];
    let mut q = vec![vec![0.0; na]; ns];
    let mut qe = vec![vec![0.0; na]; ns];
    for _ in 0..2000 {
        v = (0..ns)
            .map(|s| mdp.reward[s][pi[s]] + gamma * mdp.expect(s, pi[s], |x| v[x]))
            .collect();
        q = (0..ns)
            .map(|s| {
                (0..na)
                    .map(|a| mdp.reward[s][a] + gamma * mdp.expect(s, a, |x| q[x][pi[x]]))
                    .collect()
            })
            .collect();
        qe = (0..ns)
            .map(|s| {
                (0..na)
                    .map(|a| {
                        mdp.reward[s][a]
                            + gamma
                                * mdp.expect(s, a, |x| {
                                    (0..na).map(|b| probs[x][b] * qe[x][b]).sum::<f64>()
                                })
                    })
                    .collect()
            })
            .collect();
    }

    let params = LstdParams::new(gamma).check().unwrap();
    // LSTD (state values) from on-policy data.
    let on_policy = Dataset::from_episodes((0..ns).map(|s| mdp.transitions(s, pi[s], 0)).collect());
    let data = LstdData::from_dataset(&on_policy, &OneHot { n: ns });
    // Truncated transitions keep φ(s′); terminated ones are zero.
    for (i, tr) in on_policy.transitions().iter().enumerate() {
        let row: Vec<f64> = (0..ns).map(|j| data.phi_next()[(i, j)]).collect();
        let expect: Vec<f64> = (0..ns)
            .map(|j| (!tr.terminated && j == tr.next_obs) as u8 as f64)
            .collect();
        assert_eq!(row, expect);
        assert_eq!(data.terminated()[i], tr.terminated);
    }
    let w = data.solve(&params).unwrap().weights;
    assert!(rel_err(&w, &v) < 1e-10, "{w:?} vs {v:?}");

    // LSTD-Q from data covering every pair, next action π(s′).
    let all: Dataset<usize, usize> = Dataset::from_episodes(
        (0..ns)
            .flat_map(|s| (0..na).map(move |a| (s, a)))
            .map(|(s, a)| mdp.transitions(s, a, 0))
            .collect(),
    );
    let sa = OneHotStateAction {
        num_states: ns,
        num_actions: na,
    };
    let qd = LstdData::q_from_dataset(&all, &sa, |&s, _| pi[s]);
    let wq = qd.solve(&params).unwrap().weights;
    let q_flat: Vec<f64> = q.iter().flatten().copied().collect();
    assert!(rel_err(&wq, &q_flat) < 1e-10);

    // LSTD-Q with the policy-weighted next features Σ_a π(a|s′)φ(s′, a).
    let actions: Vec<usize> = (0..na).collect();
    let qed =
        LstdData::q_expected_from_transitions(all.transitions(), &sa, &actions, |&s, _, out| {
            out.copy_from_slice(&probs[s])
        });
    let wqe = qed.solve(&params).unwrap().weights;
    let qe_flat: Vec<f64> = qe.iter().flatten().copied().collect();
    assert!(rel_err(&wqe, &qe_flat) < 1e-10);
}

#[test]
fn fitted_backward_induction_is_exact_finite_horizon_evaluation() {
    let (ns, na, h, gamma) = (5, 2, 6, 0.95);
    let mdp = quarter_mdp(8, ns, na);
    let pi: Vec<Vec<usize>> = (0..h)
        .map(|t| (0..ns).map(|s| (s + t) % na).collect())
        .collect();
    // Reference: V_H = 0, V_t(s) = R(s, π_t(s)) + γ Σ P(s′|s, π_t(s)) V_{t+1}(s′);
    // Q_t(s, a) = R(s, a) + γ Σ P(s′|s, a) V_{t+1}(s′).
    let mut v = vec![vec![0.0; ns]; h + 1];
    let mut q = vec![vec![0.0; ns * na]; h];
    for t in (0..h).rev() {
        for s in 0..ns {
            for a in 0..na {
                q[t][s * na + a] = mdp.reward[s][a] + gamma * mdp.expect(s, a, |x| v[t + 1][x]);
            }
            v[t][s] = q[t][s * na + pi[t][s]];
        }
    }
    let params = LstdParams::new(gamma).check().unwrap();

    // Exact expected data per step: Φ_t = I, Φ′_t = P^{π_t}, r_t = R^{π_t}.
    let eye = Mat::<f64>::identity(ns, ns);
    let mut nexts = Vec::new();
    let mut rewards = Vec::new();
    for t in 0..h {
        nexts.push(Mat::<f64>::from_fn(ns, ns, |s, x| {
            mdp.slots[s][pi[t][s]]
                .iter()
                .filter(|&&n| n == Some(x))
                .count() as f64
                * 0.25
        }));
        rewards.push((0..ns).map(|s| mdp.reward[s][pi[t][s]]).collect::<Vec<_>>());
    }
    let none = vec![false; ns];
    let steps: Vec<LstdDataRef<'_>> = (0..h)
        .map(|t| LstdDataRef {
            phi: eye.as_ref(),
            phi_next: nexts[t].as_ref(),
            rewards: &rewards[t],
            terminated: &none,
        })
        .collect();
    let fit = fitted_backward_induction(&steps, &params).unwrap();
    assert_eq!(fit.len(), h);
    for t in 0..h {
        assert!(rel_err(&fit[t].weights, &v[t]) < 1e-12, "step {t}");
    }

    // The same from a dataset of sampled transitions (one per quarter slot), LSTD-Q with the
    // next action π_{t+1}(s′), grouped by step.
    let episodes = (0..h)
        .flat_map(|t| (0..ns).flat_map(move |s| (0..na).map(move |a| (t, s, a))))
        .map(|(t, s, a)| mdp.transitions(s, a, t))
        .collect();
    let data: Dataset<usize, usize> = Dataset::from_episodes(episodes);
    let sa = OneHotStateAction {
        num_states: ns,
        num_actions: na,
    };
    let by_step = transitions_by_step(&data, h).unwrap();
    let per_step: Vec<LstdData> = by_step
        .iter()
        .map(|trs| {
            LstdData::q_from_transitions(trs.iter().copied(), &sa, |&s, t| {
                pi.get(t).map_or(0, |rule| rule[s])
            })
        })
        .collect();
    let refs: Vec<_> = per_step.iter().map(LstdData::as_ref).collect();
    let fit_q = fitted_backward_induction(&refs, &params).unwrap();
    for t in 0..h {
        assert!(rel_err(&fit_q[t].weights, &q[t]) < 1e-12, "Q step {t}");
    }
    assert!(matches!(
        transitions_by_step(&data, h - 1),
        Err(RlError::IndexOutOfRange { .. })
    ));
}

#[test]
fn bad_input_gives_typed_errors() {
    let (phi, phi_next, r, term) = random_data(1, 20, 3);
    let ok = LstdParams::new(0.9).ridge(1e-3).check().unwrap();
    let call = |phi: MatRef<'_, f64>, next: MatRef<'_, f64>, r: &[f64], t: &[bool]| {
        lstd(phi, next, r, t, &ok)
    };
    assert!(call(phi.as_ref(), phi_next.as_ref(), &r, &term).is_ok());
    // Shapes.
    assert!(matches!(
        call(phi.as_ref(), phi_next.subrows(0, 19), &r, &term),
        Err(RlError::LengthMismatch {
            expected: 20,
            got: 19,
            ..
        })
    ));
    assert!(matches!(
        call(phi.as_ref(), phi_next.subcols(0, 2), &r, &term),
        Err(RlError::LengthMismatch {
            expected: 3,
            got: 2,
            ..
        })
    ));
    assert!(matches!(
        call(phi.as_ref(), phi_next.as_ref(), &r[1..], &term),
        Err(RlError::LengthMismatch { .. })
    ));
    assert!(matches!(
        call(phi.as_ref(), phi_next.as_ref(), &r, &term[1..]),
        Err(RlError::LengthMismatch { .. })
    ));
    // Empty data: no transitions, or a dataset without transitions.
    assert!(matches!(
        call(phi.subrows(0, 0), phi_next.subrows(0, 0), &[], &[]),
        Err(RlError::Empty { .. })
    ));
    let empty = LstdData::from_dataset(&Dataset::<usize, usize>::new(), &OneHot { n: 3 });
    assert!(empty.is_empty());
    assert!(matches!(empty.solve(&ok), Err(RlError::Empty { .. })));
    // Non-finite features and rewards, located.
    let mut bad = phi.clone();
    bad[(7, 2)] = f64::NAN;
    match call(bad.as_ref(), phi_next.as_ref(), &r, &term) {
        Err(RlError::NonFinite { at, .. }) => assert!(at.contains("transition 7"), "{at}"),
        other => panic!("{other:?}"),
    }
    let live = term.iter().position(|&t| !t).unwrap();
    let mut bad_next = phi_next.clone();
    bad_next[(live, 0)] = f64::INFINITY;
    assert!(matches!(
        call(phi.as_ref(), bad_next.as_ref(), &r, &term),
        Err(RlError::NonFinite { .. })
    ));
    let nested = LstdParams::new(0.9).nested(1e-3, 1e-3).check().unwrap();
    assert!(matches!(
        lstd(phi.as_ref(), bad_next.as_ref(), &r, &term, &nested),
        Err(RlError::NonFinite { .. })
    ));
    let (p, q) = (to_csr(phi.as_ref()), to_csr(bad_next.as_ref()));
    assert!(matches!(
        lstd_sparse(p.as_ref(), q.as_ref(), &r, &term, &ok),
        Err(RlError::NonFinite { .. })
    ));
    let mut bad_r = r.clone();
    bad_r[3] = f64::NAN;
    assert!(matches!(
        call(phi.as_ref(), phi_next.as_ref(), &bad_r, &term),
        Err(RlError::NonFinite { .. })
    ));
    // Parameters.
    for params in [
        LstdParams::new(1.5),
        LstdParams::new(-0.1),
        LstdParams::new(f64::NAN),
        LstdParams::new(0.9).ridge(-1.0),
        LstdParams::new(0.9).ridge(f64::INFINITY),
        LstdParams::new(0.9).nested(-1e-3, 0.0),
        LstdParams::new(0.9).nested(0.0, f64::NAN),
    ] {
        assert!(
            matches!(params.check(), Err(RlError::InvalidParameter { .. })),
            "{params:?}"
        );
    }
    // A singular system: λ = 0 and a feature that is always 0.
    let mut dead = phi.clone();
    dead.col_mut(1).fill(0.0);
    let plain = LstdParams::new(0.9).check().unwrap();
    assert!(matches!(
        lstd(dead.as_ref(), phi_next.as_ref(), &r, &term, &plain),
        Err(RlError::Singular { .. })
    ));
    assert!(matches!(
        lstd(
            dead.as_ref(),
            phi_next.as_ref(),
            &r,
            &term,
            &LstdParams::new(0.9).nested(0.0, 0.0).check().unwrap()
        ),
        Err(RlError::Singular { .. })
    ));
    // Fitted backward induction: no steps, a nested regulariser, a step's bad shape.
    assert!(matches!(
        fitted_backward_induction(&[], &ok),
        Err(RlError::Empty { .. })
    ));
    let step = LstdDataRef {
        phi: phi.as_ref(),
        phi_next: phi_next.as_ref(),
        rewards: &r,
        terminated: &term,
    };
    assert!(matches!(
        fitted_backward_induction(&[step], &nested),
        Err(RlError::InvalidParameter { .. })
    ));
    let narrow = LstdDataRef {
        phi_next: phi_next.subcols(0, 2),
        ..step
    };
    assert!(matches!(
        fitted_backward_induction(&[narrow, step], &ok),
        Err(RlError::AtStep { step: 0, .. })
    ));
    // The last step's Φ′ is not used (w_H = 0), whatever its width.
    assert!(fitted_backward_induction(&[step, narrow], &ok).is_ok());
}
