//! The row-by-row AVX-512 pair loop that the tiled loop of `fast.rs` replaced (the
//! `avx512-rows` path of docs/performance.md), kept here, outside the library, only to
//! compare against: row by row in chunks of 8 points reading zero-force padding past the
//! end, u_i in a register, u_j through memory, the 8 coefficient lines of a chunk loaded
//! and transposed.

use pisces_models::swimmer::kernel::table::{HALF, NC, SHIFT, STRIDE, Table};

/// Padding (in points) the buffers carry past n: one chunk.
const PAD: usize = 8;

const _: () = assert!(NC == 8 && STRIDE == 8, "the loop is written for 8 coefficients per line");

/// The loop with its table and padded buffers (reused between calls, as the library's
/// scratch is).
pub struct Rows {
    tab: Table,
    buf: [Vec<f64>; 6],
}

impl Rows {
    /// The loop for one (α, δ); `None` when this CPU lacks avx512f.
    pub fn new(alpha: f64, delta: f64) -> Option<Rows> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            return Some(Rows { tab: Table::new(alpha, delta), buf: Default::default() });
        }
        let _ = (alpha, delta);
        None
    }

    /// u_i = Σ_j S(x_i − x_j) f_j, as `Brinkmanlet::velocities` computes it for points
    /// whose pair distances are all inside the table.
    pub fn velocities(&mut self, x: &[f64], y: &[f64], fx: &[f64], fy: &[f64], u: &mut [f64], v: &mut [f64]) {
        let n = x.len();
        assert!(n > 0 && [y.len(), fx.len(), fy.len(), u.len(), v.len()].iter().all(|&l| l == n));
        let len = n + PAD;
        let [bx, by, bfx, bfy, bu, bv] = &mut self.buf;
        for (b, src, pad) in
            [(&mut *bx, x, x[n - 1]), (&mut *by, y, y[n - 1]), (&mut *bfx, fx, 0.0), (&mut *bfy, fy, 0.0)]
        {
            b.clear();
            b.extend_from_slice(src);
            b.resize(len, pad);
        }
        for b in [&mut *bu, &mut *bv] {
            b.clear();
            b.resize(len, 0.0);
        }
        let span = |p: &[f64]| p.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &q| (a.min(q), b.max(q)));
        let ((x0, x1), (y0, y1)) = (span(x), span(y));
        assert!((x1 - x0).powi(2) + (y1 - y0).powi(2) < self.tab.s_max(), "a pair distance lies beyond the table");
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `new` checked avx512f; every buffer holds n + PAD values with zero forces
        // past n, and every pair distance is inside the table (asserted above).
        unsafe {
            x86::sym_rows(&self.tab, n, [&*bx, &*by, &*bfx, &*bfy], [&mut *bu, &mut *bv])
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

    #[repr(C, align(64))]
    struct Idx([u64; 8]);

    /// # Safety
    /// The CPU has avx512f; the point buffers hold n + PAD values, forces zero past n; u, v
    /// as long and zero; every pair distance inside the table.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn sym_rows(tab: &Table, n: usize, [x, y, fx, fy]: [&Vec<f64>; 4], [u, v]: [&mut Vec<f64>; 2]) {
        let (h10, _) = tab.eval(0.0);
        let cf = tab.ptr();
        let s_lo = _mm512_set1_pd(tab.s_lo);
        let s_hi = _mm512_set1_pd(tab.s_hi);
        let base = _mm512_set1_epi64(tab.base as i64);
        let half = _mm512_set1_epi64(HALF as i64);
        let (px, py, pfx, pfy) = (x.as_ptr(), y.as_ptr(), fx.as_ptr(), fy.as_ptr());
        let (pu, pv) = (u.as_mut_ptr(), v.as_mut_ptr());
        for i in 0..n {
            // SAFETY: i < n and the 8-wide loads at j < n end before n + 8 = n + PAD (the
            // caller's lengths); the line loads read table lines of s clamped to [s_lo, s_hi];
            // the caller has avx512f.
            unsafe {
                let xi = _mm512_set1_pd(*px.add(i));
                let yi = _mm512_set1_pd(*py.add(i));
                let fxi = _mm512_set1_pd(*pfx.add(i));
                let fyi = _mm512_set1_pd(*pfy.add(i));
                let mut au = _mm512_setzero_pd();
                let mut av = _mm512_setzero_pd();
                let mut j = i + 1;
                while j < n {
                    let dx = _mm512_sub_pd(xi, _mm512_loadu_pd(px.add(j)));
                    let dy = _mm512_sub_pd(yi, _mm512_loadu_pd(py.add(j)));
                    let s = _mm512_fmadd_pd(dx, dx, _mm512_mul_pd(dy, dy));
                    let scl = _mm512_max_pd(_mm512_min_pd(s, s_hi), s_lo);
                    let hi = _mm512_srli_epi64::<{ SHIFT }>(_mm512_castpd_si512(scl));
                    let k = _mm512_sub_epi64(hi, base);
                    let c = _mm512_castsi512_pd(_mm512_or_si512(_mm512_slli_epi64::<{ SHIFT }>(hi), half));
                    let t = _mm512_sub_pd(s, c);
                    // fetch the 8 coefficient lines (one cache line each) and transpose them
                    let mut ks = Idx([0; 8]);
                    _mm512_store_si512(ks.0.as_mut_ptr() as *mut __m512i, k);
                    let r0 = _mm512_load_pd(cf.add(ks.0[0] as usize * STRIDE));
                    let r1 = _mm512_load_pd(cf.add(ks.0[1] as usize * STRIDE));
                    let r2 = _mm512_load_pd(cf.add(ks.0[2] as usize * STRIDE));
                    let r3 = _mm512_load_pd(cf.add(ks.0[3] as usize * STRIDE));
                    let r4 = _mm512_load_pd(cf.add(ks.0[4] as usize * STRIDE));
                    let r5 = _mm512_load_pd(cf.add(ks.0[5] as usize * STRIDE));
                    let r6 = _mm512_load_pd(cf.add(ks.0[6] as usize * STRIDE));
                    let r7 = _mm512_load_pd(cf.add(ks.0[7] as usize * STRIDE));
                    let t0 = _mm512_unpacklo_pd(r0, r1);
                    let t1 = _mm512_unpackhi_pd(r0, r1);
                    let t2 = _mm512_unpacklo_pd(r2, r3);
                    let t3 = _mm512_unpackhi_pd(r2, r3);
                    let t4 = _mm512_unpacklo_pd(r4, r5);
                    let t5 = _mm512_unpackhi_pd(r4, r5);
                    let t6 = _mm512_unpacklo_pd(r6, r7);
                    let t7 = _mm512_unpackhi_pd(r6, r7);
                    let u0 = _mm512_shuffle_f64x2::<0x88>(t0, t2);
                    let u1 = _mm512_shuffle_f64x2::<0xDD>(t0, t2);
                    let u2 = _mm512_shuffle_f64x2::<0x88>(t1, t3);
                    let u3 = _mm512_shuffle_f64x2::<0xDD>(t1, t3);
                    let v0 = _mm512_shuffle_f64x2::<0x88>(t4, t6);
                    let v1 = _mm512_shuffle_f64x2::<0xDD>(t4, t6);
                    let v2 = _mm512_shuffle_f64x2::<0x88>(t5, t7);
                    let v3 = _mm512_shuffle_f64x2::<0xDD>(t5, t7);
                    let c0 = _mm512_shuffle_f64x2::<0x88>(u0, v0);
                    let c4 = _mm512_shuffle_f64x2::<0xDD>(u0, v0);
                    let c2 = _mm512_shuffle_f64x2::<0x88>(u1, v1);
                    let c6 = _mm512_shuffle_f64x2::<0xDD>(u1, v1);
                    let c1 = _mm512_shuffle_f64x2::<0x88>(u2, v2);
                    let c5 = _mm512_shuffle_f64x2::<0xDD>(u2, v2);
                    let c3 = _mm512_shuffle_f64x2::<0x88>(u3, v3);
                    let c7 = _mm512_shuffle_f64x2::<0xDD>(u3, v3);
                    let mut a = c7;
                    let mut d = a;
                    a = _mm512_fmadd_pd(a, t, c6);
                    d = _mm512_fmadd_pd(d, t, a);
                    a = _mm512_fmadd_pd(a, t, c5);
                    d = _mm512_fmadd_pd(d, t, a);
                    a = _mm512_fmadd_pd(a, t, c4);
                    d = _mm512_fmadd_pd(d, t, a);
                    a = _mm512_fmadd_pd(a, t, c3);
                    d = _mm512_fmadd_pd(d, t, a);
                    a = _mm512_fmadd_pd(a, t, c2);
                    d = _mm512_fmadd_pd(d, t, a);
                    a = _mm512_fmadd_pd(a, t, c1);
                    d = _mm512_fmadd_pd(d, t, a);
                    a = _mm512_fmadd_pd(a, t, c0);
                    let w2 = _mm512_add_pd(d, d);
                    let fxj = _mm512_loadu_pd(pfx.add(j));
                    let fyj = _mm512_loadu_pd(pfy.add(j));
                    let wj = _mm512_mul_pd(w2, _mm512_fmsub_pd(dx, fyj, _mm512_mul_pd(dy, fxj)));
                    let wi = _mm512_mul_pd(w2, _mm512_fmsub_pd(dx, fyi, _mm512_mul_pd(dy, fxi)));
                    au = _mm512_fmadd_pd(a, fxj, _mm512_fnmadd_pd(wj, dy, au));
                    av = _mm512_fmadd_pd(a, fyj, _mm512_fmadd_pd(wj, dx, av));
                    let uj = _mm512_loadu_pd(pu.add(j));
                    let vj = _mm512_loadu_pd(pv.add(j));
                    _mm512_storeu_pd(pu.add(j), _mm512_fmadd_pd(a, fxi, _mm512_fnmadd_pd(wi, dy, uj)));
                    _mm512_storeu_pd(pv.add(j), _mm512_fmadd_pd(a, fyi, _mm512_fmadd_pd(wi, dx, vj)));
                    j += 8;
                }
                let su = _mm512_reduce_add_pd(au);
                let sv = _mm512_reduce_add_pd(av);
                *pu.add(i) += su + h10 * *pfx.add(i);
                *pv.add(i) += sv + h10 * *pfy.add(i);
            }
        }
    }
}
