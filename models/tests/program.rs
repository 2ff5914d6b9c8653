//! External-program models (`type = "program"`): the Python oscillator example, and a
//! program that crashes, hangs, writes garbage or the wrong number of outputs on purpose
//! (each a counted failed evaluation, the process restarted, never a hung run).

use pisces_core::{BuildContext, ForwardModel, ModelError};
use pisces_models::plugin::{FailureCounts, ProgramConfig, ProgramMode, ProgramModel};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn ctx() -> BuildContext {
    BuildContext::new(root())
}

fn misbehave(mode: ProgramMode, timeout: f64) -> ProgramConfig {
    ProgramConfig {
        command: vec!["python3".into(), "models/tests/programs/misbehave.py".into()],
        names: vec!["a".into(), "b".into()],
        outputs: 6,
        channels: None,
        mode,
        timeout,
        nominal: None,
    }
}

fn eval_err(m: &ProgramModel, p: &[f64]) -> String {
    match m.evaluate(p) {
        Err(ModelError::Evaluation(msg)) => msg,
        other => panic!("expected a failed evaluation at {p:?}, got {other:?}"),
    }
}

fn line(a: f64, b: f64) -> Vec<f64> {
    (0..6).map(|i| a + b * 0.5 * i as f64).collect()
}

#[test]
fn python_oscillator_in_both_modes() {
    for mode in [ProgramMode::Persistent, ProgramMode::PerEvaluation] {
        let c = ProgramConfig {
            command: vec!["python3".into(), "examples/plugins/oscillator.py".into(), "10".into(), "40".into()],
            names: vec!["omega".into(), "zeta".into()],
            outputs: 40,
            channels: Some(pisces_models::toy::Channels::All("x".into())),
            mode,
            timeout: 30.0,
            nominal: Some(vec![2.0, 0.1]),
        };
        let m = ProgramModel::new(&c, &ctx()).unwrap();
        assert_eq!(m.layout().channels, vec!["x".to_string(); 40]);
        let out = m.evaluate(&[2.0, 0.1]).unwrap();
        let wd = 2.0 * (1.0f64 - 0.01).sqrt();
        for (k, x) in out.iter().enumerate() {
            let t = (k + 1) as f64 * 0.25;
            let exact = (-0.2 * t).exp() * ((wd * t).cos() + 0.2 / wd * (wd * t).sin());
            assert!((x - exact).abs() < 1e-12, "{mode:?} t = {t}: {x} vs {exact}");
        }
        let msg = eval_err(&m, &[-1.0, 0.1]);
        assert!(msg.contains("need omega > 0"), "{msg}");
        assert_eq!(m.failures(), FailureCounts { reported: 1, ..Default::default() });
        // Threads share the pool of processes.
        std::thread::scope(|s| {
            for t in 0..3 {
                let m = &m;
                s.spawn(move || assert_eq!(m.evaluate(&[1.0 + t as f64, 0.2]).unwrap().len(), 40));
            }
        });
    }
}

#[test]
fn misbehaving_program_fails_evaluations_and_recovers() {
    for mode in [ProgramMode::Persistent, ProgramMode::PerEvaluation] {
        let m = ProgramModel::new(&misbehave(mode, 3.0), &ctx()).unwrap();
        assert_eq!(m.evaluate(&[1.0, 2.0]).unwrap(), line(1.0, 2.0));

        let msg = eval_err(&m, &[-10.0, 0.0]);
        assert!(msg.contains("exited") && msg.contains("crashing on purpose"), "{mode:?}: {msg}");
        assert_eq!(m.evaluate(&[0.5, 1.0]).unwrap(), line(0.5, 1.0), "{mode:?}: restarted after a crash");

        let t = Instant::now();
        let msg = eval_err(&m, &[1000.0, 0.0]);
        assert!(msg.contains("no reply within 3 s"), "{mode:?}: {msg}");
        assert!(t.elapsed() < Duration::from_secs(15), "the timeout took {:?}", t.elapsed());
        assert_eq!(m.evaluate(&[0.5, 1.0]).unwrap(), line(0.5, 1.0), "{mode:?}: restarted after a hang");

        let msg = eval_err(&m, &[60.0, 0.0]);
        assert!(msg.contains("malformed reply `this is not json`"), "{mode:?}: {msg}");
        let msg = eval_err(&m, &[1.0, 60.0]);
        assert!(msg.contains("replied 2 outputs, expected 6"), "{mode:?}: {msg}");
        let msg = eval_err(&m, &[1.0, -60.0]);
        assert!(msg.contains("b is too negative"), "{mode:?}: {msg}");
        assert!(msg.contains("1 timeout, 1 crash, 1 malformed, 1 wrong count, 1 reported"), "{mode:?}: {msg}");
        assert_eq!(m.evaluate(&[2.0, 0.0]).unwrap(), line(2.0, 0.0));
        let f = m.failures();
        assert_eq!(f, FailureCounts { timeout: 1, crash: 1, malformed: 1, wrong_count: 1, reported: 1 }, "{mode:?}");
        assert_eq!(f.total(), 5);
    }
}

#[test]
fn bad_commands_are_config_errors_on_command() {
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("model.sh");
    // Echoes the request's id (`{"id":N,"params":[...]}`), as persistent mode requires.
    let echo = r#"id=$(printf '%s\n' "$request" | sed 's/.*"id":\([0-9]*\).*/\1/')
echo "{\"id\": $id, \"outputs\": [1]}"
"#;
    std::fs::write(&script, format!("#!/bin/sh\nread -r request\n{echo}")).unwrap();
    let c = |cmd: &str| ProgramConfig {
        command: vec![cmd.into()],
        names: vec!["a".into()],
        outputs: 1,
        channels: None,
        mode: ProgramMode::Persistent,
        timeout: 5.0,
        nominal: None,
    };
    let ctx = BuildContext::new(dir.path());
    let expect = |cfg: &ProgramConfig, field: &str, needle: &str| match ProgramModel::new(cfg, &ctx) {
        Err(ModelError::Config { field: f, reason }) => {
            assert_eq!(f, field, "{reason}");
            assert!(reason.contains(needle), "`{needle}` not in: {reason}");
        }
        other => panic!("expected a config error, got {other:?}"),
    };
    expect(&c("./model.sh"), "command", "is not executable");
    expect(&c("./missing.sh"), "command", "No such file");
    expect(&c("pisces-no-such-program-anywhere"), "command", "cannot start");
    expect(&c(""), "command", "empty");
    // A program that exits at once is caught while building (if it exits within the
    // 0.5 s watch; on a loaded machine it may not, and then the first evaluation fails).
    let mut gone = c("python3");
    gone.command.push("no_such_script.py".into());
    match ProgramModel::new(&gone, &ctx) {
        Err(ModelError::Config { field, reason }) => {
            assert_eq!(field, "command");
            assert!(reason.contains("before its first request") && reason.contains("no_such_script"), "{reason}");
        }
        Ok(m) => {
            let msg = eval_err(&m, &[1.0]);
            assert!(msg.contains("exited"), "{msg}");
        }
        Err(e) => panic!("{e}"),
    }
    let mut bad = c("./model.sh");
    bad.timeout = 0.0;
    expect(&bad, "timeout", "must be in");
    let mut bad = c("./model.sh");
    bad.outputs = 0;
    expect(&bad, "outputs", "at least 1");
    let mut bad = c("./model.sh");
    bad.nominal = Some(vec![1.0, 2.0]);
    expect(&bad, "nominal", "2 values");
    // Once executable, the shell script works (one process per evaluation).
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    let mut ok = c("./model.sh");
    ok.mode = ProgramMode::PerEvaluation;
    let m = ProgramModel::new(&ok, &ctx).unwrap();
    assert_eq!(m.evaluate(&[3.0]).unwrap(), vec![1.0]);
    assert_eq!(m.evaluate(&[4.0]).unwrap(), vec![1.0]);
    // In persistent mode the script answers once and exits: the next call restarts it.
    let m = ProgramModel::new(&c("./model.sh"), &ctx).unwrap();
    assert_eq!(m.evaluate(&[3.0]).unwrap(), vec![1.0]);
    for _ in 0..3 {
        match m.evaluate(&[3.0]) {
            Ok(v) => assert_eq!(v, vec![1.0]),
            Err(ModelError::Evaluation(msg)) => {
                assert!(msg.contains("exited") || msg.contains("cannot write"), "{msg}")
            }
            Err(e) => panic!("{e}"),
        }
    }
}
