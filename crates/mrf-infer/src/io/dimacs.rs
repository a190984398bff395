//! DIMACS max-flow files (the format of the first DIMACS implementation challenge).
//!
//! ```text
//! c a comment
//! p max 4 5          N nodes, M arcs
//! n 1 s              the source
//! n 4 t              the sink
//! a 1 2 3            an arc from node 1 to node 2 with capacity 3
//! ```
//!
//! Node ids in the file are 1-based; [`DimacsProblem`] holds them 0-based. Capacities are
//! non-negative integers or decimals (`12`, `0.5`, `1e3`); `nan`, `inf` and literals that
//! overflow are errors. Parallel arcs are kept as listed, and add up in any flow network built
//! from them. Blank lines are ignored, and so is any line whose first character is `c`.

use std::io::BufRead;
use std::path::Path;

use crate::error::{InferError, Result};
use crate::io::text::{self, Lines, Num, PREALLOC_CAP, parse_u64, show, tokens};
use crate::maxflow::{Capacity, MaxFlow};

/// The most nodes a problem may have: the node limit of [`MaxFlow`] (`u32::MAX − 3`; its
/// ids stay clear of a few sentinel values).
pub const DIMACS_MAX_NODES: u64 = u32::MAX as u64 - 3;

/// The most arcs a problem may have: the edge limit of [`MaxFlow`] (`2²⁹ − 1`; each arc
/// becomes at most one edge, a pair of residual arcs).
pub const DIMACS_MAX_ARCS: u64 = (1 << 29) - 1;

/// 2⁵³: every integer below it is exact in `f64`, and every integer literal at or above it
/// may have been rounded when parsed.
const EXACT_INTEGER_LIMIT: f64 = 9_007_199_254_740_992.0;

/// One arc `from → to` of a DIMACS problem, 0-based.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DimacsArc {
    /// Tail node (0-based).
    pub from: u32,
    /// Head node (0-based).
    pub to: u32,
    /// Capacity, finite and non-negative.
    pub capacity: f64,
}

/// A max-flow problem as written in a DIMACS file, with 0-based node ids (file id − 1).
///
/// Parsed problems always pass [`DimacsProblem::check`]; a problem built by hand should be
/// checked before use.
#[derive(Debug, Clone, PartialEq)]
pub struct DimacsProblem {
    /// Number of nodes `N`, source and sink included.
    pub nodes: usize,
    /// The source `s` (0-based).
    pub source: u32,
    /// The sink `t` (0-based).
    pub sink: u32,
    /// The arcs in file order, parallel arcs kept apart.
    pub arcs: Vec<DimacsArc>,
    /// Whether every capacity is a whole number below 2⁵³, so that an integer
    /// capacity type represents it exactly (whether the *sums* fit is for the caller to check).
    pub integral: bool,
}

impl DimacsProblem {
    /// Checks the invariants the parser guarantees: at least two nodes and no more than
    /// [`DIMACS_MAX_NODES`], source and sink distinct and in range, at most
    /// [`DIMACS_MAX_ARCS`] arcs, every arc's ends in range and every capacity finite and
    /// non-negative, and `integral` telling the truth.
    pub fn check(&self) -> Result<()> {
        let invalid = |reason: String| InferError::InvalidParameter {
            name: "dimacs problem",
            reason,
        };
        if self.nodes < 2 || self.nodes as u64 > DIMACS_MAX_NODES {
            return Err(invalid(format!(
                "{} nodes; a problem has 2 to {DIMACS_MAX_NODES} nodes",
                self.nodes
            )));
        }
        if self.arcs.len() as u64 > DIMACS_MAX_ARCS {
            return Err(invalid(format!(
                "{} arcs; at most {DIMACS_MAX_ARCS}",
                self.arcs.len()
            )));
        }
        for (what, node) in [("source", self.source), ("sink", self.sink)] {
            if node as usize >= self.nodes {
                return Err(invalid(format!(
                    "{what} {node} out of range for {} nodes",
                    self.nodes
                )));
            }
        }
        if self.source == self.sink {
            return Err(invalid(format!(
                "node {} is both source and sink",
                self.source
            )));
        }
        let mut integral = true;
        for (k, arc) in self.arcs.iter().enumerate() {
            for node in [arc.from, arc.to] {
                if node as usize >= self.nodes {
                    return Err(invalid(format!(
                        "arc {k} ({} → {}): node {node} out of range for {} nodes",
                        arc.from, arc.to, self.nodes
                    )));
                }
            }
            if !arc.capacity.is_finite() {
                return Err(InferError::NonFinite {
                    what: format!("capacity of arc {k}"),
                    value: arc.capacity,
                });
            }
            if arc.capacity < 0.0 {
                return Err(InferError::Negative {
                    what: format!("capacity of arc {k}"),
                    value: arc.capacity,
                });
            }
            integral &= is_exact_integer(arc.capacity);
        }
        if self.integral && !integral {
            return Err(invalid(
                "`integral` is set but a capacity is not a whole number below 2⁵³".into(),
            ));
        }
        Ok(())
    }

    /// Builds the Boykov–Kolmogorov flow network of this problem, and returns it with the
    /// flow carried by direct `s → t` arcs, which no network node sees.
    ///
    /// The network has the problem's `N` nodes with the same (0-based) ids; `s` and `t` are
    /// left as isolated nodes because the terminals of [`MaxFlow`] are implicit:
    /// - an arc `s → v` adds its capacity to `v`'s source terminal weight, `v → t` to its sink
    ///   terminal weight (both summed per node, then set by one `add_tweights` call);
    /// - the arcs between two other nodes `u < v`, in either direction, become one edge
    ///   `add_edge(u, v, Σ cap(u→v), Σ cap(v→u))` (parallel arcs add up), the edges ordered
    ///   by the first arc of each pair in the file: a symmetric graph written as arc pairs then
    ///   has half the arcs of a literal translation, as when it is built by `add_edge` with a
    ///   reverse capacity (and as `scripts/compare_peers.py` builds it for PyMaxflow);
    /// - arcs into `s`, out of `t`, and self loops carry no flow in any maximum flow (flow
    ///   into `s` or out of `t` could be cancelled without changing the flow value), so they
    ///   are dropped;
    /// - direct `s → t` arcs are summed into the returned constant.
    ///
    /// The maximum flow of the problem is `network.maxflow() + constant`.
    ///
    /// Capacities are converted with [`Capacity::from_f64`]: choose `C` so that they (and
    /// their sums) are representable, e.g. an integer type only when [`Self::integral`] holds
    /// and the total fits; [`Self::try_to_maxflow`] checks this. The problem must be valid
    /// ([`Self::check`]; parsed problems are), or this may panic.
    pub fn to_maxflow<C: Capacity>(&self) -> (MaxFlow<C>, f64) {
        let (s, t) = (self.source, self.sink);
        let mut src = vec![0.0f64; self.nodes];
        let mut snk = vec![0.0f64; self.nodes];
        let mut direct = 0.0;
        for a in self.arcs.iter().filter(|a| carries_flow(a, s, t)) {
            match (a.from == s, a.to == t) {
                (true, true) => direct += a.capacity,
                (true, false) => src[a.to as usize] += a.capacity,
                (false, true) => snk[a.from as usize] += a.capacity,
                (false, false) => {}
            }
        }
        let edges = self.merged_edges();
        let mut g = MaxFlow::<C>::with_capacity(self.nodes, edges.len());
        g.add_nodes(self.nodes);
        for v in 0..self.nodes {
            if src[v] != 0.0 || snk[v] != 0.0 {
                g.add_tweights(v as u32, C::from_f64(src[v]), C::from_f64(snk[v]));
            }
        }
        for &(u, v, cap, rev) in &edges {
            g.add_edge(u, v, C::from_f64(cap), C::from_f64(rev));
        }
        (g, direct)
    }

    /// [`Self::to_maxflow`] after checking that the problem is valid and that `C` represents
    /// every capacity, every per-node terminal sum and the total source capacity (a bound on
    /// any flow value) exactly, and finitely for `f64`; an error says which does not fit.
    pub fn try_to_maxflow<C: Capacity>(&self) -> Result<(MaxFlow<C>, f64)> {
        self.check()?;
        let exact = |what: &dyn Fn() -> String, x: f64| -> Result<()> {
            if x.is_finite() && C::from_f64(x).to_f64() == x {
                Ok(())
            } else {
                Err(InferError::InvalidParameter {
                    name: "capacity type",
                    reason: format!(
                        "{} = {x} is not exactly representable as {}",
                        what(),
                        std::any::type_name::<C>()
                    ),
                })
            }
        };
        let mut src = vec![0.0f64; self.nodes];
        let mut snk = vec![0.0f64; self.nodes];
        let mut total_src = 0.0;
        let (s, t) = (self.source, self.sink);
        for (k, a) in self.arcs.iter().enumerate() {
            exact(&|| format!("capacity of arc {k}"), a.capacity)?;
            if !carries_flow(a, s, t) {
                continue;
            }
            if a.from == s && a.to != t {
                src[a.to as usize] += a.capacity;
                total_src += a.capacity;
            } else if a.to == t && a.from != s {
                snk[a.from as usize] += a.capacity;
            }
        }
        for v in 0..self.nodes {
            exact(&|| format!("source capacity of node {v}"), src[v])?;
            exact(&|| format!("sink capacity of node {v}"), snk[v])?;
        }
        exact(&|| "total source capacity".into(), total_src)?;
        for (u, v, cap, rev) in self.merged_edges() {
            exact(&|| format!("summed capacity of the arcs {u} → {v}"), cap)?;
            exact(&|| format!("summed capacity of the arcs {v} → {u}"), rev)?;
        }
        Ok(self.to_maxflow())
    }

    /// The arcs between non-terminal nodes, merged per unordered pair: `(u, v, Σ cap(u→v),
    /// Σ cap(v→u))` with `u < v`, in the order of each pair's first arc.
    fn merged_edges(&self) -> Vec<(u32, u32, f64, f64)> {
        let (s, t) = (self.source, self.sink);
        // (pair key, arc index), sorted by key then index: each pair's arcs become a run,
        // summed in file order so that the sums are reproducible.
        let mut keyed: Vec<(u64, u32)> = self
            .arcs
            .iter()
            .enumerate()
            .filter(|(_, a)| carries_flow(a, s, t) && a.from != s && a.to != t)
            .map(|(k, a)| {
                let (lo, hi) = (a.from.min(a.to) as u64, a.from.max(a.to) as u64);
                ((lo << 32) | hi, k as u32)
            })
            .collect();
        keyed.sort_unstable();
        let mut edges: Vec<(u32, (u32, u32, f64, f64))> = Vec::new();
        let mut run = 0;
        while run < keyed.len() {
            let key = keyed[run].0;
            let (lo, hi) = ((key >> 32) as u32, key as u32);
            let (mut cap, mut rev) = (0.0, 0.0);
            let first = keyed[run].1;
            while run < keyed.len() && keyed[run].0 == key {
                let a = &self.arcs[keyed[run].1 as usize];
                if a.from == lo {
                    cap += a.capacity;
                } else {
                    rev += a.capacity;
                }
                run += 1;
            }
            edges.push((first, (lo, hi, cap, rev)));
        }
        edges.sort_unstable_by_key(|e| e.0);
        edges.into_iter().map(|e| e.1).collect()
    }
}

/// Whether an arc can carry flow in some maximum flow: not a self loop, not into the source,
/// not out of the sink (see [`DimacsProblem::to_maxflow`]).
#[inline]
fn carries_flow(a: &DimacsArc, s: u32, t: u32) -> bool {
    a.from != a.to && a.to != s && a.from != t
}

#[inline]
fn is_exact_integer(x: f64) -> bool {
    x.fract() == 0.0 && x.abs() < EXACT_INTEGER_LIMIT
}

/// Reads a DIMACS max-flow file, plain or gzip (recognised by its magic bytes, whatever the
/// extension).
pub fn read_dimacs(path: impl AsRef<Path>) -> Result<DimacsProblem> {
    let path = path.as_ref();
    parse_dimacs(text::open(path)?, &path.display().to_string())
}

/// Parses a DIMACS max-flow problem from `reader` (plain or gzip); `name` names the input in
/// errors.
///
/// Every malformed input is an [`InferError::Parse`] with the 1-based line: a missing or
/// repeated `p max N M` line, lines before it, bad or too large counts, node ids outside
/// `1..=N`, a repeated source or sink (or one node as both), negative, non-finite or
/// malformed capacities, more or fewer arcs than declared (the latter reported at the line
/// of end-of-file), and unknown line types.
pub fn parse_dimacs<R: BufRead>(reader: R, name: &str) -> Result<DimacsProblem> {
    let mut lines = Lines::new(reader, name)?;
    let file = name;
    let err = |line: usize, msg: String| text::parse_error(file, line, msg);

    // (nodes, declared arcs, line of the `p` line)
    let mut header: Option<(u64, u64, usize)> = None;
    let mut source: Option<(u32, usize)> = None;
    let mut sink: Option<(u32, usize)> = None;
    let mut arcs: Vec<DimacsArc> = Vec::new();
    let mut integral = true;

    while let Some((ln, line)) = lines.next_line()? {
        let first = line.iter().position(|b| !b.is_ascii_whitespace());
        let Some(first) = first else { continue };
        match line[first] {
            b'c' => continue,
            b'a' => {
                let Some((n, m, pl)) = header else {
                    return Err(err(ln, "arc before the `p max N M` line".into()));
                };
                if arcs.len() as u64 >= m {
                    return Err(err(
                        ln,
                        format!("more arcs than the {m} declared on line {pl}"),
                    ));
                }
                let mut t = tokens(line);
                let tag = t.next();
                if tag != Some(b"a") {
                    return Err(err(
                        ln,
                        format!("expected `a U V CAP`, found `{}`", show(tag.unwrap_or(b""))),
                    ));
                }
                let (Some(u), Some(v), Some(c), None) = (t.next(), t.next(), t.next(), t.next())
                else {
                    return Err(err(ln, "expected `a U V CAP` (four fields)".into()));
                };
                let from = node_id(u, n).map_err(|m| err(ln, m))?;
                let to = node_id(v, n).map_err(|m| err(ln, m))?;
                let capacity = capacity(c).map_err(|m| err(ln, m))?;
                integral &= is_exact_integer(capacity);
                arcs.push(DimacsArc { from, to, capacity });
            }
            b'n' => {
                let Some((n, _, _)) = header else {
                    return Err(err(
                        ln,
                        "node descriptor before the `p max N M` line".into(),
                    ));
                };
                let mut t = tokens(line);
                let (Some(b"n"), Some(id), Some(kind), None) =
                    (t.next(), t.next(), t.next(), t.next())
                else {
                    return Err(err(ln, "expected `n ID s` or `n ID t`".into()));
                };
                let id = node_id(id, n).map_err(|m| err(ln, m))?;
                let (slot, what) = match kind {
                    b"s" => (&mut source, "source"),
                    b"t" => (&mut sink, "sink"),
                    other => {
                        return Err(err(
                            ln,
                            format!(
                                "expected `s` or `t` as the node type, found `{}`",
                                show(other)
                            ),
                        ));
                    }
                };
                if let Some((_, prev)) = *slot {
                    return Err(err(
                        ln,
                        format!("a second {what} (the first is on line {prev})"),
                    ));
                }
                *slot = Some((id, ln));
                if let (Some((s, _)), Some((t, _))) = (source, sink)
                    && s == t
                {
                    return Err(err(
                        ln,
                        format!("node {} is both source and sink", s as u64 + 1),
                    ));
                }
            }
            b'p' => {
                if let Some((_, _, pl)) = header {
                    return Err(err(
                        ln,
                        format!("a second `p` line (the first is on line {pl})"),
                    ));
                }
                let mut t = tokens(line);
                let (Some(b"p"), Some(kind), Some(nt), Some(mt), None) =
                    (t.next(), t.next(), t.next(), t.next(), t.next())
                else {
                    return Err(err(ln, "expected `p max N M`".into()));
                };
                if kind != b"max" {
                    return Err(err(
                        ln,
                        format!(
                            "expected problem type `max`, found `{}` (only max-flow problems are read)",
                            show(kind)
                        ),
                    ));
                }
                let n = parse_u64(nt).ok_or_else(|| {
                    err(ln, format!("expected a node count N, found `{}`", show(nt)))
                })?;
                let m = parse_u64(mt).ok_or_else(|| {
                    err(ln, format!("expected an arc count M, found `{}`", show(mt)))
                })?;
                if n < 2 {
                    return Err(err(
                        ln,
                        format!("{n} nodes: a max-flow problem needs at least a source and a sink"),
                    ));
                }
                if n > DIMACS_MAX_NODES {
                    return Err(err(
                        ln,
                        format!("{n} nodes cannot fit: at most {DIMACS_MAX_NODES}"),
                    ));
                }
                if m > DIMACS_MAX_ARCS {
                    return Err(err(
                        ln,
                        format!("{m} arcs cannot fit: at most {DIMACS_MAX_ARCS}"),
                    ));
                }
                arcs.reserve(m.min(PREALLOC_CAP as u64) as usize);
                header = Some((n, m, ln));
            }
            _ => {
                let tag = tokens(line).next().unwrap_or(b"");
                return Err(err(
                    ln,
                    format!(
                        "expected a line starting with `c`, `p`, `n` or `a`, found `{}`",
                        show(tag)
                    ),
                ));
            }
        }
    }

    let eof = lines.eof_line();
    let Some((n, m, pl)) = header else {
        return Err(err(eof, "end of file without a `p max N M` line".into()));
    };
    if (arcs.len() as u64) < m {
        return Err(err(
            eof,
            format!(
                "expected {m} arcs (declared on line {pl}), found {} before the end of file",
                arcs.len()
            ),
        ));
    }
    let Some((source, _)) = source else {
        return Err(err(
            eof,
            "end of file without a source line `n ID s`".into(),
        ));
    };
    let Some((sink, _)) = sink else {
        return Err(err(eof, "end of file without a sink line `n ID t`".into()));
    };
    Ok(DimacsProblem {
        nodes: n as usize,
        source,
        sink,
        arcs,
        integral,
    })
}

/// A 1-based node id in `1..=n`, returned 0-based.
#[inline]
fn node_id(token: &[u8], n: u64) -> std::result::Result<u32, String> {
    match parse_u64(token) {
        Some(id) if (1..=n).contains(&id) => Ok((id - 1) as u32),
        Some(id) => Err(format!("node id {id} out of range 1..={n}")),
        None => Err(format!("expected a node id, found `{}`", show(token))),
    }
}

/// A capacity: a non-negative finite number. Plain digit strings take a fast integer path.
#[inline]
fn capacity(token: &[u8]) -> std::result::Result<f64, String> {
    let c = match parse_u64(token) {
        Some(v) => v as f64,
        None => text::parse_finite(token).map_err(|m| format!("capacity: {m}"))?,
    };
    // `-0` is zero, not negative.
    if c < 0.0 {
        return Err(format!(
            "expected a non-negative capacity, found {}",
            show(token)
        ));
    }
    Ok(c)
}

/// Writes `problem` as a DIMACS max-flow file (1-based ids, arcs in order), atomically (a
/// temporary file in the same folder, then a rename); a path ending in `.gz` is written
/// gzip-compressed. Capacities are written so that reading the file back gives the same
/// values: whole numbers as integers, others in shortest round-trip form.
pub fn write_dimacs(path: impl AsRef<Path>, problem: &DimacsProblem) -> Result<()> {
    problem.check()?;
    text::write_atomic(path.as_ref(), |w| {
        writeln!(w, "p max {} {}", problem.nodes, problem.arcs.len())?;
        writeln!(w, "n {} s", problem.source as u64 + 1)?;
        writeln!(w, "n {} t", problem.sink as u64 + 1)?;
        for a in &problem.arcs {
            writeln!(
                w,
                "a {} {} {}",
                a.from as u64 + 1,
                a.to as u64 + 1,
                Num(a.capacity)
            )?;
        }
        Ok(())
    })
}
