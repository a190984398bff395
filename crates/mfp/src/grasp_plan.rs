//! `mfp plan`: a learned grasp model (a `models/<method>.mfpm` file of `mfp grasp --out`)
//! reused on an object, new or not (paper §5.2: "grasp objects never seen").
//!
//! # What is run
//! The model file is read ([`rl_core::persist::load`]: a file of another kind or version, a
//! truncated or corrupt one is a one-line error). The object — a mesh path with its sidecar
//! `<stem>.object.toml`, or `procedural:<kind>:<seed>`, as `mfp grasp --test` — is captured
//! under the grasp protocol with `--views` views on the ring (default 8, `mfp grasp`'s
//! default): view `v` with [`capture_rng`]`(--seed, v)`, the generator of the test views of
//! `mfp grasp` (its noise seed `k` is the capture seed `seed + 1 + k`, which `metrics.json`
//! records per view as `capture_seed`). On each requested view (`--view V`, or every view)
//! the model plans its grasp ([`apprentice::GraspModel::plan`]) and the grasp is judged on
//! the true mesh ([`apprentice::judge_grasp`]): it succeeds iff the hand closes and the
//! success test passes. A view whose cloud is empty is reported as such and not planned.
//!
//! # Output
//! The JSON object: per view the grasp (its point and orientation indices, the point's
//! position and the approach pose's translation and rotation quaternion `[w, x, y, z]`) or
//! `null` when the model restarts at `t = 0` or `t = 1`, `restart` (no grasp executed: a
//! restart at any step), `executed` (the hand closes) and `success`. With `--out DIR`, per
//! planned view the Table-2-style picture `plan_<method>_view<v>.{png,svg}` (the model's
//! values at `t = 0` per point, the grasp's hand) and `plan.json`.

use std::path::{Path, PathBuf};

use apprentice::{GraspMethod, GraspModel, GraspPlan, judge_grasp};
use envs::grasp::{
    FingerJoints, GraspMdp, GraspObject, GraspOutcome, GraspParams, GraspView, PointColours,
    Polyline, RenderParams, RenderView, Rgb, Scene, SuccessParams, TrueMesh, ValidGraspParams,
    hand_polylines,
};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rl_core::persist;
use serde_json::{Value, json};

use crate::commands::CliError;
use crate::experiment::write_json;

/// Vertical field of view of the pictures (degrees), as `mfp grasp-scene`'s.
const FOV_Y: f64 = 40.0;

/// Options of `mfp plan`.
#[derive(Debug, Clone, clap::Args)]
pub struct PlanOptions {
    /// The model file (`models/<method>.mfpm` of `mfp grasp --out`).
    #[arg(long, value_name = "FILE")]
    pub model: PathBuf,
    /// The object: a mesh path with its sidecar `<stem>.object.toml`, or
    /// `procedural:<kind>:<seed>`.
    #[arg(long)]
    pub object: String,
    /// Plan on this view only (0-based, below --views) [default: every view].
    #[arg(long)]
    pub view: Option<usize>,
    /// Capture seed: view v is captured with ChaCha8 seeded by it on the stream 1 + v
    /// (`mfp grasp --seed R`'s noise seed k is R + 1 + k).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Views around the object.
    #[arg(long, default_value_t = 8)]
    pub views: usize,
    /// Output folder for the pictures `plan_<method>_view<v>.{png,svg}` and `plan.json`.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The random generator of the capture of view `v` with capture seed `seed` (module docs):
/// `ChaCha8Rng::seed_from_u64(seed)` on the stream `1 + v`.
pub fn capture_rng(seed: u64, v: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1 + v as u64);
    rng
}

/// The JSON of a grasp on a view: indices, the point's position and the approach pose.
pub fn grasp_json(mdp: &GraspMdp, view: &GraspView, grasp: Option<apprentice::Grasp>) -> Value {
    let Some(g) = grasp else {
        return Value::Null;
    };
    let position = view.points().get(g.point).map(|p| [p.x, p.y, p.z]);
    let pose = mdp.pose(g.point, g.orientation).map(|pose| {
        let t = pose.translation.vector;
        let q = pose.rotation.quaternion();
        json!({"translation": [t.x, t.y, t.z], "rotation_wxyz": [q.w, q.i, q.j, q.k]})
    });
    json!({
        "point": g.point,
        "orientation": g.orientation,
        "closes": g.closes,
        "position": position,
        "approach_pose": pose,
    })
}

/// Draws one model's plan on one view, Table 2's picture (paper §5.2): the values at `t = 0`
/// per point as colours, and the grasp's hand — closed as on the true mesh when it closes
/// (green on success, orange on failure), open otherwise. Writes `<stem>.png` and
/// `<stem>.svg` in `out` and returns their names.
#[allow(clippy::too_many_arguments)]
pub fn write_plan_picture(
    out: &Path,
    stem: &str,
    method: GraspMethod,
    object: &GraspObject,
    view: &GraspView,
    mdp: &GraspMdp,
    params: &ValidGraspParams,
    plan: &GraspPlan,
    outcome: Option<&GraspOutcome>,
    where_: &str,
) -> Result<Vec<String>, CliError> {
    let render = RenderParams::new().check()?;
    let (lo, hi) = object.mesh.bounding_box();
    let direction = view.viewpoint() - nalgebra::center(&lo, &hi);
    let (hand, spread) = (params.hand(), params.spread());
    let values: Vec<f64> = plan.start_values.clone();
    let finite = values.iter().all(|v| v.is_finite());
    let (lo_v, hi_v) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let range = (finite && hi_v > lo_v)
        .then_some((lo_v, hi_v))
        .or(Some((lo_v - 0.5, lo_v + 0.5)))
        .filter(|(a, b)| a.is_finite() && b.is_finite());
    let label = if method.learns_orientations() {
        "Q at t = 0"
    } else {
        "unary margin of grasp"
    };
    let colours = PointColours::continuous(values, range, label)?;
    let mut hands: Vec<Polyline> = Vec::new();
    let mut verdict = "no grasp".to_string();
    if let Some(g) = plan.grasp
        && let Some(pose) = mdp.pose(g.point, g.orientation)
    {
        let joints = outcome.map_or([FingerJoints::default(); 3], |o| o.closing.joints);
        let colour = if outcome.is_some_and(|o| o.success) {
            Rgb([0, 158, 115])
        } else {
            Rgb([213, 94, 0])
        };
        hands = hand_polylines(hand, pose, spread, &joints, colour, 2.5)?;
        verdict = match (outcome, g.closes) {
            (Some(o), _) if o.success => "success".into(),
            (_, false) => "restarts at t = 2".into(),
            _ => "failure".into(),
        };
    }
    let framed: Vec<_> = view
        .points()
        .iter()
        .copied()
        .chain(hands.iter().flat_map(|h| h.points.iter().copied()))
        .collect();
    let picture = RenderView::framing(&framed, direction, FOV_Y.to_radians(), 800, 600)?;
    let scene = Scene::new(view.points(), &colours)?
        .with_normals(Some(view.normals()))?
        .with_overlays(hands)?
        .with_title(format!(
            "{}: {label} on {} {where_}; grasp: {verdict}",
            method.name(),
            object.name,
        ));
    render.write_png(&scene, &picture, out.join(format!("{stem}.png")))?;
    render.write_svg(&scene, &picture, out.join(format!("{stem}.svg")))?;
    Ok(vec![format!("{stem}.png"), format!("{stem}.svg")])
}

/// Reads a grasp model file: a file that is missing, of another kind or version, truncated
/// or corrupt is an error naming the file and why.
pub fn load_model(path: &Path) -> Result<GraspModel, CliError> {
    persist::load(path).map_err(|e| CliError::Run {
        path: path.to_path_buf(),
        reason: format!("cannot read the grasp model: {e}"),
    })
}

/// `mfp plan` (module docs): the JSON object.
pub fn plan(opts: &PlanOptions) -> Result<Value, CliError> {
    if opts.views == 0 {
        return Err(CliError::Invalid {
            name: "--views",
            reason: "must be at least 1".into(),
        });
    }
    if let Some(v) = opts.view
        && v >= opts.views
    {
        return Err(CliError::Invalid {
            name: "--view",
            reason: format!("{v} is not below the {} views", opts.views),
        });
    }
    if let Some(out) = &opts.out {
        crate::runs::check_out(out)?;
    }
    let model = load_model(&opts.model)?;
    let object = crate::grasp_experiment::object_spec(&opts.object)?;
    let params = GraspParams::new().views(opts.views).check()?;
    let success = SuccessParams::default().check()?;
    let radius = params.cloud().descriptor_radius();
    let truth = TrueMesh::new(&object, success)?;
    let method = model.method();
    let views: Vec<usize> = opts
        .view
        .map_or_else(|| (0..opts.views).collect(), |v| vec![v]);
    if let Some(out) = &opts.out {
        std::fs::create_dir_all(out).map_err(|source| CliError::Io {
            path: out.clone(),
            source,
        })?;
    }
    let mut results = Vec::with_capacity(views.len());
    let mut files = Vec::new();
    for &v in &views {
        let view = GraspView::capture(&object, v, &params, &mut capture_rng(opts.seed, v))?;
        let handle_points = view.handle().iter().filter(|&&h| h).count();
        if view.is_empty() {
            results.push(json!({
                "view": v, "points": 0, "handle_points": 0, "planned": false,
                "grasp": null, "restart": true, "executed": false, "success": false,
            }));
            continue;
        }
        let mdp = GraspMdp::build(&view, &params)?;
        let plan = model
            .plan(&mdp, &view, radius)
            .map_err(crate::grasp_experiment::learner_error)?;
        let outcome = judge_grasp(&truth, params.hand(), params.spread(), &mdp, plan.grasp)
            .map_err(crate::grasp_experiment::learner_error)?;
        let executed = plan.grasp.is_some_and(|g| g.closes);
        results.push(json!({
            "view": v,
            "points": view.len(),
            "handle_points": handle_points,
            "planned": true,
            "grasp": grasp_json(&mdp, &view, plan.grasp),
            "restart": !executed,
            "executed": executed,
            "success": outcome.as_ref().is_some_and(|o| o.success),
            "margin": outcome.as_ref().and_then(|o| o.margin),
        }));
        if let Some(out) = &opts.out {
            files.extend(write_plan_picture(
                out,
                &format!("plan_{}_view{v}", method.name()),
                method,
                &object,
                &view,
                &mdp,
                &params,
                &plan,
                outcome.as_ref(),
                &format!("view {v} (capture seed {})", opts.seed),
            )?);
        }
    }
    let successes = results.iter().filter(|r| r["success"] == true).count();
    let mut value = json!({
        "command": "plan",
        "model": opts.model.display().to_string(),
        "method": method.name(),
        "object": object.name,
        "seed": opts.seed,
        "views": opts.views,
        "results": results,
        "successes": successes,
    });
    if let Some(out) = &opts.out {
        value["files"] = json!(files);
        write_json(&out.join("plan.json"), &value)?;
        value["out"] = json!(out.display().to_string());
    }
    Ok(value)
}
