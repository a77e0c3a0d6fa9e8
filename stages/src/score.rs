//! `score`: how well a GMM per frame (fitted by `gmm` or loaded by `load_gmm`) explains task-space data — the
//! log-likelihood of every (t, y) sample of the constraints under its frame's model. Pure.
//!
//! For frame h with model p_h and N samples x_n = (t_n, y_n) over all demos: `FRAME.log_likelihood` = Σ_n ln p_h(x_n)
//! (nats), `FRAME.per_sample` = that / N, `FRAME.bic` = −2 ln L + k ln N with k the model's free parameters, and
//! `FRAME.samples` = N. The mean over frames of `per_sample` is `per_sample`. Use it to compare a model trained
//! elsewhere (scikit-learn's `score` is the same per-sample mean) with one fitted here, or to score held-out demos.
//!
//! ```yaml
//! scored:
//!   kind: score
//!   inputs: { model: loaded/model, constraints: constraints/constraints }
//! ```

use crate::algo::gmm::{n_free_parameters, score_samples};
use crate::typed::TypedStage;
use crate::types::{Constraints, GmmSet, Metrics};
use pipeline::{Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub struct Score;

/// Params of `score` (none yet).
#[derive(Clone, Debug, Default, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {}

impl TypedStage for Score {
    type Params = Params;
    const KIND: &'static str = "score";
    // 2: scores with the EM kernels' exponential (last bits).
    const VERSION: u32 = 2;
    const SUMMARY: &'static str = "Log-likelihood of task-space data under a GMM per frame (fitted or loaded)";
    const INPUTS: &'static [Port] = &[
        Port::new::<GmmSet>("model", "one GMM per frame"),
        Port::new::<Constraints>("constraints", "the data to score"),
    ];
    const OUTPUTS: &'static [Port] =
        &[Port::new::<Metrics>("metrics", "log-likelihood, per sample and BIC per frame")];

    fn compute(_p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let set: GmmSet = ctx.input("model")?;
        let c: Constraints = ctx.input("constraints")?;
        ctx.output("metrics", &score(&set, &c)?)
    }
}

/// Scores every frame of the model on the constraints' frame of the same name.
pub fn score(set: &GmmSet, c: &Constraints) -> Result<Metrics, StageError> {
    let mut values = BTreeMap::new();
    let mut per_sample = Vec::new();
    for f in &set.frames {
        let Some(data) = c.frames.iter().find(|d| d.name == f.name) else {
            let names: Vec<&str> = c.frames.iter().map(|d| d.name.as_str()).collect();
            return Err(StageError::new(format!(
                "the model has a frame `{}` that the data does not (frames: {})",
                f.name,
                names.join(", ")
            )));
        };
        let all: Vec<usize> = (0..data.demos.len()).collect();
        let rows = crate::algo::select::rows(&c.time_secs, &data.demos, &all);
        let scores = score_samples(&f.model, &rows).map_err(|e| StageError::new(format!("frame `{}`: {e}", f.name)))?;
        let n = scores.len();
        if n == 0 {
            return Err(StageError::new(format!("frame `{}` has no samples to score", f.name)));
        }
        let ll: f64 = scores.iter().sum();
        let k = n_free_parameters(f.model.n_components(), f.model.dim()) as f64;
        values.insert(format!("{}.log_likelihood", f.name), ll);
        values.insert(format!("{}.per_sample", f.name), ll / n as f64);
        values.insert(format!("{}.bic", f.name), -2.0 * ll + k * (n as f64).ln());
        values.insert(format!("{}.samples", f.name), n as f64);
        per_sample.push(ll / n as f64);
    }
    if !per_sample.is_empty() {
        values.insert("per_sample".into(), per_sample.iter().sum::<f64>() / per_sample.len() as f64);
    }
    Ok(Metrics { values })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::gmm::GmmModel;
    use crate::types::{FrameConstraint, FrameModel};

    #[test]
    fn one_gaussian_scores_as_its_closed_form() {
        // One component N((0, 0), diag(1, 4)) over (t, y); samples (0, 0) and (1, 2).
        let model = GmmModel {
            priors: vec![1.0],
            means: vec![vec![0.0, 0.0]],
            covariances: vec![vec![vec![1.0, 0.0], vec![0.0, 4.0]]],
        };
        let set = GmmSet {
            time_range: None,
            frames: vec![FrameModel { name: "a".into(), model, fit: None, candidates: vec![] }],
            coupled: None,
        };
        let c = Constraints {
            dims: 1,
            time_secs: vec![0.0, 1.0],
            frames: vec![FrameConstraint {
                name: "a".into(),
                demos: vec![crate::types::Rows::from(vec![vec![0.0], vec![2.0]])],
                origins: vec![vec![0.0]],
                axes: Vec::new(),
            }],
            demos_ee: vec![],
        };
        let m = score(&set, &c).unwrap();
        // ln N(x) = −ln(2π) − ½ ln det Σ − ½ xᵀΣ⁻¹x with det Σ = 4.
        let base = -(2.0 * std::f64::consts::PI).ln() - 0.5 * 4f64.ln();
        let expect = base + (base - 0.5 * (1.0 + 1.0));
        assert!((m.values["a.log_likelihood"] - expect).abs() < 1e-12, "{:?}", m.values);
        assert!((m.values["a.per_sample"] - expect / 2.0).abs() < 1e-12);
        // k = 1 mean (2) + 1 covariance (3) = 5 free parameters (no free weight).
        assert!((m.values["a.bic"] - (-2.0 * expect + 5.0 * 2f64.ln())).abs() < 1e-9, "{:?}", m.values);
        // A frame the data lacks is named.
        let mut other = c.clone();
        other.frames[0].name = "b".into();
        assert!(score(&set, &other).unwrap_err().message.contains("frame `a` that the data does not"));
    }
}
