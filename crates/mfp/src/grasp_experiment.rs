//! `mfp grasp`: the apprenticeship-learning experiment of paper §5.2 (DESIGN.md §5 "Grasp",
//! the §6 contract): learn to grasp handles from six demonstrations on one object, grasp
//! objects never seen — the paper's Figure 2 (success rate per object and method) and Table 2
//! (the Q-values at `t = 0` on the cloud, with the chosen grasp).
//!
//! # What is run
//! - **Training.** The training object (default the real pybullet mug,
//!   `data/objects/pybullet_mug.obj`) is captured from every view of the protocol (8 views
//!   at 30° elevation and 0.8 m, camera noise from `--seed`, the random stream 0). Among its
//!   views with a visible handle, the `--train-views` (default 2) with the most points where
//!   the expert grasps (ties to the smaller view index) are the training views: on the
//!   pybullet mug about 2,000 points × 8 orientations. `--demos` (default 6, the paper's
//!   number) demonstrations in all are split over them as evenly as possible, the first views
//!   taking the remainder, each view's drawn by [`envs::grasp::ExpertLabels::demonstrations`]
//!   from the same generator after the captures. Every state of the training views is
//!   labelled by the expert (DESIGN.md §5's full labelling; [`apprentice::grasp`] has the
//!   layers and labels).
//! - **Methods** (`--methods`, default all): `al-mrf` (AL-MRF, Algorithm 2's plan),
//!   `maxent-irl` (maximum causal entropy IRL on the demonstrations, the optimal policy of the
//!   learned reward), `amn` and `logistic` (classifiers of the points by R1 at `t = 1`, closing
//!   by the principal-axis rule), the ablation `al-mrf-lambda0`, and `amn-max-margin` (the
//!   AMN trained by max margin, Taskar et al. 2004, [`apprentice::learn_amn_max_margin`]), each
//!   with its documented defaults ([`apprentice::GraspModel::learn`]); none is tuned for this
//!   run (the same budget, zero, for every method).
//! - **Test.** Every `--test` object (default: the metaworld mug of `data/objects` and four
//!   procedural kinds with handles: a mug, a kettle, a pitcher and a teapot, seed 1 each) ×
//!   `--views` views × `--seeds` camera-noise seeds (default 2): seed `k` of view `v` captures
//!   with `ChaCha8Rng::seed_from_u64(seed + 1 + k)` on the random stream `1 + v`, so every
//!   method meets the same clouds, and no test cloud shares random numbers with training. A
//!   view with no handle point in its cloud is reported apart and not counted. A grasp
//!   succeeds iff it is executed (the hand closes) and the success test on the true mesh
//!   passes; a method that restarts fails.
//! - **Rates.** Per method and object the fraction of successful grasps over the counted
//!   views; `mean` the mean of the per-object rates (an object without a counted view has no
//!   rate, `null`, and is left out of the mean). Beside them, the *expert ceiling*: the
//!   fraction of counted views on which any grasp succeeds at all.
//! - **Comparisons** in `report.md`: AL-MRF against each other method by the difference of
//!   their success indicators paired by view (the same clouds), its mean ± standard error,
//!   and a verdict when it exceeds [`crate::experiment::SIGNIFICANCE`] standard errors; and
//!   whether AL-MRF's mean reaches the target of 0.7.
//! - **Parallelism.** The test views run in parallel (rayon), each from its own seed, and the
//!   results are collected in order: the numbers are the same whatever the thread count
//!   (timings aside).
//!
//! # Files (`--out DIR`)
//! `metrics.json` (the `--json` object, the training set's sizes, learning seconds and the
//! likelihood methods per method — AL-MRF's [`apprentice::LearnReport`] — planning seconds,
//! the expert ceiling, the comparisons and every view's outcome), `figure2.svg`/`.png` (bar
//! chart: success rate per object, one bar per method), `table2_<method>.svg`/`.png` (on the
//! first counted test view: the method's values at `t = 0` per point, as colours, with its
//! grasp's hand — closed as on the true mesh when it closes, open otherwise), `config.toml`
//! and `report.md`. Nothing is written when an argument is invalid.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use apprentice::{
    ApprenticeError, Grasp, GraspMethod, GraspModel, GraspPlan, GraspTrainingView, judge_grasp,
    patch_orientation,
};
use envs::grasp::{
    FingerJoints, GraspMdp, GraspObject, GraspOutcome, GraspParams, GraspView, PointColours,
    Polyline, RenderParams, RenderView, Rgb, Scene, SuccessParams, TrueMesh, ValidGraspParams,
    expert_labels, hand_polylines,
};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rayon::prelude::*;
use serde_json::{Map, Value, json};

use crate::commands::{CliError, write_atomic};
use crate::experiment::{
    SIGNIFICANCE, TomlValue, command_line, markdown_table, toml_document, versions, write_json,
};
use crate::grasp::resolve_object;
use crate::plot::{BarChart, Bars};

/// The default training object (relative to the repository root).
pub const DEFAULT_TRAIN: &str = "data/objects/pybullet_mug.obj";
/// The default test objects.
pub const DEFAULT_TEST: [&str; 5] = [
    "data/objects/metaworld_mug.obj",
    "procedural:mug:1",
    "procedural:kettle:1",
    "procedural:pitcher:1",
    "procedural:teapot:1",
];
/// The target for AL-MRF's mean success rate on unseen objects.
pub const TARGET_RATE: f64 = 0.7;
/// Vertical field of view of the Table 2 pictures (degrees), as `mfp grasp-scene`'s.
const FOV_Y: f64 = 40.0;

/// Options of `mfp grasp`.
#[derive(Debug, Clone, clap::Args, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default, rename_all = "kebab-case")]
pub struct GraspOptions {
    /// The training object: a mesh path with its sidecar `<stem>.object.toml`, or
    /// `procedural:<kind>:<seed>`.
    #[arg(long, default_value = DEFAULT_TRAIN)]
    pub train: String,
    /// The test objects [default: the metaworld mug and four procedural handled kinds].
    #[arg(long, num_args = 1..)]
    pub test: Vec<String>,
    /// Seed of the run (training capture and demonstrations; test noise seeds follow it).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Camera-noise seeds per test view.
    #[arg(long, default_value_t = 2)]
    pub seeds: usize,
    /// Views around each object.
    #[arg(long, default_value_t = 8)]
    pub views: usize,
    /// Methods, comma-separated or repeated: al-mrf, maxent-irl, amn, logistic,
    /// al-mrf-lambda0, amn-max-margin [default: all].
    #[arg(long, value_delimiter = ',', num_args = 1..)]
    pub methods: Vec<String>,
    /// Training views (those with the most expert grasp points).
    #[arg(long, default_value_t = 2)]
    pub train_views: usize,
    /// Demonstrations in all, over the training views (the paper trains on six).
    #[arg(long, default_value_t = 6)]
    pub demos: usize,
    /// Output folder for metrics.json, figure2.{svg,png}, table2_METHOD.{svg,png},
    /// config.toml and report.md.
    #[arg(long)]
    #[serde(skip)]
    pub out: Option<PathBuf>,
}

impl Default for GraspOptions {
    fn default() -> Self {
        GraspOptions {
            train: DEFAULT_TRAIN.into(),
            test: Vec::new(),
            seed: 0,
            seeds: 2,
            views: 8,
            methods: Vec::new(),
            train_views: 2,
            demos: 6,
            out: None,
        }
    }
}

/// The result of `mfp grasp`: the `--json` object and a compact summary.
#[derive(Debug, Clone)]
pub struct GraspResult {
    /// `{"experiment": "grasp", "train", "methods": {NAME: {"per_object": {OBJECT: rate},
    /// "mean"}}, ...}`.
    pub json: Value,
    /// Per method the mean rate and its times, for a reader.
    pub summary: Value,
}

/// A learner's errors as the command's: an environment error as such (the object, the
/// views), the others as apprenticeship-learning errors.
fn learner_error(e: ApprenticeError) -> CliError {
    match e {
        ApprenticeError::Env(e) => CliError::Env(e),
        e => CliError::Apprentice(e),
    }
}

/// One training view: which view, its sizes, its demonstrations.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainView {
    /// The view's index on the ring.
    pub view: usize,
    /// Its surface points `P`.
    pub points: usize,
    /// Its (point, orientation) pairs `P·O`.
    pub pairs: usize,
    /// Points at which the expert grasps.
    pub grasp_points: usize,
    /// Pairs at which closing succeeds.
    pub successful_pairs: usize,
    /// The demonstrations `(point, orientation)` drawn on it.
    pub demos: Vec<(usize, usize)>,
}

/// One method's outcome on one test view.
#[derive(Debug, Clone)]
struct MethodOutcome {
    grasp: Option<Grasp>,
    outcome: Option<GraspOutcome>,
    plan_seconds: f64,
    /// The grasp's point is one where some orientation succeeds (the expert grasps there):
    /// separates a wrong point from a wrong orientation or a restart.
    graspable_point: bool,
}

impl MethodOutcome {
    fn success(&self) -> bool {
        self.outcome.as_ref().is_some_and(|o| o.success)
    }
}

/// One test view's outcomes.
struct TestView {
    object: usize,
    seed: usize,
    view: usize,
    points: usize,
    handle_points: usize,
    /// `Some` where the view is counted (a handle point is visible).
    counted: Option<Counted>,
}

struct Counted {
    build_seconds: f64,
    /// Whether any (point, orientation) of the view succeeds (the expert ceiling).
    expert_can: bool,
    /// Points at which the expert grasps.
    expert_points: usize,
    /// Of those, the points at which the principal-axis rule's orientation succeeds.
    rule_points: usize,
    methods: Vec<MethodOutcome>,
}

fn object_spec(spec: &str) -> Result<GraspObject, CliError> {
    let fallback = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(spec);
    // The defaults name the repository's data; found from anywhere inside a checkout.
    let defaults = std::iter::once(DEFAULT_TRAIN).chain(DEFAULT_TEST);
    if !spec.starts_with("procedural:")
        && !Path::new(spec).exists()
        && defaults.into_iter().any(|d| d == spec)
        && fallback.exists()
    {
        return resolve_object(&fallback.to_string_lossy());
    }
    resolve_object(spec)
}

fn methods_of(names: &[String]) -> Result<Vec<GraspMethod>, CliError> {
    if names.is_empty() {
        return Ok(GraspMethod::ALL.to_vec());
    }
    let mut out = Vec::with_capacity(names.len());
    for n in names {
        let m = GraspMethod::from_name(n).ok_or_else(|| CliError::Invalid {
            name: "--methods",
            reason: format!(
                "unknown method `{n}` (known: {})",
                GraspMethod::ALL.map(GraspMethod::name).join(", ")
            ),
        })?;
        if out.contains(&m) {
            return Err(CliError::Invalid {
                name: "--methods",
                reason: format!("`{n}` is listed twice"),
            });
        }
        out.push(m);
    }
    Ok(out)
}

fn check_options(opts: &GraspOptions) -> Result<(), CliError> {
    for (name, v) in [
        ("--seeds", opts.seeds),
        ("--views", opts.views),
        ("--train-views", opts.train_views),
        ("--demos", opts.demos),
    ] {
        if v == 0 {
            return Err(CliError::Invalid {
                name,
                reason: "must be at least 1".into(),
            });
        }
    }
    if opts.train_views > opts.views {
        return Err(CliError::Invalid {
            name: "--train-views",
            reason: format!("{} is more than the {} views", opts.train_views, opts.views),
        });
    }
    if let Some(out) = &opts.out
        && out.exists()
        && !out.is_dir()
    {
        return Err(CliError::Invalid {
            name: "--out",
            reason: format!("{} exists and is not a folder", out.display()),
        });
    }
    Ok(())
}

/// `mfp grasp` with the run-control flags (crate::runs): the entry point of the command line
/// and of `mfp reproduce`.
pub fn run(
    opts: &GraspOptions,
    args: &crate::runs::RunArgs,
) -> Result<crate::runs::Outcome, CliError> {
    if args.shard.is_some() || args.resume || args.merging {
        return Err(CliError::Invalid {
            name: "--shard",
            reason: "this experiment does not store its trials yet".into(),
        });
    }
    let r = grasp(opts)?;
    Ok(crate::runs::Outcome {
        experiment: "grasp",
        json: r.json,
        summary: r.summary,
        claims: Vec::new(),
        figures: vec!["figure2.png".into()],
        complete: true,
    })
}

/// `mfp grasp` (module docs).
pub fn grasp(opts: &GraspOptions) -> Result<GraspResult, CliError> {
    let wall = Instant::now();
    check_options(opts)?;
    let methods = methods_of(&opts.methods)?;
    let test_specs: Vec<String> = if opts.test.is_empty() {
        DEFAULT_TEST.iter().map(|s| s.to_string()).collect()
    } else {
        opts.test.clone()
    };
    let train_object = object_spec(&opts.train)?;
    let test_objects: Vec<GraspObject> = test_specs
        .iter()
        .map(|s| object_spec(s))
        .collect::<Result<_, _>>()?;
    let names: Vec<String> = test_objects.iter().map(|o| o.name.clone()).collect();
    for (i, n) in names.iter().enumerate() {
        if names[..i].contains(n) {
            return Err(CliError::Invalid {
                name: "--test",
                reason: format!("two test objects are both named `{n}`"),
            });
        }
    }
    let params = GraspParams::new().views(opts.views).check()?;
    let success = SuccessParams::default().check()?;
    let radius = params.cloud().descriptor_radius();

    // Training data.
    let clock = Instant::now();
    let (train_views, training) = training_set(&train_object, &params, success, opts)?;
    let data_seconds = clock.elapsed().as_secs_f64();
    let mut models = Vec::with_capacity(methods.len());
    let mut learn_seconds = Vec::with_capacity(methods.len());
    for &m in &methods {
        let clock = Instant::now();
        models.push(GraspModel::learn(m, &training).map_err(learner_error)?);
        learn_seconds.push(clock.elapsed().as_secs_f64());
        tracing::info!(method = m.name(), seconds = learn_seconds.last(), "learned");
    }
    drop(training);

    // Test views, in parallel.
    let truths: Vec<TrueMesh> = test_objects
        .par_iter()
        .map(|o| TrueMesh::new(o, success))
        .collect::<Result<_, _>>()?;
    let tasks: Vec<(usize, usize, usize)> = (0..test_objects.len())
        .flat_map(|o| (0..opts.seeds).flat_map(move |s| (0..opts.views).map(move |v| (o, s, v))))
        .collect();
    let results: Vec<Result<TestView, CliError>> = tasks
        .par_iter()
        .map(|&(o, s, v)| {
            test_view(
                &test_objects[o],
                &truths[o],
                &params,
                &models,
                radius,
                opts.seed,
                (o, s, v),
            )
        })
        .collect();
    let tests: Vec<TestView> = results.into_iter().collect::<Result<_, _>>()?;

    let rates = Rates::new(&tests, test_objects.len(), methods.len());
    let mut method_json = Map::new();
    for (k, m) in methods.iter().enumerate() {
        let mut per = Map::new();
        for (o, n) in names.iter().enumerate() {
            per.insert(n.clone(), json!(rates.rate[k][o]));
        }
        method_json.insert(
            m.name().into(),
            json!({"per_object": per, "mean": rates.mean[k]}),
        );
    }
    let counted: Map<String, Value> = names
        .iter()
        .enumerate()
        .map(|(o, n)| (n.clone(), json!(rates.counted[o])))
        .collect();
    let json = json!({
        "experiment": "grasp",
        "train": train_object.name,
        "test": names,
        "seed": opts.seed,
        "seeds": opts.seeds,
        "views": opts.views,
        "counted_views": counted,
        "methods": method_json,
    });
    let plan_stats: Vec<(f64, f64)> = (0..methods.len())
        .map(|k| plan_seconds(&tests, k))
        .collect();
    let summary = json!({
        "experiment": "grasp",
        "train": train_object.name,
        "mean_success": methods.iter().zip(&rates.mean)
            .map(|(m, r)| (m.name().to_string(), json!(r)))
            .collect::<Map<String, Value>>(),
        "learn_seconds": methods.iter().zip(&learn_seconds)
            .map(|(m, s)| (m.name().to_string(), json!(round3(*s))))
            .collect::<Map<String, Value>>(),
        "plan_seconds_mean": methods.iter().zip(&plan_stats)
            .map(|(m, s)| (m.name().to_string(), json!(round3(s.0))))
            .collect::<Map<String, Value>>(),
        "wall_seconds": round3(wall.elapsed().as_secs_f64()),
    });
    let mut result = GraspResult { json, summary };
    if let Some(out) = &opts.out {
        let run = Run {
            opts,
            methods: &methods,
            models: &models,
            learn_seconds: &learn_seconds,
            data_seconds,
            train_object: &train_object,
            train_views: &train_views,
            test_objects: &test_objects,
            truths: &truths,
            names: &names,
            tests: &tests,
            rates: &rates,
            params: &params,
            radius,
        };
        write_outputs(out, &run, &result.json, wall)?;
        result.summary["out"] = json!(out.display().to_string());
    }
    Ok(result)
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

/// Captures the training object, picks the training views and draws the demonstrations
/// (module docs: `opts.seed`, `opts.train_views`, `opts.demos` and the protocol's views of
/// `params`); returns each training view's sizes and its training forms. Errors: an object on
/// whose views the expert grasps nowhere, and the environment's.
pub fn training_set(
    object: &GraspObject,
    params: &ValidGraspParams,
    success: envs::grasp::ValidSuccessParams,
    opts: &GraspOptions,
) -> Result<(Vec<TrainView>, Vec<GraspTrainingView>), CliError> {
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let truth = TrueMesh::new(object, success)?;
    let views = GraspView::capture_all(object, params, &mut rng)?;
    let mut candidates = Vec::new();
    for (v, view) in views.iter().enumerate() {
        if !view.has_handle_points() {
            continue;
        }
        let mdp = GraspMdp::build(view, params)?;
        let labels = expert_labels(
            &truth,
            params.hand(),
            mdp.poses(),
            mdp.num_orientations(),
            params.spread(),
        )?;
        if labels.n_grasp_points() > 0 {
            candidates.push((v, mdp, labels));
        }
    }
    if candidates.is_empty() {
        return Err(CliError::Invalid {
            name: "--train",
            reason: format!(
                "`{}`: the expert grasps on none of its {} views (no handle, or no successful grasp)",
                object.name,
                views.len()
            ),
        });
    }
    // The most grasp points first; a stable sort keeps ties in view order.
    candidates.sort_by_key(|(_, _, l)| std::cmp::Reverse(l.n_grasp_points()));
    candidates.truncate(opts.train_views);
    let n = candidates.len();
    let mut train = Vec::with_capacity(n);
    let mut data = Vec::with_capacity(n);
    for (i, (v, mdp, labels)) in candidates.iter().enumerate() {
        let share = opts.demos / n + usize::from(i < opts.demos % n);
        if share == 0 {
            continue;
        }
        let demos = labels.demonstrations(share, &mut rng);
        data.push(GraspTrainingView::new(mdp, labels, &demos).map_err(learner_error)?);
        train.push(TrainView {
            view: *v,
            points: mdp.num_points(),
            pairs: mdp.num_points() * mdp.num_orientations(),
            grasp_points: labels.n_grasp_points(),
            successful_pairs: labels.success.iter().filter(|&&s| s).count(),
            demos,
        });
    }
    Ok((train, data))
}

/// The random generator of test view `v`, noise seed `s` (module docs).
fn test_rng(seed: u64, s: usize, v: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(1 + s as u64));
    rng.set_stream(1 + v as u64);
    rng
}

fn test_view(
    object: &GraspObject,
    truth: &TrueMesh,
    params: &ValidGraspParams,
    models: &[GraspModel],
    radius: f64,
    seed: u64,
    (o, s, v): (usize, usize, usize),
) -> Result<TestView, CliError> {
    let view = GraspView::capture(object, v, params, &mut test_rng(seed, s, v))?;
    let handle_points = view.handle().iter().filter(|&&h| h).count();
    let mut out = TestView {
        object: o,
        seed: s,
        view: v,
        points: view.len(),
        handle_points,
        counted: None,
    };
    if !view.has_handle_points() {
        return Ok(out);
    }
    let clock = Instant::now();
    let mdp = GraspMdp::build(&view, params)?;
    let build_seconds = clock.elapsed().as_secs_f64();
    let ceiling = expert_labels(
        truth,
        params.hand(),
        mdp.poses(),
        mdp.num_orientations(),
        params.spread(),
    )?;
    // How good the classifiers' closing rule can be on this view: at the points where the
    // expert grasps, does the rule's orientation succeed?
    let rule_points = (0..mdp.num_points())
        .filter(|&p| ceiling.orientation[p].is_some())
        .filter(|&p| {
            patch_orientation(&mdp, &view, radius, p).is_some_and(|o| ceiling.succeeds(p, o))
        })
        .count();
    let mut methods = Vec::with_capacity(models.len());
    for model in models {
        let clock = Instant::now();
        let plan = model.plan(&mdp, &view, radius).map_err(learner_error)?;
        let plan_seconds = clock.elapsed().as_secs_f64();
        let outcome = judge_grasp(truth, params.hand(), params.spread(), &mdp, plan.grasp)
            .map_err(learner_error)?;
        methods.push(MethodOutcome {
            graspable_point: plan
                .grasp
                .is_some_and(|g| ceiling.orientation[g.point].is_some()),
            grasp: plan.grasp,
            outcome,
            plan_seconds,
        });
    }
    out.counted = Some(Counted {
        build_seconds,
        expert_can: ceiling.n_grasp_points() > 0,
        expert_points: ceiling.n_grasp_points(),
        rule_points,
        methods,
    });
    Ok(out)
}

/// Per method and object: successes over counted views.
struct Rates {
    /// `rate[method][object]`.
    rate: Vec<Vec<Option<f64>>>,
    /// Mean of each method's present per-object rates.
    mean: Vec<Option<f64>>,
    /// Counted views per object.
    counted: Vec<usize>,
    /// Views without a handle point per object.
    skipped: Vec<usize>,
    /// The expert ceiling per object.
    ceiling: Vec<Option<f64>>,
}

fn mean_of(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let present: Vec<f64> = values.flatten().collect();
    (!present.is_empty()).then(|| present.iter().sum::<f64>() / present.len() as f64)
}

impl Rates {
    fn new(tests: &[TestView], n_objects: usize, n_methods: usize) -> Rates {
        let mut successes = vec![vec![0usize; n_objects]; n_methods];
        let mut counted = vec![0usize; n_objects];
        let mut skipped = vec![0usize; n_objects];
        let mut can = vec![0usize; n_objects];
        for t in tests {
            match &t.counted {
                None => skipped[t.object] += 1,
                Some(c) => {
                    counted[t.object] += 1;
                    can[t.object] += usize::from(c.expert_can);
                    for (k, m) in c.methods.iter().enumerate() {
                        successes[k][t.object] += usize::from(m.success());
                    }
                }
            }
        }
        let frac = |a: usize, n: usize| (n > 0).then(|| a as f64 / n as f64);
        let rate: Vec<Vec<Option<f64>>> = successes
            .iter()
            .map(|s| (0..n_objects).map(|o| frac(s[o], counted[o])).collect())
            .collect();
        let mean = rate.iter().map(|r| mean_of(r.iter().copied())).collect();
        let ceiling = (0..n_objects).map(|o| frac(can[o], counted[o])).collect();
        Rates {
            rate,
            mean,
            counted,
            skipped,
            ceiling,
        }
    }
}

/// Mean and largest planning seconds of method `k` over the counted views.
fn plan_seconds(tests: &[TestView], k: usize) -> (f64, f64) {
    let s: Vec<f64> = tests
        .iter()
        .filter_map(|t| t.counted.as_ref().map(|c| c.methods[k].plan_seconds))
        .collect();
    if s.is_empty() {
        return (0.0, 0.0);
    }
    (
        s.iter().sum::<f64>() / s.len() as f64,
        s.iter().copied().fold(0.0, f64::max),
    )
}

/// AL-MRF minus method `k`, paired by counted view: `(mean, stderr, n)` of the success
/// differences.
fn paired_difference(tests: &[TestView], a: usize, k: usize) -> (f64, f64, usize) {
    let d: Vec<f64> = tests
        .iter()
        .filter_map(|t| t.counted.as_ref())
        .map(|c| {
            f64::from(u8::from(c.methods[a].success()))
                - f64::from(u8::from(c.methods[k].success()))
        })
        .collect();
    let n = d.len();
    if n == 0 {
        return (0.0, 0.0, 0);
    }
    let mean = d.iter().sum::<f64>() / n as f64;
    let se = if n > 1 {
        let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        (var / n as f64).sqrt()
    } else {
        0.0
    };
    (mean, se, n)
}

/// The verdict on a paired difference (AL-MRF minus a baseline), by the rule of the module
/// docs.
fn verdict(mean: f64, se: f64, n: usize, other: &str) -> String {
    if n == 0 {
        return "no counted view".into();
    }
    if mean > SIGNIFICANCE * se && mean > 0.0 {
        format!("AL-MRF beats `{other}`")
    } else if mean < -SIGNIFICANCE * se && mean < 0.0 {
        format!("`{other}` beats AL-MRF")
    } else {
        format!("no clear difference from `{other}`")
    }
}

/// Everything the files need.
struct Run<'a> {
    opts: &'a GraspOptions,
    methods: &'a [GraspMethod],
    models: &'a [GraspModel],
    learn_seconds: &'a [f64],
    data_seconds: f64,
    train_object: &'a GraspObject,
    train_views: &'a [TrainView],
    test_objects: &'a [GraspObject],
    truths: &'a [TrueMesh],
    names: &'a [String],
    tests: &'a [TestView],
    rates: &'a Rates,
    params: &'a ValidGraspParams,
    radius: f64,
}

fn fmt_rate(r: Option<f64>) -> String {
    r.map_or("–".into(), |r| format!("{r:.3}"))
}

fn write_outputs(out: &Path, run: &Run<'_>, json: &Value, wall: Instant) -> Result<(), CliError> {
    std::fs::create_dir_all(out).map_err(|source| CliError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let almrf = run.methods.iter().position(|&m| m == GraspMethod::AlMrf);

    // Figure 2.
    let mut chart = BarChart::new(
        format!(
            "Grasping unseen objects (trained on {}): success rate per object",
            run.train_object.name
        ),
        "test object",
        "success rate",
        run.names.to_vec(),
    );
    for (k, m) in run.methods.iter().enumerate() {
        chart = chart.with_group(Bars::new(m.name(), run.rates.rate[k].clone()));
    }
    chart.write(out, "figure2")?;

    // Table 2 on the first counted view.
    let table2 = run.tests.iter().find(|t| t.counted.is_some());
    let mut table2_files = Vec::new();
    if let Some(t) = table2 {
        table2_files = write_table2(out, run, t)?;
    }

    // metrics.json.
    let mut metrics = json.clone();
    let plan_stats: Vec<(f64, f64)> = (0..run.methods.len())
        .map(|k| plan_seconds(run.tests, k))
        .collect();
    let mut per_method = Map::new();
    for (k, m) in run.methods.iter().enumerate() {
        let model = &run.models[k];
        let mut entry = json!({
            "learn_seconds": run.learn_seconds[k],
            "plan_seconds_mean": plan_stats[k].0,
            "plan_seconds_max": plan_stats[k].1,
            "theta": model.theta(),
        });
        if let Some((lambda, mu)) = model.pairwise() {
            entry["lambda"] = json!(lambda);
            entry["mu"] = json!(mu);
        }
        if let Some(r) = model.almrf_report() {
            entry["learn_report"] = serde_json::to_value(r).unwrap_or(Value::Null);
            entry["likelihood_methods"] = json!({
                "exact_components": r.exact_components,
                "pseudo_likelihood_components": r.pseudo_likelihood_components,
                "mean_field_components": r.mean_field_components,
                "largest_component": r.largest_component,
                "nodes_per_layer": r.nodes_per_layer,
            });
        }
        if let Some(r) = model.maxent_report() {
            entry["learn_report"] = json!({
                "objective": r.objective, "gradient_norm": r.gradient_norm,
                "iterations": r.iterations, "converged": r.converged,
                "termination": r.termination, "seconds": r.seconds,
            });
        }
        if let Some(a) = almrf
            && a != k
        {
            let (mean, se, n) = paired_difference(run.tests, a, k);
            entry["almrf_minus_this"] = json!({
                "mean": mean, "stderr": se, "n": n, "verdict": verdict(mean, se, n, m.name()),
            });
        }
        per_method.insert(m.name().into(), entry);
    }
    metrics["method_details"] = Value::Object(per_method);
    metrics["training"] = json!({
        "object": run.train_object.name,
        "spec": run.opts.train,
        "data_seconds": run.data_seconds,
        "views": run.train_views.iter().map(|v| json!({
            "view": v.view, "points": v.points, "pairs": v.pairs,
            "expert_grasp_points": v.grasp_points, "successful_pairs": v.successful_pairs,
            "demonstrations": v.demos.iter().map(|&(p, o)| json!([p, o])).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "points": run.train_views.iter().map(|v| v.points).sum::<usize>(),
        "pairs": run.train_views.iter().map(|v| v.pairs).sum::<usize>(),
        "demonstrations": run.train_views.iter().map(|v| v.demos.len()).sum::<usize>(),
        "labelling": "full (every state of the training views labelled by the expert)",
    });
    metrics["skipped_views"] = run
        .names
        .iter()
        .zip(&run.rates.skipped)
        .map(|(n, s)| (n.clone(), json!(s)))
        .collect::<Map<String, Value>>()
        .into();
    metrics["expert_ceiling"] = run
        .names
        .iter()
        .zip(&run.rates.ceiling)
        .map(|(n, c)| (n.clone(), json!(c)))
        .collect::<Map<String, Value>>()
        .into();
    metrics["test_views"] = run
        .tests
        .iter()
        .map(|t| view_json(run, t))
        .collect::<Vec<_>>()
        .into();
    metrics["table2_view"] = table2.map_or(Value::Null, |t| {
        json!({"object": run.names[t.object], "seed": t.seed, "view": t.view, "files": table2_files})
    });
    metrics["config"] = config_json(run);
    metrics["versions"] = versions();
    metrics["wall_seconds"] = json!(wall.elapsed().as_secs_f64());
    write_json(&out.join("metrics.json"), &metrics)?;

    write_atomic(&out.join("config.toml"), config_toml(run).as_bytes())?;
    write_atomic(
        &out.join("report.md"),
        report(run, &plan_stats, table2).as_bytes(),
    )?;
    Ok(())
}

fn view_json(run: &Run<'_>, t: &TestView) -> Value {
    let mut v = json!({
        "object": run.names[t.object], "seed": t.seed, "view": t.view,
        "points": t.points, "handle_points": t.handle_points, "counted": t.counted.is_some(),
    });
    if let Some(c) = &t.counted {
        v["build_seconds"] = json!(c.build_seconds);
        v["expert_can_grasp"] = json!(c.expert_can);
        v["expert_grasp_points"] = json!(c.expert_points);
        v["rule_success_points"] = json!(c.rule_points);
        let mut ms = Map::new();
        for (m, o) in run.methods.iter().zip(&c.methods) {
            ms.insert(
                m.name().into(),
                json!({
                    "point": o.grasp.map(|g| g.point),
                    "orientation": o.grasp.map(|g| g.orientation),
                    "closes": o.grasp.is_some_and(|g| g.closes),
                    "success": o.success(),
                    "approach_clear": o.outcome.map(|x| x.approach_clear),
                    "fingers_touch": o.outcome.map(|x| x.fingers_touch),
                    "contacts_on_handle": o.outcome.map(|x| x.contacts_on_handle),
                    "margin": o.outcome.and_then(|x| x.margin),
                    "plan_seconds": o.plan_seconds,
                    "graspable_point": o.graspable_point,
                }),
            );
        }
        v["methods"] = Value::Object(ms);
    }
    v
}

fn config_json(run: &Run<'_>) -> Value {
    let o = run.opts;
    json!({
        "train": o.train, "test": run.test_objects.iter().map(|t| t.name.clone()).collect::<Vec<_>>(),
        "seed": o.seed, "seeds": o.seeds, "views": o.views,
        "methods": run.methods.iter().map(|m| m.name()).collect::<Vec<_>>(),
        "train_views": o.train_views, "demos": o.demos,
        "grasp_params": format!("{:?}", run.params),
        "descriptor_radius": run.radius,
        "method_params": run.methods.iter().map(|m| (m.name().to_string(), json!(method_params(*m))))
            .collect::<Map<String, Value>>(),
        "command": command_line(),
    })
}

fn method_params(m: GraspMethod) -> String {
    match m.almrf_params() {
        Some(p) => format!("{p:?}"),
        None => format!("{:?}", apprentice::MaxEntParams::new()),
    }
}

fn config_toml(run: &Run<'_>) -> String {
    let o = run.opts;
    let run_entries = vec![
        ("train", TomlValue::Str(o.train.clone())),
        (
            "test",
            TomlValue::Strs(run.test_objects.iter().map(|t| t.name.clone()).collect()),
        ),
        ("seed", TomlValue::Int(o.seed)),
        ("seeds", TomlValue::Int(o.seeds as u64)),
        ("views", TomlValue::Int(o.views as u64)),
        ("train_views", TomlValue::Int(o.train_views as u64)),
        ("demos", TomlValue::Int(o.demos as u64)),
        ("target_rate", TomlValue::Float(TARGET_RATE)),
        ("descriptor_radius", TomlValue::Float(run.radius)),
        ("grasp_params", TomlValue::Str(format!("{:?}", run.params))),
    ];
    let method_entries: Vec<(&str, TomlValue)> = run
        .methods
        .iter()
        .map(|m| (m.name(), TomlValue::Str(method_params(*m))))
        .collect();
    toml_document(
        &format!(
            "mfp grasp: every parameter of this run.\ncommand: {}\nmfp {}",
            command_line(),
            env!("CARGO_PKG_VERSION")
        ),
        &[("run", run_entries), ("methods", method_entries)],
    )
}

/// Draws Table 2 for every method on test view `t`; returns the files written.
fn write_table2(out: &Path, run: &Run<'_>, t: &TestView) -> Result<Vec<String>, CliError> {
    let object = &run.test_objects[t.object];
    let truth = &run.truths[t.object];
    let params = run.params;
    let view = GraspView::capture(
        object,
        t.view,
        params,
        &mut test_rng(run.opts.seed, t.seed, t.view),
    )?;
    let mdp = GraspMdp::build(&view, params)?;
    let render = RenderParams::new().check()?;
    let (lo, hi) = object.mesh.bounding_box();
    let direction = view.viewpoint() - nalgebra::center(&lo, &hi);
    let hand = params.hand();
    let spread = params.spread();
    let mut files = Vec::new();
    for (k, m) in run.methods.iter().enumerate() {
        let plan: GraspPlan = run.models[k]
            .plan(&mdp, &view, run.radius)
            .map_err(learner_error)?;
        let outcome = judge_grasp(truth, hand, spread, &mdp, plan.grasp).map_err(learner_error)?;
        let values: Vec<f64> = plan.start_values.clone();
        let finite = values.iter().all(|v| v.is_finite());
        let (lo_v, hi_v) = values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let range = (finite && hi_v > lo_v).then_some((lo_v, hi_v));
        let range = range
            .or(Some((lo_v - 0.5, lo_v + 0.5)))
            .filter(|(a, b)| a.is_finite() && b.is_finite());
        let label = if m.learns_orientations() {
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
            let joints = outcome
                .as_ref()
                .map_or([FingerJoints::default(); 3], |o| o.closing.joints);
            let colour = if outcome.as_ref().is_some_and(|o| o.success) {
                Rgb([0, 158, 115])
            } else {
                Rgb([213, 94, 0])
            };
            hands = hand_polylines(hand, pose, spread, &joints, colour, 2.5)?;
            verdict = match (&outcome, g.closes) {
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
                "{}: {label} on {} view {} (noise seed {}); grasp: {verdict}",
                m.name(),
                object.name,
                t.view,
                t.seed
            ));
        let stem = format!("table2_{}", m.name());
        render.write_png(&scene, &picture, out.join(format!("{stem}.png")))?;
        render.write_svg(&scene, &picture, out.join(format!("{stem}.svg")))?;
        files.push(format!("{stem}.png"));
        files.push(format!("{stem}.svg"));
    }
    Ok(files)
}

fn report(run: &Run<'_>, plan_stats: &[(f64, f64)], table2: Option<&TestView>) -> String {
    let mut md = String::new();
    let o = run.opts;
    let train_points: usize = run.train_views.iter().map(|v| v.points).sum();
    let train_pairs: usize = run.train_views.iter().map(|v| v.pairs).sum();
    let demos: usize = run.train_views.iter().map(|v| v.demos.len()).sum();
    let _ = writeln!(
        md,
        "# Grasping unseen objects by their handles (paper §5.2, Figure 2 and Table 2)\n\n\
         Command: `{}`\n\n\
         Trained on `{}`: views {} ({} points, {} (point, orientation) pairs, {} demonstrations, \
         every state labelled by the expert). Tested on {} objects × {} views × {} noise seeds \
         (seed {}); a view with no visible handle point is not counted. A grasp succeeds iff \
         the hand closes and the success test on the true mesh passes. Every method runs with \
         its documented defaults (`config.toml`); none was tuned for this run. Figures: \
         `figure2.svg`{}; numbers: `metrics.json`.\n",
        command_line(),
        run.train_object.name,
        run.train_views
            .iter()
            .map(|v| v.view.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        train_points,
        train_pairs,
        demos,
        run.names.len(),
        o.views,
        o.seeds,
        o.seed,
        if table2.is_some() {
            ", `table2_<method>.svg`"
        } else {
            ""
        },
    );
    let _ = writeln!(md, "## Success rate per object\n");
    let mut headers: Vec<String> = vec!["method".into()];
    headers.extend(run.names.iter().cloned());
    headers.push("mean".into());
    let header_refs: Vec<&str> = headers.iter().map(String::as_str).collect();
    let mut rows: Vec<Vec<String>> = run
        .methods
        .iter()
        .enumerate()
        .map(|(k, m)| {
            let mut r = vec![format!("`{}`", m.name())];
            r.extend(run.rates.rate[k].iter().map(|&x| fmt_rate(x)));
            r.push(fmt_rate(run.rates.mean[k]));
            r
        })
        .collect();
    let mut ceiling = vec!["expert ceiling (any grasp succeeds)".to_string()];
    ceiling.extend(run.rates.ceiling.iter().map(|&x| fmt_rate(x)));
    ceiling.push(fmt_rate(mean_of(run.rates.ceiling.iter().copied())));
    rows.push(ceiling);
    let mut counted = vec!["counted views (skipped)".to_string()];
    counted.extend(
        run.rates
            .counted
            .iter()
            .zip(&run.rates.skipped)
            .map(|(c, s)| format!("{c} ({s})")),
    );
    counted.push(String::new());
    rows.push(counted);
    md.push_str(&markdown_table(&header_refs, &rows));

    let (expert_points, rule_points) = run
        .tests
        .iter()
        .filter_map(|t| t.counted.as_ref())
        .fold((0usize, 0usize), |(e, r), c| {
            (e + c.expert_points, r + c.rule_points)
        });
    if expert_points > 0 {
        let _ = writeln!(
            md,
            "\nThe principal-axis closing rule of `amn`, `amn-max-margin` and `logistic`: at the {expert_points} \
             points of the counted views where some orientation succeeds, the rule's \
             orientation succeeds at {rule_points} ({:.1} %).",
            100.0 * rule_points as f64 / expert_points as f64
        );
    }
    let _ = writeln!(
        md,
        "\n## Where the grasps fail\n\nOver the counted views: the method gives up (no grasp, \
         or a restart at t = 2), closes at a point where no orientation succeeds, closes at a \
         point where some orientation succeeds but not its own, or succeeds.\n"
    );
    let rows: Vec<Vec<String>> = run
        .methods
        .iter()
        .enumerate()
        .map(|(k, m)| {
            let mut counts = [0usize; 4];
            for c in run.tests.iter().filter_map(|t| t.counted.as_ref()) {
                let o = &c.methods[k];
                let i = if o.success() {
                    3
                } else if !o.grasp.is_some_and(|g| g.closes) {
                    0
                } else if o.graspable_point {
                    2
                } else {
                    1
                };
                counts[i] += 1;
            }
            std::iter::once(format!("`{}`", m.name()))
                .chain(counts.iter().map(|n| n.to_string()))
                .collect()
        })
        .collect();
    md.push_str(&markdown_table(
        &[
            "method",
            "gives up",
            "ungraspable point",
            "graspable point, failed",
            "success",
        ],
        &rows,
    ));
    let _ = writeln!(md, "\n## Does AL-MRF beat the baselines?\n");
    match run.methods.iter().position(|&m| m == GraspMethod::AlMrf) {
        None => {
            let _ = writeln!(md, "`al-mrf` was not run.");
        }
        Some(a) => {
            let _ = writeln!(
                md,
                "Differences of the success indicators, AL-MRF minus the other method, paired \
                 by view (the same clouds), mean ± standard error over the counted views; a \
                 verdict needs more than {SIGNIFICANCE} standard errors.\n"
            );
            let rows: Vec<Vec<String>> = run
                .methods
                .iter()
                .enumerate()
                .filter(|&(k, _)| k != a)
                .map(|(k, m)| {
                    let (mean, se, n) = paired_difference(run.tests, a, k);
                    vec![
                        format!("`{}`", m.name()),
                        format!("{mean:+.3} ± {se:.3}"),
                        n.to_string(),
                        verdict(mean, se, n, m.name()),
                    ]
                })
                .collect();
            if rows.is_empty() {
                let _ = writeln!(md, "No other method was run.");
            } else {
                md.push_str(&markdown_table(
                    &["other method", "AL-MRF − other", "views", "verdict"],
                    &rows,
                ));
            }
            let _ = writeln!(md, "\n## The target\n");
            let _ = match run.rates.mean[a] {
                Some(m) if m >= TARGET_RATE => writeln!(
                    md,
                    "AL-MRF's mean success rate is {m:.3}: it reaches the issue's target of {TARGET_RATE}."
                ),
                Some(m) => writeln!(
                    md,
                    "AL-MRF's mean success rate is {m:.3}: it falls short of the issue's target of {TARGET_RATE}."
                ),
                None => writeln!(md, "No object had a counted view: no rate."),
            };
        }
    }
    let _ = writeln!(md, "\n## Times\n");
    let rows: Vec<Vec<String>> = run
        .methods
        .iter()
        .enumerate()
        .map(|(k, m)| {
            vec![
                format!("`{}`", m.name()),
                format!("{:.2}", run.learn_seconds[k]),
                format!("{:.3}", plan_stats[k].0),
                format!("{:.3}", plan_stats[k].1),
            ]
        })
        .collect();
    md.push_str(&markdown_table(
        &[
            "method",
            "learning s",
            "planning s per view (mean)",
            "planning s per view (max)",
        ],
        &rows,
    ));
    let build: Vec<f64> = run
        .tests
        .iter()
        .filter_map(|t| t.counted.as_ref().map(|c| c.build_seconds))
        .collect();
    if !build.is_empty() {
        let _ = writeln!(
            md,
            "\nBuilding a test view's MDP (approaches, closings, features, graphs) took {:.3} s \
             on average; planning starts from the built MDP. Test views ran in parallel, so \
             per-view times include the other threads' contention. Preparing the training \
             views took {:.2} s.",
            build.iter().sum::<f64>() / build.len() as f64,
            run.data_seconds
        );
    }
    if let Some(t) = table2 {
        let _ = writeln!(
            md,
            "\n## Table 2\n\n`table2_<method>.png`: {} view {} (noise seed {}), each method's \
             values at t = 0 per point (AL-MRF, its ablation and MaxEnt IRL: `Q(start, p)`; the \
             classifiers: the grasp label's unary margin over restart), with its grasp's hand \
             (green: success, orange: failure).",
            run.names[t.object], t.view, t.seed
        );
    }
    md
}
