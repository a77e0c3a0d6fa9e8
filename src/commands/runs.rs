//! `lfd runs`: the run history of an experiment (time, git commit, overrides, status), newest first.

use crate::cli::{Code, ExpArgs};
use pipeline::Registry;
use pipeline::exec::Workspace;
use pipeline::record::RunRecord;

pub fn run(registry: &Registry, ws: &Workspace, exp: &ExpArgs) -> anyhow::Result<Code> {
    let plan = match super::load(registry, exp) {
        Ok(p) => p,
        Err(code) => return Ok(code),
    };
    // The committed configuration's folder and every `NAME@OVERRIDES` folder of this experiment.
    let runs_root = ws.root.join("runs");
    let mut records = Vec::new();
    for dir in std::fs::read_dir(&runs_root).into_iter().flatten().flatten() {
        let name = dir.file_name().to_string_lossy().into_owned();
        if name != plan.name && !name.starts_with(&format!("{}@", plan.name)) {
            continue;
        }
        for f in std::fs::read_dir(dir.path()).into_iter().flatten().flatten() {
            let fname = f.file_name().to_string_lossy().into_owned();
            if fname == "latest.json" || f.path().extension().is_none_or(|e| e != "json") {
                continue;
            }
            let Ok(bytes) = std::fs::read(f.path()) else { continue };
            match serde_json::from_slice::<RunRecord>(&bytes) {
                Ok(r) => records.push((r, format!("{name}/{fname}"))),
                Err(_) => say!("warning: `{}` is not a run record", f.path().display()),
            }
        }
    }
    if records.is_empty() {
        say!("`{}` has not been run yet", plan.name);
        return Ok(Code::Ok);
    }
    records.sort_by(|a, b| b.0.started_unix_ms.cmp(&a.0.started_unix_ms).then(a.1.cmp(&b.1)));
    out!(
        "{:<20} {:<10} {:<9} {:>5} {:>9}  {:<28} record",
        "started (UTC)",
        "commit",
        "status",
        "ran",
        "wall",
        "overrides"
    );
    for (r, path) in &records {
        let ran = r.stages.iter().filter(|s| s.result == "done-miss").count();
        let overrides = if r.overrides.is_empty() { "-".to_owned() } else { r.overrides.join(" ") };
        out!(
            "{:<20} {:<10} {:<9} {:>5} {:>7.0}ms  {:<28} {}",
            utc(r.started_unix_ms),
            r.git_commit.as_deref().map_or("-", |c| &c[..c.len().min(10)]),
            r.status,
            ran,
            r.wall_ms,
            overrides,
            path
        );
    }
    Ok(Code::Ok)
}

/// `YYYY-MM-DD HH:MM:SS` from Unix milliseconds (civil-from-days, Howard Hinnant's algorithm).
fn utc(ms: u128) -> String {
    let secs = (ms / 1000) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}
