//! Hookean springs: `K (|P − Q| − L0)² / L0` per pair (spec §3).

use super::{EnergyTerm, Gradient, Points};

/// A set of springs of one stiffness, each with its own rest length.
#[derive(Debug, Clone)]
pub struct Springs {
    name: String,
    pairs: Vec<[usize; 2]>,
    rest: Vec<f64>,
    stiffness: f64,
}

impl Springs {
    /// Springs with given rest lengths (one per pair).
    pub fn new(name: impl Into<String>, pairs: Vec<[usize; 2]>, rest: Vec<f64>, stiffness: f64) -> Self {
        assert_eq!(pairs.len(), rest.len(), "one rest length per spring");
        Springs { name: name.into(), pairs, rest, stiffness }
    }
    /// Springs whose rest lengths are the distances in `rest` (the initial shape).
    pub fn at_rest(name: impl Into<String>, pairs: Vec<[usize; 2]>, stiffness: f64, rest: Points<'_>) -> Self {
        let lengths = pairs.iter().map(|&[i, j]| (rest.x[i] - rest.x[j]).hypot(rest.y[i] - rest.y[j])).collect();
        Springs::new(name, pairs, lengths, stiffness)
    }
    /// The springs' pairs.
    pub fn pairs(&self) -> &[[usize; 2]] {
        &self.pairs
    }
    /// The springs' rest lengths.
    pub fn rest_lengths(&self) -> &[f64] {
        &self.rest
    }
}

impl EnergyTerm for Springs {
    fn name(&self) -> &str {
        &self.name
    }

    fn energy(&self, p: Points<'_>, _t: f64) -> f64 {
        let mut e = 0.0;
        for (&[i, j], &l0) in self.pairs.iter().zip(&self.rest) {
            let l = (p.x[i] - p.x[j]).hypot(p.y[i] - p.y[j]);
            e += (l - l0) * (l - l0) / l0;
        }
        self.stiffness * e
    }

    fn add_gradient(&self, p: Points<'_>, _t: f64, g: &mut Gradient<'_>) {
        let k2 = 2.0 * self.stiffness;
        for (&[i, j], &l0) in self.pairs.iter().zip(&self.rest) {
            let (dx, dy) = (p.x[i] - p.x[j], p.y[i] - p.y[j]);
            let l = (dx * dx + dy * dy).sqrt();
            // ∂E/∂P_i = 2K (l − L0)/L0 · (P_i − P_j)/l.
            let c = k2 * (l - l0) / (l0 * l);
            g.add(i, c * dx, c * dy);
            g.add(j, -c * dx, -c * dy);
        }
    }
}
