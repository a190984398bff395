//! Distances between points: the metrics that k-NN and radius graphs are built with.

use std::f64::consts::{PI, TAU};

/// A distance between two points of the same dimension.
///
/// Implementations must be symmetric and non-negative; the builders compare distances with a
/// total order and break ties by point index, so a deterministic `distance` gives deterministic
/// graphs. A NaN distance is reported by the builders as an error. Closures
/// `Fn(&[f64], &[f64]) -> f64` are metrics too.
pub trait Metric {
    /// The distance between `a` and `b` (slices of equal length).
    fn distance(&self, a: &[f64], b: &[f64]) -> f64;
}

impl<F> Metric for F
where
    F: Fn(&[f64], &[f64]) -> f64,
{
    fn distance(&self, a: &[f64], b: &[f64]) -> f64 {
        self(a, b)
    }
}

/// The Euclidean distance `‖a − b‖₂ = sqrt(Σ_k (a_k − b_k)²)`, summed in coordinate order.
///
/// The k-d tree search computes its final distances with this same function, so its neighbour
/// lists equal those of the brute-force search with `Euclidean`, ties included.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Euclidean;

impl Metric for Euclidean {
    #[inline]
    fn distance(&self, a: &[f64], b: &[f64]) -> f64 {
        squared_euclidean(a, b).sqrt()
    }
}

#[inline]
pub(crate) fn squared_euclidean(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        let d = x - y;
        s += d * d;
    }
    s
}

/// Angles in radians on the circle (each coordinate one angle, so points lie on a torus):
/// `sqrt(Σ_k wrap(a_k − b_k)²)` with `wrap(δ) = min(δ mod 2π, 2π − δ mod 2π) ∈ [0, π]`.
///
/// In one dimension this is the arc length between two angles, so `0.1` and `2π − 0.1` are
/// `0.2` apart. Any real angle is accepted; it is reduced modulo 2π.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Angular;

/// The shortest angular separation of two angles, in `[0, π]`.
#[inline]
pub(crate) fn wrap_angle(delta: f64) -> f64 {
    let d = delta.rem_euclid(TAU);
    d.min(TAU - d)
}

impl Metric for Angular {
    #[inline]
    fn distance(&self, a: &[f64], b: &[f64]) -> f64 {
        let mut s = 0.0;
        for (x, y) in a.iter().zip(b) {
            let d = wrap_angle(x - y);
            s += d * d;
        }
        s.sqrt()
    }
}

/// The angle in `[0, π]` between two direction vectors (any non-zero length; each is normalised).
///
/// Computed as `2·atan2(‖â − b̂‖, ‖â + b̂‖)` with `â = a/‖a‖`, which is accurate for nearly
/// parallel and nearly opposite directions alike, where `acos(â·b̂)` is not. A zero vector has no
/// direction: its distances are NaN, which the builders report as an error.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UnitVectorAngle;

/// `(‖â − s·b̂‖, ‖â + s·b̂‖)` for the normalised vectors; `s` = ±1.
#[inline]
fn normalised_diff_sum(a: &[f64], b: &[f64], s: f64) -> (f64, f64) {
    let norm_a = a.iter().map(|x| x * x).sum::<f64>().sqrt();
    let norm_b = b.iter().map(|x| x * x).sum::<f64>().sqrt();
    let (mut diff, mut sum) = (0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        let (u, v) = (x / norm_a, s * y / norm_b);
        diff += (u - v) * (u - v);
        sum += (u + v) * (u + v);
    }
    (diff.sqrt(), sum.sqrt())
}

impl Metric for UnitVectorAngle {
    #[inline]
    fn distance(&self, a: &[f64], b: &[f64]) -> f64 {
        let (diff, sum) = normalised_diff_sum(a, b, 1.0);
        2.0 * diff.atan2(sum)
    }
}

/// The angle in `[0, π]` of the relative rotation between two rotations given as quaternions
/// (4 coordinates, any non-zero length; normalised), with `q` and `−q` the same rotation.
///
/// If `φ ∈ [0, π/2]` is the angle between `q̂₁` and `±q̂₂` (the sign that makes them closer), the
/// relative rotation turns by `2φ`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RotationAngle;

impl Metric for RotationAngle {
    #[inline]
    fn distance(&self, a: &[f64], b: &[f64]) -> f64 {
        let dot: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
        let s = if dot < 0.0 { -1.0 } else { 1.0 };
        let (diff, sum) = normalised_diff_sum(a, b, s);
        (4.0 * diff.atan2(sum)).min(PI)
    }
}

/// The number of coordinates in which `a` and `b` differ (for 0/1 feature vectors, the Hamming
/// distance).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Hamming;

impl Metric for Hamming {
    #[inline]
    fn distance(&self, a: &[f64], b: &[f64]) -> f64 {
        a.iter().zip(b).filter(|(x, y)| x != y).count() as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn angular_wraps_around() {
        assert_relative_eq!(Angular.distance(&[0.1], &[TAU - 0.1]), 0.2, epsilon = 1e-12);
        assert_relative_eq!(Angular.distance(&[-PI], &[PI]), 0.0, epsilon = 1e-12);
        assert_relative_eq!(Angular.distance(&[0.0], &[PI]), PI, epsilon = 1e-12);
        assert_relative_eq!(
            Angular.distance(&[0.0], &[3.0 * TAU + 1.0]),
            1.0,
            epsilon = 1e-12
        );
        assert_relative_eq!(
            Angular.distance(&[0.0, 0.0], &[3.0, 4.0 - TAU]),
            (3.0f64.powi(2) + (TAU - 4.0f64).powi(2)).sqrt(),
            epsilon = 1e-12
        );
    }

    #[test]
    fn unit_vector_angle_matches_acos_and_ignores_length() {
        let a = [1.0, 0.0, 0.0];
        let b = [2.0, 2.0, 0.0];
        assert_relative_eq!(UnitVectorAngle.distance(&a, &b), PI / 4.0, epsilon = 1e-12);
        assert_relative_eq!(
            UnitVectorAngle.distance(&a, &[-3.0, 0.0, 0.0]),
            PI,
            epsilon = 1e-12
        );
        assert_relative_eq!(UnitVectorAngle.distance(&a, &a), 0.0, epsilon = 1e-12);
        assert!(UnitVectorAngle.distance(&a, &[0.0, 0.0, 0.0]).is_nan());
    }

    #[test]
    fn rotation_angle_identifies_antipodes() {
        let id = [1.0, 0.0, 0.0, 0.0];
        // A rotation by θ about z is (cos θ/2, 0, 0, sin θ/2).
        let theta: f64 = 1.2;
        let q = [(theta / 2.0).cos(), 0.0, 0.0, (theta / 2.0).sin()];
        let minus_q = q.map(|x| -x);
        assert_relative_eq!(RotationAngle.distance(&id, &q), theta, epsilon = 1e-12);
        assert_relative_eq!(
            RotationAngle.distance(&id, &minus_q),
            theta,
            epsilon = 1e-12
        );
        let half_turn = [0.0, 1.0, 0.0, 0.0];
        assert_relative_eq!(RotationAngle.distance(&id, &half_turn), PI, epsilon = 1e-12);
    }

    #[test]
    fn hamming_counts_differences_and_closures_are_metrics() {
        assert_eq!(Hamming.distance(&[0.0, 1.0, 1.0], &[1.0, 1.0, 0.0]), 2.0);
        let l1 = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f64>();
        assert_eq!(l1.distance(&[0.0, 1.0], &[2.0, -1.0]), 4.0);
    }
}
