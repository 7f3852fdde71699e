//! Shared plotting for the `walkvision` commands: time series, stacked panels and
//! equal-aspect top views, written as SVG or PNG files a user looks at.
//!
//! Built on `plotters` with the `ab_glyph` text backend: no system font is ever
//! loaded; the embedded DejaVu Sans (`assets/fonts/DejaVuSans.ttf`, Bitstream Vera
//! licence, see `assets/fonts/DejaVuSans-LICENSE.txt`) is registered as
//! `"sans-serif"` on first use.
//!
//! The output format follows the file extension: `.svg` or `.png` (case-insensitive);
//! any other extension is an error. Missing parent directories are created.
//! Non-finite samples (NaN, ±inf) are skipped: a line is broken into separate pieces
//! around them, points are dropped. Empty series are allowed (they still get a legend
//! entry); axis ranges are computed from the finite data with a 5 % margin, and a
//! degenerate range (single point, constant data, no data) is widened around its value.
//!
//! Every error names the output path.
//!
//! ```ignore
//! use crate::plot::{Series, line_plot};
//! let t: Vec<f64> = (0..100).map(|i| i as f64 * 0.01).collect();
//! let zmp: Vec<f64> = t.iter().map(|t| (6.0 * t).sin() * 0.1).collect();
//! line_plot(Path::new("zmp.svg"), "ZMP", "time [s]", "y [m]",
//!           &[Series::line("zmp y", t, zmp, 0)])?;
//! ```

// The commands adopt this module one by one; until each plot kind has a caller the
// binary would warn about the unused ones.
#![allow(dead_code)]

use std::ops::Range;
use std::path::Path;
use std::sync::OnceLock;

use anyhow::{Context, Result, anyhow, bail, ensure};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::FontStyle;
use plotters::style::text_anchor;

/// Default image size in pixels (width, height) for [`line_plot`] and
/// [`xy_plot_equal_aspect`].
pub const DEFAULT_SIZE: (u32, u32) = (800, 500);

/// Height in pixels given to each panel by [`stacked_plots`] (plus [`TITLE_HEIGHT`]),
/// with a total height of at least `DEFAULT_SIZE.1`.
pub const STACKED_PANEL_HEIGHT: u32 = 220;

/// Pixels reserved for the figure title.
pub const TITLE_HEIGHT: u32 = 40;

/// The embedded font (DejaVu Sans, Bitstream Vera licence).
static FONT_TTF: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");

/// Fixed colour palette (Tableau 10), indexed modulo its length.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Number of distinct colours in the palette; colour indices wrap around it.
pub const PALETTE_LEN: usize = PALETTE.len();

const TITLE_FONT_PX: u32 = 22;
const LABEL_FONT_PX: u32 = 14;
const DESC_FONT_PX: u32 = 16;
const LEGEND_FONT_PX: u32 = 14;
const X_TICKS: usize = 10;
const Y_TICKS: usize = 8;
const LINE_WIDTH: u32 = 2;
const POINT_RADIUS: u32 = 3;
const DASH_PX: u32 = 8;
const GAP_PX: u32 = 5;
/// Relative margin added on each side of the data range.
const RANGE_MARGIN: f64 = 0.05;

/// How a [`Series`] is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeriesKind {
    /// A polyline through the samples, in order.
    Line,
    /// A filled circle at each sample.
    Points,
}

/// Appearance of a [`Series`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeriesStyle {
    /// Line or points.
    pub kind: SeriesKind,
    /// Index into the fixed palette (wraps modulo [`PALETTE_LEN`]).
    pub color_index: usize,
    /// Dashed line (ignored for points).
    pub dashed: bool,
}

/// One named data series: `x[i]` pairs with `y[i]`; both must have the same length.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text; an empty label gives no legend entry.
    pub label: String,
    /// Abscissae.
    pub x: Vec<f64>,
    /// Ordinates.
    pub y: Vec<f64>,
    /// How to draw it.
    pub style: SeriesStyle,
}

impl Series {
    /// A solid line series with palette colour `color_index`.
    pub fn line(label: impl Into<String>, x: Vec<f64>, y: Vec<f64>, color_index: usize) -> Self {
        Self {
            label: label.into(),
            x,
            y,
            style: SeriesStyle {
                kind: SeriesKind::Line,
                color_index,
                dashed: false,
            },
        }
    }

    /// A point (scatter) series with palette colour `color_index`.
    pub fn points(label: impl Into<String>, x: Vec<f64>, y: Vec<f64>, color_index: usize) -> Self {
        Self {
            style: SeriesStyle {
                kind: SeriesKind::Points,
                color_index,
                dashed: false,
            },
            ..Self::line(label, x, y, color_index)
        }
    }

    /// The same series drawn dashed (for lines).
    pub fn dashed(mut self) -> Self {
        self.style.dashed = true;
        self
    }

    /// The finite `(x, y)` samples, in order.
    fn finite_points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.x
            .iter()
            .zip(&self.y)
            .map(|(&x, &y)| (x, y))
            .filter(|&(x, y)| x.is_finite() && y.is_finite())
    }

    /// Maximal runs of consecutive finite samples (a line is broken at non-finite ones).
    fn finite_runs(&self) -> Vec<Vec<(f64, f64)>> {
        let mut runs = Vec::new();
        let mut cur = Vec::new();
        for (&x, &y) in self.x.iter().zip(&self.y) {
            if x.is_finite() && y.is_finite() {
                cur.push((x, y));
            } else if !cur.is_empty() {
                runs.push(std::mem::take(&mut cur));
            }
        }
        if !cur.is_empty() {
            runs.push(cur);
        }
        runs
    }
}

/// One panel of a [`stacked_plots`] figure: its own y axis, the shared x axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// Y axis description of this panel.
    pub y_label: String,
    /// Series drawn in this panel.
    pub series: Vec<Series>,
}

/// A closed polygon for top views (e.g. a footprint), vertices in order in the plot
/// plane (x, y). Drawn as an outline with a light fill of the same palette colour.
#[derive(Debug, Clone, PartialEq)]
pub struct Polygon {
    /// Legend text; polygons sharing a label get one legend entry; empty = none.
    pub label: String,
    /// Vertices `(x, y)`, in order; the polygon is closed implicitly.
    pub vertices: Vec<(f64, f64)>,
    /// Index into the fixed palette (wraps modulo [`PALETTE_LEN`]).
    pub color_index: usize,
}

impl Polygon {
    /// A rectangle of half extents `(hx, hy)` centred at `center`, rotated by `yaw`
    /// (rad, counter-clockwise), e.g. a foot sole.
    pub fn rectangle(
        label: impl Into<String>,
        center: (f64, f64),
        half_extents: (f64, f64),
        yaw: f64,
        color_index: usize,
    ) -> Self {
        let (s, c) = yaw.sin_cos();
        let (hx, hy) = half_extents;
        let vertices = [(hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)]
            .iter()
            .map(|&(dx, dy)| (center.0 + c * dx - s * dy, center.1 + s * dx + c * dy))
            .collect();
        Self {
            label: label.into(),
            vertices,
            color_index,
        }
    }

    /// Whether every vertex is finite and there are at least three of them.
    fn is_drawable(&self) -> bool {
        self.vertices.len() >= 3
            && self
                .vertices
                .iter()
                .all(|&(x, y)| x.is_finite() && y.is_finite())
    }
}

/// Axis-aligned rectangles filled in one palette colour without outlines, drawn under the
/// polygons and series of a top view (e.g. the cells of an occupancy grid, merged into runs).
#[derive(Debug, Clone, PartialEq)]
pub struct Cells {
    /// Legend text; empty = none.
    pub label: String,
    /// Rectangles as `(lower-left, upper-right)` corners `(x, y)`.
    pub rects: Vec<((f64, f64), (f64, f64))>,
    /// Index into the fixed palette (wraps modulo [`PALETTE_LEN`]).
    pub color_index: usize,
    /// Opacity of the fill, 0 (invisible) to 1 (solid).
    pub opacity: f64,
}

/// A line/point plot of `series` against one pair of axes, [`DEFAULT_SIZE`].
pub fn line_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<()> {
    line_plot_sized(path, DEFAULT_SIZE, title, x_label, y_label, series)
}

/// [`line_plot`] with an explicit image size `(width, height)` in pixels.
pub fn line_plot_sized(
    path: &Path,
    size: (u32, u32),
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<()> {
    let fig = Figure::Line {
        title,
        x_label,
        y_label,
        series,
    };
    render(path, size, &fig)
}

/// Panels stacked vertically sharing one x range (e.g. ZMP x and y over time); the
/// x axis description goes under the bottom panel. Size: 800 wide,
/// [`STACKED_PANEL_HEIGHT`] per panel plus the title, at least 500 high.
pub fn stacked_plots(path: &Path, title: &str, x_label: &str, panels: &[Panel]) -> Result<()> {
    let n = u32::try_from(panels.len()).unwrap_or(u32::MAX);
    let h = TITLE_HEIGHT
        .saturating_add(STACKED_PANEL_HEIGHT.saturating_mul(n))
        .max(DEFAULT_SIZE.1);
    stacked_plots_sized(path, (DEFAULT_SIZE.0, h), title, x_label, panels)
}

/// [`stacked_plots`] with an explicit image size `(width, height)` in pixels.
pub fn stacked_plots_sized(
    path: &Path,
    size: (u32, u32),
    title: &str,
    x_label: &str,
    panels: &[Panel],
) -> Result<()> {
    let fig = Figure::Stacked {
        title,
        x_label,
        panels,
    };
    render(path, size, &fig)
}

/// A top view with equal scale on both axes (metres are square): `polygons` (e.g.
/// footprints) under `series` (e.g. CoM and ZMP paths, x forward, y left),
/// [`DEFAULT_SIZE`]. Axis descriptions are `x [m]` and `y [m]`.
pub fn xy_plot_equal_aspect(
    path: &Path,
    title: &str,
    series: &[Series],
    polygons: &[Polygon],
) -> Result<()> {
    xy_plot_equal_aspect_sized(path, DEFAULT_SIZE, title, series, polygons)
}

/// [`xy_plot_equal_aspect`] with an explicit image size `(width, height)` in pixels.
pub fn xy_plot_equal_aspect_sized(
    path: &Path,
    size: (u32, u32),
    title: &str,
    series: &[Series],
    polygons: &[Polygon],
) -> Result<()> {
    xy_plot_with_cells(path, size, title, &[], series, polygons)
}

/// [`xy_plot_equal_aspect_sized`] with filled `cells` layers (in order) under everything
/// else; the axis ranges cover the cells too.
pub fn xy_plot_with_cells(
    path: &Path,
    size: (u32, u32),
    title: &str,
    cells: &[Cells],
    series: &[Series],
    polygons: &[Polygon],
) -> Result<()> {
    let fig = Figure::TopView {
        title,
        axes: ("x [m]", "y [m]"),
        cells,
        series,
        polygons,
    };
    render(path, size, &fig)
}

/// A side view with equal scale on both axes: `polygons` (e.g. leg outlines, an obstacle)
/// under `series` (e.g. sole paths), x forward, z up, [`DEFAULT_SIZE`]. Axis descriptions
/// are `x [m]` and `z [m]`.
pub fn xz_plot_equal_aspect(
    path: &Path,
    title: &str,
    series: &[Series],
    polygons: &[Polygon],
) -> Result<()> {
    let fig = Figure::TopView {
        title,
        axes: ("x [m]", "z [m]"),
        cells: &[],
        series,
        polygons,
    };
    render(path, DEFAULT_SIZE, &fig)
}

/// What to draw; independent of the backend.
enum Figure<'a> {
    Line {
        title: &'a str,
        x_label: &'a str,
        y_label: &'a str,
        series: &'a [Series],
    },
    Stacked {
        title: &'a str,
        x_label: &'a str,
        panels: &'a [Panel],
    },
    /// An equal-aspect view (top or side).
    TopView {
        title: &'a str,
        /// Horizontal and vertical axis descriptions.
        axes: (&'a str, &'a str),
        cells: &'a [Cells],
        series: &'a [Series],
        polygons: &'a [Polygon],
    },
}

impl Figure<'_> {
    fn all_series(&self) -> Vec<&Series> {
        match self {
            Figure::Line { series, .. } | Figure::TopView { series, .. } => series.iter().collect(),
            Figure::Stacked { panels, .. } => panels.iter().flat_map(|p| &p.series).collect(),
        }
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        root.fill(&WHITE).map_err(de)?;
        match *self {
            Figure::Line {
                title,
                x_label,
                y_label,
                series,
            } => {
                let area = titled(root, title)?;
                let xr = padded_range(series.iter().flat_map(|s| s.finite_points().map(|p| p.0)));
                let yr = padded_range(series.iter().flat_map(|s| s.finite_points().map(|p| p.1)));
                let mut chart = ChartBuilder::on(&area)
                    .margin(15)
                    .x_label_area_size(45)
                    .y_label_area_size(70)
                    .build_cartesian_2d(xr, yr)
                    .map_err(de)?;
                mesh(&mut chart, x_label, y_label)?;
                draw_series(&mut chart, series)?;
                legend(&mut chart, series.iter().any(|s| !s.label.is_empty()))?;
            }
            Figure::Stacked {
                title,
                x_label,
                panels,
            } => {
                let area = titled(root, title)?;
                if panels.is_empty() {
                    return Ok(());
                }
                let xr = padded_range(
                    panels
                        .iter()
                        .flat_map(|p| &p.series)
                        .flat_map(|s| s.finite_points().map(|p| p.0)),
                );
                let areas = area.split_evenly((panels.len(), 1));
                let last = panels.len() - 1;
                for (i, (panel, sub)) in panels.iter().zip(&areas).enumerate() {
                    let yr = padded_range(
                        panel
                            .series
                            .iter()
                            .flat_map(|s| s.finite_points().map(|p| p.1)),
                    );
                    let mut chart = ChartBuilder::on(sub)
                        .margin_left(15)
                        .margin_right(15)
                        .margin_top(8)
                        .margin_bottom(if i == last { 8 } else { 2 })
                        .x_label_area_size(if i == last { 45 } else { 22 })
                        .y_label_area_size(70)
                        .build_cartesian_2d(xr.clone(), yr)
                        .map_err(de)?;
                    let xl = if i == last { x_label } else { "" };
                    mesh(&mut chart, xl, &panel.y_label)?;
                    draw_series(&mut chart, &panel.series)?;
                    legend(&mut chart, panel.series.iter().any(|s| !s.label.is_empty()))?;
                }
            }
            Figure::TopView {
                title,
                axes,
                cells,
                series,
                polygons,
            } => {
                let area = titled(root, title)?;
                let drawable: Vec<&Polygon> = polygons.iter().filter(|p| p.is_drawable()).collect();
                let pts = series
                    .iter()
                    .flat_map(|s| s.finite_points())
                    .chain(drawable.iter().flat_map(|p| p.vertices.iter().copied()))
                    .chain(
                        cells
                            .iter()
                            .flat_map(|c| c.rects.iter().flat_map(|&(a, b)| [a, b]))
                            .filter(|p| p.0.is_finite() && p.1.is_finite()),
                    );
                let (xs, ys): (Vec<f64>, Vec<f64>) = pts.unzip();
                let xr = padded_range(xs.iter().copied());
                let yr = padded_range(ys.iter().copied());
                let mut builder = ChartBuilder::on(&area);
                builder
                    .margin(15)
                    .x_label_area_size(45)
                    .y_label_area_size(70);
                // Measure the plotting area (building draws nothing without a caption),
                // then widen one range so a metre has the same length on both axes.
                let (w, h) = builder
                    .build_cartesian_2d(0.0..1.0, 0.0..1.0)
                    .map_err(de)?
                    .plotting_area()
                    .dim_in_pixel();
                let (xr, yr) = equal_aspect_ranges(xr, yr, w, h);
                let mut chart = builder.build_cartesian_2d(xr, yr).map_err(de)?;
                mesh(&mut chart, axes.0, axes.1)?;
                draw_cells(&mut chart, cells)?;
                draw_polygons(&mut chart, &drawable)?;
                draw_series(&mut chart, series)?;
                let any_label = series.iter().any(|s| !s.label.is_empty())
                    || drawable.iter().any(|p| !p.label.is_empty())
                    || cells.iter().any(|c| !c.label.is_empty());
                legend(&mut chart, any_label)?;
            }
        }
        Ok(())
    }
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Converts a plotters drawing error (its backend error type varies) to anyhow.
fn de<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> anyhow::Error {
    anyhow!("drawing failed: {e}")
}

/// Registers the embedded font once per process.
fn ensure_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT_TTF).is_ok()
    });
    ensure!(ok, "the embedded font DejaVuSans.ttf could not be parsed");
    Ok(())
}

/// Output format, from the path extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Svg,
    Png,
}

fn format_of(path: &Path) -> Result<Format> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("svg") => Ok(Format::Svg),
        Some("png") => Ok(Format::Png),
        _ => bail!("unsupported plot file extension (expected .svg or .png)"),
    }
}

/// Validates inputs, opens the backend for `path`, draws and writes the file.
fn render(path: &Path, size: (u32, u32), fig: &Figure<'_>) -> Result<()> {
    let inner = || -> Result<()> {
        let format = format_of(path)?;
        ensure!(
            size.0 >= 200 && size.1 >= 150,
            "plot size {}x{} is too small (minimum 200x150)",
            size.0,
            size.1
        );
        for s in fig.all_series() {
            ensure!(
                s.x.len() == s.y.len(),
                "series '{}' has {} x values but {} y values",
                s.label,
                s.x.len(),
                s.y.len()
            );
        }
        ensure_font()?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create directory {}", dir.display()))?;
        }
        match format {
            Format::Svg => {
                let root = SVGBackend::new(path, size).into_drawing_area();
                fig.draw(&root)?;
                root.present().map_err(de)?;
            }
            Format::Png => {
                let root = BitMapBackend::new(path, size).into_drawing_area();
                fig.draw(&root)?;
                root.present().map_err(de)?;
            }
        }
        Ok(())
    };
    inner().with_context(|| format!("writing plot {}", path.display()))
}

/// Draws the title and returns the area below it.
fn titled<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
) -> Result<DrawingArea<DB, Shift>> {
    if title.is_empty() {
        return Ok(root.clone());
    }
    let (top, rest) = root.split_vertically(TITLE_HEIGHT);
    let style = ("sans-serif", TITLE_FONT_PX)
        .into_font()
        .color(&BLACK)
        .pos(text_anchor::Pos::new(
            text_anchor::HPos::Center,
            text_anchor::VPos::Center,
        ));
    let (w, h) = top.dim_in_pixel();
    let cx = i32::try_from(w / 2).unwrap_or(i32::MAX);
    let cy = i32::try_from(h / 2).unwrap_or(i32::MAX);
    top.draw_text(title, &style, (cx, cy)).map_err(de)?;
    Ok(rest)
}

/// Grid, ticks and axis descriptions.
fn mesh<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    x_label: &str,
    y_label: &str,
) -> Result<()> {
    let xr = chart.x_range();
    let yr = chart.y_range();
    let fx = |v: &f64| tick_label(*v, xr.end - xr.start, X_TICKS);
    let fy = |v: &f64| tick_label(*v, yr.end - yr.start, Y_TICKS);
    let mut m = chart.configure_mesh();
    m.x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .label_style(("sans-serif", LABEL_FONT_PX).into_font().color(&BLACK))
        .axis_desc_style(("sans-serif", DESC_FONT_PX).into_font().color(&BLACK))
        .bold_line_style(RGBColor(210, 210, 210))
        .light_line_style(RGBColor(240, 240, 240))
        .x_labels(X_TICKS)
        .y_labels(Y_TICKS);
    if !x_label.is_empty() {
        m.x_desc(x_label);
    }
    if !y_label.is_empty() {
        m.y_desc(y_label);
    }
    m.draw().map_err(de)
}

/// Formats a tick value of an axis spanning `span` with about `n` ticks: enough
/// decimals for the tick step, trailing zeros and round-off noise removed, no "-0".
fn tick_label(v: f64, span: f64, n: usize) -> String {
    let step = span.abs() / n.max(1) as f64;
    let decimals = if step.is_finite() && step > 0.0 {
        // One digit more than the step needs, so 0.25-like steps survive; capped.
        ((-step.log10()).ceil() + 1.0).clamp(0.0, 12.0) as usize
    } else {
        3
    };
    let mut s = format!("{v:.decimals$}");
    if s.contains('.') {
        s = s.trim_end_matches('0').trim_end_matches('.').to_string();
    }
    if s == "-0" {
        s = "0".to_string();
    }
    s
}

fn draw_series<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    series: &[Series],
) -> Result<()> {
    for s in series {
        let color = PALETTE[s.style.color_index % PALETTE_LEN];
        let line = ShapeStyle::from(color).stroke_width(LINE_WIDTH);
        match s.style.kind {
            SeriesKind::Line => {
                let mut runs = s.finite_runs();
                if runs.is_empty() {
                    // Keeps the legend entry of an empty (or all-NaN) series.
                    runs.push(Vec::new());
                }
                for (i, run) in runs.into_iter().enumerate() {
                    let ann = if s.style.dashed {
                        chart
                            .draw_series(DashedLineSeries::new(run, DASH_PX, GAP_PX, line))
                            .map_err(de)?
                    } else {
                        chart.draw_series(LineSeries::new(run, line)).map_err(de)?
                    };
                    if i == 0 && !s.label.is_empty() {
                        let dashed = s.style.dashed;
                        ann.label(s.label.clone()).legend(move |(x, y)| {
                            let pts = vec![(x, y), (x + 20, y)];
                            if dashed {
                                DashedPathElement::new(pts, 6, 3, line).into_dyn()
                            } else {
                                PathElement::new(pts, line).into_dyn()
                            }
                        });
                    }
                }
            }
            SeriesKind::Points => {
                let fill = ShapeStyle::from(color).filled();
                let ann = chart
                    .draw_series(
                        s.finite_points()
                            .map(|p| Circle::new(p, POINT_RADIUS, fill)),
                    )
                    .map_err(de)?;
                if !s.label.is_empty() {
                    ann.label(s.label.clone())
                        .legend(move |(x, y)| Circle::new((x + 10, y), POINT_RADIUS, fill));
                }
            }
        }
    }
    Ok(())
}

fn draw_cells<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    cells: &[Cells],
) -> Result<()> {
    for c in cells {
        let color = PALETTE[c.color_index % PALETTE_LEN];
        let fill = color.mix(c.opacity.clamp(0.0, 1.0)).filled();
        let ann = chart
            .draw_series(
                c.rects
                    .iter()
                    .filter(|(a, b)| [a.0, a.1, b.0, b.1].iter().all(|v| v.is_finite()))
                    .map(|&(a, b)| Rectangle::new([a, b], fill)),
            )
            .map_err(de)?;
        if !c.label.is_empty() {
            ann.label(c.label.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], fill));
        }
    }
    Ok(())
}

fn draw_polygons<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    polygons: &[&Polygon],
) -> Result<()> {
    let mut labelled: Vec<&str> = Vec::new();
    for p in polygons {
        let color = PALETTE[p.color_index % PALETTE_LEN];
        let fill = color.mix(0.15).filled();
        let edge = ShapeStyle::from(color).stroke_width(LINE_WIDTH);
        chart
            .draw_series(std::iter::once(plotters::element::Polygon::new(
                p.vertices.clone(),
                fill,
            )))
            .map_err(de)?;
        let mut closed = p.vertices.clone();
        closed.push(p.vertices[0]);
        let ann = chart
            .draw_series(std::iter::once(PathElement::new(closed, edge)))
            .map_err(de)?;
        if !p.label.is_empty() && !labelled.contains(&p.label.as_str()) {
            labelled.push(&p.label);
            ann.label(p.label.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], edge));
        }
    }
    Ok(())
}

fn legend<'a, DB: DrawingBackend + 'a>(chart: &mut Chart<'a, DB>, any_label: bool) -> Result<()> {
    if !any_label {
        return Ok(());
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .label_font(("sans-serif", LEGEND_FONT_PX).into_font().color(&BLACK))
        .draw()
        .map_err(de)
}

/// Range of the finite `values` widened by [`RANGE_MARGIN`] on each side; a
/// degenerate range is widened around its value, no data gives `0..1`.
fn padded_range(values: impl Iterator<Item = f64>) -> Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return 0.0..1.0;
    }
    let span = hi - lo;
    let scale = lo.abs().max(hi.abs());
    let (lo, hi) = if span <= 1e-9 * scale || span == 0.0 {
        let pad = if scale > 0.0 { 0.05 * scale } else { 0.5 };
        (lo - pad, hi + pad)
    } else {
        (lo - RANGE_MARGIN * span, hi + RANGE_MARGIN * span)
    };
    if lo.is_finite() && hi.is_finite() {
        lo..hi
    } else {
        // Values near f64::MAX: the margin overflowed; use the raw bounds.
        lo.max(f64::MIN)..hi.min(f64::MAX)
    }
}

/// Widens `xr` or `yr` about its centre so that data units per pixel are equal on both
/// axes of a `w` x `h` pixel plotting area.
fn equal_aspect_ranges(xr: Range<f64>, yr: Range<f64>, w: u32, h: u32) -> (Range<f64>, Range<f64>) {
    let (w, h) = (f64::from(w.max(1)), f64::from(h.max(1)));
    let (sx, sy) = (xr.end - xr.start, yr.end - yr.start);
    let per_px = (sx / w).max(sy / h);
    if !per_px.is_finite() || per_px <= 0.0 {
        return (xr, yr);
    }
    let (cx, cy) = (0.5 * (xr.start + xr.end), 0.5 * (yr.start + yr.end));
    let (hx, hy) = (0.5 * per_px * w, 0.5 * per_px * h);
    ((cx - hx)..(cx + hx), (cy - hy)..(cy + hy))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;
    use std::sync::atomic::{AtomicUsize, Ordering};

    const PNG_MAGIC: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];

    /// A fresh directory under the system temp dir, unique per test and process.
    fn temp_dir(name: &str) -> PathBuf {
        static N: AtomicUsize = AtomicUsize::new(0);
        let d = std::env::temp_dir().join(format!(
            "walkvision-plot-{}-{}-{}",
            name,
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn sine(n: usize, phase: f64) -> (Vec<f64>, Vec<f64>) {
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
        let y = t.iter().map(|t| (3.0 * t + phase).sin() * 0.1).collect();
        (t, y)
    }

    fn assert_png(path: &Path) {
        let bytes = std::fs::read(path).unwrap();
        assert!(
            bytes.len() > 1000,
            "{} is {} bytes",
            path.display(),
            bytes.len()
        );
        assert_eq!(bytes[..8], PNG_MAGIC, "{} is not a PNG", path.display());
    }

    fn assert_svg(path: &Path, must_contain: &[&str]) {
        let text = std::fs::read_to_string(path).unwrap();
        assert!(text.starts_with("<svg"), "{} is not an SVG", path.display());
        for s in must_contain {
            assert!(text.contains(s), "{} lacks {s:?}", path.display());
        }
    }

    fn demo_series() -> Vec<Series> {
        let (t, a) = sine(300, 0.0);
        let (_, b) = sine(300, 1.0);
        let mut b_nan = b.clone();
        b_nan[100] = f64::NAN;
        b_nan[101] = f64::INFINITY;
        vec![
            Series::line("zmp reference", t.clone(), a, 0),
            Series::line("zmp measured", t.clone(), b_nan, 1).dashed(),
            Series::points("footsteps", vec![0.5, 1.5, 2.5], vec![0.05, -0.05, 0.05], 3),
        ]
    }

    #[test]
    fn plot_line_svg_and_png() {
        let d = temp_dir("line");
        let s = demo_series();
        let svg = d.join("zmp.svg");
        line_plot(&svg, "ZMP y line test", "time [s]", "y [m]", &s).unwrap();
        assert_svg(
            &svg,
            &["ZMP y line test", "time [s]", "zmp measured", "footsteps"],
        );
        let png = d.join("zmp.png");
        line_plot(&png, "ZMP y line test", "time [s]", "y [m]", &s).unwrap();
        assert_png(&png);
        let png2 = d.join("big.PNG");
        line_plot_sized(&png2, (1200, 700), "big", "t", "y", &s).unwrap();
        assert_png(&png2);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn plot_stacked_svg_and_png() {
        let d = temp_dir("stacked");
        let (t, x) = sine(400, 0.0);
        let (_, y) = sine(400, 2.0);
        let panels = vec![
            Panel {
                y_label: "ZMP x [m]".into(),
                series: vec![Series::line("x", t.clone(), x, 0)],
            },
            Panel {
                y_label: "ZMP y [m]".into(),
                series: vec![Series::line("y", t, y, 1).dashed()],
            },
            Panel {
                y_label: "empty".into(),
                series: vec![Series::line("nothing", vec![], vec![], 2)],
            },
        ];
        let svg = d.join("stack.svg");
        stacked_plots(&svg, "Stacked ZMP test", "time [s]", &panels).unwrap();
        assert_svg(
            &svg,
            &["Stacked ZMP test", "ZMP x [m]", "ZMP y [m]", "time [s]"],
        );
        let png = d.join("stack.png");
        stacked_plots(&png, "Stacked ZMP test", "time [s]", &panels).unwrap();
        assert_png(&png);
        // No panels at all: a titled, empty figure.
        let none = d.join("none.svg");
        stacked_plots(&none, "No panels", "t", &[]).unwrap();
        assert_svg(&none, &["No panels"]);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn plot_top_view_svg_and_png() {
        let d = temp_dir("top");
        let feet: Vec<Polygon> = (0..6)
            .map(|i| {
                let y = if i % 2 == 0 { 0.095 } else { -0.095 };
                Polygon::rectangle(
                    "footprint",
                    (0.2 * i as f64, y),
                    (0.12, 0.07),
                    0.05 * i as f64,
                    2,
                )
            })
            .chain(std::iter::once(Polygon {
                label: "broken".into(),
                vertices: vec![(0.0, 0.0), (f64::NAN, 1.0), (1.0, 1.0)],
                color_index: 4,
            }))
            .collect();
        let x: Vec<f64> = (0..200).map(|i| i as f64 * 0.005).collect();
        let com: Vec<f64> = x.iter().map(|x| 0.05 * (x * 15.7).sin()).collect();
        let series = vec![
            Series::line("CoM", x.clone(), com, 0),
            Series::line("ZMP", vec![0.0, 0.2, 0.4], vec![0.09, -0.09, 0.09], 3).dashed(),
        ];
        let svg = d.join("top.svg");
        xy_plot_equal_aspect(&svg, "Top view test", &series, &feet).unwrap();
        assert_svg(&svg, &["Top view test", "footprint", "CoM", "x [m]"]);
        // The polygon with a NaN vertex is skipped, so its label never appears.
        assert!(!std::fs::read_to_string(&svg).unwrap().contains("broken"));
        let png = d.join("top.png");
        xy_plot_equal_aspect(&png, "Top view test", &series, &feet).unwrap();
        assert_png(&png);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn side_view_labels_its_vertical_axis_z() {
        let d = temp_dir("side");
        let obstacle = vec![Polygon::rectangle(
            "obstacle",
            (0.3, 0.025),
            (0.05, 0.025),
            0.0,
            3,
        )];
        let sole = vec![Series::line(
            "sole",
            vec![0.0, 0.3, 0.6],
            vec![0.0, 0.1, 0.0],
            0,
        )];
        let svg = d.join("side.svg");
        xz_plot_equal_aspect(&svg, "Side view test", &sole, &obstacle).unwrap();
        assert_svg(&svg, &["Side view test", "x [m]", "z [m]", "obstacle"]);
        assert!(!std::fs::read_to_string(&svg).unwrap().contains("y [m]"));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn plot_degenerate_data() {
        let d = temp_dir("degenerate");
        let cases: Vec<(&str, Vec<Series>)> = vec![
            ("no_series", vec![]),
            ("empty", vec![Series::line("e", vec![], vec![], 0)]),
            ("single", vec![Series::points("p", vec![1.0], vec![2.0], 0)]),
            (
                "single_line",
                vec![Series::line("p", vec![0.0], vec![0.0], 0)],
            ),
            (
                "all_nan",
                vec![Series::line("n", vec![f64::NAN; 4], vec![1.0; 4], 0)],
            ),
            (
                "inf",
                vec![Series::line(
                    "i",
                    vec![0.0, 1.0, 2.0],
                    vec![f64::NEG_INFINITY, 1.0, 3.0],
                    0,
                )],
            ),
            (
                "constant",
                vec![Series::line("c", vec![0.0, 1.0], vec![5.0, 5.0], 0)],
            ),
        ];
        for (name, s) in &cases {
            for ext in ["svg", "png"] {
                let p = d.join(format!("{name}.{ext}"));
                line_plot(&p, name, "x", "y", s).unwrap();
                xy_plot_equal_aspect(&p, name, s, &[]).unwrap();
                if ext == "png" {
                    assert_png(&p);
                } else {
                    assert_svg(&p, &[name]);
                }
            }
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn plot_errors_name_the_path() {
        let d = temp_dir("errors");
        let bad_ext = d.join("plot.jpg");
        let e = line_plot(&bad_ext, "t", "x", "y", &[]).unwrap_err();
        assert!(format!("{e:#}").contains("plot.jpg"), "{e:#}");
        assert!(!bad_ext.exists());
        let mismatch = d.join("mismatch.svg");
        let s = Series::line("bad", vec![0.0, 1.0], vec![0.0], 0);
        let e = line_plot(&mismatch, "t", "x", "y", &[s]).unwrap_err();
        let msg = format!("{e:#}");
        assert!(
            msg.contains("mismatch.svg") && msg.contains("'bad'"),
            "{msg}"
        );
        // A directory in place of the file cannot be written.
        let dir_as_file = d.join("sub.png");
        std::fs::create_dir_all(&dir_as_file).unwrap();
        let s = Series::line("a", vec![0.0, 1.0], vec![0.0, 1.0], 0);
        let e = line_plot(&dir_as_file, "t", "x", "y", &[s]).unwrap_err();
        assert!(format!("{e:#}").contains("sub.png"), "{e:#}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn plot_creates_parent_dirs() {
        let d = temp_dir("parents");
        let p = d.join("a/b/c.svg");
        line_plot(&p, "nested", "x", "y", &demo_series()).unwrap();
        assert_svg(&p, &["nested"]);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn plot_tick_labels_are_clean() {
        assert_eq!(tick_label(-1.3e-17, 0.22, 8), "0");
        assert_eq!(tick_label(0.05, 0.22, 8), "0.05");
        assert_eq!(tick_label(0.1, 0.22, 8), "0.1");
        assert_eq!(tick_label(0.30000000000000004, 1.0, 10), "0.3");
        assert_eq!(tick_label(-0.25, 4.0, 10), "-0.25");
        assert_eq!(tick_label(1500.0, 4000.0, 10), "1500");
        assert_eq!(tick_label(2.5e-6, 1e-5, 10), "0.0000025");
    }

    #[test]
    fn plot_padded_range_rules() {
        let r = padded_range([0.0, 10.0].into_iter());
        assert!((r.start + 0.5).abs() < 1e-12 && (r.end - 10.5).abs() < 1e-12);
        let r = padded_range([f64::NAN, 2.0, f64::INFINITY, 4.0].into_iter());
        assert!((r.start - 1.9).abs() < 1e-12 && (r.end - 4.1).abs() < 1e-12);
        let r = padded_range([3.0].into_iter());
        assert!(r.start < 3.0 && r.end > 3.0);
        let r = padded_range([0.0, 0.0].into_iter());
        assert_eq!(r, -0.5..0.5);
        assert_eq!(padded_range(std::iter::empty()), 0.0..1.0);
        let r = padded_range([f64::MAX, -f64::MAX].into_iter());
        assert!(r.start.is_finite() && r.end.is_finite() && r.start < r.end);
    }

    #[test]
    fn plot_equal_aspect_ranges_have_equal_scale() {
        for (xr, yr, w, h) in [
            (0.0..2.0, -0.1..0.1, 700u32, 400u32),
            (0.0..0.1, -3.0..1.0, 700, 400),
            (-1.0..1.0, -1.0..1.0, 300, 600),
        ] {
            let (ax, ay) = equal_aspect_ranges(xr.clone(), yr.clone(), w, h);
            let kx = (ax.end - ax.start) / f64::from(w);
            let ky = (ay.end - ay.start) / f64::from(h);
            assert!((kx - ky).abs() <= 1e-12 * kx, "{kx} vs {ky}");
            // The data box is still inside.
            assert!(ax.start <= xr.start + 1e-12 && ax.end >= xr.end - 1e-12);
            assert!(ay.start <= yr.start + 1e-12 && ay.end >= yr.end - 1e-12);
        }
    }
}
