//! The grasp environment (paper §5.2, docs/design.md §5): grasping unknown objects by their handles
//! from noisy, self-occluded point clouds with a Barrett hand.
//!
//! - Objects with exactly known handles: meshes from OBJ, STL or PLY with their
//!   `<stem>.object.toml` sidecar ([`load_object`]) and ten procedural kinds
//!   ([`procedural_object`], [`PROCEDURAL_KINDS`]).
//! - A seeded depth camera ([`DepthCamera`]) and the cloud processing ([`ValidCloudParams`]:
//!   voxels, normals, scatter descriptors, the k-NN graph).
//! - The Barrett hand ([`BarrettHand`]): kinematics, the approach along a normal
//!   ([`approach_pose`]) and the closing simulation that yields the 30 collision features.
//! - The 3-step grasp MDP of one view ([`GraspView`], [`GraspMdp`], [`GraspEnv`]): features R1
//!   and R2, the state graphs, the explicit finite model.
//! - The ground truth: the success test on the true mesh ([`TrueMesh`]) and the expert
//!   ([`expert_labels`]); learners never see either.
//! - Pictures of clouds coloured by labels or values, to PNG and SVG ([`ValidRenderParams`]).
//!
//! Units are metres throughout; frames are right-handed with `+z` up in object frames. The
//! choices the paper leaves open are derived in `docs/algorithms.md` §11.

mod camera;
mod cloud;
mod hand;
mod mesh;
mod objects;
mod render;

pub use mesh::{GraspObject, Mesh, PointCloud};
// camera re-exports
pub use camera::{
    CameraParams, DepthCamera, NOISE_SIGMA_0, NOISE_SIGMA_2, NOISE_Z_0, ScanTarget,
    ValidCameraParams, sigma_z,
};
// cloud re-exports
pub use cloud::{CloudParams, ScatterDescriptor, ValidCloudParams};
// hand re-exports
pub use hand::{
    BarrettHand, Closing, ClosingCloud, FINGER_POINTS, FingerJoints, HandParams, POINTS_PER_FINGER,
    Palm, hand_pose,
};
// objects re-exports
pub use objects::{
    BoxShape, CupShape, MeshFormat, MugShape, PanShape, load_object, parse_mesh, sphere_mesh,
};
// shapes re-exports
pub use objects::{
    BottleShape, BucketShape, KettleShape, PROCEDURAL_KINDS, PitcherShape, RingMugShape,
    TeapotShape, procedural_object,
};
// render re-exports
pub use render::{
    NEAR, PALETTE, PointColours, Polyline, Raster, RenderParams, RenderView, Rgb, Scene,
    ValidRenderParams, hand_polylines, viridis,
};
// approach re-exports
mod approach;
pub use approach::{DEFAULT_CLEARANCE, approach_pose};
// mdp re-exports
mod mdp;
pub use mdp::{
    GraspEnv, GraspMdp, GraspParams, GraspState, GraspView, R1_DIM, R2_DIM, ValidGraspParams,
    r1_features, r2_features,
};
// success re-exports
mod success;
pub use success::{GraspOutcome, SuccessParams, TrueMesh, ValidSuccessParams};
// expert re-exports
mod expert;
pub use expert::{ExpertLabels, expert_labels};
