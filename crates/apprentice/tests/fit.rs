//! L-BFGS fitting: concavity (random restarts agree), moment matching, convergence,
//! reproducibility across thread counts, typed input errors.

use apprentice::{
    ApprenticeError, FitParams, FitProblem, LargeComponents, LikelihoodParams, PreparedObjective,
    StepMrf, ValidLikelihoodParams, expected_statistics, fit, log_likelihood, objective,
};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

use crate::likelihood::shape;
use crate::step::RawModel;

/// One small model with several labellings as data (equal weights).
struct Data {
    raw: RawModel,
    mrf: StepMrf,
    labels: Vec<Vec<u32>>,
}

impl Data {
    fn new(seed: u64, nodes: usize, edges: usize, n_labellings: usize) -> Data {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let raw = RawModel::random(shape(nodes, 3, edges, 1.0), &mut rng);
        let mrf = raw.build();
        let labels = (0..n_labellings)
            .map(|_| raw.random_labels(&mut rng))
            .collect();
        Data { raw, mrf, labels }
    }

    fn problems(&self) -> Vec<FitProblem<'_>> {
        let c = 1.0 / self.labels.len() as f64;
        self.labels
            .iter()
            .map(|x| FitProblem {
                mrf: &self.mrf,
                labels: x,
                weight: c,
            })
            .collect()
    }
}

fn exact() -> ValidLikelihoodParams {
    LikelihoodParams::new().check().unwrap()
}

fn pseudo() -> ValidLikelihoodParams {
    LikelihoodParams::new()
        .exact_limit(1)
        .large(LargeComponents::PseudoLikelihood)
        .check()
        .unwrap()
}

fn norm(g: &[f64]) -> f64 {
    g.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// The objective is J = −Σ c_k ℓ_k + ½ Σ ρ w², and its gradient matches finite differences.
#[test]
fn objective_is_the_weighted_regularised_negative_likelihood() {
    let data = Data::new(21, 6, 7, 4);
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let problems = data.problems();
    let n = data.raw.n_params;
    let w = data.raw.random_w(1.0, &mut rng);
    let l2: Vec<f64> = (0..n).map(|p| 0.1 * p as f64).collect();
    for lik in [exact(), pseudo()] {
        let (j, g) = objective(&problems, &w, &l2, &lik).unwrap();
        let mut want = 0.5 * l2.iter().zip(&w).map(|(r, v)| r * v * v).sum::<f64>();
        for p in &problems {
            want -= p.weight * log_likelihood(p.mrf, &w, p.labels, &lik).unwrap().value;
        }
        assert!((j - want).abs() < 1e-12 * (1.0 + want.abs()));
        for k in 0..n {
            let mut a = w.clone();
            let mut b = w.clone();
            a[k] += 1e-5;
            b[k] -= 1e-5;
            let fd = (objective(&problems, &a, &l2, &lik).unwrap().0
                - objective(&problems, &b, &l2, &lik).unwrap().0)
                / 2e-5;
            assert!(
                (g[k] - fd).abs() < 1e-7 * (1.0 + fd.abs()),
                "{k}: {} vs {fd}",
                g[k]
            );
        }
    }
}

/// The prepared objective evaluates exactly what `objective` does, at any point.
#[test]
fn prepared_objective_is_the_objective() {
    let data = Data::new(29, 9, 12, 3);
    let problems = data.problems();
    let n = data.raw.n_params;
    let l2 = vec![0.2; n];
    let mut rng = ChaCha8Rng::seed_from_u64(30);
    for lik in [exact(), pseudo()] {
        let prepared = PreparedObjective::new(&problems, &l2, &lik).unwrap();
        assert_eq!(prepared.num_params(), n);
        for _ in 0..3 {
            let w = data.raw.random_w(2.0, &mut rng);
            let (j, g) = objective(&problems, &w, &l2, &lik).unwrap();
            let (pj, pg) = prepared.evaluate(&w).unwrap();
            assert_eq!(j.to_bits(), pj.to_bits());
            assert!(g.iter().zip(&pg).all(|(a, b)| a.to_bits() == b.to_bits()));
        }
        assert!(matches!(
            prepared.evaluate(&vec![0.0; n + 1]),
            Err(ApprenticeError::LengthMismatch { .. })
        ));
        assert!(matches!(
            prepared.evaluate(&vec![f64::NAN; n]),
            Err(ApprenticeError::NonFinite { .. })
        ));
    }
    assert!(matches!(
        PreparedObjective::new(&problems, &l2[1..], &exact()),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
}

/// Concavity: from five random starts L-BFGS reaches the same optimum (exact likelihood and
/// pseudo-likelihood), and the gradient there is below the tolerance.
#[test]
fn random_restarts_reach_the_same_optimum() {
    let data = Data::new(23, 7, 8, 5);
    let problems = data.problems();
    let n = data.raw.n_params;
    let l2 = vec![0.05; n];
    let params = FitParams::new()
        .gradient_tolerance(1e-9)
        .max_iterations(500)
        .check()
        .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(24);
    for lik in [exact(), pseudo()] {
        let mut fits = Vec::new();
        for _ in 0..5 {
            let w0: Vec<f64> = (0..n).map(|_| rng.random_range(-3.0..3.0)).collect();
            let r = fit(&problems, &w0, &l2, &lik, &params).unwrap();
            // The gradient at the returned w, recomputed, is below the tolerance.
            let (j, g) = objective(&problems, &r.w, &l2, &lik).unwrap();
            assert!(
                norm(&g) <= 1e-9 * j.abs().max(1.0),
                "{} after {} iterations: ‖∇J‖ = {:e}",
                r.termination,
                r.iterations,
                norm(&g)
            );
            assert!(r.converged);
            assert_eq!(j, r.objective);
            assert_eq!(norm(&g), r.gradient_norm);
            fits.push(r);
        }
        let first = &fits[0];
        for r in &fits[1..] {
            assert!((r.objective - first.objective).abs() < 1e-12 * (1.0 + first.objective.abs()));
            for (a, b) in r.w.iter().zip(&first.w) {
                assert!((a - b).abs() < 1e-6, "{:?} vs {:?}", r.w, first.w);
            }
        }
        // The optimum is not the start: the fit moved.
        assert!(first.iterations > 1);
    }
}

/// At the unregularised optimum the model's expected statistics equal the mean observed
/// statistics (moment matching, Eq. 3's gradient s(x^E) − E_w[s] = 0 on average).
#[test]
fn unregularised_optimum_matches_moments() {
    // Few parameters, many labellings: the mean statistics lie inside the marginal polytope.
    let mut rng = ChaCha8Rng::seed_from_u64(25);
    let raw = RawModel::random(
        crate::step::Shape {
            nodes: 6,
            max_labels: 3,
            dim: 1,
            extra_params: 1,
            edges: 6,
            coupling: 1.0,
        },
        &mut rng,
    );
    let mrf = raw.build();
    let labels: Vec<Vec<u32>> = (0..12).map(|_| raw.random_labels(&mut rng)).collect();
    let problems: Vec<FitProblem<'_>> = labels
        .iter()
        .map(|x| FitProblem {
            mrf: &mrf,
            labels: x,
            weight: 1.0 / 12.0,
        })
        .collect();
    let n = raw.n_params;
    let params = FitParams::new()
        .gradient_tolerance(1e-10)
        .max_iterations(1000)
        .check()
        .unwrap();
    let r = fit(&problems, &vec![0.0; n], &vec![0.0; n], &exact(), &params).unwrap();
    assert!(r.converged, "{}", r.termination);
    let (_, e, _) = expected_statistics(&mrf, &r.w, &exact()).unwrap();
    let mut mean = vec![0.0; n];
    for x in &labels {
        for (m, s) in mean.iter_mut().zip(raw.statistics(x)) {
            *m += s / 12.0;
        }
    }
    for (a, b) in e.iter().zip(&mean) {
        assert!((a - b).abs() < 1e-5, "E[s] = {e:?}, mean s = {mean:?}");
    }
}

/// A model large enough for several work units per problem: the objective, its gradient and
/// the whole fit are bit-identical on one and on two threads.
#[test]
fn results_do_not_depend_on_the_thread_count() {
    let mut rng = ChaCha8Rng::seed_from_u64(26);
    let raws: Vec<RawModel> = (0..2)
        .map(|_| RawModel::random(shape(2500, 3, 3000, 0.5), &mut rng))
        .collect();
    let mrfs: Vec<StepMrf> = raws.iter().map(|r| r.build()).collect();
    let labels: Vec<Vec<u32>> = raws.iter().map(|r| r.random_labels(&mut rng)).collect();
    let problems: Vec<FitProblem<'_>> = (0..2)
        .map(|k| FitProblem {
            mrf: &mrfs[k],
            labels: &labels[k],
            weight: 0.5 + k as f64,
        })
        .collect();
    let n = raws[0].n_params;
    let w = raws[0].random_w(1.0, &mut rng);
    let l2 = vec![0.1; n];
    let params = FitParams::new().max_iterations(15).check().unwrap();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let lik = LikelihoodParams::new().exact_limit(30).check().unwrap();
            let (j, g) = objective(&problems, &w, &l2, &lik).unwrap();
            let r = fit(&problems, &vec![0.0; n], &l2, &lik, &params).unwrap();
            (j, g, r.w, r.objective, r.report)
        })
    };
    let one = run(1);
    let two = run(2);
    assert_eq!(one.0.to_bits(), two.0.to_bits());
    assert!(
        one.1
            .iter()
            .zip(&two.1)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
    assert!(
        one.2
            .iter()
            .zip(&two.2)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
    assert_eq!(one.3.to_bits(), two.3.to_bits());
    assert_eq!(one.4, two.4);
    assert!(one.4.exact > 0 && one.4.pseudo_likelihood > 0);
}

#[test]
fn bad_inputs_are_typed_errors() {
    let data = Data::new(27, 4, 3, 2);
    let other = Data::new(28, 3, 2, 1);
    let problems = data.problems();
    let n = data.raw.n_params;
    let (w, l2) = (vec![0.0; n], vec![0.0; n]);
    let lik = exact();
    let fp = FitParams::new().check().unwrap();
    assert!(matches!(
        objective(&[], &w, &l2, &lik),
        Err(ApprenticeError::NoData(_))
    ));
    assert!(matches!(
        fit(&problems, &w[1..], &l2, &lik, &fp),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    assert!(matches!(
        objective(&problems, &w, &l2[1..], &lik),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    let mut bad = w.clone();
    bad[1] = f64::INFINITY;
    assert!(matches!(
        fit(&problems, &bad, &l2, &lik, &fp),
        Err(ApprenticeError::NonFinite { .. })
    ));
    let mut bad = l2.clone();
    bad[0] = f64::NAN;
    assert!(matches!(
        objective(&problems, &w, &bad, &lik),
        Err(ApprenticeError::NonFinite { .. })
    ));
    bad[0] = -1.0;
    assert!(matches!(
        objective(&problems, &w, &bad, &lik),
        Err(ApprenticeError::InvalidParameter { name: "l2", .. })
    ));
    for weight in [f64::NAN, -0.5] {
        let p = [FitProblem {
            weight,
            ..problems[0]
        }];
        assert!(objective(&p, &w, &l2, &lik).is_err());
    }
    // Labels of the wrong shape or out of range.
    let short = [FitProblem {
        labels: &data.labels[0][1..],
        ..problems[0]
    }];
    assert!(matches!(
        objective(&short, &w, &l2, &lik),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    let mut x = data.labels[0].clone();
    x[0] = data.raw.labels[0];
    let out = [FitProblem {
        labels: &x,
        ..problems[0]
    }];
    assert!(matches!(
        objective(&out, &w, &l2, &lik),
        Err(ApprenticeError::OutOfRange { .. })
    ));
    // Problems with different parameter counts.
    let mut raw = other.raw.clone();
    raw.n_params += 1;
    let wider = raw.build();
    let mixed = [
        problems[0],
        FitProblem {
            mrf: &wider,
            labels: &other.labels[0],
            weight: 1.0,
        },
    ];
    assert!(matches!(
        objective(&mixed, &w, &l2, &lik),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    // Hyper-parameters.
    for (r, name) in [
        (FitParams::new().max_iterations(0).check(), "max_iterations"),
        (
            FitParams::new().gradient_tolerance(0.0).check(),
            "gradient_tolerance",
        ),
        (
            FitParams::new().gradient_tolerance(f64::NAN).check(),
            "gradient_tolerance",
        ),
        (FitParams::new().memory(0).check(), "memory"),
        (
            FitParams::new().cost_tolerance(-1.0).check(),
            "cost_tolerance",
        ),
        (
            FitParams::new().cost_tolerance(f64::NAN).check(),
            "cost_tolerance",
        ),
    ] {
        assert!(
            matches!(&r, Err(ApprenticeError::InvalidParameter { name: n, .. }) if *n == name),
            "{name}"
        );
    }
    let d = FitParams::new();
    assert_eq!(
        (d.max_iterations, d.gradient_tolerance, d.memory),
        (2000, 1e-6, 10)
    );
}

/// A synthetic model shaped like one grasp-learning step: `nodes × labels` with `edges`
/// random local edges carrying two terms (`λ K`- and `μ`-like tables, parameters `d` and
/// `d + 1`), Q-features of dimension `d` against one shared θ block, and labels drawn from a
/// logistic model so that the data are not separable.
pub fn synthetic(
    nodes: usize,
    labels: u32,
    edges: usize,
    d: usize,
    seed: u64,
) -> (StepMrf, Vec<u32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut b = apprentice::StepMrfBuilder::new(d + 2, d);
    let theta: Vec<f64> = (0..d).map(|_| rng.random_range(-0.3..0.3)).collect();
    let mut x = Vec::with_capacity(nodes);
    let mut f = vec![0.0; labels as usize * d];
    for _ in 0..nodes {
        f.iter_mut().for_each(|v| *v = rng.random_range(-1.0..1.0));
        b.add_node(labels, &f, 0);
        let best = (0..labels as usize)
            .map(|a| {
                let q: f64 = (0..d).map(|k| f[a * d + k] * theta[k]).sum();
                let g: f64 = -(-rng.random_range(1e-12f64..1.0).ln()).ln();
                (q + g, a)
            })
            .fold((f64::NEG_INFINITY, 0), |m, v| if v.0 > m.0 { v } else { m });
        x.push(best.1 as u32);
    }
    let l = labels as usize;
    let mut seen = std::collections::HashSet::new();
    while seen.len() < edges {
        let i = rng.random_range(0..nodes);
        let j = (i + rng.random_range(1..40usize)) % nodes;
        if i == j || !seen.insert((i.min(j), i.max(j))) {
            continue;
        }
        let k: f64 = rng.random_range(0.0..1.0);
        let kernel: Vec<f64> = (0..l * l)
            .map(|ab| if ab / l == ab % l { k } else { 0.1 * k })
            .collect();
        let mu: Vec<f64> = (0..l * l).map(|_| rng.random_range(0.0..0.2)).collect();
        b.add_edge(
            i as u32,
            j as u32,
            vec![(d as u32, kernel), (d as u32 + 1, mu)],
        );
    }
    (b.build().unwrap(), x)
}

/// The learning budget we target: ~2,000 points × 8 orientations (+1 label) with ~7,000 edges
/// and ~16,000 × 2 labels with ~40,000 edges, d = 70, pseudo-likelihood. Run in release:
/// `cargo test --release -p apprentice --test integration -- --ignored fit::timing --nocapture`.
#[test]
#[ignore]
fn timing_of_a_grasp_sized_fit() {
    let d = 70;
    let (a, xa) = synthetic(2000, 9, 7000, d, 1);
    let (b, xb) = synthetic(16000, 2, 40000, d, 2);
    let problems = [
        FitProblem {
            mrf: &a,
            labels: &xa,
            weight: 1.0,
        },
        FitProblem {
            mrf: &b,
            labels: &xb,
            weight: 1.0,
        },
    ];
    let lik = LikelihoodParams::new().check().unwrap();
    let n = d + 2;
    let l2 = vec![1e-3; n];
    let w = vec![0.01; n];
    let prepared = PreparedObjective::new(&problems, &l2, &lik).unwrap();
    let mut prep: Vec<f64> = (0..40)
        .map(|_| {
            let t = std::time::Instant::now();
            std::hint::black_box(prepared.evaluate(&w).unwrap());
            t.elapsed().as_secs_f64()
        })
        .collect();
    prep.sort_by(f64::total_cmp);
    println!(
        "threads {}: prepared evaluation {:.2} ms (median {:.2} ms)",
        rayon::current_num_threads(),
        prep[0] * 1e3,
        prep[prep.len() / 2] * 1e3
    );
    // Minimum and median over repetitions: the machine is shared, the minimum is the cost.
    let mut times: Vec<f64> = (0..40)
        .map(|_| {
            let t = std::time::Instant::now();
            std::hint::black_box(objective(&problems, &w, &l2, &lik).unwrap());
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    let (per, median) = (times[0], times[times.len() / 2]);
    let r = fit(
        &problems,
        &vec![0.0; n],
        &l2,
        &lik,
        &FitParams::new().check().unwrap(),
    )
    .unwrap();
    println!(
        "threads {}: objective() {:.2} ms (median {:.2} ms, its plan included); fit {:.3} s, {} iterations, {} evaluations, ‖∇J‖ {:.2e} at J {:.6e}, converged {} ({}), {:.2} ms per evaluation in the fit; report {:?}",
        rayon::current_num_threads(),
        per * 1e3,
        median * 1e3,
        r.seconds,
        r.iterations,
        r.evaluations,
        r.gradient_norm,
        r.objective,
        r.converged,
        r.termination,
        r.seconds / r.evaluations as f64 * 1e3,
        r.report
    );
    assert!(r.seconds < 30.0);
}
