//! The grasp MDP as a layered MDP, on a small captured view of a procedural mug: its sizes,
//! successors, features and graphs against `GraspMdp`'s own indexing; its rewards under a
//! random θ against `GraspMdp::to_finite_mdp` (an independent construction), and backward
//! induction on both; the optimal policy of the true success reward grasps successfully on
//! the true mesh; the expert's labels against envs' `ExpertLabels`; the principal-axis rule on
//! synthetic cylinders.

use std::f64::consts::PI;
use std::sync::OnceLock;

use apprentice::{
    CLOSE, GRASP, GRASP_DIM, Grasp, NO_GRASP, RESTART_AT_POSE, Trajectory, axis_orientation,
    classifier_labels, classifier_mdp, closing_direction, demonstration_trajectories,
    grasp_expert_labels, grasp_mdp, grasp_of_policy, judge_grasp, patch_orientation,
    principal_axis,
};
use envs::grasp::{
    CameraParams, CloudParams, ExpertLabels, GraspMdp, GraspParams, GraspState, GraspView,
    MugShape, PointCloud, R1_DIM, SuccessParams, TrueMesh, ValidGraspParams, expert_labels,
};
use nalgebra::{Point3, Rotation3, Vector3};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rl_core::backward_induction;

struct Small {
    params: ValidGraspParams,
    mdp: GraspMdp,
    truth: TrueMesh,
    expert: ExpertLabels,
}

/// A procedural mug seen from its handle side by a 200 × 150 camera, 7 mm voxels (a few
/// hundred points), 8 orientations.
fn small() -> &'static Small {
    static SMALL: OnceLock<Small> = OnceLock::new();
    SMALL.get_or_init(|| {
        let params = GraspParams::new()
            .camera(CameraParams::new().resolution(200, 150).focal(164.0))
            .cloud(CloudParams::new().voxel(0.007))
            .check()
            .unwrap();
        let mug = MugShape::random(&mut ChaCha8Rng::seed_from_u64(5))
            .build()
            .unwrap();
        let view = GraspView::capture(&mug, 0, &params, &mut ChaCha8Rng::seed_from_u64(6)).unwrap();
        let mdp = GraspMdp::build(&view, &params).unwrap();
        let truth = TrueMesh::new(&mug, SuccessParams::default().check().unwrap()).unwrap();
        let expert = expert_labels(
            &truth,
            params.hand(),
            mdp.poses(),
            mdp.num_orientations(),
            params.spread(),
        )
        .unwrap();
        Small {
            params,
            mdp,
            truth,
            expert,
        }
    })
}

#[test]
fn the_layers_follow_the_grasp_mdps_indexing() {
    let s = small();
    let g = &s.mdp;
    let (np, no) = (g.num_points(), g.num_orientations());
    assert!((50..=400).contains(&np), "{np} points");
    for k in [1usize, 3] {
        let m = grasp_mdp(g, k).unwrap();
        assert_eq!((m.horizon(), m.dim(), m.gamma()), (3, GRASP_DIM, 1.0));
        assert_eq!(m.init(), vec![1.0 / k as f64; k].as_slice());
        let (l0, l1, l2) = (m.layer(0), m.layer(1), m.layer(2));
        assert_eq!(l0.label_counts(), vec![(np + 1) as u32; k]);
        assert_eq!(l1.label_counts(), vec![(no + 1) as u32; np]);
        assert_eq!(l2.label_counts(), vec![2u32; np * no]);
        assert_eq!(l0.graph().num_edges(), 0);
        let edges = |gr: &mrf_graph::Graph| gr.edges().collect::<Vec<_>>();
        assert_eq!(edges(l1.graph()), edges(g.point_graph()));
        assert_eq!(edges(l2.graph()), edges(g.product_graph()));
        let d = GRASP_DIM;
        for i in 0..k {
            for p in 0..np {
                let r = l0.row(i, p);
                assert_eq!(l0.successors(r), (&[p as u32][..], &[1.0][..]));
                assert!(l0.row_features(r, d).iter().all(|&x| x == 0.0));
            }
            assert!(l0.successors(l0.row(i, np)).0.is_empty(), "restart ends");
        }
        for p in 0..np {
            // The successor of (p, o) is the state GraspMdp numbers 1 + P + p·O + o.
            for o in 0..no {
                let r = l1.row(p, o);
                let (to, pr) = l1.successors(r);
                assert_eq!(pr, &[1.0]);
                let idx = g
                    .state_index(GraspState::Pose {
                        point: p,
                        orientation: o,
                    })
                    .unwrap();
                assert_eq!(1 + np + to[0] as usize, idx);
                let f = l1.row_features(r, d);
                assert_eq!(&f[..R1_DIM], g.r1_features(p));
                assert!(f[R1_DIM..].iter().all(|&x| x == 0.0));
                let close = l2.row(p * no + o, CLOSE as usize);
                let f2 = l2.row_features(close, d);
                assert!(f2[..R1_DIM].iter().all(|&x| x == 0.0));
                if g.approach_ok(p, o) {
                    assert_eq!(&f2[R1_DIM..], g.r2_features(p, o));
                } else {
                    assert!(f2.iter().all(|&x| x == 0.0));
                }
                let restart = l2.row(p * no + o, RESTART_AT_POSE as usize);
                assert!(l2.row_features(restart, d).iter().all(|&x| x == 0.0));
                assert!(l2.successors(close).0.is_empty());
            }
            let restart = l1.row(p, no);
            assert!(l1.successors(restart).0.is_empty());
            assert!(l1.row_features(restart, d).iter().all(|&x| x == 0.0));
        }
    }
    assert!(grasp_mdp(g, 0).is_err());
}

#[test]
fn rewards_under_theta_are_the_finite_mdps_and_so_are_the_optimal_values() {
    let s = small();
    let g = &s.mdp;
    let (np, no) = (g.num_points(), g.num_orientations());
    let m = grasp_mdp(g, 1).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for _ in 0..3 {
        let theta: Vec<f64> = (0..GRASP_DIM)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        // R1 and R2 from envs' tables, the other path.
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let r1: Vec<f64> = (0..np)
            .map(|p| dot(&theta[..R1_DIM], g.r1_features(p)))
            .collect();
        let r2: Vec<f64> = (0..np * no)
            .map(|k| dot(&theta[R1_DIM..], g.r2_features(k / no, k % no)))
            .collect();
        let finite = g.to_finite_mdp(&r1, &r2).unwrap();
        let rewards = m.rewards(&theta).unwrap();
        // Layer t's state s is the finite MDP's state `offset_t + s`; actions coincide up to
        // each state's restart (the finite MDP's padding behaves as restart).
        let offsets = [0usize, 1, 1 + np];
        for (t, off) in offsets.iter().enumerate() {
            let l = m.layer(t);
            for st in 0..l.num_states() {
                for a in 0..l.num_labels(st) {
                    let want = finite.reward(off + st, a);
                    let got = rewards[t][l.row(st, a)];
                    assert!(
                        (got - want).abs() < 1e-12,
                        "t {t} s {st} a {a}: {got} vs {want}"
                    );
                }
            }
        }
        let (pi, q) = m.optimal_policy(&rewards).unwrap();
        let opt = backward_induction(&finite).unwrap();
        let v0 = q[0][m.layer(0).row(0, pi[0][0] as usize)];
        assert!(
            (v0 - opt.values.v(0)[0]).abs() < 1e-9,
            "{v0} vs {}",
            opt.values.v(0)[0]
        );
        assert!((m.policy_value(&rewards, &pi).unwrap() - v0).abs() < 1e-12);
    }
}

#[test]
fn the_optimal_policy_of_the_true_success_reward_grasps_successfully() {
    let s = small();
    let g = &s.mdp;
    assert!(
        s.expert.success.iter().any(|&x| x),
        "the handle side of the mug has successful grasps"
    );
    let m = grasp_mdp(g, 1).unwrap();
    // The task's reward: 1 for closing where the grasp succeeds, nothing else.
    let mut rewards: Vec<Vec<f64>> = m.layers().iter().map(|l| vec![0.0; l.num_rows()]).collect();
    let l2 = m.layer(2);
    for (k, &ok) in s.expert.success.iter().enumerate() {
        if ok {
            rewards[2][l2.row(k, CLOSE as usize)] = 1.0;
        }
    }
    let (pi, _) = m.optimal_policy(&rewards).unwrap();
    assert_eq!(m.policy_value(&rewards, &pi).unwrap(), 1.0);
    let grasp = grasp_of_policy(g, &pi).unwrap().expect("the policy grasps");
    assert!(grasp.closes);
    let hand = s.params.hand();
    let outcome = judge_grasp(&s.truth, hand, s.params.spread(), g, Some(grasp))
        .unwrap()
        .expect("a closing grasp with a pose is judged");
    assert!(outcome.success, "{outcome:?}");
    // A grasp that does not close, or no grasp, is never judged a success.
    let open = Grasp {
        closes: false,
        ..grasp
    };
    assert!(
        judge_grasp(&s.truth, hand, 0.0, g, Some(open))
            .unwrap()
            .is_none()
    );
    assert!(judge_grasp(&s.truth, hand, 0.0, g, None).unwrap().is_none());
    // Restarting at t = 0 or t = 1 is no grasp.
    let mut restart = pi.clone();
    restart[1][grasp.point] = g.num_orientations() as u32;
    assert_eq!(grasp_of_policy(g, &restart).unwrap(), None);
    restart[0][0] = g.num_points() as u32;
    assert_eq!(grasp_of_policy(g, &restart).unwrap(), None);
}

#[test]
fn the_expert_labels_match_envs_expert() {
    let s = small();
    let (g, e) = (&s.mdp, &s.expert);
    let (np, no) = (g.num_points(), g.num_orientations());
    let demos = e.demonstrations(3, &mut ChaCha8Rng::seed_from_u64(2));
    assert!(!demos.is_empty());
    let m = grasp_mdp(g, demos.len()).unwrap();
    let labels = grasp_expert_labels(g, e, &demos).unwrap();
    labels.check(&m).unwrap();
    // Full labelling: every state of layers 1 and 2, one start state per demonstration.
    assert_eq!(labels.num_labelled(), demos.len() + np + np * no);
    let count = |t: usize, f: &dyn Fn(u32) -> bool| {
        labels.labels[t].iter().filter(|a| f(a.unwrap())).count()
    };
    assert_eq!(count(1, &|a| (a as usize) < no), e.n_grasp_points());
    assert_eq!(
        count(2, &|a| a == CLOSE),
        e.success.iter().filter(|&&x| x).count()
    );
    for (i, &(p, o)) in demos.iter().enumerate() {
        assert_eq!(labels.labels[0][i], Some(p as u32));
        assert_eq!(labels.labels[1][p], Some(o as u32));
        assert_eq!(labels.labels[2][p * no + o], Some(CLOSE));
    }
    for p in 0..np {
        assert_eq!(
            labels.labels[1][p],
            Some(e.orientation[p].map_or(no as u32, |o| o as u32))
        );
    }
    // The demonstrations as trajectories: valid, and their labels agree with the full ones.
    let trajectories: Vec<Trajectory> = demonstration_trajectories(g, &demos).unwrap();
    let visited = apprentice::ExpertLabels::from_trajectories(&m, &trajectories).unwrap();
    for (t, layer) in visited.labels.iter().enumerate() {
        for (st, a) in layer.iter().enumerate() {
            if a.is_some() {
                assert_eq!(*a, labels.labels[t][st], "t {t} s {st}");
            }
        }
    }
    assert_eq!(visited.num_labelled(), 3 * demos.len());
    // The classifiers' layer: grasp where the expert has an orientation.
    let c = classifier_mdp(g).unwrap();
    let cl = classifier_labels(g, e).unwrap();
    cl.check(&c).unwrap();
    assert_eq!((c.horizon(), c.dim()), (1, R1_DIM));
    let grasp = cl.labels[0].iter().filter(|a| **a == Some(GRASP)).count();
    let restart = cl.labels[0]
        .iter()
        .filter(|a| **a == Some(NO_GRASP))
        .count();
    assert_eq!((grasp, grasp + restart), (e.n_grasp_points(), np));
    for p in 0..np {
        let f = c
            .layer(0)
            .row_features(c.layer(0).row(p, GRASP as usize), R1_DIM);
        assert_eq!(f, g.r1_features(p));
    }
    // Bad input is an error.
    assert!(grasp_expert_labels(g, e, &[]).is_err());
    assert!(grasp_expert_labels(g, e, &[(np, 0)]).is_err());
    assert!(demonstration_trajectories(g, &[(0, no)]).is_err());
    let mut other = e.clone();
    other.success.pop();
    assert!(grasp_expert_labels(g, &other, &demos).is_err());
}

/// A dense half-cylinder of radius 9 mm and length 120 mm along the horizontal unit `axis`,
/// the half facing `+z`, centred at the origin.
fn half_cylinder(axis: &Vector3<f64>) -> PointCloud {
    let up = Vector3::z();
    let side = axis.cross(&up);
    let (r, len) = (0.009, 0.12);
    let mut points = Vec::new();
    for i in 0..=240 {
        let s = -0.5 * len + len * i as f64 / 240.0;
        for j in 0..=30 {
            let phi = PI * j as f64 / 30.0;
            points.push(Point3::from(
                s * axis + r * (phi.cos() * side + phi.sin() * up),
            ));
        }
    }
    let n = points.len();
    PointCloud {
        points,
        triangles: vec![0; n],
        handle: vec![true; n],
        normals: None,
    }
}

#[test]
fn the_principal_axis_rule_closes_across_a_cylinder() {
    let params = GraspParams::new().check().unwrap();
    let radius = params.cloud().descriptor_radius();
    let tol = 22.5f64.to_radians();
    for k in 0..6 {
        // Axes at uneven angles about the vertical, none aligned with an orientation's
        // reference.
        let yaw = 0.37 + k as f64 * 0.55;
        let axis = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw) * Vector3::x();
        let cloud = half_cylinder(&axis);
        let view = GraspView::from_cloud(&cloud, Point3::new(0.0, 0.0, 0.8), &params).unwrap();
        let mdp = GraspMdp::build(&view, &params).unwrap();
        // The point nearest the top of the cylinder's middle.
        let top = Point3::new(0.0, 0.0, 0.009);
        let p = (0..view.len())
            .min_by(|&a, &b| {
                (view.points()[a] - top)
                    .norm()
                    .total_cmp(&(view.points()[b] - top).norm())
            })
            .unwrap();
        let a = principal_axis(view.points(), &view.points()[p], radius).unwrap();
        assert!(a.dot(&axis).abs() > 0.95, "axis {a} against {axis}");
        let o = patch_orientation(&mdp, &view, radius, p).expect("an orientation");
        let c = closing_direction(mdp.pose(p, o).unwrap());
        let angle = c.dot(&axis).abs().min(1.0).acos();
        assert!(
            (angle - PI / 2.0).abs() <= tol,
            "yaw {yaw}: closing at {}° to the axis",
            angle.to_degrees()
        );
        // It is the most orthogonal of the orientations (brute force).
        let best = (0..mdp.num_orientations())
            .map(|o| closing_direction(mdp.pose(p, o).unwrap()).dot(&a).abs())
            .fold(f64::INFINITY, f64::min);
        assert_eq!(
            closing_direction(mdp.pose(p, o).unwrap()).dot(&a).abs(),
            best
        );
        assert_eq!(axis_orientation(&mdp, p, &a), Some(o));
    }
    // A lone point has no patch.
    let pts = [Point3::origin(), Point3::new(1.0, 0.0, 0.0)];
    assert_eq!(principal_axis(&pts, &pts[0], 0.1), None);
}
