//! Dense linear algebra on one thread, so that a trial's numbers never depend on how many
//! threads faer's global parallelism would use (trials already run in parallel).

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::{
    LltRegularization, cholesky_in_place, cholesky_in_place_scratch,
};
use faer::linalg::cholesky::llt::solve::solve_in_place_with_conj;
use faer::{Conj, Mat, Par};

/// Solves `A x = b` for a symmetric positive-definite `A` (its lower triangle is read) by a
/// sequential Cholesky factorisation; `None` when `A` is not numerically positive definite.
pub(crate) fn cholesky_solve(mut a: Mat<f64>, mut b: Mat<f64>) -> Option<Mat<f64>> {
    let n = a.nrows();
    let mut scratch = MemBuffer::new(cholesky_in_place_scratch::<f64>(
        n,
        Par::Seq,
        Default::default(),
    ));
    cholesky_in_place(
        a.as_mut(),
        LltRegularization {
            dynamic_regularization_delta: 0.0,
            dynamic_regularization_epsilon: 0.0,
        },
        Par::Seq,
        MemStack::new(&mut scratch),
        Default::default(),
    )
    .ok()?;
    solve_in_place_with_conj(
        a.as_ref(),
        Conj::No,
        b.as_mut(),
        Par::Seq,
        MemStack::new(&mut MemBuffer::new(StackReq::EMPTY)),
    );
    Some(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_small_spd_system_and_rejects_an_indefinite_one() {
        // A = [[4, 2], [2, 3]], b = [2, 1]: x = [0.5, 0].
        let a = Mat::from_fn(2, 2, |i, j| [[4.0, 2.0], [2.0, 3.0]][i][j]);
        let b = Mat::from_fn(2, 1, |i, _| [2.0, 1.0][i]);
        let x = cholesky_solve(a, b).expect("positive definite");
        assert!((x[(0, 0)] - 0.5).abs() < 1e-14 && x[(1, 0)].abs() < 1e-14);
        let indefinite = Mat::from_fn(2, 2, |i, j| [[1.0, 2.0], [2.0, 1.0]][i][j]);
        assert!(cholesky_solve(indefinite, Mat::zeros(2, 1)).is_none());
    }
}
