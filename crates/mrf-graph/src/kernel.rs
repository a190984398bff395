//! State–action kernels `K((s_i, a_i), (s_j, a_j)) = w(s_i, s_j) · sim(a_i, a_j)` and the sparse
//! Gram matrix `K_π` of a policy (paper Eq. 2, docs/design.md §3).

use rayon::prelude::*;

use crate::{Graph, GraphError, Knn, KnnMode, Metric, Points, WeightFn, knn_brute_force};

/// A similarity between two actions, in `[0, 1]` for the implementations here, with
/// `sim(a, a) = 1` (except [`Quadratic::raw`], see there) and `sim(a, b) = sim(b, a)`.
pub trait ActionSimilarity {
    /// The action type compared.
    type Action;

    /// The similarity of `a` and `b`.
    fn similarity(&self, a: &Self::Action, b: &Self::Action) -> f64;

    /// Why `action` cannot be compared (an index out of range, a wrong length, a NaN), if so.
    /// [`policy_gram`] checks every action with it before any similarity is computed.
    fn check_action(&self, action: &Self::Action) -> Result<(), String> {
        let _ = action;
        Ok(())
    }
}

/// `sim(a, b) = 1` iff `a = b`, else 0 (discrete actions, e.g. labels).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Potts;

impl ActionSimilarity for Potts {
    type Action = u32;

    #[inline]
    fn similarity(&self, a: &u32, b: &u32) -> f64 {
        f64::from(u8::from(a == b))
    }
}

/// `sim(a, b) = 1` iff `|a − b| ≤ δ`, else 0 (scalar actions; the cart-pole kernel uses δ = 5 N).
///
/// Not a metric similarity: `1 − sim` breaks the triangle inequality (δ = 5: 0, 4, 8), see
/// docs/design.md §3.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Threshold {
    delta: f64,
}

impl Threshold {
    /// The threshold δ, which must be finite and non-negative.
    pub fn new(delta: f64) -> Result<Threshold, GraphError> {
        if !(delta.is_finite() && delta >= 0.0) {
            return Err(GraphError::InvalidParameter {
                name: "delta",
                reason: format!("must be finite and non-negative, got {delta}"),
            });
        }
        Ok(Threshold { delta })
    }

    /// δ.
    pub fn delta(&self) -> f64 {
        self.delta
    }
}

impl ActionSimilarity for Threshold {
    type Action = f64;

    #[inline]
    fn similarity(&self, a: &f64, b: &f64) -> f64 {
        f64::from(u8::from((a - b).abs() <= self.delta))
    }

    fn check_action(&self, action: &f64) -> Result<(), String> {
        check_finite_scalar(*action)
    }
}

fn check_finite_scalar(a: f64) -> Result<(), String> {
    if a.is_finite() {
        Ok(())
    } else {
        Err(format!("action {a} is not finite"))
    }
}

/// `sim(a, b) = exp(−(a − b)² / 2σ²)` on scalar actions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gaussian {
    sigma: f64,
}

impl Gaussian {
    /// The bandwidth σ, which must be finite and positive.
    pub fn new(sigma: f64) -> Result<Gaussian, GraphError> {
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(GraphError::InvalidParameter {
                name: "sigma",
                reason: format!("must be finite and positive, got {sigma}"),
            });
        }
        Ok(Gaussian { sigma })
    }

    /// σ.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }
}

impl ActionSimilarity for Gaussian {
    type Action = f64;

    #[inline]
    fn similarity(&self, a: &f64, b: &f64) -> f64 {
        let d = a - b;
        (-(d * d) / (2.0 * self.sigma * self.sigma)).exp()
    }

    fn check_action(&self, action: &f64) -> Result<(), String> {
        check_finite_scalar(*action)
    }
}

/// The quadratic (degree-2 polynomial) kernel on feature vectors of a fixed dimension, the kernel
/// of the grasp reward R1 (docs/design.md §5), whose primal features are the monomials of degree ≤ 2.
///
/// [`Quadratic::raw`] is `k(a, b) = (1 + a·b)²`, whose diagonal is `(1 + ‖a‖²)²`, not 1.
/// [`Quadratic::normalized`] is `k(a, b) / sqrt(k(a, a) k(b, b))`, the cosine of the two feature
/// maps, with diagonal 1 and values in `[0, 1]` (since `k ≥ 0`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Quadratic {
    dim: usize,
    normalized: bool,
}

impl Quadratic {
    /// `(1 + a·b)²` on vectors of length `dim ≥ 1`.
    pub fn raw(dim: usize) -> Result<Quadratic, GraphError> {
        Quadratic::with(dim, false)
    }

    /// `(1 + a·b)² / ((1 + a·a)(1 + b·b))` on vectors of length `dim ≥ 1`.
    pub fn normalized(dim: usize) -> Result<Quadratic, GraphError> {
        Quadratic::with(dim, true)
    }

    fn with(dim: usize, normalized: bool) -> Result<Quadratic, GraphError> {
        if dim == 0 {
            return Err(GraphError::InvalidParameter {
                name: "dim",
                reason: "feature vectors need at least one entry".into(),
            });
        }
        Ok(Quadratic { dim, normalized })
    }

    /// The feature dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Whether the kernel is normalised to a unit diagonal.
    pub fn is_normalized(&self) -> bool {
        self.normalized
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl ActionSimilarity for Quadratic {
    type Action = Vec<f64>;

    #[inline]
    fn similarity(&self, a: &Vec<f64>, b: &Vec<f64>) -> f64 {
        let k = (1.0 + dot(a, b)).powi(2);
        if self.normalized {
            // sqrt((1 + a·a)² (1 + b·b)²) = (1 + a·a)(1 + b·b), both ≥ 1.
            k / ((1.0 + dot(a, a)) * (1.0 + dot(b, b)))
        } else {
            k
        }
    }

    fn check_action(&self, action: &Vec<f64>) -> Result<(), String> {
        if action.len() != self.dim {
            return Err(format!(
                "feature vector of length {}, expected {}",
                action.len(),
                self.dim
            ));
        }
        match action.iter().position(|x| !x.is_finite()) {
            Some(p) => Err(format!("feature {p} is not finite ({})", action[p])),
            None => Ok(()),
        }
    }
}

/// `sim(a, b) = 1 − hamming(a, b) / bits` on bit vectors of `bits ≤ 64` bits stored in a `u64`
/// (bit `t` is feature `t`), the kernel of the grasp reward R2's 30 collision features.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HammingSimilarity {
    bits: u32,
}

impl HammingSimilarity {
    /// Bit vectors of length `1 ≤ bits ≤ 64`.
    pub fn new(bits: u32) -> Result<HammingSimilarity, GraphError> {
        if !(1..=64).contains(&bits) {
            return Err(GraphError::InvalidParameter {
                name: "bits",
                reason: format!("bit vectors of 1..=64 bits fit a u64, got {bits}"),
            });
        }
        Ok(HammingSimilarity { bits })
    }

    /// The vector length.
    pub fn bits(&self) -> u32 {
        self.bits
    }
}

impl ActionSimilarity for HammingSimilarity {
    type Action = u64;

    #[inline]
    fn similarity(&self, a: &u64, b: &u64) -> f64 {
        1.0 - f64::from((a ^ b).count_ones()) / f64::from(self.bits)
    }

    fn check_action(&self, action: &u64) -> Result<(), String> {
        if self.bits < 64 && action >> self.bits != 0 {
            return Err(format!(
                "bit vector {action:#x} has bits set beyond its length {}",
                self.bits
            ));
        }
        Ok(())
    }
}

/// k-NN similarity over a discrete action set: actions are indices into the set, and
/// `sim(a, b) = 1` iff `a = b`, `b ∈ kNN(a)` or `a ∈ kNN(b)` (the kNN lists symmetrised, as in a
/// symmetric k-NN graph, so that `sim` is symmetric), else 0.
///
/// The grasp MDP uses k = 2 over hand orientations under an angular metric (docs/design.md §5).
#[derive(Debug, Clone, PartialEq)]
pub struct KnnActions {
    neighbors: Graph,
}

impl KnnActions {
    /// From the neighbour lists of the action set.
    pub fn new(knn: &Knn) -> Result<KnnActions, GraphError> {
        Ok(KnnActions {
            neighbors: knn.to_graph(KnnMode::Symmetric, WeightFn::Unit)?,
        })
    }

    /// From the actions as points under `metric` (exact k-NN by brute force; action sets are
    /// small). Errors as [`knn_brute_force`].
    pub fn from_points<M>(
        actions: Points<'_>,
        k: usize,
        metric: &M,
    ) -> Result<KnnActions, GraphError>
    where
        M: Metric + Sync + ?Sized,
    {
        KnnActions::new(&knn_brute_force(actions, k, metric)?)
    }

    /// The number of actions in the set.
    pub fn num_actions(&self) -> usize {
        self.neighbors.num_nodes()
    }

    /// The symmetrised neighbourhood graph of the action set.
    pub fn graph(&self) -> &Graph {
        &self.neighbors
    }
}

impl ActionSimilarity for KnnActions {
    type Action = u32;

    #[inline]
    fn similarity(&self, a: &u32, b: &u32) -> f64 {
        let near = a == b || self.neighbors.weight(*a as usize, *b as usize).is_some();
        f64::from(u8::from(near))
    }

    fn check_action(&self, action: &u32) -> Result<(), String> {
        if *action as usize >= self.num_actions() {
            return Err(format!(
                "action index {action} out of range for {} actions",
                self.num_actions()
            ));
        }
        Ok(())
    }
}

/// The state–action kernel `K((s_i, a), (s_j, b)) = w(s_i, s_j) · sim(a, b)` over the states of a
/// graph, where `w(s_i, s_j)` is the edge weight (0 for non-adjacent states) and `w(s, s) = 1`: a
/// state is similar to itself, so the kernel has the diagonal `K((s, a), (s, a)) = sim(a, a)`
/// although the graph has no self loops.
#[derive(Debug, Clone, PartialEq)]
pub struct StateActionKernel<S> {
    graph: Graph,
    similarity: S,
}

impl<S: ActionSimilarity> StateActionKernel<S> {
    /// The kernel of a state graph and an action similarity.
    pub fn new(graph: Graph, similarity: S) -> StateActionKernel<S> {
        StateActionKernel { graph, similarity }
    }

    /// The state graph.
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// The action similarity.
    pub fn similarity(&self) -> &S {
        &self.similarity
    }

    /// `w(s_i, s_j)`: 1 on the diagonal, the edge weight between neighbours, 0 otherwise
    /// (including states outside the graph).
    pub fn state_weight(&self, i: usize, j: usize) -> f64 {
        if i == j {
            f64::from(u8::from(i < self.graph.num_nodes()))
        } else {
            self.graph.weight(i, j).unwrap_or(0.0)
        }
    }

    /// `K((s_i, a), (s_j, b)) = w(s_i, s_j) · sim(a, b)`.
    pub fn value(&self, i: usize, a: &S::Action, j: usize, b: &S::Action) -> f64 {
        let w = self.state_weight(i, j);
        if w == 0.0 {
            0.0
        } else {
            w * self.similarity.similarity(a, b)
        }
    }
}

/// A sparse symmetric `n × n` matrix in CSR form, with column indices sorted in each row and the
/// diagonal stored: the Gram matrix `K_π` of [`policy_gram`].
#[derive(Debug, Clone, PartialEq)]
pub struct SparseGram {
    offsets: Vec<usize>,
    cols: Vec<u32>,
    values: Vec<f64>,
}

/// Below this many rows a mat-vec is cheaper than dispatching it to threads.
const PAR_MIN_ROWS: usize = 1 << 14;

impl SparseGram {
    /// The number of rows (= columns = states).
    pub fn num_rows(&self) -> usize {
        self.offsets.len() - 1
    }

    /// The number of stored entries (the graph's `2m` plus `n` diagonal entries; entries whose
    /// similarity is 0 are stored too, so the structure does not depend on the policy).
    pub fn nnz(&self) -> usize {
        self.cols.len()
    }

    /// Row `i` as `(columns, values)`.
    ///
    /// # Panics
    /// If `i ≥ num_rows()`, like slice indexing.
    pub fn row(&self, i: usize) -> (&[u32], &[f64]) {
        let r = self.offsets[i]..self.offsets[i + 1];
        (&self.cols[r.clone()], &self.values[r])
    }

    /// Entry `(i, j)`; 0 where nothing is stored or out of range.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        if i >= self.num_rows() || j >= self.num_rows() {
            return 0.0;
        }
        let (cols, values) = self.row(i);
        cols.binary_search(&(j as u32)).map_or(0.0, |p| values[p])
    }

    /// The diagonal `K_π(i, i) = sim(a_i, a_i)`.
    pub fn diagonal(&self) -> Vec<f64> {
        (0..self.num_rows()).map(|i| self.get(i, i)).collect()
    }

    /// `out = K_π w`, i.e. `out_i = Σ_j K((s_i, a_i), (s_j, a_j)) w_j` (paper Eq. 2), without
    /// allocating. Each row is summed in column order, so the result does not depend on threads.
    pub fn apply_into(&self, w: &[f64], out: &mut [f64]) -> Result<(), GraphError> {
        let n = self.num_rows();
        if w.len() != n {
            return Err(GraphError::LengthMismatch {
                what: "entries of the vector multiplied by K_π",
                expected: n,
                got: w.len(),
            });
        }
        if out.len() != n {
            return Err(GraphError::LengthMismatch {
                what: "entries of the output of K_π w",
                expected: n,
                got: out.len(),
            });
        }
        let row_dot = |i: usize| {
            let (cols, values) = self.row(i);
            cols.iter()
                .zip(values)
                .fold(0.0, |s, (&j, &k)| s + k * w[j as usize])
        };
        if n >= PAR_MIN_ROWS {
            out.par_iter_mut()
                .enumerate()
                .for_each(|(i, o)| *o = row_dot(i));
        } else {
            for (i, o) in out.iter_mut().enumerate() {
                *o = row_dot(i);
            }
        }
        Ok(())
    }

    /// `K_π w` (paper Eq. 2); see [`SparseGram::apply_into`].
    pub fn apply(&self, w: &[f64]) -> Result<Vec<f64>, GraphError> {
        let mut out = vec![0.0; self.num_rows()];
        self.apply_into(w, &mut out)?;
        Ok(out)
    }

    /// `λᵀ K_π w = Σ_{i,j} λ_i K((s_i, a_i), (s_j, a_j)) w_j`, summed row by row in order.
    pub fn bilinear(&self, lambda: &[f64], w: &[f64]) -> Result<f64, GraphError> {
        if lambda.len() != self.num_rows() {
            return Err(GraphError::LengthMismatch {
                what: "entries of λ in λᵀ K_π w",
                expected: self.num_rows(),
                got: lambda.len(),
            });
        }
        let kw = self.apply(w)?;
        Ok(lambda.iter().zip(&kw).map(|(l, x)| l * x).sum())
    }

    /// The dense row-major `n × n` matrix (for small problems and tests).
    pub fn to_dense(&self) -> Vec<f64> {
        let n = self.num_rows();
        let mut dense = vec![0.0; n * n];
        for i in 0..n {
            let (cols, values) = self.row(i);
            for (&j, &k) in cols.iter().zip(values) {
                dense[i * n + j as usize] = k;
            }
        }
        dense
    }
}

/// The Gram matrix `K_π(i, j) = K((s_i, a_i), (s_j, a_j))` over the states of the kernel's graph,
/// for the action `a_i = actions[i]` that a policy picks in each state.
///
/// Row `i` holds the graph neighbours of `i` and `i` itself, with `K_π(i, j) = w_ij · sim(a_i, a_j)`
/// and `K_π(i, i) = sim(a_i, a_i)`. Errors: `actions.len() ≠ n`
/// ([`GraphError::LengthMismatch`]), or an action the similarity rejects
/// ([`GraphError::InvalidAction`], the first one).
pub fn policy_gram<S: ActionSimilarity>(
    kernel: &StateActionKernel<S>,
    actions: &[S::Action],
) -> Result<SparseGram, GraphError> {
    let graph = kernel.graph();
    let n = graph.num_nodes();
    if actions.len() != n {
        return Err(GraphError::LengthMismatch {
            what: "actions, one per state of the kernel's graph",
            expected: n,
            got: actions.len(),
        });
    }
    for (index, a) in actions.iter().enumerate() {
        kernel
            .similarity()
            .check_action(a)
            .map_err(|reason| GraphError::InvalidAction { index, reason })?;
    }
    let sim = kernel.similarity();
    let nnz = 2 * graph.num_edges() + n;
    let mut offsets = Vec::with_capacity(n + 1);
    let mut cols = Vec::with_capacity(nnz);
    let mut values = Vec::with_capacity(nnz);
    offsets.push(0);
    for i in 0..n {
        let (row, weights) = (graph.neighbors(i), graph.weights(i));
        let split = row.partition_point(|&j| (j as usize) < i);
        let mut push = |j: usize, w: f64| {
            cols.push(j as u32);
            values.push(w * sim.similarity(&actions[i], &actions[j]));
        };
        for t in 0..split {
            push(row[t] as usize, weights[t]);
        }
        push(i, 1.0);
        for t in split..row.len() {
            push(row[t] as usize, weights[t]);
        }
        offsets.push(cols.len());
    }
    Ok(SparseGram {
        offsets,
        cols,
        values,
    })
}
