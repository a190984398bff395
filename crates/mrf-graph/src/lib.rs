//! State-similarity graphs for Markov field policies.
//!
//! A Markov field policy (Boularias, Kroemer & Peters, "Algorithms for Learning Markov Field
//! Policies") is a pairwise Markov random field over a graph of similar states: the probability of
//! an action in a state depends on the actions chosen in neighbouring states. This crate builds
//! those graphs and the state–action kernels that weigh them (paper §3, Eq. 2; §4.4; docs/design.md §2
//! and §3):
//!
//! - [`Graph`]: undirected, weighted, CSR with `u32` node ids, built from a validated edge list;
//! - [`Metric`]s ([`Euclidean`], [`Angular`] on the circle, [`UnitVectorAngle`],
//!   [`RotationAngle`], [`Hamming`], and any closure) over [`Points`];
//! - exact k-NN ([`knn_kdtree`] for low-dimensional Euclidean points, [`knn_brute_force`] for any
//!   metric, both deterministic with ties broken by index) and the graphs built from it:
//!   symmetric or mutual k-NN graphs ([`KnnGraphParams`]) and radius graphs
//!   ([`RadiusGraphParams`]), with edge weights from a [`WeightFn`];
//! - geodesic distances over a graph ([`dijkstra`], [`all_pairs_geodesic`], [`knn_geodesic`]);
//! - connected components ([`components`], [`connected_components`]), which split inference and
//!   partition functions into independent parts;
//! - state–action kernels `K((s_i, a_i), (s_j, a_j)) = w(s_i, s_j) · sim(a_i, a_j)`
//!   ([`StateActionKernel`] with an [`ActionSimilarity`]: [`Potts`], [`Threshold`],
//!   [`KnnActions`], [`Gaussian`], [`Quadratic`], [`HammingSimilarity`]) and the sparse Gram
//!   matrix `K_π` of a policy ([`policy_gram`], [`SparseGram::apply`]), the `(K_π w)_i` of Eq. 2.
//!
//! ```
//! use mrf_graph::{
//!     KnnGraphParams, Points, StateActionKernel, Threshold, WeightFn, components, policy_gram,
//! };
//!
//! // Six states on a line, in two clusters; each joined to its nearest neighbour.
//! let xs = [0.0, 0.1, 0.2, 5.0, 5.1, 5.2];
//! let graph = KnnGraphParams::new(1)
//!     .weight(WeightFn::Gaussian { sigma: 1.0 })
//!     .check()?
//!     .build_euclidean(Points::new(&xs, 1)?)?;
//! assert_eq!(components(&graph, 0.0).count, 2);
//!
//! // Actions (forces) chosen by a policy, similar when within 5 of each other.
//! let kernel = StateActionKernel::new(graph, Threshold::new(5.0)?);
//! let k_pi = policy_gram(&kernel, &[0.0, 1.0, 20.0, 3.0, 3.0, 3.0])?;
//! let kw = k_pi.apply(&[1.0; 6])?;
//! // State 0: itself (1) and state 1 (weight exp(−0.1²/2), actions 0 and 1 similar).
//! assert!((kw[0] - (1.0 + (-0.005f64).exp())).abs() < 1e-12);
//! // State 2's action is unlike its neighbour's: only the diagonal remains.
//! assert_eq!(kw[2], 1.0);
//! # Ok::<(), mrf_graph::GraphError>(())
//! ```

mod build;
mod components;
mod error;
mod geodesic;
mod graph;
mod kernel;
mod knn;
mod metric;
mod points;

pub use build::{
    KnnGraphParams, KnnMode, RadiusGraphParams, ValidKnnGraphParams, ValidRadiusGraphParams,
    WeightFn,
};
pub use components::{Components, components, connected_components, try_connected_components};
pub use error::GraphError;
pub use geodesic::{
    ALL_PAIRS_MAX_NODES, DistanceMatrix, all_pairs_geodesic, dijkstra, knn_geodesic,
};
pub use graph::Graph;
pub use kernel::{
    ActionSimilarity, Gaussian, HammingSimilarity, KnnActions, Potts, Quadratic, SparseGram,
    StateActionKernel, Threshold, policy_gram,
};
pub use knn::{KD_TREE_MAX_DIM, Knn, knn_brute_force, knn_euclidean, knn_kdtree};
pub use metric::{Angular, Euclidean, Hamming, Metric, RotationAngle, UnitVectorAngle};
pub use points::Points;

/// Compile-time check that the public types can be shared across threads.
const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<Graph>();
    send_sync::<GraphError>();
    send_sync::<Points<'static>>();
    send_sync::<Knn>();
    send_sync::<WeightFn>();
    send_sync::<KnnGraphParams>();
    send_sync::<ValidKnnGraphParams>();
    send_sync::<RadiusGraphParams>();
    send_sync::<ValidRadiusGraphParams>();
    send_sync::<DistanceMatrix>();
    send_sync::<Components>();
    send_sync::<Euclidean>();
    send_sync::<Angular>();
    send_sync::<UnitVectorAngle>();
    send_sync::<RotationAngle>();
    send_sync::<Hamming>();
    send_sync::<Potts>();
    send_sync::<Threshold>();
    send_sync::<Gaussian>();
    send_sync::<Quadratic>();
    send_sync::<HammingSimilarity>();
    send_sync::<KnnActions>();
    send_sync::<StateActionKernel<Threshold>>();
    send_sync::<SparseGram>();
};
