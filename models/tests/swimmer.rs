//! Swimmer model tests (spec: shared/spec/swimmer-model.md). Run times are kept short
//! with small T; the full T = 20 sanity checks are ignored in debug builds.

use pisces_core::{BuildContext, ForwardModel, ModelConfig, ModelError};
use pisces_models::swimmer::energy::{Body, Elastic, Gradient, Points, TravelingWave, curvature, standard_terms};
use pisces_models::swimmer::geometry::{Layout, Shape};
use pisces_models::swimmer::{BrinkmanletConfig, Observe, SwimmerConfig, SwimmerModel};
use std::f64::consts::PI;

// ---------------------------------------------------------------------------------------
// helpers
// ---------------------------------------------------------------------------------------

fn elastic(k_c: f64) -> Elastic {
    Elastic {
        k_c,
        k_t: 10000.0,
        k_hc: 0.8,
        k_ht: 10000.0,
        k_nt: 500.0,
        k_na: 10000.0,
        head_radius: 0.05,
        wave: TravelingWave { amplitude: 0.1, wavenumber: 2.0 * PI, omega: 4.0 * PI, phase: 0.3 },
    }
}

/// Initial points of `swimmers` spec swimmers, and a deterministic smooth deformation
/// of them (so every term has a non-trivial gradient).
fn deformed(swimmers: usize) -> (Layout, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let layout = Layout::new(50, 24).unwrap();
    let shape =
        Shape { layout, head_radius: 0.05, neck_gap: layout.ds(), swimmers, separation: 2.0, origin: [0.3, -0.2] };
    let (mut x0, mut y0) = (Vec::new(), Vec::new());
    shape.initial_points(&mut x0, &mut y0);
    let (mut x, mut y) = (x0.clone(), y0.clone());
    for i in 0..x.len() {
        let s = i as f64;
        x[i] += 0.004 * (1.7 * s).sin() + 0.002 * (0.3 * s).cos();
        y[i] += 0.03 * (0.2 * s).sin() + 0.003 * (2.3 * s).cos();
    }
    (layout, x0, y0, x, y)
}

fn config(t_final: f64) -> SwimmerConfig {
    SwimmerConfig { t_final, dt_obs: 0.2, ..Default::default() }
}

fn fluid(alpha: f64) -> Box<BrinkmanletConfig> {
    Box::new(BrinkmanletConfig { alpha, delta: 0.045 })
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

// ---------------------------------------------------------------------------------------
// energy
// ---------------------------------------------------------------------------------------

/// Every energy term's exact gradient (and the total's) agrees with central finite
/// differences of its energy, at a deformed shape and a time where the wave is non-zero.
/// Step h = 1e-6 on O(1) coordinates: truncation O(h² E''') ~ 1e-12·E''' and rounding
/// ~ ε E / h ~ 1e-10 E; tolerance 1e-6 relative to the term's largest gradient entry.
#[test]
fn energy_gradient_matches_finite_differences() {
    let (layout, x0, y0, x, y) = deformed(1);
    let terms = standard_terms(&layout, &elastic(8.0), Points { x: &x0, y: &y0 });
    assert_eq!(terms.len(), 6);
    let t = 0.137;
    let h = 1e-6;
    let n = layout.len();
    let check = |name: &str, energy: &dyn Fn(&[f64], &[f64]) -> f64, gx: &[f64], gy: &[f64]| {
        let scale = max_abs(gx).max(max_abs(gy));
        assert!(scale > 0.0, "{name}: zero gradient at a deformed shape");
        for i in 0..n {
            for dim in 0..2 {
                let (mut xp, mut yp) = (x.clone(), y.clone());
                let (mut xm, mut ym) = (x.clone(), y.clone());
                if dim == 0 {
                    xp[i] += h;
                    xm[i] -= h;
                } else {
                    yp[i] += h;
                    ym[i] -= h;
                }
                let fd = (energy(&xp, &yp) - energy(&xm, &ym)) / (2.0 * h);
                let g = if dim == 0 { gx[i] } else { gy[i] };
                assert!(
                    (g - fd).abs() <= 1e-6 * scale,
                    "{name}: point {i} dim {dim}: exact {g} vs finite difference {fd} (scale {scale})"
                );
            }
        }
    };
    for term in &terms {
        let (mut gx, mut gy) = (vec![0.0; n], vec![0.0; n]);
        term.add_gradient(Points { x: &x, y: &y }, t, &mut Gradient { x: &mut gx, y: &mut gy });
        let e = |x: &[f64], y: &[f64]| term.energy(Points { x, y }, t);
        check(term.name(), &e, &gx, &gy);
    }
    let body = Body { terms };
    let (mut gx, mut gy) = (vec![1.0; n], vec![1.0; n]); // gradient() overwrites
    body.gradient(Points { x: &x, y: &y }, t, &mut Gradient { x: &mut gx, y: &mut gy });
    let e = |x: &[f64], y: &[f64]| body.energy(Points { x, y }, t);
    check("total", &e, &gx, &gy);
}

/// The energy is invariant to rigid motions, so each swimmer's forces sum to zero and
/// exert no torque (about any point). Checked per swimmer for two swimmers at a deformed
/// shape, relative to Σ|f| and Σ|r||f| (rounding only: 1e-12).
#[test]
fn zero_total_force_and_torque_per_swimmer() {
    let (layout, x0, y0, x, y) = deformed(2);
    let n = layout.len();
    for i in 0..2 {
        let r = i * n..(i + 1) * n;
        let rest = Points { x: &x0[r.clone()], y: &y0[r.clone()] };
        let body = Body { terms: standard_terms(&layout, &elastic(8.0), rest) };
        let (mut gx, mut gy) = (vec![0.0; n], vec![0.0; n]);
        let p = Points { x: &x[r.clone()], y: &y[r.clone()] };
        body.gradient(p, 0.21, &mut Gradient { x: &mut gx, y: &mut gy });
        let (fx, fy): (f64, f64) = (gx.iter().sum(), gy.iter().sum());
        let fscale: f64 = gx.iter().zip(&gy).map(|(a, b)| a.hypot(*b)).sum();
        let torque: f64 = (0..n).map(|k| p.x[k] * gy[k] - p.y[k] * gx[k]).sum();
        let tscale: f64 = (0..n).map(|k| p.x[k].hypot(p.y[k]) * gx[k].hypot(gy[k])).sum();
        assert!(fscale > 1.0);
        assert!(
            fx.abs() <= 1e-12 * fscale && fy.abs() <= 1e-12 * fscale,
            "swimmer {i}: net force ({fx}, {fy}), scale {fscale}"
        );
        assert!(torque.abs() <= 1e-12 * tscale, "swimmer {i}: net torque {torque}, scale {tscale}");
    }
}

/// At rest the springs and the neck angle hold no energy; the head's curvature target
/// 1/H_r against the 24-gon's 2/(H_r(1 + cos dθ)) is the intended small prestress.
#[test]
fn rest_shape_energies() {
    let (layout, x0, y0, _, _) = deformed(1);
    let terms = standard_terms(&layout, &elastic(8.0), Points { x: &x0, y: &y0 });
    let p = Points { x: &x0, y: &y0 };
    for term in &terms {
        let e = term.energy(p, 0.0);
        match term.name() {
            "flagellum_springs" | "head_springs" | "neck_springs" | "neck_angle" => {
                assert!(e.abs() < 1e-20, "{} at rest: {e}", term.name())
            }
            _ => assert!(e > 0.0, "{} at rest: {e}", term.name()),
        }
    }
    let h = |m: usize| layout.head(m);
    let (dth, hr) = (layout.dtheta(), 0.05);
    let k = curvature([x0[h(23)], y0[h(23)]], [x0[h(0)], y0[h(0)]], [x0[h(1)], y0[h(1)]]);
    assert!((k - 2.0 / (hr * (1.0 + dth.cos()))).abs() < 1e-9 * k);
    // The spec's wave formula, evaluated directly and on a grid.
    let w = TravelingWave { amplitude: 0.1, wavenumber: 2.0 * PI, omega: 4.0 * PI, phase: 0.0 };
    let (s, t) = (0.3, 0.05);
    let want = -0.1
        * (2.0 * 2.0 * PI * (2.0 * PI * s - 4.0 * PI * t).cos()
            + (1.0 - s) * 4.0 * PI * PI * (2.0 * PI * s - 4.0 * PI * t).sin());
    assert!((w.curvature(s, t) - want).abs() < 1e-12);
}

// ---------------------------------------------------------------------------------------
// configuration
// ---------------------------------------------------------------------------------------

fn field_of(e: ModelError) -> String {
    match e {
        ModelError::Config { field, .. } => field,
        other => panic!("expected a config error, got {other:?}"),
    }
}

#[test]
fn config_from_toml_defaults_and_layout() {
    let cfg: Box<dyn ModelConfig> = toml::from_str(
        r#"
        type = "swimmer"
        infer = ["K_C", "alpha"]
        T = 0.8
        "#,
    )
    .unwrap();
    let m = cfg.build(&BuildContext::default()).unwrap();
    assert_eq!(m.param_names(), vec!["K_C", "alpha"]);
    assert_eq!(m.nominal(), Some(vec![8.0, 1.0]));
    let l = m.layout();
    assert_eq!(l.len(), 4);
    assert_eq!(l.channels, vec!["vx", "vy", "vx", "vy"]);

    let two: SwimmerConfig = toml::from_str(
        r#"
        swimmers = 2
        infer = ["delta", "neck_gap", "omega"]
        [fluid]
        type = "brinkmanlet"
        alpha = 0.5
        "#,
    )
    .unwrap();
    let m = SwimmerModel::new(&two).unwrap();
    assert_eq!(m.layout().len(), 100);
    assert_eq!(&m.layout().channels[..4], &["tail", "head", "tail", "head"]);
    assert_eq!(m.nominal(), Some(vec![0.045, 1.0 / 49.0, 4.0 * PI]));
    assert_eq!(m.steps(), 200_000);
    assert_eq!(m.observations(), 50);
}

#[test]
fn config_errors_name_the_field() {
    let bad = |f: &dyn Fn(&mut SwimmerConfig)| {
        let mut c = SwimmerConfig::default();
        f(&mut c);
        field_of(SwimmerModel::new(&c).unwrap_err())
    };
    assert_eq!(bad(&|c| c.infer = vec!["alpha".into(), "K_Q".into()]), "infer");
    assert_eq!(bad(&|c| c.infer = vec!["alpha".into(), "alpha".into()]), "infer");
    assert_eq!(bad(&|c| c.infer = vec!["dt".into()]), "infer");
    assert_eq!(bad(&|c| c.t_final = 1.0 + 0.1), "T");
    assert_eq!(bad(&|c| c.dt_obs = 0.4 + 0.5e-4), "T"); // T no longer a multiple
    assert_eq!(
        bad(&|c| {
            c.dt_obs = 0.25;
            c.t_final = 1.0;
            c.dt = 0.3
        }),
        "dt_obs"
    );
    assert_eq!(bad(&|c| c.dt = -1.0), "dt");
    assert_eq!(bad(&|c| c.swimmers = 0), "swimmers");
    assert_eq!(bad(&|c| c.n_f = 2), "N_F");
    assert_eq!(bad(&|c| c.n_h = 23), "N_H");
    assert_eq!(bad(&|c| c.h_r = 0.0), "H_r");
    assert_eq!(bad(&|c| c.k_c = -1.0), "K_C");
    assert_eq!(bad(&|c| c.observe = Some(Observe::Distances)), "observe");
    assert_eq!(bad(&|c| c.length_limits = [1.5, 2.0]), "length_limits");
    assert_eq!(bad(&|c| c.fluid = fluid(-1.0)), "alpha");
    // Rounding in T / dt_obs / dt is accepted.
    let c = SwimmerConfig { t_final: 0.1 + 0.2, dt_obs: 0.1, dt: 0.1 / 3.0, ..Default::default() };
    let m = SwimmerModel::new(&c).unwrap();
    assert_eq!((m.observations(), m.steps_per_observation()), (3, 3));
    // Unknown fields are rejected, in the swimmer and in the fluid.
    assert!(toml::from_str::<SwimmerConfig>("K_c = 1.0").is_err());
    assert!(toml::from_str::<SwimmerConfig>("[fluid]\ntype = \"brinkmanlet\"\nalfa = 1.0").is_err());
    // Wrong parameter count.
    let m = SwimmerModel::new(&config(0.2)).unwrap();
    assert_eq!(m.evaluate(&[1.0]), Err(ModelError::Dimension { expected: 2, got: 1 }));
    // Out-of-range parameters are an evaluation error, not a panic.
    assert!(matches!(m.evaluate(&[-1.0, 8.0]), Err(ModelError::Evaluation(_))));
    assert!(matches!(m.evaluate(&[1.0, f64::NAN]), Err(ModelError::Evaluation(_))));
}

// ---------------------------------------------------------------------------------------
// dynamics
// ---------------------------------------------------------------------------------------

/// Final positions of every point after `t_final` with time step `dt`.
fn final_points(dt: f64, t_final: f64) -> Vec<f64> {
    let c = SwimmerConfig { dt, t_final, dt_obs: t_final, ..Default::default() };
    let m = SwimmerModel::new(&c).unwrap();
    let (traj, _) = m.trajectory(&[1.0, 8.0], m.steps()).unwrap();
    let f = traj.frame(traj.len() - 1);
    f.x.iter().chain(f.y).copied().collect()
}

/// Forward Euler is first order: against a Δt/8 reference the errors at Δt and Δt/2 are
/// C(Δt − Δt/8) and C(Δt/2 − Δt/8) to leading order, ratio 7/3 (= 2.33; the ratio a
/// second-order method would give is 4.2). Δt = 2e-4 (3× inside the stability limit),
/// T = 0.2 (0.4 beats, the whole swimmer moving). Tolerance ±10 %: the O(Δt²) remainder
/// shifts the ratio by a relative O(Δt·|Euler error's next term|), measured ≈ 1 %.
#[test]
fn forward_euler_converges_first_order_in_dt() {
    let (dt, t) = (2e-4, 0.2);
    let reference = final_points(dt / 8.0, t);
    let err = |p: Vec<f64>| p.iter().zip(&reference).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
    let e1 = err(final_points(dt, t));
    let e2 = err(final_points(dt / 2.0, t));
    let ratio = e1 / e2;
    eprintln!("errors {e1:e} {e2:e}, ratio {ratio}");
    assert!(e1 > 1e-9, "errors too small to measure: {e1}");
    assert!((ratio - 7.0 / 3.0).abs() < 0.1 * 7.0 / 3.0, "error ratio {ratio}, want 7/3 for first order");
}

/// Shifting the beat phase by π mirrors the beat, and (the energy, the kernel and the
/// initial shape all being mirror symmetric) the whole trajectory in y: head point m maps
/// to head point N_H − m. Only rounding differs (summation order): 1e-10 on O(1) positions.
#[test]
fn phase_pi_mirrors_the_trajectory_in_y() {
    let run = |phase: f64| {
        let c = SwimmerConfig { phase, t_final: 0.6, dt_obs: 0.2, ..Default::default() };
        let m = SwimmerModel::new(&c).unwrap();
        m.trajectory(&[1.0, 8.0], 500).unwrap().0
    };
    let (a, b) = (run(0.0), run(PI));
    assert_eq!(a.len(), b.len());
    let l = a.layout;
    let mirror = |p: usize| if p < l.n_flagellum { p } else { l.head((l.n_head - (p - l.n_flagellum)) % l.n_head) };
    let mut worst: f64 = 0.0;
    let mut moved: f64 = 0.0;
    for f in 0..a.len() {
        let (fa, fb) = (a.frame(f), b.frame(f));
        for p in 0..l.len() {
            let q = mirror(p);
            worst = worst.max((fa.x[p] - fb.x[q]).abs()).max((fa.y[p] + fb.y[q]).abs());
            moved = moved.max(fa.y[p].abs());
        }
    }
    assert!(moved > 0.05, "the beat should bend the flagellum (max |y| {moved})");
    assert!(worst < 1e-10, "mirror mismatch {worst}");
}

/// Two swimmers d = 100 apart move like one: at α = 1 the Brinkmanlet decays like e^{−αr}
/// except for its potential part, ~ 1/(α² r²) = 1e-4 relative to the near field for the
/// force dipole of a force-free swimmer of size 1 (measured: 1e-6 of the largest
/// velocity). Each swimmer's head velocities agree with the lone swimmer's within 1e-4 of
/// the largest velocity; at d = 2 they differ by far more (checked, so the test can fail).
#[test]
fn far_apart_swimmers_move_like_one() {
    let t = 0.8;
    let one = SwimmerModel::new(&config(t)).unwrap().evaluate(&[1.0, 8.0]).unwrap();
    let two_cfg = SwimmerConfig { swimmers: 2, d: 100.0, observe: Some(Observe::HeadVelocity), ..config(t) };
    let two = SwimmerModel::new(&two_cfg).unwrap().evaluate(&[1.0, 8.0]).unwrap();
    assert_eq!(two.len(), 2 * one.len());
    let scale = max_abs(&one);
    assert!(scale > 0.01);
    let mut worst: f64 = 0.0;
    for (k, v) in one.chunks(2).enumerate() {
        for s in 0..2 {
            let w = &two[4 * k + 2 * s..4 * k + 2 * s + 2];
            worst = worst.max((v[0] - w[0]).abs()).max((v[1] - w[1]).abs());
        }
    }
    eprintln!("far-apart mismatch {worst:e} (scale {scale:e})");
    assert!(worst < 1e-4 * scale, "mismatch {worst} vs scale {scale}");
    let near_cfg = SwimmerConfig { swimmers: 2, d: 2.0, observe: Some(Observe::HeadVelocity), ..config(t) };
    let near = SwimmerModel::new(&near_cfg).unwrap().evaluate(&[1.0, 8.0]).unwrap();
    let near_worst = one
        .chunks(2)
        .zip(near.chunks(4))
        .fold(0.0_f64, |m, (v, w)| m.max((v[0] - w[0]).abs()).max((v[1] - w[1]).abs()));
    eprintln!("at d = 2: mismatch {near_worst:e}");
    assert!(near_worst > 10.0 * worst, "d = 2 should interact visibly: {near_worst} vs {worst}");
}

/// Δt far above the stability limit (~6.6e-4 at K_C = 8): the run fails with an
/// evaluation error, without panicking or returning NaN.
#[test]
fn diverging_run_returns_a_model_error() {
    for dt in [5e-3, 2e-2] {
        let c = SwimmerConfig { dt, t_final: 0.4, dt_obs: 0.2, ..Default::default() };
        let m = SwimmerModel::new(&c).unwrap();
        match m.evaluate(&[1.0, 8.0]) {
            Err(ModelError::Evaluation(msg)) => assert!(msg.contains("failed run"), "{msg}"),
            other => panic!("dt = {dt}: expected an evaluation error, got {other:?}"),
        }
    }
}

/// The trajectory path and the evaluation path give the same outputs.
#[test]
fn trajectory_outputs_match_evaluate() {
    for swimmers in [1, 2] {
        let c = SwimmerConfig { swimmers, d: 0.5, ..config(0.4) };
        let m = SwimmerModel::new(&c).unwrap();
        let out = m.evaluate(&[1.0, 8.0]).unwrap();
        let (traj, _) = m.trajectory(&[1.0, 8.0], 100).unwrap();
        assert_eq!(traj.len(), m.steps() / 100 + 1);
        assert_eq!(m.outputs_from(&traj).unwrap(), out);
    }
}

/// Spec §4 sanity: at α = 1, K_C = 8 the head centre moves about −0.38 in x over T = 20
/// (tail first); K_C = 0.5 barely moves; speed rises with K_C. Full-length runs: ignored
/// in debug builds (`cargo test --release` runs them, ~1 s each).
#[test]
#[cfg_attr(debug_assertions, ignore = "full T = 20 runs; run with --release")]
fn sanity_head_displacement_over_t20() {
    let m = SwimmerModel::new(&SwimmerConfig { infer: vec!["K_C".into()], ..Default::default() }).unwrap();
    let dx = |k_c: f64| -> f64 { m.evaluate(&[k_c]).unwrap().chunks(2).map(|v| v[0] * 0.4).sum() };
    let (d8, d05, d16) = (dx(8.0), dx(0.5), dx(16.0));
    eprintln!("head-centre Δx over T = 20: K_C = 0.5: {d05}, 8: {d8}, 16: {d16}");
    assert!((d8 + 0.38).abs() < 0.04, "K_C = 8: Δx = {d8}, spec says about −0.38");
    assert!(d05.abs() < 0.1 * d8.abs(), "K_C = 0.5 should barely move: {d05}");
    assert!(d16 < d8, "speed should rise with K_C: {d16} vs {d8}");
}
