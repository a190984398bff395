//! Boykov–Kolmogorov max-flow / min-cut ([`MaxFlow`]).
//!
//! Y. Boykov and V. Kolmogorov, "An Experimental Comparison of Min-Cut/Max-Flow Algorithms
//! for Energy Minimization in Vision", IEEE TPAMI 26(9), 2004: two search trees (one grown
//! from the source, one from the sink), a FIFO of active nodes, augmentation along the path
//! found where the trees touch, and adoption of the orphans that the saturated arcs cut off
//! (with the timestamp / distance heuristic for the origin check). Search trees are reused
//! after capacity changes as in P. Kohli and P. Torr, "Dynamic Graph Cuts for Efficient
//! Inference in Markov Random Fields", IEEE TPAMI 29(12), 2007 ([`MaxFlow::maxflow_reuse`]).
//!
//! The layout is index based: arcs live in reverse pairs (the sister of arc `a` is `a ^ 1`),
//! every index is a `u32`, and each node keeps a single residual terminal capacity
//! (positive: residual from the source, negative: residual to the sink). The arcs leaving
//! a node form a list threaded through a separate `next` array, newest first as in the
//! Boykov–Kolmogorov code (so both visit arcs in the same order and compute the same flow,
//! bit for bit with `f64`). A CSR array sorted by tail at the first solve was tried and
//! measured slower on the 512² grid benches: its counting sort cost 15–20% of the solve,
//! more than the list walks it saved; on k-NN graphs it was about 15% faster.

mod bk;
mod graph;

pub use graph::MaxFlow;

/// Node handle of a [`MaxFlow`] graph (`0..num_nodes()`).
pub type NodeId = u32;

/// Edge handle returned by [`MaxFlow::add_edge`]: the index of the forward arc `i → j`; its
/// reverse arc `j → i` is `arc ^ 1`.
pub type ArcId = u32;

/// Side of the minimum cut a node lies on after a solve.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Segment {
    /// The source side `S` (the terminal `s` and everything it still reaches, plus free nodes).
    Source,
    /// The sink side `T` (nodes that still reach the terminal `t` in the residual graph).
    Sink,
}

/// A number type usable as an arc capacity of [`MaxFlow`]: `i32`, `i64` or `f64`.
///
/// A residual capacity `r` counts as usable when `r > 0` ([`Capacity::is_positive`]); every
/// other value (zero, negative, and NaN for `f64`) is treated as saturated, exactly as the
/// Boykov–Kolmogorov code does with its `if (r_cap)` tests on non-negative residuals.
pub trait Capacity:
    Copy
    + PartialOrd
    + Default
    + Send
    + Sync
    + std::fmt::Debug
    + 'static
    + core::ops::Add<Output = Self>
    + core::ops::Sub<Output = Self>
    + core::ops::AddAssign
    + core::ops::SubAssign
    + core::ops::Neg<Output = Self>
{
    /// The additive identity.
    const ZERO: Self;

    /// Conversion from `f64`. Integer types round to the nearest integer (halves away from
    /// zero, [`f64::round`]) and saturate at their range; NaN becomes 0. `f64` is the identity.
    fn from_f64(x: f64) -> Self;

    /// Conversion to `f64` (exact for `i32` and `f64`, nearest for large `i64`).
    fn to_f64(self) -> f64;

    /// `self > 0`: the residual can carry flow.
    #[inline(always)]
    fn is_positive(self) -> bool {
        self > Self::ZERO
    }

    /// `self < 0`.
    #[inline(always)]
    fn is_negative(self) -> bool {
        self < Self::ZERO
    }

    /// The smaller of two values (`self` when they compare equal or are unordered).
    #[inline(always)]
    fn min_cap(self, other: Self) -> Self {
        if other < self { other } else { self }
    }

    /// `max(self, 0)`.
    #[inline(always)]
    fn positive_part(self) -> Self {
        if self > Self::ZERO { self } else { Self::ZERO }
    }

    /// Whether the value is finite (always true for integers).
    #[inline(always)]
    fn is_finite_cap(self) -> bool {
        true
    }
}

macro_rules! int_capacity {
    ($($t:ty),*) => {$(
        impl Capacity for $t {
            const ZERO: Self = 0;

            #[inline]
            fn from_f64(x: f64) -> Self {
                // `as` saturates at the type's range and maps NaN to 0.
                x.round() as $t
            }

            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
        }
    )*};
}

int_capacity!(i32, i64);

impl Capacity for f64 {
    const ZERO: Self = 0.0;

    #[inline]
    fn from_f64(x: f64) -> Self {
        x
    }

    #[inline]
    fn to_f64(self) -> f64 {
        self
    }

    #[inline(always)]
    fn is_finite_cap(self) -> bool {
        self.is_finite()
    }
}

// Solvers are shared across rayon workers (one graph per component or per move).
const _: () = {
    const fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<MaxFlow<i32>>();
    assert_send_sync::<MaxFlow<i64>>();
    assert_send_sync::<MaxFlow<f64>>();
};
