//! Problems posed as run configurations, with their exact answers.

use pisces_core::config::apply_overrides;
use pisces_core::{BuildContext, Posterior, ProblemConfig};
use pisces_models::toy::{self, Analytic, ModeWeights};
use pisces_samplers::driver::no_observer;
use pisces_samplers::{RunResult, Sampler, SamplerConfig, Silent};
use std::path::{Path, PathBuf};

/// The directory of the shipped toy configurations (`examples/toy` of the repository).
pub fn examples_dir() -> PathBuf {
    let harness = Path::new(env!("CARGO_MANIFEST_DIR"));
    harness.parent().unwrap_or(harness).join("examples").join("toy")
}

/// The exact answer a run is compared with.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    pub names: Vec<String>,
    pub mean: Vec<f64>,
    pub cov: Vec<Vec<f64>>,
    pub log_evidence: Option<f64>,
    pub modes: Option<ModeWeights>,
}

impl From<Analytic> for Reference {
    fn from(a: Analytic) -> Self {
        Reference { names: a.names, mean: a.mean, cov: a.cov, log_evidence: Some(a.log_evidence), modes: a.modes }
    }
}

/// A configuration's tables after overrides, deserialized but not built: for checks that
/// build the pieces themselves (SBC's simulator, a server's model) or have no exact answer.
#[derive(Debug)]
pub struct Tables {
    /// Every table after overrides (problem and `[sampler]`).
    pub table: toml::Table,
    /// The problem tables alone (no `[sampler]`).
    pub problem_table: toml::Table,
    pub problem: ProblemConfig,
    /// The `[sampler]` table, validated, if there is one.
    pub sampler: Option<Box<dyn SamplerConfig>>,
    /// Relative paths resolve against the configuration's directory.
    pub ctx: BuildContext,
}

impl Tables {
    /// TOML text with `--set`-style overrides (`"sampler.samples=500"`); relative paths
    /// resolve against `base_dir`.
    pub fn from_toml(label: &str, text: &str, base_dir: &Path, overrides: &[&str]) -> Tables {
        let mut table: toml::Table = text.parse().unwrap_or_else(|e| panic!("{label}: not valid TOML: {e}"));
        let sets: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        apply_overrides(&mut table, &sets).unwrap_or_else(|e| panic!("{label}: overrides: {e}"));
        let mut problem_table = table.clone();
        let sampler = problem_table.remove("sampler").map(|v| {
            let s: Box<dyn SamplerConfig> = v.try_into().unwrap_or_else(|e| panic!("{label}: [sampler]: {e}"));
            s.validate().unwrap_or_else(|e| panic!("{label}: [sampler]: {e}"));
            s
        });
        let problem: ProblemConfig = toml::Value::Table(problem_table.clone())
            .try_into()
            .unwrap_or_else(|e| panic!("{label}: problem tables: {e}"));
        Tables { table, problem_table, problem, sampler, ctx: BuildContext::new(base_dir) }
    }

    /// A configuration file with overrides; relative paths resolve against its directory.
    pub fn from_file(path: &Path, overrides: &[&str]) -> Tables {
        let label = path.display().to_string();
        let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{label}: {e}"));
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let dir = dir.canonicalize().unwrap_or_else(|e| panic!("{label}: its directory: {e}"));
        Tables::from_toml(&label, &text, &dir, overrides)
    }

    /// Build the posterior.
    pub fn posterior(&self) -> Posterior {
        self.problem.build(&self.ctx).unwrap_or_else(|e| panic!("building the posterior: {e}")).posterior
    }
}

/// A problem ready to sample: the posterior, the configured sampler, the exact reference.
#[derive(Debug)]
pub struct Setup {
    pub label: String,
    /// The configuration after overrides (problem and `[sampler]`).
    pub table: toml::Table,
    pub ctx: BuildContext,
    pub posterior: Posterior,
    pub sampler: Box<dyn SamplerConfig>,
    pub reference: Reference,
}

impl Setup {
    /// A configuration given as TOML text, after `--set`-style overrides
    /// (`"sampler.samples=500"`); relative paths resolve against `base_dir`. The reference
    /// is the toy models' exact answer of the same tables.
    pub fn from_toml(label: &str, text: &str, base_dir: &Path, overrides: &[&str]) -> Setup {
        Setup::build(label, text, base_dir, overrides, None)
    }

    /// As [`from_toml`](Self::from_toml), checked against `reference`, computed elsewhere
    /// (a closed form or a quadrature the toy models do not know).
    pub fn with_reference(label: &str, text: &str, base_dir: &Path, overrides: &[&str], reference: Reference) -> Setup {
        Setup::build(label, text, base_dir, overrides, Some(reference))
    }

    fn build(label: &str, text: &str, base_dir: &Path, overrides: &[&str], reference: Option<Reference>) -> Setup {
        let Tables { table, problem_table, problem, sampler, ctx } =
            Tables::from_toml(label, text, base_dir, overrides);
        let sampler = sampler.unwrap_or_else(|| panic!("{label}: no [sampler] table"));
        let posterior =
            problem.build(&ctx).unwrap_or_else(|e| panic!("{label}: building the posterior: {e}")).posterior;
        let reference = reference.unwrap_or_else(|| {
            toy::analytic(&problem_table, &ctx).unwrap_or_else(|e| panic!("{label}: analytic reference: {e}")).into()
        });
        assert_eq!(reference.names, posterior.names(), "{label}: reference and posterior parameters differ");
        Setup { label: label.to_string(), table, ctx, posterior, sampler, reference }
    }

    /// `examples/toy/NAME.toml` with overrides.
    pub fn example(name: &str, overrides: &[&str]) -> Setup {
        let path = examples_dir().join(format!("{name}.toml"));
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let label = if overrides.is_empty() { name.to_string() } else { format!("{name} [{}]", overrides.join(", ")) };
        Setup::from_toml(&label, &text, &examples_dir(), overrides)
    }

    /// The exact reference of this configuration with further overrides (e.g. the
    /// posterior for another σ, as a wrong reference for a negative control).
    pub fn reference_with(&self, overrides: &[&str]) -> Reference {
        let mut t = self.table.clone();
        t.remove("sampler");
        let sets: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        apply_overrides(&mut t, &sets).unwrap_or_else(|e| panic!("{}: overrides: {e}", self.label));
        toy::analytic(&t, &self.ctx).unwrap_or_else(|e| panic!("{}: analytic reference: {e}", self.label)).into()
    }

    /// Run the configured sampler (through the driver; no checkpoint, silent).
    pub fn run(&self) -> RunResult {
        self.run_with(self.sampler.as_ref())
    }

    /// Run another sampler configuration on this posterior.
    pub fn run_with(&self, sampler: &dyn SamplerConfig) -> RunResult {
        sampler
            .run(&self.posterior, None, &Silent, &mut no_observer())
            .unwrap_or_else(|e| panic!("{}: {} failed: {e}", self.label, sampler.name()))
    }

    /// Run any [`Sampler`] (a user's own) on this posterior, through the same driver.
    pub fn run_sampler<S: Sampler>(&self, sampler: &S) -> RunResult {
        pisces_samplers::driver::run(sampler, &self.posterior, None, &Silent, &mut no_observer())
            .unwrap_or_else(|e| panic!("{}: {} failed: {e}", self.label, sampler.name()))
    }

    /// Run the configured sampler and check it with the default tolerances for it.
    pub fn run_and_check(&self) -> crate::Report {
        let result = self.run();
        crate::check(&self.label, &result, &self.reference, &crate::Tolerances::for_sampler(&result))
    }
}
