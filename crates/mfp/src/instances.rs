//! Seeded benchmark and demo instances.
//!
//! The same generators feed the criterion benches (`benches/`), `mfp generate` and through it
//! the peer comparison (`scripts/compare_peers.py`), so every side measures identical inputs.
//! Images are synthetic — piecewise-constant shapes plus Gaussian noise — because the project
//! ships no image data; each generator documents its model.

use mrf_graph::{KnnGraphParams, KnnMode, Points};
use mrf_infer::{Capacity, Edge, InferError, MaxFlow, PairwiseCost, PairwiseMrf};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};

/// A min-cut problem given as terminal weights and bidirectional edges, the form in which
/// segmentation graphs are built (and in which PyMaxflow's `add_tedge` / `add_edge` take them).
#[derive(Debug, Clone, PartialEq)]
pub struct FlowInstance {
    /// Number of non-terminal nodes.
    pub nodes: usize,
    /// `(cap_source, cap_sink)` per node.
    pub terminals: Vec<(f64, f64)>,
    /// `(i, j, cap_ij, cap_ji)`.
    pub edges: Vec<(u32, u32, f64, f64)>,
    /// Whether every capacity is an integer.
    pub integral: bool,
}

impl FlowInstance {
    /// The Boykov–Kolmogorov network of this instance: one `add_tweights` per node and one
    /// `add_edge(i, j, cap_ij, cap_ji)` per edge, in order — the graph `mfp maxflow` builds
    /// from the instance's DIMACS file (minus the two isolated terminal nodes).
    pub fn to_maxflow<C: Capacity>(&self) -> MaxFlow<C> {
        let mut g = MaxFlow::with_capacity(self.nodes, self.edges.len());
        g.add_nodes(self.nodes);
        for (p, &(s, t)) in self.terminals.iter().enumerate() {
            g.add_tweights(p as u32, C::from_f64(s), C::from_f64(t));
        }
        for &(i, j, c, r) in &self.edges {
            g.add_edge(i, j, C::from_f64(c), C::from_f64(r));
        }
        g
    }
}

/// Edge weights of a grid segmentation graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GridWeights {
    /// The same weight on every edge.
    Potts,
    /// `λ·exp(−β (I_p − I_q)²)` with `β = 1 / (2⟨(I_p − I_q)²⟩)` (Boykov & Jolly 2001).
    Contrast,
}

/// A `width × height` grey image (values in [0, 255]) of random rectangles and discs on a
/// background, plus Gaussian noise of standard deviation `noise`; also returns the clean
/// image.
pub fn synthetic_image(
    width: usize,
    height: usize,
    levels: &[f64],
    noise: f64,
    seed: u64,
) -> (Vec<f64>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut clean = vec![levels[0]; width * height];
    let shapes = 12 + width * height / 8192;
    for _ in 0..shapes {
        let level = levels[rng.random_range(0..levels.len())];
        let cx = rng.random_range(0..width) as f64;
        let cy = rng.random_range(0..height) as f64;
        let r = (rng.random::<f64>() * 0.25 + 0.05) * width.min(height) as f64;
        let disc = rng.random_bool(0.5);
        for y in 0..height {
            for x in 0..width {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                let inside = if disc {
                    dx * dx + dy * dy <= r * r
                } else {
                    dx.abs() <= r && dy.abs() <= 0.6 * r
                };
                if inside {
                    clean[y * width + x] = level;
                }
            }
        }
    }
    let normal = Normal::new(0.0, noise.max(1e-12)).expect("noise is finite and positive");
    let noisy = clean
        .iter()
        .map(|&v| (v + normal.sample(&mut rng)).clamp(0.0, 255.0))
        .collect();
    (noisy, clean)
}

/// The 4-connected edges of a `width × height` grid, row-major, each `(p, q)` with `p < q`.
pub fn grid_edges(width: usize, height: usize) -> Vec<(u32, u32)> {
    let mut edges = Vec::with_capacity(2 * width * height);
    for y in 0..height {
        for x in 0..width {
            let p = (y * width + x) as u32;
            if x + 1 < width {
                edges.push((p, p + 1));
            }
            if y + 1 < height {
                edges.push((p, p + width as u32));
            }
        }
    }
    edges
}

fn contrast_beta(image: &[f64], edges: &[(u32, u32)]) -> f64 {
    let mean: f64 = edges
        .iter()
        .map(|&(p, q)| (image[p as usize] - image[q as usize]).powi(2))
        .sum::<f64>()
        / edges.len().max(1) as f64;
    1.0 / (2.0 * mean.max(1e-12))
}

/// Binary foreground/background segmentation of a `side × side` synthetic image on the
/// 4-connected grid. Terminal weights are the negative log-likelihoods of Gaussian intensity
/// models (foreground mean 180, background 70, σ = 40): `cap_source = D_p(bg)`,
/// `cap_sink = D_p(fg)`. Edge weights: `λ = 2` (Potts) or `λ·exp(−β ΔI²)` with `λ = 6`
/// (contrast). With `integral`, every capacity is scaled by 10 and rounded.
pub fn grid_segmentation(
    side: usize,
    weights: GridWeights,
    integral: bool,
    seed: u64,
) -> FlowInstance {
    let (image, _) = synthetic_image(side, side, &[70.0, 180.0], 45.0, seed);
    let edges = grid_edges(side, side);
    segmentation_from(&image, &edges, weights, integral)
}

fn segmentation_from(
    image: &[f64],
    edges: &[(u32, u32)],
    weights: GridWeights,
    integral: bool,
) -> FlowInstance {
    let sigma2 = 2.0 * 40.0f64 * 40.0;
    let scale = |v: f64| if integral { (10.0 * v).round() } else { v };
    let terminals = image
        .iter()
        .map(|&v| {
            let d_fg = (v - 180.0).powi(2) / sigma2;
            let d_bg = (v - 70.0).powi(2) / sigma2;
            (scale(d_bg), scale(d_fg))
        })
        .collect();
    let beta = contrast_beta(image, edges);
    let edges = edges
        .iter()
        .map(|&(p, q)| {
            let w = match weights {
                GridWeights::Potts => 2.0,
                GridWeights::Contrast => {
                    6.0 * (-beta * (image[p as usize] - image[q as usize]).powi(2)).exp()
                }
            };
            (p, q, scale(w), scale(w))
        })
        .collect();
    FlowInstance {
        nodes: image.len(),
        terminals,
        edges,
        integral,
    }
}

/// The symmetric k-NN graph of `points` (exact, mrf-graph's k-d tree): each undirected pair
/// `(i, j)`, `i < j`, once, sorted.
fn knn_pairs(
    points: &[f64],
    dim: usize,
    k: usize,
    mode: KnnMode,
) -> Result<Vec<(u32, u32)>, InferError> {
    let graph = KnnGraphParams::new(k)
        .mode(mode)
        .check()?
        .build_euclidean(Points::new(points, dim)?)?;
    let mut pairs: Vec<(u32, u32)> = graph.edges().map(|(i, j, _)| (i, j)).collect();
    pairs.sort_unstable();
    Ok(pairs)
}

/// `n` uniform points in `[0, 1]^dim`, row-major.
pub fn random_points(n: usize, dim: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n * dim).map(|_| rng.random::<f64>()).collect()
}

/// Binary segmentation on a symmetric k-NN graph of `n` random points in `[0, 1]^dim`: the
/// "intensity" of a point is 180 inside a ball of radius 0.35 around the centre and 70
/// outside, plus noise (σ = 45); terminal and edge weights as in [`grid_segmentation`] with
/// contrast weights.
pub fn knn_segmentation(
    n: usize,
    dim: usize,
    k: usize,
    integral: bool,
    seed: u64,
) -> Result<FlowInstance, InferError> {
    let points = random_points(n, dim, seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
    let normal = Normal::new(0.0, 45.0).expect("valid σ");
    let image: Vec<f64> = (0..n)
        .map(|i| {
            let r2: f64 = (0..dim).map(|d| (points[i * dim + d] - 0.5).powi(2)).sum();
            let level: f64 = if r2 <= 0.35 * 0.35 { 180.0 } else { 70.0 };
            (level + normal.sample(&mut rng)).clamp(0.0, 255.0)
        })
        .collect();
    let edges = knn_pairs(&points, dim, k, KnnMode::Symmetric)?;
    Ok(segmentation_from(
        &image,
        &edges,
        GridWeights::Contrast,
        integral,
    ))
}

/// Pairwise cost family of a generated multi-label instance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LabelCost {
    /// `λ·[a ≠ b]`.
    Potts,
    /// `λ·min(|a − b|, T)`.
    TruncatedLinear,
    /// `λ·min((a − b)², T)`.
    TruncatedQuadratic,
}

fn cost_of(kind: LabelCost, lambda: f64, truncation: f64) -> PairwiseCost {
    match kind {
        LabelCost::Potts => PairwiseCost::Potts { lambda },
        LabelCost::TruncatedLinear => PairwiseCost::TruncatedLinear { lambda, truncation },
        LabelCost::TruncatedQuadratic => PairwiseCost::TruncatedQuadratic { lambda, truncation },
    }
}

/// Image restoration with `labels` grey levels on a `side × side` 4-connected grid: unary
/// `min(|I_p − level(a)|, 100)` rounded to integers (levels evenly spaced over [0, 255]);
/// pairwise `λ·[a≠b]` with λ = 40 (Potts), `λ·min(|a−b|, T)` with λ = 10 and T = L/4
/// (truncated linear), or `λ·min((a−b)², T)` with λ = 2 and T = (L/4)² (truncated
/// quadratic), all edge weights 1. Integer costs, so integer-capacity solvers are exact.
pub fn denoise(
    side: usize,
    labels: u32,
    cost: LabelCost,
    seed: u64,
) -> Result<PairwiseMrf, InferError> {
    let step = 255.0 / (labels.max(2) - 1) as f64;
    let levels: Vec<f64> = (0..labels).map(|a| a as f64 * step).collect();
    let scene: Vec<f64> = levels
        .iter()
        .step_by((labels as usize / 6).max(1))
        .copied()
        .collect();
    let (image, _) = synthetic_image(side, side, &scene, 30.0, seed);
    let mut unary = Vec::with_capacity(side * side * labels as usize);
    for &v in &image {
        unary.extend(levels.iter().map(|&l| (v - l).abs().min(100.0).round()));
    }
    let edges = grid_edges(side, side)
        .into_iter()
        .map(|(p, q)| Edge::new(p, q, 1.0))
        .collect();
    let t = (labels / 4).max(1) as f64;
    let pairwise = match cost {
        LabelCost::Potts => cost_of(cost, 40.0, 0.0),
        LabelCost::TruncatedLinear => cost_of(cost, 10.0, t),
        LabelCost::TruncatedQuadratic => cost_of(cost, 2.0, t * t),
    };
    PairwiseMrf::uniform(side * side, labels, unary, edges, pairwise)
}

/// A small `side × side` grid for optimality checks against an exact solver: a
/// piecewise-constant label field (three vertical bands and a block) observed through
/// Gaussian noise of σ = `noise` labels; unary `min(10·|obs − a|, 60)` rounded; pairwise
/// Potts λ = 25, truncated linear λ = 10, T = 2, or truncated quadratic λ = 6, T = 4 (not a
/// metric: expansion moves need truncation). Small enough for toulbar2 to prove the optimum,
/// noisy enough that move-making minimisers can miss it.
pub fn optimality_grid(
    side: usize,
    labels: u32,
    cost: LabelCost,
    noise: f64,
    seed: u64,
) -> Result<PairwiseMrf, InferError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, noise.max(1e-12)).expect("noise is finite and positive");
    let l = labels as usize;
    let mut unary = Vec::with_capacity(side * side * l);
    for y in 0..side {
        for x in 0..side {
            let mut truth = if x < side / 3 {
                0
            } else if x < 2 * side / 3 {
                l / 2
            } else {
                l - 1
            };
            if (side / 4..3 * side / 4).contains(&y) && (side / 4..side / 2).contains(&x) {
                truth = l / 4;
            }
            let obs = truth as f64 + normal.sample(&mut rng);
            unary.extend((0..l).map(|a| (10.0 * (obs - a as f64).abs()).min(60.0).round()));
        }
    }
    let edges = grid_edges(side, side)
        .into_iter()
        .map(|(p, q)| Edge::new(p, q, 1.0))
        .collect();
    let pairwise = match cost {
        LabelCost::Potts => cost_of(cost, 25.0, 0.0),
        LabelCost::TruncatedLinear => cost_of(cost, 10.0, 2.0),
        LabelCost::TruncatedQuadratic => cost_of(cost, 6.0, 4.0),
    };
    PairwiseMrf::uniform(side * side, labels, unary, edges, pairwise)
}

/// A synthetic stereo pair of `width × height` pixels with `labels` disparities: a textured
/// scene of fronto-parallel layers (the background at disparity 2 and random rectangles at
/// larger disparities) rendered into a left and a right view. Unary: `min(|L(x,y) −
/// R(x−d,y)|, 30)` (pixels whose match falls outside the right view pay 30); pairwise: Potts
/// with contrast-sensitive integer weights, 20 where the left image is smooth (|ΔI| < 8) and
/// 10 across intensity edges (the classic stereo setting of Boykov, Veksler & Zabih).
pub fn stereo(
    width: usize,
    height: usize,
    labels: u32,
    seed: u64,
) -> Result<PairwiseMrf, InferError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let texture: Vec<f64> = (0..(width + labels as usize) * height)
        .map(|_| rng.random_range(0.0..255.0f64))
        .collect();
    let tw = width + labels as usize;
    let mut disparity = vec![2u32.min(labels - 1); width * height];
    for _ in 0..6 {
        let d = rng.random_range(3.min(labels - 1)..labels);
        let (w, h) = (
            rng.random_range(width / 8..width / 3),
            rng.random_range(height / 8..height / 3),
        );
        let (x0, y0) = (
            rng.random_range(0..width - w),
            rng.random_range(0..height - h),
        );
        for y in y0..y0 + h {
            for x in x0..x0 + w {
                disparity[y * width + x] = disparity[y * width + x].max(d);
            }
        }
    }
    // Smooth the texture a little so that intensities carry edges the pairwise weights see.
    let smooth = |x: usize, y: usize| -> f64 {
        let x = x.min(tw - 2);
        0.5 * (texture[y * tw + x] + texture[y * tw + x + 1])
    };
    let left: Vec<f64> = (0..width * height)
        .map(|p| smooth(p % width + disparity[p] as usize, p / width))
        .collect();
    let mut right = vec![0.0; width * height];
    let mut depth = vec![-1i64; width * height];
    for y in 0..height {
        for x in 0..width {
            let d = disparity[y * width + x] as usize;
            if x >= d && (disparity[y * width + x] as i64) > depth[y * width + x - d] {
                right[y * width + x - d] = left[y * width + x];
                depth[y * width + x - d] = d as i64;
            }
        }
        for x in 0..width {
            if depth[y * width + x] < 0 {
                right[y * width + x] = smooth(x, y);
            }
        }
    }
    let mut unary = Vec::with_capacity(width * height * labels as usize);
    for y in 0..height {
        for x in 0..width {
            for d in 0..labels as usize {
                unary.push(if x >= d {
                    (left[y * width + x] - right[y * width + x - d])
                        .abs()
                        .min(30.0)
                        .round()
                } else {
                    30.0
                });
            }
        }
    }
    let edges = grid_edges(width, height)
        .into_iter()
        .map(|(p, q)| {
            let w = if (left[p as usize] - left[q as usize]).abs() < 8.0 {
                20.0
            } else {
                10.0
            };
            Edge::new(p, q, w)
        })
        .collect();
    PairwiseMrf::uniform(
        width * height,
        labels,
        unary,
        edges,
        PairwiseCost::Potts { lambda: 1.0 },
    )
}

/// Labelling of `n` random points in the unit square on their symmetric k-NN graph: a smooth
/// ground-truth label field `⌊L·(x + y)/2⌋` observed through noise (each point's unary is
/// `min(|a − a_obs|, 4)·10` for an observed label `a_obs` that is wrong with probability 0.3),
/// Potts pairwise with λ = 15 and unit weights.
pub fn knn_labels(n: usize, labels: u32, k: usize, seed: u64) -> Result<PairwiseMrf, InferError> {
    knn_labels_on(n, labels, k, KnnMode::Symmetric, seed)
}

/// [`knn_labels`] on the symmetric or the mutual k-NN graph (a mutual graph with small `k`
/// falls apart into many components).
pub fn knn_labels_on(
    n: usize,
    labels: u32,
    k: usize,
    mode: KnnMode,
    seed: u64,
) -> Result<PairwiseMrf, InferError> {
    let points = random_points(n, 2, seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x51_7cc1_b727_220a);
    let mut unary = Vec::with_capacity(n * labels as usize);
    for i in 0..n {
        let truth =
            (((points[2 * i] + points[2 * i + 1]) / 2.0 * labels as f64) as u32).min(labels - 1);
        let obs = if rng.random_bool(0.3) {
            rng.random_range(0..labels)
        } else {
            truth
        };
        unary.extend((0..labels).map(|a| (a.abs_diff(obs).min(4) * 10) as f64));
    }
    let edges = knn_pairs(&points, 2, k, mode)?
        .into_iter()
        .map(|(i, j)| Edge::new(i, j, 1.0))
        .collect();
    PairwiseMrf::uniform(
        n,
        labels,
        unary,
        edges,
        PairwiseCost::Potts { lambda: 15.0 },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn knn_pairs_match_brute_force() {
        for (n, dim, k) in [(300, 2, 6), (200, 6, 5), (50, 3, 49)] {
            let pts = random_points(n, dim, 7);
            let got = knn_pairs(&pts, dim, k, KnnMode::Symmetric).unwrap();
            let mut want = Vec::new();
            for i in 0..n {
                let mut d: Vec<(f64, usize)> = (0..n)
                    .filter(|&j| j != i)
                    .map(|j| {
                        let s: f64 = (0..dim)
                            .map(|c| (pts[i * dim + c] - pts[j * dim + c]).powi(2))
                            .sum();
                        (s, j)
                    })
                    .collect();
                d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                for &(_, j) in d.iter().take(k) {
                    want.push(((i.min(j)) as u32, (i.max(j)) as u32));
                }
            }
            want.sort_unstable();
            want.dedup();
            assert_eq!(got, want, "n={n} dim={dim} k={k}");
        }
    }

    #[test]
    fn generators_are_seeded_and_valid() {
        let a = grid_segmentation(32, GridWeights::Contrast, true, 3);
        let b = grid_segmentation(32, GridWeights::Contrast, true, 3);
        assert_eq!(a, b);
        assert_eq!(a.edges.len(), 2 * 32 * 31);
        assert!(
            a.terminals
                .iter()
                .all(|t| t.0 >= 0.0 && t.1 >= 0.0 && t.0.fract() == 0.0)
        );
        let m = denoise(16, 8, LabelCost::TruncatedLinear, 1).unwrap();
        assert_eq!(m.num_sites(), 256);
        let s = stereo(40, 30, 8, 2).unwrap();
        assert_eq!(s.num_sites(), 1200);
        let k = knn_labels(200, 4, 5, 3).unwrap();
        assert!(k.edges().len() >= 200 * 5 / 2);
    }
}
