//! `pisces --help` and the help of `run`, `compare`, `sbc` and `serve` document every option.

mod cli_common;
use cli_common::*;

fn help(args: &[&str]) -> String {
    let o = pisces().args(args).output().unwrap();
    assert_ok(&o);
    stdout(&o)
}

/// Every option appears with a description (the text after it on its line or the next).
fn assert_documented(text: &str, options: &[&str]) {
    for opt in options {
        let line = text
            .lines()
            .position(|l| l.trim_start().starts_with(opt) || l.contains(&format!(", {opt}")))
            .unwrap_or_else(|| panic!("`{opt}` is not in the help:\n{text}"));
        let lines: Vec<&str> = text.lines().collect();
        let described = lines[line]
            .split(opt)
            .nth(1)
            .is_some_and(|rest| rest.trim_start_matches(|c: char| c != ' ').trim().len() > 3)
            || lines.get(line + 1).is_some_and(|l| l.trim().len() > 3 && !l.trim_start().starts_with('-'));
        assert!(described, "`{opt}` has no description:\n{text}");
    }
}

#[test]
fn top_level_help_lists_subcommands_and_global_options() {
    let h = help(&["--help"]);
    for sub in ["run", "compare", "simulate", "synth", "plot", "sbc", "serve"] {
        assert!(h.lines().any(|l| l.trim_start().starts_with(sub)), "no `{sub}` in:\n{h}");
    }
    assert_documented(&h, &["--threads", "--help", "--version"]);
}

#[test]
fn run_help_documents_every_option() {
    let h = help(&["run", "--help"]);
    assert!(h.contains("<CONFIG.toml>"));
    assert_documented(
        &h,
        &["--out", "--seed", "--set", "--resume", "--force", "--bridge", "--quiet", "--threads", "--help"],
    );
}

#[test]
fn compare_help_documents_every_option() {
    let h = help(&["compare", "--help"]);
    assert!(h.contains("<RUN_DIR>"));
    assert_documented(&h, &["--prior-prob", "--prior ", "--names", "--evidence", "--json", "--threads", "--help"]);
    for v in ["auto", "sampler", "tmcmc", "bridge"] {
        assert!(h.contains(v), "--evidence value `{v}` undocumented:\n{h}");
    }
}

#[test]
fn sbc_help_documents_every_option() {
    let h = help(&["sbc", "--help"]);
    assert!(h.contains("<CONFIG.toml>") && h.contains("--replicates <R>"));
    assert_documented(
        &h,
        &[
            "--replicates",
            "--out",
            "--seed",
            "--draws",
            "--bins",
            "--set",
            "--resume",
            "--quiet",
            "--threads",
            "--help",
        ],
    );
}

#[test]
fn serve_help_documents_every_option() {
    let h = help(&["serve", "--help"]);
    assert!(h.contains("<CONFIG.toml>"), "{h}");
    assert_documented(&h, &["--host", "--port", "--set", "--threads", "--help"]);
    assert!(h.contains("127.0.0.1") && h.contains("4242"), "the defaults are shown:\n{h}");
}
