//! Where the points of a swimmer are and which of them are what (spec §2).
//!
//! Positions live in structure-of-arrays buffers: all swimmers back to back, each swimmer
//! `X_1 … X_{N_F}` (flagellum, tail end first) then `Y_0 … Y_{N_H−1}` (head). Indices in
//! code are 0-based: `X_k` is index `k − 1`, `Y_m` is index `N_F + m`.

use pisces_core::ModelError;
use std::f64::consts::PI;

/// Index layout of one swimmer: how many flagellum and head points, and where they sit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Flagellum points `N_F` (≥ 3).
    pub n_flagellum: usize,
    /// Head points `N_H` (even, ≥ 4).
    pub n_head: usize,
}

impl Layout {
    /// Checked layout: `N_F ≥ 3` (interior points for curvature), `N_H` even and ≥ 4
    /// (opposite springs, a point facing the flagellum and its two neighbours).
    pub fn new(n_flagellum: usize, n_head: usize) -> Result<Self, ModelError> {
        if n_flagellum < 3 {
            return Err(ModelError::config("N_F", format!("must be at least 3, got {n_flagellum}")));
        }
        if n_head < 4 || n_head % 2 != 0 {
            return Err(ModelError::config("N_H", format!("must be even and at least 4, got {n_head}")));
        }
        Ok(Layout { n_flagellum, n_head })
    }
    /// Points per swimmer, `N_F + N_H`.
    pub fn len(&self) -> usize {
        self.n_flagellum + self.n_head
    }
    /// Never true (a layout has at least 7 points); for clippy's `len` convention.
    pub fn is_empty(&self) -> bool {
        false
    }
    /// Index of `X_k` (1-based k, as in the spec).
    pub fn flagellum(&self, k: usize) -> usize {
        debug_assert!((1..=self.n_flagellum).contains(&k));
        k - 1
    }
    /// Index of `Y_m` (0-based m, as in the spec), m taken mod `N_H`.
    pub fn head(&self, m: usize) -> usize {
        self.n_flagellum + m % self.n_head
    }
    /// The head point facing the flagellum, `Y_{N_H/2}` (θ = π).
    pub fn head_front(&self) -> usize {
        self.head(self.n_head / 2)
    }
    /// Index of the free tail end `X_1`.
    pub fn tail_end(&self) -> usize {
        0
    }
    /// Index of the flagellum point joining the head, `X_{N_F}`.
    pub fn neck(&self) -> usize {
        self.n_flagellum - 1
    }
    /// Range of the head points within a swimmer.
    pub fn head_range(&self) -> std::ops::Range<usize> {
        self.n_flagellum..self.len()
    }
    /// Flagellum spacing `ds = 1/(N_F − 1)`, also the weight of every point's force.
    pub fn ds(&self) -> f64 {
        1.0 / (self.n_flagellum - 1) as f64
    }
    /// Angle between head points, `dθ = 2π/N_H`.
    pub fn dtheta(&self) -> f64 {
        2.0 * PI / self.n_head as f64
    }
}

/// The numbers that fix the initial shape of the swimmers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shape {
    pub layout: Layout,
    /// Head radius `H_r`.
    pub head_radius: f64,
    /// Gap between `X_{N_F}` and the head circle, `d_N`.
    pub neck_gap: f64,
    /// Number of swimmers.
    pub swimmers: usize,
    /// Separation `d` in y between consecutive swimmers.
    pub separation: f64,
    /// Position of swimmer 1's tail end `X_1`.
    pub origin: [f64; 2],
}

impl Shape {
    /// All points of all swimmers, at rest (straight flagellum along +x, head to its right),
    /// into SoA buffers (`x`, `y` resized to `swimmers · (N_F + N_H)`).
    pub fn initial_points(&self, x: &mut Vec<f64>, y: &mut Vec<f64>) {
        let l = self.layout;
        let n = l.len();
        x.clear();
        y.clear();
        x.resize(n * self.swimmers, 0.0);
        y.resize(n * self.swimmers, 0.0);
        let ds = l.ds();
        let dth = l.dtheta();
        for i in 0..self.swimmers {
            let ox = self.origin[0];
            let oy = self.origin[1] + i as f64 * self.separation;
            let base = i * n;
            for k in 0..l.n_flagellum {
                x[base + k] = ox + k as f64 * ds;
                y[base + k] = oy;
            }
            let neck_x = ox + (l.n_flagellum - 1) as f64 * ds;
            let cx = neck_x + self.head_radius + self.neck_gap;
            let cy = oy;
            for m in 0..l.n_head {
                let th = m as f64 * dth;
                x[base + l.head(m)] = cx + self.head_radius * th.cos();
                y[base + l.head(m)] = cy + self.head_radius * th.sin();
            }
        }
    }
}

/// Mean of the head points of one swimmer (`x`, `y` are that swimmer's slices).
pub fn head_centre(layout: &Layout, x: &[f64], y: &[f64]) -> [f64; 2] {
    let r = layout.head_range();
    let n = r.len() as f64;
    let sx: f64 = x[r.clone()].iter().sum();
    let sy: f64 = y[r].iter().sum();
    [sx / n, sy / n]
}

/// Length of the flagellum polyline `X_1 … X_{N_F}` of one swimmer.
pub fn flagellum_length(layout: &Layout, x: &[f64], y: &[f64]) -> f64 {
    let n = layout.n_flagellum;
    let (x, y) = (&x[..n], &y[..n]);
    let mut len = 0.0;
    for k in 1..n {
        let dx = x[k] - x[k - 1];
        let dy = y[k] - y[k - 1];
        len += (dx * dx + dy * dy).sqrt();
    }
    len
}
