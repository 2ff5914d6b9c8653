//! `[model] type = "umbridge"` and `[target] type = "umbridge"` against servers written with
//! the reference `umbridge` Python package (scripts/install-umbridge.sh puts it in
//! target/umbridge-venv): exact answers through TMCMC and the surrogate sampler, the same
//! bytes for any thread count and concurrency, failed evaluations (error replies, timeouts,
//! NaN, a server that dies mid-run) counted and never a hang, configuration errors (exit 2)
//! for an unreachable server, an unknown model and wrong sizes, and kill-and-resume.

mod cli_common;
use cli_common::*;
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The servers: `server.py PORT [DIE_AFTER]` serves
/// - `gauss`: ln N((x, y); (0.5 + shift, −0.3), S), sds 0.4 and 0.7, correlation 0.5, where
///   `shift` comes from the UM-Bridge config (default 0): a normalised density;
/// - `line`: y_i = a + b x_i at x = 0, 0.5, …, 2.5 (tests/data/line.toml's design), as two
///   output vectors of sizes 2 and 4;
/// - `flaky`: `gauss`, but NaN for x > 4, +inf for y < −4.5, an exception (HTTP 500) for
///   y > 4.5 and a 1 s sleep for x < −4.5;
/// - `two_inputs`: input sizes [1, 1].
///
/// With DIE_AFTER > 0 the process exits at its DIE_AFTER + 1st evaluation.
const SERVER: &str = r#"
import math, os, sys, threading, time
import umbridge

port = int(sys.argv[1])
die_after = int(sys.argv[2]) if len(sys.argv) > 2 else 0
lock = threading.Lock()
count = [0]

def tick():
    if die_after:
        with lock:
            count[0] += 1
            if count[0] > die_after:
                os._exit(3)

def ln_gauss(x, y, shift):
    m1, m2, s1, s2, r = 0.5 + shift, -0.3, 0.4, 0.7, 0.5
    z1, z2 = (x - m1) / s1, (y - m2) / s2
    q = (z1 * z1 - 2.0 * r * z1 * z2 + z2 * z2) / (1.0 - r * r)
    return -0.5 * q - math.log(2.0 * math.pi * s1 * s2 * math.sqrt(1.0 - r * r))

class Model(umbridge.Model):
    def __init__(self, name, ins, outs, f):
        super().__init__(name)
        self.ins, self.outs, self.f = ins, outs, f
    def get_input_sizes(self, config):
        return self.ins
    def get_output_sizes(self, config):
        return self.outs
    def __call__(self, parameters, config):
        tick()
        return self.f(parameters, config)
    def supports_evaluate(self):
        return True

def gauss(p, config):
    x, y = p[0]
    return [[ln_gauss(x, y, float(config.get("shift", 0.0)))]]

def line(p, config):
    a, b = p[0]
    y = [a + b * x for x in [0.0, 0.5, 1.0, 1.5, 2.0, 2.5]]
    return [y[:2], y[2:]]

def flaky(p, config):
    x, y = p[0]
    if x > 4.0:
        return [[float("nan")]]
    if y < -4.5:
        return [[float("inf")]]
    if y > 4.5:
        raise ValueError("y is too high")
    if x < -4.5:
        time.sleep(1.0)
    return gauss(p, config)

umbridge.serve_models([
    Model("gauss", [2], [1], gauss),
    Model("line", [2], [2, 4], line),
    Model("flaky", [2], [1], flaky),
    Model("two_inputs", [1, 1], [1], lambda p, c: [[0.0]]),
], port, max_workers=16)
"#;

/// The venv's python, or `None` (the test is skipped) when it is missing and
/// PISCES_REQUIRE_UMBRIDGE=1 (CI) is not set.
fn python() -> Option<PathBuf> {
    let py = root().join("target/umbridge-venv/bin/python");
    if py.exists() {
        return Some(py);
    }
    assert!(
        std::env::var("PISCES_REQUIRE_UMBRIDGE").as_deref() != Ok("1"),
        "PISCES_REQUIRE_UMBRIDGE=1 but {} is missing: run scripts/install-umbridge.sh",
        py.display()
    );
    eprintln!("skipped: {} is missing; run scripts/install-umbridge.sh", py.display());
    None
}

/// A port nothing listens on (bound, read and released).
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A running server, killed (and reaped) when dropped, so that a failing test leaves none.
struct Server {
    child: Child,
    port: u16,
}

impl Server {
    /// Start `SERVER` (written into `dir`) and wait until `/Info` answers.
    fn start(py: &Path, dir: &Path, die_after: usize) -> Server {
        Server::start_on(py, dir, die_after, free_port())
    }

    /// [`start`](Self::start) on a given port (a server started again where one died).
    fn start_on(py: &Path, dir: &Path, die_after: usize, port: u16) -> Server {
        let script = dir.join("server.py");
        std::fs::write(&script, SERVER).unwrap();
        let log = std::fs::File::create(dir.join(format!("server-{port}.log"))).unwrap();
        let child = Command::new(py)
            .arg(&script)
            .arg(port.to_string())
            .arg(die_after.to_string())
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .expect("the venv's python runs");
        let mut s = Server { child, port };
        let deadline = Instant::now() + Duration::from_secs(30);
        while !info_answers(port) {
            if let Some(st) = s.child.try_wait().unwrap() {
                let log = std::fs::read_to_string(dir.join(format!("server-{port}.log"))).unwrap_or_default();
                panic!("the UM-Bridge server exited ({st}) before answering:\n{log}");
            }
            assert!(Instant::now() < deadline, "the UM-Bridge server did not answer /Info within 30 s");
            std::thread::sleep(Duration::from_millis(50));
        }
        s
    }

    fn url(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Whether `GET /Info` on the port answers with a UM-Bridge reply.
fn info_answers(port: u16) -> bool {
    let Ok(mut s) = TcpStream::connect(("127.0.0.1", port)) else { return false };
    let _ = s.set_read_timeout(Some(Duration::from_secs(2)));
    if s.write_all(b"GET /Info HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n").is_err() {
        return false;
    }
    let mut reply = String::new();
    let _ = s.read_to_string(&mut reply);
    reply.contains("protocolVersion")
}

/// A `[target]` on model `name` of the server, uniform priors on [−5, 5]² and TMCMC.
fn target_config(url: &str, name: &str, extra: &str, samples: usize) -> String {
    format!(
        "[target]\ntype = \"umbridge\"\nurl = \"{url}\"\nname = \"{name}\"\nnames = [\"x\", \"y\"]\n{extra}\n\n\
         [prior.x]\ntype = \"uniform\"\nlow = -5.0\nhigh = 5.0\n\n\
         [prior.y]\ntype = \"uniform\"\nlow = -5.0\nhigh = 5.0\n\n\
         [sampler]\ntype = \"tmcmc\"\nsamples = {samples}\nseed = 7\n"
    )
}

/// tests/data/line.toml with its model served by `line` (and line.csv beside it).
fn line_config(dir: &Path, url: &str, extra: &str) -> String {
    copy_data("line.csv", dir);
    line_with(&format!(
        "[model]\ntype = \"umbridge\"\nurl = \"{url}\"\nname = \"line\"\nnames = [\"a\", \"b\"]\noutputs = 6\n{extra}\n"
    ))
}

fn param(s: &serde_json::Value, k: usize, what: &str) -> f64 {
    s["parameters"][k][what].as_f64().unwrap()
}

/// A served normalised 2-D Gaussian under a uniform prior box holding all its mass (beyond
/// 6.7 sds on every side): ln Z = −ln(area of the box) = −ln 100 exactly, the moments those
/// of the Gaussian, with the mean moved by the UM-Bridge `config` (shift = 1).
#[test]
fn served_log_density_gives_exact_evidence_and_moments() {
    let Some(py) = python() else { return };
    let dir = tempdir();
    let d = dir.path();
    let server = Server::start(&py, d, 0);
    std::fs::write(d.join("g.toml"), target_config(&server.url(), "gauss", "config = { shift = 1.0 }", 1000)).unwrap();
    let start = Instant::now();
    let o = run_in(d, &["run", "g.toml", "--out", "g", "-q"]);
    assert_ok(&o);
    let secs = start.elapsed().as_secs_f64();
    let s = read_json(&d.join("g/summary.json"));
    let evals = s["evaluations"]["evaluations"].as_u64().unwrap();
    eprintln!("gauss target: {evals} evaluations in {secs:.2} s ({:.3} ms each, wall)", 1e3 * secs / evals as f64);
    assert_eq!(s["evaluations"]["failures"], 0);
    let ev = &s["log_evidence"]["tmcmc"];
    let (lz, se) = (ev["value"].as_f64().unwrap(), ev["std_error"].as_f64().unwrap());
    let exact = -(100.0f64).ln();
    // The run's own standard error (4 of them) plus 0.05 for TMCMC's small bias at this size.
    assert!((lz - exact).abs() < 4.0 * se + 0.05, "ln Z = {lz} ± {se}, exact {exact}");
    // 1000 samples of the posterior: the mean within 0.15 sd (≈ 4.7 × sd/√1000), the sds
    // within 10 %, the correlation within 0.1.
    for (k, (mean, sd)) in [(1.5, 0.4), (-0.3, 0.7)].into_iter().enumerate() {
        let (m, s_) = (param(&s, k, "mean"), param(&s, k, "sd"));
        assert!((m - mean).abs() < 0.15 * sd, "parameter {k}: mean {m}, exact {mean}");
        assert!((s_ / sd - 1.0).abs() < 0.1, "parameter {k}: sd {s_}, exact {sd}");
    }
    let r = s["correlation"]["matrix"][0][1].as_f64().unwrap();
    assert!((r - 0.5).abs() < 0.1, "correlation {r}, exact 0.5");
}

/// The line model served over UM-Bridge (as two output vectors, flattened) with tests/data's
/// noise, data and priors: plain TMCMC and the surrogate sampler both agree with the same
/// problem run on the in-tree `linear_gaussian` model.
#[test]
fn served_forward_model_matches_the_in_tree_model_with_tmcmc_and_the_surrogate() {
    let Some(py) = python() else { return };
    let dir = tempdir();
    let d = dir.path();
    let server = Server::start(&py, d, 0);
    std::fs::write(d.join("u.toml"), line_config(d, &server.url(), "channels = \"y\"")).unwrap();
    std::fs::copy(data("line.toml"), d.join("ref.toml")).unwrap();
    let surrogate = ["--set", "sampler.surrogate.tolerance=0.1", "--set", "sampler.surrogate.correction_samples=200"];
    for (out, cfg, extra) in [("ref", "ref.toml", &[][..]), ("u", "u.toml", &[][..]), ("su", "u.toml", &surrogate[..])]
    {
        let mut args = vec!["run", cfg, "--out", out, "-q"];
        args.extend_from_slice(extra);
        let start = Instant::now();
        let o = run_in(d, &args);
        assert_ok(&o);
        let s = read_json(&d.join(out).join("summary.json"));
        eprintln!("{out}: {} evaluations in {:.2} s", s["evaluations"]["evaluations"], start.elapsed().as_secs_f64());
    }
    let r = read_json(&d.join("ref/summary.json"));
    let u = read_json(&d.join("u/summary.json"));
    let su = read_json(&d.join("su/summary.json"));
    assert_eq!(su["sampler"], "tmcmc_surrogate");
    let n = r["n_samples"].as_f64().unwrap();
    for k in 0..2 {
        let (m, sd) = (param(&r, k, "mean"), param(&r, k, "sd"));
        for (what, s) in [("tmcmc", &u), ("surrogate", &su)] {
            // Two independent runs of n samples (ESS ≥ n/4): the means differ by at most
            // 4 × sd × √(2 · 4/n) (4 Monte Carlo sds of the difference); the sds within 15 %.
            let tol = 4.0 * sd * (8.0 / n).sqrt();
            let (m2, sd2) = (param(s, k, "mean"), param(s, k, "sd"));
            assert!((m2 - m).abs() < tol, "{what}, parameter {k}: mean {m2}, in-tree {m} (tolerance {tol})");
            assert!((sd2 / sd - 1.0).abs() < 0.15, "{what}, parameter {k}: sd {sd2}, in-tree {sd}");
            assert_eq!(s["evaluations"]["failures"], 0, "{what}");
        }
    }
    let (lr, lu) =
        (r["log_evidence"]["tmcmc"]["value"].as_f64().unwrap(), u["log_evidence"]["tmcmc"]["value"].as_f64().unwrap());
    let se = r["log_evidence"]["tmcmc"]["std_error"].as_f64().unwrap();
    assert!((lr - lu).abs() < 6.0 * se + 0.05, "ln Z {lu} over UM-Bridge, {lr} in-tree (s.e. {se})");
}

/// Against a deterministic server, 1 and 2 threads and 4 requests in flight give the same
/// samples, stages and summary, byte for byte.
#[test]
fn same_bytes_for_any_thread_count_and_concurrency() {
    let Some(py) = python() else { return };
    let dir = tempdir();
    let d = dir.path();
    let server = Server::start(&py, d, 0);
    std::fs::write(d.join("g.toml"), target_config(&server.url(), "gauss", "", 300)).unwrap();
    let runs: [(&str, &[&str]); 3] = [
        ("t1", &["--threads", "1"]),
        ("t2", &["--threads", "2"]),
        ("c4", &["--threads", "1", "--set", "target.concurrency=4"]),
    ];
    for (out, extra) in runs {
        let mut args = vec!["run", "g.toml", "--out", out, "-q"];
        args.extend_from_slice(extra);
        assert_ok(&run_in(d, &args));
    }
    let files: Vec<PathBuf> =
        result_files(&d.join("t1")).into_iter().filter(|f| f != Path::new("config.toml")).collect();
    for other in ["t2", "c4"] {
        for f in &files {
            let a = std::fs::read(d.join("t1").join(f)).unwrap();
            let b = std::fs::read(d.join(other).join(f)).unwrap();
            assert!(a == b, "{} differs between t1 and {other}", f.display());
        }
    }
}

/// Error replies (HTTP 500 from an exception), NaN and +inf replies and timeouts are failed
/// evaluations: counted by reason, the run finishes.
#[test]
fn error_replies_timeouts_and_non_finite_values_are_counted_failures() {
    let Some(py) = python() else { return };
    let dir = tempdir();
    let d = dir.path();
    let server = Server::start(&py, d, 0);
    std::fs::write(d.join("f.toml"), target_config(&server.url(), "flaky", "timeout = 0.3\nconcurrency = 8", 300))
        .unwrap();
    let o = run_in(d, &["run", "f.toml", "--out", "f"]);
    assert_ok(&o);
    let err = stderr(&o);
    let s = read_json(&d.join("f/summary.json"));
    assert!(s["evaluations"]["failures"].as_u64().unwrap() > 0, "{err}");
    for needle in ["within the timeout of # s", "answered HTTP #", "log-likelihood is NaN", "log-likelihood is inf"] {
        assert!(err.contains(needle), "no `{needle}` among the failures:\n{err}");
    }
    let t = read_json(&d.join("f/timing.json"));
    let reasons = t["failures_by_reason"].as_object().unwrap();
    assert_eq!(
        reasons.values().map(|v| v.as_u64().unwrap()).sum::<u64>(),
        s["evaluations"]["failures"].as_u64().unwrap()
    );
    // The failures were where the server fails, outside the posterior's mass: it is intact.
    assert!((param(&s, 0, "mean") - 0.5).abs() < 0.15 && (param(&s, 1, "mean") + 0.3).abs() < 0.2, "{s}");
}

/// A server that dies in the middle of the run (it exits at its 151st evaluation): the run
/// stops promptly with exit 1, naming the server and how to go on, never a hang and never an
/// answer that counts the server's absence as zero likelihood; no server process is left.
/// With the server back, `--resume` finishes with the files of a run that never lost it.
#[test]
fn server_dying_mid_run_stops_the_run_and_resume_finishes_it() {
    let Some(py) = python() else { return };
    let dir = tempdir();
    let d = dir.path();
    let mut server = Server::start(&py, d, 150);
    let url = server.url();
    std::fs::write(d.join("g.toml"), target_config(&url, "gauss", "timeout = 5.0\nretries = 1\nconcurrency = 4", 200))
        .unwrap();
    // Output to files, not pipes that nobody reads while the run goes on.
    let (out, errf) =
        (std::fs::File::create(d.join("out.txt")).unwrap(), std::fs::File::create(d.join("err.txt")).unwrap());
    let start = Instant::now();
    let mut child =
        pisces().current_dir(d).args(["run", "g.toml", "--out", "g"]).stdout(out).stderr(errf).spawn().unwrap();
    let deadline = start + Duration::from_secs(60);
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("pisces did not finish within 60 s after its server died");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let err = std::fs::read_to_string(d.join("err.txt")).unwrap();
    eprintln!("run with a dying server: exit {:?} after {:.1} s", status.code(), start.elapsed().as_secs_f64());
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(err.contains(&url) && err.contains("the run stopped"), "the error names the server:\n{err}");
    assert!(err.contains("--out g --resume"), "the error says how to go on:\n{err}");
    assert!(!d.join("g/summary.json").exists(), "no answer was written without the server");
    // The server exited by itself (code 3), not killed by the guard: nothing is left running.
    let st = server.child.try_wait().unwrap().expect("the server process has exited");
    assert_eq!(st.code(), Some(3));
    // The server back on its port: the run resumes (the evaluations that succeeded from its
    // journal) to the same files as a run against a server that never died.
    let port = server.port;
    drop(server);
    let _healthy = Server::start_on(&py, d, 0, port);
    assert_ok(&run_in(d, &["run", "g.toml", "--out", "g", "--resume", "-q"]));
    assert_ok(&run_in(d, &["run", "g.toml", "--out", "ref", "-q"]));
    assert_same_results(&d.join("ref"), &d.join("g"));
}

/// An unreachable server, an unknown model name, an input layout other than one vector of
/// the named parameters and output sizes that do not fit are configuration errors (exit 2).
#[test]
fn bad_servers_and_sizes_are_configuration_errors() {
    let Some(py) = python() else { return };
    let dir = tempdir();
    let d = dir.path();
    let server = Server::start(&py, d, 0);
    let url = server.url();
    let nobody = format!("http://127.0.0.1:{}", free_port());
    let cases: Vec<(String, Vec<String>)> = vec![
        (
            target_config(&nobody, "gauss", "retries = 0", 100),
            vec![format!("no UM-Bridge server reachable at {nobody}")],
        ),
        (target_config(&url, "nope", "", 100), vec!["no model `nope`".into(), "gauss, line, flaky, two_inputs".into()]),
        (target_config(&url, "two_inputs", "", 100), vec!["sizes [1, 1]".into(), "input sizes [2]".into()]),
        (target_config(&url, "line", "", 100), vec!["output sizes [2, 4]".into(), "one output of size 1".into()]),
        (line_config(d, &url, "").replace("outputs = 6", "outputs = 5"), vec!["output sizes [2, 4] (6 in all)".into()]),
        (
            line_config(d, &url, "").replace("names = [\"a\", \"b\"]", "names = [\"a\", \"b\", \"c\"]"),
            vec!["sizes [2]".into(), "input sizes [3]".into()],
        ),
        (line_config(d, &url, "").replace("\"line\"", "\"gauss\""), vec!["output sizes [1]".into()]),
    ];
    for (i, (cfg, needles)) in cases.iter().enumerate() {
        let file = format!("bad{i}.toml");
        std::fs::write(d.join(&file), cfg).unwrap();
        let args = ["run", file.as_str(), "--out", "bad", "-q", "--force"];
        let needles: Vec<&str> = needles.iter().map(String::as_str).collect();
        assert_refused(&run_in(d, &args), &args, &needles);
    }
}

/// A run killed after its first stage resumes (its finished evaluations from the checkpoint
/// and the run journal) to the same files as an uninterrupted run.
#[test]
fn killed_run_resumes_to_identical_files() {
    let Some(py) = python() else { return };
    let dir = tempdir();
    let d = dir.path();
    let server = Server::start(&py, d, 0);
    std::fs::write(d.join("g.toml"), target_config(&server.url(), "gauss", "", 300)).unwrap();
    let args = |out: &'static str| ["run", "g.toml", "--out", out, "--threads", "1", "-q"];
    assert_ok(&run_in(d, &args("ref")));
    let mut child = spawn_in(d, &args("cut"));
    let deadline = Instant::now() + Duration::from_secs(60);
    wait_until(
        &mut child,
        deadline,
        || d.join("cut/stages/stage_001.csv").exists(),
        "the run ended before its first stage was written",
        "no stage file appeared",
    );
    child.kill().unwrap();
    assert!(!child.wait().unwrap().success());
    assert!(!d.join("cut/summary.json").exists(), "the killed run had finished");
    let o = run_in(d, &["run", "g.toml", "--out", "cut", "--resume", "-q"]);
    assert_ok(&o);
    assert_same_results(&d.join("ref"), &d.join("cut"));
}
