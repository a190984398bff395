//! Algorithm 1 on gridworlds (`TabularMrfSearch`) and its regularised Bellman error.

use envs::{GridFamilyParams, Gridworld};
use mrf_graph::policy_gram;
use policy_search::SearchError;
use policy_search::{
    ActionTransitions, EpisodeRecord, TabularMrfSearch, TabularSearchParams, tabular_bellman_error,
    unit_degree_kernel,
};
use rand::rngs::ChaCha8Rng;
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rl_core::{
    BellmanNorm, BellmanParams, HorizonStep, Regularizer, RlError, backward_induction,
    sequential_bellman_error,
};

fn smooth_grid(size: usize, seed: u64) -> Gridworld {
    GridFamilyParams::smooth(size, size)
        .check()
        .unwrap()
        .sample(&mut ChaCha8Rng::seed_from_u64(seed))
        .unwrap()
}

#[test]
fn bad_parameters_are_errors() {
    let ok = TabularSearchParams::new(0.1);
    assert!(ok.clone().check().is_ok());
    assert!(TabularSearchParams::values_only().check().is_ok());
    for bad in [
        ok.clone().eps(0.0),
        ok.clone().tau0(-1.0),
        ok.clone().tau_min(0.0),
        ok.clone().tau0(0.1).tau_min(0.2),
        ok.clone().cooling(0.0),
        ok.clone().cooling(1.5),
        ok.clone().lambda_step(0.0),
        ok.clone().lambda_decay(-1.0),
        ok.clone().rho(f64::NAN),
        ok.clone().max_candidates(0),
        ok.clone().unvisited_value(f64::INFINITY),
    ] {
        assert!(bad.check().is_err());
    }
    // A kernel over another number of states.
    let grid = smooth_grid(4, 0);
    let other = smooth_grid(5, 0);
    let search = TabularMrfSearch::new(ok.check().unwrap());
    assert!(
        search
            .run_trial(grid.mdp(), &other.kernel(), 2, 0, &mut ())
            .is_err()
    );
}

#[test]
fn names_follow_the_experiment_contract() {
    let mrf = TabularMrfSearch::new(TabularSearchParams::new(0.05).check().unwrap());
    assert_eq!(mrf.name(), "mrf-eps-0.05");
    let base = TabularMrfSearch::new(TabularSearchParams::values_only().check().unwrap());
    assert_eq!(base.name(), "values-only");
}

/// docs/design.md §3: the regularised Bellman error must rank a smooth policy below the same
/// policy with its actions shuffled among states (on the exact model, every row observed).
/// The search's score is the relative error (residual over target): the absolute one ranks
/// the shuffled policy lower on most of these grids, because its values, and with them its
/// residuals, are about half as large (module docs of `tabular`).
/// The optimal policy of `grid` and the same actions shuffled among the states of each step
/// (seeded), scored on the exact model by the RKHS-regularised L2 error with ρ = `rho`.
fn optimum_and_shuffle(
    grid: &Gridworld,
    seed: u64,
    rho: f64,
) -> (
    policy_search::TabularBellmanFit,
    policy_search::TabularBellmanFit,
) {
    let mdp = grid.mdp();
    let kernel = unit_degree_kernel(&grid.kernel()).unwrap();
    let transitions = ActionTransitions::from_mdp(mdp);
    let rewards = mdp.reward_table();
    let optimal = backward_induction(mdp).unwrap();
    let smooth: Vec<u32> = optimal
        .policy
        .rules()
        .iter()
        .flat_map(|r| r.actions().iter().copied())
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut shuffled = smooth.clone();
    for step in shuffled.chunks_mut(mdp.num_states()) {
        step.shuffle(&mut rng);
    }
    let score = |policy: &[u32]| {
        tabular_bellman_error(
            &kernel,
            &transitions,
            &rewards,
            policy,
            mdp.gamma(),
            Regularizer::Rkhs,
            rho,
        )
        .unwrap()
    };
    (score(&smooth), score(&shuffled))
}

/// The measurement behind the choice of a relative discard score (module docs of `tabular`;
/// not a check, run it with `cargo test --release -p policy-search --test integration
/// tabular::measure_absolute_against_relative -- --ignored --nocapture`): on 10 grids of each
/// group, how often the optimum scores a higher absolute error, and a lower relative one,
/// than its own actions shuffled among states (exact model, ρ = 0.1).
#[test]
#[ignore = "a measurement, run by hand in release"]
fn measure_absolute_against_relative() {
    for (name, params) in [
        ("smooth 6x6", GridFamilyParams::smooth(6, 6)),
        ("smooth 8x8", GridFamilyParams::smooth(8, 8)),
        ("rough 6x6", GridFamilyParams::rough(6, 6)),
    ] {
        let (mut abs_worse, mut rel_better, mut rel) = (0, 0, (0.0, 0.0));
        for seed in 0..10 {
            let grid = params
                .check()
                .unwrap()
                .sample(&mut ChaCha8Rng::seed_from_u64(seed))
                .unwrap();
            let (a, b) = optimum_and_shuffle(&grid, seed, 0.1);
            abs_worse += usize::from(a.per_transition > b.per_transition);
            rel_better += usize::from(a.relative < b.relative);
            rel.0 += a.relative / 10.0;
            rel.1 += b.relative / 10.0;
        }
        println!(
            "{name}: optimum's absolute error above the shuffle's on {abs_worse}/10 grids, \
             relative error below it on {rel_better}/10 (mean relative {:.3} vs {:.3})",
            rel.0, rel.1
        );
    }
}

#[test]
fn regularised_bellman_error_prefers_smooth_policies() {
    for seed in 0..8 {
        let grid = smooth_grid(6, seed);
        let mdp = grid.mdp();
        let n = mdp.num_states();
        let (a, b) = optimum_and_shuffle(&grid, seed, 0.1);
        assert_eq!(a.rows, n * mdp.horizon());
        assert!(
            a.relative < b.relative,
            "seed {seed}: smooth {} vs shuffled {}",
            a.relative,
            b.relative
        );
        // Without the penalty the weights are free and K_π is invertible: both fit exactly,
        // which is the pitfall the penalty removes.
        let (_, free) = optimum_and_shuffle(&grid, seed, 0.0);
        assert!(free.per_transition < 1e-8);
    }
}

/// With every row observed, the tabular error is rl-core's backward sequential horizon error
/// (sparse solver, PSD check), which the dense closed form must reproduce.
#[test]
fn tabular_bellman_error_matches_rl_core_on_the_exact_model() {
    let grid = smooth_grid(5, 2);
    let mdp = grid.mdp();
    let (n, h) = (mdp.num_states(), mdp.horizon());
    let kernel = unit_degree_kernel(&grid.kernel()).unwrap();
    let transitions = ActionTransitions::from_mdp(mdp);
    let rewards = mdp.reward_table();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let policy: Vec<u32> = (0..n * h).map(|_| rng.random_range(0..4)).collect();
    for (regularizer, rho) in [(Regularizer::Rkhs, 0.1), (Regularizer::Ridge, 0.3)] {
        let ours = tabular_bellman_error(
            &kernel,
            &transitions,
            &rewards,
            &policy,
            mdp.gamma(),
            regularizer,
            rho,
        )
        .unwrap();
        let grams: Vec<_> = (0..h)
            .map(|t| policy_gram(&kernel, &policy[t * n..(t + 1) * n]).unwrap())
            .collect();
        let rows: Vec<_> = (0..h)
            .map(|t| {
                transitions
                    .policy_rows(&policy[t * n..(t + 1) * n])
                    .unwrap()
            })
            .collect();
        let r: Vec<Vec<f64>> = (0..h)
            .map(|t| {
                (0..n)
                    .map(|s| rewards[s * 4 + policy[t * n + s] as usize])
                    .collect()
            })
            .collect();
        let steps: Vec<_> = (0..h)
            .map(|t| HorizonStep {
                gram: &grams[t],
                transitions: &rows[t],
                rewards: &r[t],
            })
            .collect();
        let params = BellmanParams::new()
            .gamma(mdp.gamma())
            .norm(BellmanNorm::L2)
            .regularizer(regularizer)
            .rho(rho)
            .check()
            .unwrap();
        let reference = sequential_bellman_error(&steps, &params).unwrap();
        assert!((ours.per_transition - reference.per_transition).abs() < 1e-10);
        for t in 0..h {
            for (a, b) in ours.weights[t * n..(t + 1) * n]
                .iter()
                .zip(&reference.steps[t].weights)
            {
                assert!((a - b).abs() < 1e-9, "step {t}: {a} vs {b}");
            }
        }
    }
}

/// A gridworld's unit-weight kernel is indefinite for a policy with equal actions, which the
/// RKHS penalty refuses; the rescaled one is diagonally dominant.
#[test]
fn the_unit_degree_kernel_makes_the_rkhs_penalty_a_norm() {
    let grid = smooth_grid(4, 1);
    let mdp = grid.mdp();
    let n = mdp.num_states();
    let transitions = ActionTransitions::from_mdp(mdp);
    let rewards = mdp.reward_table();
    let same = vec![1u32; n * mdp.horizon()];
    let raw = tabular_bellman_error(
        &grid.kernel(),
        &transitions,
        &rewards,
        &same,
        mdp.gamma(),
        Regularizer::Rkhs,
        0.1,
    );
    assert!(matches!(
        raw,
        Err(SearchError::Rl(RlError::NotPositiveSemidefinite { .. }))
    ));
    let scaled = unit_degree_kernel(&grid.kernel()).unwrap();
    for i in 0..n {
        let degree: f64 = scaled.graph().weights(i).iter().map(|w| w.abs()).sum();
        assert!(degree <= 1.0 + 1e-15);
    }
    // Interior cells have 4 neighbours: every weight is 1/4.
    assert!(scaled.graph().edges().all(|(_, _, w)| w == 0.25));
    assert!(
        tabular_bellman_error(
            &scaled,
            &transitions,
            &rewards,
            &same,
            mdp.gamma(),
            Regularizer::Rkhs,
            0.1
        )
        .is_ok()
    );
    // Already diagonally dominant: unchanged.
    assert_eq!(unit_degree_kernel(&scaled).unwrap(), scaled);
}

fn mean(records: &[EpisodeRecord]) -> f64 {
    records.iter().map(|r| r.regret.unwrap()).sum::<f64>() / records.len() as f64
}

#[test]
fn regret_falls_on_a_smooth_gridworld() {
    let episodes = 60;
    for (name, params) in [
        ("mrf", TabularSearchParams::new(0.08)),
        ("values-only", TabularSearchParams::values_only()),
    ] {
        let search = TabularMrfSearch::new(params.check().unwrap());
        let (mut first, mut last) = (0.0, 0.0);
        for seed in 0..3 {
            let grid = smooth_grid(5, 10 + seed);
            let records = search
                .run_trial(grid.mdp(), &grid.kernel(), episodes, seed, &mut ())
                .unwrap();
            assert_eq!(records.len(), episodes);
            assert!(records.iter().all(|r| r.regret.unwrap() >= -1e-9));
            first += mean(&records[..20]) / 3.0;
            last += mean(&records[episodes - 20..]) / 3.0;
        }
        // Falls by more than half from the first 20 episodes to the last 20.
        assert!(last < 0.5 * first, "{name}: first {first}, last {last}");
    }
}

#[test]
fn records_are_reproducible_and_the_baseline_keeps_lambda_at_zero() {
    let grid = smooth_grid(4, 3);
    let mrf = TabularMrfSearch::new(TabularSearchParams::new(0.02).check().unwrap());
    let mut observed: Vec<EpisodeRecord> = Vec::new();
    let a = mrf
        .run_trial(grid.mdp(), &grid.kernel(), 15, 7, &mut observed)
        .unwrap();
    let b = mrf
        .run_trial(grid.mdp(), &grid.kernel(), 15, 7, &mut ())
        .unwrap();
    assert_eq!(a, b);
    assert_eq!(a, observed);
    let c = mrf
        .run_trial(grid.mdp(), &grid.kernel(), 15, 8, &mut ())
        .unwrap();
    assert_ne!(a, c);
    // A tight ε discards, and λ moves off 0.
    assert!(a.iter().any(|r| r.discarded > 0));
    assert!(a.iter().any(|r| r.lambda_norm.unwrap() > 0.0));
    for r in &a {
        assert!(r.discarded <= r.candidates && r.candidates <= 8);
        assert_eq!(r.kept_least_bad, r.discarded == r.candidates);
    }

    let base = TabularMrfSearch::new(TabularSearchParams::values_only().check().unwrap());
    let records = base
        .run_trial(grid.mdp(), &grid.kernel(), 15, 7, &mut ())
        .unwrap();
    for r in &records {
        assert_eq!((r.candidates, r.discarded, r.kept_least_bad), (1, 0, false));
        assert_eq!(r.lambda_norm, Some(0.0));
        assert_eq!(r.bellman_error, None);
    }
    // The temperature schedule: τ₀, then cooled geometrically down to the floor.
    let p = TabularSearchParams::values_only();
    assert_eq!(records[0].tau, Some(p.tau0));
    assert!((records[1].tau.unwrap() - p.cooling * p.tau0).abs() < 1e-15);
}

/// Trials run in parallel elsewhere: a trial's records must not depend on the thread count
/// (Gibbs draws, dense and sparse factorisations inside one trial).
#[test]
fn records_do_not_depend_on_the_thread_count() {
    let grid = smooth_grid(5, 6);
    let search = TabularMrfSearch::new(TabularSearchParams::new(0.06).check().unwrap());
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                search
                    .run_trial(grid.mdp(), &grid.kernel(), 12, 3, &mut ())
                    .unwrap()
            })
    };
    assert_eq!(run(1), run(4));
}

/// The measurement behind the numbers in the report (not a check; run it with
/// `cargo test --release -p policy-search --test integration tabular::measure -- --ignored
/// --nocapture`): 8×8 smooth and rough grids, 100 episodes, 10 seeds (one grid per seed),
/// Algorithm 1 at several ε against values-only with otherwise equal parameters
/// (`MFP_UNVISITED=0` for the neutral value of untried pairs).
#[test]
#[ignore]
fn measure_on_8x8_grids() {
    let (size, episodes, seeds) = (8, 100, 10u64);
    for (family, params) in [
        ("smooth", GridFamilyParams::smooth(size, size)),
        ("rough", GridFamilyParams::rough(size, size)),
    ] {
        let mut methods = vec![TabularSearchParams::values_only()];
        methods.extend([0.06, 0.08, 0.1, 0.15].map(TabularSearchParams::new));
        // `MFP_UNVISITED=v` replaces the value of untried pairs (the module docs compare 0).
        if let Some(v) = std::env::var("MFP_UNVISITED")
            .ok()
            .and_then(|v| v.parse().ok())
        {
            methods = methods.into_iter().map(|p| p.unvisited_value(v)).collect();
        }
        for p in methods {
            let search = TabularMrfSearch::new(p.check().unwrap());
            let (mut last, mut all, mut discarded) = (Vec::new(), Vec::new(), 0usize);
            let start = std::time::Instant::now();
            for seed in 0..seeds {
                let grid = params
                    .check()
                    .unwrap()
                    .sample(&mut ChaCha8Rng::seed_from_u64(1000 + seed))
                    .unwrap();
                let r = search
                    .run_trial(grid.mdp(), &grid.kernel(), episodes, seed, &mut ())
                    .unwrap();
                last.push(mean(&r[episodes - 10..]));
                all.push(mean(&r));
                discarded += r.iter().map(|r| r.discarded).sum::<usize>();
            }
            let ms = start.elapsed().as_secs_f64() * 1e3 / (episodes as f64 * seeds as f64);
            let stats = |x: &[f64]| {
                let m = x.iter().sum::<f64>() / x.len() as f64;
                let var = x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() - 1) as f64;
                (m, (var / x.len() as f64).sqrt())
            };
            let ((lm, ls), (am, as_)) = (stats(&last), stats(&all));
            println!(
                "{family:6} {:14} final regret {lm:.3} ± {ls:.3}   mean regret {am:.3} ± {as_:.3}   \
                 discarded/episode {:.2}   {ms:.2} ms/episode",
                search.name(),
                discarded as f64 / (episodes as f64 * seeds as f64),
            );
        }
    }
}
