//! `[target] type = "umbridge"`: a log-likelihood (or unnormalised log-density) evaluated by
//! a UM-Bridge server, e.g. a posterior of the UM-Bridge benchmark library.
//!
//! ```toml
//! [target]
//! type = "umbridge"
//! url = "http://127.0.0.1:4242"
//! name = "posterior"          # a model with one input vector and one output of size 1
//! names = ["x", "y"]
//! config = {}                 # optional: the UM-Bridge config object
//! timeout = 60.0
//! retries = 2
//! concurrency = 16            # default: one per thread
//! ```
//!
//! The value is used as ln L and the `[prior.*]` tables multiply it: for a served
//! log-posterior, give flat priors over a box that holds its mass. A NaN or +∞ reply is a
//! failed evaluation; −∞ is a zero likelihood.

use super::{Client, Connection, default_retries, default_timeout};
use crate::toy::param_names;
use pisces_core::{BuildContext, Likelihood, ModelError, TargetConfig};
use serde::{Deserialize, Serialize};

/// The `[target]` table of `type = "umbridge"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UmbridgeTargetConfig {
    /// Server address, `http://host:port`.
    pub url: String,
    /// The model's name on the server (one of `/Info`'s `models`).
    pub name: String,
    /// The UM-Bridge `config` object sent with every request (default `{}`).
    #[serde(default)]
    pub config: toml::Table,
    /// Parameter names: the server's one input vector, in this order.
    pub names: Vec<String>,
    /// Seconds one request may take (default 60).
    #[serde(default = "default_timeout")]
    pub timeout: f64,
    /// Retries of a request that could not reach the server (default 2).
    #[serde(default = "default_retries")]
    pub retries: u32,
    /// Most requests in flight (default: one per thread).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub concurrency: Option<usize>,
}

#[typetag::serde(name = "umbridge")]
impl TargetConfig for UmbridgeTargetConfig {
    fn build(&self, _ctx: &BuildContext) -> Result<Box<dyn Likelihood>, ModelError> {
        Ok(Box::new(UmbridgeTarget::new(self)?))
    }
}

/// A log-likelihood served by a UM-Bridge model with one output of size 1.
#[derive(Debug)]
pub struct UmbridgeTarget {
    client: Client,
    names: Vec<String>,
    concurrency: Option<usize>,
}

impl UmbridgeTarget {
    /// Validate the configuration, reach the server and check that the model maps one
    /// vector of the named parameters to one value.
    pub fn new(c: &UmbridgeTargetConfig) -> Result<Self, ModelError> {
        if c.names.is_empty() {
            return Err(ModelError::config("names", "the target needs at least one parameter"));
        }
        let names = param_names("names", Some(&c.names), c.names.len(), Vec::new())?;
        let client = Client::connect(&Connection {
            url: c.url.clone(),
            name: c.name.clone(),
            config: c.config.clone(),
            timeout: c.timeout,
            retries: c.retries,
            concurrency: c.concurrency,
        })?;
        client.check_single_input(names.len())?;
        if client.output_sizes() != [1] {
            return Err(ModelError::config(
                "name",
                format!(
                    "model `{}` at {} declares output sizes {:?}; a target has one output of size 1 \
                     (its log-likelihood); use [model] type = \"umbridge\" for a forward model",
                    c.name,
                    client.url(),
                    client.output_sizes()
                ),
            ));
        }
        Ok(UmbridgeTarget { client, names, concurrency: c.concurrency })
    }
}

impl Likelihood for UmbridgeTarget {
    fn param_names(&self) -> Vec<String> {
        self.names.clone()
    }

    fn ln_likelihood(&self, theta: &[f64]) -> Result<f64, ModelError> {
        if theta.len() != self.names.len() {
            return Err(ModelError::Dimension { expected: self.names.len(), got: theta.len() });
        }
        let v = self.client.evaluate(theta)?[0];
        if v.is_nan() || v == f64::INFINITY {
            return Err(ModelError::Evaluation(format!(
                "UM-Bridge model `{}` at {}: log-likelihood is {v}",
                self.client.name(),
                self.client.url()
            )));
        }
        Ok(v)
    }

    /// The configured number of requests in flight.
    fn concurrency(&self) -> Option<usize> {
        self.concurrency
    }
}
