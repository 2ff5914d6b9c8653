//! A noise model of one's own: Laplace (double-exponential) errors, registered as
//! `[noise] type = "laplace"`: p(d | g, b) = exp(−|d − g| / b) / (2b), one scale `b` for all
//! outputs, estimated (a parameter named `b`) or known (`b = 0.3`).
//!
//! ```toml
//! [noise]
//! type = "laplace"
//! # b = 0.3   # known; absent: estimated as the parameter `b`
//! ```

use pisces_core::{BuildContext, Dataset, Error, Groups, NoiseConfig, NoiseModel, NoiseParam, NoiseRole, Stream};
use rand::RngExt as _;
use serde::{Deserialize, Serialize};

/// The `[noise]` table of `type = "laplace"`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaplaceConfig {
    /// A known scale b (> 0); absent: b is estimated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b: Option<f64>,
    #[serde(skip)]
    groups: Groups,
}

#[typetag::serde(name = "laplace")]
impl NoiseConfig for LaplaceConfig {
    fn build(&self, _data: &Dataset, _ctx: &BuildContext) -> Result<Box<dyn NoiseModel>, Error> {
        if let Some(b) = self.b.filter(|b| !(b.is_finite() && *b > 0.0)) {
            return Err(Error::config("noise.b", format!("must be finite and > 0, got {b}")));
        }
        let params = match self.b {
            Some(_) => Vec::new(),
            None => vec![NoiseParam { name: "b".into(), group: None, role: NoiseRole::Other { symbol: "b".into() } }],
        };
        Ok(Box::new(Laplace { known: self.b, params }))
    }

    fn groups(&self) -> &Groups {
        &self.groups
    }
}

/// Laplace errors with scale b.
#[derive(Debug, Clone)]
pub struct Laplace {
    known: Option<f64>,
    params: Vec<NoiseParam>,
}

impl Laplace {
    fn scale(&self, noise: &[f64]) -> Option<f64> {
        let b = self.known.or_else(|| noise.first().copied())?;
        (b.is_finite() && b > 0.0).then_some(b)
    }
}

impl NoiseModel for Laplace {
    fn params(&self) -> &[NoiseParam] {
        &self.params
    }

    fn ln_likelihood(&self, data: &[f64], predictions: &[f64], noise: &[f64]) -> f64 {
        let Some(b) = self.scale(noise) else { return f64::NEG_INFINITY };
        let abs: f64 = data.iter().zip(predictions).map(|(d, g)| (d - g).abs()).sum();
        -abs / b - data.len() as f64 * (2.0 * b).ln()
    }

    /// g + b·(E₁ − E₂) with E₁, E₂ standard exponential: a Laplace draw.
    fn simulate(&self, predictions: &[f64], noise: &[f64], rng: &mut Stream) -> Option<Vec<f64>> {
        let b = self.scale(noise)?;
        let mut exp = || -(1.0 - rng.random::<f64>()).ln();
        Some(predictions.iter().map(|g| g + b * (exp() - exp())).collect())
    }
}
