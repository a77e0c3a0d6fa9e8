//! `gmr`: Gaussian Mixture Regression of each frame's constraint on time, at evenly spaced query times. Pure.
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
use crate::typed::{TypedStage, json};
use crate::types::{FrameGmr, GMM_SET, GMR_SET, GmmSet, GmrSet};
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

impl TypedStage for Gmr {
    type Params = Params;
    const KIND: &'static str = "gmr";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Gaussian Mixture Regression on time: mean and covariance of each frame's constraint";
    const INPUTS: &'static [Port] = &[Port { name: "model", ty: GMM_SET, ext: "json", doc: "one GMM per frame" }];
    const OUTPUTS: &'static [Port] =
        &[Port { name: "regression", ty: GMR_SET, ext: "json", doc: "per frame: mean and covariance at each time" }];

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut errors = Vec::new();
        if !(2..=1_000_000).contains(&p.samples) {
            errors.push(ParamError::new(&["samples"], format!("`samples` must be in 2..=1000000, got {}", p.samples)));
        }
        for (name, v) in [("start_secs", p.start_secs), ("end_secs", p.end_secs)] {
            if let Some(v) = v
                && !v.is_finite()
            {
                errors.push(ParamError::new(&[name], format!("`{name}` must be finite, got {v}")));
            }
        }
        if let (Some(a), Some(b)) = (p.start_secs, p.end_secs)
            && !(b > a)
        {
            errors.push(ParamError::new(&["end_secs"], format!("`end_secs` ({b}) must be after `start_secs` ({a})")));
        }
        errors
    }

    fn compute(p: Params, ctx: &StageContext<'_>) -> Result<Vec<Vec<u8>>, StageError> {
        let set: GmmSet = ctx.input(0)?;
        Ok(vec![json(&regress(&set, &p)?)?])
    }
}

/// Regresses every frame on the query times.
pub fn regress(set: &GmmSet, p: &Params) -> Result<GmrSet, StageError> {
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
    let time: Vec<f64> = (0..n).map(|i| start + (end - start) * i as f64 / (n - 1) as f64).collect();
    let queries = DMatrix::from_column_slice(n, 1, &time);
    let convention = match p.covariance {
        Convention::Total => CovarianceConvention::TotalCovariance,
        Convention::Calinon2007 => CovarianceConvention::Calinon2007,
    };
    let mut frames = Vec::new();
    for f in &set.frames {
        let d = f.model.means.first().map_or(0, Vec::len);
        if d < 2 {
            return Err(StageError::new(format!(
                "frame `{}`: the model has {d} dimensions; need time plus at least one",
                f.name
            )));
        }
        let outputs: Vec<usize> = (1..d).collect();
        let reg = GmrRegressor::new(&f.model, &[0], &outputs)
            .map_err(|e| StageError::new(format!("frame `{}`: {e}", f.name)))?;
        let batch =
            reg.predict_batch(&queries, convention).map_err(|e| StageError::new(format!("frame `{}`: {e}", f.name)))?;
        let m = d - 1;
        let means = (0..n).map(|i| batch.mean_slice(i).to_vec()).collect();
        let covariances = (0..n)
            .map(|i| {
                let c = batch.covariance(i);
                (0..m).map(|r| (0..m).map(|cc| c[(r, cc)]).collect()).collect()
            })
            .collect();
        frames.push(FrameGmr { name: f.name.clone(), means, covariances });
    }
    let convention = match p.covariance {
        Convention::Total => "total",
        Convention::Calinon2007 => "calinon2007",
    };
    Ok(GmrSet { time_secs: time, convention: convention.into(), frames })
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
        }
    }

    #[test]
    fn one_component_is_gaussian_conditioning() {
        let p = Params { samples: 3, start_secs: None, end_secs: None, covariance: Convention::Total };
        let out = regress(&one_component(), &p).unwrap();
        assert_eq!(out.time_secs, vec![0.0, 1.0, 2.0]);
        // μ = 2 + (1/2)(t − 1); σ² = 3 − 1·1/2 = 2.5, for every t.
        for (t, (m, c)) in out.time_secs.iter().zip(out.frames[0].means.iter().zip(&out.frames[0].covariances)) {
            assert!((m[0] - (2.0 + 0.5 * (t - 1.0))).abs() < 1e-12);
            assert!((c[0][0] - 2.5).abs() < 1e-12);
        }
    }

    #[test]
    fn rejected_params() {
        let base = Params { samples: 10, start_secs: None, end_secs: None, covariance: Convention::Total };
        assert_eq!(Gmr::validate(&Params { samples: 1, ..base.clone() })[0].path, ["samples"]);
        assert_eq!(Gmr::validate(&Params { start_secs: Some(f64::NAN), ..base.clone() })[0].path, ["start_secs"]);
        assert_eq!(
            Gmr::validate(&Params { start_secs: Some(2.0), end_secs: Some(1.0), ..base.clone() })[0].path,
            ["end_secs"]
        );
        assert!(Gmr::validate(&base).is_empty());
    }
}
