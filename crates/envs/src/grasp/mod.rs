//! The grasp environment (paper §5.2, DESIGN.md §5): objects with exactly known handles, a
//! simulated depth camera, cloud processing, and a Barrett hand.
//!
//! Units are metres throughout; frames are right-handed with `+z` up in object frames.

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
