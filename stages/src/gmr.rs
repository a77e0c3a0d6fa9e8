//! `gmr`: Gaussian Mixture Regression of each frame's constraint on time, at evenly spaced query times. Pure.
//!
//! By default the input is dimension 0 (time) and the query times are evenly spaced; `inputs: [1]` with explicit
//! `queries: [[0.2], [0.4]]` conditions on any other dimensions instead (outputs are the remaining dimensions).
//!
//! Per component k: μ̂_k = μ_k^O + Σ_k^{OI}(Σ_k^{II})⁻¹(t − μ_k^I), Σ̂_k = Σ_k^{OO} − Σ_k^{OI}(Σ_k^{II})⁻¹Σ_k^{IO},
//! weights β_k ∝ π_k N(t | μ_k^I, Σ_k^{II}) (log space), mean μ̂ = Σ β_k μ̂_k (Calinon, Guenter & Billard 2007).
//! Covariance: `total` (default; law of total covariance, Σ β_k(Σ̂_k + μ̂_kμ̂_kᵀ) − μ̂μ̂ᵀ, which keeps the spread between
//! components and is what pbdlib and gmr use) or `calinon2007` (Σ β_k² Σ̂_k, the paper's form).
//!
//! ```yaml
//! gmr:
//!   kind: gmr
//!   inputs: { model: gmm/model }
//!   params: { samples: 200, covariance: total }
//! ```

use crate::algo::gmr::{CovarianceConvention, GmrRegressor};
use crate::typed::TypedStage;
use crate::types::{FrameGmr, GmmSet, GmrSet, facts};
use nalgebra::DMatrix;
use pipeline::{ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub struct Gmr;

/// Params of `gmr`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Query times, evenly spaced over the range (default 200).
    #[serde(default = "default_samples")]
    pub samples: usize,
    /// First query time in seconds (default: start of the training data).
    #[serde(default)]
    pub start_secs: Option<f64>,
    /// Last query time in seconds (default: end of the training data).
    #[serde(default)]
    pub end_secs: Option<f64>,
    /// `total` (default) or `calinon2007`.
    #[serde(default)]
    pub covariance: Convention,
    /// Model dimensions to condition on (default `[0]`, time); the others are predicted.
    #[serde(default = "time_only")]
    pub inputs: Vec<usize>,
    /// Explicit query points, one value per input dimension (required unless `inputs` is `[0]`).
    #[serde(default)]
    pub queries: Option<Vec<Vec<f64>>>,
}

fn time_only() -> Vec<usize> {
    vec![0]
}

fn default_samples() -> usize {
    200
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Convention {
    #[default]
    Total,
    Calinon2007,
}

/// Most query times (each stores a mean and a covariance per frame).
pub const MAX_SAMPLES: usize = 20_000;

impl TypedStage for Gmr {
    type Params = Params;
    const KIND: &'static str = "gmr";
    const VERSION: u32 = 2;
    const SUMMARY: &'static str = "Gaussian Mixture Regression on time: mean and covariance of each frame's constraint";
    const INPUTS: &'static [Port] = &[Port::new::<GmmSet>("model", "one GMM per frame")];
    const OUTPUTS: &'static [Port] =
        &[Port::new::<GmrSet>("regression", "per frame: mean and covariance at each time")];

    /// Passes the model's frames on; conditioned on time when `inputs` is `[0]`.
    fn output_facts(p: &Params, inputs: &[&pipeline::Facts]) -> Vec<pipeline::Facts> {
        let mut out = pipeline::Facts::new();
        if let Some(model) = inputs.first() {
            out = out.with_from(model, facts::FRAMES).with_from(model, facts::DIMS);
        }
        if p.inputs == [0] {
            out = out.with(facts::ON_TIME);
        }
        vec![out]
    }

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut errors = Vec::new();
        if !(2..=MAX_SAMPLES).contains(&p.samples) {
            errors.push(ParamError::new(
                &["samples"],
                format!("`samples` must be in 2..={MAX_SAMPLES}, got {}", p.samples),
            ));
        }
        for (name, v) in [("start_secs", p.start_secs), ("end_secs", p.end_secs)] {
            if let Some(v) = v
                && !v.is_finite()
            {
                errors.push(ParamError::new(&[name], format!("`{name}` must be finite, got {v}")));
            }
        }
        let mut sorted = p.inputs.clone();
        sorted.sort_unstable();
        sorted.dedup();
        if p.inputs.is_empty() || sorted.len() != p.inputs.len() {
            errors.push(
                ParamError::new(&["inputs"], "`inputs` must list distinct model dimensions")
                    .with_hint("e.g. `[0]` for time"),
            );
        }
        if p.inputs != [0] && p.queries.is_none() {
            errors.push(
                ParamError::new(&["queries"], "`queries` is required when `inputs` is not `[0]`")
                    .with_hint("e.g. `queries: [[0.1], [0.2]]`"),
            );
        }
        if let Some(q) = &p.queries {
            if q.is_empty() {
                errors.push(ParamError::new(&["queries"], "`queries` is empty"));
            }
            if let Some((i, _)) =
                q.iter().enumerate().find(|(_, x)| x.len() != p.inputs.len() || !x.iter().all(|v| v.is_finite()))
            {
                errors.push(ParamError::new(
                    &["queries", &i.to_string()],
                    format!("query {i} must have {} finite numbers", p.inputs.len()),
                ));
            }
        }
        if let (Some(a), Some(b)) = (p.start_secs, p.end_secs)
            && !(b > a)
        {
            errors.push(ParamError::new(&["end_secs"], format!("`end_secs` ({b}) must be after `start_secs` ({a})")));
        }
        errors
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let set: GmmSet = ctx.input("model")?;
        ctx.output("regression", &regress(&set, p)?)
    }
}

/// Regresses every frame on the query times.
pub fn regress(set: &GmmSet, p: &Params) -> Result<GmrSet, StageError> {
    let queries: Vec<Vec<f64>> = match &p.queries {
        Some(q) => q.clone(),
        None => {
            let range = set.time_range;
            let start = p.start_secs.or(range.map(|r| r[0]));
            let end = p.end_secs.or(range.map(|r| r[1]));
            let (Some(start), Some(end)) = (start, end) else {
                return Err(StageError::new("the model has no time range").with_hint("set `start_secs` and `end_secs`"));
            };
            if !(end > start) {
                return Err(StageError::new(format!("query range [{start}, {end}] is empty")));
            }
            let n = p.samples;
            (0..n).map(|i| vec![start + (end - start) * i as f64 / (n - 1) as f64]).collect()
        }
    };
    let n = queries.len();
    let time: Vec<f64> = queries.iter().map(|q| q[0]).collect();
    let queries_m = DMatrix::from_fn(n, p.inputs.len(), |r, c| queries[r][c]);
    let convention = match p.covariance {
        Convention::Total => CovarianceConvention::TotalCovariance,
        Convention::Calinon2007 => CovarianceConvention::Calinon2007,
    };
    let mut frames = Vec::new();
    for f in &set.frames {
        let d = f.model.means.first().map_or(0, Vec::len);
        if let Some(bad) = p.inputs.iter().find(|&&i| i >= d) {
            return Err(StageError::new(format!(
                "frame `{}`: input dimension {bad} does not exist (the model has {d})",
                f.name
            )));
        }
        let outputs: Vec<usize> = (0..d).filter(|i| !p.inputs.contains(i)).collect();
        if outputs.is_empty() {
            return Err(StageError::new(format!("frame `{}`: nothing left to predict", f.name))
                .with_hint("leave at least one dimension out of `inputs`"));
        }
        let reg = GmrRegressor::new(&f.model, &p.inputs, &outputs)
            .map_err(|e| StageError::new(format!("frame `{}`: {e}", f.name)))?;
        let batch = reg
            .predict_batch(&queries_m, convention)
            .map_err(|e| StageError::new(format!("frame `{}`: {e}", f.name)))?;
        let (means, covariances) = batch.to_rows();
        frames.push(FrameGmr { name: f.name.clone(), means, covariances });
    }
    let convention = match p.covariance {
        Convention::Total => "total",
        Convention::Calinon2007 => "calinon2007",
    };
    // A coupled model is reproduced by its own order (product per component, then GMR on time): passed on as is.
    let coupled = if p.inputs == [0] { set.coupled.clone() } else { None };
    Ok(GmrSet { time_secs: time, inputs: p.inputs.clone(), queries, convention: convention.into(), frames, coupled })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::gmm::GmmModel;
    use crate::types::FrameModel;

    fn one_component() -> GmmSet {
        let model = GmmModel {
            priors: vec![1.0],
            means: vec![vec![1.0, 2.0]],
            covariances: vec![vec![vec![2.0, 1.0], vec![1.0, 3.0]]],
        };
        GmmSet {
            time_range: Some([0.0, 2.0]),
            frames: vec![FrameModel { name: "a".into(), model, fit: None, candidates: vec![] }],
            coupled: None,
        }
    }

    #[test]
    fn one_component_is_gaussian_conditioning() {
        let p = Params {
            samples: 3,
            start_secs: None,
            end_secs: None,
            covariance: Convention::Total,
            inputs: vec![0],
            queries: None,
        };
        let out = regress(&one_component(), &p).unwrap();
        assert_eq!(out.time_secs, vec![0.0, 1.0, 2.0]);
        // μ = 2 + (1/2)(t − 1); σ² = 3 − 1·1/2 = 2.5, for every t.
        for (t, (m, c)) in out.time_secs.iter().zip(out.frames[0].means.iter().zip(&out.frames[0].covariances)) {
            assert!((m[0] - (2.0 + 0.5 * (t - 1.0))).abs() < 1e-12);
            assert!((c[0][0] - 2.5).abs() < 1e-12);
        }
    }

    #[test]
    fn conditioning_on_another_dimension() {
        // Condition on dimension 1 (value 3): μ = 1 + (1/3)(3 − 2) = 4/3; σ² = 2 − 1/3.
        let p = Params {
            samples: 2,
            start_secs: None,
            end_secs: None,
            covariance: Convention::Total,
            inputs: vec![1],
            queries: Some(vec![vec![3.0]]),
        };
        let out = regress(&one_component(), &p).unwrap();
        assert!((out.frames[0].means[0][0] - 4.0 / 3.0).abs() < 1e-12, "{:?}", out.frames[0]);
        assert!((out.frames[0].covariances[0][0][0] - (2.0 - 1.0 / 3.0)).abs() < 1e-12);
        assert_eq!(out.inputs, vec![1]);
    }

    #[test]
    fn rejected_params() {
        let base = Params {
            samples: 10,
            start_secs: None,
            end_secs: None,
            covariance: Convention::Total,
            inputs: vec![0],
            queries: None,
        };
        assert_eq!(Gmr::validate(&Params { samples: 1, ..base.clone() })[0].path, ["samples"]);
        assert_eq!(Gmr::validate(&Params { samples: MAX_SAMPLES + 1, ..base.clone() })[0].path, ["samples"]);
        assert_eq!(Gmr::validate(&Params { start_secs: Some(f64::NAN), ..base.clone() })[0].path, ["start_secs"]);
        assert_eq!(
            Gmr::validate(&Params { start_secs: Some(2.0), end_secs: Some(1.0), ..base.clone() })[0].path,
            ["end_secs"]
        );
        assert_eq!(Gmr::validate(&Params { inputs: vec![], ..base.clone() })[0].path, ["inputs"]);
        assert_eq!(Gmr::validate(&Params { inputs: vec![0, 0], ..base.clone() })[0].path, ["inputs"]);
        assert_eq!(Gmr::validate(&Params { inputs: vec![1], ..base.clone() })[0].path, ["queries"]);
        assert_eq!(Gmr::validate(&Params { queries: Some(vec![]), ..base.clone() })[0].path, ["queries"]);
        assert_eq!(
            Gmr::validate(&Params { queries: Some(vec![vec![1.0, 2.0]]), ..base.clone() })[0].path,
            ["queries", "0"]
        );
        assert!(Gmr::validate(&base).is_empty());
    }
}
