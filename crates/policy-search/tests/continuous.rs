//! Algorithm 1 for continuous policies on a toy task: a point mass on a line driven to the
//! origin by a two-parameter linear feedback, with a threshold kernel.

use policy_search::{
    ContinuousSearch, ContinuousTask, Dictionary, EpisodeRecord, EpisodicMrfSearch,
    MrfSearchParams, Rollout, SearchError,
};

/// State `[x, v]`, start `[1, 0]`; `u = clip(θ₀x + θ₁v, ±1)`; `v′ = v + 0.1u`, `x′ = x + 0.1v′`;
/// reward `max(0, 1 − |x′|/1.5)`; 30 steps; terminated beyond `|x| > 3`.
struct PointMass {
    /// A flaw applied to every rollout returned (the malformed-rollout test), or none.
    flaw: Option<fn(&mut Rollout)>,
}

/// The point mass as specified.
const POINT_MASS: PointMass = PointMass { flaw: None };

const DT: f64 = 0.1;

impl ContinuousTask for PointMass {
    fn name(&self) -> String {
        "point-mass".into()
    }
    fn obs_dim(&self) -> usize {
        2
    }
    fn param_dim(&self) -> usize {
        2
    }
    fn horizon(&self) -> usize {
        30
    }
    fn action_bound(&self) -> f64 {
        1.0
    }
    fn action(&self, theta: &[f64], obs: &[f64]) -> f64 {
        (theta[0] * obs[0] + theta[1] * obs[1]).clamp(-1.0, 1.0)
    }
    fn rollout(&self, theta: &[f64], _seed: u64) -> Result<Rollout, SearchError> {
        let mut r = Rollout {
            obs_dim: 2,
            horizon: 30,
            ..Default::default()
        };
        let mut s = [1.0, 0.0];
        for _ in 0..30 {
            let u = self.action(theta, &s);
            let v = s[1] + DT * u;
            let next = [s[0] + DT * v, v];
            r.states.extend_from_slice(&s);
            r.next_states.extend_from_slice(&next);
            r.actions.push(u);
            r.rewards.push((1.0 - next[0].abs() / 1.5).max(0.0));
            s = next;
            if s[0].abs() > 3.0 {
                r.terminated = true;
                break;
            }
        }
        if let Some(flaw) = self.flaw {
            flaw(&mut r);
        }
        Ok(r)
    }
    fn kernel(&self, s: &[f64], a: f64, s2: &[f64], a2: f64) -> f64 {
        let near = (s[0] - s2[0]).abs() <= 0.2 && (s[1] - s2[1]).abs() <= 0.2;
        (near && (a - a2).abs() <= 0.25) as u8 as f64
    }
    fn action_width(&self) -> f64 {
        0.25
    }
    fn state_scale(&self) -> Vec<f64> {
        vec![0.2, 0.2]
    }
    fn initial_params(&self) -> Vec<f64> {
        vec![0.0, 0.0]
    }
    fn param_scale(&self) -> Vec<f64> {
        vec![1.0, 1.0]
    }
    fn q_dim(&self) -> usize {
        10
    }
    fn q_features(&self, s: &[f64], a: f64, out: &mut [f64]) {
        let (x, v) = (s[0], s[1]);
        out.copy_from_slice(&[1.0, x, v, a, x * x, v * v, a * a, x * v, x * a, v * a]);
    }
}

/// A small dictionary and window; the temperature suits the toy's dense rewards (the
/// defaults are tuned to the swing-up's sparse ones).
fn small() -> MrfSearchParams {
    MrfSearchParams {
        dictionary_size: 30,
        window: 10,
        tau0: 0.02,
        tau_min: 0.002,
        ..MrfSearchParams::new()
    }
}

fn run(params: MrfSearchParams, episodes: usize, seed: u64) -> Vec<EpisodeRecord> {
    let search = EpisodicMrfSearch::new(params.check().unwrap());
    let mut seen = Vec::new();
    let records = search
        .run_trial(&POINT_MASS, episodes, seed, &mut seen)
        .unwrap();
    assert_eq!(seen, records, "the observer sees every record");
    records
}

#[test]
fn bad_params_are_errors() {
    let bad = [
        MrfSearchParams {
            tau0: 0.0,
            ..small()
        },
        MrfSearchParams {
            cooling: 1.5,
            ..small()
        },
        MrfSearchParams {
            tau_min: 10.0,
            ..small()
        },
        small().eps(0.0),
        small().eps(f64::NAN),
        MrfSearchParams {
            gamma: 1.0,
            ..small()
        },
        MrfSearchParams {
            rho: 0.0,
            ..small()
        },
        MrfSearchParams {
            dictionary_size: 0,
            ..small()
        },
        MrfSearchParams {
            window: 0,
            ..small()
        },
        MrfSearchParams {
            max_candidates: 0,
            ..small()
        },
        MrfSearchParams {
            mh_steps: 0,
            mh_adaptation_steps: 0,
            ..small()
        },
        MrfSearchParams {
            target_acceptance: 1.0,
            ..small()
        },
        MrfSearchParams {
            lstd_ridge: -1.0,
            ..small()
        },
        MrfSearchParams {
            lambda_decay: -0.5,
            ..small()
        },
    ];
    for p in bad {
        assert!(p.check().is_err(), "{p:?}");
    }
    assert!(small().check().is_ok());
}

#[test]
fn names() {
    let name = |p: MrfSearchParams| EpisodicMrfSearch::new(p.check().unwrap()).name();
    assert_eq!(name(small().eps(0.05)), "mrf-eps-0.05");
    assert_eq!(name(small().eps(0.1)), "mrf-eps-0.1");
    assert_eq!(name(small().eps(1.0)), "mrf-eps-1");
    assert_eq!(name(small().values_only()), "values-only");
    assert_eq!(name(MrfSearchParams::values_only_defaults()), "values-only");
}

/// The values-only defaults are the documented changes of the defaults, nothing else.
#[test]
fn values_only_defaults_change_cooling_and_m_only() {
    let vo = MrfSearchParams::values_only_defaults();
    let expected = MrfSearchParams {
        cooling: 0.97,
        dictionary_size: 200,
        ..MrfSearchParams::default().values_only()
    };
    assert_eq!(vo, expected);
    assert!(vo.check().is_ok());
}

#[test]
fn same_seed_same_records_whatever_the_thread_count() {
    let one = run(small(), 25, 9);
    let again = run(small(), 25, 9);
    assert_eq!(one, again);
    let other = run(small(), 25, 10);
    assert_ne!(one, other, "another seed samples other policies");
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let in_pool = pool.install(|| run(small(), 25, 9));
        assert_eq!(in_pool, one, "{threads} threads");
    }
}

#[test]
fn records_carry_the_diagnostics() {
    let records = run(small(), 15, 3);
    assert_eq!(records.len(), 15);
    for (k, r) in records.iter().enumerate() {
        assert_eq!(r.episode, k);
        assert!(r.candidates >= 1 && r.discarded <= r.candidates);
        assert!(r.tau.unwrap() > 0.0);
        assert!(r.lambda_norm.unwrap() >= 0.0);
        // Episode 0 executes Θ₀ without sampling.
        assert_eq!(r.acceptance.is_none(), k == 0);
        if let Some(a) = r.acceptance {
            assert!((0.0..=1.0).contains(&a), "acceptance {a}");
        }
    }
    // τ cools geometrically down to ε_τ.
    let p = small();
    for w in records.windows(2) {
        let want = (w[0].tau.unwrap() * p.cooling).max(p.tau_min);
        assert!((w[1].tau.unwrap() - want).abs() < 1e-12);
    }
    // Θ₀ = 0 never moves the mass: the reward of x = 1 is 1/3 for all 30 steps.
    assert!((records[0].reward_per_step - (1.0 - 1.0 / 1.5)).abs() < 1e-12);
}

#[test]
fn values_only_never_discards_and_keeps_lambda_zero() {
    for r in run(small().values_only(), 30, 4) {
        assert_eq!(r.discarded, 0);
        assert_eq!(r.candidates, 1);
        assert!(!r.kept_least_bad);
        assert_eq!(r.lambda_norm, Some(0.0));
        assert_eq!(r.bellman_error, None);
    }
}

#[test]
fn tiny_eps_discards_every_candidate_and_keeps_the_least_bad() {
    let p = MrfSearchParams {
        max_candidates: 3,
        ..small().eps(1e-12)
    };
    let records = run(p, 12, 5);
    let mut least_bad = 0;
    for r in &records[1..] {
        assert!(r.bellman_error.unwrap() > 1e-12);
        if r.kept_least_bad {
            assert_eq!((r.candidates, r.discarded), (3, 3));
            least_bad += 1;
        } else {
            // Only a candidate without any kept transition (no estimable error) passes.
            assert_eq!(r.discarded, r.candidates - 1);
        }
    }
    assert!(
        least_bad >= 8,
        "{least_bad} of 11 episodes kept the least bad"
    );
    // A generous ε keeps the first candidate.
    for r in &run(small().eps(1e6), 12, 5)[1..] {
        assert_eq!((r.candidates, r.discarded, r.kept_least_bad), (1, 0, false));
    }
}

/// Averaged over six seeds, the last 20 of 60 episodes beat the first 20 by a clear margin
/// (single trials can stall: the search is stochastic).
#[test]
fn the_search_improves_on_the_toy_task() {
    let seeds = 6;
    for method in [small(), small().values_only()] {
        let (mut first, mut last) = (0.0, 0.0);
        for seed in 0..seeds {
            let records = run(method.clone(), 60, seed);
            let mean = |rs: &[EpisodeRecord]| {
                rs.iter().map(|r| r.reward_per_step).sum::<f64>() / rs.len() as f64
            };
            first += mean(&records[..20]) / seeds as f64;
            last += mean(&records[40..]) / seeds as f64;
        }
        assert!(last > first + 0.1, "{method:?}: {first} → {last}");
    }
}

/// A dense, independent computation of `f(Θ) = K_Θ w − γ T̂_Θ K′_Θ w` on a tiny dictionary.
#[test]
fn the_constraint_matches_a_dense_computation() {
    let task = POINT_MASS;
    let rollouts: Vec<Rollout> = [[-2.0, -1.0], [-1.0, -3.0], [0.5, 0.3]]
        .iter()
        .map(|th| task.rollout(th, 0).unwrap())
        .collect();
    let centres = vec![
        1.0, 0.0, 0.95, -0.1, 0.8, -0.2, 0.5, -0.3, 0.2, -0.3, 1.05, 0.05,
    ];
    let dict = Dictionary::from_rollouts(&task, centres.clone(), &rollouts).unwrap();
    let m = 6;
    assert_eq!(dict.len(), m);
    let theta = [-1.5, -2.0];
    let w = [0.3, -0.7, 1.1, 0.2, -0.4, 0.9];
    let gamma = 0.9;
    let c = |i: usize| &centres[2 * i..2 * i + 2];
    let a: Vec<f64> = (0..m).map(|i| task.action(&theta, c(i))).collect();
    // Dense K_Θ (m × m).
    let k = |i: usize, j: usize| task.kernel(c(i), a[i], c(j), a[j]);
    // Every logged transition, its nearest centre (scaled distance), T̂ (m × n), K′ (n × m).
    let mut states = Vec::new();
    let mut next = Vec::new();
    let mut actions = Vec::new();
    let mut terminal = Vec::new();
    for r in &rollouts {
        for t in 0..r.len() {
            states.push([r.state(t)[0], r.state(t)[1]]);
            next.push([r.next_state(t)[0], r.next_state(t)[1]]);
            actions.push(r.actions[t]);
            terminal.push(r.is_terminal(t));
        }
    }
    let n = states.len();
    let nearest = |s: &[f64; 2]| {
        (0..m)
            .min_by(|&x, &y| {
                let d =
                    |i: usize| ((s[0] - c(i)[0]) / 0.2).powi(2) + ((s[1] - c(i)[1]) / 0.2).powi(2);
                d(x).total_cmp(&d(y))
            })
            .unwrap()
    };
    let mut t_hat = vec![vec![0.0; n]; m];
    for i in 0..m {
        let kept: Vec<usize> = (0..n)
            .filter(|&t| nearest(&states[t]) == i && (actions[t] - a[i]).abs() <= 0.25)
            .collect();
        for &t in &kept {
            t_hat[i][t] = 1.0 / kept.len() as f64;
        }
    }
    let k_next = |t: usize, j: usize| {
        if terminal[t] {
            0.0
        } else {
            let u = task.action(&theta, &next[t]);
            task.kernel(&next[t], u, c(j), a[j])
        }
    };
    let f = dict.constraint(&task, &theta, &w, gamma).unwrap();
    let mut checked = 0;
    for i in 0..m {
        let has_kept = t_hat[i].iter().any(|v| *v > 0.0);
        assert_eq!(f[i].is_some(), has_kept, "centre {i}");
        if let Some(fi) = f[i] {
            let kw: f64 = (0..m).map(|j| k(i, j) * w[j]).sum();
            let tkw: f64 = (0..n)
                .map(|t| t_hat[i][t] * (0..m).map(|j| k_next(t, j) * w[j]).sum::<f64>())
                .sum();
            let want = kw - gamma * tkw;
            assert!((fi - want).abs() < 1e-12, "centre {i}: {fi} vs {want}");
            checked += 1;
        }
    }
    assert!(checked >= 3, "only {checked} centres with kept transitions");
    assert!(dict.constraint(&task, &theta, &w[..5], gamma).is_err());
}

/// The fit's residual is `B w − R̂` with the dense `B = (K − γT̂K′)[A, :]`, and its weights
/// satisfy the normal equations `(BᵀB + ρ(G + σI)) w = BᵀR̂`.
#[test]
fn the_bellman_fit_solves_its_normal_equations() {
    let task = POINT_MASS;
    let rollouts: Vec<Rollout> = [[-2.0, -1.0], [-1.0, -3.0], [0.5, 0.3], [-3.0, -2.5]]
        .iter()
        .map(|th| task.rollout(th, 0).unwrap())
        .collect();
    let centres: Vec<f64> = (0..8)
        .flat_map(|i| [1.0 - 0.12 * i as f64, -0.05 * i as f64])
        .collect();
    let dict = Dictionary::from_rollouts(&task, centres.clone(), &rollouts).unwrap();
    let theta = [-2.0, -1.0];
    let (gamma, rho) = (0.9, 0.1);
    let fit = dict
        .bellman_fit(&task, &theta, gamma, rho)
        .unwrap()
        .unwrap();
    let m = dict.len();
    // f(Θ) at the fitted weights minus R̂ is the fit's residual.
    let f = dict.constraint(&task, &theta, &fit.weights, gamma).unwrap();
    let rows: Vec<usize> = (0..m).filter(|&i| f[i].is_some()).collect();
    assert_eq!(rows, fit.rows);
    for (r, &i) in fit.rows.iter().enumerate() {
        assert!((f[i].unwrap() - fit.rewards[r] - fit.residual[r]).abs() < 1e-10);
    }
    // Stationarity: Bᵀ r + ρ (G + σI) w = 0, with B's rows recovered from f at unit w.
    let unit = |j: usize| -> Vec<f64> { (0..m).map(|l| (l == j) as u8 as f64).collect() };
    let b: Vec<Vec<f64>> = (0..m)
        .map(|j| {
            let col = dict.constraint(&task, &theta, &unit(j), gamma).unwrap();
            fit.rows.iter().map(|&i| col[i].unwrap()).collect()
        })
        .collect(); // b[j][r] = B[r, j]
    let c = |i: usize| &centres[2 * i..2 * i + 2];
    let a: Vec<f64> = (0..m).map(|i| task.action(&theta, c(i))).collect();
    for j in 0..m {
        let btr: f64 = (0..fit.rows.len()).map(|r| b[j][r] * fit.residual[r]).sum();
        let gw: f64 = (0..m)
            .map(|l| task.kernel(c(j), a[j], c(l), a[l]) * fit.weights[l])
            .sum::<f64>()
            + fit.shift * fit.weights[j];
        assert!((btr + rho * gw).abs() < 1e-9, "column {j}: {btr} + ρ {gw}");
    }
    let mean_abs = fit.residual.iter().map(|r| r.abs()).sum::<f64>() / fit.rows.len() as f64;
    assert!((fit.per_transition - mean_abs).abs() < 1e-15);
}

mod cartpole {
    use envs::{CartPoleKernel, CartPoleSwingUp, PolicyFeatures};
    use policy_search::{
        CartPoleTask, Cem, CemParams, ContinuousSearch, ContinuousTask, EpisodeRecord,
        EpisodicMrfSearch, MrfSearchParams,
    };
    use rand::rngs::ChaCha8Rng;
    use rand::{RngExt, SeedableRng};
    use rayon::prelude::*;

    #[test]
    fn the_task_wraps_the_plant() {
        let task = CartPoleTask::new(CartPoleSwingUp::new(), PolicyFeatures::Paper);
        assert_eq!(
            (task.obs_dim(), task.param_dim(), task.horizon()),
            (5, 14, 50)
        );
        assert_eq!(task.initial_params(), vec![0.0; 14]);
        // Θ₀ = 0 leaves the pendulum hanging: no reward, the whole horizon.
        let r = task.rollout(&task.initial_params(), 0).unwrap();
        assert_eq!((r.len(), r.ret(), r.terminated), (50, 0.0, false));
        assert!(task.rollout(&[0.0; 3], 0).is_err());
        // The policy is Θ·q clipped to the bound.
        let obs = [0.1, 0.0, -0.5, 0.8, 1.0];
        let mut q = [0.0; 14];
        PolicyFeatures::Paper.features(&obs, &mut q).unwrap();
        let theta: Vec<f64> = (0..14).map(|i| i as f64 - 6.0).collect();
        let want: f64 = theta.iter().zip(&q).map(|(a, b)| a * b).sum();
        assert!((task.action(&theta, &obs) - want.clamp(-60.0, 60.0)).abs() < 1e-12);
        let big = vec![100.0; 14];
        assert_eq!(task.action(&big, &obs), 60.0);
        // The rollout replays the plant step by step.
        let r = task.rollout(&theta, 0).unwrap();
        let plant = task.plant();
        let mut s = plant.initial_state();
        for t in 0..r.len() {
            assert_eq!(r.state(t), &plant.observe(&s)[..]);
            let step = plant.step(&s, r.actions[t]);
            assert_eq!(r.rewards[t], step.reward);
            s = step.state;
        }
        // The kernel is the plant's, on random pairs and on the angles where the sign of the
        // wrapped θ is delicate (0, ±π with either sign of zero).
        let k = CartPoleKernel::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let pi = std::f64::consts::PI;
        let special = [0.0, -0.0, pi, -pi, 0.5 * pi, -0.5 * pi];
        let mut ones = 0;
        for trial in 0..20_000 {
            let mut draw = |t: usize| {
                let th = if t.is_multiple_of(7) {
                    special[rng.random_range(0..special.len())]
                } else {
                    rng.random_range(-4.0..4.0)
                };
                let (s, c) = th.sin_cos();
                let s = if th == pi {
                    0.0
                } else if th == -pi {
                    -0.0
                } else {
                    s
                };
                [
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-1.0..1.0),
                    c,
                    s,
                    rng.random_range(-1.0..1.0),
                ]
            };
            let (o1, o2) = (draw(trial), draw(trial / 3));
            let (u1, u2) = (rng.random_range(-8.0..8.0), rng.random_range(-8.0..8.0));
            let want = k.value(&o1, u1, &o2, u2);
            assert_eq!(
                task.kernel(&o1, u1, &o2, u2),
                want,
                "{o1:?} {u1} {o2:?} {u2}"
            );
            ones += want as usize;
        }
        assert!(ones > 1000, "{ones} pairs with K = 1");
        assert_eq!(task.action_width(), 5.0);
    }

    #[test]
    fn q_features_are_a_partition_of_unity_times_powers_of_u() {
        let task = CartPoleTask::new(CartPoleSwingUp::new(), PolicyFeatures::Paper);
        let mut phi = vec![0.0; task.q_dim()];
        for (obs, u) in [
            ([0.0, 0.0, 1.0, 0.0, 0.0], 0.0),
            ([0.9, -2.0, -0.9, 0.43589, 8.0], 30.0),
            ([-5.0, 0.0, 0.0, -1.0, -40.0], -60.0),
        ] {
            task.q_features(&obs, u, &mut phi);
            let ubar = u / 60.0;
            let sum = |k: usize| phi.iter().skip(k).step_by(3).sum::<f64>();
            assert!((sum(0) - 1.0).abs() < 1e-12);
            assert!((sum(1) - ubar).abs() < 1e-12);
            assert!((sum(2) - ubar * ubar).abs() < 1e-12);
            assert!(phi.iter().all(|v| v.is_finite()));
        }
        assert!(task.q_dim() <= 200);
    }

    /// The Figure 1 measurement at a reduced scale (`cargo test --release -p policy-search
    /// --test integration cartpole_figure1 -- --ignored --nocapture`; `MFP_EPISODES`,
    /// `MFP_SEEDS`, `MFP_EPS` override the defaults). Prints, per method, the mean reward per
    /// step of the last 20 episodes (mean ± standard error over seeds) and the time per episode;
    /// values-only runs at [`MrfSearchParams::values_only_defaults`]. `MFP_SET` applies knobs.
    #[test]
    #[ignore]
    fn cartpole_figure1() {
        let var = |name: &str, default: &str| std::env::var(name).unwrap_or(default.into());
        let episodes: usize = var("MFP_EPISODES", "200").parse().unwrap();
        let seeds: u64 = var("MFP_SEEDS", "4").parse().unwrap();
        let seed0: u64 = var("MFP_SEED0", "0").parse().unwrap();
        let eps: Vec<f64> = var("MFP_EPS", "0.05,0.1,0.2")
            .split(',')
            .map(|e| e.parse().unwrap())
            .collect();
        let features = match var("MFP_FEATURES", "paper").as_str() {
            "rich" => PolicyFeatures::Rich,
            _ => PolicyFeatures::Paper,
        };
        let task = CartPoleTask::new(CartPoleSwingUp::new(), features);
        // Tuning knobs: `MFP_SET="tau0=0.1,cooling=0.98,..."` over the defaults.
        // Values-only starts from its own defaults; the knobs apply to both.
        let mut base = MrfSearchParams::new();
        let mut values_only = MrfSearchParams::values_only_defaults();
        for kv in var("MFP_SET", "").split(',').filter(|s| !s.is_empty()) {
            set_knob(&mut base, kv);
            set_knob(&mut values_only, kv);
        }
        let mut methods: Vec<Box<dyn ContinuousSearch>> = eps
            .iter()
            .map(|e| {
                Box::new(EpisodicMrfSearch::new(
                    base.clone().eps(*e).check().unwrap(),
                )) as Box<dyn ContinuousSearch>
            })
            .collect();
        methods.push(Box::new(EpisodicMrfSearch::new(
            values_only.check().unwrap(),
        )));
        if var("MFP_CEM", "0") == "1" {
            methods.push(Box::new(Cem::new(CemParams::default().check().unwrap())));
        }
        for search in methods {
            let start = std::time::Instant::now();
            let trials: Vec<Vec<EpisodeRecord>> = (seed0..seed0 + seeds)
                .into_par_iter()
                .map(|seed| search.run_trial(&task, episodes, seed, &mut ()).unwrap())
                .collect();
            let cpu = start.elapsed().as_secs_f64() * rayon::current_num_threads() as f64;
            let tail = episodes.saturating_sub(20);
            let last: Vec<f64> = trials
                .iter()
                .map(|t| t[tail..].iter().map(|r| r.reward_per_step).sum::<f64>() / 20.0)
                .collect();
            let n = last.len() as f64;
            let mean = last.iter().sum::<f64>() / n;
            let se = (last.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt();
            let best = trials
                .iter()
                .map(|t| t.iter().map(|r| r.reward_per_step).fold(0.0, f64::max))
                .sum::<f64>()
                / n;
            let discard: f64 = trials
                .iter()
                .flat_map(|t| t.iter())
                .map(|r| r.discarded as f64 / r.candidates as f64)
                .sum::<f64>()
                / (n * episodes as f64);
            let least_bad = trials
                .iter()
                .flat_map(|t| t.iter())
                .filter(|r| r.kept_least_bad)
                .count();
            let acc: f64 = trials
                .iter()
                .flat_map(|t| t.iter())
                .filter_map(|r| r.acceptance)
                .sum::<f64>()
                / (n * (episodes - 1) as f64);
            let be: Vec<f64> = trials
                .iter()
                .flat_map(|t| t.iter())
                .filter_map(|r| r.bellman_error)
                .collect();
            let be = be.iter().sum::<f64>() / be.len().max(1) as f64;
            let lam = trials
                .iter()
                .map(|t| t.last().unwrap().lambda_norm.unwrap_or(0.0))
                .sum::<f64>()
                / n;
            println!(
                "{:>14}: last-20 {mean:.3} ± {se:.3}  best-episode {best:.3}  discard {discard:.2}  least-bad {least_bad}  BE {be:.3}  acc {acc:.2}  |λ|₁ {lam:.2}  {:.1} ms/episode  per-seed {last:.2?}",
                search.name(),
                1e3 * cpu / (n * episodes as f64),
            );
        }
    }

    /// Sets one hyper-parameter of `p` from `"key=value"` (the knobs of the measurements).
    fn set_knob(p: &mut MrfSearchParams, kv: &str) {
        let (k, v) = kv.split_once('=').unwrap();
        let f: f64 = v.parse().unwrap();
        match k {
            "tau0" => p.tau0 = f,
            "cooling" => p.cooling = f,
            "tau_min" => p.tau_min = f,
            "eps" => p.eps = f,
            "gamma" => p.gamma = f,
            "lambda_step" => p.lambda_step = f,
            "lambda_decay" => p.lambda_decay = f,
            "rho" => p.rho = f,
            "m" => p.dictionary_size = f as usize,
            "window" => p.window = f as usize,
            "mh" => p.mh_steps = f as usize,
            "adapt" => p.mh_adaptation_steps = f as usize,
            "scale" => p.initial_scale = f,
            "max_scale" => p.max_scale = f,
            "candidates" => p.max_candidates = f as usize,
            "refresh" => p.refresh_every = f as usize,
            "accept" => p.target_acceptance = f,
            "ridge" => p.lstd_ridge = f,
            "values_only" => p.values_only = f != 0.0,
            _ => panic!("unknown knob {k}"),
        }
    }

    /// The tuning harness of the module docs of `continuous.rs` ("Defaults and how they were
    /// tuned"), the protocol of the baselines' `cartpole_tuning`: every configuration of
    /// `MFP_CONFIGS` (`;`-separated, each a `,`-separated list of knobs over the defaults, e.g.
    /// `"tau0=3e-3,tau_min=3e-4;values_only=1,m=50"`) runs `MFP_TRIALS` (10) trials of
    /// `MFP_EPISODES` (200) episodes with trial seeds `episode_seed(MFP_SEED0, i)` (1000: the
    /// tuning seeds, never the report's 0), on the default plant and the paper's features.
    /// The knobs are changes from the current [`MrfSearchParams::default`] (`values_only=1`
    /// sets only the flag); the tables of the module docs list changes from the previous
    /// defaults, which differ from the current ones in `cooling=0.97` alone.
    /// Prints per configuration the mean ± standard error over trials of the mean reward per
    /// step of the last 20 episodes and the time per episode. Configurations and their trials
    /// run in parallel (rayon); every trial is sequential, so the scores do not depend on the
    /// thread count. `cargo test --release -p policy-search --test integration
    /// cartpole_mrf_tuning -- --ignored --nocapture`.
    #[test]
    #[ignore = "a measurement, run by hand in release"]
    fn cartpole_mrf_tuning() {
        let var = |name: &str, default: &str| std::env::var(name).unwrap_or(default.into());
        let episodes: usize = var("MFP_EPISODES", "200").parse().unwrap();
        let trials: u64 = var("MFP_TRIALS", "10").parse().unwrap();
        let seed0: u64 = var("MFP_SEED0", "1000").parse().unwrap();
        let configs: Vec<String> = var("MFP_CONFIGS", "")
            .split(';')
            .map(|c| c.trim().to_string())
            .collect();
        let task = CartPoleTask::new(CartPoleSwingUp::new(), PolicyFeatures::Paper);
        configs.par_iter().enumerate().for_each(|(i, config)| {
            let mut p = MrfSearchParams::new();
            for kv in config.split(',').filter(|s| !s.is_empty()) {
                set_knob(&mut p, kv);
            }
            let search = EpisodicMrfSearch::new(p.check().unwrap());
            let start = std::time::Instant::now();
            let last: Vec<f64> = (0..trials)
                .into_par_iter()
                .map(|t| {
                    let seed = rl_core::episode_seed(seed0, t);
                    let records = search.run_trial(&task, episodes, seed, &mut ()).unwrap();
                    let tail = &records[episodes.saturating_sub(20)..];
                    tail.iter().map(|r| r.reward_per_step).sum::<f64>() / tail.len() as f64
                })
                .collect();
            let n = last.len() as f64;
            let mean = last.iter().sum::<f64>() / n;
            let se = (last.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt();
            println!(
                "config {i:>2} [{}] {config:<40} last20 {mean:.4} ± {se:.4}  ({:.1} s wall)",
                search.name(),
                start.elapsed().as_secs_f64(),
            );
        });
    }
}

/// A task whose rollouts are malformed is an error of every search, never a panic.
#[test]
fn malformed_rollouts_are_errors() {
    let flaws: [fn(&mut Rollout); 5] = [
        |r| {
            r.states.pop();
        },
        |r| {
            r.next_states.truncate(3);
        },
        |r| {
            r.rewards.pop();
        },
        |r| r.rewards[2] = f64::NAN,
        |r| r.obs_dim = 3,
    ];
    let mrf = EpisodicMrfSearch::new(small().check().unwrap());
    let cem = policy_search::Cem::new(policy_search::CemParams::default().check().unwrap());
    for (k, flaw) in flaws.into_iter().enumerate() {
        for method in [&mrf as &dyn ContinuousSearch, &cem] {
            let result = method.run_trial(&PointMass { flaw: Some(flaw) }, 5, 1, &mut ());
            assert!(
                matches!(
                    result,
                    Err(SearchError::LengthMismatch { .. } | SearchError::NonFinite { .. })
                ),
                "flaw {k}, {}: {result:?}",
                method.name()
            );
        }
    }
}
