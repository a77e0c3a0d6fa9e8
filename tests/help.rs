//! Every example in every `--help` runs, in order, on a copy of the shipped experiments (a git repository, so
//! that `diff --rev` has a revision to read).

mod common;

use common::copy_dir;
use std::path::Path;
use std::process::Command;

const COMMANDS: &[&str] = &[
    "run", "validate", "status", "dag", "show", "report", "check", "diff", "stages", "generate", "schema", "gc",
    "clean",
];

fn help_examples(args: &[&str]) -> Vec<String> {
    let out = Command::new(env!("CARGO_BIN_EXE_lfd")).args(args).arg("--help").output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8(out.stdout).unwrap();
    let Some((_, examples)) = text.split_once("Example:\n") else { return Vec::new() };
    examples.lines().map_while(|l| l.strip_prefix("  lfd ")).map(str::to_owned).collect()
}

fn git(dir: &Path, args: &[&str]) {
    let ok = Command::new("git")
        .args(["-c", "user.name=t", "-c", "user.email=t@example.com"])
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
        .status
        .success();
    assert!(ok, "git {args:?}");
}

#[test]
fn every_help_example_runs() {
    let dir = tempfile::tempdir().unwrap();
    copy_dir(Path::new("experiments"), &dir.path().join("experiments"));
    git(dir.path(), &["init", "-q", "-b", "main"]);
    git(dir.path(), &["add", "."]);
    git(dir.path(), &["commit", "-q", "-m", "experiments"]);
    let mut examples = help_examples(&[]);
    for cmd in COMMANDS {
        let mine = help_examples(&[cmd]);
        assert!(!mine.is_empty(), "`lfd {cmd} --help` has an example");
        examples.extend(mine);
    }
    let scratch = dir.path().join("scratch");
    for example in &examples {
        let example = example.replace("/tmp/", &format!("{}/", scratch.display()));
        let (command, redirect) = match example.split_once(" > ") {
            Some((c, file)) => (c.to_owned(), Some(file.trim().to_owned())),
            None => (example.clone(), None),
        };
        let args: Vec<&str> = command.split_whitespace().collect();
        let out = Command::new(env!("CARGO_BIN_EXE_lfd"))
            .args(&args)
            .current_dir(dir.path())
            .env_remove("LFD_ARTIFACTS")
            .output()
            .unwrap();
        let code = out.status.code();
        // Comparing two different experiments finds differences: exit 1 is that answer, not a failure.
        let expected: &[i32] = if args[0] == "diff" && !command.contains("--rev") { &[0, 1] } else { &[0] };
        assert!(
            code.is_some_and(|c| expected.contains(&c)),
            "`lfd {example}` exited {code:?}:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        if let Some(file) = redirect {
            std::fs::write(dir.path().join(file), &out.stdout).unwrap();
        }
    }
    assert!(dir.path().join("experiments/data/my-demos/demo-01.csv").exists());
}
