//! Fluid-kernel tests (docs/kernel.md): the regularized Brinkmanlet against an independent
//! Hankel-quadrature reference, the α = 0 closed form, the δ → 0 Bessel limit, the PDE by
//! finite differences, continuity as α → 0, and the API contract.

mod kernel_reference;

use kernel_reference as reference;
use pisces_core::ModelError;
use pisces_models::swimmer::kernel::{Brinkmanlet, CodePath, FluidKernel, Stokeslet};
use reference::{Rng, force_free, rel_err};

/// Heavy loops are trimmed in debug builds (same checks, fewer samples).
fn quick() -> bool {
    cfg!(debug_assertions)
}

fn vel(k: &dyn FluidKernel, x: &[f64], y: &[f64], fx: &[f64], fy: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let mut u = vec![0.0; x.len()];
    let mut v = vec![0.0; x.len()];
    k.velocities(x, y, fx, fy, &mut u, &mut v);
    (u, v)
}

#[test]
fn coefficients_match_hankel_reference() {
    let alphas: &[f64] = if quick() { &[1e-3, 1.0, 20.0] } else { &[1e-6, 1e-3, 0.5, 1.0, 2.0, 20.0] };
    let deltas: &[f64] = if quick() { &[1e-3, 0.2] } else { &[1e-3, 0.045, 0.2] };
    let mut worst: (f64, f64) = (0.0, 0.0);
    for &alpha in alphas {
        for &delta in deltas {
            let k = Brinkmanlet::new(alpha, delta).unwrap();
            // r/δ up to ~2e3 (the reference integrates ~r/δ half periods directly)
            let rs: Vec<f64> = [0.0, 0.01, 0.1, 0.249, 0.26, 0.9, 1.0, 1.7, 3.0, 10.0, 100.0, 2000.0]
                .iter()
                .map(|q| q * delta)
                .chain([0.3, 1.0, 3.0].into_iter().filter(|&r| r <= 2000.0 * delta))
                .collect();
            for &r in &rs {
                let (h1, h2) = k.coefficients(r);
                let (g1, g2) = reference::coefficients(alpha, delta, r);
                // H1 is compared on the scale of its variation, H2 relatively. Achieved:
                // ~4e-13 and ~3e-12 (docs/kernel.md); the bounds keep a ~30x margin for
                // other CPUs and are 100x inside what the 1e-9 velocity requirement allows
                let s1 = g1.abs().max(1.0 / (4.0 * std::f64::consts::PI));
                let e1 = (h1 - g1).abs() / s1;
                let e2 = (h2 - g2).abs() / g2.abs();
                worst.0 = worst.0.max(e1);
                worst.1 = worst.1.max(e2);
                assert!(
                    e1 < 1e-11 && e2 < 1e-10,
                    "alpha {alpha} delta {delta} r {r}: H1 {h1} vs {g1} ({e1:.1e}), H2 {h2} vs {g2} ({e2:.1e})"
                );
            }
        }
    }
    println!(
        "table vs Hankel reference: max error H1 {:.2e} (of max(|H1|, 1/4π)), H2 {:.2e} (relative)",
        worst.0, worst.1
    );
}

#[test]
fn exact_slow_path_matches_hankel_reference() {
    let cases: &[(f64, f64, f64)] =
        &[(1.0, 0.045, 0.03), (1.0, 0.045, 0.7), (20.0, 0.01, 0.5), (0.01, 0.2, 5.0), (2.0, 0.001, 0.002)];
    for &(alpha, delta, r) in cases {
        let k = Brinkmanlet::new(alpha, delta).unwrap();
        let (h1, h2) = k.coefficients_exact(r);
        let (g1, g2) = reference::coefficients(alpha, delta, r);
        assert!(
            (h1 - g1).abs() < 1e-12 * g1.abs().max(0.1) && (h2 - g2).abs() < 1e-11 * g2.abs(),
            "{alpha} {delta} {r}: ({h1}, {h2}) vs ({g1}, {g2})"
        );
    }
}

/// Random force-free sets at several spatial scales.
fn point_sets(rng: &mut Rng, delta: f64) -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut sets = Vec::new();
    let n = if quick() { 6 } else { 14 };
    for &size in &[0.3 * delta, 3.0 * delta, 1.0, 1.5e3_f64.min(1500.0 * delta)] {
        let x: Vec<f64> = (0..n).map(|_| size * rng.next()).collect();
        let y: Vec<f64> = (0..n).map(|_| size * rng.next()).collect();
        sets.push((x, y));
    }
    // a swimmer-like line plus a cluster
    let x: Vec<f64> =
        (0..n).map(|i| if i < n / 2 { i as f64 / n as f64 } else { 0.55 + 0.05 * (i as f64).cos() }).collect();
    let y: Vec<f64> = (0..n).map(|i| if i < n / 2 { 0.0 } else { 0.05 * (i as f64).sin() }).collect();
    sets.push((x, y));
    sets
}

#[test]
fn force_free_velocities_match_reference() {
    let mut rng = Rng(0x1234_5678_9abc_def1);
    let alphas: &[f64] = if quick() { &[0.0, 1.0] } else { &[0.0, 1e-4, 0.5, 1.0, 2.0, 20.0] };
    let deltas: &[f64] = if quick() { &[0.045] } else { &[1e-3, 0.045, 0.2] };
    let mut worst: f64 = 0.0;
    for &alpha in alphas {
        for &delta in deltas {
            let k = Brinkmanlet::new(alpha, delta).unwrap();
            for (x, y) in point_sets(&mut rng, delta) {
                let (fx, fy) = force_free(&mut rng, x.len());
                let (u, v) = vel(&k, &x, &y, &fx, &fy);
                let (ur, vr) = reference::velocities(alpha, delta, &x, &y, &fx, &fy);
                let e = rel_err(&u, &v, &ur, &vr);
                worst = worst.max(e);
                assert!(e < 1e-9, "alpha {alpha} delta {delta}: relative velocity error {e:.2e}");
            }
        }
    }
    println!("force-free velocities vs reference: max relative error {worst:.2e}");
}

#[test]
fn alpha_zero_is_the_closed_form_stokeslet() {
    let mut rng = Rng(7);
    for &delta in &[1e-3, 0.045, 0.2] {
        let b = Brinkmanlet::new(0.0, delta).unwrap();
        let s = Stokeslet::new(delta).unwrap();
        let mut worst: f64 = 0.0;
        for i in 0..400 {
            let r = 1e-6 * 1.06f64.powi(i);
            if r > 1e3 {
                break;
            }
            let (h1, h2) = b.coefficients(r);
            let (g1, g2) = reference::stokes(delta, r);
            let (c1, c2) = s.coefficients(r);
            assert!(
                (c1 - g1).abs() <= 1e-14 * g1.abs().max(0.08) && (c2 - g2).abs() <= 1e-14 * g2.abs(),
                "Stokeslet closed form at r {r}"
            );
            let e = ((h1 - g1).abs() / g1.abs().max(0.08)).max((h2 - g2).abs() / g2.abs());
            worst = worst.max(e);
        }
        println!("delta {delta}: table vs closed form {worst:.2e}");
        assert!(worst < 1e-11, "delta {delta}: table vs closed form {worst:.2e}");
        for (x, y) in point_sets(&mut rng, delta) {
            let (fx, fy) = force_free(&mut rng, x.len());
            let (u, v) = vel(&b, &x, &y, &fx, &fy);
            let (ur, vr) = vel(&s, &x, &y, &fx, &fy);
            assert!(rel_err(&u, &v, &ur, &vr) < 1e-10);
        }
    }
}

#[test]
fn small_delta_tends_to_the_singular_bessel_kernel() {
    // at r ≫ δ the regularized kernel approaches the δ = 0 one algebraically in δ/r
    for &(alpha, r) in &[(1.0, 1.0), (2.0, 0.3), (20.0, 0.2)] {
        let (s1, s2) = reference::singular(alpha, r);
        let mut prev = f64::INFINITY;
        for &delta in &[0.04, 0.02, 0.01, 0.005, 0.0025] {
            let (h1, h2) = Brinkmanlet::new(alpha, delta).unwrap().coefficients(r);
            let e = ((h1 - s1) / s1.abs().max(0.1)).abs().max(((h2 - s2) / s2).abs());
            let q = delta / r;
            assert!(e < 10.0 * q * q, "alpha {alpha} r {r} delta {delta}: {e:.2e}");
            assert!(e < 0.5 * prev, "no algebraic convergence: {e:.2e} after {prev:.2e}");
            prev = e;
        }
    }
}

#[test]
fn point_force_satisfies_the_brinkman_equations() {
    // Δv − α² v = ∇p − f φ_δ and ∇·v = 0, by 4th-order central differences, for the natural
    // velocity v = v_kernel − c f (the kernel's H1 carries the constant c = h1_shift(α) for
    // continuity as α → 0, spec §1; a constant velocity drops out of force-free sums)
    let delta: f64 = 0.045;
    let phi = |r2: f64| 3.0 * delta.powi(3) / (2.0 * std::f64::consts::PI * (r2 + delta * delta).powf(2.5));
    let f = (0.7, -0.4);
    for &alpha in &[0.0, 1.0, 5.0] {
        let k = Brinkmanlet::new(alpha, delta).unwrap();
        let velp = |x: f64, y: f64| {
            let (mut u, mut v, mut p) = ([0.0], [0.0], [0.0]);
            k.velocities_at(&[x], &[y], &[0.0], &[0.0], &[f.0], &[f.1], &mut u, &mut v);
            k.pressure_at(&[x], &[y], &[0.0], &[0.0], &[f.0], &[f.1], &mut p);
            (u[0], v[0], p[0])
        };
        for &(x, y) in &[(0.01, 0.02), (0.05, -0.03), (0.2, 0.1), (-0.7, 0.4)] {
            let h = 2e-3 * (x * x + y * y + delta * delta).sqrt();
            let d1 = |g: &dyn Fn(f64, f64) -> f64, ex: f64, ey: f64| {
                (-g(x + 2.0 * h * ex, y + 2.0 * h * ey) + 8.0 * g(x + h * ex, y + h * ey)
                    - 8.0 * g(x - h * ex, y - h * ey)
                    + g(x - 2.0 * h * ex, y - 2.0 * h * ey))
                    / (12.0 * h)
            };
            let d2 = |g: &dyn Fn(f64, f64) -> f64, ex: f64, ey: f64| {
                (-g(x + 2.0 * h * ex, y + 2.0 * h * ey) + 16.0 * g(x + h * ex, y + h * ey) - 30.0 * g(x, y)
                    + 16.0 * g(x - h * ex, y - h * ey)
                    - g(x - 2.0 * h * ex, y - 2.0 * h * ey))
                    / (12.0 * h * h)
            };
            let u = |a: f64, b: f64| velp(a, b).0;
            let v = |a: f64, b: f64| velp(a, b).1;
            let p = |a: f64, b: f64| velp(a, b).2;
            let (u0, v0, _) = velp(x, y);
            let c = reference::h1_shift(alpha);
            let (u0, v0) = (u0 - c * f.0, v0 - c * f.1);
            let ph = phi(x * x + y * y);
            let lap_u = d2(&u, 1.0, 0.0) + d2(&u, 0.0, 1.0);
            let lap_v = d2(&v, 1.0, 0.0) + d2(&v, 0.0, 1.0);
            let res_u = lap_u - alpha * alpha * u0 - d1(&p, 1.0, 0.0) + f.0 * ph;
            let res_v = lap_v - alpha * alpha * v0 - d1(&p, 0.0, 1.0) + f.1 * ph;
            let scale = lap_u.abs().max(lap_v.abs()).max(f.0.abs() * ph).max(1e-3);
            let div = d1(&u, 1.0, 0.0) + d1(&v, 0.0, 1.0);
            let dscale = d1(&u, 1.0, 0.0).abs().max(d1(&v, 0.0, 1.0).abs()).max(1e-6);
            assert!(
                res_u.abs() < 1e-5 * scale && res_v.abs() < 1e-5 * scale,
                "alpha {alpha} at ({x}, {y}): momentum residual ({res_u:.2e}, {res_v:.2e}) on scale {scale:.2e}"
            );
            assert!(
                div.abs() < 1e-6 * dscale,
                "alpha {alpha} at ({x}, {y}): divergence {div:.2e} on scale {dscale:.2e}"
            );
        }
    }
}

#[test]
fn continuous_as_alpha_tends_to_zero() {
    let delta = 0.045;
    let mut rng = Rng(99);
    let x: Vec<f64> = (0..20).map(|_| rng.next()).collect();
    let y: Vec<f64> = (0..20).map(|_| rng.next()).collect();
    let (fx, fy) = force_free(&mut rng, 20);
    let k0 = Brinkmanlet::new(0.0, delta).unwrap();
    let (u0, v0) = vel(&k0, &x, &y, &fx, &fy);
    let mut prev = f64::INFINITY;
    for &alpha in &[1e-1, 1e-2, 1e-3, 1e-4, 1e-6, 1e-8, 1e-12, 1e-19, 1e-100, 1e-300] {
        let k = Brinkmanlet::new(alpha, delta).unwrap();
        let (u, v) = vel(&k, &x, &y, &fx, &fy);
        let e = rel_err(&u, &v, &u0, &v0);
        // |Δu| ~ α² ln(1/α) for points within distance ~1
        let bound = 1.0 * alpha * alpha * (1.0 + (1.0 / alpha).ln()) + 1e-11;
        assert!(e <= bound, "alpha {alpha}: {e:.2e} > {bound:.2e}");
        assert!(e <= prev + 1e-12);
        prev = e;
        // the coefficients themselves (H1 included, thanks to the dropped constant)
        for &r in &[0.0, 0.01, 0.5, 2.0] {
            let (a1, a2) = k.coefficients(r);
            let (b1, b2) = k0.coefficients(r);
            let tol = 10.0 * alpha * alpha * (1.0 + (1.0 / alpha).ln()) * (1.0 + r * r) + 1e-11;
            assert!(
                (a1 - b1).abs() < tol && (a2 - b2).abs() < tol * b2.abs().max(1.0),
                "alpha {alpha} r {r}: H1 {a1} vs {b1}, H2 {a2} vs {b2} (tolerance {tol:.1e})"
            );
        }
    }
}

#[test]
fn code_paths_agree_and_are_deterministic() {
    let mut rng = Rng(3);
    for &n in &[1usize, 2, 7, 8, 9, 74, 148, 300] {
        let x: Vec<f64> = (0..n).map(|_| 2.0 * rng.next()).collect();
        let y: Vec<f64> = (0..n).map(|_| 2.0 * rng.next()).collect();
        let (fx, fy) = if n > 1 { force_free(&mut rng, n) } else { (vec![0.3], vec![-0.2]) };
        let mut k = Brinkmanlet::new(1.3, 0.045).unwrap();
        let (u, v) = vel(&k, &x, &y, &fx, &fy);
        let (u2, v2) = vel(&k, &x, &y, &fx, &fy);
        assert!(u.iter().zip(&u2).all(|(a, b)| a.to_bits() == b.to_bits()) && v == v2, "not deterministic");
        // targets = sources through velocities_at
        let (mut ut, mut vt) = (vec![0.0; n], vec![0.0; n]);
        k.velocities_at(&x, &y, &x, &y, &fx, &fy, &mut ut, &mut vt);
        assert!(rel_err(&ut, &vt, &u, &v) < 1e-13, "velocities_at vs velocities");
        // every path this CPU has gives the same bits (docs/performance.md, "One result on
        // every path")
        for path in [CodePath::Scalar, CodePath::Avx2, CodePath::Avx512] {
            if !k.set_code_path(path) {
                eprintln!("code_paths_agree: this CPU lacks {path}: skipped");
                continue;
            }
            let (us, vs) = vel(&k, &x, &y, &fx, &fy);
            let bits = |a: &[f64]| a.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert!(bits(&us) == bits(&u) && bits(&vs) == bits(&v), "{path} path differs in its bits at n = {n}");
        }
    }
}

#[test]
fn far_points_beyond_the_table_use_the_exact_path() {
    let k = Brinkmanlet::new(1.0, 0.045).unwrap();
    let x = [0.0, 0.3, 3000.0, 3000.2];
    let y = [0.0, 0.1, 0.0, -0.1];
    let fx = [1.0, -1.0, 0.5, -0.5];
    let fy = [0.2, -0.2, -0.3, 0.3];
    let (u, v) = vel(&k, &x, &y, &fx, &fy);
    let (ur, vr) = reference::velocities(1.0, 0.045, &x[..2], &y[..2], &fx[..2], &fy[..2]);
    // the two pairs are 3000 apart: each pair's velocity is its own up to ~e^{-3000}/r² terms
    assert!(
        (u[0] - ur[0]).abs() < 1e-9 * ur[0].abs().max(vr[0].abs())
            && (v[1] - vr[1]).abs() < 1e-9 * ur[0].abs().max(vr[0].abs())
    );
    let (h1, h2) = k.coefficients(2500.0);
    let (g1, g2) = k.coefficients_exact(2500.0);
    assert!((h1 - g1).abs() < 1e-12 && (h2 - g2).abs() < 1e-10 * g2.abs());
}

#[test]
fn invalid_parameters_are_config_errors() {
    let field = |e: ModelError| match e {
        ModelError::Config { field, .. } => field,
        other => panic!("expected a config error, got {other:?}"),
    };
    for a in [f64::NAN, -1e-3, 1e4, f64::INFINITY] {
        assert_eq!(field(Brinkmanlet::new(a, 0.045).unwrap_err()), "alpha");
    }
    for d in [0.0, -0.1, 1.5, f64::NAN] {
        assert_eq!(field(Brinkmanlet::new(1.0, d).unwrap_err()), "delta");
        assert_eq!(field(Stokeslet::new(d).unwrap_err()), "delta");
    }
    let k = Brinkmanlet::new(2.0, 0.1).unwrap();
    assert_eq!((k.alpha(), k.delta()), (2.0, 0.1));
}

#[test]
fn non_finite_positions_give_non_finite_velocities() {
    let k = Brinkmanlet::new(1.0, 0.045).unwrap();
    let (u, v) = vel(&k, &[0.0, f64::NAN, 0.5], &[0.0, 0.1, 0.2], &[1.0, -0.5, -0.5], &[0.0, 0.3, -0.3]);
    assert!(u.iter().chain(&v).any(|a| !a.is_finite()));
    let (u, _) = vel(&k, &[0.0, f64::INFINITY], &[0.0, 0.0], &[1.0, -1.0], &[0.0, 0.0]);
    assert!(u.iter().any(|a| !a.is_finite()));
}

#[test]
fn code_path_is_detected_once_and_overridden_explicitly() {
    let mut k = Brinkmanlet::new(1.0, 0.045).unwrap();
    let detected = k.code_path();
    assert_eq!(Brinkmanlet::new(2.0, 0.045).unwrap().code_path(), detected);
    assert!(k.set_code_path(CodePath::Scalar));
    assert_eq!(k.code_path(), "scalar");
    assert!("sse9".parse::<CodePath>().is_err(), "an unknown path is refused");
    for p in [CodePath::Avx2, CodePath::Avx512] {
        if !p.available() {
            assert!(!k.set_code_path(p), "{p}: a path the CPU lacks is refused");
            assert_eq!(k.code_path(), "scalar", "a refused override changes nothing");
        }
    }
    assert!(k.set_code_path(CodePath::Auto));
    assert_eq!(k.code_path(), detected);
}
