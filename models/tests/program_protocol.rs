//! The request/reply protocol of program models (issue 22): a reply is paired with its
//! request by the echoed `id`, so a program that writes one reply line too many fails an
//! evaluation and is restarted instead of shifting every later answer; `"error": null` is
//! no error; an absurd output count is a configuration error, not an abort; a process and
//! whatever it started are gone once the model lets it go.

use pisces_core::{BuildContext, ForwardModel, ModelConfig, ModelError};
use pisces_models::plugin::{PluginConfig, ProgramConfig, ProgramMode, ProgramModel};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn line(a: f64, b: f64) -> Vec<f64> {
    (0..6).map(|i| a + b * 0.5 * i as f64).collect()
}

fn echo_twice(mode: ProgramMode, extra: &[&str]) -> ProgramConfig {
    let mut command = vec!["python3".to_string(), "models/tests/programs/echo_twice.py".to_string()];
    command.extend(extra.iter().map(|s| s.to_string()));
    ProgramConfig {
        command,
        names: vec!["a".into(), "b".into()],
        outputs: 6,
        channels: None,
        mode,
        timeout: 20.0,
        nominal: None,
    }
}

/// Old main took the extra copy of reply 7 as reply 8, and so on: every later evaluation
/// returned the previous request's outputs, with no failure counted.
#[test]
fn an_extra_reply_line_never_answers_the_next_request() {
    let m = ProgramModel::new(&echo_twice(ProgramMode::Persistent, &["3"]), &BuildContext::new(root())).unwrap();
    let mut failed = 0;
    for k in 0..20 {
        let p = [k as f64, 1.0 + k as f64];
        match m.evaluate(&p) {
            Ok(out) => assert_eq!(out, line(p[0], p[1]), "evaluation {k}: the reply of another request"),
            Err(ModelError::Evaluation(msg)) => {
                assert!(msg.contains("\"id\"") && msg.contains("restarted"), "{msg}");
                failed += 1;
            }
            Err(e) => panic!("{e}"),
        }
    }
    // The copy of reply 3 fails request 4 (and restarts the process, which counts afresh
    // and writes a copy again at its own third request).
    assert!((1..=10).contains(&failed), "{failed} failures");
    assert_eq!(m.failures().malformed, failed as u64);
    assert_eq!(m.failures().total(), failed as u64);
}

/// Persistent mode needs the id echoed (without it, a stale reply cannot be told apart);
/// a program answering once per process (per evaluation) may leave it out.
#[test]
fn replies_without_id_fail_in_persistent_mode_only() {
    let ctx = BuildContext::new(root());
    let m = ProgramModel::new(&echo_twice(ProgramMode::Persistent, &["--no-id"]), &ctx).unwrap();
    match m.evaluate(&[1.0, 2.0]) {
        Err(ModelError::Evaluation(msg)) => {
            assert!(msg.contains("no \"id\"") && msg.contains("per_evaluation"), "{msg}")
        }
        other => panic!("expected a failure, got {other:?}"),
    }
    let m = ProgramModel::new(&echo_twice(ProgramMode::PerEvaluation, &["--no-id"]), &ctx).unwrap();
    assert_eq!(m.evaluate(&[1.0, 2.0]).unwrap(), line(1.0, 2.0));
}

/// `{"outputs": [...], "error": null}` is a reply with outputs (old main: a failure).
#[test]
fn a_null_error_is_no_error() {
    let ctx = BuildContext::new(root());
    for mode in [ProgramMode::Persistent, ProgramMode::PerEvaluation] {
        let m = ProgramModel::new(&echo_twice(mode, &["--null-error"]), &ctx).unwrap();
        assert_eq!(m.evaluate(&[1.0, 2.0]).unwrap(), line(1.0, 2.0), "{mode:?}");
        assert_eq!(m.failures().total(), 0);
    }
}

/// Old main allocated the channel names of 1e11 outputs (2.4 TB) and aborted.
#[test]
fn an_absurd_output_count_is_a_config_error() {
    let mut c = echo_twice(ProgramMode::Persistent, &[]);
    c.outputs = 100_000_000_000;
    match ProgramModel::new(&c, &BuildContext::new(root())) {
        Err(ModelError::Config { field, reason }) => {
            assert_eq!(field, "outputs");
            assert!(reason.contains("100000000000") && reason.contains("GB"), "{reason}");
        }
        other => panic!("expected a config error, got {other:?}"),
    }
}

/// Whether process `pid` is gone (or a zombie waiting for its parent to reap it).
fn gone(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(s) => s.rsplit(')').next().is_some_and(|rest| rest.trim_start().starts_with('Z')),
    }
}

fn wait_for(what: &str, mut ok: impl FnMut() -> bool) {
    let end = Instant::now() + Duration::from_secs(10);
    while !ok() {
        assert!(Instant::now() < end, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A program that starts a child of its own (a shell without `exec`) and then hangs: on a
/// timeout both are killed (old main killed only the shell, leaving `sleep` running).
#[cfg(target_os = "linux")]
#[test]
fn a_hanging_program_and_its_children_are_killed() {
    let dir = tempfile::tempdir().unwrap();
    let c = ProgramConfig {
        command: vec!["sh".into(), "-c".into(), "sleep 1000 & echo $! > child.pid; wait".into()],
        names: vec!["a".into()],
        outputs: 1,
        channels: None,
        mode: ProgramMode::Persistent,
        timeout: 1.0,
        nominal: None,
    };
    let m = ProgramModel::new(&c, &BuildContext::new(dir.path())).unwrap();
    let pid_file = dir.path().join("child.pid");
    wait_for("child.pid", || std::fs::read_to_string(&pid_file).is_ok_and(|s| s.ends_with('\n')));
    let child: u32 = std::fs::read_to_string(&pid_file).unwrap().trim().parse().unwrap();
    assert!(!gone(child));
    let msg = match m.evaluate(&[1.0]) {
        Err(ModelError::Evaluation(msg)) => msg,
        other => panic!("expected a timeout, got {other:?}"),
    };
    assert!(msg.contains("no reply within 1 s"), "{msg}");
    wait_for("the program's own child to be killed", || gone(child));
    drop(m);
}

/// The plug-in and program configurations name the code they run (for the notice and the
/// resume fingerprint); the program's script is found relative to the configuration.
#[test]
fn configurations_name_the_code_they_run() {
    let ctx = BuildContext::new(root());
    let c = echo_twice(ProgramMode::Persistent, &["3"]);
    let code = c.external_code(&ctx).unwrap();
    assert!(code.description.contains("python3 models/tests/programs/echo_twice.py 3"), "{}", code.description);
    assert_eq!(code.files.len(), 1, "{:?}", code.files);
    assert_eq!(code.files[0].role, "argument");
    assert_eq!(code.files[0].path, root().join("models/tests/programs/echo_twice.py"));
    let p: PluginConfig = toml::from_str("library = \"target/libx.so\"\n").unwrap();
    let code = p.external_code(&ctx).unwrap();
    assert!(code.description.starts_with("loading plug-in library ") && code.description.ends_with("libx.so"));
    assert_eq!(code.files[0].path, root().join("target/libx.so"));
}
