//! Versioned model files: learned models and policies saved with serde + postcard.
//!
//! A file is a small header followed by the payload, both postcard-encoded:
//!
//! | field | type | meaning |
//! |---|---|---|
//! | magic | 8 bytes | `b"MFPMODEL"`: refuses files that are not ours |
//! | format | `u32` | [`FORMAT_VERSION`], the layout of this envelope |
//! | kind | string | [`Persist::KIND`], what the payload is (`"apprentice::GraspModel"`) |
//! | version | `u32` | [`Persist::VERSION`], the payload's schema version |
//! | writer | string | the version of the crate that wrote it, for the error messages |
//! | payload | bytes | the value, postcard |
//!
//! Postcard (not bincode: unmaintained) is compact and exact: an `f64` reads back bit for bit.
//! It is not self-describing, so a file written by a different schema would decode into
//! garbage or fail in the middle; the `kind` and `version` fields make that a clear error
//! before the payload is touched. A type bumps its [`Persist::VERSION`] whenever its
//! serialised form changes.
//!
//! Reading checks the header first, then decodes the payload, and refuses trailing bytes.
//! Postcard's decoder checks every length against the bytes that remain before it allocates,
//! so a corrupt or hostile file is an error, not an allocation of its declared size. Writing
//! is atomic: a temporary file in the same folder, then a rename, so an interrupted save
//! never leaves a half-written model.
//!
//! ```
//! use rl_core::persist::{self, Persist};
//! use serde::{Deserialize, Serialize};
//!
//! #[derive(Debug, PartialEq, Serialize, Deserialize)]
//! struct Weights(Vec<f64>);
//! impl Persist for Weights {
//!     const KIND: &'static str = "example::Weights";
//!     const VERSION: u32 = 1;
//! }
//!
//! let w = Weights(vec![0.5, -1.25]);
//! let bytes = persist::to_bytes(&w)?;
//! assert_eq!(persist::from_bytes::<Weights>(&bytes)?, w);
//! // Another file's bytes, or a truncated one, are errors that say why.
//! assert!(persist::from_bytes::<Weights>(&bytes[..bytes.len() - 1]).is_err());
//! assert!(persist::from_bytes::<Weights>(b"not a model").is_err());
//! # Ok::<(), rl_core::persist::PersistError>(())
//! ```

use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// The first eight bytes of every model file.
pub const MAGIC: [u8; 8] = *b"MFPMODEL";
/// The layout of the envelope (the header's fields).
pub const FORMAT_VERSION: u32 = 1;
/// The largest file [`load`] reads (1 GiB): a bound checked before the file is read.
pub const MAX_FILE_BYTES: u64 = 1 << 30;

/// A type that can be saved in a model file.
pub trait Persist: Serialize + DeserializeOwned {
    /// What the payload is, checked on reading (by convention `crate::Type`).
    const KIND: &'static str;
    /// The payload's schema version: bump it when the serialised form changes.
    const VERSION: u32;
}

/// Why a model file could not be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PersistError {
    /// The file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path involved.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The bytes do not start with [`MAGIC`].
    #[error("not an mfp model file: a model, policy or stored unit starts with `MFPMODEL`")]
    NotAModel,
    /// The envelope's layout is another version.
    #[error(
        "the file has envelope format {found} (written by {writer}); this build reads format \
         {expected}"
    )]
    Format {
        /// The file's format.
        found: u32,
        /// [`FORMAT_VERSION`].
        expected: u32,
        /// Who wrote it.
        writer: String,
    },
    /// The file holds another kind of value.
    #[error("the file holds a `{found}`, not a `{expected}`")]
    Kind {
        /// The file's kind.
        found: String,
        /// The kind asked for.
        expected: &'static str,
    },
    /// The payload's schema is another version.
    #[error(
        "the file holds `{kind}` version {found} (written by {writer}); this build reads \
         version {expected}: re-create the file with this build"
    )]
    Version {
        /// The kind.
        kind: &'static str,
        /// The file's version.
        found: u32,
        /// [`Persist::VERSION`].
        expected: u32,
        /// Who wrote it.
        writer: String,
    },
    /// The bytes are not a valid encoding (truncated, corrupt, trailing bytes).
    #[error("corrupt mfp file ({what}): {reason}")]
    Corrupt {
        /// Which part failed: the header or the payload.
        what: &'static str,
        /// The decoder's message.
        reason: String,
    },
    /// The file is larger than [`MAX_FILE_BYTES`].
    #[error("{}: {bytes} bytes is more than the {MAX_FILE_BYTES} a model file may hold", path.display())]
    TooLarge {
        /// The path.
        path: PathBuf,
        /// Its size.
        bytes: u64,
    },
    /// The value could not be encoded.
    #[error("cannot encode the model: {0}")]
    Encode(String),
}

#[derive(Serialize, Deserialize)]
struct Header {
    magic: [u8; 8],
    format: u32,
    kind: String,
    version: u32,
    writer: String,
}

/// The writer recorded in new files.
fn writer() -> String {
    format!("rl-core {}", env!("CARGO_PKG_VERSION"))
}

/// Encodes `value` with its header.
pub fn to_bytes<T: Persist>(value: &T) -> Result<Vec<u8>, PersistError> {
    let header = Header {
        magic: MAGIC,
        format: FORMAT_VERSION,
        kind: T::KIND.to_string(),
        version: T::VERSION,
        writer: writer(),
    };
    let mut out = postcard::to_stdvec(&header).map_err(|e| PersistError::Encode(e.to_string()))?;
    let payload = postcard::to_stdvec(value).map_err(|e| PersistError::Encode(e.to_string()))?;
    out.extend_from_slice(&payload);
    Ok(out)
}

/// Decodes a value written by [`to_bytes`], checking the header (module docs).
pub fn from_bytes<T: Persist>(bytes: &[u8]) -> Result<T, PersistError> {
    if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
        return Err(PersistError::NotAModel);
    }
    let (header, rest): (Header, &[u8]) =
        postcard::take_from_bytes(bytes).map_err(|e| PersistError::Corrupt {
            what: "header",
            reason: e.to_string(),
        })?;
    if header.format != FORMAT_VERSION {
        return Err(PersistError::Format {
            found: header.format,
            expected: FORMAT_VERSION,
            writer: header.writer,
        });
    }
    if header.kind != T::KIND {
        return Err(PersistError::Kind {
            found: header.kind,
            expected: T::KIND,
        });
    }
    if header.version != T::VERSION {
        return Err(PersistError::Version {
            kind: T::KIND,
            found: header.version,
            expected: T::VERSION,
            writer: header.writer,
        });
    }
    let (value, tail): (T, &[u8]) =
        postcard::take_from_bytes(rest).map_err(|e| PersistError::Corrupt {
            what: "payload",
            reason: e.to_string(),
        })?;
    if !tail.is_empty() {
        return Err(PersistError::Corrupt {
            what: "payload",
            reason: format!("{} bytes after the end of the value", tail.len()),
        });
    }
    Ok(value)
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> PersistError + '_ {
    move |source| PersistError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, then a rename. Creates
/// the parent folder.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PersistError> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    // The thread id keeps two threads of one process apart.
    let tmp = dir.join(format!(
        ".{name}.tmp{}-{:?}",
        std::process::id(),
        std::thread::current().id()
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(io_err(&tmp))?;
        f.write_all(bytes).map_err(io_err(&tmp))?;
        f.sync_all().map_err(io_err(&tmp))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(io_err(path))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Saves `value` to `path` atomically (module docs).
pub fn save<T: Persist>(path: &Path, value: &T) -> Result<(), PersistError> {
    write_atomic(path, &to_bytes(value)?)
}

/// Loads a value saved by [`save`]; the size is checked against [`MAX_FILE_BYTES`] before
/// the file is read.
pub fn load<T: Persist>(path: &Path) -> Result<T, PersistError> {
    let bytes = read_bounded(path)?;
    from_bytes(&bytes)
}

/// Reads a whole file after checking its size against [`MAX_FILE_BYTES`].
pub fn read_bounded(path: &Path) -> Result<Vec<u8>, PersistError> {
    let meta = std::fs::metadata(path).map_err(io_err(path))?;
    if meta.len() > MAX_FILE_BYTES {
        return Err(PersistError::TooLarge {
            path: path.to_path_buf(),
            bytes: meta.len(),
        });
    }
    std::fs::read(path).map_err(io_err(path))
}

/// The encoding of [`Vec<f64>`] policies and weights: a parameter vector as a model file.
impl Persist for Vec<f64> {
    const KIND: &'static str = "Vec<f64>";
    const VERSION: u32 = 1;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct A {
        x: Vec<f64>,
        name: String,
    }
    impl Persist for A {
        const KIND: &'static str = "test::A";
        const VERSION: u32 = 3;
    }
    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct ANext {
        x: Vec<f64>,
        name: String,
    }
    impl Persist for ANext {
        const KIND: &'static str = "test::A";
        const VERSION: u32 = 4;
    }
    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct B(u8);
    impl Persist for B {
        const KIND: &'static str = "test::B";
        const VERSION: u32 = 3;
    }

    fn a() -> A {
        A {
            x: vec![0.1, f64::MIN_POSITIVE, -0.0, 1e300],
            name: "α".into(),
        }
    }

    #[test]
    fn values_round_trip_bit_for_bit() {
        let bytes = to_bytes(&a()).unwrap();
        let back: A = from_bytes(&bytes).unwrap();
        assert_eq!(back.name, "α");
        for (x, y) in back.x.iter().zip(&a().x) {
            assert_eq!(x.to_bits(), y.to_bits());
        }
    }

    #[test]
    fn other_versions_kinds_and_garbage_are_named_errors() {
        let bytes = to_bytes(&a()).unwrap();
        let e = from_bytes::<ANext>(&bytes).unwrap_err();
        assert!(matches!(
            e,
            PersistError::Version {
                found: 3,
                expected: 4,
                ..
            }
        ));
        assert!(e.to_string().contains("version 3"), "{e}");
        assert!(matches!(
            from_bytes::<B>(&bytes).unwrap_err(),
            PersistError::Kind { .. }
        ));
        assert!(matches!(
            from_bytes::<A>(b"MFPMODE").unwrap_err(),
            PersistError::NotAModel
        ));
        let mut more = bytes.clone();
        more.push(0);
        assert!(matches!(
            from_bytes::<A>(&more).unwrap_err(),
            PersistError::Corrupt { .. }
        ));
        // Every truncation is an error, never a panic.
        for n in 0..bytes.len() {
            assert!(from_bytes::<A>(&bytes[..n]).is_err(), "{n}");
        }
        // Another envelope format.
        let mut other = bytes.clone();
        other[8] = 9;
        assert!(matches!(
            from_bytes::<A>(&other).unwrap_err(),
            PersistError::Format { found: 9, .. }
        ));
    }

    #[test]
    fn a_huge_declared_length_is_an_error_not_an_allocation() {
        // Header, then a Vec<f64> claiming 2^60 elements with no bytes behind it.
        let mut bytes = to_bytes(&A {
            x: Vec::new(),
            name: String::new(),
        })
        .unwrap();
        bytes.truncate(bytes.len() - 2);
        bytes.extend_from_slice(&[0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x10]);
        assert!(from_bytes::<A>(&bytes).is_err());
    }

    #[test]
    fn saves_are_atomic_files() {
        let dir = std::env::temp_dir().join(format!("rl-core-persist-{}", std::process::id()));
        let path = dir.join("sub/a.mfpm");
        save(&path, &a()).unwrap();
        assert_eq!(load::<A>(&path).unwrap(), a());
        let names: Vec<_> = std::fs::read_dir(path.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
        assert!(matches!(
            load::<A>(&dir.join("missing")).unwrap_err(),
            PersistError::Io { .. }
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
