//! `pisces simulate --code-path`: every path this CPU has writes the same bytes, the
//! summary names the path that ran, and a path the CPU lacks (or an unknown one) is
//! refused with exit code 2.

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
