//! Plug-in libraries and program models through `pisces run` (issue 22): a program that
//! writes one reply line too many never shifts the answers; a resume after the library or
//! the program's script changed is refused; an absurd output count is exit code 2; a
//! program left hanging dies with a killed Pisces; the code run is announced on stderr.

mod cli_common;
use cli_common::*;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

fn examples() -> std::path::PathBuf {
    root().join("examples/plugins")
}

/// examples/plugins/oscillator_program.toml in `dir`, running `script` there (the data file
/// taken from the examples), with `samples` per stage.
fn program_config(dir: &Path, script: &str, samples: usize) -> String {
    let text = std::fs::read_to_string(examples().join("oscillator_program.toml")).unwrap();
    let data = examples().join("oscillator.json");
    let text = text
        .replace("\"oscillator.py\"", &format!("\"{script}\""))
        .replace("file = \"oscillator.json\"", &format!("file = \"{}\"", data.display()))
        .replace("samples = 500", &format!("samples = {samples}"));
    assert!(text.contains(script) && text.contains(&format!("samples = {samples}")));
    let name = format!("{script}.toml");
    std::fs::write(dir.join(&name), text).unwrap();
    name
}

/// The shipped oscillator program, answering correctly but writing its reply twice at its
/// 7th request (once in the whole run: the first process to get there creates `doubled`).
const DOUBLING: &str = r#"import json, os, sys
sys.path.insert(0, sys.argv[3])
from oscillator import trajectory
t_final, n, count = float(sys.argv[1]), int(sys.argv[2]), 0
for line in sys.stdin:
    request = json.loads(line)
    omega, zeta = request["params"]
    reply = json.dumps({"id": request.get("id"), "outputs": trajectory(omega, zeta, t_final, n)}) + "\n"
    count += 1
    copies = 1
    if count == 7:
        try:
            os.close(os.open("doubled", os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            copies = 2
        except FileExistsError:
            pass
    sys.stdout.write(reply * copies)
    sys.stdout.flush()
"#;

fn summary_values(run: &Path) -> (f64, f64, u64) {
    let s = read_json(&run.join("summary.json"));
    let omega =
        s["parameters"].as_array().unwrap().iter().find(|p| p["name"] == "omega").unwrap()["mean"].as_f64().unwrap();
    let ln_z = s["log_evidence"]["tmcmc"]["value"].as_f64().unwrap();
    (omega, ln_z, s["evaluations"]["failures"].as_u64().unwrap())
}

/// Old main paired every reply after the doubled one with the next request: ω = 1.6 and
/// ln Z = 31 instead of 2.000 and 62, with 0 failures. Now the extra line fails one
/// evaluation (counted, process restarted) and the answer is the correct program's.
#[test]
fn a_doubled_reply_line_fails_one_evaluation_and_shifts_nothing() {
    let dir = tempdir();
    let d = dir.path();
    std::fs::write(d.join("doubling.py"), DOUBLING).unwrap();
    let cfg = program_config(d, "doubling.py", 150);
    // The example's arguments "10", "20", plus where `oscillator` is imported from.
    let text = std::fs::read_to_string(d.join(&cfg))
        .unwrap()
        .replace("\"10\", \"20\"]", &format!("\"10\", \"20\", \"{}\"]", examples().display()));
    std::fs::write(d.join(&cfg), text).unwrap();
    let o = run_in(d, &["run", &cfg, "--out", "doubled_run", "-j", "2"]);
    assert_ok(&o);
    assert!(d.join("doubled").exists(), "the program never doubled a reply");
    let err = stderr(&o);
    assert!(
        err.contains("likelihood evaluations failed") && err.contains("wrote more (or fewer) reply lines"),
        "{err}"
    );

    let clean = program_config(d, "oscillator.py", 150);
    std::fs::copy(examples().join("oscillator.py"), d.join("oscillator.py")).unwrap();
    assert_ok(&run_in(d, &["run", &clean, "--out", "clean_run", "-q", "-j", "2"]));

    let (omega, ln_z, failures) = summary_values(&d.join("doubled_run"));
    let (omega0, ln_z0, failures0) = summary_values(&d.join("clean_run"));
    assert_eq!((failures, failures0), (1, 0), "the doubled line fails exactly one evaluation");
    assert!((omega - 2.0).abs() < 0.01 && (omega0 - 2.0).abs() < 0.01, "omega {omega} (clean {omega0})");
    assert!((ln_z - ln_z0).abs() < 1.0, "ln Z {ln_z}, clean program {ln_z0}");
}

/// Start `pisces run CFG --out cut -j 1` in `d`, SIGKILL it once it has checkpointed a step.
fn kill_after_checkpoint(d: &Path, cfg: &str) {
    let mut child = spawn_in(d, &["run", cfg, "--out", "cut", "-q", "-j", "1"]);
    wait_until(
        &mut child,
        Instant::now() + Duration::from_secs(60),
        || d.join("cut/checkpoint.bin").exists(),
        "the run ended before its first checkpoint",
        "no checkpoint appeared",
    );
    child.kill().unwrap(); // SIGKILL
    assert!(!child.wait().unwrap().success());
    assert!(!d.join("cut/summary.json").exists(), "the run had finished");
}

fn expect_code_changed(d: &Path, cfg: &str, needles: &[&str]) {
    let args = ["run", cfg, "--out", "cut", "--resume", "-q"];
    let o = run_in(d, &args);
    assert_refused(&o, &args, needles);
}

/// Old main resumed with the new library (exit 0, the journaled runs from the old one).
#[test]
fn resume_with_a_changed_plugin_library_is_refused() {
    let dir = tempdir();
    let d = dir.path();
    let lib = cc(d, "examples/plugins/oscillator.c", "osc", &[]);
    let kept = d.join("kept.so");
    std::fs::copy(&lib, &kept).unwrap();
    // The same source built otherwise: other bytes (a rebuilt library).
    let rebuilt = d.join("rebuilt.so");
    let o = Command::new("cc")
        .args(["-O0", "-shared", "-fPIC", "-I"])
        .arg(root().join("include"))
        .arg(root().join("examples/plugins/oscillator.c"))
        .arg("-o")
        .arg(&rebuilt)
        .arg("-lm")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_ne!(std::fs::read(&kept).unwrap(), std::fs::read(&rebuilt).unwrap());

    let text = std::fs::read_to_string(examples().join("oscillator.toml"))
        .unwrap()
        .replace("\"../../target/plugins/liboscillator.so\"", "\"libosc.so\"")
        .replace("file = \"oscillator.json\"", &format!("file = \"{}\"", examples().join("oscillator.json").display()))
        .replace("n_obs = 20", "n_obs = 20\nsteps_per_obs = 150")
        .replace("samples = 500", "samples = 100");
    assert!(text.contains("\"libosc.so\"") && text.contains("steps_per_obs") && text.contains("samples = 100"));
    std::fs::write(d.join("osc.toml"), text).unwrap();

    kill_after_checkpoint(d, "osc.toml");
    let config = std::fs::read_to_string(d.join("cut/config.toml")).unwrap();
    assert!(config.contains("# code: library ") && config.contains(" libosc.so\n"), "{config}");

    std::fs::copy(&rebuilt, &lib).unwrap();
    expect_code_changed(d, "osc.toml", &["--resume", "library libosc.so changed", "--force"]);
    // The library it began with: resumed and finished.
    std::fs::copy(&kept, &lib).unwrap();
    let o = run_in(d, &["run", "osc.toml", "--out", "cut", "--resume", "-q"]);
    assert_ok(&o);
    assert!(stderr(&o).contains("pisces: loading plug-in library "), "{}", stderr(&o));
    assert!(d.join("cut/summary.json").exists());
}

/// The same for a program model whose script changed (an argument naming a file).
#[test]
fn resume_with_a_changed_program_script_is_refused() {
    let dir = tempdir();
    let d = dir.path();
    std::fs::copy(examples().join("oscillator.py"), d.join("osc.py")).unwrap();
    let cfg = program_config(d, "osc.py", 150);
    kill_after_checkpoint(d, &cfg);
    let mut script = std::fs::read_to_string(d.join("osc.py")).unwrap();
    script.push_str("# changed\n");
    std::fs::write(d.join("osc.py"), script).unwrap();
    expect_code_changed(d, &cfg, &["--resume", "argument osc.py changed"]);
}

/// Old main aborted (exit 134) allocating the channel names of 1e11 outputs.
#[test]
fn an_absurd_program_output_count_is_exit_code_2() {
    let dir = tempdir();
    let d = dir.path();
    copy_data("line.csv", d);
    let model = "[model]\ntype = \"program\"\ncommand = [\"python3\", \"x.py\"]\nnames = [\"a\", \"b\"]\n\
                 outputs = 100000000000\n";
    std::fs::write(d.join("big.toml"), line_with(model)).unwrap();
    let args = ["run", "big.toml", "--out", "big", "-q"];
    let o = run_in(d, &args);
    assert_refused(&o, &args, &["big.toml", "model.outputs", "100000000000", "GB"]);
}

/// Whether process `pid` is gone (or a zombie, dead and waiting to be reaped).
fn gone(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(s) => s.rsplit(')').next().is_some_and(|rest| rest.trim_start().starts_with('Z')),
    }
}

/// Old main left the hanging program running (re-parented to PID 1) when Pisces was killed.
#[cfg(target_os = "linux")]
#[test]
fn a_hanging_program_dies_with_a_killed_pisces() {
    for signal in ["KILL", "TERM"] {
        let dir = tempdir();
        let d = dir.path();
        copy_data("line.csv", d);
        let model = "[model]\ntype = \"program\"\ncommand = [\"sh\", \"-c\", \"echo $$ > prog.pid; exec sleep 1000\"]\n\
                     names = [\"a\", \"b\"]\noutputs = 6\ntimeout = 1000.0\n";
        std::fs::write(d.join("hang.toml"), line_with(model)).unwrap();
        let mut child = spawn_in(d, &["run", "hang.toml", "--out", "hang", "-q", "-j", "1"]);
        let pid_file = d.join("prog.pid");
        wait_until(
            &mut child,
            Instant::now() + Duration::from_secs(30),
            || std::fs::read_to_string(&pid_file).is_ok_and(|s| s.ends_with('\n')),
            "pisces ended before the program started",
            "the program did not start",
        );
        let pid: u32 = std::fs::read_to_string(&pid_file).unwrap().trim().parse().unwrap();
        std::thread::sleep(Duration::from_millis(700)); // past the start-up check, into sampling
        assert!(child.try_wait().unwrap().is_none(), "pisces ended with a hanging program");
        assert!(!gone(pid), "the program is not running");
        let o = Command::new("kill").arg(format!("-{signal}")).arg(child.id().to_string()).output().unwrap();
        assert!(o.status.success());
        assert!(!child.wait().unwrap().success());
        let end = Instant::now() + Duration::from_secs(10);
        while !gone(pid) {
            assert!(Instant::now() < end, "SIG{signal}: the program (pid {pid}) outlived pisces");
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// The code a configuration runs is announced once on stderr, even with --quiet.
#[test]
fn the_code_a_configuration_runs_is_announced() {
    let dir = tempdir();
    let d = dir.path();
    std::fs::copy(examples().join("oscillator.py"), d.join("osc.py")).unwrap();
    let cfg = program_config(d, "osc.py", 100);
    let o = run_in(d, &["run", &cfg, "--out", "p", "-q", "-j", "1"]);
    assert_ok(&o);
    let err = stderr(&o);
    let notice = "pisces: running program model: python3 osc.py 10 20 (in ";
    assert_eq!(err.matches(notice).count(), 1, "{err}");
    let config = std::fs::read_to_string(d.join("p/config.toml")).unwrap();
    assert!(config.contains("# code: argument ") && config.contains(" osc.py\n"), "{config}");
    // A configuration without external code prints nothing of the kind, and its
    // config.toml (and so its resume fingerprint) is what it was.
    copy_data("line.csv", d);
    copy_data("line.toml", d);
    let o = run_in(d, &["run", "line.toml", "--out", "l", "-q"]);
    assert_ok(&o);
    assert!(!stderr(&o).contains("pisces: "), "{}", stderr(&o));
    assert!(!std::fs::read_to_string(d.join("l/config.toml")).unwrap().contains("# code"));
}
