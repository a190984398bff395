//! `mfp grasp-scene`: pictures of one object's clouds under the grasp protocol (docs/design.md §5):
//! every view's cloud coloured by the ground-truth handle labels, and by the expert's choices
//! with its demonstrated grasps drawn as closed hands.

use std::path::{Path, PathBuf};

use envs::EnvError;
use envs::grasp::{
    GraspMdp, GraspObject, GraspParams, GraspView, PALETTE, PROCEDURAL_KINDS, PointColours,
    Polyline, RenderParams, RenderView, Scene, SuccessParams, TrueMesh, expert_labels,
    hand_polylines, load_object, procedural_object,
};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use serde_json::{Value, json};

use crate::commands::{CliError, write_atomic};

/// Vertical field of view of the pictures (degrees).
const FOV_Y: f64 = 40.0;

/// Options of `mfp grasp-scene`.
#[derive(Debug, Clone, clap::Args)]
pub struct SceneOptions {
    /// Seed of the camera noise and of the expert's choice of demonstrations.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Views around the object (at 30° elevation and 0.8 m, docs/design.md §5).
    #[arg(long, default_value_t = 8)]
    pub views: usize,
    /// Hand orientations about the approach axis, over 180°.
    #[arg(long, default_value_t = 8)]
    pub orientations: usize,
    /// Demonstrations drawn per view (the paper trains on six).
    #[arg(long, default_value_t = 6)]
    pub demos: usize,
    /// Picture width in pixels (the height is three quarters of it).
    #[arg(long, default_value_t = 800)]
    pub width: u32,
}

impl Default for SceneOptions {
    fn default() -> Self {
        SceneOptions {
            seed: 0,
            views: 8,
            orientations: 8,
            demos: 6,
            width: 800,
        }
    }
}

/// Reads the object named on the command line: `procedural:<kind>:<seed>`, a sidecar
/// `<stem>.object.toml`, or a mesh path with its sidecar `<stem>.object.toml` beside it.
pub fn resolve_object(spec: &str) -> Result<GraspObject, CliError> {
    if let Some(rest) = spec.strip_prefix("procedural:") {
        let (kind, seed) = rest.rsplit_once(':').ok_or_else(|| CliError::Invalid {
            name: "OBJECT",
            reason: format!(
                "`{spec}`: expected procedural:<kind>:<seed> with kind one of {}",
                PROCEDURAL_KINDS.join(", ")
            ),
        })?;
        let seed: u64 = seed.parse().map_err(|_| CliError::Invalid {
            name: "OBJECT",
            reason: format!("`{spec}`: the seed `{seed}` is not an unsigned integer"),
        })?;
        return Ok(procedural_object(kind, seed)?);
    }
    Ok(load_object(sidecar_of(Path::new(spec)))?)
}

/// The sidecar of a mesh path (`<stem>.object.toml` beside it), or the path itself when it is
/// a sidecar.
fn sidecar_of(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    if name.ends_with(".object.toml") {
        return path.to_path_buf();
    }
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!("{stem}.object.toml"))
}

/// `mfp grasp-scene OBJECT --out DIR`: for every view of the protocol, captures the cloud,
/// builds the grasp MDP and the expert's labels on the true mesh, and writes
/// `view<k>_labels.{png,svg}` (points coloured by ground-truth handle labels) and
/// `view<k>_expert.{png,svg}` (points where the expert grasps and where it restarts, with its
/// demonstrations drawn as closed hands), plus `scene.json` with the counts. Each picture looks
/// at the cloud from its camera's side.
pub fn grasp_scene(spec: &str, out: &Path, opts: &SceneOptions) -> Result<Value, CliError> {
    if !(64..=4096).contains(&opts.width) {
        return Err(CliError::Invalid {
            name: "--width",
            reason: format!("{} is outside 64..=4096", opts.width),
        });
    }
    let object = resolve_object(spec)?;
    std::fs::create_dir_all(out).map_err(|source| CliError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let params = GraspParams::new()
        .views(opts.views)
        .orientations(opts.orientations)
        .check()?;
    let hand = *params.hand();
    let spread = params.spread();
    let truth = TrueMesh::new(&object, SuccessParams::default().check()?)?;
    let render = RenderParams::new().check()?;
    let (width, height) = (opts.width, opts.width * 3 / 4);
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let views = GraspView::capture_all(&object, &params, &mut rng)?;
    // The protocol's cameras look at the centre of the object's bounding box.
    let (lo, hi) = object.mesh.bounding_box();
    let look_at = nalgebra::center(&lo, &hi);
    let mut reports = Vec::new();
    for (k, view) in views.iter().enumerate() {
        let mdp = GraspMdp::build(view, &params)?;
        let n_o = mdp.num_orientations();
        let labels = expert_labels(&truth, &hand, mdp.poses(), n_o, spread)?;
        let demos = labels.demonstrations(opts.demos, &mut rng);
        // From the object's centre towards the camera: the side the camera saw.
        let direction = view.viewpoint() - look_at;
        let picture =
            RenderView::framing(view.points(), direction, FOV_Y.to_radians(), width, height)?;

        let handle = PointColours::flags(view.handle(), "body", "handle");
        let scene = Scene::new(view.points(), &handle)?
            .with_normals(Some(view.normals()))?
            .with_title(format!(
                "{}: view {k}, ground-truth handle labels",
                object.name
            ));
        let labels_stem = out.join(format!("view{k}_labels"));
        render.write_png(&scene, &picture, labels_stem.with_extension("png"))?;
        render.write_svg(&scene, &picture, labels_stem.with_extension("svg"))?;

        let grasps: Vec<bool> = labels.orientation.iter().map(|o| o.is_some()).collect();
        let expert = PointColours::flags(&grasps, "restart", "grasp");
        // Each demonstration's hand, closed on the true mesh, in its own colour (the palette
        // after the two of the point classes).
        let mut hands: Vec<Polyline> = Vec::new();
        for (i, &(p, o)) in demos.iter().enumerate() {
            // A demonstration is a successful grasp: it has a pose and closed joints.
            let (Some(pose), Some(joints)) = (mdp.pose(p, o), labels.joints[p]) else {
                continue;
            };
            hands.extend(hand_polylines(
                &hand,
                pose,
                spread,
                &joints,
                PALETTE[2 + i % (PALETTE.len() - 2)],
                2.0,
            )?);
        }
        // Framed on the cloud and the hands, which stand far out of it.
        let framed: Vec<_> = view
            .points()
            .iter()
            .copied()
            .chain(hands.iter().flat_map(|h| h.points.iter().copied()))
            .collect();
        let expert_picture =
            RenderView::framing(&framed, direction, FOV_Y.to_radians(), width, height)?;
        let scene = Scene::new(view.points(), &expert)?
            .with_normals(Some(view.normals()))?
            .with_overlays(hands)?
            .with_title(format!(
                "{}: view {k}, expert grasps ({} demonstrations)",
                object.name,
                demos.len()
            ));
        let expert_stem = out.join(format!("view{k}_expert"));
        render.write_png(&scene, &expert_picture, expert_stem.with_extension("png"))?;
        render.write_svg(&scene, &expert_picture, expert_stem.with_extension("svg"))?;

        reports.push(json!({
            "view": k,
            "points": view.len(),
            "handle_points": view.handle().iter().filter(|&&h| h).count(),
            "handle_visible": view.has_handle_points(),
            "grasp_points": labels.n_grasp_points(),
            "successful_grasps": labels.success.iter().filter(|&&s| s).count(),
            "demonstrations": demos.iter().map(|&(p, o)| json!([p, o])).collect::<Vec<_>>(),
            "files": [
                format!("view{k}_labels.png"), format!("view{k}_labels.svg"),
                format!("view{k}_expert.png"), format!("view{k}_expert.svg"),
            ],
        }));
    }
    let value = json!({
        "object": object.name,
        "spec": spec,
        "has_handle": object.has_handle(),
        "triangles": object.mesh.triangles().len(),
        "seed": opts.seed,
        "orientations": opts.orientations,
        "views": reports,
        "out": out.display().to_string(),
    });
    write_atomic(
        &out.join("scene.json"),
        serde_json::to_string_pretty(&value)
            .unwrap_or_default()
            .as_bytes(),
    )?;
    Ok(value)
}

impl From<EnvError> for CliError {
    fn from(e: EnvError) -> Self {
        CliError::Env(e)
    }
}
