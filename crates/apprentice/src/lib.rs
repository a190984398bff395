//! Markov field policies learned from demonstrations (paper §4): AL-MRF (Eq. 3) fitted by
//! maximum likelihood of the expert's policy, Algorithm 2 (backward planning, one MRF MAP
//! problem per step, solved with α-expansion), and the baselines of the paper's Table 1 —
//! maximum causal entropy IRL (Ziebart et al.), the associative Markov network (γ = 0) and
//! logistic regression (γ = 0, λ = 0).
//!
//! The pieces, bottom up:
//! - [`LayeredMdp`]: finite-horizon MDPs in layers (one state set per step), with reward
//!   features, state graphs, the recursions under a fixed policy;
//! - [`StepMrf`]: one step's policy distribution as a pairwise MRF linear in its parameters;
//! - `likelihood`: its log-likelihood and gradient, exact per connected component,
//!   pseudo-likelihood, mean field;
//! - `fit`: L-BFGS (argmin) on the regularised negative log-likelihood;
//! - `almrf` / `plan`: Eq. 3's model with the switches of Table 1, and Algorithm 2;
//! - `maxent`: maximum causal entropy IRL on rl-core's soft backward induction;
//! - `grasp`: the grasp MDP of paper §5.2 as a [`LayeredMdp`], and the classifiers' rules.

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
