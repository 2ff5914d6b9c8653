//! The committed SBC directories (results/sbc/e1_reduced, e1_reduced_sized and
//! e1_reduced_t05, 200 replicates each of the reduced E1 problem with the fixed correction,
//! the sized one before its coefficient β and today's defaults,
//! docs/results.md (d)) read back through `pisces::run_dir::sbc`: every replicate
//! file is found and accepted under its manifest's fingerprint, and calibrating them with
//! `pisces_harness::sbc` gives back the committed `calibration.json` and `ranks.csv` byte
//! for byte. A change to the replicate format, its checks, the calibration or the files'
//! text fails here.

use pisces::run_dir::sbc::{CalibrationFile, Manifest, ranks_csv, read_finished};
use pisces::run_dir::{self, sbc};
use pisces_harness::sbc::calibrate;
use std::path::Path;

#[test]
fn the_committed_sbc_reads_back_and_recalibrates_to_its_files() {
    // Format 1 (no checksum), made before replicate files carried one.
    recalibrates("results/sbc/e1_reduced", true);
}

#[test]
fn the_committed_sized_sbc_reads_back_and_recalibrates_to_its_files() {
    recalibrates("results/sbc/e1_reduced_sized", false);
}

#[test]
fn the_committed_sbc_of_todays_defaults_reads_back_and_recalibrates_to_its_files() {
    recalibrates("results/sbc/e1_reduced_t05", false);
}

fn recalibrates(name: &str, format_1: bool) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join(name);
    let manifest: Manifest = serde_json::from_str(&std::fs::read_to_string(dir.join(sbc::MANIFEST)).unwrap()).unwrap();
    let calibration_text = std::fs::read_to_string(dir.join(sbc::CALIBRATION)).unwrap();
    let committed: serde_json::Value = serde_json::from_str(&calibration_text).unwrap();
    let requested = committed["replicates_requested"].as_u64().unwrap();
    let bins = committed["calibration"]["bins"].as_u64().unwrap() as usize;

    let (done, unchecked) = read_finished(&dir, requested, &manifest.fingerprint).unwrap();
    assert_eq!(done.len() as u64, requested, "every replicate file is read");
    let expect_unchecked = if format_1 { requested as usize } else { 0 };
    assert_eq!(unchecked, expect_unchecked, "format 1 files have no checksum, later ones do");
    let all: Vec<_> = done.into_values().collect();
    let c = calibrate(&manifest.parameters, &all, manifest.draws, bins).unwrap();
    let file = CalibrationFile::new(&manifest.sampler, manifest.seed, requested, &c, &all);
    assert_eq!(run_dir::json_text(&file), calibration_text, "calibration.json recomputed");
    let ranks = ranks_csv(&manifest.parameters, &all).unwrap();
    assert_eq!(ranks, std::fs::read_to_string(dir.join(sbc::RANKS)).unwrap(), "ranks.csv recomputed");

    // Under another SBC's fingerprint the same files are refused, naming the first.
    let e = read_finished(&dir, requested, "another").unwrap_err();
    assert!(e.to_string().contains("rep_000000.json belongs to another SBC"), "{e}");
}
