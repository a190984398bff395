//! Maximum causal entropy IRL: the soft backward induction and the occupancies against
//! `imitation` 1.0.1's `mce_partition_fh` / `mce_occupancy_measures` (golden file
//! `data/mce_random_mdp.json`, copied from the shared golden data) and against rl-core's own
//! soft dynamic programming; the gradient against finite differences and against an
//! independent derivation (the likelihood of the demonstrations, by a backward recursion of
//! derivatives); learning from a soft-optimal expert; typed errors.

use apprentice::{
    ApprenticeError, LayeredMdp, MaxEntIrl, MaxEntParams, Trajectory, maxent_objective,
    soft_backward, visitation,
};
use mrf_graph::Graph;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rl_core::{FiniteMdp, Reward, soft_backward_induction, state_action_occupancy};
use serde_json::Value;

const GOLDEN_TOL: f64 = 1e-9;

fn golden() -> Value {
    serde_json::from_str(include_str!("data/mce_random_mdp.json")).expect("golden file parses")
}

fn floats(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(items) => items.iter().flat_map(floats).collect(),
        Value::Number(x) => vec![x.as_f64().expect("a finite number")],
        other => panic!("unexpected JSON value {other}"),
    }
}

fn max_gap(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "lengths differ");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn assert_close(what: &str, got: &[f64], want: &[f64], tol: f64) {
    let gap = max_gap(got, want);
    assert!(gap <= tol, "{what}: max |Δ| = {gap:e} > {tol:e}");
}

/// The golden MDP with discount `gamma`, its state reward, and its one-hot state features
/// `φ(s, a) = e_s` (so that θ = reward reproduces `imitation`'s state reward).
fn golden_mdp(g: &Value, gamma: f64) -> (FiniteMdp, LayeredMdp, Vec<f64>) {
    let s_n = g["transition"].as_array().unwrap().len();
    let a_n = g["transition"][0].as_array().unwrap().len();
    let h = g["horizon"].as_u64().unwrap() as usize;
    let reward = floats(&g["reward"]);
    let fm = FiniteMdp::from_dense(
        s_n,
        a_n,
        &floats(&g["transition"]),
        Reward::State(reward.clone()),
        gamma,
        h,
        floats(&g["init"]),
    )
    .unwrap();
    let mut features = vec![0.0; s_n * a_n * s_n];
    for s in 0..s_n {
        for a in 0..a_n {
            features[(s * a_n + a) * s_n + s] = 1.0;
        }
    }
    let lm = LayeredMdp::from_finite_mdp(&fm, s_n, &features, &Graph::empty(s_n).unwrap()).unwrap();
    (fm, lm, reward)
}

/// State occupancies `d_t(s) = Σ_a D^t(s, a)` of the layers, and the one of the state after
/// the last action, `d_H = Σ_{s,a} D^{H−1}(s, a) T(s, a, ·)` (which `imitation` counts),
/// computed from the dense transition tensor of the golden file.
fn state_occupancies(g: &Value, visits: &[Vec<f64>], a_n: usize) -> (Vec<Vec<f64>>, Vec<f64>) {
    let t_dense = floats(&g["transition"]);
    let per_layer: Vec<Vec<f64>> = visits
        .iter()
        .map(|w| w.chunks(a_n).map(|c| c.iter().sum()).collect())
        .collect();
    let s_n = per_layer[0].len();
    let last = visits.last().unwrap();
    let mut d_h = vec![0.0; s_n];
    for (r, &x) in last.iter().enumerate() {
        for (s2, d) in d_h.iter_mut().enumerate() {
            *d += x * t_dense[r * s_n + s2];
        }
    }
    (per_layer, d_h)
}

#[test]
fn golden_soft_values_policy_and_occupancies_undiscounted() {
    let g = golden();
    let (fm, lm, reward) = golden_mdp(&g, 1.0);
    let a_n = fm.num_actions();
    let sol = soft_backward(&lm, &lm.rewards(&reward).unwrap()).unwrap();
    assert_close("V0", &sol.v[0], &floats(&g["V0"]), GOLDEN_TOL);
    assert_close("pi0", &sol.pi[0], &floats(&g["pi0"]), GOLDEN_TOL);

    let visits = visitation(&lm, &sol.pi, lm.init(), false).unwrap();
    let (d, d_h) = state_occupancies(&g, &visits, a_n);
    let want_d = floats(&g["D"]);
    let s_n = fm.num_states();
    for (t, dt) in d.iter().enumerate() {
        assert_close(
            &format!("D[{t}]"),
            dt,
            &want_d[t * s_n..(t + 1) * s_n],
            GOLDEN_TOL,
        );
    }
    let h = fm.horizon();
    assert_close("D[H]", &d_h, &want_d[h * s_n..], GOLDEN_TOL);
    let mut dcum = d_h.clone();
    for dt in &d {
        dcum.iter_mut().zip(dt).for_each(|(c, x)| *c += x);
    }
    assert_close("Dcum", &dcum, &floats(&g["Dcum"]), GOLDEN_TOL);
}

#[test]
fn golden_discounted_case() {
    let g = golden();
    let (fm, lm, reward) = golden_mdp(&g, 0.9);
    let sol = soft_backward(&lm, &lm.rewards(&reward).unwrap()).unwrap();
    assert_close(
        "gamma09.V0",
        &sol.v[0],
        &floats(&g["gamma09"]["V0"]),
        GOLDEN_TOL,
    );
    // The discounted visitation of the soft policy computed with γ = 0.9 (the file's
    // convention, see its note and rl-core's golden test), plus γ^H d_H.
    let visits = visitation(&lm, &sol.pi, lm.init(), true).unwrap();
    let (d, d_h) = state_occupancies(&g, &visits, fm.num_actions());
    // d_H was pushed forward from the discounted last layer (weight γ^{H−1}): one more γ.
    let mut dcum: Vec<f64> = d_h.iter().map(|x| x * 0.9).collect();
    for dt in &d {
        dcum.iter_mut().zip(dt).for_each(|(c, x)| *c += x);
    }
    assert_close(
        "gamma09.Dcum",
        &dcum,
        &floats(&g["gamma09"]["Dcum"]),
        GOLDEN_TOL,
    );
}

/// A random stationary MDP: `s_n` states, `a_n` actions, each row with `fan` successors (1 for
/// deterministic dynamics), state–action features in `[−1, 1]^d`, a random initial
/// distribution.
fn random_mdp(
    rng: &mut ChaCha8Rng,
    s_n: usize,
    a_n: usize,
    fan: usize,
    d: usize,
    gamma: f64,
    h: usize,
) -> (FiniteMdp, LayeredMdp) {
    let mut builder = FiniteMdp::builder(s_n, a_n);
    for s in 0..s_n {
        for a in 0..a_n {
            let mut next: Vec<usize> = Vec::new();
            while next.len() < fan {
                let x = rng.random_range(0..s_n);
                if !next.contains(&x) {
                    next.push(x);
                }
            }
            let w: Vec<f64> = (0..fan).map(|_| rng.random::<f64>() + 0.1).collect();
            let z: f64 = w.iter().sum();
            let succ: Vec<(usize, f64)> = next.iter().zip(&w).map(|(&x, &p)| (x, p / z)).collect();
            builder = builder.transitions_from(s, a, &succ);
        }
    }
    let init: Vec<f64> = {
        let w: Vec<f64> = (0..s_n).map(|_| rng.random::<f64>()).collect();
        let z: f64 = w.iter().sum();
        w.iter().map(|x| x / z).collect()
    };
    let features: Vec<f64> = (0..s_n * a_n * d)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let theta_r: Vec<f64> = (0..d).map(|_| rng.random_range(-1.0..1.0)).collect();
    let reward: Vec<f64> = features
        .chunks(d)
        .map(|f| f.iter().zip(&theta_r).map(|(a, b)| a * b).sum())
        .collect();
    let fm = builder
        .reward(Reward::StateAction(reward))
        .gamma(gamma)
        .horizon(h)
        .init(init)
        .build()
        .unwrap();
    let lm = LayeredMdp::from_finite_mdp(&fm, d, &features, &Graph::empty(s_n).unwrap()).unwrap();
    (fm, lm)
}

/// Samples `n` trajectories of `lm` from its init under the stochastic row policy `pi`.
fn sample(rng: &mut ChaCha8Rng, lm: &LayeredMdp, pi: &[Vec<f64>], n: usize) -> Vec<Trajectory> {
    let draw = |rng: &mut ChaCha8Rng, p: &[f64]| -> usize {
        let u: f64 = rng.random();
        let mut acc = 0.0;
        for (k, &x) in p.iter().enumerate() {
            acc += x;
            if u < acc {
                return k;
            }
        }
        p.iter().rposition(|&x| x > 0.0).unwrap()
    };
    (0..n)
        .map(|_| {
            let mut s = draw(rng, lm.init());
            let mut steps = Vec::new();
            for t in 0..lm.horizon() {
                let l = lm.layer(t);
                let offs = l.label_offsets();
                let a = draw(rng, &pi[t][offs[s]..offs[s + 1]]);
                steps.push((s as u32, a as u32));
                let (to, p) = l.successors(l.row(s, a));
                if to.is_empty() {
                    break;
                }
                s = to[draw(rng, p)] as usize;
            }
            Trajectory { steps }
        })
        .collect()
}

#[test]
fn soft_backward_and_visitation_agree_with_rl_core() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for (gamma, fan) in [(1.0, 3), (0.9, 2), (0.5, 1)] {
        let (fm, lm) = random_mdp(&mut rng, 7, 4, fan, 3, gamma, 6);
        let (s_n, a_n) = (7, 4);
        let reward = fm.reward_table();
        let rewards = vec![reward.clone(); lm.horizon()];
        let ours = soft_backward(&lm, &rewards).unwrap();
        let theirs = soft_backward_induction(&fm, 1.0).unwrap();
        for t in 0..lm.horizon() {
            assert_close(&format!("q[{t}]"), &ours.q[t], theirs.q(t), 1e-12);
            assert_close(&format!("v[{t}]"), &ours.v[t], theirs.v(t), 1e-12);
            assert_close(&format!("pi[{t}]"), &ours.pi[t], theirs.pi(t), 1e-12);
        }
        let occ = state_action_occupancy(&fm, &theirs).unwrap();
        let visits = visitation(&lm, &ours.pi, fm.init(), false).unwrap();
        let discounted = visitation(&lm, &ours.pi, fm.init(), true).unwrap();
        let sa = s_n * a_n;
        for t in 0..lm.horizon() {
            assert_close(
                &format!("occupancy[{t}]"),
                &visits[t],
                &occ[t * sa..(t + 1) * sa],
                1e-12,
            );
            let scaled: Vec<f64> = occ[t * sa..(t + 1) * sa]
                .iter()
                .map(|x| x * gamma.powi(t as i32))
                .collect();
            assert_close(&format!("discounted[{t}]"), &discounted[t], &scaled, 1e-12);
        }
    }
}

fn dataset(seed: u64, gamma: f64, fan: usize) -> (LayeredMdp, Vec<Trajectory>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (_, lm) = random_mdp(&mut rng, 6, 3, fan, 4, gamma, 5);
    // Demonstrations of some soft policy (not one of the model's: any data will do).
    let theta: Vec<f64> = (0..4).map(|_| rng.random_range(-2.0..2.0)).collect();
    let pi = soft_backward(&lm, &lm.rewards(&theta).unwrap()).unwrap().pi;
    let trajs = sample(&mut rng, &lm, &pi, 25);
    (lm, trajs)
}

#[test]
fn gradient_matches_central_differences() {
    let (m1, t1) = dataset(3, 0.9, 2);
    let (m2, t2) = dataset(4, 1.0, 3);
    let data: Vec<(&LayeredMdp, &[Trajectory])> = vec![(&m1, &t1), (&m2, &t2[..7])];
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..3 {
        let theta: Vec<f64> = (0..4).map(|_| rng.random_range(-1.5..1.5)).collect();
        let (_, grad) = maxent_objective(&data, &theta, 0.3).unwrap();
        let eps = 1e-5;
        for k in 0..4 {
            let mut up = theta.clone();
            let mut dn = theta.clone();
            up[k] += eps;
            dn[k] -= eps;
            let fd = (maxent_objective(&data, &up, 0.3).unwrap().0
                - maxent_objective(&data, &dn, 0.3).unwrap().0)
                / (2.0 * eps);
            assert!(
                (fd - grad[k]).abs() < 1e-7 * (1.0 + fd.abs()),
                "∂f/∂θ[{k}]: analytic {} vs finite differences {fd}",
                grad[k]
            );
        }
    }
}

/// The log-likelihood `Σ_k Σ_t γᵗ log π^t(a_t | s_t)` and its gradient, by a backward
/// recursion of derivatives alone (no visitation): `∂Q^t(s, a) = φ(s, a) + γ Σ T ∂V^{t+1}`,
/// `∂V^t(s) = Σ_a π^t(a|s) ∂Q^t(s, a)`, `∂ log π^t(a|s) = ∂Q^t(s, a) − ∂V^t(s)`.
fn likelihood(lm: &LayeredMdp, trajs: &[Trajectory], theta: &[f64]) -> (f64, Vec<f64>) {
    let d = lm.dim();
    let h = lm.horizon();
    let sol = soft_backward(lm, &lm.rewards(theta).unwrap()).unwrap();
    let mut dq: Vec<Vec<f64>> = vec![Vec::new(); h];
    let mut dv: Vec<Vec<f64>> = vec![Vec::new(); h];
    for t in (0..h).rev() {
        let l = lm.layer(t);
        let mut q = l.features().to_vec();
        for r in 0..l.num_rows() {
            let (to, p) = l.successors(r);
            for (&s2, &pr) in to.iter().zip(p) {
                for k in 0..d {
                    q[r * d + k] += lm.gamma() * pr * dv[t + 1][s2 as usize * d + k];
                }
            }
        }
        let mut v = vec![0.0; l.num_states() * d];
        for s in 0..l.num_states() {
            for a in 0..l.num_labels(s) {
                let r = l.row(s, a);
                for k in 0..d {
                    v[s * d + k] += sol.pi[t][r] * q[r * d + k];
                }
            }
        }
        dq[t] = q;
        dv[t] = v;
    }
    let (mut ll, mut grad) = (0.0, vec![0.0; d]);
    for tr in trajs {
        for (t, &(s, a)) in tr.steps.iter().enumerate() {
            let w = lm.gamma().powi(t as i32);
            let r = lm.layer(t).row(s as usize, a as usize);
            ll += w * sol.pi[t][r].ln();
            for k in 0..d {
                grad[k] += w * (dq[t][r * d + k] - dv[t][s as usize * d + k]);
            }
        }
    }
    (ll, grad)
}

#[test]
fn objective_is_the_likelihood_for_deterministic_dynamics() {
    for (seed, gamma) in [(21, 1.0), (22, 0.9), (23, 0.6)] {
        let (m1, t1) = dataset(seed, gamma, 1);
        let (m2, t2) = dataset(seed + 100, gamma, 1);
        let data: Vec<(&LayeredMdp, &[Trajectory])> = vec![(&m1, &t1), (&m2, &t2)];
        let n = (t1.len() + t2.len()) as f64;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let theta: Vec<f64> = (0..4).map(|_| rng.random_range(-2.0..2.0)).collect();
        let (f, grad) = maxent_objective(&data, &theta, 0.0).unwrap();
        let (l1, g1) = likelihood(&m1, &t1, &theta);
        let (l2, g2) = likelihood(&m2, &t2, &theta);
        let nll = -(l1 + l2) / n;
        assert!(
            (f - nll).abs() < 1e-10,
            "γ = {gamma}: f = {f}, −ℓ/N = {nll}"
        );
        let want: Vec<f64> = g1.iter().zip(&g2).map(|(a, b)| -(a + b) / n).collect();
        assert_close(&format!("γ = {gamma}: gradient"), &grad, &want, 1e-10);
    }
    // With stochastic dynamics the two differ (the dual is not the likelihood there).
    let (m, t) = dataset(31, 0.9, 3);
    let theta = [0.5, -1.0, 1.5, 0.2];
    let (f, _) = maxent_objective(&[(&m, &t[..])], &theta, 0.0).unwrap();
    let nll = -likelihood(&m, &t, &theta).0 / t.len() as f64;
    assert!(
        (f - nll).abs() > 1e-3,
        "stochastic dynamics: f = {f}, −ℓ/N = {nll}"
    );
}

/// `Σ_t Σ_s d_t(s) KL(π_expert^t(·|s) ‖ π^t(·|s))` under the expert's visitation from init.
fn policy_kl(lm: &LayeredMdp, expert: &[Vec<f64>], other: &[Vec<f64>]) -> f64 {
    let visits = visitation(lm, expert, lm.init(), false).unwrap();
    let mut kl = 0.0;
    for t in 0..lm.horizon() {
        for (r, &w) in visits[t].iter().enumerate() {
            if w > 0.0 {
                kl += w * (expert[t][r] / other[t][r]).ln();
            }
        }
    }
    kl
}

#[test]
fn learning_recovers_a_soft_optimal_experts_policy() {
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let d = 4;
    let mut mdps = Vec::new();
    for _ in 0..2 {
        mdps.push(random_mdp(&mut rng, 6, 3, 2, d, 0.9, 5).1);
    }
    let theta_star = [1.5, -1.0, 0.8, -2.0];
    let experts: Vec<Vec<Vec<f64>>> = mdps
        .iter()
        .map(|m| {
            soft_backward(m, &m.rewards(&theta_star).unwrap())
                .unwrap()
                .pi
        })
        .collect();
    let demos: Vec<Vec<Trajectory>> = mdps
        .iter()
        .zip(&experts)
        .map(|(m, pi)| sample(&mut rng, m, pi, 3000))
        .collect();
    let data: Vec<(&LayeredMdp, &[Trajectory])> =
        mdps.iter().zip(&demos).map(|(m, t)| (m, &t[..])).collect();
    let params = MaxEntParams::new().l2(1e-5).check().unwrap();
    let model = MaxEntIrl::learn(&data, &params).unwrap();
    let report = model.report();
    assert!(report.converged, "not converged: {report:?}");
    assert!(report.gradient_norm < 1e-5, "{report:?}");
    let flat = MaxEntIrl::from_theta(vec![0.0; d]);
    for (m, expert) in mdps.iter().zip(&experts) {
        let learned = model.soft_policy(m).unwrap().pi;
        let kl = policy_kl(m, expert, &learned);
        let kl0 = policy_kl(m, expert, &flat.soft_policy(m).unwrap().pi);
        assert!(kl < 5e-3, "KL(expert ‖ learned) = {kl} (uniform: {kl0})");
        assert!(
            kl < kl0 / 50.0,
            "KL {kl} not far below the uniform policy's {kl0}"
        );
        // The planner is the hard optimum of the learned reward.
        let (policy, _) = model.plan(m).unwrap();
        let (want, _) = m
            .optimal_policy(&m.rewards(model.theta()).unwrap())
            .unwrap();
        assert_eq!(policy, want);
    }
    for (a, b) in model.theta().iter().zip(&theta_star) {
        assert!(
            (a - b).abs() < 0.3,
            "θ = {:?} vs θ* = {theta_star:?}",
            model.theta()
        );
    }
}

#[test]
fn learning_is_thread_count_independent_and_serialises() {
    let (m1, t1) = dataset(51, 0.9, 2);
    let (m2, t2) = dataset(52, 0.9, 2);
    let data: Vec<(&LayeredMdp, &[Trajectory])> = vec![(&m1, &t1), (&m2, &t2)];
    let params = MaxEntParams::new().check().unwrap();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| MaxEntIrl::learn(&data, &params).unwrap());
    let many = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap()
        .install(|| MaxEntIrl::learn(&data, &params).unwrap());
    assert_eq!(one.theta(), many.theta());
    let text = serde_json::to_string(&one).unwrap();
    let back: MaxEntIrl = serde_json::from_str(&text).unwrap();
    assert_eq!(back.theta(), one.theta());
}

#[test]
fn errors_are_typed() {
    let (m, t) = dataset(61, 0.9, 2);
    let params = MaxEntParams::new().check().unwrap();
    // No data.
    assert!(matches!(
        MaxEntIrl::learn(&[], &params),
        Err(ApprenticeError::NoData(_))
    ));
    assert!(matches!(
        MaxEntIrl::learn(&[(&m, &[][..])], &params),
        Err(ApprenticeError::NoData(_))
    ));
    // Invalid parameters.
    for bad in [
        MaxEntParams::new().l2(-1.0),
        MaxEntParams::new().l2(f64::NAN),
        MaxEntParams::new().max_iterations(0),
        MaxEntParams::new().gradient_tolerance(0.0),
    ] {
        assert!(matches!(
            bad.check(),
            Err(ApprenticeError::InvalidParameter { .. })
        ));
    }
    // A demonstration cut short where the episode cannot end, an empty one, one out of range.
    let short = Trajectory {
        steps: t[0].steps[..2].to_vec(),
    };
    for bad in [short, Trajectory { steps: vec![] }] {
        assert!(matches!(
            MaxEntIrl::learn(&[(&m, &[bad][..])], &params),
            Err(ApprenticeError::InvalidParameter { .. })
        ));
    }
    let outside = Trajectory {
        steps: vec![(99, 0)],
    };
    assert!(matches!(
        MaxEntIrl::learn(&[(&m, &[outside][..])], &params),
        Err(ApprenticeError::OutOfRange { .. })
    ));
    // MDPs of different feature dimensions.
    let mut rng = ChaCha8Rng::seed_from_u64(62);
    let (_, other) = random_mdp(&mut rng, 6, 3, 2, 2, 0.9, 5);
    let t_other = sample(
        &mut rng,
        &other,
        &soft_backward(&other, &other.rewards(&[0.0, 0.0]).unwrap())
            .unwrap()
            .pi,
        2,
    );
    assert!(matches!(
        MaxEntIrl::learn(&[(&m, &t[..]), (&other, &t_other[..])], &params),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    // θ of the wrong length, rewards of the wrong shape or not finite.
    assert!(matches!(
        maxent_objective(&[(&m, &t[..])], &[0.0; 3], 0.1),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    let mut rewards = m.rewards(&[0.0; 4]).unwrap();
    rewards[1].pop();
    assert!(matches!(
        soft_backward(&m, &rewards),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    let mut rewards = m.rewards(&[0.0; 4]).unwrap();
    rewards[2][0] = f64::INFINITY;
    assert!(matches!(
        soft_backward(&m, &rewards),
        Err(ApprenticeError::NonFinite { .. })
    ));
    // Visitation of a policy that is not a distribution, or from a bad start.
    let pi = soft_backward(&m, &m.rewards(&[0.0; 4]).unwrap())
        .unwrap()
        .pi;
    let mut bad_pi = pi.clone();
    bad_pi[0][0] += 0.5;
    assert!(matches!(
        visitation(&m, &bad_pi, m.init(), false),
        Err(ApprenticeError::InvalidParameter { .. })
    ));
    assert!(matches!(
        visitation(&m, &pi, &[1.0], false),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    assert!(matches!(
        visitation(&m, &pi, &[0.5; 6], false),
        Err(ApprenticeError::InvalidParameter { .. })
    ));
}

/// A measurement, not a check: one objective + gradient on MDPs of the grasp's shape (one start
/// state with 1,000 actions; 1,000 states × 9; 8,000 × 2; d = 70), four views. Run with
/// `cargo test -p apprentice --test integration maxent::timing -- --ignored --nocapture`.
#[test]
#[ignore]
fn timing_grasp_sized_objective() {
    use apprentice::Layer;
    let mut rng = ChaCha8Rng::seed_from_u64(71);
    let d = 70;
    let view = |rng: &mut ChaCha8Rng| -> LayeredMdp {
        let shapes: [(usize, u32); 3] = [(1, 1000), (1000, 9), (8000, 2)];
        let mut layers = Vec::new();
        for (t, &(n, labels)) in shapes.iter().enumerate() {
            let rows = n * labels as usize;
            let features: Vec<f64> = (0..rows * d).map(|_| rng.random::<f64>()).collect();
            let successors: Vec<Vec<(u32, f64)>> = (0..rows)
                .map(|r| match t {
                    0 if r < 999 => vec![(r as u32, 1.0)],
                    1 if r % 9 < 8 => vec![((r / 9 * 8 + r % 9) as u32, 1.0)],
                    _ => vec![],
                })
                .collect();
            layers.push(
                Layer::new(
                    &vec![labels; n],
                    d,
                    features,
                    successors,
                    Graph::empty(n).unwrap(),
                )
                .unwrap(),
            );
        }
        LayeredMdp::new(d, 1.0, layers, vec![1.0]).unwrap()
    };
    let mdps: Vec<LayeredMdp> = (0..4).map(|_| view(&mut rng)).collect();
    let demos = [Trajectory {
        steps: vec![(0, 3), (3, 2), (26, 0)],
    }];
    let data: Vec<(&LayeredMdp, &[Trajectory])> = mdps.iter().map(|m| (m, &demos[..])).collect();
    let theta: Vec<f64> = (0..d).map(|_| rng.random_range(-0.1..0.1)).collect();
    let params = MaxEntParams::new().check().unwrap();
    let model = MaxEntIrl::learn(&data, &params).unwrap();
    let clock = std::time::Instant::now();
    let reps = 20;
    for _ in 0..reps {
        maxent_objective(&data, &theta, 0.01).unwrap();
    }
    println!(
        "one objective + gradient (4 views, including the preparation): {:.2} ms; learning: {} iterations in {:.3} s",
        clock.elapsed().as_secs_f64() * 1e3 / reps as f64,
        model.report().iterations,
        model.report().seconds
    );
}
