//! Adapts a stage written against typed params to the engine's untyped [`pipeline::Stage`] trait: params are
//! decoded and validated once, in `check`, and the run receives the checked value.

use pipeline::{CheckPolicy, Checked, Facts, ParamError, Port, Resources, Stage, StageContext, StageError};
use schemars::JsonSchema;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::marker::PhantomData;

/// A stage with a params type; implement this, then add one line to the list in `lib.rs`.
pub trait TypedStage: Send + Sync + 'static {
    /// Params as written in YAML, with documented defaults (`#[serde(default)]`).
    type Params: Serialize + DeserializeOwned + JsonSchema + Send + Sync + 'static;
    const KIND: &'static str;
    /// Bump when outputs change for the same inputs.
    const VERSION: u32;
    const SUMMARY: &'static str;
    const INPUTS: &'static [Port];
    const OUTPUTS: &'static [Port];
    /// How `lfd check` verifies the stage unless the experiment says otherwise.
    const CHECK_POLICY: CheckPolicy = CheckPolicy::Recompute;

    /// Whether the stage draws random numbers with these params ([`StageContext::rng`]).
    fn randomized(_params: &Self::Params) -> bool {
        false
    }

    /// Range and consistency checks beyond types; every problem, with its path.
    fn validate(_params: &Self::Params) -> Vec<ParamError> {
        Vec::new()
    }

    /// Globs of files to read, relative to the experiment's folder.
    fn files(_params: &Self::Params) -> Vec<String> {
        Vec::new()
    }

    /// What is known of each output at load time (see [`Stage::output_facts`]).
    fn output_facts(_params: &Self::Params, _inputs: &[&Facts]) -> Vec<Facts> {
        vec![Facts::new(); Self::OUTPUTS.len()]
    }

    /// Load-time checks of params against what is known of the inputs.
    fn check_inputs(_params: &Self::Params, _inputs: &[&Facts]) -> Vec<ParamError> {
        Vec::new()
    }

    /// Reads inputs with `ctx.input::<T>("name")` and writes every output with `ctx.output("name", &value)`.
    fn compute(params: &Self::Params, ctx: &StageContext<'_>) -> Result<(), StageError>;

    /// What one instance asks of a cluster (see [`Stage::resources`]).
    fn resources(_params: &Self::Params) -> Resources {
        Resources::default()
    }

    /// Whether the instance farms its expensive requests out (see [`Stage::farms`]).
    fn farms(_params: &Self::Params) -> bool {
        false
    }

    /// Serves one farmed request (see [`Stage::serve`]).
    fn serve(_params: &Self::Params, _ctx: &StageContext<'_>, _request: &[u8]) -> Result<(), StageError> {
        Err(StageError::new(format!("internal error: `{}` serves no requests", Self::KIND)))
    }
}

struct Typed<T>(PhantomData<T>);

/// Boxes a typed stage for the registry.
pub fn boxed<T: TypedStage>() -> Box<dyn Stage> {
    Box::new(Typed::<T>(PhantomData))
}

impl<T: TypedStage> Typed<T> {
    fn typed(params: &Checked) -> &T::Params {
        // `Checked` values reach a stage only from its own `check`.
        params.get::<T::Params>().expect("params checked by this stage kind")
    }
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
    fn randomized(&self, params: &Checked) -> bool {
        T::randomized(Self::typed(params))
    }
    fn check_policy(&self) -> CheckPolicy {
        T::CHECK_POLICY
    }
    fn params_schema(&self) -> schemars::Schema {
        schemars::schema_for!(T::Params)
    }
    fn check(&self, params: serde_json::Value) -> Result<Checked, Vec<ParamError>> {
        let typed: T::Params = pipeline::stage::decode_params(params)?;
        let errors = T::validate(&typed);
        if !errors.is_empty() {
            return Err(errors);
        }
        Ok(Checked::new(pipeline::stage::canonical(&typed)?, typed))
    }
    fn file_patterns(&self, params: &Checked) -> Vec<String> {
        T::files(Self::typed(params))
    }
    fn output_facts(&self, params: &Checked, inputs: &[&Facts]) -> Vec<Facts> {
        T::output_facts(Self::typed(params), inputs)
    }
    fn check_inputs(&self, params: &Checked, inputs: &[&Facts]) -> Vec<ParamError> {
        T::check_inputs(Self::typed(params), inputs)
    }
    fn run(&self, ctx: &StageContext<'_>) -> Result<(), StageError> {
        T::compute(ctx.params::<T::Params>()?, ctx)
    }
    fn resources(&self, params: &Checked) -> Resources {
        T::resources(Self::typed(params))
    }
    fn farms(&self, params: &Checked) -> bool {
        T::farms(Self::typed(params))
    }
    fn serve(&self, ctx: &StageContext<'_>, request: &[u8]) -> Result<(), StageError> {
        T::serve(ctx.params::<T::Params>()?, ctx, request)
    }
}
