//! The baselines and the trial harness of the cart-pole experiment (paper §5.1, Figure 1).
//!
//! - `policy_search/trial200/<method>`: one trial of 200 episodes of CEM or PoWER on the
//!   default (non-uniform friction) cart-pole task with the paper's policy class, on one
//!   thread. Criterion reports elements per second: episodes per second. The budget
//!   is 50 trials × 200 episodes in under 10 minutes on 2 cores, i.e. at least ≈ 33 episodes
//!   per second per core, all methods included; the baselines should use a small part of it.
//! - `policy_search/mrf_trial200/<method>`: the same for Algorithm 1 (`EpisodicMrfSearch` at
//!   its default ε) and its λ = 0 comparison (`values-only`), the costly methods of the run.
//! - `policy_search/tabular100/<family>/<method>`: one trial of 100 episodes of the tabular
//!   Algorithm 1 (`TabularMrfSearch`, ε = 0.08, the best of its measurement) and values-only on an 8 × 8 grid of each
//!   gridworld family (`mfp gridworld`'s default size and budget).
//! - `policy_search/curve/50x200`: the learning curve, AUC, end level and episodes-to-reach of
//!   50 trials × 200 episodes (the statistics of the report).

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use envs::{CartPoleSwingUp, GridFamilyParams, PolicyFeatures};
use policy_search::{
    CartPoleTask, Cem, CemParams, ContinuousSearch, EpisodicMrfSearch, LearningCurve,
    MrfSearchParams, Power, PowerParams, TabularMrfSearch, TabularSearchParams,
};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

const EPISODES: usize = 200;

/// One 200-episode trial of each method per iteration, a new seed each time.
fn bench_trials(
    c: &mut Criterion,
    group: &str,
    sample_size: usize,
    methods: &[&dyn ContinuousSearch],
) {
    let task = CartPoleTask::new(CartPoleSwingUp::new(), PolicyFeatures::Paper);
    let mut group = c.benchmark_group(group);
    group.throughput(Throughput::Elements(EPISODES as u64));
    group.sample_size(sample_size);
    for method in methods {
        let mut seed = 0;
        group.bench_function(method.name(), |b| {
            b.iter(|| {
                seed += 1;
                method
                    .run_trial(black_box(&task), EPISODES, seed, &mut ())
                    .expect("a trial on a valid task")
                    .len()
            })
        });
    }
    group.finish();
}

fn trials(c: &mut Criterion) {
    let cem = Cem::new(CemParams::default().check().expect("valid defaults"));
    let power = Power::new(PowerParams::default().check().expect("valid defaults"));
    bench_trials(c, "policy_search/trial200", 20, &[&cem, &power]);
}

fn mrf_trials(c: &mut Criterion) {
    let mrf = EpisodicMrfSearch::new(MrfSearchParams::default().check().expect("valid defaults"));
    let values = EpisodicMrfSearch::new(
        MrfSearchParams::values_only_defaults()
            .check()
            .expect("valid defaults"),
    );
    bench_trials(c, "policy_search/mrf_trial200", 10, &[&mrf, &values]);
}

fn tabular_trials(c: &mut Criterion) {
    const GRID_EPISODES: usize = 100;
    let mut group = c.benchmark_group("policy_search/tabular100");
    group.throughput(Throughput::Elements(GRID_EPISODES as u64));
    group.sample_size(10);
    for (family, params) in [
        ("smooth", GridFamilyParams::smooth(8, 8)),
        ("nonsmooth", GridFamilyParams::rough(8, 8)),
    ] {
        let grid = params
            .check()
            .expect("valid family")
            .sample(&mut ChaCha8Rng::seed_from_u64(3))
            .expect("a grid");
        let kernel = grid.kernel();
        for params in [
            TabularSearchParams::new(0.08),
            TabularSearchParams::values_only(),
        ] {
            let search = TabularMrfSearch::new(params.check().expect("valid defaults"));
            let mut seed = 0;
            group.bench_function(format!("{family}/{}", search.name()), |b| {
                b.iter(|| {
                    seed += 1;
                    search
                        .run_trial(black_box(grid.mdp()), &kernel, GRID_EPISODES, seed, &mut ())
                        .expect("a trial on a valid grid")
                        .len()
                })
            });
        }
    }
    group.finish();
}

fn curve(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    // Reward-per-step-like series: multiples of 1/50 rising with the episode.
    let series: Vec<Vec<f64>> = (0..50)
        .map(|_| {
            (0..EPISODES)
                .map(|k| {
                    let p = k as f64 / EPISODES as f64;
                    (rng.random::<f64>() * 50.0 * p).floor() / 50.0
                })
                .collect()
        })
        .collect();
    c.bench_function("policy_search/curve/50x200", |b| {
        b.iter(|| {
            let curve = LearningCurve::from_trials(black_box(&series)).expect("valid series");
            let auc = curve.auc().expect("episodes");
            let last = curve.final_mean(20).expect("episodes");
            let reach = curve.episodes_to_reach(0.3, 10).expect("valid level");
            auc.mean + last.mean + reach.reached.mean
        })
    });
}

criterion_group!(benches, trials, mrf_trials, tabular_trials, curve);
criterion_main!(benches);
