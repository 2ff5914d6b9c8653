//! Priors: the `Prior` trait and a product of independent one-dimensional families.

use crate::Error;
use crate::rng::Stream;
use rand::RngExt;
use rand_distr::Distribution;
use serde::{Deserialize, Serialize};
use statrs::distribution::{Continuous, ContinuousCDF};
use std::collections::BTreeMap;

/// A prior density over named parameters.
pub trait Prior: Send + Sync + std::fmt::Debug {
    /// Parameter names, in vector order.
    fn names(&self) -> &[String];
    /// Number of parameters.
    fn dim(&self) -> usize {
        self.names().len()
    }
    /// Log-density (normalised); −∞ outside the support.
    fn ln_pdf(&self, x: &[f64]) -> f64;
    /// One draw.
    fn sample(&self, rng: &mut Stream) -> Vec<f64>;
    /// Whether `x` lies in the support (proposals outside it are rejected).
    fn in_support(&self, x: &[f64]) -> bool;
}

/// A one-dimensional prior family, as written in a `[prior.NAME]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Univariate {
    /// Uniform on [low, high].
    Uniform { low: f64, high: f64 },
    /// Normal with mean and standard deviation.
    Normal { mean: f64, sd: f64 },
    /// Log-normal: ln x ~ Normal(mu, sigma).
    LogNormal { mu: f64, sigma: f64 },
    /// Normal(mean, sd) restricted to [low, high].
    TruncatedNormal { mean: f64, sd: f64, low: f64, high: f64 },
    /// Gamma with shape k and rate λ (mean k/λ).
    Gamma { shape: f64, rate: f64 },
    /// Beta(a, b) on [0, 1].
    Beta { a: f64, b: f64 },
}

fn positive(field: &str, name: &str, v: f64) -> Result<(), Error> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::config(format!("prior.{name}.{field}"), format!("must be finite and > 0, got {v}")))
    }
}

fn finite(field: &str, name: &str, v: f64) -> Result<(), Error> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Error::config(format!("prior.{name}.{field}"), format!("must be finite, got {v}")))
    }
}

impl Univariate {
    /// Check the family's parameters; `name` is the parameter, for the message.
    pub fn validate(&self, name: &str) -> Result<(), Error> {
        match *self {
            Univariate::Uniform { low, high } => {
                finite("low", name, low)?;
                finite("high", name, high)?;
                if low >= high {
                    return Err(Error::config(
                        format!("prior.{name}"),
                        format!("empty support: low = {low} is not below high = {high}"),
                    ));
                }
                if !(high - low).is_finite() {
                    return Err(Error::config(
                        format!("prior.{name}"),
                        format!("the width high − low = {} overflows a 64-bit float", high - low),
                    ));
                }
            }
            Univariate::Normal { mean, sd } => {
                finite("mean", name, mean)?;
                positive("sd", name, sd)?;
                if !(mean.abs() + 10.0 * sd).is_finite() {
                    return Err(Error::config(
                        format!("prior.{name}"),
                        format!("mean = {mean}, sd = {sd}: draws would overflow a 64-bit float"),
                    ));
                }
            }
            Univariate::LogNormal { mu, sigma } => {
                finite("mu", name, mu)?;
                positive("sigma", name, sigma)?;
                // Draws are exp(mu + sigma z): they must neither overflow nor underflow to 0.
                let (hi, lo) = ((mu + 10.0 * sigma).exp(), (mu - 10.0 * sigma).exp());
                if !(hi.is_finite() && lo > 0.0) {
                    return Err(Error::config(
                        format!("prior.{name}"),
                        format!(
                            "mu = {mu}, sigma = {sigma}: draws exp(mu ± 10 sigma) leave the range of a 64-bit float \
                             (need |mu| + 10 sigma below about 708)"
                        ),
                    ));
                }
            }
            Univariate::TruncatedNormal { mean, sd, low, high } => {
                finite("mean", name, mean)?;
                positive("sd", name, sd)?;
                if low.is_nan() || high.is_nan() || low >= high {
                    return Err(Error::config(
                        format!("prior.{name}"),
                        format!("empty support: low = {low} is not below high = {high}"),
                    ));
                }
                let t = TruncNormal::new(mean, sd, low, high);
                if !(t.ln_mass > 1e-300f64.ln()) {
                    return Err(Error::config(
                        format!("prior.{name}"),
                        "the truncation interval holds no probability mass".to_string(),
                    ));
                }
            }
            Univariate::Gamma { shape, rate } => {
                positive("shape", name, shape)?;
                positive("rate", name, rate)?;
            }
            Univariate::Beta { a, b } => {
                positive("a", name, a)?;
                positive("b", name, b)?;
            }
        }
        Ok(())
    }

    /// Whether `x` is in the support.
    pub fn in_support(&self, x: f64) -> bool {
        if !x.is_finite() {
            return false;
        }
        match *self {
            Univariate::Uniform { low, high } | Univariate::TruncatedNormal { low, high, .. } => {
                (low..=high).contains(&x)
            }
            Univariate::Normal { .. } => true,
            Univariate::LogNormal { .. } | Univariate::Gamma { .. } => x > 0.0,
            Univariate::Beta { .. } => (0.0..=1.0).contains(&x),
        }
    }

    /// Log-density, −∞ outside the support. Assumes validated parameters.
    pub fn ln_pdf(&self, x: f64) -> f64 {
        if !self.in_support(x) {
            return f64::NEG_INFINITY;
        }
        match *self {
            Univariate::Uniform { low, high } => -(high - low).ln(),
            Univariate::Normal { mean, sd } => normal_ln_pdf(x, mean, sd),
            Univariate::LogNormal { mu, sigma } => normal_ln_pdf(x.ln(), mu, sigma) - x.ln(),
            Univariate::TruncatedNormal { mean, sd, low, high } => {
                normal_ln_pdf(x, mean, sd) - TruncNormal::new(mean, sd, low, high).ln_mass
            }
            Univariate::Gamma { shape, rate } => {
                statrs::distribution::Gamma::new(shape, rate).map(|g| g.ln_pdf(x)).unwrap_or(f64::NEG_INFINITY)
            }
            Univariate::Beta { a, b } => {
                statrs::distribution::Beta::new(a, b).map(|d| d.ln_pdf(x)).unwrap_or(f64::NEG_INFINITY)
            }
        }
    }

    /// One draw. Assumes validated parameters.
    pub fn sample(&self, rng: &mut Stream) -> f64 {
        match *self {
            Univariate::Uniform { low, high } => low + (high - low) * rng.random::<f64>(),
            Univariate::Normal { mean, sd } => {
                let z: f64 = rand_distr::StandardNormal.sample(rng);
                mean + sd * z
            }
            Univariate::LogNormal { mu, sigma } => {
                let z: f64 = rand_distr::StandardNormal.sample(rng);
                (mu + sigma * z).exp()
            }
            Univariate::TruncatedNormal { mean, sd, low, high } => TruncNormal::new(mean, sd, low, high).sample(rng),
            Univariate::Gamma { shape, rate } => {
                rand_distr::Gamma::new(shape, 1.0 / rate).map(|g| g.sample(rng)).unwrap_or(f64::NAN)
            }
            Univariate::Beta { a, b } => rand_distr::Beta::new(a, b).map(|d| d.sample(rng)).unwrap_or(f64::NAN),
        }
    }

    /// Mean and variance of the family (used by tests and for scaling).
    pub fn mean_var(&self) -> (f64, f64) {
        match *self {
            Univariate::Uniform { low, high } => (0.5 * (low + high), (high - low).powi(2) / 12.0),
            Univariate::Normal { mean, sd } => (mean, sd * sd),
            Univariate::LogNormal { mu, sigma } => {
                let s2 = sigma * sigma;
                ((mu + 0.5 * s2).exp(), (s2.exp() - 1.0) * (2.0 * mu + s2).exp())
            }
            Univariate::TruncatedNormal { mean, sd, low, high } => {
                let t = TruncNormal::new(mean, sd, low, high);
                let (a, b) = ((low - mean) / sd, (high - mean) / sd);
                let (pa, pb) = (std_pdf(a), std_pdf(b));
                let ta = if a.is_finite() { a * pa } else { 0.0 };
                let tb = if b.is_finite() { b * pb } else { 0.0 };
                let m = mean + sd * (pa - pb) / t.ln_mass.exp();
                let v = sd * sd * (1.0 + (ta - tb) / t.ln_mass.exp() - ((pa - pb) / t.ln_mass.exp()).powi(2));
                (m, v)
            }
            Univariate::Gamma { shape, rate } => (shape / rate, shape / (rate * rate)),
            Univariate::Beta { a, b } => (a / (a + b), a * b / ((a + b).powi(2) * (a + b + 1.0))),
        }
    }
}

fn std_pdf(z: f64) -> f64 {
    if z.is_finite() { (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt() } else { 0.0 }
}

fn normal_ln_pdf(x: f64, mean: f64, sd: f64) -> f64 {
    let z = (x - mean) / sd;
    -0.5 * z * z - sd.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln()
}

/// A truncated normal whose mass is computed without cancellation; sampled by inverting the
/// CDF on the smaller-tail side, or by rejection from a uniform on narrow intervals.
struct TruncNormal {
    mean: f64,
    sd: f64,
    /// Standardised bounds, mirrored when `flip`.
    a: f64,
    b: f64,
    lo_cdf: f64,
    flip: bool,
    /// Φ(b) − Φ(a) as the inverse-CDF sampler uses it.
    mass: f64,
    /// ln of the truncated mass, computed stably.
    ln_mass: f64,
    /// The interval is so narrow that the density is nearly flat on it.
    narrow: bool,
}

impl TruncNormal {
    fn new(mean: f64, sd: f64, low: f64, high: f64) -> Self {
        use statrs::function::erf::erf;
        let n = statrs::distribution::Normal::standard();
        let (a, b) = ((low - mean) / sd, (high - mean) / sd);
        // Work in the lower tail for accuracy: if the interval is in the upper tail, mirror it.
        let flip = a > 0.0;
        let (a, b) = if flip { (-b, -a) } else { (a, b) };
        let (lo_cdf, hi_cdf) = (n.cdf(a), n.cdf(b));
        let w = b - a;
        let narrow = w.is_finite() && w * a.abs().max(b.abs()).max(1.0) < 1e-3;
        let ln_mass = if narrow {
            // ∫φ over [a, b] = w φ(m) (1 + (m² − 1) w²/24 + O(w⁴)), m the midpoint.
            let m = 0.5 * (a + b);
            w.ln() - 0.5 * m * m - 0.5 * (2.0 * std::f64::consts::PI).ln() + ((m * m - 1.0) * w * w / 24.0).ln_1p()
        } else if b > 0.0 {
            // Straddling 0: erf is odd and accurate near 0, so the difference is a sum.
            (0.5 * (erf(b / std::f64::consts::SQRT_2) - erf(a / std::f64::consts::SQRT_2))).ln()
        } else {
            (hi_cdf - lo_cdf).ln()
        };
        TruncNormal { mean, sd, a, b, lo_cdf, flip, mass: hi_cdf - lo_cdf, ln_mass, narrow }
    }

    fn sample(&self, rng: &mut Stream) -> f64 {
        let z = if self.narrow {
            // Uniform proposals on [a, b], accepted with φ(z)/max φ (at least e^{-0.001}).
            let peak = if self.a > 0.0 {
                self.a
            } else if self.b < 0.0 {
                self.b
            } else {
                0.0
            };
            let mut z = self.a;
            for _ in 0..1000 {
                z = self.a + (self.b - self.a) * rng.random::<f64>();
                if rng.random::<f64>().ln() <= -0.5 * (z * z - peak * peak) {
                    break;
                }
            }
            z
        } else {
            let n = statrs::distribution::Normal::standard();
            let u: f64 = rng.random();
            n.inverse_cdf(self.lo_cdf + u * self.mass)
        };
        let z = if self.flip { -z } else { z };
        self.mean + self.sd * z
    }
}

/// A product of independent one-dimensional priors, one per named parameter.
#[derive(Debug, Clone)]
pub struct ProductPrior {
    names: Vec<String>,
    factors: Vec<Univariate>,
}

impl ProductPrior {
    /// Build from (name, family) pairs; rejects duplicates and invalid families.
    pub fn new(factors: Vec<(String, Univariate)>) -> Result<Self, Error> {
        let mut names = Vec::with_capacity(factors.len());
        let mut fs = Vec::with_capacity(factors.len());
        for (name, f) in factors {
            if names.contains(&name) {
                return Err(Error::config(format!("prior.{name}"), "parameter named twice"));
            }
            f.validate(&name)?;
            names.push(name);
            fs.push(f);
        }
        Ok(ProductPrior { names, factors: fs })
    }

    /// Build from the `[prior.*]` tables of a configuration, ordered as `param_names`:
    /// every parameter needs a prior and every prior a parameter.
    pub fn from_tables(tables: &BTreeMap<String, Univariate>, param_names: &[String]) -> Result<Self, Error> {
        for name in tables.keys() {
            if !param_names.contains(name) {
                return Err(Error::config(
                    format!("prior.{name}"),
                    format!("no parameter of this name; the parameters are: {}", param_names.join(", ")),
                ));
            }
        }
        let mut factors = Vec::with_capacity(param_names.len());
        for name in param_names {
            let f = tables.get(name).ok_or_else(|| {
                Error::config(format!("prior.{name}"), "missing: every parameter needs a prior".to_string())
            })?;
            factors.push((name.clone(), f.clone()));
        }
        Self::new(factors)
    }

    /// The one-dimensional factors, in parameter order.
    pub fn factors(&self) -> &[Univariate] {
        &self.factors
    }
}

impl Prior for ProductPrior {
    fn names(&self) -> &[String] {
        &self.names
    }
    fn ln_pdf(&self, x: &[f64]) -> f64 {
        self.factors.iter().zip(x).map(|(f, &v)| f.ln_pdf(v)).sum()
    }
    fn sample(&self, rng: &mut Stream) -> Vec<f64> {
        self.factors.iter().map(|f| f.sample(rng)).collect()
    }
    fn in_support(&self, x: &[f64]) -> bool {
        x.len() == self.factors.len() && self.factors.iter().zip(x).all(|(f, &v)| f.in_support(v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream;

    fn all_families() -> Vec<Univariate> {
        vec![
            Univariate::Uniform { low: -1.0, high: 3.0 },
            Univariate::Normal { mean: 1.0, sd: 2.0 },
            Univariate::LogNormal { mu: 0.2, sigma: 0.5 },
            Univariate::TruncatedNormal { mean: 0.0, sd: 1.0, low: 0.5, high: 2.0 },
            Univariate::TruncatedNormal { mean: 0.0, sd: 1.0, low: -1.0, high: f64::INFINITY },
            Univariate::Gamma { shape: 2.5, rate: 1.5 },
            Univariate::Beta { a: 2.0, b: 5.0 },
        ]
    }

    /// A truncation interval tiny against sd is the uniform prior on it (it was not: the
    /// mass was a difference of two CDF values near 0.5).
    #[test]
    fn very_wide_truncated_normal_is_uniform() {
        for (mean, sd, low, high) in [(0.0, 1e16, -1.0, 1.0), (5.0, 1e12, 1.0, 2.0), (0.0, 1e10, 30.0, 31.0)] {
            let t = Univariate::TruncatedNormal { mean, sd, low, high };
            t.validate("x").unwrap();
            let u = -(high - low).ln();
            for x in [low, 0.5 * (low + high), high] {
                assert!((t.ln_pdf(x) - u).abs() < 1e-9, "{mean} {sd} [{low}, {high}] at {x}: {} vs {u}", t.ln_pdf(x));
            }
            let mut rng = stream(5, 0, 0);
            let n = 20000;
            let xs: Vec<f64> = (0..n).map(|_| t.sample(&mut rng)).collect();
            assert!(xs.iter().all(|x| (low..=high).contains(x)));
            let m = xs.iter().sum::<f64>() / n as f64;
            let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n as f64;
            let (m0, v0) = (0.5 * (low + high), (high - low).powi(2) / 12.0);
            assert!((m - m0).abs() < 5.0 * (v0 / n as f64).sqrt(), "mean {m} vs {m0}");
            assert!((v / v0 - 1.0).abs() < 0.05, "variance {v} vs {v0}");
        }
    }

    #[test]
    fn draws_that_overflow_are_refused() {
        let cases = [
            Univariate::LogNormal { mu: 1000.0, sigma: 1.0 },
            Univariate::LogNormal { mu: -1000.0, sigma: 1.0 },
            Univariate::Normal { mean: 1e308, sd: 1e308 },
            Univariate::Uniform { low: -1e308, high: 1e308 },
        ];
        for c in cases {
            let e = c.validate("x").unwrap_err().to_string();
            assert!(e.contains("prior.x") && e.contains("64-bit float"), "{c:?}: {e}");
        }
    }

    /// Sample moments within 5 Monte Carlo standard errors (n = 40000, fixed seed) of the exact ones.
    #[test]
    fn sample_moments_match_family_moments() {
        for (k, f) in all_families().into_iter().enumerate() {
            f.validate("x").unwrap();
            let mut rng = stream(11, k as u64, 0);
            let n = 40_000;
            let xs: Vec<f64> = (0..n).map(|_| f.sample(&mut rng)).collect();
            assert!(xs.iter().all(|&x| f.in_support(x)), "{f:?}");
            let m = xs.iter().sum::<f64>() / n as f64;
            let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n as f64 - 1.0);
            let (em, ev) = f.mean_var();
            assert!((m - em).abs() < 5.0 * (ev / n as f64).sqrt(), "{f:?}: mean {m} vs {em}");
            assert!((v - ev).abs() < 0.05 * ev, "{f:?}: var {v} vs {ev}");
        }
    }

    /// The log-density integrates to one (trapezoid rule on a fine grid over the bulk).
    #[test]
    fn densities_are_normalised() {
        for f in all_families() {
            let (m, v) = f.mean_var();
            let (lo, hi) = (m - 12.0 * v.sqrt(), m + 12.0 * v.sqrt());
            let n = 400_000;
            let h = (hi - lo) / n as f64;
            let total: f64 = (0..=n).map(|i| f.ln_pdf(lo + i as f64 * h).exp() * h).sum();
            assert!((total - 1.0).abs() < 2e-3, "{f:?}: {total}");
        }
    }

    #[test]
    fn empty_support_and_duplicates_are_rejected() {
        let e = Univariate::Uniform { low: 2.0, high: 1.0 }.validate("alpha").unwrap_err();
        assert!(e.to_string().contains("prior.alpha") && e.to_string().contains("empty support"), "{e}");
        let u = Univariate::Uniform { low: 0.0, high: 1.0 };
        let e = ProductPrior::new(vec![("a".into(), u.clone()), ("a".into(), u)]).unwrap_err();
        assert!(e.to_string().contains("named twice"));
        assert!(Univariate::Normal { mean: 0.0, sd: -1.0 }.validate("x").is_err());
    }
}
