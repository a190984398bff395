//! `StepMrf` against a brute-force re-computation from the builder's inputs.

use apprentice::{ApprenticeError, StepMrf, StepMrfBuilder};
use proptest::prelude::*;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

/// The builder's inputs, kept to recompute everything by the definition of the score.
#[derive(Debug, Clone)]
pub struct RawModel {
    pub n_params: usize,
    pub dim: usize,
    pub labels: Vec<u32>,
    /// Per node: `labels × dim`, label-major.
    pub features: Vec<Vec<f64>>,
    pub theta: Vec<u32>,
    pub uterms: Vec<(u32, u32, Vec<f64>)>,
    pub edges: Vec<RawEdge>,
}

/// An edge of a [`RawModel`]: its nodes and its `(parameter, table)` terms.
pub type RawEdge = (u32, u32, Vec<(u32, Vec<f64>)>);

/// Shape of a random model.
#[derive(Debug, Clone, Copy)]
pub struct Shape {
    pub nodes: usize,
    pub max_labels: u32,
    pub dim: usize,
    pub extra_params: usize,
    pub edges: usize,
    /// Scale of the edge tables (weak couplings for mean field).
    pub coupling: f64,
}

impl RawModel {
    /// A random model: label counts in `1..=max_labels`, θ blocks at offset 0 or `dim` when
    /// there is room, one or two unary terms on some nodes, `edges` random distinct pairs
    /// with one or two terms each.
    pub fn random(shape: Shape, rng: &mut ChaCha8Rng) -> RawModel {
        let d = shape.dim;
        let n_params = 2 * d + shape.extra_params;
        let mut m = RawModel {
            n_params,
            dim: d,
            labels: Vec::new(),
            features: Vec::new(),
            theta: Vec::new(),
            uterms: Vec::new(),
            edges: Vec::new(),
        };
        for _ in 0..shape.nodes {
            let l = rng.random_range(1..=shape.max_labels);
            m.labels.push(l);
            m.features.push(
                (0..l as usize * d)
                    .map(|_| rng.random_range(-1.0..1.0))
                    .collect(),
            );
            m.theta
                .push(if rng.random_bool(0.5) { 0 } else { d as u32 });
        }
        for i in 0..shape.nodes {
            for _ in 0..rng.random_range(0..3usize) {
                let p = rng.random_range(0..n_params) as u32;
                let v = (0..m.labels[i])
                    .map(|_| rng.random_range(-1.0..1.0))
                    .collect();
                m.uterms.push((i as u32, p, v));
            }
        }
        let mut seen = std::collections::HashSet::new();
        let mut tries = 0;
        while m.edges.len() < shape.edges && tries < 100 * (shape.edges + 1) && shape.nodes > 1 {
            tries += 1;
            let i = rng.random_range(0..shape.nodes) as u32;
            let j = rng.random_range(0..shape.nodes) as u32;
            if i == j || !seen.insert((i.min(j), i.max(j))) {
                continue;
            }
            let size = (m.labels[i as usize] * m.labels[j as usize]) as usize;
            let terms = (0..rng.random_range(1..=2usize))
                .map(|_| {
                    let p = rng.random_range(0..n_params) as u32;
                    let t = (0..size)
                        .map(|_| shape.coupling * rng.random_range(-1.0..1.0))
                        .collect();
                    (p, t)
                })
                .collect();
            m.edges.push((i, j, terms));
        }
        m
    }

    pub fn build(&self) -> StepMrf {
        self.builder().build().expect("a valid random model")
    }

    pub fn builder(&self) -> StepMrfBuilder {
        let mut b = StepMrfBuilder::new(self.n_params, self.dim);
        for i in 0..self.labels.len() {
            b.add_node(self.labels[i], &self.features[i], self.theta[i]);
        }
        for (i, p, v) in &self.uterms {
            b.add_unary_term(*i, *p, v.clone());
        }
        for (i, j, t) in &self.edges {
            b.add_edge(*i, *j, t.clone());
        }
        b
    }

    /// The model restricted to `nodes` (renumbered in that order).
    pub fn restrict(&self, nodes: &[u32]) -> RawModel {
        let index = |i: u32| nodes.iter().position(|&v| v == i).map(|k| k as u32);
        RawModel {
            n_params: self.n_params,
            dim: self.dim,
            labels: nodes.iter().map(|&i| self.labels[i as usize]).collect(),
            features: nodes
                .iter()
                .map(|&i| self.features[i as usize].clone())
                .collect(),
            theta: nodes.iter().map(|&i| self.theta[i as usize]).collect(),
            uterms: self
                .uterms
                .iter()
                .filter_map(|(i, p, v)| index(*i).map(|k| (k, *p, v.clone())))
                .collect(),
            edges: self
                .edges
                .iter()
                .filter_map(|(i, j, t)| Some((index(*i)?, index(*j)?, t.clone())))
                .collect(),
        }
    }

    /// `s(x)` by the definition of the score.
    pub fn statistics(&self, x: &[u32]) -> Vec<f64> {
        let d = self.dim;
        let mut s = vec![0.0; self.n_params];
        for i in 0..self.labels.len() {
            let a = x[i] as usize;
            let off = self.theta[i] as usize;
            for k in 0..d {
                s[off + k] += self.features[i][a * d + k];
            }
        }
        for (i, p, v) in &self.uterms {
            s[*p as usize] += v[x[*i as usize] as usize];
        }
        for (i, j, terms) in &self.edges {
            let lj = self.labels[*j as usize] as usize;
            let k = x[*i as usize] as usize * lj + x[*j as usize] as usize;
            for (p, t) in terms {
                s[*p as usize] += t[k];
            }
        }
        s
    }

    /// `score_w(x) = w·s(x)` written out term by term.
    pub fn score(&self, w: &[f64], x: &[u32]) -> f64 {
        let d = self.dim;
        let mut total = 0.0;
        for i in 0..self.labels.len() {
            let a = x[i] as usize;
            let off = self.theta[i] as usize;
            for k in 0..d {
                total += w[off + k] * self.features[i][a * d + k];
            }
        }
        for (i, p, v) in &self.uterms {
            total += w[*p as usize] * v[x[*i as usize] as usize];
        }
        for (i, j, terms) in &self.edges {
            let lj = self.labels[*j as usize] as usize;
            let k = x[*i as usize] as usize * lj + x[*j as usize] as usize;
            for (p, t) in terms {
                total += w[*p as usize] * t[k];
            }
        }
        total
    }

    /// Every joint labelling, in lexicographic order.
    pub fn labellings(&self) -> Vec<Vec<u32>> {
        let mut out = vec![Vec::new()];
        for &l in &self.labels {
            out = out
                .into_iter()
                .flat_map(|x| {
                    (0..l).map(move |a| {
                        let mut y = x.clone();
                        y.push(a);
                        y
                    })
                })
                .collect();
        }
        out
    }

    pub fn random_labels(&self, rng: &mut ChaCha8Rng) -> Vec<u32> {
        self.labels
            .iter()
            .map(|&l| rng.random_range(0..l))
            .collect()
    }

    pub fn random_w(&self, scale: f64, rng: &mut ChaCha8Rng) -> Vec<f64> {
        (0..self.n_params)
            .map(|_| scale * rng.random_range(-1.0..1.0))
            .collect()
    }
}

/// Connected components by union-find over the edge list (node lists sorted, ordered by
/// smallest node).
fn union_find_components(n: usize, edges: &[(u32, u32)]) -> Vec<Vec<u32>> {
    fn find(parent: &mut [usize], i: usize) -> usize {
        let mut r = i;
        while parent[r] != r {
            r = parent[r];
        }
        let mut i = i;
        while parent[i] != r {
            let next = parent[i];
            parent[i] = r;
            i = next;
        }
        r
    }
    let mut parent: Vec<usize> = (0..n).collect();
    for &(i, j) in edges {
        let (a, b) = (find(&mut parent, i as usize), find(&mut parent, j as usize));
        if a != b {
            parent[a.max(b)] = a.min(b);
        }
    }
    let mut groups: std::collections::BTreeMap<usize, Vec<u32>> = Default::default();
    for i in 0..n {
        let r = find(&mut parent, i);
        groups.entry(r).or_default().push(i as u32);
    }
    let mut out: Vec<Vec<u32>> = groups.into_values().collect();
    out.sort_by_key(|c| c[0]);
    out
}

fn shape(nodes: usize, edges: usize) -> Shape {
    Shape {
        nodes,
        max_labels: 4,
        dim: 3,
        extra_params: 3,
        edges,
        coupling: 1.0,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn score_and_statistics_match_the_definition(seed in any::<u64>(), nodes in 1usize..9, edges in 0usize..12) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let raw = RawModel::random(shape(nodes, edges), &mut rng);
        let mrf = raw.build();
        let w = raw.random_w(1.5, &mut rng);
        let x = raw.random_labels(&mut rng);
        let brute = raw.score(&w, &x);
        let got = mrf.score(&w, &x);
        prop_assert!((got - brute).abs() <= 1e-12 * (1.0 + brute.abs()), "{got} vs {brute}");
        let s = raw.statistics(&x);
        let mut g = vec![0.25; raw.n_params];
        mrf.add_statistics(&x, -2.0, &mut g);
        for p in 0..raw.n_params {
            prop_assert!((g[p] - (0.25 - 2.0 * s[p])).abs() <= 1e-12 * (1.0 + s[p].abs()));
        }
        // The score is linear in w: score_w(x) = w·s(x).
        let dot: f64 = w.iter().zip(&s).map(|(a, b)| a * b).sum();
        prop_assert!((got - dot).abs() <= 1e-12 * (1.0 + dot.abs()));
    }

    #[test]
    fn pairwise_energy_is_minus_the_score(seed in any::<u64>(), nodes in 1usize..9, edges in 0usize..12) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let raw = RawModel::random(shape(nodes, edges), &mut rng);
        let mrf = raw.build();
        let w = raw.random_w(1.5, &mut rng);
        let pw = mrf.to_pairwise_mrf(&w).unwrap();
        for _ in 0..4 {
            let x = raw.random_labels(&mut rng);
            let e = pw.energy(&x).unwrap();
            let s = raw.score(&w, &x);
            prop_assert!((e + s).abs() <= 1e-12 * (1.0 + s.abs()), "{e} vs −{s}");
        }
    }

    #[test]
    fn components_match_union_find(seed in any::<u64>(), nodes in 1usize..30, edges in 0usize..30) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let raw = RawModel::random(shape(nodes, edges), &mut rng);
        let mrf = raw.build();
        let pairs: Vec<(u32, u32)> = raw.edges.iter().map(|(i, j, _)| (*i, *j)).collect();
        prop_assert_eq!(mrf.components(), union_find_components(nodes, &pairs));
    }
}

#[test]
fn unary_and_edge_scores_match_the_definition() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let raw = RawModel::random(shape(6, 8), &mut rng);
    let mrf = raw.build();
    let w = raw.random_w(1.0, &mut rng);
    let d = raw.dim;
    for i in 0..raw.labels.len() {
        let mut u = vec![0.0; raw.labels[i] as usize];
        mrf.unary_scores(&w, i, &mut u);
        let off = raw.theta[i] as usize;
        for a in 0..raw.labels[i] as usize {
            // u_i(a) = F_i(a)·w[θ_i] + Σ_{(p, c) ∈ U_i} c(a)·w_p.
            let mut want: f64 = (0..d)
                .map(|k| raw.features[i][a * d + k] * w[off + k])
                .sum();
            for (node, p, v) in &raw.uterms {
                if *node as usize == i {
                    want += w[*p as usize] * v[a];
                }
            }
            assert!((u[a] - want).abs() < 1e-12, "node {i} label {a}");
        }
    }
    for (e, (i, j, terms)) in raw.edges.iter().enumerate() {
        let size = (raw.labels[*i as usize] * raw.labels[*j as usize]) as usize;
        let mut p = vec![0.0; size];
        mrf.edge_scores(&w, e, &mut p);
        for k in 0..size {
            let want: f64 = terms.iter().map(|(q, t)| w[*q as usize] * t[k]).sum();
            assert!((p[k] - want).abs() < 1e-12);
        }
    }
}

fn ok_builder() -> StepMrfBuilder {
    let mut b = StepMrfBuilder::new(3, 2);
    b.add_node(2, &[1.0, 0.0, 0.0, 1.0], 0);
    b.add_node(3, &[1.0, 0.0, 0.0, 1.0, 0.5, 0.5], 1);
    b
}

#[test]
fn builder_errors_are_typed() {
    assert!(ok_builder().build().is_ok());
    // A node without labels.
    let mut b = ok_builder();
    b.add_node(0, &[], 0);
    assert!(matches!(
        b.build(),
        Err(ApprenticeError::InvalidParameter { name: "labels", .. })
    ));
    // Features of the wrong size.
    let mut b = ok_builder();
    b.add_node(2, &[1.0, 2.0, 3.0], 0);
    assert!(matches!(
        b.build(),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    // A θ block past the end of w.
    let mut b = ok_builder();
    b.add_node(1, &[1.0, 1.0], 2);
    assert!(matches!(b.build(), Err(ApprenticeError::OutOfRange { .. })));
    // Non-finite features.
    let mut b = ok_builder();
    b.add_node(1, &[f64::NAN, 1.0], 0);
    assert!(matches!(b.build(), Err(ApprenticeError::NonFinite { .. })));
    // Unary terms: node, parameter, size, finiteness.
    let mut b = ok_builder();
    b.add_unary_term(2, 0, vec![1.0, 2.0]);
    assert!(matches!(
        b.build(),
        Err(ApprenticeError::OutOfRange { what: "node", .. })
    ));
    let mut b = ok_builder();
    b.add_unary_term(0, 3, vec![1.0, 2.0]);
    assert!(matches!(
        b.build(),
        Err(ApprenticeError::OutOfRange {
            what: "parameter",
            ..
        })
    ));
    let mut b = ok_builder();
    b.add_unary_term(1, 0, vec![1.0, 2.0]);
    assert!(matches!(
        b.build(),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    let mut b = ok_builder();
    b.add_unary_term(0, 0, vec![1.0, f64::INFINITY]);
    assert!(matches!(b.build(), Err(ApprenticeError::NonFinite { .. })));
    // Edges: self-edge, node, parameter, table size, finiteness.
    let mut b = ok_builder();
    b.add_edge(1, 1, vec![(0, vec![0.0; 9])]);
    assert!(matches!(
        b.build(),
        Err(ApprenticeError::InvalidParameter { name: "edge", .. })
    ));
    let mut b = ok_builder();
    b.add_edge(0, 5, vec![(0, vec![0.0; 6])]);
    assert!(matches!(
        b.build(),
        Err(ApprenticeError::OutOfRange { what: "node", .. })
    ));
    let mut b = ok_builder();
    b.add_edge(0, 1, vec![(9, vec![0.0; 6])]);
    assert!(matches!(
        b.build(),
        Err(ApprenticeError::OutOfRange {
            what: "parameter",
            ..
        })
    ));
    let mut b = ok_builder();
    b.add_edge(0, 1, vec![(0, vec![0.0; 4])]);
    assert!(matches!(
        b.build(),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    let mut b = ok_builder();
    b.add_edge(0, 1, vec![(0, vec![0.0, 0.0, 0.0, 0.0, 0.0, f64::NAN])]);
    assert!(matches!(b.build(), Err(ApprenticeError::NonFinite { .. })));
}

#[test]
fn parameter_and_label_checks_are_typed() {
    let mrf = ok_builder().build().unwrap();
    assert!(mrf.check_params(&[0.0, 1.0, 2.0]).is_ok());
    assert!(matches!(
        mrf.check_params(&[0.0, 1.0]),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    assert!(matches!(
        mrf.check_params(&[0.0, f64::NAN, 1.0]),
        Err(ApprenticeError::NonFinite { .. })
    ));
    assert!(mrf.check_labels(&[1, 2]).is_ok());
    assert!(matches!(
        mrf.check_labels(&[1]),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    assert!(matches!(
        mrf.check_labels(&[2, 0]),
        Err(ApprenticeError::OutOfRange { what: "label", .. })
    ));
}
