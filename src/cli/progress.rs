//! Progress display for `pisces run`: an indicatif bar per step when stderr is a terminal,
//! one plain line per step otherwise (the sampler's summary of the step plus wall time).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use pisces_samplers::{Progress, StepRecord};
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

struct State {
    current: Option<Current>,
    /// The line of the step that just ended, held back until [`StepProgress::step_done`]
    /// can add the step's diagnostics (e.g. TMCMC's ln S) to it.
    pending: Option<String>,
}

/// The [`Progress`] of the command line.
pub struct StepProgress {
    mode: Mode,
    state: Mutex<State>,
}

impl StepProgress {
    pub fn new(mode: Mode) -> Self {
        StepProgress { mode, state: Mutex::new(State { current: None, pending: None }) }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn emit(st: &State, line: &str) {
        match st.current.as_ref().and_then(|c| c.bar.as_ref()) {
            Some(bar) => bar.println(line),
            None => super::eprint_line(line),
        }
    }

    /// Print a line on stderr (after any held-back step line) without tearing a bar.
    pub fn println(&self, line: &str) {
        if self.mode == Mode::Quiet {
            return;
        }
        let mut st = self.lock();
        if let Some(p) = st.pending.take() {
            Self::emit(&st, &p);
        }
        Self::emit(&st, line);
    }

    /// A step is complete: print its line, with the log-increment of the evidence from the
    /// step's diagnostics (ln S) when the sampler's own summary does not show it.
    pub fn step_done(&self, record: &StepRecord) {
        if self.mode == Mode::Quiet {
            return;
        }
        let mut st = self.lock();
        if let Some(mut line) = st.pending.take() {
            if let Some(ln_s) = record.ln_s().filter(|v| v.is_finite())
                && !line.contains("ln S")
            {
                let at = line.rfind(" [").unwrap_or(line.len());
                line.insert_str(at, &format!(", ln S {ln_s:.4}"));
            }
            Self::emit(&st, &line);
        }
    }

    /// Print whatever line is held back.
    pub fn flush(&self) {
        if self.mode == Mode::Quiet {
            return;
        }
        let mut st = self.lock();
        if let Some(p) = st.pending.take() {
            Self::emit(&st, &p);
        }
    }
}

impl Progress for StepProgress {
    fn begin(&self, label: &str, total: u64) {
        if self.mode == Mode::Quiet {
            return;
        }
        let mut st = self.lock();
        if let Some(p) = st.pending.take() {
            Self::emit(&st, &p);
        }
        if let Some(old) = st.current.take().and_then(|c| c.bar) {
            old.finish_and_clear();
        }
        let bar = (self.mode == Mode::Bar).then(|| {
            let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            let style =
                ProgressStyle::with_template("{prefix} [{bar:30.cyan/blue}] {pos}/{len} {elapsed_precise} (eta {eta})")
                    .unwrap_or_else(|_| ProgressStyle::default_bar())
                    .progress_chars("=> ");
            bar.set_style(style);
            bar.set_prefix(label.to_string());
            bar
        });
        st.current = Some(Current { bar, started: Instant::now(), label: label.to_string() });
    }

    fn advance(&self, n: u64) {
        if self.mode != Mode::Bar {
            return;
        }
        let st = self.lock();
        if let Some(bar) = st.current.as_ref().and_then(|c| c.bar.as_ref()) {
            bar.inc(n);
        }
    }

    fn end(&self, summary: &str) {
        if self.mode == Mode::Quiet {
            return;
        }
        let mut st = self.lock();
        if let Some(p) = st.pending.take() {
            Self::emit(&st, &p);
        }
        let (secs, label) = match st.current.take() {
            Some(c) => {
                if let Some(bar) = c.bar {
                    bar.finish_and_clear();
                }
                (Some(c.started.elapsed().as_secs_f64()), c.label)
            }
            None => (None, String::new()),
        };
        let text = if summary.is_empty() { label } else { summary.to_string() };
        match secs {
            // A step's line waits for its diagnostics.
            Some(secs) => st.pending = Some(format!("{text} [{secs:.2} s]")),
            // A message outside any step (e.g. "resumed from the checkpoint").
            None => super::eprint_line(&text),
        }
    }
}
