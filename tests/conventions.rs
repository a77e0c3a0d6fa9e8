//! Conventions users bring from DVC, Snakemake and Hydra: the seed as an override and a sweep dimension,
//! a comparison table of a sweep, and the run history.

mod common;
use common::{lfd, stderr, stdout};

const SEEDED: &str = "\
name: seeded
seed: 1
stages:
  demos:
    kind: synth_demos
    params: { task: mouse, mouse: { demos: 3 } }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: 30, method: resample }
";

fn project(text: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("exp.yaml"), text).unwrap();
    dir
}

#[test]
fn the_seed_is_an_override_and_a_sweep_dimension() {
    let dir = project(&format!("{SEEDED}matrix:\n  seed: [1, 2, 3]\n"));
    let out = lfd(dir.path(), &["run", "exp.yaml", "-j", "2"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let demos =
        |v: &str| std::fs::read(dir.path().join(format!("artifacts/seeded/seed={v}/demos/demos.json"))).unwrap();
    assert_ne!(demos("1"), demos("2"), "each seed draws its own demos");
    assert_ne!(demos("2"), demos("3"));
    // The variant with the file's seed is the plain run's demos.
    let plain = project(SEEDED);
    assert_eq!(lfd(plain.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    assert_eq!(std::fs::read(plain.path().join("artifacts/seeded/demos/demos.json")).unwrap(), demos("1"));
    // `--set seed=2` equals the sweep's `seed=2` variant, and the lock of the sweep checks.
    let set = lfd(plain.path(), &["run", "exp.yaml", "--set", "seed=2"]);
    assert_eq!(set.status.code(), Some(0), "{}", stderr(&set));
    assert_eq!(std::fs::read(plain.path().join("artifacts/seeded@seed=2/demos/demos.json")).unwrap(), demos("2"));
    let check = lfd(dir.path(), &["check", "exp.yaml"]);
    assert_eq!(check.status.code(), Some(0), "{}", stdout(&check));
    // A bad seed is refused at its place.
    for bad in ["seed=-1", "seed=abc"] {
        let out = lfd(plain.path(), &["validate", "exp.yaml", "--set", bad]);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        assert!(stderr(&out).contains("--> --set:1:6"), "{bad}: {}", stderr(&out));
    }
}

const SWEEP: &str = "\
name: sweep
seed: 3
stages:
  demos:
    kind: synth_demos
    params: { task: mouse, mouse: { demos: 4 } }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: 60, method: resample }
  constraints:
    kind: task_constraints
    inputs: { demos: aligned/demos }
    params: { objects: [file, bin] }
  gmm:
    kind: gmm
    inputs: { constraints: constraints/constraints }
    params: { components: 3 }
  gmr:
    kind: gmr
    inputs: { model: gmm/model }
    params: { samples: 60 }
  reproduction:
    kind: reproduce
    inputs: { regression: gmr/regression }
    params: { start: [0.15, 0.3], objects: { file: [0.5, 0.5], bin: [0.85, 0.8] } }
matrix:
  seed: [1, 2]
  gmm.components: [2, 3]
";

#[test]
fn a_sweep_reads_as_a_table_and_runs_have_a_history() {
    let dir = project(SWEEP);
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let csv = lfd(dir.path(), &["table", "exp.yaml", "--format", "csv"]);
    assert_eq!(csv.status.code(), Some(0), "{}", stderr(&csv));
    let text = stdout(&csv);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 5, "a header and one row per variant: {text}");
    assert!(lines[0].starts_with("seed,gmm.components,reproduction/metrics."), "{}", lines[0]);
    assert!(lines[1].starts_with("1,2,") && lines[4].starts_with("2,3,"), "{text}");
    // Every row has every metric, and the metrics differ between variants.
    assert!(lines.iter().all(|l| l.split(',').count() == lines[0].split(',').count()));
    assert_ne!(lines[1].split_once(",2,").unwrap().1, lines[3].split_once(",2,").unwrap().1);
    let md = stdout(&lfd(dir.path(), &["table", "exp.yaml", "--format", "markdown"]));
    assert!(md.starts_with("| seed | gmm.components |"), "{md}");
    // The history lists both runs, the override run with its override.
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml", "--set", "aligned.samples=50"]).status.code(), Some(0));
    let runs = stdout(&lfd(dir.path(), &["runs", "exp.yaml"]));
    assert_eq!(runs.lines().count(), 3, "{runs}");
    assert!(runs.lines().nth(1).unwrap().contains("aligned.samples=50"), "newest first: {runs}");
}

#[test]
fn a_reproduction_that_misses_its_target_still_gets_its_figures_and_the_report_says_so() {
    let dir = common::project();
    let mouse = std::fs::read_to_string("experiments/mouse-3.yaml").unwrap();
    let exp = mouse.replace("data/mouse-3/*.csv", "data/*.csv").replace("components: 8", "components: 6");
    std::fs::write(dir.path().join("miss.yaml"), exp).unwrap();
    let out = lfd(dir.path(), &["run", "miss.yaml", "-j", "1"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("FAILED  reproduction  (its outputs are kept"), "{err}");
    assert!(err.contains("ran     figures"), "{err}");
    let base = dir.path().join("artifacts/mouse-3");
    assert!(base.join("figures/reproduction.svg").exists(), "the missed trajectory is drawn");
    assert!(base.join("reproduction/trajectory.json").exists());
    let report = std::fs::read_to_string(base.join("report.html")).unwrap();
    assert!(report.contains("check-failed") && report.contains("misses `start`"), "the report marks the failure");
    assert!(!dir.path().join("miss.lock").exists(), "a failed run writes no lock file");
    // The failed check is never cached: a rerun checks again (and fails again); the figures are cached.
    let again = lfd(dir.path(), &["run", "miss.yaml", "-j", "1"]);
    assert_eq!(again.status.code(), Some(1));
    assert!(
        stderr(&again).contains("FAILED  reproduction") && stderr(&again).contains("cached  figures"),
        "{}",
        stderr(&again)
    );
}

#[test]
fn a_mixture_fits_plain_demos_without_a_fake_object() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("data")).unwrap();
    for entry in std::fs::read_dir("experiments/data/mouse-3").unwrap() {
        let p = entry.unwrap().path();
        // Only time and position: the columns a plain recording has.
        let text = std::fs::read_to_string(&p).unwrap();
        let plain: String = text.lines().map(|l| l.split(',').take(3).collect::<Vec<_>>().join(",") + "\n").collect();
        std::fs::write(dir.path().join("data").join(p.file_name().unwrap()), plain).unwrap();
    }
    let exp = "\
stages:
  demos:
    kind: load_demos
    params: { files: data/*.csv }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: 100, method: resample }
  constraints:
    kind: task_constraints
    inputs: { demos: aligned/demos }
    params: { objects: [], include_start: false, include_world: true }
  gmm:
    kind: gmm
    inputs: { constraints: constraints/constraints }
    params: { components: 4 }
  gmr:
    kind: gmr
    inputs: { model: gmm/model }
  reproduction:
    kind: reproduce
    inputs: { regression: gmr/regression }
    params: { objects: {} }
";
    std::fs::write(dir.path().join("plain.yaml"), exp).unwrap();
    let out = lfd(dir.path(), &["run", "plain.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let metrics: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("artifacts/plain/reproduction/metrics.json")).unwrap())
            .unwrap();
    // One frame: the reproduction is that frame's regression, so it meets its own prediction exactly.
    assert!(metrics["values"]["reach.world.distance"].as_f64().unwrap() < 1e-12, "{metrics}");
    assert!(metrics["values"]["path_length"].as_f64().unwrap() > 0.5, "{metrics}");
}

#[test]
fn the_report_of_a_sweep_opens_with_its_table_and_shows_model_selection() {
    let dir = project(SWEEP);
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    let report = std::fs::read_to_string(dir.path().join("artifacts/sweep/report.html")).unwrap();
    let sweep = report.find("<h2>Sweep: 4 variants</h2>").expect("a sweep table");
    let figures = report.find("<h2>Metrics</h2>").expect("metrics");
    assert!(sweep < figures, "the table comes first");
    assert!(report.contains("<th>seed</th><th>gmm.components</th>"), "params are columns");
    assert!(report.contains("<h2>Model selection: gmm [seed=1,gmm.components=2]</h2>"), "chosen K per fit");
    assert!(report.contains("<th>K chosen</th>"));
}

#[test]
fn the_run_history_records_the_git_commit() {
    let dir = common::project();
    let git = |args: &[&str]| {
        let ok = std::process::Command::new("git")
            .args(["-c", "user.name=t", "-c", "user.email=t@example.com"])
            .args(args)
            .current_dir(dir.path())
            .output()
            .unwrap()
            .status
            .success();
        assert!(ok, "git {args:?}");
    };
    git(&["init", "-q", "-b", "main"]);
    git(&["add", "."]);
    git(&["commit", "-q", "-m", "data"]);
    git(&["pack-refs", "--all"]);
    let head = std::process::Command::new("git").args(["rev-parse", "HEAD"]).current_dir(dir.path()).output().unwrap();
    let head = String::from_utf8(head.stdout).unwrap().trim().to_owned();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    let runs = stdout(&lfd(dir.path(), &["runs", "exp.yaml"]));
    assert!(runs.contains(&head[..10]), "{runs}");
}

#[test]
fn show_summary_of_a_model_gives_the_chosen_k_and_every_candidate() {
    let exp = SWEEP.split("matrix:").next().unwrap().replace("components: 3", "components: [2, 3]");
    let dir = project(&exp);
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    let out = lfd(dir.path(), &["show", "exp.yaml", "gmm/model", "--summary"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(text.contains("frame `file`: K = "), "{text}");
    // Three frames (start, file, bin), two candidates each, one of them marked as chosen.
    let rows: Vec<&str> =
        text.lines().filter(|l| l.starts_with("  ") && l.trim_start().starts_with(['*', '2', '3'])).collect();
    assert_eq!(rows.len(), 6, "{text}");
    assert_eq!(rows.iter().filter(|l| l.trim_start().starts_with('*')).count(), 3, "{text}");
}

#[test]
fn a_model_fitted_here_or_loaded_from_a_file_is_scored_on_data() {
    let exp = "\
stages:
  demos:
    kind: load_demos
    params: { files: data/*.csv }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: 80, method: resample }
  constraints:
    kind: task_constraints
    inputs: { demos: aligned/demos }
  gmm:
    kind: gmm
    inputs: { constraints: constraints/constraints }
    params: { components: 3 }
  scored:
    kind: score
    inputs: { model: gmm/model, constraints: constraints/constraints }
";
    let dir = common::project();
    std::fs::write(dir.path().join("fit.yaml"), exp).unwrap();
    let out = lfd(dir.path(), &["run", "fit.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let read =
        |p: &str| -> serde_json::Value { serde_json::from_slice(&std::fs::read(dir.path().join(p)).unwrap()).unwrap() };
    let model = read("artifacts/fit/gmm/model.json");
    let metrics = read("artifacts/fit/scored/metrics.json");
    // Scoring the fitted model on its own training data gives the fit's log-likelihood.
    for frame in model["frames"].as_array().unwrap() {
        let name = frame["name"].as_str().unwrap();
        let fitted = frame["fit"]["log_likelihood"].as_f64().unwrap();
        let scored = metrics["values"][format!("{name}.log_likelihood")].as_f64().unwrap();
        assert!((fitted - scored).abs() <= 1e-9 * fitted.abs().max(1.0), "{name}: fit {fitted}, score {scored}");
    }
    // The same model read back by `load_gmm` scores the same.
    std::fs::create_dir(dir.path().join("models")).unwrap();
    std::fs::copy(dir.path().join("artifacts/fit/gmm/model.json"), dir.path().join("models/m.json")).unwrap();
    let loaded = exp.replace(
        "    kind: gmm\n    inputs: { constraints: constraints/constraints }\n    params: { components: 3 }",
        "    kind: load_gmm\n    params: { file: models/m.json }",
    );
    std::fs::write(dir.path().join("loaded.yaml"), loaded.replace("stages:", "name: loaded\nstages:")).unwrap();
    let out = lfd(dir.path(), &["run", "loaded.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert_eq!(read("artifacts/loaded/scored/metrics.json"), metrics);
}

#[test]
fn warnings_of_a_fit_reach_the_terminal_the_run_record_and_the_report_also_from_the_cache() {
    let text = SWEEP
        .split("matrix:")
        .next()
        .unwrap()
        .replace("params: { components: 3 }", "params: { components: 3, max_iter: 1 }");
    let dir = project(&text);
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let warning = "EM did not converge within 1 iterations";
    assert!(stderr(&out).contains(&format!("warning: stage `gmm`: frame `start`: {warning}")), "{}", stderr(&out));
    let again = lfd(dir.path(), &["run", "exp.yaml"]);
    assert!(stderr(&again).contains("cached  gmm"), "{}", stderr(&again));
    let record = std::fs::read_to_string(dir.path().join("artifacts/runs/sweep/latest.json")).unwrap();
    assert!(record.contains(warning), "a cache hit keeps the warnings in the record");
    let report = std::fs::read_to_string(dir.path().join("artifacts/sweep/report.html")).unwrap();
    assert!(report.contains("<h2>Warnings</h2>") && report.contains(warning));
}

#[test]
fn a_second_file_with_the_same_name_is_warned_about() {
    let dir = project(SEEDED);
    std::fs::write(dir.path().join("copy.yaml"), SEEDED).unwrap();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    let again = lfd(dir.path(), &["run", "exp.yaml"]);
    assert!(!stderr(&again).contains("another experiment file"), "{}", stderr(&again));
    let other = lfd(dir.path(), &["run", "copy.yaml"]);
    assert!(
        stderr(&other).contains("holds the results of `exp.yaml`, another experiment file with the same `name:`"),
        "{}",
        stderr(&other)
    );
}

#[test]
fn files_take_several_globs_and_exclusions_for_leaving_a_demo_out() {
    let dir = common::project();
    let names = |dir: &std::path::Path| {
        let v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("artifacts/loo/demos/demos.json")).unwrap()).unwrap();
        v["demos"].as_array().unwrap().iter().map(|d| d["name"].as_str().unwrap().to_owned()).collect::<Vec<_>>()
    };
    let exp = |files: &str| format!("name: loo\nstages:\n  demos:\n    kind: load_demos\n    params: {{ {files} }}\n");
    let files: Vec<String> = {
        let mut f: Vec<String> = std::fs::read_dir(dir.path().join("data"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        f.sort();
        f
    };
    std::fs::write(dir.path().join("loo.yaml"), exp(&format!("files: data/*.csv, exclude: [data/{}]", files[1])))
        .unwrap();
    let out = lfd(dir.path(), &["run", "loo.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert_eq!(names(dir.path()).len(), files.len() - 1, "one demo held out");
    // Two globs that match the same file read it once.
    std::fs::write(dir.path().join("loo.yaml"), exp(&format!("files: [data/{}, data/*.csv]", files[0]))).unwrap();
    assert_eq!(lfd(dir.path(), &["run", "loo.yaml"]).status.code(), Some(0));
    assert_eq!(names(dir.path()).len(), files.len());
    // Excluding everything is an error that says so.
    std::fs::write(dir.path().join("loo.yaml"), exp("files: data/*.csv, exclude: [\"data/*\"]")).unwrap();
    let out = lfd(dir.path(), &["run", "loo.yaml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("every file that `data/*.csv` matches is excluded"), "{}", stderr(&out));
}

#[test]
fn an_experiment_may_be_named_without_its_path() {
    let dir = common::project();
    std::fs::create_dir(dir.path().join("experiments")).unwrap();
    std::fs::rename(dir.path().join("exp.yaml"), dir.path().join("experiments/exp.yaml")).unwrap();
    std::fs::rename(dir.path().join("data"), dir.path().join("experiments/data")).unwrap();
    let out = lfd(dir.path(), &["run", "exp"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let shown = lfd(dir.path(), &["show", "exp"]);
    assert!(stdout(&shown).contains("aligned/demos"), "{}", stdout(&shown));
    assert_eq!(lfd(dir.path(), &["show", "nosuch"]).status.code(), Some(3));
}
