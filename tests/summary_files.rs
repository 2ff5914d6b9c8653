//! Every committed `summary.json` (results/, 41 run directories of TMCMC, the surrogate and
//! Metropolis) reads back through `Summary::from_json` — each step and run record by its
//! sampler's registered reader — and writes out again byte for byte; the common summaries
//! read back are the ones the sampler's own records give.

use pisces::run_dir::json_text;
use pisces::run_dir::summary::Summary;
use std::path::{Path, PathBuf};

fn summaries(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            summaries(&p, out);
        } else if p.file_name().is_some_and(|n| n == "summary.json") {
            out.push(p);
        }
    }
}

#[test]
fn committed_summaries_read_back_and_write_out_unchanged() {
    let mut files = Vec::new();
    summaries(&Path::new(env!("CARGO_MANIFEST_DIR")).join("results"), &mut files);
    assert!(files.len() >= 30, "only {} summary.json files under results/", files.len());
    let mut samplers = std::collections::BTreeSet::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        let s = Summary::from_json(&text).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert_eq!(json_text(&s), text, "{} changed on the way through", f.display());
        assert_eq!(s.steps.len(), s.n_steps, "{}", f.display());
        // Registered readers give every step its number (1, 2, … for TMCMC stages).
        let first = s.steps.first().map(|r| r.summary.index);
        assert!(matches!((s.sampler.as_str(), first), ("metropolis", Some(0)) | (_, Some(1))), "{}", f.display());
        if s.sampler == "tmcmc_surrogate" {
            assert_eq!(s.diagnostics.summary.cost, s.cost, "{}", f.display());
            let last = s.steps.last().unwrap().summary;
            assert!(last.acceptance.is_none() && last.exponent == Some(1.0), "{}: the correction step", f.display());
        }
        samplers.insert(s.sampler.clone());
    }
    assert!(samplers.contains("tmcmc") && samplers.contains("tmcmc_surrogate"), "{samplers:?}");
}
