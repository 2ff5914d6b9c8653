//! The hot loops: pair sums over a `Table` (docs/kernel.md §4).
//!
//! `velocities`: upper-triangle pairs (i < j), one algorithm on every path: tiles of 8 × 8
//! points and the n mod 8 last points row by row (`x86::sym_tiled`, AVX-512 + FMA, the
//! reference). The AVX2 + FMA path (`x86::sym_avx2`) runs each of its 8-lane vectors as two
//! 4-lane halves, and the scalar path (`sym_scalar`) lane by lane with `f64::mul_add`, with
//! the same operations in the same order per lane, so all three give the same bits for
//! finite input (docs/performance.md, "One result on every path"). (The earlier row-by-row
//! AVX-512 and AVX2 loops live on in the benches, `benches/kernel_rows/`,
//! `benches/old_avx2/`.) Self terms are H1(0) f_i. The code path is detected once per
//! process; `FluidKernel::set_code_path` overrides it for one kernel.

use super::table::{HALF, NC, SHIFT, STRIDE, Table};
use std::sync::OnceLock;

/// Which implementation of the loops runs. Only [`Path::detect`] and [`Path::named`] build
/// one, after checking the CPU's features: that is what makes the `unsafe` SIMD calls sound.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Path(Imp);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Imp {
    Scalar,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

/// The names [`Path::named`] knows.
const NAMES: [&str; 3] = ["scalar", "avx2", "avx512"];

impl Path {
    /// The fastest path this CPU has, detected once per process.
    pub fn detect() -> Path {
        static DETECTED: OnceLock<Path> = OnceLock::new();
        *DETECTED.get_or_init(Self::fastest)
    }

    fn fastest() -> Path {
        #[cfg(target_arch = "x86_64")]
        {
            let fma = std::arch::is_x86_feature_detected!("fma");
            if std::arch::is_x86_feature_detected!("avx512f") && fma {
                return Path(Imp::Avx512);
            }
            if std::arch::is_x86_feature_detected!("avx2") && fma {
                return Path(Imp::Avx2);
            }
        }
        Path(Imp::Scalar)
    }

    /// The path of this name ("scalar", "avx2", "avx512"), if this CPU has
    /// every feature its loop is compiled for.
    pub fn named(name: &str) -> Option<Path> {
        #[cfg(target_arch = "x86_64")]
        {
            let fma = std::arch::is_x86_feature_detected!("fma");
            let avx512 = std::arch::is_x86_feature_detected!("avx512f");
            let avx2 = std::arch::is_x86_feature_detected!("avx2");
            match name {
                "avx512" if avx512 && fma => return Some(Path(Imp::Avx512)),
                "avx2" if avx2 && fma => return Some(Path(Imp::Avx2)),
                _ => {}
            }
        }
        if name == "scalar" { Some(Path(Imp::Scalar)) } else { None }
    }

    /// The path's name, as [`Path::named`] takes it.
    pub fn name(self) -> &'static str {
        match self.0 {
            Imp::Scalar => NAMES[0],
            #[cfg(target_arch = "x86_64")]
            Imp::Avx2 => NAMES[1],
            #[cfg(target_arch = "x86_64")]
            Imp::Avx512 => NAMES[2],
        }
    }
}

const _: () = assert!(NC == 8 && STRIDE == 8, "sym_tiled is written for 8 coefficients per line");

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
        // only the 6 × len doubles used are zeroed (not the whole 12.7 KB array per call)
        let mut buf = [const { std::mem::MaybeUninit::<f64>::uninit() }; 6 * STACK];
        for seg in 0..6 {
            for v in &mut buf[seg * STACK..seg * STACK + len] {
                v.write(0.0);
            }
        }
        let p = buf.as_mut_ptr() as *mut f64;
        // SAFETY: the 6 segments [seg·STACK, seg·STACK + len) are disjoint, in bounds and
        // initialised above.
        let seg = |k: usize| unsafe { std::slice::from_raw_parts_mut(p.add(k * STACK), len) };
        f(Scratch { x: seg(0), y: seg(1), fx: seg(2), fy: seg(3), u: seg(4), v: seg(5) })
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

/// Symmetric pair sum; `sc` holds n points, padded; on return sc.u, sc.v hold Σ_j S f_j
/// without the tabulated constant (the caller adds h1_const Σ f).
pub fn velocities_sym(path: Path, tab: &Table, n: usize, sc: &mut Scratch<'_>) {
    check_scratch(tab, n, sc);
    match path.0 {
        Imp::Scalar => sym_scalar(tab, n, sc),
        // The two SIMD arms: `path` was built by detection, so the CPU has the features
        // the loop is compiled for; `check_scratch` asserted the padded lengths, the zero
        // forces past n and the table range that the loops' unchecked reads rely on.
        #[cfg(target_arch = "x86_64")]
        // SAFETY: detected avx2 + fma; buffers checked above.
        Imp::Avx2 => unsafe { x86::sym_avx2(tab, n, sc) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: detected avx512f + fma; buffers checked above.
        Imp::Avx512 => unsafe { x86::sym_tiled(tab, n, sc) },
    }
}

/// Assert what the SIMD loops rely on: buffers of n + PAD, zero forces past n, u = v = 0,
/// every pair distance inside the table (NaN allowed: it maps to the first interval).
fn check_scratch(tab: &Table, n: usize, sc: &Scratch<'_>) {
    let len = n + PAD;
    for (name, b) in [("x", &*sc.x), ("y", &*sc.y), ("fx", &*sc.fx), ("fy", &*sc.fy), ("u", &*sc.u), ("v", &*sc.v)] {
        assert!(b.len() >= len, "scratch buffer {name} has {} entries, the loops need n + PAD = {len}", b.len());
    }
    assert!(sc.fx[n..len].iter().chain(&sc.fy[n..len]).all(|&f| f == 0.0), "forces past n must be zero");
    debug_assert!(sc.u[..len].iter().chain(&sc.v[..len]).all(|&u| u == 0.0), "u, v must be zero on entry");
    let span = |v: &[f64]| v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    let ((x0, x1), (y0, y1)) = (span(&sc.x[..len]), span(&sc.y[..len]));
    let d2 = (x1 - x0) * (x1 - x0) + (y1 - y0) * (y1 - y0);
    assert!(!(d2 >= tab.s_max()), "a pair distance lies beyond the table (s = {d2})");
}

// ---------------------------------------------------------------------------------------
// The scalar path: the tiled AVX-512 loop (`x86::sym_tiled`) lane by lane, with the same
// operations in the same order (`f64::mul_add` for every fused multiply-add), so that it
// gives the same bits. Lanes the vector loop masks off are skipped: a masked lane adds
// exactly +0 to an accumulator that is never −0 (every accumulator starts at +0, and in
// round-to-nearest a sum or fused multiply-add gives −0 only from −0 operands), so skipping
// it changes no bit of a finite result.
// ---------------------------------------------------------------------------------------

/// Pass 1 of one lane (`index8`): the line offset (in doubles) and t = s − centre.
#[inline(always)]
fn index1(tab: &Table, s: f64) -> (usize, f64) {
    // vmaxpd(s, s_lo): s when s > s_lo, else s_lo (also for a NaN s)
    let scl = if s > tab.s_lo { s } else { tab.s_lo };
    let hi = scl.to_bits() >> SHIFT;
    let k = (hi.wrapping_sub(tab.base) << 3) as usize;
    let c = f64::from_bits((hi << SHIFT) | HALF);
    (k, s - c)
}

/// (A, 2A') of one lane from its line (`lines8::<true>`): A = E(u) + t O(u), u = t²,
/// 2A' = 2O + 4t E'(u) + 4u O'(u).
#[inline(always)]
fn poly1(c: &[f64; STRIDE], t: f64) -> (f64, f64) {
    let u = t * t;
    let t2 = t + t;
    let t4 = t2 + t2;
    let u4 = t2 * t2;
    let mut e = c[6].mul_add(u, c[4]);
    let mut de = c[6].mul_add(u, e);
    e = e.mul_add(u, c[2]);
    de = de.mul_add(u, e);
    e = e.mul_add(u, c[0]);
    let mut o = c[7].mul_add(u, c[5]);
    let mut dod = c[7].mul_add(u, o);
    o = o.mul_add(u, c[3]);
    dod = dod.mul_add(u, o);
    o = o.mul_add(u, c[1]);
    let a = t.mul_add(o, e);
    let w2 = u4.mul_add(dod, t4.mul_add(de, o + o));
    (a, w2)
}

/// (A, 2A') of the pair at (dx, dy), as one lane of the vector loops computes it.
#[inline(always)]
fn aw1(tab: &Table, dx: f64, dy: f64) -> (f64, f64) {
    let s = dx.mul_add(dx, dy * dy);
    let (k, t) = index1(tab, s);
    poly1(&tab.coef[k / STRIDE].0, t)
}

/// One accumulator's update by its partner's force (fx, fy):
/// (u, v) += A f + 2A' (x^⊥·f) x^⊥, as `fma(a, fx, fnmadd(w, dy, u))`, `fma(a, fy, fma(w, dx, v))`
/// with w = 2A' · fmsub(dx, fy, dy fx).
#[inline(always)]
fn update1(a: f64, w2: f64, dx: f64, dy: f64, (fx, fy): (f64, f64), (u, v): (&mut f64, &mut f64)) {
    let w = w2 * dx.mul_add(fy, -(dy * fx));
    *u = a.mul_add(fx, (-w).mul_add(dy, *u));
    *v = a.mul_add(fy, w.mul_add(dx, *v));
}

/// The tiled symmetric sum of `x86::sym_tiled`, lane by lane (see there): tiles of 8
/// points, rotation r pairs lane l's point (l + r) mod 8 of tile I with point l of tile J;
/// the I accumulators per rotation, un-rotated and summed in order r = 0..8; the n mod 8
/// last points row by row with the AVX-512 horizontal-sum order.
fn sym_scalar(tab: &Table, n: usize, sc: &mut Scratch<'_>) {
    let (h10, _) = tab.eval(0.0);
    let nt = n / 8;
    let (x, y, fx, fy) = (&*sc.x, &*sc.y, &*sc.fx, &*sc.fy);
    let (pu, pv) = (&mut *sc.u, &mut *sc.v);
    for ti in 0..nt {
        let i0 = 8 * ti;
        // I accumulators: [r][l] for point i0 + (l + r) mod 8
        let mut ru = [[0.0f64; 8]; 8];
        let mut rv = [[0.0f64; 8]; 8];
        // diagonal tile: pairs {l, l + r}, r = 1, 2, 3, and l < 4 for r = 4; J = I unrotated
        for r in 1..5 {
            for l in 0..if r == 4 { 4 } else { 8 } {
                let (i, j) = (i0 + ((l + r) & 7), i0 + l);
                let (dx, dy) = (x[i] - x[j], y[i] - y[j]);
                let (a, w2) = aw1(tab, dx, dy);
                update1(a, w2, dx, dy, (fx[j], fy[j]), (&mut ru[r][l], &mut rv[r][l]));
                update1(a, w2, dx, dy, (fx[i], fy[i]), (&mut pu[j], &mut pv[j]));
            }
        }
        for tj in ti + 1..nt {
            let j0 = 8 * tj;
            for r in 0..8 {
                for l in 0..8 {
                    let (i, j) = (i0 + ((l + r) & 7), j0 + l);
                    let (dx, dy) = (x[i] - x[j], y[i] - y[j]);
                    let (a, w2) = aw1(tab, dx, dy);
                    update1(a, w2, dx, dy, (fx[j], fy[j]), (&mut ru[r][l], &mut rv[r][l]));
                    update1(a, w2, dx, dy, (fx[i], fy[i]), (&mut pu[j], &mut pv[j]));
                }
            }
        }
        // un-rotate: point m gets lane (m − r) mod 8 of rotation r, in order r = 0..8
        for m in 0..8 {
            let (mut su, mut sv) = (pu[i0 + m], pv[i0 + m]);
            for r in 0..8 {
                su += ru[r][(m + 8 - r) & 7];
                sv += rv[r][(m + 8 - r) & 7];
            }
            pu[i0 + m] = h10.mul_add(fx[i0 + m], su);
            pv[i0 + m] = h10.mul_add(fy[i0 + m], sv);
        }
    }
    // the n mod 8 points past the last full tile: row i against every j < i, lane j mod 8
    for i in 8 * nt..n {
        let mut au = [0.0f64; 8];
        let mut av = [0.0f64; 8];
        for j in 0..i {
            let (dx, dy) = (x[i] - x[j], y[i] - y[j]);
            let (a, w2) = aw1(tab, dx, dy);
            update1(a, w2, dx, dy, (fx[j], fy[j]), (&mut au[j & 7], &mut av[j & 7]));
            update1(a, w2, dx, dy, (fx[i], fy[i]), (&mut pu[j], &mut pv[j]));
        }
        pu[i] += reduce8(&au) + h10 * fx[i];
        pv[i] += reduce8(&av) + h10 * fy[i];
    }
}

/// The horizontal sum of 8 lanes in the order of `_mm512_reduce_add_pd` (halves, then
/// quarters, then the two last lanes): ((l0 + l4) + (l2 + l6)) + ((l1 + l5) + (l3 + l7)).
#[inline(always)]
fn reduce8(l: &[f64; 8]) -> f64 {
    let q = [l[0] + l[4], l[1] + l[5], l[2] + l[6], l[3] + l[7]];
    (q[0] + q[2]) + (q[1] + q[3])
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
pub fn velocities_targets(
    path: Path,
    tab: &Table,
    tx: &[f64],
    ty: &[f64],
    n: usize,
    sc: &Scratch<'_>,
    u: &mut [f64],
    v: &mut [f64],
) {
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

    // -----------------------------------------------------------------------------------
    // AVX2: the tiled AVX-512 loop (`sym_tiled`) with every 8-lane vector as two 4-lane
    // halves, lanes 0..4 and 4..8, and the same operations in the same order per lane
    // (see docs/performance.md, "One result on every path"). Halves the AVX-512 loop masks
    // off entirely are skipped, partly masked ones are masked as there (zeroed A, 2A').
    // -----------------------------------------------------------------------------------

    /// Line offsets of 4 half-vectors' pairs, 32-byte aligned.
    #[repr(C, align(32))]
    #[derive(Clone, Copy)]
    struct Idx4([u64; 4]);

    /// `index8` on 4 lanes: line offsets (in doubles) and t = s − centre.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn index4(s_lo: __m256d, base: __m256i, half: __m256i, s: __m256d) -> (__m256i, __m256d) {
        let scl = _mm256_max_pd(s, s_lo);
        let hi = _mm256_srli_epi64::<{ SHIFT as i32 }>(_mm256_castpd_si256(scl));
        let k = _mm256_slli_epi64::<3>(_mm256_sub_epi64(hi, base));
        let c = _mm256_castsi256_pd(_mm256_or_si256(_mm256_slli_epi64::<{ SHIFT as i32 }>(hi), half));
        (k, _mm256_sub_pd(s, c))
    }

    /// `lines8::<true>` on 4 lanes: (A, 2A') from 4 line offsets in memory at kp. The lines
    /// are read as 16-byte pairs (c_2q, c_2q+1) and transposed by one insert and two unpacks
    /// per pair of coefficients.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn lines4(cf: *const f64, kp: *const u64, t: __m256d) -> (__m256d, __m256d) {
        // SAFETY: the caller passes 4 readable line offsets at kp, each the start of a 64-byte aligned line of
        // the table at cf (from `index4` on s inside the table), so every 16-byte load is aligned and in bounds.
        unsafe {
            let ld = |m: usize| cf.add(std::ptr::read_volatile(kp.add(m)) as usize);
            let (p0, p1, p2, p3) = (ld(0), ld(1), ld(2), ld(3));
            // (the same speed on the EPYC as two 32-byte loads per line and two 4 × 4 transposes, with fewer
            // shuffles)
            let pair = |q: usize| {
                let a = _mm256_insertf128_pd::<1>(
                    _mm256_castpd128_pd256(_mm_load_pd(p0.add(2 * q))),
                    _mm_load_pd(p2.add(2 * q)),
                );
                let b = _mm256_insertf128_pd::<1>(
                    _mm256_castpd128_pd256(_mm_load_pd(p1.add(2 * q))),
                    _mm_load_pd(p3.add(2 * q)),
                );
                (_mm256_unpacklo_pd(a, b), _mm256_unpackhi_pd(a, b))
            };
            let (c0, c1) = pair(0);
            let (c2, c3) = pair(1);
            let (c4, c5) = pair(2);
            let (c6, c7) = pair(3);
            let u = _mm256_mul_pd(t, t);
            let t2 = _mm256_add_pd(t, t);
            let t4 = _mm256_add_pd(t2, t2);
            let u4 = _mm256_mul_pd(t2, t2);
            let mut e = _mm256_fmadd_pd(c6, u, c4);
            let mut de = _mm256_fmadd_pd(c6, u, e);
            e = _mm256_fmadd_pd(e, u, c2);
            de = _mm256_fmadd_pd(de, u, e);
            e = _mm256_fmadd_pd(e, u, c0);
            let mut o = _mm256_fmadd_pd(c7, u, c5);
            let mut dod = _mm256_fmadd_pd(c7, u, o);
            o = _mm256_fmadd_pd(o, u, c3);
            dod = _mm256_fmadd_pd(dod, u, o);
            o = _mm256_fmadd_pd(o, u, c1);
            let a = _mm256_fmadd_pd(t, o, e);
            let w2 = _mm256_fmadd_pd(u4, dod, _mm256_fmadd_pd(t4, de, _mm256_add_pd(o, o)));
            (a, w2)
        }
    }

    /// `_mm512_reduce_add_pd` of the 8 lanes (lo, hi): ((l0 + l4) + (l2 + l6)) + ((l1 + l5) + (l3 + l7)).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn reduce8(lo: __m256d, hi: __m256d) -> f64 {
        let q = _mm256_add_pd(lo, hi);
        let h = _mm_add_pd(_mm256_castpd256_pd128(q), _mm256_extractf128_pd::<1>(q));
        _mm_cvtsd_f64(h) + _mm_cvtsd_f64(_mm_unpackhi_pd(h, h))
    }

    /// The tiled symmetric sum of [`sym_tiled`] on AVX2, lane for lane: each rotation's
    /// vector of 8 pairs as two halves (lanes 0..4, 4..8; lanes are independent, so the
    /// halves' chains are interleaved), each block of 16 half-vectors in two passes
    /// (offsets, t, dx, dy; then lines, polynomial, updates). The rotated I data and accumulators live in aligned
    /// stack arrays; the J accumulators of a half in registers. Same buffer requirements as
    /// [`sym_tiled`].
    ///
    /// # Safety
    /// The CPU has avx2 and fma; the buffers meet [`check_scratch`].
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn sym_avx2(tab: &Table, n: usize, sc: &mut Scratch<'_>) {
        /// Per component, [r][lane] of rotation r: lane l is point (l + r) mod 8 of the tile.
        #[repr(C, align(64))]
        struct Rot([[f64; 8]; 8]);
        /// Pass-1 results of a block of 16 half-vectors.
        #[repr(C, align(64))]
        struct Blk([__m256d; 16]);
        let (h10, _) = tab.eval(0.0);
        let cf = tab.ptr();
        let s_lo = _mm256_set1_pd(tab.s_lo);
        let base = _mm256_set1_epi64x(tab.base as i64);
        let half = _mm256_set1_epi64x(HALF as i64);
        let nt = n / 8;
        let nr = n.div_ceil(8);
        assert!(sc.x.len() >= 8 * nr && sc.y.len() >= 8 * nr && sc.fx.len() >= 8 * nr && sc.fy.len() >= 8 * nr);
        assert!(sc.u.len() >= 8 * nr && sc.v.len() >= 8 * nr);
        let px = sc.x.as_ptr();
        let py = sc.y.as_ptr();
        let pfx = sc.fx.as_ptr();
        let pfy = sc.fy.as_ptr();
        let pu = sc.u.as_mut_ptr();
        let pv = sc.v.as_mut_ptr();
        let zero = Rot([[0.0; 8]; 8]);
        let (mut rx, mut ry, mut rfx, mut rfy) =
            (Rot([[0.0; 8]; 8]), Rot([[0.0; 8]; 8]), Rot([[0.0; 8]; 8]), Rot([[0.0; 8]; 8]));
        let (mut ru, mut rv) = (Rot([[0.0; 8]; 8]), Rot([[0.0; 8]; 8]));
        let mut kb = [Idx4([0; 4]); 16];
        let mut tb = Blk([_mm256_setzero_pd(); 16]);
        let mut db = Blk([_mm256_setzero_pd(); 16]);
        let mut eb = Blk([_mm256_setzero_pd(); 16]);
        // pass 1 of slot b: rotation r, half at lane h4 (0 or 4), against J data (xj, yj)
        macro_rules! prep {
            ($b:expr, $r:expr, $h4:expr, $xj:expr, $yj:expr) => {{
                let (b, r, h4) = ($b, $r, $h4);
                let dx = _mm256_sub_pd(_mm256_load_pd(rx.0[r].as_ptr().add(h4)), $xj);
                let dy = _mm256_sub_pd(_mm256_load_pd(ry.0[r].as_ptr().add(h4)), $yj);
                let s = _mm256_fmadd_pd(dx, dx, _mm256_mul_pd(dy, dy));
                let (k, t) = index4(s_lo, base, half, s);
                _mm256_store_si256(kb[b].0.as_mut_ptr() as *mut __m256i, k);
                tb.0[b] = t;
                db.0[b] = dx;
                eb.0[b] = dy;
            }};
        }
        // pass 2 of slot b: the pair updates of rotation r's half h4
        macro_rules! pair {
            ($b:expr, $r:expr, $h4:expr, $fxj:expr, $fyj:expr, $auj:expr, $avj:expr) => {{
                let (b, r, h4) = ($b, $r, $h4);
                let (dx, dy) = (db.0[b], eb.0[b]);
                let (a, w2) = lines4(cf, kb[b].0.as_ptr(), tb.0[b]);
                let fxr = _mm256_load_pd(rfx.0[r].as_ptr().add(h4));
                let fyr = _mm256_load_pd(rfy.0[r].as_ptr().add(h4));
                let wj = _mm256_mul_pd(w2, _mm256_fmsub_pd(dx, $fyj, _mm256_mul_pd(dy, $fxj)));
                let wi = _mm256_mul_pd(w2, _mm256_fmsub_pd(dx, fyr, _mm256_mul_pd(dy, fxr)));
                let pru = ru.0[r].as_mut_ptr().add(h4);
                let prv = rv.0[r].as_mut_ptr().add(h4);
                _mm256_store_pd(pru, _mm256_fmadd_pd(a, $fxj, _mm256_fnmadd_pd(wj, dy, _mm256_load_pd(pru))));
                _mm256_store_pd(prv, _mm256_fmadd_pd(a, $fyj, _mm256_fmadd_pd(wj, dx, _mm256_load_pd(prv))));
                $auj = _mm256_fmadd_pd(a, fxr, _mm256_fnmadd_pd(wi, dy, $auj));
                $avj = _mm256_fmadd_pd(a, fyr, _mm256_fmadd_pd(wi, dx, $avj));
            }};
        }
        // the tile's points twice over: rotation r is the 8 doubles from r on
        let mut dbl = Rot([[0.0; 8]; 8]);
        for ti in 0..nt {
            let i0 = 8 * ti;
            // SAFETY: the tile loads stay below 8 ⌈n/8⌉ ≤ n + PAD (asserted above); the stack arrays are
            // indexed by r < 8, slots < 16 and h4 + 4 ≤ 8 (dbl, 64 doubles, at 16 c + r + 8 ≤ 64 for c < 4); line offsets
            // come from `index4` on pair distances inside the table (the caller's range check); the caller has
            // avx2 and fma.
            unsafe {
                for (c, p) in [px, py, pfx, pfy].into_iter().enumerate() {
                    let lo = _mm256_loadu_pd(p.add(i0));
                    let hi = _mm256_loadu_pd(p.add(i0 + 4));
                    let d = (dbl.0.as_mut_ptr() as *mut f64).add(16 * c);
                    _mm256_store_pd(d, lo);
                    _mm256_store_pd(d.add(4), hi);
                    _mm256_store_pd(d.add(8), lo);
                    _mm256_store_pd(d.add(12), hi);
                }
                for r in 0..8 {
                    for (c, rot) in [&mut rx, &mut ry, &mut rfx, &mut rfy].into_iter().enumerate() {
                        let d = (dbl.0.as_ptr() as *const f64).add(16 * c + r);
                        _mm256_store_pd(rot.0[r].as_mut_ptr(), _mm256_loadu_pd(d));
                        _mm256_store_pd(rot.0[r].as_mut_ptr().add(4), _mm256_loadu_pd(d.add(4)));
                    }
                }
                ru.0 = zero.0;
                rv.0 = zero.0;
                // diagonal tile: pairs {l, l + r}, r = 1, 2, 3, and l < 4 for r = 4 (lanes 4..8 of r = 4 are
                // masked off: that half is skipped); J = the tile unrotated
                let xi = [_mm256_loadu_pd(px.add(i0)), _mm256_loadu_pd(px.add(i0 + 4))];
                let yi = [_mm256_loadu_pd(py.add(i0)), _mm256_loadu_pd(py.add(i0 + 4))];
                let fxi = [_mm256_loadu_pd(pfx.add(i0)), _mm256_loadu_pd(pfx.add(i0 + 4))];
                let fyi = [_mm256_loadu_pd(pfy.add(i0)), _mm256_loadu_pd(pfy.add(i0 + 4))];
                let mut auj = [_mm256_loadu_pd(pu.add(i0)), _mm256_loadu_pd(pu.add(i0 + 4))];
                let mut avj = [_mm256_loadu_pd(pv.add(i0)), _mm256_loadu_pd(pv.add(i0 + 4))];
                for r in 1..5 {
                    prep!(r, r, 0, xi[0], yi[0]);
                    if r < 4 {
                        prep!(8 + r, r, 4, xi[1], yi[1]);
                    }
                }
                for r in 1..5 {
                    pair!(r, r, 0, fxi[0], fyi[0], auj[0], avj[0]);
                    if r < 4 {
                        pair!(8 + r, r, 4, fxi[1], fyi[1], auj[1], avj[1]);
                    }
                }
                _mm256_storeu_pd(pu.add(i0), auj[0]);
                _mm256_storeu_pd(pu.add(i0 + 4), auj[1]);
                _mm256_storeu_pd(pv.add(i0), avj[0]);
                _mm256_storeu_pd(pv.add(i0 + 4), avj[1]);
                for tj in ti + 1..nt {
                    let j0 = 8 * tj;
                    let xj = [_mm256_loadu_pd(px.add(j0)), _mm256_loadu_pd(px.add(j0 + 4))];
                    let yj = [_mm256_loadu_pd(py.add(j0)), _mm256_loadu_pd(py.add(j0 + 4))];
                    let fxj = [_mm256_loadu_pd(pfx.add(j0)), _mm256_loadu_pd(pfx.add(j0 + 4))];
                    let fyj = [_mm256_loadu_pd(pfy.add(j0)), _mm256_loadu_pd(pfy.add(j0 + 4))];
                    let mut auj = [_mm256_loadu_pd(pu.add(j0)), _mm256_loadu_pd(pu.add(j0 + 4))];
                    let mut avj = [_mm256_loadu_pd(pv.add(j0)), _mm256_loadu_pd(pv.add(j0 + 4))];
                    for r in 0..8 {
                        prep!(r, r, 0, xj[0], yj[0]);
                        prep!(8 + r, r, 4, xj[1], yj[1]);
                    }
                    // the two halves of rotation r interleaved (independent chains)
                    for r in 0..8 {
                        pair!(r, r, 0, fxj[0], fyj[0], auj[0], avj[0]);
                        pair!(8 + r, r, 4, fxj[1], fyj[1], auj[1], avj[1]);
                    }
                    _mm256_storeu_pd(pu.add(j0), auj[0]);
                    _mm256_storeu_pd(pu.add(j0 + 4), auj[1]);
                    _mm256_storeu_pd(pv.add(j0), avj[0]);
                    _mm256_storeu_pd(pv.add(j0 + 4), avj[1]);
                }
                // un-rotate the tile's accumulators (lane l of rotation r is point l + r), in order r = 0..8
                for m in 0..8 {
                    let (mut su, mut sv) = (*pu.add(i0 + m), *pv.add(i0 + m));
                    for r in 0..8 {
                        su += ru.0[r][(m + 8 - r) & 7];
                        sv += rv.0[r][(m + 8 - r) & 7];
                    }
                    *pu.add(i0 + m) = h10.mul_add(*pfx.add(i0 + m), su);
                    *pv.add(i0 + m) = h10.mul_add(*pfy.add(i0 + m), sv);
                }
            }
        }
        // the n mod 8 points past the last full tile: row by row against every earlier point (chunks of 8 as
        // two halves, lanes j ≥ i masked; a half with no lane j < i skipped), u_j through memory
        let iota = _mm256_set_epi64x(3, 2, 1, 0);
        for i in 8 * nt..n {
            // SAFETY: the loads at j0 + 4 ≤ 8 ⌈i/8⌉ stay below 8 ⌈n/8⌉ ≤ n + PAD (asserted above); line offsets
            // come from `index4` on pair distances inside the table (the caller's range check); the caller has
            // avx2 and fma.
            unsafe {
                let xi = _mm256_set1_pd(*px.add(i));
                let yi = _mm256_set1_pd(*py.add(i));
                let fxi = _mm256_set1_pd(*pfx.add(i));
                let fyi = _mm256_set1_pd(*pfy.add(i));
                let mut au = [_mm256_setzero_pd(); 2];
                let mut av = [_mm256_setzero_pd(); 2];
                let nh = i.div_ceil(4); // halves with a lane j < i
                let mut h0 = 0;
                while h0 < nh {
                    let h1 = (h0 + 8).min(nh);
                    for h in h0..h1 {
                        let j0 = 4 * h;
                        let dx = _mm256_sub_pd(xi, _mm256_loadu_pd(px.add(j0)));
                        let dy = _mm256_sub_pd(yi, _mm256_loadu_pd(py.add(j0)));
                        let s = _mm256_fmadd_pd(dx, dx, _mm256_mul_pd(dy, dy));
                        let (k, t) = index4(s_lo, base, half, s);
                        _mm256_store_si256(kb[h - h0].0.as_mut_ptr() as *mut __m256i, k);
                        tb.0[h - h0] = t;
                        db.0[h - h0] = dx;
                        eb.0[h - h0] = dy;
                    }
                    for h in h0..h1 {
                        let j0 = 4 * h;
                        let fxj = _mm256_loadu_pd(pfx.add(j0));
                        let fyj = _mm256_loadu_pd(pfy.add(j0));
                        let (dx, dy) = (db.0[h - h0], eb.0[h - h0]);
                        let (mut a, mut w2) = lines4(cf, kb[h - h0].0.as_ptr(), tb.0[h - h0]);
                        if j0 + 4 > i {
                            let m = _mm256_castsi256_pd(_mm256_cmpgt_epi64(_mm256_set1_epi64x((i - j0) as i64), iota));
                            a = _mm256_and_pd(a, m);
                            w2 = _mm256_and_pd(w2, m);
                        }
                        let wj = _mm256_mul_pd(w2, _mm256_fmsub_pd(dx, fyj, _mm256_mul_pd(dy, fxj)));
                        let wi = _mm256_mul_pd(w2, _mm256_fmsub_pd(dx, fyi, _mm256_mul_pd(dy, fxi)));
                        let lane = h & 1;
                        au[lane] = _mm256_fmadd_pd(a, fxj, _mm256_fnmadd_pd(wj, dy, au[lane]));
                        av[lane] = _mm256_fmadd_pd(a, fyj, _mm256_fmadd_pd(wj, dx, av[lane]));
                        let uj = _mm256_loadu_pd(pu.add(j0));
                        let vj = _mm256_loadu_pd(pv.add(j0));
                        _mm256_storeu_pd(pu.add(j0), _mm256_fmadd_pd(a, fxi, _mm256_fnmadd_pd(wi, dy, uj)));
                        _mm256_storeu_pd(pv.add(j0), _mm256_fmadd_pd(a, fyi, _mm256_fmadd_pd(wi, dx, vj)));
                    }
                    h0 = h1;
                }
                let su = reduce8(au[0], au[1]);
                let sv = reduce8(av[0], av[1]);
                *pu.add(i) += su + h10 * *pfx.add(i);
                *pv.add(i) += sv + h10 * *pfy.add(i);
            }
        }
    }

    #[repr(C, align(64))]
    struct Idx([u64; 8]);
    #[repr(C, align(64))]
    struct Kb([Idx; 8]);

    /// Interval offsets (in doubles, relative to the table start) and t = s − centre.
    #[inline]
    #[target_feature(enable = "avx512f,fma")]
    unsafe fn index8(s_lo: __m512d, base: __m512i, half: __m512i, s: __m512d) -> (__m512i, __m512d) {
        // s < s_hi is guaranteed by the caller's table-range check (a NaN maps to s_lo)
        let scl = _mm512_max_pd(s, s_lo);
        let hi = _mm512_srli_epi64::<{ SHIFT }>(_mm512_castpd_si512(scl));
        let k = _mm512_slli_epi64::<3>(_mm512_sub_epi64(hi, base));
        let c = _mm512_castsi512_pd(_mm512_or_si512(_mm512_slli_epi64::<{ SHIFT }>(hi), half));
        (k, _mm512_sub_pd(s, c))
    }

    /// (A, 2A') from 8 line offsets in memory at kp.
    #[inline]
    #[target_feature(enable = "avx512f,fma")]
    unsafe fn lines8<const EO: bool>(cf: *const f64, kp: *const u64, t: __m512d) -> (__m512d, __m512d) {
        // SAFETY: the caller passes 8 readable line offsets at kp, each the start of a 64-byte aligned line of
        // the table at cf (from `index8` on s inside the table).
        unsafe {
            let ld = |m: usize| std::ptr::read_volatile(kp.add(m)) as usize;
            let r0 = _mm512_load_pd(cf.add(ld(0)));
            let r1 = _mm512_load_pd(cf.add(ld(1)));
            let r2 = _mm512_load_pd(cf.add(ld(2)));
            let r3 = _mm512_load_pd(cf.add(ld(3)));
            let r4 = _mm512_load_pd(cf.add(ld(4)));
            let r5 = _mm512_load_pd(cf.add(ld(5)));
            let r6 = _mm512_load_pd(cf.add(ld(6)));
            let r7 = _mm512_load_pd(cf.add(ld(7)));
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
            if EO {
                // A = E(u) + t O(u), u = t²; 2A' = 2O + 4t E'(u) + 4u O'(u): two independent
                // Horner chains of depth 3 instead of one of depth 8 (the t terms are
                // ready before the coefficients arrive)
                let u = _mm512_mul_pd(t, t);
                let t2 = _mm512_add_pd(t, t);
                let t4 = _mm512_add_pd(t2, t2);
                let u4 = _mm512_mul_pd(t2, t2);
                let mut e = _mm512_fmadd_pd(c6, u, c4);
                let mut de = _mm512_fmadd_pd(c6, u, e);
                e = _mm512_fmadd_pd(e, u, c2);
                de = _mm512_fmadd_pd(de, u, e);
                e = _mm512_fmadd_pd(e, u, c0);
                let mut o = _mm512_fmadd_pd(c7, u, c5);
                let mut dod = _mm512_fmadd_pd(c7, u, o);
                o = _mm512_fmadd_pd(o, u, c3);
                dod = _mm512_fmadd_pd(dod, u, o);
                o = _mm512_fmadd_pd(o, u, c1);
                let a = _mm512_fmadd_pd(t, o, e);
                let w2 = _mm512_fmadd_pd(u4, dod, _mm512_fmadd_pd(t4, de, _mm512_add_pd(o, o)));
                return (a, w2);
            }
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
            (a, _mm512_add_pd(d, d))
        }
    }

    /// Rotation index: lane l takes lane (l + r) mod 8.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn rot_idx(r: usize) -> __m512i {
        let r = r as i64;
        _mm512_set_epi64(
            (7 + r) & 7,
            (6 + r) & 7,
            (5 + r) & 7,
            (4 + r) & 7,
            (3 + r) & 7,
            (2 + r) & 7,
            (1 + r) & 7,
            r & 7,
        )
    }

    /// Tiled symmetric sum: tiles of 8 points; a tile pair (I, J), I < J, is 8 vectors of
    /// 8 pairs (lane l: point (l + r) mod 8 of I with point l of J, r = 0..8), the J
    /// accumulators in registers, I's rotated data and accumulators in aligned stack
    /// arrays; the diagonal tile uses r = 1..3 and half of r = 4. Each block of vectors
    /// is done in two passes: (1) distances, line offsets and t for all its vectors,
    /// (2) line loads, transpose, polynomial and the pair updates; so the line loads'
    /// addresses are known early and the out-of-order window holds independent work.
    /// No horizontal sums, no misaligned read-modify-write of u_j. Needs buffers of
    /// length ≥ 8 ⌈n/8⌉ (PAD = 8) with zero forces past n, every pair s below the table
    /// end, and sc.u, sc.v zero on entry.
    ///
    /// # Safety
    /// The CPU has avx512f and fma; the buffers meet [`check_scratch`].
    #[target_feature(enable = "avx512f,fma")]
    pub unsafe fn sym_tiled(tab: &Table, n: usize, sc: &mut Scratch<'_>) {
        #[repr(C, align(64))]
        struct Rot([[__m512d; 8]; 6]);
        #[repr(C, align(64))]
        struct Tb([__m512d; 8]);
        let (h10, _) = tab.eval(0.0);
        let cf = tab.ptr();
        let s_lo = _mm512_set1_pd(tab.s_lo);
        let base = _mm512_set1_epi64(tab.base as i64);
        let half = _mm512_set1_epi64(HALF as i64);
        let nt = n / 8;
        let nr = n.div_ceil(8);
        assert!(sc.x.len() >= 8 * nr && sc.y.len() >= 8 * nt && sc.fx.len() >= 8 * nt && sc.fy.len() >= 8 * nt);
        assert!(sc.u.len() >= 8 * nr && sc.v.len() >= 8 * nr);
        let px = sc.x.as_ptr();
        let py = sc.y.as_ptr();
        let pfx = sc.fx.as_ptr();
        let pfy = sc.fy.as_ptr();
        let pu = sc.u.as_mut_ptr();
        let pv = sc.v.as_mut_ptr();
        let h10v = _mm512_set1_pd(h10);
        let mut rot = Rot([[_mm512_setzero_pd(); 8]; 6]);
        let mut kb = Kb([
            Idx([0; 8]),
            Idx([0; 8]),
            Idx([0; 8]),
            Idx([0; 8]),
            Idx([0; 8]),
            Idx([0; 8]),
            Idx([0; 8]),
            Idx([0; 8]),
        ]);
        let mut tb = Tb([_mm512_setzero_pd(); 8]);
        // one vector of pairs, pass 2: rotated I data at r against (xj, yj, fxj, fyj)
        macro_rules! pair {
            ($r:expr, $xj:expr, $yj:expr, $fxj:expr, $fyj:expr, $auj:ident, $avj:ident, $mask:expr) => {{
                let r = $r;
                let (xr, yr, fxr, fyr) = (rot.0[0][r], rot.0[1][r], rot.0[2][r], rot.0[3][r]);
                let dx = _mm512_sub_pd(xr, $xj);
                let dy = _mm512_sub_pd(yr, $yj);
                let (mut a, mut w2) = lines8::<true>(cf, kb.0[r].0.as_ptr(), tb.0[r]);
                if $mask != 0xFF {
                    a = _mm512_maskz_mov_pd($mask, a);
                    w2 = _mm512_maskz_mov_pd($mask, w2);
                }
                let wj = _mm512_mul_pd(w2, _mm512_fmsub_pd(dx, $fyj, _mm512_mul_pd(dy, $fxj)));
                let wi = _mm512_mul_pd(w2, _mm512_fmsub_pd(dx, fyr, _mm512_mul_pd(dy, fxr)));
                rot.0[4][r] = _mm512_fmadd_pd(a, $fxj, _mm512_fnmadd_pd(wj, dy, rot.0[4][r]));
                rot.0[5][r] = _mm512_fmadd_pd(a, $fyj, _mm512_fmadd_pd(wj, dx, rot.0[5][r]));
                $auj = _mm512_fmadd_pd(a, fxr, _mm512_fnmadd_pd(wi, dy, $auj));
                $avj = _mm512_fmadd_pd(a, fyr, _mm512_fmadd_pd(wi, dx, $avj));
            }};
        }
        // pass 1 for vector r
        macro_rules! prep {
            ($r:expr, $xj:expr, $yj:expr) => {{
                let r = $r;
                let dx = _mm512_sub_pd(rot.0[0][r], $xj);
                let dy = _mm512_sub_pd(rot.0[1][r], $yj);
                let s = _mm512_fmadd_pd(dx, dx, _mm512_mul_pd(dy, dy));
                let (k, t) = index8(s_lo, base, half, s);
                _mm512_store_si512(kb.0[r].0.as_mut_ptr() as *mut __m512i, k);
                tb.0[r] = t;
            }};
        }
        for ti in 0..nt {
            let i0 = 8 * ti;
            // SAFETY: the tile loads stay below 8 ⌈n/8⌉ ≤ n + PAD (asserted above); line offsets come from
            // `index8` on pair distances inside the table (the caller's range check); the caller has avx512f
            // and fma.
            unsafe {
                let xi = _mm512_loadu_pd(px.add(i0));
                let yi = _mm512_loadu_pd(py.add(i0));
                let fxi = _mm512_loadu_pd(pfx.add(i0));
                let fyi = _mm512_loadu_pd(pfy.add(i0));
                for r in 0..8 {
                    let idx = rot_idx(r);
                    rot.0[0][r] = _mm512_permutexvar_pd(idx, xi);
                    rot.0[1][r] = _mm512_permutexvar_pd(idx, yi);
                    rot.0[2][r] = _mm512_permutexvar_pd(idx, fxi);
                    rot.0[3][r] = _mm512_permutexvar_pd(idx, fyi);
                    rot.0[4][r] = _mm512_setzero_pd();
                    rot.0[5][r] = _mm512_setzero_pd();
                }
                // diagonal tile: pairs {l, l + r}, r = 1, 2, 3, and l < 4 for r = 4
                let mut auj = _mm512_loadu_pd(pu.add(i0));
                let mut avj = _mm512_loadu_pd(pv.add(i0));
                for r in 1..5 {
                    prep!(r, xi, yi);
                }
                for r in 1..4 {
                    pair!(r, xi, yi, fxi, fyi, auj, avj, 0xFF);
                }
                pair!(4, xi, yi, fxi, fyi, auj, avj, 0x0F);
                _mm512_storeu_pd(pu.add(i0), auj);
                _mm512_storeu_pd(pv.add(i0), avj);
                for tj in ti + 1..nt {
                    let j0 = 8 * tj;
                    let xj = _mm512_loadu_pd(px.add(j0));
                    let yj = _mm512_loadu_pd(py.add(j0));
                    let fxj = _mm512_loadu_pd(pfx.add(j0));
                    let fyj = _mm512_loadu_pd(pfy.add(j0));
                    let mut auj = _mm512_loadu_pd(pu.add(j0));
                    let mut avj = _mm512_loadu_pd(pv.add(j0));
                    for r in 0..8 {
                        prep!(r, xj, yj);
                    }
                    for r in 0..8 {
                        pair!(r, xj, yj, fxj, fyj, auj, avj, 0xFF);
                    }
                    _mm512_storeu_pd(pu.add(j0), auj);
                    _mm512_storeu_pd(pv.add(j0), avj);
                }
                // un-rotate the tile's accumulators (lane l of rotation r is point l + r)
                let mut su = _mm512_loadu_pd(pu.add(i0));
                let mut sv = _mm512_loadu_pd(pv.add(i0));
                for r in 0..8 {
                    let idx = rot_idx(8 - r);
                    su = _mm512_add_pd(su, _mm512_permutexvar_pd(idx, rot.0[4][r]));
                    sv = _mm512_add_pd(sv, _mm512_permutexvar_pd(idx, rot.0[5][r]));
                }
                su = _mm512_fmadd_pd(h10v, fxi, su);
                sv = _mm512_fmadd_pd(h10v, fyi, sv);
                _mm512_storeu_pd(pu.add(i0), su);
                _mm512_storeu_pd(pv.add(i0), sv);
            }
        }
        // the n mod 8 points past the last full tile: row by row against every earlier
        // point (chunks of 8, lanes j ≥ i masked), u_j through aligned memory
        for i in 8 * nt..n {
            // SAFETY: the tile loads stay below 8 ⌈n/8⌉ ≤ n + PAD (asserted above); line offsets come from
            // `index8` on pair distances inside the table (the caller's range check); the caller has avx512f
            // and fma.
            unsafe {
                let xi = _mm512_set1_pd(*px.add(i));
                let yi = _mm512_set1_pd(*py.add(i));
                let fxi = _mm512_set1_pd(*pfx.add(i));
                let fyi = _mm512_set1_pd(*pfy.add(i));
                let mut au = _mm512_setzero_pd();
                let mut av = _mm512_setzero_pd();
                let nc = i.div_ceil(8);
                let mut c0 = 0;
                while c0 < nc {
                    let c1 = (c0 + 8).min(nc);
                    for c in c0..c1 {
                        let j0 = 8 * c;
                        let dx = _mm512_sub_pd(xi, _mm512_loadu_pd(px.add(j0)));
                        let dy = _mm512_sub_pd(yi, _mm512_loadu_pd(py.add(j0)));
                        let s = _mm512_fmadd_pd(dx, dx, _mm512_mul_pd(dy, dy));
                        let (k, t) = index8(s_lo, base, half, s);
                        _mm512_store_si512(kb.0[c - c0].0.as_mut_ptr() as *mut __m512i, k);
                        tb.0[c - c0] = t;
                    }
                    for c in c0..c1 {
                        let j0 = 8 * c;
                        let xj = _mm512_loadu_pd(px.add(j0));
                        let yj = _mm512_loadu_pd(py.add(j0));
                        let fxj = _mm512_loadu_pd(pfx.add(j0));
                        let fyj = _mm512_loadu_pd(pfy.add(j0));
                        let dx = _mm512_sub_pd(xi, xj);
                        let dy = _mm512_sub_pd(yi, yj);
                        let (mut a, mut w2) = lines8::<true>(cf, kb.0[c - c0].0.as_ptr(), tb.0[c - c0]);
                        if j0 + 8 > i {
                            let m: __mmask8 = ((1u32 << (i - j0)) - 1) as __mmask8;
                            a = _mm512_maskz_mov_pd(m, a);
                            w2 = _mm512_maskz_mov_pd(m, w2);
                        }
                        let wj = _mm512_mul_pd(w2, _mm512_fmsub_pd(dx, fyj, _mm512_mul_pd(dy, fxj)));
                        let wi = _mm512_mul_pd(w2, _mm512_fmsub_pd(dx, fyi, _mm512_mul_pd(dy, fxi)));
                        au = _mm512_fmadd_pd(a, fxj, _mm512_fnmadd_pd(wj, dy, au));
                        av = _mm512_fmadd_pd(a, fyj, _mm512_fmadd_pd(wj, dx, av));
                        let uj = _mm512_loadu_pd(pu.add(j0));
                        let vj = _mm512_loadu_pd(pv.add(j0));
                        _mm512_storeu_pd(pu.add(j0), _mm512_fmadd_pd(a, fxi, _mm512_fnmadd_pd(wi, dy, uj)));
                        _mm512_storeu_pd(pv.add(j0), _mm512_fmadd_pd(a, fyi, _mm512_fmadd_pd(wi, dx, vj)));
                    }
                    c0 = c1;
                }
                let su = _mm512_reduce_add_pd(au);
                let sv = _mm512_reduce_add_pd(av);
                *pu.add(i) += su + h10 * *pfx.add(i);
                *pv.add(i) += sv + h10 * *pfy.add(i);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[should_panic(expected = "n + PAD")]
    fn short_buffers_are_refused_before_any_unchecked_read() {
        let tab = Table::new(1.0, 0.045);
        let (mut x, mut y, mut fx, mut fy, mut u, mut v) =
            (vec![0.0; 10], vec![0.0; 10], vec![0.0; 10], vec![0.0; 10], vec![0.0; 10], vec![0.0; 10]);
        let mut sc = Scratch { x: &mut x, y: &mut y, fx: &mut fx, fy: &mut fy, u: &mut u, v: &mut v };
        velocities_sym(Path::detect(), &tab, 5, &mut sc);
    }

    #[test]
    fn detection_gives_a_path_this_cpu_has() {
        let p = Path::detect();
        assert_eq!(Path::named(p.name()), Some(p));
        assert_eq!(Path::detect(), p);
    }
}
