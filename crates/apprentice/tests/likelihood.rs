//! The log-likelihood and its gradient against brute force, `mrf-infer`'s exact partition
//! function and finite differences.

use apprentice::likelihood::MAX_EXACT_LIMIT;
use apprentice::{
    ApprenticeError, LargeComponents, LikelihoodParams, LogZMethod, StepMrf, ValidLikelihoodParams,
    component_log_partitions, component_methods, expected_statistics, log_likelihood,
};
use mrf_infer::{ExactParams, log_partition};
use proptest::prelude::*;
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

use crate::step::{RawModel, Shape};

pub fn shape(nodes: usize, max_labels: u32, edges: usize, coupling: f64) -> Shape {
    Shape {
        nodes,
        max_labels,
        dim: 2,
        extra_params: 2,
        edges,
        coupling,
    }
}

/// `log Σ_x exp(score(x))`, `E[s]` by enumerating every joint labelling.
pub fn brute_force(raw: &RawModel, w: &[f64]) -> (f64, Vec<f64>) {
    let xs = raw.labellings();
    let scores: Vec<f64> = xs.iter().map(|x| raw.score(w, x)).collect();
    let m = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let z: f64 = scores.iter().map(|s| (s - m).exp()).sum();
    let mut e = vec![0.0; raw.n_params];
    for (x, s) in xs.iter().zip(&scores) {
        let p = (s - m).exp() / z;
        for (ep, sp) in e.iter_mut().zip(raw.statistics(x)) {
            *ep += p * sp;
        }
    }
    (m + z.ln(), e)
}

fn exact() -> ValidLikelihoodParams {
    LikelihoodParams::new().check().unwrap()
}

/// Every non-singleton component beyond the exact limit.
fn large(m: LargeComponents) -> ValidLikelihoodParams {
    LikelihoodParams::new()
        .exact_limit(1)
        .large(m)
        .mean_field_iterations(100_000)
        .mean_field_tolerance(1e-14)
        .mean_field_damping(0.3)
        .check()
        .unwrap()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

/// Central finite differences of `f` at `w`.
fn finite_differences(w: &[f64], h: f64, f: impl Fn(&[f64]) -> f64) -> Vec<f64> {
    (0..w.len())
        .map(|p| {
            let mut a = w.to_vec();
            let mut b = w.to_vec();
            a[p] += h;
            b[p] -= h;
            (f(&a) - f(&b)) / (2.0 * h)
        })
        .collect()
}

fn assert_gradient(mrf: &StepMrf, w: &[f64], x: &[u32], p: &ValidLikelihoodParams, tol: f64) {
    let lik = log_likelihood(mrf, w, x, p).unwrap();
    let fd = finite_differences(w, 1e-5, |v| log_likelihood(mrf, v, x, p).unwrap().value);
    for (k, (g, f)) in lik.grad.iter().zip(&fd).enumerate() {
        assert!(
            (g - f).abs() <= tol * (1.0 + f.abs()),
            "∂/∂w[{k}]: analytic {g}, finite differences {f} ({:?})",
            p.get().large
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Per component, against variable elimination / enumeration in `mrf-infer` on the
    /// energy form, and the sum over components against the whole model.
    #[test]
    fn exact_log_partition_matches_mrf_infer(seed in any::<u64>(), nodes in 2usize..9, edges in 1usize..9) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let raw = RawModel::random(shape(nodes, 4, edges, 1.0), &mut rng);
        let mrf = raw.build();
        let w = raw.random_w(1.5, &mut rng);
        let ep = ExactParams::default().check().unwrap();
        let parts = component_log_partitions(&mrf, &w, &exact()).unwrap();
        let comps = mrf.components();
        prop_assert_eq!(parts.len(), comps.len());
        for (c, (method, lz)) in comps.iter().zip(&parts) {
            prop_assert_eq!(*method, LogZMethod::Exact);
            let sub = raw.restrict(c).build();
            let want = log_partition(&sub.to_pairwise_mrf(&w).unwrap(), 1.0, &ep).unwrap();
            prop_assert!(close(*lz, want, 1e-10), "component {:?}: {} vs {}", c, lz, want);
        }
        let total: f64 = parts.iter().map(|p| p.1).sum();
        let whole = log_partition(&mrf.to_pairwise_mrf(&w).unwrap(), 1.0, &ep).unwrap();
        prop_assert!(close(total, whole, 1e-10));
        let (lz, _, report) = expected_statistics(&mrf, &w, &exact()).unwrap();
        prop_assert!(close(lz, whole, 1e-10));
        prop_assert_eq!(report.exact, comps.len());
        prop_assert_eq!(report.largest, comps.iter().map(|c| c.len()).max().unwrap());
    }

    /// Expected statistics from the Gray-code marginals against enumeration of every joint
    /// labelling; the log-likelihood is score − log Z and at most 0.
    #[test]
    fn exact_statistics_and_likelihood_match_brute_force(seed in any::<u64>(), nodes in 1usize..8, edges in 0usize..10) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let raw = RawModel::random(shape(nodes, 4, edges, 1.0), &mut rng);
        let mrf = raw.build();
        let w = raw.random_w(2.0, &mut rng);
        let (lz, e) = brute_force(&raw, &w);
        let (got_lz, got_e, _) = expected_statistics(&mrf, &w, &exact()).unwrap();
        prop_assert!(close(got_lz, lz, 1e-10), "{} vs {}", got_lz, lz);
        for (a, b) in got_e.iter().zip(&e) {
            prop_assert!((a - b).abs() <= 1e-9 * (1.0 + b.abs()), "{:?} vs {:?}", got_e, e);
        }
        let x = raw.random_labels(&mut rng);
        let lik = log_likelihood(&mrf, &w, &x, &exact()).unwrap();
        let want = raw.score(&w, &x) - lz;
        prop_assert!(close(lik.value, want, 1e-10));
        prop_assert!(lik.value <= 1e-12);
        let s = raw.statistics(&x);
        for p in 0..raw.n_params {
            prop_assert!((lik.grad[p] - (s[p] - e[p])).abs() <= 1e-9 * (1.0 + s[p].abs()));
        }
    }

    /// Gibbs' inequality: the mean-field bound never exceeds the exact log Z.
    #[test]
    fn mean_field_is_a_lower_bound(seed in any::<u64>(), nodes in 2usize..9, edges in 1usize..12) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let raw = RawModel::random(shape(nodes, 3, edges, 1.5), &mut rng);
        let mrf = raw.build();
        let w = raw.random_w(1.5, &mut rng);
        let mf = component_log_partitions(&mrf, &w, &large(LargeComponents::MeanField)).unwrap();
        let ex = component_log_partitions(&mrf, &w, &exact()).unwrap();
        for ((m, lm), (_, le)) in mf.iter().zip(&ex) {
            prop_assert!(*lm <= le + 1e-10, "{:?}: log Z_MF {} > log Z {}", m, lm, le);
        }
        let x = raw.random_labels(&mut rng);
        let l_mf = log_likelihood(&mrf, &w, &x, &large(LargeComponents::MeanField)).unwrap();
        let l_ex = log_likelihood(&mrf, &w, &x, &exact()).unwrap();
        prop_assert!(l_mf.value >= l_ex.value - 1e-10);
    }
}

#[test]
fn exact_gradient_matches_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..6 {
        let raw = RawModel::random(shape(7, 4, 8, 1.0), &mut rng);
        let mrf = raw.build();
        let w = raw.random_w(1.5, &mut rng);
        let x = raw.random_labels(&mut rng);
        assert_gradient(&mrf, &w, &x, &exact(), 1e-7);
    }
}

#[test]
fn pseudo_likelihood_gradient_matches_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for _ in 0..6 {
        let raw = RawModel::random(shape(12, 4, 16, 1.0), &mut rng);
        let mrf = raw.build();
        let p = large(LargeComponents::PseudoLikelihood);
        assert!(component_methods(&mrf, &p).contains(&LogZMethod::PseudoLikelihood));
        let w = raw.random_w(1.5, &mut rng);
        let x = raw.random_labels(&mut rng);
        assert_gradient(&mrf, &w, &x, &p, 1e-7);
    }
}

/// The envelope-theorem gradient `s(x) − E_q[s]` at a tightly converged fixed point.
#[test]
fn mean_field_gradient_matches_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    for _ in 0..6 {
        let raw = RawModel::random(shape(10, 3, 14, 0.4), &mut rng);
        let mrf = raw.build();
        let p = large(LargeComponents::MeanField);
        let w = raw.random_w(1.0, &mut rng);
        let x = raw.random_labels(&mut rng);
        let lik = log_likelihood(&mrf, &w, &x, &p).unwrap();
        assert!(lik.report.mean_field > 0);
        assert_gradient(&mrf, &w, &x, &p, 1e-6);
    }
}

/// The gradient of pseudo-likelihood is not that of the exact likelihood on a coupled model
/// (so the finite-difference tests above tell the methods apart).
#[test]
fn methods_differ_on_coupled_models() {
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let raw = RawModel::random(shape(6, 3, 8, 1.5), &mut rng);
    let mrf = raw.build();
    let w = raw.random_w(1.5, &mut rng);
    let x = raw.random_labels(&mut rng);
    let ex = log_likelihood(&mrf, &w, &x, &exact()).unwrap();
    let pl = log_likelihood(&mrf, &w, &x, &large(LargeComponents::PseudoLikelihood)).unwrap();
    let mf = log_likelihood(&mrf, &w, &x, &large(LargeComponents::MeanField)).unwrap();
    assert!((ex.value - pl.value).abs() > 1e-3);
    assert!((ex.value - mf.value).abs() > 1e-3);
    assert!(pl.report.pseudo_likelihood > 0 && mf.report.mean_field > 0);
}

/// A model with edges whose tables do not couple the endpoints (zero tables, or tables
/// depending on the first endpoint's label alone) is a product distribution: pseudo-likelihood
/// and mean field are exact there.
#[test]
fn pseudo_likelihood_and_mean_field_are_exact_without_coupling() {
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    for variant in 0..2 {
        for _ in 0..4 {
            let mut raw = RawModel::random(shape(6, 4, 9, 1.0), &mut rng);
            for (i, j, terms) in raw.edges.iter_mut() {
                let lj = raw.labels[*j as usize] as usize;
                let _ = i;
                for (_, t) in terms.iter_mut() {
                    for k in 0..t.len() {
                        t[k] = if variant == 0 { 0.0 } else { t[(k / lj) * lj] };
                    }
                }
            }
            let mrf = raw.build();
            let w = raw.random_w(1.5, &mut rng);
            let x = raw.random_labels(&mut rng);
            let ex = log_likelihood(&mrf, &w, &x, &exact()).unwrap();
            for m in [
                LargeComponents::PseudoLikelihood,
                LargeComponents::MeanField,
            ] {
                let p = large(m);
                let got = log_likelihood(&mrf, &w, &x, &p).unwrap();
                assert!(got.report.exact < ex.report.exact || raw.edges.is_empty());
                assert!(
                    close(got.value, ex.value, 1e-10),
                    "{m:?}: {} vs {}",
                    got.value,
                    ex.value
                );
                for (a, b) in got.grad.iter().zip(&ex.grad) {
                    assert!(
                        (a - b).abs() < 1e-9,
                        "{m:?}: {:?} vs {:?}",
                        got.grad,
                        ex.grad
                    );
                }
            }
            let (lz, e, _) =
                expected_statistics(&mrf, &w, &large(LargeComponents::MeanField)).unwrap();
            let (lz_ex, e_ex, _) = expected_statistics(&mrf, &w, &exact()).unwrap();
            assert!(close(lz, lz_ex, 1e-10));
            for (a, b) in e.iter().zip(&e_ex) {
                assert!((a - b).abs() < 1e-9);
            }
        }
    }
}

/// Components of up to the limit are exact, beyond it the large-component method; singletons
/// always exact; without labels pseudo-likelihood gives way to mean field.
#[test]
fn methods_follow_the_limit() {
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let raw = RawModel::random(shape(14, 3, 9, 1.0), &mut rng);
    let mrf = raw.build();
    let comps = mrf.components();
    for limit in [1u64, 3, 9, 27, 1 << 16] {
        let p = LikelihoodParams::new().exact_limit(limit).check().unwrap();
        let methods = component_methods(&mrf, &p);
        for (c, m) in comps.iter().zip(&methods) {
            let size: u64 = c.iter().map(|&i| raw.labels[i as usize] as u64).product();
            let want = if c.len() == 1 || size <= limit {
                LogZMethod::Exact
            } else {
                LogZMethod::PseudoLikelihood
            };
            assert_eq!(*m, want);
        }
        let w = raw.random_w(1.0, &mut rng);
        let x = raw.random_labels(&mut rng);
        let lik = log_likelihood(&mrf, &w, &x, &p).unwrap();
        let n_exact = methods.iter().filter(|m| **m == LogZMethod::Exact).count();
        assert_eq!(lik.report.exact, n_exact);
        assert_eq!(lik.report.pseudo_likelihood, comps.len() - n_exact);
        let (_, _, r) = expected_statistics(&mrf, &w, &p).unwrap();
        assert_eq!(
            (r.exact, r.pseudo_likelihood, r.mean_field),
            (n_exact, 0, comps.len() - n_exact)
        );
    }
}

/// Large scores (hundreds of nats) go through the streamed log-sum-exp without overflow.
#[test]
fn exact_enumeration_survives_large_scores() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let raw = RawModel::random(shape(8, 3, 12, 1.0), &mut rng);
    let mrf = raw.build();
    let w = raw.random_w(300.0, &mut rng);
    let (lz, e) = brute_force(&raw, &w);
    let (got, got_e, _) = expected_statistics(&mrf, &w, &exact()).unwrap();
    assert!(lz.abs() > 200.0);
    assert!(close(got, lz, 1e-12), "{got} vs {lz}");
    for (a, b) in got_e.iter().zip(&e) {
        assert!((a - b).abs() < 1e-8 * (1.0 + b.abs()));
    }
}

#[test]
fn bad_inputs_are_typed_errors() {
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let raw = RawModel::random(shape(4, 3, 3, 1.0), &mut rng);
    let mrf = raw.build();
    let w = raw.random_w(1.0, &mut rng);
    let x = raw.random_labels(&mut rng);
    let p = exact();
    assert!(matches!(
        log_likelihood(&mrf, &w[1..], &x, &p),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    let mut bad = w.clone();
    bad[0] = f64::NAN;
    assert!(matches!(
        log_likelihood(&mrf, &bad, &x, &p),
        Err(ApprenticeError::NonFinite { .. })
    ));
    assert!(matches!(
        expected_statistics(&mrf, &bad, &p),
        Err(ApprenticeError::NonFinite { .. })
    ));
    assert!(matches!(
        log_likelihood(&mrf, &w, &x[1..], &p),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    let mut bad_x = x.clone();
    bad_x[0] = raw.labels[0];
    assert!(matches!(
        log_likelihood(&mrf, &w, &bad_x, &p),
        Err(ApprenticeError::OutOfRange { .. })
    ));
    let invalid = |r: apprentice::Result<ValidLikelihoodParams>, name: &str| {
        assert!(
            matches!(&r, Err(ApprenticeError::InvalidParameter { name: n, .. }) if *n == name),
            "{name}: {r:?}"
        );
    };
    invalid(
        LikelihoodParams::new()
            .exact_limit(MAX_EXACT_LIMIT + 1)
            .check(),
        "exact_limit",
    );
    invalid(
        LikelihoodParams::new().mean_field_iterations(0).check(),
        "mean_field_iterations",
    );
    for tol in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        invalid(
            LikelihoodParams::new().mean_field_tolerance(tol).check(),
            "mean_field_tolerance",
        );
    }
    for d in [1.0, -0.1, f64::NAN] {
        invalid(
            LikelihoodParams::new().mean_field_damping(d).check(),
            "mean_field_damping",
        );
    }
    let p = LikelihoodParams::new();
    assert_eq!(p.exact_limit, 1 << 16);
    assert_eq!(p.large, LargeComponents::PseudoLikelihood);
    assert_eq!(p.mean_field_iterations, 200);
    assert_eq!(p.mean_field_tolerance, 1e-10);
    assert_eq!(p.mean_field_damping, 0.5);
}

/// Many components of every kind, interleaved and cut into several work units: the plan's
/// sum equals the component-by-component sum.
#[test]
fn work_units_cover_every_component_once() {
    let mut rng = ChaCha8Rng::seed_from_u64(19);
    let raw = RawModel::random(shape(3000, 3, 1200, 0.5), &mut rng);
    let mrf = raw.build();
    let w = raw.random_w(1.0, &mut rng);
    for p in [
        LikelihoodParams::new().exact_limit(27).check().unwrap(),
        LikelihoodParams::new()
            .exact_limit(9)
            .large(LargeComponents::MeanField)
            .check()
            .unwrap(),
    ] {
        let parts = component_log_partitions(&mrf, &w, &p).unwrap();
        let kinds: std::collections::HashSet<_> = parts.iter().map(|q| q.0).collect();
        assert_eq!(kinds.len(), 2, "exact and mean-field components");
        let (lz, _, report) = expected_statistics(&mrf, &w, &p).unwrap();
        let sum: f64 = parts.iter().map(|q| q.1).sum();
        assert!(close(lz, sum, 1e-11), "{lz} vs {sum}");
        assert_eq!(report.components(), mrf.components().len());
        assert!(report.components() > 1024, "several work units");
    }
}
