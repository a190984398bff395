//! `mfp gridworld`: Algorithm 1 on tabular gridworlds (DESIGN.md §5, "Gridworlds"; the
//! protocol is ours, since the text of the paper we have does not describe its gridworld
//! experiments): the MRF prior with the grid's 4-neighbour graph as K (the Potts
//! state–action kernel of [`envs::Gridworld::kernel`]) at several ε, against λ = 0 (sampling
//! by estimated values alone), on the smooth family (optimal policy uniform over large
//! regions) and the non-smooth one ([`envs::GridFamily::Rough`]: the best action changes from
//! cell to cell).
//!
//! # What is run
//! - **Grids.** Trial `i` of a family draws one `W × W` grid of that family
//!   ([`envs::GridFamilyParams`] with its documented defaults: slip 0.1, γ = 0.95 smooth /
//!   0.5 non-smooth, `H = 2W`) from the trial's seed on a random stream of its own, so every
//!   method meets the same grids (common random numbers) and the grid never shares random
//!   numbers with a method.
//! - **Methods.** `mrf-eps-<ε>` for each `--eps` ([`policy_search::TabularMrfSearch`] with its
//!   defaults and that ε) and `values-only` (the same search with λ = 0 and no discard test).
//! - **The curve** is the regret of the policy executed in episode k, `V*(start) − V^π(start)`
//!   computed exactly on the known MDP (so a lower curve is better), averaged over trials,
//!   with its standard error. In JSON the curve is `"mean_regret"` (where `mfp cartpole` has
//!   `"mean_reward_per_step"`), and a method's key is `"<family>/<method>"`
//!   (`"smooth/mrf-eps-0.1"`), so that both families fit in one `"methods"` object.
//! - **Defaults**: 10 trials (`--full`: 50) of 100 episodes on 8 × 8 grids, both families,
//!   ε = 0.06, 0.08, 0.1. The tabular search's ε bounds the *relative* Bellman error (the
//!   fraction of the Bellman targets the smooth value cannot explain, dimensionless; see
//!   [`policy_search::TabularSearchParams`]); 0.08 did best on its own 8 × 8 measurement and
//!   0.06–0.1 is the range where it discards some but not all candidates.
//!
//! # Files (`--out DIR`)
//! `metrics.json` (the `--json` object plus per-method summaries — final regret over the last
//! [`crate::experiment::FINAL_EPISODES`] episodes, AUC, episodes to reach zero regret within
//! 0.01 — the configuration and versions), `regret_<family>.svg` and `.png` per family,
//! `config.toml` and `report.md` (final regret ± standard error per method and family,
//! whether the prior helped, and the ε ordering, phrased by the rule of
//! [`crate::experiment`]). Nothing is written when an argument is invalid.

use std::path::{Path, PathBuf};

use envs::{GridFamily, GridFamilyParams, ValidGridFamilyParams};
use policy_search::{SearchObserver, TabularMrfSearch, TabularSearchParams};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use serde_json::{Map, Value, json};

use crate::commands::{CliError, write_atomic};
use crate::experiment::{
    self, MethodRun, MrfEntry, Summary, TomlValue, check_counts, check_eps, command_line,
    curves_json, fmt_ms, fmt_reach, markdown_table, run_method, summarise, versions, write_json,
};
use crate::plot::{Chart, Series};

/// Trials by default.
pub const DEFAULT_TRIALS: usize = 10;
/// Trials of `--full`.
pub const FULL_TRIALS: usize = 50;
/// "Episodes to reach" regret at most this (a reached optimum, up to rounding of the values).
pub const REGRET_TOLERANCE: f64 = 0.01;
/// The random stream of a trial's grid (the method's own streams are 0 and 1).
const GRID_STREAM: u64 = 0x6772_6964;

/// `--family`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum FamilyChoice {
    /// The smooth family only.
    Smooth,
    /// The non-smooth family only.
    Nonsmooth,
    /// Both (default).
    Both,
}

impl FamilyChoice {
    pub(crate) fn families(self) -> Vec<GridFamily> {
        match self {
            FamilyChoice::Smooth => vec![GridFamily::Smooth],
            FamilyChoice::Nonsmooth => vec![GridFamily::Rough],
            FamilyChoice::Both => vec![GridFamily::Smooth, GridFamily::Rough],
        }
    }
}

fn family_name(f: GridFamily) -> &'static str {
    match f {
        GridFamily::Smooth => "smooth",
        GridFamily::Rough => "nonsmooth",
    }
}

/// Options of `mfp gridworld`.
#[derive(Debug, Clone, clap::Args, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default, rename_all = "kebab-case")]
pub struct GridworldOptions {
    /// Independent trials (one grid each) per method and family [default: 10, or 50 with
    /// --full].
    #[arg(long)]
    pub trials: Option<usize>,
    /// Episodes per trial.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Bellman-error thresholds ε of Algorithm 1, comma-separated or repeated.
    #[arg(long, value_delimiter = ',', num_args = 1.., allow_negative_numbers = true,
          default_values_t = [0.06, 0.08, 0.1])]
    pub eps: Vec<f64>,
    /// Seed of the run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Grid side W (W × W cells, at least 2).
    #[arg(long, default_value_t = 8)]
    pub size: usize,
    /// Which gridworld family.
    #[arg(long, value_enum, default_value = "both")]
    pub family: FamilyChoice,
    /// 50 trials.
    #[arg(long)]
    pub full: bool,
    /// Output folder for metrics.json, regret_FAMILY.{svg,png}, config.toml and report.md
    /// (with --irl: irl_FAMILY.{svg,png}).
    #[arg(long)]
    #[serde(skip)]
    pub out: Option<PathBuf>,
    /// Apprenticeship learning instead (crate::gridworld_irl): AL-MRF against MaxEnt IRL from
    /// demonstrations of the optimal policy.
    #[arg(long, conflicts_with_all = ["episodes", "eps"])]
    pub irl: bool,
    /// With --irl: the numbers of demonstrations, comma-separated or repeated.
    #[arg(long, value_delimiter = ',', num_args = 1.., requires = "irl",
          default_values_t = crate::gridworld_irl::DEFAULT_DEMOS)]
    pub demos: Vec<usize>,
    /// With --irl: the L2 weights every method is tuned over, comma-separated or repeated
    /// (one value: no tuning).
    #[arg(long, value_delimiter = ',', num_args = 1.., allow_negative_numbers = true,
          requires = "irl", default_values_t = crate::gridworld_irl::DEFAULT_L2)]
    pub l2: Vec<f64>,
    /// With --irl: tuning trials (seeds apart from the measured ones).
    #[arg(long, requires = "irl", default_value_t = crate::gridworld_irl::DEFAULT_TUNE_TRIALS)]
    pub tune_trials: usize,
}

impl Default for GridworldOptions {
    fn default() -> Self {
        GridworldOptions {
            trials: None,
            episodes: 100,
            eps: vec![0.06, 0.08, 0.1],
            seed: 0,
            size: 8,
            family: FamilyChoice::Both,
            full: false,
            out: None,
            irl: false,
            demos: crate::gridworld_irl::DEFAULT_DEMOS.to_vec(),
            l2: crate::gridworld_irl::DEFAULT_L2.to_vec(),
            tune_trials: crate::gridworld_irl::DEFAULT_TUNE_TRIALS,
        }
    }
}

/// The result of `mfp gridworld`: the `--json` object and a compact summary.
#[derive(Debug, Clone)]
pub struct GridworldResult {
    /// `{"experiment", "trials", "episodes", "methods": {"<family>/<method>": {"episodes",
    /// "mean_regret", "stderr"}}, ...}`.
    pub json: Value,
    /// Per family and method the final regret and AUC, for a reader.
    pub summary: Value,
}

/// One family's runs.
struct FamilyRuns {
    family: GridFamily,
    params: ValidGridFamilyParams,
    /// `(ε or None for values-only, run)`.
    runs: Vec<(Option<f64>, MethodRun)>,
    summaries: Vec<Summary>,
}

/// `mfp gridworld` with the run-control flags (crate::runs): the entry point of the command line
/// and of `mfp reproduce`.
pub fn run(
    opts: &GridworldOptions,
    args: &crate::runs::RunArgs,
) -> Result<crate::runs::Outcome, CliError> {
    if args.shard.is_some() || args.resume || args.merging {
        return Err(CliError::Invalid {
            name: "--shard",
            reason: "this experiment does not store its trials yet".into(),
        });
    }
    if opts.irl {
        return crate::gridworld_irl::run(opts, args);
    }
    let r = gridworld(opts)?;
    Ok(crate::runs::Outcome {
        experiment: "gridworld",
        json: r.json,
        summary: r.summary,
        claims: Vec::new(),
        figures: Vec::new(),
        complete: true,
    })
}

/// `mfp gridworld` (module docs).
pub fn gridworld(opts: &GridworldOptions) -> Result<GridworldResult, CliError> {
    if opts.irl {
        return crate::gridworld_irl::gridworld_irl(opts);
    }
    let trials = opts.trials.unwrap_or(if opts.full {
        FULL_TRIALS
    } else {
        DEFAULT_TRIALS
    });
    check_counts(trials, opts.episodes)?;
    check_eps(&opts.eps)?;
    let mut eps = opts.eps.clone();
    eps.sort_by(f64::total_cmp);
    let families = opts.family.families();
    let grids: Vec<(GridFamily, ValidGridFamilyParams)> = families
        .iter()
        .map(|&f| Ok((f, GridFamilyParams::new(f, opts.size, opts.size).check()?)))
        .collect::<Result<_, CliError>>()?;
    let mut methods: Vec<(Option<f64>, TabularMrfSearch, String)> = Vec::new();
    for e in eps.iter().map(|&e| Some(e)).chain([None]) {
        let p = match e {
            Some(e) => TabularSearchParams::new(e),
            None => TabularSearchParams::values_only(),
        };
        let hyper = format!("{p:?}");
        methods.push((e, TabularMrfSearch::new(p.check()?), hyper));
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

    let episodes = opts.episodes;
    let mut all: Vec<FamilyRuns> = Vec::new();
    for (family, params) in &grids {
        let mut runs = Vec::new();
        for (e, search, _) in &methods {
            let label = format!("{}/{}", family_name(*family), search.name());
            let run = run_method(
                &label,
                trials,
                episodes,
                opts.seed,
                |r| r.regret,
                |_, seed, obs: &mut dyn SearchObserver| {
                    let mut rng = ChaCha8Rng::seed_from_u64(seed);
                    rng.set_stream(GRID_STREAM);
                    let grid = params
                        .sample(&mut rng)
                        .map_err(policy_search::SearchError::from)?;
                    search.run_trial(grid.mdp(), &grid.kernel(), episodes, seed, obs)
                },
            )?;
            runs.push((*e, run));
        }
        let summaries = runs
            .iter()
            .map(|(_, r)| summarise(r, &[REGRET_TOLERANCE], false))
            .collect::<Result<Vec<_>, _>>()?;
        all.push(FamilyRuns {
            family: *family,
            params: *params,
            runs,
            summaries,
        });
    }

    let flat: Vec<MethodRun> = all
        .iter()
        .flat_map(|f| f.runs.iter().map(|(_, r)| r.clone()))
        .collect();
    let json = json!({
        "experiment": "gridworld",
        "trials": trials,
        "episodes": episodes,
        "seed": opts.seed,
        "size": opts.size,
        "families": families.iter().map(|&f| family_name(f)).collect::<Vec<_>>(),
        "methods": curves_json(&flat, "mean_regret"),
    });
    let mut summary = experiment::human_summary(
        "gridworld",
        trials,
        episodes,
        "regret",
        "final_regret",
        4,
        all.iter()
            .flat_map(|f| f.runs.iter().map(|(_, r)| r).zip(&f.summaries)),
    );
    if let Some(out) = &opts.out {
        write_outputs(out, opts, trials, &json, &all, &methods)?;
        summary["out"] = json!(out.display().to_string());
    }
    Ok(GridworldResult { json, summary })
}

fn run_entries(opts: &GridworldOptions, trials: usize) -> Vec<(&'static str, TomlValue)> {
    vec![
        ("trials", TomlValue::Int(trials as u64)),
        ("episodes", TomlValue::Int(opts.episodes as u64)),
        ("seed", TomlValue::Int(opts.seed)),
        ("eps", TomlValue::Floats(opts.eps.clone())),
        ("size", TomlValue::Int(opts.size as u64)),
        ("full", TomlValue::Bool(opts.full)),
        (
            "final_episodes",
            TomlValue::Int(experiment::FINAL_EPISODES as u64),
        ),
        (
            "reach_window",
            TomlValue::Int(experiment::REACH_WINDOW as u64),
        ),
        ("regret_tolerance", TomlValue::Float(REGRET_TOLERANCE)),
    ]
}

fn family_entries(f: &FamilyRuns) -> Vec<(&'static str, TomlValue)> {
    vec![
        ("family", TomlValue::Str(family_name(f.family).into())),
        ("params", TomlValue::Str(format!("{:?}", f.params.params()))),
    ]
}

fn write_outputs(
    out: &Path,
    opts: &GridworldOptions,
    trials: usize,
    json: &Value,
    all: &[FamilyRuns],
    methods: &[(Option<f64>, TabularMrfSearch, String)],
) -> Result<(), CliError> {
    std::fs::create_dir_all(out).map_err(|source| CliError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let method_entries: Vec<(String, String)> = methods
        .iter()
        .map(|(_, search, h)| (search.name(), h.clone()))
        .collect();

    let mut metrics = json.clone();
    let mut sums = Map::new();
    for f in all {
        for ((_, r), s) in f.runs.iter().zip(&f.summaries) {
            sums.insert(r.name.clone(), s.to_json());
        }
    }
    metrics["summaries"] = Value::Object(sums);
    let mut fams = Map::new();
    for f in all {
        fams.insert(
            family_name(f.family).to_string(),
            json!(format!("{:?}", f.params.params())),
        );
    }
    metrics["config"] = json!({
        "run": {
            "trials": trials, "episodes": opts.episodes, "seed": opts.seed, "eps": opts.eps,
            "size": opts.size, "full": opts.full,
            "final_episodes": experiment::FINAL_EPISODES,
            "reach_window": experiment::REACH_WINDOW, "regret_tolerance": REGRET_TOLERANCE,
        },
        "families": fams,
        "methods": method_entries
            .iter()
            .map(|(n, h)| (n.clone(), json!(h)))
            .collect::<Map<String, Value>>(),
        "command": command_line(),
    });
    metrics["versions"] = versions();
    write_json(&out.join("metrics.json"), &metrics)?;

    for f in all {
        let fname = family_name(f.family);
        let mut chart = Chart::new(
            format!(
                "Gridworld ({fname} family, {0} × {0}): regret, {trials} trials, mean ± 1 s.e.",
                opts.size
            ),
            "episode",
            "regret of the executed policy",
        );
        for (_, r) in &f.runs {
            chart = chart.with_series(Series::new(
                r.name.strip_prefix(&format!("{fname}/")).unwrap_or(&r.name),
                r.curve.episodes.iter().map(|&k| (k + 1) as f64).collect(),
                r.curve.mean.clone(),
                r.curve.stderr.clone(),
            ));
        }
        chart.write(out, &format!("regret_{fname}"))?;
    }

    let mut sections: Vec<(&str, Vec<(&str, TomlValue)>)> =
        vec![("run", run_entries(opts, trials))];
    let fam_sections: Vec<(String, Vec<(&str, TomlValue)>)> = all
        .iter()
        .map(|f| {
            (
                format!("family_{}", family_name(f.family)),
                family_entries(f),
            )
        })
        .collect();
    for (n, e) in &fam_sections {
        sections.push((n.as_str(), e.clone()));
    }
    sections.push((
        "methods",
        method_entries
            .iter()
            .map(|(n, h)| (n.as_str(), TomlValue::Str(h.clone())))
            .collect(),
    ));
    let toml = experiment::toml_document(
        &format!(
            "mfp gridworld: every parameter of this run.\ncommand: {}\nmfp {}",
            command_line(),
            env!("CARGO_PKG_VERSION")
        ),
        &sections,
    );
    write_atomic(&out.join("config.toml"), toml.as_bytes())?;
    write_atomic(&out.join("report.md"), report(opts, trials, all).as_bytes())?;
    Ok(())
}

fn report(opts: &GridworldOptions, trials: usize, all: &[FamilyRuns]) -> String {
    use std::fmt::Write as _;
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Gridworlds: Algorithm 1 with the 4-neighbour prior against λ = 0\n\n\
         Command: `{}`\n\n\
         {trials} trials (one seeded {side} × {side} grid each, shared by every method) of {} \
         episodes per method and family, seed {}; ε values {}. The curve is the exact regret \
         `V*(start) − V^π(start)` of the policy executed in each episode (lower is better). \
         Figures: {}; numbers: `metrics.json`; parameters: `config.toml`. Both methods run \
         with the search's documented defaults (listed in `config.toml`), the same but for ε \
         and the λ = 0 switch; none was tuned for this run.\n",
        command_line(),
        opts.episodes,
        opts.seed,
        opts.eps
            .iter()
            .map(|e| e.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        all.iter()
            .map(|f| format!("`regret_{}.svg`", family_name(f.family)))
            .collect::<Vec<_>>()
            .join(", "),
        side = opts.size,
    );
    for f in all {
        let fname = family_name(f.family);
        let prefix = format!("{fname}/");
        let short = |name: &str| name.strip_prefix(&prefix).unwrap_or(name).to_string();
        let _ = writeln!(
            md,
            "## The {fname} family\n\nFinal regret: each trial's mean over its last {} \
             episodes; AUC: its mean over all episodes; both ± the standard error over trials. \
             Episodes to reach: the trailing mean over {} episodes at most {REGRET_TOLERANCE}.\n",
            f.summaries.first().map_or(0, |s| s.final_episodes),
            experiment::REACH_WINDOW.min(opts.episodes)
        );
        let rows: Vec<Vec<String>> = f
            .runs
            .iter()
            .zip(&f.summaries)
            .map(|((_, r), s)| {
                let opt = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.3}"));
                vec![
                    format!("`{}`", short(&r.name)),
                    fmt_ms(&s.final_level, 4),
                    fmt_ms(&s.auc, 4),
                    fmt_reach(&s.reach[0]),
                    opt(s.discard_rate),
                    s.kept_least_bad.to_string(),
                    format!("{:.1}", s.wall_seconds),
                ]
            })
            .collect();
        md.push_str(&markdown_table(
            &[
                "method",
                "final regret",
                "AUC (mean regret)",
                "episodes to ≈ 0 regret",
                "discard rate",
                "kept least bad",
                "wall s",
            ],
            &rows,
        ));
        let names: Vec<String> = f.runs.iter().map(|(_, r)| short(&r.name)).collect();
        let mrf: Vec<MrfEntry<'_>> = f
            .runs
            .iter()
            .zip(&f.summaries)
            .zip(&names)
            .filter_map(|(((e, _), s), name)| {
                e.map(|eps| MrfEntry {
                    eps,
                    name,
                    summary: s,
                })
            })
            .collect();
        let base = f
            .runs
            .iter()
            .zip(&f.summaries)
            .zip(&names)
            .find(|(((e, _), _), _)| e.is_none())
            .map(|((_, s), name)| (name.as_str(), s));
        let _ = writeln!(md, "\n### Did the MRF prior help on the {fname} family?\n");
        match base {
            Some(b) => md.push_str(&experiment::prior_section(&mrf, b, false, "regret")),
            None => {
                let _ = writeln!(md, "`values-only` was not run.");
            }
        }
        let _ = writeln!(md, "\n### The smaller ε, the faster?\n");
        md.push_str(&experiment::eps_claim_section(&mrf, false));
        md.push('\n');
    }
    md
}
