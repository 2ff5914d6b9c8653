//! Priors: the `Prior` trait and a product of independent one-dimensional families.

use crate::Error;
use crate::rng::Stream;
use rand::RngExt;
use rand_distr::Distribution;
use serde::{Deserialize, Serialize};
use statrs::distribution::{Continuous, ContinuousCDF};
use std::collections::BTreeMap;

mod joint;

pub use joint::{BlockPrior, JointPrior, PriorTable, RunFit, build_prior};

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
    /// For messages: the first coordinate of `x` that is not finite or whose own factor
    /// gives no finite density, where the prior can tell (default: a non-finite one only).
    fn offending(&self, x: &[f64]) -> Option<usize> {
        x.iter().position(|v| !v.is_finite())
    }
}

/// A shared prior is a prior (SBC uses one for every replicate).
impl<T: Prior + ?Sized> Prior for std::sync::Arc<T> {
    fn names(&self) -> &[String] {
        (**self).names()
    }
    fn ln_pdf(&self, x: &[f64]) -> f64 {
        (**self).ln_pdf(x)
    }
    fn sample(&self, rng: &mut Stream) -> Vec<f64> {
        (**self).sample(rng)
    }
    fn in_support(&self, x: &[f64]) -> bool {
        (**self).in_support(x)
    }
    fn offending(&self, x: &[f64]) -> Option<usize> {
        (**self).offending(x)
    }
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
                // Masses far below 1e-300 are fine in log space (N(0, 1) on [40, 41]);
                // refused only where even the log-density leaves a 64-bit float.
                let t = TruncNormal::new(mean, sd, low, high);
                if !(t.ln_mass_rel.is_finite() && t.c.is_finite()) {
                    return Err(Error::config(
                        format!("prior.{name}"),
                        format!(
                            "the truncation interval [{low}, {high}] lies too far in the tail of Normal({mean}, {sd}) \
                             for its probability mass to be represented, even as a logarithm"
                        ),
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
            Univariate::TruncatedNormal { mean, sd, low, high } => TruncNormal::new(mean, sd, low, high).ln_pdf(x),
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
            Univariate::TruncatedNormal { mean, sd, low, high } => TruncNormal::new(mean, sd, low, high).mean_var(),
            Univariate::Gamma { shape, rate } => (shape / rate, shape / (rate * rate)),
            Univariate::Beta { a, b } => (a / (a + b), a * b / ((a + b).powi(2) * (a + b + 1.0))),
        }
    }
}

fn normal_ln_pdf(x: f64, mean: f64, sd: f64) -> f64 {
    let z = (x - mean) / sd;
    -0.5 * z * z - sd.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln()
}

const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;

/// ln R(u) for u ≥ 0, R the Mills ratio Q(u)/φ(u) (Q the upper tail probability):
/// R(u) = √(π/2)·erfcx(u/√2), finite far beyond where Q(u) underflows.
fn ln_mills(u: f64) -> f64 {
    ((std::f64::consts::PI / 2.0).sqrt() * puruspe::erfcx(u / std::f64::consts::SQRT_2)).ln()
}

/// How a [`TruncNormal`]'s normaliser is computed and how it is sampled.
enum Method {
    /// Differences of Φ, and the inverse CDF (or rejection when `narrow`): every interval
    /// holding more than 1e-300 of the normal's mass. Kept as it was, so that the priors
    /// accepted before give the same bits.
    Cdf { a: f64, b: f64, lo_cdf: f64, mass: f64, flip: bool, narrow: bool },
    /// An interval so narrow against sd that the density is nearly flat on it (sd = 1e300
    /// on [−1, 1]): midpoint rule, uniform proposals accepted by the density.
    Flat,
    /// An interval in a far tail (N(0, 1) on [40, 41]): tail probabilities as Mills ratios
    /// from the bound nearest the mean, at `s` sd from it, over a width of `w` sd.
    Tail { s: f64, w: f64, ln_one_minus_r: f64 },
}

/// A truncated normal whose mass is computed without cancellation or underflow. Densities
/// are taken relative to the peak (the point of [low, high] nearest the mean), so that
/// intervals far in a tail, whose mass underflows a 64-bit float, keep accurate log-densities.
struct TruncNormal {
    mean: f64,
    sd: f64,
    low: f64,
    high: f64,
    /// The point the density is taken relative to: the mean itself for [`Method::Cdf`],
    /// else the point of [low, high] nearest the mean.
    peak: f64,
    /// (peak − mean)/sd.
    c: f64,
    /// ln of the truncated mass over φ(c): ln mass = `ln_mass_rel` − c²/2.
    ln_mass_rel: f64,
    method: Method,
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
        let method = Method::Cdf { a, b, lo_cdf, mass: hi_cdf - lo_cdf, flip, narrow };
        if ln_mass > 1e-300f64.ln() {
            return TruncNormal { mean, sd, low, high, peak: mean, c: 0.0, ln_mass_rel: ln_mass, method };
        }
        // Below 1e-300 of mass: in log space, relative to the peak, with widths and
        // distances taken from the bounds (b − a loses them when sd is huge).
        let peak = mean.clamp(low, high);
        let c = (peak - mean) / sd;
        let w = (high - low) / sd;
        let (a, b) = ((low - mean) / sd, (high - mean) / sd);
        if w * a.abs().max(b.abs()).max(1.0) < 1e-3 {
            // The midpoint rule as above, with m² − c² = (m − c)(m + c).
            let mid = low + 0.5 * (high - low);
            let (m, dm) = ((mid - mean) / sd, (mid - peak) / sd);
            let ln_w = (high - low).ln() - sd.ln();
            let ln_mass_rel =
                ln_w - 0.5 * dm * (dm + 2.0 * c) - LN_SQRT_2PI + (((m * w).powi(2) - w * w) / 24.0).ln_1p();
            return TruncNormal { mean, sd, low, high, peak, c, ln_mass_rel, method: Method::Flat };
        }
        // Not narrow and not straddling the mean (that always holds more than 1e-300):
        // mass = Q(s) − Q(s + w) = φ(s) R(s) (1 − r), r = Q(s + w)/Q(s).
        let s = c.abs();
        let ln_r =
            if w.is_finite() { -0.5 * w * (2.0 * s + w) + ln_mills(s + w) - ln_mills(s) } else { f64::NEG_INFINITY };
        let ln_one_minus_r = (-ln_r.exp_m1()).ln();
        let ln_mass_rel = ln_mills(s) + ln_one_minus_r - LN_SQRT_2PI;
        TruncNormal { mean, sd, low, high, peak, c, ln_mass_rel, method: Method::Tail { s, w, ln_one_minus_r } }
    }

    /// Log-density at `x` in [low, high]: ln φ(z)/sd − ln mass with z² − c² written as
    /// d (d + 2c), d = (x − peak)/sd (for the `Cdf` method, peak = mean and c = 0: −z²/2 as before).
    fn ln_pdf(&self, x: f64) -> f64 {
        let d = (x - self.peak) / self.sd;
        -0.5 * d * (d + 2.0 * self.c) - self.sd.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln() - self.ln_mass_rel
    }

    /// φ(z)/mass at the bound `x` (0 for an infinite bound), for the moments.
    fn pdf_over_mass(&self, x: f64) -> f64 {
        if !x.is_finite() {
            return 0.0;
        }
        let d = (x - self.peak) / self.sd;
        (-0.5 * d * (d + 2.0 * self.c) - LN_SQRT_2PI - self.ln_mass_rel).exp()
    }

    /// Mean and variance: the standard moments of the truncated normal with φ/mass taken
    /// in log space; for a nearly flat interval, those of its linearised density.
    fn mean_var(&self) -> (f64, f64) {
        let (low, high, sd) = (self.low, self.high, self.sd);
        if let Method::Flat = self.method {
            // Density ∝ 1 − m (z − m) on [a, b]: mean shifted by −m w²/12, variance w²/12.
            let (mid, width) = (low + 0.5 * (high - low), high - low);
            let mw = (mid - self.mean) / sd * (width / sd);
            return (mid - mw * width / 12.0, width * width / 12.0);
        }
        let (a, b) = ((low - self.mean) / sd, (high - self.mean) / sd);
        let (pa, pb) = (self.pdf_over_mass(low), self.pdf_over_mass(high));
        let ta = if a.is_finite() { a * pa } else { 0.0 };
        let tb = if b.is_finite() { b * pb } else { 0.0 };
        (self.mean + sd * (pa - pb), sd * sd * (1.0 + (ta - tb) - (pa - pb).powi(2)))
    }

    /// The `p`-quantile (p in [0, 1)) of a `Tail` interval: Q(y) = Q(s) (1 − p (1 − r)),
    /// solved for y = s + δ by Newton's method on ln Q, which is concave, so that after the
    /// first step the iterates decrease monotonically to the root; δ is kept in [0, w].
    fn tail_quantile(&self, s: f64, w: f64, ln_one_minus_r: f64, p: f64) -> f64 {
        let target = (-p * ln_one_minus_r.exp()).ln_1p();
        let ln_rs = ln_mills(s);
        let g = |d: f64| -0.5 * d * (2.0 * s + d) + ln_mills(s + d) - ln_rs - target;
        // The root without the Mills ratios: δ (2s + δ) = −2 target.
        let mut d = if target == 0.0 { 0.0 } else { -2.0 * target / (s + (s * s - 2.0 * target).sqrt()) };
        for _ in 0..100 {
            let next = (d + g(d) * ln_mills(s + d).exp()).clamp(0.0, w);
            if next.is_nan() {
                break;
            }
            let step = (next - d).abs();
            d = next;
            if step <= 4.0 * f64::EPSILON * d {
                break;
            }
        }
        let x = if self.peak == self.low { self.low + self.sd * d } else { self.high - self.sd * d };
        x.clamp(self.low, self.high)
    }

    fn sample(&self, rng: &mut Stream) -> f64 {
        match self.method {
            Method::Cdf { a, b, lo_cdf, mass, flip, narrow } => {
                let z = if narrow {
                    // Uniform proposals on [a, b], accepted with φ(z)/max φ (at least e^{-0.001}).
                    let peak = if a > 0.0 {
                        a
                    } else if b < 0.0 {
                        b
                    } else {
                        0.0
                    };
                    let mut z = a;
                    for _ in 0..1000 {
                        z = a + (b - a) * rng.random::<f64>();
                        if rng.random::<f64>().ln() <= -0.5 * (z * z - peak * peak) {
                            break;
                        }
                    }
                    z
                } else {
                    let n = statrs::distribution::Normal::standard();
                    let u: f64 = rng.random();
                    n.inverse_cdf(lo_cdf + u * mass)
                };
                let z = if flip { -z } else { z };
                self.mean + self.sd * z
            }
            Method::Flat => {
                // Uniform proposals on [low, high], accepted with φ(z)/φ(c) (at least e^{-0.001}).
                let mut x = self.low;
                for _ in 0..1000 {
                    x = self.low + (self.high - self.low) * rng.random::<f64>();
                    let d = (x - self.peak) / self.sd;
                    if rng.random::<f64>().ln() <= -0.5 * d * (d + 2.0 * self.c) {
                        break;
                    }
                }
                x.clamp(self.low, self.high)
            }
            Method::Tail { s, w, ln_one_minus_r } => self.tail_quantile(s, w, ln_one_minus_r, rng.random()),
        }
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
    fn offending(&self, x: &[f64]) -> Option<usize> {
        self.factors.iter().zip(x).position(|(f, &v)| !(v.is_finite() && f.ln_pdf(v).is_finite()))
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
        // sd = 1e300 and 1e308 were refused: the mass, about 1e-300 of the normal's, is fine in log space.
        let cases = [
            (0.0, 1e16, -1.0, 1.0),
            (5.0, 1e12, 1.0, 2.0),
            (0.0, 1e10, 30.0, 31.0),
            (0.0, 1e300, -1.0, 1.0),
            (0.0, 1e308, -1.0, 1.0),
            (1e307, 1e308, -1.0, 1.0),
        ];
        for (mean, sd, low, high) in cases {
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

    /// Far-tail intervals whose mass underflows a 64-bit float (N(0, 1) on [40, 41]: about
    /// 1e-349) were refused. Against values computed with mpmath at 60 digits: ln mass,
    /// log-densities, quantiles (the inverse CDF draws are made by), mean and variance.
    #[test]
    fn far_tail_truncated_normals_are_right_in_log_space() {
        // (mean, sd, low, high), ln mass, [(x, ln pdf)], [(p, quantile)], mean, variance.
        type Case = ((f64, f64, f64, f64), f64, [(f64, f64); 2], [(f64, f64); 4], f64, f64);
        let cases: [Case; 4] = [
            (
                (0.0, 1.0, 40.0, 41.0),
                -804.608_442_013_753_8,
                [(40.0, 3.689_503_480_549_115), (40.5, -16.435_496_519_450_885)],
                [
                    (0.1, 40.002_632_283_207_01),
                    (0.5, 40.017_314_126_764_65),
                    (0.9, 40.057_487_458_036_02),
                    (0.999, 40.172_215_882_479_08),
                ],
                40.024_968_847_207_26,
                6.226_683_785_913_863e-4,
            ),
            (
                (0.0, 1.0, 40.0, f64::INFINITY),
                -804.608_442_013_753_8,
                [(40.0, 3.689_503_480_549_115), (40.5, -16.435_496_519_450_885)],
                [
                    (0.1, 40.002_632_283_207_01),
                    (0.5, 40.017_314_126_764_65),
                    (0.9, 40.057_487_458_036_02),
                    (0.999, 40.172_215_882_479_08),
                ],
                40.024_968_847_207_26,
                6.226_683_785_913_888e-4,
            ),
            (
                (5.0, 2.0, 100.0, 1e6),
                -1_132.905_110_967_517,
                [(100.0, 3.168_025_253_752_381), (100.5, -8.738_224_746_247_619)],
                [
                    (0.1, 100.004_434_165_257_9),
                    (0.5, 100.029_167_752_649_13),
                    (0.9, 100.096_858_705_110_93),
                    (0.999, 100.290_281_017_044_33),
                ],
                100.042_068_022_373_55,
                1.768_156_006_235_924e-3,
            ),
            (
                (0.0, 1.0, 1e4, 1e4 + 1.0),
                -50_000_010.129_278_92,
                [(1e4, 9.210_340_381_976_182), (1e4 + 0.5, -4_990.914_659_618_024)],
                [
                    (0.1, 10_000.000_010_536_05),
                    (0.5, 10_000.000_069_314_717),
                    (0.9, 10_000.000_230_258_504),
                    (0.999, 10_000.000_690_775_497),
                ],
                10_000.000_1,
                f64::NAN,
            ),
        ];
        for ((mean, sd, low, high), ln_mass, pdfs, quantiles, m0, v0) in cases {
            let f = Univariate::TruncatedNormal { mean, sd, low, high };
            f.validate("x").unwrap();
            let t = TruncNormal::new(mean, sd, low, high);
            let Method::Tail { s, w, ln_one_minus_r } = t.method else { panic!("{f:?}: not the tail method") };
            let lm = t.ln_mass_rel - 0.5 * t.c * t.c;
            assert!((lm / ln_mass - 1.0).abs() < 1e-13, "{f:?}: ln mass {lm} vs {ln_mass}");
            for (x, lp) in pdfs {
                assert!((f.ln_pdf(x) - lp).abs() < 1e-9, "{f:?}: ln pdf at {x}: {} vs {lp}", f.ln_pdf(x));
            }
            for (p, q) in quantiles {
                let got = t.tail_quantile(s, w, ln_one_minus_r, p);
                // Relative to the distance from the bound, which is what the draw is made of.
                assert!((got - q).abs() <= 1e-9 * (q - low) + 2e-15 * q, "{f:?}: quantile {p}: {got} vs {q}");
            }
            let (m, v) = f.mean_var();
            assert!((m - m0).abs() < 1e-9 * m0, "{f:?}: mean {m} vs {m0}");
            assert!(v0.is_nan() || (v / v0 - 1.0).abs() < 1e-6, "{f:?}: variance {v} vs {v0}");
            // Draws: inside [low, high], their mean and median those of the distribution.
            let mut rng = stream(3, 0, 0);
            let n = 20_000;
            let mut xs: Vec<f64> = (0..n).map(|_| f.sample(&mut rng)).collect();
            assert!(xs.iter().all(|x| (low..=high).contains(x)), "{f:?}: a draw outside [{low}, {high}]");
            let sample_mean = xs.iter().sum::<f64>() / n as f64;
            if v0.is_finite() {
                assert!((sample_mean - m0).abs() < 5.0 * (v0 / n as f64).sqrt(), "{f:?}: draws' mean {sample_mean}");
            }
            xs.sort_by(f64::total_cmp);
            let (median, q50) = (xs[n / 2], quantiles[1].1);
            assert!(((median - low) / (q50 - low) - 1.0).abs() < 0.05, "{f:?}: draws' median {median} vs {q50}");
        }
        // The mirror image, below the mean.
        let f = Univariate::TruncatedNormal { mean: 0.0, sd: 1.0, low: -41.0, high: -40.0 };
        f.validate("x").unwrap();
        assert!((f.ln_pdf(-40.5) + 16.435_496_519_450_885).abs() < 1e-9);
        let mut rng = stream(4, 0, 0);
        assert!((0..1000).map(|_| f.sample(&mut rng)).all(|x| (-41.0..=-40.0).contains(&x)));
        // Narrow and far out: the midpoint rule, relative to the bound nearest the mean.
        let high = 40.0 + 2f64.powi(-20);
        let f = Univariate::TruncatedNormal { mean: 0.0, sd: 1.0, low: 40.0, high };
        f.validate("x").unwrap();
        assert!(matches!(TruncNormal::new(0.0, 1.0, 40.0, high).method, Method::Flat));
        assert!((f.ln_pdf(40.0) - 13.862_962_684_624_753).abs() < 1e-9, "{}", f.ln_pdf(40.0));
        assert!((f.ln_pdf(high) - 13.862_924_537_651_642).abs() < 1e-9, "{}", f.ln_pdf(high));
        // Refused only where even the logarithm leaves a 64-bit float.
        let f = Univariate::TruncatedNormal { mean: -1e308, sd: 1.0, low: 1e308, high: f64::INFINITY };
        let e = f.validate("x").unwrap_err().to_string();
        assert!(e.contains("prior.x") && e.contains("too far in the tail"), "{e}");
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
