//! The grasp protocol end to end on the real pybullet mug: capture a view that sees the handle,
//! build its MDP, label it with the expert on the true mesh, and check that the expert's
//! demonstrations are handle grasps that the task's reward pays for.

use envs::grasp::{
    CameraParams, GraspEnv, GraspMdp, GraspParams, GraspState, GraspView, SuccessParams, TrueMesh,
    expert_labels, load_object,
};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rl_core::Env;

#[test]
fn expert_demonstrations_on_the_pybullet_mug_are_paid_handle_grasps() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/objects/");
    let object = load_object(format!("{dir}pybullet_mug.object.toml")).unwrap();
    // Half the protocol camera's resolution at the same field of view (f = 525/2 px), four
    // views at 90° (the handle is on +y), four orientations: small enough for a test.
    let params = GraspParams::new()
        .camera(CameraParams::new().resolution(320, 240).focal(262.5))
        .views(4)
        .orientations(4)
        .check()
        .unwrap();
    let cameras = params.cameras(&object).unwrap();
    // The view whose camera looks most directly at the handle side.
    let view_index = (0..cameras.len())
        .max_by(|&a, &b| {
            let side = |k: usize| (cameras[k].position().coords - Vector3::zeros()).y;
            side(a).total_cmp(&side(b))
        })
        .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let view = GraspView::capture(&object, view_index, &params, &mut rng).unwrap();
    assert!(view.has_handle_points());
    let mdp = GraspMdp::build(&view, &params).unwrap();
    let (np, no) = (mdp.num_points(), mdp.num_orientations());
    let truth = TrueMesh::new(&object, SuccessParams::default().check().unwrap()).unwrap();
    let hand = params.hand();
    let labels = expert_labels(&truth, hand, mdp.poses(), no, params.spread()).unwrap();
    let demos = labels.demonstrations(6, &mut rng);
    assert!(
        !demos.is_empty(),
        "the expert finds a handle grasp in a view that faces the handle"
    );
    let success = labels.success.clone();
    let mut env = GraspEnv::new(&mdp, &success).unwrap();
    let mut on_handle_points = 0;
    for &(p, o) in &demos {
        // Judged again from scratch on the true mesh: a handle grasp with both directions
        // orthogonal to the grip axis.
        let outcome = truth
            .evaluate(hand, mdp.pose(p, o).unwrap(), params.spread())
            .unwrap();
        assert!(outcome.success && outcome.contacts_on_handle && outcome.approach_clear);
        assert!(outcome.margin.unwrap() >= 0.0);
        assert_eq!(labels.orientation[p], Some(o));
        assert_eq!(labels.joints[p], Some(outcome.closing.joints));
        on_handle_points += usize::from(view.handle()[p]);
        // The task's reward pays the demonstration: choose p, then o, then close.
        let (s0, ()) = env.reset(Some(0));
        assert_eq!(mdp.state(s0).unwrap(), GraspState::Start);
        let mut total = 0.0;
        for (t, a) in [p, o, 0].into_iter().enumerate() {
            let step = env.step(&a).unwrap();
            total += step.reward;
            // Only the closing ends the episode.
            assert_eq!(step.terminated, t == 2);
        }
        assert_eq!(total, 1.0);
        assert_eq!(env.state(), None, "the episode is over");
    }
    eprintln!(
        "view {view_index}: {np} points, {} grasp points, {} demonstrations, {on_handle_points} on handle points",
        labels.n_grasp_points(),
        demos.len()
    );
    // The demonstrations are spread over the handle: most are chosen on handle points (a
    // point behind the handle can also lead the approach onto it; see docs/algorithms.md
    // §11.8).
    assert!(
        2 * on_handle_points >= demos.len(),
        "{on_handle_points} of {}",
        demos.len()
    );
}
