//! `align`: puts demos on a common time base, by resampling or by dynamic time warping against a reference demo. Pure.
//!
//! Every demo is first resampled to `samples` points evenly spaced over its own duration (normalized time).
//! With `method: dtw` each resampled demo is then warped onto the reference demo's clock by DTW on the end-effector
//! position (Sakoe–Chiba `band` optional); samples matched to one reference sample are averaged.
//! The reference is the demo of median duration (ties: the earlier file), so one unusually fast or slow demo does not
//! set the timing; `reference: N` picks demo N (0-based, in file order) instead.
//! Output time runs from 0 to the mean demo duration in seconds.
//!
//! ```yaml
//! aligned:
//!   kind: align
//!   inputs: { demos: demos/demos }
//!   params: { samples: 200, method: dtw, band: 20 }
//! ```

use crate::algo::dtw::{dtw, resample, warp_onto_reference};
use crate::typed::TypedStage;
use crate::types::{AlignReport, AlignedDemo, Demo, Demos, Rows, facts};
use pipeline::{ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub struct Align;

/// Params of `align`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Samples per aligned demo (default 100, at least 2).
    #[serde(default = "default_samples")]
    pub samples: usize,
    /// `resample` (normalized time only; default) or `dtw` (warped onto a reference demo by DTW on positions).
    #[serde(default)]
    pub method: Method,
    /// DTW band half-width in samples (default none: unconstrained).
    #[serde(default)]
    pub band: Option<usize>,
    /// Reference demo index for DTW (default: the demo of median duration).
    #[serde(default)]
    pub reference: Option<usize>,
}

fn default_samples() -> usize {
    100
}

/// Largest DTW length: the cost matrix holds samples² numbers (5,000² × 8 bytes = 200 MB).
pub const MAX_DTW_SAMPLES: usize = 5_000;
/// Most samples per aligned demo (bounds memory: demos × samples rows).
pub const MAX_SAMPLES: usize = 20_000;

/// How demos are aligned.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The default: on lfd's tasks DTW on positions aligned worse (`docs/seeds.md`).
    #[default]
    Resample,
    Dtw,
}

impl TypedStage for Align {
    type Params = Params;
    const KIND: &'static str = "align";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Puts demos on a common time base (resampling, or DTW against a reference demo)";
    const INPUTS: &'static [Port] = &[Port::new::<Demos>("demos", "demonstrations to align")];
    const OUTPUTS: &'static [Port] = &[
        Port::new::<Demos>("demos", "aligned demonstrations, all with `samples` samples"),
        Port::new::<AlignReport>("report", "reference and DTW cost per demo"),
    ];

    fn output_facts(_: &Params, inputs: &[&pipeline::Facts]) -> Vec<pipeline::Facts> {
        let demos = inputs.first().map_or_else(pipeline::Facts::new, |d| pipeline::Facts::new().with_from(d, facts::DIMS));
        vec![demos.with(facts::ALIGNED), pipeline::Facts::new()]
    }

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut errors = Vec::new();
        if !(2..=MAX_SAMPLES).contains(&p.samples) {
            errors.push(ParamError::new(
                &["samples"],
                format!("`samples` must be in 2..={MAX_SAMPLES}, got {}", p.samples),
            ));
        }
        if p.method == Method::Dtw && p.samples > MAX_DTW_SAMPLES {
            errors.push(
                ParamError::new(&["samples"], format!("`samples` is {} but DTW allows at most {MAX_DTW_SAMPLES} (its cost matrix grows with the square)", p.samples))
                    .with_hint("resample to fewer samples, or use `method: resample`"),
            );
        }
        if p.method == Method::Resample && (p.band.is_some() || p.reference.is_some()) {
            errors.push(
                ParamError::new(&["method"], "`band` and `reference` only apply to `method: dtw`")
                    .with_hint("remove them or set `method: dtw`"),
            );
        }
        errors
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let demos: Demos = ctx.input("demos")?;
        let (aligned, report) = align(&demos, p, &|| ctx.check_cancel())?;
        ctx.output("demos", &aligned)?;
        ctx.output("report", &report)
    }
}

/// Aligns every demo; the output keeps the input's layout. `cancel` is asked before each DTW (the long part).
pub fn align(
    demos: &Demos,
    p: &Params,
    cancel: &dyn Fn() -> Result<(), StageError>,
) -> Result<(Demos, AlignReport), StageError> {
    if demos.demos.is_empty() {
        return Err(StageError::new("no demos to align"));
    }
    if demos.dims == 0 && p.method == Method::Dtw {
        return Err(StageError::new("`dtw` aligns end-effector paths, and these demos have only joint columns")
            .with_hint("use `method: resample` for joint-space recordings"));
    }
    let n = p.samples;
    let resampled: Vec<Demo> = demos.demos.iter().map(|d| resample_demo(d, n)).collect();
    let mean_duration = demos.demos.iter().map(Demo::duration_secs).sum::<f64>() / demos.demos.len() as f64;
    let mut report = AlignReport {
        method: match p.method {
            Method::Resample => "resample".into(),
            Method::Dtw => "dtw".into(),
        },
        reference: None,
        samples: n,
        demos: demos
            .demos
            .iter()
            .map(|d| AlignedDemo {
                name: d.name.clone(),
                original_samples: d.len(),
                duration_secs: d.duration_secs(),
                dtw_cost: 0.0,
            })
            .collect(),
    };
    let time: Vec<f64> = (0..n).map(|k| mean_duration * k as f64 / (n - 1) as f64).collect();
    let mut out = Vec::with_capacity(resampled.len());
    match p.method {
        Method::Resample => out = resampled,
        Method::Dtw => {
            let r = match p.reference {
                Some(r) if r < demos.demos.len() => r,
                Some(r) => {
                    return Err(StageError::new(format!(
                        "`reference` is {r} but there are only {} demos",
                        demos.demos.len()
                    ))
                    .with_hint("demos are numbered from 0 in file order"));
                }
                None => median_duration_index(&demos.demos),
            };
            report.reference = Some(r);
            for (k, d) in resampled.iter().enumerate() {
                cancel()?;
                let warp = dtw(&resampled[r].ee, &d.ee, p.band);
                report.demos[k].dtw_cost = warp.cost;
                let warp_all = |v: &Rows| {
                    if v.is_empty() { Rows::default() } else { warp_onto_reference(&warp, v, n) }
                };
                out.push(Demo {
                    name: d.name.clone(),
                    time_secs: Vec::new(),
                    ee: warp_all(&d.ee),
                    ee_orientation: warp_all(&d.ee_orientation),
                    joints: if d.joints.width() == 0 { Rows::empty_rows(n) } else { warp_all(&d.joints) },
                    objects: d.objects.iter().map(warp_all).collect(),
                    object_orientations: d.object_orientations.iter().map(warp_all).collect(),
                });
            }
        }
    }
    for d in &mut out {
        d.time_secs.clone_from(&time);
        normalize_orientations(d, demos.orientation);
    }
    Ok((Demos { demos: out, ..demos.clone() }, report))
}

/// Index of the demo of median duration; ties go to the earlier demo.
fn median_duration_index(demos: &[Demo]) -> usize {
    let mut order: Vec<usize> = (0..demos.len()).collect();
    order.sort_by(|&a, &b| demos[a].duration_secs().total_cmp(&demos[b].duration_secs()).then(a.cmp(&b)));
    order[(order.len() - 1) / 2]
}

fn resample_demo(d: &Demo, n: usize) -> Demo {
    let rs = |v: &Rows| {
        if v.is_empty() { Rows::default() } else { resample(&d.time_secs, v, n) }
    };
    Demo {
        name: d.name.clone(),
        time_secs: Vec::new(),
        ee: rs(&d.ee),
        ee_orientation: rs(&d.ee_orientation),
        joints: if d.joints.width() == 0 { Rows::empty_rows(n) } else { rs(&d.joints) },
        objects: d.objects.iter().map(rs).collect(),
        object_orientations: d.object_orientations.iter().map(rs).collect(),
    }
}

/// Interpolated quaternions are renormalized (linear interpolation shortens them).
fn normalize_orientations(d: &mut Demo, orientation: crate::types::Orientation) {
    if orientation != crate::types::Orientation::Quaternion {
        return;
    }
    let fix = |q: &mut [f64]| {
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm > 0.0 {
            q.iter_mut().for_each(|v| *v /= norm);
        }
    };
    d.ee_orientation.for_each_mut(fix);
    d.object_orientations.iter_mut().for_each(|o| o.for_each_mut(fix));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::Orientation;

    fn demo(name: &str, t: &[f64], x: &[f64]) -> Demo {
        Demo {
            name: name.into(),
            time_secs: t.to_vec(),
            ee: x.iter().map(|v| [*v, 0.0]).collect(),
            ee_orientation: Rows::default(),
            joints: Rows::empty_rows(t.len()),
            objects: vec![],
            object_orientations: vec![],
        }
    }

    fn set(demos: Vec<Demo>) -> Demos {
        Demos { dims: 2, joint_names: vec![], object_names: vec![], orientation: Orientation::None, demos }
    }

    fn params(method: Method) -> Params {
        Params { samples: 5, method, band: None, reference: None }
    }

    #[test]
    fn resampling_gives_equal_lengths_on_mean_duration() {
        let d = set(vec![demo("a", &[0.0, 1.0], &[0.0, 1.0]), demo("b", &[0.0, 1.0, 3.0], &[0.0, 0.5, 1.0])]);
        let (out, _) = align(&d, &params(Method::Resample), &|| Ok(())).unwrap();
        assert!(out.demos.iter().all(|d| d.len() == 5));
        assert_eq!(out.demos[0].time_secs, vec![0.0, 0.5, 1.0, 1.5, 2.0]);
        assert_eq!(out.demos[0].ee[2], vec![0.5, 0.0]);
        assert_eq!(out.demos[1].ee[4], vec![1.0, 0.0]);
    }

    #[test]
    fn dtw_uses_median_duration_reference_and_leaves_it_unchanged() {
        let d = set(vec![
            demo("fast", &[0.0, 1.0], &[0.0, 1.0]),
            demo("mid", &[0.0, 2.0], &[0.0, 1.0]),
            demo("slow", &[0.0, 9.0], &[0.0, 1.0]),
        ]);
        let (out, report) = align(&d, &params(Method::Dtw), &|| Ok(())).unwrap();
        assert_eq!(report.reference, Some(1));
        assert_eq!(out.demos[1].ee, resample(&[0.0, 2.0], &d.demos[1].ee, 5));
        assert!(report.demos.iter().all(|r| r.dtw_cost.abs() < 1e-12));
    }

    #[test]
    fn reference_out_of_range_is_an_error() {
        let d = set(vec![demo("a", &[0.0, 1.0], &[0.0, 1.0])]);
        let e = align(&d, &Params { reference: Some(3), ..params(Method::Dtw) }, &|| Ok(())).unwrap_err();
        assert_eq!(e.message, "`reference` is 3 but there are only 1 demos");
    }

    #[test]
    fn rejected_params() {
        assert_eq!(Align::validate(&Params { samples: 1, ..params(Method::Dtw) })[0].path, vec!["samples"]);
        assert_eq!(Align::validate(&Params { band: Some(3), ..params(Method::Resample) })[0].path, vec!["method"]);
        assert_eq!(Align::validate(&Params { samples: 5_001, ..params(Method::Dtw) })[0].path, vec!["samples"]);
        assert!(Align::validate(&Params { samples: 5_001, ..params(Method::Resample) }).is_empty());
        assert!(Align::validate(&Params { samples: MAX_SAMPLES, ..params(Method::Resample) }).is_empty());
        assert_eq!(
            Align::validate(&Params { samples: MAX_SAMPLES + 1, ..params(Method::Resample) })[0].path,
            vec!["samples"]
        );
        assert!(Align::validate(&params(Method::Dtw)).is_empty());
    }
}
