//! `synth_demos`: deterministic human-like demonstrations from the stage's seed: the 2-D mouse and obstacle tasks,
//! the Nao's right arm in 3-D (`nao_reach`: reach an object, carry it to a goal; `nao_obstacle`: over an
//! obstacle) and the whole Nao in joint space (`rollover`: from its back to its front; `rollover_timid`: a roll
//! that works in simulation with every move cut to 70 %; `standup`: from its back to standing), which need the robot (`robot` input, from `load_robot`). Pure.
//!
//! The same generator writes the shipped CSVs (`lfd generate`). See `algo/synth` for the motion models
//! (minimum-jerk segments, Flash & Hogan 1985, with per-demo timing, curvature and smooth noise; for the Nao,
//! minimum-jerk in joint space between via points found by inverse kinematics, the hand pose by forward kinematics).
//!
//! ```yaml
//! demos:
//!   kind: synth_demos
//!   params: { task: obstacle, obstacle: { demos: 4, height: 0.3, tilt: 0.2 } }
//! ```

use crate::algo::synth::{
    Arm, MOTORS, MouseParams, NaoDemo, NaoObstacleParams, NaoReachParams, ObstacleParams, RolloverDemo, RolloverParams,
    SynthDemo, mouse_demos, nao_obstacle_demos, nao_reach_demos, obstacle_demos, rollover_demos, standup_demos,
    timid_rollover_demos,
};
use crate::typed::TypedStage;
use crate::types::{Demo, Demos, Orientation, RobotModel, Rows};
use pipeline::{ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub struct SynthDemos;

/// Params of `synth_demos`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// `mouse` (start → file → bin), `obstacle` (over an obstacle to a goal), `nao_reach`, `nao_obstacle`,
    /// `rollover`, `rollover_timid` or `standup`.
    pub task: Task,
    /// Mouse-task settings (defaults documented in `lfd stages synth_demos`).
    #[serde(default)]
    pub mouse: MouseParams,
    /// Obstacle-task settings.
    #[serde(default)]
    pub obstacle: ObstacleParams,
    /// Nao reach settings (right arm, torso frame).
    #[serde(default, skip_serializing_if = "is_default")]
    pub nao_reach: NaoReachParams,
    /// Nao obstacle settings.
    #[serde(default, skip_serializing_if = "is_default")]
    pub nao_obstacle: NaoObstacleParams,
    /// Nao roll-over settings (all 25 motors).
    #[serde(default, skip_serializing_if = "is_default")]
    pub rollover: RolloverParams,
    /// Timid roll-over settings (all 25 motors; the roll-over's defaults, jitter and noise included). The shipped
    /// recording (`lfd generate rollover-timid`) is the clean one: `{ noise: 0, angle_jitter: 0, duration_jitter:
    /// 0, overlap: 0 }`.
    #[serde(default, skip_serializing_if = "is_default")]
    pub rollover_timid: RolloverParams,
    /// Nao stand-up settings (all 25 motors; the same settings as the roll-over's).
    #[serde(default, skip_serializing_if = "is_default")]
    pub standup: RolloverParams,
}

/// Settings left at their defaults stay out of the canonical params (and so out of older cache keys).
fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    Mouse,
    Obstacle,
    NaoReach,
    NaoObstacle,
    /// The Nao rolling over from its back to its front: a full-body servo recording.
    Rollover,
    /// The Nao rolling over too timidly: `rollover-keyframes`' roll with every joint's move cut to 70 %.
    RolloverTimid,
    /// The Nao getting up from its back to standing: a full-body servo recording.
    Standup,
}

impl TypedStage for SynthDemos {
    type Params = Params;
    const KIND: &'static str = "synth_demos";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "Generates human-like demonstrations: 2-D mouse and obstacle tasks, the Nao's arm in 3-D, its whole-body roll-over and stand-up";
    const INPUTS: &'static [Port] =
        &[Port::new::<RobotModel>("robot", "the robot, for the Nao tasks (from `load_robot`)").optional()];
    const OUTPUTS: &'static [Port] = &[Port::new::<Demos>("demos", "the generated demos")];

    fn randomized(_: &Params) -> bool {
        true
    }

    /// The mouse and obstacle tasks are 2-D, the Nao's 3-D.
    fn output_facts(p: &Params, _: &[&pipeline::Facts]) -> Vec<pipeline::Facts> {
        let dims = match p.task {
            Task::Mouse | Task::Obstacle => "2",
            Task::NaoReach | Task::NaoObstacle => "3",
            Task::Rollover | Task::RolloverTimid | Task::Standup => "0",
        };
        vec![pipeline::Facts::new().with_values(crate::types::facts::DIMS, [dims])]
    }

    fn validate(p: &Params) -> Vec<ParamError> {
        let result = match p.task {
            Task::Mouse => p.mouse.check().map_err(|e| ("mouse", e)),
            Task::Obstacle => p.obstacle.check().map_err(|e| ("obstacle", e)),
            Task::NaoReach => p.nao_reach.check().map_err(|e| ("nao_reach", e)),
            Task::NaoObstacle => p.nao_obstacle.check().map_err(|e| ("nao_obstacle", e)),
            Task::Rollover => p.rollover.check().map_err(|e| ("rollover", e)),
            Task::RolloverTimid => p.rollover_timid.check().map_err(|e| ("rollover_timid", e)),
            Task::Standup => p.standup.check().map_err(|e| ("standup", e)),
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
            Task::Rollover | Task::RolloverTimid | Task::Standup => {
                let robot = ctx.input_opt::<RobotModel>("robot")?.ok_or_else(|| {
                    StageError::invalid("the whole-body tasks need the robot")
                        .with_hint("wire `inputs: { robot: robot/robot }` from a `load_robot` stage")
                })?;
                let demos = match p.task {
                    Task::Rollover => rollover_demos(&p.rollover, &robot, ctx.seed()?),
                    Task::RolloverTimid => timid_rollover_demos(&p.rollover_timid, &robot, ctx.seed()?),
                    _ => standup_demos(&p.standup, &robot, ctx.seed()?),
                };
                let demos = demos.map_err(|e| StageError::invalid(e.to_string()))?;
                return ctx.output("demos", &rollover_to_demos(&demos));
            }
            Task::NaoReach | Task::NaoObstacle => {
                let robot = ctx.input_opt::<RobotModel>("robot")?.ok_or_else(|| {
                    StageError::invalid("the Nao tasks need the robot")
                        .with_hint("wire `inputs: { robot: robot/robot }` from a `load_robot` stage")
                })?;
                let arm = Arm::right(&robot).map_err(|e| StageError::invalid(e.to_string()))?;
                let demos = match p.task {
                    Task::NaoReach => nao_reach_demos(&p.nao_reach, &arm, ctx.seed()?),
                    _ => nao_obstacle_demos(&p.nao_obstacle, &arm, ctx.seed()?),
                };
                let demos = demos.map_err(|e| StageError::new(e.to_string()))?;
                return ctx.output("demos", &nao_to_demos(&demos, &arm.chain.joint_names));
            }
        };
        ctx.output("demos", &to_demos(&raw))
    }
}

/// Converts generated Nao demos to the `Demos` artifact (3-D, quaternions, the arm's joints).
pub fn nao_to_demos(raw: &[NaoDemo], joint_names: &[String]) -> Demos {
    let object_names = raw.first().map(|d| d.objects.iter().map(|o| o.0.clone()).collect()).unwrap_or_default();
    Demos {
        dims: 3,
        joint_names: joint_names.to_vec(),
        object_names,
        orientation: Orientation::Quaternion,
        demos: raw
            .iter()
            .enumerate()
            .map(|(i, d)| {
                let n = d.time_secs.len();
                Demo {
                    name: format!("demo-{:02}", i + 1),
                    time_secs: d.time_secs.clone(),
                    ee: d.ee.iter().map(<[f64; 3]>::as_slice).collect(),
                    ee_orientation: d.ee_quaternion.iter().map(<[f64; 4]>::as_slice).collect(),
                    joints: d.joints.iter().map(Vec::as_slice).collect(),
                    objects: d.objects.iter().map(|o| std::iter::repeat_n(o.1.as_slice(), n).collect()).collect(),
                    object_orientations: d.objects.iter().map(|o| std::iter::repeat_n(o.2.as_slice(), n).collect()).collect(),
                }
            })
            .collect(),
    }
}

/// Converts roll-over recordings to the `Demos` artifact (joints only, no end effector).
pub fn rollover_to_demos(raw: &[RolloverDemo]) -> Demos {
    Demos {
        dims: 0,
        joint_names: MOTORS.iter().map(|m| (*m).to_owned()).collect(),
        object_names: vec![],
        orientation: Orientation::None,
        demos: raw
            .iter()
            .enumerate()
            .map(|(i, d)| Demo {
                name: format!("demo-{:02}", i + 1),
                time_secs: d.time_secs.clone(),
                ee: Rows::empty_rows(d.time_secs.len()),
                ee_orientation: Rows::default(),
                joints: d.joints.iter().map(Vec::as_slice).collect(),
                objects: vec![],
                object_orientations: vec![],
            })
            .collect(),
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
