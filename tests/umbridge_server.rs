//! `pisces serve` called by the real `umbridge` Python client (the package in
//! target/umbridge-venv, made by scripts/install-umbridge.sh): the swimmer's forward model
//! equals `pisces simulate` bit for bit, the log-posterior and log-likelihood equal Pisces'
//! own (and the linear-Gaussian closed form), bad requests get UM-Bridge error replies while
//! the server goes on, concurrent requests all get their answers, and SIGTERM and SIGINT
//! stop it with exit 0.
//!
//! Without the virtual environment the tests print a notice and pass, unless
//! PISCES_REQUIRE_UMBRIDGE=1 (CI), where they fail.

mod cli_common;
use cli_common::*;
use pisces_harness::Tables;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The virtual environment's python, or `None` (after a notice) where it is missing and
/// not required.
fn python() -> Option<PathBuf> {
    let p = root().join("target/umbridge-venv/bin/python");
    if p.exists() {
        return Some(p);
    }
    if std::env::var("PISCES_REQUIRE_UMBRIDGE").as_deref() == Ok("1") {
        panic!("{} is missing (PISCES_REQUIRE_UMBRIDGE=1): run scripts/install-umbridge.sh", p.display());
    }
    eprintln!("skipped: run scripts/install-umbridge.sh");
    None
}

/// Run a Python snippet with the server's url as `sys.argv[1]`; its standard output.
fn py(python: &Path, url: &str, script: &str) -> String {
    let o = Command::new(python).arg("-c").arg(script).arg(url).output().expect("python runs");
    assert!(o.status.success(), "python failed:\n{script}\n{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

/// Numbers printed one per line with Python's `repr` (shortest round trip; `-inf`).
fn floats(text: &str) -> Vec<f64> {
    text.lines().map(|l| l.trim().parse::<f64>().unwrap_or_else(|_| panic!("not a number: {l}"))).collect()
}

/// A running `pisces serve`, killed when dropped.
struct Server {
    child: Child,
    url: String,
    port: u16,
    stderr: Arc<Mutex<String>>,
}

impl Server {
    /// `pisces serve CONFIG --port 0 ARGS` in `dir`, once its ready line is out.
    fn start(dir: &Path, config: &str, args: &[&str]) -> Server {
        let mut child = pisces()
            .current_dir(dir)
            .args(["serve", config, "--port", "0"])
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stderr = Arc::new(Mutex::new(String::new()));
        let (tx, rx) = std::sync::mpsc::channel();
        let pipe = child.stderr.take().unwrap();
        let log = Arc::clone(&stderr);
        std::thread::spawn(move || {
            for line in BufReader::new(pipe).lines() {
                let Ok(line) = line else { break };
                if let Some(url) = line.split(" on ").nth(1).filter(|_| line.starts_with("pisces serve: serving")) {
                    let _ = tx.send((line.clone(), url.to_string()));
                }
                log.lock().unwrap().push_str(&format!("{line}\n"));
            }
        });
        let (line, url) = match rx.recv_timeout(Duration::from_secs(60)) {
            Ok(x) => x,
            Err(_) => {
                let _ = child.kill();
                panic!("no ready line from pisces serve:\n{}", stderr.lock().unwrap());
            }
        };
        assert!(url.starts_with("http://127.0.0.1:"), "{line}");
        let port = url.rsplit(':').next().unwrap().parse().unwrap();
        assert_ne!(port, 0, "{line}");
        Server { child, url, port, stderr }
    }

    /// Send `signal`; the exit code and everything the server wrote to stderr.
    fn stop_with(mut self, signal: libc::c_int) -> (Option<i32>, String) {
        let pid = libc::pid_t::try_from(self.child.id()).unwrap();
        // SAFETY: kill(2) on our own child's process id, which it still has (not yet waited for).
        assert_eq!(unsafe { libc::kill(pid, signal) }, 0);
        let deadline = Instant::now() + Duration::from_secs(20);
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            assert!(Instant::now() < deadline, "pisces serve did not stop on signal {signal}");
            std::thread::sleep(Duration::from_millis(10));
        };
        std::thread::sleep(Duration::from_millis(100)); // the reader thread takes the last lines
        (status.code(), self.stderr.lock().unwrap().clone())
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A raw HTTP request to the server; the status code and the body of the reply.
fn raw(port: u16, request: &str) -> (u16, String) {
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    s.write_all(request.as_bytes()).unwrap();
    let mut reply = String::new();
    let _ = s.read_to_string(&mut reply);
    let status = reply.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    let body = reply.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default();
    (status, body)
}

fn post(port: u16, path: &str, body: &str) -> (u16, String) {
    raw(
        port,
        &format!(
            "POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
            body.len()
        ),
    )
}

/// The `error.type` of a UM-Bridge error reply.
fn error_type(body: &str) -> String {
    let v: serde_json::Value = serde_json::from_str(body).unwrap_or_else(|e| panic!("{e}: {body}"));
    v["error"]["type"].as_str().unwrap_or_else(|| panic!("no error type in {body}")).to_string()
}

/// The small swimmer problem: 5 observations of (vx, vy), T = 0.05; its data are the
/// output of `pisces simulate` at the nominal values (alpha = 1, K_C = 8), in sim/.
const SWIMMER: &str = r#"
[model]
type = "swimmer"
infer = ["alpha", "K_C"]
observe = "head_velocity"
K_C = 8.0
T = 0.05
dt = 1e-4
dt_obs = 0.01

[model.fluid]
type = "brinkmanlet"
alpha = 1.0
delta = 0.045

[noise]
type = "gaussian_known"
sigma = 0.01

[data]
file = "sim/observations.json"

[prior.alpha]
type = "uniform"
low = 0.0
high = 2.0

[prior.K_C]
type = "uniform"
low = 4.0
high = 12.0
"#;

/// The line problem (tests/data/line.toml): y = a + b x at x = 0, 0.5, ..., 2.5, σ = 0.5.
const LINE_X: [f64; 6] = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5];
const LINE_Y: [f64; 6] = [0.12, 0.43, 0.91, 1.18, 1.62, 1.97];

/// ln L of the line problem, by hand.
fn line_ln_l(a: f64, b: f64) -> f64 {
    let s = 0.5_f64;
    LINE_X
        .iter()
        .zip(LINE_Y)
        .map(|(x, y)| {
            let r = (y - a - b * x) / s;
            -0.5 * r * r - s.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln()
        })
        .sum()
}

/// ln prior of the line problem, by hand: a ~ N(0, 2²), b ~ U(−3, 3).
fn line_ln_prior(a: f64, b: f64) -> f64 {
    if !(-3.0..=3.0).contains(&b) {
        return f64::NEG_INFINITY;
    }
    let z = a / 2.0;
    -0.5 * z * z - 2f64.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln() - 6f64.ln()
}

fn line_dir() -> tempfile::TempDir {
    let d = tempdir();
    copy_data("line.toml", d.path());
    copy_data("line.csv", d.path());
    d
}

#[test]
fn the_swimmer_forward_model_equals_simulate_bit_for_bit() {
    let Some(python) = python() else { return };
    let d = tempdir();
    std::fs::write(d.path().join("swimmer.toml"), SWIMMER).unwrap();
    assert_ok(&run_in(d.path(), &["simulate", "swimmer.toml", "--out", "sim", "--no-plots", "-q"]));
    let observations = read_json(&d.path().join("sim/observations.json"));
    let expected: Vec<f64> = observations["values"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(expected.len(), 10);

    let server = Server::start(d.path(), "swimmer.toml", &[]);
    let out = py(
        &python,
        &server.url,
        r#"
import sys, umbridge
url = sys.argv[1]
assert umbridge.supported_models(url) == ["forward", "posterior", "likelihood", "prior"], umbridge.supported_models(url)
m = umbridge.HTTPModel(url, "forward")
assert m.get_input_sizes() == [2] and m.get_output_sizes() == [10], (m.get_input_sizes(), m.get_output_sizes())
assert m.supports_evaluate() and not m.supports_gradient()
for v in m([[1.0, 8.0]])[0]:
    print(repr(v))
# A run that fails (a negative bending stiffness) is an error reply; the server goes on.
try:
    m([[1.0, -8.0]])
    raise SystemExit("a negative K_C was evaluated")
except Exception as e:
    assert "EvaluationFailed" in str(e) and "K_C" in str(e), str(e)
for name in ["likelihood", "posterior"]:
    print(repr(umbridge.HTTPModel(url, name)([[1.0, 8.0]])[0][0]))
# Outside the prior (alpha < 0): the posterior is -inf without a run; the likelihood runs and fails.
print(repr(umbridge.HTTPModel(url, "posterior")([[-1.0, 8.0]])[0][0]))
try:
    umbridge.HTTPModel(url, "likelihood")([[-1.0, 8.0]])
    raise SystemExit("alpha = -1 was evaluated")
except Exception as e:
    assert "EvaluationFailed" in str(e), str(e)
"#,
    );
    let got = floats(&out);
    assert_eq!(got.len(), 13, "{out}");
    for (i, (g, e)) in got[..10].iter().zip(&expected).enumerate() {
        assert_eq!(g.to_bits(), e.to_bits(), "output {i}: served {g:e}, simulate wrote {e:e}");
    }
    // Pisces' own ln L and ln posterior at the nominal point, bit for bit.
    let posterior = Tables::from_file(&d.path().join("swimmer.toml"), &[]).posterior();
    let theta = [1.0, 8.0];
    let ln_l = posterior.ln_likelihood(&theta);
    assert_eq!(got[10].to_bits(), ln_l.to_bits(), "likelihood {} against {ln_l}", got[10]);
    let ln_post = posterior.ln_prior(&theta) + ln_l;
    assert_eq!(got[11].to_bits(), ln_post.to_bits(), "posterior {} against {ln_post}", got[11]);
    // Noise-free data at the nominal point: every residual is zero.
    let by_hand = -10.0 * (0.01f64.ln() + 0.5 * (2.0 * std::f64::consts::PI).ln());
    assert!((ln_l - by_hand).abs() < 1e-9, "{ln_l} against {by_hand}");
    assert_eq!(got[12], f64::NEG_INFINITY);
}

/// Points of the line problem: inside the prior, and one outside it (b = 3.5).
const POINTS: [[f64; 2]; 4] = [[0.1, 0.9], [-1.0, 2.0], [0.3, -0.25], [0.5, 3.5]];

#[test]
fn posterior_likelihood_prior_and_forward_equal_pisces_own() {
    let Some(python) = python() else { return };
    let d = line_dir();
    let server = Server::start(d.path(), "line.toml", &[]);
    let out = py(
        &python,
        &server.url,
        r#"
import sys, umbridge
url = sys.argv[1]
points = [[0.1, 0.9], [-1.0, 2.0], [0.3, -0.25], [0.5, 3.5]]
for name in ["posterior", "likelihood", "prior"]:
    m = umbridge.HTTPModel(url, name)
    assert m.get_input_sizes() == [2] and m.get_output_sizes() == [1]
    for p in points:
        print(repr(m([p])[0][0]))
f = umbridge.HTTPModel(url, "forward")
assert f.get_input_sizes() == [2] and f.get_output_sizes() == [6]
for v in f([[0.3, 0.7]])[0]:
    print(repr(v))
"#,
    );
    let got = floats(&out);
    assert_eq!(got.len(), 3 * POINTS.len() + 6, "{out}");
    let posterior = Tables::from_file(&d.path().join("line.toml"), &[]).posterior();
    let p = &posterior;
    for (i, t) in POINTS.iter().enumerate() {
        let (post, lik, prior) = (got[i], got[POINTS.len() + i], got[2 * POINTS.len() + i]);
        let (ln_l, ln_p) = (p.ln_likelihood(t), p.ln_prior(t));
        assert_eq!(lik.to_bits(), ln_l.to_bits(), "likelihood at {t:?}: {lik} against {ln_l}");
        assert_eq!(prior.to_bits(), ln_p.to_bits(), "prior at {t:?}: {prior} against {ln_p}");
        let expected_post = if ln_p == f64::NEG_INFINITY { ln_p } else { ln_p + ln_l };
        assert_eq!(post.to_bits(), expected_post.to_bits(), "posterior at {t:?}: {post} against {expected_post}");
        // And the closed form.
        assert!((lik - line_ln_l(t[0], t[1])).abs() < 1e-12, "{t:?}: {lik} against {}", line_ln_l(t[0], t[1]));
        let by_hand = line_ln_prior(t[0], t[1]);
        assert!(prior == by_hand || (prior - by_hand).abs() < 1e-12, "{t:?}: {prior} against {by_hand}");
    }
    assert_eq!(got[3], f64::NEG_INFINITY, "b = 3.5 is outside the prior");
    for (k, x) in LINE_X.iter().enumerate() {
        let y = got[3 * POINTS.len() + k];
        assert!((y - (0.3 + 0.7 * x)).abs() < 1e-15, "forward output {k}: {y}");
    }
}

#[test]
fn bad_requests_get_error_replies_and_the_server_goes_on() {
    let Some(python) = python() else { return };
    let d = line_dir();
    let server = Server::start(d.path(), "line.toml", &["--threads", "1"]);
    let out = py(
        &python,
        &server.url,
        r#"
import sys, umbridge, requests
url = sys.argv[1]
m = umbridge.HTTPModel(url, "posterior")
def refused(call, kind, needle):
    try:
        call()
    except Exception as e:
        assert kind in str(e) and needle in str(e), str(e)
        return
    raise SystemExit("accepted: " + needle)
refused(lambda: m([[1.0]]), "InvalidInput", "Expected 2 but got 1")
refused(lambda: m([[1.0, 2.0, 3.0]]), "InvalidInput", "Expected 2 but got 3")
refused(lambda: m([[1.0, 2.0], [3.0]]), "InvalidInput", "input vector")
refused(lambda: m([[0.5, 0.5]], {"order": 2}), "InvalidInput", "no config options")
r = requests.post(url + "/Evaluate", json={"name": "nosuch", "input": [[1.0, 2.0]], "config": {}})
assert r.status_code == 400 and r.json()["error"]["type"] == "ModelNotFound", r.text
assert "posterior" in r.json()["error"]["message"], r.text
r = requests.post(url + "/Gradient", json={"name": "posterior", "outWrt": 0, "inWrt": 0, "input": [[1.0, 2.0]], "sens": [1.0], "config": {}})
assert r.status_code == 400 and r.json()["error"]["type"] == "UnsupportedFeature", r.text
r = requests.post(url + "/InputSizes", json={"name": "nosuch"})
assert r.status_code == 400 and r.json()["error"]["type"] == "ModelNotFound", r.text
print(repr(m([[0.1, 0.9]])[0][0]))
"#,
    );
    let posterior = Tables::from_file(&d.path().join("line.toml"), &[]).posterior();
    let t = [0.1, 0.9];
    let expected = posterior.ln_prior(&t) + posterior.ln_likelihood(&t);
    assert_eq!(floats(&out)[0].to_bits(), expected.to_bits(), "{out}");

    // Raw HTTP: malformed JSON, JSON that is not an object, a missing name, a wrong method,
    // an unknown endpoint, and bytes that are not HTTP at all.
    let p = server.port;
    let (s, b) = post(p, "/Evaluate", "{\"name\": \"posterior\", \"input\": [[1.0, ");
    assert_eq!((s, error_type(&b).as_str()), (400, "InvalidInput"), "{b}");
    assert!(b.contains("not valid JSON"), "{b}");
    let (s, b) = post(p, "/Evaluate", "[1, 2]");
    assert_eq!((s, error_type(&b).as_str()), (400, "InvalidInput"), "{b}");
    let (s, b) = post(p, "/Evaluate", "{\"input\": [[1.0, 2.0]]}");
    assert_eq!((s, error_type(&b).as_str()), (400, "InvalidInput"), "{b}");
    let (s, b) = post(p, "/Evaluate", "{\"name\": \"posterior\", \"input\": [[\"one\", 2.0]]}");
    assert_eq!((s, error_type(&b).as_str()), (400, "InvalidInput"), "{b}");
    // NaN and infinities as Python's json writes them (requests refuses to send them).
    for (body, needle) in [
        ("{\"name\": \"posterior\", \"input\": [[NaN, 2.0]]}", "value 0"),
        ("{\"name\": \"posterior\", \"input\": [[1.0, -Infinity]]}", "value 1"),
        ("{\"name\": \"forward\", \"input\": [[Infinity, 1.0]]}", "value 0"),
    ] {
        let (s, b) = post(p, "/Evaluate", body);
        assert_eq!((s, error_type(&b).as_str()), (400, "InvalidInput"), "{b}");
        assert!(b.contains(needle) && b.contains("not a finite number"), "{b}");
    }
    let (s, b) = raw(p, "GET /Evaluate HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
    assert_eq!((s, error_type(&b).as_str()), (405, "InvalidInput"), "{b}");
    let (s, b) = post(p, "/Nothing", "{}");
    assert_eq!(s, 404, "{b}");
    let _ = raw(p, "\x00\x01 not http at all\r\n\r\n");

    // Still serving, with the right answer.
    let (s, b) = post(p, "/Evaluate", "{\"name\": \"posterior\", \"input\": [[0.1, 0.9]], \"config\": {}}");
    assert_eq!(s, 200, "{b}");
    let v: serde_json::Value = serde_json::from_str(&b).unwrap();
    assert_eq!(v["output"][0][0].as_f64().unwrap().to_bits(), expected.to_bits(), "{b}");
    let (s, b) = raw(p, "GET /Info HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
    assert_eq!(s, 200);
    let v: serde_json::Value = serde_json::from_str(&b).unwrap();
    assert_eq!(v["protocolVersion"], 1.0);
    let (code, err) = server.stop_with(libc::SIGTERM);
    assert_eq!(code, Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn concurrent_requests_all_get_the_right_answers() {
    let Some(python) = python() else { return };
    let d = line_dir();
    let server = Server::start(d.path(), "line.toml", &["--threads", "4"]);
    let out = py(
        &python,
        &server.url,
        r#"
import sys, umbridge
from concurrent.futures import ThreadPoolExecutor
url = sys.argv[1]
m = umbridge.HTTPModel(url, "posterior")
points = [[-2.0 + 0.01 * i, -3.2 + 0.016 * i] for i in range(400)]
with ThreadPoolExecutor(8) as pool:
    out = list(pool.map(lambda p: m([p])[0][0], points))
for v in out:
    print(repr(v))
"#,
    );
    let got = floats(&out);
    assert_eq!(got.len(), 400);
    let posterior = Tables::from_file(&d.path().join("line.toml"), &[]).posterior();
    let p = &posterior;
    let mut outside = 0;
    for (i, g) in got.iter().enumerate() {
        let t = [-2.0 + 0.01 * i as f64, -3.2 + 0.016 * i as f64];
        let ln_p = p.ln_prior(&t);
        let e = if ln_p == f64::NEG_INFINITY { ln_p } else { ln_p + p.ln_likelihood(&t) };
        outside += usize::from(e == f64::NEG_INFINITY);
        assert_eq!(g.to_bits(), e.to_bits(), "point {i} {t:?}: {g} against {e}");
    }
    assert!(outside > 0 && outside < 400, "{outside} points outside the prior");
}

#[test]
fn sigterm_and_sigint_stop_it_with_exit_0() {
    let d = line_dir();
    for signal in [libc::SIGTERM, libc::SIGINT] {
        let server = Server::start(d.path(), "line.toml", &[]);
        let (s, b) = post(server.port, "/Evaluate", "{\"name\": \"likelihood\", \"input\": [[0.1, 0.9]]}");
        assert_eq!(s, 200, "{b}");
        let (code, err) = server.stop_with(signal);
        assert_eq!(code, Some(0), "signal {signal}: {err}");
        assert!(err.contains("pisces serve: stopped after 1 request(s), 0 answered with an error"), "{err}");
    }
}

#[test]
fn bad_configurations_exit_2_and_a_port_in_use_exits_1() {
    let d = line_dir();
    let o = run_in(d.path(), &["serve", "missing.toml"]);
    assert_refused(&o, &["serve", "missing.toml"], &["missing.toml"]);
    let o = run_in(d.path(), &["serve", "line.toml", "--set", "prior.b.low=5"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let o = run_in(d.path(), &["serve", "line.toml", "--host", "no such host name"]);
    assert_refused(&o, &["--host"], &["--host"]);

    let server = Server::start(d.path(), "line.toml", &[]);
    let port = server.port.to_string();
    let o = run_in(d.path(), &["serve", "line.toml", "--port", &port]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains(&format!("cannot listen on 127.0.0.1:{port}")), "{}", stderr(&o));
}
