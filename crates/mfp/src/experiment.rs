//! What the experiment drivers (`mfp cartpole`, `mfp gridworld`; docs/design.md §6) share: running
//! a method's trials in parallel with a progress bar, each trial stored as one unit of the run
//! ([`crate::runs::RunContext::unit`]), the per-method summaries of `metrics.json`, the
//! learning-curve JSON of `--json`, the comparisons behind the reports' verdicts and the
//! paper's claims, and the pieces of `report.md` and `parameters.toml`.
//!
//! # Choices
//! - **Trials.** Trial `i` of every method is seeded by `rl_core::episode_seed(seed, i)`, `i`
//!   its global index in `0..trials` (as in [`policy_search::run_parallel`]), so the methods of
//!   one run meet the same trial seeds (common random numbers) and a run is bit-identical
//!   whatever the thread count, the shard (`--shard I/N` runs the indices
//!   [`crate::runs::RunContext::trials`] gives) or the order in which units finish. Each trial
//!   is the unit `<method>/<i>` ([`run_units`]), stored as a [`TrialUnit`]: its episode records
//!   and the seconds it took.
//! - **Progress.** One bar per method on stderr, counting executed episodes over the trials
//!   this invocation computes (a trial loaded from the run folder removes its episodes from the
//!   bar's length). It is drawn only when stderr is a terminal, with or without `--json` (the
//!   JSON goes to stdout, which the bar never touches); in tests, pipes and CI logs it is
//!   hidden, so logs hold no control sequences.
//! - **Timings** (the seconds of each trial, the wall time of the invocation) differ between
//!   machines and runs: they go to `timings.json` and the report, never into `metrics.json`,
//!   whose every number depends on the trial results and the config alone.
//! - **Statistics** are [`policy_search::LearningCurve`]'s: the mean over trials of each
//!   episode's value with its standard error `s/√n`; the *final level* is each trial's mean
//!   over the last [`FINAL_EPISODES`] episodes (all of them in a shorter run), averaged over
//!   trials ± standard error; the *AUC* is each trial's mean over all episodes (in the curve's
//!   units), ± standard error over trials; *episodes to reach* a level uses the trailing mean
//!   over [`REACH_WINDOW`] episodes (fewer in a shorter run), over the trials that reach it,
//!   with the trials that never do counted apart. Diagnostics: the *discard rate* is
//!   `Σ discarded / Σ candidates` over every episode of every trial (Algorithm 1, step 2), the
//!   *acceptance* the mean Metropolis–Hastings acceptance over the episodes that report one,
//!   and *kept least bad* the number of episodes in which every candidate failed the test.
//! - **Comparisons** ([`compare_trials`]): paired by trial, because trial `i` of every method
//!   has the same seed (in `mfp gridworld`, the same grid): with `d_t = a_t − b_t` the
//!   difference of the two methods' per-trial statistics (AUC or final level), the difference
//!   is `mean(d)` with the standard error `s_d/√n` of the paired differences, which removes the
//!   spread that the shared grid or start puts into both. It counts as a difference when it
//!   exceeds [`SIGNIFICANCE`] standard errors (about a 95 % two-sided normal interval), and is
//!   reported as "no clear difference" otherwise. Runs with different numbers of trials fall
//!   back to independent means, `√(se_a² + se_b²)` ([`compare`]). The reports and the claims'
//!   verdicts are phrased from these numbers by that rule; nothing in them is written in
//!   advance.

use std::fmt::Write as _;
use std::io::IsTerminal as _;
use std::ops::Range;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use policy_search::{
    EpisodeRecord, ExecutedPolicy, LearningCurve, MeanStderr, ReachSummary, SearchError,
    SearchObserver,
};
use rl_core::persist::Persist;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};

use crate::commands::{CliError, write_atomic};
use crate::runs::{self, Claim, RunContext, Verdict};

/// Episodes at the end of the budget whose mean is the final level.
pub const FINAL_EPISODES: usize = 20;
/// Window of the trailing mean for "episodes to reach a level".
pub const REACH_WINDOW: usize = 10;
/// A difference counts when it exceeds this many standard errors.
pub const SIGNIFICANCE: f64 = 2.0;

impl From<SearchError> for CliError {
    fn from(e: SearchError) -> Self {
        CliError::Search(e)
    }
}

/// One stored unit of a learning experiment: one trial of one method.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialUnit {
    /// The records of the trial's episodes, in order.
    pub records: Vec<EpisodeRecord>,
    /// Wall-clock seconds the trial took when it was computed (a timing: never in
    /// `metrics.json`).
    pub seconds: f64,
    /// The policy the trial executed in its last episode (`None` for a method that reports
    /// none, such as cart-pole's fixed reference controller).
    pub policy: Option<LearnedPolicy>,
}

/// A policy a forward search executed, owned ([`policy_search::ExecutedPolicy`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum LearnedPolicy {
    /// The parameters Θ of a continuous task's policy: cart-pole's
    /// `policy_search::ContinuousTask::rollout` runs them again.
    Params(Vec<f64>),
    /// A deterministic non-stationary policy of a finite MDP, `actions[t * states + s]`.
    Actions {
        /// Steps of the policy.
        horizon: usize,
        /// States of the MDP.
        states: usize,
        /// The actions, row-major `horizon × states`.
        actions: Vec<u32>,
    },
}

impl From<ExecutedPolicy<'_>> for LearnedPolicy {
    fn from(p: ExecutedPolicy<'_>) -> Self {
        match p {
            ExecutedPolicy::Params(t) => LearnedPolicy::Params(t.to_vec()),
            ExecutedPolicy::Actions {
                horizon,
                states,
                actions,
            } => LearnedPolicy::Actions {
                horizon,
                states,
                actions: actions.to_vec(),
            },
        }
    }
}

/// What one trial of a forward experiment learned: the file
/// `models/<method>/<i>.mfpm` of `mfp cartpole` and `mfp gridworld` ([`save_policies`]),
/// an [`rl_core::persist`] file. The policy is the one the trial executed in its last
/// episode; executing it again from `rl_core::episode_seed(seed, episode)` repeats that
/// episode's return `ret` (cart-pole), and its exact value is `value` (gridworlds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SavedPolicy {
    /// The experiment (`cartpole`, `gridworld`).
    pub experiment: String,
    /// The method's name in the run (`mrf-eps-0.1`, `smooth/cem`, ...).
    pub method: String,
    /// The trial (its global index).
    pub trial: usize,
    /// The trial's seed, `rl_core::episode_seed(run seed, trial)`.
    pub seed: u64,
    /// The episode that executed the policy (the trial's last).
    pub episode: usize,
    /// That episode's return.
    pub ret: f64,
    /// That policy's exact value, where the experiment computes one (gridworlds).
    pub value: Option<f64>,
    /// The policy.
    pub policy: LearnedPolicy,
    /// The run's config (`config.toml`): the plant or grid family the policy belongs to.
    pub config: String,
}

impl Persist for SavedPolicy {
    const KIND: &'static str = "mfp::experiment::SavedPolicy";
    const VERSION: u32 = 1;
}

impl SavedPolicy {
    /// The options of the run that saved it, read back from its config, for a policy of
    /// `experiment`. Errors: a policy of another experiment, a config that does not read back.
    pub fn options<T: serde::de::DeserializeOwned>(&self, experiment: &str) -> Result<T, CliError> {
        let bad = |reason: String| CliError::Invalid {
            name: "policy",
            reason,
        };
        if self.experiment != experiment {
            return Err(bad(format!(
                "a policy of `{}`, not of `{experiment}`",
                self.experiment
            )));
        }
        toml::from_str(&self.config).map_err(|e| bad(format!("its config does not read back: {e}")))
    }
}

/// Saves every trial's learned policy of `runs` as `out/models/<method>/<i>.mfpm`
/// ([`SavedPolicy`]), after removing what an earlier run left in `out/models`. `seed` is the
/// run's seed, `config` its config text. Returns the number of files written.
pub fn save_policies(
    out: &Path,
    experiment: &str,
    seed: u64,
    config: &str,
    runs: &[&MethodRun],
) -> Result<usize, CliError> {
    runs::clear_models(out)?;
    let dir = out.join(runs::MODELS_DIR);
    let mut written = 0;
    for run in runs {
        for (i, (policy, records)) in run.policies.iter().zip(&run.records).enumerate() {
            let (Some(policy), Some(last)) = (policy, records.last()) else {
                continue;
            };
            let saved = SavedPolicy {
                experiment: experiment.to_string(),
                method: run.name.clone(),
                trial: i,
                seed: rl_core::episode_seed(seed, i as u64),
                episode: last.episode,
                ret: last.ret,
                value: last.value,
                policy: policy.clone(),
                config: config.to_string(),
            };
            let path = dir.join(&run.name).join(format!("{i}.{}", runs::MODEL_EXT));
            runs::save_model(&path, &saved)?;
            written += 1;
        }
    }
    Ok(written)
}

/// A method's trials: every executed episode's record, the learning curve of the chosen
/// per-episode value, and the timings.
#[derive(Debug, Clone)]
pub struct MethodRun {
    /// The method's name in JSON and reports.
    pub name: String,
    /// Per trial, the records of its episodes in order.
    pub records: Vec<Vec<EpisodeRecord>>,
    /// Mean ± standard error over trials of the per-episode value.
    pub curve: LearningCurve,
    /// Per trial, the seconds it took when it was computed (perhaps by another invocation:
    /// an earlier run resumed, or a shard).
    pub trial_seconds: Vec<f64>,
    /// Per trial, the policy of its last episode ([`TrialUnit::policy`]).
    pub policies: Vec<Option<LearnedPolicy>>,
}

impl MethodRun {
    /// The method's run from its trials' units: the curve of `value` over the records.
    /// Errors: no trial, a trial with another number of episodes than `episodes`, a record
    /// without the value.
    pub fn from_units<V>(
        name: &str,
        units: Vec<TrialUnit>,
        episodes: usize,
        value: V,
    ) -> Result<MethodRun, CliError>
    where
        V: Fn(&EpisodeRecord) -> Option<f64>,
    {
        let mut series = Vec::with_capacity(units.len());
        for (t, u) in units.iter().enumerate() {
            if u.records.len() != episodes {
                return Err(
                    SearchError::len("episodes in a trial", episodes, u.records.len()).into(),
                );
            }
            let s: Option<Vec<f64>> = u.records.iter().map(&value).collect();
            series.push(s.ok_or_else(|| CliError::Invalid {
                name: "method",
                reason: format!("{name}: trial {t} has an episode without the curve's value"),
            })?);
        }
        let curve = LearningCurve::from_trials(&series)?;
        let mut records = Vec::with_capacity(units.len());
        let mut trial_seconds = Vec::with_capacity(units.len());
        let mut policies = Vec::with_capacity(units.len());
        for u in units {
            records.push(u.records);
            trial_seconds.push(u.seconds);
            policies.push(u.policy);
        }
        Ok(MethodRun {
            name: name.to_string(),
            curve,
            records,
            trial_seconds,
            policies,
        })
    }

    /// The seconds of all its trials together.
    pub fn seconds(&self) -> f64 {
        self.trial_seconds.iter().sum()
    }
}

/// A progress bar on stderr counting `total` episodes, drawn only when stderr is a terminal
/// (module docs).
pub fn progress_bar(label: &str, total: u64) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let style = ProgressStyle::with_template(
        "{prefix:>18} [{bar:32}] {pos}/{len} episodes {elapsed_precise} (eta {eta})",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar())
    .progress_chars("=> ");
    ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr())
        .with_style(style)
        .with_prefix(label.to_string())
}

/// Ticks the progress bar per episode and keeps the last executed policy.
struct LastPolicy<'a> {
    bar: &'a ProgressBar,
    last: Option<(usize, LearnedPolicy)>,
}

impl SearchObserver for LastPolicy<'_> {
    fn episode(&mut self, _record: &EpisodeRecord) {
        self.bar.inc(1);
    }

    fn executed(&mut self, episode: usize, policy: ExecutedPolicy<'_>) {
        self.last = Some((episode, policy.into()));
    }
}

/// The trials `trials` (global indices) of the method `name`, in parallel, each the unit
/// `<name>/<i>` of `ctx`: loaded when it is stored and the run resumes or merges, computed
/// otherwise as `trial(i, seed_i, observer)` with `seed_i = rl_core::episode_seed(seed, i)`
/// (module docs). Returns the units in trial order, or the error of the lowest-numbered
/// failing trial.
pub fn run_units<F>(
    ctx: &RunContext,
    name: &str,
    trials: Range<usize>,
    episodes: usize,
    seed: u64,
    trial: F,
) -> Result<Vec<TrialUnit>, CliError>
where
    F: Fn(usize, u64, &mut dyn SearchObserver) -> Result<Vec<EpisodeRecord>, SearchError> + Sync,
{
    let bar = progress_bar(name, trials.len().saturating_mul(episodes) as u64);
    let results: Vec<Result<TrialUnit, CliError>> = trials
        .into_par_iter()
        .map(|i| {
            let computed = AtomicBool::new(false);
            let unit = ctx.unit(&format!("{name}/{i}"), || {
                computed.store(true, Ordering::Relaxed);
                let start = Instant::now();
                let mut observer = LastPolicy {
                    bar: &bar,
                    last: None,
                };
                let records = trial(i, rl_core::episode_seed(seed, i as u64), &mut observer)?;
                // The policy of the last episode (none if the method reported none for it).
                let policy = observer
                    .last
                    .filter(|(k, _)| *k + 1 == records.len())
                    .map(|(_, p)| p);
                Ok(TrialUnit {
                    records,
                    seconds: start.elapsed().as_secs_f64(),
                    policy,
                })
            });
            if !computed.load(Ordering::Relaxed) {
                // Loaded: its episodes are no work of this invocation.
                bar.dec_length(episodes as u64);
            }
            unit
        })
        .collect();
    bar.finish_and_clear();
    results.into_iter().collect()
}

/// [`run_units`] then [`MethodRun::from_units`]: the method's run over the trials `trials`.
/// `value` picks the value of the learning curve from each record (the reward per step, the
/// regret). Errors: a failing trial (the lowest-numbered), a trial with the wrong number of
/// episodes, a record without the value.
#[allow(clippy::too_many_arguments)]
pub fn run_method<F, V>(
    ctx: &RunContext,
    name: &str,
    trials: Range<usize>,
    episodes: usize,
    seed: u64,
    value: V,
    trial: F,
) -> Result<MethodRun, CliError>
where
    F: Fn(usize, u64, &mut dyn SearchObserver) -> Result<Vec<EpisodeRecord>, SearchError> + Sync,
    V: Fn(&EpisodeRecord) -> Option<f64>,
{
    let units = run_units(ctx, name, trials, episodes, seed, trial)?;
    MethodRun::from_units(name, units, episodes, value)
}

/// The summaries of one method (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Mean over the last [`FINAL_EPISODES`] episodes (or all), ± stderr over trials.
    pub final_level: MeanStderr,
    /// Episodes averaged for the final level.
    pub final_episodes: usize,
    /// Mean over all episodes, ± stderr over trials.
    pub auc: MeanStderr,
    /// Episodes to reach each requested level.
    pub reach: Vec<ReachSummary>,
    /// `Σ discarded / Σ candidates`, when any candidate was drawn.
    pub discard_rate: Option<f64>,
    /// Mean acceptance rate over the episodes that report one.
    pub acceptance: Option<f64>,
    /// Episodes in which every candidate failed the Bellman-error test.
    pub kept_least_bad: usize,
    /// Each trial's mean over all episodes (the values behind `auc`).
    pub auc_per_trial: Vec<f64>,
    /// Each trial's mean over the last `final_episodes` (the values behind `final_level`).
    pub final_per_trial: Vec<f64>,
}

/// Summarises a run, with "episodes to reach" at each of `levels` (module docs): the trailing
/// mean at or above the level when `higher_is_better` (a reward), at or below it otherwise (a
/// regret).
pub fn summarise(
    run: &MethodRun,
    levels: &[f64],
    higher_is_better: bool,
) -> Result<Summary, CliError> {
    let episodes = run.curve.len();
    let final_episodes = FINAL_EPISODES.min(episodes);
    let window = REACH_WINDOW.min(episodes).max(1);
    let reach = if higher_is_better {
        levels
            .iter()
            .map(|&l| run.curve.episodes_to_reach(l, window))
            .collect::<Result<Vec<_>, _>>()?
    } else {
        // "At most l" is "the negated series at least −l".
        let negated: Vec<Vec<f64>> = run
            .curve
            .series()
            .iter()
            .map(|s| s.iter().map(|v| -v).collect())
            .collect();
        let curve = LearningCurve::from_trials(&negated)?;
        levels
            .iter()
            .map(|&l| {
                let mut r = curve.episodes_to_reach(-l, window)?;
                r.level = l;
                Ok(r)
            })
            .collect::<Result<Vec<_>, CliError>>()?
    };
    let all = || run.records.iter().flatten();
    let candidates: usize = all().map(|r| r.candidates).sum();
    let discarded: usize = all().map(|r| r.discarded).sum();
    let acc: Vec<f64> = all().filter_map(|r| r.acceptance).collect();
    let mean_of = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let series = run.curve.series();
    Ok(Summary {
        auc_per_trial: series.iter().map(|s| mean_of(s)).collect(),
        final_per_trial: series
            .iter()
            .map(|s| mean_of(&s[episodes - final_episodes..]))
            .collect(),
        final_level: run.curve.final_mean(final_episodes)?,
        final_episodes,
        auc: run.curve.auc()?,
        reach,
        discard_rate: (candidates > 0).then(|| discarded as f64 / candidates as f64),
        acceptance: (!acc.is_empty()).then(|| acc.iter().sum::<f64>() / acc.len() as f64),
        kept_least_bad: all().filter(|r| r.kept_least_bad).count(),
    })
}

/// `{"mean", "stderr", "n"}`.
pub fn ms_json(m: &MeanStderr) -> Value {
    json!({"mean": m.mean, "stderr": m.stderr, "n": m.n})
}

impl Summary {
    /// The summary as the JSON of `metrics.json`.
    pub fn to_json(&self) -> Value {
        let reach: Vec<Value> = self
            .reach
            .iter()
            .map(|r| {
                json!({
                    "level": r.level,
                    "window": r.window,
                    "episodes": ms_json(&r.reached),
                    "never": r.never,
                    "per_trial": r.per_trial,
                })
            })
            .collect();
        json!({
            "final": ms_json(&self.final_level),
            "final_episodes": self.final_episodes,
            "auc": ms_json(&self.auc),
            "episodes_to_reach": reach,
            "discard_rate": self.discard_rate,
            "acceptance": self.acceptance,
            "kept_least_bad": self.kept_least_bad,
        })
    }
}

/// The `"methods"` object of `--json`: per run `{"episodes", <key>, "stderr"}`, episodes
/// numbered from 1 (entry k is episode k).
pub fn curves_json(runs: &[MethodRun], key: &str) -> Value {
    let mut methods = Map::new();
    for r in runs {
        let episodes: Vec<usize> = r.curve.episodes.iter().map(|k| k + 1).collect();
        methods.insert(
            r.name.clone(),
            json!({"episodes": episodes, key: r.curve.mean, "stderr": r.curve.stderr}),
        );
    }
    Value::Object(methods)
}

/// Whether `a` beats `b`, by the rule of the module docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Comparison {
    /// `a − b`.
    pub diff: f64,
    /// `√(se_a² + se_b²)`.
    pub stderr: f64,
    /// `diff / stderr` (infinite when the standard error is 0 and the difference is not).
    pub z: f64,
    /// `+1`: `a` better, `−1`: `b` better, `0`: no clear difference.
    pub verdict: i8,
}

/// Compares two independent means; `higher_is_better` says which way is better (module docs).
pub fn compare(a: &MeanStderr, b: &MeanStderr, higher_is_better: bool) -> Comparison {
    verdict(a.mean - b.mean, a.stderr.hypot(b.stderr), higher_is_better)
}

/// Which per-trial statistic [`compare_trials`] compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Statistic {
    /// The mean over all episodes.
    Auc,
    /// The mean over the last episodes.
    Final,
}

/// Compares two methods' per-trial statistics, paired by trial (module docs); independent
/// means when the trial counts differ.
pub fn compare_trials(
    a: &Summary,
    b: &Summary,
    statistic: Statistic,
    higher_is_better: bool,
) -> Comparison {
    let (pa, pb, ma, mb) = match statistic {
        Statistic::Auc => (&a.auc_per_trial, &b.auc_per_trial, &a.auc, &b.auc),
        Statistic::Final => (
            &a.final_per_trial,
            &b.final_per_trial,
            &a.final_level,
            &b.final_level,
        ),
    };
    if pa.len() != pb.len() || pa.is_empty() {
        return compare(ma, mb, higher_is_better);
    }
    let d: Vec<f64> = pa.iter().zip(pb).map(|(x, y)| x - y).collect();
    let m = MeanStderr::of(&d);
    verdict(m.mean, m.stderr, higher_is_better)
}

fn verdict(diff: f64, stderr: f64, higher_is_better: bool) -> Comparison {
    let z = if stderr > 0.0 {
        diff / stderr
    } else if diff == 0.0 {
        0.0
    } else {
        diff.signum() * f64::INFINITY
    };
    let sign = if higher_is_better { 1.0 } else { -1.0 };
    let verdict = if sign * z > SIGNIFICANCE {
        1
    } else if sign * z < -SIGNIFICANCE {
        -1
    } else {
        0
    };
    Comparison {
        diff,
        stderr,
        z,
        verdict,
    }
}

/// The short summary printed without `--json`: per method its final level (under
/// `final_key`) and AUC with `digits` decimals and the seconds of its trials (a timing, for
/// the reader only), in the object `key`.
pub fn human_summary<'a>(
    experiment: &str,
    trials: usize,
    episodes: usize,
    key: &str,
    final_key: &str,
    digits: usize,
    runs: impl IntoIterator<Item = (&'a MethodRun, &'a Summary)>,
) -> Value {
    let mut methods = Map::new();
    for (r, s) in runs {
        let mut entry = Map::new();
        entry.insert(final_key.into(), json!(fmt_ms(&s.final_level, digits)));
        entry.insert("auc".into(), json!(fmt_ms(&s.auc, digits)));
        entry.insert(
            "trial_seconds".into(),
            json!((r.seconds() * 10.0).round() / 10.0),
        );
        methods.insert(r.name.clone(), Value::Object(entry));
    }
    json!({
        "experiment": experiment,
        "trials": trials,
        "episodes": episodes,
        key: Value::Object(methods),
    })
}

/// `timings.json`'s object (module docs): the invocation's wall seconds, the units it
/// computed and loaded, and per method the seconds of each trial.
pub fn timings_json(ctx: &RunContext, wall_seconds: f64, runs: &[&MethodRun]) -> Value {
    let methods: Map<String, Value> = runs
        .iter()
        .map(|r| {
            (
                r.name.clone(),
                json!({"seconds": r.seconds(), "trial_seconds": r.trial_seconds}),
            )
        })
        .collect();
    json!({
        "command": command_line(),
        "wall_seconds": wall_seconds,
        "computed": ctx.computed(),
        "loaded": ctx.loaded(),
        "methods": methods,
    })
}

/// `mean ± stderr` with `d` decimals.
pub fn fmt_ms(m: &MeanStderr, d: usize) -> String {
    format!("{:.d$} ± {:.d$}", m.mean, m.stderr)
}

/// "Episodes to reach": `mean ± stderr (never k/n)`, `mean (one trial; never k/n)`, or
/// `never (n/n)`.
pub fn fmt_reach(r: &ReachSummary) -> String {
    let n = r.per_trial.len();
    if r.reached.n == 0 {
        format!("never ({n}/{n})")
    } else if r.reached.n == 1 {
        // One trial has no standard error: say so rather than print ± 0.
        format!("{:.1} (one trial; never {}/{n})", r.reached.mean, r.never)
    } else if r.never == 0 {
        fmt_ms(&r.reached, 1)
    } else {
        format!("{} (never {}/{n})", fmt_ms(&r.reached, 1), r.never)
    }
}

/// A Markdown table.
pub fn markdown_table(headers: &[&str], rows: &[Vec<String>]) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "| {} |", headers.join(" | "));
    let _ = writeln!(
        out,
        "|{}|",
        headers.iter().map(|_| "---").collect::<Vec<_>>().join("|")
    );
    for row in rows {
        let _ = writeln!(out, "| {} |", row.join(" | "));
    }
    out
}

/// The command line of this process, shell-quoted where needed, for the reports.
pub fn command_line() -> String {
    std::env::args()
        .enumerate()
        .map(|(i, a)| {
            let a = if i == 0 {
                Path::new(&a)
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or(a)
            } else {
                a
            };
            if !a.is_empty()
                && a.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_./=,:+".contains(c))
            {
                a
            } else {
                format!("'{}'", a.replace('\'', r"'\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The versions that identify the code: the `mfp` crate's version (shared by the workspace),
/// the minimum Rust version it builds with, the compiler that built this binary and the git
/// commit it was built from (`unknown` outside a checkout; build.rs).
pub fn versions() -> Value {
    json!({
        "mfp": env!("CARGO_PKG_VERSION"),
        "rust_version": env!("CARGO_PKG_RUST_VERSION"),
        "rustc": env!("MFP_RUSTC_VERSION"),
        "commit": env!("MFP_GIT_COMMIT"),
    })
}

/// The report's "Timings" section: this invocation's wall seconds, the units it computed and
/// loaded, and per method the seconds of its trials (summed over trials, as each was computed,
/// perhaps by an earlier invocation or another shard).
pub fn timings_section(ctx: &RunContext, wall_seconds: f64, runs: &[MethodRun]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "\n## Timings\n\nThis invocation: {wall_seconds:.1} s of wall time; {} trials computed, \
         {} loaded from the run folder (`timings.json` has every trial's seconds).\n",
        ctx.computed(),
        ctx.loaded()
    );
    let rows: Vec<Vec<String>> = runs
        .iter()
        .map(|r| {
            vec![
                format!("`{}`", r.name),
                format!("{:.1}", r.seconds()),
                format!("{:.2}", r.seconds() / r.trial_seconds.len().max(1) as f64),
            ]
        })
        .collect();
    out.push_str(&markdown_table(
        &["method", "trial seconds (sum)", "per trial"],
        &rows,
    ));
    out
}

/// The entries of a `parameters.toml` section as a JSON object (the `"parameters"` of
/// `metrics.json`).
pub fn toml_entries_json(entries: &[(&str, TomlValue)]) -> Value {
    let mut m = Map::new();
    for (k, t) in entries {
        let j = match t {
            TomlValue::Int(i) => json!(i),
            TomlValue::Float(f) => json!(f),
            TomlValue::Str(s) => json!(s),
            TomlValue::Bool(b) => json!(b),
            TomlValue::Floats(f) => json!(f),
            TomlValue::Strs(s) => json!(s),
        };
        m.insert((*k).to_string(), j);
    }
    Value::Object(m)
}

/// A value of `config.toml`.
#[derive(Debug, Clone, PartialEq)]
pub enum TomlValue {
    /// An integer.
    Int(u64),
    /// A float (written with enough digits to read back exactly).
    Float(f64),
    /// A string.
    Str(String),
    /// A boolean.
    Bool(bool),
    /// An array of floats.
    Floats(Vec<f64>),
    /// An array of strings.
    Strs(Vec<String>),
}

fn toml_float(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.into()
    } else {
        // `{:?}` is the shortest representation that reads back exactly, with a `.0` on
        // integral values (TOML needs it to read a float).
        format!("{v:?}")
    }
}

fn toml_str(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            c if c.is_control() => {
                let _ = write!(out, "\\u{:04X}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

impl TomlValue {
    fn render(&self) -> String {
        match self {
            TomlValue::Int(v) => v.to_string(),
            TomlValue::Float(v) => toml_float(*v),
            TomlValue::Str(s) => toml_str(s),
            TomlValue::Bool(b) => b.to_string(),
            TomlValue::Floats(v) => format!(
                "[{}]",
                v.iter()
                    .map(|x| toml_float(*x))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            TomlValue::Strs(v) => format!(
                "[{}]",
                v.iter().map(|s| toml_str(s)).collect::<Vec<_>>().join(", ")
            ),
        }
    }
}

/// A TOML document of `[section]` tables of `key = value` lines (keys quoted where they are
/// not bare words).
pub fn toml_document(header: &str, sections: &[(&str, Vec<(&str, TomlValue)>)]) -> String {
    let mut out = String::new();
    for line in header.lines() {
        let _ = writeln!(out, "# {line}");
    }
    for (name, entries) in sections {
        let _ = writeln!(out, "\n[{name}]");
        for (k, v) in entries {
            // A bare key may hold only letters, digits, `-` and `_` (`mrf-eps-0.1` would be a
            // dotted key, i.e. a nested table).
            let key = if !k.is_empty()
                && k.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
            {
                k.to_string()
            } else {
                toml_str(k)
            };
            let _ = writeln!(out, "{key} = {}", v.render());
        }
    }
    out
}

/// Writes a JSON value, pretty-printed, atomically.
pub fn write_json(path: &Path, value: &Value) -> Result<(), CliError> {
    let text = serde_json::to_string_pretty(value).unwrap_or_default();
    write_atomic(path, format!("{text}\n").as_bytes())
}

/// Checks the shared counts of an experiment: `trials ≥ 1`, `episodes ≥ 1`.
pub fn check_counts(trials: usize, episodes: usize) -> Result<(), CliError> {
    if trials == 0 {
        return Err(CliError::Invalid {
            name: "--trials",
            reason: "must be at least 1".into(),
        });
    }
    if episodes == 0 {
        return Err(CliError::Invalid {
            name: "--episodes",
            reason: "must be at least 1".into(),
        });
    }
    Ok(())
}

/// Checks the ε values: at least one, each finite and `> 0`, no repeats.
pub fn check_eps(eps: &[f64]) -> Result<(), CliError> {
    if eps.is_empty() {
        return Err(CliError::Invalid {
            name: "--eps",
            reason: "give at least one value".into(),
        });
    }
    for (i, &e) in eps.iter().enumerate() {
        if !(e.is_finite() && e > 0.0) {
            return Err(CliError::Invalid {
                name: "--eps",
                reason: format!("{e} is not a finite number > 0"),
            });
        }
        if eps[..i].contains(&e) {
            return Err(CliError::Invalid {
                name: "--eps",
                reason: format!("{e} is given twice"),
            });
        }
    }
    Ok(())
}

/// The name of Algorithm 1 at threshold `eps`: `mrf-eps-<ε>` with ε in its shortest decimal
/// form (`mrf-eps-0.1`).
pub fn mrf_name(eps: f64) -> String {
    format!("mrf-eps-{eps}")
}

/// One MRF method in a report: its ε, name and summary.
#[derive(Debug, Clone, Copy)]
pub struct MrfEntry<'a> {
    /// The Bellman-error threshold ε.
    pub eps: f64,
    /// The method's name (`mrf-eps-<ε>`).
    pub name: &'a str,
    /// Its summary.
    pub summary: &'a Summary,
}

fn verdict_word(c: &Comparison, better: &str, worse: &str) -> String {
    match c.verdict {
        1 => better.to_string(),
        -1 => worse.to_string(),
        _ => "made no clear difference".to_string(),
    }
}

/// A comparison as `+d ± se, z s.e.` with `d` decimals.
pub fn fmt_diff(c: &Comparison, d: usize) -> String {
    let z = if c.z.is_finite() {
        format!("{:.1}", c.z)
    } else if c.z < 0.0 {
        "−∞".to_string()
    } else {
        "∞".to_string()
    };
    format!("{:+.d$} ± {:.d$}, {z} s.e.", c.diff, c.stderr)
}

/// The report's answer to "did the MRF prior help?": every ε against the λ = 0 baseline on
/// the AUC and the final level (differences `mrf − baseline` ± standard error, paired by
/// trial, verdicts by [`compare_trials`]), then a sentence for the best ε by AUC.
/// `higher_is_better` is true for a reward, false for a regret; `what` names the curve's value.
pub fn prior_section(
    mrf: &[MrfEntry<'_>],
    baseline: (&str, &Summary),
    higher_is_better: bool,
    what: &str,
) -> String {
    let mut out = String::new();
    let (bname, base) = baseline;
    if mrf.is_empty() {
        let _ = writeln!(
            out,
            "No MRF method was run, so the prior cannot be assessed."
        );
        return out;
    }
    let versus = |m: &MrfEntry<'_>| {
        (
            compare_trials(m.summary, base, Statistic::Auc, higher_is_better),
            compare_trials(m.summary, base, Statistic::Final, higher_is_better),
        )
    };
    let rows: Vec<Vec<String>> = mrf
        .iter()
        .map(|m| {
            let (auc, fin) = versus(m);
            vec![
                m.name.to_string(),
                fmt_diff(&auc, 3),
                verdict_word(&auc, "helped", "hurt"),
                fmt_diff(&fin, 3),
                verdict_word(&fin, "helped", "hurt"),
            ]
        })
        .collect();
    let _ = writeln!(
        out,
        "Differences `method − {bname}` of the mean {what} ({} is better), ± the standard \
         error of the per-trial differences (trial i of both methods has the same seed); a \
         difference counts when it exceeds {SIGNIFICANCE} standard errors.\n",
        if higher_is_better { "higher" } else { "lower" },
    );
    out.push_str(&markdown_table(
        &[
            "method",
            "Δ AUC",
            "AUC verdict",
            "Δ final level",
            "final verdict",
        ],
        &rows,
    ));
    let sign = if higher_is_better { 1.0 } else { -1.0 };
    let best = mrf
        .iter()
        .max_by(|a, b| (sign * a.summary.auc.mean).total_cmp(&(sign * b.summary.auc.mean)));
    if let Some(best) = best {
        let (auc, fin) = versus(best);
        let caveat = if mrf.len() > 1 {
            format!(
                " (The best of {} ε values is picked after the fact, which flatters it; the \
                 table gives every ε.)",
                mrf.len()
            )
        } else {
            String::new()
        };
        let _ = writeln!(
            out,
            "\nThe best ε by AUC is {} ({}): against {bname} the prior {} on the area under \
             the curve (Δ = {}) and {} on the final level (Δ = {}).{caveat}",
            best.eps,
            best.name,
            verdict_word(&auc, "helped", "hurt"),
            fmt_diff(&auc, 3),
            verdict_word(&fin, "helped", "hurt"),
            fmt_diff(&fin, 3),
        );
    }
    out
}

/// How the AUC of the MRF methods orders with ε, for the paper's claim that the smaller ε,
/// the faster (§5.1): each step compares one ε with the next larger one, paired by trial
/// ([`compare_trials`]); "better" means the smaller ε is faster, as claimed.
#[derive(Debug, Clone, PartialEq)]
pub struct EpsOrdering {
    /// `ε = e: AUC m ± s` in increasing ε, joined by `; `.
    pub listing: String,
    /// The steps between neighbouring ε values.
    pub steps: usize,
    /// Steps that are a clear difference in the claimed direction.
    pub clear: usize,
    /// Steps that are a clear difference against it.
    pub against: usize,
    /// Whether every step goes the claimed way (ties allowed).
    pub monotone: bool,
}

impl EpsOrdering {
    /// The claim's verdict by the rule of the module docs: reproduced when the order agrees and
    /// every step is a clear difference, not reproduced when a step goes clearly the other
    /// way, inconclusive otherwise.
    pub fn verdict(&self) -> Verdict {
        if self.monotone && self.clear == self.steps {
            Verdict::Reproduced
        } else if self.against > 0 {
            Verdict::NotReproduced
        } else {
            Verdict::Inconclusive
        }
    }
}

/// The ordering of the MRF methods' AUC in ε ([`EpsOrdering`]); `None` with fewer than two
/// ε values.
pub fn eps_ordering(mrf: &[MrfEntry<'_>], higher_is_better: bool) -> Option<EpsOrdering> {
    if mrf.len() < 2 {
        return None;
    }
    let mut sorted: Vec<MrfEntry<'_>> = mrf.to_vec();
    sorted.sort_by(|a, b| a.eps.total_cmp(&b.eps));
    let listing: Vec<String> = sorted
        .iter()
        .map(|m| format!("ε = {}: AUC {}", m.eps, fmt_ms(&m.summary.auc, 3)))
        .collect();
    let steps: Vec<Comparison> = sorted
        .windows(2)
        .map(|w| compare_trials(w[0].summary, w[1].summary, Statistic::Auc, higher_is_better))
        .collect();
    let sign = if higher_is_better { 1.0 } else { -1.0 };
    Some(EpsOrdering {
        listing: listing.join("; "),
        steps: steps.len(),
        clear: steps.iter().filter(|c| c.verdict == 1).count(),
        against: steps.iter().filter(|c| c.verdict == -1).count(),
        monotone: steps.iter().all(|c| sign * c.diff >= 0.0),
    })
}

/// The report's check of the paper's claim that the smaller ε, the faster: the MRF methods in
/// increasing ε with their AUCs, whether the AUC is monotone in the claimed direction, and
/// whether each step between neighbouring ε values is a clear difference ([`eps_ordering`]).
pub fn eps_claim_section(mrf: &[MrfEntry<'_>], higher_is_better: bool) -> String {
    let mut out = String::new();
    let Some(o) = eps_ordering(mrf, higher_is_better) else {
        let _ = writeln!(
            out,
            "The claim needs at least two ε values; this run has {}.",
            mrf.len()
        );
        return out;
    };
    let _ = writeln!(
        out,
        "Learning speed is measured by the AUC (the mean of the curve over the budget; {}). \
         In increasing ε: {}.",
        if higher_is_better {
            "higher is faster"
        } else {
            "lower is faster"
        },
        o.listing
    );
    let (n, clear, against) = (o.steps, o.clear, o.against);
    let verdict = if o.monotone && clear == n {
        "The measured ordering agrees with the claim, and every step between neighbouring ε \
         values is a clear difference."
            .to_string()
    } else if o.monotone && clear == 0 {
        "No step between neighbouring ε values is a clear difference: the measurements neither \
         support nor contradict the claim."
            .to_string()
    } else if o.monotone {
        format!(
            "The measured ordering agrees with the claim, but only {clear} of the {n} steps \
             between neighbouring ε values are clear differences; the rest are within noise."
        )
    } else if against > 0 {
        format!(
            "The measured ordering contradicts the claim: {against} of the {n} steps between \
             neighbouring ε values go clearly the other way."
        )
    } else {
        "The measured ordering does not follow the claim, but none of the steps between \
         neighbouring ε values that break it is a clear difference."
            .to_string()
    };
    let _ = writeln!(out, "{verdict}");
    out
}

/// The MRF method with the best AUC (the highest when `higher_is_better`, else the lowest).
pub fn best_by_auc<'a>(mrf: &[MrfEntry<'a>], higher_is_better: bool) -> Option<MrfEntry<'a>> {
    let sign = if higher_is_better { 1.0 } else { -1.0 };
    mrf.iter()
        .max_by(|a, b| (sign * a.summary.auc.mean).total_cmp(&(sign * b.summary.auc.mean)))
        .copied()
}

/// A mean against a fixed level, by the rule of the module docs (the level has no error).
pub fn compare_level(m: &MeanStderr, level: f64, higher_is_better: bool) -> Comparison {
    verdict(m.mean - level, m.stderr, higher_is_better)
}

/// The verdict of a claim that "`a` is better than `b`" from their comparison: reproduced when
/// `a` is clearly better, not reproduced when clearly worse, inconclusive within noise.
pub fn verdict_of(c: &Comparison) -> Verdict {
    match c.verdict {
        1 => Verdict::Reproduced,
        -1 => Verdict::NotReproduced,
        _ => Verdict::Inconclusive,
    }
}

/// The report's "Paper claims" table: source, claim, our measurement, verdict.
pub fn claims_section(claims: &[Claim]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Every verdict is computed from this run's numbers: a difference counts when it \
         exceeds {SIGNIFICANCE} standard errors (paired by trial where both sides have the same \
         trials); within that, the claim is inconclusive.\n"
    );
    let cell = |s: &str| s.replace('|', "\\|").replace('\n', " ");
    let rows: Vec<Vec<String>> = claims
        .iter()
        .map(|c| {
            vec![
                cell(&c.source),
                cell(&c.claim),
                cell(&c.measured),
                format!("**{}**", c.verdict),
            ]
        })
        .collect();
    out.push_str(&markdown_table(
        &["source", "paper claim", "our measurement", "verdict"],
        &rows,
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(mean: f64, stderr: f64) -> MeanStderr {
        MeanStderr {
            mean,
            stderr,
            n: 10,
        }
    }

    #[test]
    fn comparisons_follow_the_two_standard_error_rule() {
        // 0.5 − 0.3 = 0.2 with se √(0.06² + 0.08²) = 0.1: z = 2, not beyond 2.
        let c = compare(&ms(0.5, 0.06), &ms(0.3, 0.08), true);
        assert!((c.diff - 0.2).abs() < 1e-12 && (c.stderr - 0.1).abs() < 1e-12);
        assert_eq!(c.verdict, 0);
        assert_eq!(compare(&ms(0.51, 0.06), &ms(0.3, 0.08), true).verdict, 1);
        assert_eq!(compare(&ms(0.51, 0.06), &ms(0.3, 0.08), false).verdict, -1);
        assert_eq!(compare(&ms(0.1, 0.0), &ms(0.1, 0.0), true).verdict, 0);
        let c = compare(&ms(0.2, 0.0), &ms(0.1, 0.0), true);
        assert_eq!((c.z, c.verdict), (f64::INFINITY, 1));
    }

    #[test]
    fn toml_reads_back() {
        let doc = toml_document(
            "made by a test\nsecond line",
            &[(
                "run",
                vec![
                    ("trials", TomlValue::Int(10)),
                    ("eps", TomlValue::Floats(vec![0.05, 0.1, 1.0])),
                    ("name", TomlValue::Str("a \"b\"\\c".into())),
                    ("full", TomlValue::Bool(false)),
                    (
                        "methods",
                        TomlValue::Strs(vec!["cem".into(), "power".into()]),
                    ),
                    ("bound", TomlValue::Float(60.0)),
                    (
                        "mrf-eps-0.05",
                        TomlValue::Str("MrfSearchParams { eps: 0.05 }".into()),
                    ),
                ],
            )],
        );
        let v: Value = serde_json::to_value(toml::from_str::<toml::Table>(&doc).unwrap()).unwrap();
        assert_eq!(v["run"]["trials"], 10);
        assert_eq!(v["run"]["eps"], json!([0.05, 0.1, 1.0]));
        assert_eq!(v["run"]["name"], "a \"b\"\\c");
        assert_eq!(v["run"]["full"], false);
        assert_eq!(v["run"]["methods"], json!(["cem", "power"]));
        assert_eq!(v["run"]["bound"], 60.0);
        assert_eq!(v["run"]["mrf-eps-0.05"], "MrfSearchParams { eps: 0.05 }");
    }

    #[test]
    fn eps_and_counts_are_checked() {
        assert!(check_eps(&[0.05, 0.1]).is_ok());
        for bad in [&[][..], &[-0.1], &[0.0], &[f64::NAN], &[0.1, 0.1]] {
            assert!(check_eps(bad).is_err(), "{bad:?}");
        }
        assert!(check_counts(0, 5).is_err());
        assert!(check_counts(2, 0).is_err());
        assert!(check_counts(1, 1).is_ok());
        assert_eq!(mrf_name(0.1), "mrf-eps-0.1");
        assert_eq!(mrf_name(0.05), "mrf-eps-0.05");
    }

    #[test]
    fn runs_summarise_their_records() {
        // Two trials of four episodes with known rewards per step and diagnostics.
        let trial = |t: usize, _seed: u64, obs: &mut dyn SearchObserver| {
            let mut out = Vec::new();
            for k in 0..4 {
                // horizon 10: reward per step = ret / 10.
                let mut r = EpisodeRecord::new(k, (t + k) as f64, 10, 10, false);
                r.candidates = 2;
                r.discarded = usize::from(k == 0);
                r.acceptance = Some(0.25 * k as f64);
                obs.episode(&r);
                out.push(r);
            }
            Ok(out)
        };
        let ctx = RunContext::ephemeral();
        let run = run_method(&ctx, "toy", 0..2, 4, 7, |r| Some(r.reward_per_step), trial).unwrap();
        // Trial 0: 0, .1, .2, .3; trial 1: .1, .2, .3, .4.
        assert_eq!(run.curve.len(), 4);
        assert!((run.curve.mean[0] - 0.05).abs() < 1e-12);
        let s = summarise(&run, &[0.25], true).unwrap();
        assert_eq!(s.final_episodes, 4);
        // Per-trial means 0.15 and 0.25.
        assert!((s.auc.mean - 0.2).abs() < 1e-12);
        assert!((s.auc.stderr - 0.05).abs() < 1e-12);
        assert_eq!(s.discard_rate, Some(2.0 / 16.0));
        assert!((s.acceptance.unwrap() - 0.375).abs() < 1e-12);
        // Window 4 (the whole run): trial 0's mean 0.15 never reaches 0.25, trial 1's does at 4.
        assert_eq!(s.reach[0].per_trial, vec![None, Some(4)]);
        assert_eq!(fmt_reach(&s.reach[0]), "4.0 (one trial; never 1/2)");
        // As a regret (lower is better): trial 0 is at most 0.16 at episode 4 (window 4,
        // mean 0.15), trial 1's mean 0.25 is not.
        let s = summarise(&run, &[0.16], false).unwrap();
        assert_eq!(s.reach[0].per_trial, vec![Some(4), None]);
        assert_eq!(s.reach[0].level, 0.16);
        let j = curves_json(&[run], "mean_reward_per_step");
        assert_eq!(j["toy"]["episodes"], json!([1, 2, 3, 4]));
        assert_eq!(j["toy"]["stderr"].as_array().unwrap().len(), 4);
    }

    #[test]
    fn trials_keep_the_seed_of_their_global_index() {
        // A trial's only record carries its seed in `ret`: a slice of the trials meets the
        // same seeds as the whole run, so shards merge into the unsharded run.
        let trial = |_: usize, seed: u64, _: &mut dyn SearchObserver| {
            Ok(vec![EpisodeRecord::new(0, seed as f64, 1, 1, false)])
        };
        let ctx = RunContext::ephemeral();
        let seeds =
            |u: Vec<TrialUnit>| -> Vec<f64> { u.iter().map(|u| u.records[0].ret).collect() };
        let all = seeds(run_units(&ctx, "toy", 0..5, 1, 9, trial).unwrap());
        let part = seeds(run_units(&ctx, "toy", 2..4, 1, 9, trial).unwrap());
        assert_eq!(part, all[2..4]);
        let want: Vec<f64> = (0..5).map(|i| rl_core::episode_seed(9, i) as f64).collect();
        assert_eq!(all, want);
        assert_eq!(ctx.computed(), 7);
    }

    /// A summary whose AUC and final level have the given per-trial values.
    fn summary(auc: &[f64], final_level: &[f64]) -> Summary {
        Summary {
            final_level: MeanStderr::of(final_level),
            final_episodes: 20,
            auc: MeanStderr::of(auc),
            reach: Vec::new(),
            discard_rate: None,
            acceptance: None,
            kept_least_bad: 0,
            auc_per_trial: auc.to_vec(),
            final_per_trial: final_level.to_vec(),
        }
    }

    /// The table row of `name`.
    fn row<'a>(text: &'a str, name: &str) -> &'a str {
        let start = format!("| {name} |");
        text.lines()
            .find(|l| l.starts_with(&start))
            .unwrap_or_else(|| panic!("no row {name} in {text}"))
    }

    #[test]
    fn comparisons_are_paired_by_trial() {
        // b is a everywhere plus 0.1: the independent means are within noise (se ≈ 0.58 each),
        // the paired differences are exactly −0.1 with no spread.
        let a = summary(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]);
        let b = summary(&[1.1, 2.1, 3.1], &[1.1, 2.1, 3.1]);
        assert_eq!(compare(&a.auc, &b.auc, true).verdict, 0);
        let c = compare_trials(&a, &b, Statistic::Auc, true);
        assert!((c.diff + 0.1).abs() < 1e-12 && c.stderr < 1e-12);
        assert_eq!(c.verdict, -1);
        assert_eq!(compare_trials(&a, &b, Statistic::Final, false).verdict, 1);
        // Different trial counts: independent means.
        let short = summary(&[1.1, 2.1], &[1.1, 2.1]);
        let c = compare_trials(&a, &short, Statistic::Auc, true);
        assert_eq!(c, compare(&a.auc, &short.auc, true));
    }

    #[test]
    fn report_sections_are_phrased_from_the_numbers() {
        let base = summary(&[0.28, 0.30, 0.32], &[0.38, 0.40, 0.42]);
        // Paired differences: 0.21, 0.20, 0.19 (mean 0.2, s.e. 0.01/√3 ≈ 0.006): clear.
        let good = summary(&[0.49, 0.50, 0.51], &[0.59, 0.60, 0.61]);
        // 0.02, 0.03, −0.02 (mean 0.01, s.e. ≈ 0.015): within noise.
        let same = summary(&[0.30, 0.33, 0.30], &[0.40, 0.43, 0.40]);
        let mrf = [
            MrfEntry {
                eps: 0.05,
                name: "mrf-eps-0.05",
                summary: &good,
            },
            MrfEntry {
                eps: 0.1,
                name: "mrf-eps-0.1",
                summary: &same,
            },
        ];
        let text = prior_section(&mrf, ("values-only", &base), true, "reward per step");
        let r = row(&text, "mrf-eps-0.05");
        assert!(
            r.starts_with("| mrf-eps-0.05 | +0.200 ± 0.006, 34.6 s.e. | helped |"),
            "{r}"
        );
        assert!(r.ends_with("| helped |"), "{r}");
        let r = row(&text, "mrf-eps-0.1");
        assert!(r.starts_with("| mrf-eps-0.1 | +0.010 ± 0.015, 0.7 s.e. | made no clear"));
        assert!(text.contains(
            "The best ε by AUC is 0.05 (mrf-eps-0.05): against values-only the prior helped"
        ));
        // For a regret the same numbers mean the prior hurt, and the best ε is the other one.
        let text = prior_section(&mrf, ("values-only", &base), false, "regret");
        assert!(row(&text, "mrf-eps-0.05").contains("| hurt |"));
        assert!(text.contains("The best ε by AUC is 0.1 (mrf-eps-0.1)"));

        let claim = eps_claim_section(&mrf, true);
        assert!(claim.contains("ε = 0.05: AUC 0.500 ± 0.006; ε = 0.1: AUC 0.310 ± 0.010"));
        assert!(
            claim.contains("agrees with the claim, and every step"),
            "{claim}"
        );
        let claim = eps_claim_section(&mrf, false);
        assert!(
            claim.contains("contradicts the claim: 1 of the 1 steps"),
            "{claim}"
        );
        let close = [
            MrfEntry {
                eps: 0.2,
                name: "mrf-eps-0.2",
                summary: &base,
            },
            mrf[1],
        ];
        // ε = 0.1 → 0.31 and ε = 0.2 → 0.30: in the claimed order for a reward, within noise.
        assert!(eps_claim_section(&close, true).contains("neither support nor contradict"));
        assert!(eps_claim_section(&close, false).contains("does not follow the claim, but none"));
        assert!(eps_claim_section(&mrf[..1], true).contains("at least two ε values"));
        assert!(prior_section(&[], ("values-only", &base), true, "x").contains("No MRF method"));
    }

    #[test]
    fn a_record_without_the_value_is_an_error() {
        let trial = |_: usize, _: u64, _: &mut dyn SearchObserver| {
            Ok(vec![EpisodeRecord::new(0, 1.0, 1, 1, false)])
        };
        let ctx = RunContext::ephemeral();
        assert!(run_method(&ctx, "toy", 0..1, 1, 0, |r| r.regret, trial).is_err());
        assert!(run_method(&ctx, "toy", 0..1, 2, 0, |r| Some(r.ret), trial).is_err());
    }
}
