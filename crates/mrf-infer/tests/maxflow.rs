//! `MaxFlow`: flow values against petgraph's `dinics` and brute-force minimum cuts, the
//! max-flow / min-cut certificate (conservation, capacity bounds, no residual arc across the
//! cut), reuse of search trees after capacity changes, and `reset`.

use mrf_infer::{ArcId, Capacity, InferError, MaxFlow, NodeId, Segment};
use petgraph::Graph;
use petgraph::algo::dinics;
use proptest::prelude::*;

const _: () = {
    const fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<MaxFlow<i32>>();
    assert_send_sync::<MaxFlow<i64>>();
    assert_send_sync::<MaxFlow<f64>>();
};

/// A max-flow instance as plain data: terminal capacities per node (either sign) and arc
/// pairs `(i, j, cap i→j, cap j→i)`, possibly parallel and possibly zero.
#[derive(Clone, Debug)]
struct Instance<T = i64> {
    tweights: Vec<(T, T)>,
    edges: Vec<(u32, u32, T, T)>,
}

impl Instance {
    fn map<C>(&self, f: impl Fn(i64) -> C) -> Instance<C> {
        Instance {
            tweights: self.tweights.iter().map(|&(s, t)| (f(s), f(t))).collect(),
            edges: self
                .edges
                .iter()
                .map(|&(i, j, c, r)| (i, j, f(c), f(r)))
                .collect(),
        }
    }
}

impl<C: Capacity> Instance<C> {
    /// Sum of all capacity magnitudes, the scale of rounding errors.
    fn magnitude(&self) -> f64 {
        let tw: f64 = self
            .tweights
            .iter()
            .map(|&(s, t)| s.to_f64().abs() + t.to_f64().abs())
            .sum();
        tw + self
            .edges
            .iter()
            .map(|&(_, _, c, r)| c.to_f64() + r.to_f64())
            .sum::<f64>()
    }
}

fn instance(
    max_nodes: usize,
    max_edges: usize,
    neg_tweights: bool,
) -> impl Strategy<Value = Instance> {
    (2..=max_nodes).prop_flat_map(move |n| {
        let lo = if neg_tweights { -6i64 } else { 0 };
        let tw = prop::collection::vec((lo..20i64, lo..20i64), n);
        let edge = (0..n as u32, 0..n as u32, 0..12i64, 0..12i64).prop_filter_map(
            "self loop",
            |(i, j, c, r)| {
                (i != j).then_some((i, j, if c < 3 { 0 } else { c }, if r < 6 { 0 } else { r }))
            },
        );
        let edges = prop::collection::vec(edge, 0..=max_edges);
        (tw, edges).prop_map(|(tweights, edges)| Instance { tweights, edges })
    })
}

fn build<C: Capacity>(inst: &Instance<C>) -> (MaxFlow<C>, Vec<ArcId>) {
    let mut g = MaxFlow::<C>::new();
    g.add_nodes(inst.tweights.len());
    for (i, &(s, t)) in inst.tweights.iter().enumerate() {
        g.add_tweights(i as NodeId, s, t);
    }
    let arcs = inst
        .edges
        .iter()
        .map(|&(i, j, c, r)| g.add_edge(i, j, c, r))
        .collect();
    (g, arcs)
}

/// Minimum over all 2ⁿ source sets of `Σ_{i∈T} c_s(i) + Σ_{i∈S} c_t(i) + Σ_{i∈S, j∈T} c(i,j)`.
fn brute_force_min_cut(inst: &Instance) -> i64 {
    let n = inst.tweights.len();
    (0u32..1 << n)
        .map(|sink_set| {
            let in_t = |i: u32| sink_set >> i & 1 == 1;
            let mut cost = 0;
            for (i, &(s, t)) in inst.tweights.iter().enumerate() {
                cost += if in_t(i as u32) { s } else { t };
            }
            for &(i, j, c, r) in &inst.edges {
                match (in_t(i), in_t(j)) {
                    (false, true) => cost += c,
                    (true, false) => cost += r,
                    _ => {}
                }
            }
            cost
        })
        .min()
        .unwrap()
}

/// petgraph's Dinic on the same network with the terminal capacities shifted to be
/// non-negative (`c_s + k`, `c_t + k` adds `k` to every cut) and given to `to_measure`
/// (petgraph's flow types are unsigned or float); returns the shifted value and the shift.
fn dinics_shifted<C: Capacity, M>(inst: &Instance<C>, to_measure: impl Fn(C) -> M) -> (M, C)
where
    M: petgraph::algo::PositiveMeasure + std::ops::Sub<Output = M>,
{
    let n = inst.tweights.len();
    let mut net = Graph::<(), M>::new();
    let nodes: Vec<_> = (0..n + 2).map(|_| net.add_node(())).collect();
    let (s, t) = (nodes[n], nodes[n + 1]);
    let mut shift = C::ZERO;
    for (i, &(cs, ct)) in inst.tweights.iter().enumerate() {
        let k = (-cs.min_cap(ct)).positive_part();
        shift += k;
        net.add_edge(s, nodes[i], to_measure(cs + k));
        net.add_edge(nodes[i], t, to_measure(ct + k));
    }
    for &(i, j, c, r) in &inst.edges {
        net.add_edge(nodes[i as usize], nodes[j as usize], to_measure(c));
        net.add_edge(nodes[j as usize], nodes[i as usize], to_measure(r));
    }
    (dinics(&net, s, t).0, shift)
}

fn dinics_value(inst: &Instance) -> i64 {
    let (flow, shift) = dinics_shifted(inst, |c| c as u64);
    flow as i64 - shift
}

fn dinics_value_f64(inst: &Instance<f64>) -> f64 {
    let (flow, shift) = dinics_shifted(inst, |c| c);
    flow - shift
}

/// Checks the max-flow / min-cut certificate of a solved graph against the capacities it
/// was given (read back through the public accessors), with tolerance `tol`:
/// capacity bounds, conservation, no residual capacity across the reported cut, and the
/// flow value equal to the cut's capacity.
fn check_certificate<C: Capacity>(g: &MaxFlow<C>, tol: f64) {
    let n = g.num_nodes();
    let mut net_out = vec![0.0f64; n];
    for a in 0..2 * g.num_edges() as ArcId {
        let (tail, head) = g.arc_ends(a);
        let (r, c, c_rev) = (
            g.residual(a).to_f64(),
            g.capacity(a).to_f64(),
            g.capacity(a ^ 1).to_f64(),
        );
        assert!(
            r >= -tol && r <= c + c_rev + tol,
            "arc {a}: residual {r} outside [0, {}]",
            c + c_rev
        );
        net_out[tail as usize] += c - r;
        if g.segment(tail) == Segment::Source && g.segment(head) == Segment::Sink {
            assert!(r <= tol, "arc {a} crosses the cut with residual {r}");
        }
    }
    let mut cut = 0.0;
    for i in 0..n as NodeId {
        let (cs, ct) = g.tweights(i);
        let tr = g.terminal_residual(i).to_f64();
        let net = cs.to_f64() - ct.to_f64() - tr;
        assert!(
            (net_out[i as usize] - net).abs() <= tol,
            "node {i}: conservation {} vs {net}",
            net_out[i as usize]
        );
        match g.segment(i) {
            Segment::Source => {
                assert!(
                    tr >= -tol,
                    "source-side node {i} has residual {tr} to the sink"
                );
                cut += ct.to_f64();
            }
            Segment::Sink => {
                assert!(
                    tr <= tol,
                    "sink-side node {i} has residual {tr} from the source"
                );
                cut += cs.to_f64();
            }
        }
    }
    for (i, j) in g.cut_edges() {
        assert_eq!(
            (g.segment(i), g.segment(j)),
            (Segment::Source, Segment::Sink)
        );
    }
    cut += g
        .cut_arcs()
        .iter()
        .map(|&a| g.capacity(a).to_f64())
        .sum::<f64>();
    let flow = g.flow().to_f64();
    assert!(
        (flow - cut).abs() <= tol * (1.0 + cut.abs()),
        "flow {flow} vs cut capacity {cut}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn integer_flow_matches_brute_force_and_dinics(inst in instance(9, 30, true)) {
        let expected = brute_force_min_cut(&inst);
        let (mut g, _) = build(&inst.map(|x| x as i32));
        prop_assert_eq!(g.maxflow() as i64, expected);
        prop_assert_eq!(g.flow() as i64, expected);
        check_certificate(&g, 0.0);
        prop_assert_eq!(dinics_value(&inst), expected);
        let (mut g64, _) = build(&inst);
        prop_assert_eq!(g64.maxflow(), expected);
        check_certificate(&g64, 0.0);
    }

    #[test]
    fn larger_integer_graphs_match_dinics(inst in instance(60, 240, true)) {
        let (mut g, _) = build(&inst);
        let flow = g.maxflow();
        prop_assert_eq!(flow, dinics_value(&inst));
        check_certificate(&g, 0.0);
        // A second solve continues from the maximum flow and finds nothing more.
        prop_assert_eq!(g.maxflow(), flow);
    }

    #[test]
    fn float_flow_matches_dinics(inst in instance(40, 160, true), seed in 0u64..1000) {
        // Irrational-looking scales and mixed magnitudes exercise rounding in residuals.
        let factor = [0.1, 1.0 / 3.0, 1e-7, 12345.678][(seed % 4) as usize];
        let finst = inst.map(|x| x as f64 * factor * (1.0 + x.rem_euclid(7) as f64 * 0.013));
        let (mut g, _) = build(&finst);
        let flow = g.maxflow();
        let oracle = dinics_value_f64(&finst);
        let tol = 1e-12 * finst.magnitude();
        prop_assert!((flow - oracle).abs() <= tol, "{flow} vs {oracle}");
        check_certificate(&g, tol);
    }

    #[test]
    fn reuse_after_changes_equals_fresh_solve(
        inst in instance(30, 120, true),
        changes in prop::collection::vec((0usize..1000, -6i64..20, -6i64..20, any::<bool>()), 1..25),
        rounds in 1usize..4,
    ) {
        let (mut g, arcs) = build(&inst);
        g.maxflow();
        let mut current = inst.clone();
        let per_round = changes.len().div_ceil(rounds);
        for round in changes.chunks(per_round) {
            for &(k, x, y, edge) in round {
                if edge && !current.edges.is_empty() {
                    let e = k % current.edges.len();
                    let (c, r) = (x.max(0), y.max(0));
                    current.edges[e].2 = c;
                    current.edges[e].3 = r;
                    g.set_edge_capacity(arcs[e], c, r);
                } else {
                    let i = k % current.tweights.len();
                    current.tweights[i] = (x, y);
                    g.set_tweights(i as NodeId, x, y);
                }
            }
            let reused = g.maxflow_reuse();
            let (mut fresh, _) = build(&current);
            prop_assert_eq!(reused, fresh.maxflow());
            check_certificate(&g, 0.0);
        }
    }

    #[test]
    fn reuse_after_adding_edges_and_nodes(inst in instance(20, 60, false), extra in instance(20, 60, false)) {
        let (mut g, _) = build(&inst);
        g.maxflow();
        let base = g.add_nodes(3);
        let mut all = inst.clone();
        all.tweights.extend([(4, 0), (0, 5), (2, 2)]);
        g.add_tweights(base, 4, 0);
        g.add_tweights(base + 1, 0, 5);
        g.add_tweights(base + 2, 2, 2);
        let n = all.tweights.len() as u32;
        for &(i, j, c, r) in &extra.edges {
            let (i, j) = (i % n, (i % n + 1 + j % (n - 1)) % n);
            all.edges.push((i, j, c, r));
            g.add_edge(i, j, c, r);
        }
        prop_assert_eq!(g.maxflow_reuse(), dinics_value(&all));
        check_certificate(&g, 0.0);
    }

    #[test]
    fn reset_then_rebuild_gives_the_same_cut(inst in instance(25, 80, true), other in instance(25, 80, true)) {
        let (mut g, _) = build(&inst.map(|x| x as i32));
        let flow = g.maxflow();
        let segments: Vec<_> = (0..g.num_nodes() as NodeId).map(|i| g.segment(i)).collect();
        let cut = g.cut_edges();
        // Something else in between, then the first graph again.
        g.reset();
        prop_assert_eq!((g.num_nodes(), g.num_edges(), g.flow()), (0, 0, 0));
        refill(&mut g, &other);
        g.maxflow();
        g.reset();
        refill(&mut g, &inst);
        prop_assert_eq!(g.maxflow(), flow);
        prop_assert_eq!((0..g.num_nodes() as NodeId).map(|i| g.segment(i)).collect::<Vec<_>>(), segments);
        prop_assert_eq!(g.cut_edges(), cut);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Capacities spanning 10⁻³⁰⁰…10³⁰⁰ (plus subnormals and zeros): the solve terminates,
    /// no residual capacity crosses the cut, and the flow equals the cut's capacity up to
    /// rounding relative to the largest capacity.
    #[test]
    fn float_extreme_magnitudes_terminate(
        inst in instance(30, 120, false),
        exponents in prop::collection::vec(-300.0f64..300.0, 64),
    ) {
        let mut k = 0usize;
        let mut next = |x: i64| {
            k += 1;
            match x % 4 {
                0 => 0.0,
                1 => f64::from_bits(1 + k as u64),
                _ => x as f64 * 10f64.powf(exponents[k % exponents.len()]),
            }
        };
        let finst = Instance {
            tweights: inst.tweights.iter().map(|&(s, t)| (next(s), next(t))).collect(),
            edges: inst.edges.iter().map(|&(i, j, c, r)| (i, j, next(c), next(r))).collect(),
        };
        let (mut g, _) = build(&finst);
        let flow = g.maxflow();
        prop_assert!(flow.is_finite() && flow >= 0.0);
        let largest = finst
            .edges
            .iter()
            .map(|e| e.2.max(e.3))
            .chain(finst.tweights.iter().map(|t| t.0.max(t.1)))
            .fold(0.0, f64::max);
        check_certificate(&g, 1e-9 * largest);
    }
}

fn refill(g: &mut MaxFlow<i32>, inst: &Instance) {
    g.add_nodes(inst.tweights.len());
    for (i, &(s, t)) in inst.tweights.iter().enumerate() {
        g.add_tweights(i as NodeId, s as i32, t as i32);
    }
    for &(i, j, c, r) in &inst.edges {
        g.add_edge(i, j, c as i32, r as i32);
    }
}

/// A 4-connected grid with random capacities: deep trees, many orphans.
#[test]
fn grid_matches_dinics() {
    use rand::rngs::ChaCha8Rng;
    use rand::{RngExt, SeedableRng};
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (w, h) = (40u32, 30u32);
    let mut inst = Instance {
        tweights: Vec::new(),
        edges: Vec::new(),
    };
    for _ in 0..w * h {
        let x = rng.random_range(-30i64..30);
        inst.tweights.push(if x > 0 { (x, 0) } else { (0, -x) });
    }
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            if x + 1 < w {
                inst.edges
                    .push((p, p + 1, rng.random_range(0..25), rng.random_range(0..25)));
            }
            if y + 1 < h {
                inst.edges
                    .push((p, p + w, rng.random_range(0..25), rng.random_range(0..25)));
            }
        }
    }
    let (mut g, _) = build(&inst.map(|x| x as i32));
    assert_eq!(g.maxflow() as i64, dinics_value(&inst));
    check_certificate(&g, 0.0);
}

#[test]
fn empty_and_unchanged_graphs() {
    let mut g = MaxFlow::<f64>::default();
    assert_eq!(g.maxflow(), 0.0);
    assert_eq!(g.maxflow_reuse(), 0.0);
    assert!(g.cut_edges().is_empty());
    let a = g.add_node();
    let b = g.add_node();
    g.add_tweights(a, 2.0, 0.0);
    g.add_tweights(b, 0.0, 3.0);
    g.add_edge(a, b, 1.5, 0.0);
    assert_eq!(g.maxflow_reuse(), 1.5);
    // Nothing changed: the reused trees are already maximal.
    assert_eq!(g.maxflow_reuse(), 1.5);
    assert_eq!(g.maxflow(), 1.5);
}

#[test]
fn two_node_example() {
    let mut g = MaxFlow::<i32>::new();
    let a = g.add_nodes(2);
    g.add_tweights(a, 5, 1);
    g.add_tweights(a + 1, 2, 6);
    let e = g.add_edge(a, a + 1, 3, 4);
    // Cuts: {a,b}|∅: 1+6 = 7; ∅|{a,b}: 5+2 = 7; {a}|{b}: 1+2+3 = 6; {b}|{a}: 5+6+4 = 15.
    assert_eq!(g.maxflow(), 6);
    assert_eq!(g.cut_edges(), vec![(a, a + 1)]);
    assert_eq!(g.cut_arcs(), vec![e]);
    assert_eq!(g.arc_ends(e ^ 1), (a + 1, a));
}

/// Lowering an edge below its flow sends the excess back (Kohli–Torr reparametrisation).
#[test]
fn lowering_a_saturated_edge_below_its_flow() {
    let mut g = MaxFlow::<i64>::new();
    g.add_nodes(2);
    g.add_tweights(0, 5, 0);
    g.add_tweights(1, 0, 5);
    let e = g.add_edge(0, 1, 5, 0);
    assert_eq!(g.maxflow(), 5);
    g.set_edge_capacity(e, 2, 0);
    assert_eq!(
        g.flow(),
        2,
        "the flow drops to what the lowered edge still carries"
    );
    assert_eq!(g.maxflow_reuse(), 2);
    g.set_edge_capacity(e, 9, 1);
    assert_eq!(g.maxflow_reuse(), 5);
    g.set_tweights(1, 0, 3);
    assert_eq!(g.maxflow_reuse(), 3);
    check_certificate(&g, 0.0);
}

#[test]
fn infinite_float_capacities_terminate() {
    let mut g = MaxFlow::<f64>::new();
    g.add_nodes(3);
    g.add_tweights(0, f64::INFINITY, 0.0);
    g.add_tweights(2, 0.0, 1.5);
    g.add_edge(0, 1, f64::INFINITY, 0.0);
    g.add_edge(1, 2, 0.25, 0.0);
    g.add_edge(0, 2, 1e-300, 0.0);
    assert_eq!(g.maxflow(), 0.25 + 1e-300);
    assert_eq!(g.segment(1), Segment::Source);
    assert_eq!(g.segment(2), Segment::Sink);
    g.add_tweights(1, 0.0, f64::INFINITY);
    assert_eq!(g.maxflow_reuse(), f64::INFINITY);
}

#[test]
fn try_add_edge_rejects_bad_input() {
    let mut g = MaxFlow::<f64>::new();
    g.add_nodes(2);
    assert!(matches!(
        g.try_add_edge(0, 2, 1.0, 0.0),
        Err(InferError::NodeOutOfRange { node: 2, nodes: 2 })
    ));
    assert!(matches!(
        g.try_add_edge(1, 1, 1.0, 0.0),
        Err(InferError::SelfLoop { site: 1, .. })
    ));
    assert!(matches!(
        g.try_add_edge(0, 1, -1.0, 0.0),
        Err(InferError::Negative { .. })
    ));
    assert!(matches!(
        g.try_add_edge(0, 1, 1.0, f64::NAN),
        Err(InferError::NonFinite { .. })
    ));
    assert_eq!(g.num_edges(), 0);
    assert_eq!(g.try_add_edge(0, 1, 1.0, 0.0).unwrap(), 0);
    assert_eq!(g.try_add_edge(1, 0, 1.0, 0.0).unwrap(), 2);
}

#[test]
fn rounding_of_integer_capacities() {
    assert_eq!(i32::from_f64(2.5), 3);
    assert_eq!(i32::from_f64(-2.5), -3);
    assert_eq!(i32::from_f64(1e20), i32::MAX);
    assert_eq!(i64::from_f64(f64::NAN), 0);
    assert_eq!(f64::from_f64(0.1), 0.1);
}

#[test]
fn memory_per_arc_and_node() {
    assert!(
        MaxFlow::<i32>::bytes_per_arc() <= 16,
        "{}",
        MaxFlow::<i32>::bytes_per_arc()
    );
    assert!(
        MaxFlow::<i32>::bytes_per_node() <= 32,
        "{}",
        MaxFlow::<i32>::bytes_per_node()
    );
}
