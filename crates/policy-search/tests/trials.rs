//! The trial runner (order, seeds, errors, reproducibility across thread counts) and the
//! learning-curve statistics against hand computations.

use std::sync::Mutex;

use policy_search::{
    Cem, CemParams, EpisodeRecord, LearningCurve, MeanStderr, Power, PowerParams, SearchError,
    moving_average, run_parallel, run_trials,
};

use crate::baselines::Bowl;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-12
}

#[test]
fn curve_statistics_by_hand() {
    // Two trials of three episodes.
    let curve = LearningCurve::from_trials(&[vec![1.0, 2.0, 3.0], vec![3.0, 4.0, 8.0]]).unwrap();
    assert_eq!(curve.episodes, vec![0, 1, 2]);
    assert_eq!(curve.mean, vec![2.0, 3.0, 5.5]);
    // Episode 2: values 3, 8; s² = (2.5² + 2.5²)/1 = 12.5; stderr = √(12.5/2) = 2.5.
    for (s, e) in curve.stderr.iter().zip([1.0, 1.0, 2.5]) {
        assert!(close(*s, e), "{s} vs {e}");
    }
    // Per-trial AUC: 2 and 5; mean 3.5, s² = 4.5, stderr = √(4.5/2) = 1.5.
    let auc = curve.auc().unwrap();
    assert!(close(auc.mean, 3.5) && close(auc.stderr, 1.5) && auc.n == 2);
    // Last two episodes: 2.5 and 6; mean 4.25, s² = 6.125, stderr = 1.75.
    let fin = curve.final_mean(2).unwrap();
    assert!(close(fin.mean, 4.25) && close(fin.stderr, 1.75));
    assert_eq!(curve.trials(), 2);
}

#[test]
fn one_trial_has_zero_stderr() {
    let curve = LearningCurve::from_trials(&[vec![1.0, 5.0]]).unwrap();
    assert_eq!(curve.mean, vec![1.0, 5.0]);
    assert_eq!(curve.stderr, vec![0.0, 0.0]);
    assert_eq!(
        MeanStderr::of(&[]),
        MeanStderr {
            mean: 0.0,
            stderr: 0.0,
            n: 0
        }
    );
}

#[test]
fn episodes_to_reach_by_hand() {
    let curve = LearningCurve::from_trials(&[
        // Window 2: trailing means (from episode 1) 0, 0.5, 1 → first reached at count 4.
        vec![0.0, 0.0, 1.0, 1.0, 1.0, 0.0],
        // Never two in a row.
        vec![1.0, 0.0, 1.0, 0.0, 1.0, 0.0],
        // Reached by the first full window, count 2 (not 1: one episode is no window).
        vec![1.0, 1.0, 0.0, 0.0, 0.0, 0.0],
    ])
    .unwrap();
    let reach = curve.episodes_to_reach(1.0, 2).unwrap();
    assert_eq!(reach.per_trial, vec![Some(4), None, Some(2)]);
    assert_eq!(reach.never, 1);
    // Counts 4 and 2: mean 3, s² = 2, stderr = 1.
    assert!(close(reach.reached.mean, 3.0) && close(reach.reached.stderr, 1.0));
    assert_eq!(reach.reached.n, 2);
    // Window 1 is the first episode at the level; level 0.5 with window 2 lets trial 2 reach.
    let w1 = curve.episodes_to_reach(1.0, 1).unwrap();
    assert_eq!(w1.per_trial, vec![Some(3), Some(1), Some(1)]);
    let half = curve.episodes_to_reach(0.5, 2).unwrap();
    assert_eq!(half.per_trial, vec![Some(3), Some(2), Some(2)]);
    // A window longer than the series never reaches anything.
    let long = curve.episodes_to_reach(0.0, 7).unwrap();
    assert_eq!(long.never, 3);
}

#[test]
fn moving_average_by_hand() {
    let v = [1.0, 2.0, 3.0, 4.0];
    assert_eq!(moving_average(&v, 2).unwrap(), vec![1.0, 1.5, 2.5, 3.5]);
    assert_eq!(moving_average(&v, 1).unwrap(), v.to_vec());
    assert_eq!(moving_average(&v, 10).unwrap(), vec![1.0, 1.5, 2.0, 2.5]);
    let curve = LearningCurve::from_trials(&[v.to_vec(), vec![3.0, 2.0, 1.0, 0.0]]).unwrap();
    let smooth = curve.smoothed(3).unwrap();
    assert_eq!(smooth.mean, moving_average(&curve.mean, 3).unwrap());
    assert_eq!(smooth.stderr, moving_average(&curve.stderr, 3).unwrap());
}

#[test]
fn curve_errors() {
    assert!(matches!(
        LearningCurve::from_trials(&[]),
        Err(SearchError::InvalidParameter { .. })
    ));
    assert!(matches!(
        LearningCurve::from_trials(&[vec![1.0, 2.0], vec![1.0]]),
        Err(SearchError::LengthMismatch { .. })
    ));
    assert!(matches!(
        LearningCurve::from_trials(&[vec![1.0, f64::NAN]]),
        Err(SearchError::NonFinite { .. })
    ));
    let curve = LearningCurve::from_trials(&[vec![1.0, 2.0]]).unwrap();
    assert!(curve.episodes_to_reach(1.0, 0).is_err());
    assert!(curve.episodes_to_reach(f64::NAN, 1).is_err());
    assert!(curve.final_mean(0).is_err());
    assert!(curve.final_mean(3).is_err());
    assert!(moving_average(&[1.0], 0).is_err());
    let empty = LearningCurve::from_trials(&[vec![]]).unwrap();
    assert!(empty.is_empty() && empty.auc().is_err());
}

#[test]
fn run_parallel_keeps_trial_order_and_seeds() {
    let out = run_parallel(8, 42, |i, seed| {
        Ok(vec![EpisodeRecord::new(i, seed as f64, 1, 1, false)])
    })
    .unwrap();
    for (i, t) in out.iter().enumerate() {
        assert_eq!(t[0].episode, i);
        assert_eq!(t[0].ret, rl_core::episode_seed(42, i as u64) as f64);
    }
}

#[test]
fn run_parallel_returns_the_first_failing_trial() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    for _ in 0..5 {
        let err = pool
            .install(|| {
                run_parallel(8, 0, |i, _| {
                    if i == 3 || i == 6 {
                        Err(SearchError::len("trial", 0, i))
                    } else {
                        Ok(Vec::new())
                    }
                })
            })
            .unwrap_err();
        assert!(
            matches!(err, SearchError::LengthMismatch { got: 3, .. }),
            "{err}"
        );
    }
}

#[test]
fn run_trials_is_identical_on_one_and_two_threads() {
    let task = Bowl {
        noise: 0.2,
        ..Bowl::new()
    };
    let cem = Cem::new(CemParams::default().check().unwrap());
    let power = Power::new(PowerParams::default().check().unwrap());
    for method in [
        &cem as &dyn policy_search::ContinuousSearch,
        &power as &dyn policy_search::ContinuousSearch,
    ] {
        let mut runs = Vec::new();
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let calls = Mutex::new(Vec::new());
            let out = pool
                .install(|| {
                    run_trials(method, &task, 6, 45, 123, &|n| {
                        calls.lock().unwrap().push(n)
                    })
                })
                .unwrap();
            // One call per episode, counting 1..=270 (in some order).
            let mut calls = calls.into_inner().unwrap();
            calls.sort_unstable();
            assert_eq!(calls, (1..=270).collect::<Vec<_>>());
            assert_eq!(out.len(), 6);
            assert!(out.iter().all(|t| t.len() == 45));
            runs.push(out);
        }
        let bits = |r: &Vec<Vec<EpisodeRecord>>| -> Vec<u64> {
            r.iter().flatten().map(|e| e.ret.to_bits()).collect()
        };
        assert_eq!(bits(&runs[0]), bits(&runs[1]));
        assert_eq!(runs[0], runs[1]);
        // Trial i is the method's trial seeded by episode_seed(123, i).
        for (i, t) in runs[0].iter().enumerate() {
            let alone = method
                .run_trial(&task, 45, rl_core::episode_seed(123, i as u64), &mut ())
                .unwrap();
            assert_eq!(&alone, t);
        }
        // Different trials differ.
        assert_ne!(runs[0][0], runs[0][1]);
    }
}

#[test]
fn public_types_are_send_and_sync() {
    fn check<T: Send + Sync>() {}
    check::<Cem>();
    check::<Power>();
    check::<LearningCurve>();
    check::<policy_search::ReachSummary>();
    check::<MeanStderr>();
}
