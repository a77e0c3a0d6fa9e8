//! The robot's own text logs, as the report's recorders kept them: one file of servo angles and one file of
//! end-effector poses per demonstration. The report gives no layout, so lfd defines one (see
//! `docs/robot-text-logs.md`): whitespace-separated columns, `#` starts a comment line, and the first other line
//! is a header naming the columns; the first column is `t` (seconds).
//!
//! - servo file: `t` then one column per joint, named as the robot's joints (radians);
//! - pose file: `t x y z roll pitch yaw` (metres and radians; the orientation is `Rz(yaw)·Ry(pitch)·Rx(roll)`).
//!
//! Pure: text in, numbers or text out.

/// A parsed log: the header's names after `t`, the times and one row of values per time.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    pub names: Vec<String>,
    pub time_secs: Vec<f64>,
    pub rows: Vec<Vec<f64>>,
}

/// Why a log does not parse: the line (1-based, 0 for the file as a whole) and what is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("line {line}: {what}")]
pub struct TextError {
    pub line: usize,
    pub what: String,
}

/// The pose file's header.
pub const POSE_COLUMNS: [&str; 7] = ["t", "x", "y", "z", "roll", "pitch", "yaw"];

/// Parses a log; times must increase.
pub fn parse(text: &str) -> Result<Table, TextError> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let Some((h, header)) = lines.next() else {
        return Err(TextError { line: 0, what: "no header line (`t` and the column names)".into() });
    };
    let names: Vec<String> = header.split_whitespace().map(str::to_owned).collect();
    if names.first().map(String::as_str) != Some("t") {
        return Err(TextError { line: h + 1, what: format!("the header must start with `t`, not `{}`", names[0]) });
    }
    let mut seen = std::collections::BTreeSet::new();
    if let Some(dup) = names.iter().find(|n| !seen.insert(n.as_str())) {
        return Err(TextError { line: h + 1, what: format!("column `{dup}` appears twice in the header") });
    }
    let mut t = Table { names: names[1..].to_vec(), time_secs: Vec::new(), rows: Vec::new() };
    for (i, line) in lines {
        let n = i + 1;
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() != names.len() {
            return Err(TextError {
                line: n,
                what: format!("{} values, but the header names {} columns", fields.len(), names.len()),
            });
        }
        let mut values = Vec::with_capacity(fields.len());
        for (f, name) in fields.iter().zip(&names) {
            let v: f64 = f
                .parse()
                .map_err(|_| TextError { line: n, what: format!("column `{name}`: `{f}` is not a number") })?;
            if !v.is_finite() {
                return Err(TextError { line: n, what: format!("column `{name}`: `{f}` is not finite") });
            }
            values.push(v);
        }
        if let Some(&prev) = t.time_secs.last()
            && !(values[0] > prev)
        {
            return Err(TextError { line: n, what: format!("time {} does not increase (previous {prev})", values[0]) });
        }
        t.time_secs.push(values[0]);
        t.rows.push(values[1..].to_vec());
    }
    Ok(t)
}

/// A servo log: the header, then one line per time, every number in Rust's shortest round-trip form, so that
/// parsing gives back the same bits.
pub fn write(names: &[String], time_secs: &[f64], rows: &[Vec<f64>], comment: &str) -> String {
    let mut out = String::new();
    for l in comment.lines() {
        out.push_str("# ");
        out.push_str(l);
        out.push('\n');
    }
    out.push('t');
    for n in names {
        out.push(' ');
        out.push_str(n);
    }
    out.push('\n');
    for (t, row) in time_secs.iter().zip(rows) {
        out.push_str(&t.to_string());
        for v in row {
            out.push(' ');
            out.push_str(&v.to_string());
        }
        out.push('\n');
    }
    out
}

/// A pose log line's orientation as a unit quaternion w x y z.
pub fn quaternion(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let q = nalgebra::UnitQuaternion::from_euler_angles(roll, pitch, yaw);
    let q = q.quaternion();
    [q.w, q.i, q.j, q.k]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_round_trips_bit_for_bit() {
        let names = vec!["HeadYaw".to_owned(), "LShoulderPitch".to_owned()];
        let times = vec![0.0, 0.1 + 0.2, 1.0 / 3.0];
        let rows = vec![vec![0.1, -1e-300], vec![std::f64::consts::PI, 2.0], vec![-0.0, 1.5]];
        let text = write(&names, &times, &rows, "servo log\nradians");
        assert!(text.starts_with("# servo log\n# radians\nt HeadYaw LShoulderPitch\n"));
        let t = parse(&text).unwrap();
        assert_eq!((t.names, t.time_secs), (names, times));
        for (a, b) in t.rows.iter().flatten().zip(rows.iter().flatten()) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
    }

    #[test]
    fn whitespace_and_comments_are_free_and_errors_name_the_line() {
        let t = parse("# recorded on the Nao\n\nt   a\tb\n0  1 2\n  0.5 3   4\n").unwrap();
        assert_eq!(t.rows, vec![vec![1.0, 2.0], vec![3.0, 4.0]]);
        assert_eq!(parse("t a\n0 1\n0.1 x\n").unwrap_err().to_string(), "line 3: column `a`: `x` is not a number");
        assert_eq!(parse("t a\n0 1 2\n").unwrap_err().to_string(), "line 2: 3 values, but the header names 2 columns");
        assert_eq!(parse("t a\n0 1\n0 2\n").unwrap_err().to_string(), "line 3: time 0 does not increase (previous 0)");
        assert_eq!(parse("t a\n0 NaN\n").unwrap_err().to_string(), "line 2: column `a`: `NaN` is not finite");
        assert_eq!(parse("time a\n").unwrap_err().to_string(), "line 1: the header must start with `t`, not `time`");
        assert_eq!(parse("t a a\n").unwrap_err().to_string(), "line 1: column `a` appears twice in the header");
        assert_eq!(parse("# only\n").unwrap_err().line, 0);
    }

    #[test]
    fn yaw_alone_turns_about_z() {
        let q = quaternion(0.0, 0.0, 1.0);
        assert!((q[0] - 0.5f64.cos()).abs() < 1e-15 && (q[3] - 0.5f64.sin()).abs() < 1e-15);
        // Roll then pitch then yaw (extrinsic x, y, z): Rz·Ry·Rx.
        let (r, p, y) = (0.3, -0.2, 0.9);
        let [w, i, j, k] = quaternion(r, p, y);
        let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, i, j, k));
        let want = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), y)
            * nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::y_axis(), p)
            * nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), r);
        assert!(q.angle_to(&want) < 1e-12);
    }
}
