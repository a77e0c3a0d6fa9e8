//! The shipped experiments run end to end, and their reproductions reach the new objects within stated distances.

use pipeline::exec::{Outcome, RunOptions, Workspace, execute};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// Runs an experiment into a temp workspace and returns every `reproduce` metrics map by variant name.
fn metrics(file: &str) -> BTreeMap<String, BTreeMap<String, f64>> {
    runs(file).into_iter().map(|(k, (m, _))| (k, m)).collect()
}

/// Metrics and trajectory of every `reproduce` instance, by variant name.
fn runs(file: &str) -> BTreeMap<String, (BTreeMap<String, f64>, serde_json::Value)> {
    let registry = stages::registry();
    let plan = pipeline::load(Path::new(file), &[], &registry).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let ws = Workspace::new(dir.path());
    let report = execute(&plan, &ws, &RunOptions::new(2, Arc::new(AtomicBool::new(false))), &pipeline::exec::Quiet);
    for (i, o) in report.outcomes.iter().enumerate() {
        if let Outcome::Failed(e) = o {
            panic!("{file}: stage {} failed: {}", plan.label(petgraph_index(i)), e.message);
        }
    }
    let mut out = BTreeMap::new();
    for node in plan.order() {
        let n = &plan.graph[node];
        if n.stage.kind() != "reproduce" {
            continue;
        }
        let Outcome::Done(d) = &report.outcomes[node.index()] else { panic!("not done") };
        let blob = |i: usize| ws.cache.object(&d.outputs[i].hash).unwrap().unwrap();
        let m: serde_json::Value = serde_json::from_slice(&blob(1)).unwrap();
        let values: BTreeMap<String, f64> = serde_json::from_value(m["values"].clone()).unwrap();
        let traj: serde_json::Value = serde_json::from_slice(&blob(0)).unwrap();
        for &v in &n.variants {
            out.insert(plan.variants[v].name.clone(), (values.clone(), traj.clone()));
        }
    }
    out
}

fn petgraph_index(i: usize) -> pipeline::plan::NodeIndex {
    pipeline::plan::NodeIndex::new(i)
}

#[test]
fn mouse_reproductions_pass_the_new_file_and_bin() {
    for file in ["experiments/mouse-3.yaml", "experiments/mouse-4.yaml"] {
        let m = &metrics(file)[""];
        for object in ["start", "file", "bin"] {
            let d = m[&format!("reach.{object}.distance")];
            assert!(d < 0.02, "{file}: {object} missed by {d}");
        }
    }
}

#[test]
fn moved_objects_are_followed() {
    // The file moves to (0.45, 0.25) at 0.5 s; at its reach time the trajectory is there, not at the old place.
    let m = &metrics("experiments/mouse-file-moved.yaml")[""];
    assert!(m["reach.file.distance"] < 0.02, "{m:?}");
    let bin = &metrics("experiments/mouse-bin-moved.yaml")[""];
    assert!(bin["reach.bin.distance"] < 0.05, "{bin:?}");
}

#[test]
fn more_components_reach_better_on_the_mouse_task() {
    let sweep = metrics("experiments/mouse-k-sweep.yaml");
    assert_eq!(sweep.len(), 3);
    let worst =
        |k: &str| ["start", "file", "bin"].iter().map(|o| sweep[k][&format!("reach.{o}.distance")]).fold(0.0, f64::max);
    assert!(worst("gmm.components=8") < worst("gmm.components=3"));
    assert!(worst("gmm.components=3") < worst("gmm.components=2"));
}

#[test]
fn obstacle_reproduction_reaches_the_goal_and_clears_the_new_obstacle() {
    let (m, traj) = &runs("experiments/obstacle.yaml")[""];
    assert!(m["reach.goal.distance"] < 0.02, "{m:?}");
    assert!(m["reach.start.distance"] < 0.02, "{m:?}");
    // The new obstacle's top is at (0.4305, 0.3430): where the path crosses that x it must be above the top.
    let mean: Vec<Vec<f64>> = serde_json::from_value(traj["mean"].clone()).unwrap();
    let crossing =
        mean.windows(2).find(|w| w[0][0] <= 0.4305 && w[1][0] > 0.4305).expect("the path passes the obstacle");
    assert!(crossing[0][1] > 0.3430, "passes at height {} under the top 0.343", crossing[0][1]);
}

/// The README's table of reach over demo seeds is what `mouse-seeds`'s lock file holds (CI recomputes the lock).
#[test]
fn the_seed_table_in_the_readme_is_the_locked_result() {
    let lock = pipeline::lock::read(Path::new("experiments/mouse-seeds.lock")).unwrap();
    let mut worst: BTreeMap<(u32, String), Vec<(f64, u32)>> = BTreeMap::new();
    for (label, s) in lock.stages.iter().filter(|(l, _)| l.starts_with("reproduction [")) {
        // `reproduction [seed=S,demos.mouse.demos=N,gmm.components=K]`, K a number or a list.
        let inner = label.trim_start_matches("reproduction [").strip_suffix(']').unwrap();
        let (head, k) = inner.split_once(",gmm.components=").unwrap();
        let vars: BTreeMap<&str, u32> =
            head.split(',').map(|kv| kv.split_once('=').map(|(k, v)| (k, v.parse().unwrap())).unwrap()).collect();
        let k = if k.starts_with('[') {
            "chosen from 4, 8, 12, 16 by held-out reproduction".to_owned()
        } else {
            k.to_owned()
        };
        let values = &s.outputs["metrics"].value.as_ref().unwrap()["values"];
        let w = ["start", "file", "bin"]
            .iter()
            .map(|o| values[format!("reach.{o}.distance")].as_f64().unwrap())
            .fold(0.0, f64::max);
        worst.entry((vars["demos.mouse.demos"], k)).or_default().push((w, vars["seed"]));
    }
    let readme = std::fs::read_to_string("README.md").unwrap();
    assert_eq!(worst.len(), 9);
    for ((demos, k), mut ws) in worst {
        assert_eq!(ws.len(), 10);
        ws.sort_by(|a, b| a.0.total_cmp(&b.0));
        let median = f64::midpoint(ws[4].0, ws[5].0);
        let (top, seed) = ws[9];
        let within = ws.iter().filter(|w| w.0 <= 0.02).count();
        let row = format!("| {demos} | {k} | {median:.3} | {top:.3} ({seed}) | {within} of 10 |");
        assert!(readme.contains(&row), "README lacks `{row}`");
    }
}

/// The README's comparison of the 2007 structure with task-parameterized GMM is what `tp-seeds`'s lock holds.
#[test]
fn the_structure_comparison_in_the_readme_is_the_locked_result() {
    let lock = pipeline::lock::read(Path::new("experiments/tp-seeds.lock")).unwrap();
    let mut worst: BTreeMap<(usize, u32, String), Vec<(f64, u32)>> = BTreeMap::new();
    let stages = ["reproduction", "file_moved", "bin_moved"];
    for (label, s) in &lock.stages {
        // `STAGE [seed=S,demos.mouse.demos=N,gmm.structure=X]`
        let Some((stage, inner)) = label.split_once(" [") else { continue };
        let Some(at) = stages.iter().position(|x| *x == stage) else { continue };
        let vars: BTreeMap<&str, &str> =
            inner.trim_end_matches(']').split(',').map(|kv| kv.split_once('=').unwrap()).collect();
        let values = &s.outputs["metrics"].value.as_ref().unwrap()["values"];
        let w = ["start", "file", "bin"]
            .iter()
            .map(|o| values[format!("reach.{o}.distance")].as_f64().unwrap())
            .fold(0.0, f64::max);
        let key = (at, vars["demos.mouse.demos"].parse().unwrap(), vars["gmm.structure"].to_owned());
        worst.entry(key).or_default().push((w, vars["seed"].parse().unwrap()));
    }
    let readme = std::fs::read_to_string("README.md").unwrap();
    assert_eq!(worst.len(), 18);
    let mut missing = Vec::new();
    for ((at, demos, structure), mut ws) in worst {
        assert_eq!(ws.len(), 10);
        ws.sort_by(|a, b| a.0.total_cmp(&b.0));
        let median = f64::midpoint(ws[4].0, ws[5].0);
        let (top, seed) = ws[9];
        let within = ws.iter().filter(|w| w.0 <= 0.02).count();
        let row =
            format!("| `{}` | {demos} | {structure} | {median:.3} | {top:.3} ({seed}) | {within} of 10 |", stages[at]);
        if !readme.contains(&row) {
            missing.push(row);
        }
    }
    assert!(missing.is_empty(), "README lacks:\n{}", missing.join("\n"));
}

/// The README's smoothing numbers for `obstacle` are the locked metrics (CI recomputes the lock).
#[test]
fn smoothing_the_obstacle_reproduction_removes_its_jags_and_keeps_to_it() {
    let lock = pipeline::lock::read(Path::new("experiments/obstacle.lock")).unwrap();
    let v = &lock.stages["smoothed"].outputs["metrics"].value.as_ref().unwrap()["values"];
    let get = |k: &str| v[k].as_f64().unwrap();
    assert_eq!(get("bounds_hold"), 1.0);
    assert!(get("before.mean_squared_jerk") > 30.0 * get("after.mean_squared_jerk"));

    assert!(get("tracking.max_distance") < 0.012);
    assert!(get("start.distance") < 1e-9);
    let readme = std::fs::read_to_string("README.md").unwrap();
    let claim = format!(
        "mean squared jerk {} → {}, largest turn {:.1}° → {:.1}°, tracking within {:.3};",
        thousands(get("before.mean_squared_jerk")),
        thousands(get("after.mean_squared_jerk")),
        get("before.max_turn_deg"),
        get("after.max_turn_deg"),
        get("tracking.max_distance")
    );
    assert!(readme.contains(&claim), "README lacks `{claim}`");
    // The bar is kept out of: the smoothed path keeps the default clearance, and the README quotes both paths'.
    let raw = lock.stages["reproduction"].outputs["metrics"].value.as_ref().unwrap()["values"]["clearance.obstacle"]
        .as_f64()
        .unwrap();
    assert!(get("clearance.obstacle") >= 0.01 - 1e-6, "{}", get("clearance.obstacle"));
    let claim = format!("{raw:.3} from the 0.03-wide bar ({:.3} smoothed,", get("clearance.obstacle"));
    assert!(readme.contains(&claim), "README lacks `{claim}`");
}

fn thousands(x: f64) -> String {
    let s = format!("{}", x.round() as u64);
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// Locked metrics of one stage (CI recomputes every lock with `lfd check`).
fn locked(file: &str, stage: &str) -> BTreeMap<String, f64> {
    let lock = pipeline::lock::read(Path::new(file)).unwrap();
    let v = lock.stages[stage].outputs["metrics"].value.as_ref().unwrap()["values"].clone();
    serde_json::from_value(v).unwrap()
}

#[test]
fn the_nao_arm_reaches_the_object_and_goal_within_its_limits() {
    // K = 3 (reach, hold, carry) reaches both within 1 cm; the executed joint motion never leaves its limits.
    let ik = locked("experiments/nao-reach.lock", "joints [gmm.components=3]");
    assert!(ik["closest.object"] < 0.01 && ik["closest.goal"] < 0.01, "{ik:?}");
    for file in ["experiments/nao-reach.lock", "experiments/nao-reach-moved.lock", "experiments/nao-obstacle.lock"] {
        let lock = pipeline::lock::read(Path::new(file)).unwrap();
        for (label, s) in lock.stages.iter().filter(|(l, _)| l.starts_with("joints")) {
            let m = &s.outputs["metrics"].value.as_ref().unwrap()["values"];
            assert_eq!(m["violations"].as_f64(), Some(0.0), "{file} {label}");
            assert!(m["margin.smallest"].as_f64().unwrap() >= 0.0, "{file} {label}");
            assert!(m["task_error.max"].as_f64().unwrap() < 0.005, "{file} {label}");
        }
        for (label, s) in lock.stages.iter().filter(|(l, _)| l.starts_with("smoothed")) {
            let m = &s.outputs["metrics"].value.as_ref().unwrap()["values"];
            let jerk = |k: &str| m[k].as_f64().unwrap();
            assert!(jerk("after.mean_squared_jerk") < jerk("before.mean_squared_jerk"), "{file} {label}");
            assert_eq!(m["bounds_hold"].as_f64(), Some(1.0), "{file} {label}");
        }
    }
    // The object moved by 2.9 cm on the way to it: the arm reaches where it went.
    let moved = locked("experiments/nao-reach-moved.lock", "joints");
    assert!(moved["closest.object"] < 0.01, "{moved:?}");
}

#[test]
fn the_joint_space_regression_keeps_the_task_and_follows_the_demonstrated_joints() {
    for k in [2, 3] {
        let m = locked("experiments/nao-reach.lock", &format!("joints_2007 [gmm.components={k}]"));
        assert!(m["task_error.max"] < 2e-5 && m["violations"] == 0.0, "{m:?}");
        assert!(m["joint_error.mean"] < 0.06, "{m:?}");
    }
}

#[test]
fn the_nao_arm_clears_the_new_obstacle_and_reaches_the_goal() {
    let ik = locked("experiments/nao-obstacle.lock", "joints");
    assert!(ik["clearance.obstacle"] > 0.0, "{ik:?}");
    assert!(ik["closest.goal"] < 0.005, "{ik:?}");
}

/// The README's smoothing table for the Nao experiments is the locked metrics.
#[test]
fn the_nao_smoothing_table_in_the_readme_is_the_locked_result() {
    let readme = std::fs::read_to_string("README.md").unwrap();
    let rows = [
        ("`nao-reach`, K = 2", "experiments/nao-reach.lock", "smoothed [gmm.components=2]"),
        ("`nao-reach`, K = 3", "experiments/nao-reach.lock", "smoothed [gmm.components=3]"),
        ("`nao-reach-moved`", "experiments/nao-reach-moved.lock", "smoothed"),
        ("`nao-obstacle`", "experiments/nao-obstacle.lock", "smoothed"),
    ];
    for (label, file, stage) in rows {
        let m = locked(file, stage);
        let jerk = |k: &str| {
            let v = m[k];
            if v >= 1000.0 { thousands(v) } else { format!("{v:.1}") }
        };
        let row = format!(
            "| {label} | {} → {} | {:.1}° → {:.1}° | {:.3} |",
            jerk("before.mean_squared_jerk"),
            jerk("after.mean_squared_jerk"),
            m["before.max_turn_deg"],
            m["after.max_turn_deg"],
            m["tracking.max_distance"]
        );
        assert!(readme.contains(&row), "README lacks `{row}`");
    }
}

/// The README's Nao seed tables are what `nao-seeds`'s lock holds (CI recomputes the lock).
#[test]
fn the_nao_seed_tables_in_the_readme_are_the_locked_result() {
    let lock = pipeline::lock::read(Path::new("experiments/nao-seeds.lock")).unwrap();
    let value = |s: &pipeline::lock::LockStage, k: &str| {
        s.outputs["metrics"].value.as_ref().unwrap()["values"][k].as_f64().unwrap()
    };
    let seed_of =
        |label: &str| -> u32 { label.split("seed=").nth(1).unwrap().split(',').next().unwrap().parse().unwrap() };
    // (median, worst, seed of the worst) of ten values.
    let spread = |mut v: Vec<(f64, u32)>| {
        assert_eq!(v.len(), 10);
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        (f64::midpoint(v[4].0, v[5].0), v[9].0, v[9].1)
    };
    let readme = std::fs::read_to_string("README.md").unwrap();
    for (k, name) in [("3]", "3"), ("[3,4,5,6,8]]", "chosen from 3, 4, 5, 6, 8 by held-out reproduction")] {
        let runs: Vec<_> =
            lock.stages.iter().filter(|(l, _)| l.starts_with("reach_joints") && l.ends_with(k)).collect();
        let object = spread(runs.iter().map(|(l, s)| (value(s, "closest.object"), seed_of(l))).collect());
        let goal = spread(runs.iter().map(|(l, s)| (value(s, "closest.goal"), seed_of(l))).collect());
        let both =
            runs.iter().filter(|(_, s)| value(s, "closest.object") <= 0.01 && value(s, "closest.goal") <= 0.01).count();
        let violations: f64 = runs.iter().map(|(_, s)| value(s, "violations")).sum();
        let row = format!(
            "| {name} | {:.4} | {:.4} ({}) | {:.4} | {:.4} ({}) | {both} of 10 | {violations} |",
            object.0, object.1, object.2, goal.0, goal.1, goal.2
        );
        assert!(readme.contains(&row), "README lacks `{row}`");
    }
    let runs: Vec<_> = lock.stages.iter().filter(|(l, _)| l.starts_with("obstacle_joints")).collect();
    let clearance: Vec<(f64, u32)> = runs.iter().map(|(l, s)| (value(s, "clearance.obstacle"), seed_of(l))).collect();
    let cleared = clearance.iter().filter(|c| c.0 > 0.0).count();
    let (median, _, _) = spread(clearance.clone());
    let (smallest, seed) = clearance.iter().copied().min_by(|a, b| a.0.total_cmp(&b.0)).unwrap();
    let goal = spread(runs.iter().map(|(l, s)| (value(s, "closest.goal"), seed_of(l))).collect());
    let violations: f64 = runs.iter().map(|(_, s)| value(s, "violations")).sum();
    let row = format!("| {median:.4} | {smallest:.4} ({seed}) | {cleared} of 10 | {:.4} | {violations} |", goal.1);
    assert!(readme.contains(&row), "README lacks `{row}`");
}

/// The README's table of the other 2-D experiments over demo seeds is what `task-seeds`'s lock holds.
#[test]
fn the_task_seed_table_in_the_readme_is_the_locked_result() {
    let lock = pipeline::lock::read(Path::new("experiments/task-seeds.lock")).unwrap();
    let readme = std::fs::read_to_string("README.md").unwrap();
    let mut missing = Vec::new();
    let rows = [
        ("mouse_4", "`mouse-4`", &["start", "file", "bin"][..]),
        ("file_moved", "`mouse-file-moved`", &["start", "file", "bin"][..]),
        ("bin_moved", "`mouse-bin-moved`", &["start", "file", "bin"][..]),
        ("obstacle", "`obstacle`", &["start", "goal"][..]),
        ("file_moved_ten", "`mouse-file-moved`, 10 demos, K by held-out reproduction", &["start", "file", "bin"][..]),
        ("bin_moved_ten", "`mouse-bin-moved`, 10 demos, K by held-out reproduction", &["start", "file", "bin"][..]),
        ("obstacle_chosen", "`obstacle`, K by held-out reproduction", &["start", "goal"][..]),
    ];
    for (stage, name, objects) in rows {
        let prefix = format!("{stage} [");
        let mut worst: Vec<(f64, u32, Option<f64>)> = lock
            .stages
            .iter()
            .filter(|(l, _)| l.starts_with(&prefix))
            .map(|(l, s)| {
                let v = &s.outputs["metrics"].value.as_ref().unwrap()["values"];
                let w = objects.iter().map(|o| v[format!("reach.{o}.distance")].as_f64().unwrap()).fold(0.0, f64::max);
                let seed = l.split("seed=").nth(1).unwrap().trim_end_matches(']').parse().unwrap();
                (w, seed, v.get("clearance.obstacle").and_then(serde_json::Value::as_f64))
            })
            .collect();
        assert_eq!(worst.len(), 10, "{stage}");
        worst.sort_by(|a, b| a.0.total_cmp(&b.0));
        let median = f64::midpoint(worst[4].0, worst[5].0);
        let within = worst.iter().filter(|w| w.0 <= 0.02).count();
        let mut row = format!("| {name} | {median:.3} | {:.3} ({}) | {within} of 10 |", worst[9].0, worst[9].1);
        if let Some(smallest) = worst.iter().filter_map(|w| w.2.map(|c| (c, w.1))).min_by(|a, b| a.0.total_cmp(&b.0)) {
            let cleared = worst.iter().filter(|w| w.2.is_some_and(|c| c > 0.0)).count();
            let _ = write!(row, " {cleared} of 10; smallest {:.3} ({}) |", smallest.0, smallest.1);
        } else {
            row.push_str(" |");
        }
        if !readme.contains(&row) {
            missing.push(row);
        }
    }
    assert!(missing.is_empty(), "README lacks:\n{}", missing.join("\n"));
}

/// The README's figures for `task-seeds`' obstacle smoothed with the bar kept out are what the lock holds.
#[test]
fn the_smoothed_obstacle_figures_in_the_readme_are_the_locked_result() {
    let lock = pipeline::lock::read(Path::new("experiments/task-seeds.lock")).unwrap();
    let readme = std::fs::read_to_string("README.md").unwrap().split_whitespace().collect::<Vec<_>>().join(" ");
    let mut rows: Vec<(u32, f64, f64, f64)> = lock
        .stages
        .iter()
        .filter(|(l, _)| l.starts_with("obstacle_smoothed ["))
        .map(|(l, s)| {
            let v = &s.outputs["metrics"].value.as_ref().unwrap()["values"];
            let get = |k: &str| v[k].as_f64().unwrap();
            let seed = l.split("seed=").nth(1).unwrap().trim_end_matches(']').parse().unwrap();
            (seed, get("clearance.obstacle"), get("end.goal.to_origin"), get("tracking.max_distance"))
        })
        .collect();
    assert_eq!(rows.len(), 10);
    let cleared = rows.iter().filter(|r| r.1 > 0.0).count();
    let (seed, smallest) = rows.iter().map(|r| (r.0, r.1)).min_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
    rows.sort_by(|a, b| a.2.total_cmp(&b.2));
    let (median, worst) = (f64::midpoint(rows[4].2, rows[5].2), rows[9].2);
    let departs = rows.iter().map(|r| r.3).fold(0.0, f64::max);
    for claim in [
        format!("clears the bar on {cleared} of 10 seeds by at least {smallest:.3} (seed {seed},"),
        format!("ends within {worst:.3} of the goal at worst (median {median:.3})"),
        format!("departs from the reproduction by at most {departs:.3}."),
    ] {
        assert!(readme.contains(&claim), "README lacks `{claim}`");
    }
}

/// `mouse-4`'s leave-one-demo-out stage gives one error per demo, and the README quotes their range.
#[test]
fn leave_one_demo_out_reports_every_demo_and_the_readme_quotes_it() {
    let registry = stages::registry();
    let plan = pipeline::load(Path::new("experiments/mouse-4.yaml"), &[], &registry).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let ws = Workspace::new(dir.path());
    let report = execute(&plan, &ws, &RunOptions::new(2, Arc::new(AtomicBool::new(false))), &pipeline::exec::Quiet);
    let node = plan.order().into_iter().find(|&n| plan.label(n) == "held_out").expect("a held_out stage");
    let Outcome::Done(d) = &report.outcomes[node.index()] else { panic!("held_out did not run") };
    let set: serde_json::Value =
        serde_json::from_slice(&ws.cache.object(&d.outputs[0].hash).unwrap().unwrap()).unwrap();
    let errors: Vec<f64> =
        serde_json::from_value(set["frames"][0]["candidates"][0]["held_out_errors"].clone()).unwrap();
    assert_eq!(errors.len(), 4);
    let (lo, hi) = errors.iter().fold((f64::INFINITY, 0.0_f64), |(a, b), &e| (a.min(e), b.max(e)));
    let readme = std::fs::read_to_string("README.md").unwrap();
    let claim = format!("distance of {lo:.2}–{hi:.2}");
    assert!(readme.contains(&claim), "README lacks `{claim}`");
}

/// The README's PSO table rows for lfd are what `pso-benchmarks`'s lock holds (CI recomputes the lock).
#[test]
fn the_pso_table_in_the_readme_is_the_locked_result() {
    let lock = pipeline::lock::read(Path::new("experiments/pso-benchmarks.lock")).unwrap();
    let readme = std::fs::read_to_string("README.md").unwrap();
    for (stage, name) in [
        ("rastrigin ", "Rastrigin-10D, lfd, SPSO-2011 defaults"),
        ("rastrigin_pyswarms_constants ", "Rastrigin-10D, lfd, pyswarms' constants"),
        ("rosenbrock ", "Rosenbrock-10D, lfd, SPSO-2011 defaults"),
        ("rosenbrock_pyswarms_constants ", "Rosenbrock-10D, lfd, pyswarms' constants"),
    ] {
        let mut v: Vec<(f64, u32)> = lock
            .stages
            .iter()
            .filter(|(l, _)| l.starts_with(stage))
            .map(|(l, s)| {
                let best = s.outputs["metrics"].value.as_ref().unwrap()["values"]["best"].as_f64().unwrap();
                (best, l.split("seed=").nth(1).unwrap().trim_end_matches(']').parse().unwrap())
            })
            .collect();
        assert_eq!(v.len(), 10, "{stage}");
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        let row =
            format!("| {name} | {:.2} | {:.2} ({}) | {:.2} |", f64::midpoint(v[4].0, v[5].0), v[9].0, v[9].1, v[0].0);
        assert!(readme.contains(&row), "README lacks `{row}`");
    }
}

/// The README's roll-over figures are `rollover-pca`'s locked metrics.
#[test]
fn the_rollover_claims_in_the_readme_are_the_locked_result() {
    let pca = locked("experiments/rollover-pca.lock", "pca");
    let points = locked("experiments/rollover-pca.lock", "points");
    let claim = format!(
        "{} components explain {:.1} % of the variance; {} control points",
        pca["components"],
        100.0 * pca["explained"],
        points["control_points"]
    );
    let readme = std::fs::read_to_string("README.md").unwrap();
    assert!(readme.contains(&claim), "README lacks `{claim}`");
    let claim = format!(
        "within {:.3} rad RMS of the demo on\nits worst joint ({:.3} of that is the PCA itself) and {:.3} rad at its worst sample",
        points["error_rms_worst"], pca["reconstruction_rms_worst"], points["error_max"]
    );
    assert!(readme.contains(&claim), "README lacks `{claim}`");
    // Rebuilding from 9 points adds less than 0.01 rad RMS to the PCA's own error on the worst joint.
    assert!(points["error_rms_worst"] < pca["reconstruction_rms_worst"] + 0.01);
}

/// The README's simulation table is the locked result of the three roll-over experiments.
#[test]
fn the_simulation_claims_in_the_readme_are_the_locked_result() {
    let readme = std::fs::read_to_string("README.md").unwrap();
    let replay = locked("experiments/rollover-replay.lock", "replay_demo");
    let claim = format!(
        "`rollover` {:.4} (front axis z {:.4} at the end), as the report found, with the motors tracking it to {:.3} rad rms",
        replay["rollover"], replay["front_z_end"], replay["tracking_rms"]
    );
    assert!(readme.contains(&claim), "README lacks `{claim}`");
    // The report: the demonstration replayed does not roll the robot over.
    assert!(replay["rollover"] < 0.05, "{replay:?}");
    let pso = locked("experiments/rollover-pso.lock", "pso");
    let small = locked("experiments/rollover-pso.lock", "replay");
    assert_eq!(pso["best"], small["rollover"], "the replay scores what the swarm found");
    let claim = format!("raise `rollover` from {:.4} to {:.3}", pso["start"], small["rollover"]);
    assert!(readme.contains(&claim), "README lacks `{claim}`");
    assert!(small["rollover"] > replay["rollover"], "PSO improves on the demo");
    let large = locked("experiments/rollover-pso-large.lock", "replay");
    let claim = format!(
        "reach `rollover` {:.3} (front axis z {:.2}: tipped, not rolled); in the 8 perturbed worlds median {:.3}, worst {:.3}, success rate {}",
        large["rollover"],
        large["front_z_end"],
        large["robust.median"],
        large["robust.worst"],
        large["robust.success_rate"]
    );
    assert!(readme.contains(&claim), "README lacks `{claim}`");
}

/// The README's `rollover-keyframes` row is its locked result: the keyframe search's roll-over rolls the robot onto
/// its front and holds in at least 80 % of the perturbed worlds.
#[test]
fn the_keyframe_rollover_claims_are_the_locked_result() {
    let readme = std::fs::read_to_string("README.md").unwrap();
    let pso = locked("experiments/rollover-keyframes.lock", "pso");
    let r = locked("experiments/rollover-keyframes.lock", "replay");
    assert_eq!(pso["best"], r["rollover"], "the replay scores what the swarm found");
    let claim = format!(
        "`rollover` {:.3} (front axis z {:.2}: on its front); in the 8 perturbed worlds median {:.3}, worst {:.3}, success rate {}",
        r["rollover"], r["front_z_end"], r["robust.median"], r["robust.worst"], r["robust.success_rate"]
    );
    assert!(readme.contains(&claim), "README lacks `{claim}`");
    assert!(r["rollover"] >= 0.9 && r["robust.success_rate"] >= 0.8, "{r:?}");
    let keys = locked("experiments/rollover-keyframes.lock", "roll");
    let claim =
        format!("in moves of {:.2}, {:.2} and {:.2} s", keys["key1.secs"], keys["key2.secs"], keys["key3.secs"]);
    assert!(readme.contains(&claim), "README lacks `{claim}`");
}

/// The README's `rollover-keyframes-seeds` row is its locked result: each seed's best, the pick, and the pick's
/// perturbed worlds.
#[test]
fn the_keyframe_seed_row_in_the_readme_is_the_locked_result() {
    let readme = std::fs::read_to_string("README.md").unwrap();
    let file = "experiments/rollover-keyframes-seeds.lock";
    let seeds: Vec<u32> = (1..=5).collect();
    let best: Vec<f64> = seeds.iter().map(|s| locked(file, &format!("pso [seed={s}]"))["best"]).collect();
    let picks: Vec<BTreeMap<String, f64>> = seeds.iter().map(|s| locked(file, &format!("pick [seed={s}]"))).collect();
    let replays: Vec<BTreeMap<String, f64>> =
        seeds.iter().map(|s| locked(file, &format!("replay [seed={s}]"))).collect();
    let mut picked = Vec::new();
    for ((b, p), r) in best.iter().zip(&picks).zip(&replays) {
        assert_eq!(p["search.best_fitness"], *b);
        // With no candidate at 0.9 the search's best goes on; each replay scores what was passed on.
        let passed = if p["candidates"] > 0.0 { p["pick.fitness"] } else { *b };
        assert_eq!(passed, r["rollover"], "each replay scores the pick");
        picked.push(passed);
    }
    let mut sorted = best.clone();
    sorted.sort_by(f64::total_cmp);
    let list = |v: &[f64]| v.iter().map(|b| format!("{b:.3}")).collect::<Vec<_>>().join(", ");
    let and = |v: Vec<String>| format!("{} and {}", v[..v.len() - 1].join(", "), v[v.len() - 1]);
    let rolled = best.iter().filter(|b| **b >= 0.9).count();
    let candidates = and(picks.iter().map(|p| format!("{}", p["candidates"])).collect());
    let worlds = and(replays.iter().map(|r| format!("{}", (r["robust.success_rate"] * 8.0).round())).collect());
    let claim = format!(
        "best `rollover` by seed {} (median {:.3}, worst {:.3}), so {rolled} of 5 seeds rolls over (≥ 0.9); `pick` passes on {} ({candidates} candidates at 0.9), which roll over in {worlds} of the replay's 8 perturbed worlds",
        list(&best),
        sorted[2],
        sorted[0],
        list(&picked)
    );
    assert!(readme.contains(&claim), "README lacks `{claim}`");
}

/// The README's `rollover-timid` rows are the locked results: the timid demo does not roll the robot over, the
/// search with seed 2 does, and its pick holds in at least 80 % of the perturbed worlds; over seeds 1 to 5 one rolls.
#[test]
fn the_timid_rollover_claims_in_the_readme_are_the_locked_result() {
    let readme = std::fs::read_to_string("README.md").unwrap();
    let file = "experiments/rollover-timid.lock";
    let (demo, pso, pick, r) =
        (locked(file, "replay_demo"), locked(file, "pso"), locked(file, "pick"), locked(file, "replay"));
    assert!(demo["rollover"] < 0.5 && demo["front_z_end"] > 0.0, "the demo ends on its back or side: {demo:?}");
    assert_eq!(pick["search.best_fitness"], pso["best"]);
    assert_eq!(pick["pick.fitness"], r["rollover"], "the replay scores the pick");
    assert!(r["rollover"] >= 0.9 && r["robust.success_rate"] >= 0.8, "{r:?}");
    let claim = format!(
        "Played as recorded it tips the robot partway toward its side and no further: `rollover` {:.3} (front axis z {:.2})",
        demo["rollover"], demo["front_z_end"]
    );
    assert!(readme.contains(&claim), "README lacks `{claim}`");
    let claim = format!(
        "with seed 2 reaches `rollover` {:.3}; `pick` over the {} particles' bests at 0.9 passes on {:.3} (it held in {} of its own 8 worlds), which rolls over (front axis z {:.2}) in {} of the replay's 8 perturbed worlds: median {:.3}, worst {:.3}, success rate {}",
        pso["best"],
        pick["candidates"],
        pick["pick.fitness"],
        pick["pick.success_rate"] * 8.0,
        r["front_z_end"],
        r["robust.success_rate"] * 8.0,
        r["robust.median"],
        r["robust.worst"],
        r["robust.success_rate"]
    );
    assert!(readme.contains(&claim), "README lacks `{claim}`");
    let seeds = "experiments/rollover-timid-seeds.lock";
    assert_eq!(locked(seeds, "replay [seed=2]"), r, "the seed study's seed 2 is `rollover-timid`");
    let best: Vec<f64> = (1..=5).map(|s| locked(seeds, &format!("pso [seed={s}]"))["best"]).collect();
    let replays: Vec<_> = (1..=5).map(|s| locked(seeds, &format!("replay [seed={s}]"))).collect();
    let mut sorted = best.clone();
    sorted.sort_by(f64::total_cmp);
    let rolled = best.iter().filter(|b| **b >= 0.9).count();
    let list = best.iter().map(|b| format!("{b:.3}")).collect::<Vec<_>>().join(", ");
    let claim = format!(
        "best `rollover` by seed {list} (median {:.3}, worst {:.3}), so {rolled} of 5 seeds rolls over (≥ 0.9)",
        sorted[2], sorted[0]
    );
    assert!(readme.contains(&claim), "README lacks `{claim}`");
    let others: Vec<_> = replays.iter().filter(|r| r["rollover"] < 0.9).collect();
    assert!(others.iter().all(|r| r["robust.success_rate"] == 0.0), "the others roll over in none of the worlds");
    let axes = others.iter().map(|r| format!("{:.2}", r["front_z_end"])).collect::<Vec<_>>();
    let claim = format!("(front axis z {} and {})", axes[..axes.len() - 1].join(", "), axes[axes.len() - 1]);
    assert!(readme.contains(&claim), "README lacks `{claim}`");
}

/// The README's stand-up row is `standup-pso`'s locked result: the demo stays on its back, the swarm sits the robot up.
#[test]
fn the_standup_claims_in_the_readme_are_the_locked_result() {
    let readme = std::fs::read_to_string("README.md").unwrap();
    let demo = locked("experiments/standup-pso.lock", "replay_demo");
    let pso = locked("experiments/standup-pso.lock", "pso");
    let best = locked("experiments/standup-pso.lock", "replay");
    assert_eq!(pso["best"], best["standup"], "the replay scores what the swarm found");
    assert!(best["standup"] > demo["standup"], "PSO improves on the demo");
    // Sitting: the torso within 60° of upright, the head below standing height.
    assert!(best["up_z_end"] > 0.5 && best["head_height_end"] < 0.4, "{best:?}");
    let claims = [
        format!(
            "played as recorded stays on its back: `standup` {:.3} (head at {:.3} m at the end, {:.3} m at most",
            demo["standup"], demo["head_height_end"], demo["head_height_max"]
        ),
        format!(
            "reach `standup` {:.3}: the robot ends sitting upright with its legs out (torso tilted {:.0}°), in all 8 \
             perturbed worlds (median {:.3}, worst {:.3}); it stands in none of them (success at 0.4 m: rate {})",
            best["standup"],
            best["up_z_end"].acos().to_degrees(),
            best["robust.median"],
            best["robust.worst"],
            best["robust.success_rate"]
        ),
    ];
    for claim in claims {
        assert!(readme.contains(&claim), "README lacks `{claim}`");
    }
}

/// Reading the demos from MCAP logs instead of CSV changes no number: from the task-space constraints on, every
/// artifact of `mouse-3-mcap` has the hash of `mouse-3`'s (model, regression, reproduction, metrics, figures);
/// the loaded and aligned demos differ only in the names of their files.
#[test]
fn the_mcap_twin_learns_exactly_what_the_csv_experiment_learns() {
    let csv = pipeline::lock::read(Path::new("experiments/mouse-3.lock")).unwrap();
    let mcap = pipeline::lock::read(Path::new("experiments/mouse-3-mcap.lock")).unwrap();
    let mut compared = 0;
    for (id, s) in &csv.stages {
        if id == "demos" || id == "aligned" {
            continue;
        }
        let t = &mcap.stages[id];
        for (port, out) in &s.outputs {
            assert_eq!(t.outputs[port].hash, out.hash, "{id}/{port}");
            assert_eq!(t.outputs[port].value, out.value, "{id}/{port}");
            compared += 1;
        }
    }
    assert!(compared >= 10, "only {compared} artifacts compared");
}

/// The README's walking table is the locked result of `walk-baseline` and `walk-pso`.
#[test]
fn the_walking_claims_in_the_readme_are_the_locked_result() {
    let readme = std::fs::read_to_string("README.md").unwrap();
    let base = locked("experiments/walk-baseline.lock", "replay");
    let claim = format!(
        "walks {:.3} m in 10 s, upright (largest tilt {:.3} rad)",
        base["walk.distance"], base["walk.tilt_max"]
    );
    assert!(readme.contains(&claim), "README lacks `{claim}`");
    assert_eq!(base["walk.fell"], 0.0);
    let pso = locked("experiments/walk-pso.lock", "pso");
    let claim = format!("`walk_distance` {:.4} → {:.3} m in 10 s without falling", pso["start"], pso["best"]);
    assert!(readme.contains(&claim), "README lacks `{claim}`");
    assert_eq!(pso["start"], base["walk_distance"], "the baseline is the first particle");
    // Several times as far, and a score above 0 means it did not fall.
    assert!(pso["best"] > 5.0 * pso["start"], "{pso:?}");
    let replay = locked("experiments/walk-pso.lock", "replay");
    assert_eq!(replay["walk_distance"], pso["best"], "the rebuilt best walk scores what the swarm found");
    let claim = format!(
        "covers at least 1 m in {} of 8 perturbed worlds (median {:.3} m, worst {:.3} m)",
        replay["robust.success_rate"] * 8.0,
        replay["robust.median"],
        replay["robust.worst"]
    );
    assert!(readme.contains(&claim), "README lacks `{claim}`");
}

/// `walk-robust` and `walk-turn` play walk-pso's best walk (the very trajectory its `best` stage rebuilt, with a
/// turn added for `walk-turn`); the README's rows are their locked metrics.
#[test]
fn the_robust_and_turning_walk_claims_are_the_locked_result() {
    let readme = std::fs::read_to_string("README.md").unwrap();
    let pso = pipeline::lock::read(Path::new("experiments/walk-pso.lock")).unwrap();
    let robust_lock = pipeline::lock::read(Path::new("experiments/walk-robust.lock")).unwrap();
    assert_eq!(
        robust_lock.stages["walk"].outputs["trajectory"].hash, pso.stages["best"].outputs["trajectory"].hash,
        "walk-robust's gait parameters are walk-pso's best"
    );
    let r = locked("experiments/walk-robust.lock", "replay");
    let claim = format!(
        "covers at least 1 m in {} of 16; `walk_distance` worst {:.3}, quartiles {:.3} / {:.3} / {:.3}, best {:.3} m",
        r["robust.success_rate"] * 16.0,
        r["robust.worst"],
        r["robust.p25"],
        r["robust.median"],
        r["robust.p75"],
        r["robust.best"]
    );
    assert!(readme.contains(&claim), "README lacks `{claim}`");
    assert!(r["robust.worst"] <= r["robust.p25"] && r["robust.p25"] <= r["robust.median"]);
    assert!(r["robust.median"] <= r["robust.p75"] && r["robust.p75"] <= r["robust.best"]);
    let t = locked("experiments/walk-turn.lock", "replay");
    let claim = format!(
        "heading {:.3} rad after 10 s ({:.0} % of the planned 3.9 rad), upright (largest tilt {:.3} rad)",
        t["walk.heading"],
        100.0 * t["walk.heading"] / 3.9,
        t["walk.tilt_max"]
    );
    assert!(readme.contains(&claim), "README lacks `{claim}`");
    assert_eq!(t["walk.fell"], 0.0);
    // It turned most of the way round, to the left.
    assert!(t["walk.heading"] > 3.0, "{t:?}");
}
