//! Progress display for `pisces run`: an indicatif bar per step when stderr is a terminal,
//! one plain line per step otherwise (the sampler's summary of the step plus wall time), and
//! within a long step a line every [`LINE_EVERY`] (a log of a 40-minute exact correction is
//! not silent for 40 minutes).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use pisces_samplers::{Progress, StepRecord};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Without a terminal, the interval between the lines of a step still running.
pub const LINE_EVERY: Duration = Duration::from_secs(60);

/// The line of a step still running: work done, elapsed time, and the time left at the
/// rate since the previous line (`window`: units done, time taken): the rate now, from the
/// second line on also for a resumed step that began with a burst answered from its journal.
fn running_line(label: &str, pos: u64, total: u64, elapsed: Duration, window: (u64, Duration)) -> String {
    let secs = elapsed.as_secs_f64();
    let (units, took) = window;
    let eta = if units > 0 && total >= pos {
        format!(", about {:.0} s left", took.as_secs_f64() * (total - pos) as f64 / units as f64)
    } else {
        String::new()
    };
    format!("{label}: {pos}/{total} after {secs:.0} s{eta}")
}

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
    total: u64,
    pos: u64,
    /// When the last line about this step was printed (lines mode), and `pos` then.
    last_line: Instant,
    last_pos: u64,
}

struct State {
    current: Option<Current>,
    /// The line of the step that just ended, held back until [`StepProgress::step_done`]
    /// can add the step's diagnostics (e.g. TMCMC's ln S) to it.
    pending: Option<String>,
}

/// A hook called as work is done: at the first unit, then at most once per interval.
struct OnWork {
    every: Duration,
    last: Mutex<Option<Instant>>,
    f: Box<dyn Fn() + Send + Sync>,
}

/// The [`Progress`] of the command line.
pub struct StepProgress {
    mode: Mode,
    state: Mutex<State>,
    line_every: Duration,
    on_work: Option<OnWork>,
}

impl StepProgress {
    pub fn new(mode: Mode) -> Self {
        StepProgress {
            mode,
            state: Mutex::new(State { current: None, pending: None }),
            line_every: LINE_EVERY,
            on_work: None,
        }
    }

    /// Also call `f` when work is done (in every mode, quiet too): at the first unit, then at
    /// most once per `every`; e.g. to keep a record of a long step on disk.
    pub fn on_work(self, every: Duration, f: impl Fn() + Send + Sync + 'static) -> Self {
        StepProgress { on_work: Some(OnWork { every, last: Mutex::new(None), f: Box::new(f) }), ..self }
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
            if let Some(ln_s) = record.summary.ln_s.filter(|v| v.is_finite())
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
        let now = Instant::now();
        st.current =
            Some(Current { bar, started: now, label: label.to_string(), total, pos: 0, last_line: now, last_pos: 0 });
    }

    fn advance(&self, n: u64) {
        // One caller at a time; the others go on without waiting for it.
        if let Some(w) = &self.on_work
            && let Ok(mut last) = w.last.try_lock()
            && last.is_none_or(|t| t.elapsed() >= w.every)
        {
            *last = Some(Instant::now());
            (w.f)();
        }
        if self.mode == Mode::Quiet {
            return;
        }
        let mut st = self.lock();
        let Some(c) = st.current.as_mut() else { return };
        c.pos += n;
        if let Some(bar) = &c.bar {
            bar.inc(n);
        } else if c.pos < c.total && c.last_line.elapsed() >= self.line_every {
            let window = (c.pos - c.last_pos, c.last_line.elapsed());
            super::eprint_line(&running_line(&c.label, c.pos, c.total, c.started.elapsed(), window));
            c.last_line = Instant::now();
            c.last_pos = c.pos;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_line_reports_work_and_time_left() {
        let min = Duration::from_secs(60);
        assert_eq!(
            running_line("correction", 100, 500, Duration::from_secs(600), (10, min)),
            "correction: 100/500 after 600 s, about 2400 s left"
        );
        // A resumed step: 225 answered from the journal at once, then 8 s per run; the time
        // left is at the rate of the last minute, not at the burst's.
        assert_eq!(
            running_line("correction", 300, 493, Duration::from_secs(600), (8, Duration::from_secs(64))),
            "correction: 300/493 after 600 s, about 1544 s left"
        );
        assert_eq!(running_line("stage 2", 0, 10, Duration::from_secs(61), (0, min)), "stage 2: 0/10 after 61 s");
    }

    #[test]
    fn lines_mode_prints_within_a_step_only_after_the_interval() {
        let since_begin = |p: &StepProgress| {
            let st = p.lock();
            let c = st.current.as_ref().unwrap();
            (c.pos, c.last_line > c.started)
        };
        let p = StepProgress::new(Mode::Lines);
        p.begin("correction", 500);
        std::thread::sleep(Duration::from_millis(2));
        p.advance(3);
        p.advance(4);
        assert_eq!(since_begin(&p), (7, false), "a line before LINE_EVERY");
        let p = StepProgress { line_every: Duration::ZERO, ..StepProgress::new(Mode::Lines) };
        p.begin("correction", 500);
        std::thread::sleep(Duration::from_millis(2));
        p.advance(3);
        assert_eq!(since_begin(&p), (3, true), "no line after the interval");
        // The next line's rate counts only the units since this one.
        let last_pos = |p: &StepProgress| p.lock().current.as_ref().unwrap().last_pos;
        assert_eq!(last_pos(&p), 3);
        p.advance(2);
        assert_eq!(last_pos(&p), 5);
    }

    #[test]
    fn the_work_hook_runs_once_per_interval_in_every_mode() {
        use std::sync::Arc;
        use std::sync::atomic::{AtomicUsize, Ordering};
        let calls = Arc::new(AtomicUsize::new(0));
        let c = calls.clone();
        let p = StepProgress::new(Mode::Quiet).on_work(Duration::from_millis(40), move || {
            c.fetch_add(1, Ordering::Relaxed);
        });
        p.begin("correction", 10);
        assert_eq!(calls.load(Ordering::Relaxed), 0, "called before any work");
        p.advance(1);
        assert_eq!(calls.load(Ordering::Relaxed), 1, "not called at the first unit");
        p.advance(1);
        assert_eq!(calls.load(Ordering::Relaxed), 1, "called again within the interval");
        std::thread::sleep(Duration::from_millis(50));
        p.advance(1);
        p.advance(1);
        assert_eq!(calls.load(Ordering::Relaxed), 2, "once per interval");
    }
}
