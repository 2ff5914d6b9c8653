//! The fluid kernel: regularized 2-D Brinkmanlets (spec §1, `docs/kernel.md`).
//!
//! `Brinkmanlet::new(alpha, delta)` validates and builds the kernel for one (α, δ);
//! `FluidKernel::velocities` is the hot loop of the swimmer model.

mod bessel;
pub mod exact;
mod fast;
pub mod table;

use fast::Path;
use table::Table;

use pisces_core::ModelError;

/// Which implementation of the pair loop runs: every path gives the same bits for finite
/// input (docs/performance.md, "One result on every path"), so the choice is one of speed
/// only. `Auto` (the default) is the fastest path this CPU has, detected once per process;
/// the others are for tests and benchmarks (`pisces simulate --code-path`, the benches'
/// `--path`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CodePath {
    #[default]
    Auto,
    Scalar,
    Avx2,
    Avx512,
}

impl CodePath {
    /// Every path, `Auto` first.
    pub const ALL: [CodePath; 4] = [CodePath::Auto, CodePath::Scalar, CodePath::Avx2, CodePath::Avx512];

    /// The path's name: "auto", "scalar", "avx2", "avx512".
    pub fn name(self) -> &'static str {
        match self {
            CodePath::Auto => "auto",
            CodePath::Scalar => "scalar",
            CodePath::Avx2 => "avx2",
            CodePath::Avx512 => "avx512",
        }
    }

    /// Whether this CPU has every feature the path's loop is compiled for (`Auto` and
    /// `Scalar` always).
    pub fn available(self) -> bool {
        self.resolve().is_some()
    }

    /// The names of the paths this CPU has, `auto` first.
    pub fn available_names() -> Vec<&'static str> {
        CodePath::ALL.iter().filter(|p| p.available()).map(|p| p.name()).collect()
    }

    fn resolve(self) -> Option<Path> {
        match self {
            CodePath::Auto => Some(Path::detect()),
            other => Path::named(other.name()),
        }
    }
}

impl std::fmt::Display for CodePath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for CodePath {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        CodePath::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("unknown code path `{s}` (auto, scalar, avx2, avx512)"))
    }
}

/// A 2-D fluid: velocity (and pressure) of regularized point forces. Forces passed in are
/// already multiplied by the quadrature weight ds. Points are structure-of-arrays.
///
/// A fluid law implements the two coefficient functions; the pair sums (velocities,
/// pressure) are provided from them, and a kernel may override them with faster paths.
pub trait FluidKernel: Send + Sync + std::fmt::Debug {
    /// Radial coefficients (H1(r), H2(r)) of S(x) = H1(|x|) I + H2(|x|) x xᵀ.
    fn coefficients(&self, r: f64) -> (f64, f64);
    /// Pressure coefficient G'(r)/r at s = r²: p(x) = Σ_j G'(r)/r · (f_j · (x − X_j)).
    fn pressure_coefficient(&self, s: f64) -> f64;
    /// u_i = Σ_j S(x_i − x_j) f_j for every point i, self term j = i included; overwrites u, v.
    fn velocities(&self, x: &[f64], y: &[f64], fx: &[f64], fy: &[f64], u: &mut [f64], v: &mut [f64]) {
        pair_velocities(self, x, y, x, y, fx, fy, u, v)
    }
    /// Velocity at target points (tx, ty) from sources (x, y) with forces (fx, fy); overwrites u, v.
    #[allow(clippy::too_many_arguments)]
    fn velocities_at(
        &self,
        tx: &[f64],
        ty: &[f64],
        x: &[f64],
        y: &[f64],
        fx: &[f64],
        fy: &[f64],
        u: &mut [f64],
        v: &mut [f64],
    ) {
        pair_velocities(self, tx, ty, x, y, fx, fy, u, v)
    }
    /// Run the pair loops on `path` (for tests and benchmarks). False, and nothing changed,
    /// when this kernel or this CPU lacks it. A kernel with one loop (the provided
    /// default) has only the scalar path.
    fn set_code_path(&mut self, path: CodePath) -> bool {
        matches!(path, CodePath::Auto | CodePath::Scalar)
    }
    /// The code path of the pair loops in use: "scalar", "avx2" or "avx512".
    fn code_path(&self) -> &'static str {
        "scalar"
    }
    /// Pressure at targets (tx, ty) from sources (x, y) with forces (fx, fy); overwrites p.
    #[allow(clippy::too_many_arguments)]
    fn pressure_at(&self, tx: &[f64], ty: &[f64], x: &[f64], y: &[f64], fx: &[f64], fy: &[f64], p: &mut [f64]) {
        check_lengths(tx.len(), &[ty.len(), p.len()]);
        check_lengths(x.len(), &[y.len(), fx.len(), fy.len()]);
        for i in 0..tx.len() {
            let mut acc = 0.0;
            for j in 0..x.len() {
                let dx = tx[i] - x[j];
                let dy = ty[i] - y[j];
                acc += self.pressure_coefficient(dx * dx + dy * dy) * (fx[j] * dx + fy[j] * dy);
            }
            p[i] = acc;
        }
    }
}

fn check_lengths(n: usize, lens: &[usize]) {
    for &l in lens {
        assert_eq!(l, n, "fluid kernel: slice lengths differ");
    }
}

/// G'(r)/r at s = r² for the blob φ_δ: G'(r) = (1 − δ³/R³)/(2π r), R² = r²+δ²
/// (independent of α), finite at r = 0 (limit 3/(4π δ²)).
#[inline(always)]
fn blob_pressure(delta: f64, s: f64) -> f64 {
    let inv_d2 = 1.0 / (delta * delta);
    let q = s * inv_d2;
    if q > 1e-300 {
        -(-1.5 * q.ln_1p()).exp_m1() / (2.0 * std::f64::consts::PI * s)
    } else {
        1.5 * inv_d2 / (2.0 * std::f64::consts::PI)
    }
}

/// Scalar velocities of `k` from its coefficients, every target against every source (the
/// provided [`FluidKernel::velocities_at`], and the fallback of overriding kernels).
#[allow(clippy::too_many_arguments)]
fn pair_velocities<K: FluidKernel + ?Sized>(
    k: &K,
    tx: &[f64],
    ty: &[f64],
    x: &[f64],
    y: &[f64],
    fx: &[f64],
    fy: &[f64],
    u: &mut [f64],
    v: &mut [f64],
) {
    check_lengths(tx.len(), &[ty.len(), u.len(), v.len()]);
    check_lengths(x.len(), &[y.len(), fx.len(), fy.len()]);
    for i in 0..tx.len() {
        let (mut ui, mut vi) = (0.0, 0.0);
        for j in 0..x.len() {
            let dx = tx[i] - x[j];
            let dy = ty[i] - y[j];
            let (h1, h2) = k.coefficients((dx * dx + dy * dy).sqrt());
            let fd = fx[j] * dx + fy[j] * dy;
            ui += h1 * fx[j] + h2 * fd * dx;
            vi += h1 * fy[j] + h2 * fd * dy;
        }
        u[i] = ui;
        v[i] = vi;
    }
}

fn validate(alpha: f64, delta: f64) -> Result<(), ModelError> {
    if !alpha.is_finite() || !(0.0..=1e3).contains(&alpha) {
        return Err(ModelError::config("alpha", format!("must be finite and in [0, 1000], got {alpha}")));
    }
    if !delta.is_finite() || !(delta > 0.0 && delta <= 1.0) {
        return Err(ModelError::config("delta", format!("must be in (0, 1], got {delta}")));
    }
    Ok(())
}

/// The closed-form regularized Stokeslet (α = 0, spec §1), blob φ_δ.
#[derive(Debug, Clone)]
pub struct Stokeslet {
    delta: f64,
}

impl Stokeslet {
    /// Validates δ ∈ (0, 1].
    pub fn new(delta: f64) -> Result<Self, ModelError> {
        validate(0.0, delta)?;
        Ok(Stokeslet { delta })
    }
    pub fn delta(&self) -> f64 {
        self.delta
    }
}

impl FluidKernel for Stokeslet {
    fn coefficients(&self, r: f64) -> (f64, f64) {
        exact::stokes(self.delta, r)
    }
    fn pressure_coefficient(&self, s: f64) -> f64 {
        blob_pressure(self.delta, s)
    }
}

/// The regularized Brinkmanlet with blob φ_δ(r) = 3δ³/(2π(r²+δ²)^{5/2}); alpha = 0 gives
/// the regularized Stokeslet. H1 has its α → 0 divergent constant removed
/// ([`exact::h1_shift`]), so it is continuous in α and equals the Stokeslet's at α = 0.
///
/// Built once per (α, δ): a piecewise-polynomial table of H1, H2 in s = r² (relative error
/// ~1e-13 of the local variation) for s < 2^21 (r < 1448); beyond that the slow exact
/// evaluation. The pair loop's code path is detected once per process (`fast::Path`;
/// [`FluidKernel::set_code_path`] picks another).
#[derive(Debug, Clone)]
pub struct Brinkmanlet {
    alpha: f64,
    delta: f64,
    table: Table,
    path: Path,
}

impl Brinkmanlet {
    /// Validates (alpha finite in [0, 1e3], delta in (0, 1]) and sets the kernel up (~1 ms).
    pub fn new(alpha: f64, delta: f64) -> Result<Self, ModelError> {
        validate(alpha, delta)?;
        Ok(Brinkmanlet { alpha, delta, table: Table::new(alpha, delta), path: Path::detect() })
    }
    pub fn alpha(&self) -> f64 {
        self.alpha
    }
    pub fn delta(&self) -> f64 {
        self.delta
    }
    /// Slow exact (H1, H2) at r (adaptive quadrature; α < 1e-20: closed form). For checks.
    pub fn coefficients_exact(&self, r: f64) -> (f64, f64) {
        if self.alpha < exact::ALPHA_STOKES {
            return exact::stokes(self.delta, r);
        }
        exact::Exact::new(self.alpha, self.delta).coefficients(r)
    }
    /// (H1, H2) beyond the table (s ≥ 2^21, r ≥ 1448): exact evaluation.
    fn far(&self, r: f64) -> (f64, f64) {
        if !r.is_finite() {
            return (f64::NAN, f64::NAN);
        }
        if self.alpha < exact::ALPHA_STOKES {
            return exact::stokes(self.delta, r);
        }
        let (as_, cs) = exact::radial_integrals(self.alpha, self.delta, r);
        let (h1, h2) = exact::combine(self.alpha, self.delta, r, as_, cs);
        (h1 + exact::h1_shift(self.alpha), h2)
    }
    /// True when every pair distance of the points is inside the table (or a NaN is there,
    /// which then propagates through the fast path).
    fn in_table(&self, xs: &[&[f64]], ys: &[&[f64]]) -> bool {
        let ([x0, x1], [y0, y1]) = (bounds(xs), bounds(ys));
        let d2 = (x1 - x0) * (x1 - x0) + (y1 - y0) * (y1 - y0);
        !(d2 >= 0.999 * self.table.s_max())
    }
}

/// The least and greatest number in the slices (NaNs ignored, as `f64::min` and `max` do;
/// ±∞ when there is none). Eight independent lanes of compare-and-select, so the compiler
/// vectorises it to `minpd`/`maxpd` (one serial `f64::min` chain, with its NaN handling, was
/// 6 % of a swimmer step). Min and max of a set do not depend on the order they are taken
/// in, so the numbers are those of one chain (at most a zero's sign may differ, which
/// cannot change the box's extent).
fn bounds(slices: &[&[f64]]) -> [f64; 2] {
    const L: usize = 8;
    let (mut lo, mut hi) = ([f64::INFINITY; L], [f64::NEG_INFINITY; L]);
    // `v < lo` is false for a NaN v, so a NaN is skipped, and lo and hi never hold one.
    let mut take = |l: usize, v: f64| {
        lo[l] = if v < lo[l] { v } else { lo[l] };
        hi[l] = if v > hi[l] { v } else { hi[l] };
    };
    for s in slices {
        let mut chunks = s.chunks_exact(L);
        for c in &mut chunks {
            for (l, &v) in c.iter().enumerate() {
                take(l, v);
            }
        }
        for (l, &v) in chunks.remainder().iter().enumerate() {
            take(l, v);
        }
    }
    [lo.into_iter().fold(f64::INFINITY, f64::min), hi.into_iter().fold(f64::NEG_INFINITY, f64::max)]
}

impl FluidKernel for Brinkmanlet {
    fn coefficients(&self, r: f64) -> (f64, f64) {
        let s = r * r;
        if s < self.table.s_max() {
            let (h1, h2) = self.table.eval(s);
            (h1 + self.table.h1_const, h2)
        } else {
            self.far(r)
        }
    }
    fn pressure_coefficient(&self, s: f64) -> f64 {
        blob_pressure(self.delta, s)
    }
    fn set_code_path(&mut self, path: CodePath) -> bool {
        match path.resolve() {
            Some(p) => {
                self.path = p;
                true
            }
            None => false,
        }
    }
    fn code_path(&self) -> &'static str {
        self.path.name()
    }
    fn velocities(&self, x: &[f64], y: &[f64], fx: &[f64], fy: &[f64], u: &mut [f64], v: &mut [f64]) {
        let n = x.len();
        check_lengths(n, &[y.len(), fx.len(), fy.len(), u.len(), v.len()]);
        if n == 0 {
            return;
        }
        if !self.in_table(&[x], &[y]) {
            return pair_velocities(self, x, y, x, y, fx, fy, u, v);
        }
        fast::with_scratch(n, |mut sc| {
            sc.x[..n].copy_from_slice(x);
            sc.y[..n].copy_from_slice(y);
            sc.fx[..n].copy_from_slice(fx);
            sc.fy[..n].copy_from_slice(fy);
            let (xl, yl) = (x[n - 1], y[n - 1]);
            sc.x[n..].fill(xl);
            sc.y[n..].fill(yl);
            fast::velocities_sym(self.path, &self.table, n, &mut sc);
            let c = self.table.h1_const;
            let (cu, cv) = if c != 0.0 {
                // the two sums of `Iterator::sum` (from −0.0, in order) in one pass
                let (mut sx, mut sy) = (-0.0f64, -0.0f64);
                for (a, b) in fx.iter().zip(fy) {
                    sx += a;
                    sy += b;
                }
                (c * sx, c * sy)
            } else {
                (0.0, 0.0)
            };
            for i in 0..n {
                u[i] = sc.u[i] + cu;
                v[i] = sc.v[i] + cv;
            }
        })
    }
    fn velocities_at(
        &self,
        tx: &[f64],
        ty: &[f64],
        x: &[f64],
        y: &[f64],
        fx: &[f64],
        fy: &[f64],
        u: &mut [f64],
        v: &mut [f64],
    ) {
        let n = x.len();
        check_lengths(tx.len(), &[ty.len(), u.len(), v.len()]);
        check_lengths(n, &[y.len(), fx.len(), fy.len()]);
        if !self.in_table(&[x, tx], &[y, ty]) {
            return pair_velocities(self, tx, ty, x, y, fx, fy, u, v);
        }
        fast::with_scratch(n, |sc| {
            sc.x[..n].copy_from_slice(x);
            sc.y[..n].copy_from_slice(y);
            sc.fx[..n].copy_from_slice(fx);
            sc.fy[..n].copy_from_slice(fy);
            if n > 0 {
                let (xl, yl) = (x[n - 1], y[n - 1]);
                sc.x[n..].fill(xl);
                sc.y[n..].fill(yl);
            }
            fast::velocities_targets(self.path, &self.table, tx, ty, n, &sc, u, v);
            let c = self.table.h1_const;
            if c != 0.0 {
                let (cu, cv) = (c * fx.iter().sum::<f64>(), c * fy.iter().sum::<f64>());
                for i in 0..tx.len() {
                    u[i] += cu;
                    v[i] += cv;
                }
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::bounds;

    /// The eight-lane bounds are those of one `min`/`max` chain, NaNs and infinities included.
    #[test]
    fn bounds_are_those_of_one_chain() {
        let chain = |slices: &[&[f64]]| {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for v in slices.iter().flat_map(|s| s.iter()) {
                (lo, hi) = (lo.min(*v), hi.max(*v));
            }
            [lo, hi]
        };
        let mut seed = 7u64;
        let mut next = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 10.0
        };
        for n in [0usize, 1, 7, 8, 9, 17, 74, 148] {
            let a: Vec<f64> = (0..n).map(|_| next()).collect();
            let b: Vec<f64> = (0..n / 2 + 3).map(|_| next()).collect();
            let [lo, hi] = bounds(&[&a, &b]);
            assert_eq!([lo.to_bits(), hi.to_bits()], chain(&[&a, &b]).map(f64::to_bits), "n = {n}");
            assert!(lo < hi);
        }
        let odd = [f64::NAN, 3.0, f64::NAN, -1.0, 0.0, f64::NAN, 2.0, 5.0, f64::NAN, -4.0];
        assert_eq!(bounds(&[&odd]), [-4.0, 5.0]);
        assert_eq!(bounds(&[&[f64::NAN; 9]]), [f64::INFINITY, f64::NEG_INFINITY]);
        assert_eq!(bounds(&[&[1.0, f64::NEG_INFINITY, 2.0]]), [f64::NEG_INFINITY, 2.0]);
        assert_eq!(bounds(&[]), [f64::INFINITY, f64::NEG_INFINITY]);
    }
}
