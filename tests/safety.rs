//! Running on someone else's branch: lfd never reads outside the project, never writes or deletes through a link
//! it did not create, and never deletes a file it cannot prove it made.
#![cfg(unix)]

mod common;
use common::{files, lfd, project, project_in, stderr, stdout};
use std::os::unix::fs::symlink;

#[test]
fn gc_never_follows_a_linked_shard_or_cache() {
    let dir = project();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    let data_before = files(&dir.path().join("data"));
    // A shard folder that links to the demo data: its files are not cache-shaped and must stay.
    symlink(dir.path().join("data"), dir.path().join("artifacts/.cache/objects/ab")).unwrap();
    symlink(dir.path().join("data"), dir.path().join("artifacts/.cache/entries/cd")).unwrap();
    let out = lfd(dir.path(), &["gc"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert_eq!(files(&dir.path().join("data")), data_before);
    assert!(stderr(&out).contains("not cache-shaped"), "{}", stderr(&out));
    // The whole cache folder a link: refused with exit 2, nothing deleted.
    let elsewhere = tempfile::tempdir().unwrap();
    std::fs::write(elsewhere.path().join("notes.txt"), "mine").unwrap();
    std::fs::create_dir_all(elsewhere.path().join("objects/aa")).unwrap();
    std::fs::write(elsewhere.path().join("objects/aa/aa"), "mine").unwrap();
    std::fs::remove_dir_all(dir.path().join("artifacts/.cache")).unwrap();
    symlink(elsewhere.path(), dir.path().join("artifacts/.cache")).unwrap();
    let out = lfd(dir.path(), &["gc"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("artifacts/.cache` is a symbolic link"), "{}", stderr(&out));
    assert_eq!(files(elsewhere.path()).len(), 2);
}

#[test]
fn gc_deletes_only_files_that_are_cache_shaped_by_name_and_content() {
    let dir = project();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    let shard = dir.path().join("artifacts/.cache/objects/00");
    std::fs::create_dir_all(&shard).unwrap();
    // Named like a blob, but the bytes do not hash to the name: not lfd's, kept.
    let fake = shard.join(format!("00{}", "1".repeat(62)));
    std::fs::write(&fake, "user data").unwrap();
    std::fs::write(shard.join("README"), "user notes").unwrap();
    assert_eq!(lfd(dir.path(), &["gc"]).status.code(), Some(0));
    assert!(fake.exists() && shard.join("README").exists());
}

#[test]
fn run_refuses_to_write_through_planted_links() {
    for planted in ["artifacts/demo/aligned", "artifacts/runs/demo", "artifacts/demo"] {
        let dir = project();
        let outside = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join(planted).parent().unwrap()).unwrap();
        symlink(outside.path(), dir.path().join(planted)).unwrap();
        let out = lfd(dir.path(), &["run", "exp.yaml", "-j", "1"]);
        assert_eq!(out.status.code(), Some(2), "{planted}: {}", stderr(&out));
        assert!(stderr(&out).contains("is a symbolic link"), "{planted}: {}", stderr(&out));
        assert!(files(outside.path()).is_empty(), "{planted}: nothing written through the link");
    }
    // The artifacts folder itself a link.
    let dir = project();
    let outside = tempfile::tempdir().unwrap();
    symlink(outside.path(), dir.path().join("artifacts")).unwrap();
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(files(outside.path()).is_empty());
}

#[test]
fn file_patterns_cannot_leave_the_project() {
    let dir = tempfile::tempdir().unwrap();
    let proj = dir.path().join("proj");
    project_in(&proj);
    std::fs::write(proj.join("lfd.toml"), "").unwrap();
    std::fs::create_dir(dir.path().join("outside")).unwrap();
    std::fs::copy(proj.join("data/demo-01.csv"), dir.path().join("outside/secret.csv")).unwrap();
    for (pattern, says) in [
        ("../outside/*.csv", "leaves the project root"),
        ("../../../../../../etc/passwd", "leaves the project root"),
        ("data/../../outside/secret.csv", "leaves the project root"),
        ("/etc/passwd", "absolute path"),
        ("data/[*.csv", "not a valid glob"),
    ] {
        let exp = common::EXPERIMENT.replace("data/*.csv", &format!("\"{pattern}\""));
        std::fs::write(proj.join("bad.yaml"), exp).unwrap();
        let out = lfd(&proj, &["validate", "bad.yaml"]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{pattern}: {err}");
        assert!(err.contains(says), "{pattern}: {err}");
        assert!(err.contains("--> bad.yaml:6:"), "{pattern} points at the YAML: {err}");
        assert_eq!(lfd(&proj, &["run", "bad.yaml"]).status.code(), Some(2), "{pattern}");
    }
    // Explicitly allowed: then it reads.
    let exp = common::EXPERIMENT.replace("data/*.csv", "../outside/*.csv");
    std::fs::write(proj.join("allowed.yaml"), exp).unwrap();
    let out = lfd(&proj, &["run", "allowed.yaml", "--allow-read", "../outside"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
}

#[test]
fn links_in_data_that_leave_dangle_or_loop_are_errors_not_skipped() {
    let outside = tempfile::tempdir().unwrap();
    std::fs::write(outside.path().join("secret.csv"), "t,x,y\n0,1,2\n1,1,2\n").unwrap();
    for (name, target) in [
        ("zz-outside.csv", outside.path().join("secret.csv")),
        ("zz-dangling.csv", outside.path().join("missing.csv")),
        ("zz-loop.csv", std::path::PathBuf::from("zz-loop.csv")),
    ] {
        let dir = project();
        symlink(&target, dir.path().join("data").join(name)).unwrap();
        let out = lfd(dir.path(), &["run", "exp.yaml"]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(name), "{name}: {err}");
        assert!(!dir.path().join("artifacts/demo/demos/demos.json").exists(), "{name}: no partial result");
    }
    // A link that stays inside the project is fine.
    let dir = project();
    symlink(dir.path().join("data/demo-01.csv"), dir.path().join("data/demo-09.csv")).unwrap();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
}

#[test]
fn run_never_deletes_a_users_file_named_like_a_temp_file() {
    let dir = project();
    let keep = [".tmp-999999-notes.txt", ".lfd-tmp-999999-0-notes.txt", ".lfd-tmp-999999-0-other.lock"];
    for name in keep {
        std::fs::write(dir.path().join(name), "mine").unwrap();
    }
    // What a run killed while writing this experiment's lock file leaves: lfd's own, removed.
    std::fs::write(dir.path().join(".lfd-tmp-4294967295-0-exp.lock"), "half").unwrap();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    for name in keep {
        assert!(dir.path().join(name).exists(), "{name}");
    }
    assert!(!dir.path().join(".lfd-tmp-4294967295-0-exp.lock").exists());
}

#[test]
fn clean_removes_only_what_lfd_wrote() {
    let dir = project();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    std::fs::write(dir.path().join("artifacts/demo/aligned/my-notes.txt"), "mine").unwrap();
    let out = lfd(dir.path(), &["clean", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(stderr(&out).contains("left 1 files that lfd did not write"), "{}", stderr(&out));
    assert!(dir.path().join("artifacts/demo/aligned/my-notes.txt").exists());
    assert!(!dir.path().join("artifacts/demo/aligned/demos.json").exists());
    assert!(!dir.path().join("artifacts/runs/demo").exists());
    // The outputs folder a link: refused, the target untouched.
    let outside = tempfile::tempdir().unwrap();
    std::fs::write(outside.path().join("report.html"), "mine").unwrap();
    std::fs::remove_dir_all(dir.path().join("artifacts/demo")).unwrap();
    symlink(outside.path(), dir.path().join("artifacts/demo")).unwrap();
    let out = lfd(dir.path(), &["clean", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(outside.path().join("report.html").exists());
    let _ = stdout(&out);
}

/// Runs lfd with stdout and stderr connected to pipes whose read ends are closed at once, as `| head -0` does.
fn with_closed_pipes(dir: &std::path::Path, args: &[&str]) -> Option<i32> {
    use std::process::{Command, Stdio};
    let mut child = Command::new(env!("CARGO_BIN_EXE_lfd"))
        .args(args)
        .current_dir(dir)
        .env_remove("LFD_ARTIFACTS")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    drop(child.stderr.take());
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status.code();
        }
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            panic!("`lfd {}` hangs with closed output pipes", args.join(" "));
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
fn closed_output_pipes_never_hang_or_panic() {
    let dir = project();
    // Computing, then all cached, with several workers: the run finishes and exits 0.
    for _ in 0..2 {
        assert_eq!(with_closed_pipes(dir.path(), &["run", "exp.yaml", "-j", "4"]), Some(0));
        assert!(dir.path().join("artifacts/demo/aligned/demos.json").exists());
        assert!(dir.path().join("exp.lock").exists());
    }
    for args in [
        &["show", "exp.yaml", "demos/demos"][..],
        &["dag", "exp.yaml"],
        &["stages"],
        &["schema"],
        &["validate", "exp.yaml"],
        &["gc", "--dry-run"],
    ] {
        let code = with_closed_pipes(dir.path(), args);
        assert_eq!(code, Some(0), "`lfd {}`", args.join(" "));
    }
    // A failing run keeps its exit code.
    std::fs::write(dir.path().join("data/demo-02.csv"), "t,x,y\n0,1\n").unwrap();
    assert_eq!(with_closed_pipes(dir.path(), &["run", "exp.yaml", "-j", "2"]), Some(2));
}

fn samples_in(path: &std::path::Path) -> usize {
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    v["demos"][0]["time_secs"].as_array().unwrap().len()
}

#[test]
fn runs_with_different_overrides_never_mix_and_a_failed_run_leaves_no_stale_outputs() {
    let dir = project();
    for _ in 0..3 {
        let spawn = |set: &str| {
            std::process::Command::new(env!("CARGO_BIN_EXE_lfd"))
                .args(["run", "exp.yaml", "-j", "1", "--set", set])
                .current_dir(dir.path())
                .env_remove("LFD_ARTIFACTS")
                .stderr(std::process::Stdio::null())
                .spawn()
                .unwrap()
        };
        let (mut a, mut b) = (spawn("aligned.samples=50"), spawn("aligned.samples=70"));
        assert!(a.wait().unwrap().success() && b.wait().unwrap().success());
        assert_eq!(samples_in(&dir.path().join("artifacts/demo@aligned.samples=50/aligned/demos.json")), 50);
        assert_eq!(samples_in(&dir.path().join("artifacts/demo@aligned.samples=70/aligned/demos.json")), 70);
        assert!(!dir.path().join("artifacts/demo").exists(), "the committed configuration's folder is untouched");
    }
    // A run that fails removes the outputs of the stages it could not finish, instead of leaving older ones.
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    assert!(dir.path().join("artifacts/demo/aligned/demos.json").exists());
    std::fs::write(dir.path().join("data/demo-02.csv"), "t,x,y\n0,1\n").unwrap();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(2));
    assert!(!dir.path().join("artifacts/demo/aligned/demos.json").exists());
    assert!(!dir.path().join("artifacts/demo/demos/demos.json").exists());
}

#[test]
fn status_reports_a_corrupt_run_record() {
    let dir = project();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    std::fs::write(dir.path().join("artifacts/runs/demo/latest.json"), "{ trunc").unwrap();
    let out = lfd(dir.path(), &["status", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("run record is unreadable"), "{}", stderr(&out));
    assert!(!stdout(&out).contains("everything is up to date"), "{}", stdout(&out));
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    assert_eq!(lfd(dir.path(), &["status", "exp.yaml"]).status.code(), Some(0));
}

#[test]
fn run_racing_clean_never_fails() {
    let dir = project();
    for _ in 0..10 {
        let mut run = std::process::Command::new(env!("CARGO_BIN_EXE_lfd"))
            .args(["run", "exp.yaml", "-j", "2"])
            .current_dir(dir.path())
            .env_remove("LFD_ARTIFACTS")
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let clean = lfd(dir.path(), &["clean", "exp.yaml"]);
        assert!(matches!(clean.status.code(), Some(0)), "{}", stderr(&clean));
        let status = run.wait().unwrap();
        let mut err = String::new();
        std::io::Read::read_to_string(run.stderr.as_mut().unwrap(), &mut err).unwrap();
        assert_eq!(status.code(), Some(0), "{err}");
    }
}

#[test]
fn a_run_sweeps_the_stale_temp_files_of_killed_runs_in_its_own_folders() {
    let dir = project();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    let dead = ".lfd-tmp-4294967295-0-demos.json";
    let planted =
        [dir.path().join("artifacts/demo/demos").join(dead), dir.path().join("artifacts/runs/demo").join(dead)];
    for p in &planted {
        std::fs::write(p, "half").unwrap();
    }
    // A live writer's temp file (this process) is not stale and stays.
    let live = dir.path().join("artifacts/demo").join(format!(".lfd-tmp-{}-0-x.json", std::process::id()));
    std::fs::write(&live, "writing").unwrap();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    for p in &planted {
        assert!(!p.exists(), "{}", p.display());
    }
    assert!(live.exists());
}

#[test]
fn results_do_not_depend_on_the_folder_lfd_is_started_from() {
    let project = project();
    std::fs::write(project.path().join("lfd.toml"), "").unwrap();
    std::fs::create_dir(project.path().join("experiments")).unwrap();
    std::fs::rename(project.path().join("exp.yaml"), project.path().join("experiments/exp.yaml")).unwrap();
    let exp = std::fs::read_to_string(project.path().join("experiments/exp.yaml")).unwrap();
    std::fs::write(project.path().join("experiments/exp.yaml"), exp.replace("data/*.csv", "../data/*.csv")).unwrap();
    let elsewhere = tempfile::tempdir().unwrap();
    let file = project.path().join("experiments/exp.yaml");
    let file = file.to_str().unwrap();
    let out = lfd(elsewhere.path(), &["run", file]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(project.path().join("artifacts/demo/aligned/demos.json").exists(), "outputs go to the project root");
    assert!(!elsewhere.path().join("artifacts").exists(), "nothing is written where lfd was started");
    // From the project's subfolder and from elsewhere, the same results are found.
    for cwd in [elsewhere.path(), &project.path().join("experiments"), project.path()] {
        let show = lfd(cwd, &["show", file, "aligned/demos", "--summary"]);
        assert_eq!(show.status.code(), Some(0), "from {}: {}", cwd.display(), stderr(&show));
        let status = lfd(cwd, &["status", file]);
        assert!(stdout(&status).contains("everything is up to date"), "from {}: {}", cwd.display(), stdout(&status));
    }
}
