//! The simulator end to end: a trajectory naming a joint the robot lacks is an exit-2 error naming it, a swarm
//! scored by simulation is bit-identical at -j 1 and -j 2, a swarm over keyframe postures is rebuilt as the
//! motion it scored, `pick` takes the particle's best that holds in the most perturbed worlds, and a sim fitness
//! scores in the physics it is given.

mod browser;
mod common;

use common::{lfd, stderr};
use std::path::Path;

fn project(yaml: &str, csv: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join(".git"), "").unwrap();
    std::fs::create_dir_all(dir.path().join("data")).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    std::fs::copy(root.join("experiments/robots/nao.urdf"), dir.path().join("nao.urdf")).unwrap();
    std::fs::write(dir.path().join("data/demo-01.csv"), csv).unwrap();
    std::fs::write(dir.path().join("exp.yaml"), yaml).unwrap();
    dir
}

#[test]
fn a_trajectory_for_a_joint_the_robot_lacks_is_invalid_and_named() {
    let yaml = "name: sim\nstages:\n  demos:\n    kind: load_demos\n    params: { files: data/*.csv }\n  replay:\n    kind: simulate\n    inputs: { demos: demos/demos }\n    params: { robot: nao.urdf, initial: back }\n";
    let dir = project(yaml, "t,j.HeadYaw,j.Tail\n0,0,0\n0.5,0.1,0.2\n");
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("joint `Tail` of the trajectory is not a moving joint of the robot"),
        "{}",
        stderr(&out)
    );
    assert!(!dir.path().join("artifacts/sim/replay/run.json").exists());
}

/// Three particles on two threads: at -j 2 the thread left idle scores guesses at the next iteration into the memo,
/// which must not change a bit of the result.
#[test]
fn a_swarm_scored_by_simulation_is_identical_at_j1_and_j2() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let csv = std::fs::read_to_string(root.join("experiments/data/rollover/demo-01.csv")).unwrap();
    let yaml = "name: sim\nseed: 4\nstages:\n  demos:\n    kind: load_demos\n    params: { files: data/*.csv }\n  pca:\n    kind: pca\n    inputs: { demos: demos/demos }\n  points:\n    kind: control_points\n    inputs: { basis: pca/basis, latent: pca/latent, demos: demos/demos }\n  pso:\n    kind: pso\n    inputs: { start: points/points }\n    params: { fitness: { sim: rollover, robot: nao.urdf, initial: back }, goal: maximize, particles: 3, iterations: 3, span: 0.5 }\n";
    let dir = project(yaml, &csv);
    let one = lfd(dir.path(), &["run", "exp.yaml", "-j", "1"]);
    assert_eq!(one.status.code(), Some(0), "{}", stderr(&one));
    let a = std::fs::read(dir.path().join("artifacts/sim/pso/result.json")).unwrap();
    std::fs::remove_dir_all(dir.path().join("artifacts")).unwrap();
    let two = lfd(dir.path(), &["run", "exp.yaml", "-j", "2"]);
    assert_eq!(two.status.code(), Some(0), "{}", stderr(&two));
    assert_eq!(std::fs::read(dir.path().join("artifacts/sim/pso/result.json")).unwrap(), a);
    let r: serde_json::Value = serde_json::from_slice(&a).unwrap();
    assert_eq!((r["evaluations"].as_u64(), r["failed"].as_u64()), (Some(9), Some(0)));
    let best = r["best_fitness"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&best), "{best}");
}

/// Runs the browser headless on `url` with `args`; gives back stdout and stderr.
fn browse(browser: &Path, profile: &Path, args: &[&str], url: &str) -> (String, String) {
    let out = std::process::Command::new(browser)
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr", "--log-level=0"])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .arg(url)
        .output()
        .unwrap();
    (String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn the_replay_page_is_self_contained_and_draws_in_a_real_browser() {
    let yaml = "name: sim\nstages:\n  demos:\n    kind: load_demos\n    params: { files: data/*.csv }\n  replay:\n    kind: simulate\n    inputs: { demos: demos/demos }\n    params: { robot: nao.urdf, initial: standing }\n";
    let dir = project(yaml, "t,j.HeadYaw,j.LShoulderPitch\n0,0,1.4\n1,0.8,0.2\n2,-0.5,1.0\n");
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let page = dir.path().join("artifacts/sim/replay/replay.html");
    let html = std::fs::read_to_string(&page).unwrap();
    // Self-contained: nothing fetched, the run inline.
    for outside in ["src=\"http", "href=\"http", "src=\"//", "<link", "import("] {
        assert!(!html.contains(outside), "the page reaches out: {outside}");
    }
    let data = html.split("<script id=\"lfd-run\" type=\"application/json\">").nth(1).unwrap();
    let data: serde_json::Value = serde_json::from_str(data.split("</script>").next().unwrap()).unwrap();
    assert!(data["time"].as_array().unwrap().len() > 100);
    assert!(std::fs::metadata(dir.path().join("artifacts/sim/replay/filmstrip_png.png")).unwrap().len() > 10_000);

    let Some(browser) = browser::chromium() else {
        assert!(
            std::env::var_os("LFD_REQUIRE_BROWSER").is_none(),
            "LFD_REQUIRE_BROWSER is set but no chromium is on PATH"
        );
        eprintln!("no chromium on PATH: the replay page was checked statically only");
        return;
    };
    let url = format!("file://{}?t=1.5", page.display());
    let profile = tempfile::tempdir().unwrap();
    let (dom, log) = browse(&browser, profile.path(), &["--dump-dom"], &url);
    assert!(!dom.contains("data-error=\""), "the page threw: {dom:.400}\n{log}");
    let drawn = dom
        .split("data-drawn=\"")
        .nth(1)
        .and_then(|s| s.split('"').next())
        .unwrap_or_else(|| panic!("nothing drawn:\n{log}"));
    // The frame nearest t = 1.5 s at 50 states per second, after the 0.5 s settle: state 100.
    assert_eq!(drawn, "100", "{log}");
    for line in log.lines() {
        assert!(
            !(line.contains("CONSOLE") && (line.contains("Uncaught") || line.contains("rror"))),
            "console error: {line}"
        );
    }
    let shot = profile.path().join("shot.png");
    let (_, log) =
        browse(&browser, profile.path(), &["--window-size=900,700", &format!("--screenshot={}", shot.display())], &url);
    let decoder =
        png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&shot).unwrap_or_else(|e| panic!("{e}\n{log}"))));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let pixels = &buf[..info.buffer_size()];
    let channels = info.color_type.samples();
    // Not blank: a good share of the pixels is neither white nor the page's black text.
    let painted = pixels
        .chunks(channels)
        .filter(|p| {
            let (r, g, b) = (i32::from(p[0]), i32::from(p[1]), i32::from(p[2]));
            (b - r) > 30 && r + g + b > 150 && r + g + b < 700
        })
        .count();
    assert!(painted > 5_000, "only {painted} pixels of the robot's colour in the screenshot");
}

#[test]
fn a_gait_the_legs_cannot_make_is_invalid_and_says_why() {
    let yaml = "name: sim\nstages:\n  robot:\n    kind: load_robot\n    params: { file: nao.urdf }\n  walk:\n    kind: gait\n    inputs: { robot: robot/robot }\n    params: { step_length: 0.2, hip_height: 0.19 }\n";
    let dir = project(yaml, "t,j.HeadYaw\n0,0\n");
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("ankle would be"), "{}", stderr(&out));
    assert!(stderr(&out).contains("beyond the leg's reach of 0.2029 m"), "{}", stderr(&out));
    assert!(!dir.path().join("artifacts/sim/walk/trajectory.json").exists());
}

/// An artifact of the experiment `sim` in the project `dir`, as JSON.
fn artifact(dir: &Path, path: &str) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("artifacts/sim").join(path)).unwrap()).unwrap()
}

/// A swarm over keyframe postures, as `rollover-keyframes` runs it but small.
fn keyframe_experiment(keyframes: &str, box_: &str) -> String {
    format!(
        "name: sim\nseed: 2\nstages:\n  robot:\n    kind: load_robot\n    params: {{ file: nao.urdf }}\n  pso:\n    kind: pso\n    params: {{ fitness: {{ sim: rollover, robot: nao.urdf, initial: back, keyframes: {keyframes} }}, goal: maximize, particles: 2, iterations: 2{box_} }}\n  roll:\n    kind: keyframes\n    inputs: {{ robot: robot/robot, best: pso/result }}\n  replay:\n    kind: simulate\n    inputs: {{ trajectory: roll/trajectory }}\n    params: {{ robot: nao.urdf, initial: back }}\n"
    )
}

const SMALL_KEYFRAMES: &str = "{ rest: { LShoulderPitch: 1.4, RShoulderPitch: 1.4 }, joints: [HeadYaw, LHipPitch], keys: 2, durations: [0.3, 0.6] }";

#[test]
fn a_keyframe_search_is_rebuilt_as_the_motion_it_scored() {
    let dir = project(&keyframe_experiment(SMALL_KEYFRAMES, ""), "t,j.HeadYaw\n0,0\n");
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let read = |path: &str| artifact(dir.path(), path);
    let result = read("pso/result.json");
    let best: Vec<f64> = serde_json::from_value(result["best"].clone()).unwrap();
    assert_eq!(best.len(), 6, "two keyframes of two angles, then two durations");
    assert!(best[4..].iter().all(|d| (0.3..=0.6).contains(d)), "{best:?}");
    // The rebuilt keyframes are the best candidate's, read in the search's layout.
    let keys = &read("roll/metrics.json")["values"];
    let named: Vec<Option<f64>> =
        ["key1.HeadYaw", "key1.LHipPitch", "key2.HeadYaw", "key2.LHipPitch", "key1.secs", "key2.secs"]
            .iter()
            .map(|k| keys[k].as_f64())
            .collect();
    assert_eq!(named, best.iter().map(|v| Some(*v)).collect::<Vec<_>>());
    // The replayed motion is the one the swarm scored.
    assert_eq!(read("replay/metrics.json")["values"]["rollover"].as_f64(), result["best_fitness"].as_f64());
}

#[test]
fn a_pick_is_a_particles_best_that_holds_in_the_most_perturbed_worlds_and_names_a_wrong_robot() {
    // Success at 0 (every roll-over score reaches it): each candidate succeeds in every world, so the higher worst
    // score decides, as the tie-break says.
    let pick = "  pick:\n    kind: pick\n    inputs: { search: pso/result }\n    params: { robot: ROBOT, candidates: 3, robustness: { score: rollover, success: 0, worlds: 2 } }\n";
    let yaml = keyframe_experiment(SMALL_KEYFRAMES, "").replace("particles: 2", "particles: 3")
        + &pick.replace("ROBOT", "nao.urdf");
    let dir = project(&yaml, "t,j.HeadYaw\n0,0\n");
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let search = artifact(dir.path(), "pso/result.json");
    let picked = artifact(dir.path(), "pick/result.json");
    let m = &artifact(dir.path(), "pick/metrics.json")["values"];
    assert_eq!(m["candidates"].as_f64(), Some(3.0), "{m}");
    // The candidates are the three particles' bests, best first, with the fitness the search logged.
    let log = search["log"].as_array().unwrap();
    let best_of = |p: u64| {
        log.iter()
            .filter(|e| e["particle"].as_u64() == Some(p))
            // The earliest of equal bests, as the search keeps it.
            .reduce(|a, b| if b["fitness"].as_f64().unwrap() > a["fitness"].as_f64().unwrap() { b } else { a })
            .unwrap()
    };
    let mut bests: Vec<&serde_json::Value> = (0..3).map(best_of).collect();
    bests.sort_by(|a, b| b["fitness"].as_f64().unwrap().total_cmp(&a["fitness"].as_f64().unwrap()));
    for (k, e) in bests.iter().enumerate() {
        assert_eq!(m[format!("cand{k}.fitness")].as_f64(), e["fitness"].as_f64(), "{m}");
        assert_eq!(m[format!("cand{k}.success_rate")].as_f64(), Some(1.0), "{m}");
    }
    assert_eq!(m["cand0.fitness"].as_f64(), search["best_fitness"].as_f64());
    // The pick has the highest worst score, and the result carries its vector and fitness; the rest is the search's.
    let rank = m["pick.rank"].as_f64().unwrap() as usize;
    let worst = |k: usize| m[format!("cand{k}.worst")].as_f64().unwrap();
    assert!((0..3).all(|k| worst(k) <= worst(rank)), "{m}");
    assert_eq!(picked["best"], bests[rank]["x"]);
    assert_eq!(picked["best_fitness"], bests[rank]["fitness"]);
    assert_eq!(picked["log"], search["log"]);
    // The same pick on another robot file is refused, naming both.
    std::fs::copy(dir.path().join("nao.urdf"), dir.path().join("other.urdf")).unwrap();
    let yaml = yaml.replace("params: { robot: nao.urdf, candidates", "params: { robot: other.urdf, candidates");
    std::fs::write(dir.path().join("exp.yaml"), yaml).unwrap();
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("`robot` is `other.urdf`, and the search was scored on `nao.urdf`"),
        "{}",
        stderr(&out)
    );
}

/// A control-point search's pick rebuilds each candidate from the search's start: the picked motion, rebuilt by
/// `servo_trajectory` and replayed, scores what the search logged for it; without the start, the pick is refused.
#[test]
fn a_pick_of_a_control_point_search_rebuilds_its_motion_from_the_start() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let csv = std::fs::read_to_string(root.join("experiments/data/rollover/demo-01.csv")).unwrap();
    let yaml = "name: sim\nseed: 4\nstages:\n  demos:\n    kind: load_demos\n    params: { files: data/*.csv }\n  pca:\n    kind: pca\n    inputs: { demos: demos/demos }\n  points:\n    kind: control_points\n    inputs: { basis: pca/basis, latent: pca/latent, demos: demos/demos }\n  pso:\n    kind: pso\n    inputs: { start: points/points }\n    params: { fitness: { sim: rollover, robot: nao.urdf, initial: back }, goal: maximize, particles: 3, iterations: 3, span: 0.5 }\n  pick:\n    kind: pick\n    inputs: { search: pso/result, start: points/points }\n    params: { robot: nao.urdf, candidates: 2, robustness: { score: rollover, success: 0, worlds: 1 } }\n  motion:\n    kind: servo_trajectory\n    inputs: { points: points/points, best: pick/result }\n  replay:\n    kind: simulate\n    inputs: { trajectory: motion/trajectory }\n    params: { robot: nao.urdf, initial: back }\n";
    let dir = project(yaml, &csv);
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let m = &artifact(dir.path(), "pick/metrics.json")["values"];
    assert_eq!(m["candidates"].as_f64(), Some(2.0), "{m}");
    let picked = artifact(dir.path(), "pick/result.json");
    let search = artifact(dir.path(), "pso/result.json");
    // The pick is one particle's best, and its motion played again scores what the search logged for it.
    let entry = search["log"].as_array().unwrap().iter().find(|e| e["x"] == picked["best"]).unwrap();
    assert_eq!(picked["best_fitness"], entry["fitness"]);
    let replay = &artifact(dir.path(), "replay/metrics.json")["values"];
    assert_eq!(replay["rollover"].as_f64(), picked["best_fitness"].as_f64(), "{replay}");
    // Without the start, a control-point candidate has no motion: refused before any simulation, naming the fix.
    std::fs::write(
        dir.path().join("exp.yaml"),
        yaml.replace("{ search: pso/result, start: points/points }", "{ search: pso/result }"),
    )
    .unwrap();
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("the search is over control points, and `pick` has no `start`"), "{}", stderr(&out));
    assert!(stderr(&out).contains("start: points/points"), "{}", stderr(&out));
}

#[test]
fn a_keyframe_search_naming_no_motor_or_with_a_box_is_invalid_and_named() {
    let unknown = "{ joints: [HeadYaw, Tail] }";
    let dir = project(&keyframe_experiment(unknown, ""), "t,j.HeadYaw\n0,0\n");
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("`Tail` is not one of the Nao's 25 motors"), "{}", stderr(&out));
    // Pointed at in the experiment, on the line of its params.
    assert!(
        stderr(&out).contains("error: stage `pso`") && stderr(&out).contains("--> exp.yaml:9:"),
        "{}",
        stderr(&out)
    );
    let dir = project(&keyframe_experiment("{ joints: [HeadYaw] }", ", lower: -1, upper: 1"), "t,j.HeadYaw\n0,0\n");
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("the box of a keyframe search is the joints' limits"), "{}", stderr(&out));
    assert!(!dir.path().join("artifacts/sim/pso/result.json").exists());
}

#[test]
fn a_sim_fitness_scores_in_the_physics_it_is_given_and_a_replay_in_the_same_world_agrees() {
    // Weak motors on slippery ground, as `physics` of the fitness; `replay` plays the best motion in the same world,
    // `replay_default` in the default one.
    let world = "effort_scale: 0.5, friction: 0.3, substeps: 2";
    let yaml = keyframe_experiment(SMALL_KEYFRAMES, "")
        .replace("initial: back, keyframes:", &format!("initial: back, physics: {{ {world} }}, keyframes:"))
        .replace(
            "    params: { robot: nao.urdf, initial: back }\n",
            &format!(
                "    params: {{ robot: nao.urdf, initial: back, {world} }}\n  replay_default:\n    kind: simulate\n    inputs: {{ trajectory: roll/trajectory }}\n    params: {{ robot: nao.urdf, initial: back }}\n"
            ),
        );
    assert!(yaml.contains("physics: {") && yaml.contains("replay_default"), "{yaml}");
    let dir = project(&yaml, "t,j.HeadYaw\n0,0\n");
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let read = |path: &str| artifact(dir.path(), path);
    let best = read("pso/result.json")["best_fitness"].as_f64().unwrap();
    let same = read("replay/metrics.json")["values"]["rollover"].as_f64().unwrap();
    let default = read("replay_default/metrics.json")["values"]["rollover"].as_f64().unwrap();
    assert_eq!(same, best, "the world that scored the motion replays it to the same score");
    assert_ne!(default, best, "the default world is another world: the fitness did not score in it");
}

#[test]
fn physics_for_a_fitness_that_simulates_nothing_or_out_of_range_is_invalid_and_named() {
    let yaml = "name: sim\nstages:\n  pso:\n    kind: pso\n    params: { fitness: { benchmark: sphere, physics: { friction: 0.5 } }, dims: 2, lower: -1, upper: 1 }\n";
    let dir = project(yaml, "t,j.HeadYaw\n0,0\n");
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("`physics` is the world of a `sim` fitness"), "{}", stderr(&out));
    let yaml = keyframe_experiment(SMALL_KEYFRAMES, "")
        .replace("initial: back, keyframes:", "initial: back, physics: { substeps: 0 }, keyframes:");
    let dir = project(&yaml, "t,j.HeadYaw\n0,0\n");
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("`substeps` must be in 1..=64, got 0"), "{}", stderr(&out));
    assert!(stderr(&out).contains("--> exp.yaml:9:"), "{}", stderr(&out));
    assert!(!dir.path().join("artifacts/sim/pso/result.json").exists());
}
