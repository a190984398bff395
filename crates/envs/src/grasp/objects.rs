//! Objects to grasp, read from disk (docs/design.md §4): a mesh (OBJ, STL or PLY) and a sidecar
//! `<stem>.object.toml` beside it naming the handle (OBJ groups or face indices) and its grip
//! axis. The result is a [`GraspObject`] in metres with `+z` up.
//!
//! The OBJ reader is our own rather than `tobj`'s: `tobj` splits a file into models and reports
//! errors without line numbers, while we need each face's group and errors that name the line.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::Point3;
use serde::Deserialize;
use toml::Spanned;

use super::mesh::{GraspObject, Mesh};
use crate::error::EnvError;

mod procedural;
mod shapes;

pub use procedural::{BoxShape, CupShape, MugShape, PanShape, sphere_mesh};
pub use shapes::{
    BottleShape, BucketShape, KettleShape, PROCEDURAL_KINDS, PitcherShape, RingMugShape,
    TeapotShape, procedural_object,
};

/// Reads the object described by the sidecar file `sidecar` (a `<stem>.object.toml`): parses
/// the sidecar, loads the mesh it names (relative to the sidecar's folder; the format follows
/// the extension `.obj`, `.stl` or `.ply`), scales it to metres, turns a `+y`-up mesh to `+z`
/// up (a rotation of +90° about x: `(x, y, z) ↦ (x, −z, y)`), and marks the handle triangles.
///
/// `handle_faces` indexes the mesh file's faces in file order, from 0 (a polygon of an OBJ or
/// PLY file, fan-triangulated, marks all of its triangles; for STL, facets whose corners merge
/// into fewer than three distinct vertices are dropped but keep their index).
///
/// Errors: [`EnvError::Io`] for a file that cannot be read; [`EnvError::Parse`] naming the file,
/// the line where there is one, and what was expected, for a malformed sidecar or mesh, an
/// unknown handle group, a face index out of range, a grip polyline of fewer than two points.
pub fn load_object(sidecar: impl AsRef<Path>) -> Result<GraspObject, EnvError> {
    let sidecar = sidecar.as_ref();
    let side_name = sidecar.display().to_string();
    let text = read_text(sidecar)?;
    let spec: Sidecar = toml::from_str(&text).map_err(|e| EnvError::Parse {
        file: side_name.clone(),
        line: e.span().map(|s| line_of(&text, s.start)),
        expected: e.message().to_string(),
    })?;
    let at = |span: std::ops::Range<usize>, expected: String| EnvError::Parse {
        file: side_name.clone(),
        line: Some(line_of(&text, span.start)),
        expected,
    };

    let scale = match spec.units.get_ref().as_str() {
        "m" => 1.0,
        "cm" => 0.01,
        "mm" => 0.001,
        other => {
            return Err(at(
                spec.units.span(),
                format!("units \"m\", \"cm\" or \"mm\", found \"{other}\""),
            ));
        }
    };
    let y_up = match spec.up.get_ref().as_str() {
        "z" => false,
        "y" => true,
        other => {
            return Err(at(
                spec.up.span(),
                format!("up \"z\" or \"y\", found \"{other}\""),
            ));
        }
    };
    // Metres, +z up: the same map for mesh vertices and grip points.
    let to_frame = |p: [f64; 3]| {
        let [x, y, z] = p.map(|c| c * scale);
        if y_up {
            Point3::new(x, -z, y)
        } else {
            Point3::new(x, y, z)
        }
    };

    let mut grip = Vec::with_capacity(spec.grip.len());
    for g in &spec.grip {
        let pts = g.points.get_ref();
        if pts.len() < 2 {
            return Err(at(
                g.points.span(),
                format!(
                    "a grip polyline of at least two points, found {}",
                    pts.len()
                ),
            ));
        }
        let mut line = Vec::with_capacity(pts.len());
        for p in pts {
            if !p.get_ref().iter().all(|c| c.is_finite()) {
                return Err(at(p.span(), "a grip point of finite coordinates".into()));
            }
            line.push(to_frame(*p.get_ref()));
        }
        grip.push(line);
    }

    let mesh_path: PathBuf = sidecar
        .parent()
        .unwrap_or(Path::new(""))
        .join(spec.mesh.get_ref());
    let mesh_name = mesh_path.display().to_string();
    let ext = mesh_path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let format = match ext.as_deref() {
        Some("obj") => MeshFormat::Obj,
        Some("stl") => MeshFormat::Stl,
        Some("ply") => MeshFormat::Ply,
        _ => {
            return Err(at(
                spec.mesh.span(),
                "a mesh file ending in .obj, .stl or .ply".into(),
            ));
        }
    };
    let raw = parse_raw(&read_bytes(&mesh_path)?, format, &mesh_name)?;

    let mut handle = vec![false; raw.triangles.len()];
    match (&spec.handle_groups, &spec.handle_faces) {
        (Some(_), Some(f)) => {
            return Err(at(
                f.span(),
                "either handle_groups or handle_faces, not both".into(),
            ));
        }
        (Some(groups), None) => {
            // One pass over the triangles whatever the number of groups named (a pass per
            // named group, and a linear search per name, were quadratic).
            let index: HashMap<&str, usize> = raw
                .groups
                .iter()
                .enumerate()
                .map(|(k, n)| (n.as_str(), k))
                .collect();
            let mut wanted = vec![false; raw.groups.len()];
            for g in groups.get_ref() {
                let Some(&k) = index.get(g.get_ref().as_str()) else {
                    return Err(at(
                        g.span(),
                        format!(
                            "a group of {mesh_name} (it has: {})",
                            if raw.groups.is_empty() {
                                "none".to_string()
                            } else {
                                raw.groups.join(", ")
                            }
                        ),
                    ));
                };
                wanted[k] = true;
            }
            let set_is_handle: Vec<bool> = raw
                .group_sets
                .iter()
                .map(|set| set.iter().any(|&k| wanted[k as usize]))
                .collect();
            for (h, &set) in handle.iter_mut().zip(&raw.tri_group_set) {
                *h = set_is_handle[set as usize];
            }
        }
        (None, Some(faces)) => {
            let mut is_handle_face = vec![false; raw.face_count];
            for f in faces.get_ref() {
                let i = *f.get_ref();
                if i < 0 || i as u64 >= raw.face_count as u64 {
                    return Err(at(
                        f.span(),
                        format!(
                            "a face index in 0..{} ({mesh_name} has {} faces), found {i}",
                            raw.face_count, raw.face_count
                        ),
                    ));
                }
                is_handle_face[i as usize] = true;
            }
            for (h, &f) in handle.iter_mut().zip(&raw.tri_face) {
                *h = is_handle_face[f as usize];
            }
        }
        (None, None) => {}
    }

    let vertices = raw.vertices.into_iter().map(to_frame).collect();
    let mesh = valid_mesh(vertices, raw.triangles, &mesh_name)?;
    GraspObject::new(spec.name.into_inner(), mesh, handle, grip).map_err(|e| EnvError::Parse {
        file: side_name.clone(),
        line: None,
        expected: format!("a consistent handle and grip ({e})"),
    })
}

/// The format of a mesh file, for [`parse_mesh`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MeshFormat {
    /// Wavefront OBJ text (vertices, faces, groups).
    Obj,
    /// STL, ASCII or binary.
    Stl,
    /// PLY, ASCII or binary little-endian.
    Ply,
}

/// Parses the bytes of a mesh file in `format`, as [`load_object`] does, into a validated
/// [`Mesh`] in the file's own units and axes (no scaling, no change of up axis, no handle).
/// `file` names the input in errors.
///
/// Errors: [`EnvError::Parse`] naming `file` (and the line, for text formats) for malformed
/// input, text that is not UTF-8 (OBJ), or a mesh that fails [`Mesh::new`].
pub fn parse_mesh(bytes: &[u8], format: MeshFormat, file: &str) -> Result<Mesh, EnvError> {
    let raw = parse_raw(bytes, format, file)?;
    let vertices = raw.vertices.into_iter().map(Point3::from).collect();
    valid_mesh(vertices, raw.triangles, file)
}

/// The raw mesh of a file's bytes in `format` (OBJ decoded as UTF-8 first).
fn parse_raw(bytes: &[u8], format: MeshFormat, file: &str) -> Result<RawMesh, EnvError> {
    Ok(match format {
        MeshFormat::Obj => {
            let text = std::str::from_utf8(bytes).map_err(|e| EnvError::Parse {
                file: file.to_string(),
                line: None,
                expected: format!("UTF-8 text ({e})"),
            })?;
            parse_obj(text, file)?
        }
        MeshFormat::Stl => parse_stl(bytes, file)?,
        MeshFormat::Ply => parse_ply(bytes, file)?,
    })
}

/// [`Mesh::new`], its errors reported as a parse error of `file`.
fn valid_mesh(
    vertices: Vec<Point3<f64>>,
    triangles: Vec<[u32; 3]>,
    file: &str,
) -> Result<Mesh, EnvError> {
    Mesh::new(vertices, triangles).map_err(|e| EnvError::Parse {
        file: file.to_string(),
        line: None,
        expected: format!("a valid triangle mesh ({e})"),
    })
}

/// The sidecar `<stem>.object.toml`, with spans so that errors can name lines.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Sidecar {
    name: Spanned<String>,
    mesh: Spanned<String>,
    units: Spanned<String>,
    up: Spanned<String>,
    handle_groups: Option<Spanned<Vec<Spanned<String>>>>,
    handle_faces: Option<Spanned<Vec<Spanned<i64>>>>,
    #[serde(default)]
    grip: Vec<Grip>,
}

/// One `[[grip]]` table.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Grip {
    points: Spanned<Vec<Spanned<[f64; 3]>>>,
}

/// A mesh as read from a file, in file units and axes, before validation.
#[derive(Debug, Default)]
struct RawMesh {
    vertices: Vec<[f64; 3]>,
    triangles: Vec<[u32; 3]>,
    /// The file face (0-based, file order) each triangle comes from.
    tri_face: Vec<u32>,
    /// Number of faces in the file.
    face_count: usize,
    /// Group names (OBJ only), in order of first appearance.
    groups: Vec<String>,
    /// Distinct sets of groups (indices into `groups`) that faces belong to.
    group_sets: Vec<Vec<u32>>,
    /// The group set of each triangle.
    tri_group_set: Vec<u32>,
}

impl RawMesh {
    /// Adds a polygon as a triangle fan `(c0, ck, ck+1)` (exact for the convex planar faces that
    /// mesh files hold).
    fn push_polygon(&mut self, corners: &[u32], group_set: u32) {
        let face = self.face_count as u32;
        for k in 1..corners.len() - 1 {
            self.triangles
                .push([corners[0], corners[k], corners[k + 1]]);
            self.tri_face.push(face);
            self.tri_group_set.push(group_set);
        }
        self.face_count += 1;
    }
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, EnvError> {
    std::fs::read(path).map_err(|e| EnvError::Io {
        file: path.display().to_string(),
        message: e.to_string(),
    })
}

fn read_text(path: &Path) -> Result<String, EnvError> {
    let bytes = read_bytes(path)?;
    String::from_utf8(bytes).map_err(|e| EnvError::Parse {
        file: path.display().to_string(),
        line: None,
        expected: format!("UTF-8 text ({e})"),
    })
}

/// The 1-based line of byte offset `at` in `text`.
fn line_of(text: &str, at: usize) -> usize {
    1 + text.as_bytes()[..at.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
}

/// Parses Wavefront OBJ text: `v x y z [w]`, `f i[/t][/n] …` (1-based or negative relative
/// indices, at least three corners), `g name …` (a face belongs to every group named by the
/// last `g`; faces before any `g` to none). Other statements (normals, texture coordinates,
/// materials, smoothing groups, objects) carry nothing we use and are skipped.
fn parse_obj(text: &str, file: &str) -> Result<RawMesh, EnvError> {
    let err = |line: usize, expected: String| EnvError::Parse {
        file: file.to_string(),
        line: Some(line),
        expected,
    };
    let mut raw = RawMesh::default();
    raw.group_sets.push(Vec::new());
    let mut current_set = 0u32;
    let mut corners: Vec<u32> = Vec::new();
    let mut marks = CornerMarks::default();
    // Indices of group names and group sets: linear searches made many `g` lines quadratic.
    let mut group_index: HashMap<String, u32> = HashMap::new();
    let mut set_index: HashMap<Vec<u32>, u32> = HashMap::from([(Vec::new(), 0)]);
    for (i, line) in text.lines().enumerate() {
        let ln = i + 1;
        let mut tok = line.split_whitespace();
        match tok.next() {
            Some("v") => {
                let mut c = [0.0; 3];
                for x in &mut c {
                    *x = tok
                        .next()
                        .and_then(|t| t.parse::<f64>().ok())
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| {
                            err(ln, "a vertex `v x y z` of three finite numbers".into())
                        })?;
                }
                if raw.vertices.len() >= u32::MAX as usize {
                    return Err(err(ln, "at most u32::MAX vertices".into()));
                }
                raw.vertices.push(c);
            }
            Some("f") => {
                corners.clear();
                let n = raw.vertices.len() as i64;
                for t in tok {
                    let first = t.split('/').next().unwrap_or("");
                    let k: i64 = first.parse().map_err(|_| {
                        err(
                            ln,
                            format!("a face corner `i[/t][/n]` with integer i, found `{t}`"),
                        )
                    })?;
                    // OBJ indices are 1-based; negative ones count back from the last vertex.
                    let idx = if k > 0 { k - 1 } else { n + k };
                    if k == 0 || idx < 0 || idx >= n {
                        return Err(err(
                            ln,
                            format!("a vertex index in 1..={n} or -{n}..=-1, found {k}"),
                        ));
                    }
                    let idx = idx as u32;
                    if !marks.first_use(idx, raw.face_count, raw.vertices.len()) {
                        return Err(err(
                            ln,
                            format!("distinct face corners, vertex {k} repeats"),
                        ));
                    }
                    corners.push(idx);
                }
                if corners.len() < 3 {
                    return Err(err(
                        ln,
                        format!("a face of at least three corners, found {}", corners.len()),
                    ));
                }
                raw.push_polygon(&corners, current_set);
            }
            Some("g") => {
                let mut set: Vec<u32> = Vec::new();
                for name in tok {
                    let k = *group_index.entry(name.to_string()).or_insert_with(|| {
                        raw.groups.push(name.to_string());
                        (raw.groups.len() - 1) as u32
                    });
                    set.push(k);
                }
                set.sort_unstable();
                set.dedup();
                current_set = *set_index.entry(set).or_insert_with_key(|set| {
                    raw.group_sets.push(set.clone());
                    (raw.group_sets.len() - 1) as u32
                });
            }
            _ => {}
        }
    }
    Ok(raw)
}

/// Parses ASCII or binary STL with `stl_io` (which merges equal corners into shared vertices).
fn parse_stl(bytes: &[u8], file: &str) -> Result<RawMesh, EnvError> {
    let mut cursor = std::io::Cursor::new(bytes);
    let m = stl_io::read_stl(&mut cursor).map_err(|e| EnvError::Parse {
        file: file.to_string(),
        line: None,
        expected: format!("an ASCII or binary STL file ({e})"),
    })?;
    if m.vertices.len() > u32::MAX as usize {
        return Err(EnvError::Parse {
            file: file.to_string(),
            line: None,
            expected: "at most u32::MAX distinct vertices".into(),
        });
    }
    let mut raw = RawMesh {
        vertices: m.vertices.iter().map(|v| v.0.map(f64::from)).collect(),
        group_sets: vec![Vec::new()],
        ..RawMesh::default()
    };
    for f in &m.faces {
        let [a, b, c] = f.vertices;
        if a == b || b == c || a == c {
            // A facet too small for distinct f32 corners: no surface to keep, but it keeps its
            // index so that `handle_faces` counts facets as the file does.
            raw.face_count += 1;
            continue;
        }
        raw.push_polygon(&[a as u32, b as u32, c as u32], 0);
    }
    Ok(raw)
}

/// A PLY scalar type.
#[derive(Clone, Copy)]
enum PlyType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl PlyType {
    fn parse(name: &str) -> Option<PlyType> {
        Some(match name {
            "char" | "int8" => PlyType::I8,
            "uchar" | "uint8" => PlyType::U8,
            "short" | "int16" => PlyType::I16,
            "ushort" | "uint16" => PlyType::U16,
            "int" | "int32" => PlyType::I32,
            "uint" | "uint32" => PlyType::U32,
            "float" | "float32" => PlyType::F32,
            "double" | "float64" => PlyType::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            PlyType::I8 | PlyType::U8 => 1,
            PlyType::I16 | PlyType::U16 => 2,
            PlyType::I32 | PlyType::U32 | PlyType::F32 => 4,
            PlyType::F64 => 8,
        }
    }

    fn is_integer(self) -> bool {
        !matches!(self, PlyType::F32 | PlyType::F64)
    }

    /// Reads one little-endian value (exact in f64 for every PLY type).
    fn read_le(self, b: &[u8]) -> f64 {
        match self {
            PlyType::I8 => f64::from(b[0] as i8),
            PlyType::U8 => f64::from(b[0]),
            PlyType::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            PlyType::U16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
            PlyType::I32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            PlyType::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            PlyType::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            PlyType::F64 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        }
    }
}

/// A PLY property: a scalar, or a list with its count type and item type.
struct PlyProperty {
    name: String,
    count: Option<PlyType>,
    ty: PlyType,
}

struct PlyElement {
    name: String,
    count: usize,
    props: Vec<PlyProperty>,
}

/// Parses PLY, ASCII or binary little-endian: `x y z` of element `vertex` (any scalar type) and
/// the list `vertex_indices` (or `vertex_index`) of element `face`; other elements and
/// properties are read past. Element counts are checked against the bytes left before anything
/// is allocated from them.
fn parse_ply(bytes: &[u8], file: &str) -> Result<RawMesh, EnvError> {
    let err = |line: Option<usize>, expected: String| EnvError::Parse {
        file: file.to_string(),
        line,
        expected,
    };
    // The header is ASCII lines up to `end_header`.
    let mut pos = 0usize;
    let mut ln = 0usize;
    let next_line = |pos: &mut usize| next_line(bytes, pos);
    let header_line = |pos: &mut usize, ln: &mut usize| -> Result<String, EnvError> {
        *ln += 1;
        let l = next_line(pos)
            .ok_or_else(|| err(Some(*ln), "a header line before `end_header`".into()))?;
        String::from_utf8(l.to_vec()).map_err(|_| err(Some(*ln), "an ASCII header line".into()))
    };
    if header_line(&mut pos, &mut ln)?.trim() != "ply" {
        return Err(err(Some(1), "the magic line `ply`".into()));
    }
    let mut binary = None;
    let mut elements: Vec<PlyElement> = Vec::new();
    loop {
        let l = header_line(&mut pos, &mut ln)?;
        let tok: Vec<&str> = l.split_whitespace().collect();
        match tok.as_slice() {
            ["end_header"] => break,
            ["comment", ..] | ["obj_info", ..] | [] => {}
            ["format", "ascii", _] => binary = Some(false),
            ["format", "binary_little_endian", _] => binary = Some(true),
            ["format", ..] => {
                return Err(err(
                    Some(ln),
                    "`format ascii 1.0` or `format binary_little_endian 1.0`".into(),
                ));
            }
            ["element", name, count] => {
                let count = count.parse::<usize>().map_err(|_| {
                    err(Some(ln), "an element count, a non-negative integer".into())
                })?;
                // Every element takes at least one byte: a count beyond the file is a lie.
                if count > bytes.len() {
                    return Err(err(
                        Some(ln),
                        format!("an element count within the file's {} bytes", bytes.len()),
                    ));
                }
                elements.push(PlyElement {
                    name: name.to_string(),
                    count,
                    props: Vec::new(),
                });
            }
            ["property", "list", ct, it, name] => {
                let (Some(ct), Some(it)) = (PlyType::parse(ct), PlyType::parse(it)) else {
                    return Err(err(Some(ln), "PLY scalar types for the list".into()));
                };
                if !ct.is_integer() {
                    return Err(err(Some(ln), "an integer list count type".into()));
                }
                let e = elements.last_mut().ok_or_else(|| {
                    err(Some(ln), "an `element` line before its properties".into())
                })?;
                e.props.push(PlyProperty {
                    name: name.to_string(),
                    count: Some(ct),
                    ty: it,
                });
            }
            ["property", ty, name] => {
                let ty = PlyType::parse(ty)
                    .ok_or_else(|| err(Some(ln), format!("a PLY scalar type, found `{ty}`")))?;
                let e = elements.last_mut().ok_or_else(|| {
                    err(Some(ln), "an `element` line before its properties".into())
                })?;
                e.props.push(PlyProperty {
                    name: name.to_string(),
                    count: None,
                    ty,
                });
            }
            _ => return Err(err(Some(ln), format!("a PLY header line, found `{l}`"))),
        }
    }
    let binary = binary.ok_or_else(|| err(None, "a `format` line in the header".into()))?;

    let mut raw = RawMesh {
        group_sets: vec![Vec::new()],
        ..RawMesh::default()
    };
    let mut values: Vec<f64> = Vec::new();
    let mut corners: Vec<u32> = Vec::new();
    let mut marks = CornerMarks::default();
    let mut saw_vertex = false;
    for e in &elements {
        let is_vertex = e.name == "vertex";
        let is_face = e.name == "face";
        let xyz = ["x", "y", "z"].map(|n| {
            e.props
                .iter()
                .position(|p| p.name == n && p.count.is_none())
        });
        let list = e.props.iter().position(|p| {
            p.count.is_some() && (p.name == "vertex_indices" || p.name == "vertex_index")
        });
        if is_vertex {
            if xyz.iter().any(Option::is_none) {
                return Err(err(
                    None,
                    "scalar properties x, y, z in element `vertex`".into(),
                ));
            }
            saw_vertex = true;
            raw.vertices
                .reserve(e.count.min(bytes.len() - pos.min(bytes.len())));
        }
        if is_face && list.is_none() {
            return Err(err(
                None,
                "a list property `vertex_indices` in element `face`".into(),
            ));
        }
        if is_face && !saw_vertex {
            return Err(err(None, "element `vertex` before element `face`".into()));
        }
        if binary && e.props.is_empty() {
            // Nothing to read, however large the count (looping over it could take minutes).
            continue;
        }
        for k in 0..e.count {
            // One element: its scalars (and the chosen list's items) into `values`.
            values.clear();
            corners.clear();
            if binary {
                for (pi, p) in e.props.iter().enumerate() {
                    let short = || {
                        err(
                            None,
                            format!(
                                "{} bytes for {} {k} (file ends at byte {})",
                                p.ty.size(),
                                e.name,
                                bytes.len()
                            ),
                        )
                    };
                    let n = match p.count {
                        None => 1,
                        Some(ct) => {
                            let b = bytes.get(pos..pos + ct.size()).ok_or_else(short)?;
                            pos += ct.size();
                            let n = ct.read_le(b);
                            if n < 0.0 {
                                return Err(err(
                                    None,
                                    format!("a non-negative list count in {} {k}", e.name),
                                ));
                            }
                            n as usize
                        }
                    };
                    let len = n.checked_mul(p.ty.size()).ok_or_else(short)?;
                    let b = bytes.get(pos..pos + len).ok_or_else(short)?;
                    pos += len;
                    if p.count.is_none() {
                        values.push(p.ty.read_le(b));
                    } else if Some(pi) == list && is_face {
                        for c in b.chunks_exact(p.ty.size()) {
                            push_corner(
                                &mut corners,
                                &mut marks,
                                raw.face_count,
                                p.ty.read_le(c),
                                raw.vertices.len(),
                            )
                            .map_err(|m| err(None, format!("{m} in face {k}")))?;
                        }
                    }
                    if p.count.is_none() {
                        continue;
                    }
                    values.push(f64::NAN); // keeps scalar positions aligned with `props`
                }
            } else {
                ln += 1;
                let l = next_line(&mut pos).ok_or_else(|| {
                    err(
                        Some(ln),
                        format!("a line for {} {k} of {}", e.name, e.count),
                    )
                })?;
                let l =
                    std::str::from_utf8(l).map_err(|_| err(Some(ln), "ASCII numbers".into()))?;
                let mut tok = l.split_whitespace();
                let mut num = |what: &str| -> Result<f64, EnvError> {
                    tok.next()
                        .and_then(|t| t.parse::<f64>().ok())
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| {
                            err(Some(ln), format!("a number ({what}) for {} {k}", e.name))
                        })
                };
                for (pi, p) in e.props.iter().enumerate() {
                    match p.count {
                        None => values.push(num(&p.name)?),
                        Some(_) => {
                            let n = num("list count")?;
                            if n < 0.0 || n.fract() != 0.0 || n > l.len() as f64 {
                                return Err(err(
                                    Some(ln),
                                    format!("a list count that fits the line for {} {k}", e.name),
                                ));
                            }
                            for _ in 0..n as usize {
                                let v = num(&p.name)?;
                                if Some(pi) == list && is_face {
                                    push_corner(
                                        &mut corners,
                                        &mut marks,
                                        raw.face_count,
                                        v,
                                        raw.vertices.len(),
                                    )
                                    .map_err(|m| err(Some(ln), m))?;
                                }
                            }
                            values.push(f64::NAN);
                        }
                    }
                }
            }
            if is_vertex {
                let c = xyz.map(|i| values[i.unwrap_or(0)]);
                if !c.iter().all(|x| x.is_finite()) {
                    return Err(err(
                        (!binary).then_some(ln),
                        format!("finite coordinates for vertex {k}"),
                    ));
                }
                if raw.vertices.len() >= u32::MAX as usize {
                    return Err(err(None, "at most u32::MAX vertices".into()));
                }
                raw.vertices.push(c);
            } else if is_face {
                if corners.len() < 3 {
                    return Err(err(
                        (!binary).then_some(ln),
                        format!("a face of at least three distinct corners (face {k})"),
                    ));
                }
                raw.push_polygon(&corners, 0);
            }
        }
    }
    Ok(raw)
}

/// The line of `bytes` starting at `*pos` (without `\n` or `\r\n`), advancing `*pos` past it.
fn next_line<'a>(bytes: &'a [u8], pos: &mut usize) -> Option<&'a [u8]> {
    if *pos >= bytes.len() {
        return None;
    }
    let rest = &bytes[*pos..];
    let end = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
    *pos += (end + 1).min(rest.len());
    let line = &rest[..end];
    Some(line.strip_suffix(b"\r").unwrap_or(line))
}

/// Adds a corner of face `face` after checking that it is an in-range integer not yet in the
/// face.
fn push_corner(
    corners: &mut Vec<u32>,
    marks: &mut CornerMarks,
    face: usize,
    v: f64,
    n_vertices: usize,
) -> Result<(), String> {
    if v < 0.0 || v.fract() != 0.0 || v >= n_vertices as f64 {
        return Err(format!("a vertex index in 0..{n_vertices}, found {v}"));
    }
    let v = v as u32;
    if !marks.first_use(v, face, n_vertices) {
        return Err(format!("distinct face corners, vertex {v} repeats"));
    }
    corners.push(v);
    Ok(())
}

/// Which vertices the face being read already uses, in O(1) per corner (a search of the
/// corners so far made a face of n corners cost O(n²)): `mark[v]` is one more than the number
/// of the last face that used vertex `v`, 0 for none.
#[derive(Default)]
struct CornerMarks {
    mark: Vec<usize>,
}

impl CornerMarks {
    /// Whether vertex `v < n_vertices` is new to face `face`; marks it used.
    fn first_use(&mut self, v: u32, face: usize, n_vertices: usize) -> bool {
        if self.mark.len() < n_vertices {
            self.mark.resize(n_vertices, 0);
        }
        let m = &mut self.mark[v as usize];
        let fresh = *m != face + 1;
        *m = face + 1;
        fresh
    }
}

#[cfg(test)]
mod tests {
    //! Regression inputs for the readers' slow paths, found by timing large crafted files on
    //! the fuzz targets' builds (30 s to over 3 minutes each for files of 1.4 to 4 MB before
    //! the fixes; milliseconds after).

    use std::fmt::Write as _;
    use std::time::{Duration, Instant};

    use super::*;

    /// Runs `f`, which must take well under the seconds-to-minutes of a quadratic reader.
    fn quick<T>(what: &str, f: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let out = f();
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "{what}: {:?}",
            t.elapsed()
        );
        out
    }

    #[test]
    fn many_group_statements_take_linear_time() {
        let mut s = String::new();
        for i in 0..100_000 {
            let _ = writeln!(s, "g a{i}");
        }
        s.push_str("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\ng a7 a5 a7\nf 3 2 1\n");
        let raw = quick("100k groups", || parse_obj(&s, "groups.obj")).unwrap();
        assert_eq!(raw.groups.len(), 100_000);
        assert_eq!(raw.group_sets[raw.tri_group_set[0] as usize], [99_999]);
        assert_eq!(raw.group_sets[raw.tri_group_set[1] as usize], [5, 7]);
    }

    #[test]
    fn faces_of_many_corners_take_linear_time() {
        let n = 300_000;
        let mut obj = "v 0 0 0\n".repeat(n);
        obj.push('f');
        for i in 1..=n {
            let _ = write!(obj, " {i}");
        }
        let raw = quick("OBJ face", || parse_obj(&obj, "face.obj")).unwrap();
        assert_eq!((raw.face_count, raw.triangles.len()), (1, n - 2));
        // A repeat is still found, and named.
        obj.push_str(" 17\n");
        let e = quick("OBJ repeat", || parse_obj(&obj, "face.obj")).unwrap_err();
        assert!(e.to_string().contains("vertex 17 repeats"), "{e}");
        // The same face in binary PLY.
        let mut ply = format!(
            "ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\n\
             property float y\nproperty float z\nelement face 1\n\
             property list int int vertex_indices\nend_header\n"
        )
        .into_bytes();
        ply.extend(std::iter::repeat_n(0u8, 12 * n));
        ply.extend((n as i32).to_le_bytes());
        for i in 0..n as i32 {
            ply.extend(i.to_le_bytes());
        }
        let raw = quick("PLY face", || parse_ply(&ply, "face.ply")).unwrap();
        assert_eq!((raw.face_count, raw.triangles.len()), (1, n - 2));
        // Corners may be reused by the next face: marks are per face.
        let mesh = parse_mesh(
            b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n\
              property float z\nelement face 2\nproperty list uchar int vertex_indices\n\
              end_header\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 1 3\n",
            MeshFormat::Ply,
            "two.ply",
        )
        .unwrap();
        assert_eq!(mesh.triangles(), [[0, 1, 2], [0, 1, 3]]);
    }

    #[test]
    fn property_less_binary_ply_elements_are_skipped() {
        // 1000 elements of a million items each, none with a property: no byte to read, and a
        // loop over 10⁹ empty items before the fix.
        let len = 1_000_000;
        let mut head = String::from("ply\nformat binary_little_endian 1.0\n");
        for k in 0..1000 {
            let _ = writeln!(head, "element empty{k} {len}");
        }
        head.push_str(
            "element vertex 3\nproperty uchar x\nproperty uchar y\nproperty uchar z\n\
             element face 1\nproperty list uchar uchar vertex_indices\nend_header\n",
        );
        let mut ply = head.into_bytes();
        ply.extend([0, 0, 0, 1, 0, 0, 0, 1, 0, 3, 0, 1, 2]);
        ply.resize(len, 0);
        let mesh = quick("empty elements", || {
            parse_mesh(&ply, MeshFormat::Ply, "empty.ply")
        })
        .unwrap();
        assert_eq!(mesh.triangles(), [[0, 1, 2]]);
        assert_eq!(mesh.vertices()[1], Point3::new(1.0, 0.0, 0.0));
    }

    #[test]
    fn many_handle_groups_take_linear_time() {
        let dir = tempfile::tempdir().unwrap();
        let mut obj = String::from("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n");
        for i in 0..40_000 {
            let _ = writeln!(obj, "g body{i}\nf 1 3 2");
        }
        obj.push_str("g handle body3\nf 1 2 4\nf 2 3 4\n");
        std::fs::write(dir.path().join("m.obj"), obj).unwrap();
        let names: Vec<String> = (0..40_000)
            .map(|i| format!("\"{}\"", if i % 2 == 0 { "handle" } else { "body5" }))
            .collect();
        let sidecar = format!(
            "name = \"m\"\nmesh = \"m.obj\"\nunits = \"m\"\nup = \"z\"\n\
             handle_groups = [{}]\n[[grip]]\npoints = [[0, 0, 0], [1, 0, 0]]\n",
            names.join(", ")
        );
        let path = dir.path().join("m.object.toml");
        std::fs::write(&path, sidecar).unwrap();
        let obj = quick("40k handle groups", || load_object(&path)).unwrap();
        let marked: Vec<usize> = (0..obj.handle.len()).filter(|&t| obj.handle[t]).collect();
        // Face 5 (group body5) and the two faces of group set {handle, body3}.
        assert_eq!(marked, [5, 40_000, 40_001]);
    }
}
