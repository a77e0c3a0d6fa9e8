//! `lfd status`: which stages are up to date, and why the others are stale.

use crate::cli::{Code, ExpArgs};
use pipeline::exec::Workspace;
use pipeline::{Registry, record};

pub fn run(registry: &Registry, ws: &Workspace, exp: &ExpArgs) -> anyhow::Result<Code> {
    let plan = match super::load(registry, exp) {
        Ok(p) => p,
        Err(code) => return Ok(code),
    };
    // A corrupt run record must not hide behind "up to date": the outputs may be cached, the record is not.
    let broken = record::latest(ws, &plan.output_name()).err();
    if let Some(e) = &broken {
        say!("warning: the latest run record is unreadable: {e}");
        say!("  = hint: `lfd run {}` rewrites it", exp.experiment.display());
    }
    let lines = record::status(&plan, ws);
    let stale = lines.iter().filter(|l| !l.up_to_date).count();
    for l in &lines {
        if l.up_to_date {
            out!("up to date  {}", l.label);
        } else {
            out!("stale       {}: {}", l.label, l.reasons.join("; "));
        }
    }
    if broken.is_some() {
        out!("the run record is corrupt; {stale} of {} stages would run", lines.len());
        return Ok(Code::Failed);
    }
    if stale == 0 {
        out!("everything is up to date");
    } else {
        out!("{stale} of {} stages would run", lines.len());
    }
    Ok(Code::Ok)
}
