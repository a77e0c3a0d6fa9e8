//! `load_robot`: reads a robot description (URDF) into a kinematic model (`algo::robot`): links, joints with limits,
//! masses. Parses only the bytes it is given. A broken file (not XML, an unknown parent or child link, two parents,
//! a cycle, a revolute joint without limits, a non-finite number, a mimic of an unknown joint) fails with the file,
//! the line and the element, and exit code 2.
//!
//! The model is an artifact like any other: its content hash enters the keys of the stages that use it, so editing
//! the URDF reruns exactly what depends on it. lfd ships the Nao H25 as `experiments/robots/nao.urdf`.
//!
//! ```yaml
//! robot:
//!   kind: load_robot
//!   params: { file: robots/nao.urdf }
//! ```

use crate::algo::robot::parse_urdf;
use crate::typed::TypedStage;
use crate::types::RobotModel;
use pipeline::{ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub struct LoadRobot;

/// Params of `load_robot`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// URDF file relative to the experiment file.
    pub file: String,
}

impl TypedStage for LoadRobot {
    type Params = Params;
    const KIND: &'static str = "load_robot";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Reads a robot description (URDF) into a kinematic model with joint limits";
    const INPUTS: &'static [Port] = &[];
    const OUTPUTS: &'static [Port] = &[Port::new::<RobotModel>("robot", "links, joints, limits and masses")];

    fn validate(p: &Params) -> Vec<ParamError> {
        if p.file.trim().is_empty() { vec![ParamError::new(&["file"], "`file` is empty")] } else { Vec::new() }
    }

    fn files(p: &Params) -> Vec<String> {
        vec![p.file.clone()]
    }

    fn compute(_p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let file = ctx.files.first().ok_or_else(|| StageError::invalid("no robot file was given"))?;
        ctx.output("robot", &parse(&file.path, &file.read_all()?)?)
    }
}

/// Parses a URDF, with errors that name the file and line.
pub fn parse(path: &str, bytes: &[u8]) -> Result<RobotModel, StageError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        StageError::invalid(format!("`{path}` is not UTF-8 text: {e}")).with_hint("a URDF is an XML text file")
    })?;
    parse_urdf(text).map_err(|e| {
        let at = e.line.map(|l| format!(" line {l}")).unwrap_or_default();
        let err = StageError::invalid(format!("`{path}`{at}: {}", e.message));
        match e.hint {
            Some(h) => err.with_hint(h),
            None => err,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_name_the_file_and_line_and_are_invalid_input() {
        let text = include_str!("../../experiments/robots/nao.urdf").replacen(
            r#"<parent link="RBicep"/>"#,
            r#"<parent link="RBiceps"/>"#,
            1,
        );
        let e = parse("robots/nao.urdf", text.as_bytes()).unwrap_err();
        assert!(e.is_invalid());
        assert!(e.message.starts_with("`robots/nao.urdf` line "), "{}", e.message);
        assert!(e.message.ends_with("joint `RElbowYaw`: parent link `RBiceps` is not defined"), "{}", e.message);
        assert_eq!(e.hint.as_deref(), Some("did you mean `RBicep`?"));
        assert!(parse("r.urdf", b"\xff\xfe").unwrap_err().message.contains("not UTF-8"));
        assert_eq!(LoadRobot::validate(&Params { file: String::new() })[0].path, ["file"]);
    }
}
