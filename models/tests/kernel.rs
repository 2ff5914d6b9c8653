use pisces_models::swimmer::kernel::exact::Exact;
use pisces_models::swimmer::kernel::{Brinkmanlet, FluidKernel};

#[test]
fn scratch() {
    for &d in &[1e-3, 0.045, 0.2] {
    for &a in &[0.0, 1e-8, 1e-3, 0.5, 1.0, 2.0, 20.0] {
        let t0 = std::time::Instant::now();
        let k = Brinkmanlet::new(a, d).unwrap();
        let dt = t0.elapsed();
        let e = Exact::new(a, d);
        let t0 = std::time::Instant::now();
        let mut worst = (0.0f64, 0.0f64, 0.0, 0.0);
        let mut cnt = 0;
        for i in 0..400 {
            let r = 1e-5 * (1.0f64 + i as f64 * 0.0531).exp() ;
            if r > 1500.0 { break; }
            cnt += 1;
            let (h1, h2) = e.coefficients(r);
            let (t1, t2) = k.coefficients(r);
            let e1 = (h1 - t1).abs() / h1.abs().max(0.1);
            let e2 = (h2 - t2).abs() / h2.abs();
            if e1 > worst.0 { worst.0 = e1; worst.2 = r; }
            if e2 > worst.1 { worst.1 = e2; worst.3 = r; }
        }
        let de = t0.elapsed() / cnt;
        println!("d={d} a={a:e} setup {dt:?} exact {de:?}/eval; table-vs-exact max err H1 {:.2e} (r={:.2e}) H2 {:.2e} (r={:.2e})", worst.0, worst.2, worst.1, worst.3);
    }}
}
