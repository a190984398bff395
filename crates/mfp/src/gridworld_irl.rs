//! `mfp gridworld --irl`: apprenticeship learning on the gridworld families (docs/design.md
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
//!   otherwise. Our target (AL-MRF strictly above MaxEnt IRL on the smooth family with
//!   at most 5 demonstrations) is checked from the same numbers.
//! - **Defaults**: 10 trials (`--full`: 50), both families, 8 × 8, `--demos 1,2,3,5,10`.
//!   Trials run in parallel (rayon); each trial is computed from its seed alone and the results
//!   are collected in trial order, so a run is bit-identical whatever the thread count.
//!
//! # Runs (crate::runs)
//! Every trial is a *unit* computed through [`RunContext::unit`] and stored with `--out`:
//! `<family>/tune/<i>` (tuning trial `i`: every method at every `l2` of the grid) and
//! `<family>/trial/<i>` (measured trial `i`: every method at its chosen `l2`), each holding
//! that trial's values of every method and `n`. `--shard I/N` runs the measured trials of
//! slice `I` ([`RunContext::trials`]) — and every tuning trial, in every shard, since the chosen
//! `l2` depends on all of them: their stored bytes agree from shard to shard (they carry no
//! timings), which `mfp merge` checks. Trial `i` is seeded by `rl_core::episode_seed(seed, i)`
//! whatever the shard, so a merged run's `metrics.json`, figures and models are byte for byte
//! those of the unsharded run. `--resume` computes only the units not yet stored.
//!
//! # Claims (report.md, [`Outcome::claims`])
//! From the per-trial normalised values, paired by trial, by the rule of [`crate::experiment`]
//! (a difference beyond [`experiment::SIGNIFICANCE`] standard errors): the paper's
//! apprenticeship claim (§4, §5.2) that AL-MRF needs fewer demonstrations than MaxEnt IRL where
//! the expert's policy is smooth — each trial's mean over the *few* demonstration counts
//! (`n ≤` [`FEW_DEMOS`], or the smallest count when none is) of AL-MRF's value minus MaxEnt
//! IRL's on the smooth family; that the advantage comes from the smoothness, so that it is
//! smaller on the non-smooth family (the two families' mean paired differences, independent
//! grids); and that the MRF term helps (AL-MRF against its λ = 0 ablation on the smooth family,
//! each trial's mean over every `n`). A claim whose family was not run is left out.
//!
//! # Files (`--out DIR`)
//! - `metrics.json`: the `--json` object plus raw values, per-trial values, the tuning table,
//!   the chosen `l2`, the claims, every parameter (`"parameters"`) and the versions. It depends
//!   on the config and the stored units alone: no timing, no command line.
//! - `irl_<family>.svg` and `.png`: normalised value against `n`, one line per method with ±1
//!   s.e. bands.
//! - `models/<family>/<method>.mfpm`: what each method learned on trial 0 of the family, for
//!   every `n` ([`SavedIrlModel`], an [`rl_core::persist`] file): AL-MRF's weights, MaxEnt
//!   IRL's reward weights, each with its planned policy and that policy's value.
//! - `config.toml` (the run's canonical config, [`runs::canonical_config`], readable back with
//!   `--config`), `parameters.toml` (every parameter of every method), `timings.json` (the
//!   command line, this invocation's wall time, the units computed and loaded, per method the
//!   seconds of each trial), `report.md` (tables, verdicts, the paper's claims, timings), and
//!   the stored units under `trials/` with `manifest.json`.
//!
//! A part (`--shard`) writes only its units and the manifest. Nothing is written when an
//! argument is invalid.

use std::path::{Path, PathBuf};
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
use rl_core::persist::Persist;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};

use crate::commands::{CliError, write_atomic};
use crate::experiment::{
    self, TomlValue, command_line, markdown_table, progress_bar, versions, write_json,
};
use crate::gridworld::{GridworldOptions, GridworldResult};
use crate::plot::{Chart, Series};
use crate::runs::{self, Claim, MODEL_EXT, MODELS_DIR, Outcome, RunArgs, RunContext, Verdict};

/// The experiment's name in run folders, manifests and reports.
pub const EXPERIMENT: &str = "gridworld-irl";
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
/// "Few demonstrations" in the claims (module docs): the counts `n ≤ FEW_DEMOS` ("5 or
/// fewer").
pub const FEW_DEMOS: usize = 5;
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
    /// The name in JSON, reports and model files.
    pub fn name(self) -> &'static str {
        match self {
            IrlMethod::AlMrf => "al-mrf",
            IrlMethod::MaxEnt => "maxent-irl",
            IrlMethod::AlMrfLambda0 => "al-mrf-lambda0",
            IrlMethod::AlMrfStationary => "al-mrf-stationary",
        }
    }

    /// The hyper-parameters at `l2`, printed (for `parameters.toml`).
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

fn family_from_name(name: &str) -> Option<GridFamily> {
    [GridFamily::Smooth, GridFamily::Rough]
        .into_iter()
        .find(|&f| family_name(f) == name)
}

/// One trial's grid as the learners see it, with the references of the normalised value.
#[derive(Debug, Clone)]
pub struct TrialProblem {
    /// The grid.
    pub grid: Gridworld,
    /// Its layered MDP with the reward features of the module docs.
    pub mdp: LayeredMdp,
    /// The true row rewards of every layer.
    pub truth: Vec<Vec<f64>>,
    /// The expert's (optimal) policy, `expert[t][s]`.
    pub expert: Vec<Vec<u32>>,
    /// `V*`: the optimal policy's value from the initial distribution.
    pub v_star: f64,
    /// `V^unif`: the uniformly random policy's value.
    pub v_unif: f64,
}

impl TrialProblem {
    /// The value `V^π` of `policy` (`policy[t][s]`) under the true reward from the initial
    /// distribution, exact on the known MDP.
    pub fn value(&self, policy: &[Vec<u32>]) -> Result<f64, CliError> {
        Ok(self.mdp.policy_value(&self.truth, policy)?)
    }

    /// `(V^π − V^unif) / (V* − V^unif)` of a raw value (module docs).
    pub fn normalised(&self, raw: f64) -> Result<f64, CliError> {
        normalised(self.v_star, self.v_unif, raw)
    }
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

/// The problem of the trial seeded `seed` on a grid of `params` (module docs, "Grids").
pub fn problem(params: &ValidGridFamilyParams, seed: u64) -> Result<TrialProblem, CliError> {
    // The grid `mfp gridworld` draws for this trial seed: trial `i` meets the same grid in both.
    let grid = crate::gridworld::trial_grid(params, seed)?;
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

/// What a method learned, in a form that plans again: AL-MRF's model, or MaxEnt IRL's reward
/// weights. Neither holds a timing, so a saved model is the same bytes on every machine.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum LearnedModel {
    /// An AL-MRF model (its weights `w = (θ, λ, μ)` and switches; the learning report, which
    /// holds wall time, is not kept): plans with Algorithm 2 ([`AlMrf::plan`]).
    AlMrf(Box<AlMrf>),
    /// MaxEnt IRL's reward weights θ (reward `θ·φ`): plans by hard backward induction
    /// ([`MaxEntIrl::plan`]).
    MaxEntReward {
        /// θ, one weight per reward feature (per cell).
        theta: Vec<f64>,
    },
}

impl LearnedModel {
    /// The policy `policy[t][s]` the model plans on `mdp`.
    pub fn plan(&self, mdp: &LayeredMdp) -> Result<Vec<Vec<u32>>, CliError> {
        Ok(match self {
            LearnedModel::AlMrf(m) => m.plan(mdp)?.policy,
            LearnedModel::MaxEntReward { theta } => {
                MaxEntIrl::from_theta(theta.clone()).plan(mdp)?.0
            }
        })
    }
}

/// One learning of a [`SavedIrlModel`]: from the first `demos` demonstrations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedFit {
    /// The number of demonstrations `n`.
    pub demos: usize,
    /// What was learned.
    pub model: LearnedModel,
    /// The policy planned from it, `policy[t][s]`.
    pub policy: Vec<Vec<u32>>,
    /// That policy's raw value `V^π` under the true reward (the value reported for this trial
    /// in `metrics.json`, `"per_trial_raw_value"`).
    pub value: f64,
}

/// What one method learned on one trial's grid, for every demonstration count: the file
/// `models/<family>/<method>.mfpm` (module docs, "Files"). The grid is rebuilt from `family`,
/// `size` and `seed` ([`SavedIrlModel::problem`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SavedIrlModel {
    /// The family, `smooth` or `nonsmooth`.
    pub family: String,
    /// The grid side `W`.
    pub size: usize,
    /// The trial (its global index).
    pub trial: usize,
    /// The trial's seed, `rl_core::episode_seed(run seed, trial)`.
    pub seed: u64,
    /// The method's name ([`IrlMethod::name`]).
    pub method: String,
    /// The method's L2 weight in this run.
    pub l2: f64,
    /// One learning per demonstration count, in increasing `n`.
    pub fits: Vec<LearnedFit>,
}

impl Persist for SavedIrlModel {
    const KIND: &'static str = "mfp::gridworld_irl::SavedIrlModel";
    const VERSION: u32 = 1;
}

impl SavedIrlModel {
    /// The trial's problem, rebuilt from the family, size and seed: the MDP to plan on, the
    /// true reward to value the plan with.
    pub fn problem(&self) -> Result<TrialProblem, CliError> {
        let family = family_from_name(&self.family).ok_or_else(|| CliError::Invalid {
            name: "family",
            reason: format!(
                "`{}` is not a gridworld family (smooth, nonsmooth)",
                self.family
            ),
        })?;
        let params = GridFamilyParams::new(family, self.size, self.size).check()?;
        problem(&params, self.seed)
    }
}

/// One trial (a unit): per configuration `(method, l2)` and per `n` of `demos`, the raw value of
/// the learned policy; with `V*` and `V^unif`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct TrialOutcome {
    v_star: f64,
    v_unif: f64,
    /// `raw[config][k]`: the value with `demos[k]` demonstrations.
    raw: Vec<Vec<f64>>,
    /// Per `n`: AL-MRF's labelled (layer, state) pairs, and the state-graph edges of a layer
    /// with both ends labelled (the data of λ).
    labelled: Vec<(usize, usize)>,
    /// Seconds spent per configuration; empty for a tuning trial (every shard computes those,
    /// and their stored bytes must agree).
    seconds: Vec<f64>,
    /// What each configuration learned, for measured trial 0 (the saved models); empty
    /// otherwise.
    models: Vec<SavedIrlModel>,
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

/// Learns with `method` and plans: the policy and what was learned.
fn learn_policy(
    method: IrlMethod,
    l2: f64,
    p: &TrialProblem,
    demos: &[Trajectory],
    labels: &[Trajectory],
) -> Result<(Vec<Vec<u32>>, LearnedModel), CliError> {
    Ok(match method {
        IrlMethod::MaxEnt => {
            let params = MaxEntParams::new().l2(l2 / demos.len() as f64).check()?;
            let learned = MaxEntIrl::learn(&[(&p.mdp, demos)], &params)?;
            let policy = learned.plan(&p.mdp)?.0;
            (
                policy,
                LearnedModel::MaxEntReward {
                    theta: learned.theta().to_vec(),
                },
            )
        }
        IrlMethod::AlMrf | IrlMethod::AlMrfLambda0 | IrlMethod::AlMrfStationary => {
            let labels = if method == IrlMethod::AlMrfStationary {
                stationary_labels(&p.mdp, labels)
            } else {
                ExpertLabels::from_trajectories(&p.mdp, labels)?
            };
            let params = method.almrf(l2)?;
            let learned = AlMrf::learn(&[(&p.mdp, &labels)], &params)?;
            let policy = learned.plan(&p.mdp)?.policy;
            // The same model without its report (wall time): plans the same policy.
            let kept = AlMrf::from_weights(learned.dim(), &params, learned.weights().to_vec())?;
            (policy, LearnedModel::AlMrf(Box::new(kept)))
        }
    })
}

/// What a trial unit records besides the values.
#[derive(Debug, Clone, Copy)]
struct Record {
    /// Seconds per configuration (measured trials only).
    timed: bool,
    /// The learned models (measured trial 0).
    models: bool,
}

/// The trial's identity: family, grid side, global index, seed.
#[derive(Debug, Clone, Copy)]
struct TrialId {
    family: GridFamily,
    size: usize,
    index: usize,
    seed: u64,
}

fn run_trial(
    params: &ValidGridFamilyParams,
    id: TrialId,
    demos: &[usize],
    configs: &[(IrlMethod, f64)],
    record: Record,
    bar: &ProgressBar,
) -> Result<TrialOutcome, CliError> {
    let p = problem(params, id.seed)?;
    let max_n = demos.iter().copied().max().unwrap_or(0);
    let all = demonstrations(&p, id.seed, max_n);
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
    let mut models = Vec::new();
    for &(method, l2) in configs {
        let clock = Instant::now();
        let mut row = Vec::with_capacity(demos.len());
        let mut fits = Vec::new();
        for &n in demos {
            let (policy, model) = learn_policy(method, l2, &p, &all[..n], &prefixes[..n])?;
            let value = p.value(&policy)?;
            row.push(value);
            if record.models {
                fits.push(LearnedFit {
                    demos: n,
                    model,
                    policy,
                    value,
                });
            }
            bar.inc(1);
        }
        raw.push(row);
        if record.timed {
            seconds.push(clock.elapsed().as_secs_f64());
        }
        if record.models {
            models.push(SavedIrlModel {
                family: family_name(id.family).to_string(),
                size: id.size,
                trial: id.index,
                seed: id.seed,
                method: method.name().to_string(),
                l2,
                fits,
            });
        }
    }
    Ok(TrialOutcome {
        v_star: p.v_star,
        v_unif: p.v_unif,
        raw,
        labelled,
        seconds,
        models,
    })
}

/// The trials `ids` of one family as the units `<family>/<kind>/<i>` of `ctx`, in parallel:
/// loaded when stored (resume, merge), computed otherwise. The results in the order of `ids`,
/// or the first trial's error in that order.
fn run_units(
    ctx: &RunContext,
    kind: &str,
    params: &ValidGridFamilyParams,
    ids: &[TrialId],
    demos: &[usize],
    configs: &[(IrlMethod, f64)],
    timed: bool,
) -> Result<Vec<TrialOutcome>, CliError> {
    let Some(first) = ids.first() else {
        return Ok(Vec::new());
    };
    let fname = family_name(first.family);
    let per_trial = (demos.len() * configs.len()) as u64;
    let bar = progress_bar(&format!("{fname} {kind}"), ids.len() as u64 * per_trial);
    let results: Vec<Result<TrialOutcome, CliError>> = ids
        .par_iter()
        .map(|&id| {
            let record = Record {
                timed,
                models: timed && id.index == 0,
            };
            let mut computed = false;
            let o = ctx.unit(&format!("{fname}/{kind}/{}", id.index), || {
                computed = true;
                run_trial(params, id, demos, configs, record, &bar)
            });
            if !computed {
                bar.inc(per_trial);
            }
            o
        })
        .collect();
    bar.finish_and_clear();
    results.into_iter().collect()
}

fn normalised(v_star: f64, v_unif: f64, raw: f64) -> Result<f64, CliError> {
    let span = v_star - v_unif;
    // NaN-safe: a span that is not a number fails too.
    if span.is_nan() || span <= 1e-12 {
        return Err(CliError::Invalid {
            name: "grid",
            reason: format!(
                "the optimal value {v_star} does not exceed the uniform policy's {v_unif}: the \
                 normalised value is undefined"
            ),
        });
    }
    Ok((raw - v_unif) / span)
}

/// A method's measured curve on one family.
struct MethodCurve {
    method: IrlMethod,
    l2: f64,
    /// `norm[k][trial]`, `raw[k][trial]`.
    norm: Vec<Vec<f64>>,
    raw: Vec<Vec<f64>>,
    /// Seconds per trial (as stored with each trial).
    seconds: Vec<f64>,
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
    /// What trial 0 learned, per method.
    models: Vec<SavedIrlModel>,
}

/// The checked options of a run.
struct Setup {
    trials: usize,
    demos: Vec<usize>,
    l2_grid: Vec<f64>,
    grids: Vec<(GridFamily, ValidGridFamilyParams)>,
}

fn check_options(opts: &GridworldOptions) -> Result<Setup, CliError> {
    let bad = |name: &'static str, reason: String| Err(CliError::Invalid { name, reason });
    let trials = opts.trials.unwrap_or(if opts.full {
        FULL_TRIALS
    } else {
        DEFAULT_TRIALS
    });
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
    let mut demos = opts.demos.clone();
    demos.sort_unstable();
    if demos.windows(2).any(|w| w[0] == w[1]) {
        return bad("--demos", "a demonstration count is repeated".into());
    }
    if opts.l2.is_empty() {
        return bad("--l2", "at least one L2 weight".into());
    }
    if let Some(&v) = opts.l2.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
        return bad("--l2", format!("{v}: each weight must be finite and > 0"));
    }
    let mut l2_grid = opts.l2.clone();
    l2_grid.sort_by(f64::total_cmp);
    if l2_grid.windows(2).any(|w| w[0] == w[1]) {
        return bad("--l2", "an L2 weight is repeated".into());
    }
    if opts.l2.len() > 1 && opts.tune_trials == 0 {
        return bad(
            "--tune-trials",
            "choosing among several --l2 values needs at least one tuning trial".into(),
        );
    }
    if let Some(out) = &opts.out {
        runs::check_out(out)?;
    }
    let grids = opts
        .family
        .families()
        .iter()
        .map(|&f| Ok((f, GridFamilyParams::new(f, opts.size, opts.size).check()?)))
        .collect::<Result<_, CliError>>()?;
    Ok(Setup {
        trials,
        demos,
        l2_grid,
        grids,
    })
}

/// `mfp gridworld --irl` with the run-control flags ([`crate::runs`]): the entry point of the
/// command line, of `mfp reproduce` and of `mfp merge` (module docs).
pub fn run(opts: &GridworldOptions, args: &RunArgs) -> Result<Outcome, CliError> {
    let setup = check_options(opts)?;
    let ctx = RunContext::open(
        EXPERIMENT,
        &runs::canonical_config(EXPERIMENT, opts),
        opts.out.as_deref(),
        args,
    )?;
    let clock = Instant::now();
    let Setup {
        trials,
        demos,
        l2_grid,
        grids,
    } = &setup;
    let mut units = 0;
    let mut ran = Vec::with_capacity(grids.len());
    for &(family, params) in grids {
        // Tuning: every method at every l2 of the grid on every tuning trial, in every
        // invocation (the choice depends on all of them).
        let (chosen, tuning) = if l2_grid.len() > 1 {
            let configs: Vec<(IrlMethod, f64)> = METHODS
                .iter()
                .flat_map(|&m| l2_grid.iter().map(move |&l| (m, l)))
                .collect();
            let ids: Vec<TrialId> = (0..opts.tune_trials)
                .map(|i| TrialId {
                    family,
                    size: opts.size,
                    index: i,
                    seed: rl_core::episode_seed(opts.seed ^ TUNING_SALT, i as u64),
                })
                .collect();
            units += ids.len();
            let outcomes = run_units(&ctx, "tune", &params, &ids, demos, &configs, false)?;
            let mut chosen = Vec::with_capacity(METHODS.len());
            let mut table = Vec::with_capacity(METHODS.len());
            for mi in 0..METHODS.len() {
                let mut means = Vec::with_capacity(l2_grid.len());
                for li in 0..l2_grid.len() {
                    let c = mi * l2_grid.len() + li;
                    let mut vals = Vec::new();
                    for o in &outcomes {
                        for &r in &o.raw[c] {
                            vals.push(normalised(o.v_star, o.v_unif, r)?);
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
        let ids: Vec<TrialId> = ctx
            .trials(*trials)
            .map(|i| TrialId {
                family,
                size: opts.size,
                index: i,
                seed: rl_core::episode_seed(opts.seed, i as u64),
            })
            .collect();
        units += ids.len();
        let outcomes = run_units(&ctx, "trial", &params, &ids, demos, &configs, true)?;
        ran.push((family, params, configs, tuning, outcomes));
    }
    if ctx.is_part() {
        return Ok(ctx.part_outcome(EXPERIMENT, units));
    }

    let mut results = Vec::with_capacity(ran.len());
    for (family, params, configs, tuning, outcomes) in ran {
        let mut curves = Vec::with_capacity(configs.len());
        for (c, &(method, l2)) in configs.iter().enumerate() {
            let mut norm = vec![Vec::with_capacity(*trials); demos.len()];
            let mut raw = vec![Vec::with_capacity(*trials); demos.len()];
            for o in &outcomes {
                for (k, &r) in o.raw[c].iter().enumerate() {
                    norm[k].push(normalised(o.v_star, o.v_unif, r)?);
                    raw[k].push(r);
                }
            }
            curves.push(MethodCurve {
                method,
                l2,
                norm,
                raw,
                seconds: outcomes
                    .iter()
                    .map(|o| o.seconds.get(c).copied().unwrap_or(0.0))
                    .collect(),
            });
        }
        let n = outcomes.len() as f64;
        results.push(FamilyResult {
            family,
            params,
            curves,
            tuning,
            labelled: (0..demos.len())
                .map(|k| {
                    let (a, b) = outcomes.iter().fold((0, 0), |(a, b), o| {
                        (a + o.labelled[k].0, b + o.labelled[k].1)
                    });
                    (a as f64 / n, b as f64 / n)
                })
                .collect(),
            v_star: outcomes.iter().map(|o| o.v_star).collect(),
            v_unif: outcomes.iter().map(|o| o.v_unif).collect(),
            models: outcomes
                .into_iter()
                .next()
                .map(|o| o.models)
                .unwrap_or_default(),
        });
    }
    let claims = claims(demos, &results);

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
                    "wall_seconds": (c.seconds.iter().sum::<f64>() * 10.0).round() / 10.0,
                }),
            );
        }
    }
    let json = json!({
        "experiment": EXPERIMENT,
        "trials": trials,
        "demos": demos,
        "seed": opts.seed,
        "size": opts.size,
        "families": results.iter().map(|f| family_name(f.family)).collect::<Vec<_>>(),
        "methods": Value::Object(methods),
    });
    let mut summary = json!({
        "experiment": EXPERIMENT,
        "trials": trials,
        "measure": "normalised value (1 = optimal, 0 = uniform random policy)",
        "methods": Value::Object(summary_methods),
    });
    let mut figures = Vec::new();
    if let Some(out) = &opts.out {
        let written = Written {
            opts,
            setup: &setup,
            json: &json,
            results: &results,
            claims: &claims,
        };
        figures = written.write(out, &ctx, clock.elapsed().as_secs_f64())?;
        summary["out"] = json!(out.display().to_string());
    }
    Ok(Outcome::complete(
        EXPERIMENT, json, summary, claims, figures,
    ))
}

/// `mfp gridworld --irl` without the run-control flags (module docs): the `--json` object and
/// the summary of [`run`].
pub fn gridworld_irl(opts: &GridworldOptions) -> Result<GridworldResult, CliError> {
    let o = run(opts, &RunArgs::default())?;
    Ok(GridworldResult {
        json: o.json,
        summary: o.summary,
    })
}

/// The paired comparison of two methods at the demonstration counts `ks` (indices into the
/// counts): each trial's mean over `ks` of `a`'s normalised value minus `b`'s, then the mean
/// and standard error of those differences over trials, and the verdict of
/// [`experiment::compare`] against zero (a difference beyond [`experiment::SIGNIFICANCE`]
/// standard errors).
fn paired_over(
    a: &MethodCurve,
    b: &MethodCurve,
    ks: &[usize],
) -> (MeanStderr, experiment::Comparison) {
    let trials = a.norm.first().map_or(0, Vec::len);
    let d: Vec<f64> = (0..trials)
        .map(|t| ks.iter().map(|&k| a.norm[k][t] - b.norm[k][t]).sum::<f64>() / ks.len() as f64)
        .collect();
    let m = MeanStderr::of(&d);
    let zero = MeanStderr {
        mean: 0.0,
        stderr: 0.0,
        n: m.n,
    };
    (m, experiment::compare(&m, &zero, true))
}

/// The paired comparison of two methods at each `n`: `(mean difference, its standard error,
/// verdict)` with the verdict +1 (first better), −1, or 0, by the rule of [`crate::experiment`].
fn paired(a: &MethodCurve, b: &MethodCurve) -> Vec<(f64, f64, i8)> {
    (0..a.norm.len())
        .map(|k| {
            let (m, c) = paired_over(a, b, &[k]);
            (m.mean, m.stderr, c.verdict)
        })
        .collect()
}

fn verdict_of(v: i8) -> Verdict {
    match v {
        1 => Verdict::Reproduced,
        -1 => Verdict::NotReproduced,
        _ => Verdict::Inconclusive,
    }
}

fn list(ns: impl IntoIterator<Item = usize>) -> String {
    ns.into_iter()
        .map(|n| n.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The indices of the "few" demonstration counts (module docs): `n ≤ FEW_DEMOS`, or the smallest
/// count when none is.
fn few(demos: &[usize]) -> Vec<usize> {
    let ks: Vec<usize> = (0..demos.len())
        .filter(|&k| demos[k] <= FEW_DEMOS)
        .collect();
    if ks.is_empty() { vec![0] } else { ks }
}

/// One family's comparison of `a` and `b` over `ks`, in words, with the per-`n` differences.
fn measured_text(
    fam: &FamilyResult,
    a: &MethodCurve,
    b: &MethodCurve,
    demos: &[usize],
    ks: &[usize],
) -> String {
    let (m, _) = paired_over(a, b, ks);
    let per_n = paired(a, b);
    let mean_of = |c: &MethodCurve| {
        let ms = c.norm_ms();
        ks.iter().map(|&k| ms[k].mean).sum::<f64>() / ks.len() as f64
    };
    format!(
        "{} family, n ∈ {{{}}}: `{}` − `{}` = {:+.3} ± {:.3} (normalised value, mean over those \
         n, paired by trial, {} trials; {:.3} against {:.3}); {}",
        family_name(fam.family),
        list(ks.iter().map(|&k| demos[k])),
        a.method.name(),
        b.method.name(),
        m.mean,
        m.stderr,
        m.n,
        mean_of(a),
        mean_of(b),
        ks.iter()
            .map(|&k| format!("n = {}: {:+.3} ± {:.3}", demos[k], per_n[k].0, per_n[k].1))
            .collect::<Vec<_>>()
            .join(", ")
    )
}

fn curve(f: &FamilyResult, m: IrlMethod) -> Option<&MethodCurve> {
    f.curves.iter().find(|c| c.method == m)
}

/// The paper's claims against this run (module docs, "Claims").
fn claims<'a>(demos: &[usize], results: &'a [FamilyResult]) -> Vec<Claim> {
    let find = |fam: GridFamily| results.iter().find(|f| f.family == fam);
    let ks = few(demos);
    let mut out = Vec::new();
    let gain = |f: &'a FamilyResult| {
        let al = curve(f, IrlMethod::AlMrf)?;
        let me = curve(f, IrlMethod::MaxEnt)?;
        Some((al, me, paired_over(al, me, &ks)))
    };
    let smooth = find(GridFamily::Smooth).and_then(|f| Some((f, gain(f)?)));
    let rough = find(GridFamily::Rough).and_then(|f| Some((f, gain(f)?)));
    if let Some((f, (al, me, (_, cmp)))) = smooth {
        out.push(Claim {
            source: "§4, §5.2; the gridworld protocol is ours".into(),
            claim: format!(
                "Where the expert's policy is smooth, AL-MRF needs fewer demonstrations than \
                 MaxEnt IRL: on the smooth family, from few demonstrations (n ≤ {FEW_DEMOS}), its \
                 policy's value is above MaxEnt IRL's"
            ),
            measured: measured_text(f, al, me, demos, &ks),
            verdict: verdict_of(cmp.verdict),
        });
    }
    if let (Some((_, (_, _, (ms, _)))), Some((f, (al, me, (mr, _))))) = (smooth, rough) {
        let cmp = experiment::compare(&ms, &mr, true);
        out.push(Claim {
            source: "§4, §5.2; the gridworld protocol is ours".into(),
            claim: "AL-MRF's advantage comes from the smoothness of the expert's policy: on the \
                    non-smooth family, where the best action changes from cell to cell, its \
                    advantage over MaxEnt IRL from few demonstrations is smaller than on the \
                    smooth family"
                .into(),
            measured: format!(
                "{}; the smooth family's advantage minus the non-smooth one's: {:+.3} ± {:.3} \
                 (independent grids)",
                measured_text(f, al, me, demos, &ks),
                cmp.diff,
                cmp.stderr
            ),
            verdict: verdict_of(cmp.verdict),
        });
    }
    if let Some(f) = find(GridFamily::Smooth)
        && let (Some(al), Some(l0)) = (
            curve(f, IrlMethod::AlMrf),
            curve(f, IrlMethod::AlMrfLambda0),
        )
    {
        let all: Vec<usize> = (0..demos.len()).collect();
        let (_, cmp) = paired_over(al, l0, &all);
        out.push(Claim {
            source: "§4, Eq. 3: the pairwise terms λ, μ".into(),
            claim: "The MRF term helps: on the smooth family AL-MRF's policy is better than that \
                    of its ablation with λ = 0 (no pairwise terms), learned from the same \
                    demonstrations"
                .into(),
            measured: measured_text(f, al, l0, demos, &all),
            verdict: verdict_of(cmp.verdict),
        });
    }
    out
}

/// Named sections of `parameters.toml`, each a list of entries.
type Sections = Vec<(String, Vec<(&'static str, TomlValue)>)>;

/// What a complete run writes to `--out` (module docs, "Files").
struct Written<'a> {
    opts: &'a GridworldOptions,
    setup: &'a Setup,
    json: &'a Value,
    results: &'a [FamilyResult],
    claims: &'a [Claim],
}

impl Written<'_> {
    /// The sections of `parameters.toml` (and `metrics.json`'s `"parameters"`): every parameter
    /// of the run, of each family and of each method at its chosen `l2`.
    fn parameters(&self) -> Result<Sections, CliError> {
        let (opts, s) = (self.opts, self.setup);
        let mut sections: Sections = vec![(
            "run".into(),
            vec![
                ("irl", TomlValue::Bool(true)),
                ("trials", TomlValue::Int(s.trials as u64)),
                ("seed", TomlValue::Int(opts.seed)),
                ("size", TomlValue::Int(opts.size as u64)),
                ("full", TomlValue::Bool(opts.full)),
                (
                    "demos",
                    TomlValue::Floats(s.demos.iter().map(|&n| n as f64).collect()),
                ),
                ("l2_grid", TomlValue::Floats(s.l2_grid.clone())),
                ("tune_trials", TomlValue::Int(opts.tune_trials as u64)),
                ("few_demos", TomlValue::Int(FEW_DEMOS as u64)),
            ],
        )];
        for f in self.results {
            let mut entries = vec![
                ("family", TomlValue::Str(family_name(f.family).into())),
                ("params", TomlValue::Str(format!("{:?}", f.params.params()))),
            ];
            for c in &f.curves {
                entries.push((c.method.name(), TomlValue::Str(c.method.describe(c.l2)?)));
            }
            sections.push((format!("family_{}", family_name(f.family)), entries));
        }
        Ok(sections)
    }

    /// `metrics.json`: the `--json` object with the details, claims, parameters and versions;
    /// nothing in it depends on the machine, the command line or the shards.
    fn metrics(&self) -> Result<Value, CliError> {
        let mut metrics = self.json.clone();
        let mut detail = Map::new();
        for f in self.results {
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
                    }),
                );
            }
            detail.insert(
                format!("{fname}/reference"),
                json!({
                    "optimal_value": f.v_star,
                    "uniform_value": f.v_unif,
                    "mean_labelled_states": f.labelled.iter().map(|l| l.0).collect::<Vec<_>>(),
                    "mean_labelled_adjacent_pairs":
                        f.labelled.iter().map(|l| l.1).collect::<Vec<_>>(),
                }),
            );
        }
        metrics["details"] = Value::Object(detail);
        metrics["claims"] = json!(self.claims);
        let mut parameters = Map::new();
        for (name, entries) in self.parameters()? {
            parameters.insert(name, experiment::toml_entries_json(&entries));
        }
        metrics["parameters"] = Value::Object(parameters);
        metrics["versions"] = versions();
        Ok(metrics)
    }

    /// Writes every file of a complete run; returns the PNG figures' names.
    fn write(
        &self,
        out: &Path,
        ctx: &RunContext,
        wall_seconds: f64,
    ) -> Result<Vec<String>, CliError> {
        let (opts, s) = (self.opts, self.setup);
        std::fs::create_dir_all(out).map_err(|source| CliError::Io {
            path: out.to_path_buf(),
            source,
        })?;
        write_json(&out.join("metrics.json"), &self.metrics()?)?;

        let xs: Vec<f64> = s.demos.iter().map(|&n| n as f64).collect();
        let mut figures = Vec::new();
        for f in self.results {
            let fname = family_name(f.family);
            let mut chart = Chart::new(
                format!(
                    "Gridworld IRL ({fname} family, {0} × {0}): value of the learned policy, \
                     {1} trials, mean ± 1 s.e.",
                    opts.size, s.trials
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
            let stem = format!("irl_{fname}");
            chart.write(out, &stem)?;
            figures.push(format!("{stem}.png"));
        }

        // The models of this run only: none left from an earlier run in this folder.
        runs::clear_models(out)?;
        for f in self.results {
            for m in &f.models {
                runs::save_model(&model_path(out, &m.family, &m.method), m)?;
            }
        }

        let sections = self.parameters()?;
        let borrowed: Vec<(&str, Vec<(&str, TomlValue)>)> = sections
            .iter()
            .map(|(n, e)| (n.as_str(), e.clone()))
            .collect();
        let toml = experiment::toml_document(
            &format!(
                "mfp gridworld --irl: every parameter of this run (the config: config.toml).\nmfp {}",
                env!("CARGO_PKG_VERSION")
            ),
            &borrowed,
        );
        write_atomic(&out.join("parameters.toml"), toml.as_bytes())?;
        write_atomic(
            &out.join("config.toml"),
            runs::canonical_config(EXPERIMENT, opts).as_bytes(),
        )?;

        let mut methods = Map::new();
        for f in self.results {
            for c in &f.curves {
                methods.insert(
                    format!("{}/{}", family_name(f.family), c.method.name()),
                    json!({"seconds": c.seconds.iter().sum::<f64>(), "trial_seconds": c.seconds}),
                );
            }
        }
        let timings = json!({
            "command": command_line(),
            "wall_seconds": wall_seconds,
            "computed": ctx.computed(),
            "loaded": ctx.loaded(),
            "methods": methods,
        });
        write_json(&out.join("timings.json"), &timings)?;
        write_atomic(
            &out.join("report.md"),
            report(opts, s, self.results, self.claims, wall_seconds).as_bytes(),
        )?;
        Ok(figures)
    }
}

/// `DIR/models/<family>/<method>.mfpm`: where a run saves what `method` learned on trial 0 of
/// `family`.
pub fn model_path(dir: &Path, family: &str, method: &str) -> PathBuf {
    dir.join(MODELS_DIR)
        .join(family)
        .join(format!("{method}.{MODEL_EXT}"))
}

fn verdict_text(diff: f64, se: f64, v: i8, a: &str, b: &str) -> String {
    let numbers = format!("{diff:+.3} ± {se:.3}");
    match v {
        1 => format!("`{a}` above `{b}` ({numbers})"),
        -1 => format!("`{a}` below `{b}` ({numbers})"),
        _ => format!("no clear difference ({numbers})"),
    }
}

fn escape_cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

fn report(
    opts: &GridworldOptions,
    setup: &Setup,
    results: &[FamilyResult],
    claims: &[Claim],
    wall_seconds: f64,
) -> String {
    use std::fmt::Write as _;
    let (trials, demos, l2_grid) = (setup.trials, &setup.demos, &setup.l2_grid);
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
         `metrics.json`; the config: `config.toml` (every parameter: `parameters.toml`); the \
         models learned on trial 0: `{MODELS_DIR}/<family>/<method>.{MODEL_EXT}`; timings: \
         `timings.json`.\n",
        command_line(),
        opts.seed,
        list(demos.iter().copied()),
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
    let _ = writeln!(
        md,
        "## Paper claims\n\nEach verdict is computed from this run's numbers: paired by trial, a \
         difference counts beyond {} standard errors (crate::experiment); *inconclusive* \
         within that.\n",
        experiment::SIGNIFICANCE
    );
    if claims.is_empty() {
        let _ = writeln!(
            md,
            "No claim applies to this run (the claims are about the smooth family).\n"
        );
    } else {
        let rows: Vec<Vec<String>> = claims
            .iter()
            .map(|c| {
                vec![
                    escape_cell(&format!("{} ({})", c.claim, c.source)),
                    escape_cell(&c.measured),
                    format!("**{}**", c.verdict),
                ]
            })
            .collect();
        md.push_str(&markdown_table(
            &["paper claim", "our measurement", "verdict"],
            &rows,
        ));
        md.push('\n');
    }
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
        if let (Some(al), Some(me)) = (curve(f, IrlMethod::AlMrf), curve(f, IrlMethod::MaxEnt)) {
            let _ = writeln!(
                md,
                "### AL-MRF against MaxEnt IRL (paired differences of the normalised value)\n"
            );
            let pairs = paired(al, me);
            let lam0 = curve(f, IrlMethod::AlMrfLambda0).map(|l| paired(al, l));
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
            // Our target, from the same numbers.
            let small: Vec<usize> = (0..demos.len())
                .filter(|&k| demos[k] <= FEW_DEMOS)
                .collect();
            if f.family == GridFamily::Smooth && !small.is_empty() {
                let al_ms = al.norm_ms();
                let me_ms = me.norm_ms();
                let above: Vec<usize> = small
                    .iter()
                    .filter(|&&k| al_ms[k].mean > me_ms[k].mean)
                    .map(|&k| demos[k])
                    .collect();
                let clear: Vec<usize> = small
                    .iter()
                    .filter(|&&k| pairs[k].2 == 1)
                    .map(|&k| demos[k])
                    .collect();
                let all_above = above.len() == small.len();
                let _ = writeln!(
                    md,
                    "\n**The target** (AL-MRF's value strictly above MaxEnt IRL's with ≤ \
                     {FEW_DEMOS} demonstrations on the smooth family): {}. AL-MRF's mean is \
                     above at n ∈ {{{}}} of {{{}}}, clearly (paired, {} s.e.) at n ∈ {{{}}}.",
                    if all_above && clear.len() == small.len() {
                        "met, with every difference clear"
                    } else if all_above {
                        "met in the means, but not every difference is clear"
                    } else {
                        "not met"
                    },
                    list(above),
                    list(small.iter().map(|&k| demos[k])),
                    experiment::SIGNIFICANCE,
                    list(clear)
                );
            }
        }
        md.push('\n');
    }
    let _ = writeln!(
        md,
        "## Timings\n\nThis invocation: {wall_seconds:.1} s. Learning and planning per method, \
         summed over the measured trials (as each trial recorded it, whichever invocation \
         computed it; the tuning trials are not timed):\n"
    );
    let trows: Vec<Vec<String>> = results
        .iter()
        .flat_map(|f| {
            f.curves.iter().map(move |c| {
                vec![
                    family_name(f.family).to_string(),
                    format!("`{}`", c.method.name()),
                    format!("{:.1}", c.seconds.iter().sum::<f64>()),
                ]
            })
        })
        .collect();
    md.push_str(&markdown_table(&["family", "method", "seconds"], &trows));
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use rl_core::persist;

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
        assert_eq!(p.normalised(p.value(&p.expert).unwrap()).unwrap(), 1.0);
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

    /// A trial's saved models survive the model file bit for bit, and each plans again, on the
    /// grid rebuilt from the file alone, the policy the trial valued, with that value.
    #[test]
    fn saved_models_round_trip_and_plan_their_policy() {
        let params = GridFamilyParams::new(GridFamily::Smooth, 4, 4)
            .check()
            .unwrap();
        let id = TrialId {
            family: GridFamily::Smooth,
            size: 4,
            index: 0,
            seed: rl_core::episode_seed(5, 0),
        };
        let configs: Vec<(IrlMethod, f64)> = METHODS.iter().map(|&m| (m, 0.1)).collect();
        let record = Record {
            timed: true,
            models: true,
        };
        let o = run_trial(
            &params,
            id,
            &[1, 2],
            &configs,
            record,
            &ProgressBar::hidden(),
        )
        .unwrap();
        assert_eq!(o.models.len(), METHODS.len());
        for (m, raw) in o.models.iter().zip(&o.raw) {
            let bytes = persist::to_bytes(m).unwrap();
            let back: SavedIrlModel = persist::from_bytes(&bytes).unwrap();
            assert_eq!(&back, m);
            // The same bytes again: nothing in a model depends on the clock.
            assert_eq!(persist::to_bytes(&back).unwrap(), bytes);
            let p = back.problem().unwrap();
            for (fit, &want) in back.fits.iter().zip(raw) {
                let policy = fit.model.plan(&p.mdp).unwrap();
                assert_eq!(policy, fit.policy, "{} n = {}", m.method, fit.demos);
                assert_eq!(p.value(&policy).unwrap(), want);
            }
        }
        // Another kind of file is refused with a clear error.
        let bytes = persist::to_bytes(&vec![0.5_f64]).unwrap();
        let e = persist::from_bytes::<SavedIrlModel>(&bytes).unwrap_err();
        assert!(e.to_string().contains("SavedIrlModel"), "{e}");
    }

    /// Paired verdicts follow the rule of crate::experiment: a clear gap is a difference, a
    /// gap within noise is not.
    #[test]
    fn pooled_comparisons_follow_the_significance_rule() {
        let curve = |m, norm: Vec<Vec<f64>>| MethodCurve {
            method: m,
            l2: 0.1,
            raw: norm.clone(),
            norm,
            seconds: Vec::new(),
        };
        let a = curve(
            IrlMethod::AlMrf,
            vec![vec![0.5, 0.6, 0.7], vec![0.9, 0.8, 1.0]],
        );
        let b = curve(
            IrlMethod::MaxEnt,
            vec![vec![0.1, 0.3, 0.2], vec![0.9, 0.7, 1.1]],
        );
        // n index 0: differences 0.4, 0.3, 0.5 → mean 0.4, s.e. 0.0577: clear.
        let (m, c) = paired_over(&a, &b, &[0]);
        assert!((m.mean - 0.4).abs() < 1e-12);
        assert_eq!(c.verdict, 1);
        // n index 1: 0.0, 0.1, −0.1 → mean 0: no difference.
        assert_eq!(paired_over(&a, &b, &[1]).1.verdict, 0);
        assert_eq!(paired_over(&b, &a, &[0]).1.verdict, -1);
        assert_eq!(few(&[1, 2, 10]), vec![0, 1]);
        assert_eq!(few(&[8, 10]), vec![0]);
    }
}
