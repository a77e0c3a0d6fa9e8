//! `export_mcap`: writes a learned motion as an MCAP log of ROS 2 messages, so that it opens in Foxglove and
//! replays on a ROS 2 robot: a joint motion (`trajectory` from `servo_trajectory`/`pso`, or `joints` from `ik`)
//! as `sensor_msgs/msg/JointState` on `/joint_states` at every step plus the whole motion as one
//! `trajectory_msgs/msg/JointTrajectory` on `/joint_trajectory`; a task-space motion (`reproduction`, or the
//! tool point `ik` reached) as `geometry_msgs/msg/PoseStamped` on `/ee_pose`, and each object of a reproduction on
//! `/objects/NAME`; a simulated run (`simulate`'s `run`) as `tf2_msgs/msg/TFMessage` on `/tf`, the pose of every
//! link in the frame at each recorded state, so Foxglove's 3-D panel replays the robot's frames. Stamps count
//! from 0 at the motion's start (for a run, at its first recorded state, settling included); log time equals the
//! stamp. `load_mcap` reads the file back to the same numbers.
//!
//! ```yaml
//! log:
//!   kind: export_mcap
//!   inputs: { trajectory: optimized/trajectory }
//!   params: { chunks: zstd }
//! ```

use crate::algo::robot_log::{self, Channel, Chunks};
use crate::algo::ros::{self, Header, MessageType, Nanos, Pose};
use crate::typed::TypedStage;
use crate::types::{Demo, Demos, JointTrajectory, McapLog, Orientation, Reproduction, ServoTrajectory};
use pipeline::{ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub struct ExportMcap;

/// Params of `export_mcap`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Chunk compression: `zstd` (default), `lz4` or `uncompressed`.
    #[serde(default)]
    pub chunks: Chunks,
    /// The frame the poses are given in (default `world`).
    #[serde(default = "d_frame")]
    pub frame: String,
}

fn d_frame() -> String {
    "world".into()
}

impl TypedStage for ExportMcap {
    type Params = Params;
    const KIND: &'static str = "export_mcap";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Writes a joint or task-space motion as an MCAP log of ROS 2 messages";
    const INPUTS: &'static [Port] = &[
        Port::new::<ServoTrajectory>("trajectory", "a servo trajectory").optional(),
        Port::new::<JointTrajectory>("joints", "a chain's joint trajectory from `ik`").optional(),
        Port::new::<Reproduction>("reproduction", "a task-space reproduction").optional(),
        #[cfg(feature = "sim")]
        Port::new::<crate::types::SimRun>("run", "a simulated run: every link's pose on `/tf`").optional(),
    ];
    const OUTPUTS: &'static [Port] = &[Port::new::<McapLog>("log", "the motion as ROS 2 messages")];

    fn validate(p: &Params) -> Vec<ParamError> {
        if p.frame.is_empty() { vec![ParamError::new(&["frame"], "`frame` names no frame")] } else { Vec::new() }
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let mut channels = Vec::new();
        let servo: Option<ServoTrajectory> = ctx.input_opt("trajectory")?;
        let ik: Option<JointTrajectory> = ctx.input_opt("joints")?;
        let reproduction: Option<Reproduction> = ctx.input_opt("reproduction")?;
        #[cfg(feature = "sim")]
        let run: Option<crate::types::SimRun> = ctx.input_opt("run")?;
        #[cfg(not(feature = "sim"))]
        let run: Option<()> = None;
        if servo.is_none() && ik.is_none() && reproduction.is_none() && run.is_none() {
            return Err(StageError::invalid(
                "`export_mcap` needs an input: `trajectory`, `joints`, `reproduction` or `run`",
            ));
        }
        #[cfg(feature = "sim")]
        if let Some(r) = &run {
            channels.push(link_channel(r, &p.frame));
        }
        if let Some(t) = &servo {
            channels.extend(joint_channels(&t.time_secs, &t.joint_names, &t.positions, &p.frame));
        }
        if let Some(t) = &ik {
            channels.extend(joint_channels(&t.time_secs, &t.joint_names, &t.positions, &p.frame));
            let poses = t.reached.iter().map(|r| Pose { position: [r[0], r[1], r[2]], orientation: [1.0, 0.0, 0.0, 0.0] });
            channels.push(pose_channel("/ee_pose", &t.time_secs, poses, &t.base));
        }
        if let Some(r) = &reproduction {
            let pose = |v: &[f64]| Pose {
                position: [v.first().copied().unwrap_or(0.0), v.get(1).copied().unwrap_or(0.0), v.get(2).copied().unwrap_or(0.0)],
                orientation: [1.0, 0.0, 0.0, 0.0],
            };
            channels.push(pose_channel("/ee_pose", &r.time_secs, r.mean.iter().map(|m| pose(m)), &p.frame));
            for f in &r.frames {
                channels.push(pose_channel(&format!("/objects/{}", f.name), &r.time_secs, f.origin.iter().map(|o| pose(o)), &p.frame));
            }
        }
        let bytes = robot_log::write(&channels, p.chunks, concat!("lfd ", env!("CARGO_PKG_VERSION")))
            .map_err(|e| StageError::new(format!("cannot write the MCAP log: {e}")))?;
        ctx.output("log", &McapLog(bytes))
    }
}

/// Seconds to nanoseconds, rounded: exact for times that are whole nanoseconds.
pub fn nanos(t: f64) -> Nanos {
    (t * 1e9).round() as Nanos
}

fn header(t: Nanos, frame: &str) -> Header {
    Header { stamp: t, frame_id: frame.to_owned() }
}

fn joint_channels(times: &[f64], names: &[String], positions: &[Vec<f64>], frame: &str) -> [Channel; 2] {
    let states = times
        .iter()
        .zip(positions)
        .map(|(t, q)| {
            let t = nanos(*t);
            let m = ros::JointState {
                header: header(t, frame),
                name: names.to_vec(),
                position: q.clone(),
                velocity: Vec::new(),
                effort: Vec::new(),
            };
            (t.max(0) as u64, ros::encode_joint_state(&m))
        })
        .collect();
    let t0 = times.first().map_or(0, |t| nanos(*t));
    let whole = ros::JointTrajectory {
        header: header(t0, frame),
        joint_names: names.to_vec(),
        points: times.iter().zip(positions).map(|(t, q)| (q.clone(), nanos(*t) - t0)).collect(),
    };
    [
        Channel { topic: "/joint_states".into(), kind: MessageType::JointState, messages: states },
        Channel {
            topic: "/joint_trajectory".into(),
            kind: MessageType::JointTrajectory,
            messages: vec![(t0.max(0) as u64, ros::encode_joint_trajectory(&whole))],
        },
    ]
}

fn pose_channel(topic: &str, times: &[f64], poses: impl Iterator<Item = Pose>, frame: &str) -> Channel {
    let messages = times
        .iter()
        .zip(poses)
        .map(|(t, pose)| {
            let t = nanos(*t);
            (t.max(0) as u64, ros::encode_pose_stamped(&ros::PoseStamped { header: header(t, frame), pose }))
        })
        .collect();
    Channel { topic: topic.into(), kind: MessageType::PoseStamped, messages }
}

/// Every link's pose at each recorded state of a simulated run, as one `TFMessage` per state on `/tf`.
#[cfg(feature = "sim")]
fn link_channel(run: &crate::types::SimRun, frame: &str) -> Channel {
    let t0 = run.time_secs.first().copied().unwrap_or(0.0);
    let messages = run
        .time_secs
        .iter()
        .zip(&run.poses)
        .map(|(t, links)| {
            let t = nanos(t - t0);
            let transforms = run
                .link_names
                .iter()
                .zip(links)
                .map(|(name, p)| ros::TransformStamped {
                    header: header(t, frame),
                    child_frame_id: name.clone(),
                    transform: Pose { position: [p[0], p[1], p[2]], orientation: [p[3], p[4], p[5], p[6]] },
                })
                .collect();
            (t.max(0) as u64, ros::encode_tf(&ros::TfMessage { transforms }))
        })
        .collect();
    Channel { topic: "/tf".into(), kind: MessageType::TfMessage, messages }
}

/// A quaternion (w x y z) for a planar angle about z.
fn about_z(theta: f64) -> [f64; 4] {
    let (s, c) = (theta / 2.0).sin_cos();
    [c, 0.0, 0.0, s]
}

/// One demo as an MCAP log: the end effector on `/ee_pose`, each object on `/objects/NAME`, the joints on
/// `/joint_states` (what `lfd convert` writes; `load_mcap` with those topics reads it back).
pub fn demo_log(demos: &Demos, demo: &Demo, chunks: Chunks) -> Result<Vec<u8>, String> {
    let times = &demo.time_secs;
    if times.iter().any(|t| *t < 0.0) {
        return Err("times before 0 do not convert (MCAP log times are unsigned)".into());
    }
    let pose = |p: &[f64], o: Option<&[f64]>| Pose {
        position: [p.first().copied().unwrap_or(0.0), p.get(1).copied().unwrap_or(0.0), p.get(2).copied().unwrap_or(0.0)],
        orientation: match (demos.orientation, o) {
            (Orientation::Angle, Some(a)) => about_z(a[0]),
            (Orientation::Quaternion, Some(q)) => [q[0], q[1], q[2], q[3]],
            _ => [1.0, 0.0, 0.0, 0.0],
        },
    };
    let mut channels = Vec::new();
    if demos.dims > 0 {
        let poses = demo.ee.iter().enumerate().map(|(i, p)| pose(p, demo.ee_orientation.get(i)));
        channels.push(pose_channel("/ee_pose", times, poses, "world"));
    }
    for (k, name) in demos.object_names.iter().enumerate() {
        let o = demo.object_orientations.get(k);
        let poses = demo.objects[k].iter().enumerate().map(|(i, p)| pose(p, o.and_then(|o| o.get(i))));
        channels.push(pose_channel(&format!("/objects/{name}"), times, poses, "world"));
    }
    if !demos.joint_names.is_empty() {
        let positions: Vec<Vec<f64>> = demo.joints.iter().map(<[f64]>::to_vec).collect();
        let [states, _] = joint_channels(times, &demos.joint_names, &positions, "world");
        channels.push(states);
    }
    robot_log::write(&channels, chunks, concat!("lfd ", env!("CARGO_PKG_VERSION")))
}
