//! The subcommands, each returning the JSON object that `--json` prints.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use mrf_infer::{
    Capacity, DimacsProblem, Exact, ExactParams, Expansion, GibbsParams, GibbsSampler,
    GibbsSchedule, Icm, InferError, Label, LabelOrder, MaxFlow, MinimizeParams, NonSubmodular,
    PairwiseMrf, Solution, Swap, Termination,
};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use serde_json::{Value, json};

use crate::instances::{self, GridWeights, LabelCost};

/// Errors of the command line: one line, saying what and where.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CliError {
    /// An error from the inference engine (including malformed input files).
    #[error(transparent)]
    Infer(#[from] InferError),
    /// A file could not be written or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path involved.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// An error from the environments (objects, the grasp MDP, pictures).
    #[error(transparent)]
    Env(envs::EnvError),
    /// An error from policy search (the experiments of `mfp cartpole` and `mfp gridworld`).
    #[error(transparent)]
    Search(policy_search::SearchError),
    /// An error from apprenticeship learning (`mfp gridworld --irl`).
    #[error(transparent)]
    Apprentice(apprentice::ApprenticeError),
    /// A figure could not be drawn.
    #[error(transparent)]
    Plot(crate::plot::PlotError),
    /// A config file that cannot be read, with an unknown key or an invalid value (the
    /// message names the key and its line).
    #[error("config {}: {message}", path.display())]
    Config {
        /// The config file.
        path: PathBuf,
        /// What is wrong, and where.
        message: String,
    },
    /// A run folder or a stored unit that cannot be used: another config, a missing unit, a
    /// corrupt file (`--resume`, `mfp merge`, `mfp plan`).
    #[error("{}: {reason}", path.display())]
    Run {
        /// The folder or file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Not a failure: the arguments were checked and [`crate::runs::RunArgs::check_only`]
    /// asked to stop there (`mfp reproduce` checks every experiment before it runs any).
    #[error("the arguments were checked; nothing was run")]
    Checked,
    /// A command-line value outside its domain.
    #[error("invalid argument {name}: {reason}")]
    Invalid {
        /// The argument.
        name: &'static str,
        /// Why.
        reason: String,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CliError + '_ {
    move |source| CliError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, then a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CliError> {
    rl_core::persist::write_atomic(path, bytes).map_err(|e| match e {
        rl_core::persist::PersistError::Io { path, source } => CliError::Io { path, source },
        other => CliError::Run {
            path: path.to_path_buf(),
            reason: other.to_string(),
        },
    })
}

fn check_repeat(repeat: usize) -> Result<(), CliError> {
    if repeat == 0 {
        return Err(CliError::Invalid {
            name: "--repeat",
            reason: "must be at least 1".into(),
        });
    }
    Ok(())
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    if n % 2 == 1 {
        xs[n / 2]
    } else {
        0.5 * (xs[n / 2 - 1] + xs[n / 2])
    }
}

/// Capacity type of `mfp maxflow`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CapacityChoice {
    /// i32 for integer capacities whose total fits, i64 for larger integers, f64 otherwise.
    Auto,
    /// 32-bit integers.
    I32,
    /// 64-bit integers.
    I64,
    /// Double precision.
    F64,
}

fn solve_flow<C: Capacity>(problem: &DimacsProblem, repeat: usize) -> Result<(f64, f64), CliError> {
    let mut times = Vec::with_capacity(repeat);
    let mut flow = 0.0;
    for _ in 0..repeat {
        let (mut graph, constant): (MaxFlow<C>, f64) = problem.try_to_maxflow::<C>()?;
        let t = Instant::now();
        let f = graph.maxflow();
        times.push(t.elapsed().as_secs_f64());
        flow = f.to_f64() + constant;
    }
    Ok((flow, median(times)))
}

/// `mfp maxflow FILE`: `{"flow", "solve_seconds", "nodes", "arcs", ...}`. `solve_seconds` spans
/// the `maxflow()` call on the built graph (median over `repeat` fresh builds).
pub fn maxflow(file: &Path, capacity: CapacityChoice, repeat: usize) -> Result<Value, CliError> {
    check_repeat(repeat)?;
    let t = Instant::now();
    let problem = mrf_infer::read_dimacs(file)?;
    let parse_seconds = t.elapsed().as_secs_f64();
    let total: f64 = problem.arcs.iter().map(|a| a.capacity).sum();
    let choice = match capacity {
        CapacityChoice::Auto if problem.integral && total <= i32::MAX as f64 => CapacityChoice::I32,
        CapacityChoice::Auto if problem.integral && total <= 9.0e15 => CapacityChoice::I64,
        CapacityChoice::Auto => CapacityChoice::F64,
        c => c,
    };
    // `try_to_maxflow` refuses a capacity type that cannot represent the problem exactly.
    let (flow, solve_seconds) = match choice {
        CapacityChoice::I32 => solve_flow::<i32>(&problem, repeat)?,
        CapacityChoice::I64 => solve_flow::<i64>(&problem, repeat)?,
        _ => solve_flow::<f64>(&problem, repeat)?,
    };
    Ok(json!({
        "flow": flow,
        "solve_seconds": solve_seconds,
        "nodes": problem.nodes,
        "arcs": problem.arcs.len(),
        "capacity": format!("{choice:?}").to_lowercase(),
        "parse_seconds": parse_seconds,
        "repeats": repeat,
    }))
}

/// Algorithm of `mfp infer`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Algo {
    /// α-expansion (Boykov, Veksler & Zabih 2001).
    Expansion,
    /// α-β swap.
    Swap,
    /// Iterated conditional modes.
    Icm,
    /// Exact minimisation (variable elimination per component).
    Exact,
    /// Gibbs sampling at `--temperature`; reports the lowest-energy sample drawn.
    Gibbs,
}

/// `--nonsubmodular` of `mfp infer`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum NonSubmodularChoice {
    /// Truncate the offending terms; the energy still never increases.
    Truncate,
    /// Fail on the first non-submodular move.
    Error,
}

/// `--order` of `mfp infer`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OrderChoice {
    /// Labels `0..L` every sweep.
    Sequential,
    /// A seeded random permutation every sweep.
    Random,
}

/// Options of `mfp infer` (its command-line flags).
#[derive(Debug, Clone, clap::Args)]
pub struct InferOptions {
    /// The algorithm.
    #[arg(long, default_value = "expansion")]
    pub algo: Algo,
    /// What expansion and swap moves do with non-submodular terms.
    #[arg(long, default_value = "truncate")]
    pub nonsubmodular: NonSubmodularChoice,
    /// Label order of expansion and swap sweeps.
    #[arg(long, default_value = "sequential")]
    pub order: OrderChoice,
    /// Seed of the random label order and of the Gibbs sampler.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Upper bound on the number of sweeps (Gibbs: the number of sweeps).
    #[arg(long, default_value_t = 1000)]
    pub max_sweeps: usize,
    /// Gibbs temperature τ (P(x) ∝ exp(−E(x)/τ)).
    #[arg(long, default_value_t = 1.0)]
    pub temperature: f64,
    /// Solve connected components in parallel (on by default).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub components: bool,
    /// Write the final labelling, one label per line, to this file.
    #[arg(long)]
    pub labels_out: Option<PathBuf>,
    /// Solve this many times and report the median time.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
}

/// Runs one minimisation of `mrf` as `opts` says (no timing, no output).
pub fn solve_model(mrf: &PairwiseMrf, opts: &InferOptions) -> Result<Solution, CliError> {
    let policy = match opts.nonsubmodular {
        NonSubmodularChoice::Truncate => NonSubmodular::Truncate,
        NonSubmodularChoice::Error => NonSubmodular::Error,
    };
    let order = match opts.order {
        OrderChoice::Sequential => LabelOrder::Sequential,
        OrderChoice::Random => LabelOrder::Random { seed: opts.seed },
    };
    let params = MinimizeParams::default()
        .max_sweeps(opts.max_sweeps)
        .label_order(order)
        .check()?;
    let solution = match opts.algo {
        Algo::Expansion => run_minimizer(mrf, opts.components, &params, || Expansion::new(policy))?,
        Algo::Swap => run_minimizer(mrf, opts.components, &params, || Swap::new(policy))?,
        Algo::Icm => run_minimizer(mrf, opts.components, &params, Icm::new)?,
        Algo::Exact => {
            // One direct solve (it splits components itself); running it through the driver
            // would solve everything a second time only to confirm convergence.
            let labels = Exact::new(&ExactParams::default().check()?).solve(mrf)?;
            let start = mrf.energy_unchecked(&vec![0; mrf.num_sites()]);
            let energy = mrf.energy(&labels)?;
            Solution {
                labels,
                energy,
                sweeps: 1,
                termination: Termination::Converged,
                trace: vec![start, energy],
            }
        }
        Algo::Gibbs => gibbs_best(mrf, opts.temperature, opts.max_sweeps, opts.seed)?,
    };
    Ok(solution)
}

/// Gibbs sampling at temperature `tau` for `sweeps` chromatic sweeps from all labels 0,
/// seeded; returns the lowest-energy labelling visited (the first one on ties).
fn gibbs_best(mrf: &PairwiseMrf, tau: f64, sweeps: usize, seed: u64) -> Result<Solution, CliError> {
    let params = GibbsParams::default()
        .tau(tau)
        .sweeps(sweeps)
        .burn_in(0)
        .schedule(GibbsSchedule::Chromatic)
        .store_samples(false)
        .check()?;
    let mut sampler = GibbsSampler::new(mrf, params);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut labels = vec![0; mrf.num_sites()];
    let mut best = labels.clone();
    let mut best_energy = mrf.energy(&labels)?;
    let mut trace = vec![best_energy];
    for _ in 0..sweeps {
        sampler.sweep(&mut labels, &mut rng)?;
        let e = mrf.energy_unchecked(&labels);
        trace.push(e);
        if e < best_energy {
            best_energy = e;
            best.copy_from_slice(&labels);
        }
    }
    Ok(Solution {
        labels: best,
        energy: best_energy,
        sweeps,
        termination: Termination::MaxSweeps,
        trace,
    })
}

fn run_minimizer<S, F>(
    mrf: &PairwiseMrf,
    components: bool,
    params: &mrf_infer::ValidMinimizeParams,
    make: F,
) -> Result<Solution, CliError>
where
    S: mrf_infer::MoveStep,
    F: Fn() -> S + Sync,
{
    if components {
        Ok(mrf_infer::minimize_components(mrf, make, None, params)?)
    } else {
        Ok(mrf_infer::minimize(
            mrf,
            &mut make(),
            None,
            params,
            &mut (),
        )?)
    }
}

fn write_labels(path: &Path, labels: &[Label]) -> Result<(), CliError> {
    let mut text = String::with_capacity(labels.len() * 3);
    for l in labels {
        text.push_str(&l.to_string());
        text.push('\n');
    }
    write_atomic(path, text.as_bytes())
}

/// `mfp infer FILE`: `{"energy", "solve_seconds", "sweeps", "labels_file"?, ...}`.
/// `solve_seconds` spans the built model to the final labelling (median over `repeat`).
pub fn infer(file: &Path, opts: &InferOptions) -> Result<Value, CliError> {
    check_repeat(opts.repeat)?;
    let t = Instant::now();
    let mrf = mrf_infer::read_model(file)?;
    let parse_seconds = t.elapsed().as_secs_f64();
    let mut times = Vec::with_capacity(opts.repeat);
    let mut solution = None;
    for _ in 0..opts.repeat {
        let t = Instant::now();
        let s = solve_model(&mrf, opts)?;
        times.push(t.elapsed().as_secs_f64());
        solution = Some(s);
    }
    let solution = solution.expect("repeat ≥ 1");
    let mut out = json!({
        "energy": solution.energy,
        "solve_seconds": median(times),
        "sweeps": solution.sweeps,
        "termination": solution.termination.as_str(),
        "algo": format!("{:?}", opts.algo).to_lowercase(),
        "sites": mrf.num_sites(),
        "edges": mrf.edges().len(),
        "labels": mrf.max_labels(),
        "parse_seconds": parse_seconds,
        "repeats": opts.repeat,
    });
    if let Some(path) = &opts.labels_out {
        write_labels(path, &solution.labels)?;
        out["labels_file"] = json!(path.display().to_string());
    }
    Ok(out)
}

/// Instance sets of `mfp generate`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Suite {
    /// The instances of `scripts/compare_peers.py`.
    Peers,
    /// A few small example files of each format.
    Examples,
}

fn flow_to_dimacs(inst: &instances::FlowInstance) -> DimacsProblem {
    let (s, t) = (inst.nodes as u32, inst.nodes as u32 + 1);
    let mut arcs = Vec::with_capacity(2 * inst.nodes + 2 * inst.edges.len());
    for (p, &(cs, ct)) in inst.terminals.iter().enumerate() {
        if cs > 0.0 {
            arcs.push(mrf_infer::DimacsArc {
                from: s,
                to: p as u32,
                capacity: cs,
            });
        }
        if ct > 0.0 {
            arcs.push(mrf_infer::DimacsArc {
                from: p as u32,
                to: t,
                capacity: ct,
            });
        }
    }
    for &(i, j, c, r) in &inst.edges {
        arcs.push(mrf_infer::DimacsArc {
            from: i,
            to: j,
            capacity: c,
        });
        arcs.push(mrf_infer::DimacsArc {
            from: j,
            to: i,
            capacity: r,
        });
    }
    DimacsProblem {
        nodes: inst.nodes + 2,
        source: s,
        sink: t,
        arcs,
        integral: inst.integral,
    }
}

/// `mfp generate SUITE --out DIR`: writes the instances and `index.json`, returns the index.
pub fn generate(suite: Suite, out: &Path, quick: bool) -> Result<Value, CliError> {
    fs::create_dir_all(out).map_err(io_err(out))?;
    let mut flows = Vec::new();
    let mut models = Vec::new();
    let mut optimality = Vec::new();
    let mut add_flow = |name: &str, inst: instances::FlowInstance| -> Result<(), CliError> {
        let file = format!("{name}.max");
        mrf_infer::write_dimacs(out.join(&file), &flow_to_dimacs(&inst))?;
        flows.push(json!({"name": name, "file": file}));
        Ok(())
    };
    match suite {
        Suite::Peers => {
            let sides: &[usize] = if quick { &[512] } else { &[512, 1024] };
            for &side in sides {
                add_flow(
                    &format!("grid{side}_potts_int"),
                    instances::grid_segmentation(side, GridWeights::Potts, true, 1),
                )?;
                add_flow(
                    &format!("grid{side}_contrast_int"),
                    instances::grid_segmentation(side, GridWeights::Contrast, true, 1),
                )?;
                add_flow(
                    &format!("grid{side}_contrast_float"),
                    instances::grid_segmentation(side, GridWeights::Contrast, false, 1),
                )?;
            }
            add_flow(
                "knn100k_2d_float",
                instances::knn_segmentation(100_000, 2, 6, false, 2)?,
            )?;
            add_flow(
                "knn100k_6d_float",
                instances::knn_segmentation(100_000, 6, 6, false, 3)?,
            )?;
        }
        Suite::Examples => {
            add_flow(
                "grid64_contrast_int",
                instances::grid_segmentation(64, GridWeights::Contrast, true, 1),
            )?;
        }
    }
    let add_model = |list: &mut Vec<Value>,
                     name: &str,
                     mrf: PairwiseMrf,
                     uai: bool|
     -> Result<(), CliError> {
        let file = format!("{name}.mrf");
        mrf_infer::write_mrf(out.join(&file), &mrf)?;
        let mut entry = json!({"name": name, "file": file, "sites": mrf.num_sites(), "labels": mrf.max_labels()});
        if uai {
            let u = format!("{name}.uai");
            mrf_infer::write_uai(out.join(&u), &mrf)?;
            entry["uai"] = json!(u);
        }
        list.push(entry);
        Ok(())
    };
    match suite {
        Suite::Peers => {
            let label_sets: &[u32] = if quick { &[16] } else { &[16, 64] };
            for &l in label_sets {
                add_model(
                    &mut models,
                    &format!("denoise256_L{l}_potts"),
                    instances::denoise(256, l, LabelCost::Potts, 4)?,
                    false,
                )?;
                add_model(
                    &mut models,
                    &format!("denoise256_L{l}_trunclin"),
                    instances::denoise(256, l, LabelCost::TruncatedLinear, 4)?,
                    false,
                )?;
            }
            add_model(
                &mut models,
                "stereo_half_L32",
                instances::stereo(225, 187, 32, 5)?,
                false,
            )?;
            add_model(
                &mut models,
                "knn10k_L16",
                instances::knn_labels(10_000, 16, 8, 6)?,
                false,
            )?;
            for seed in 1..=3u64 {
                for (name, labels, cost) in [
                    ("potts_L8", 8, LabelCost::Potts),
                    ("trunclin_L8", 8, LabelCost::TruncatedLinear),
                    ("truncquad_L5", 5, LabelCost::TruncatedQuadratic),
                ] {
                    let mrf =
                        instances::optimality_grid(20, labels, cost, 0.25 * labels as f64, seed)?;
                    add_model(
                        &mut optimality,
                        &format!("grid20_{name}_s{seed}"),
                        mrf,
                        true,
                    )?;
                }
            }
        }
        Suite::Examples => {
            add_model(
                &mut models,
                "denoise32_L8_trunclin",
                instances::denoise(32, 8, LabelCost::TruncatedLinear, 1)?,
                true,
            )?;
            add_model(
                &mut models,
                "denoise32_L8_truncquad",
                instances::denoise(32, 8, LabelCost::TruncatedQuadratic, 1)?,
                true,
            )?;
        }
    }
    let index = json!({"maxflow": flows, "expansion": models, "optimality": optimality});
    write_atomic(&out.join("index.json"), index.to_string().as_bytes())?;
    Ok(index)
}

fn write_pgm(path: &Path, side: usize, pixels: impl Iterator<Item = f64>) -> Result<(), CliError> {
    let mut bytes = format!("P5\n{side} {side}\n255\n").into_bytes();
    bytes.extend(pixels.map(|v| v.round().clamp(0.0, 255.0) as u8));
    write_atomic(path, &bytes)
}

/// `mfp demo`: restores a noisy synthetic image (truncated-linear smoothness) with α-expansion,
/// α-β swap and ICM, writes the images as PGM and `metrics.json`, returns the metrics.
pub fn demo(out: &Path, side: usize, labels: u32, seed: u64) -> Result<Value, CliError> {
    if !(8..=4096).contains(&side) || !(2..=256).contains(&labels) {
        return Err(CliError::Invalid {
            name: "--side/--labels",
            reason: "side must be in 8..=4096 and labels in 2..=256".into(),
        });
    }
    let mrf = instances::denoise(side, labels, LabelCost::TruncatedLinear, seed)?;
    let step = 255.0 / (labels - 1) as f64;
    // The observation: the label minimising each unary (what a per-pixel classifier sees).
    let observed: Vec<u32> = (0..mrf.num_sites())
        .map(|p| {
            let u = mrf.unary(p);
            (0..u.len())
                .min_by(|&a, &b| u[a].total_cmp(&u[b]))
                .unwrap_or(0) as u32
        })
        .collect();
    write_pgm(
        &out.join("observed.pgm"),
        side,
        observed.iter().map(|&a| a as f64 * step),
    )?;
    let mut results = Vec::new();
    for algo in [Algo::Expansion, Algo::Swap, Algo::Icm] {
        let opts = InferOptions {
            algo,
            nonsubmodular: NonSubmodularChoice::Truncate,
            order: OrderChoice::Sequential,
            seed,
            max_sweeps: 1000,
            temperature: 1.0,
            components: true,
            labels_out: None,
            repeat: 1,
        };
        let t = Instant::now();
        let s = solve_model(&mrf, &opts)?;
        let seconds = t.elapsed().as_secs_f64();
        let name = format!("{algo:?}").to_lowercase();
        write_pgm(
            &out.join(format!("{name}.pgm")),
            side,
            s.labels.iter().map(|&a| a as f64 * step),
        )?;
        results.push(
            json!({"algo": name, "energy": s.energy, "seconds": seconds, "sweeps": s.sweeps}),
        );
    }
    let value = json!({
        "model": {"sites": mrf.num_sites(), "labels": labels, "edges": mrf.edges().len(),
                  "cost": "truncated linear", "seed": seed},
        "energy_of_observation": mrf.energy(&observed)?,
        "results": results,
        "out": out.display().to_string(),
    });
    write_atomic(
        &out.join("metrics.json"),
        serde_json::to_string_pretty(&value)
            .unwrap_or_default()
            .as_bytes(),
    )?;
    Ok(value)
}

/// A human-readable rendering of a command's JSON result (`key: value` lines).
pub fn human(value: &Value) -> String {
    match value {
        Value::Object(map) => map
            .iter()
            .map(|(k, v)| match v {
                Value::Array(items) => {
                    let lines: Vec<String> = items.iter().map(|i| format!("  {i}")).collect();
                    format!("{k}:\n{}", lines.join("\n"))
                }
                other => format!("{k}: {other}"),
            })
            .collect::<Vec<_>>()
            .join("\n"),
        other => other.to_string(),
    }
}
