//! The row-by-row AVX2 pair loop that the lane-for-lane mirror of the tiled AVX-512 loop
//! replaced in `fast.rs` (the `avx2-rows` path of docs/performance.md), kept here, outside
//! the library, only as the baseline to time against: row by row in chunks of 4 reading
//! zero-force padding past the end, u_i in a register, u_j through memory, the 8
//! coefficients of a chunk gathered, one Horner chain with derivative. Its last bits differ
//! from the library's paths (another summation order and polynomial evaluation).
//!
//! [`OldAvx2`] is a [`FluidKernel`] (for the swimmer bench's whole runs) for point sets
//! whose pair distances are all inside the table.

#![allow(dead_code)]

use pisces_models::swimmer::kernel::table::{HALF, NC, SHIFT, STRIDE, Table};
use pisces_models::swimmer::kernel::{Brinkmanlet, FluidKernel};

/// Padding (in points) the buffers carry past n: one chunk.
const PAD: usize = 4;
/// Largest n on the stack.
const STACK: usize = 512;

/// The old AVX2 loop for one (α, δ) (the library's kernel answers everything but
/// `velocities`).
#[derive(Debug)]
pub struct OldAvx2 {
    tab: Table,
    lib: Brinkmanlet,
}

impl OldAvx2 {
    /// The loop for one (α, δ); `None` when this CPU lacks avx2 or fma.
    pub fn new(alpha: f64, delta: f64) -> Option<OldAvx2> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            return Some(OldAvx2 { tab: Table::new(alpha, delta), lib: Brinkmanlet::new(alpha, delta).ok()? });
        }
        let _ = (alpha, delta);
        None
    }
}

impl FluidKernel for OldAvx2 {
    fn coefficients(&self, r: f64) -> (f64, f64) {
        self.lib.coefficients(r)
    }
    fn pressure_coefficient(&self, s: f64) -> f64 {
        self.lib.pressure_coefficient(s)
    }
    fn code_path(&self) -> &'static str {
        "avx2-rows"
    }
    fn velocities(&self, x: &[f64], y: &[f64], fx: &[f64], fy: &[f64], u: &mut [f64], v: &mut [f64]) {
        let n = x.len();
        assert!(n > 0 && n + PAD <= STACK && [y.len(), fx.len(), fy.len(), u.len(), v.len()].iter().all(|&l| l == n));
        let span = |p: &[f64]| p.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &q| (a.min(q), b.max(q)));
        let ((x0, x1), (y0, y1)) = (span(x), span(y));
        assert!((x1 - x0).powi(2) + (y1 - y0).powi(2) < self.tab.s_max(), "a pair distance lies beyond the table");
        let mut b = [[0.0f64; STACK]; 6];
        b[0][..n].copy_from_slice(x);
        b[1][..n].copy_from_slice(y);
        b[2][..n].copy_from_slice(fx);
        b[3][..n].copy_from_slice(fy);
        let [bx, by, bfx, bfy, bu, bv] = &mut b;
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `new` checked avx2 and fma; every buffer holds n + PAD values with zero
        // forces past n, and every pair distance is inside the table (asserted above).
        unsafe {
            x86::sym_avx2(&self.tab, n, [&*bx, &*by, &*bfx, &*bfy], [&mut *bu, &mut *bv])
        };
        let c = self.tab.h1_const;
        let (cu, cv) = if c != 0.0 { (c * fx.iter().sum::<f64>(), c * fy.iter().sum::<f64>()) } else { (0.0, 0.0) };
        for i in 0..n {
            u[i] = bu[i] + cu;
            v[i] = bv[i] + cv;
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::*;
    use std::arch::x86_64::*;

    /// # Safety
    /// The CPU has avx2 and fma; the point buffers hold n + PAD values, forces zero past
    /// n; u, v as long and zero; every pair distance inside the table.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn sym_avx2(tab: &Table, n: usize, [x, y, fx, fy]: [&[f64; STACK]; 4], [u, v]: [&mut [f64; STACK]; 2]) {
        let (h10, _) = tab.eval(0.0);
        let cf = tab.ptr();
        let s_lo = _mm256_set1_pd(tab.s_lo);
        let s_hi = _mm256_set1_pd(tab.s_hi);
        let base = _mm256_set1_epi64x(tab.base as i64);
        let half = _mm256_set1_epi64x(HALF as i64);
        let stride = _mm256_set1_epi64x(STRIDE as i64);
        let px = x.as_ptr();
        let py = y.as_ptr();
        let pfx = fx.as_ptr();
        let pfy = fy.as_ptr();
        let pu = u.as_mut_ptr();
        let pv = v.as_mut_ptr();
        for i in 0..n {
            // SAFETY: i < n and the 4-wide loads at j < n end before n + 4 ≤ n + PAD (the caller's
            // buffers); the gathers read table lines of s clamped to [s_lo, s_hi]; the caller has avx2
            // and fma.
            unsafe {
                let xi = _mm256_set1_pd(*px.add(i));
                let yi = _mm256_set1_pd(*py.add(i));
                let fxi = _mm256_set1_pd(*pfx.add(i));
                let fyi = _mm256_set1_pd(*pfy.add(i));
                let mut au = _mm256_setzero_pd();
                let mut av = _mm256_setzero_pd();
                let mut j = i + 1;
                while j < n {
                    let dx = _mm256_sub_pd(xi, _mm256_loadu_pd(px.add(j)));
                    let dy = _mm256_sub_pd(yi, _mm256_loadu_pd(py.add(j)));
                    let s = _mm256_fmadd_pd(dx, dx, _mm256_mul_pd(dy, dy));
                    let scl = _mm256_max_pd(_mm256_min_pd(s, s_hi), s_lo);
                    let hi = _mm256_srli_epi64::<{ SHIFT as i32 }>(_mm256_castpd_si256(scl));
                    let k = _mm256_sub_epi64(hi, base);
                    let idx = _mm256_mul_epu32(k, stride);
                    let c = _mm256_castsi256_pd(_mm256_or_si256(_mm256_slli_epi64::<{ SHIFT as i32 }>(hi), half));
                    let t = _mm256_sub_pd(s, c);
                    let mut a = _mm256_i64gather_pd::<8>(cf.add(NC - 1), idx);
                    let mut d = a;
                    a = _mm256_fmadd_pd(a, t, _mm256_i64gather_pd::<8>(cf.add(NC - 2), idx));
                    let mut m = NC - 2;
                    while m > 0 {
                        m -= 1;
                        d = _mm256_fmadd_pd(d, t, a);
                        a = _mm256_fmadd_pd(a, t, _mm256_i64gather_pd::<8>(cf.add(m), idx));
                    }
                    let w2 = _mm256_add_pd(d, d);
                    let fxj = _mm256_loadu_pd(pfx.add(j));
                    let fyj = _mm256_loadu_pd(pfy.add(j));
                    let wj = _mm256_mul_pd(w2, _mm256_fmsub_pd(dx, fyj, _mm256_mul_pd(dy, fxj)));
                    let wi = _mm256_mul_pd(w2, _mm256_fmsub_pd(dx, fyi, _mm256_mul_pd(dy, fxi)));
                    au = _mm256_fmadd_pd(a, fxj, _mm256_fnmadd_pd(wj, dy, au));
                    av = _mm256_fmadd_pd(a, fyj, _mm256_fmadd_pd(wj, dx, av));
                    let uj = _mm256_loadu_pd(pu.add(j));
                    let vj = _mm256_loadu_pd(pv.add(j));
                    _mm256_storeu_pd(pu.add(j), _mm256_fmadd_pd(a, fxi, _mm256_fnmadd_pd(wi, dy, uj)));
                    _mm256_storeu_pd(pv.add(j), _mm256_fmadd_pd(a, fyi, _mm256_fmadd_pd(wi, dx, vj)));
                    j += 4;
                }
                let su = hsum256(au);
                let sv = hsum256(av);
                *pu.add(i) += su + h10 * *pfx.add(i);
                *pv.add(i) += sv + h10 * *pfy.add(i);
            }
        }
    }

    #[target_feature(enable = "avx2,fma")]
    unsafe fn hsum256(a: __m256d) -> f64 {
        let lo = _mm256_castpd256_pd128(a);
        let hi = _mm256_extractf128_pd::<1>(a);
        let s = _mm_add_pd(lo, hi);
        let h = _mm_unpackhi_pd(s, s);
        _mm_cvtsd_f64(_mm_add_sd(s, h))
    }
}
