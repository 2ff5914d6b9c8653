//! Models served over UM-Bridge (Seelinger et al., JOSS 2023), the UQ community's HTTP/JSON
//! model interface: [`model`] (`[model] type = "umbridge"`, a forward model) and [`target`]
//! (`[target] type = "umbridge"`, a log-density). This file is the wire protocol client.
//!
//! On the wire (protocol version 1.0, as the reference `umbridge` Python package speaks it):
//! `GET /Info` → `{"protocolVersion": 1.0, "models": [...]}`; `POST /ModelInfo`,
//! `/InputSizes`, `/OutputSizes` with `{"name": ..., "config": {...}}`; `POST /Evaluate`
//! with `{"name": ..., "input": [[...]], "config": {...}}` → `{"output": [[...], ...]}`.
//! An error is `{"error": {"type": ..., "message": ...}}` with a status other than 200.
//!
//! The HTTP client is `ureq`: blocking (an evaluation is a blocking call anyway), small, no
//! async runtime, built without TLS (plain `http://`, as UM-Bridge servers and load
//! balancers speak it).

pub mod model;
pub mod target;

pub use model::{UmbridgeConfig, UmbridgeModel};
pub use target::{UmbridgeTarget, UmbridgeTargetConfig};

use pisces_core::ModelError;
use serde::{Deserialize, Serialize};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Longest reply body read, in bytes.
const MAX_REPLY: u64 = 256 << 20;
/// Most retries a configuration may ask for.
const MAX_RETRIES: u32 = 10;
/// Wait before the first retry; doubled for each further one, at most [`MAX_BACKOFF`].
const FIRST_BACKOFF: Duration = Duration::from_millis(50);
const MAX_BACKOFF: Duration = Duration::from_secs(1);
/// While the server is down, how often one request tries it again (the others fail at once).
const PROBE_INTERVAL: Duration = Duration::from_secs(1);
/// Longest server text quoted in a message, in characters.
const QUOTE_CHARS: usize = 300;

pub(crate) fn default_timeout() -> f64 {
    60.0
}

pub(crate) fn default_retries() -> u32 {
    2
}

/// The connection settings shared by the model and the target tables.
#[derive(Debug, Clone, PartialEq)]
pub struct Connection {
    /// Server address, e.g. `http://127.0.0.1:4242`.
    pub url: String,
    /// Model name on the server.
    pub name: String,
    /// The UM-Bridge `config` object sent with every request.
    pub config: toml::Table,
    /// Seconds one request may take.
    pub timeout: f64,
    /// Retries of a request that could not reach the server.
    pub retries: u32,
    /// Most requests in flight (`None`: one per thread).
    pub concurrency: Option<usize>,
}

/// A connected UM-Bridge model: one HTTP agent (its connections reused) for every request.
#[derive(Debug)]
pub struct Client {
    url: String,
    name: String,
    config: serde_json::Value,
    agent: ureq::Agent,
    timeout: f64,
    retries: u32,
    input_sizes: Vec<usize>,
    output_sizes: Vec<usize>,
    /// Set when a request found the server unreachable after its retries, to the time of
    /// the last try: until a request gets through again, requests fail at once (one probe
    /// per [`PROBE_INTERVAL`] excepted), so that a run whose server died ends promptly.
    down: Mutex<Option<Instant>>,
}

/// Why a request failed, before it is turned into a configuration or evaluation error.
#[derive(Debug)]
enum Failure {
    /// The server could not be reached (after the retries).
    Unreachable(String),
    /// Anything else: an error reply, a timeout, a malformed reply.
    Other(String),
}

#[derive(Deserialize)]
struct InfoReply {
    #[serde(rename = "protocolVersion")]
    protocol_version: f64,
    models: Vec<String>,
}

#[derive(Deserialize)]
struct ModelInfoReply {
    support: Support,
}

#[derive(Deserialize)]
struct Support {
    #[serde(rename = "Evaluate", default)]
    evaluate: bool,
}

#[derive(Deserialize)]
struct InputSizesReply {
    #[serde(rename = "inputSizes")]
    sizes: Vec<usize>,
}

#[derive(Deserialize)]
struct OutputSizesReply {
    #[serde(rename = "outputSizes")]
    sizes: Vec<usize>,
}

#[derive(Deserialize)]
struct EvaluateReply {
    output: Vec<Vec<Number>>,
}

#[derive(Deserialize)]
struct ErrorReply {
    error: ErrorBody,
}

#[derive(Deserialize)]
struct ErrorBody {
    #[serde(rename = "type", default)]
    kind: String,
    #[serde(default)]
    message: String,
}

#[derive(Serialize)]
struct EvaluateRequest<'a> {
    name: &'a str,
    input: [&'a [f64]; 1],
    config: &'a serde_json::Value,
}

/// A number in a reply: JSON's, `null` (NaN, as C++ servers write it) or the bare `nan`,
/// `inf`, `-inf` the Python server writes for non-finite values (read as strings after
/// [`quote_python_literals`]).
struct Number(f64);

impl<'de> Deserialize<'de> for Number {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Number;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number")
            }
            fn visit_f64<E>(self, v: f64) -> Result<Number, E> {
                Ok(Number(v))
            }
            fn visit_i64<E>(self, v: i64) -> Result<Number, E> {
                Ok(Number(v as f64))
            }
            fn visit_u64<E>(self, v: u64) -> Result<Number, E> {
                Ok(Number(v as f64))
            }
            fn visit_unit<E>(self) -> Result<Number, E> {
                Ok(Number(f64::NAN))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Number, E> {
                match v {
                    "nan" | "NaN" | "-nan" | "-NaN" => Ok(Number(f64::NAN)),
                    "inf" | "Infinity" => Ok(Number(f64::INFINITY)),
                    "-inf" | "-Infinity" => Ok(Number(f64::NEG_INFINITY)),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// `text` with the bare words `nan`, `NaN`, `inf`, `Infinity` (each optionally after `-`)
/// outside strings put in quotes, so that a Python server's non-finite values parse.
fn quote_python_literals(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = String::with_capacity(text.len() + 16);
    let (mut i, mut in_string, mut copied) = (0, false, 0);
    while i < b.len() {
        let c = b[i];
        if in_string {
            match c {
                b'\\' => i += 1,
                b'"' => in_string = false,
                _ => {}
            }
            i += 1;
            continue;
        }
        if c == b'"' {
            in_string = true;
            i += 1;
            continue;
        }
        let start = i;
        let word_at = if c == b'-' { i + 1 } else { i };
        let mut end = word_at;
        while end < b.len() && b[end].is_ascii_alphabetic() {
            end += 1;
        }
        let word = &text[word_at..end];
        if matches!(word, "nan" | "NaN" | "inf" | "Infinity") {
            out.push_str(&text[copied..start]);
            out.push('"');
            out.push_str(&text[start..end]);
            out.push('"');
            copied = end;
            i = end;
        } else {
            i = end.max(i + 1);
        }
    }
    out.push_str(&text[copied..]);
    out
}

/// Parse a reply body; `what` names the request in messages.
fn parse<T: serde::de::DeserializeOwned>(body: &str, what: &str) -> Result<T, String> {
    serde_json::from_str(body).or_else(|e| {
        serde_json::from_str(&quote_python_literals(body))
            .map_err(|_| format!("malformed reply to {what} ({e}): {}", quote(body)))
    })
}

/// At most [`QUOTE_CHARS`] characters of server text, on one line.
fn quote(text: &str) -> String {
    let t: String = text.trim().chars().take(QUOTE_CHARS).map(|c| if c.is_control() { ' ' } else { c }).collect();
    if text.trim().chars().count() > QUOTE_CHARS { format!("{t}…") } else { t }
}

/// Whether a request that failed this way never reached the server (worth retrying).
fn is_connection_error(e: &ureq::Error) -> bool {
    use std::io::ErrorKind::*;
    match e {
        ureq::Error::ConnectionFailed => true,
        ureq::Error::Io(io) => matches!(
            io.kind(),
            ConnectionRefused | ConnectionReset | ConnectionAborted | BrokenPipe | NotConnected | UnexpectedEof
        ),
        _ => false,
    }
}

impl Client {
    /// Check the settings, reach the server and check that it serves `name` with evaluation.
    /// Every problem is a configuration error (field named): an unreachable server, an
    /// unknown model name (the served ones listed), a server that does not speak UM-Bridge 1.
    pub fn connect(c: &Connection) -> Result<Self, ModelError> {
        let url = c.url.trim().trim_end_matches('/').to_string();
        if url.starts_with("https://") {
            return Err(ModelError::config(
                "url",
                format!(
                    "`{url}`: https is not supported (Pisces is built without TLS); use http://, e.g. through an ssh tunnel"
                ),
            ));
        }
        if !url.starts_with("http://") || url.len() <= "http://".len() {
            return Err(ModelError::config("url", format!("`{}` is not an http:// address", c.url)));
        }
        if c.name.trim().is_empty() {
            return Err(ModelError::config("name", "empty: give the model's name on the server"));
        }
        if !(c.timeout.is_finite() && c.timeout > 0.0 && c.timeout <= 1e6) {
            return Err(ModelError::config("timeout", format!("must be in (0, 1e6] seconds, got {}", c.timeout)));
        }
        if c.retries > MAX_RETRIES {
            return Err(ModelError::config("retries", format!("at most {MAX_RETRIES}, got {}", c.retries)));
        }
        if c.concurrency == Some(0) {
            return Err(ModelError::config("concurrency", "must be at least 1"));
        }
        let config = serde_json::to_value(&c.config).map_err(|e| ModelError::config("config", e.to_string()))?;
        let idle = c.concurrency.unwrap_or(0).max(64);
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .timeout_global(Some(Duration::from_secs_f64(c.timeout)))
            .http_status_as_error(false)
            // Library code reads no environment variables: no proxy from HTTP_PROXY.
            .proxy(None)
            .max_idle_connections(idle)
            .max_idle_connections_per_host(idle)
            .build()
            .into();
        let mut client = Client {
            url,
            name: c.name.clone(),
            config,
            agent,
            timeout: c.timeout,
            retries: c.retries,
            input_sizes: Vec::new(),
            output_sizes: Vec::new(),
            down: Mutex::new(None),
        };
        let at = client.url.clone();
        let setup = |f: Failure| match f {
            Failure::Unreachable(why) => {
                ModelError::config("url", format!("no UM-Bridge server reachable at {at}: {why}"))
            }
            Failure::Other(why) => ModelError::config("url", format!("UM-Bridge server at {at}: {why}")),
        };
        let info: InfoReply = client.get("/Info").map_err(setup)?;
        if info.protocol_version.trunc() != 1.0 {
            return Err(ModelError::config(
                "url",
                format!("the server at {at} speaks UM-Bridge protocol {}, not 1.x", info.protocol_version),
            ));
        }
        if !info.models.contains(&client.name) {
            return Err(ModelError::config(
                "name",
                format!(
                    "the server at {at} serves no model `{}`; it serves: {}",
                    client.name,
                    if info.models.is_empty() { "none".to_string() } else { info.models.join(", ") }
                ),
            ));
        }
        let body = client.named_body();
        let mi: ModelInfoReply = client.post("/ModelInfo", &body).map_err(setup)?;
        if !mi.support.evaluate {
            return Err(ModelError::config(
                "name",
                format!("model `{}` at {at} does not support Evaluate", client.name),
            ));
        }
        let ins: InputSizesReply = client.post("/InputSizes", &body).map_err(setup)?;
        let outs: OutputSizesReply = client.post("/OutputSizes", &body).map_err(setup)?;
        client.input_sizes = ins.sizes;
        client.output_sizes = outs.sizes;
        Ok(client)
    }

    /// The server address (no trailing `/`).
    pub fn url(&self) -> &str {
        &self.url
    }
    /// The model name on the server.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The server's input sizes (one per input vector).
    pub fn input_sizes(&self) -> &[usize] {
        &self.input_sizes
    }
    /// The server's output sizes (one per output vector).
    pub fn output_sizes(&self) -> &[usize] {
        &self.output_sizes
    }

    /// Refuse any input layout but one vector of `n` parameters (configuration error).
    pub fn check_single_input(&self, n: usize) -> Result<(), ModelError> {
        if self.input_sizes != [n] {
            return Err(ModelError::config(
                "names",
                format!(
                    "model `{}` at {} takes inputs of sizes {:?}; Pisces sends one vector of the {n} named \
                     parameters, so the server must declare input sizes [{n}]",
                    self.name, self.url, self.input_sizes
                ),
            ));
        }
        Ok(())
    }

    /// Evaluate at `x` (one input vector): the output vectors, flattened in order, checked
    /// against the declared output sizes. A failure is an evaluation error naming the model.
    pub fn evaluate(&self, x: &[f64]) -> Result<Vec<f64>, ModelError> {
        let req = EvaluateRequest { name: &self.name, input: [x], config: &self.config };
        let body = serde_json::to_string(&req).map_err(|e| self.failed(&format!("cannot encode the request: {e}")))?;
        let reply: EvaluateReply = self.post("/Evaluate", &body).map_err(|f| match f {
            // Not a property of the point: the run stops and can be resumed (docs/umbridge.md).
            Failure::Unreachable(why) => {
                ModelError::Unavailable(format!("UM-Bridge model `{}` at {}: {why}", self.name, self.url))
            }
            Failure::Other(why) => self.failed(&why),
        })?;
        let sizes: Vec<usize> = reply.output.iter().map(Vec::len).collect();
        if sizes != self.output_sizes {
            return Err(self.failed(&format!(
                "the reply has outputs of sizes {sizes:?}, the server declared {:?}",
                self.output_sizes
            )));
        }
        Ok(reply.output.into_iter().flatten().map(|n| n.0).collect())
    }

    fn failed(&self, why: &str) -> ModelError {
        ModelError::Evaluation(format!("UM-Bridge model `{}` at {}: {why}", self.name, self.url))
    }

    fn named_body(&self) -> String {
        serde_json::json!({ "name": self.name, "config": self.config }).to_string()
    }

    fn get<T: serde::de::DeserializeOwned>(&self, path: &str) -> Result<T, Failure> {
        self.request(path, None)
    }

    fn post<T: serde::de::DeserializeOwned>(&self, path: &str, body: &str) -> Result<T, Failure> {
        self.request(path, Some(body))
    }

    /// One request, retried (with a doubling wait) while the server cannot be reached; the
    /// reply parsed, an error reply turned into its message.
    fn request<T: serde::de::DeserializeOwned>(&self, path: &str, body: Option<&str>) -> Result<T, Failure> {
        let address = format!("{}{path}", self.url);
        // While the server is down, only a probe (no retries) goes out now and then.
        let retries = {
            let mut down = self.down.lock().unwrap_or_else(|p| p.into_inner());
            match *down {
                Some(t) if t.elapsed() < PROBE_INTERVAL => {
                    return Err(Failure::Unreachable(format!(
                        "{path}: not sent, the server was unreachable at the last try (tried again once a second)"
                    )));
                }
                Some(_) => {
                    *down = Some(Instant::now());
                    0
                }
                None => self.retries,
            }
        };
        let mut wait = FIRST_BACKOFF;
        let mut attempt = 0;
        let sent = loop {
            let r = match body {
                None => self.agent.get(&address).call(),
                Some(b) => self.agent.post(&address).header("Content-Type", "application/json").send(b),
            };
            match r {
                Err(e) if is_connection_error(&e) && attempt < retries => {
                    attempt += 1;
                    std::thread::sleep(wait);
                    wait = (wait * 2).min(MAX_BACKOFF);
                }
                other => break other,
            }
        };
        let tries = if attempt == 0 { String::new() } else { format!(" (after {attempt} retries)") };
        let unreachable = matches!(&sent, Err(e) if is_connection_error(e));
        {
            let mut down = self.down.lock().unwrap_or_else(|p| p.into_inner());
            *down = if unreachable { Some(Instant::now()) } else { None };
        }
        let mut resp = match sent {
            Ok(r) => r,
            Err(ureq::Error::Timeout(_)) => {
                return Err(Failure::Other(format!("no reply to {path} within the timeout of {} s", self.timeout)));
            }
            Err(e) if is_connection_error(&e) => {
                return Err(Failure::Unreachable(format!("{path}: {e}{tries}")));
            }
            Err(e) => return Err(Failure::Other(format!("{path}: {e}{tries}"))),
        };
        let status = resp.status().as_u16();
        let text = match resp.body_mut().with_config().limit(MAX_REPLY).read_to_string() {
            Ok(t) => t,
            Err(ureq::Error::Timeout(_)) => {
                return Err(Failure::Other(format!(
                    "no full reply to {path} within the timeout of {} s",
                    self.timeout
                )));
            }
            Err(e) => return Err(Failure::Other(format!("cannot read the reply to {path}: {e}"))),
        };
        if status != 200 {
            return Err(Failure::Other(match serde_json::from_str::<ErrorReply>(&text) {
                Ok(r) => format!("{path} answered {}: {} (HTTP {status})", r.error.kind, quote(&r.error.message)),
                Err(_) => format!("{path} answered HTTP {status}: {}", quote(&text)),
            }));
        }
        parse(&text, path).map_err(Failure::Other)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn python_literals_parse_outside_strings_only() {
        let r: EvaluateReply = parse(r#"{"output": [[1.5, nan, -inf, inf, -2, 3e-5]] }"#, "/Evaluate").unwrap();
        let v: Vec<f64> = r.output[0].iter().map(|n| n.0).collect();
        assert_eq!(v[0], 1.5);
        assert!(v[1].is_nan());
        assert_eq!(&v[2..], &[f64::NEG_INFINITY, f64::INFINITY, -2.0, 3e-5]);
        assert_eq!(
            quote_python_literals(r#"{"a nan": "inf", "x": [NaN, -Infinity]}"#),
            r#"{"a nan": "inf", "x": ["NaN", "-Infinity"]}"#
        );
        // A C++ server's NaN is null; a string value that is not one of the words is refused.
        let r: EvaluateReply = parse(r#"{"output": [[null]]}"#, "/Evaluate").unwrap();
        assert!(r.output[0][0].0.is_nan());
        let e = parse::<EvaluateReply>(r#"{"output": [["one"]]}"#, "/Evaluate").err().unwrap();
        assert!(e.contains("malformed reply to /Evaluate"), "{e}");
        assert!(parse::<EvaluateReply>("<html>500</html>", "/Evaluate").is_err());
    }

    #[test]
    fn numbers_keep_every_bit() {
        let x = [0.1f64, 1.0 / 3.0, -2.5e-300, 6.02214076e23];
        let text = format!("{{\"output\": [[{}]]}}", x.iter().map(|v| format!("{v:?}")).collect::<Vec<_>>().join(", "));
        let r: EvaluateReply = parse(&text, "/Evaluate").unwrap();
        for (a, b) in x.iter().zip(&r.output[0]) {
            assert_eq!(a.to_bits(), b.0.to_bits());
        }
    }

    #[test]
    fn bad_settings_are_refused_before_any_request() {
        let ok = Connection {
            url: "http://127.0.0.1:1".into(),
            name: "m".into(),
            config: toml::Table::new(),
            timeout: 1.0,
            retries: 0,
            concurrency: None,
        };
        for (c, field) in [
            (Connection { url: "https://example.org".into(), ..ok.clone() }, "url"),
            (Connection { url: "localhost:4242".into(), ..ok.clone() }, "url"),
            (Connection { name: " ".into(), ..ok.clone() }, "name"),
            (Connection { timeout: 0.0, ..ok.clone() }, "timeout"),
            (Connection { retries: 11, ..ok.clone() }, "retries"),
            (Connection { concurrency: Some(0), ..ok.clone() }, "concurrency"),
        ] {
            match Client::connect(&c) {
                Err(ModelError::Config { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{c:?}: {other:?}"),
            }
        }
        // Nothing listens on port 1: a configuration error naming the url, after the
        // retries and their waits (50 + 100 ms).
        let start = std::time::Instant::now();
        match Client::connect(&Connection { retries: 2, ..ok }) {
            Err(ModelError::Config { field, reason }) => {
                assert_eq!(field, "url");
                assert!(reason.contains("no UM-Bridge server reachable at http://127.0.0.1:1"), "{reason}");
                assert!(reason.contains("after 2 retries"), "{reason}");
            }
            other => panic!("{other:?}"),
        }
        assert!(start.elapsed() >= Duration::from_millis(150));
    }
}
