//! `[model] type = "umbridge"`: a forward model evaluated by a UM-Bridge server.
//!
//! ```toml
//! [model]
//! type = "umbridge"
//! url = "http://127.0.0.1:4242"
//! name = "forward"            # the model's name on the server
//! names = ["a", "b"]          # parameters, the one input vector in this order
//! outputs = 6                 # optional: checked against the server's output sizes
//! channels = "y"              # one name, or one per output
//! config = { level = 2 }      # optional: the UM-Bridge config object (default {})
//! timeout = 60.0              # seconds per request
//! retries = 2                 # retries of a request that cannot reach the server
//! concurrency = 16            # requests in flight (default: one per thread)
//! nominal = [0.5, 1.0]        # optional, for synthetic data
//! ```

use super::{Client, Connection, default_retries, default_timeout};
use crate::plugin::check_output_count;
use crate::toy::{Channels, param_names};
use pisces_core::model::ExternalCode;
use pisces_core::{BuildContext, ForwardModel, ModelConfig, ModelError, OutputLayout};
use serde::{Deserialize, Serialize};

/// The `[model]` table of `type = "umbridge"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UmbridgeConfig {
    /// Server address, `http://host:port`.
    pub url: String,
    /// The model's name on the server (one of `/Info`'s `models`).
    pub name: String,
    /// The UM-Bridge `config` object sent with every request (default `{}`).
    #[serde(default)]
    pub config: toml::Table,
    /// Parameter names: the server's one input vector, in this order.
    pub names: Vec<String>,
    /// Number of outputs (the server's output sizes summed; default: theirs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outputs: Option<usize>,
    /// Channel names: one for all outputs (default `y`) or one per output.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channels: Option<Channels>,
    /// Seconds one request may take (default 60).
    #[serde(default = "default_timeout")]
    pub timeout: f64,
    /// Retries of a request that could not reach the server (default 2).
    #[serde(default = "default_retries")]
    pub retries: u32,
    /// Most requests in flight (default: one per thread).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub concurrency: Option<usize>,
    /// Nominal parameter values (for synthetic data).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nominal: Option<Vec<f64>>,
}

impl UmbridgeConfig {
    fn connection(&self) -> Connection {
        Connection {
            url: self.url.clone(),
            name: self.name.clone(),
            config: self.config.clone(),
            timeout: self.timeout,
            retries: self.retries,
            concurrency: self.concurrency,
        }
    }
}

#[typetag::serde(name = "umbridge")]
impl ModelConfig for UmbridgeConfig {
    fn build(&self, _ctx: &BuildContext) -> Result<Box<dyn ForwardModel>, ModelError> {
        Ok(Box::new(UmbridgeModel::new(self)?))
    }

    /// The server, announced before a run: what runs there is outside Pisces.
    fn external_code(&self, _ctx: &BuildContext) -> Option<ExternalCode> {
        Some(ExternalCode {
            description: format!("calling UM-Bridge model `{}` at {}", self.name, self.url),
            files: Vec::new(),
        })
    }
}

/// A forward model evaluated by a UM-Bridge server: the parameters as one input vector,
/// the output vectors flattened in order.
#[derive(Debug)]
pub struct UmbridgeModel {
    client: Client,
    names: Vec<String>,
    channels: Vec<String>,
    concurrency: Option<usize>,
    nominal: Option<Vec<f64>>,
}

impl UmbridgeModel {
    /// Validate the configuration, reach the server and check its input and output sizes.
    pub fn new(c: &UmbridgeConfig) -> Result<Self, ModelError> {
        if c.names.is_empty() {
            return Err(ModelError::config("names", "the model needs at least one parameter"));
        }
        let names = param_names("names", Some(&c.names), c.names.len(), Vec::new())?;
        if let Some(nom) = &c.nominal {
            if nom.len() != names.len() {
                return Err(ModelError::config(
                    "nominal",
                    format!("{} values for {} parameters", nom.len(), names.len()),
                ));
            }
            if let Some(i) = nom.iter().position(|v| !v.is_finite()) {
                return Err(ModelError::config("nominal", format!("value {} is {} (must be finite)", i + 1, nom[i])));
            }
        }
        if c.outputs == Some(0) {
            return Err(ModelError::config("outputs", "must be at least 1"));
        }
        if let Some(n) = c.outputs {
            check_output_count("outputs", "asks for", n)?;
        }
        let client = Client::connect(&c.connection())?;
        client.check_single_input(names.len())?;
        let total = client.output_sizes().iter().try_fold(0usize, |a, &b| a.checked_add(b)).unwrap_or(usize::MAX);
        check_output_count("outputs", &format!("model `{}` at {} declares", c.name, client.url()), total)?;
        if total == 0 {
            return Err(ModelError::config(
                "outputs",
                format!("model `{}` at {} declares no outputs ({:?})", c.name, client.url(), client.output_sizes()),
            ));
        }
        if let Some(n) = c.outputs
            && n != total
        {
            return Err(ModelError::config(
                "outputs",
                format!(
                    "{n} configured, but model `{}` at {} declares output sizes {:?} ({total} in all)",
                    c.name,
                    client.url(),
                    client.output_sizes()
                ),
            ));
        }
        let channels = Channels::expand(c.channels.as_ref(), "channels", total)?;
        Ok(UmbridgeModel { client, names, channels, concurrency: c.concurrency, nominal: c.nominal.clone() })
    }
}

impl ForwardModel for UmbridgeModel {
    fn param_names(&self) -> Vec<String> {
        self.names.clone()
    }

    fn layout(&self) -> OutputLayout {
        OutputLayout { channels: self.channels.clone() }
    }

    fn evaluate(&self, params: &[f64]) -> Result<Vec<f64>, ModelError> {
        if params.len() != self.names.len() {
            return Err(ModelError::Dimension { expected: self.names.len(), got: params.len() });
        }
        // The reply's sizes are checked against the declared ones, whose sum is the layout's.
        self.client.evaluate(params)
    }

    fn nominal(&self) -> Option<Vec<f64>> {
        self.nominal.clone()
    }

    /// The configured number of requests in flight.
    fn concurrency(&self) -> Option<usize> {
        self.concurrency
    }
}
