//! Neck angle: `K_NA · ds · (z1 · z2 / (L1 L2))²`, the squared cosine (at rest lengths)
//! of the angle between `z1 = Y_h − X_N` and `z2 = Y_{h+1} − Y_{h−1}` (spec §3).

use super::{EnergyTerm, Gradient, Points};

/// Penalty on the cosine of the angle between two point differences.
#[derive(Debug, Clone)]
pub struct NeckAngle {
    /// `z1 = P[z1[1]] − P[z1[0]]`.
    z1: [usize; 2],
    /// `z2 = P[z2[1]] − P[z2[0]]`.
    z2: [usize; 2],
    /// `weight / (L1 L2)²`.
    w: f64,
}

impl NeckAngle {
    /// `E = weight · (z1 · z2)² / (L1 L2)²` with `L1, L2` the lengths in `rest`.
    pub fn at_rest(z1: [usize; 2], z2: [usize; 2], weight: f64, rest: Points<'_>) -> Self {
        let len = |[a, b]: [usize; 2]| (rest.x[b] - rest.x[a]).hypot(rest.y[b] - rest.y[a]);
        let l12 = len(z1) * len(z2);
        NeckAngle { z1, z2, w: weight / (l12 * l12) }
    }
}

impl EnergyTerm for NeckAngle {
    fn name(&self) -> &str {
        "neck_angle"
    }

    fn energy(&self, p: Points<'_>, _t: f64) -> f64 {
        let [a, b] = self.z1;
        let [c, d] = self.z2;
        let dot = (p.x[b] - p.x[a]) * (p.x[d] - p.x[c]) + (p.y[b] - p.y[a]) * (p.y[d] - p.y[c]);
        self.w * dot * dot
    }

    fn add_gradient(&self, p: Points<'_>, _t: f64, g: &mut Gradient<'_>) {
        let [a, b] = self.z1;
        let [c, d] = self.z2;
        let (z1x, z1y) = (p.x[b] - p.x[a], p.y[b] - p.y[a]);
        let (z2x, z2y) = (p.x[d] - p.x[c], p.y[d] - p.y[c]);
        let s = 2.0 * self.w * (z1x * z2x + z1y * z2y);
        g.add(b, s * z2x, s * z2y);
        g.add(a, -s * z2x, -s * z2y);
        g.add(d, s * z1x, s * z1y);
        g.add(c, -s * z1x, -s * z1y);
    }
}
