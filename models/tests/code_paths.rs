//! Every code path of the pair loop gives the same bits (docs/performance.md, "One result
//! on every path"): the full swimmer step loop run on each path this CPU has, compared bit
//! for bit, and the committed swimmer data of examples/compare/ (synthesized on the
//! AVX-512 path) remade on each path, byte for byte. Paths the CPU lacks are skipped, and
//! the tests say so on standard error.

use pisces_core::{ForwardModel, Univariate};
use pisces_models::swimmer::kernel::CodePath;
use pisces_models::swimmer::{Observe, SwimmerConfig, SwimmerModel};
use std::path::PathBuf;

const PATHS: [CodePath; 3] = [CodePath::Scalar, CodePath::Avx2, CodePath::Avx512];

/// The paths this CPU has; the others are named on standard error as skipped.
fn paths(test: &str) -> Vec<CodePath> {
    let (have, lack): (Vec<CodePath>, Vec<CodePath>) = PATHS.into_iter().partition(|p| p.available());
    for p in &lack {
        eprintln!("{test}: this CPU lacks the {p} path: skipped");
    }
    eprintln!("{test}: paths run: {}", have.iter().map(|p| p.name()).collect::<Vec<_>>().join(", "));
    have
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn model_on(cfg: &SwimmerConfig, path: CodePath) -> SwimmerModel {
    let mut model = SwimmerModel::new(cfg).unwrap();
    model.set_code_path(path).unwrap();
    assert_eq!(model.code_path(), path.name());
    model
}

/// The swimmer step loop (forces, kernel, Euler update, checks) for 1 and 2 swimmers
/// (74 and 148 points: n mod 8 = 2 and 4, so both the tiles and the rows of the last
/// points run), outputs and final positions compared bit for bit between every path.
#[test]
fn the_step_loop_gives_the_same_bits_on_every_path() {
    let have = paths("the_step_loop_gives_the_same_bits_on_every_path");
    for swimmers in [1usize, 2] {
        let cfg = SwimmerConfig {
            swimmers,
            t_final: 0.05,
            dt_obs: 0.01,
            d: 0.4, // close enough that the swimmers' pairs span many table intervals
            observe: Some(if swimmers == 1 { Observe::HeadVelocity } else { Observe::Distances }),
            ..Default::default()
        };
        let mut runs = Vec::new();
        for &path in &have {
            let model = model_on(&cfg, path);
            let params = model.nominal().unwrap();
            let out = model.evaluate(&params).unwrap();
            let (sim, mut state) = model.instance(&params).unwrap();
            sim.run(&mut state, model.steps(), usize::MAX, |_, _, _, _| {}).unwrap();
            assert_eq!(state.step, 500);
            runs.push((path, bits(&out), bits(&state.x), bits(&state.y)));
        }
        let (p0, out0, x0, y0) = &runs[0];
        for (p, out, x, y) in &runs[1..] {
            assert!(out == out0, "{swimmers} swimmer(s): outputs of the {p} and {p0} paths differ in their bits");
            assert!(x == x0 && y == y0, "{swimmers} swimmer(s): positions of the {p} and {p0} paths differ");
        }
    }
}

/// examples/compare/data/swimmer.json (`pisces synth examples/compare/brinkman.toml
/// --noise 0.02 --seed 11`, made on the AVX-512 path) remade on every path of this CPU as
/// `pisces synth` makes it (noise-free outputs ξ at the nominal values, β = mean |ξ|,
/// D = ξ + γ β ε with ε from the stream (11, 0, 0)): β and every value bit for bit.
#[test]
fn the_committed_compare_data_are_remade_on_every_path() {
    let have = paths("the_committed_compare_data_are_remade_on_every_path");
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let text = std::fs::read_to_string(root.join("examples/compare/brinkman.toml")).unwrap();
    let mut table: toml::Table = toml::from_str(&text).unwrap();
    let toml::Value::Table(mut model) = table.remove("model").unwrap() else { panic!("[model] is not a table") };
    assert_eq!(model.remove("type").and_then(|t| t.as_str().map(String::from)).as_deref(), Some("swimmer"));
    let cfg: SwimmerConfig = toml::Value::Table(model).try_into().unwrap();
    let data: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("examples/compare/data/swimmer.json")).unwrap())
            .unwrap();
    let committed: Vec<f64> = data["values"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let meta = &data["meta"];
    let (gamma, seed) = (meta["noise_level"].as_f64().unwrap(), meta["seed"].as_u64().unwrap());
    let beta_committed = meta["beta"]["all"].as_f64().unwrap();
    assert_eq!((gamma, seed, committed.len()), (0.02, 11, 40));
    for path in have {
        let model = model_on(&cfg, path);
        let xi = model.evaluate(&model.nominal().unwrap()).unwrap();
        let mut sum = 0.0;
        for v in &xi {
            sum += v.abs();
        }
        let beta = sum / xi.len() as f64;
        assert_eq!(beta.to_bits(), beta_committed.to_bits(), "{path}: β = {beta:e}, committed {beta_committed:e}");
        let mut rng = pisces_core::rng::stream(seed, 0, 0);
        let normal = Univariate::Normal { mean: 0.0, sd: 1.0 };
        let values: Vec<f64> = xi.iter().map(|x| x + gamma * beta * normal.sample(&mut rng)).collect();
        let bad: Vec<usize> = (0..values.len()).filter(|&k| values[k].to_bits() != committed[k].to_bits()).collect();
        assert!(bad.is_empty(), "{path}: {} of 40 values differ from the committed data (first: {:?})", bad.len(), {
            let k = bad[0];
            (k, values[k], committed[k])
        });
    }
}
