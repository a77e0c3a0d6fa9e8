//! The stage kinds of lfd. Each stage is a pure function of its params, inputs and the files the engine read for it;
//! no stage touches YAML, the cache or the filesystem.

pub mod algo;
mod typed;
pub mod types;

mod align;
mod load_demos;

pub use typed::TypedStage;

use pipeline::Registry;

/// Every stage kind, one line each.
pub fn registry() -> Registry {
    Registry::new(vec![typed::boxed::<load_demos::LoadDemos>(), typed::boxed::<align::Align>()])
}
