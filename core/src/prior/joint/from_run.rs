//! `type = "from_run"`: a prior fitted to an earlier run's posterior samples (RUN/samples.csv),
//! one multivariate normal or a Gaussian mixture by EM. The fit is unbounded (over all of
//! R^d) and normalised as it is; it is not cut to the earlier prior's support, whose mass
//! under a correlated fit has no closed form.

use super::RunFit;
use super::block::Block;
use super::mvn::{Mixture, Mvn};
use crate::BuildContext;
use crate::math::log_sum_exp;
use rand::RngExt;
use std::path::Path;

/// EM: at most this many iterations,
const MAX_ITER: usize = 500;
/// stopping once the mean log-likelihood per sample changes by less than this;
const TOL: f64 = 1e-10;
/// each component's covariance plus this fraction of each coordinate's sample variance.
const RIDGE: f64 = 1e-6;
/// The fixed seed of the k-means++ initialisation.
const INIT_SEED: u64 = 0;

/// One fitted mixture component.
#[derive(Debug, Clone)]
struct Fitted {
    weight: f64,
    mean: Vec<f64>,
    cov: Vec<Vec<f64>>,
}

/// The parameters and block of a `from_run` table, or why it is refused.
pub(super) fn build(
    run: &Path,
    parameters: Option<&[String]>,
    fit: RunFit,
    components: Option<usize>,
    ctx: &BuildContext,
) -> Result<(Vec<String>, Block), String> {
    let k = match (fit, components) {
        (RunFit::Gaussian, Some(_)) => return Err("`components` applies only to fit = \"mixture\"".into()),
        (RunFit::Gaussian, None) => None,
        (RunFit::Mixture, c) => Some(c.unwrap_or(2)),
    };
    let (header, rows) = read_run(run, ctx)?;
    let (params, xs) = select(run, &header, &rows, parameters)?;
    let block = match k {
        None => Block::Normal(gaussian(run, &xs)?),
        Some(k) => Block::Mixture(mixture(run, &xs, k)?),
    };
    Ok((params, block))
}

/// The parameter names and the parameter values of RUN/samples.csv (read through `ctx`).
fn read_run(run: &Path, ctx: &BuildContext) -> Result<(Vec<String>, Vec<Vec<f64>>), String> {
    let dir = ctx.resolve(run);
    let file = dir.join("samples.csv");
    let bytes = ctx.read(&file).map_err(|e| {
        if dir.is_dir() {
            format!("run {} has no samples.csv ({}: {e})", run.display(), file.display())
        } else {
            format!("run directory {} not found ({})", run.display(), dir.display())
        }
    })?;
    parse_samples(&bytes).map_err(|e| format!("{}: {e}", file.display()))
}

/// A samples.csv: its parameter columns (those before `ln_likelihood,ln_prior`) and rows.
fn parse_samples(bytes: &[u8]) -> Result<(Vec<String>, Vec<Vec<f64>>), String> {
    let mut rdr = csv::Reader::from_reader(bytes);
    let header: Vec<String> = rdr.headers().map_err(|e| e.to_string())?.iter().map(str::to_string).collect();
    let n = header.len();
    if n < 3 || header[n - 2] != "ln_likelihood" || header[n - 1] != "ln_prior" {
        return Err("not a run's samples: the columns must be parameters, then `ln_likelihood,ln_prior`".into());
    }
    let mut rows = Vec::new();
    for (r, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| format!("row {}: {e}", r + 1))?;
        let vals: Vec<f64> = rec
            .iter()
            .take(n - 2)
            .map(str::parse)
            .collect::<Result<_, _>>()
            .map_err(|e| format!("row {}: {e}", r + 1))?;
        if let Some(j) = vals.iter().position(|v| !v.is_finite()) {
            return Err(format!("row {}: `{}` is not finite", r + 1, header[j]));
        }
        rows.push(vals);
    }
    Ok((header[..n - 2].to_vec(), rows))
}

/// The listed parameters (default: all of the run's) and their columns of `rows`.
fn select(
    run: &Path,
    header: &[String],
    rows: &[Vec<f64>],
    parameters: Option<&[String]>,
) -> Result<(Vec<String>, Vec<Vec<f64>>), String> {
    let wanted = parameters.map_or_else(|| header.to_vec(), <[String]>::to_vec);
    let missing = |p: &String| format!("run {} holds parameters {}; it has no `{p}`", run.display(), header.join(", "));
    let cols: Vec<usize> = wanted
        .iter()
        .map(|p| header.iter().position(|h| h == p).ok_or_else(|| missing(p)))
        .collect::<Result<_, _>>()?;
    let xs = rows.iter().map(|r| cols.iter().map(|&c| r[c]).collect()).collect();
    Ok((wanted, xs))
}

fn enough(run: &Path, n: usize, need: usize, what: &str) -> Result<(), String> {
    if n >= need { Ok(()) } else { Err(format!("run {} has {n} samples: {what} needs at least {need}", run.display())) }
}

/// The normal of the sample mean and (unbiased) covariance.
fn gaussian(run: &Path, xs: &[Vec<f64>]) -> Result<Mvn, String> {
    let d = xs.first().map_or(0, Vec::len);
    enough(run, xs.len(), d + 1, &format!("a Gaussian over {d} parameters"))?;
    let (mean, cov) = mean_cov(xs);
    Mvn::new(mean, &cov).map_err(|e| format!("fit to run {}: the sample {e}", run.display()))
}

fn mean_cov(xs: &[Vec<f64>]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let n = xs.len() as f64;
    let (_, mean, mut cov) = weighted(xs, &vec![1.0; xs.len()]);
    cov.iter_mut().flatten().for_each(|c| *c *= n / (n - 1.0));
    (mean, cov)
}

/// Σw, the w-weighted mean and the w-weighted covariance (divided by Σw).
fn weighted(xs: &[Vec<f64>], w: &[f64]) -> (f64, Vec<f64>, Vec<Vec<f64>>) {
    let d = xs[0].len();
    let s = w.iter().sum::<f64>().max(f64::MIN_POSITIVE);
    let mean: Vec<f64> = (0..d).map(|j| xs.iter().zip(w).map(|(x, w)| w * x[j]).sum::<f64>() / s).collect();
    let mut cov = vec![vec![0.0; d]; d];
    for (x, w) in xs.iter().zip(w) {
        for (i, row) in cov.iter_mut().enumerate() {
            row.iter_mut().enumerate().for_each(|(j, c)| *c += w * (x[i] - mean[i]) * (x[j] - mean[j]));
        }
    }
    cov.iter_mut().flatten().for_each(|c| *c /= s);
    (s, mean, cov)
}

/// A `k`-component Gaussian mixture fitted by EM.
fn mixture(run: &Path, xs: &[Vec<f64>], k: usize) -> Result<Mixture, String> {
    if k == 0 {
        return Err("`components` must be at least 1".into());
    }
    let d = xs.first().map_or(0, Vec::len);
    enough(run, xs.len(), k * (d + 1), &format!("a mixture of {k} normals over {d} parameters"))?;
    gaussian(run, xs)?;
    let fitted = fit_mixture(xs, k).map_err(|e| format!("mixture fit to run {}: {e}", run.display()))?;
    let comps = fitted.iter().map(|f| Mvn::new(f.mean.clone(), &f.cov)).collect::<Result<Vec<_>, _>>()?;
    Ok(Mixture::new(fitted.iter().map(|f| f.weight).collect(), comps))
}

/// EM from a k-means++ start (fixed stream), to convergence or [`MAX_ITER`] iterations.
fn fit_mixture(xs: &[Vec<f64>], k: usize) -> Result<Vec<Fitted>, String> {
    let (_, var) = mean_cov(xs);
    let ridge: Vec<f64> = (0..var.len()).map(|i| RIDGE * var[i][i]).collect();
    let sd: Vec<f64> = (0..var.len()).map(|i| var[i][i].sqrt()).collect();
    let mut fitted = m_step(xs, &init(xs, k, &sd)?, &ridge);
    let mut prev = f64::NEG_INFINITY;
    for _ in 0..MAX_ITER {
        let (ll, resp) = e_step(xs, &fitted)?;
        if (ll - prev).abs() <= TOL * xs.len() as f64 {
            break;
        }
        prev = ll;
        fitted = m_step(xs, &resp, &ridge);
    }
    Ok(fitted)
}

/// One-hot responsibilities: each sample to the nearest of `k` k-means++ centres
/// (distances in units of each coordinate's sd).
fn init(xs: &[Vec<f64>], k: usize, sd: &[f64]) -> Result<Vec<Vec<f64>>, String> {
    let d2 = |a: &[f64], b: &[f64]| a.iter().zip(b).zip(sd).map(|((x, y), s)| ((x - y) / s).powi(2)).sum::<f64>();
    let nearest = |x: &[f64], cs: &[&Vec<f64>]| {
        cs.iter().map(|c| d2(x, c)).enumerate().fold((0, f64::INFINITY), |m, (i, v)| if v < m.1 { (i, v) } else { m })
    };
    let mut rng = crate::rng::stream(INIT_SEED, 0, 0);
    let mut centres = vec![&xs[rng.random_range(0..xs.len())]];
    while centres.len() < k {
        let dist: Vec<f64> = xs.iter().map(|x| nearest(x, &centres).1).collect();
        let total: f64 = dist.iter().sum();
        if total.is_nan() || total <= 0.0 {
            return Err(format!("fewer distinct samples than the {k} components"));
        }
        let u = rng.random::<f64>() * total;
        let mut acc = 0.0;
        let i = dist.iter().position(|v| {
            acc += v;
            u < acc
        });
        centres.push(&xs[i.unwrap_or(xs.len() - 1)]);
    }
    Ok(xs.iter().map(|x| (0..k).map(|c| f64::from(u8::from(nearest(x, &centres).0 == c))).collect()).collect())
}

/// Weights, means and covariances (plus the ridge) from responsibilities.
fn m_step(xs: &[Vec<f64>], resp: &[Vec<f64>], ridge: &[f64]) -> Vec<Fitted> {
    let k = resp[0].len();
    (0..k)
        .map(|c| {
            let w: Vec<f64> = resp.iter().map(|r| r[c]).collect();
            let (s, mean, mut cov) = weighted(xs, &w);
            ridge.iter().enumerate().for_each(|(i, r)| cov[i][i] += r);
            Fitted { weight: s / xs.len() as f64, mean, cov }
        })
        .collect()
}

/// The log-likelihood of the mixture and the responsibilities of its components.
fn e_step(xs: &[Vec<f64>], fitted: &[Fitted]) -> Result<(f64, Vec<Vec<f64>>), String> {
    let comps = fitted.iter().map(|f| Mvn::new(f.mean.clone(), &f.cov)).collect::<Result<Vec<_>, _>>()?;
    let mut ll = 0.0;
    let mut resp = Vec::with_capacity(xs.len());
    for x in xs {
        let t: Vec<f64> = fitted.iter().zip(&comps).map(|(f, c)| f.weight.ln() + c.ln_pdf(x)).collect();
        let lse = log_sum_exp(&t);
        ll += lse;
        resp.push(t.iter().map(|v| (v - lse).exp()).collect());
    }
    Ok((ll, resp))
}

#[cfg(test)]
mod tests {
    use super::super::tests::{names, normal2, tables};
    use super::*;
    use crate::prior::build_prior;
    use crate::rng::stream;
    use rand_distr::{Distribution, StandardNormal};

    /// Draws of N(m, cov) in 2-D by the hand Cholesky factor of `cov`.
    fn draws2(n: usize, m: [f64; 2], cov: [[f64; 2]; 2], rng: &mut crate::Stream) -> Vec<[f64; 2]> {
        let l11 = cov[0][0].sqrt();
        let l21 = cov[0][1] / l11;
        let l22 = (cov[1][1] - l21 * l21).sqrt();
        (0..n)
            .map(|_| {
                let (z1, z2): (f64, f64) = (StandardNormal.sample(rng), StandardNormal.sample(rng));
                [m[0] + l11 * z1, m[1] + l21 * z1 + l22 * z2]
            })
            .collect()
    }

    /// A run directory `base/runs/first` whose samples.csv holds (a, b) = `xs` and a third
    /// column c (ignored unless asked for).
    fn write_run(base: &Path, xs: &[[f64; 2]]) {
        let dir = base.join("runs/first");
        std::fs::create_dir_all(&dir).unwrap();
        let mut s = "a,b,c,ln_likelihood,ln_prior\n".to_string();
        for (i, x) in xs.iter().enumerate() {
            s += &format!("{},{},{},-1.5,0\n", x[0], x[1], i % 7);
        }
        std::fs::write(dir.join("samples.csv"), s).unwrap();
    }

    fn from_run(extra: &str) -> String {
        format!("[prior.fit]\ntype = \"from_run\"\nrun = \"runs/first\"\nparameters = [\"a\", \"b\"]\n{extra}")
    }

    const M: [f64; 2] = [2.0, -1.0];
    const C: [[f64; 2]; 2] = [[0.5, -0.3], [-0.3, 0.8]];

    /// The Gaussian fit: mean within 4 se (sqrt(C_ii / n)), covariance entries within 4 se
    /// (sqrt((C_ii C_jj + C_ij²) / n)) of the generating ones; the prior is that normal, and
    /// samples.csv was read through the context (so it is fingerprinted).
    #[test]
    fn gaussian_fit_recovers_mean_and_covariance() {
        let dir = tempfile::tempdir().unwrap();
        let n = 20_000;
        write_run(dir.path(), &draws2(n, M, C, &mut stream(1, 0, 0)));
        let ctx = BuildContext::new(dir.path());
        let (header, rows) = read_run(Path::new("runs/first"), &ctx).unwrap();
        assert_eq!(header, names(&["a", "b", "c"]));
        let (params, xs) = select(Path::new("runs/first"), &header, &rows, Some(&names(&["a", "b"]))).unwrap();
        assert_eq!(params, names(&["a", "b"]));
        let (mean, cov) = mean_cov(&xs);
        let nf = n as f64;
        for i in 0..2 {
            assert!((mean[i] - M[i]).abs() < 4.0 * (C[i][i] / nf).sqrt(), "mean {i}: {}", mean[i]);
            for j in 0..2 {
                let se = ((C[i][i] * C[j][j] + C[i][j] * C[i][j]) / nf).sqrt();
                assert!((cov[i][j] - C[i][j]).abs() < 4.0 * se, "cov {i}{j}: {}", cov[i][j]);
            }
        }
        let prior = build_prior(&tables(&from_run("")), &names(&["b", "a"]), &ctx).unwrap();
        let fitted = [[cov[0][0], cov[0][1]], [cov[1][0], cov[1][1]]];
        for x in [[2.0, -1.0], [1.0, 0.5]] {
            let want = normal2(x, [mean[0], mean[1]], fitted);
            assert!((prior.ln_pdf(&[x[1], x[0]]) - want).abs() < 1e-10, "{x:?}");
        }
        assert!(ctx.files_read().contains_key(&dir.path().join("runs/first/samples.csv")));
    }

    const WEIGHTS: [f64; 2] = [0.3, 0.7];
    const MEANS: [[f64; 2]; 2] = [[-4.0, 0.0], [3.0, 2.0]];
    const COVS: [[[f64; 2]; 2]; 2] = [[[1.0, 0.0], [0.0, 0.25]], [[1.0, 0.3], [0.3, 0.5]]];

    fn two_clusters(n: usize) -> Vec<[f64; 2]> {
        let mut rng = stream(2, 0, 0);
        let n0 = (WEIGHTS[0] * n as f64) as usize;
        let mut xs = draws2(n0, MEANS[0], COVS[0], &mut rng);
        xs.extend(draws2(n - n0, MEANS[1], COVS[1], &mut rng));
        xs
    }

    /// The mixture fit of a two-cluster sample: both weights within 4 se (sqrt(w(1 − w)/n)),
    /// both means within 4 se (sqrt(C_ii / (n w))); the built prior is that mixture and
    /// integrates to one.
    #[test]
    fn mixture_fit_recovers_both_clusters() {
        let n = 4000;
        let xs: Vec<Vec<f64>> = two_clusters(n).iter().map(|x| x.to_vec()).collect();
        let mut fit = fit_mixture(&xs, 2).unwrap();
        fit.sort_by(|p, q| p.mean[0].total_cmp(&q.mean[0]));
        for (k, f) in fit.iter().enumerate() {
            let (w, nw) = (WEIGHTS[k], WEIGHTS[k] * n as f64);
            assert!((f.weight - w).abs() < 4.0 * (w * (1.0 - w) / n as f64).sqrt(), "weight {k}: {}", f.weight);
            for i in 0..2 {
                let se = (COVS[k][i][i] / nw).sqrt();
                assert!((f.mean[i] - MEANS[k][i]).abs() < 4.0 * se, "mean {k}{i}: {}", f.mean[i]);
            }
        }
        let dir = tempfile::tempdir().unwrap();
        write_run(dir.path(), &two_clusters(n));
        let ctx = BuildContext::new(dir.path());
        let prior = build_prior(&tables(&from_run("fit = \"mixture\"\ncomponents = 2")), &names(&["a", "b"]), &ctx);
        let prior = prior.unwrap();
        let cov = |f: &Fitted| [[f.cov[0][0], f.cov[0][1]], [f.cov[1][0], f.cov[1][1]]];
        let x = [-1.0, 1.0];
        let want = fit.iter().map(|f| f.weight * normal2(x, [f.mean[0], f.mean[1]], cov(f)).exp()).sum::<f64>();
        assert!((prior.ln_pdf(&x) - want.ln()).abs() < 1e-10, "{} vs {}", prior.ln_pdf(&x), want.ln());
        let (h, mut total) = (0.05, 0.0);
        for i in 0..400 {
            for j in 0..300 {
                total += prior.ln_pdf(&[-10.0 + (i as f64 + 0.5) * h, -6.0 + (j as f64 + 0.5) * h]).exp() * h * h;
            }
        }
        assert!((total - 1.0).abs() < 1e-4, "{total}");
    }

    /// The same samples, the same mixture: no hidden randomness in the fit.
    #[test]
    fn mixture_fit_is_deterministic() {
        let xs: Vec<Vec<f64>> = two_clusters(1000).iter().map(|x| x.to_vec()).collect();
        let (a, b) = (fit_mixture(&xs, 3).unwrap(), fit_mixture(&xs, 3).unwrap());
        assert!(a.iter().zip(&b).all(|(p, q)| p.weight == q.weight && p.mean == q.mean && p.cov == q.cov));
    }

    #[test]
    fn bad_runs_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let ctx = BuildContext::new(dir.path());
        let refusal =
            |text: &str, params: &[&str]| build_prior(&tables(text), &names(params), &ctx).unwrap_err().to_string();
        let e = refusal(&from_run(""), &["a", "b"]);
        assert!(e.starts_with("`prior.fit`: run directory runs/first not found"), "{e}");
        std::fs::create_dir_all(dir.path().join("runs/first")).unwrap();
        let e = refusal(&from_run(""), &["a", "b"]);
        assert!(e.starts_with("`prior.fit`: run runs/first has no samples.csv"), "{e}");
        write_run(dir.path(), &draws2(2, M, C, &mut stream(3, 0, 0)));
        let e = refusal(&from_run("").replace("\"b\"]", "\"d\"]"), &["a", "d"]);
        assert!(e.contains("`prior.fit`: run runs/first holds parameters a, b, c; it has no `d`"), "{e}");
        let e = refusal(&from_run(""), &["a", "b"]);
        assert!(e.contains("run runs/first has 2 samples: a Gaussian over 2 parameters needs at least 3"), "{e}");
        write_run(dir.path(), &draws2(5, M, C, &mut stream(3, 0, 0)));
        let e = refusal(&from_run("fit = \"mixture\""), &["a", "b"]);
        assert!(e.contains("has 5 samples: a mixture of 2 normals over 2 parameters needs at least 6"), "{e}");
        let e = refusal(&from_run("components = 3"), &["a", "b"]);
        assert!(e.contains("`components` applies only to fit = \"mixture\""), "{e}");
        // Default parameters: all of the run's, c included, which this problem lacks.
        let e = refusal("[prior.fit]\ntype = \"from_run\"\nrun = \"runs/first\"\n", &["a", "b"]);
        assert!(e.contains("`c` is not a parameter of the problem"), "{e}");
        assert!(e.contains("run runs/first holds parameters a, b, c (all taken"), "{e}");
        std::fs::write(dir.path().join("runs/first/samples.csv"), "a,b\n1,2\n").unwrap();
        let e = refusal(&from_run(""), &["a", "b"]);
        assert!(e.contains("the columns must be parameters, then `ln_likelihood,ln_prior`"), "{e}");
    }

    /// A sample with no spread in one parameter is refused with the covariance's eigenvalue.
    #[test]
    fn degenerate_samples_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let xs: Vec<[f64; 2]> = (0..50).map(|i| [i as f64, 1.0]).collect();
        write_run(dir.path(), &xs);
        let ctx = BuildContext::new(dir.path());
        let e = build_prior(&tables(&from_run("")), &names(&["a", "b"]), &ctx).unwrap_err().to_string();
        assert!(
            e.contains(
                "fit to run runs/first: the sample covariance is not positive definite: its smallest eigenvalue is 0"
            ),
            "{e}"
        );
    }
}
