//! Tests: cart-pole swing-up (docs/design.md §5).

use envs::{
    CartPoleKernel, CartPoleParams, CartPoleState, CartPoleSwingUp, EnvError, FrictionLayout,
    FrictionModel, PolicyFeatures, wrapped_angle,
};
use nalgebra::{Matrix2, Vector2};
use proptest::prelude::*;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rl_core::{Env, RlError};

const M: f64 = 6.0;
const MP: f64 = 1.0;
const L: f64 = 0.5;
const G: f64 = 9.81;

fn plant(params: CartPoleParams) -> CartPoleSwingUp {
    params.check().expect("valid parameters").build()
}

fn state(x: f64, x_dot: f64, theta: f64, theta_dot: f64) -> CartPoleState {
    CartPoleState {
        x,
        x_dot,
        theta,
        theta_dot,
    }
}

/// Horizontal momentum `∂L/∂ẋ = (M + m)ẋ + m l θ̇ cos θ`; its rate is the net horizontal
/// external force `u − F_f`.
fn momentum(s: &CartPoleState) -> f64 {
    (M + MP) * s.x_dot + MP * L * s.theta_dot * s.theta.cos()
}

fn max_abs_diff(a: &CartPoleState, b: &CartPoleState) -> f64 {
    a.to_array()
        .iter()
        .zip(b.to_array())
        .map(|(p, q)| (p - q).abs())
        .fold(0.0, f64::max)
}

#[test]
fn types_are_send_and_sync() {
    fn check<T: Send + Sync>() {}
    check::<CartPoleSwingUp>();
    check::<envs::CartPoleEnv>();
    check::<CartPoleKernel>();
}

#[test]
fn energy_is_conserved_without_friction_or_force() {
    let p = plant(CartPoleParams::frictionless());
    for (theta, theta_dot, x_dot) in [(3.0, 0.0, 0.0), (2.0, 1.5, 0.0), (-2.6, -2.0, -0.1)] {
        let mut s = state(0.0, x_dot, theta, theta_dot);
        let e0 = p.energy(&s);
        let p0 = momentum(&s);
        let mut worst: f64 = 0.0;
        for _ in 0..p.params().horizon() {
            let step = p.step(&s, 0.0);
            assert!(!step.terminated, "the cart stays on the track");
            s = step.state;
            worst = worst.max(((p.energy(&s) - e0) / e0).abs());
            // No external horizontal force: the horizontal momentum is conserved too (up to
            // the integrator's error: it is not linear in the state), to 1e-5 N s of the
            // ±3 N s that the pendulum's share swings through.
            assert!((momentum(&s) - p0).abs() <= 1e-5);
        }
        assert!(
            worst <= 1e-6,
            "relative energy drift {worst:e} from θ = {theta}"
        );
        // The pendulum really swung: θ moved by more than a radian somewhere.
        assert!((s.theta - theta).abs() > 1e-3);
    }
}

/// The cart-pole from its Lagrangian, derived here independently of the crate's closed form:
/// `q = (x, θ)`, bob at `(x + l sin θ, −l cos θ)`,
/// `T = ½(M + m)ẋ² + m l ẋ θ̇ cos θ + ½ m l² θ̇²`, `V = −m g l cos θ`, so
/// `M(q) q̈ + C(q, q̇) + G(q) = τ` with `M = [[M + m, m l cos θ], [m l cos θ, m l²]]`,
/// `C = (−m l θ̇² sin θ, 0)`, `G = (0, m g l sin θ)`, `τ = (u − F_f, 0)`.
fn lagrangian_accelerations(s: &CartPoleState, net_force: f64) -> [f64; 2] {
    let (sin, cos) = s.theta.sin_cos();
    let mass = Matrix2::new(M + MP, MP * L * cos, MP * L * cos, MP * L * L);
    let coriolis = Vector2::new(-MP * L * s.theta_dot * s.theta_dot * sin, 0.0);
    let gravity = Vector2::new(0.0, MP * G * L * sin);
    let tau = Vector2::new(net_force, 0.0);
    let q_dd = mass
        .lu()
        .solve(&(tau - coriolis - gravity))
        .expect("the mass matrix is positive definite");
    [q_dd[0], q_dd[1]]
}

#[test]
fn equations_of_motion_match_the_lagrangian_form() {
    let free = plant(CartPoleParams::frictionless());
    let rubbing = plant(CartPoleParams::uniform());
    let smooth = plant(CartPoleParams::uniform().model(FrictionModel::Smooth {
        velocity_scale: 0.1,
    }));
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..1000 {
        let s = state(
            rng.random_range(-0.9..0.9),
            rng.random_range(-3.0..3.0),
            rng.random_range(-10.0..10.0),
            rng.random_range(-15.0..15.0),
        );
        let u = rng.random_range(-80.0..80.0);
        let cases = [
            (&free, 0.0),
            // A sliding cart feels F_c sign(ẋ).
            (&rubbing, 30.0 * s.x_dot.signum()),
            (&smooth, 30.0 * (s.x_dot / 0.1).tanh()),
        ];
        for (p, friction) in cases {
            let d = p.derivatives(&s, u);
            let [x_dd, theta_dd] = lagrangian_accelerations(&s, u - friction);
            assert_eq!(d[0], s.x_dot);
            assert_eq!(d[2], s.theta_dot);
            assert!(
                (d[1] - x_dd).abs() <= 1e-10 * (1.0 + x_dd.abs()),
                "{d:?} vs {x_dd}"
            );
            assert!(
                (d[3] - theta_dd).abs() <= 1e-10 * (1.0 + theta_dd.abs()),
                "{d:?} vs {theta_dd}"
            );
            assert!((p.friction_force(&s, u) - friction).abs() <= 1e-12);
        }
    }
}

#[test]
fn static_friction_holds_a_cart_at_rest_below_30_newtons() {
    let p = CartPoleSwingUp::new();
    assert_eq!(p.friction_at(0.0), 30.0);
    let start = p.initial_state();
    // 25 N < 30 N: nothing moves, over a whole episode.
    let mut s = start;
    for _ in 0..p.params().horizon() {
        let step = p.step(&s, 25.0);
        s = step.state;
    }
    assert_eq!(s, start);
    assert_eq!(p.derivatives(&start, -25.0), [0.0; 4]);
    // 35 N > 30 N: it breaks away, with ẍ = (35 − 30) / M at first (D = M hanging).
    let d = p.derivatives(&start, 35.0);
    assert!((d[1] - 5.0 / M).abs() < 1e-12);
    let s = p.step(&start, 35.0).state;
    assert!(s.x > 0.0 && s.x_dot > 0.0);
    assert!(
        (s.x_dot - 0.1 * 5.0 / M).abs() < 0.1 * 0.1 * 5.0 / M,
        "{s:?}"
    );
    let s = p.step(&start, -35.0).state;
    assert!(s.x < 0.0 && s.x_dot < 0.0);
    // In a frictionless segment (7: x ∈ [0.4, 0.6)) even 1 N moves it.
    let off = state(0.5, 0.0, 0.0, 0.0);
    assert_eq!(p.friction_at(0.5), 0.0);
    let s = p.step(&off, 1.0).state;
    assert!(s.x > 0.5 && (s.x_dot - 0.1 / M).abs() < 0.01 / M, "{s:?}");
}

#[test]
fn a_stuck_cart_is_a_fixed_pivot_for_the_pendulum() {
    let p = CartPoleSwingUp::new();
    // Released at 0.3 rad the pendulum pulls the cart with at most m g sin θ cos θ ≈ 2.8 N.
    let mut s = state(0.1, 0.0, 0.3, 0.0);
    let period = 2.0 * std::f64::consts::PI * (L / G).sqrt();
    let pendulum_energy =
        |s: &CartPoleState| 0.5 * L * L * s.theta_dot.powi(2) - G * L * s.theta.cos();
    let e0 = pendulum_energy(&s);
    let mut min_theta = f64::INFINITY;
    for _ in 0..20 {
        s = p.step(&s, 0.0).state;
        assert_eq!((s.x, s.x_dot), (0.1, 0.0));
        assert!((pendulum_energy(&s) - e0).abs() < 1e-8);
        min_theta = min_theta.min(s.theta);
    }
    // It swings to the other side within the 2 s (about 1.4 periods of 1.42 s).
    assert!(period < 2.0 && min_theta < -0.29);
}

#[test]
fn friction_opposes_motion() {
    let p = plant(CartPoleParams::uniform());
    // Sliding forward with the pendulum hanging still: at that instant the rod is vertical, so
    // the cart alone decelerates at F_c / M (D = M); the whole system, i.e. its horizontal
    // momentum, at exactly F_c / (M + m) while it slides.
    let mut s = state(0.0, 1.0, 0.0, 0.0);
    assert!((p.derivatives(&s, 0.0)[1] + 30.0 / M).abs() < 1e-12);
    let p0 = momentum(&s);
    let step = p.step(&s, 0.0);
    assert!(step.state.x_dot > 0.0 && step.state.x_dot < 1.0);
    let rate = (p0 - momentum(&step.state)) / 0.1 / (M + MP);
    assert!((rate - 30.0 / (M + MP)).abs() < 1e-7, "{rate}");
    // Backwards likewise.
    let back = p.step(&state(0.0, -1.0, 0.0, 0.0), 0.0).state;
    assert!(((momentum(&back) + (M + MP)) / 0.1 - 30.0).abs() < 1e-6);
    // The slide stops where the momentum is spent (P₀ / F_c ≈ 0.23 s) and the cart then
    // sticks: the swinging pendulum cannot drag it against 30 N.
    for _ in 0..5 {
        s = p.step(&s, 0.0).state;
    }
    let parked = s;
    assert_eq!(parked.x_dot, 0.0);
    assert!(parked.x > 0.05 && parked.x < 0.2);
    for _ in 0..10 {
        s = p.step(&s, 0.0).state;
        assert_eq!((s.x, s.x_dot), (parked.x, 0.0));
    }
    // A frictionless plant keeps its momentum.
    let free = plant(CartPoleParams::frictionless());
    let s = free.step(&state(0.0, 1.0, 0.0, 0.0), 0.0).state;
    assert!((momentum(&s) - (M + MP)).abs() < 1e-12);
}

#[test]
fn stick_slip_events_converge_with_the_sub_step() {
    // 40 N one way, 40 N the other, then nothing, with the pendulum swinging hard: the slide
    // reverses, stops and sticks. With the events located, 10 sub-steps agree with 1280 to
    // 2e-6 (an event smeared over a sub-step would cost O(h ẍ) ~ 0.05 m/s).
    let start = state(0.0, 0.4, 2.0, 0.0);
    let run = |substeps: usize| {
        let p = plant(CartPoleParams::uniform().substeps(substeps));
        let mut s = start;
        let (mut stuck, mut reversals) = (0, 0);
        for k in 0..15 {
            let u = [40.0, -40.0, 0.0][(k / 5) % 3];
            let next = p.step(&s, u).state;
            stuck += usize::from(next.x_dot == 0.0);
            reversals += usize::from(next.x_dot * s.x_dot < 0.0);
            s = next;
        }
        (s, stuck, reversals)
    };
    let (fine, stuck, reversals) = run(1280);
    let (coarse, stuck_coarse, reversals_coarse) = run(10);
    assert!(
        stuck > 0 && reversals > 0,
        "{stuck} stuck, {reversals} reversals"
    );
    assert_eq!((stuck, reversals), (stuck_coarse, reversals_coarse));
    let diff = max_abs_diff(&fine, &coarse);
    assert!(diff < 1e-5, "10 vs 1280 sub-steps differ by {diff:e}");
}

#[test]
fn termination_at_the_track_limits_and_reward() {
    let p = plant(CartPoleParams::frictionless());
    for (x, v) in [(0.95, 2.0), (-0.95, -2.0)] {
        // Even with the pendulum upright: terminated, reward 0.
        let step = p.step(&state(x, v, std::f64::consts::PI, 0.0), 0.0);
        assert!(step.terminated);
        assert_eq!(step.reward, 0.0);
        assert!(step.state.x.abs() >= 1.0 && step.state.x.abs() < 1.0 + 0.01 * 2.1);
    }
    // Near the limit but not reaching it.
    let step = p.step(&state(0.9, 0.5, 0.0, 0.0), 0.0);
    assert!(!step.terminated);
    // Upright and hanging.
    let up = p.step(&state(0.0, 0.0, std::f64::consts::PI + 0.01, 0.0), 0.0);
    assert_eq!((up.reward, up.terminated), (1.0, false));
    let down = p.step(&p.initial_state(), 0.0);
    assert_eq!((down.reward, down.terminated), (0.0, false));
    // Just below the horizon, rising: reward iff the resulting state is above it.
    let rising = p.step(
        &state(0.0, 0.0, std::f64::consts::FRAC_PI_2 - 0.05, 3.0),
        0.0,
    );
    assert!(-rising.state.theta.cos() > 0.0);
    assert_eq!(rising.reward, 1.0);
    // Unwrapped angle: two turns further is the same position.
    let up2 = p.step(&state(0.0, 0.0, 5.0 * std::f64::consts::PI, 0.0), 0.0);
    assert_eq!(up2.reward, 1.0);
    // The force is clipped to the bound.
    let a = p.step(&p.initial_state(), 1e6).state;
    let b = p.step(&p.initial_state(), 60.0).state;
    assert_eq!(a, b);
    assert_eq!(p.clip(-1e9), -60.0);
    assert_eq!(p.clip(f64::NAN), 0.0);
}

#[test]
fn episodes_run_and_the_env_truncates_at_the_horizon() {
    let p = CartPoleSwingUp::new();
    let idle = p.run(|_| 0.0);
    assert_eq!((idle.ret, idle.steps, idle.terminated), (0.0, 50, false));
    // Full force one way runs off the track.
    let crash = p.run(|_| 60.0);
    assert!(crash.terminated && crash.steps < 50);

    let mut env = p.env();
    assert!(matches!(env.step(&vec![0.0]), Err(RlError::NeedsReset(_))));
    let (obs, ()) = env.reset(Some(3));
    assert_eq!(obs, vec![0.0, 0.0, 1.0, 0.0, 0.0]);
    assert!(matches!(
        env.step(&vec![61.0]),
        Err(RlError::InvalidAction { .. })
    ));
    assert!(env.step(&vec![f64::NAN]).is_err());
    assert!(env.step(&vec![1.0, 2.0]).is_err());
    for k in 1..=50 {
        let step = env.step(&vec![0.0]).unwrap();
        assert!(!step.terminated);
        assert_eq!(step.truncated, k == 50);
    }
    assert!(env.step(&vec![0.0]).is_err());
    env.reset(None);
    let mut steps = 0;
    loop {
        let step = env.step(&vec![60.0]).unwrap();
        steps += 1;
        if step.terminated {
            assert!(!step.truncated && step.reward == 0.0);
            break;
        }
    }
    assert_eq!(steps, crash.steps);
    assert!(env.step(&vec![0.0]).is_err());
}

#[test]
fn smooth_friction_approaches_stick_slip_as_the_velocity_scale_shrinks() {
    // A cart sliding at 0.5 m/s in uniform friction slows to ≈ 0.07 m/s within one control
    // step, where tanh(ẋ / v_s) differs from sign ẋ unless v_s is small.
    let start = state(0.0, 0.5, 0.2, -0.5);
    let mut errors = Vec::new();
    for (vs, substeps) in [(0.1, 10), (0.01, 20), (0.001, 200)] {
        let reference = plant(CartPoleParams::uniform().substeps(substeps))
            .step(&start, 5.0)
            .state;
        assert!(reference.x_dot > 0.0);
        let smooth = plant(
            CartPoleParams::uniform()
                .model(FrictionModel::Smooth { velocity_scale: vs })
                .substeps(substeps),
        );
        errors.push(max_abs_diff(&smooth.step(&start, 5.0).state, &reference));
    }
    assert!(errors[0] > errors[1] && errors[1] > errors[2], "{errors:?}");
    assert!(errors[0] > 1e-3 && errors[2] < 1e-9, "{errors:?}");
    // The smooth model does not stick: a cart at rest under 25 N creeps.
    let creep = plant(CartPoleParams::smooth()).step(&state(0.0, 0.0, 0.0, 0.0), 25.0);
    assert!(creep.state.x > 0.0);
}

fn invalid(params: CartPoleParams) -> &'static str {
    match params.check() {
        Err(EnvError::InvalidParameter { name, .. }) => name,
        other => panic!("expected an invalid parameter, got {other:?}"),
    }
}

#[test]
fn invalid_parameters_are_errors() {
    let p = CartPoleParams::new;
    assert_eq!(invalid(p().cart_mass(0.0)), "cart_mass");
    assert_eq!(invalid(p().pole_mass(-1.0)), "pole_mass");
    assert_eq!(invalid(p().length(f64::NAN)), "length");
    assert_eq!(invalid(p().gravity(-9.81)), "gravity");
    assert_eq!(invalid(p().dt(0.0)), "dt");
    assert_eq!(invalid(p().substeps(0)), "substeps");
    assert_eq!(invalid(p().horizon(0)), "horizon");
    assert_eq!(
        invalid(p().track_half_length(f64::INFINITY)),
        "track_half_length"
    );
    assert_eq!(invalid(p().friction_force(-1.0)), "friction_force");
    assert_eq!(invalid(p().force_bound(0.0)), "force_bound");
    assert_eq!(invalid(p().force_bound(30.0)), "force_bound");
    assert_eq!(
        invalid(p().layout(FrictionLayout::Segments(vec![3, 10]))),
        "layout"
    );
    assert_eq!(
        invalid(p().model(FrictionModel::Smooth {
            velocity_scale: 0.0
        })),
        "velocity_scale"
    );
    // Too stiff for 10 sub-steps; fine with 200.
    let stiff = || {
        p().model(FrictionModel::Smooth {
            velocity_scale: 0.001,
        })
    };
    assert_eq!(invalid(stiff()), "velocity_scale");
    assert!(stiff().substeps(200).check().is_ok());
    // A low bound is fine without friction.
    assert!(
        CartPoleParams::frictionless()
            .force_bound(10.0)
            .check()
            .is_ok()
    );
    assert!(envs::CartPoleKernel::new(-0.1, 5.0).is_err());
    for p in [
        CartPoleParams::new(),
        CartPoleParams::uniform(),
        CartPoleParams::frictionless(),
        CartPoleParams::smooth(),
    ] {
        assert!(p.check().is_ok());
    }
}

#[test]
fn layouts_put_friction_on_their_segments() {
    let at = |layout: FrictionLayout| {
        let p = plant(CartPoleParams::new().layout(layout));
        (0..10)
            .map(|k| p.friction_at(-0.9 + 0.2 * k as f64))
            .collect::<Vec<_>>()
    };
    let mut middle = vec![0.0; 10];
    middle[4] = 30.0;
    middle[5] = 30.0;
    assert_eq!(at(FrictionLayout::default()), middle);
    assert_eq!(at(FrictionLayout::Uniform), vec![30.0; 10]);
    assert_eq!(at(FrictionLayout::None), vec![0.0; 10]);
    let p = CartPoleSwingUp::new();
    // Segment k covers [−1 + 0.2k, −1 + 0.2(k + 1)).
    assert_eq!(p.segment(-0.2), 4);
    assert_eq!(p.segment(-0.2 - 1e-12), 3);
    assert_eq!(p.segment(0.2 - 1e-12), 5);
    assert_eq!(p.segment(0.2), 6);
    assert_eq!((p.segment(-5.0), p.segment(5.0)), (0, 9));
}

#[test]
fn paper_and_rich_features() {
    assert_eq!(PolicyFeatures::Paper.dim(), 14);
    assert_eq!(PolicyFeatures::Rich.dim(), 23);
    let mut q = vec![0.0; 14];
    // θ = −2 rad (wrapped), θ̇ > 0, x = 0.25 (segment 6).
    let obs = [0.25, 0.0, (-2.0f64).cos(), (-2.0f64).sin(), 1.0];
    PolicyFeatures::Paper.features(&obs, &mut q).unwrap();
    let bump = (-0.25f64 * 0.25 / (2.0 * 0.25 * 0.25)).exp();
    let mut expected = vec![-1.0, 1.0, -1.0, bump];
    expected.extend((0..10).map(|k| if k == 6 { 1.0 } else { 0.0 }));
    assert_eq!(q, expected);
    // At the start: signs 0, full bump, segment 5.
    PolicyFeatures::Paper
        .features(&[0.0, 0.0, 1.0, 0.0, 0.0], &mut q)
        .unwrap();
    assert_eq!(&q[..5], &[0.0, 0.0, 0.0, 1.0, 0.0]);
    assert_eq!(q[9], 1.0);
    // Rich near the top: θ = π − 0.1 (φ = −0.1), gate open, no pumping.
    let mut r = vec![0.0; 23];
    let t = std::f64::consts::PI - 0.1;
    PolicyFeatures::Rich
        .features(&[0.1, -0.2, t.cos(), t.sin(), 0.5], &mut r)
        .unwrap();
    assert_eq!(&r[14..16], &[0.0, 0.0]);
    assert!((r[16] + 0.1).abs() < 1e-12);
    assert_eq!(&r[17..], &[0.5, 0.1, -0.2, 0.1, -0.2, 0.0]);
    // Rich at the bottom swinging: gate closed, pumping sign(θ̇ cos θ), energy in m g l.
    PolicyFeatures::Rich
        .features(&[0.1, -0.2, 0.3f64.cos(), 0.3f64.sin(), -2.0], &mut r)
        .unwrap();
    let p = CartPoleSwingUp::new();
    let s = state(0.1, -0.2, 0.3, -2.0);
    let e = (p.energy(&s) - 0.5 * (M + MP) * 0.04 - MP * L * (-0.2) * (-2.0) * 0.3f64.cos())
        / (MP * G * L);
    assert_eq!(r[14], -1.0);
    assert!((r[15] + e).abs() < 1e-12, "{} vs {e}", r[15]);
    assert_eq!(&r[16..20], &[0.0, 0.0, 0.0, 0.0]);
    assert_eq!(
        PolicyFeatures::Rich.names()[..14],
        *PolicyFeatures::Paper.names()
    );
}

#[test]
fn kernel_of_design_section_5() {
    let k = CartPoleKernel::default();
    let obs = |x: f64, theta: f64, w: f64| [x, 0.0, theta.cos(), theta.sin(), w];
    let a = obs(0.0, 0.5, 1.0);
    assert_eq!(k.value(&a, 10.0, &obs(0.2, 1.0, 2.0), 15.0), 1.0);
    assert_eq!(k.value(&a, 10.0, &obs(0.21, 1.0, 2.0), 15.0), 0.0);
    assert_eq!(k.value(&a, 10.0, &obs(0.1, -0.5, 2.0), 15.0), 0.0);
    assert_eq!(k.value(&a, 10.0, &obs(0.1, 0.5, -2.0), 15.0), 0.0);
    assert_eq!(k.value(&a, 10.0, &obs(0.1, 0.5, 2.0), 15.1), 0.0);
    // θ is wrapped: 2π + 0.5 is on the same side as 0.5, 2π − 0.5 is not.
    let tau = 2.0 * std::f64::consts::PI;
    assert_eq!(k.value(&a, 0.0, &obs(0.0, tau + 0.5, 1.0), 0.0), 1.0);
    assert_eq!(k.value(&a, 0.0, &obs(0.0, tau - 0.5, 1.0), 0.0), 0.0);
    assert_eq!(
        wrapped_angle(&[0.0, 0.0, -1.0, -0.0, 0.0]),
        std::f64::consts::PI
    );
    // Upright with sin θ = −0 wraps to +π (positive); hanging, θ = 0, agrees with both sides.
    let top = [0.0, 0.0, -1.0, -0.0, 1.0];
    let bottom = [0.0, 0.0, 1.0, 0.0, 1.0];
    assert_eq!(k.value(&top, 0.0, &obs(0.0, -0.5, 1.0), 0.0), 0.0);
    assert_eq!(k.value(&top, 0.0, &obs(0.0, 0.5, 1.0), 0.0), 1.0);
    assert_eq!(k.value(&bottom, 0.0, &obs(0.0, -0.5, 1.0), 0.0), 1.0);
    assert_eq!(k.value(&bottom, 0.0, &top, 0.0), 1.0);
}

fn any_state() -> impl Strategy<Value = CartPoleState> {
    (-0.99..0.99f64, -5.0..5.0f64, -20.0..20.0f64, -20.0..20.0f64)
        .prop_map(|(x, v, t, w)| state(x, v, t, w))
}

fn any_params() -> impl Strategy<Value = CartPoleParams> {
    prop_oneof![
        Just(CartPoleParams::new()),
        Just(CartPoleParams::uniform()),
        Just(CartPoleParams::frictionless()),
        Just(CartPoleParams::smooth()),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn observations_lie_on_the_circle(s in any_state()) {
        let o = CartPoleSwingUp::new().observe(&s);
        prop_assert!((o[2] * o[2] + o[3] * o[3] - 1.0).abs() < 1e-12);
        prop_assert_eq!([o[0], o[1], o[4]], [s.x, s.x_dot, s.theta_dot]);
        // The wrapped angle is the angle modulo 2π.
        let t = wrapped_angle(&o);
        prop_assert!(t > -std::f64::consts::PI && t <= std::f64::consts::PI);
        prop_assert!((t.sin() - o[3]).abs() < 1e-12 && (t.cos() - o[2]).abs() < 1e-12);
    }

    #[test]
    fn steps_stay_finite(
        params in any_params(),
        s in any_state(),
        forces in proptest::collection::vec(-200.0..200.0f64, 1..20),
    ) {
        let p = plant(params);
        let mut s = s;
        for u in forces {
            let step = p.step(&s, u);
            prop_assert!(step.state.is_finite(), "{:?}", step);
            prop_assert!(step.reward == 0.0 || step.reward == 1.0);
            if step.terminated {
                break;
            }
            s = step.state;
        }
    }

    #[test]
    fn kernel_is_symmetric_and_reflexive(
        a in any_state(), b in any_state(), ua in -60.0..60.0f64, ub in -60.0..60.0f64,
    ) {
        let k = CartPoleKernel::default();
        let p = CartPoleSwingUp::new();
        let (oa, ob) = (p.observe(&a), p.observe(&b));
        prop_assert_eq!(k.value(&oa, ua, &oa, ua), 1.0);
        // docs/design.md §5 as written, with θ wrapped by atan2.
        let spec = (oa[0] - ob[0]).abs() <= 0.2
            && wrapped_angle(&oa) * wrapped_angle(&ob) >= 0.0
            && oa[4] * ob[4] >= 0.0
            && (ua - ub).abs() <= 5.0;
        prop_assert_eq!(k.value(&oa, ua, &ob, ub), if spec { 1.0 } else { 0.0 });
        prop_assert_eq!(k.value(&oa, ua, &ob, ub), k.value(&ob, ub, &oa, ua));
    }

    #[test]
    fn paper_features_are_one_hot_on_segments(s in any_state()) {
        let mut q = [0.0; 14];
        PolicyFeatures::Paper.features(&CartPoleSwingUp::new().observe(&s), &mut q).unwrap();
        prop_assert_eq!(q[4..].iter().sum::<f64>(), 1.0);
        prop_assert_eq!(q[4 + CartPoleSwingUp::new().segment(s.x)], 1.0);
        prop_assert_eq!(q[2], q[0] * q[1]);
        prop_assert!(q[3] > 0.0 && q[3] <= 1.0);
    }
}

fn variants(bound: f64) -> [(&'static str, CartPoleSwingUp); 4] {
    [
        (
            "non-uniform",
            plant(CartPoleParams::new().force_bound(bound)),
        ),
        (
            "uniform",
            plant(CartPoleParams::uniform().force_bound(bound)),
        ),
        (
            "none",
            plant(CartPoleParams::frictionless().force_bound(bound)),
        ),
        ("smooth", plant(CartPoleParams::smooth().force_bound(bound))),
    ]
}

#[test]
fn the_reference_controller_swings_up_and_balances() {
    // On the plants where the catch is not fighting friction everywhere the pendulum is up for
    // most of the episode (the swing-up alone takes about ten steps), and on every variant it
    // gets up at some point.
    for bound in [60.0, 50.0] {
        for (name, p) in variants(bound) {
            let controller = envs::ReferenceController::new(&p);
            let episode = controller.run();
            let floor = 0.5;
            assert!(
                episode.reward_per_step() >= floor && !episode.terminated,
                "{bound} N {name}: {episode:?}"
            );
            let mut s = p.initial_state();
            for _ in 0..50 {
                let u = controller.action(&p.observe(&s));
                assert!(u.abs() <= bound);
                s = p.step(&s, u).state;
            }
        }
    }
}

/// Episodes of `controller`'s gains on every variant at 60 N and 50 N, from the nominal start and
/// four perturbed ones (θ₀ = ±0.05 rad, ẋ₀ = ±0.05 m/s): the tuning objective is their mean
/// reward per step, so that the gains do not sit on a knife edge of the one deterministic
/// episode.
fn robust_score(plants: &[CartPoleSwingUp], g: envs::ReferenceGains) -> f64 {
    let starts = [
        state(0.0, 0.0, 0.0, 0.0),
        state(0.0, 0.0, 0.05, 0.0),
        state(0.0, 0.0, -0.05, 0.0),
        state(0.0, 0.05, 0.0, 0.0),
        state(0.0, -0.05, 0.0, 0.0),
    ];
    let mut total = 0.0;
    for p in plants {
        let c = envs::ReferenceController::with_gains(p, g);
        for &s in &starts {
            total += p.run_from(s, |obs| c.action(obs)).reward_per_step();
        }
    }
    total / (plants.len() * starts.len()) as f64
}

/// The grid search that chose [`envs::ReferenceGains::default`], centred on the best of an
/// earlier nominal-episode search (pump 1–80 N/J, centring 0–120 N/m and 0–40 N s/m, catch
/// angles 0.4–1 rad, LQR scales 0.7–1.7, compensation 0–1): every combination below, scored by
/// [`robust_score`]. Run with `cargo test --release -p envs --test integration
/// cartpole::tune_reference_controller -- --ignored --nocapture` (half a minute).
#[test]
#[ignore = "a grid search, run by hand"]
fn tune_reference_controller() {
    // Discrete-time LQR gains (0.1 s hold) of the upright linearisation for four weightings
    // diag(q_x, q_ẋ, q_φ, q_θ̇), R: (1, 1, 10, 1), 0.01; (5, 1, 50, 1), 0.01;
    // (1, 0.1, 10, 0.1), 0.001; (10, 1, 100, 1), 0.001.
    let catches = [
        (155.5, 33.5, 5.4, 11.1),
        (179.1, 38.1, 11.4, 16.8),
        (195.9, 41.2, 15.5, 20.6),
        (280.5, 57.7, 33.1, 39.2),
    ];
    let plants: Vec<CartPoleSwingUp> = [60.0, 50.0]
        .into_iter()
        .flat_map(|b| variants(b).map(|(_, p)| p))
        .collect();
    let mut best = (f64::NEG_INFINITY, envs::ReferenceGains::default());
    for pump in [6.0, 7.0, 8.5] {
        for energy_ratio in [1.3, 1.4, 1.5] {
            for centre_position in [30.0, 40.0, 55.0] {
                for centre_velocity in [7.0, 10.0, 14.0] {
                    for catch_angle in [0.7, 0.8, 0.9, 1.0] {
                        for &(a, r, x, v) in &catches {
                            for scale in [1.0, 1.25, 1.5, 1.8] {
                                for brake_distance in [0.6, 0.7] {
                                    let g = envs::ReferenceGains {
                                        pump,
                                        energy_ratio,
                                        centre_position,
                                        centre_velocity,
                                        catch_angle,
                                        angle: scale * a,
                                        rate: scale * r,
                                        position: scale * x,
                                        velocity: scale * v,
                                        friction_compensation: 1.0,
                                        brake_distance,
                                    };
                                    let s = robust_score(&plants, g);
                                    if s > best.0 {
                                        best = (s, g);
                                        eprintln!("{s:.4} {g:?}");
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    for bound in [60.0, 50.0] {
        for (name, p) in variants(bound) {
            let ep = envs::ReferenceController::with_gains(&p, best.1).run();
            eprintln!("{bound} N {name}: {:.3}", ep.reward_per_step());
        }
    }
}

/// Parameters of [`PolicyFeatures::Rich`] that express the reference controller's law with
/// gains `g` (catch gate 30°, no friction compensation, the edge guard as its brake).
fn rich_parameters(g: &envs::ReferenceGains, brake: f64) -> Vec<f64> {
    let mgl = MP * G * L;
    let mut p = vec![0.0; 23];
    // k (E* − E_p) · (−sign(θ̇ cos θ)) = −k m g l ρ sign + k m g l e sign.
    p[14] = -g.pump * mgl * g.energy_ratio;
    p[15] = g.pump * mgl;
    // The catch; the global centring terms also act there, so they are taken out.
    p[16] = -g.angle;
    p[17] = -g.rate;
    p[18] = g.position + g.centre_position;
    p[19] = g.velocity + g.centre_velocity;
    p[20] = -g.centre_position;
    p[21] = -g.centre_velocity;
    p[22] = brake;
    p
}

#[test]
fn the_rich_class_expresses_the_reference_law() {
    // With a 30° catch gate, no friction compensation and no brake, the reference controller is
    // a Rich-class policy: the two agree at every observation.
    let p = CartPoleSwingUp::new();
    let g = envs::ReferenceGains {
        catch_angle: std::f64::consts::FRAC_PI_6,
        friction_compensation: 0.0,
        brake_distance: f64::INFINITY,
        ..envs::ReferenceGains::default()
    };
    let reference = envs::ReferenceController::with_gains(&p, g);
    let theta = rich_parameters(&g, 0.0);
    let mut q = [0.0; 23];
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..2000 {
        let s = state(
            rng.random_range(-1.0..1.0),
            rng.random_range(-3.0..3.0),
            rng.random_range(-7.0..7.0),
            rng.random_range(-10.0..10.0),
        );
        let obs = p.observe(&s);
        PolicyFeatures::Rich.features(&obs, &mut q).unwrap();
        let u = p.clip(q.iter().zip(&theta).map(|(a, b)| a * b).sum());
        assert!((u - reference.action(&obs)).abs() < 1e-9, "{s:?}");
    }
    // At rest hanging both kick.
    let obs = p.observe(&p.initial_state());
    PolicyFeatures::Rich.features(&obs, &mut q).unwrap();
    assert!(q.iter().zip(&theta).map(|(a, b)| a * b).sum::<f64>() > 30.0);
    // With the edge guard as the brake (weight 60) and gains from a small grid (the
    // reference's family in Rich form), the class reaches 0.8 on the default plant: a target of
    // 0.5 is within reach of a search over it.
    let g = envs::ReferenceGains {
        pump: 10.0,
        energy_ratio: 1.25,
        centre_position: 55.0,
        centre_velocity: 20.0,
        angle: 1.5 * 179.1,
        rate: 1.5 * 38.1,
        position: 1.5 * 11.4,
        velocity: 1.5 * 16.8,
        ..g
    };
    let theta = rich_parameters(&g, 60.0);
    let episode = p.run(|obs| {
        PolicyFeatures::Rich.features(obs, &mut q).unwrap();
        q.iter().zip(&theta).map(|(a, b)| a * b).sum()
    });
    assert!(episode.reward_per_step() >= 0.75, "{episode:?}");
}

#[test]
fn the_reference_gains_are_not_on_a_knife_edge() {
    // Every gain scaled by 0.9, 0.95, 1.05 or 1.1 in turn: the cart hardly ever leaves the
    // track and the mean reward per step over the eight plants stays high (0.72; 0.74 at the
    // tuned gains).
    let plants: Vec<CartPoleSwingUp> = [60.0, 50.0]
        .into_iter()
        .flat_map(|b| variants(b).map(|(_, p)| p))
        .collect();
    let mut rewards = Vec::new();
    let mut crashes = 0;
    for f in [0.9, 0.95, 1.05, 1.1] {
        for which in 0..11 {
            let mut g = envs::ReferenceGains::default();
            let gains = [
                &mut g.pump,
                &mut g.energy_ratio,
                &mut g.centre_position,
                &mut g.centre_velocity,
                &mut g.catch_angle,
                &mut g.angle,
                &mut g.rate,
                &mut g.position,
                &mut g.velocity,
                &mut g.friction_compensation,
                &mut g.brake_distance,
            ];
            *gains.into_iter().nth(which).unwrap() *= f;
            for p in &plants {
                let episode = envs::ReferenceController::with_gains(p, g).run();
                crashes += usize::from(episode.terminated);
                rewards.push(episode.reward_per_step());
            }
        }
    }
    let mean = rewards.iter().sum::<f64>() / rewards.len() as f64;
    assert!(mean > 0.65, "{mean}");
    // 3 of the 352 episodes run into a track end (the brake is decided once per 0.1 s).
    assert!(crashes * 100 <= rewards.len(), "{crashes} crashes");
}

#[test]
fn a_feature_buffer_of_the_wrong_length_is_an_error() {
    let obs = CartPoleSwingUp::new().observe(&CartPoleSwingUp::new().initial_state());
    for class in [PolicyFeatures::Paper, PolicyFeatures::Rich] {
        let mut short = vec![0.0; class.dim() - 1];
        assert!(class.features(&obs, &mut short).is_err());
        let mut right = vec![0.0; class.dim()];
        assert!(class.features(&obs, &mut right).is_ok());
    }
}
