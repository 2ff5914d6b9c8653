use pisces_core::ForwardModel;
use pisces_models::swimmer::*;
#[test]
fn scratch() {
    let c = SwimmerConfig { t_final: 2.0, ..Default::default() };
    let m = SwimmerModel::new(&c).unwrap();
    let t0 = std::time::Instant::now();
    let out = m.evaluate(&[1.0, 8.0]).unwrap();
    let el = t0.elapsed();
    let dx: f64 = out.chunks(2).map(|v| v[0] * 0.4).sum();
    println!("dx over T=2: {dx}, time {el:?} per step {:?}", el / m.steps() as u32);
}
