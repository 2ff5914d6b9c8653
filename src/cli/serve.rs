//! `pisces serve CONFIG.toml [--host H] [--port P]`: the configured problem served as
//! UM-Bridge models (protocol 1.0) over HTTP, so that any UM-Bridge client (MUQ, QMCPy,
//! tinyDA, the `umbridge` Python package, ...) can call Pisces' models.
//!
//! Models: `forward` (the model parameters → the model's outputs; only with a `[model]`),
//! `posterior` (all parameters → [ln prior + ln L]), `likelihood` ([ln L]) and `prior`
//! ([ln prior]). Requests are answered by a fixed pool of worker threads (`--threads`); a
//! bad request or a failed evaluation gets a UM-Bridge error reply and the server goes on.
//! SIGINT or SIGTERM stop it (exit 0). docs/umbridge.md describes the wire format.

use super::bad_input;
use super::config::{LoadedConfig, Overrides};
use anyhow::Context as _;
use pisces_core::batch::{Quantity, evaluate};
use pisces_core::layers::PanicSafe;
use pisces_core::{Posterior, Problem};
use serde_json::{Value, json};
use std::io::Read as _;
use std::net::{SocketAddr, TcpListener, ToSocketAddrs};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Options of `pisces serve`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The configuration (TOML), as for `pisces run`: [model] + [noise] + [data] or
    /// [target], one [prior.NAME] per parameter; [sampler] and [evidence] are ignored.
    #[arg(value_name = "CONFIG.toml")]
    pub config: PathBuf,
    /// Address to listen on. The default accepts only this machine's connections;
    /// `0.0.0.0` (or `::`) exposes the model to the network.
    #[arg(long, default_value = "127.0.0.1", value_name = "ADDRESS")]
    pub host: String,
    /// Port to listen on (4242 is UM-Bridge's convention); 0 picks a free one, printed in
    /// the ready line.
    #[arg(long, default_value_t = 4242, value_name = "P")]
    pub port: u16,
    #[command(flatten)]
    pub overrides: Overrides,
}

/// The UM-Bridge protocol version served.
const PROTOCOL_VERSION: f64 = 1.0;
/// Request bodies above this size are refused (an evaluation request holds one vector).
const MAX_BODY_BYTES: u64 = 64 << 20;
/// How often idle workers and the main thread look at the stop flag.
const POLL: Duration = Duration::from_millis(50);
/// How long evaluations in flight at a stop signal may take before they are abandoned.
const GRACE: Duration = Duration::from_secs(10);

/// Set by SIGINT and SIGTERM.
static STOP: AtomicBool = AtomicBool::new(false);

/// One of the models served.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Forward,
    Posterior,
    Likelihood,
    Prior,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Forward => "forward",
            Kind::Posterior => "posterior",
            Kind::Likelihood => "likelihood",
            Kind::Prior => "prior",
        }
    }
}

/// The problem and the models it offers.
struct Service {
    posterior: Posterior,
    models: Vec<Kind>,
    requests: AtomicU64,
    errors: AtomicU64,
}

/// A UM-Bridge error reply: HTTP status, `error.type`, `error.message`.
#[derive(Debug)]
struct Reply {
    status: u16,
    body: String,
}

impl Reply {
    fn ok(body: String) -> Self {
        Reply { status: 200, body }
    }
    fn error(status: u16, kind: &str, message: impl Into<String>) -> Self {
        let body = json!({"error": {"type": kind, "message": message.into()}}).to_string();
        Reply { status, body }
    }
    fn invalid(message: impl Into<String>) -> Self {
        Reply::error(400, "InvalidInput", message)
    }
}

impl Service {
    fn new(posterior: Posterior) -> Self {
        let mut models = Vec::new();
        if posterior.likelihood().factored().is_some() {
            models.push(Kind::Forward);
        }
        models.extend([Kind::Posterior, Kind::Likelihood, Kind::Prior]);
        Service { posterior, models, requests: AtomicU64::new(0), errors: AtomicU64::new(0) }
    }

    fn names(&self) -> Vec<&'static str> {
        self.models.iter().map(|k| k.name()).collect()
    }

    fn input_size(&self, k: Kind) -> usize {
        match k {
            Kind::Forward => self.posterior.n_model(),
            _ => self.posterior.dim(),
        }
    }

    fn output_size(&self, k: Kind) -> usize {
        match k {
            Kind::Forward => self.posterior.n_outputs(),
            _ => 1,
        }
    }

    /// The model a request names (`name`), checking its `config` (none is taken).
    fn model_of(&self, req: &Value) -> Result<Kind, Reply> {
        let name = match req.get("name") {
            Some(Value::String(s)) => s.as_str(),
            Some(_) => return Err(Reply::invalid("`name` must be a string")),
            None => return Err(Reply::invalid("the request has no `name` (the model's)")),
        };
        let Some(kind) = self.models.iter().copied().find(|k| k.name() == name) else {
            return Err(Reply::error(
                400,
                "ModelNotFound",
                format!("Model {name} not found! The following are available: {}.", self.names().join(", ")),
            ));
        };
        match req.get("config") {
            None | Some(Value::Null) => {}
            Some(Value::Object(o)) if o.is_empty() => {}
            Some(Value::Object(o)) => {
                let keys: Vec<&str> = o.keys().map(String::as_str).collect();
                return Err(Reply::invalid(format!(
                    "model {name} takes no config options (got {}); set the problem in the Pisces configuration instead",
                    keys.join(", ")
                )));
            }
            Some(_) => return Err(Reply::invalid("`config` must be an object")),
        }
        Ok(kind)
    }

    /// Answer one request: `method` and `path` of the HTTP request, its body.
    fn answer(&self, method: &str, path: &str, body: &str) -> Reply {
        let path = path.split('?').next().unwrap_or(path);
        let post = |f: &dyn Fn(&Value) -> Reply| {
            if method != "POST" {
                return Reply::error(405, "InvalidInput", format!("{path} takes POST, not {method}"));
            }
            match parse_body(body) {
                Ok(v) => f(&v),
                Err(r) => r,
            }
        };
        match path {
            "/Info" => {
                if method != "GET" {
                    return Reply::error(405, "InvalidInput", format!("/Info takes GET, not {method}"));
                }
                Reply::ok(json!({"protocolVersion": PROTOCOL_VERSION, "models": self.names()}).to_string())
            }
            "/ModelInfo" => post(&|req| {
                match self.model_of(req) {
                Ok(_) => Reply::ok(
                    json!({"support": {"Evaluate": true, "Gradient": false, "ApplyJacobian": false, "ApplyHessian": false}})
                        .to_string(),
                ),
                Err(r) => r,
            }
            }),
            "/InputSizes" => post(&|req| match self.model_of(req) {
                Ok(k) => Reply::ok(json!({"inputSizes": [self.input_size(k)]}).to_string()),
                Err(r) => r,
            }),
            "/OutputSizes" => post(&|req| match self.model_of(req) {
                Ok(k) => Reply::ok(json!({"outputSizes": [self.output_size(k)]}).to_string()),
                Err(r) => r,
            }),
            "/Evaluate" => post(&|req| match self.model_of(req) {
                Ok(k) => self.evaluate(k, req),
                Err(r) => r,
            }),
            "/Gradient"
            | "/ApplyJacobian"
            | "/ApplyHessian"
            | "/EvaluateShMem"
            | "/GradientShMem"
            | "/ApplyJacobianShMem"
            | "/ApplyHessianShMem"
            | "/TestShMem" => post(&|req| match self.model_of(req) {
                Ok(_) => Reply::error(
                    400,
                    "UnsupportedFeature",
                    format!("{} not supported by model!", path.trim_start_matches('/')),
                ),
                Err(r) => r,
            }),
            _ => Reply::error(
                404,
                "UnsupportedFeature",
                format!("no endpoint {path}: UM-Bridge's are /Info, /ModelInfo, /InputSizes, /OutputSizes, /Evaluate"),
            ),
        }
    }

    /// `/Evaluate`: check the input (one vector of the model's input size, finite
    /// numbers), evaluate, reply `{"output": [[...]]}`.
    fn evaluate(&self, kind: Kind, req: &Value) -> Reply {
        let n = self.input_size(kind);
        let Some(Value::Array(inputs)) = req.get("input") else {
            return Reply::invalid("`input` must be a list of input vectors, e.g. [[1.0, 2.0]]");
        };
        if inputs.len() != 1 {
            return Reply::invalid(format!(
                "Number of input parameters does not match model number of model inputs! Expected 1 input vector but got {}.",
                inputs.len()
            ));
        }
        let Value::Array(xs) = &inputs[0] else {
            return Reply::invalid("input 0 must be a list of numbers");
        };
        if xs.len() != n {
            return Reply::invalid(format!(
                "Input parameter 0 has invalid length! Expected {n} but got {} ({}).",
                xs.len(),
                self.describe_inputs(kind)
            ));
        }
        let mut theta = Vec::with_capacity(n);
        for (i, x) in xs.iter().enumerate() {
            match x.as_f64() {
                Some(v) if v.is_finite() => theta.push(v),
                Some(v) => return Reply::invalid(format!("input 0, value {i}: {v} is not finite")),
                None if x.is_null() => {
                    return Reply::invalid(format!("input 0, value {i}: not a finite number (NaN, Infinity or null)"));
                }
                None => return Reply::invalid(format!("input 0, value {i}: not a number ({x})")),
            }
        }
        let safe = PanicSafe::new(self.posterior.likelihood());
        let lik = &safe;
        let out = match kind {
            Kind::Forward => evaluate(lik, Quantity::ModelOutputs, &theta),
            Kind::Prior => Ok(vec![self.posterior.ln_prior(&theta)]),
            Kind::Likelihood => ln_likelihood(lik, &theta).map(|v| vec![v]),
            Kind::Posterior => {
                let lp = self.posterior.ln_prior(&theta);
                // Zero prior density: zero posterior density, and the model is not run.
                if lp == f64::NEG_INFINITY { Ok(vec![lp]) } else { ln_likelihood(lik, &theta).map(|v| vec![lp + v]) }
            }
        };
        match out {
            Ok(v) if v.len() == self.output_size(kind) && !v.iter().any(|x| x.is_nan()) => {
                Reply::ok(format!("{{\"output\": [[{}]]}}", number_list(&v)))
            }
            Ok(v) if v.len() == self.output_size(kind) => {
                Reply::error(500, "EvaluationFailed", format!("model {} returned NaN", kind.name()))
            }
            Ok(v) => Reply::error(
                500,
                "InvalidOutput",
                format!("model {} returned {} values, declared {}", kind.name(), v.len(), self.output_size(kind)),
            ),
            Err(e) => Reply::error(500, "EvaluationFailed", format!("model {}: {e}", kind.name())),
        }
    }

    /// The parameter names a model takes, for messages.
    fn describe_inputs(&self, kind: Kind) -> String {
        let names = &self.posterior.names()[..self.input_size(kind)];
        format!("the parameters {}", names.join(", "))
    }
}

/// ln L through the evaluation the samplers' backends use (`lik` panic-safe).
fn ln_likelihood(lik: &dyn pisces_core::Likelihood, theta: &[f64]) -> Result<f64, pisces_core::ModelError> {
    let v = evaluate(lik, Quantity::LnLikelihood, theta)?;
    Ok(v.first().copied().unwrap_or(f64::NAN))
}

/// Numbers as JSON, shortest round-trip form; −∞ and +∞ as `-Infinity` and `Infinity`,
/// which JSON lacks but Python's `json` (hence the `umbridge` client) reads and writes.
fn number_list(v: &[f64]) -> String {
    let items: Vec<String> = v
        .iter()
        .map(|&x| match x {
            f64::NEG_INFINITY => "-Infinity".to_string(),
            f64::INFINITY => "Infinity".to_string(),
            x => serde_json::to_string(&x).expect("a finite number serialises"),
        })
        .collect();
    items.join(", ")
}

/// Parse a request body. Python's `json` writes NaN and ±∞ as the bare words `NaN`,
/// `Infinity`, `-Infinity`, which JSON lacks: they become `null` outside strings, so that
/// such an input is refused by position rather than as malformed JSON.
fn parse_body(body: &str) -> Result<Value, Reply> {
    let mut text = String::with_capacity(body.len());
    let (mut in_string, mut escaped) = (false, false);
    let mut rest = body;
    while let Some(c) = rest.chars().next() {
        if in_string {
            in_string = escaped || c != '"';
            escaped = !escaped && c == '\\';
        } else if c == '"' {
            in_string = true;
        } else if let Some(w) = ["-Infinity", "Infinity", "NaN"].into_iter().find(|w| rest.starts_with(w)) {
            text.push_str("null");
            rest = &rest[w.len()..];
            continue;
        }
        text.push(c);
        rest = &rest[c.len_utf8()..];
    }
    let v: Value =
        serde_json::from_str(&text).map_err(|e| Reply::invalid(format!("the request is not valid JSON: {e}")))?;
    if !v.is_object() {
        return Err(Reply::invalid("the request must be a JSON object"));
    }
    Ok(v)
}

/// Read, answer and reply to one HTTP request; a panic anywhere in it is an error reply.
fn handle(service: &Service, mut request: tiny_http::Request) {
    service.requests.fetch_add(1, Ordering::Relaxed);
    let mut bytes = Vec::new();
    let read = request.as_reader().take(MAX_BODY_BYTES + 1).read_to_end(&mut bytes);
    let reply = match read {
        Err(e) => Reply::invalid(format!("cannot read the request: {e}")),
        Ok(_) if bytes.len() as u64 > MAX_BODY_BYTES => {
            Reply::error(413, "InvalidInput", format!("the request is larger than {} MiB", MAX_BODY_BYTES >> 20))
        }
        Ok(_) => match String::from_utf8(bytes) {
            Err(_) => Reply::invalid("the request is not UTF-8 text"),
            Ok(body) => {
                let method = request.method().as_str().to_string();
                let url = request.url().to_string();
                std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| service.answer(&method, &url, &body)))
                    .unwrap_or_else(|_| Reply::error(500, "InternalError", "the server failed on this request"))
            }
        },
    };
    if reply.status != 200 {
        service.errors.fetch_add(1, Ordering::Relaxed);
    }
    let header = tiny_http::Header::from_bytes("Content-Type", "application/json").expect("a valid header");
    let response = tiny_http::Response::from_string(reply.body).with_status_code(reply.status).with_header(header);
    // A client that went away is no concern of the other requests.
    let _ = request.respond(response);
}

/// Stop on SIGINT and SIGTERM: the handler only sets [`STOP`], which the loops poll.
#[cfg(unix)]
fn install_stop_handlers() -> anyhow::Result<()> {
    extern "C" fn on_signal(_: libc::c_int) {
        STOP.store(true, Ordering::SeqCst);
    }
    for (sig, name) in [(libc::SIGINT, "SIGINT"), (libc::SIGTERM, "SIGTERM")] {
        // SAFETY: `act` is fully initialised (zeroed, then mask emptied and handler set);
        // the handler only stores to an atomic, which is async-signal-safe.
        let rc = unsafe {
            let mut act: libc::sigaction = std::mem::zeroed();
            libc::sigemptyset(&mut act.sa_mask);
            act.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            act.sa_flags = libc::SA_RESTART;
            libc::sigaction(sig, &act, std::ptr::null_mut())
        };
        if rc != 0 {
            return Err(anyhow::anyhow!("cannot install a {name} handler: {}", std::io::Error::last_os_error()));
        }
    }
    Ok(())
}

#[cfg(not(unix))]
fn install_stop_handlers() -> anyhow::Result<()> {
    Ok(())
}

/// The address `--host` and `--port` name (the first one a host name resolves to).
fn listen_address(host: &str, port: u16) -> anyhow::Result<SocketAddr> {
    let host = host.trim_start_matches('[').trim_end_matches(']');
    let mut addrs = (host, port)
        .to_socket_addrs()
        .map_err(|e| bad_input(format!("--host {host}: not an address this machine can listen on: {e}")))?;
    addrs.next().ok_or_else(|| bad_input(format!("--host {host}: resolves to no address")))
}

/// Run the subcommand: build the problem, listen, serve until a stop signal.
pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = LoadedConfig::load(&args.config, &args.overrides.set)?;
    let context = cfg.context();
    super::code::announce(&cfg, &context)?;
    let Problem { posterior, .. } = cfg.build_problem_in(&context)?;
    let service = Arc::new(Service::new(posterior));
    let addr = listen_address(&args.host, args.port)?;
    let listener = TcpListener::bind(addr).map_err(|e| {
        let hint = if e.kind() == std::io::ErrorKind::AddrInUse {
            " (another server has it: choose another --port, or --port 0 for a free one)"
        } else {
            ""
        };
        anyhow::anyhow!("cannot listen on {addr}: {e}{hint}")
    })?;
    let local = listener.local_addr().with_context(|| format!("cannot read the address of {addr}"))?;
    let server = Arc::new(
        tiny_http::Server::from_listener(listener, None)
            .map_err(|e| anyhow::anyhow!("cannot start the HTTP server on {local}: {e}"))?,
    );
    install_stop_handlers()?;

    // The worker pool: as many threads as the rayon pool has (`--threads`, capped).
    let workers = rayon::current_num_threads().max(1);
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    for i in 0..workers {
        let (server, service, done) = (Arc::clone(&server), Arc::clone(&service), done_tx.clone());
        std::thread::Builder::new()
            .name(format!("serve-{i}"))
            .spawn(move || {
                while !STOP.load(Ordering::SeqCst) {
                    match server.recv_timeout(POLL) {
                        Ok(Some(request)) => handle(&service, request),
                        Ok(None) => {}
                        // A connection that failed before it made a request.
                        Err(_) => std::thread::sleep(POLL),
                    }
                }
                let _ = done.send(());
            })
            .context("cannot start a worker thread")?;
    }
    drop(done_tx);
    super::eprint_line(&format!("pisces serve: serving {} on http://{local}", service.names().join(", ")));

    while !STOP.load(Ordering::SeqCst) {
        std::thread::sleep(POLL);
    }
    // Let evaluations in flight finish, for a while.
    let deadline = Instant::now() + GRACE;
    let mut finished = 0;
    while finished < workers {
        let left = deadline.saturating_duration_since(Instant::now());
        match done_rx.recv_timeout(left) {
            Ok(()) => finished += 1,
            Err(_) => break,
        }
    }
    let abandoned = workers - finished;
    let (n, e) = (service.requests.load(Ordering::Relaxed), service.errors.load(Ordering::Relaxed));
    let tail = if abandoned > 0 { format!("; {abandoned} evaluation(s) in flight abandoned") } else { String::new() };
    super::eprint_line(&format!("pisces serve: stopped after {n} request(s), {e} answered with an error{tail}"));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn python_words_for_non_finite_numbers_become_null_outside_strings() {
        let v = parse_body(r#"{"name": "NaN -Infinity", "input": [[NaN, -Infinity, Infinity, 1.5]]}"#).unwrap();
        assert_eq!(v["name"], "NaN -Infinity");
        assert_eq!(v["input"][0], json!([null, null, null, 1.5]));
        let v = parse_body(r#"{"name": "a\"NaN", "x": NaN}"#).unwrap();
        assert_eq!(v["name"], "a\"NaN");
        assert!(v["x"].is_null());
        assert!(parse_body("{\"name\": ").is_err());
        assert!(parse_body("[1]").is_err());
    }

    #[test]
    fn numbers_are_written_in_shortest_round_trip_form() {
        assert_eq!(number_list(&[f64::NEG_INFINITY, 2.0, 0.1, 1e300, 5e-324]), "-Infinity, 2.0, 0.1, 1e+300, 5e-324");
    }
}
