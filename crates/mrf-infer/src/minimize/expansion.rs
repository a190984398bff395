//! α-expansion (Boykov, Veksler & Zabih 2001) and the binary-move engine it shares with α-β
//! swap.
//!
//! An expansion move for label α lets every site either keep its label or switch to α. With
//! `x_p = 0` for "keep" and `x_p = 1` for "switch", the move energy is a function of binary
//! variables,
//!
//! ```text
//! E(x) = Σ_p [ (1 − x_p) U_p(l_p) + x_p U_p(α) ]
//!      + Σ_{e=(i,j)} [ A (1−x_i)(1−x_j) + B (1−x_i) x_j + C x_i (1−x_j) + D x_i x_j ],
//! A = V_e(l_i, l_j),  B = V_e(l_i, α),  C = V_e(α, l_j),  D = V_e(α, α),
//! ```
//!
//! which a single minimum cut minimises exactly when every edge is submodular,
//! `B + C − A − D ≥ 0` (Kolmogorov & Zabih 2004). Sites already labelled α, and sites with
//! fewer than α + 1 labels, have one option only; their edges fold into the unary term of the
//! neighbour. Each remaining edge becomes
//!
//! ```text
//! E_e(x_i, x_j) = A + u_i x_i + u_j x_j + b (1 − x_i) x_j + c x_i (1 − x_j),
//! b = B − A,  c = C − D          (moved so that b, c ≥ 0 and b + c = K = B + C − A − D),
//! u_i = C − A − c,  u_j = B − A − b,
//! ```
//!
//! i.e. an arc `i → j` of capacity `b` (cut when `x_i = 0, x_j = 1`), an arc `j → i` of
//! capacity `c`, and two unary adjustments that end up in the terminal weights.
//!
//! # Non-submodular terms
//!
//! Under [`NonSubmodular::Truncate`] an edge with `K < 0` has its off-diagonal entries that
//! the *current* labelling does not use raised until `K = 0` (for expansion the current
//! labelling is `x = 0`, so `B` and `C` are each raised by `−K/2`; in a swap move the entry
//! the current labelling sits on is left alone and the other one takes the whole `−K`). This
//! is the truncation of Rother, Kumar, Kolmogorov & Blake (2005) in the direction that gives
//! a guarantee: the truncated move energy `E'` satisfies `E'(x) ≥ E(x)` for every `x` (we
//! only ever raised entries) and `E'(x⁰) = E(x⁰)` at the current labelling `x⁰` (we never
//! touched the entry it uses). The cut's labelling `x̂` minimises `E'`, so
//! `E(x̂) ≤ E'(x̂) ≤ E'(x⁰) = E(x⁰)`: the true energy cannot increase. Lowering `A` instead
//! would break `E'(x⁰) = E(x⁰)` and lose the bound. On top of that the engine recomputes the
//! true energy change of every proposed move from the model and applies the move only if it
//! strictly lowers the energy, which makes the guarantee hold whatever rounding does.
//!
//! Under [`NonSubmodular::Error`] the first edge with `K < −ε·(|A| + |B| + |C| + |D|)`
//! ([`SUBMODULARITY_TOLERANCE`] = ε) ends the move with [`InferError::NotSubmodular`], leaving
//! the labelling as it was. Violations within the tolerance are rounding in metric costs
//! (`λ + 2λ` is not always `3λ` in floating point) and are truncated as above.
//!
//! # Capacities
//!
//! Energies are `f64`. When every cost of the model is an integer and the largest possible
//! total capacity of a move graph fits, the moves run on integer capacities instead: `i32`
//! while `2·Σ_p max_a |U_p(a)| + 8·Σ_e |w_e| max |c_e|` stays below `2³¹`, `i64` below
//! `2⁵³` (beyond that, integer-valued `f64` values stop being exact). The check runs once
//! per sweep, over the model. Integer flows are exact, so the cut is the true minimum and
//! no float tolerance enters the flow. [`FlowCapacity`] forces a choice.

use std::fmt;

use crate::error::{InferError, Result};
use crate::maxflow::{Capacity, MaxFlow, NodeId, Segment};
use crate::model::{Label, PairwiseCost, PairwiseMrf};

use super::{MoveStep, NonSubmodular};

/// Relative tolerance ε of the submodularity test: an edge is reported as non-submodular only
/// if `B + C − A − D < −ε·(|A| + |B| + |C| + |D|)`.
pub const SUBMODULARITY_TOLERANCE: f64 = 1e-12;

/// Marks a site that is not a variable of the current move.
const INACTIVE: u32 = u32::MAX;

/// Capacity type of the move graphs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FlowCapacity {
    /// `i32` when every cost is an integer and the totals fit, else `i64` when they fit
    /// exactly, else `f64`.
    #[default]
    Auto,
    /// Always `f64`.
    Float,
    /// `i64` when every cost is an integer and the totals fit below `2⁵³`, else `f64`.
    Int64,
}

/// Parameters of [`Expansion`] and [`Swap`](super::Swap). Every combination is valid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MoveParams {
    /// What to do with non-submodular move terms.
    pub non_submodular: NonSubmodular,
    /// Capacity type of the move graphs.
    pub capacity: FlowCapacity,
}

impl MoveParams {
    /// Sets the non-submodular policy.
    pub fn non_submodular(mut self, policy: NonSubmodular) -> Self {
        self.non_submodular = policy;
        self
    }

    /// Sets the capacity type.
    pub fn capacity(mut self, capacity: FlowCapacity) -> Self {
        self.capacity = capacity;
        self
    }
}

/// What one move did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MoveReport {
    /// Sites whose label changed (0 if the move was rejected or found nothing better).
    pub changed: usize,
    /// True energy change of the applied move (≤ 0; 0 when nothing changed).
    pub delta: f64,
    /// Edges of the move graph whose terms were truncated (0 for an exact move).
    pub truncated: usize,
    /// Variables of the move (sites that had a choice).
    pub variables: usize,
}

// ---------------------------------------------------------------- pairwise terms

/// `V_e(a, b) = w_e · c(a, b)` with the cost family resolved at compile time. Every
/// implementation evaluates exactly the expression of [`PairwiseMrf::pairwise`], so the move
/// terms are bit-identical to the model's energy.
pub(super) trait PairTerms: Sync {
    fn v(&self, e: usize, w: f64, a: Label, b: Label) -> f64;
}

struct Potts {
    lambda: f64,
}

impl PairTerms for Potts {
    #[inline(always)]
    fn v(&self, _: usize, w: f64, a: Label, b: Label) -> f64 {
        w * if a == b { 0.0 } else { self.lambda }
    }
}

struct TruncLinear {
    lambda: f64,
    truncation: f64,
}

impl PairTerms for TruncLinear {
    #[inline(always)]
    fn v(&self, _: usize, w: f64, a: Label, b: Label) -> f64 {
        w * (self.lambda * (a.abs_diff(b) as f64).min(self.truncation))
    }
}

struct TruncQuadratic {
    lambda: f64,
    truncation: f64,
}

impl PairTerms for TruncQuadratic {
    #[inline(always)]
    fn v(&self, _: usize, w: f64, a: Label, b: Label) -> f64 {
        let d = a.abs_diff(b) as f64;
        w * (self.lambda * (d * d).min(self.truncation))
    }
}

struct Table<'a> {
    labels: usize,
    values: &'a [f64],
}

impl PairTerms for Table<'_> {
    #[inline(always)]
    fn v(&self, _: usize, w: f64, a: Label, b: Label) -> f64 {
        w * self.values[a as usize * self.labels + b as usize]
    }
}

struct PerEdge<'a> {
    offsets: &'a [usize],
    values: &'a [f64],
    /// `L_j` of each edge's second site.
    second_labels: Vec<u32>,
}

impl PairTerms for PerEdge<'_> {
    #[inline(always)]
    fn v(&self, e: usize, w: f64, a: Label, b: Label) -> f64 {
        let lj = self.second_labels[e] as usize;
        w * self.values[self.offsets[e] + a as usize * lj + b as usize]
    }
}

/// A computation generic over the pairwise cost family.
pub(super) trait WithTerms {
    type Out;
    fn run<T: PairTerms>(self, terms: &T) -> Self::Out;
}

/// Calls `job.run` with the cost family of `mrf`.
pub(super) fn with_terms<W: WithTerms>(mrf: &PairwiseMrf, job: W) -> W::Out {
    match mrf.cost() {
        &PairwiseCost::Potts { lambda } => job.run(&Potts { lambda }),
        &PairwiseCost::TruncatedLinear { lambda, truncation } => {
            job.run(&TruncLinear { lambda, truncation })
        }
        &PairwiseCost::TruncatedQuadratic { lambda, truncation } => {
            job.run(&TruncQuadratic { lambda, truncation })
        }
        PairwiseCost::Table { labels, values } => job.run(&Table {
            labels: *labels,
            values,
        }),
        PairwiseCost::PerEdge { offsets, values } => {
            let lc = mrf.label_counts();
            job.run(&PerEdge {
                offsets,
                values,
                second_labels: mrf.edges().iter().map(|e| lc[e.j as usize]).collect(),
            })
        }
    }
}

// ---------------------------------------------------------------- capacity choice

/// The capacity type a sweep runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum CapKind {
    F64,
    I32,
    I64,
}

/// Integer values above this are no longer all exact in `f64`.
const EXACT_INTEGER_LIMIT: f64 = 9_007_199_254_740_992.0; // 2^53

fn is_integer(v: f64) -> bool {
    v == v.trunc()
}

/// Whether every cost of `mrf` is an integer, and a bound on the total capacity of any move
/// graph: `2·Σ_p max_a |U_p(a)| + 8·Σ_e |w_e|·max_{a,b} |c_e(a, b)|`. A node's terminal
/// weight collects at most two unary values and, per incident edge, at most two pairwise
/// values (fold-in) or `|u| ≤ 2 max |V|`; an arc carries at most `K ≤ 4 max |V|`; the flow is
/// bounded by the terminal weights. Truncation raises entries by at most `|K|/2 ≤ 2 max |V|`,
/// which the factor 8 covers.
fn integrality(mrf: &PairwiseMrf) -> (bool, f64) {
    let mut integral = true;
    let mut unary_total = 0.0;
    for p in 0..mrf.num_sites() {
        let mut m = 0.0f64;
        for &u in mrf.unary(p) {
            integral &= is_integer(u);
            m = m.max(u.abs());
        }
        unary_total += m;
    }
    let labels = mrf.max_labels() as Label;
    let shared_max = |f: &dyn Fn(Label, Label) -> f64, integral: &mut bool, square: bool| {
        let mut m = 0.0f64;
        // Truncated costs depend on |a − b| only: a row suffices.
        let rows = if square { labels } else { 1 };
        for a in 0..rows {
            for b in 0..labels {
                let c = f(a, b);
                *integral &= is_integer(c);
                m = m.max(c.abs());
            }
        }
        m
    };
    let cost = mrf.cost();
    let shared = match cost {
        PairwiseCost::Potts { lambda } => {
            integral &= is_integer(*lambda);
            Some(lambda.abs())
        }
        PairwiseCost::TruncatedLinear { .. } | PairwiseCost::TruncatedQuadratic { .. } => {
            Some(shared_max(
                &|a, b| cost.shared_cost(a, b).unwrap_or(0.0),
                &mut integral,
                false,
            ))
        }
        PairwiseCost::Table { values, .. } => {
            let mut m = 0.0f64;
            for &v in values {
                integral &= is_integer(v);
                m = m.max(v.abs());
            }
            Some(m)
        }
        PairwiseCost::PerEdge { .. } => None,
    };
    let mut pair_total = 0.0;
    for (e, edge) in mrf.edges().iter().enumerate() {
        integral &= is_integer(edge.weight);
        let cmax = match (shared, cost) {
            (Some(m), _) => m,
            (None, PairwiseCost::PerEdge { offsets, values }) => {
                let mut m = 0.0f64;
                for &v in &values[offsets[e]..offsets[e + 1]] {
                    integral &= is_integer(v);
                    m = m.max(v.abs());
                }
                m
            }
            (None, _) => 0.0,
        };
        pair_total += edge.weight.abs() * cmax;
    }
    (integral, 2.0 * unary_total + 8.0 * pair_total)
}

/// The capacity type for moves on `mrf` under the requested policy.
pub(super) fn choose_capacity(mrf: &PairwiseMrf, requested: FlowCapacity) -> CapKind {
    if requested == FlowCapacity::Float {
        return CapKind::F64;
    }
    let (integral, bound) = integrality(mrf);
    if !integral || !(bound < EXACT_INTEGER_LIMIT) {
        CapKind::F64
    } else if requested == FlowCapacity::Auto && bound < i32::MAX as f64 {
        CapKind::I32
    } else {
        CapKind::I64
    }
}

// ---------------------------------------------------------------- the binary-move engine

/// How the engine finds the edges of a move.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum EdgeScan {
    /// Walk the whole edge list (most sites are variables: expansion).
    All,
    /// Walk the adjacency lists of the variables (few sites are variables: swap).
    FromVariables,
}

/// Reusable buffers and move graphs. One move: every variable site `p` chooses between
/// `choices[k][0]` (`x = 0`, the source side) and `choices[k][1]` (`x = 1`, the sink side).
/// Expansion and swap are the two ways of filling `choices`.
#[derive(Default)]
pub(super) struct Engine {
    g_f64: MaxFlow<f64>,
    g_i32: MaxFlow<i32>,
    g_i64: MaxFlow<i64>,
    /// `node_of[p]`: the variable index of site `p`, or [`INACTIVE`].
    node_of: Vec<u32>,
    /// Site of each variable.
    sites: Vec<u32>,
    /// The two labels of each variable.
    choices: Vec<[Label; 2]>,
    /// Terminal weight of each variable: cost of `x = 1` minus cost of `x = 0`.
    unary_delta: Vec<f64>,
    /// The cut's choice per variable.
    chosen: Vec<bool>,
    /// Variables whose label changes.
    changed: Vec<u32>,
}

impl fmt::Debug for Engine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Engine")
            .field("sites", &self.node_of.len())
            .finish_non_exhaustive()
    }
}

/// The violation of an edge under the move, and whether it counts as non-submodular.
#[inline]
fn violation(a: f64, b: f64, c: f64, d: f64) -> (f64, bool) {
    let k = b + c - a - d;
    let scale = a.abs() + b.abs() + c.abs() + d.abs();
    (k, k < -SUBMODULARITY_TOLERANCE * scale)
}

/// What the engine should do with the move's variables once they are registered.
pub(super) struct MoveSpec {
    pub kind: &'static str,
    pub label: Label,
    pub policy: NonSubmodular,
    pub scan: EdgeScan,
    pub capacity: CapKind,
}

impl Engine {
    /// Clears the variable list and sizes the site map for `n` sites.
    pub(super) fn begin(&mut self, n: usize) {
        if self.node_of.len() != n {
            self.node_of.clear();
            self.node_of.resize(n, INACTIVE);
        }
        self.sites.clear();
        self.choices.clear();
        self.unary_delta.clear();
    }

    /// Registers site `p` as a variable choosing between `l0` and `l1`; `unary` holds the
    /// site's unary costs.
    #[inline]
    pub(super) fn add_variable(&mut self, p: usize, l0: Label, l1: Label, unary: &[f64]) {
        self.node_of[p] = self.sites.len() as u32;
        self.sites.push(p as u32);
        self.choices.push([l0, l1]);
        self.unary_delta
            .push(unary[l1 as usize] - unary[l0 as usize]);
    }

    /// Builds, cuts and (if it lowers the true energy) applies the move on the registered
    /// variables. Always leaves the site map cleared.
    pub(super) fn solve(
        &mut self,
        mrf: &PairwiseMrf,
        labels: &mut [Label],
        spec: &MoveSpec,
    ) -> Result<MoveReport> {
        let result = if self.sites.is_empty() {
            Ok(MoveReport::default())
        } else {
            with_terms(
                mrf,
                SolveJob {
                    engine: self,
                    mrf,
                    labels,
                    spec,
                },
            )
        };
        for &p in &self.sites {
            self.node_of[p as usize] = INACTIVE;
        }
        result
    }
}

struct SolveJob<'a> {
    engine: &'a mut Engine,
    mrf: &'a PairwiseMrf,
    labels: &'a mut [Label],
    spec: &'a MoveSpec,
}

impl WithTerms for SolveJob<'_> {
    type Out = Result<MoveReport>;
    fn run<T: PairTerms>(self, terms: &T) -> Result<MoveReport> {
        let SolveJob {
            engine,
            mrf,
            labels,
            spec,
        } = self;
        // Split the borrows: the graph on one side, the buffers on the other.
        let Engine {
            g_f64,
            g_i32,
            g_i64,
            ..
        } = engine;
        let mut bufs = Buffers {
            node_of: &engine.node_of,
            sites: &engine.sites,
            choices: &engine.choices,
            unary_delta: &mut engine.unary_delta,
            chosen: &mut engine.chosen,
            changed: &mut engine.changed,
        };
        match spec.capacity {
            CapKind::F64 => bufs.solve(g_f64, terms, mrf, labels, spec),
            CapKind::I32 => bufs.solve(g_i32, terms, mrf, labels, spec),
            CapKind::I64 => bufs.solve(g_i64, terms, mrf, labels, spec),
        }
    }
}

struct Buffers<'a> {
    node_of: &'a [u32],
    sites: &'a [u32],
    choices: &'a [[Label; 2]],
    unary_delta: &'a mut Vec<f64>,
    chosen: &'a mut Vec<bool>,
    changed: &'a mut Vec<u32>,
}

impl Buffers<'_> {
    fn solve<C: Capacity, T: PairTerms>(
        &mut self,
        g: &mut MaxFlow<C>,
        terms: &T,
        mrf: &PairwiseMrf,
        labels: &mut [Label],
        spec: &MoveSpec,
    ) -> Result<MoveReport> {
        let n = self.sites.len();
        g.reset();
        let first: NodeId = g.add_nodes(n);
        let truncated = match spec.scan {
            EdgeScan::All => self.edges_all(g, first, terms, mrf, labels, spec)?,
            EdgeScan::FromVariables => {
                self.edges_from_variables(g, first, terms, mrf, labels, spec)?
            }
        };
        for (k, &d) in self.unary_delta.iter().enumerate() {
            // x = 1 (sink side) pays cap_source, x = 0 pays cap_sink.
            if d > 0.0 {
                g.add_tweights(first + k as u32, C::from_f64(d), C::ZERO);
            } else if d < 0.0 {
                g.add_tweights(first + k as u32, C::ZERO, C::from_f64(-d));
            }
        }
        g.maxflow();

        self.chosen.clear();
        self.changed.clear();
        for k in 0..n {
            let one = g.segment(first + k as u32) == Segment::Sink;
            self.chosen.push(one);
            if self.choices[k][one as usize] != labels[self.sites[k] as usize] {
                self.changed.push(k as u32);
            }
        }
        let mut report = MoveReport {
            truncated,
            variables: n,
            ..MoveReport::default()
        };
        if self.changed.is_empty() {
            return Ok(report);
        }
        let delta = self.true_delta(terms, mrf, labels);
        if delta < 0.0 {
            for &k in self.changed.iter() {
                let k = k as usize;
                labels[self.sites[k] as usize] = self.choices[k][self.chosen[k] as usize];
            }
            report.changed = self.changed.len();
            report.delta = delta;
        }
        Ok(report)
    }

    /// Adds the terms of edge `e` between variables `ki` (its `i` end) and `kj`, or reports
    /// it as non-submodular. Returns whether it was truncated.
    #[inline(always)]
    fn pair_term<C: Capacity, T: PairTerms>(
        &mut self,
        g: &mut MaxFlow<C>,
        first: NodeId,
        terms: &T,
        e: usize,
        w: f64,
        ki: usize,
        kj: usize,
        labels: &[Label],
        spec: &MoveSpec,
    ) -> Result<bool> {
        let [i0, i1] = self.choices[ki];
        let [j0, j1] = self.choices[kj];
        let a = terms.v(e, w, i0, j0);
        let mut b = terms.v(e, w, i0, j1);
        let mut c = terms.v(e, w, i1, j0);
        let d = terms.v(e, w, i1, j1);
        let (mut k, bad) = violation(a, b, c, d);
        let mut truncated = false;
        if k < 0.0 {
            if bad && spec.policy == NonSubmodular::Error {
                let (si, sj) = (self.sites[ki] as usize, self.sites[kj] as usize);
                return Err(InferError::NotSubmodular {
                    kind: spec.kind,
                    label: spec.label as usize,
                    edge: e,
                    i: si,
                    j: sj,
                    violation: k,
                });
            }
            // Raise the off-diagonal entries the current labelling does not sit on (see the
            // module docs): the move energy then bounds the true one from above and is exact
            // at the current labelling.
            let cur_i = labels[self.sites[ki] as usize] == i1 && i0 != i1;
            let cur_j = labels[self.sites[kj] as usize] == j1 && j0 != j1;
            match (cur_i, cur_j) {
                (false, true) => c -= k,
                (true, false) => b -= k,
                _ => {
                    let half = if is_integer(k) {
                        (k / 2.0).ceil()
                    } else {
                        k / 2.0
                    };
                    b -= half;
                    c -= k - half;
                }
            }
            k = 0.0;
            truncated = bad;
        }
        // b + c = K with b, c ≥ 0.
        let mut bb = b - a;
        let mut cc = c - d;
        if bb < 0.0 {
            cc = k;
            bb = 0.0;
        } else if cc < 0.0 {
            bb = k;
            cc = 0.0;
        }
        self.unary_delta[ki] += c - a - cc;
        self.unary_delta[kj] += b - a - bb;
        if bb > 0.0 || cc > 0.0 {
            g.add_edge(
                first + ki as u32,
                first + kj as u32,
                C::from_f64(bb),
                C::from_f64(cc),
            );
        }
        Ok(truncated)
    }

    fn edges_all<C: Capacity, T: PairTerms>(
        &mut self,
        g: &mut MaxFlow<C>,
        first: NodeId,
        terms: &T,
        mrf: &PairwiseMrf,
        labels: &[Label],
        spec: &MoveSpec,
    ) -> Result<usize> {
        let mut truncated = 0;
        for (e, edge) in mrf.edges().iter().enumerate() {
            let (i, j, w) = (edge.i as usize, edge.j as usize, edge.weight);
            let (ki, kj) = (self.node_of[i], self.node_of[j]);
            match (ki != INACTIVE, kj != INACTIVE) {
                (true, true) => {
                    truncated += self.pair_term(
                        g,
                        first,
                        terms,
                        e,
                        w,
                        ki as usize,
                        kj as usize,
                        labels,
                        spec,
                    )? as usize;
                }
                (true, false) => {
                    let [l0, l1] = self.choices[ki as usize];
                    let y = labels[j];
                    self.unary_delta[ki as usize] += terms.v(e, w, l1, y) - terms.v(e, w, l0, y);
                }
                (false, true) => {
                    let [l0, l1] = self.choices[kj as usize];
                    let y = labels[i];
                    self.unary_delta[kj as usize] += terms.v(e, w, y, l1) - terms.v(e, w, y, l0);
                }
                (false, false) => {}
            }
        }
        Ok(truncated)
    }

    fn edges_from_variables<C: Capacity, T: PairTerms>(
        &mut self,
        g: &mut MaxFlow<C>,
        first: NodeId,
        terms: &T,
        mrf: &PairwiseMrf,
        labels: &[Label],
        spec: &MoveSpec,
    ) -> Result<usize> {
        let mut truncated = 0;
        let edges = mrf.edges();
        for k in 0..self.sites.len() {
            let p = self.sites[k] as usize;
            for nb in mrf.neighbors(p) {
                let e = nb.edge as usize;
                let w = edges[e].weight;
                let q = nb.site as usize;
                let kq = self.node_of[q];
                if kq != INACTIVE {
                    // Both ends are variables: add the edge once, from its `i` end.
                    if nb.is_first {
                        truncated +=
                            self.pair_term(g, first, terms, e, w, k, kq as usize, labels, spec)?
                                as usize;
                    }
                } else {
                    let [l0, l1] = self.choices[k];
                    let y = labels[q];
                    self.unary_delta[k] += if nb.is_first {
                        terms.v(e, w, l1, y) - terms.v(e, w, l0, y)
                    } else {
                        terms.v(e, w, y, l1) - terms.v(e, w, y, l0)
                    };
                }
            }
        }
        Ok(truncated)
    }

    /// The new label of site `q` under the cut's choice.
    #[inline]
    fn new_label(&self, q: usize, labels: &[Label]) -> Label {
        let k = self.node_of[q];
        if k == INACTIVE {
            labels[q]
        } else {
            self.choices[k as usize][self.chosen[k as usize] as usize]
        }
    }

    /// `E(proposed) − E(current)`, from the model's terms on the changed sites and their
    /// edges (each edge counted once).
    fn true_delta<T: PairTerms>(&self, terms: &T, mrf: &PairwiseMrf, labels: &[Label]) -> f64 {
        let edges = mrf.edges();
        let mut unary = 0.0;
        let mut pair = 0.0;
        for &k in self.changed.iter() {
            let k = k as usize;
            let p = self.sites[k] as usize;
            let (old_p, new_p) = (labels[p], self.choices[k][self.chosen[k] as usize]);
            let u = mrf.unary(p);
            unary += u[new_p as usize] - u[old_p as usize];
            for nb in mrf.neighbors(p) {
                let q = nb.site as usize;
                let (old_q, new_q) = (labels[q], self.new_label(q, labels));
                // An edge between two changed sites is counted from its `i` end only.
                if new_q != old_q && !nb.is_first {
                    continue;
                }
                let e = nb.edge as usize;
                let w = edges[e].weight;
                pair += if nb.is_first {
                    terms.v(e, w, new_p, new_q) - terms.v(e, w, old_p, old_q)
                } else {
                    terms.v(e, w, new_q, new_p) - terms.v(e, w, old_q, old_p)
                };
            }
        }
        unary + pair
    }
}

// ---------------------------------------------------------------- α-expansion

/// α-expansion (Boykov, Veksler & Zabih 2001): one sweep is one expansion move per label, in
/// the order the driver gives. Each move is solved exactly by one minimum cut when it is
/// submodular (always, for metric costs with non-negative weights), and otherwise handled by
/// the [`NonSubmodular`] policy; a move is applied only if it strictly lowers the energy.
///
/// For metric pairwise costs with non-negative weights and non-negative unaries, a labelling
/// from which no expansion move lowers the energy is within `2c` of the optimum,
/// `E(x̂) ≤ 2c·E(x*)` with `c = max_{a≠b} c(a, b) / min_{a≠b} c(a, b)` (BVZ 2001, Thm. 6.1).
#[derive(Debug, Default)]
pub struct Expansion {
    params: MoveParams,
    engine: Engine,
}

impl Expansion {
    /// An expansion step with the given non-submodular policy and automatic capacities.
    pub fn new(policy: NonSubmodular) -> Self {
        Self::with_params(MoveParams::default().non_submodular(policy))
    }

    /// An expansion step with explicit parameters.
    pub fn with_params(params: MoveParams) -> Self {
        Self {
            params,
            engine: Engine::default(),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &MoveParams {
        &self.params
    }

    /// Performs one expansion move of label `alpha` on `labels` (a valid labelling of `mrf`).
    ///
    /// Checks the labelling and the model's capacity type first (O(model size)); a sweep does
    /// that once for all its moves.
    pub fn expand(
        &mut self,
        mrf: &PairwiseMrf,
        labels: &mut [Label],
        alpha: Label,
    ) -> Result<MoveReport> {
        mrf.check_labels(labels)?;
        if alpha as usize >= mrf.max_labels() {
            return Err(InferError::InvalidParameter {
                name: "alpha",
                reason: format!(
                    "label {alpha} but the model has {} labels",
                    mrf.max_labels()
                ),
            });
        }
        let capacity = choose_capacity(mrf, self.params.capacity);
        self.expand_with(mrf, labels, alpha, capacity)
    }

    fn expand_with(
        &mut self,
        mrf: &PairwiseMrf,
        labels: &mut [Label],
        alpha: Label,
        capacity: CapKind,
    ) -> Result<MoveReport> {
        let engine = &mut self.engine;
        engine.begin(mrf.num_sites());
        let counts = mrf.label_counts();
        let unary = mrf.unary_all();
        let offsets = mrf.unary_offsets();
        for (p, &x) in labels.iter().enumerate() {
            if x != alpha && alpha < counts[p] {
                engine.add_variable(p, x, alpha, &unary[offsets[p]..offsets[p + 1]]);
            }
        }
        engine.solve(
            mrf,
            labels,
            &MoveSpec {
                kind: "expansion",
                label: alpha,
                policy: self.params.non_submodular,
                scan: EdgeScan::All,
                capacity,
            },
        )
    }
}

impl MoveStep for Expansion {
    fn name(&self) -> &'static str {
        "expansion"
    }

    fn sweep(&mut self, mrf: &PairwiseMrf, labels: &mut [Label], order: &[Label]) -> Result<()> {
        let capacity = choose_capacity(mrf, self.params.capacity);
        for &alpha in order {
            if (alpha as usize) < mrf.max_labels() {
                self.expand_with(mrf, labels, alpha, capacity)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Edge;

    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn solver_is_send_and_sync() {
        assert_send_sync::<Expansion>();
    }

    #[test]
    fn capacity_choice_follows_integrality_and_size() {
        let edges = vec![Edge::new(0, 1, 2.0)];
        let int = PairwiseMrf::uniform(
            2,
            3,
            vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0],
            edges.clone(),
            PairwiseCost::TruncatedLinear {
                lambda: 3.0,
                truncation: 1.0,
            },
        )
        .unwrap();
        assert_eq!(choose_capacity(&int, FlowCapacity::Auto), CapKind::I32);
        assert_eq!(choose_capacity(&int, FlowCapacity::Int64), CapKind::I64);
        assert_eq!(choose_capacity(&int, FlowCapacity::Float), CapKind::F64);
        let frac = PairwiseMrf::uniform(
            2,
            3,
            vec![0.0, 1.5, 2.0, 3.0, 4.0, 5.0],
            edges.clone(),
            PairwiseCost::Potts { lambda: 1.0 },
        )
        .unwrap();
        assert_eq!(choose_capacity(&frac, FlowCapacity::Auto), CapKind::F64);
        // 2·(3e9 + 0) exceeds i32 but not 2^53.
        let big = PairwiseMrf::uniform(
            2,
            2,
            vec![0.0, 3e9, 0.0, 0.0],
            edges,
            PairwiseCost::Potts { lambda: 1.0 },
        )
        .unwrap();
        assert_eq!(choose_capacity(&big, FlowCapacity::Auto), CapKind::I64);
    }

    #[test]
    fn two_site_expansion_by_hand() {
        // Sites 0, 1 at label 0; α = 1. U_0 = (5, 0), U_1 = (0, 1), Potts λ = 2 on one edge.
        // Keep/keep 5, switch 0 only 0 + 0 + 2 = 2, both 1, switch 1 only 5 + 1 + 2 = 8.
        let mrf = PairwiseMrf::uniform(
            2,
            2,
            vec![5.0, 0.0, 0.0, 1.0],
            vec![Edge::new(0, 1, 1.0)],
            PairwiseCost::Potts { lambda: 2.0 },
        )
        .unwrap();
        for cap in [FlowCapacity::Auto, FlowCapacity::Float, FlowCapacity::Int64] {
            let mut x = vec![0, 0];
            let mut step = Expansion::with_params(MoveParams::default().capacity(cap));
            let r = step.expand(&mrf, &mut x, 1).unwrap();
            assert_eq!(x, vec![1, 1]);
            assert_eq!(r.delta, -4.0);
            assert_eq!(r.changed, 2);
        }
    }

    #[test]
    fn non_submodular_policies() {
        // Negative Potts weight: K = 2·w·λ < 0 for two sites that both can switch.
        let mrf = PairwiseMrf::uniform(
            2,
            2,
            vec![0.0, 0.5, 0.0, 0.5],
            vec![Edge::new(0, 1, -1.0)],
            PairwiseCost::Potts { lambda: 1.0 },
        )
        .unwrap();
        let mut x = vec![0, 0];
        let err = Expansion::new(NonSubmodular::Error)
            .expand(&mrf, &mut x, 1)
            .unwrap_err();
        assert!(matches!(
            err,
            InferError::NotSubmodular {
                kind: "expansion",
                label: 1,
                edge: 0,
                ..
            }
        ));
        assert_eq!(x, vec![0, 0]);
        // Truncated: the best labelling (0, 1) or (1, 0) has energy 0.5 − 1 = −0.5 < 0; the
        // truncated move may or may not find it, but it never goes up.
        let before = mrf.energy(&x).unwrap();
        let r = Expansion::new(NonSubmodular::Truncate)
            .expand(&mrf, &mut x, 1)
            .unwrap();
        assert_eq!(r.truncated, 1);
        assert!(mrf.energy(&x).unwrap() <= before);
    }
}
