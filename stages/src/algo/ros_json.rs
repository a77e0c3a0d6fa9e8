//! ROS messages encoded as JSON (MCAP channels with `message_encoding: json`, as rosbridge, Foxglove bridges and
//! many custom recorders write them), decoded into the same types as the CDR ones in [`super::ros`]. Pure.
//!
//! The mapping is the message definition's own field names, nested as in the `.msg` files:
//!
//! | type | fields read |
//! |---|---|
//! | `std_msgs/Header` | `stamp`, `frame_id` (absent: empty) |
//! | `builtin_interfaces/Time` | `{ "sec", "nanosec" }` (ROS 2), `{ "secs", "nsecs" }` (ROS 1, rosbridge) or a number of seconds |
//! | `sensor_msgs/JointState` | `header`, `name` (strings), `position` (numbers, one per name); `velocity` and `effort` if present |
//! | `geometry_msgs/PoseStamped` | `header`, `pose.position.{x,y,z}`, `pose.orientation.{x,y,z,w}` |
//! | `tf2_msgs/TFMessage` | `transforms[]`, each `header`, `child_frame_id`, `transform.translation.{x,y,z}`, `transform.rotation.{x,y,z,w}` |
//!
//! Other fields are ignored. A field that is missing or of the wrong JSON type is an error naming it, with its path
//! (`transforms[2].transform.rotation.w`).

use super::ros::{Header, JointState, Nanos, Pose, PoseStamped, TfMessage, TransformStamped};
use serde_json::Value;

/// A JSON message that does not decode: the field and why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("field `{field}`: {what}")]
pub struct JsonError {
    pub field: String,
    pub what: String,
}

fn fail(field: &str, what: impl Into<String>) -> JsonError {
    JsonError { field: field.into(), what: what.into() }
}

fn parse(bytes: &[u8]) -> Result<Value, JsonError> {
    serde_json::from_slice(bytes).map_err(|e| fail("(message)", format!("is not JSON: {e}")))
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() { key.to_owned() } else { format!("{path}.{key}") }
}

fn get<'a>(v: &'a Value, path: &str, key: &str) -> Result<&'a Value, JsonError> {
    let here = if path.is_empty() { "(message)" } else { path };
    let obj = v.as_object().ok_or_else(|| fail(here, format!("is {}, not an object", kind(v))))?;
    obj.get(key).ok_or_else(|| fail(&join(path, key), "is missing"))
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

fn number(v: &Value, path: &str) -> Result<f64, JsonError> {
    v.as_f64().ok_or_else(|| fail(path, format!("is {}, not a number", kind(v))))
}

fn f64_at(v: &Value, path: &str, key: &str) -> Result<f64, JsonError> {
    number(get(v, path, key)?, &join(path, key))
}

fn array<'a>(v: &'a Value, path: &str) -> Result<&'a Vec<Value>, JsonError> {
    v.as_array().ok_or_else(|| fail(path, format!("is {}, not an array", kind(v))))
}

fn numbers(v: &Value, path: &str) -> Result<Vec<f64>, JsonError> {
    array(v, path)?.iter().enumerate().map(|(i, x)| number(x, &format!("{path}[{i}]"))).collect()
}

fn optional_numbers(v: &Value, path: &str, key: &str) -> Result<Vec<f64>, JsonError> {
    match v.get(key) {
        None | Some(Value::Null) => Ok(Vec::new()),
        Some(x) => numbers(x, &join(path, key)),
    }
}

fn string(v: &Value, path: &str) -> Result<String, JsonError> {
    v.as_str().map(str::to_owned).ok_or_else(|| fail(path, format!("is {}, not a string", kind(v))))
}

fn integer(v: &Value, path: &str) -> Result<i64, JsonError> {
    v.as_i64().ok_or_else(|| fail(path, format!("is {}, not an integer", kind(v))))
}

/// A time: `{sec, nanosec}`, `{secs, nsecs}` or seconds as a number.
fn time(v: &Value, path: &str) -> Result<Nanos, JsonError> {
    if let Some(s) = v.as_f64().filter(|_| v.is_number()) {
        if !(s.abs() < 9.2e9) {
            return Err(fail(path, format!("{s} s is out of range")));
        }
        return Ok((s * 1e9).round() as Nanos);
    }
    let (sec_key, nsec_key) = if v.get("secs").is_some() { ("secs", "nsecs") } else { ("sec", "nanosec") };
    let sec = integer(get(v, path, sec_key)?, &join(path, sec_key))?;
    let nsec = integer(get(v, path, nsec_key)?, &join(path, nsec_key))?;
    if !(0..1_000_000_000).contains(&nsec) {
        return Err(fail(&join(path, nsec_key), format!("{nsec} is not in 0..10⁹")));
    }
    sec.checked_mul(1_000_000_000)
        .and_then(|s| s.checked_add(nsec))
        .ok_or_else(|| fail(&join(path, sec_key), format!("{sec} s is out of range")))
}

fn header(v: &Value, path: &str) -> Result<Header, JsonError> {
    let h = get(v, path, "header")?;
    let path = join(path, "header");
    let stamp = time(get(h, &path, "stamp")?, &join(&path, "stamp"))?;
    let frame_id = match h.get("frame_id") {
        None | Some(Value::Null) => String::new(),
        Some(f) => string(f, &join(&path, "frame_id"))?,
    };
    Ok(Header { stamp, frame_id })
}

fn pose(v: &Value, path: &str, names: [&str; 2]) -> Result<Pose, JsonError> {
    let p = get(v, path, names[0])?;
    let pp = join(path, names[0]);
    let position = [f64_at(p, &pp, "x")?, f64_at(p, &pp, "y")?, f64_at(p, &pp, "z")?];
    let o = get(v, path, names[1])?;
    let op = join(path, names[1]);
    let orientation = [f64_at(o, &op, "w")?, f64_at(o, &op, "x")?, f64_at(o, &op, "y")?, f64_at(o, &op, "z")?];
    Ok(Pose { position, orientation })
}

pub fn decode_joint_state(bytes: &[u8]) -> Result<JointState, JsonError> {
    let v = parse(bytes)?;
    let name = array(get(&v, "", "name")?, "name")?
        .iter()
        .enumerate()
        .map(|(i, n)| string(n, &format!("name[{i}]")))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(JointState {
        header: header(&v, "")?,
        name,
        position: numbers(get(&v, "", "position")?, "position")?,
        velocity: optional_numbers(&v, "", "velocity")?,
        effort: optional_numbers(&v, "", "effort")?,
    })
}

pub fn decode_pose_stamped(bytes: &[u8]) -> Result<PoseStamped, JsonError> {
    let v = parse(bytes)?;
    Ok(PoseStamped { header: header(&v, "")?, pose: pose(get(&v, "", "pose")?, "pose", ["position", "orientation"])? })
}

pub fn decode_tf(bytes: &[u8]) -> Result<TfMessage, JsonError> {
    let v = parse(bytes)?;
    let list = array(get(&v, "", "transforms")?, "transforms")?;
    let mut transforms = Vec::with_capacity(list.len());
    for (i, t) in list.iter().enumerate() {
        let path = format!("transforms[{i}]");
        transforms.push(TransformStamped {
            header: header(t, &path)?,
            child_frame_id: string(get(t, &path, "child_frame_id")?, &join(&path, "child_frame_id"))?,
            transform: pose(get(t, &path, "transform")?, &join(&path, "transform"), ["translation", "rotation"])?,
        });
    }
    Ok(TfMessage { transforms })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn bytes(v: &Value) -> Vec<u8> {
        serde_json::to_vec(v).unwrap()
    }

    #[test]
    fn the_three_types_decode_with_ros2_and_ros1_stamps() {
        let js = json!({
            "header": { "stamp": { "sec": 3, "nanosec": 250_000_000 }, "frame_id": "base" },
            "name": ["a", "b"], "position": [0.5, -1], "velocity": [], "extra": "ignored"
        });
        let m = decode_joint_state(&bytes(&js)).unwrap();
        assert_eq!(m.header, Header { stamp: 3_250_000_000, frame_id: "base".into() });
        assert_eq!(
            (m.name, m.position, m.velocity, m.effort),
            (vec!["a".into(), "b".into()], vec![0.5, -1.0], vec![], vec![])
        );
        let ps = json!({
            "header": { "stamp": { "secs": 1, "nsecs": 5 } },
            "pose": { "position": { "x": 1, "y": 2, "z": 3.5 }, "orientation": { "x": 0, "y": 0, "z": 0.6, "w": 0.8 } }
        });
        let m = decode_pose_stamped(&bytes(&ps)).unwrap();
        assert_eq!(m.header, Header { stamp: 1_000_000_005, frame_id: String::new() });
        assert_eq!(m.pose, Pose { position: [1.0, 2.0, 3.5], orientation: [0.8, 0.0, 0.0, 0.6] });
        let tf = json!({ "transforms": [{
            "header": { "stamp": 0.5, "frame_id": "world" }, "child_frame_id": "hand",
            "transform": { "translation": { "x": 0, "y": 0, "z": 1 }, "rotation": { "x": 0, "y": 0, "z": 0, "w": 1 } }
        }]});
        let m = decode_tf(&bytes(&tf)).unwrap();
        assert_eq!(m.transforms[0].header.stamp, 500_000_000);
        assert_eq!(m.transforms[0].child_frame_id, "hand");
        assert_eq!(m.transforms[0].transform, Pose { position: [0.0, 0.0, 1.0], orientation: [1.0, 0.0, 0.0, 0.0] });
    }

    #[test]
    fn errors_name_the_field_by_its_path() {
        let e = decode_pose_stamped(b"{\"header\": ").unwrap_err();
        assert_eq!(e.field, "(message)");
        let ps =
            json!({ "header": { "stamp": { "sec": 1, "nanosec": 0 } }, "pose": { "position": { "x": 1, "y": 2 } } });
        assert_eq!(decode_pose_stamped(&bytes(&ps)).unwrap_err().to_string(), "field `pose.position.z`: is missing");
        let ps = json!({ "header": { "stamp": { "sec": 1, "nanosec": 2_000_000_000u64 } } });
        assert_eq!(
            decode_pose_stamped(&bytes(&ps)).unwrap_err().to_string(),
            "field `header.stamp.nanosec`: 2000000000 is not in 0..10⁹"
        );
        let js = json!({ "header": { "stamp": 0 }, "name": ["a"], "position": ["0.5"] });
        assert_eq!(
            decode_joint_state(&bytes(&js)).unwrap_err().to_string(),
            "field `position[0]`: is a string, not a number"
        );
        let tf = json!({ "transforms": [{ "header": { "stamp": 0 }, "child_frame_id": "c",
            "transform": { "translation": { "x": 0, "y": 0, "z": 0 }, "rotation": { "x": 0, "y": 0, "z": 0, "w": null } } }] });
        assert_eq!(
            decode_tf(&bytes(&tf)).unwrap_err().to_string(),
            "field `transforms[0].transform.rotation.w`: is null, not a number"
        );
        assert_eq!(decode_tf(b"[1, 2]").unwrap_err().to_string(), "field `(message)`: is an array, not an object");
    }
}
