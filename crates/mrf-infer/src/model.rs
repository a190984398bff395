//! The pairwise Markov random field and its energy.
//!
//! `E(x) = Σ_p U_p(x_p) + Σ_{e=(i,j)} V_e(x_i, x_j)`, where `V_e(a, b) = w_e · c(a, b)` for the
//! parametric costs (Potts, truncated linear, truncated quadratic, one shared table) and
//! `V_e(a, b) = w_e · T_e[a][b]` for per-edge tables. [`PairwiseMrf::energy`] is the single
//! definition of the objective every solver minimises.

use crate::error::{InferError, Result};

/// A label index. Site `p` takes labels `0..num_labels(p)`.
pub type Label = u32;

/// One undirected edge `(i, j)` with its weight `w_e`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// First site.
    pub i: u32,
    /// Second site.
    pub j: u32,
    /// Weight multiplying the edge's pairwise cost. Any finite sign.
    pub weight: f64,
}

impl Edge {
    /// An edge between sites `i` and `j` with weight `weight`.
    pub fn new(i: u32, j: u32, weight: f64) -> Self {
        Self { i, j, weight }
    }
}

/// The label-pair cost `c(a, b)` of an edge, before the edge weight multiplies it.
#[derive(Debug, Clone, PartialEq)]
pub enum PairwiseCost {
    /// `c(a, b) = λ·[a ≠ b]`.
    Potts {
        /// λ.
        lambda: f64,
    },
    /// `c(a, b) = λ·min(|a − b|, T)`.
    TruncatedLinear {
        /// λ.
        lambda: f64,
        /// T.
        truncation: f64,
    },
    /// `c(a, b) = λ·min((a − b)², T)`.
    TruncatedQuadratic {
        /// λ.
        lambda: f64,
        /// T.
        truncation: f64,
    },
    /// One `labels × labels` table shared by every edge, row-major: `c(a, b) = values[a·labels + b]`.
    /// Every site must have at most `labels` labels.
    Table {
        /// Side of the table.
        labels: usize,
        /// The `labels²` entries.
        values: Vec<f64>,
    },
    /// A table per edge: edge `e = (i, j)` owns `values[offsets[e]..offsets[e+1]]`, an
    /// `L_i × L_j` row-major table (`c(a, b) = T_e[a·L_j + b]`). `offsets` has `edges + 1` entries.
    PerEdge {
        /// Start of each edge's table in `values`; `edges + 1` entries.
        offsets: Vec<usize>,
        /// All tables, concatenated.
        values: Vec<f64>,
    },
}

impl PairwiseCost {
    /// Whether the cost is a function of the label pair alone (everything but per-edge tables).
    pub fn is_shared(&self) -> bool {
        !matches!(self, PairwiseCost::PerEdge { .. })
    }

    /// `c(a, b)` for the shared costs; `None` for per-edge tables.
    #[inline]
    pub fn shared_cost(&self, a: Label, b: Label) -> Option<f64> {
        Some(match *self {
            PairwiseCost::Potts { lambda } => {
                if a == b {
                    0.0
                } else {
                    lambda
                }
            }
            PairwiseCost::TruncatedLinear { lambda, truncation } => {
                lambda * (a.abs_diff(b) as f64).min(truncation)
            }
            PairwiseCost::TruncatedQuadratic { lambda, truncation } => {
                let d = a.abs_diff(b) as f64;
                lambda * (d * d).min(truncation)
            }
            PairwiseCost::Table { labels, ref values } => values[a as usize * labels + b as usize],
            PairwiseCost::PerEdge { .. } => return None,
        })
    }
}

/// A pairwise MRF: `N` sites with per-site label counts, dense unary costs, weighted edges and
/// one [`PairwiseCost`].
///
/// Construction validates everything (finite numbers, indices in range, no self loops, table
/// sizes), so solvers may index without checks. Parallel edges are allowed and add up.
#[derive(Debug, Clone)]
pub struct PairwiseMrf {
    label_counts: Vec<u32>,
    max_labels: u32,
    unary_offsets: Vec<usize>,
    unary: Vec<f64>,
    edges: Vec<Edge>,
    cost: PairwiseCost,
    adj_offsets: Vec<usize>,
    adj: Vec<Neighbor>,
}

/// An entry of a site's adjacency list: the other site and the edge joining them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Neighbor {
    /// The neighbouring site.
    pub site: u32,
    /// Index of the edge in [`PairwiseMrf::edges`].
    pub edge: u32,
    /// Whether this site is the edge's `i` end (so the edge cost reads `c(x_self, x_other)`).
    pub is_first: bool,
}

fn check_finite(what: impl FnOnce() -> String, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(InferError::NonFinite {
            what: what(),
            value,
        })
    }
}

impl PairwiseMrf {
    /// A model with `label_counts[p]` labels at site `p`. `unary` holds, site after site, the
    /// `label_counts[p]` unary costs of each site (so its length is `Σ_p label_counts[p]`).
    pub fn new(
        label_counts: Vec<u32>,
        unary: Vec<f64>,
        edges: Vec<Edge>,
        cost: PairwiseCost,
    ) -> Result<Self> {
        let n = label_counts.len();
        if n > u32::MAX as usize - 1 {
            return Err(InferError::TooLarge {
                reason: format!("{n} sites exceed the u32 index range"),
            });
        }
        let mut unary_offsets = Vec::with_capacity(n + 1);
        unary_offsets.push(0usize);
        let mut max_labels = 0u32;
        for (p, &l) in label_counts.iter().enumerate() {
            if l == 0 {
                return Err(InferError::InvalidParameter {
                    name: "label_counts",
                    reason: format!("site {p} has no labels"),
                });
            }
            max_labels = max_labels.max(l);
            unary_offsets.push(unary_offsets[p] + l as usize);
        }
        if unary.len() != unary_offsets[n] {
            return Err(InferError::WrongLength {
                what: "unary costs".into(),
                expected: unary_offsets[n],
                got: unary.len(),
            });
        }
        for p in 0..n {
            for (a, &u) in unary[unary_offsets[p]..unary_offsets[p + 1]]
                .iter()
                .enumerate()
            {
                check_finite(|| format!("unary cost of site {p}, label {a}"), u)?;
            }
        }
        for (e, edge) in edges.iter().enumerate() {
            for s in [edge.i, edge.j] {
                if s as usize >= n {
                    return Err(InferError::SiteOutOfRange {
                        site: s as usize,
                        sites: n,
                    });
                }
            }
            if edge.i == edge.j {
                return Err(InferError::SelfLoop {
                    edge: e,
                    site: edge.i as usize,
                });
            }
            check_finite(|| format!("weight of edge {e}"), edge.weight)?;
        }
        match &cost {
            PairwiseCost::Potts { lambda } => check_finite(|| "Potts λ".into(), *lambda)?,
            PairwiseCost::TruncatedLinear { lambda, truncation }
            | PairwiseCost::TruncatedQuadratic { lambda, truncation } => {
                check_finite(|| "pairwise λ".into(), *lambda)?;
                if truncation.is_nan() || *truncation < 0.0 {
                    return Err(InferError::InvalidParameter {
                        name: "truncation",
                        reason: format!("must be ≥ 0 (∞ allowed), got {truncation}"),
                    });
                }
            }
            PairwiseCost::Table { labels, values } => {
                if values.len() != labels * labels {
                    return Err(InferError::WrongLength {
                        what: format!("shared {labels}×{labels} pairwise table"),
                        expected: labels * labels,
                        got: values.len(),
                    });
                }
                if (max_labels as usize) > *labels {
                    return Err(InferError::InvalidParameter {
                        name: "table",
                        reason: format!(
                            "a site has {max_labels} labels but the shared table is {labels}×{labels}"
                        ),
                    });
                }
                for (k, &v) in values.iter().enumerate() {
                    check_finite(
                        || format!("shared table entry ({}, {})", k / labels, k % labels),
                        v,
                    )?;
                }
            }
            PairwiseCost::PerEdge { offsets, values } => {
                if offsets.len() != edges.len() + 1 || offsets.first() != Some(&0) {
                    return Err(InferError::WrongLength {
                        what: "per-edge table offsets (edges + 1, starting at 0)".into(),
                        expected: edges.len() + 1,
                        got: offsets.len(),
                    });
                }
                for (e, edge) in edges.iter().enumerate() {
                    let want = label_counts[edge.i as usize] as usize
                        * label_counts[edge.j as usize] as usize;
                    let got = offsets[e + 1].checked_sub(offsets[e]);
                    if got != Some(want) {
                        return Err(InferError::WrongLength {
                            what: format!("table of edge {e}"),
                            expected: want,
                            got: got.unwrap_or(0),
                        });
                    }
                }
                if *offsets.last().unwrap_or(&0) != values.len() {
                    return Err(InferError::WrongLength {
                        what: "per-edge table values".into(),
                        expected: *offsets.last().unwrap_or(&0),
                        got: values.len(),
                    });
                }
                for (k, &v) in values.iter().enumerate() {
                    check_finite(|| format!("per-edge table value {k}"), v)?;
                }
            }
        }

        // Adjacency lists (CSR) of incident edges per site.
        let mut degree = vec![0usize; n + 1];
        for edge in &edges {
            degree[edge.i as usize + 1] += 1;
            degree[edge.j as usize + 1] += 1;
        }
        for p in 0..n {
            degree[p + 1] += degree[p];
        }
        let adj_offsets = degree;
        let mut fill = adj_offsets.clone();
        let mut adj = vec![
            Neighbor {
                site: 0,
                edge: 0,
                is_first: false
            };
            2 * edges.len()
        ];
        for (e, edge) in edges.iter().enumerate() {
            let (i, j) = (edge.i as usize, edge.j as usize);
            adj[fill[i]] = Neighbor {
                site: edge.j,
                edge: e as u32,
                is_first: true,
            };
            fill[i] += 1;
            adj[fill[j]] = Neighbor {
                site: edge.i,
                edge: e as u32,
                is_first: false,
            };
            fill[j] += 1;
        }

        Ok(Self {
            label_counts,
            max_labels,
            unary_offsets,
            unary,
            edges,
            cost,
            adj_offsets,
            adj,
        })
    }

    /// A model in which every one of the `sites` sites has `labels` labels; `unary` is
    /// `sites × labels`, row-major.
    pub fn uniform(
        sites: usize,
        labels: u32,
        unary: Vec<f64>,
        edges: Vec<Edge>,
        cost: PairwiseCost,
    ) -> Result<Self> {
        Self::new(vec![labels; sites], unary, edges, cost)
    }

    /// Number of sites `N`.
    #[inline]
    pub fn num_sites(&self) -> usize {
        self.label_counts.len()
    }

    /// Number of labels of site `p`.
    #[inline]
    pub fn num_labels(&self, p: usize) -> usize {
        self.label_counts[p] as usize
    }

    /// All per-site label counts.
    #[inline]
    pub fn label_counts(&self) -> &[u32] {
        &self.label_counts
    }

    /// The largest label count over sites.
    #[inline]
    pub fn max_labels(&self) -> usize {
        self.max_labels as usize
    }

    /// Whether every site has the same number of labels.
    pub fn has_uniform_labels(&self) -> bool {
        self.label_counts.iter().all(|&l| l == self.max_labels)
    }

    /// The unary costs `U_p(·)` of site `p`.
    #[inline]
    pub fn unary(&self, p: usize) -> &[f64] {
        &self.unary[self.unary_offsets[p]..self.unary_offsets[p + 1]]
    }

    /// All unary costs, site after site (offsets given by [`Self::unary_offsets`]).
    #[inline]
    pub fn unary_all(&self) -> &[f64] {
        &self.unary
    }

    /// Start of each site's unary block in [`Self::unary_all`]; `N + 1` entries.
    #[inline]
    pub fn unary_offsets(&self) -> &[usize] {
        &self.unary_offsets
    }

    /// The edges.
    #[inline]
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// The pairwise cost shared by all edges (or the per-edge tables).
    #[inline]
    pub fn cost(&self) -> &PairwiseCost {
        &self.cost
    }

    /// The edges incident to site `p`, with the site at their other end.
    #[inline]
    pub fn neighbors(&self, p: usize) -> &[Neighbor] {
        &self.adj[self.adj_offsets[p]..self.adj_offsets[p + 1]]
    }

    /// `V_e(a, b)`: the cost of edge `e = (i, j)` with `x_i = a`, `x_j = b`, weight included.
    #[inline]
    pub fn pairwise(&self, e: usize, a: Label, b: Label) -> f64 {
        let edge = &self.edges[e];
        let c = match &self.cost {
            PairwiseCost::PerEdge { offsets, values } => {
                let lj = self.label_counts[edge.j as usize] as usize;
                values[offsets[e] + a as usize * lj + b as usize]
            }
            shared => shared.shared_cost(a, b).unwrap_or(0.0),
        };
        edge.weight * c
    }

    /// The cost of edge `e` seen from one of its ends: `V_e(mine, other)` if `n.is_first`,
    /// `V_e(other, mine)` otherwise.
    #[inline]
    pub fn pairwise_from(&self, n: &Neighbor, mine: Label, other: Label) -> f64 {
        if n.is_first {
            self.pairwise(n.edge as usize, mine, other)
        } else {
            self.pairwise(n.edge as usize, other, mine)
        }
    }

    /// Unary plus incident pairwise costs of giving site `p` label `a` with every other site
    /// labelled as in `labels` (the conditional energy used by ICM and Gibbs).
    #[inline]
    pub fn local_energy(&self, p: usize, a: Label, labels: &[Label]) -> f64 {
        let mut e = self.unary(p)[a as usize];
        for n in self.neighbors(p) {
            e += self.pairwise_from(n, a, labels[n.site as usize]);
        }
        e
    }

    /// Checks that `labels` is a labelling of this model (one label per site, each in range).
    pub fn check_labels(&self, labels: &[Label]) -> Result<()> {
        if labels.len() != self.num_sites() {
            return Err(InferError::WrongLength {
                what: "labelling".into(),
                expected: self.num_sites(),
                got: labels.len(),
            });
        }
        for (p, &a) in labels.iter().enumerate() {
            if a >= self.label_counts[p] {
                return Err(InferError::LabelOutOfRange {
                    site: p,
                    label: a as usize,
                    labels: self.label_counts[p] as usize,
                });
            }
        }
        Ok(())
    }

    /// The energy `E(x) = Σ_p U_p(x_p) + Σ_e V_e(x_i, x_j)` of a labelling.
    ///
    /// This is the definition every solver is measured against.
    pub fn energy(&self, labels: &[Label]) -> Result<f64> {
        self.check_labels(labels)?;
        Ok(self.energy_unchecked(labels))
    }

    /// [`Self::energy`] without the range checks, for labellings known to be valid.
    /// Sums in a fixed order (unaries, then edges), so the result is reproducible.
    pub fn energy_unchecked(&self, labels: &[Label]) -> f64 {
        let mut e = 0.0;
        for (p, &a) in labels.iter().enumerate() {
            e += self.unary[self.unary_offsets[p] + a as usize];
        }
        for (k, edge) in self.edges.iter().enumerate() {
            e += self.pairwise(k, labels[edge.i as usize], labels[edge.j as usize]);
        }
        e
    }

    /// The number of joint labellings `Π_p L_p`, or `None` if it overflows `u128`.
    pub fn joint_label_space(&self) -> Option<u128> {
        self.label_counts
            .iter()
            .try_fold(1u128, |acc, &l| acc.checked_mul(l as u128))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain() -> PairwiseMrf {
        PairwiseMrf::new(
            vec![2, 3, 2],
            vec![0.0, 1.0, 2.0, 0.5, 0.0, 1.0, 3.0],
            vec![Edge::new(0, 1, 2.0), Edge::new(1, 2, 1.0)],
            PairwiseCost::Potts { lambda: 1.5 },
        )
        .unwrap()
    }

    #[test]
    fn energy_by_hand() {
        let m = chain();
        // U = 1.0 (site0=1) + 0.5 (site1=1) + 3.0 (site2=1); edges: (1,1) same → 0; (1,1) → 0.
        assert_eq!(m.energy(&[1, 1, 1]).unwrap(), 4.5);
        // U = 0 + 2 + 1 = 3; edge0: 0≠0? labels (0,0) → 0; edge1: (0,0) → 0.
        assert_eq!(m.energy(&[0, 0, 0]).unwrap(), 3.0);
        // U = 0 + 0 + 1; edge0 (0,2): 2·1.5; edge1 (2,0): 1·1.5.
        assert_eq!(m.energy(&[0, 2, 0]).unwrap(), 1.0 + 3.0 + 1.5);
    }

    #[test]
    fn local_energy_matches_energy_difference() {
        let m = chain();
        let x = [0u32, 2, 1];
        let mut y = x;
        y[1] = 1;
        let d = m.energy(&y).unwrap() - m.energy(&x).unwrap();
        let dl = m.local_energy(1, 1, &x) - m.local_energy(1, 2, &x);
        assert!((d - dl).abs() < 1e-12);
    }

    #[test]
    fn validation_errors() {
        let bad_label = chain().energy(&[0, 3, 0]);
        assert!(matches!(
            bad_label,
            Err(InferError::LabelOutOfRange { site: 1, .. })
        ));
        let self_loop = PairwiseMrf::uniform(
            2,
            2,
            vec![0.0; 4],
            vec![Edge::new(1, 1, 1.0)],
            PairwiseCost::Potts { lambda: 1.0 },
        );
        assert!(matches!(
            self_loop,
            Err(InferError::SelfLoop { edge: 0, site: 1 })
        ));
        let nan = PairwiseMrf::uniform(
            2,
            2,
            vec![0.0, f64::NAN, 0.0, 0.0],
            vec![],
            PairwiseCost::Potts { lambda: 1.0 },
        );
        assert!(matches!(nan, Err(InferError::NonFinite { .. })));
        let short_table = PairwiseMrf::uniform(
            2,
            2,
            vec![0.0; 4],
            vec![Edge::new(0, 1, 1.0)],
            PairwiseCost::PerEdge {
                offsets: vec![0, 3],
                values: vec![0.0; 3],
            },
        );
        assert!(matches!(short_table, Err(InferError::WrongLength { .. })));
    }

    #[test]
    fn per_edge_tables_are_oriented() {
        // Edge (0,1) with L0 = 2, L1 = 3: T[a][b] = 10a + b.
        let m = PairwiseMrf::new(
            vec![2, 3],
            vec![0.0; 5],
            vec![Edge::new(0, 1, 1.0)],
            PairwiseCost::PerEdge {
                offsets: vec![0, 6],
                values: vec![0.0, 1.0, 2.0, 10.0, 11.0, 12.0],
            },
        )
        .unwrap();
        assert_eq!(m.energy(&[1, 2]).unwrap(), 12.0);
        let n1 = m.neighbors(1)[0];
        assert_eq!(m.pairwise_from(&n1, 2, 1), 12.0);
    }
}
