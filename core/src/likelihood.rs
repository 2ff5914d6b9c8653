//! Likelihoods: a forward model with a noise model and data, or an analytic target.

use crate::batch::{Outcome, Quantity};
use crate::model::ExternalCode;
use crate::{BuildContext, Dataset, Error, ForwardModel, ModelError, NoiseModel};
use std::path::Path;

/// The log-likelihood of named parameters.
pub trait Likelihood: Send + Sync + std::fmt::Debug {
    /// Parameter names, in vector order.
    fn param_names(&self) -> Vec<String>;
    /// ln L(θ); `Err` for a failed evaluation (the posterior counts it and uses −∞).
    fn ln_likelihood(&self, theta: &[f64]) -> Result<f64, ModelError>;
    /// The split into an expensive model and a cheap rest, if the likelihood has one (for
    /// emulators; see [`Factored`]). Default: none, the whole ln L is the expensive part.
    fn factored(&self) -> Option<&dyn Factored> {
        None
    }
    /// How many evaluations to keep in flight at once, where that differs from the thread
    /// count (a remote model waits on the network, not a core); `None`: one per thread.
    fn concurrency(&self) -> Option<usize> {
        None
    }
    /// Whether it evaluates whole batches itself ([`evaluate_batch`](Self::evaluate_batch)
    /// overridden for speed: a vectorised or GPU model), so the backend should hand it each
    /// batch in one call ([`Whole`](crate::batch::Whole)) instead of point by point on threads.
    fn batched(&self) -> bool {
        false
    }
    /// The model's [`code_path`](crate::ForwardModel::code_path), if it has several.
    fn code_path(&self) -> Option<&'static str> {
        None
    }
    /// `what` at every point, in order. Default: one point after another
    /// ([`batch::evaluate`](crate::batch::evaluate)); see [`batched`](Self::batched).
    fn evaluate_batch(&self, what: Quantity, points: &[Vec<f64>]) -> Vec<Outcome> {
        match (what, self.factored()) {
            (Quantity::ModelOutputs, Some(f)) => f.outputs_batch(points),
            _ => points.iter().map(|x| self.ln_likelihood(x).map(|v| vec![v])).collect(),
        }
    }
}

/// A likelihood ln L(θ) = ℓ(g(θ_m), θ_r): an expensive vector function g (a forward model)
/// of the leading `n_model` parameters θ_m and a cheap ℓ of its outputs and the rest θ_r
/// (noise parameters). Emulators approximate g; they never run it for a change in θ_r.
pub trait Factored: Send + Sync {
    /// How many leading parameters g takes.
    fn n_model(&self) -> usize;
    /// How many outputs g has.
    fn n_outputs(&self) -> usize;
    /// g(θ_m): the expensive run; `Err` for a failed run (wrong length or non-finite
    /// outputs included).
    fn outputs(&self, model_params: &[f64]) -> Result<Vec<f64>, ModelError>;
    /// g at every point, in order. Default: [`outputs`](Self::outputs) point by point.
    fn outputs_batch(&self, model_params: &[Vec<f64>]) -> Vec<Result<Vec<f64>, ModelError>> {
        model_params.iter().map(|m| self.outputs(m)).collect()
    }
    /// ℓ(outputs, θ_r).
    fn ln_likelihood_given(&self, outputs: &[f64], rest: &[f64]) -> f64;
    /// A bound on |ℓ(g, θ_r) − ℓ(ĝ, θ_r)| when g = ĝ + ε with independent ε_i ~ N(0, sd_i²).
    fn ln_likelihood_error(&self, outputs: &[f64], sd: &[f64], rest: &[f64]) -> f64;
}

/// The `[target]` table: an analytic likelihood used instead of model + noise + data
/// (e.g. bimodal or banana-shaped test targets).
#[typetag::serde(tag = "type")]
pub trait TargetConfig: std::fmt::Debug + Send + Sync {
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn Likelihood>, ModelError>;
    /// Code from outside Pisces that this target runs (a plug-in library, a program), as
    /// [`ModelConfig::external_code`](crate::ModelConfig::external_code); `None` by default.
    fn external_code(&self, _ctx: &BuildContext) -> Option<ExternalCode> {
        None
    }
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
        let pred = self.outputs(m)?;
        Ok(self.noise.ln_likelihood(&self.data.values, &pred, n))
    }

    fn factored(&self) -> Option<&dyn Factored> {
        Some(self)
    }

    /// The model's.
    fn concurrency(&self) -> Option<usize> {
        self.model.concurrency()
    }

    /// The model's.
    fn batched(&self) -> bool {
        self.model.batched()
    }

    /// The model's.
    fn code_path(&self) -> Option<&'static str> {
        self.model.code_path()
    }

    /// The model's outputs for the whole batch in one [`ForwardModel::evaluate_batch`],
    /// then the noise model at each point.
    fn evaluate_batch(&self, what: Quantity, points: &[Vec<f64>]) -> Vec<Outcome> {
        let ms: Vec<Vec<f64>> = points.iter().map(|t| t[..self.n_model].to_vec()).collect();
        let outs = self.outputs_batch(&ms);
        match what {
            Quantity::ModelOutputs => outs,
            Quantity::LnLikelihood => outs
                .into_iter()
                .zip(points)
                .map(|(o, t)| {
                    o.map(|pred| vec![self.noise.ln_likelihood(&self.data.values, &pred, &t[self.n_model..])])
                })
                .collect(),
        }
    }
}

impl DataLikelihood {
    /// A model run's outputs checked against the data: as many, all finite.
    fn checked(&self, pred: Vec<f64>) -> Result<Vec<f64>, ModelError> {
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
        Ok(pred)
    }
}

impl Factored for DataLikelihood {
    fn n_model(&self) -> usize {
        self.n_model
    }

    fn n_outputs(&self) -> usize {
        self.data.len()
    }

    fn outputs(&self, model_params: &[f64]) -> Result<Vec<f64>, ModelError> {
        self.checked(self.model.evaluate(model_params)?)
    }

    /// One [`ForwardModel::evaluate_batch`]; a batch answer of the wrong length fails
    /// every point (a model's bug, said so).
    fn outputs_batch(&self, model_params: &[Vec<f64>]) -> Vec<Result<Vec<f64>, ModelError>> {
        let outs = self.model.evaluate_batch(model_params);
        if outs.len() != model_params.len() {
            let e = ModelError::Evaluation(format!(
                "the model's batch evaluation returned {} results for {} points",
                outs.len(),
                model_params.len()
            ));
            return model_params.iter().map(|_| Err(e.clone())).collect();
        }
        outs.into_iter().map(|o| self.checked(o?)).collect()
    }

    fn ln_likelihood_given(&self, outputs: &[f64], rest: &[f64]) -> f64 {
        self.noise.ln_likelihood(&self.data.values, outputs, rest)
    }

    fn ln_likelihood_error(&self, outputs: &[f64], sd: &[f64], rest: &[f64]) -> f64 {
        self.noise.ln_likelihood_error(&self.data.values, outputs, sd, rest)
    }
}
