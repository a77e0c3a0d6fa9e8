//! `lfd record mouse` end to end: the server refuses what is not its own, and in a real browser (headless
//! Chromium driven through the DevTools protocol) three strokes drawn with the mouse are saved as CSV demos, "learn"
//! draws exactly the reproduction the engine wrote, dragging an object learns again, and saving after an undo asks
//! before it removes a demo.

use headless_chrome::Tab;
use headless_chrome::protocol::cdp::Input;
use headless_chrome::protocol::cdp::Page::CaptureScreenshotFormatOption;

mod browser;
use std::io::{BufRead as _, BufReader, Read as _, Write as _};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The recorder running in a temporary project, stopped (Ctrl-C) when dropped.
struct Recorder {
    child: Child,
    address: String,
    dir: tempfile::TempDir,
}

impl Recorder {
    fn start() -> Self {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(".git"), "").unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_lfd"))
            .args(["record", "mouse", "--out", "demos", "-j", "1"])
            .current_dir(dir.path())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(child.stderr.as_mut().unwrap()).read_line(&mut line).unwrap();
        let address = line
            .split("http://")
            .nth(1)
            .and_then(|s| s.split('/').next())
            .unwrap_or_else(|| panic!("{line}"))
            .to_owned();
        Self { child, address, dir }
    }

    fn demos(&self) -> PathBuf {
        self.dir.path().join("demos")
    }

    /// Stops the server as Ctrl-C does; its exit status.
    fn stop(mut self) -> std::process::ExitStatus {
        Command::new("kill").args(["-INT", &self.child.id().to_string()]).status().unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s;
            }
            assert!(Instant::now() < deadline, "the recorder did not stop on SIGINT");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        let _ = self.child.kill();
    }
}

/// A raw HTTP/1.1 request; the status code and body.
fn request(address: &str, host: &str, head: &str, body: &[u8]) -> (u16, String) {
    let mut s = std::net::TcpStream::connect(address).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    write!(s, "{head} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\nContent-Length: {}\r\n\r\n", body.len())
        .unwrap();
    s.write_all(body).unwrap();
    let mut reply = String::new();
    s.read_to_string(&mut reply).unwrap();
    let status = reply.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    (status, reply.split("\r\n\r\n").nth(1).unwrap_or("").to_owned())
}

#[test]
fn the_server_answers_only_its_own_routes_and_bodies() {
    let r = Recorder::start();
    let a = r.address.clone();
    assert_eq!(request(&a, &a, "GET /", b"").0, 200);
    // Another host name (a page elsewhere reaching the port through DNS rebinding) is refused.
    assert_eq!(request(&a, "attacker.example:80", "GET /api/demos", b"").0, 403);
    assert_eq!(request(&a, &a, "GET /../../etc/passwd", b"").0, 404);
    assert_eq!(request(&a, &a, "DELETE /api/save", b"").0, 405);
    let (code, body) = request(&a, &a, "POST /api/save", br#"{"demos": [], "path": "/tmp/x"}"#);
    assert_eq!(code, 400, "{body}");
    assert!(body.contains("unknown field `path`"), "{body}");
    let big = vec![b' '; (8 << 20) + 10];
    assert_eq!(request(&a, &a, "POST /api/save", &big).0, 413);
    // A stroke whose times go back, or a NaN, is refused with the reason; nothing is written.
    let back = br#"{"demos": [{"points": [[0, 0.1, 0.1], [0, 0.2, 0.2]], "objects": {"file": [0.5, 0.5], "bin": [0.8, 0.2]}}]}"#;
    let (code, body) = request(&a, &a, "POST /api/save", back);
    assert_eq!(code, 422, "{body}");
    assert!(body.contains("times must increase"), "{body}");
    assert!(!r.demos().join("demo-01.csv").exists());
    // Learning without demos names the stage that failed.
    let (code, body) = request(
        &a,
        &a,
        "POST /api/learn",
        br#"{"start": [0.1, 0.2], "objects": {"file": [0.5, 0.5], "bin": [0.8, 0.2]}}"#,
    );
    assert_eq!(code, 422, "{body}");
    assert!(body.contains("stage `demos` failed"), "{body}");
    assert!(r.stop().success());
}

fn eval(tab: &Tab, js: &str) -> serde_json::Value {
    browser::eval(tab, js)
}

/// Waits until `js` is true in the page.
fn wait_for(tab: &Tab, js: &str) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while eval(tab, js) != serde_json::Value::Bool(true) {
        let error = eval(tab, "document.body.dataset.error || null");
        assert!(error.is_null(), "the page threw: {error}");
        assert!(
            Instant::now() < deadline,
            "timed out waiting for `{js}`; status: {}",
            eval(tab, "document.getElementById('status').textContent")
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn mouse(tab: &Tab, kind: Input::DispatchMouseEventTypeOption, (x, y): (f64, f64), held: bool) {
    tab.call_method(Input::DispatchMouseEvent {
        Type: kind,
        x,
        y,
        modifiers: None,
        timestamp: None,
        button: Some(Input::MouseButton::Left),
        buttons: Some(u32::from(held)),
        click_count: Some(1),
        force: None,
        tangential_pressure: None,
        tilt_x: None,
        tilt_y: None,
        twist: None,
        delta_x: None,
        delta_y: None,
        pointer_Type: None,
    })
    .unwrap();
}

/// Drags the mouse through `path` (workspace coordinates) on the canvas whose box is `bx`.
fn drag(tab: &Tab, bx: &Canvas, path: &[[f64; 2]]) {
    use Input::DispatchMouseEventTypeOption::{MouseMoved, MousePressed, MouseReleased};
    mouse(tab, MouseMoved, bx.px(path[0]), false);
    mouse(tab, MousePressed, bx.px(path[0]), true);
    for p in &path[1..] {
        mouse(tab, MouseMoved, bx.px(*p), true);
    }
    mouse(tab, MouseReleased, bx.px(path[path.len() - 1]), false);
}

/// The canvas on the page: its left, top and size in CSS pixels.
struct Canvas {
    left: f64,
    top: f64,
    size: f64,
}

impl Canvas {
    fn px(&self, p: [f64; 2]) -> (f64, f64) {
        (self.left + p[0] * self.size, self.top + (1.0 - p[1]) * self.size)
    }
}

/// A reaching stroke start → file → bin through `samples` points, with a bump of `bend`.
fn stroke(start: [f64; 2], file: [f64; 2], bin: [f64; 2], bend: f64, samples: usize) -> Vec<[f64; 2]> {
    (0..samples)
        .map(|i| {
            let s = i as f64 / (samples - 1) as f64;
            let (a, b, u) = if s < 0.5 { (start, file, s * 2.0) } else { (file, bin, s * 2.0 - 1.0) };
            let w = (1.0 - (std::f64::consts::PI * u).cos()) / 2.0;
            let bump = bend * (std::f64::consts::TAU * s).sin();
            [a[0] + (b[0] - a[0]) * w, a[1] + (b[1] - a[1]) * w + bump]
        })
        .collect()
}

fn reproduction_in(artifacts: &Path) -> serde_json::Value {
    let t: serde_json::Value =
        serde_json::from_slice(&std::fs::read(artifacts.join("reproduction/trajectory.json")).unwrap()).unwrap();
    t["mean"].clone()
}

#[test]
fn three_strokes_drawn_in_a_browser_are_saved_learned_and_drawn() {
    let Some(browser) = browser::browser("the recorder's page") else { return };
    let r = Recorder::start();
    let tab = browser.new_tab().unwrap();
    let errors = browser::errors(&tab);
    tab.navigate_to(&format!("http://{}/", r.address)).unwrap().wait_until_navigated().unwrap();
    wait_for(&tab, "document.body.dataset.ready === '1'");
    let b = eval(
        &tab,
        "(() => { const r = document.getElementById('canvas').getBoundingClientRect(); return JSON.stringify([r.left, r.top, r.width]); })()",
    );
    let b: serde_json::Value = serde_json::from_str(b.as_str().unwrap()).unwrap();
    let bx = Canvas { left: b[0].as_f64().unwrap(), top: b[1].as_f64().unwrap(), size: b[2].as_f64().unwrap() };
    // Three demos, the file and the bin dragged to new places before the second and the third.
    let start = [0.15, 0.3];
    let mut file = [0.5, 0.5];
    let mut bin = [0.85, 0.8];
    let places = [([0.5, 0.5], [0.85, 0.8]), ([0.45, 0.65], [0.8, 0.3]), ([0.6, 0.4], [0.9, 0.75])];
    for (k, (f, b)) in places.iter().enumerate() {
        if k > 0 {
            drag(&tab, &bx, &[file, [f64::midpoint(file[0], f[0]), f64::midpoint(file[1], f[1])], *f]);
            drag(&tab, &bx, &[bin, [f64::midpoint(bin[0], b[0]), f64::midpoint(bin[1], b[1])], *b]);
            file = *f;
            bin = *b;
        }
        let from = [start[0] + 0.03 * k as f64, start[1] - 0.02 * k as f64];
        drag(&tab, &bx, &stroke(from, file, bin, 0.03 * (k as f64 - 1.0), 60));
    }
    assert_eq!(eval(&tab, "window.lfd.state.strokes.length"), serde_json::json!(3));
    tab.find_element("#save").unwrap().click().unwrap();
    wait_for(&tab, "document.body.dataset.saved === '3'");
    for (k, (f, b)) in places.iter().enumerate() {
        let text = std::fs::read_to_string(r.demos().join(format!("demo-{:02}.csv", k + 1))).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some("t,x,y,bin.x,bin.y,file.x,file.y"));
        let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
        assert!(rows.len() >= 30, "demo {}: {} samples", k + 1, rows.len());
        assert_eq!(rows[0][0], 0.0);
        assert!(rows.windows(2).all(|w| w[1][0] > w[0][0]), "times increase");
        // The objects where they were dragged to (to the pixel), and the stroke ending on the bin.
        for (got, want) in [(&rows[0][3..5], b), (&rows[0][5..7], f)] {
            assert!(
                (got[0] - want[0]).abs() < 2.0 / bx.size && (got[1] - want[1]).abs() < 2.0 / bx.size,
                "{got:?} vs {want:?}"
            );
        }
        let last = rows.last().unwrap();
        assert!((last[1] - b[0]).abs() < 0.01 && (last[2] - b[1]).abs() < 0.01, "{last:?}");
    }

    // Learn: the page draws the reproduction the engine wrote into the artifacts, number for number.
    tab.find_element("#learn").unwrap().click().unwrap();
    wait_for(&tab, "document.body.dataset.learned === '1'");
    let drawn = eval(&tab, "JSON.stringify(window.lfd.drawn)");
    let drawn: serde_json::Value = serde_json::from_str(drawn.as_str().unwrap()).unwrap();
    let artifacts = r.dir.path().join(eval(&tab, "window.lfd.state.learned.artifacts").as_str().unwrap());
    assert_eq!(drawn, reproduction_in(&artifacts));
    assert_eq!(drawn.as_array().unwrap().len(), 200);

    // The screenshot: not blank, and the reproduction's orange where the path is.
    let png = tab.capture_screenshot(CaptureScreenshotFormatOption::Png, None, None, true).unwrap();
    let decoder = png::Decoder::new(std::io::Cursor::new(png));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.line_size / info.width as usize;
    let pixel = |x: usize, y: usize| {
        let i = y * info.line_size + x * channels;
        (buf[i], buf[i + 1], buf[i + 2])
    };
    let orange = |(r, g, b): (u8, u8, u8)| r > 190 && (90..160).contains(&g) && b < 60;
    let mut near = 0;
    let points = drawn.as_array().unwrap();
    for p in points.iter().step_by(10) {
        let (x, y) = bx.px([p[0].as_f64().unwrap(), p[1].as_f64().unwrap()]);
        let (x, y) = (x.round() as i64, y.round() as i64);
        let hit = (-3..=3).any(|dx| {
            (-3..=3).any(|dy| {
                let (px, py) = (x + dx, y + dy);
                px >= 0
                    && py >= 0
                    && (px as u32) < info.width
                    && (py as u32) < info.height
                    && orange(pixel(px as usize, py as usize))
            })
        });
        near += usize::from(hit);
    }
    assert!(
        near * 10 >= points.len().div_ceil(10) * 9,
        "only {near} of {} path samples drawn in orange",
        points.len().div_ceil(10)
    );
    let distinct: std::collections::BTreeSet<(u8, u8, u8)> = (0..info.height as usize)
        .step_by(7)
        .flat_map(|y| (0..info.width as usize).step_by(7).map(move |x| (x, y)))
        .map(|(x, y)| pixel(x, y))
        .collect();
    assert!(distinct.len() > 20, "the screenshot looks blank: {} colours", distinct.len());
    std::fs::write(
        r.dir.path().join("recorder.png"),
        tab.capture_screenshot(CaptureScreenshotFormatOption::Png, None, None, true).unwrap(),
    )
    .unwrap();
    if let Some(keep) = std::env::var_os("LFD_RECORDER_SCREENSHOT") {
        std::fs::copy(r.dir.path().join("recorder.png"), keep).unwrap();
    }

    // Dragging the bin learns again for its new place: a different reproduction, again the engine's.
    drag(&tab, &bx, &[bin, [0.8, 0.6], [0.7, 0.5]]);
    wait_for(&tab, "document.body.dataset.learned === '2'");
    let again: serde_json::Value =
        serde_json::from_str(eval(&tab, "JSON.stringify(window.lfd.drawn)").as_str().unwrap()).unwrap();
    assert_ne!(again, drawn);
    let artifacts = r.dir.path().join(eval(&tab, "window.lfd.state.learned.artifacts").as_str().unwrap());
    assert_eq!(again, reproduction_in(&artifacts));

    // Undo the last stroke and save: the page asks before demo-03 goes (the answer is yes here).
    eval(&tab, "window.confirm = (q) => { window.lfd.asked = q; return true; }");
    tab.find_element("#undo").unwrap().click().unwrap();
    tab.find_element("#save").unwrap().click().unwrap();
    wait_for(&tab, "document.body.dataset.saved === '2'");
    assert_eq!(eval(&tab, "window.lfd.asked"), serde_json::json!("Saving will remove demo-03.csv. Go on?"));
    assert!(!r.demos().join("demo-03.csv").exists());
    assert!(r.demos().join("demo-02.csv").exists());
    let errors = errors.lock().unwrap().clone();
    assert!(errors.is_empty(), "the page logged errors: {errors:?}");
    assert!(r.stop().success());
}
