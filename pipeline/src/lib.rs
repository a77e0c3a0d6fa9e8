//! The lfd engine: experiment YAML → checked plan → cached, parallel, crash-safe execution. Knows no algorithm.

pub mod artifact;
pub mod cache;
pub mod compare;
pub mod diag;
pub mod exec;
pub mod fsutil;
pub mod hash;
pub mod lock;
pub mod paths;
pub mod plan;
pub mod record;
pub mod rounds;
pub mod session;
pub mod slurm;
pub mod spec;
pub mod stage;
pub mod yaml;

pub use artifact::{Artifact, ArtifactType, Codec, Facts, Requirement, Role};
pub use diag::{Diagnostic, Diagnostics};
pub use plan::{Plan, load, load_with};
pub use stage::{
    CheckPolicy, Checked, FileInput, ParamError, Port, Registry, Resources, Stage, StageContext, StageError,
};
