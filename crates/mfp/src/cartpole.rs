//! `mfp cartpole`: the paper's Figure 1 (§5.1) — the average reward per time step of the
//! executed policy against the number of episodes, on the cart-pole swing-up with friction
//! (docs/design.md §5), for Algorithm 1 at several ε, the λ = 0 comparison, PoWER, the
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
//! # Claims
//! The run checks the paper's claims of §5.1 (Figure 1) on its own numbers, by the rule of
//! [`crate::experiment`] (paired differences beyond [`crate::experiment::SIGNIFICANCE`]
//! standard errors), into `Outcome::claims` and the report's "Paper claims" table: (a) the MRF
//! prior learns faster (AUC) than λ = 0 — reproduced when every ε is clearly faster, not
//! reproduced when none is and some ε is clearly slower, inconclusive otherwise; (b) the
//! smaller ε, the faster — reproduced when the AUC orders with ε and every step between
//! neighbouring ε is clear, not reproduced when a step goes clearly the other way; (c) the
//! swing-up is learned — the best ε's final reward per step against [`TARGET_LEVEL`] (the
//! paper's Figure 1 shows a high level but gives no number: the level is our target); (d) against the cross-entropy method (our baseline, not the paper's), the best ε
//! by AUC. A run of one trial has no standard error: every claim is inconclusive.
//!
//! # Runs (`--out DIR`, `--shard`, `--resume`, `mfp merge`)
//! Trial `i` of method `m` is the unit `<m>/<i>` of the run ([`crate::runs`]), its payload the
//! trial's episode records and seconds ([`crate::experiment::TrialUnit`]); only the trials of
//! [`RunContext::trials`] are run, each with the seed of its global index, so a sharded run
//! merged is byte-identical to an unsharded one. A part writes its units, `manifest.json` and
//! `config.toml` only.
//!
//! # Files (`--out DIR`)
//! `config.toml` (the run's canonical config, readable back with `--config`), `metrics.json`
//! (the `--json` curves, per-method summaries, the claims, every parameter of the plant, the
//! task and the methods under `"parameters"`, and the versions: nothing in it depends on the
//! machine, the threads, the shards or the time), `parameters.toml` (the same parameters as
//! TOML), `timings.json` (the command line, the wall time, units computed and loaded, each
//! trial's seconds), `figure1.svg` and `figure1.png` (every method, ±1 standard-error bands)
//! and `report.md` (the command, the claims, a table of summaries, whether the MRF prior
//! helped and by how much, the reference's level, the ε ordering, the timings and the
//! parameters; see [`crate::experiment`] for the statistics and the rule that phrases the
//! verdicts), and `models/<method>/<i>.mfpm`: the policy parameters each learning method's
//! trial `i` executed in its last episode ([`experiment::SavedPolicy`]; [`replay`] runs one
//! again). Nothing is written when an argument is invalid: every check runs before the run
//! folder is opened.

use std::path::{Path, PathBuf};
use std::time::Instant;

use envs::{CartPoleParams, CartPoleSwingUp, PolicyFeatures};
use policy_search::{
    CartPoleTask, Cem, CemParams, ContinuousSearch, ContinuousTask, EpisodeRecord,
    EpisodicMrfSearch, MrfSearchParams, Power, PowerParams, SearchObserver,
};
use serde_json::{Map, Value, json};

use crate::commands::{CliError, write_atomic};
use crate::experiment::{
    self, Comparison, MethodRun, MrfEntry, Statistic, Summary, TomlValue, TrialUnit, check_counts,
    check_eps, compare_trials, curves_json, fmt_diff, fmt_ms, fmt_reach, markdown_table, mrf_name,
    run_units, summarise, verdict_of, versions, write_json,
};
use crate::plot::{Chart, Series};
use crate::runs::{self, Claim, Outcome, RunArgs, RunContext, Verdict};

/// The experiment's name in run folders and `mfp reproduce`.
pub const EXPERIMENT: &str = "cartpole";
/// The figure's file stem.
pub const FIGURE: &str = "figure1";
/// Reward levels of "episodes to reach" in the summaries.
pub const REACH_LEVELS: [f64; 2] = [0.3, 0.5];
/// Our target level: Algorithm 1's best ε reaches this final level on the default plant.
pub const TARGET_LEVEL: f64 = 0.5;
/// Trials of `--full` (the paper's).
pub const FULL_TRIALS: usize = 50;
/// Trials by default.
pub const DEFAULT_TRIALS: usize = 10;
/// The learning methods' names other than `mrf-eps-<ε>`, and `reference`.
pub const METHOD_NAMES: [&str; 5] = ["mrf", "values-only", "power", "cem", "reference"];

/// The plant variant (docs/design.md §5).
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
    /// Output folder (the run folder): config.toml, metrics.json, figure1.{svg,png},
    /// parameters.toml, timings.json, report.md and the stored trials.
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

/// The plant of `opts`: its friction variant and force bound.
fn plant_params(opts: &CartpoleOptions) -> Result<envs::ValidCartPoleParams, CliError> {
    let mut params = opts.variant.params();
    if let Some(f) = opts.force_bound {
        params = params.force_bound(f);
    }
    Ok(params.check()?)
}

/// The task a run of `opts` learns on: the plant and the policy's features.
pub fn task(opts: &CartpoleOptions) -> Result<CartPoleTask, CliError> {
    Ok(CartPoleTask::new(
        plant_params(opts)?.build(),
        opts.policy.features(),
    ))
}

/// Executes a policy saved by `mfp cartpole` ([`experiment::SavedPolicy`], the file
/// `models/<method>/<i>.mfpm`) again, on the task of the run's config, from the seed of the
/// episode that executed it: returns that episode's return, which equals `saved.ret` (the
/// plant and the policy are deterministic given the seed). Errors: a policy of another
/// experiment, a config that does not read back, parameters of another length.
pub fn replay(saved: &experiment::SavedPolicy) -> Result<f64, CliError> {
    let experiment::LearnedPolicy::Params(theta) = &saved.policy else {
        return Err(CliError::Invalid {
            name: "policy",
            reason: "a cart-pole policy is a parameter vector".into(),
        });
    };
    let task = task(&saved.options::<CartpoleOptions>(EXPERIMENT)?)?;
    let rollout = task.rollout(
        theta,
        rl_core::episode_seed(saved.seed, saved.episode as u64),
    )?;
    Ok(rollout.ret())
}

/// A learning method, ready to run.
enum Runner {
    Search(Box<dyn ContinuousSearch>),
    Reference,
}

/// `mfp cartpole` (module docs): the entry point of the command line and of `mfp reproduce`,
/// with the run-control flags of [`crate::runs`].
pub fn run(opts: &CartpoleOptions, args: &RunArgs) -> Result<Outcome, CliError> {
    let clock = Instant::now();
    // Every check before the first trial, so that bad input writes nothing.
    let trials = opts.trials.unwrap_or(if opts.full {
        FULL_TRIALS
    } else {
        DEFAULT_TRIALS
    });
    check_counts(trials, opts.episodes)?;
    check_eps(&opts.eps)?;
    let methods = parse_methods(&opts.methods, &opts.eps)?;
    let plant_params = plant_params(opts)?;
    let plant = plant_params.build();
    let task = CartPoleTask::new(plant.clone(), opts.policy.features());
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
    let config_text = runs::canonical_config(EXPERIMENT, opts);
    let ctx = RunContext::open(EXPERIMENT, &config_text, opts.out.as_deref(), args)?;
    if let Some(out) = &opts.out {
        write_atomic(&out.join("config.toml"), config_text.as_bytes())?;
    }

    let episodes = opts.episodes;
    let range = ctx.trials(trials);
    let reference = reference_episode(&plant);
    let mut units: Vec<Vec<TrialUnit>> = Vec::with_capacity(runners.len());
    for (name, runner, _) in &runners {
        let u = match runner {
            Runner::Search(s) => run_units(
                &ctx,
                name,
                range.clone(),
                episodes,
                opts.seed,
                |_, seed, obs| s.run_trial(&task, episodes, seed, obs),
            )?,
            Runner::Reference => run_units(
                &ctx,
                name,
                range.clone(),
                episodes,
                opts.seed,
                |_, _, obs: &mut dyn SearchObserver| {
                    Ok((0..episodes)
                        .map(|k| {
                            let mut r = reference.clone();
                            r.episode = k;
                            obs.episode(&r);
                            r
                        })
                        .collect())
                },
            )?,
        };
        units.push(u);
    }
    if ctx.is_part() {
        return Ok(ctx.part_outcome(EXPERIMENT, runners.len() * range.len()));
    }
    let runs: Vec<MethodRun> = runners
        .iter()
        .zip(units)
        .map(|((name, _, _), u)| {
            MethodRun::from_units(name, u, episodes, |r| Some(r.reward_per_step))
        })
        .collect::<Result<_, _>>()?;
    let summaries: Vec<Summary> = runs
        .iter()
        .map(|r| summarise(r, &REACH_LEVELS, true))
        .collect::<Result<_, _>>()?;
    let claims = claims(opts, trials, &runs, &summaries);

    let base = json!({
        "experiment": EXPERIMENT,
        "trials": trials,
        "episodes": episodes,
        "seed": opts.seed,
        "variant": opts.variant.name(),
        "policy": opts.policy.name(),
        "methods": curves_json(&runs, "mean_reward_per_step"),
    });
    let mut summary = experiment::human_summary(
        EXPERIMENT,
        trials,
        episodes,
        "reward_per_step",
        "final",
        3,
        runs.iter().zip(&summaries),
    );
    let mut json = base.clone();
    json["computed"] = json!(ctx.computed());
    json["loaded"] = json!(ctx.loaded());
    json["claims"] = json!(claims);
    let figures = vec![format!("{FIGURE}.png")];
    if let Some(out) = &opts.out {
        let config = Config {
            opts,
            trials,
            plant: &plant,
            task: &task,
            runners: &runners,
        };
        let outputs = Outputs {
            base: &base,
            runs: &runs,
            summaries: &summaries,
            claims: &claims,
            config: &config,
        };
        let refs: Vec<&MethodRun> = runs.iter().collect();
        let saved = experiment::save_policies(out, EXPERIMENT, opts.seed, &config_text, &refs)?;
        write_outputs(out, &outputs, &ctx, clock.elapsed().as_secs_f64())?;
        summary["policies_saved"] = json!(saved);
        json["policies_saved"] = json!(saved);
        summary["out"] = json!(out.display().to_string());
        json["out"] = json!(out.display().to_string());
    }
    summary["computed"] = json!(ctx.computed());
    summary["loaded"] = json!(ctx.loaded());
    let figures = if opts.out.is_some() {
        figures
    } else {
        Vec::new()
    };
    Ok(Outcome::complete(
        EXPERIMENT, json, summary, claims, figures,
    ))
}

/// The reference controller's episode on `plant`, as a record.
fn reference_episode(plant: &CartPoleSwingUp) -> EpisodeRecord {
    let ep = envs::ReferenceController::new(plant).run();
    EpisodeRecord::new(0, ep.ret, ep.horizon, ep.steps, ep.terminated)
}

fn reference_description(plant: &CartPoleSwingUp) -> String {
    format!("{:?}", envs::ReferenceController::new(plant).gains())
}

/// The MRF methods of a run with their ε and summaries.
fn mrf_entries<'a>(runs: &'a [MethodRun], summaries: &'a [Summary]) -> Vec<MrfEntry<'a>> {
    runs.iter()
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
        .collect()
}

/// The summary of the method `name`, when it was run.
fn find<'a>(runs: &[MethodRun], summaries: &'a [Summary], name: &str) -> Option<&'a Summary> {
    runs.iter()
        .zip(summaries)
        .find(|(r, _)| r.name == name)
        .map(|(_, s)| s)
}

/// The paper's claims of §5.1 (Figure 1) next to this run's numbers (module docs), each
/// verdict by the rule of [`crate::experiment`].
fn claims(
    opts: &CartpoleOptions,
    trials: usize,
    runs: &[MethodRun],
    summaries: &[Summary],
) -> Vec<Claim> {
    let mrf = mrf_entries(runs, summaries);
    let source = "§5.1, Figure 1";
    let one_trial = trials < 2;
    let claim = |source: &str, claim: &str, measured: String, verdict: Verdict| Claim {
        source: source.to_string(),
        claim: claim.to_string(),
        measured: if one_trial {
            format!("{measured} (one trial: no standard error, so no verdict)")
        } else {
            measured
        },
        verdict: if one_trial {
            Verdict::Inconclusive
        } else {
            verdict
        },
    };
    let mut out = Vec::new();

    // (a) The MRF prior against λ = 0, every ε on the AUC.
    let text = "Algorithm 1 with the MRF prior learns faster (area under the curve) than the \
                same search with λ = 0, which samples by the estimated values alone.";
    out.push(match (find(runs, summaries, "values-only"), mrf.is_empty()) {
        (Some(base), false) => {
            let cs: Vec<(f64, Comparison)> = mrf
                .iter()
                .map(|m| {
                    (
                        m.eps,
                        compare_trials(m.summary, base, Statistic::Auc, true),
                    )
                })
                .collect();
            let faster = cs.iter().filter(|(_, c)| c.verdict == 1).count();
            let slower = cs.iter().filter(|(_, c)| c.verdict == -1).count();
            let listing: Vec<String> = cs
                .iter()
                .map(|(e, c)| format!("ε = {e}: Δ AUC {}", fmt_diff(c, 3)))
                .collect();
            let verdict = if faster == cs.len() {
                Verdict::Reproduced
            } else if faster == 0 && slower > 0 {
                Verdict::NotReproduced
            } else {
                Verdict::Inconclusive
            };
            claim(
                source,
                text,
                format!(
                    "Against values-only (AUC {}): {}; {faster} of {} ε clearly faster, {slower} \
                     clearly slower.",
                    fmt_ms(&base.auc, 3),
                    listing.join("; "),
                    cs.len()
                ),
                verdict,
            )
        }
        (None, _) => claim(
            source,
            text,
            "values-only (λ = 0) was not run (--methods).".into(),
            Verdict::Inconclusive,
        ),
        (_, true) => claim(
            source,
            text,
            "No MRF method was run (--methods).".into(),
            Verdict::Inconclusive,
        ),
    });

    // (b) The smaller ε, the faster.
    let text = "The smaller ε, the faster Algorithm 1 learns.";
    out.push(match experiment::eps_ordering(&mrf, true) {
        Some(o) => claim(
            source,
            text,
            format!(
                "In increasing ε: {}. {} of the {} steps between neighbouring ε are clear \
                 differences the claimed way, {} the other way.",
                o.listing, o.clear, o.steps, o.against
            ),
            o.verdict(),
        ),
        None => claim(
            source,
            text,
            format!("Needs at least two ε values; this run has {}.", mrf.len()),
            Verdict::Inconclusive,
        ),
    });

    // (c) The swing-up is learned: the best ε's final level against our level.
    let text = "The swing-up is learned: Algorithm 1's curves in Figure 1 rise to a high reward \
                per step. The paper gives no number; the level of 0.5 reward per step is our \
                target.";
    let best_final = mrf.iter().max_by(|a, b| {
        a.summary
            .final_level
            .mean
            .total_cmp(&b.summary.final_level.mean)
    });
    out.push(match best_final {
        Some(best) => {
            let c = experiment::compare_level(&best.summary.final_level, TARGET_LEVEL, true);
            claim(
                &format!("{source} (the level is ours)"),
                text,
                format!(
                    "The best ε by final level, {}, ends at {} reward per step (mean of the last \
                     {} episodes of {}, `{}` plant); against {TARGET_LEVEL}: {}",
                    best.name,
                    fmt_ms(&best.summary.final_level, 3),
                    best.summary.final_episodes,
                    opts.episodes,
                    opts.variant.name(),
                    fmt_diff(&c, 3)
                ),
                verdict_of(&c),
            )
        }
        None => claim(
            source,
            text,
            "No MRF method was run (--methods).".into(),
            Verdict::Inconclusive,
        ),
    });

    // (d) Against the cross-entropy method (our baseline).
    let text = "Algorithm 1 (the best ε by AUC) learns faster than the cross-entropy method.";
    let ours = "our baseline (not in the paper)";
    out.push(
        match (
            find(runs, summaries, "cem"),
            experiment::best_by_auc(&mrf, true),
        ) {
            (Some(cem), Some(best)) => {
                let c = compare_trials(best.summary, cem, Statistic::Auc, true);
                claim(
                    ours,
                    text,
                    format!(
                        "{} (AUC {}) against cem (AUC {}): Δ AUC {}; the best of {} ε is picked \
                         after the fact, which flatters it.",
                        best.name,
                        fmt_ms(&best.summary.auc, 3),
                        fmt_ms(&cem.auc, 3),
                        fmt_diff(&c, 3),
                        mrf.len()
                    ),
                    verdict_of(&c),
                )
            }
            _ => claim(
                ours,
                text,
                "cem or the MRF methods were not run (--methods).".into(),
                Verdict::Inconclusive,
            ),
        },
    );
    out
}

/// What `parameters.toml` and the `"parameters"` of `metrics.json` record of the run: every
/// parameter of the plant, the task and each method (deterministic: no command line, no
/// timing).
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
            ("target_level", TomlValue::Float(TARGET_LEVEL)),
        ]
    }

    fn method_entries(&self) -> Vec<(&str, TomlValue)> {
        self.runners
            .iter()
            .map(|(name, _, hyper)| (name.as_str(), TomlValue::Str(hyper.clone())))
            .collect()
    }

    /// `parameters.toml`.
    fn toml(&self) -> String {
        experiment::toml_document(
            &format!(
                "mfp cartpole: every parameter of this run (the plant, the task, each method's \
                 hyper-parameters).\nThe run's config, readable back with --config, is \
                 config.toml.\nmfp {}",
                env!("CARGO_PKG_VERSION")
            ),
            &[
                ("run", self.run_entries()),
                ("plant", self.plant_entries()),
                ("task", self.task_entries()),
                ("methods", self.method_entries()),
            ],
        )
    }

    /// The `"parameters"` of `metrics.json`.
    fn json(&self) -> Value {
        json!({
            "run": experiment::toml_entries_json(&self.run_entries()),
            "plant": experiment::toml_entries_json(&self.plant_entries()),
            "task": experiment::toml_entries_json(&self.task_entries()),
            "methods": experiment::toml_entries_json(&self.method_entries()),
        })
    }
}

/// What `--out` writes from.
struct Outputs<'a> {
    /// The `--json` object without the counts of this invocation.
    base: &'a Value,
    runs: &'a [MethodRun],
    summaries: &'a [Summary],
    claims: &'a [Claim],
    config: &'a Config<'a>,
}

/// `metrics.json`, `figure1.{svg,png}`, `parameters.toml`, `timings.json` and `report.md`
/// (module docs); `config.toml` is written when the run opens.
fn write_outputs(
    out: &Path,
    o: &Outputs<'_>,
    ctx: &RunContext,
    wall_seconds: f64,
) -> Result<(), CliError> {
    let mut metrics = o.base.clone();
    let mut sums = Map::new();
    for (r, s) in o.runs.iter().zip(o.summaries) {
        sums.insert(r.name.clone(), s.to_json());
    }
    metrics["summaries"] = Value::Object(sums);
    metrics["claims"] = json!(o.claims);
    metrics["parameters"] = o.config.json();
    metrics["versions"] = versions();
    write_json(&out.join("metrics.json"), &metrics)?;

    let mut chart = Chart::new(
        format!(
            "Cart-pole swing-up ({} friction, {} policy): {} trials, mean ± 1 s.e.",
            o.config.opts.variant.name(),
            o.config.opts.policy.name(),
            o.config.trials
        ),
        "episode",
        "average reward per time step",
    );
    for r in o.runs {
        chart = chart.with_series(Series::new(
            r.name.clone(),
            r.curve.episodes.iter().map(|&k| (k + 1) as f64).collect(),
            r.curve.mean.clone(),
            r.curve.stderr.clone(),
        ));
    }
    chart.write(out, FIGURE)?;
    let parameters = o.config.toml();
    write_atomic(&out.join("parameters.toml"), parameters.as_bytes())?;
    let runs: Vec<&MethodRun> = o.runs.iter().collect();
    let timings = experiment::timings_json(ctx, wall_seconds, &runs);
    write_json(&out.join("timings.json"), &timings)?;
    write_atomic(
        &out.join("report.md"),
        report(o, &parameters, wall_seconds, ctx).as_bytes(),
    )?;
    Ok(())
}

/// `report.md` (module docs).
fn report(o: &Outputs<'_>, parameters: &str, wall_seconds: f64, ctx: &RunContext) -> String {
    use std::fmt::Write as _;
    let (runs, summaries, config) = (o.runs, o.summaries, o.config);
    let opts = config.opts;
    let p = config.plant.params();
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Cart-pole swing-up: reward per step against episodes (the paper's Figure 1)\n\n\
         Command: `{}`\n\n\
         Plant: `{}` friction variant, {} N of friction, force bound {} N, {} steps of {} s; \
         policy class `{}`. {} trials of {} episodes per method, seed {}; ε values {}. \
         Figure: `figure1.svg`, `figure1.png`; numbers: `metrics.json`; config (readable back \
         with `--config`): `config.toml`; every parameter: `parameters.toml`; timings: \
         `timings.json`. Every method runs with its documented default hyper-parameters \
         (listed below), the same for every ε but ε itself; none was tuned for this run.\n",
        experiment::command_line(),
        opts.variant.name(),
        p.friction_force(),
        p.force_bound(),
        p.horizon(),
        p.dt(),
        opts.policy.name(),
        config.trials,
        opts.episodes,
        opts.seed,
        opts.eps
            .iter()
            .map(|e| e.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(md, "![Figure 1](figure1.png)\n");
    let _ = writeln!(md, "## Paper claims\n");
    md.push_str(&experiment::claims_section(o.claims));
    let _ = writeln!(
        md,
        "\n## Summaries\n\nFinal level: each trial's mean reward per step over its last {} \
         episodes; AUC: its mean over all episodes; both ± the standard error over trials. \
         Episodes to reach a level: the first episode at which the trailing mean over {} \
         episodes reaches it, over the trials that do (never: how many do not).\n",
        summaries.first().map_or(0, |s| s.final_episodes),
        experiment::REACH_WINDOW.min(opts.episodes)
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
    heads.extend(["discard rate", "acceptance", "kept least bad"]);
    md.push_str(&markdown_table(&heads, &rows));

    let mrf = mrf_entries(runs, summaries);
    let _ = writeln!(md, "\n## Did the MRF prior help?\n");
    match find(runs, summaries, "values-only") {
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
    if let Some(best) = experiment::best_by_auc(&mrf, true) {
        let reached = best.summary.final_level.mean >= TARGET_LEVEL;
        let _ = writeln!(
            md,
            "\nOur target (the best ε reaching a final level of at least {TARGET_LEVEL} \
             on the non-uniform plant with the default budget) {}: {} ends at {} on the `{}` \
             plant after {} episodes.",
            if reached { "is met" } else { "is not met" },
            best.name,
            fmt_ms(&best.summary.final_level, 3),
            opts.variant.name(),
            opts.episodes
        );
    }
    let _ = writeln!(md, "\n## The reference controller\n");
    match find(runs, summaries, "reference") {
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
    md.push_str(&experiment::timings_section(ctx, wall_seconds, runs));
    let _ = writeln!(md, "\n## Parameters\n\n```toml\n{}```", parameters);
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

    /// A method whose trial `t` has the flat curve `levels[t]` (reward per step) over 20
    /// episodes.
    fn flat(name: &str, levels: &[f64]) -> MethodRun {
        let units = levels
            .iter()
            .map(|&v| TrialUnit {
                records: (0..20)
                    .map(|k| EpisodeRecord::new(k, v, 1, 1, false))
                    .collect(),
                seconds: 0.0,
                policy: None,
            })
            .collect();
        MethodRun::from_units(name, units, 20, |r| Some(r.reward_per_step)).unwrap()
    }

    fn verdicts(runs: &[MethodRun]) -> Vec<Verdict> {
        let summaries: Vec<Summary> = runs
            .iter()
            .map(|r| summarise(r, &REACH_LEVELS, true).unwrap())
            .collect();
        let trials = runs[0].records.len();
        claims(&CartpoleOptions::default(), trials, runs, &summaries)
            .iter()
            .map(|c| c.verdict)
            .collect()
    }

    #[test]
    fn claims_follow_the_numbers() {
        use Verdict::{Inconclusive, NotReproduced, Reproduced};
        // Paired differences well beyond two standard errors everywhere: ε = 0.05 above
        // ε = 0.1 above values-only, 0.05 ends near 0.62 (above 0.5) and beats cem.
        let good = [
            flat("mrf-eps-0.05", &[0.60, 0.62, 0.64]),
            flat("mrf-eps-0.1", &[0.40, 0.43, 0.41]),
            flat("values-only", &[0.10, 0.12, 0.11]),
            flat("cem", &[0.30, 0.20, 0.25]),
        ];
        assert_eq!(
            verdicts(&good),
            [Reproduced, Reproduced, Reproduced, Reproduced]
        );
        // λ = 0 clearly ahead of both ε, the larger ε clearly faster, every level far below
        // 0.5, and cem clearly ahead.
        let bad = [
            flat("mrf-eps-0.05", &[0.10, 0.12, 0.11]),
            flat("mrf-eps-0.1", &[0.20, 0.23, 0.21]),
            flat("values-only", &[0.40, 0.43, 0.41]),
            flat("cem", &[0.60, 0.62, 0.64]),
        ];
        assert_eq!(
            verdicts(&bad),
            [NotReproduced, NotReproduced, NotReproduced, NotReproduced]
        );
        // Within noise: the paired differences change sign from trial to trial.
        let noise = [
            flat("mrf-eps-0.05", &[0.50, 0.30, 0.52]),
            flat("mrf-eps-0.1", &[0.40, 0.45, 0.42]),
            flat("values-only", &[0.30, 0.50, 0.55]),
            flat("cem", &[0.50, 0.30, 0.40]),
        ];
        assert_eq!(
            verdicts(&noise),
            [Inconclusive, Inconclusive, Inconclusive, Inconclusive]
        );
        // One trial has no standard error: no verdict.
        let one: Vec<MethodRun> = good
            .iter()
            .map(|r| flat(&r.name, &[r.curve.mean[0]]))
            .collect();
        assert!(verdicts(&one).iter().all(|v| *v == Inconclusive));
        // Without values-only and cem, their claims are inconclusive, saying so.
        let summaries: Vec<Summary> = good[..2]
            .iter()
            .map(|r| summarise(r, &REACH_LEVELS, true).unwrap())
            .collect();
        let c = claims(&CartpoleOptions::default(), 3, &good[..2], &summaries);
        assert_eq!(c[0].verdict, Inconclusive);
        assert!(c[0].measured.contains("not run"));
        assert_eq!(c[3].verdict, Inconclusive);
    }
}
