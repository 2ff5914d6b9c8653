//! Inputs that were taken silently or without bound: `RAYON_NUM_THREADS` above the cap
//! of `--threads`, a device as data or configuration file, a CSV data file with two
//! `value` columns, and `compare` with prior probabilities whose sum overflows or a
//! summary.json whose ln Z is null.

mod cli_common;
use cli_common::*;
use std::path::Path;
use std::process::Output;

const FAST: &[&str] = &["--set", "sampler.samples=60"];

/// `pisces ARGS` in `dir` with `RAYON_NUM_THREADS=threads`.
fn run_with_rayon_threads(dir: &Path, threads: &str, args: &[&str]) -> Output {
    pisces().current_dir(dir).env("RAYON_NUM_THREADS", threads).args(args).output().unwrap()
}

/// `RAYON_NUM_THREADS=1000` started 1000 threads (2.6 s instead of 0.03 s for this run)
/// and timing.json said 1000: it is capped as `--threads` is, with the same warning, for
/// `run` and `sbc`; `--threads` still wins over it.
#[test]
fn rayon_num_threads_is_capped_like_threads() {
    let dir = tempdir();
    let d = dir.path();
    let f = line_variant(d, "line", &[]);
    let max = std::thread::available_parallelism().map_or(1, |c| c.get()) * 4;
    let expected = max.min(1000);
    let mut args = vec!["run", f.as_str(), "--out", "env", "-q"];
    args.extend_from_slice(FAST);
    let o = run_with_rayon_threads(d, "1000", &args);
    assert_ok(&o);
    let warning = format!("warning: RAYON_NUM_THREADS=1000: capped at {max} (4 per core");
    assert_eq!(stderr(&o).contains(&warning), 1000 > max, "{}", stderr(&o));
    assert_eq!(read_json(&d.join("env/timing.json"))["threads"], expected);

    let o = run_with_rayon_threads(
        d,
        "1000",
        &["sbc", &f, "-r", "2", "--draws", "19", "--out", "sbc", "-q", FAST[0], FAST[1]],
    );
    assert_ok(&o);
    assert_eq!(stderr(&o).contains(&warning), 1000 > max, "{}", stderr(&o));
    assert_eq!(read_json(&d.join("sbc/timing.json"))["invocations"][0]["threads"], expected);

    let mut args = vec!["run", f.as_str(), "--out", "flag", "-q", "--threads", "1"];
    args.extend_from_slice(FAST);
    let o = run_with_rayon_threads(d, "1000", &args);
    assert_ok(&o);
    assert!(!stderr(&o).contains("capped"), "{}", stderr(&o));
    assert_eq!(read_json(&d.join("flag/timing.json"))["threads"], 1);
}

/// Run `pisces ARGS` in `dir` with its address space limited to 4 GiB, so that an input
/// read without bound fails fast instead of taking the machine's memory.
#[cfg(target_os = "linux")]
fn run_bounded(dir: &Path, args: &[&str]) -> Output {
    use std::os::unix::process::CommandExt as _;
    let mut c = pisces();
    c.current_dir(dir).args(args);
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        c.pre_exec(|| {
            let limit = libc::rlimit { rlim_cur: 4 << 30, rlim_max: 4 << 30 };
            if libc::setrlimit(libc::RLIMIT_AS, &limit) == 0 { Ok(()) } else { Err(std::io::Error::last_os_error()) }
        });
    }
    c.output().unwrap()
}

/// A configuration file `/dev/zero` was read until memory ran out: a file that is not a
/// regular file is refused, named, before it is opened (a FIFO would block).
#[cfg(target_os = "linux")]
#[test]
fn a_device_as_configuration_file_is_refused() {
    let dir = tempdir();
    let d = dir.path();
    let args = ["run", "/dev/zero", "--out", "zero_cfg", "-q"];
    let o = run_bounded(d, &args);
    assert_refused(&o, &args, &["cannot read configuration file /dev/zero", "not a regular file"]);
    assert!(!d.join("zero_cfg").exists());
}

/// `data.file = "/dev/zero"` was read until memory ran out (3.4 GB after 5 s), and so was
/// a design matrix file: refused as the configuration file is, naming it.
#[cfg(target_os = "linux")]
#[test]
fn a_device_as_data_or_design_file_is_refused() {
    let dir = tempdir();
    let d = dir.path();
    let f = line_variant(d, "zero", &[("file = \"line.csv\"", "file = \"/dev/zero\"")]);
    let args = ["run", f.as_str(), "--out", "zero_run", "-q"];
    assert_refused(&run_bounded(d, &args), &args, &["zero.toml", "/dev/zero", "not a regular file"]);
    assert!(!d.join("zero_run").exists());
    let design = "design = [[1.0, 0.0], [1.0, 0.5], [1.0, 1.0], [1.0, 1.5], [1.0, 2.0], [1.0, 2.5]]";
    let f = line_variant(d, "zero_design", &[(design, "design_file = \"/dev/zero\"")]);
    let args = ["run", f.as_str(), "--out", "zero_design_run", "-q"];
    assert_refused(&run_bounded(d, &args), &args, &["zero_design.toml", "/dev/zero", "not a regular file"]);
}

/// A CSV data file with two `value` columns was read as its first one.
#[test]
fn a_duplicate_csv_column_is_refused() {
    let dir = tempdir();
    let d = dir.path();
    let f = line_variant(d, "dup", &[("file = \"line.csv\"", "file = \"dup.csv\"")]);
    let csv = std::fs::read_to_string(data("line.csv")).unwrap();
    let mut lines = csv.lines();
    let mut text = format!("{},value\n", lines.next().unwrap());
    for l in lines {
        text += &format!("{l},9.5\n");
    }
    std::fs::write(d.join("dup.csv"), text).unwrap();
    let args = ["run", f.as_str(), "--out", "dup_run", "-q"];
    assert_refused(&run_in(d, &args), &args, &["dup.csv", "`value`", "more than once"]);
    assert!(!d.join("dup_run").exists());
}

/// `--prior-prob 1e308,1e308` summed to infinity ("at least one model needs a prior
/// probability > 0"); a summary.json with a null ln Z gave "sampler option log_evidence …
/// NaN". Both are handled as compare's own input, naming the run's file.
#[test]
fn compare_normalises_huge_prior_probabilities_and_names_a_missing_log_evidence() {
    let dir = tempdir();
    let d = dir.path();
    let f = line_variant(d, "line", &[]);
    let g = line_variant(d, "wide", &[("sd = 2.0", "sd = 20.0")]);
    assert_ok(&run_in(d, &["run", &f, "--out", "narrow", "-q", FAST[0], FAST[1]]));
    assert_ok(&run_in(d, &["run", &g, "--out", "wide", "-q", FAST[0], FAST[1]]));
    let equal = run_in(d, &["compare", "narrow", "wide"]);
    assert_ok(&equal);
    let huge = run_in(d, &["compare", "narrow", "wide", "--prior-prob", "1e308,1e308"]);
    assert_ok(&huge);
    assert_eq!(stdout(&huge), stdout(&equal));

    std::fs::create_dir(d.join("null")).unwrap();
    let mut s = read_json(&d.join("wide/summary.json"));
    s["log_evidence"]["tmcmc"]["value"] = serde_json::Value::Null;
    std::fs::write(d.join("null/summary.json"), s.to_string()).unwrap();
    let args = ["compare", "narrow", "null"];
    let o = run_in(d, &args);
    assert_refused(&o, &args, &["summary.json has no log-evidence (ln Z `tmcmc` is null)"]);
    assert!(!stderr(&o).contains("sampler option"), "{}", stderr(&o));
}
