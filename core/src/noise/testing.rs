//! Fixtures shared by the noise models' unit tests.

use crate::{BuildContext, NoiseConfig};

/// A build context resolving paths against the working directory.
pub fn ctx() -> BuildContext {
    BuildContext::new(".")
}

/// A `[noise]` table from its TOML text.
pub fn parse(toml: &str) -> Result<Box<dyn NoiseConfig>, toml::de::Error> {
    toml::from_str::<Box<dyn NoiseConfig>>(toml)
}
