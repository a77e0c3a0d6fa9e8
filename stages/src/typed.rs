//! Adapts a stage written against typed params to the engine's untyped [`pipeline::Stage`] trait.

use pipeline::{ParamError, Port, Stage, StageContext, StageError};
use schemars::JsonSchema;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::marker::PhantomData;

/// A stage with a params type; implement this, then add one line to [`crate::registry`].
pub trait TypedStage: Send + Sync + 'static {
    /// Params as written in YAML, with documented defaults (`#[serde(default)]`).
    type Params: Serialize + DeserializeOwned + JsonSchema;
    const KIND: &'static str;
    /// Bump when outputs change for the same inputs.
    const VERSION: u32;
    const SUMMARY: &'static str;
    const INPUTS: &'static [Port];
    const OUTPUTS: &'static [Port];
    /// Whether the stage uses [`StageContext::rng_seed`].
    const RANDOMIZED: bool = false;

    /// Range and consistency checks beyond types; every problem, with its path.
    fn validate(_params: &Self::Params) -> Vec<ParamError> {
        Vec::new()
    }

    /// Globs of files to read, relative to the experiment's folder.
    fn files(_params: &Self::Params) -> Vec<String> {
        Vec::new()
    }

    fn compute(params: Self::Params, ctx: &StageContext<'_>) -> Result<Vec<Vec<u8>>, StageError>;
}

struct Typed<T>(PhantomData<T>);

/// Boxes a typed stage for the registry.
pub fn boxed<T: TypedStage>() -> Box<dyn Stage> {
    Box::new(Typed::<T>(PhantomData))
}

impl<T: TypedStage> Stage for Typed<T> {
    fn kind(&self) -> &'static str {
        T::KIND
    }
    fn version(&self) -> u32 {
        T::VERSION
    }
    fn summary(&self) -> &'static str {
        T::SUMMARY
    }
    fn inputs(&self) -> &'static [Port] {
        T::INPUTS
    }
    fn outputs(&self) -> &'static [Port] {
        T::OUTPUTS
    }
    fn randomized(&self) -> bool {
        T::RANDOMIZED
    }
    fn params_schema(&self) -> schemars::Schema {
        schemars::schema_for!(T::Params)
    }
    fn check(&self, params: serde_json::Value) -> Result<serde_json::Value, Vec<ParamError>> {
        let typed: T::Params = pipeline::stage::decode_params(params)?;
        let errors = T::validate(&typed);
        if !errors.is_empty() {
            return Err(errors);
        }
        pipeline::stage::canonical(&typed)
    }
    fn file_patterns(&self, params: &serde_json::Value) -> Vec<String> {
        serde_json::from_value::<T::Params>(params.clone()).map(|p| T::files(&p)).unwrap_or_default()
    }
    fn run(&self, ctx: &StageContext<'_>) -> Result<Vec<Vec<u8>>, StageError> {
        T::compute(ctx.params()?, ctx)
    }
}

/// Encodes an artifact as compact JSON (the stored and hashed form).
pub fn json<T: Serialize>(value: &T) -> Result<Vec<u8>, StageError> {
    serde_json::to_vec(value).map_err(|e| StageError::new(format!("output does not encode: {e}")))
}
