//! Line charts in panels (a latent trajectory over time, control points on it, a convergence trace), shared by the
//! behaviour-learning stages. Pure: draws into strings.

use crate::figures::{Figure, bounds, draw_error, register_font, renderings, tick};
use pipeline::StageError;
use plotters::coord::Shift;
use plotters::prelude::*;

/// One line or set of markers in a panel.
pub(crate) struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    /// Line width in pixels; 0 draws no line.
    pub width: u32,
    /// Marker radius in pixels; 0 draws no markers.
    pub marker: u32,
}

impl Series {
    pub fn line(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor, width: u32) -> Self {
        Self { label: label.into(), points, color, width, marker: 0 }
    }
    pub fn markers(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor, radius: u32) -> Self {
        Self { label: label.into(), points, color, width: 0, marker: radius }
    }
}

/// One chart: a title, axis names and its series.
pub(crate) struct Panel {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub series: Vec<Series>,
    /// Plot log₁₀ y (for values spanning decades); used only when every y is positive.
    pub log_y: bool,
}

/// Panels in a grid of `cols` columns, each `size` pixels.
pub(crate) struct Charts {
    pub panels: Vec<Panel>,
    pub cols: usize,
    pub size: (u32, u32),
}

impl Figure for Charts {
    fn pixels(&self) -> (u32, u32) {
        let n = self.panels.len().max(1);
        let cols = self.cols.clamp(1, n);
        let rows = n.div_ceil(cols);
        (self.size.0 * cols as u32, self.size.1 * rows as u32)
    }
    renderings!();
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), StageError> {
        let n = self.panels.len().max(1);
        let cols = self.cols.clamp(1, n);
        let areas = area.split_evenly((n.div_ceil(cols), cols));
        for (panel, area) in self.panels.iter().zip(&areas) {
            draw_panel(panel, area)?;
        }
        Ok(())
    }
}

fn draw_panel<DB: DrawingBackend>(panel: &Panel, area: &DrawingArea<DB, Shift>) -> Result<(), StageError> {
    let log = panel.log_y && panel.series.iter().flat_map(|s| &s.points).all(|p| p.1 > 0.0);
    let y = |v: f64| if log { v.log10() } else { v };
    let pts = panel.series.iter().flat_map(|s| s.points.iter().map(|&(a, b)| (a, y(b))));
    let ((x0, x1), (y0, y1)) = bounds(pts.filter(|p| p.0.is_finite() && p.1.is_finite()));
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 15))
        .margin(8)
        .x_label_area_size(34)
        .y_label_area_size(52)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(draw_error)?;
    let y_desc = if log { format!("log₁₀ {}", panel.y_desc) } else { panel.y_desc.clone() };
    chart
        .configure_mesh()
        .light_line_style(WHITE.mix(0.0))
        .x_desc(panel.x_desc.as_str())
        .y_desc(y_desc)
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .draw()
        .map_err(draw_error)?;
    for s in &panel.series {
        let points: Vec<(f64, f64)> =
            s.points.iter().map(|&(a, b)| (a, y(b))).filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
        let color = s.color;
        if s.width > 0 {
            let drawn =
                chart.draw_series(LineSeries::new(points.clone(), color.stroke_width(s.width))).map_err(draw_error)?;
            if !s.label.is_empty() {
                drawn
                    .label(&s.label)
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], color.stroke_width(3)));
            }
        }
        if s.marker > 0 {
            let r = s.marker;
            let drawn =
                chart.draw_series(points.iter().map(|&p| Circle::new(p, r, color.filled()))).map_err(draw_error)?;
            if s.width == 0 && !s.label.is_empty() {
                drawn.label(&s.label).legend(move |(x, y)| Circle::new((x + 9, y), r, color.filled()));
            }
        }
    }
    if panel.series.iter().any(|s| !s.label.is_empty()) {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(draw_error)?;
    }
    Ok(())
}
