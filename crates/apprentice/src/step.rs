//! One step's policy distribution as a pairwise MRF whose log-potentials are linear in a
//! parameter vector `w` (Eq. 3 in pairwise form, docs/design.md §3):
//!
//! ```text
//! score_w(x) = Σ_i [ F_i(x_i)·w[θ_i] + Σ_{(p, c) ∈ U_i} c(x_i)·w_p ] + Σ_{e=(i,j)} Σ_{(p, T) ∈ E_e} T(x_i, x_j)·w_p
//! P_w(x)     = exp(score_w(x)) / Z(w)
//! ```
//!
//! `x_i` is the action (label) of node `i`; `F_i(a) ∈ R^d` are the node's Q-features
//! (`Q_θᵗ(s_i, a) = θ·F_i(a)`, so `F = Φᵗ` of [`crate::LayeredMdp::feature_expectations`]),
//! read against the block `w[θ_i] = w[θ_off(i)..θ_off(i) + d]` (one shared block in the paper's
//! simplified parametrisation, one block per state in the general one of §4.4); `U_i` are extra
//! unary terms (the `i = j` part of the μ term); `E_e` are the edge's terms, one table per
//! parameter (`λ K` and `μ T K_{π′} Tᵀ`). Because `score_w(x)` is linear in `w`, `log P_w(x)` is
//! concave in `w` and its gradient is `s(x) − E_w[s]`, with `s(x) = ∂score_w(x)/∂w` the
//! sufficient statistics: this is the structure [`crate::likelihood`] exploits.
//!
//! Nothing here is specific to AL-MRF: the AMN (γ = 0) and logistic (γ = 0, λ = 0) models are
//! the same type with fewer terms, and the Proposition 1 test uses per-pair parameters.

use mrf_infer::{Edge, PairwiseCost, PairwiseMrf};

use crate::error::{ApprenticeError, Result};

/// A neighbour of a node in a [`StepMrf`]: the edge index, the other node, and whether this
/// node is the edge's first node (tables are indexed `[x_first · L_second + x_second]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepNeighbor {
    /// Edge index.
    pub edge: u32,
    /// The other node.
    pub other: u32,
    /// This node is the edge's first node.
    pub first: bool,
}

/// A pairwise MRF linear in its parameters (module docs). Built with [`StepMrfBuilder`].
#[derive(Debug, Clone, PartialEq)]
pub struct StepMrf {
    n_params: usize,
    dim: usize,
    label_offsets: Vec<usize>,
    features: Vec<f64>,
    theta_offset: Vec<u32>,
    uterm_offsets: Vec<usize>,
    uterm_param: Vec<u32>,
    uterm_values_off: Vec<usize>,
    uterm_values: Vec<f64>,
    edge_nodes: Vec<(u32, u32)>,
    eterm_offsets: Vec<usize>,
    eterm_param: Vec<u32>,
    eterm_values_off: Vec<usize>,
    eterm_values: Vec<f64>,
    adj_offsets: Vec<usize>,
    adj: Vec<StepNeighbor>,
}

/// An edge waiting in the builder: its nodes and its `(parameter, table)` terms.
type PendingEdge = (u32, u32, Vec<(u32, Vec<f64>)>);

/// Builder of a [`StepMrf`]: nodes first, then their unary terms and the edges, in any order.
#[derive(Debug, Clone)]
pub struct StepMrfBuilder {
    n_params: usize,
    dim: usize,
    labels: Vec<u32>,
    features: Vec<f64>,
    theta_offset: Vec<u32>,
    uterms: Vec<(u32, u32, Vec<f64>)>,
    edges: Vec<PendingEdge>,
}

impl StepMrfBuilder {
    /// A model over `n_params` parameters with `dim`-dimensional Q-features.
    pub fn new(n_params: usize, dim: usize) -> StepMrfBuilder {
        StepMrfBuilder {
            n_params,
            dim,
            labels: Vec::new(),
            features: Vec::new(),
            theta_offset: Vec::new(),
            uterms: Vec::new(),
            edges: Vec::new(),
        }
    }

    /// Adds a node with `n_labels` labels, its Q-features (`n_labels × dim`, label-major) read
    /// against `w[theta_offset..theta_offset + dim]`; returns its index.
    pub fn add_node(&mut self, n_labels: u32, features: &[f64], theta_offset: u32) -> u32 {
        self.labels.push(n_labels);
        self.features.extend_from_slice(features);
        self.theta_offset.push(theta_offset);
        (self.labels.len() - 1) as u32
    }

    /// Number of nodes added so far.
    pub fn num_nodes(&self) -> usize {
        self.labels.len()
    }

    /// Adds the unary term `values[x_node]·w[param]` (`values` has one entry per label).
    pub fn add_unary_term(&mut self, node: u32, param: u32, values: Vec<f64>) {
        self.uterms.push((node, param, values));
    }

    /// Adds the edge `(i, j)` with its terms `T_p(x_i, x_j)·w[p]`, each table `L_i × L_j`
    /// row-major.
    pub fn add_edge(&mut self, i: u32, j: u32, terms: Vec<(u32, Vec<f64>)>) {
        self.edges.push((i, j, terms));
    }

    /// Validates (label counts ≥ 1, feature and table sizes, indices, finiteness, no self-edge)
    /// and builds.
    pub fn build(self) -> Result<StepMrf> {
        let n = self.labels.len();
        let d = self.dim;
        let mut label_offsets = Vec::with_capacity(n + 1);
        label_offsets.push(0usize);
        for (i, &l) in self.labels.iter().enumerate() {
            if l == 0 {
                return Err(ApprenticeError::param(
                    "labels",
                    0,
                    format!("node {i} has no label"),
                ));
            }
            let last = label_offsets[i];
            label_offsets.push(last + l as usize);
        }
        let rows = label_offsets[n];
        if self.features.len() != rows * d {
            return Err(ApprenticeError::len(
                "Q-features (rows × dim)",
                rows * d,
                self.features.len(),
            ));
        }
        check_finite("Q-feature", &self.features)?;
        for (i, &off) in self.theta_offset.iter().enumerate() {
            if d > 0 && off as usize + d > self.n_params {
                return Err(ApprenticeError::range(
                    "θ block end",
                    off as usize + d,
                    self.n_params + 1,
                    format!("node {i}"),
                ));
            }
        }
        // Unary terms, grouped by node (stable: the order of addition within a node).
        let mut uterms = self.uterms;
        for (node, param, values) in &uterms {
            let node = *node as usize;
            if node >= n {
                return Err(ApprenticeError::range("node", node, n, "unary term"));
            }
            if *param as usize >= self.n_params {
                return Err(ApprenticeError::range(
                    "parameter",
                    *param as usize,
                    self.n_params,
                    format!("unary term of node {node}"),
                ));
            }
            if values.len() != self.labels[node] as usize {
                return Err(ApprenticeError::len(
                    format!("unary term values of node {node}"),
                    self.labels[node] as usize,
                    values.len(),
                ));
            }
            check_finite("unary term value", values)?;
        }
        uterms.sort_by_key(|t| t.0);
        let mut uterm_offsets = vec![0usize; n + 1];
        for t in &uterms {
            uterm_offsets[t.0 as usize + 1] += 1;
        }
        for i in 0..n {
            uterm_offsets[i + 1] += uterm_offsets[i];
        }
        let mut uterm_param = Vec::with_capacity(uterms.len());
        let mut uterm_values_off = Vec::with_capacity(uterms.len() + 1);
        let mut uterm_values = Vec::new();
        for (_, p, v) in uterms {
            uterm_param.push(p);
            uterm_values_off.push(uterm_values.len());
            uterm_values.extend_from_slice(&v);
        }
        uterm_values_off.push(uterm_values.len());
        // Edges.
        let mut edge_nodes = Vec::with_capacity(self.edges.len());
        let mut eterm_offsets = Vec::with_capacity(self.edges.len() + 1);
        eterm_offsets.push(0usize);
        let mut eterm_param = Vec::new();
        let mut eterm_values_off = Vec::new();
        let mut eterm_values = Vec::new();
        let mut degree = vec![0usize; n];
        for (e, (i, j, terms)) in self.edges.into_iter().enumerate() {
            let (iu, ju) = (i as usize, j as usize);
            if iu >= n || ju >= n {
                return Err(ApprenticeError::range(
                    "node",
                    iu.max(ju),
                    n,
                    format!("edge {e}"),
                ));
            }
            if iu == ju {
                return Err(ApprenticeError::param(
                    "edge",
                    e,
                    format!("self-edge at node {i}: put it in a unary term"),
                ));
            }
            let size = self.labels[iu] as usize * self.labels[ju] as usize;
            for (p, table) in terms {
                if p as usize >= self.n_params {
                    return Err(ApprenticeError::range(
                        "parameter",
                        p as usize,
                        self.n_params,
                        format!("edge {e}"),
                    ));
                }
                if table.len() != size {
                    return Err(ApprenticeError::len(
                        format!("table entries of edge {e} ({i}, {j})"),
                        size,
                        table.len(),
                    ));
                }
                check_finite("edge table entry", &table)?;
                eterm_param.push(p);
                eterm_values_off.push(eterm_values.len());
                eterm_values.extend_from_slice(&table);
            }
            eterm_offsets.push(eterm_param.len());
            edge_nodes.push((i, j));
            degree[iu] += 1;
            degree[ju] += 1;
        }
        eterm_values_off.push(eterm_values.len());
        let mut adj_offsets = vec![0usize; n + 1];
        for i in 0..n {
            adj_offsets[i + 1] = adj_offsets[i] + degree[i];
        }
        let mut fill = adj_offsets.clone();
        let mut adj = vec![
            StepNeighbor {
                edge: 0,
                other: 0,
                first: false
            };
            adj_offsets[n]
        ];
        for (e, &(i, j)) in edge_nodes.iter().enumerate() {
            adj[fill[i as usize]] = StepNeighbor {
                edge: e as u32,
                other: j,
                first: true,
            };
            fill[i as usize] += 1;
            adj[fill[j as usize]] = StepNeighbor {
                edge: e as u32,
                other: i,
                first: false,
            };
            fill[j as usize] += 1;
        }
        Ok(StepMrf {
            n_params: self.n_params,
            dim: d,
            label_offsets,
            features: self.features,
            theta_offset: self.theta_offset,
            uterm_offsets,
            uterm_param,
            uterm_values_off,
            uterm_values,
            edge_nodes,
            eterm_offsets,
            eterm_param,
            eterm_values_off,
            eterm_values,
            adj_offsets,
            adj,
        })
    }
}

fn check_finite(what: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(k) => Err(ApprenticeError::NonFinite {
            what,
            at: format!("entry {k}"),
            value: values[k],
        }),
        None => Ok(()),
    }
}

impl StepMrf {
    /// Number of parameters `w` is expected to have.
    pub fn num_params(&self) -> usize {
        self.n_params
    }

    /// Q-feature dimension `d`.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of nodes.
    pub fn num_nodes(&self) -> usize {
        self.label_offsets.len() - 1
    }

    /// Number of labels of node `i`.
    pub fn num_labels(&self, i: usize) -> usize {
        self.label_offsets[i + 1] - self.label_offsets[i]
    }

    /// Label counts of all nodes.
    pub fn label_counts(&self) -> Vec<u32> {
        self.label_offsets
            .windows(2)
            .map(|w| (w[1] - w[0]) as u32)
            .collect()
    }

    /// Number of edges.
    pub fn num_edges(&self) -> usize {
        self.edge_nodes.len()
    }

    /// The nodes `(i, j)` of edge `e`.
    pub fn edge(&self, e: usize) -> (u32, u32) {
        self.edge_nodes[e]
    }

    /// The neighbours of node `i`.
    pub fn neighbors(&self, i: usize) -> &[StepNeighbor] {
        &self.adj[self.adj_offsets[i]..self.adj_offsets[i + 1]]
    }

    /// The Q-features `F_i(a)` of node `i`, label `a`.
    pub fn features(&self, i: usize, a: usize) -> &[f64] {
        let r = self.label_offsets[i] + a;
        &self.features[r * self.dim..(r + 1) * self.dim]
    }

    /// The offset of node `i`'s θ block in `w`.
    pub fn theta_offset(&self, i: usize) -> usize {
        self.theta_offset[i] as usize
    }

    /// The extra unary terms of node `i`: `(parameter, values per label)`.
    pub fn unary_terms(&self, i: usize) -> impl Iterator<Item = (usize, &[f64])> + '_ {
        (self.uterm_offsets[i]..self.uterm_offsets[i + 1]).map(move |k| {
            (
                self.uterm_param[k] as usize,
                &self.uterm_values[self.uterm_values_off[k]..self.uterm_values_off[k + 1]],
            )
        })
    }

    /// The terms of edge `e`: `(parameter, L_i × L_j table)`.
    pub fn edge_terms(&self, e: usize) -> impl Iterator<Item = (usize, &[f64])> + '_ {
        (self.eterm_offsets[e]..self.eterm_offsets[e + 1]).map(move |k| {
            (
                self.eterm_param[k] as usize,
                &self.eterm_values[self.eterm_values_off[k]..self.eterm_values_off[k + 1]],
            )
        })
    }

    /// Checks that `w` has [`StepMrf::num_params`] finite entries.
    pub fn check_params(&self, w: &[f64]) -> Result<()> {
        if w.len() != self.n_params {
            return Err(ApprenticeError::len("parameters w", self.n_params, w.len()));
        }
        match w.iter().position(|v| !v.is_finite()) {
            Some(k) => Err(ApprenticeError::NonFinite {
                what: "parameter",
                at: format!("w[{k}]"),
                value: w[k],
            }),
            None => Ok(()),
        }
    }

    /// Checks that `x` labels every node with a valid label.
    pub fn check_labels(&self, x: &[u32]) -> Result<()> {
        if x.len() != self.num_nodes() {
            return Err(ApprenticeError::len("labels", self.num_nodes(), x.len()));
        }
        for (i, &a) in x.iter().enumerate() {
            if a as usize >= self.num_labels(i) {
                return Err(ApprenticeError::range(
                    "label",
                    a as usize,
                    self.num_labels(i),
                    format!("node {i}"),
                ));
            }
        }
        Ok(())
    }

    /// The unary scores `u_i(a)` of node `i` under `w`, written into `out` (one per label).
    pub fn unary_scores(&self, w: &[f64], i: usize, out: &mut [f64]) {
        let d = self.dim;
        let th = &w[self.theta_offset(i)..self.theta_offset(i) + d];
        let base = self.label_offsets[i];
        for (a, o) in out.iter_mut().enumerate() {
            let f = &self.features[(base + a) * d..(base + a + 1) * d];
            *o = f.iter().zip(th).map(|(x, y)| x * y).sum();
        }
        for (p, values) in self.unary_terms(i) {
            let wp = w[p];
            for (o, v) in out.iter_mut().zip(values) {
                *o += wp * v;
            }
        }
    }

    /// The combined table `p_e(a, b) = Σ_p w_p T_p(a, b)` of edge `e`, written into `out`
    /// (`L_i × L_j`).
    pub fn edge_scores(&self, w: &[f64], e: usize, out: &mut [f64]) {
        out.iter_mut().for_each(|o| *o = 0.0);
        for (p, table) in self.edge_terms(e) {
            let wp = w[p];
            for (o, v) in out.iter_mut().zip(table) {
                *o += wp * v;
            }
        }
    }

    /// `score_w(x)` (module docs). Inputs are not checked (see [`StepMrf::check_params`] and
    /// [`StepMrf::check_labels`]).
    pub fn score(&self, w: &[f64], x: &[u32]) -> f64 {
        let mut s = 0.0;
        let d = self.dim;
        for i in 0..self.num_nodes() {
            let a = x[i] as usize;
            let th = &w[self.theta_offset(i)..self.theta_offset(i) + d];
            s += self
                .features(i, a)
                .iter()
                .zip(th)
                .map(|(f, t)| f * t)
                .sum::<f64>();
            for (p, values) in self.unary_terms(i) {
                s += w[p] * values[a];
            }
        }
        for e in 0..self.num_edges() {
            let (i, j) = self.edge_nodes[e];
            let lj = self.num_labels(j as usize);
            let k = x[i as usize] as usize * lj + x[j as usize] as usize;
            for (p, table) in self.edge_terms(e) {
                s += w[p] * table[k];
            }
        }
        s
    }

    /// Adds `scale · s(x)` to `grad`, `s(x) = ∂score_w(x)/∂w` (the sufficient statistics).
    pub fn add_statistics(&self, x: &[u32], scale: f64, grad: &mut [f64]) {
        for i in 0..self.num_nodes() {
            self.add_label_statistics(i, x[i] as usize, scale, grad);
        }
        for e in 0..self.num_edges() {
            let (i, j) = self.edge_nodes[e];
            let lj = self.num_labels(j as usize);
            let k = x[i as usize] as usize * lj + x[j as usize] as usize;
            for (p, table) in self.edge_terms(e) {
                grad[p] += scale * table[k];
            }
        }
    }

    /// Adds `scale · ∂u_i(a)/∂w` to `grad` (node `i` at label `a`).
    pub fn add_label_statistics(&self, i: usize, a: usize, scale: f64, grad: &mut [f64]) {
        let off = self.theta_offset(i);
        for (g, f) in grad[off..off + self.dim]
            .iter_mut()
            .zip(self.features(i, a))
        {
            *g += scale * f;
        }
        for (p, values) in self.unary_terms(i) {
            grad[p] += scale * values[a];
        }
    }

    /// Adds `scale · Σ_a q(a) ∂u_i(a)/∂w` to `grad`, for a distribution `q` over node `i`'s
    /// labels.
    pub fn add_node_statistics(&self, i: usize, q: &[f64], scale: f64, grad: &mut [f64]) {
        for (a, &qa) in q.iter().enumerate() {
            if qa != 0.0 {
                self.add_label_statistics(i, a, scale * qa, grad);
            }
        }
    }

    /// Adds `scale · Σ_{a,b} q(a, b) ∂p_e(a, b)/∂w` to `grad`, for a joint distribution `q`
    /// over edge `e`'s label pairs (`L_i × L_j`, row-major).
    pub fn add_edge_statistics(&self, e: usize, q: &[f64], scale: f64, grad: &mut [f64]) {
        for (p, table) in self.edge_terms(e) {
            let v: f64 = table.iter().zip(q).map(|(t, x)| t * x).sum();
            grad[p] += scale * v;
        }
    }

    /// The connected components of the edge set: node lists, each sorted, in the order of
    /// their smallest node.
    pub fn components(&self) -> Vec<Vec<u32>> {
        let n = self.num_nodes();
        let mut comp = vec![u32::MAX; n];
        let mut out: Vec<Vec<u32>> = Vec::new();
        let mut stack = Vec::new();
        for s in 0..n {
            if comp[s] != u32::MAX {
                continue;
            }
            let c = out.len() as u32;
            let mut members = vec![s as u32];
            comp[s] = c;
            stack.push(s);
            while let Some(i) = stack.pop() {
                for nb in self.neighbors(i) {
                    let o = nb.other as usize;
                    if comp[o] == u32::MAX {
                        comp[o] = c;
                        members.push(o as u32);
                        stack.push(o);
                    }
                }
            }
            members.sort_unstable();
            out.push(members);
        }
        out
    }

    /// The same distribution as an [`mrf_infer::PairwiseMrf`] in energy form at temperature 1:
    /// unary costs `−u_i(a)`, per-edge tables `−p_e(a, b)`, so that `P ∝ exp(−E)`. What
    /// α-expansion minimises and Gibbs samples (Algorithm 2).
    pub fn to_pairwise_mrf(&self, w: &[f64]) -> Result<PairwiseMrf> {
        self.check_params(w)?;
        let n = self.num_nodes();
        let mut unary = vec![0.0; self.label_offsets[n]];
        for i in 0..n {
            let (a, b) = (self.label_offsets[i], self.label_offsets[i + 1]);
            self.unary_scores(w, i, &mut unary[a..b]);
        }
        unary.iter_mut().for_each(|u| *u = -*u);
        let mut offsets = Vec::with_capacity(self.num_edges() + 1);
        offsets.push(0usize);
        let mut values = Vec::new();
        let mut edges = Vec::with_capacity(self.num_edges());
        let mut buf = Vec::new();
        for e in 0..self.num_edges() {
            let (i, j) = self.edge_nodes[e];
            let size = self.num_labels(i as usize) * self.num_labels(j as usize);
            buf.resize(size, 0.0);
            self.edge_scores(w, e, &mut buf);
            values.extend(buf.iter().map(|v| -v));
            offsets.push(values.len());
            edges.push(Edge::new(i, j, 1.0));
        }
        Ok(PairwiseMrf::new(
            self.label_counts(),
            unary,
            edges,
            PairwiseCost::PerEdge { offsets, values },
        )?)
    }
}
