//! `polynomial`: y(x) = c0 + c1 x + … + c_p x^p at fixed locations x, a linear model with
//! the Vandermonde design [1, x, x², …]. Classes of increasing degree are nested, and with
//! known Gaussian noise and normal priors on the coefficients each class's evidence is
//! exact ([`super::linear_gaussian::analytic_posterior`]), so comparing classes by evidence
//! has a known answer.
//!
//! ```toml
//! [model]
//! type = "polynomial"
//! degree = 2
//! x = [-1.0, -0.9, …, 1.0]
//! names = ["c0", "c1", "c2"]   # optional; default c0 … c{degree}
//! channels = "y"               # optional
//! nominal = [0.5, -1.0, 2.0]   # optional
//! ```

use super::linear_gaussian::LinearModel;
use super::{Channels, check_finite, param_names};
use pisces_core::{BuildContext, ForwardModel, ModelConfig, ModelError};
use serde::{Deserialize, Serialize};

/// Highest degree accepted (the Vandermonde design is hopeless beyond this).
pub const MAX_DEGREE: usize = 12;

/// The `[model]` table of `type = "polynomial"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolynomialConfig {
    /// Polynomial degree p (p + 1 coefficients).
    pub degree: usize,
    /// Locations of the outputs.
    pub x: Vec<f64>,
    /// Coefficient names (default c0 … cp).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub names: Option<Vec<String>>,
    /// Output channel names: one for all outputs (default `y`) or one per output.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channels: Option<Channels>,
    /// Nominal coefficients (for synthetic data).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nominal: Option<Vec<f64>>,
}

impl PolynomialConfig {
    /// Validate and build the concrete linear model.
    pub fn build_linear(&self) -> Result<LinearModel, ModelError> {
        if self.degree > MAX_DEGREE {
            return Err(ModelError::config("degree", format!("{} exceeds the maximum {MAX_DEGREE}", self.degree)));
        }
        if self.x.is_empty() {
            return Err(ModelError::config("x", "no locations: the model needs at least one output"));
        }
        check_finite("x", &self.x, |i| format!("location {}", i + 1))?;
        let p = self.degree + 1;
        let names = param_names("names", self.names.as_ref(), p, (0..p).map(|k| format!("c{k}")).collect())?;
        let channels = Channels::expand(self.channels.as_ref(), "channels", self.x.len())?;
        let design: Vec<Vec<f64>> = self.x.iter().map(|&x| (0..p as i32).map(|k| x.powi(k)).collect()).collect();
        LinearModel::new("x", &design, names, channels, self.nominal.clone())
    }
}

#[typetag::serde(name = "polynomial")]
impl ModelConfig for PolynomialConfig {
    fn build(&self, _ctx: &BuildContext) -> Result<Box<dyn ForwardModel>, ModelError> {
        Ok(Box::new(self.build_linear()?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evaluates_the_polynomial_and_validates() {
        let c = PolynomialConfig { degree: 2, x: vec![-1.0, 0.0, 2.0], names: None, channels: None, nominal: None };
        let m = c.build_linear().unwrap();
        assert_eq!(m.param_names(), vec!["c0", "c1", "c2"]);
        assert_eq!(m.evaluate(&[1.0, -1.0, 0.5]).unwrap(), vec![2.5, 1.0, 1.0]);
        let mut bad = c.clone();
        bad.x = vec![];
        assert!(bad.build_linear().unwrap_err().to_string().contains("`x`"));
        let mut bad = c.clone();
        bad.x = vec![1.0, f64::INFINITY];
        assert!(bad.build_linear().unwrap_err().to_string().contains("location 2"));
        let mut bad = c.clone();
        bad.degree = 40;
        assert!(bad.build_linear().unwrap_err().to_string().contains("`degree`"));
        let mut bad = c.clone();
        bad.nominal = Some(vec![1.0]);
        assert!(bad.build_linear().unwrap_err().to_string().contains("`nominal`"));
    }
}
