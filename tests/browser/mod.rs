//! A headless Chromium for the browser tests, driven through the DevTools protocol, and what a page reports.
#![allow(dead_code)]

use headless_chrome::protocol::cdp::types::Event;
use headless_chrome::protocol::cdp::{Log, Runtime};
use headless_chrome::{Browser, LaunchOptions, Tab};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The first Chromium (or Chrome) on `PATH`.
pub fn chromium() -> Option<PathBuf> {
    let candidates = ["chromium", "chromium-browser", "google-chrome"];
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths).flat_map(|d| candidates.iter().map(move |c| d.join(c))).find(|p| p.is_file())
    })
}

/// A headless browser, or `None` (with a message) where there is none and `LFD_REQUIRE_BROWSER` is not set.
pub fn browser(what: &str) -> Option<Browser> {
    let Some(path) = chromium() else {
        assert!(
            std::env::var_os("LFD_REQUIRE_BROWSER").is_none(),
            "LFD_REQUIRE_BROWSER is set but no chromium is on PATH"
        );
        eprintln!("no chromium on PATH: {what} not tested in a browser");
        return None;
    };
    let options = LaunchOptions::default_builder()
        .path(Some(path))
        .headless(true)
        .sandbox(false)
        .window_size(Some((1200, 900)))
        .idle_browser_timeout(Duration::from_secs(300))
        .build()
        .unwrap();
    Some(Browser::new(options).unwrap())
}

/// Collects the page's errors: console errors, uncaught exceptions and failed loads the browser logs.
pub fn errors(tab: &Tab) -> Arc<Mutex<Vec<String>>> {
    let seen = Arc::new(Mutex::new(Vec::new()));
    let sink = Arc::clone(&seen);
    tab.add_event_listener(Arc::new(move |event: &Event| {
        let message = match event {
            Event::LogEntryAdded(e) if e.params.entry.level == Log::LogEntryLevel::Error => {
                Some(e.params.entry.text.clone())
            }
            Event::RuntimeExceptionThrown(e) => Some(e.params.exception_details.text.clone()),
            Event::RuntimeConsoleAPICalled(e) if e.params.Type == Runtime::ConsoleAPICalledEventTypeOption::Error => {
                Some(format!("console.error: {:?}", e.params.args.first().and_then(|a| a.value.clone())))
            }
            _ => None,
        };
        if let Some(m) = message
            && let Ok(mut v) = sink.lock()
        {
            v.push(m);
        }
    }))
    .unwrap();
    tab.enable_log().unwrap();
    tab.enable_runtime().unwrap();
    seen
}

pub fn eval(tab: &Tab, js: &str) -> serde_json::Value {
    tab.evaluate(js, false).unwrap().value.unwrap_or(serde_json::Value::Null)
}

/// `js` evaluated to a JSON string, parsed.
pub fn eval_json(tab: &Tab, js: &str) -> serde_json::Value {
    let text = eval(tab, &format!("JSON.stringify({js})"));
    serde_json::from_str(text.as_str().unwrap_or("null")).unwrap()
}
