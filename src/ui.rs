//! Progress on stderr: one line per stage (cache hit or miss, time), bars for long stages on a terminal.

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use pipeline::exec::{Observer, Outcome};
use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::Duration;

/// Draws stage progress; plain lines when stderr is not a terminal.
pub struct Progress {
    multi: Option<MultiProgress>,
    bars: Mutex<BTreeMap<String, ProgressBar>>,
}

impl Progress {
    pub fn new() -> Self {
        let multi =
            std::io::stderr().is_terminal().then(|| MultiProgress::with_draw_target(ProgressDrawTarget::stderr()));
        Self { multi, bars: Mutex::new(BTreeMap::new()) }
    }

    fn line(&self, text: &str) {
        match &self.multi {
            Some(m) => {
                let _ = m.println(text);
            }
            None => say!("{text}"),
        }
    }
}

pub fn format_duration(d: Duration) -> String {
    let ms = d.as_secs_f64() * 1e3;
    if ms < 1.0 {
        format!("{:.0} µs", ms * 1e3)
    } else if ms < 1000.0 {
        format!("{ms:.1} ms")
    } else {
        format!("{:.2} s", ms / 1e3)
    }
}

impl Observer for Progress {
    fn started(&self, label: &str) {
        if let Some(m) = &self.multi {
            let bar = m.add(ProgressBar::new(1000));
            bar.set_style(
                ProgressStyle::with_template("  {spinner} {msg:40} [{bar:30}] {percent:>3}% {elapsed}")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            bar.set_message(label.to_owned());
            bar.enable_steady_tick(Duration::from_millis(120));
            if let Ok(mut bars) = self.bars.lock() {
                bars.insert(label.to_owned(), bar);
            }
        }
    }

    fn progress(&self, label: &str, fraction: f64, message: &str) {
        if let Ok(bars) = self.bars.lock()
            && let Some(bar) = bars.get(label)
        {
            bar.set_position((fraction * 1000.0) as u64);
            if message.is_empty() {
                bar.set_message(label.to_owned());
            } else {
                bar.set_message(format!("{label}: {message}"));
            }
        }
    }

    fn finished(&self, label: &str, outcome: &Outcome) {
        if let Ok(mut bars) = self.bars.lock()
            && let Some(bar) = bars.remove(label)
        {
            bar.finish_and_clear();
            if let Some(m) = &self.multi {
                m.remove(&bar);
            }
        }
        let text = match outcome {
            Outcome::Done(d) if d.trusted => {
                format!("  trusted {label}  (a verified cache entry; not recomputed)")
            }
            Outcome::Done(d) if d.hit => {
                format!("  cached  {label}  ({})", format_duration(d.duration))
            }
            Outcome::Done(d) => format!("  ran     {label}  ({})", format_duration(d.duration)),
            Outcome::Failed(_) => format!("  FAILED  {label}"),
            Outcome::CheckFailed(..) => {
                format!("  FAILED  {label}  (its outputs are kept for the figures and the report)")
            }
            Outcome::Skipped(up) => format!("  skipped {label} (upstream `{up}` did not finish)"),
            Outcome::Cancelled => format!("  stopped {label}"),
        };
        self.line(&text);
    }

    fn warn(&self, message: &str) {
        self.line(&format!("warning: {message}"));
    }
}
