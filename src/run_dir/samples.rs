//! `samples.csv` and the stage files: a column per parameter, then `ln_likelihood` and
//! `ln_prior`; every number in the shortest text that parses back to the same `f64`.

use pisces_samplers::SampleSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Shortest text that parses back to the same `f64`: plain decimal for moderate
/// magnitudes, exponent notation otherwise; `inf`, `-inf`, `NaN` for the rest.
pub fn fmt_f64(x: f64) -> String {
    if x.is_nan() {
        "NaN".to_string()
    } else if x.is_infinite() {
        if x > 0.0 { "inf".to_string() } else { "-inf".to_string() }
    } else if x == 0.0 || (1e-5..1e16).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// CSV text of a sample set: a column per parameter, then `ln_likelihood`, `ln_prior`.
pub fn samples_csv(names: &[String], set: &SampleSet) -> String {
    let mut s = String::with_capacity(set.samples.len() * (names.len() + 2) * 20);
    for n in names {
        s.push_str(&csv_field(n));
        s.push(',');
    }
    s.push_str("ln_likelihood,ln_prior\n");
    for ((theta, ll), lp) in set.samples.iter().zip(&set.ln_likelihood).zip(&set.ln_prior) {
        for v in theta {
            let _ = write!(s, "{},", fmt_f64(*v));
        }
        let _ = writeln!(s, "{},{}", fmt_f64(*ll), fmt_f64(*lp));
    }
    s
}

fn csv_field(name: &str) -> String {
    if name.contains([',', '"', '\n', '\r']) { format!("\"{}\"", name.replace('"', "\"\"")) } else { name.to_string() }
}

/// Why a sample CSV could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SamplesError {
    #[error("{}: {source}", .path.display())]
    Csv { path: PathBuf, source: csv::Error },
    #[error("{}: the last two columns must be `ln_likelihood,ln_prior`", .path.display())]
    Columns { path: PathBuf },
    #[error("{}: row {row}: {reason}", .path.display())]
    Row { path: PathBuf, row: usize, reason: String },
}

/// Read a sample CSV written by [`samples_csv`]: parameter names and the samples.
pub fn read_samples_csv(path: &Path) -> Result<(Vec<String>, SampleSet), SamplesError> {
    let csv_error = |source| SamplesError::Csv { path: path.to_path_buf(), source };
    let row_error = |row: usize, reason: String| SamplesError::Row { path: path.to_path_buf(), row: row + 1, reason };
    let mut rdr = csv::Reader::from_path(path).map_err(csv_error)?;
    let headers: Vec<String> = rdr.headers().map_err(csv_error)?.iter().map(str::to_string).collect();
    let n = headers.len();
    if n < 2 || headers[n - 2] != "ln_likelihood" || headers[n - 1] != "ln_prior" {
        return Err(SamplesError::Columns { path: path.to_path_buf() });
    }
    let mut set = SampleSet::default();
    for (row, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| row_error(row, e.to_string()))?;
        let vals: Vec<f64> = rec
            .iter()
            .map(|f| f.parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| row_error(row, e.to_string()))?;
        if vals.len() != n {
            return Err(row_error(row, format!("has {} fields, expected {n}", vals.len())));
        }
        set.samples.push(vals[..n - 2].to_vec());
        set.ln_likelihood.push(vals[n - 2]);
        set.ln_prior.push(vals[n - 1]);
    }
    Ok((headers[..n - 2].to_vec(), set))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_round_trip() {
        for x in [0.0, -0.0, 1.0, 0.1, 1.0 / 3.0, 1e-300, -2.5e-7, 123456.789, 6.02e23, f64::MAX, f64::MIN_POSITIVE] {
            let s = fmt_f64(x);
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), x.to_bits(), "{x} -> {s}");
        }
        assert_eq!(fmt_f64(f64::NEG_INFINITY), "-inf");
        assert_eq!("-inf".parse::<f64>().unwrap(), f64::NEG_INFINITY);
        assert_eq!(fmt_f64(0.25), "0.25");
        assert_eq!(fmt_f64(1e-7), "1e-7");
    }

    #[test]
    fn csv_round_trip() {
        let set = SampleSet {
            samples: vec![vec![1.0, -0.1], vec![1.0 / 3.0, 2e-9]],
            ln_likelihood: vec![-1.5, f64::NEG_INFINITY],
            ln_prior: vec![0.0, -0.7],
        };
        let names = vec!["a".to_string(), "b".to_string()];
        let dir = std::env::temp_dir().join(format!("pisces-out-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("s.csv");
        pisces_core::file::write_atomic(&p, samples_csv(&names, &set).as_bytes()).unwrap();
        let (n2, s2) = read_samples_csv(&p).unwrap();
        assert_eq!(n2, names);
        assert_eq!(s2, set);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
