//! Progress bars on stderr, the same for every command: counted in path-steps,
//! drawn only when stderr is a terminal, only once the work has taken more than a
//! second, and never with the global `--quiet`.

use cito_engine::Progress;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The global `--quiet`: no progress bar, no summary or timing line.
static QUIET: AtomicBool = AtomicBool::new(false);

/// Sets the global `--quiet` (at start, from the command line).
pub(crate) fn set_quiet(quiet: bool) {
    QUIET.store(quiet, Ordering::Relaxed);
}

/// Whether `--quiet` was given.
pub(crate) fn quiet() -> bool {
    QUIET.load(Ordering::Relaxed)
}

/// A progress bar over `total` path-steps (see the module doc for when it shows).
pub(crate) struct Bar {
    bar: ProgressBar,
    start: Instant,
    done: AtomicU64,
    shown: Mutex<bool>,
    enabled: bool,
}

impl Bar {
    /// A bar of `total` path-steps, labelled `label` (the command, or what it runs).
    pub(crate) fn new(total: u64, label: &str) -> Self {
        let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden());
        let template =
            format!("{label} {{bar:40}} {{percent:>3}}%  {{elapsed}} elapsed, {{eta}} left");
        bar.set_style(ProgressStyle::with_template(&template).expect("valid template"));
        Bar {
            bar,
            start: Instant::now(),
            done: AtomicU64::new(0),
            shown: Mutex::new(false),
            enabled: !quiet() && std::io::stderr().is_terminal(),
        }
    }

    /// Runs `f` (which prints) with the bar hidden.
    pub(crate) fn suspend<R>(&self, f: impl FnOnce() -> R) -> R {
        self.bar.suspend(f)
    }

    /// Clears the bar (before the command prints its result).
    pub(crate) fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl Progress for Bar {
    fn advance(&self, path_steps: u64) {
        if !self.enabled {
            return;
        }
        let done = self.done.fetch_add(path_steps, Ordering::Relaxed) + path_steps;
        if self.start.elapsed() > Duration::from_secs(1) {
            let mut shown = self.shown.lock().expect("progress lock");
            if !*shown {
                self.bar.set_draw_target(ProgressDrawTarget::stderr());
                *shown = true;
            }
        }
        self.bar.set_position(done);
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        self.bar.finish_and_clear();
    }
}
