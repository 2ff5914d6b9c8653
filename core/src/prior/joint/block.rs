//! A prior made of independent blocks, each over a subset of the parameters.

use super::mvn::{Mixture, Mvn};
use crate::Error;
use crate::prior::{Prior, Univariate};
use crate::rng::Stream;

/// The density of one block.
#[derive(Debug, Clone)]
pub(super) enum Block {
    Univariate(Univariate),
    Normal(Mvn),
    Mixture(Mixture),
}

impl Block {
    fn ln_pdf(&self, x: &[f64]) -> f64 {
        match self {
            Block::Univariate(u) => u.ln_pdf(x[0]),
            Block::Normal(m) => m.ln_pdf(x),
            Block::Mixture(m) => m.ln_pdf(x),
        }
    }
    fn sample(&self, rng: &mut Stream) -> Vec<f64> {
        match self {
            Block::Univariate(u) => vec![u.sample(rng)],
            Block::Normal(m) => m.sample(rng),
            Block::Mixture(m) => m.sample(rng),
        }
    }
    fn in_support(&self, x: &[f64]) -> bool {
        match self {
            Block::Univariate(u) => u.in_support(x[0]),
            Block::Normal(_) | Block::Mixture(_) => x.iter().all(|v| v.is_finite()),
        }
    }
}

/// A block as built from its table `[prior.KEY]`, over the parameters `params`.
#[derive(Debug)]
pub(super) struct Piece {
    pub key: String,
    pub params: Vec<String>,
    pub block: Block,
}

/// A product of independent blocks (one-dimensional families, joint priors) covering every
/// parameter exactly once.
#[derive(Debug, Clone)]
pub struct BlockPrior {
    names: Vec<String>,
    /// The blocks in draw order (by the first of their coordinates), with their coordinates.
    blocks: Vec<(Vec<usize>, Block)>,
    /// For each coordinate, the index of its block.
    block_of: Vec<usize>,
}

impl BlockPrior {
    /// The prior over `names` of `pieces`, refused unless they cover each parameter once.
    pub(super) fn new(names: &[String], pieces: Vec<Piece>) -> Result<Self, Error> {
        cover(names, &pieces)?;
        let mut blocks: Vec<(Vec<usize>, Block)> =
            pieces.into_iter().map(|p| (p.params.iter().map(|q| index(names, q)).collect(), p.block)).collect();
        blocks.sort_by_key(|(c, _)| c.iter().copied().min());
        let mut block_of = vec![0; names.len()];
        for (b, (coords, _)) in blocks.iter().enumerate() {
            coords.iter().for_each(|&i| block_of[i] = b);
        }
        Ok(BlockPrior { names: names.to_vec(), blocks, block_of })
    }

    fn block_ln_pdf(&self, b: usize, x: &[f64]) -> f64 {
        let (coords, block) = &self.blocks[b];
        block.ln_pdf(&coords.iter().map(|&i| x[i]).collect::<Vec<_>>())
    }
}

fn index(names: &[String], p: &str) -> usize {
    names.iter().position(|n| n == p).expect("checked: a parameter of the problem")
}

/// Refused unless each parameter is covered by exactly one piece.
fn cover(names: &[String], pieces: &[Piece]) -> Result<(), Error> {
    let mut owner: Vec<Option<&str>> = vec![None; names.len()];
    for p in pieces {
        for q in &p.params {
            let i = index(names, q);
            if let Some(other) = owner[i] {
                let reason = if other == p.key {
                    format!("`{q}` is listed twice")
                } else {
                    format!("`{q}` has two priors: [prior.{other}] and [prior.{}]", p.key)
                };
                return Err(Error::config(format!("prior.{}", p.key), reason));
            }
            owner[i] = Some(&p.key);
        }
    }
    if let Some(i) = owner.iter().position(Option::is_none) {
        let x = &names[i];
        return Err(Error::config(
            format!("prior.{x}"),
            format!("no prior for `{x}`: give it a [prior.{x}] table or list it in a joint prior"),
        ));
    }
    Ok(())
}

impl Prior for BlockPrior {
    fn names(&self) -> &[String] {
        &self.names
    }
    fn ln_pdf(&self, x: &[f64]) -> f64 {
        if x.len() != self.names.len() {
            return f64::NEG_INFINITY;
        }
        (0..self.blocks.len()).map(|b| self.block_ln_pdf(b, x)).sum()
    }
    fn sample(&self, rng: &mut Stream) -> Vec<f64> {
        let mut x = vec![f64::NAN; self.names.len()];
        for (coords, block) in &self.blocks {
            coords.iter().zip(block.sample(rng)).for_each(|(&i, v)| x[i] = v);
        }
        x
    }
    fn in_support(&self, x: &[f64]) -> bool {
        x.len() == self.names.len()
            && self.blocks.iter().all(|(c, b)| b.in_support(&c.iter().map(|&i| x[i]).collect::<Vec<_>>()))
    }
    fn offending(&self, x: &[f64]) -> Option<usize> {
        if x.len() != self.names.len() {
            return x.iter().position(|v| !v.is_finite());
        }
        let bad = |i: usize| !(x[i].is_finite() && self.block_ln_pdf(self.block_of[i], x).is_finite());
        (0..x.len()).find(|&i| bad(i))
    }
}
