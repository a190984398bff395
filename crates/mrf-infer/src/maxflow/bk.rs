//! The Boykov–Kolmogorov solve: growth, augmentation, adoption; fresh and reused trees.

use super::graph::{FIRST_MASK, MARK_BIT, NONE, Node, ORPHAN, TERMINAL};
use super::{Capacity, MaxFlow};

/// Distance of a node without a valid origin in the adoption stage.
const INFINITE_D: u32 = u32::MAX;

impl<C: Capacity> MaxFlow<C> {
    /// Computes the maximum flow with fresh search trees (every node with a residual
    /// terminal capacity becomes a root) and returns its value; the minimum cut is then
    /// available from [`segment`](Self::segment) and [`cut_edges`](Self::cut_edges).
    ///
    /// The solve continues from the current flow: calling it twice returns the same value.
    /// The first call also builds the adjacency array (a counting sort of the arcs by
    /// tail), as does the first call after new nodes or edges.
    pub fn maxflow(&mut self) -> C {
        self.build_adjacency();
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
        self.build_adjacency();
        self.init_reuse();
        self.run();
        self.flow
    }

    #[inline(always)]
    fn range(&self, i: u32) -> (usize, usize) {
        let i = i as usize;
        (
            (self.nodes[i].first & FIRST_MASK) as usize,
            (self.nodes[i + 1].first & FIRST_MASK) as usize,
        )
    }

    /// Appends `i` to the active FIFO unless it is already active.
    #[inline(always)]
    fn set_active(&mut self, i: u32) {
        if self.nodes[i as usize].next == NONE {
            if self.queue_last != NONE {
                self.nodes[self.queue_last as usize].next = i;
            } else {
                self.queue_first = i;
            }
            self.queue_last = i;
            self.nodes[i as usize].next = i;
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
            let next = self.nodes[i as usize].next;
            if next == i {
                self.queue_first = NONE;
                self.queue_last = NONE;
            } else {
                self.queue_first = next;
            }
            self.nodes[i as usize].next = NONE;
            if self.nodes[i as usize].parent != NONE {
                return i;
            }
        }
    }

    #[inline(always)]
    fn set_orphan_front(&mut self, i: u32) {
        self.nodes[i as usize].parent = ORPHAN;
        self.orphans.push_front(i);
    }

    #[inline(always)]
    fn set_orphan_rear(&mut self, i: u32) {
        self.nodes[i as usize].parent = ORPHAN;
        self.orphans.push_back(i);
    }

    fn clear_marks(&mut self) {
        for &i in &self.marked {
            self.nodes[i as usize].first &= !MARK_BIT;
        }
        self.marked.clear();
    }

    /// Fresh trees: roots are the nodes with a residual terminal capacity, all active.
    fn init_fresh(&mut self) {
        self.queue_first = NONE;
        self.queue_last = NONE;
        self.orphans.clear();
        self.clear_marks();
        self.time = 0;
        for i in 0..self.num_nodes() as u32 {
            let node = &mut self.nodes[i as usize];
            node.next = NONE;
            node.ts = 0;
            let tr = node.tr_cap;
            if tr.is_positive() {
                node.set_sink(false);
                node.parent = TERMINAL;
                node.dist = 1;
                self.set_active(i);
            } else if tr < C::ZERO {
                node.set_sink(true);
                node.parent = TERMINAL;
                node.dist = 1;
                self.set_active(i);
            } else {
                node.parent = NONE;
            }
        }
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
            self.nodes[iu].first &= !MARK_BIT;
            self.set_active(i);
            let tr = self.nodes[iu].tr_cap;
            let parent = self.nodes[iu].parent;
            if !tr.is_positive() && !(tr < C::ZERO) {
                if parent != NONE {
                    self.set_orphan_rear(i);
                }
                continue;
            }
            let to_sink = tr < C::ZERO;
            if parent == NONE || self.nodes[iu].is_sink() != to_sink {
                self.nodes[iu].set_sink(to_sink);
                let (start, end) = self.range(i);
                for k in start..end {
                    let a = self.adj[k] as usize;
                    let j = self.arcs[a].head as usize;
                    let nj = self.nodes[j];
                    if nj.first & MARK_BIT != 0 {
                        continue;
                    }
                    if nj.parent == (a ^ 1) as u32 {
                        self.set_orphan_rear(j as u32);
                    }
                    // A neighbour in the other tree with a residual arc towards `i` may
                    // now reach it.
                    let residual = if to_sink {
                        self.arcs[a ^ 1].r_cap
                    } else {
                        self.arcs[a].r_cap
                    };
                    if nj.parent != NONE && nj.is_sink() != to_sink && residual.is_positive() {
                        self.set_active(j as u32);
                    }
                }
            }
            let node = &mut self.nodes[iu];
            node.parent = TERMINAL;
            node.ts = self.time;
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
                self.nodes[current as usize].next = NONE;
                if self.nodes[current as usize].parent != NONE {
                    i = current;
                }
            }
            if i == NONE {
                i = self.next_active();
                if i == NONE {
                    break;
                }
            }
            let middle = if self.nodes[i as usize].is_sink() {
                self.grow_sink(i)
            } else {
                self.grow_source(i)
            };
            self.tick();
            if middle != NONE {
                // `i` stays active without being queued.
                self.nodes[i as usize].next = i;
                current = i;
                self.augment(middle);
                self.adopt();
            } else {
                current = NONE;
            }
        }
    }

    /// Scans the arcs out of source-tree node `i`: free heads join the tree; returns the
    /// first arc into the sink tree, or [`NONE`].
    #[inline(always)]
    fn grow_source(&mut self, i: u32) -> u32 {
        let (start, end) = self.range(i);
        let Node { ts, dist, .. } = self.nodes[i as usize];
        for k in start..end {
            let a = self.adj[k];
            let arc = self.arcs[a as usize];
            if !arc.r_cap.is_positive() {
                continue;
            }
            let j = arc.head;
            let nj = &mut self.nodes[j as usize];
            if nj.parent == NONE {
                nj.set_sink(false);
                nj.parent = a ^ 1;
                nj.ts = ts;
                nj.dist = dist + 1;
                self.set_active(j);
            } else if nj.is_sink() {
                return a;
            } else if nj.ts <= ts && nj.dist > dist {
                // A shorter path to the root than `j` has: adopt it (BK's heuristic).
                nj.parent = a ^ 1;
                nj.ts = ts;
                nj.dist = dist + 1;
            }
        }
        NONE
    }

    /// Scans the arcs into sink-tree node `i`; returns the first arc from the source tree.
    #[inline(always)]
    fn grow_sink(&mut self, i: u32) -> u32 {
        let (start, end) = self.range(i);
        let Node { ts, dist, .. } = self.nodes[i as usize];
        for k in start..end {
            let a = self.adj[k];
            if !self.arcs[(a ^ 1) as usize].r_cap.is_positive() {
                continue;
            }
            let j = self.arcs[a as usize].head;
            let nj = &mut self.nodes[j as usize];
            if nj.parent == NONE {
                nj.set_sink(true);
                nj.parent = a ^ 1;
                nj.ts = ts;
                nj.dist = dist + 1;
                self.set_active(j);
            } else if !nj.is_sink() {
                return a ^ 1;
            } else if nj.ts <= ts && nj.dist > dist {
                nj.parent = a ^ 1;
                nj.ts = ts;
                nj.dist = dist + 1;
            }
        }
        NONE
    }

    /// Pushes the bottleneck along `s → … → tail(middle) → head(middle) → … → t`; nodes
    /// whose tree arc (or terminal link) saturates become orphans.
    fn augment(&mut self, middle: u32) {
        let m = middle as usize;
        let mut bottleneck = self.arcs[m].r_cap;
        // Source side: the flow runs parent → child, along the sister of the parent arc.
        let mut i = self.arcs[m ^ 1].head as usize;
        loop {
            let p = self.nodes[i].parent;
            if p == TERMINAL {
                break;
            }
            bottleneck = bottleneck.min_cap(self.arcs[p as usize ^ 1].r_cap);
            i = self.arcs[p as usize].head as usize;
        }
        bottleneck = bottleneck.min_cap(self.nodes[i].tr_cap);
        // Sink side: the flow runs child → parent, along the parent arc.
        let mut i = self.arcs[m].head as usize;
        loop {
            let p = self.nodes[i].parent;
            if p == TERMINAL {
                break;
            }
            bottleneck = bottleneck.min_cap(self.arcs[p as usize].r_cap);
            i = self.arcs[p as usize].head as usize;
        }
        bottleneck = bottleneck.min_cap(-self.nodes[i].tr_cap);

        self.arcs[m ^ 1].r_cap += bottleneck;
        self.arcs[m].r_cap -= bottleneck;
        let mut i = self.arcs[m ^ 1].head as usize;
        loop {
            let p = self.nodes[i].parent;
            if p == TERMINAL {
                break;
            }
            let p = p as usize;
            self.arcs[p].r_cap += bottleneck;
            self.arcs[p ^ 1].r_cap -= bottleneck;
            if !self.arcs[p ^ 1].r_cap.is_positive() {
                self.set_orphan_front(i as u32);
            }
            i = self.arcs[p].head as usize;
        }
        self.nodes[i].tr_cap -= bottleneck;
        if !self.nodes[i].tr_cap.is_positive() {
            self.set_orphan_front(i as u32);
        }
        let mut i = self.arcs[m].head as usize;
        loop {
            let p = self.nodes[i].parent;
            if p == TERMINAL {
                break;
            }
            let p = p as usize;
            self.arcs[p ^ 1].r_cap += bottleneck;
            self.arcs[p].r_cap -= bottleneck;
            if !self.arcs[p].r_cap.is_positive() {
                self.set_orphan_front(i as u32);
            }
            i = self.arcs[p].head as usize;
        }
        self.nodes[i].tr_cap += bottleneck;
        if !(self.nodes[i].tr_cap < C::ZERO) {
            self.set_orphan_front(i as u32);
        }
        self.flow += bottleneck;
    }

    /// Adoption stage: every orphan looks for a new parent in its own tree with a valid
    /// origin (a path to the terminal that avoids orphans); failing that it becomes free and
    /// its children become orphans.
    fn adopt(&mut self) {
        while let Some(i) = self.orphans.pop_front() {
            if self.nodes[i as usize].is_sink() {
                self.process_orphan::<true>(i);
            } else {
                self.process_orphan::<false>(i);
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
            let nj = &mut self.nodes[j];
            if nj.ts == time {
                return d + nj.dist;
            }
            let a = nj.parent;
            d += 1;
            if a == TERMINAL {
                nj.ts = time;
                nj.dist = 1;
                return d;
            }
            if a == ORPHAN {
                return INFINITE_D;
            }
            j = self.arcs[a as usize].head as usize;
        }
    }

    /// One orphan of the sink tree (`SINK`) or of the source tree.
    fn process_orphan<const SINK: bool>(&mut self, i: u32) {
        let (start, end) = self.range(i);
        let time = self.time;
        let mut d_min = INFINITE_D;
        let mut a0_min = NONE;
        for k in start..end {
            let a0 = self.adj[k] as usize;
            // A parent must keep a residual path towards the orphan's terminal: `i → j` in
            // the sink tree, `j → i` in the source tree.
            let residual = if SINK {
                self.arcs[a0].r_cap
            } else {
                self.arcs[a0 ^ 1].r_cap
            };
            if !residual.is_positive() {
                continue;
            }
            let j = self.arcs[a0].head as usize;
            let nj = &self.nodes[j];
            if nj.is_sink() != SINK || nj.parent == NONE {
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
            while self.nodes[j].ts != time {
                let nj = &mut self.nodes[j];
                nj.ts = time;
                nj.dist = d;
                d -= 1;
                j = self.arcs[nj.parent as usize].head as usize;
            }
        }
        let iu = i as usize;
        if a0_min != NONE {
            let ni = &mut self.nodes[iu];
            ni.parent = a0_min;
            ni.ts = time;
            ni.dist = d_min + 1;
            return;
        }
        // No parent: `i` becomes free; its children are orphaned and the neighbours that
        // could grow into it are activated.
        self.nodes[iu].parent = NONE;
        for k in start..end {
            let a0 = self.adj[k] as usize;
            let j = self.arcs[a0].head as usize;
            let nj = self.nodes[j];
            if nj.is_sink() != SINK || nj.parent == NONE {
                continue;
            }
            let residual = if SINK {
                self.arcs[a0].r_cap
            } else {
                self.arcs[a0 ^ 1].r_cap
            };
            if residual.is_positive() {
                self.set_active(j as u32);
            }
            let pa = nj.parent;
            if pa != TERMINAL && pa != ORPHAN && self.arcs[pa as usize].head as usize == iu {
                self.set_orphan_rear(j as u32);
            }
        }
    }
}
