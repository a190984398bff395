//! The graph of [`MaxFlow`]: storage, construction, capacity changes and cut queries.

use std::collections::VecDeque;
use std::fmt;

use super::{ArcId, Capacity, NodeId, Segment};
use crate::error::{InferError, Result};

/// "No node / no arc": the end of the active FIFO, an inactive node's queue link, a
/// missing arc.
pub(super) const NONE: u32 = u32::MAX;

/// [`Node::parent`] of a free node (in no search tree).
pub(super) const FREE: u32 = u32::MAX;
/// Link (see [`Node::parent`]) of a tree root: the node hangs on its terminal directly.
pub(super) const LINK_TERMINAL: u32 = (u32::MAX >> 1) - 1;
/// Link of an orphan waiting for adoption.
pub(super) const LINK_ORPHAN: u32 = (u32::MAX >> 1) - 2;
/// Bit 0 of [`Node::parent`]: the node is in the sink tree.
pub(super) const SINK: u32 = 1;

/// Bit of a [`MaxFlow::first`] entry: the node is in the list of marked nodes.
pub(super) const MARK_BIT: u32 = 1 << 31;
/// The arc id in a `first` entry.
pub(super) const FIRST_MASK: u32 = MARK_BIT - 1;
/// End of a node's arc list (in `first` and `next`).
pub(super) const END_OF_LIST: u32 = FIRST_MASK;

/// Most arcs (twice the edges) a graph may hold: arc ids stay below the two special links.
const MAX_ARCS: usize = LINK_ORPHAN as usize - 1;
/// Most nodes: ids stay clear of [`NONE`].
const MAX_NODES: usize = NONE as usize - 1;

/// `parent` value for `link` (an arc id, [`LINK_TERMINAL`] or [`LINK_ORPHAN`]) in the tree
/// `side` ([`SINK`] or 0).
#[inline(always)]
pub(super) const fn parent_of(link: u32, side: u32) -> u32 {
    link << 1 | side
}

/// Per-node solver state: 20 bytes with `i32` capacities.
#[derive(Clone, Copy, Debug)]
pub(super) struct Node<C> {
    /// Residual terminal capacity: `> 0` residual from the source, `< 0` residual to the
    /// sink (BK keeps only the difference and books the common part as flow).
    pub(super) tr_cap: C,
    /// Search-tree state: [`FREE`], or `link << 1 | side` with `side` = [`SINK`] for the
    /// sink tree and `link` the arc to the parent (from this node to it), [`LINK_TERMINAL`]
    /// or [`LINK_ORPHAN`]. Keeping the side in bit 0 makes "in the source tree" a single
    /// test (`parent & 1 == 0`, which [`FREE`] fails).
    pub(super) parent: u32,
    /// Next node in the active FIFO; a node's own id marks the last one, [`NONE`] an
    /// inactive node.
    pub(super) next: u32,
    /// Timestamp of the last time `dist` was known to be exact.
    pub(super) ts: u32,
    /// Distance to the terminal along tree arcs (valid at time `ts`).
    pub(super) dist: u32,
}

impl<C: Capacity> Node<C> {
    const FRESH: Self = Node {
        tr_cap: C::ZERO,
        parent: FREE,
        next: NONE,
        ts: 0,
        dist: 0,
    };
}

/// One directed arc: its head and its residual capacity; the tail is the head of the sister
/// arc `a ^ 1`. Packed to 4-byte alignment: 8 bytes with `i32` capacities, 12 (not 16) with
/// `f64` and `i64`, which shrinks the arc array by a quarter for a misaligned load that
/// x86-64 and AArch64 perform at full speed. Fields are only read and written by value.
#[derive(Clone, Copy, Debug)]
#[repr(C, packed(4))]
pub(super) struct Arc<C> {
    pub(super) head: u32,
    pub(super) r_cap: C,
}

/// A Boykov–Kolmogorov max-flow / min-cut solver over a graph with two implicit terminals,
/// the source `s` and the sink `t`.
///
/// Build the graph with [`add_nodes`](Self::add_nodes), [`add_tweights`](Self::add_tweights)
/// (capacities `s → i` and `i → t`) and [`add_edge`](Self::add_edge) (a pair of arcs
/// `i → j`, `j → i`), then call [`maxflow`](Self::maxflow) and read the cut with
/// [`segment`](Self::segment). After a solve, capacities may be changed
/// ([`set_tweights`](Self::set_tweights), [`set_edge_capacity`](Self::set_edge_capacity),
/// or further `add_*` calls) and [`maxflow_reuse`](Self::maxflow_reuse) re-solves from the
/// previous flow and search trees (Kohli & Torr's dynamic graph cuts).
///
/// # Terminal capacities
///
/// As in the Boykov–Kolmogorov code, a node keeps only the difference `c_s − c_t` of its
/// terminal capacities; the common part `min(c_s, c_t)` is pushed `s → i → t` at once and
/// counted in the flow. Negative terminal capacities are therefore accepted: they shift every
/// cut by the same constant, which the flow value includes (it may be negative).
///
/// # Floating point
///
/// With `f64`, residuals `≤ 0` (and NaN) are saturated, as in the Boykov–Kolmogorov code, and
/// there is no tolerance to tune. Every augmentation saturates its bottleneck exactly
/// (`r − r = 0` in IEEE arithmetic) and never drives a residual below zero (`r − b ≥ 0` when
/// `b ≤ r`), so each one removes at least one residual arc or terminal link and tiny
/// residuals left by rounding are used up like any other capacity rather than chased
/// forever. The solver visits arcs in the same order as the C++ code and so computes the
/// same flow, bit for bit. The flow value is a sum of bottlenecks in augmentation order and
/// may differ from the exact min-cut capacity by rounding. Infinite capacities are allowed
/// (an infinite `s`–`t` path gives an infinite flow).
///
/// # Integers
///
/// Capacity arithmetic is native: the flow value and every residual (at most the sum of an
/// arc pair's capacities, or a node's terminal capacities plus its incident capacities) must
/// fit in `C`.
///
/// # Example
///
/// ```
/// use mrf_infer::{MaxFlow, Segment};
///
/// let mut g = MaxFlow::<i32>::new();
/// let a = g.add_nodes(2);
/// g.add_tweights(a, 5, 1);
/// g.add_tweights(a + 1, 2, 6);
/// g.add_edge(a, a + 1, 3, 4);
/// assert_eq!(g.maxflow(), 6);
/// assert_eq!(g.segment(a), Segment::Source);
/// assert_eq!(g.segment(a + 1), Segment::Sink);
/// assert_eq!(g.cut_edges(), vec![(a, a + 1)]);
/// ```
#[derive(Clone)]
pub struct MaxFlow<C: Capacity> {
    pub(super) nodes: Vec<Node<C>>,
    /// The first arc of each node's list (or [`END_OF_LIST`]), with [`MARK_BIT`].
    pub(super) first: Vec<u32>,
    /// Arcs in pairs: `2e` is edge `e`'s forward arc, `2e + 1` its reverse.
    pub(super) arcs: Vec<Arc<C>>,
    /// The arc after each arc in its tail's list (or [`END_OF_LIST`]).
    pub(super) next: Vec<u32>,
    /// Capacity of every arc as last given by the caller.
    pub(super) caps: Vec<C>,
    /// Terminal capacities `(c_s, c_t)` of every node as given by the caller (summed).
    pub(super) tweights: Vec<[C; 2]>,
    pub(super) flow: C,
    /// A solve has run and its search trees may seed [`MaxFlow::maxflow_reuse`].
    pub(super) trees_valid: bool,
    pub(super) queue_first: u32,
    pub(super) queue_last: u32,
    pub(super) orphans: VecDeque<u32>,
    pub(super) marked: Vec<u32>,
    pub(super) time: u32,
}

impl<C: Capacity> Default for MaxFlow<C> {
    fn default() -> Self {
        Self::new()
    }
}

impl<C: Capacity> fmt::Debug for MaxFlow<C> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("MaxFlow")
            .field("nodes", &self.num_nodes())
            .field("edges", &self.num_edges())
            .field("flow", &self.flow)
            .finish_non_exhaustive()
    }
}

impl<C: Capacity> MaxFlow<C> {
    /// An empty graph.
    pub fn new() -> Self {
        Self::with_capacity(0, 0)
    }

    /// An empty graph with room for `nodes` nodes and `edges` calls of
    /// [`add_edge`](Self::add_edge) before reallocating.
    pub fn with_capacity(nodes: usize, edges: usize) -> Self {
        MaxFlow {
            nodes: Vec::with_capacity(nodes),
            first: Vec::with_capacity(nodes),
            arcs: Vec::with_capacity(2 * edges),
            next: Vec::with_capacity(2 * edges),
            caps: Vec::with_capacity(2 * edges),
            tweights: Vec::with_capacity(nodes),
            flow: C::ZERO,
            trees_valid: false,
            queue_first: NONE,
            queue_last: NONE,
            orphans: VecDeque::new(),
            marked: Vec::new(),
            time: 0,
        }
    }

    /// Memory per arc (half an edge) in bytes, from the sizes of the stored records: the arc
    /// (head, residual), its list link and its original capacity. 16 for `i32`, 24 for `f64`.
    pub const fn bytes_per_arc() -> usize {
        size_of::<Arc<C>>() + size_of::<u32>() + size_of::<C>()
    }

    /// Memory per node in bytes, from the sizes of the stored records: the solver state
    /// (residual terminal capacity, parent and tree side, queue link, timestamp, distance),
    /// the head of its arc list and the caller's terminal capacities. 32 for `i32`, 44 for
    /// `f64`.
    pub const fn bytes_per_node() -> usize {
        size_of::<Node<C>>() + size_of::<u32>() + size_of::<[C; 2]>()
    }

    /// Heap bytes currently reserved by the graph (capacities of all its buffers).
    pub fn heap_bytes(&self) -> usize {
        self.nodes.capacity() * size_of::<Node<C>>()
            + self.first.capacity() * size_of::<u32>()
            + self.arcs.capacity() * size_of::<Arc<C>>()
            + self.next.capacity() * size_of::<u32>()
            + self.caps.capacity() * size_of::<C>()
            + self.tweights.capacity() * size_of::<[C; 2]>()
            + self.orphans.capacity() * size_of::<u32>()
            + self.marked.capacity() * size_of::<u32>()
    }

    /// Adds one node with no terminal capacity and returns its id.
    ///
    /// # Panics
    /// If the graph would exceed `u32::MAX − 1` nodes.
    pub fn add_node(&mut self) -> NodeId {
        self.add_nodes(1)
    }

    /// Adds `n` nodes with no terminal capacity and returns the id of the first.
    ///
    /// # Panics
    /// If the graph would exceed `u32::MAX − 1` nodes.
    pub fn add_nodes(&mut self, n: usize) -> NodeId {
        let start = self.num_nodes();
        assert!(
            start + n <= MAX_NODES,
            "MaxFlow: more than {MAX_NODES} nodes"
        );
        // New nodes are free and have no arcs yet.
        self.nodes.resize(start + n, Node::FRESH);
        self.first.resize(start + n, END_OF_LIST);
        self.tweights.resize(start + n, [C::ZERO; 2]);
        start as NodeId
    }

    /// Number of nodes (terminals excluded).
    #[inline]
    pub fn num_nodes(&self) -> usize {
        self.nodes.len()
    }

    /// Number of [`add_edge`](Self::add_edge) calls (each adds two arcs).
    #[inline]
    pub fn num_edges(&self) -> usize {
        self.arcs.len() / 2
    }

    /// Adds `cap_source` to the capacity `s → node` and `cap_sink` to `node → t`.
    ///
    /// Either may be negative (see the type's docs on terminal capacities): the change is
    /// booked as in the Boykov–Kolmogorov code, `min(c_s, c_t)` into the flow and
    /// `c_s − c_t` as the residual. After a solve the node is marked for
    /// [`maxflow_reuse`](Self::maxflow_reuse).
    ///
    /// # Panics
    /// If `node` is out of range.
    pub fn add_tweights(&mut self, node: NodeId, cap_source: C, cap_sink: C) {
        let t = &mut self.tweights[node as usize];
        t[0] += cap_source;
        t[1] += cap_sink;
        self.shift_terminal(node, cap_source, cap_sink);
        if self.trees_valid {
            self.mark_node(node);
        }
    }

    /// Replaces the total terminal capacities of `node` (`s → node` and `node → t`, the sums
    /// of all earlier [`add_tweights`](Self::add_tweights) calls) and marks the node for
    /// [`maxflow_reuse`](Self::maxflow_reuse). The current flow stays feasible: the change is
    /// applied to the node's residual and to the flow value as `add_tweights` does.
    ///
    /// # Panics
    /// If `node` is out of range.
    pub fn set_tweights(&mut self, node: NodeId, cap_source: C, cap_sink: C) {
        let t = &mut self.tweights[node as usize];
        let (dcs, dct) = (cap_source - t[0], cap_sink - t[1]);
        *t = [cap_source, cap_sink];
        self.shift_terminal(node, dcs, dct);
        self.mark_node(node);
    }

    /// Books extra terminal capacities `(dcs, dct)` of `node` like BK's `add_tweights`:
    /// with the residual `r` folded in (`r > 0` adds to `dcs`, `r < 0` to `dct`), the
    /// common part `min(dcs, dct)` becomes flow and the difference the new residual.
    #[inline]
    fn shift_terminal(&mut self, node: NodeId, mut dcs: C, mut dct: C) {
        let n = &mut self.nodes[node as usize];
        if n.tr_cap.is_positive() {
            dcs += n.tr_cap;
        } else {
            dct -= n.tr_cap;
        }
        self.flow += dcs.min_cap(dct);
        n.tr_cap = dcs - dct;
    }

    /// Adds the arc pair `i → j` (capacity `cap`) and `j → i` (capacity `rev_cap`) and
    /// returns the forward arc's id (the reverse one is `id ^ 1`). Parallel pairs are fine.
    ///
    /// Requires `i ≠ j` and `cap, rev_cap ≥ 0` (checked in debug builds only; use
    /// [`try_add_edge`](Self::try_add_edge) for unchecked input; a self loop is harmless,
    /// a negative capacity is not). After a solve both ends are
    /// marked for [`maxflow_reuse`](Self::maxflow_reuse).
    ///
    /// # Panics
    /// If `i` or `j` is out of range, or the graph would exceed `2³⁰ − 2` edges.
    pub fn add_edge(&mut self, i: NodeId, j: NodeId, cap: C, rev_cap: C) -> ArcId {
        let n = self.num_nodes();
        assert!(
            (i as usize) < n && (j as usize) < n,
            "MaxFlow::add_edge: node {} out of range for {n} nodes",
            i.max(j)
        );
        debug_assert!(i != j, "MaxFlow::add_edge: self loop at node {i}");
        debug_assert!(
            !cap.is_negative() && !rev_cap.is_negative(),
            "MaxFlow::add_edge: negative capacity ({cap:?}, {rev_cap:?})"
        );
        assert!(
            self.arcs.len() + 2 <= MAX_ARCS,
            "MaxFlow: more than {} edges",
            MAX_ARCS / 2
        );
        let a = self.arcs.len() as ArcId;
        self.arcs.push(Arc {
            head: j,
            r_cap: cap,
        });
        self.arcs.push(Arc {
            head: i,
            r_cap: rev_cap,
        });
        self.caps.push(cap);
        self.caps.push(rev_cap);
        // Each arc goes to the front of its tail's list, as in the Boykov–Kolmogorov code.
        for (tail, arc) in [(i, a), (j, a + 1)] {
            let f = &mut self.first[tail as usize];
            self.next.push(*f & FIRST_MASK);
            *f = (*f & MARK_BIT) | arc;
        }
        if self.trees_valid {
            self.mark_node(i);
            self.mark_node(j);
        }
        a
    }

    /// [`add_edge`](Self::add_edge) with its requirements checked: ids in range, `i ≠ j`,
    /// capacities finite and `≥ 0`, and room for another edge.
    pub fn try_add_edge(&mut self, i: NodeId, j: NodeId, cap: C, rev_cap: C) -> Result<ArcId> {
        let n = self.num_nodes();
        for node in [i, j] {
            if node as usize >= n {
                return Err(InferError::NodeOutOfRange {
                    node: node as usize,
                    nodes: n,
                });
            }
        }
        let edge = self.num_edges();
        if i == j {
            return Err(InferError::SelfLoop {
                edge,
                site: i as usize,
            });
        }
        for (dir, c) in [("i → j", cap), ("j → i", rev_cap)] {
            let what = || format!("capacity {dir} of max-flow edge {edge} ({i} → {j})");
            if !c.is_finite_cap() {
                return Err(InferError::NonFinite {
                    what: what(),
                    value: c.to_f64(),
                });
            }
            if c < C::ZERO {
                return Err(InferError::Negative {
                    what: what(),
                    value: c.to_f64(),
                });
            }
        }
        if self.arcs.len() + 2 > MAX_ARCS {
            return Err(InferError::TooLarge {
                reason: format!("a max-flow graph holds at most {} edges", MAX_ARCS / 2),
            });
        }
        Ok(self.add_edge(i, j, cap, rev_cap))
    }

    /// Sets the capacities of the arc pair `arc` (capacity `cap` for `arc`'s direction,
    /// `rev_cap` for its sister `arc ^ 1`) and marks both ends for
    /// [`maxflow_reuse`](Self::maxflow_reuse).
    ///
    /// The flow on the pair is kept when the new capacities allow it. When the current flow
    /// `f` along one direction exceeds the new capacity `c'`, the pair keeps `c'` and the
    /// excess `δ = f − c'` is taken out through the terminals (Kohli & Torr 2005): the source
    /// capacity of the arc's tail and the sink capacity of its head both grow by `δ`, which
    /// raises every cut by `δ`, and the flow value drops by `δ` to match, so the flow stays
    /// feasible and every cut keeps `capacity = flow + residual capacity`. Requires
    /// `cap, rev_cap ≥ 0` (checked in debug builds only).
    ///
    /// # Panics
    /// If `arc` is out of range.
    pub fn set_edge_capacity(&mut self, arc: ArcId, cap: C, rev_cap: C) {
        debug_assert!(
            !cap.is_negative() && !rev_cap.is_negative(),
            "MaxFlow::set_edge_capacity: negative capacity ({cap:?}, {rev_cap:?})"
        );
        let a = arc as usize;
        let s = a ^ 1;
        assert!(
            s < self.arcs.len(),
            "MaxFlow::set_edge_capacity: arc {arc} out of range"
        );
        let (tail, head) = (self.arcs[s].head, self.arcs[a].head);
        let mut ra = self.arcs[a].r_cap + (cap - self.caps[a]);
        let mut rs = self.arcs[s].r_cap + (rev_cap - self.caps[s]);
        self.caps[a] = cap;
        self.caps[s] = rev_cap;
        if ra < C::ZERO {
            let excess = -ra;
            ra = C::ZERO;
            rs = cap + rev_cap;
            self.return_excess(tail, head, excess);
        } else if rs < C::ZERO {
            let excess = -rs;
            rs = C::ZERO;
            ra = cap + rev_cap;
            self.return_excess(head, tail, excess);
        }
        self.arcs[a].r_cap = ra;
        self.arcs[s].r_cap = rs;
        self.mark_node(tail);
        self.mark_node(head);
    }

    /// The pair now carries `delta` less flow `from → to`, leaving `from` with an excess and
    /// `to` with a deficit. Kohli & Torr's reparametrisation: `delta` is added to both
    /// `c_s(from)` and `c_t(to)` (booked by [`shift_terminal`](Self::shift_terminal) like
    /// `add_tweights`), which restores conservation and raises every cut `(S, T)` by exactly
    /// `delta`: the withdrawn flow changes its residual capacity by `δ([from ∈ S] − [to ∈ S])`
    /// and the new terminal capacities add `δ([from ∈ T] + [to ∈ S])`. The caller's graph
    /// lacks that constant, so its flow value is `delta` less.
    fn return_excess(&mut self, from: NodeId, to: NodeId, delta: C) {
        self.shift_terminal(from, delta, C::ZERO);
        self.shift_terminal(to, C::ZERO, delta);
        self.flow -= delta;
    }

    /// Marks `node` so that [`maxflow_reuse`](Self::maxflow_reuse) revisits it. The
    /// `set_*` methods mark what they change, and after a solve so do `add_tweights` and
    /// `add_edge`; call this only after changing residuals by other means.
    ///
    /// # Panics
    /// If `node` is out of range.
    pub fn mark_node(&mut self, node: NodeId) {
        assert!(
            (node as usize) < self.num_nodes(),
            "MaxFlow::mark_node: node {node} out of range"
        );
        let f = &mut self.first[node as usize];
        if *f & MARK_BIT == 0 {
            *f |= MARK_BIT;
            self.marked.push(node);
        }
    }

    /// Removes all nodes and arcs and zeroes the flow; the buffers keep their allocations.
    pub fn reset(&mut self) {
        self.nodes.clear();
        self.first.clear();
        self.arcs.clear();
        self.next.clear();
        self.caps.clear();
        self.tweights.clear();
        self.flow = C::ZERO;
        self.trees_valid = false;
        self.queue_first = NONE;
        self.queue_last = NONE;
        self.orphans.clear();
        self.marked.clear();
        self.time = 0;
    }

    /// The flow value: after a solve, the maximum flow (= the minimum cut's capacity,
    /// including the terminal capacities booked by [`add_tweights`](Self::add_tweights));
    /// between changes and the next solve, the value of the current feasible flow.
    #[inline]
    pub fn flow(&self) -> C {
        self.flow
    }

    /// The side of the minimum cut found by the last solve: nodes in the sink search tree
    /// are on the sink side, every other node (source tree or free) on the source side, as
    /// in the Boykov–Kolmogorov code. Meaningless before the first solve, and stale after
    /// capacity changes until the next one.
    ///
    /// # Panics
    /// If `node` is out of range.
    #[inline]
    pub fn segment(&self, node: NodeId) -> Segment {
        assert!(
            (node as usize) < self.num_nodes(),
            "MaxFlow::segment: node {node} out of range"
        );
        let p = self.nodes[node as usize].parent;
        if p != FREE && p & SINK != 0 {
            Segment::Sink
        } else {
            Segment::Source
        }
    }

    /// The arcs `(i, j)` of the minimum cut: `i` on the source side, `j` on the sink side,
    /// and the arc's capacity (as given to [`add_edge`](Self::add_edge) /
    /// [`set_edge_capacity`](Self::set_edge_capacity)) positive. One entry per arc, so
    /// parallel arcs appear once each; in edge order. Their capacities plus
    /// `Σ_{i ∈ T} c_s(i) + Σ_{i ∈ S} c_t(i)` equal [`flow`](Self::flow) after a solve.
    pub fn cut_edges(&self) -> Vec<(NodeId, NodeId)> {
        self.cut_arcs()
            .into_iter()
            .map(|a| (self.arcs[a as usize ^ 1].head, self.arcs[a as usize].head))
            .collect()
    }

    /// The ids of the arcs listed by [`cut_edges`](Self::cut_edges).
    pub fn cut_arcs(&self) -> Vec<ArcId> {
        let mut out = Vec::new();
        for a in 0..self.arcs.len() {
            let tail = self.arcs[a ^ 1].head;
            let head = self.arcs[a].head;
            if self.caps[a].is_positive()
                && self.segment(tail) == Segment::Source
                && self.segment(head) == Segment::Sink
            {
                out.push(a as ArcId);
            }
        }
        out
    }

    /// `(tail, head)` of an arc.
    ///
    /// # Panics
    /// If `arc` is out of range.
    #[inline]
    pub fn arc_ends(&self, arc: ArcId) -> (NodeId, NodeId) {
        (
            self.arcs[arc as usize ^ 1].head,
            self.arcs[arc as usize].head,
        )
    }

    /// The capacity of an arc as last given by the caller.
    ///
    /// # Panics
    /// If `arc` is out of range.
    #[inline]
    pub fn capacity(&self, arc: ArcId) -> C {
        self.caps[arc as usize]
    }

    /// The residual capacity of an arc; its flow is `capacity(arc) − residual(arc)`
    /// (negative when the net flow of the pair goes the other way).
    ///
    /// # Panics
    /// If `arc` is out of range.
    #[inline]
    pub fn residual(&self, arc: ArcId) -> C {
        self.arcs[arc as usize].r_cap
    }

    /// The caller's total terminal capacities `(c_s, c_t)` of a node.
    ///
    /// # Panics
    /// If `node` is out of range.
    #[inline]
    pub fn tweights(&self, node: NodeId) -> (C, C) {
        let [s, t] = self.tweights[node as usize];
        (s, t)
    }

    /// The node's residual terminal capacity: `> 0` residual `s → node`, `< 0` residual
    /// `node → t`. Flow conservation reads
    /// `Σ out-flow − Σ in-flow = (c_s − c_t) − terminal_residual(node)`.
    ///
    /// # Panics
    /// If `node` is out of range.
    #[inline]
    pub fn terminal_residual(&self, node: NodeId) -> C {
        assert!(
            (node as usize) < self.num_nodes(),
            "MaxFlow: node {node} out of range"
        );
        self.nodes[node as usize].tr_cap
    }
}
