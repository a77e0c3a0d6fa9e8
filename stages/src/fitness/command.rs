//! The `command` fitness: an external program that reads candidates as JSON lines on stdin and answers one JSON
//! line each (the protocol is in `docs/fitness-command.md`). Up to one process per worker thread; a process that
//! times out, exits, or answers out of protocol is stopped and replaced, and that candidate is a failed evaluation.

use super::{Candidate, Failure, Fitness};
use pipeline::StageError;
use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Lines of a process's stderr kept for messages.
const STDERR_LINES: usize = 5;

pub(crate) struct CommandFitness {
    argv: Vec<String>,
    timeout: Duration,
    workdir: std::path::PathBuf,
    idle: Mutex<Vec<Worker>>,
}

struct Worker {
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<std::io::Result<String>>,
    stderr: Arc<Mutex<VecDeque<String>>>,
}

impl CommandFitness {
    pub(crate) fn new(argv: Vec<String>, timeout: Duration, workdir: &std::path::Path) -> Self {
        Self { argv, timeout, workdir: workdir.to_path_buf(), idle: Mutex::new(Vec::new()) }
    }

    fn spawn(&self) -> Result<Worker, Failure> {
        let mut child = Command::new(&self.argv[0])
            .args(&self.argv[1..])
            .current_dir(&self.workdir)
            .env("LFD_FITNESS_PROTOCOL", "1")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| {
                Failure::Fatal(
                    StageError::invalid(format!("cannot start the fitness command `{}`: {e}", self.argv.join(" ")))
                        .with_hint("the command runs in the experiment's folder; check the program name and its path"),
                )
            })?;
        let (Some(stdin), Some(stdout), Some(err)) = (child.stdin.take(), child.stdout.take(), child.stderr.take())
        else {
            let _ = child.kill();
            return Err(Failure::Fatal(StageError::new("internal error: the fitness command's pipes are missing")));
        };
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let stderr = Arc::new(Mutex::new(VecDeque::new()));
        let tail = Arc::clone(&stderr);
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                if let Ok(mut t) = tail.lock() {
                    if t.len() == STDERR_LINES {
                        t.pop_front();
                    }
                    t.push_back(line);
                }
            }
        });
        Ok(Worker { child, stdin, lines, stderr })
    }

    /// Sends one request line and waits for its answer.
    fn ask(
        &self,
        w: &mut Worker,
        request: &str,
        id: usize,
        cancelled: &(dyn Fn() -> bool + Sync),
    ) -> Result<f64, Answer> {
        if writeln!(w.stdin, "{request}").and_then(|()| w.stdin.flush()).is_err() {
            return Err(Answer::Gone(exit_text(w)));
        }
        let start = Instant::now();
        loop {
            match w.lines.recv_timeout(Duration::from_millis(50)) {
                // An answer that comes once the run is stopping may be the signal's doing: a program whose
                // `sleep` was killed by the same scancel goes on to print a value it never computed.
                Ok(Ok(_)) if cancelled() => return Err(Answer::Bad("cancelled".into())),
                Ok(Ok(line)) => return parse(&line, id).map_err(Answer::Bad),
                Ok(Err(e)) => return Err(Answer::Bad(format!("cannot read the answer: {e}"))),
                Err(RecvTimeoutError::Disconnected) => return Err(Answer::Gone(exit_text(w))),
                Err(RecvTimeoutError::Timeout) => {
                    if cancelled() {
                        return Err(Answer::Bad("cancelled".into()));
                    }
                    if start.elapsed() >= self.timeout {
                        return Err(Answer::Bad(format!("no answer within {} s", self.timeout.as_secs_f64())));
                    }
                }
            }
        }
    }
}

/// How a request went wrong.
enum Answer {
    /// The process is gone (it exited or closed its output); the text says how.
    Gone(String),
    /// The process is out of step (a timeout, an answer out of protocol): it is stopped.
    Bad(String),
}

impl Fitness for CommandFitness {
    fn evaluate(&self, c: &Candidate<'_>, cancelled: &(dyn Fn() -> bool + Sync)) -> Result<f64, Failure> {
        let worker = self.idle.lock().ok().and_then(|mut v| v.pop());
        let mut w = match worker {
            Some(w) => w,
            None => self.spawn()?,
        };
        let request = serde_json::json!({
            "id": c.id,
            "iteration": c.iteration,
            "particle": c.particle,
            "x": c.x,
            "trajectory": c.trajectory,
        });
        match self.ask(&mut w, &request.to_string(), c.id, cancelled) {
            Ok(f) => {
                if let Ok(mut idle) = self.idle.lock() {
                    idle.push(w);
                }
                Ok(f)
            }
            Err(Answer::Gone(how)) => Err(Failure::Candidate(how)),
            Err(Answer::Bad(why)) => {
                stop(&mut w);
                let tail = stderr_tail(&w);
                Err(Failure::Candidate(if tail.is_empty() { why } else { format!("{why} (stderr: {tail})") }))
            }
        }
    }
    fn expensive(&self) -> bool {
        true
    }
}

impl Drop for CommandFitness {
    fn drop(&mut self) {
        let workers = std::mem::take(self.idle.get_mut().unwrap_or_else(std::sync::PoisonError::into_inner));
        for mut w in workers {
            // Closing stdin asks the program to finish; one that does not within a second is killed.
            drop(w.stdin);
            let until = Instant::now() + Duration::from_secs(1);
            while Instant::now() < until {
                if matches!(w.child.try_wait(), Ok(Some(_))) {
                    break;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = w.child.kill();
            let _ = w.child.wait();
        }
    }
}

fn stop(w: &mut Worker) {
    let _ = w.child.kill();
    let _ = w.child.wait();
}

fn stderr_tail(w: &Worker) -> String {
    w.stderr.lock().map(|t| t.iter().cloned().collect::<Vec<_>>().join(" | ")).unwrap_or_default()
}

/// How a process that stopped answering ended, with the end of its stderr.
fn exit_text(w: &mut Worker) -> String {
    let status = match w.child.wait() {
        Ok(s) => match s.code() {
            Some(c) => format!("exited with status {c}"),
            None => "was killed by a signal".to_owned(),
        },
        Err(e) => format!("could not be waited for: {e}"),
    };
    // Give the stderr reader a moment to take the last lines.
    std::thread::sleep(Duration::from_millis(20));
    let tail = stderr_tail(w);
    let what = format!("the fitness command {status} before answering");
    if tail.is_empty() { what } else { format!("{what} (stderr: {tail})") }
}

/// Reads an answer: `{"id": N, "fitness": F}`, `{"id": N, "error": "why"}`, or a bare number.
fn parse(line: &str, id: usize) -> Result<f64, String> {
    let short: String = line.chars().take(80).collect();
    // JSON has no NaN or infinity, but Python's `json.dumps` writes them: name them as what they are.
    let compact: String = line.chars().filter(|c| !c.is_whitespace()).collect();
    for token in ["NaN", "Infinity", "-Infinity"] {
        if compact == token || compact.contains(&format!("\"fitness\":{token}")) {
            return Err(format!("fitness is not finite: {token}"));
        }
    }
    let value: serde_json::Value =
        serde_json::from_str(line.trim()).map_err(|_| format!("answer is not JSON: `{short}`"))?;
    let fitness = match &value {
        serde_json::Value::Number(n) => n.as_f64(),
        serde_json::Value::Object(m) => {
            if let Some(got) = m.get("id")
                && got.as_u64() != Some(id as u64)
            {
                return Err(format!("answer is for id {got}, the request was {id}"));
            }
            if let Some(e) = m.get("error") {
                return Err(format!(
                    "the fitness command reported: {}",
                    e.as_str().map_or_else(|| e.to_string(), str::to_owned)
                ));
            }
            match m.get("fitness") {
                Some(serde_json::Value::Number(n)) => n.as_f64(),
                Some(serde_json::Value::String(s)) => return Err(format!("fitness is not a number: `{s}`")),
                Some(other) => return Err(format!("fitness is not a number: `{other}`")),
                None => return Err(format!("answer has no `fitness`: `{short}`")),
            }
        }
        _ => None,
    };
    match fitness {
        Some(f) if f.is_finite() => Ok(f),
        Some(f) => Err(format!("fitness is not finite: {f}")),
        None => Err(format!("answer has no numeric `fitness`: `{short}`")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[cfg(unix)]
    #[test]
    fn an_answer_that_comes_after_the_stop_is_not_taken() {
        let argv = ["sh", "-c", "while read -r line; do echo 0.5; done"].map(str::to_owned).to_vec();
        let fitness = CommandFitness::new(argv, Duration::from_secs(10), Path::new(env!("CARGO_MANIFEST_DIR")));
        let x = [0.25];
        let c = Candidate { id: 0, iteration: 0, particle: 0, x: &x, trajectory: None };
        assert_eq!(fitness.evaluate(&c, &|| false).ok(), Some(0.5));
        match fitness.evaluate(&c, &|| true) {
            Err(Failure::Candidate(why)) => assert_eq!(why, "cancelled"),
            Ok(f) => panic!("a stopped run took the answer {f}"),
            Err(Failure::Fatal(e)) => panic!("{e}"),
        }
    }

    #[test]
    fn answers_are_read_strictly() {
        assert_eq!(parse(r#"{"id": 3, "fitness": 1.5}"#, 3), Ok(1.5));
        assert_eq!(parse("2.25", 0), Ok(2.25));
        assert_eq!(parse(r#"{"fitness": -4}"#, 9), Ok(-4.0));
        assert_eq!(parse(r#"{"id": 4, "fitness": 1}"#, 3), Err("answer is for id 4, the request was 3".into()));
        assert_eq!(parse(r#"{"error": "fell over"}"#, 3), Err("the fitness command reported: fell over".into()));
        assert_eq!(parse("hello", 3), Err("answer is not JSON: `hello`".into()));
        assert_eq!(parse(r#"{"fitness": "NaN"}"#, 3), Err("fitness is not a number: `NaN`".into()));
        assert_eq!(parse(r#"{"fitness": null}"#, 3), Err("fitness is not a number: `null`".into()));
        assert_eq!(parse(r#"{"score": 1}"#, 3), Err(r#"answer has no `fitness`: `{"score": 1}`"#.into()));
        // JSON has no NaN or infinity; Python writes them anyway, and a number beyond f64 is not JSON.
        assert_eq!(parse("NaN", 3), Err("fitness is not finite: NaN".into()));
        assert_eq!(parse(r#"{"id": 3, "fitness": -Infinity}"#, 3), Err("fitness is not finite: -Infinity".into()));
        assert_eq!(parse(r#"{"fitness": 1e999}"#, 3), Err(r#"answer is not JSON: `{"fitness": 1e999}`"#.into()));
    }
}
