//! `mfp reproduce`: every experiment of the paper into one folder, and `report.md` — the
//! paper's claims next to our measurements, with the figures inline, the configs, seeds,
//! versions and timings. Also `mfp config` (an experiment's default config) and `mfp merge`
//! (the parts of a sharded run into one).
//!
//! # Presets
//! - `--quick` (the default, the README's main command): the same code and the same protocols
//!   as `--full`, with fewer trials ([`ReproduceConfig::quick`]), sized to finish within 15
//!   minutes on 2 cores.
//! - `--full`: the paper's scale, 50 trials per experiment ([`ReproduceConfig::full`]).
//!
//! `--config FILE` lays a TOML file over the preset: `experiments = [...]` picks the
//! experiments, and the sections `[gridworld]`, `[gridworld-irl]`, `[cartpole]` and `[grasp]`
//! hold each experiment's keys (those of `mfp config EXPERIMENT`). `mfp config reproduce`
//! prints the quick preset, `--full` the full one. Unknown keys are errors naming the key.
//!
//! # Folder
//! `DIR/report.md`, `DIR/reproduce.json` (the outcome of every experiment, their claims and
//! timings), `DIR/config.toml` (the effective config, readable back with `--config`), and one
//! subfolder per experiment with that experiment's own `metrics.json`, figures, `config.toml`,
//! `report.md` and stored trials. `--resume` resumes every experiment; `--shard I/N` runs slice
//! `I` of every experiment's trials, and `mfp merge --out DIR PART...` merges such parts
//! experiment by experiment and writes the report ([`crate::runs`]).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};

use crate::cartpole::CartpoleOptions;
use crate::commands::{CliError, write_atomic};
use crate::experiment::{markdown_table, versions};
use crate::grasp_experiment::GraspOptions;
use crate::gridworld::GridworldOptions;
use crate::runs::{self, Outcome, RunArgs, Verdict};

/// An experiment of `mfp reproduce`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExperimentName {
    /// Algorithm 1 on the gridworld families (`mfp gridworld`).
    Gridworld,
    /// AL-MRF against MaxEnt IRL on the gridworlds (`mfp gridworld --irl`).
    GridworldIrl,
    /// The cart-pole swing-up, Figure 1 (`mfp cartpole`).
    Cartpole,
    /// Grasping handles, Figure 2 and Table 2 (`mfp grasp`).
    Grasp,
}

impl ExperimentName {
    /// Every experiment, in the report's order (the paper's: forward RL, then apprenticeship).
    pub const ALL: [ExperimentName; 4] = [
        ExperimentName::Gridworld,
        ExperimentName::Cartpole,
        ExperimentName::GridworldIrl,
        ExperimentName::Grasp,
    ];

    /// The name in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ExperimentName::Gridworld => "gridworld",
            ExperimentName::GridworldIrl => "gridworld-irl",
            ExperimentName::Cartpole => "cartpole",
            ExperimentName::Grasp => "grasp",
        }
    }

    /// The report's heading.
    fn title(self) -> &'static str {
        match self {
            ExperimentName::Gridworld => "Gridworlds: Algorithm 1 with the MRF prior (§5.1)",
            ExperimentName::GridworldIrl => {
                "Gridworlds: AL-MRF against MaxEnt IRL from demonstrations (§5.2)"
            }
            ExperimentName::Cartpole => "Cart-pole swing-up with friction: Figure 1 (§5.1)",
            ExperimentName::Grasp => {
                "Grasping handles of unseen objects: Figure 2 and Table 2 (§5.2)"
            }
        }
    }

    fn from_manifest(name: &str) -> Option<ExperimentName> {
        ExperimentName::ALL.into_iter().find(|e| e.name() == name)
    }
}

/// What `mfp config` prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ConfigName {
    /// `mfp gridworld`.
    Gridworld,
    /// `mfp gridworld --irl`.
    GridworldIrl,
    /// `mfp cartpole`.
    Cartpole,
    /// `mfp grasp`.
    Grasp,
    /// `mfp reproduce` (the quick preset; `--full` the full one).
    Reproduce,
}

impl ConfigName {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ConfigName::Gridworld => "gridworld",
            ConfigName::GridworldIrl => "gridworld-irl",
            ConfigName::Cartpole => "cartpole",
            ConfigName::Grasp => "grasp",
            ConfigName::Reproduce => "reproduce",
        }
    }
}

/// The config of `mfp reproduce`: which experiments, and each one's options.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct ReproduceConfig {
    /// The experiments to run, in the report's order.
    pub experiments: Vec<ExperimentName>,
    /// `mfp gridworld`'s options.
    pub gridworld: GridworldOptions,
    /// `mfp gridworld --irl`'s options.
    pub gridworld_irl: GridworldOptions,
    /// `mfp cartpole`'s options.
    pub cartpole: CartpoleOptions,
    /// `mfp grasp`'s options.
    pub grasp: GraspOptions,
}

/// Trials of `--full` (the paper's).
pub const FULL_TRIALS: usize = 50;
/// Trials of `--quick`: the experiments' own defaults.
pub const QUICK_TRIALS: usize = 10;
/// Camera-noise seeds per test view of the grasp experiment with `--quick` (its default):
/// 5 objects × 8 views × 2 = 80 test clouds per method.
pub const QUICK_GRASP_SEEDS: usize = 2;
/// The same with `--full`: 400 test clouds per method.
pub const FULL_GRASP_SEEDS: usize = 10;

impl ReproduceConfig {
    /// `--quick`: every experiment with fewer trials (module docs).
    pub fn quick() -> ReproduceConfig {
        ReproduceConfig {
            experiments: ExperimentName::ALL.to_vec(),
            gridworld: GridworldOptions {
                trials: Some(QUICK_TRIALS),
                ..GridworldOptions::default()
            },
            gridworld_irl: GridworldOptions {
                irl: true,
                trials: Some(QUICK_TRIALS),
                ..GridworldOptions::default()
            },
            cartpole: CartpoleOptions {
                trials: Some(QUICK_TRIALS),
                ..CartpoleOptions::default()
            },
            grasp: GraspOptions {
                seeds: QUICK_GRASP_SEEDS,
                ..GraspOptions::default()
            },
        }
    }

    /// `--full`: the paper's scale, 50 trials (module docs).
    pub fn full() -> ReproduceConfig {
        ReproduceConfig {
            experiments: ExperimentName::ALL.to_vec(),
            gridworld: GridworldOptions {
                trials: Some(FULL_TRIALS),
                ..GridworldOptions::default()
            },
            gridworld_irl: GridworldOptions {
                irl: true,
                trials: Some(FULL_TRIALS),
                ..GridworldOptions::default()
            },
            cartpole: CartpoleOptions {
                trials: Some(FULL_TRIALS),
                ..CartpoleOptions::default()
            },
            grasp: GraspOptions {
                seeds: FULL_GRASP_SEEDS,
                ..GraspOptions::default()
            },
        }
    }
}

/// Options of `mfp reproduce`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReproduceOptions {
    /// Fewer trials, same code: within 15 minutes on 2 cores (the default).
    #[arg(long, conflicts_with = "full")]
    pub quick: bool,
    /// The paper's scale: 50 trials per experiment.
    #[arg(long)]
    pub full: bool,
    /// Output folder.
    #[arg(long, default_value = "results/reproduce")]
    pub out: PathBuf,
    /// Only these experiments, comma-separated [default: all, or the config's].
    #[arg(long, value_delimiter = ',', num_args = 1..)]
    pub only: Vec<ExperimentName>,
    /// `--config`, `--shard`, `--resume`, passed to every experiment.
    #[command(flatten)]
    pub run: RunArgs,
}

/// The result of `mfp reproduce` and `mfp merge`: the `--json` object and a summary.
#[derive(Debug, Clone)]
pub struct ReproduceResult {
    /// `{"experiment": "reproduce", "out", "preset", "experiments": {NAME: {"claims", ...}}}`.
    pub json: Value,
    /// Per experiment its verdict counts and wall time.
    pub summary: Value,
}

/// The effective config: the preset, the file's keys over it, `--only` over that.
pub fn effective_config(opts: &ReproduceOptions) -> Result<ReproduceConfig, CliError> {
    let mut config = if opts.full {
        ReproduceConfig::full()
    } else {
        ReproduceConfig::quick()
    };
    if let Some(path) = &opts.run.config {
        let table = runs::read_toml(path)?;
        config = runs::overlay(&config, &table, path)?;
    }
    if !opts.only.is_empty() {
        config.experiments = opts.only.clone();
    }
    let mut seen = Vec::new();
    for e in &config.experiments {
        if seen.contains(e) {
            return Err(CliError::Invalid {
                name: "experiments",
                reason: format!("`{}` is listed twice", e.name()),
            });
        }
        seen.push(*e);
    }
    if config.experiments.is_empty() {
        return Err(CliError::Invalid {
            name: "experiments",
            reason: "name at least one experiment".into(),
        });
    }
    // The inverse experiment is the gridworld driver with --irl: a section that says
    // otherwise would silently run the other experiment.
    for (section, irl, wanted) in [
        ("gridworld", config.gridworld.irl, false),
        ("gridworld-irl", config.gridworld_irl.irl, true),
    ] {
        if irl != wanted {
            let reason = format!(
                "key `{section}.irl` must be {wanted}: the forward gridworld experiment is the \
                 section [gridworld], the inverse one [gridworld-irl]; list the one you want in \
                 `experiments`"
            );
            return Err(match &opts.run.config {
                Some(path) => CliError::Config {
                    path: path.clone(),
                    message: reason,
                },
                None => CliError::Invalid {
                    name: "--config",
                    reason,
                },
            });
        }
    }
    Ok(config)
}

/// `mfp config EXPERIMENT` (module docs).
pub fn config_defaults(
    which: ConfigName,
    full: bool,
    cli: &clap::Command,
) -> Result<String, CliError> {
    let sub = |name: &str| cli.find_subcommand(name).cloned().unwrap_or_default();
    let header = |cmd: &str| {
        format!(
            "The defaults of `{cmd}` (mfp {}). Run with `{cmd} --config FILE`;\na flag given on \
             the command line overrides the file's key. Unknown keys are errors.",
            env!("CARGO_PKG_VERSION")
        )
    };
    Ok(match which {
        ConfigName::Cartpole => runs::config_template(
            &header("mfp cartpole"),
            &CartpoleOptions {
                full,
                ..CartpoleOptions::default()
            },
            &sub("cartpole"),
        ),
        ConfigName::Gridworld => runs::config_template(
            &header("mfp gridworld"),
            &GridworldOptions {
                full,
                ..GridworldOptions::default()
            },
            &sub("gridworld"),
        ),
        ConfigName::GridworldIrl => runs::config_template(
            &header("mfp gridworld --irl"),
            &GridworldOptions {
                irl: true,
                full,
                ..GridworldOptions::default()
            },
            &sub("gridworld"),
        ),
        ConfigName::Grasp => runs::config_template(
            &header("mfp grasp"),
            // The grasp experiment has no --full of its own: the full preset's settings.
            &if full {
                ReproduceConfig::full().grasp
            } else {
                GraspOptions::default()
            },
            &sub("grasp"),
        ),
        ConfigName::Reproduce => runs::config_text(
            &format!(
                "The {} preset of `mfp reproduce` (mfp {}). Run with `mfp reproduce --config \
                 FILE`.\nA file may hold only the keys it changes; each section takes the keys \
                 of `mfp config EXPERIMENT`.",
                if full { "--full" } else { "--quick" },
                env!("CARGO_PKG_VERSION")
            ),
            &if full {
                ReproduceConfig::full()
            } else {
                ReproduceConfig::quick()
            },
        ),
    })
}

/// One experiment's outcome in the report.
struct Ran {
    experiment: ExperimentName,
    outcome: Outcome,
    seconds: f64,
    config: String,
}

fn run_one(
    e: ExperimentName,
    config: &ReproduceConfig,
    out: &Path,
    args: &RunArgs,
) -> Result<Ran, CliError> {
    let dir = out.join(e.name());
    let clock = Instant::now();
    let outcome = match e {
        ExperimentName::Gridworld | ExperimentName::GridworldIrl => {
            let mut o = if e == ExperimentName::Gridworld {
                config.gridworld.clone()
            } else {
                config.gridworld_irl.clone()
            };
            o.out = Some(dir.clone());
            crate::gridworld::run(&o, args)?
        }
        ExperimentName::Cartpole => {
            let mut o = config.cartpole.clone();
            o.out = Some(dir.clone());
            crate::cartpole::run(&o, args)?
        }
        ExperimentName::Grasp => {
            let mut o = config.grasp.clone();
            o.out = Some(dir.clone());
            crate::grasp_experiment::run(&o, args)?
        }
    };
    let seconds = clock.elapsed().as_secs_f64();
    let config = std::fs::read_to_string(dir.join("config.toml")).unwrap_or_default();
    Ok(Ran {
        experiment: e,
        outcome,
        seconds,
        config,
    })
}

/// `mfp reproduce` (module docs).
pub fn reproduce(
    opts: &ReproduceOptions,
    _explicit: &[String],
) -> Result<ReproduceResult, CliError> {
    let config = effective_config(opts)?;
    let preset = if opts.full { "full" } else { "quick" };
    let out = &opts.out;
    runs::check_out(out)?;
    let config_text = runs::config_text(
        &format!("mfp reproduce --{preset}: the effective config of this run."),
        &config,
    );
    // The top folder's manifest: what `mfp merge` reads to merge the parts of a sharded run.
    let args = RunArgs {
        config: None,
        ..opts.run.clone()
    };
    // Every experiment's arguments first, so that bad input writes nothing.
    let check = RunArgs {
        check_only: true,
        ..args.clone()
    };
    for &e in &config.experiments {
        match run_one(e, &config, out, &check) {
            Err(CliError::Checked) => {}
            Err(err) => {
                return Err(runs::name_config_key(
                    err,
                    opts.run.config.as_deref(),
                    Some(e.name()),
                ));
            }
            Ok(_) => {
                return Err(CliError::Invalid {
                    name: "experiments",
                    reason: format!(
                        "`{}` ran without opening its run folder while its arguments were \
                         checked",
                        e.name()
                    ),
                });
            }
        }
    }
    let _top = runs::RunContext::open("reproduce", &config_text, Some(out), &args)?;
    write_atomic(&out.join("config.toml"), config_text.as_bytes())?;
    let clock = Instant::now();
    let mut ran = Vec::with_capacity(config.experiments.len());
    for &e in &config.experiments {
        tracing::info!(experiment = e.name(), "running");
        ran.push(run_one(e, &config, out, &args)?);
    }
    finish(out, preset, &ran, clock.elapsed().as_secs_f64(), args.shard)
}

/// `mfp merge --out OUT PART...` (module docs): one experiment's parts, or the parts of a
/// sharded `mfp reproduce`, experiment by experiment.
pub fn merge(out: &Path, parts: &[PathBuf]) -> Result<ReproduceResult, CliError> {
    let head = runs::merge_parts(out, parts)?;
    let merging = RunArgs {
        merging: true,
        ..RunArgs::default()
    };
    let bad_config = |e: toml::de::Error| CliError::Run {
        path: parts[0].join(runs::MANIFEST),
        reason: format!("its config does not read back: {e}"),
    };
    if head.experiment == "reproduce" {
        let config: ReproduceConfig = toml::from_str(&head.config).map_err(bad_config)?;
        let _top = runs::RunContext::open("reproduce", &head.config, Some(out), &merging)?;
        write_atomic(&out.join("config.toml"), head.config.as_bytes())?;
        let clock = Instant::now();
        let mut ran = Vec::with_capacity(config.experiments.len());
        for &e in &config.experiments {
            let sub: Vec<PathBuf> = parts.iter().map(|p| p.join(e.name())).collect();
            runs::merge_parts(&out.join(e.name()), &sub)?;
            ran.push(run_one(e, &config, out, &merging)?);
        }
        // The config's first line, `# mfp reproduce --<preset>: ...` (reproduce above).
        let preset = if head
            .config
            .lines()
            .next()
            .is_some_and(|l| l.contains("reproduce --full"))
        {
            "full"
        } else {
            "quick"
        };
        return finish(out, preset, &ran, clock.elapsed().as_secs_f64(), None);
    }
    let e = ExperimentName::from_manifest(&head.experiment).ok_or_else(|| CliError::Run {
        path: parts[0].join(runs::MANIFEST),
        reason: format!("unknown experiment `{}`", head.experiment),
    })?;
    let outcome = match e {
        ExperimentName::Gridworld | ExperimentName::GridworldIrl => {
            let mut o: GridworldOptions = toml::from_str(&head.config).map_err(bad_config)?;
            o.out = Some(out.to_path_buf());
            crate::gridworld::run(&o, &merging)?
        }
        ExperimentName::Cartpole => {
            let mut o: CartpoleOptions = toml::from_str(&head.config).map_err(bad_config)?;
            o.out = Some(out.to_path_buf());
            crate::cartpole::run(&o, &merging)?
        }
        ExperimentName::Grasp => {
            let mut o: GraspOptions = toml::from_str(&head.config).map_err(bad_config)?;
            o.out = Some(out.to_path_buf());
            crate::grasp_experiment::run(&o, &merging)?
        }
    };
    Ok(ReproduceResult {
        summary: outcome.summary.clone(),
        json: outcome.json,
    })
}

fn verdict_counts(o: &Outcome) -> (usize, usize, usize) {
    let count = |v: Verdict| o.claims.iter().filter(|c| c.verdict == v).count();
    (
        count(Verdict::Reproduced),
        count(Verdict::NotReproduced),
        count(Verdict::Inconclusive),
    )
}

fn finish(
    out: &Path,
    preset: &str,
    ran: &[Ran],
    seconds: f64,
    shard: Option<runs::Shard>,
) -> Result<ReproduceResult, CliError> {
    let mut experiments = Map::new();
    let mut summary = Map::new();
    for r in ran {
        let (yes, no, open) = verdict_counts(&r.outcome);
        experiments.insert(
            r.experiment.name().into(),
            json!({
                "complete": r.outcome.complete,
                "claims": r.outcome.claims,
                "figures": r.outcome.figures,
                "wall_seconds": r.seconds,
                "result": r.outcome.json,
            }),
        );
        summary.insert(
            r.experiment.name().into(),
            json!({
                "reproduced": yes,
                "not_reproduced": no,
                "inconclusive": open,
                "wall_seconds": (r.seconds * 10.0).round() / 10.0,
            }),
        );
    }
    let json = json!({
        "experiment": "reproduce",
        "preset": preset,
        "out": out.display().to_string(),
        "shard": shard.map(|s| s.to_string()),
        "wall_seconds": seconds,
        "versions": versions(),
        "experiments": experiments,
    });
    crate::experiment::write_json(&out.join("reproduce.json"), &json)?;
    if shard.is_none() {
        write_atomic(
            &out.join("report.md"),
            report(preset, ran, seconds).as_bytes(),
        )?;
    }
    let summary = json!({
        "experiment": "reproduce",
        "preset": preset,
        "report": if shard.is_none() {
            Value::from(out.join("report.md").display().to_string())
        } else {
            Value::Null
        },
        "wall_seconds": (seconds * 10.0).round() / 10.0,
        "experiments": summary,
    });
    Ok(ReproduceResult { json, summary })
}

fn escape_cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

/// `report.md` (module docs).
fn report(preset: &str, ran: &[Ran], seconds: f64) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Reproducing *Algorithms for Learning Markov Field Policies*\n\n\
         Boularias, Kroemer & Peters. Every experiment of the paper, run by `{}` \
         (the `--{preset}` preset), with mfp {} at commit `{}`, built by {}, on {} threads; \
         {:.1} minutes in all.\n\n\
         Each claim of the paper is set next to this run's measurement and a verdict: \
         *reproduced* when the measurement agrees beyond noise (a difference beyond {} \
         standard errors, or the claimed level reached), *not reproduced* when it contradicts \
         the claim or misses the claimed level, *inconclusive* when it is within noise. The \
         verdicts are computed from the numbers of this run; nothing is written in advance. \
         `docs/reproduction.md` discusses them.\n",
        crate::experiment::command_line(),
        env!("CARGO_PKG_VERSION"),
        env!("MFP_GIT_COMMIT"),
        env!("MFP_RUSTC_VERSION"),
        rayon::current_num_threads(),
        seconds / 60.0,
        crate::experiment::SIGNIFICANCE,
    );
    let rows: Vec<Vec<String>> = ran
        .iter()
        .map(|r| {
            let (yes, no, open) = verdict_counts(&r.outcome);
            vec![
                format!(
                    "[{}](#{})",
                    r.experiment.name(),
                    anchor(r.experiment.title())
                ),
                yes.to_string(),
                no.to_string(),
                open.to_string(),
                format!("{:.1}", r.seconds),
            ]
        })
        .collect();
    md.push_str(&markdown_table(
        &[
            "experiment",
            "reproduced",
            "not reproduced",
            "inconclusive",
            "wall s",
        ],
        &rows,
    ));
    for r in ran {
        let name = r.experiment.name();
        let _ = writeln!(md, "\n## {}\n", r.experiment.title());
        let _ = writeln!(
            md,
            "Folder `{name}/`: its own [report]({name}/report.md), `metrics.json`, \
             `config.toml`; {:.1} s.\n",
            r.seconds
        );
        for f in &r.outcome.figures {
            let _ = writeln!(md, "![{name}: {f}]({name}/{f})\n");
        }
        if r.outcome.claims.is_empty() {
            let _ = writeln!(md, "This experiment states no claim in this run.\n");
        } else {
            let rows: Vec<Vec<String>> = r
                .outcome
                .claims
                .iter()
                .map(|c| {
                    vec![
                        escape_cell(&c.claim),
                        escape_cell(&c.source),
                        escape_cell(&c.measured),
                        format!("**{}**", c.verdict),
                    ]
                })
                .collect();
            md.push_str(&markdown_table(
                &["paper claim", "where", "our measurement", "verdict"],
                &rows,
            ));
        }
        let _ = writeln!(
            md,
            "\n<details><summary>Config of this experiment (seeds included)</summary>\n\n\
             ```toml\n{}```\n\n</details>",
            r.config
        );
    }
    md
}

/// GitHub's heading anchor: lower case, spaces to `-`, punctuation dropped.
fn anchor(title: &str) -> String {
    title
        .chars()
        .filter_map(|c| {
            if c.is_alphanumeric() {
                Some(c.to_lowercase().next().unwrap_or(c))
            } else if c == ' ' || c == '-' {
                Some('-')
            } else {
                None
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_read_back_and_files_overlay_them() {
        for c in [ReproduceConfig::quick(), ReproduceConfig::full()] {
            let text = runs::config_text("h", &c);
            let back: ReproduceConfig = toml::from_str(&text).unwrap();
            assert_eq!(runs::config_text("h", &back), text);
        }
        let dir = std::env::temp_dir().join(format!("mfp-reproduce-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("c.toml");
        std::fs::write(&f, "experiments = [\"cartpole\"]\n[cartpole]\ntrials = 2\n").unwrap();
        let opts = ReproduceOptions {
            quick: true,
            full: false,
            out: dir.join("out"),
            only: Vec::new(),
            run: RunArgs {
                config: Some(f.clone()),
                ..RunArgs::default()
            },
        };
        let c = effective_config(&opts).unwrap();
        assert_eq!(c.experiments, vec![ExperimentName::Cartpole]);
        assert_eq!(c.cartpole.trials, Some(2));
        assert_eq!(c.cartpole.episodes, CartpoleOptions::default().episodes);
        std::fs::write(&f, "[cartpole]\ntrails = 2\n").unwrap();
        let e = effective_config(&opts).unwrap_err().to_string();
        assert!(e.contains("trails"), "{e}");
        std::fs::write(&f, "[grasp]\nseeds = -1\n").unwrap();
        let e = effective_config(&opts).unwrap_err().to_string();
        assert!(e.contains("key `grasp.seeds`"), "{e}");
        std::fs::write(&f, "[cartpol]\ntrials = 2\n").unwrap();
        let e = effective_config(&opts).unwrap_err().to_string();
        assert!(e.contains("cartpol"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn anchors_follow_github() {
        assert_eq!(
            anchor("Cart-pole swing-up with friction: Figure 1 (§5.1)"),
            "cart-pole-swing-up-with-friction-figure-1-51"
        );
    }
}
