//! Likelihoods: a forward model with a noise model and data, or an analytic target.

use crate::{BuildContext, Dataset, Error, ForwardModel, ModelError, NoiseModel};
use std::path::Path;

/// The log-likelihood of named parameters.
pub trait Likelihood: Send + Sync + std::fmt::Debug {
    /// Parameter names, in vector order.
    fn param_names(&self) -> Vec<String>;
    /// ln L(θ); `Err` for a failed evaluation (the posterior counts it and uses −∞).
    fn ln_likelihood(&self, theta: &[f64]) -> Result<f64, ModelError>;
}

/// The `[target]` table: an analytic likelihood used instead of model + noise + data
/// (e.g. bimodal or banana-shaped test targets).
#[typetag::serde(tag = "type")]
pub trait TargetConfig: std::fmt::Debug + Send + Sync {
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn Likelihood>, ModelError>;
}

/// Model + noise + data: the parameter vector is the model's parameters followed by the
/// noise model's.
#[derive(Debug)]
pub struct DataLikelihood {
    model: Box<dyn ForwardModel>,
    noise: Box<dyn NoiseModel>,
    data: Dataset,
    n_model: usize,
}

impl DataLikelihood {
    /// Tie the pieces together; checks the data against the model's outputs and that no
    /// parameter is named twice. `data_file` names the data in messages.
    pub fn new(
        model: Box<dyn ForwardModel>,
        noise: Box<dyn NoiseModel>,
        data: Dataset,
        data_file: &Path,
    ) -> Result<Self, Error> {
        data.check_layout(&model.layout(), data_file)?;
        let mp = model.param_names();
        let np = noise.param_names();
        let mut seen: Vec<&String> = Vec::new();
        for n in mp.iter().chain(&np) {
            if seen.contains(&n) {
                return Err(Error::config(
                    "model",
                    format!("parameter `{n}` is named twice (model and noise parameters share one namespace)"),
                ));
            }
            seen.push(n);
        }
        Ok(DataLikelihood { n_model: mp.len(), model, noise, data })
    }

    /// The forward model.
    pub fn model(&self) -> &dyn ForwardModel {
        self.model.as_ref()
    }
    /// The data.
    pub fn data(&self) -> &Dataset {
        &self.data
    }
}

impl Likelihood for DataLikelihood {
    fn param_names(&self) -> Vec<String> {
        let mut v = self.model.param_names();
        v.extend(self.noise.param_names());
        v
    }

    fn ln_likelihood(&self, theta: &[f64]) -> Result<f64, ModelError> {
        let (m, n) = theta.split_at(self.n_model);
        let pred = self.model.evaluate(m)?;
        if pred.len() != self.data.len() {
            return Err(ModelError::Evaluation(format!(
                "model returned {} outputs, expected {}",
                pred.len(),
                self.data.len()
            )));
        }
        if let Some(i) = pred.iter().position(|v| !v.is_finite()) {
            return Err(ModelError::Evaluation(format!("output {} is {}", i + 1, pred[i])));
        }
        Ok(self.noise.ln_likelihood(&self.data.values, &pred, n))
    }
}
