//! Helpers shared by the integration tests that run the `mfp` binary: running it, reading
//! its one-line JSON contract (docs/design.md §6), and reading the files a run writes.
// Each test crate uses a subset of these.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

/// Runs the `mfp` binary built for the tests with `args` (logs at their default level, `warn`,
/// whatever the caller's `RUST_LOG`).
pub fn mfp(args: &[&str]) -> Output {
    mfp_threads(args, None)
}

/// [`mfp`] with rayon's pool at `threads` threads where given.
pub fn mfp_threads(args: &[&str], threads: Option<usize>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_mfp"));
    c.args(args).env("RUST_LOG", "warn");
    if let Some(t) = threads {
        c.env("RAYON_NUM_THREADS", t.to_string());
    }
    c.output().expect("the mfp binary runs")
}

/// `out`, after asserting that the command succeeded (its stderr and stdout in the message).
pub fn ok(out: &Output) -> &Output {
    assert!(
        out.status.success(),
        "mfp failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    out
}

/// The last line of a successful command's stdout, as the one JSON object it must be.
pub fn last_json(out: &Output) -> Value {
    let stdout = String::from_utf8(ok(out).stdout.clone()).expect("utf-8 stdout");
    let last = stdout.lines().last().expect("a last line");
    serde_json::from_str(last).expect("the last line is one JSON object")
}

/// `mfp ARGS --json`'s object.
pub fn mfp_json(args: &[&str]) -> Value {
    last_json(&mfp(&[args, &["--json"]].concat()))
}

/// A file's bytes; a missing file fails the test naming it.
pub fn bytes(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A JSON file.
pub fn json_file(path: &Path) -> Value {
    serde_json::from_slice(&bytes(path)).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A path as `&str`, for arguments.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 path")
}

/// The files under `root`, as sorted paths relative to it.
pub fn tree(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap_or_else(|e| panic!("{}: {e}", d.display())) {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    out.sort();
    out
}

/// A tiny `mfp grasp`: one procedural mug to train on, another to test on, 2 views, 1 noise
/// seed (2 test views, of which view 0 shows the handle).
pub const TINY_GRASP: [&str; 10] = [
    "grasp",
    "--train",
    "procedural:mug:5",
    "--test",
    "procedural:mug:1",
    "--views",
    "2",
    "--seeds",
    "1",
    "--json",
];
