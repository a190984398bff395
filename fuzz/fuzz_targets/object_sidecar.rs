//! `load_object` on an arbitrary sidecar `<stem>.object.toml` (bytes written to a temporary
//! folder beside a tiny valid OBJ with groups `body` and `handle`, an STL and a PLY of the same
//! tetrahedron): an object or a typed parse/read error, never a panic. On success the handle
//! has one flag per triangle and every grip polyline two or more finite points.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use envs::EnvError;
use envs::grasp::load_object;
use libfuzzer_sys::fuzz_target;

const TINY_OBJ: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n\
g body\nf 1 3 2\nf 1 2 4\ng handle\nf 1 4 3\nf 2 3 4\n";
const TINY_PLY: &str = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\n\
property float y\nproperty float z\nelement face 4\nproperty list uchar int vertex_indices\n\
end_header\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n";
const TINY_STL: &str = "solid t\nfacet normal 0 0 -1\nouter loop\nvertex 0 0 0\nvertex 0 1 0\n\
vertex 1 0 0\nendloop\nendfacet\nfacet normal 0 -1 0\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n\
vertex 0 0 1\nendloop\nendfacet\nfacet normal -1 0 0\nouter loop\nvertex 0 0 0\n\
vertex 0 0 1\nvertex 0 1 0\nendloop\nendfacet\nfacet normal 1 1 1\nouter loop\n\
vertex 1 0 0\nvertex 0 1 0\nvertex 0 0 1\nendloop\nendfacet\nendsolid t\n";

/// The folder with the three meshes, made once per process.
fn dir() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("mfp-fuzz-sidecar-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("a temporary folder");
        std::fs::write(d.join("tiny.obj"), TINY_OBJ).expect("write tiny.obj");
        std::fs::write(d.join("tiny.ply"), TINY_PLY).expect("write tiny.ply");
        std::fs::write(d.join("tiny.stl"), TINY_STL).expect("write tiny.stl");
        d
    })
}

fuzz_target!(|data: &[u8]| {
    let sidecar = dir().join("fuzz.object.toml");
    std::fs::write(&sidecar, data).expect("write the sidecar");
    match load_object(&sidecar) {
        Ok(obj) => {
            assert_eq!(obj.handle.len(), obj.mesh.triangles().len());
            assert!(obj.grip.iter().all(|g| g.len() >= 2));
            assert!(
                obj.grip
                    .iter()
                    .flatten()
                    .all(|p| p.iter().all(|c| c.is_finite()))
            );
        }
        Err(EnvError::Parse { .. } | EnvError::Io { .. }) => {}
        Err(e) => panic!("not a parse or read error: {e:?}"),
    }
});
