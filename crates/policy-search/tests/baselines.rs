//! CEM and PoWER: they find the maximiser of a smooth toy task, their updates match an
//! independent recomputation from the executed parameters, and bad inputs are errors.

use std::sync::Mutex;

use policy_search::{
    Cem, CemParams, ContinuousSearch, ContinuousTask, EpisodeRecord, Power, PowerParams, Rollout,
    SearchError,
};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Executed parameters and their returns, in execution order.
pub type Log = Vec<(Vec<f64>, f64)>;

/// A toy task whose return is a smooth bump of Θ with a known maximiser:
/// `R(Θ) = H (exp(−‖(Θ − Θ*)/width‖² / 2) + offset + noise · z)`, `z ~ N(0, 1)` from the seed.
pub struct Bowl {
    pub target: Vec<f64>,
    pub width: f64,
    pub horizon: usize,
    pub offset: f64,
    pub noise: f64,
    pub scale: Vec<f64>,
    pub init: Vec<f64>,
    /// Every executed Θ and its return, in execution order (when logging).
    pub log: Option<Mutex<Log>>,
}

impl Bowl {
    /// Θ* = (1, −2, 0.5), width 2, horizon 10, from Θ₀ = 0 with unit scales.
    pub fn new() -> Self {
        Bowl {
            target: vec![1.0, -2.0, 0.5],
            width: 2.0,
            horizon: 10,
            offset: 0.0,
            noise: 0.0,
            scale: vec![1.0; 3],
            init: vec![0.0; 3],
            log: None,
        }
    }

    pub fn logging(mut self) -> Self {
        self.log = Some(Mutex::new(Vec::new()));
        self
    }

    /// The noise-free return at Θ.
    pub fn value(&self, theta: &[f64]) -> f64 {
        let d2: f64 = theta
            .iter()
            .zip(&self.target)
            .map(|(t, s)| ((t - s) / self.width).powi(2))
            .sum();
        self.horizon as f64 * ((-0.5 * d2).exp() + self.offset)
    }

    pub fn distance(&self, theta: &[f64]) -> f64 {
        theta
            .iter()
            .zip(&self.target)
            .map(|(t, s)| (t - s).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    pub fn executed(&self) -> Log {
        self.log.as_ref().unwrap().lock().unwrap().clone()
    }
}

impl ContinuousTask for Bowl {
    fn name(&self) -> String {
        "bowl".to_string()
    }
    fn obs_dim(&self) -> usize {
        1
    }
    fn param_dim(&self) -> usize {
        self.target.len()
    }
    fn horizon(&self) -> usize {
        self.horizon
    }
    fn action_bound(&self) -> f64 {
        1.0
    }
    fn action(&self, _theta: &[f64], _obs: &[f64]) -> f64 {
        0.0
    }
    fn rollout(&self, theta: &[f64], seed: u64) -> Result<Rollout, SearchError> {
        let z: f64 = StandardNormal.sample(&mut ChaCha8Rng::seed_from_u64(seed));
        let h = self.horizon;
        let per_step = self.value(theta) / h as f64 + self.noise * z;
        let rollout = Rollout {
            obs_dim: 1,
            states: vec![0.0; h],
            next_states: vec![0.0; h],
            actions: vec![0.0; h],
            rewards: vec![per_step; h],
            terminated: false,
            horizon: h,
        };
        if let Some(log) = &self.log {
            log.lock().unwrap().push((theta.to_vec(), rollout.ret()));
        }
        Ok(rollout)
    }
    fn kernel(&self, _s: &[f64], _a: f64, _s2: &[f64], _a2: f64) -> f64 {
        1.0
    }
    fn action_width(&self) -> f64 {
        1.0
    }
    fn state_scale(&self) -> Vec<f64> {
        vec![1.0]
    }
    fn initial_params(&self) -> Vec<f64> {
        self.init.clone()
    }
    fn param_scale(&self) -> Vec<f64> {
        self.scale.clone()
    }
    fn q_dim(&self) -> usize {
        1
    }
    fn q_features(&self, _s: &[f64], _a: f64, out: &mut [f64]) {
        out[0] = 1.0;
    }
}

/// CEM settings for the toy bump (the defaults are tuned for cart-pole, whose parameter
/// scale and landscape differ): a population of 20, 4 elites, σ₀ = the scale.
fn toy_cem() -> CemParams {
    CemParams {
        population: 20,
        elite_fraction: 0.2,
        init_std: 1.0,
        smoothing: 0.7,
        extra_noise: 0.1,
        noise_decay: 0,
    }
}

/// PoWER settings for the toy bump: fixed σ = half the scale, the best 10.
fn toy_power() -> PowerParams {
    PowerParams {
        explore_std: 0.5,
        best: 10,
        adapt_variance: false,
        min_std: 0.05,
    }
}

fn cem(params: CemParams) -> Cem {
    Cem::new(params.check().unwrap())
}

fn power(params: PowerParams) -> Power {
    Power::new(params.check().unwrap())
}

#[test]
fn names() {
    assert_eq!(cem(CemParams::default()).name(), "cem");
    assert_eq!(power(PowerParams::default()).name(), "power");
}

#[test]
fn cem_finds_the_maximiser() {
    let task = Bowl::new();
    for seed in 0..3 {
        let (records, mean) = cem(toy_cem())
            .run_with_mean(&task, 600, seed, &mut ())
            .unwrap();
        assert_eq!(records.len(), 600);
        assert!(task.distance(&mean) < 0.1, "seed {seed}: {mean:?}");
        // The executed samples of the last generation are near the optimum too (σ ≈ the
        // extra noise, 0.1 per coordinate).
        let last: f64 = records[580..].iter().map(|r| r.ret).sum::<f64>() / 20.0;
        assert!(
            last > 0.95 * task.value(&task.target),
            "seed {seed}: {last}"
        );
    }
}

#[test]
fn cem_records_every_rollout_in_order() {
    let task = Bowl::new().logging();
    let mut seen: Vec<EpisodeRecord> = Vec::new();
    // 47 episodes: two full generations of 20 and a partial one of 7.
    let records = cem(toy_cem()).run_trial(&task, 47, 5, &mut seen).unwrap();
    assert_eq!(records, seen);
    let executed = task.executed();
    assert_eq!(executed.len(), 47);
    for (k, (r, (theta, ret))) in records.iter().zip(&executed).enumerate() {
        assert_eq!(r.episode, k);
        assert_eq!(r.ret, *ret);
        assert!((r.ret - task.value(theta)).abs() < 1e-12);
        assert_eq!(r.steps, 10);
        assert!((r.reward_per_step - r.ret / 10.0).abs() < 1e-12);
    }
}

#[test]
fn cem_with_one_elite_and_no_smoothing_moves_to_the_best_sample() {
    // population 4, one elite, α = 1, no noise: after the first generation the Gaussian is
    // the point mass on its best sample, so every later sample is that sample.
    let params = CemParams {
        population: 4,
        elite_fraction: 0.25,
        smoothing: 1.0,
        extra_noise: 0.0,
        ..toy_cem()
    };
    let task = Bowl::new().logging();
    cem(params).run_trial(&task, 12, 3, &mut ()).unwrap();
    let executed = task.executed();
    let best = executed[..4]
        .iter()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    for (theta, _) in &executed[4..] {
        assert_eq!(theta, &best.0);
    }
}

#[test]
fn cem_update_matches_a_recomputation() {
    // Two elites of 6, α = 0.5, extra noise 0.3: the second generation's samples must be
    // distributed as N(μ₁, σ₁²) with μ₁, σ₁ recomputed here from the first generation.
    let params = CemParams {
        population: 6,
        elite_fraction: 2.0 / 6.0,
        init_std: 1.0,
        smoothing: 0.5,
        extra_noise: 0.3,
        noise_decay: 0,
    };
    let task = Bowl::new().logging();
    let method = cem(params);
    let mut z2 = Vec::new();
    for seed in 0..200 {
        if let Some(log) = &task.log {
            log.lock().unwrap().clear();
        }
        method.run_trial(&task, 12, seed, &mut ()).unwrap();
        let executed = task.executed();
        let mut first: Vec<&(Vec<f64>, f64)> = executed[..6].iter().collect();
        first.sort_by(|a, b| b.1.total_cmp(&a.1));
        for i in 0..3 {
            let e = [first[0].0[i], first[1].0[i]];
            let m_e = (e[0] + e[1]) / 2.0;
            let s_e = ((e[0] - m_e).powi(2) + (e[1] - m_e).powi(2)).sqrt() / 2f64.sqrt();
            let mu = 0.5 * m_e + 0.5 * task.init[i];
            let s = 0.5 * s_e + 0.5 * 1.0;
            let sigma = (s * s + 0.09).sqrt();
            for (theta, _) in &executed[6..] {
                z2.push(((theta[i] - mu) / sigma).powi(2));
            }
        }
    }
    // 3600 squared standard normals: their mean is 1 ± 0.024.
    let m = z2.iter().sum::<f64>() / z2.len() as f64;
    assert!((m - 1.0).abs() < 0.1, "mean squared residual {m}");
}

#[test]
fn power_improves() {
    let task = Bowl::new();
    let start = task.value(&task.init);
    for seed in 0..3 {
        let (records, mean) = power(toy_power())
            .run_with_mean(&task, 300, seed, &mut ())
            .unwrap();
        assert_eq!(records.len(), 300);
        assert!(
            task.distance(&mean) < 0.5 * task.distance(&task.init),
            "seed {seed}: {mean:?}"
        );
        let first: f64 = records[..20].iter().map(|r| r.ret).sum::<f64>() / 20.0;
        let last: f64 = records[280..].iter().map(|r| r.ret).sum::<f64>() / 20.0;
        assert!(
            last > first && last > start,
            "seed {seed}: {first} → {last}"
        );
    }
}

/// The PoWER mean after every episode, recomputed from the executed parameters and returns.
fn power_means(executed: &[(Vec<f64>, f64)], init: &[f64], best: usize) -> Vec<Vec<f64>> {
    let mut mean = init.to_vec();
    let mut means = vec![mean.clone()];
    for k in 0..executed.len() {
        let least = executed[..=k]
            .iter()
            .map(|e| e.1)
            .fold(f64::INFINITY, f64::min);
        let shift = least.min(0.0);
        let mut idx: Vec<usize> = (0..=k).collect();
        idx.sort_by(|&a, &b| executed[b].1.total_cmp(&executed[a].1));
        idx.truncate(best);
        let total: f64 = idx.iter().map(|&i| executed[i].1 - shift).sum();
        if total > 0.0 {
            let old = mean.clone();
            for j in 0..mean.len() {
                mean[j] += idx
                    .iter()
                    .map(|&i| (executed[i].0[j] - old[j]) * (executed[i].1 - shift))
                    .sum::<f64>()
                    / total;
            }
        }
        means.push(mean.clone());
    }
    means
}

#[test]
fn power_update_matches_a_recomputation() {
    // With the means recomputed from the log, the explorations Θ_k − Θ_{k−1} must be
    // N(0, σ²) draws, σ = 0.5: a wrong weighting or importance set shifts the means and
    // inflates the residuals. Negative returns (offset −1) exercise the shift.
    for offset in [0.0, -1.0] {
        let task = Bowl {
            offset,
            ..Bowl::new().logging()
        };
        power(PowerParams {
            best: 4,
            ..toy_power()
        })
        .run_trial(&task, 400, 11, &mut ())
        .unwrap();
        let executed = task.executed();
        let means = power_means(&executed, &task.init, 4);
        let mut sum = 0.0;
        for (k, (theta, _)) in executed.iter().enumerate() {
            for j in 0..3 {
                sum += ((theta[j] - means[k][j]) / 0.5).powi(2);
            }
        }
        let m = sum / (3.0 * executed.len() as f64);
        assert!((m - 1.0).abs() < 0.15, "offset {offset}: {m}");
        // And the recomputed mean agrees with the method's.
        let (_, mean) = power(PowerParams {
            best: 4,
            ..toy_power()
        })
        .run_with_mean(
            &Bowl {
                offset,
                ..Bowl::new()
            },
            400,
            11,
            &mut (),
        )
        .unwrap();
        for j in 0..3 {
            assert!((mean[j] - means[400][j]).abs() < 1e-9);
        }
    }
}

#[test]
fn power_with_variance_adaptation_improves() {
    let task = Bowl::new();
    let params = PowerParams {
        adapt_variance: true,
        ..toy_power()
    };
    // The adapted σ narrows fast (the importance set's explorations shrink as the mean moves
    // onto them), so this is slower than fixed exploration: it must still move towards Θ*.
    let (_, mean) = power(params).run_with_mean(&task, 300, 2, &mut ()).unwrap();
    assert!(
        task.distance(&mean) < 0.8 * task.distance(&task.init),
        "{mean:?}"
    );
}

#[test]
fn power_keeps_the_mean_when_every_return_is_zero() {
    // A flat zero return: no weight, no update; exploration stays around Θ₀.
    let task = Bowl {
        width: 1e-3,
        ..Bowl::new()
    };
    let (records, mean) = power(toy_power())
        .run_with_mean(&task, 50, 0, &mut ())
        .unwrap();
    assert!(records.iter().all(|r| r.ret == 0.0));
    assert_eq!(mean, task.init);
}

#[test]
fn trials_are_reproducible_and_seeded() {
    let task = Bowl {
        noise: 0.1,
        ..Bowl::new()
    };
    let methods: [Box<dyn ContinuousSearch>; 2] =
        [Box::new(cem(toy_cem())), Box::new(power(toy_power()))];
    for m in &methods {
        let a = m.run_trial(&task, 60, 9, &mut ()).unwrap();
        let b = m.run_trial(&task, 60, 9, &mut ()).unwrap();
        let c = m.run_trial(&task, 60, 10, &mut ()).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }
}

#[test]
fn bad_params_are_errors() {
    let bad_cem = [
        CemParams {
            population: 1,
            ..toy_cem()
        },
        CemParams {
            elite_fraction: 0.0,
            ..toy_cem()
        },
        CemParams {
            elite_fraction: 1.5,
            ..toy_cem()
        },
        CemParams {
            init_std: 0.0,
            ..toy_cem()
        },
        CemParams {
            init_std: f64::NAN,
            ..toy_cem()
        },
        CemParams {
            smoothing: 0.0,
            ..toy_cem()
        },
        CemParams {
            smoothing: 1.1,
            ..toy_cem()
        },
        CemParams {
            extra_noise: -0.1,
            ..toy_cem()
        },
    ];
    for p in bad_cem {
        assert!(
            matches!(p.clone().check(), Err(SearchError::InvalidParameter { .. })),
            "{p:?}"
        );
    }
    let bad_power = [
        PowerParams {
            explore_std: 0.0,
            ..toy_power()
        },
        PowerParams {
            explore_std: f64::INFINITY,
            ..toy_power()
        },
        PowerParams {
            best: 0,
            ..toy_power()
        },
        PowerParams {
            min_std: -1.0,
            ..toy_power()
        },
    ];
    for p in bad_power {
        assert!(
            matches!(p.clone().check(), Err(SearchError::InvalidParameter { .. })),
            "{p:?}"
        );
    }
    // One elite at least, all elites at most.
    let small = CemParams {
        population: 10,
        elite_fraction: 0.01,
        ..toy_cem()
    };
    assert_eq!(small.check().unwrap().elites(), 1);
    assert_eq!(toy_cem().check().unwrap().elites(), 4);
    // The default: round(15 · 0.15) = 2.
    assert_eq!(CemParams::default().check().unwrap().elites(), 2);
}

#[test]
fn bad_tasks_are_errors() {
    let methods: [Box<dyn ContinuousSearch>; 2] =
        [Box::new(cem(toy_cem())), Box::new(power(toy_power()))];
    for m in &methods {
        let short = Bowl {
            init: vec![0.0; 2],
            ..Bowl::new()
        };
        assert!(matches!(
            m.run_trial(&short, 10, 0, &mut ()),
            Err(SearchError::LengthMismatch { .. })
        ));
        let flat = Bowl {
            scale: vec![1.0, 0.0, 1.0],
            ..Bowl::new()
        };
        assert!(matches!(
            m.run_trial(&flat, 10, 0, &mut ()),
            Err(SearchError::InvalidParameter { .. })
        ));
        let broken = Bowl {
            offset: f64::NAN,
            ..Bowl::new()
        };
        assert!(matches!(
            m.run_trial(&broken, 10, 0, &mut ()),
            Err(SearchError::NonFinite { .. })
        ));
    }
}

/// The cart-pole measurements of the notes (release build; not part of the suite):
/// `cargo test --release -p policy-search --test integration -- --ignored --nocapture cartpole_`.
mod cartpole {
    use std::time::Instant;

    use envs::{CartPoleSwingUp, PolicyFeatures};
    use policy_search::{
        CartPoleTask, Cem, CemParams, ContinuousSearch, ContinuousTask, EpisodeRecord, FnObserver,
        LearningCurve, Power, PowerParams, run_trials,
    };

    fn task(features: PolicyFeatures) -> CartPoleTask {
        CartPoleTask::new(CartPoleSwingUp::new(), features)
    }

    /// Mean ± stderr over `trials` of the mean reward per step of the last 20 episodes, and
    /// the AUC.
    fn score(
        method: &dyn ContinuousSearch,
        task: &dyn ContinuousTask,
        trials: usize,
        seed: u64,
    ) -> String {
        let runs = run_trials(method, task, trials, 200, seed, &|_| {}).unwrap();
        let curve = LearningCurve::from_records(&runs).unwrap();
        let last = curve.final_mean(20).unwrap();
        let auc = curve.auc().unwrap();
        format!(
            "last20 {:.4} ± {:.4}  auc {:.4} ± {:.4}",
            last.mean, last.stderr, auc.mean, auc.stderr
        )
    }

    /// The tuning budget: 60 configurations per method in three rounds (24, 24, 12) of 10
    /// trials × 200 episodes each, on seeds apart from the report's. Round 1 showed
    /// exploration widths up to one parameter scale (15 N) too narrow to leave the 30 N
    /// friction zone; rounds 2 and 3 move up and refine; round 4 rescores the four best of each
    /// method on 40 fresh trials and picks the defaults (printed as rounds 0–3).
    #[test]
    #[ignore = "a measurement, run by hand in release"]
    fn cartpole_tuning() {
        let task = task(PolicyFeatures::Paper);
        let rounds: [(&[f64], &[f64]); 2] =
            [(&[0.05, 0.2], &[0.5, 1.0]), (&[0.1, 0.3], &[2.0, 4.0])];
        for (round, (noises, inits)) in rounds.iter().enumerate() {
            for population in [10, 20, 40] {
                for elite_fraction in [0.1, 0.2] {
                    for &extra_noise in *noises {
                        for &init_std in *inits {
                            let p = CemParams {
                                population,
                                elite_fraction,
                                extra_noise,
                                init_std,
                                ..CemParams::default()
                            };
                            let m = Cem::new(p.check().unwrap());
                            println!(
                                "round {round} cem pop {population} elite {elite_fraction} noise {extra_noise} init {init_std}: {}",
                                score(&m, &task, 10, 1000)
                            );
                        }
                    }
                }
            }
        }
        // Round 3: wider initial σ (round 2's best sat at the edge, 4) and the smoothing.
        let round3 = [
            (10, 0.1, 6.0, 0.7),
            (10, 0.1, 8.0, 0.7),
            (10, 0.2, 6.0, 0.7),
            (10, 0.2, 8.0, 0.7),
            (20, 0.1, 6.0, 0.7),
            (20, 0.1, 8.0, 0.7),
            (20, 0.2, 6.0, 0.7),
            (20, 0.2, 8.0, 0.7),
            (20, 0.1, 4.0, 0.5),
            (20, 0.1, 4.0, 1.0),
            (15, 0.15, 4.0, 0.7),
            (15, 0.15, 6.0, 0.7),
        ];
        for (population, elite_fraction, init_std, smoothing) in round3 {
            let p = CemParams {
                population,
                elite_fraction,
                init_std,
                smoothing,
                extra_noise: 0.1,
                ..CemParams::default()
            };
            let m = Cem::new(p.check().unwrap());
            println!(
                "round 2 cem pop {population} elite {elite_fraction} init {init_std} smoothing {smoothing}: {}",
                score(&m, &task, 10, 1000)
            );
        }
        // Round 3 of PoWER: round 2's best (σ = 3 with adaptation) and the floor of σ.
        for explore_std in [2.0, 2.5, 3.0, 3.5] {
            for min_std in [0.05, 0.2, 0.5] {
                let p = PowerParams {
                    explore_std,
                    best: 5,
                    adapt_variance: true,
                    min_std,
                };
                let m = Power::new(p.check().unwrap());
                println!(
                    "round 2 power std {explore_std} best 5 adapt true min_std {min_std}: {}",
                    score(&m, &task, 10, 1000)
                );
            }
        }
        // Round 4, against the winner's curse of picking the best of 60 noisy scores: the
        // four best of each method so far, rescored on 40 fresh tuning trials.
        for (population, elite_fraction, init_std, smoothing) in [
            (20, 0.1, 4.0, 1.0),
            (20, 0.1, 4.0, 0.7),
            (15, 0.15, 6.0, 0.7),
            (20, 0.1, 8.0, 0.7),
        ] {
            let p = CemParams {
                population,
                elite_fraction,
                init_std,
                smoothing,
                extra_noise: 0.1,
                ..CemParams::default()
            };
            let m = Cem::new(p.check().unwrap());
            println!(
                "round 3 cem pop {population} elite {elite_fraction} init {init_std} smoothing {smoothing}: {}",
                score(&m, &task, 40, 2000)
            );
        }
        for (explore_std, best) in [(3.0, 5), (3.0, 10), (3.0, 20), (2.5, 5)] {
            let p = PowerParams {
                explore_std,
                best,
                adapt_variance: true,
                min_std: 0.05,
            };
            let m = Power::new(p.check().unwrap());
            println!(
                "round 3 power std {explore_std} best {best} adapt true: {}",
                score(&m, &task, 40, 2000)
            );
        }
        let power_rounds: [(&[f64], &[bool]); 3] = [
            (&[0.25, 0.5, 1.0, 2.0], &[false, true]),
            (&[3.0, 4.0, 6.0, 8.0], &[false]),
            (&[3.0, 4.0, 6.0, 8.0], &[true]),
        ];
        for (round, (stds, adapts)) in power_rounds.iter().enumerate() {
            for &explore_std in *stds {
                for best in [5, 10, 20] {
                    for &adapt_variance in *adapts {
                        let p = PowerParams {
                            explore_std,
                            best,
                            adapt_variance,
                            ..PowerParams::default()
                        };
                        let m = Power::new(p.check().unwrap());
                        println!(
                            "round {} power std {explore_std} best {best} adapt {adapt_variance}: {}",
                            round.min(1),
                            score(&m, &task, 10, 1000)
                        );
                    }
                }
            }
        }
    }

    #[test]
    #[ignore = "a measurement, run by hand in release"]
    fn cartpole_numbers() {
        let task = task(PolicyFeatures::Paper);
        let cem = Cem::new(CemParams::default().check().unwrap());
        let power = Power::new(PowerParams::default().check().unwrap());
        for m in [&cem as &dyn ContinuousSearch, &power] {
            println!("{} 10 × 200: {}", m.name(), score(m, &task, 10, 0));
            let start = Instant::now();
            let runs = run_trials(m, &task, 50, 200, 0, &|_| {}).unwrap();
            let secs = start.elapsed().as_secs_f64();
            let curve = LearningCurve::from_records(&runs).unwrap();
            let last = curve.final_mean(20).unwrap();
            println!(
                "{} 50 × 200 in {secs:.2} s on {} threads: last20 {:.4} ± {:.4}",
                m.name(),
                rayon::current_num_threads(),
                last.mean,
                last.stderr
            );
        }
    }

    /// The best each policy class reaches: CEM for 5,000 episodes, 8 seeds, three
    /// populations. The task is deterministic, so an executed episode's reward per step is
    /// that Θ's value exactly.
    #[test]
    #[ignore = "a measurement, run by hand in release"]
    fn cartpole_long_cem() {
        for features in [PolicyFeatures::Paper, PolicyFeatures::Rich] {
            let task = task(features);
            let mut overall = (0.0, 0, 0, 0);
            for (population, elite_fraction) in [(15, 0.15), (50, 0.2), (100, 0.1)] {
                let p = CemParams {
                    population,
                    elite_fraction,
                    ..CemParams::default()
                };
                let m = Cem::new(p.check().unwrap());
                let mut bests = Vec::new();
                let mut finals = Vec::new();
                for seed in 0..8u64 {
                    let task = &task;
                    // (reward per step, episode) of the best executed Θ.
                    let mut best = (0.0, 0usize);
                    let mut observer = FnObserver(|r: &EpisodeRecord| {
                        if r.reward_per_step > best.0 {
                            best = (r.reward_per_step, r.episode);
                        }
                    });
                    let (_, mean) = m.run_with_mean(task, 5000, seed, &mut observer).unwrap();
                    bests.push(best.0);
                    finals.push(task.rollout(&mean, 0).unwrap().reward_per_step());
                    if best.0 > overall.0 {
                        overall = (best.0, seed, population, best.1);
                    }
                }
                let mean_best = bests.iter().sum::<f64>() / 8.0;
                let mean_final = finals.iter().sum::<f64>() / 8.0;
                println!(
                    "{features:?} pop {population}: best executed per seed {bests:.2?} (mean {mean_best:.3}); final mean's {mean_final:.3}"
                );
            }
            println!(
                "{features:?}: best {:.3} (seed {}, population {}, episode {})",
                overall.0, overall.1, overall.2, overall.3
            );
        }
    }
}
