//! The hot loops: pair sums over a `Table` (docs/kernel.md §4).
//!
//! `velocities`: upper-triangle pairs (i < j) row by row; a row's j run is processed in
//! chunks of LANES (AVX-512: 8, AVX2: 4, scalar: 1) reading zero-force padding past the
//! end; u_i is accumulated in a register, u_j in memory; self terms are H1(0) f_i. The
//! order of every sum is fixed, so results are bitwise reproducible on a given machine
//! (the code path is picked once per process by CPU feature detection).

use super::table::{HALF, NC, SHIFT, STRIDE, Table};

/// Which implementation of the loops this CPU runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Path {
    Scalar,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
    /// AVX-512 with gathers instead of line loads + transpose (for comparison).
    #[cfg(target_arch = "x86_64")]
    Avx512Gather,
}

impl Path {
    pub fn detect() -> Path {
        #[cfg(target_arch = "x86_64")]
        {
            if std::env::var_os("PISCES_KERNEL_SCALAR").is_some() {
                return Path::Scalar;
            }
            if std::arch::is_x86_feature_detected!("avx512f") && std::env::var_os("PISCES_KERNEL_AVX2").is_none() {
                if std::env::var_os("PISCES_KERNEL_GATHER").is_some() {
                    return Path::Avx512Gather;
                }
                return Path::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                return Path::Avx2;
            }
        }
        Path::Scalar
    }
    /// The path of this name, if this CPU has it.
    pub fn named(name: &str) -> Option<Path> {
        #[cfg(target_arch = "x86_64")]
        {
            let avx512 = std::arch::is_x86_feature_detected!("avx512f");
            let avx2 = std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
            match name {
                "avx512" if avx512 => return Some(Path::Avx512),
                "avx512-gather" if avx512 => return Some(Path::Avx512Gather),
                "avx2" if avx2 => return Some(Path::Avx2),
                _ => {}
            }
        }
        if name == "scalar" { Some(Path::Scalar) } else { None }
    }

    pub fn lanes(self) -> usize {
        match self {
            Path::Scalar => 1,
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 => 4,
            #[cfg(target_arch = "x86_64")]
            Path::Avx512 | Path::Avx512Gather => 8,
        }
    }
}

const _: () = assert!(NC == 8 && STRIDE == 8, "sym_avx512t is written for 8 coefficients per line");

/// Padding (in points) the buffers carry past n.
pub const PAD: usize = 8;

/// Scratch buffers: positions, forces (zero past n) and velocity accumulators, each of
/// length n + PAD.
pub struct Scratch<'a> {
    pub x: &'a mut [f64],
    pub y: &'a mut [f64],
    pub fx: &'a mut [f64],
    pub fy: &'a mut [f64],
    pub u: &'a mut [f64],
    pub v: &'a mut [f64],
}

/// Run `f` with scratch buffers for n points (on the stack for n ≤ 256, else heap).
pub fn with_scratch<R>(n: usize, f: impl FnOnce(Scratch<'_>) -> R) -> R {
    const STACK: usize = 256 + PAD;
    let len = n + PAD;
    if len <= STACK {
        let mut buf = [0.0f64; 6 * STACK];
        let (x, rest) = buf.split_at_mut(STACK);
        let (y, rest) = rest.split_at_mut(STACK);
        let (fx, rest) = rest.split_at_mut(STACK);
        let (fy, rest) = rest.split_at_mut(STACK);
        let (u, v) = rest.split_at_mut(STACK);
        f(Scratch { x: &mut x[..len], y: &mut y[..len], fx: &mut fx[..len], fy: &mut fy[..len], u: &mut u[..len], v: &mut v[..len] })
    } else {
        let mut buf = vec![0.0f64; 6 * len];
        let (x, rest) = buf.split_at_mut(len);
        let (y, rest) = rest.split_at_mut(len);
        let (fx, rest) = rest.split_at_mut(len);
        let (fy, rest) = rest.split_at_mut(len);
        let (u, v) = rest.split_at_mut(len);
        f(Scratch { x, y, fx, fy, u, v })
    }
}

/// Scalar table evaluation.
#[inline(always)]
fn eval(tab: &Table, s: f64) -> (f64, f64) {
    tab.eval(s)
}

/// Symmetric pair sum; `sc` holds n points, padded; on return sc.u, sc.v hold Σ_j S f_j
/// without the tabulated constant (the caller adds h1_const Σ f).
pub fn velocities_sym(path: Path, tab: &Table, n: usize, sc: &mut Scratch<'_>) {
    match path {
        Path::Scalar => sym_scalar(tab, n, sc),
        #[cfg(target_arch = "x86_64")]
        Path::Avx2 => unsafe { x86::sym_avx2(tab, n, sc) },
        #[cfg(target_arch = "x86_64")]
        Path::Avx512 => unsafe { x86::sym_avx512t(tab, n, sc) },
        #[cfg(target_arch = "x86_64")]
        Path::Avx512Gather => unsafe { x86::sym_avx512(tab, n, sc) },
    }
}

fn sym_scalar(tab: &Table, n: usize, sc: &mut Scratch<'_>) {
    let (a0, _) = eval(tab, 0.0);
    for i in 0..n {
        let (xi, yi, fxi, fyi) = (sc.x[i], sc.y[i], sc.fx[i], sc.fy[i]);
        let mut au = 0.0;
        let mut av = 0.0;
        for j in i + 1..n {
            let dx = xi - sc.x[j];
            let dy = yi - sc.y[j];
            let s = dx * dx + dy * dy;
            let (a, w2) = eval_aw(tab, s);
            let qj = dx * sc.fy[j] - dy * sc.fx[j];
            let qi = dx * fyi - dy * fxi;
            au += a * sc.fx[j] - w2 * qj * dy;
            av += a * sc.fy[j] + w2 * qj * dx;
            sc.u[j] += a * fxi - w2 * qi * dy;
            sc.v[j] += a * fyi + w2 * qi * dx;
        }
        sc.u[i] += au + a0 * fxi;
        sc.v[i] += av + a0 * fyi;
    }
}

/// (A(s), 2 A'(s)): S f = A f + 2A' (x^⊥·f) x^⊥ with x^⊥ = (−y, x).
#[inline(always)]
fn eval_aw(tab: &Table, s: f64) -> (f64, f64) {
    let sc = s.max(tab.s_lo).min(tab.s_hi);
    let hi = sc.to_bits() >> SHIFT;
    let k = (hi - tab.base) as usize;
    let c = f64::from_bits((hi << SHIFT) | HALF);
    let (a, d) = tab.eval_a(k, s - c);
    (a, 2.0 * d)
}

/// Targets × sources sum (no symmetry); sources padded in sc, targets plain slices.
pub fn velocities_targets(path: Path, tab: &Table, tx: &[f64], ty: &[f64], n: usize, sc: &Scratch<'_>, u: &mut [f64], v: &mut [f64]) {
    let _ = path;
    for i in 0..tx.len() {
        let (xi, yi) = (tx[i], ty[i]);
        let mut au = 0.0;
        let mut av = 0.0;
        for j in 0..n {
            let dx = xi - sc.x[j];
            let dy = yi - sc.y[j];
            let s = dx * dx + dy * dy;
            let (a, w2) = eval_aw(tab, s);
            let qj = dx * sc.fy[j] - dy * sc.fx[j];
            au += a * sc.fx[j] - w2 * qj * dy;
            av += a * sc.fy[j] + w2 * qj * dx;
        }
        u[i] = au;
        v[i] = av;
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::*;
    use std::arch::x86_64::*;

    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn sym_avx2(tab: &Table, n: usize, sc: &mut Scratch<'_>) {
        let (h10, _) = tab.eval(0.0);
        let cf = tab.ptr();
        let s_lo = _mm256_set1_pd(tab.s_lo);
        let s_hi = _mm256_set1_pd(tab.s_hi);
        let base = _mm256_set1_epi64x(tab.base as i64);
        let half = _mm256_set1_epi64x(HALF as i64);
        let stride = _mm256_set1_epi64x(STRIDE as i64);
        let px = sc.x.as_ptr();
        let py = sc.y.as_ptr();
        let pfx = sc.fx.as_ptr();
        let pfy = sc.fy.as_ptr();
        let pu = sc.u.as_mut_ptr();
        let pv = sc.v.as_mut_ptr();
        for i in 0..n {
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

    #[target_feature(enable = "avx512f")]
    pub unsafe fn sym_avx512(tab: &Table, n: usize, sc: &mut Scratch<'_>) {
        let (h10, _) = tab.eval(0.0);
        let cf = tab.ptr();
        let s_lo = _mm512_set1_pd(tab.s_lo);
        let s_hi = _mm512_set1_pd(tab.s_hi);
        let base = _mm512_set1_epi64(tab.base as i64);
        let half = _mm512_set1_epi64(HALF as i64);
        let stride = _mm512_set1_epi64(STRIDE as i64);
        let px = sc.x.as_ptr();
        let py = sc.y.as_ptr();
        let pfx = sc.fx.as_ptr();
        let pfy = sc.fy.as_ptr();
        let pu = sc.u.as_mut_ptr();
        let pv = sc.v.as_mut_ptr();
        for i in 0..n {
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
                    let idx = _mm512_mul_epu32(k, stride);
                    let c = _mm512_castsi512_pd(_mm512_or_si512(_mm512_slli_epi64::<{ SHIFT }>(hi), half));
                    let t = _mm512_sub_pd(s, c);
                    let mut a = _mm512_i64gather_pd::<8>(idx, cf.add(NC - 1));
                    let mut d = a;
                    a = _mm512_fmadd_pd(a, t, _mm512_i64gather_pd::<8>(idx, cf.add(NC - 2)));
                    let mut m = NC - 2;
                    while m > 0 {
                        m -= 1;
                        d = _mm512_fmadd_pd(d, t, a);
                        a = _mm512_fmadd_pd(a, t, _mm512_i64gather_pd::<8>(idx, cf.add(m)));
                    }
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

    #[target_feature(enable = "avx512f")]
    pub unsafe fn sym_avx512t(tab: &Table, n: usize, sc: &mut Scratch<'_>) {
        let (h10, _) = tab.eval(0.0);
        let cf = tab.ptr();
        let s_lo = _mm512_set1_pd(tab.s_lo);
        let s_hi = _mm512_set1_pd(tab.s_hi);
        let base = _mm512_set1_epi64(tab.base as i64);
        let half = _mm512_set1_epi64(HALF as i64);
        let px = sc.x.as_ptr();
        let py = sc.y.as_ptr();
        let pfx = sc.fx.as_ptr();
        let pfy = sc.fy.as_ptr();
        let pu = sc.u.as_mut_ptr();
        let pv = sc.v.as_mut_ptr();
        for i in 0..n {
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

    #[repr(C, align(64))]
    struct Idx([u64; 8]);
}
