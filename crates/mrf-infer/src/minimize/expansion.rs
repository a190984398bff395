//! α-expansion (Boykov, Veksler & Zabih 2001) and the binary-move engine it shares with α-β
//! swap.
//!
//! An expansion move for label α lets every site either keep its label `l_p` or switch to
//! α. Each move is a binary problem; with `y_p = 1` for "switch" its energy is
//!
//! ```text
//! E(y) = Σ_p [ (1 − y_p) U_p(l_p) + y_p U_p(α) ]
//!      + Σ_{e=(i,j)} [ A (1−y_i)(1−y_j) + B (1−y_i) y_j + C y_i (1−y_j) + D y_i y_j ],
//! A = V_e(l_i, l_j),  B = V_e(l_i, α),  C = V_e(α, l_j),  D = V_e(α, α),
//! ```
//!
//! which one minimum cut minimises exactly when every edge is submodular,
//! `B + C − A − D ≥ 0` (Kolmogorov & Zabih 2004). Sites already labelled α, and sites with
//! fewer than α + 1 labels, have a single option; their edges fold into the unary term of
//! the neighbour.
//!
//! The engine is written for the general two-option move: every site chooses between
//! `o_p[0]` (source side, `x_p = 0`) and `o_p[1]` (sink side, `x_p = 1`), and an edge with
//! entries `a = V(o_i[0], o_j[0])`, `b = V(o_i[0], o_j[1])`, `c = V(o_i[1], o_j[0])`,
//! `d = V(o_i[1], o_j[1])` (so `K = b + c − a − d`) becomes
//!
//! ```text
//! E_e(x_i, x_j) = a + u_i x_i + u_j x_j + β (1 − x_i) x_j + γ x_i (1 − x_j),
//! β = b − a,  γ = c − d          (moved so that β, γ ≥ 0 and β + γ = K),
//! u_i = c − a − γ,  u_j = b − a − β,
//! ```
//!
//! an arc `i → j` of capacity β (cut when `x_i = 0, x_j = 1`), an arc `j → i` of capacity γ,
//! and two additions to the terminal weights. Expansion puts α on the source side,
//! `o_p = [α, l_p]`, as gco-v3 does: a site that the cut leaves in neither search tree (a tie)
//! goes to the source side and so switches to α. Flipping both variables of an edge swaps
//! `a ↔ d` and `b ↔ c`, so `K` is the same `B + C − A − D` as above. On the stereo instance
//! of the peer comparison this tie rule reaches a 0.2 % lower energy than keeping ties, at
//! the price of more sweeps of small gains.
//!
//! # Non-submodular terms
//!
//! Under [`NonSubmodular::Truncate`] an edge with `K < 0` has its off-diagonal entries that
//! the *current* labelling does not sit on raised until `K = 0`. For expansion the current
//! labelling is "keep everywhere", the `D`-corner in the graph's orientation, so `B` and `C`
//! are each raised by `−K/2` (rounded to integers on integer costs); in a swap move the
//! entry the current labelling sits on is left alone and the other off-diagonal one takes
//! the whole `−K`. This is the truncation of Rother, Kumar, Kolmogorov & Blake (2005) in the
//! direction that gives a guarantee: the truncated move energy `E'` satisfies `E'(x) ≥ E(x)`
//! for every `x` (entries were only raised) and `E'(x⁰) = E(x⁰)` at the current labelling
//! `x⁰` (the entry it uses is untouched). The cut's labelling `x̂` minimises `E'`, so
//! `E(x̂) ≤ E'(x̂) ≤ E'(x⁰) = E(x⁰)`: the true energy cannot increase. Lowering `A` instead
//! would break `E'(x⁰) = E(x⁰)` and lose the bound. On top of that the engine recomputes the
//! true energy change of every proposed move from the model and applies the move only if it
//! strictly lowers the energy, which makes the guarantee hold whatever rounding does.
//!
//! Under [`NonSubmodular::Error`] an edge with `K < −ε·(|A| + |B| + |C| + |D|)`
//! ([`SUBMODULARITY_TOLERANCE`] = ε) ends the move with [`InferError::NotSubmodular`],
//! leaving the labelling as it was: a move fails exactly when it is not submodular, naming
//! the first such edge in edge order for a fresh graph (a recycled graph names the first one
//! it re-examines). Violations within the
//! tolerance are rounding in metric costs (`λ + 2λ` is not always `3λ` in floating point) and
//! are truncated as above. Edges are tested one by one, so two parallel edges that are only
//! submodular together are reported.
//!
//! # Capacities
//!
//! Energies are `f64`. When every cost of the model is an integer and the largest possible
//! total capacity of a move graph, `2·Σ_p max_a |U_p(a)| + 16·Σ_e |w_e| max |c_e|`, stays
//! below `2³¹`, the moves run on `i32` capacities ([`FlowCapacity`] has the measurements);
//! the flows are then exact and the cut is the true minimum. The check runs once per sweep
//! (or once per run while recycled graphs are kept).

use std::fmt;

use crate::error::{InferError, Result};
use crate::maxflow::{Capacity, MaxFlow, NodeId, Segment};
use crate::model::{Edge, Label, PairwiseCost, PairwiseMrf};

use super::{MoveStep, NonSubmodular};

/// Relative tolerance ε of the submodularity test: an edge is reported as non-submodular only
/// if `B + C − A − D < −ε·(|A| + |B| + |C| + |D|)`.
pub const SUBMODULARITY_TOLERANCE: f64 = 1e-12;

/// Marks a site that is not a variable of the current move.
const INACTIVE: u32 = u32::MAX;

/// Capacity type of the move graphs.
///
/// Measured with cachegrind on the 256² 16-label Potts denoising run (8 MiB last-level
/// cache): `i32` executes 1.5 % more instructions than `f64` but has 15 % fewer last-level
/// misses (its graphs are smaller, and the solve is memory bound); `i64` executes 2 % more
/// than `f64` with the same misses. On integer costs whose totals stay below `2⁵³`, `f64`
/// arithmetic is exact as well, so `i64` buys nothing over it and `Auto` never picks it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FlowCapacity {
    /// `i32` when every cost is an integer and the totals fit, else `f64`.
    #[default]
    Auto,
    /// Always `f64`.
    Float,
    /// `i64` when every cost is an integer and the totals fit below `2⁵³`, else `f64`.
    Int64,
}

/// Parameters of [`Expansion`] and [`Swap`](super::Swap). Every combination is valid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MoveParams {
    /// What to do with non-submodular move terms.
    pub non_submodular: NonSubmodular,
    /// Capacity type of the move graphs.
    pub capacity: FlowCapacity,
    /// Most heap bytes an [`Expansion`] keeps in recycled move graphs (one per label);
    /// labels beyond it get a fresh graph per move. 0 turns recycling off. Swap does not
    /// recycle.
    pub recycle_budget: usize,
}

impl Default for MoveParams {
    fn default() -> Self {
        Self {
            non_submodular: NonSubmodular::default(),
            capacity: FlowCapacity::default(),
            recycle_budget: DEFAULT_RECYCLE_BUDGET,
        }
    }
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

    /// Sets the recycling memory budget in bytes (0: no recycling).
    pub fn recycle_budget(mut self, bytes: usize) -> Self {
        self.recycle_budget = bytes;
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

/// Whether every cost of `mrf` is an integer, and a bound `S` on every number a move graph
/// holds: `S = 2·Σ_p max_a |U_p(a)| + 16·Σ_e |w_e|·max_{a,b} |c_e(a, b)|`.
///
/// With `V = |w_e| max |c_e|`, an edge's entries are at most `V` in size, or `3V` after
/// truncation (which raises entries by at most `|K|/2 ≤ 2V`). Its arcs carry
/// `β + γ ≤ K ≤ 4V` (0 after truncation), and its additions to the two terminal weights are
/// each one of `d − a`, `d − b`, `c − a`, `b − a`, `d − c`, 0: at most `4V`. A node's terminal
/// weight adds two unary values. So the terminal weights and arc capacities together are at
/// most `2ΣU + 12ΣV`; a residual is at most a node's terminal weight plus its arcs, and the
/// flow at most the sum of the terminal weights. Recycled graphs change capacities between
/// solves, but every solve's numbers obey the same bound; the factor 16 leaves room.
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
    (integral, 2.0 * unary_total + 16.0 * pair_total)
}

/// Most edges a move graph takes: [`MaxFlow`] keeps arc ids below `2³¹ − 4`, two per edge.
const MAX_MOVE_EDGES: usize = (1 << 30) - 3;

/// A model whose move graphs do not fit [`MaxFlow`]'s `u32` arc ids is an error, not a panic.
pub(super) fn check_size(mrf: &PairwiseMrf) -> Result<()> {
    if mrf.edges().len() > MAX_MOVE_EDGES {
        return Err(InferError::TooLarge {
            reason: format!(
                "{} edges; a move graph holds at most {MAX_MOVE_EDGES}",
                mrf.edges().len()
            ),
        });
    }
    Ok(())
}

/// The capacity type for moves on `mrf` under the requested policy.
pub(super) fn choose_capacity(mrf: &PairwiseMrf, requested: FlowCapacity) -> CapKind {
    if requested == FlowCapacity::Float {
        return CapKind::F64;
    }
    let (integral, bound) = integrality(mrf);
    match requested {
        FlowCapacity::Auto if integral && bound < i32::MAX as f64 => CapKind::I32,
        FlowCapacity::Int64 if integral && bound < EXACT_INTEGER_LIMIT => CapKind::I64,
        _ => CapKind::F64,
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

/// The terms of one edge of a binary move, ready for the graph: an arc `i → j` of capacity
/// `arc` (paid when `x_i = 0, x_j = 1`), an arc `j → i` of capacity `rev`, and the additions
/// `ui`, `uj` to the two ends' terminal weights (cost of `x = 1` over `x = 0`); the constant
/// `A` is dropped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct EdgeTerms {
    pub arc: f64,
    pub rev: f64,
    pub ui: f64,
    pub uj: f64,
    /// The edge was non-submodular beyond the tolerance and has been truncated.
    pub truncated: bool,
}

/// Decomposes edge `e` (weight `w`) between a site choosing among `ci` and one choosing
/// among `cj` (see the module docs); `cur_i` / `cur_j` say whether the site currently sits on
/// its second option. A site with a single option (`c[0] == c[1]`) folds the edge into the
/// other end's terminal weight. Returns `Err(B + C − A − D)` for a non-submodular edge under
/// [`NonSubmodular::Error`].
#[inline(always)]
pub(super) fn decompose<T: PairTerms>(
    terms: &T,
    e: usize,
    w: f64,
    [i0, i1]: [Label; 2],
    [j0, j1]: [Label; 2],
    cur_i: bool,
    cur_j: bool,
    policy: NonSubmodular,
) -> std::result::Result<EdgeTerms, f64> {
    let fold = |ui, uj| EdgeTerms {
        arc: 0.0,
        rev: 0.0,
        ui,
        uj,
        truncated: false,
    };
    if i0 == i1 {
        if j0 == j1 {
            return Ok(fold(0.0, 0.0));
        }
        return Ok(fold(0.0, terms.v(e, w, i0, j1) - terms.v(e, w, i0, j0)));
    }
    if j0 == j1 {
        return Ok(fold(terms.v(e, w, i1, j0) - terms.v(e, w, i0, j0), 0.0));
    }
    let a = terms.v(e, w, i0, j0);
    let mut b = terms.v(e, w, i0, j1);
    let mut c = terms.v(e, w, i1, j0);
    let d = terms.v(e, w, i1, j1);
    let (mut k, bad) = violation(a, b, c, d);
    if k < 0.0 {
        if bad && policy == NonSubmodular::Error {
            return Err(k);
        }
        // Raise the off-diagonal entries the current labelling does not sit on (see the
        // module docs): the move energy then bounds the true one from above and is exact at
        // the current labelling. Integer costs stay integers.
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
    }
    // b + c = K with b, c ≥ 0.
    let mut arc = b - a;
    let mut rev = c - d;
    if arc < 0.0 {
        rev = k;
        arc = 0.0;
    } else if rev < 0.0 {
        arc = k;
        rev = 0.0;
    }
    Ok(EdgeTerms {
        arc,
        rev,
        ui: c - a - rev,
        uj: b - a - arc,
        truncated: bad,
    })
}

/// Conversion of move terms to capacities. The terms are exact integers whenever an integer
/// type is in use ([`choose_capacity`]), so a plain cast is exact and avoids the rounding call.
pub(super) trait ExactCapacity: Capacity {
    fn exact(x: f64) -> Self;
}

impl ExactCapacity for f64 {
    #[inline(always)]
    fn exact(x: f64) -> Self {
        x
    }
}

impl ExactCapacity for i32 {
    #[inline(always)]
    fn exact(x: f64) -> Self {
        x as i32
    }
}

impl ExactCapacity for i64 {
    #[inline(always)]
    fn exact(x: f64) -> Self {
        x as i64
    }
}

/// What the engine should do with the move's variables once they are registered.
pub(super) struct MoveSpec {
    pub kind: &'static str,
    pub label: Label,
    pub policy: NonSubmodular,
    pub scan: EdgeScan,
    pub capacity: CapKind,
}

impl MoveSpec {
    fn error(&self, edge: usize, i: usize, j: usize, violation: f64) -> InferError {
        InferError::NotSubmodular {
            kind: self.kind,
            label: self.label as usize,
            edge,
            i,
            j,
            violation,
        }
    }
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
    fn solve<C: ExactCapacity, T: PairTerms>(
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
                g.add_tweights(first + k as u32, C::exact(d), C::ZERO);
            } else if d < 0.0 {
                g.add_tweights(first + k as u32, C::ZERO, C::exact(-d));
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
    fn pair_term<C: ExactCapacity, T: PairTerms>(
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
        let (ci, cj) = (self.choices[ki], self.choices[kj]);
        let (si, sj) = (self.sites[ki] as usize, self.sites[kj] as usize);
        let t = decompose(
            terms,
            e,
            w,
            ci,
            cj,
            labels[si] == ci[1],
            labels[sj] == cj[1],
            spec.policy,
        )
        .map_err(|violation| spec.error(e, si, sj, violation))?;
        self.unary_delta[ki] += t.ui;
        self.unary_delta[kj] += t.uj;
        if t.arc > 0.0 || t.rev > 0.0 {
            g.add_edge(
                first + ki as u32,
                first + kj as u32,
                C::exact(t.arc),
                C::exact(t.rev),
            );
        }
        Ok(t.truncated)
    }

    fn edges_all<C: ExactCapacity, T: PairTerms>(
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

    fn edges_from_variables<C: ExactCapacity, T: PairTerms>(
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

// ---------------------------------------------------------------- recycled expansion graphs

/// A kept graph is repaired in one pass over all edges, rather than around each changed
/// site, once more than `1/GLOBAL_REPAIR` of the sites changed: the local repair costs about
/// four edge decompositions per edge of a changed site, the global pass one per edge.
const GLOBAL_REPAIR: usize = 4;

/// `synced` value of a label without a kept graph.
const NEVER: u64 = u64::MAX;

/// The model the kept graphs were built for (compared by value at every sweep, so a model
/// that merely lives at the same address as an earlier one is never mistaken for it).
#[derive(Debug, Clone, PartialEq)]
struct ModelCopy {
    counts: Vec<u32>,
    edges: Vec<Edge>,
    cost: PairwiseCost,
    kind: CapKind,
}

/// The kept graph of each label, for the sweep's capacity type.
enum Slots {
    F64(Vec<Option<MaxFlow<f64>>>),
    I32(Vec<Option<MaxFlow<i32>>>),
    I64(Vec<Option<MaxFlow<i64>>>),
}

impl Default for Slots {
    fn default() -> Self {
        Slots::F64(Vec::new())
    }
}

/// Flow recycling across sweeps (Alahari, Kohli & Torr 2008): the expansion graph of every
/// label is kept after its move, over *all* sites (a site with a single option is a node
/// with zero terms) and all edges (edge `e` is arc pair `2e`), so that the next move of the
/// same label only changes the terms of sites whose label changed in between and re-solves
/// from the previous flow and search trees ([`MaxFlow::maxflow_reuse`]). A label whose
/// sites did not change at all since its last move is skipped: its move is the same problem,
/// and it found nothing then.
#[derive(Default)]
struct Recycler {
    model: Option<ModelCopy>,
    /// The unary costs label-major, `unary_t[a·N + p] = U_p(a)` (0 for `a ≥ L_p`): a move
    /// reads `U_p(α)` for every site, which is sequential in this layout.
    unary_t: Vec<f64>,
    slots: Slots,
    /// Per label: the move time its graph reflects.
    synced: Vec<u64>,
    /// Per site: the move time of its last label change.
    stamps: Vec<u64>,
    /// The next move's time.
    time: u64,
    /// The labelling the stamps describe.
    snapshot: Vec<Label>,
    /// Heap bytes of the kept graphs.
    bytes: usize,
    /// Bytes of one graph (all have the same shape), 0 before the first.
    graph_bytes: usize,
    /// Per site: the move time at which it was last queued in `affected`.
    visit: Vec<u64>,
    /// Sites whose label changed since the current label's graph was synced.
    sources: Vec<u32>,
    affected: Vec<u32>,
    changed: Vec<u32>,
    to_alpha: Vec<bool>,
    /// Terminal weights during a fresh build.
    delta: Vec<f64>,
}

impl Recycler {
    /// Validates the kept state against `mrf` and `labels` and returns the capacity type.
    fn prepare(&mut self, mrf: &PairwiseMrf, labels: &[Label], requested: FlowCapacity) -> CapKind {
        let same = self.model.as_ref().is_some_and(|m| {
            m.counts == mrf.label_counts()
                && m.edges == mrf.edges()
                && m.cost == *mrf.cost()
                && same_unary(&self.unary_t, mrf)
        });
        if !same {
            let kind = choose_capacity(mrf, requested);
            let (n, l) = (mrf.num_sites(), mrf.max_labels());
            self.model = Some(ModelCopy {
                counts: mrf.label_counts().to_vec(),
                edges: mrf.edges().to_vec(),
                cost: mrf.cost().clone(),
                kind,
            });
            self.slots = match kind {
                CapKind::F64 => Slots::F64((0..l).map(|_| None).collect()),
                CapKind::I32 => Slots::I32((0..l).map(|_| None).collect()),
                CapKind::I64 => Slots::I64((0..l).map(|_| None).collect()),
            };
            self.unary_t = transpose_unary(mrf);
            self.synced = vec![NEVER; l];
            self.stamps = vec![0; n];
            self.visit = vec![0; n];
            self.to_alpha = vec![false; n];
            self.time = 1;
            self.snapshot = labels.to_vec();
            self.bytes = 0;
            self.graph_bytes = 0;
            return kind;
        }
        // Labels changed outside the sweeps (by the caller or the driver) count as changes.
        for (p, (&x, old)) in labels.iter().zip(self.snapshot.iter_mut()).enumerate() {
            if x != *old {
                *old = x;
                self.stamps[p] = self.time;
            }
        }
        self.time += 1;
        self.model.as_ref().map_or(CapKind::F64, |m| m.kind)
    }

    /// Forgets the graph of `alpha` (after an error left it half updated).
    fn drop_graph<C: Capacity>(&mut self, slot: &mut Option<MaxFlow<C>>, alpha: Label) {
        if slot.take().is_some() {
            self.bytes -= self.graph_bytes;
        }
        self.synced[alpha as usize] = NEVER;
    }
}

/// Sites per block of the blocked transposition: one cache line of `f64`s per label row.
const BLOCK: usize = 8;

/// The unary costs label-major (see [`Recycler::unary_t`]).
fn transpose_unary(mrf: &PairwiseMrf) -> Vec<f64> {
    let (n, l) = (mrf.num_sites(), mrf.max_labels());
    let mut t = vec![0.0; n * l];
    for start in (0..n).step_by(BLOCK) {
        for p in start..(start + BLOCK).min(n) {
            for (a, &u) in mrf.unary(p).iter().enumerate() {
                t[a * n + p] = u;
            }
        }
    }
    t
}

/// Whether `t` is the label-major copy of the model's unary costs.
fn same_unary(t: &[f64], mrf: &PairwiseMrf) -> bool {
    let (n, l) = (mrf.num_sites(), mrf.max_labels());
    if t.len() != n * l {
        return false;
    }
    (0..n).step_by(BLOCK).all(|start| {
        (start..(start + BLOCK).min(n)).all(|p| {
            mrf.unary(p)
                .iter()
                .enumerate()
                .all(|(a, &u)| t[a * n + p] == u)
        })
    })
}

/// The two options of site `p` in the expansion move of `alpha`.
#[inline(always)]
fn options(labels: &[Label], counts: &[u32], p: usize, alpha: Label) -> [Label; 2] {
    let x = labels[p];
    if alpha < counts[p] {
        [alpha, x]
    } else {
        [x, x]
    }
}

struct SweepJob<'a> {
    rec: &'a mut Recycler,
    engine: &'a mut Engine,
    params: &'a MoveParams,
    mrf: &'a PairwiseMrf,
    labels: &'a mut [Label],
    order: &'a [Label],
}

impl WithTerms for SweepJob<'_> {
    type Out = Result<()>;
    fn run<T: PairTerms>(self, terms: &T) -> Result<()> {
        let SweepJob {
            rec,
            engine,
            params,
            mrf,
            labels,
            order,
        } = self;
        let mut slots = std::mem::take(&mut rec.slots);
        let result = match &mut slots {
            Slots::F64(s) => sweep_recycled(rec, s, engine, params, terms, mrf, labels, order),
            Slots::I32(s) => sweep_recycled(rec, s, engine, params, terms, mrf, labels, order),
            Slots::I64(s) => sweep_recycled(rec, s, engine, params, terms, mrf, labels, order),
        };
        rec.slots = slots;
        result
    }
}

fn sweep_recycled<C: ExactCapacity, T: PairTerms>(
    rec: &mut Recycler,
    slots: &mut [Option<MaxFlow<C>>],
    engine: &mut Engine,
    params: &MoveParams,
    terms: &T,
    mrf: &PairwiseMrf,
    labels: &mut [Label],
    order: &[Label],
) -> Result<()> {
    let kind = rec.model.as_ref().map_or(CapKind::F64, |m| m.kind);
    let unary_t = std::mem::take(&mut rec.unary_t);
    let result = sweep_labels(
        rec, slots, engine, params, terms, mrf, labels, order, kind, &unary_t,
    );
    rec.unary_t = unary_t;
    result
}

fn sweep_labels<C: ExactCapacity, T: PairTerms>(
    rec: &mut Recycler,
    slots: &mut [Option<MaxFlow<C>>],
    engine: &mut Engine,
    params: &MoveParams,
    terms: &T,
    mrf: &PairwiseMrf,
    labels: &mut [Label],
    order: &[Label],
    kind: CapKind,
    unary_t: &[f64],
) -> Result<()> {
    for &alpha in order {
        let a = alpha as usize;
        if a >= slots.len() {
            continue;
        }
        let t = rec.time;
        rec.time += 1;
        let keep = slots[a].is_some()
            || rec.graph_bytes == 0
            || rec.bytes + rec.graph_bytes <= params.recycle_budget;
        if !keep {
            // Over the memory budget: a fresh move on the variables only.
            let report = expand_sparse(engine, params, mrf, labels, alpha, kind)?;
            if report.changed > 0 {
                for (p, &x) in labels.iter().enumerate() {
                    if x != rec.snapshot[p] {
                        rec.snapshot[p] = x;
                        rec.stamps[p] = t;
                    }
                }
            }
            continue;
        }
        recycled_move(
            rec,
            &mut slots[a],
            params,
            terms,
            mrf,
            labels,
            alpha,
            t,
            unary_t,
        )?;
    }
    Ok(())
}

/// One expansion move of `alpha` on its kept graph (built now if there is none).
fn recycled_move<C: ExactCapacity, T: PairTerms>(
    rec: &mut Recycler,
    slot: &mut Option<MaxFlow<C>>,
    params: &MoveParams,
    terms: &T,
    mrf: &PairwiseMrf,
    labels: &mut [Label],
    alpha: Label,
    t: u64,
    unary_t: &[f64],
) -> Result<MoveReport> {
    let n = mrf.num_sites();
    let counts = mrf.label_counts();
    let edges = mrf.edges();
    let policy = params.non_submodular;
    let spec_error = |e: usize, violation: f64| InferError::NotSubmodular {
        kind: "expansion",
        label: alpha as usize,
        edge: e,
        i: edges[e].i as usize,
        j: edges[e].j as usize,
        violation,
    };
    let unary_gap = |p: usize, [l0, l1]: [Label; 2]| {
        unary_t[l1 as usize * n + p] - unary_t[l0 as usize * n + p]
    };
    let variables = (0..n)
        .filter(|&p| labels[p] != alpha && alpha < counts[p])
        .count();
    if variables == 0 {
        // Nothing can switch; a kept graph stays as it is, with its changes still pending.
        return Ok(MoveReport::default());
    }
    let mut truncated = 0;
    if let Some(g) = slot.as_mut() {
        let since = rec.synced[alpha as usize];
        rec.sources.clear();
        rec.sources
            .extend((0..n as u32).filter(|&p| rec.stamps[p as usize] >= since));
        if rec.sources.is_empty() {
            // The same problem as last time, which found nothing.
            rec.synced[alpha as usize] = t;
            return Ok(MoveReport::default());
        }
        if rec.sources.len() * GLOBAL_REPAIR > n {
            // Many sites changed: one pass over the edge list recomputes every terminal
            // weight, and the arcs of edges with a changed end are updated on the way.
            for &p in &rec.sources {
                rec.visit[p as usize] = t;
            }
            rec.delta.clear();
            rec.delta
                .extend((0..n).map(|p| unary_gap(p, options(labels, counts, p, alpha))));
            for (e, edge) in edges.iter().enumerate() {
                let (i, j) = (edge.i as usize, edge.j as usize);
                let te = match decompose(
                    terms,
                    e,
                    edge.weight,
                    options(labels, counts, i, alpha),
                    options(labels, counts, j, alpha),
                    true,
                    true,
                    policy,
                ) {
                    Ok(te) => te,
                    Err(v) => {
                        rec.drop_graph(slot, alpha);
                        return Err(spec_error(e, v));
                    }
                };
                rec.delta[i] += te.ui;
                rec.delta[j] += te.uj;
                if rec.visit[i] == t || rec.visit[j] == t {
                    truncated += te.truncated as usize;
                    g.set_edge_capacity(2 * e as u32, C::exact(te.arc), C::exact(te.rev));
                }
            }
            // A terminal weight can only have changed at a changed site or a neighbour of one.
            for &p in &rec.sources {
                for nb in mrf.neighbors(p as usize) {
                    rec.visit[nb.site as usize] = t;
                }
            }
            for (q, &d) in rec.delta.iter().enumerate() {
                if rec.visit[q] == t {
                    if d > 0.0 {
                        g.set_tweights(q as u32, C::exact(d), C::ZERO);
                    } else {
                        g.set_tweights(q as u32, C::ZERO, C::exact(-d));
                    }
                }
            }
            g.maxflow_reuse();
        } else {
            // Re-decompose the edges around every changed site, then the terminal weights of
            // both ends, and re-solve from the previous flow.
            rec.affected.clear();
            for k in 0..rec.sources.len() {
                let p = rec.sources[k] as usize;
                for nb in mrf.neighbors(p) {
                    let e = nb.edge as usize;
                    let (i, j) = (edges[e].i as usize, edges[e].j as usize);
                    let te = match decompose(
                        terms,
                        e,
                        edges[e].weight,
                        options(labels, counts, i, alpha),
                        options(labels, counts, j, alpha),
                        true,
                        true,
                        policy,
                    ) {
                        Ok(te) => te,
                        Err(v) => {
                            rec.drop_graph(slot, alpha);
                            return Err(spec_error(e, v));
                        }
                    };
                    truncated += te.truncated as usize;
                    g.set_edge_capacity(2 * e as u32, C::exact(te.arc), C::exact(te.rev));
                    let q = nb.site as usize;
                    if rec.visit[q] != t {
                        rec.visit[q] = t;
                        rec.affected.push(q as u32);
                    }
                }
                if rec.visit[p] != t {
                    rec.visit[p] = t;
                    rec.affected.push(p as u32);
                }
            }
            for k in 0..rec.affected.len() {
                let q = rec.affected[k] as usize;
                let oq = options(labels, counts, q, alpha);
                let mut d = unary_gap(q, oq);
                for nb in mrf.neighbors(q) {
                    let e = nb.edge as usize;
                    let other = options(labels, counts, nb.site as usize, alpha);
                    let (oi, oj) = if nb.is_first {
                        (oq, other)
                    } else {
                        (other, oq)
                    };
                    // Every edge was checked for submodularity above or when last built, so
                    // this cannot fail; if it did, the half-updated graph must go.
                    let te = match decompose(terms, e, edges[e].weight, oi, oj, true, true, policy)
                    {
                        Ok(te) => te,
                        Err(v) => {
                            rec.drop_graph(slot, alpha);
                            return Err(spec_error(e, v));
                        }
                    };
                    d += if nb.is_first { te.ui } else { te.uj };
                }
                if d > 0.0 {
                    g.set_tweights(q as u32, C::exact(d), C::ZERO);
                } else {
                    g.set_tweights(q as u32, C::ZERO, C::exact(-d));
                }
            }
            g.maxflow_reuse();
        }
    } else {
        let mut g = MaxFlow::<C>::with_capacity(n, edges.len());
        truncated = build_dense(
            &mut g,
            &mut rec.delta,
            terms,
            mrf,
            labels,
            alpha,
            unary_t,
            policy,
        )
        .map_err(|(e, v)| spec_error(e, v))?;
        g.maxflow();
        rec.graph_bytes = rec.graph_bytes.max(g.heap_bytes());
        rec.bytes += rec.graph_bytes;
        *slot = Some(g);
    }
    rec.synced[alpha as usize] = t;
    let g = slot.as_ref().expect("the graph was just built or updated");

    // The cut's proposal: sites with two options on the sink side switch to α.
    rec.changed.clear();
    for p in 0..n {
        if labels[p] != alpha && alpha < counts[p] && g.segment(p as u32) == Segment::Source {
            rec.changed.push(p as u32);
            rec.to_alpha[p] = true;
        }
    }
    let mut report = MoveReport {
        variables,
        truncated,
        ..MoveReport::default()
    };
    if !rec.changed.is_empty() {
        let delta = expansion_delta(
            terms,
            mrf,
            unary_t,
            labels,
            alpha,
            &rec.changed,
            &rec.to_alpha,
        );
        if delta < 0.0 {
            for &p in &rec.changed {
                let p = p as usize;
                labels[p] = alpha;
                rec.snapshot[p] = alpha;
                rec.stamps[p] = t;
            }
            report.changed = rec.changed.len();
            report.delta = delta;
        }
        for &p in &rec.changed {
            rec.to_alpha[p as usize] = false;
        }
    }
    // Over the budget, the graph is not kept.
    if rec.bytes > params.recycle_budget {
        rec.drop_graph(slot, alpha);
    }
    Ok(report)
}

/// Builds the expansion graph of `alpha` over all sites and edges (edge `e` is arc pair
/// `2e`) into the empty graph `g`. Returns the number of truncated edges, or the first
/// non-submodular edge and its violation under [`NonSubmodular::Error`].
fn build_dense<C: ExactCapacity, T: PairTerms>(
    g: &mut MaxFlow<C>,
    delta: &mut Vec<f64>,
    terms: &T,
    mrf: &PairwiseMrf,
    labels: &[Label],
    alpha: Label,
    unary_t: &[f64],
    policy: NonSubmodular,
) -> std::result::Result<usize, (usize, f64)> {
    let n = mrf.num_sites();
    let counts = mrf.label_counts();
    let first = g.add_nodes(n);
    debug_assert_eq!(first, 0);
    delta.clear();
    delta.extend((0..n).map(|p| {
        let [l0, l1] = options(labels, counts, p, alpha);
        unary_t[l1 as usize * n + p] - unary_t[l0 as usize * n + p]
    }));
    let mut truncated = 0;
    for (e, edge) in mrf.edges().iter().enumerate() {
        let (i, j) = (edge.i as usize, edge.j as usize);
        let te = decompose(
            terms,
            e,
            edge.weight,
            options(labels, counts, i, alpha),
            options(labels, counts, j, alpha),
            true,
            true,
            policy,
        )
        .map_err(|v| (e, v))?;
        truncated += te.truncated as usize;
        delta[i] += te.ui;
        delta[j] += te.uj;
        let arc = g.add_edge(edge.i, edge.j, C::exact(te.arc), C::exact(te.rev));
        debug_assert_eq!(arc, 2 * e as u32);
    }
    for (p, &d) in delta.iter().enumerate() {
        if d > 0.0 {
            g.add_tweights(p as u32, C::exact(d), C::ZERO);
        } else if d < 0.0 {
            g.add_tweights(p as u32, C::ZERO, C::exact(-d));
        }
    }
    Ok(truncated)
}

/// `E(proposed) − E(current)` of switching the sites `changed` (flagged in `to_alpha`) to
/// `alpha`, from the model's terms (each edge counted once).
fn expansion_delta<T: PairTerms>(
    terms: &T,
    mrf: &PairwiseMrf,
    unary_t: &[f64],
    labels: &[Label],
    alpha: Label,
    changed: &[u32],
    to_alpha: &[bool],
) -> f64 {
    let edges = mrf.edges();
    let n = mrf.num_sites();
    let mut unary = 0.0;
    let mut pair = 0.0;
    for &p in changed {
        let p = p as usize;
        let old_p = labels[p];
        unary += unary_t[alpha as usize * n + p] - unary_t[old_p as usize * n + p];
        for nb in mrf.neighbors(p) {
            let q = nb.site as usize;
            if to_alpha[q] && !nb.is_first {
                continue;
            }
            let (old_q, new_q) = (labels[q], if to_alpha[q] { alpha } else { labels[q] });
            let e = nb.edge as usize;
            let w = edges[e].weight;
            pair += if nb.is_first {
                terms.v(e, w, alpha, new_q) - terms.v(e, w, old_p, old_q)
            } else {
                terms.v(e, w, new_q, alpha) - terms.v(e, w, old_q, old_p)
            };
        }
    }
    unary + pair
}

fn expand_sparse(
    engine: &mut Engine,
    params: &MoveParams,
    mrf: &PairwiseMrf,
    labels: &mut [Label],
    alpha: Label,
    capacity: CapKind,
) -> Result<MoveReport> {
    engine.begin(mrf.num_sites());
    let counts = mrf.label_counts();
    let unary = mrf.unary_all();
    let offsets = mrf.unary_offsets();
    for (p, &x) in labels.iter().enumerate() {
        if x != alpha && alpha < counts[p] {
            engine.add_variable(p, alpha, x, &unary[offsets[p]..offsets[p + 1]]);
        }
    }
    engine.solve(
        mrf,
        labels,
        &MoveSpec {
            kind: "expansion",
            label: alpha,
            policy: params.non_submodular,
            scan: EdgeScan::All,
            capacity,
        },
    )
}

// ---------------------------------------------------------------- α-expansion

/// Default of [`MoveParams::recycle_budget`]: 1 GiB.
pub const DEFAULT_RECYCLE_BUDGET: usize = 1 << 30;

/// α-expansion (Boykov, Veksler & Zabih 2001): one sweep is one expansion move per label, in
/// the order the driver gives. Each move is solved exactly by one minimum cut when it is
/// submodular (always, for metric costs with non-negative weights), and otherwise handled by
/// the [`NonSubmodular`] policy; a move is applied only if it strictly lowers the energy.
///
/// Sweeps recycle flows (Alahari, Kohli & Torr 2008): the graph of each label's move is
/// kept, and the next sweep's move of that label updates only the terms around sites whose
/// label changed in between and re-solves from the previous flow, while a label whose
/// surroundings did not change at all is skipped (its move would be the same problem again).
/// This trades memory (one graph per label, up to [`MoveParams::recycle_budget`], plus a
/// label-major copy of the unary costs) for time; on integer costs the moves, and so the
/// labellings, are exactly those without it (the minimum cut a max-flow leaves is the same
/// whichever flow it reached). The kept state is validated against the model's costs and the
/// labelling at the start of every sweep, so one `Expansion` may serve any sequence of
/// models. [`Expansion::expand`] performs a single move without it.
///
/// Measured on the peer-comparison instances (256² denoising, 16 labels, Potts): the first
/// sweep costs about 15 % more than without recycling (the graphs are new memory), the
/// second about half of the first, and later ones under a tenth of it.
///
/// For metric pairwise costs with non-negative weights and non-negative unaries, a labelling
/// from which no expansion move lowers the energy is within `2c` of the optimum,
/// `E(x̂) ≤ 2c·E(x*)` with `c = max_{a≠b} c(a, b) / min_{a≠b} c(a, b)` (BVZ 2001, Thm. 6.1).
#[derive(Default)]
pub struct Expansion {
    params: MoveParams,
    engine: Engine,
    recycler: Recycler,
}

impl fmt::Debug for Expansion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Expansion")
            .field("params", &self.params)
            .field("kept_graph_bytes", &self.recycler.bytes)
            .finish_non_exhaustive()
    }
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
            recycler: Recycler::default(),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &MoveParams {
        &self.params
    }

    /// Performs one expansion move of label `alpha` on `labels` (a valid labelling of `mrf`),
    /// on a graph of the move's variables built afresh.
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
        check_size(mrf)?;
        let capacity = choose_capacity(mrf, self.params.capacity);
        expand_sparse(&mut self.engine, &self.params, mrf, labels, alpha, capacity)
    }
}

impl MoveStep for Expansion {
    fn name(&self) -> &'static str {
        "expansion"
    }

    fn sweep(&mut self, mrf: &PairwiseMrf, labels: &mut [Label], order: &[Label]) -> Result<()> {
        mrf.check_labels(labels)?;
        check_size(mrf)?;
        if self.params.recycle_budget == 0 {
            let capacity = choose_capacity(mrf, self.params.capacity);
            for &alpha in order {
                if (alpha as usize) < mrf.max_labels() {
                    expand_sparse(&mut self.engine, &self.params, mrf, labels, alpha, capacity)?;
                }
            }
            return Ok(());
        }
        self.recycler.prepare(mrf, labels, self.params.capacity);
        with_terms(
            mrf,
            SweepJob {
                rec: &mut self.recycler,
                engine: &mut self.engine,
                params: &self.params,
                mrf,
                labels,
                order,
            },
        )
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
        assert_eq!(choose_capacity(&big, FlowCapacity::Auto), CapKind::F64);
        assert_eq!(choose_capacity(&big, FlowCapacity::Int64), CapKind::I64);
        assert_eq!(choose_capacity(&frac, FlowCapacity::Int64), CapKind::F64);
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
