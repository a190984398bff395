//! Exact minimisation: enumeration in Gray-code order and variable elimination.
//!
//! Both solvers work per connected component of the interaction graph (edges of weight 0
//! contribute nothing and do not join components), so a large model that falls apart into
//! small pieces is solved exactly piece by piece, the pieces in parallel.
//!
//! * [`Enumerate`] visits all `Π_p L_p` labellings of a component in reflected mixed-radix
//!   Gray-code order (Knuth, TAOCP 7.2.1.1, Algorithm H): consecutive labellings differ at
//!   one site, so the energy is updated by `ΔE = U_p(b) − U_p(a) + Σ_{q∈N(p)} [V(b, x_q) − V(a, x_q)]`,
//!   `O(deg p)` per labelling instead of `O(N + M)`.
//! * [`VariableElimination`] runs min-sum bucket elimination along a greedy min-fill (or
//!   min-degree) order and recovers the argmin by back-substitution. The elimination is
//!   generic over the semiring's ⊕ (min for minimisation, soft-min for the partition function
//!   in [`crate::log_partition`]); ⊗ is `+` in both, on energies scaled by `1/τ` for the latter.
//!
//! Each implements [`MoveStep`]: one sweep yields an optimal labelling, so the driver's
//! second sweep finds nothing to improve and stops (it does repeat the work; `solve` on each
//! solver returns the optimum directly).

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use rayon::prelude::*;

use crate::error::{InferError, Result};
use crate::minimize::MoveStep;
use crate::model::{Label, Neighbor, PairwiseCost, PairwiseMrf};

/// Which exact algorithm solves a component.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ExactMethod {
    /// Per component, whichever of enumeration and variable elimination is cheaper (the
    /// joint label space against the sum of the elimination's table sizes), within the limits.
    #[default]
    Auto,
    /// Enumeration of all labellings ([`Enumerate`]).
    Enumerate,
    /// Bucket (variable) elimination ([`VariableElimination`]).
    VariableElimination,
}

/// The greedy heuristic that orders variable elimination.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EliminationOrder {
    /// Eliminate next the site whose elimination adds the fewest fill-in edges; ties go to the
    /// smaller intermediate table, then the smaller index.
    #[default]
    MinFill,
    /// Eliminate next the site with the fewest remaining neighbours; ties as for `MinFill`.
    MinDegree,
}

/// Parameters of the exact solvers, unchecked; [`ExactParams::check`] validates them.
///
/// The limits apply to each connected component separately.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExactParams {
    /// The algorithm (used by [`Exact`] and by the partition functions).
    pub method: ExactMethod,
    /// The largest joint label space `Π_p L_p` of a component that enumeration accepts (≥ 1).
    pub max_labellings: u64,
    /// The largest intermediate table (entries, `8` bytes each) variable elimination may build (≥ 1).
    pub max_table: u64,
    /// The elimination-order heuristic.
    pub order: EliminationOrder,
}

impl Default for ExactParams {
    fn default() -> Self {
        Self {
            method: ExactMethod::Auto,
            max_labellings: 1 << 24,
            max_table: 1 << 24,
            order: EliminationOrder::MinFill,
        }
    }
}

impl ExactParams {
    /// Sets the method.
    pub fn method(mut self, method: ExactMethod) -> Self {
        self.method = method;
        self
    }

    /// Sets the enumeration limit on a component's joint label space.
    pub fn max_labellings(mut self, n: u64) -> Self {
        self.max_labellings = n;
        self
    }

    /// Sets the limit on the entries of one intermediate elimination table.
    pub fn max_table(mut self, n: u64) -> Self {
        self.max_table = n;
        self
    }

    /// Sets the elimination-order heuristic.
    pub fn order(mut self, order: EliminationOrder) -> Self {
        self.order = order;
        self
    }

    /// Validates the parameters.
    pub fn check(self) -> Result<ValidExactParams> {
        if self.max_labellings == 0 {
            return Err(InferError::InvalidParameter {
                name: "max_labellings",
                reason: "must be at least 1".into(),
            });
        }
        if self.max_table == 0 {
            return Err(InferError::InvalidParameter {
                name: "max_table",
                reason: "must be at least 1".into(),
            });
        }
        Ok(ValidExactParams(self))
    }
}

/// Checked [`ExactParams`].
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ValidExactParams(ExactParams);

impl ValidExactParams {
    /// The checked parameters.
    pub fn get(&self) -> &ExactParams {
        &self.0
    }
}

// ---------------------------------------------------------------------------------------
// Connected components.

/// Whether an incident edge takes part in the interaction graph. An edge of weight 0 adds
/// `0 · c(a, b) = 0` to every labelling, so leaving it out is exact.
#[inline]
pub(crate) fn edge_active(mrf: &PairwiseMrf, n: &Neighbor) -> bool {
    mrf.edges()[n.edge as usize].weight != 0.0
}

/// The sites grouped by connected component: components are ordered by their smallest site
/// and list their sites in ascending order; `local[p]` is the position of `p` in its component.
#[derive(Debug, Clone)]
pub(crate) struct ExactComponents {
    sites: Vec<u32>,
    offsets: Vec<usize>,
    local: Vec<u32>,
}

impl ExactComponents {
    /// Splits `mrf` along its active edges.
    pub(crate) fn new(mrf: &PairwiseMrf) -> Self {
        let n = mrf.num_sites();
        let active = mrf
            .edges()
            .iter()
            .filter(|e| e.weight != 0.0)
            .map(|e| (e.i, e.j));
        // The model has validated its edges, so no endpoint is out of range.
        let (offsets, sites) = mrf_graph::connected_components(n, active).members_csr();
        let mut local = vec![0u32; n];
        for w in offsets.windows(2) {
            for (k, &p) in sites[w[0]..w[1]].iter().enumerate() {
                local[p as usize] = k as u32;
            }
        }
        Self {
            sites,
            offsets,
            local,
        }
    }

    /// Number of components.
    pub(crate) fn len(&self) -> usize {
        self.offsets.len() - 1
    }

    /// The sites of component `c`, ascending.
    pub(crate) fn sites(&self, c: usize) -> &[u32] {
        &self.sites[self.offsets[c]..self.offsets[c + 1]]
    }

    /// The position of site `p` within its component.
    #[inline]
    pub(crate) fn local(&self, p: u32) -> usize {
        self.local[p as usize] as usize
    }

    /// `Π_p L_p` over the component, saturating at `u128::MAX`.
    pub(crate) fn joint_space(&self, mrf: &PairwiseMrf, c: usize) -> u128 {
        self.sites(c).iter().fold(1u128, |acc, &p| {
            acc.saturating_mul(mrf.num_labels(p as usize) as u128)
        })
    }

    /// The energy of component `c` under its local labelling `x` (unaries, then each active
    /// edge once, from its first end).
    pub(crate) fn energy(&self, mrf: &PairwiseMrf, c: usize, x: &[Label]) -> f64 {
        let sites = self.sites(c);
        let mut e = 0.0;
        for (k, &p) in sites.iter().enumerate() {
            e += mrf.unary(p as usize)[x[k] as usize];
        }
        for (k, &p) in sites.iter().enumerate() {
            for n in mrf.neighbors(p as usize) {
                if n.is_first && edge_active(mrf, n) {
                    e += mrf.pairwise(n.edge as usize, x[k], x[self.local(n.site)]);
                }
            }
        }
        e
    }
}

/// Reads component `c`'s local labelling out of a global one.
pub(crate) fn gather_labels(comps: &ExactComponents, c: usize, labels: &[Label]) -> Vec<Label> {
    comps.sites(c).iter().map(|&p| labels[p as usize]).collect()
}

/// The index of the first minimum of a non-empty slice.
#[inline]
pub(crate) fn first_argmin(values: &[f64]) -> usize {
    let mut best = 0;
    for (a, &v) in values.iter().enumerate().skip(1) {
        if v < values[best] {
            best = a;
        }
    }
    best
}

// ---------------------------------------------------------------------------------------
// Edge costs seen from one end.

/// The cost `V_e` of one incident edge seen from one of its ends, with the cost type and the
/// table position resolved once, so that loops over labels do not re-dispatch on the model.
/// [`EdgeView::cost`] evaluates `w_e · c(·, ·)` with the same operations, in the same order, as
/// [`PairwiseMrf::pairwise_from`], so the two agree bit for bit.
#[derive(Debug, Clone, Copy)]
pub(crate) enum EdgeView<'a> {
    /// `w·λ·[a ≠ b]`.
    Potts {
        /// Edge weight.
        w: f64,
        /// λ.
        lambda: f64,
    },
    /// `w·λ·min(|a − b|, T)`.
    Linear {
        /// Edge weight.
        w: f64,
        /// λ.
        lambda: f64,
        /// T.
        t: f64,
    },
    /// `w·λ·min((a − b)², T)`.
    Quadratic {
        /// Edge weight.
        w: f64,
        /// λ.
        lambda: f64,
        /// T.
        t: f64,
    },
    /// `w·T[mine·s_m + other·s_o]` for a (shared or per-edge) table.
    Table {
        /// Edge weight.
        w: f64,
        /// The edge's table.
        values: &'a [f64],
        /// Stride of this end's label.
        mine: usize,
        /// Stride of the other end's label.
        other: usize,
    },
}

impl<'a> EdgeView<'a> {
    /// The view of `nb`'s edge from the site whose neighbour list holds `nb`.
    pub(crate) fn new(mrf: &'a PairwiseMrf, nb: &Neighbor) -> Self {
        let e = nb.edge as usize;
        let edge = &mrf.edges()[e];
        let w = edge.weight;
        match mrf.cost() {
            PairwiseCost::Potts { lambda } => EdgeView::Potts { w, lambda: *lambda },
            PairwiseCost::TruncatedLinear { lambda, truncation } => EdgeView::Linear {
                w,
                lambda: *lambda,
                t: *truncation,
            },
            PairwiseCost::TruncatedQuadratic { lambda, truncation } => EdgeView::Quadratic {
                w,
                lambda: *lambda,
                t: *truncation,
            },
            PairwiseCost::Table { labels, values } => {
                let (mine, other) = if nb.is_first {
                    (*labels, 1)
                } else {
                    (1, *labels)
                };
                EdgeView::Table {
                    w,
                    values,
                    mine,
                    other,
                }
            }
            PairwiseCost::PerEdge { offsets, values } => {
                let lj = mrf.num_labels(edge.j as usize);
                let (mine, other) = if nb.is_first { (lj, 1) } else { (1, lj) };
                EdgeView::Table {
                    w,
                    values: &values[offsets[e]..offsets[e + 1]],
                    mine,
                    other,
                }
            }
        }
    }

    /// `V_e` with this end labelled `mine` and the other `other`.
    #[inline]
    pub(crate) fn cost(&self, mine: Label, other: Label) -> f64 {
        match *self {
            EdgeView::Potts { w, lambda } => w * if mine == other { 0.0 } else { lambda },
            EdgeView::Linear { w, lambda, t } => {
                w * (lambda * (mine.abs_diff(other) as f64).min(t))
            }
            EdgeView::Quadratic { w, lambda, t } => {
                let d = mine.abs_diff(other) as f64;
                w * (lambda * (d * d).min(t))
            }
            EdgeView::Table {
                w,
                values,
                mine: sm,
                other: so,
            } => w * values[mine as usize * sm + other as usize * so],
        }
    }
}

/// `out[a] = U_p(a) + Σ_{q∈N(p)} V_pq(a, x_q)` for every label `a` of site `p` (`out` has
/// `L_p` entries): [`PairwiseMrf::local_energy`] for all labels at once, neighbour by
/// neighbour, summed in the same order and so bit-identical to it.
#[inline]
pub(crate) fn conditional_energies(mrf: &PairwiseMrf, p: usize, labels: &[Label], out: &mut [f64]) {
    out.copy_from_slice(mrf.unary(p));
    for nb in mrf.neighbors(p) {
        let xo = labels[nb.site as usize];
        match EdgeView::new(mrf, nb) {
            EdgeView::Potts { w, lambda } => {
                let differ = w * lambda;
                let same = w * 0.0;
                for (a, e) in out.iter_mut().enumerate() {
                    *e += if a as Label == xo { same } else { differ };
                }
            }
            view => {
                for (a, e) in out.iter_mut().enumerate() {
                    *e += view.cost(a as Label, xo);
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Enumeration in Gray-code order.

/// What an enumeration does with the labellings it visits.
pub(crate) trait GrayVisitor {
    /// Called once per labelling with its energy (local labels of the component).
    fn visit(&mut self, energy: f64, x: &[Label]);

    /// Called just before Gray coordinate `coord` changes (`x` still holds the old labels).
    /// Every coordinate `k < coord` has then completed a full cycle since coordinate `coord`
    /// last changed, so the block of labellings with coordinates `≥ k` fixed is complete.
    fn before_change(&mut self, _coord: usize, _x: &[Label]) {}
}

/// The incrementally updated energy is recomputed from scratch this often (a power of two)
/// so that rounding cannot accumulate over long enumerations.
const RESYNC_STEPS: u64 = 1 << 16;

/// Visits every labelling of component `c` once, in reflected mixed-radix Gray-code order
/// over the sites with at least two labels (`coords`, local indices, the first changing
/// fastest), starting from all zeros. Returns the last labelling visited.
pub(crate) fn gray_enumerate<V: GrayVisitor>(
    mrf: &PairwiseMrf,
    comps: &ExactComponents,
    c: usize,
    coords: &[usize],
    visitor: &mut V,
) -> Vec<Label> {
    let sites = comps.sites(c);
    let n = coords.len();
    let mut x = vec![0 as Label; sites.len()];
    let radix: Vec<Label> = coords
        .iter()
        .map(|&k| mrf.num_labels(sites[k] as usize) as Label)
        .collect();
    // The active incident edges of each coordinate, resolved once: (other local site, cost).
    let mut adj_offsets = Vec::with_capacity(n + 1);
    adj_offsets.push(0);
    let mut adj: Vec<(usize, EdgeView<'_>)> = Vec::new();
    for &k in coords {
        for nb in mrf.neighbors(sites[k] as usize) {
            if edge_active(mrf, nb) {
                adj.push((comps.local(nb.site), EdgeView::new(mrf, nb)));
            }
        }
        adj_offsets.push(adj.len());
    }
    // Algorithm H: focus pointers `f` (f[n] = n) and directions `up`.
    let mut focus: Vec<usize> = (0..=n).collect();
    let mut up = vec![true; n];
    let mut energy = comps.energy(mrf, c, &x);
    let mut steps = 0u64;
    loop {
        visitor.visit(energy, &x);
        let j = focus[0];
        focus[0] = 0;
        if j == n {
            break;
        }
        visitor.before_change(j, &x);
        let k = coords[j];
        let old = x[k];
        let new = if up[j] { old + 1 } else { old - 1 };
        let unary = mrf.unary(sites[k] as usize);
        let mut delta = unary[new as usize] - unary[old as usize];
        for (other, view) in &adj[adj_offsets[j]..adj_offsets[j + 1]] {
            let xo = x[*other];
            delta += view.cost(new, xo) - view.cost(old, xo);
        }
        x[k] = new;
        energy += delta;
        if new == 0 || new == radix[j] - 1 {
            up[j] = !up[j];
            focus[j] = focus[j + 1];
            focus[j + 1] = j + 1;
        }
        steps += 1;
        if steps.is_multiple_of(RESYNC_STEPS) {
            energy = comps.energy(mrf, c, &x);
        }
    }
    x
}

/// The local indices of component `c`'s sites that have at least two labels.
pub(crate) fn gray_coords(mrf: &PairwiseMrf, comps: &ExactComponents, c: usize) -> Vec<usize> {
    comps
        .sites(c)
        .iter()
        .enumerate()
        .filter(|&(_, &p)| mrf.num_labels(p as usize) > 1)
        .map(|(k, _)| k)
        .collect()
}

/// Fails with [`InferError::TooLarge`] if component `c` has more labellings than the limit.
pub(crate) fn check_enumerable(
    mrf: &PairwiseMrf,
    comps: &ExactComponents,
    c: usize,
    params: &ExactParams,
) -> Result<()> {
    let space = comps.joint_space(mrf, c);
    if space > params.max_labellings as u128 {
        let sites = comps.sites(c);
        return Err(InferError::TooLarge {
            reason: format!(
                "the component of site {} ({} sites) has {} joint labellings, above the \
                 enumeration limit max_labellings = {}",
                sites[0],
                sites.len(),
                if space == u128::MAX {
                    "more than 2^128".to_string()
                } else {
                    space.to_string()
                },
                params.max_labellings
            ),
        });
    }
    Ok(())
}

struct BestVisitor {
    energy: f64,
    labels: Vec<Label>,
}

impl GrayVisitor for BestVisitor {
    #[inline]
    fn visit(&mut self, energy: f64, x: &[Label]) {
        if energy < self.energy {
            self.energy = energy;
            self.labels.copy_from_slice(x);
        }
    }
}

fn enumerate_argmin(mrf: &PairwiseMrf, comps: &ExactComponents, c: usize) -> Vec<Label> {
    let coords = gray_coords(mrf, comps, c);
    let mut best = BestVisitor {
        energy: f64::INFINITY,
        labels: vec![0; comps.sites(c).len()],
    };
    gray_enumerate(mrf, comps, c, &coords, &mut best);
    best.labels
}

// ---------------------------------------------------------------------------------------
// Variable elimination over a semiring.

/// The ⊕ of a commutative semiring whose ⊗ is `+` on (scaled) energies.
///
/// Min-sum uses `⊕ = min`; sum-product in log space works on `s = E/τ` with the soft-min
/// `⊕(s_1, …, s_k) = −ln Σ_i exp(−s_i)`, so that `−ln Z` is the ⊕ of the energy over all
/// labellings and both semirings share one elimination.
pub(crate) trait Semiring {
    /// Running state of one ⊕ reduction.
    type Acc: Copy;
    /// The state of an empty reduction.
    const EMPTY: Self::Acc;
    /// Adds one value to the reduction.
    fn push(acc: &mut Self::Acc, x: f64);
    /// The reduced value.
    fn value(acc: Self::Acc) -> f64;
    /// `⊕` of a slice.
    #[inline]
    fn reduce(values: &[f64]) -> f64 {
        let mut acc = Self::EMPTY;
        for &v in values {
            Self::push(&mut acc, v);
        }
        Self::value(acc)
    }
}

/// `(ℝ ∪ {∞}, min, +)`.
pub(crate) struct MinSum;

impl Semiring for MinSum {
    type Acc = f64;
    const EMPTY: f64 = f64::INFINITY;
    #[inline]
    fn push(acc: &mut f64, x: f64) {
        if x < *acc {
            *acc = x;
        }
    }
    #[inline]
    fn value(acc: f64) -> f64 {
        acc
    }
}

/// `(ℝ ∪ {∞}, soft-min, +)`: the sum-product semiring in negative log space.
pub(crate) struct SoftMin;

impl Semiring for SoftMin {
    /// `(m, s)`: the running minimum and `Σ_i exp(−(x_i − m))`, so the result is `m − ln s`
    /// and no exponential ever overflows.
    type Acc = (f64, f64);
    const EMPTY: (f64, f64) = (f64::INFINITY, 0.0);
    #[inline]
    fn push(acc: &mut (f64, f64), x: f64) {
        if x >= acc.0 {
            acc.1 += (-(x - acc.0)).exp();
        } else {
            acc.1 = acc.1 * (-(acc.0 - x)).exp() + 1.0;
            acc.0 = x;
        }
    }
    #[inline]
    fn value(acc: (f64, f64)) -> f64 {
        acc.0 - acc.1.ln()
    }
    /// Two passes over a slice (minimum, then `Σ exp(−(x − m))`): one exponential per value and
    /// no rescaling.
    #[inline]
    fn reduce(values: &[f64]) -> f64 {
        let m = values.iter().copied().fold(f64::INFINITY, f64::min);
        if m == f64::INFINITY {
            return m;
        }
        let s: f64 = values.iter().map(|&x| (-(x - m)).exp()).sum();
        m - s.ln()
    }
}

/// The greedy elimination order of one component and what it costs.
#[derive(Debug, Clone)]
pub(crate) struct EliminationPlan {
    /// Local site indices in elimination order.
    pub(crate) order: Vec<u32>,
    /// `Σ_v |C_v|`: the total number of entries of the bucket tables.
    pub(crate) cost: u128,
}

/// Local adjacency (sorted, without duplicates) of component `c` over its active edges.
fn local_adjacency(mrf: &PairwiseMrf, comps: &ExactComponents, c: usize) -> Vec<Vec<u32>> {
    comps
        .sites(c)
        .iter()
        .map(|&p| {
            let mut nb: Vec<u32> = mrf
                .neighbors(p as usize)
                .iter()
                .filter(|n| edge_active(mrf, n))
                .map(|n| comps.local(n.site) as u32)
                .collect();
            nb.sort_unstable();
            nb.dedup();
            nb
        })
        .collect()
}

/// Above this degree the fill-in of a site is bounded by `d(d−1)/2` instead of counted: such a
/// site's table is far beyond any sensible limit anyway, and counting would cost `O(d²)`.
const FILL_DEGREE_CAP: usize = 64;

/// The elimination order for component `c`: the cheaper (by `Σ_v |C_v|`) of two greedy runs
/// of the chosen criterion, one free to pick any site and one that grows a single front.
///
/// Plain greedy min-fill peels the boundary of a long grid first, so its front runs along the
/// long side (on an 8×100 grid with 4 labels it builds cliques of 12 sites); the front-growing
/// run eliminates simplicial sites (no fill) anywhere but otherwise only sites adjacent to the
/// eliminated region, which sweeps across the short side (cliques of 9 sites, 3.6× less work).
/// Neither dominates the other, and planning costs far less than eliminating.
pub(crate) fn plan_elimination(
    mrf: &PairwiseMrf,
    comps: &ExactComponents,
    c: usize,
    params: &ExactParams,
) -> Result<EliminationPlan> {
    let free = greedy_elimination(mrf, comps, c, params, false);
    let front = greedy_elimination(mrf, comps, c, params, true);
    match (free, front) {
        (Ok(a), Ok(b)) => Ok(if b.cost < a.cost { b } else { a }),
        (Ok(a), Err(_)) | (Err(_), Ok(a)) => Ok(a),
        (Err(e), Err(_)) => Err(e),
    }
}

/// One greedy elimination run (lazy priority queue; after eliminating `v`, only the scores of
/// `N(v)` and, for min-fill, of their neighbours change). With `grow_front`, a site that would
/// add fill-in is taken only if it neighbours an already eliminated site (unless none does).
fn greedy_elimination(
    mrf: &PairwiseMrf,
    comps: &ExactComponents,
    c: usize,
    params: &ExactParams,
    grow_front: bool,
) -> Result<EliminationPlan> {
    let sites = comps.sites(c);
    let n = sites.len();
    let labels: Vec<u128> = sites
        .iter()
        .map(|&p| mrf.num_labels(p as usize) as u128)
        .collect();
    let mut adj = local_adjacency(mrf, comps, c);
    let limit = params.max_table as u128;

    let table = |adj: &[Vec<u32>], w: usize| -> u128 {
        adj[w]
            .iter()
            .fold(labels[w], |acc, &u| acc.saturating_mul(labels[u as usize]))
    };
    let fill = |adj: &[Vec<u32>], w: usize| -> u64 {
        let nb = &adj[w];
        let d = nb.len();
        if d > FILL_DEGREE_CAP {
            return (d * (d - 1) / 2) as u64;
        }
        let mut missing = 0u64;
        for (ia, &a) in nb.iter().enumerate() {
            for &b in &nb[ia + 1..] {
                if adj[a as usize].binary_search(&b).is_err() {
                    missing += 1;
                }
            }
        }
        missing
    };
    // Key, smallest first: (table over the limit, off the front (front-growing runs only),
    // primary score, table size, how long ago the site last neighboured an eliminated one,
    // site). `recency` is 0 for sites no eliminated site has neighboured yet.
    type Key = (bool, bool, u64, u128, Reverse<u32>, u32);
    let key = |adj: &[Vec<u32>], w: usize, recency: u32| -> Key {
        let t = table(adj, w);
        let f = fill(adj, w);
        let primary = match params.order {
            EliminationOrder::MinFill => f,
            EliminationOrder::MinDegree => adj[w].len() as u64,
        };
        let off_front = grow_front && f > 0 && recency == 0;
        (t > limit, off_front, primary, t, Reverse(recency), w as u32)
    };

    let mut stamp = vec![0u32; n];
    let mut recency = vec![0u32; n];
    let mut heap: BinaryHeap<Reverse<(Key, u32)>> =
        (0..n).map(|w| Reverse((key(&adj, w, 0), 0u32))).collect();
    let mut eliminated = vec![false; n];
    let mut order = Vec::with_capacity(n);
    let mut cost = 0u128;
    let mut touched: Vec<u32> = Vec::new();
    while let Some(Reverse((k, s))) = heap.pop() {
        let v = k.5 as usize;
        if eliminated[v] || s != stamp[v] {
            continue;
        }
        if k.0 {
            return Err(InferError::TooLarge {
                reason: format!(
                    "variable elimination on the component of site {} ({} sites) needs a table \
                     of {} entries after eliminating {} sites, above max_table = {}",
                    sites[0],
                    n,
                    if k.3 == u128::MAX {
                        "more than 2^128".to_string()
                    } else {
                        k.3.to_string()
                    },
                    order.len(),
                    params.max_table
                ),
            });
        }
        eliminated[v] = true;
        order.push(v as u32);
        cost = cost.saturating_add(k.3);
        let nbrs = std::mem::take(&mut adj[v]);
        for &a in &nbrs {
            let list = &mut adj[a as usize];
            if let Ok(pos) = list.binary_search(&(v as u32)) {
                list.remove(pos);
            }
        }
        for (ia, &a) in nbrs.iter().enumerate() {
            for &b in &nbrs[ia + 1..] {
                if let Err(pos) = adj[a as usize].binary_search(&b) {
                    adj[a as usize].insert(pos, b);
                    let pb = adj[b as usize].binary_search(&a).unwrap_err();
                    adj[b as usize].insert(pb, a);
                }
            }
        }
        for &a in &nbrs {
            recency[a as usize] = order.len() as u32;
        }
        // Min-degree scores need only N(v) refreshed, but the fill (and the front) of the
        // neighbours' neighbours changes too when growing a front.
        touched.clear();
        touched.extend_from_slice(&nbrs);
        if params.order == EliminationOrder::MinFill || grow_front {
            for &a in &nbrs {
                touched.extend_from_slice(&adj[a as usize]);
            }
            touched.sort_unstable();
            touched.dedup();
        }
        for &w in &touched {
            let w = w as usize;
            if !eliminated[w] {
                stamp[w] = stamp[w].wrapping_add(1);
                heap.push(Reverse((key(&adj, w, recency[w]), stamp[w])));
            }
        }
    }
    Ok(EliminationPlan { order, cost })
}

/// A table over `scope` (local sites), row-major with the last scope entry fastest.
#[derive(Debug, Clone)]
pub(crate) struct Factor {
    scope: Vec<u32>,
    table: Vec<f64>,
}

/// What an elimination keeps of each bucket besides its scope.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Keep {
    /// Nothing: only the result `⊕_x` is wanted (`ln Z`), so each table is dropped as soon as
    /// its message is out.
    Nothing,
    /// For each separator assignment, the first label of `v` attaining the row's ⊕ (min-sum
    /// back-substitution): `|C_v| / L_v` labels instead of the table.
    Argmin,
    /// `ψ_v` and `m_v` (calibration, for marginals).
    Tables,
}

/// One bucket of the elimination: `ψ_v` over `C_v = S_v ∪ {v}` (the separator `S_v`,
/// ascending, then `v` as the fastest axis) and the message `m_v = ⊕_v ψ_v` over `S_v`.
/// A *row* is the `L_v` cells of one separator assignment.
#[derive(Debug, Clone)]
pub(crate) struct Bucket {
    /// The eliminated local site `v`.
    pub(crate) var: u32,
    /// `C_v`: the separator ascending, then `v`.
    pub(crate) scope: Vec<u32>,
    /// Axis lengths of `scope`.
    pub(crate) dims: Vec<usize>,
    /// `ψ_v` under [`Keep::Tables`] (after calibration, the belief), else empty.
    pub(crate) table: Vec<f64>,
    /// `m_v` over `S_v` under [`Keep::Tables`], else empty.
    pub(crate) message: Vec<f64>,
    /// The argmin label of each row under [`Keep::Argmin`], else empty.
    pub(crate) argmin: Vec<Label>,
    /// The bucket `m_v` was sent to, or `None` for the last bucket of a component.
    pub(crate) parent: Option<usize>,
    /// Buckets whose messages this bucket received.
    pub(crate) children: Vec<usize>,
}

impl Bucket {
    /// `L_v`, the row length.
    #[inline]
    fn row_len(&self) -> usize {
        self.dims[self.dims.len() - 1]
    }

    /// The separator `S_v` and its axis lengths.
    fn separator(&self) -> (&[u32], &[usize]) {
        let k = self.scope.len() - 1;
        (&self.scope[..k], &self.dims[..k])
    }
}

/// Row-major strides of a table with axis lengths `dims`.
fn row_major_strides(dims: &[usize]) -> Vec<usize> {
    let mut s = vec![0usize; dims.len()];
    let mut acc = 1usize;
    for i in (0..dims.len()).rev() {
        s[i] = acc;
        acc *= dims[i];
    }
    s
}

/// The strides, along the axes of `scope`, of a row-major table over `sub` (0 for the axes of
/// `scope` that `sub` lacks).
fn strides_in(scope: &[u32], sub: &[u32], sub_dims: &[usize]) -> Vec<usize> {
    let own = row_major_strides(sub_dims);
    scope
        .iter()
        .map(|v| sub.iter().position(|u| u == v).map_or(0, |i| own[i]))
        .collect()
}

/// Walks the rows of a bucket table, i.e. every assignment of the separator axes `dims`
/// (row-major, last fastest; one row if there are none), keeping one linear index per target
/// table up to date: target `t` has stride `strides[t][i]` along separator axis `i`. Moving to
/// the next row bumps exactly one axis `i` and resets the faster ones, which adds the
/// precomputed `carry[t][i] = strides[t][i] − Σ_{j>i} (dims[j] − 1)·strides[t][j]`. The
/// caller's closure handles the `L_v` cells of the row itself, so the odometer runs once per
/// row, not per cell.
fn row_walk(dims: &[usize], strides: &[Vec<usize>], mut row: impl FnMut(usize, &[usize])) {
    let k = dims.len();
    let rows: usize = dims.iter().product();
    let targets = strides.len();
    let mut carry = vec![0isize; targets * k];
    for (t, st) in strides.iter().enumerate() {
        let mut tail = 0isize;
        for i in (0..k).rev() {
            carry[t * k + i] = st[i] as isize - tail;
            tail += (dims[i] as isize - 1) * st[i] as isize;
        }
    }
    let mut counter = vec![0usize; k];
    let mut idx = vec![0usize; targets];
    for r in 0..rows {
        row(r, &idx);
        if r + 1 == rows {
            break;
        }
        let mut axis = k - 1;
        while counter[axis] + 1 == dims[axis] {
            counter[axis] = 0;
            axis -= 1;
        }
        counter[axis] += 1;
        for t in 0..targets {
            idx[t] = (idx[t] as isize + carry[t * k + axis]) as usize;
        }
    }
}

/// The unary and pairwise factors of component `c`, energies times `scale`, parallel edges
/// merged into one table per site pair.
fn component_factors(
    mrf: &PairwiseMrf,
    comps: &ExactComponents,
    c: usize,
    scale: f64,
) -> Vec<Factor> {
    let sites = comps.sites(c);
    let mut factors: Vec<Factor> = sites
        .iter()
        .enumerate()
        .map(|(k, &p)| Factor {
            scope: vec![k as u32],
            table: mrf.unary(p as usize).iter().map(|&u| u * scale).collect(),
        })
        .collect();
    // (a, b, neighbour entry seen from a) for every active edge, a < b local.
    let mut pairs: Vec<(u32, u32, Neighbor)> = Vec::new();
    for (k, &p) in sites.iter().enumerate() {
        for nb in mrf.neighbors(p as usize) {
            let b = comps.local(nb.site);
            if b > k && edge_active(mrf, nb) {
                pairs.push((k as u32, b as u32, *nb));
            }
        }
    }
    pairs.sort_unstable_by_key(|&(a, b, nb)| (a, b, nb.edge));
    let mut i = 0;
    while i < pairs.len() {
        let (a, b, _) = pairs[i];
        let (la, lb) = (
            mrf.num_labels(sites[a as usize] as usize),
            mrf.num_labels(sites[b as usize] as usize),
        );
        let mut table = vec![0.0; la * lb];
        while i < pairs.len() && pairs[i].0 == a && pairs[i].1 == b {
            let nb = pairs[i].2;
            for xa in 0..la {
                for xb in 0..lb {
                    table[xa * lb + xb] += mrf.pairwise_from(&nb, xa as Label, xb as Label) * scale;
                }
            }
            i += 1;
        }
        factors.push(Factor {
            scope: vec![a, b],
            table,
        });
    }
    factors
}

/// Bucket elimination of component `c` along `order` in semiring `S`, on energies times
/// `scale`. Returns the buckets (in elimination order, keeping what `keep` asks for) and `⊕`
/// of the scaled energy over all labellings of the component (the sum of the root messages).
///
/// Bucket `v` receives every factor whose earliest-eliminated site is `v`; their sum is
/// `ψ_v(S_v, x_v)`, and `m_v(S_v) = ⊕_{x_v} ψ_v` goes to the bucket of the earliest-eliminated
/// site of `S_v`.
pub(crate) fn eliminate<S: Semiring>(
    mrf: &PairwiseMrf,
    comps: &ExactComponents,
    c: usize,
    order: &[u32],
    scale: f64,
    keep: Keep,
) -> (Vec<Bucket>, f64) {
    let sites = comps.sites(c);
    let n = sites.len();
    let dim = |v: u32| mrf.num_labels(sites[v as usize] as usize);
    let mut position = vec![0usize; n];
    for (t, &v) in order.iter().enumerate() {
        position[v as usize] = t;
    }
    let mut pending: Vec<Vec<Factor>> = vec![Vec::new(); n];
    for f in component_factors(mrf, comps, c, scale) {
        let t = f
            .scope
            .iter()
            .map(|&v| position[v as usize])
            .min()
            .unwrap_or(0);
        pending[t].push(f);
    }
    let mut buckets: Vec<Bucket> = Vec::with_capacity(n);
    let mut total = 0.0;
    for t in 0..n {
        let v = order[t];
        let factors = std::mem::take(&mut pending[t]);
        let mut scope: Vec<u32> = factors
            .iter()
            .flat_map(|f| f.scope.iter().copied())
            .filter(|&u| u != v)
            .collect();
        scope.sort_unstable();
        scope.dedup();
        scope.push(v);
        let dims: Vec<usize> = scope.iter().map(|&u| dim(u)).collect();
        let k = scope.len() - 1;
        let lv = dims[k];
        // Each factor's strides along the separator axes (row walk) and along v (in the row).
        let mut outer: Vec<Vec<usize>> = Vec::with_capacity(factors.len());
        let mut inner: Vec<usize> = Vec::with_capacity(factors.len());
        for f in &factors {
            let fd: Vec<usize> = f.scope.iter().map(|&u| dim(u)).collect();
            let mut st = strides_in(&scope, &f.scope, &fd);
            inner.push(st[k]);
            st.truncate(k);
            outer.push(st);
        }
        let rows: usize = dims[..k].iter().product();
        let mut table = vec![0.0; rows * lv];
        let mut message = vec![0.0; rows];
        let mut argmin = if keep == Keep::Argmin {
            vec![0 as Label; rows]
        } else {
            Vec::new()
        };
        row_walk(&dims[..k], &outer, |r, idx| {
            let cells = &mut table[r * lv..(r + 1) * lv];
            for ((f, &i), &sv) in factors.iter().zip(idx).zip(&inner) {
                for (a, cell) in cells.iter_mut().enumerate() {
                    *cell += f.table[i + a * sv];
                }
            }
            message[r] = S::reduce(cells);
            if keep == Keep::Argmin {
                argmin[r] = first_argmin(cells) as Label;
            }
        });
        let parent = scope[..k].iter().map(|&u| position[u as usize]).min();
        match parent {
            Some(pt) => pending[pt].push(Factor {
                scope: scope[..k].to_vec(),
                table: if keep == Keep::Tables {
                    message.clone()
                } else {
                    std::mem::take(&mut message)
                },
            }),
            None => total += message[0],
        }
        if keep != Keep::Tables {
            table = Vec::new();
            message = Vec::new();
        }
        buckets.push(Bucket {
            var: v,
            scope,
            dims,
            table,
            message,
            argmin,
            parent,
            children: Vec::new(),
        });
    }
    for t in 0..n {
        if let Some(pt) = buckets[t].parent {
            buckets[pt].children.push(t);
        }
    }
    (buckets, total)
}

/// Min-sum back-substitution (buckets from [`Keep::Argmin`]): in reverse elimination order each
/// site takes the stored argmin of its row, its separator being labelled already.
pub(crate) fn back_substitute(buckets: &[Bucket], x: &mut [Label]) {
    for b in buckets.iter().rev() {
        let (sep, sep_dims) = b.separator();
        let mut row = 0usize;
        for (&u, &d) in sep.iter().zip(sep_dims) {
            row = row * d + x[u as usize] as usize;
        }
        x[b.var as usize] = b.argmin[row];
    }
}

/// Sum-product calibration of buckets from a [`SoftMin`] elimination with [`Keep::Tables`],
/// root to leaves. Returns, per bucket, the marginal distribution of its site.
///
/// With the downward message `δ_v` over `S_v` (0 at the root), the belief
/// `b_v = ψ_v + δ_v = −ln P(x_{C_v}) − ln Z` (scaled energies). Each table is turned, in place,
/// into `P̃ = exp(−(b_v − min b_v))` with one exponential per cell, after which everything is a
/// plain sum: the site marginal is `P(x_v = a) ∝ Σ_{S_v} P̃(·, a)`, and the message to a child
/// `w` (whose separator lies in `C_v`) is
/// `δ_w = soft-min_{C_v∖S_w}(b_v − m_w) = min b_v − m_w − ln Σ_{C_v∖S_w} P̃`.
pub(crate) fn calibrate_sum_product(buckets: &mut [Bucket]) -> Vec<Vec<f64>> {
    let nb = buckets.len();
    let mut down: Vec<Vec<f64>> = vec![Vec::new(); nb];
    let mut site_probs: Vec<Vec<f64>> = vec![Vec::new(); nb];
    for t in (0..nb).rev() {
        let lv = buckets[t].row_len();
        let d = std::mem::take(&mut down[t]);
        let table = &mut buckets[t].table;
        if !d.is_empty() {
            for (row, &dv) in table.chunks_exact_mut(lv).zip(&d) {
                for cell in row {
                    *cell += dv;
                }
            }
        }
        let bmin = table.iter().copied().fold(f64::INFINITY, f64::min);
        for cell in table.iter_mut() {
            *cell = (-(*cell - bmin)).exp();
        }
        let b = &buckets[t];
        let mut probs = vec![0.0; lv];
        for row in b.table.chunks_exact(lv) {
            for (pa, &x) in probs.iter_mut().zip(row) {
                *pa += x;
            }
        }
        let total: f64 = probs.iter().sum();
        for pa in &mut probs {
            *pa /= total;
        }
        site_probs[t] = probs;
        let (_, own_dims) = b.separator();
        let k = own_dims.len();
        for &child in &b.children {
            let cb = &buckets[child];
            let (sep, sep_dims) = cb.separator();
            let mut st = strides_in(&b.scope, sep, sep_dims);
            let sv = st[k];
            st.truncate(k);
            let mut acc = vec![0.0; cb.message.len()];
            row_walk(own_dims, &[st], |r, idx| {
                let cells = &b.table[r * lv..(r + 1) * lv];
                for (a, &x) in cells.iter().enumerate() {
                    acc[idx[0] + a * sv] += x;
                }
            });
            down[child] = acc
                .iter()
                .zip(&cb.message)
                .map(|(&sum, &m)| bmin - m - sum.ln())
                .collect();
        }
    }
    site_probs
}

fn elimination_argmin(
    mrf: &PairwiseMrf,
    comps: &ExactComponents,
    c: usize,
    plan: &EliminationPlan,
) -> Vec<Label> {
    let (buckets, _) = eliminate::<MinSum>(mrf, comps, c, &plan.order, 1.0, Keep::Argmin);
    let mut x = vec![0; comps.sites(c).len()];
    back_substitute(&buckets, &mut x);
    x
}

/// How one component is solved exactly, decided before any numeric work.
pub(crate) enum ComponentPlan {
    /// Enumerate its labellings.
    Enumerate,
    /// Eliminate along the plan.
    Eliminate(EliminationPlan),
}

/// Joint spaces at most this large are enumerated under [`ExactMethod::Auto`] without
/// planning an elimination.
const AUTO_ENUMERATE_BELOW: u128 = 256;

/// Chooses the algorithm for component `c` and checks its limit.
pub(crate) fn plan_component(
    mrf: &PairwiseMrf,
    comps: &ExactComponents,
    c: usize,
    params: &ExactParams,
    method: ExactMethod,
) -> Result<ComponentPlan> {
    match method {
        ExactMethod::Enumerate => {
            check_enumerable(mrf, comps, c, params)?;
            Ok(ComponentPlan::Enumerate)
        }
        ExactMethod::VariableElimination => Ok(ComponentPlan::Eliminate(plan_elimination(
            mrf, comps, c, params,
        )?)),
        ExactMethod::Auto => {
            let space = comps.joint_space(mrf, c);
            if space <= AUTO_ENUMERATE_BELOW && space <= params.max_labellings as u128 {
                return Ok(ComponentPlan::Enumerate);
            }
            match plan_elimination(mrf, comps, c, params) {
                Ok(plan) if plan.cost < space || space > params.max_labellings as u128 => {
                    Ok(ComponentPlan::Eliminate(plan))
                }
                Ok(_) => Ok(ComponentPlan::Enumerate),
                Err(e) => {
                    if space <= params.max_labellings as u128 {
                        Ok(ComponentPlan::Enumerate)
                    } else {
                        Err(e)
                    }
                }
            }
        }
    }
}

/// Runs `f` on every component in parallel and returns the results in component order (the
/// first error in component order if any fails, so errors are deterministic too).
pub(crate) fn per_component<T: Send>(
    comps: &ExactComponents,
    f: impl Fn(usize) -> Result<T> + Sync + Send,
) -> Result<Vec<T>> {
    let results: Vec<Result<T>> = (0..comps.len()).into_par_iter().map(f).collect();
    results.into_iter().collect()
}

/// An optimal labelling of `mrf`, component by component.
fn exact_argmin(
    mrf: &PairwiseMrf,
    params: &ExactParams,
    method: ExactMethod,
) -> Result<Vec<Label>> {
    let comps = ExactComponents::new(mrf);
    let parts = per_component(&comps, |c| {
        let sites = comps.sites(c);
        if sites.len() == 1 {
            return Ok(vec![first_argmin(mrf.unary(sites[0] as usize)) as Label]);
        }
        Ok(match plan_component(mrf, &comps, c, params, method)? {
            ComponentPlan::Enumerate => enumerate_argmin(mrf, &comps, c),
            ComponentPlan::Eliminate(plan) => elimination_argmin(mrf, &comps, c, &plan),
        })
    })?;
    let mut labels = vec![0; mrf.num_sites()];
    for (c, x) in parts.iter().enumerate() {
        for (&p, &a) in comps.sites(c).iter().zip(x) {
            labels[p as usize] = a;
        }
    }
    Ok(labels)
}

/// Replaces `labels` component by component where the optimum `best` is strictly lower in
/// energy (both evaluated from scratch), so a sweep can never raise the energy.
fn adopt_improvements(mrf: &PairwiseMrf, labels: &mut [Label], best: &[Label]) {
    let comps = ExactComponents::new(mrf);
    for c in 0..comps.len() {
        let cur = gather_labels(&comps, c, labels);
        let opt = gather_labels(&comps, c, best);
        if comps.energy(mrf, c, &opt) < comps.energy(mrf, c, &cur) {
            for (&p, &a) in comps.sites(c).iter().zip(&opt) {
                labels[p as usize] = a;
            }
        }
    }
}

fn exact_sweep(
    mrf: &PairwiseMrf,
    labels: &mut [Label],
    params: &ExactParams,
    method: ExactMethod,
) -> Result<()> {
    mrf.check_labels(labels)?;
    let best = exact_argmin(mrf, params, method)?;
    adopt_improvements(mrf, labels, &best);
    Ok(())
}

/// Exact minimisation by enumerating every labelling of each connected component in Gray-code
/// order, `O(deg)` work per labelling. A component with more than
/// [`ExactParams::max_labellings`] labellings is an [`InferError::TooLarge`].
///
/// Ties are broken towards the first labelling visited, and a sweep changes a component only
/// if its optimum is strictly better than the current labels.
#[derive(Debug, Clone, Default)]
pub struct Enumerate {
    params: ValidExactParams,
}

impl Enumerate {
    /// An enumeration solver with the limits of `params` (its `method` is ignored).
    pub fn new(params: &ValidExactParams) -> Self {
        Self {
            params: params.clone(),
        }
    }

    /// An optimal labelling of `mrf`.
    pub fn solve(&self, mrf: &PairwiseMrf) -> Result<Vec<Label>> {
        exact_argmin(mrf, self.params.get(), ExactMethod::Enumerate)
    }
}

impl MoveStep for Enumerate {
    fn name(&self) -> &'static str {
        "enumerate"
    }

    fn sweep(&mut self, mrf: &PairwiseMrf, labels: &mut [Label], _order: &[Label]) -> Result<()> {
        exact_sweep(mrf, labels, self.params.get(), ExactMethod::Enumerate)
    }
}

/// Exact minimisation by min-sum variable elimination on each connected component, along a
/// greedy [`EliminationOrder`], with the argmin recovered by back-substitution. Time and
/// memory are `O(Σ_v |C_v|)` for the elimination cliques `C_v`; a clique table above
/// [`ExactParams::max_table`] entries is an [`InferError::TooLarge`], reported before any
/// table is built.
#[derive(Debug, Clone, Default)]
pub struct VariableElimination {
    params: ValidExactParams,
}

impl VariableElimination {
    /// An elimination solver with the limits and order of `params` (its `method` is ignored).
    pub fn new(params: &ValidExactParams) -> Self {
        Self {
            params: params.clone(),
        }
    }

    /// An optimal labelling of `mrf`.
    pub fn solve(&self, mrf: &PairwiseMrf) -> Result<Vec<Label>> {
        exact_argmin(mrf, self.params.get(), ExactMethod::VariableElimination)
    }
}

impl MoveStep for VariableElimination {
    fn name(&self) -> &'static str {
        "variable_elimination"
    }

    fn sweep(&mut self, mrf: &PairwiseMrf, labels: &mut [Label], _order: &[Label]) -> Result<()> {
        exact_sweep(
            mrf,
            labels,
            self.params.get(),
            ExactMethod::VariableElimination,
        )
    }
}

/// Exact minimisation with the per-component choice of [`ExactParams::method`]
/// ([`ExactMethod::Auto`] picks the cheaper of enumeration and elimination for each component).
#[derive(Debug, Clone, Default)]
pub struct Exact {
    params: ValidExactParams,
}

impl Exact {
    /// An exact solver following `params`.
    pub fn new(params: &ValidExactParams) -> Self {
        Self {
            params: params.clone(),
        }
    }

    /// An optimal labelling of `mrf`.
    pub fn solve(&self, mrf: &PairwiseMrf) -> Result<Vec<Label>> {
        exact_argmin(mrf, self.params.get(), self.params.get().method)
    }
}

impl MoveStep for Exact {
    fn name(&self) -> &'static str {
        "exact"
    }

    fn sweep(&mut self, mrf: &PairwiseMrf, labels: &mut [Label], _order: &[Label]) -> Result<()> {
        let p = self.params.get();
        exact_sweep(mrf, labels, p, p.method)
    }
}

const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<ExactParams>();
    send_sync::<ValidExactParams>();
    send_sync::<Enumerate>();
    send_sync::<VariableElimination>();
    send_sync::<Exact>();
};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Edge, PairwiseCost};

    fn brute_min(mrf: &PairwiseMrf) -> f64 {
        let n = mrf.num_sites();
        let mut x = vec![0 as Label; n];
        let mut best = f64::INFINITY;
        loop {
            best = best.min(mrf.energy(&x).unwrap());
            let mut i = 0;
            loop {
                if i == n {
                    return best;
                }
                x[i] += 1;
                if (x[i] as usize) < mrf.num_labels(i) {
                    break;
                }
                x[i] = 0;
                i += 1;
            }
        }
    }

    fn grid(w: usize, h: usize, labels: u32) -> PairwiseMrf {
        let mut edges = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let p = (y * w + x) as u32;
                if x + 1 < w {
                    edges.push(Edge::new(p, p + 1, 1.0 + (p % 3) as f64 * 0.5));
                }
                if y + 1 < h {
                    edges.push(Edge::new(p, p + w as u32, -0.7 + (p % 2) as f64));
                }
            }
        }
        let n = w * h;
        let unary = (0..n * labels as usize)
            .map(|k| ((k * 7919) % 13) as f64 * 0.3 - 1.5)
            .collect();
        PairwiseMrf::uniform(
            n,
            labels,
            unary,
            edges,
            PairwiseCost::TruncatedLinear {
                lambda: 1.0,
                truncation: 2.0,
            },
        )
        .unwrap()
    }

    #[test]
    fn gray_code_visits_every_labelling_once_with_correct_energy() {
        let mrf = PairwiseMrf::new(
            vec![3, 1, 2, 4],
            (0..10).map(|k| k as f64 * 0.25).collect(),
            vec![
                Edge::new(0, 1, 1.0),
                Edge::new(1, 2, 2.0),
                Edge::new(2, 3, -1.0),
                Edge::new(3, 0, 0.5),
            ],
            PairwiseCost::Potts { lambda: 1.0 },
        )
        .unwrap();
        struct Seen(Vec<(Vec<Label>, f64)>);
        impl GrayVisitor for Seen {
            fn visit(&mut self, e: f64, x: &[Label]) {
                self.0.push((x.to_vec(), e));
            }
        }
        let comps = ExactComponents::new(&mrf);
        assert_eq!(comps.len(), 1);
        let coords = gray_coords(&mrf, &comps, 0);
        let mut seen = Seen(Vec::new());
        gray_enumerate(&mrf, &comps, 0, &coords, &mut seen);
        assert_eq!(seen.0.len(), 24);
        let mut all: Vec<Vec<Label>> = seen.0.iter().map(|(x, _)| x.clone()).collect();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), 24);
        for w in seen.0.windows(2) {
            let changed = w[0].0.iter().zip(&w[1].0).filter(|(a, b)| a != b).count();
            assert_eq!(changed, 1);
        }
        for (x, e) in &seen.0 {
            assert!((mrf.energy(x).unwrap() - e).abs() < 1e-12);
        }
    }

    #[test]
    fn edge_views_and_conditional_energies_match_the_model_bit_for_bit() {
        let counts = vec![3u32, 2, 4, 3];
        let edges = vec![
            Edge::new(0, 1, 1.5),
            Edge::new(2, 1, -0.7),
            Edge::new(3, 2, 0.3),
            Edge::new(0, 3, 2.0),
            Edge::new(0, 1, -1.1),
        ];
        let unary: Vec<f64> = (0..12).map(|k| (k as f64 * 0.37).sin()).collect();
        let mut offsets = vec![0usize];
        let mut values = Vec::new();
        for e in &edges {
            let size = (counts[e.i as usize] * counts[e.j as usize]) as usize;
            let start = values.len();
            values.extend((0..size).map(|k| ((k + start) as f64 * 0.91).cos()));
            offsets.push(values.len());
        }
        let costs = [
            PairwiseCost::Potts { lambda: 1.3 },
            PairwiseCost::TruncatedLinear {
                lambda: 0.7,
                truncation: 1.5,
            },
            PairwiseCost::TruncatedQuadratic {
                lambda: -0.4,
                truncation: 5.0,
            },
            PairwiseCost::Table {
                labels: 4,
                values: (0..16).map(|k| k as f64 * 0.1 - 0.5).collect(),
            },
            PairwiseCost::PerEdge { offsets, values },
        ];
        for cost in costs {
            let mrf = PairwiseMrf::new(counts.clone(), unary.clone(), edges.clone(), cost).unwrap();
            let x = [2u32, 1, 3, 0];
            for p in 0..4 {
                for nb in mrf.neighbors(p) {
                    let view = EdgeView::new(&mrf, nb);
                    for a in 0..mrf.num_labels(p) as Label {
                        for b in 0..mrf.num_labels(nb.site as usize) as Label {
                            assert_eq!(view.cost(a, b), mrf.pairwise_from(nb, a, b));
                        }
                    }
                }
                let mut out = vec![0.0; mrf.num_labels(p)];
                conditional_energies(&mrf, p, &x, &mut out);
                for (a, &e) in out.iter().enumerate() {
                    assert_eq!(e, mrf.local_energy(p, a as Label, &x));
                }
            }
        }
    }

    #[test]
    fn components_split_on_zero_weight_edges() {
        let mrf = PairwiseMrf::uniform(
            5,
            2,
            vec![0.0; 10],
            vec![
                Edge::new(3, 4, 1.0),
                Edge::new(0, 3, 0.0),
                Edge::new(1, 0, 2.0),
            ],
            PairwiseCost::Potts { lambda: 1.0 },
        )
        .unwrap();
        let comps = ExactComponents::new(&mrf);
        assert_eq!(comps.len(), 3);
        assert_eq!(comps.sites(0), &[0, 1]);
        assert_eq!(comps.sites(1), &[2]);
        assert_eq!(comps.sites(2), &[3, 4]);
        assert_eq!(comps.local(4), 1);
    }

    #[test]
    fn elimination_and_enumeration_match_brute_force_on_a_grid() {
        let mrf = grid(3, 3, 3);
        let want = brute_min(&mrf);
        let p = ExactParams::default().check().unwrap();
        for order in [EliminationOrder::MinFill, EliminationOrder::MinDegree] {
            let p = ExactParams::default().order(order).check().unwrap();
            let x = VariableElimination::new(&p).solve(&mrf).unwrap();
            assert!((mrf.energy(&x).unwrap() - want).abs() < 1e-9);
        }
        let x = Enumerate::new(&p).solve(&mrf).unwrap();
        assert!((mrf.energy(&x).unwrap() - want).abs() < 1e-9);
    }

    #[test]
    fn min_fill_on_a_grid_keeps_tables_small() {
        // A 4×6 grid has treewidth 4: min-fill must find cliques of at most 5 sites (2^5 cells
        // with 2 labels), far below the 2^24 of the joint space.
        let mrf = grid(6, 4, 2);
        let comps = ExactComponents::new(&mrf);
        let p = ExactParams::default().max_table(1 << 5).check().unwrap();
        let plan = plan_elimination(&mrf, &comps, 0, p.get()).unwrap();
        assert_eq!(plan.order.len(), 24);
        let too_small = ExactParams::default().max_table(4).check().unwrap();
        assert!(matches!(
            plan_elimination(&mrf, &comps, 0, too_small.get()),
            Err(InferError::TooLarge { .. })
        ));
    }

    #[test]
    fn elimination_front_sweeps_the_short_side_of_a_long_grid() {
        // An 8×40 grid has treewidth 8: a front across the short side needs cliques of 9 sites
        // (2^9 cells), where plain min-fill, peeling the long boundary, needs 2^12.
        let mrf = grid(40, 8, 2);
        let comps = ExactComponents::new(&mrf);
        let p = ExactParams::default().max_table(1 << 9).check().unwrap();
        assert!(plan_elimination(&mrf, &comps, 0, p.get()).is_ok());
        // Optimality on this model is checked against a column-by-column dynamic programme in
        // the integration tests; here, that the solver runs within the limit.
        assert!(VariableElimination::new(&p).solve(&mrf).is_ok());
    }

    #[test]
    fn limits_are_checked() {
        assert!(ExactParams::default().max_labellings(0).check().is_err());
        assert!(ExactParams::default().max_table(0).check().is_err());
        let mrf = grid(3, 3, 3);
        let p = ExactParams::default().max_labellings(1000).check().unwrap();
        assert!(matches!(
            Enumerate::new(&p).solve(&mrf),
            Err(InferError::TooLarge { .. })
        ));
    }

    #[test]
    fn soft_min_is_stable() {
        let v = [1000.0, 1000.0 + 2f64.ln()];
        let want = 1000.0 - (1.5f64).ln();
        assert!((SoftMin::reduce(&v) - want).abs() < 1e-12);
        assert_eq!(MinSum::reduce(&v), 1000.0);
    }
}
