//! `mfp cartpole`: the paper's Figure 1 (§5.1) — the average reward per time step of the
//! executed policy against the number of episodes, on the cart-pole swing-up with friction
//! (DESIGN.md §5), for Algorithm 1 at several ε, the λ = 0 comparison, PoWER, the
//! cross-entropy method, and a hand-designed reference controller.
//!
//! # What is run
//! - **Methods** (`--methods`, comma-separated; default all): `mrf` (Algorithm 1,
//!   [`policy_search::EpisodicMrfSearch`], one method `mrf-eps-<ε>` per `--eps` value; a
//!   single `mrf-eps-<ε>` adds that ε), `values-only` (the same search with λ = 0 and no
//!   discard test: sampling by estimated values alone, the paper's comparison), `power`,
//!   `cem` and `reference`. Every learning method runs with its crate's documented default
//!   hyper-parameters (the same for every ε except ε itself), on the same task and the same
//!   trial seeds; nothing is tuned here, so no method is weakened for the comparison.
//! - **ε** defaults to 0.05, 0.1 and 0.2: the search's default ε (0.1, in reward units per
//!   transition) and a factor of two either side.
//! - **Trials** default to 10 of 200 episodes (the default episode budget);
//!   `--full` runs the paper's 50 trials (an explicit `--trials` wins over `--full`). Trial
//!   `i` of every method has the same seed ([`crate::experiment`]).
//! - **The reference** is the plant's hand-designed controller (energy pumping and a linear
//!   catch near the top) executed in every episode without learning: a flat line at its
//!   level. The plant is deterministic, so its curve has no spread.
//! - **The curve** entry k is the mean over trials of `reward_per_step` of the policy executed
//!   in episode k (the sampled one, as in the paper), with its standard error.
//!
//! # Files (`--out DIR`)
//! `metrics.json` (the `--json` object plus per-method summaries, the configuration and the
//! versions), `figure1.svg` and `figure1.png` (every method, ±1 standard-error bands),
//! `config.toml` (every parameter used, readable back), `report.md` (the command, a table of
//! summaries, whether the MRF prior helped and by how much, the reference's level, and the
//! paper's claim that the smaller ε the faster, checked against the measured ordering; see
//! [`crate::experiment`] for the statistics and the rule that phrases the verdicts). Nothing is
//! written when an argument is invalid: every check runs before the first trial.

use std::path::{Path, PathBuf};

use envs::{CartPoleParams, CartPoleSwingUp, PolicyFeatures};
use policy_search::{
    CartPoleTask, Cem, CemParams, ContinuousSearch, ContinuousTask, EpisodeRecord,
    EpisodicMrfSearch, MrfSearchParams, Power, PowerParams, SearchObserver,
};
use serde_json::{Map, Value, json};

use crate::commands::{CliError, write_atomic};
use crate::experiment::{
    self, MethodRun, MrfEntry, Summary, TomlValue, check_counts, check_eps, command_line,
    curves_json, fmt_ms, fmt_reach, markdown_table, mrf_name, run_method, summarise, versions,
    write_json,
};
use crate::plot::{Chart, Series};

/// Reward levels of "episodes to reach" in the summaries.
pub const REACH_LEVELS: [f64; 2] = [0.3, 0.5];
/// The target: Algorithm 1's best ε reaches this final level on the default plant.
pub const TARGET_LEVEL: f64 = 0.5;
/// Trials of `--full` (the paper's).
pub const FULL_TRIALS: usize = 50;
/// Trials by default.
pub const DEFAULT_TRIALS: usize = 10;
/// The learning methods' names other than `mrf-eps-<ε>`, and `reference`.
pub const METHOD_NAMES: [&str; 5] = ["mrf", "values-only", "power", "cem", "reference"];

/// The plant variant (DESIGN.md §5).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// Friction on the two middle segments (the paper's plant; default).
    Nonuniform,
    /// Friction on the whole track.
    Uniform,
    /// No friction.
    #[value(name = "none")]
    #[serde(rename = "none")]
    Frictionless,
    /// The middle segments with the smooth `tanh` friction model.
    Smooth,
}

impl Variant {
    fn name(self) -> &'static str {
        match self {
            Variant::Nonuniform => "nonuniform",
            Variant::Uniform => "uniform",
            Variant::Frictionless => "none",
            Variant::Smooth => "smooth",
        }
    }

    fn params(self) -> CartPoleParams {
        match self {
            Variant::Nonuniform => CartPoleParams::non_uniform(),
            Variant::Uniform => CartPoleParams::uniform(),
            Variant::Frictionless => CartPoleParams::frictionless(),
            Variant::Smooth => CartPoleParams::smooth(),
        }
    }
}

/// The policy class (`u = Σ p_i q_i(s)`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum PolicyChoice {
    /// The paper's 14 features (default of Figure 1).
    Paper,
    /// The paper's 14 and nine more for swing-up and catch (23).
    Rich,
}

impl PolicyChoice {
    fn features(self) -> PolicyFeatures {
        match self {
            PolicyChoice::Paper => PolicyFeatures::Paper,
            PolicyChoice::Rich => PolicyFeatures::Rich,
        }
    }

    fn name(self) -> &'static str {
        match self {
            PolicyChoice::Paper => "paper",
            PolicyChoice::Rich => "rich",
        }
    }
}

/// Options of `mfp cartpole`.
#[derive(Debug, Clone, clap::Args, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default, rename_all = "kebab-case")]
pub struct CartpoleOptions {
    /// Independent trials per method [default: 10, or 50 with --full].
    #[arg(long)]
    pub trials: Option<usize>,
    /// Episodes per trial (the default episode budget).
    #[arg(long, default_value_t = 200)]
    pub episodes: usize,
    /// Bellman-error thresholds ε of Algorithm 1 (reward units per transition), comma-separated
    /// or repeated.
    #[arg(long, value_delimiter = ',', num_args = 1.., allow_negative_numbers = true,
          default_values_t = [0.05, 0.1, 0.2])]
    pub eps: Vec<f64>,
    /// Seed of the run (trial i of every method gets the same derived seed).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The plant variant.
    #[arg(long, value_enum, default_value = "nonuniform")]
    pub variant: Variant,
    /// Force bound in newtons [default: the plant's, 60 N].
    #[arg(long, allow_negative_numbers = true)]
    pub force_bound: Option<f64>,
    /// Policy class.
    #[arg(long, value_enum, default_value = "paper")]
    pub policy: PolicyChoice,
    /// Methods, comma-separated: mrf (one per ε), mrf-eps-<ε>, values-only, power, cem,
    /// reference, or all [default: all].
    #[arg(long, value_delimiter = ',', num_args = 1..)]
    pub methods: Vec<String>,
    /// The paper's setting: 50 trials.
    #[arg(long)]
    pub full: bool,
    /// Output folder for metrics.json, figure1.{svg,png}, config.toml and report.md.
    #[arg(long)]
    #[serde(skip)]
    pub out: Option<PathBuf>,
}

impl Default for CartpoleOptions {
    fn default() -> Self {
        CartpoleOptions {
            trials: None,
            episodes: 200,
            eps: vec![0.05, 0.1, 0.2],
            seed: 0,
            variant: Variant::Nonuniform,
            force_bound: None,
            policy: PolicyChoice::Paper,
            methods: Vec::new(),
            full: false,
            out: None,
        }
    }
}

/// One method of the run.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Method {
    Mrf(f64),
    ValuesOnly,
    Power,
    Cem,
    Reference,
}

/// The methods of `--methods` and `--eps`, in report order: the MRF in increasing ε, then
/// values-only, PoWER, CEM and the reference. Errors on an unknown name.
fn parse_methods(names: &[String], eps: &[f64]) -> Result<Vec<Method>, CliError> {
    let all = names.is_empty() || names.iter().any(|n| n == "all");
    let mut mrf: Vec<f64> = Vec::new();
    let mut flags = [all; 4];
    let mut want_mrf = all;
    for n in names.iter().map(|n| n.trim()) {
        match n {
            "all" => {}
            "mrf" => want_mrf = true,
            "values-only" => flags[0] = true,
            "power" => flags[1] = true,
            "cem" => flags[2] = true,
            "reference" => flags[3] = true,
            other => {
                let e = other
                    .strip_prefix("mrf-eps-")
                    .and_then(|e| e.parse::<f64>().ok())
                    .ok_or_else(|| CliError::Invalid {
                        name: "--methods",
                        reason: format!(
                            "unknown method `{other}` (expected {}, mrf-eps-<ε> or all)",
                            METHOD_NAMES.join(", ")
                        ),
                    })?;
                check_eps(&[e])?;
                if !mrf.contains(&e) {
                    mrf.push(e);
                }
            }
        }
    }
    if want_mrf {
        for &e in eps {
            if !mrf.contains(&e) {
                mrf.push(e);
            }
        }
    }
    mrf.sort_by(f64::total_cmp);
    let mut out: Vec<Method> = mrf.into_iter().map(Method::Mrf).collect();
    for (on, m) in flags.into_iter().zip([
        Method::ValuesOnly,
        Method::Power,
        Method::Cem,
        Method::Reference,
    ]) {
        if on {
            out.push(m);
        }
    }
    Ok(out)
}

/// The result of `mfp cartpole`: the `--json` object and a compact summary for the terminal.
#[derive(Debug, Clone)]
pub struct CartpoleResult {
    /// `{"experiment", "trials", "episodes", "methods": {NAME: {"episodes",
    /// "mean_reward_per_step", "stderr"}}, ...}` (DESIGN.md §6).
    pub json: Value,
    /// Per method the final level, AUC and wall time, for a reader.
    pub summary: Value,
}

/// A learning method, ready to run.
enum Runner {
    Search(Box<dyn ContinuousSearch>),
    Reference,
}

/// `mfp cartpole` with the run-control flags (crate::runs): the entry point of the command line
/// and of `mfp reproduce`.
pub fn run(
    opts: &CartpoleOptions,
    args: &crate::runs::RunArgs,
) -> Result<crate::runs::Outcome, CliError> {
    if args.shard.is_some() || args.resume || args.merging {
        return Err(CliError::Invalid {
            name: "--shard",
            reason: "this experiment does not store its trials yet".into(),
        });
    }
    let r = cartpole(opts)?;
    Ok(crate::runs::Outcome {
        experiment: "cartpole",
        json: r.json,
        summary: r.summary,
        claims: Vec::new(),
        figures: vec!["figure1.png".into()],
        complete: true,
    })
}

/// `mfp cartpole` (module docs).
pub fn cartpole(opts: &CartpoleOptions) -> Result<CartpoleResult, CliError> {
    // Every check before the first trial, so that bad input writes nothing.
    let trials = opts.trials.unwrap_or(if opts.full {
        FULL_TRIALS
    } else {
        DEFAULT_TRIALS
    });
    check_counts(trials, opts.episodes)?;
    check_eps(&opts.eps)?;
    let methods = parse_methods(&opts.methods, &opts.eps)?;
    let mut params = opts.variant.params();
    if let Some(f) = opts.force_bound {
        params = params.force_bound(f);
    }
    let plant_params = params.check()?;
    let plant = plant_params.build();
    let features = opts.policy.features();
    let task = CartPoleTask::new(plant.clone(), features);
    let mut runners: Vec<(String, Runner, String)> = Vec::new();
    for m in &methods {
        let (runner, hyper): (Runner, String) = match *m {
            Method::Mrf(e) => {
                let p = MrfSearchParams::new().eps(e);
                let s = EpisodicMrfSearch::new(p.check()?);
                (Runner::Search(Box::new(s)), format!("{p:?}"))
            }
            Method::ValuesOnly => {
                let p = MrfSearchParams::values_only_defaults();
                let s = EpisodicMrfSearch::new(p.check()?);
                (Runner::Search(Box::new(s)), format!("{p:?}"))
            }
            Method::Power => {
                let p = PowerParams::default();
                let s = Power::new(p.clone().check()?);
                (Runner::Search(Box::new(s)), format!("{p:?}"))
            }
            Method::Cem => {
                let p = CemParams::default();
                let s = Cem::new(p.clone().check()?);
                (Runner::Search(Box::new(s)), format!("{p:?}"))
            }
            Method::Reference => (Runner::Reference, reference_description(&plant)),
        };
        let name = match (m, &runner) {
            (Method::Mrf(e), _) => mrf_name(*e),
            (_, Runner::Search(s)) => s.name(),
            (_, Runner::Reference) => "reference".to_string(),
        };
        runners.push((name, runner, hyper));
    }
    if let Some(out) = &opts.out {
        check_out(out)?;
    }

    let episodes = opts.episodes;
    let mut runs: Vec<MethodRun> = Vec::with_capacity(runners.len());
    for (name, runner, _) in &runners {
        let run = match runner {
            Runner::Search(s) => run_method(
                name,
                trials,
                episodes,
                opts.seed,
                |r| Some(r.reward_per_step),
                |_, seed, obs| s.run_trial(&task, episodes, seed, obs),
            )?,
            Runner::Reference => {
                let episode = reference_episode(&plant);
                run_method(
                    name,
                    trials,
                    episodes,
                    opts.seed,
                    |r| Some(r.reward_per_step),
                    |_, _, obs: &mut dyn SearchObserver| {
                        Ok((0..episodes)
                            .map(|k| {
                                let mut r = episode.clone();
                                r.episode = k;
                                obs.episode(&r);
                                r
                            })
                            .collect())
                    },
                )?
            }
        };
        runs.push(run);
    }
    let summaries: Vec<Summary> = runs
        .iter()
        .map(|r| summarise(r, &REACH_LEVELS, true))
        .collect::<Result<_, _>>()?;

    let json = json!({
        "experiment": "cartpole",
        "trials": trials,
        "episodes": episodes,
        "seed": opts.seed,
        "variant": opts.variant.name(),
        "policy": opts.policy.name(),
        "methods": curves_json(&runs, "mean_reward_per_step"),
    });
    let mut summary = experiment::human_summary(
        "cartpole",
        trials,
        episodes,
        "reward_per_step",
        "final",
        3,
        runs.iter().zip(&summaries),
    );

    if let Some(out) = &opts.out {
        let config = Config {
            opts,
            trials,
            plant: &plant,
            task: &task,
            runners: &runners,
        };
        write_outputs(out, &json, &runs, &summaries, &config)?;
        summary["out"] = json!(out.display().to_string());
    }
    Ok(CartpoleResult { json, summary })
}

/// The reference controller's episode on `plant`, as a record.
fn reference_episode(plant: &CartPoleSwingUp) -> EpisodeRecord {
    let ep = envs::ReferenceController::new(plant).run();
    EpisodeRecord::new(0, ep.ret, ep.horizon, ep.steps, ep.terminated)
}

fn reference_description(plant: &CartPoleSwingUp) -> String {
    format!("{:?}", envs::ReferenceController::new(plant).gains())
}

/// Refuses an output path that exists and is not a folder (before any trial runs).
fn check_out(out: &Path) -> Result<(), CliError> {
    if out.exists() && !out.is_dir() {
        return Err(CliError::Invalid {
            name: "--out",
            reason: format!("{} exists and is not a folder", out.display()),
        });
    }
    Ok(())
}

/// What `config.toml` and `metrics.json` record of the run.
struct Config<'a> {
    opts: &'a CartpoleOptions,
    trials: usize,
    plant: &'a CartPoleSwingUp,
    task: &'a CartPoleTask,
    runners: &'a [(String, Runner, String)],
}

impl Config<'_> {
    fn plant_entries(&self) -> Vec<(&'static str, TomlValue)> {
        let p = self.plant.params();
        vec![
            ("variant", TomlValue::Str(self.opts.variant.name().into())),
            ("cart_mass", TomlValue::Float(p.cart_mass())),
            ("pole_mass", TomlValue::Float(p.pole_mass())),
            ("length", TomlValue::Float(p.length())),
            ("gravity", TomlValue::Float(p.gravity())),
            ("dt", TomlValue::Float(p.dt())),
            ("substeps", TomlValue::Int(p.substeps() as u64)),
            ("horizon", TomlValue::Int(p.horizon() as u64)),
            ("track_half_length", TomlValue::Float(p.track_half_length())),
            ("friction_force", TomlValue::Float(p.friction_force())),
            ("layout", TomlValue::Str(format!("{:?}", p.layout()))),
            ("model", TomlValue::Str(format!("{:?}", p.model()))),
            ("force_bound", TomlValue::Float(p.force_bound())),
        ]
    }

    /// The task as every method sees it ([`ContinuousTask`]).
    fn task_entries(&self) -> Vec<(&'static str, TomlValue)> {
        let t: &dyn ContinuousTask = self.task;
        vec![
            ("name", TomlValue::Str(t.name())),
            (
                "policy_features",
                TomlValue::Strs(
                    self.opts
                        .policy
                        .features()
                        .names()
                        .iter()
                        .map(|n| n.to_string())
                        .collect(),
                ),
            ),
            ("param_dim", TomlValue::Int(t.param_dim() as u64)),
            ("horizon", TomlValue::Int(t.horizon() as u64)),
            ("action_bound", TomlValue::Float(t.action_bound())),
            ("action_width", TomlValue::Float(t.action_width())),
            ("initial_params", TomlValue::Floats(t.initial_params())),
            ("param_scale", TomlValue::Floats(t.param_scale())),
            ("state_scale", TomlValue::Floats(t.state_scale())),
            ("q_dim", TomlValue::Int(t.q_dim() as u64)),
        ]
    }

    fn run_entries(&self) -> Vec<(&'static str, TomlValue)> {
        let o = self.opts;
        vec![
            ("trials", TomlValue::Int(self.trials as u64)),
            ("episodes", TomlValue::Int(o.episodes as u64)),
            ("seed", TomlValue::Int(o.seed)),
            ("eps", TomlValue::Floats(o.eps.clone())),
            ("policy", TomlValue::Str(o.policy.name().into())),
            (
                "methods",
                TomlValue::Strs(self.runners.iter().map(|r| r.0.clone()).collect()),
            ),
            ("full", TomlValue::Bool(o.full)),
            (
                "final_episodes",
                TomlValue::Int(experiment::FINAL_EPISODES as u64),
            ),
            (
                "reach_window",
                TomlValue::Int(experiment::REACH_WINDOW as u64),
            ),
            ("reach_levels", TomlValue::Floats(REACH_LEVELS.to_vec())),
        ]
    }

    fn toml(&self) -> String {
        let method_entries: Vec<(&str, TomlValue)> = self
            .runners
            .iter()
            .map(|(name, _, hyper)| (name.as_str(), TomlValue::Str(hyper.clone())))
            .collect();
        experiment::toml_document(
            &format!(
                "mfp cartpole: every parameter of this run.\ncommand: {}\nmfp {}",
                command_line(),
                env!("CARGO_PKG_VERSION")
            ),
            &[
                ("run", self.run_entries()),
                ("plant", self.plant_entries()),
                ("task", self.task_entries()),
                ("methods", method_entries),
            ],
        )
    }

    fn json(&self) -> Value {
        let entries = |v: Vec<(&str, TomlValue)>| -> Value {
            let mut m = Map::new();
            for (k, t) in v {
                let j = match t {
                    TomlValue::Int(i) => json!(i),
                    TomlValue::Float(f) => json!(f),
                    TomlValue::Str(s) => json!(s),
                    TomlValue::Bool(b) => json!(b),
                    TomlValue::Floats(f) => json!(f),
                    TomlValue::Strs(s) => json!(s),
                };
                m.insert(k.to_string(), j);
            }
            Value::Object(m)
        };
        let methods: Map<String, Value> = self
            .runners
            .iter()
            .map(|(n, _, h)| (n.clone(), json!(h)))
            .collect();
        json!({
            "run": entries(self.run_entries()),
            "plant": entries(self.plant_entries()),
            "task": entries(self.task_entries()),
            "methods": methods,
            "command": command_line(),
        })
    }
}

fn write_outputs(
    out: &Path,
    json: &Value,
    runs: &[MethodRun],
    summaries: &[Summary],
    config: &Config<'_>,
) -> Result<(), CliError> {
    std::fs::create_dir_all(out).map_err(|source| CliError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let mut metrics = json.clone();
    let mut sums = Map::new();
    for (r, s) in runs.iter().zip(summaries) {
        sums.insert(r.name.clone(), s.to_json());
    }
    metrics["summaries"] = Value::Object(sums);
    metrics["config"] = config.json();
    metrics["versions"] = versions();
    write_json(&out.join("metrics.json"), &metrics)?;

    let mut chart = Chart::new(
        format!(
            "Cart-pole swing-up ({} friction, {} policy): {} trials, mean ± 1 s.e.",
            config.opts.variant.name(),
            config.opts.policy.name(),
            config.trials
        ),
        "episode",
        "average reward per time step",
    );
    for r in runs {
        chart = chart.with_series(Series::new(
            r.name.clone(),
            r.curve.episodes.iter().map(|&k| (k + 1) as f64).collect(),
            r.curve.mean.clone(),
            r.curve.stderr.clone(),
        ));
    }
    chart.write(out, "figure1")?;
    write_atomic(&out.join("config.toml"), config.toml().as_bytes())?;
    write_atomic(
        &out.join("report.md"),
        report(runs, summaries, config).as_bytes(),
    )?;
    Ok(())
}

/// `report.md` (module docs).
fn report(runs: &[MethodRun], summaries: &[Summary], config: &Config<'_>) -> String {
    use std::fmt::Write as _;
    let o = config.opts;
    let p = config.plant.params();
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Cart-pole swing-up: reward per step against episodes (the paper's Figure 1)\n\n\
         Command: `{}`\n\n\
         Plant: `{}` friction variant, {} N of friction, force bound {} N, {} steps of {} s; \
         policy class `{}`. {} trials of {} episodes per method, seed {}; ε values {}. \
         Figure: `figure1.svg`, `figure1.png`; numbers: `metrics.json`; parameters: \
         `config.toml`. Every method runs with its documented default hyper-parameters (listed \
         in `config.toml`), the same for every ε but ε itself; none was tuned for this run.\n",
        command_line(),
        o.variant.name(),
        p.friction_force(),
        p.force_bound(),
        p.horizon(),
        p.dt(),
        o.policy.name(),
        config.trials,
        o.episodes,
        o.seed,
        o.eps
            .iter()
            .map(|e| e.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        md,
        "## Summaries\n\nFinal level: each trial's mean reward per step over its last {} \
         episodes; AUC: its mean over all episodes; both ± the standard error over trials. \
         Episodes to reach a level: the first episode at which the trailing mean over {} \
         episodes reaches it, over the trials that do (never: how many do not).\n",
        summaries.first().map_or(0, |s| s.final_episodes),
        experiment::REACH_WINDOW.min(o.episodes)
    );
    let rows: Vec<Vec<String>> = runs
        .iter()
        .zip(summaries)
        .map(|(r, s)| {
            let opt = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.3}"));
            let mut row = vec![
                format!("`{}`", r.name),
                fmt_ms(&s.final_level, 3),
                fmt_ms(&s.auc, 3),
            ];
            row.extend(s.reach.iter().map(fmt_reach));
            row.extend([
                opt(s.discard_rate),
                opt(s.acceptance),
                s.kept_least_bad.to_string(),
                format!("{:.1}", s.wall_seconds),
            ]);
            row
        })
        .collect();
    let reach_heads: Vec<String> = REACH_LEVELS
        .iter()
        .map(|l| format!("episodes to {l}"))
        .collect();
    let mut heads = vec!["method", "final level", "AUC"];
    heads.extend(reach_heads.iter().map(String::as_str));
    heads.extend(["discard rate", "acceptance", "kept least bad", "wall s"]);
    md.push_str(&markdown_table(&heads, &rows));

    let mrf: Vec<MrfEntry<'_>> = runs
        .iter()
        .zip(summaries)
        .filter_map(|(r, s)| {
            r.name
                .strip_prefix("mrf-eps-")
                .and_then(|e| e.parse::<f64>().ok())
                .map(|eps| MrfEntry {
                    eps,
                    name: &r.name,
                    summary: s,
                })
        })
        .collect();
    let find = |name: &str| {
        runs.iter()
            .zip(summaries)
            .find(|(r, _)| r.name == name)
            .map(|(_, s)| s)
    };
    let _ = writeln!(md, "\n## Did the MRF prior help?\n");
    match find("values-only") {
        Some(base) => md.push_str(&experiment::prior_section(
            &mrf,
            ("values-only", base),
            true,
            "reward per step",
        )),
        None => {
            let _ = writeln!(
                md,
                "`values-only` (λ = 0) was not run, so the prior cannot be assessed."
            );
        }
    }
    if let Some(best) = mrf
        .iter()
        .max_by(|a, b| a.summary.auc.mean.total_cmp(&b.summary.auc.mean))
    {
        let reached = best.summary.final_level.mean >= TARGET_LEVEL;
        let _ = writeln!(
            md,
            "\nThe issue's target (the best ε reaching a final level of at least {TARGET_LEVEL} \
             on the non-uniform plant with the default budget) {}: {} ends at {} on the `{}` \
             plant after {} episodes.",
            if reached { "is met" } else { "is not met" },
            best.name,
            fmt_ms(&best.summary.final_level, 3),
            o.variant.name(),
            o.episodes
        );
    }
    let _ = writeln!(md, "\n## The reference controller\n");
    match find("reference") {
        Some(r) => {
            let _ = writeln!(
                md,
                "The hand-designed controller (energy pumping, then a linear catch near the top) \
                 reaches {:.3} reward per step on this plant (deterministic: every episode the \
                 same).",
                r.final_level.mean
            );
            let best_learner = runs
                .iter()
                .zip(summaries)
                .filter(|(r, _)| r.name != "reference")
                .max_by(|a, b| a.1.final_level.mean.total_cmp(&b.1.final_level.mean));
            if let Some((lr, ls)) = best_learner {
                let c = experiment::compare(&ls.final_level, &r.final_level, true);
                let _ = writeln!(
                    md,
                    "The best learner by final level, `{}` ({}), is {} it ({:+.3} ± {:.3}).",
                    lr.name,
                    fmt_ms(&ls.final_level, 3),
                    match c.verdict {
                        1 => "clearly above",
                        -1 => "clearly below",
                        _ => "not clearly different from",
                    },
                    c.diff,
                    c.stderr
                );
            }
        }
        None => {
            let _ = writeln!(md, "The reference controller was not run.");
        }
    }
    let _ = writeln!(md, "\n## The paper's claim: the smaller ε, the faster\n");
    md.push_str(&experiment::eps_claim_section(&mrf, true));
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(m: &[Method]) -> Vec<String> {
        m.iter()
            .map(|m| match m {
                Method::Mrf(e) => mrf_name(*e),
                other => format!("{other:?}"),
            })
            .collect()
    }

    #[test]
    fn methods_parse_in_report_order() {
        let eps = [0.2, 0.05];
        assert_eq!(
            names(&parse_methods(&[], &eps).unwrap()),
            [
                "mrf-eps-0.05",
                "mrf-eps-0.2",
                "ValuesOnly",
                "Power",
                "Cem",
                "Reference"
            ]
        );
        let m = parse_methods(&["cem".into(), "mrf-eps-0.3".into()], &eps).unwrap();
        assert_eq!(names(&m), ["mrf-eps-0.3", "Cem"]);
        let m = parse_methods(&["mrf".into(), "mrf-eps-0.05".into()], &eps).unwrap();
        assert_eq!(names(&m), ["mrf-eps-0.05", "mrf-eps-0.2"]);
        for bad in ["sarsa", "mrf-eps-", "mrf-eps--1", "mrf-eps-x"] {
            assert!(parse_methods(&[bad.into()], &eps).is_err(), "{bad}");
        }
    }
}
