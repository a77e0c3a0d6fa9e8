//! `arm_figures`: figures of a robot-arm reproduction: the 3-D path in three projections (x–y and x–z as in the report, and y–z) with the
//! objects and obstacles, the raw reproduction against the smoothed one and the path the joints execute (forward
//! kinematics), and every joint's angle over time with its limits shaded. Pure: draws into strings.
//!
//! ```yaml
//! arm_figures:
//!   kind: arm_figures
//!   inputs: { raw: reproduction/trajectory, smoothed: smoothed/trajectory, joints: joints/joints }
//!   params: { obstacles: { obstacle: { min: [0.15, -0.115, 0.0], max: [0.19, -0.085, 0.1] } } }
//! ```

use crate::figures::{
    AXES, Figure, PALETTE, bounds, draw_error, rasterize, register_font, renderings,
    tick, world_panel,
};
use crate::algo::frames::Aabb;
use crate::typed::TypedStage;
use crate::types::{FigurePng, FigureSvg, JointTrajectory, Reproduction};
use pipeline::{ParamError, Port, StageContext, StageError};
use plotters::coord::Shift;
use plotters::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub struct ArmFigures;

/// Params of `arm_figures`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Width and height of each panel in pixels (defaults 420 and 300).
    #[serde(default = "default_width")]
    pub panel_width: u32,
    #[serde(default = "default_height")]
    pub panel_height: u32,
    /// Resolution of the PNGs in dots per inch (default 96).
    #[serde(default = "default_dpi")]
    pub dpi: u32,
    /// Boxes drawn as obstacles, by name (the same as `ik`'s `obstacles`).
    #[serde(default)]
    pub obstacles: BTreeMap<String, Aabb>,
}

fn default_width() -> u32 {
    420
}
fn default_height() -> u32 {
    300
}
fn default_dpi() -> u32 {
    96
}

impl TypedStage for ArmFigures {
    type Params = Params;
    const KIND: &'static str = "arm_figures";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Figures of an arm's motion: raw vs smoothed vs executed 3-D path, joint angles within their limits";
    const INPUTS: &'static [Port] = &[
        Port::new::<Reproduction>("raw", "the reproduction (product of Gaussians)"),
        Port::new::<Reproduction>("smoothed", "the smoothed trajectory").optional(),
        Port::new::<JointTrajectory>("joints", "the joint trajectory (from `ik`)"),
    ];
    const OUTPUTS: &'static [Port] = &[
        Port::new::<FigureSvg>("paths", "the 3-D path in x–y, x–z and y–z: raw, smoothed and executed, with objects"),
        Port::new::<FigureSvg>("joints", "each joint's angle over time with its limits"),
        Port::new::<FigurePng>("paths_png", "the paths (PNG)"),
        Port::new::<FigurePng>("joints_png", "the joint angles (PNG)"),
    ];

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut e = crate::figures::check_panels(p.panel_width, p.panel_height, p.dpi);
        for (name, b) in &p.obstacles {
            if !b.is_valid() {
                e.push(ParamError::new(&["obstacles", name], format!("obstacle `{name}` must have finite `min` ≤ `max`")));
            }
        }
        e
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let raw: Reproduction = ctx.input("raw")?;
        let smoothed: Option<Reproduction> = ctx.input_opt("smoothed")?;
        let joints: JointTrajectory = ctx.input("joints")?;
        let three = |r: &Reproduction| r.mean.first().is_none_or(|x| x.len() == 3);
        if !three(&raw) || !smoothed.as_ref().is_none_or(three) {
            return Err(StageError::new("`arm_figures` draws 3-D trajectories").with_hint("use `figures` for 2-D ones"));
        }
        let size = (p.panel_width, p.panel_height);
        let paths = PathsFigure { raw: &raw, smoothed: smoothed.as_ref(), joints: &joints, obstacles: &p.obstacles, size };
        let angles = JointsFigure { joints: &joints, size };
        let figures: [(&str, &dyn Figure); 2] = [("paths", &paths), ("joints", &angles)];
        for (name, f) in figures {
            ctx.check_cancel()?;
            let svg = f.svg()?;
            ctx.output(&format!("{name}_png"), &FigurePng(rasterize(&svg, p.dpi)?))?;
            ctx.output(name, &FigureSvg(svg.into_bytes()))?;
        }
        Ok(())
    }
}

struct PathsFigure<'a> {
    raw: &'a Reproduction,
    smoothed: Option<&'a Reproduction>,
    joints: &'a JointTrajectory,
    obstacles: &'a BTreeMap<String, Aabb>,
    size: (u32, u32),
}

impl Figure for PathsFigure<'_> {
    fn pixels(&self) -> (u32, u32) {
        (self.size.0 * 3, self.size.1 + LEGEND_HEIGHT)
    }
    renderings!();
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), StageError> {
        // The three planes side by side (x–y and x–z as in the report, and y–z, where a sideways motion over an
        // obstacle shows), one legend below them.
        let (panels, key) = area.split_vertically(self.size.1);
        for (panel, (a, b)) in panels.split_evenly((1, 3)).iter().zip([(0, 1), (0, 2), (1, 2)]) {
            self.projection(panel, a, b)?;
        }
        self.key(&key)
    }
}

impl PathsFigure<'_> {
    fn projection<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>, a: usize, b: usize) -> Result<(), StageError> {
        let on = |p: &Vec<f64>| (p[a], p[b]);
        let boxes = self.obstacles.values().flat_map(|o| [(o.min[a], o.min[b]), (o.max[a], o.max[b])]);
        let pts = self
            .raw
            .mean
            .iter()
            .map(on)
            .chain(self.joints.reached.iter().map(on))
            .chain(self.raw.frames.iter().flat_map(|f| f.origin.iter().map(on)))
            .chain(boxes);
        let title = format!("the hand's path, {}–{}", AXES[a], AXES[b]);
        let mut chart = world_panel(area, &title, (a, b), pts)?;
        for o in self.obstacles.values() {
            chart
                .draw_series([Rectangle::new([(o.min[a], o.min[b]), (o.max[a], o.max[b])], RGBColor(120, 120, 120).mix(0.35).filled())])
                .map_err(draw_error)?;
        }
        let series: [(Option<Path<'_>>, RGBColor, u32); 3] = [
            (Some(self.raw.mean.as_slice()), PALETTE[3], 1),
            (self.smoothed.map(|s| s.mean.as_slice()), PALETTE[0], 4),
            (Some(self.joints.reached.as_slice()), PALETTE[1], 1),
        ];
        for (path, color, width) in series {
            let Some(path) = path else { continue };
            chart.draw_series(LineSeries::new(path.iter().map(on), color.stroke_width(width))).map_err(draw_error)?;
        }
        for (h, f) in self.raw.frames.iter().enumerate() {
            let color = PALETTE[(h + 2) % PALETTE.len()];
            let mut seen: Vec<&Vec<f64>> = Vec::new();
            for o in &f.origin {
                if !seen.contains(&o) {
                    seen.push(o);
                }
            }
            for (k, o) in seen.iter().enumerate() {
                let label = if k == 0 { f.name.clone() } else { format!("{} (moved)", f.name) };
                chart.draw_series([Circle::new(on(o), 5, color.filled())]).map_err(draw_error)?;
                let text = EmptyElement::at(on(o)) + Text::new(label, (8, -14), ("sans-serif", 12).into_font());
                chart.draw_series([text]).map_err(draw_error)?;
            }
        }
        Ok(())
    }

    /// The legend: one row of swatches under the panels.
    fn key<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), StageError> {
        let mut items: Vec<(String, RGBColor, u32)> = vec![("reproduction (raw)".into(), PALETTE[3], 2)];
        if self.smoothed.is_some() {
            items.push(("smoothed (QP)".into(), PALETTE[0], 4));
        }
        items.push(("executed: forward kinematics of the joints".into(), PALETTE[1], 2));
        items.extend(self.obstacles.keys().map(|n| (n.clone(), RGBColor(120, 120, 120), 10)));
        let mut x = 60;
        for (label, color, width) in items {
            let y = 14;
            area.draw(&PathElement::new([(x, y), (x + 24, y)], color.mix(if width == 10 { 0.5 } else { 1.0 }).stroke_width(width)))
                .map_err(draw_error)?;
            area.draw(&Text::new(label.clone(), (x + 30, y - 7), ("sans-serif", 13).into_font())).map_err(draw_error)?;
            x += 50 + 7 * i32::try_from(label.chars().count()).unwrap_or(100);
        }
        Ok(())
    }
}

/// A path to draw: one point per step.
type Path<'a> = &'a [Vec<f64>];

/// Height of the legend row under the path panels, pixels.
const LEGEND_HEIGHT: u32 = 30;

struct JointsFigure<'a> {
    joints: &'a JointTrajectory,
    size: (u32, u32),
}

impl Figure for JointsFigure<'_> {
    fn pixels(&self) -> (u32, u32) {
        let n = self.joints.joint_names.len().max(1) as u32;
        let cols = n.min(3);
        (self.size.0 * cols, self.size.1 * 2 / 3 * n.div_ceil(cols))
    }
    renderings!();
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), StageError> {
        let j = self.joints;
        let n = j.joint_names.len().max(1);
        let cols = n.min(3);
        let panels = area.split_evenly((n.div_ceil(cols), cols));
        let (t0, t1) = (j.time_secs.first().copied().unwrap_or(0.0), j.time_secs.last().copied().unwrap_or(1.0));
        for (i, name) in j.joint_names.iter().enumerate() {
            let (lo, hi) = (j.lower[i], j.upper[i]);
            let values = j.positions.iter().map(|q| q[i]);
            let (_, (y0, y1)) = bounds(values.clone().map(|v| (0.0, v)).chain([(0.0, lo), (0.0, hi)]));
            let mut chart = ChartBuilder::on(&panels[i])
                .caption(format!("{name} (rad)"), ("sans-serif", 14))
                .margin(8)
                .x_label_area_size(34)
                .y_label_area_size(40)
                .build_cartesian_2d(t0..t1.max(t0 + 1e-9), y0..y1)
                .map_err(draw_error)?;
            chart
                .configure_mesh()
                .light_line_style(WHITE.mix(0.0))
                .x_desc("t (s)")
                .x_label_formatter(&|v| tick(*v))
                .y_label_formatter(&|v| tick(*v))
                .draw()
                .map_err(draw_error)?;
            let shade = RGBColor(214, 39, 40).mix(0.15).filled();
            chart.draw_series([Rectangle::new([(t0, y0), (t1, lo)], shade), Rectangle::new([(t0, hi), (t1, y1)], shade)]).map_err(draw_error)?;
            let limit = RGBColor(214, 39, 40);
            for v in [lo, hi] {
                chart.draw_series([PathElement::new([(t0, v), (t1, v)], limit.stroke_width(1))]).map_err(draw_error)?;
            }
            chart
                .draw_series(LineSeries::new(j.time_secs.iter().copied().zip(values), PALETTE[0].stroke_width(2)))
                .map_err(draw_error)?;
        }
        Ok(())
    }
}
