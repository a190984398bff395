//! Mesh checks shared by the object tests.

use std::collections::HashMap;

use envs::grasp::GraspObject;

/// Every directed edge is used once and its reverse once: each undirected edge is shared by
/// exactly two triangles traversing it in opposite directions (closed, consistently oriented).
/// `what` names the mesh in failures.
pub fn assert_watertight(tris: &[[u32; 3]], what: &str) {
    let mut directed = HashMap::new();
    for t in tris {
        for k in 0..3 {
            *directed.entry((t[k], t[(k + 1) % 3])).or_insert(0usize) += 1;
        }
    }
    for (&(a, b), &count) in &directed {
        assert_eq!(count, 1, "{what}: edge {a}→{b} used {count} times");
        assert_eq!(
            directed.get(&(b, a)),
            Some(&1),
            "{what}: edge {a}→{b} has no twin"
        );
    }
}

/// Signed volume of the triangles `tris` of `o` by the divergence theorem, `Σ a·(b×c)/6`:
/// positive for outward normals.
pub fn signed_volume(o: &GraspObject, tris: impl IntoIterator<Item = usize>) -> f64 {
    tris.into_iter()
        .map(|t| {
            let [a, b, c] = o.mesh.triangle(t);
            a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
        })
        .sum()
}
