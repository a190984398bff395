//! Layered finite-horizon MDPs: the common ground of AL-MRF (Eq. 3), Algorithm 2 and the
//! baselines.
//!
//! A [`LayeredMdp`] has one [`Layer`] per decision step `t = 0..H`. Layer `t` has its own
//! states (indices `0..n_t`), each with its own number of actions ("labels", since a policy at
//! step `t` is a labelling of the layer's states), a reward feature vector `φ(s, a) ∈ R^d` per
//! state–action pair (the reward is `R_θ(s, a) = θ·φ(s, a)`, paper §4), sparse transitions to
//! the states of layer `t + 1`, and a state graph whose weights are the state kernel
//! `k(s_i, s_j)` of the paper's K. Probability mass that a transition does not send to the next
//! layer ends the episode (the grasp's restart and close, the last layer): the value of an ended
//! episode is 0.
//!
//! The kernel over state–action pairs is `K((s_i, a), (s_j, b)) = k(s_i, s_j)·κ(a, b)` with
//! `k(s, s) = 1` and, by default, Potts action similarity `κ(a, b) = [a = b]`: the paper's grasp
//! kernels (k-NN over points, and over orientations through the product graph of the next
//! layer) and the gridworld's 4-neighbour graph. Both parts are pluggable: `k` is the layer
//! graph's weights, `κ` any symmetric table ([`Layer::with_action_kernel`]).
//!
//! Why layers rather than one [`rl_core::FiniteMdp`]: the grasp MDP's steps have unrelated state
//! and action sets (one start state with `P + 1` actions, `P` points with `O + 1`, `P·O` pairs
//! with 2); padding them to one action count would multiply the work by `P`. A stationary MDP
//! unrolls into layers with [`LayeredMdp::from_finite_mdp`].
//!
//! A non-stationary deterministic policy is a `Vec<Vec<u32>>` (layer, state) → label. An expert
//! labelling may leave states unlabelled: [`ExpertLabels`].

use mrf_graph::Graph;
use rl_core::FiniteMdp;

use crate::error::{ApprenticeError, Result};

/// A non-stationary deterministic policy: `policy[t][s]` is the action at state `s` of layer `t`.
pub type Policy = Vec<Vec<u32>>;

/// One number per state–action row of each layer (`values[t][row]`): rewards, Q-values.
pub type RowValues = Vec<Vec<f64>>;

/// One decision step of a [`LayeredMdp`] (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    /// Start of each state's rows; `n_states + 1` entries. Row `label_offsets[s] + a` is the
    /// pair `(s, a)`.
    label_offsets: Vec<usize>,
    /// `rows × dim` reward features, row-major.
    features: Vec<f64>,
    /// Start of each row's successors; `rows + 1` entries.
    succ_offsets: Vec<usize>,
    /// Successor states (in the next layer).
    succ_state: Vec<u32>,
    /// Successor probabilities.
    succ_prob: Vec<f64>,
    /// The state kernel `k(s_i, s_j)`, `i ≠ j`.
    graph: Graph,
    /// The action similarity `κ(a, b)` as an `L × L` table (`None`: Potts, `[a = b]`).
    action_kernel: Option<(usize, Vec<f64>)>,
}

impl Layer {
    /// A layer with `labels[s]` actions at state `s`, `dim`-dimensional reward features
    /// (`features`, one row of `dim` per `(s, a)` in state-major order), the successors of each
    /// `(s, a)` row as `(next state, probability)`, and the state graph. Checked here: shapes,
    /// finiteness, probabilities in `[0, 1]` summing to at most 1, at least one label per state,
    /// the graph's size. The successor indices are checked against the next layer by
    /// [`LayeredMdp::new`].
    pub fn new(
        labels: &[u32],
        dim: usize,
        features: Vec<f64>,
        successors: Vec<Vec<(u32, f64)>>,
        graph: Graph,
    ) -> Result<Layer> {
        let n = labels.len();
        let mut label_offsets = Vec::with_capacity(n + 1);
        label_offsets.push(0usize);
        for (s, &l) in labels.iter().enumerate() {
            if l == 0 {
                return Err(ApprenticeError::param(
                    "labels",
                    0,
                    format!("state {s} has no action"),
                ));
            }
            let last = *label_offsets.last().unwrap_or(&0);
            label_offsets.push(last + l as usize);
        }
        let rows = *label_offsets.last().unwrap_or(&0);
        if features.len() != rows * dim {
            return Err(ApprenticeError::len(
                format!("reward features ({rows} state–action rows × {dim})"),
                rows * dim,
                features.len(),
            ));
        }
        if let Some(k) = features.iter().position(|v| !v.is_finite()) {
            return Err(ApprenticeError::NonFinite {
                what: "reward feature",
                at: format!("row {}, entry {}", k / dim.max(1), k % dim.max(1)),
                value: features[k],
            });
        }
        if successors.len() != rows {
            return Err(ApprenticeError::len(
                "successor lists (one per state–action row)",
                rows,
                successors.len(),
            ));
        }
        if graph.num_nodes() != n {
            return Err(ApprenticeError::len(
                "state graph nodes",
                n,
                graph.num_nodes(),
            ));
        }
        let mut succ_offsets = Vec::with_capacity(rows + 1);
        succ_offsets.push(0usize);
        let total: usize = successors.iter().map(Vec::len).sum();
        let mut succ_state = Vec::with_capacity(total);
        let mut succ_prob = Vec::with_capacity(total);
        for (r, list) in successors.iter().enumerate() {
            let mut sum = 0.0;
            for &(s2, p) in list {
                if !(0.0..=1.0).contains(&p) {
                    return Err(ApprenticeError::param(
                        "transition probability",
                        p,
                        format!("row {r}: must lie in [0, 1]"),
                    ));
                }
                sum += p;
                succ_state.push(s2);
                succ_prob.push(p);
            }
            // The tolerance of rl-core's MDPs (single-precision tables, e.g. imitation's).
            if sum > 1.0 + rl_core::DEFAULT_TOLERANCE {
                return Err(ApprenticeError::param(
                    "transition probabilities",
                    sum,
                    format!("row {r}: they sum to more than 1"),
                ));
            }
            succ_offsets.push(succ_state.len());
        }
        Ok(Layer {
            label_offsets,
            features,
            succ_offsets,
            succ_state,
            succ_prob,
            graph,
            action_kernel: None,
        })
    }

    /// The same layer with the action similarity `κ(a, b) = values[a·L + b]` in place of Potts
    /// `[a = b]`, so that `K((s_i, a), (s_j, b)) = k(s_i, s_j)·κ(a, b)` (module docs). Every
    /// state must have the same number `L` of labels; `values` must be `L × L`, finite and
    /// symmetric (K is a kernel).
    pub fn with_action_kernel(mut self, values: Vec<f64>) -> Result<Layer> {
        let counts = self.label_counts();
        let l = counts.first().copied().unwrap_or(0) as usize;
        if let Some(s) = counts.iter().position(|&c| c as usize != l) {
            return Err(ApprenticeError::param(
                "action kernel",
                counts[s],
                format!("state {s}: an action table needs every state to have {l} labels"),
            ));
        }
        if values.len() != l * l {
            return Err(ApprenticeError::len(
                "action kernel entries (L × L)",
                l * l,
                values.len(),
            ));
        }
        if let Some(k) = values.iter().position(|v| !v.is_finite()) {
            return Err(ApprenticeError::NonFinite {
                what: "action kernel entry",
                at: format!("({}, {})", k / l, k % l),
                value: values[k],
            });
        }
        for a in 0..l {
            for b in 0..a {
                if values[a * l + b] != values[b * l + a] {
                    return Err(ApprenticeError::param(
                        "action kernel",
                        format!(
                            "κ({a}, {b}) = {} ≠ κ({b}, {a}) = {}",
                            values[a * l + b],
                            values[b * l + a]
                        ),
                        "must be symmetric",
                    ));
                }
            }
        }
        self.action_kernel = Some((l, values));
        Ok(self)
    }

    /// The action similarity `κ(a, b)` (Potts `[a = b]` unless
    /// [`Layer::with_action_kernel`] set a table).
    pub fn action_similarity(&self, a: usize, b: usize) -> f64 {
        match &self.action_kernel {
            Some((l, v)) => v[a * l + b],
            None => f64::from(u8::from(a == b)),
        }
    }

    /// Whether the action similarity is Potts (`[a = b]`).
    pub fn has_potts_actions(&self) -> bool {
        self.action_kernel.is_none()
    }

    /// Number of states.
    pub fn num_states(&self) -> usize {
        self.label_offsets.len() - 1
    }

    /// Number of actions of state `s`.
    ///
    /// # Panics
    /// If `s` is out of range.
    pub fn num_labels(&self, s: usize) -> usize {
        self.label_offsets[s + 1] - self.label_offsets[s]
    }

    /// The label counts of all states.
    pub fn label_counts(&self) -> Vec<u32> {
        self.label_offsets
            .windows(2)
            .map(|w| (w[1] - w[0]) as u32)
            .collect()
    }

    /// Number of state–action rows.
    pub fn num_rows(&self) -> usize {
        *self.label_offsets.last().unwrap_or(&0)
    }

    /// Row of `(s, a)`.
    ///
    /// # Panics
    /// If `s` is out of range (`a` is not checked: callers keep `a < num_labels(s)`).
    pub fn row(&self, s: usize, a: usize) -> usize {
        self.label_offsets[s] + a
    }

    /// Start of each state's rows (`num_states + 1` entries).
    pub fn label_offsets(&self) -> &[usize] {
        &self.label_offsets
    }

    /// Reward feature dimension.
    pub fn dim(&self) -> usize {
        self.features
            .len()
            .checked_div(self.num_rows())
            .unwrap_or(0)
    }

    /// All reward features, `rows × dim` row-major.
    pub fn features(&self) -> &[f64] {
        &self.features
    }

    /// The reward features of row `r`, given the dimension.
    pub fn row_features(&self, r: usize, dim: usize) -> &[f64] {
        &self.features[r * dim..(r + 1) * dim]
    }

    /// Successors (next-layer states, probabilities) of row `r`.
    pub fn successors(&self, r: usize) -> (&[u32], &[f64]) {
        let (a, b) = (self.succ_offsets[r], self.succ_offsets[r + 1]);
        (&self.succ_state[a..b], &self.succ_prob[a..b])
    }

    /// The state graph (the state kernel `k(s_i, s_j)` on its edges).
    pub fn graph(&self) -> &Graph {
        &self.graph
    }
}

/// A finite-horizon MDP in layers (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct LayeredMdp {
    dim: usize,
    gamma: f64,
    layers: Vec<Layer>,
    init: Vec<f64>,
}

impl LayeredMdp {
    /// Checks that the layers agree (feature dimension, successor indices inside the next
    /// layer, none from the last), `γ ∈ [0, 1]`, and `init` a distribution over layer 0.
    pub fn new(dim: usize, gamma: f64, layers: Vec<Layer>, init: Vec<f64>) -> Result<LayeredMdp> {
        if layers.is_empty() {
            return Err(ApprenticeError::param("layers", 0, "at least one layer"));
        }
        if !(0.0..=1.0).contains(&gamma) {
            return Err(ApprenticeError::param("gamma", gamma, "must lie in [0, 1]"));
        }
        for (t, layer) in layers.iter().enumerate() {
            if layer.features.len() != layer.num_rows() * dim {
                return Err(ApprenticeError::len(
                    format!("reward features of layer {t}"),
                    layer.num_rows() * dim,
                    layer.features.len(),
                ));
            }
            let next = layers.get(t + 1).map_or(0, Layer::num_states);
            if let Some(&s2) = layer.succ_state.iter().find(|&&s2| s2 as usize >= next) {
                return Err(ApprenticeError::range(
                    "successor state",
                    s2 as usize,
                    next,
                    format!("layer {t}"),
                ));
            }
        }
        if init.len() != layers[0].num_states() {
            return Err(ApprenticeError::len(
                "initial probabilities",
                layers[0].num_states(),
                init.len(),
            ));
        }
        let sum: f64 = init.iter().sum();
        if init.iter().any(|p| !(0.0..=1.0).contains(p)) || (sum - 1.0).abs() > 1e-9 {
            return Err(ApprenticeError::param(
                "init",
                sum,
                "a probability distribution over layer 0",
            ));
        }
        Ok(LayeredMdp {
            dim,
            gamma,
            layers,
            init,
        })
    }

    /// Unrolls a stationary [`FiniteMdp`] over its horizon `H`: layer `t` copies every state
    /// with every action; `features` has `S·A` rows of `dim` (state-major), the reward features
    /// `φ(s, a)`; `graph` is the state graph, shared by every layer.
    pub fn from_finite_mdp(
        mdp: &FiniteMdp,
        dim: usize,
        features: &[f64],
        graph: &Graph,
    ) -> Result<LayeredMdp> {
        let (s_n, a_n, h) = (mdp.num_states(), mdp.num_actions(), mdp.horizon());
        if features.len() != s_n * a_n * dim {
            return Err(ApprenticeError::len(
                "reward features (S·A rows × dim)",
                s_n * a_n * dim,
                features.len(),
            ));
        }
        let labels = vec![a_n as u32; s_n];
        let mut layers = Vec::with_capacity(h);
        for t in 0..h {
            let successors: Vec<Vec<(u32, f64)>> = (0..s_n)
                .flat_map(|s| (0..a_n).map(move |a| (s, a)))
                .map(|(s, a)| {
                    if t + 1 == h {
                        Vec::new()
                    } else {
                        let (to, p) = mdp.successors(s, a);
                        to.iter().copied().zip(p.iter().copied()).collect()
                    }
                })
                .collect();
            layers.push(Layer::new(
                &labels,
                dim,
                features.to_vec(),
                successors,
                graph.clone(),
            )?);
        }
        LayeredMdp::new(dim, mdp.gamma(), layers, mdp.init().to_vec())
    }

    /// Reward feature dimension `d`.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Discount factor γ.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// Horizon `H` (number of layers).
    pub fn horizon(&self) -> usize {
        self.layers.len()
    }

    /// Layer `t`.
    ///
    /// # Panics
    /// If `t ≥ H`.
    pub fn layer(&self, t: usize) -> &Layer {
        &self.layers[t]
    }

    /// All layers.
    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }

    /// The initial distribution over layer 0.
    pub fn init(&self) -> &[f64] {
        &self.init
    }

    /// Checks that `policy` gives every state of every layer a valid label.
    pub fn check_policy(&self, policy: &[Vec<u32>]) -> Result<()> {
        if policy.len() != self.horizon() {
            return Err(ApprenticeError::len(
                "policy layers",
                self.horizon(),
                policy.len(),
            ));
        }
        for (t, (layer, pi)) in self.layers.iter().zip(policy).enumerate() {
            if pi.len() != layer.num_states() {
                return Err(ApprenticeError::len(
                    format!("policy states of layer {t}"),
                    layer.num_states(),
                    pi.len(),
                ));
            }
            for (s, &a) in pi.iter().enumerate() {
                if a as usize >= layer.num_labels(s) {
                    return Err(ApprenticeError::range(
                        "action",
                        a as usize,
                        layer.num_labels(s),
                        format!("layer {t}, state {s}"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Checks that `theta` has `d` finite entries.
    pub fn check_theta(&self, theta: &[f64]) -> Result<()> {
        if theta.len() != self.dim {
            return Err(ApprenticeError::len(
                "reward weights θ",
                self.dim,
                theta.len(),
            ));
        }
        if let Some(k) = theta.iter().position(|v| !v.is_finite()) {
            return Err(ApprenticeError::NonFinite {
                what: "reward weight",
                at: format!("θ[{k}]"),
                value: theta[k],
            });
        }
        Ok(())
    }

    /// The rewards `R_θ(s, a) = θ·φ(s, a)` of every row of every layer.
    pub fn rewards(&self, theta: &[f64]) -> Result<Vec<Vec<f64>>> {
        self.check_theta(theta)?;
        let d = self.dim;
        Ok(self
            .layers
            .iter()
            .map(|l| {
                (0..l.num_rows())
                    .map(|r| dot(l.row_features(r, d), theta))
                    .collect()
            })
            .collect())
    }

    /// The hard state–action values of the deterministic policy `policy` under the row rewards
    /// `rewards` (as [`LayeredMdp::rewards`] returns them):
    /// `Q^t(s, a) = R(s, a) + γ Σ_{s′} T(s, a, s′) Q^{t+1}(s′, π_{t+1}(s′))` (the recursion
    /// under Eq. 3), `Q^H = 0`. One vector of rows per layer.
    pub fn policy_q(&self, rewards: &[Vec<f64>], policy: &[Vec<u32>]) -> Result<Vec<Vec<f64>>> {
        self.check_policy(policy)?;
        self.check_rewards(rewards)?;
        let h = self.horizon();
        let mut q: Vec<Vec<f64>> = vec![Vec::new(); h];
        for t in (0..h).rev() {
            let next_v: Vec<f64> = if t + 1 < h {
                let nl = &self.layers[t + 1];
                (0..nl.num_states())
                    .map(|s| q[t + 1][nl.row(s, policy[t + 1][s] as usize)])
                    .collect()
            } else {
                Vec::new()
            };
            q[t] = self.backup(t, &rewards[t], &next_v);
        }
        Ok(q)
    }

    /// Hard backward induction under the row rewards: the optimal deterministic policy (ties to
    /// the smaller label) and its state–action values.
    pub fn optimal_policy(&self, rewards: &[Vec<f64>]) -> Result<(Policy, RowValues)> {
        self.check_rewards(rewards)?;
        let h = self.horizon();
        let mut q: Vec<Vec<f64>> = vec![Vec::new(); h];
        let mut pi: Vec<Vec<u32>> = vec![Vec::new(); h];
        let mut next_v: Vec<f64> = Vec::new();
        for t in (0..h).rev() {
            let layer = &self.layers[t];
            q[t] = self.backup(t, &rewards[t], &next_v);
            let (mut v, mut a_best) = (
                Vec::with_capacity(layer.num_states()),
                Vec::with_capacity(layer.num_states()),
            );
            for s in 0..layer.num_states() {
                let rows = &q[t][layer.label_offsets[s]..layer.label_offsets[s + 1]];
                let (mut best, mut arg) = (f64::NEG_INFINITY, 0u32);
                for (a, &x) in rows.iter().enumerate() {
                    if x > best {
                        best = x;
                        arg = a as u32;
                    }
                }
                v.push(best);
                a_best.push(arg);
            }
            pi[t] = a_best;
            next_v = v;
        }
        Ok((pi, q))
    }

    /// The expected return of the deterministic `policy` from the initial distribution under the
    /// row rewards.
    pub fn policy_value(&self, rewards: &[Vec<f64>], policy: &[Vec<u32>]) -> Result<f64> {
        let q = self.policy_q(rewards, policy)?;
        let l0 = &self.layers[0];
        Ok((0..l0.num_states())
            .map(|s| self.init[s] * q[0][l0.row(s, policy[0][s] as usize)])
            .sum())
    }

    /// The discounted feature expectations of the deterministic `policy`, per row:
    /// `Φ^t(s, a) = φ(s, a) + γ Σ_{s′} T(s, a, s′) Φ^{t+1}(s′, π_{t+1}(s′))`, so that
    /// `Q_θ^t(s, a) = θ·Φ^t(s, a)` for every θ (Eq. 3's unary term is linear in θ once π′ is
    /// fixed). Each layer's vector is `rows × d`, row-major.
    pub fn feature_expectations(&self, policy: &[Vec<u32>]) -> Result<Vec<Vec<f64>>> {
        self.check_policy(policy)?;
        let (h, d) = (self.horizon(), self.dim);
        let mut phi: Vec<Vec<f64>> = vec![Vec::new(); h];
        for t in (0..h).rev() {
            let layer = &self.layers[t];
            let mut out = layer.features.clone();
            if t + 1 < h {
                let nl = &self.layers[t + 1];
                let next = &phi[t + 1];
                for r in 0..layer.num_rows() {
                    let (to, p) = layer.successors(r);
                    let row = &mut out[r * d..(r + 1) * d];
                    for (&s2, &pr) in to.iter().zip(p) {
                        let r2 = nl.row(s2 as usize, policy[t + 1][s2 as usize] as usize);
                        let w = self.gamma * pr;
                        for (o, x) in row.iter_mut().zip(&next[r2 * d..(r2 + 1) * d]) {
                            *o += w * x;
                        }
                    }
                }
            }
            phi[t] = out;
        }
        Ok(phi)
    }

    /// One hard backup of layer `t`: `R(s, a) + γ Σ_{s′} T(s, a, s′) V′(s′)` per row, with
    /// `next_v` the next layer's state values (empty for the last layer, which has no
    /// successors).
    fn backup(&self, t: usize, rewards: &[f64], next_v: &[f64]) -> Vec<f64> {
        let layer = &self.layers[t];
        (0..layer.num_rows())
            .map(|r| {
                let (to, p) = layer.successors(r);
                let future: f64 = to
                    .iter()
                    .zip(p)
                    .map(|(&s2, &pr)| pr * next_v[s2 as usize])
                    .sum();
                rewards[r] + self.gamma * future
            })
            .collect()
    }

    /// Checks that `rewards` has one vector of [`Layer::num_rows`] entries per layer.
    pub(crate) fn check_rewards(&self, rewards: &[Vec<f64>]) -> Result<()> {
        if rewards.len() != self.horizon() {
            return Err(ApprenticeError::len(
                "reward layers",
                self.horizon(),
                rewards.len(),
            ));
        }
        for (t, (l, r)) in self.layers.iter().zip(rewards).enumerate() {
            if r.len() != l.num_rows() {
                return Err(ApprenticeError::len(
                    format!("rewards of layer {t}"),
                    l.num_rows(),
                    r.len(),
                ));
            }
        }
        Ok(())
    }
}

/// An expert's labels on the states of a [`LayeredMdp`]: `labels[t][s]` is the action the
/// expert takes at state `s` of layer `t`, `None` where it was not observed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExpertLabels {
    /// Per layer, per state.
    pub labels: Vec<Vec<Option<u32>>>,
}

impl ExpertLabels {
    /// Every state labelled by `policy`.
    pub fn full(policy: &[Vec<u32>]) -> ExpertLabels {
        ExpertLabels {
            labels: policy
                .iter()
                .map(|pi| pi.iter().map(|&a| Some(a)).collect())
                .collect(),
        }
    }

    /// The states visited by `trajectories` (step `t` of a trajectory at layer `t`) labelled
    /// with the actions taken there. A state visited twice at one step with two different
    /// actions is an error (the experts here are deterministic).
    pub fn from_trajectories(
        mdp: &LayeredMdp,
        trajectories: &[Trajectory],
    ) -> Result<ExpertLabels> {
        let mut labels: Vec<Vec<Option<u32>>> = mdp
            .layers()
            .iter()
            .map(|l| vec![None; l.num_states()])
            .collect();
        for (k, tr) in trajectories.iter().enumerate() {
            tr.check(mdp)?;
            for (t, &(s, a)) in tr.steps.iter().enumerate() {
                let slot = &mut labels[t][s as usize];
                match slot {
                    Some(b) if *b != a => {
                        return Err(ApprenticeError::param(
                            "trajectories",
                            k,
                            format!(
                                "state {s} of layer {t} is labelled both {b} and {a}: the expert must be deterministic"
                            ),
                        ));
                    }
                    _ => *slot = Some(a),
                }
            }
        }
        Ok(ExpertLabels { labels })
    }

    /// Checks the shape and the labels' ranges against `mdp`.
    pub fn check(&self, mdp: &LayeredMdp) -> Result<()> {
        if self.labels.len() != mdp.horizon() {
            return Err(ApprenticeError::len(
                "expert label layers",
                mdp.horizon(),
                self.labels.len(),
            ));
        }
        for (t, (l, lab)) in mdp.layers().iter().zip(&self.labels).enumerate() {
            if lab.len() != l.num_states() {
                return Err(ApprenticeError::len(
                    format!("expert labels of layer {t}"),
                    l.num_states(),
                    lab.len(),
                ));
            }
            for (s, a) in lab.iter().enumerate() {
                if let Some(a) = a
                    && *a as usize >= l.num_labels(s)
                {
                    return Err(ApprenticeError::range(
                        "expert action",
                        *a as usize,
                        l.num_labels(s),
                        format!("layer {t}, state {s}"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Number of labelled states.
    pub fn num_labelled(&self) -> usize {
        self.labels.iter().flatten().filter(|a| a.is_some()).count()
    }
}

/// One demonstration: the `(state, action)` of each step, step `t` in layer `t`, from layer 0
/// until the episode ends (or the horizon).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Trajectory {
    /// `(state, action)` per step.
    pub steps: Vec<(u32, u32)>,
}

impl Trajectory {
    /// Checks that every step is a valid state–action pair of its layer and that each next state
    /// is a possible successor of the previous pair.
    pub fn check(&self, mdp: &LayeredMdp) -> Result<()> {
        if self.steps.len() > mdp.horizon() {
            return Err(ApprenticeError::len(
                "trajectory steps (at most the horizon)",
                mdp.horizon(),
                self.steps.len(),
            ));
        }
        for (t, &(s, a)) in self.steps.iter().enumerate() {
            let l = mdp.layer(t);
            if s as usize >= l.num_states() {
                return Err(ApprenticeError::range(
                    "trajectory state",
                    s as usize,
                    l.num_states(),
                    format!("step {t}"),
                ));
            }
            if a as usize >= l.num_labels(s as usize) {
                return Err(ApprenticeError::range(
                    "trajectory action",
                    a as usize,
                    l.num_labels(s as usize),
                    format!("step {t}, state {s}"),
                ));
            }
            if let Some(&(s2, _)) = self.steps.get(t + 1) {
                let (to, p) = l.successors(l.row(s as usize, a as usize));
                if !to.iter().zip(p).any(|(&x, &pr)| x == s2 && pr > 0.0) {
                    return Err(ApprenticeError::param(
                        "trajectory",
                        s2,
                        format!(
                            "step {}: state {s2} is not a successor of ({s}, {a})",
                            t + 1
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
