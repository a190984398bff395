//! A checked view of a point set: a flat coordinate buffer and its dimension.

use crate::GraphError;
use crate::graph::check_node_count;

/// `n` points of dimension `dim`, stored row by row in one flat buffer: point `i` is
/// `data[i * dim..(i + 1) * dim]`.
///
/// Construction checks everything the builders rely on: `dim ≥ 1`, a buffer length that is a
/// multiple of `dim`, at most `u32::MAX` points, and finite coordinates. Arrays of fixed-size rows
/// (`&[[f64; D]]`) are accepted through [`Points::from_rows`] without copying.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Points<'a> {
    data: &'a [f64],
    dim: usize,
}

impl<'a> Points<'a> {
    /// Views `data` as points of dimension `dim`.
    pub fn new(data: &'a [f64], dim: usize) -> Result<Points<'a>, GraphError> {
        if dim == 0 {
            return Err(GraphError::InvalidParameter {
                name: "dim",
                reason: "points must have dimension at least 1".into(),
            });
        }
        if !data.len().is_multiple_of(dim) {
            return Err(GraphError::DimensionMismatch {
                len: data.len(),
                dim,
            });
        }
        check_node_count(data.len() / dim)?;
        if let Some(p) = data.iter().position(|x| !x.is_finite()) {
            return Err(GraphError::NonFinite {
                what: format!("coordinate {} of point {}", p % dim, p / dim),
                value: data[p],
            });
        }
        Ok(Points { data, dim })
    }

    /// Views an array of `D`-dimensional rows as points.
    pub fn from_rows<const D: usize>(rows: &'a [[f64; D]]) -> Result<Points<'a>, GraphError> {
        Points::new(rows.as_flattened(), D)
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.data.len() / self.dim
    }

    /// Whether there are no points.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The coordinates of point `i`.
    ///
    /// # Panics
    /// If `i ≥ len()`, like slice indexing.
    pub fn point(&self, i: usize) -> &'a [f64] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// The flat coordinate buffer.
    pub fn as_flat(&self) -> &'a [f64] {
        self.data
    }
}
