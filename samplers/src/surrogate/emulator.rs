//! The emulator: kriging over normalised model parameters, rebuilt from the state's
//! training set or refitted after it grew.

use super::gp::Kriging;
use super::{SurrogateState, SurrogateTmcmc};
use crate::sampler::SamplerError;
use pisces_core::Posterior;
use pisces_core::batch::par_map;

/// The emulator: kriging over normalised model parameters.
pub(super) struct Emulator {
    pub(super) gp: Kriging,
    center: Vec<f64>,
    scale: Vec<f64>,
    n_model: usize,
    n_out: usize,
}

impl Emulator {
    fn new(gp: Kriging, post: &Posterior, st: &SurrogateState) -> Emulator {
        Emulator {
            gp,
            center: st.center.clone(),
            scale: st.scale.clone(),
            n_model: post.n_model(),
            n_out: post.n_outputs(),
        }
    }

    pub(super) fn norm(&self, m: &[f64]) -> Vec<f64> {
        normalise(m, &self.center, &self.scale)
    }

    pub(super) fn ln_likelihood(&self, post: &Posterior, theta: &[f64]) -> f64 {
        let (m, rest) = theta.split_at(self.n_model);
        let mut out = vec![0.0; self.n_out];
        self.gp.mean_into(&self.norm(m), &mut out);
        post.ln_likelihood_given(&out, rest)
    }

    /// ln L and its error bound.
    fn ln_likelihood_and_error(&self, post: &Posterior, theta: &[f64]) -> (f64, f64) {
        let (m, rest) = theta.split_at(self.n_model);
        let (mean, sd) = self.gp.predict(&self.norm(m));
        let ll = post.ln_likelihood_given(&mean, rest);
        let err = if ll.is_finite() { post.ln_likelihood_error(&mean, &sd, rest) } else { 0.0 };
        (ll, err)
    }
}

/// Model parameters `m` in the emulator's inputs: (m − center)/scale.
pub(super) fn normalise(m: &[f64], center: &[f64], scale: &[f64]) -> Vec<f64> {
    m.iter().zip(center).zip(scale).map(|((x, c), s)| (x - c) / s).collect()
}

fn emulator_error(what: &str) -> SamplerError {
    SamplerError::Failed(format!(
        "surrogate: the emulator cannot be fitted ({what}): its correlation matrix is singular even with the largest nugget"
    ))
}

impl SurrogateTmcmc {
    /// The emulator of the state's training set at its fitted lengths.
    pub(super) fn build(&self, post: &Posterior, st: &SurrogateState) -> Result<Emulator, SamplerError> {
        let xs: Vec<Vec<f64>> = st.train_x.iter().map(|m| normalise(m, &st.center, &st.scale)).collect();
        let gp = Kriging::with_hyper(self.options.kernel, &xs, &st.train_y, &st.hyper)
            .ok_or_else(|| emulator_error("rebuilding"))?;
        Ok(Emulator::new(gp, post, st))
    }

    /// Refit the lengths (from the previous ones) after the training set grew, and return
    /// the emulator at them (the same bits [`build`](Self::build) gives from the state).
    pub(super) fn refit(&self, post: &Posterior, st: &mut SurrogateState) -> Result<Emulator, SamplerError> {
        let xs: Vec<Vec<f64>> = st.train_x.iter().map(|m| normalise(m, &st.center, &st.scale)).collect();
        let start = (!st.hyper.is_empty()).then_some(st.hyper.as_slice());
        let (gp, h) =
            Kriging::fit(self.options.kernel, &xs, &st.train_y, start).ok_or_else(|| emulator_error("fitting"))?;
        st.hyper = h;
        Ok(Emulator::new(gp, post, st))
    }

    /// Emulated ln L and error bound at every sample (parallel, in order).
    pub(super) fn predict_all(&self, post: &Posterior, emu: &Emulator, samples: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>) {
        par_map(samples.len(), |i| emu.ln_likelihood_and_error(post, &samples[i])).into_iter().unzip()
    }
}
