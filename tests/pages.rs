//! Every HTML page lfd writes for the shipped experiments (reports, replay pages, a diff page) loads in a real
//! browser without a console error, an uncaught exception or an image that fails to load. With `LFD_PAGES_DIR`
//! (as `.ci/run` sets it, after running every shipped experiment into it), all pages found there are loaded;
//! without it, the test makes pages from a few quick shipped experiments itself.

mod browser;
mod common;

use common::{copy_dir, lfd, stderr};
use std::path::{Path, PathBuf};
use std::time::Duration;

fn html_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() && p.file_name().is_none_or(|n| n != ".cache") {
            html_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "html") {
            out.push(p);
        }
    }
}

#[test]
fn every_report_replay_and_diff_page_loads_without_an_error() {
    let Some(browser) = browser::browser("the report pages") else { return };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let made;
    let dir = if let Some(d) = std::env::var_os("LFD_PAGES_DIR") {
        PathBuf::from(d)
    } else {
        // A copy of a few quick shipped experiments (so that no lock file of the project is touched).
        made = tempfile::tempdir().unwrap();
        let project = made.path();
        std::fs::write(project.join(".git"), "").unwrap();
        for part in ["data/mouse-3", "data/mouse-4", "robots"] {
            copy_dir(&root.join("experiments").join(part), &project.join("experiments").join(part));
        }
        for exp in ["mouse-3", "mouse-4", "walk-baseline"] {
            let name = format!("experiments/{exp}.yaml");
            std::fs::copy(root.join(&name), project.join(&name)).unwrap();
            let out = lfd(project, &["run", &name]);
            assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        }
        let out = lfd(
            project,
            &["diff", "experiments/mouse-3.yaml", "experiments/mouse-4.yaml", "--html", "artifacts/diff.html"],
        );
        assert!(project.join("artifacts/diff.html").exists(), "{}", stderr(&out));
        project.join("artifacts")
    };
    let mut pages = Vec::new();
    html_files(&dir, &mut pages);
    pages.sort();
    assert!(pages.iter().any(|p| p.ends_with("report.html")), "no report.html under {}", dir.display());
    let mut problems = Vec::new();
    let mut figures = 0;
    for page in &pages {
        let tab = browser.new_tab().unwrap();
        let errors = browser::errors(&tab);
        tab.navigate_to(&format!("file://{}", page.display())).unwrap().wait_until_navigated().unwrap();
        std::thread::sleep(Duration::from_millis(300));
        let broken = browser::eval_json(
            &tab,
            "Array.from(document.images).filter((i) => !i.complete || i.naturalWidth === 0).map((i) => (i.alt || i.src).slice(0, 80))",
        );
        // A report of stages without figures (load and align only) has none; most pages have several.
        figures += browser::eval(&tab, "document.images.length + document.querySelectorAll('svg, canvas').length")
            .as_u64()
            .unwrap_or(0);
        let errors = errors.lock().unwrap().clone();
        if !errors.is_empty() || broken.as_array().is_some_and(|b| !b.is_empty()) {
            problems.push(format!("{}: errors {errors:?}, broken images {broken}", page.display()));
        }
        let _ = tab.close(true);
    }
    assert!(problems.is_empty(), "{} of {} pages have problems:\n{}", problems.len(), pages.len(), problems.join("\n"));
    assert!(figures >= pages.len() as u64, "only {figures} figures in {} pages", pages.len());
    eprintln!("{} pages with {figures} figures loaded without an error", pages.len());
}
