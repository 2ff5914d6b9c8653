//! Progress display for `pisces run`: an indicatif bar per step when stderr is a terminal,
//! one plain line per step otherwise (the sampler's summary of the step plus wall time).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use pisces_samplers::Progress;
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::Instant;

/// How progress is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// A bar per step (terminal).
    Bar,
    /// One line per step on stderr.
    Lines,
    /// Nothing.
    Quiet,
}

impl Mode {
    /// `Bar` when stderr is a terminal, `Lines` otherwise; `Quiet` if asked.
    pub fn detect(quiet: bool) -> Mode {
        if quiet {
            Mode::Quiet
        } else if std::io::stderr().is_terminal() {
            Mode::Bar
        } else {
            Mode::Lines
        }
    }
}

struct Current {
    bar: Option<ProgressBar>,
    started: Instant,
    label: String,
}

/// The [`Progress`] of the command line.
pub struct StepProgress {
    mode: Mode,
    current: Mutex<Option<Current>>,
}

impl StepProgress {
    pub fn new(mode: Mode) -> Self {
        StepProgress { mode, current: Mutex::new(None) }
    }

    /// Print a line on stderr without tearing a bar that is being drawn.
    pub fn println(&self, line: &str) {
        if self.mode == Mode::Quiet {
            return;
        }
        let cur = self.current.lock().unwrap_or_else(|p| p.into_inner());
        match cur.as_ref().and_then(|c| c.bar.as_ref()) {
            Some(bar) => bar.println(line),
            None => eprintln!("{line}"),
        }
    }
}

impl Progress for StepProgress {
    fn begin(&self, label: &str, total: u64) {
        if self.mode == Mode::Quiet {
            return;
        }
        let bar = (self.mode == Mode::Bar).then(|| {
            let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            let style = ProgressStyle::with_template("{prefix} [{bar:30.cyan/blue}] {pos}/{len} {elapsed_precise} (eta {eta})")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> ");
            bar.set_style(style);
            bar.set_prefix(label.to_string());
            bar
        });
        let mut cur = self.current.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(old) = cur.take().and_then(|c| c.bar) {
            old.finish_and_clear();
        }
        *cur = Some(Current { bar, started: Instant::now(), label: label.to_string() });
    }

    fn advance(&self, n: u64) {
        if self.mode != Mode::Bar {
            return;
        }
        let cur = self.current.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(bar) = cur.as_ref().and_then(|c| c.bar.as_ref()) {
            bar.inc(n);
        }
    }

    fn end(&self, summary: &str) {
        if self.mode == Mode::Quiet {
            return;
        }
        let mut cur = self.current.lock().unwrap_or_else(|p| p.into_inner());
        let (secs, label) = match cur.take() {
            Some(c) => {
                if let Some(bar) = c.bar {
                    bar.finish_and_clear();
                }
                (c.started.elapsed().as_secs_f64(), c.label)
            }
            None => (0.0, String::new()),
        };
        let text = if summary.is_empty() { label } else { summary.to_string() };
        eprintln!("{text} [{secs:.2} s]");
    }
}
