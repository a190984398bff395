//! The Markov field policy of Eq. 2 at one step of a finite problem, in pairwise form
//! (paper §3.1–§3.2; docs/design.md §3, "Eq. 2 (forward RL)").
//!
//! At step t the sites are the `n` states `s_i` of the kernel's graph and the labels are the `L`
//! actions. With `π′ = π_{t+1}` fixed, its value on the successor states `V′ = K_{π′} w′`, the
//! multipliers `λ = λ_t` and the weights `w = w_t`, Eq. 2 reads
//!
//! ```text
//! log P(π_t | π_{t+1:H}) = (1/τ) [ Σ_i Q̂ᵗ(s_i, a_i) + λᵀ K_{π_t} w − γ λᵀ T̂_{π_t} V′ ] − log Z
//!                        = (1/τ) [ Σ_i u_i(a_i) + Σ_{(i,j) ∈ E} p_ij(a_i, a_j) ] − log Z,
//! u_i(a)     = Q̂ᵗ(s_i, a) + λ_i w_i K((s_i,a),(s_i,a)) − γ λ_i Σ_{s′} T̂(s_i,a,s′) V′(s′),
//! p_ij(a, b) = λ_i w_j K((s_i,a),(s_j,b)) + λ_j w_i K((s_j,b),(s_i,a)),
//! ```
//!
//! because `K((s_i,·),(s_j,·))` vanishes off the graph's edges and its diagonal. The bracket is
//! [`MrfPolicy::log_score`].
//!
//! # Choices
//!
//! - **Energy and temperature.** The model stores the energy `E(π_t) = −[Σ u_i + Σ p_ij]` with
//!   no temperature, exactly `−log_score` (no additive constant), and τ stays in the sampler:
//!   mrf-infer's Gibbs sampler draws from `P ∝ exp(−E/τ)`, which is Eq. 2. One model therefore
//!   serves every temperature of a cooling schedule and the τ-free MAP problem.
//! - **Pairwise tables.** Each edge gets its own `L × L` table
//!   ([`mrf_infer::PairwiseCost::PerEdge`]), which keeps the construction generic over the
//!   action similarity (Potts, threshold, k-NN actions): for Potts the table is
//!   `−(λ_i w_j + λ_j w_i) k_ij [a = b]`. Edges whose table is identically 0 (λ = 0, as in the
//!   values-only baseline) are left out, so such a model falls apart into independent sites.
//! - **MAP.** [`MrfPolicy::map`] runs α-expansion with [`NonSubmodular::Truncate`]: the
//!   pairwise coefficients `λ_i w_j + λ_j w_i` take either sign, and an expansion move is
//!   submodular only where the coefficient is ≥ 0 (for Potts; for non-metric similarities
//!   not even then, docs/design.md §3). Truncation (Rother et al. 2005) makes every move
//!   representable and a move is accepted only if the true energy does not rise, so the result
//!   is never worse than its start, but on non-submodular models it need not be optimal.
//! - **Sampling.** [`MrfPolicy::sample`] starts each chain from an independent draw of every
//!   site from its unary conditional `∝ exp(u_i(a)/τ)` (exact when the model has no edges),
//!   then runs the requested number of sequential Gibbs sweeps and returns the last state.

use mrf_graph::{ActionSimilarity, StateActionKernel, policy_gram};
use mrf_infer::{
    Edge, Expansion, GibbsParams, GibbsSampler, Label, MinimizeParams, NonSubmodular, PairwiseCost,
    PairwiseMrf, Solution, minimize,
};
use rand::{Rng, RngExt};
use rl_core::{EmpiricalTransitions, FiniteMdp};

use crate::error::SearchError;

const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<ActionTransitions>();
    send_sync::<MrfPolicy<'static, mrf_graph::Potts>>();
};

/// The estimated transitions `T̂(s, a, ·)` of every (state, action) pair of a finite problem,
/// over `num_next` successor states: a sparse row per pair, `(s, a)` at row `s·L + a`.
///
/// A row is a probability distribution, or empty where the pair was never observed: an empty
/// row means no bootstrap (the expected next value is 0), the convention of
/// [`rl_core::EmpiricalTransitions`].
#[derive(Debug, Clone, PartialEq)]
pub struct ActionTransitions {
    num_states: usize,
    num_actions: usize,
    num_next: usize,
    offsets: Vec<usize>,
    next: Vec<u32>,
    prob: Vec<f64>,
}

impl ActionTransitions {
    /// From weighted observations `(s, a, s′, weight)` (counts, typically): weights are summed
    /// per entry and each `(s, a)` row is normalised to sum to 1; rows without a positive
    /// weight stay empty (unobserved).
    ///
    /// Errors: an index out of range, a negative or non-finite weight, more than `u32::MAX`
    /// successor states.
    pub fn from_counts(
        num_states: usize,
        num_actions: usize,
        num_next: usize,
        counts: &[(usize, usize, usize, f64)],
    ) -> Result<ActionTransitions, SearchError> {
        if num_next > u32::MAX as usize {
            return Err(SearchError::param(
                "num_next",
                num_next,
                "successor indices must fit a u32",
            ));
        }
        let rows = num_states
            .checked_mul(num_actions)
            .ok_or_else(|| SearchError::param("num_states", num_states, "S · A overflows"))?;
        let mut fill = vec![0usize; rows + 1];
        for &(s, a, s_next, weight) in counts {
            if s >= num_states {
                return Err(SearchError::len(
                    "states (an observed state index is out of range)",
                    num_states,
                    s + 1,
                ));
            }
            if a >= num_actions {
                return Err(SearchError::len(
                    "actions (an observed action index is out of range)",
                    num_actions,
                    a + 1,
                ));
            }
            if s_next >= num_next {
                return Err(SearchError::len(
                    "successor states (an observed successor is out of range)",
                    num_next,
                    s_next + 1,
                ));
            }
            if !(weight.is_finite() && weight >= 0.0) {
                return Err(SearchError::NonFinite {
                    what: "transition count (finite and ≥ 0)",
                    at: format!("T̂({s}, {a}, {s_next})"),
                    value: weight,
                });
            }
            fill[s * num_actions + a + 1] += 1;
        }
        for r in 0..rows {
            fill[r + 1] += fill[r];
        }
        // Counting sort by row, then sort each row by successor and merge duplicates.
        let mut cursor = fill.clone();
        let mut entries = vec![(0u32, 0.0f64); counts.len()];
        for &(s, a, s_next, weight) in counts {
            let r = s * num_actions + a;
            entries[cursor[r]] = (s_next as u32, weight);
            cursor[r] += 1;
        }
        let mut offsets = Vec::with_capacity(rows + 1);
        let mut next = Vec::with_capacity(counts.len());
        let mut prob = Vec::with_capacity(counts.len());
        offsets.push(0);
        for r in 0..rows {
            let row = &mut entries[fill[r]..fill[r + 1]];
            row.sort_unstable_by_key(|e| e.0);
            let start = next.len();
            for &(j, weight) in row.iter() {
                if weight == 0.0 {
                    continue;
                }
                if next.len() > start && next[next.len() - 1] == j {
                    *prob.last_mut().expect("an entry was pushed") += weight;
                } else {
                    next.push(j);
                    prob.push(weight);
                }
            }
            let total: f64 = prob[start..].iter().sum();
            prob[start..].iter_mut().for_each(|p| *p /= total);
            offsets.push(next.len());
        }
        Ok(ActionTransitions {
            num_states,
            num_actions,
            num_next,
            offsets,
            next,
            prob,
        })
    }

    /// The exact transitions of a finite MDP (successors are the MDP's own states).
    pub fn from_mdp(mdp: &FiniteMdp) -> ActionTransitions {
        let (offsets, next, prob) = mdp.transitions_csr();
        ActionTransitions {
            num_states: mdp.num_states(),
            num_actions: mdp.num_actions(),
            num_next: mdp.num_states(),
            offsets: offsets.to_vec(),
            next: next.to_vec(),
            prob: prob.to_vec(),
        }
    }

    /// Number of states (rows per action).
    pub fn num_states(&self) -> usize {
        self.num_states
    }

    /// Number of actions.
    pub fn num_actions(&self) -> usize {
        self.num_actions
    }

    /// Number of successor states (columns).
    pub fn num_next(&self) -> usize {
        self.num_next
    }

    /// Row `(s, a)`: successors and probabilities (empty if unobserved).
    ///
    /// # Panics
    /// If `s` or `a` is out of range, like slice indexing.
    pub fn row(&self, s: usize, a: usize) -> (&[u32], &[f64]) {
        let r = s * self.num_actions + a;
        let range = self.offsets[r]..self.offsets[r + 1];
        (&self.next[range.clone()], &self.prob[range])
    }

    /// Whether `(s, a)` has an observed successor.
    pub fn is_observed(&self, s: usize, a: usize) -> bool {
        let r = s * self.num_actions + a;
        self.offsets[r + 1] > self.offsets[r]
    }

    /// `Σ_{s′} T̂(s, a, s′) v(s′)` (0 for an unobserved pair); `v` has `num_next` entries.
    ///
    /// # Panics
    /// If an index is out of range.
    pub fn expected(&self, s: usize, a: usize, v: &[f64]) -> f64 {
        let (next, prob) = self.row(s, a);
        next.iter()
            .zip(prob)
            .fold(0.0, |acc, (&j, &p)| acc + p * v[j as usize])
    }

    /// `T̂_π`: row `s` is `T̂(s, π(s), ·)`, as rl-core's matrix (for Bellman errors). Errors: an
    /// action list of the wrong length or an action out of range.
    pub fn policy_rows(&self, actions: &[Label]) -> Result<EmpiricalTransitions, SearchError> {
        check_actions(actions, self.num_states, self.num_actions)?;
        let mut triplets = Vec::new();
        for (s, &a) in actions.iter().enumerate() {
            let (next, prob) = self.row(s, a as usize);
            triplets.extend(next.iter().zip(prob).map(|(&j, &p)| (s, j as usize, p)));
        }
        Ok(EmpiricalTransitions::from_triplets(
            self.num_states,
            self.num_next,
            &triplets,
        )?)
    }
}

fn check_actions(actions: &[Label], n: usize, labels: usize) -> Result<(), SearchError> {
    if actions.len() != n {
        return Err(SearchError::len("actions, one per state", n, actions.len()));
    }
    if let Some(s) = actions.iter().position(|&a| a as usize >= labels) {
        return Err(SearchError::param(
            "actions",
            format!("action {} at state {s}", actions[s]),
            "an action index is out of range",
        ));
    }
    Ok(())
}

fn check_finite_slice(what: &'static str, values: &[f64]) -> Result<(), SearchError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(SearchError::NonFinite {
            what,
            at: format!("entry {i}"),
            value: values[i],
        }),
        None => Ok(()),
    }
}

/// What Eq. 2 at step t is built from (shapes: `n` states of the kernel's graph, `L` actions,
/// `n′` successor states).
#[derive(Debug, Clone, Copy)]
pub struct MrfPolicyInputs<'a> {
    /// `Q̂ᵗ(s, a)`, row-major `n × L`.
    pub q: &'a [f64],
    /// `λ_t`, one per state.
    pub lambda: &'a [f64],
    /// `w_t`, one per state.
    pub w: &'a [f64],
    /// `V′ = K_{π_{t+1}} w_{t+1}` on the `n′` successor states (all zeros at the last step,
    /// where `w_H = 0`).
    pub next_values: &'a [f64],
    /// `T̂(s, a, ·)` over the `n′` successors.
    pub transitions: &'a ActionTransitions,
    /// The discount γ ∈ [0, 1].
    pub gamma: f64,
}

/// The pairwise MRF of Eq. 2 at one step (module docs): sampled with Gibbs, maximised with
/// α-expansion, and scored directly in matrix form for checks.
#[derive(Debug, Clone)]
pub struct MrfPolicy<'a, S: ActionSimilarity> {
    kernel: &'a StateActionKernel<S>,
    actions: &'a [S::Action],
    inputs: MrfPolicyInputs<'a>,
    mrf: PairwiseMrf,
}

impl<'a, S> MrfPolicy<'a, S>
where
    S: ActionSimilarity,
    S::Action: Clone,
{
    /// Builds the model for the kernel `K((s_i,a),(s_j,b))` over the kernel graph's states,
    /// with label `a` standing for the action `actions[a]`.
    ///
    /// Errors: no actions; shapes that disagree with `n = kernel.graph().num_nodes()`, `L =
    /// actions.len()` and `n′ = next_values.len()`; non-finite inputs; γ outside [0, 1]; an
    /// action the similarity rejects.
    pub fn new(
        kernel: &'a StateActionKernel<S>,
        actions: &'a [S::Action],
        inputs: MrfPolicyInputs<'a>,
    ) -> Result<Self, SearchError> {
        let graph = kernel.graph();
        let n = graph.num_nodes();
        let labels = actions.len();
        if labels == 0 || labels > u32::MAX as usize {
            return Err(SearchError::param(
                "actions",
                labels,
                "need between 1 and u32::MAX actions",
            ));
        }
        for (i, a) in actions.iter().enumerate() {
            kernel.similarity().check_action(a).map_err(|_| {
                SearchError::param("actions", i, "the similarity rejects this action")
            })?;
        }
        let MrfPolicyInputs {
            q,
            lambda,
            w,
            next_values,
            transitions,
            gamma,
        } = inputs;
        if q.len() != n * labels {
            return Err(SearchError::len(
                "entries of Q̂ᵗ (states × actions)",
                n * labels,
                q.len(),
            ));
        }
        if lambda.len() != n {
            return Err(SearchError::len(
                "entries of λ_t (one per state)",
                n,
                lambda.len(),
            ));
        }
        if w.len() != n {
            return Err(SearchError::len(
                "entries of w_t (one per state)",
                n,
                w.len(),
            ));
        }
        if transitions.num_states() != n {
            return Err(SearchError::len("states of T̂", n, transitions.num_states()));
        }
        if transitions.num_actions() != labels {
            return Err(SearchError::len(
                "actions of T̂",
                labels,
                transitions.num_actions(),
            ));
        }
        if transitions.num_next() != next_values.len() {
            return Err(SearchError::len(
                "entries of V′ (one per successor state of T̂)",
                transitions.num_next(),
                next_values.len(),
            ));
        }
        if !(0.0..=1.0).contains(&gamma) {
            return Err(SearchError::param("gamma", gamma, "must lie in [0, 1]"));
        }
        check_finite_slice("Q̂ᵗ", q)?;
        check_finite_slice("λ_t", lambda)?;
        check_finite_slice("w_t", w)?;
        check_finite_slice("V′", next_values)?;

        let sim = kernel.similarity();
        // Energies are −u_i(a): Q̂ + λ_i w_i K_ii − γ λ_i (T̂ V′).
        let mut unary = Vec::with_capacity(n * labels);
        for i in 0..n {
            for (a, action) in actions.iter().enumerate() {
                let mut u = q[i * labels + a];
                if lambda[i] != 0.0 {
                    u += lambda[i] * w[i] * sim.similarity(action, action);
                    u -= gamma * lambda[i] * transitions.expected(i, a, next_values);
                }
                unary.push(-u);
            }
        }
        let mut edges = Vec::with_capacity(graph.num_edges());
        let mut offsets = Vec::with_capacity(graph.num_edges() + 1);
        let mut values = Vec::with_capacity(graph.num_edges() * labels * labels);
        offsets.push(0);
        for (i, j, k_ij) in graph.edges() {
            let (i, j) = (i as usize, j as usize);
            let coefficient = lambda[i] * w[j];
            let transposed = lambda[j] * w[i];
            if (coefficient == 0.0 && transposed == 0.0) || k_ij == 0.0 {
                continue;
            }
            let start = values.len();
            for a in actions {
                for b in actions {
                    // K((s_i,a),(s_j,b)) = k_ij sim(a, b) and K((s_j,b),(s_i,a)) = k_ji sim(b, a).
                    let p = coefficient * k_ij * sim.similarity(a, b)
                        + transposed * kernel.state_weight(j, i) * sim.similarity(b, a);
                    values.push(-p);
                }
            }
            if values[start..].iter().all(|&v| v == 0.0) {
                values.truncate(start);
                continue;
            }
            edges.push(Edge::new(i as u32, j as u32, 1.0));
            offsets.push(values.len());
        }
        let mrf = PairwiseMrf::uniform(
            n,
            labels as u32,
            unary,
            edges,
            PairwiseCost::PerEdge { offsets, values },
        )?;
        Ok(MrfPolicy {
            kernel,
            actions,
            inputs,
            mrf,
        })
    }

    /// The model, energy `E = −log_score` (module docs).
    pub fn mrf(&self) -> &PairwiseMrf {
        &self.mrf
    }

    /// `E(actions) = −[Σ u_i + Σ p_ij]`, mrf-infer's energy of the labelling.
    pub fn energy(&self, actions: &[Label]) -> Result<f64, SearchError> {
        Ok(self.mrf.energy(actions)?)
    }

    /// The exponent of Eq. 2 computed directly in matrix form, without the pairwise
    /// decomposition: `Σ_i Q̂ᵗ(s_i, a_i) + λᵀ K_π w − γ λᵀ T̂_π V′`, with `K_π` from
    /// [`mrf_graph::policy_gram`] and `T̂_π` from [`ActionTransitions::policy_rows`].
    pub fn log_score(&self, actions: &[Label]) -> Result<f64, SearchError> {
        let n = self.kernel.graph().num_nodes();
        let labels = self.actions.len();
        check_actions(actions, n, labels)?;
        let inputs = &self.inputs;
        let q: f64 = actions
            .iter()
            .enumerate()
            .map(|(i, &a)| inputs.q[i * labels + a as usize])
            .sum();
        let chosen: Vec<S::Action> = actions
            .iter()
            .map(|&a| self.actions[a as usize].clone())
            .collect();
        let gram = policy_gram(self.kernel, &chosen)?;
        let smooth = gram.bilinear(inputs.lambda, inputs.w)?;
        let boot = inputs
            .transitions
            .policy_rows(actions)?
            .apply(inputs.next_values)?;
        let coupled: f64 = inputs.lambda.iter().zip(&boot).map(|(l, b)| l * b).sum();
        Ok(q + smooth - inputs.gamma * coupled)
    }

    /// The action of every site maximising its unary term alone (the λ = 0 MAP; lowest index
    /// among ties).
    pub fn unary_argmax(&self) -> Vec<Label> {
        (0..self.mrf.num_sites())
            .map(|p| {
                let u = self.mrf.unary(p);
                let mut best = 0;
                for (a, &e) in u.iter().enumerate().skip(1) {
                    if e < u[best] {
                        best = a;
                    }
                }
                best as Label
            })
            .collect()
    }

    /// A draw from Eq. 2 at temperature τ: every site drawn independently from its unary
    /// conditional `∝ exp(u_i(a)/τ)`, then `sweeps` sequential Gibbs sweeps (mrf-infer's
    /// sampler); the chain's last state. Errors: τ not finite and > 0.
    pub fn sample<R: Rng + ?Sized>(
        &self,
        tau: f64,
        sweeps: usize,
        rng: &mut R,
    ) -> Result<Vec<Label>, SearchError> {
        if !(tau.is_finite() && tau > 0.0) {
            return Err(SearchError::param("tau", tau, "must be finite and > 0"));
        }
        let mut weights = Vec::with_capacity(self.mrf.max_labels());
        let start: Vec<Label> = (0..self.mrf.num_sites())
            .map(|p| {
                let u = self.mrf.unary(p);
                let min = u.iter().copied().fold(f64::INFINITY, f64::min);
                weights.clear();
                weights.extend(u.iter().map(|&e| (-(e - min) / tau).exp()));
                let target = rng.random::<f64>() * weights.iter().sum::<f64>();
                let mut cum = 0.0;
                for (a, &wa) in weights.iter().enumerate() {
                    cum += wa;
                    if target < cum {
                        return a as Label;
                    }
                }
                weights.iter().rposition(|&wa| wa > 0.0).unwrap_or(0) as Label
            })
            .collect();
        if sweeps == 0 || self.mrf.edges().is_empty() {
            return Ok(start);
        }
        let params = GibbsParams::default()
            .tau(tau)
            .burn_in(0)
            .sweeps(sweeps)
            .thinning(sweeps)
            .store_samples(false)
            .check()?;
        let samples = GibbsSampler::new(&self.mrf, params).sample(Some(&start), rng)?;
        Ok(samples.last)
    }

    /// The most probable policy by α-expansion (non-submodular moves truncated, module docs)
    /// from `init`, or from [`MrfPolicy::unary_argmax`] if `None`. The returned energy is
    /// never above the start's.
    pub fn map(&self, init: Option<&[Label]>) -> Result<Solution, SearchError> {
        let start = match init {
            Some(x) => x.to_vec(),
            None => self.unary_argmax(),
        };
        let params = MinimizeParams::default().check()?;
        let mut step = Expansion::new(NonSubmodular::Truncate);
        Ok(minimize(
            &self.mrf,
            &mut step,
            Some(&start),
            &params,
            &mut (),
        )?)
    }
}
