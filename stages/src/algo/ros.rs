//! ROS 2 messages in CDR (the encoding MCAP's `cdr` channels carry): the few message types robot logs use for
//! demonstrations, encoded and decoded by hand so that a message shorter than its schema names the field where it
//! ran out. Classic CDR as ROS 2 writes it: a 4-byte encapsulation header (`00 01` little-endian, `00 00` options),
//! then each primitive aligned to its own size counted from the end of the header; a string is a `u32` length
//! including its NUL, the bytes and the NUL; a sequence is a `u32` count and its elements. Pure.

/// `builtin_interfaces/msg/Time` as nanoseconds since the epoch.
pub type Nanos = i64;

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    pub stamp: Nanos,
    pub frame_id: String,
}

/// `geometry_msgs/msg/Pose` (or a `Transform`): position x y z and orientation as a unit quaternion w x y z.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

impl Pose {
    pub const IDENTITY: Self = Self { position: [0.0; 3], orientation: [1.0, 0.0, 0.0, 0.0] };

    pub fn isometry(&self) -> nalgebra::Isometry3<f64> {
        let [w, x, y, z] = self.orientation;
        nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(self.position[0], self.position[1], self.position[2]),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)),
        )
    }

    pub fn from_isometry(i: &nalgebra::Isometry3<f64>) -> Self {
        let q = i.rotation.quaternion();
        Self { position: [i.translation.x, i.translation.y, i.translation.z], orientation: [q.w, q.i, q.j, q.k] }
    }
}

/// `sensor_msgs/msg/JointState` (velocities and efforts are carried but lfd reads positions).
#[derive(Clone, Debug, PartialEq)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

/// `geometry_msgs/msg/TransformStamped`: the pose of `child_frame_id` in `header.frame_id`.
#[derive(Clone, Debug, PartialEq)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Pose,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Clone, Debug, PartialEq)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

/// `trajectory_msgs/msg/JointTrajectory` with its points' positions and times from start (ns).
#[derive(Clone, Debug, PartialEq)]
pub struct JointTrajectory {
    pub header: Header,
    pub joint_names: Vec<String>,
    pub points: Vec<(Vec<f64>, Nanos)>,
}

/// A message that does not decode: the field where it failed and why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("field `{field}` at byte {offset}: {what}")]
pub struct CdrError {
    pub field: String,
    pub offset: usize,
    pub what: String,
}

/// The ROS 2 message types lfd reads and writes, with their `ros2msg` schema text.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MessageType {
    JointState,
    PoseStamped,
    TfMessage,
    JointTrajectory,
}

const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const SEP: &str = "================================================================================\n";

impl MessageType {
    pub const ALL: [Self; 4] = [Self::JointState, Self::PoseStamped, Self::TfMessage, Self::JointTrajectory];

    /// The schema name as MCAP files from ROS 2 write it.
    pub fn name(self) -> &'static str {
        match self {
            Self::JointState => "sensor_msgs/msg/JointState",
            Self::PoseStamped => "geometry_msgs/msg/PoseStamped",
            Self::TfMessage => "tf2_msgs/msg/TFMessage",
            Self::JointTrajectory => "trajectory_msgs/msg/JointTrajectory",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        // ROS 1 style names (no `/msg/`) are the same types.
        Self::ALL.into_iter().find(|t| t.name() == name || t.name().replace("/msg/", "/") == name)
    }

    /// The `ros2msg` schema: the type's definition, then each type it uses after a separator line.
    pub fn schema(self) -> String {
        let parts: Vec<String> = match self {
            Self::JointState => vec![
                "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n".into(),
                HEADER.into(),
                TIME.into(),
            ],
            Self::PoseStamped => vec![
                "std_msgs/Header header\ngeometry_msgs/Pose pose\n".into(),
                HEADER.into(),
                TIME.into(),
                "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n".into(),
                "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n".into(),
                "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n".into(),
            ],
            Self::TfMessage => vec![
                "geometry_msgs/TransformStamped[] transforms\n".into(),
                "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n".into(),
                HEADER.into(),
                TIME.into(),
                "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n".into(),
                "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n".into(),
                "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n".into(),
            ],
            Self::JointTrajectory => vec![
                "std_msgs/Header header\nstring[] joint_names\ntrajectory_msgs/JointTrajectoryPoint[] points\n".into(),
                HEADER.into(),
                TIME.into(),
                "MSG: trajectory_msgs/JointTrajectoryPoint\nfloat64[] positions\nfloat64[] velocities\nfloat64[] accelerations\nfloat64[] effort\nbuiltin_interfaces/Duration time_from_start\n".into(),
                "MSG: builtin_interfaces/Duration\nint32 sec\nuint32 nanosec\n".into(),
            ],
        };
        parts.join(SEP)
    }
}

/// Writes CDR, little-endian.
struct Writer {
    buf: Vec<u8>,
}

impl Writer {
    fn new() -> Self {
        Self { buf: vec![0x00, 0x01, 0x00, 0x00] }
    }
    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn string(&mut self, s: &str) {
        self.u32(u32::try_from(s.len() + 1).unwrap_or(u32::MAX));
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    fn count(&mut self, n: usize) {
        self.u32(u32::try_from(n).unwrap_or(u32::MAX));
    }
    fn f64s(&mut self, v: &[f64]) {
        self.count(v.len());
        for x in v {
            self.f64(*x);
        }
    }
    fn time(&mut self, t: Nanos) {
        let sec = t.div_euclid(1_000_000_000);
        self.i32(i32::try_from(sec).unwrap_or(if sec < 0 { i32::MIN } else { i32::MAX }));
        self.u32(t.rem_euclid(1_000_000_000) as u32);
    }
    fn header(&mut self, h: &Header) {
        self.time(h.stamp);
        self.string(&h.frame_id);
    }
    fn pose(&mut self, p: &Pose) {
        for v in p.position {
            self.f64(v);
        }
        let [w, x, y, z] = p.orientation;
        for v in [x, y, z, w] {
            self.f64(v);
        }
    }
}

/// Reads CDR, naming the field being read when the bytes run out or make no sense.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
    big_endian: bool,
}

impl<'a> Reader<'a> {
    fn new(bytes: &'a [u8]) -> Result<Self, CdrError> {
        let fail = |what: &str| CdrError { field: "(encapsulation)".into(), offset: 0, what: what.into() };
        if bytes.len() < 4 {
            return Err(fail("shorter than the 4-byte encapsulation header"));
        }
        let big_endian = match (bytes[0], bytes[1]) {
            (0x00, 0x01) => false,
            (0x00, 0x00) => true,
            _ => {
                return Err(fail(&format!(
                    "encapsulation {:02x} {:02x} is not plain CDR (only 00 00 and 00 01 are read; XCDR2 is not)",
                    bytes[0], bytes[1]
                )));
            }
        };
        Ok(Self { bytes, at: 4, big_endian })
    }
    fn fail(&self, field: &str, what: impl Into<String>) -> CdrError {
        CdrError { field: field.into(), offset: self.at, what: what.into() }
    }
    fn take<const N: usize>(&mut self, field: &str) -> Result<[u8; N], CdrError> {
        while !(self.at - 4).is_multiple_of(N) {
            self.at += 1;
        }
        let Some(b) = self.bytes.get(self.at..self.at + N) else {
            let at = self.at.min(self.bytes.len());
            return Err(CdrError {
                field: field.into(),
                offset: at,
                what: format!("the message ends (after {} bytes) before the field", self.bytes.len()),
            });
        };
        self.at += N;
        let mut out = [0; N];
        out.copy_from_slice(b);
        if self.big_endian {
            out.reverse();
        }
        Ok(out)
    }
    fn u32(&mut self, field: &str) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.take::<4>(field)?))
    }
    fn i32(&mut self, field: &str) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.take::<4>(field)?))
    }
    fn f64(&mut self, field: &str) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(self.take::<8>(field)?))
    }
    /// A sequence length, checked against the bytes left (each element needs at least `min_size` bytes).
    fn count(&mut self, field: &str, min_size: usize) -> Result<usize, CdrError> {
        let n = self.u32(field)? as usize;
        let left = self.bytes.len() - self.at;
        if n.saturating_mul(min_size) > left {
            return Err(self.fail(field, format!("a count of {n} does not fit the {left} bytes left")));
        }
        Ok(n)
    }
    fn string(&mut self, field: &str) -> Result<String, CdrError> {
        let n = self.count(field, 1)?;
        if n == 0 {
            return Ok(String::new());
        }
        let b = &self.bytes[self.at..self.at + n];
        self.at += n;
        let text = b.strip_suffix(&[0]).unwrap_or(b);
        String::from_utf8(text.to_vec()).map_err(|_| self.fail(field, "is not UTF-8"))
    }
    fn strings(&mut self, field: &str) -> Result<Vec<String>, CdrError> {
        let n = self.count(field, 4)?;
        (0..n).map(|i| self.string(&format!("{field}[{i}]"))).collect()
    }
    fn f64s(&mut self, field: &str) -> Result<Vec<f64>, CdrError> {
        let n = self.count(field, 8)?;
        (0..n).map(|i| self.f64(&format!("{field}[{i}]"))).collect()
    }
    fn time(&mut self, field: &str) -> Result<Nanos, CdrError> {
        let sec = self.i32(&format!("{field}.sec"))?;
        let nanosec = self.u32(&format!("{field}.nanosec"))?;
        if nanosec >= 1_000_000_000 {
            return Err(self.fail(&format!("{field}.nanosec"), format!("{nanosec} is not below 10⁹")));
        }
        Ok(i64::from(sec) * 1_000_000_000 + i64::from(nanosec))
    }
    fn header(&mut self, field: &str) -> Result<Header, CdrError> {
        Ok(Header {
            stamp: self.time(&format!("{field}.stamp"))?,
            frame_id: self.string(&format!("{field}.frame_id"))?,
        })
    }
    fn pose(&mut self, field: &str, names: [&str; 2]) -> Result<Pose, CdrError> {
        let mut position = [0.0; 3];
        for (v, c) in position.iter_mut().zip(["x", "y", "z"]) {
            *v = self.f64(&format!("{field}.{}.{c}", names[0]))?;
        }
        let mut q = [0.0; 4];
        for (v, c) in q.iter_mut().zip(["x", "y", "z", "w"]) {
            *v = self.f64(&format!("{field}.{}.{c}", names[1]))?;
        }
        Ok(Pose { position, orientation: [q[3], q[0], q[1], q[2]] })
    }
}

pub fn encode_joint_state(m: &JointState) -> Vec<u8> {
    let mut w = Writer::new();
    w.header(&m.header);
    w.count(m.name.len());
    for n in &m.name {
        w.string(n);
    }
    w.f64s(&m.position);
    w.f64s(&m.velocity);
    w.f64s(&m.effort);
    w.buf
}

pub fn decode_joint_state(b: &[u8]) -> Result<JointState, CdrError> {
    let mut r = Reader::new(b)?;
    Ok(JointState {
        header: r.header("header")?,
        name: r.strings("name")?,
        position: r.f64s("position")?,
        velocity: r.f64s("velocity")?,
        effort: r.f64s("effort")?,
    })
}

pub fn encode_pose_stamped(m: &PoseStamped) -> Vec<u8> {
    let mut w = Writer::new();
    w.header(&m.header);
    w.pose(&m.pose);
    w.buf
}

pub fn decode_pose_stamped(b: &[u8]) -> Result<PoseStamped, CdrError> {
    let mut r = Reader::new(b)?;
    Ok(PoseStamped { header: r.header("header")?, pose: r.pose("pose", ["position", "orientation"])? })
}

pub fn encode_tf(m: &TfMessage) -> Vec<u8> {
    let mut w = Writer::new();
    w.count(m.transforms.len());
    for t in &m.transforms {
        w.header(&t.header);
        w.string(&t.child_frame_id);
        w.pose(&t.transform);
    }
    w.buf
}

pub fn decode_tf(b: &[u8]) -> Result<TfMessage, CdrError> {
    let mut r = Reader::new(b)?;
    let n = r.count("transforms", 8 + 4 + 4 + 56)?;
    let mut transforms = Vec::with_capacity(n);
    for i in 0..n {
        let f = format!("transforms[{i}]");
        transforms.push(TransformStamped {
            header: r.header(&format!("{f}.header"))?,
            child_frame_id: r.string(&format!("{f}.child_frame_id"))?,
            transform: r.pose(&format!("{f}.transform"), ["translation", "rotation"])?,
        });
    }
    Ok(TfMessage { transforms })
}

pub fn encode_joint_trajectory(m: &JointTrajectory) -> Vec<u8> {
    let mut w = Writer::new();
    w.header(&m.header);
    w.count(m.joint_names.len());
    for n in &m.joint_names {
        w.string(n);
    }
    w.count(m.points.len());
    for (positions, t) in &m.points {
        w.f64s(positions);
        for _ in 0..3 {
            w.count(0);
        }
        w.time(*t);
    }
    w.buf
}

pub fn decode_joint_trajectory(b: &[u8]) -> Result<JointTrajectory, CdrError> {
    let mut r = Reader::new(b)?;
    let header = r.header("header")?;
    let joint_names = r.strings("joint_names")?;
    let n = r.count("points", 4 * 4 + 8)?;
    let mut points = Vec::with_capacity(n);
    for i in 0..n {
        let f = format!("points[{i}]");
        let positions = r.f64s(&format!("{f}.positions"))?;
        for part in ["velocities", "accelerations", "effort"] {
            r.f64s(&format!("{f}.{part}"))?;
        }
        points.push((positions, r.time(&format!("{f}.time_from_start"))?));
    }
    Ok(JointTrajectory { header, joint_names, points })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(stamp: Nanos) -> Header {
        Header { stamp, frame_id: "base_link".into() }
    }

    #[test]
    fn a_pose_stamped_has_the_layout_ros_2_writes() {
        // Hand-laid: the 4-byte encapsulation, then (offsets from the payload's start) sec at 0, nanosec at 4,
        // frame_id's length at 8 and "map\0" at 12, so the 7 doubles start at 16, already aligned to 8.
        let m = PoseStamped {
            header: Header { stamp: 1_500_000_000, frame_id: "map".into() },
            pose: Pose { position: [1.0, 2.0, 3.0], orientation: [1.0, 0.0, 0.0, 0.0] },
        };
        let b = encode_pose_stamped(&m);
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(&b[4..8], &1i32.to_le_bytes());
        assert_eq!(&b[8..12], &500_000_000u32.to_le_bytes());
        assert_eq!(&b[12..16], &4u32.to_le_bytes());
        assert_eq!(&b[16..20], b"map\0");
        assert_eq!(&b[20..28], &1.0f64.to_le_bytes());
        assert_eq!(&b[68..76], &1.0f64.to_le_bytes(), "w comes last");
        assert_eq!(b.len(), 76);
        assert_eq!(decode_pose_stamped(&b).unwrap(), m);
        // With "base_link\0" (10 bytes) the doubles are padded from payload offset 22 to 24.
        let padded = encode_pose_stamped(&PoseStamped { header: header(0), pose: Pose::IDENTITY });
        assert_eq!(padded.len(), 4 + 24 + 56);
    }

    #[test]
    fn every_type_round_trips_bit_for_bit() {
        let js = JointState {
            header: header(-3),
            name: vec!["HeadYaw".into(), "LShoulderPitch".into()],
            position: vec![0.1, -f64::MIN_POSITIVE],
            velocity: vec![],
            effort: vec![1.5],
        };
        assert_eq!(decode_joint_state(&encode_joint_state(&js)).unwrap(), js);
        let tf = TfMessage {
            transforms: vec![
                TransformStamped {
                    header: header(7),
                    child_frame_id: "a".into(),
                    transform: Pose { position: [0.1, 0.2, 0.3], orientation: [0.5, 0.5, 0.5, 0.5] },
                };
                3
            ],
        };
        assert_eq!(decode_tf(&encode_tf(&tf)).unwrap(), tf);
        let jt = JointTrajectory {
            header: header(0),
            joint_names: vec!["x".into()],
            points: vec![(vec![0.25], 10_000_000), (vec![0.5], 2_000_000_000)],
        };
        assert_eq!(decode_joint_trajectory(&encode_joint_trajectory(&jt)).unwrap(), jt);
    }

    #[test]
    fn a_short_message_names_the_field_it_lacks() {
        let b = encode_pose_stamped(&PoseStamped { header: header(0), pose: Pose::IDENTITY });
        let e = decode_pose_stamped(&b[..b.len() - 8]).unwrap_err();
        assert_eq!(e.field, "pose.orientation.w");
        let js = encode_joint_state(&JointState {
            header: header(0),
            name: vec!["a".into()],
            position: vec![1.0],
            velocity: vec![],
            effort: vec![],
        });
        // Cut inside `position`'s one double: its count already says it cannot fit.
        let e = decode_joint_state(&js[..48]).unwrap_err();
        assert_eq!(e.field, "position", "{e}");
        let e = decode_joint_state(&[0x00, 0x03, 0, 0]).unwrap_err();
        assert!(e.what.contains("not plain CDR"), "{e}");
        // A count larger than the message cannot allocate a huge vector.
        let mut huge = encode_joint_state(&JointState {
            header: header(0),
            name: vec![],
            position: vec![],
            velocity: vec![],
            effort: vec![],
        });
        let at = huge.len() - 16;
        huge[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode_joint_state(&huge).unwrap_err().what.contains("does not fit"));
    }

    #[test]
    fn schemas_name_their_dependencies() {
        assert!(MessageType::TfMessage.schema().contains("MSG: geometry_msgs/Transform\n"));
        assert_eq!(MessageType::from_name("sensor_msgs/JointState"), Some(MessageType::JointState));
        assert_eq!(MessageType::from_name("nav_msgs/msg/Odometry"), None);
    }
}
