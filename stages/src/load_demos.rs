//! `load_demos`: reads demonstrations from CSV files (one per demo) into a `Demos` artifact. Parses only the bytes it is given.
//!
//! Column convention (header row, any column order, names are case-sensitive):
//! - `t`: time in seconds, strictly increasing;
//! - `x`, `y` and optionally `z`: end-effector position (2-D or 3-D);
//! - optionally `theta` (2-D, radians) or `qw`, `qx`, `qy`, `qz` (3-D unit quaternion): end-effector orientation;
//! - `j.NAME`: joint angle of joint `NAME` in radians;
//! - `OBJ.x`, `OBJ.y` (, `OBJ.z`) and optionally `OBJ.theta` / `OBJ.qw …`: position (and orientation) of object `OBJ` over time.
//!
//! Every file of a set must have the same columns.
//!
//! ```yaml
//! demos:
//!   kind: load_demos
//!   params:
//!     files: data/mouse-3/*.csv
//! ```

use crate::typed::TypedStage;
use crate::types::{Demo, Demos, Orientation, Rows};
use pipeline::{FileInput, ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Read as _;

pub struct LoadDemos;

/// Params of `load_demos`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Glob of CSV files relative to the experiment file, e.g. `data/mouse-3/*.csv`, or a list of globs; files load
    /// in sorted path order, glob by glob, each file once.
    pub files: Globs,
    /// Globs of files to leave out of those `files` matches, e.g. `[data/demo_3.csv]` to hold one demo out
    /// (default none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub exclude: Vec<String>,
    /// Fewest samples a demo may have (default 2).
    #[serde(default = "default_min_samples")]
    pub min_samples: usize,
    /// Columns of the files under other names, as `lfd name: file name`, e.g. `{ t: stamp, x: pos_x, "file.x": obj_x }`
    /// (default none).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub columns: BTreeMap<String, String>,
    /// File columns to leave out (not even parsed), e.g. `[battery, note]` (default none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ignore: Vec<String>,
    /// Samples per second, for files without a `t` column: sample i is at i / `rate_hz` seconds (default none: the
    /// files have a `t` column).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
    /// What a sample whose time repeats the previous sample's does: `error` (default), `first` (keep the earlier
    /// sample, drop this one) or `last` (this one replaces the earlier). A time that goes back is always an error.
    #[serde(default, skip_serializing_if = "RepeatedTimes::is_default")]
    pub repeated_times: RepeatedTimes,
}

/// One glob or a list of them.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(untagged)]
pub enum Globs {
    One(String),
    Many(Vec<String>),
}

impl<'de> Deserialize<'de> for Globs {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        const FORMS: &str = "`files` is a glob (`data/*.csv`) or a list of globs (`[data/a/*.csv, data/b.csv]`)";
        match serde_json::Value::deserialize(d)? {
            serde_json::Value::String(s) => Ok(Self::One(s)),
            v @ serde_json::Value::Array(_) => {
                serde_json::from_value(v).map(Self::Many).map_err(|e| D::Error::custom(format!("{e}; {FORMS}")))
            }
            v => Err(D::Error::custom(format!("got {v}; {FORMS}"))),
        }
    }
}

impl Globs {
    pub fn list(&self) -> Vec<String> {
        match self {
            Self::One(s) => vec![s.clone()],
            Self::Many(v) => v.clone(),
        }
    }
}

/// The rule for samples with a repeated time stamp.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RepeatedTimes {
    #[default]
    Error,
    First,
    Last,
}

impl RepeatedTimes {
    #[allow(clippy::trivially_copy_pass_by_ref)] // `skip_serializing_if` passes a reference.
    fn is_default(&self) -> bool {
        *self == Self::Error
    }
}

fn default_min_samples() -> usize {
    2
}

impl TypedStage for LoadDemos {
    type Params = Params;
    const KIND: &'static str = "load_demos";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Reads demonstrations from CSV files, one file per demo";
    const INPUTS: &'static [Port] = &[];
    const OUTPUTS: &'static [Port] = &[Port::new::<Demos>("demos", "the demonstrations")];

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut errors = Vec::new();
        let globs = p.files.list();
        if globs.is_empty() || globs.iter().any(|g| g.trim().is_empty()) {
            errors.push(ParamError::new(&["files"], "`files` is empty").with_hint("give a glob such as `data/*.csv`"));
        }
        if globs.iter().chain(&p.exclude).any(|g| g.starts_with('!')) {
            errors.push(
                ParamError::new(&["files"], "globs here do not start with `!`")
                    .with_hint("list files to leave out under `exclude`"),
            );
        }
        if p.exclude.iter().any(|g| g.trim().is_empty()) {
            errors.push(ParamError::new(&["exclude"], "`exclude` lists non-empty globs"));
        }
        for (ours, theirs) in &p.columns {
            if ours.trim().is_empty() || theirs.trim().is_empty() {
                errors.push(ParamError::new(&["columns"], "`columns` maps non-empty names: `lfd name: file name`"));
            }
            if p.ignore.contains(theirs) {
                errors.push(ParamError::new(
                    &["columns", ours],
                    format!("column `{theirs}` is both mapped (to `{ours}`) and in `ignore`"),
                ));
            }
        }
        if p.ignore.iter().any(|c| c.trim().is_empty()) {
            errors.push(ParamError::new(&["ignore"], "`ignore` lists non-empty column names"));
        }
        if let Some(r) = p.rate_hz
            && !(r.is_finite() && r > 0.0)
        {
            errors.push(ParamError::new(&["rate_hz"], format!("`rate_hz` must be > 0, got {r}")));
        }
        if p.min_samples < 2 {
            errors.push(ParamError::new(
                &["min_samples"],
                format!("`min_samples` must be at least 2, got {}", p.min_samples),
            ));
        }
        errors
    }

    fn files(p: &Params) -> Vec<String> {
        p.files.list().into_iter().chain(p.exclude.iter().map(|g| format!("!{g}"))).collect()
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let demos = load_with(ctx.files, p)?;
        ctx.output("demos", &demos)
    }
}

/// Parses every file with the default column convention and checks they share one layout.
pub fn load(files: &[FileInput], min_samples: usize) -> Result<Demos, StageError> {
    let p = Params {
        files: Globs::One(String::new()),
        exclude: Vec::new(),
        rate_hz: None,
        min_samples,
        columns: BTreeMap::new(),
        ignore: Vec::new(),
        repeated_times: RepeatedTimes::Error,
    };
    load_with(files, &p)
}

/// Parses every file (columns renamed and ignored as `p` says) and checks they share one layout.
pub fn load_with(files: &[FileInput], p: &Params) -> Result<Demos, StageError> {
    let mut out: Option<(Layout, String, Demos)> = None;
    for file in files {
        let (layout, demo) = parse_file(file, p)?;
        match &mut out {
            None => {
                let demos = Demos {
                    dims: layout.dims,
                    joint_names: layout.joints.iter().map(|(n, _)| n.clone()).collect(),
                    object_names: layout.objects.iter().map(|o| o.name.clone()).collect(),
                    orientation: layout.orientation,
                    demos: vec![demo],
                };
                out = Some((layout, file.path.clone(), demos));
            }
            Some((first, first_path, demos)) => {
                if !first.same_columns(&layout) {
                    return Err(StageError::invalid(format!(
                        "`{}` has columns [{}] but `{first_path}` has [{}]",
                        file.path,
                        layout.describe(),
                        first.describe()
                    ))
                    .with_hint("every demo of a set must have the same columns"));
                }
                demos.demos.push(demo);
            }
        }
    }
    out.map(|(_, _, d)| d).ok_or_else(|| StageError::invalid("no demonstration files were given"))
}

/// Where each quantity sits in a file's columns.
#[derive(Debug)]
struct Layout {
    /// The `t` column, or `None` when times come from `rate_hz`.
    time: Option<usize>,
    dims: usize,
    ee: Vec<usize>,
    orientation: Orientation,
    ee_orientation: Vec<usize>,
    joints: Vec<(String, usize)>,
    objects: Vec<ObjectColumns>,
}

#[derive(Debug)]
struct ObjectColumns {
    name: String,
    position: Vec<usize>,
    orientation: Vec<usize>,
}

impl Layout {
    fn same_columns(&self, other: &Layout) -> bool {
        self.dims == other.dims
            && self.orientation == other.orientation
            && self.joints.iter().map(|j| &j.0).eq(other.joints.iter().map(|j| &j.0))
            && self.objects.iter().map(|o| &o.name).eq(other.objects.iter().map(|o| &o.name))
    }

    fn describe(&self) -> String {
        let mut parts = vec![format!("{}-D end effector", self.dims)];
        if self.orientation != Orientation::None {
            parts.push(format!("{:?} orientation", self.orientation).to_lowercase());
        }
        parts.extend(self.joints.iter().map(|(n, _)| format!("j.{n}")));
        parts.extend(self.objects.iter().map(|o| format!("object {}", o.name)));
        parts.join(", ")
    }
}

const AXES: [&str; 3] = ["x", "y", "z"];
const QUAT: [&str; 4] = ["qw", "qx", "qy", "qz"];

fn layout(path: &str, headers: &[String], rate_hz: Option<f64>) -> Result<Layout, StageError> {
    let find = |name: &str| headers.iter().position(|h| h == name);
    let convention = "columns are `t`, `x`, `y` [, `z`], optional `theta` or `qw qx qy qz`, `j.JOINT`, and `OBJ.x`, `OBJ.y` [, `OBJ.z`] with optional `OBJ.theta` or `OBJ.qw OBJ.qx OBJ.qy OBJ.qz`";
    let missing =
        |name: &str| StageError::invalid(format!("`{path}` line 1: missing column `{name}`")).with_hint(convention);
    let time = match (find("t"), rate_hz) {
        (Some(_), Some(_)) => {
            return Err(StageError::invalid(format!("`{path}` line 1: the file has a `t` column and `rate_hz` is set"))
                .with_hint("drop `rate_hz` to use the file's times, or leave the column out with `ignore: [t]`"));
        }
        (Some(t), None) => Some(t),
        (None, Some(_)) => None,
        (None, None) => {
            return Err(missing("t").with_hint(format!(
                "{convention}; for samples at a fixed rate without a time column set `rate_hz`"
            )));
        }
    };
    // A joint-space recording (servo angles only: `t` and `j.JOINT` columns, no `x`, `y`) has no end effector.
    let joint_only = find("x").is_none() && find("y").is_none() && headers.iter().any(|h| h.starts_with("j."));
    let mut ee = Vec::new();
    if !joint_only {
        ee.push(find("x").ok_or_else(|| missing("x"))?);
        ee.push(find("y").ok_or_else(|| missing("y"))?);
        if let Some(z) = find("z") {
            ee.push(z);
        }
    }
    let dims = ee.len();
    let (orientation, ee_orientation) = orientation_columns(path, headers, "", dims)?;
    let mut used: Vec<usize> =
        time.into_iter().chain(ee.iter().copied()).chain(ee_orientation.iter().copied()).collect();
    let mut joints = Vec::new();
    let mut objects: Vec<ObjectColumns> = Vec::new();
    for (i, h) in headers.iter().enumerate() {
        if used.contains(&i) || h.is_empty() {
            continue;
        }
        if let Some(name) = h.strip_prefix("j.") {
            if name.is_empty() {
                return Err(
                    StageError::invalid(format!("`{path}` line 1: column `j.` has no joint name")).with_hint(convention)
                );
            }
            joints.push((name.to_owned(), i));
            used.push(i);
            continue;
        }
        let Some((obj, field)) = h.rsplit_once('.') else {
            return Err(StageError::invalid(format!("`{path}` line 1: unknown column `{h}`")).with_hint(convention));
        };
        if obj.is_empty() || !(AXES.contains(&field) || QUAT.contains(&field) || field == "theta") {
            return Err(StageError::invalid(format!("`{path}` line 1: unknown column `{h}`")).with_hint(convention));
        }
        if objects.iter().any(|o| o.name == obj) {
            continue;
        }
        if dims == 0 {
            return Err(StageError::invalid(format!(
                "`{path}` line 1: object column `{h}` in a file without end-effector columns"
            ))
            .with_hint("add the end effector's `x`, `y` [, `z`] columns, or drop the object columns"));
        }
        let mut position = Vec::new();
        for axis in &AXES[..dims] {
            let col = format!("{obj}.{axis}");
            position.push(find(&col).ok_or_else(|| missing(&col))?);
        }
        if dims == 2 && find(&format!("{obj}.z")).is_some() {
            return Err(StageError::invalid(format!(
                "`{path}` line 1: object `{obj}` has a `z` column but the end effector is 2-D"
            ))
            .with_hint(format!("add a `z` column or remove `{obj}.z`")));
        }
        let prefix = format!("{obj}.");
        let (_, o_cols) = orientation_columns(path, headers, &prefix, dims)?;
        used.extend(position.iter().copied().chain(o_cols.iter().copied()));
        objects.push(ObjectColumns { name: obj.to_owned(), position, orientation: o_cols });
    }
    let object_orientation = objects.first().map_or(Orientation::None, |o| match o.orientation.len() {
        1 => Orientation::Angle,
        4 => Orientation::Quaternion,
        _ => Orientation::None,
    });
    if let Some(o) = objects.iter().find(|o| o.orientation.len() != object_orientation.width()) {
        return Err(StageError::invalid(format!(
            "`{path}` line 1: object `{}` and object `{}` differ in orientation columns",
            o.name, objects[0].name
        ))
        .with_hint("give every object the same orientation columns, or none"));
    }
    let orientation = if orientation == Orientation::None { object_orientation } else { orientation };
    if object_orientation != Orientation::None && object_orientation != orientation {
        return Err(StageError::invalid(format!(
            "`{path}` line 1: objects and end effector use different orientation columns"
        )));
    }
    Ok(Layout { time, dims, ee, orientation, ee_orientation, joints, objects })
}

fn orientation_columns(
    path: &str,
    headers: &[String],
    prefix: &str,
    dims: usize,
) -> Result<(Orientation, Vec<usize>), StageError> {
    let find = |name: &str| headers.iter().position(|h| h == &format!("{prefix}{name}"));
    let theta = find("theta");
    let quat: Vec<Option<usize>> = QUAT.iter().map(|q| find(q)).collect();
    let any_quat = quat.iter().any(Option::is_some);
    match (theta, any_quat) {
        (Some(_), true) => Err(StageError::invalid(format!(
            "`{path}` line 1: `{prefix}theta` and quaternion columns cannot both be given"
        ))),
        (Some(t), false) if dims == 2 => Ok((Orientation::Angle, vec![t])),
        (Some(_), false) => Err(StageError::invalid(format!("`{path}` line 1: `{prefix}theta` is for 2-D data"))
            .with_hint("3-D orientation is a quaternion `qw qx qy qz`")),
        (None, true) if dims == 3 => {
            let cols: Option<Vec<usize>> = quat.into_iter().collect();
            cols.map(|c| (Orientation::Quaternion, c)).ok_or_else(|| {
                StageError::invalid(format!(
                    "`{path}` line 1: quaternion needs all of `{prefix}qw`, `{prefix}qx`, `{prefix}qy`, `{prefix}qz`"
                ))
            })
        }
        (None, true) => {
            Err(StageError::invalid(format!("`{path}` line 1: quaternion columns `{prefix}q*` are for 3-D data"))
                .with_hint("2-D orientation is one angle `theta`"))
        }
        (None, false) => Ok((Orientation::None, Vec::new())),
    }
}

fn parse_file(file: &FileInput, p: &Params) -> Result<(Layout, Demo), StageError> {
    let min_samples = p.min_samples;
    let path = file.path.as_str();
    let empty = || {
        StageError::invalid(format!("`{path}` is empty"))
            .with_hint("a demo file needs a header row and at least two samples")
    };
    // Read in pieces: a log larger than memory is never held whole, only its numbers (8 bytes each).
    let mut reader =
        csv::ReaderBuilder::new().has_headers(true).flexible(false).trim(csv::Trim::All).from_reader(file.open()?);
    let mut headers: Vec<String> = reader
        .headers()
        .map_err(|e| match e.kind() {
            csv::ErrorKind::Io(_) => StageError::io(format!("`{path}`: {e}")),
            _ => StageError::invalid(format!("`{path}` line 1: cannot read the header: {e}")),
        })?
        .iter()
        .map(str::to_owned)
        .collect();
    if headers.iter().all(String::is_empty) {
        return Err(empty());
    }
    // Ignored columns are left out before anything else; mapped ones take lfd's names.
    let keep: Vec<bool> = headers.iter().map(|h| !p.ignore.contains(h)).collect();
    for (ours, theirs) in &p.columns {
        match headers.iter().position(|h| h == theirs) {
            Some(i) => headers[i].clone_from(ours),
            None => {
                return Err(StageError::invalid(format!(
                    "`{path}` line 1: column `{theirs}` (mapped to `{ours}` by `columns`) is missing"
                ))
                .with_hint(format!("the file's columns are: {}", headers.join(", "))));
            }
        }
    }
    let headers: Vec<String> =
        headers.into_iter().zip(&keep).map(|(h, k)| if *k { h } else { String::new() }).collect();
    if let Some(dup) = headers.iter().enumerate().find(|(i, h)| !h.is_empty() && headers[..*i].contains(h)) {
        return Err(StageError::invalid(format!("`{path}` line 1: column `{}` appears twice", dup.1)));
    }
    let layout = layout(path, &headers, p.rate_hz)?;
    let mut demo = Demo {
        name: path.to_owned(),
        time_secs: Vec::new(),
        ee: Rows::new(layout.dims),
        ee_orientation: Rows::new(layout.ee_orientation.len()),
        joints: Rows::new(layout.joints.len()),
        objects: layout.objects.iter().map(|o| Rows::new(o.position.len())).collect(),
        // Objects without orientation columns keep no lists (the end effector may still have one).
        object_orientations: if layout.objects.iter().any(|o| !o.orientation.is_empty()) {
            layout.objects.iter().map(|o| Rows::new(o.orientation.len())).collect()
        } else {
            Vec::new()
        },
    };
    let mut row = Vec::with_capacity(headers.len());
    let mut pick = Vec::with_capacity(headers.len());
    let mut record = csv::StringRecord::new();
    loop {
        match reader.read_record(&mut record) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => return Err(csv_error(file, &e)),
        }
        // The line is worked out only for a message (it takes a second pass over the file).
        let byte = record.position().map_or(0, csv::Position::byte);
        let line = || line_of(file, byte);
        row.clear();
        for ((value, name), kept) in record.iter().zip(&headers).zip(&keep) {
            if !kept {
                row.push(0.0); // Never read: ignored columns are in no layout.
                continue;
            }
            let v: f64 = value.parse().map_err(|_| {
                StageError::invalid(format!("`{path}` line {}, column `{name}`: `{value}` is not a number", line()))
            })?;
            if !v.is_finite() {
                return Err(StageError::invalid(format!(
                    "`{path}` line {}, column `{name}`: `{value}` is not finite",
                    line()
                ))
                .with_hint("remove or interpolate the sample; demos must not contain NaN or infinity"));
            }
            row.push(v);
        }
        let t = match layout.time {
            Some(i) => row[i],
            None => demo.time_secs.len() as f64 / p.rate_hz.unwrap_or(1.0),
        };
        if let Some(&prev) = demo.time_secs.last()
            && !(t > prev)
        {
            match p.repeated_times {
                RepeatedTimes::First if t == prev => continue,
                RepeatedTimes::Last if t == prev => demo.drop_last(),
                _ => {
                    return Err(StageError::invalid(format!(
                        "`{path}` line {}, column `t`: time {t} does not increase (previous {prev})",
                        line()
                    ))
                    .with_hint(if t == prev {
                        "samples must be in time order; for logs with repeated stamps set `repeated_times: first` or `last`"
                    } else {
                        "samples must be in time order"
                    }));
                }
            }
        }
        demo.time_secs.push(t);
        demo.ee.push(take(&mut pick, &row, layout.ee.iter().copied()));
        if !layout.ee_orientation.is_empty() {
            let q = take(&mut pick, &row, layout.ee_orientation.iter().copied());
            check_quaternion(path, &line, "", q)?;
            demo.ee_orientation.push(q);
        }
        demo.joints.push(take(&mut pick, &row, layout.joints.iter().map(|(_, c)| *c)));
        for (k, o) in layout.objects.iter().enumerate() {
            demo.objects[k].push(take(&mut pick, &row, o.position.iter().copied()));
            if !o.orientation.is_empty() {
                let q = take(&mut pick, &row, o.orientation.iter().copied());
                check_quaternion(path, &line, &format!("{}.", o.name), q)?;
                demo.object_orientations[k].push(q);
            }
        }
    }
    if demo.is_empty() && headers.len() <= 1 && headers.iter().all(String::is_empty) {
        return Err(empty());
    }
    if demo.len() < min_samples {
        return Err(StageError::invalid(format!(
            "`{path}` has {} samples, fewer than `min_samples` = {min_samples}",
            demo.len()
        )));
    }
    Ok((layout, demo))
}

/// The values of `row` at `cols`, in a reused buffer.
fn take<'a>(buf: &'a mut Vec<f64>, row: &[f64], cols: impl Iterator<Item = usize>) -> &'a [f64] {
    buf.clear();
    buf.extend(cols.map(|c| row[c]));
    buf
}

fn check_quaternion(path: &str, line: &dyn Fn() -> u64, prefix: &str, q: &[f64]) -> Result<(), StageError> {
    if q.len() == 4 {
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > 1e-3 {
            return Err(StageError::invalid(format!(
                "`{path}` line {}: quaternion `{prefix}qw..{prefix}qz` has norm {norm:.6}, not 1",
                line()
            )));
        }
    }
    Ok(())
}

/// The 1-based line of the record that starts at byte `byte`, counting `\n` (so CRLF files, Python's
/// `csv.writer` default, count like LF files). With CRLF the reader may place a record at the `\n` that ends the
/// line before it, so line breaks right at `byte` count too. A second pass over the file, for messages only.
fn line_of(file: &FileInput, byte: u64) -> u64 {
    let Ok(reader) = file.open() else { return 0 };
    let mut newlines = 0u64;
    for (at, b) in std::io::BufReader::new(reader).bytes().enumerate() {
        let Ok(b) = b else { break };
        if at as u64 >= byte && !matches!(b, b'\r' | b'\n') {
            break;
        }
        newlines += u64::from(b == b'\n');
    }
    newlines + 1
}

fn csv_error(file: &FileInput, e: &csv::Error) -> StageError {
    let path = &file.path;
    match e.kind() {
        csv::ErrorKind::UnequalLengths { pos, expected_len, len } => {
            let line = line_of(file, pos.as_ref().map_or(0, csv::Position::byte));
            StageError::invalid(format!("`{path}` line {line}: row has {len} fields, the header has {expected_len}"))
                .with_hint("every row needs one value per column")
        }
        csv::ErrorKind::Io(_) => StageError::io(format!("`{path}`: {e}")),
        _ => StageError::invalid(format!("`{path}`: {e}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(path: &str, text: &str) -> FileInput {
        FileInput::from_bytes(path, text.as_bytes())
    }

    fn err(text: &str) -> String {
        load(&[file("d.csv", text)], 2).unwrap_err().message
    }

    #[test]
    fn reads_positions_joints_and_objects() {
        let d = load(&[file("a.csv", "t,x,y,j.elbow,file.x,file.y\n0,1,2,0.5,3,4\n0.1,1.5,2.5,0.6,3,4\n")], 2).unwrap();
        assert_eq!(d.dims, 2);
        assert_eq!(d.joint_names, vec!["elbow"]);
        assert_eq!(d.object_names, vec!["file"]);
        assert_eq!(d.demos[0].ee[1], vec![1.5, 2.5]);
        assert_eq!(d.demos[0].objects[0][0], vec![3.0, 4.0]);
        assert_eq!(d.demos[0].joints[1], vec![0.6]);
    }

    #[test]
    fn reads_3d_with_quaternions() {
        let d = load(
            &[file(
                "a.csv",
                "t,x,y,z,cup.x,cup.y,cup.z,cup.qw,cup.qx,cup.qy,cup.qz\n0,0,0,0,1,1,1,1,0,0,0\n1,0,0,1,1,1,1,0,1,0,0\n",
            )],
            2,
        )
        .unwrap();
        assert_eq!((d.dims, d.orientation), (3, Orientation::Quaternion));
        assert_eq!(d.demos[0].object_orientations[0][1], vec![0.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn end_effector_orientation_without_object_orientation() {
        let d = load(&[file("a.csv", "t,x,y,theta,file.x,file.y\n0,0,0,0.1,1,1\n1,1,0,0.2,1,1\n")], 2).unwrap();
        assert_eq!(d.orientation, Orientation::Angle);
        assert_eq!(d.demos[0].ee_orientation[1], vec![0.2]);
        assert!(d.demos[0].object_orientations.is_empty());
        let p = crate::task_constraints::Params {
            objects: None,
            include_start: true,
            object_pose: crate::task_constraints::ObjectPose::Initial,
            include_world: false,
        };
        let c = crate::task_constraints::constraints(&d, &p).unwrap();
        assert_eq!(c.frames[1].demos[0][1], vec![0.0, -1.0]);
    }

    fn with(text: &str, extra: &serde_json::Value) -> Result<Demos, StageError> {
        let mut params = serde_json::json!({ "files": "d.csv" });
        params.as_object_mut().unwrap().extend(extra.as_object().unwrap().clone());
        let p: Params = serde_json::from_value(params).unwrap();
        load_with(&[file("d.csv", text)], &p)
    }

    #[test]
    fn time_may_come_from_a_sample_rate() {
        let d = with("x,y\n0,0\n1,1\n2,2\n", &serde_json::json!({ "rate_hz": 4.0 })).unwrap();
        assert_eq!(d.demos[0].time_secs, [0.0, 0.25, 0.5]);
        let e = with("t,x,y\n0,0,0\n1,1,1\n", &serde_json::json!({ "rate_hz": 4.0 })).unwrap_err();
        assert!(e.message.contains("has a `t` column and `rate_hz` is set"), "{}", e.message);
        let e = with("x,y\n0,0\n1,1\n", &serde_json::json!({})).unwrap_err();
        assert!(e.hint.unwrap().contains("set `rate_hz`"));
        let bad: Params = serde_json::from_value(serde_json::json!({ "files": "d.csv", "rate_hz": 0.0 })).unwrap();
        assert_eq!(LoadDemos::validate(&bad)[0].path, ["rate_hz"]);
    }

    #[test]
    fn columns_are_mapped_and_ignored_by_name() {
        let text = "stamp,pos_x,pos_y,battery,note\n0,1,2,0.9,ok\n0.1,1.5,2.5,0.8,fine\n";
        let d = with(text, &serde_json::json!({ "columns": { "t": "stamp", "x": "pos_x", "y": "pos_y" }, "ignore": ["battery", "note"] }))
            .unwrap();
        assert_eq!(d.demos[0].time_secs, [0.0, 0.1]);
        assert_eq!(&d.demos[0].ee[1], &[1.5, 2.5]);
        let e = with(text, &serde_json::json!({ "columns": { "t": "time" } })).unwrap_err().message;
        assert_eq!(e, "`d.csv` line 1: column `time` (mapped to `t` by `columns`) is missing");
        // Without `ignore`, an unknown column is still an error.
        let e =
            with(text, &serde_json::json!({ "columns": { "t": "stamp", "x": "pos_x", "y": "pos_y" } })).unwrap_err();
        assert!(e.message.contains("unknown column `battery`"), "{}", e.message);
    }

    #[test]
    fn repeated_time_stamps_follow_the_declared_rule() {
        let text = "t,x,y\n0,1,1\n0.1,2,2\n0.1,3,3\n0.2,4,4\n";
        assert!(
            err(text).contains("for logs with repeated stamps set `repeated_times: first` or `last`") || {
                let e = load(&[file("d.csv", text)], 2).unwrap_err();
                e.hint.unwrap_or_default().contains("repeated_times")
            }
        );
        let first = with(text, &serde_json::json!({ "repeated_times": "first" })).unwrap();
        assert_eq!(first.demos[0].ee.iter().map(|p| p[0]).collect::<Vec<_>>(), [1.0, 2.0, 4.0]);
        let last = with(text, &serde_json::json!({ "repeated_times": "last" })).unwrap();
        assert_eq!(last.demos[0].ee.iter().map(|p| p[0]).collect::<Vec<_>>(), [1.0, 3.0, 4.0]);
        assert_eq!(last.demos[0].time_secs, [0.0, 0.1, 0.2]);
        // Going back in time is an error under every rule.
        let back = "t,x,y\n0,1,1\n0.2,2,2\n0.1,3,3\n";
        assert!(with(back, &serde_json::json!({ "repeated_times": "last" })).is_err());
    }

    #[test]
    fn crlf_files_count_lines_like_lf_files() {
        assert_eq!(err("t,x,y\r\n0,1,2\r\n1,abc,2\r\n"), "`d.csv` line 3, column `x`: `abc` is not a number");
        assert_eq!(err("t,x,y\r\n0,1,2\r\n1,2\r\n"), "`d.csv` line 3: row has 2 fields, the header has 3");
        assert_eq!(
            err("t,x,y\r\n\r\n0,1,2\r\n0,1,2\r\n"),
            "`d.csv` line 4, column `t`: time 0 does not increase (previous 0)"
        );
    }

    #[test]
    fn ragged_row_names_file_and_line() {
        assert_eq!(err("t,x,y\n0,1,2\n1,2\n"), "`d.csv` line 3: row has 2 fields, the header has 3");
    }

    #[test]
    fn non_numeric_and_non_finite_values_name_line_and_column() {
        assert_eq!(err("t,x,y\n0,1,2\n1,abc,2\n"), "`d.csv` line 3, column `x`: `abc` is not a number");
        assert_eq!(err("t,x,y\n0,1,2\n1,NaN,2\n"), "`d.csv` line 3, column `x`: `NaN` is not finite");
        assert_eq!(err("t,x,y\n0,1,2\n1,inf,2\n"), "`d.csv` line 3, column `x`: `inf` is not finite");
    }

    #[test]
    fn missing_and_unknown_columns() {
        assert_eq!(err("t,x\n0,1\n1,2\n"), "`d.csv` line 1: missing column `y`");
        assert_eq!(err("x,y\n0,1\n1,2\n"), "`d.csv` line 1: missing column `t`");
        assert_eq!(err("t,x,y,speed\n0,1,2,3\n1,2,3,4\n"), "`d.csv` line 1: unknown column `speed`");
        assert_eq!(err("t,x,y,bin.x\n0,1,2,3\n1,2,3,4\n"), "`d.csv` line 1: missing column `bin.y`");
        assert_eq!(err("t,x,y,x\n0,1,2,3\n"), "`d.csv` line 1: column `x` appears twice");
    }

    #[test]
    fn empty_short_and_unordered_files() {
        assert_eq!(err(""), "`d.csv` is empty");
        assert_eq!(err("t,x,y\n0,1,2\n"), "`d.csv` has 1 samples, fewer than `min_samples` = 2");
        assert_eq!(err("t,x,y\n0,1,2\n0,1,2\n"), "`d.csv` line 3, column `t`: time 0 does not increase (previous 0)");
    }

    #[test]
    fn files_with_different_columns_are_rejected() {
        let e = load(&[file("a.csv", "t,x,y\n0,1,2\n1,1,2\n"), file("b.csv", "t,x,y,z\n0,1,2,3\n1,1,2,3\n")], 2)
            .unwrap_err();
        assert!(
            e.message.starts_with("`b.csv` has columns [3-D end effector] but `a.csv` has [2-D end effector]"),
            "{}",
            e.message
        );
    }

    #[test]
    fn rejected_params() {
        let base = |files: &str, min: usize| Params {
            files: Globs::One(files.into()),
            exclude: Vec::new(),
            rate_hz: None,
            min_samples: min,
            columns: BTreeMap::new(),
            ignore: vec![],
            repeated_times: RepeatedTimes::Error,
        };
        let bad = |files: &str, min: usize| LoadDemos::validate(&base(files, min));
        assert_eq!(bad("", 2)[0].path, vec!["files"]);
        assert_eq!(bad("a.csv", 1)[0].path, vec!["min_samples"]);
        assert!(bad("a.csv", 2).is_empty());
        let both = Params {
            columns: BTreeMap::from([("x".into(), "px".into())]),
            ignore: vec!["px".into()],
            ..base("a.csv", 2)
        };
        assert_eq!(LoadDemos::validate(&both)[0].path, vec!["columns", "x"]);
        let empty = Params { ignore: vec![" ".into()], ..base("a.csv", 2) };
        assert_eq!(LoadDemos::validate(&empty)[0].path, vec!["ignore"]);
    }
}
