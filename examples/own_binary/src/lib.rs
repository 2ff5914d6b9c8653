//! A model crate of one's own: logistic growth, registered as `[model] type = "logistic"`,
//! and a noise model of its own, `[noise] type = "laplace"` ([`laplace`]).
//!
//! `y(t) = K / (1 + (K/y0 − 1) e^{−r t})` at the configured times; parameters `r` (growth
//! rate) and `K` (carrying capacity), channel `y`.
//!
//! ```toml
//! [model]
//! type = "logistic"
//! y0 = 1.0
//! times = [1.0, 2.0, 3.0]
//! nominal = [0.8, 50.0]   # optional, for `my-pisces synth`
//! ```

pub mod laplace;

use pisces_core::{BuildContext, ForwardModel, ModelConfig, ModelError, OutputLayout};
use serde::{Deserialize, Serialize};

/// The `[model]` table of `type = "logistic"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogisticConfig {
    /// Population at t = 0 (> 0).
    pub y0: f64,
    /// Observation times (finite, ≥ 0).
    pub times: Vec<f64>,
    /// Nominal `[r, K]` (for synthetic data).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nominal: Option<Vec<f64>>,
}

/// Logistic growth at fixed times.
#[derive(Debug, Clone)]
pub struct Logistic {
    y0: f64,
    times: Vec<f64>,
    nominal: Option<Vec<f64>>,
}

impl Logistic {
    /// Validate the configuration; errors name the field.
    pub fn new(c: &LogisticConfig) -> Result<Self, ModelError> {
        if !(c.y0.is_finite() && c.y0 > 0.0) {
            return Err(ModelError::config("y0", format!("must be finite and > 0, got {}", c.y0)));
        }
        if c.times.is_empty() || c.times.iter().any(|t| !(t.is_finite() && *t >= 0.0)) {
            return Err(ModelError::config("times", "need at least one finite time >= 0"));
        }
        if let Some(n) = &c.nominal
            && n.len() != 2
        {
            return Err(ModelError::config("nominal", format!("give [r, K], got {} values", n.len())));
        }
        Ok(Logistic { y0: c.y0, times: c.times.clone(), nominal: c.nominal.clone() })
    }
}

#[typetag::serde(name = "logistic")]
impl ModelConfig for LogisticConfig {
    fn build(&self, _ctx: &BuildContext) -> Result<Box<dyn ForwardModel>, ModelError> {
        Ok(Box::new(Logistic::new(self)?))
    }
}

impl ForwardModel for Logistic {
    fn param_names(&self) -> Vec<String> {
        vec!["r".into(), "K".into()]
    }
    fn layout(&self) -> OutputLayout {
        OutputLayout { channels: vec!["y".into(); self.times.len()] }
    }
    fn evaluate(&self, p: &[f64]) -> Result<Vec<f64>, ModelError> {
        let [r, k] = p else { return Err(ModelError::Dimension { expected: 2, got: p.len() }) };
        if k.is_nan() || *k <= 0.0 {
            return Err(ModelError::Evaluation(format!("K must be > 0, got {k}")));
        }
        Ok(self.times.iter().map(|t| k / (1.0 + (k / self.y0 - 1.0) * (-r * t).exp())).collect())
    }
    fn nominal(&self) -> Option<Vec<f64>> {
        self.nominal.clone()
    }
}
