//! `load_gmm`: reads GMMs (one per frame) from a JSON file, so a model trained elsewhere can be used. Parses only the bytes it is given.
//!
//! Format (the same `lfd show EXP gmm/model` prints; extra fields such as `fit` and `candidates` may be present):
//! ```json
//! { "time_range": [0.0, 2.5],
//!   "frames": [ { "name": "file",
//!                 "model": { "priors": [0.5, 0.5],
//!                            "means": [[0.2, 0.1, 0.0], [1.5, 0.3, 0.2]],
//!                            "covariances": [[[…3×3…]], [[…3×3…]]] } } ] }
//! ```
//! Dimension 0 is time in seconds; the others are the frame's constraint. A scikit-learn `GaussianMixture` fit on
//! (t, y) maps directly: `priors` = `weights_`, `means` = `means_`, `covariances` = `covariances_`.
//!
//! ```yaml
//! model:
//!   kind: load_gmm
//!   params: { file: models/mouse.json }
//! ```

use crate::typed::TypedStage;
use crate::types::{FrameModel, GmmSet};
use pipeline::{ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub struct LoadGmm;

/// Params of `load_gmm`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// JSON file relative to the experiment file.
    pub file: String,
}

/// The file format: frames with models; fit reports optional.
#[derive(Deserialize)]
struct FileFormat {
    time_range: Option<[f64; 2]>,
    frames: Vec<FileFrame>,
}

#[derive(Deserialize)]
struct FileFrame {
    name: String,
    model: crate::algo::gmm::GmmModel,
}

impl TypedStage for LoadGmm {
    type Params = Params;
    const KIND: &'static str = "load_gmm";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Reads one GMM per frame (priors, means, covariances) from a JSON file";
    const INPUTS: &'static [Port] = &[];
    const OUTPUTS: &'static [Port] = &[Port::new::<GmmSet>("model", "one GMM per frame")];

    fn validate(p: &Params) -> Vec<ParamError> {
        // Absolute paths and paths leaving the project are refused by the engine, for every stage that reads files.
        if p.file.trim().is_empty() { vec![ParamError::new(&["file"], "`file` is empty")] } else { Vec::new() }
    }

    fn files(p: &Params) -> Vec<String> {
        vec![p.file.clone()]
    }

    fn compute(_p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let file = ctx.files.first().ok_or_else(|| StageError::invalid("no model file was given"))?;
        ctx.output("model", &parse(&file.path, &file.read_all()?)?)
    }
}

/// Parses and validates a model file.
pub fn parse(path: &str, bytes: &[u8]) -> Result<GmmSet, StageError> {
    let f: FileFormat = serde_json::from_slice(bytes).map_err(|e| {
        StageError::invalid(format!("`{path}` line {}, column {}: {e}", e.line(), e.column())).with_hint(
            "expected `{ \"frames\": [ { \"name\": …, \"model\": { \"priors\", \"means\", \"covariances\" } } ] }`",
        )
    })?;
    if f.frames.is_empty() {
        return Err(StageError::invalid(format!("`{path}` has no frames")));
    }
    for fr in &f.frames {
        fr.model.validate().map_err(|e| StageError::invalid(format!("`{path}`: frame `{}`: {e}", fr.name)))?;
        if fr.model.means.first().map_or(0, Vec::len) < 2 {
            return Err(StageError::invalid(format!(
                "`{path}`: frame `{}` needs time plus at least one dimension",
                fr.name
            )));
        }
    }
    let dims = f.frames[0].model.means.first().map_or(0, Vec::len);
    if let Some(fr) = f.frames.iter().find(|fr| fr.model.means.first().map_or(0, Vec::len) != dims) {
        return Err(StageError::invalid(format!(
            "`{path}`: frame `{}` has {} dimensions but frame `{}` has {dims}",
            fr.name,
            fr.model.means.first().map_or(0, Vec::len),
            f.frames[0].name
        ))
        .with_hint("every frame models time plus the same constraint dimensions"));
    }
    Ok(GmmSet {
        time_range: f.time_range,
        frames: f
            .frames
            .into_iter()
            .map(|fr| FrameModel { name: fr.name, model: fr.model, fit: None, candidates: vec![] })
            .collect(),
        coupled: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_a_valid_file_and_rejects_bad_ones() {
        let ok = br#"{"time_range":[0,1],"frames":[{"name":"a","model":{"priors":[1.0],"means":[[0.5,0.0]],"covariances":[[[1.0,0.0],[0.0,2.0]]]}}]}"#;
        let set = parse("m.json", ok).unwrap();
        assert_eq!(set.frames[0].model.covariances[0][1][1], 2.0);
        let bad_priors = br#"{"frames":[{"name":"a","model":{"priors":[0.7],"means":[[0.5,0.0]],"covariances":[[[1.0,0.0],[0.0,2.0]]]}}]}"#;
        assert!(parse("m.json", bad_priors).unwrap_err().message.starts_with("`m.json`: frame `a`:"));
        let not_pd = br#"{"frames":[{"name":"a","model":{"priors":[1.0],"means":[[0.5,0.0]],"covariances":[[[1.0,2.0],[2.0,1.0]]]}}]}"#;
        assert!(parse("m.json", not_pd).is_err());
        assert!(parse("m.json", b"{").unwrap_err().message.starts_with("`m.json` line 1"));
        assert_eq!(parse("m.json", br#"{"frames":[]}"#).unwrap_err().message, "`m.json` has no frames");
        let mixed = br#"{"frames":[{"name":"a","model":{"priors":[1.0],"means":[[0.5,0.0]],"covariances":[[[1.0,0.0],[0.0,2.0]]]}},
            {"name":"b","model":{"priors":[1.0],"means":[[0.5,0.0,0.0]],"covariances":[[[1.0,0.0,0.0],[0.0,2.0,0.0],[0.0,0.0,1.0]]]}}]}"#;
        assert_eq!(
            parse("m.json", mixed).unwrap_err().message,
            "`m.json`: frame `b` has 3 dimensions but frame `a` has 2"
        );
    }

    #[test]
    fn rejected_params() {
        assert_eq!(LoadGmm::validate(&Params { file: " ".into() })[0].path, ["file"]);
        assert!(LoadGmm::validate(&Params { file: "models/m.json".into() }).is_empty());
    }
}

#[cfg(test)]
mod round_trip {
    use crate::types::{Constraints, FrameConstraint};

    #[test]
    fn what_gmm_writes_load_gmm_reads() {
        let time: Vec<f64> = (0..40).map(|i| f64::from(i) / 39.0).collect();
        let demos = (0..2).map(|d| time.iter().map(|t| vec![t + 0.01 * f64::from(d), 0.5 * t]).collect()).collect();
        let c = Constraints {
            dims: 2,
            time_secs: time,
            frames: vec![FrameConstraint { name: "goal".into(), demos, origins: vec![vec![0.0, 0.0]; 2], axes: Vec::new() }],
            demos_ee: vec![],
        };
        let p: crate::gmm::Params = serde_json::from_value(serde_json::json!({"components": 2})).unwrap();
        let set = crate::gmm::fit_all(&c, &p, &crate::algo::select::Serial { seed: 1 }).unwrap();
        let bytes = serde_json::to_vec_pretty(&set).unwrap();
        let back = super::parse("model.json", &bytes).unwrap();
        assert_eq!(back.frames[0].model, set.frames[0].model);
        assert_eq!(back.time_range, set.time_range);
    }
}
