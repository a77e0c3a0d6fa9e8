//! `load_mcap`: reads demonstrations from MCAP robot logs (ROS 2 messages in CDR) into the same `Demos` artifact
//! `load_demos` makes from CSV, so the rest of an experiment does not change with the format.
//!
//! What is read, by topic or by frame names:
//! - `end_effector` and each of `objects`: a pose, either from a `geometry_msgs/msg/PoseStamped` topic
//!   (`{ topic: /ee_pose }`) or from the TF tree (`{ parent: world, child: gripper }`: the pose of `child` in
//!   `parent`, composed through `tf2_msgs/msg/TFMessage` on `/tf` and `/tf_static` when the frames are not
//!   adjacent);
//! - `joints`: the positions of a `sensor_msgs/msg/JointState` topic, as `j.NAME` columns (every joint the
//!   messages name, or the listed ones). A message may carry a subset of the joints.
//!
//! **One time base.** The end effector's samples (or, without one, the joints' messages) give the demo's times;
//! every other stream is interpolated to them (linearly; orientations by normalized linear interpolation of the
//! quaternions), so topics at different rates and irregular stamps line up. Base samples outside the time span of
//! any other stream are dropped, never extrapolated. Times are the messages' header stamps (`time: header`,
//! the default: when the robot measured) or the log times (`time: log`: when the recorder wrote), counted from
//! the demo's first sample. One file per demo, or one file cut into demos wherever the base has a gap longer than
//! `split_gap_secs`, or at each message of a marker topic (`split_marker`, any message type: its log time starts
//! a demo, so a button press logged by the recorder cuts the log).
//!
//! **Encodings.** Channels in CDR (what rosbag2 writes) need their schema to name the expected type; channels in
//! JSON are read by the message definition's field names (see [`crate::algo::ros_json`] for the mapping) and
//! may come without a schema.
//!
//! ```yaml
//! demos:
//!   kind: load_mcap
//!   params:
//!     files: data/mouse-3-mcap/*.mcap
//!     dims: 2
//!     end_effector: { topic: /ee_pose }
//!     objects: { file: { topic: /objects/file }, bin: { topic: /objects/bin } }
//! ```

use crate::algo::robot_log::{self, LogError};
use crate::algo::ros::{self, MessageType, Nanos, Pose};
use crate::algo::ros_json;
use crate::load_demos::Globs;
use crate::typed::TypedStage;
use crate::types::{Demo, Demos, Orientation, Rows};
use pipeline::{FileInput, ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};

pub struct LoadMcap;

/// Params of `load_mcap`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Glob of MCAP files relative to the experiment file (or a list of globs); one demo per file unless
    /// `split_gap_secs` cuts them.
    pub files: Globs,
    /// Spatial dimension of the end effector and objects: 3 (default) or 2 (x and y of each pose; z is dropped).
    #[serde(default = "d_dims")]
    pub dims: usize,
    /// Where the end effector's pose comes from (default: none, a joint-space demo).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_effector: Option<PoseSource>,
    /// Object name → where its pose comes from.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub objects: BTreeMap<String, PoseSource>,
    /// The joint-state topic and, optionally, which joints (default: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joints: Option<JointSource>,
    /// Keep orientations (quaternion columns in 3-D, an angle about z in 2-D) (default false).
    #[serde(default)]
    pub orientation: bool,
    /// `header` (default: the messages' stamps) or `log` (the recorder's log times).
    #[serde(default)]
    pub time: TimeSource,
    /// Topics that carry the TF tree (default `[/tf, /tf_static]`).
    #[serde(default = "d_tf")]
    pub tf_topics: Vec<String>,
    /// Cut a file into demos wherever its time base pauses longer than this (s) (default: one demo per file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split_gap_secs: Option<f64>,
    /// Cut a file into demos at the messages of this topic (any type): each message starts a demo at its log
    /// time; samples before the first are dropped (default: one demo per file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split_marker: Option<String>,
    /// Fewest samples a demo may have (default 2).
    #[serde(default = "d_min_samples")]
    pub min_samples: usize,
}

/// A pose from a `PoseStamped` topic or from two frames of the TF tree.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(untagged, deny_unknown_fields)]
pub enum PoseSource {
    Topic { topic: String },
    Frames { parent: String, child: String },
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct JointSource {
    pub topic: String,
    /// Joints to keep, in this order (default: every joint the messages name, in order of first appearance).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub names: Option<Vec<String>>,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum TimeSource {
    #[default]
    Header,
    Log,
}

fn d_dims() -> usize {
    3
}
fn d_tf() -> Vec<String> {
    vec!["/tf".into(), "/tf_static".into()]
}
fn d_min_samples() -> usize {
    2
}

impl TypedStage for LoadMcap {
    type Params = Params;
    const KIND: &'static str = "load_mcap";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Reads demonstrations from MCAP robot logs (ROS 2 poses, TF and joint states)";
    const INPUTS: &'static [Port] = &[];
    const OUTPUTS: &'static [Port] = &[Port::new::<Demos>("demos", "the demonstrations")];

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut e = Vec::new();
        if p.dims != 2 && p.dims != 3 {
            e.push(ParamError::new(&["dims"], format!("`dims` is 2 or 3, got {}", p.dims)));
        }
        if p.end_effector.is_none() && p.joints.is_none() {
            e.push(
                ParamError::new(&[], "nothing to read: neither `end_effector` nor `joints` is given")
                    .with_hint("add `end_effector: { topic: /ee_pose }` or `joints: { topic: /joint_states }`"),
            );
        }
        if p.end_effector.is_none() && !p.objects.is_empty() {
            e.push(ParamError::new(&["objects"], "objects need an `end_effector` (constraints are relative to them)"));
        }
        if let Some(g) = p.split_gap_secs
            && !(g.is_finite() && g > 0.0)
        {
            e.push(ParamError::new(&["split_gap_secs"], format!("`split_gap_secs` must be positive, got {g}")));
        }
        if p.split_gap_secs.is_some() && p.split_marker.is_some() {
            e.push(
                ParamError::new(&["split_marker"], "`split_marker` and `split_gap_secs` both cut demos")
                    .with_hint("keep one of the two"),
            );
        }
        if p.split_marker.as_deref() == Some("") {
            e.push(ParamError::new(&["split_marker"], "`split_marker` names no topic"));
        }
        if p.min_samples < 2 {
            e.push(ParamError::new(&["min_samples"], "`min_samples` must be at least 2"));
        }
        for name in p.objects.keys() {
            if name.is_empty() || name.contains('.') || name == "j" {
                e.push(ParamError::new(&["objects", name], format!("`{name}` cannot name an object")));
            }
        }
        e
    }

    fn files(p: &Params) -> Vec<String> {
        p.files.list()
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let demos = load(ctx.files, p)?;
        ctx.output("demos", &demos)
    }
}

/// Reads every file into demos and checks they share one set of joints.
pub fn load(files: &[FileInput], p: &Params) -> Result<Demos, StageError> {
    if files.is_empty() {
        return Err(StageError::invalid("`files` matches no MCAP file"));
    }
    let orientation = match (p.orientation, p.end_effector.is_some(), p.dims) {
        (false, _, _) | (true, false, _) => Orientation::None,
        (true, true, 2) => Orientation::Angle,
        (true, true, _) => Orientation::Quaternion,
    };
    let mut out = Demos {
        dims: if p.end_effector.is_some() { p.dims } else { 0 },
        joint_names: Vec::new(),
        object_names: p.objects.keys().cloned().collect(),
        orientation,
        demos: Vec::new(),
    };
    for (k, file) in files.iter().enumerate() {
        let bytes = file.read_all()?;
        let (names, demos) = read_file(&file.path, &bytes, p, orientation).map_err(|e| e.hint_for(file))?;
        if k == 0 {
            out.joint_names = names;
        } else if names != out.joint_names {
            return Err(StageError::invalid(format!(
                "`{}` names joints {:?}, but `{}` named {:?}",
                file.path, names, files[0].path, out.joint_names
            ))
            .with_hint("list the joints in `joints.names` so every file gives the same columns"));
        }
        out.demos.extend(demos);
    }
    Ok(out)
}

/// An error in one file, with what to try.
struct FileError {
    message: String,
    hint: Option<String>,
}

impl FileError {
    fn new(message: impl Into<String>) -> Self {
        Self { message: message.into(), hint: None }
    }
    fn hint(mut self, hint: impl Into<String>) -> Self {
        self.hint = Some(hint.into());
        self
    }
    fn hint_for(self, file: &FileInput) -> StageError {
        let e = StageError::invalid(format!("`{}`: {}", file.path, self.message));
        match self.hint {
            Some(h) => e.with_hint(h),
            None => e,
        }
    }
}

/// A pose over time: times (ns) strictly increasing, the log time of each sample, poses.
#[derive(Clone, Debug, Default)]
struct Track {
    times: Vec<Nanos>,
    logged: Vec<u64>,
    poses: Vec<Pose>,
}

impl Track {
    /// The pose at `t` (linear in position, normalized-linear in orientation); `None` outside the track.
    fn at(&self, t: Nanos) -> Option<Pose> {
        let (i, a) = bracket(&self.times, t)?;
        let Some(a) = a else { return Some(self.poses[i]) };
        let (p, q) = (&self.poses[i], &self.poses[i + 1]);
        let position: [f64; 3] = std::array::from_fn(|d| p.position[d] * (1.0 - a) + q.position[d] * a);
        let dot: f64 = p.orientation.iter().zip(&q.orientation).map(|(x, y)| x * y).sum();
        let s = if dot < 0.0 { -1.0 } else { 1.0 };
        let o: [f64; 4] = std::array::from_fn(|d| p.orientation[d] * (1.0 - a) + s * q.orientation[d] * a);
        let norm = o.iter().map(|x| x * x).sum::<f64>().sqrt();
        Some(Pose { position, orientation: o.map(|x| x / norm) })
    }

    /// Sorts by time; a repeated time keeps the later message.
    fn sorted(mut samples: Vec<(Nanos, (u64, Pose))>) -> Self {
        last_per_time(&mut samples);
        Self {
            times: samples.iter().map(|s| s.0).collect(),
            logged: samples.iter().map(|s| s.1.0).collect(),
            poses: samples.iter().map(|s| s.1.1).collect(),
        }
    }
}

/// Sorts samples by time (stably) and keeps, of samples with the same time, the later one.
fn last_per_time<T: Copy>(samples: &mut Vec<(Nanos, T)>) {
    samples.sort_by_key(|s| s.0);
    samples.dedup_by(|later, earlier| {
        let same = later.0 == earlier.0;
        if same {
            earlier.1 = later.1;
        }
        same
    });
}

/// A scalar over time (one joint).
#[derive(Clone, Debug, Default)]
struct Scalar {
    times: Vec<Nanos>,
    values: Vec<f64>,
}

impl Scalar {
    fn at(&self, t: Nanos) -> Option<f64> {
        let (i, a) = bracket(&self.times, t)?;
        Some(a.map_or(self.values[i], |a| self.values[i] * (1.0 - a) + self.values[i + 1] * a))
    }
}

/// Where `t` falls among increasing `times`: the sample at or before it and, unless `t` is that sample's time,
/// the fraction of the way to the next; `None` outside the span (no extrapolation).
fn bracket(times: &[Nanos], t: Nanos) -> Option<(usize, Option<f64>)> {
    let (&first, &last) = (times.first()?, times.last()?);
    if t < first || t > last {
        return None;
    }
    let i = times.partition_point(|&x| x <= t) - 1;
    if times[i] == t {
        return Some((i, None));
    }
    Some((i, Some((t - times[i]) as f64 / (times[i + 1] - times[i]) as f64)))
}

/// The TF tree over time: for each (parent, child) edge, its transforms; static ones hold for all time.
#[derive(Default)]
struct Tree {
    edges: BTreeMap<(String, String), (Track, bool)>,
}

impl Tree {
    /// The edges from `parent` down to `child` (each `(parent, child, inverted)`), through any common ancestor.
    fn path(&self, parent: &str, child: &str) -> Result<Vec<(String, String, bool)>, FileError> {
        // Breadth-first over the undirected tree.
        let mut prev: BTreeMap<String, (String, String, String, bool)> = BTreeMap::new();
        let mut queue = std::collections::VecDeque::from([parent.to_owned()]);
        let mut seen: BTreeSet<String> = [parent.to_owned()].into();
        while let Some(f) = queue.pop_front() {
            if f == child {
                break;
            }
            for (p, c) in self.edges.keys() {
                let (next, inverted) = if *p == f { (c, false) } else if *c == f { (p, true) } else { continue };
                if seen.insert(next.clone()) {
                    prev.insert(next.clone(), (f.clone(), p.clone(), c.clone(), inverted));
                    queue.push_back(next.clone());
                }
            }
        }
        if parent != child && !prev.contains_key(child) {
            let frames: BTreeSet<&String> = self.edges.keys().flat_map(|(p, c)| [p, c]).collect();
            let frames: Vec<&str> = frames.into_iter().map(String::as_str).collect();
            return Err(FileError::new(format!("the TF tree has no path from `{parent}` to `{child}`")).hint(
                if frames.is_empty() {
                    "the log has no transforms on its TF topics".to_owned()
                } else {
                    format!("its frames are: {}", frames.join(", "))
                },
            ));
        }
        let mut path = Vec::new();
        let mut at = child.to_owned();
        while at != parent {
            let (from, p, c, inverted) = prev[&at].clone();
            path.push((p, c, inverted));
            at = from;
        }
        path.reverse();
        Ok(path)
    }

    /// The pose of `child` in `parent` over time, on the times of the path's most frequent moving edge.
    fn track(&self, parent: &str, child: &str) -> Result<Track, FileError> {
        let path = self.path(parent, child)?;
        let (base, logged) = path
            .iter()
            .map(|(p, c, _)| &self.edges[&(p.clone(), c.clone())])
            .filter(|(_, is_static)| !is_static)
            .max_by_key(|(t, _)| t.times.len())
            .map_or_else(|| (vec![0], vec![0]), |(t, _)| (t.times.clone(), t.logged.clone()));
        let mut out = Track::default();
        'time: for (t, logged) in base.into_iter().zip(logged) {
            let mut iso = nalgebra::Isometry3::identity();
            for (p, c, inverted) in &path {
                let (track, is_static) = &self.edges[&(p.clone(), c.clone())];
                let pose = if *is_static { track.poses.last().copied() } else { track.at(t) };
                let Some(pose) = pose else { continue 'time };
                let step = pose.isometry();
                iso *= if *inverted { step.inverse() } else { step };
            }
            out.times.push(t);
            out.logged.push(logged);
            out.poses.push(Pose::from_isometry(&iso));
        }
        Ok(out)
    }
}

/// One sample on the time base: time, end-effector pose, object poses, joint angles.
type Sample = (Nanos, Pose, Vec<Pose>, Vec<f64>);

/// How a message's payload decodes: CDR or JSON, by the channel's encoding.
fn decode<T>(
    m: &robot_log::Message,
    cdr: fn(&[u8]) -> Result<T, ros::CdrError>,
    json: fn(&[u8]) -> Result<T, ros_json::JsonError>,
    want: MessageType,
) -> Result<T, FileError> {
    let failed = |e: String| {
        FileError::new(format!("topic `{}`, {}: {e}", m.topic, m.place()))
            .hint(format!("the message is shorter than or different from the `{}` message", want.name()))
    };
    if m.encoding == "json" { json(&m.data).map_err(|e| failed(e.to_string())) } else { cdr(&m.data).map_err(|e| failed(e.to_string())) }
}

/// One file's joint names and demos.
fn read_file(path: &str, bytes: &[u8], p: &Params, orientation: Orientation) -> Result<(Vec<String>, Vec<Demo>), FileError> {
    let mut topics: BTreeSet<String> = BTreeSet::new();
    let mut uses_tf = false;
    for s in p.end_effector.iter().chain(p.objects.values()) {
        match s {
            PoseSource::Topic { topic } => {
                topics.insert(topic.clone());
            }
            PoseSource::Frames { .. } => uses_tf = true,
        }
    }
    if let Some(j) = &p.joints {
        topics.insert(j.topic.clone());
    }
    let pose_topics: BTreeSet<String> = p
        .end_effector
        .iter()
        .chain(p.objects.values())
        .filter_map(|s| match s {
            PoseSource::Topic { topic } => Some(topic.clone()),
            PoseSource::Frames { .. } => None,
        })
        .collect();
    if let Some(marker) = &p.split_marker {
        topics.insert(marker.clone());
    }
    let messages = robot_log::read(bytes, &topics).map_err(|e| match e {
        LogError::NoTopic { .. } => FileError::new(e.to_string()).hint("name one of the log's topics in the params"),
        other => FileError::new(other.to_string()).hint("is it an MCAP file, written to the end?"),
    })?;
    let tf_messages = if uses_tf {
        // The TF topics may be absent (a log with only a static tree has no `/tf`): read those present.
        let all: BTreeSet<String> = p.tf_topics.iter().cloned().collect();
        let mut got = Vec::new();
        for t in &all {
            match robot_log::read(bytes, &[t.clone()].into()) {
                Ok(m) => got.extend(m),
                Err(LogError::NoTopic { .. }) => {}
                Err(e) => return Err(FileError::new(e.to_string())),
            }
        }
        got
    } else {
        Vec::new()
    };
    let stamp = |m: &robot_log::Message, header: &ros::Header| match p.time {
        TimeSource::Header => header.stamp,
        TimeSource::Log => i64::try_from(m.log_time).unwrap_or(i64::MAX),
    };
    let expect = |m: &robot_log::Message, want: MessageType| -> Result<(), FileError> {
        if m.encoding != "cdr" && m.encoding != "json" {
            return Err(FileError::new(format!(
                "topic `{}` is encoded as `{}`; lfd reads ROS 2 CDR and JSON messages",
                m.topic, m.encoding
            ))
            .hint("record the topic with ROS 2 (rosbag2's MCAP storage writes CDR)"));
        }
        // JSON describes itself: a JSON channel without a schema is read by its fields.
        let unnamed_json = m.encoding == "json" && m.schema.is_empty();
        if !unnamed_json && MessageType::from_name(&m.schema) != Some(want) {
            return Err(FileError::new(format!(
                "topic `{}` carries `{}`, not `{}`",
                m.topic,
                if m.schema.is_empty() { "no schema" } else { &m.schema },
                want.name()
            )));
        }
        Ok(())
    };

    // Pose topics.
    let mut tracks: BTreeMap<String, Track> = BTreeMap::new();
    for topic in &pose_topics {
        let mut samples = Vec::new();
        for m in messages.iter().filter(|m| &m.topic == topic) {
            expect(m, MessageType::PoseStamped)?;
            let ps = decode(m, ros::decode_pose_stamped, ros_json::decode_pose_stamped, MessageType::PoseStamped)?;
            check_pose(&ps.pose).map_err(|what| FileError::new(format!("topic `{topic}`, {}: {what}", m.place())))?;
            samples.push((stamp(m, &ps.header), (m.log_time, ps.pose)));
        }
        tracks.insert(topic.clone(), Track::sorted(samples));
    }
    // The TF tree.
    let mut tree = Tree::default();
    for m in &tf_messages {
        expect(m, MessageType::TfMessage)?;
        let is_static = m.topic.ends_with("_static");
        for t in decode(m, ros::decode_tf, ros_json::decode_tf, MessageType::TfMessage)?.transforms {
            check_pose(&t.transform).map_err(|what| {
                FileError::new(format!("topic `{}`, {}, transform to `{}`: {what}", m.topic, m.place(), t.child_frame_id))
            })?;
            let time = stamp(m, &t.header);
            let e = tree.edges.entry((t.header.frame_id.clone(), t.child_frame_id.clone())).or_insert_with(|| (Track::default(), is_static));
            e.0.times.push(time);
            e.0.logged.push(m.log_time);
            e.0.poses.push(t.transform);
        }
    }
    for (track, _) in tree.edges.values_mut() {
        let samples = (0..track.times.len()).map(|i| (track.times[i], (track.logged[i], track.poses[i]))).collect();
        *track = Track::sorted(samples);
    }
    let pose_track = |s: &PoseSource| -> Result<Track, FileError> {
        match s {
            PoseSource::Topic { topic } => Ok(tracks[topic].clone()),
            PoseSource::Frames { parent, child } => tree.track(parent, child),
        }
    };
    // Joints.
    let mut joint_names: Vec<String> = Vec::new();
    let mut joints: BTreeMap<String, Scalar> = BTreeMap::new();
    let mut joint_times: Vec<(Nanos, u64)> = Vec::new();
    if let Some(j) = &p.joints {
        for m in messages.iter().filter(|m| m.topic == j.topic) {
            expect(m, MessageType::JointState)?;
            let js = decode(m, ros::decode_joint_state, ros_json::decode_joint_state, MessageType::JointState)?;
            if js.position.len() != js.name.len() {
                return Err(FileError::new(format!(
                    "topic `{}`, {}: {} names but {} positions",
                    j.topic,
                    m.place(),
                    js.name.len(),
                    js.position.len()
                )));
            }
            let t = stamp(m, &js.header);
            joint_times.push((t, m.log_time));
            for (name, q) in js.name.iter().zip(&js.position) {
                if !q.is_finite() {
                    return Err(FileError::new(format!("topic `{}`, {}: joint `{name}` is {q}", j.topic, m.place())));
                }
                if !joint_names.contains(name) {
                    joint_names.push(name.clone());
                }
                let s = joints.entry(name.clone()).or_default();
                s.times.push(t);
                s.values.push(*q);
            }
        }
        for s in joints.values_mut() {
            let mut pairs: Vec<(Nanos, f64)> = s.times.iter().copied().zip(s.values.iter().copied()).collect();
            last_per_time(&mut pairs);
            *s = Scalar { times: pairs.iter().map(|p| p.0).collect(), values: pairs.iter().map(|p| p.1).collect() };
        }
        if let Some(names) = &j.names {
            if let Some(missing) = names.iter().find(|n| !joints.contains_key(*n)) {
                return Err(FileError::new(format!("topic `{}` names no joint `{missing}`", j.topic))
                    .hint(format!("its joints are: {}", joint_names.join(", "))));
            }
            joint_names.clone_from(names);
        }
        // One base sample per stamp (the last logged).
        last_per_time(&mut joint_times);
    }

    // The time base, then every stream on it.
    let ee = p.end_effector.as_ref().map(&pose_track).transpose()?;
    let objects: Vec<Track> = p.objects.values().map(&pose_track).collect::<Result<_, _>>()?;
    let (base, base_logged): (Vec<Nanos>, Vec<u64>) = match &ee {
        Some(t) => (t.times.clone(), t.logged.clone()),
        None => joint_times.into_iter().unzip(),
    };
    let mut rows: Vec<Sample> = Vec::with_capacity(base.len());
    let mut logged: Vec<u64> = Vec::with_capacity(base.len());
    'base: for (i, &t) in base.iter().enumerate() {
        let e = ee.as_ref().map_or(Pose::IDENTITY, |tr| tr.poses[i]);
        let mut objs = Vec::with_capacity(objects.len());
        for o in &objects {
            // A static object (one sample, or a static TF path) holds for all time.
            let pose = if o.times.len() == 1 { Some(o.poses[0]) } else { o.at(t) };
            let Some(pose) = pose else { continue 'base };
            objs.push(pose);
        }
        let mut q = Vec::with_capacity(joint_names.len());
        for n in &joint_names {
            let Some(v) = joints[n].at(t) else { continue 'base };
            q.push(v);
        }
        rows.push((t, e, objs, q));
        logged.push(base_logged[i]);
    }
    if rows.is_empty() {
        return Err(FileError::new("the streams do not overlap in time: no sample has every stream")
            .hint("check `time` (header stamps or log times) and that the topics cover the same span"));
    }
    // Cut into demos: at gaps of the time base, or at the marker messages' log times.
    let mut parts: Vec<&[Sample]> = Vec::new();
    if let Some(marker) = &p.split_marker {
        let mut marks: Vec<u64> = messages.iter().filter(|m| &m.topic == marker).map(|m| m.log_time).collect();
        marks.sort_unstable();
        marks.dedup();
        if marks.is_empty() {
            return Err(FileError::new(format!("the marker topic `{marker}` has no messages"))
                .hint("each message on it starts a demo; drop `split_marker` to read the file as one demo"));
        }
        // Which marker's demo each sample falls in (0: before the first marker, dropped); samples come in stamp
        // order, so the demo numbers must not go back.
        let segment: Vec<usize> = logged.iter().map(|&l| marks.partition_point(|&m| m <= l)).collect();
        if let Some(i) = segment.windows(2).position(|w| w[1] < w[0]) {
            return Err(FileError::new(format!(
                "the samples' stamps and log times disagree about the order around the marker at log time {} ns",
                marks[segment[i + 1]]
            ))
            .hint("use `time: log` so the samples and the markers share one clock"));
        }
        for k in 1..=marks.len() {
            let (a, b) = (segment.partition_point(|&s| s < k), segment.partition_point(|&s| s <= k));
            parts.push(&rows[a..b]);
        }
    } else {
        let gap = p.split_gap_secs.map(|g| (g * 1e9).round() as i64);
        let mut start = 0;
        for i in 1..rows.len() {
            if gap.is_some_and(|g| rows[i].0 - rows[i - 1].0 > g) {
                parts.push(&rows[start..i]);
                start = i;
            }
        }
        parts.push(&rows[start..]);
    }
    let many = parts.len() > 1;
    let mut demos = Vec::new();
    for (k, part) in parts.into_iter().enumerate() {
        let name = if many { format!("{path}#{}", k + 1) } else { path.to_owned() };
        if part.len() < p.min_samples {
            return Err(FileError::new(format!(
                "demo `{name}` has {} samples, fewer than `min_samples` = {}",
                part.len(),
                p.min_samples
            )));
        }
        demos.push(demo(&name, part, p, orientation));
    }
    Ok((joint_names, demos))
}

fn check_pose(p: &Pose) -> Result<(), String> {
    if !p.position.iter().chain(&p.orientation).all(|v| v.is_finite()) {
        return Err("a pose holds a non-finite number".into());
    }
    let n = p.orientation.iter().map(|x| x * x).sum::<f64>().sqrt();
    if (n - 1.0).abs() > 1e-3 {
        return Err(format!("orientation quaternion has norm {n}, not 1"));
    }
    Ok(())
}

fn demo(name: &str, rows: &[Sample], p: &Params, orientation: Orientation) -> Demo {
    let t0 = rows[0].0;
    let dims = if p.end_effector.is_some() { p.dims } else { 0 };
    let mut ee = Rows::new(dims);
    let mut ee_o = Rows::new(orientation.width());
    let mut joints = Rows::new(rows[0].3.len());
    let n_obj = rows[0].2.len();
    let mut objects = vec![Rows::new(p.dims); n_obj];
    let mut object_orientations = vec![Rows::new(orientation.width()); n_obj];
    let orient = |q: &[f64; 4]| -> Vec<f64> {
        match orientation {
            Orientation::None => Vec::new(),
            // The rotation about z of a planar pose.
            Orientation::Angle => vec![(2.0 * (q[0] * q[3] + q[1] * q[2])).atan2(1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))],
            Orientation::Quaternion => q.to_vec(),
        }
    };
    let mut time_secs = Vec::with_capacity(rows.len());
    for (t, e, objs, q) in rows {
        time_secs.push((t - t0) as f64 / 1e9);
        ee.push(&e.position[..dims]);
        if orientation != Orientation::None {
            ee_o.push(&orient(&e.orientation));
        }
        joints.push(q);
        for (k, o) in objs.iter().enumerate() {
            objects[k].push(&o.position[..p.dims]);
            if orientation != Orientation::None {
                object_orientations[k].push(&orient(&o.orientation));
            }
        }
    }
    if orientation == Orientation::None {
        // As `load_demos` keeps them: no orientation lists at all.
        object_orientations = Vec::new();
    }
    Demo { name: name.to_owned(), time_secs, ee, ee_orientation: ee_o, joints, objects, object_orientations }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::robot_log::{Channel, Chunks, write};
    use crate::algo::ros::{Header, JointState, PoseStamped, TfMessage, TransformStamped};

    const MS: i64 = 1_000_000;

    fn pose_msgs(times_ms: &[i64], f: impl Fn(f64) -> Pose) -> Vec<(u64, Vec<u8>)> {
        times_ms
            .iter()
            .map(|&t| {
                let m = PoseStamped { header: Header { stamp: t * MS, frame_id: "world".into() }, pose: f(t as f64 / 1e3) };
                ((t * MS) as u64, ros::encode_pose_stamped(&m))
            })
            .collect()
    }

    fn at(x: f64, y: f64, z: f64) -> Pose {
        Pose { position: [x, y, z], orientation: [1.0, 0.0, 0.0, 0.0] }
    }

    fn params(yaml: serde_json::Value) -> Params {
        serde_json::from_value(yaml).unwrap()
    }

    fn load_one(bytes: Vec<u8>, p: &Params) -> Result<Demos, StageError> {
        load(&[FileInput::from_bytes("log.mcap", bytes)], p)
    }

    /// The end effector at 100 Hz, an object at 10 Hz and joints at irregular times, each linear in time.
    fn multi_rate() -> Vec<u8> {
        let ee: Vec<i64> = (0..=200).map(|i| i * 10).collect();
        let obj: Vec<i64> = (0..=20).map(|i| i * 100).collect();
        let joints: Vec<(u64, Vec<u8>)> = [0i64, 13, 41, 500, 777, 1200, 1999, 2000]
            .iter()
            .map(|&t| {
                let s = t as f64 / 1e3;
                let m = JointState {
                    header: Header { stamp: t * MS, frame_id: String::new() },
                    name: vec!["a".into(), "b".into()],
                    position: vec![2.0 * s, 1.0 - s],
                    velocity: vec![],
                    effort: vec![],
                };
                ((t * MS) as u64, ros::encode_joint_state(&m))
            })
            .collect();
        write(
            &[
                Channel { topic: "/ee".into(), kind: MessageType::PoseStamped, messages: pose_msgs(&ee, |s| at(s, 0.5 * s, 1.0)) },
                Channel { topic: "/box".into(), kind: MessageType::PoseStamped, messages: pose_msgs(&obj, |s| at(3.0 * s, 0.0, 0.0)) },
                Channel { topic: "/joint_states".into(), kind: MessageType::JointState, messages: joints },
            ],
            Chunks::Lz4,
            "test",
        )
        .unwrap()
    }

    #[test]
    fn streams_at_different_rates_land_on_the_end_effectors_times() {
        let p = params(serde_json::json!({
            "files": "*.mcap", "end_effector": { "topic": "/ee" }, "objects": { "box": { "topic": "/box" } },
            "joints": { "topic": "/joint_states" }
        }));
        let d = load_one(multi_rate(), &p).unwrap();
        assert_eq!((d.dims, d.joint_names.clone(), d.object_names.clone()), (3, vec!["a".into(), "b".into()], vec!["box".into()]));
        let demo = &d.demos[0];
        assert_eq!(demo.time_secs.len(), 201);
        for (i, t) in demo.time_secs.iter().enumerate() {
            assert_eq!(*t, (i * 10) as f64 / 1e3);
            assert_eq!(demo.ee.get(i).unwrap(), &[*t, 0.5 * t, 1.0]);
            // Interpolated: exact to rounding, since every stream is linear in time.
            assert!((demo.objects[0].get(i).unwrap()[0] - 3.0 * t).abs() < 1e-12);
            let q = demo.joints.get(i).unwrap();
            assert!((q[0] - 2.0 * t).abs() < 1e-12 && (q[1] - (1.0 - t)).abs() < 1e-12, "{t}: {q:?}");
        }
    }

    #[test]
    fn a_chain_of_three_frames_composes_and_inverts() {
        // world → base (static, 1 m up), base → arm (turning about z at 1 rad/s), arm → hand (0.5 m along x).
        let tf = |t: i64, parent: &str, child: &str, pose: Pose| TransformStamped {
            header: Header { stamp: t * MS, frame_id: parent.into() },
            child_frame_id: child.into(),
            transform: pose,
        };
        let stat = TfMessage { transforms: vec![tf(0, "world", "base", at(0.0, 0.0, 1.0))] };
        let moving: Vec<(u64, Vec<u8>)> = (0..=10)
            .map(|i| {
                let t = i * 100;
                let a = t as f64 / 1e3;
                let turn = Pose { position: [0.0; 3], orientation: [(a / 2.0).cos(), 0.0, 0.0, (a / 2.0).sin()] };
                let m = TfMessage { transforms: vec![tf(t, "base", "arm", turn), tf(t, "arm", "hand", at(0.5, 0.0, 0.0))] };
                ((t * MS) as u64, ros::encode_tf(&m))
            })
            .collect();
        let bytes = write(
            &[
                Channel { topic: "/tf_static".into(), kind: MessageType::TfMessage, messages: vec![(0, ros::encode_tf(&stat))] },
                Channel { topic: "/tf".into(), kind: MessageType::TfMessage, messages: moving },
            ],
            Chunks::Zstd,
            "test",
        )
        .unwrap();
        let p = params(serde_json::json!({ "files": "*.mcap", "end_effector": { "parent": "world", "child": "hand" }, "orientation": true }));
        let d = load_one(bytes.clone(), &p).unwrap();
        let demo = &d.demos[0];
        assert_eq!(demo.time_secs.len(), 11);
        for (i, t) in demo.time_secs.iter().enumerate() {
            let e = demo.ee.get(i).unwrap();
            assert!((e[0] - 0.5 * t.cos()).abs() < 1e-12 && (e[1] - 0.5 * t.sin()).abs() < 1e-12 && (e[2] - 1.0).abs() < 1e-12, "{t}: {e:?}");
            let q = demo.ee_orientation.get(i).unwrap();
            assert!((q[0] - (t / 2.0).cos()).abs() < 1e-12 && (q[3] - (t / 2.0).sin()).abs() < 1e-12);
        }
        // The other way up the tree: the world's origin seen from the hand.
        let p = params(serde_json::json!({ "files": "*.mcap", "end_effector": { "parent": "hand", "child": "world" } }));
        let d = load_one(bytes.clone(), &p).unwrap();
        assert!((d.demos[0].ee.get(0).unwrap()[0] + 0.5).abs() < 1e-12);
        // Frames with no path between them: named, with the frames there are.
        let p = params(serde_json::json!({ "files": "*.mcap", "end_effector": { "parent": "world", "child": "camera" } }));
        let e = load_one(bytes, &p).unwrap_err();
        assert_eq!(e.to_string(), "`log.mcap`: the TF tree has no path from `world` to `camera`");
        assert!(e.hint.as_deref().unwrap().contains("arm, base, hand, world"), "{:?}", e.hint);
    }

    #[test]
    fn a_gap_cuts_one_log_into_demos() {
        let times: Vec<i64> = (0..10).chain(50..60).map(|i| i * 100).collect();
        let bytes = write(
            &[Channel { topic: "/ee".into(), kind: MessageType::PoseStamped, messages: pose_msgs(&times, |s| at(s, 0.0, 0.0)) }],
            Chunks::Uncompressed,
            "test",
        )
        .unwrap();
        let p = params(serde_json::json!({ "files": "*.mcap", "end_effector": { "topic": "/ee" }, "split_gap_secs": 1.0 }));
        let d = load_one(bytes, &p).unwrap();
        assert_eq!(d.demos.len(), 2);
        assert_eq!((d.demos[0].name.as_str(), d.demos[1].name.as_str()), ("log.mcap#1", "log.mcap#2"));
        // Each demo's time starts at 0; positions keep the log's values.
        assert_eq!(d.demos[1].time_secs[0], 0.0);
        assert_eq!(d.demos[1].ee.get(0).unwrap()[0], 5.0);
    }

    #[test]
    fn log_time_or_header_stamp() {
        // Stamps 1 s behind the log times: the header (default) and the log give the same relative times here,
        // but an object whose stamps lag differs.
        let ee = pose_msgs(&[0, 100, 200], |s| at(s, 0.0, 0.0));
        let lagging: Vec<(u64, Vec<u8>)> = [0i64, 100, 200]
            .iter()
            .map(|&t| {
                let m = PoseStamped { header: Header { stamp: (t + 100) * MS, frame_id: "w".into() }, pose: at(t as f64, 0.0, 0.0) };
                ((t * MS) as u64, ros::encode_pose_stamped(&m))
            })
            .collect();
        let bytes = write(
            &[
                Channel { topic: "/ee".into(), kind: MessageType::PoseStamped, messages: ee },
                Channel { topic: "/o".into(), kind: MessageType::PoseStamped, messages: lagging },
            ],
            Chunks::Zstd,
            "test",
        )
        .unwrap();
        let mk = |time: &str| params(serde_json::json!({ "files": "*.mcap", "end_effector": { "topic": "/ee" }, "objects": { "o": { "topic": "/o" } }, "time": time }));
        let by_log = load_one(bytes.clone(), &mk("log")).unwrap();
        assert_eq!(by_log.demos[0].time_secs.len(), 3);
        // By stamp the object covers 100..300 ms, so only the base samples at 100 and 200 ms remain.
        let by_stamp = load_one(bytes, &mk("header")).unwrap();
        assert_eq!(by_stamp.demos[0].time_secs, vec![0.0, 0.1]);
        assert_eq!(by_stamp.demos[0].objects[0].get(0).unwrap()[0], 0.0);
    }

    /// A log with one channel of `encoding` (schema `schema`, or none) and the given messages.
    fn json_log(topic: &str, schema: Option<&str>, encoding: &str, messages: &[(u64, Vec<u8>)]) -> Vec<u8> {
        let mut w = mcap::Writer::new(std::io::Cursor::new(Vec::new())).unwrap();
        let s = schema.map_or(0, |name| w.add_schema(name, "jsonschema", b"{}").unwrap());
        let c = w.add_channel(s, topic, encoding, &BTreeMap::new()).unwrap();
        for (i, (t, data)) in messages.iter().enumerate() {
            let h = mcap::records::MessageHeader { channel_id: c, sequence: i as u32, log_time: *t, publish_time: *t };
            w.write_to_known_channel(&h, data).unwrap();
        }
        w.finish().unwrap();
        w.into_inner().into_inner()
    }

    #[test]
    fn json_channels_read_like_their_cdr_twins() {
        // The multi-rate log's end effector and joints, as JSON (ROS 2 field names; the joints with ROS 1 stamps and
        // no schema).
        let ee: Vec<(u64, Vec<u8>)> = (0..=200u64)
            .map(|i| {
                let t = i * 10;
                let s = t as f64 / 1e3;
                let m = serde_json::json!({
                    "header": { "stamp": { "sec": t / 1000, "nanosec": (t % 1000) * 1_000_000 }, "frame_id": "world" },
                    "pose": { "position": { "x": s, "y": 0.5 * s, "z": 1.0 }, "orientation": { "x": 0, "y": 0, "z": 0, "w": 1 } }
                });
                (t * 1_000_000, serde_json::to_vec(&m).unwrap())
            })
            .collect();
        let joints: Vec<(u64, Vec<u8>)> = [0u64, 13, 41, 500, 777, 1200, 1999, 2000]
            .iter()
            .map(|&t| {
                let s = t as f64 / 1e3;
                let m = serde_json::json!({
                    "header": { "stamp": { "secs": t / 1000, "nsecs": (t % 1000) * 1_000_000 } },
                    "name": ["a", "b"], "position": [2.0 * s, 1.0 - s]
                });
                (t * 1_000_000, serde_json::to_vec(&m).unwrap())
            })
            .collect();
        let mut w = mcap::Writer::new(std::io::Cursor::new(Vec::new())).unwrap();
        let s = w.add_schema("geometry_msgs/msg/PoseStamped", "jsonschema", b"{}").unwrap();
        let c_ee = w.add_channel(s, "/ee", "json", &BTreeMap::new()).unwrap();
        let c_j = w.add_channel(0, "/joint_states", "json", &BTreeMap::new()).unwrap();
        for (c, msgs) in [(c_ee, &ee), (c_j, &joints)] {
            for (i, (t, data)) in msgs.iter().enumerate() {
                let h = mcap::records::MessageHeader { channel_id: c, sequence: i as u32, log_time: *t, publish_time: *t };
                w.write_to_known_channel(&h, data).unwrap();
            }
        }
        w.finish().unwrap();
        let json = w.into_inner().into_inner();
        let p = params(serde_json::json!({ "files": "*.mcap", "end_effector": { "topic": "/ee" }, "joints": { "topic": "/joint_states" } }));
        let from_json = load_one(json, &p).unwrap();
        let from_cdr = load_one(multi_rate(), &p).unwrap();
        assert_eq!(from_json.demos[0].time_secs, from_cdr.demos[0].time_secs);
        assert_eq!(from_json.demos[0].ee, from_cdr.demos[0].ee);
        assert_eq!(from_json.demos[0].joints, from_cdr.demos[0].joints);
        // A moving TF edge in JSON, stamps as seconds.
        let tf: Vec<(u64, Vec<u8>)> = (0..3u64)
            .map(|i| {
                let m = serde_json::json!({ "transforms": [{ "header": { "stamp": i as f64 * 0.5, "frame_id": "world" }, "child_frame_id": "hand",
                    "transform": { "translation": { "x": i as f64, "y": 0, "z": 1 }, "rotation": { "x": 0, "y": 0, "z": 0, "w": 1 } } }] });
                (i * 500_000_000, serde_json::to_vec(&m).unwrap())
            })
            .collect();
        let p = params(serde_json::json!({ "files": "*.mcap", "end_effector": { "parent": "world", "child": "hand" } }));
        let d = load_one(json_log("/tf", Some("tf2_msgs/msg/TFMessage"), "json", &tf), &p).unwrap();
        assert_eq!(d.demos[0].time_secs, vec![0.0, 0.5, 1.0]);
        assert_eq!(d.demos[0].ee.get(2).unwrap(), &[2.0, 0.0, 1.0]);
    }

    #[test]
    fn a_marker_topic_cuts_one_log_into_demos() {
        // The end effector at 10 Hz for 3 s; markers at 0.5 s, 1.25 s and 2.0 s (a std_msgs/Empty-like topic, any
        // payload): three demos of 8, 7 and 10 samples; the samples before 0.5 s are dropped.
        let times: Vec<i64> = (0..30).map(|i| i * 100).collect();
        let mut w = mcap::Writer::new(std::io::Cursor::new(Vec::new())).unwrap();
        let s = w.add_schema("geometry_msgs/msg/PoseStamped", "ros2msg", b"").unwrap();
        let ee = w.add_channel(s, "/ee", "cdr", &BTreeMap::new()).unwrap();
        let mark = w.add_channel(0, "/demo_start", "cdr", &BTreeMap::new()).unwrap();
        let mut records: Vec<(u64, u16, Vec<u8>)> =
            pose_msgs(&times, |s| at(s, 0.0, 0.0)).into_iter().map(|(t, d)| (t, ee, d)).collect();
        records.extend([500u64, 1250, 2000].map(|ms| (ms * 1_000_000, mark, vec![0, 1, 0, 0])));
        records.sort_by_key(|r| r.0);
        for (i, (t, c, data)) in records.iter().enumerate() {
            let h = mcap::records::MessageHeader { channel_id: *c, sequence: i as u32, log_time: *t, publish_time: *t };
            w.write_to_known_channel(&h, data).unwrap();
        }
        w.finish().unwrap();
        let bytes = w.into_inner().into_inner();
        let p = params(serde_json::json!({ "files": "*.mcap", "end_effector": { "topic": "/ee" }, "split_marker": "/demo_start" }));
        let d = load_one(bytes.clone(), &p).unwrap();
        let sizes: Vec<usize> = d.demos.iter().map(|d| d.time_secs.len()).collect();
        assert_eq!(sizes, vec![8, 7, 10]);
        assert_eq!(d.demos[1].name, "log.mcap#2");
        assert_eq!(d.demos[1].ee.get(0).unwrap()[0], 1.3);
        assert_eq!(d.demos[1].time_secs[0], 0.0);
        // A marker topic that is not in the log lists the topics; an empty one says so.
        let p = params(serde_json::json!({ "files": "*.mcap", "end_effector": { "topic": "/ee" }, "split_marker": "/start" }));
        assert_eq!(load_one(bytes, &p).unwrap_err().to_string(), "`log.mcap`: no topic `/start` in the log; it has: /demo_start, /ee");
        // Both ways of cutting at once is a params error.
        let p = params(serde_json::json!({ "files": "*.mcap", "end_effector": { "topic": "/ee" }, "split_marker": "/m", "split_gap_secs": 1.0 }));
        assert_eq!(LoadMcap::validate(&p)[0].message, "`split_marker` and `split_gap_secs` both cut demos");
    }

    #[test]
    fn a_log_cut_short_names_the_record_where_it_ends() {
        let good = multi_rate();
        let e = load_one(good[..good.len() / 2].to_vec(), &params(serde_json::json!({ "files": "*.mcap", "end_effector": { "topic": "/ee" } })))
            .unwrap_err();
        assert!(e.to_string().contains("the chunk record at byte "), "{e}");
        assert!(e.to_string().contains("bytes long, but the file ends"), "{e}");
    }

    #[test]
    fn bad_logs_name_the_file_topic_and_field() {
        let p = params(serde_json::json!({ "files": "*.mcap", "end_effector": { "topic": "/ee" }, "objects": { "box": { "topic": "/box" } }, "joints": { "topic": "/joint_states" } }));
        let good = multi_rate();
        let e = load_one(b"\x89MCAP0\r\nnot really".to_vec(), &p).unwrap_err();
        assert!(e.to_string().starts_with("`log.mcap`: the file is damaged or cut short"), "{e}");
        let e = load_one(b"%PDF-1.4".to_vec(), &p).unwrap_err();
        assert_eq!(e.to_string(), "`log.mcap`: not an MCAP file: it does not start with the MCAP magic bytes");
        let e = load_one(good[..good.len() / 3].to_vec(), &p).unwrap_err();
        assert!(e.to_string().contains("damaged or cut short"), "{e}");
        let q = params(serde_json::json!({ "files": "*.mcap", "end_effector": { "topic": "/pose" } }));
        let e = load_one(good.clone(), &q).unwrap_err();
        assert_eq!(e.to_string(), "`log.mcap`: no topic `/pose` in the log; it has: /box, /ee, /joint_states");
        // A topic of the wrong type.
        let q = params(serde_json::json!({ "files": "*.mcap", "end_effector": { "topic": "/joint_states" } }));
        let e = load_one(good.clone(), &q).unwrap_err();
        assert_eq!(e.to_string(), "`log.mcap`: topic `/joint_states` carries `sensor_msgs/msg/JointState`, not `geometry_msgs/msg/PoseStamped`");
        // A message shorter than its schema.
        let short = {
            let mut m = ros::encode_pose_stamped(&PoseStamped { header: Header { stamp: 0, frame_id: "w".into() }, pose: at(0.0, 0.0, 0.0) });
            m.truncate(40);
            write(&[Channel { topic: "/ee".into(), kind: MessageType::PoseStamped, messages: vec![(5, m)] }], Chunks::Zstd, "t").unwrap()
        };
        let q = params(serde_json::json!({ "files": "*.mcap", "end_effector": { "topic": "/ee" } }));
        let e = load_one(short, &q).unwrap_err();
        // The record offset: the chunk comes after the 8 magic bytes and the header record (opcode and length,
        // then the profile and library strings, each a u32 length and its bytes).
        let chunk_at = 8 + 9 + (4 + "ros2".len()) + (4 + "t".len());
        assert_eq!(
            e.to_string(),
            format!("`log.mcap`: topic `/ee`, message at log time 5 ns (in the chunk at byte {chunk_at}): field `pose.position.z` at byte 36: the message ends (after 40 bytes) before the field")
        );
        // A JSON message without the fields of its type, and an encoding lfd does not read.
        let e = load_one(json_log("/ee", Some("geometry_msgs/msg/PoseStamped"), "json", &[(0, b"{}".to_vec())]), &q).unwrap_err();
        assert!(e.to_string().ends_with(": field `header`: is missing"), "{e}");
        let e = load_one(json_log("/ee", Some("geometry_msgs/msg/PoseStamped"), "protobuf", &[(0, b"{}".to_vec())]), &q).unwrap_err();
        assert_eq!(e.to_string(), "`log.mcap`: topic `/ee` is encoded as `protobuf`; lfd reads ROS 2 CDR and JSON messages");
        // A joint asked for that the messages do not name.
        let q = params(serde_json::json!({ "files": "*.mcap", "joints": { "topic": "/joint_states", "names": ["a", "elbow"] } }));
        let e = load_one(good, &q).unwrap_err();
        assert_eq!(e.to_string(), "`log.mcap`: topic `/joint_states` names no joint `elbow`");
        assert_eq!(e.hint.as_deref(), Some("its joints are: a, b"));
    }
}
