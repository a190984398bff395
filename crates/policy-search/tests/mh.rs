//! Metropolis–Hastings: the chain samples its target, adapts its scale, rejects broken moves.

use policy_search::{MetropolisHastings, MhParams, SearchError};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

/// Log-density of `N(mean, Σ)` up to a constant, Σ = [[s11, s12], [s12, s22]].
fn gaussian_2d(mean: [f64; 2], s11: f64, s12: f64, s22: f64) -> impl Fn(&[f64]) -> f64 {
    let det = s11 * s22 - s12 * s12;
    let (p11, p12, p22) = (s22 / det, -s12 / det, s11 / det);
    move |x: &[f64]| {
        let (a, b) = (x[0] - mean[0], x[1] - mean[1]);
        -0.5 * (p11 * a * a + 2.0 * p12 * a * b + p22 * b * b)
    }
}

/// Sample moments of the chain's post-adaptation states.
fn moments(samples: &[[f64; 2]]) -> ([f64; 2], [f64; 3]) {
    let n = samples.len() as f64;
    let mut m = [0.0; 2];
    for s in samples {
        m[0] += s[0] / n;
        m[1] += s[1] / n;
    }
    let mut c = [0.0; 3];
    for s in samples {
        let (a, b) = (s[0] - m[0], s[1] - m[1]);
        c[0] += a * a / n;
        c[1] += a * b / n;
        c[2] += b * b / n;
    }
    (m, c)
}

/// The batch-means standard error of the mean of `x` (50 batches): the chain's samples are
/// correlated, so the tolerance comes from the chain itself, not from `1/√n`.
fn batch_stderr(x: &[f64]) -> f64 {
    let batches = 50;
    let len = x.len() / batches;
    let means: Vec<f64> = (0..batches)
        .map(|b| x[b * len..(b + 1) * len].iter().sum::<f64>() / len as f64)
        .collect();
    let grand = means.iter().sum::<f64>() / batches as f64;
    let var = means.iter().map(|m| (m - grand).powi(2)).sum::<f64>() / (batches - 1) as f64;
    (var / batches as f64).sqrt()
}

#[test]
fn correlated_gaussian_moments_match() {
    let (mean, s11, s12, s22) = ([1.0, -2.0], 2.0, 1.2, 1.0);
    let params = MhParams::new()
        .steps(200_000)
        .adaptation_steps(5_000)
        .target_acceptance(0.3)
        .check()
        .unwrap();
    let mh = MetropolisHastings::new(params, vec![1.0, 0.5]).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut samples = Vec::with_capacity(200_000);
    let chain = mh
        .run_from(
            &[5.0, 5.0],
            1.0,
            gaussian_2d(mean, s11, s12, s22),
            &mut rng,
            |x, _| samples.push([x[0], x[1]]),
        )
        .unwrap();
    assert_eq!(samples.len(), 200_000);
    assert_eq!(chain.evaluations, 205_001);
    let (m, c) = moments(&samples);
    let x0: Vec<f64> = samples.iter().map(|s| s[0]).collect();
    let x1: Vec<f64> = samples.iter().map(|s| s[1]).collect();
    let (e0, e1) = (batch_stderr(&x0), batch_stderr(&x1));
    // The batch-means error must itself be reasonable for a mixing chain.
    assert!(e0 < 0.05 && e1 < 0.05, "stderr {e0} {e1}");
    assert!((m[0] - mean[0]).abs() < 4.0 * e0, "mean {m:?}, stderr {e0}");
    assert!((m[1] - mean[1]).abs() < 4.0 * e1, "mean {m:?}, stderr {e1}");
    // Second moments: the same chain-length tolerance, scaled by the variance.
    for (got, want, e) in [(c[0], s11, e0), (c[1], s12, e0.max(e1)), (c[2], s22, e1)] {
        assert!(
            (got - want).abs() < 8.0 * e * s11.sqrt(),
            "cov {c:?} vs {want}"
        );
    }
    assert!(chain.best_log_density <= 0.0 && chain.best_log_density > -1e-3);
}

#[test]
fn adapted_acceptance_is_near_the_target() {
    for (target, seed) in [(0.25, 1), (0.5, 2)] {
        let params = MhParams::new()
            .steps(20_000)
            .adaptation_steps(20_000)
            .target_acceptance(target)
            .scale_bounds(1e-3, 100.0)
            .check()
            .unwrap();
        // Badly scaled coordinates: the global scale must compensate.
        let mh = MetropolisHastings::new(params, vec![10.0, 10.0]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let chain = mh
            .run(
                &[0.0, 0.0],
                gaussian_2d([0.0, 0.0], 1.0, 0.5, 1.0),
                &mut rng,
            )
            .unwrap();
        assert!(
            (chain.acceptance - target).abs() < 0.04,
            "target {target}: acceptance {}",
            chain.acceptance
        );
        assert!(chain.scale < 1.0, "scale {}", chain.scale);
    }
}

#[test]
fn non_finite_log_densities_are_rejected_moves() {
    // Uniform on the unit square; outside it −∞ on one side, NaN on the other, +∞ beyond.
    let density = |x: &[f64]| {
        if x[0] < 0.0 {
            f64::NEG_INFINITY
        } else if x[0] > 1.0 || x[1] > 1.0 {
            f64::NAN
        } else if x[1] < 0.0 {
            f64::INFINITY
        } else {
            0.0
        }
    };
    let params = MhParams::new().steps(100_000).check().unwrap();
    let mh = MetropolisHastings::new(params, vec![0.3, 0.3]).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut sum = [0.0; 2];
    let mut outside = 0;
    let chain = mh
        .run_from(&[0.5, 0.5], 1.0, density, &mut rng, |x, lp| {
            sum[0] += x[0];
            sum[1] += x[1];
            outside += (!(0.0..=1.0).contains(&x[0]) || !(0.0..=1.0).contains(&x[1])) as usize;
            assert_eq!(lp, 0.0);
        })
        .unwrap();
    assert_eq!(outside, 0);
    assert!(chain.acceptance > 0.2 && chain.acceptance < 0.8);
    for s in sum {
        assert!((s / 100_000.0 - 0.5).abs() < 0.02, "mean {}", s / 1e5);
    }
}

#[test]
fn a_bad_start_is_an_error() {
    let mh = MetropolisHastings::new(MhParams::new().check().unwrap(), vec![1.0]).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let flat = |_: &[f64]| 0.0;
    assert!(matches!(
        mh.run(&[f64::NAN], flat, &mut rng),
        Err(SearchError::NonFinite { .. })
    ));
    assert!(matches!(
        mh.run(&[0.0], |_: &[f64]| f64::NAN, &mut rng),
        Err(SearchError::NonFinite { .. })
    ));
    assert!(matches!(
        mh.run(&[0.0], |_: &[f64]| f64::NEG_INFINITY, &mut rng),
        Err(SearchError::NonFinite { .. })
    ));
    assert!(matches!(
        mh.run(&[0.0, 1.0], flat, &mut rng),
        Err(SearchError::LengthMismatch { .. })
    ));
}

#[test]
fn bad_params_are_errors() {
    assert!(MhParams::new().steps(0).check().is_err());
    assert!(MhParams::new().target_acceptance(1.0).check().is_err());
    assert!(MhParams::new().target_acceptance(0.0).check().is_err());
    assert!(MhParams::new().initial_scale(0.0).check().is_err());
    assert!(MhParams::new().scale_bounds(1.0, 0.5).check().is_err());
    assert!(MhParams::new().scale_bounds(0.0, 0.5).check().is_err());
    assert!(MhParams::new().adaptation_gain(f64::NAN).check().is_err());
    assert!(MhParams::new().steps(0).adaptation_steps(1).check().is_ok());
    let ok = MhParams::new().check().unwrap();
    assert!(MetropolisHastings::new(ok.clone(), vec![]).is_err());
    assert!(MetropolisHastings::new(ok, vec![1.0, -1.0]).is_err());
}

/// The frozen-scale kernel leaves its target invariant: on a bimodal 1-D mixture the chain's
/// occupation of ten intervals matches their exact probabilities (a check of detailed balance
/// through its consequence, the stationary distribution).
#[test]
fn bimodal_occupation_matches_the_exact_probabilities() {
    // 0.3 N(−2, 0.5²) + 0.7 N(1.5, 0.8²).
    let pdf = |x: f64| {
        let g = |m: f64, s: f64| (-(x - m).powi(2) / (2.0 * s * s)).exp() / s;
        0.3 * g(-2.0, 0.5) + 0.7 * g(1.5, 0.8)
    };
    let edges: Vec<f64> = (0..=10).map(|k| -4.0 + 0.8 * k as f64).collect();
    // Exact interval masses by a fine midpoint rule (normalised over a wide range).
    let mass = |a: f64, b: f64| {
        let n = 20_000;
        let h = (b - a) / n as f64;
        (0..n).map(|i| pdf(a + (i as f64 + 0.5) * h)).sum::<f64>() * h
    };
    let total = mass(-12.0, 12.0);
    let params = MhParams::new().steps(400_000).check().unwrap();
    let mh = MetropolisHastings::new(params, vec![2.0]).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut counts = [0usize; 10];
    mh.run_from(
        &[0.0],
        1.0,
        |x: &[f64]| pdf(x[0]).ln(),
        &mut rng,
        |x, _| {
            if let Some(k) = edges.windows(2).position(|w| x[0] >= w[0] && x[0] < w[1]) {
                counts[k] += 1;
            }
        },
    )
    .unwrap();
    for k in 0..10 {
        let want = mass(edges[k], edges[k + 1]) / total;
        let got = counts[k] as f64 / 400_000.0;
        assert!((got - want).abs() < 0.01, "interval {k}: {got} vs {want}");
    }
}
