//! The `.mrf` v1 text format: a compact multi-label format for Potts and truncated models.
//!
//! ```text
//! c <comment>                                  any number of comment lines
//! mrf 1
//! sites N
//! labels L
//! edges M
//! pairwise potts LAMBDA | pairwise trunc_linear LAMBDA T | pairwise trunc_quadratic LAMBDA T
//! unary
//! <N lines of L numbers: U[p][0..L-1]>
//! edges_list
//! <M lines: i j w       0-based, i < j>
//! end
//! ```
//!
//! `E(x) = Σ_p U[p][x_p] + Σ_e w_e · V(x_i, x_j)` with `V_potts = λ·[a≠b]`,
//! `V_tl = λ·min(|a−b|, T)` and `V_tq = λ·min((a−b)², T)`: the [`PairwiseCost`] variants
//! `Potts`, `TruncatedLinear` and `TruncatedQuadratic`.
//!
//! Numbers are integers or decimals (`3`, `-0.25`, `1e-7`); `nan`, `inf` and literals that
//! overflow are errors, so `T` is finite in a file. Comment lines (first character `c`) and
//! blank lines may appear anywhere; nothing but them may follow `end`. `N` may be 0, `L` is at
//! least 1, edge weights and λ may have either sign, `T ≥ 0`, and parallel edges add up.

use std::io::BufRead;
use std::path::Path;

use crate::error::{InferError, Result};
use crate::io::text::{
    self, Lines, Num, PREALLOC_CAP, is_blank_or_comment, parse_u64, show, tokens,
};
use crate::model::{Edge, PairwiseCost, PairwiseMrf};

/// The most sites a `.mrf` file may declare (the `u32` site index of [`PairwiseMrf`]).
pub const MRF_MAX_SITES: u64 = u32::MAX as u64 - 1;

/// The most unary costs (`N × L`) a `.mrf` file may declare: 2³⁶, far beyond memory, so
/// that the product of the counts is always representable.
pub const MRF_MAX_UNARY: u64 = 1 << 36;

/// Reads a `.mrf` v1 file, plain or gzip (recognised by its magic bytes).
pub fn read_mrf(path: impl AsRef<Path>) -> Result<PairwiseMrf> {
    let path = path.as_ref();
    parse_mrf(text::open(path)?, &path.display().to_string())
}

/// The next line that is neither blank nor a comment, or `None` at end of file.
fn next_content<R: BufRead>(lines: &mut Lines<R>) -> Result<Option<(usize, &[u8])>> {
    loop {
        match lines.next_line()? {
            None => return Ok(None),
            Some((_, l)) if is_blank_or_comment(l) => continue,
            Some(_) => return Ok(Some(lines.current())),
        }
    }
}

/// [`next_content`], with end of file an error saying what was `expected`.
fn content_line<'a, R: BufRead>(
    lines: &'a mut Lines<R>,
    expected: &str,
) -> Result<(usize, &'a [u8])> {
    if next_content(lines)?.is_none() {
        let eof = lines.eof_line();
        return Err(lines.error_at(eof, format!("expected {expected}, found the end of file")));
    }
    Ok(lines.current())
}

/// The keywords of the format: where one of them opens a line inside the unary or edge block,
/// the block is shorter than declared.
const KEYWORDS: [&[u8]; 8] = [
    b"mrf",
    b"sites",
    b"labels",
    b"edges",
    b"pairwise",
    b"unary",
    b"edges_list",
    b"end",
];

/// The error for a block of `declared` lines that ends after `found` lines, at line `ln`
/// where `what_ended` (a keyword, or the end of file) came instead.
fn short_block(
    file: &str,
    ln: usize,
    declared: u64,
    what: &str,
    found: usize,
    what_ended: &str,
) -> InferError {
    text::parse_error(
        file,
        ln,
        format!("expected {declared} {what}, found {found} before {what_ended}"),
    )
}

/// A header line `KEYWORD COUNT`; the count is returned with its line.
fn count_line<R: BufRead>(lines: &mut Lines<R>, name: &str, keyword: &str) -> Result<(u64, usize)> {
    let expected = format!("`{keyword} <count>`");
    let (ln, line) = content_line(lines, &expected)?;
    let mut t = tokens(line);
    let (Some(k), Some(v), None) = (t.next(), t.next(), t.next()) else {
        let found = show(line);
        return Err(text::parse_error(
            name,
            ln,
            format!("expected {expected}, found `{found}`"),
        ));
    };
    if k != keyword.as_bytes() {
        let found = show(k);
        return Err(text::parse_error(
            name,
            ln,
            format!("expected {expected}, found `{found}`"),
        ));
    }
    match parse_u64(v) {
        Some(c) => Ok((c, ln)),
        None => {
            let found = show(v);
            Err(text::parse_error(
                name,
                ln,
                format!("expected a non-negative integer {keyword} count, found `{found}`"),
            ))
        }
    }
}

/// A line holding exactly one keyword.
fn keyword_line<R: BufRead>(lines: &mut Lines<R>, name: &str, keyword: &str) -> Result<usize> {
    let expected = format!("`{keyword}`");
    let (ln, line) = content_line(lines, &expected)?;
    let mut t = tokens(line);
    if t.next() == Some(keyword.as_bytes()) && t.next().is_none() {
        Ok(ln)
    } else {
        let found = show(line);
        Err(text::parse_error(
            name,
            ln,
            format!("expected {expected}, found `{found}`"),
        ))
    }
}

/// Parses a `.mrf` v1 model from `reader` (plain or gzip); `name` names the input in errors.
///
/// Every malformed input is an [`InferError::Parse`] naming the 1-based line and what was
/// expected there: headers out of order or missing, counts that are not integers or cannot
/// fit ([`MRF_MAX_SITES`], [`MRF_MAX_UNARY`]), `labels 0`, an unknown pairwise kind, a
/// negative truncation, a unary line with the wrong number of costs, too few unary or edge
/// lines (reported at the next keyword or at end of file), site indices out of range, `i < j`
/// violated, non-finite numbers, and content after `end`.
pub fn parse_mrf<R: BufRead>(reader: R, name: &str) -> Result<PairwiseMrf> {
    let mut lines = Lines::new(reader, name)?;

    // mrf 1
    {
        let (ln, line) = content_line(&mut lines, "the header `mrf 1`")?;
        let mut t = tokens(line);
        match (t.next(), t.next(), t.next()) {
            (Some(b"mrf"), Some(b"1"), None) => {}
            (Some(b"mrf"), Some(v), None) => {
                let v = show(v);
                return Err(text::parse_error(
                    name,
                    ln,
                    format!("unsupported .mrf version `{v}`: this reader knows version 1"),
                ));
            }
            _ => {
                let found = show(line);
                return Err(text::parse_error(
                    name,
                    ln,
                    format!("expected the header `mrf 1`, found `{found}`"),
                ));
            }
        }
    }

    let (n, n_line) = count_line(&mut lines, name, "sites")?;
    if n > MRF_MAX_SITES {
        return Err(text::parse_error(
            name,
            n_line,
            format!("{n} sites cannot fit: at most {MRF_MAX_SITES}"),
        ));
    }
    let (l, l_line) = count_line(&mut lines, name, "labels")?;
    if l == 0 {
        return Err(text::parse_error(name, l_line, "labels must be at least 1"));
    }
    if l > u32::MAX as u64 {
        return Err(text::parse_error(
            name,
            l_line,
            format!("{l} labels cannot fit: at most {}", u32::MAX),
        ));
    }
    match n.checked_mul(l) {
        Some(total) if total <= MRF_MAX_UNARY => {}
        _ => {
            return Err(text::parse_error(
                name,
                l_line,
                format!("{n} sites × {l} labels cannot fit: at most {MRF_MAX_UNARY} unary costs"),
            ));
        }
    }
    let (m, m_line) = count_line(&mut lines, name, "edges")?;
    if m > u32::MAX as u64 {
        return Err(text::parse_error(
            name,
            m_line,
            format!("{m} edges cannot fit: at most {}", u32::MAX),
        ));
    }

    let cost = {
        let expected = "`pairwise potts LAMBDA`, `pairwise trunc_linear LAMBDA T` or \
                        `pairwise trunc_quadratic LAMBDA T`";
        let (ln, line) = content_line(&mut lines, expected)?;
        let mut t = tokens(line);
        let head = (t.next(), t.next());
        let args: Vec<&[u8]> = t.by_ref().take(3).collect();
        let number = |tok: &[u8], what: &str| {
            text::parse_finite(tok).map_err(|m| text::parse_error(name, ln, format!("{what}: {m}")))
        };
        let truncation = |tok: &[u8]| -> Result<f64> {
            let v = number(tok, "truncation T")?;
            if v < 0.0 {
                return Err(text::parse_error(
                    name,
                    ln,
                    format!("expected a truncation T ≥ 0, found {}", show(tok)),
                ));
            }
            Ok(v)
        };
        match (head, args.as_slice()) {
            ((Some(b"pairwise"), Some(b"potts")), [lam]) => PairwiseCost::Potts {
                lambda: number(lam, "λ")?,
            },
            ((Some(b"pairwise"), Some(b"trunc_linear")), [lam, tr]) => {
                PairwiseCost::TruncatedLinear {
                    lambda: number(lam, "λ")?,
                    truncation: truncation(tr)?,
                }
            }
            ((Some(b"pairwise"), Some(b"trunc_quadratic")), [lam, tr]) => {
                PairwiseCost::TruncatedQuadratic {
                    lambda: number(lam, "λ")?,
                    truncation: truncation(tr)?,
                }
            }
            _ => {
                let found = show(line);
                return Err(text::parse_error(
                    name,
                    ln,
                    format!("expected {expected}, found `{found}`"),
                ));
            }
        }
    };

    keyword_line(&mut lines, name, "unary")?;
    let (n, l) = (n as usize, l as usize);
    let mut unary: Vec<f64> = Vec::with_capacity((n * l).min(PREALLOC_CAP));
    let unary_lines = "unary lines (one per site)";
    for p in 0..n {
        let Some((ln, line)) = next_content(&mut lines)? else {
            let eof = lines.eof_line();
            return Err(short_block(
                name,
                eof,
                n as u64,
                unary_lines,
                p,
                "the end of file",
            ));
        };
        let mut got = 0usize;
        for tok in tokens(line) {
            if got == 0 && KEYWORDS.contains(&tok) {
                let kw = format!("`{}`", show(tok));
                return Err(short_block(name, ln, n as u64, unary_lines, p, &kw));
            }
            if got < l {
                let v = text::parse_finite(tok).map_err(|m| {
                    text::parse_error(name, ln, format!("unary cost {got} of site {p}: {m}"))
                })?;
                unary.push(v);
            }
            got += 1;
        }
        if got != l {
            return Err(text::parse_error(
                name,
                ln,
                format!("expected {l} unary costs for site {p}, found {got}"),
            ));
        }
    }

    keyword_line(&mut lines, name, "edges_list")?;
    let mut edges: Vec<Edge> = Vec::with_capacity((m as usize).min(PREALLOC_CAP));
    let edge_lines = "edge lines `i j w`";
    for e in 0..m as usize {
        let Some((ln, line)) = next_content(&mut lines)? else {
            let eof = lines.eof_line();
            return Err(short_block(name, eof, m, edge_lines, e, "the end of file"));
        };
        let mut t = tokens(line);
        let first = t.next().unwrap_or(b"");
        if KEYWORDS.contains(&first) {
            let kw = format!("`{}`", show(first));
            return Err(short_block(name, ln, m, edge_lines, e, &kw));
        }
        let (Some(it), Some(jt), Some(wt), None) = (Some(first), t.next(), t.next(), t.next())
        else {
            let found = show(line);
            return Err(text::parse_error(
                name,
                ln,
                format!("expected an edge line `i j w`, found `{found}`"),
            ));
        };
        let site = |tok: &[u8]| match parse_u64(tok) {
            Some(s) if s < n as u64 => Ok(s as u32),
            Some(s) => Err(text::parse_error(
                name,
                ln,
                format!("site {s} out of range 0..{n}"),
            )),
            None => Err(text::parse_error(
                name,
                ln,
                format!("expected a site index, found `{}`", show(tok)),
            )),
        };
        let (i, j) = (site(it)?, site(jt)?);
        if i >= j {
            return Err(text::parse_error(
                name,
                ln,
                format!("expected i < j, found i = {i}, j = {j}"),
            ));
        }
        let w = text::parse_finite(wt)
            .map_err(|msg| text::parse_error(name, ln, format!("edge weight: {msg}")))?;
        edges.push(Edge::new(i, j, w));
    }

    keyword_line(&mut lines, name, "end")?;
    while let Some((ln, line)) = lines.next_line()? {
        if !is_blank_or_comment(line) {
            let found = show(line);
            return Err(text::parse_error(
                name,
                ln,
                format!("expected nothing after `end`, found `{found}`"),
            ));
        }
    }

    PairwiseMrf::uniform(n, l as u32, unary, edges, cost)
        .map_err(|e| text::parse_error(name, 0, format!("invalid model: {e}")))
}

/// Writes `mrf` as a `.mrf` v1 file, atomically (a temporary file in the same folder, then a
/// rename); a path ending in `.gz` is written gzip-compressed.
///
/// Numbers are written in Rust's shortest round-trip form, so [`read_mrf`] reproduces the
/// model exactly, with two representational changes that leave every energy unchanged:
/// an edge stored as `(i, j)` with `i > j` is written as `(j, i)` (the costs are symmetric),
/// and an infinite truncation is written as the largest label distance that can occur,
/// `L − 1` (linear) or `(L − 1)²` (quadratic). A model with no sites is written with one label.
///
/// Fails with [`InferError::InvalidParameter`] if the sites do not all have the same number
/// of labels or the pairwise cost is not Potts, truncated linear or truncated quadratic.
pub fn write_mrf(path: impl AsRef<Path>, mrf: &PairwiseMrf) -> Result<()> {
    if !mrf.has_uniform_labels() {
        return Err(InferError::InvalidParameter {
            name: "model",
            reason: "the .mrf format needs the same number of labels at every site".into(),
        });
    }
    let l = mrf.max_labels().max(1);
    let span = (l - 1) as f64;
    let finite = |t: f64, full: f64| if t.is_finite() { t } else { full };
    let kind = match *mrf.cost() {
        PairwiseCost::Potts { lambda } => format!("potts {}", Num(lambda)),
        PairwiseCost::TruncatedLinear { lambda, truncation } => format!(
            "trunc_linear {} {}",
            Num(lambda),
            Num(finite(truncation, span))
        ),
        PairwiseCost::TruncatedQuadratic { lambda, truncation } => format!(
            "trunc_quadratic {} {}",
            Num(lambda),
            Num(finite(truncation, span * span))
        ),
        PairwiseCost::Table { .. } | PairwiseCost::PerEdge { .. } => {
            return Err(InferError::InvalidParameter {
                name: "model",
                reason: "the .mrf format holds Potts, truncated linear and truncated quadratic \
                         costs only (write tables as UAI)"
                    .into(),
            });
        }
    };
    text::write_atomic(path.as_ref(), |w| {
        writeln!(w, "mrf 1")?;
        writeln!(w, "sites {}", mrf.num_sites())?;
        writeln!(w, "labels {l}")?;
        writeln!(w, "edges {}", mrf.edges().len())?;
        writeln!(w, "pairwise {kind}")?;
        writeln!(w, "unary")?;
        for p in 0..mrf.num_sites() {
            let mut sep = "";
            for &u in mrf.unary(p) {
                write!(w, "{sep}{}", Num(u))?;
                sep = " ";
            }
            writeln!(w)?;
        }
        writeln!(w, "edges_list")?;
        for e in mrf.edges() {
            let (i, j) = if e.i < e.j { (e.i, e.j) } else { (e.j, e.i) };
            writeln!(w, "{i} {j} {}", Num(e.weight))?;
        }
        writeln!(w, "end")
    })
}
