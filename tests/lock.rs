//! Lock files, `lfd check` and `lfd diff`, end to end on temporary copies of the shipped experiments.

use std::path::Path;
use std::process::{Command, Output};

fn lfd(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lfd")).args(args).current_dir(dir).env_remove("LFD_ARTIFACTS").output().unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A temp folder holding `experiments/NAME.yaml` (without its lock) and the data it reads.
fn copy_of(name: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let exp = dir.path().join("experiments");
    std::fs::create_dir_all(exp.join("data")).unwrap();
    std::fs::copy(format!("experiments/{name}.yaml"), exp.join(format!("{name}.yaml"))).unwrap();
    for set in std::fs::read_dir("experiments/data").unwrap() {
        let set = set.unwrap().path();
        let to = exp.join("data").join(set.file_name().unwrap());
        std::fs::create_dir_all(&to).unwrap();
        for f in std::fs::read_dir(&set).unwrap() {
            let f = f.unwrap().path();
            std::fs::copy(&f, to.join(f.file_name().unwrap())).unwrap();
        }
    }
    dir
}

#[test]
fn rerunning_gives_the_committed_lock_for_any_thread_count() {
    let committed = std::fs::read_to_string("experiments/mouse-3.lock").unwrap();
    for jobs in ["1", "2"] {
        let dir = copy_of("mouse-3");
        let out = lfd(dir.path(), &["run", "experiments/mouse-3.yaml", "-j", jobs]);
        assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
        let lock = std::fs::read_to_string(dir.path().join("experiments/mouse-3.lock")).unwrap();
        assert!(lock == committed, "-j {jobs}: the lock differs from experiments/mouse-3.lock");
        let check = lfd(dir.path(), &["check", "experiments/mouse-3.yaml", "-j", if jobs == "1" { "2" } else { "1" }]);
        assert_eq!(check.status.code(), Some(0), "{}", text(&check.stdout));
    }
}

#[test]
fn a_changed_param_fails_check_naming_the_first_divergent_stage() {
    let dir = copy_of("mouse-3");
    assert_eq!(lfd(dir.path(), &["run", "experiments/mouse-3.yaml"]).status.code(), Some(0));
    let path = dir.path().join("experiments/mouse-3.yaml");
    let yaml = std::fs::read_to_string(&path).unwrap().replace("file: [0.5, 0.5]", "file: [0.52, 0.5]");
    std::fs::write(&path, yaml).unwrap();
    let check = lfd(dir.path(), &["check", "experiments/mouse-3.yaml"]);
    let out = text(&check.stdout);
    assert_eq!(check.status.code(), Some(1), "{out}");
    assert!(out.contains("first divergence at stage `reproduction`"), "{out}");
    assert!(out.contains("param objects:"), "{out}");
    assert!(!out.contains("differs  gmm"), "upstream stages match: {out}");
}

const SMALL: &str = "name: small\nseed: 1\n%TOL%stages:\n  demos:\n    kind: load_demos\n    params: { files: data/mouse-3/*.csv }\n  aligned:\n    kind: align\n    inputs: { demos: demos/demos }\n    params: { samples: 50, method: resample }\n";

#[test]
fn a_numeric_change_within_a_declared_tolerance_passes_and_fails_without_one() {
    let dir = copy_of("mouse-3");
    let exp = dir.path().join("experiments/small.yaml");
    std::fs::write(&exp, SMALL.replace("%TOL%", "tolerances:\n  \"*\": { abs: 1e-9 }\n")).unwrap();
    assert_eq!(lfd(dir.path(), &["run", "experiments/small.yaml"]).status.code(), Some(0));
    // Nudge one sample by about 1e-12.
    let csv = dir.path().join("experiments/data/mouse-3/demo-01.csv");
    let data = std::fs::read_to_string(&csv).unwrap();
    let mut lines: Vec<String> = data.lines().map(str::to_owned).collect();
    let mut fields: Vec<String> = lines[10].split(',').map(str::to_owned).collect();
    fields[1] = format!("{}", fields[1].parse::<f64>().unwrap() + 1e-12);
    lines[10] = fields.join(",");
    std::fs::write(&csv, lines.join("\n") + "\n").unwrap();
    let within = lfd(dir.path(), &["check", "experiments/small.yaml"]);
    assert_eq!(within.status.code(), Some(0), "{}", text(&within.stdout));
    assert!(text(&within.stdout).contains("within the declared tolerance"), "{}", text(&within.stdout));
    std::fs::write(&exp, SMALL.replace("%TOL%", "")).unwrap();
    let exact = lfd(dir.path(), &["check", "experiments/small.yaml"]);
    assert_eq!(exact.status.code(), Some(1), "{}", text(&exact.stdout));
    assert!(text(&exact.stdout).contains("first divergence at stage `demos`"), "{}", text(&exact.stdout));
}

#[test]
fn broken_lock_files_give_clear_errors() {
    let dir = copy_of("mouse-3");
    let missing = lfd(dir.path(), &["check", "experiments/mouse-3.yaml"]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(
        text(&missing.stderr).contains("cannot read lock file `experiments/mouse-3.lock`"),
        "{}",
        text(&missing.stderr)
    );
    assert_eq!(lfd(dir.path(), &["run", "experiments/mouse-3.yaml"]).status.code(), Some(0));
    let lock = dir.path().join("experiments/mouse-3.lock");
    let good = std::fs::read_to_string(&lock).unwrap();
    // A hash edited by hand into something that is not a hash.
    let first_key = good.lines().find(|l| l.trim_start().starts_with("key: ")).unwrap().to_owned();
    std::fs::write(&lock, good.replacen(&first_key, "    key: not-a-hash", 1)).unwrap();
    let bad = lfd(dir.path(), &["check", "experiments/mouse-3.yaml"]);
    assert_eq!(bad.status.code(), Some(2));
    let err = text(&bad.stderr);
    assert!(err.contains("lock file is invalid") && err.contains("experiments/mouse-3.lock:"), "{err}");
    assert!(err.contains("not a 64-digit hex hash"), "{err}");
    // Truncated in the middle (as by a crash of another tool).
    std::fs::write(&lock, &good[..good.len() / 2]).unwrap();
    let cut = lfd(dir.path(), &["check", "experiments/mouse-3.yaml"]);
    assert_eq!(cut.status.code(), Some(2), "{}", text(&cut.stderr));
    // A valid but wrong output hash is a difference, not a crash.
    let hash_line = good.lines().find(|l| l.trim_start().starts_with("hash: ")).unwrap().to_owned();
    let forged = hash_line.rsplit_once(' ').map(|(a, _)| format!("{a} {}", "0".repeat(64))).unwrap();
    std::fs::write(&lock, good.replacen(&hash_line, &forged, 1)).unwrap();
    let wrong = lfd(dir.path(), &["check", "experiments/mouse-3.yaml"]);
    assert_eq!(wrong.status.code(), Some(1), "{}", text(&wrong.stdout));
}

#[test]
fn diff_markdown_of_two_committed_locks() {
    let here = Path::new(".");
    // An empty artifacts folder, so the output depends on the lock files alone (no cached bytes to compare numbers).
    let empty = tempfile::tempdir().unwrap();
    let artifacts = empty.path().to_str().unwrap();
    let out = lfd(
        here,
        &[
            "--artifacts",
            artifacts,
            "diff",
            "experiments/mouse-3.lock",
            "experiments/mouse-file-moved.lock",
            "--format",
            "markdown",
        ],
    );
    assert_eq!(out.status.code(), Some(1));
    insta::assert_snapshot!("diff_markdown", text(&out.stdout));
    let same = lfd(here, &["diff", "experiments/mouse-3.lock", "experiments/mouse-3.lock"]);
    assert_eq!(same.status.code(), Some(0));
    assert!(text(&same.stdout).contains("every artifact is identical"));
    let json = lfd(here, &["diff", "experiments/mouse-3.lock", "experiments/mouse-4.lock", "--format", "json"]);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(v["differs"], true);
}

#[test]
fn diff_against_a_git_revision() {
    let dir = copy_of("mouse-3");
    let git = |args: &[&str]| {
        let o = Command::new("git").args(args).current_dir(dir.path()).output().unwrap();
        assert!(o.status.success(), "git {args:?}: {}", text(&o.stderr));
    };
    git(&["init", "-q"]);
    git(&["-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "--allow-empty", "-m", "empty"]);
    assert_eq!(lfd(dir.path(), &["run", "experiments/mouse-3.yaml"]).status.code(), Some(0));
    git(&["add", "-A"]);
    git(&["-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "pin"]);
    let unchanged = lfd(dir.path(), &["diff", "--rev", "HEAD", "experiments/mouse-3.yaml"]);
    assert_eq!(unchanged.status.code(), Some(0), "{}{}", text(&unchanged.stdout), text(&unchanged.stderr));
    let path = dir.path().join("experiments/mouse-3.yaml");
    std::fs::write(&path, std::fs::read_to_string(&path).unwrap().replace("file: [0.5, 0.5]", "file: [0.55, 0.5]"))
        .unwrap();
    assert_eq!(lfd(dir.path(), &["run", "experiments/mouse-3.yaml"]).status.code(), Some(0));
    let changed = lfd(dir.path(), &["diff", "--rev", "HEAD", "experiments/mouse-3.yaml", "--format", "markdown"]);
    assert_eq!(changed.status.code(), Some(1));
    let md = text(&changed.stdout);
    assert!(md.contains("| `reproduction` | `objects:"), "{md}");
    assert!(md.contains("reach.file.distance"), "{md}");
    let html = dir.path().join("side.html");
    let with_html =
        lfd(dir.path(), &["diff", "--rev", "HEAD", "experiments/mouse-3.yaml", "--html", html.to_str().unwrap()]);
    assert_eq!(with_html.status.code(), Some(1));
    let page = std::fs::read_to_string(&html).unwrap();
    assert_eq!(page.matches("<svg").count(), 10, "five figures, old and new");
}

/// Replaces the first occurrence of `from` in `text` (it must occur).
fn edit_once(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "`{from}` is not in the lock");
    text.replacen(from, to, 1)
}

#[test]
fn every_recorded_field_of_a_lock_is_checked() {
    let committed = std::fs::read_to_string("experiments/mouse-3.lock").unwrap();
    // The fields to edit, read from the committed lock: a metric value, the gmm key, a file hash, an input hash.
    let value_after = |prefix: &str| -> String {
        let line = committed.lines().find(|l| l.trim_start().starts_with(prefix)).expect(prefix);
        line.trim_start()[prefix.len()..].trim().to_owned()
    };
    let metric = format!("reach.bin.distance: {}", value_after("reach.bin.distance:"));
    let gmm_block = &committed[committed.find("\n  gmm:\n").expect("gmm block")..];
    let key = gmm_block.lines().find_map(|l| l.trim_start().strip_prefix("key: ")).expect("gmm key").to_owned();
    let file_hash = value_after("data/mouse-3/demo-01.csv:");
    let input_hash = value_after("demos: ");
    let flip = |h: &str| format!("{}{}", if h.starts_with('0') { '1' } else { '0' }, &h[1..]);
    let edits: [(&str, &str, String, &str); 5] = [
        ("metric value", &metric, "reach.bin.distance: 0.001".into(), "inline `value`"),
        ("param", "components: 8", "components: 7".into(), "param components: 7 → 8"),
        ("cache key", &key, flip(&key), "does not follow from the recorded"),
        ("file hash", &file_hash, flip(&file_hash), "does not follow from the recorded"),
        ("input hash", &input_hash, flip(&input_hash), "input `demos`"),
    ];
    let dir = copy_of("mouse-3");
    let lock_path = dir.path().join("experiments/mouse-3.lock");
    for (what, from, to, says) in edits {
        std::fs::write(&lock_path, edit_once(&committed, from, &to)).unwrap();
        let check = lfd(dir.path(), &["check", "experiments/mouse-3.yaml"]);
        let out = text(&check.stdout);
        assert_eq!(check.status.code(), Some(1), "{what}: {out}{}", text(&check.stderr));
        assert!(out.contains(says), "{what}: check names the field: {out}");
        // `diff` of the edited lock against the committed one sees the contradiction too.
        let pristine = dir.path().join("pristine.lock");
        std::fs::write(&pristine, &committed).unwrap();
        let diff = lfd(dir.path(), &["diff", lock_path.to_str().unwrap(), pristine.to_str().unwrap()]);
        let dtext = text(&diff.stdout);
        assert_eq!(diff.status.code(), Some(1), "{what}: diff: {dtext}");
    }
    std::fs::write(&lock_path, &committed).unwrap();
    assert_eq!(lfd(dir.path(), &["check", "experiments/mouse-3.yaml"]).status.code(), Some(0));
}

#[test]
fn check_trusts_a_verified_cache_entry_only_where_the_experiment_says_so() {
    let dir = copy_of("mouse-3");
    let file = dir.path().join("experiments/mouse-3.yaml");
    let yaml = std::fs::read_to_string(&file).unwrap().replace("    kind: gmm\n", "    kind: gmm\n    check: trust\n");
    std::fs::write(&file, yaml).unwrap();
    assert_eq!(lfd(dir.path(), &["run", "experiments/mouse-3.yaml"]).status.code(), Some(0));
    let check = lfd(dir.path(), &["check", "experiments/mouse-3.yaml"]);
    let out = text(&check.stdout);
    assert_eq!(check.status.code(), Some(0), "{out}");
    assert!(out.contains("trusted  gmm: a verified cache entry for the same inputs; not recomputed"), "{out}");
    assert!(out.contains("6 of 7 stages recomputed from scratch"), "{out}");
    // A tampered entry is not trusted: it fails verification and the stage is recomputed (and still matches).
    let objects = dir.path().join("artifacts/.cache/objects");
    for shard in std::fs::read_dir(&objects).unwrap() {
        for f in std::fs::read_dir(shard.unwrap().path()).unwrap() {
            let f = f.unwrap().path();
            let mut bytes = std::fs::read(&f).unwrap();
            bytes.push(b' ');
            std::fs::write(&f, bytes).unwrap();
        }
    }
    let check = lfd(dir.path(), &["check", "experiments/mouse-3.yaml"]);
    let out = text(&check.stdout);
    assert_eq!(check.status.code(), Some(0), "{out}");
    assert!(out.contains("trust    gmm: no verified cache entry for these inputs, so it was recomputed"), "{out}");
    assert!(out.contains("7 of 7 stages recomputed from scratch"), "{out}");
}
