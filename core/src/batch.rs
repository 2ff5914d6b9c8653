//! Parallel evaluation of many parameter vectors (rayon); results are in input order,
//! so they do not depend on the number of threads.

use crate::Posterior;
use rayon::prelude::*;

/// Log-likelihoods of every θ, in parallel.
pub fn ln_likelihoods(post: &Posterior, thetas: &[Vec<f64>]) -> Vec<f64> {
    thetas.par_iter().map(|t| post.ln_likelihood(t)).collect()
}

/// `f(i)` for i in 0..n, in parallel, collected in index order.
pub fn par_map<T: Send, F: Fn(usize) -> T + Sync + Send>(n: usize, f: F) -> Vec<T> {
    (0..n).into_par_iter().map(f).collect()
}
