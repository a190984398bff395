//! The grasp MDP of paper §5.2 as a [`LayeredMdp`], the expert's labels and demonstrations on
//! it, the classifiers' one-step data, and the principal-axis rule by which the methods that
//! do not learn orientations close (docs/design.md §5, "Grasp").
//!
//! # The layers
//!
//! With `P` points, `O` orientations and `d = R1_DIM + R2_DIM = 70` reward features
//! ([`GRASP_DIM`]: R1's 10 entries first, then R2's 60), γ = 1 (three steps, every return
//! undiscounted, as [`GraspMdp::to_finite_mdp`] has it):
//!
//! * **t = 0**: `k` start states, each with `P + 1` actions — point `p` (approach along its
//!   normal, successor: point `p` of layer 1), then restart (no successor). Zero features. `k`
//!   is the number of demonstrations drawn on the view, one start state per demonstration, so
//!   that the expert's `t = 0` choice of each demonstration is one labelled node (the start
//!   states are copies: the same actions, the same successors); `k = 1` at test time. The
//!   initial distribution is uniform over them. No graph (no edges). The copies are independent
//!   draws of one state, so AL-MRF learns with `independent_layers([0])`: their step MRF has
//!   no pairwise terms (Eq. 3's μ term would otherwise couple two copies that reach
//!   neighbouring points, a coupling that does not exist with the one start state of a test
//!   view), and each copy's likelihood is an exact softmax over the points.
//! * **t = 1**: the `P` points, each with `O + 1` actions — orientation `o` (successor: the
//!   pair `(p, o)` of layer 2), then restart. Features `[φ₁(p), 0]` for an orientation, 0 for
//!   restart. Graph: the point k-NN graph ([`GraspMdp::point_graph`]). Action similarity: the
//!   orientation kernel (the angular 2-NN graph of [`GraspMdp::orientation_graph`], weight 1
//!   between neighbouring orientations, 1 on the diagonal), restart similar to restart only;
//!   so `K((p, o), (p′, o′)) = k(p, p′)·κ(o, o′)`, the product of the paper's two kernels.
//! * **t = 2**: the `P·O` pairs, state `p·O + o`, each with 2 actions — close ([`CLOSE`]),
//!   restart ([`RESTART_AT_POSE`]); no successors. Features `[0, φ₂(p, o)]` for close, 0 for
//!   restart; closing at a pair whose approach found no pose pays nothing, so its features are
//!   0. Graph: the product graph ([`GraspMdp::product_graph`]).
//!
//! So `θ·φ` pays `R1(p) = θ₁·φ₁(p)` for choosing an orientation at `p` and
//! `R2(p, o) = θ₂·φ₂(p, o)` for closing at `(p, o)`: the rewards of
//! [`GraspMdp::to_finite_mdp`] with `r1 = θ₁·φ₁`, `r2 = θ₂·φ₂`.
//!
//! # The expert
//!
//! [`grasp_expert_labels`]: layer 0 the demonstrations' points (start state `i` labelled with the
//! point of demonstration `i`), layer 1 every point with the orientation the expert would use
//! there or restart (the full labelling of docs/design.md §5), layer 2 close where the grasp succeeds
//! on the true mesh and restart elsewhere. [`demonstration_trajectories`]: the demonstrations as
//! three-step [`Trajectory`]s (start `i` → point → pair → close), the data of MaxEnt IRL.
//!
//! # The classifiers
//!
//! AMN and logistic regression "learn R1 at t = 1 only, they are classifiers" (paper §5.2):
//! [`classifier_mdp`] is a one-layer [`LayeredMdp`] over the points with two labels, grasp
//! ([`GRASP`], features `φ₁(p)`, `d = R1_DIM`) and restart ([`NO_GRASP`], 0), on the point
//! graph; [`classifier_labels`] labels grasp where the expert has an orientation.
//!
//! # The principal-axis rule
//!
//! "All methods that do not learn orientations close across the principal axis of the local
//! patch, the same rule for each": [`principal_axis`] is the eigenvector of the largest
//! eigenvalue of the scatter of the view's points within the descriptor radius of the point
//! (on a handle, the direction along it), and [`axis_orientation`] picks, among the
//! orientations with an approach pose, the one whose closing direction is most orthogonal to
//! it (smallest `|c·a|`, ties to the smaller index). The closing direction is the palm's `+y`
//! ([`closing_direction`]): the hand model's finger 3 stands at `−y` and closes towards fingers
//! 1/2 at `+y` (spread 0), the same direction the success test reads.
//!
//! # The methods
//!
//! [`GraspMethod`] names the experiment's methods and [`GraspModel`] learns and plans them:
//! AL-MRF ([`AlMrfParams::al_mrf`]) and its λ = 0 ablation ([`AlMrfParams::no_lambda`]) learn
//! from every [`GraspTrainingView`]'s full labels on the three layers and plan with Algorithm 2
//! ([`AlMrf::plan`]); MaxEnt IRL learns from the demonstrations' trajectories and plans with
//! the optimal policy of the learned reward; AMN ([`AlMrfParams::amn`]) and logistic regression
//! ([`AlMrfParams::logistic`]) learn the classifiers' layer, pick a point (AMN: the largest unary
//! margin among the points its MAP labelling labels grasp, or among all points when it labels
//! none; logistic
//! regression: the largest `θ·φ₁`) and close there with the principal-axis rule.
//! [`judge_grasp`] is the success test of the executed grasp on the true mesh.

use envs::grasp::{
    BarrettHand, ExpertLabels as GraspExpert, GraspMdp, GraspOutcome, GraspView, R1_DIM, R2_DIM,
    TrueMesh,
};
use mrf_graph::Graph;
use nalgebra::{Isometry3, Matrix3, Point3, SymmetricEigen, Vector3};
use rl_core::persist::Persist;
use serde::{Deserialize, Serialize};

use crate::almrf::{AlMrf, AlMrfParams, LearnReport};
use crate::error::{ApprenticeError, Result};
use crate::layered::{ExpertLabels, Layer, LayeredMdp, Trajectory};
use crate::maxent::{MaxEntIrl, MaxEntParams, MaxEntReport};

/// Reward feature dimension of the grasp MDP: R1's entries, then R2's.
pub const GRASP_DIM: usize = R1_DIM + R2_DIM;
/// Layer 2's close action.
pub const CLOSE: u32 = 0;
/// Layer 2's restart action.
pub const RESTART_AT_POSE: u32 = 1;
/// The classifiers' grasp label.
pub const GRASP: u32 = 0;
/// The classifiers' restart label.
pub const NO_GRASP: u32 = 1;

/// The grasp MDP of `mdp` with `starts` start states (module docs). Errors: `starts = 0`.
pub fn grasp_mdp(mdp: &GraspMdp, starts: usize) -> Result<LayeredMdp> {
    if starts == 0 {
        return Err(ApprenticeError::param(
            "starts",
            0,
            "at least one start state",
        ));
    }
    let (np, no, d) = (mdp.num_points(), mdp.num_orientations(), GRASP_DIM);
    // Layer 0: copies of the start state.
    let labels0 = vec![(np + 1) as u32; starts];
    let succ0: Vec<Vec<(u32, f64)>> = (0..starts)
        .flat_map(|_| {
            (0..np)
                .map(|p| vec![(p as u32, 1.0)])
                .chain(std::iter::once(Vec::new()))
        })
        .collect();
    let layer0 = Layer::new(
        &labels0,
        d,
        vec![0.0; starts * (np + 1) * d],
        succ0,
        Graph::empty(starts)?,
    )?;
    // Layer 1: points; an orientation pays φ₁(p) in the first R1_DIM entries.
    let labels1 = vec![(no + 1) as u32; np];
    let mut feat1 = vec![0.0; np * (no + 1) * d];
    let mut succ1 = Vec::with_capacity(np * (no + 1));
    for p in 0..np {
        let r1 = mdp.r1_features(p);
        for o in 0..no {
            let row = p * (no + 1) + o;
            feat1[row * d..row * d + R1_DIM].copy_from_slice(r1);
            succ1.push(vec![((p * no + o) as u32, 1.0)]);
        }
        succ1.push(Vec::new());
    }
    // The action similarity at t = 1 is the orientation kernel (docs/design.md §5: k-NN, k = 2,
    // angular, the graph of `GraspMdp::orientation_graph`), restart similar to restart only.
    let og = mdp.orientation_graph();
    let l1 = no + 1;
    let mut kappa = vec![0.0; l1 * l1];
    for o in 0..no {
        kappa[o * l1 + o] = 1.0;
        for (&o2, &k) in og.neighbors(o).iter().zip(og.weights(o)) {
            kappa[o * l1 + o2 as usize] = k;
        }
    }
    kappa[no * l1 + no] = 1.0;
    let layer1 = Layer::new(&labels1, d, feat1, succ1, mdp.point_graph().clone())?
        .with_action_kernel(kappa)?;
    // Layer 2: pairs; close pays φ₂(p, o) in the last R2_DIM entries where a pose exists.
    let labels2 = vec![2u32; np * no];
    let mut feat2 = vec![0.0; np * no * 2 * d];
    for p in 0..np {
        for o in 0..no {
            if mdp.approach_ok(p, o) {
                let row = 2 * (p * no + o) + CLOSE as usize;
                feat2[row * d + R1_DIM..(row + 1) * d].copy_from_slice(mdp.r2_features(p, o));
            }
        }
    }
    let layer2 = Layer::new(
        &labels2,
        d,
        feat2,
        vec![Vec::new(); np * no * 2],
        mdp.product_graph().clone(),
    )?;
    LayeredMdp::new(
        d,
        1.0,
        vec![layer0, layer1, layer2],
        vec![1.0 / starts as f64; starts],
    )
}

fn check_expert(mdp: &GraspMdp, expert: &GraspExpert) -> Result<()> {
    if expert.n_points != mdp.num_points()
        || expert.n_orientations != mdp.num_orientations()
        || expert.success.len() != mdp.num_points() * mdp.num_orientations()
        || expert.orientation.len() != mdp.num_points()
    {
        return Err(ApprenticeError::len(
            format!(
                "expert labels for {} points × {} orientations",
                mdp.num_points(),
                mdp.num_orientations()
            ),
            mdp.num_points() * mdp.num_orientations(),
            expert.success.len(),
        ));
    }
    Ok(())
}

fn check_demos(mdp: &GraspMdp, demos: &[(usize, usize)]) -> Result<()> {
    if demos.is_empty() {
        return Err(ApprenticeError::NoData(
            "a grasp view needs at least one demonstration".into(),
        ));
    }
    for (i, &(p, o)) in demos.iter().enumerate() {
        if p >= mdp.num_points() {
            return Err(ApprenticeError::range(
                "demonstration point",
                p,
                mdp.num_points(),
                format!("demonstration {i}"),
            ));
        }
        if o >= mdp.num_orientations() {
            return Err(ApprenticeError::range(
                "demonstration orientation",
                o,
                mdp.num_orientations(),
                format!("demonstration {i}"),
            ));
        }
    }
    Ok(())
}

/// The expert's labels on [`grasp_mdp`]`(mdp, demos.len())` (module docs): layer 0 the
/// demonstrations' points, layer 1 every point's orientation or restart, layer 2 close where
/// the grasp succeeds and restart elsewhere. Errors: expert labels of another view's shape, no
/// demonstration, a demonstration out of range.
pub fn grasp_expert_labels(
    mdp: &GraspMdp,
    expert: &GraspExpert,
    demos: &[(usize, usize)],
) -> Result<ExpertLabels> {
    check_expert(mdp, expert)?;
    check_demos(mdp, demos)?;
    let (np, no) = (mdp.num_points(), mdp.num_orientations());
    let layer0 = demos.iter().map(|&(p, _)| Some(p as u32)).collect();
    let layer1 = expert
        .orientation
        .iter()
        .map(|o| Some(o.map_or(no as u32, |o| o as u32)))
        .collect();
    let layer2 = (0..np * no)
        .map(|k| {
            Some(if expert.success[k] {
                CLOSE
            } else {
                RESTART_AT_POSE
            })
        })
        .collect();
    Ok(ExpertLabels {
        labels: vec![layer0, layer1, layer2],
    })
}

/// The demonstrations `(point, orientation)` as trajectories on
/// [`grasp_mdp`]`(mdp, demos.len())`: demonstration `i` starts in start state `i`, chooses its
/// point, its orientation, and closes. Errors: no demonstration, one out of range.
pub fn demonstration_trajectories(
    mdp: &GraspMdp,
    demos: &[(usize, usize)],
) -> Result<Vec<Trajectory>> {
    check_demos(mdp, demos)?;
    let no = mdp.num_orientations();
    Ok(demos
        .iter()
        .enumerate()
        .map(|(i, &(p, o))| Trajectory {
            steps: vec![
                (i as u32, p as u32),
                (p as u32, o as u32),
                ((p * no + o) as u32, CLOSE),
            ],
        })
        .collect())
}

/// The classifiers' data: one layer over the points with the labels grasp ([`GRASP`],
/// features `φ₁(p)`) and restart ([`NO_GRASP`], 0), `d = R1_DIM`, on the point graph, γ = 1
/// (one step: nothing to discount).
pub fn classifier_mdp(mdp: &GraspMdp) -> Result<LayeredMdp> {
    let np = mdp.num_points();
    let mut features = vec![0.0; np * 2 * R1_DIM];
    for p in 0..np {
        let row = 2 * p + GRASP as usize;
        features[row * R1_DIM..(row + 1) * R1_DIM].copy_from_slice(mdp.r1_features(p));
    }
    let layer = Layer::new(
        &vec![2u32; np],
        R1_DIM,
        features,
        vec![Vec::new(); 2 * np],
        mdp.point_graph().clone(),
    )?;
    // `init` weighs the start layer's states in policy values; the classifiers have no start
    // state, so every point weighs the same.
    LayeredMdp::new(R1_DIM, 1.0, vec![layer], vec![1.0 / np as f64; np])
}

/// The classifiers' labels on [`classifier_mdp`]: grasp where the expert has an orientation,
/// restart elsewhere. Errors: expert labels of another view's shape.
pub fn classifier_labels(mdp: &GraspMdp, expert: &GraspExpert) -> Result<ExpertLabels> {
    check_expert(mdp, expert)?;
    Ok(ExpertLabels {
        labels: vec![
            expert
                .orientation
                .iter()
                .map(|o| Some(if o.is_some() { GRASP } else { NO_GRASP }))
                .collect(),
        ],
    })
}

/// The closing direction of a hand at `pose` (world from palm): the palm's `+y`, from finger 3
/// towards fingers 1/2 (module docs).
pub fn closing_direction(pose: &Isometry3<f64>) -> Vector3<f64> {
    pose * Vector3::y()
}

/// The principal axis of the patch of `points` within `radius` of `centre`: the unit
/// eigenvector of the largest eigenvalue of their scatter matrix
/// `Σ (x − x̄)(x − x̄)ᵀ`; `None` when fewer than two points lie within the radius, or they
/// coincide.
pub fn principal_axis(
    points: &[Point3<f64>],
    centre: &Point3<f64>,
    radius: f64,
) -> Option<Vector3<f64>> {
    let r2 = radius * radius;
    let (mut n, mut sum) = (0usize, Vector3::zeros());
    for q in points.iter().filter(|q| (*q - centre).norm_squared() <= r2) {
        n += 1;
        sum += q.coords;
    }
    if n < 2 {
        return None;
    }
    let mean = sum / n as f64;
    let mut scatter = Matrix3::zeros();
    for q in points.iter().filter(|q| (*q - centre).norm_squared() <= r2) {
        let x = q.coords - mean;
        scatter += x * x.transpose();
    }
    let eig = SymmetricEigen::new(scatter);
    let k = eig.eigenvalues.imax();
    if eig.eigenvalues[k] <= 0.0 {
        return None;
    }
    eig.eigenvectors.column(k).into_owned().try_normalize(0.0)
}

/// The orientation of point `p` whose closing direction ([`closing_direction`] of its
/// approach pose) is most orthogonal to the unit `axis` (smallest `|c·a|`, ties to the smaller
/// index), among the orientations with an approach pose; `None` when none has one.
///
/// # Panics
/// If `p` is out of range.
pub fn axis_orientation(mdp: &GraspMdp, p: usize, axis: &Vector3<f64>) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for o in 0..mdp.num_orientations() {
        if let Some(pose) = mdp.pose(p, o) {
            let c = closing_direction(pose).dot(axis).abs();
            if best.is_none_or(|(_, b)| c < b) {
                best = Some((o, c));
            }
        }
    }
    best.map(|(o, _)| o)
}

/// The principal-axis rule at point `p` of `view` (module docs): the orientation closing
/// across the principal axis of the patch of the view's points within `radius` (the
/// descriptor radius). `None` where the patch has no axis or no orientation has a pose.
///
/// # Panics
/// If `p` is out of range.
pub fn patch_orientation(mdp: &GraspMdp, view: &GraspView, radius: f64, p: usize) -> Option<usize> {
    let axis = principal_axis(view.points(), &view.points()[p], radius)?;
    axis_orientation(mdp, p, &axis)
}

/// A grasp a method executes: the point, the orientation and whether the hand closes (a
/// restart at `t = 2` is a grasp that is not executed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Grasp {
    /// The point chosen at `t = 0`.
    pub point: usize,
    /// The orientation chosen at `t = 1`.
    pub orientation: usize,
    /// The hand closes at `t = 2`.
    pub closes: bool,
}

/// The grasp of a policy on [`grasp_mdp`] (Algorithm 2's plan): from start state 0, the point
/// `p = π₀(0)`, the orientation `o = π₁(p)`, and it closes iff `π₂(p, o)` = close. `None` when
/// the policy restarts at `t = 0` or `t = 1`. Errors: a policy of another shape.
pub fn grasp_of_policy(mdp: &GraspMdp, policy: &[Vec<u32>]) -> Result<Option<Grasp>> {
    let (np, no) = (mdp.num_points(), mdp.num_orientations());
    let shape = [1usize, np, np * no];
    if policy.len() != 3 {
        return Err(ApprenticeError::len("policy layers", 3, policy.len()));
    }
    for (t, (pi, &n)) in policy.iter().zip(&shape).enumerate() {
        if pi.len() < n {
            return Err(ApprenticeError::len(
                format!("policy states of layer {t}"),
                n,
                pi.len(),
            ));
        }
    }
    let p = policy[0][0] as usize;
    if p >= np {
        return Ok(None);
    }
    let o = policy[1][p] as usize;
    if o >= no {
        return Ok(None);
    }
    Ok(Some(Grasp {
        point: p,
        orientation: o,
        closes: policy[2][p * no + o] == CLOSE,
    }))
}

/// The success test of a method's grasp on the true mesh: `None` when no grasp is executed
/// (the policy restarted, or restarts at `t = 2`) or the chosen pair has no approach pose —
/// all failures — and otherwise [`TrueMesh::evaluate`] of the hand at the pair's approach
/// pose (its `success` field is the verdict). Errors: a grasp out of range, a spread outside
/// the hand's range.
pub fn judge_grasp(
    truth: &TrueMesh,
    hand: &BarrettHand,
    spread: f64,
    mdp: &GraspMdp,
    grasp: Option<Grasp>,
) -> Result<Option<GraspOutcome>> {
    let Some(g) = grasp.filter(|g| g.closes) else {
        return Ok(None);
    };
    if g.point >= mdp.num_points() || g.orientation >= mdp.num_orientations() {
        return Err(ApprenticeError::range(
            "grasp point",
            g.point,
            mdp.num_points(),
            format!("orientation {}", g.orientation),
        ));
    }
    match mdp.pose(g.point, g.orientation) {
        Some(pose) => Ok(Some(truth.evaluate(hand, pose, spread)?)),
        None => Ok(None),
    }
}

/// The methods of the grasp experiment (module docs of `mfp grasp`): AL-MRF, the baselines of
/// the paper's Table 1 and the λ = 0 ablation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum GraspMethod {
    /// AL-MRF (Eq. 3, [`AlMrfParams::al_mrf`]) on the full grasp MDP, planned with Algorithm 2.
    AlMrf,
    /// Maximum causal entropy IRL on the demonstrations; the plan is the optimal policy of the
    /// learned reward.
    MaxEntIrl,
    /// The associative Markov network ([`AlMrfParams::amn`]) on the classifiers' layer.
    Amn,
    /// Logistic regression ([`AlMrfParams::logistic`]) on the classifiers' layer.
    Logistic,
    /// The ablation "AL-MRF, λ = 0" ([`AlMrfParams::no_lambda`]).
    AlMrfLambda0,
    /// Taskar's AMN trained by max margin ([`crate::learn_amn_max_margin`]) on the classifiers'
    /// layer, the same decision rule as [`GraspMethod::Amn`].
    AmnMaxMargin,
}

impl GraspMethod {
    /// Every method, in report order.
    pub const ALL: [GraspMethod; 6] = [
        GraspMethod::AlMrf,
        GraspMethod::MaxEntIrl,
        GraspMethod::Amn,
        GraspMethod::Logistic,
        GraspMethod::AlMrfLambda0,
        GraspMethod::AmnMaxMargin,
    ];

    /// The name in JSON and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            GraspMethod::AlMrf => "al-mrf",
            GraspMethod::MaxEntIrl => "maxent-irl",
            GraspMethod::Amn => "amn",
            GraspMethod::Logistic => "logistic",
            GraspMethod::AlMrfLambda0 => "al-mrf-lambda0",
            GraspMethod::AmnMaxMargin => "amn-max-margin",
        }
    }

    /// The method of a name ([`GraspMethod::name`]).
    pub fn from_name(name: &str) -> Option<GraspMethod> {
        GraspMethod::ALL.into_iter().find(|m| m.name() == name)
    }

    /// Whether the method learns orientations (the others close by the principal-axis rule).
    pub fn learns_orientations(self) -> bool {
        !matches!(
            self,
            GraspMethod::Amn | GraspMethod::Logistic | GraspMethod::AmnMaxMargin
        )
    }

    /// The AL-MRF switches of the method (`None` for MaxEnt IRL; the max-margin AMN's are
    /// [`AlMrfParams::amn`]'s, its training is [`crate::learn_amn_max_margin`]).
    pub fn almrf_params(self) -> Option<AlMrfParams> {
        match self {
            // Layer 0 holds one copy of the start state per demonstration: independent draws.
            GraspMethod::AlMrf => Some(AlMrfParams::al_mrf().independent_layers(vec![0])),
            GraspMethod::Amn => Some(AlMrfParams::amn()),
            GraspMethod::Logistic => Some(AlMrfParams::logistic()),
            GraspMethod::AlMrfLambda0 => Some(AlMrfParams::no_lambda()),
            GraspMethod::AmnMaxMargin => Some(AlMrfParams::amn()),
            GraspMethod::MaxEntIrl => None,
        }
    }
}

/// One training view in every form the methods learn from: the grasp MDP with one start state
/// per demonstration and the expert's full labels (AL-MRF and its ablation), the
/// demonstrations as trajectories (MaxEnt IRL), the classifiers' layer and labels (AMN,
/// logistic regression).
#[derive(Debug, Clone)]
pub struct GraspTrainingView {
    /// [`grasp_mdp`] with `demos.len()` start states.
    pub mdp: LayeredMdp,
    /// [`grasp_expert_labels`].
    pub labels: ExpertLabels,
    /// [`demonstration_trajectories`].
    pub trajectories: Vec<Trajectory>,
    /// [`classifier_mdp`].
    pub classifier: LayeredMdp,
    /// [`classifier_labels`].
    pub classifier_labels: ExpertLabels,
}

impl GraspTrainingView {
    /// The training forms of a view with its expert labels and demonstrations. Errors: those of
    /// the constructors (no demonstration, one out of range, labels of another view).
    pub fn new(
        mdp: &GraspMdp,
        expert: &GraspExpert,
        demos: &[(usize, usize)],
    ) -> Result<GraspTrainingView> {
        Ok(GraspTrainingView {
            mdp: grasp_mdp(mdp, demos.len())?,
            labels: grasp_expert_labels(mdp, expert, demos)?,
            trajectories: demonstration_trajectories(mdp, demos)?,
            classifier: classifier_mdp(mdp)?,
            classifier_labels: classifier_labels(mdp, expert)?,
        })
    }
}

/// A learned grasp model of one [`GraspMethod`]; saved and loaded as a model file
/// ([`rl_core::persist`], kind `apprentice::GraspModel`), the model of `mfp plan`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum GraspModel {
    /// AL-MRF or its λ = 0 ablation, on the full MDP.
    Mrf {
        /// Which of the two.
        method: GraspMethod,
        /// The model.
        model: AlMrf,
    },
    /// MaxEnt IRL.
    MaxEnt(MaxEntIrl),
    /// AMN or logistic regression, on the classifiers' layer.
    Classifier {
        /// Which of the two.
        method: GraspMethod,
        /// The model.
        model: AlMrf,
    },
}

/// The model file of a learned grasp model: the method, its weights and its learning report,
/// postcard inside the versioned envelope of [`rl_core::persist`]. Version 1.
impl Persist for GraspModel {
    const KIND: &'static str = "apprentice::GraspModel";
    const VERSION: u32 = 1;
}

/// What a model does on one view: the grasp it executes (if any) and its values at `t = 0`
/// per point (the paper's Table 2).
#[derive(Debug, Clone, PartialEq)]
pub struct GraspPlan {
    /// The executed grasp; `None` when the method gives up on the view.
    pub grasp: Option<Grasp>,
    /// Per point `p`: `Q(start, p)` for the methods on the full MDP, the grasp label's unary
    /// margin over restart `Q(p, grasp) − Q(p, restart)` for the classifiers.
    pub start_values: Vec<f64>,
}

impl GraspModel {
    /// Learns `method` on the training views with its default hyper-parameters
    /// ([`GraspMethod::almrf_params`], [`MaxEntParams::new`]). Errors: no training view, and
    /// the learners' errors.
    pub fn learn(method: GraspMethod, views: &[GraspTrainingView]) -> Result<GraspModel> {
        if views.is_empty() {
            return Err(ApprenticeError::NoData("no training view".into()));
        }
        match method.almrf_params() {
            None => {
                let data: Vec<(&LayeredMdp, &[Trajectory])> = views
                    .iter()
                    .map(|v| (&v.mdp, v.trajectories.as_slice()))
                    .collect();
                Ok(GraspModel::MaxEnt(MaxEntIrl::learn(
                    &data,
                    &MaxEntParams::new().check()?,
                )?))
            }
            Some(params) => {
                let params = params.check()?;
                if method.learns_orientations() {
                    let data: Vec<(&LayeredMdp, &ExpertLabels)> =
                        views.iter().map(|v| (&v.mdp, &v.labels)).collect();
                    Ok(GraspModel::Mrf {
                        method,
                        model: AlMrf::learn(&data, &params)?,
                    })
                } else {
                    let data: Vec<(&LayeredMdp, &ExpertLabels)> = views
                        .iter()
                        .map(|v| (&v.classifier, &v.classifier_labels))
                        .collect();
                    let model = if method == GraspMethod::AmnMaxMargin {
                        crate::learn_amn_max_margin(&data, &crate::MaxMarginParams::new().check()?)?
                            .0
                    } else {
                        AlMrf::learn(&data, &params)?
                    };
                    Ok(GraspModel::Classifier { method, model })
                }
            }
        }
    }

    /// The method.
    pub fn method(&self) -> GraspMethod {
        match self {
            GraspModel::Mrf { method, .. } | GraspModel::Classifier { method, .. } => *method,
            GraspModel::MaxEnt(_) => GraspMethod::MaxEntIrl,
        }
    }

    /// The learned reward weights θ (`GRASP_DIM` entries, or `R1_DIM` for the classifiers).
    pub fn theta(&self) -> &[f64] {
        match self {
            GraspModel::Mrf { model, .. } | GraspModel::Classifier { model, .. } => model.theta(),
            GraspModel::MaxEnt(m) => m.theta(),
        }
    }

    /// The learned pairwise weights `(λ, μ)` of the MRF models (0 where a switch removes the
    /// term; `None` for MaxEnt IRL).
    pub fn pairwise(&self) -> Option<(f64, f64)> {
        match self {
            GraspModel::Mrf { model, .. } | GraspModel::Classifier { model, .. } => {
                Some((model.lambda(), model.mu()))
            }
            GraspModel::MaxEnt(_) => None,
        }
    }

    /// The AL-MRF learning report (`None` for MaxEnt IRL).
    pub fn almrf_report(&self) -> Option<&LearnReport> {
        match self {
            GraspModel::Mrf { model, .. } | GraspModel::Classifier { model, .. } => {
                Some(model.report())
            }
            GraspModel::MaxEnt(_) => None,
        }
    }

    /// The MaxEnt IRL learning report (`None` for the others).
    pub fn maxent_report(&self) -> Option<&MaxEntReport> {
        match self {
            GraspModel::MaxEnt(m) => Some(m.report()),
            _ => None,
        }
    }

    /// The model's grasp on a test view (`mdp` built from `view`; `radius` the descriptor
    /// radius of the principal-axis rule):
    /// - AL-MRF and its ablation: Algorithm 2 on [`grasp_mdp`]`(mdp, 1)`, the grasp of the
    ///   plan ([`grasp_of_policy`]);
    /// - MaxEnt IRL: the optimal policy of the learned reward on the same MDP;
    /// - AMN: the MAP labelling of the classifiers' layer; the grasp point is the point with
    ///   the largest unary margin among those labelled grasp (among all points when none is);
    /// - logistic regression: the point with the largest `θ·φ₁`;
    /// - the classifiers close at their point with the principal-axis rule's orientation
    ///   ([`patch_orientation`]; no axis or no pose: no grasp).
    ///
    /// Errors: a view of another size than `mdp`, and the planners' errors.
    pub fn plan(&self, mdp: &GraspMdp, view: &GraspView, radius: f64) -> Result<GraspPlan> {
        if view.len() != mdp.num_points() {
            return Err(ApprenticeError::len(
                "view points (one per MDP point)",
                mdp.num_points(),
                view.len(),
            ));
        }
        let np = mdp.num_points();
        match self {
            GraspModel::Mrf { model, .. } => {
                let layered = grasp_mdp(mdp, 1)?;
                let plan = model.plan(&layered)?;
                Ok(GraspPlan {
                    grasp: grasp_of_policy(mdp, &plan.policy)?,
                    start_values: plan.q[0][..np].to_vec(),
                })
            }
            GraspModel::MaxEnt(m) => {
                let layered = grasp_mdp(mdp, 1)?;
                let (policy, q) = m.plan(&layered)?;
                Ok(GraspPlan {
                    grasp: grasp_of_policy(mdp, &policy)?,
                    start_values: q[0][..np].to_vec(),
                })
            }
            GraspModel::Classifier { method, model } => {
                let layered = classifier_mdp(mdp)?;
                let plan = model.plan(&layered)?;
                let (g, r) = (GRASP as usize, NO_GRASP as usize);
                let margin: Vec<f64> = (0..np)
                    .map(|p| plan.q[0][2 * p + g] - plan.q[0][2 * p + r])
                    .collect();
                // AMN: the best point among those its MAP labels grasp; when the MAP labels
                // none (the positives are ~4 % of the training points, so an all-restart MAP
                // is common), the classifier's most confident point, as for logistic
                // regression: a classifier asked to grasp grasps where it is surest.
                let any_grasp = plan.policy[0].contains(&GRASP);
                let labelled = |p: usize| {
                    *method == GraspMethod::Logistic || !any_grasp || plan.policy[0][p] == GRASP
                };
                let mut best: Option<(usize, f64)> = None;
                for (p, &m) in margin.iter().enumerate() {
                    if labelled(p) && best.is_none_or(|(_, b)| m > b) {
                        best = Some((p, m));
                    }
                }
                let grasp = best.and_then(|(p, _)| {
                    patch_orientation(mdp, view, radius, p).map(|o| Grasp {
                        point: p,
                        orientation: o,
                        closes: true,
                    })
                });
                Ok(GraspPlan {
                    grasp,
                    start_values: margin,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rl_core::persist::{self, PersistError};

    fn model(method: GraspMethod, dim: usize) -> GraspModel {
        let params = method.almrf_params().unwrap().check().unwrap();
        let n =
            dim + usize::from(params.lambda()) + usize::from(params.lambda() && params.future());
        // Weights that are not round in binary, so a lossy encoding would show.
        let w: Vec<f64> = (0..n).map(|i| (i as f64 + 0.1).sqrt() - 1.3).collect();
        let model = AlMrf::from_weights(dim, &params, w).unwrap();
        if method.learns_orientations() {
            GraspModel::Mrf { method, model }
        } else {
            GraspModel::Classifier { method, model }
        }
    }

    #[test]
    fn models_round_trip_through_their_file_bit_for_bit() {
        for (m, dim) in [
            (GraspMethod::AlMrf, GRASP_DIM),
            (GraspMethod::AlMrfLambda0, GRASP_DIM),
            (GraspMethod::Logistic, R1_DIM),
            (GraspMethod::Amn, R1_DIM),
        ] {
            let a = model(m, dim);
            let bytes = persist::to_bytes(&a).unwrap();
            let b: GraspModel = persist::from_bytes(&bytes).unwrap();
            assert_eq!(b.method(), m);
            assert_eq!(b, a);
            let bits = |x: &GraspModel| x.theta().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a), bits(&b));
            assert_eq!(
                a.pairwise().map(|(l, u)| (l.to_bits(), u.to_bits())),
                b.pairwise().map(|(l, u)| (l.to_bits(), u.to_bits()))
            );
        }
    }

    #[test]
    fn other_files_are_named_errors_never_panics() {
        let bytes = persist::to_bytes(&model(GraspMethod::AlMrf, GRASP_DIM)).unwrap();
        for n in 0..bytes.len() {
            assert!(
                persist::from_bytes::<GraspModel>(&bytes[..n]).is_err(),
                "{n}"
            );
        }
        // A parameter vector is a model file of another kind.
        let other = persist::to_bytes(&vec![0.5f64, 1.0]).unwrap();
        let e = persist::from_bytes::<GraspModel>(&other).unwrap_err();
        assert!(matches!(e, PersistError::Kind { .. }), "{e}");
        assert!(e.to_string().contains("apprentice::GraspModel"), "{e}");
        // Overlong varints at the end of the payload: an error.
        let mut bad = bytes.clone();
        for b in bad.iter_mut().rev().take(8) {
            *b = 0xff;
        }
        assert!(persist::from_bytes::<GraspModel>(&bad).is_err());
    }
}
