//! Mutation fuzzing of the three parsers that read what users and other branches write: the experiment YAML
//! loader, the demo CSV loader and the lock-file reader. Seeds are the shipped files; each case applies a few
//! random byte-level mutations (flip, insert, delete, duplicate, splice, truncate) and asserts that the parser
//! returns, without panicking, and that its message stays within a screen.
//!
//! CI runs a small fixed number of cases per target. For a longer session outside CI (see `docs/fuzzing.md`):
//! `LFD_FUZZ_SECS=600 cargo test --release --test fuzz -- --nocapture`. A failing input is written to
//! `target/fuzz-failures/` so that it can become a regression case.

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Most characters any parser's message may have for one input.
const SCREEN: usize = 6_000;

/// How long (or how many cases) each target runs: `LFD_FUZZ_SECS`, else `LFD_FUZZ_CASES`, else 400 cases.
enum Budget {
    Time(Duration),
    Cases(usize),
}

fn budget() -> Budget {
    if let Some(secs) = std::env::var("LFD_FUZZ_SECS").ok().and_then(|s| s.parse().ok()) {
        return Budget::Time(Duration::from_secs(secs));
    }
    Budget::Cases(std::env::var("LFD_FUZZ_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(400))
}

fn mutate(rng: &mut Xoshiro256PlusPlus, seed: &[u8], corpus: &[Vec<u8>]) -> Vec<u8> {
    const INTERESTING: &[&[u8]] = &[
        b"\n",
        b"\r\n",
        b",",
        b":",
        b"[",
        b"]",
        b"{",
        b"}",
        b"\"",
        b"'",
        b"-",
        b" ",
        b"\t",
        b"#",
        b"&a",
        b"*a",
        b"!!",
        b"NaN",
        b"inf",
        b"-0",
        b"1e308",
        b"1e-400",
        b"0x1f",
        b"${params.x}",
        b"..",
        b"/",
        b"\0",
        b"\xff",
        b"\xc3",
        b"99999999999999999999",
        b"~",
        b"null",
        b"<<: *a",
    ];
    let mut data = seed.to_vec();
    for _ in 0..rng.random_range(1..=6) {
        let len = data.len();
        let at = if len == 0 { 0 } else { rng.random_range(0..=len) };
        match rng.random_range(0..7) {
            0 if at < len => data[at] ^= 1 << rng.random_range(0..8),
            1 => {
                let token = INTERESTING[rng.random_range(0..INTERESTING.len())];
                data.splice(at..at, token.iter().copied());
            }
            2 if at < len => {
                let end = (at + rng.random_range(1..=16)).min(len);
                data.drain(at..end);
            }
            3 if at < len => {
                let end = (at + rng.random_range(1..=64)).min(len);
                let piece: Vec<u8> = data[at..end].to_vec();
                let to = rng.random_range(0..=data.len());
                data.splice(to..to, piece);
            }
            4 => {
                let other = &corpus[rng.random_range(0..corpus.len())];
                if !other.is_empty() {
                    let from = rng.random_range(0..other.len());
                    let end = (from + rng.random_range(1..=128)).min(other.len());
                    data.splice(at..at, other[from..end].iter().copied());
                }
            }
            5 => data.truncate(at),
            _ => {
                let byte: u8 = rng.random();
                data.insert(at, byte);
            }
        }
    }
    data
}

/// Runs `target` on mutated seeds within the budget; panics with the saved input's path on the first failure.
fn fuzz(name: &str, corpus: &[Vec<u8>], target: &dyn Fn(&[u8]) -> Option<String>) {
    assert!(!corpus.is_empty(), "{name}: empty corpus");
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(0x1fd_f022 ^ name.len() as u64);
    let start = Instant::now();
    let mut cases = 0usize;
    loop {
        let done = match budget() {
            Budget::Time(d) => start.elapsed() >= d,
            Budget::Cases(n) => cases >= n,
        };
        if done {
            break;
        }
        let seed = &corpus[rng.random_range(0..corpus.len())];
        let input = mutate(&mut rng, seed, corpus);
        let outcome = catch_unwind(AssertUnwindSafe(|| target(&input)));
        let problem = match outcome {
            Err(_) => Some("panicked".to_owned()),
            Ok(Some(message)) if message.chars().count() > SCREEN => {
                Some(format!("message of {} characters", message.chars().count()))
            }
            Ok(_) => None,
        };
        if let Some(problem) = problem {
            let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-failures");
            std::fs::create_dir_all(&dir).unwrap();
            let path = dir.join(format!("{name}-{cases}"));
            std::fs::write(&path, &input).unwrap();
            panic!("{name}: {problem} on case {cases}; input saved to {}", path.display());
        }
        cases += 1;
    }
    eprintln!("{name}: {cases} cases in {:.1} s, no failure", start.elapsed().as_secs_f64());
}

fn files_in(dir: &str, ext: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![PathBuf::from(dir)];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == ext) {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

#[test]
fn experiment_loader_never_panics() {
    let registry = stages::registry();
    let corpus: Vec<Vec<u8>> = files_in("experiments", "yaml")
        .into_iter()
        .chain(files_in("tests/cases", "yaml"))
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("data")).unwrap();
    let file = dir.path().join("fuzz.yaml");
    fuzz("yaml", &corpus, &|input| {
        std::fs::write(&file, input).unwrap();
        match pipeline::load(&file, &[], &registry) {
            Ok(_) => None,
            Err(d) => Some(d.to_string()),
        }
    });
}

#[test]
fn demo_csv_loader_never_panics() {
    // The first 40 lines of each shipped demo keep cases fast; mutations reach every column and row shape.
    let corpus: Vec<Vec<u8>> = files_in("experiments/data", "csv")
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(p).unwrap();
            text.lines().take(40).collect::<Vec<_>>().join("\n").into_bytes()
        })
        .collect();
    fuzz("csv", &corpus, &|input| {
        let file = pipeline::FileInput::from_bytes("data/demo.csv", input);
        match stages::load_demo_files(&[file], 2) {
            Ok(_) => None,
            Err(e) => Some(format!("{} {}", e.message, e.hint.unwrap_or_default())),
        }
    });
}

#[test]
fn lock_reader_never_panics() {
    let corpus: Vec<Vec<u8>> = files_in("experiments", "lock").into_iter().map(|p| std::fs::read(p).unwrap()).collect();
    fuzz("lock", &corpus, &|input| {
        let text = String::from_utf8_lossy(input);
        match pipeline::lock::parse(&text, "fuzz.lock") {
            Ok(_) => None,
            Err(d) => Some(d.render_items()),
        }
    });
}
