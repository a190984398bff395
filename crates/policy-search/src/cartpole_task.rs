//! The cart-pole swing-up of the paper's §5.1 as a [`ContinuousTask`] (docs/design.md §5): the
//! task on which Algorithm 1 and its baselines are compared in Figure 1.
//!
//! # Choices
//!
//! - **Policy** (§5.1): `u = clip(Θ·q(s), ±force_bound)` with `q` the plant's
//!   [`PolicyFeatures`] (the paper's 14 by default, the richer 23 as an option). Θ₀ = 0 (the
//!   cart does not move; every method starts from the same uninformed policy) and the
//!   exploration scale is [`PARAM_SCALE`] newtons per parameter, a quarter of the default
//!   60 N bound: one standard deviation of a single feature's weight moves the force by 15 N,
//!   half the 30 N friction.
//! - **Kernel** of Eq. 2: the plant's [`CartPoleKernel`] (docs/design.md §5; `|Δx| ≤ 0.2 m`, equal
//!   signs of θ and θ̇, `|Δu| ≤ 5 N`), so the action width of `T̂`'s kept transitions is its
//!   `du` = 5 N.
//! - **State scale** for the dictionary's distances: 0.2 m for `x` (the kernel's width), 0.5 m/s
//!   for `ẋ`, 0.5 for `cos θ` and `sin θ` (about 30°), 2 rad/s for `θ̇`.
//! - **LSTD-Q features** (`q_dim` = 162): normalised Gaussian RBFs over a 3 × 6 × 3 grid of
//!   `(x, θ, θ̇)` — `x ∈ {−0.6, 0, 0.6}` m with σ = 0.4 m; θ at 0°, 60°, …, 300° with the
//!   periodic bump `exp(κ (cos(θ − θ_c) − 1))`, κ = 2; `θ̇ ∈ {−5, 0, 5}` rad/s with σ = 3 rad/s —
//!   each times `[1, ū, ū²]`, `ū = u / force_bound`. The normalisation (the 54 state weights
//!   sum to 1) makes the features a partition of unity, so a constant Q is represented
//!   exactly; the quadratic in `u` lets Q̂ prefer an interior force, which the policy
//!   improvement of the MH score needs (a Q linear in `u` always prefers a bound). `ẋ` is left
//!   out of Q̂: it matters less for the value than the pendulum's state, and adding a fourth
//!   grid axis would triple the dimension.

use envs::{CartPoleKernel, CartPoleSwingUp, Observation, PolicyFeatures};

use crate::error::SearchError;
use crate::task::{ContinuousTask, Rollout};

/// Exploration scale of every policy parameter (N).
pub const PARAM_SCALE: f64 = 15.0;

const X_CENTRES: [f64; 3] = [-0.6, 0.0, 0.6];
const X_SIGMA: f64 = 0.4;
const THETA_CENTRES: usize = 6;
const THETA_KAPPA: f64 = 2.0;
const OMEGA_CENTRES: [f64; 3] = [-5.0, 0.0, 5.0];
const OMEGA_SIGMA: f64 = 3.0;
const STATE_FEATURES: usize = X_CENTRES.len() * THETA_CENTRES * OMEGA_CENTRES.len();

/// Largest number of policy features of [`PolicyFeatures`] (the rich class).
const MAX_POLICY_DIM: usize = 32;

/// The swing-up plant with a linear policy class (module docs).
#[derive(Debug, Clone)]
pub struct CartPoleTask {
    plant: CartPoleSwingUp,
    features: PolicyFeatures,
    kernel: CartPoleKernel,
    /// `(cos θ_c, sin θ_c)` of the angle centres.
    theta_centres: [(f64, f64); THETA_CENTRES],
}

impl CartPoleTask {
    /// The task on `plant` with the policy features `features` and the default kernel.
    pub fn new(plant: CartPoleSwingUp, features: PolicyFeatures) -> Self {
        let theta_centres = std::array::from_fn(|k| {
            let t = 2.0 * std::f64::consts::PI * k as f64 / THETA_CENTRES as f64;
            (t.cos(), t.sin())
        });
        CartPoleTask {
            plant,
            features,
            kernel: CartPoleKernel::default(),
            theta_centres,
        }
    }

    /// The same task with another MRF kernel.
    pub fn with_kernel(mut self, kernel: CartPoleKernel) -> Self {
        self.kernel = kernel;
        self
    }

    /// The plant.
    pub fn plant(&self) -> &CartPoleSwingUp {
        &self.plant
    }

    /// The policy features.
    pub fn features(&self) -> PolicyFeatures {
        self.features
    }

    /// The 54 normalised state weights of the LSTD-Q features, written into `out`.
    fn state_weights(&self, s: &[f64], out: &mut [f64; STATE_FEATURES]) {
        let gauss = |v: f64, c: f64, sigma: f64| (-(v - c) * (v - c) / (2.0 * sigma * sigma)).exp();
        let wx = X_CENTRES.map(|c| gauss(s[0], c, X_SIGMA));
        // cos(θ − θ_c) = cos θ cos θ_c + sin θ sin θ_c, from the observation's cos θ, sin θ.
        let wt = self
            .theta_centres
            .map(|(c, sn)| (THETA_KAPPA * (s[2] * c + s[3] * sn - 1.0)).exp());
        let ww = OMEGA_CENTRES.map(|c| gauss(s[4], c, OMEGA_SIGMA));
        let mut k = 0;
        let mut total = 0.0;
        for a in wx {
            for b in wt {
                for c in ww {
                    out[k] = a * b * c;
                    total += out[k];
                    k += 1;
                }
            }
        }
        // A state far from every centre underflows to 0: spread it evenly instead.
        if total > 0.0 && total.is_finite() {
            out.iter_mut().for_each(|v| *v /= total);
        } else {
            out.fill(1.0 / STATE_FEATURES as f64);
        }
    }
}

impl ContinuousTask for CartPoleTask {
    fn name(&self) -> String {
        "cartpole-swingup".into()
    }

    fn obs_dim(&self) -> usize {
        5
    }

    fn param_dim(&self) -> usize {
        self.features.dim()
    }

    fn horizon(&self) -> usize {
        self.plant.params().horizon()
    }

    fn action_bound(&self) -> f64 {
        self.plant.params().force_bound()
    }

    fn action(&self, theta: &[f64], obs: &[f64]) -> f64 {
        let d = self.features.dim();
        let mut q = [0.0; MAX_POLICY_DIM];
        let obs: &Observation = obs
            .try_into()
            .expect("observations are obs_dim = 5 long (ContinuousTask's contract)");
        self.features
            .features(obs, &mut q[..d])
            .expect("the buffer has the class's dimension");
        let u: f64 = theta.iter().zip(&q[..d]).map(|(p, q)| p * q).sum();
        self.plant.clip(u)
    }

    fn rollout(&self, theta: &[f64], _seed: u64) -> Result<Rollout, SearchError> {
        let d = self.param_dim();
        if theta.len() != d {
            return Err(SearchError::len("policy parameters", d, theta.len()));
        }
        if let Some(i) = theta.iter().position(|v| !v.is_finite()) {
            return Err(SearchError::NonFinite {
                what: "policy parameter",
                at: format!("parameter {i}"),
                value: theta[i],
            });
        }
        let horizon = self.horizon();
        let mut r = Rollout {
            obs_dim: 5,
            horizon,
            states: Vec::with_capacity(5 * horizon),
            next_states: Vec::with_capacity(5 * horizon),
            actions: Vec::with_capacity(horizon),
            rewards: Vec::with_capacity(horizon),
            terminated: false,
        };
        let mut state = self.plant.initial_state();
        let mut obs = self.plant.observe(&state);
        for _ in 0..horizon {
            let u = self.action(theta, &obs);
            let step = self.plant.step(&state, u);
            let next = self.plant.observe(&step.state);
            r.states.extend_from_slice(&obs);
            r.next_states.extend_from_slice(&next);
            r.actions.push(u);
            r.rewards.push(step.reward);
            state = step.state;
            obs = next;
            if step.terminated {
                r.terminated = true;
                break;
            }
        }
        Ok(r)
    }

    fn kernel(&self, s: &[f64], a: f64, s2: &[f64], a2: f64) -> f64 {
        let (s, s2): (&Observation, &Observation) = (
            s.try_into()
                .expect("observations are obs_dim = 5 long (ContinuousTask's contract)"),
            s2.try_into()
                .expect("observations are obs_dim = 5 long (ContinuousTask's contract)"),
        );
        self.kernel.value(s, a, s2, a2)
    }

    fn action_width(&self) -> f64 {
        self.kernel.du
    }

    fn state_scale(&self) -> Vec<f64> {
        vec![0.2, 0.5, 0.5, 0.5, 2.0]
    }

    fn initial_params(&self) -> Vec<f64> {
        vec![0.0; self.param_dim()]
    }

    fn param_scale(&self) -> Vec<f64> {
        vec![PARAM_SCALE; self.param_dim()]
    }

    fn q_dim(&self) -> usize {
        3 * STATE_FEATURES
    }

    fn q_features(&self, s: &[f64], a: f64, out: &mut [f64]) {
        let mut w = [0.0; STATE_FEATURES];
        self.state_weights(s, &mut w);
        let u = a / self.action_bound();
        for (k, v) in w.iter().enumerate() {
            out[3 * k] = *v;
            out[3 * k + 1] = v * u;
            out[3 * k + 2] = v * u * u;
        }
    }
}
