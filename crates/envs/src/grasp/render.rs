//! Pictures of point clouds (the paper's Table 2 shows such pictures): a cloud
//! coloured by a per-point value — ground-truth handle labels, success or failure, Q-values —
//! with 3-D polylines drawn over it (hands: each finger's points as a polyline and the palm as
//! a circle; grip axes), seen through a pinhole [`RenderView`], as a PNG raster or an SVG.
//!
//! # Choices
//! - **Projection.** A pinhole looking from `eye` at `target`; the camera frame is
//!   `f = (target − eye)/‖·‖`, `r = f × up / ‖·‖`, `u = r × f`. A point `p` at camera
//!   coordinates `(x, y, z) = ((p − eye)·r, (p − eye)·u, (p − eye)·f)` lands at the continuous
//!   pixel position `(W/2 + F x/z, H/2 − F y/z)` with the focal length in pixels
//!   `F = (H/2) / tan(fov_y/2)`; pixel `(i, j)` covers `[i, i+1) × [j, j+1)`, so for odd sizes
//!   the target lands in the middle pixel. Points with `z ≤ ` [`NEAR`] are behind the camera
//!   and not drawn; polyline segments are clipped at that plane.
//! - **Automatic views.** [`RenderView::look_at_cloud`] looks at the centre of the cloud's
//!   bounding box from unit direction `d` at distance `r` (`eye = c + r d`);
//!   [`RenderView::framing`] takes the bounding sphere about that centre (radius: the farthest
//!   point) and backs off to `ρ / sin(φ/2)` with `φ` the smaller of the vertical and horizontal
//!   fields of view, plus a 5 % margin, so that the whole sphere is in the picture. The up
//!   vector is `+z` (object frames are `+z` up), or `+y` when `d` is within 1° of `±z`.
//! - **Splats.** Each point is a disc of world radius `point_radius` (default 2.5 mm, half the
//!   5 mm voxels of the cloud processing, so that neighbouring splats touch), i.e.
//!   `F · point_radius / z` pixels, at least half a pixel (the pixel that holds the point is
//!   always covered) and at most `max_splat_px`. The disc has the point's depth; the z-buffer
//!   keeps the nearest (ties: the earlier point).
//! - **Shading.** With normals, a headlight Lambert term `a + (1 − a)|n·l|`, `l` the unit
//!   vector from the point to the eye and `a` the ambient share (default 0.35). `|n·l|` rather
//!   than `max(0, n·l)` because estimated normals are only oriented towards the scanning
//!   camera, which need not be the viewing one.
//! - **Lines.** Segments are stepped one pixel at a time with `1/z` interpolated linearly in
//!   the image (perspective-correct depth) and stamped as discs of the line width; a
//!   depth-tested polyline is hidden behind nearer splats (ties go to the line), an on-top
//!   one ([`Polyline::on_top`]) is drawn over everything. In the SVG, splats and depth-tested
//!   segments are sorted together back to front (painter's order by the splat's depth and
//!   the segment's mean depth), on-top polylines come last.
//! - **Colours.** Categorical labels take the Okabe–Ito palette (legible for the common
//!   colour-vision deficiencies; [`PALETTE`], label 0 blue, label 1 vermillion), at most eight
//!   classes. Continuous values take viridis, interpolated linearly in sRGB between 17
//!   control points (matplotlib's table at `k/16`), over a given range or the range of the
//!   finite values; values outside the range are clamped to its ends, NaN is grey
//!   ([`Rgb::NAN_GREY`]). A constant automatic range maps every value to the middle colour.
//! - **Legends.** The SVG has a title and a colour bar with the range's ends (continuous) or
//!   swatches with the class names (categorical). The PNG has no text: a colour bar at its
//!   right edge, or one swatch per class in its top-left corner, on images of at least 64×64.
//! - **Files** are written atomically: a hidden temporary file beside the target, then a
//!   rename, so that a reader never sees half a picture.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

use nalgebra::{Isometry3, Point3, Vector3};

use super::hand::{BarrettHand, FingerJoints, POINTS_PER_FINGER};
use crate::error::EnvError;

/// Depth (metres along the viewing direction) in front of which nothing is drawn.
pub const NEAR: f64 = 1e-4;

/// An sRGB colour, 8 bits per channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Rgb(pub [u8; 3]);

impl Rgb {
    /// White, the default background.
    pub const WHITE: Rgb = Rgb([255, 255, 255]);
    /// Black.
    pub const BLACK: Rgb = Rgb([0, 0, 0]);
    /// The colour of NaN values (Okabe–Ito grey).
    pub const NAN_GREY: Rgb = Rgb([153, 153, 153]);

    /// The colour as `#rrggbb`.
    pub fn hex(self) -> String {
        let [r, g, b] = self.0;
        format!("#{r:02x}{g:02x}{b:02x}")
    }

    /// Each channel times `s ∈ [0, 1]`, rounded.
    fn scaled(self, s: f64) -> Rgb {
        Rgb(self
            .0
            .map(|c| (f64::from(c) * s).round().clamp(0.0, 255.0) as u8))
    }
}

/// The categorical palette (Okabe & Ito, "Color Universal Design", 2008), in label order.
pub const PALETTE: [Rgb; 8] = [
    Rgb([0x00, 0x72, 0xb2]), // blue
    Rgb([0xd5, 0x5e, 0x00]), // vermillion
    Rgb([0x00, 0x9e, 0x73]), // bluish green
    Rgb([0xe6, 0x9f, 0x00]), // orange
    Rgb([0x56, 0xb4, 0xe9]), // sky blue
    Rgb([0xcc, 0x79, 0xa7]), // reddish purple
    Rgb([0xf0, 0xe4, 0x42]), // yellow
    Rgb([0x00, 0x00, 0x00]), // black
];

/// Viridis (matplotlib) at `t = k/16`, `k = 0, …, 16`.
const VIRIDIS: [[u8; 3]; 17] = [
    [0x44, 0x01, 0x54],
    [0x48, 0x18, 0x6a],
    [0x47, 0x2d, 0x7b],
    [0x42, 0x40, 0x86],
    [0x3b, 0x52, 0x8b],
    [0x33, 0x63, 0x8d],
    [0x2c, 0x72, 0x8e],
    [0x26, 0x82, 0x8e],
    [0x21, 0x91, 0x8c],
    [0x1f, 0xa0, 0x88],
    [0x28, 0xae, 0x80],
    [0x3f, 0xbc, 0x73],
    [0x5e, 0xc9, 0x62],
    [0x84, 0xd4, 0x4b],
    [0xad, 0xdc, 0x30],
    [0xd8, 0xe2, 0x19],
    [0xfd, 0xe7, 0x25],
];

/// Viridis at `t ∈ [0, 1]` (clamped), interpolated linearly between the control points;
/// NaN gives [`Rgb::NAN_GREY`].
pub fn viridis(t: f64) -> Rgb {
    if t.is_nan() {
        return Rgb::NAN_GREY;
    }
    let s = t.clamp(0.0, 1.0) * (VIRIDIS.len() - 1) as f64;
    let k = (s.floor() as usize).min(VIRIDIS.len() - 2);
    let f = s - k as f64;
    let (a, b) = (VIRIDIS[k], VIRIDIS[k + 1]);
    Rgb(std::array::from_fn(|c| {
        (f64::from(a[c]) * (1.0 - f) + f64::from(b[c]) * f).round() as u8
    }))
}

/// Per-point colours: categorical labels or continuous values (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct PointColours {
    kind: ColourKind,
}

#[derive(Debug, Clone, PartialEq)]
enum ColourKind {
    Categorical {
        labels: Vec<u8>,
        names: Vec<String>,
    },
    Continuous {
        values: Vec<f64>,
        range: (f64, f64),
        name: String,
    },
}

impl PointColours {
    /// Labels `labels[i] < names.len()` with one name per class (legend text), at most
    /// [`PALETTE`]`.len()` classes. Errors: no class, too many classes, a label out of range.
    pub fn categorical(labels: Vec<u8>, names: Vec<String>) -> Result<PointColours, EnvError> {
        if names.is_empty() || names.len() > PALETTE.len() {
            return Err(EnvError::param(
                "names",
                names.len(),
                format!("between 1 and {} classes", PALETTE.len()),
            ));
        }
        if let Some((i, &l)) = labels
            .iter()
            .enumerate()
            .find(|&(_, &l)| usize::from(l) >= names.len())
        {
            return Err(EnvError::param(
                "labels",
                format!("{l} at point {i}"),
                format!("a label below the {} classes", names.len()),
            ));
        }
        Ok(PointColours {
            kind: ColourKind::Categorical { labels, names },
        })
    }

    /// Two classes from flags, e.g. [`PointCloud::handle`](super::PointCloud::handle):
    /// `false` is class 0 named `no`, `true` class 1 named `yes`.
    pub fn flags(flags: &[bool], no: &str, yes: &str) -> PointColours {
        PointColours {
            kind: ColourKind::Categorical {
                labels: flags.iter().map(|&f| u8::from(f)).collect(),
                names: vec![no.to_string(), yes.to_string()],
            },
        }
    }

    /// Values mapped through [`viridis`] over `range = (lo, hi)` (`lo < hi`, both finite) or,
    /// with `None`, over the range of the finite values. `name` titles the colour bar.
    /// Errors: a non-finite or empty given range.
    pub fn continuous(
        values: Vec<f64>,
        range: Option<(f64, f64)>,
        name: impl Into<String>,
    ) -> Result<PointColours, EnvError> {
        let range = match range {
            Some((lo, hi)) => {
                if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                    return Err(EnvError::param(
                        "range",
                        format!("({lo}, {hi})"),
                        "finite ends with lo < hi",
                    ));
                }
                (lo, hi)
            }
            None => {
                let finite = values.iter().copied().filter(|v| v.is_finite());
                let lo = finite.clone().fold(f64::INFINITY, f64::min);
                let hi = finite.fold(f64::NEG_INFINITY, f64::max);
                if lo <= hi { (lo, hi) } else { (0.0, 1.0) }
            }
        };
        Ok(PointColours {
            kind: ColourKind::Continuous {
                values,
                range,
                name: name.into(),
            },
        })
    }

    /// Number of points coloured.
    pub fn len(&self) -> usize {
        match &self.kind {
            ColourKind::Categorical { labels, .. } => labels.len(),
            ColourKind::Continuous { values, .. } => values.len(),
        }
    }

    /// Whether no point is coloured.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The range of a continuous colouring (given or automatic); `None` for labels.
    pub fn range(&self) -> Option<(f64, f64)> {
        match &self.kind {
            ColourKind::Continuous { range, .. } => Some(*range),
            ColourKind::Categorical { .. } => None,
        }
    }

    /// The colour of point `i`.
    ///
    /// # Panics
    /// If `i` is out of range, like slice indexing.
    pub fn colour(&self, i: usize) -> Rgb {
        match &self.kind {
            ColourKind::Categorical { labels, .. } => PALETTE[usize::from(labels[i])],
            ColourKind::Continuous { values, range, .. } => {
                let (lo, hi) = *range;
                let v = values[i];
                if v.is_nan() {
                    Rgb::NAN_GREY
                } else if hi > lo {
                    viridis((v - lo) / (hi - lo))
                } else {
                    viridis(0.5)
                }
            }
        }
    }
}

/// A polyline in 3-D (world frame) drawn over the cloud, `width` pixels wide.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    /// The vertices, in order (at least two to draw anything).
    pub points: Vec<Point3<f64>>,
    /// Stroke colour.
    pub colour: Rgb,
    /// Stroke width in pixels, in `(0, 64]`.
    pub width: f64,
    /// Hidden behind nearer splats (`true`, the default) or drawn over everything.
    pub depth_test: bool,
}

impl Polyline {
    /// A depth-tested polyline.
    pub fn new(points: Vec<Point3<f64>>, colour: Rgb, width: f64) -> Polyline {
        Polyline {
            points,
            colour,
            width,
            depth_test: true,
        }
    }

    /// The same polyline drawn over everything.
    pub fn on_top(mut self) -> Polyline {
        self.depth_test = false;
        self
    }

    /// A closed circle of `segments` chords about `centre` in the plane normal to `normal`.
    /// Errors: a zero or non-finite normal, a non-positive radius, fewer than 3 segments.
    pub fn circle(
        centre: Point3<f64>,
        normal: Vector3<f64>,
        radius: f64,
        segments: usize,
        colour: Rgb,
        width: f64,
    ) -> Result<Polyline, EnvError> {
        let n = normal
            .try_normalize(0.0)
            .filter(|n| n.iter().all(|c| c.is_finite()))
            .ok_or_else(|| EnvError::param("normal", normal, "a finite non-zero vector"))?;
        if !(radius.is_finite() && radius > 0.0) {
            return Err(EnvError::param("radius", radius, "finite and positive"));
        }
        if segments < 3 {
            return Err(EnvError::param("segments", segments, "at least 3"));
        }
        // Any unit vector orthogonal to n, and its complement.
        let a = if n.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let e1 = n.cross(&a).normalize();
        let e2 = n.cross(&e1);
        let points = (0..=segments)
            .map(|k| {
                let phi = std::f64::consts::TAU * (k % segments) as f64 / segments as f64;
                centre + radius * (phi.cos() * e1 + phi.sin() * e2)
            })
            .collect();
        Ok(Polyline::new(points, colour, width))
    }
}

/// A Barrett hand at `pose` (world-from-palm, e.g. from [`hand_pose`](super::hand_pose)) with
/// `spread` and finger `joints`, as polylines: each finger's
/// [`POINTS_PER_FINGER`] points base to tip, then the palm disc's rim (32 chords). Errors:
/// angles outside the hand's limits.
pub fn hand_polylines(
    hand: &BarrettHand,
    pose: &Isometry3<f64>,
    spread: f64,
    joints: &[FingerJoints; 3],
    colour: Rgb,
    width: f64,
) -> Result<Vec<Polyline>, EnvError> {
    let pts = hand.finger_points(spread, joints)?;
    let mut out: Vec<Polyline> = pts
        .chunks_exact(POINTS_PER_FINGER)
        .map(|f| Polyline::new(f.iter().map(|p| pose * p).collect(), colour, width))
        .collect();
    out.push(Polyline::circle(
        pose * Point3::origin(),
        pose * Vector3::z(),
        hand.palm().radius,
        32,
        colour,
        width,
    )?);
    Ok(out)
}

/// A pinhole view: where the eye is, what it looks at, which way is up, the vertical field of
/// view and the picture size (see the module documentation for the projection).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderView {
    eye: Point3<f64>,
    target: Point3<f64>,
    fov_y: f64,
    width: u32,
    height: u32,
    right: Vector3<f64>,
    up: Vector3<f64>,
    forward: Vector3<f64>,
    focal: f64,
}

/// Widest polyline accepted, pixels (a stroke is stamped as discs at every pixel step).
const MAX_LINE_PX: f64 = 64.0;

/// Largest picture edge accepted, pixels.
const MAX_EDGE: u32 = 16_384;

impl RenderView {
    /// A view from `eye` towards `target` with `up` (any vector not parallel to the viewing
    /// direction), vertical field of view `fov_y` radians in `(0, π)`, `width × height` pixels
    /// (each in `1..=16384`). Errors: non-finite input, `eye = target`, `up` parallel to the
    /// viewing direction, a field of view or size out of range.
    pub fn new(
        eye: Point3<f64>,
        target: Point3<f64>,
        up: Vector3<f64>,
        fov_y: f64,
        width: u32,
        height: u32,
    ) -> Result<RenderView, EnvError> {
        let finite = |v: &Vector3<f64>| v.iter().all(|c| c.is_finite());
        if !finite(&eye.coords) || !finite(&target.coords) || !finite(&up) {
            return Err(EnvError::param(
                "view",
                format!("eye {eye}, target {target}, up {up}"),
                "finite coordinates",
            ));
        }
        let forward = (target - eye)
            .try_normalize(0.0)
            .ok_or_else(|| EnvError::param("target", target, "must differ from the eye"))?;
        let right = forward
            .cross(&up)
            .try_normalize(1e-12 * up.norm())
            .filter(|_| up.norm() > 0.0)
            .ok_or_else(|| {
                EnvError::param("up", up, "non-zero and not parallel to the view direction")
            })?;
        if !(fov_y > 0.0 && fov_y < std::f64::consts::PI) {
            return Err(EnvError::param("fov_y", fov_y, "radians in (0, π)"));
        }
        for (name, v) in [("width", width), ("height", height)] {
            if v == 0 || v > MAX_EDGE {
                return Err(EnvError::param(
                    name,
                    v,
                    format!("pixels in 1..={MAX_EDGE}"),
                ));
            }
        }
        Ok(RenderView {
            eye,
            target,
            fov_y,
            width,
            height,
            right,
            up: right.cross(&forward),
            forward,
            focal: 0.5 * f64::from(height) / (0.5 * fov_y).tan(),
        })
    }

    /// Looks at the centre of the bounding box of `points` from unit direction `direction`
    /// (from the centre towards the eye) at `distance`. Errors: no point, a zero direction, a
    /// non-positive distance, and those of [`RenderView::new`].
    pub fn look_at_cloud(
        points: &[Point3<f64>],
        direction: Vector3<f64>,
        distance: f64,
        fov_y: f64,
        width: u32,
        height: u32,
    ) -> Result<RenderView, EnvError> {
        let (centre, _) = bounding_sphere(points)?;
        RenderView::look_from(centre, direction, distance, fov_y, width, height)
    }

    /// Looks at `centre` from `direction` at `distance` (the checks of
    /// [`RenderView::look_at_cloud`] after the points).
    fn look_from(
        centre: Point3<f64>,
        direction: Vector3<f64>,
        distance: f64,
        fov_y: f64,
        width: u32,
        height: u32,
    ) -> Result<RenderView, EnvError> {
        if !(distance.is_finite() && distance > 0.0) {
            return Err(EnvError::param("distance", distance, "finite and positive"));
        }
        let d = direction
            .try_normalize(0.0)
            .ok_or_else(|| EnvError::param("direction", direction, "a non-zero vector"))?;
        RenderView::new(
            centre + distance * d,
            centre,
            default_up(&d),
            fov_y,
            width,
            height,
        )
    }

    /// Looks at the cloud from `direction` at the distance that fits its bounding sphere into
    /// the picture (see the module documentation). Errors: those of
    /// [`RenderView::look_at_cloud`].
    pub fn framing(
        points: &[Point3<f64>],
        direction: Vector3<f64>,
        fov_y: f64,
        width: u32,
        height: u32,
    ) -> Result<RenderView, EnvError> {
        let (centre, radius) = bounding_sphere(points)?;
        if !(fov_y > 0.0 && fov_y < std::f64::consts::PI) || width == 0 || height == 0 {
            // Reported by `new`, with the right names.
            return RenderView::look_from(centre, direction, 1.0, fov_y, width, height);
        }
        let fov_x = 2.0 * ((0.5 * fov_y).tan() * f64::from(width) / f64::from(height)).atan();
        let half = 0.5 * fov_y.min(fov_x);
        // A single point (radius 0) still needs a positive distance.
        let distance = 1.05 * radius.max(1e-3) / half.sin();
        RenderView::look_from(centre, direction, distance, fov_y, width, height)
    }

    /// The eye.
    pub fn eye(&self) -> Point3<f64> {
        self.eye
    }

    /// The point looked at.
    pub fn target(&self) -> Point3<f64> {
        self.target
    }

    /// Vertical field of view, radians.
    pub fn fov_y(&self) -> f64 {
        self.fov_y
    }

    /// Picture width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Picture height, pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Focal length in pixels, `F = (H/2) / tan(fov_y/2)`.
    pub fn focal(&self) -> f64 {
        self.focal
    }

    /// The continuous pixel position `(x, y)` (`x` right, `y` down, pixel `(i, j)` covering
    /// `[i, i+1) × [j, j+1)`) and the depth `z` along the view direction of a world point;
    /// `None` when `z ≤` [`NEAR`] (behind the camera). The position may lie outside the
    /// picture.
    pub fn project(&self, p: &Point3<f64>) -> Option<[f64; 3]> {
        self.project_camera(&self.camera_coords(p))
    }

    fn camera_coords(&self, p: &Point3<f64>) -> Vector3<f64> {
        let d = p - self.eye;
        Vector3::new(d.dot(&self.right), d.dot(&self.up), d.dot(&self.forward))
    }

    fn project_camera(&self, c: &Vector3<f64>) -> Option<[f64; 3]> {
        (c.z > NEAR).then(|| {
            [
                0.5 * f64::from(self.width) + self.focal * c.x / c.z,
                0.5 * f64::from(self.height) - self.focal * c.y / c.z,
                c.z,
            ]
        })
    }

    /// The segment `a → b` (camera frame) clipped to `z ≥ NEAR` and projected, as pixel
    /// positions with `1/z` each; `None` if wholly behind.
    fn project_segment(&self, a: Vector3<f64>, b: Vector3<f64>) -> Option<[[f64; 3]; 2]> {
        let (mut a, mut b) = (a, b);
        if a.z < NEAR && b.z < NEAR {
            return None;
        }
        let cut = |p: Vector3<f64>, q: Vector3<f64>| p + (q - p) * ((NEAR - p.z) / (q.z - p.z));
        if a.z < NEAR {
            a = cut(a, b);
        } else if b.z < NEAR {
            b = cut(b, a);
        }
        // Exactly on the plane after the cut: nudge to be strictly in front.
        let f = |c: Vector3<f64>| {
            let z = c.z.max(NEAR * (1.0 + 1e-9));
            let [x, y, _] = self.project_camera(&Vector3::new(c.x, c.y, z))?;
            Some([x, y, 1.0 / z])
        };
        Some([f(a)?, f(b)?])
    }
}

/// `+z`, or `+y` when `d` is within 1° of `±z`.
fn default_up(d: &Vector3<f64>) -> Vector3<f64> {
    if d.z.abs() > 1f64.to_radians().cos() {
        Vector3::y()
    } else {
        Vector3::z()
    }
}

/// Centre of the bounding box and the largest distance of a point from it.
fn bounding_sphere(points: &[Point3<f64>]) -> Result<(Point3<f64>, f64), EnvError> {
    if points.is_empty() {
        return Err(EnvError::param(
            "points",
            0,
            "a view needs at least one point",
        ));
    }
    let mut lo = Point3::from([f64::INFINITY; 3]);
    let mut hi = Point3::from([f64::NEG_INFINITY; 3]);
    for p in points {
        if !p.iter().all(|c| c.is_finite()) {
            return Err(EnvError::param("points", p, "finite coordinates"));
        }
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let c = nalgebra::center(&lo, &hi);
    let r = points
        .iter()
        .map(|p| (p - c).norm())
        .fold(0.0_f64, f64::max);
    Ok((c, r))
}

/// What to draw: points with colours, optional normals (for shading), polylines and a title.
#[derive(Debug, Clone)]
pub struct Scene<'a> {
    points: &'a [Point3<f64>],
    colours: &'a PointColours,
    normals: Option<&'a [Vector3<f64>]>,
    overlays: Vec<Polyline>,
    title: String,
}

impl<'a> Scene<'a> {
    /// Points and their colours. Errors: a colour count other than the point count.
    pub fn new(
        points: &'a [Point3<f64>],
        colours: &'a PointColours,
    ) -> Result<Scene<'a>, EnvError> {
        if colours.len() != points.len() {
            return Err(EnvError::param(
                "colours",
                colours.len(),
                format!("one colour per point ({} points)", points.len()),
            ));
        }
        Ok(Scene {
            points,
            colours,
            normals: None,
            overlays: Vec::new(),
            title: String::new(),
        })
    }

    /// Normals for shading (e.g. `cloud.normals.as_deref()`); `None` draws flat colours.
    /// Errors: a normal count other than the point count.
    pub fn with_normals(
        mut self,
        normals: Option<&'a [Vector3<f64>]>,
    ) -> Result<Scene<'a>, EnvError> {
        if let Some(n) = normals
            && n.len() != self.points.len()
        {
            return Err(EnvError::param(
                "normals",
                n.len(),
                format!("one normal per point ({} points)", self.points.len()),
            ));
        }
        self.normals = normals;
        Ok(self)
    }

    /// Adds polylines, drawn in order after the points. Errors: a non-finite vertex or a
    /// width outside `(0, 64]` pixels.
    pub fn with_overlays(
        mut self,
        overlays: impl IntoIterator<Item = Polyline>,
    ) -> Result<Scene<'a>, EnvError> {
        for (k, o) in overlays.into_iter().enumerate() {
            if !(o.width > 0.0 && o.width <= MAX_LINE_PX) {
                return Err(EnvError::param(
                    "width",
                    format!("{} (overlay {k})", o.width),
                    format!("pixels in (0, {MAX_LINE_PX}]"),
                ));
            }
            if !o.points.iter().all(|p| p.iter().all(|c| c.is_finite())) {
                return Err(EnvError::param(
                    "points",
                    format!("overlay {k}"),
                    "finite coordinates",
                ));
            }
            self.overlays.push(o);
        }
        Ok(self)
    }

    /// The title (SVG `<title>` and a caption).
    pub fn with_title(mut self, title: impl Into<String>) -> Scene<'a> {
        self.title = title.into();
        self
    }
}

/// Parameters of the pictures; [`RenderParams::check`] validates them.
///
/// Defaults: splats of 2.5 mm radius at most 32 px, Lambert shading with ambient share 0.35
/// (when the scene has normals), white background, legends on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderParams {
    point_radius: f64,
    max_splat_px: f64,
    shading: bool,
    ambient: f64,
    background: Rgb,
    legend: bool,
}

impl Default for RenderParams {
    fn default() -> Self {
        RenderParams {
            point_radius: 0.0025,
            max_splat_px: 32.0,
            shading: true,
            ambient: 0.35,
            background: Rgb::WHITE,
            legend: true,
        }
    }
}

impl RenderParams {
    /// The defaults (see the type's documentation).
    pub fn new() -> RenderParams {
        RenderParams::default()
    }

    /// World radius of a point's disc, metres.
    pub fn point_radius(mut self, r: f64) -> RenderParams {
        self.point_radius = r;
        self
    }

    /// Largest splat radius in pixels (points close to the eye).
    pub fn max_splat_px(mut self, r: f64) -> RenderParams {
        self.max_splat_px = r;
        self
    }

    /// Lambert shading from the scene's normals.
    pub fn shading(mut self, on: bool) -> RenderParams {
        self.shading = on;
        self
    }

    /// Share of the colour a point keeps when lit edge-on, in `[0, 1]`.
    pub fn ambient(mut self, a: f64) -> RenderParams {
        self.ambient = a;
        self
    }

    /// Background colour.
    pub fn background(mut self, c: Rgb) -> RenderParams {
        self.background = c;
        self
    }

    /// Legend (colour bar or class swatches).
    pub fn legend(mut self, on: bool) -> RenderParams {
        self.legend = on;
        self
    }

    /// Checks: a finite positive point radius, `max_splat_px ≥ 0.5`, `ambient ∈ [0, 1]`.
    pub fn check(self) -> Result<ValidRenderParams, EnvError> {
        if !(self.point_radius.is_finite() && self.point_radius > 0.0) {
            return Err(EnvError::param(
                "point_radius",
                self.point_radius,
                "finite and positive",
            ));
        }
        if !(self.max_splat_px.is_finite() && self.max_splat_px >= 0.5) {
            return Err(EnvError::param(
                "max_splat_px",
                self.max_splat_px,
                "finite and at least 0.5",
            ));
        }
        if !(0.0..=1.0).contains(&self.ambient) {
            return Err(EnvError::param("ambient", self.ambient, "in [0, 1]"));
        }
        Ok(ValidRenderParams(self))
    }
}

/// Validated [`RenderParams`]: renders scenes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidRenderParams(RenderParams);

/// One point ready to draw: pixel position, depth, splat radius in pixels, shaded colour.
#[derive(Debug, Clone, Copy)]
struct Splat {
    x: f64,
    y: f64,
    z: f64,
    r: f64,
    colour: Rgb,
}

impl ValidRenderParams {
    /// The parameters.
    pub fn params(&self) -> &RenderParams {
        &self.0
    }

    /// The visible splats, in point order.
    fn splats<'s>(
        &'s self,
        scene: &'s Scene<'_>,
        view: &'s RenderView,
    ) -> impl Iterator<Item = Splat> + 's {
        let p = &self.0;
        scene.points.iter().enumerate().filter_map(move |(i, pt)| {
            let [x, y, z] = view.project(pt)?;
            let r = (view.focal * p.point_radius / z).clamp(0.5, p.max_splat_px);
            let mut colour = scene.colours.colour(i);
            if p.shading
                && let Some(n) = scene.normals
            {
                let l = (view.eye - pt).normalize();
                let cos = n[i].dot(&l).abs();
                if cos.is_finite() {
                    colour = colour.scaled(p.ambient + (1.0 - p.ambient) * cos.min(1.0));
                }
            }
            Some(Splat { x, y, z, r, colour })
        })
    }

    /// Renders the scene to an RGB raster: z-buffered splats, then the polylines, then the
    /// legend.
    pub fn raster(&self, scene: &Scene<'_>, view: &RenderView) -> Raster {
        let (w, h) = (view.width as usize, view.height as usize);
        let mut img = Raster {
            width: view.width,
            height: view.height,
            pixels: vec![self.0.background; w * h],
        };
        let mut zbuf = vec![f64::INFINITY; w * h];
        for s in self.splats(scene, view) {
            let (cx, cy) = (s.x.floor(), s.y.floor());
            let x0 = (s.x - s.r).floor().max(0.0);
            let x1 = (s.x + s.r).ceil().min(w as f64 - 1.0);
            let y0 = (s.y - s.r).floor().max(0.0);
            let y1 = (s.y + s.r).ceil().min(h as f64 - 1.0);
            if x0 > x1 || y0 > y1 {
                continue;
            }
            for py in y0 as usize..=y1 as usize {
                let dy = py as f64 + 0.5 - s.y;
                for px in x0 as usize..=x1 as usize {
                    let dx = px as f64 + 0.5 - s.x;
                    let inside =
                        dx * dx + dy * dy <= s.r * s.r || (px as f64 == cx && py as f64 == cy);
                    let k = py * w + px;
                    if inside && s.z < zbuf[k] {
                        zbuf[k] = s.z;
                        img.pixels[k] = s.colour;
                    }
                }
            }
        }
        for o in &scene.overlays {
            let cam: Vec<Vector3<f64>> = o.points.iter().map(|p| view.camera_coords(p)).collect();
            for seg in cam.windows(2) {
                if let Some(ends) = view.project_segment(seg[0], seg[1]) {
                    draw_segment(&mut img, &mut zbuf, ends, o);
                }
            }
        }
        if self.0.legend && w >= 64 && h >= 64 {
            raster_legend(&mut img, scene.colours);
        }
        img
    }

    /// Renders the scene to SVG text (see the module documentation for the drawing order).
    pub fn svg(&self, scene: &Scene<'_>, view: &RenderView) -> String {
        let (w, h) = (f64::from(view.width), f64::from(view.height));
        let mut out = String::new();
        let _ = writeln!(
            out,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{}" height="{}" viewBox="0 0 {} {}">"#,
            view.width, view.height, view.width, view.height
        );
        let _ = writeln!(out, "<title>{}</title>", escape(&scene.title));
        let _ = writeln!(
            out,
            r#"<rect x="0" y="0" width="{}" height="{}" fill="{}"/>"#,
            view.width,
            view.height,
            self.0.background.hex()
        );
        // Painter's order: splats and depth-tested segments, far to near.
        enum Item {
            Splat(Splat),
            Segment([[f64; 3]; 2], usize),
        }
        let mut items: Vec<(f64, Item)> = self
            .splats(scene, view)
            .filter(|s| s.x + s.r >= 0.0 && s.x - s.r <= w && s.y + s.r >= 0.0 && s.y - s.r <= h)
            .map(|s| (s.z, Item::Splat(s)))
            .collect();
        let mut on_top: Vec<([[f64; 3]; 2], usize)> = Vec::new();
        for (k, o) in scene.overlays.iter().enumerate() {
            let cam: Vec<Vector3<f64>> = o.points.iter().map(|p| view.camera_coords(p)).collect();
            for seg in cam.windows(2) {
                if let Some(ends) = view.project_segment(seg[0], seg[1]) {
                    if o.depth_test {
                        let z = 0.5 * (1.0 / ends[0][2] + 1.0 / ends[1][2]);
                        items.push((z, Item::Segment(ends, k)));
                    } else {
                        on_top.push((ends, k));
                    }
                }
            }
        }
        // Stable: equal depths keep point order, as the z-buffer's ties do (earlier first
        // means drawn under; acceptable for the picture).
        items.sort_by(|a, b| b.0.total_cmp(&a.0));
        let line = |out: &mut String, e: &[[f64; 3]; 2], o: &Polyline| {
            let _ = writeln!(
                out,
                r#"<line x1="{:.2}" y1="{:.2}" x2="{:.2}" y2="{:.2}" stroke="{}" stroke-width="{:.2}" stroke-linecap="round"/>"#,
                e[0][0],
                e[0][1],
                e[1][0],
                e[1][1],
                o.colour.hex(),
                o.width
            );
        };
        for (_, item) in &items {
            match item {
                Item::Splat(s) => {
                    let _ = writeln!(
                        out,
                        r#"<circle cx="{:.2}" cy="{:.2}" r="{:.2}" fill="{}"/>"#,
                        s.x,
                        s.y,
                        s.r,
                        s.colour.hex()
                    );
                }
                Item::Segment(e, k) => line(&mut out, e, &scene.overlays[*k]),
            }
        }
        // On-top polylines as runs of joined segments.
        let mut k = 0;
        while k < on_top.len() {
            let (first, o) = on_top[k];
            let mut pts = vec![first[0], first[1]];
            k += 1;
            while k < on_top.len() && on_top[k].1 == o && on_top[k].0[0] == pts[pts.len() - 1] {
                pts.push(on_top[k].0[1]);
                k += 1;
            }
            let poly = &scene.overlays[o];
            let coords: Vec<String> = pts
                .iter()
                .map(|p| format!("{:.2},{:.2}", p[0], p[1]))
                .collect();
            let _ = writeln!(
                out,
                r#"<polyline points="{}" fill="none" stroke="{}" stroke-width="{:.2}" stroke-linecap="round" stroke-linejoin="round"/>"#,
                coords.join(" "),
                poly.colour.hex(),
                poly.width
            );
        }
        if !scene.title.is_empty() {
            let _ = writeln!(
                out,
                r#"<text x="8" y="18" font-family="sans-serif" font-size="14">{}</text>"#,
                escape(&scene.title)
            );
        }
        if self.0.legend {
            svg_legend(&mut out, scene.colours, w, h);
        }
        out.push_str("</svg>\n");
        out
    }

    /// Renders to PNG and writes `path` atomically. Errors: [`EnvError::Io`] naming `path`.
    pub fn write_png(
        &self,
        scene: &Scene<'_>,
        view: &RenderView,
        path: impl AsRef<Path>,
    ) -> Result<(), EnvError> {
        self.raster(scene, view).write_png(path)
    }

    /// Renders to SVG and writes `path` atomically. Errors: [`EnvError::Io`] naming `path`.
    pub fn write_svg(
        &self,
        scene: &Scene<'_>,
        view: &RenderView,
        path: impl AsRef<Path>,
    ) -> Result<(), EnvError> {
        write_atomic(path.as_ref(), self.svg(scene, view).as_bytes())
    }
}

/// Steps a projected segment `[x, y, 1/z]` pixel by pixel, stamping discs of the line width.
fn draw_segment(img: &mut Raster, zbuf: &mut [f64], ends: [[f64; 3]; 2], o: &Polyline) {
    let (w, h) = (img.width as usize, img.height as usize);
    let r = (0.5 * o.width).max(0.5);
    let [a, b] = ends;
    // Clip to the picture grown by the stroke radius (Liang–Barsky), so that a segment that
    // projects far outside costs nothing.
    let (lo_x, hi_x) = (-r - 1.0, w as f64 + r + 1.0);
    let (lo_y, hi_y) = (-r - 1.0, h as f64 + r + 1.0);
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    for (p, q) in [
        (-dx, a[0] - lo_x),
        (dx, hi_x - a[0]),
        (-dy, a[1] - lo_y),
        (dy, hi_y - a[1]),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    if t0 > t1 {
        return;
    }
    let at = |t: f64| [a[0] + t * dx, a[1] + t * dy, a[2] + t * (b[2] - a[2])];
    let (p0, p1) = (at(t0), at(t1));
    let steps = ((p1[0] - p0[0]).abs().max((p1[1] - p0[1]).abs()).ceil() as usize).max(1);
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let x = p0[0] + t * (p1[0] - p0[0]);
        let y = p0[1] + t * (p1[1] - p0[1]);
        // 1/z is affine in the image: interpolate it, not z.
        let z = 1.0 / (p0[2] + t * (p1[2] - p0[2]));
        let x_lo = (x - r).floor().max(0.0);
        let x_hi = (x + r).ceil().min(w as f64 - 1.0);
        let y_lo = (y - r).floor().max(0.0);
        let y_hi = (y + r).ceil().min(h as f64 - 1.0);
        if x_lo > x_hi || y_lo > y_hi {
            continue;
        }
        for py in y_lo as usize..=y_hi as usize {
            let ey = py as f64 + 0.5 - y;
            for px in x_lo as usize..=x_hi as usize {
                let ex = px as f64 + 0.5 - x;
                let inside = ex * ex + ey * ey <= r * r
                    || (px as f64 == x.floor() && py as f64 == y.floor());
                let k = py * w + px;
                if !inside {
                    continue;
                }
                if !o.depth_test {
                    img.pixels[k] = o.colour;
                } else if z <= zbuf[k] {
                    zbuf[k] = z;
                    img.pixels[k] = o.colour;
                }
            }
        }
    }
}

/// A colour bar at the right edge (continuous) or class swatches at the top left.
fn raster_legend(img: &mut Raster, colours: &PointColours) {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut fill = |x0: usize, x1: usize, y0: usize, y1: usize, c: Rgb| {
        for y in y0..y1.min(h) {
            for x in x0..x1.min(w) {
                img.pixels[y * w + x] = c;
            }
        }
    };
    match &colours.kind {
        ColourKind::Continuous { .. } => {
            let (x0, x1) = (w - 14, w - 6);
            let (y0, y1) = (h / 10, h - h / 10);
            fill(x0 - 1, x1 + 1, y0 - 1, y1 + 1, Rgb::BLACK);
            for y in y0..y1 {
                // Top is the high end.
                let t = (y1 - 1 - y) as f64 / (y1 - y0 - 1).max(1) as f64;
                fill(x0, x1, y, y + 1, viridis(t));
            }
        }
        ColourKind::Categorical { names, .. } => {
            for k in 0..names.len() {
                let y = 6 + 12 * k;
                fill(5, 15, y - 1, y + 9, Rgb::BLACK);
                fill(6, 14, y, y + 8, PALETTE[k]);
            }
        }
    }
}

/// The SVG legend: a gradient bar with the range's ends, or swatches with class names.
fn svg_legend(out: &mut String, colours: &PointColours, w: f64, h: f64) {
    match &colours.kind {
        ColourKind::Continuous { range, name, .. } => {
            let (x, y0, y1) = (w - 24.0, 0.1 * h, 0.9 * h);
            let _ = writeln!(
                out,
                r#"<defs><linearGradient id="colourbar" x1="0" y1="1" x2="0" y2="0">"#
            );
            for (k, c) in VIRIDIS.iter().enumerate() {
                let _ = writeln!(
                    out,
                    r#"<stop offset="{:.4}" stop-color="{}"/>"#,
                    k as f64 / (VIRIDIS.len() - 1) as f64,
                    Rgb(*c).hex()
                );
            }
            let _ = writeln!(out, "</linearGradient></defs>");
            let _ = writeln!(
                out,
                r##"<rect x="{x:.2}" y="{y0:.2}" width="12" height="{:.2}" fill="url(#colourbar)" stroke="#000000" stroke-width="0.5"/>"##,
                y1 - y0
            );
            let label = |out: &mut String, y: f64, text: &str| {
                let _ = writeln!(
                    out,
                    r#"<text x="{:.2}" y="{y:.2}" font-family="sans-serif" font-size="11" text-anchor="end">{}</text>"#,
                    x - 4.0,
                    escape(text)
                );
            };
            label(out, y0 + 10.0, &format_value(range.1));
            label(out, y1, &format_value(range.0));
            label(out, y0 - 6.0, name);
        }
        ColourKind::Categorical { names, .. } => {
            for (k, name) in names.iter().enumerate() {
                let y = 28.0 + 16.0 * k as f64;
                let _ = writeln!(
                    out,
                    r##"<rect x="8" y="{y:.2}" width="10" height="10" fill="{}" stroke="#000000" stroke-width="0.5"/>"##,
                    PALETTE[k].hex()
                );
                let _ = writeln!(
                    out,
                    r#"<text x="24" y="{:.2}" font-family="sans-serif" font-size="11">{}</text>"#,
                    y + 9.0,
                    escape(name)
                );
            }
        }
    }
}

/// A legend number: fixed point for ordinary magnitudes, scientific otherwise.
fn format_value(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || (1e-3..1e4).contains(&a) {
        format!("{v:.3}")
    } else {
        format!("{v:.2e}")
    }
}

/// XML text and attribute escaping.
fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            // Control characters other than tab and newlines are not allowed in XML 1.0.
            c if c.is_control() && !matches!(c, '\t' | '\n' | '\r') => {}
            c => out.push(c),
        }
    }
    out
}

/// An RGB picture, row-major from the top-left pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Raster {
    width: u32,
    height: u32,
    pixels: Vec<Rgb>,
}

impl Raster {
    /// Width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// All pixels, row-major from the top left.
    pub fn pixels(&self) -> &[Rgb] {
        &self.pixels
    }

    /// Pixel `(x, y)` (`x` right, `y` down).
    ///
    /// # Panics
    /// If the pixel is outside the picture.
    pub fn pixel(&self, x: u32, y: u32) -> Rgb {
        assert!(
            x < self.width && y < self.height,
            "pixel outside the picture"
        );
        self.pixels[y as usize * self.width as usize + x as usize]
    }

    /// The picture as PNG bytes (8-bit RGB). Errors: [`EnvError::Io`] from the encoder.
    pub fn to_png(&self) -> Result<Vec<u8>, EnvError> {
        let io = |e: png::EncodingError| EnvError::Io {
            file: "<png encoder>".into(),
            message: e.to_string(),
        };
        let mut bytes = Vec::new();
        let mut enc = png::Encoder::new(&mut bytes, self.width, self.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(io)?;
        let data: Vec<u8> = self.pixels.iter().flat_map(|p| p.0).collect();
        writer.write_image_data(&data).map_err(io)?;
        writer.finish().map_err(io)?;
        Ok(bytes)
    }

    /// Writes the PNG to `path` atomically. Errors: [`EnvError::Io`] naming `path`.
    pub fn write_png(&self, path: impl AsRef<Path>) -> Result<(), EnvError> {
        let path = path.as_ref();
        let bytes = self.to_png().map_err(|e| match e {
            EnvError::Io { message, .. } => EnvError::Io {
                file: path.display().to_string(),
                message,
            },
            e => e,
        })?;
        write_atomic(path, &bytes)
    }
}

/// Writes `bytes` to a hidden temporary sibling of `path`, then renames it over `path`; the
/// temporary file is removed on failure.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), EnvError> {
    let io = |message: String| EnvError::Io {
        file: path.display().to_string(),
        message,
    };
    let name = path
        .file_name()
        .ok_or_else(|| io("not a file path".into()))?;
    let tmp = path.with_file_name(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(e.to_string())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn viridis_hits_its_control_points() {
        for (k, c) in VIRIDIS.iter().enumerate() {
            assert_eq!(viridis(k as f64 / 16.0).0, *c, "control point {k}");
        }
        assert_eq!(viridis(-3.0), viridis(0.0));
        assert_eq!(viridis(f64::INFINITY), viridis(1.0));
    }

    #[test]
    fn escape_makes_text_safe() {
        assert_eq!(escape("a<b & \"c\"\u{1}"), "a&lt;b &amp; &quot;c&quot;");
    }

    #[test]
    fn format_value_switches_notation() {
        assert_eq!(format_value(0.5), "0.500");
        assert_eq!(format_value(0.0), "0.000");
        assert_eq!(format_value(12345.0), "1.23e4");
    }

    #[test]
    fn segments_behind_the_eye_are_clipped() {
        let view = RenderView::new(
            Point3::new(0.0, 0.0, 1.0),
            Point3::origin(),
            Vector3::y(),
            1.0,
            11,
            11,
        )
        .unwrap();
        let behind = Vector3::new(0.0, 0.0, -1.0);
        let front = Vector3::new(0.0, 0.0, 1.0);
        assert!(view.project_segment(behind, behind).is_none());
        let [a, b] = view.project_segment(behind, front).unwrap();
        assert!(a[2] > 0.0 && b[2] > 0.0 && a[2].is_finite());
        assert!((b[2] - 1.0).abs() < 1e-12);
    }
}
