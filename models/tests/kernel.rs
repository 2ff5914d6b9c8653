use pisces_models::swimmer::kernel::exact::{Exact, stokes};

#[test]
fn scratch() {
    let d = 0.045;
    for &a in &[1e-8, 1e-4, 0.5, 1.0, 20.0] {
        let e = Exact::new(a, d);
        for &r in &[0.0, 0.001, 0.01, 0.0449, 0.1, 1.0, 10.0, 1000.0] {
            let (h1, h2) = e.coefficients(r);
            let (s1, s2) = stokes(d, r);
            let z: f64 = a * r;
            let k0 = if z > 0.0 { puruspe::Kn(0, z) } else { 0.0 };
            let k1 = if z > 0.0 { puruspe::Kn(1, z) } else { 0.0 };
            let tp = 2.0 * std::f64::consts::PI;
            let sing1 = (k0 + k1 / z - 1.0 / (z * z)) / tp + pisces_models::swimmer::kernel::exact::h1_shift(a);
            let sing2 = (2.0 / (z * z) - k0 - 2.0 * k1 / z) / (tp * r * r);
            println!("a={a:e} r={r:e}: H1={h1:.15e} H2={h2:.15e} | stokes {s1:.6e} {s2:.6e} | sing {sing1:.6e} {sing2:.6e}");
        }
    }
}
