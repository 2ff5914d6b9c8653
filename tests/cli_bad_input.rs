//! Bad input to `pisces run`: exit code 2, a message naming the file and the field, no
//! panic, and no run directory (so no samples.csv or summary.json) left behind.

mod cli_common;
use cli_common::*;
use std::path::Path;

/// The fixture `tests/data/line.toml` with `edits` (from, to) applied, written with the
/// data fixtures into a fresh directory as `NAME.toml`.
fn variant(dir: &Path, name: &str, edits: &[(&str, &str)]) -> String {
    for d in ["line_nan.csv", "line_short.csv", "line_channel.csv"] {
        if !dir.join(d).exists() {
            copy_data(d, dir);
        }
    }
    line_variant(dir, name, edits)
}

/// Run `pisces run FILE --out out ARGS` in `dir` and check the bad-input contract;
/// `needles` must all appear in the message.
fn expect_bad(dir: &Path, file: &str, extra: &[&str], needles: &[&str]) {
    let out = dir.join(format!("out_{file}"));
    let mut args = vec!["run", file, "--out", out.to_str().unwrap(), "--quiet"];
    args.extend_from_slice(extra);
    let o = run_in(dir, &args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{file} {extra:?}: expected exit code 2, stderr:\n{err}");
    assert!(!err.contains("panicked"), "{file}: panic:\n{err}");
    assert!(err.starts_with("error: "), "{file}: {err}");
    assert!(err.contains(file), "{file}: the message does not name the file:\n{err}");
    for n in needles {
        assert!(err.contains(n), "{file} {extra:?}: the message lacks `{n}`:\n{err}");
    }
    assert!(!out.exists(), "{file}: the run directory {} was created", out.display());
    assert!(stdout(&o).is_empty(), "{file}: something on stdout: {}", stdout(&o));
}

#[test]
fn the_fixture_itself_is_good() {
    let dir = tempdir();
    let f = variant(dir.path(), "good", &[]);
    let o = run_in(dir.path(), &["run", &f, "--out", "good_run", "-q", "--set", "sampler.samples=50"]);
    assert_ok(&o);
    assert!(dir.path().join("good_run/summary.json").exists());
}

#[test]
fn missing_and_malformed_files() {
    let dir = tempdir();
    expect_bad(dir.path(), "nonexistent.toml", &[], &["cannot read"]);
    std::fs::write(dir.path().join("malformed.toml"), "[model\ntype = 1\n").unwrap();
    expect_bad(dir.path(), "malformed.toml", &[], &["not valid TOML", "line 1"]);
    let f = variant(dir.path(), "dup_table", &[("[prior.b]", "[prior.a]")]);
    expect_bad(dir.path(), &f, &[], &["not valid TOML", "prior.a"]);
}

#[test]
fn unknown_types() {
    let dir = tempdir();
    let f = variant(dir.path(), "unknown_model", &[("\"linear_gaussian\"", "\"linear_gausian\"")]);
    expect_bad(dir.path(), &f, &[], &["model.type", "linear_gausian"]);
    let f = variant(dir.path(), "unknown_prior", &[("\"uniform\"", "\"unifrom\"")]);
    expect_bad(dir.path(), &f, &[], &["prior.b.type", "unifrom"]);
    let f = variant(dir.path(), "unknown_sampler", &[("\"tmcmc\"", "\"nuts\"")]);
    expect_bad(dir.path(), &f, &[], &["sampler.type", "nuts"]);
    let f = variant(dir.path(), "unknown_noise", &[("\"gaussian_known\"", "\"cauchy\"")]);
    expect_bad(dir.path(), &f, &[], &["noise.type", "cauchy"]);
}

#[test]
fn unknown_fields() {
    let dir = tempdir();
    let f = variant(dir.path(), "field_model", &[("names = ", "nmes = ")]);
    expect_bad(dir.path(), &f, &[], &["[model]", "nmes"]);
    let f = variant(dir.path(), "field_noise", &[("sigma = 0.5", "sigma = 0.5\nsgima = 1")]);
    expect_bad(dir.path(), &f, &[], &["[noise]", "sgima"]);
    let f = variant(dir.path(), "field_prior", &[("low = -3.0", "lo = -3.0")]);
    expect_bad(dir.path(), &f, &[], &["prior.b", "`lo`"]);
    let f = variant(dir.path(), "field_sampler", &[("samples = 400", "sample = 400")]);
    expect_bad(dir.path(), &f, &[], &["[sampler]", "`sample`"]);
    let f = variant(dir.path(), "field_top", &[("[data]", "[dta]")]);
    expect_bad(dir.path(), &f, &[], &["`dta`"]);
    let f = variant(dir.path(), "field_type", &[("sd = 2.0", "sd = \"two\"")]);
    expect_bad(dir.path(), &f, &[], &["prior.a.sd", "invalid type"]);
    let f = variant(dir.path(), "field_type_model", &[("names = [\"a\", \"b\"]", "names = 3")]);
    expect_bad(dir.path(), &f, &[], &["model.names", "invalid type"]);
    let f = variant(dir.path(), "field_type_noise", &[("sigma = 0.5", "sigma = \"x\"")]);
    expect_bad(dir.path(), &f, &[], &["noise.sigma"]);
}

#[test]
fn parameters_and_priors() {
    let dir = tempdir();
    let f = variant(dir.path(), "named_twice", &[("[\"a\", \"b\"]", "[\"a\", \"a\"]")]);
    expect_bad(dir.path(), &f, &[], &["model.names", "named twice"]);
    // A model parameter with the name of an estimated noise parameter.
    let f = variant(
        dir.path(),
        "named_twice_noise",
        &[
            ("[\"a\", \"b\"]", "[\"a\", \"sigma\"]"),
            ("\"gaussian_known\"\nsigma = 0.5", "\"gaussian\""),
            ("[prior.b]", "[prior.sigma]"),
        ],
    );
    expect_bad(dir.path(), &f, &[], &["sigma", "named twice"]);
    let f = variant(dir.path(), "empty_support", &[("high = 3.0", "high = -3.0")]);
    expect_bad(dir.path(), &f, &[], &["prior.b", "empty support"]);
    let f = variant(dir.path(), "bad_sd", &[("sd = 2.0", "sd = -2.0")]);
    expect_bad(dir.path(), &f, &[], &["prior.a.sd"]);
    let f = variant(dir.path(), "missing_prior", &[("[prior.b]", "[prior.c]")]);
    expect_bad(dir.path(), &f, &[], &["prior.c", "no parameter"]);
}

#[test]
fn data_that_does_not_fit() {
    let dir = tempdir();
    let f = variant(dir.path(), "nan", &[("line.csv", "line_nan.csv")]);
    expect_bad(dir.path(), &f, &[], &["line_nan.csv", "value 3", "NaN"]);
    let f = variant(dir.path(), "short", &[("line.csv", "line_short.csv")]);
    expect_bad(dir.path(), &f, &[], &["line_short.csv", "5 values", "6 outputs"]);
    let f = variant(dir.path(), "channel", &[("line.csv", "line_channel.csv")]);
    expect_bad(dir.path(), &f, &[], &["line_channel.csv", "channel `z`"]);
    let f = variant(dir.path(), "no_data", &[("line.csv", "missing.csv")]);
    expect_bad(dir.path(), &f, &[], &["data.file", "missing.csv"]);
    let f = variant(dir.path(), "no_noise", &[("[noise]\ntype = \"gaussian_known\"\nsigma = 0.5\n", "")]);
    expect_bad(dir.path(), &f, &[], &["noise", "missing"]);
}

#[test]
fn sampler_options_and_overrides() {
    let dir = tempdir();
    let f = variant(dir.path(), "few_samples", &[("samples = 400", "samples = 1")]);
    expect_bad(dir.path(), &f, &[], &["[sampler]", "`samples`"]);
    let f = variant(dir.path(), "set", &[]);
    expect_bad(dir.path(), &f, &["--set", "sampler.samples"], &["--set", "sampler.samples"]);
    expect_bad(dir.path(), &f, &["--set", "sampler.samples=abc"], &["sampler.samples", "invalid type"]);
    expect_bad(dir.path(), &f, &["--set", "sampler.samples=1"], &["`samples`"]);
    expect_bad(dir.path(), &f, &["--set", "prior.b.high=-5"], &["prior.b", "empty support"]);
    expect_bad(dir.path(), &f, &["--set", "model.typo=1"], &["[model]", "unknown field `typo`"]);
}

#[test]
fn bad_command_lines_exit_2() {
    let dir = tempdir();
    let f = variant(dir.path(), "args", &[]);
    for args in
        [vec!["run"], vec!["run", &f, "--threads", "0"], vec!["run", &f, "--seed", "x"], vec!["run", &f, "--bogus"]]
    {
        let o = run_in(dir.path(), &args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"));
    }
    assert!(!dir.path().join("runs").exists());
}
