//! Benches of `MaxFlow` (Boykov–Kolmogorov): the `maxflow()` call on graphs built beforehand,
//! on the instances the peer comparison uses (DESIGN.md §7):
//!
//! - 4-connected grid segmentation, 512² (and 1024² in the slow group): a seeded synthetic
//!   image, unaries `−log` of Gaussian foreground / background intensity likelihoods,
//!   Potts weights `λ` or contrast-sensitive weights `λ·exp(−β(I_p − I_q)²)`; `i32`
//!   (capacities ×100, rounded) and `f64`;
//! - k-NN graphs, 100k points in 2-D and 6-D, k = 6, Gaussian edge weights;
//! - re-solving with [`MaxFlow::maxflow_reuse`] after changing 1% of the terminal weights.
//!
//! Set `MFP_BENCH_LARGE=1` to add the 1024² grids (sample size 10).
//!
//! Each routine returns its graph so that freeing it (megabytes that the allocator unmaps)
//! falls outside the timed span, which covers the `maxflow()` call alone, as the peer's does.

use std::hint::black_box;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use mrf_infer::{Capacity, MaxFlow};

/// Seeded instance generators.
mod instances {
    use mrf_infer::{Capacity, MaxFlow, NodeId};
    use rand::rngs::ChaCha8Rng;
    use rand::{Rng, RngExt, SeedableRng};

    /// Mean intensities of the foreground and background models and their common σ.
    pub const MU_FG: f64 = 0.7;
    /// Background mean.
    pub const MU_BG: f64 = 0.3;
    /// Standard deviation of both intensity models and of the image noise.
    pub const SIGMA: f64 = 0.2;

    /// A standard normal draw (Box–Muller).
    fn gaussian<R: Rng + ?Sized>(rng: &mut R) -> f64 {
        let u1: f64 = 1.0 - rng.random::<f64>();
        let u2: f64 = rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// `−log N(x; μ, σ²)` up to the constant `log(σ√(2π))`, which is the same for both
    /// models and would only shift the flow value.
    fn neg_log_likelihood(x: f64, mu: f64) -> f64 {
        (x - mu) * (x - mu) / (2.0 * SIGMA * SIGMA)
    }

    /// A problem as plain data: terminal capacities `(c_s, c_t)` per node and undirected
    /// edges `(i, j, w)` with capacity `w` both ways, in insertion order.
    pub struct Problem {
        /// `(c_s, c_t)` per node.
        pub tweights: Vec<(f64, f64)>,
        /// `(i, j, w)`.
        pub edges: Vec<(u32, u32, f64)>,
    }

    impl Problem {
        /// The graph with capacities converted by `scale` (`×100` and rounded for integers).
        pub fn build<C: Capacity>(&self, scale: f64) -> MaxFlow<C> {
            let mut g = MaxFlow::<C>::with_capacity(self.tweights.len(), self.edges.len());
            g.add_nodes(self.tweights.len());
            for (i, &(s, t)) in self.tweights.iter().enumerate() {
                g.add_tweights(i as NodeId, C::from_f64(s * scale), C::from_f64(t * scale));
            }
            for &(i, j, w) in &self.edges {
                let c = C::from_f64(w * scale);
                g.add_edge(i, j, c, c);
            }
            g
        }
    }

    /// Terminal capacities of a pixel or point with intensity `x`: labelling it background
    /// (sink side) costs `c_s = −log p(x | bg)`, foreground costs `c_t = −log p(x | fg)`.
    fn unary(x: f64) -> (f64, f64) {
        (neg_log_likelihood(x, MU_BG), neg_log_likelihood(x, MU_FG))
    }

    /// A `w × h` image: background `MU_BG`, three discs and two rectangles at `MU_FG`, plus
    /// Gaussian noise of deviation `SIGMA`.
    pub fn synthetic_image(w: usize, h: usize, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (fw, fh) = (w as f64, h as f64);
        let discs: Vec<(f64, f64, f64)> = (0..3)
            .map(|_| {
                let r = rng.random_range(0.08..0.2) * fw.min(fh);
                (rng.random_range(0.0..fw), rng.random_range(0.0..fh), r)
            })
            .collect();
        let rects: Vec<(f64, f64, f64, f64)> = (0..2)
            .map(|_| {
                let (x0, y0) = (
                    rng.random_range(0.0..0.8 * fw),
                    rng.random_range(0.0..0.8 * fh),
                );
                (
                    x0,
                    y0,
                    x0 + rng.random_range(0.1..0.3) * fw,
                    y0 + rng.random_range(0.1..0.3) * fh,
                )
            })
            .collect();
        let mut img = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let (px, py) = (x as f64, y as f64);
                let inside = discs
                    .iter()
                    .any(|&(cx, cy, r)| (px - cx).powi(2) + (py - cy).powi(2) <= r * r)
                    || rects
                        .iter()
                        .any(|&(x0, y0, x1, y1)| px >= x0 && px < x1 && py >= y0 && py < y1);
                let mu = if inside { MU_FG } else { MU_BG };
                img.push(mu + SIGMA * gaussian(&mut rng));
            }
        }
        img
    }

    /// The 4-connected segmentation graph of a `w × h` image, edges right then down per
    /// pixel in row-major order. Weights `λ` (Potts) or `λ·exp(−β(I_p − I_q)²)` with
    /// `β = 1 / (2·mean (I_p − I_q)²)` (contrast sensitive, Boykov & Jolly 2001).
    pub fn grid(w: usize, h: usize, lambda: f64, contrast: bool, seed: u64) -> Problem {
        let img = synthetic_image(w, h, seed);
        let tweights = img.iter().map(|&x| unary(x)).collect();
        let mut pairs = Vec::with_capacity(2 * w * h);
        for y in 0..h {
            for x in 0..w {
                let p = y * w + x;
                if x + 1 < w {
                    pairs.push((p, p + 1));
                }
                if y + 1 < h {
                    pairs.push((p, p + w));
                }
            }
        }
        let mean_sq = pairs
            .iter()
            .map(|&(p, q)| (img[p] - img[q]).powi(2))
            .sum::<f64>()
            / pairs.len() as f64;
        let beta = 1.0 / (2.0 * mean_sq);
        let edges = pairs
            .into_iter()
            .map(|(p, q)| {
                let wgt = if contrast {
                    lambda * (-beta * (img[p] - img[q]).powi(2)).exp()
                } else {
                    lambda
                };
                (p as u32, q as u32, wgt)
            })
            .collect();
        Problem { tweights, edges }
    }

    /// Points uniform in `[0, 1]^D` with intensity `MU_FG` inside three balls, `MU_BG`
    /// elsewhere, plus noise; edges join each point to its `k` nearest neighbours (once per
    /// unordered pair, sorted), weight `λ·exp(−d² / (2 s²))` with `s` the mean neighbour
    /// distance. Exact k-NN through a uniform grid hash.
    pub fn knn<const D: usize>(n: usize, k: usize, lambda: f64, seed: u64) -> Problem {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let pts: Vec<[f64; D]> = (0..n)
            .map(|_| std::array::from_fn(|_| rng.random::<f64>()))
            .collect();
        let centres: Vec<[f64; D]> = (0..3)
            .map(|_| std::array::from_fn(|_| rng.random::<f64>()))
            .collect();
        let radius = 0.25f64.powf(2.0 / D as f64);
        let tweights = pts
            .iter()
            .map(|p| {
                let inside = centres.iter().any(|c| dist2(p, c) <= radius * radius);
                unary(if inside { MU_FG } else { MU_BG } + SIGMA * gaussian(&mut rng))
            })
            .collect();
        let neighbours = knn_grid(&pts, k);
        let mut pairs: Vec<(u32, u32, f64)> = Vec::with_capacity(n * k);
        for (i, nb) in neighbours.iter().enumerate() {
            for &(j, d2) in nb {
                let (a, b) = if (i as u32) < j {
                    (i as u32, j)
                } else {
                    (j, i as u32)
                };
                pairs.push((a, b, d2));
            }
        }
        pairs.sort_by_key(|&(a, b, _)| (a, b));
        pairs.dedup_by_key(|&mut (a, b, _)| (a, b));
        let s = pairs.iter().map(|&(_, _, d2)| d2.sqrt()).sum::<f64>() / pairs.len() as f64;
        let edges = pairs
            .into_iter()
            .map(|(a, b, d2)| (a, b, lambda * (-d2 / (2.0 * s * s)).exp()))
            .collect();
        Problem { tweights, edges }
    }

    fn dist2<const D: usize>(a: &[f64; D], b: &[f64; D]) -> f64 {
        a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
    }

    /// The `k` nearest neighbours `(index, squared distance)` of every point: points are
    /// bucketed in a grid of about 4 points per cell, and each query scans growing cubes of
    /// cells until the `k`-th distance is within the cube's guaranteed radius.
    fn knn_grid<const D: usize>(pts: &[[f64; D]], k: usize) -> Vec<Vec<(u32, f64)>> {
        let n = pts.len();
        let per_dim = ((n as f64 / 4.0).powf(1.0 / D as f64).floor() as usize).max(1);
        let cell_of = |p: &[f64; D]| -> [usize; D] {
            std::array::from_fn(|d| ((p[d] * per_dim as f64) as usize).min(per_dim - 1))
        };
        let flat = |c: &[usize; D]| c.iter().fold(0, |acc, &x| acc * per_dim + x);
        let cells = per_dim.pow(D as u32);
        let mut start = vec![0u32; cells + 1];
        for p in pts {
            start[flat(&cell_of(p)) + 1] += 1;
        }
        for c in 0..cells {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut order = vec![0u32; n];
        for (i, p) in pts.iter().enumerate() {
            let c = flat(&cell_of(p));
            order[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        let h = 1.0 / per_dim as f64;
        let mut out = Vec::with_capacity(n);
        let mut best: Vec<(f64, u32)> = Vec::new();
        for (i, p) in pts.iter().enumerate() {
            let c = cell_of(p);
            let mut ring = 1usize;
            loop {
                best.clear();
                let lo: [usize; D] = std::array::from_fn(|d| c[d].saturating_sub(ring));
                let hi: [usize; D] = std::array::from_fn(|d| (c[d] + ring).min(per_dim - 1));
                let mut cur = lo;
                'cells: loop {
                    let f = flat(&cur);
                    for &j in &order[start[f] as usize..start[f + 1] as usize] {
                        if j as usize != i {
                            best.push((dist2(p, &pts[j as usize]), j));
                        }
                    }
                    for d in (0..D).rev() {
                        if cur[d] < hi[d] {
                            cur[d] += 1;
                            continue 'cells;
                        }
                        cur[d] = lo[d];
                    }
                    break;
                }
                let kk = k.min(best.len());
                if kk > 0 {
                    best.select_nth_unstable_by(kk - 1, |a, b| a.0.total_cmp(&b.0));
                }
                let covered = ring as f64 * h;
                let whole = (0..D).all(|d| lo[d] == 0 && hi[d] == per_dim - 1);
                if whole || (kk == k && best[k - 1].0 <= covered * covered) {
                    let mut nb: Vec<(f64, u32)> = best[..kk].to_vec();
                    nb.sort_by(|a, b| a.0.total_cmp(&b.0));
                    out.push(nb.into_iter().map(|(d2, j)| (j, d2)).collect());
                    break;
                }
                ring += 1;
            }
        }
        out
    }

    /// Draws the 1% of nodes whose terminal weights a reuse bench changes, with new weights
    /// `(c_s, c_t)` from the unary of a fresh intensity.
    pub fn terminal_changes(n: usize, seed: u64) -> Vec<(u32, f64, f64)> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n / 100)
            .map(|_| {
                let i = rng.random_range(0..n as u32);
                let x = rng.random_range(0.0..1.0);
                let (s, t) = unary(x);
                (i, s, t)
            })
            .collect()
    }
}

use instances::Problem;

/// Capacity scale of the integer instances (two decimal digits of the unaries kept).
const INT_SCALE: f64 = 100.0;

/// The capacity scale of `C`: [`INT_SCALE`] for integers, 1 for `f64`.
fn scale_for<C: Capacity>() -> f64 {
    if C::from_f64(0.25) == C::ZERO {
        INT_SCALE
    } else {
        1.0
    }
}

fn bench_solve<C: Capacity>(
    c: &mut Criterion,
    group: &str,
    name: &str,
    problem: &Problem,
    samples: usize,
) {
    let scale = scale_for::<C>();
    let mut g = c.benchmark_group(group);
    g.sample_size(samples);
    g.bench_function(name, |b| {
        b.iter_batched(
            || problem.build::<C>(scale),
            |mut graph| {
                black_box(graph.maxflow());
                graph
            },
            BatchSize::LargeInput,
        )
    });
    g.finish();
}

fn bench_reuse<C: Capacity>(
    c: &mut Criterion,
    group: &str,
    name: &str,
    problem: &Problem,
    seed: u64,
) {
    let scale = scale_for::<C>();
    let mut solved = problem.build::<C>(scale);
    solved.maxflow();
    let changes = instances::terminal_changes(problem.tweights.len(), seed);
    let apply = |g: &mut MaxFlow<C>| {
        for &(i, s, t) in &changes {
            g.set_tweights(i, C::from_f64(s * scale), C::from_f64(t * scale));
        }
    };
    let mut g = c.benchmark_group(group);
    g.sample_size(20);
    g.bench_function(format!("{name}/reuse_1pct"), |b| {
        b.iter_batched(
            || {
                let mut graph = solved.clone();
                apply(&mut graph);
                graph
            },
            |mut graph| {
                black_box(graph.maxflow_reuse());
                graph
            },
            BatchSize::LargeInput,
        )
    });
    g.bench_function(format!("{name}/fresh_after_1pct"), |b| {
        b.iter_batched(
            || {
                let mut graph = problem.build::<C>(scale);
                apply(&mut graph);
                graph
            },
            |mut graph| {
                black_box(graph.maxflow());
                graph
            },
            BatchSize::LargeInput,
        )
    });
    g.finish();
}

fn print_memory() {
    eprintln!(
        "MaxFlow memory: i32 {} B/arc, {} B/node; i64 {} B/arc, {} B/node; f64 {} B/arc, {} B/node",
        MaxFlow::<i32>::bytes_per_arc(),
        MaxFlow::<i32>::bytes_per_node(),
        MaxFlow::<i64>::bytes_per_arc(),
        MaxFlow::<i64>::bytes_per_node(),
        MaxFlow::<f64>::bytes_per_arc(),
        MaxFlow::<f64>::bytes_per_node(),
    );
}

fn grids(c: &mut Criterion) {
    print_memory();
    for (contrast, name) in [(false, "potts"), (true, "contrast")] {
        let problem = instances::grid(512, 512, 1.5, contrast, 1);
        bench_solve::<i32>(c, "maxflow/grid512", &format!("{name}/i32"), &problem, 20);
        bench_solve::<f64>(c, "maxflow/grid512", &format!("{name}/f64"), &problem, 20);
        bench_reuse::<i32>(c, "maxflow/grid512", &format!("{name}/i32"), &problem, 2);
    }
    if std::env::var_os("MFP_BENCH_LARGE").is_some() {
        for (contrast, name) in [(false, "potts"), (true, "contrast")] {
            let problem = instances::grid(1024, 1024, 1.5, contrast, 1);
            bench_solve::<i32>(c, "maxflow/grid1024", &format!("{name}/i32"), &problem, 10);
            bench_solve::<f64>(c, "maxflow/grid1024", &format!("{name}/f64"), &problem, 10);
        }
    }
}

fn knn(c: &mut Criterion) {
    let problem = instances::knn::<2>(100_000, 6, 1.0, 3);
    bench_solve::<i32>(c, "maxflow/knn100k", "2d/i32", &problem, 20);
    bench_solve::<f64>(c, "maxflow/knn100k", "2d/f64", &problem, 20);
    bench_reuse::<f64>(c, "maxflow/knn100k", "2d/f64", &problem, 4);
    let problem = instances::knn::<6>(100_000, 6, 1.0, 5);
    bench_solve::<i32>(c, "maxflow/knn100k", "6d/i32", &problem, 20);
    bench_solve::<f64>(c, "maxflow/knn100k", "6d/f64", &problem, 20);
}

criterion_group!(benches, grids, knn);
criterion_main!(benches);
