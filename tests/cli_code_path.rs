//! `pisces simulate --code-path` and `pisces run --code-path`: every path this CPU has
//! writes the same bytes, the summary (simulate) or timing.json (run) names the path that
//! ran, a run killed on one path resumes on another to the same files, and a path the CPU
//! lacks (or an unknown one) is refused with exit code 2.

mod cli_common;
use cli_common::*;

const PATHS: [&str; 3] = ["scalar", "avx2", "avx512"];

/// `pisces simulate` of examples/compare/brinkman.toml at T = 0.05 on `path`, into dir/path.
fn simulate(dir: &std::path::Path, path: &str) -> std::process::Output {
    let cfg = root().join("examples/compare/brinkman.toml");
    let out = dir.join(path);
    pisces()
        .arg("simulate")
        .args([cfg.to_str().unwrap(), "--out", out.to_str().unwrap(), "--no-plots", "--code-path", path])
        .args(["--set", "model.T=0.05", "--set", "model.dt_obs=0.01"])
        .output()
        .unwrap()
}

#[test]
fn every_code_path_writes_the_same_bytes_and_a_missing_one_is_refused() {
    let dir = tempdir();
    let auto = simulate(dir.path(), "auto");
    assert_ok(&auto);
    let mut ran = Vec::new();
    for path in PATHS {
        let o = simulate(dir.path(), path);
        // which paths this CPU has: the library's own detection
        let have = path.parse::<pisces_models::swimmer::kernel::CodePath>().unwrap().available();
        if !have {
            eprintln!("this CPU lacks the {path} path: refused, as it should be");
            assert_eq!(o.status.code(), Some(2), "--code-path {path} on a CPU without it:\n{}", stderr(&o));
            assert!(stderr(&o).contains(path), "the refusal names the path:\n{}", stderr(&o));
            continue;
        }
        assert_ok(&o);
        assert!(stdout(&o).contains(&format!("(code path {path})")), "the summary names the path:\n{}", stdout(&o));
        for file in ["observations.json", "observations.csv", "positions.csv"] {
            let (a, b) = (dir.path().join("auto").join(file), dir.path().join(path).join(file));
            assert!(std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(), "{file}: --code-path {path} differs");
        }
        ran.push(path);
    }
    eprintln!("paths compared with auto: {}", ran.join(", "));
    assert!(ran.contains(&"scalar"));
    let o = simulate(dir.path(), "sse9");
    assert_eq!(o.status.code(), Some(2), "an unknown path:\n{}", stderr(&o));
}

/// A small swimmer problem (one swimmer, T = 0.2, α inferred, surrogate TMCMC: 58 exact
/// runs) in `dir`, with its data synthesized by `pisces synth`.
fn write_swimmer_problem(dir: &std::path::Path) {
    let cfg = "[model]\ntype = \"swimmer\"\ninfer = [\"alpha\"]\nswimmers = 1\nobserve = \"head_velocity\"\n\
               K_C = 8.0\nT = 0.2\ndt = 1e-4\ndt_obs = 0.05\n\n\
               [model.fluid]\ntype = \"brinkmanlet\"\nalpha = 1.0\ndelta = 0.045\n\n\
               [noise]\ntype = \"gaussian_known\"\nsigma = 0.002\n\n[data]\nfile = \"data.json\"\n\n\
               [prior.alpha]\ntype = \"uniform\"\nlow = 0.0\nhigh = 2.0\n\n\
               [sampler]\ntype = \"tmcmc\"\nsamples = 200\nseed = 3\n\n[sampler.surrogate]\n";
    std::fs::write(dir.join("swimmer.toml"), cfg).unwrap();
    assert_ok(&run_in(dir, &["synth", "swimmer.toml", "--noise", "0.002", "--seed", "5", "--out", "data.json"]));
}

/// The code paths timing.json records, one per invocation.
fn recorded_paths(run: &std::path::Path) -> Vec<String> {
    let t = read_json(&run.join("timing.json"));
    t["invocations"].as_array().unwrap().iter().map(|i| i["code_path"].as_str().unwrap().to_string()).collect()
}

/// `pisces run --code-path`: a run on the scalar path (the one every CPU has, and the
/// slowest), killed in its exact correction with some of that step's runs in its journal,
/// resumed on `auto` (which answers those runs from the journal and makes the rest on the
/// fastest path), gives the files of a run on `auto` alone; timing.json says which path
/// each invocation ran. On a CPU with AVX2 or AVX-512 the resumed step thus mixes two paths.
#[test]
fn a_run_killed_on_one_path_resumes_on_another_to_the_same_files() {
    let dir = tempdir();
    let d = dir.path();
    write_swimmer_problem(d);
    assert_ok(&run_in(d, &["run", "swimmer.toml", "--out", "ref", "-q"]));
    let auto = recorded_paths(&d.join("ref"));
    assert_eq!(auto.len(), 1);
    assert!(PATHS.contains(&auto[0].as_str()), "{auto:?}");

    let mut child = spawn_in(d, &["run", "swimmer.toml", "--out", "cut", "--code-path", "scalar", "--threads", "1"]);
    // The last step (the exact correction) is the long one: wait for the stage file of the
    // step before it and for several runs in the journal (a header of 8 + 16 + 64 bytes,
    // then at least 41 bytes a run), then kill the run and resume it on `auto`.
    kill_in_step_and_resume(
        d,
        &mut child,
        "stages/stage_002.csv",
        88 + 8 * 41,
        &["run", "swimmer.toml", "--out", "cut", "--resume"],
        "the run ended before its correction had journaled runs",
    );
    assert_eq!(recorded_paths(&d.join("cut")), ["scalar".to_string(), auto[0].clone()]);

    // Every path this CPU has, from the start: the same files; one it lacks is refused.
    for path in PATHS {
        let out = format!("on_{path}");
        let o = run_in(d, &["run", "swimmer.toml", "--out", &out, "-q", "--code-path", path]);
        if !path.parse::<pisces_models::swimmer::kernel::CodePath>().unwrap().available() {
            eprintln!("this CPU lacks the {path} path: refused, as it should be");
            assert_refused(&o, &["run", "--code-path", path], &["--code-path", path]);
            continue;
        }
        assert_ok(&o);
        assert_same_results(&d.join("ref"), &d.join(&out));
        assert_eq!(recorded_paths(&d.join(&out)), [path]);
    }
    let o = run_in(d, &["run", "swimmer.toml", "--out", "x", "-q", "--code-path", "sse9"]);
    assert_refused(&o, &["run", "--code-path", "sse9"], &["--code-path sse9", "unknown code path"]);
}

/// A model with one implementation (here the linear-Gaussian model) takes only `--code-path auto`.
#[test]
fn a_model_with_one_implementation_refuses_another_code_path() {
    let dir = tempdir();
    let d = dir.path();
    write_slow_problem(d, 50);
    let o = run_in(d, &["run", "slow.toml", "--out", "x", "-q", "--code-path", "avx2"]);
    assert_refused(&o, &["run", "--code-path", "avx2"], &["--code-path avx2", "one implementation"]);
    assert!(!d.join("x").exists(), "a refused run leaves no run directory");
    assert_ok(&run_in(d, &["run", "slow.toml", "--out", "y", "-q", "--code-path", "auto"]));
}
