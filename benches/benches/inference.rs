//! Benches: α-expansion and α-β swap on exactly the instances of the peer comparison
//! (`mfp generate peers`: same generators and seeds, `mfp::instances`): 256² image
//! restoration with 16 and 64 labels under Potts and truncated linear costs, the synthetic
//! half-resolution stereo pair with 32 labels, and the 10k-point k-NN labelling with 16
//! labels; plus the same points on their mutual 3-NN graph, which falls apart into many
//! components, solved whole and component by component in parallel.
//!
//! Each iteration runs the whole minimisation from all-zero labels to convergence.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use mfp::instances::{LabelCost, denoise, knn_labels, knn_labels_on, stereo};
use mrf_graph::KnnMode;
use mrf_infer::{Expansion, MinimizeParams, NonSubmodular, Swap, minimize, minimize_components};

fn bench_expansion(c: &mut Criterion) {
    let params = MinimizeParams::default().check().expect("valid parameters");
    let mut group = c.benchmark_group("expansion");
    group.sample_size(10);
    let mut cases = vec![
        (
            "denoise256_L16_potts",
            denoise(256, 16, LabelCost::Potts, 4),
        ),
        (
            "denoise256_L16_trunclin",
            denoise(256, 16, LabelCost::TruncatedLinear, 4),
        ),
        ("stereo_half_L32", stereo(225, 187, 32, 5)),
        ("knn10k_L16", knn_labels(10_000, 16, 8, 6)),
    ];
    if std::env::var_os("MFP_BENCH_LARGE").is_some() {
        cases.push((
            "denoise256_L64_potts",
            denoise(256, 64, LabelCost::Potts, 4),
        ));
        cases.push((
            "denoise256_L64_trunclin",
            denoise(256, 64, LabelCost::TruncatedLinear, 4),
        ));
    }
    let cases: Vec<_> = cases
        .into_iter()
        .map(|(name, mrf)| (name, mrf.expect("valid instance")))
        .collect();
    for (name, mrf) in &cases {
        group.bench_function(*name, |b| {
            b.iter(|| {
                let mut step = Expansion::new(NonSubmodular::Truncate);
                black_box(minimize(mrf, &mut step, None, &params, &mut ()).expect("solves"))
            })
        });
    }
    let split = knn_labels_on(10_000, 16, 3, KnnMode::Mutual, 6).expect("valid instance");
    group.bench_function("knn10k_L16_mutual3_whole", |b| {
        b.iter(|| {
            let mut step = Expansion::new(NonSubmodular::Truncate);
            black_box(minimize(&split, &mut step, None, &params, &mut ()).expect("solves"))
        })
    });
    group.bench_function("knn10k_L16_mutual3_components", |b| {
        b.iter(|| {
            black_box(
                minimize_components(
                    &split,
                    || Expansion::new(NonSubmodular::Truncate),
                    None,
                    &params,
                )
                .expect("solves"),
            )
        })
    });
    group.finish();

    let mut group = c.benchmark_group("swap");
    group.sample_size(10);
    let (_, potts) = &cases[0];
    group.bench_function("denoise256_L16_potts", |b| {
        b.iter(|| {
            let mut step = Swap::new(NonSubmodular::Truncate);
            black_box(minimize(potts, &mut step, None, &params, &mut ()).expect("solves"))
        })
    });
    group.finish();
}

criterion_group!(benches, bench_expansion);
criterion_main!(benches);
