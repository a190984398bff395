//! The `mfp` command line (docs/design.md §6).
//!
//! With `--json`, every subcommand prints one JSON object on one line, the last line of
//! stdout; progress and logs go to stderr. Bad input exits non-zero with a one-line error.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::parser::ValueSource;
use clap::{ArgMatches, CommandFactory, FromArgMatches, Parser, Subcommand};

use mfp::commands::{self, CliError};
use mfp::runs::{self, RunArgs};

/// Markov field policies: learning, experiments and the MRF inference engine.
#[derive(Debug, Parser)]
#[command(name = "mfp", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Maximum flow of a DIMACS max-flow file (`.max`, optionally gzip) by Boykov–Kolmogorov.
    Maxflow {
        /// The DIMACS file.
        file: PathBuf,
        /// Capacity type: `auto` picks i32 when every capacity is an integer and the total
        /// fits, i64 for larger integers, f64 otherwise.
        #[arg(long, default_value = "auto")]
        capacity: commands::CapacityChoice,
        /// Solve this many times, each on a freshly built graph, and report the median time.
        #[arg(long, default_value_t = 1)]
        repeat: usize,
        /// Print one JSON object as the last line of stdout.
        #[arg(long)]
        json: bool,
    },
    /// Minimise (or sample) the energy of a pairwise MRF read from `.mrf` or `.uai` (optionally gzip).
    Infer {
        /// The model file.
        file: PathBuf,
        #[command(flatten)]
        opts: commands::InferOptions,
        /// Print one JSON object as the last line of stdout.
        #[arg(long)]
        json: bool,
    },
    /// Write seeded instances (DIMACS, `.mrf`, `.uai`) and an index to a folder.
    Generate {
        /// Which set: `peers` (the instances of scripts/compare_peers.py) or `examples`.
        suite: commands::Suite,
        /// Output folder (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Smaller set (no 1024² graphs, no 64-label models).
        #[arg(long)]
        quick: bool,
        /// Print one JSON object as the last line of stdout.
        #[arg(long)]
        json: bool,
    },
    /// Pictures of one object's clouds: ground-truth handle labels and the expert's grasps.
    GraspScene {
        /// A mesh path with its sidecar `<stem>.object.toml` beside it (or the sidecar
        /// itself), or `procedural:<kind>:<seed>`.
        object: String,
        /// Output folder (created if missing).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        opts: mfp::grasp::SceneOptions,
        /// Print one JSON object as the last line of stdout.
        #[arg(long)]
        json: bool,
    },
    /// The paper's Figure 1: policy search on the cart-pole swing-up (Algorithm 1 at several
    /// ε, λ = 0, PoWER, CEM, a reference controller), reward per step against episodes.
    Cartpole {
        #[command(flatten)]
        opts: mfp::cartpole::CartpoleOptions,
        #[command(flatten)]
        run: RunArgs,
        /// Print one JSON object as the last line of stdout.
        #[arg(long)]
        json: bool,
    },
    /// Algorithm 1 with the grid's 4-neighbour prior against λ = 0 on the smooth and the
    /// non-smooth gridworld families: regret against episodes.
    Gridworld {
        #[command(flatten)]
        opts: mfp::gridworld::GridworldOptions,
        #[command(flatten)]
        run: RunArgs,
        /// Print one JSON object as the last line of stdout.
        #[arg(long)]
        json: bool,
    },
    /// The paper's Figure 2 and Table 2: learn to grasp handles from six demonstrations on one
    /// object (AL-MRF, MaxEnt IRL, AMN, logistic regression, AL-MRF with λ = 0) and grasp
    /// unseen objects.
    Grasp {
        #[command(flatten)]
        opts: mfp::grasp_experiment::GraspOptions,
        #[command(flatten)]
        run: RunArgs,
        /// Print one JSON object as the last line of stdout.
        #[arg(long)]
        json: bool,
    },
    /// Every experiment of the paper (gridworld forward and inverse, cart-pole Figure 1, grasp
    /// Figure 2 and Table 2) into one folder, with `report.md`: the paper's claims next to
    /// our measurements, the figures inline, configs, seeds, versions and timings.
    Reproduce {
        #[command(flatten)]
        opts: mfp::reproduce::ReproduceOptions,
        /// Print one JSON object as the last line of stdout.
        #[arg(long)]
        json: bool,
    },
    /// Print an experiment's default config (TOML, every key under its flag's help): edit it
    /// and pass it back with `--config FILE`.
    Config {
        /// The experiment.
        experiment: mfp::reproduce::ConfigName,
        /// The `--full` settings: the full preset of `reproduce` (and its grasp settings), or
        /// `full = true` for the other experiments.
        #[arg(long)]
        full: bool,
        /// Print one JSON object as the last line of stdout (the TOML in `"config"`).
        #[arg(long)]
        json: bool,
    },
    /// Combine the parts of a sharded run (`--shard I/N`) into the metrics, figures and report
    /// of the unsharded run: byte-identical metrics and figures.
    Merge {
        /// The part folders (each the `--out` of one shard).
        #[arg(required = true)]
        parts: Vec<PathBuf>,
        /// The folder of the merged run (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Print one JSON object as the last line of stdout.
        #[arg(long)]
        json: bool,
    },
    /// Reuse a learned grasp model (`models/<method>.mfpm` of `mfp grasp --out`) on an
    /// object: plan a grasp per view and judge it on the true mesh.
    Plan {
        #[command(flatten)]
        opts: mfp::grasp_plan::PlanOptions,
        /// Print one JSON object as the last line of stdout.
        #[arg(long)]
        json: bool,
    },
    /// Restore a noisy synthetic image with every minimiser and compare them (a first run).
    Demo {
        /// Output folder for the images (PGM) and `metrics.json`.
        #[arg(long, default_value = "results/demo")]
        out: PathBuf,
        /// Image side in pixels.
        #[arg(long, default_value_t = 128)]
        side: usize,
        /// Number of grey levels (labels).
        #[arg(long, default_value_t = 16)]
        labels: u32,
        /// Seed of the synthetic image.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Print one JSON object as the last line of stdout.
        #[arg(long)]
        json: bool,
    },
}

/// The clap ids of the flags given on the command line of the subcommand (not defaults).
fn explicit_ids(matches: &ArgMatches) -> Vec<String> {
    matches
        .subcommand()
        .map(|(_, m)| {
            m.ids()
                .filter(|id| m.value_source(id.as_str()) == Some(ValueSource::CommandLine))
                .map(|id| id.as_str().to_string())
                .collect()
        })
        .unwrap_or_default()
}

/// The options with `--config FILE` applied under the explicit flags; `--out` stays the
/// command line's.
fn configured<T>(
    opts: T,
    run: &RunArgs,
    explicit: &[String],
    out: impl FnOnce(&mut T, &T),
) -> Result<T, CliError>
where
    T: serde::Serialize + serde::de::DeserializeOwned,
{
    match &run.config {
        None => Ok(opts),
        Some(path) => {
            let mut merged = runs::merge_config(&opts, path, explicit)?;
            out(&mut merged, &opts);
            Ok(merged)
        }
    }
}

/// An experiment's result for the terminal: its `--json` object or its summary; an invalid
/// value named as the config file's key where the run read one.
fn outcome(
    result: Result<runs::Outcome, CliError>,
    run: &runs::RunArgs,
    json: bool,
) -> Result<(serde_json::Value, bool), CliError> {
    let o = result.map_err(|e| runs::name_config_key(e, run.config.as_deref(), None))?;
    Ok((if json { o.json } else { o.summary }, json))
}

fn run(cli: Cli, explicit: &[String]) -> Result<(serde_json::Value, bool), CliError> {
    match cli.command {
        Command::Maxflow {
            file,
            capacity,
            repeat,
            json,
        } => Ok((commands::maxflow(&file, capacity, repeat)?, json)),
        Command::Infer { file, opts, json } => Ok((commands::infer(&file, &opts)?, json)),
        Command::Generate {
            suite,
            out,
            quick,
            json,
        } => Ok((commands::generate(suite, &out, quick)?, json)),
        Command::GraspScene {
            object,
            out,
            opts,
            json,
        } => Ok((mfp::grasp::grasp_scene(&object, &out, &opts)?, json)),
        Command::Cartpole { opts, run, json } => {
            let opts = configured(opts, &run, explicit, |m, o| m.out.clone_from(&o.out))?;
            outcome(mfp::cartpole::run(&opts, &run), &run, json)
        }
        Command::Gridworld { opts, run, json } => {
            let opts = configured(opts, &run, explicit, |m, o| m.out.clone_from(&o.out))?;
            outcome(mfp::gridworld::run(&opts, &run), &run, json)
        }
        Command::Grasp { opts, run, json } => {
            let opts = configured(opts, &run, explicit, |m, o| m.out.clone_from(&o.out))?;
            outcome(mfp::grasp_experiment::run(&opts, &run), &run, json)
        }
        Command::Reproduce { opts, json } => {
            let r = mfp::reproduce::reproduce(&opts, explicit)?;
            Ok((if json { r.json } else { r.summary }, json))
        }
        Command::Config {
            experiment,
            full,
            json,
        } => {
            let text = mfp::reproduce::config_defaults(experiment, full, &Cli::command())?;
            if json {
                Ok((
                    serde_json::json!({"experiment": experiment.name(), "config": text}),
                    true,
                ))
            } else {
                print!("{text}");
                Ok((serde_json::Value::Null, false))
            }
        }
        Command::Merge { parts, out, json } => {
            let r = mfp::reproduce::merge(&out, &parts)?;
            Ok((if json { r.json } else { r.summary }, json))
        }
        Command::Plan { opts, json } => Ok((mfp::grasp_plan::plan(&opts)?, json)),
        Command::Demo {
            out,
            side,
            labels,
            seed,
            json,
        } => Ok((commands::demo(&out, side, labels, seed)?, json)),
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .init();
    let matches = Cli::command().get_matches();
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    let explicit = explicit_ids(&matches);
    match run(cli, &explicit) {
        Ok((value, json)) => {
            if json {
                println!("{value}");
            } else if !value.is_null() {
                println!("{}", commands::human(&value));
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            let msg = e.to_string().trim_end().replace('\n', " ");
            eprintln!("mfp: error: {msg}");
            ExitCode::FAILURE
        }
    }
}
