//! The stage kinds of lfd. Each stage is a pure function of its params, inputs and the files the engine read for it;
//! no stage touches YAML, the cache or the filesystem.

pub mod algo;
mod charts;
#[cfg(feature = "sim")]
mod filmstrip;
mod fitness;
mod typed;
pub mod types;

pub use export_mcap::demo_log;
/// The `ik` stage's solve on in-memory inputs (benchmarks).
pub use ik::{Params as IkParams, solve as solve_ik};
pub use load_demos::load as load_demo_files;
pub use load_robot::parse as parse_robot_file;
pub use typed::{TypedStage, boxed};

use pipeline::Registry;

/// Declares the stage kinds: each line names the module (one file per kind) and its type. The module
/// declarations, the registry, the schema (`lfd schema`) and the stage tables of the README and ARCHITECTURE
/// (`lfd stages --markdown`, checked by a freshness test) all come from this one list.
macro_rules! stage_kinds {
    ($($(#[$meta:meta])* $module:ident::$kind:ident),* $(,)?) => {
        $($(#[$meta])* mod $module;)*

        /// Every stage kind.
        pub fn registry() -> Registry {
            Registry::new(all())
        }

        /// Every stage kind, boxed, for a registry that adds its own (tests).
        pub fn all() -> Vec<Box<dyn pipeline::Stage>> {
            vec![$($(#[$meta])* typed::boxed::<$module::$kind>()),*]
        }

        /// The YAML example in a stage kind's documentation (the first ```` ```yaml ```` block of its file's `//!`
        /// comment), so that `lfd stages KIND` shows it and a test checks that every example is valid.
        pub fn example(kind: &str) -> Option<String> {
            let sources: &[(&str, &str)] =
                &[$($(#[$meta])* (<$module::$kind as TypedStage>::KIND, include_str!(concat!(stringify!($module), ".rs")))),*];
            let (_, source) = sources.iter().find(|(k, _)| *k == kind)?;
            doc_example(source)
        }
    };
}

/// The first YAML block of a file's `//!` documentation, without the comment markers.
fn doc_example(source: &str) -> Option<String> {
    let doc: Vec<&str> = source
        .lines()
        .take_while(|l| l.starts_with("//!") || l.trim().is_empty())
        .map(|l| l.strip_prefix("//!").map_or(l, |r| r.strip_prefix(' ').unwrap_or(r)))
        .collect();
    let start = doc.iter().position(|l| l.trim() == "```yaml")?;
    let len = doc[start + 1..].iter().position(|l| l.trim() == "```")?;
    Some(doc[start + 1..start + 1 + len].join("\n") + "\n")
}

stage_kinds! {
    load_demos::LoadDemos,
    load_mcap::LoadMcap,
    load_robot_text::LoadRobotText,
    synth_demos::SynthDemos,
    align::Align,
    task_constraints::TaskConstraints,
    joint_constraints::JointConstraints,
    gmm::Gmm,
    load_gmm::LoadGmm,
    gmr::Gmr,
    reproduce::Reproduce,
    score::Score,
    smooth::Smooth,
    load_robot::LoadRobot,
    ik::Ik,
    arm_figures::ArmFigures,
    figures::Figures,
    pca::Pca,
    control_points::ControlPointsStage,
    pso::Pso,
    servo_trajectory::ServoTrajectoryStage,
    gait::Gait,
    keyframes::KeyframesStage,
    export_mcap::ExportMcap,
    export_servo_text::ExportServoText,
    #[cfg(feature = "sim")]
    simulate::Simulate,
    #[cfg(feature = "sim")]
    pick::Pick,
}
