//! Pictures of a simulated run: a filmstrip of the robot's collision shapes (side and top views at a few instants)
//! and a self-contained HTML replay page (inline data and script, no network). Pure: draws into strings.

use crate::figures::{Figure, draw_error, register_font, renderings, world_panel};
use crate::types::SimRun;
use pipeline::StageError;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::fmt::Write as _;

/// `frames` instants evenly spread over the run, each drawn from the side (x–z) above from the top (x–y).
pub(crate) struct Filmstrip<'a> {
    pub run: &'a SimRun,
    pub frames: usize,
    pub size: (u32, u32),
}

impl Filmstrip<'_> {
    fn instants(&self) -> Vec<usize> {
        let n = self.run.time_secs.len();
        if n == 0 {
            return Vec::new();
        }
        let f = self.frames.max(1);
        (0..f).map(|i| if f == 1 { n - 1 } else { i * (n - 1) / (f - 1) }).collect()
    }

    /// Each shape's outline at instant `k` in the plane of axes `a` and `b` (world frame).
    fn outlines(&self, k: usize, a: usize, b: usize) -> Vec<Vec<(f64, f64)>> {
        let poses = &self.run.poses[k];
        let mut out = Vec::new();
        for (link, shapes) in self.run.shapes.iter().enumerate() {
            let p = &poses[link];
            let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(p[3], p[4], p[5], p[6]));
            for points in shapes {
                let projected: Vec<(f64, f64)> = points
                    .iter()
                    .map(|s| {
                        let w = q * nalgebra::Vector3::new(s[0], s[1], s[2]) + nalgebra::Vector3::new(p[0], p[1], p[2]);
                        (w[a], w[b])
                    })
                    .collect();
                out.push(hull(projected));
            }
        }
        out
    }
}

impl Figure for Filmstrip<'_> {
    fn pixels(&self) -> (u32, u32) {
        (self.size.0 * self.frames.max(1) as u32, self.size.1 * 2)
    }
    renderings!();
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), StageError> {
        let instants = self.instants();
        let rows = area.split_evenly((2, self.frames.max(1)));
        for (row, (a, b, view)) in [(0usize, 2usize, "side"), (0, 1, "top")].into_iter().enumerate() {
            // One scale for the row: every instant's outlines, and the ground line in the side view.
            let all: Vec<(f64, f64)> = instants
                .iter()
                .flat_map(|&k| self.outlines(k, a, b))
                .flatten()
                .chain(if b == 2 { vec![(0.0, 0.0)] } else { vec![] })
                .collect();
            for (col, &k) in instants.iter().enumerate() {
                let panel = &rows[row * self.frames.max(1) + col];
                let title = format!("{view}, t = {:.2} s", self.run.time_secs[k]);
                let mut chart = world_panel(panel, &title, (a, b), all.iter().copied())?;
                if b == 2 {
                    let (x0, x1) = (
                        all.iter().map(|p| p.0).fold(f64::INFINITY, f64::min),
                        all.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max),
                    );
                    chart
                        .draw_series([PathElement::new(
                            [(x0 - 1.0, 0.0), (x1 + 1.0, 0.0)],
                            RGBColor(120, 120, 120).stroke_width(1),
                        )])
                        .map_err(draw_error)?;
                }
                for outline in self.outlines(k, a, b) {
                    chart
                        .draw_series([Polygon::new(outline.clone(), RGBColor(70, 120, 170).mix(0.55).filled())])
                        .map_err(draw_error)?;
                    let mut closed = outline.clone();
                    if let Some(first) = outline.first() {
                        closed.push(*first);
                    }
                    chart
                        .draw_series([PathElement::new(closed, RGBColor(30, 50, 70).stroke_width(1))])
                        .map_err(draw_error)?;
                }
            }
        }
        Ok(())
    }
}

/// Convex hull of 2-D points (Andrew's monotone chain), counter-clockwise.
fn hull(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.sort_by(|p, q| p.0.total_cmp(&q.0).then(p.1.total_cmp(&q.1)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
    let mut lower: Vec<(f64, f64)> = Vec::new();
    for &p in &pts {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], p) <= 0.0 {
            lower.pop();
        }
        lower.push(p);
    }
    let mut upper: Vec<(f64, f64)> = Vec::new();
    for &p in pts.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], p) <= 0.0 {
            upper.pop();
        }
        upper.push(p);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// The replay page: the run's shapes and poses (25 states a second, millimetre precision) as inline JSON, and the
/// viewer script (`assets/replay.js`) inline.
pub(crate) fn replay_page(run: &SimRun, title: &str) -> String {
    let step = (run.time_secs.len() / 250).clamp(1, 2);
    let round = |v: f64| (v * 1e4).round() / 1e4;
    let mut data = String::from("{\"time\":[");
    let picked: Vec<usize> = (0..run.time_secs.len()).step_by(step).collect();
    let _ = write!(
        data,
        "{}",
        picked.iter().map(|&k| format!("{}", round(run.time_secs[k]))).collect::<Vec<_>>().join(",")
    );
    data.push_str("],\"shapes\":");
    let shapes: Vec<Vec<Vec<[f64; 3]>>> =
        run.shapes.iter().map(|l| l.iter().map(|s| s.iter().map(|p| p.map(round)).collect()).collect()).collect();
    data.push_str(&serde_json::to_string(&shapes).unwrap_or_else(|_| "[]".into()));
    data.push_str(",\"poses\":");
    let poses: Vec<Vec<[f64; 7]>> =
        picked.iter().map(|&k| run.poses[k].iter().map(|p| p.map(round)).collect()).collect();
    data.push_str(&serde_json::to_string(&poses).unwrap_or_else(|_| "[]".into()));
    data.push('}');
    let title = title.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;");
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{title}: simulated run</title>\n<style>body{{font-family:sans-serif;margin:16px}}canvas{{border:1px solid #ccc}}label{{margin-right:12px}}</style>\n</head>\n<body>\n<h1>{title}: simulated run</h1>\n<canvas id=\"view\" width=\"800\" height=\"560\"></canvas>\n<div><button id=\"play\">play</button> <input id=\"time\" type=\"range\" min=\"0\" value=\"0\" style=\"width:520px\"> <span id=\"label\"></span></div>\n<div><label>camera yaw <input id=\"yaw\" type=\"range\" min=\"-180\" max=\"180\" value=\"-60\"></label></div>\n<script id=\"lfd-run\" type=\"application/json\">{}</script>\n<script>\n{}\n</script>\n</body>\n</html>\n",
        data.replace("</", "<\\/"),
        include_str!("../assets/replay.js")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hull_of_a_square_with_inner_points_is_its_corners() {
        let h = hull(vec![(0.0, 0.0), (1.0, 0.0), (0.5, 0.5), (1.0, 1.0), (0.0, 1.0), (0.2, 0.7)]);
        assert_eq!(h, [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]);
    }
}
