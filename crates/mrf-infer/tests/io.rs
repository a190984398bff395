//! File formats: golden files whose meaning is derived by hand, round trips (write → read
//! gives the model back, energies of random labellings agree), flow values against
//! petgraph's `dinics`, every class of malformed input reported as a `Parse` error at the
//! right line, gzip input recognised by its magic bytes, and parsers that never panic on
//! arbitrary bytes or mutated files.

use std::io::Write;
use std::path::{Path, PathBuf};

use flate2::Compression;
use flate2::write::GzEncoder;
use mrf_infer::{
    DimacsArc, DimacsProblem, Edge, InferError, Label, PairwiseCost, PairwiseMrf, UaiOptions,
    ZeroCost, parse_dimacs, parse_mrf, parse_uai, read_dimacs, read_model, read_mrf, read_uai,
    write_dimacs, write_mrf, write_uai,
};
use petgraph::Graph;
use petgraph::algo::dinics;
use proptest::prelude::*;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

const LN2: f64 = std::f64::consts::LN_2;
const LN10: f64 = std::f64::consts::LN_10;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut enc = GzEncoder::new(Vec::new(), Compression::default());
    enc.write_all(bytes).unwrap();
    enc.finish().unwrap()
}

/// The `Parse` error of a result, or a panic naming what came instead.
fn parse_err<T: std::fmt::Debug>(r: mrf_infer::Result<T>) -> mrf_infer::ParseError {
    match r {
        Err(InferError::Parse(p)) => p,
        other => panic!("expected a parse error, got {other:?}"),
    }
}

/// Asserts that `text` fails with a parse error at `line` whose message contains `needle`.
fn assert_fails<T: std::fmt::Debug>(
    parse: impl Fn(&[u8]) -> mrf_infer::Result<T>,
    text: &str,
    line: usize,
    needle: &str,
) {
    let e = parse_err(parse(text.as_bytes()));
    assert_eq!(e.file, "input", "{text:?}");
    assert_eq!(e.line, line, "{text:?} → {e}");
    assert!(
        e.message.contains(needle),
        "{text:?} → {e}, expected a message containing {needle:?}"
    );
}

fn dimacs(bytes: &[u8]) -> mrf_infer::Result<DimacsProblem> {
    parse_dimacs(bytes, "input")
}

fn mrf(bytes: &[u8]) -> mrf_infer::Result<PairwiseMrf> {
    parse_mrf(bytes, "input")
}

fn uai(bytes: &[u8]) -> mrf_infer::Result<mrf_infer::UaiModel> {
    parse_uai(bytes, "input", &UaiOptions::default())
}

/// Every joint labelling of a small model, in lexicographic order.
fn all_labellings(m: &PairwiseMrf) -> Vec<Vec<Label>> {
    let mut out = vec![vec![]];
    for p in 0..m.num_sites() {
        out = out
            .into_iter()
            .flat_map(|x| {
                (0..m.num_labels(p) as Label).map(move |a| {
                    let mut y = x.clone();
                    y.push(a);
                    y
                })
            })
            .collect();
    }
    out
}

fn random_labelling(m: &PairwiseMrf, rng: &mut ChaCha8Rng) -> Vec<Label> {
    (0..m.num_sites())
        .map(|p| rng.random_range(0..m.num_labels(p) as Label))
        .collect()
}

/// Maximum flow by petgraph's Dinic on the network exactly as the file gives it (arcs into
/// the source, out of the sink, self loops and direct s → t arcs included).
fn dinics_flow(p: &DimacsProblem) -> f64 {
    let mut g = Graph::<(), f64>::new();
    let nodes: Vec<_> = (0..p.nodes).map(|_| g.add_node(())).collect();
    for a in &p.arcs {
        g.add_edge(nodes[a.from as usize], nodes[a.to as usize], a.capacity);
    }
    dinics(&g, nodes[p.source as usize], nodes[p.sink as usize]).0
}

fn dinics_flow_int(p: &DimacsProblem) -> u64 {
    let mut g = Graph::<(), u64>::new();
    let nodes: Vec<_> = (0..p.nodes).map(|_| g.add_node(())).collect();
    for a in &p.arcs {
        g.add_edge(
            nodes[a.from as usize],
            nodes[a.to as usize],
            a.capacity as u64,
        );
    }
    dinics(&g, nodes[p.source as usize], nodes[p.sink as usize]).0
}

// ---------------------------------------------------------------------------------------
// DIMACS
// ---------------------------------------------------------------------------------------

#[test]
fn dimacs_golden_file() {
    let p = read_dimacs(data("tiny.max")).unwrap();
    assert_eq!(p.nodes, 4);
    assert_eq!((p.source, p.sink), (0, 3));
    assert_eq!(p.arcs.len(), 9);
    assert_eq!(
        p.arcs[0],
        DimacsArc {
            from: 0,
            to: 1,
            capacity: 3.0
        }
    );
    assert!(p.integral);
    // The file's comment derives a maximum flow of 6, one unit of it on the direct arc.
    let (mut g, direct) = p.to_maxflow::<i32>();
    assert_eq!(direct, 1.0);
    assert_eq!(g.maxflow() as f64 + direct, 6.0);
    let (mut g, direct) = p.try_to_maxflow::<f64>().unwrap();
    assert_eq!(g.maxflow() + direct, 6.0);
    assert_eq!(dinics_flow(&p), 6.0);
}

#[test]
fn dimacs_decimal_capacities() {
    // s = 1, t = 3; the only path s → 2 → t carries min(0.75, 1.25) = 0.75, plus the direct
    // arc's 0.5: 1.25. Capacities in every accepted notation.
    let text = "p max 3 3\nn 3 t\nn 1 s\na 1 2 7.5e-1\na 2 3 1.25\na 1 3 .5\n";
    let p = dimacs(text.as_bytes()).unwrap();
    assert!(!p.integral);
    assert_eq!((p.source, p.sink), (0, 2));
    let (mut g, direct) = p.to_maxflow::<f64>();
    assert_eq!(g.maxflow() + direct, 1.25);
    // An integer capacity type cannot represent 0.75.
    assert!(matches!(
        p.try_to_maxflow::<i64>(),
        Err(InferError::InvalidParameter { .. })
    ));
}

#[test]
fn dimacs_try_to_maxflow_checks_sums() {
    // Each capacity fits i32, their sum into node 2 does not.
    let big = i32::MAX as f64;
    let p = DimacsProblem {
        nodes: 3,
        source: 0,
        sink: 2,
        arcs: vec![
            DimacsArc {
                from: 0,
                to: 1,
                capacity: big,
            },
            DimacsArc {
                from: 0,
                to: 1,
                capacity: big,
            },
            DimacsArc {
                from: 1,
                to: 2,
                capacity: 1.0,
            },
        ],
        integral: true,
    };
    assert!(p.try_to_maxflow::<i32>().is_err());
    let (mut g, _) = p.try_to_maxflow::<i64>().unwrap();
    assert_eq!(g.maxflow(), 1);
    // Finite capacities whose sum overflows f64.
    let mut huge = p.clone();
    huge.integral = false;
    for a in &mut huge.arcs[..2] {
        a.capacity = f64::MAX;
    }
    assert!(huge.try_to_maxflow::<f64>().is_err());
}

#[test]
fn dimacs_invalid_problems_are_rejected_by_check() {
    let ok = DimacsProblem {
        nodes: 2,
        source: 0,
        sink: 1,
        arcs: vec![DimacsArc {
            from: 0,
            to: 1,
            capacity: 1.0,
        }],
        integral: true,
    };
    assert!(ok.check().is_ok());
    let mut bad = ok.clone();
    bad.sink = 0;
    assert!(bad.check().is_err());
    let mut bad = ok.clone();
    bad.arcs[0].to = 2;
    assert!(bad.check().is_err());
    let mut bad = ok.clone();
    bad.arcs[0].capacity = -1.0;
    assert!(matches!(bad.check(), Err(InferError::Negative { .. })));
    let mut bad = ok.clone();
    bad.arcs[0].capacity = f64::NAN;
    assert!(matches!(bad.check(), Err(InferError::NonFinite { .. })));
    let mut bad = ok.clone();
    bad.arcs[0].capacity = 0.5;
    assert!(
        bad.check().is_err(),
        "integral set with a fractional capacity"
    );
    let dir = tempfile::tempdir().unwrap();
    assert!(write_dimacs(dir.path().join("x.max"), &bad).is_err());
    assert!(!dir.path().join("x.max").exists());
}

#[test]
fn dimacs_malformed_inputs() {
    let head = "p max 3 2\nn 1 s\nn 3 t\n";
    let cases: &[(String, usize, &str)] = &[
        // Missing or misplaced `p` line.
        ("c nothing\n".into(), 2, "without a `p max N M` line"),
        ("".into(), 1, "without a `p max N M` line"),
        ("n 1 s\n".into(), 1, "before the `p max N M` line"),
        (
            "a 1 2 3\np max 3 1\n".into(),
            1,
            "arc before the `p max N M` line",
        ),
        (
            format!("{head}p max 3 2\n"),
            4,
            "a second `p` line (the first is on line 1)",
        ),
        ("p min 3 2\n".into(), 1, "expected problem type `max`"),
        ("p max 3\n".into(), 1, "expected `p max N M`"),
        // Bad counts.
        ("p max x 2\n".into(), 1, "expected a node count N"),
        ("p max 3 -2\n".into(), 1, "expected an arc count M"),
        ("p max 1 0\n".into(), 1, "at least a source and a sink"),
        ("p max 99999999999999 1\n".into(), 1, "nodes cannot fit"),
        (
            "p max 99999999999999999999999 1\n".into(),
            1,
            "expected a node count",
        ),
        ("p max 3 99999999999999\n".into(), 1, "arcs cannot fit"),
        // Truncated: fewer arcs than declared, reported at the line of end of file.
        (
            format!("{head}a 1 2 1\n"),
            5,
            "expected 2 arcs (declared on line 1), found 1",
        ),
        (format!("{head}a 1 2 1"), 5, "expected 2 arcs"),
        (
            format!("{head}a 1 2 1\na 2 3 1\na 1 3 1\n"),
            6,
            "more arcs than the 2 declared",
        ),
        // Negative, non-finite and malformed capacities.
        (format!("{head}a 1 2 -3\n"), 4, "non-negative capacity"),
        (format!("{head}a 1 2 nan\n"), 4, "finite number"),
        (format!("{head}a 1 2 inf\n"), 4, "finite number"),
        (format!("{head}a 1 2 -inf\n"), 4, "finite number"),
        (format!("{head}a 1 2 1e999\n"), 4, "finite number"),
        (format!("{head}a 1 2 three\n"), 4, "expected a number"),
        (format!("{head}a 1 2\n"), 4, "four fields"),
        (format!("{head}a 1 2 3 4\n"), 4, "four fields"),
        // Ids out of range.
        (
            format!("{head}a 1 4 1\n"),
            4,
            "node id 4 out of range 1..=3",
        ),
        (format!("{head}a 0 2 1\n"), 4, "node id 0 out of range"),
        (format!("{head}a 1 x 1\n"), 4, "expected a node id"),
        ("p max 3 0\nn 5 s\n".into(), 2, "node id 5 out of range"),
        // Source and sink.
        (
            "p max 3 0\nn 1 s\nn 2 s\n".into(),
            3,
            "a second source (the first is on line 2)",
        ),
        ("p max 3 0\nn 3 t\nn 2 t\n".into(), 3, "a second sink"),
        (
            "p max 3 0\nn 1 s\nn 1 t\n".into(),
            3,
            "node 1 is both source and sink",
        ),
        ("p max 3 0\nn 1 x\n".into(), 2, "expected `s` or `t`"),
        (
            "p max 3 0\nn 1\n".into(),
            2,
            "expected `n ID s` or `n ID t`",
        ),
        ("p max 3 0\nn 1 s\n".into(), 3, "without a sink"),
        ("p max 3 0\nn 1 t\n".into(), 3, "without a source"),
        // Unknown lines and bytes.
        (
            format!("{head}x 1 2\n"),
            4,
            "expected a line starting with `c`, `p`, `n` or `a`",
        ),
        (format!("{head}\u{1}\n"), 4, "expected a line starting with"),
        (format!("{head}arc 1 2 3\n"), 4, "expected `a U V CAP`"),
    ];
    for (text, line, needle) in cases {
        assert_fails(dimacs, text, *line, needle);
    }
    // Invalid UTF-8 in a capacity.
    let mut bytes = head.as_bytes().to_vec();
    bytes.extend_from_slice(b"a 1 2 \xff\xfe\n");
    assert_eq!(parse_err(dimacs(&bytes)).line, 4);
}

#[test]
fn dimacs_tolerates_blank_lines_crlf_and_parallel_arcs() {
    let text = "c x\r\n\r\np max 2 2\r\n  n 1 s\r\nn 2 t\r\n\r\na 1 2 1\r\na 1 2 2\r\n";
    let p = dimacs(text.as_bytes()).unwrap();
    assert_eq!(p.arcs.len(), 2);
    let (mut g, direct) = p.to_maxflow::<i64>();
    assert_eq!(g.maxflow() as f64 + direct, 3.0);
}

#[test]
fn dimacs_gzip_is_recognised_by_magic_bytes() {
    let plain = std::fs::read(data("tiny.max")).unwrap();
    let want = read_dimacs(data("tiny.max")).unwrap();
    assert_eq!(dimacs(&gzip(&plain)).unwrap(), want);
    let dir = tempfile::tempdir().unwrap();
    // Gzip under a name that does not say so, and plain text under one that does.
    let disguised = dir.path().join("disguised.max");
    std::fs::write(&disguised, gzip(&plain)).unwrap();
    assert_eq!(read_dimacs(&disguised).unwrap(), want);
    let honest = dir.path().join("plain.max.gz");
    std::fs::write(&honest, &plain).unwrap();
    assert_eq!(read_dimacs(&honest).unwrap(), want);
    // Two concatenated gzip members are one stream (`cat a.gz b.gz`).
    let (a, b) = plain.split_at(plain.len() / 2);
    let mut two = gzip(a);
    two.extend(gzip(b));
    assert_eq!(dimacs(&two).unwrap(), want);
    // The writer compresses `.gz` paths.
    let out = dir.path().join("out.max.gz");
    write_dimacs(&out, &want).unwrap();
    assert_eq!(&std::fs::read(&out).unwrap()[..2], &[0x1f, 0x8b]);
    assert_eq!(read_dimacs(&out).unwrap(), want);
    // A corrupt stream is a parse error, not an I/O error or a panic.
    let mut corrupt = gzip(&plain);
    let mid = corrupt.len() / 2;
    corrupt[mid] ^= 0xff;
    corrupt.truncate(corrupt.len() - 3);
    assert!(matches!(dimacs(&corrupt), Err(InferError::Parse(_))));
}

#[test]
fn dimacs_missing_file_is_an_io_error() {
    let r = read_dimacs("/nonexistent/dir/x.max");
    assert!(matches!(r, Err(InferError::Io { .. })), "{r:?}");
    let p = read_dimacs(data("tiny.max")).unwrap();
    assert!(matches!(
        write_dimacs("/nonexistent/dir/x.max", &p),
        Err(InferError::Io { .. })
    ));
}

fn random_dimacs(rng: &mut ChaCha8Rng, integral: bool) -> DimacsProblem {
    let nodes = rng.random_range(2..9usize);
    let source = rng.random_range(0..nodes as u32);
    let sink = (source + rng.random_range(1..nodes as u32)) % nodes as u32;
    let arcs = (0..rng.random_range(0..30))
        .map(|_| DimacsArc {
            from: rng.random_range(0..nodes as u32),
            to: rng.random_range(0..nodes as u32),
            capacity: if integral {
                rng.random_range(0..20u32) as f64
            } else {
                rng.random_range(0.0..10.0)
            },
        })
        .collect();
    let mut p = DimacsProblem {
        nodes,
        source,
        sink,
        arcs,
        integral: false,
    };
    p.integral = p.arcs.iter().all(|a| a.capacity.fract() == 0.0);
    p
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// write → read gives the problem back, and the flow network built from it has the
    /// maximum flow Dinic finds on the arcs as listed.
    #[test]
    fn dimacs_round_trip_and_flow(seed in any::<u64>(), integral in any::<bool>()) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let p = random_dimacs(&mut rng, integral);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.max");
        write_dimacs(&path, &p).unwrap();
        let q = read_dimacs(&path).unwrap();
        prop_assert_eq!(&q, &p);
        if integral {
            let (mut g, direct) = q.try_to_maxflow::<i64>().unwrap();
            prop_assert_eq!(g.maxflow() as u64 + direct as u64, dinics_flow_int(&q));
        } else {
            let (mut g, direct) = q.try_to_maxflow::<f64>().unwrap();
            let want = dinics_flow(&q);
            prop_assert!((g.maxflow() + direct - want).abs() <= 1e-9 * (1.0 + want));
        }
        // Nothing but the file itself is left in the folder.
        prop_assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}

// ---------------------------------------------------------------------------------------
// .mrf
// ---------------------------------------------------------------------------------------

#[test]
fn mrf_golden_file() {
    let m = read_mrf(data("tiny.mrf")).unwrap();
    assert_eq!(m.num_sites(), 3);
    assert_eq!(m.max_labels(), 3);
    assert_eq!(
        m.cost(),
        &PairwiseCost::TruncatedLinear {
            lambda: 2.0,
            truncation: 1.5
        }
    );
    assert_eq!(m.edges(), &[Edge::new(0, 1, 1.0), Edge::new(1, 2, 0.5)]);
    // The energies derived in the file's comment.
    assert_eq!(m.energy(&[0, 1, 2]).unwrap(), 3.0);
    assert_eq!(m.energy(&[0, 0, 0]).unwrap(), 5.5);
    assert_eq!(m.energy(&[2, 0, 2]).unwrap(), 8.0);
    assert_eq!(m.energy(&[1, 1, 1]).unwrap(), 2.0);
    assert_eq!(
        read_model(data("tiny.mrf")).unwrap().unary_all(),
        m.unary_all()
    );
}

#[test]
fn mrf_all_cost_kinds_and_empty_models() {
    let t = "mrf 1\nsites 2\nlabels 4\nedges 1\npairwise trunc_quadratic -1.5 4\nunary\n\
             0 0 0 0\n0 0 0 0\nedges_list\n0 1 2\nend\n";
    let m = mrf(t.as_bytes()).unwrap();
    // V(0, 3) = w·λ·min(9, 4) = 2·(−1.5)·4.
    assert_eq!(m.energy(&[0, 3]).unwrap(), -12.0);
    assert_eq!(m.energy(&[1, 2]).unwrap(), -3.0);
    let t = "mrf 1\nsites 2\nlabels 2\nedges 1\npairwise potts 3\nunary\n1 2\n3 4\n\
             edges_list\n0 1 0.5\nend\nc trailing comment\n\n";
    let m = mrf(t.as_bytes()).unwrap();
    assert_eq!(m.energy(&[0, 1]).unwrap(), 1.0 + 4.0 + 1.5);
    let t = "mrf 1\nsites 0\nlabels 1\nedges 0\npairwise potts 1\nunary\nedges_list\nend\n";
    let m = mrf(t.as_bytes()).unwrap();
    assert_eq!(m.num_sites(), 0);
    assert_eq!(m.energy(&[]).unwrap(), 0.0);
}

/// A valid 12-site `.mrf` text for the truncation tests.
fn twelve_sites(unary_lines: usize, tail: &str) -> String {
    let mut s = String::from("mrf 1\nsites 12\nlabels 2\nedges 1\npairwise potts 1\nunary\n");
    for _ in 0..unary_lines {
        s.push_str("0 1\n");
    }
    s.push_str(tail);
    s
}

#[test]
fn mrf_malformed_inputs() {
    let head = "mrf 1\nsites 3\nlabels 2\nedges 2\npairwise potts 1\nunary\n0 1\n1 0\n0 0\n";
    let cases: &[(String, usize, &str)] = &[
        // Truncated unary block: at end of file (line 14 = 13 lines + 1) and at a keyword.
        (
            twelve_sites(7, ""),
            14,
            "expected 12 unary lines (one per site), found 7",
        ),
        (
            twelve_sites(7, "edges_list\n0 1 1\nend\n"),
            14,
            "expected 12 unary lines (one per site), found 7 before `edges_list`",
        ),
        // Headers.
        (
            "".into(),
            1,
            "expected the header `mrf 1`, found the end of file",
        ),
        ("c only\n".into(), 2, "expected the header `mrf 1`"),
        ("mrf 2\n".into(), 1, "unsupported .mrf version `2`"),
        ("MRF 1\n".into(), 1, "expected the header `mrf 1`"),
        ("mrf 1\nlabels 2\n".into(), 2, "expected `sites <count>`"),
        ("mrf 1\nsites\n".into(), 2, "expected `sites <count>`"),
        // Bad counts.
        (
            "mrf 1\nsites x\n".into(),
            2,
            "expected a non-negative integer sites count",
        ),
        (
            "mrf 1\nsites -3\n".into(),
            2,
            "expected a non-negative integer sites count",
        ),
        (
            "mrf 1\nsites 99999999999999\n".into(),
            2,
            "sites cannot fit",
        ),
        (
            "mrf 1\nsites 3\nlabels 0\n".into(),
            3,
            "labels must be at least 1",
        ),
        (
            "mrf 1\nsites 3\nlabels 99999999999\n".into(),
            3,
            "labels cannot fit",
        ),
        (
            "mrf 1\nsites 4000000000\nlabels 4000000000\n".into(),
            3,
            "cannot fit",
        ),
        (
            "mrf 1\nsites 3\nlabels 2\nedges 99999999999\n".into(),
            4,
            "edges cannot fit",
        ),
        // Pairwise line.
        (
            "mrf 1\nsites 3\nlabels 2\nedges 0\npairwise ising 1\n".into(),
            5,
            "expected `pairwise potts LAMBDA`",
        ),
        (
            "mrf 1\nsites 3\nlabels 2\nedges 0\npairwise potts\n".into(),
            5,
            "expected `pairwise potts",
        ),
        (
            "mrf 1\nsites 3\nlabels 2\nedges 0\npairwise potts 1 2\n".into(),
            5,
            "expected `pairwise potts",
        ),
        (
            "mrf 1\nsites 3\nlabels 2\nedges 0\npairwise potts nan\n".into(),
            5,
            "λ: expected a finite number",
        ),
        (
            "mrf 1\nsites 3\nlabels 2\nedges 0\npairwise trunc_linear 1 inf\n".into(),
            5,
            "truncation T: expected a finite number",
        ),
        (
            "mrf 1\nsites 3\nlabels 2\nedges 0\npairwise trunc_linear 1 -1\n".into(),
            5,
            "truncation T ≥ 0",
        ),
        (
            "mrf 1\nsites 3\nlabels 2\nedges 0\npairwise potts 1\nedges_list\n".into(),
            6,
            "expected `unary`",
        ),
        // Unary lines.
        (
            "mrf 1\nsites 3\nlabels 2\nedges 0\npairwise potts 1\nunary\n0 1 2\n".into(),
            7,
            "expected 2 unary costs for site 0, found 3",
        ),
        (
            "mrf 1\nsites 3\nlabels 2\nedges 0\npairwise potts 1\nunary\n0 1\n5\n".into(),
            8,
            "expected 2 unary costs for site 1, found 1",
        ),
        (
            "mrf 1\nsites 3\nlabels 2\nedges 0\npairwise potts 1\nunary\n0 nan\n".into(),
            7,
            "unary cost 1 of site 0: expected a finite number",
        ),
        (
            "mrf 1\nsites 3\nlabels 2\nedges 0\npairwise potts 1\nunary\ninf 0\n".into(),
            7,
            "expected a finite number",
        ),
        (
            "mrf 1\nsites 3\nlabels 2\nedges 0\npairwise potts 1\nunary\n0 1e400\n".into(),
            7,
            "expected a finite number",
        ),
        // Edge lines: truncated, out of range, i < j violated, bad weights.
        (
            format!("{head}edges_list\n0 1 1\n"),
            12,
            "expected 2 edge lines `i j w`, found 1 before the end of file",
        ),
        (
            format!("{head}edges_list\n0 1 1\nend\n"),
            12,
            "expected 2 edge lines `i j w`, found 1 before `end`",
        ),
        (
            format!("{head}edges_list\n0 3 1\n"),
            11,
            "site 3 out of range 0..3",
        ),
        (
            format!("{head}edges_list\n2 1 1\n"),
            11,
            "expected i < j, found i = 2, j = 1",
        ),
        (
            format!("{head}edges_list\n1 1 1\n"),
            11,
            "expected i < j, found i = 1, j = 1",
        ),
        (
            format!("{head}edges_list\n0 1 nan\n"),
            11,
            "edge weight: expected a finite number",
        ),
        (
            format!("{head}edges_list\n0 1\n"),
            11,
            "expected an edge line `i j w`",
        ),
        (
            format!("{head}edges_list\n-1 1 1\n"),
            11,
            "expected a site index",
        ),
        // After the edges.
        (
            format!("{head}edges_list\n0 1 1\n1 2 1\n"),
            13,
            "expected `end`, found the end of file",
        ),
        (
            format!("{head}edges_list\n0 1 1\n1 2 1\nend\n0 1 1\n"),
            14,
            "expected nothing after `end`",
        ),
        (
            format!("{head}edges_list\n0 1 1\n1 2 1\n2 0 1\n"),
            13,
            "expected `end`",
        ),
    ];
    for (text, line, needle) in cases {
        assert_fails(mrf, text, *line, needle);
    }
}

/// A random model with uniform labels and a Potts or truncated cost, with awkward numbers.
fn random_mrf_model(rng: &mut ChaCha8Rng) -> PairwiseMrf {
    let n = rng.random_range(0..7usize);
    let l = rng.random_range(1..5u32);
    let awkward = |rng: &mut ChaCha8Rng| -> f64 {
        match rng.random_range(0..6) {
            0 => rng.random_range(-5i32..6) as f64,
            1 => 1.0 / rng.random_range(1..10) as f64,
            2 => rng.random_range(-1.0..1.0) * 1e-300,
            3 => rng.random_range(-1.0..1.0) * 1e20,
            4 => -0.0,
            _ => rng.random_range(-10.0..10.0),
        }
    };
    let unary = (0..n * l as usize).map(|_| awkward(rng)).collect();
    let edges = if n >= 2 {
        (0..rng.random_range(0..10))
            .filter_map(|_| {
                let i = rng.random_range(0..n as u32);
                let j = rng.random_range(0..n as u32);
                (i != j).then(|| Edge::new(i, j, awkward(rng)))
            })
            .collect()
    } else {
        vec![]
    };
    let lambda = awkward(rng);
    let truncation = rng.random_range(0.0..10.0);
    let cost = match rng.random_range(0..3) {
        0 => PairwiseCost::Potts { lambda },
        1 => PairwiseCost::TruncatedLinear { lambda, truncation },
        _ => PairwiseCost::TruncatedQuadratic { lambda, truncation },
    };
    PairwiseMrf::uniform(n, l, unary, edges, cost).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// write → read reproduces the model bit for bit (edges written `i < j`).
    #[test]
    fn mrf_round_trip_is_exact(seed in any::<u64>(), gz in any::<bool>()) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let m = random_mrf_model(&mut rng);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(if gz { "m.mrf.gz" } else { "m.mrf" });
        write_mrf(&path, &m).unwrap();
        let r = read_model(&path).unwrap();
        prop_assert_eq!(r.num_sites(), m.num_sites());
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        prop_assert_eq!(bits(r.unary_all()), bits(m.unary_all()));
        prop_assert_eq!(r.cost(), m.cost());
        for (a, b) in r.edges().iter().zip(m.edges()) {
            prop_assert_eq!((a.i, a.j), (b.i.min(b.j), b.i.max(b.j)));
            prop_assert_eq!(a.weight.to_bits(), b.weight.to_bits());
        }
        prop_assert_eq!(r.edges().len(), m.edges().len());
        for _ in 0..5 {
            let x = random_labelling(&m, &mut rng);
            prop_assert_eq!(r.energy(&x).unwrap(), m.energy(&x).unwrap());
        }
    }
}

#[test]
fn mrf_writer_replaces_infinite_truncation_and_rejects_other_costs() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.mrf");
    let unary: Vec<f64> = (0..12).map(|k| (k % 5) as f64).collect();
    let edges = vec![Edge::new(0, 1, 1.0), Edge::new(2, 1, 0.5)];
    for cost in [
        PairwiseCost::TruncatedLinear {
            lambda: 1.5,
            truncation: f64::INFINITY,
        },
        PairwiseCost::TruncatedQuadratic {
            lambda: 0.5,
            truncation: f64::INFINITY,
        },
    ] {
        let m = PairwiseMrf::uniform(3, 4, unary.clone(), edges.clone(), cost).unwrap();
        write_mrf(&path, &m).unwrap();
        let r = read_mrf(&path).unwrap();
        for x in all_labellings(&m) {
            assert_eq!(r.energy(&x).unwrap(), m.energy(&x).unwrap(), "{x:?}");
        }
    }
    let table = PairwiseMrf::uniform(
        3,
        4,
        unary.clone(),
        edges.clone(),
        PairwiseCost::Table {
            labels: 4,
            values: vec![0.0; 16],
        },
    )
    .unwrap();
    assert!(matches!(
        write_mrf(&path, &table),
        Err(InferError::InvalidParameter { .. })
    ));
    let ragged = PairwiseMrf::new(
        vec![2, 3],
        vec![0.0; 5],
        vec![],
        PairwiseCost::Potts { lambda: 1.0 },
    )
    .unwrap();
    assert!(matches!(
        write_mrf(&path, &ragged),
        Err(InferError::InvalidParameter { .. })
    ));
}

#[test]
fn mrf_gzip_variants() {
    let plain = std::fs::read(data("tiny.mrf")).unwrap();
    let want = read_mrf(data("tiny.mrf")).unwrap();
    let got = mrf(&gzip(&plain)).unwrap();
    assert_eq!(got.unary_all(), want.unary_all());
    assert_eq!(got.edges(), want.edges());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tiny.mrf.gz");
    std::fs::write(&path, gzip(&plain)).unwrap();
    assert_eq!(read_model(&path).unwrap().edges(), want.edges());
}

// ---------------------------------------------------------------------------------------
// UAI
// ---------------------------------------------------------------------------------------

#[test]
fn uai_golden_file() {
    // tests/data/tiny.uai, by hand. Variables x0, x1 ∈ {0,1}, x2 ∈ {0,1,2}; costs −ln f:
    //   f0(x0)     = [0.5, 0.25]                → [ln 2, ln 4]
    //   f1(x0,x1)  = [[1, 0.5], [0.5, 1]]       → [[0, ln 2], [ln 2, 0]]
    //   f2(x1,x2)  = [[1, 0, 0.5], [0.25, 1, 2]] → [[0, ∞, ln 2], [ln 4, 0, −ln 2]]
    //   f3(x0,x1)  = [[2, 1], [1, 2]]           → [[−ln 2, 0], [0, −ln 2]]  (same scope as f1)
    //   f4()       = [0.5]                      → the constant ln 2
    //   f5(x2)     = [1, 1, 0.1]                → [0, 0, ln 10]
    let m = read_uai(data("tiny.uai"), &UaiOptions::default()).unwrap();
    assert_eq!(m.mrf.label_counts(), &[2, 2, 3]);
    assert_eq!(m.mrf.edges().len(), 3, "f1 and f3 are parallel edges");
    assert!((m.constant - LN2).abs() < 1e-15);
    assert_eq!(m.zero_entries, 1);
    // Auto hard cost: 1 + max_f hi_f + Σ_f (hi_f − lo_f) with hi = ln 10 (f5) and spans
    // ln 2 (f0) + ln 2 (f1) + 3 ln 2 (f2: −ln 2 … ln 4) + ln 2 (f3) + ln 10 (f5).
    let h = 1.0 + 2.0 * LN10 + 6.0 * LN2;
    assert!((m.hard_cost.unwrap() - h).abs() < 1e-12);
    let e = |x: &[Label]| m.mrf.energy(x).unwrap();
    // E(0,0,0) = ln 2 + 0 + 0 − ln 2 + 0.
    assert!(e(&[0, 0, 0]).abs() < 1e-15);
    // E(1,1,2) = ln 4 + 0 − ln 2 − ln 2 + ln 10.
    assert!((e(&[1, 1, 2]) - LN10).abs() < 1e-14);
    // E(0,0,1) = ln 2 + 0 + H − ln 2 + 0: the zero entry of f2.
    assert!((e(&[0, 0, 1]) - h).abs() < 1e-12);
    // The hard cost dominates: every labelling using it costs more than every other.
    let all = all_labellings(&m.mrf);
    let feasible_max = all
        .iter()
        .filter(|x| x[1..] != [0, 1])
        .map(|x| e(x))
        .fold(f64::MIN, f64::max);
    let infeasible_min = all
        .iter()
        .filter(|x| x[1..] == [0, 1])
        .map(|x| e(x))
        .fold(f64::MAX, f64::min);
    assert!(infeasible_min > feasible_max);
    // A fixed hard cost.
    let fixed = UaiOptions {
        zero_cost: ZeroCost::Fixed(1e9),
        ..UaiOptions::default()
    };
    let m9 = read_uai(data("tiny.uai"), &fixed).unwrap();
    assert_eq!(m9.hard_cost, Some(1e9));
    assert!((m9.mrf.energy(&[0, 0, 1]).unwrap() - 1e9).abs() < 1e-6);
    // read_model drops the constant and keeps the energies.
    let r = read_model(data("tiny.uai")).unwrap();
    assert_eq!(r.energy(&[1, 1, 2]).unwrap(), e(&[1, 1, 2]));
}

#[test]
fn uai_options_are_checked() {
    for h in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let o = UaiOptions {
            zero_cost: ZeroCost::Fixed(h),
            ..UaiOptions::default()
        };
        assert!(matches!(
            parse_uai(&b"MARKOV 0 0"[..], "input", &o),
            Err(InferError::InvalidParameter { .. })
        ));
    }
}

#[test]
fn uai_repeated_variable_is_a_unary_diagonal_and_tokens_ignore_lines() {
    // f(x0, x0) over L = 2 is evaluated only at (0,0) and (1,1): costs [0, ln 2]; the
    // off-diagonal zero can never be reached and is not a zero entry.
    let text = "MARKOV 1 2 1 2 0 0 4 1 0 0 0.5";
    let m = uai(text.as_bytes()).unwrap();
    assert!(m.mrf.edges().is_empty());
    assert_eq!(m.zero_entries, 0);
    assert_eq!(m.mrf.unary(0)[0], 0.0);
    assert!((m.mrf.unary(0)[1] - LN2).abs() < 1e-15);
}

#[test]
fn uai_pairwise_tables_have_the_last_variable_fastest() {
    // Scope (1, 0) with L1 = 3, L0 = 2: entry k is (x1, x0) = (k / 2, k % 2).
    let text = "MARKOV\n2\n2 3\n1\n2 1 0\n6\n1 2 3 4 5 6\n";
    let m = uai(text.as_bytes()).unwrap();
    for x1 in 0..3u32 {
        for x0 in 0..2u32 {
            let want = -((x1 * 2 + x0 + 1) as f64).ln();
            let got = m.mrf.energy(&[x0, x1]).unwrap();
            assert!((got - want).abs() < 1e-15, "{x0} {x1}");
        }
    }
}

#[test]
fn uai_malformed_inputs() {
    let ok_head = "MARKOV\n2\n2 2\n2\n1 0\n2 0 1\n";
    let cases: &[(String, usize, &str)] = &[
        (
            "".into(),
            1,
            "expected the network type `MARKOV`, found the end of file",
        ),
        (
            "BAYES\n".into(),
            1,
            "found `BAYES` (only Markov networks are read)",
        ),
        // Bad counts.
        ("MARKOV\nx\n".into(), 2, "expected the number of variables"),
        ("MARKOV\n99999999999999\n".into(), 2, "cannot fit"),
        ("MARKOV\n2\n2 0\n".into(), 3, "variable 1 has cardinality 0"),
        ("MARKOV\n2\n2 99999999999\n".into(), 3, "cannot fit"),
        (
            "MARKOV\n2\n2\n".into(),
            4,
            "expected the cardinality of variable 1 (of 2), found the end of file",
        ),
        (
            "MARKOV\n2\n2 2\n99999999999\n".into(),
            4,
            "number of factors is 99999999999, which cannot fit",
        ),
        // Scopes.
        (
            "MARKOV\n4\n2 2 2 2\n2\n1 0\n3 0 1 2\n".into(),
            6,
            "factor 1 has arity 3",
        ),
        (
            "MARKOV\n2\n2 2\n1\n2 0 2\n".into(),
            5,
            "factor 0: variable 2 out of range 0..2",
        ),
        (
            "MARKOV\n2\n2 2\n2\n1 0\n".into(),
            6,
            "expected the arity of factor 1 (of 2), found the end of file",
        ),
        // Tables: counts, entries, truncation.
        (
            format!("{ok_head}\n3\n"),
            8,
            "factor 0: expected 2 entries (the product of its scope's cardinalities), found the count 3",
        ),
        (
            format!("{ok_head}\n2\n0.5 -0.5\n"),
            9,
            "factor 0, entry 1: expected a non-negative number",
        ),
        (format!("{ok_head}\n2\n0.5 nan\n"), 9, "factor 0, entry 1"),
        (format!("{ok_head}\n2\n0.5 inf\n"), 9, "factor 0, entry 1"),
        (format!("{ok_head}\n2\n0.5 1x\n"), 9, "factor 0, entry 1"),
        (
            format!("{ok_head}\n2\n0.5 0.5\n4\n1 1\n"),
            12,
            "expected entry 2 of factor 1's 4 entries, found the end of file",
        ),
        (
            format!("{ok_head}\n2\n0.5 0.5\n"),
            10,
            "expected the entry count of factor 1's table, found the end of file",
        ),
        (
            format!("{ok_head}\n2\n0.5 0.5\n4\n1 1 1 1\n7\n"),
            12,
            "expected the end of file after the last table, found `7`",
        ),
    ];
    for (text, line, needle) in cases {
        assert_fails(uai, text, *line, needle);
    }
    // The total label count is bounded before the unary table is allocated.
    let small = UaiOptions {
        max_total_labels: 10,
        ..UaiOptions::default()
    };
    // 4 + 4 labels fit, the third variable's 4 more (line 4) do not.
    let e = parse_err(parse_uai(&b"MARKOV\n3\n4 4\n4\n"[..], "input", &small));
    assert_eq!(e.line, 4);
    assert!(e.message.contains("max_total_labels"), "{e}");
}

/// A random model with per-site label counts and any kind of pairwise cost, with costs that
/// sometimes leave the range of `exp` in `f64`.
fn random_any_model(rng: &mut ChaCha8Rng) -> PairwiseMrf {
    let n = rng.random_range(1..6usize);
    let uniform = rng.random_bool(0.5);
    let labels: Vec<u32> = (0..n)
        .map(|_| if uniform { 3 } else { rng.random_range(1..4) })
        .collect();
    let scale = [1.0, 1.0, 30.0, 1e3, 1e5][rng.random_range(0..5)];
    let c = |rng: &mut ChaCha8Rng| rng.random_range(-1.0..1.0) * scale;
    let unary = (0..labels.iter().sum::<u32>()).map(|_| c(rng)).collect();
    let edges: Vec<Edge> = if n >= 2 {
        (0..rng.random_range(0..8))
            .filter_map(|_| {
                let i = rng.random_range(0..n as u32);
                let j = rng.random_range(0..n as u32);
                (i != j).then(|| Edge::new(i, j, rng.random_range(-2.0..2.0)))
            })
            .collect()
    } else {
        vec![]
    };
    let cost = match rng.random_range(0..5) {
        0 => PairwiseCost::Potts { lambda: c(rng) },
        1 => PairwiseCost::TruncatedLinear {
            lambda: c(rng),
            truncation: 1.5,
        },
        2 => PairwiseCost::TruncatedQuadratic {
            lambda: c(rng),
            truncation: f64::INFINITY,
        },
        3 => PairwiseCost::Table {
            labels: 3,
            values: (0..9).map(|_| c(rng)).collect(),
        },
        _ => {
            let mut offsets = vec![0];
            let mut values = vec![];
            for e in &edges {
                for _ in 0..labels[e.i as usize] * labels[e.j as usize] {
                    values.push(c(rng));
                }
                offsets.push(values.len());
            }
            PairwiseCost::PerEdge { offsets, values }
        }
    };
    PairwiseMrf::new(labels, unary, edges, cost).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// write → read keeps label counts, edge ends, unary costs and the energy of every
    /// labelling to within float precision, costs beyond `exp`'s range included.
    #[test]
    fn uai_round_trip(seed in any::<u64>(), gz in any::<bool>()) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let m = random_any_model(&mut rng);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(if gz { "m.uai.gz" } else { "m.uai" });
        write_uai(&path, &m).unwrap();
        let r = read_uai(&path, &UaiOptions::default()).unwrap();
        prop_assert_eq!(r.constant, 0.0);
        prop_assert_eq!(r.zero_entries, 0);
        prop_assert_eq!(r.mrf.label_counts(), m.label_counts());
        for (a, b) in r.mrf.unary_all().iter().zip(m.unary_all()) {
            prop_assert!((a - b).abs() <= 1e-13 * b.abs().max(1.0), "{} vs {}", a, b);
        }
        let ends = |m: &PairwiseMrf| m.edges().iter().map(|e| (e.i, e.j)).collect::<Vec<_>>();
        prop_assert_eq!(ends(&r.mrf), ends(&m));
        for _ in 0..10 {
            let x = random_labelling(&m, &mut rng);
            // Error scale: the magnitudes of the terms summed.
            let mut scale = 1.0;
            for (p, &a) in x.iter().enumerate() {
                scale += m.unary(p)[a as usize].abs();
            }
            for (k, e) in m.edges().iter().enumerate() {
                scale += m.pairwise(k, x[e.i as usize], x[e.j as usize]).abs();
            }
            let (got, want) = (r.mrf.energy(&x).unwrap(), m.energy(&x).unwrap());
            prop_assert!((got - want).abs() <= 1e-12 * scale, "{} vs {}", got, want);
        }
    }
}

/// Runs `toulbar2 FILE -w=SOL` and returns its solution and its `Optimum: N` integer.
fn toulbar2(path: &Path) -> Result<(Vec<Label>, u64), String> {
    let sol = path.with_extension("sol");
    let out = std::process::Command::new("toulbar2")
        .arg(path)
        .arg(format!("-w={}", sol.display()))
        .output()
        .map_err(|e| format!("cannot run toulbar2: {e}"))?;
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let optimum = stdout
        .lines()
        .find_map(|l| l.strip_prefix("Optimum: "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|v| v.parse().ok());
    let (true, Some(optimum)) = (out.status.success(), optimum) else {
        return Err(format!("{:?}\n{stdout}\n{stderr}", out.status));
    };
    let x = std::fs::read_to_string(&sol)
        .map_err(|e| e.to_string())?
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    Ok((x, optimum))
}

/// Σ_f min_f over the model's factors (one unary per site, one table per edge): toulbar2
/// shifts each UAI table by its minimum before rounding.
fn factor_minima(m: &PairwiseMrf) -> f64 {
    let mut shift = 0.0;
    for p in 0..m.num_sites() {
        shift += m.unary(p).iter().copied().fold(f64::INFINITY, f64::min);
    }
    for (k, e) in m.edges().iter().enumerate() {
        let (li, lj) = (
            m.num_labels(e.i as usize) as u32,
            m.num_labels(e.j as usize) as u32,
        );
        let mut lo = f64::INFINITY;
        for a in 0..li {
            for b in 0..lj {
                lo = lo.min(m.pairwise(k, a, b));
            }
        }
        shift += lo;
    }
    shift
}

/// toulbar2 reads the UAI output (costs within its extended-precision range, |cost| < 10⁴
/// here) and the `.wcsp` output (any costs) and proves the optimum that enumeration finds.
/// Needs `toulbar2` on the PATH; run with
/// `cargo test -p mrf-infer --test integration toulbar2 -- --ignored`.
#[test]
#[ignore = "needs the toulbar2 binary"]
fn uai_and_wcsp_output_is_read_by_toulbar2() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut uai_checked, mut wcsp_checked) = (0, 0);
    for trial in 0..40 {
        let m = random_any_model(&mut rng);
        let best = all_labellings(&m)
            .iter()
            .map(|x| m.energy(x).unwrap())
            .fold(f64::INFINITY, f64::min);
        let factors = (m.num_sites() + m.edges().len()) as f64;
        let max_cost = all_labellings(&m)
            .iter()
            .flat_map(|x| {
                let mut c: Vec<f64> = (0..m.num_sites())
                    .map(|p| m.unary(p)[x[p] as usize])
                    .collect();
                c.extend(
                    m.edges()
                        .iter()
                        .enumerate()
                        .map(|(k, e)| m.pairwise(k, x[e.i as usize], x[e.j as usize])),
                );
                c
            })
            .fold(0.0f64, |a, c| a.max(c.abs()));

        if max_cost < 1e4 {
            let path = dir.path().join(format!("m{trial}.uai"));
            write_uai(&path, &m).unwrap();
            let (x, optimum) = toulbar2(&path).unwrap_or_else(|e| panic!("{trial}: {e}"));
            let got = m.energy(&x).unwrap();
            // toulbar2 turns UAI entries into fixed-point costs (10⁻⁷) and, measured here,
            // keeps about 7 significant digits of the energy: allow 10⁻⁶ of its magnitude.
            let slack = 1e-6 * (factors * max_cost + 1.0);
            assert!(got <= best + slack, "{trial} (uai): {got} vs {best}");
            // Its `Optimum: N` is 10⁷ (E − Σ_f min_f) to the same precision.
            let from_optimum = optimum as f64 * 1e-7 + factor_minima(&m);
            assert!(
                (from_optimum - got).abs() <= slack,
                "{trial}: {from_optimum} vs {got}"
            );
            uai_checked += 1;
        }

        let scale = 1e6;
        let path = dir.path().join(format!("m{trial}.wcsp"));
        let scaling = mrf_infer::write_wcsp(&path, &m, scale).unwrap();
        let (x, optimum) = toulbar2(&path).unwrap_or_else(|e| panic!("{trial}: {e}"));
        let got = m.energy(&x).unwrap();
        let slack = factors / scale + 1e-12 * best.abs();
        assert!(got <= best + slack, "{trial} (wcsp): {got} vs {best}");
        assert!((scaling.energy(optimum) - got).abs() <= slack, "{trial}");
        assert!(optimum < scaling.upper_bound);
        wcsp_checked += 1;
    }
    assert!(
        uai_checked >= 20 && wcsp_checked == 40,
        "{uai_checked} {wcsp_checked}"
    );
}

// ---------------------------------------------------------------------------------------
// Any model file
// ---------------------------------------------------------------------------------------

#[test]
fn read_model_dispatches_on_the_extension() {
    let dir = tempfile::tempdir().unwrap();
    let m = read_mrf(data("tiny.mrf")).unwrap();
    for name in ["a.mrf", "a.mrf.gz", "a.uai", "a.uai.gz"] {
        let path = dir.path().join(name);
        if name.contains(".mrf") {
            write_mrf(&path, &m).unwrap();
        } else {
            write_uai(&path, &m).unwrap();
        }
        let r = read_model(&path).unwrap();
        for x in all_labellings(&m) {
            let (a, b) = (r.energy(&x).unwrap(), m.energy(&x).unwrap());
            assert!((a - b).abs() < 1e-12, "{name} {x:?}");
        }
    }
    assert!(matches!(
        read_model(dir.path().join("a.txt")),
        Err(InferError::InvalidParameter { .. })
    ));
    // Content decides gzip; the name decides the format.
    let path = dir.path().join("wrong.uai");
    write_mrf(&path, &m).unwrap();
    assert_eq!(parse_err(read_model(&path)).line, 1);
}

// ---------------------------------------------------------------------------------------
// Robustness: no input makes a parser panic.
// ---------------------------------------------------------------------------------------

/// Only a parse error is acceptable for in-memory input.
fn ok_or_parse_error<T>(r: mrf_infer::Result<T>) -> Result<(), TestCaseError> {
    match r {
        Ok(_) | Err(InferError::Parse(_)) => Ok(()),
        Err(e) => Err(TestCaseError::fail(format!("not a parse error: {e:?}"))),
    }
}

fn small_uai_options() -> UaiOptions {
    UaiOptions {
        max_total_labels: 1 << 16,
        ..UaiOptions::default()
    }
}

/// Tokens that stress parsers: signs, overflow, non-finite and keyword-like strings.
const NASTY: &[&str] = &[
    "",
    "0",
    "1",
    "-1",
    "2",
    "3",
    "nan",
    "inf",
    "-inf",
    "1e400",
    "1e-400",
    "99999999999999",
    "18446744073709551616",
    "0.5",
    "x",
    "a",
    "n",
    "p",
    "c",
    "s",
    "t",
    "end",
    "unary",
    "edges_list",
    "MARKOV",
    "\u{0}",
    "é",
];

/// Applies one random edit to `text`: delete, duplicate or swap lines, replace or drop a
/// token, or cut the text short.
fn mutate(text: &str, rng: &mut ChaCha8Rng) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    if lines.is_empty() {
        return String::new();
    }
    let k = rng.random_range(0..lines.len());
    match rng.random_range(0..6) {
        0 => {
            lines.remove(k);
        }
        1 => {
            let l = lines[k].clone();
            lines.insert(k, l);
        }
        2 => {
            let j = rng.random_range(0..lines.len());
            lines.swap(k, j);
        }
        3 | 4 => {
            let mut toks: Vec<String> = lines[k].split_whitespace().map(str::to_owned).collect();
            if !toks.is_empty() {
                let t = rng.random_range(0..toks.len());
                if rng.random_bool(0.2) {
                    toks.remove(t);
                } else {
                    toks[t] = NASTY[rng.random_range(0..NASTY.len())].to_owned();
                }
            }
            lines[k] = toks.join(" ");
        }
        _ => {
            let joined = lines.join("\n");
            let mut cut = rng.random_range(0..=joined.len());
            while !joined.is_char_boundary(cut) {
                cut -= 1;
            }
            return joined[..cut].to_owned();
        }
    }
    lines.join("\n")
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        ok_or_parse_error(dimacs(&bytes))?;
        ok_or_parse_error(mrf(&bytes))?;
        ok_or_parse_error(parse_uai(&bytes[..], "input", &small_uai_options()))?;
        let gz = gzip(&bytes);
        ok_or_parse_error(dimacs(&gz))?;
        ok_or_parse_error(mrf(&gz))?;
    }

    /// Random edits of valid files give a model or a parse error; a model that parses
    /// survives a write and read.
    #[test]
    fn mutated_files_never_panic(seed in any::<u64>(), edits in 1..4usize) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let golden = [
            std::fs::read_to_string(data("tiny.max")).unwrap(),
            std::fs::read_to_string(data("tiny.mrf")).unwrap(),
            std::fs::read_to_string(data("tiny.uai")).unwrap(),
        ];
        for (kind, text) in golden.iter().enumerate() {
            let mut t = text.clone();
            for _ in 0..edits {
                t = mutate(&t, &mut rng);
            }
            let dir = tempfile::tempdir().unwrap();
            match kind {
                0 => {
                    let r = dimacs(t.as_bytes());
                    if let Ok(p) = &r {
                        let path = dir.path().join("p.max");
                        write_dimacs(&path, p).unwrap();
                        prop_assert_eq!(&read_dimacs(&path).unwrap(), p);
                    }
                    ok_or_parse_error(r)?;
                }
                1 => {
                    let r = mrf(t.as_bytes());
                    if let Ok(m) = &r {
                        let path = dir.path().join("m.mrf");
                        write_mrf(&path, m).unwrap();
                        let back = read_mrf(&path).unwrap();
                        prop_assert_eq!(back.unary_all(), m.unary_all());
                    }
                    ok_or_parse_error(r)?;
                }
                _ => ok_or_parse_error(parse_uai(t.as_bytes(), "input", &small_uai_options()))?,
            }
        }
    }
}

/// Parse speed on a DIMACS file of 1M nodes and 5M arcs (a 1000×1000 grid with terminal
/// arcs). Run with `--ignored --nocapture` to see the time.
#[test]
#[ignore = "a timing run, not a check"]
fn dimacs_parse_speed() {
    let side = 1000u32;
    let n = side * side;
    let (s, t) = (n + 1, n + 2);
    let mut text = String::with_capacity(100 << 20);
    let mut arcs = 0u64;
    let mut body = String::with_capacity(100 << 20);
    use std::fmt::Write as _;
    for v in 1..=n {
        writeln!(body, "a {s} {v} {}", v % 17).unwrap();
        writeln!(body, "a {v} {t} {}", v % 13).unwrap();
        arcs += 2;
        if v % side != 0 {
            writeln!(body, "a {v} {} 5", v + 1).unwrap();
            arcs += 1;
        }
        if v + side <= n {
            writeln!(body, "a {v} {} 5", v + side).unwrap();
            arcs += 1;
        }
    }
    writeln!(text, "p max {} {arcs}\nn {s} s\nn {t} t", n + 2).unwrap();
    text.push_str(&body);
    let start = std::time::Instant::now();
    let p = dimacs(text.as_bytes()).unwrap();
    let secs = start.elapsed().as_secs_f64();
    println!(
        "parsed {} nodes, {} arcs ({} MB) in {secs:.3} s",
        p.nodes,
        p.arcs.len(),
        text.len() >> 20
    );
    assert_eq!(p.arcs.len() as u64, arcs);
}
