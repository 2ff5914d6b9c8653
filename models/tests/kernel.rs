use pisces_models::swimmer::kernel::exact::{Exact, stokes};
use pisces_models::swimmer::kernel::{Brinkmanlet, FluidKernel};

#[test]
fn scratch() {
    let d = 0.045;
    for &a in &[0.0, 1e-8, 1e-4, 0.5, 1.0, 20.0] {
        let t0 = std::time::Instant::now();
        let k = Brinkmanlet::new(a, d).unwrap();
        let dt = t0.elapsed();
        let e = Exact::new(a, d);
        let mut worst = (0.0f64, 0.0f64);
        for i in 0..200 {
            let r = 1e-4 * (1.0f64 + i as f64 * 0.0731).exp() ;
            if r > 1500.0 { break; }
            let (h1, h2) = e.coefficients(r);
            let (t1, t2) = k.coefficients(r);
            let e1 = (h1 - t1).abs() / h1.abs().max(1e-3);
            let e2 = (h2 - t2).abs() / h2.abs();
            worst.0 = worst.0.max(e1); worst.1 = worst.1.max(e2);
        }
        println!("a={a:e} setup {dt:?} table-vs-exact max rel err H1 {:.2e} H2 {:.2e}", worst.0, worst.1);
        for &r in &[0.0, 0.001, 0.01, 0.0449, 0.1, 1.0, 10.0, 1000.0] {
            let (h1, h2) = e.coefficients(r);
            let (s1, s2) = stokes(d, r);
            let z: f64 = a * r;
            let k0 = if z > 0.0 { puruspe::Kn(0, z) } else { 0.0 };
            let k1 = if z > 0.0 { puruspe::Kn(1, z) } else { 0.0 };
            let tp = 2.0 * std::f64::consts::PI;
            let sing1 = (k0 + k1 / z - 1.0 / (z * z)) / tp + if a > 0.0 {pisces_models::swimmer::kernel::exact::h1_shift(a)} else {0.0};
            let sing2 = (2.0 / (z * z) - k0 - 2.0 * k1 / z) / (tp * r * r);
            println!("a={a:e} r={r:e}: H1={h1:.15e} H2={h2:.15e} | stokes {s1:.6e} {s2:.6e} | sing {sing1:.6e} {sing2:.6e}");
        }
    }
}
