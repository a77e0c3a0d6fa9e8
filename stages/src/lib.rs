//! The stage kinds of lfd. Each stage is a pure function of its params, inputs and the files the engine read for it;
//! no stage touches YAML, the cache or the filesystem.

pub mod algo;
mod typed;
pub mod types;

mod align;
mod figures;
mod gmm;
mod gmr;
mod load_demos;
mod load_gmm;
mod reproduce;
mod score;
mod synth_demos;
mod task_constraints;

pub use load_demos::load as load_demo_files;
pub use typed::TypedStage;

use pipeline::Registry;

/// Every stage kind, one line each.
pub fn registry() -> Registry {
    Registry::new(vec![
        typed::boxed::<load_demos::LoadDemos>(),
        typed::boxed::<synth_demos::SynthDemos>(),
        typed::boxed::<align::Align>(),
        typed::boxed::<task_constraints::TaskConstraints>(),
        typed::boxed::<gmm::Gmm>(),
        typed::boxed::<load_gmm::LoadGmm>(),
        typed::boxed::<gmr::Gmr>(),
        typed::boxed::<reproduce::Reproduce>(),
        typed::boxed::<score::Score>(),
        typed::boxed::<figures::Figures>(),
    ])
    .with_canonical(types::GMM_SET, types::canonical_gmm_set)
    .with_inline(types::METRICS)
}
