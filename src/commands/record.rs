//! `lfd record mouse`: a local page to draw mouse-task demonstrations and see what lfd learns from them.
//!
//! The server listens on the loopback interface only (a free port unless `--port` names one) and serves one page
//! whose script and styles are inline, so nothing is fetched from the network (its Content-Security-Policy forbids
//! it). Routes: `GET /` the page, `GET /api/demos` the demos already in the folder, `POST /api/save` the strokes
//! drawn, `POST /api/learn` a run of the folder's experiment for the objects on screen. Requests are checked: the
//! `Host` must be the loopback address the server printed (no page from elsewhere can reach it through DNS
//! rebinding), bodies are at most 8 MiB of JSON with exactly the fields expected, numbers finite, times
//! increasing. Files are only ever `demo-NN.csv` and `learn.yaml` in `--out`, written atomically (a temporary file
//! renamed over the old one); saving asks before it replaces or removes a demo that differs (the reply carries
//! the question, and the page sends the demos again once the user agreed).
//!
//! "learn" runs `learn.yaml` in the folder (copied from `experiments/templates/mouse-record.yaml` when missing)
//! through the engine and cache with `reproduction.start` and `reproduction.objects` set to the positions on
//! screen, exactly what `lfd run learn.yaml --set …` does, and sends back the reproduction and each frame's GMR
//! in world coordinates. Ctrl-C stops the server.

use crate::cli::Code;
use pipeline::exec::{Quiet, RunOptions, Workspace};
use pipeline::{Registry, session};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

const PAGE: &str = include_str!("../templates/recorder.html");
const TEMPLATE: &str = include_str!("../../experiments/templates/mouse-record.yaml");
const MAX_BODY: usize = 8 << 20;
const MAX_DEMOS: usize = 99;
const MAX_POINTS: usize = 200_000;
/// The objects of the mouse task besides the start, in CSV column order.
const OBJECTS: [&str; 2] = ["bin", "file"];

pub struct Options<'a> {
    pub out: &'a Path,
    /// 0: any free port.
    pub port: u16,
    pub jobs: usize,
}

/// One demonstration: (t in s, x, y) samples and where the objects were while it was drawn.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Stroke {
    points: Vec<[f64; 3]>,
    objects: BTreeMap<String, [f64; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SaveRequest {
    demos: Vec<Stroke>,
    /// Replace or remove demos that differ (after the user said yes).
    #[serde(default)]
    confirm: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LearnRequest {
    start: [f64; 2],
    objects: BTreeMap<String, [f64; 2]>,
}

pub fn run(registry: &Registry, ws: &Workspace, o: &Options<'_>) -> anyhow::Result<Code> {
    if let Err(e) = std::fs::create_dir_all(o.out) {
        say!("error: cannot create `{}`: {e}", o.out.display());
        return Ok(Code::Io);
    }
    let learn = o.out.join("learn.yaml");
    if !learn.exists()
        && let Err(e) = write_atomic(&learn, TEMPLATE.as_bytes())
    {
        say!("error: cannot write `{}`: {e}", learn.display());
        return Ok(Code::Io);
    }
    let server = match tiny_http::Server::http(("127.0.0.1", o.port)) {
        Ok(s) => s,
        Err(e) => {
            say!("error: cannot listen on 127.0.0.1:{}: {e}", o.port);
            return Ok(Code::Io);
        }
    };
    let Some(addr) = server.server_addr().to_ip() else {
        say!("error: the server has no IP address");
        return Ok(Code::Io);
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let state = State { out: o.out.to_path_buf(), learn, registry, ws, jobs: o.jobs, host: addr.to_string() };
    say!("recording into `{}`: open http://{addr}/ (Ctrl-C stops)", o.out.display());
    while !stop.load(Ordering::SeqCst) {
        match server.recv_timeout(Duration::from_millis(200)) {
            Ok(Some(request)) => state.handle(request),
            Ok(None) => {}
            Err(e) => {
                say!("error: the server stopped: {e}");
                return Ok(Code::Io);
            }
        }
    }
    say!("stopped");
    Ok(Code::Ok)
}

struct State<'r> {
    out: PathBuf,
    learn: PathBuf,
    registry: &'r Registry,
    ws: &'r Workspace,
    jobs: usize,
    host: String,
}

/// A reply: status and JSON (or the page).
struct Reply {
    status: u16,
    body: Vec<u8>,
    html: bool,
}

fn json(status: u16, v: &serde_json::Value) -> Reply {
    Reply { status, body: serde_json::to_vec(v).unwrap_or_default(), html: false }
}

fn error(status: u16, message: impl Into<String>) -> Reply {
    json(status, &serde_json::json!({ "error": message.into() }))
}

impl State<'_> {
    fn handle(&self, mut request: tiny_http::Request) {
        let reply = self.route(&mut request);
        let kind = if reply.html { "text/html; charset=utf-8" } else { "application/json" };
        let mut response = tiny_http::Response::from_data(reply.body).with_status_code(reply.status);
        for (k, v) in [
            ("Content-Type", kind),
            ("Cache-Control", "no-store"),
            ("X-Content-Type-Options", "nosniff"),
            (
                "Content-Security-Policy",
                "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; connect-src 'self'; img-src data:",
            ),
        ] {
            if let Ok(h) = tiny_http::Header::from_bytes(k.as_bytes(), v.as_bytes()) {
                response.add_header(h);
            }
        }
        let _ = request.respond(response);
    }

    fn route(&self, request: &mut tiny_http::Request) -> Reply {
        let host = request.headers().iter().find(|h| h.field.equiv("Host")).map(|h| h.value.as_str().to_owned());
        if host.as_deref() != Some(self.host.as_str()) {
            return error(403, format!("requests must be addressed to http://{}/", self.host));
        }
        let path = request.url().split('?').next().unwrap_or("").to_owned();
        let method = request.method().clone();
        match (method, path.as_str()) {
            (tiny_http::Method::Get, "/") => Reply { status: 200, body: PAGE.as_bytes().to_vec(), html: true },
            (tiny_http::Method::Get, "/api/demos") => self.demos(),
            (tiny_http::Method::Post, "/api/save") => match body::<SaveRequest>(request) {
                Ok(r) => self.save(&r),
                Err(e) => e,
            },
            (tiny_http::Method::Post, "/api/learn") => match body::<LearnRequest>(request) {
                Ok(r) => self.learn(&r),
                Err(e) => e,
            },
            (_, "/" | "/api/demos" | "/api/save" | "/api/learn") => error(405, "method not allowed"),
            _ => error(404, format!("no route `{path}`")),
        }
    }

    /// The demos in the folder, in file order.
    fn demos(&self) -> Reply {
        let mut demos = Vec::new();
        let mut problems = Vec::new();
        for (name, path) in demo_files(&self.out) {
            match std::fs::read_to_string(&path).map_err(|e| e.to_string()).and_then(|t| parse_csv(&t)) {
                Ok(s) => demos.push(serde_json::json!({ "name": name, "points": s.points, "objects": s.objects })),
                Err(e) => problems.push(format!("`{name}`: {e}")),
            }
        }
        json(
            200,
            &serde_json::json!({ "folder": self.out.display().to_string(), "demos": demos, "problems": problems }),
        )
    }

    fn save(&self, r: &SaveRequest) -> Reply {
        if r.demos.len() > MAX_DEMOS {
            return error(422, format!("at most {MAX_DEMOS} demos, got {}", r.demos.len()));
        }
        let mut wanted = BTreeMap::new();
        for (k, s) in r.demos.iter().enumerate() {
            if let Err(e) = check_stroke(s) {
                return error(422, format!("demo {}: {e}", k + 1));
            }
            wanted.insert(format!("demo-{:02}.csv", k + 1), to_csv(s));
        }
        let existing: BTreeMap<String, PathBuf> = demo_files(&self.out).into_iter().collect();
        let replace: Vec<&String> = wanted
            .iter()
            .filter(|(name, text)| {
                existing.get(*name).is_some_and(|p| std::fs::read_to_string(p).ok().as_ref() != Some(*text))
            })
            .map(|(name, _)| name)
            .collect();
        let remove: Vec<&String> = existing.keys().filter(|n| !wanted.contains_key(*n)).collect();
        if !r.confirm && (!replace.is_empty() || !remove.is_empty()) {
            // A question, not an error: the page asks the user and sends the demos again with `confirm`.
            return json(200, &serde_json::json!({ "ask": { "replace": replace, "remove": remove } }));
        }
        let mut written = Vec::new();
        for (name, text) in &wanted {
            let path = self.out.join(name);
            if std::fs::read_to_string(&path).ok().as_ref() == Some(text) {
                continue;
            }
            if let Err(e) = write_atomic(&path, text.as_bytes()) {
                return error(500, format!("cannot write `{}`: {e}", path.display()));
            }
            written.push(name.clone());
        }
        for name in &remove {
            if let Err(e) = std::fs::remove_file(self.out.join(name)) {
                return error(500, format!("cannot remove `{name}`: {e}"));
            }
        }
        json(200, &serde_json::json!({ "saved": wanted.len(), "written": written, "removed": remove }))
    }

    fn learn(&self, r: &LearnRequest) -> Reply {
        let names: Vec<&str> = r.objects.keys().map(String::as_str).collect();
        if names != OBJECTS {
            return error(422, format!("the objects are `bin` and `file`, got {names:?}"));
        }
        let all = std::iter::once(&r.start).chain(r.objects.values());
        if let Some(bad) = all.flatten().find(|v| !(v.is_finite() && (-0.5..=1.5).contains(*v))) {
            return error(422, format!("a position outside the workspace: {bad}"));
        }
        let pair = |p: &[f64; 2]| format!("[{}, {}]", p[0], p[1]);
        let sets = vec![
            format!("reproduction.start={}", pair(&r.start)),
            format!("reproduction.objects={{ file: {}, bin: {} }}", pair(&r.objects["file"]), pair(&r.objects["bin"])),
        ];
        let plan = match pipeline::load_with(&self.learn, &sets, self.registry, &[]) {
            Ok(p) => p,
            Err(d) => return error(422, d.to_string()),
        };
        let cancel = Arc::new(AtomicBool::new(false));
        let run = session::run(&plan, self.ws, &RunOptions::new(self.jobs, cancel), &Quiet);
        let failures = session::failures(&plan, &run.report);
        if let Some(f) = failures.first() {
            let hint = f.error.hint.as_ref().map(|h| format!(" ({h})")).unwrap_or_default();
            return error(422, format!("stage `{}` failed: {}{hint}", f.label, f.error.message));
        }
        let dir = self.ws.outputs_dir(&plan.output_name());
        let read = |p: &str| -> Result<serde_json::Value, String> {
            let bytes = std::fs::read(dir.join(p)).map_err(|e| format!("`{p}`: {e}"))?;
            serde_json::from_slice(&bytes).map_err(|e| format!("`{p}`: {e}"))
        };
        let (trajectory, regression, metrics) = match (
            read("reproduction/trajectory.json"),
            read("gmr/regression.json"),
            read("reproduction/metrics.json"),
        ) {
            (Ok(t), Ok(g), Ok(m)) => (t, g, m),
            (Err(e), ..) | (_, Err(e), _) | (.., Err(e)) => return error(500, e),
        };
        // Each frame's GMR in the world: its origin on screen plus the regression's mean.
        let frames: Vec<serde_json::Value> = regression["frames"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|f| {
                let name = f["name"].as_str().unwrap_or("");
                let origin = if name == "start" { r.start } else { r.objects.get(name).copied().unwrap_or([0.0, 0.0]) };
                let path: Vec<[f64; 2]> = f["means"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .map(|m| [origin[0] + m[0].as_f64().unwrap_or(0.0), origin[1] + m[1].as_f64().unwrap_or(0.0)])
                    .collect();
                serde_json::json!({ "name": name, "path": path })
            })
            .collect();
        let ran =
            run.report.outcomes.iter().filter(|o| matches!(o, pipeline::exec::Outcome::Done(d) if !d.hit)).count();
        json(
            200,
            &serde_json::json!({
                "reproduction": trajectory["mean"],
                "frames": frames,
                "metrics": metrics["values"],
                "ran": ran,
                "stages": run.report.outcomes.len(),
                "artifacts": dir.display().to_string(),
            }),
        )
    }
}

/// The JSON body of a request, at most `MAX_BODY` bytes, with exactly the fields of `T`.
fn body<T: serde::de::DeserializeOwned>(request: &mut tiny_http::Request) -> Result<T, Reply> {
    if request.body_length().is_some_and(|n| n > MAX_BODY) {
        return Err(error(413, format!("the body is larger than {MAX_BODY} bytes")));
    }
    let mut bytes = Vec::new();
    let read = request.as_reader().take(MAX_BODY as u64 + 1).read_to_end(&mut bytes);
    if let Err(e) = read {
        return Err(error(400, format!("cannot read the body: {e}")));
    }
    if bytes.len() > MAX_BODY {
        return Err(error(413, format!("the body is larger than {MAX_BODY} bytes")));
    }
    serde_json::from_slice(&bytes).map_err(|e| error(400, format!("the body is not what this route takes: {e}")))
}

fn check_stroke(s: &Stroke) -> Result<(), String> {
    let names: Vec<&str> = s.objects.keys().map(String::as_str).collect();
    if names != OBJECTS {
        return Err(format!("the objects are `bin` and `file`, got {names:?}"));
    }
    if !(2..=MAX_POINTS).contains(&s.points.len()) {
        return Err(format!("a demo has 2 to {MAX_POINTS} samples, this one {}", s.points.len()));
    }
    let values = s.points.iter().flatten().chain(s.objects.values().flatten());
    if let Some(v) = values.clone().find(|v| !v.is_finite()) {
        return Err(format!("a value is {v}"));
    }
    if let Some(v) =
        s.points.iter().flat_map(|p| &p[1..]).chain(s.objects.values().flatten()).find(|v| !(-0.5..=1.5).contains(*v))
    {
        return Err(format!("a position outside the workspace: {v}"));
    }
    if let Some(i) = s.points.windows(2).position(|w| w[1][0] <= w[0][0]) {
        return Err(format!(
            "times must increase, but sample {} is at {} s after {} s",
            i + 2,
            s.points[i + 1][0],
            s.points[i][0]
        ));
    }
    Ok(())
}

/// A stroke in `load_demos`' convention: `t,x,y` and each object's columns, times from 0, numbers in their
/// shortest exact form.
fn to_csv(s: &Stroke) -> String {
    use std::fmt::Write as _;
    let mut out = String::from("t,x,y");
    for name in s.objects.keys() {
        let _ = write!(out, ",{name}.x,{name}.y");
    }
    out.push('\n');
    let t0 = s.points[0][0];
    for p in &s.points {
        let _ = write!(out, "{},{},{}", p[0] - t0, p[1], p[2]);
        for o in s.objects.values() {
            let _ = write!(out, ",{},{}", o[0], o[1]);
        }
        out.push('\n');
    }
    out
}

/// Reads back what `to_csv` wrote (and any CSV with the columns `t,x,y,bin.x,bin.y,file.x,file.y`).
fn parse_csv(text: &str) -> Result<Stroke, String> {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<&str> = lines.next().ok_or("the file is empty")?.split(',').map(str::trim).collect();
    let col = |name: &str| header.iter().position(|h| *h == name).ok_or(format!("no column `{name}`"));
    let (t, x, y) = (col("t")?, col("x")?, col("y")?);
    let objects: Vec<(&str, usize, usize)> = OBJECTS
        .iter()
        .map(|o| Ok((*o, col(&format!("{o}.x"))?, col(&format!("{o}.y"))?)))
        .collect::<Result<_, String>>()?;
    let mut s = Stroke { points: Vec::new(), objects: BTreeMap::new() };
    for (n, line) in lines.enumerate() {
        let v: Vec<f64> = line
            .split(',')
            .map(|c| c.trim().parse::<f64>().map_err(|_| format!("line {}: `{c}` is not a number", n + 2)))
            .collect::<Result<_, _>>()?;
        let get = |i: usize| v.get(i).copied().ok_or(format!("line {}: too few columns", n + 2));
        s.points.push([get(t)?, get(x)?, get(y)?]);
        for (name, ox, oy) in &objects {
            s.objects.insert((*name).to_owned(), [get(*ox)?, get(*oy)?]);
        }
    }
    Ok(s)
}

/// `demo-NN.csv` files in the folder, by name.
fn demo_files(dir: &Path) -> Vec<(String, PathBuf)> {
    let mut out: Vec<(String, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let digits = name.strip_prefix("demo-")?.strip_suffix(".csv")?;
            (!digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit())).then(|| (name, e.path()))
        })
        .collect();
    out.sort();
    out
}

/// Writes `path` through a temporary file in the same folder, renamed over it: never half-written.
fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write as _;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut tmp = tempfile::NamedTempFile::new_in(dir)?;
    tmp.write_all(bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stroke() -> Stroke {
        Stroke {
            points: vec![[12.5, 0.1, 0.2], [12.516, 0.125, 0.25], [12.6, 0.3, 0.35]],
            objects: [("file".to_owned(), [0.5, 0.5]), ("bin".to_owned(), [0.8, 0.1])].into(),
        }
    }

    #[test]
    fn a_stroke_round_trips_through_its_csv() {
        let s = stroke();
        let text = to_csv(&s);
        assert!(text.starts_with("t,x,y,bin.x,bin.y,file.x,file.y\n0,0.1,0.2,0.8,0.1,0.5,0.5\n"), "{text}");
        let back = parse_csv(&text).unwrap();
        assert_eq!(back.objects, s.objects);
        assert_eq!(back.points.len(), 3);
        assert_eq!(back.points[2][0], 12.6 - 12.5);
        assert_eq!(&back.points[2][1..], &s.points[2][1..]);
    }

    #[test]
    fn bad_strokes_are_refused_with_the_reason() {
        let mut s = stroke();
        s.points[2][0] = 12.516;
        assert!(check_stroke(&s).unwrap_err().starts_with("times must increase, but sample 3"));
        let mut s = stroke();
        s.points[1][1] = f64::NAN;
        assert_eq!(check_stroke(&s).unwrap_err(), "a value is NaN");
        let mut s = stroke();
        s.objects.remove("bin");
        assert!(check_stroke(&s).unwrap_err().contains("`bin` and `file`"));
        let mut s = stroke();
        s.points.truncate(1);
        assert!(check_stroke(&s).unwrap_err().contains("2 to"));
        let mut s = stroke();
        s.points[0][2] = 7.0;
        assert_eq!(check_stroke(&s).unwrap_err(), "a position outside the workspace: 7");
    }
}
