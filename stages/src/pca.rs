//! `pca`: principal components of the demos' joint angles (every sample of every demo), and each demo's latent
//! trajectory in them; the first step of behaviour learning (the report's chapter 3, Fig 3.1). Pure.
//!
//! The basis (mean, components, every eigenvalue) is fitted as `algo::pca` describes: centered covariance,
//! symmetric eigendecomposition, eigenvalues descending, each component signed so that its largest entry is
//! positive. `components` keeps a count, or the fewest components whose explained variance reaches a fraction.
//! Metrics: the kept count, the explained fraction, and the reconstruction error x − (μ + A Aᵀ(x − μ)) per joint
//! (RMS over every sample, rad) and at worst.
//!
//! ```yaml
//! pca:
//!   kind: pca
//!   inputs: { demos: demos/demos }
//!   params: { components: 0.95 }
//! ```

use crate::algo::pca::{Basis, Keep};
use crate::charts::{Charts, Panel, Series};
use crate::figures::{Figure, PALETTE, rasterize};
use crate::typed::TypedStage;
use crate::types::{Demos, FigurePng, FigureSvg, Latent, LatentDemo, Metrics, PcaBasis};
use pipeline::{ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub struct Pca;

/// Params of `pca`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Components to keep: a whole number (a count), or a fraction in (0, 1] of the variance to explain
    /// (default 0.95).
    #[serde(default = "default_components")]
    pub components: Components,
    /// Joints to analyse (default: every joint column of the demos, in column order).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joints: Option<Vec<String>>,
    /// Width and height of each figure panel in pixels (defaults 640 and 240), and the PNGs' resolution (96 dpi).
    #[serde(default = "default_width")]
    pub panel_width: u32,
    #[serde(default = "default_height")]
    pub panel_height: u32,
    #[serde(default = "default_dpi")]
    pub dpi: u32,
}

/// A count of components, or a fraction of the variance.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(untagged)]
pub enum Components {
    Count(usize),
    Fraction(f64),
}

fn default_components() -> Components {
    Components::Fraction(0.95)
}
pub(crate) fn default_width() -> u32 {
    640
}
pub(crate) fn default_height() -> u32 {
    240
}
pub(crate) fn default_dpi() -> u32 {
    96
}

impl TypedStage for Pca {
    type Params = Params;
    const KIND: &'static str = "pca";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Principal components of joint-space demos, and each demo's latent trajectory";
    const INPUTS: &'static [Port] = &[Port::new::<Demos>("demos", "demonstrations with joint columns")];
    const OUTPUTS: &'static [Port] = &[
        Port::new::<PcaBasis>("basis", "mean, kept components and every eigenvalue"),
        Port::new::<Latent>("latent", "each demo in latent coordinates"),
        Port::new::<Metrics>("metrics", "components kept, variance explained, reconstruction error per joint (rad)"),
        Port::new::<FigureSvg>("figure", "the latent trajectory over time (the report's Fig 3.1)"),
        Port::new::<FigurePng>("figure_png", "the latent trajectory (PNG)"),
    ];

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut e = crate::figures::check_panels(p.panel_width, p.panel_height, p.dpi);
        match p.components {
            Components::Count(0) => e.push(ParamError::new(&["components"], "`components` must be at least 1")),
            Components::Fraction(f) if !(f > 0.0 && f <= 1.0) => e.push(
                ParamError::new(&["components"], format!("`components` as a fraction must be in (0, 1], got {f}"))
                    .with_hint("write a whole number for a count of components"),
            ),
            _ => {}
        }
        if let Some(j) = &p.joints {
            if j.is_empty() {
                e.push(ParamError::new(&["joints"], "`joints` is empty").with_hint("leave `joints` out for every joint"));
            }
            for (i, name) in j.iter().enumerate() {
                if j[..i].contains(name) {
                    e.push(ParamError::new(&["joints"], format!("joint `{name}` is listed twice")));
                }
            }
        }
        e
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let demos: Demos = ctx.input("demos")?;
        let (basis, latent, metrics) = analyse(&demos, p)?;
        ctx.check_cancel()?;
        let svg = latent_figure(&latent, &basis, None, (p.panel_width, p.panel_height)).svg()?;
        ctx.output("figure_png", &FigurePng(rasterize(&svg, p.dpi)?))?;
        ctx.output("figure", &FigureSvg(svg.into_bytes()))?;
        ctx.output("basis", &basis)?;
        ctx.output("latent", &latent)?;
        ctx.output("metrics", &metrics)
    }
}

/// Fits the basis over every sample of every demo and projects each demo.
pub fn analyse(demos: &Demos, p: &Params) -> Result<(PcaBasis, Latent, Metrics), StageError> {
    if demos.joint_names.is_empty() {
        return Err(StageError::invalid("the demos have no joint columns").with_hint("joint angles are read from `j.NAME` columns (radians)"));
    }
    let names = p.joints.clone().unwrap_or_else(|| demos.joint_names.clone());
    let mut columns = Vec::with_capacity(names.len());
    for name in &names {
        let Some(k) = demos.joint_names.iter().position(|n| n == name) else {
            let hint = pipeline::diag::nearest(name, demos.joint_names.iter().map(String::as_str))
                .map_or_else(|| format!("the demos have joints {}", demos.joint_names.join(", ")), |n| format!("did you mean `{n}`?"));
            return Err(StageError::invalid(format!("joint `{name}` is not in the demos")).with_hint(hint));
        };
        columns.push(k);
    }
    let rows: Vec<Vec<f64>> =
        demos.demos.iter().flat_map(|d| d.joints.iter().map(|q| columns.iter().map(|&k| q[k]).collect())).collect();
    let keep = match p.components {
        Components::Count(n) => Keep::Count(n),
        Components::Fraction(f) => Keep::Fraction(f),
    };
    let slices: Vec<&[f64]> = rows.iter().map(Vec::as_slice).collect();
    let fit = Basis::fit(&slices, keep).map_err(|e| {
        let hint = match e {
            crate::algo::pca::PcaError::BadCount { dims, .. } => format!("the demos have {dims} joints"),
            _ => "check the demos' joint columns".to_owned(),
        };
        // Every way a fit fails is the demos' or the params' doing: an input to fix (exit 2).
        StageError::invalid(format!("cannot fit PCA: {e}")).with_hint(hint)
    })?;
    let latent = Latent {
        demos: demos
            .demos
            .iter()
            .map(|d| LatentDemo {
                name: d.name.clone(),
                time_secs: d.time_secs.clone(),
                points: d.joints.iter().map(|q| fit.project(&columns.iter().map(|&k| q[k]).collect::<Vec<_>>())).collect(),
            })
            .collect(),
    };
    let mut sq = vec![0.0; names.len()];
    for x in &rows {
        let back = fit.reconstruct(&fit.project(x));
        for (s, (a, b)) in sq.iter_mut().zip(x.iter().zip(&back)) {
            *s += (a - b).powi(2);
        }
    }
    let mut values = BTreeMap::new();
    let explained = fit.explained();
    values.insert("components".to_owned(), fit.kept() as f64);
    values.insert("explained".to_owned(), explained.iter().sum());
    let mut worst: f64 = 0.0;
    for (name, s) in names.iter().zip(&sq) {
        let rms = (s / rows.len() as f64).sqrt();
        worst = worst.max(rms);
        values.insert(format!("reconstruction_rms.{name}"), rms);
    }
    values.insert("reconstruction_rms_worst".to_owned(), worst);
    let basis =
        PcaBasis { joint_names: names, mean: fit.mean, components: fit.components, variances: fit.variances, explained };
    Ok((basis, latent, Metrics { values }))
}

/// The latent coordinates over time, one panel per demo (the first four), with control points when given.
pub(crate) fn latent_figure(latent: &Latent, basis: &PcaBasis, marks: Option<&[(f64, Vec<f64>)]>, size: (u32, u32)) -> Charts {
    let panels = latent
        .demos
        .iter()
        .take(4)
        .map(|d| {
            let mut series: Vec<Series> = (0..basis.components.len())
                .map(|k| {
                    let label = format!("ξ{} ({:.0} %)", k + 1, 100.0 * basis.explained[k]);
                    let pts = d.time_secs.iter().zip(&d.points).map(|(t, x)| (*t, x[k])).collect();
                    Series::line(label, pts, PALETTE[k % PALETTE.len()], 2)
                })
                .collect();
            if let Some(marks) = marks {
                for k in 0..basis.components.len() {
                    let pts = marks.iter().map(|(t, x)| (*t, x[k])).collect();
                    let label = if k == 0 { "control points" } else { "" };
                    series.push(Series::markers(label, pts, RGB_DARK, 4));
                }
            }
            Panel {
                title: format!("{}: latent trajectory", d.name),
                x_desc: "t (s)".into(),
                y_desc: "ξ".into(),
                series,
                log_y: false,
            }
        })
        .collect();
    Charts { panels, cols: 1, size }
}

const RGB_DARK: plotters::style::RGBColor = plotters::style::RGBColor(40, 40, 40);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{Demo, Orientation, Rows};

    fn demos() -> Demos {
        let demo = |phase: f64| Demo {
            name: format!("d{phase}"),
            time_secs: (0..50).map(|i| f64::from(i) * 0.02).collect(),
            ee: Rows::empty_rows(50),
            ee_orientation: Rows::default(),
            joints: (0..50)
                .map(|i| {
                    let s = (f64::from(i) * 0.2 + phase).sin();
                    [s, 2.0 * s + 0.1, -s + 0.01 * (f64::from(i) * 1.7).cos()]
                })
                .collect(),
            objects: vec![],
            object_orientations: vec![],
        };
        Demos {
            dims: 0,
            joint_names: vec!["a".into(), "b".into(), "c".into()],
            object_names: vec![],
            orientation: Orientation::None,
            demos: vec![demo(0.0), demo(0.5)],
        }
    }

    fn params(components: Components) -> Params {
        Params { components, joints: None, panel_width: 640, panel_height: 240, dpi: 96 }
    }

    #[test]
    fn one_component_explains_a_line_in_joint_space_and_all_reconstruct_exactly() {
        let (basis, latent, m) = analyse(&demos(), &params(Components::Fraction(0.99))).unwrap();
        assert_eq!(basis.components.len(), 1);
        assert!(m.values["explained"] > 0.99);
        assert!(m.values["reconstruction_rms_worst"] < 0.01, "{m:?}");
        assert_eq!(latent.demos.len(), 2);
        assert_eq!(latent.demos[1].points.len(), 50);
        let (_, _, all) = analyse(&demos(), &params(Components::Count(3))).unwrap();
        assert!(all.values["reconstruction_rms_worst"] < 1e-12, "{all:?}");
        let e = analyse(&demos(), &params(Components::Count(4))).unwrap_err();
        assert_eq!((e.message.as_str(), e.hint.as_deref()), ("cannot fit PCA: cannot keep 4 of 3 components", Some("the demos have 3 joints")));
        assert!(e.is_invalid());
        let e = analyse(&demos(), &Params { joints: Some(vec!["bb".into()]), ..params(Components::Count(1)) }).unwrap_err();
        assert_eq!(e.hint.as_deref(), Some("did you mean `b`?"));
        assert!(e.is_invalid());
    }

    #[test]
    fn bad_params_are_rejected_each_with_its_path() {
        for (c, path) in [(Components::Count(0), "components"), (Components::Fraction(1.5), "components"), (Components::Fraction(f64::NAN), "components")] {
            assert_eq!(Pca::validate(&params(c))[0].path, [path]);
        }
        assert_eq!(Pca::validate(&Params { joints: Some(vec![]), ..params(Components::Count(1)) })[0].path, ["joints"]);
    }
}
