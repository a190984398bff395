//! `parse_mesh` on arbitrary bytes as STL (ASCII or binary): a valid mesh or a typed parse error naming
//! the file, never a panic, a hang or an allocation out of proportion to the input.
#![no_main]

use envs::EnvError;
use envs::grasp::{MeshFormat, parse_mesh};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    match parse_mesh(data, MeshFormat::Stl, "fuzz.stl") {
        Ok(mesh) => {
            let n = mesh.vertices().len();
            assert!(!mesh.triangles().is_empty());
            assert!(mesh.triangles().iter().flatten().all(|&k| (k as usize) < n));
        }
        Err(EnvError::Parse { file, .. }) => assert_eq!(file, "fuzz.stl"),
        Err(e) => panic!("not a parse error: {e:?}"),
    }
});
