//! Pictures of clouds: projection, z-buffer, colour maps, PNG and SVG output, atomic files.

use envs::EnvError;
use envs::grasp::{
    BarrettHand, HandParams, NEAR, PALETTE, PointColours, Polyline, Raster, RenderParams,
    RenderView, Rgb, Scene, hand_polylines, hand_pose, viridis,
};
use nalgebra::{Point3, Vector3};

/// Looking down `−z` from `(0, 0, d)` with `+y` up: camera right is world `+x`.
fn down_view(d: f64, w: u32, h: u32) -> RenderView {
    RenderView::new(
        Point3::new(0.0, 0.0, d),
        Point3::origin(),
        Vector3::y(),
        60f64.to_radians(),
        w,
        h,
    )
    .unwrap()
}

fn flat() -> envs::grasp::ValidRenderParams {
    RenderParams::new().legend(false).check().unwrap()
}

/// CIE L* of an sRGB colour (D65), an independent lightness measure.
fn lightness(c: Rgb) -> f64 {
    let lin = |v: u8| {
        let s = f64::from(v) / 255.0;
        if s <= 0.04045 {
            s / 12.92
        } else {
            ((s + 0.055) / 1.055).powf(2.4)
        }
    };
    let [r, g, b] = c.0.map(lin);
    let y = 0.2126 * r + 0.7152 * g + 0.0722 * b;
    if y > 216.0 / 24389.0 {
        116.0 * y.cbrt() - 16.0
    } else {
        y * 24389.0 / 27.0
    }
}

#[test]
fn the_target_lands_at_the_centre_and_offsets_follow_the_pinhole() {
    let view = down_view(2.0, 101, 81);
    let [x, y, z] = view.project(&Point3::origin()).unwrap();
    assert_eq!((x.floor(), y.floor()), (50.0, 40.0));
    assert!((x - 50.5).abs() < 1e-12 && (y - 40.5).abs() < 1e-12 && (z - 2.0).abs() < 1e-12);
    // F = (H/2)/tan(30°); a point (a, b, 0) at depth 2 lands at (W/2 + F a/2, H/2 − F b/2).
    let f = 40.5 / 30f64.to_radians().tan();
    assert!((view.focal() - f).abs() < 1e-9);
    let [x, y, _] = view.project(&Point3::new(0.3, -0.2, 0.0)).unwrap();
    assert!((x - (50.5 + f * 0.15)).abs() < 1e-9);
    assert!((y - (40.5 + f * 0.1)).abs() < 1e-9);
    // Behind the eye, or on its plane: not projected.
    assert!(view.project(&Point3::new(0.0, 0.0, 3.0)).is_none());
    assert!(
        view.project(&Point3::new(0.1, 0.0, 2.0 - NEAR / 2.0))
            .is_none()
    );
}

#[test]
fn points_behind_the_camera_are_not_drawn() {
    let view = down_view(1.0, 21, 21);
    let pts = [Point3::new(0.0, 0.0, 1.5), Point3::new(0.0, 0.0, 1.0)];
    let colours = PointColours::flags(&[true, true], "no", "yes");
    let scene = Scene::new(&pts, &colours).unwrap();
    let img = flat().raster(&scene, &view);
    assert!(img.pixels().iter().all(|&p| p == Rgb::WHITE));
    let svg = flat().svg(&scene, &view);
    assert_eq!(svg.matches("<circle").count(), 0);
}

#[test]
fn the_nearer_point_wins_the_pixel_in_either_order() {
    let view = down_view(1.0, 21, 21);
    let near = Point3::new(0.0, 0.0, 0.5);
    let far = Point3::new(0.0, 0.0, -0.5);
    for pts in [[near, far], [far, near]] {
        let labels = pts.map(|p| u8::from(p == near)).to_vec();
        let colours = PointColours::categorical(labels, vec!["far".into(), "near".into()]).unwrap();
        let scene = Scene::new(&pts, &colours).unwrap();
        let img = flat().raster(&scene, &view);
        assert_eq!(img.pixel(10, 10), PALETTE[1]);
        // The SVG draws the far one first, so the near one ends on top.
        let svg = flat().svg(&scene, &view);
        let first = svg.find(&PALETTE[0].hex()).unwrap();
        let second = svg.find(&PALETTE[1].hex()).unwrap();
        assert!(first < second);
    }
}

#[test]
fn splats_shrink_with_depth() {
    let view = down_view(1.0, 201, 201);
    let params = RenderParams::new()
        .legend(false)
        .point_radius(0.05)
        .check()
        .unwrap();
    let count = |z: f64| {
        let pts = [Point3::new(0.0, 0.0, z)];
        let colours = PointColours::flags(&[false], "a", "b");
        let img = params.raster(&Scene::new(&pts, &colours).unwrap(), &view);
        img.pixels().iter().filter(|&&p| p != Rgb::WHITE).count() as f64
    };
    // Disc area ∝ (F r / depth)²: half the depth, four times the pixels (within rasterisation).
    let (at1, at05) = (count(0.0), count(0.5));
    assert!(at1 > 50.0);
    assert!((at05 / at1 - 4.0).abs() < 0.4, "{at05} / {at1}");
}

#[test]
fn viridis_endpoints_and_monotone_lightness() {
    assert_eq!(viridis(0.0).hex(), "#440154");
    assert_eq!(viridis(1.0).hex(), "#fde725");
    // The middle: matplotlib's viridis at 0.5 is (0.1287, 0.5633, 0.5512) ≈ (33, 144, 141),
    // within a step of the neighbouring entry of its 256-colour table.
    let Rgb(mid) = viridis(0.5);
    for (got, want) in mid.iter().zip([33u8, 144, 141]) {
        assert!(got.abs_diff(want) <= 2, "{mid:?}");
    }
    // Strictly increasing at the control points; between them, rounding to 8 bits may wobble
    // by a fraction of one quantisation step (about 0.3 in L*).
    for k in 1..=16 {
        let (a, b) = (viridis((k - 1) as f64 / 16.0), viridis(k as f64 / 16.0));
        assert!(lightness(b) > lightness(a) + 2.0, "control point {k}");
    }
    let mut last = lightness(viridis(0.0));
    for k in 1..=256 {
        let l = lightness(viridis(k as f64 / 256.0));
        assert!(l >= last - 0.1, "L* falls at {k}: {last} → {l}");
        last = l;
    }
    assert!(last - lightness(viridis(0.0)) > 70.0);
    assert_eq!(viridis(f64::NAN), Rgb::NAN_GREY);
}

#[test]
fn continuous_colours_span_the_range_and_nan_is_grey() {
    let c = PointColours::continuous(vec![2.0, f64::NAN, 4.0, 3.0], None, "Q").unwrap();
    assert_eq!(c.range(), Some((2.0, 4.0)));
    assert_eq!(c.colour(0), viridis(0.0));
    assert_eq!(c.colour(1), Rgb::NAN_GREY);
    assert_eq!(c.colour(2), viridis(1.0));
    assert_eq!(c.colour(3), viridis(0.5));
    let given = PointColours::continuous(vec![-1.0, 11.0], Some((0.0, 10.0)), "Q").unwrap();
    assert_eq!(
        (given.colour(0), given.colour(1)),
        (viridis(0.0), viridis(1.0))
    );
    assert!(PointColours::continuous(vec![], Some((1.0, 1.0)), "Q").is_err());
    assert!(PointColours::continuous(vec![], Some((0.0, f64::NAN)), "Q").is_err());
    // A NaN point is drawn grey.
    let view = down_view(1.0, 21, 21);
    let pts = [Point3::origin()];
    let colours = PointColours::continuous(vec![f64::NAN], None, "Q").unwrap();
    let img = flat().raster(&Scene::new(&pts, &colours).unwrap(), &view);
    assert_eq!(img.pixel(10, 10), Rgb::NAN_GREY);
}

#[test]
fn categorical_labels_are_checked() {
    assert!(PointColours::categorical(vec![0, 2], vec!["a".into(), "b".into()]).is_err());
    assert!(PointColours::categorical(vec![], vec![]).is_err());
    assert!(PointColours::categorical(vec![], vec!["x".into(); 9]).is_err());
    let c = PointColours::categorical(vec![0, 1], vec!["a".into(), "b".into()]).unwrap();
    assert_eq!((c.colour(0), c.colour(1)), (PALETTE[0], PALETTE[1]));
    let pts = [Point3::origin()];
    assert!(Scene::new(&pts, &c).is_err());
}

#[test]
fn png_round_trip_keeps_every_pixel() {
    let view = down_view(1.0, 64, 48);
    let pts: Vec<Point3<f64>> = (0..40)
        .map(|k| Point3::new(0.01 * k as f64 - 0.2, 0.005 * k as f64 - 0.1, 0.0))
        .collect();
    let values: Vec<f64> = (0..40).map(f64::from).collect();
    let colours = PointColours::continuous(values, None, "k").unwrap();
    let scene = Scene::new(&pts, &colours).unwrap();
    let img = RenderParams::new().check().unwrap().raster(&scene, &view);
    let bytes = img.to_png().unwrap();
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (64, 48));
    assert_eq!(info.color_type, png::ColorType::Rgb);
    let decoded: Vec<u8> = buf[..info.buffer_size()].to_vec();
    let ours: Vec<u8> = img.pixels().iter().flat_map(|p| p.0).collect();
    assert_eq!(decoded, ours);
    assert!(ours.chunks(3).any(|c| c != [255, 255, 255]));
}

/// A tiny XML check: tags balance, attributes are quoted, no bare `&` or `<` in text.
/// Returns the element names in order of opening.
fn xml_elements(s: &str) -> Vec<String> {
    let mut stack: Vec<String> = Vec::new();
    let mut names = Vec::new();
    let mut rest = s;
    while let Some(open) = rest.find('<') {
        let text = &rest[..open];
        assert!(!text.contains('>'), "stray `>` in {text:?}");
        for (i, _) in text.match_indices('&') {
            let ent = &text[i..];
            assert!(
                ["&amp;", "&lt;", "&gt;", "&quot;", "&apos;"]
                    .iter()
                    .any(|e| ent.starts_with(e)),
                "bare & in {text:?}"
            );
        }
        let close = open + rest[open..].find('>').expect("unclosed tag");
        let tag = &rest[open + 1..close];
        rest = &rest[close + 1..];
        assert!(!tag.contains('<'), "`<` inside a tag: {tag}");
        assert_eq!(tag.matches('"').count() % 2, 0, "unbalanced quotes: {tag}");
        if let Some(name) = tag.strip_prefix('/') {
            assert_eq!(
                stack.pop().as_deref(),
                Some(name.trim()),
                "mismatched </{name}>"
            );
            continue;
        }
        let name = tag
            .split(|c: char| c.is_whitespace() || c == '/')
            .next()
            .unwrap()
            .to_string();
        assert!(!name.is_empty());
        names.push(name.clone());
        if !tag.ends_with('/') {
            stack.push(name);
        }
    }
    assert!(stack.is_empty(), "unclosed elements {stack:?}");
    assert!(rest.trim().is_empty());
    names
}

#[test]
fn svg_is_well_formed_with_one_circle_per_visible_point() {
    let view = down_view(1.0, 120, 90);
    let pts = [
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(0.05, 0.0, 0.0),
        Point3::new(0.0, 0.05, 0.0),
        Point3::new(0.0, 0.0, 2.0), // behind the eye
        Point3::new(5.0, 0.0, 0.0), // far outside the picture
    ];
    let colours = PointColours::categorical(
        vec![0, 1, 1, 0, 0],
        vec!["body".into(), "handle <&>".into()],
    )
    .unwrap();
    let axis = Polyline::new(
        vec![Point3::new(-0.1, 0.0, 0.0), Point3::new(0.1, 0.0, 0.0)],
        Rgb::BLACK,
        2.0,
    );
    let ring = Polyline::circle(Point3::origin(), Vector3::z(), 0.1, 12, Rgb::BLACK, 1.0)
        .unwrap()
        .on_top();
    let scene = Scene::new(&pts, &colours)
        .unwrap()
        .with_overlays([axis, ring])
        .unwrap()
        .with_title("mug \"A\" & <handle>");
    let svg = RenderParams::new().check().unwrap().svg(&scene, &view);
    let names = xml_elements(&svg);
    let count = |n: &str| names.iter().filter(|m| *m == n).count();
    assert_eq!(names[0], "svg");
    assert_eq!(count("circle"), 3);
    assert_eq!(count("line"), 1);
    assert_eq!(count("polyline"), 1);
    assert_eq!(count("title"), 1);
    // Background and two swatches.
    assert_eq!(count("rect"), 3);
    assert!(svg.contains("mug &quot;A&quot; &amp; &lt;handle&gt;"));
    // The on-top ring has its 13 vertices.
    let ring_line = svg.lines().find(|l| l.starts_with("<polyline")).unwrap();
    let points = ring_line.split('"').nth(1).unwrap();
    assert_eq!(points.split(' ').count(), 13);
    // A continuous colouring has a gradient bar instead.
    let colours = PointColours::continuous(vec![1.0; 5], None, "Q").unwrap();
    let scene = Scene::new(&pts, &colours).unwrap();
    let svg = RenderParams::new().check().unwrap().svg(&scene, &view);
    let names = xml_elements(&svg);
    assert_eq!(names.iter().filter(|m| *m == "stop").count(), 17);
    assert_eq!(names.iter().filter(|m| *m == "linearGradient").count(), 1);
}

#[test]
fn lines_are_hidden_by_nearer_points_unless_on_top() {
    let view = down_view(1.0, 41, 41);
    let pts = [Point3::new(0.0, 0.0, 0.5)];
    let colours = PointColours::flags(&[false], "a", "b");
    let params = RenderParams::new()
        .legend(false)
        .point_radius(0.05)
        .check()
        .unwrap();
    let line = Polyline::new(
        vec![Point3::new(-0.6, 0.0, 0.0), Point3::new(0.6, 0.0, 0.0)],
        Rgb::BLACK,
        1.0,
    );
    for (l, centre) in [(line.clone(), PALETTE[0]), (line.on_top(), Rgb::BLACK)] {
        let scene = Scene::new(&pts, &colours)
            .unwrap()
            .with_overlays([l])
            .unwrap();
        let img = params.raster(&scene, &view);
        assert_eq!(img.pixel(20, 20), centre);
        // Away from the splat the line shows either way.
        assert_eq!(img.pixel(3, 20), Rgb::BLACK);
        assert_eq!(img.pixel(3, 10), Rgb::WHITE);
    }
    // A segment from behind the eye to the front is clipped, not dropped or wrapped.
    let through = Polyline::new(
        vec![Point3::new(0.0, 0.1, 2.0), Point3::new(0.0, 0.1, 0.0)],
        Rgb::BLACK,
        1.0,
    );
    let none = PointColours::flags(&[], "a", "b");
    let scene = Scene::new(&[], &none)
        .unwrap()
        .with_overlays([through])
        .unwrap();
    let img = params.raster(&scene, &view);
    let [_, y, _] = view.project(&Point3::new(0.0, 0.1, 0.0)).unwrap();
    assert_eq!(img.pixel(20, y as u32), Rgb::BLACK);
    assert_eq!(img.pixel(20, 0), Rgb::BLACK);
    assert_eq!(img.pixel(20, 40), Rgb::WHITE);
}

#[test]
fn framing_keeps_the_whole_cloud_in_the_picture() {
    let pts: Vec<Point3<f64>> = (0..200)
        .map(|k| {
            let t = k as f64 * 0.731;
            Point3::new(
                0.3 + 0.1 * t.cos(),
                -0.2 + 0.05 * (2.0 * t).sin(),
                0.8 + 0.12 * (0.5 * t).cos(),
            )
        })
        .collect();
    for (d, w, h) in [
        (Vector3::new(1.0, 0.3, 0.5), 160, 90),
        (Vector3::z(), 90, 160),
    ] {
        let view = RenderView::framing(&pts, d, 45f64.to_radians(), w, h).unwrap();
        for p in &pts {
            let [x, y, _] = view.project(p).unwrap();
            assert!(x >= 0.0 && x < f64::from(w) && y >= 0.0 && y < f64::from(h));
        }
        let near = RenderView::look_at_cloud(&pts, d, 0.5, 45f64.to_radians(), w, h).unwrap();
        assert!(((near.eye() - near.target()).norm() - 0.5).abs() < 1e-12);
        assert!((near.eye() - near.target()).normalize().dot(&d.normalize()) > 1.0 - 1e-12);
    }
    assert!(RenderView::framing(&[], Vector3::x(), 1.0, 10, 10).is_err());
}

#[test]
fn invalid_views_and_params_are_errors() {
    let o = Point3::origin();
    let e = Point3::new(0.0, 0.0, 1.0);
    assert!(RenderView::new(o, o, Vector3::y(), 1.0, 10, 10).is_err());
    assert!(RenderView::new(e, o, Vector3::z(), 1.0, 10, 10).is_err());
    assert!(RenderView::new(e, o, Vector3::y(), 0.0, 10, 10).is_err());
    assert!(RenderView::new(e, o, Vector3::y(), 3.2, 10, 10).is_err());
    assert!(RenderView::new(e, o, Vector3::y(), 1.0, 0, 10).is_err());
    assert!(RenderView::look_at_cloud(&[o], Vector3::zeros(), 1.0, 1.0, 10, 10).is_err());
    assert!(RenderParams::new().point_radius(0.0).check().is_err());
    assert!(RenderParams::new().ambient(1.5).check().is_err());
    assert!(RenderParams::new().max_splat_px(f64::NAN).check().is_err());
    let colours = PointColours::flags(&[], "a", "b");
    let bad = Polyline::new(vec![o, e], Rgb::BLACK, 0.0);
    assert!(
        Scene::new(&[], &colours)
            .unwrap()
            .with_overlays([bad])
            .is_err()
    );
    let wide = Polyline::new(vec![o, e], Rgb::BLACK, 65.0);
    assert!(
        Scene::new(&[], &colours)
            .unwrap()
            .with_overlays([wide])
            .is_err()
    );
    assert!(
        Scene::new(&[], &colours)
            .unwrap()
            .with_normals(Some(&[Vector3::z()][..]))
            .is_err()
    );
}

#[test]
fn shading_darkens_points_seen_edge_on() {
    let view = down_view(1.0, 21, 21);
    let pts = [Point3::origin()];
    let colours = PointColours::flags(&[true], "a", "b");
    let params = RenderParams::new()
        .legend(false)
        .ambient(0.5)
        .check()
        .unwrap();
    let shade = |n: Vector3<f64>| {
        let normals = [n];
        let scene = Scene::new(&pts, &colours)
            .unwrap()
            .with_normals(Some(&normals))
            .unwrap();
        params.raster(&scene, &view).pixel(10, 10)
    };
    assert_eq!(shade(Vector3::z()), PALETTE[1]);
    assert_eq!(shade(-Vector3::z()), PALETTE[1]);
    let [r, g, b] = PALETTE[1].0.map(|c| (f64::from(c) * 0.5).round() as u8);
    assert_eq!(shade(Vector3::x()), Rgb([r, g, b]));
}

#[test]
fn hands_draw_three_fingers_and_the_palm() {
    let hand: BarrettHand = HandParams::default().check().unwrap();
    let pose = hand_pose(&Point3::origin(), &Vector3::z(), 0.0).unwrap();
    let lines = hand_polylines(&hand, &pose, 0.0, &Default::default(), Rgb::BLACK, 1.0).unwrap();
    assert_eq!(lines.len(), 4);
    assert!(lines[..3].iter().all(|l| l.points.len() == 10));
    let palm = &lines[3];
    assert_eq!(palm.points.first(), palm.points.last());
    let r = hand.palm().radius;
    assert!(
        palm.points
            .iter()
            .all(|p| ((p - pose.translation.vector).coords.norm() - r).abs() < 1e-12)
    );
}

#[test]
fn files_are_written_atomically_with_typed_errors() {
    let dir = tempfile::tempdir().unwrap();
    let view = down_view(1.0, 16, 12);
    let pts = [Point3::origin()];
    let colours = PointColours::flags(&[true], "a", "b");
    let scene = Scene::new(&pts, &colours).unwrap();
    let params = flat();
    let png_path = dir.path().join("cloud.png");
    let svg_path = dir.path().join("cloud.svg");
    params.write_png(&scene, &view, &png_path).unwrap();
    params.write_svg(&scene, &view, &svg_path).unwrap();
    // Twice: the rename replaces the first file.
    params.write_png(&scene, &view, &png_path).unwrap();
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["cloud.png", "cloud.svg"]);
    let raster: Raster = params.raster(&scene, &view);
    assert_eq!(std::fs::read(&png_path).unwrap(), raster.to_png().unwrap());
    assert_eq!(
        std::fs::read_to_string(&svg_path).unwrap(),
        params.svg(&scene, &view)
    );
    let missing = dir.path().join("no such folder").join("cloud.png");
    match params.write_png(&scene, &view, &missing) {
        Err(EnvError::Io { file, .. }) => assert!(file.contains("no such folder")),
        other => panic!("expected an Io error, got {other:?}"),
    }
    match params.write_svg(&scene, &view, missing.with_extension("svg")) {
        Err(EnvError::Io { file, .. }) => assert!(file.ends_with("cloud.svg")),
        other => panic!("expected an Io error, got {other:?}"),
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]

    /// From any direction, a framed cloud projects inside the picture, and the pixel under
    /// every point is painted (by it or by a nearer point), never left as background.
    #[test]
    fn every_framed_point_paints_its_pixel(
        coords in proptest::collection::vec(
            (-0.2f64..0.2, -0.2f64..0.2, -0.2f64..0.2), 1..40),
        d in (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0),
        fov_deg in 20.0f64..90.0,
    ) {
        let d = Vector3::new(d.0, d.1, d.2);
        proptest::prop_assume!(d.norm() > 0.1);
        let pts: Vec<Point3<f64>> = coords.iter().map(|&(x, y, z)| Point3::new(x, y, z)).collect();
        let view = RenderView::framing(&pts, d, fov_deg.to_radians(), 48, 36).unwrap();
        let colours = PointColours::flags(&vec![true; pts.len()], "a", "b");
        let scene = Scene::new(&pts, &colours).unwrap();
        let img = flat().raster(&scene, &view);
        for p in &pts {
            let [x, y, _] = view.project(p).unwrap();
            proptest::prop_assert!((0.0..48.0).contains(&x) && (0.0..36.0).contains(&y));
            proptest::prop_assert_eq!(img.pixel(x as u32, y as u32), PALETTE[1]);
        }
    }
}
