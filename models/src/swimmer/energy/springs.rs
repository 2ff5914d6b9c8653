//! Hookean springs: `K (|P − Q| − L0)² / L0` per pair (spec §3).

use super::{EnergyTerm, Gradient, Points};

/// A set of springs of one stiffness, each with its own rest length.
#[derive(Debug, Clone)]
pub struct Springs {
    name: String,
    pairs: Vec<[usize; 2]>,
    rest: Vec<f64>,
    /// `1 / rest`.
    inv_rest: Vec<f64>,
    stiffness: f64,
    /// `Some(first)` when the springs join consecutive points `first, first + 1, …` (a
    /// chain: the flagellum), which takes a loop without index lookups.
    chain: Option<usize>,
}

impl Springs {
    /// Springs with given rest lengths (one per pair).
    pub fn new(name: impl Into<String>, pairs: Vec<[usize; 2]>, rest: Vec<f64>, stiffness: f64) -> Self {
        assert_eq!(pairs.len(), rest.len(), "one rest length per spring");
        let inv_rest = rest.iter().map(|l| 1.0 / l).collect();
        let chain = match pairs.first() {
            Some(&[a, _]) if pairs.iter().enumerate().all(|(k, &[i, j])| i == a + k && j == a + k + 1) => Some(a),
            _ => None,
        };
        Springs { name: name.into(), pairs, rest, inv_rest, stiffness, chain }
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
        // ∂E/∂P_i = 2K (l − L0)/L0 · (P_i − P_j)/l = 2K (1/L0 − 1/l) (P_i − P_j).
        let k2 = 2.0 * self.stiffness;
        if let Some(a) = self.chain {
            let m = self.pairs.len();
            let (x, y) = (&p.x[a..a + m + 1], &p.y[a..a + m + 1]);
            let (gx, gy) = (&mut g.x[a..a + m + 1], &mut g.y[a..a + m + 1]);
            let inv_rest = &self.inv_rest[..m];
            // Point k + 1 gets −= (spring k), then += (spring k + 1): the same operations in
            // the same order as updating gx in place, the open point carried in a register.
            let (mut g0x, mut g0y) = (gx[0], gy[0]);
            for k in 0..m {
                let (dx, dy) = (x[k] - x[k + 1], y[k] - y[k + 1]);
                let c = k2 * (inv_rest[k] - 1.0 / (dx * dx + dy * dy).sqrt());
                gx[k] = g0x + c * dx;
                gy[k] = g0y + c * dy;
                g0x = gx[k + 1] - c * dx;
                g0y = gy[k + 1] - c * dy;
            }
            (gx[m], gy[m]) = (g0x, g0y);
            return;
        }
        for (&[i, j], &inv_l0) in self.pairs.iter().zip(&self.inv_rest) {
            let (dx, dy) = (p.x[i] - p.x[j], p.y[i] - p.y[j]);
            let c = k2 * (inv_l0 - 1.0 / (dx * dx + dy * dy).sqrt());
            g.add(i, c * dx, c * dy);
            g.add(j, -c * dx, -c * dy);
        }
    }
}
