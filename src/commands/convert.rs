//! `lfd convert`: writes demonstration CSVs as MCAP logs of ROS 2 messages (one log per CSV), the format robot
//! software records: the end effector on `/ee_pose`, each object on `/objects/NAME` (`PoseStamped`) and the joints
//! on `/joint_states` (`JointState`). `load_mcap` with those topics reads the same numbers back.

use crate::cli::Code;
use stages::algo::robot_log::Chunks;
use std::path::{Path, PathBuf};

pub struct Options<'a> {
    pub files: &'a [PathBuf],
    pub out: &'a Path,
    pub chunks: Chunks,
    pub force: bool,
}

pub fn run(o: &Options<'_>) -> anyhow::Result<Code> {
    let mut inputs = Vec::new();
    for f in o.files {
        match std::fs::read(f) {
            Ok(bytes) => inputs.push(pipeline::FileInput::from_bytes(f.display().to_string(), bytes)),
            Err(e) => {
                say!("error: cannot read `{}`: {e}", f.display());
                return Ok(Code::Io);
            }
        }
    }
    if inputs.is_empty() {
        say!("error: no CSV files given");
        return Ok(Code::Invalid);
    }
    let demos = match stages::load_demo_files(&inputs, 2) {
        Ok(d) => d,
        Err(e) => {
            say!("error: {e}");
            return Ok(Code::Invalid);
        }
    };
    let mut writes = Vec::new();
    for (demo, file) in demos.demos.iter().zip(o.files) {
        let stem = file.file_stem().map_or_else(|| "demo".into(), |s| s.to_string_lossy().into_owned());
        let path = o.out.join(format!("{stem}.mcap"));
        if !o.force && std::fs::symlink_metadata(&path).is_ok() {
            say!("error: `{}` exists; `convert` does not overwrite files", path.display());
            say!("  = hint: pass `--force` to replace it, or choose another `--out`");
            return Ok(Code::Invalid);
        }
        match stages::demo_log(&demos, demo, o.chunks) {
            Ok(bytes) => writes.push((path, bytes)),
            Err(e) => {
                say!("error: `{}`: {e}", file.display());
                return Ok(Code::Invalid);
            }
        }
    }
    if let Err(e) = std::fs::create_dir_all(o.out) {
        say!("error: cannot create `{}`: {e}", o.out.display());
        return Ok(Code::Io);
    }
    for (path, bytes) in &writes {
        if let Err(e) = pipeline::fsutil::write_atomic(path, bytes) {
            say!("error: cannot write `{}`: {e}", path.display());
            return Ok(Code::Io);
        }
        say!("wrote {} ({} bytes)", path.display(), bytes.len());
    }
    Ok(Code::Ok)
}
