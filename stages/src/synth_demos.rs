//! `synth_demos`: deterministic human-like demonstrations (mouse task, obstacle task) from the stage's seed. Pure.
//!
//! The same generator writes the shipped CSVs (`lfd generate`). See `algo/synth.rs` for the motion model
//! (minimum-jerk segments, Flash & Hogan 1985, with per-demo timing, curvature and smooth noise).
//!
//! ```yaml
//! demos:
//!   kind: synth_demos
//!   params: { task: obstacle, obstacle: { demos: 4, height: 0.3, tilt: 0.2 } }
//! ```

use crate::algo::synth::{MouseParams, ObstacleParams, SynthDemo, mouse_demos, obstacle_demos};
use crate::typed::TypedStage;
use crate::types::{Demo, Demos, Orientation, Rows};
use pipeline::{ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub struct SynthDemos;

/// Params of `synth_demos`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// `mouse` (start → file → bin) or `obstacle` (over an obstacle to a goal).
    pub task: Task,
    /// Mouse-task settings (defaults documented in `lfd stages synth_demos`).
    #[serde(default)]
    pub mouse: MouseParams,
    /// Obstacle-task settings.
    #[serde(default)]
    pub obstacle: ObstacleParams,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    Mouse,
    Obstacle,
}

impl TypedStage for SynthDemos {
    type Params = Params;
    const KIND: &'static str = "synth_demos";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Generates human-like 2-D demonstrations of the mouse or obstacle task";
    const INPUTS: &'static [Port] = &[];
    const OUTPUTS: &'static [Port] = &[Port::new::<Demos>("demos", "the generated demos")];

    fn randomized(_: &Params) -> bool {
        true
    }

    /// Both tasks are 2-D.
    fn output_facts(_: &Params, _: &[&pipeline::Facts]) -> Vec<pipeline::Facts> {
        vec![pipeline::Facts::new().with_values(crate::types::facts::DIMS, ["2"])]
    }

    fn validate(p: &Params) -> Vec<ParamError> {
        let result = match p.task {
            Task::Mouse => p.mouse.check().map_err(|e| ("mouse", e)),
            Task::Obstacle => p.obstacle.check().map_err(|e| ("obstacle", e)),
        };
        match result {
            Ok(()) => Vec::new(),
            Err((at, e)) => vec![ParamError::new(&[at], e.to_string())],
        }
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let raw = match p.task {
            Task::Mouse => mouse_demos(&p.mouse, ctx.seed()?),
            Task::Obstacle => obstacle_demos(&p.obstacle, ctx.seed()?),
        };
        ctx.output("demos", &to_demos(&raw))
    }
}

/// Converts generated demos to the `Demos` artifact.
pub fn to_demos(raw: &[SynthDemo]) -> Demos {
    let object_names = raw.first().map(|d| d.objects.iter().map(|o| o.0.clone()).collect()).unwrap_or_default();
    Demos {
        dims: 2,
        joint_names: vec![],
        object_names,
        orientation: Orientation::None,
        demos: raw
            .iter()
            .enumerate()
            .map(|(i, d)| Demo {
                name: format!("demo-{:02}", i + 1),
                time_secs: d.time_secs.clone(),
                ee: d.ee.iter().collect(),
                ee_orientation: Rows::default(),
                joints: Rows::empty_rows(d.time_secs.len()),
                objects: d.objects.iter().map(|o| o.1.iter().collect()).collect(),
                object_orientations: vec![],
            })
            .collect(),
    }
}
