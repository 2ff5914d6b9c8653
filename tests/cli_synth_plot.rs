//! `pisces synth` and `pisces plot` end to end, on a fast toy model (a straight line,
//! `polynomial` of degree 1) so that every case runs in well under a second.

mod cli_common;
use cli_common::*;
use pisces_core::{Dataset, Univariate};
use std::path::Path;

/// y = a + b x at 20 locations, nominal a = 1, b = 2; relative noise, one group or one per
/// channel (`u` for the first ten outputs, `w` for the rest).
fn line_config(dir: &Path, per_channel: bool, with_nominal: bool) -> std::path::PathBuf {
    let x: Vec<String> = (0..20).map(|i| format!("{:.1}", i as f64 * 0.1)).collect();
    let channels = if per_channel {
        let c: Vec<&str> = (0..20).map(|i| if i < 10 { "\"u\"" } else { "\"w\"" }).collect();
        format!("channels = [{}]\n", c.join(", "))
    } else {
        String::new()
    };
    let nominal = if with_nominal { "nominal = [1.0, 2.0]\n" } else { "" };
    let (groups, noise_priors) = if per_channel {
        (
            "per_channel",
            "[prior.s_u]\ntype = \"uniform\"\nlow = 0.0\nhigh = 0.5\n\n[prior.s_w]\ntype = \"uniform\"\nlow = 0.0\nhigh = 0.5\n",
        )
    } else {
        ("all", "[prior.s]\ntype = \"uniform\"\nlow = 0.0\nhigh = 0.5\n")
    };
    let text = format!(
        "[model]\ntype = \"polynomial\"\ndegree = 1\nnames = [\"a\", \"b\"]\nx = [{}]\n{channels}{nominal}\n\
         [noise]\ntype = \"relative\"\ngroups = \"{groups}\"\n\n[data]\nfile = \"line_data.json\"\n\n\
         [prior.a]\ntype = \"uniform\"\nlow = 0.0\nhigh = 2.0\n\n[prior.b]\ntype = \"uniform\"\nlow = 0.0\nhigh = 4.0\n\n\
         {noise_priors}\n[sampler]\ntype = \"tmcmc\"\nsamples = 300\nseed = 5\n",
        x.join(", ")
    );
    let name = match (per_channel, with_nominal) {
        (false, true) => "line.toml",
        (true, true) => "line_pc.toml",
        (_, false) => "line_nonominal.toml",
    };
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn clean_line() -> Vec<f64> {
    (0..20).map(|i| 1.0 + 2.0 * (i as f64 * 0.1)).collect()
}

#[test]
fn synth_adds_relative_noise_from_the_seed_stream() {
    let dir = tempdir();
    let d = dir.path();
    line_config(d, false, true);
    let o = run_in(d, &["synth", "line.toml", "--noise", "0.05", "--seed", "9", "--out", "data.json"]);
    assert_ok(&o);
    let ds = Dataset::read(&d.join("data.json")).unwrap();
    let clean = clean_line();
    let beta = clean.iter().map(|v| v.abs()).sum::<f64>() / 20.0;
    assert!((ds.meta.beta["all"] - beta).abs() < 1e-12, "β {:?} vs {beta}", ds.meta.beta);
    assert_eq!(ds.meta.noise_level, Some(0.05));
    assert_eq!(ds.meta.seed, Some(9));
    assert_eq!(ds.meta.nominal.get("a"), Some(&1.0));
    assert_eq!(ds.meta.nominal.get("b"), Some(&2.0));
    assert!(ds.meta.description.contains("--noise 0.05"), "{}", ds.meta.description);
    assert_eq!(ds.channels, vec!["y".to_string(); 20]);
    // D_k = ξ_k + γ β ε_k, ε from stream(seed, 0, 0) in output order.
    let mut rng = pisces_core::rng::stream(9, 0, 0);
    let n = Univariate::Normal { mean: 0.0, sd: 1.0 };
    for (k, (v, xi)) in ds.values.iter().zip(&clean).enumerate() {
        let want = xi + 0.05 * beta * n.sample(&mut rng);
        assert!((v - want).abs() <= 1e-12 * want.abs().max(1.0), "value {k}: {v} vs {want}");
    }

    // Same seed, same bytes; another seed, other values; CSV by extension, same data.
    assert_ok(&run_in(d, &["synth", "line.toml", "--noise", "0.05", "--seed", "9", "--out", "again.json"]));
    assert_eq!(std::fs::read(d.join("data.json")).unwrap(), std::fs::read(d.join("again.json")).unwrap());
    assert_ok(&run_in(d, &["synth", "line.toml", "--noise", "0.05", "--seed", "10", "--out", "other.json"]));
    assert_ne!(Dataset::read(&d.join("other.json")).unwrap().values, ds.values);
    assert_ok(&run_in(d, &["synth", "line.toml", "--noise", "0.05", "--seed", "9", "--out", "data.csv"]));
    let csv = Dataset::read(&d.join("data.csv")).unwrap();
    assert_eq!(csv.meta, ds.meta);
    for (a, b) in csv.values.iter().zip(&ds.values) {
        assert!((a - b).abs() <= 1e-15 * b.abs(), "{a} vs {b}");
    }

    // Without --out: the configuration's [data] file; --set reaches the model.
    assert_ok(&run_in(d, &["synth", "line.toml", "--noise", "0.1", "--set", "model.nominal=[0.5, 1.0]", "-q"]));
    let ds = Dataset::read(&d.join("line_data.json")).unwrap();
    assert_eq!(ds.meta.nominal.get("a"), Some(&0.5));
    assert_eq!(ds.meta.noise_level, Some(0.1));
}

#[test]
fn synth_beta_per_channel_group() {
    let dir = tempdir();
    let d = dir.path();
    line_config(d, true, true);
    assert_ok(&run_in(d, &["synth", "line_pc.toml", "--noise", "0.01", "--out", "pc.json"]));
    let ds = Dataset::read(&d.join("pc.json")).unwrap();
    let clean = clean_line();
    let bu = clean[..10].iter().sum::<f64>() / 10.0;
    let bw = clean[10..].iter().sum::<f64>() / 10.0;
    assert_eq!(ds.meta.beta.len(), 2);
    assert!((ds.meta.beta["u"] - bu).abs() < 1e-12 && (ds.meta.beta["w"] - bw).abs() < 1e-12, "{:?}", ds.meta.beta);
    // The data run as they are: relative noise finds β for both groups.
    assert_ok(&run_in(
        d,
        &["run", "line_pc.toml", "--set", "data.file=\"pc.json\"", "--set", "sampler.samples=100", "-q"],
    ));
}

#[test]
fn synth_rejects_bad_input_with_exit_code_2() {
    let dir = tempdir();
    let d = dir.path();
    line_config(d, false, true);
    line_config(d, false, false);
    let cases: &[(&[&str], &str)] = &[
        (&["synth", "line.toml", "--noise", "0", "--out", "x.json"], "--noise"),
        (&["synth", "line.toml", "--noise", "-0.1", "--out", "x.json"], "--noise"),
        (&["synth", "line.toml", "--noise", "NaN", "--out", "x.json"], "--noise"),
        (&["synth", "line.toml", "--noise", "inf", "--out", "x.json"], "--noise"),
        (&["synth", "line_nonominal.toml", "--noise", "0.1", "--out", "x.json"], "nominal"),
        (&["synth", "missing.toml", "--noise", "0.1", "--out", "x.json"], "missing.toml"),
        (&["synth", "line.toml", "--noise", "0.1", "--set", "model.degre=2", "--out", "x.json"], "degre"),
        (
            &["synth", "line.toml", "--noise", "0.1", "--set", "noise.groups=\"by_magic\"", "--out", "x.json"],
            "by_magic",
        ),
    ];
    for (args, needle) in cases {
        let o = run_in(d, args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{args:?}: message lacks `{needle}`: {}", stderr(&o));
    }
    assert!(!d.join("x.json").exists(), "bad input left a data file");
}

#[test]
fn plot_draws_corner_and_stages_and_prints_the_table() {
    let dir = tempdir();
    let d = dir.path();
    line_config(d, false, true);
    assert_ok(&run_in(d, &["synth", "line.toml", "--noise", "0.05", "--seed", "3", "-q"]));
    assert_ok(&run_in(d, &["run", "line.toml", "--out", "run", "-q"]));

    let o = run_in(d, &["plot", "run"]);
    assert_ok(&o);
    for f in ["corner.png", "corner.svg", "stages.png", "stages.svg"] {
        let p = d.join("run/plots").join(f);
        let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        if f.ends_with(".png") {
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{f} is not a PNG");
        } else {
            let text = String::from_utf8(bytes).unwrap();
            let label = if f.starts_with("corner") { "σ/β" } else { "q_j" };
            assert!(text.contains("<svg") && text.contains(label), "{f}: no SVG or no axis label `{label}`");
        }
        assert!(stdout(&o).contains(f), "plot does not list {f}");
    }
    // --out, --stage and --all-stages.
    assert_ok(&run_in(d, &["plot", "run", "--out", "pics", "--stage", "1", "--all-stages"]));
    assert!(d.join("pics/corner_stage_001.png").is_file());
    let n_stages = std::fs::read_dir(d.join("run/stages"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().starts_with("stage_"))
        .count();
    assert!(d.join(format!("pics/corner_stage_{n_stages:03}.svg")).is_file());

    // The table, with a reference file matched by run directory name.
    std::fs::write(d.join("ref.toml"), "[run]\nlabel = \"line 5%\"\na = { mean = 1.01, cov = 4.5 }\n").unwrap();
    let o = run_in(d, &["plot", "--table", "--reference", "ref.toml", "run"]);
    assert_ok(&o);
    let t = stdout(&o);
    assert!(t.contains("line 5%") && t.contains("1.0100") && t.contains("4.500"), "{t}");
    assert!(t.contains("log-evidence") && t.contains("correlations"), "{t}");
    let s = read_json(&d.join("run/summary.json"));
    let mean_a = s["parameters"][0]["mean"].as_f64().unwrap();
    assert!(t.contains(&format!("{mean_a:.4}")), "table lacks mean of a {mean_a}: {t}");
    let o = run_in(d, &["plot", "--table", "--markdown", "run"]);
    assert_ok(&o);
    assert!(stdout(&o).starts_with("| experiment | parameter |"), "{}", stdout(&o));
    // Two runs of one experiment (same directory name) in one table: each labelled with
    // the folder that holds it; a run alone keeps its plain label.
    assert!(!t.contains("line 5% ("), "{t}");
    assert_ok(&run_in(d, &["run", "line.toml", "--out", "other/run", "-q"]));
    let o = run_in(d, &["plot", "--table", "--markdown", "--reference", "ref.toml", "run", "other/run"]);
    assert_ok(&o);
    let t = stdout(&o);
    let own = d.file_name().unwrap().to_string_lossy().into_owned();
    assert!(t.contains(&format!("| line 5% ({own}) |")) && t.contains("| line 5% (other) |"), "{t}");

    // Bad input: not a run directory, bad reference file.
    let o = run_in(d, &["plot", "nowhere"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    std::fs::write(d.join("bad.toml"), "[run]\na = { mean = \"x\", cov = 1 }\n").unwrap();
    let o = run_in(d, &["plot", "--table", "--reference", "bad.toml", "run"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("run.a.mean"), "{}", stderr(&o));
}

#[test]
fn plot_shows_an_unfinished_run_from_its_latest_stage() {
    let dir = tempdir();
    let d = dir.path();
    line_config(d, false, true);
    assert_ok(&run_in(d, &["synth", "line.toml", "--noise", "0.05", "--seed", "3", "-q"]));
    assert_ok(&run_in(d, &["run", "line.toml", "--out", "run", "-q"]));
    // Remove the finished run's results: what is left looks like an interrupted run.
    for f in ["samples.csv", "summary.json"] {
        std::fs::remove_file(d.join("run").join(f)).unwrap();
    }
    let o = run_in(d, &["plot", "run"]);
    assert_ok(&o);
    assert!(d.join("run/plots/corner.png").is_file());
    assert!(!d.join("run/plots/stages.png").exists());
    assert!(stderr(&o).contains("unfinished"), "{}", stderr(&o));
}

/// Noise parameters are the noise model's, whatever the names: model parameters called
/// `s_a` and `sigma_b` are shown by name, correlated with each other and have the model's
/// nominal values; the relative noise level (`s_u`, `s_w` per channel) is σ/β with the
/// data's noise level as nominal value.
#[test]
fn plot_tells_noise_parameters_by_the_noise_model_not_by_name() {
    let dir = tempdir();
    let d = dir.path();
    let p = line_config(d, true, true);
    let text = std::fs::read_to_string(&p).unwrap();
    let text = text
        .replace("names = [\"a\", \"b\"]", "names = [\"s_a\", \"sigma_b\"]")
        .replace("[prior.a]", "[prior.s_a]")
        .replace("[prior.b]", "[prior.sigma_b]");
    std::fs::write(&p, text).unwrap();
    assert_ok(&run_in(d, &["synth", "line_pc.toml", "--noise", "0.05", "--seed", "3", "-q"]));
    assert_ok(&run_in(d, &["run", "line_pc.toml", "--out", "run", "-q"]));
    let o = run_in(d, &["plot", "--table", "run"]);
    assert_ok(&o);
    let t = stdout(&o);
    let row = |label: &str| {
        t.lines()
            .find(|l| l.split_whitespace().take(3).collect::<Vec<_>>().join(" ").contains(label))
            .unwrap_or_else(|| panic!("no row `{label}` in {t}"))
            .to_string()
    };
    assert!(row("s_a").contains(" 1.000 "), "nominal of s_a: {t}");
    assert!(row("sigma_b").contains(" 2.000 "), "nominal of sigma_b: {t}");
    assert!(row("σ/β (u)").contains("0.05000") && row("σ/β (w)").contains("0.05000"), "noise levels: {t}");
    assert!(t.contains("s_a–sigma_b"), "the two model parameters' correlation is missing: {t}");
    assert!(!t.contains("σ/β (u)–σ/β (w)"), "noise–noise correlations are not reported: {t}");
    assert_ok(&run_in(d, &["plot", "run"]));
    let svg = std::fs::read_to_string(d.join("run/plots/corner.svg")).unwrap();
    assert!(svg.contains("sigma_b") && svg.contains("σ/β (w)"), "corner plot labels");
}
