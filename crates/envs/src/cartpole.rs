//! Cart-pole swing-up with non-uniform Coulomb friction on the track (paper §5.1, docs/design.md §5).
//!
//! A 6 kg cart on a 2 m track (`|x| < 1` m) carries a 1 kg point mass at the end of a 0.5 m
//! massless rod; `θ = 0` is hanging down, `θ` is unwrapped. The force `u` is held for a control
//! step of 0.1 s and integrated with fixed RK4 sub-steps; episodes last 50 steps (5 s) and start
//! at rest, hanging, at the track middle. The track is cut into ten segments of 0.2 m (segment
//! `k` covers `x ∈ [−1 + 0.2k, −1 + 0.2(k + 1))`); the configured ones ([`FrictionLayout`]) apply
//! 30 N of Coulomb friction to the cart.
//!
//! # Equations of motion
//!
//! With `M` the cart mass, `m` the pendulum mass, `l` the rod length, `F_f` the friction on the
//! cart and `D = M + m sin²θ` (docs/design.md §5; derived from the Lagrangian
//! `L = ½(M + m)ẋ² + m l ẋ θ̇ cos θ + ½ m l² θ̇² + m g l cos θ`):
//!
//! ```text
//! ẍ = [ (u − F_f) + m sin θ (l θ̇² + g cos θ) ] / D
//! θ̈ = [ −(u − F_f) cos θ − m l θ̇² sin θ cos θ − (M + m) g sin θ ] / (l D)
//! ```
//!
//! The energy `E = ½(M + m)ẋ² + m l ẋ θ̇ cos θ + ½ m l² θ̇² − m g l cos θ` ([`CartPoleSwingUp::energy`])
//! is conserved without friction and force; the upright pendulum at rest has `E = m g l`.
//!
//! # Choices
//!
//! - **Friction model** ([`FrictionModel`]). The default is Coulomb friction with static
//!   sticking, static and kinetic forces both `F_c` (30 N). A sliding cart (`ẋ ≠ 0`) feels
//!   `F_f = F_c sign(ẋ)`. A cart at rest (`ẋ = 0`) stays at rest while the force needed to hold
//!   it, `F_hold = u + m sin θ (l θ̇² + g cos θ)` (the numerator of `ẍ` without friction), has
//!   `|F_hold| ≤ F_c`; while stuck, `ẍ = 0` and the pendulum swings on a fixed pivot,
//!   `θ̈ = −(g / l) sin θ`. Otherwise it breaks away with `F_f = F_c sign(F_hold)`.
//!   Within one RK4 sub-step the regime is fixed (sliding with `F_f = ±F_c`, or stuck), so each
//!   sub-step integrates a smooth field. Events inside a sub-step are located, not smeared:
//!   - *sliding*: if `ẋ` at the end of the sub-step has lost the sign it started with, the time
//!     `τ` at which it reaches 0 is found by Illinois regula falsi on `τ ↦ ẋ(RK4(y₀, τ))` (each
//!     evaluation one RK4 step of length `τ` from the sub-step's start, so the located state is
//!     exactly what the integrator would produce there), the state is advanced to `τ` with
//!     `ẋ` set to exactly 0, and stick or slip is decided again from `F_hold` for the rest of
//!     the sub-step;
//!   - *stuck*: if `|F_hold|` at the end exceeds `F_c`, the breakaway time is located the same
//!     way on `τ ↦ F_c − |F_hold(RK4(y₀, τ))|` and the rest of the sub-step slides in the
//!     direction of `F_hold`;
//!   - a slide that starts from rest whose velocity is not positive in its direction at any
//!     of `τ = h/2, h/4, …, h/2³⁰` (a net force below resolution) is integrated as stuck for
//!     the rest of the sub-step. At most [`MAX_EVENTS`] events are handled per sub-step; the
//!     rest of a sub-step after that is integrated in its last regime, with a velocity that
//!     has crossed zero set to 0. A velocity that crosses zero and back within one sub-step is
//!     not seen (its excursion is below `h · ẍ`).
//!
//!   The friction force of a sub-step is that of the segment the cart is in at its start: a
//!   segment boundary crossed inside a sub-step takes effect at the next one (an error of at
//!   most one sub-step, `h · |ẋ|` ≲ 3 cm of track).
//!   The optional [`FrictionModel::Smooth`] replaces the discontinuity with
//!   `F_f = F_c tanh(ẋ / v_s)` (no sticking: a cart at rest under any force creeps). Its
//!   default `v_s` = [`DEFAULT_VELOCITY_SCALE`] = 0.05 m/s; the field is stiff near `ẋ = 0`
//!   (`∂ẍ/∂ẋ ≈ −F_c / (v_s D)`), so [`CartPoleParams::check`] rejects a `v_s` for which explicit
//!   RK4 would be unstable, `h F_c / (v_s M) > 2.5`, and asks for more sub-steps.
//! - **Sub-steps**: [`DEFAULT_SUBSTEPS`] = 10 RK4 sub-steps of `h` = 10 ms per control step.
//!   Released from θ = 2–3 rad, frictionless and unforced, the plant's energy drifts by at most
//!   3.5e-7 (relative) over an episode with 10 sub-steps, where the test asks 1e-6 (5 sub-steps
//!   give 1e-5 and fail, 20 give 2e-8: fourth order, so 8 would pass with no margin); and with
//!   10 the plant runs at 0.7–1.4 million control steps per second on one core depending on
//!   the friction (benches/benches/cartpole.rs), above the 500k asked. The smooth model's
//!   `tanh` is computed from one `exp` (the library's is slower) and is tested against it.
//! - **Default layout**: segments 4 and 5 (`x ∈ [−0.2, 0.2)`), the 0.4 m in the middle of the
//!   track. The episode starts there at rest, so a policy has to break away from static
//!   friction before it can pump, and a cart centred for the catch sits in friction: this is
//!   where friction compensation (the segment indicators of the paper's policy features) is
//!   needed, and where a uniform-friction plant and a frictionless one behave differently.
//! - **Force bound**: the force is clipped to `±force_bound` (default 60 N, twice the friction,
//!   so the cart can break away with margin; a bound not above the friction force is rejected
//!   when any segment has friction). A NaN force is applied as 0 (the plant's `step` cannot
//!   fail; [`CartPoleEnv`] rejects it as an invalid action).
//! - **Termination and reward**: a sub-step that ends with `|x| ≥ track_half_length` ends the
//!   control step and the episode there (`terminated`, reward 0 for that step; the returned
//!   state is the one at the end of that sub-step, at most `h |ẋ|` past the limit). Otherwise
//!   the reward is 1 when the resulting state has the pendulum above the horizon,
//!   `−cos θ > 0`, and 0 else.
//! - **Reference controller** ([`ReferenceController`]), for scale. Away from the top it pumps
//!   energy into the pendulum, `u = k_e (E* − E_p) · (−sign(θ̇ cos θ))`, `k_e` = 6 N/J, with
//!   the pendulum's energy in the cart's frame `E_p = ½ m l² θ̇² − m g l cos θ`
//!   (`dE_p/dt = −m l ẍ θ̇ cos θ`) and `E* = 1.5 m g l` (overshooting the upright energy pays
//!   for the 0.1 s hold, which makes the pumping coarse), plus centring `−55 x − 10 ẋ`; within
//!   1 rad of upright a linear catch `u = −280.5 φ − 57.7 θ̇ + 33.1 x + 39.2 ẋ`, the
//!   discrete-time LQR gain (0.1 s zero-order hold, weights diag(10, 1, 100, 1) on
//!   `(x, ẋ, φ, θ̇)`, R = 0.001) of the upright linearisation `ẍ = (u + m g φ) / M`,
//!   `φ̈ = (u + (M + m) g φ) / (l M)`; Coulomb compensation `+F_c(x) sign(ẋ)` (along the
//!   command at rest); and a brake, the full bound against the motion when the cart moves
//!   outwards and would pass 0.7 m before stopping (the 2 m track is short for a 7 kg system
//!   pushed at 60 N). Tuning: grid searches, each centred on the previous best: four over the
//!   nominal episode (pump 1–80 N/J, energy targets 1–1.5 m g l, centring 0–120 N/m and
//!   0–40 N s/m, catch angles 0.4–1 rad, four LQR weightings scaled 0.7–1.8, compensation
//!   0–1), whose best sat on a knife edge (±5 % on one gain could crash the cart), then, with
//!   the brake added, two over a robust score: the mean reward per step over the four variants
//!   at 60 N and 50 N, each from the nominal start and four perturbed ones (θ₀ = ±0.05 rad,
//!   ẋ₀ = ±0.05 m/s). The last grid (2592 combinations) is the ignored test
//!   `tune_reference_controller`: `cargo test --release -p envs --test integration
//!   cartpole::tune_reference_controller -- --ignored --nocapture`. With every gain scaled by
//!   0.9–1.1 in turn the mean stays at 0.72 (tested). Its average reward per step
//!   (return / 50) from the nominal start:
//!
//!   | bound | non-uniform | uniform | none | smooth |
//!   |---|---|---|---|---|
//!   | 60 N | 0.80 | 0.70 | 0.82 | 0.80 |
//!   | 50 N | 0.72 | 0.54 | 0.82 | 0.72 |
//!
//! - **Policy features** ([`PolicyFeatures`]): the paper's 14 (docs/design.md §5) with the
//!   exponential `exp(−x² / (2σ²))`, `σ` = [`FEATURE_SIGMA`] = 0.25 m: above 0.72 on the whole
//!   central friction zone (`|x| < 0.2`), below 0.14 beyond `|x| = 0.5`, so its weight acts
//!   as the breakaway force of the start; and a richer class for swing-up and catch
//!   ([`PolicyFeatures::Rich`], 23) that expresses the reference's law exactly with a 30° gate,
//!   without friction compensation and with its brake as the edge-guard feature: with gains of
//!   the reference's family it reaches 0.80 on the default plant (tested), 0.46 without the
//!   edge guard.

use std::f64::consts::PI;

use rl_core::{BoxSpace, Env, RlError, Space, Step};

use crate::error::EnvError;

/// Number of friction segments of the track.
pub const NUM_SEGMENTS: usize = 10;

/// Length of an observation `[x, ẋ, cos θ, sin θ, θ̇]`.
pub const OBS_DIM: usize = 5;

/// An observation `[x, ẋ, cos θ, sin θ, θ̇]`.
pub type Observation = [f64; OBS_DIM];

/// Default number of RK4 sub-steps per control step (see the module docs).
pub const DEFAULT_SUBSTEPS: usize = 10;

/// Default velocity scale `v_s` of the smooth friction model, m/s.
pub const DEFAULT_VELOCITY_SCALE: f64 = 0.05;

/// Most stick/slip events handled inside one RK4 sub-step.
pub const MAX_EVENTS: usize = 8;

/// Width `σ` (m) of the exponential feature `exp(−x² / (2σ²))` centred at the track middle.
pub const FEATURE_SIGMA: f64 = 0.25;

/// Largest `h F_c / (v_s M)` accepted for the smooth model (explicit RK4 is stable on the
/// negative real axis up to 2.785).
const SMOOTH_STABILITY: f64 = 2.5;

/// Bracket width (s) at which an event time counts as located.
const EVENT_TOL: f64 = 1e-13;

/// Most regula falsi iterations per event.
const EVENT_ITERS: usize = 60;

/// How friction acts on the cart in a friction segment.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum FrictionModel {
    /// Coulomb friction with static sticking (static = kinetic = `friction_force`); events
    /// inside a sub-step are located (module docs).
    #[default]
    StickSlip,
    /// `F_f = F_c tanh(ẋ / v_s)`: smooth, no sticking.
    Smooth {
        /// `v_s` in m/s (> 0).
        velocity_scale: f64,
    },
}

/// Which of the [`NUM_SEGMENTS`] track segments have friction.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FrictionLayout {
    /// No friction anywhere.
    None,
    /// Friction on the whole track.
    Uniform,
    /// Friction on the listed segments (indices `< 10`; segment `k` covers
    /// `x ∈ [−L + 0.2 L k, −L + 0.2 L (k + 1))` for half-length `L`).
    Segments(Vec<usize>),
}

impl FrictionLayout {
    /// The default: segments 4 and 5, the 0.4 m at the middle of the track (module docs).
    pub fn middle() -> Self {
        FrictionLayout::Segments(vec![4, 5])
    }

    /// Whether segment `k` has friction (false for `k ≥ 10`).
    pub fn has_friction(&self, k: usize) -> bool {
        match self {
            FrictionLayout::None => false,
            FrictionLayout::Uniform => k < NUM_SEGMENTS,
            FrictionLayout::Segments(s) => s.contains(&k),
        }
    }
}

impl Default for FrictionLayout {
    fn default() -> Self {
        FrictionLayout::middle()
    }
}

/// Parameters of the cart-pole swing-up plant (SI units), a builder; [`CartPoleParams::check`]
/// validates them.
#[derive(Debug, Clone, PartialEq)]
pub struct CartPoleParams {
    cart_mass: f64,
    pole_mass: f64,
    length: f64,
    gravity: f64,
    dt: f64,
    substeps: usize,
    horizon: usize,
    track_half_length: f64,
    friction_force: f64,
    layout: FrictionLayout,
    model: FrictionModel,
    force_bound: f64,
}

/// Validated [`CartPoleParams`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidCartPoleParams(CartPoleParams);

impl Default for CartPoleParams {
    fn default() -> Self {
        CartPoleParams {
            cart_mass: 6.0,
            pole_mass: 1.0,
            length: 0.5,
            gravity: 9.81,
            dt: 0.1,
            substeps: DEFAULT_SUBSTEPS,
            horizon: 50,
            track_half_length: 1.0,
            friction_force: 30.0,
            layout: FrictionLayout::middle(),
            model: FrictionModel::StickSlip,
            force_bound: 60.0,
        }
    }
}

impl CartPoleParams {
    /// The default plant: non-uniform friction (segments 4 and 5), stick–slip, 60 N bound.
    pub fn new() -> Self {
        Self::default()
    }

    /// The default (non-uniform friction) plant; the same as [`CartPoleParams::new`].
    pub fn non_uniform() -> Self {
        Self::default()
    }

    /// Friction on the whole track.
    pub fn uniform() -> Self {
        Self::default().layout(FrictionLayout::Uniform)
    }

    /// No friction anywhere.
    pub fn frictionless() -> Self {
        Self::default().layout(FrictionLayout::None)
    }

    /// The default layout with the smooth friction model at `v_s` = [`DEFAULT_VELOCITY_SCALE`].
    pub fn smooth() -> Self {
        Self::default().model(FrictionModel::Smooth {
            velocity_scale: DEFAULT_VELOCITY_SCALE,
        })
    }

    /// Cart mass `M` (kg, > 0; default 6).
    pub fn cart_mass(mut self, v: f64) -> Self {
        self.cart_mass = v;
        self
    }

    /// Pendulum mass `m` (kg, > 0; default 1).
    pub fn pole_mass(mut self, v: f64) -> Self {
        self.pole_mass = v;
        self
    }

    /// Rod length `l` (m, > 0; default 0.5).
    pub fn length(mut self, v: f64) -> Self {
        self.length = v;
        self
    }

    /// Gravity `g` (m/s², ≥ 0; default 9.81).
    pub fn gravity(mut self, v: f64) -> Self {
        self.gravity = v;
        self
    }

    /// Control step (s, > 0; default 0.1), the force held constant over it.
    pub fn dt(mut self, v: f64) -> Self {
        self.dt = v;
        self
    }

    /// RK4 sub-steps per control step (≥ 1; default [`DEFAULT_SUBSTEPS`]).
    pub fn substeps(mut self, v: usize) -> Self {
        self.substeps = v;
        self
    }

    /// Episode length in control steps (≥ 1; default 50).
    pub fn horizon(mut self, v: usize) -> Self {
        self.horizon = v;
        self
    }

    /// Half the track length `L` (m, > 0; default 1): the episode ends at `|x| ≥ L`.
    pub fn track_half_length(mut self, v: f64) -> Self {
        self.track_half_length = v;
        self
    }

    /// Coulomb friction force `F_c` of a friction segment (N, ≥ 0; default 30).
    pub fn friction_force(mut self, v: f64) -> Self {
        self.friction_force = v;
        self
    }

    /// The friction segments (default [`FrictionLayout::middle`]).
    pub fn layout(mut self, v: FrictionLayout) -> Self {
        self.layout = v;
        self
    }

    /// The friction model (default [`FrictionModel::StickSlip`]).
    pub fn model(mut self, v: FrictionModel) -> Self {
        self.model = v;
        self
    }

    /// The force bound (N, > 0, above `friction_force` when any segment has friction;
    /// default 60): forces are clipped to `±force_bound`.
    pub fn force_bound(mut self, v: f64) -> Self {
        self.force_bound = v;
        self
    }

    /// Validates the parameters.
    ///
    /// Errors ([`EnvError::InvalidParameter`]): a non-finite value; a mass, length, `dt`,
    /// half-length or force bound ≤ 0; negative gravity or friction; zero sub-steps or horizon;
    /// a segment index ≥ 10; a force bound not above the friction force when some segment has
    /// friction; a smooth model with `v_s ≤ 0` or too small for the sub-step (RK4 unstable:
    /// `h F_c / (v_s M) > 2.5`).
    pub fn check(self) -> Result<ValidCartPoleParams, EnvError> {
        let positive = [
            ("cart_mass", self.cart_mass),
            ("pole_mass", self.pole_mass),
            ("length", self.length),
            ("dt", self.dt),
            ("track_half_length", self.track_half_length),
            ("force_bound", self.force_bound),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(EnvError::param(name, v, "must be finite and > 0"));
            }
        }
        for (name, v) in [
            ("gravity", self.gravity),
            ("friction_force", self.friction_force),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(EnvError::param(name, v, "must be finite and ≥ 0"));
            }
        }
        if self.substeps == 0 {
            return Err(EnvError::param("substeps", 0, "must be ≥ 1"));
        }
        if self.horizon == 0 {
            return Err(EnvError::param("horizon", 0, "must be ≥ 1"));
        }
        if let FrictionLayout::Segments(s) = &self.layout
            && let Some(&k) = s.iter().find(|&&k| k >= NUM_SEGMENTS)
        {
            return Err(EnvError::param(
                "layout",
                k,
                format!("segment indices must be < {NUM_SEGMENTS}"),
            ));
        }
        let rubs =
            self.friction_force > 0.0 && (0..NUM_SEGMENTS).any(|k| self.layout.has_friction(k));
        if rubs && self.force_bound <= self.friction_force {
            return Err(EnvError::param(
                "force_bound",
                self.force_bound,
                format!(
                    "must exceed friction_force = {} (a cart at rest in friction could not be moved)",
                    self.friction_force
                ),
            ));
        }
        if let FrictionModel::Smooth { velocity_scale } = self.model {
            if !(velocity_scale.is_finite() && velocity_scale > 0.0) {
                return Err(EnvError::param(
                    "velocity_scale",
                    velocity_scale,
                    "must be finite and > 0",
                ));
            }
            let h = self.dt / self.substeps as f64;
            let stiffness = h * self.friction_force / (velocity_scale * self.cart_mass);
            if rubs && stiffness > SMOOTH_STABILITY {
                return Err(EnvError::param(
                    "velocity_scale",
                    velocity_scale,
                    format!(
                        "too small for the sub-step h = {h} s: RK4 needs h F_c / (v_s M) ≤ \
                         {SMOOTH_STABILITY} (got {stiffness:.3}); raise substeps"
                    ),
                ));
            }
        }
        Ok(ValidCartPoleParams(self))
    }
}

impl ValidCartPoleParams {
    /// Cart mass `M` (kg).
    pub fn cart_mass(&self) -> f64 {
        self.0.cart_mass
    }
    /// Pendulum mass `m` (kg).
    pub fn pole_mass(&self) -> f64 {
        self.0.pole_mass
    }
    /// Rod length `l` (m).
    pub fn length(&self) -> f64 {
        self.0.length
    }
    /// Gravity `g` (m/s²).
    pub fn gravity(&self) -> f64 {
        self.0.gravity
    }
    /// Control step (s).
    pub fn dt(&self) -> f64 {
        self.0.dt
    }
    /// RK4 sub-steps per control step.
    pub fn substeps(&self) -> usize {
        self.0.substeps
    }
    /// The sub-step `h = dt / substeps` (s).
    pub fn substep(&self) -> f64 {
        self.0.dt / self.0.substeps as f64
    }
    /// Episode length in control steps.
    pub fn horizon(&self) -> usize {
        self.0.horizon
    }
    /// Half the track length (m).
    pub fn track_half_length(&self) -> f64 {
        self.0.track_half_length
    }
    /// Coulomb friction force of a friction segment (N).
    pub fn friction_force(&self) -> f64 {
        self.0.friction_force
    }
    /// The friction segments.
    pub fn layout(&self) -> &FrictionLayout {
        &self.0.layout
    }
    /// The friction model.
    pub fn model(&self) -> FrictionModel {
        self.0.model
    }
    /// The force bound (N).
    pub fn force_bound(&self) -> f64 {
        self.0.force_bound
    }
    /// The parameters as given.
    pub fn params(&self) -> &CartPoleParams {
        &self.0
    }

    /// The plant.
    pub fn build(&self) -> CartPoleSwingUp {
        let p = &self.0;
        let mut segment_friction = [0.0; NUM_SEGMENTS];
        for (k, f) in segment_friction.iter_mut().enumerate() {
            if p.layout.has_friction(k) {
                *f = p.friction_force;
            }
        }
        CartPoleSwingUp {
            params: self.clone(),
            segment_friction,
            h: self.substep(),
            total_mass: p.cart_mass + p.pole_mass,
            inv_segment: NUM_SEGMENTS as f64 / (2.0 * p.track_half_length),
            inv_l: 1.0 / p.length,
            inv_vs: match p.model {
                FrictionModel::StickSlip => 0.0,
                FrictionModel::Smooth { velocity_scale } => 1.0 / velocity_scale,
            },
        }
    }
}

/// The plant's state; `θ = 0` hanging down, unwrapped.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CartPoleState {
    /// Cart position (m).
    pub x: f64,
    /// Cart velocity (m/s).
    pub x_dot: f64,
    /// Pendulum angle (rad), 0 hanging down, counter-clockwise positive seen with `x` to the
    /// right (the bob is at `(x + l sin θ, −l cos θ)`).
    pub theta: f64,
    /// Angular velocity (rad/s).
    pub theta_dot: f64,
}

impl CartPoleState {
    /// `[x, ẋ, θ, θ̇]`.
    pub fn to_array(&self) -> [f64; 4] {
        [self.x, self.x_dot, self.theta, self.theta_dot]
    }

    /// From `[x, ẋ, θ, θ̇]`.
    pub fn from_array(y: [f64; 4]) -> Self {
        CartPoleState {
            x: y[0],
            x_dot: y[1],
            theta: y[2],
            theta_dot: y[3],
        }
    }

    /// Whether every coordinate is finite.
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }
}

/// The outcome of one control step of [`CartPoleSwingUp::step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartPoleStep {
    /// The state after the step (if it terminated: at the end of the sub-step that reached the
    /// track limit, at most `h |ẋ|` beyond it).
    pub state: CartPoleState,
    /// 1 if the step did not terminate and the resulting pendulum is above the horizon
    /// (`−cos θ > 0`), else 0.
    pub reward: f64,
    /// The cart reached `|x| ≥ track_half_length`: the episode ends.
    pub terminated: bool,
}

/// One episode run by [`CartPoleSwingUp::run`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartPoleEpisode {
    /// Sum of rewards.
    pub ret: f64,
    /// Control steps taken (the horizon unless terminated earlier).
    pub steps: usize,
    /// Whether the cart hit a track limit.
    pub terminated: bool,
    /// The horizon of the plant.
    pub horizon: usize,
}

impl CartPoleEpisode {
    /// Average reward per time step, `ret / horizon` (steps after a termination count 0).
    pub fn reward_per_step(&self) -> f64 {
        self.ret / self.horizon as f64
    }
}

/// The regime of the cart inside one sub-step.
#[derive(Debug, Clone, Copy)]
enum Field {
    /// A constant friction force (sliding in a friction segment: `±F_c`; no friction: 0).
    Sliding(f64),
    /// Held by static friction: `ẍ = 0`, `θ̈ = −(g / l) sin θ`.
    Stuck,
    /// `F_f = F_c tanh(ẋ / v_s)`.
    Smooth(f64),
}

/// The cart-pole swing-up plant (module docs): deterministic dynamics, reward, termination.
///
/// ```
/// use envs::{CartPoleParams, ReferenceController};
///
/// let plant = CartPoleParams::new().check()?.build();
/// let start = plant.initial_state();
/// // 25 N cannot break the cart away from the 30 N of the middle segments; 35 N can.
/// assert_eq!(plant.step(&start, 25.0).state, start);
/// assert!(plant.step(&start, 35.0).state.x > 0.0);
/// // The hand-designed reference swings the pendulum up and holds it there.
/// let episode = ReferenceController::new(&plant).run();
/// assert!(episode.reward_per_step() > 0.7);
/// # Ok::<(), envs::EnvError>(())
/// ```
#[derive(Debug, Clone)]
pub struct CartPoleSwingUp {
    params: ValidCartPoleParams,
    /// `F_c` of each segment (0 without friction).
    segment_friction: [f64; NUM_SEGMENTS],
    h: f64,
    total_mass: f64,
    /// Segments per metre.
    inv_segment: f64,
    /// `1 / v_s` of the smooth model (0 for stick–slip).
    inv_vs: f64,
    /// `1 / l`.
    inv_l: f64,
}

impl CartPoleSwingUp {
    /// The default plant ([`CartPoleParams::new`]).
    pub fn new() -> Self {
        CartPoleParams::new()
            .check()
            .expect("the default parameters are valid")
            .build()
    }

    /// The parameters.
    pub fn params(&self) -> &ValidCartPoleParams {
        &self.params
    }

    /// The start of every episode: at rest, hanging down, at the track middle.
    pub fn initial_state(&self) -> CartPoleState {
        CartPoleState::default()
    }

    /// The observation `[x, ẋ, cos θ, sin θ, θ̇]`.
    pub fn observe(&self, state: &CartPoleState) -> Observation {
        let (s, c) = state.theta.sin_cos();
        [state.x, state.x_dot, c, s, state.theta_dot]
    }

    /// The segment (0–9) containing `x`; positions beyond the track count to the end segments.
    pub fn segment(&self, x: f64) -> usize {
        let k = ((x + self.params.track_half_length()) * self.inv_segment).floor();
        if k >= 0.0 {
            (k as usize).min(NUM_SEGMENTS - 1)
        } else {
            0
        }
    }

    /// The Coulomb friction force `F_c` (N) of the segment containing `x` (0 in a frictionless
    /// one).
    pub fn friction_at(&self, x: f64) -> f64 {
        self.segment_friction[self.segment(x)]
    }

    /// The force clipped to `±force_bound`; NaN gives 0.
    pub fn clip(&self, force: f64) -> f64 {
        if force.is_nan() {
            0.0
        } else {
            let b = self.params.force_bound();
            force.clamp(-b, b)
        }
    }

    /// The mechanical energy `E = ½(M + m)ẋ² + m l ẋ θ̇ cos θ + ½ m l² θ̇² − m g l cos θ` (J;
    /// potential 0 at the pivot's height, `m g l` upright at rest).
    pub fn energy(&self, state: &CartPoleState) -> f64 {
        let p = &self.params;
        let (m, l, g) = (p.pole_mass(), p.length(), p.gravity());
        let c = state.theta.cos();
        0.5 * self.total_mass * state.x_dot * state.x_dot
            + m * l * state.x_dot * state.theta_dot * c
            + 0.5 * m * l * l * state.theta_dot * state.theta_dot
            - m * g * l * c
    }

    /// The force `F_hold = u + m sin θ (l θ̇² + g cos θ)` that friction must supply to keep the
    /// cart at rest under the applied force `force` (the numerator of `ẍ` without friction).
    pub fn hold_force(&self, state: &CartPoleState, force: f64) -> f64 {
        self.hold(&state.to_array(), force)
    }

    /// The friction force `F_f` on the cart at `state` under the applied force `force`, by the
    /// plant's model: stick–slip gives `F_c sign(ẋ)` when sliding, `F_hold` when stuck at rest
    /// (`|F_hold| ≤ F_c`) and `F_c sign(F_hold)` at breakaway; smooth gives `F_c tanh(ẋ / v_s)`.
    pub fn friction_force(&self, state: &CartPoleState, force: f64) -> f64 {
        let y = state.to_array();
        match self.regime(&y, force) {
            Field::Sliding(f) => f,
            Field::Stuck => self.hold(&y, force),
            Field::Smooth(fc) => fc * tanh(y[1] * self.inv_vs),
        }
    }

    /// The time derivative `[ẋ, ẍ, θ̇, θ̈]` at `state` under the applied force `force` (not
    /// clipped), with the friction of [`CartPoleSwingUp::friction_force`] (docs/design.md §5).
    pub fn derivatives(&self, state: &CartPoleState, force: f64) -> [f64; 4] {
        let y = state.to_array();
        self.field(&y, force, self.regime(&y, force))
    }

    /// One control step: the force, clipped to `±force_bound`, held for `dt` over the RK4
    /// sub-steps; the episode terminates at the first sub-step that ends with
    /// `|x| ≥ track_half_length` (reward 0); otherwise the reward is 1 iff `−cos θ > 0` after
    /// the step.
    pub fn step(&self, state: &CartPoleState, force: f64) -> CartPoleStep {
        let u = self.clip(force);
        let limit = self.params.track_half_length();
        let mut y = state.to_array();
        for _ in 0..self.params.substeps() {
            y = self.substep(y, u);
            if y[0].abs() >= limit {
                return CartPoleStep {
                    state: CartPoleState::from_array(y),
                    reward: 0.0,
                    terminated: true,
                };
            }
        }
        CartPoleStep {
            state: CartPoleState::from_array(y),
            reward: if -y[2].cos() > 0.0 { 1.0 } else { 0.0 },
            terminated: false,
        }
    }

    /// Runs one episode from [`CartPoleSwingUp::initial_state`] under `policy` (observation →
    /// force), up to the horizon or the termination.
    pub fn run(&self, policy: impl FnMut(&[f64; 5]) -> f64) -> CartPoleEpisode {
        self.run_from(self.initial_state(), policy)
    }

    /// Runs one episode from `start` under `policy`, up to the horizon or the termination.
    pub fn run_from(
        &self,
        start: CartPoleState,
        mut policy: impl FnMut(&[f64; 5]) -> f64,
    ) -> CartPoleEpisode {
        let mut state = start;
        let mut ret = 0.0;
        let horizon = self.params.horizon();
        for t in 0..horizon {
            let step = self.step(&state, policy(&self.observe(&state)));
            ret += step.reward;
            state = step.state;
            if step.terminated {
                return CartPoleEpisode {
                    ret,
                    steps: t + 1,
                    terminated: true,
                    horizon,
                };
            }
        }
        CartPoleEpisode {
            ret,
            steps: horizon,
            terminated: false,
            horizon,
        }
    }

    /// The environment of this plant ([`CartPoleEnv`]).
    pub fn env(&self) -> CartPoleEnv {
        CartPoleEnv::new(self.clone())
    }

    #[inline]
    fn hold(&self, y: &[f64; 4], u: f64) -> f64 {
        let p = &self.params;
        let (s, c) = y[2].sin_cos();
        u + p.pole_mass() * s * (p.length() * y[3] * y[3] + p.gravity() * c)
    }

    /// The regime at `y` (no event handling): what [`CartPoleSwingUp::derivatives`] uses.
    fn regime(&self, y: &[f64; 4], u: f64) -> Field {
        let fc = self.friction_at(y[0]);
        if fc == 0.0 {
            return Field::Sliding(0.0);
        }
        match self.params.model() {
            FrictionModel::Smooth { .. } => Field::Smooth(fc),
            FrictionModel::StickSlip => self.stick_or_slip(y, u, fc),
        }
    }

    /// Coulomb regime at `y`: sliding along `ẋ`; at rest, stuck while `|F_hold| ≤ F_c`, else
    /// breaking away along `F_hold`.
    #[inline]
    fn stick_or_slip(&self, y: &[f64; 4], u: f64, fc: f64) -> Field {
        if y[1] > 0.0 {
            Field::Sliding(fc)
        } else if y[1] < 0.0 {
            Field::Sliding(-fc)
        } else {
            let hold = self.hold(y, u);
            if hold.abs() <= fc {
                Field::Stuck
            } else {
                Field::Sliding(fc.copysign(hold))
            }
        }
    }

    /// The vector field `[ẋ, ẍ, θ̇, θ̈]` in one regime (docs/design.md §5).
    #[inline(always)]
    fn field(&self, y: &[f64; 4], u: f64, regime: Field) -> [f64; 4] {
        let p = &self.params;
        let (m, l, g) = (p.pole_mass(), p.length(), p.gravity());
        let (s, c) = y[2].sin_cos();
        let friction = match regime {
            Field::Stuck => return [0.0, 0.0, y[3], -(g / l) * s],
            Field::Sliding(f) => f,
            Field::Smooth(fc) => fc * tanh(y[1] * self.inv_vs),
        };
        let push = u - friction;
        let w2 = y[3] * y[3];
        // D = M + m sin²θ
        let inv_d = 1.0 / (p.cart_mass() + m * s * s);
        // ẍ = [ (u − F_f) + m sin θ (l θ̇² + g cos θ) ] / D
        let x_acc = (push + m * s * (l * w2 + g * c)) * inv_d;
        // θ̈ = [ −(u − F_f) cos θ − m l θ̇² sin θ cos θ − (M + m) g sin θ ] / (l D)
        let theta_acc =
            (-push * c - m * l * w2 * s * c - self.total_mass * g * s) * (inv_d * self.inv_l);
        [y[1], x_acc, y[3], theta_acc]
    }

    /// One classical RK4 step of length `h` in a fixed regime.
    #[inline(always)]
    fn rk4(&self, y: [f64; 4], u: f64, regime: Field, h: f64) -> [f64; 4] {
        let along = |k: &[f64; 4], a: f64| {
            [
                y[0] + a * k[0],
                y[1] + a * k[1],
                y[2] + a * k[2],
                y[3] + a * k[3],
            ]
        };
        let k1 = self.field(&y, u, regime);
        let k2 = self.field(&along(&k1, 0.5 * h), u, regime);
        let k3 = self.field(&along(&k2, 0.5 * h), u, regime);
        let k4 = self.field(&along(&k3, h), u, regime);
        let w = h / 6.0;
        let mut out = y;
        for i in 0..4 {
            out[i] += w * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
        out
    }

    /// One sub-step of length `h` from `y`, friction from the segment at its start.
    #[inline]
    fn substep(&self, y: [f64; 4], u: f64) -> [f64; 4] {
        let fc = self.friction_at(y[0]);
        if fc == 0.0 {
            return self.rk4(y, u, Field::Sliding(0.0), self.h);
        }
        match self.params.model() {
            FrictionModel::Smooth { .. } => self.rk4(y, u, Field::Smooth(fc), self.h),
            FrictionModel::StickSlip => self.substep_stick_slip(y, u, fc),
        }
    }

    /// A stick–slip sub-step with its events located (module docs).
    fn substep_stick_slip(&self, start: [f64; 4], u: f64, fc: f64) -> [f64; 4] {
        let mut y = start;
        let mut rest = self.h;
        let mut forced: Option<Field> = None;
        for _ in 0..MAX_EVENTS {
            let regime = forced
                .take()
                .unwrap_or_else(|| self.stick_or_slip(&y, u, fc));
            match regime {
                Field::Sliding(f) => {
                    let dir = f.signum();
                    let end = self.rk4(y, u, regime, rest);
                    if dir * end[1] > 0.0 {
                        return end;
                    }
                    // The velocity reaches 0 inside the step: locate it.
                    let moving = |t: f64| dir * self.rk4(y, u, regime, t)[1];
                    let (lo, g_lo) = if dir * y[1] > 0.0 {
                        (0.0, dir * y[1])
                    } else {
                        // A slide from rest: find a time at which it is under way.
                        match first_positive(&moving, rest) {
                            Some(found) => found,
                            None => return self.rk4(y, u, Field::Stuck, rest),
                        }
                    };
                    let t = locate(&moving, lo, g_lo, rest, dir * end[1]);
                    y = self.rk4(y, u, regime, t);
                    y[1] = 0.0;
                    rest -= t;
                }
                Field::Stuck => {
                    let end = self.rk4(y, u, regime, rest);
                    let margin = |t: f64| fc - self.hold(&self.rk4(y, u, regime, t), u).abs();
                    let g_end = fc - self.hold(&end, u).abs();
                    if g_end >= 0.0 {
                        return end;
                    }
                    let g0 = fc - self.hold(&y, u).abs();
                    let t = locate(&margin, 0.0, g0, rest, g_end);
                    y = self.rk4(y, u, regime, t);
                    rest -= t;
                    forced = Some(Field::Sliding(fc.copysign(self.hold(&y, u))));
                }
                Field::Smooth(_) => unreachable!("the stick–slip model has no smooth regime"),
            }
            if rest <= 0.0 {
                return y;
            }
        }
        // Out of events: finish in the current regime without further checks.
        let regime = forced.unwrap_or_else(|| self.stick_or_slip(&y, u, fc));
        let mut end = self.rk4(y, u, regime, rest);
        if let Field::Sliding(f) = regime
            && f * end[1] < 0.0
        {
            end[1] = 0.0;
        }
        end
    }
}

impl Default for CartPoleSwingUp {
    fn default() -> Self {
        Self::new()
    }
}

/// The first of `t = rest/2, rest/4, …, rest/2³⁰` with `g(t) > 0`, and `g` there.
fn first_positive(g: &impl Fn(f64) -> f64, rest: f64) -> Option<(f64, f64)> {
    let mut t = rest;
    for _ in 0..30 {
        t *= 0.5;
        let v = g(t);
        if v > 0.0 {
            return Some((t, v));
        }
    }
    None
}

/// Illinois regula falsi for the boundary between `g > 0` (at `a`) and `g ≤ 0` (at `b`),
/// `a < b`; returns a time on the `g ≤ 0` side within [`EVENT_TOL`] of the boundary.
fn locate(g: &impl Fn(f64) -> f64, mut a: f64, mut ga: f64, mut b: f64, mut gb: f64) -> f64 {
    let mut kept = 0i8;
    for _ in 0..EVENT_ITERS {
        if b - a <= EVENT_TOL {
            break;
        }
        let mut t = b - gb * (b - a) / (gb - ga);
        if !(t > a && t < b) {
            t = 0.5 * (a + b);
        }
        let gt = g(t);
        if gt > 0.0 {
            a = t;
            ga = gt;
            // `b` kept twice in a row: halve its value so the secant moves it (Illinois).
            if kept == 1 {
                gb *= 0.5;
            }
            kept = 1;
        } else {
            b = t;
            gb = gt;
            if kept == -1 {
                ga *= 0.5;
            }
            kept = -1;
            if gt == 0.0 {
                break;
            }
        }
    }
    b
}

/// `θ` wrapped to `(−π, π]` from an observation's `cos θ` and `sin θ`.
#[inline]
pub fn wrapped_angle(obs: &Observation) -> f64 {
    let t = obs[3].atan2(obs[2]);
    // atan2 gives −π for sin = −0; the convention here is (−π, π].
    if t == -PI { PI } else { t }
}

/// `sign` of [`wrapped_angle`] without the `atan2`: `sign(sin θ)`, and for `sin θ = ±0` 0 at
/// the bottom and +1 at the top (`π`).
#[inline]
fn angle_sign(obs: &Observation) -> f64 {
    if obs[3] > 0.0 {
        1.0
    } else if obs[3] < 0.0 {
        -1.0
    } else if obs[2] < 0.0 {
        1.0
    } else {
        0.0
    }
}

/// `tanh z`, faster here than the library's: `sign(z) (1 − t) / (1 + t)` with `t = e^{−2|z|}`
/// (relative error ≲ 1e-16 / |z|), and below `|z| = 10⁻³`, where that cancels, the series
/// `z − z³/3 + 2z⁵/15` (truncation ≲ 1e-22 relative).
#[inline]
fn tanh(z: f64) -> f64 {
    let a = z.abs();
    if a < 1e-3 {
        let z2 = z * z;
        z * (1.0 - z2 / 3.0 * (1.0 - 0.4 * z2))
    } else {
        let t = (-2.0 * a).exp();
        ((1.0 - t) / (1.0 + t)).copysign(z)
    }
}

/// `sign(v)` with `sign(0) = 0`.
#[inline]
fn sgn(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The cart-pole plant as an [`Env`]: observations `[x, ẋ, cos θ, sin θ, θ̇]`, actions `[u]` in
/// `[−force_bound, force_bound]`; an episode ends `terminated` at a track limit and
/// `truncated` after `horizon` steps (the time limit is built in). The plant is deterministic:
/// the seed of `reset` is accepted and ignored.
#[derive(Debug, Clone)]
pub struct CartPoleEnv {
    plant: CartPoleSwingUp,
    obs_space: BoxSpace,
    action_space: BoxSpace,
    state: Option<CartPoleState>,
    elapsed: usize,
}

impl CartPoleEnv {
    /// The environment of `plant`.
    pub fn new(plant: CartPoleSwingUp) -> Self {
        let b = plant.params().force_bound();
        let inf = f64::INFINITY;
        // x leaves [−L, L] only in the terminal observation, so it is left unbounded.
        let obs_space = BoxSpace::new(
            vec![-inf, -inf, -1.0, -1.0, -inf],
            vec![inf, inf, 1.0, 1.0, inf],
        )
        .expect("valid observation bounds");
        let action_space = BoxSpace::new(vec![-b], vec![b]).expect("valid action bounds");
        CartPoleEnv {
            plant,
            obs_space,
            action_space,
            state: None,
            elapsed: 0,
        }
    }

    /// The plant.
    pub fn plant(&self) -> &CartPoleSwingUp {
        &self.plant
    }

    /// The current state, if an episode is running.
    pub fn state(&self) -> Option<CartPoleState> {
        self.state
    }

    /// Steps taken in the current episode.
    pub fn elapsed(&self) -> usize {
        self.elapsed
    }
}

impl Env for CartPoleEnv {
    type Obs = Vec<f64>;
    type Action = Vec<f64>;
    type Info = ();
    type ObsSpace = BoxSpace;
    type ActionSpace = BoxSpace;

    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }
    fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }
    fn reset(&mut self, _seed: Option<u64>) -> (Vec<f64>, ()) {
        let s = self.plant.initial_state();
        self.state = Some(s);
        self.elapsed = 0;
        (self.plant.observe(&s).to_vec(), ())
    }
    fn step(&mut self, action: &Vec<f64>) -> Result<Step<Vec<f64>, ()>, RlError> {
        let s = self.state.ok_or(RlError::NeedsReset(
            "before reset, after a terminal state or after the time limit",
        ))?;
        if !self.action_space.contains(action) {
            return Err(RlError::InvalidAction {
                reason: format!(
                    "{action:?} is not one force in [−{b}, {b}] N",
                    b = self.plant.params().force_bound()
                ),
            });
        }
        let step = self.plant.step(&s, action[0]);
        self.elapsed += 1;
        let truncated = !step.terminated && self.elapsed >= self.plant.params().horizon();
        self.state = if step.terminated || truncated {
            None
        } else {
            Some(step.state)
        };
        Ok(Step {
            obs: self.plant.observe(&step.state).to_vec(),
            reward: step.reward,
            terminated: step.terminated,
            truncated,
            info: (),
        })
    }
}

/// The policy features `q(s)` of the linear policy `u = Σ_i p_i q_i(s)` (paper §5.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PolicyFeatures {
    /// The paper's 14 (docs/design.md §5), with `θ` wrapped to `(−π, π]`: `sign θ`, `sign θ̇`,
    /// `sign θ · sign θ̇`, `exp(−x² / (2σ²))` (`σ` = [`FEATURE_SIGMA`]), and the 10 indicators
    /// of the segment containing `x` (the track's segments `[−1 + 0.2k, −1 + 0.2(k + 1))`,
    /// beyond the ends counted to the end segments). `sign 0 = 0`.
    #[default]
    Paper,
    /// The paper's 14 and 9 more for swing-up and catch (23): with the gate
    /// `g = 1` iff `cos θ < −cos 30°` (within 30° of upright), `φ = θ − π` wrapped to
    /// `(−π, π]` the angle error from upright and `e = l θ̇² / (2g) − cos θ` the pendulum's
    /// energy in the cart's frame in units of `m g l` (with the design plant's `l = 0.5`,
    /// `g = 9.81`; 1 upright at rest): `(1 − g) sign(θ̇ cos θ)` and `(1 − g) e sign(θ̇ cos θ)`
    /// (energy pumping away from the top, `dE/dt = −m l ẍ θ̇ cos θ`: together they express
    /// `k (E* − E) sign(θ̇ cos θ)` for any gain and target), the linear catch terms `g φ`,
    /// `g θ̇`, `g x`, `g ẋ`, the global `x`, `ẋ` (centring), and an edge guard
    /// `−sign(ẋ) · 1[x ẋ > 0 and |x| + ẋ² / (2a) ≥ 0.7 m]` with `a = 60 N / 7 kg` (the cart moves
    /// outwards and would pass 0.7 m before a full 60 N brake stops it; a large positive
    /// weight brakes).
    Rich,
}

/// The rich class's names; the paper's 14 are its first 14.
const RICH_NAMES: [&str; 23] = [
    "sign_theta",
    "sign_theta_dot",
    "sign_theta_sign_theta_dot",
    "centre_exp",
    "segment_0",
    "segment_1",
    "segment_2",
    "segment_3",
    "segment_4",
    "segment_5",
    "segment_6",
    "segment_7",
    "segment_8",
    "segment_9",
    "pump_sign",
    "pump_energy",
    "catch_angle",
    "catch_theta_dot",
    "catch_x",
    "catch_x_dot",
    "x",
    "x_dot",
    "edge_brake",
];

/// The rod length and gravity of the design plant, for the energy feature of
/// [`PolicyFeatures::Rich`].
const FEATURE_LENGTH: f64 = 0.5;
const FEATURE_GRAVITY: f64 = 9.81;
/// The edge guard of [`PolicyFeatures::Rich`]: full-bound deceleration 60 N / 7 kg (m/s²) and
/// the distance from the middle (m) not to be passed.
const FEATURE_BRAKE_DECELERATION: f64 = 60.0 / 7.0;
const FEATURE_BRAKE_DISTANCE: f64 = 0.7;

/// `cos 30°`: the catch gate of [`PolicyFeatures::Rich`] opens for `cos θ < −cos 30°`.
const CATCH_GATE_COS: f64 = 0.866_025_403_784_438_6;

impl PolicyFeatures {
    /// Number of features (14 or 23).
    pub fn dim(self) -> usize {
        self.names().len()
    }

    /// The features' names, in order.
    pub fn names(self) -> &'static [&'static str] {
        match self {
            PolicyFeatures::Paper => &RICH_NAMES[..14],
            PolicyFeatures::Rich => &RICH_NAMES,
        }
    }

    /// Writes `q(obs)` into `out`. Errors: `out.len() != self.dim()`.
    pub fn features(self, obs: &Observation, out: &mut [f64]) -> Result<(), EnvError> {
        if out.len() != self.dim() {
            return Err(EnvError::param(
                "feature buffer length",
                out.len(),
                format!("the {self:?} features need a buffer of {}", self.dim()),
            ));
        }
        let (x, x_dot, c, w) = (obs[0], obs[1], obs[2], obs[4]);
        let theta = wrapped_angle(obs);
        let (st, sw) = (sgn(theta), sgn(w));
        out[0] = st;
        out[1] = sw;
        out[2] = st * sw;
        out[3] = (-x * x / (2.0 * FEATURE_SIGMA * FEATURE_SIGMA)).exp();
        let k = ((x + 1.0) * 5.0)
            .floor()
            .clamp(0.0, (NUM_SEGMENTS - 1) as f64) as usize;
        out[4..14].fill(0.0);
        out[4 + k] = 1.0;
        if self == PolicyFeatures::Rich {
            let gate = if c < -CATCH_GATE_COS { 1.0 } else { 0.0 };
            let phi = if theta > 0.0 { theta - PI } else { theta + PI };
            // sign(θ̇ cos θ), with −1 at θ̇ cos θ = 0 so that the pumping starts a pendulum at
            // rest (the push along −sign is +x).
            let pump = (1.0 - gate) * if w * c > 0.0 { 1.0 } else { -1.0 };
            out[14] = pump;
            out[15] = pump * (FEATURE_LENGTH * w * w / (2.0 * FEATURE_GRAVITY) - c);
            out[16] = gate * phi;
            out[17] = gate * w;
            out[18] = gate * x;
            out[19] = gate * x_dot;
            out[20] = x;
            out[21] = x_dot;
            let stopping = x_dot * x_dot / (2.0 * FEATURE_BRAKE_DECELERATION);
            out[22] = if x * x_dot > 0.0 && x.abs() + stopping >= FEATURE_BRAKE_DISTANCE {
                -sgn(x_dot)
            } else {
                0.0
            };
        }
        Ok(())
    }
}

/// The MRF kernel of the swing-up (docs/design.md §5): `K((s_i, u_i), (s_j, u_j)) = 1` iff
/// `|x_i − x_j| ≤ dx`, `θ_i θ_j ≥ 0`, `θ̇_i θ̇_j ≥ 0` and `|u_i − u_j| ≤ du`, else 0, with `θ`
/// wrapped to `(−π, π]` from the observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartPoleKernel {
    /// Position width (m; 0.2 by default).
    pub dx: f64,
    /// Force width (N; 5 by default).
    pub du: f64,
}

impl Default for CartPoleKernel {
    fn default() -> Self {
        CartPoleKernel { dx: 0.2, du: 5.0 }
    }
}

impl CartPoleKernel {
    /// A kernel with widths `dx ≥ 0` and `du ≥ 0` (finite).
    pub fn new(dx: f64, du: f64) -> Result<Self, EnvError> {
        for (name, v) in [("dx", dx), ("du", du)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(EnvError::param(
                    name,
                    v,
                    "a kernel width must be finite and ≥ 0",
                ));
            }
        }
        Ok(CartPoleKernel { dx, du })
    }

    /// `K((obs_i, u_i), (obs_j, u_j))` ∈ {0, 1}; observations `[x, ẋ, cos θ, sin θ, θ̇]`.
    pub fn value(&self, obs_i: &Observation, u_i: f64, obs_j: &Observation, u_j: f64) -> f64 {
        let close = (obs_i[0] - obs_j[0]).abs() <= self.dx
            && angle_sign(obs_i) * angle_sign(obs_j) >= 0.0
            && obs_i[4] * obs_j[4] >= 0.0
            && (u_i - u_j).abs() <= self.du;
        if close { 1.0 } else { 0.0 }
    }
}

/// Gains of the [`ReferenceController`] (SI units); the defaults are the result of the grid
/// search described in the module docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceGains {
    /// Energy pumping gain (N/J): the swing-up force is `pump (E* − E_p)` along
    /// `−sign(θ̇ cos θ)`.
    pub pump: f64,
    /// The energy target `E* = energy_ratio · m g l` (1: just enough to reach the top at rest).
    pub energy_ratio: f64,
    /// Centring during the swing-up: `−centre_position · x` (N/m).
    pub centre_position: f64,
    /// Centring during the swing-up: `−centre_velocity · ẋ` (N s/m).
    pub centre_velocity: f64,
    /// The catch takes over within this angle of upright (rad).
    pub catch_angle: f64,
    /// Catch: `−angle · φ` (N/rad), `φ = θ − π` wrapped.
    pub angle: f64,
    /// Catch: `−rate · θ̇` (N s/rad).
    pub rate: f64,
    /// Catch: `+position · x` (N/m; positive: a cart off centre first moves further out so
    /// that the pendulum leans back towards the middle).
    pub position: f64,
    /// Catch: `+velocity · ẋ` (N s/m).
    pub velocity: f64,
    /// Fraction of the local Coulomb force added along the motion (along the command at rest).
    pub friction_compensation: f64,
    /// Braking: when the cart moves outwards and would reach this distance from the middle
    /// (m) before stopping under a full-bound deceleration, it brakes with the full bound.
    pub brake_distance: f64,
}

impl Default for ReferenceGains {
    /// The gains found by the grid search of the module docs.
    fn default() -> Self {
        ReferenceGains {
            pump: 6.0,
            energy_ratio: 1.5,
            centre_position: 55.0,
            centre_velocity: 10.0,
            catch_angle: 1.0,
            angle: 280.5,
            rate: 57.7,
            position: 33.1,
            velocity: 39.2,
            friction_compensation: 1.0,
            brake_distance: 0.7,
        }
    }
}

/// A hand-designed swing-up controller for scale: energy pumping to
/// the upright energy with centring of the cart, a linear catch near the top, and Coulomb
/// friction compensation from the plant's layout (module docs).
#[derive(Debug, Clone)]
pub struct ReferenceController {
    gains: ReferenceGains,
    plant: CartPoleSwingUp,
}

impl ReferenceController {
    /// The controller with the default (tuned) gains for `plant`.
    pub fn new(plant: &CartPoleSwingUp) -> Self {
        Self::with_gains(plant, ReferenceGains::default())
    }

    /// The controller with `gains` for `plant`.
    pub fn with_gains(plant: &CartPoleSwingUp, gains: ReferenceGains) -> Self {
        ReferenceController {
            gains,
            plant: plant.clone(),
        }
    }

    /// The gains.
    pub fn gains(&self) -> &ReferenceGains {
        &self.gains
    }

    /// The force for observation `[x, ẋ, cos θ, sin θ, θ̇]`, within the plant's bound.
    pub fn action(&self, obs: &Observation) -> f64 {
        let k = &self.gains;
        let p = self.plant.params();
        let (x, x_dot, c, w) = (obs[0], obs[1], obs[2], obs[4]);
        let theta = wrapped_angle(obs);
        // φ = θ − π wrapped to (−π, π]: the angle from upright.
        let phi = if theta > 0.0 { theta - PI } else { theta + PI };
        let command = if phi.abs() < k.catch_angle {
            -k.angle * phi - k.rate * w + k.position * x + k.velocity * x_dot
        } else {
            let (m, l, g) = (p.pole_mass(), p.length(), p.gravity());
            // The pendulum's energy in the cart's frame, E_p = ½ m l² θ̇² − m g l cos θ:
            // dE_p/dt = −m l ẍ θ̇ cos θ, so accelerating along −sign(θ̇ cos θ) pumps.
            let e = 0.5 * m * l * l * w * w - m * g * l * c;
            let target = k.energy_ratio * m * g * l;
            // At rest hanging (θ̇ cos θ = 0) this kicks along +x to start the swing.
            let dir = if w * c > 0.0 { -1.0 } else { 1.0 };
            k.pump * (target - e) * dir - k.centre_position * x - k.centre_velocity * x_dot
        };
        let bound = p.force_bound();
        // Stopping distance under the full bound alone, ẋ² / (2 u_max / (M + m)).
        let stopping = x_dot * x_dot * (p.cart_mass() + p.pole_mass()) / (2.0 * bound);
        if x * x_dot > 0.0 && x.abs() + stopping >= k.brake_distance {
            return -bound.copysign(x_dot);
        }
        let fc = self.plant.friction_at(x);
        let motion = if x_dot != 0.0 { x_dot } else { command };
        self.plant
            .clip(command + k.friction_compensation * fc * sgn(motion))
    }

    /// Runs one episode of the plant under this controller.
    pub fn run(&self) -> CartPoleEpisode {
        self.plant.run(|obs| self.action(obs))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tanh_matches_the_library() {
        let mut z = 1e-12;
        while z < 50.0 {
            for v in [z, -z, 0.999 * z, 1.001 * z] {
                let (a, b) = (tanh(v), v.tanh());
                assert!((a - b).abs() <= 1e-12 * b.abs(), "{v}: {a} vs {b}");
            }
            z *= 1.1;
        }
        assert_eq!(tanh(0.0), 0.0);
        assert_eq!(tanh(1e3), 1.0);
        assert_eq!(tanh(-1e3), -1.0);
    }
}
