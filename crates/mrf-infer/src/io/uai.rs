//! UAI `MARKOV` files (the format of the UAI inference competitions), read into and written
//! from a [`PairwiseMrf`].
//!
//! ```text
//! MARKOV
//! 3                  variables
//! 2 2 3              their cardinalities
//! 3                  factors
//! 1 0                factor scopes: arity, then the variables
//! 2 0 1
//! 2 1 2
//!
//! 2                  one table per factor, in scope order: entry count, then the entries,
//!  0.4 0.6           the last variable of the scope changing fastest
//! 4
//!  1.0 0.2
//!  0.2 1.0
//! 6
//!  1.0 0.5 0.0
//!  0.5 1.0 0.5
//! ```
//!
//! A table holds non-negative factor values `f(x)`, and the model's energy is
//! `E(x) = Σ_f −ln f(x_scope(f))`, so that `P(x) ∝ exp(−E(x))`. Tokens are separated by any
//! whitespace (line breaks carry no meaning). Only factors of arity 0, 1 and 2 are read:
//! arity-0 factors add a constant (returned apart, in [`UaiModel::constant`]), unary factors
//! add into the unary costs, and every pairwise factor becomes its own edge with a per-edge
//! table ([`PairwiseCost::PerEdge`], weight 1), so factors on the same scope add up as parallel
//! edges. A pairwise factor whose scope names one variable twice is only ever evaluated on
//! its diagonal, which is added to that variable's unary costs.
//!
//! A zero entry is an infinite cost. [`PairwiseMrf`] needs finite costs, so it becomes a large
//! finite *hard cost* chosen by [`UaiOptions::zero_cost`]; see [`ZeroCost`].
//!
//! Entries are read with their decimal exponent kept apart (`1e-500` is `−ln` = 1151.3, not
//! an underflow to zero), so costs far beyond the range of `exp` in `f64` survive a write and
//! read. `toulbar2` reads such entries as well up to its extended-precision range
//! (`exp(±11356)`); see [`write_uai`].

use std::f64::consts::LN_10;
use std::io::{BufRead, Write};
use std::path::Path;

use crate::error::{InferError, Result};
use crate::io::text::{self, Lines, Num, PREALLOC_CAP, parse_u64, show};
use crate::model::{Edge, PairwiseCost, PairwiseMrf};

/// The most variables a UAI file may declare (the `u32` site index of [`PairwiseMrf`]).
pub const UAI_MAX_VARIABLES: u64 = u32::MAX as u64 - 1;

/// The most factors a UAI file may declare (every factor may become a `u32`-indexed edge).
pub const UAI_MAX_FACTORS: u64 = u32::MAX as u64;

/// How a zero factor value (an infinite cost, a forbidden combination) becomes a finite cost.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum ZeroCost {
    /// The default. Every zero entry costs
    /// `H = 1 + max_f hi_f + Σ_f (hi_f − lo_f)`, where `lo_f`, `hi_f` are the smallest and
    /// largest finite costs of factor `f` (over the entries that can be evaluated; factors
    /// without finite entries and arity-0 factors are left out).
    ///
    /// Then every labelling that uses a zero entry has a higher energy than every labelling
    /// that uses none: such a labelling costs at least `H + Σ_{f≠g} lo_f` for the factor `g`
    /// it violates, a feasible one at most `Σ_f hi_f`, and `H` exceeds the difference,
    /// `hi_g + Σ_{f≠g} (hi_f − lo_f)`. So the minimum energy is attained by a feasible
    /// labelling whenever there is one, and a minimiser that never accepts an energy increase
    /// (α-expansion, swap, ICM) never moves from a feasible labelling to an infeasible one.
    /// Up to rounding in the sum: keep finite costs well inside `f64` precision of `H`.
    #[default]
    Auto,
    /// Every zero entry costs this value (finite and positive). Whether it dominates the
    /// finite costs as [`ZeroCost::Auto`] guarantees is the caller's choice; `1e9` does for
    /// any model of fewer than 10⁵ factors whose finite costs lie within ±10³
    /// (`10³ + 10⁵ · 2·10³ < 10⁹`).
    Fixed(f64),
}

/// Options of [`read_uai`] and [`parse_uai`].
#[derive(Debug, Clone, PartialEq)]
pub struct UaiOptions {
    /// The finite cost that stands for a zero factor value.
    pub zero_cost: ZeroCost,
    /// The most labels the model may have in total (`Σ_p L_p`, the length of its dense unary
    /// table). A file declares cardinalities with a few bytes each and the unary table is
    /// allocated from them, so this bounds the memory a small file can claim. Default `2²⁸`
    /// (2 GiB of unary costs).
    pub max_total_labels: u64,
}

impl Default for UaiOptions {
    fn default() -> Self {
        Self {
            zero_cost: ZeroCost::Auto,
            max_total_labels: 1 << 28,
        }
    }
}

impl UaiOptions {
    /// Checks the options: a fixed zero cost must be finite and positive.
    pub fn check(&self) -> Result<()> {
        if let ZeroCost::Fixed(h) = self.zero_cost
            && !(h.is_finite() && h > 0.0)
        {
            return Err(InferError::InvalidParameter {
                name: "zero_cost",
                reason: format!("a fixed zero cost must be finite and positive, got {h}"),
            });
        }
        Ok(())
    }
}

/// A UAI model in pairwise form.
#[derive(Debug, Clone)]
pub struct UaiModel {
    /// The model; its energy plus [`Self::constant`] is `−ln` of the product of the factors.
    pub mrf: PairwiseMrf,
    /// The cost of the arity-0 factors, which no labelling changes.
    pub constant: f64,
    /// How many table entries were zero (and hold the hard cost) among those that can be
    /// evaluated.
    pub zero_entries: usize,
    /// The cost given to each zero entry, if there was any.
    pub hard_cost: Option<f64>,
}

/// Reads a UAI `MARKOV` file, plain or gzip (recognised by its magic bytes).
pub fn read_uai(path: impl AsRef<Path>, options: &UaiOptions) -> Result<UaiModel> {
    let path = path.as_ref();
    parse_uai(text::open(path)?, &path.display().to_string(), options)
}

/// The next token, or an error at end of file saying what was expected.
fn expect_token<R: BufRead>(
    lines: &mut Lines<R>,
    expected: impl FnOnce() -> String,
) -> Result<(usize, &[u8])> {
    if lines.next_token()?.is_none() {
        let eof = lines.eof_line();
        return Err(lines.error_at(
            eof,
            format!("expected {}, found the end of file", expected()),
        ));
    }
    Ok(lines.current_token())
}

/// A count or index token: a non-negative integer at most `max`.
fn uint_token<R: BufRead>(
    lines: &mut Lines<R>,
    max: u64,
    expected: impl Fn() -> String,
) -> Result<(u64, usize)> {
    let (ln, tok) = expect_token(lines, &expected)?;
    match parse_u64(tok) {
        Some(v) if v <= max => Ok((v, ln)),
        Some(v) => Err(lines.error_at(
            ln,
            format!("{} is {v}, which cannot fit: at most {max}", expected()),
        )),
        None => {
            let found = show(tok);
            Err(lines.error_at(ln, format!("expected {}, found `{found}`", expected())))
        }
    }
}

/// A factor's scope as read: arity and up to two variables.
#[derive(Debug, Clone, Copy)]
struct Scope {
    arity: u8,
    vars: [u32; 2],
}

/// Where the entries of a table go.
enum Sink {
    Constant,
    /// Unary costs starting at this offset.
    Unary(usize),
    /// The diagonal of an `L × L` table over one variable, into its unary costs.
    Diagonal(usize, usize),
    /// A new edge's table.
    Edge,
}

/// Smallest and largest finite cost of one factor.
struct Range {
    lo: f64,
    hi: f64,
}

impl Range {
    fn new() -> Self {
        Self {
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
        }
    }
    fn add(&mut self, c: f64) {
        self.lo = self.lo.min(c);
        self.hi = self.hi.max(c);
    }
}

/// Parses a UAI `MARKOV` model from `reader` (plain or gzip); `name` names the input in errors.
///
/// Every malformed input is an [`InferError::Parse`] naming the 1-based line: a missing
/// `MARKOV` header (or another network type), counts that are not integers or cannot fit
/// ([`UAI_MAX_VARIABLES`], [`UAI_MAX_FACTORS`], [`UaiOptions::max_total_labels`]), zero
/// cardinalities, variables out of range, factors of arity above 2 (named by index), a table
/// whose entry count is not the product of its scope's cardinalities, entries that are
/// negative, `nan`, `inf` or not numbers, a file that ends early (at the line of end of
/// file), and content after the last table.
pub fn parse_uai<R: BufRead>(reader: R, name: &str, options: &UaiOptions) -> Result<UaiModel> {
    options.check()?;
    let mut lines = Lines::new(reader, name)?;

    let (ln, tok) = expect_token(&mut lines, || "the network type `MARKOV`".into())?;
    if tok != b"MARKOV" {
        let found = show(tok);
        return Err(lines.error_at(
            ln,
            format!("expected the network type `MARKOV`, found `{found}` (only Markov networks are read)"),
        ));
    }

    let (n, _) = uint_token(&mut lines, UAI_MAX_VARIABLES, || {
        "the number of variables".into()
    })?;
    let n = n as usize;
    let mut cards: Vec<u32> = Vec::with_capacity(n.min(PREALLOC_CAP));
    let mut total_labels = 0u64;
    for v in 0..n {
        let (c, ln) = uint_token(&mut lines, u32::MAX as u64, || {
            format!("the cardinality of variable {v} (of {n})")
        })?;
        if c == 0 {
            return Err(lines.error_at(ln, format!("variable {v} has cardinality 0")));
        }
        total_labels = total_labels.saturating_add(c);
        if total_labels > options.max_total_labels {
            return Err(lines.error_at(
                ln,
                format!(
                    "the cardinalities add up to more than {} labels (UaiOptions::max_total_labels)",
                    options.max_total_labels
                ),
            ));
        }
        cards.push(c as u32);
    }

    let (f, _) = uint_token(&mut lines, UAI_MAX_FACTORS, || {
        "the number of factors".into()
    })?;
    let f = f as usize;
    let mut scopes: Vec<Scope> = Vec::with_capacity(f.min(PREALLOC_CAP));
    for k in 0..f {
        let (arity, ln) = uint_token(&mut lines, u64::MAX, || {
            format!("the arity of factor {k} (of {f})")
        })?;
        if arity > 2 {
            return Err(lines.error_at(
                ln,
                format!(
                    "factor {k} has arity {arity}: only factors of arity 0, 1 and 2 fit a pairwise model"
                ),
            ));
        }
        let mut vars = [0u32; 2];
        for (slot, var) in vars.iter_mut().enumerate().take(arity as usize) {
            let (v, ln) = uint_token(&mut lines, u64::MAX, || {
                format!("variable {slot} of factor {k}'s scope")
            })?;
            if v >= n as u64 {
                return Err(
                    lines.error_at(ln, format!("factor {k}: variable {v} out of range 0..{n}"))
                );
            }
            *var = v as u32;
        }
        scopes.push(Scope {
            arity: arity as u8,
            vars,
        });
    }

    // Offsets of each variable's unary block: Σ L_p ≤ max_total_labels was checked.
    let mut unary_offsets = Vec::with_capacity(n + 1);
    unary_offsets.push(0usize);
    for &c in &cards {
        unary_offsets.push(unary_offsets.last().unwrap_or(&0) + c as usize);
    }
    let mut unary = vec![0.0f64; total_labels as usize];
    // Positions in `unary` that receive one hard cost each (once per zero entry).
    let mut unary_hard: Vec<usize> = Vec::new();
    let mut edges: Vec<Edge> = Vec::new();
    let mut offsets: Vec<usize> = vec![0];
    let mut values: Vec<f64> = Vec::new();
    let mut constant = 0.0;
    let mut constant_hard = 0usize;
    let mut zero_entries = 0usize;
    let mut span_sum = 0.0f64;
    let mut hi_max = f64::NEG_INFINITY;

    for (k, scope) in scopes.iter().enumerate() {
        let [u, v] = scope.vars;
        let (entries, sink) = match scope.arity {
            0 => (1u64, Sink::Constant),
            1 => (
                cards[u as usize] as u64,
                Sink::Unary(unary_offsets[u as usize]),
            ),
            _ if u == v => {
                let l = cards[u as usize] as u64;
                (l * l, Sink::Diagonal(unary_offsets[u as usize], l as usize))
            }
            _ => (
                cards[u as usize] as u64 * cards[v as usize] as u64,
                Sink::Edge,
            ),
        };
        let (count, ln) = uint_token(&mut lines, u64::MAX, || {
            format!("the entry count of factor {k}'s table")
        })?;
        if count != entries {
            return Err(lines.error_at(
                ln,
                format!(
                    "factor {k}: expected {entries} entries (the product of its scope's cardinalities), found the count {count}"
                ),
            ));
        }
        let mut range = Range::new();
        for idx in 0..entries as usize {
            let (ln, tok) = expect_token(&mut lines, || {
                format!("entry {idx} of factor {k}'s {entries} entries")
            })?;
            let cost = neg_ln_probability(tok).map_err(|m| {
                text::parse_error(name, ln, format!("factor {k}, entry {idx}: {m}"))
            })?;
            match sink {
                Sink::Constant => match cost {
                    Some(c) => constant += c,
                    None => constant_hard += 1,
                },
                Sink::Unary(off) => match cost {
                    Some(c) => {
                        unary[off + idx] += c;
                        range.add(c);
                    }
                    None => unary_hard.push(off + idx),
                },
                Sink::Diagonal(off, l) => {
                    if idx % (l + 1) == 0 {
                        let a = idx / l;
                        match cost {
                            Some(c) => {
                                unary[off + a] += c;
                                range.add(c);
                            }
                            None => unary_hard.push(off + a),
                        }
                    }
                }
                Sink::Edge => {
                    if let Some(c) = cost {
                        range.add(c);
                    }
                    // ∞ marks a zero entry until the hard cost is known.
                    values.push(cost.unwrap_or(f64::INFINITY));
                }
            }
        }
        if let Sink::Edge = sink {
            edges.push(Edge::new(u, v, 1.0));
            offsets.push(values.len());
        }
        if range.lo <= range.hi {
            span_sum += range.hi - range.lo;
            hi_max = hi_max.max(range.hi);
        }
    }

    if let Some((ln, tok)) = lines.next_token()? {
        let found = show(tok);
        return Err(text::parse_error(
            name,
            ln,
            format!("expected the end of file after the last table, found `{found}`"),
        ));
    }

    let edge_zeros = values.iter().filter(|c| c.is_infinite()).count();
    zero_entries += unary_hard.len() + edge_zeros + constant_hard;
    let hard_cost = (zero_entries > 0).then(|| match options.zero_cost {
        ZeroCost::Fixed(h) => h,
        ZeroCost::Auto if hi_max.is_finite() => 1.0 + hi_max + span_sum,
        ZeroCost::Auto => 1.0,
    });
    if let Some(h) = hard_cost {
        if !h.is_finite() {
            return Err(text::parse_error(
                name,
                0,
                "the finite costs span too wide a range for a finite hard cost",
            ));
        }
        for &i in &unary_hard {
            unary[i] += h;
        }
        for c in values.iter_mut().filter(|c| c.is_infinite()) {
            *c = h;
        }
        constant += constant_hard as f64 * h;
    }
    let mrf = PairwiseMrf::new(
        cards,
        unary,
        edges,
        PairwiseCost::PerEdge { offsets, values },
    )
    .map_err(|e| text::parse_error(name, 0, format!("invalid model: {e}")))?;
    Ok(UaiModel {
        mrf,
        constant,
        zero_entries,
        hard_cost,
    })
}

/// `−ln p` of a probability written in decimal, or `None` for `p = 0`.
///
/// The decimal exponent is kept apart from the mantissa, `−ln(m·10^e) = −ln m − e·ln 10`, so
/// `1e-500` gives 1151.29 rather than the infinite cost of its `f64` underflow, and `1e400`
/// gives −921.03.
fn neg_ln_probability(tok: &[u8]) -> std::result::Result<Option<f64>, String> {
    let bad = || format!("expected a non-negative number, found `{}`", show(tok));
    let mut i = 0;
    let negative = match tok.first() {
        Some(b'-') => {
            i = 1;
            true
        }
        Some(b'+') => {
            i = 1;
            false
        }
        _ => false,
    };
    let digits_from = |mut i: usize| {
        while i < tok.len() && tok[i].is_ascii_digit() {
            i += 1;
        }
        i
    };
    let int_start = i;
    i = digits_from(i);
    let int_digits = &tok[int_start..i];
    let mut frac_digits: &[u8] = &[];
    if tok.get(i) == Some(&b'.') {
        let start = i + 1;
        i = digits_from(start);
        frac_digits = &tok[start..i];
    }
    if int_digits.is_empty() && frac_digits.is_empty() {
        return Err(bad());
    }
    let mut exponent: i64 = 0;
    if matches!(tok.get(i), Some(b'e' | b'E')) {
        i += 1;
        let exp_negative = match tok.get(i) {
            Some(b'-') => {
                i += 1;
                true
            }
            Some(b'+') => {
                i += 1;
                false
            }
            _ => false,
        };
        let start = i;
        i = digits_from(start);
        if i == start {
            return Err(bad());
        }
        for &d in &tok[start..i] {
            exponent = exponent * 10 + (d - b'0') as i64;
            if exponent > 1_000_000_000_000 {
                return Err(format!("exponent out of range in `{}`", show(tok)));
            }
        }
        if exp_negative {
            exponent = -exponent;
        }
    }
    if i != tok.len() {
        return Err(bad());
    }
    let mut significant = int_digits
        .iter()
        .chain(frac_digits)
        .copied()
        .skip_while(|&d| d == b'0')
        .peekable();
    if significant.peek().is_none() {
        return Ok(None);
    }
    if negative {
        return Err(format!(
            "expected a non-negative number, found {}",
            show(tok)
        ));
    }
    // The grammar checked above is a subset of what Rust's parser accepts.
    let p: f64 = std::str::from_utf8(tok)
        .ok()
        .and_then(|s| s.parse().ok())
        .ok_or_else(bad)?;
    if p.is_normal() {
        return Ok(Some(-p.ln()));
    }
    // Underflow or overflow in f64: value = 0.d₁d₂… × 10^(e10), with d₁ ≠ 0.
    let leading_zeros = int_digits
        .iter()
        .chain(frac_digits)
        .take_while(|&&d| d == b'0')
        .count() as i64;
    let e10 = int_digits.len() as i64 + exponent - leading_zeros;
    let mut mantissa = 0u64;
    let mut scale = 0i32;
    for d in significant.take(19) {
        mantissa = mantissa * 10 + (d - b'0') as u64;
        scale += 1;
    }
    let m = mantissa as f64 / 10f64.powi(scale);
    Ok(Some(-(m.ln() + e10 as f64 * LN_10)))
}

/// Writes the probability `exp(−cost)` so that [`neg_ln_probability`] gives back `cost` to
/// within float precision: in plain `f64` form where that is a normal number, otherwise as
/// `m e E` with the exponent computed from `−cost / ln 10`.
fn write_probability(w: &mut dyn Write, cost: f64) -> std::io::Result<()> {
    let p = (-cost).exp();
    if p.is_normal() && p.is_finite() {
        return write!(w, "{}", Num(p));
    }
    let x = -cost / LN_10;
    let mut e = x.floor();
    let mut m = 10f64.powf(x - e);
    if m >= 10.0 {
        m /= 10.0;
        e += 1.0;
    }
    write!(w, "{m:?}e{}", e as i64)
}

/// Writes `mrf` as a UAI `MARKOV` file, atomically (a temporary file in the same folder, then
/// a rename); a path ending in `.gz` is written gzip-compressed.
///
/// One unary factor per site, then one pairwise factor per edge (scope `i j`, table
/// `exp(−V_e(a, b))` with `b` changing fastest, the edge weight included). Factor values are
/// `exp(−cost)`; where that underflows or overflows `f64` it is written with an explicit
/// decimal exponent (`3.2e-500`), so [`read_uai`] gives back every cost to within float
/// precision and the energy of every labelling with it.
///
/// This is the input from which `toulbar2 FILE.uai` proves exact optima (MPE). toulbar2
/// shifts every table's minimum cost to 0 and converts costs to fixed point (`-precision`,
/// 7 decimals by default), so its reported `Optimum: N` is about `10⁷ · (E(x) − Σ_f min_f)`;
/// measured with toulbar2 1.1.1 it agrees to about 7 significant digits of the energy, and it
/// cannot read factor values beyond its extended-precision range (|cost| above about 11356).
/// Compare energies by evaluating its solution (`-w=FILE`) with [`PairwiseMrf::energy`], and
/// use [`write_wcsp`](crate::write_wcsp) where costs are large or exact control of the
/// rounding matters.
pub fn write_uai(path: impl AsRef<Path>, mrf: &PairwiseMrf) -> Result<()> {
    let n = mrf.num_sites();
    text::write_atomic(path.as_ref(), |w| {
        writeln!(w, "MARKOV")?;
        writeln!(w, "{n}")?;
        let mut sep = "";
        for &l in mrf.label_counts() {
            write!(w, "{sep}{l}")?;
            sep = " ";
        }
        writeln!(w)?;
        writeln!(w, "{}", n + mrf.edges().len())?;
        for p in 0..n {
            writeln!(w, "1 {p}")?;
        }
        for e in mrf.edges() {
            writeln!(w, "2 {} {}", e.i, e.j)?;
        }
        for p in 0..n {
            writeln!(w)?;
            writeln!(w, "{}", mrf.num_labels(p))?;
            let mut sep = "";
            for &u in mrf.unary(p) {
                w.write_all(sep.as_bytes())?;
                write_probability(w, u)?;
                sep = " ";
            }
            writeln!(w)?;
        }
        for (k, e) in mrf.edges().iter().enumerate() {
            let (li, lj) = (mrf.num_labels(e.i as usize), mrf.num_labels(e.j as usize));
            writeln!(w)?;
            writeln!(w, "{}", li * lj)?;
            for a in 0..li as u32 {
                let mut sep = "";
                for b in 0..lj as u32 {
                    w.write_all(sep.as_bytes())?;
                    write_probability(w, mrf.pairwise(k, a, b))?;
                    sep = " ";
                }
                writeln!(w)?;
            }
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn probabilities_by_hand() {
        let c = |s: &str| neg_ln_probability(s.as_bytes());
        assert_eq!(c("1"), Ok(Some(0.0)));
        assert_eq!(c("0"), Ok(None));
        assert_eq!(c("0.000"), Ok(None));
        assert_eq!(c("-0"), Ok(None));
        assert_eq!(c("0e-999999"), Ok(None));
        assert!((c("0.5").unwrap().unwrap() - 2f64.ln()).abs() < 1e-15);
        // 1e-500: −ln = 500·ln 10.
        let big = c("1e-500").unwrap().unwrap();
        assert!((big - 500.0 * LN_10).abs() < 1e-10, "{big}");
        let big = c("0.0025e-400").unwrap().unwrap();
        // 0.0025e-400 = 2.5e-403.
        assert!((big - (403.0 * LN_10 - 2.5f64.ln())).abs() < 1e-10, "{big}");
        let neg = c("2.5E+400").unwrap().unwrap();
        assert!((neg + (400.0 * LN_10 + 2.5f64.ln())).abs() < 1e-10, "{neg}");
        for bad in [
            "-0.5", "inf", "nan", "1e", ".", "e5", "1.2.3", "0x10", "", "1e5x",
        ] {
            assert!(c(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn probability_writing_round_trips() {
        for cost in [
            0.0, 1.0, -1.0, 0.3, 700.0, 709.0, 745.0, 746.0, 1e4, 1e9, -709.0, -800.0, -1e6,
        ] {
            let mut s = Vec::new();
            write_probability(&mut s, cost).unwrap();
            let back = neg_ln_probability(&s).unwrap().unwrap();
            let tol = 1e-13 * cost.abs().max(1.0);
            assert!((back - cost).abs() <= tol, "{cost} → {} → {back}", show(&s));
        }
    }
}
