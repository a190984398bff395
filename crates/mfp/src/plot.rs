//! Line charts of learning curves: the mean over trials of each method against the episode
//! count, with a band of ±1 standard error, several series, axes with ticks and labels, a
//! legend and a title (the paper's Figure 1 and the gridworld regret curves).
//!
//! # Choices
//! - **No plotting crate.** The SVG is written by hand and the PNG is rasterised here: the
//!   pictures need lines, translucent polygons, axis lines and short labels, which is less code
//!   than configuring a plotting crate without system fonts.
//! - **Colours.** The Okabe–Ito palette ([`envs::grasp::PALETTE`], legible under the common
//!   colour-vision deficiencies), in series order with its yellow, the weakest on white, last;
//!   from the ninth series on the colours repeat with dashed lines, so every series stays
//!   distinguishable.
//! - **Bands.** Mean ± 1 standard error, filled at 20 % opacity under the mean line (the line
//!   is drawn over every band, so a wide band never hides another method's mean).
//! - **Axes.** Both ranges cover every point of every band (the vertical one with a 2 %
//!   margin, so that a line on a round value is not drawn on the frame); ticks are "nice"
//!   (1, 2 or 5 × 10ᵏ, about eight per axis) and the range is widened to whole ticks. A
//!   constant series gets a range of ±0.5 around its value (±10 % of it when that is larger).
//! - **Text in the PNG.** Drawn with a built-in 5 × 7 bitmap font (digits, upper-case letters
//!   — lower case is drawn in capitals — and the punctuation of numbers and method names, plus
//!   `±`, `×`, `ε`, `λ`); any other character leaves a blank. At heights of 600 px and more the
//!   glyphs are doubled. The SVG keeps the exact text in a sans-serif font.
//! - **Errors, not panics.** A chart with no series, a series with no points, arrays of
//!   different lengths, a negative standard error or any non-finite number is a [`PlotError`].
//! - **Files.** [`Chart::write`] writes `<stem>.svg` (800 × 500) and `<stem>.png`
//!   (1200 × 750) atomically (a temporary file in the same folder, then a rename; see
//!   [`crate::commands::write_atomic`]).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use envs::grasp::{PALETTE, Rgb};

use crate::commands::{CliError, write_atomic};

/// Why a chart cannot be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// The chart has no series.
    #[error("a chart needs at least one series")]
    NoSeries,
    /// A series has no points.
    #[error("series `{series}` has no points")]
    EmptySeries {
        /// The series.
        series: String,
    },
    /// A series' arrays differ in length.
    #[error("series `{series}`: {what} has {got} values, expected {expected} (one per x)")]
    LengthMismatch {
        /// The series.
        series: String,
        /// Which array.
        what: &'static str,
        /// The number of x values.
        expected: usize,
        /// Its length.
        got: usize,
    },
    /// A value is NaN or infinite.
    #[error("series `{series}`: {what}[{index}] = {value} is not finite")]
    NonFinite {
        /// The series.
        series: String,
        /// Which array.
        what: &'static str,
        /// Where.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A standard error is negative.
    #[error("series `{series}`: stderr[{index}] = {value} is negative")]
    NegativeStderr {
        /// The series.
        series: String,
        /// Where.
        index: usize,
        /// The value.
        value: f64,
    },
    /// The picture size is outside what the layout supports.
    #[error("picture size {width} × {height} is outside 240..=8192 × 160..=8192")]
    Size {
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
    },
    /// The PNG encoder failed.
    #[error("PNG encoder: {0}")]
    Encode(String),
}

impl From<PlotError> for CliError {
    fn from(e: PlotError) -> Self {
        CliError::Plot(e)
    }
}

/// One curve: a mean and its standard error at each x.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// Abscissae (episode numbers), increasing.
    pub x: Vec<f64>,
    /// The mean at each x.
    pub mean: Vec<f64>,
    /// The standard error of the mean at each x (0 for no band).
    pub stderr: Vec<f64>,
}

impl Series {
    /// A series from its parts (checked when the chart is drawn).
    pub fn new(name: impl Into<String>, x: Vec<f64>, mean: Vec<f64>, stderr: Vec<f64>) -> Self {
        Series {
            name: name.into(),
            x,
            mean,
            stderr,
        }
    }

    fn check(&self) -> Result<(), PlotError> {
        let n = self.x.len();
        if n == 0 {
            return Err(PlotError::EmptySeries {
                series: self.name.clone(),
            });
        }
        for (what, v) in [("mean", &self.mean), ("stderr", &self.stderr)] {
            if v.len() != n {
                return Err(PlotError::LengthMismatch {
                    series: self.name.clone(),
                    what,
                    expected: n,
                    got: v.len(),
                });
            }
        }
        for (what, v) in [
            ("x", &self.x),
            ("mean", &self.mean),
            ("stderr", &self.stderr),
        ] {
            if let Some((index, &value)) = v.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(PlotError::NonFinite {
                    series: self.name.clone(),
                    what,
                    index,
                    value,
                });
            }
        }
        if let Some((index, &value)) = self.stderr.iter().enumerate().find(|(_, s)| **s < 0.0) {
            return Err(PlotError::NegativeStderr {
                series: self.name.clone(),
                index,
                value,
            });
        }
        Ok(())
    }
}

/// A line chart: title, axis labels and series (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct Chart {
    /// Title above the plot.
    pub title: String,
    /// Label of the horizontal axis.
    pub x_label: String,
    /// Label of the vertical axis.
    pub y_label: String,
    /// The curves, in legend order.
    pub series: Vec<Series>,
}

/// Width of the SVG that [`Chart::write`] writes.
pub const SVG_SIZE: (u32, u32) = (800, 500);
/// Size of the PNG that [`Chart::write`] writes.
pub const PNG_SIZE: (u32, u32) = (1200, 750);

/// Axis range and ticks.
#[derive(Debug, Clone, PartialEq)]
struct Axis {
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
    decimals: usize,
}

impl Axis {
    /// A "nice" axis over `[lo, hi]`: about eight ticks at 1, 2 or 5 × 10ᵏ, widened to whole
    /// ticks; a degenerate range is opened around its value.
    fn nice(lo: f64, hi: f64) -> Axis {
        let (mut lo, mut hi) = (lo, hi);
        if hi - lo <= 1e-12 * lo.abs().max(hi.abs()).max(1e-300) {
            let half = (0.1 * lo.abs()).max(0.5);
            lo -= half;
            hi += half;
        }
        let raw = (hi - lo) / 8.0;
        let mag = 10f64.powf(raw.log10().floor());
        let step = [1.0, 2.0, 5.0, 10.0]
            .into_iter()
            .map(|m| m * mag)
            .find(|s| *s >= raw)
            .unwrap_or(10.0 * mag);
        let (a, b) = ((lo / step).floor(), (hi / step).ceil());
        let ticks: Vec<f64> = (0..=((b - a) as i64))
            .map(|k| (a + k as f64) * step)
            .collect();
        let decimals = (-step.log10().floor()).max(0.0) as usize;
        Axis {
            lo: a * step,
            hi: b * step,
            ticks,
            decimals,
        }
    }

    fn label(&self, v: f64) -> String {
        let s = format!("{:.*}", self.decimals, v);
        // "-0.0" reads as a sign error on an axis.
        if s.trim_start_matches('-')
            .chars()
            .all(|c| c == '0' || c == '.')
        {
            s.trim_start_matches('-').to_string()
        } else {
            s
        }
    }
}

/// The part of the layout that both chart types share: the plot area, the vertical axis and
/// the text metrics. The left margin holds the rotated y label and the widest tick label, the
/// right one the legend (swatch, gap, longest name; at most a third of the width), the top
/// one the title, and the bottom one `bottom_lines` lines of text for what the chart writes
/// under its horizontal axis.
#[derive(Debug, Clone, PartialEq)]
struct Frame {
    height: f64,
    /// Plot area: left, right, top, bottom.
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    y: Axis,
    /// Character advance and line height of the text.
    char_w: f64,
    line_h: f64,
}

impl Frame {
    fn new<'a>(
        legend: impl Iterator<Item = &'a str>,
        y: Axis,
        (width, height): (u32, u32),
        (char_w, line_h): (f64, f64),
        bottom_lines: f64,
    ) -> Frame {
        let (width, height) = (f64::from(width), f64::from(height));
        let longest = legend.map(|name| name.chars().count()).max().unwrap_or(0) as f64;
        let tick_chars = y
            .ticks
            .iter()
            .map(|&t| y.label(t).chars().count())
            .max()
            .unwrap_or(1) as f64;
        let legend_w = (3.0 * char_w + 8.0 + longest * char_w + 16.0).min(width / 3.0);
        Frame {
            height,
            x0: 2.0 * line_h + tick_chars * char_w + 8.0,
            x1: width - legend_w - 8.0,
            y0: 2.2 * line_h,
            y1: height - bottom_lines * line_h,
            y,
            char_w,
            line_h,
        }
    }

    fn py(&self, y: f64) -> f64 {
        self.y1 - (y - self.y.lo) / (self.y.hi - self.y.lo) * (self.y1 - self.y0)
    }

    /// Top-left corner of legend entry `k` (swatch, then text).
    fn legend_at(&self, k: usize) -> (f64, f64) {
        (self.x1 + 16.0, self.y0 + 4.0 + k as f64 * 1.5 * self.line_h)
    }
}

/// Where everything goes, in pixels, for a picture of a given size and character cell.
#[derive(Debug, Clone, PartialEq)]
struct Layout {
    frame: Frame,
    x: Axis,
}

impl Layout {
    fn new(chart: &Chart, width: u32, height: u32, char_w: f64, line_h: f64) -> Layout {
        let (mut xlo, mut xhi, mut ylo, mut yhi) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for s in &chart.series {
            for i in 0..s.x.len() {
                xlo = xlo.min(s.x[i]);
                xhi = xhi.max(s.x[i]);
                ylo = ylo.min(s.mean[i] - s.stderr[i]);
                yhi = yhi.max(s.mean[i] + s.stderr[i]);
            }
        }
        // A 2 % margin, so that a curve on a round value (a flat reference at 0.8) is not
        // drawn on the frame.
        let pad = 0.02 * (yhi - ylo);
        let (x, y) = (Axis::nice(xlo, xhi), Axis::nice(ylo - pad, yhi + pad));
        let names = chart.series.iter().map(|s| s.name.as_str());
        // Three lines under the plot: tick labels and the axis label.
        let frame = Frame::new(names, y, (width, height), (char_w, line_h), 3.4);
        Layout { frame, x }
    }

    fn px(&self, x: f64) -> f64 {
        let f = &self.frame;
        f.x0 + (x - self.x.lo) / (self.x.hi - self.x.lo) * (f.x1 - f.x0)
    }

    /// The band of a series as a closed polygon: the upper edge forwards, the lower backwards.
    fn band(&self, s: &Series) -> Vec<(f64, f64)> {
        let f = &self.frame;
        let upper = (0..s.x.len()).map(|i| (self.px(s.x[i]), f.py(s.mean[i] + s.stderr[i])));
        let lower = (0..s.x.len())
            .rev()
            .map(|i| (self.px(s.x[i]), f.py(s.mean[i] - s.stderr[i])));
        upper.chain(lower).collect()
    }

    fn line(&self, s: &Series) -> Vec<(f64, f64)> {
        (0..s.x.len())
            .map(|i| (self.px(s.x[i]), self.frame.py(s.mean[i])))
            .collect()
    }
}

/// Text metrics and stroke widths of a PNG of a given height: the 5 × 7 font in a 6 × 10
/// cell, doubled from 600 px on.
struct Raster {
    scale: u32,
    char_w: f64,
    line_h: f64,
    glyph_h: f64,
    tick: f64,
    line_w: f64,
}

impl Raster {
    fn for_height(height: u32) -> Raster {
        let scale = if height >= 600 { 2 } else { 1 };
        Raster {
            scale,
            char_w: f64::from(6 * scale),
            line_h: f64::from(10 * scale),
            glyph_h: f64::from(7 * scale),
            tick: 5.0 * f64::from(scale),
            line_w: f64::from(scale),
        }
    }

    fn text_w(&self, text: &str) -> f64 {
        text.chars().count() as f64 * self.char_w
    }
}

/// The SVG prologue: the document, a white background and the title centred over the plot.
fn svg_open(o: &mut String, f: &Frame, (width, height): (u32, u32), title: &str) {
    // Writing into a String cannot fail.
    let _ = writeln!(
        o,
        r#"<?xml version="1.0" encoding="UTF-8"?>
<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="12">
<rect x="0" y="0" width="{width}" height="{height}" fill="white"/>
<text x="{:.1}" y="{:.1}" font-size="15" text-anchor="middle">{}</text>"#,
        0.5 * (f.x0 + f.x1),
        1.3 * f.line_h,
        escape(title)
    );
}

/// The grid group: vertical lines at the pixel abscissae `xs`, horizontal ones at the y ticks.
fn svg_grid(o: &mut String, f: &Frame, xs: &[f64]) {
    o.push_str("<g class=\"grid\" stroke=\"#e0e0e0\" stroke-width=\"1\">\n");
    for &x in xs {
        let _ = writeln!(
            o,
            r#"<line x1="{x:.2}" y1="{:.2}" x2="{x:.2}" y2="{:.2}"/>"#,
            f.y0, f.y1
        );
    }
    for &t in &f.y.ticks {
        let y = f.py(t);
        let _ = writeln!(
            o,
            r#"<line x1="{:.2}" y1="{y:.2}" x2="{:.2}" y2="{y:.2}"/>"#,
            f.x0, f.x1
        );
    }
}

/// Closes the chart's own group, then the axes group: the bottom and left axis lines, tick
/// marks at the pixel abscissae `xs` and at the y ticks; opens the labels group.
fn svg_axes(o: &mut String, f: &Frame, xs: &[f64]) {
    o.push_str("</g>\n<g class=\"axes\" stroke=\"black\" stroke-width=\"1\">\n");
    let _ = writeln!(
        o,
        r#"<line x1="{0:.2}" y1="{1:.2}" x2="{2:.2}" y2="{1:.2}"/>
<line x1="{0:.2}" y1="{1:.2}" x2="{0:.2}" y2="{3:.2}"/>"#,
        f.x0, f.y1, f.x1, f.y0
    );
    for &x in xs {
        let _ = writeln!(
            o,
            r#"<line x1="{x:.2}" y1="{:.2}" x2="{x:.2}" y2="{:.2}"/>"#,
            f.y1,
            f.y1 + 5.0
        );
    }
    for &t in &f.y.ticks {
        let y = f.py(t);
        let _ = writeln!(
            o,
            r#"<line x1="{:.2}" y1="{y:.2}" x2="{:.2}" y2="{y:.2}"/>"#,
            f.x0 - 5.0,
            f.x0
        );
    }
    o.push_str("</g>\n<g class=\"labels\">\n");
}

/// The y tick labels and both axis labels (the vertical one rotated), closing the labels group.
fn svg_axis_labels(o: &mut String, f: &Frame, x_label: &str, y_label: &str) {
    for &t in &f.y.ticks {
        let _ = writeln!(
            o,
            r#"<text x="{:.2}" y="{:.2}" text-anchor="end">{}</text>"#,
            f.x0 - 8.0,
            f.py(t) + 4.0,
            f.y.label(t)
        );
    }
    let _ = writeln!(
        o,
        r#"<text x="{:.2}" y="{:.2}" text-anchor="middle">{}</text>
<text x="{:.2}" y="{:.2}" text-anchor="middle" transform="rotate(-90 {:.2} {:.2})">{}</text>"#,
        0.5 * (f.x0 + f.x1),
        f.height - 0.8 * f.line_h,
        escape(x_label),
        f.line_h,
        0.5 * (f.y0 + f.y1),
        f.line_h,
        0.5 * (f.y0 + f.y1),
        escape(y_label)
    );
    o.push_str("</g>\n");
}

/// The legend group and the end of the document: per entry the chart's swatch (an SVG element
/// from `swatch(k, (x, y))`, the entry's top-left corner), then its name.
fn svg_legend<'a>(
    o: &mut String,
    f: &Frame,
    names: impl Iterator<Item = &'a str>,
    swatch: impl Fn(usize, (f64, f64)) -> String,
) {
    o.push_str("<g class=\"legend\">\n");
    for (k, name) in names.enumerate() {
        let (x, y) = f.legend_at(k);
        let _ = writeln!(
            o,
            r#"{}
<text x="{:.2}" y="{:.2}">{}</text>"#,
            swatch(k, (x, y)),
            x + 3.0 * f.char_w + 6.0,
            y + 0.5 * f.line_h + 4.0,
            escape(name)
        );
    }
    o.push_str("</g>\n</svg>\n");
}

/// The PNG grid: vertical lines at the pixel abscissae `xs`, horizontal ones at the y ticks.
fn png_grid(c: &mut Canvas, f: &Frame, r: &Raster, xs: &[f64]) {
    let grey = Rgb([0xe0, 0xe0, 0xe0]);
    for &x in xs {
        c.stroke(&[(x, f.y0), (x, f.y1)], r.line_w, grey, false);
    }
    for &t in &f.y.ticks {
        let y = f.py(t);
        c.stroke(&[(f.x0, y), (f.x1, y)], r.line_w, grey, false);
    }
}

/// The PNG axes: the left and bottom lines, tick marks with centred labels under the pixel
/// abscissae of `x_ticks`, and the y ticks with right-aligned labels.
fn png_axes(c: &mut Canvas, f: &Frame, r: &Raster, x_ticks: &[(f64, String)]) {
    c.stroke(
        &[(f.x0, f.y0), (f.x0, f.y1), (f.x1, f.y1)],
        r.line_w,
        Rgb::BLACK,
        false,
    );
    for (x, text) in x_ticks {
        let x = *x;
        c.stroke(
            &[(x, f.y1), (x, f.y1 + r.tick)],
            r.line_w,
            Rgb::BLACK,
            false,
        );
        let w = r.text_w(text);
        c.text(text, x - 0.5 * w, f.y1 + r.tick + 4.0, r.scale, Rgb::BLACK);
    }
    for &t in &f.y.ticks {
        let y = f.py(t);
        c.stroke(
            &[(f.x0 - r.tick, y), (f.x0, y)],
            r.line_w,
            Rgb::BLACK,
            false,
        );
        let text = f.y.label(t);
        c.text(
            &text,
            f.x0 - r.tick - 4.0 - r.text_w(&text),
            y - 0.5 * r.glyph_h,
            r.scale,
            Rgb::BLACK,
        );
    }
}

/// The PNG title and axis labels, centred on the plot (the vertical one written upwards).
fn png_titles(c: &mut Canvas, f: &Frame, r: &Raster, [title, x_label, y_label]: [&str; 3]) {
    c.text(
        title,
        0.5 * (f.x0 + f.x1 - r.text_w(title)),
        0.6 * f.line_h,
        r.scale,
        Rgb::BLACK,
    );
    c.text(
        x_label,
        0.5 * (f.x0 + f.x1 - r.text_w(x_label)),
        f.height - 1.5 * f.line_h,
        r.scale,
        Rgb::BLACK,
    );
    c.text_up(
        y_label,
        0.4 * f.line_h,
        0.5 * (f.y0 + f.y1 + r.text_w(y_label)),
        r.scale,
        Rgb::BLACK,
    );
}

/// The PNG legend: per entry the chart's swatch (drawn by `swatch(canvas, k, (x, y))` at the
/// entry's top-left corner), then its name.
fn png_legend<'a>(
    c: &mut Canvas,
    f: &Frame,
    r: &Raster,
    names: impl Iterator<Item = &'a str>,
    swatch: impl Fn(&mut Canvas, usize, (f64, f64)),
) {
    for (k, name) in names.enumerate() {
        let (x, y) = f.legend_at(k);
        swatch(c, k, (x, y));
        let mid = y + 0.5 * f.line_h;
        c.text(
            name,
            x + 4.0 * r.char_w,
            mid - 0.5 * r.glyph_h,
            r.scale,
            Rgb::BLACK,
        );
    }
}

/// The order in which series take the palette's colours: its yellow, the weakest on white,
/// last (after black).
const COLOUR_ORDER: [usize; 8] = [0, 1, 2, 3, 4, 5, 7, 6];

/// The colour and dash of series `k`.
fn style(k: usize) -> (Rgb, bool) {
    (
        PALETTE[COLOUR_ORDER[k % COLOUR_ORDER.len()]],
        k >= COLOUR_ORDER.len(),
    )
}

fn check_size(width: u32, height: u32) -> Result<(), PlotError> {
    if !(240..=8192).contains(&width) || !(160..=8192).contains(&height) {
        return Err(PlotError::Size { width, height });
    }
    Ok(())
}

impl Chart {
    /// A chart without series.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Chart {
        Chart {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
        }
    }

    /// Adds a series.
    pub fn with_series(mut self, series: Series) -> Chart {
        self.series.push(series);
        self
    }

    /// Checks every series (see [`PlotError`]).
    pub fn check(&self) -> Result<(), PlotError> {
        if self.series.is_empty() {
            return Err(PlotError::NoSeries);
        }
        self.series.iter().try_for_each(Series::check)
    }

    /// The chart as SVG text: per series one `<polygon class="band">` and one
    /// `<path class="line">`, drawn bands first.
    pub fn svg(&self, width: u32, height: u32) -> Result<String, PlotError> {
        self.check()?;
        check_size(width, height)?;
        let l = Layout::new(self, width, height, 7.0, 14.0);
        let f = &l.frame;
        let xs: Vec<f64> = l.x.ticks.iter().map(|&t| l.px(t)).collect();
        let mut o = String::new();
        svg_open(&mut o, f, (width, height), &self.title);
        svg_grid(&mut o, f, &xs);
        o.push_str("</g>\n<g class=\"bands\" stroke=\"none\" fill-opacity=\"0.2\">\n");
        for (k, s) in self.series.iter().enumerate() {
            let points: Vec<String> = l
                .band(s)
                .iter()
                .map(|(x, y)| format!("{x:.2},{y:.2}"))
                .collect();
            let _ = writeln!(
                o,
                r#"<polygon class="band" fill="{}" points="{}"/>"#,
                style(k).0.hex(),
                points.join(" ")
            );
        }
        o.push_str("</g>\n<g class=\"lines\" fill=\"none\" stroke-width=\"2\" stroke-linejoin=\"round\">\n");
        for (k, s) in self.series.iter().enumerate() {
            let (colour, dashed) = style(k);
            let mut d = String::new();
            for (i, (x, y)) in l.line(s).iter().enumerate() {
                let _ = write!(d, "{}{x:.2},{y:.2}", if i == 0 { "M" } else { " L" });
            }
            let _ = writeln!(
                o,
                r#"<path class="line" stroke="{}"{} d="{d}"><title>{}</title></path>"#,
                colour.hex(),
                svg_dash(dashed),
                escape(&s.name)
            );
        }
        svg_axes(&mut o, f, &xs);
        for (&t, &x) in l.x.ticks.iter().zip(&xs) {
            let _ = writeln!(
                o,
                r#"<text x="{x:.2}" y="{:.2}" text-anchor="middle">{}</text>"#,
                f.y1 + 5.0 + f.line_h,
                l.x.label(t)
            );
        }
        svg_axis_labels(&mut o, f, &self.x_label, &self.y_label);
        let names = self.series.iter().map(|s| s.name.as_str());
        svg_legend(&mut o, f, names, |k, (x, y)| {
            let (colour, dashed) = style(k);
            let mid = y + 0.5 * f.line_h;
            format!(
                r#"<line x1="{x:.2}" y1="{mid:.2}" x2="{:.2}" y2="{mid:.2}" stroke="{}" stroke-width="2"{}/>"#,
                x + 3.0 * f.char_w,
                colour.hex(),
                svg_dash(dashed)
            )
        });
        Ok(o)
    }

    /// The chart as PNG bytes (8-bit RGB), rasterised here (see the module documentation).
    pub fn png(&self, width: u32, height: u32) -> Result<Vec<u8>, PlotError> {
        self.check()?;
        check_size(width, height)?;
        let r = Raster::for_height(height);
        let l = Layout::new(self, width, height, r.char_w, r.line_h);
        let f = &l.frame;
        let mut c = Canvas::new(width as usize, height as usize);
        let x_ticks: Vec<(f64, String)> =
            l.x.ticks.iter().map(|&t| (l.px(t), l.x.label(t))).collect();
        let xs: Vec<f64> = x_ticks.iter().map(|(x, _)| *x).collect();
        png_grid(&mut c, f, &r, &xs);
        for (k, s) in self.series.iter().enumerate() {
            c.fill_polygon(&l.band(s), style(k).0, 0.2);
        }
        for (k, s) in self.series.iter().enumerate() {
            let (colour, dashed) = style(k);
            c.stroke(&l.line(s), 2.0 * f64::from(r.scale), colour, dashed);
        }
        png_axes(&mut c, f, &r, &x_ticks);
        png_titles(&mut c, f, &r, [&self.title, &self.x_label, &self.y_label]);
        let names = self.series.iter().map(|s| s.name.as_str());
        png_legend(&mut c, f, &r, names, |c, k, (x, y)| {
            let (colour, dashed) = style(k);
            let mid = y + 0.5 * f.line_h;
            c.stroke(
                &[(x, mid), (x + 3.0 * r.char_w, mid)],
                2.0 * f64::from(r.scale),
                colour,
                dashed,
            );
        });
        c.to_png()
    }

    /// Writes `<stem>.svg` ([`SVG_SIZE`]) and `<stem>.png` ([`PNG_SIZE`]) into `dir`,
    /// atomically; returns their paths.
    pub fn write(&self, dir: &Path, stem: &str) -> Result<[PathBuf; 2], CliError> {
        let svg = self.svg(SVG_SIZE.0, SVG_SIZE.1)?;
        write_pair(dir, stem, &svg, &self.png(PNG_SIZE.0, PNG_SIZE.1)?)
    }
}

/// One group of bars of a [`BarChart`]: a method's value per category (`None` draws no bar).
#[derive(Debug, Clone, PartialEq)]
pub struct Bars {
    /// Legend text.
    pub name: String,
    /// One value per category of the chart.
    pub values: Vec<Option<f64>>,
}

impl Bars {
    /// A group from its parts (checked when the chart is drawn).
    pub fn new(name: impl Into<String>, values: Vec<Option<f64>>) -> Bars {
        Bars {
            name: name.into(),
            values,
        }
    }
}

/// A grouped bar chart: per category (an object) one bar per group (a method), side by side
/// in group order with the line charts' colours, a vertical axis from 0 (or the smallest
/// value, if negative) with "nice" ticks, category labels under the axis (alternating between
/// two rows, so that long names do not collide), a legend and a title: the paper's Figure 2.
/// Errors as for [`Chart`]: no group ([`PlotError::NoSeries`]), no category
/// ([`PlotError::EmptySeries`]), a group with another number of values than categories, a
/// non-finite value.
#[derive(Debug, Clone, PartialEq)]
pub struct BarChart {
    /// Title above the plot.
    pub title: String,
    /// Label of the horizontal axis (what the categories are).
    pub x_label: String,
    /// Label of the vertical axis.
    pub y_label: String,
    /// The category names, left to right.
    pub categories: Vec<String>,
    /// The groups, in legend order.
    pub groups: Vec<Bars>,
}

/// A rectangle `(left, top, right, bottom)`, pixels.
type Rect = (f64, f64, f64, f64);

/// Where the bars go, in pixels.
struct BarLayout {
    frame: Frame,
}

impl BarLayout {
    fn new(chart: &BarChart, width: u32, height: u32, char_w: f64, line_h: f64) -> BarLayout {
        let values = chart.groups.iter().flat_map(|g| g.values.iter().flatten());
        let (lo, hi) = values.fold((0.0f64, 0.0f64), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        // Bars start at 0: an all-zero chart shows 0 to 1 rather than a range around 0.
        let hi = if hi - lo > 0.0 { hi } else { lo + 1.0 };
        let y = Axis::nice(lo, hi);
        let names = chart.groups.iter().map(|g| g.name.as_str());
        // More room under the plot than a line chart: two alternating rows of category names.
        let frame = Frame::new(names, y, (width, height), (char_w, line_h), 4.6);
        BarLayout { frame }
    }

    /// The slot of category `c` of `n`: its left edge and width.
    fn slot(&self, c: usize, n: usize) -> (f64, f64) {
        let f = &self.frame;
        let w = (f.x1 - f.x0) / n as f64;
        (f.x0 + c as f64 * w, w)
    }

    /// The rectangle `(left, top, right, bottom)` of group `g` of `ng` in category `c` of
    /// `nc` at value `v`: the groups share 80 % of the slot, the bar spans 0 to `v`.
    fn bar(&self, c: usize, nc: usize, g: usize, ng: usize, v: f64) -> Rect {
        let f = &self.frame;
        let (left, w) = self.slot(c, nc);
        let bw = 0.8 * w / ng as f64;
        let x = left + 0.1 * w + g as f64 * bw;
        let base = f.py(0.0f64.clamp(f.y.lo, f.y.hi));
        let top = f.py(v);
        (x, top.min(base), x + bw, top.max(base))
    }

    /// Baseline of the label of category `c` (two alternating rows).
    fn label_y(&self, c: usize) -> f64 {
        self.frame.y1 + 5.0 + (1.0 + (c % 2) as f64) * self.frame.line_h
    }
}

impl BarChart {
    /// A chart of `categories` without groups.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
        categories: Vec<String>,
    ) -> BarChart {
        BarChart {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            categories,
            groups: Vec::new(),
        }
    }

    /// Adds a group.
    pub fn with_group(mut self, group: Bars) -> BarChart {
        self.groups.push(group);
        self
    }

    /// Checks the groups (see the type's documentation).
    pub fn check(&self) -> Result<(), PlotError> {
        if self.groups.is_empty() {
            return Err(PlotError::NoSeries);
        }
        let n = self.categories.len();
        for g in &self.groups {
            if n == 0 {
                return Err(PlotError::EmptySeries {
                    series: g.name.clone(),
                });
            }
            if g.values.len() != n {
                return Err(PlotError::LengthMismatch {
                    series: g.name.clone(),
                    what: "values",
                    expected: n,
                    got: g.values.len(),
                });
            }
            if let Some((index, &value)) = g
                .values
                .iter()
                .enumerate()
                .find_map(|(i, v)| v.as_ref().filter(|v| !v.is_finite()).map(|v| (i, v)))
            {
                return Err(PlotError::NonFinite {
                    series: g.name.clone(),
                    what: "values",
                    index,
                    value,
                });
            }
        }
        Ok(())
    }

    /// Every present bar: `(group, category, rectangle, value)`.
    fn bars(&self, l: &BarLayout) -> Vec<(usize, usize, Rect, f64)> {
        let (nc, ng) = (self.categories.len(), self.groups.len());
        let mut out = Vec::new();
        for (g, group) in self.groups.iter().enumerate() {
            for (c, v) in group.values.iter().enumerate() {
                if let Some(v) = v {
                    out.push((g, c, l.bar(c, nc, g, ng, *v), *v));
                }
            }
        }
        out
    }

    /// The chart as SVG text: one `<rect class="bar">` per present value, with its group,
    /// category and value in a `<title>`.
    pub fn svg(&self, width: u32, height: u32) -> Result<String, PlotError> {
        self.check()?;
        check_size(width, height)?;
        let l = BarLayout::new(self, width, height, 7.0, 14.0);
        let f = &l.frame;
        let mut o = String::new();
        svg_open(&mut o, f, (width, height), &self.title);
        svg_grid(&mut o, f, &[]);
        o.push_str("</g>\n<g class=\"bars\" stroke=\"none\">\n");
        for (g, c, (x0, y0, x1, y1), v) in self.bars(&l) {
            let _ = writeln!(
                o,
                r#"<rect class="bar" x="{x0:.2}" y="{y0:.2}" width="{:.2}" height="{:.2}" fill="{}"><title>{}, {}: {v}</title></rect>"#,
                x1 - x0,
                y1 - y0,
                style(g).0.hex(),
                escape(&self.groups[g].name),
                escape(&self.categories[c])
            );
        }
        svg_axes(&mut o, f, &[]);
        let nc = self.categories.len();
        for (c, name) in self.categories.iter().enumerate() {
            let (left, w) = l.slot(c, nc);
            let _ = writeln!(
                o,
                r#"<text class="category" x="{:.2}" y="{:.2}" text-anchor="middle">{}</text>"#,
                left + 0.5 * w,
                l.label_y(c),
                escape(name)
            );
        }
        svg_axis_labels(&mut o, f, &self.x_label, &self.y_label);
        let names = self.groups.iter().map(|g| g.name.as_str());
        svg_legend(&mut o, f, names, |k, (x, y)| {
            format!(
                r#"<rect x="{x:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="{}"/>"#,
                y + 0.15 * f.line_h,
                3.0 * f.char_w,
                0.7 * f.line_h,
                style(k).0.hex()
            )
        });
        Ok(o)
    }

    /// The chart as PNG bytes (8-bit RGB), rasterised with the line charts' canvas and font.
    pub fn png(&self, width: u32, height: u32) -> Result<Vec<u8>, PlotError> {
        self.check()?;
        check_size(width, height)?;
        let r = Raster::for_height(height);
        let l = BarLayout::new(self, width, height, r.char_w, r.line_h);
        let f = &l.frame;
        let mut c = Canvas::new(width as usize, height as usize);
        png_grid(&mut c, f, &r, &[]);
        for (g, _, (x0, y0, x1, y1), _) in self.bars(&l) {
            c.fill_polygon(&[(x0, y0), (x1, y0), (x1, y1), (x0, y1)], style(g).0, 1.0);
        }
        png_axes(&mut c, f, &r, &[]);
        let nc = self.categories.len();
        for (k, name) in self.categories.iter().enumerate() {
            let (left, w) = l.slot(k, nc);
            c.text(
                name,
                left + 0.5 * (w - r.text_w(name)),
                l.label_y(k) - r.glyph_h,
                r.scale,
                Rgb::BLACK,
            );
        }
        png_titles(&mut c, f, &r, [&self.title, &self.x_label, &self.y_label]);
        let names = self.groups.iter().map(|g| g.name.as_str());
        png_legend(&mut c, f, &r, names, |c, k, (x, y)| {
            let (top, bottom) = (y + 0.15 * f.line_h, y + 0.85 * f.line_h);
            let right = x + 3.0 * r.char_w;
            c.fill_polygon(
                &[(x, top), (right, top), (right, bottom), (x, bottom)],
                style(k).0,
                1.0,
            );
        });
        c.to_png()
    }

    /// Writes `<stem>.svg` ([`SVG_SIZE`]) and `<stem>.png` ([`PNG_SIZE`]) into `dir`,
    /// atomically; returns their paths.
    pub fn write(&self, dir: &Path, stem: &str) -> Result<[PathBuf; 2], CliError> {
        let svg = self.svg(SVG_SIZE.0, SVG_SIZE.1)?;
        write_pair(dir, stem, &svg, &self.png(PNG_SIZE.0, PNG_SIZE.1)?)
    }
}

/// Writes `<stem>.svg` and `<stem>.png` into `dir`, atomically; returns their paths.
fn write_pair(dir: &Path, stem: &str, svg: &str, png: &[u8]) -> Result<[PathBuf; 2], CliError> {
    let (svg_path, png_path) = (
        dir.join(format!("{stem}.svg")),
        dir.join(format!("{stem}.png")),
    );
    write_atomic(&svg_path, svg.as_bytes())?;
    write_atomic(&png_path, png)?;
    Ok([svg_path, png_path])
}

/// The SVG attribute of a dashed line (nothing for a solid one).
fn svg_dash(dashed: bool) -> &'static str {
    if dashed {
        r#" stroke-dasharray="7 5""#
    } else {
        ""
    }
}

/// XML text and attribute escaping.
fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for ch in text.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// An RGB raster in linear floats, composited layer by layer: each stroke or band first
/// writes its coverage into `mask` (the maximum where pieces overlap, so joints are not
/// painted twice), then blends once.
struct Canvas {
    width: usize,
    height: usize,
    rgb: Vec<[f32; 3]>,
    mask: Vec<f32>,
}

impl Canvas {
    fn new(width: usize, height: usize) -> Canvas {
        Canvas {
            width,
            height,
            rgb: vec![[1.0; 3]; width * height],
            mask: vec![0.0; width * height],
        }
    }

    /// Blends `colour` at `alpha × mask` wherever the mask is set, and clears the mask.
    fn composite(&mut self, colour: Rgb, alpha: f32) {
        let c = colour.0.map(|v| f32::from(v) / 255.0);
        for (p, m) in self.rgb.iter_mut().zip(self.mask.iter_mut()) {
            if *m > 0.0 {
                let a = alpha * m.min(1.0);
                for ch in 0..3 {
                    p[ch] += a * (c[ch] - p[ch]);
                }
                *m = 0.0;
            }
        }
    }

    /// A polyline of width `w`, anti-aliased by the distance of each pixel centre to the
    /// segments; dashed lines are on for 7 and off for 5 line widths' worth of arc length
    /// (measured in units of `w / 2`).
    fn stroke(&mut self, points: &[(f64, f64)], w: f64, colour: Rgb, dashed: bool) {
        let half = 0.5 * w;
        let (on, period) = (3.5 * w, 6.0 * w);
        let mut arc = 0.0;
        for seg in points.windows(2) {
            let ((ax, ay), (bx, by)) = (seg[0], seg[1]);
            let (dx, dy) = (bx - ax, by - ay);
            let len2 = dx * dx + dy * dy;
            let len = len2.sqrt();
            let pad = half + 1.0;
            let xs = ((ax.min(bx) - pad).floor().max(0.0) as usize)
                ..((ax.max(bx) + pad).ceil().max(0.0) as usize).min(self.width);
            let ys = ((ay.min(by) - pad).floor().max(0.0) as usize)
                ..((ay.max(by) + pad).ceil().max(0.0) as usize).min(self.height);
            for py in ys {
                for px in xs.clone() {
                    let (cx, cy) = (px as f64 + 0.5, py as f64 + 0.5);
                    let t = if len2 > 0.0 {
                        (((cx - ax) * dx + (cy - ay) * dy) / len2).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    if dashed && (arc + t * len) % period > on {
                        continue;
                    }
                    let d = ((cx - ax - t * dx).powi(2) + (cy - ay - t * dy).powi(2)).sqrt();
                    let cover = (half + 0.5 - d).clamp(0.0, 1.0) as f32;
                    let m = &mut self.mask[py * self.width + px];
                    *m = m.max(cover);
                }
            }
            arc += len;
        }
        self.composite(colour, 1.0);
    }

    /// Fills a polygon (even-odd rule, pixel centres) with `colour` at opacity `alpha`.
    fn fill_polygon(&mut self, poly: &[(f64, f64)], colour: Rgb, alpha: f32) {
        let n = poly.len();
        let mut xs: Vec<f64> = Vec::new();
        for py in 0..self.height {
            let cy = py as f64 + 0.5;
            xs.clear();
            for i in 0..n {
                let ((ax, ay), (bx, by)) = (poly[i], poly[(i + 1) % n]);
                if (ay <= cy) != (by <= cy) {
                    xs.push(ax + (cy - ay) / (by - ay) * (bx - ax));
                }
            }
            xs.sort_by(f64::total_cmp);
            for pair in xs.chunks_exact(2) {
                let from = (pair[0] - 0.5).ceil().max(0.0) as usize;
                let to = ((pair[1] - 0.5).floor() + 1.0).clamp(0.0, self.width as f64) as usize;
                for px in from..to {
                    self.mask[py * self.width + px] = 1.0;
                }
            }
        }
        self.composite(colour, alpha);
    }

    fn set(&mut self, x: i64, y: i64, colour: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            self.rgb[y as usize * self.width + x as usize] = colour.0.map(|v| f32::from(v) / 255.0);
        }
    }

    /// Text left to right from its top-left corner, in the built-in font at `scale`.
    fn text(&mut self, text: &str, x: f64, y: f64, scale: u32, colour: Rgb) {
        let s = i64::from(scale);
        let (x, y) = (x.round() as i64, y.round() as i64);
        for (k, ch) in text.chars().enumerate() {
            let Some(rows) = glyph(ch) else { continue };
            let left = x + k as i64 * 6 * s;
            for (gy, row) in rows.iter().enumerate() {
                for gx in 0..5 {
                    if row >> (4 - gx) & 1 == 1 {
                        for (dx, dy) in (0..s).flat_map(|a| (0..s).map(move |b| (a, b))) {
                            self.set(left + gx * s + dx, y + gy as i64 * s + dy, colour);
                        }
                    }
                }
            }
        }
    }

    /// Text reading upwards (rotated 90° anticlockwise) from its bottom-left corner `(x, y)`.
    fn text_up(&mut self, text: &str, x: f64, y: f64, scale: u32, colour: Rgb) {
        let s = i64::from(scale);
        let (x, y) = (x.round() as i64, y.round() as i64);
        for (k, ch) in text.chars().enumerate() {
            let Some(rows) = glyph(ch) else { continue };
            let bottom = y - k as i64 * 6 * s;
            for (gy, row) in rows.iter().enumerate() {
                for gx in 0..5 {
                    if row >> (4 - gx) & 1 == 1 {
                        for (dx, dy) in (0..s).flat_map(|a| (0..s).map(move |b| (a, b))) {
                            self.set(x + gy as i64 * s + dx, bottom - gx * s - dy, colour);
                        }
                    }
                }
            }
        }
    }

    fn to_png(&self) -> Result<Vec<u8>, PlotError> {
        let enc_err = |e: png::EncodingError| PlotError::Encode(e.to_string());
        let mut bytes = Vec::new();
        let mut enc = png::Encoder::new(&mut bytes, self.width as u32, self.height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(enc_err)?;
        let data: Vec<u8> = self
            .rgb
            .iter()
            .flat_map(|p| p.map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8))
            .collect();
        writer.write_image_data(&data).map_err(enc_err)?;
        writer.finish().map_err(enc_err)?;
        Ok(bytes)
    }
}

/// The 5 × 7 glyph of `ch` (rows top to bottom, bit 4 the leftmost column); lower case
/// letters share the capitals' glyphs; `None` for characters the font lacks (drawn blank).
fn glyph(ch: char) -> Option<&'static [u8; 7]> {
    let ch = ch.to_ascii_uppercase();
    FONT.binary_search_by(|(c, _)| c.cmp(&ch))
        .ok()
        .map(|i| &FONT[i].1)
}

/// The built-in font, sorted by character.
const FONT: [(char, [u8; 7]); 58] = [
    ('#', [0x0a, 0x0a, 0x1f, 0x0a, 0x1f, 0x0a, 0x0a]),
    ('%', [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03]),
    ('\'', [0x04, 0x04, 0x08, 0x00, 0x00, 0x00, 0x00]),
    ('(', [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02]),
    (')', [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08]),
    ('*', [0x00, 0x04, 0x15, 0x0e, 0x15, 0x04, 0x00]),
    ('+', [0x00, 0x04, 0x04, 0x1f, 0x04, 0x04, 0x00]),
    (',', [0x00, 0x00, 0x00, 0x00, 0x0c, 0x04, 0x08]),
    ('-', [0x00, 0x00, 0x00, 0x1f, 0x00, 0x00, 0x00]),
    ('.', [0x00, 0x00, 0x00, 0x00, 0x00, 0x0c, 0x0c]),
    ('/', [0x00, 0x01, 0x02, 0x04, 0x08, 0x10, 0x00]),
    ('0', [0x0e, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0e]),
    ('1', [0x04, 0x0c, 0x04, 0x04, 0x04, 0x04, 0x0e]),
    ('2', [0x0e, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1f]),
    ('3', [0x1f, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0e]),
    ('4', [0x02, 0x06, 0x0a, 0x12, 0x1f, 0x02, 0x02]),
    ('5', [0x1f, 0x10, 0x1e, 0x01, 0x01, 0x11, 0x0e]),
    ('6', [0x06, 0x08, 0x10, 0x1e, 0x11, 0x11, 0x0e]),
    ('7', [0x1f, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08]),
    ('8', [0x0e, 0x11, 0x11, 0x0e, 0x11, 0x11, 0x0e]),
    ('9', [0x0e, 0x11, 0x11, 0x0f, 0x01, 0x02, 0x0c]),
    (':', [0x00, 0x0c, 0x0c, 0x00, 0x0c, 0x0c, 0x00]),
    ('<', [0x02, 0x04, 0x08, 0x10, 0x08, 0x04, 0x02]),
    ('=', [0x00, 0x00, 0x1f, 0x00, 0x1f, 0x00, 0x00]),
    ('>', [0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08]),
    ('A', [0x0e, 0x11, 0x11, 0x1f, 0x11, 0x11, 0x11]),
    ('B', [0x1e, 0x11, 0x11, 0x1e, 0x11, 0x11, 0x1e]),
    ('C', [0x0e, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0e]),
    ('D', [0x1c, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1c]),
    ('E', [0x1f, 0x10, 0x10, 0x1e, 0x10, 0x10, 0x1f]),
    ('F', [0x1f, 0x10, 0x10, 0x1e, 0x10, 0x10, 0x10]),
    ('G', [0x0e, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0f]),
    ('H', [0x11, 0x11, 0x11, 0x1f, 0x11, 0x11, 0x11]),
    ('I', [0x0e, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0e]),
    ('J', [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0c]),
    ('K', [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11]),
    ('L', [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1f]),
    ('M', [0x11, 0x1b, 0x15, 0x15, 0x11, 0x11, 0x11]),
    ('N', [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11]),
    ('O', [0x0e, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0e]),
    ('P', [0x1e, 0x11, 0x11, 0x1e, 0x10, 0x10, 0x10]),
    ('Q', [0x0e, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0d]),
    ('R', [0x1e, 0x11, 0x11, 0x1e, 0x14, 0x12, 0x11]),
    ('S', [0x0f, 0x10, 0x10, 0x0e, 0x01, 0x01, 0x1e]),
    ('T', [0x1f, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04]),
    ('U', [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0e]),
    ('V', [0x11, 0x11, 0x11, 0x11, 0x11, 0x0a, 0x04]),
    ('W', [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0a]),
    ('X', [0x11, 0x11, 0x0a, 0x04, 0x0a, 0x11, 0x11]),
    ('Y', [0x11, 0x11, 0x0a, 0x04, 0x04, 0x04, 0x04]),
    ('Z', [0x1f, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1f]),
    ('[', [0x0e, 0x08, 0x08, 0x08, 0x08, 0x08, 0x0e]),
    (']', [0x0e, 0x02, 0x02, 0x02, 0x02, 0x02, 0x0e]),
    ('_', [0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x1f]),
    ('±', [0x04, 0x04, 0x1f, 0x04, 0x04, 0x00, 0x1f]),
    ('×', [0x00, 0x11, 0x0a, 0x04, 0x0a, 0x11, 0x00]),
    ('ε', [0x00, 0x00, 0x0e, 0x10, 0x1c, 0x10, 0x0e]),
    ('λ', [0x10, 0x08, 0x04, 0x0c, 0x12, 0x11, 0x00]),
];

#[cfg(test)]
mod tests {
    use super::*;

    fn chart(n_series: usize) -> Chart {
        let mut c = Chart::new("Test: reward per step ± s.e.", "episode", "reward per step");
        for k in 0..n_series {
            let x: Vec<f64> = (1..=20).map(f64::from).collect();
            let mean = x.iter().map(|v| 0.1 * k as f64 + 0.02 * v).collect();
            c = c.with_series(Series::new(
                format!("mrf-eps-0.{k}"),
                x,
                mean,
                vec![0.03; 20],
            ));
        }
        c
    }

    /// Every `<tag …>` is closed by `</tag>` in the right order or is self-closing.
    fn balanced(svg: &str) -> bool {
        let mut stack: Vec<String> = Vec::new();
        let mut rest = svg;
        while let Some(start) = rest.find('<') {
            let end = match rest[start..].find('>') {
                Some(e) => start + e,
                None => return false,
            };
            let tag = &rest[start + 1..end];
            rest = &rest[end + 1..];
            if tag.starts_with('?') || tag.starts_with('!') || tag.ends_with('/') {
                continue;
            }
            if let Some(name) = tag.strip_prefix('/') {
                if stack.pop().as_deref() != Some(name.trim()) {
                    return false;
                }
            } else {
                let name = tag.split_whitespace().next().unwrap_or("");
                stack.push(name.to_string());
            }
        }
        stack.is_empty()
    }

    #[test]
    fn svg_is_balanced_with_one_path_and_band_per_series() {
        for n in [1, 3, 9] {
            let svg = chart(n).svg(800, 500).unwrap();
            assert!(balanced(&svg), "unbalanced SVG for {n} series");
            assert_eq!(svg.matches("<path ").count(), n);
            assert_eq!(svg.matches("class=\"band\"").count(), n);
            // The ninth series reuses the first colour, dashed.
            assert_eq!(
                svg.matches("stroke-dasharray").count(),
                2 * n.saturating_sub(8)
            );
            for k in 0..n {
                assert!(svg.contains(&format!(">mrf-eps-0.{k}</text>")));
            }
        }
        assert!(!balanced("<svg><g></svg></g>"));
    }

    #[test]
    fn svg_escapes_text() {
        let mut c = chart(1);
        c.title = "a < b & \"c\"".into();
        let svg = c.svg(800, 500).unwrap();
        assert!(svg.contains("a &lt; b &amp; &quot;c&quot;"));
        assert!(balanced(&svg));
    }

    #[test]
    fn png_decodes_to_its_size_and_shows_the_series_colours() {
        let c = chart(2);
        for (w, h) in [(800, 500), (1200, 750)] {
            let bytes = c.png(w, h).unwrap();
            let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
            let mut reader = decoder.read_info().unwrap();
            let mut buf = vec![0; reader.output_buffer_size().unwrap()];
            let info = reader.next_frame(&mut buf).unwrap();
            assert_eq!((info.width, info.height), (w, h));
            assert_eq!(info.color_type, png::ColorType::Rgb);
            // The line cores are opaque: the exact palette colour appears.
            for k in 0..2 {
                let rgb = PALETTE[k].0;
                assert!(
                    buf.chunks_exact(3).any(|p| p == rgb),
                    "series {k} colour missing at {w}×{h}"
                );
            }
        }
    }

    #[test]
    fn png_line_lies_where_the_layout_puts_it() {
        // One flat series: the mean's pixel row is the palette colour in the plot's middle.
        let c = Chart::new("", "", "").with_series(Series::new(
            "flat",
            vec![0.0, 10.0],
            vec![0.3, 0.3],
            vec![0.0, 0.0],
        ));
        let (w, h) = (800, 500);
        let l = Layout::new(&c, w, h, 6.0, 10.0);
        let bytes = c.png(w, h).unwrap();
        let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
            .read_info()
            .unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        reader.next_frame(&mut buf).unwrap();
        let (x, y) = (
            (0.5 * (l.frame.x0 + l.frame.x1)) as usize,
            l.frame.py(0.3).floor() as usize,
        );
        let i = 3 * (y * w as usize + x);
        assert_eq!(&buf[i..i + 3], &PALETTE[0].0);
        // Far above the line the plot is background (white or the light grid).
        let i = 3 * ((l.frame.y0 as usize + 3) * w as usize + x + 1);
        assert!(buf[i..i + 3].iter().all(|&v| v >= 0xe0));
    }

    #[test]
    fn bad_series_are_errors_not_panics() {
        let mut c = chart(2);
        c.series[1].mean[3] = f64::NAN;
        assert!(matches!(
            c.svg(800, 500),
            Err(PlotError::NonFinite {
                what: "mean",
                index: 3,
                ..
            })
        ));
        assert!(matches!(c.png(800, 500), Err(PlotError::NonFinite { .. })));
        let mut c = chart(1);
        c.series[0].stderr[0] = f64::INFINITY;
        assert!(matches!(
            c.check(),
            Err(PlotError::NonFinite { what: "stderr", .. })
        ));
        let mut c = chart(1);
        c.series[0].stderr[2] = -1.0;
        assert!(matches!(
            c.check(),
            Err(PlotError::NegativeStderr { index: 2, .. })
        ));
        let mut c = chart(1);
        c.series[0].mean.pop();
        assert!(matches!(c.check(), Err(PlotError::LengthMismatch { .. })));
        assert_eq!(Chart::new("", "", "").check(), Err(PlotError::NoSeries));
        let c = Chart::new("", "", "").with_series(Series::new("e", vec![], vec![], vec![]));
        assert!(matches!(c.check(), Err(PlotError::EmptySeries { .. })));
        assert!(matches!(chart(1).png(10, 10), Err(PlotError::Size { .. })));
    }

    #[test]
    fn nice_axes_cover_their_range_with_round_ticks() {
        for (lo, hi) in [
            (0.0, 1.0),
            (-0.013, 0.41),
            (1.0, 200.0),
            (0.3, 0.3),
            (-5.0, -5.0),
        ] {
            let a = Axis::nice(lo, hi);
            assert!(a.lo <= lo && a.hi >= hi, "{lo}..{hi} → {a:?}");
            assert!(a.lo < a.hi);
            assert!((3..=13).contains(&a.ticks.len()), "{a:?}");
            assert_eq!(a.ticks.first().copied(), Some(a.lo));
        }
        let a = Axis::nice(0.0, 1.0);
        assert_eq!(a.ticks.len(), 6);
        assert_eq!(a.label(0.2), "0.2");
        assert_eq!(a.ticks[1], 0.2);
        assert_eq!(a.label(-0.0), "0.0");
    }

    #[test]
    fn a_line_on_a_round_value_is_inside_the_frame() {
        let c = Chart::new("", "", "")
            .with_series(Series::new(
                "a",
                vec![1.0, 2.0],
                vec![0.0, 0.5],
                vec![0.0; 2],
            ))
            .with_series(Series::new(
                "flat",
                vec![1.0, 2.0],
                vec![0.8, 0.8],
                vec![0.0; 2],
            ));
        let l = Layout::new(&c, 800, 500, 7.0, 14.0);
        assert!(
            l.frame.py(0.8) > l.frame.y0 + 2.0,
            "0.8 at {} with the top at {}",
            l.frame.py(0.8),
            l.frame.y0
        );
        assert!(l.frame.py(0.0) < l.frame.y1 - 2.0);
    }

    #[test]
    fn font_is_sorted_and_covers_numbers() {
        assert!(FONT.windows(2).all(|w| w[0].0 < w[1].0));
        for ch in "0123456789.-+abcxyzε±×".chars() {
            assert!(glyph(ch).is_some(), "{ch}");
        }
        assert!(glyph('€').is_none());
    }
}

#[cfg(test)]
mod bar_tests {
    use super::*;

    fn chart() -> BarChart {
        BarChart::new(
            "Success rate per object",
            "test object",
            "success rate",
            vec!["mug".into(), "kettle_with_a_long_name".into(), "pan".into()],
        )
        .with_group(Bars::new("al-mrf", vec![Some(0.75), Some(0.5), None]))
        .with_group(Bars::new(
            "logistic",
            vec![Some(0.25), Some(0.0), Some(1.0)],
        ))
    }

    fn decode(bytes: Vec<u8>) -> (u32, u32, Vec<u8>) {
        let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
            .read_info()
            .unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        (info.width, info.height, buf)
    }

    #[test]
    fn svg_has_one_rect_per_present_value_scaled_to_the_axis() {
        let c = chart();
        let svg = c.svg(800, 500).unwrap();
        assert_eq!(svg.matches("class=\"bar\"").count(), 5);
        assert_eq!(svg.matches("class=\"category\"").count(), 3);
        assert!(svg.contains("<title>al-mrf, mug: 0.75</title>"));
        // Heights proportional to the values: 1.0 is four times 0.25, and 0 has no height.
        let l = BarLayout::new(&c, 800, 500, 7.0, 14.0);
        let h = |v: f64| {
            let (_, top, _, bottom) = l.bar(0, 3, 0, 2, v);
            bottom - top
        };
        assert!((h(1.0) - 4.0 * h(0.25)).abs() < 1e-9);
        assert_eq!(h(0.0), 0.0);
        // The bars of one category sit side by side inside its slot.
        let (a, b) = (l.bar(1, 3, 0, 2, 0.5), l.bar(1, 3, 1, 2, 0.5));
        let (left, w) = l.slot(1, 3);
        assert!(a.0 >= left && (a.2 - b.0).abs() < 1e-9 && b.2 <= left + w);
    }

    #[test]
    fn png_decodes_to_its_size_with_the_group_colours_at_the_bars() {
        let c = chart();
        let (w, h, buf) = decode(c.png(1200, 750).unwrap());
        assert_eq!((w, h), (1200, 750));
        let l = BarLayout::new(&c, 1200, 750, 12.0, 20.0);
        for (g, cat, v) in [(0usize, 0usize, 0.75), (1, 2, 1.0)] {
            let (x0, y0, x1, y1) = l.bar(cat, 3, g, 2, v);
            let (x, y) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
            let i = 3 * (y as usize * w as usize + x as usize);
            assert_eq!(&buf[i..i + 3], &style(g).0.0, "group {g} category {cat}");
        }
        // Where a value is missing the slot stays background.
        let (x0, _, x1, _) = l.bar(2, 3, 0, 2, 1.0);
        let (x, y) = (0.5 * (x0 + x1), l.frame.py(0.5));
        let i = 3 * (y as usize * w as usize + x as usize);
        assert!(buf[i..i + 3].iter().all(|&v| v >= 0xe0));
    }

    #[test]
    fn bad_bar_charts_are_errors() {
        let mut c = chart();
        c.groups[1].values.pop();
        assert!(matches!(c.check(), Err(PlotError::LengthMismatch { .. })));
        let mut c = chart();
        c.groups[0].values[1] = Some(f64::NAN);
        assert!(matches!(
            c.svg(800, 500),
            Err(PlotError::NonFinite { index: 1, .. })
        ));
        let c = BarChart::new("", "", "", vec!["a".into()]);
        assert_eq!(c.check(), Err(PlotError::NoSeries));
        let c = BarChart::new("", "", "", vec![]).with_group(Bars::new("g", vec![]));
        assert!(matches!(c.check(), Err(PlotError::EmptySeries { .. })));
        assert!(matches!(chart().png(10, 10), Err(PlotError::Size { .. })));
    }
}
