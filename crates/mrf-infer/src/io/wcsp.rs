//! The weighted CSP format (`.wcsp`) of toulbar2, written from a [`PairwiseMrf`] so that
//! toulbar2 can prove exact optima of models whose costs a UAI file cannot carry to it.
//!
//! toulbar2 reads UAI factor values in extended precision, which ends at `exp(−11356)`: a
//! cost beyond about ±11356 is read as a zero (forbidden) or infinite factor value, or not
//! read at all. The `.wcsp` format holds integer costs directly, so the only loss is the
//! rounding to a fixed point, as in toulbar2's own conversion of UAI files.

use std::path::Path;

use crate::error::{InferError, Result};
use crate::io::text;
use crate::model::PairwiseMrf;

/// How the costs of a written `.wcsp` file relate to the model's energy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WcspScaling {
    /// Integer costs are `round(scale · (cost − min))` per factor.
    pub scale: f64,
    /// `Σ_f min_f`: the sum of the factors' smallest costs, removed so that every integer
    /// cost is non-negative.
    pub offset: f64,
    /// The upper bound written in the header: one more than the largest total cost, so that
    /// no labelling is forbidden.
    pub upper_bound: u64,
}

impl WcspScaling {
    /// The energy of a labelling whose `.wcsp` cost is `cost`: `cost / scale + offset`, to
    /// within half a unit of `1/scale` per factor.
    pub fn energy(&self, cost: u64) -> f64 {
        cost as f64 / self.scale + self.offset
    }
}

/// Writes `mrf` as a toulbar2 `.wcsp` file, atomically (a temporary file in the same folder,
/// then a rename; a path ending in `.gz` is written gzip-compressed).
///
/// One unary cost function per site and one binary cost function per edge (its weight
/// included), each shifted by its smallest cost and scaled by `scale` to integers, with
/// default cost 0 and only the non-zero tuples listed. Returns the [`WcspScaling`] that maps
/// toulbar2's reported `Optimum` back to an energy; it rounds every cost to `1/scale`, so
/// compare energies by evaluating toulbar2's solution (`-w`) with [`PairwiseMrf::energy`].
///
/// Fails with [`InferError::InvalidParameter`] if `scale` is not finite and positive, or if
/// the scaled total cost does not fit toulbar2's 64-bit costs (below 2⁶² here).
pub fn write_wcsp(path: impl AsRef<Path>, mrf: &PairwiseMrf, scale: f64) -> Result<WcspScaling> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(InferError::InvalidParameter {
            name: "scale",
            reason: format!("must be finite and positive, got {scale}"),
        });
    }
    let n = mrf.num_sites();
    let limit = (1u64 << 62) as f64;
    let mut offset = 0.0;
    let mut total = 0.0f64;
    let mut unary_min = Vec::with_capacity(n);
    for p in 0..n {
        let u = mrf.unary(p);
        let (lo, hi) = min_max(u.iter().copied());
        unary_min.push(lo);
        offset += lo;
        total += ((hi - lo) * scale).round();
    }
    let mut edge_min = Vec::with_capacity(mrf.edges().len());
    for (k, e) in mrf.edges().iter().enumerate() {
        let (li, lj) = (mrf.num_labels(e.i as usize), mrf.num_labels(e.j as usize));
        let (lo, hi) = min_max(
            (0..li as u32).flat_map(|a| (0..lj as u32).map(move |b| mrf.pairwise(k, a, b))),
        );
        edge_min.push(lo);
        offset += lo;
        total += ((hi - lo) * scale).round();
    }
    // Also catches a NaN or infinite total.
    if !total.is_finite() || total + 1.0 >= limit {
        return Err(InferError::InvalidParameter {
            name: "scale",
            reason: format!(
                "the scaled costs add up to {total:e}, beyond the 2⁶² that toulbar2's costs hold"
            ),
        });
    }
    let upper_bound = total as u64 + 1;
    let int_cost = |c: f64, lo: f64| ((c - lo) * scale).round() as u64;
    text::write_atomic(path.as_ref(), |w| {
        writeln!(
            w,
            "mrf {n} {} {} {upper_bound}",
            mrf.max_labels(),
            n + mrf.edges().len()
        )?;
        let mut sep = "";
        for &l in mrf.label_counts() {
            write!(w, "{sep}{l}")?;
            sep = " ";
        }
        writeln!(w)?;
        for p in 0..n {
            let u = mrf.unary(p);
            let nonzero = u
                .iter()
                .filter(|&&c| int_cost(c, unary_min[p]) != 0)
                .count();
            writeln!(w, "1 {p} 0 {nonzero}")?;
            for (a, &c) in u.iter().enumerate() {
                let v = int_cost(c, unary_min[p]);
                if v != 0 {
                    writeln!(w, "{a} {v}")?;
                }
            }
        }
        for (k, e) in mrf.edges().iter().enumerate() {
            let (li, lj) = (
                mrf.num_labels(e.i as usize) as u32,
                mrf.num_labels(e.j as usize) as u32,
            );
            let lo = edge_min[k];
            let cost = |a, b| int_cost(mrf.pairwise(k, a, b), lo);
            let nonzero = (0..li)
                .flat_map(|a| (0..lj).map(move |b| (a, b)))
                .filter(|&(a, b)| cost(a, b) != 0)
                .count();
            writeln!(w, "2 {} {} 0 {nonzero}", e.i, e.j)?;
            for a in 0..li {
                for b in 0..lj {
                    let v = cost(a, b);
                    if v != 0 {
                        writeln!(w, "{a} {b} {v}")?;
                    }
                }
            }
        }
        Ok(())
    })?;
    Ok(WcspScaling {
        scale,
        offset,
        upper_bound,
    })
}

fn min_max(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), c| {
        (lo.min(c), hi.max(c))
    })
}
