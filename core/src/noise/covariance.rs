//! Correlated Gaussian errors with a full covariance C_g per group read from CSV files
//! (`gaussian_covariance`), optionally scaled: Σ_g = s_g²·C_g with s_g estimated.

use super::{GroupIndex, GroupParam, Groups, NoiseConfig, NoiseModel, NoiseParam, NoiseRole};
use crate::{BuildContext, Dataset, Error};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// The covariance files: one for every group (`covariance = "cov.csv"`) or one per group
/// (`covariance = { vx = "cvx.csv", vy = "cvy.csv" }`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum CovarianceFiles {
    All(PathBuf),
    PerGroup(BTreeMap<String, PathBuf>),
}

impl CovarianceFiles {
    /// The file of every group, in `groups` order.
    fn per_group(&self, groups: &[String]) -> Result<Vec<PathBuf>, Error> {
        let map = match self {
            CovarianceFiles::All(p) => return Ok(vec![p.clone(); groups.len()]),
            CovarianceFiles::PerGroup(map) => map,
        };
        if let Some(extra) = map.keys().find(|k| !groups.contains(k)) {
            let reason = format!("no such noise group (the groups are: {})", groups.join(", "));
            return Err(Error::config(format!("noise.covariance.{extra}"), reason));
        }
        let file = |g: &String| map.get(g).cloned();
        groups
            .iter()
            .map(|g| file(g).ok_or_else(|| Error::config(format!("noise.covariance.{g}"), "missing")))
            .collect()
    }
}

/// `type = "gaussian_covariance"`: Gaussian errors with covariance C_g from `covariance`;
/// `scaled = true` estimates s (`s` / `s_GROUP`) with Σ_g = s_g²·C_g.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaussianCovariance {
    pub covariance: CovarianceFiles,
    #[serde(default)]
    pub groups: Groups,
    #[serde(default)]
    pub scaled: bool,
}

#[typetag::serde(name = "gaussian_covariance")]
impl NoiseConfig for GaussianCovariance {
    fn build(&self, data: &Dataset, ctx: &BuildContext) -> Result<Box<dyn NoiseModel>, Error> {
        Ok(Box::new(CovarianceNoise::new(self, data, ctx)?))
    }
    fn groups(&self) -> &Groups {
        &self.groups
    }
}

/// A covariance matrix C factored once: C = L·Lᵀ, the precision C⁻¹ and ln det C (L and
/// C⁻¹ as packed row-major lower triangles: row i holds columns 0..=i).
#[derive(Debug, Clone)]
pub struct Factor {
    pub n: usize,
    pub ln_det: f64,
    /// L, packed.
    pub l: Vec<f64>,
    /// C⁻¹, packed.
    pub precision: Vec<f64>,
}

/// Where row i of a packed lower triangle starts.
fn row_start(i: usize) -> usize {
    i * (i + 1) / 2
}

/// Σ a_i b_i with four accumulators in a fixed order (the same bits on every machine).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    let mut acc = [0.0; 4];
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

impl Factor {
    /// Factor the symmetric row-major n×n `a` (its lower triangle is read); `Err` (a reason)
    /// if it is not positive definite, naming its smallest eigenvalue.
    pub fn new(a: &[f64], n: usize) -> Result<Self, String> {
        use faer::linalg::solvers::DenseSolveCore as _;
        let m = faer::Mat::<f64>::from_fn(n, n, |i, j| a[i * n + j]);
        let llt = m.llt(faer::Side::Lower).map_err(|_| not_positive_definite(&m))?;
        let packed = |x: faer::MatRef<'_, f64>| (0..n).flat_map(|i| (0..=i).map(move |j| x[(i, j)])).collect();
        let l: Vec<f64> = packed(llt.L());
        let ln_det = 2.0 * (0..n).map(|i| l[row_start(i) + i].ln()).sum::<f64>();
        Ok(Factor { n, ln_det, precision: packed(llt.inverse().as_ref()), l })
    }

    /// y ← L⁻¹ y (forward substitution, O(n²)).
    pub fn solve_lower(&self, y: &mut [f64]) {
        for i in 0..self.n {
            let row = &self.l[row_start(i)..row_start(i + 1)];
            y[i] = (y[i] - dot(&row[..i], &y[..i])) / row[i];
        }
    }

    /// L z (O(n²)).
    pub fn mul_lower(&self, z: &[f64]) -> Vec<f64> {
        (0..self.n).map(|i| dot(&self.l[row_start(i)..row_start(i + 1)], &z[..=i])).collect()
    }

    /// The error-bound sums (Σ s_i²(C⁻¹r)_i², ½ Σ_ij C⁻¹_ij² s_i² s_j², ½ Σ s_i² C⁻¹_ii) in one
    /// pass over the packed precision; `s2` holds the s_i².
    pub fn error_terms(&self, r: &[f64], s2: &[f64]) -> [f64; 3] {
        let mut x = vec![0.0; self.n];
        let (mut pairs, mut shift) = (0.0, 0.0);
        for i in 0..self.n {
            let row = &self.precision[row_start(i)..row_start(i + 1)];
            let mut off = 0.0;
            for j in 0..i {
                x[i] += row[j] * r[j];
                x[j] += row[j] * r[i];
                off += row[j] * row[j] * s2[j];
            }
            x[i] += row[i] * r[i];
            pairs += 0.5 * s2[i] * (2.0 * off + row[i] * row[i] * s2[i]);
            shift += 0.5 * s2[i] * row[i];
        }
        [x.iter().zip(s2).map(|(x, s)| s * x * x).sum(), pairs, shift]
    }
}

/// The reason a matrix failed to factor, with its extreme eigenvalues.
fn not_positive_definite(m: &faer::Mat<f64>) -> String {
    match m.self_adjoint_eigenvalues(faer::Side::Lower) {
        Ok(ev) => {
            let (lo, hi) = ev.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &e| (a.min(e), b.max(e)));
            format!("is not positive definite: its smallest eigenvalue is {lo:.3e} (the largest {hi:.3e})")
        }
        Err(_) => "is not positive definite (its eigenvalues could not be computed)".into(),
    }
}

/// A matrix from CSV text: one row per line, comma-separated numbers, blank lines and lines
/// starting with `#` ignored; row-major with its size, or the reason it is not one.
pub fn parse_matrix(text: &str) -> Result<(Vec<f64>, usize), String> {
    let mut rows: Vec<Vec<f64>> = Vec::new();
    for (line, t) in text.lines().map(str::trim).enumerate() {
        if !(t.is_empty() || t.starts_with('#')) {
            rows.push(parse_row(t, line + 1, rows.len() + 1)?);
        }
    }
    let n = rows.len();
    if n == 0 {
        return Err("holds no rows".into());
    }
    if let Some(k) = rows.iter().position(|r| r.len() != n) {
        return Err(format!("is not square: it has {n} rows but row {} has {} entries", k + 1, rows[k].len()));
    }
    Ok((rows.concat(), n))
}

/// The numbers of one CSV line.
fn parse_row(t: &str, line: usize, row: usize) -> Result<Vec<f64>, String> {
    let entry = |(j, x): (usize, &str)| {
        let x = x.trim();
        x.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("at line {line} (row {row}), column {}: `{x}` is not a finite number", j + 1))
    };
    t.split(',').enumerate().map(entry).collect()
}

/// Check that the row-major n×n `a` is symmetric to 1e-10 of its largest |entry|.
pub fn check_symmetric(a: &[f64], n: usize) -> Result<(), String> {
    let tol = 1e-10 * a.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let bad =
        (0..n).flat_map(|i| (0..i).map(move |j| (i, j))).find(|&(i, j)| (a[i * n + j] - a[j * n + i]).abs() > tol);
    match bad {
        None => Ok(()),
        Some((i, j)) => Err(format!(
            "is not symmetric: entry ({}, {}) is {} but ({}, {}) is {} (tolerance 1e-10 of the largest |entry|)",
            i + 1,
            j + 1,
            a[i * n + j],
            j + 1,
            i + 1,
            a[j * n + i]
        )),
    }
}

/// A config error on `noise.covariance` naming `file`.
fn file_error(file: &Path, reason: impl std::fmt::Display) -> Error {
    Error::config("noise.covariance", format!("{} {reason}", file.display()))
}

/// Read, check and factor the covariance `file` of group `group` with `n` outputs.
fn load(ctx: &BuildContext, file: &Path, group: &str, n: usize) -> Result<Factor, Error> {
    let bytes = ctx.read(&ctx.resolve(file)).map_err(|e| file_error(file, format!("cannot be read: {e}")))?;
    let text = String::from_utf8(bytes).map_err(|_| file_error(file, "is not UTF-8 text"))?;
    let (a, dim) = parse_matrix(&text).map_err(|e| file_error(file, e))?;
    check_size(file, dim, group, n)?;
    check_symmetric(&a, dim).map_err(|e| file_error(file, e))?;
    Factor::new(&a, dim).map_err(|e| file_error(file, e))
}

/// The matrix of `file` (dim×dim) must match its group's `n` outputs.
fn check_size(file: &Path, dim: usize, group: &str, n: usize) -> Result<(), Error> {
    match dim == n {
        true => Ok(()),
        false => Err(file_error(file, format!("is {dim}×{dim} but group `{group}` has {n} outputs"))),
    }
}

/// Correlated Gaussian noise bound to a data set: each group's factored covariance and scale.
#[derive(Debug, Clone)]
pub struct CovarianceNoise {
    groups: GroupIndex,
    factors: Vec<Arc<Factor>>,
    scale: GroupParam,
}

impl CovarianceNoise {
    /// Bind `cfg` to the data set's channels; every file is read, checked and factored once.
    pub fn new(cfg: &GaussianCovariance, data: &Dataset, ctx: &BuildContext) -> Result<Self, Error> {
        let groups = GroupIndex::new(&cfg.groups, &data.channels)?;
        let files = cfg.covariance.per_group(&groups.names)?;
        let mut done: Vec<(PathBuf, Arc<Factor>)> = Vec::new();
        let mut factors = Vec::with_capacity(files.len());
        for ((file, name), m) in files.iter().zip(&groups.names).zip(&groups.members) {
            if let Some((_, f)) = done.iter().find(|(p, _)| p == file) {
                check_size(file, f.n, name, m.len())?;
                factors.push(f.clone());
                continue;
            }
            let f = Arc::new(load(ctx, file, name, m.len())?);
            done.push((file.clone(), f.clone()));
            factors.push(f);
        }
        let scale = match cfg.scaled {
            true => GroupParam::estimated("s", NoiseRole::Other { symbol: "s".into() }, &groups),
            false => GroupParam::known(vec![1.0; groups.names.len()]),
        };
        Ok(CovarianceNoise { groups, factors, scale })
    }

    /// The scale of every group, `None` if `noise` has the wrong length or one is not > 0.
    fn scales(&self, noise: &[f64]) -> Option<Vec<f64>> {
        let s = (noise.len() == self.scale.len()).then(|| self.scale.values(noise))?;
        s.iter().all(|s| *s > 0.0 && s.is_finite()).then_some(s)
    }

    /// The residuals d − g of group `k`, in data order.
    fn residuals(&self, k: usize, data: &[f64], pred: &[f64]) -> Vec<f64> {
        self.groups.members[k].iter().map(|&i| data[i] - pred[i]).collect()
    }
}

impl NoiseModel for CovarianceNoise {
    fn params(&self) -> &[NoiseParam] {
        self.scale.params()
    }

    /// Per group y = L⁻¹r/s (one triangular solve), ln p = −½(yᵀy + ln det Σ + n ln 2π).
    fn ln_likelihood(&self, data: &[f64], predictions: &[f64], noise: &[f64]) -> f64 {
        let Some(scale) = self.scales(noise) else { return f64::NEG_INFINITY };
        let mut total = 0.0;
        for (k, (f, s)) in self.factors.iter().zip(scale).enumerate() {
            let mut y = self.residuals(k, data, predictions);
            f.solve_lower(&mut y);
            let n = f.n as f64;
            total += dot(&y, &y) / (s * s) + f.ln_det + n * (2.0 * s.ln() + LN_2PI);
        }
        -0.5 * total
    }

    /// As for AR(1) noise: ΔlnL = εᵀPr − ½ εᵀPε with P = Σ⁻¹ = C⁻¹/s², ε ~ N(0, diag sd²);
    /// bound = sqrt(Σ sd_i²(Pr)_i² + ½ Σ_ij P_ij² sd_i² sd_j²) + ½ Σ sd_i² P_ii, O(n²).
    fn ln_likelihood_error(&self, data: &[f64], predictions: &[f64], sd: &[f64], noise: &[f64]) -> f64 {
        let Some(scale) = self.scales(noise) else { return 0.0 };
        let mut t = [0.0; 3];
        for (k, (f, s)) in self.factors.iter().zip(scale).enumerate() {
            let s2: Vec<f64> = self.groups.members[k].iter().map(|&i| sd[i] * sd[i]).collect();
            let g = f.error_terms(&self.residuals(k, data, predictions), &s2);
            let v = s * s;
            [v * v, v * v, v].iter().zip(g).zip(&mut t).for_each(|((d, g), t)| *t += g / d);
        }
        (t[0] + t[1]).sqrt() + t[2]
    }

    /// d = g + s·L z per group, z standard normal draws from `rng`, group by group.
    fn simulate(&self, predictions: &[f64], noise: &[f64], rng: &mut crate::Stream) -> Option<Vec<f64>> {
        use rand_distr::Distribution as _;
        let scale = self.scales(noise)?;
        let mut data = predictions.to_vec();
        for ((f, s), m) in self.factors.iter().zip(scale).zip(&self.groups.members) {
            let z: Vec<f64> = (0..f.n).map(|_| rand_distr::StandardNormal.sample(&mut *rng)).collect();
            m.iter().zip(f.mul_lower(&z)).for_each(|(&i, e)| data[i] += s * e);
        }
        data.iter().all(|d| d.is_finite()).then_some(data)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DatasetMeta;
    use crate::noise::testing::interleaved_with;
    use crate::noise::{Ar1, GroupValue};

    /// Write the n×n matrix f(i, j) as CSV (with a comment and a blank line) to `dir/name`.
    fn write(dir: &Path, name: &str, n: usize, f: impl Fn(usize, usize) -> f64) -> PathBuf {
        let rows: Vec<String> =
            (0..n).map(|i| (0..n).map(|j| format!("{:e}", f(i, j))).collect::<Vec<_>>().join(", ")).collect();
        let path = dir.join(name);
        std::fs::write(&path, format!("# covariance\n\n{}\n", rows.join("\n"))).unwrap();
        path
    }

    fn ar1_cov(sigma: f64, phi: f64) -> impl Fn(usize, usize) -> f64 {
        move |i, j| sigma * sigma * phi.powi(i.abs_diff(j) as i32)
    }

    fn build(cov: CovarianceFiles, groups: &str, scaled: bool, d: &Dataset) -> Result<Box<dyn NoiseModel>, Error> {
        GaussianCovariance { covariance: cov, groups: Groups::Named(groups.into()), scaled }
            .build(d, &BuildContext::new("."))
    }

    #[test]
    fn per_group_files_give_the_ar1_likelihood_and_bound() {
        let dir = tempfile::tempdir().unwrap();
        let (d, pred) = interleaved_with(15, 1, 0.02);
        let files = BTreeMap::from([
            ("a".to_string(), write(dir.path(), "a.csv", 30, ar1_cov(1.3, 0.8))),
            ("b".to_string(), write(dir.path(), "b.csv", 15, ar1_cov(0.7, -0.4))),
        ]);
        let cov = build(CovarianceFiles::PerGroup(files), "per_channel", false, &d).unwrap();
        assert!(cov.param_names().is_empty());
        let known = |b: f64, a: f64| Some(GroupValue::PerGroup(BTreeMap::from([("a".into(), a), ("b".into(), b)])));
        let cfg = Ar1 {
            groups: Groups::Named("per_channel".into()),
            sigma: known(0.7, 1.3),
            phi: known(-0.4, 0.8),
            relative: false,
        };
        let ar = cfg.build(&d, &BuildContext::new(".")).unwrap();
        let (x, y) = (cov.ln_likelihood(&d.values, &pred, &[]), ar.ln_likelihood(&d.values, &pred, &[]));
        assert!((x - y).abs() < 1e-9 * y.abs(), "{x} vs {y}");
        let sd: Vec<f64> = (0..d.len()).map(|i| 0.05 + 0.01 * (i % 4) as f64).collect();
        let (x, y) =
            (cov.ln_likelihood_error(&d.values, &pred, &sd, &[]), ar.ln_likelihood_error(&d.values, &pred, &sd, &[]));
        assert!((x - y).abs() < 1e-9 * y, "{x} vs {y}");
    }

    #[test]
    fn one_scaled_file_gives_the_ar1_likelihood_with_estimated_sigma() {
        let dir = tempfile::tempdir().unwrap();
        let (d, pred) = interleaved_with(10, 2, 0.02);
        let file = write(dir.path(), "c.csv", 30, ar1_cov(1.0, 0.6));
        let cov = build(CovarianceFiles::All(file), "all", true, &d).unwrap();
        assert_eq!(
            cov.params(),
            &[NoiseParam { name: "s".into(), group: None, role: NoiseRole::Other { symbol: "s".into() } }]
        );
        let ar = Ar1::default().build(&d, &BuildContext::new(".")).unwrap();
        let (x, y) = (cov.ln_likelihood(&d.values, &pred, &[1.7]), ar.ln_likelihood(&d.values, &pred, &[1.7, 0.6]));
        assert!((x - y).abs() < 1e-9 * y.abs(), "{x} vs {y}");
        let sd = vec![0.1; d.len()];
        let (x, y) = (
            cov.ln_likelihood_error(&d.values, &pred, &sd, &[1.7]),
            ar.ln_likelihood_error(&d.values, &pred, &sd, &[1.7, 0.6]),
        );
        assert!((x - y).abs() < 1e-9 * y, "{x} vs {y}");
        assert_eq!(cov.ln_likelihood(&d.values, &pred, &[0.0]), f64::NEG_INFINITY);
        assert_eq!(cov.ln_likelihood(&d.values, &pred, &[]), f64::NEG_INFINITY);
    }

    #[test]
    fn one_file_serves_every_group_of_its_size() {
        let dir = tempfile::tempdir().unwrap();
        let (d, _) = interleaved_with(5, 3, 0.02);
        let file = write(dir.path(), "c.csv", 5, ar1_cov(1.0, 0.5));
        let e = build(CovarianceFiles::All(file.clone()), "per_channel", true, &d).unwrap_err().to_string();
        assert!(e.contains("c.csv is 5×5 but group `a` has 10 outputs"), "{e}");
        let channels = (0..10).map(|i| if i % 2 == 0 { "x" } else { "y" }.to_string()).collect();
        let d = Dataset::new(vec![0.0; 10], channels, DatasetMeta::default()).unwrap();
        let cfg = GaussianCovariance {
            covariance: CovarianceFiles::All(file.clone()),
            groups: Groups::Named("per_channel".into()),
            scaled: true,
        };
        let ctx = BuildContext::new(".");
        assert_eq!(cfg.build(&d, &ctx).unwrap().param_names(), ["s_x", "s_y"]);
        assert_eq!(ctx.files_read().into_keys().collect::<Vec<_>>(), [file], "read once, through the context");
    }

    /// The message of building with `text` as the one covariance file of 3 outputs.
    fn bad(text: &str) -> String {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.csv");
        std::fs::write(&path, text).unwrap();
        let d = Dataset::new(vec![0.0; 3], vec!["x".into(); 3], DatasetMeta::default()).unwrap();
        let e = build(CovarianceFiles::All(path), "all", false, &d).unwrap_err().to_string();
        assert!(e.contains("noise.covariance") && e.contains("bad.csv"), "{e}");
        e
    }

    #[test]
    fn bad_files_say_what_is_wrong() {
        assert!(bad("1,0\n0,1\n").contains("is 2×2 but group `all` has 3 outputs"));
        let e = bad("1,0,0\n# note\n0,x,0\n0,0,1\n");
        assert!(e.contains("at line 3 (row 2), column 2: `x` is not a finite number"), "{e}");
        assert!(bad("1,0,0\n0,1,0\n0,0,inf\n").contains("(row 3), column 3: `inf` is not a finite number"));
        assert!(bad("1,0,0\n0,1\n0,0,1\n").contains("is not square: it has 3 rows but row 2 has 2 entries"));
        assert!(bad("# empty\n\n").contains("holds no rows"));
        let e = bad("2,0.5,0\n0.5,2,0\n0.1,0,2\n");
        assert!(e.contains("is not symmetric: entry (3, 1) is 0.1 but (1, 3) is 0"), "{e}");
        // The tolerance is 1e-10 · 2 = 2e-10: 3e-10 apart is not symmetric, 1e-10 apart is.
        assert!(bad("2,0.5,0\n0.5000000003,2,0\n0,0,2\n").contains("entry (2, 1) is 0.5000000003 but (1, 2) is 0.5"));
        let dir = tempfile::tempdir().unwrap();
        let near = write(dir.path(), "near.csv", 3, |i, j| {
            if (i, j) == (1, 0) { 0.5000000001 } else { [[2.0, 0.5, 0.0], [0.5, 2.0, 0.0], [0.0, 0.0, 2.0]][i][j] }
        });
        let d = Dataset::new(vec![0.0; 3], vec!["x".into(); 3], DatasetMeta::default()).unwrap();
        assert!(build(CovarianceFiles::All(near), "all", false, &d).is_ok());
        let e = bad("1,2,0\n2,1,0\n0,0,1\n");
        assert!(
            e.contains("is not positive definite: its smallest eigenvalue is -1.000e0 (the largest 3.000e0)"),
            "{e}"
        );
        let e = build(CovarianceFiles::All("/nonexistent/c.csv".into()), "all", false, &d).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/c.csv cannot be read"), "{e}");
    }

    #[test]
    fn per_group_table_must_name_the_groups() {
        let (d, _) = interleaved_with(2, 4, 0.02);
        let only_a = BTreeMap::from([("a".to_string(), PathBuf::from("a.csv"))]);
        let e = build(CovarianceFiles::PerGroup(only_a.clone()), "per_channel", false, &d).unwrap_err().to_string();
        assert!(e.contains("noise.covariance.b") && e.contains("missing"), "{e}");
        let e = build(CovarianceFiles::PerGroup(only_a), "all", false, &d).unwrap_err().to_string();
        assert!(e.contains("noise.covariance.a") && e.contains("no such noise group"), "{e}");
    }

    #[test]
    fn draws_reproduce_the_files_covariance() {
        // 20 000 draws of 3 correlated outputs: each sample covariance entry is within 4
        // standard errors of the file's, se_ij = sqrt((C_ii C_jj + C_ij²)/N).
        let dir = tempfile::tempdir().unwrap();
        let c = [[2.0, 0.8, -0.3], [0.8, 1.0, 0.2], [-0.3, 0.2, 0.5]];
        let file = write(dir.path(), "c.csv", 3, |i, j| c[i][j]);
        let d = Dataset::new(vec![0.0; 3], vec!["x".into(); 3], DatasetMeta::default()).unwrap();
        let noise = build(CovarianceFiles::All(file), "all", true, &d).unwrap();
        let (pred, draws) = ([1.0, -2.0, 3.0], 20_000);
        let mut rng = crate::rng::stream(5, 0, 0);
        let sims: Vec<Vec<f64>> = (0..draws).map(|_| noise.simulate(&pred, &[1.5], &mut rng).unwrap()).collect();
        for (i, j) in [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)] {
            let m: f64 = sims.iter().map(|x| (x[i] - pred[i]) * (x[j] - pred[j])).sum::<f64>() / draws as f64;
            let want = 2.25 * c[i][j];
            let se = 2.25 * ((c[i][i] * c[j][j] + c[i][j] * c[i][j]) / draws as f64).sqrt();
            assert!((m - want).abs() < 4.0 * se, "({i}, {j}): {m} vs {want}");
        }
        let again = noise.simulate(&pred, &[1.5], &mut crate::rng::stream(5, 0, 0)).unwrap();
        assert_eq!(again, sims[0]);
        assert!(noise.simulate(&pred, &[-1.0], &mut rng).is_none());
    }

    #[test]
    fn toml_spellings() {
        let text = "type = \"gaussian_covariance\"\ncovariance = \"cov.csv\"\nscaled = true\n";
        let cfg: Box<dyn NoiseConfig> = toml::from_str(text).unwrap();
        assert_eq!(cfg.groups(), &Groups::Named("all".into()));
        let text = "type = \"gaussian_covariance\"\ngroups = \"per_channel\"\ncovariance = { vx = \"cvx.csv\", vy = \"cvy.csv\" }\n";
        let cfg: Box<dyn NoiseConfig> = toml::from_str(text).unwrap();
        assert_eq!(cfg.groups(), &Groups::Named("per_channel".into()));
        assert!(toml::from_str::<Box<dyn NoiseConfig>>("type = \"gaussian_covariance\"\n").is_err());
        assert!(toml::from_str::<Box<dyn NoiseConfig>>("type = \"gaussian_covariance\"\ncovariance = 1\n").is_err());
    }
}
