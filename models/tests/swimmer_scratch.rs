use pisces_core::ForwardModel;
use pisces_models::swimmer::*;
use pisces_models::swimmer::kernel::FluidKernel;
use pisces_models::swimmer::integrate::Workspace;
#[test]
fn scratch() {
    let c = SwimmerConfig { t_final: 0.2, dt_obs: 0.2, ..Default::default() };
    let m = SwimmerModel::new(&c).unwrap();
    let (sim, st) = m.instance(&[1.0, 8.0]).unwrap();
    let n = st.x.len();
    let mut ws = Workspace::new(n);
    let t0 = std::time::Instant::now();
    for _ in 0..100 { sim.forces(&st.x, &st.y, 0.1, &mut ws.fx, &mut ws.fy); }
    println!("forces {:?}", t0.elapsed() / 100);
    let t0 = std::time::Instant::now();
    for _ in 0..100 { sim.kernel().velocities(&st.x, &st.y, &ws.fx, &ws.fy, &mut ws.u, &mut ws.v); }
    println!("kernel {:?}", t0.elapsed() / 100);
    let t0 = std::time::Instant::now();
    let k = pisces_models::swimmer::kernel::Brinkmanlet::new(1.0, 0.045).unwrap();
    println!("setup {:?}", t0.elapsed());
    let t0 = std::time::Instant::now();
    for _ in 0..100 { k.velocities(&st.x, &st.y, &ws.fx, &ws.fy, &mut ws.u, &mut ws.v); }
    println!("kernel2 {:?}", t0.elapsed() / 100);
    let _ = m.evaluate(&[1.0, 8.0]);
}
