//! Kernel Bellman errors (paper §2, §3.1): the "structure penalty" of Markov field policies.
//!
//! The value of a policy at step t is represented through the kernel, `V_t = K_{π_t} w_t`, and
//! the Bellman error of the pair `(π_t, π_{t+1})` is how badly such a value satisfies the
//! Bellman equation on the sampled states (paper §2):
//!
//! ```text
//! BE(K, w_{t:t+1}, π_{t:t+1}) = ‖K_{π_t} w_t − γ T̂_{π_t} K_{π_{t+1}} w_{t+1} − R‖
//! ```
//!
//! Every problem here is one instance of a single core, [`minimize_residual`]:
//!
//! ```text
//! min_w  ‖A w − b‖ + ρ · pen(w)          (L1: ‖·‖₁;  L2: ‖·‖₂²)
//! ```
//!
//! over a sparse `A` ([`SparseMatrix`]), with
//!
//! | problem | `A` | `b` |
//! |---|---|---|
//! | one step ([`step_bellman_error`]) | `K_{π_t}` | `R + γ T̂_{π_t} K_{π_{t+1}} w_{t+1}` |
//! | whole horizon ([`horizon_bellman_error`]) | block bidiagonal: `K_{π_t}` and `−γ T̂_{π_t} K_{π_{t+1}}` | `(R_0, …, R_{H−1})` |
//! | stationary ([`stationary_bellman_error`]) | `K_π − γ T̂_π K_π` | `R` |
//! | dictionary ([`dictionary_bellman_error`]) | `K_{n×m} − γ T̂ K′_{n′×m}` | `R` |
//!
//! # Why a regulariser (docs/design.md §3, "a pitfall in the Bellman error")
//!
//! With `w` free and `K_{π_t}` square and invertible, the one-step error is 0 for every policy:
//! a policy whose neighbouring states rarely share actions has `K_π ≈ I`, which fits anything.
//! That is the opposite of the paper's intent, that smooth policies score lower. The penalties
//! of [`Regularizer`] restore it: the RKHS norm `ρ wᵀ K_π w` (kernel ridge / GP-TD) charges for
//! values that are not smooth on the graph; `ρ‖w‖₁` and the plain ridge `ρ‖w‖₂²` charge for
//! weight. A value that a smooth policy's kernel explains with small weights then scores lower.
//!
//! The RKHS penalty is a norm only when the Gram matrix is positive semi-definite. A graph
//! kernel `K = I + W∘S` need not be (a path of three states with weights 0.9 has the eigenvalue
//! `1 − 0.9·√2 < 0`): on an indefinite Gram the penalty rewards some large weights, and the L1
//! problem stops being convex. Both are detected (a Cholesky factorisation of the Gram shifted
//! by a small tolerance) and reported as [`RlError::NotPositiveSemidefinite`] rather than
//! answered wrongly.
//!
//! # Solvers
//!
//! The L1 problem is a linear program (with `ρ‖w‖₁` or without a penalty) or a convex quadratic
//! program (RKHS, ridge), solved by the interior-point solver `clarabel` to a relative duality
//! gap of about 1e-10. The L2 problems have closed forms, solved with faer's sparse Cholesky:
//! `(AᵀA + ρI) w = Aᵀb` (ridge), `(AᵀA + ρG) w = Aᵀb` (RKHS); plain least squares takes the
//! minimum-norm solution (see [`minimize_residual`]); L2 with `ρ‖w‖₁` (the lasso) goes through
//! the QP. [`BellmanMethod::Conic`] sends every problem through clarabel, a cross-check of the
//! closed forms.
//!
//! Reported values are recomputed from the returned weights (`r = A w − b`), so they are
//! consistent with them whatever the solver's tolerance.

use std::collections::HashMap;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
    SupportedConeT, ZeroConeT,
};
use faer::linalg::solvers::{Solve, SolveLstsq};
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, MatMut, Side};
use mrf_graph::SparseGram;

use crate::dataset::Dataset;
use crate::error::{RlError, check_finite, check_gamma};

// ---------------------------------------------------------------------------------------------
// Parameters
// ---------------------------------------------------------------------------------------------

/// The norm of the Bellman residual.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BellmanNorm {
    /// `‖r‖₁`, the paper's norm (§2): a linear program.
    #[default]
    L1,
    /// `‖r‖₂²` in the objective (closed form); the reported norm is `‖r‖₂`.
    L2,
}

/// The penalty `pen(w)` added to the residual norm with weight ρ (docs/design.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Regularizer {
    /// No penalty: the weights are free (see the pitfall in the module docs).
    #[default]
    None,
    /// `ρ‖w‖₁`; keeps the L1 problem a linear program.
    L1,
    /// `ρ wᵀ G w` with `G` the Gram matrix of the weights' kernel (`K_π`, or the dictionary's
    /// `m × m` Gram): the squared RKHS norm of the value. Requires `G` positive semi-definite.
    Rkhs,
    /// `ρ‖w‖₂²`, always convex.
    Ridge,
}

/// How the minimising weights are found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BellmanMethod {
    /// Closed forms where they exist (L2 with no penalty, ridge or RKHS), the conic solver
    /// otherwise.
    #[default]
    Direct,
    /// Always the conic solver (clarabel), also for the L2 problems that have closed forms.
    Conic,
}

/// Unchecked parameters of a kernel Bellman error; [`BellmanParams::check`] validates them.
#[derive(Debug, Clone, PartialEq)]
pub struct BellmanParams {
    gamma: f64,
    rho: f64,
    norm: BellmanNorm,
    regularizer: Regularizer,
    method: BellmanMethod,
    psd_tolerance: f64,
}

impl Default for BellmanParams {
    fn default() -> Self {
        BellmanParams {
            gamma: 1.0,
            rho: 0.0,
            norm: BellmanNorm::L1,
            regularizer: Regularizer::None,
            method: BellmanMethod::Direct,
            psd_tolerance: 1e-9,
        }
    }
}

impl BellmanParams {
    /// γ = 1, L1, no penalty (ρ = 0), direct method, PSD tolerance 1e-9.
    pub fn new() -> Self {
        Self::default()
    }

    /// The discount γ ∈ [0, 1].
    pub fn gamma(mut self, gamma: f64) -> Self {
        self.gamma = gamma;
        self
    }

    /// The penalty weight ρ ≥ 0 (ρ = 0 means no penalty whatever the regulariser).
    pub fn rho(mut self, rho: f64) -> Self {
        self.rho = rho;
        self
    }

    /// The residual norm.
    pub fn norm(mut self, norm: BellmanNorm) -> Self {
        self.norm = norm;
        self
    }

    /// The penalty.
    pub fn regularizer(mut self, regularizer: Regularizer) -> Self {
        self.regularizer = regularizer;
        self
    }

    /// The solution method.
    pub fn method(mut self, method: BellmanMethod) -> Self {
        self.method = method;
        self
    }

    /// The RKHS penalty's Gram `G` is accepted as positive semi-definite when `G + τ I` has a
    /// Cholesky factorisation, `τ = tolerance · max(1, max_i |G_ii|)`, i.e. when its smallest
    /// eigenvalue is at least about `−τ`. Finite and ≥ 0.
    pub fn psd_tolerance(mut self, tolerance: f64) -> Self {
        self.psd_tolerance = tolerance;
        self
    }

    /// Validates: γ ∈ [0, 1], ρ finite and ≥ 0, PSD tolerance finite and ≥ 0.
    pub fn check(&self) -> Result<ValidBellmanParams, RlError> {
        check_gamma(self.gamma)?;
        if !(self.rho.is_finite() && self.rho >= 0.0) {
            return Err(RlError::param(
                "rho",
                self.rho,
                "the penalty weight must be finite and non-negative",
            ));
        }
        if !(self.psd_tolerance.is_finite() && self.psd_tolerance >= 0.0) {
            return Err(RlError::param(
                "psd_tolerance",
                self.psd_tolerance,
                "the PSD tolerance must be finite and non-negative",
            ));
        }
        Ok(ValidBellmanParams(self.clone()))
    }
}

/// Parameters validated by [`BellmanParams::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidBellmanParams(BellmanParams);

impl ValidBellmanParams {
    /// γ.
    pub fn gamma(&self) -> f64 {
        self.0.gamma
    }

    /// ρ.
    pub fn rho(&self) -> f64 {
        self.0.rho
    }

    /// The residual norm.
    pub fn norm(&self) -> BellmanNorm {
        self.0.norm
    }

    /// The penalty.
    pub fn regularizer(&self) -> Regularizer {
        self.0.regularizer
    }

    /// The solution method.
    pub fn method(&self) -> BellmanMethod {
        self.0.method
    }

    /// The PSD tolerance.
    pub fn psd_tolerance(&self) -> f64 {
        self.0.psd_tolerance
    }

    /// The penalty applied: ρ = 0 switches any regulariser off.
    fn penalty(&self) -> Penalty {
        if self.0.rho == 0.0 {
            return Penalty::None;
        }
        match self.0.regularizer {
            Regularizer::None => Penalty::None,
            Regularizer::L1 => Penalty::L1(self.0.rho),
            Regularizer::Rkhs => Penalty::Rkhs(self.0.rho),
            Regularizer::Ridge => Penalty::Ridge(self.0.rho),
        }
    }
}

/// The penalty actually applied (ρ = 0 collapses every regulariser to none).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Penalty {
    None,
    L1(f64),
    Rkhs(f64),
    Ridge(f64),
}

// ---------------------------------------------------------------------------------------------
// Sparse matrices
// ---------------------------------------------------------------------------------------------

/// A sparse `nrows × ncols` matrix in CSR form with sorted, distinct column indices per row
/// (explicit zeros may be stored). It carries the `A` of [`minimize_residual`], rectangular
/// dictionary kernels and the rows of [`EmpiricalTransitions`].
#[derive(Debug, Clone, PartialEq)]
pub struct SparseMatrix {
    nrows: usize,
    ncols: usize,
    offsets: Vec<usize>,
    cols: Vec<u32>,
    values: Vec<f64>,
}

impl SparseMatrix {
    /// Removes the stored zeros (in place, rows kept in order).
    fn drop_zeros(&mut self) {
        let mut kept = 0;
        let mut start = 0;
        for i in 0..self.nrows {
            let end = self.offsets[i + 1];
            for k in start..end {
                if self.values[k] != 0.0 {
                    self.cols[kept] = self.cols[k];
                    self.values[kept] = self.values[k];
                    kept += 1;
                }
            }
            start = end;
            self.offsets[i + 1] = kept;
        }
        self.cols.truncate(kept);
        self.values.truncate(kept);
    }

    /// From `(row, col, value)` triplets; duplicates are summed. Errors: an index out of range
    /// ([`RlError::IndexOutOfRange`]), a non-finite value ([`RlError::NonFinite`]), a dimension
    /// beyond `u32` column indices.
    pub fn from_triplets(
        nrows: usize,
        ncols: usize,
        triplets: &[(usize, usize, f64)],
    ) -> Result<SparseMatrix, RlError> {
        if ncols > u32::MAX as usize {
            return Err(RlError::IndexOutOfRange {
                what: "number of columns",
                index: ncols,
                bound: u32::MAX as usize + 1,
            });
        }
        for &(i, j, v) in triplets {
            if i >= nrows {
                return Err(RlError::IndexOutOfRange {
                    what: "row",
                    index: i,
                    bound: nrows,
                });
            }
            if j >= ncols {
                return Err(RlError::IndexOutOfRange {
                    what: "column",
                    index: j,
                    bound: ncols,
                });
            }
            check_finite("matrix entry", v, || format!("({i}, {j})"))?;
        }
        // Counting sort by row, then sort each row by column and merge duplicates.
        let mut counts = vec![0usize; nrows + 1];
        for &(i, _, _) in triplets {
            counts[i + 1] += 1;
        }
        for i in 0..nrows {
            counts[i + 1] += counts[i];
        }
        let mut next = counts.clone();
        let mut entries = vec![(0u32, 0.0f64); triplets.len()];
        for &(i, j, v) in triplets {
            entries[next[i]] = (j as u32, v);
            next[i] += 1;
        }
        let mut offsets = Vec::with_capacity(nrows + 1);
        let mut cols = Vec::with_capacity(triplets.len());
        let mut values = Vec::with_capacity(triplets.len());
        offsets.push(0);
        for i in 0..nrows {
            let row = &mut entries[counts[i]..counts[i + 1]];
            row.sort_unstable_by_key(|e| e.0);
            let start = cols.len();
            for &(j, v) in row.iter() {
                if cols.len() > start && cols[cols.len() - 1] == j {
                    *values.last_mut().expect("a column was pushed") += v;
                } else {
                    cols.push(j);
                    values.push(v);
                }
            }
            offsets.push(cols.len());
        }
        Ok(SparseMatrix {
            nrows,
            ncols,
            offsets,
            cols,
            values,
        })
    }

    /// From a dense row-major `nrows × ncols` array, keeping the non-zero entries (for small
    /// problems and tests).
    pub fn from_dense(nrows: usize, ncols: usize, dense: &[f64]) -> Result<SparseMatrix, RlError> {
        if dense.len() != nrows * ncols {
            return Err(RlError::len(
                "entries of the dense matrix",
                nrows * ncols,
                dense.len(),
            ));
        }
        let triplets: Vec<_> = dense
            .iter()
            .enumerate()
            .filter(|(_, v)| **v != 0.0)
            .map(|(k, &v)| (k / ncols.max(1), k % ncols.max(1), v))
            .collect();
        SparseMatrix::from_triplets(nrows, ncols, &triplets)
    }

    /// The `n × n` identity.
    pub fn identity(n: usize) -> SparseMatrix {
        SparseMatrix {
            nrows: n,
            ncols: n,
            offsets: (0..=n).collect(),
            cols: (0..n as u32).collect(),
            values: vec![1.0; n],
        }
    }

    /// The number of rows.
    pub fn nrows(&self) -> usize {
        self.nrows
    }

    /// The number of columns.
    pub fn ncols(&self) -> usize {
        self.ncols
    }

    /// The number of stored entries.
    pub fn nnz(&self) -> usize {
        self.cols.len()
    }

    /// Row `i` as `(columns, values)`.
    ///
    /// # Panics
    /// If `i ≥ nrows()`, like slice indexing.
    pub fn row(&self, i: usize) -> (&[u32], &[f64]) {
        let r = self.offsets[i]..self.offsets[i + 1];
        (&self.cols[r.clone()], &self.values[r])
    }

    /// Entry `(i, j)`; 0 where nothing is stored or out of range.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        if i >= self.nrows || j >= self.ncols {
            return 0.0;
        }
        let (cols, values) = self.row(i);
        cols.binary_search(&(j as u32)).map_or(0.0, |p| values[p])
    }

    /// `A x`. Errors if `x.len() ≠ ncols`.
    pub fn apply(&self, x: &[f64]) -> Result<Vec<f64>, RlError> {
        if x.len() != self.ncols {
            return Err(RlError::len(
                "entries of the vector multiplied by the matrix",
                self.ncols,
                x.len(),
            ));
        }
        Ok(self.mul_vec(x))
    }

    /// `A x` for a checked `x`.
    fn mul_vec(&self, x: &[f64]) -> Vec<f64> {
        (0..self.nrows)
            .map(|i| {
                let (cols, values) = self.row(i);
                cols.iter()
                    .zip(values)
                    .fold(0.0, |s, (&j, &v)| s + v * x[j as usize])
            })
            .collect()
    }

    /// `Aᵀ x` for a checked `x` (`x.len() = nrows`).
    fn mul_transpose_vec(&self, x: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.ncols];
        for (i, &xi) in x.iter().enumerate() {
            let (cols, values) = self.row(i);
            for (&j, &v) in cols.iter().zip(values) {
                out[j as usize] += v * xi;
            }
        }
        out
    }

    /// `Aᵀ`.
    pub fn transpose(&self) -> SparseMatrix {
        let mut offsets = vec![0usize; self.ncols + 1];
        for &j in &self.cols {
            offsets[j as usize + 1] += 1;
        }
        for j in 0..self.ncols {
            offsets[j + 1] += offsets[j];
        }
        let mut next = offsets.clone();
        let mut cols = vec![0u32; self.nnz()];
        let mut values = vec![0.0; self.nnz()];
        // Rows are visited in order, so each transposed row comes out sorted.
        for i in 0..self.nrows {
            let (rc, rv) = self.row(i);
            for (&j, &v) in rc.iter().zip(rv) {
                let p = next[j as usize];
                cols[p] = i as u32;
                values[p] = v;
                next[j as usize] += 1;
            }
        }
        SparseMatrix {
            nrows: self.ncols,
            ncols: self.nrows,
            offsets,
            cols,
            values,
        }
    }

    /// `A B` (Gustavson's row-by-row product). Errors if `A.ncols ≠ B.nrows`.
    pub fn matmul(&self, rhs: &SparseMatrix) -> Result<SparseMatrix, RlError> {
        if self.ncols != rhs.nrows {
            return Err(RlError::len(
                "rows of the right factor of a matrix product",
                self.ncols,
                rhs.nrows,
            ));
        }
        let mut acc = vec![0.0; rhs.ncols];
        let mut mark = vec![usize::MAX; rhs.ncols];
        let mut touched: Vec<u32> = Vec::new();
        let mut offsets = Vec::with_capacity(self.nrows + 1);
        let mut cols = Vec::new();
        let mut values = Vec::new();
        offsets.push(0);
        for i in 0..self.nrows {
            touched.clear();
            let (ac, av) = self.row(i);
            for (&k, &a) in ac.iter().zip(av) {
                let (bc, bv) = rhs.row(k as usize);
                for (&j, &b) in bc.iter().zip(bv) {
                    let ju = j as usize;
                    if mark[ju] != i {
                        mark[ju] = i;
                        acc[ju] = 0.0;
                        touched.push(j);
                    }
                    acc[ju] += a * b;
                }
            }
            touched.sort_unstable();
            for &j in &touched {
                cols.push(j);
                values.push(acc[j as usize]);
            }
            offsets.push(cols.len());
        }
        Ok(SparseMatrix {
            nrows: self.nrows,
            ncols: rhs.ncols,
            offsets,
            cols,
            values,
        })
    }

    /// `α A + β B` for matrices of the same shape (checked by the caller), merging rows.
    fn lin_comb(alpha: f64, a: &SparseMatrix, beta: f64, b: &SparseMatrix) -> SparseMatrix {
        assert!(a.nrows == b.nrows && a.ncols == b.ncols, "shapes checked");
        let mut offsets = Vec::with_capacity(a.nrows + 1);
        let mut cols = Vec::with_capacity(a.nnz() + b.nnz());
        let mut values = Vec::with_capacity(a.nnz() + b.nnz());
        offsets.push(0);
        for i in 0..a.nrows {
            let (ac, av) = a.row(i);
            let (bc, bv) = b.row(i);
            let (mut p, mut q) = (0, 0);
            while p < ac.len() || q < bc.len() {
                let ja = ac.get(p).copied().unwrap_or(u32::MAX);
                let jb = bc.get(q).copied().unwrap_or(u32::MAX);
                if ja < jb {
                    cols.push(ja);
                    values.push(alpha * av[p]);
                    p += 1;
                } else if jb < ja {
                    cols.push(jb);
                    values.push(beta * bv[q]);
                    q += 1;
                } else {
                    cols.push(ja);
                    values.push(alpha * av[p] + beta * bv[q]);
                    p += 1;
                    q += 1;
                }
            }
            offsets.push(cols.len());
        }
        SparseMatrix {
            nrows: a.nrows,
            ncols: a.ncols,
            offsets,
            cols,
            values,
        }
    }

    /// The dense row-major matrix (for small problems and tests).
    pub fn to_dense(&self) -> Vec<f64> {
        let mut dense = vec![0.0; self.nrows * self.ncols];
        for i in 0..self.nrows {
            let (cols, values) = self.row(i);
            for (&j, &v) in cols.iter().zip(values) {
                dense[i * self.ncols + j as usize] = v;
            }
        }
        dense
    }

    /// Whether `|A_ij − A_ji| ≤ tol · max(1, max |A|)` for all entries (square matrices only).
    fn is_symmetric(&self) -> bool {
        if self.nrows != self.ncols {
            return false;
        }
        let scale = self.values.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        let t = self.transpose();
        let d = SparseMatrix::lin_comb(1.0, self, -1.0, &t);
        d.values.iter().all(|v| v.abs() <= 1e-12 * scale)
    }

    fn first_non_finite(&self) -> Option<(usize, usize, f64)> {
        (0..self.nrows).find_map(|i| {
            let (cols, values) = self.row(i);
            cols.iter()
                .zip(values)
                .find(|(_, v)| !v.is_finite())
                .map(|(&j, &v)| (i, j as usize, v))
        })
    }

    fn check_finite(&self, what: &'static str) -> Result<(), RlError> {
        match self.first_non_finite() {
            Some((i, j, v)) => Err(RlError::NonFinite {
                what,
                at: format!("entry ({i}, {j})"),
                value: v,
            }),
            None => Ok(()),
        }
    }

    /// A faer CSC copy (the CSR arrays of `Aᵀ` are the CSC arrays of `A`).
    fn to_faer(&self) -> SparseColMat<usize, f64> {
        let triplets: Vec<_> = (0..self.nrows)
            .flat_map(|i| {
                let (cols, values) = self.row(i);
                cols.iter()
                    .zip(values)
                    .map(move |(&j, &v)| Triplet::new(i, j as usize, v))
            })
            .collect();
        SparseColMat::try_new_from_triplets(self.nrows, self.ncols, &triplets)
            .expect("indices are in range and distinct")
    }
}

impl From<&SparseGram> for SparseMatrix {
    /// The Gram matrix `K_π` as a general sparse matrix (its structure is kept, zeros included).
    fn from(gram: &SparseGram) -> SparseMatrix {
        let n = gram.num_rows();
        let mut offsets = Vec::with_capacity(n + 1);
        let mut cols = Vec::with_capacity(gram.nnz());
        let mut values = Vec::with_capacity(gram.nnz());
        offsets.push(0);
        for i in 0..n {
            let (c, v) = gram.row(i);
            cols.extend_from_slice(c);
            values.extend_from_slice(v);
            offsets.push(cols.len());
        }
        SparseMatrix {
            nrows: n,
            ncols: n,
            offsets,
            cols,
            values,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Empirical transitions T̂
// ---------------------------------------------------------------------------------------------

/// The empirical transition matrix `T̂_{π_t}` (paper §3.1): row `i` is the observed
/// distribution of the successor of the sampled state `s_i` at step t under the action `π_t(s_i)`,
/// over the sampled states at step t+1 (the columns).
///
/// Each row has non-negative entries summing to at most 1. An all-zero row (nothing observed)
/// means **no bootstrap**: the Bellman target at that state is its reward alone, as for a
/// terminal state. A row summing to less than 1 (built by [`EmpiricalTransitions::from_dataset`]
/// when some observed successors were terminal) bootstraps the non-terminal fraction only.
/// Callers who want unobserved states left out of the Bellman error rather than treated as
/// terminal should drop them from the state list ([`EmpiricalTransitions::observed`]).
#[derive(Debug, Clone, PartialEq)]
pub struct EmpiricalTransitions {
    matrix: SparseMatrix,
}

impl EmpiricalTransitions {
    /// From `(row, col, weight)` triplets over `nrows` states at step t and `ncols` at t+1;
    /// weights are summed per entry and each row is normalised to sum to 1 (rows without a
    /// positive weight stay all-zero). Errors: an index out of range, a non-finite or negative
    /// weight.
    pub fn from_triplets(
        nrows: usize,
        ncols: usize,
        triplets: &[(usize, usize, f64)],
    ) -> Result<EmpiricalTransitions, RlError> {
        for &(i, j, w) in triplets {
            check_finite("transition weight", w, || format!("T̂({i}, {j})"))?;
            if w < 0.0 {
                return Err(RlError::NegativeProbability {
                    what: "empirical transition weight",
                    at: format!("T̂({i}, {j})"),
                    value: w,
                });
            }
        }
        let mut matrix = SparseMatrix::from_triplets(nrows, ncols, triplets)?;
        // A zero weight observes nothing: no entry, so that a row's pattern is what was seen.
        matrix.drop_zeros();
        for i in 0..nrows {
            let r = matrix.offsets[i]..matrix.offsets[i + 1];
            let total: f64 = matrix.values[r.clone()].iter().sum();
            if total > 0.0 {
                matrix.values[r].iter_mut().for_each(|v| *v /= total);
            }
        }
        Ok(EmpiricalTransitions { matrix })
    }

    /// For a tabular problem: among the dataset's transitions at step `t`, those from a state
    /// `states[i]` with the action `actions[i] = π_t(states[i])` are counted by successor, and
    /// row `i` is the count of each successor `next_states[j]` divided by the row's total
    /// count. Terminated transitions count in the total but add no column (their successor's
    /// value is 0), so such a row sums to less than 1. Transitions from states not in `states`,
    /// or with another action, are ignored.
    ///
    /// Errors: `actions.len() ≠ states.len()`; a state listed twice in `states` or
    /// `next_states`; a non-terminal successor of a counted transition missing from
    /// `next_states` ([`RlError::InvalidParameter`] naming it).
    pub fn from_dataset(
        data: &Dataset<usize, usize>,
        t: usize,
        states: &[usize],
        actions: &[usize],
        next_states: &[usize],
    ) -> Result<EmpiricalTransitions, RlError> {
        if actions.len() != states.len() {
            return Err(RlError::len(
                "actions, one per state at step t",
                states.len(),
                actions.len(),
            ));
        }
        let index = |list: &[usize], name: &'static str| {
            let mut map = HashMap::with_capacity(list.len());
            for (i, &s) in list.iter().enumerate() {
                if map.insert(s, i).is_some() {
                    return Err(RlError::param(name, s, "a state is listed twice"));
                }
            }
            Ok(map)
        };
        let rows = index(states, "states")?;
        let cols = index(next_states, "next_states")?;
        let mut totals = vec![0usize; states.len()];
        let mut triplets = Vec::new();
        for tr in data.transitions().iter().filter(|tr| tr.t == t) {
            let Some(&i) = rows.get(&tr.obs) else {
                continue;
            };
            if tr.action != actions[i] {
                continue;
            }
            totals[i] += 1;
            if tr.terminated {
                continue;
            }
            let Some(&j) = cols.get(&tr.next_obs) else {
                return Err(RlError::param(
                    "next_states",
                    tr.next_obs,
                    "a successor observed at step t is missing from the next step's states",
                ));
            };
            triplets.push((i, j, 1.0));
        }
        let mut matrix = SparseMatrix::from_triplets(states.len(), next_states.len(), &triplets)?;
        for (i, &total) in totals.iter().enumerate() {
            let r = matrix.offsets[i]..matrix.offsets[i + 1];
            matrix.values[r].iter_mut().for_each(|v| *v /= total as f64);
        }
        Ok(EmpiricalTransitions { matrix })
    }

    /// The number of sampled states at step t (rows).
    pub fn num_rows(&self) -> usize {
        self.matrix.nrows
    }

    /// The number of sampled states at step t+1 (columns).
    pub fn num_cols(&self) -> usize {
        self.matrix.ncols
    }

    /// Row `i` as `(columns, probabilities)`.
    ///
    /// # Panics
    /// If `i ≥ num_rows()`.
    pub fn row(&self, i: usize) -> (&[u32], &[f64]) {
        self.matrix.row(i)
    }

    /// The rows with at least one observed non-terminal successor (every stored entry is
    /// positive).
    pub fn observed(&self) -> Vec<usize> {
        (0..self.num_rows())
            .filter(|&i| self.matrix.offsets[i + 1] > self.matrix.offsets[i])
            .collect()
    }

    /// `T̂ v`: the expected next-step value of each sampled state. Errors if
    /// `v.len() ≠ num_cols()`.
    pub fn apply(&self, v: &[f64]) -> Result<Vec<f64>, RlError> {
        self.matrix.apply(v)
    }

    /// The underlying sparse matrix.
    pub fn as_matrix(&self) -> &SparseMatrix {
        &self.matrix
    }
}

// ---------------------------------------------------------------------------------------------
// Results
// ---------------------------------------------------------------------------------------------

/// The minimiser of `‖A w − b‖ + ρ pen(w)` and what it achieves.
#[derive(Debug, Clone, PartialEq)]
pub struct BellmanFit {
    /// The minimising weights `w`.
    pub weights: Vec<f64>,
    /// The Bellman residual `r = A w − b` (e.g. `K_{π_t} w_t − γ T̂ K_{π_{t+1}} w_{t+1} − R`).
    pub residual: Vec<f64>,
    /// `‖r‖₁` (L1) or `‖r‖₂` (L2): the Bellman error `BE`.
    pub residual_norm: f64,
    /// The minimised objective: `‖r‖₁ + ρ pen(w)` (L1) or `‖r‖₂² + ρ pen(w)` (L2).
    pub objective: f64,
    /// The mean absolute residual `‖r‖₁ / n`, in reward units per transition (docs/design.md §3.4):
    /// the quantity compared with the threshold ε whatever the data size.
    pub per_transition: f64,
}

/// A Bellman error over a horizon, per step and in total.
#[derive(Debug, Clone, PartialEq)]
pub struct HorizonFit {
    /// Step t's weights, residual (`K_{π_t} w_t − γ T̂_{π_t} K_{π_{t+1}} w_{t+1} − R_t`, with
    /// `w_H = 0`), its norm, its objective `‖r_t‖ + ρ pen(w_t)` and mean absolute residual.
    pub steps: Vec<BellmanFit>,
    /// The norm of the stacked residual: `Σ_t ‖r_t‖₁` (L1) or `(Σ_t ‖r_t‖₂²)^{1/2}` (L2).
    pub residual_norm: f64,
    /// `Σ_t` of the step objectives.
    pub objective: f64,
    /// `Σ_t ‖r_t‖₁ / Σ_t n_t`.
    pub per_transition: f64,
}

/// One step t of a horizon problem.
#[derive(Debug, Clone, Copy)]
pub struct HorizonStep<'a> {
    /// `K_{π_t}` over the `n_t` sampled states at t.
    pub gram: &'a SparseGram,
    /// `T̂_{π_t}`, `n_t × n_{t+1}`. At the last step `t = H − 1` it is not used (`w_H = 0`) and
    /// may have any number of columns.
    pub transitions: &'a EmpiricalTransitions,
    /// `R_t`, one per sampled state at t.
    pub rewards: &'a [f64],
}

// ---------------------------------------------------------------------------------------------
// The core
// ---------------------------------------------------------------------------------------------

/// Below this many unknowns the unregularised L2 problem is solved densely by an SVD, which
/// gives the minimum-norm minimiser even for a rank-deficient `A` (cost `O(n m²)`).
const DENSE_LSTSQ_MAX: usize = 512;

/// Relative cut-off of the singular values of a singular `AᵀA + ρG`: forming `AᵀA` squares the
/// rounding errors, so what is left of a null direction is far above `ε σ_max`.
const NORMAL_EQUATIONS_CUT: f64 = 1e-12;

/// `min_w ‖A w − b‖ + ρ pen(w)`, the core of every Bellman error here (see the module docs for
/// the norms, penalties and solvers). `gram` is the `G` of the RKHS penalty `ρ wᵀ G w`
/// (`ncols × ncols`, symmetric, positive semi-definite); it is required with
/// [`Regularizer::Rkhs`] and ρ > 0, and ignored otherwise.
///
/// L2 without a penalty is least squares. When `A` is rank-deficient the minimisers form an
/// affine set; the residual (and so the Bellman error) is the same for all of them, and the
/// weights returned are the minimum-norm minimiser (the ρ → 0 limit of ridge), computed by a
/// dense SVD (singular values below `max(n, m) · ε · σ_max` are dropped) when `m ≤ 512`. Larger
/// problems use faer's sparse QR, which needs `A` to have full column rank: a rank-deficient
/// large `A` gives [`RlError::Singular`] (add a ridge or RKHS penalty). With a ridge or RKHS
/// penalty the system `(AᵀA + ρG) w = Aᵀb` is singular only where `A` and `G` share a null
/// direction (a singular PSD Gram, e.g. two states joined with weight 1 picking the same
/// action); the residual and the value `G w` are then unique, and for `m ≤ 512` the
/// minimum-norm solution is returned (else [`RlError::Singular`]).
///
/// Errors: an empty `A`; `b.len() ≠ nrows`; non-finite entries; a missing, misshapen,
/// asymmetric or indefinite RKHS Gram ([`RlError::NotPositiveSemidefinite`]); a singular
/// system; a solver failure ([`RlError::Solver`]: infeasibility certificates, iteration limits
/// or numerical errors; clarabel's reduced-accuracy "almost solved" is accepted).
pub fn minimize_residual(
    a: &SparseMatrix,
    b: &[f64],
    gram: Option<&SparseMatrix>,
    params: &ValidBellmanParams,
) -> Result<BellmanFit, RlError> {
    let (n, m) = (a.nrows, a.ncols);
    if n == 0 {
        return Err(RlError::Empty {
            what: "the Bellman residual (no rows)",
        });
    }
    if m == 0 {
        return Err(RlError::Empty {
            what: "the weight vector (no columns)",
        });
    }
    if b.len() != n {
        return Err(RlError::len("entries of the target b", n, b.len()));
    }
    a.check_finite("the Bellman matrix A")?;
    if let Some(i) = b.iter().position(|v| !v.is_finite()) {
        return Err(RlError::NonFinite {
            what: "the Bellman target b",
            at: format!("row {i}"),
            value: b[i],
        });
    }
    let penalty = params.penalty();
    let gram = match penalty {
        Penalty::Rkhs(_) => {
            let g = gram.ok_or(RlError::param(
                "regularizer",
                "Rkhs",
                "the RKHS penalty needs the weights' Gram matrix",
            ))?;
            if g.nrows != m || g.ncols != m {
                return Err(RlError::len(
                    "rows and columns of the RKHS Gram (one per weight)",
                    m,
                    if g.nrows != m { g.nrows } else { g.ncols },
                ));
            }
            g.check_finite("the RKHS Gram")?;
            if !g.is_symmetric() {
                return Err(RlError::param(
                    "gram",
                    "asymmetric",
                    "the RKHS Gram must be symmetric",
                ));
            }
            check_psd(g, params.psd_tolerance())?;
            Some(g)
        }
        _ => None,
    };
    let weights = match (params.norm(), params.method(), penalty) {
        (BellmanNorm::L2, BellmanMethod::Direct, Penalty::None) => least_squares(a, b)?,
        (BellmanNorm::L2, BellmanMethod::Direct, Penalty::Ridge(rho)) => {
            normal_equations(a, b, rho, &SparseMatrix::identity(m))?
        }
        (BellmanNorm::L2, BellmanMethod::Direct, Penalty::Rkhs(rho)) => {
            normal_equations(a, b, rho, gram.expect("checked above"))?
        }
        (norm, _, penalty) => solve_conic(a, b, penalty, gram, norm)?,
    };
    Ok(assemble_fit(a, b, weights, penalty, gram, params.norm()))
}

/// The reported values of a fit, recomputed from `w`.
fn assemble_fit(
    a: &SparseMatrix,
    b: &[f64],
    weights: Vec<f64>,
    penalty: Penalty,
    gram: Option<&SparseMatrix>,
    norm: BellmanNorm,
) -> BellmanFit {
    let mut residual = a.mul_vec(&weights);
    residual.iter_mut().zip(b).for_each(|(r, bi)| *r -= bi);
    let l1: f64 = residual.iter().map(|r| r.abs()).sum();
    let sq: f64 = residual.iter().map(|r| r * r).sum();
    let pen = penalty_value(&weights, penalty, gram);
    let (residual_norm, fit) = match norm {
        BellmanNorm::L1 => (l1, l1),
        BellmanNorm::L2 => (sq.sqrt(), sq),
    };
    BellmanFit {
        per_transition: l1 / residual.len() as f64,
        objective: fit + pen,
        residual_norm,
        residual,
        weights,
    }
}

/// `ρ pen(w)`.
fn penalty_value(w: &[f64], penalty: Penalty, gram: Option<&SparseMatrix>) -> f64 {
    match penalty {
        Penalty::None => 0.0,
        Penalty::L1(rho) => rho * w.iter().map(|x| x.abs()).sum::<f64>(),
        Penalty::Ridge(rho) => rho * w.iter().map(|x| x * x).sum::<f64>(),
        Penalty::Rkhs(rho) => {
            let gw = gram.expect("the RKHS penalty has its Gram").mul_vec(w);
            rho * w.iter().zip(&gw).map(|(x, y)| x * y).sum::<f64>()
        }
    }
}

/// Is the symmetric `g` positive semi-definite within the tolerance: does `g + τ I`,
/// `τ = tolerance · max(1, max_i |g_ii|)`, have a sparse Cholesky factorisation?
fn check_psd(g: &SparseMatrix, tolerance: f64) -> Result<(), RlError> {
    let m = g.nrows;
    let max_diag = (0..m).fold(1.0f64, |s, i| s.max(g.get(i, i).abs()));
    let shift = tolerance * max_diag;
    let shifted = SparseMatrix::lin_comb(1.0, g, shift, &SparseMatrix::identity(m));
    match shifted.to_faer().sp_cholesky(Side::Lower) {
        Ok(_) => Ok(()),
        Err(_) => Err(RlError::NotPositiveSemidefinite {
            what: "the Gram matrix of the RKHS penalty ρ wᵀ K_π w",
            shift,
        }),
    }
}

/// `(AᵀA + ρ G) w = Aᵀb` by sparse Cholesky (ridge: `G = I`; RKHS: `G = K_π`), the stationarity
/// condition of `‖A w − b‖₂² + ρ wᵀ G w`.
fn normal_equations(
    a: &SparseMatrix,
    b: &[f64],
    rho: f64,
    g: &SparseMatrix,
) -> Result<Vec<f64>, RlError> {
    let at = a.transpose();
    let ata = at.matmul(a).expect("Aᵀ has A's rows as columns");
    let lhs = SparseMatrix::lin_comb(1.0, &ata, rho, g);
    let mut rhs = a.mul_transpose_vec(b);
    const WHAT: &str = "the regularised normal equations (AᵀA + ρG) w = Aᵀb";
    let m = rhs.len();
    match lhs.to_faer().sp_cholesky(Side::Lower) {
        Ok(llt) => {
            llt.solve_in_place(MatMut::from_column_major_slice_mut(&mut rhs, m, 1));
            finite_or_singular(rhs, WHAT)
        }
        // AᵀA + ρG is PSD but singular where null(A) ∩ null(G) ≠ {0} (e.g. two states joined
        // with weight 1 that pick the same action): the system is consistent (Aᵀb lies in the
        // range of AᵀA), every solution has the same residual and the same value K w, and the
        // minimum-norm one is returned.
        Err(_) if m <= DENSE_LSTSQ_MAX => svd_min_norm(&lhs, &rhs, NORMAL_EQUATIONS_CUT),
        Err(_) => Err(RlError::Singular { what: WHAT }),
    }
}

fn finite_or_singular(w: Vec<f64>, what: &'static str) -> Result<Vec<f64>, RlError> {
    if w.iter().all(|x| x.is_finite()) {
        Ok(w)
    } else {
        Err(RlError::Singular { what })
    }
}

/// `argmin ‖A w − b‖₂`: minimum-norm by a dense SVD for small `m`, sparse QR otherwise.
fn least_squares(a: &SparseMatrix, b: &[f64]) -> Result<Vec<f64>, RlError> {
    let (n, m) = (a.nrows, a.ncols);
    if m <= DENSE_LSTSQ_MAX {
        return svd_min_norm(a, b, (n.max(m) as f64) * f64::EPSILON);
    }
    if n < m {
        return Err(RlError::Singular {
            what: "the least-squares problem (fewer rows than weights; add a penalty)",
        });
    }
    let qr = a.to_faer().sp_qr().map_err(|e| RlError::Solver {
        what: "the sparse QR of the least-squares problem",
        status: format!("{e:?}"),
    })?;
    let mut rhs = b.to_vec();
    qr.solve_lstsq_in_place(MatMut::from_column_major_slice_mut(&mut rhs, n, 1));
    rhs.truncate(m);
    finite_or_singular(
        rhs,
        "the least-squares problem (A is rank-deficient; add a ridge or RKHS penalty)",
    )
}

/// The minimum-norm minimiser of `‖A w − y‖₂` by a dense thin SVD, `w = V Σ⁺ Uᵀ y`, dropping
/// the singular values below `cut · σ_max` (the directions A does not see).
fn svd_min_norm(a: &SparseMatrix, y: &[f64], cut: f64) -> Result<Vec<f64>, RlError> {
    let (n, m) = (a.nrows, a.ncols);
    let dense = a.to_dense();
    let am = Mat::from_fn(n, m, |i, j| dense[i * m + j]);
    let svd = am.thin_svd().map_err(|_| RlError::Solver {
        what: "the SVD of a least-squares problem",
        status: "did not converge".into(),
    })?;
    let (u, s, v) = (svd.U(), svd.S().column_vector(), svd.V());
    let s_max = (0..s.nrows()).fold(0.0f64, |x, k| x.max(s[k]));
    let cut = cut * s_max;
    let mut uty = u.transpose() * faer::ColRef::from_slice(y);
    for k in 0..uty.nrows() {
        uty[k] = if s[k] > cut { uty[k] / s[k] } else { 0.0 };
    }
    let w = v * uty;
    Ok((0..m).map(|j| w[j]).collect())
}

/// The L1 LP / QP, and the L2 QP, through clarabel: `min ½ xᵀPx + qᵀx` s.t. `Cx + s = d`,
/// `s ∈ cones`, over `x = (w, e, v)`. `A` enters once, in `n` equality rows (stacking
/// `±(A w − b) ≤ u` instead would put it twice into the KKT system, which clarabel factorises
/// at every iteration):
///
/// - L1: `e = (p, q) ≥ 0` with `A w − p + q = b`, `qᵀx ∋ 1ᵀ(p + q)`; at the optimum
///   `p + q = |A w − b|`;
/// - L2: `e = r` with `A w − r = b`, `½ xᵀPx ∋ rᵀr`;
/// - `ρ‖w‖₁`: `v ≥ |w|` (`w − v ≤ 0`, `−w − v ≤ 0`), `qᵀx ∋ ρ 1ᵀv`;
/// - RKHS / ridge: `½ xᵀPx ∋ ρ wᵀGw` / `ρ wᵀw`.
fn solve_conic(
    a: &SparseMatrix,
    b: &[f64],
    penalty: Penalty,
    gram: Option<&SparseMatrix>,
    norm: BellmanNorm,
) -> Result<Vec<f64>, RlError> {
    let (n, m) = (a.nrows, a.ncols);
    let l1_pen = matches!(penalty, Penalty::L1(_));
    let ne = match norm {
        BellmanNorm::L1 => 2 * n,
        BellmanNorm::L2 => n,
    };
    let (e0, v0) = (m, m + ne);
    let nx = v0 + if l1_pen { m } else { 0 };

    // P, upper triangle only (clarabel reads the upper triangle).
    let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
    match penalty {
        Penalty::Rkhs(rho) => {
            let g = gram.expect("the RKHS penalty has its Gram");
            for i in 0..m {
                let (cols, values) = g.row(i);
                for (&j, &v) in cols.iter().zip(values) {
                    if j as usize >= i && v != 0.0 {
                        pi.push(i);
                        pj.push(j as usize);
                        pv.push(2.0 * rho * v);
                    }
                }
            }
        }
        Penalty::Ridge(rho) => {
            pi.extend(0..m);
            pj.extend(0..m);
            pv.extend(std::iter::repeat_n(2.0 * rho, m));
        }
        Penalty::None | Penalty::L1(_) => {}
    }
    let mut q = vec![0.0; nx];
    match norm {
        BellmanNorm::L1 => q[e0..e0 + 2 * n].iter_mut().for_each(|x| *x = 1.0),
        BellmanNorm::L2 => {
            pi.extend(e0..e0 + n);
            pj.extend(e0..e0 + n);
            pv.extend(std::iter::repeat_n(2.0, n));
        }
    }
    if let Penalty::L1(rho) = penalty {
        q[v0..v0 + m].iter_mut().for_each(|x| *x = rho);
    }

    let cap = a.nnz() + 4 * n + 4 * m;
    let (mut ci, mut cj, mut cv) = (
        Vec::with_capacity(cap),
        Vec::with_capacity(cap),
        Vec::with_capacity(cap),
    );
    let mut entry = |i: usize, j: usize, v: f64| {
        ci.push(i);
        cj.push(j);
        cv.push(v);
    };
    // Rows 0..n (zero cone): A w − p + q = b (L1) or A w − r = b (L2).
    for i in 0..n {
        let (cols, values) = a.row(i);
        for (&j, &v) in cols.iter().zip(values) {
            entry(i, j as usize, v);
        }
        entry(i, e0 + i, -1.0);
        if norm == BellmanNorm::L1 {
            entry(i, e0 + n + i, 1.0);
        }
    }
    let mut d = b.to_vec();
    let mut cones: Vec<SupportedConeT<f64>> = vec![ZeroConeT(n)];
    if norm == BellmanNorm::L1 {
        // −p ≤ 0, −q ≤ 0.
        for k in 0..2 * n {
            entry(n + k, e0 + k, -1.0);
        }
        d.extend(std::iter::repeat_n(0.0, 2 * n));
        cones.push(NonnegativeConeT(2 * n));
    }
    if l1_pen {
        let row0 = d.len();
        for j in 0..m {
            for (k, sign) in [(0, 1.0), (m, -1.0)] {
                entry(row0 + k + j, j, sign);
                entry(row0 + k + j, v0 + j, -1.0);
            }
        }
        d.extend(std::iter::repeat_n(0.0, 2 * m));
        cones.push(NonnegativeConeT(2 * m));
    }
    let p = CscMatrix::new_from_triplets(nx, nx, pi, pj, pv);
    let c = CscMatrix::new_from_triplets(d.len(), nx, ci, cj, cv);
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-10)
        .tol_gap_rel(1e-10)
        .tol_feas(1e-10)
        .max_iter(400)
        .build()
        .expect("valid settings");
    let what = match norm {
        BellmanNorm::L1 => "the L1 Bellman error program",
        BellmanNorm::L2 => "the L2 Bellman error program",
    };
    let mut solver =
        DefaultSolver::new(&p, &q, &c, &d, &cones, settings).map_err(|e| RlError::Solver {
            what,
            status: format!("{e:?}"),
        })?;
    solver.solve();
    // AlmostSolved is clarabel's "solved to its reduced tolerances" (duality gap 5e-5,
    // feasibility 1e-4): accurate enough for a score, and the reported values are recomputed
    // from w anyway.
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(solver.solution.x[..m].to_vec()),
        status => Err(RlError::Solver {
            what,
            status: format!("{status:?}"),
        }),
    }
}

// ---------------------------------------------------------------------------------------------
// The Bellman-error problems
// ---------------------------------------------------------------------------------------------

fn check_rewards(rewards: &[f64], n: usize, what: &'static str) -> Result<(), RlError> {
    if rewards.len() != n {
        return Err(RlError::len(what, n, rewards.len()));
    }
    if let Some(i) = rewards.iter().position(|r| !r.is_finite()) {
        return Err(RlError::NonFinite {
            what: "reward",
            at: format!("sampled state {i}"),
            value: rewards[i],
        });
    }
    Ok(())
}

fn check_weights(w: &[f64], n: usize) -> Result<(), RlError> {
    if w.len() != n {
        return Err(RlError::len(
            "weights w_{t+1}, one per sampled state at t+1",
            n,
            w.len(),
        ));
    }
    if let Some(i) = w.iter().position(|r| !r.is_finite()) {
        return Err(RlError::NonFinite {
            what: "weight w_{t+1}",
            at: format!("sampled state {i}"),
            value: w[i],
        });
    }
    Ok(())
}

/// The one-step Bellman error (paper §2, §3.1): `min_{w_t} ‖K_{π_t} w_t − γ T̂_{π_t} K_{π_{t+1}}
/// w_{t+1} − R‖ + ρ pen(w_t)` for a fixed `w_{t+1}`, i.e. [`minimize_residual`] with
/// `A = K_{π_t}`, `b = R + γ T̂ (K_{π_{t+1}} w_{t+1})` and the RKHS Gram `K_{π_t}`.
///
/// Shapes: `k_t` is `n_t × n_t`, `transitions` `n_t × n_{t+1}`, `k_next` `n_{t+1} × n_{t+1}`,
/// `w_next` and `rewards` of lengths `n_{t+1}` and `n_t`; a mismatch is
/// [`RlError::LengthMismatch`].
pub fn step_bellman_error(
    k_t: &SparseGram,
    transitions: &EmpiricalTransitions,
    k_next: &SparseGram,
    w_next: &[f64],
    rewards: &[f64],
    params: &ValidBellmanParams,
) -> Result<BellmanFit, RlError> {
    let n = k_t.num_rows();
    if transitions.num_rows() != n {
        return Err(RlError::len(
            "rows of T̂_{π_t} (sampled states at t)",
            n,
            transitions.num_rows(),
        ));
    }
    if k_next.num_rows() != transitions.num_cols() {
        return Err(RlError::len(
            "rows of K_{π_{t+1}} (columns of T̂, sampled states at t+1)",
            transitions.num_cols(),
            k_next.num_rows(),
        ));
    }
    check_weights(w_next, k_next.num_rows())?;
    check_rewards(rewards, n, "rewards, one per sampled state at t")?;
    let v_next = k_next.apply(w_next)?;
    let boot = transitions.matrix.mul_vec(&v_next);
    let b: Vec<f64> = rewards
        .iter()
        .zip(&boot)
        .map(|(r, x)| r + params.gamma() * x)
        .collect();
    let k = SparseMatrix::from(k_t);
    minimize_residual(&k, &b, Some(&k), params)
}

fn check_horizon(steps: &[HorizonStep<'_>]) -> Result<(), RlError> {
    if steps.is_empty() {
        return Err(RlError::Empty {
            what: "the horizon (no steps)",
        });
    }
    for (t, s) in steps.iter().enumerate() {
        let n = s.gram.num_rows();
        if s.transitions.num_rows() != n {
            return Err(RlError::len(
                "rows of T̂_{π_t} (sampled states at t)",
                n,
                s.transitions.num_rows(),
            ));
        }
        if let Some(next) = steps.get(t + 1)
            && s.transitions.num_cols() != next.gram.num_rows()
        {
            return Err(RlError::len(
                "columns of T̂_{π_t} (sampled states at t+1)",
                next.gram.num_rows(),
                s.transitions.num_cols(),
            ));
        }
        check_rewards(s.rewards, n, "rewards, one per sampled state at t")?;
    }
    Ok(())
}

fn horizon_totals(steps: Vec<BellmanFit>, norm: BellmanNorm) -> HorizonFit {
    let objective = steps.iter().map(|s| s.objective).sum();
    let residual_norm = match norm {
        BellmanNorm::L1 => steps.iter().map(|s| s.residual_norm).sum(),
        BellmanNorm::L2 => steps
            .iter()
            .map(|s| s.residual_norm * s.residual_norm)
            .sum::<f64>()
            .sqrt(),
    };
    let (abs, count) = steps.iter().fold((0.0, 0usize), |(a, c), s| {
        (
            a + s.per_transition * s.residual.len() as f64,
            c + s.residual.len(),
        )
    });
    HorizonFit {
        steps,
        residual_norm,
        objective,
        per_transition: abs / count as f64,
    }
}

/// The Bellman error totalled over the horizon, minimised jointly over `w_0, …, w_{H−1}` with
/// `w_H = 0`:
///
/// ```text
/// min Σ_t ‖K_{π_t} w_t − γ T̂_{π_t} K_{π_{t+1}} w_{t+1} − R_t‖ + ρ pen(w_t)
/// ```
///
/// one [`minimize_residual`] over the block-bidiagonal `A` (block row t holds `K_{π_t}` in
/// column block t and `−γ T̂_{π_t} K_{π_{t+1}}` in block t+1) with the block-diagonal RKHS Gram
/// `diag(K_{π_t})`; the L1 version is one LP. Its objective is at most that of
/// [`sequential_bellman_error`], whose solution is one feasible point of this problem.
///
/// Cost: the L2 closed forms factorise one sparse `Σn_t × Σn_t` system (faer, supernodal) and
/// stay fast. The L1 program couples all steps in one KKT system, which clarabel factorises
/// (QDLDL, not supernodal) at each of its ~10 iterations, and its fill grows like that of a
/// 3-D grid (the steps stacked on the grid's two dimensions), against the 2-D fill of each of
/// the sequential variant's per-step programs: on grids of thousands of states the joint
/// program is one to two orders of magnitude slower. Prefer the sequential variant, or L2,
/// for long horizons over many states.
pub fn horizon_bellman_error(
    steps: &[HorizonStep<'_>],
    params: &ValidBellmanParams,
) -> Result<HorizonFit, RlError> {
    check_horizon(steps)?;
    let h = steps.len();
    let mut starts = Vec::with_capacity(h + 1);
    starts.push(0usize);
    for s in steps {
        starts.push(starts[starts.len() - 1] + s.gram.num_rows());
    }
    let total = starts[h];
    if total > u32::MAX as usize {
        return Err(RlError::IndexOutOfRange {
            what: "total number of weights",
            index: total,
            bound: u32::MAX as usize + 1,
        });
    }
    let grams: Vec<SparseMatrix> = steps.iter().map(|s| SparseMatrix::from(s.gram)).collect();
    // −γ T̂_{π_t} K_{π_{t+1}}, t < H − 1.
    let couplings: Vec<SparseMatrix> = (0..h.saturating_sub(1))
        .map(|t| {
            let mut c = steps[t].transitions.matrix.matmul(&grams[t + 1])?;
            c.values.iter_mut().for_each(|v| *v *= -params.gamma());
            Ok(c)
        })
        .collect::<Result<_, RlError>>()?;
    let block_rows = |with_coupling: bool| {
        let mut offsets = Vec::with_capacity(total + 1);
        let mut cols = Vec::new();
        let mut values = Vec::new();
        offsets.push(0);
        for t in 0..h {
            for i in 0..grams[t].nrows {
                let (c, v) = grams[t].row(i);
                cols.extend(c.iter().map(|&j| j + starts[t] as u32));
                values.extend_from_slice(v);
                if with_coupling && let Some(cp) = couplings.get(t) {
                    let (c, v) = cp.row(i);
                    cols.extend(c.iter().map(|&j| j + starts[t + 1] as u32));
                    values.extend_from_slice(v);
                }
                offsets.push(cols.len());
            }
        }
        SparseMatrix {
            nrows: total,
            ncols: total,
            offsets,
            cols,
            values,
        }
    };
    let a = block_rows(true);
    let gram = block_rows(false);
    let b: Vec<f64> = steps
        .iter()
        .flat_map(|s| s.rewards.iter().copied())
        .collect();
    let joint = minimize_residual(&a, &b, Some(&gram), params)?;
    let penalty = params.penalty();
    let fits = (0..h)
        .map(|t| {
            let r = starts[t]..starts[t + 1];
            let w = joint.weights[r.clone()].to_vec();
            let residual = joint.residual[r].to_vec();
            let l1: f64 = residual.iter().map(|x| x.abs()).sum();
            let sq: f64 = residual.iter().map(|x| x * x).sum();
            let (residual_norm, fit) = match params.norm() {
                BellmanNorm::L1 => (l1, l1),
                BellmanNorm::L2 => (sq.sqrt(), sq),
            };
            let pen = penalty_value(&w, penalty, Some(&grams[t]));
            BellmanFit {
                per_transition: l1 / residual.len() as f64,
                objective: fit + pen,
                residual_norm,
                residual,
                weights: w,
            }
        })
        .collect();
    Ok(horizon_totals(fits, params.norm()))
}

/// The backward sequential variant of [`horizon_bellman_error`]: `w_{H−1}` minimises step
/// H−1's error with `w_H = 0`, then each `w_t` minimises step t's error
/// ([`step_bellman_error`]) given the `w_{t+1}` just found. Reports per step and in total.
pub fn sequential_bellman_error(
    steps: &[HorizonStep<'_>],
    params: &ValidBellmanParams,
) -> Result<HorizonFit, RlError> {
    check_horizon(steps)?;
    let h = steps.len();
    let mut fits: Vec<BellmanFit> = Vec::with_capacity(h);
    for t in (0..h).rev() {
        let s = &steps[t];
        let fit = match fits.last() {
            None => {
                // w_H = 0: the target is the reward alone.
                let k = SparseMatrix::from(s.gram);
                minimize_residual(&k, s.rewards, Some(&k), params)?
            }
            Some(next) => step_bellman_error(
                s.gram,
                s.transitions,
                steps[t + 1].gram,
                &next.weights,
                s.rewards,
                params,
            )?,
        };
        fits.push(fit);
    }
    fits.reverse();
    Ok(horizon_totals(fits, params.norm()))
}

/// The stationary (discounted) Bellman error of one policy over a fixed set of states (paper
/// §3.4, docs/design.md §3 "continuous policies"): `min_w ‖K_π w − γ T̂_π K_π w − R‖ + ρ pen(w)`,
/// i.e. [`minimize_residual`] with `A = K_π − γ T̂_π K_π` and the RKHS Gram `K_π`. `T̂` maps the
/// states onto themselves (`n × n`).
///
/// ```
/// use mrf_graph::{Graph, Potts, StateActionKernel, policy_gram};
/// use rl_core::{BellmanParams, EmpiricalTransitions, Regularizer, stationary_bellman_error};
///
/// // A chain of four states, each moving right (the last one stays); reward 1 at the end.
/// let graph = Graph::from_edges(4, &[(0, 1, 0.4), (1, 2, 0.4), (2, 3, 0.4)])?;
/// let kernel = StateActionKernel::new(graph, Potts);
/// let t = EmpiricalTransitions::from_triplets(4, 4, &[(0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0), (3, 3, 1.0)])?;
/// let rewards = [0.0, 0.0, 0.0, 1.0];
/// let params = BellmanParams::new().gamma(0.9).regularizer(Regularizer::Rkhs).rho(0.1).check()?;
/// let smooth = stationary_bellman_error(&policy_gram(&kernel, &[1, 1, 1, 1])?, &t, &rewards, &params)?;
/// let rough = stationary_bellman_error(&policy_gram(&kernel, &[1, 0, 1, 0])?, &t, &rewards, &params)?;
/// assert!(smooth.objective.is_finite() && rough.objective.is_finite());
/// assert!((smooth.per_transition - smooth.residual_norm / 4.0).abs() < 1e-12);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn stationary_bellman_error(
    k: &SparseGram,
    transitions: &EmpiricalTransitions,
    rewards: &[f64],
    params: &ValidBellmanParams,
) -> Result<BellmanFit, RlError> {
    let n = k.num_rows();
    if transitions.num_rows() != n || transitions.num_cols() != n {
        return Err(RlError::len(
            "rows and columns of the stationary T̂_π (one per state)",
            n,
            if transitions.num_rows() != n {
                transitions.num_rows()
            } else {
                transitions.num_cols()
            },
        ));
    }
    check_rewards(rewards, n, "rewards, one per state")?;
    let km = SparseMatrix::from(k);
    let tk = transitions.matrix.matmul(&km)?;
    let a = SparseMatrix::lin_comb(1.0, &km, -params.gamma(), &tk);
    minimize_residual(&a, rewards, Some(&km), params)
}

/// The stationary Bellman error in dictionary form (docs/design.md §3, "continuous policies"): the
/// value is `V(s) = Σ_j K((s, π(s)), c_j) w_j` over `m ≤ n` centres `c_j`, and
///
/// ```text
/// min_w ‖K w − γ T̂ K′ w − R‖ + ρ pen(w)
/// ```
///
/// with `k_states` the `n × m` kernel between the `n` sampled states and the centres,
/// `transitions` `n × n′`, `k_next` the `n′ × m` kernel between the successors and the centres
/// (the same matrix as `k_states` when `T̂` maps the sampled states onto themselves), and
/// `gram` the `m × m` Gram of the centres, used by the RKHS penalty (`ρ wᵀ G w` is the squared
/// RKHS norm of `V`). Errors: shape mismatches, `m > n`.
pub fn dictionary_bellman_error(
    k_states: &SparseMatrix,
    transitions: &EmpiricalTransitions,
    k_next: &SparseMatrix,
    gram: &SparseMatrix,
    rewards: &[f64],
    params: &ValidBellmanParams,
) -> Result<BellmanFit, RlError> {
    let (n, m) = (k_states.nrows, k_states.ncols);
    if m > n {
        return Err(RlError::param(
            "dictionary",
            format!("{m} centres for {n} states"),
            "a dictionary has at most as many centres as sampled states",
        ));
    }
    if transitions.num_rows() != n {
        return Err(RlError::len(
            "rows of T̂ (sampled states)",
            n,
            transitions.num_rows(),
        ));
    }
    if k_next.nrows != transitions.num_cols() {
        return Err(RlError::len(
            "rows of the successors' kernel K′ (columns of T̂)",
            transitions.num_cols(),
            k_next.nrows,
        ));
    }
    if k_next.ncols != m {
        return Err(RlError::len(
            "columns of the successors' kernel K′ (centres)",
            m,
            k_next.ncols,
        ));
    }
    if gram.nrows != m || gram.ncols != m {
        return Err(RlError::len(
            "rows and columns of the dictionary Gram (centres)",
            m,
            if gram.nrows != m {
                gram.nrows
            } else {
                gram.ncols
            },
        ));
    }
    check_rewards(rewards, n, "rewards, one per sampled state")?;
    k_next.check_finite("the successors' kernel K′")?;
    let tk = transitions.matrix.matmul(k_next)?;
    let a = SparseMatrix::lin_comb(1.0, k_states, -params.gamma(), &tk);
    minimize_residual(&a, rewards, Some(gram), params)
}
