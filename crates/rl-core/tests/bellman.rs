//! Tests: bellman.
//!
//! Kernel Bellman errors against independent oracles: LP vertex enumeration for the L1 minimum,
//! exact constructions whose minimum is 0, the conic (QP) path against the L2 closed forms,
//! the joint horizon minimum against the backward sequential one, and typed errors.

use mrf_graph::{Graph, Potts, SparseGram, StateActionKernel, policy_gram};
use proptest::prelude::*;
use rl_core::{
    BellmanMethod, BellmanNorm, BellmanParams, Dataset, EmpiricalTransitions, HorizonStep,
    Regularizer, RlError, SparseMatrix, Transition, dictionary_bellman_error,
    horizon_bellman_error, minimize_residual, sequential_bellman_error, stationary_bellman_error,
    step_bellman_error,
};

// ---------------------------------------------------------------------------------------------
// Independent helpers (dense, written from the definitions)
// ---------------------------------------------------------------------------------------------

/// Solves the square system `M x = y` (row-major, k × k) by Gaussian elimination with partial
/// pivoting; `None` when a pivot is below `1e-9` (the rows are not independent).
fn gauss_solve(mut m: Vec<f64>, mut y: Vec<f64>, k: usize) -> Option<Vec<f64>> {
    for c in 0..k {
        let p = (c..k).max_by(|&i, &j| m[i * k + c].abs().total_cmp(&m[j * k + c].abs()))?;
        if m[p * k + c].abs() < 1e-9 {
            return None;
        }
        for j in 0..k {
            m.swap(c * k + j, p * k + j);
        }
        y.swap(c, p);
        for i in c + 1..k {
            let f = m[i * k + c] / m[c * k + c];
            for j in c..k {
                m[i * k + j] -= f * m[c * k + j];
            }
            y[i] -= f * y[c];
        }
    }
    let mut x = vec![0.0; k];
    for c in (0..k).rev() {
        let s: f64 = (c + 1..k).map(|j| m[c * k + j] * x[j]).sum();
        x[c] = (y[c] - s) / m[c * k + c];
    }
    Some(x)
}

fn dense_matvec(a: &[f64], n: usize, m: usize, x: &[f64]) -> Vec<f64> {
    (0..n)
        .map(|i| (0..m).map(|j| a[i * m + j] * x[j]).sum())
        .collect()
}

fn dense_matmul(a: &[f64], b: &[f64], n: usize, k: usize, m: usize) -> Vec<f64> {
    let mut c = vec![0.0; n * m];
    for i in 0..n {
        for l in 0..k {
            for j in 0..m {
                c[i * m + j] += a[i * k + l] * b[l * m + j];
            }
        }
    }
    c
}

fn l1_objective(a: &[f64], b: &[f64], n: usize, m: usize, rho: f64, w: &[f64]) -> f64 {
    let aw = dense_matvec(a, n, m, w);
    aw.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f64>()
        + rho * w.iter().map(|x| x.abs()).sum::<f64>()
}

/// `min_w ‖A w − b‖₁ + ρ‖w‖₁` by enumerating LP vertices: stack the rows `ρ e_j` (target 0) under
/// `A`; a minimum of this convex piecewise-linear function is attained where `m` independent
/// rows have a zero residual, so solve every `m`-subset and keep the best.
fn l1_brute_force(a: &[f64], b: &[f64], n: usize, m: usize, rho: f64) -> f64 {
    let mut rows: Vec<(Vec<f64>, f64)> = (0..n)
        .map(|i| (a[i * m..(i + 1) * m].to_vec(), b[i]))
        .collect();
    if rho > 0.0 {
        for j in 0..m {
            let mut e = vec![0.0; m];
            e[j] = rho;
            rows.push((e, 0.0));
        }
    }
    let mut best = f64::INFINITY;
    let mut subset: Vec<usize> = (0..m).collect();
    loop {
        let mm: Vec<f64> = subset.iter().flat_map(|&r| rows[r].0.clone()).collect();
        let y: Vec<f64> = subset.iter().map(|&r| rows[r].1).collect();
        if let Some(w) = gauss_solve(mm, y, m) {
            best = best.min(l1_objective(a, b, n, m, rho, &w));
        }
        // Next m-subset of rows.len() in lexicographic order.
        let total = rows.len();
        let mut k = m;
        while k > 0 && subset[k - 1] == total - m + k - 1 {
            k -= 1;
        }
        if k == 0 {
            break;
        }
        subset[k - 1] += 1;
        for l in k..m {
            subset[l] = subset[l - 1] + 1;
        }
    }
    best
}

/// `K_π` of a path `0 − 1 − … − (n−1)` with the given edge weights under Potts actions.
fn path_gram(weights: &[f64], actions: &[u32]) -> SparseGram {
    let n = actions.len();
    let edges: Vec<(u32, u32, f64)> = weights
        .iter()
        .enumerate()
        .take(n.saturating_sub(1))
        .map(|(i, &w)| (i as u32, i as u32 + 1, w))
        .collect();
    let graph = Graph::from_edges(n, &edges).unwrap();
    policy_gram(&StateActionKernel::new(graph, Potts), actions).unwrap()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

fn params(
    norm: BellmanNorm,
    reg: Regularizer,
    rho: f64,
    gamma: f64,
) -> rl_core::ValidBellmanParams {
    BellmanParams::new()
        .norm(norm)
        .regularizer(reg)
        .rho(rho)
        .gamma(gamma)
        .check()
        .unwrap()
}

/// A small random per-step problem: `K_t` (n), `T̂` (n × n′), `K′` (n′), `w′`, `R`.
#[derive(Debug, Clone)]
struct StepCase {
    n: usize,
    n_next: usize,
    edge_w: Vec<f64>,
    actions: Vec<u32>,
    edge_w_next: Vec<f64>,
    actions_next: Vec<u32>,
    t_weights: Vec<f64>,
    w_next: Vec<f64>,
    rewards: Vec<f64>,
    gamma: f64,
}

impl StepCase {
    fn grams(&self) -> (SparseGram, SparseGram) {
        (
            path_gram(&self.edge_w, &self.actions),
            path_gram(&self.edge_w_next, &self.actions_next),
        )
    }

    /// `T̂` from dense non-negative weights; rows whose weights are all below 0.3 are left
    /// unobserved.
    fn transitions(&self) -> EmpiricalTransitions {
        let triplets: Vec<_> = (0..self.n)
            .flat_map(|i| (0..self.n_next).map(move |j| (i, j)))
            .map(|(i, j)| (i, j, self.t_weights[i * self.n_next + j]))
            .filter(|&(_, _, w)| w >= 0.3)
            .collect();
        EmpiricalTransitions::from_triplets(self.n, self.n_next, &triplets).unwrap()
    }

    /// The dense target `b = R + γ T̂ K′ w′`, from dense copies.
    fn dense_target(&self) -> Vec<f64> {
        let (_, kn) = self.grams();
        let t = self.transitions().as_matrix().to_dense();
        let v = dense_matvec(&kn.to_dense(), self.n_next, self.n_next, &self.w_next);
        let tv = dense_matvec(&t, self.n, self.n_next, &v);
        self.rewards
            .iter()
            .zip(&tv)
            .map(|(r, x)| r + self.gamma * x)
            .collect()
    }
}

fn step_case() -> impl Strategy<Value = StepCase> {
    (2usize..=4, 2usize..=4).prop_flat_map(|(n, n_next)| {
        (
            prop::collection::vec(0.05f64..0.45, n),
            prop::collection::vec(0u32..2, n),
            prop::collection::vec(0.05f64..0.45, n_next),
            prop::collection::vec(0u32..2, n_next),
            prop::collection::vec(0.0f64..1.0, n * n_next),
            prop::collection::vec(-2.0f64..2.0, n_next),
            prop::collection::vec(-2.0f64..2.0, n),
            0.0f64..=1.0,
        )
            .prop_map(
                move |(
                    edge_w,
                    actions,
                    edge_w_next,
                    actions_next,
                    t_weights,
                    w_next,
                    rewards,
                    gamma,
                )| {
                    StepCase {
                        n,
                        n_next,
                        edge_w,
                        actions,
                        edge_w_next,
                        actions_next,
                        t_weights,
                        w_next,
                        rewards,
                        gamma,
                    }
                },
            )
    })
}

/// A dense tall problem `A` (n × m, n ≥ m), `b`.
fn tall_problem() -> impl Strategy<Value = (usize, usize, Vec<f64>, Vec<f64>)> {
    (1usize..=3, 0usize..=3).prop_flat_map(|(m, extra)| {
        let n = m + extra;
        (
            Just(n),
            Just(m),
            prop::collection::vec(-2.0f64..2.0, n * m),
            prop::collection::vec(-2.0f64..2.0, n),
        )
    })
}

// ---------------------------------------------------------------------------------------------
// L1 against vertex enumeration
// ---------------------------------------------------------------------------------------------

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// The L1 core equals the brute-force LP minimum, with and without ρ‖w‖₁, and its reported
    /// values are those of its weights.
    #[test]
    fn l1_core_matches_vertex_enumeration(
        (n, m, a, b) in tall_problem(),
        rho in prop_oneof![Just(0.0), 0.05f64..1.5],
    ) {
        let am = SparseMatrix::from_dense(n, m, &a).unwrap();
        let p = params(BellmanNorm::L1, Regularizer::L1, rho, 1.0);
        let fit = minimize_residual(&am, &b, None, &p).unwrap();
        let oracle = l1_brute_force(&a, &b, n, m, rho);
        prop_assert!(close(fit.objective, oracle, 1e-6), "{} vs {}", fit.objective, oracle);
        prop_assert!(close(l1_objective(&a, &b, n, m, rho, &fit.weights), fit.objective, 1e-9));
        let r: Vec<f64> = dense_matvec(&a, n, m, &fit.weights)
            .iter()
            .zip(&b)
            .map(|(x, y)| x - y)
            .collect();
        for (x, y) in r.iter().zip(&fit.residual) {
            prop_assert!((x - y).abs() < 1e-9);
        }
        let mean_abs = r.iter().map(|x| x.abs()).sum::<f64>() / n as f64;
        prop_assert!(close(fit.per_transition, mean_abs, 1e-9));
        prop_assert!(close(fit.residual_norm, mean_abs * n as f64, 1e-9));
    }

    /// The one-step L1 error with ρ‖w_t‖₁ equals the brute-force minimum over the dense
    /// `A = K_{π_t}`, `b = R + γ T̂ K_{π_{t+1}} w_{t+1}` built here from dense copies.
    #[test]
    fn l1_step_error_matches_vertex_enumeration(case in step_case(), rho in 0.05f64..1.0) {
        let (k, kn) = case.grams();
        let t = case.transitions();
        let p = params(BellmanNorm::L1, Regularizer::L1, rho, case.gamma);
        let fit = step_bellman_error(&k, &t, &kn, &case.w_next, &case.rewards, &p).unwrap();
        let b = case.dense_target();
        let oracle = l1_brute_force(&k.to_dense(), &b, case.n, case.n, rho);
        prop_assert!(close(fit.objective, oracle, 1e-6), "{} vs {}", fit.objective, oracle);
        let mean_abs = fit.residual.iter().map(|x| x.abs()).sum::<f64>() / case.n as f64;
        prop_assert!(close(fit.per_transition, mean_abs, 1e-12));
    }
}

// ---------------------------------------------------------------------------------------------
// Exact fits
// ---------------------------------------------------------------------------------------------

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    /// With `R = K w* − γ T̂ K′ w′` (so the value is in K's span), the unregularised one-step
    /// error is 0 in both norms and the weights are `w*` (K is positive definite here).
    #[test]
    fn step_error_is_zero_in_the_span(case in step_case(), w_star in prop::collection::vec(-2.0f64..2.0, 4)) {
        let (k, kn) = case.grams();
        let t = case.transitions();
        let w_star = &w_star[..case.n];
        let kw = dense_matvec(&k.to_dense(), case.n, case.n, w_star);
        let boot: Vec<f64> = case.dense_target().iter().zip(&case.rewards).map(|(b, r)| b - r).collect();
        let rewards: Vec<f64> = kw.iter().zip(&boot).map(|(x, y)| x - y).collect();
        for norm in [BellmanNorm::L1, BellmanNorm::L2] {
            let p = params(norm, Regularizer::None, 0.0, case.gamma);
            let fit = step_bellman_error(&k, &t, &kn, &case.w_next, &rewards, &p).unwrap();
            prop_assert!(fit.residual_norm < 1e-7, "{norm:?}: {}", fit.residual_norm);
            for (x, y) in fit.weights.iter().zip(w_star) {
                prop_assert!((x - y).abs() < 1e-6);
            }
        }
    }

    /// The dictionary form (tall `K − γ T̂ K′`, m < n) is 0 exactly when the rewards are
    /// `(K − γ T̂ K′) w*`, and the stationary form likewise.
    #[test]
    fn dictionary_and_stationary_errors_are_zero_in_the_span(
        case in step_case(),
        w_star in prop::collection::vec(-2.0f64..2.0, 4),
    ) {
        let n = case.n;
        let m = n - 1;
        // Kernel between the n states and the first m of them as centres (from K_{π_t}).
        let k = case.grams().0;
        let kd = k.to_dense();
        let kc: Vec<f64> = (0..n).flat_map(|i| (0..m).map(move |j| (i, j))).map(|(i, j)| kd[i * n + j]).collect();
        let g: Vec<f64> = (0..m).flat_map(|i| (0..m).map(move |j| (i, j))).map(|(i, j)| kd[i * n + j]).collect();
        let square: Vec<_> = (0..n)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .map(|(i, j)| (i, j, case.t_weights[(i * case.n_next + j % case.n_next) % case.t_weights.len()]))
            .filter(|&(_, _, w)| w >= 0.3)
            .collect();
        let t = EmpiricalTransitions::from_triplets(n, n, &square).unwrap();
        let td = t.as_matrix().to_dense();
        let a = {
            let tk = dense_matmul(&td, &kc, n, n, m);
            kc.iter().zip(&tk).map(|(x, y)| x - case.gamma * y).collect::<Vec<f64>>()
        };
        let rewards = dense_matvec(&a, n, m, &w_star[..m]);
        let kcm = SparseMatrix::from_dense(n, m, &kc).unwrap();
        let gm = SparseMatrix::from_dense(m, m, &g).unwrap();
        for norm in [BellmanNorm::L1, BellmanNorm::L2] {
            let p = params(norm, Regularizer::None, 0.0, case.gamma);
            let fit = dictionary_bellman_error(&kcm, &t, &kcm, &gm, &rewards, &p).unwrap();
            prop_assert!(fit.residual_norm < 1e-7, "{norm:?}: {}", fit.residual_norm);
        }
        let a_st = {
            let tk = dense_matmul(&td, &kd, n, n, n);
            kd.iter().zip(&tk).map(|(x, y)| x - case.gamma * y).collect::<Vec<f64>>()
        };
        let rewards = dense_matvec(&a_st, n, n, &w_star[..n]);
        for norm in [BellmanNorm::L1, BellmanNorm::L2] {
            let p = params(norm, Regularizer::None, 0.0, case.gamma);
            let fit = stationary_bellman_error(&k, &t, &rewards, &p).unwrap();
            prop_assert!(fit.residual_norm < 1e-7, "{norm:?}: {}", fit.residual_norm);
        }
    }
}

/// The pitfall of docs/design.md §3: with free weights and an invertible `K_π`, any rewards are
/// fitted exactly, whatever the policy; a penalty makes the error positive.
#[test]
fn unregularised_step_error_fits_anything() {
    let k = path_gram(&[0.4, 0.4, 0.4], &[0, 1, 0, 1]);
    let kn = path_gram(&[0.4], &[0, 0]);
    let t = EmpiricalTransitions::from_triplets(
        4,
        2,
        &[(0, 0, 1.0), (1, 1, 1.0), (2, 0, 2.0), (2, 1, 1.0)],
    )
    .unwrap();
    let rewards = [1.0, -3.0, 0.5, 2.0];
    let free = params(BellmanNorm::L1, Regularizer::None, 0.0, 0.9);
    let fit = step_bellman_error(&k, &t, &kn, &[1.0, 2.0], &rewards, &free).unwrap();
    assert!(fit.residual_norm < 1e-8);
    let reg = params(BellmanNorm::L1, Regularizer::Rkhs, 1.0, 0.9);
    let fit = step_bellman_error(&k, &t, &kn, &[1.0, 2.0], &rewards, &reg).unwrap();
    assert!(fit.objective > 0.1);
}

// ---------------------------------------------------------------------------------------------
// L2 closed forms against the QP
// ---------------------------------------------------------------------------------------------

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    /// For no penalty, ridge and RKHS, the closed form and clarabel's QP give the same weights
    /// and objective; the RKHS Gram is `BᵀB` (PSD) built here.
    #[test]
    fn l2_closed_forms_agree_with_the_qp(
        (n, m, a, b) in tall_problem(),
        bmat in prop::collection::vec(-1.0f64..1.0, 9),
        rho in 0.05f64..2.0,
    ) {
        let am = SparseMatrix::from_dense(n, m, &a).unwrap();
        let g: Vec<f64> = (0..m)
            .flat_map(|i| (0..m).map(move |j| (i, j)))
            .map(|(i, j)| (0..3).map(|l| bmat[l * 3 + i] * bmat[l * 3 + j]).sum())
            .collect();
        let gm = SparseMatrix::from_dense(m, m, &g).unwrap();
        // Unregularised least squares needs a full-rank A for a unique minimiser.
        let ata: Vec<f64> = (0..m).flat_map(|i| (0..m).map(move |j| (i, j)))
            .map(|(i, j)| (0..n).map(|r| a[r * m + i] * a[r * m + j]).sum()).collect();
        let full_rank = gauss_solve(ata, vec![0.0; m], m).is_some();
        for reg in [Regularizer::None, Regularizer::Ridge, Regularizer::Rkhs] {
            if reg == Regularizer::None && !full_rank {
                continue;
            }
            let direct = params(BellmanNorm::L2, reg, rho, 1.0);
            let conic = BellmanParams::new().norm(BellmanNorm::L2).regularizer(reg).rho(rho)
                .method(BellmanMethod::Conic).check().unwrap();
            let d = minimize_residual(&am, &b, Some(&gm), &direct).unwrap();
            let c = minimize_residual(&am, &b, Some(&gm), &conic).unwrap();
            prop_assert!(close(d.objective, c.objective, 1e-6), "{reg:?}: {} vs {}", d.objective, c.objective);
            // The closed form is the minimiser: the QP cannot do better.
            prop_assert!(d.objective <= c.objective + 1e-7 * (1.0 + c.objective));
            if reg != Regularizer::Rkhs {
                // Strictly convex: the weights agree too.
                for (x, y) in d.weights.iter().zip(&c.weights) {
                    prop_assert!((x - y).abs() < 1e-4, "{reg:?}: {x} vs {y}");
                }
            }
        }
    }
}

/// Rank-deficient least squares: two identical columns share the weight equally (the
/// minimum-norm minimiser), and the residual is the projection of b off A's range.
#[test]
fn rank_deficient_least_squares_is_minimum_norm() {
    // A = [c c] with c = (1, 1, 0); b = (1, 3, 2): the best fit of c is 2, A w − b = (1, −1, −2).
    let a = SparseMatrix::from_dense(3, 2, &[1.0, 1.0, 1.0, 1.0, 0.0, 0.0]).unwrap();
    let p = params(BellmanNorm::L2, Regularizer::None, 0.0, 1.0);
    let fit = minimize_residual(&a, &[1.0, 3.0, 2.0], None, &p).unwrap();
    assert!((fit.weights[0] - 1.0).abs() < 1e-12 && (fit.weights[1] - 1.0).abs() < 1e-12);
    for (r, e) in fit.residual.iter().zip([1.0, -1.0, -2.0]) {
        assert!((r - e).abs() < 1e-12);
    }
    assert!((fit.objective - 6.0).abs() < 1e-12);
    assert!((fit.residual_norm - 6.0f64.sqrt()).abs() < 1e-12);
    assert!((fit.per_transition - 4.0 / 3.0).abs() < 1e-12);
}

/// The L2 lasso (ρ‖w‖₁) goes through the QP: on an orthogonal design its minimiser is the
/// soft-thresholded least-squares solution, `w_j = sign(c_j) max(|c_j| − ρ/2, 0)`.
#[test]
fn l2_lasso_soft_thresholds_on_an_orthogonal_design() {
    let a = SparseMatrix::identity(3);
    let b = [2.0, -0.2, -1.0];
    let p = params(BellmanNorm::L2, Regularizer::L1, 1.0, 1.0);
    let fit = minimize_residual(&a, &b, None, &p).unwrap();
    for (w, e) in fit.weights.iter().zip([1.5, 0.0, -0.5]) {
        assert!((w - e).abs() < 1e-6, "{w} vs {e}");
    }
}

// ---------------------------------------------------------------------------------------------
// Horizon: joint ≤ sequential
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Clone)]
struct HorizonCase {
    sizes: Vec<usize>,
    edge_w: Vec<Vec<f64>>,
    actions: Vec<Vec<u32>>,
    t_weights: Vec<Vec<f64>>,
    rewards: Vec<Vec<f64>>,
    gamma: f64,
}

impl HorizonCase {
    fn build(&self) -> (Vec<SparseGram>, Vec<EmpiricalTransitions>) {
        let h = self.sizes.len();
        let grams: Vec<_> = (0..h)
            .map(|t| path_gram(&self.edge_w[t], &self.actions[t]))
            .collect();
        let trans = (0..h)
            .map(|t| {
                let (n, nn) = (self.sizes[t], self.sizes.get(t + 1).copied().unwrap_or(1));
                let triplets: Vec<_> = (0..n * nn)
                    .map(|k| {
                        (
                            k / nn,
                            k % nn,
                            self.t_weights[t][k % self.t_weights[t].len()],
                        )
                    })
                    .filter(|&(_, _, w)| w >= 0.3)
                    .collect();
                EmpiricalTransitions::from_triplets(n, nn, &triplets).unwrap()
            })
            .collect();
        (grams, trans)
    }
}

fn horizon_case() -> impl Strategy<Value = HorizonCase> {
    prop::collection::vec(2usize..=3, 2..=4).prop_flat_map(|sizes| {
        let per_step = |sizes: &Vec<usize>| {
            sizes
                .iter()
                .map(|&n| {
                    (
                        prop::collection::vec(0.05f64..0.45, n),
                        prop::collection::vec(0u32..2, n),
                        prop::collection::vec(0.0f64..1.0, 9),
                        prop::collection::vec(-2.0f64..2.0, n),
                    )
                })
                .collect::<Vec<_>>()
        };
        (Just(sizes.clone()), per_step(&sizes), 0.5f64..=1.0).prop_map(|(sizes, steps, gamma)| {
            let mut c = HorizonCase {
                sizes,
                edge_w: vec![],
                actions: vec![],
                t_weights: vec![],
                rewards: vec![],
                gamma,
            };
            for (e, a, t, r) in steps {
                c.edge_w.push(e);
                c.actions.push(a);
                c.t_weights.push(t);
                c.rewards.push(r);
            }
            c
        })
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// The joint minimum over `w_{0:H−1}` is at most the backward sequential total, for each
    /// norm and penalty; totals are the sums of the per-step values.
    #[test]
    fn joint_horizon_minimum_is_at_most_sequential(
        case in horizon_case(),
        rho in 0.1f64..1.0,
        which in 0usize..4,
    ) {
        let (norm, reg) = [
            (BellmanNorm::L1, Regularizer::L1),
            (BellmanNorm::L1, Regularizer::Rkhs),
            (BellmanNorm::L2, Regularizer::Ridge),
            (BellmanNorm::L2, Regularizer::Rkhs),
        ][which];
        let (grams, trans) = case.build();
        let steps: Vec<HorizonStep<'_>> = (0..grams.len())
            .map(|t| HorizonStep { gram: &grams[t], transitions: &trans[t], rewards: &case.rewards[t] })
            .collect();
        let p = params(norm, reg, rho, case.gamma);
        let joint = horizon_bellman_error(&steps, &p).unwrap();
        let seq = sequential_bellman_error(&steps, &p).unwrap();
        prop_assert!(joint.objective <= seq.objective + 1e-6 * (1.0 + seq.objective),
            "{norm:?}/{reg:?}: joint {} > sequential {}", joint.objective, seq.objective);
        for fit in [&joint, &seq] {
            let sum: f64 = fit.steps.iter().map(|s| s.objective).sum();
            prop_assert!(close(fit.objective, sum, 1e-12));
            let abs: f64 = fit.steps.iter().flat_map(|s| s.residual.iter()).map(|x| x.abs()).sum();
            let count: usize = fit.steps.iter().map(|s| s.residual.len()).sum();
            prop_assert!(close(fit.per_transition, abs / count as f64, 1e-12));
        }
        // Each sequential step is the one-step minimum given the next step's weights.
        let h = grams.len();
        for t in 0..h - 1 {
            let one = step_bellman_error(&grams[t], &trans[t], &grams[t + 1], &seq.steps[t + 1].weights, &case.rewards[t], &p).unwrap();
            prop_assert!(close(one.objective, seq.steps[t].objective, 1e-9));
        }
        // The joint residual of step t is computed with the joint w_{t+1}.
        for t in 0..h - 1 {
            let b = {
                let v = grams[t + 1].apply(&joint.steps[t + 1].weights).unwrap();
                let tv = trans[t].apply(&v).unwrap();
                case.rewards[t].iter().zip(&tv).map(|(r, x)| r + case.gamma * x).collect::<Vec<_>>()
            };
            let kw = grams[t].apply(&joint.steps[t].weights).unwrap();
            for ((r, k), bb) in joint.steps[t].residual.iter().zip(&kw).zip(&b) {
                prop_assert!((r - (k - bb)).abs() < 1e-9);
            }
        }
    }

    /// Without a penalty every step fits exactly (K_{π_t} is invertible), so the joint and
    /// sequential errors are both 0: equal.
    #[test]
    fn joint_equals_sequential_when_each_step_fits(case in horizon_case()) {
        let (grams, trans) = case.build();
        let steps: Vec<HorizonStep<'_>> = (0..grams.len())
            .map(|t| HorizonStep { gram: &grams[t], transitions: &trans[t], rewards: &case.rewards[t] })
            .collect();
        for norm in [BellmanNorm::L1, BellmanNorm::L2] {
            let p = params(norm, Regularizer::None, 0.0, case.gamma);
            let joint = horizon_bellman_error(&steps, &p).unwrap();
            let seq = sequential_bellman_error(&steps, &p).unwrap();
            prop_assert!(joint.residual_norm < 1e-7 && seq.residual_norm < 1e-7);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// PSD detection
// ---------------------------------------------------------------------------------------------

/// A path of three states with weights 0.9 and one action: `K = I + 0.9 (adjacency)` has the
/// eigenvalue `1 − 0.9 √2 < 0`. The RKHS penalty refuses it in every form; ridge accepts it.
#[test]
fn rkhs_penalty_on_an_indefinite_gram_is_an_error() {
    let k = path_gram(&[0.9, 0.9], &[0, 0, 0]);
    let t = EmpiricalTransitions::from_triplets(3, 3, &[(0, 1, 1.0), (1, 2, 1.0)]).unwrap();
    let rewards = [1.0, 0.0, -1.0];
    for norm in [BellmanNorm::L1, BellmanNorm::L2] {
        let p = params(norm, Regularizer::Rkhs, 0.5, 0.9);
        let e = step_bellman_error(&k, &t, &k, &[0.0; 3], &rewards, &p).unwrap_err();
        assert!(
            matches!(e, RlError::NotPositiveSemidefinite { .. }),
            "{e:?}"
        );
        let e = stationary_bellman_error(&k, &t, &rewards, &p).unwrap_err();
        assert!(
            matches!(e, RlError::NotPositiveSemidefinite { .. }),
            "{e:?}"
        );
        let ridge = params(norm, Regularizer::Ridge, 0.5, 0.9);
        assert!(stationary_bellman_error(&k, &t, &rewards, &ridge).is_ok());
    }
    // The same path with alternating actions is I (Potts): positive definite, accepted.
    let k = path_gram(&[0.9, 0.9], &[0, 1, 0]);
    let p = params(BellmanNorm::L1, Regularizer::Rkhs, 0.5, 0.9);
    assert!(stationary_bellman_error(&k, &t, &rewards, &p).is_ok());
}

/// A singular but PSD Gram (two states joined with weight 1 and the same action: `[[1,1],[1,1]]`)
/// passes the check.
#[test]
fn rkhs_penalty_accepts_a_singular_psd_gram() {
    let k = path_gram(&[1.0], &[0, 0]);
    let t = EmpiricalTransitions::from_triplets(2, 2, &[(0, 1, 1.0)]).unwrap();
    for norm in [BellmanNorm::L1, BellmanNorm::L2] {
        let p = params(norm, Regularizer::Rkhs, 0.5, 0.9);
        let fit = stationary_bellman_error(&k, &t, &[1.0, 1.0], &p).unwrap();
        assert!(fit.objective.is_finite());
    }
}

// ---------------------------------------------------------------------------------------------
// Empirical transitions
// ---------------------------------------------------------------------------------------------

fn tr(s: usize, a: usize, s2: usize, t: usize, terminated: bool) -> Transition<usize, usize> {
    Transition {
        obs: s,
        action: a,
        reward: 0.0,
        next_obs: s2,
        terminated,
        truncated: false,
        t,
    }
}

#[test]
fn zero_weights_observe_nothing() {
    // Row 0: a zero weight only; row 1: a zero and a positive weight; row 2: nothing.
    let t = EmpiricalTransitions::from_triplets(3, 2, &[(0, 1, 0.0), (1, 0, 0.0), (1, 1, 2.0)])
        .unwrap();
    assert_eq!(t.observed(), vec![1]);
    assert_eq!(t.row(0), (&[][..], &[][..]));
    assert_eq!(t.row(1), (&[1u32][..], &[1.0][..]));
    // Indices are still checked on zero weights.
    assert!(EmpiricalTransitions::from_triplets(3, 2, &[(0, 5, 0.0)]).is_err());
}

#[test]
fn transitions_from_a_dataset_count_the_policy_actions() {
    let data = Dataset::from_episodes(vec![
        vec![tr(10, 1, 20, 0, false), tr(20, 0, 30, 1, false)],
        vec![tr(10, 1, 21, 0, false)],
        vec![tr(10, 1, 20, 0, false)],
        vec![tr(10, 0, 21, 0, false)], // another action: ignored
        vec![tr(11, 0, 20, 0, true)],  // terminal: counted, no column
        vec![tr(11, 0, 21, 0, false)],
        vec![tr(20, 1, 21, 0, false)], // state 20 is not sampled at t = 0: ignored
    ]);
    // States at t = 0: 10, 11, 12 (12 unobserved); at t = 1: 21, 20.
    let t =
        EmpiricalTransitions::from_dataset(&data, 0, &[10, 11, 12], &[1, 0, 0], &[21, 20]).unwrap();
    let d = t.as_matrix().to_dense();
    let expect = [1.0 / 3.0, 2.0 / 3.0, 0.5, 0.0, 0.0, 0.0];
    for (x, e) in d.iter().zip(expect) {
        assert!((x - e).abs() < 1e-15, "{d:?}");
    }
    assert_eq!(t.observed(), vec![0, 1]);
    // A successor missing from the next step's list is an error.
    let e = EmpiricalTransitions::from_dataset(&data, 0, &[10], &[1], &[20]).unwrap_err();
    assert!(
        matches!(
            e,
            RlError::InvalidParameter {
                name: "next_states",
                ..
            }
        ),
        "{e:?}"
    );
    let e =
        EmpiricalTransitions::from_dataset(&data, 0, &[10, 10], &[1, 1], &[20, 21]).unwrap_err();
    assert!(
        matches!(e, RlError::InvalidParameter { name: "states", .. }),
        "{e:?}"
    );
    let e = EmpiricalTransitions::from_dataset(&data, 0, &[10], &[1, 1], &[20, 21]).unwrap_err();
    assert!(matches!(e, RlError::LengthMismatch { .. }), "{e:?}");
}

#[test]
fn transitions_from_triplets_normalise_rows() {
    let t = EmpiricalTransitions::from_triplets(
        3,
        2,
        &[(0, 0, 1.0), (0, 1, 3.0), (0, 1, 4.0), (2, 1, 0.5)],
    )
    .unwrap();
    assert_eq!(
        t.as_matrix().to_dense(),
        vec![0.125, 0.875, 0.0, 0.0, 0.0, 1.0]
    );
    assert_eq!(t.apply(&[8.0, 16.0]).unwrap(), vec![15.0, 0.0, 16.0]);
    assert!(matches!(
        EmpiricalTransitions::from_triplets(1, 1, &[(0, 0, -1.0)]),
        Err(RlError::NegativeProbability { .. })
    ));
    assert!(matches!(
        EmpiricalTransitions::from_triplets(1, 1, &[(0, 0, f64::NAN)]),
        Err(RlError::NonFinite { .. })
    ));
    assert!(matches!(
        EmpiricalTransitions::from_triplets(1, 1, &[(0, 1, 1.0)]),
        Err(RlError::IndexOutOfRange { .. })
    ));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Sparse products and transposes agree with the dense ones.
    #[test]
    fn sparse_products_match_dense(
        a in prop::collection::vec(prop_oneof![Just(0.0), -2.0f64..2.0], 12),
        b in prop::collection::vec(prop_oneof![Just(0.0), -2.0f64..2.0], 12),
    ) {
        let am = SparseMatrix::from_dense(3, 4, &a).unwrap();
        let bm = SparseMatrix::from_dense(4, 3, &b).unwrap();
        let c = am.matmul(&bm).unwrap().to_dense();
        let e = dense_matmul(&a, &b, 3, 4, 3);
        for (x, y) in c.iter().zip(&e) {
            prop_assert!((x - y).abs() < 1e-12);
        }
        let at = am.transpose().to_dense();
        for i in 0..3 {
            for j in 0..4 {
                prop_assert_eq!(at[j * 3 + i], a[i * 4 + j]);
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Bad input
// ---------------------------------------------------------------------------------------------

#[test]
fn bad_parameters_are_typed_errors() {
    for p in [
        BellmanParams::new().gamma(1.5),
        BellmanParams::new().gamma(-0.1),
        BellmanParams::new().gamma(f64::NAN),
        BellmanParams::new().rho(-1.0),
        BellmanParams::new().rho(f64::NAN),
        BellmanParams::new().rho(f64::INFINITY),
        BellmanParams::new().psd_tolerance(-1e-3),
    ] {
        assert!(
            matches!(p.check(), Err(RlError::InvalidParameter { .. })),
            "{p:?}"
        );
    }
    assert!(BellmanParams::new().gamma(1.0).rho(0.0).check().is_ok());
}

#[test]
fn bad_shapes_and_values_are_typed_errors() {
    let k = path_gram(&[0.4, 0.4], &[0, 0, 1]);
    let kn = path_gram(&[0.4], &[0, 1]);
    let t = EmpiricalTransitions::from_triplets(3, 2, &[(0, 0, 1.0), (1, 1, 1.0)]).unwrap();
    let p = params(BellmanNorm::L1, Regularizer::Rkhs, 0.5, 0.9);
    let len =
        |r: Result<rl_core::BellmanFit, RlError>| matches!(r, Err(RlError::LengthMismatch { .. }));
    assert!(len(step_bellman_error(
        &k, &t, &kn, &[0.0; 3], &[0.0; 3], &p
    )));
    assert!(len(step_bellman_error(
        &k, &t, &kn, &[0.0; 2], &[0.0; 2], &p
    )));
    assert!(len(step_bellman_error(
        &kn, &t, &kn, &[0.0; 2], &[0.0; 2], &p
    )));
    assert!(len(step_bellman_error(
        &k, &t, &k, &[0.0; 3], &[0.0; 3], &p
    )));
    assert!(len(stationary_bellman_error(&k, &t, &[0.0; 3], &p)));
    let e = step_bellman_error(&k, &t, &kn, &[0.0; 2], &[0.0, f64::NAN, 0.0], &p).unwrap_err();
    assert!(matches!(e, RlError::NonFinite { .. }), "{e:?}");
    let e = step_bellman_error(&k, &t, &kn, &[f64::INFINITY, 0.0], &[0.0; 3], &p).unwrap_err();
    assert!(matches!(e, RlError::NonFinite { .. }), "{e:?}");

    // Empty problems.
    let empty = path_gram(&[], &[]);
    let t0 = EmpiricalTransitions::from_triplets(0, 0, &[]).unwrap();
    assert!(matches!(
        stationary_bellman_error(&empty, &t0, &[], &p),
        Err(RlError::Empty { .. })
    ));
    assert!(matches!(
        horizon_bellman_error(&[], &p),
        Err(RlError::Empty { .. })
    ));
    assert!(matches!(
        sequential_bellman_error(&[], &p),
        Err(RlError::Empty { .. })
    ));
    let a = SparseMatrix::from_dense(2, 0, &[]).unwrap();
    assert!(matches!(
        minimize_residual(&a, &[0.0, 0.0], None, &p),
        Err(RlError::Empty { .. })
    ));

    // Core: RKHS without or with a misshapen Gram, NaN in A, b of the wrong length.
    let a = SparseMatrix::from_dense(2, 2, &[1.0, 0.0, 0.0, 1.0]).unwrap();
    assert!(matches!(
        minimize_residual(&a, &[0.0, 0.0], None, &p),
        Err(RlError::InvalidParameter { .. })
    ));
    let g3 = SparseMatrix::identity(3);
    assert!(len(minimize_residual(&a, &[0.0, 0.0], Some(&g3), &p)));
    assert!(len(minimize_residual(&a, &[0.0], None, &p)));
    let asym = SparseMatrix::from_dense(2, 2, &[1.0, 0.5, 0.0, 1.0]).unwrap();
    assert!(matches!(
        minimize_residual(&a, &[0.0, 0.0], Some(&asym), &p),
        Err(RlError::InvalidParameter { .. })
    ));
    assert!(matches!(
        SparseMatrix::from_dense(1, 1, &[f64::NAN]),
        Err(RlError::NonFinite { .. })
    ));

    // Horizon: T̂ columns must match the next step's states.
    let steps = [
        HorizonStep {
            gram: &k,
            transitions: &t,
            rewards: &[0.0; 3],
        },
        HorizonStep {
            gram: &k,
            transitions: &t,
            rewards: &[0.0; 3],
        },
    ];
    assert!(matches!(
        horizon_bellman_error(&steps, &p),
        Err(RlError::LengthMismatch { .. })
    ));

    // Dictionary: more centres than states, and a successor kernel of the wrong width.
    let kc = SparseMatrix::from_dense(2, 3, &[1.0; 6]).unwrap();
    let t2 = EmpiricalTransitions::from_triplets(2, 2, &[]).unwrap();
    let g = SparseMatrix::identity(3);
    assert!(matches!(
        dictionary_bellman_error(&kc, &t2, &kc, &g, &[0.0; 2], &p),
        Err(RlError::InvalidParameter {
            name: "dictionary",
            ..
        })
    ));
    let kc = SparseMatrix::from_dense(2, 1, &[1.0; 2]).unwrap();
    let kw = SparseMatrix::from_dense(2, 2, &[1.0; 4]).unwrap();
    let g1 = SparseMatrix::identity(1);
    assert!(len(dictionary_bellman_error(
        &kc, &t2, &kw, &g1, &[0.0; 2], &p
    )));
}
