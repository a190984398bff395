//! `mfp grasp`: the apprenticeship-learning experiment of paper §5.2 (docs/design.md §5 "Grasp",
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
//!   labelled by the expert (docs/design.md §5's full labelling; [`apprentice::grasp`] has the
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
//!   whether AL-MRF's mean reaches our target of 0.7.
//! - **The paper's claims** (`Outcome.claims`, the "Paper claims" table of `report.md`), each
//!   verdict computed from the numbers by that rule, none written in advance: §5.2 and
//!   Figure 2 — AL-MRF's success rate on unseen objects is higher than MaxEnt IRL's, the
//!   AMN's and logistic regression's (paired by view); the neighbourhood term matters (AL-MRF
//!   against its ablation λ = 0); AL-MRF's mean success rate reaches the target
//!   [`TARGET_RATE`] (its mean of per-object rates `r̄ = Σ_o r_o / K` with the standard error
//!   `√(Σ_o r_o(1 − r_o)/n_o) / K`, the binomial error of each object's `n_o` counted views,
//!   against the level; the expert ceiling beside it). Reproduced beyond the significance
//!   in the claimed direction, not reproduced beyond it in the other, inconclusive within it
//!   or with fewer than two counted views. A claim about a method that was not run is left
//!   out.
//! - **Saved models.** `mfp plan` ([`crate::grasp_plan`]) reuses `models/<method>.mfpm` on
//!   any object; test view `v` of noise seed `k` is its view `v` with the capture seed
//!   [`capture_seed`]`(seed, k) = seed + 1 + k`.
//! - **Parallelism.** The test views run in parallel (rayon), each from its own seed, and the
//!   results are collected in order: the numbers are the same whatever the thread count
//!   (timings aside).
//!
//! # Units, shards, resume (crate::runs)
//! A run is made of units ([`crate::runs::RunContext::unit`]): `training` (the training
//! views' sizes and demonstrations), one `model/<method>` per method (the learned model), and
//! one `test/<o>/<s>/<v>` per test view — object `o`, noise seed `s`, view `v` — holding every
//! method's grasp and its judgement on the true mesh ([`ViewUnit`]). Learning is deterministic,
//! so every shard learns (or loads) the same models, byte for byte; the stored model carries no
//! wall-clock seconds (its learning report's `seconds` is 0), so two shards' copies agree and
//! `mfp merge` accepts them. The trials that `--shard I/N` slices are the test views in their
//! fixed global order (objects, then seeds, then views); `--resume` recomputes only the missing
//! units, and merging computes none. A part writes its units, its models and the manifest, no
//! metrics, figures or report.
//!
//! # Files (`--out DIR`)
//! `metrics.json` (the `--json` object, the training set's sizes and the likelihood methods per
//! method — AL-MRF's [`apprentice::LearnReport`] — the expert ceiling, the comparisons, the
//! paper's claims, the parameters and every view's outcome), `figure2.svg`/`.png` (bar chart:
//! success rate per object, one bar per method), `table2_<method>.svg`/`.png` (on the first
//! counted test view: the method's values at `t = 0` per point, as colours, with its grasp's
//! hand — closed as on the true mesh when it closes, open otherwise),
//! `models/<method>.mfpm` (every learned model, the input of `mfp plan`), `config.toml` (the
//! canonical config, readable back with `--config`), `parameters.toml` (every parameter of the
//! methods and the protocol), `timings.json` (learning, building and planning seconds, the
//! wall time and the command line: they differ between machines, so `metrics.json` and the
//! figures, which depend on the units and the config alone, hold none) and `report.md`.
//! Nothing is written when an argument is invalid.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use apprentice::{
    ApprenticeError, Grasp, GraspMethod, GraspModel, GraspPlan, GraspTrainingView, judge_grasp,
    patch_orientation,
};
use envs::grasp::{
    GraspMdp, GraspObject, GraspParams, GraspView, SuccessParams, TrueMesh, ValidGraspParams,
    expert_labels,
};
use indicatif::ProgressStyle;
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};

use crate::commands::{CliError, write_atomic};
use crate::experiment::{
    SIGNIFICANCE, TomlValue, command_line, markdown_table, progress_bar, toml_document, versions,
    write_json,
};
use crate::grasp::resolve_object;
use crate::grasp_plan::{capture_rng, write_plan_picture};
use crate::plot::{BarChart, Bars};
use crate::runs::{self, Claim, Outcome, RunArgs, RunContext, Verdict};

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
/// Our target for AL-MRF's mean success rate on unseen objects.
pub const TARGET_RATE: f64 = 0.7;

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
    /// models/METHOD.mfpm, config.toml, parameters.toml, timings.json, the stored units and
    /// report.md.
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

/// The experiment's name in run folders and reports.
pub const EXPERIMENT: &str = "grasp";

/// A learner's errors as the command's: an environment error as such (the object, the
/// views), the others as apprenticeship-learning errors.
pub(crate) fn learner_error(e: ApprenticeError) -> CliError {
    match e {
        ApprenticeError::Env(e) => CliError::Env(e),
        e => CliError::Apprentice(e),
    }
}

/// One training view: which view, its sizes, its demonstrations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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

/// The judgement of an executed grasp on the true mesh, as stored in a test-view unit (the
/// criteria of [`envs::grasp::GraspOutcome`] that the reports read).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Judgement {
    /// All criteria hold.
    pub success: bool,
    /// No part of the open hand passed through the mesh on its way to the pose.
    pub approach_clear: bool,
    /// Finger 3 and at least one of fingers 1/2 touch the object after closing.
    pub fingers_touch: bool,
    /// Every contact is on handle triangles.
    pub contacts_on_handle: bool,
    /// The smaller of the two slacks of the axis test (radians).
    pub margin: Option<f64>,
}

/// One method's outcome on one test view.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodOutcome {
    /// The method's grasp; `None` when it restarts at `t = 0` or `t = 1`.
    pub grasp: Option<Grasp>,
    /// The judgement when the grasp is executed and has an approach pose.
    pub outcome: Option<Judgement>,
    /// Seconds of the planning (a timing: in `timings.json`, never in `metrics.json`).
    pub plan_seconds: f64,
    /// The grasp's point is one where some orientation succeeds (the expert grasps there):
    /// separates a wrong point from a wrong orientation or a restart.
    pub graspable_point: bool,
}

impl MethodOutcome {
    /// Whether the grasp succeeded.
    pub fn success(&self) -> bool {
        self.outcome.as_ref().is_some_and(|o| o.success)
    }
}

/// What a counted test view (one with a visible handle point) holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Counted {
    /// Seconds of building the view's MDP (a timing).
    pub build_seconds: f64,
    /// Whether any (point, orientation) of the view succeeds (the expert ceiling).
    pub expert_can: bool,
    /// Points at which the expert grasps.
    pub expert_points: usize,
    /// Of those, the points at which the principal-axis rule's orientation succeeds.
    pub rule_points: usize,
    /// Per method of the run, in its order.
    pub methods: Vec<MethodOutcome>,
}

/// The unit `test/<o>/<s>/<v>`: one test view's outcomes (module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewUnit {
    /// The cloud's points.
    pub points: usize,
    /// Its points on the handle.
    pub handle_points: usize,
    /// `Some` where the view is counted (a handle point is visible).
    pub counted: Option<Counted>,
}

/// Decodes the payload of a stored test-view unit (postcard, as
/// [`crate::runs::RunContext::unit`] stores it). Errors: bytes that are not a [`ViewUnit`],
/// or trailing bytes.
pub fn decode_view_unit(bytes: &[u8]) -> Result<ViewUnit, postcard::Error> {
    let (unit, rest) = postcard::take_from_bytes::<ViewUnit>(bytes)?;
    if rest.is_empty() {
        Ok(unit)
    } else {
        Err(postcard::Error::DeserializeBadEncoding)
    }
}

/// One test view of the run: where it is and its unit.
struct TestView {
    object: usize,
    seed: usize,
    view: usize,
    unit: ViewUnit,
}

/// The generator of test view `v`, noise seed `s` of a run with seed `seed` (module docs):
/// [`capture_rng`] with the capture seed [`capture_seed`]`(seed, s)`.
fn test_rng(seed: u64, s: usize, v: usize) -> ChaCha8Rng {
    capture_rng(capture_seed(seed, s), v)
}

/// The capture seed of noise seed `s` in a run with seed `seed`: `seed + 1 + s` (wrapping),
/// what `mfp plan --seed` takes to capture the same cloud.
pub fn capture_seed(seed: u64, s: usize) -> u64 {
    seed.wrapping_add(1 + s as u64)
}

pub(crate) fn object_spec(spec: &str) -> Result<GraspObject, CliError> {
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
    if let Some(out) = &opts.out {
        crate::runs::check_out(out)?;
    }
    Ok(())
}

/// What a run needs before its context opens: the checked arguments (nothing is written
/// before they all pass).
struct Setup {
    methods: Vec<GraspMethod>,
    train_object: GraspObject,
    test_objects: Vec<GraspObject>,
    names: Vec<String>,
    params: ValidGraspParams,
    success: envs::grasp::ValidSuccessParams,
    radius: f64,
}

fn setup(opts: &GraspOptions) -> Result<Setup, CliError> {
    check_options(opts)?;
    let methods = methods_of(&opts.methods)?;
    let test_specs: Vec<String> = if opts.test.is_empty() {
        DEFAULT_TEST.iter().map(|s| s.to_string()).collect()
    } else {
        opts.test.clone()
    };
    let train_object = object_spec(&opts.train)?;
    // The expert grasps handles only: an object without one cannot be trained on (refused
    // here, before the run folder is touched; `training_set` refuses the rarer handle that no
    // view shows).
    if !train_object.has_handle() {
        return Err(CliError::Invalid {
            name: "--train",
            reason: format!(
                "`{}` has no handle: the expert grasps nowhere on it",
                train_object.name
            ),
        });
    }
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
    Ok(Setup {
        methods,
        train_object,
        test_objects,
        names,
        params,
        success,
        radius,
    })
}

/// A learned model without its wall-clock seconds (its learning report's `seconds` set to
/// 0), so that every shard stores the same bytes for it (module docs). The seconds are the
/// only field that differs between two learnings of one model; the rewrite goes through
/// serde's data model, which carries every finite `f64` exactly. A model with a non-finite
/// number (which JSON cannot carry) is kept as it is.
fn without_timings(model: GraspModel) -> GraspModel {
    fn clear(v: &mut Value) {
        match v {
            Value::Object(map) => {
                for (k, x) in map.iter_mut() {
                    if k == "report"
                        && let Value::Object(r) = x
                        && r.contains_key("seconds")
                    {
                        r.insert("seconds".into(), json!(0.0));
                    } else {
                        clear(x);
                    }
                }
            }
            Value::Array(xs) => xs.iter_mut().for_each(clear),
            _ => {}
        }
    }
    let Ok(mut v) = serde_json::to_value(&model) else {
        return model;
    };
    clear(&mut v);
    match serde_json::from_value::<GraspModel>(v) {
        Ok(m)
            if m.theta()
                .iter()
                .zip(model.theta())
                .all(|(a, b)| a.to_bits() == b.to_bits()) =>
        {
            m
        }
        _ => {
            tracing::warn!(
                method = model.method().name(),
                "the model holds a non-finite number; stored with its learning seconds"
            );
            model
        }
    }
}

/// What this invocation measured (timings.json).
struct Timings {
    wall: Instant,
    /// Seconds of preparing the training views, when this invocation did.
    data_seconds: Option<f64>,
    /// Per method, the seconds of learning it, when this invocation did.
    learn_seconds: Vec<Option<f64>>,
}

/// `mfp grasp` with the run-control flags (module docs, crate::runs): the entry point of the
/// command line, of `mfp reproduce` and of `mfp merge`.
pub fn run(opts: &GraspOptions, args: &RunArgs) -> Result<Outcome, CliError> {
    let wall = Instant::now();
    let st = setup(opts)?;
    let ctx = RunContext::open(
        EXPERIMENT,
        &runs::canonical_config(EXPERIMENT, opts),
        opts.out.as_deref(),
        args,
    )?;
    let mut timings = Timings {
        wall,
        data_seconds: None,
        learn_seconds: vec![None; st.methods.len()],
    };

    // Training: the views' summaries and the models, each a unit; the training set is built
    // only when one of them must be computed.
    let mut training: Option<Vec<GraspTrainingView>> = None;
    let build_training = |training: &mut Option<Vec<GraspTrainingView>>,
                          data_seconds: &mut Option<f64>|
     -> Result<Vec<TrainView>, CliError> {
        let clock = Instant::now();
        let (views, data) = training_set(&st.train_object, &st.params, st.success, opts)?;
        *data_seconds = Some(clock.elapsed().as_secs_f64());
        *training = Some(data);
        Ok(views)
    };
    let train_views: Vec<TrainView> = ctx.unit("training", || {
        build_training(&mut training, &mut timings.data_seconds)
    })?;
    let mut models = Vec::with_capacity(st.methods.len());
    for (k, &m) in st.methods.iter().enumerate() {
        let model: GraspModel = ctx.unit(&format!("model/{}", m.name()), || {
            if training.is_none() {
                build_training(&mut training, &mut timings.data_seconds)?;
            }
            let data = training.as_deref().unwrap_or_default();
            let clock = Instant::now();
            let model = GraspModel::learn(m, data).map_err(learner_error)?;
            timings.learn_seconds[k] = Some(clock.elapsed().as_secs_f64());
            tracing::info!(
                method = m.name(),
                seconds = timings.learn_seconds[k],
                "learned"
            );
            Ok(without_timings(model))
        })?;
        if model.method() != m {
            return Err(CliError::Run {
                path: opts.out.clone().unwrap_or_default(),
                reason: format!(
                    "the stored unit model/{} holds a model of `{}`",
                    m.name(),
                    model.method().name()
                ),
            });
        }
        models.push(model);
    }
    drop(training);
    if let Some(out) = &opts.out {
        save_models(out, &models)?;
    }

    // Test views: the trials that shards slice, in parallel.
    let truths: Vec<TrueMesh> = st
        .test_objects
        .par_iter()
        .map(|o| TrueMesh::new(o, st.success))
        .collect::<Result<_, _>>()?;
    let tasks: Vec<(usize, usize, usize)> = (0..st.test_objects.len())
        .flat_map(|o| (0..opts.seeds).flat_map(move |s| (0..opts.views).map(move |v| (o, s, v))))
        .collect();
    let range = ctx.trials(tasks.len());
    let bar = progress_bar("grasp test views", range.len() as u64);
    if !bar.is_hidden()
        && let Ok(style) = ProgressStyle::with_template(
            "{prefix:>18} [{bar:32}] {pos}/{len} views {elapsed_precise} (eta {eta})",
        )
    {
        bar.set_style(style.progress_chars("=> "));
    }
    let results: Vec<Result<ViewUnit, CliError>> = range
        .clone()
        .into_par_iter()
        .map(|i| {
            let (o, s, v) = tasks[i];
            let r = ctx.unit(&format!("test/{o}/{s}/{v}"), || {
                test_view(
                    &st.test_objects[o],
                    &truths[o],
                    &st.params,
                    &models,
                    st.radius,
                    opts.seed,
                    (s, v),
                )
            });
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    let mut tests = Vec::with_capacity(range.len());
    for (i, r) in range.clone().zip(results) {
        let unit = r?;
        let (o, s, v) = tasks[i];
        if unit
            .counted
            .as_ref()
            .is_some_and(|c| c.methods.len() != models.len())
        {
            return Err(CliError::Run {
                path: opts.out.clone().unwrap_or_default(),
                reason: format!("the stored unit test/{o}/{s}/{v} holds another number of methods"),
            });
        }
        tests.push(TestView {
            object: o,
            seed: s,
            view: v,
            unit,
        });
    }
    if ctx.is_part() {
        return Ok(ctx.part_outcome(EXPERIMENT, range.len()));
    }

    let rates = Rates::new(&tests, st.test_objects.len(), st.methods.len());
    let mut method_json = Map::new();
    for (k, m) in st.methods.iter().enumerate() {
        let mut per = Map::new();
        for (o, n) in st.names.iter().enumerate() {
            per.insert(n.clone(), json!(rates.rate[k][o]));
        }
        method_json.insert(
            m.name().into(),
            json!({"per_object": per, "mean": rates.mean[k]}),
        );
    }
    let counted: Map<String, Value> = st
        .names
        .iter()
        .enumerate()
        .map(|(o, n)| (n.clone(), json!(rates.counted[o])))
        .collect();
    let mut json = json!({
        "experiment": EXPERIMENT,
        "train": st.train_object.name,
        "test": st.names,
        "seed": opts.seed,
        "seeds": opts.seeds,
        "views": opts.views,
        "counted_views": counted,
        "methods": method_json,
    });
    let claims = paper_claims(&st.methods, &tests, &rates);
    json["claims"] = json!(claims);
    let run = Run {
        opts,
        methods: &st.methods,
        models: &models,
        timings: &timings,
        train_object: &st.train_object,
        train_views: &train_views,
        test_objects: &st.test_objects,
        truths: &truths,
        names: &st.names,
        tests: &tests,
        rates: &rates,
        params: &st.params,
        radius: st.radius,
        claims: &claims,
    };
    let plan_stats: Vec<(f64, f64)> = (0..st.methods.len())
        .map(|k| plan_seconds(&tests, k))
        .collect();
    let mut summary = json!({
        "experiment": EXPERIMENT,
        "train": st.train_object.name,
        "mean_success": st.methods.iter().zip(&rates.mean)
            .map(|(m, r)| (m.name().to_string(), json!(r)))
            .collect::<Map<String, Value>>(),
        "learn_seconds": st.methods.iter().zip(&timings.learn_seconds)
            .map(|(m, s)| (m.name().to_string(), json!(s.map(round3))))
            .collect::<Map<String, Value>>(),
        "plan_seconds_mean": st.methods.iter().zip(&plan_stats)
            .map(|(m, s)| (m.name().to_string(), json!(round3(s.0))))
            .collect::<Map<String, Value>>(),
        "units": {"computed": ctx.computed(), "loaded": ctx.loaded()},
        "wall_seconds": round3(wall.elapsed().as_secs_f64()),
    });
    let mut figures = Vec::new();
    if let Some(out) = &opts.out {
        figures = write_outputs(out, &run, &json, &ctx)?;
        summary["out"] = json!(out.display().to_string());
    }
    Ok(Outcome::complete(
        EXPERIMENT, json, summary, claims, figures,
    ))
}

/// Saves every model to `out/models/<method>.mfpm` (atomic, [`runs::save_model`]), after
/// removing what an earlier run left in `out/models`.
fn save_models(out: &Path, models: &[GraspModel]) -> Result<(), CliError> {
    runs::clear_models(out)?;
    for model in models {
        let path = out.join(runs::MODELS_DIR).join(format!(
            "{}.{}",
            model.method().name(),
            runs::MODEL_EXT
        ));
        runs::save_model(&path, model)?;
    }
    Ok(())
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

fn test_view(
    object: &GraspObject,
    truth: &TrueMesh,
    params: &ValidGraspParams,
    models: &[GraspModel],
    radius: f64,
    seed: u64,
    (s, v): (usize, usize),
) -> Result<ViewUnit, CliError> {
    let view = GraspView::capture(object, v, params, &mut test_rng(seed, s, v))?;
    let handle_points = view.handle().iter().filter(|&&h| h).count();
    let mut out = ViewUnit {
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
            outcome: outcome.map(|o| Judgement {
                success: o.success,
                approach_clear: o.approach_clear,
                fingers_touch: o.fingers_touch,
                contacts_on_handle: o.contacts_on_handle,
                margin: o.margin,
            }),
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
            match &t.unit.counted {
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
        .filter_map(|t| t.unit.counted.as_ref().map(|c| c.methods[k].plan_seconds))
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
        .filter_map(|t| t.unit.counted.as_ref())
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

/// The verdict of a paired difference `mean ± se` over `n` views on the claim that it is
/// positive, by the rule of [`crate::experiment`]: reproduced beyond [`SIGNIFICANCE`]
/// standard errors above 0, not reproduced beyond them below, inconclusive within them or
/// with fewer than two views.
fn paired_verdict(mean: f64, se: f64, n: usize) -> Verdict {
    if n < 2 {
        Verdict::Inconclusive
    } else if mean > SIGNIFICANCE * se && mean > 0.0 {
        Verdict::Reproduced
    } else if mean < -SIGNIFICANCE * se && mean < 0.0 {
        Verdict::NotReproduced
    } else {
        Verdict::Inconclusive
    }
}

/// A method's mean of per-object rates with its standard error: `r̄ = Σ_o r_o / K` over the
/// `K` objects with a rate, `se = √(Σ_o r_o(1 − r_o)/n_o) / K` (binomial per object, `n_o`
/// its counted views), and the counted views in all.
fn mean_rate(rates: &Rates, k: usize) -> Option<(f64, f64, usize)> {
    let mut sum = 0.0;
    let mut var = 0.0;
    let (mut objects, mut views) = (0usize, 0usize);
    for (o, r) in rates.rate[k].iter().enumerate() {
        if let Some(r) = r {
            let n = rates.counted[o];
            sum += r;
            var += r * (1.0 - r) / n as f64;
            objects += 1;
            views += n;
        }
    }
    (objects > 0).then(|| {
        let k = objects as f64;
        (sum / k, var.sqrt() / k, views)
    })
}

/// The paper's claims of §5.2 next to this run's numbers (module docs; verdicts by
/// [`paired_verdict`], the level by the same rule against [`TARGET_RATE`]).
fn paper_claims(methods: &[GraspMethod], tests: &[TestView], rates: &Rates) -> Vec<Claim> {
    let mut claims = Vec::new();
    let Some(a) = methods.iter().position(|&m| m == GraspMethod::AlMrf) else {
        return claims;
    };
    let fmt = |r: Option<f64>| fmt_rate(r);
    for (other, source, claim) in [
        (
            GraspMethod::MaxEntIrl,
            "§5.2, Figure 2",
            "AL-MRF grasps unseen objects by their handles more often than MaxEnt IRL",
        ),
        (
            GraspMethod::Amn,
            "§5.2, Figure 2",
            "AL-MRF grasps unseen objects by their handles more often than the AMN",
        ),
        (
            GraspMethod::Logistic,
            "§5.2, Figure 2",
            "AL-MRF grasps unseen objects by their handles more often than logistic regression",
        ),
        (
            GraspMethod::AlMrfLambda0,
            "§5.2 (the ablation λ = 0)",
            "the neighbourhood term matters: AL-MRF grasps more often than AL-MRF with λ = 0",
        ),
    ] {
        let Some(k) = methods.iter().position(|&m| m == other) else {
            continue;
        };
        let (mean, se, n) = paired_difference(tests, a, k);
        claims.push(Claim {
            source: source.into(),
            claim: claim.into(),
            measured: format!(
                "mean success rate {} (al-mrf) against {} ({}); paired by view, al-mrf − {}: \
                 {mean:+.3} ± {se:.3} over {n} counted views",
                fmt(rates.mean[a]),
                fmt(rates.mean[k]),
                other.name(),
                other.name()
            ),
            verdict: paired_verdict(mean, se, n),
        });
    }
    let ceiling = mean_of(rates.ceiling.iter().copied());
    let (measured, verdict) = match mean_rate(rates, a) {
        Some((m, se, n)) => (
            format!(
                "al-mrf's mean success rate {m:.3} ± {se:.3} over {n} counted views, against the \
                 target {TARGET_RATE}; the expert ceiling (any grasp succeeds) is {}",
                fmt(ceiling)
            ),
            paired_verdict(m - TARGET_RATE, se, n),
        ),
        None => (
            "no object had a counted view".to_string(),
            Verdict::Inconclusive,
        ),
    };
    claims.push(Claim {
        source: "§5.2, Figure 2 (the paper gives no number; the level is our target)".into(),
        claim: format!(
            "AL-MRF's mean success rate on unseen objects reaches a high level ({TARGET_RATE})"
        ),
        measured,
        verdict,
    });
    claims
}

/// Everything the files need.
struct Run<'a> {
    opts: &'a GraspOptions,
    methods: &'a [GraspMethod],
    models: &'a [GraspModel],
    timings: &'a Timings,
    train_object: &'a GraspObject,
    train_views: &'a [TrainView],
    test_objects: &'a [GraspObject],
    truths: &'a [TrueMesh],
    names: &'a [String],
    tests: &'a [TestView],
    rates: &'a Rates,
    params: &'a ValidGraspParams,
    radius: f64,
    claims: &'a [Claim],
}

fn fmt_rate(r: Option<f64>) -> String {
    r.map_or("–".into(), |r| format!("{r:.3}"))
}

/// Writes the files of a whole run (module docs); returns the figures written (PNG names).
fn write_outputs(
    out: &Path,
    run: &Run<'_>,
    json: &Value,
    ctx: &RunContext,
) -> Result<Vec<String>, CliError> {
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
    let mut figures = vec!["figure2.png".to_string()];

    // Table 2 on the first counted view.
    let table2 = run.tests.iter().find(|t| t.unit.counted.is_some());
    let mut table2_files = Vec::new();
    if let Some(t) = table2 {
        table2_files = write_table2(out, run, t)?;
        figures.extend(table2_files.iter().filter(|f| f.ends_with(".png")).cloned());
    }

    // metrics.json: the units and the config alone.
    let mut metrics = json.clone();
    let mut per_method = Map::new();
    for (k, m) in run.methods.iter().enumerate() {
        let model = &run.models[k];
        let mut entry = json!({
            "theta": model.theta(),
            "model_file": format!("models/{}.mfpm", m.name()),
        });
        if let Some((lambda, mu)) = model.pairwise() {
            entry["lambda"] = json!(lambda);
            entry["mu"] = json!(mu);
        }
        if let Some(r) = model.almrf_report() {
            let mut report = serde_json::to_value(r).unwrap_or(Value::Null);
            if let Value::Object(map) = &mut report {
                map.remove("seconds");
            }
            entry["learn_report"] = report;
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
                "termination": r.termination,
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
    metrics["claims"] = serde_json::to_value(run.claims).unwrap_or(Value::Null);
    metrics["parameters"] = parameters_json(run);
    metrics["versions"] = versions();
    write_json(&out.join("metrics.json"), &metrics)?;

    write_atomic(
        &out.join("config.toml"),
        runs::canonical_config(EXPERIMENT, run.opts).as_bytes(),
    )?;
    write_atomic(
        &out.join("parameters.toml"),
        parameters_toml(run).as_bytes(),
    )?;
    let timings = timings_json(run, ctx);
    write_json(&out.join("timings.json"), &timings)?;
    write_atomic(
        &out.join("report.md"),
        report(run, &timings, table2).as_bytes(),
    )?;
    Ok(figures)
}

/// `timings.json`: what this invocation measured or the units recorded (module docs).
fn timings_json(run: &Run<'_>, ctx: &RunContext) -> Value {
    let t = run.timings;
    let per_method: Map<String, Value> = run
        .methods
        .iter()
        .enumerate()
        .map(|(k, m)| {
            let (mean, max) = plan_seconds(run.tests, k);
            (
                m.name().to_string(),
                json!({
                    "learn_seconds": t.learn_seconds[k],
                    "plan_seconds_mean": mean,
                    "plan_seconds_max": max,
                }),
            )
        })
        .collect();
    let build: Vec<f64> = run
        .tests
        .iter()
        .filter_map(|t| t.unit.counted.as_ref().map(|c| c.build_seconds))
        .collect();
    json!({
        "command": command_line(),
        "wall_seconds": t.wall.elapsed().as_secs_f64(),
        "units_computed": ctx.computed(),
        "units_loaded": ctx.loaded(),
        "data_seconds": t.data_seconds,
        "build_seconds_mean": (!build.is_empty()).then(|| build.iter().sum::<f64>() / build.len() as f64),
        "methods": per_method,
        "note": "learn_seconds and data_seconds are null where this invocation loaded the unit \
                 (resumed or merged); plan and build seconds are those recorded in the units",
    })
}

fn view_json(run: &Run<'_>, t: &TestView) -> Value {
    let u = &t.unit;
    let mut v = json!({
        "object": run.names[t.object], "seed": t.seed, "view": t.view,
        "capture_seed": capture_seed(run.opts.seed, t.seed),
        "points": u.points, "handle_points": u.handle_points, "counted": u.counted.is_some(),
    });
    if let Some(c) = &u.counted {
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
                    "graspable_point": o.graspable_point,
                }),
            );
        }
        v["methods"] = Value::Object(ms);
    }
    v
}

/// Every parameter of the run, for `metrics.json`.
fn parameters_json(run: &Run<'_>) -> Value {
    let o = run.opts;
    json!({
        "train": o.train, "test": run.test_objects.iter().map(|t| t.name.clone()).collect::<Vec<_>>(),
        "seed": o.seed, "seeds": o.seeds, "views": o.views,
        "methods": run.methods.iter().map(|m| m.name()).collect::<Vec<_>>(),
        "train_views": o.train_views, "demos": o.demos,
        "target_rate": TARGET_RATE,
        "grasp_params": format!("{:?}", run.params),
        "descriptor_radius": run.radius,
        "method_params": run.methods.iter().map(|m| (m.name().to_string(), json!(method_params(*m))))
            .collect::<Map<String, Value>>(),
    })
}

fn method_params(m: GraspMethod) -> String {
    match m.almrf_params() {
        Some(p) => format!("{p:?}"),
        None => format!("{:?}", apprentice::MaxEntParams::new()),
    }
}

/// `parameters.toml`: every parameter of the run (the options, the protocol, each method's).
fn parameters_toml(run: &Run<'_>) -> String {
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
            "mfp grasp: every parameter of this run (config.toml holds the options alone).\nmfp {}",
            env!("CARGO_PKG_VERSION")
        ),
        &[("run", run_entries), ("methods", method_entries)],
    )
}

/// Draws Table 2 for every method on test view `t` (re-captured and re-planned from the
/// stored models: the same cloud and the same plans as the unit's); returns the files
/// written.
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
    let mut files = Vec::new();
    for (k, m) in run.methods.iter().enumerate() {
        let plan: GraspPlan = run.models[k]
            .plan(&mdp, &view, run.radius)
            .map_err(learner_error)?;
        let outcome = judge_grasp(truth, params.hand(), params.spread(), &mdp, plan.grasp)
            .map_err(learner_error)?;
        files.extend(write_plan_picture(
            out,
            &format!("table2_{}", m.name()),
            *m,
            object,
            &view,
            &mdp,
            params,
            &plan,
            outcome.as_ref(),
            &format!("view {} (noise seed {})", t.view, t.seed),
        )?);
    }
    Ok(files)
}

fn report(run: &Run<'_>, timings: &Value, table2: Option<&TestView>) -> String {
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
         its documented defaults (`parameters.toml`); none was tuned for this run. Figures: \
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
    let _ = writeln!(
        md,
        "## Paper claims\n\nEach verdict is computed from this run's numbers: a difference \
         counts beyond {SIGNIFICANCE} standard errors (paired by view for the comparisons); \
         within them, or with fewer than two counted views, it is inconclusive.\n"
    );
    let rows: Vec<Vec<String>> = run
        .claims
        .iter()
        .map(|c| {
            vec![
                c.source.clone(),
                c.claim.clone(),
                c.measured.clone(),
                format!("**{}**", c.verdict),
            ]
        })
        .collect();
    if rows.is_empty() {
        let _ = writeln!(
            md,
            "`al-mrf` was not run: no claim of the paper is tested.\n"
        );
    } else {
        md.push_str(&markdown_table(
            &["paper", "claim", "our measurement", "verdict"],
            &rows,
        ));
        md.push('\n');
    }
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
        .filter_map(|t| t.unit.counted.as_ref())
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
            for c in run.tests.iter().filter_map(|t| t.unit.counted.as_ref()) {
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
                    "AL-MRF's mean success rate is {m:.3}: it reaches our target of {TARGET_RATE}."
                ),
                Some(m) => writeln!(
                    md,
                    "AL-MRF's mean success rate is {m:.3}: it falls short of our target of {TARGET_RATE}."
                ),
                None => writeln!(md, "No object had a counted view: no rate."),
            };
        }
    }
    let _ = writeln!(
        md,
        "\n## Times\n\nTimings of this invocation (`timings.json`; none of them is in \
         `metrics.json`); a learning time is `–` where the model was loaded from the run \
         folder (resumed or merged). Units computed: {}, loaded: {}; wall time {:.1} s.\n",
        timings["units_computed"],
        timings["units_loaded"],
        timings["wall_seconds"].as_f64().unwrap_or(0.0)
    );
    let rows: Vec<Vec<String>> = run
        .methods
        .iter()
        .map(|m| {
            let t = &timings["methods"][m.name()];
            let f = |key: &str, d: usize| {
                t[key]
                    .as_f64()
                    .map_or("–".to_string(), |x| format!("{x:.d$}"))
            };
            vec![
                format!("`{}`", m.name()),
                f("learn_seconds", 2),
                f("plan_seconds_mean", 3),
                f("plan_seconds_max", 3),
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
    if let Some(b) = timings["build_seconds_mean"].as_f64() {
        let _ = writeln!(
            md,
            "\nBuilding a test view's MDP (approaches, closings, features, graphs) took {b:.3} s \
             on average; planning starts from the built MDP. Test views ran in parallel, so \
             per-view times include the other threads' contention."
        );
    }
    if let Some(d) = run.timings.data_seconds {
        let _ = writeln!(md, "\nPreparing the training views took {d:.2} s.");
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A counted view on which each method of `success` succeeds or fails.
    fn view(object: usize, index: usize, success: &[bool]) -> TestView {
        let methods = success
            .iter()
            .map(|&s| MethodOutcome {
                grasp: Some(Grasp {
                    point: 0,
                    orientation: 0,
                    closes: true,
                }),
                outcome: Some(Judgement {
                    success: s,
                    approach_clear: true,
                    fingers_touch: s,
                    contacts_on_handle: s,
                    margin: Some(0.1),
                }),
                plan_seconds: 0.0,
                graspable_point: true,
            })
            .collect();
        TestView {
            object,
            seed: 0,
            view: index,
            unit: ViewUnit {
                points: 10,
                handle_points: 3,
                counted: Some(Counted {
                    build_seconds: 0.0,
                    expert_can: true,
                    expert_points: 1,
                    rule_points: 1,
                    methods,
                }),
            },
        }
    }

    fn verdict_of<'a>(claims: &'a [Claim], needle: &str) -> &'a Claim {
        claims
            .iter()
            .find(|c| c.claim.contains(needle))
            .unwrap_or_else(|| panic!("no claim about {needle}: {claims:?}"))
    }

    const METHODS: [GraspMethod; 4] = [
        GraspMethod::AlMrf,
        GraspMethod::MaxEntIrl,
        GraspMethod::Logistic,
        GraspMethod::AlMrfLambda0,
    ];

    #[test]
    fn claims_follow_the_numbers() {
        // Over 8 views on two objects: AL-MRF succeeds on 1, MaxEnt IRL on all 8, logistic
        // regression on the same one as AL-MRF, the ablation on none.
        let tests: Vec<TestView> = (0..8)
            .map(|i| view(i / 4, i % 4, &[i == 0, true, i == 0, false]))
            .collect();
        let rates = Rates::new(&tests, 2, METHODS.len());
        let claims = paper_claims(&METHODS, &tests, &rates);
        // MaxEnt IRL wins on 7 views of 8, paired difference −0.875 ± 0.125: far beyond 2 s.e.
        let c = verdict_of(&claims, "MaxEnt IRL");
        assert_eq!(c.verdict, Verdict::NotReproduced, "{c:?}");
        assert!(c.measured.contains("-0.875"), "{}", c.measured);
        // Identical outcomes: no difference at all, inconclusive.
        assert_eq!(
            verdict_of(&claims, "logistic").verdict,
            Verdict::Inconclusive
        );
        // One win in eight, no loss: +0.125 ± 0.125, within noise.
        assert_eq!(verdict_of(&claims, "λ = 0").verdict, Verdict::Inconclusive);
        // The AMN was not run: no claim about it.
        assert!(claims.iter().all(|c| !c.claim.contains("AMN")));
        // The mean rate: object 0 at 1/4, object 1 at 0, mean 0.125, far below 0.7.
        let t = verdict_of(&claims, "high level");
        assert_eq!(t.verdict, Verdict::NotReproduced, "{t:?}");
        assert!(t.measured.contains("0.125"), "{}", t.measured);
        assert!(t.measured.contains("ceiling"), "{}", t.measured);
    }

    #[test]
    fn clear_wins_reproduce_and_one_view_tells_nothing() {
        // AL-MRF succeeds everywhere, the others nowhere.
        let tests: Vec<TestView> = (0..6)
            .map(|i| view(0, i, &[true, false, false, false]))
            .collect();
        let rates = Rates::new(&tests, 1, METHODS.len());
        let claims = paper_claims(&METHODS, &tests, &rates);
        assert_eq!(claims.len(), 4);
        for c in &claims {
            assert_eq!(c.verdict, Verdict::Reproduced, "{c:?}");
        }
        // A single counted view: every verdict inconclusive, whatever it shows.
        let one = vec![view(0, 0, &[true, false, false, false])];
        let rates = Rates::new(&one, 1, METHODS.len());
        for c in paper_claims(&METHODS, &one, &rates) {
            assert_eq!(c.verdict, Verdict::Inconclusive, "{c:?}");
        }
        // Without AL-MRF there is nothing to claim.
        assert!(paper_claims(&METHODS[1..], &tests, &rates).is_empty());
    }

    #[test]
    fn view_units_decode_back_and_refuse_garbage() {
        let unit = view(0, 0, &[true, false]).unit;
        let bytes = postcard::to_stdvec(&unit).unwrap();
        assert_eq!(decode_view_unit(&bytes).unwrap(), unit);
        for n in 0..bytes.len() {
            assert!(decode_view_unit(&bytes[..n]).is_err(), "{n}");
        }
        let mut more = bytes.clone();
        more.push(0);
        assert!(decode_view_unit(&more).is_err());
    }

    #[test]
    fn stored_models_carry_no_seconds() {
        let params = GraspMethod::Logistic
            .almrf_params()
            .unwrap()
            .check()
            .unwrap();
        let w: Vec<f64> = (0..envs::grasp::R1_DIM)
            .map(|i| i as f64 * 0.1 - 0.3)
            .collect();
        let model = GraspModel::Classifier {
            method: GraspMethod::Logistic,
            model: apprentice::AlMrf::from_weights(envs::grasp::R1_DIM, &params, w).unwrap(),
        };
        // The same model as a learning would leave it: its report records seconds.
        let mut v = serde_json::to_value(&model).unwrap();
        v["Classifier"]["model"]["report"]["seconds"] = json!(1.25);
        let learned: GraspModel = serde_json::from_value(v).unwrap();
        assert_eq!(learned.almrf_report().unwrap().seconds, 1.25);
        let stripped = without_timings(learned);
        assert_eq!(stripped.almrf_report().unwrap().seconds, 0.0);
        assert_eq!(stripped, model, "nothing but the seconds changes");
        assert_eq!(
            postcard::to_stdvec(&stripped).unwrap(),
            postcard::to_stdvec(&model).unwrap()
        );
    }
}
