//! Markov field policies learned from demonstrations (paper §4): AL-MRF (Eq. 3) fitted by
//! maximum likelihood of the expert's policy, Algorithm 2 (backward planning, one MRF MAP
//! problem per step, solved with α-expansion), and the baselines of the paper's Table 1 —
//! maximum causal entropy IRL (Ziebart et al.), the associative Markov network (γ = 0) and
//! logistic regression (γ = 0, λ = 0).
//!
//! # Example
//!
//! Unroll a small slippery gridworld into layers, label every state of every step with the
//! optimal policy, learn AL-MRF from those labels and plan with Algorithm 2 on the same MDP:
//!
//! ```rust
//! use apprentice::{AlMrf, AlMrfParams, ExpertLabels, LayeredMdp};
//! use envs::GridworldParams;
//!
//! // 4 × 3 cells, a goal in the top right corner with a hazard below it, 10 % slip.
//! let grid = GridworldParams::new(4, 3)
//!     .goal(3, 0, 1.0)
//!     .hazard(3, 1, -1.0)
//!     .slip(0.1)
//!     .gamma(0.9)
//!     .check()?
//!     .build()?;
//! let fm = grid.mdp();
//! let (s_n, a_n) = (fm.num_states(), fm.num_actions());
//!
//! // Reward features φ(s, a) = Σ_{s′} T(s, a, s′) e_{s′}, the expected cell entered (0 from
//! // the absorbing cells): the true reward is θ*·φ with θ* the cells' entry rewards.
//! let mut phi = vec![0.0; s_n * a_n * s_n];
//! for s in (0..s_n).filter(|&s| !grid.terminal()[s]) {
//!     for a in 0..a_n {
//!         let (to, p) = fm.successors(s, a);
//!         for (&s2, &pr) in to.iter().zip(p) {
//!             phi[(s * a_n + a) * s_n + s2 as usize] += pr;
//!         }
//!     }
//! }
//! // One layer per step, each with the grid's 4-neighbour graph as its state kernel.
//! let mdp = LayeredMdp::from_finite_mdp(fm, s_n, &phi, grid.graph())?;
//!
//! // The expert: the optimal non-stationary policy under θ*, every (step, state) labelled.
//! let truth = mdp.rewards(grid.entry_rewards())?;
//! let (expert, _) = mdp.optimal_policy(&truth)?;
//! let labels = ExpertLabels::full(&expert);
//!
//! // Eq. 3 by maximum likelihood (θ, λ, μ shared by all steps), then Algorithm 2.
//! let model = AlMrf::learn(&[(&mdp, &labels)], &AlMrfParams::al_mrf().check()?)?;
//! let plan = model.plan(&mdp)?;
//!
//! // λ > 0: the pairwise term favours neighbouring cells that take the same move, as the
//! // expert's moves do on most pairs of neighbouring cells.
//! assert!(model.lambda() > 0.0);
//!
//! // The plan is a policy of every step; under the true reward it is within 1 % of the
//! // expert's value (it may break the expert's ties, and its near ties, differently).
//! mdp.check_policy(&plan.policy)?;
//! let v_star = mdp.policy_value(&truth, &expert)?;
//! let v_plan = mdp.policy_value(&truth, &plan.policy)?;
//! assert!(v_star > 0.0 && v_plan >= 0.99 * v_star);
//! # Ok::<(), apprentice::ApprenticeError>(())
//! ```
//!
//! # Modules, bottom up
//!
//! - [`layered`]: [`LayeredMdp`], finite-horizon MDPs in layers (one state set per step), with
//!   reward features, state graphs and the recursions under a fixed policy (Q-values, values,
//!   feature expectations); [`ExpertLabels`] and [`Trajectory`] for the demonstrations;
//! - [`step`]: [`StepMrf`], one step's policy distribution as a pairwise MRF whose score is
//!   linear in its parameters, and its sufficient statistics;
//! - [`likelihood`]: its log-likelihood and gradient, exact per connected component,
//!   pseudo-likelihood or mean field on large components;
//! - [`fit`](mod@fit): L-BFGS (argmin) on the regularised negative log-likelihood;
//! - [`almrf`] / [`plan`]: Eq. 3's model [`AlMrf`] with the switches of Table 1 (AMN, logistic
//!   regression, λ = 0), the general parametrisation of §4.4 and Proposition 1; Algorithm 2;
//! - [`max_margin`]: the associative Markov network trained by max margin (Taskar et al.),
//!   for comparison with its likelihood training;
//! - [`maxent`]: maximum causal entropy IRL ([`MaxEntIrl`]) on rl-core's soft backward
//!   induction;
//! - [`grasp`]: the grasp MDP of paper §5.2 as a [`LayeredMdp`], the classifiers' rules and
//!   [`GraspModel`], one learner per method of the grasp experiment;
//! - [`error`]: the error type, [`ApprenticeError`].

pub mod almrf;
pub mod error;
pub mod fit;
pub mod grasp;
pub mod layered;
pub mod likelihood;
pub mod max_margin;
pub mod maxent;
pub mod plan;
pub mod step;

pub use error::{ApprenticeError, Result};
pub use layered::{ExpertLabels, Layer, LayeredMdp, Policy, RowValues, Trajectory};
pub use step::{StepMrf, StepMrfBuilder, StepNeighbor};

// likelihood re-exports
pub use likelihood::{
    ComponentReport, LargeComponents, Likelihood, LikelihoodParams, LogZMethod,
    ValidLikelihoodParams, component_log_partitions, component_methods, expected_statistics,
    log_likelihood,
};

// fit re-exports
pub use fit::{
    FitParams, FitProblem, FitResult, PreparedObjective, ValidFitParams, fit, objective,
};

// almrf re-exports
pub use almrf::{AlMrf, AlMrfParams, LearnReport, Parametrisation, ValidAlMrfParams};

// plan re-exports
pub use plan::{
    EXACT_MAP_LABELLINGS, Plan, PlannedStep, map_labelling, plan_layers, sample_labelling,
    unary_argmin,
};

// maxent re-exports
pub use maxent::{
    MaxEntIrl, MaxEntParams, MaxEntReport, PolicyAndValues, SoftSolution, ValidMaxEntParams,
    maxent_objective, soft_backward, visitation,
};

// grasp re-exports
pub use grasp::{
    CLOSE, GRASP, GRASP_DIM, Grasp, GraspMethod, GraspModel, GraspPlan, GraspTrainingView,
    NO_GRASP, RESTART_AT_POSE, axis_orientation, classifier_labels, classifier_mdp,
    closing_direction, demonstration_trajectories, grasp_expert_labels, grasp_mdp, grasp_of_policy,
    judge_grasp, patch_orientation, principal_axis,
};

// max_margin re-exports
pub use max_margin::{
    HammingLoss, MaxMarginParams, MaxMarginReport, MaxMarginResult, MaxMarginSolver,
    ValidMaxMarginParams, learn_amn_max_margin, loss_augmented_map, margin_objective,
    train_max_margin,
};
