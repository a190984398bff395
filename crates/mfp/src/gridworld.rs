//! `mfp gridworld`: Algorithm 1 on tabular gridworlds (docs/design.md §5, "Gridworlds"; the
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
//! # Claims
//! Our protocol's claims, checked on the run's numbers by the rule of [`crate::experiment`]
//! (paired by trial, differences beyond [`crate::experiment::SIGNIFICANCE`] standard errors),
//! into `Outcome::claims` and the report's "Paper claims" table: on the smooth family the MRF
//! prior (the best ε by AUC) lowers the regret against λ = 0; on the non-smooth family it
//! lowers it less than on the smooth one, or raises it (the smooth family's paired Δ AUC
//! regret against the non-smooth one's, as independent means: the grids differ). A run of one trial has no standard error: every
//! claim is inconclusive.
//!
//! # Runs (`--out DIR`, `--shard`, `--resume`, `mfp merge`)
//! Trial `i` of method `m` on family `f` is the unit `<f>/<m>/<i>` of the run
//! ([`crate::runs`]), its payload the trial's episode records and seconds
//! ([`crate::experiment::TrialUnit`]); only the trials of [`RunContext::trials`] are run, each
//! with the seed (and so the grid) of its global index, so a sharded run merged is
//! byte-identical to an unsharded one. A part writes its units, `manifest.json` and
//! `config.toml` only.
//!
//! # Files (`--out DIR`)
//! `config.toml` (the canonical config, readable back with `--config`), `metrics.json` (the
//! `--json` curves plus per-method summaries — final regret over the last
//! [`crate::experiment::FINAL_EPISODES`] episodes, AUC, episodes to reach zero regret within
//! 0.01 — the claims, every parameter under `"parameters"` and the versions; nothing in it
//! depends on the machine, the threads, the shards or the time), `parameters.toml`,
//! `timings.json` (command line, wall time, units computed and loaded, each trial's seconds),
//! `regret_<family>.svg` and `.png` per family, and `report.md` (the command, the claims,
//! final regret ± standard error per method and family, whether the prior helped, the ε
//! ordering, the timings and the parameters), and `models/<family>/<method>/<i>.mfpm`: the
//! policy (an action per step and state) each method's trial `i` executed in its last episode
//! ([`experiment::SavedPolicy`]; [`evaluate_saved`] values it again on the trial's grid).
//! Nothing is written when an argument is invalid.

use std::path::{Path, PathBuf};
use std::time::Instant;

use envs::{EnvError, GridFamily, GridFamilyParams, Gridworld, ValidGridFamilyParams};
use policy_search::{MeanStderr, SearchObserver, TabularMrfSearch, TabularSearchParams};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use serde_json::{Map, Value, json};

use crate::commands::{CliError, write_atomic};
use crate::experiment::{
    self, MethodRun, MrfEntry, Statistic, Summary, TomlValue, TrialUnit, check_counts, check_eps,
    compare_trials, curves_json, fmt_diff, fmt_ms, fmt_reach, markdown_table, run_units, summarise,
    verdict_of, versions, write_json,
};
use crate::plot::{Chart, Series};
use crate::runs::{self, Claim, Outcome, RunArgs, RunContext, Verdict};

/// The experiment's name in run folders and `mfp reproduce`.
pub const EXPERIMENT: &str = "gridworld";
/// Trials by default.
pub const DEFAULT_TRIALS: usize = 10;
/// Trials of `--full`.
pub const FULL_TRIALS: usize = 50;
/// "Episodes to reach" regret at most this (a reached optimum, up to rounding of the values).
pub const REGRET_TOLERANCE: f64 = 0.01;
/// The random stream of a trial's grid (the method's own streams are 0 and 1).
const GRID_STREAM: u64 = 0x6772_6964;

/// The grid of the trial seeded `seed` ([`rl_core::episode_seed`] of the run's seed and the
/// trial): drawn from `params` on a stream of its own, so that trial `i` meets the same grid in
/// every method and in both gridworld experiments.
pub fn trial_grid(params: &ValidGridFamilyParams, seed: u64) -> Result<Gridworld, EnvError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(GRID_STREAM);
    params.sample(&mut rng)
}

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
    /// Output folder (the run folder): config.toml, metrics.json, regret_FAMILY.{svg,png}
    /// (with --irl: irl_FAMILY.{svg,png}), parameters.toml, timings.json, report.md and the
    /// stored trials.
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

/// The result of the gridworld drivers before `--out` and the run flags: the `--json` object
/// and a compact summary (what the inverse driver, [`crate::gridworld_irl`], returns).
#[derive(Debug, Clone)]
pub struct GridworldResult {
    /// `{"experiment", "trials", "episodes", "methods": {"<family>/<method>": {"episodes",
    /// "mean_regret", "stderr"}}, ...}`.
    pub json: Value,
    /// Per family and method the final regret and AUC, for a reader.
    pub summary: Value,
}

/// One method's trials on one family: its ε (`None` for values-only), its name and units.
type MethodUnits = (Option<f64>, String, Vec<TrialUnit>);

/// One family's runs.
struct FamilyRuns {
    family: GridFamily,
    params: ValidGridFamilyParams,
    /// `(ε or None for values-only, run)`.
    runs: Vec<(Option<f64>, MethodRun)>,
    summaries: Vec<Summary>,
}

impl FamilyRuns {
    /// The MRF methods with their ε, names without the family and summaries, and the λ = 0
    /// baseline.
    fn entries<'a>(
        &'a self,
        names: &'a [String],
    ) -> (Vec<MrfEntry<'a>>, Option<(&'a str, &'a Summary)>) {
        let mut mrf = Vec::new();
        let mut base = None;
        for (((e, _), s), name) in self.runs.iter().zip(&self.summaries).zip(names) {
            match e {
                Some(eps) => mrf.push(MrfEntry {
                    eps: *eps,
                    name,
                    summary: s,
                }),
                None => base = Some((name.as_str(), s)),
            }
        }
        (mrf, base)
    }

    /// The method names without the `<family>/` prefix.
    fn short_names(&self) -> Vec<String> {
        let prefix = format!("{}/", family_name(self.family));
        self.runs
            .iter()
            .map(|(_, r)| r.name.strip_prefix(&prefix).unwrap_or(&r.name).to_string())
            .collect()
    }
}

/// The exact value, from the start distribution, of a policy saved by `mfp gridworld`
/// ([`experiment::SavedPolicy`], the file `models/<family>/<method>/<i>.mfpm`) on its trial's
/// grid, rebuilt from the run's config, the family in the method's name and the trial's seed:
/// equals `saved.value`. Errors: a policy of another experiment or shape, a config that does
/// not read back.
pub fn evaluate_saved(saved: &experiment::SavedPolicy) -> Result<f64, CliError> {
    let bad = |reason: String| CliError::Invalid {
        name: "policy",
        reason,
    };
    let experiment::LearnedPolicy::Actions {
        horizon,
        states,
        actions,
    } = &saved.policy
    else {
        return Err(bad("a gridworld policy is a table of actions".into()));
    };
    let opts: GridworldOptions = saved.options(EXPERIMENT)?;
    let family = [GridFamily::Smooth, GridFamily::Rough]
        .into_iter()
        .find(|&f| saved.method.starts_with(&format!("{}/", family_name(f))))
        .ok_or_else(|| bad(format!("`{}` names no gridworld family", saved.method)))?;
    let params = GridFamilyParams::new(family, opts.size, opts.size).check()?;
    let grid = trial_grid(&params, saved.seed).map_err(policy_search::SearchError::from)?;
    let mdp = grid.mdp();
    if (*horizon, *states) != (mdp.horizon(), mdp.num_states()) {
        return Err(bad(format!(
            "a policy of {horizon} steps × {states} states; the grid has {} × {}",
            mdp.horizon(),
            mdp.num_states()
        )));
    }
    Ok(policy_search::policy_value(mdp, actions)?)
}

/// `mfp gridworld` (module docs): the entry point of the command line and of `mfp reproduce`,
/// with the run-control flags of [`crate::runs`]. With `--irl`, the inverse experiment
/// ([`crate::gridworld_irl::run`]).
pub fn run(opts: &GridworldOptions, args: &RunArgs) -> Result<Outcome, CliError> {
    if opts.irl {
        return crate::gridworld_irl::run(opts, args);
    }
    let clock = Instant::now();
    // Every check before the run folder is opened, so that bad input writes nothing.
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
    let config_text = runs::canonical_config(EXPERIMENT, opts);
    let ctx = RunContext::open(EXPERIMENT, &config_text, opts.out.as_deref(), args)?;
    if let Some(out) = &opts.out {
        write_atomic(&out.join("config.toml"), config_text.as_bytes())?;
    }

    let episodes = opts.episodes;
    let range = ctx.trials(trials);
    let mut units: Vec<Vec<MethodUnits>> = Vec::new();
    for (family, params) in &grids {
        let mut fam = Vec::new();
        for (e, search, _) in &methods {
            let label = format!("{}/{}", family_name(*family), search.name());
            let u = run_units(
                &ctx,
                &label,
                range.clone(),
                episodes,
                opts.seed,
                |_, seed, obs: &mut dyn SearchObserver| {
                    let grid =
                        trial_grid(params, seed).map_err(policy_search::SearchError::from)?;
                    search.run_trial(grid.mdp(), &grid.kernel(), episodes, seed, obs)
                },
            )?;
            fam.push((*e, label, u));
        }
        units.push(fam);
    }
    if ctx.is_part() {
        return Ok(ctx.part_outcome(EXPERIMENT, grids.len() * methods.len() * range.len()));
    }
    let mut all: Vec<FamilyRuns> = Vec::new();
    for ((family, params), fam) in grids.iter().zip(units) {
        let runs: Vec<(Option<f64>, MethodRun)> = fam
            .into_iter()
            .map(|(e, label, u)| Ok((e, MethodRun::from_units(&label, u, episodes, |r| r.regret)?)))
            .collect::<Result<_, CliError>>()?;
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
    let claims = claims(opts, trials, &all);

    let flat: Vec<MethodRun> = all
        .iter()
        .flat_map(|f| f.runs.iter().map(|(_, r)| r.clone()))
        .collect();
    let base = json!({
        "experiment": EXPERIMENT,
        "trials": trials,
        "episodes": episodes,
        "seed": opts.seed,
        "size": opts.size,
        "families": families.iter().map(|&f| family_name(f)).collect::<Vec<_>>(),
        "methods": curves_json(&flat, "mean_regret"),
    });
    let mut summary = experiment::human_summary(
        EXPERIMENT,
        trials,
        episodes,
        "regret",
        "final_regret",
        4,
        all.iter()
            .flat_map(|f| f.runs.iter().map(|(_, r)| r).zip(&f.summaries)),
    );
    let mut json = base.clone();
    json["computed"] = json!(ctx.computed());
    json["loaded"] = json!(ctx.loaded());
    json["claims"] = json!(claims);
    let mut figures = Vec::new();
    if let Some(out) = &opts.out {
        let outputs = Outputs {
            opts,
            trials,
            base: &base,
            all: &all,
            methods: &methods,
            claims: &claims,
        };
        let refs: Vec<&MethodRun> = flat.iter().collect();
        let saved = experiment::save_policies(out, EXPERIMENT, opts.seed, &config_text, &refs)?;
        write_outputs(out, &outputs, &ctx, &flat, clock.elapsed().as_secs_f64())?;
        summary["policies_saved"] = json!(saved);
        json["policies_saved"] = json!(saved);
        figures = all
            .iter()
            .map(|f| format!("regret_{}.png", family_name(f.family)))
            .collect();
        summary["out"] = json!(out.display().to_string());
        json["out"] = json!(out.display().to_string());
    }
    summary["computed"] = json!(ctx.computed());
    summary["loaded"] = json!(ctx.loaded());
    Ok(Outcome::complete(
        EXPERIMENT, json, summary, claims, figures,
    ))
}

/// The claims of our gridworld protocol (module docs) next to this run's numbers: on the
/// smooth family the prior (best ε by AUC) lowers the regret against λ = 0; on the non-smooth
/// family it lowers it less than on the smooth one (the difference of the two families'
/// paired effects, as independent means). Verdicts by the rule of
/// [`crate::experiment`], paired by trial (every method meets the same grids).
fn claims(opts: &GridworldOptions, trials: usize, all: &[FamilyRuns]) -> Vec<Claim> {
    let source = "our protocol (docs/design.md §5, Gridworlds)";
    let mut out = Vec::new();
    // The smooth family's paired Δ AUC regret, which the non-smooth claim compares with.
    let mut smooth_effect: Option<experiment::Comparison> = None;
    for family in [GridFamily::Smooth, GridFamily::Rough] {
        let fname = family_name(family);
        let smooth = family == GridFamily::Smooth;
        let text = if smooth {
            "On the smooth family the MRF prior (the best ε) lowers the regret against λ = 0."
                .to_string()
        } else {
            "The prior's benefit comes from the smoothness of the optimal policy: on the \
             non-smooth family it lowers the regret against λ = 0 less than on the smooth \
             family (or raises it)."
                .to_string()
        };
        let claim = |measured: String, verdict: Verdict| Claim {
            source: source.to_string(),
            claim: text.clone(),
            measured,
            verdict,
        };
        let Some(f) = all.iter().find(|f| f.family == family) else {
            out.push(claim(
                format!("The {fname} family was not run (--family)."),
                Verdict::Inconclusive,
            ));
            continue;
        };
        let names = f.short_names();
        let (mrf, base) = f.entries(&names);
        let (Some(best), Some((bname, base))) = (experiment::best_by_auc(&mrf, false), base) else {
            out.push(claim(
                "The MRF methods or values-only were not run.".into(),
                Verdict::Inconclusive,
            ));
            continue;
        };
        let auc = compare_trials(best.summary, base, Statistic::Auc, false);
        let fin = compare_trials(best.summary, base, Statistic::Final, false);
        let mut measured = format!(
            "{} (AUC regret {}) against {bname} ({}) on {trials} {side} × {side} grids: Δ AUC \
             regret {}, Δ final regret {}; the best of {} ε is picked after the fact.",
            best.name,
            fmt_ms(&best.summary.auc, 4),
            fmt_ms(&base.auc, 4),
            fmt_diff(&auc, 4),
            fmt_diff(&fin, 4),
            mrf.len(),
            side = opts.size,
        );
        let verdict = if trials < 2 {
            measured.push_str(" One trial: no standard error, so no verdict.");
            Verdict::Inconclusive
        } else if smooth {
            verdict_of(&auc)
        } else {
            // The claim compares the two families' effects: the smooth family's Δ AUC regret
            // (mrf − λ = 0, lower is better) must be lower than the non-smooth one's. The
            // families have different grids, so the two means are independent.
            match smooth_effect {
                None => {
                    measured.push_str(" The smooth family was not run: nothing to compare with.");
                    Verdict::Inconclusive
                }
                Some(s) => {
                    let d = experiment::compare(
                        &MeanStderr {
                            mean: s.diff,
                            stderr: s.stderr,
                            n: trials,
                        },
                        &MeanStderr {
                            mean: auc.diff,
                            stderr: auc.stderr,
                            n: trials,
                        },
                        false,
                    );
                    measured.push_str(&format!(
                        " The smooth family's Δ AUC regret minus this one's: {} (independent \
                         grids).",
                        fmt_diff(&d, 4)
                    ));
                    verdict_of(&d)
                }
            }
        };
        if smooth && trials >= 2 {
            smooth_effect = Some(auc);
        }
        out.push(claim(measured, verdict));
    }
    out
}

/// What `--out` writes from.
struct Outputs<'a> {
    opts: &'a GridworldOptions,
    trials: usize,
    /// The `--json` object without the counts of this invocation.
    base: &'a Value,
    all: &'a [FamilyRuns],
    methods: &'a [(Option<f64>, TabularMrfSearch, String)],
    claims: &'a [Claim],
}

impl Outputs<'_> {
    fn run_entries(&self) -> Vec<(&'static str, TomlValue)> {
        let opts = self.opts;
        vec![
            ("trials", TomlValue::Int(self.trials as u64)),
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

    /// Per family `family_<name>`: its generator's parameters.
    fn family_sections(&self) -> Vec<(String, Vec<(&'static str, TomlValue)>)> {
        self.all
            .iter()
            .map(|f| {
                (
                    format!("family_{}", family_name(f.family)),
                    vec![
                        ("family", TomlValue::Str(family_name(f.family).into())),
                        ("params", TomlValue::Str(format!("{:?}", f.params.params()))),
                    ],
                )
            })
            .collect()
    }

    fn method_entries(&self) -> Vec<(String, TomlValue)> {
        self.methods
            .iter()
            .map(|(_, search, h)| (search.name(), TomlValue::Str(h.clone())))
            .collect()
    }

    /// `parameters.toml`: every parameter of the run (deterministic).
    fn parameters_toml(&self) -> String {
        let fams = self.family_sections();
        let methods = self.method_entries();
        let mut sections: Vec<(&str, Vec<(&str, TomlValue)>)> = vec![("run", self.run_entries())];
        for (n, e) in &fams {
            sections.push((n.as_str(), e.clone()));
        }
        sections.push((
            "methods",
            methods
                .iter()
                .map(|(n, v)| (n.as_str(), v.clone()))
                .collect(),
        ));
        experiment::toml_document(
            &format!(
                "mfp gridworld: every parameter of this run (the grid families, each method's \
                 hyper-parameters).\nThe run's config, readable back with --config, is \
                 config.toml.\nmfp {}",
                env!("CARGO_PKG_VERSION")
            ),
            &sections,
        )
    }

    /// The `"parameters"` of `metrics.json`: the same as `parameters.toml`.
    fn parameters_json(&self) -> Value {
        let families: Map<String, Value> = self
            .family_sections()
            .iter()
            .map(|(n, e)| (n.clone(), experiment::toml_entries_json(e)))
            .collect();
        let methods = self.method_entries();
        let methods: Vec<(&str, TomlValue)> = methods
            .iter()
            .map(|(n, v)| (n.as_str(), v.clone()))
            .collect();
        json!({
            "run": experiment::toml_entries_json(&self.run_entries()),
            "families": families,
            "methods": experiment::toml_entries_json(&methods),
        })
    }
}

/// `metrics.json`, `regret_<family>.{svg,png}`, `parameters.toml`, `timings.json` and
/// `report.md` (module docs); `config.toml` is written when the run opens.
fn write_outputs(
    out: &Path,
    o: &Outputs<'_>,
    ctx: &RunContext,
    flat: &[MethodRun],
    wall_seconds: f64,
) -> Result<(), CliError> {
    let mut metrics = o.base.clone();
    let mut sums = Map::new();
    for f in o.all {
        for ((_, r), s) in f.runs.iter().zip(&f.summaries) {
            sums.insert(r.name.clone(), s.to_json());
        }
    }
    metrics["summaries"] = Value::Object(sums);
    metrics["claims"] = json!(o.claims);
    metrics["parameters"] = o.parameters_json();
    metrics["versions"] = versions();
    write_json(&out.join("metrics.json"), &metrics)?;

    for f in o.all {
        let fname = family_name(f.family);
        let mut chart = Chart::new(
            format!(
                "Gridworld ({fname} family, {0} × {0}): regret, {1} trials, mean ± 1 s.e.",
                o.opts.size, o.trials
            ),
            "episode",
            "regret of the executed policy",
        );
        for ((_, r), short) in f.runs.iter().zip(f.short_names()) {
            chart = chart.with_series(Series::new(
                short,
                r.curve.episodes.iter().map(|&k| (k + 1) as f64).collect(),
                r.curve.mean.clone(),
                r.curve.stderr.clone(),
            ));
        }
        chart.write(out, &format!("regret_{fname}"))?;
    }
    let parameters = o.parameters_toml();
    write_atomic(&out.join("parameters.toml"), parameters.as_bytes())?;
    let refs: Vec<&MethodRun> = flat.iter().collect();
    write_json(
        &out.join("timings.json"),
        &experiment::timings_json(ctx, wall_seconds, &refs),
    )?;
    let mut md = report(o);
    md.push_str(&experiment::timings_section(ctx, wall_seconds, flat));
    md.push_str(&format!("\n## Parameters\n\n```toml\n{parameters}```\n"));
    write_atomic(&out.join("report.md"), md.as_bytes())?;
    Ok(())
}

/// `report.md` up to its timings and parameters (module docs).
fn report(o: &Outputs<'_>) -> String {
    use std::fmt::Write as _;
    let (opts, trials, all) = (o.opts, o.trials, o.all);
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Gridworlds: Algorithm 1 with the 4-neighbour prior against λ = 0\n\n\
         Command: `{}`\n\n\
         {trials} trials (one seeded {side} × {side} grid each, shared by every method) of {} \
         episodes per method and family, seed {}; ε values {}. The curve is the exact regret \
         `V*(start) − V^π(start)` of the policy executed in each episode (lower is better). \
         Figures: {}; numbers: `metrics.json`; config (readable back with `--config`): \
         `config.toml`; every parameter: `parameters.toml`; timings: `timings.json`. Both \
         methods run with the search's documented defaults (listed below), the same but for ε \
         and the λ = 0 switch; none was tuned for this run. The protocol is ours (docs/design.md \
         §5, \"Gridworlds\"): the text of the paper we have does not describe its gridworld \
         experiments.\n",
        experiment::command_line(),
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
        let _ = writeln!(md, "![regret, {fname} family](regret_{fname}.png)\n");
    }
    let _ = writeln!(md, "## Paper claims\n");
    md.push_str(&experiment::claims_section(o.claims));
    md.push('\n');
    for f in all {
        let fname = family_name(f.family);
        let _ = writeln!(
            md,
            "## The {fname} family\n\nFinal regret: each trial's mean over its last {} \
             episodes; AUC: its mean over all episodes; both ± the standard error over trials. \
             Episodes to reach: the trailing mean over {} episodes at most {REGRET_TOLERANCE}.\n",
            f.summaries.first().map_or(0, |s| s.final_episodes),
            experiment::REACH_WINDOW.min(opts.episodes)
        );
        let names = f.short_names();
        let rows: Vec<Vec<String>> = f
            .summaries
            .iter()
            .zip(&names)
            .map(|(s, name)| {
                let opt = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.3}"));
                vec![
                    format!("`{name}`"),
                    fmt_ms(&s.final_level, 4),
                    fmt_ms(&s.auc, 4),
                    fmt_reach(&s.reach[0]),
                    opt(s.discard_rate),
                    s.kept_least_bad.to_string(),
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
            ],
            &rows,
        ));
        let (mrf, base) = f.entries(&names);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A method whose trial `t` has the flat regret `levels[t]` over 20 episodes.
    fn flat(name: &str, levels: &[f64]) -> MethodRun {
        let units = levels
            .iter()
            .map(|&v| TrialUnit {
                records: (0..20)
                    .map(|k| {
                        let mut r = policy_search::EpisodeRecord::new(k, 0.0, 1, 1, false);
                        r.regret = Some(v);
                        r
                    })
                    .collect(),
                seconds: 0.0,
                policy: None,
            })
            .collect();
        MethodRun::from_units(name, units, 20, |r| r.regret).unwrap()
    }

    fn family(f: GridFamily, mrf: &[f64], base: &[f64]) -> FamilyRuns {
        let n = family_name(f);
        let runs = vec![
            (Some(0.08), flat(&format!("{n}/mrf-eps-0.08"), mrf)),
            (None, flat(&format!("{n}/values-only"), base)),
        ];
        let summaries = runs
            .iter()
            .map(|(_, r)| summarise(r, &[REGRET_TOLERANCE], false).unwrap())
            .collect();
        FamilyRuns {
            family: f,
            params: GridFamilyParams::new(f, 3, 3).check().unwrap(),
            runs,
            summaries,
        }
    }

    fn verdicts(all: &[FamilyRuns]) -> Vec<Verdict> {
        claims(&GridworldOptions::default(), 3, all)
            .iter()
            .map(|c| c.verdict)
            .collect()
    }

    #[test]
    fn claims_follow_the_numbers() {
        use Verdict::{Inconclusive, NotReproduced, Reproduced};
        let low = [0.10, 0.12, 0.11];
        let high = [0.40, 0.43, 0.41];
        let mixed = [0.30, 0.10, 0.20];
        // The prior lowers the regret on the smooth family and raises it on the other.
        let expected = [
            family(GridFamily::Smooth, &low, &high),
            family(GridFamily::Rough, &high, &low),
        ];
        assert_eq!(verdicts(&expected), [Reproduced, Reproduced]);
        // It raises the regret on the smooth family and lowers it on the other.
        let reversed = [
            family(GridFamily::Smooth, &high, &low),
            family(GridFamily::Rough, &low, &high),
        ];
        assert_eq!(verdicts(&reversed), [NotReproduced, NotReproduced]);
        // Within noise on both families: no verdict on either.
        let noise = [
            family(GridFamily::Smooth, &mixed, &[0.20, 0.20, 0.20]),
            family(GridFamily::Rough, &mixed, &[0.20, 0.20, 0.20]),
        ];
        assert_eq!(verdicts(&noise), [Inconclusive, Inconclusive]);
        // The prior helps on both families, as much on either: the smooth family's claim
        // holds, the comparison of the families is within noise.
        let both = [
            family(GridFamily::Smooth, &low, &high),
            family(GridFamily::Rough, &low, &high),
        ];
        assert_eq!(verdicts(&both), [Reproduced, Inconclusive]);
        // A family that was not run: inconclusive.
        let c = claims(&GridworldOptions::default(), 3, &expected[1..]);
        assert_eq!(c[0].verdict, Inconclusive);
        assert!(c[0].measured.contains("not run"));
    }
}
