//! `[model] type = "program"`: a model run by an external program that speaks
//! newline-delimited JSON on stdin/stdout, one long-lived process per worker thread or one
//! process per evaluation, with a timeout.
//!
//! ```toml
//! [model]
//! type = "program"
//! command = ["python3", "oscillator.py", "--t-final", "10"]   # run in the config's directory
//! names = ["omega", "zeta"]
//! outputs = 40
//! channels = "x"                 # one name, or one per output
//! mode = "persistent"            # or "per_evaluation"
//! timeout = 10.0                 # seconds per evaluation
//! ```
//!
//! Request, one line: `{"id": 7, "params": [2.0, 0.1]}`. Reply, one line:
//! `{"id": 7, "outputs": [...]}` (`null` for a non-finite value) or `{"id": 7, "error": "why"}`
//! (`"error": null` is no error, `"id": null` no id). The reply echoes its request's `id`:
//! required in persistent mode, so that a reply is never paired with another request (a
//! program that writes an extra line fails the next evaluation instead of shifting every
//! later answer); optional, but checked where given, per evaluation. A crash, a hang past the
//! timeout, a malformed line, a wrong or missing `id` or a wrong output count fails the
//! evaluation; the reason is counted ([`ProgramModel::failures`]) and named in the error, and
//! the process is restarted.
//!
//! On Linux every process runs in a process group of its own, which is killed (grandchildren
//! included) when the process is given up, and gets SIGKILL when Pisces dies, however it dies.
//!
//! The processes and the protocol (`Program`) are shared with `[target] type = "program"`
//! ([`super::target`]), whose reply carries `"ln_likelihood": -3.2` instead of `outputs`.

use super::super::toy::Channels;
use pisces_core::model::{CodeFile, ExternalCode};
use pisces_core::{BuildContext, ForwardModel, ModelConfig, ModelError, OutputLayout};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader, Read, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Bytes of the program's stderr kept for messages.
const STDERR_TAIL: usize = 2000;
/// How long a new model's first process is watched for exiting at once.
const STARTUP_CHECK: Duration = Duration::from_millis(500);
/// Longest reply line accepted.
const MAX_LINE: u64 = 256 << 20;

/// How processes are used.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProgramMode {
    /// One long-lived process per worker thread, one request line after another.
    #[default]
    Persistent,
    /// A new process for every evaluation: one request line, then stdin is closed.
    PerEvaluation,
}

pub(crate) fn default_timeout() -> f64 {
    60.0
}

/// The `[model]` table of `type = "program"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProgramConfig {
    /// Program and arguments; run in the configuration's directory, where a program
    /// path containing `/` is resolved.
    pub command: Vec<String>,
    /// Parameter names, in the order of `params` in a request.
    pub names: Vec<String>,
    /// Number of outputs of one evaluation.
    pub outputs: usize,
    /// Channel names: one for all outputs (default `y`) or one per output.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channels: Option<Channels>,
    /// `persistent` (default) or `per_evaluation`.
    #[serde(default)]
    pub mode: ProgramMode,
    /// Seconds one evaluation may take (default 60).
    #[serde(default = "default_timeout")]
    pub timeout: f64,
    /// Nominal parameter values (for synthetic data).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nominal: Option<Vec<f64>>,
}

#[typetag::serde(name = "program")]
impl ModelConfig for ProgramConfig {
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn ForwardModel>, ModelError> {
        Ok(Box::new(ProgramModel::new(self, ctx)?))
    }

    fn external_code(&self, ctx: &BuildContext) -> Option<ExternalCode> {
        program_code(&self.command, ctx, "program model")
    }
}

/// The external code of a command: its program where given as a path, and every argument
/// naming a file relative to the configuration's directory (a script, an input of the program).
pub(crate) fn program_code(command: &[String], ctx: &BuildContext, what: &str) -> Option<ExternalCode> {
    let first = command.first()?;
    let mut files = Vec::new();
    if first.contains('/') {
        files.push(CodeFile { role: "program".into(), name: first.clone(), path: ctx.resolve(first.as_ref()) });
    }
    for a in &command[1..] {
        let path = ctx.resolve(a.as_ref());
        if !a.is_empty() && path.is_file() {
            files.push(CodeFile { role: "argument".into(), name: a.clone(), path });
        }
    }
    let dir = std::path::absolute(&ctx.base_dir).unwrap_or_else(|_| ctx.base_dir.clone());
    Some(ExternalCode { description: format!("running {what}: {} (in {})", command.join(" "), dir.display()), files })
}

/// Failed evaluations of a program model or target, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FailureCounts {
    /// No reply within the timeout (the process was killed).
    pub timeout: u64,
    /// The process exited or closed its stdout before replying.
    pub crash: u64,
    /// The reply was not a JSON object with `outputs` (a model), `ln_likelihood` (a target)
    /// or `error`, or did not echo the request's `id` (an extra or missing reply line).
    pub malformed: u64,
    /// The reply had the wrong number of outputs.
    pub wrong_count: u64,
    /// The program replied `{"error": ...}`.
    pub reported: u64,
}

impl FailureCounts {
    /// Total failures.
    pub fn total(&self) -> u64 {
        self.timeout + self.crash + self.malformed + self.wrong_count + self.reported
    }
}

impl std::fmt::Display for FailureCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} timeout, {} crash, {} malformed, {} wrong count, {} reported by the program",
            self.timeout, self.crash, self.malformed, self.wrong_count, self.reported
        )
    }
}

/// Why an evaluation failed (the counter it adds to).
#[derive(Debug, Clone, Copy)]
pub(crate) enum Reason {
    Timeout,
    Crash,
    Malformed,
    WrongCount,
    Reported,
}

#[derive(Debug, Default)]
struct Counters([AtomicU64; 5]);

impl Counters {
    fn add(&self, r: Reason) {
        self.0[r as usize].fetch_add(1, Ordering::Relaxed);
    }
    fn get(&self) -> FailureCounts {
        let g = |r: Reason| self.0[r as usize].load(Ordering::Relaxed);
        FailureCounts {
            timeout: g(Reason::Timeout),
            crash: g(Reason::Crash),
            malformed: g(Reason::Malformed),
            wrong_count: g(Reason::WrongCount),
            reported: g(Reason::Reported),
        }
    }
}

/// A model evaluated by an external program.
#[derive(Debug)]
pub struct ProgramModel {
    program: Program,
    names: Vec<String>,
    channels: Vec<String>,
    nominal: Option<Vec<f64>>,
}

impl ProgramModel {
    /// Validate the configuration and start one process (which checks the command runs).
    pub fn new(c: &ProgramConfig, ctx: &BuildContext) -> Result<Self, ModelError> {
        check_names(&c.names, "the model")?;
        if c.outputs == 0 {
            return Err(ModelError::config("outputs", "must be at least 1"));
        }
        super::check_output_count("outputs", "asks for", c.outputs)?;
        let channels = Channels::expand(c.channels.as_ref(), "channels", c.outputs)?;
        if let Some(nom) = &c.nominal
            && nom.len() != c.names.len()
        {
            return Err(ModelError::config(
                "nominal",
                format!("{} values for {} parameters", nom.len(), c.names.len()),
            ));
        }
        let program = Program::start(&c.command, c.mode, c.timeout, ctx)?;
        Ok(ProgramModel { program, names: c.names.clone(), channels, nominal: c.nominal.clone() })
    }

    /// Failed evaluations so far, by reason.
    pub fn failures(&self) -> FailureCounts {
        self.program.failures()
    }

    /// The outputs of a reply: `outputs`, of the model's length, numbers or `null` (NaN).
    fn read_outputs(&self, reply: &serde_json::Value, short: &str) -> Result<Vec<f64>, (Reason, String)> {
        let Some(arr) = reply.get("outputs").and_then(|v| v.as_array()) else {
            let what = format!("malformed reply `{short}`: expected {{\"outputs\": [...]}} or {{\"error\": \"...\"}}");
            return Err((Reason::Malformed, what));
        };
        if arr.len() != self.channels.len() {
            return Err((
                Reason::WrongCount,
                format!("replied {} outputs, expected {}", arr.len(), self.channels.len()),
            ));
        }
        let mut out = Vec::with_capacity(arr.len());
        for (i, v) in arr.iter().enumerate() {
            match v {
                serde_json::Value::Null => out.push(f64::NAN),
                v => match v.as_f64() {
                    Some(x) => out.push(x),
                    None => return Err((Reason::Malformed, format!("output {} is `{v}`, not a number", i + 1))),
                },
            }
        }
        Ok(out)
    }
}

/// Error unless `names` has at least one name and none empty or repeated (`who`: "the model").
pub(crate) fn check_names(names: &[String], who: &str) -> Result<(), ModelError> {
    if names.is_empty() {
        return Err(ModelError::config("names", format!("{who} needs at least one parameter")));
    }
    for (i, n) in names.iter().enumerate() {
        if n.trim().is_empty() || names[..i].contains(n) {
            return Err(ModelError::config("names", format!("name {} is empty or repeated", i + 1)));
        }
    }
    Ok(())
}

/// An external program and its processes, speaking the request/reply protocol: what a
/// program model and a program target share (the reply's payload is theirs to read).
#[derive(Debug)]
pub(crate) struct Program {
    program: PathBuf,
    args: Vec<String>,
    dir: PathBuf,
    /// The command as written, for messages.
    display: String,
    mode: ProgramMode,
    timeout: Duration,
    idle: Mutex<Vec<Worker>>,
    counters: Counters,
    /// The `id` of the next request (unique within the program).
    next_id: AtomicU64,
}

impl Program {
    /// Check `command` and `timeout` and start one process (which checks the command runs);
    /// errors are configuration errors naming those fields.
    pub fn start(command: &[String], mode: ProgramMode, timeout: f64, ctx: &BuildContext) -> Result<Self, ModelError> {
        let Some(first) = command.first() else {
            return Err(ModelError::config("command", "empty: give the program and its arguments"));
        };
        if first.trim().is_empty() {
            return Err(ModelError::config("command", "the program name is empty"));
        }
        if !(timeout.is_finite() && timeout > 0.0 && timeout <= 1e6) {
            return Err(ModelError::config("timeout", format!("must be in (0, 1e6] seconds, got {timeout}")));
        }
        let program = if first.contains('/') { ctx.resolve(first.as_ref()) } else { PathBuf::from(first) };
        if first.contains('/') {
            check_executable(&program)?;
        }
        let p = Program {
            program,
            args: command[1..].to_vec(),
            dir: ctx.base_dir.clone(),
            display: command.join(" "),
            mode,
            timeout: Duration::from_secs_f64(timeout),
            idle: Mutex::new(Vec::new()),
            counters: Counters::default(),
            next_id: AtomicU64::new(1),
        };
        let w = p.spawn().map_err(|e| ModelError::config("command", e))?;
        let w = p.watch_startup(w)?;
        if p.mode == ProgramMode::Persistent
            && let Ok(mut v) = p.idle.lock()
        {
            v.push(w);
        }
        Ok(p)
    }

    /// A program that exits before its first request (a missing script, bad arguments)
    /// would fail every evaluation: catch it here, as a configuration error.
    fn watch_startup(&self, mut w: Worker) -> Result<Worker, ModelError> {
        let end = Instant::now() + STARTUP_CHECK;
        while Instant::now() < end {
            if let Ok(Some(status)) = w.child.try_wait() {
                let tail = w.stderr_tail();
                let stderr = if tail.is_empty() { String::new() } else { format!("; its stderr: {tail}") };
                return Err(ModelError::config(
                    "command",
                    format!("`{}` exited ({status}) before its first request{stderr}", self.display),
                ));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(w)
    }

    /// Failed evaluations so far, by reason.
    pub fn failures(&self) -> FailureCounts {
        self.counters.get()
    }

    /// One evaluation at `params`: `read(reply, short)` takes the payload from the reply
    /// (its `id` and `error` checked); its `Err` fails the evaluation and restarts the process.
    pub fn evaluate<T>(
        &self,
        params: &[f64],
        read: impl FnOnce(&serde_json::Value, &str) -> Result<T, (Reason, String)>,
    ) -> Result<T, ModelError> {
        let pooled = match self.mode {
            ProgramMode::Persistent => self.idle.lock().ok().and_then(|mut v| v.pop()),
            ProgramMode::PerEvaluation => None,
        };
        let mut w = match pooled {
            Some(w) => w,
            None => self.spawn().map_err(|e| {
                self.counters.add(Reason::Crash);
                ModelError::Evaluation(e)
            })?,
        };
        let result = self.exchange(&mut w, params).and_then(|(reply, short)| {
            read(&reply, &short).map_err(|(reason, what)| (false, self.fail(reason, what, &w)))
        });
        let keep = match &result {
            Ok(_) => true,
            Err((keep, _)) => *keep,
        };
        if keep
            && self.mode == ProgramMode::Persistent
            && let Ok(mut v) = self.idle.lock()
        {
            v.push(w); // otherwise dropped: killed, and a new one starts next time
        }
        result.map_err(|(_, e)| e)
    }

    fn spawn(&self) -> Result<Worker, String> {
        let mut cmd = Command::new(&self.program);
        cmd.args(&self.args).current_dir(&self.dir).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped());
        contain(&mut cmd);
        let mut child = spawn_contained(cmd)
            .map_err(|e| format!("cannot start `{}` (in {}): {e}", self.display, self.dir.display()))?;
        let (Some(stdin), Some(stdout), Some(stderr)) = (child.stdin.take(), child.stdout.take(), child.stderr.take())
        else {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!("`{}`: no pipes to the process", self.display));
        };
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            let mut r = BufReader::new(stdout);
            loop {
                let mut line = String::new();
                match (&mut r).take(MAX_LINE).read_line(&mut line) {
                    Ok(0) => break,
                    Ok(_) => {
                        if tx.send(Ok(line)).is_err() {
                            break;
                        }
                    }
                    Err(e) => {
                        let _ = tx.send(Err(e.to_string()));
                        break;
                    }
                }
            }
        });
        let tail = Arc::new(Mutex::new(String::new()));
        let t = Arc::clone(&tail);
        std::thread::spawn(move || {
            let mut r = BufReader::new(stderr);
            let mut buf = [0u8; 4096];
            while let Ok(n) = r.read(&mut buf) {
                if n == 0 {
                    break;
                }
                if let Ok(mut s) = t.lock() {
                    s.push_str(&String::from_utf8_lossy(&buf[..n]));
                    if s.len() > 2 * STDERR_TAIL {
                        let cut = s.len() - STDERR_TAIL;
                        let cut = (cut..s.len()).find(|&i| s.is_char_boundary(i)).unwrap_or(s.len());
                        s.drain(..cut);
                    }
                }
            }
        });
        let writer = Writer::new(stdin);
        Ok(Worker { child, writer: Some(writer), lines, tail })
    }

    fn fail(&self, reason: Reason, what: String, w: &Worker) -> ModelError {
        self.counters.add(reason);
        let tail = w.stderr_tail();
        let restarted = match reason {
            Reason::Reported => "",
            _ if self.mode == ProgramMode::Persistent => "; the process was stopped and is restarted",
            _ => "",
        };
        let stderr = if tail.is_empty() { String::new() } else { format!("; its stderr ends: {tail}") };
        ModelError::Evaluation(format!(
            "program `{}`: {what}{restarted} (failures so far: {}){stderr}",
            self.display,
            self.counters.get()
        ))
    }

    /// One request and its reply on `w`, its `id` and `error` checked: the reply and its
    /// first 200 characters; `Err((keep, error))`, `keep` = the process is sound.
    fn exchange(&self, w: &mut Worker, params: &[f64]) -> Result<(serde_json::Value, String), (bool, ModelError)> {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let request = format!("{}\n", serde_json::json!({ "id": id, "params": params }));
        let deadline = Instant::now() + self.timeout;
        let sent = match w.writer.as_ref().map(|wr| wr.send(request.into_bytes(), self.timeout)) {
            Some(Some(ok)) => ok,
            Some(None) => {
                let secs = self.timeout.as_secs_f64();
                let what = format!("did not read its request within {secs} s");
                return Err((false, self.fail(Reason::Timeout, what, w)));
            }
            None => false,
        };
        // A one-shot program may reply without reading its input: then look for the reply.
        if !sent && self.mode == ProgramMode::Persistent {
            let why = w.exit_description(Duration::from_millis(200));
            return Err((false, self.fail(Reason::Crash, format!("cannot write the request: the process {why}"), w)));
        }
        if self.mode == ProgramMode::PerEvaluation {
            w.writer = None; // closes stdin once the request is written
        }
        let line = loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match w.lines.recv_timeout(left) {
                Ok(Ok(line)) if line.trim().is_empty() => continue,
                Ok(Ok(line)) => break line,
                Ok(Err(e)) => {
                    return Err((false, self.fail(Reason::Crash, format!("reading its stdout failed: {e}"), w)));
                }
                Err(RecvTimeoutError::Timeout) => {
                    let secs = self.timeout.as_secs_f64();
                    return Err((false, self.fail(Reason::Timeout, format!("no reply within {secs} s"), w)));
                }
                Err(RecvTimeoutError::Disconnected) => {
                    let why = w.exit_description(Duration::from_millis(500));
                    return Err((false, self.fail(Reason::Crash, format!("the process {why} before replying"), w)));
                }
            }
        };
        let short: String = line.trim().chars().take(200).collect();
        let reply: serde_json::Value = match serde_json::from_str(line.trim()) {
            Ok(v) => v,
            Err(e) => return Err((false, self.fail(Reason::Malformed, format!("malformed reply `{short}`: {e}"), w))),
        };
        // The id first: a reply to another request is never taken for this one's, not even
        // its error (with it, the process is out of step and is restarted).
        match reply.get("id").filter(|v| !v.is_null()) {
            Some(v) if v.as_u64() == Some(id) => {}
            Some(v) => {
                let what = format!(
                    "reply `{short}` has \"id\": {v}, but the request had {id}: the program wrote more (or \
                     fewer) reply lines than it was sent requests"
                );
                return Err((false, self.fail(Reason::Malformed, what, w)));
            }
            None if self.mode == ProgramMode::Persistent && reply.is_object() => {
                let what = format!(
                    "reply `{short}` has no \"id\": in mode = \"persistent\" a reply must echo its request's \
                     \"id\" (docs/plugins.md), or use mode = \"per_evaluation\""
                );
                return Err((false, self.fail(Reason::Malformed, what, w)));
            }
            None => {}
        }
        if let Some(err) = reply.get("error").filter(|e| !e.is_null()) {
            let m = err.as_str().map(str::to_string).unwrap_or_else(|| err.to_string());
            return Err((true, self.fail(Reason::Reported, format!("reported an error: {m}"), w)));
        }
        Ok((reply, short))
    }
}

impl ForwardModel for ProgramModel {
    fn param_names(&self) -> Vec<String> {
        self.names.clone()
    }

    fn layout(&self) -> OutputLayout {
        OutputLayout { channels: self.channels.clone() }
    }

    fn evaluate(&self, params: &[f64]) -> Result<Vec<f64>, ModelError> {
        if params.len() != self.names.len() {
            return Err(ModelError::Dimension { expected: self.names.len(), got: params.len() });
        }
        self.program.evaluate(params, |reply, short| self.read_outputs(reply, short))
    }

    fn nominal(&self) -> Option<Vec<f64>> {
        self.nominal.clone()
    }
}

/// Error unless `path` is an executable file.
fn check_executable(path: &std::path::Path) -> Result<(), ModelError> {
    let meta = std::fs::metadata(path)
        .map_err(|e| ModelError::config("command", format!("program {}: {e}", path.display())))?;
    if !meta.is_file() {
        return Err(ModelError::config("command", format!("program {} is not a file", path.display())));
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = meta.permissions().mode();
        if mode & 0o111 == 0 {
            return Err(ModelError::config(
                "command",
                format!(
                    "program {} is not executable (mode {:o}); `chmod +x` it or name its interpreter first",
                    path.display(),
                    mode & 0o777
                ),
            ));
        }
    }
    Ok(())
}

/// Writes requests to the process's stdin from its own thread, with SIGPIPE blocked
/// there, so that writing to a dead process is an error, not the end of Pisces.
#[derive(Debug)]
struct Writer {
    tx: mpsc::Sender<(Vec<u8>, mpsc::Sender<bool>)>,
}

impl Writer {
    fn new(mut stdin: ChildStdin) -> Self {
        let (tx, rx) = mpsc::channel::<(Vec<u8>, mpsc::Sender<bool>)>();
        std::thread::spawn(move || {
            block_sigpipe();
            for (bytes, done) in rx {
                let ok = stdin.write_all(&bytes).and_then(|_| stdin.flush()).is_ok();
                let _ = done.send(ok);
                if !ok {
                    break;
                }
            }
            // Dropping stdin closes the pipe: the program sees end of input.
        });
        Writer { tx }
    }

    /// Write `bytes`: `Some(false)` when the process no longer reads, `None` when the
    /// write did not finish within `timeout` (a program that stopped reading its input).
    fn send(&self, bytes: Vec<u8>, timeout: Duration) -> Option<bool> {
        let (done_tx, done_rx) = mpsc::channel();
        if self.tx.send((bytes, done_tx)).is_err() {
            return Some(false);
        }
        match done_rx.recv_timeout(timeout) {
            Ok(ok) => Some(ok),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => Some(false),
        }
    }
}

#[cfg(unix)]
fn block_sigpipe() {
    // SAFETY: changes only this thread's signal mask (a thread Pisces created for this
    // pipe); the set is initialised by sigemptyset before use.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGPIPE);
        libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
    }
}

#[cfg(not(unix))]
fn block_sigpipe() {}

/// One running process of the program.
#[derive(Debug)]
struct Worker {
    child: Child,
    writer: Option<Writer>,
    lines: Receiver<Result<String, String>>,
    tail: Arc<Mutex<String>>,
}

impl Worker {
    fn stderr_tail(&self) -> String {
        // Give the stderr reader a moment to catch up with a process that just died.
        std::thread::sleep(Duration::from_millis(20));
        let s = self.tail.lock().map(|s| s.clone()).unwrap_or_default();
        let s = s.trim();
        let start = s.len().saturating_sub(STDERR_TAIL);
        let start = (start..s.len()).find(|&i| s.is_char_boundary(i)).unwrap_or(s.len());
        s[start..].lines().collect::<Vec<_>>().join(" | ")
    }

    /// How the process ended ("exited with exit status: 3"), waiting up to `wait`.
    fn exit_description(&mut self, wait: Duration) -> String {
        let end = Instant::now() + wait;
        loop {
            match self.child.try_wait() {
                Ok(Some(status)) => return format!("exited ({status})"),
                Ok(None) if Instant::now() < end => std::thread::sleep(Duration::from_millis(10)),
                Ok(None) => return "closed its stdout".to_string(),
                Err(e) => return format!("is in an unknown state ({e})"),
            }
        }
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.writer = None;
        // Whatever the process started (a shell's children) goes with it: its group is
        // killed, also after a per-evaluation process that replied has exited by itself.
        kill_group(&self.child);
        if let Ok(Some(_)) = self.child.try_wait() {
            return;
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Make the process of `cmd` the leader of a process group of its own (so that
/// [`kill_group`] reaches its children too) that gets SIGKILL when Pisces dies (Linux).
#[cfg(target_os = "linux")]
fn contain(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    cmd.process_group(0);
    let parent = std::process::id();
    // SAFETY: the closure runs in the forked child before exec and makes only the
    // async-signal-safe system calls prctl and getppid, allocating nothing (the errors are
    // plain OS error codes).
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong, 0, 0, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // Pisces died between the fork and the prctl: the signal will never come.
            if libc::getppid() as u32 != parent {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        });
    }
}

/// Elsewhere the process stays in Pisces's group (so that Ctrl-C reaches it) and ends when
/// its stdin closes with Pisces.
#[cfg(not(target_os = "linux"))]
fn contain(_cmd: &mut Command) {}

/// SIGKILL to the process group that [`contain`] made for `child` (Linux).
#[cfg(target_os = "linux")]
fn kill_group(child: &Child) {
    let Ok(pgid) = libc::pid_t::try_from(child.id()) else { return };
    // The group's id is the child's pid (process_group(0)); Linux does not reuse it while
    // the child is unreaped or any member of the group lives, and after that the call finds
    // no group (a new group leader would need the pid to come round again in between).
    // SAFETY: a system call that takes no pointers.
    unsafe {
        libc::killpg(pgid, libc::SIGKILL);
    }
}

#[cfg(not(target_os = "linux"))]
fn kill_group(_child: &Child) {}

/// Start `cmd` from one thread that lives as long as Pisces: Linux sends the parent-death
/// signal when the *thread* that forked the process ends, and evaluations may run on threads
/// that end before the run does (a scoped thread, a rayon pool built for one stage).
fn spawn_contained(cmd: Command) -> std::io::Result<Child> {
    type Job = (Command, mpsc::Sender<std::io::Result<Child>>);
    static SPAWNER: std::sync::OnceLock<mpsc::Sender<Job>> = std::sync::OnceLock::new();
    let spawner = SPAWNER.get_or_init(|| {
        let (tx, rx) = mpsc::channel::<Job>();
        // The sender lives in this static, so the thread waits for work until the process
        // exits. Should the thread not start, `rx` is dropped with it and jobs fail below.
        let _ = std::thread::Builder::new().name("pisces-program-spawner".into()).spawn(move || {
            for (mut cmd, reply) in rx {
                let _ = reply.send(cmd.spawn());
            }
        });
        tx
    });
    let (reply_tx, reply_rx) = mpsc::channel();
    if spawner.send((cmd, reply_tx)).is_err() {
        return Err(std::io::Error::other("cannot start the thread that starts programs"));
    }
    reply_rx.recv().map_err(|_| std::io::Error::other("the thread that starts programs has ended"))?
}
