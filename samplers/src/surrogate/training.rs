//! The training set: exact model runs, the successes joining it and the failures never
//! picked again.

use super::{SurrogateState, SurrogateTmcmc};
use crate::sampler::Progress;
use pisces_core::Posterior;
use std::collections::BTreeSet;

/// The bits of model parameters: the identity of an exact run.
pub(super) fn key(m: &[f64]) -> Vec<u64> {
    m.iter().map(|v| v.to_bits()).collect()
}

/// The outputs of exact runs, in order (`None`: the run failed).
pub(super) type Outputs = Vec<Option<Vec<f64>>>;

/// Exact model runs at these model parameters, one batch, in order (`None`: failed).
pub(super) fn exact_runs(post: &Posterior, xs: &[Vec<f64>], progress: &dyn Progress) -> Outputs {
    post.model_outputs_batch(xs, &|| progress.advance(1))
}

impl SurrogateTmcmc {
    /// Exact runs at these model parameters (in parallel, in order); successes join the
    /// training set. Returns (runs, failures).
    pub(super) fn train_on(
        &self,
        post: &Posterior,
        st: &mut SurrogateState,
        xs: Vec<Vec<f64>>,
        progress: &dyn Progress,
    ) -> (u64, u64) {
        let outs = exact_runs(post, &xs, progress);
        let mut failures = 0;
        for (m, o) in xs.into_iter().zip(outs) {
            match o {
                Some(y) => {
                    st.train_x.push(m);
                    st.train_y.push(y);
                }
                None => {
                    failures += 1;
                    st.failed_x.push(m);
                }
            }
        }
        (st.train_x.len() as u64, failures)
    }
}

/// A rejected correction's exact runs join the training set (those not in it already);
/// its failed runs are remembered as failures.
pub(super) fn learn_from(st: &mut SurrogateState, runs: Vec<Vec<f64>>, outs: Outputs) {
    let known: BTreeSet<Vec<u64>> = st.train_x.iter().map(|x| key(x)).collect();
    for (x, o) in runs.into_iter().zip(outs) {
        match o {
            Some(y) if !known.contains(&key(&x)) => {
                st.train_x.push(x);
                st.train_y.push(y);
            }
            Some(_) => {}
            None => st.failed_x.push(x),
        }
    }
}
