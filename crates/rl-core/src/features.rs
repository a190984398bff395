//! Feature maps `φ(s)` / `φ(s, a)` for linear values (LSTD) and parametric policies.

/// A feature map: writes `dim()` numbers for an observation.
pub trait Features<O: ?Sized> {
    /// Number of features.
    fn dim(&self) -> usize;
    /// Writes `φ(obs)` into `out` (length [`Features::dim`]).
    fn features_into(&self, obs: &O, out: &mut [f64]);

    /// `φ(obs)`, allocated.
    fn features(&self, obs: &O) -> Vec<f64> {
        let mut out = vec![0.0; self.dim()];
        self.features_into(obs, &mut out);
        out
    }
}

impl<O: ?Sized, F: Features<O> + ?Sized> Features<O> for &F {
    fn dim(&self) -> usize {
        (**self).dim()
    }
    fn features_into(&self, obs: &O, out: &mut [f64]) {
        (**self).features_into(obs, out)
    }
}

/// One-hot features of a finite set of `n` states: `φ(s) = e_s`. Out-of-range states map to 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OneHot {
    /// Number of states.
    pub n: usize,
}

impl Features<usize> for OneHot {
    fn dim(&self) -> usize {
        self.n
    }
    fn features_into(&self, obs: &usize, out: &mut [f64]) {
        out.fill(0.0);
        if *obs < self.n {
            out[*obs] = 1.0;
        }
    }
}

/// Features from a closure `f(obs, out)` with a fixed dimension.
#[derive(Debug, Clone)]
pub struct FnFeatures<F> {
    dim: usize,
    f: F,
}

impl<F> FnFeatures<F> {
    /// `dim` features computed by `f(obs, out)`.
    pub fn new(dim: usize, f: F) -> Self {
        FnFeatures { dim, f }
    }
}

impl<O: ?Sized, F: Fn(&O, &mut [f64])> Features<O> for FnFeatures<F> {
    fn dim(&self) -> usize {
        self.dim
    }
    fn features_into(&self, obs: &O, out: &mut [f64]) {
        (self.f)(obs, out)
    }
}

/// Features from a row-major table: row `i` is `φ(i)` (`n × dim`). Out-of-range indices map to 0.
#[derive(Debug, Clone, PartialEq)]
pub struct TableFeatures {
    dim: usize,
    table: Vec<f64>,
}

impl TableFeatures {
    /// From a row-major table with `dim` columns (`table.len()` a multiple of `dim`, `dim ≥ 1`).
    pub fn new(dim: usize, table: Vec<f64>) -> Result<Self, crate::RlError> {
        if dim == 0 || !table.len().is_multiple_of(dim) {
            return Err(crate::RlError::param(
                "dim",
                dim,
                "must be ≥ 1 and divide the table's length",
            ));
        }
        Ok(TableFeatures { dim, table })
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.table.len() / self.dim
    }

    /// The row-major table.
    pub fn table(&self) -> &[f64] {
        &self.table
    }
}

impl Features<usize> for TableFeatures {
    fn dim(&self) -> usize {
        self.dim
    }
    fn features_into(&self, obs: &usize, out: &mut [f64]) {
        if *obs < self.rows() {
            out.copy_from_slice(&self.table[obs * self.dim..(obs + 1) * self.dim]);
        } else {
            out.fill(0.0);
        }
    }
}
