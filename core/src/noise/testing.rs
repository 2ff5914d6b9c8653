//! Fixtures shared by the noise models' unit tests.

use crate::{BuildContext, Dataset, DatasetMeta, NoiseConfig};
use rand_distr::{Distribution, StandardNormal};

/// A build context resolving paths against the working directory.
pub fn ctx() -> BuildContext {
    BuildContext::new(".")
}

/// A `[noise]` table from its TOML text.
pub fn parse(toml: &str) -> Result<Box<dyn NoiseConfig>, toml::de::Error> {
    toml::from_str::<Box<dyn NoiseConfig>>(toml)
}

/// 3n outputs, channels b, a, a, b, a, a, ... (group `b` first: per_channel keeps the order
/// of first appearance), standard normal values from `seed`, predictions 0.01·i, and
/// β_a = 2, β_b = 0.5.
pub fn interleaved(n: usize, seed: u64) -> (Dataset, Vec<f64>) {
    interleaved_with(n, seed, 0.01)
}

/// [`interleaved`] with predictions `step`·i.
pub fn interleaved_with(n: usize, seed: u64, step: f64) -> (Dataset, Vec<f64>) {
    let mut rng = crate::rng::stream(seed, 0, 0);
    let channels: Vec<String> = (0..3 * n).map(|i| if i % 3 == 0 { "b" } else { "a" }.to_string()).collect();
    let values: Vec<f64> = (0..3 * n).map(|_| StandardNormal.sample(&mut rng)).collect();
    let pred: Vec<f64> = (0..3 * n).map(|i| step * i as f64).collect();
    let mut meta = DatasetMeta::default();
    meta.beta.insert("a".into(), 2.0);
    meta.beta.insert("b".into(), 0.5);
    (Dataset::new(values, channels, meta).unwrap(), pred)
}
