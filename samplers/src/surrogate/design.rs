//! The initial design: the input normalisation from the prior samples and a space-filling
//! (greedy maximin) subset of them for the first exact runs.

use super::emulator::normalise;
use super::training::key;
use std::collections::BTreeSet;

/// The emulator's input normalisation and the model parameters of the first exact runs.
pub(super) struct Design {
    /// Mean and sd of the prior samples' model parameters (sd 1 where it is 0 or not finite).
    pub(super) center: Vec<f64>,
    pub(super) scale: Vec<f64>,
    /// Model parameters of the design's runs.
    pub(super) runs: Vec<Vec<f64>>,
}

/// The design of `k` runs among the distinct model parameters (the first `n_model`
/// coordinates) of the `prior` samples.
pub(super) fn initial_design(prior: &[Vec<f64>], n_model: usize, k: usize) -> Design {
    let n = prior.len();
    let center: Vec<f64> = (0..n_model).map(|j| prior.iter().map(|p| p[j]).sum::<f64>() / n as f64).collect();
    let scale: Vec<f64> = (0..n_model)
        .map(|j| {
            let v = prior.iter().map(|p| (p[j] - center[j]).powi(2)).sum::<f64>() / n as f64;
            if v > 0.0 && v.is_finite() { v.sqrt() } else { 1.0 }
        })
        .collect();
    let mut seen = BTreeSet::new();
    let distinct: Vec<Vec<f64>> = prior
        .iter()
        .filter(|p| seen.insert(key(&p[..n_model])))
        .map(|p| normalise(&p[..n_model], &center, &scale))
        .collect();
    let runs: Vec<Vec<f64>> = maximin(&distinct, k)
        .into_iter()
        .map(|i| distinct[i].iter().zip(&center).zip(&scale).map(|((z, c), s)| c + z * s).collect())
        .collect();
    Design { center, scale, runs }
}

/// Greedy maximin: `k` of the distinct points, starting from the one nearest the mean.
fn maximin(points: &[Vec<f64>], k: usize) -> Vec<usize> {
    let n = points.len();
    if n == 0 {
        return vec![];
    }
    let d = points[0].len();
    let mean: Vec<f64> = (0..d).map(|j| points.iter().map(|p| p[j]).sum::<f64>() / n as f64).collect();
    let d2 = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>();
    let first = (0..n).min_by(|&a, &b| d2(&points[a], &mean).total_cmp(&d2(&points[b], &mean))).unwrap_or(0);
    let mut chosen = vec![first];
    let mut near: Vec<f64> = points.iter().map(|p| d2(p, &points[first])).collect();
    while chosen.len() < k.min(n) {
        let (i, dist) =
            near.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, v)| (i, *v)).unwrap_or((0, 0.0));
        if !(dist > 0.0) {
            break;
        }
        chosen.push(i);
        for (j, p) in points.iter().enumerate() {
            near[j] = near[j].min(d2(p, &points[i]));
        }
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maximin_spreads_points() {
        let pts: Vec<Vec<f64>> = (0..101).map(|i| vec![i as f64 / 100.0]).collect();
        let mut c = maximin(&pts, 3);
        c.sort();
        assert_eq!(c, vec![0, 50, 100]);
    }
}
