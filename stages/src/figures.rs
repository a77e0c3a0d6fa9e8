//! `figures`: SVG figures like the report's: demos with objects, constraints over time, GMM ellipses, GMR ±2σ, and
//! the reproduction with new (and moved) object positions over the faded demos. Pure: draws into strings.
//!
//! ```yaml
//! figures:
//!   kind: figures
//!   inputs: { constraints: constraints/constraints, model: gmm/model, regression: gmr/regression, trajectory: reproduction/trajectory }
//! ```

use crate::typed::TypedStage;
use crate::types::{Constraints, FigurePng, FigureSvg, GmmSet, GmrSet, Reproduction};
use pipeline::{Port, StageContext, StageError};
use plotters::coord::Shift;
use plotters::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub struct Figures;

/// Params of `figures`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Width of each panel in pixels (default 420).
    #[serde(default = "default_width")]
    pub panel_width: u32,
    /// Height of each panel in pixels (default 260).
    #[serde(default = "default_height")]
    pub panel_height: u32,
    /// Resolution of the PNGs in dots per inch (default 96: one PNG pixel per SVG pixel; 300 for print). The
    /// PNG is the SVG rasterized (anti-aliased) at `dpi / 96` times its size, and records the DPI.
    #[serde(default = "default_dpi")]
    pub dpi: u32,
    /// Shapes drawn for objects besides their marker, by object name: `{ obstacle: { bar_to: [0.5, 0.0] } }`
    /// draws a bar from the object (the obstacle's top) down to a fixed point.
    #[serde(default)]
    pub shapes: std::collections::BTreeMap<String, Shape>,
}

/// How an object is drawn besides its marker.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Shape {
    /// A bar from the object's origin to this fixed point (world coordinates).
    pub bar_to: Vec<f64>,
    /// Width of the bar in data units (default 0.03).
    #[serde(default = "default_bar_width")]
    pub width: f64,
}

fn default_dpi() -> u32 {
    96
}
fn default_bar_width() -> f64 {
    0.03
}

fn default_width() -> u32 {
    420
}
fn default_height() -> u32 {
    260
}

impl TypedStage for Figures {
    type Params = Params;
    const KIND: &'static str = "figures";
    // 2: equal scales on x–y panels, y labels on every panel, tick labels without `-0`.
    // 3: legends for demos and ±2σ, labels beside their markers.
    // 4: 3-D data in two projections (x–y and x–z).
    // 5: PNGs rasterized from the SVG (anti-aliased, `dpi`), legends on every figure, turned objects drawn with
    //    their axis, shapes, the reproduction input optional.
    const VERSION: u32 = 5;
    const SUMMARY: &'static str = "SVG figures of demos, constraints, GMM, GMR and the reproduction";
    const INPUTS: &'static [Port] = &[
        Port::new::<Constraints>("constraints", "task-space constraints (with the demos)"),
        Port::new::<GmmSet>("model", "the GMMs"),
        Port::new::<GmrSet>("regression", "the GMR output"),
        Port::new::<Reproduction>("trajectory", "the reproduction (without it, the last figure shows the demos only)")
            .optional(),
    ];
    const OUTPUTS: &'static [Port] = &[
        Port::new::<FigureSvg>("demos", "demonstrations and objects"),
        Port::new::<FigureSvg>("constraints", "constraints against time, per frame"),
        Port::new::<FigureSvg>("gmm", "GMM 2σ ellipses over the constraints"),
        Port::new::<FigureSvg>("gmr", "GMR mean with a ±2σ band"),
        Port::new::<FigureSvg>("reproduction", "reproduced trajectory for the new objects"),
        Port::new::<FigurePng>("demos_png", "demonstrations and objects (PNG)"),
        Port::new::<FigurePng>("constraints_png", "constraints against time (PNG)"),
        Port::new::<FigurePng>("gmm_png", "GMM ellipses (PNG)"),
        Port::new::<FigurePng>("gmr_png", "GMR ±2σ (PNG)"),
        Port::new::<FigurePng>("reproduction_png", "reproduction (PNG)"),
    ];

    fn validate(p: &Params) -> Vec<pipeline::ParamError> {
        let mut e = check_panels(p.panel_width, p.panel_height, p.dpi);
        for (name, s) in &p.shapes {
            if !(2..=3).contains(&s.bar_to.len()) || !s.bar_to.iter().all(|v| v.is_finite()) {
                e.push(pipeline::ParamError::new(
                    &["shapes", name, "bar_to"],
                    format!("`shapes.{name}.bar_to` must be 2 or 3 finite numbers"),
                ));
            }
            if !(s.width.is_finite() && s.width > 0.0) {
                e.push(pipeline::ParamError::new(
                    &["shapes", name, "width"],
                    format!("`shapes.{name}.width` must be > 0, got {}", s.width),
                ));
            }
        }
        e
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let c: Constraints = ctx.input("constraints")?;
        let m: GmmSet = ctx.input("model")?;
        let g: GmrSet = ctx.input("regression")?;
        let r: Option<Reproduction> = ctx.input_opt("trajectory")?;
        for f in &m.frames {
            if f.model.means.first().map_or(0, Vec::len) != c.dims + 1 {
                return Err(StageError::new(format!(
                    "model frame `{}` is not over time plus {} dimensions like the constraints",
                    f.name, c.dims
                )));
            }
        }
        if g.frames.iter().any(|f| f.means.first().is_some_and(|x| x.len() != c.dims))
            || r.as_ref().and_then(|r| r.mean.first()).is_some_and(|x| x.len() != c.dims)
        {
            return Err(StageError::new(format!(
                "the regression or the trajectory is not {}-D like the constraints",
                c.dims
            )));
        }
        if c.dims < 2 {
            return Err(StageError::new("figures need at least 2-D positions"));
        }
        let size = (p.panel_width, p.panel_height);
        let shapes = &p.shapes;
        let figures: [(&str, &dyn Figure); 5] = [
            ("demos", &DemosFigure { c: &c, size, shapes }),
            ("constraints", &GridFigure { c: &c, model: None, gmr: None, size, what: "constraint" }),
            ("gmm", &GridFigure { c: &c, model: Some(&m), gmr: None, size, what: "GMM" }),
            ("gmr", &GridFigure { c: &c, model: None, gmr: Some(&g), size, what: "GMR" }),
            ("reproduction", &ReproductionFigure { c: &c, r: r.as_ref(), size, shapes }),
        ];
        for (name, f) in figures {
            ctx.check_cancel()?;
            let svg = f.svg()?;
            ctx.output(&format!("{name}_png"), &FigurePng(rasterize(&svg, p.dpi)?))?;
            ctx.output(name, &FigureSvg(svg.into_bytes()))?;
        }
        Ok(())
    }
}

/// The panel size and resolution checks every figure stage shares.
pub(crate) fn check_panels(width: u32, height: u32, dpi: u32) -> Vec<pipeline::ParamError> {
    let mut e = Vec::new();
    for (name, v) in [("panel_width", width), ("panel_height", height)] {
        if !(100..=4000).contains(&v) {
            e.push(pipeline::ParamError::new(&[name], format!("`{name}` must be in 100..=4000, got {v}")));
        }
    }
    if !(72..=600).contains(&dpi) {
        e.push(pipeline::ParamError::new(&["dpi"], format!("`dpi` must be in 72..=600, got {dpi}")));
    }
    e
}

pub(crate) const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

pub(crate) fn draw_error<E: std::fmt::Debug>(e: E) -> StageError {
    StageError::new(format!("drawing a figure failed: {e:?}"))
}

/// Bounds of 2-D points with a 5 % margin.
pub(crate) fn bounds(points: impl Iterator<Item = (f64, f64)>) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for (x, y) in points {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    let pad = |a: f64, b: f64| {
        let m = ((b - a) * 0.05).max(1e-6);
        (a - m, b + m)
    };
    (pad(x0, x1), pad(y0, y1))
}

pub(crate) const AXES: [&str; 3] = ["x", "y", "z"];

/// The planes a world figure shows: x–y in 2-D; x–y and x–z in 3-D (never 3-D data silently as x–y).
pub(crate) fn projections(dims: usize) -> &'static [(usize, usize)] {
    if dims >= 3 { &[(0, 1), (0, 2)] } else { &[(0, 1)] }
}

/// Draws one panel per projection, side by side, with `draw(panel, a, b)` for the plane of axes a and b.
pub(crate) fn each_projection<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    dims: usize,
    mut draw: impl FnMut(&DrawingArea<DB, Shift>, usize, usize) -> Result<(), StageError>,
) -> Result<(), StageError> {
    let planes = projections(dims);
    for (panel, &(a, b)) in area.split_evenly((1, planes.len())).iter().zip(planes) {
        draw(panel, a, b)?;
    }
    Ok(())
}

/// The 2-D axis type of the world panels.
pub(crate) type World = Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>;

pub(crate) fn world_panel<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    title: &str,
    axes: (usize, usize),
    pts: impl Iterator<Item = (f64, f64)>,
) -> Result<ChartContext<'a, DB, World>, StageError> {
    let (w, h) = area.dim_in_pixel();
    // Plot area without the caption, margins and label areas (as laid out below), for equal scales on x and y.
    let plot = (f64::from(w.saturating_sub(16 + 40)).max(1.0), f64::from(h.saturating_sub(16 + 28 + 24)).max(1.0));
    let ((x0, x1), (y0, y1)) = equal_aspect(bounds(pts), plot);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(40)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(draw_error)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE.mix(0.0))
        .x_desc(AXES[axes.0])
        .y_desc(AXES[axes.1])
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .draw()
        .map_err(draw_error)?;
    Ok(chart)
}

/// Widens the smaller of the two ranges so that one unit is as long on x as on y in a plot of `plot` pixels.
fn equal_aspect(((x0, x1), (y0, y1)): ((f64, f64), (f64, f64)), plot: (f64, f64)) -> ((f64, f64), (f64, f64)) {
    let (sx, sy) = ((x1 - x0) / plot.0, (y1 - y0) / plot.1);
    let s = sx.max(sy);
    let widen = |a: f64, b: f64, px: f64| {
        let half = s * px / 2.0;
        let mid = f64::midpoint(a, b);
        (mid - half, mid + half)
    };
    (widen(x0, x1, plot.0), widen(y0, y1, plot.1))
}

/// A tick label with no more digits than it needs and never `-0`.
pub(crate) fn tick(v: f64) -> String {
    let text = format!("{v:.3}");
    let text = text.trim_end_matches('0').trim_end_matches('.').to_owned();
    if text == "-0" || text.is_empty() { "0".into() } else { text }
}

/// A figure that can be drawn on any plotters backend.
pub(crate) trait Figure {
    /// Width and height in pixels.
    fn pixels(&self) -> (u32, u32);
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), StageError>
    where
        Self: Sized;
    fn svg(&self) -> Result<String, StageError>;
}


/// Implements the SVG rendering of a figure type; the PNG is that SVG rasterized ([`rasterize`]).
macro_rules! renderings {
    () => {
        fn svg(&self) -> Result<String, StageError> {
            register_font();
            let mut svg = String::new();
            {
                let area = SVGBackend::with_string(&mut svg, self.pixels()).into_drawing_area();
                area.fill(&WHITE).map_err(draw_error)?;
                self.draw(&area)?;
                area.present().map_err(draw_error)?;
            }
            Ok(svg)
        }
    };
}
pub(crate) use renderings;

/// The bundled DejaVu Sans (Bitstream Vera license, see `assets/`), so text needs no system font: plotters measures
/// with it, and the rasterizer draws with it.
const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

pub(crate) fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Rasterizes an SVG (resvg, anti-aliased) at `dpi / 96` times its size onto white, as a PNG that records its DPI.
pub(crate) fn rasterize(svg: &str, dpi: u32) -> Result<Vec<u8>, StageError> {
    static FONTS: std::sync::OnceLock<std::sync::Arc<resvg::usvg::fontdb::Database>> = std::sync::OnceLock::new();
    let fonts = FONTS.get_or_init(|| {
        let mut db = resvg::usvg::fontdb::Database::new();
        db.load_font_data(FONT.to_vec());
        db.set_sans_serif_family("DejaVu Sans");
        std::sync::Arc::new(db)
    });
    let options = resvg::usvg::Options { fontdb: std::sync::Arc::clone(fonts), ..resvg::usvg::Options::default() };
    let tree = resvg::usvg::Tree::from_str(svg, &options).map_err(draw_error)?;
    let scale = dpi as f32 / 96.0;
    let size = tree.size().to_int_size().scale_by(scale).ok_or_else(|| StageError::new("figure too large"))?;
    let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height())
        .ok_or_else(|| StageError::new("figure too large to rasterize"))?;
    pixmap.fill(resvg::tiny_skia::Color::WHITE);
    resvg::render(&tree, resvg::tiny_skia::Transform::from_scale(scale, scale), &mut pixmap.as_mut());
    // Opaque on white, so the premultiplied RGBA is plain RGB.
    let rgb: Vec<u8> = pixmap.data().chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, size.width(), size.height());
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let per_metre = (f64::from(dpi) / 0.0254).round() as u32;
    encoder.set_pixel_dims(Some(png::PixelDimensions { xppu: per_metre, yppu: per_metre, unit: png::Unit::Meter }));
    let mut writer = encoder.write_header().map_err(draw_error)?;
    writer.write_image_data(&rgb).map_err(draw_error)?;
    writer.finish().map_err(draw_error)?;
    Ok(out)
}

struct DemosFigure<'a> {
    c: &'a Constraints,
    size: (u32, u32),
    shapes: &'a std::collections::BTreeMap<String, Shape>,
}

impl Figure for DemosFigure<'_> {
    fn pixels(&self) -> (u32, u32) {
        (self.size.0 * 2 * projections(self.c.dims).len() as u32, self.size.1 * 2)
    }
    renderings!();
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), StageError> {
        each_projection(area, self.c.dims, |panel, a, b| self.projection(panel, a, b))
    }
}

impl DemosFigure<'_> {
    /// An object's axis arrow: a tenth of the larger extent of the demos.
    fn arrow_length(&self, a: usize, b: usize) -> f64 {
        let ((x0, x1), (y0, y1)) = bounds(self.c.demos_ee.iter().flatten().map(|p| (p[a], p[b])));
        0.1 * (x1 - x0).max(y1 - y0)
    }

    fn projection<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        a: usize,
        b: usize,
    ) -> Result<(), StageError> {
        let c = self.c;
        let pts = c
            .demos_ee
            .iter()
            .flatten()
            .map(|p| (p[a], p[b]))
            .chain(c.frames.iter().flat_map(|f| f.origins.iter().map(|o| (o[a], o[b]))));
        let mut chart = world_panel(area, "demonstrations and objects", (a, b), pts)?;
        for (i, d) in c.demos_ee.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            chart
                .draw_series(LineSeries::new(d.iter().map(|p| (p[a], p[b])), color.stroke_width(2)))
                .map_err(draw_error)?
                .label(format!("demo {}", i + 1))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], color.stroke_width(2)));
            for f in &c.frames {
                let o = &f.origins[i];
                if let Some(shape) = self.shapes.get(&f.name) {
                    draw_bar(&mut chart, o, shape, (a, b), color)?;
                }
                chart.draw_series([Circle::new((o[a], o[b]), 5, color.filled())]).map_err(draw_error)?;
                if let Some(axis) = f.axes.get(i) {
                    draw_axis(&mut chart, o, axis, (a, b), self.arrow_length(a, b), color)?;
                }
                let text = EmptyElement::at((o[a], o[b])) + Text::new(f.name.clone(), (7, -14), ("sans-serif", 12).into_font());
                chart.draw_series([text]).map_err(draw_error)?;
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(draw_error)?;
        Ok(())
    }
}

/// One row per frame, one column per constraint dimension: the demos' constraint against time, with GMM ellipses
/// or a GMR band on top.
struct GridFigure<'a> {
    c: &'a Constraints,
    model: Option<&'a GmmSet>,
    gmr: Option<&'a GmrSet>,
    size: (u32, u32),
    what: &'a str,
}

impl Figure for GridFigure<'_> {
    fn pixels(&self) -> (u32, u32) {
        (self.size.0 * self.c.dims.max(1) as u32, self.size.1 * self.c.frames.len().max(1) as u32)
    }
    renderings!();
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), StageError> {
        let (c, model, gmr, what) = (self.c, self.model, self.gmr, self.what);
        let rows = c.frames.len().max(1);
        let cols = c.dims.max(1);
        let panels = area.split_evenly((rows, cols));
        for (fi, frame) in c.frames.iter().enumerate() {
            for d in 0..cols {
                let panel = &panels[fi * cols + d];
                let mut pts: Vec<(f64, f64)> = frame
                    .demos
                    .iter()
                    .flat_map(|demo| c.time_secs.iter().zip(demo).map(move |(t, y)| (*t, y[d])))
                    .collect();
                if let Some(g) = gmr.and_then(|g| g.frames.iter().find(|f| f.name == frame.name)) {
                    let gt = gmr.map(|g| g.time_secs.clone()).unwrap_or_default();
                    for (i, t) in gt.iter().enumerate() {
                        let s = 2.0 * g.covariances[i][d][d].max(0.0).sqrt();
                        pts.push((*t, g.means[i][d] - s));
                        pts.push((*t, g.means[i][d] + s));
                    }
                }
                let ((x0, x1), (y0, y1)) = bounds(pts.iter().copied());
                let axis = ["x", "y", "z"].get(d).copied().unwrap_or("?");
                let mut chart = ChartBuilder::on(panel)
                    .caption(format!("{what}: {} frame, {axis}", frame.name), ("sans-serif", 14))
                    .margin(6)
                    .x_label_area_size(26)
                    .y_label_area_size(44)
                    .build_cartesian_2d(x0..x1, y0..y1)
                    .map_err(draw_error)?;
                chart
                    .configure_mesh()
                    .light_line_style(WHITE.mix(0.0))
                    .x_desc("t (s)")
                    .y_desc(format!("{axis} in frame"))
                    .x_label_formatter(&|v| tick(*v))
                    .y_label_formatter(&|v| tick(*v))
                    .draw()
                    .map_err(draw_error)?;
                // The first panel carries the legend (the others share it).
                let first = fi == 0 && d == 0;
                let faded = model.is_some() || gmr.is_some();
                for (i, demo) in frame.demos.iter().enumerate() {
                    let color = if faded { RGBColor(170, 170, 170) } else { PALETTE[i % PALETTE.len()] };
                    let series = chart
                        .draw_series(LineSeries::new(
                            c.time_secs.iter().zip(demo).map(|(t, y)| (*t, y[d])),
                            color.stroke_width(1),
                        ))
                        .map_err(draw_error)?;
                    if first && (!faded || i == 0) {
                        let label = if faded { "demonstrations".to_owned() } else { format!("demo {}", i + 1) };
                        series
                            .label(label)
                            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], color.stroke_width(2)));
                    }
                }
                if let Some(fm) = model.and_then(|m| m.frames.iter().find(|f| f.name == frame.name)) {
                    for k in 0..fm.model.priors.len() {
                        let mu = (fm.model.means[k][0], fm.model.means[k][d + 1]);
                        let cov = &fm.model.covariances[k];
                        let e = ellipse(mu, [[cov[0][0], cov[0][d + 1]], [cov[d + 1][0], cov[d + 1][d + 1]]], 2.0);
                        let color = PALETTE[k % PALETTE.len()];
                        chart.draw_series([Polygon::new(e.clone(), color.mix(0.25).filled())]).map_err(draw_error)?;
                        let series = chart.draw_series([PathElement::new(e, color.stroke_width(2))]).map_err(draw_error)?;
                        if first {
                            series.label(format!("component {} (2σ)", k + 1)).legend(move |(x, y)| {
                                Rectangle::new([(x, y - 5), (x + 16, y + 5)], color.mix(0.4).filled())
                            });
                        }
                    }
                }
                if let Some(g) = gmr.and_then(|g| g.frames.iter().find(|f| f.name == frame.name)) {
                    let gt = &gmr.map(|g| g.time_secs.clone()).unwrap_or_default();
                    let upper: Vec<(f64, f64)> = gt
                        .iter()
                        .enumerate()
                        .map(|(i, t)| (*t, g.means[i][d] + 2.0 * g.covariances[i][d][d].max(0.0).sqrt()))
                        .collect();
                    let lower: Vec<(f64, f64)> = gt
                        .iter()
                        .enumerate()
                        .rev()
                        .map(|(i, t)| (*t, g.means[i][d] - 2.0 * g.covariances[i][d][d].max(0.0).sqrt()))
                        .collect();
                    let band: Vec<(f64, f64)> = upper.into_iter().chain(lower).collect();
                    let series =
                        chart.draw_series([Polygon::new(band, PALETTE[0].mix(0.25).filled())]).map_err(draw_error)?;
                    if first {
                        series
                            .label("±2σ")
                            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], PALETTE[0].mix(0.3).filled()));
                    }
                    let series = chart
                        .draw_series(LineSeries::new(
                            gt.iter().enumerate().map(|(i, t)| (*t, g.means[i][d])),
                            PALETTE[0].stroke_width(2),
                        ))
                        .map_err(draw_error)?;
                    if first {
                        series
                            .label("GMR mean")
                            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], PALETTE[0].stroke_width(2)));
                    }
                }
                if first {
                    legend(&mut chart)?;
                }
            }
        }
        Ok(())
    }
}

struct ReproductionFigure<'a> {
    c: &'a Constraints,
    shapes: &'a std::collections::BTreeMap<String, Shape>,
    r: Option<&'a Reproduction>,
    size: (u32, u32),
}

impl Figure for ReproductionFigure<'_> {
    fn pixels(&self) -> (u32, u32) {
        (self.size.0 * 2 * projections(self.c.dims).len() as u32, self.size.1 * 2)
    }
    renderings!();
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), StageError> {
        each_projection(area, self.c.dims, |panel, a, b| self.projection(panel, a, b))
    }
}

impl ReproductionFigure<'_> {
    fn projection<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        a: usize,
        b: usize,
    ) -> Result<(), StageError> {
        let c = self.c;
        let demo_pts = c.demos_ee.iter().flatten().map(|p| (p[a], p[b]));
        let Some(r) = self.r else {
            // No reproduction wired: the demos alone, said in the title.
            let mut chart = world_panel(area, "no reproduction wired: the demonstrations", (a, b), demo_pts)?;
            self.demos(&mut chart, a, b)?;
            return legend(&mut chart);
        };
        let pts = demo_pts
            .chain(r.mean.iter().map(|p| (p[a], p[b])))
            .chain(r.frames.iter().flat_map(|f| f.origin.iter().map(|o| (o[a], o[b]))));
        let mut chart = world_panel(area, "reproduction for the new object positions", (a, b), pts)?;
        self.demos(&mut chart, a, b)?;
        let step = (r.mean.len() / 12).max(1);
        for (j, i) in (0..r.mean.len()).step_by(step).enumerate() {
            let cov = &r.covariance[i];
            let e = ellipse((r.mean[i][a], r.mean[i][b]), [[cov[a][a], cov[a][b]], [cov[b][a], cov[b][b]]], 2.0);
            let series = chart.draw_series([Polygon::new(e, PALETTE[0].mix(0.12).filled())]).map_err(draw_error)?;
            if j == 0 {
                series
                    .label("±2σ")
                    .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], PALETTE[0].mix(0.3).filled()));
            }
        }
        chart
            .draw_series(LineSeries::new(r.mean.iter().map(|p| (p[a], p[b])), PALETTE[0].stroke_width(3)))
            .map_err(draw_error)?
            .label("reproduction")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], PALETTE[0].stroke_width(3)));
        let ((x0, x1), (y0, y1)) = bounds(c.demos_ee.iter().flatten().map(|p| (p[a], p[b])));
        let arrow = 0.1 * (x1 - x0).max(y1 - y0);
        for (h, f) in r.frames.iter().enumerate() {
            let color = PALETTE[(h + 1) % PALETTE.len()];
            // Distinct poses in time order (an object that moves is drawn where it was and where it went).
            let mut seen: Vec<usize> = Vec::new();
            for i in 0..f.origin.len() {
                let same = |k: &usize| f.origin[*k] == f.origin[i] && f.axis.get(*k) == f.axis.get(i);
                if !seen.iter().any(same) {
                    seen.push(i);
                }
            }
            if seen.len() > 1 {
                chart
                    .draw_series(LineSeries::new(seen.iter().map(|&i| (f.origin[i][a], f.origin[i][b])), color.stroke_width(1)))
                    .map_err(draw_error)?;
            }
            for (k, &i) in seen.iter().enumerate() {
                let o = &f.origin[i];
                if let Some(shape) = self.shapes.get(&f.name) {
                    draw_bar(&mut chart, o, shape, (a, b), color)?;
                }
                let label = if k == 0 { f.name.clone() } else { format!("{} (moved)", f.name) };
                let style = if k + 1 == seen.len() { color.filled() } else { color.stroke_width(2) };
                chart.draw_series([Circle::new((o[a], o[b]), 6, style)]).map_err(draw_error)?;
                if let Some(axis) = f.axis.get(i) {
                    draw_axis(&mut chart, o, axis, (a, b), arrow, color)?;
                }
                // The label sits beside its marker, not on it.
                let text = EmptyElement::at((o[a], o[b])) + Text::new(label, (9, -16), ("sans-serif", 12).into_font());
                chart.draw_series([text]).map_err(draw_error)?;
            }
        }
        legend(&mut chart)
    }

    fn demos<DB: DrawingBackend>(&self, chart: &mut ChartContext<'_, DB, World>, a: usize, b: usize) -> Result<(), StageError> {
        let grey = RGBColor(200, 200, 200);
        for (i, d) in self.c.demos_ee.iter().enumerate() {
            let series = chart
                .draw_series(LineSeries::new(d.iter().map(|p| (p[a], p[b])), grey.stroke_width(1)))
                .map_err(draw_error)?;
            if i == 0 {
                series
                    .label("demonstrations")
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], grey.stroke_width(2)));
            }
        }
        Ok(())
    }
}

/// The series' legend in the panel's corner.
pub(crate) fn legend<'a, DB: DrawingBackend + 'a>(chart: &mut ChartContext<'a, DB, World>) -> Result<(), StageError> {
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(draw_error)
}

/// An object's x axis: a line of `length` from its origin along the axis, with a dot at the tip.
fn draw_axis<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, World>,
    o: &[f64],
    axis: &[f64],
    (a, b): (usize, usize),
    length: f64,
    color: RGBColor,
) -> Result<(), StageError> {
    let tip = (o[a] + length * axis[a], o[b] + length * axis[b]);
    chart.draw_series([PathElement::new([(o[a], o[b]), tip], color.stroke_width(2))]).map_err(draw_error)?;
    chart.draw_series([Circle::new(tip, 3, color.filled())]).map_err(draw_error)?;
    Ok(())
}

/// A bar from an object's origin to the shape's fixed point, `width` wide in data units.
fn draw_bar<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, World>,
    o: &[f64],
    shape: &Shape,
    (a, b): (usize, usize),
    color: RGBColor,
) -> Result<(), StageError> {
    let (Some(&ta), Some(&tb)) = (shape.bar_to.get(a), shape.bar_to.get(b)) else { return Ok(()) };
    let (dx, dy) = (ta - o[a], tb - o[b]);
    let len = dx.hypot(dy);
    if len == 0.0 {
        return Ok(());
    }
    let (nx, ny) = (-dy / len * shape.width / 2.0, dx / len * shape.width / 2.0);
    let corners = vec![(o[a] + nx, o[b] + ny), (ta + nx, tb + ny), (ta - nx, tb - ny), (o[a] - nx, o[b] - ny)];
    chart.draw_series([Polygon::new(corners, color.mix(0.35).filled())]).map_err(draw_error)?;
    Ok(())
}

/// Points of the `scale`-σ ellipse of a 2×2 covariance around `mu`.
fn ellipse(mu: (f64, f64), cov: [[f64; 2]; 2], scale: f64) -> Vec<(f64, f64)> {
    let (a, b, d) = (cov[0][0], cov[0][1], cov[1][1]);
    let tr = a + d;
    let det = a * d - b * b;
    let disc = ((tr * tr / 4.0) - det).max(0.0).sqrt();
    let (l1, l2) = ((tr / 2.0 + disc).max(0.0), (tr / 2.0 - disc).max(0.0));
    let angle = if b.abs() > 1e-300 {
        (l1 - a).atan2(b)
    } else if a >= d {
        0.0
    } else {
        std::f64::consts::FRAC_PI_2
    };
    let (s, c) = angle.sin_cos();
    (0..=48)
        .map(|i| {
            let th = std::f64::consts::TAU * f64::from(i) / 48.0;
            let (x, y) = (scale * l1.sqrt() * th.cos(), scale * l2.sqrt() * th.sin());
            (mu.0 + c * x - s * y, mu.1 + s * x + c * y)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejected_params() {
        let p = |w, h| Params { panel_width: w, panel_height: h, dpi: 96, shapes: std::collections::BTreeMap::default() };
        let v = |w, h| Figures::validate(&p(w, h));
        assert_eq!(v(99, 260)[0].path, ["panel_width"]);
        assert_eq!(v(4001, 260)[0].path, ["panel_width"]);
        assert_eq!(v(420, 99)[0].path, ["panel_height"]);
        assert_eq!(v(420, 4001)[0].path, ["panel_height"]);
        assert!(v(420, 260).is_empty());
        assert_eq!(Figures::validate(&Params { dpi: 1200, ..p(420, 260) })[0].path, ["dpi"]);
        let bad = Shape { bar_to: vec![0.0], width: 0.0 };
        let e = Figures::validate(&Params { shapes: [("obstacle".to_owned(), bad)].into(), ..p(420, 260) });
        assert_eq!(e.iter().map(|e| e.path.join(".")).collect::<Vec<_>>(), ["shapes.obstacle.bar_to", "shapes.obstacle.width"]);
    }

    #[test]
    fn three_d_data_is_drawn_in_two_projections() {
        let frame = crate::types::FrameConstraint {
            name: "cup".into(),
            demos: vec![crate::types::Rows::from(vec![vec![0.0, 0.0, 0.0], vec![1.0, 1.0, 2.0]])],
            origins: vec![vec![1.0, 1.0, 2.0]],
            axes: Vec::new(),
        };
        let c = Constraints {
            dims: 3,
            time_secs: vec![0.0, 1.0],
            frames: vec![frame],
            demos_ee: vec![crate::types::Rows::from(vec![vec![0.0, 0.0, 0.0], vec![1.0, 1.0, 2.0]])],
        };
        let shapes = std::collections::BTreeMap::new();
        let fig = DemosFigure { c: &c, size: (300, 200), shapes: &shapes };
        assert_eq!(fig.pixels().0, 1200, "two panels side by side");
        let svg = fig.svg().unwrap();
        assert_eq!(svg.matches("demonstrations and objects").count(), 2, "one panel per projection");
        assert!(svg.contains(">\nz\n</text>"), "the x–z panel is labelled");
        assert_eq!(projections(2), &[(0, 1)]);
    }

    fn turned_object() -> Constraints {
        let frame = crate::types::FrameConstraint {
            name: "sheet".into(),
            demos: vec![crate::types::Rows::from(vec![vec![0.0, 0.0], vec![1.0, 1.0]])],
            origins: vec![vec![0.5, 0.5]],
            axes: vec![vec![0.0, 1.0]],
        };
        Constraints {
            dims: 2,
            time_secs: vec![0.0, 1.0],
            frames: vec![frame],
            demos_ee: vec![crate::types::Rows::from(vec![vec![0.0, 0.0], vec![1.0, 1.0]])],
        }
    }

    #[test]
    fn png_resolution_follows_dpi_and_is_recorded() {
        let c = turned_object();
        let shapes = std::collections::BTreeMap::new();
        let svg = DemosFigure { c: &c, size: (200, 150), shapes: &shapes }.svg().unwrap();
        for (dpi, width) in [(96, 400), (192, 800)] {
            let png = rasterize(&svg, dpi).unwrap();
            let decoder = png::Decoder::new(std::io::Cursor::new(png));
            let reader = decoder.read_info().unwrap();
            let info = reader.info();
            assert_eq!(info.width, width, "dpi {dpi}");
            let dims = info.pixel_dims.unwrap();
            assert_eq!(dims.xppu, (f64::from(dpi) / 0.0254).round() as u32);
        }
    }

    #[test]
    fn turned_objects_show_their_axis_and_shapes_are_drawn() {
        let c = turned_object();
        let plain = std::collections::BTreeMap::new();
        let bar = [("sheet".to_owned(), Shape { bar_to: vec![0.5, 0.0], width: 0.05 })].into();
        let without = DemosFigure { c: &c, size: (200, 150), shapes: &plain }.svg().unwrap();
        let with = DemosFigure { c: &c, size: (200, 150), shapes: &bar }.svg().unwrap();
        assert!(with.matches("<polygon").count() > without.matches("<polygon").count(), "the bar is a polygon");
        let mut unturned = turned_object();
        unturned.frames[0].axes.clear();
        let no_axis = DemosFigure { c: &unturned, size: (200, 150), shapes: &plain }.svg().unwrap();
        assert!(without.matches("<circle").count() > no_axis.matches("<circle").count(), "the axis tip is drawn");
    }

    #[test]
    fn without_a_reproduction_the_last_figure_says_so() {
        let c = turned_object();
        let shapes = std::collections::BTreeMap::new();
        let svg = ReproductionFigure { c: &c, shapes: &shapes, r: None, size: (200, 150) }.svg().unwrap();
        assert!(svg.contains("no reproduction wired"));
    }

    #[test]
    fn ticks_have_no_negative_zero_and_world_panels_have_equal_scales() {
        assert_eq!(tick(-0.0), "0");
        assert_eq!(tick(-0.0001), "0");
        assert_eq!(tick(0.25), "0.25");
        assert_eq!(tick(-1.5), "-1.5");
        assert_eq!(tick(2.0), "2");
        let ((x0, x1), (y0, y1)) = equal_aspect(((0.0, 1.0), (0.0, 0.2)), (400.0, 200.0));
        assert!(((x1 - x0) / 400.0 - (y1 - y0) / 200.0).abs() < 1e-12, "one unit per pixel on both axes");
        assert!(x0 <= 0.0 && x1 >= 1.0 && y0 <= 0.0 && y1 >= 0.2, "the data still fits");
    }

    #[test]
    fn ellipse_axes_follow_the_covariance() {
        let e = ellipse((0.0, 0.0), [[4.0, 0.0], [0.0, 1.0]], 1.0);
        let max_x = e.iter().map(|p| p.0.abs()).fold(0.0, f64::max);
        let max_y = e.iter().map(|p| p.1.abs()).fold(0.0, f64::max);
        assert!((max_x - 2.0).abs() < 1e-9 && (max_y - 1.0).abs() < 0.01, "{max_x} {max_y}");
        // Correlated: the long axis lies along the diagonal.
        let e = ellipse((0.0, 0.0), [[1.0, 0.9], [0.9, 1.0]], 1.0);
        let far = e.iter().max_by(|a, b| (a.0 * a.0 + a.1 * a.1).total_cmp(&(b.0 * b.0 + b.1 * b.1))).unwrap();
        assert!((far.0.abs() - far.1.abs()).abs() < 0.05, "{far:?}");
    }
}
