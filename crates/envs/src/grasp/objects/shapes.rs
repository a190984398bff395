//! More procedural objects with exactly known handles (docs/design.md §5): a mug with a
//! ring handle, a pitcher, a kettle and a bucket with bail handles over the top, a teapot, and a
//! handleless bottle; and [`procedural_object`], the factory behind `procedural:<kind>:<seed>`.
//!
//! Every object is built like [`MugShape`](super::MugShape): bodies are closed surfaces of
//! revolution about the `z` axis (the private `revolve` of the mug, vertices at angles `2πi/n`,
//! so one meridian lies in the half-plane `y = 0, x > 0`), handles and spouts are closed tubes
//! with flat end caps swept along polylines in the plane `y = 0` (the mug's mitred
//! `sweep_tube`). Each part is a watertight, outward-oriented component; parts overlap where a
//! handle enters a body, as on the real mugs of `data/objects/`. Metres, `+z` up, base at
//! `z = 0`, the body's axis on `z`, side handles on the `+x` side, bails in the `xz` plane.
//!
//! Choices the paper and docs/design.md leave open:
//! - **Where tubes end.** A tube entering a walled (open) body ends at mid-wall, and enters it
//!   horizontally (mug arms, bucket ears) or, for the ring handle, at a slant small enough that
//!   its cap stays within the wall (`tube_radius · cos γ ≤ wall / 2`, with `γ` the angle of the
//!   ring's end from the inward horizontal). A tube entering a closed (solid) body ends inside it
//!   (teapot handle and spout arms start halfway to the axis, kettle bail legs two tube radii
//!   below the top), where no ray can see its cap.
//! - **Grips** are vertices of the tube's polygonal centreline, so they lie exactly on the axis
//!   of the meshed tube: the ring's centreline within 45° of its outermost point (where its
//!   tangent is within 45° of vertical), the D-loops' straight part, the middle third (by
//!   parameter angle, ±30° around the apex) of the bails' half-ellipses.
//! - **Bails** are half-ellipses on vertical legs, so that the legs and the arch meet with a
//!   common (vertical) tangent; the bucket's wire turns through 90° into its ears (a mitred
//!   bend, checked long enough on both sides not to fold).
//! - **The pitcher's lip** is a radial bump `lip · cos⁴(φ − π) · s²` of the body's vertices on
//!   the `−x` half (`|φ − π| < π/2`), with `s` rising linearly from 0 at `lip_depth` below the rim
//!   to 1 at the rim; outer and inner wall move together, so the wall keeps its thickness and the
//!   mesh its topology.
//! - **Ranges of `random`** are those of common kitchen objects, documented on each `random`.
//! - **Names**: `build` names an object `procedural_<kind>`; [`procedural_object`] names it
//!   `procedural_<kind>_<seed>` (dashes become underscores) so that reports tell seeds apart.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, FRAC_PI_6, PI, TAU};

use nalgebra::Point3;
use rand::rngs::ChaCha8Rng;
use rand::{Rng, RngExt, SeedableRng};

use super::procedural::{
    BoxShape, CupShape, MugShape, PanShape, check_cup, cup_profile, revolve, sweep_tube,
};
use crate::error::EnvError;
use crate::grasp::mesh::{GraspObject, Mesh};

/// The kinds [`procedural_object`] builds, as written in `procedural:<kind>:<seed>`.
pub const PROCEDURAL_KINDS: &[&str] = &[
    "mug", "ring-mug", "pitcher", "pan", "kettle", "bucket", "teapot", "cup", "bottle", "box",
];

/// The procedural object `kind` (one of [`PROCEDURAL_KINDS`]) with random parameters drawn by
/// its shape's `random` from `ChaCha8Rng::seed_from_u64(seed)`: "mug" ([`MugShape`]),
/// "ring-mug" ([`RingMugShape`]), "pitcher" ([`PitcherShape`]), "pan" ([`PanShape`]),
/// "kettle" ([`KettleShape`]), "bucket" ([`BucketShape`]), "teapot" ([`TeapotShape`]), "cup"
/// ([`CupShape`]), "bottle" ([`BottleShape`]), "box" ([`BoxShape`]). The object is named
/// `procedural_<kind>_<seed>` with dashes as underscores. Errors: an unknown kind (the error
/// lists the known ones).
pub fn procedural_object(kind: &str, seed: u64) -> Result<GraspObject, EnvError> {
    let rng = &mut ChaCha8Rng::seed_from_u64(seed);
    let mut object = match kind {
        "mug" => MugShape::random(rng).build(),
        "ring-mug" => RingMugShape::random(rng).build(),
        "pitcher" => PitcherShape::random(rng).build(),
        "pan" => PanShape::random(rng).build(),
        "kettle" => KettleShape::random(rng).build(),
        "bucket" => BucketShape::random(rng).build(),
        "teapot" => TeapotShape::random(rng).build(),
        "cup" => CupShape::random(rng).build(),
        "bottle" => BottleShape::random(rng).build(),
        "box" => BoxShape::random(rng).build(),
        _ => {
            return Err(EnvError::param(
                "kind",
                kind,
                format!(
                    "a procedural object kind: one of {}",
                    PROCEDURAL_KINDS.join(", ")
                ),
            ));
        }
    }?;
    object.name = format!("procedural_{}_{seed}", kind.replace('-', "_"));
    Ok(object)
}

/// Vertices, triangles and handle flags gathered part by part.
#[derive(Default)]
pub(super) struct Parts {
    vertices: Vec<Point3<f64>>,
    triangles: Vec<[u32; 3]>,
    handle: Vec<bool>,
}

impl Parts {
    /// Adds the surface of revolution of `profile` (see `revolve`) as a body part.
    pub(super) fn body(&mut self, profile: &[(f64, f64)], segments: usize) {
        revolve(profile, segments, &mut self.vertices, &mut self.triangles);
        self.handle.resize(self.triangles.len(), false);
    }

    /// Adds a closed tube along `centreline` (in the plane `y = 0`, see `sweep_tube`).
    pub(super) fn tube(
        &mut self,
        centreline: &[Point3<f64>],
        radius: f64,
        segments: usize,
        handle: bool,
    ) {
        sweep_tube(
            centreline,
            radius,
            segments,
            &mut self.vertices,
            &mut self.triangles,
        );
        self.handle.resize(self.triangles.len(), handle);
    }

    /// The object: its mesh, the parts' handle flags and the grip polylines.
    pub(super) fn finish(
        self,
        name: &str,
        grip: Vec<Vec<Point3<f64>>>,
    ) -> Result<GraspObject, EnvError> {
        let mesh = Mesh::new(self.vertices, self.triangles)?;
        GraspObject::new(name, mesh, self.handle, grip)
    }
}

/// Checks that every named length is finite and positive.
pub(super) fn check_lengths(sizes: &[(&'static str, f64)]) -> Result<(), EnvError> {
    for &(name, v) in sizes {
        if !(v.is_finite() && v > 0.0) {
            return Err(EnvError::param(name, v, "a finite positive length"));
        }
    }
    Ok(())
}

/// Checks that every named length is finite and not negative.
fn check_non_negative(sizes: &[(&'static str, f64)]) -> Result<(), EnvError> {
    for &(name, v) in sizes {
        if !(v.is_finite() && v >= 0.0) {
            return Err(EnvError::param(name, v, "a finite length ≥ 0"));
        }
    }
    Ok(())
}

/// Checks that every named count reaches its minimum.
pub(super) fn check_counts(counts: &[(&'static str, usize, usize)]) -> Result<(), EnvError> {
    for &(name, v, min) in counts {
        if v < min {
            return Err(EnvError::param(name, v, format!("at least {min} segments")));
        }
    }
    Ok(())
}

/// Checks an angle (radians) strictly between `lo` and `hi`.
fn check_angle(name: &'static str, v: f64, lo: f64, hi: f64) -> Result<(), EnvError> {
    if !(v > lo && v < hi) {
        return Err(EnvError::param(
            name,
            v,
            format!("an angle strictly between {lo:.4} and {hi:.4} rad"),
        ));
    }
    Ok(())
}

/// An error unless `ok`.
fn require(ok: bool, name: &'static str, value: f64, reason: &str) -> Result<(), EnvError> {
    if ok {
        Ok(())
    } else {
        Err(EnvError::param(name, value, reason))
    }
}

/// The distance from the axis, at angle `phi`, of the `n`-gon of circumradius 1 with vertices
/// at angles `2πi/n` (what `revolve` makes of a circle): `cos(π/n) / cos(φ' − π/n)` with
/// `φ' = φ mod 2π/n`.
fn polygon_radius(n: usize, phi: f64) -> f64 {
    let step = TAU / n as f64;
    let local = phi.rem_euclid(step);
    (PI / n as f64).cos() / (local - step / 2.0).cos()
}

/// The centreline of a D-loop handle in the plane `y = 0` (the mug's, the pitcher's and the
/// teapot's): from
/// `(x_top, top)` out along the top arm, round a quarter-circle corner of radius `rc` (`m`
/// segments), straight down at `x = x_grip` (the grip, from `top − rc` to `bot + rc`), round
/// the bottom corner, and back along the bottom arm to `(x_bot, bot)`.
pub(super) fn d_loop(
    x_top: f64,
    x_bot: f64,
    x_grip: f64,
    top: f64,
    bot: f64,
    rc: f64,
    m: usize,
) -> Vec<Point3<f64>> {
    let mut c = Vec::with_capacity(2 * m + 4);
    c.push(Point3::new(x_top, 0.0, top));
    for j in 0..=m {
        let a = FRAC_PI_2 * (1.0 - j as f64 / m as f64);
        c.push(Point3::new(
            x_grip - rc + rc * a.cos(),
            0.0,
            top - rc + rc * a.sin(),
        ));
    }
    for j in 0..=m {
        let a = -FRAC_PI_2 * (j as f64 / m as f64);
        c.push(Point3::new(
            x_grip - rc + rc * a.cos(),
            0.0,
            bot + rc + rc * a.sin(),
        ));
    }
    c.push(Point3::new(x_bot, 0.0, bot));
    c
}

/// Checks a D-loop: within `[lo, hi]` in height with its tube, corners that fit its arms
/// (`2·corner < span`, `corner < reach`), a tube that does not fold (`tube < corner`).
pub(super) fn check_d_loop(
    handle_height: f64,
    span: f64,
    reach: f64,
    corner: f64,
    tube: f64,
    (lo, hi): (f64, f64),
) -> Result<(), EnvError> {
    require(
        handle_height - span / 2.0 - tube >= lo && handle_height + span / 2.0 + tube <= hi,
        "span",
        span,
        "a handle (with its tube) within the body's height",
    )?;
    require(
        2.0 * corner < span && corner < reach,
        "corner_radius",
        corner,
        "less than half the span and less than the reach",
    )?;
    require(
        tube < corner,
        "tube_radius",
        tube,
        "less than the corner radius (the tube must not fold on itself)",
    )
}

/// The half-ellipse `(w cos ψ, z_s + rise sin ψ)`, `ψ = πk/n` for `k = 0..=n`, in the plane
/// `y = 0`, from `+x` over the top to `−x`; and its grip, the vertices with `|ψ − π/2| ≤ π/6`.
fn arch(w: f64, z_s: f64, rise: f64, n: usize) -> (Vec<Point3<f64>>, Vec<Point3<f64>>) {
    let pts: Vec<(f64, Point3<f64>)> = (0..=n)
        .map(|k| {
            let psi = PI * k as f64 / n as f64;
            (psi, Point3::new(w * psi.cos(), 0.0, z_s + rise * psi.sin()))
        })
        .collect();
    let grip = pts
        .iter()
        .filter(|(psi, _)| (psi - FRAC_PI_2).abs() <= FRAC_PI_6 + 1e-12)
        .map(|&(_, p)| p)
        .collect();
    (pts.into_iter().map(|(_, p)| p).collect(), grip)
}

/// A mug with a ring handle: a cylindrical cup (as [`MugShape`]'s) and a handle that is most
/// of a circle, a tube of circular section whose centreline is a circular arc in the plane
/// `y = 0` centred `centre_offset` beyond the outer wall at `handle_height`; the arc's two ends
/// lie at mid-wall, at angles `±γ` from the inward horizontal with
/// `cos γ = (centre_offset + wall/2) / ring_radius`, and the arc runs the long way round
/// (`2π − 2γ`) outside the cup.
#[derive(Debug, Clone, PartialEq)]
pub struct RingMugShape {
    /// Outer radius of the cup.
    pub radius: f64,
    /// Height of the cup.
    pub height: f64,
    /// Thickness of the wall and of the bottom.
    pub wall: f64,
    /// Radius of the ring's centreline.
    pub ring_radius: f64,
    /// How far the ring's centre stands out from the outer wall (≥ 0).
    pub centre_offset: f64,
    /// Height of the ring's centre.
    pub handle_height: f64,
    /// Radius of the ring's tube.
    pub tube_radius: f64,
    /// Segments around the cup's axis (at least 3).
    pub segments: usize,
    /// Segments around the tube (at least 3).
    pub tube_segments: usize,
    /// Segments along the ring's arc (at least 8).
    pub ring_segments: usize,
}

impl RingMugShape {
    /// A ring mug of random proportions, each uniform: radius 35–50 mm, height 75–110 mm, wall
    /// 3–5 mm, ring radius 14–20 mm, tube radius 3.5–5.5 mm, centre offset from 0 up to the
    /// largest that keeps the tube's ends in the wall (`ring_radius·wall/(2·tube_radius) −
    /// wall/2`), the ring centred at mid-height; 32 × 10 segments, 24 along the ring.
    pub fn random<R: Rng + ?Sized>(rng: &mut R) -> RingMugShape {
        let radius = rng.random_range(0.035..0.05);
        let height: f64 = rng.random_range(0.075..0.11);
        let wall: f64 = rng.random_range(0.003..0.005);
        let ring_radius: f64 = rng.random_range(0.014..0.02);
        let tube_radius = rng.random_range(0.0035..0.0055);
        let max_offset = ring_radius * wall / (2.0 * tube_radius) - wall / 2.0;
        RingMugShape {
            radius,
            height,
            wall,
            ring_radius,
            centre_offset: max_offset * rng.random_range(0.0..1.0),
            handle_height: height / 2.0,
            tube_radius,
            segments: 32,
            tube_segments: 10,
            ring_segments: 24,
        }
    }

    /// `cos γ` of the ring's ends.
    fn cos_end(&self) -> f64 {
        (self.centre_offset + self.wall / 2.0) / self.ring_radius
    }

    /// The ring's centreline, from its upper end over the top and the outside to its lower
    /// end, with the grip: the vertices within 45° of the outermost point.
    fn centreline(&self) -> (Vec<Point3<f64>>, Vec<Point3<f64>>) {
        let xc = self.radius + self.centre_offset;
        let rho = self.ring_radius;
        let start = PI - self.cos_end().acos();
        let n = self.ring_segments;
        let mut line = Vec::with_capacity(n + 1);
        let mut grip = Vec::new();
        for k in 0..=n {
            // Standard angle from +x, from π − γ down to −(π − γ).
            let theta = start - 2.0 * start * k as f64 / n as f64;
            let p = Point3::new(
                xc + rho * theta.cos(),
                0.0,
                self.handle_height + rho * theta.sin(),
            );
            line.push(p);
            if theta.abs() <= FRAC_PI_4 + 1e-12 {
                grip.push(p);
            }
        }
        (line, grip)
    }

    /// The grip: the ring's centreline within 45° of its outermost point, top to bottom.
    pub fn grip(&self) -> Vec<Point3<f64>> {
        self.centreline().1
    }

    /// Builds the mesh: the cup's triangles, then the ring's (flagged as handle), and the grip.
    /// Errors: a non-finite or non-positive length (a negative centre offset), a wall not
    /// thinner than the radius and the height, a ring whose ends are not at mid-wall
    /// (`centre_offset + wall/2 < ring_radius`), whose tube's ends leave the wall
    /// (`tube_radius · cos γ ≤ wall/2`) or that folds (`tube_radius < ring_radius`), a ring
    /// (with its tube) not within the cup's height, too few segments.
    pub fn build(&self) -> Result<GraspObject, EnvError> {
        let (r, h, t) = (self.radius, self.height, self.wall);
        check_cup(
            &[
                ("radius", r),
                ("height", h),
                ("wall", t),
                ("ring_radius", self.ring_radius),
                ("handle_height", self.handle_height),
                ("tube_radius", self.tube_radius),
            ],
            r,
            h,
            t,
        )?;
        check_non_negative(&[("centre_offset", self.centre_offset)])?;
        let (rho, a) = (self.ring_radius, self.tube_radius);
        require(
            self.cos_end() < 1.0,
            "centre_offset",
            self.centre_offset,
            "less than ring_radius − wall/2 (the ring's ends at mid-wall)",
        )?;
        require(
            a * self.cos_end() <= t / 2.0,
            "tube_radius",
            a,
            "small enough for the tube's ends to stay within the wall \
             (tube_radius·(centre_offset + wall/2) ≤ ring_radius·wall/2)",
        )?;
        require(
            a < rho,
            "tube_radius",
            a,
            "less than the ring radius (the tube must not fold on itself)",
        )?;
        require(
            self.handle_height - rho - a >= 0.0 && self.handle_height + rho + a <= h,
            "ring_radius",
            rho,
            "a ring (with its tube) within the cup's height",
        )?;
        check_counts(&[
            ("segments", self.segments, 3),
            ("tube_segments", self.tube_segments, 3),
            ("ring_segments", self.ring_segments, 8),
        ])?;
        let mut parts = Parts::default();
        parts.body(&cup_profile(r, h, t), self.segments);
        let (line, grip) = self.centreline();
        parts.tube(&line, a, self.tube_segments, true);
        parts.finish("procedural_ring_mug", vec![grip])
    }
}

/// A pitcher: a tall walled (open) body of revolution, tapered from `radius_bottom` to
/// `radius_top` and bellied by `belly` (outer radius `r(z) = r_b + (r_t − r_b)·u + 4·belly·u(1 − u)`
/// with `u = z/height`, sampled at `rings + 1` levels; the inner wall `wall` inside it), an
/// optional lip bump on the `−x` side of the rim (see the module documentation), and a large
/// D-loop handle on `+x` as [`MugShape`]'s, its arms from mid-wall, its straight part `reach`
/// beyond the widest outer wall over the handle's height.
#[derive(Debug, Clone, PartialEq)]
pub struct PitcherShape {
    /// Outer radius at the base.
    pub radius_bottom: f64,
    /// Outer radius at the rim.
    pub radius_top: f64,
    /// Extra outer radius at mid-height (negative: waisted).
    pub belly: f64,
    /// Height.
    pub height: f64,
    /// Horizontal thickness of the wall, and of the bottom.
    pub wall: f64,
    /// How far the lip stands out at the rim (0: no lip).
    pub lip: f64,
    /// How far below the rim the lip starts.
    pub lip_depth: f64,
    /// How far the handle's straight part (its centreline) stands out from the widest wall.
    pub reach: f64,
    /// Vertical distance between the centrelines of the handle's arms.
    pub span: f64,
    /// Height of the handle's middle.
    pub handle_height: f64,
    /// Radius of the handle's tube.
    pub tube_radius: f64,
    /// Radius of the handle's corners (on the centreline).
    pub corner_radius: f64,
    /// Segments around the axis (at least 3).
    pub segments: usize,
    /// Levels along the height (at least 2).
    pub rings: usize,
    /// Segments around the handle's tube (at least 3).
    pub tube_segments: usize,
    /// Segments of each handle corner (at least 1).
    pub corner_segments: usize,
}

impl PitcherShape {
    /// A pitcher of random proportions, each uniform: height 180–250 mm, bottom radius
    /// 45–65 mm, top radius 80–100 % of it, belly 0–10 mm, wall 3–5 mm, a lip of 8–15 mm
    /// (with probability 3/4, else none) starting 20–40 mm below the rim, reach 30–45 mm, span
    /// 50–65 % of the height, the handle's middle at 50–60 % of the height, tube radius
    /// 6–9 mm, corner radius 30–50 % of the smaller of reach and half span; 40 segments, 16
    /// levels, 12 around the tube, 6 per corner.
    pub fn random<R: Rng + ?Sized>(rng: &mut R) -> PitcherShape {
        let height: f64 = rng.random_range(0.18..0.25);
        let radius_bottom: f64 = rng.random_range(0.045..0.065);
        let radius_top = radius_bottom * rng.random_range(0.8..1.0);
        let belly = rng.random_range(0.0..0.01);
        let wall = rng.random_range(0.003..0.005);
        let lip = if rng.random_bool(0.75) {
            rng.random_range(0.008..0.015)
        } else {
            0.0
        };
        let lip_depth = rng.random_range(0.02..0.04);
        let reach: f64 = rng.random_range(0.03..0.045);
        let span = height * rng.random_range(0.5..0.65);
        let handle_height = height * rng.random_range(0.5..0.6);
        let tube_radius = rng.random_range(0.006..0.009);
        let corner_radius = reach.min(span / 2.0) * rng.random_range(0.3..0.5);
        PitcherShape {
            radius_bottom,
            radius_top,
            belly,
            height,
            wall,
            lip,
            lip_depth,
            reach,
            span,
            handle_height,
            tube_radius,
            corner_radius,
            segments: 40,
            rings: 16,
            tube_segments: 12,
            corner_segments: 6,
        }
    }

    /// The outer radius of the smooth profile at height `z`.
    fn outer(&self, z: f64) -> f64 {
        let u = z / self.height;
        self.radius_bottom
            + (self.radius_top - self.radius_bottom) * u
            + 4.0 * self.belly * u * (1.0 - u)
    }

    /// The sampled levels `z_i = height·i/rings`.
    fn levels(&self) -> impl Iterator<Item = f64> + '_ {
        (0..=self.rings).map(|i| self.height * i as f64 / self.rings as f64)
    }

    /// The meshed outer radius at height `z` (piecewise linear between levels) on the meridian
    /// `y = 0, x > 0`.
    fn outer_mesh(&self, z: f64) -> f64 {
        let dz = self.height / self.rings as f64;
        let i = ((z / dz).floor() as usize).min(self.rings - 1);
        let (z0, z1) = (dz * i as f64, dz * (i + 1) as f64);
        let s = (z - z0) / (z1 - z0);
        (1.0 - s) * self.outer(z0) + s * self.outer(z1)
    }

    /// The handle's straight part: `x`, top and bottom of the D-loop.
    fn loop_frame(&self) -> (f64, f64, f64) {
        let top = self.handle_height + self.span / 2.0;
        let bot = self.handle_height - self.span / 2.0;
        let a = self.tube_radius;
        // The widest meshed outer wall over the handle's height: at the levels in range and at
        // its two ends (the mesh is linear in between).
        let widest = self
            .levels()
            .filter(|&z| z > bot - a && z < top + a)
            .chain([bot - a, top + a])
            .map(|z| self.outer_mesh(z))
            .fold(f64::NEG_INFINITY, f64::max);
        (widest + self.reach, top, bot)
    }

    /// The grip: the straight part of the handle's centreline, top to bottom.
    pub fn grip(&self) -> Vec<Point3<f64>> {
        let (x, top, bot) = self.loop_frame();
        let rc = self.corner_radius;
        vec![Point3::new(x, 0.0, top - rc), Point3::new(x, 0.0, bot + rc)]
    }

    /// Builds the mesh: the body's triangles, then the handle's (flagged as handle), and the
    /// grip. Errors: a non-finite or non-positive length (a negative lip), a non-finite belly,
    /// a wall not thinner than the height or not leaving a positive inner radius at every
    /// level, a lip starting below the inner bottom (`lip_depth < height − wall`), a handle as
    /// for [`MugShape`] (within the height with its tube, `2·corner < span`, `corner < reach`,
    /// `tube < corner`), too few segments.
    pub fn build(&self) -> Result<GraspObject, EnvError> {
        check_lengths(&[
            ("radius_bottom", self.radius_bottom),
            ("radius_top", self.radius_top),
            ("height", self.height),
            ("wall", self.wall),
            ("lip_depth", self.lip_depth),
            ("reach", self.reach),
            ("span", self.span),
            ("handle_height", self.handle_height),
            ("tube_radius", self.tube_radius),
            ("corner_radius", self.corner_radius),
        ])?;
        check_non_negative(&[("lip", self.lip)])?;
        require(self.belly.is_finite(), "belly", self.belly, "finite")?;
        check_counts(&[
            ("segments", self.segments, 3),
            ("rings", self.rings, 2),
            ("tube_segments", self.tube_segments, 3),
            ("corner_segments", self.corner_segments, 1),
        ])?;
        let (h, t) = (self.height, self.wall);
        require(t < h, "wall", t, "thinner than the height")?;
        let thinnest = self
            .levels()
            .chain([t])
            .map(|z| self.outer(z))
            .fold(f64::INFINITY, f64::min);
        require(
            t < thinnest,
            "wall",
            t,
            "thinner than the outer radius at every level",
        )?;
        require(
            self.lip_depth < h - t,
            "lip_depth",
            self.lip_depth,
            "less than height − wall (the lip above the inner bottom)",
        )?;
        check_d_loop(
            self.handle_height,
            self.span,
            self.reach,
            self.corner_radius,
            self.tube_radius,
            (0.0, h),
        )?;

        // Counter-clockwise (r, z) profile: bottom, outer wall up, rim, inner wall down.
        let mut profile = vec![(0.0, 0.0)];
        profile.extend(self.levels().map(|z| (self.outer(z), z)));
        let inner: Vec<f64> = self.levels().filter(|&z| z > t).collect();
        profile.extend(inner.iter().rev().map(|&z| (self.outer(z) - t, z)));
        profile.push((self.outer(t) - t, t));
        profile.push((0.0, t));
        let mut parts = Parts::default();
        parts.body(&profile, self.segments);
        if self.lip > 0.0 {
            let z0 = h - self.lip_depth;
            for v in &mut parts.vertices {
                let phi = v.y.atan2(v.x).rem_euclid(TAU);
                let c = (phi - PI).cos();
                if v.z > z0 && c > 0.0 {
                    let s = (v.z - z0) / self.lip_depth;
                    let bump = self.lip * c.powi(4) * s * s;
                    v.x += bump * phi.cos();
                    v.y += bump * phi.sin();
                }
            }
        }
        let (x, top, bot) = self.loop_frame();
        let mid = |z: f64| self.outer_mesh(z) - t / 2.0;
        let line = d_loop(
            mid(top),
            mid(bot),
            x,
            top,
            bot,
            self.corner_radius,
            self.corner_segments,
        );
        parts.tube(&line, self.tube_radius, self.tube_segments, true);
        parts.finish("procedural_pitcher", vec![self.grip()])
    }
}

/// A kettle: a closed bellied body of revolution (outer radius `radius_base` at the base,
/// `radius` at `belly_height`, `radius_top` at the flat top `z = height`, quadratic in `z` on
/// either side of the belly with zero slope there, sampled at `rings + 1` levels) and a bail
/// handle over the top in the plane `y = 0`: two vertical legs at `x = ±bail_width` from two
/// tube radii below the top to `leg` above it, joined by a half-ellipse of half-width
/// `bail_width` and height `rise`.
#[derive(Debug, Clone, PartialEq)]
pub struct KettleShape {
    /// Outer radius at the base.
    pub radius_base: f64,
    /// Outer radius at the belly (the widest).
    pub radius: f64,
    /// Height of the belly.
    pub belly_height: f64,
    /// Radius of the flat top.
    pub radius_top: f64,
    /// Height of the body.
    pub height: f64,
    /// Half the distance between the bail's legs (their centrelines).
    pub bail_width: f64,
    /// Height of the legs above the top (≥ 0).
    pub leg: f64,
    /// Height of the arch above the legs.
    pub rise: f64,
    /// Radius of the bail's tube.
    pub tube_radius: f64,
    /// Segments around the axis (at least 3).
    pub segments: usize,
    /// Levels along the height (at least 2).
    pub rings: usize,
    /// Segments around the tube (at least 3).
    pub tube_segments: usize,
    /// Segments along the arch (at least 6).
    pub bail_segments: usize,
}

impl KettleShape {
    /// A kettle of random proportions, each uniform: height 120–170 mm, belly radius 70–90 mm,
    /// base radius 75–90 % and top radius 45–60 % of it, belly at 30–45 % of the height, tube
    /// radius 4–6 mm, legs 2–6 mm plus a tube radius inside the top's edge and 10–25 mm high,
    /// rise 80–130 % of the bail's half-width; 40 segments, 16 levels, 10 around the tube, 16
    /// along the arch.
    pub fn random<R: Rng + ?Sized>(rng: &mut R) -> KettleShape {
        let height: f64 = rng.random_range(0.12..0.17);
        let radius: f64 = rng.random_range(0.07..0.09);
        let radius_base = radius * rng.random_range(0.75..0.9);
        let radius_top = radius * rng.random_range(0.45..0.6);
        let belly_height = height * rng.random_range(0.3..0.45);
        let tube_radius: f64 = rng.random_range(0.004..0.006);
        let bail_width = radius_top - tube_radius - rng.random_range(0.002..0.006);
        KettleShape {
            radius_base,
            radius,
            belly_height,
            radius_top,
            height,
            bail_width,
            leg: rng.random_range(0.01..0.025),
            rise: bail_width * rng.random_range(0.8..1.3),
            tube_radius,
            segments: 40,
            rings: 16,
            tube_segments: 10,
            bail_segments: 16,
        }
    }

    /// The outer radius at height `z`.
    fn outer(&self, z: f64) -> f64 {
        let (zm, rm) = (self.belly_height, self.radius);
        if z <= zm {
            rm - (rm - self.radius_base) * ((zm - z) / zm).powi(2)
        } else {
            rm - (rm - self.radius_top) * ((z - zm) / (self.height - zm)).powi(2)
        }
    }

    /// The bail's centreline and grip.
    fn bail(&self) -> (Vec<Point3<f64>>, Vec<Point3<f64>>) {
        let w = self.bail_width;
        let foot = self.height - 2.0 * self.tube_radius;
        let (arch, grip) = arch(w, self.height + self.leg, self.rise, self.bail_segments);
        let mut line = Vec::with_capacity(arch.len() + 2);
        line.push(Point3::new(w, 0.0, foot));
        line.extend(arch);
        line.push(Point3::new(-w, 0.0, foot));
        (line, grip)
    }

    /// The grip: the top third of the arch (±30° of parameter angle about its apex), `+x` to
    /// `−x`.
    pub fn grip(&self) -> Vec<Point3<f64>> {
        self.bail().1
    }

    /// Builds the mesh: the body's triangles, then the bail's (flagged as handle), and the
    /// grip. Errors: a non-finite or non-positive length (a negative leg), a belly that is not
    /// the widest (`radius_base`, `radius_top ≤ radius`) or not within the height, legs that do
    /// not fit the top (`tube_radius < bail_width`, `bail_width + tube_radius ≤ radius_top`)
    /// or reach below the belly (`2·tube_radius < height − belly_height`), too few segments.
    pub fn build(&self) -> Result<GraspObject, EnvError> {
        check_lengths(&[
            ("radius_base", self.radius_base),
            ("radius", self.radius),
            ("belly_height", self.belly_height),
            ("radius_top", self.radius_top),
            ("height", self.height),
            ("bail_width", self.bail_width),
            ("rise", self.rise),
            ("tube_radius", self.tube_radius),
        ])?;
        check_non_negative(&[("leg", self.leg)])?;
        check_counts(&[
            ("segments", self.segments, 3),
            ("rings", self.rings, 2),
            ("tube_segments", self.tube_segments, 3),
            ("bail_segments", self.bail_segments, 6),
        ])?;
        let (a, w) = (self.tube_radius, self.bail_width);
        require(
            self.radius_base <= self.radius && self.radius_top <= self.radius,
            "radius",
            self.radius,
            "the widest radius (at least radius_base and radius_top)",
        )?;
        require(
            self.belly_height < self.height,
            "belly_height",
            self.belly_height,
            "below the top",
        )?;
        require(
            a < w && w + a <= self.radius_top,
            "bail_width",
            w,
            "legs (with their tube) within the top and apart (tube_radius < bail_width ≤ \
             radius_top − tube_radius)",
        )?;
        require(
            2.0 * a < self.height - self.belly_height,
            "tube_radius",
            a,
            "less than half the shoulder's height (the legs end above the belly)",
        )?;
        let mut profile = vec![(0.0, 0.0)];
        profile.extend((0..=self.rings).map(|i| {
            let z = self.height * i as f64 / self.rings as f64;
            (self.outer(z), z)
        }));
        profile.push((0.0, self.height));
        let mut parts = Parts::default();
        parts.body(&profile, self.segments);
        let (line, grip) = self.bail();
        parts.tube(&line, a, self.tube_segments, true);
        parts.finish("procedural_kettle", vec![grip])
    }
}

/// A bucket: a walled (open) tapered body (outer radius linear from `radius_bottom` at the base
/// to `radius_top` at the rim, wall of horizontal thickness `wall`) and a wire bail: from
/// mid-wall at the ear `ear_drop` below the rim straight out to `ear_gap` beyond the outer
/// wall, a 90° bend up a vertical leg to `leg` above the rim, a half-ellipse over the top of
/// half-width `radius(ear) + ear_gap` and height `rise`, and down the other side into the
/// opposite ear; all in the plane `y = 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct BucketShape {
    /// Outer radius at the base.
    pub radius_bottom: f64,
    /// Outer radius at the rim.
    pub radius_top: f64,
    /// Height.
    pub height: f64,
    /// Horizontal thickness of the wall, and of the bottom.
    pub wall: f64,
    /// How far below the rim the ears are.
    pub ear_drop: f64,
    /// How far the wire stands out from the outer wall at the ears.
    pub ear_gap: f64,
    /// Height of the legs above the rim (≥ 0).
    pub leg: f64,
    /// Height of the arch above the legs.
    pub rise: f64,
    /// Radius of the wire.
    pub wire_radius: f64,
    /// Segments around the axis (at least 3).
    pub segments: usize,
    /// Segments around the wire (at least 3).
    pub tube_segments: usize,
    /// Segments along the arch (at least 6).
    pub bail_segments: usize,
}

impl BucketShape {
    /// A bucket of random proportions, each uniform: top radius 110–150 mm, bottom radius
    /// 75–90 % of it, height 180–280 mm, wall 1.5–3 mm, wire radius 2–3 mm, ears 15–30 mm
    /// below the rim, the wire 3–8 mm beyond what clears the rim
    /// (`ear_gap = radius_top − radius(ear) + wire_radius + 3..8 mm`), legs 10–30 mm above the
    /// rim, rise 60–100 % of the bail's half-width; 48 segments, 8 around the wire, 24 along
    /// the arch.
    pub fn random<R: Rng + ?Sized>(rng: &mut R) -> BucketShape {
        let radius_top: f64 = rng.random_range(0.11..0.15);
        let radius_bottom = radius_top * rng.random_range(0.75..0.9);
        let height: f64 = rng.random_range(0.18..0.28);
        let wall = rng.random_range(0.0015..0.003);
        let wire_radius: f64 = rng.random_range(0.002..0.003);
        let ear_drop: f64 = rng.random_range(0.015..0.03);
        let at_ear = radius_bottom + (radius_top - radius_bottom) * (height - ear_drop) / height;
        let ear_gap = radius_top - at_ear + wire_radius + rng.random_range(0.003..0.008);
        BucketShape {
            radius_bottom,
            radius_top,
            height,
            wall,
            ear_drop,
            ear_gap,
            leg: rng.random_range(0.01..0.03),
            rise: (at_ear + ear_gap) * rng.random_range(0.6..1.0),
            wire_radius,
            segments: 48,
            tube_segments: 8,
            bail_segments: 24,
        }
    }

    /// The outer radius of the profile at height `z`.
    fn outer(&self, z: f64) -> f64 {
        self.radius_bottom + (self.radius_top - self.radius_bottom) * z / self.height
    }

    /// The bail's centreline and grip.
    fn bail(&self) -> (Vec<Point3<f64>>, Vec<Point3<f64>>) {
        let z_ear = self.height - self.ear_drop;
        let r_ear = self.outer(z_ear);
        let x_out = r_ear + self.ear_gap;
        // Mid-wall on the meshed polygon at φ = 0 and φ = π.
        let mid = r_ear - self.wall / 2.0;
        let (x_plus, x_minus) = (mid, -mid * polygon_radius(self.segments, PI));
        let (arch, grip) = arch(x_out, self.height + self.leg, self.rise, self.bail_segments);
        let mut line = Vec::with_capacity(arch.len() + 4);
        line.push(Point3::new(x_plus, 0.0, z_ear));
        line.push(Point3::new(x_out, 0.0, z_ear));
        line.extend(arch);
        line.push(Point3::new(-x_out, 0.0, z_ear));
        line.push(Point3::new(x_minus, 0.0, z_ear));
        (line, grip)
    }

    /// The grip: the top third of the bail's arch (±30° of parameter angle about its apex),
    /// `+x` to `−x`.
    pub fn grip(&self) -> Vec<Point3<f64>> {
        self.bail().1
    }

    /// Builds the mesh: the bucket's triangles, then the bail's (flagged as handle), and the
    /// grip. Errors: a non-finite or non-positive length (a negative leg), a wall not thinner
    /// than both radii and the height, ears not between the bottom and the rim with the wire
    /// (`wire_radius < ear_drop < height − wall − wire_radius`), an ear stub too short for its
    /// 90° bend (`wall/2 + ear_gap > wire_radius`), legs that do not clear the rim
    /// (`radius(ear) + ear_gap − wire_radius > radius_top`), too few segments.
    pub fn build(&self) -> Result<GraspObject, EnvError> {
        let (h, t, a) = (self.height, self.wall, self.wire_radius);
        check_cup(
            &[
                ("radius_bottom", self.radius_bottom),
                ("radius_top", self.radius_top),
                ("height", h),
                ("wall", t),
                ("ear_drop", self.ear_drop),
                ("ear_gap", self.ear_gap),
                ("rise", self.rise),
                ("wire_radius", a),
            ],
            self.radius_bottom.min(self.radius_top),
            h,
            t,
        )?;
        check_non_negative(&[("leg", self.leg)])?;
        check_counts(&[
            ("segments", self.segments, 3),
            ("tube_segments", self.tube_segments, 3),
            ("bail_segments", self.bail_segments, 6),
        ])?;
        require(
            self.ear_drop > a && self.ear_drop < h - t - a,
            "ear_drop",
            self.ear_drop,
            "ears (with the wire) below the rim and above the inner bottom",
        )?;
        require(
            t / 2.0 + self.ear_gap > a,
            "ear_gap",
            self.ear_gap,
            "an ear stub (wall/2 + ear_gap) longer than the wire radius",
        )?;
        require(
            self.outer(h - self.ear_drop) + self.ear_gap - a > self.radius_top,
            "ear_gap",
            self.ear_gap,
            "legs that clear the rim (radius at the ears + ear_gap − wire_radius > radius_top)",
        )?;
        let profile = [
            (0.0, 0.0),
            (self.radius_bottom, 0.0),
            (self.radius_top, h),
            (self.radius_top - t, h),
            (self.outer(t) - t, t),
            (0.0, t),
        ];
        let mut parts = Parts::default();
        parts.body(&profile, self.segments);
        let (line, grip) = self.bail();
        parts.tube(&line, a, self.tube_segments, true);
        parts.finish("procedural_bucket", vec![grip])
    }
}

/// A teapot: a closed body, a squashed sphere (the ellipse of half-width `radius` and
/// half-height `half_height`, from polar angle `foot_angle` at the flat base `z = 0` to
/// `top_angle` at the flat lid, sampled at `rings + 1` angles) with a rounded cylindrical lid
/// knob on the axis; a side loop handle on `+x` (a D-loop as [`MugShape`]'s, its arms from
/// halfway to the axis, its straight part `reach` beyond the belly); and a spout on `−x`, a
/// tube from halfway to the axis at `spout_height` horizontally out to the ellipse, then
/// straight up and out at `spout_angle` above the horizontal for `spout_length`. The spout is
/// not a handle.
#[derive(Debug, Clone, PartialEq)]
pub struct TeapotShape {
    /// Half-width of the body's ellipse (the belly's radius).
    pub radius: f64,
    /// Half-height of the body's ellipse.
    pub half_height: f64,
    /// Polar angle (from the bottom) of the ellipse at the flat base, in (0, π/2).
    pub foot_angle: f64,
    /// Polar angle of the ellipse at the lid, in (π/2, π).
    pub top_angle: f64,
    /// Radius of the lid knob.
    pub knob_radius: f64,
    /// Height of the knob above the lid (more than its radius: a cylinder, then a quarter
    /// circle).
    pub knob_height: f64,
    /// How far the handle's straight part (its centreline) stands out from the belly.
    pub reach: f64,
    /// Vertical distance between the centrelines of the handle's arms.
    pub span: f64,
    /// Height of the handle's middle.
    pub handle_height: f64,
    /// Radius of the handle's tube.
    pub tube_radius: f64,
    /// Radius of the handle's corners (on the centreline).
    pub corner_radius: f64,
    /// Height of the spout's root.
    pub spout_height: f64,
    /// Elevation of the spout above the horizontal, in (0, π/2).
    pub spout_angle: f64,
    /// Length of the spout outside the body (from the ellipse).
    pub spout_length: f64,
    /// Radius of the spout's tube.
    pub spout_radius: f64,
    /// Segments around the axis (at least 3).
    pub segments: usize,
    /// Levels of the body's ellipse (at least 2).
    pub rings: usize,
    /// Segments around the handle's and the spout's tubes (at least 3).
    pub tube_segments: usize,
    /// Segments of each handle corner (at least 1).
    pub corner_segments: usize,
}

impl TeapotShape {
    /// A teapot of random proportions, each uniform: radius 65–85 mm, half-height 70–85 % of
    /// it, foot angle 30–45°, top angle 130–145°, knob radius 8–12 mm and height 130–200 % of
    /// it, handle tube radius 4.5–5.5 mm, reach 25–40 mm, span 45–60 % of the body's height,
    /// centred at half of it, corner radius 40–60 % of the smaller of reach and half span,
    /// spout root at 25–40 % of the body's height, elevation 35–50°, radius 5–8 mm, tip at
    /// 85–100 % of the body's height; 40 segments, 16 levels, 12 around the tubes, 6 per corner.
    pub fn random<R: Rng + ?Sized>(rng: &mut R) -> TeapotShape {
        let radius: f64 = rng.random_range(0.065..0.085);
        let half_height = radius * rng.random_range(0.7..0.85);
        let foot_angle: f64 = rng.random_range(30.0_f64..45.0).to_radians();
        let top_angle: f64 = rng.random_range(130.0_f64..145.0).to_radians();
        let body = half_height * (foot_angle.cos() - top_angle.cos());
        let knob_radius: f64 = rng.random_range(0.008..0.012);
        let knob_height = knob_radius * rng.random_range(1.3..2.0);
        let tube_radius = rng.random_range(0.0045..0.0055);
        let reach: f64 = rng.random_range(0.025..0.04);
        let span = body * rng.random_range(0.45..0.6);
        let corner_radius = reach.min(span / 2.0) * rng.random_range(0.4..0.6);
        let spout_height = body * rng.random_range(0.25..0.4);
        let spout_angle: f64 = rng.random_range(35.0_f64..50.0).to_radians();
        let spout_radius = rng.random_range(0.005..0.008);
        let tip = body * rng.random_range(0.85..1.0);
        TeapotShape {
            radius,
            half_height,
            foot_angle,
            top_angle,
            knob_radius,
            knob_height,
            reach,
            span,
            handle_height: body / 2.0,
            tube_radius,
            corner_radius,
            spout_height,
            spout_angle,
            spout_length: (tip - spout_height) / spout_angle.sin(),
            spout_radius,
            segments: 40,
            rings: 16,
            tube_segments: 12,
            corner_segments: 6,
        }
    }

    /// Height of the ellipse's centre above the base.
    fn centre(&self) -> f64 {
        self.half_height * self.foot_angle.cos()
    }

    /// Height of the lid (the body without its knob).
    pub fn body_height(&self) -> f64 {
        self.half_height * (self.foot_angle.cos() - self.top_angle.cos())
    }

    /// The ellipse's radius at height `z` (within the body's height).
    fn ellipse(&self, z: f64) -> f64 {
        let u = ((z - self.centre()) / self.half_height).clamp(-1.0, 1.0);
        self.radius * (1.0 - u * u).sqrt()
    }

    /// The grip: the straight part of the handle's centreline, top to bottom.
    pub fn grip(&self) -> Vec<Point3<f64>> {
        let x = self.radius + self.reach;
        let rc = self.corner_radius;
        vec![
            Point3::new(x, 0.0, self.handle_height + self.span / 2.0 - rc),
            Point3::new(x, 0.0, self.handle_height - self.span / 2.0 + rc),
        ]
    }

    /// Builds the mesh: the body's triangles (knob included), the handle's (flagged as
    /// handle), then the spout's, and the grip. Errors: a non-finite or non-positive length,
    /// angles outside their ranges, a knob not within the lid (`knob_radius < radius ·
    /// sin(top_angle)`) or not taller than its radius, a handle as for [`MugShape`] within the
    /// body's height, a spout root not within the body's height with its tube or too thick for
    /// its bend (`spout_radius < ellipse radius at the root / 2`), too few segments.
    pub fn build(&self) -> Result<GraspObject, EnvError> {
        check_lengths(&[
            ("radius", self.radius),
            ("half_height", self.half_height),
            ("knob_radius", self.knob_radius),
            ("knob_height", self.knob_height),
            ("reach", self.reach),
            ("span", self.span),
            ("handle_height", self.handle_height),
            ("tube_radius", self.tube_radius),
            ("corner_radius", self.corner_radius),
            ("spout_height", self.spout_height),
            ("spout_length", self.spout_length),
            ("spout_radius", self.spout_radius),
        ])?;
        check_angle("foot_angle", self.foot_angle, 0.0, FRAC_PI_2)?;
        check_angle("top_angle", self.top_angle, FRAC_PI_2, PI)?;
        check_angle("spout_angle", self.spout_angle, 0.0, FRAC_PI_2)?;
        check_counts(&[
            ("segments", self.segments, 3),
            ("rings", self.rings, 2),
            ("tube_segments", self.tube_segments, 3),
            ("corner_segments", self.corner_segments, 1),
        ])?;
        let (r, c) = (self.radius, self.half_height);
        let lid = r * self.top_angle.sin();
        let top = self.body_height();
        require(
            self.knob_radius < lid,
            "knob_radius",
            self.knob_radius,
            "less than the lid's radius (radius·sin(top_angle))",
        )?;
        require(
            self.knob_height > self.knob_radius,
            "knob_height",
            self.knob_height,
            "more than the knob's radius",
        )?;
        check_d_loop(
            self.handle_height,
            self.span,
            self.reach,
            self.corner_radius,
            self.tube_radius,
            (0.0, top),
        )?;
        let (zs, a_s) = (self.spout_height, self.spout_radius);
        require(
            zs - a_s >= 0.0 && zs + a_s <= top,
            "spout_height",
            zs,
            "a spout root (with its tube) within the body's height",
        )?;
        require(
            a_s < self.ellipse(zs) / 2.0,
            "spout_radius",
            a_s,
            "less than half the body's radius at the spout's root",
        )?;

        let z0 = self.centre();
        let mut profile: Vec<(f64, f64)> = vec![(0.0, 0.0)];
        profile.extend((0..=self.rings).map(|i| {
            let th =
                self.foot_angle + (self.top_angle - self.foot_angle) * i as f64 / self.rings as f64;
            (r * th.sin(), z0 - c * th.cos())
        }));
        let (kr, k0) = (self.knob_radius, top + self.knob_height - self.knob_radius);
        profile.push((kr, top));
        const KNOB_ARC: usize = 4;
        profile.extend((0..=KNOB_ARC).map(|k| {
            let b = FRAC_PI_2 * k as f64 / KNOB_ARC as f64;
            (kr * b.cos(), k0 + kr * b.sin())
        }));
        let mut parts = Parts::default();
        parts.body(&profile, self.segments);

        let (hi, lo) = (
            self.handle_height + self.span / 2.0,
            self.handle_height - self.span / 2.0,
        );
        let line = d_loop(
            self.ellipse(hi) / 2.0,
            self.ellipse(lo) / 2.0,
            r + self.reach,
            hi,
            lo,
            self.corner_radius,
            self.corner_segments,
        );
        parts.tube(&line, self.tube_radius, self.tube_segments, true);

        let rs = self.ellipse(zs);
        let out = Point3::new(-rs, 0.0, zs);
        let (ca, sa) = (self.spout_angle.cos(), self.spout_angle.sin());
        let spout = [
            Point3::new(-rs / 2.0, 0.0, zs),
            out,
            Point3::new(
                out.x - self.spout_length * ca,
                0.0,
                out.z + self.spout_length * sa,
            ),
        ];
        parts.tube(&spout, a_s, self.tube_segments, false);
        parts.finish("procedural_teapot", vec![self.grip()])
    }
}

/// A bottle, a handleless distractor: a closed body of revolution, a cylinder of `radius` and
/// `body_height`, a shoulder narrowing to `neck_radius` over `shoulder_height` (a half cosine
/// wave, sampled at `shoulder_rings` steps), and a cylindrical neck of `neck_height`, closed
/// at the top.
#[derive(Debug, Clone, PartialEq)]
pub struct BottleShape {
    /// Radius of the body.
    pub radius: f64,
    /// Height of the cylindrical body.
    pub body_height: f64,
    /// Height of the shoulder.
    pub shoulder_height: f64,
    /// Radius of the neck.
    pub neck_radius: f64,
    /// Height of the neck.
    pub neck_height: f64,
    /// Segments around the axis (at least 3).
    pub segments: usize,
    /// Steps along the shoulder (at least 1).
    pub shoulder_rings: usize,
}

impl BottleShape {
    /// A bottle of random proportions, each uniform: radius 30–45 mm, body 120–200 mm,
    /// shoulder 25–50 mm, neck radius 10–16 mm and height 30–70 mm; 32 segments, 8 shoulder
    /// steps.
    pub fn random<R: Rng + ?Sized>(rng: &mut R) -> BottleShape {
        BottleShape {
            radius: rng.random_range(0.03..0.045),
            body_height: rng.random_range(0.12..0.2),
            shoulder_height: rng.random_range(0.025..0.05),
            neck_radius: rng.random_range(0.01..0.016),
            neck_height: rng.random_range(0.03..0.07),
            segments: 32,
            shoulder_rings: 8,
        }
    }

    /// Builds the mesh (no handle triangle, no grip). Errors: a non-finite or non-positive
    /// length, a neck not narrower than the body, too few segments.
    pub fn build(&self) -> Result<GraspObject, EnvError> {
        check_lengths(&[
            ("radius", self.radius),
            ("body_height", self.body_height),
            ("shoulder_height", self.shoulder_height),
            ("neck_radius", self.neck_radius),
            ("neck_height", self.neck_height),
        ])?;
        require(
            self.neck_radius < self.radius,
            "neck_radius",
            self.neck_radius,
            "narrower than the body",
        )?;
        check_counts(&[
            ("segments", self.segments, 3),
            ("shoulder_rings", self.shoulder_rings, 1),
        ])?;
        let (rb, rn, hb) = (self.radius, self.neck_radius, self.body_height);
        let q = self.shoulder_rings;
        let mut profile = vec![(0.0, 0.0), (rb, 0.0), (rb, hb)];
        profile.extend((1..=q).map(|k| {
            let s = k as f64 / q as f64;
            (
                rn + (rb - rn) * (1.0 + (PI * s).cos()) / 2.0,
                hb + s * self.shoulder_height,
            )
        }));
        let top = hb + self.shoulder_height + self.neck_height;
        profile.push((rn, top));
        profile.push((0.0, top));
        let mut parts = Parts::default();
        parts.body(&profile, self.segments);
        parts.finish("procedural_bottle", Vec::new())
    }
}
