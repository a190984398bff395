//! `mfp gridworld --irl`: apprenticeship learning on the gridworld families (issue 6; DESIGN.md
//! §5, "Gridworlds" — the protocol is ours): AL-MRF (Eq. 3, partial labels, Algorithm 2)
//! against maximum causal entropy IRL, with the ablation "AL-MRF, λ = 0", by the value of the
//! learned policy under the true reward, as a function of the number of demonstrations.
//!
//! # What is run
//! - **Grids.** Trial `i` of a family draws one `W × W` grid of that family
//!   ([`envs::GridFamilyParams`] with its documented defaults: slip 0.1, γ = 0.95 smooth /
//!   0.5 non-smooth, `H = 2W`, start uniform over the non-absorbing cells) from the trial's
//!   seed `rl_core::episode_seed(seed, i)` on the random stream that `mfp gridworld` uses for
//!   its grids, so trial `i` meets the same grid as there, and every method meets the same grid.
//! - **The expert** is the optimal non-stationary policy (rl-core's backward induction). Its
//!   demonstrations are trajectories of length `H` from start states drawn from the MDP's initial
//!   distribution, through the slip dynamics, on a random stream of their own. For each trial
//!   the largest `n` of `--demos` are drawn once and a run with `n` demonstrations uses the
//!   first `n` of them (nested data sets: the curve over `n` is not blurred by fresh draws).
//! - **Reward features** (the same for every method): `φ(s, a) = Σ_{s′} T(s, a, s′) e_{s′}`,
//!   the expected one-hot indicator of the cell entered (`d` = number of cells), and
//!   `φ(s, a) = 0` from the absorbing goal cells. The true reward is `θ*·φ` with `θ*` the
//!   cells' entry rewards (the gridworld's reward convention, [`envs::Gridworld`]), so every
//!   method can represent it exactly. The [`LayeredMdp`] is [`LayeredMdp::from_finite_mdp`] with
//!   these features and the grid's 4-neighbour graph ([`envs::Gridworld::graph`]).
//! - **Methods.** `al-mrf`: [`AlMrf`] with [`AlMrfParams::al_mrf`] on partial labels — only the
//!   demonstrated (layer, state) pairs are labelled, with the expert's action there
//!   ([`ExpertLabels::from_trajectories`]); the steps in absorbing cells are not labels (every
//!   action is the same there, so the expert's choice carries no information and would only
//!   bias the pairwise terms) — then planned with Algorithm 2 ([`AlMrf::plan`]).
//!   `maxent-irl`: [`MaxEntIrl::learn`] on the trajectories, then the optimal policy of the
//!   learned reward ([`MaxEntIrl::plan`]). `al-mrf-lambda0`: [`AlMrfParams::no_lambda`], the
//!   ablation without pairwise terms. `al-mrf-stationary`: AL-MRF on the *stationary* reading
//!   of the same demonstrations — every demonstrated state labelled, at every step, with the
//!   action first demonstrated there. Per-step labels give one labelled state per trajectory
//!   and step, so with a few demonstrations hardly any pair of labelled states are neighbours
//!   in one layer and λ has no data; the stationary reading assumes the expert's policy does
//!   not depend on time (true of the optimal policy away from the horizon) and gives each layer
//!   the trajectories' neighbouring states.
//! - **Regularisation, the same budget for every method.** One L2 weight `l2` per method, chosen
//!   from the grid `--l2` (default 0.01, 0.1, 1) on `--tune-trials` tuning trials (default 5)
//!   whose seeds are disjoint from the measured ones: the value with the highest mean normalised
//!   value over those trials and every `n` (ties to the first). The same `l2` means the same
//!   prior for every method — a penalty `(l2/2)‖w‖²` against the *total* log-likelihood of the
//!   demonstrations: AL-MRF's objective is that sum (`l2_theta = l2_lambda = l2_mu = l2`), and
//!   MaxEnt IRL's is per demonstration, so it gets `l2 / n`. A single `--l2` value skips the
//!   tuning.
//! - **The measure** is the value `V^π` of the learned policy under the true reward from the
//!   initial distribution (exact, on the known MDP), normalised as
//!   `(V^π − V^unif) / (V* − V^unif)`: 1 is the optimal policy, 0 the uniformly random one (it
//!   can be negative). Mean ± standard error over trials, per `n`; the raw value likewise in
//!   `metrics.json` and `report.md`.
//! - **Verdicts** (report.md) compare two methods at each `n` by the paired per-trial
//!   differences of the normalised value, with the rule of [`crate::experiment`]: a difference
//!   when it exceeds [`experiment::SIGNIFICANCE`] standard errors, "no clear difference"
//!   otherwise. The target (AL-MRF strictly above MaxEnt IRL on the smooth family with
//!   at most 5 demonstrations) is checked from the same numbers.
//! - **Defaults**: 10 trials (`--full`: 50), both families, 8 × 8, `--demos 1,2,3,5,10`.
//!   Trials run in parallel (rayon); each trial is computed from its seed alone and the results
//!   are collected in trial order, so a run is bit-identical whatever the thread count.
//!
//! # Files (`--out DIR`)
//! `metrics.json` (the `--json` object plus raw values, per-trial values, the tuning table, the
//! chosen `l2`, the configuration and versions), `irl_<family>.svg` and `.png` (normalised value
//! against `n`, one line per method with ±1 s.e. bands), `config.toml` and `report.md`.
//! Nothing is written when an argument is invalid.

use std::path::Path;
use std::time::Instant;

use apprentice::{
    AlMrf, AlMrfParams, ApprenticeError, ExpertLabels, LayeredMdp, MaxEntIrl, MaxEntParams,
    Trajectory, visitation,
};
use envs::{GridFamily, GridFamilyParams, Gridworld, ValidGridFamilyParams};
use indicatif::ProgressBar;
use policy_search::MeanStderr;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use serde_json::{Map, Value, json};

use crate::commands::{CliError, write_atomic};
use crate::experiment::{
    self, TomlValue, command_line, markdown_table, progress_bar, versions, write_json,
};
use crate::gridworld::{GridworldOptions, GridworldResult};
use crate::plot::{Chart, Series};

/// Trials by default.
pub const DEFAULT_TRIALS: usize = 10;
/// Trials of `--full`.
pub const FULL_TRIALS: usize = 50;
/// Demonstration counts by default.
pub const DEFAULT_DEMOS: [usize; 5] = [1, 2, 3, 5, 10];
/// The L2 grid by default.
pub const DEFAULT_L2: [f64; 3] = [0.01, 0.1, 1.0];
/// Tuning trials by default.
pub const DEFAULT_TUNE_TRIALS: usize = 5;
/// Most demonstrations per run (a bound on the work, not a property of the method).
pub const MAX_DEMOS: usize = 10_000;
/// The random stream of a trial's grid: the one `mfp gridworld` uses, so trial `i` meets the
/// same grid in both experiments.
const GRID_STREAM: u64 = 0x6772_6964;
/// The random stream of a trial's demonstrations.
const DEMO_STREAM: u64 = 0x6465_6d6f;
/// Mixed into the run's seed for the tuning trials' seeds (disjoint from the measured ones).
const TUNING_SALT: u64 = 0x7475_6e65_5f69_726c;

impl From<ApprenticeError> for CliError {
    fn from(e: ApprenticeError) -> Self {
        CliError::Apprentice(e)
    }
}

/// The methods compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IrlMethod {
    /// AL-MRF (Eq. 3), partial labels, Algorithm 2.
    AlMrf,
    /// Maximum causal entropy IRL, then the optimal policy of the learned reward.
    MaxEnt,
    /// AL-MRF with λ = 0 (no pairwise terms).
    AlMrfLambda0,
    /// AL-MRF on stationary labels: every demonstrated state labelled with its demonstrated
    /// action at every step (module docs).
    AlMrfStationary,
}

/// Every method, in report order.
pub const METHODS: [IrlMethod; 4] = [
    IrlMethod::AlMrf,
    IrlMethod::MaxEnt,
    IrlMethod::AlMrfLambda0,
    IrlMethod::AlMrfStationary,
];

impl IrlMethod {
    /// The name in JSON and reports.
    pub fn name(self) -> &'static str {
        match self {
            IrlMethod::AlMrf => "al-mrf",
            IrlMethod::MaxEnt => "maxent-irl",
            IrlMethod::AlMrfLambda0 => "al-mrf-lambda0",
            IrlMethod::AlMrfStationary => "al-mrf-stationary",
        }
    }

    /// The hyper-parameters at `l2`, printed (for `config.toml`).
    fn describe(self, l2: f64) -> Result<String, CliError> {
        Ok(match self {
            IrlMethod::AlMrf | IrlMethod::AlMrfLambda0 | IrlMethod::AlMrfStationary => {
                format!("{:?}", self.almrf(l2)?)
            }
            IrlMethod::MaxEnt => format!(
                "{:?} (l2 divided by the number of demonstrations)",
                MaxEntParams::new().l2(l2).check()?
            ),
        })
    }

    fn almrf(self, l2: f64) -> Result<apprentice::ValidAlMrfParams, CliError> {
        let p = match self {
            IrlMethod::AlMrfLambda0 => AlMrfParams::no_lambda(),
            _ => AlMrfParams::al_mrf(),
        };
        Ok(p.l2_theta(l2).l2_lambda(l2).l2_mu(l2).check()?)
    }
}

fn family_name(f: GridFamily) -> &'static str {
    match f {
        GridFamily::Smooth => "smooth",
        GridFamily::Rough => "nonsmooth",
    }
}

/// One trial's grid as the learners see it.
struct TrialProblem {
    grid: Gridworld,
    mdp: LayeredMdp,
    /// The true row rewards of every layer.
    truth: Vec<Vec<f64>>,
    /// The expert's (optimal) policy.
    expert: Vec<Vec<u32>>,
    v_star: f64,
    v_unif: f64,
}

/// The reward features of the module docs: `φ(s, a) = Σ_{s′} T(s, a, s′) e_{s′}`, zero from
/// absorbing cells; `S·A` rows of `S`.
pub fn entry_features(grid: &Gridworld) -> Vec<f64> {
    let m = grid.mdp();
    let (s_n, a_n) = (m.num_states(), m.num_actions());
    let mut f = vec![0.0; s_n * a_n * s_n];
    for s in (0..s_n).filter(|&s| !grid.terminal()[s]) {
        for a in 0..a_n {
            let (to, p) = m.successors(s, a);
            let row = &mut f[(s * a_n + a) * s_n..(s * a_n + a + 1) * s_n];
            for (&s2, &pr) in to.iter().zip(p) {
                row[s2 as usize] += pr;
            }
        }
    }
    f
}

fn problem(params: &ValidGridFamilyParams, seed: u64) -> Result<TrialProblem, CliError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(GRID_STREAM);
    let grid = params.sample(&mut rng)?;
    let fm = grid.mdp();
    let s_n = fm.num_states();
    let mdp = LayeredMdp::from_finite_mdp(fm, s_n, &entry_features(&grid), grid.graph())?;
    let truth = vec![fm.reward_table(); mdp.horizon()];
    let opt = rl_core::backward_induction(fm).map_err(ApprenticeError::from)?;
    let expert: Vec<Vec<u32>> = opt
        .policy
        .rules()
        .iter()
        .map(|p| p.actions().to_vec())
        .collect();
    let v_star = mdp.policy_value(&truth, &expert)?;
    // V^unif = Σ_t γᵗ Σ_{s,a} D^t(s, a) r(s, a) under the uniform policy.
    let uniform: Vec<Vec<f64>> = mdp
        .layers()
        .iter()
        .map(|l| {
            let mut row = vec![0.0; l.num_rows()];
            for w in l.label_offsets().windows(2) {
                let p = 1.0 / (w[1] - w[0]) as f64;
                row[w[0]..w[1]].fill(p);
            }
            row
        })
        .collect();
    let visits = visitation(&mdp, &uniform, mdp.init(), true)?;
    let v_unif = visits
        .iter()
        .zip(&truth)
        .map(|(d, r)| d.iter().zip(r).map(|(x, y)| x * y).sum::<f64>())
        .sum();
    Ok(TrialProblem {
        grid,
        mdp,
        truth,
        expert,
        v_star,
        v_unif,
    })
}

fn draw(rng: &mut ChaCha8Rng, p: &[f64]) -> usize {
    let u: f64 = rng.random();
    let mut acc = 0.0;
    for (k, &x) in p.iter().enumerate() {
        acc += x;
        if u < acc {
            return k;
        }
    }
    // Rounding left u above the total: the last index with mass.
    p.iter().rposition(|&x| x > 0.0).unwrap_or(0)
}

/// `n` demonstrations of the expert (module docs), on the demonstration stream of `seed`.
fn demonstrations(p: &TrialProblem, seed: u64, n: usize) -> Vec<Trajectory> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(DEMO_STREAM);
    let fm = p.grid.mdp();
    (0..n)
        .map(|_| {
            let mut s = draw(&mut rng, fm.init());
            let mut steps = Vec::with_capacity(fm.horizon());
            for t in 0..fm.horizon() {
                let a = p.expert[t][s] as usize;
                steps.push((s as u32, a as u32));
                if t + 1 < fm.horizon() {
                    let (to, pr) = fm.successors(s, a);
                    s = to[draw(&mut rng, pr)] as usize;
                }
            }
            Trajectory { steps }
        })
        .collect()
}

/// The demonstrations cut at their first absorbing cell (AL-MRF's labels, module docs).
fn label_prefixes(grid: &Gridworld, demos: &[Trajectory]) -> Vec<Trajectory> {
    demos
        .iter()
        .map(|tr| Trajectory {
            steps: tr
                .steps
                .iter()
                .copied()
                .take_while(|&(s, _)| !grid.terminal()[s as usize])
                .collect(),
        })
        .collect()
}

/// One trial: per configuration `(method, l2)` and per `n` of `demos`, the raw value of the
/// learned policy; with `V*` and `V^unif`.
struct TrialOutcome {
    v_star: f64,
    v_unif: f64,
    /// `raw[config][k]`: the value with `demos[k]` demonstrations.
    raw: Vec<Vec<f64>>,
    /// Seconds spent per configuration.
    seconds: Vec<f64>,
    /// Per `n`: AL-MRF's labelled (layer, state) pairs, and the state-graph edges of a layer
    /// with both ends labelled (the data of λ).
    labelled: Vec<(usize, usize)>,
}

/// The labelled states of `labels` and the graph edges inside a layer with both ends labelled.
fn label_counts(mdp: &LayeredMdp, labels: &ExpertLabels) -> (usize, usize) {
    let mut edges = 0;
    for (layer, lab) in mdp.layers().iter().zip(&labels.labels) {
        edges += layer
            .graph()
            .edges()
            .filter(|&(i, j, _)| lab[i as usize].is_some() && lab[j as usize].is_some())
            .count();
    }
    (labels.num_labelled(), edges)
}

/// The stationary reading of the demonstrations: every state a demonstration visits (outside the
/// absorbing cells: `labels` are the cut prefixes) is labelled, at every step, with the action
/// first demonstrated there. It assumes the expert's policy does not depend on time — true of
/// the optimal policy away from the horizon, and what makes the MRF's pairwise terms learnable
/// from one trajectory (its states are neighbours of each other, but one per step).
fn stationary_labels(mdp: &LayeredMdp, labels: &[Trajectory]) -> ExpertLabels {
    let n = mdp.layer(0).num_states();
    let mut first: Vec<Option<u32>> = vec![None; n];
    for tr in labels {
        for &(s, a) in &tr.steps {
            first[s as usize].get_or_insert(a);
        }
    }
    ExpertLabels {
        labels: vec![first; mdp.horizon()],
    }
}

fn learn_policy(
    method: IrlMethod,
    l2: f64,
    p: &TrialProblem,
    demos: &[Trajectory],
    labels: &[Trajectory],
) -> Result<Vec<Vec<u32>>, CliError> {
    Ok(match method {
        IrlMethod::MaxEnt => {
            let params = MaxEntParams::new().l2(l2 / demos.len() as f64).check()?;
            MaxEntIrl::learn(&[(&p.mdp, demos)], &params)?
                .plan(&p.mdp)?
                .0
        }
        IrlMethod::AlMrf | IrlMethod::AlMrfLambda0 | IrlMethod::AlMrfStationary => {
            let labels = if method == IrlMethod::AlMrfStationary {
                stationary_labels(&p.mdp, labels)
            } else {
                ExpertLabels::from_trajectories(&p.mdp, labels)?
            };
            AlMrf::learn(&[(&p.mdp, &labels)], &method.almrf(l2)?)?
                .plan(&p.mdp)?
                .policy
        }
    })
}

fn run_trial(
    params: &ValidGridFamilyParams,
    seed: u64,
    demos: &[usize],
    configs: &[(IrlMethod, f64)],
    bar: &ProgressBar,
) -> Result<TrialOutcome, CliError> {
    let p = problem(params, seed)?;
    let max_n = demos.iter().copied().max().unwrap_or(0);
    let all = demonstrations(&p, seed, max_n);
    let prefixes = label_prefixes(&p.grid, &all);
    let labelled = demos
        .iter()
        .map(|&n| {
            let labels = ExpertLabels::from_trajectories(&p.mdp, &prefixes[..n])?;
            Ok(label_counts(&p.mdp, &labels))
        })
        .collect::<Result<Vec<_>, CliError>>()?;
    let mut raw = Vec::with_capacity(configs.len());
    let mut seconds = Vec::with_capacity(configs.len());
    for &(method, l2) in configs {
        let clock = Instant::now();
        let mut row = Vec::with_capacity(demos.len());
        for &n in demos {
            let policy = learn_policy(method, l2, &p, &all[..n], &prefixes[..n])?;
            row.push(p.mdp.policy_value(&p.truth, &policy)?);
            bar.inc(1);
        }
        raw.push(row);
        seconds.push(clock.elapsed().as_secs_f64());
    }
    Ok(TrialOutcome {
        v_star: p.v_star,
        v_unif: p.v_unif,
        raw,
        seconds,
        labelled,
    })
}

/// Runs `seeds.len()` trials in parallel; the results in trial order, or the lowest-numbered
/// trial's error.
fn run_trials(
    label: &str,
    params: &ValidGridFamilyParams,
    seeds: &[u64],
    demos: &[usize],
    configs: &[(IrlMethod, f64)],
) -> Result<Vec<TrialOutcome>, CliError> {
    let bar = progress_bar(label, (seeds.len() * demos.len() * configs.len()) as u64);
    let results: Vec<Result<TrialOutcome, CliError>> = seeds
        .par_iter()
        .map(|&s| run_trial(params, s, demos, configs, &bar))
        .collect();
    bar.finish_and_clear();
    results.into_iter().collect()
}

fn normalised(o: &TrialOutcome, raw: f64) -> Result<f64, CliError> {
    let span = o.v_star - o.v_unif;
    // NaN-safe: a span that is not a number fails too.
    if span.is_nan() || span <= 1e-12 {
        return Err(CliError::Invalid {
            name: "grid",
            reason: format!(
                "the optimal value {} does not exceed the uniform policy's {}: the normalised \
                 value is undefined",
                o.v_star, o.v_unif
            ),
        });
    }
    Ok((raw - o.v_unif) / span)
}

/// A method's measured curve on one family.
struct MethodCurve {
    method: IrlMethod,
    l2: f64,
    /// `norm[k][trial]`, `raw[k][trial]`.
    norm: Vec<Vec<f64>>,
    raw: Vec<Vec<f64>>,
    seconds: f64,
}

impl MethodCurve {
    fn norm_ms(&self) -> Vec<MeanStderr> {
        self.norm.iter().map(|v| MeanStderr::of(v)).collect()
    }
    fn raw_ms(&self) -> Vec<MeanStderr> {
        self.raw.iter().map(|v| MeanStderr::of(v)).collect()
    }
}

/// One family's results.
struct FamilyResult {
    family: GridFamily,
    params: ValidGridFamilyParams,
    curves: Vec<MethodCurve>,
    /// Per method, per l2 of the grid: the mean normalised value on the tuning trials (empty
    /// when not tuned).
    tuning: Vec<Vec<f64>>,
    v_star: Vec<f64>,
    v_unif: Vec<f64>,
    /// Per `n`: the mean labelled states and labelled adjacent pairs over the trials.
    labelled: Vec<(f64, f64)>,
}

fn check_options(opts: &GridworldOptions, trials: usize) -> Result<(), CliError> {
    let bad = |name: &'static str, reason: String| Err(CliError::Invalid { name, reason });
    if trials == 0 {
        return bad("--trials", "at least one trial".into());
    }
    if opts.demos.is_empty() {
        return bad("--demos", "at least one demonstration count".into());
    }
    if let Some(&n) = opts.demos.iter().find(|&&n| n == 0 || n > MAX_DEMOS) {
        return bad(
            "--demos",
            format!("{n}: each count must lie in 1..={MAX_DEMOS}"),
        );
    }
    let mut d = opts.demos.clone();
    d.sort_unstable();
    if d.windows(2).any(|w| w[0] == w[1]) {
        return bad("--demos", "a demonstration count is repeated".into());
    }
    if opts.l2.is_empty() {
        return bad("--l2", "at least one L2 weight".into());
    }
    if let Some(&v) = opts.l2.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
        return bad("--l2", format!("{v}: each weight must be finite and > 0"));
    }
    let mut l = opts.l2.clone();
    l.sort_by(f64::total_cmp);
    if l.windows(2).any(|w| w[0] == w[1]) {
        return bad("--l2", "an L2 weight is repeated".into());
    }
    if opts.l2.len() > 1 && opts.tune_trials == 0 {
        return bad(
            "--tune-trials",
            "choosing among several --l2 values needs at least one tuning trial".into(),
        );
    }
    if let Some(out) = &opts.out
        && out.exists()
        && !out.is_dir()
    {
        return bad(
            "--out",
            format!("{} exists and is not a folder", out.display()),
        );
    }
    Ok(())
}

/// `mfp gridworld --irl` with the run-control flags (crate::runs): the entry point of the command line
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
    let r = gridworld_irl(opts)?;
    Ok(crate::runs::Outcome {
        experiment: "gridworld-irl",
        json: r.json,
        summary: r.summary,
        claims: Vec::new(),
        figures: Vec::new(),
        complete: true,
    })
}

/// `mfp gridworld --irl` (module docs).
pub fn gridworld_irl(opts: &GridworldOptions) -> Result<GridworldResult, CliError> {
    let trials = opts.trials.unwrap_or(if opts.full {
        FULL_TRIALS
    } else {
        DEFAULT_TRIALS
    });
    check_options(opts, trials)?;
    let mut demos = opts.demos.clone();
    demos.sort_unstable();
    let mut l2_grid = opts.l2.clone();
    l2_grid.sort_by(f64::total_cmp);
    let families = opts.family.families();
    let grids: Vec<(GridFamily, ValidGridFamilyParams)> = families
        .iter()
        .map(|&f| Ok((f, GridFamilyParams::new(f, opts.size, opts.size).check()?)))
        .collect::<Result<_, CliError>>()?;
    let seeds: Vec<u64> = (0..trials as u64)
        .map(|i| rl_core::episode_seed(opts.seed, i))
        .collect();
    let tune_seeds: Vec<u64> = (0..opts.tune_trials as u64)
        .map(|i| rl_core::episode_seed(opts.seed ^ TUNING_SALT, i))
        .collect();

    let mut results = Vec::with_capacity(grids.len());
    for (family, params) in &grids {
        let fname = family_name(*family);
        // Tuning: every method at every l2 of the grid on the tuning trials.
        let (chosen, tuning) = if l2_grid.len() > 1 {
            let configs: Vec<(IrlMethod, f64)> = METHODS
                .iter()
                .flat_map(|&m| l2_grid.iter().map(move |&l| (m, l)))
                .collect();
            let outcomes = run_trials(
                &format!("{fname} tuning"),
                params,
                &tune_seeds,
                &demos,
                &configs,
            )?;
            let mut chosen = Vec::with_capacity(METHODS.len());
            let mut table = Vec::with_capacity(METHODS.len());
            for (mi, _) in METHODS.iter().enumerate() {
                let mut means = Vec::with_capacity(l2_grid.len());
                for li in 0..l2_grid.len() {
                    let c = mi * l2_grid.len() + li;
                    let mut vals = Vec::new();
                    for o in &outcomes {
                        for &r in &o.raw[c] {
                            vals.push(normalised(o, r)?);
                        }
                    }
                    means.push(vals.iter().sum::<f64>() / vals.len() as f64);
                }
                let best = (0..means.len()).fold(0, |b, k| if means[k] > means[b] { k } else { b });
                chosen.push(l2_grid[best]);
                table.push(means);
            }
            (chosen, table)
        } else {
            (vec![l2_grid[0]; METHODS.len()], Vec::new())
        };
        let configs: Vec<(IrlMethod, f64)> = METHODS
            .iter()
            .copied()
            .zip(chosen.iter().copied())
            .collect();
        let outcomes = run_trials(fname, params, &seeds, &demos, &configs)?;
        let mut curves = Vec::with_capacity(configs.len());
        for (c, &(method, l2)) in configs.iter().enumerate() {
            let mut norm = vec![Vec::with_capacity(trials); demos.len()];
            let mut raw = vec![Vec::with_capacity(trials); demos.len()];
            for o in &outcomes {
                for (k, &r) in o.raw[c].iter().enumerate() {
                    norm[k].push(normalised(o, r)?);
                    raw[k].push(r);
                }
            }
            curves.push(MethodCurve {
                method,
                l2,
                norm,
                raw,
                seconds: outcomes.iter().map(|o| o.seconds[c]).sum(),
            });
        }
        results.push(FamilyResult {
            family: *family,
            params: *params,
            curves,
            tuning,
            labelled: (0..demos.len())
                .map(|k| {
                    let n = outcomes.len() as f64;
                    let (a, b) = outcomes.iter().fold((0, 0), |(a, b), o| {
                        (a + o.labelled[k].0, b + o.labelled[k].1)
                    });
                    (a as f64 / n, b as f64 / n)
                })
                .collect(),
            v_star: outcomes.iter().map(|o| o.v_star).collect(),
            v_unif: outcomes.iter().map(|o| o.v_unif).collect(),
        });
    }

    let mut methods = Map::new();
    let mut summary_methods = Map::new();
    for f in &results {
        for c in &f.curves {
            let key = format!("{}/{}", family_name(f.family), c.method.name());
            let ms = c.norm_ms();
            methods.insert(
                key.clone(),
                json!({
                    "demos": demos,
                    "mean_value": ms.iter().map(|m| m.mean).collect::<Vec<_>>(),
                    "stderr": ms.iter().map(|m| m.stderr).collect::<Vec<_>>(),
                }),
            );
            let per_n: Map<String, Value> = demos
                .iter()
                .zip(&ms)
                .map(|(n, m)| (n.to_string(), json!(experiment::fmt_ms(m, 3))))
                .collect();
            summary_methods.insert(
                key,
                json!({
                    "normalised_value_by_demos": per_n,
                    "l2": c.l2,
                    "wall_seconds": (c.seconds * 10.0).round() / 10.0,
                }),
            );
        }
    }
    let json = json!({
        "experiment": "gridworld-irl",
        "trials": trials,
        "demos": demos,
        "seed": opts.seed,
        "size": opts.size,
        "families": families.iter().map(|&f| family_name(f)).collect::<Vec<_>>(),
        "methods": Value::Object(methods),
    });
    let mut summary = json!({
        "experiment": "gridworld-irl",
        "trials": trials,
        "measure": "normalised value (1 = optimal, 0 = uniform random policy)",
        "methods": Value::Object(summary_methods),
    });
    if let Some(out) = &opts.out {
        write_outputs(out, opts, trials, &demos, &l2_grid, &json, &results)?;
        summary["out"] = json!(out.display().to_string());
    }
    Ok(GridworldResult { json, summary })
}

/// The paired comparison of two methods' per-trial normalised values at each `n`: `(mean
/// difference, its standard error, verdict)` with the verdict +1 (first better), −1, or 0, by
/// the rule of [`crate::experiment`].
fn paired(a: &MethodCurve, b: &MethodCurve) -> Vec<(f64, f64, i8)> {
    a.norm
        .iter()
        .zip(&b.norm)
        .map(|(x, y)| {
            let d: Vec<f64> = x.iter().zip(y).map(|(p, q)| p - q).collect();
            let m = MeanStderr::of(&d);
            let verdict = if m.stderr > 0.0 {
                let z = m.mean / m.stderr;
                if z > experiment::SIGNIFICANCE {
                    1
                } else if z < -experiment::SIGNIFICANCE {
                    -1
                } else {
                    0
                }
            } else if m.mean > 0.0 {
                1
            } else if m.mean < 0.0 {
                -1
            } else {
                0
            };
            (m.mean, m.stderr, verdict)
        })
        .collect()
}

fn write_outputs(
    out: &Path,
    opts: &GridworldOptions,
    trials: usize,
    demos: &[usize],
    l2_grid: &[f64],
    json: &Value,
    results: &[FamilyResult],
) -> Result<(), CliError> {
    std::fs::create_dir_all(out).map_err(|source| CliError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let mut metrics = json.clone();
    let mut detail = Map::new();
    for f in results {
        let fname = family_name(f.family);
        for (mi, c) in f.curves.iter().enumerate() {
            let raw = c.raw_ms();
            detail.insert(
                format!("{fname}/{}", c.method.name()),
                json!({
                    "l2": c.l2,
                    "mean_raw_value": raw.iter().map(|m| m.mean).collect::<Vec<_>>(),
                    "raw_stderr": raw.iter().map(|m| m.stderr).collect::<Vec<_>>(),
                    "per_trial_value": c.norm,
                    "per_trial_raw_value": c.raw,
                    "tuning_mean_value": f.tuning.get(mi),
                    "wall_seconds": c.seconds,
                }),
            );
        }
        detail.insert(
            format!("{fname}/reference"),
            json!({
                "optimal_value": f.v_star,
                "uniform_value": f.v_unif,
                "mean_labelled_states": f.labelled.iter().map(|l| l.0).collect::<Vec<_>>(),
                "mean_labelled_adjacent_pairs": f.labelled.iter().map(|l| l.1).collect::<Vec<_>>(),
            }),
        );
    }
    metrics["details"] = Value::Object(detail);
    let mut method_params = Map::new();
    for f in results {
        for c in &f.curves {
            method_params.insert(
                format!("{}/{}", family_name(f.family), c.method.name()),
                json!(c.method.describe(c.l2)?),
            );
        }
    }
    metrics["config"] = json!({
        "run": {
            "trials": trials, "seed": opts.seed, "size": opts.size, "full": opts.full,
            "demos": demos, "l2_grid": l2_grid, "tune_trials": opts.tune_trials,
        },
        "families": results.iter().map(|f| (family_name(f.family).to_string(),
            json!(format!("{:?}", f.params.params())))).collect::<Map<String, Value>>(),
        "methods": method_params,
        "command": command_line(),
    });
    metrics["versions"] = versions();
    write_json(&out.join("metrics.json"), &metrics)?;

    let xs: Vec<f64> = demos.iter().map(|&n| n as f64).collect();
    for f in results {
        let fname = family_name(f.family);
        let mut chart = Chart::new(
            format!(
                "Gridworld IRL ({fname} family, {0} × {0}): value of the learned policy, \
                 {trials} trials, mean ± 1 s.e.",
                opts.size
            ),
            "demonstrations",
            "normalised value (1 = optimal, 0 = uniform)",
        );
        for c in &f.curves {
            let ms = c.norm_ms();
            chart = chart.with_series(Series::new(
                c.method.name(),
                xs.clone(),
                ms.iter().map(|m| m.mean).collect(),
                ms.iter().map(|m| m.stderr).collect(),
            ));
        }
        chart.write(out, &format!("irl_{fname}"))?;
    }

    let mut sections: Vec<(String, Vec<(&str, TomlValue)>)> = vec![(
        "run".into(),
        vec![
            ("irl", TomlValue::Bool(true)),
            ("trials", TomlValue::Int(trials as u64)),
            ("seed", TomlValue::Int(opts.seed)),
            ("size", TomlValue::Int(opts.size as u64)),
            ("full", TomlValue::Bool(opts.full)),
            (
                "demos",
                TomlValue::Floats(demos.iter().map(|&n| n as f64).collect()),
            ),
            ("l2_grid", TomlValue::Floats(l2_grid.to_vec())),
            ("tune_trials", TomlValue::Int(opts.tune_trials as u64)),
        ],
    )];
    for f in results {
        let mut entries = vec![
            ("family", TomlValue::Str(family_name(f.family).into())),
            ("params", TomlValue::Str(format!("{:?}", f.params.params()))),
        ];
        for c in &f.curves {
            entries.push((c.method.name(), TomlValue::Str(c.method.describe(c.l2)?)));
        }
        sections.push((format!("family_{}", family_name(f.family)), entries));
    }
    let borrowed: Vec<(&str, Vec<(&str, TomlValue)>)> = sections
        .iter()
        .map(|(n, e)| (n.as_str(), e.clone()))
        .collect();
    let toml = experiment::toml_document(
        &format!(
            "mfp gridworld --irl: every parameter of this run.\ncommand: {}\nmfp {}",
            command_line(),
            env!("CARGO_PKG_VERSION")
        ),
        &borrowed,
    );
    write_atomic(&out.join("config.toml"), toml.as_bytes())?;
    write_atomic(
        &out.join("report.md"),
        report(opts, trials, demos, l2_grid, results).as_bytes(),
    )?;
    Ok(())
}

fn verdict_text(diff: f64, se: f64, v: i8, a: &str, b: &str) -> String {
    let numbers = format!("{diff:+.3} ± {se:.3}");
    match v {
        1 => format!("`{a}` above `{b}` ({numbers})"),
        -1 => format!("`{a}` below `{b}` ({numbers})"),
        _ => format!("no clear difference ({numbers})"),
    }
}

fn report(
    opts: &GridworldOptions,
    trials: usize,
    demos: &[usize],
    l2_grid: &[f64],
    results: &[FamilyResult],
) -> String {
    use std::fmt::Write as _;
    let mut md = String::new();
    let tuned = l2_grid.len() > 1;
    let _ = writeln!(
        md,
        "# Gridworlds: apprenticeship learning, AL-MRF against MaxEnt IRL\n\n\
         Command: `{}`\n\n\
         {trials} trials (one seeded {side} × {side} grid each, shared by every method), seed {}; \
         demonstrations of the optimal policy, n ∈ {{{}}} (the first n of one draw per trial). \
         The measure is the value of the learned policy under the true reward from the initial \
         distribution, normalised as (V^π − V^unif)/(V* − V^unif): 1 is the optimal policy, 0 \
         the uniformly random one. Mean ± standard error over trials. {} Figures: {}; numbers: \
         `metrics.json`; parameters: `config.toml`.\n",
        command_line(),
        opts.seed,
        demos
            .iter()
            .map(|n| n.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        if tuned {
            format!(
                "Each method's L2 weight was chosen from {{{}}} on {} separate tuning trials \
                 (the same budget for every method; the same weight is the same prior against \
                 the total log-likelihood of the demonstrations).",
                l2_grid
                    .iter()
                    .map(|v| v.to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
                opts.tune_trials
            )
        } else {
            format!(
                "Every method ran with the L2 weight {} (no tuning).",
                l2_grid[0]
            )
        },
        results
            .iter()
            .map(|f| format!("`irl_{}.svg`", family_name(f.family)))
            .collect::<Vec<_>>()
            .join(", "),
        side = opts.size,
    );
    for f in results {
        let fname = family_name(f.family);
        let _ = writeln!(md, "## The {fname} family\n");
        let mut headers = vec!["n".to_string()];
        for c in &f.curves {
            headers.push(format!("`{}` (l2 = {})", c.method.name(), c.l2));
        }
        let header_refs: Vec<&str> = headers.iter().map(String::as_str).collect();
        let norm: Vec<Vec<MeanStderr>> = f.curves.iter().map(MethodCurve::norm_ms).collect();
        let raw: Vec<Vec<MeanStderr>> = f.curves.iter().map(MethodCurve::raw_ms).collect();
        let rows: Vec<Vec<String>> = demos
            .iter()
            .enumerate()
            .map(|(k, n)| {
                let mut row = vec![n.to_string()];
                for (nm, rw) in norm.iter().zip(&raw) {
                    row.push(format!(
                        "{} (raw {})",
                        experiment::fmt_ms(&nm[k], 3),
                        experiment::fmt_ms(&rw[k], 3)
                    ));
                }
                row
            })
            .collect();
        let _ = writeln!(md, "Normalised value (raw value in brackets):\n");
        md.push_str(&markdown_table(&header_refs, &rows));
        let vs = MeanStderr::of(&f.v_star);
        let vu = MeanStderr::of(&f.v_unif);
        let _ = writeln!(
            md,
            "\nReference values: V* = {}, V^unif = {}. AL-MRF's labels (mean over trials): {}.\n",
            experiment::fmt_ms(&vs, 3),
            experiment::fmt_ms(&vu, 3),
            demos
                .iter()
                .zip(&f.labelled)
                .map(|(n, (a, b))| format!(
                    "n = {n}: {a:.1} labelled states, {b:.1} labelled pairs adjacent in their layer"
                ))
                .collect::<Vec<_>>()
                .join("; ")
        );
        if !f.tuning.is_empty() {
            let mut th = vec!["method".to_string()];
            th.extend(l2_grid.iter().map(|v| format!("l2 = {v}")));
            let th_refs: Vec<&str> = th.iter().map(String::as_str).collect();
            let trows: Vec<Vec<String>> = f
                .curves
                .iter()
                .zip(&f.tuning)
                .map(|(c, means)| {
                    let mut r = vec![format!("`{}`", c.method.name())];
                    r.extend(means.iter().map(|m| format!("{m:.3}")));
                    r
                })
                .collect();
            let _ = writeln!(
                md,
                "Tuning (mean normalised value over the tuning trials and every n):\n"
            );
            md.push_str(&markdown_table(&th_refs, &trows));
            md.push('\n');
        }
        let find = |m: IrlMethod| f.curves.iter().find(|c| c.method == m);
        if let (Some(al), Some(me)) = (find(IrlMethod::AlMrf), find(IrlMethod::MaxEnt)) {
            let _ = writeln!(
                md,
                "### AL-MRF against MaxEnt IRL (paired differences of the normalised value)\n"
            );
            let pairs = paired(al, me);
            let lam0 = find(IrlMethod::AlMrfLambda0).map(|l| paired(al, l));
            let mut h = vec!["n", "al-mrf − maxent-irl"];
            if lam0.is_some() {
                h.push("al-mrf − al-mrf-lambda0");
            }
            let vrows: Vec<Vec<String>> = demos
                .iter()
                .enumerate()
                .map(|(k, n)| {
                    let (d, se, v) = pairs[k];
                    let mut r = vec![
                        n.to_string(),
                        verdict_text(d, se, v, "al-mrf", "maxent-irl"),
                    ];
                    if let Some(l) = &lam0 {
                        let (d, se, v) = l[k];
                        r.push(verdict_text(d, se, v, "al-mrf", "al-mrf-lambda0"));
                    }
                    r
                })
                .collect();
            md.push_str(&markdown_table(&h, &vrows));
            // The target, from the same numbers.
            let small: Vec<usize> = (0..demos.len()).filter(|&k| demos[k] <= 5).collect();
            if f.family == GridFamily::Smooth && !small.is_empty() {
                let al_ms = al.norm_ms();
                let me_ms = me.norm_ms();
                let above: Vec<String> = small
                    .iter()
                    .filter(|&&k| al_ms[k].mean > me_ms[k].mean)
                    .map(|&k| demos[k].to_string())
                    .collect();
                let clear: Vec<String> = small
                    .iter()
                    .filter(|&&k| pairs[k].2 == 1)
                    .map(|&k| demos[k].to_string())
                    .collect();
                let all_above = above.len() == small.len();
                let _ = writeln!(
                    md,
                    "\n**The target** (AL-MRF's value strictly above MaxEnt IRL's with ≤ 5 \
                     demonstrations on the smooth family): {}. AL-MRF's mean is above at n ∈ \
                     {{{}}} of {{{}}}, clearly (paired, {} s.e.) at n ∈ {{{}}}.",
                    if all_above && clear.len() == small.len() {
                        "met, with every difference clear"
                    } else if all_above {
                        "met in the means, but not every difference is clear"
                    } else {
                        "not met"
                    },
                    above.join(", "),
                    small
                        .iter()
                        .map(|&k| demos[k].to_string())
                        .collect::<Vec<_>>()
                        .join(", "),
                    experiment::SIGNIFICANCE,
                    clear.join(", ")
                );
            }
        }
        md.push('\n');
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The true reward of both families is `θ*·φ` with `θ*` the entry rewards: the features
    /// can represent it exactly.
    #[test]
    fn entry_features_represent_the_true_reward() {
        for family in [GridFamily::Smooth, GridFamily::Rough] {
            let params = GridFamilyParams::new(family, 5, 5).check().unwrap();
            let grid = params.sample(&mut ChaCha8Rng::seed_from_u64(3)).unwrap();
            let f = entry_features(&grid);
            let s_n = grid.num_states();
            let theta = grid.entry_rewards();
            let r = grid.mdp().reward_table();
            for (row, &want) in f.chunks(s_n).zip(&r) {
                let got: f64 = row.iter().zip(theta).map(|(a, b)| a * b).sum();
                assert!((got - want).abs() < 1e-12, "{got} vs {want}");
            }
        }
    }

    /// The optimal policy scores 1 and the demonstrations follow it through the dynamics.
    #[test]
    fn expert_is_optimal_and_demonstrations_are_valid() {
        let params = GridFamilyParams::new(GridFamily::Smooth, 4, 4)
            .check()
            .unwrap();
        let p = problem(&params, 9).unwrap();
        assert!(p.v_star > p.v_unif);
        let demos = demonstrations(&p, 9, 4);
        for tr in &demos {
            tr.check(&p.mdp).unwrap();
            assert_eq!(tr.steps.len(), p.mdp.horizon());
            for (t, &(s, a)) in tr.steps.iter().enumerate() {
                assert_eq!(a, p.expert[t][s as usize]);
            }
        }
        let prefixes = label_prefixes(&p.grid, &demos);
        for tr in &prefixes {
            assert!(
                tr.steps
                    .iter()
                    .all(|&(s, _)| !p.grid.terminal()[s as usize])
            );
        }
    }
}
