//! Tests: gridworld.

use std::collections::BTreeSet;

use approx::assert_abs_diff_eq;
use envs::{
    CellKind, EnvError, GridFamily, GridFamilyParams, Gridworld, GridworldParams, Move, NUM_MOVES,
    Start, smoothness,
};
use mrf_graph::Graph;
use proptest::prelude::*;
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rl_core::{DeterministicPolicy, Env, RlError, backward_induction};

const N: usize = 0;
const E: usize = 1;
const S: usize = 2;
const W: usize = 3;

/// The slip model written out from coordinates alone: the distribution over cells `(x, y)` that
/// action `a` leads to from `(x, y)`, with the wall/border rule applied by hand.
fn oracle_row(
    width: usize,
    height: usize,
    walls: &BTreeSet<(usize, usize)>,
    (x, y): (usize, usize),
    a: usize,
    slip: f64,
) -> Vec<((usize, usize), f64)> {
    let deltas = [(0i64, -1i64), (1, 0), (0, 1), (-1, 0)];
    let mut out: Vec<((usize, usize), f64)> = Vec::new();
    for (m, (dx, dy)) in deltas.iter().enumerate() {
        let p = if m == a { 1.0 - slip } else { slip / 3.0 };
        let (nx, ny) = (x as i64 + dx, y as i64 + dy);
        let inside = nx >= 0 && ny >= 0 && (nx as usize) < width && (ny as usize) < height;
        let dest = if inside && !walls.contains(&(nx as usize, ny as usize)) {
            (nx as usize, ny as usize)
        } else {
            (x, y)
        };
        match out.iter_mut().find(|(d, _)| *d == dest) {
            Some((_, q)) => *q += p,
            None => out.push((dest, p)),
        }
    }
    out
}

/// Compile-time check that the gridworld types can be shared across threads.
const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<Gridworld>();
    send_sync::<envs::GridworldEnv>();
    send_sync::<envs::ValidGridworldParams>();
    send_sync::<envs::ValidGridFamilyParams>();
    send_sync::<EnvError>();
};

fn build(params: GridworldParams) -> Gridworld {
    params.check().unwrap().build().unwrap()
}

#[test]
fn corner_next_to_a_wall_has_the_exact_slip_probabilities() {
    // 3 × 3, wall at (1, 0). The corner (0, 0) is closed on the north and west by the border
    // and on the east by the wall: only South moves.
    let p = 0.3;
    let g = build(GridworldParams::new(3, 3).wall(1, 0).slip(p));
    let mdp = g.mdp();
    let corner = g.state(0, 0).unwrap();
    let below = g.state(0, 1).unwrap();
    // South: goes down with 1 − p; each of the three slips stays put.
    assert_abs_diff_eq!(
        mdp.transition_prob(corner, S, below),
        1.0 - p,
        epsilon = 1e-15
    );
    assert_abs_diff_eq!(mdp.transition_prob(corner, S, corner), p, epsilon = 1e-15);
    // North, East or West: stays put unless it slips south (p / 3).
    for a in [N, E, W] {
        assert_abs_diff_eq!(
            mdp.transition_prob(corner, a, below),
            p / 3.0,
            epsilon = 1e-15
        );
        assert_abs_diff_eq!(
            mdp.transition_prob(corner, a, corner),
            1.0 - p / 3.0,
            epsilon = 1e-15
        );
        assert_eq!(mdp.successors(corner, a).0.len(), 2);
    }
    // The middle cell (1, 1) has the wall to its north: East reaches (2, 1) with 1 − p, the
    // other three directions p / 3 each, the wall one as staying put.
    let mid = g.state(1, 1).unwrap();
    let want = [
        ((2, 1), 1.0 - p),
        ((1, 1), p / 3.0),
        ((1, 2), p / 3.0),
        ((0, 1), p / 3.0),
    ];
    for ((x, y), q) in want {
        let s2 = g.state(x, y).unwrap();
        assert_abs_diff_eq!(mdp.transition_prob(mid, E, s2), q, epsilon = 1e-15);
    }
    assert_eq!(mdp.successors(mid, E).0.len(), 4);
}

#[test]
fn no_slip_is_deterministic() {
    let g = build(GridworldParams::new(2, 2));
    let s = g.state(0, 0).unwrap();
    assert_eq!(
        g.mdp().successors(s, E),
        (&[g.state(1, 0).unwrap() as u32][..], &[1.0][..])
    );
    assert_eq!(g.mdp().successors(s, N), (&[s as u32][..], &[1.0][..]));
}

#[test]
fn rewards_follow_the_documented_formula() {
    // 3 × 1 corridor: goal (reward 5) at the east end, reward map entries, step reward −1.
    let p = 0.3;
    let g = build(
        GridworldParams::new(3, 1)
            .goal(2, 0, 5.0)
            .cell_rewards(vec![0.5, -2.0, 1.0])
            .step_reward(-1.0)
            .slip(p),
    );
    let mdp = g.mdp();
    let (s0, s1, goal) = (0, 1, 2);
    assert_eq!(g.entry_rewards(), &[0.5, -2.0, 6.0]);
    // From the middle, East: enter the goal (5 + 1) with 1 − p, West (0.5) with p/3, North and
    // South bump and stay in the middle (−2) with 2p/3.
    let want = -1.0 + (1.0 - p) * 6.0 + p / 3.0 * 0.5 + 2.0 * p / 3.0 * -2.0;
    assert_abs_diff_eq!(mdp.reward(s1, E), want, epsilon = 1e-12);
    // From the west end, West: stay (0.5) with 1 − p + 2p/3, East with p/3.
    let want = -1.0 + (1.0 - p / 3.0) * 0.5 + p / 3.0 * -2.0;
    assert_abs_diff_eq!(mdp.reward(s0, W), want, epsilon = 1e-12);
    // Absorbed: nothing more, whatever the action.
    for a in 0..NUM_MOVES {
        assert_eq!(mdp.reward(goal, a), 0.0);
        assert_eq!(mdp.successors(goal, a), (&[goal as u32][..], &[1.0][..]));
    }
    assert_eq!(g.terminal(), &[false, false, true]);
}

#[test]
fn hazards_absorb_and_walls_are_not_states() {
    let g = build(
        GridworldParams::new(3, 2)
            .wall(1, 1)
            .hazard(2, 1, -3.0)
            .goal(2, 0, 1.0),
    );
    assert_eq!(g.num_states(), 5);
    assert_eq!(g.state(1, 1), None);
    assert_eq!(g.state(3, 0), None);
    assert_eq!(g.cell(5), None);
    assert_eq!(g.cell_kind(1, 1), Some(CellKind::Wall));
    assert_eq!(g.cell_kind(2, 1), Some(CellKind::Hazard));
    assert_eq!(g.cell_kind(2, 0), Some(CellKind::Goal));
    assert_eq!(g.cell_kind(0, 0), Some(CellKind::Free));
    assert_eq!(g.cell_kind(0, 2), None);
    let h = g.state(2, 1).unwrap();
    assert!(g.terminal()[h]);
    assert_eq!(g.entry_rewards()[h], -3.0);
    for a in 0..NUM_MOVES {
        assert_eq!(g.mdp().transition_prob(h, a, h), 1.0);
    }
    // Uniform start: the three ordinary free cells.
    let init = g.mdp().init();
    for s in 0..g.num_states() {
        let want = if g.terminal()[s] { 0.0 } else { 1.0 / 3.0 };
        assert_abs_diff_eq!(init[s], want, epsilon = 1e-15);
    }
    assert_eq!(g.render_layout(), ". . G\n. # X\n");
    assert_eq!(g.to_string(), g.render_layout());
}

#[test]
fn rendering_round_trips_a_known_policy() {
    let g = build(
        GridworldParams::new(4, 3)
            .wall(1, 1)
            .goal(3, 0, 1.0)
            .hazard(3, 2, -1.0),
    );
    // States, row-major without the wall: (0,0) (1,0) (2,0) G | (0,1) (2,1) (3,1) | (0,2) (1,2)
    // (2,2) X.
    let actions = vec![
        E as u32, E as u32, E as u32, 0, N as u32, E as u32, N as u32, N as u32, W as u32,
        W as u32, 0,
    ];
    let policy = DeterministicPolicy::new(NUM_MOVES, actions).unwrap();
    let text = g.render_policy(&policy).unwrap();
    assert_eq!(text, "→ → → G\n↑ # → ↑\n↑ ← ← X\n");
    assert_eq!(g.parse_policy(&text).unwrap(), policy);
    // The ASCII stand-ins and loose spacing read the same.
    assert_eq!(
        g.parse_policy("> >  > G\n^ # > ^\n\n^ < < X\n").unwrap(),
        policy
    );

    // Malformed drawings are typed errors.
    for bad in [
        "→ → → G\n↑ # → ↑\n",
        "→ → → G\n↑ # → ↑\n↑ ← ← X\n↑\n",
        "→ → → G\n↑ → → ↑\n↑ ← ← X\n",
        "→ → → →\n↑ # → ↑\n↑ ← ← X\n",
        "→ → → G\n↑ # → ↑\n↑ ← ←\n",
        "→ → → G →\n↑ # → ↑\n↑ ← ← X\n",
        "→ → →→ G\n↑ # → ↑\n↑ ← ← X\n",
    ] {
        assert!(
            matches!(
                g.parse_policy(bad),
                Err(EnvError::InvalidParameter {
                    name: "policy text",
                    ..
                })
            ),
            "{bad:?}"
        );
    }
    let short = DeterministicPolicy::new(NUM_MOVES, vec![0; 3]).unwrap();
    assert!(matches!(
        g.render_policy(&short),
        Err(EnvError::Rl(RlError::LengthMismatch { .. }))
    ));
}

#[test]
fn moves_and_arrows_agree() {
    for (k, m) in Move::ALL.into_iter().enumerate() {
        assert_eq!(m.index(), k);
        assert_eq!(Move::from_index(k), Some(m));
        assert_eq!(Move::from_arrow(m.arrow()), Some(m));
    }
    assert_eq!(Move::from_index(4), None);
    assert_eq!(Move::from_arrow('x'), None);
}

#[test]
fn episodes_terminate_at_goals_and_truncate_at_the_horizon() {
    // A corridor of 4 with the goal at the east end; H = 5 leaves room to arrive.
    let g = build(
        GridworldParams::new(4, 1)
            .goal(3, 0, 10.0)
            .step_reward(-1.0)
            .start(Start::Cell(0, 0))
            .horizon(5),
    );
    let mut env = g.env().unwrap();
    assert_eq!(env.reset(Some(3)).0, g.state(0, 0).unwrap());
    let mut rewards = Vec::new();
    loop {
        let step = env.step(&E).unwrap();
        rewards.push(step.reward);
        if step.terminated || step.truncated {
            assert!(step.terminated && !step.truncated);
            assert_eq!(step.obs, g.state(3, 0).unwrap());
            break;
        }
    }
    assert_eq!(rewards, vec![-1.0, -1.0, 9.0]);
    assert!(env.step(&E).is_err());

    // Walking west never reaches the goal: the 5th step is truncated.
    env.reset(Some(4));
    for t in 0..5 {
        let step = env.step(&W).unwrap();
        assert!(!step.terminated);
        assert_eq!(step.truncated, t == 4);
        assert_eq!(step.reward, -1.0);
    }
}

#[test]
fn smoothness_counts_agreeing_edges() {
    // A path 0 – 1 – 2 – 3.
    let path = Graph::from_edges(4, &[(0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0)]).unwrap();
    let all = [true; 4];
    assert_eq!(smoothness(&path, &[1, 1, 1, 1], &all).unwrap(), 1.0);
    assert_abs_diff_eq!(smoothness(&path, &[1, 1, 2, 2], &all).unwrap(), 2.0 / 3.0);
    assert_eq!(smoothness(&path, &[0, 1, 0, 1], &all).unwrap(), 0.0);
    // Inactive nodes drop their edges: only {0, 1} is left.
    assert_eq!(
        smoothness(&path, &[1, 1, 2, 3], &[true, true, false, true]).unwrap(),
        1.0
    );
    assert_eq!(
        smoothness(&path, &[1, 2, 3, 0], &[true; 4].map(|_| false)).unwrap(),
        1.0
    );
    assert!(matches!(
        smoothness(&path, &[0; 3], &all),
        Err(EnvError::Rl(RlError::LengthMismatch { .. }))
    ));
}

#[test]
fn bad_parameters_are_typed_errors() {
    let name = |p: GridworldParams| match p.check() {
        Err(EnvError::InvalidParameter { name, .. }) => name,
        other => panic!("expected an invalid parameter, got {other:?}"),
    };
    assert_eq!(name(GridworldParams::new(0, 3)), "width × height");
    assert_eq!(name(GridworldParams::new(2, 2).wall(2, 0)), "walls");
    assert_eq!(
        name(GridworldParams::new(2, 2).wall(0, 0).wall(0, 0)),
        "walls"
    );
    assert_eq!(
        name(GridworldParams::new(2, 2).wall(0, 0).goal(0, 0, 1.0)),
        "goals"
    );
    assert_eq!(
        name(GridworldParams::new(2, 2).goal(1, 1, f64::NAN)),
        "goals"
    );
    assert_eq!(
        name(GridworldParams::new(2, 2).hazard(0, 5, -1.0)),
        "hazards"
    );
    assert_eq!(
        name(GridworldParams::new(1, 2).wall(0, 0).wall(0, 1)),
        "walls"
    );
    assert_eq!(name(GridworldParams::new(2, 2).slip(1.5)), "slip");
    assert_eq!(name(GridworldParams::new(2, 2).slip(f64::NAN)), "slip");
    assert_eq!(
        name(GridworldParams::new(2, 2).step_reward(f64::INFINITY)),
        "step_reward"
    );
    assert_eq!(
        name(GridworldParams::new(2, 2).cell_rewards(vec![0.0; 3])),
        "cell_rewards"
    );
    assert_eq!(
        name(GridworldParams::new(2, 2).cell_rewards(vec![0.0, 0.0, f64::NAN, 0.0])),
        "cell_rewards"
    );
    assert_eq!(name(GridworldParams::new(2, 2).horizon(0)), "horizon");
    assert_eq!(name(GridworldParams::new(2, 2).gamma(-0.1)), "gamma");
    assert_eq!(
        name(GridworldParams::new(2, 2).start(Start::Cell(2, 0))),
        "start"
    );
    assert_eq!(
        name(
            GridworldParams::new(2, 2)
                .wall(1, 0)
                .start(Start::Cell(1, 0))
        ),
        "start"
    );
    assert_eq!(
        name(
            GridworldParams::new(2, 2)
                .goal(1, 0, 1.0)
                .start(Start::Cell(1, 0))
        ),
        "start"
    );
    assert_eq!(
        name(
            GridworldParams::new(2, 1)
                .goal(0, 0, 1.0)
                .hazard(1, 0, -1.0)
        ),
        "start"
    );

    let family = |p: GridFamilyParams| match p.check() {
        Err(EnvError::InvalidParameter { name, .. }) => name,
        other => panic!("expected an invalid parameter, got {other:?}"),
    };
    assert_eq!(family(GridFamilyParams::smooth(1, 5)), "width × height");
    assert_eq!(family(GridFamilyParams::rough(4, 4).slip(0.75)), "slip");
    assert_eq!(family(GridFamilyParams::rough(4, 4).gamma(1.0)), "gamma");
    assert_eq!(family(GridFamilyParams::smooth(4, 4).gamma(0.0)), "gamma");
    assert_eq!(family(GridFamilyParams::smooth(4, 4).horizon(0)), "horizon");
}

/// Smoothness at t = 0 of the optimal policy of a family's grid.
fn optimal_smoothness(family: GridFamily, seed: u64) -> (Gridworld, DeterministicPolicy, f64) {
    let params = GridFamilyParams::new(family, 10, 10).check().unwrap();
    let g = params.sample(&mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
    let opt = backward_induction(g.mdp()).unwrap();
    let pi0 = opt.policy.step(0).clone();
    let s = g.smoothness(&pi0).unwrap();
    (g, pi0, s)
}

// Measured with `cargo run -p envs --example gridworld_families -- 10 50` (10 × 10, seeds 0–49,
// default parameters): smooth min 0.889, mean 0.929; rough max 0.406, mean 0.330. The
// thresholds below leave a margin of about 0.09 on each side.
#[test]
fn the_smooth_family_has_a_smooth_optimum_and_the_rough_one_does_not() {
    let (mut smooth_sum, mut rough_sum) = (0.0, 0.0);
    for seed in 0..10 {
        let (g, pi0, s) = optimal_smoothness(GridFamily::Smooth, seed);
        assert!(
            s >= 0.8,
            "smooth family, seed {seed}: smoothness {s}\n{}",
            g.render_policy(&pi0).unwrap()
        );
        smooth_sum += s;
        // Every ordinary cell heads straight for one of the two goal edges: the moves that
        // enter goal cells from the grid's interior are the only ones in use.
        let towards: BTreeSet<usize> = (0..g.num_states())
            .filter(|&s| g.terminal()[s])
            .flat_map(|goal| {
                let (x, y) = g.cell(goal).unwrap();
                let g = &g;
                Move::ALL.into_iter().filter(move |m| {
                    let (dx, dy) = m.delta();
                    let from = (x.wrapping_add_signed(-dx), y.wrapping_add_signed(-dy));
                    g.state(from.0, from.1).is_some_and(|f| !g.terminal()[f])
                })
            })
            .map(Move::index)
            .collect();
        assert_eq!(towards.len(), 2, "seed {seed}");
        for s in (0..g.num_states()).filter(|&s| !g.terminal()[s]) {
            assert!(towards.contains(&pi0.action(s)), "seed {seed}, state {s}");
        }

        let (g, pi0, r) = optimal_smoothness(GridFamily::Rough, seed);
        assert!(
            r <= 0.5,
            "rough family, seed {seed}: smoothness {r}\n{}",
            g.render_policy(&pi0).unwrap()
        );
        rough_sum += r;
    }
    assert!(
        smooth_sum / 10.0 >= 0.88,
        "smooth mean {}",
        smooth_sum / 10.0
    );
    assert!(rough_sum / 10.0 <= 0.40, "rough mean {}", rough_sum / 10.0);
}

#[test]
fn families_are_seeded() {
    for family in [GridFamily::Smooth, GridFamily::Rough] {
        let params = GridFamilyParams::new(family, 6, 5).check().unwrap();
        let a = params.sample(&mut ChaCha8Rng::seed_from_u64(11)).unwrap();
        let b = params.sample(&mut ChaCha8Rng::seed_from_u64(11)).unwrap();
        assert_eq!(a, b);
        let differ =
            (12..20).any(|seed| params.sample(&mut ChaCha8Rng::seed_from_u64(seed)).unwrap() != a);
        assert!(differ);
    }
}

/// A random grid layout (size, walls, goals, hazards, slip, reward map), its step reward and
/// the entry reward of every cell (row-major), worked out here from the roles and the map.
fn layouts() -> impl Strategy<Value = (GridworldParams, f64, Vec<f64>)> {
    (1usize..6, 1usize..6)
        .prop_flat_map(|(w, h)| {
            (
                Just((w, h)),
                prop::collection::vec(0u8..8, w * h),
                0.0f64..=1.0,
                prop::collection::vec(-1.0f64..1.0, w * h),
                -1.0f64..1.0,
            )
        })
        .prop_filter_map(
            "needs a free non-absorbing cell",
            |((w, h), roles, slip, map, step)| {
                // Roles: 0 wall, 1 goal, 2 hazard, otherwise free (so about 5/8 of the cells).
                if !roles.iter().any(|&r| r > 2) {
                    return None;
                }
                let mut p = GridworldParams::new(w, h)
                    .slip(slip)
                    .cell_rewards(map.clone())
                    .step_reward(step);
                let mut entry = map;
                for (c, &r) in roles.iter().enumerate() {
                    let (x, y) = (c % w, c / w);
                    p = match r {
                        0 => p.wall(x, y),
                        1 => p.goal(x, y, 2.0),
                        2 => p.hazard(x, y, -2.0),
                        _ => p,
                    };
                    entry[c] += match r {
                        1 => 2.0,
                        2 => -2.0,
                        _ => 0.0,
                    };
                }
                Some((p, step, entry))
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Against the coordinate-level oracle: states are the free cells, rows are distributions
    /// equal to the slip model, absorbing cells self-loop with reward 0, rewards follow the
    /// formula, and the graph is exactly the set of adjacent free-cell pairs.
    #[test]
    fn grids_match_the_slip_model_and_the_brute_force_graph((params, step, entry) in layouts()) {
        let valid = params.check().unwrap();
        let g = valid.build().unwrap();
        let (w, h) = (g.width(), g.height());
        let mut walls = BTreeSet::new();
        let mut free = Vec::new();
        for y in 0..h {
            for x in 0..w {
                match g.cell_kind(x, y).unwrap() {
                    CellKind::Wall => { walls.insert((x, y)); }
                    _ => free.push((x, y)),
                }
            }
        }
        prop_assert_eq!(g.num_states(), free.len());
        prop_assert_eq!(g.mdp().num_states(), free.len());
        prop_assert_eq!(g.mdp().num_actions(), NUM_MOVES);
        for (s, &cell) in free.iter().enumerate() {
            // States are the free cells in row-major order.
            prop_assert_eq!(g.cell(s), Some(cell));
            prop_assert_eq!(g.state(cell.0, cell.1), Some(s));
        }
        for &(x, y) in &walls {
            prop_assert_eq!(g.state(x, y), None);
        }
        let mdp = g.mdp();
        for s in 0..g.num_states() {
            let cell = g.cell(s).unwrap();
            let absorbing = g.cell_kind(cell.0, cell.1).unwrap().is_absorbing();
            prop_assert_eq!(g.terminal()[s], absorbing);
            for a in 0..NUM_MOVES {
                let (next, prob) = mdp.successors(s, a);
                let sum: f64 = prob.iter().sum();
                prop_assert!((sum - 1.0).abs() < 1e-12);
                prop_assert!(prob.iter().all(|&q| q > 0.0));
                if absorbing {
                    prop_assert_eq!(next, &[s as u32][..]);
                    prop_assert_eq!(mdp.reward(s, a), 0.0);
                    continue;
                }
                let want = oracle_row(w, h, &walls, cell, a, g.slip());
                prop_assert_eq!(next.len(), want.len());
                let mut expected_reward = step;
                for (dest, q) in want {
                    let s2 = g.state(dest.0, dest.1).unwrap();
                    prop_assert!((mdp.transition_prob(s, a, s2) - q).abs() < 1e-12);
                    expected_reward += q * entry[dest.1 * w + dest.0];
                    prop_assert_eq!(g.entry_rewards()[s2], entry[dest.1 * w + dest.0]);
                }
                prop_assert!((mdp.reward(s, a) - expected_reward).abs() < 1e-12);
            }
        }
        // Brute force: every pair of free cells at Manhattan distance 1.
        let mut want_edges = BTreeSet::new();
        for i in 0..free.len() {
            for j in i + 1..free.len() {
                let ((xi, yi), (xj, yj)) = (free[i], free[j]);
                if xi.abs_diff(xj) + yi.abs_diff(yj) == 1 {
                    want_edges.insert((i as u32, j as u32));
                }
            }
        }
        let got: BTreeSet<(u32, u32)> = g.graph().edges().map(|(i, j, _)| (i, j)).collect();
        prop_assert!(g.graph().edges().all(|(_, _, w)| w == 1.0));
        prop_assert_eq!(got, want_edges);
        let kernel = g.kernel();
        prop_assert_eq!(kernel.graph(), g.graph());
    }

    /// Any policy round-trips through its rendering once its absorbing states take action 0.
    #[test]
    fn any_policy_round_trips((params, _, _) in layouts(), seed in any::<u64>()) {
        let g = params.check().unwrap().build().unwrap();
        let mut x = seed;
        let actions: Vec<u32> = (0..g.num_states())
            .map(|s| {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                if g.terminal()[s] { 0 } else { (x >> 33) as u32 % 4 }
            })
            .collect();
        let policy = DeterministicPolicy::new(NUM_MOVES, actions).unwrap();
        let text = g.render_policy(&policy).unwrap();
        prop_assert_eq!(g.parse_policy(&text).unwrap(), policy);
    }
}
