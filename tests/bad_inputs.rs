//! A battery of broken and hostile inputs — experiment YAML, `--set`, CSV demos, GMM JSON, lock files, paths and
//! links. Each must exit with the code of its kind of failure, name the place (file and line, or the file), and keep
//! its output to a screen, however large the input.

mod common;
use std::fmt::Write as _;
use std::path::Path;

/// Most bytes of stdout + stderr any case may print.
const SCREEN: usize = 6_000;

/// The experiment most cases start from.
const BASE: &str = "\
name: demo
seed: 5
stages:
  demos:
    kind: load_demos
    params: { files: data/*.csv }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: 40, method: resample }
  constraints:
    kind: task_constraints
    inputs: { demos: aligned/demos }
    params: { objects: [file, bin] }
  gmm:
    kind: gmm
    inputs: { constraints: constraints/constraints }
    params: { components: 2 }
";

/// A GMM file experiment.
const GMM_EXP: &str = "\
name: loaded
stages:
  model:
    kind: load_gmm
    params: { file: models/m.json }
  gmr:
    kind: gmr
    inputs: { model: model/model }
";

const GOOD_GMM: &str = r#"{"frames":[{"name":"file","model":{"priors":[1.0],"means":[[0.0,0.0,0.0]],"covariances":[[[1,0,0],[0,1,0],[0,0,1]]]}}]}"#;

struct Case {
    name: &'static str,
    /// Files written over the base project (`exp.yaml`, `data/…`); `None` content removes the file.
    files: Vec<(&'static str, Option<String>)>,
    /// Extra setup (links, large files).
    setup: Option<fn(&Path)>,
    args: Vec<&'static str>,
    code: i32,
    /// Applied to the lock file that a first run writes (lock cases only).
    lock_edit: Option<fn(&str) -> String>,
    /// Text that must appear: the place (`exp.yaml:3:5`, `` `data/demo-02.csv` line 3 ``) or the named file.
    place: &'static str,
}

fn yaml(name: &'static str, text: &str, place: &'static str) -> Case {
    Case {
        name,
        files: vec![("exp.yaml", Some(text.to_owned()))],
        setup: None,
        lock_edit: None,
        args: vec!["validate", "exp.yaml"],
        code: 2,
        place,
    }
}

fn base_with(name: &'static str, from: &str, to: &str, place: &'static str) -> Case {
    assert!(BASE.contains(from), "{name}: `{from}` not in the base experiment");
    yaml(name, &BASE.replacen(from, to, 1), place)
}

fn set(name: &'static str, value: &'static str, place: &'static str) -> Case {
    Case { args: vec!["validate", "exp.yaml", "--set", value], ..yaml(name, BASE, place) }
}

fn csv(name: &'static str, text: &str, place: &'static str) -> Case {
    Case {
        name,
        files: vec![("data/demo-02.csv", Some(text.to_owned()))],
        setup: None,
        lock_edit: None,
        args: vec!["run", "exp.yaml", "-j", "1"],
        code: 2,
        place,
    }
}

fn gmm(name: &'static str, text: &str, place: &'static str) -> Case {
    Case {
        name,
        files: vec![("exp.yaml", Some(GMM_EXP.to_owned())), ("models/m.json", Some(text.to_owned()))],
        setup: None,
        lock_edit: None,
        args: vec!["run", "exp.yaml", "-j", "1"],
        code: 2,
        place,
    }
}

/// An experiment that loads a robot and maps a line to the arm's joints.
const ROBOT_EXP: &str = "\
name: arm
stages:
  robot:
    kind: load_robot
    params: { file: robots/r.urdf }
";

/// The shipped Nao with one edit, loaded by `load_robot`.
fn urdf(name: &'static str, from: &str, to: &str, place: &'static str) -> Case {
    let nao = std::fs::read_to_string("experiments/robots/nao.urdf").unwrap();
    let text = nao.replacen(from, to, 1);
    assert_ne!(text, nao, "{name}: the edit applies");
    Case {
        name,
        files: vec![("exp.yaml", Some(ROBOT_EXP.to_owned())), ("robots/r.urdf", Some(text))],
        setup: None,
        lock_edit: None,
        args: vec!["run", "exp.yaml", "-j", "1"],
        code: 2,
        place,
    }
}

fn lock(name: &'static str, edit: fn(&str) -> String, place: &'static str) -> Case {
    Case {
        name,
        files: vec![],
        setup: Some(write_lock),
        lock_edit: Some(edit),
        args: vec!["check", "exp.yaml", "-j", "1"],
        code: 2,
        place,
    }
}

/// The lock cases write a real lock first (by running), then apply their edit to it.
fn write_lock(dir: &Path) {
    let out = common::lfd(dir, &["run", "exp.yaml", "-j", "1"]);
    assert_eq!(out.status.code(), Some(0), "{}", common::stderr(&out));
}

const HEADER: &str = "t,x,y,bin.x,bin.y,file.x,file.y";

fn rows(n: usize) -> String {
    let mut out = String::new();
    for i in 0..n {
        let _ = writeln!(out, "{},0.1,0.2,0.8,0.8,0.5,0.5", f64::from(i as u32) * 0.1);
    }
    out
}

fn cases() -> Vec<Case> {
    let big_number = "9".repeat(5_000_000);
    vec![
        // The experiment file.
        yaml("yaml syntax", "stages: { demos: [1, 2\n", "exp.yaml:"),
        yaml("tab indentation", "stages:\n\tdemos: 1\n", "exp.yaml:2:"),
        yaml("not a map", "- a\n- b\n", "exp.yaml:1:1"),
        yaml("empty file", "", "exp.yaml"),
        yaml("only a comment", "# nothing\n", "exp.yaml"),
        yaml("no stages", "name: x\n", "exp.yaml:1:1"),
        yaml("stages empty", "stages: {}\n", "exp.yaml:1:9"),
        base_with("unknown top-level key", "seed: 5", "seed: 5\nsed: 6", "exp.yaml:3:1"),
        base_with("duplicate key", "seed: 5", "seed: 5\nseed: 6", "exp.yaml:3:1"),
        base_with("unknown kind", "kind: gmm", "kind: gmmm", "exp.yaml:16:11"),
        base_with("unknown param", "components: 2", "componnets: 2", "exp.yaml:18:15"),
        base_with("param wrong type", "samples: 40", "samples: forty", "exp.yaml:10:24"),
        base_with("param out of range", "samples: 40", "samples: 1", "exp.yaml:10:24"),
        base_with("param NaN", "components: 2 }", "components: 2, reg_covar: .nan }", "exp.yaml:18:"),
        base_with("tol not a number", "components: 2 }", "components: 2, tol: \"abc\" }", "exp.yaml:18:"),
        base_with("unknown method", "method: resample", "method: resampel", "exp.yaml:10:"),
        base_with("negative seed", "seed: 5", "seed: -5", "exp.yaml:2:7"),
        base_with("dangling wire", "demos: demos/demos", "demos: demoz/demos", "exp.yaml:9:"),
        base_with("unknown output", "demos: demos/demos", "demos: demos/demoz", "exp.yaml:9:"),
        base_with(
            "wrong port type",
            "constraints: constraints/constraints",
            "constraints: aligned/demos",
            "exp.yaml:17:28",
        ),
        base_with("missing input", "    inputs: { demos: aligned/demos }\n", "", "exp.yaml:"),
        base_with("cycle", "demos: demos/demos", "demos: constraints/constraints", "exp.yaml:"),
        base_with("bad stage id", "  aligned:", "  ali/gned:", "exp.yaml:7:3"),
        base_with("reserved name", "name: demo", "name: runs", "exp.yaml:1:7"),
        base_with("name not an id", "name: demo", "name: \"a b\"", "exp.yaml:1:7"),
        base_with("name read as a boolean", "name: demo", "name: y", "YAML read this one as a boolean"),
        base_with("name read as a number", "name: demo", "name: 1e3", "YAML read this one as a number"),
        base_with("unknown params reference", "samples: 40", "samples: \"${params.sample}\"", "exp.yaml:10:"),
        base_with("description not a string", "seed: 5", "seed: 5\ndescription: [1]", "exp.yaml:3:"),
        // Cluster resources of a stage.
        base_with("resources not a map", "components: 2 }", "components: 2 }\n    resources: 4", "exp.yaml:19:16"),
        base_with(
            "resources zero cores",
            "components: 2 }",
            "components: 2 }\n    resources: { cores: 0 }",
            "exp.yaml:19:25",
        ),
        base_with(
            "resources bad memory",
            "components: 2 }",
            "components: 2 }\n    resources: { memory: 4Q }",
            "exp.yaml:19:26",
        ),
        base_with(
            "resources zero time",
            "components: 2 }",
            "components: 2 }\n    resources: { time: 0m }",
            "exp.yaml:19:24",
        ),
        base_with(
            "resources bad time",
            "components: 2 }",
            "components: 2 }\n    resources: { time: soon }",
            "exp.yaml:19:24",
        ),
        base_with(
            "resources unknown key",
            "components: 2 }",
            "components: 2 }\n    resources: { gpus: 1 }",
            "exp.yaml:19:18",
        ),
        base_with("empty matrix", "seed: 5", "seed: 5\nmatrix: { gmm.components: [] }", "exp.yaml:3:"),
        base_with("matrix key malformed", "seed: 5", "seed: 5\nmatrix: { components: [1, 2] }", "exp.yaml:3:"),
        base_with(
            "matrix of 10^12",
            "seed: 5",
            &format!(
                "seed: 5\nmatrix:\n  gmm.components: [{l}]\n  gmm.restarts: [{l}]\n  gmm.max_iter: [{l}]\n  aligned.samples: [{l}]\n",
                l = (1..=1000).map(|i| i.to_string()).collect::<Vec<_>>().join(",")
            ),
            "exp.yaml:4:",
        ),
        base_with(
            "matrix of 10^6",
            "seed: 5",
            &format!(
                "seed: 5\nmatrix:\n  gmm.components: [{l}]\n  gmm.restarts: [{l}]\n",
                l = (1..=1000).map(|i| i.to_string()).collect::<Vec<_>>().join(",")
            ),
            "exp.yaml:4:",
        ),
        base_with("bad tolerance key", "seed: 5", "seed: 5\ntolerances: { nosuch/out: { abs: 1 } }", "exp.yaml:3:"),
        base_with("components range", "components: 2", "components: { min: 5, max: 2 }", "exp.yaml:18:"),
        base_with("restarts 10^6", "components: 2 }", "components: 2, restarts: 1000000 }", "exp.yaml:18:"),
        base_with("max_iter huge", "components: 2 }", "components: 2, max_iter: 1000000000 }", "exp.yaml:18:"),
        base_with("align samples huge", "samples: 40", "samples: 1000000", "exp.yaml:10:24"),
        base_with("pattern leaves the project", "files: data/*.csv", "files: \"../../x/*.csv\"", "exp.yaml:6:"),
        base_with("pattern absolute", "files: data/*.csv", "files: /etc/passwd", "exp.yaml:6:"),
        base_with("pattern bad glob", "files: data/*.csv", "files: \"data/[*.csv\"", "exp.yaml:6:"),
        base_with("duplicate stage id", "  aligned:", "  demos:", "exp.yaml:7:3"),
        yaml(
            "synth demos 10^9",
            "stages:\n  d:\n    kind: synth_demos\n    params: { task: mouse, mouse: { demos: 1000000000 } }\n",
            "exp.yaml:4:",
        ),
        yaml(
            "synth demos 20000",
            "stages:\n  d:\n    kind: synth_demos\n    params: { task: obstacle, obstacle: { demos: 20000 } }\n",
            "exp.yaml:4:",
        ),
        yaml(
            "gmr samples huge",
            "stages:\n  m:\n    kind: load_gmm\n    params: { file: m.json }\n  r:\n    kind: gmr\n    inputs: { model: m/model }\n    params: { samples: 1000001 }\n",
            "exp.yaml:8:",
        ),
        yaml("deep nesting", &format!("stages: {}{}\n", "[".repeat(10_000), "]".repeat(10_000)), "exp.yaml:1:"),
        yaml(
            "one huge line",
            &format!("stages: {{ a: {{ kind: align, params: {{ samples: [{}] }} }} }}\n", "1,".repeat(2_000_000)),
            "exp.yaml:1:",
        ),
        yaml("huge scalar", &format!("stages:\n  a:\n    kind: \"{}\"\n", "x".repeat(5_000_000)), "exp.yaml:3:"),
        Case {
            name: "yaml not utf-8",
            files: vec![],
            setup: Some(|d| std::fs::write(d.join("exp.yaml"), b"stages:\n  a: \xff\xfe\n").unwrap()),
            ..yaml("", "", "exp.yaml")
        },
        // Overrides.
        set("set without =", "aligned.samples", "--set:1:1"),
        set("set bad path", "samples=3", "--set:1:1"),
        set("set unknown stage", "nosuch.samples=3", "--set:1:1"),
        set("set value syntax", "aligned.samples=[1,", "--set:1:"),
        set("set value type", "aligned.samples=abc", "--set:1:17"),
        set("set value range", "aligned.samples=0", "--set:1:17"),
        set("set unknown param", "aligned.smaples=10", "--set:1:"),
        // A param naming what the data lack (an input to fix: exit 2, naming the stage and the name).
        Case {
            args: vec!["run", "exp.yaml", "-j", "1"],
            ..base_with(
                "object not in the demos",
                "objects: [file, bin]",
                "objects: [file, cup]",
                "object `cup` is not in the demos",
            )
        },
        // Demonstration CSVs (an input to fix: exit 2, naming the file and line).
        csv("ragged row", &format!("{HEADER}\n0,0.1,0.2,0.8,0.8,0.5,0.5\n0.1,0.1\n"), "`data/demo-02.csv` line 3"),
        csv("not a number", &format!("{HEADER}\n0,0.1,abc,0.8,0.8,0.5,0.5\n{}", rows(3)), "`data/demo-02.csv` line 2"),
        csv("NaN", &format!("{HEADER}\n0,0.1,NaN,0.8,0.8,0.5,0.5\n"), "`data/demo-02.csv` line 2"),
        csv("infinity", &format!("{HEADER}\n0,inf,0.2,0.8,0.8,0.5,0.5\n"), "`data/demo-02.csv` line 2"),
        csv("missing column", "t,x,bin.x,bin.y,file.x,file.y\n0,1,2,3,4,5\n", "`data/demo-02.csv` line 1"),
        csv("duplicate column", "t,x,y,x,bin.x,bin.y,file.x,file.y\n", "`data/demo-02.csv` line 1"),
        csv("unknown column", "t,x,y,speed,bin.x,bin.y,file.x,file.y\n", "`data/demo-02.csv` line 1"),
        csv(
            "time goes back",
            &format!("{HEADER}\n0,0.1,0.2,0.8,0.8,0.5,0.5\n0,0.1,0.2,0.8,0.8,0.5,0.5\n"),
            "`data/demo-02.csv` line 3",
        ),
        csv("empty csv", "", "`data/demo-02.csv`"),
        csv("header only", &format!("{HEADER}\n"), "`data/demo-02.csv`"),
        csv(
            "other columns than the first file",
            "t,x,y,z,bin.x,bin.y,bin.z\n0,1,2,3,4,5,6\n1,1,2,3,4,5,6\n",
            "`data/demo-02.csv`",
        ),
        csv("5 MB number", &format!("{HEADER}\n0,{big_number},0.2,0.8,0.8,0.5,0.5\n"), "`data/demo-02.csv` line 2"),
        csv(
            "CRLF line numbers",
            &format!("{HEADER}\r\n0,0.1,0.2,0.8,0.8,0.5,0.5\r\n0.1,x,0.2,0.8,0.8,0.5,0.5\r\n"),
            "`data/demo-02.csv` line 3",
        ),
        csv("quoted garbage", &format!("{HEADER}\n\"0,0.1,0.2,0.8,0.8,0.5,0.5\n"), "`data/demo-02.csv`"),
        Case {
            name: "invalid utf-8 in csv",
            files: vec![],
            setup: Some(|d| std::fs::write(d.join("data/demo-02.csv"), b"t,x,y\n0,\xff\xfe,1\n").unwrap()),
            ..csv("", "", "`data/demo-02.csv`")
        },
        // GMM files.
        gmm("gmm not json", "{ frames: ", "`models/m.json`"),
        gmm("gmm missing field", r#"{"frames":[{"name":"file"}]}"#, "`models/m.json`"),
        gmm("gmm priors do not sum to 1", &GOOD_GMM.replace("[1.0]", "[0.5]"), "`models/m.json`"),
        gmm("gmm covariance not positive definite", &GOOD_GMM.replace("[[1,0,0]", "[[-1,0,0]"), "`models/m.json`"),
        gmm("gmm dimensions disagree", &GOOD_GMM.replace("[[0.0,0.0,0.0]]", "[[0.0,0.0]]"), "`models/m.json`"),
        gmm("gmm NaN", &GOOD_GMM.replace("[[0.0,0.0,0.0]]", "[[0.0,\"NaN\",0.0]]"), "`models/m.json`"),
        gmm("gmm no frames", r#"{"frames":[]}"#, "`models/m.json`"),
        Case {
            name: "gmm file missing",
            files: vec![("exp.yaml", Some(GMM_EXP.to_owned()))],
            ..gmm("", "", "models/m.json")
        },
        // Lock files (`check`: exit 2 with the place).
        lock(
            "lock truncated",
            |_| "lfd_lock: 1\nexperiment: demo\nstages:\n  demos:\n    kind: load_".into(),
            "exp.lock:",
        ),
        lock("lock not yaml", |_| "{ [".into(), "exp.lock:1:"),
        lock("lock unknown field", |l| format!("{l}\nextra: 1\n"), "exp.lock:"),
        lock("lock other version", |l| l.replacen("lfd_lock: 1", "lfd_lock: 7", 1), "exp.lock:2:1"),
        lock("lock hash not hex", |l| l.replacen("key: ", "key: zz", 1), "exp.lock:"),
        lock("lock empty", |_| String::new(), "exp.lock"),
        Case { name: "lock missing", ..lock("", |_| "@DELETE@".into(), "exp.lock") },
        // Paths and links.
        Case { name: "experiment missing", args: vec!["run", "nosuch.yaml"], ..yaml("", BASE, "nosuch.yaml") },
        Case { name: "experiment is a folder", args: vec!["run", "data"], ..yaml("", BASE, "data") },
        Case {
            name: "no file matches",
            args: vec!["run", "exp.yaml"],
            ..base_with("", "files: data/*.csv", "files: data/*.tsv", "data/*.tsv")
        },
        #[cfg(unix)]
        Case {
            name: "data link outside",
            setup: Some(|d| std::os::unix::fs::symlink("/etc/hostname", d.join("data/zz.csv")).unwrap()),
            args: vec!["run", "exp.yaml"],
            ..yaml("", BASE, "data/zz.csv")
        },
        #[cfg(unix)]
        Case {
            name: "dangling data link",
            setup: Some(|d| std::os::unix::fs::symlink(d.join("nowhere.csv"), d.join("data/zz.csv")).unwrap()),
            args: vec!["run", "exp.yaml"],
            ..yaml("", BASE, "data/zz.csv")
        },
        #[cfg(unix)]
        Case {
            name: "planted output link",
            setup: Some(|d| {
                std::fs::create_dir_all(d.join("artifacts/demo")).unwrap();
                std::os::unix::fs::symlink(std::env::temp_dir(), d.join("artifacts/demo/gmm")).unwrap();
            }),
            args: vec!["run", "exp.yaml"],
            ..yaml("", BASE, "artifacts/demo/gmm")
        },
        Case {
            name: "generate over existing data",
            args: vec!["generate", "mouse", "--out", "data", "--demos", "3"],
            ..yaml("", BASE, "data/demo-01.csv")
        },
        Case {
            name: "generate demos 10^8",
            args: vec!["generate", "mouse", "--out", "gen", "--demos", "100000000"],
            ..yaml("", BASE, "demos")
        },
        Case {
            name: "generate a timid roll twice",
            args: vec!["generate", "rollover-timid", "--out", "gen", "--demos", "2"],
            ..yaml("", BASE, "--demos 2")
        },
        #[cfg(target_os = "linux")]
        Case {
            name: "generate into a file",
            args: vec!["generate", "mouse", "--out", "/proc/version", "--force"],
            code: 3,
            ..yaml("", BASE, "/proc/version")
        },
        #[cfg(target_os = "linux")]
        Case {
            name: "diff html into /proc",
            setup: Some(write_lock),
            args: vec!["diff", "exp.lock", "exp.lock", "--html", "/proc/x.html"],
            code: 3,
            ..yaml("", BASE, "/proc/x.html")
        },
        urdf(
            "urdf unknown parent",
            r#"<parent link="RBicep"/>"#,
            r#"<parent link="RBiceps"/>"#,
            "`robots/r.urdf` line 490",
        ),
        urdf(
            "urdf missing limit",
            r#"<limit lower="0.0349066" upper="1.54462""#,
            "<limit",
            "joint `RElbowRoll` (revolute) has no `lower`/`upper` limit",
        ),
        urdf(
            "urdf non-finite origin",
            r#"<origin xyz="0.05595 0 0""#,
            r#"<origin xyz="inf 0 0""#,
            "joint `LWristYaw` has a non-finite origin",
        ),
        urdf("urdf cycle", r#"<child link="RShoulder"/>"#, r#"<child link="torso"/>"#, "`robots/r.urdf` line"),
        urdf("urdf not xml", "<robot", "robot", "`robots/r.urdf`"),
        urdf("urdf unknown mimic", r#"<mimic joint="LHipYawPitch""#, r#"<mimic joint="LHipYaw""#, "mimics `LHipYaw`"),
        Case { name: "jobs zero", args: vec!["run", "exp.yaml", "-j", "0"], ..yaml("", BASE, "-j") },
        Case { name: "unknown flag", args: vec!["run", "exp.yaml", "--nosuch"], ..yaml("", BASE, "--nosuch") },
    ]
}

#[test]
fn every_bad_input_is_refused_with_its_place_and_a_bounded_message() {
    let cases = cases();
    assert!(cases.len() >= 60, "{} cases", cases.len());
    let mut names: Vec<&str> = cases.iter().map(|c| c.name).collect();
    names.sort_unstable();
    names.dedup();
    assert_eq!(names.len(), cases.len(), "case names are unique");
    let mut failures = Vec::new();
    for case in &cases {
        let dir = common::project();
        std::fs::write(dir.path().join("exp.yaml"), BASE).unwrap();
        if let Some(setup) = case.setup {
            setup(dir.path());
        }
        if let Some(edit) = case.lock_edit {
            let lock = dir.path().join("exp.lock");
            match edit(&std::fs::read_to_string(&lock).unwrap()) {
                t if t == "@DELETE@" => std::fs::remove_file(&lock).unwrap(),
                t => std::fs::write(&lock, t).unwrap(),
            }
        }
        for (path, content) in &case.files {
            let p = dir.path().join(path);
            match content {
                Some(text) => {
                    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
                    std::fs::write(&p, text).unwrap();
                }
                None => std::fs::remove_file(&p).unwrap(),
            }
        }
        let out = common::lfd(dir.path(), &case.args);
        let text = format!("{}{}", common::stdout(&out), common::stderr(&out));
        let bytes = out.stdout.len() + out.stderr.len();
        let mut problems = Vec::new();
        if out.status.code() != Some(case.code) {
            problems.push(format!("exit {:?}, wanted {}", out.status.code(), case.code));
        }
        if !text.contains(case.place) {
            problems.push(format!("does not name `{}`", case.place));
        }
        if bytes > SCREEN {
            problems.push(format!("printed {bytes} bytes"));
        }
        if text.contains("panicked") {
            problems.push("panicked".into());
        }
        if !problems.is_empty() {
            let shown: String = text.chars().take(1500).collect();
            failures.push(format!("{}: {}\n{shown}", case.name, problems.join("; ")));
        }
    }
    assert!(failures.is_empty(), "{} of {} cases failed:\n\n{}", failures.len(), cases.len(), failures.join("\n\n"));
}
