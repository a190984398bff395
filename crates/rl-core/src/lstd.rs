//! LSTD and LSTD-Q: linear value functions fitted to transitions (docs/design.md §2).
//!
//! Algorithm 1 of the paper refits the values `V̂ = Φw` (or `Q̂ = Φw` over state–action
//! features) by least-squares temporal differences between episodes; Algorithm 2 and the
//! finite-horizon problems fit one value per step. Everything here works on `n` transitions
//! `(φ_i, r_i, φ′_i, terminated_i)` stacked into `Φ` (`n × d`), `r` (`n`) and `Φ′` (`n × d`):
//!
//! - `terminated_i` means `s′_i` is terminal: row `i` of `Φ′` is replaced by 0 (no bootstrap) and
//!   its entries are never used. A *truncated* transition (the episode was cut by a time limit)
//!   bootstraps as usual: pass only the terminated flags. Write `D = diag(1 − terminated)`.
//! - **Ridge LSTD** ([`LstdRegularizer::Ridge`], Bradtke & Barto 1996, Boyan 2002):
//!   `(Φᵀ(Φ − γDΦ′) + λI) w = Φᵀr`. Its solution satisfies the regularised projected Bellman
//!   equation `Φᵀ(r + γDΦ′w − Φw) = λw`.
//! - **Nested LSTD** ([`LstdRegularizer::Nested`]), the two-level problem of Farahmand et al.
//!   (2008) and Hoffman et al. (2011) with a ridge at each level; see [`LstdRegularizer::Nested`]
//!   for its equations.
//! - **LSTD-Q** (Lagoudakis & Parr 2003) is the same solver over state–action features
//!   `φ(s, a)`, with next features `φ(s′, π(s′))` or `Σ_a π(a | s′) φ(s′, a)`;
//!   [`LstdData`] builds `Φ, Φ′, r, terminated` from a [`Dataset`] for either case.
//! - **Fitted backward induction** ([`fitted_backward_induction`]) for finite horizons.
//!
//! Dense data are faer views ([`lstd`]); sparse data are faer CSR matrices, one row per
//! transition ([`lstd_sparse`]). The `n × d` data are never copied: the `d × d` moments are
//! accumulated over blocks of rows with faer's matrix product, so the cost is that of the one
//! product `Φᵀ(Φ − γDΦ′)` (two products, `ΦᵀΦ` and `ΦᵀDΦ′`, for the nested variant).

use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::linalg::solvers::Solve;
use faer::prelude::{unzip, zip};
use faer::sparse::linalg::matmul::{sparse_dense_matmul, sparse_sparse_matmul};
use faer::sparse::{SparseColMat, SparseRowMatRef, SymbolicSparseColMat, Triplet};
use faer::{Accum, Col, ColRef, Mat, MatMut, MatRef, Par, Side};

use crate::dataset::{Dataset, Transition};
use crate::error::{RlError, check_finite, check_gamma};
use crate::features::Features;

/// How the LSTD system is regularised.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LstdRegularizer {
    /// Ridge LSTD: `(Φᵀ(Φ − γDΦ′) + λI) w = Φᵀr` with `λ ≥ 0` (0 gives plain LSTD).
    Ridge(f64),
    /// Nested (projected) LSTD with a ridge at each of its two levels.
    ///
    /// The *projection step* (`projection = λ_p`) regresses the successor features on the
    /// current ones,
    ///
    /// ```text
    /// X = argmin_X ‖ΦX − DΦ′‖²_F + λ_p ‖X‖²_F = C⁻¹ ΦᵀDΦ′,   C = ΦᵀΦ + λ_p I,
    /// ```
    ///
    /// so that `ΦXw = Π_{λ_p}(DΦ′w)` is the ridge projection of the bootstrapped value onto the
    /// span of the features (`Π_{λ_p} = ΦC⁻¹Φᵀ`). The *fixed-point step* (`fixed_point = λ_f`)
    /// fits the values to the projected Bellman target:
    ///
    /// ```text
    /// w = argmin_w ‖Φw − (r + γ Π_{λ_p} DΦ′ w)‖² + λ_f ‖w‖²
    ///   ⇔ (GᵀΦᵀΦG + λ_f I) w = GᵀΦᵀr,   G = I − γX   (Φ − γΠ_{λ_p}DΦ′ = ΦG).
    /// ```
    ///
    /// With `λ_p → 0` the fixed-point objective is the mean squared projected Bellman error
    /// `‖Π(r + γDΦ′w − Φw)‖²` up to a constant, so with both ridges 0 (and `ΦᵀΦ` invertible)
    /// `w = G⁻¹(ΦᵀΦ)⁻¹Φᵀr` is exactly the plain LSTD solution. Only the bootstrap term is
    /// projected: the variant that also projects the reward (target `Π_{λ_p}(r + γDΦ′w)`, as
    /// in Hoffman et al.'s operator problem) differs by `O(λ_p)`. The formulation here is the
    /// one that reproduces the numpy golden solution `nested_l1_1e-8_l2_1e-6` (to 2e-15
    /// relative) with `λ₂ = 1e-6` in the projection step and `λ₁ = 1e-8` in the fixed-point
    /// step, which is Hoffman et al.'s placement (the ℓ2 penalty on the operator problem, the
    /// "ℓ1" one — here a ridge — on the fixed-point problem); the other placement, or
    /// projecting `r`, miss it by 3e-8 to 6e-8.
    ///
    /// Everything is computed from the moments `ΦᵀΦ`, `ΦᵀDΦ′`, `Φᵀr`: two Cholesky
    /// factorisations of `d × d` systems, no `n × n` projection.
    Nested {
        /// `λ_p ≥ 0`, the ridge of the projection (operator) step.
        projection: f64,
        /// `λ_f ≥ 0`, the ridge of the fixed-point step.
        fixed_point: f64,
    },
}

/// Hyper-parameters of LSTD, unchecked: [`LstdParams::check`] turns them into
/// [`ValidLstdParams`].
///
/// Defaults: no regularisation (`Ridge(0)`), sequential products (`Par::Seq`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LstdParams {
    gamma: f64,
    regulariser: LstdRegularizer,
    par: Par,
}

impl LstdParams {
    /// Discount `γ ∈ [0, 1]`, no regularisation, sequential.
    pub fn new(gamma: f64) -> Self {
        LstdParams {
            gamma,
            regulariser: LstdRegularizer::Ridge(0.0),
            par: Par::Seq,
        }
    }

    /// Ridge LSTD with `λ ≥ 0`.
    pub fn ridge(mut self, lambda: f64) -> Self {
        self.regulariser = LstdRegularizer::Ridge(lambda);
        self
    }

    /// Nested LSTD with the projection ridge `λ_p ≥ 0` and the fixed-point ridge `λ_f ≥ 0`
    /// (see [`LstdRegularizer::Nested`]).
    pub fn nested(mut self, projection: f64, fixed_point: f64) -> Self {
        self.regulariser = LstdRegularizer::Nested {
            projection,
            fixed_point,
        };
        self
    }

    /// Any regulariser.
    pub fn regularizer(mut self, regulariser: LstdRegularizer) -> Self {
        self.regulariser = regulariser;
        self
    }

    /// The parallelism of faer's products and factorisations (`Par::Seq` or `Par::rayon(k)`).
    /// The result does not depend on it beyond rounding.
    pub fn par(mut self, par: Par) -> Self {
        self.par = par;
        self
    }

    /// Checks `γ ∈ [0, 1]` and that every ridge is finite and `≥ 0`.
    pub fn check(&self) -> Result<ValidLstdParams, RlError> {
        check_gamma(self.gamma)?;
        let ridge = |name: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(RlError::param(name, v, "a ridge is finite and ≥ 0"))
            }
        };
        match self.regulariser {
            LstdRegularizer::Ridge(l) => ridge("ridge", l)?,
            LstdRegularizer::Nested {
                projection,
                fixed_point,
            } => {
                ridge("projection ridge", projection)?;
                ridge("fixed-point ridge", fixed_point)?;
            }
        }
        Ok(ValidLstdParams(*self))
    }
}

/// Checked LSTD hyper-parameters (from [`LstdParams::check`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidLstdParams(LstdParams);

impl ValidLstdParams {
    /// The discount `γ`.
    pub fn gamma(&self) -> f64 {
        self.0.gamma
    }
    /// The regulariser.
    pub fn regularizer(&self) -> LstdRegularizer {
        self.0.regulariser
    }
    /// The parallelism of the products.
    pub fn par(&self) -> Par {
        self.0.par
    }
}

/// The weights found by LSTD and diagnostics of the `d × d` solve.
#[derive(Debug, Clone, PartialEq)]
pub struct LstdSolution {
    /// `w` (length `d`): `V̂ = Φw` (or `Q̂ = Φw`).
    pub weights: Vec<f64>,
    /// `‖Mw − c‖∞ / ‖c‖∞` of the final `d × d` system `Mw = c` (the regularised LSTD system,
    /// or the fixed-point system of nested LSTD): how accurately it was solved.
    pub system_residual: f64,
    /// `min_i |u_ii| / max_i |u_ii|` over the triangular factor of the final system (LU for
    /// ridge LSTD, the Cholesky factor squared for the symmetric systems): a cheap indicator of
    /// its conditioning (about `1/κ`; for Cholesky an upper bound on `1/κ`). Systems with a
    /// ratio below `d·ε` are rejected as singular. `None` where a sparse LU solved the system.
    pub pivot_ratio: Option<f64>,
}

/// One block of transitions as views: `Φ` (`n × d`), `Φ′` (`n × d′`), `r` and the terminated
/// flags (length `n`). This is the per-step input of [`fitted_backward_induction`].
#[derive(Debug, Clone, Copy)]
pub struct LstdDataRef<'a> {
    /// `Φ`, one row `φ(s_i)` (or `φ(s_i, a_i)`) per transition.
    pub phi: MatRef<'a, f64>,
    /// `Φ′`, one row `φ(s′_i)` (or the next state–action features) per transition; rows of
    /// terminated transitions are ignored.
    pub phi_next: MatRef<'a, f64>,
    /// The rewards `r_i`.
    pub rewards: &'a [f64],
    /// `terminated_i`: `s′_i` is terminal (no bootstrap). Truncated transitions are `false`.
    pub terminated: &'a [bool],
}

/// Systems of dimension up to this are solved densely (LU / Cholesky); above it, sparse ridge
/// LSTD factorises the assembled `d × d` system with faer's sparse LU instead. Up to a few
/// thousand features the moments of typical sparse features (tile codings, RBF grids, one-hot)
/// fill in enough that the dense `O(d³/3)` LU is the faster and the more robust solve.
pub const DENSE_SOLVE_MAX_DIM: usize = 2048;

/// About this many `f64` in a row block of the dense accumulation: 256 KiB, so that a block of
/// `Φ` and its companion `Φ − γDΦ′` stay in the L2 cache between the elementwise pass that
/// writes the companion and the product that consumes both. Measured on 100k × 100 (the `lstd`
/// bench, `Par::Seq`): 2¹⁴–2¹⁵ elements are best, 2¹⁷ costs 10 % more, 2¹⁹ 25 %.
const BLOCK_ELEMS: usize = 1 << 15;

/// Pivot ratios at or below `d · ε` mean a numerically singular system.
fn singular_ratio(d: usize) -> f64 {
    d as f64 * f64::EPSILON
}

/// Dense LSTD: solves the system of `params.regularizer()` (see the module docs) for `n`
/// transitions `Φ` (`n × d`), `Φ′` (`n × d`), `rewards` and `terminated` (length `n`).
///
/// The moments are accumulated over row blocks with faer's `matmul` (`Accum::Add`), so the
/// only `n × d` work is the product `Φᵀ(Φ − γDΦ′)` (ridge) or `ΦᵀΦ`, `ΦᵀDΦ′` (nested) and
/// `Φᵀr`; then a `d × d` factorisation.
///
/// # Errors
/// [`RlError::Empty`] for no transitions or no features, [`RlError::LengthMismatch`] for
/// shapes that disagree, [`RlError::NonFinite`] for a NaN or infinite entry (entries of `Φ′` on
/// terminated rows are not read), [`RlError::Singular`] for a system without a unique solution
/// (e.g. `λ = 0` with linearly dependent features).
pub fn lstd(
    phi: MatRef<'_, f64>,
    phi_next: MatRef<'_, f64>,
    rewards: &[f64],
    terminated: &[bool],
    params: &ValidLstdParams,
) -> Result<LstdSolution, RlError> {
    let data = LstdDataRef {
        phi,
        phi_next,
        rewards,
        terminated,
    };
    check_shapes(&data, Some(phi.ncols()))?;
    let gamma = params.gamma();
    match params.regularizer() {
        LstdRegularizer::Ridge(lambda) => {
            let m = dense_moments(&data, Mode::Plain(gamma), params.par())?;
            solve_ridge(m.a, &m.b, lambda, params.par())
        }
        LstdRegularizer::Nested {
            projection,
            fixed_point,
        } => {
            let m = dense_moments(&data, Mode::Nested, params.par())?;
            let cross = m.cross.expect("nested moments carry ΦᵀDΦ′");
            solve_nested(
                &m.a,
                &cross,
                &m.b,
                gamma,
                projection,
                fixed_point,
                params.par(),
            )
        }
    }
}

/// Sparse LSTD: [`lstd`] over sparse features, `Φ` and `Φ′` as faer CSR matrices
/// (`n × d`, one row per transition; indices within a row need not be sorted but must not
/// repeat).
///
/// For `d ≤` [`DENSE_SOLVE_MAX_DIM`], and always for nested LSTD (whose `C⁻¹ΦᵀDΦ′` is dense in
/// general), one pass over the rows adds the sparse outer products `φ_i(φ_i − γφ′_i)ᵀ` (or
/// `φ_iφ_iᵀ` and `φ_iφ′_iᵀ`) and `r_iφ_i` straight into dense `d × d` moments, which are then
/// solved densely as in [`lstd`]. Above the switch, `ΦᵀΦ` and `ΦᵀDΦ′` are faer sparse–sparse
/// products (`Φᵀ` is the free CSC view of the CSR `Φ`, the right factors CSC copies, the
/// terminated rows of `Φ′` left out) and `ΦᵀΦ − γΦᵀDΦ′ + λI` is factorised by sparse LU.
///
/// # Errors
/// As [`lstd`].
pub fn lstd_sparse(
    phi: SparseRowMatRef<'_, usize, f64>,
    phi_next: SparseRowMatRef<'_, usize, f64>,
    rewards: &[f64],
    terminated: &[bool],
    params: &ValidLstdParams,
) -> Result<LstdSolution, RlError> {
    lstd_sparse_with_switch(
        phi,
        phi_next,
        rewards,
        terminated,
        params,
        DENSE_SOLVE_MAX_DIM,
    )
}

fn lstd_sparse_with_switch(
    phi: SparseRowMatRef<'_, usize, f64>,
    phi_next: SparseRowMatRef<'_, usize, f64>,
    rewards: &[f64],
    terminated: &[bool],
    params: &ValidLstdParams,
    dense_max_dim: usize,
) -> Result<LstdSolution, RlError> {
    let (n, d) = (phi.nrows(), phi.ncols());
    check_counts(
        n,
        d,
        (phi_next.nrows(), phi_next.ncols()),
        Some(d),
        rewards,
        terminated,
    )?;
    let (gamma, par) = (params.gamma(), params.par());
    match params.regularizer() {
        LstdRegularizer::Ridge(lambda) if d <= dense_max_dim => {
            let m = sparse_moments_dense(phi, phi_next, rewards, terminated, Some(gamma), par)?;
            solve_ridge(m.a, &m.b, lambda, par)
        }
        LstdRegularizer::Nested {
            projection,
            fixed_point,
        } => {
            let m = sparse_moments_dense(phi, phi_next, rewards, terminated, None, par)?;
            let cross = m.cross.expect("nested moments carry ΦᵀDΦ′");
            solve_nested(&m.a, &cross, &m.b, gamma, projection, fixed_point, par)
        }
        LstdRegularizer::Ridge(lambda) => {
            let phi_csc = row_to_col_major(phi, None, "Φ (phi)")?;
            let next_csc = row_to_col_major(phi_next, Some(terminated), "Φ′ (phi_next)")?;
            let sigma = sparse_product(phi, &phi_csc, par, "the sparse product ΦᵀΦ")?;
            let cross = sparse_product(phi, &next_csc, par, "the sparse product ΦᵀDΦ′")?;
            let mut b = Col::<f64>::zeros(d);
            sparse_dense_matmul(
                b.as_mat_mut(),
                Accum::Replace,
                phi.transpose(),
                ColRef::from_slice(rewards).as_mat(),
                1.0,
                par,
            );
            solve_ridge_sparse(&sigma, &cross, &b, gamma, lambda, par)
        }
    }
}

/// The moments of CSR data as dense `d × d` matrices, for the dense solves: one pass over the
/// transitions adding the sparse outer products `φ_i(φ_i − γφ′_i)ᵀ` (`plain = Some(γ)`), or
/// `φ_iφ_iᵀ` and `φ_iφ′_iᵀ` separately (`None`, nested), straight into dense accumulators,
/// rather than through faer's two sparse–sparse products, whose symbolic pass builds, sorts and
/// then densifies a `d × d` pattern that is nearly full for such data. With `Par::Rayon(k)` the rows are split into `k` contiguous
/// chunks, each with its own accumulators, summed in chunk order (reproducible for a given
/// `k`; it costs `k` copies of the `d × d` moments).
fn sparse_moments_dense(
    phi: SparseRowMatRef<'_, usize, f64>,
    phi_next: SparseRowMatRef<'_, usize, f64>,
    rewards: &[f64],
    terminated: &[bool],
    plain: Option<f64>,
    par: Par,
) -> Result<Moments, RlError> {
    let (n, d) = (phi.nrows(), phi.ncols());
    let chunks = match par {
        Par::Seq => 1,
        Par::Rayon(k) => k.get().min(n),
    };
    let len = n.div_ceil(chunks);
    let part = |c: usize| {
        let mut m = Moments {
            a: Mat::zeros(d, d),
            cross: plain.is_none().then(|| Mat::zeros(d, d)),
            b: Col::zeros(d),
        };
        let rows = c * len..((c + 1) * len).min(n);
        sparse_rows_into(phi, phi_next, rewards, terminated, rows, plain, &mut m)?;
        Ok::<_, RlError>(m)
    };
    if chunks == 1 {
        return part(0);
    }
    use rayon::prelude::*;
    let parts: Vec<Result<Moments, RlError>> = (0..chunks).into_par_iter().map(part).collect();
    let mut parts = parts.into_iter();
    let mut total = parts.next().expect("at least one chunk")?;
    for p in parts {
        let p = p?;
        total.a += &p.a;
        if let (Some(t), Some(c)) = (total.cross.as_mut(), p.cross.as_ref()) {
            *t += c;
        }
        total.b += &p.b;
    }
    Ok(total)
}

/// Adds the outer products of `rows` to `m` (see [`sparse_moments_dense`]): column `k` of the
/// accumulator gains `u · φ_i` for each stored `(k, u)` of the right-hand row, so the inner loop
/// scatters into one column (which stays in L1) along the pattern of `φ_i`.
fn sparse_rows_into(
    phi: SparseRowMatRef<'_, usize, f64>,
    phi_next: SparseRowMatRef<'_, usize, f64>,
    rewards: &[f64],
    terminated: &[bool],
    rows: std::ops::Range<usize>,
    plain: Option<f64>,
    m: &mut Moments,
) -> Result<(), RlError> {
    let (ps, qs) = (phi.symbolic(), phi_next.symbolic());
    for i in rows {
        let (pj, pv) = (ps.col_idx_of_row_raw(i), phi.val_of_row(i));
        for (&j, &v) in pj.iter().zip(pv) {
            if !v.is_finite() {
                return Err(non_finite("Φ (phi)", i, j, v));
            }
            m.b[j] += rewards[i] * v;
        }
        for (&k, &u) in pj.iter().zip(pv) {
            let col = m.a.col_as_slice_mut(k);
            for (&j, &v) in pj.iter().zip(pv) {
                col[j] += u * v;
            }
        }
        if terminated[i] {
            continue;
        }
        let (qk, qv) = (qs.col_idx_of_row_raw(i), phi_next.val_of_row(i));
        let (target, scale) = match (plain, m.cross.as_mut()) {
            (Some(gamma), _) => (&mut m.a, -gamma),
            (None, Some(c)) => (c, 1.0),
            (None, None) => unreachable!("nested moments carry ΦᵀDΦ′"),
        };
        for (&k, &u) in qk.iter().zip(qv) {
            if !u.is_finite() {
                return Err(non_finite("Φ′ (phi_next)", i, k, u));
            }
            let col = target.col_as_slice_mut(k);
            let su = scale * u;
            for (&j, &v) in pj.iter().zip(pv) {
                col[j] += su * v;
            }
        }
    }
    Ok(())
}

/// The temporal-difference residuals `δ_i = r_i + γ(1 − terminated_i) φ′_iᵀw − φ_iᵀw` of
/// weights `w` on dense data (two matrix–vector products).
///
/// # Errors
/// [`RlError::LengthMismatch`] for shapes that disagree (`w` must have `d` entries), and the
/// shape errors of [`lstd`].
pub fn td_residuals(
    data: &LstdDataRef<'_>,
    gamma: f64,
    weights: &[f64],
) -> Result<Vec<f64>, RlError> {
    check_shapes(data, Some(data.phi.ncols()))?;
    check_weights(data.phi.ncols(), weights)?;
    let n = data.phi.nrows();
    let w = ColRef::from_slice(weights);
    let mut v = Col::<f64>::zeros(n);
    let mut next = Col::<f64>::zeros(n);
    matmul(
        v.as_mat_mut(),
        Accum::Replace,
        data.phi,
        w.as_mat(),
        1.0,
        Par::Seq,
    );
    matmul(
        next.as_mat_mut(),
        Accum::Replace,
        data.phi_next,
        w.as_mat(),
        1.0,
        Par::Seq,
    );
    Ok(combine_residuals(
        data.rewards,
        data.terminated,
        gamma,
        &v,
        &next,
    ))
}

/// [`td_residuals`] on sparse (CSR) data.
///
/// # Errors
/// As [`td_residuals`].
pub fn td_residuals_sparse(
    phi: SparseRowMatRef<'_, usize, f64>,
    phi_next: SparseRowMatRef<'_, usize, f64>,
    rewards: &[f64],
    terminated: &[bool],
    gamma: f64,
    weights: &[f64],
) -> Result<Vec<f64>, RlError> {
    let (n, d) = (phi.nrows(), phi.ncols());
    check_counts(
        n,
        d,
        (phi_next.nrows(), phi_next.ncols()),
        Some(d),
        rewards,
        terminated,
    )?;
    check_weights(d, weights)?;
    let w = ColRef::from_slice(weights);
    let mut v = Col::<f64>::zeros(n);
    let mut next = Col::<f64>::zeros(n);
    sparse_dense_matmul(
        v.as_mat_mut(),
        Accum::Replace,
        phi,
        w.as_mat(),
        1.0,
        Par::Seq,
    );
    sparse_dense_matmul(
        next.as_mat_mut(),
        Accum::Replace,
        phi_next,
        w.as_mat(),
        1.0,
        Par::Seq,
    );
    Ok(combine_residuals(rewards, terminated, gamma, &v, &next))
}

fn combine_residuals(
    rewards: &[f64],
    terminated: &[bool],
    gamma: f64,
    v: &Col<f64>,
    next: &Col<f64>,
) -> Vec<f64> {
    rewards
        .iter()
        .zip(terminated)
        .enumerate()
        .map(|(i, (&r, &t))| {
            let boot = if t { 0.0 } else { gamma * next[i] };
            r + boot - v[i]
        })
        .collect()
}

fn check_weights(d: usize, weights: &[f64]) -> Result<(), RlError> {
    if weights.len() == d {
        Ok(())
    } else {
        Err(RlError::len("weights (one per feature)", d, weights.len()))
    }
}

/// Fitted backward induction for a finite horizon `H = steps.len()` with per-step data
/// `(Φ_t, r_t, Φ′_t, terminated_t)`, `t = 0, …, H − 1`:
///
/// ```text
/// w_H = 0,
/// w_t = argmin_w ‖Φ_t w − (r_t + γ D_t Φ′_t w_{t+1})‖² + λ‖w‖²
///     = (Φ_tᵀΦ_t + λI)⁻¹ Φ_tᵀ (r_t + γ D_t Φ′_t w_{t+1}),   t = H − 1, …, 0,
/// ```
///
/// the sample version of exact finite-horizon policy evaluation `V_t = r^π + γ P^π V_{t+1}`
/// (non-stationary: `Φ′_t` holds the features of the successors at step `t + 1`, e.g.
/// `φ(s′, π_{t+1}(s′))` for LSTD-Q). Each step is a ridge regression onto a fixed target, not a
/// fixed point, so only [`LstdRegularizer::Ridge`] applies. Feature dimensions may differ per
/// step: `Φ′_t` has the columns of `Φ_{t+1}`; `Φ′_{H−1}` is not used (`w_H = 0`).
///
/// Returns `H` solutions, `[t]` holding `w_t`.
///
/// # Errors
/// [`RlError::Empty`] for `H = 0`; [`RlError::InvalidParameter`] for a nested regulariser;
/// [`RlError::AtStep`] wrapping the errors of [`lstd`] for the data of a step, or
/// [`RlError::Singular`] where `Φ_tᵀΦ_t + λI` is singular.
pub fn fitted_backward_induction(
    steps: &[LstdDataRef<'_>],
    params: &ValidLstdParams,
) -> Result<Vec<LstdSolution>, RlError> {
    let horizon = steps.len();
    if horizon == 0 {
        return Err(RlError::Empty {
            what: "the steps of the horizon",
        });
    }
    let LstdRegularizer::Ridge(lambda) = params.regularizer() else {
        return Err(RlError::param(
            "regulariser",
            format!("{:?}", params.regularizer()),
            "fitted backward induction fits a ridge regression per step; use Ridge(λ)",
        ));
    };
    let (gamma, par) = (params.gamma(), params.par());
    let mut out: Vec<LstdSolution> = Vec::with_capacity(horizon);
    for t in (0..horizon).rev() {
        let at = |e: RlError| RlError::AtStep {
            step: t,
            source: Box::new(e),
        };
        let data = &steps[t];
        let next_dim = (t + 1 < horizon).then(|| steps[t + 1].phi.ncols());
        check_shapes(data, next_dim).map_err(at)?;
        let n = data.phi.nrows();
        // y = r_t + γ D_t Φ′_t w_{t+1}; the last step has w_H = 0.
        let mut target = data.rewards.to_vec();
        if let Some(next) = out.last() {
            let mut boot = Col::<f64>::zeros(n);
            let w = ColRef::from_slice(&next.weights);
            matmul(
                boot.as_mat_mut(),
                Accum::Replace,
                data.phi_next,
                w.as_mat(),
                gamma,
                par,
            );
            for i in 0..n {
                if !data.terminated[i] {
                    if !boot[i].is_finite() {
                        return Err(at(locate_non_finite_rows(
                            data.phi_next,
                            i..i + 1,
                            "Φ′ (phi_next)",
                        )));
                    }
                    target[i] += boot[i];
                }
            }
        }
        let fit = LstdDataRef {
            rewards: &target,
            ..*data
        };
        let m = dense_moments(&fit, Mode::Gram, par).map_err(at)?;
        out.push(
            solve_spd(
                m.a,
                &m.b,
                lambda,
                "the step's ridge regression Φ_tᵀΦ_t + λI",
                par,
            )
            .map_err(at)?,
        );
    }
    out.reverse();
    Ok(out)
}

/// What the block accumulation computes besides `b = Φᵀr`.
#[derive(Clone, Copy)]
enum Mode {
    /// `a = Φᵀ(Φ − γDΦ′)`.
    Plain(f64),
    /// `a = ΦᵀΦ`, `cross = ΦᵀDΦ′`.
    Nested,
    /// `a = ΦᵀΦ` (`Φ′` not read).
    Gram,
}

struct Moments {
    a: Mat<f64>,
    cross: Option<Mat<f64>>,
    b: Col<f64>,
}

/// Shapes and counts; `next_dim` is the required number of columns of `Φ′` (`None`: any).
fn check_shapes(data: &LstdDataRef<'_>, next_dim: Option<usize>) -> Result<(), RlError> {
    check_counts(
        data.phi.nrows(),
        data.phi.ncols(),
        (data.phi_next.nrows(), data.phi_next.ncols()),
        next_dim,
        data.rewards,
        data.terminated,
    )
}

fn check_counts(
    n: usize,
    d: usize,
    next_shape: (usize, usize),
    next_dim: Option<usize>,
    rewards: &[f64],
    terminated: &[bool],
) -> Result<(), RlError> {
    if n == 0 {
        return Err(RlError::Empty {
            what: "the transitions (Φ has no rows)",
        });
    }
    if d == 0 {
        return Err(RlError::Empty {
            what: "the features (Φ has no columns)",
        });
    }
    if next_shape.0 != n {
        return Err(RlError::len(
            "rows of Φ′ (one per transition)",
            n,
            next_shape.0,
        ));
    }
    if let Some(dn) = next_dim
        && next_shape.1 != dn
    {
        return Err(RlError::len(
            "columns of Φ′ (the next features)",
            dn,
            next_shape.1,
        ));
    }
    if rewards.len() != n {
        return Err(RlError::len(
            "rewards (one per transition)",
            n,
            rewards.len(),
        ));
    }
    if terminated.len() != n {
        return Err(RlError::len(
            "terminated flags (one per transition)",
            n,
            terminated.len(),
        ));
    }
    for (i, &r) in rewards.iter().enumerate() {
        check_finite("reward", r, || format!("transition {i}"))?;
    }
    Ok(())
}

/// Rows per block of the dense accumulation.
fn block_rows(n: usize, d: usize) -> usize {
    (BLOCK_ELEMS / d).clamp(64, 8192).min(n)
}

/// Accumulates the moments of `data` block by block: for each block of rows `Φ_b`, the
/// elementwise companion `M_b` (`Φ_b − γD_bΦ′_b` or `D_bΦ′_b`) is written into one reused
/// scratch block and consumed by `matmul(a, Accum::Add, Φ_bᵀ, M_b)` while it is in cache. No
/// `n × d` temporary is formed.
fn dense_moments(data: &LstdDataRef<'_>, mode: Mode, par: Par) -> Result<Moments, RlError> {
    let (n, d) = (data.phi.nrows(), data.phi.ncols());
    let bs = block_rows(n, d);
    let mut scratch = match mode {
        Mode::Gram => Mat::<f64>::zeros(0, d),
        _ => Mat::<f64>::zeros(bs, d),
    };
    let mut a = Mat::<f64>::zeros(d, d);
    let mut cross = matches!(mode, Mode::Nested).then(|| Mat::<f64>::zeros(d, d));
    let mut b = Col::<f64>::zeros(d);
    let rewards = ColRef::from_slice(data.rewards);
    let mut start = 0;
    while start < n {
        let m = bs.min(n - start);
        let p = data.phi.subrows(start, m);
        let term = &data.terminated[start..start + m];
        let accum = if start == 0 {
            Accum::Replace
        } else {
            Accum::Add
        };
        match mode {
            Mode::Plain(gamma) => {
                let q = data.phi_next.subrows(start, m);
                let mut s = scratch.as_mut().subrows_mut(0, m);
                zip!(s.as_mut(), p, q).for_each(|unzip!(s, p, q)| *s = *p - gamma * *q);
                for (i, _) in term.iter().enumerate().filter(|&(_, &t)| t) {
                    s.as_mut().row_mut(i).copy_from(p.row(i));
                }
                matmul(a.as_mut(), accum, p.transpose(), s.as_ref(), 1.0, par);
            }
            Mode::Nested => {
                let q = data.phi_next.subrows(start, m);
                let mut s = scratch.as_mut().subrows_mut(0, m);
                s.copy_from(q);
                for (i, _) in term.iter().enumerate().filter(|&(_, &t)| t) {
                    s.as_mut().row_mut(i).fill(0.0);
                }
                gram_lower(a.as_mut(), accum, p, par);
                let c = cross.as_mut().expect("allocated for Mode::Nested");
                matmul(c.as_mut(), accum, p.transpose(), s.as_ref(), 1.0, par);
            }
            Mode::Gram => {
                gram_lower(a.as_mut(), accum, p, par);
            }
        }
        matmul(
            b.as_mat_mut(),
            accum,
            p.transpose(),
            rewards.subrows(start, m).as_mat(),
            1.0,
            par,
        );
        start += m;
    }
    // NaN and ±∞ propagate through the products (NaN·0 and ∞·0 are NaN), so a non-finite
    // entry of Φ, or of Φ′ on a bootstrapped row, shows in the d × d moments: check those, not
    // the n × d data, and search the data only to report where.
    let finite = all_finite(a.as_ref())
        && cross.as_ref().is_none_or(|c| all_finite(c.as_ref()))
        && b.iter().all(|x| x.is_finite());
    if !finite {
        return Err(locate_block(data, 0..n, !matches!(mode, Mode::Gram)));
    }
    if !matches!(mode, Mode::Plain(_)) {
        for j in 1..d {
            for i in 0..j {
                a[(i, j)] = a[(j, i)];
            }
        }
    }
    Ok(Moments { a, cross, b })
}

/// The lower triangle of `ΦᵀΦ` (half the flops of the full product; the caller mirrors it).
fn gram_lower(a: MatMut<'_, f64>, accum: Accum, p: MatRef<'_, f64>, par: Par) {
    triangular::matmul(
        a,
        BlockStructure::TriangularLower,
        accum,
        p.transpose(),
        BlockStructure::Rectangular,
        p,
        BlockStructure::Rectangular,
        1.0,
        par,
    );
}

fn all_finite(m: MatRef<'_, f64>) -> bool {
    (0..m.ncols()).all(|j| m.col(j).iter().fold(true, |ok, x| ok & x.is_finite()))
}

/// The first non-finite entry among `rows` of `Φ`, or of `Φ′` on their bootstrapped rows.
#[cold]
fn locate_block(data: &LstdDataRef<'_>, rows: std::ops::Range<usize>, with_next: bool) -> RlError {
    let (first, end) = (rows.start, rows.end);
    for i in rows {
        for j in 0..data.phi.ncols() {
            let v = data.phi[(i, j)];
            if !v.is_finite() {
                return non_finite("Φ (phi)", i, j, v);
            }
        }
        if with_next && !data.terminated[i] {
            for j in 0..data.phi_next.ncols() {
                let v = data.phi_next[(i, j)];
                if !v.is_finite() {
                    return non_finite("Φ′ (phi_next)", i, j, v);
                }
            }
        }
    }
    // Finite inputs whose products overflowed.
    RlError::NonFinite {
        what: "the moments ΦᵀΦ, ΦᵀΦ′, Φᵀr (an overflow)",
        at: format!("transitions {first}..{end}"),
        value: f64::INFINITY,
    }
}

#[cold]
fn locate_non_finite_rows(
    m: MatRef<'_, f64>,
    rows: std::ops::Range<usize>,
    what: &'static str,
) -> RlError {
    for i in rows.clone() {
        for j in 0..m.ncols() {
            if !m[(i, j)].is_finite() {
                return non_finite(what, i, j, m[(i, j)]);
            }
        }
    }
    RlError::NonFinite {
        what,
        at: format!("rows {rows:?} (an overflow in a product)"),
        value: f64::INFINITY,
    }
}

fn non_finite(what: &'static str, i: usize, j: usize, value: f64) -> RlError {
    RlError::NonFinite {
        what,
        at: format!("transition {i}, feature {j}"),
        value,
    }
}

/// `min |diag| / max |diag|` of a triangular factor (0 if a pivot is 0 or not finite).
fn diag_ratio(t: MatRef<'_, f64>) -> f64 {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for i in 0..t.nrows().min(t.ncols()) {
        let u = t[(i, i)].abs();
        if !u.is_finite() {
            return 0.0;
        }
        lo = lo.min(u);
        hi = hi.max(u);
    }
    if hi > 0.0 { lo / hi } else { 0.0 }
}

/// `‖Mw − c‖∞ / ‖c‖∞` (or `‖Mw‖∞` when `c = 0`).
fn relative_residual(m: MatRef<'_, f64>, w: &Col<f64>, c: &Col<f64>, par: Par) -> f64 {
    let mut r = c.clone();
    matmul(r.as_mat_mut(), Accum::Add, m, w.as_mat(), -1.0, par);
    let num = r.iter().fold(0.0f64, |acc, x| acc.max(x.abs()));
    let den = c.iter().fold(0.0f64, |acc, x| acc.max(x.abs()));
    if den > 0.0 { num / den } else { num }
}

fn into_weights(w: Mat<f64>) -> Col<f64> {
    w.col(0).to_owned()
}

fn finite_weights(w: &Col<f64>, what: &'static str) -> Result<(), RlError> {
    if w.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(RlError::Singular { what })
    }
}

/// `(A + λI) w = b` by LU with partial pivoting (`A = Φᵀ(Φ − γDΦ′)` is not symmetric).
fn solve_ridge(
    mut a: Mat<f64>,
    b: &Col<f64>,
    lambda: f64,
    par: Par,
) -> Result<LstdSolution, RlError> {
    const WHAT: &str = "the LSTD system Φᵀ(Φ − γDΦ′) + λI";
    let d = a.nrows();
    for i in 0..d {
        a[(i, i)] += lambda;
    }
    let lu = a.partial_piv_lu();
    let ratio = diag_ratio(lu.U());
    if ratio <= singular_ratio(d) {
        return Err(RlError::Singular { what: WHAT });
    }
    let w = into_weights(lu.solve(b.as_mat()));
    finite_weights(&w, WHAT)?;
    Ok(LstdSolution {
        system_residual: relative_residual(a.as_ref(), &w, b, par),
        weights: w.iter().copied().collect(),
        pivot_ratio: Some(ratio),
    })
}

/// `(S + λI) w = b` for a symmetric positive semi-definite `S`, by Cholesky.
fn solve_spd(
    mut s: Mat<f64>,
    b: &Col<f64>,
    lambda: f64,
    what: &'static str,
    par: Par,
) -> Result<LstdSolution, RlError> {
    let d = s.nrows();
    for i in 0..d {
        s[(i, i)] += lambda;
    }
    let llt = s.llt(Side::Lower).map_err(|_| RlError::Singular { what })?;
    let ratio = diag_ratio(llt.L()).powi(2);
    if ratio <= singular_ratio(d) {
        return Err(RlError::Singular { what });
    }
    let w = into_weights(llt.solve(b.as_mat()));
    finite_weights(&w, what)?;
    Ok(LstdSolution {
        system_residual: relative_residual(s.as_ref(), &w, b, par),
        weights: w.iter().copied().collect(),
        pivot_ratio: Some(ratio),
    })
}

/// Nested LSTD from its moments `Σ = ΦᵀΦ`, `Σ′ = ΦᵀDΦ′`, `b = Φᵀr` (see
/// [`LstdRegularizer::Nested`]): `X = (Σ + λ_p I)⁻¹Σ′`, `G = I − γX`,
/// `(GᵀΣG + λ_f I) w = Gᵀb`.
fn solve_nested(
    sigma: &Mat<f64>,
    cross: &Mat<f64>,
    b: &Col<f64>,
    gamma: f64,
    projection: f64,
    fixed_point: f64,
    par: Par,
) -> Result<LstdSolution, RlError> {
    const PROJ: &str = "the projection system ΦᵀΦ + λ_p I of nested LSTD";
    let d = sigma.nrows();
    let mut c = sigma.clone();
    for i in 0..d {
        c[(i, i)] += projection;
    }
    let llt = c
        .llt(Side::Lower)
        .map_err(|_| RlError::Singular { what: PROJ })?;
    let proj_ratio = diag_ratio(llt.L()).powi(2);
    if proj_ratio <= singular_ratio(d) {
        return Err(RlError::Singular { what: PROJ });
    }
    // G = I − γ C⁻¹Σ′.
    let mut g = llt.solve(cross);
    zip!(g.as_mut()).for_each(|unzip!(x)| *x *= -gamma);
    for i in 0..d {
        g[(i, i)] += 1.0;
    }
    let mut sg = Mat::<f64>::zeros(d, d);
    matmul(
        sg.as_mut(),
        Accum::Replace,
        sigma.as_ref(),
        g.as_ref(),
        1.0,
        par,
    );
    let mut h = Mat::<f64>::zeros(d, d);
    matmul(
        h.as_mut(),
        Accum::Replace,
        g.transpose(),
        sg.as_ref(),
        1.0,
        par,
    );
    let mut rhs = Col::<f64>::zeros(d);
    matmul(
        rhs.as_mat_mut(),
        Accum::Replace,
        g.transpose(),
        b.as_mat(),
        1.0,
        par,
    );
    let mut sol = solve_spd(
        h,
        &rhs,
        fixed_point,
        "the fixed-point system GᵀΦᵀΦG + λ_f I of nested LSTD",
        par,
    )?;
    sol.pivot_ratio = sol.pivot_ratio.map(|r| r.min(proj_ratio));
    Ok(sol)
}

/// Ridge LSTD by sparse LU of `Σ − γΣ′ + λI` (for large `d`).
fn solve_ridge_sparse(
    sigma: &SparseColMat<usize, f64>,
    cross: &SparseColMat<usize, f64>,
    b: &Col<f64>,
    gamma: f64,
    lambda: f64,
    par: Par,
) -> Result<LstdSolution, RlError> {
    const WHAT: &str = "the sparse LSTD system Φᵀ(Φ − γDΦ′) + λI";
    let d = sigma.nrows();
    let mut triplets = Vec::with_capacity(sigma.compute_nnz() + cross.compute_nnz() + d);
    for (m, scale) in [(sigma, 1.0), (cross, -gamma)] {
        for j in 0..d {
            for (&i, &v) in m.row_idx_of_col_raw(j).iter().zip(m.val_of_col(j)) {
                triplets.push(Triplet::new(i, j, scale * v));
            }
        }
    }
    // The diagonal is always stored so that λ = 0 and a missing diagonal fail in the LU, not
    // in the pattern.
    triplets.extend((0..d).map(|i| Triplet::new(i, i, lambda)));
    let a = SparseColMat::<usize, f64>::try_new_from_triplets(d, d, &triplets).map_err(|e| {
        RlError::Solver {
            what: "assembling the sparse LSTD system",
            status: format!("{e:?}"),
        }
    })?;
    let lu = a.sp_lu().map_err(|_| RlError::Singular { what: WHAT })?;
    let w = into_weights(lu.solve(b.as_mat()));
    finite_weights(&w, WHAT)?;
    let mut r = b.clone();
    sparse_dense_matmul(
        r.as_mat_mut(),
        Accum::Add,
        a.as_ref(),
        w.as_mat(),
        -1.0,
        par,
    );
    let num = r.iter().fold(0.0f64, |acc, x| acc.max(x.abs()));
    let den = b.iter().fold(0.0f64, |acc, x| acc.max(x.abs()));
    Ok(LstdSolution {
        system_residual: if den > 0.0 { num / den } else { num },
        weights: w.iter().copied().collect(),
        pivot_ratio: None,
    })
}

/// `Φᵀ M` for the CSR `Φ` (whose transpose is a free CSC view) and a CSC `M`.
fn sparse_product(
    phi: SparseRowMatRef<'_, usize, f64>,
    m: &SparseColMat<usize, f64>,
    par: Par,
    what: &'static str,
) -> Result<SparseColMat<usize, f64>, RlError> {
    sparse_sparse_matmul(phi.transpose(), m.as_ref(), 1.0, par).map_err(|e| RlError::Solver {
        what,
        status: format!("{e:?}"),
    })
}

/// A CSC copy of the CSR `m` (a counting-sort transpose), leaving out the rows flagged in
/// `skip` and checking the entries it keeps for finiteness. Row indices come out sorted.
fn row_to_col_major(
    m: SparseRowMatRef<'_, usize, f64>,
    skip: Option<&[bool]>,
    what: &'static str,
) -> Result<SparseColMat<usize, f64>, RlError> {
    let (n, d) = (m.nrows(), m.ncols());
    let keep = |i: usize| skip.is_none_or(|s| !s[i]);
    let sym = m.symbolic();
    let mut col_ptr = vec![0usize; d + 1];
    for i in (0..n).filter(|&i| keep(i)) {
        for (&j, &v) in sym.col_idx_of_row_raw(i).iter().zip(m.val_of_row(i)) {
            if !v.is_finite() {
                return Err(non_finite(what, i, j, v));
            }
            col_ptr[j + 1] += 1;
        }
    }
    for j in 0..d {
        col_ptr[j + 1] += col_ptr[j];
    }
    let nnz = col_ptr[d];
    let mut next = col_ptr[..d].to_vec();
    let mut row_idx = vec![0usize; nnz];
    let mut val = vec![0.0f64; nnz];
    for i in (0..n).filter(|&i| keep(i)) {
        for (&j, &v) in sym.col_idx_of_row_raw(i).iter().zip(m.val_of_row(i)) {
            row_idx[next[j]] = i;
            val[next[j]] = v;
            next[j] += 1;
        }
    }
    let symbolic = SymbolicSparseColMat::new_unsorted_checked(n, d, col_ptr, None, row_idx);
    Ok(SparseColMat::new(symbolic, val))
}

/// State–action features `φ(s, a)` for LSTD-Q.
pub trait StateActionFeatures<O: ?Sized, A: ?Sized> {
    /// Number of features.
    fn dim(&self) -> usize;
    /// Writes `φ(obs, action)` into `out` (length [`StateActionFeatures::dim`]).
    fn features_into(&self, obs: &O, action: &A, out: &mut [f64]);
}

impl<O: ?Sized, A: ?Sized, F: StateActionFeatures<O, A> + ?Sized> StateActionFeatures<O, A> for &F {
    fn dim(&self) -> usize {
        (**self).dim()
    }
    fn features_into(&self, obs: &O, action: &A, out: &mut [f64]) {
        (**self).features_into(obs, action, out)
    }
}

/// One-hot features of the state–action pairs of a finite MDP: `φ(s, a) = e_{s·A + a}`.
/// Out-of-range pairs map to 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OneHotStateAction {
    /// Number of states `S`.
    pub num_states: usize,
    /// Number of actions `A`.
    pub num_actions: usize,
}

impl StateActionFeatures<usize, usize> for OneHotStateAction {
    fn dim(&self) -> usize {
        self.num_states * self.num_actions
    }
    fn features_into(&self, obs: &usize, action: &usize, out: &mut [f64]) {
        out.fill(0.0);
        if *obs < self.num_states && *action < self.num_actions {
            out[obs * self.num_actions + action] = 1.0;
        }
    }
}

/// State–action features from a closure `f(obs, action, out)` with a fixed dimension.
#[derive(Debug, Clone)]
pub struct FnStateActionFeatures<F> {
    dim: usize,
    f: F,
}

impl<F> FnStateActionFeatures<F> {
    /// `dim` features computed by `f(obs, action, out)`.
    pub fn new(dim: usize, f: F) -> Self {
        FnStateActionFeatures { dim, f }
    }
}

impl<O: ?Sized, A: ?Sized, F: Fn(&O, &A, &mut [f64])> StateActionFeatures<O, A>
    for FnStateActionFeatures<F>
{
    fn dim(&self) -> usize {
        self.dim
    }
    fn features_into(&self, obs: &O, action: &A, out: &mut [f64]) {
        (self.f)(obs, action, out)
    }
}

/// `Φ, Φ′, r, terminated` assembled from transitions, stored row-major (one contiguous row of
/// features per transition). Rows of `Φ′` for terminated transitions are 0 and their
/// successors' features are not evaluated; truncated transitions keep `φ(s′)`.
#[derive(Debug, Clone, PartialEq)]
pub struct LstdData {
    dim: usize,
    phi: Vec<f64>,
    phi_next: Vec<f64>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
}

impl LstdData {
    fn with_capacity(n: usize, dim: usize) -> Self {
        LstdData {
            dim,
            phi: Vec::with_capacity(n * dim),
            phi_next: Vec::with_capacity(n * dim),
            rewards: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
        }
    }

    /// Appends one zeroed row to `Φ` and `Φ′` and returns them.
    fn push_rows(&mut self, reward: f64, terminated: bool) -> (&mut [f64], &mut [f64]) {
        let start = self.phi.len();
        self.phi.resize(start + self.dim, 0.0);
        self.phi_next.resize(start + self.dim, 0.0);
        self.rewards.push(reward);
        self.terminated.push(terminated);
        (&mut self.phi[start..], &mut self.phi_next[start..])
    }

    /// State features for LSTD: rows `φ(s_i)` and `φ(s′_i)`.
    pub fn from_transitions<'t, O: 't, A: 't, F: Features<O> + ?Sized>(
        transitions: impl IntoIterator<Item = &'t Transition<O, A>>,
        features: &F,
    ) -> Self {
        let transitions: Vec<_> = transitions.into_iter().collect();
        let mut data = LstdData::with_capacity(transitions.len(), features.dim());
        for tr in transitions {
            let (row, next) = data.push_rows(tr.reward, tr.terminated);
            features.features_into(&tr.obs, row);
            if !tr.terminated {
                features.features_into(&tr.next_obs, next);
            }
        }
        data
    }

    /// [`LstdData::from_transitions`] over all of a dataset's transitions.
    pub fn from_dataset<O, A, F: Features<O> + ?Sized>(data: &Dataset<O, A>, features: &F) -> Self {
        LstdData::from_transitions(data.transitions(), features)
    }

    /// State–action features for LSTD-Q with a next-action rule: rows `φ(s_i, a_i)` and
    /// `φ(s′_i, a′_i)` with `a′_i = next_action(s′_i, t_i + 1)` (the step index lets a
    /// non-stationary policy `π_{t+1}` choose; a deterministic `π` gives `φ(s′, π(s′))`).
    pub fn q_from_transitions<'t, O: 't, A: 't, F, N>(
        transitions: impl IntoIterator<Item = &'t Transition<O, A>>,
        features: &F,
        mut next_action: N,
    ) -> Self
    where
        F: StateActionFeatures<O, A> + ?Sized,
        N: FnMut(&O, usize) -> A,
    {
        let transitions: Vec<_> = transitions.into_iter().collect();
        let mut data = LstdData::with_capacity(transitions.len(), features.dim());
        for tr in transitions {
            let (row, next) = data.push_rows(tr.reward, tr.terminated);
            features.features_into(&tr.obs, &tr.action, row);
            if !tr.terminated {
                let a = next_action(&tr.next_obs, tr.t + 1);
                features.features_into(&tr.next_obs, &a, next);
            }
        }
        data
    }

    /// [`LstdData::q_from_transitions`] over all of a dataset's transitions.
    pub fn q_from_dataset<O, A, F, N>(data: &Dataset<O, A>, features: &F, next_action: N) -> Self
    where
        F: StateActionFeatures<O, A> + ?Sized,
        N: FnMut(&O, usize) -> A,
    {
        LstdData::q_from_transitions(data.transitions(), features, next_action)
    }

    /// State–action features for LSTD-Q with policy-weighted next features over a finite
    /// action set: rows `φ(s_i, a_i)` and `Σ_k π(actions[k] | s′_i) φ(s′_i, actions[k])`,
    /// where `next_probs(s′_i, t_i + 1, out)` writes the probabilities `π_{t+1}(actions[k] | s′_i)`
    /// into `out` (length `actions.len()`). Lower variance than sampling `a′`; the expected
    /// next features of expected SARSA.
    pub fn q_expected_from_transitions<'t, O: 't, A: 't, F, P>(
        transitions: impl IntoIterator<Item = &'t Transition<O, A>>,
        features: &F,
        actions: &[A],
        mut next_probs: P,
    ) -> Self
    where
        F: StateActionFeatures<O, A> + ?Sized,
        P: FnMut(&O, usize, &mut [f64]),
    {
        let transitions: Vec<_> = transitions.into_iter().collect();
        let dim = features.dim();
        let mut data = LstdData::with_capacity(transitions.len(), dim);
        let mut probs = vec![0.0; actions.len()];
        let mut buf = vec![0.0; dim];
        for tr in transitions {
            let (row, next) = data.push_rows(tr.reward, tr.terminated);
            features.features_into(&tr.obs, &tr.action, row);
            if !tr.terminated {
                next_probs(&tr.next_obs, tr.t + 1, &mut probs);
                for (a, &p) in actions.iter().zip(&probs) {
                    if p != 0.0 {
                        features.features_into(&tr.next_obs, a, &mut buf);
                        next.iter_mut().zip(&buf).for_each(|(x, &f)| *x += p * f);
                    }
                }
            }
        }
        data
    }

    /// Number of transitions `n`.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether there is no transition.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Number of features `d`.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// `Φ` (`n × d`, a row-major view).
    pub fn phi(&self) -> MatRef<'_, f64> {
        MatRef::from_row_major_slice(&self.phi, self.len(), self.dim)
    }

    /// `Φ′` (`n × d`, a row-major view; 0 on terminated rows).
    pub fn phi_next(&self) -> MatRef<'_, f64> {
        MatRef::from_row_major_slice(&self.phi_next, self.len(), self.dim)
    }

    /// The rewards.
    pub fn rewards(&self) -> &[f64] {
        &self.rewards
    }

    /// The terminated flags.
    pub fn terminated(&self) -> &[bool] {
        &self.terminated
    }

    /// All four as views.
    pub fn as_ref(&self) -> LstdDataRef<'_> {
        LstdDataRef {
            phi: self.phi(),
            phi_next: self.phi_next(),
            rewards: &self.rewards,
            terminated: &self.terminated,
        }
    }

    /// [`lstd`] on these data.
    ///
    /// # Errors
    /// As [`lstd`].
    pub fn solve(&self, params: &ValidLstdParams) -> Result<LstdSolution, RlError> {
        lstd(
            self.phi(),
            self.phi_next(),
            &self.rewards,
            &self.terminated,
            params,
        )
    }
}

/// The transitions of a dataset grouped by their step index `t` (`[t]` lists those with
/// `Transition::t == t`, in dataset order), for [`fitted_backward_induction`].
///
/// # Errors
/// [`RlError::IndexOutOfRange`] for a transition with `t ≥ horizon`.
pub fn transitions_by_step<O, A>(
    data: &Dataset<O, A>,
    horizon: usize,
) -> Result<Vec<Vec<&Transition<O, A>>>, RlError> {
    let mut steps: Vec<Vec<&Transition<O, A>>> = (0..horizon).map(|_| Vec::new()).collect();
    for tr in data.transitions() {
        steps
            .get_mut(tr.t)
            .ok_or(RlError::IndexOutOfRange {
                what: "transition step",
                index: tr.t,
                bound: horizon,
            })?
            .push(tr);
    }
    Ok(steps)
}

const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<ValidLstdParams>();
    send_sync::<LstdSolution>();
    send_sync::<LstdData>();
    send_sync::<LstdDataRef<'static>>();
};

#[cfg(test)]
mod tests {
    use super::*;
    use faer::sparse::SparseRowMat;

    fn small_sparse(n: usize, d: usize, seed: u64) -> (SparseRowMat<usize, f64>, Mat<f64>) {
        // A deterministic pattern: row i holds 3 features, plus the diagonal feature i mod d
        // so that ΦᵀΦ is nonsingular.
        let mut trip = Vec::new();
        let mut x = seed;
        for i in 0..n {
            let mut cols = vec![i % d];
            for _ in 0..3 {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let j = (x >> 33) as usize % d;
                if !cols.contains(&j) {
                    cols.push(j);
                }
            }
            for j in cols {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                trip.push(Triplet::new(
                    i,
                    j,
                    ((x >> 11) as f64 / (1u64 << 53) as f64) - 0.3,
                ));
            }
        }
        let m = SparseRowMat::try_new_from_triplets(n, d, &trip).unwrap();
        let dense = m.to_dense();
        (m, dense)
    }

    #[test]
    fn sparse_lu_path_matches_the_dense_solve() {
        let (n, d) = (80, 12);
        let (p, pd) = small_sparse(n, d, 1);
        let (q, qd) = small_sparse(n, d, 2);
        let r: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let term: Vec<bool> = (0..n).map(|i| i % 7 == 3).collect();
        let params = LstdParams::new(0.9).ridge(1e-3).check().unwrap();
        let dense = lstd(pd.as_ref(), qd.as_ref(), &r, &term, &params).unwrap();
        let sparse_lu =
            lstd_sparse_with_switch(p.as_ref(), q.as_ref(), &r, &term, &params, 0).unwrap();
        assert!(sparse_lu.pivot_ratio.is_none());
        // The dense accumulation, sequential and split into 3 chunks, for ridge and nested.
        for params in [
            params,
            LstdParams::new(0.9).nested(1e-3, 1e-5).check().unwrap(),
        ] {
            let dense = lstd(pd.as_ref(), qd.as_ref(), &r, &term, &params).unwrap();
            for par in [Par::Seq, Par::rayon(3)] {
                let params = LstdParams::regularizer(LstdParams::new(0.9), params.regularizer())
                    .par(par)
                    .check()
                    .unwrap();
                let s = lstd_sparse(p.as_ref(), q.as_ref(), &r, &term, &params).unwrap();
                for (a, b) in dense.weights.iter().zip(&s.weights) {
                    assert!(
                        (a - b).abs() <= 1e-10 * (1.0 + a.abs()),
                        "{par:?}: {a} vs {b}"
                    );
                }
            }
        }
        assert!(sparse_lu.system_residual < 1e-12);
        for (a, b) in dense.weights.iter().zip(&sparse_lu.weights) {
            assert!((a - b).abs() <= 1e-10 * (1.0 + a.abs()), "{a} vs {b}");
        }
    }

    #[test]
    fn blocks_smaller_than_the_data_give_the_same_moments() {
        // n > the block size exercises Accum::Add across blocks.
        let d = 4;
        let n = 2 * block_rows(usize::MAX, d) + 17;
        let phi = Mat::<f64>::from_fn(n, d, |i, j| {
            ((i * 7 + j * 3) % 11) as f64 / 11.0 + (j == i % d) as u8 as f64
        });
        let next = Mat::<f64>::from_fn(n, d, |i, j| ((i * 5 + j) % 13) as f64 / 13.0);
        let r: Vec<f64> = (0..n).map(|i| (i % 5) as f64).collect();
        let term: Vec<bool> = (0..n).map(|i| i % 9 == 0).collect();
        let data = LstdDataRef {
            phi: phi.as_ref(),
            phi_next: next.as_ref(),
            rewards: &r,
            terminated: &term,
        };
        let m = dense_moments(&data, Mode::Plain(0.5), Par::Seq).unwrap();
        let mut masked = next.clone();
        for i in (0..n).filter(|&i| term[i]) {
            masked.row_mut(i).fill(0.0);
        }
        let full = phi.transpose() * (&phi - &masked * faer::Scale(0.5));
        let b = phi.transpose() * ColRef::from_slice(&r);
        for i in 0..d {
            assert!((m.b[i] - b[i]).abs() <= 1e-9 * b[i].abs().max(1.0));
            for j in 0..d {
                assert!((m.a[(i, j)] - full[(i, j)]).abs() <= 1e-9 * full[(i, j)].abs().max(1.0));
            }
        }
    }
}
