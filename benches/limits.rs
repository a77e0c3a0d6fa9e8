//! Benchmark: peak memory and time of `lfd` on the largest inputs the docs allow, and on inputs beyond them that
//! must be refused quickly. Each case runs the release binary as a child process under GNU time (`/usr/bin/time`,
//! Debian package `time`), which reports the child's peak resident set size.
//! Run with `cargo bench --bench limits`; `LFD_LIMITS_ONLY=NAME` runs one case.

use std::path::Path;
use std::process::Command;

struct Case {
    name: &'static str,
    /// What the docs promise for it.
    expect: &'static str,
    args: Vec<String>,
}

fn main() {
    if !Path::new("/usr/bin/time").exists() {
        eprintln!("limits: /usr/bin/time is missing (Debian package `time`); nothing measured");
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let only = std::env::var("LFD_LIMITS_ONLY").ok();
    let cases = prepare(d);
    println!("{:<34} {:>5} {:>9} {:>7} {:>8}  expected", "case", "exit", "peak RSS", "time", "printed");
    for case in cases {
        if only.as_deref().is_some_and(|o| o != case.name) {
            continue;
        }
        let out = Command::new("/usr/bin/time")
            .args(["-f", "%M %e"])
            .arg(env!("CARGO_BIN_EXE_lfd"))
            .args(&case.args)
            .current_dir(d)
            .env_remove("LFD_ARTIFACTS")
            .output()
            .expect("run lfd");
        let stderr = String::from_utf8_lossy(&out.stderr);
        let last = stderr.lines().last().unwrap_or_default();
        let mut parts = last.split_whitespace();
        let kb: f64 = parts.next().and_then(|s| s.parse().ok()).unwrap_or(f64::NAN);
        let secs: f64 = parts.next().and_then(|s| s.parse().ok()).unwrap_or(f64::NAN);
        // GNU time reports a killed child as "Command exited with non-zero status N" on the line before.
        let code = stderr
            .lines()
            .rev()
            .nth(1)
            .and_then(|l| l.strip_prefix("Command exited with non-zero status "))
            .map_or_else(|| "0".to_owned(), str::to_owned);
        // Bytes lfd itself printed: stdout and stderr without GNU time's own lines.
        let printed = out.stdout.len()
            + stderr.lines().filter(|l| !l.starts_with("Command exited")).map(|l| l.len() + 1).sum::<usize>()
            - last.len()
            - 1;
        println!(
            "{:<34} {:>5} {:>6.0} MB {:>6.2}s {:>7}B  {}",
            case.name,
            code,
            kb / 1024.0,
            secs,
            printed,
            case.expect
        );
    }
}

fn write(path: &Path, text: &str) {
    if let Some(p) = path.parent() {
        std::fs::create_dir_all(p).expect("folder");
    }
    std::fs::write(path, text).expect("write");
}

fn args(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| (*s).to_owned()).collect()
}

/// A demo CSV of `rows` rows (t, x, y and one object), written in pieces to keep the bench's own memory small.
fn big_csv(path: &Path, rows: usize) {
    use std::io::Write as _;
    std::fs::create_dir_all(path.parent().expect("folder")).expect("folder");
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).expect("csv"));
    writeln!(f, "t,x,y,file.x,file.y").expect("write");
    for i in 0..rows {
        let t = i as f64 * 1e-3;
        writeln!(f, "{t:.3},{:.6},{:.6},0.5,0.5", t.sin(), t.cos()).expect("write");
    }
}

fn prepare(d: &Path) -> Vec<Case> {
    let mut cases = Vec::new();
    // A sweep at the limit: 100 × 100 = 10,000 variants (validation builds the whole plan).
    let values = |n: usize, f: &dyn Fn(usize) -> String| (0..n).map(f).collect::<Vec<_>>().join(", ");
    let mouse = std::fs::read_to_string("experiments/mouse-3.yaml").expect("mouse-3");
    std::fs::create_dir_all(d.join("data")).expect("data");
    for entry in std::fs::read_dir("experiments/data/mouse-3").expect("demos") {
        let p = entry.expect("entry").path();
        let to = d.join("data/mouse-3").join(p.file_name().expect("name"));
        std::fs::create_dir_all(to.parent().expect("folder")).expect("folder");
        std::fs::copy(&p, to).expect("copy");
    }
    let sweep = format!(
        "{mouse}\nmatrix:\n  params.samples: [{}]\n  gmm.reg_covar: [{}]\n",
        values(100, &|i| (100 + i).to_string()),
        values(100, &|i| format!("{:e}", 1e-6 * (1 + i) as f64))
    );
    write(&d.join("sweep-10k.yaml"), &sweep);
    cases.push(Case {
        name: "matrix of 10^4 (validate)",
        expect: "accepted",
        args: args(&["validate", "sweep-10k.yaml"]),
    });
    let huge = format!(
        "{mouse}\nmatrix:\n  params.samples: [{l}]\n  gmm.reg_covar: [{l}]\n  gmm.tol: [{l}]\n  gmm.max_iter: [{l}]\n",
        l = values(1000, &|i| (i + 2).to_string())
    );
    write(&d.join("sweep-huge.yaml"), &huge);
    cases.push(Case {
        name: "matrix of 10^12",
        expect: "refused (exit 2)",
        args: args(&["validate", "sweep-huge.yaml"]),
    });
    // Generators at and beyond their limits.
    let synth = "stages:\n  demos:\n    kind: synth_demos\n    params: { task: mouse, mouse: { demos: %N%, sample_rate_hz: %R% } }\n";
    write(&d.join("synth-max.yaml"), &synth.replace("%N%", "1000").replace("%R%", "300"));
    cases.push(Case {
        name: "synth_demos 1000 × 1e3 samples",
        expect: "accepted",
        args: args(&["run", "synth-max.yaml"]),
    });
    write(&d.join("synth-huge.yaml"), &synth.replace("%N%", "1000000000").replace("%R%", "100"));
    cases.push(Case {
        name: "synth_demos demos: 1e9",
        expect: "refused (exit 2)",
        args: args(&["validate", "synth-huge.yaml"]),
    });
    cases.push(Case {
        name: "generate --demos 1e8",
        expect: "refused (exit 2)",
        args: args(&["generate", "mouse", "--demos", "100000000", "--out", "gen"]),
    });
    // The mouse pipeline with align and gmr at their largest sample counts.
    write(&d.join("mouse-max.yaml"), &mouse.replace("samples: 200", "samples: 20000"));
    cases.push(Case {
        name: "align + gmr samples at 2·10^4",
        expect: "accepted",
        args: args(&["run", "mouse-max.yaml", "--set", "reproduction.reach_tolerance=10", "--set", "gmm.restarts=1"]),
    });
    cases.push(Case {
        name: "gmm restarts at 100",
        expect: "accepted",
        args: args(&[
            "run",
            "mouse-max.yaml",
            "--set",
            "params.samples=200",
            "--set",
            "gmm.restarts=100",
            "--set",
            "gmm.init=kmeans",
            "--set",
            "reproduction.reach_tolerance=10",
        ]),
    });
    // Large demo files.
    let load = "stages:\n  demos:\n    kind: load_demos\n    params: { files: %F% }\n";
    for (rows, name) in [(1_000_000, "csv-1e6"), (3_000_000, "csv-3e6"), (10_000_000, "csv-1e7")] {
        big_csv(&d.join(format!("big/{name}.csv")), rows);
        write(&d.join(format!("{name}.yaml")), &load.replace("%F%", &format!("big/{name}.csv")));
    }
    cases.push(Case { name: "CSV of 10^6 rows", expect: "accepted", args: args(&["run", "csv-1e6.yaml"]) });
    cases.push(Case { name: "CSV of 3·10^6 rows", expect: "accepted", args: args(&["run", "csv-3e6.yaml"]) });
    cases.push(Case { name: "CSV of 10^7 rows", expect: "accepted", args: args(&["run", "csv-1e7.yaml"]) });
    // Inputs that must print one screen.
    let mut line = String::from("stages: { a: { kind: align, params: { samples: [");
    for _ in 0..50_000_000 {
        line.push_str("1,");
    }
    line.push_str("1] } } }\n");
    write(&d.join("line-100mb.yaml"), &line);
    drop(line);
    cases.push(Case {
        name: "100 MB one-line YAML",
        expect: "exit 2, one screen",
        args: args(&["validate", "line-100mb.yaml"]),
    });
    write(&d.join("scalar-50mb.yaml"), &format!("stages:\n  a:\n    kind: \"{}\"\n", "x".repeat(50_000_000)));
    cases.push(Case {
        name: "50 MB scalar",
        expect: "exit 2, one screen",
        args: args(&["validate", "scalar-50mb.yaml"]),
    });
    write(&d.join("deep.yaml"), &format!("stages: {}{}\n", "[".repeat(10_000), "]".repeat(10_000)));
    cases.push(Case {
        name: "10k-deep flow nesting",
        expect: "exit 2, one screen",
        args: args(&["validate", "deep.yaml"]),
    });
    let mut csv = String::from("t,x,y\n0,");
    csv.push_str(&"9".repeat(5_000_000));
    csv.push_str(",1\n1,1,1\n");
    write(&d.join("num/demo.csv"), &csv);
    write(&d.join("num.yaml"), &load.replace("%F%", "num/*.csv"));
    cases.push(Case { name: "5 MB number in a CSV", expect: "exit 2, one screen", args: args(&["run", "num.yaml"]) });
    let mut lock = String::from("lfd_lock: 1\nexperiment: x\nseed: 0\nstages:\n  a:\n    kind: \"");
    lock.push_str(&"y".repeat(60_000_000));
    lock.push('\n');
    write(&d.join("lock.lock"), &lock);
    cases.push(Case {
        name: "60 MB lock file",
        expect: "exit 2, one screen",
        args: args(&["diff", "lock.lock", "lock.lock"]),
    });
    eprintln!("limits: {} cases prepared in {}", cases.len(), d.display());
    cases
}
