//! `lfd generate`: writes synthetic demonstration CSVs (mouse and obstacle tasks, the Nao's arm, its whole-body
//! roll-over and stand-up) from a seed, for shipping as data.

use crate::cli::Code;
use stages::algo::synth::{
    Arm, MouseParams, NaoObstacleParams, NaoReachParams, ObstacleParams, RolloverParams, SynthDemo, mouse_demos,
    nao_csv, nao_obstacle_demos, nao_reach_demos, obstacle_demos, rollover_csv, rollover_demos, standup_demos,
    timid_rollover_demos, to_csv,
};
use std::path::Path;

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Task {
    /// Pointer from a random start to the file, then carrying the file to the bin.
    Mouse,
    /// Passing over an obstacle of a given height and tilt on the way to a goal.
    Obstacle,
    /// The Nao's right arm: from rest, reach an object from above, hold it, carry it to a goal (joints and hand pose).
    NaoReach,
    /// The Nao's right arm over a box-shaped obstacle of a given height (m) from a start to a goal on the table.
    NaoObstacle,
    /// The whole Nao rolling over from its back to its front: the 25 motors' angles over time.
    Rollover,
    /// The whole Nao rolling over too timidly: a roll that works in simulation (`rollover-keyframes`' best) with
    /// every joint's move cut to 70 %; one clean recording.
    RolloverTimid,
    /// The whole Nao getting up from its back to standing: the 25 motors' angles over time.
    Standup,
}

pub struct Options<'a> {
    pub task: Task,
    /// `None`: 3, or 1 for `rollover-timid`.
    pub demos: Option<usize>,
    pub seed: u64,
    pub height: Option<f64>,
    pub robot: &'a Path,
    pub tilt: Option<f64>,
    pub out: &'a Path,
    /// Replace files that already exist.
    pub force: bool,
}

impl Options<'_> {
    fn demos(&self) -> usize {
        self.demos.unwrap_or(3)
    }
}

pub fn run(o: &Options<'_>) -> anyhow::Result<Code> {
    if let (Task::RolloverTimid, Some(n)) = (o.task, o.demos)
        && n != 1
    {
        say!("error: `rollover-timid` writes one clean recording, not `--demos {n}`");
        say!(
            "  = hint: leave out `--demos`, or vary the recordings with a `synth_demos` stage \
             (`task: rollover_timid`, `rollover_timid: {{ demos: 5 }}`: the roll-over's jitter and noise)"
        );
        return Ok(Code::Invalid);
    }
    let texts = if matches!(o.task, Task::Mouse | Task::Obstacle) {
        planar(o).map(|demos| demos.iter().map(to_csv).collect())
    } else {
        nao(o)
    };
    let texts: Vec<String> = match texts {
        Ok(texts) => texts,
        Err(code) => return Ok(code),
    };
    let paths: Vec<_> = (0..texts.len()).map(|i| o.out.join(format!("demo-{:02}.csv", i + 1))).collect();
    if !o.force
        && let Some(existing) = paths.iter().find(|p| std::fs::symlink_metadata(p).is_ok())
    {
        say!("error: `{}` exists; `generate` does not overwrite files", existing.display());
        say!("  = hint: pass `--force` to replace them, or choose another `--out`");
        return Ok(Code::Invalid);
    }
    for (text, path) in texts.iter().zip(&paths) {
        if let Err(e) = pipeline::fsutil::write_atomic(path, text.as_bytes()) {
            say!("error: cannot write `{}`: {e}", path.display());
            return Ok(Code::Io);
        }
        say!("wrote {}", path.display());
    }
    Ok(Code::Ok)
}

/// The Nao tasks: read the robot, generate, write joints and hand pose.
fn nao(o: &Options<'_>) -> Result<Vec<String>, Code> {
    let shown = o.robot.display().to_string();
    let bytes = std::fs::read(o.robot).map_err(|e| {
        say!("error: cannot read `{shown}`: {e}");
        say!("  = hint: run from the project root, or pass `--robot PATH`");
        Code::Io
    })?;
    let robot = stages::parse_robot_file(&shown, &bytes).map_err(|e| {
        say!("error: {}", e.message);
        if let Some(h) = &e.hint {
            say!("  = hint: {h}");
        }
        Code::Invalid
    })?;
    let fail = |e: stages::algo::synth::SynthError| {
        say!("error: {e}");
        Code::Invalid
    };
    if matches!(o.task, Task::Rollover | Task::RolloverTimid | Task::Standup) {
        let p = RolloverParams { demos: o.demos(), ..RolloverParams::default() };
        let demos = match o.task {
            Task::Rollover => rollover_demos(&p, &robot, o.seed),
            Task::Standup => standup_demos(&p, &robot, o.seed),
            _ => timid_rollover_demos(&RolloverParams::clean(), &robot, o.seed),
        };
        return Ok(demos.map_err(fail)?.iter().map(rollover_csv).collect());
    }
    let arm = Arm::right(&robot).map_err(fail)?;
    let demos = match o.task {
        Task::NaoReach => {
            nao_reach_demos(&NaoReachParams { demos: o.demos(), ..NaoReachParams::default() }, &arm, o.seed)
        }
        _ => {
            let d = NaoObstacleParams::default();
            nao_obstacle_demos(
                &NaoObstacleParams { demos: o.demos(), height: o.height.unwrap_or(d.height), ..d },
                &arm,
                o.seed,
            )
        }
    }
    .map_err(fail)?;
    Ok(demos.iter().map(|d| nao_csv(d, &arm.chain.joint_names)).collect())
}

/// The 2-D tasks: the mouse task, and otherwise the obstacle.
fn planar(o: &Options<'_>) -> Result<Vec<SynthDemo>, Code> {
    Ok(match o.task {
        Task::Mouse => {
            let p = MouseParams { demos: o.demos(), ..MouseParams::default() };
            if let Err(e) = p.check() {
                say!("error: {e}");
                return Err(Code::Invalid);
            }
            mouse_demos(&p, o.seed)
        }
        _ => {
            let d = ObstacleParams::default();
            let p = ObstacleParams {
                demos: o.demos(),
                height: o.height.unwrap_or(d.height),
                tilt: o.tilt.unwrap_or(d.tilt),
                ..d
            };
            if let Err(e) = p.check() {
                say!("error: {e}");
                return Err(Code::Invalid);
            }
            obstacle_demos(&p, o.seed)
        }
    })
}
