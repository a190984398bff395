//! The Boykov–Kolmogorov solve: growth, augmentation, adoption; fresh and reused trees.

use super::graph::{
    Arc, END_OF_LIST, FIRST_MASK, FREE, LINK_ORPHAN, LINK_TERMINAL, MARK_BIT, NONE, Node, SINK,
    parent_of,
};
use super::{Capacity, MaxFlow};

/// Distance of a node without a valid origin in the adoption stage.
const INFINITE_D: u32 = u32::MAX;

/// Whether a `parent` value puts its node in the tree `side` (free nodes are in neither).
#[inline(always)]
fn in_tree(parent: u32, side: u32) -> bool {
    parent & 1 == side && parent != FREE
}

impl<C: Capacity> MaxFlow<C> {
    // Unchecked access for the hot loops. Every index used with these comes from the
    // graph's own invariants, never from the caller: node ids stored as arc heads, queue
    // links and orphans are `< num_nodes` (`add_edge` checks its ends in all builds);
    // arc ids stored in the lists (`first`, `next`) and in parent links are
    // `< arcs.len()`, which is even, so `a ^ 1` is in range too. Debug builds (the test
    // profile included) check each access. Measured against the same code with checked
    // indexing: 5–11% of the solve time on the 512² grid and 100k-node k-NN benches.

    #[inline(always)]
    fn node(&self, i: usize) -> &Node<C> {
        debug_assert!(i < self.nodes.len());
        // SAFETY: `i < nodes.len()` by the invariants above.
        unsafe { self.nodes.get_unchecked(i) }
    }

    #[inline(always)]
    fn node_mut(&mut self, i: usize) -> &mut Node<C> {
        debug_assert!(i < self.nodes.len());
        // SAFETY: `i < nodes.len()` by the invariants above.
        unsafe { self.nodes.get_unchecked_mut(i) }
    }

    #[inline(always)]
    fn arc(&self, a: usize) -> Arc<C> {
        debug_assert!(a < self.arcs.len());
        // SAFETY: `a < arcs.len()` by the invariants above.
        unsafe { *self.arcs.get_unchecked(a) }
    }

    #[inline(always)]
    fn arc_mut(&mut self, a: usize) -> &mut Arc<C> {
        debug_assert!(a < self.arcs.len());
        // SAFETY: `a < arcs.len()` by the invariants above.
        unsafe { self.arcs.get_unchecked_mut(a) }
    }

    #[inline(always)]
    fn head(&self, a: usize) -> usize {
        self.arc(a).head as usize
    }

    #[inline(always)]
    fn r_cap(&self, a: usize) -> C {
        self.arc(a).r_cap
    }

    /// Adds `delta` to the residual of arc `a` and subtracts it from its sister's.
    #[inline(always)]
    fn push(&mut self, a: usize, delta: C) {
        let arc = self.arc_mut(a);
        let r = arc.r_cap;
        arc.r_cap = r - delta;
        let sister = self.arc_mut(a ^ 1);
        let r = sister.r_cap;
        sister.r_cap = r + delta;
    }

    /// The first arc of node `i`'s list, or [`END_OF_LIST`].
    #[inline(always)]
    fn first_arc(&self, i: usize) -> u32 {
        debug_assert!(i < self.first.len());
        // SAFETY: `i < first.len() = num_nodes` by the invariants above.
        unsafe { *self.first.get_unchecked(i) & FIRST_MASK }
    }

    /// The arc after `a` in its tail's list, or [`END_OF_LIST`].
    #[inline(always)]
    fn next_arc(&self, a: u32) -> u32 {
        debug_assert!((a as usize) < self.next.len());
        // SAFETY: `a` is an arc id, `< arcs.len() = next.len()`.
        unsafe { *self.next.get_unchecked(a as usize) }
    }
}

impl<C: Capacity> MaxFlow<C> {
    /// Computes the maximum flow with fresh search trees (every node with a residual
    /// terminal capacity becomes a root) and returns its value; the minimum cut is then
    /// available from [`segment`](Self::segment) and [`cut_edges`](Self::cut_edges).
    ///
    /// The solve continues from the current flow: calling it twice returns the same value.
    pub fn maxflow(&mut self) -> C {
        self.init_fresh();
        self.run();
        self.trees_valid = true;
        self.flow
    }

    /// Re-solves after capacity changes, reusing the flow and the search trees of the last
    /// solve (Kohli & Torr 2007): only the marked nodes (those touched by
    /// [`set_tweights`](Self::set_tweights), [`set_edge_capacity`](Self::set_edge_capacity),
    /// [`mark_node`](Self::mark_node), or `add_*` after a solve) are re-rooted, orphaned or
    /// re-activated, so the work is proportional to the effect of the change. Without a
    /// previous solve this is [`maxflow`](Self::maxflow).
    pub fn maxflow_reuse(&mut self) -> C {
        if !self.trees_valid {
            return self.maxflow();
        }
        self.init_reuse();
        self.run();
        self.flow
    }

    /// Appends `i` to the active FIFO unless it is already active.
    #[inline(always)]
    fn set_active(&mut self, i: u32) {
        if self.node(i as usize).next == NONE {
            let last = self.queue_last;
            if last != NONE {
                self.node_mut(last as usize).next = i;
            } else {
                self.queue_first = i;
            }
            self.queue_last = i;
            self.node_mut(i as usize).next = i;
        }
    }

    /// Pops active nodes until one that is still in a tree.
    #[inline(always)]
    fn next_active(&mut self) -> u32 {
        loop {
            let i = self.queue_first;
            if i == NONE {
                return NONE;
            }
            let node = self.node_mut(i as usize);
            let next = node.next;
            node.next = NONE;
            let in_a_tree = node.parent != FREE;
            if next == i {
                self.queue_first = NONE;
                self.queue_last = NONE;
            } else {
                self.queue_first = next;
            }
            if in_a_tree {
                return i;
            }
        }
    }

    /// Makes `i` an orphan of its tree, to be adopted first.
    #[inline(always)]
    fn set_orphan_front(&mut self, i: usize) {
        let p = &mut self.node_mut(i).parent;
        *p = parent_of(LINK_ORPHAN, *p & SINK);
        self.orphans.push_front(i as u32);
    }

    /// Makes `i` an orphan of its tree, to be adopted last.
    #[inline(always)]
    fn set_orphan_rear(&mut self, i: usize) {
        let p = &mut self.node_mut(i).parent;
        *p = parent_of(LINK_ORPHAN, *p & SINK);
        self.orphans.push_back(i as u32);
    }

    fn clear_marks(&mut self) {
        for &i in &self.marked {
            self.first[i as usize] &= !MARK_BIT;
        }
        self.marked.clear();
    }

    /// Fresh trees: roots are the nodes with a residual terminal capacity, all active, in
    /// node order.
    fn init_fresh(&mut self) {
        self.orphans.clear();
        self.clear_marks();
        self.time = 0;
        let mut first = NONE;
        let mut last = NONE;
        for i in 0..self.nodes.len() {
            let node = self.node_mut(i);
            let tr = node.tr_cap;
            let parent = if tr.is_positive() {
                parent_of(LINK_TERMINAL, 0)
            } else if tr.is_negative() {
                parent_of(LINK_TERMINAL, SINK)
            } else {
                FREE
            };
            *node = Node {
                tr_cap: tr,
                parent,
                next: NONE,
                ts: 0,
                dist: 1,
            };
            if parent != FREE {
                if last == NONE {
                    first = i as u32;
                } else {
                    self.node_mut(last as usize).next = i as u32;
                }
                last = i as u32;
            }
        }
        if last != NONE {
            self.node_mut(last as usize).next = last;
        }
        self.queue_first = first;
        self.queue_last = last;
    }

    /// Kohli–Torr re-initialisation: the previous trees stay; each marked node becomes a
    /// root of the tree its residual terminal capacity points to (its old children in the
    /// other tree become orphans) or, with no terminal residual, an orphan itself. Every
    /// marked node is activated, then the orphans are adopted.
    fn init_reuse(&mut self) {
        self.queue_first = NONE;
        self.queue_last = NONE;
        self.orphans.clear();
        self.tick();
        let marked = std::mem::take(&mut self.marked);
        for &i in &marked {
            let iu = i as usize;
            self.first[iu] &= !MARK_BIT;
            self.set_active(i);
            let tr = self.nodes[iu].tr_cap;
            let parent = self.nodes[iu].parent;
            if !tr.is_positive() && !tr.is_negative() {
                if parent != FREE {
                    self.set_orphan_rear(iu);
                }
                continue;
            }
            let side = if tr < C::ZERO { SINK } else { 0 };
            if !in_tree(parent, side) {
                // `i` joins (or switches to) the tree `side`: its children in the other
                // tree lose their parent, and neighbours of the other tree that have a
                // residual arc towards `i` may now reach it.
                let mut next = self.first_arc(iu);
                while next != END_OF_LIST {
                    let a = next as usize;
                    next = self.next_arc(next);
                    let j = self.head(a);
                    if self.first[j] & MARK_BIT != 0 {
                        continue;
                    }
                    let pj = self.nodes[j].parent;
                    if pj != FREE && pj >> 1 == (a ^ 1) as u32 {
                        self.set_orphan_rear(j);
                    }
                    let residual = if side == SINK {
                        self.r_cap(a ^ 1)
                    } else {
                        self.r_cap(a)
                    };
                    if in_tree(pj, side ^ 1) && residual.is_positive() {
                        self.set_active(j as u32);
                    }
                }
            }
            let time = self.time;
            let node = &mut self.nodes[iu];
            node.parent = parent_of(LINK_TERMINAL, side);
            node.ts = time;
            node.dist = 1;
        }
        self.marked = marked;
        self.marked.clear();
        self.adopt();
    }

    /// Advances the clock; on wrap-around all timestamps restart (they only order the
    /// distance estimates, and `ts == time` must mean "checked in this round").
    #[inline(always)]
    fn tick(&mut self) {
        if self.time == u32::MAX - 1 {
            for node in &mut self.nodes {
                node.ts = 0;
            }
            self.time = 0;
        }
        self.time += 1;
    }

    /// The main loop: grow from active nodes until the trees touch, augment, adopt.
    fn run(&mut self) {
        let mut current = NONE;
        loop {
            let mut i = NONE;
            if current != NONE {
                // Keep growing from the node that found the last path.
                let node = self.node_mut(current as usize);
                node.next = NONE;
                if node.parent != FREE {
                    i = current;
                }
            }
            if i == NONE {
                i = self.next_active();
                if i == NONE {
                    break;
                }
            }
            let middle = if self.node(i as usize).parent & SINK != 0 {
                self.grow::<SINK>(i as usize)
            } else {
                self.grow::<0>(i as usize)
            };
            self.tick();
            if middle != NONE {
                // `i` stays active without being queued.
                self.node_mut(i as usize).next = i;
                current = i;
                self.augment(middle as usize);
                self.adopt();
            } else {
                current = NONE;
            }
        }
    }

    /// Scans the arcs of `i`, a node of the tree `SIDE`, that have residual capacity in
    /// that tree's direction (out of `i` for the source tree, into `i` for the sink tree):
    /// free neighbours join the tree; returns the first arc found from the source tree to
    /// the sink tree, or [`NONE`].
    #[inline(always)]
    fn grow<const SIDE: u32>(&mut self, i: usize) -> u32 {
        let Node { ts, dist, .. } = *self.node(i);
        let mut next = self.first_arc(i);
        while next != END_OF_LIST {
            let a = next as usize;
            next = self.next_arc(next);
            let residual = if SIDE == SINK {
                self.r_cap(a ^ 1)
            } else {
                self.r_cap(a)
            };
            if !residual.is_positive() {
                continue;
            }
            let j = self.head(a);
            let nj = self.node_mut(j);
            if nj.parent == FREE {
                nj.parent = parent_of(a as u32 ^ 1, SIDE);
                nj.ts = ts;
                nj.dist = dist + 1;
                self.set_active(j as u32);
            } else if nj.parent & 1 != SIDE {
                return if SIDE == SINK { a as u32 ^ 1 } else { a as u32 };
            } else if nj.ts <= ts && nj.dist > dist {
                // A shorter path to the root than `j` has: take it (BK's heuristic).
                nj.parent = parent_of(a as u32 ^ 1, SIDE);
                nj.ts = ts;
                nj.dist = dist + 1;
            }
        }
        NONE
    }

    /// Pushes the bottleneck along `s → … → tail(middle) → head(middle) → … → t`; nodes
    /// whose tree arc (or terminal link) saturates become orphans.
    fn augment(&mut self, middle: usize) {
        let mut bottleneck = self.r_cap(middle);
        // Source side: the flow runs parent → child, along the sister of the parent arc.
        let mut i = self.head(middle ^ 1);
        loop {
            let link = (self.node(i).parent >> 1) as usize;
            if link == LINK_TERMINAL as usize {
                break;
            }
            bottleneck = bottleneck.min_cap(self.r_cap(link ^ 1));
            i = self.head(link);
        }
        bottleneck = bottleneck.min_cap(self.node(i).tr_cap);
        // Sink side: the flow runs child → parent, along the parent arc.
        let mut i = self.head(middle);
        loop {
            let link = (self.node(i).parent >> 1) as usize;
            if link == LINK_TERMINAL as usize {
                break;
            }
            bottleneck = bottleneck.min_cap(self.r_cap(link));
            i = self.head(link);
        }
        bottleneck = bottleneck.min_cap(-self.node(i).tr_cap);

        self.push(middle, bottleneck);
        let mut i = self.head(middle ^ 1);
        loop {
            let link = (self.node(i).parent >> 1) as usize;
            if link == LINK_TERMINAL as usize {
                break;
            }
            self.push(link ^ 1, bottleneck);
            if !self.r_cap(link ^ 1).is_positive() {
                self.set_orphan_front(i);
            }
            i = self.head(link);
        }
        let root = self.node_mut(i);
        root.tr_cap -= bottleneck;
        if !root.tr_cap.is_positive() {
            self.set_orphan_front(i);
        }
        let mut i = self.head(middle);
        loop {
            let link = (self.node(i).parent >> 1) as usize;
            if link == LINK_TERMINAL as usize {
                break;
            }
            self.push(link, bottleneck);
            if !self.r_cap(link).is_positive() {
                self.set_orphan_front(i);
            }
            i = self.head(link);
        }
        let root = self.node_mut(i);
        root.tr_cap += bottleneck;
        if !root.tr_cap.is_negative() {
            self.set_orphan_front(i);
        }
        self.flow += bottleneck;
    }

    /// Adoption stage: every orphan looks for a new parent in its own tree with a valid
    /// origin (a path to the terminal that avoids orphans); failing that it becomes free and
    /// its children become orphans.
    fn adopt(&mut self) {
        while let Some(i) = self.orphans.pop_front() {
            if self.node(i as usize).parent & SINK != 0 {
                self.process_orphan::<SINK>(i as usize);
            } else {
                self.process_orphan::<0>(i as usize);
            }
        }
    }

    /// Length of the tree path from `j` to its terminal, or [`INFINITE_D`] when it meets an
    /// orphan. Nodes checked in this round (`ts == time`) end the walk with their distance.
    #[inline(always)]
    fn origin_distance(&mut self, mut j: usize) -> u32 {
        let time = self.time;
        let mut d = 0u32;
        loop {
            let nj = self.node_mut(j);
            if nj.ts == time {
                return d + nj.dist;
            }
            let link = nj.parent >> 1;
            d += 1;
            if link == LINK_TERMINAL {
                nj.ts = time;
                nj.dist = 1;
                return d;
            }
            if link == LINK_ORPHAN {
                return INFINITE_D;
            }
            j = self.head(link as usize);
        }
    }

    /// The residual capacity that lets `j` (across arc `a0 = i → j`) be the parent of `i`
    /// in the tree `SIDE`: `i → j` in the sink tree, `j → i` in the source tree.
    #[inline(always)]
    fn toward_terminal<const SIDE: u32>(&self, a0: usize) -> C {
        if SIDE == SINK {
            self.r_cap(a0)
        } else {
            self.r_cap(a0 ^ 1)
        }
    }

    /// One orphan `i` of the tree `SIDE`.
    fn process_orphan<const SIDE: u32>(&mut self, i: usize) {
        let time = self.time;
        let mut d_min = INFINITE_D;
        let mut a0_min = NONE;
        let mut next = self.first_arc(i);
        while next != END_OF_LIST {
            let a0 = next as usize;
            next = self.next_arc(next);
            if !self.toward_terminal::<SIDE>(a0).is_positive() {
                continue;
            }
            let j = self.head(a0);
            if !in_tree(self.node(j).parent, SIDE) {
                continue;
            }
            let mut d = self.origin_distance(j);
            if d == INFINITE_D {
                continue;
            }
            if d < d_min {
                a0_min = a0 as u32;
                d_min = d;
            }
            // Record the distances along the checked path for later walks in this round.
            let mut j = j;
            while self.node(j).ts != time {
                let nj = self.node_mut(j);
                nj.ts = time;
                nj.dist = d;
                d -= 1;
                let link = nj.parent >> 1;
                j = self.head(link as usize);
            }
        }
        if a0_min != NONE {
            let ni = self.node_mut(i);
            ni.parent = parent_of(a0_min, SIDE);
            ni.ts = time;
            ni.dist = d_min + 1;
            return;
        }
        // No parent: `i` becomes free; its children are orphaned and the neighbours that
        // could grow into it are activated.
        self.node_mut(i).parent = FREE;
        let mut next = self.first_arc(i);
        while next != END_OF_LIST {
            let a0 = next as usize;
            next = self.next_arc(next);
            let j = self.head(a0);
            let pj = self.node(j).parent;
            if !in_tree(pj, SIDE) {
                continue;
            }
            if self.toward_terminal::<SIDE>(a0).is_positive() {
                self.set_active(j as u32);
            }
            let link = pj >> 1;
            if link != LINK_TERMINAL && link != LINK_ORPHAN && self.head(link as usize) == i {
                self.set_orphan_rear(j);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::rngs::ChaCha8Rng;
    use rand::{RngExt, SeedableRng};

    use super::*;
    use crate::maxflow::Segment;

    /// The state BK ends in, which `segment` relies on: every tree link is an arc out of
    /// its node into a node of the same tree with residual capacity towards the terminal,
    /// roots have terminal residual of their tree's sign, nothing is queued or orphaned,
    /// and no residual arc leaves the source tree or enters the sink tree.
    fn check_final_trees<C: Capacity>(g: &MaxFlow<C>) {
        assert!(g.orphans.is_empty());
        assert_eq!(g.queue_first, NONE);
        for i in 0..g.num_nodes() {
            let node = g.nodes[i];
            assert_eq!(node.next, NONE, "node {i} still queued");
            let tr = node.tr_cap;
            if tr.is_positive() {
                assert!(
                    in_tree(node.parent, 0),
                    "node {i} has source residual outside the source tree"
                );
            }
            if tr.is_negative() {
                assert!(
                    in_tree(node.parent, SINK),
                    "node {i} has sink residual outside the sink tree"
                );
            }
            if node.parent == FREE {
                continue;
            }
            let side = node.parent & SINK;
            let link = node.parent >> 1;
            assert_ne!(link, LINK_ORPHAN, "node {i} left an orphan");
            if link == LINK_TERMINAL {
                assert!(
                    if side == SINK {
                        tr.is_negative()
                    } else {
                        tr.is_positive()
                    },
                    "root {i}"
                );
                continue;
            }
            let a = link as usize;
            assert_eq!(
                g.arcs[a ^ 1].head as usize,
                i,
                "the parent arc of {i} starts elsewhere"
            );
            let p = g.arcs[a].head as usize;
            assert!(
                in_tree(g.nodes[p].parent, side),
                "parent {p} of {i} is in another tree"
            );
            let residual = if side == SINK {
                g.arcs[a].r_cap
            } else {
                g.arcs[a ^ 1].r_cap
            };
            assert!(residual.is_positive(), "tree arc into {i} is saturated");
        }
        for a in 0..g.arcs.len() {
            if !g.arcs[a].r_cap.is_positive() {
                continue;
            }
            let (tail, head) = (g.arcs[a ^ 1].head as usize, g.arcs[a].head as usize);
            if in_tree(g.nodes[tail].parent, 0) {
                assert!(
                    in_tree(g.nodes[head].parent, 0),
                    "residual arc {a} leaves the source tree"
                );
            }
            if in_tree(g.nodes[head].parent, SINK) {
                assert!(
                    in_tree(g.nodes[tail].parent, SINK),
                    "residual arc {a} enters the sink tree"
                );
            }
        }
    }

    fn random_graph(rng: &mut ChaCha8Rng, n: usize, m: usize) -> MaxFlow<i64> {
        let mut g = MaxFlow::new();
        g.add_nodes(n);
        for i in 0..n as u32 {
            g.add_tweights(i, rng.random_range(-5..15), rng.random_range(-5..15));
        }
        for _ in 0..m {
            let i = rng.random_range(0..n as u32);
            let j = (i + rng.random_range(1..n as u32)) % n as u32;
            g.add_edge(i, j, rng.random_range(0..10), rng.random_range(0..10));
        }
        g
    }

    #[test]
    fn trees_are_consistent_after_fresh_and_reused_solves() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..200 {
            let n = rng.random_range(2..40);
            let m = rng.random_range(0..4 * n);
            let mut g = random_graph(&mut rng, n, m);
            g.maxflow();
            check_final_trees(&g);
            for _ in 0..3 {
                for _ in 0..rng.random_range(1..6) {
                    if m > 0 && rng.random_bool(0.5) {
                        let e = rng.random_range(0..m as u32);
                        g.set_edge_capacity(
                            2 * e,
                            rng.random_range(0..10),
                            rng.random_range(0..10),
                        );
                    } else {
                        let i = rng.random_range(0..n as u32);
                        g.set_tweights(i, rng.random_range(-5..15), rng.random_range(-5..15));
                    }
                }
                g.maxflow_reuse();
                check_final_trees(&g);
            }
        }
    }

    /// The clock restarts before it wraps, and the solve is unaffected.
    #[test]
    fn clock_wrap_around() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        for _ in 0..20 {
            let mut g = random_graph(&mut rng, 30, 90);
            let mut reference = g.clone();
            let expected = reference.maxflow();
            g.init_fresh();
            g.time = u32::MAX - 3;
            for node in &mut g.nodes {
                node.ts = u32::MAX - 4;
            }
            g.run();
            g.trees_valid = true;
            assert_eq!(g.flow(), expected);
            assert!(g.time < 1000, "the clock restarted");
            check_final_trees(&g);
        }
    }

    /// Free nodes go to the source side; nodes of the sink tree to the sink side.
    #[test]
    fn segments_follow_the_trees() {
        let mut g = MaxFlow::<i32>::new();
        g.add_nodes(3);
        g.add_tweights(0, 0, 4);
        g.add_edge(1, 0, 2, 0);
        assert_eq!(g.maxflow(), 0);
        assert_eq!(g.segment(0), Segment::Sink);
        assert_eq!(g.segment(1), Segment::Sink, "node 1 reaches t through 0");
        assert_eq!(g.segment(2), Segment::Source, "a free node");
    }
}
