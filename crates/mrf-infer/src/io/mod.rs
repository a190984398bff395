//! Readers and writers: DIMACS max-flow, UAI `MARKOV`, and the `.mrf` v1 text format
//! (docs/design.md §4), plus a writer of toulbar2's `.wcsp` format for exact optima of models
//! whose costs a UAI file cannot carry to toulbar2.
//!
//! Every reader takes plain text or gzip, recognised by the magic bytes `1f 8b` rather than
//! the file name, reads line by line through one reused buffer, and reports malformed input
//! as [`InferError::Parse`](crate::InferError::Parse) naming the file, the 1-based line and
//! what was expected there. Readers never panic and never allocate from a count declared in
//! the file before checking it: pre-allocation is capped and storage grows with what is
//! actually read. Every writer writes atomically (a temporary file in the same folder, then a
//! rename) and compresses when the path ends in `.gz`.

mod dimacs;
mod mrf_text;
mod text;
mod uai;
mod wcsp;

use std::path::Path;

pub use dimacs::*;
pub use mrf_text::*;
pub use uai::*;
pub use wcsp::*;

use crate::error::{InferError, Result};
use crate::model::PairwiseMrf;

/// Reads a model file, choosing the format by extension: `.mrf` ([`read_mrf`]) or `.uai`
/// ([`read_uai`] with default [`UaiOptions`]), each optionally followed by `.gz`.
///
/// A UAI file's arity-0 factors add a constant to every energy; it is dropped here (it does
/// not change which labelling is best). Use [`read_uai`] to keep it, or to choose the cost of
/// zero entries.
pub fn read_model(path: impl AsRef<Path>) -> Result<PairwiseMrf> {
    let path = path.as_ref();
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let stem = name.strip_suffix(".gz").unwrap_or(name);
    if stem.ends_with(".mrf") {
        read_mrf(path)
    } else if stem.ends_with(".uai") {
        Ok(read_uai(path, &UaiOptions::default())?.mrf)
    } else {
        Err(InferError::InvalidParameter {
            name: "model file",
            reason: format!(
                "{}: unknown model format; expected a name ending in .mrf or .uai (optionally .gz)",
                path.display()
            ),
        })
    }
}
