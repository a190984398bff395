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
        let (records, mean) = cem(CemParams::default())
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
    let records = cem(CemParams::default())
        .run_trial(&task, 47, 5, &mut seen)
        .unwrap();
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
        ..CemParams::default()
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
        let (records, mean) = power(PowerParams::default())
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
            ..PowerParams::default()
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
            ..PowerParams::default()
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
        ..PowerParams::default()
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
    let (records, mean) = power(PowerParams::default())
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
    let methods: [Box<dyn ContinuousSearch>; 2] = [
        Box::new(cem(CemParams::default())),
        Box::new(power(PowerParams::default())),
    ];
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
            ..CemParams::default()
        },
        CemParams {
            elite_fraction: 0.0,
            ..CemParams::default()
        },
        CemParams {
            elite_fraction: 1.5,
            ..CemParams::default()
        },
        CemParams {
            init_std: 0.0,
            ..CemParams::default()
        },
        CemParams {
            init_std: f64::NAN,
            ..CemParams::default()
        },
        CemParams {
            smoothing: 0.0,
            ..CemParams::default()
        },
        CemParams {
            smoothing: 1.1,
            ..CemParams::default()
        },
        CemParams {
            extra_noise: -0.1,
            ..CemParams::default()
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
            ..PowerParams::default()
        },
        PowerParams {
            explore_std: f64::INFINITY,
            ..PowerParams::default()
        },
        PowerParams {
            best: 0,
            ..PowerParams::default()
        },
        PowerParams {
            min_std: -1.0,
            ..PowerParams::default()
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
        ..CemParams::default()
    };
    assert_eq!(small.check().unwrap().elites(), 1);
    assert_eq!(CemParams::default().check().unwrap().elites(), 4);
}

#[test]
fn bad_tasks_are_errors() {
    let methods: [Box<dyn ContinuousSearch>; 2] = [
        Box::new(cem(CemParams::default())),
        Box::new(power(PowerParams::default())),
    ];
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
