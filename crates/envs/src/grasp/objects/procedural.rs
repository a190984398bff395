//! Procedural objects with exactly known handles (docs/design.md §5, "procedural and real meshes"):
//! their handle triangles and grip axis come from the construction, not from labelling.

use std::f64::consts::TAU;

use nalgebra::{Point3, Vector3};
use rand::{Rng, RngExt};

use super::shapes::{Parts, check_counts, check_d_loop, check_lengths, d_loop};
use crate::error::EnvError;
use crate::grasp::mesh::{GraspObject, Mesh};

/// A mug: a cylindrical cup (outer radius, height, wall and bottom thickness) and a D-loop
/// handle, a tube of circular section swept along a planar centreline in the `xz` half-plane
/// `x > 0`: out from inside the wall at the top, round a corner, straight down (the grip), round
/// a corner, back into the wall. The body is a closed surface of revolution and the handle a
/// closed tube with end caps (two watertight components that overlap inside the wall, like the
/// real mugs of `data/objects/`). Metres, `+z` up, the cup's axis on the `z` axis, base at `z = 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct MugShape {
    /// Outer radius of the cup.
    pub radius: f64,
    /// Height of the cup.
    pub height: f64,
    /// Thickness of the wall and of the bottom.
    pub wall: f64,
    /// How far the handle's straight part (its centreline) stands out from the outer wall.
    pub reach: f64,
    /// Vertical distance between the centrelines of the handle's top and bottom arms.
    pub span: f64,
    /// Height of the handle's middle.
    pub handle_height: f64,
    /// Radius of the handle's tube.
    pub tube_radius: f64,
    /// Radius of the handle's two corners (on the centreline).
    pub corner_radius: f64,
    /// Segments around the cup's axis (at least 3).
    pub segments: usize,
    /// Segments around the handle's tube (at least 3).
    pub tube_segments: usize,
    /// Segments of each handle corner (at least 1).
    pub corner_segments: usize,
}

impl MugShape {
    /// A mug of random proportions, each parameter uniform in a range of real mugs: radius
    /// 35–50 mm, height 80–120 mm, wall 3–6 mm, reach 25–40 mm, span 50–70 % of the height
    /// centred at mid-height, tube radius 4–7 mm, corner radius 30–50 % of the smaller of reach
    /// and half span; 32 × 12 segments, 6 per corner.
    pub fn random<R: Rng + ?Sized>(rng: &mut R) -> MugShape {
        let radius: f64 = rng.random_range(0.035..0.05);
        let height: f64 = rng.random_range(0.08..0.12);
        let wall = rng.random_range(0.003..0.006);
        let reach: f64 = rng.random_range(0.025..0.04);
        let span = height * rng.random_range(0.5..0.7);
        let tube_radius = rng.random_range(0.004..0.007);
        let corner_radius = reach.min(span / 2.0) * rng.random_range(0.3..0.5);
        MugShape {
            radius,
            height,
            wall,
            reach,
            span,
            handle_height: height / 2.0,
            tube_radius,
            corner_radius,
            segments: 32,
            tube_segments: 12,
            corner_segments: 6,
        }
    }

    /// Checks the shape: finite positive sizes, a wall thinner than the radius and the height,
    /// a handle within the cup's height whose corners fit its arms (`2·corner < span`,
    /// `corner < reach`, `tube < corner`), a tube that clears the wall (`tube < reach`), and
    /// enough segments.
    fn check(&self) -> Result<(), EnvError> {
        let sizes = [
            ("radius", self.radius),
            ("height", self.height),
            ("wall", self.wall),
            ("reach", self.reach),
            ("span", self.span),
            ("handle_height", self.handle_height),
            ("tube_radius", self.tube_radius),
            ("corner_radius", self.corner_radius),
        ];
        check_cup(&sizes, self.radius, self.height, self.wall)?;
        check_d_loop(
            self.handle_height,
            self.span,
            self.reach,
            self.corner_radius,
            self.tube_radius,
            (0.0, self.height),
        )?;
        check_counts(&[
            ("segments", self.segments, 3),
            ("tube_segments", self.tube_segments, 3),
            ("corner_segments", self.corner_segments, 1),
        ])
    }

    /// The handle's centreline in the `xz` plane, from inside the wall (at mid-wall) round the
    /// loop back into the wall.
    fn centreline(&self) -> Vec<Point3<f64>> {
        let x0 = self.radius - self.wall / 2.0;
        let xo = self.radius + self.reach;
        let rc = self.corner_radius;
        let top = self.handle_height + self.span / 2.0;
        let bot = self.handle_height - self.span / 2.0;
        d_loop(x0, x0, xo, top, bot, rc, self.corner_segments)
    }

    /// The grip: the straight part of the handle's centreline, top to bottom.
    pub fn grip(&self) -> Vec<Point3<f64>> {
        let x = self.radius + self.reach;
        vec![
            Point3::new(
                x,
                0.0,
                self.handle_height + self.span / 2.0 - self.corner_radius,
            ),
            Point3::new(
                x,
                0.0,
                self.handle_height - self.span / 2.0 + self.corner_radius,
            ),
        ]
    }

    /// Builds the mesh: the cup's triangles first, then the handle's (flagged as handle), and
    /// the grip polyline. Errors: a shape that fails the checks of the field documentation.
    pub fn build(&self) -> Result<GraspObject, EnvError> {
        self.check()?;
        let mut parts = Parts::default();
        parts.body(
            &cup_profile(self.radius, self.height, self.wall),
            self.segments,
        );
        parts.tube(
            &self.centreline(),
            self.tube_radius,
            self.tube_segments,
            true,
        );
        parts.finish("procedural_mug", vec![self.grip()])
    }
}

/// A UV sphere of radius `radius` around `centre`: the surface of revolution of a semicircle
/// (`revolve`), with `rings ≥ 2` latitude bands (vertices at polar angles `πi/rings`) and
/// `segments ≥ 3` around the axis; closed, triangles oriented outwards. A test and bench shape
/// for the camera and the hand.
pub fn sphere_mesh(
    centre: Point3<f64>,
    radius: f64,
    rings: usize,
    segments: usize,
) -> Result<Mesh, EnvError> {
    if !(radius.is_finite() && radius > 0.0) {
        return Err(EnvError::param("radius", radius, "must be finite and > 0"));
    }
    if rings < 2 || segments < 3 {
        return Err(EnvError::param(
            "rings",
            format!("{rings} rings, {segments} segments"),
            "a sphere needs at least 2 rings and 3 segments",
        ));
    }
    // From the south pole to the north pole: counter-clockwise in the (r, z) half-plane.
    let profile: Vec<(f64, f64)> = (0..=rings)
        .map(|i| {
            let theta = std::f64::consts::PI * i as f64 / rings as f64;
            (radius * theta.sin(), -radius * theta.cos())
        })
        .collect();
    let (mut vertices, mut triangles) = (Vec::new(), Vec::new());
    revolve(&profile, segments, &mut vertices, &mut triangles);
    for v in &mut vertices {
        *v += centre.coords;
    }
    Mesh::new(vertices, triangles)
}

/// The closed surface swept by revolving the profile `(r, z)` about the `z` axis with `n`
/// segments (vertices at angles `2πi/n`). The profile runs counter-clockwise in the `(r, z)`
/// half-plane and starts and ends on the axis (`r = 0`): those two points become poles closed
/// by fans. Triangles are oriented outwards: along the profile direction `d` and the angular
/// direction `e_φ`, `e_φ × d` is the outward side of a counter-clockwise profile.
pub(super) fn revolve(
    profile: &[(f64, f64)],
    n: usize,
    vertices: &mut Vec<Point3<f64>>,
    triangles: &mut Vec<[u32; 3]>,
) {
    let m = profile.len();
    let base = vertices.len() as u32;
    let pole0 = base;
    vertices.push(Point3::new(0.0, 0.0, profile[0].1));
    for &(r, z) in &profile[1..m - 1] {
        for i in 0..n {
            let phi = TAU * i as f64 / n as f64;
            vertices.push(Point3::new(r * phi.cos(), r * phi.sin(), z));
        }
    }
    let pole1 = vertices.len() as u32;
    vertices.push(Point3::new(0.0, 0.0, profile[m - 1].1));
    let ring = |j: usize, i: usize| base + 1 + ((j - 1) * n + i % n) as u32;
    for i in 0..n {
        triangles.push([pole0, ring(1, i + 1), ring(1, i)]);
        for j in 1..m - 2 {
            let (a0, a1, b0, b1) = (
                ring(j, i),
                ring(j, i + 1),
                ring(j + 1, i),
                ring(j + 1, i + 1),
            );
            triangles.push([a0, a1, b1]);
            triangles.push([a0, b1, b0]);
        }
        triangles.push([ring(m - 2, i), ring(m - 2, i + 1), pole1]);
    }
}

/// A closed tube of radius `a` and `n`-gon section swept along a polyline `c` lying in a plane
/// `y = const`, with flat end caps. Interior sections lie in the bisecting (mitre) plane and are
/// stretched by `1/cos(θ/2)` in the path's plane, so that every straight piece is an exact
/// prism cut by the mitre planes; outward orientation as in [`revolve`], with `u × T` for the
/// radial `u` and the tangent `T`.
pub(super) fn sweep_tube(
    c: &[Point3<f64>],
    a: f64,
    n: usize,
    vertices: &mut Vec<Point3<f64>>,
    triangles: &mut Vec<[u32; 3]>,
) {
    let y = Vector3::y();
    let k = c.len();
    let base = vertices.len() as u32;
    for (j, p) in c.iter().enumerate() {
        let prev = (j > 0).then(|| (p - c[j - 1]).normalize());
        let next = (j + 1 < k).then(|| (c[j + 1] - p).normalize());
        let tangent = match (prev, next) {
            (Some(u), Some(v)) => (u + v).normalize(),
            (Some(u), None) | (None, Some(u)) => u,
            // A single point has no direction: callers pass at least two.
            (None, None) => Vector3::x(),
        };
        // cos(θ/2) between a piece and the mitre normal: the in-plane stretch of the section.
        let stretch = 1.0 / prev.or(next).map_or(1.0, |u| u.dot(&tangent));
        let normal = tangent.cross(&y);
        for i in 0..n {
            let psi = TAU * i as f64 / n as f64;
            vertices.push(p + a * (psi.cos() * stretch * normal + psi.sin() * y));
        }
    }
    let cap0 = vertices.len() as u32;
    vertices.push(c[0]);
    let cap1 = vertices.len() as u32;
    vertices.push(c[k - 1]);
    let ring = |j: usize, i: usize| base + (j * n + i % n) as u32;
    for i in 0..n {
        triangles.push([cap0, ring(0, i), ring(0, i + 1)]);
        for j in 0..k - 1 {
            let (a0, a1, b0, b1) = (
                ring(j, i),
                ring(j, i + 1),
                ring(j + 1, i),
                ring(j + 1, i + 1),
            );
            triangles.push([a0, b1, a1]);
            triangles.push([a0, b0, b1]);
        }
        triangles.push([cap1, ring(k - 1, i + 1), ring(k - 1, i)]);
    }
}

/// The closed cup of outer radius `r`, height `h` and wall (and bottom) thickness `t`, as a
/// counter-clockwise `(r, z)` profile for [`revolve`].
pub(super) fn cup_profile(r: f64, h: f64, t: f64) -> [(f64, f64); 6] {
    [
        (0.0, 0.0),
        (r, 0.0),
        (r, h),
        (r - t, h),
        (r - t, t),
        (0.0, t),
    ]
}

/// Checks that every named length is finite and positive, and that the wall is thinner than
/// the radius and the height.
pub(super) fn check_cup(
    sizes: &[(&'static str, f64)],
    r: f64,
    h: f64,
    t: f64,
) -> Result<(), EnvError> {
    check_lengths(sizes)?;
    if t >= r || t >= h {
        return Err(EnvError::param(
            "wall",
            t,
            "thinner than the radius and the height",
        ));
    }
    Ok(())
}

/// A pan: a shallow cylindrical cup and a long straight handle, a tube of circular section
/// along `+x` at height `handle_height`, from inside the wall (at mid-wall) to
/// `x = radius + handle_length`. Two watertight components, as for [`MugShape`]. Metres, `+z`
/// up, the pan's axis on the `z` axis, base at `z = 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct PanShape {
    /// Outer radius of the pan.
    pub radius: f64,
    /// Height of the pan's rim.
    pub height: f64,
    /// Thickness of the wall and of the bottom.
    pub wall: f64,
    /// Length of the handle outside the wall.
    pub handle_length: f64,
    /// Height of the handle's axis.
    pub handle_height: f64,
    /// Radius of the handle's tube.
    pub tube_radius: f64,
    /// Segments around the pan's axis (at least 3).
    pub segments: usize,
    /// Segments around the handle's tube (at least 3).
    pub tube_segments: usize,
}

impl PanShape {
    /// A pan of random proportions, each parameter uniform: radius 80–120 mm, height 30–50 mm,
    /// wall 3–5 mm, handle 120–200 mm long of radius 8–12 mm, its axis one tube radius below
    /// the rim; 48 × 12 segments.
    pub fn random<R: Rng + ?Sized>(rng: &mut R) -> PanShape {
        let height: f64 = rng.random_range(0.03..0.05);
        let tube_radius: f64 = rng.random_range(0.008..0.012);
        PanShape {
            radius: rng.random_range(0.08..0.12),
            height,
            wall: rng.random_range(0.003..0.005),
            handle_length: rng.random_range(0.12..0.2),
            handle_height: height - tube_radius,
            tube_radius,
            segments: 48,
            tube_segments: 12,
        }
    }

    /// The grip: the outer two thirds of the handle's axis (the inner third is too close to the
    /// wall for the fingers), from the wall outwards.
    pub fn grip(&self) -> Vec<Point3<f64>> {
        let x = |s: f64| self.radius + s * self.handle_length;
        vec![
            Point3::new(x(1.0 / 3.0), 0.0, self.handle_height),
            Point3::new(x(1.0), 0.0, self.handle_height),
        ]
    }

    /// Builds the mesh: the pan's triangles first, then the handle's (flagged as handle), and
    /// the grip polyline. Errors: a non-finite or non-positive length, a wall not thinner than
    /// the radius and the height, a tube not within the pan's height
    /// (`tube_radius ≤ handle_height ≤ height − tube_radius`) or wider than the wall's
    /// circumference allows (`tube_radius < radius / 2`), fewer than 3 segments.
    pub fn build(&self) -> Result<GraspObject, EnvError> {
        let (r, h, t) = (self.radius, self.height, self.wall);
        check_cup(
            &[
                ("radius", r),
                ("height", h),
                ("wall", t),
                ("handle_length", self.handle_length),
                ("handle_height", self.handle_height),
                ("tube_radius", self.tube_radius),
            ],
            r,
            h,
            t,
        )?;
        let a = self.tube_radius;
        if self.handle_height < a || self.handle_height > h - a || a >= r / 2.0 {
            return Err(EnvError::param(
                "tube_radius",
                a,
                "a handle tube within the pan's height and narrower than its radius",
            ));
        }
        check_counts(&[
            ("segments", self.segments, 3),
            ("tube_segments", self.tube_segments, 3),
        ])?;
        let mut parts = Parts::default();
        parts.body(&cup_profile(r, h, t), self.segments);
        let axis = [
            Point3::new(r - t / 2.0, 0.0, self.handle_height),
            Point3::new(r + self.handle_length, 0.0, self.handle_height),
        ];
        parts.tube(&axis, a, self.tube_segments, true);
        parts.finish("procedural_pan", vec![self.grip()])
    }
}

/// A handleless cup, a distractor: a closed cylindrical cup with no handle triangle and no
/// grip. Metres, `+z` up, axis on the `z` axis, base at `z = 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct CupShape {
    /// Outer radius.
    pub radius: f64,
    /// Height.
    pub height: f64,
    /// Thickness of the wall and of the bottom.
    pub wall: f64,
    /// Segments around the axis (at least 3).
    pub segments: usize,
}

impl CupShape {
    /// A cup of random proportions, each uniform: radius 30–50 mm, height 70–130 mm, wall
    /// 3–6 mm; 32 segments.
    pub fn random<R: Rng + ?Sized>(rng: &mut R) -> CupShape {
        CupShape {
            radius: rng.random_range(0.03..0.05),
            height: rng.random_range(0.07..0.13),
            wall: rng.random_range(0.003..0.006),
            segments: 32,
        }
    }

    /// Builds the mesh. Errors: a non-finite or non-positive length, a wall not thinner than
    /// the radius and the height, fewer than 3 segments.
    pub fn build(&self) -> Result<GraspObject, EnvError> {
        let (r, h, t) = (self.radius, self.height, self.wall);
        check_cup(&[("radius", r), ("height", h), ("wall", t)], r, h, t)?;
        check_counts(&[("segments", self.segments, 3)])?;
        let mut parts = Parts::default();
        parts.body(&cup_profile(r, h, t), self.segments);
        parts.finish("procedural_cup", Vec::new())
    }
}

/// A closed box, a handleless distractor: sides `size` (x, y, z), centred on the `z` axis,
/// base at `z = 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxShape {
    /// The side lengths along x, y and z.
    pub size: [f64; 3],
}

impl BoxShape {
    /// A box of random sides, each uniform in 40–120 mm.
    pub fn random<R: Rng + ?Sized>(rng: &mut R) -> BoxShape {
        BoxShape {
            size: [(); 3].map(|_| rng.random_range(0.04..0.12)),
        }
    }

    /// Builds the mesh: 8 corners, 12 outward triangles. Errors: a non-finite or non-positive
    /// side.
    pub fn build(&self) -> Result<GraspObject, EnvError> {
        let [sx, sy, sz] = self.size;
        check_lengths(&[("size.x", sx), ("size.y", sy), ("size.z", sz)])?;
        // Corner k has x from bit 0, y from bit 1, z from bit 2.
        let vertices = (0..8)
            .map(|k| {
                Point3::new(
                    if k & 1 == 0 { -sx / 2.0 } else { sx / 2.0 },
                    if k & 2 == 0 { -sy / 2.0 } else { sy / 2.0 },
                    if k & 4 == 0 { 0.0 } else { sz },
                )
            })
            .collect();
        // Each face as a quad counter-clockwise seen from outside, split along one diagonal.
        let quads: [[u32; 4]; 6] = [
            [0, 2, 3, 1], // z = 0 (outward −z)
            [4, 5, 7, 6], // z = sz
            [0, 1, 5, 4], // y = −sy/2
            [2, 6, 7, 3], // y = +sy/2
            [0, 4, 6, 2], // x = −sx/2
            [1, 3, 7, 5], // x = +sx/2
        ];
        let triangles = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        let mesh = Mesh::new(vertices, triangles)?;
        GraspObject::new("procedural_box", mesh, vec![false; 12], Vec::new())
    }
}
