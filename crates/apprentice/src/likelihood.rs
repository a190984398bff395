//! The log-likelihood of a labelling under a [`StepMrf`] and its gradient (paper §4.5,
//! docs/design.md §3).
//!
//! # The likelihood (Eq. 3)
//!
//! A [`StepMrf`] scores a joint labelling `x` (one action per state) linearly in its parameters,
//! `score_w(x) = w·s(x)` with the sufficient statistics `s(x) = ∂score_w(x)/∂w`, and
//! `P_w(x) = exp(score_w(x)) / Z(w)`. The log-likelihood of the expert's labelling `x^E` is
//!
//! ```text
//! ℓ(w) = score_w(x^E) − log Z(w),        ∇ℓ(w) = s(x^E) − E_w[s]            (Eq. 3, §4.5)
//! ```
//!
//! concave in `w` (`log Z` is a log-sum-exp of linear functions; its Hessian is the covariance
//! of `s`). The edge set splits into connected components `C` (the paper's "weakly connected
//! components", §4.5) on which the distribution factorises, so `log Z = Σ_C log Z_C` and
//! `E_w[s] = Σ_C E_w[s_C]`; each component is handled by one of three methods, and the method
//! used is reported ([`ComponentReport`], [`component_methods`]).
//!
//! # Exact components
//!
//! A component whose joint label space `Π_{i∈C} L_i` is at most
//! [`LikelihoodParams::exact_limit`] (default `2^16`) is summed exactly. Its labellings are
//! enumerated in *reflected mixed-radix Gray-code* order (Knuth's loopless Algorithm H, TAOCP
//! 7.2.1.1), in which consecutive labellings differ in the label of one node `k`, by ±1; so the
//! score is updated in `O(deg k)`:
//!
//! ```text
//! score(x') − score(x) = u_k(x'_k) − u_k(x_k) + Σ_{e=(k,j)} [p_e(x'_k, x_j) − p_e(x_k, x_j)]
//! ```
//!
//! — the paper's §4.5 trick of reusing values across labellings that differ in one state. The
//! sum `Z_C = Σ_x exp(score(x))` is streamed as `exp(M) · S` with a reference `M` that is
//! raised (and `S` rescaled) whenever a score exceeds it by more than 64 nats, so nothing
//! overflows and at most a handful of rescales happen. The node marginals `P(x_i = a)` and
//! edge pair marginals `P(x_i = a, x_j = b)` are accumulated just as lazily: each node (edge)
//! keeps the running sum `S` at its last change, and when it changes the mass `S − S_last`
//! gathered meanwhile is credited to the label (pair) it held. Each labelling thus costs
//! `O(deg k)`, not `O(|C|)`; nothing is allocated per labelling. The expected statistics are
//! then `E[s_C] = Σ_i Σ_a P(x_i = a) ∂u_i(a)/∂w + Σ_e Σ_{a,b} P(a, b) ∂p_e(a, b)/∂w`
//! ([`StepMrf::add_node_statistics`], [`StepMrf::add_edge_statistics`]). A singleton component
//! is exact always (a softmax): `log Z_i = log Σ_a exp u_i(a)`.
//!
//! The limit bounds the work per component and evaluation (`2^16` labellings of `O(deg)`
//! each); components beyond it use one of the following.
//!
//! # Large components: pseudo-likelihood (the default)
//!
//! ```text
//! PL(w) = Σ_{i∈C} log P_w(x^E_i | x^E_{N(i)}),   P_w(a | x_N(i)) ∝ exp(c_i(a)),
//! c_i(a) = u_i(a) + Σ_{e=(i,j)} p_e(a, x^E_j)
//! ∇PL(w) = Σ_{i∈C} [ ∂c_i(x^E_i)/∂w − Σ_a P_w(a | x^E_N(i)) ∂c_i(a)/∂w ]
//! ```
//!
//! (Besag). Each term is a log-softmax of functions linear in `w`, so `PL` is concave, its
//! gradient above is exact (no approximation beyond the objective itself), its maximiser is a
//! consistent estimator of `w`, and it costs `O(Σ_i L_i (d + deg i))` per evaluation. This is
//! why it is the default ([`LargeComponents::PseudoLikelihood`]).
//!
//! With the labelling fixed (as it is throughout a fit), the neighbour part is linear in `w`
//! with constant coefficients: `Σ_{e=(i,j)} p_e(a, x^E_j) = Σ_p w_p V_{i,p}(a)`,
//! `V_{i,p}(a) = Σ_{e=(i,j)} T_{e,p}(a, x^E_j)`. The `V_{i,p}` are gathered once per model
//! and labelling, so an evaluation costs `O(Σ_i L_i (d + #params of i's edges))`: a
//! multinomial logistic regression with the neighbour sums as extra features.
//!
//! # Work units and reproducibility
//!
//! The components are cut into work units that depend on the model and the parameters alone
//! (runs of at most 1,024 per-node terms; runs of exact components up to `2^14` labellings;
//! one mean-field component each). Units run in parallel on rayon's pool and their results are
//! summed in unit order, so values and gradients are bit-identical whatever the thread count.
//!
//! # Large components: naive mean field
//!
//! With a fully factorised `q(x) = Π_i q_i(x_i)`, Gibbs' inequality gives the lower bound
//!
//! ```text
//! log Z ≥ F(q, w) = Σ_i Σ_a q_i(a) u_i(a) + Σ_{e=(i,j)} Σ_{a,b} q_i(a) q_j(b) p_e(a, b) + Σ_i H(q_i)
//! ```
//!
//! maximised over `q` by the fixed point `q_i(a) ∝ exp(u_i(a) + Σ_{e=(i,j)} Σ_b q_j(b) p_e(a, b))`.
//! The iteration is sequential (Gauss–Seidel) with damping `δ`
//! ([`LikelihoodParams::mean_field_damping`]): `q_i ← (1 − δ) q_i^* + δ q_i` where `q_i^*` is
//! the fixed-point update. `F` restricted to `q_i` is concave (linear plus entropy) and
//! maximised at `q_i^*`, so every damped step increases the bound and the sweeps converge to a
//! stationary point; they stop when no `q_i(a)` moves by more than
//! [`LikelihoodParams::mean_field_tolerance`] in a sweep, or after
//! [`LikelihoodParams::mean_field_iterations`] sweeps. Starting point: `q_i ∝ exp u_i`.
//!
//! `log Z_MF(w) = max_q F(q, w)`, and the likelihood is `score_w(x^E) − log Z_MF(w)`, an *upper*
//! bound of the log-likelihood. Its gradient: `F` is linear in `w`,
//! `F(q, w) = w·E_q[s] + Σ_i H(q_i)` with `E_q[s]` the statistics under the product `q`
//! (edge pair marginals `q_i(a) q_j(b)`), so at a stationary point `q*(w)` (interior, by the
//! entropy) the chain rule's term `∂F/∂q · ∂q*/∂w` vanishes (envelope theorem) and
//!
//! ```text
//! ∇ log Z_MF(w) = E_{q*}[s],        ∇(score_w(x^E) − log Z_MF(w)) = s(x^E) − E_{q*}[s],
//! ```
//!
//! exact at a converged fixed point (the finite-difference test confirms it). Mean field is the
//! alternative, not the default: maximising an upper bound of the likelihood is not
//! maximising the likelihood (the objective is not concave in general, and the fixed point
//! may move discontinuously with `w`).
//!
//! # No labelling: expected statistics and log Z
//!
//! [`expected_statistics`] and [`component_log_partitions`] have no labelling to condition on,
//! so pseudo-likelihood cannot apply: there, large components use mean field (and report it).

use std::ops::{Add, AddAssign};

use rayon::prelude::*;

use crate::error::{ApprenticeError, Result};
use crate::step::StepMrf;

/// The largest [`LikelihoodParams::exact_limit`] accepted: `2^32` labellings of one component
/// per evaluation is already far beyond a learning loop's budget.
pub const MAX_EXACT_LIMIT: u64 = 1 << 32;

/// Rescale the streamed sum of an exact component when a score exceeds the reference by this
/// many nats (`e^64 · 2^32` is far below `f64::MAX`).
const RESCALE_NATS: f64 = 64.0;

/// Nodes per work unit of per-node terms (singletons, pseudo-likelihood): units are fixed by
/// the model alone, so results do not depend on the thread count.
const LOCAL_CHUNK: usize = 1024;

/// Labellings per work unit of exact components (several small components share one unit).
const EXACT_CHUNK: u64 = 1 << 14;

/// What a component's log-partition term used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LogZMethod {
    /// Exact summation (Gray-code enumeration; a softmax for a singleton).
    Exact,
    /// Pseudo-likelihood (no log Z; the component's term is `Σ_i log P(x_i | x_N(i))`).
    PseudoLikelihood,
    /// Naive mean field (the lower bound `log Z_MF`).
    MeanField,
}

/// The method for components beyond [`LikelihoodParams::exact_limit`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum LargeComponents {
    /// Pseudo-likelihood: concave, consistent, exact gradient (module docs).
    #[default]
    PseudoLikelihood,
    /// Naive mean field: `score − log Z_MF`, an upper bound of the log-likelihood.
    MeanField,
}

/// Parameters of the likelihood, unchecked; [`LikelihoodParams::check`] validates them.
#[derive(Debug, Clone, PartialEq)]
pub struct LikelihoodParams {
    /// The largest joint label space `Π_{i∈C} L_i` of a component summed exactly (default
    /// `2^16`; at most [`MAX_EXACT_LIMIT`]). Singletons are always exact.
    pub exact_limit: u64,
    /// The method for larger components (default pseudo-likelihood).
    pub large: LargeComponents,
    /// Most mean-field sweeps (≥ 1; default 200).
    pub mean_field_iterations: usize,
    /// Mean field stops when no `q_i(a)` changes by more than this in a sweep (> 0, finite;
    /// default `1e-10`).
    pub mean_field_tolerance: f64,
    /// Damping `δ ∈ [0, 1)` of the mean-field update `q ← (1 − δ) q* + δ q` (default 0.5).
    pub mean_field_damping: f64,
}

impl Default for LikelihoodParams {
    fn default() -> Self {
        LikelihoodParams {
            exact_limit: 1 << 16,
            large: LargeComponents::PseudoLikelihood,
            mean_field_iterations: 200,
            mean_field_tolerance: 1e-10,
            mean_field_damping: 0.5,
        }
    }
}

impl LikelihoodParams {
    /// The defaults (field docs).
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets [`LikelihoodParams::exact_limit`].
    pub fn exact_limit(mut self, joint_labellings: u64) -> Self {
        self.exact_limit = joint_labellings;
        self
    }

    /// Sets the method for large components.
    pub fn large(mut self, m: LargeComponents) -> Self {
        self.large = m;
        self
    }

    /// Sets the most mean-field sweeps.
    pub fn mean_field_iterations(mut self, n: usize) -> Self {
        self.mean_field_iterations = n;
        self
    }

    /// Sets the mean-field tolerance (largest change of a `q_i(a)` in a sweep).
    pub fn mean_field_tolerance(mut self, tol: f64) -> Self {
        self.mean_field_tolerance = tol;
        self
    }

    /// Sets the mean-field damping.
    pub fn mean_field_damping(mut self, d: f64) -> Self {
        self.mean_field_damping = d;
        self
    }

    /// Validates the parameters.
    pub fn check(self) -> Result<ValidLikelihoodParams> {
        if self.exact_limit > MAX_EXACT_LIMIT {
            return Err(ApprenticeError::param(
                "exact_limit",
                self.exact_limit,
                format!("at most {MAX_EXACT_LIMIT} labellings per component"),
            ));
        }
        if self.mean_field_iterations == 0 {
            return Err(ApprenticeError::param(
                "mean_field_iterations",
                0,
                "at least one sweep",
            ));
        }
        if !(self.mean_field_tolerance.is_finite() && self.mean_field_tolerance > 0.0) {
            return Err(ApprenticeError::param(
                "mean_field_tolerance",
                self.mean_field_tolerance,
                "must be positive and finite",
            ));
        }
        if !(self.mean_field_damping >= 0.0 && self.mean_field_damping < 1.0) {
            return Err(ApprenticeError::param(
                "mean_field_damping",
                self.mean_field_damping,
                "must lie in [0, 1)",
            ));
        }
        Ok(ValidLikelihoodParams(self))
    }
}

/// Checked [`LikelihoodParams`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ValidLikelihoodParams(LikelihoodParams);

impl ValidLikelihoodParams {
    /// The checked parameters.
    pub fn get(&self) -> &LikelihoodParams {
        &self.0
    }
}

/// How many components each method handled (singletons count as exact), and the size of the
/// largest component. Reports of several models add up ([`ComponentReport::merge`], `+`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ComponentReport {
    /// Components summed exactly (singletons included).
    pub exact: usize,
    /// Components handled by pseudo-likelihood.
    pub pseudo_likelihood: usize,
    /// Components handled by mean field.
    pub mean_field: usize,
    /// Nodes of the largest component.
    pub largest: usize,
}

impl ComponentReport {
    /// Adds `other`'s counts to this one (the largest is the maximum).
    pub fn merge(&mut self, other: &ComponentReport) {
        self.exact += other.exact;
        self.pseudo_likelihood += other.pseudo_likelihood;
        self.mean_field += other.mean_field;
        self.largest = self.largest.max(other.largest);
    }

    /// Total number of components.
    pub fn components(&self) -> usize {
        self.exact + self.pseudo_likelihood + self.mean_field
    }

    fn count(&mut self, method: LogZMethod, size: usize) {
        match method {
            LogZMethod::Exact => self.exact += 1,
            LogZMethod::PseudoLikelihood => self.pseudo_likelihood += 1,
            LogZMethod::MeanField => self.mean_field += 1,
        }
        self.largest = self.largest.max(size);
    }
}

impl AddAssign for ComponentReport {
    fn add_assign(&mut self, rhs: ComponentReport) {
        self.merge(&rhs);
    }
}

impl Add for ComponentReport {
    type Output = ComponentReport;
    fn add(mut self, rhs: ComponentReport) -> ComponentReport {
        self.merge(&rhs);
        self
    }
}

/// A log-likelihood (or its pseudo-likelihood / mean-field counterpart per component, see the
/// module docs), its gradient in `w`, and what each component used.
#[derive(Debug, Clone, PartialEq)]
pub struct Likelihood {
    /// `Σ_C ℓ_C(w)`.
    pub value: f64,
    /// `∇_w Σ_C ℓ_C(w)` (one entry per parameter).
    pub grad: Vec<f64>,
    /// The methods used.
    pub report: ComponentReport,
}

/// The log-likelihood of the labelling `x` under `mrf` at parameters `w`, and its gradient:
/// `score_w(x) − log Z(w)` and `s(x) − E_w[s]` (Eq. 3, §4.5) on exact components,
/// pseudo-likelihood or mean field on larger ones (module docs).
///
/// Errors: `w` of the wrong length or not finite, `x` of the wrong length or a label out of
/// range.
pub fn log_likelihood(
    mrf: &StepMrf,
    w: &[f64],
    x: &[u32],
    p: &ValidLikelihoodParams,
) -> Result<Likelihood> {
    mrf.check_params(w)?;
    mrf.check_labels(x)?;
    let plan = Plan::new(mrf, p.get(), Some(x));
    Ok(plan.evaluate(mrf, w, Some(x), p.get()))
}

/// `log Z(w)` summed over the components and the expected statistics `E_w[s]`: exact where a
/// component is small enough, mean field (`log Z_MF` and `E_q[s]`) where it is not — whatever
/// [`LikelihoodParams::large`] says, as pseudo-likelihood needs a labelling (module docs).
///
/// Errors: `w` of the wrong length or not finite.
pub fn expected_statistics(
    mrf: &StepMrf,
    w: &[f64],
    p: &ValidLikelihoodParams,
) -> Result<(f64, Vec<f64>, ComponentReport)> {
    mrf.check_params(w)?;
    let plan = Plan::new(mrf, p.get(), None);
    let lik = plan.evaluate(mrf, w, None, p.get());
    let grad = lik.grad.iter().map(|g| -g).collect();
    Ok((-lik.value, grad, lik.report))
}

/// The method [`log_likelihood`] uses for each component of [`StepMrf::components`] (same
/// order).
pub fn component_methods(mrf: &StepMrf, p: &ValidLikelihoodParams) -> Vec<LogZMethod> {
    mrf.components()
        .iter()
        .map(|c| method_of(mrf, c, p.get(), true))
        .collect()
}

/// `log Z_C(w)` of each component of [`StepMrf::components`] (same order) with the method
/// used: exact within [`LikelihoodParams::exact_limit`], the mean-field bound `log Z_MF`
/// beyond it (pseudo-likelihood has no partition function).
///
/// Errors: `w` of the wrong length or not finite.
pub fn component_log_partitions(
    mrf: &StepMrf,
    w: &[f64],
    p: &ValidLikelihoodParams,
) -> Result<Vec<(LogZMethod, f64)>> {
    mrf.check_params(w)?;
    let p = p.get();
    let mut scratch = Scratch::default();
    let mut out = Vec::new();
    for c in mrf.components() {
        let method = method_of(mrf, &c, p, false);
        let mut acc = Acc::new(mrf.num_params());
        match method {
            LogZMethod::Exact if c.len() == 1 => local_terms(
                mrf,
                w,
                &c,
                None,
                &NeighbourTerms::default(),
                &mut acc,
                &mut scratch,
            ),
            LogZMethod::Exact => exact_component(mrf, w, &c, None, &mut acc, &mut scratch),
            _ => mean_field_component(mrf, w, &c, None, p, &mut acc, &mut scratch),
        }
        out.push((method, -acc.value));
    }
    Ok(out)
}

/// The method of one component: exact within the limit (singletons always), the configured
/// large-component method otherwise (mean field where no labelling is given).
fn method_of(mrf: &StepMrf, nodes: &[u32], p: &LikelihoodParams, labelled: bool) -> LogZMethod {
    if nodes.len() == 1 || joint_labellings(mrf, nodes) <= p.exact_limit {
        return LogZMethod::Exact;
    }
    match (p.large, labelled) {
        (LargeComponents::PseudoLikelihood, true) => LogZMethod::PseudoLikelihood,
        _ => LogZMethod::MeanField,
    }
}

/// `Π_{i∈C} L_i`, saturating.
fn joint_labellings(mrf: &StepMrf, nodes: &[u32]) -> u64 {
    nodes.iter().fold(1u64, |acc, &i| {
        acc.saturating_mul(mrf.num_labels(i as usize) as u64)
    })
}

// ---------------------------------------------------------------------------------------
// Work plan: the components, what each uses, and fixed work units.

#[derive(Debug, Clone, Copy)]
enum UnitKind {
    /// Per-node terms over a range of `order`: singletons (softmax) and pseudo-likelihood.
    Local,
    /// Exact components, a range of component indices.
    Exact,
    /// One mean-field component.
    MeanField,
}

#[derive(Debug, Clone, Copy)]
struct Unit {
    kind: UnitKind,
    /// `Local`: node positions in `order`; otherwise component indices.
    start: usize,
    end: usize,
}

/// The components of a model with their methods, cut into work units that depend on the model
/// and the parameters alone (never on the thread count), so that summing the units' results
/// in order is reproducible.
#[derive(Debug, Clone)]
pub(crate) struct Plan {
    order: Vec<u32>,
    comp_start: Vec<usize>,
    units: Vec<Unit>,
    report: ComponentReport,
    /// Pseudo-likelihood neighbour terms at the plan's labelling (see [`NeighbourTerms`]).
    pl: NeighbourTerms,
}

/// With the labelling fixed, a pseudo-likelihood node's conditional scores are
/// `c_i(a) = u_i(a) + Σ_p w_p V_{i,p}(a)` with `V_{i,p}(a) = Σ_{e=(i,j)} T_{e,p}(a, x_j)`
/// summed over the node's edges and their terms of parameter `p`: constant during a fit, so
/// gathered once per plan, node by node, and then read sequentially at every evaluation
/// (instead of every evaluation gathering table entries scattered over all edges twice).
#[derive(Debug, Clone, Default)]
struct NeighbourTerms {
    /// Per node, a range of `terms` (empty for nodes that are not pseudo-likelihood nodes).
    offsets: Vec<usize>,
    /// `(p, start)`: `V_{i,p}` is `values[start..start + L_i]`.
    terms: Vec<(u32, usize)>,
    values: Vec<f64>,
}

impl NeighbourTerms {
    /// The terms of node `i` (none when nothing was gathered).
    fn terms(&self, i: usize) -> &[(u32, usize)] {
        match self.offsets.get(i..i + 2) {
            Some(r) => &self.terms[r[0]..r[1]],
            None => &[],
        }
    }

    /// Gathers `V_{i,p}` for the pseudo-likelihood nodes `pl[i]` at labelling `x`: the slots
    /// node by node, then the tables in edge order (they lie in memory in that order; read
    /// node by node they would be read scattered).
    fn gather(mrf: &StepMrf, x: &[u32], pl: &[bool]) -> NeighbourTerms {
        let n = mrf.num_nodes();
        let mut out = NeighbourTerms {
            offsets: Vec::with_capacity(n + 1),
            terms: Vec::new(),
            values: Vec::new(),
        };
        out.offsets.push(0);
        for i in 0..n {
            if pl[i] {
                let l = mrf.num_labels(i);
                let first_term = out.terms.len();
                for nb in mrf.neighbors(i) {
                    for (p, _) in mrf.edge_terms(nb.edge as usize) {
                        if !out.terms[first_term..].iter().any(|t| t.0 as usize == p) {
                            out.terms.push((p as u32, out.values.len()));
                            out.values.resize(out.values.len() + l, 0.0);
                        }
                    }
                }
            }
            out.offsets.push(out.terms.len());
        }
        let slot = |terms: &[(u32, usize)], p: usize| {
            terms
                .iter()
                .find(|t| t.0 as usize == p)
                .expect("a slot for every parameter of the node's edges")
                .1
        };
        for e in 0..mrf.num_edges() {
            let (i, j) = mrf.edge(e);
            let (i, j) = (i as usize, j as usize);
            if !(pl[i] || pl[j]) {
                continue;
            }
            let (li, lj) = (mrf.num_labels(i), mrf.num_labels(j));
            let (xi, xj) = (x[i] as usize, x[j] as usize);
            for (p, table) in mrf.edge_terms(e) {
                if pl[i] {
                    let start = slot(&out.terms[out.offsets[i]..out.offsets[i + 1]], p);
                    for (a, v) in out.values[start..start + li].iter_mut().enumerate() {
                        *v += table[a * lj + xj];
                    }
                }
                if pl[j] {
                    let start = slot(&out.terms[out.offsets[j]..out.offsets[j + 1]], p);
                    for (v, t) in out.values[start..start + lj]
                        .iter_mut()
                        .zip(&table[xi * lj..(xi + 1) * lj])
                    {
                        *v += t;
                    }
                }
            }
        }
        out
    }
}

/// A unit's contribution: `value` and `grad` accumulate "observed − expected" (the observed
/// parts only when a labelling is given).
#[derive(Debug, Clone)]
pub(crate) struct Acc {
    pub(crate) value: f64,
    pub(crate) grad: Vec<f64>,
}

impl Acc {
    fn new(n_params: usize) -> Acc {
        Acc {
            value: 0.0,
            grad: vec![0.0; n_params],
        }
    }
}

impl Plan {
    /// The plan of `mrf` (`labelled`: a labelling will be given, so pseudo-likelihood may
    /// apply).
    pub(crate) fn new(mrf: &StepMrf, p: &LikelihoodParams, labels: Option<&[u32]>) -> Plan {
        let labelled = labels.is_some();
        let comps = mrf.components();
        let mut order = Vec::with_capacity(mrf.num_nodes());
        let mut comp_start = Vec::with_capacity(comps.len() + 1);
        let mut units: Vec<Unit> = Vec::new();
        let mut report = ComponentReport::default();
        // The open unit of each batched kind.
        let mut local: Option<Unit> = None;
        let mut exact: Option<(Unit, u64)> = None;
        for (c, nodes) in comps.iter().enumerate() {
            let method = method_of(mrf, nodes, p, labelled);
            report.count(method, nodes.len());
            comp_start.push(order.len());
            let first = order.len();
            order.extend_from_slice(nodes);
            let local_kind = nodes.len() == 1 || matches!(method, LogZMethod::PseudoLikelihood);
            // A unit covers consecutive components of one kind: close the other kinds'.
            if !local_kind && let Some(u) = local.take() {
                units.push(u);
            }
            let exact_kind = !local_kind && matches!(method, LogZMethod::Exact);
            if !exact_kind && let Some((u, _)) = exact.take() {
                units.push(u);
            }
            if local_kind {
                let mut at = first;
                while at < order.len() {
                    let u = local.get_or_insert(Unit {
                        kind: UnitKind::Local,
                        start: at,
                        end: at,
                    });
                    let take = (LOCAL_CHUNK - (u.end - u.start)).min(order.len() - at);
                    u.end += take;
                    at += take;
                    if u.end - u.start == LOCAL_CHUNK {
                        units.push(*u);
                        local = None;
                    }
                }
            } else if exact_kind {
                let size = joint_labellings(mrf, nodes);
                if let Some((u, work)) = &mut exact
                    && *work + size <= EXACT_CHUNK
                {
                    u.end = c + 1;
                    *work += size;
                } else {
                    if let Some((u, _)) = exact.take() {
                        units.push(u);
                    }
                    exact = Some((
                        Unit {
                            kind: UnitKind::Exact,
                            start: c,
                            end: c + 1,
                        },
                        size,
                    ));
                }
            } else {
                units.push(Unit {
                    kind: UnitKind::MeanField,
                    start: c,
                    end: c + 1,
                });
            }
        }
        comp_start.push(order.len());
        if let Some(u) = local {
            units.push(u);
        }
        if let Some((u, _)) = exact {
            units.push(u);
        }
        let pl = match labels {
            Some(x) if report.pseudo_likelihood > 0 => {
                let mut is_pl = vec![false; mrf.num_nodes()];
                for (c, nodes) in comps.iter().enumerate() {
                    if nodes.len() > 1
                        && method_of(mrf, nodes, p, true) == LogZMethod::PseudoLikelihood
                    {
                        for &i in &order[comp_start[c]..comp_start[c + 1]] {
                            is_pl[i as usize] = true;
                        }
                    }
                }
                NeighbourTerms::gather(mrf, x, &is_pl)
            }
            _ => NeighbourTerms::default(),
        };
        Plan {
            order,
            comp_start,
            units,
            report,
            pl,
        }
    }

    /// The methods used.
    pub(crate) fn report(&self) -> ComponentReport {
        self.report
    }

    /// Number of work units.
    pub(crate) fn num_units(&self) -> usize {
        self.units.len()
    }

    /// The contribution of work unit `u` (inputs checked by the caller).
    pub(crate) fn eval_unit(
        &self,
        mrf: &StepMrf,
        w: &[f64],
        x: Option<&[u32]>,
        p: &LikelihoodParams,
        u: usize,
    ) -> Acc {
        let unit = self.units[u];
        let mut acc = Acc::new(mrf.num_params());
        let mut scratch = Scratch::default();
        match unit.kind {
            UnitKind::Local => local_terms(
                mrf,
                w,
                &self.order[unit.start..unit.end],
                x,
                &self.pl,
                &mut acc,
                &mut scratch,
            ),
            UnitKind::Exact => {
                for c in unit.start..unit.end {
                    let nodes = &self.order[self.comp_start[c]..self.comp_start[c + 1]];
                    exact_component(mrf, w, nodes, x, &mut acc, &mut scratch);
                }
            }
            UnitKind::MeanField => {
                let nodes = &self.order[self.comp_start[unit.start]..self.comp_start[unit.end]];
                mean_field_component(mrf, w, nodes, x, p, &mut acc, &mut scratch);
            }
        }
        acc
    }

    /// All units in parallel, summed in unit order (reproducible whatever the thread count).
    pub(crate) fn evaluate(
        &self,
        mrf: &StepMrf,
        w: &[f64],
        x: Option<&[u32]>,
        p: &LikelihoodParams,
    ) -> Likelihood {
        let parts: Vec<Acc> = (0..self.num_units())
            .into_par_iter()
            .map(|u| self.eval_unit(mrf, w, x, p, u))
            .collect();
        let mut value = 0.0;
        let mut grad = vec![0.0; mrf.num_params()];
        for a in &parts {
            value += a.value;
            grad.iter_mut().zip(&a.grad).for_each(|(g, v)| *g += v);
        }
        Likelihood {
            value,
            grad,
            report: self.report,
        }
    }
}

// ---------------------------------------------------------------------------------------
// Kernels.

/// Buffers reused across the components of a work unit.
#[derive(Debug, Default)]
struct Scratch {
    /// Per-label buffers of one node.
    c: Vec<f64>,
    r: Vec<f64>,
    /// Local model of a component.
    local: LocalModel,
    /// Gray-code state.
    radix: Vec<usize>,
    focus: Vec<usize>,
    up: Vec<bool>,
    a: Vec<usize>,
    /// Lazily credited marginals.
    acc_n: Vec<f64>,
    last_n: Vec<f64>,
    acc_e: Vec<f64>,
    last_e: Vec<f64>,
    /// Mean-field marginals.
    q: Vec<f64>,
    pair: Vec<f64>,
}

/// A component with local indices: unary scores, edge tables, adjacency.
#[derive(Debug, Default)]
struct LocalModel {
    /// Label counts and offsets into `u` (`lo` has one more entry).
    l: Vec<usize>,
    lo: Vec<usize>,
    u: Vec<f64>,
    /// Edges: global index, local endpoints (first, second), offset into `p`.
    edges: Vec<(usize, usize, usize, usize)>,
    p: Vec<f64>,
    /// Local adjacency (CSR): (local edge, other local node, this node is the edge's first).
    adj_off: Vec<usize>,
    adj: Vec<(usize, usize, bool)>,
    /// Fill cursors of `adj` while building it.
    cursor: Vec<usize>,
}

impl LocalModel {
    /// Fills the local model of the component `nodes` (sorted, as [`StepMrf::components`]
    /// returns them) at parameters `w`.
    fn fill(&mut self, mrf: &StepMrf, w: &[f64], nodes: &[u32]) {
        let nc = nodes.len();
        self.l.clear();
        self.lo.clear();
        self.lo.push(0);
        for &i in nodes {
            let l = mrf.num_labels(i as usize);
            self.l.push(l);
            let last = *self.lo.last().unwrap_or(&0);
            self.lo.push(last + l);
        }
        self.u.clear();
        self.u.resize(self.lo[nc], 0.0);
        for (k, &i) in nodes.iter().enumerate() {
            unary_scores(mrf, w, i as usize, &mut self.u[self.lo[k]..self.lo[k + 1]]);
        }
        self.edges.clear();
        self.p.clear();
        self.adj_off.clear();
        self.adj_off.resize(nc + 1, 0);
        for (k, &i) in nodes.iter().enumerate() {
            for nb in mrf.neighbors(i as usize) {
                self.adj_off[k + 1] += 1;
                if nb.first {
                    let ko = nodes
                        .binary_search(&nb.other)
                        .expect("a neighbour lies in the same component");
                    let off = self.p.len();
                    let size = self.l[k] * self.l[ko];
                    self.p.resize(off + size, 0.0);
                    mrf.edge_scores(w, nb.edge as usize, &mut self.p[off..off + size]);
                    self.edges.push((nb.edge as usize, k, ko, off));
                }
            }
        }
        for k in 0..nc {
            self.adj_off[k + 1] += self.adj_off[k];
        }
        self.adj.clear();
        self.adj.resize(self.adj_off[nc], (0, 0, false));
        self.cursor.clear();
        self.cursor.extend_from_slice(&self.adj_off[..nc]);
        for (le, &(_, k, ko, _)) in self.edges.iter().enumerate() {
            self.adj[self.cursor[k]] = (le, ko, true);
            self.cursor[k] += 1;
            self.adj[self.cursor[ko]] = (le, k, false);
            self.cursor[ko] += 1;
        }
    }

    /// The index into edge `le`'s table of node `k` at label `ak`, the other node at `ao`.
    #[inline]
    fn pair_index(&self, k: usize, o: usize, first: bool, ak: usize, ao: usize) -> usize {
        if first {
            ak * self.l[o] + ao
        } else {
            ao * self.l[k] + ak
        }
    }

    /// Adds to `acc` the observed part of the component at `x` (its score and statistics)
    /// and `−scale ·` the expected statistics of the node marginals `qn` (flat, `lo`) and the
    /// edge pair marginals produced by `pair_marginal(le, buf)`.
    fn add_statistics(
        &self,
        mrf: &StepMrf,
        nodes: &[u32],
        x: Option<&[u32]>,
        qn: &[f64],
        mut pair_marginal: impl FnMut(usize, &mut Vec<f64>),
        pair: &mut Vec<f64>,
        acc: &mut Acc,
    ) {
        for (k, &i) in nodes.iter().enumerate() {
            let i = i as usize;
            mrf.add_node_statistics(i, &qn[self.lo[k]..self.lo[k + 1]], -1.0, &mut acc.grad);
            if let Some(x) = x {
                let a = x[i] as usize;
                acc.value += self.u[self.lo[k] + a];
                mrf.add_label_statistics(i, a, 1.0, &mut acc.grad);
            }
        }
        for (le, &(e, k, ko, off)) in self.edges.iter().enumerate() {
            pair_marginal(le, pair);
            mrf.add_edge_statistics(e, pair, -1.0, &mut acc.grad);
            if let Some(x) = x {
                let idx =
                    x[nodes[k] as usize] as usize * self.l[ko] + x[nodes[ko] as usize] as usize;
                acc.value += self.p[off + idx];
                for (p, table) in mrf.edge_terms(e) {
                    acc.grad[p] += table[idx];
                }
            }
        }
    }
}

/// Per-node terms of `nodes`: with a labelling, `Σ_i log P(x_i | x_N(i))` and its gradient
/// (pseudo-likelihood, the neighbour terms `pl` gathered at that labelling; the exact
/// softmax log-likelihood for a singleton); without one, only singletons occur and
/// `−Σ_i log Σ_a exp u_i(a)`, `−Σ_i E[s_i]`.
fn local_terms(
    mrf: &StepMrf,
    w: &[f64],
    nodes: &[u32],
    x: Option<&[u32]>,
    pl: &NeighbourTerms,
    acc: &mut Acc,
    s: &mut Scratch,
) {
    for &i in nodes {
        let i = i as usize;
        let l = mrf.num_labels(i);
        s.c.resize(l, 0.0);
        s.r.resize(l, 0.0);
        let c = &mut s.c[..l];
        unary_scores(mrf, w, i, c);
        // c_i(a) = u_i(a) + Σ_e p_e(a, x_j) = u_i(a) + Σ_p w_p V_{i,p}(a).
        for &(p, start) in pl.terms(i) {
            let wp = w[p as usize];
            for (ca, v) in c.iter_mut().zip(&pl.values[start..start + l]) {
                *ca += wp * v;
            }
        }
        let lse = log_sum_exp(c);
        acc.value -= lse;
        // r(a) = [a = x_i] − P(a | x_N(i)): the gradient is Σ_a r(a) ∂c_i(a)/∂w.
        let r = &mut s.r[..l];
        for (ra, ca) in r.iter_mut().zip(c.iter()) {
            *ra = -(ca - lse).exp();
        }
        if let Some(x) = x {
            let xi = x[i] as usize;
            acc.value += c[xi];
            r[xi] += 1.0;
        }
        mrf.add_node_statistics(i, r, 1.0, &mut acc.grad);
        for &(p, start) in pl.terms(i) {
            let v: f64 = r
                .iter()
                .zip(&pl.values[start..start + l])
                .map(|(ra, v)| ra * v)
                .sum();
            acc.grad[p as usize] += v;
        }
    }
}

/// An exact component by Gray-code enumeration (module docs): adds `score_C(x) − log Z_C` and
/// `s_C(x) − E[s_C]` to `acc` (without `x`: `−log Z_C`, `−E[s_C]`).
fn exact_component(
    mrf: &StepMrf,
    w: &[f64],
    nodes: &[u32],
    x: Option<&[u32]>,
    acc: &mut Acc,
    s: &mut Scratch,
) {
    let m = &mut s.local;
    m.fill(mrf, w, nodes);
    let nc = nodes.len();
    let ne = m.edges.len();
    // Nodes with more than one label are the Gray code's digits.
    s.radix.clear();
    s.radix.extend((0..nc).filter(|&k| m.l[k] > 1));
    let n = s.radix.len();
    s.focus.clear();
    s.focus.extend(0..=n);
    s.up.clear();
    s.up.resize(n, true);
    s.a.clear();
    s.a.resize(nc, 0);
    s.acc_n.clear();
    s.acc_n.resize(m.lo[nc], 0.0);
    s.last_n.clear();
    s.last_n.resize(nc, 0.0);
    s.acc_e.clear();
    s.acc_e.resize(m.p.len(), 0.0);
    s.last_e.clear();
    s.last_e.resize(ne, 0.0);
    // The all-zero labelling.
    let mut score: f64 = (0..nc).map(|k| m.u[m.lo[k]]).sum::<f64>()
        + m.edges.iter().map(|&(_, _, _, off)| m.p[off]).sum::<f64>();
    let mut reference = score;
    let mut total = 0.0f64;
    loop {
        // Visit: Z = exp(reference) · total.
        if score > reference + RESCALE_NATS {
            let f = (reference - score).exp();
            total *= f;
            for v in s.acc_n.iter_mut().chain(s.last_n.iter_mut()) {
                *v *= f;
            }
            for v in s.acc_e.iter_mut().chain(s.last_e.iter_mut()) {
                *v *= f;
            }
            reference = score;
        }
        total += (score - reference).exp();
        // Knuth's Algorithm H: the digit that moves next.
        let j = s.focus[0];
        s.focus[0] = 0;
        if j == n {
            break;
        }
        let k = s.radix[j];
        let old = s.a[k];
        let new = if s.up[j] { old + 1 } else { old - 1 };
        // Credit the mass gathered since node k (and its edges) last changed.
        s.acc_n[m.lo[k] + old] += total - s.last_n[k];
        s.last_n[k] = total;
        let mut delta = m.u[m.lo[k] + new] - m.u[m.lo[k] + old];
        for &(le, o, first) in &m.adj[m.adj_off[k]..m.adj_off[k + 1]] {
            let off = m.edges[le].3;
            let ao = s.a[o];
            let i_old = m.pair_index(k, o, first, old, ao);
            let i_new = m.pair_index(k, o, first, new, ao);
            s.acc_e[off + i_old] += total - s.last_e[le];
            s.last_e[le] = total;
            delta += m.p[off + i_new] - m.p[off + i_old];
        }
        score += delta;
        s.a[k] = new;
        if new == 0 || new == m.l[k] - 1 {
            s.up[j] = !s.up[j];
            s.focus[j] = s.focus[j + 1];
            s.focus[j + 1] = j + 1;
        }
    }
    // Credit the last stretch of every node and edge.
    for k in 0..nc {
        s.acc_n[m.lo[k] + s.a[k]] += total - s.last_n[k];
    }
    for (le, &(_, k, ko, off)) in m.edges.iter().enumerate() {
        s.acc_e[off + s.a[k] * m.l[ko] + s.a[ko]] += total - s.last_e[le];
    }
    acc.value -= reference + total.ln();
    let inv = 1.0 / total;
    s.acc_n.iter_mut().for_each(|v| *v *= inv);
    s.acc_e.iter_mut().for_each(|v| *v *= inv);
    let m = &*m;
    let acc_e = &s.acc_e;
    m.add_statistics(
        mrf,
        nodes,
        x,
        &s.acc_n,
        |le, buf| {
            let (_, k, ko, off) = m.edges[le];
            buf.clear();
            buf.extend_from_slice(&acc_e[off..off + m.l[k] * m.l[ko]]);
        },
        &mut s.pair,
        acc,
    );
}

/// A component by naive mean field (module docs): adds `score_C(x) − log Z_MF` and
/// `s_C(x) − E_q[s_C]` to `acc` (without `x`: `−log Z_MF`, `−E_q[s_C]`).
fn mean_field_component(
    mrf: &StepMrf,
    w: &[f64],
    nodes: &[u32],
    x: Option<&[u32]>,
    p: &LikelihoodParams,
    acc: &mut Acc,
    s: &mut Scratch,
) {
    let m = &mut s.local;
    m.fill(mrf, w, nodes);
    let nc = nodes.len();
    let q = &mut s.q;
    q.clear();
    q.extend_from_slice(&m.u);
    for k in 0..nc {
        softmax_in_place(&mut q[m.lo[k]..m.lo[k + 1]]);
    }
    let damping = p.mean_field_damping;
    for _ in 0..p.mean_field_iterations {
        let mut change = 0.0f64;
        for k in 0..nc {
            let l = m.l[k];
            s.c.resize(l, 0.0);
            let c = &mut s.c[..l];
            // The field u_k(a) + Σ_e Σ_b q_o(b) p_e(a, b).
            c.copy_from_slice(&m.u[m.lo[k]..m.lo[k + 1]]);
            for &(le, o, first) in &m.adj[m.adj_off[k]..m.adj_off[k + 1]] {
                let off = m.edges[le].3;
                let lo = m.l[o];
                let qo = &q[m.lo[o]..m.lo[o + 1]];
                let table = &m.p[off..off + l * lo];
                if first {
                    for (a, ca) in c.iter_mut().enumerate() {
                        *ca += table[a * lo..(a + 1) * lo]
                            .iter()
                            .zip(qo)
                            .map(|(t, qb)| t * qb)
                            .sum::<f64>();
                    }
                } else {
                    for (b, qb) in qo.iter().enumerate() {
                        for (ca, t) in c.iter_mut().zip(&table[b * l..(b + 1) * l]) {
                            *ca += qb * t;
                        }
                    }
                }
            }
            softmax_in_place(c);
            for (qa, &ca) in q[m.lo[k]..m.lo[k + 1]].iter_mut().zip(c.iter()) {
                let next = (1.0 - damping) * ca + damping * *qa;
                change = change.max((next - *qa).abs());
                *qa = next;
            }
        }
        if change <= p.mean_field_tolerance {
            break;
        }
    }
    // log Z_MF = Σ_i Σ_a q u + Σ_e Σ_ab q_i q_j p_e + Σ_i H(q_i).
    let mut log_z = 0.0;
    for k in 0..nc {
        let (a, b) = (m.lo[k], m.lo[k + 1]);
        for (qa, ua) in q[a..b].iter().zip(&m.u[a..b]) {
            if *qa > 0.0 {
                log_z += qa * (ua - qa.ln());
            }
        }
    }
    for &(_, k, ko, off) in &m.edges {
        let qi = &q[m.lo[k]..m.lo[k + 1]];
        let qj = &q[m.lo[ko]..m.lo[ko + 1]];
        for (a, qa) in qi.iter().enumerate() {
            let row = &m.p[off + a * qj.len()..off + (a + 1) * qj.len()];
            log_z += qa * row.iter().zip(qj).map(|(t, qb)| t * qb).sum::<f64>();
        }
    }
    acc.value -= log_z;
    let m = &*m;
    let q = &s.q;
    m.add_statistics(
        mrf,
        nodes,
        x,
        q,
        |le, buf| {
            let (_, k, ko, _) = m.edges[le];
            let qi = &q[m.lo[k]..m.lo[k + 1]];
            let qj = &q[m.lo[ko]..m.lo[ko + 1]];
            buf.clear();
            for qa in qi {
                buf.extend(qj.iter().map(|qb| qa * qb));
            }
        },
        &mut s.pair,
        acc,
    );
}

/// [`StepMrf::unary_scores`] with the Q-feature dot products on four accumulators: one
/// chain of dependent additions per label would bound the whole evaluation by the adder's
/// latency (this is the bulk of a pseudo-likelihood evaluation, `Σ_i L_i · d` products).
fn unary_scores(mrf: &StepMrf, w: &[f64], i: usize, out: &mut [f64]) {
    let d = mrf.dim();
    let off = mrf.theta_offset(i);
    let th = &w[off..off + d];
    for (a, o) in out.iter_mut().enumerate() {
        *o = dot(mrf.features(i, a), th);
    }
    for (p, values) in mrf.unary_terms(i) {
        let wp = w[p];
        for (o, v) in out.iter_mut().zip(values) {
            *o += wp * v;
        }
    }
}

/// `x·y` (equal lengths) on four independent accumulators.
#[inline]
fn dot(x: &[f64], y: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (xc, xr) = x.split_at(x.len() / 4 * 4);
    let (yc, yr) = y.split_at(xc.len());
    for (a, b) in xc.chunks_exact(4).zip(yc.chunks_exact(4)) {
        acc[0] += a[0] * b[0];
        acc[1] += a[1] * b[1];
        acc[2] += a[2] * b[2];
        acc[3] += a[3] * b[3];
    }
    let mut s = (acc[0] + acc[2]) + (acc[1] + acc[3]);
    for (a, b) in xr.iter().zip(yr) {
        s += a * b;
    }
    s
}

/// `log Σ_a exp c(a)`.
fn log_sum_exp(c: &[f64]) -> f64 {
    let m = c.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    m + c.iter().map(|v| (v - m).exp()).sum::<f64>().ln()
}

/// `c ← softmax(c)`.
fn softmax_in_place(c: &mut [f64]) {
    let m = c.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut z = 0.0;
    for v in c.iter_mut() {
        *v = (*v - m).exp();
        z += *v;
    }
    let inv = 1.0 / z;
    c.iter_mut().for_each(|v| *v *= inv);
}
