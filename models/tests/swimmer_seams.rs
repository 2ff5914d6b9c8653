//! The swimmer's configurable seams: the fluid (`[model.fluid] type = "stokeslet"` or
//! `"brinkmanlet"`) and the body (`[model.body] type = "standard"` or `"stiffening"`), with
//! the alternative law's gradient checked against finite differences.

use pisces_core::{BuildContext, ForwardModel, ModelConfig, ModelError};
use pisces_models::swimmer::energy::{
    Bending, Elastic, EnergyTerm, Gradient, Points, Profile, Quadratic, Stiffening, TravelingWave, standard_terms,
    stiffening_terms,
};
use pisces_models::swimmer::geometry::{Layout, Shape};
use pisces_models::swimmer::{SwimmerConfig, SwimmerModel};
use std::f64::consts::PI;

fn elastic() -> Elastic {
    Elastic {
        k_c: 8.0,
        k_t: 10000.0,
        k_hc: 0.8,
        k_ht: 10000.0,
        k_nt: 500.0,
        k_na: 10000.0,
        head_radius: 0.05,
        wave: TravelingWave { amplitude: 0.1, wavenumber: 2.0 * PI, omega: 4.0 * PI, phase: 0.3 },
    }
}

/// Spec swimmer points and a smooth deformation of them.
fn deformed() -> (Layout, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let layout = Layout::new(50, 24).unwrap();
    let shape =
        Shape { layout, head_radius: 0.05, neck_gap: layout.ds(), swimmers: 1, separation: 2.0, origin: [0.3, -0.2] };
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

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// Central differences (h = 1e-6) of `term` against its exact gradient, relative 1e-6 of
/// the largest entry (truncation ~1e-12 E''', rounding ~1e-10 E).
fn check_gradient(term: &dyn EnergyTerm, x: &[f64], y: &[f64], t: f64) {
    let n = x.len();
    let (mut gx, mut gy) = (vec![0.0; n], vec![0.0; n]);
    term.add_gradient(Points { x, y }, t, &mut Gradient { x: &mut gx, y: &mut gy });
    let scale = max_abs(&gx).max(max_abs(&gy));
    assert!(scale > 0.0, "{}: zero gradient", term.name());
    let h = 1e-6;
    for i in 0..n {
        for dim in 0..2 {
            let (mut xp, mut yp, mut xm, mut ym) = (x.to_vec(), y.to_vec(), x.to_vec(), y.to_vec());
            if dim == 0 {
                xp[i] += h;
                xm[i] -= h;
            } else {
                yp[i] += h;
                ym[i] -= h;
            }
            let fd =
                (term.energy(Points { x: &xp, y: &yp }, t) - term.energy(Points { x: &xm, y: &ym }, t)) / (2.0 * h);
            let g = if dim == 0 { gx[i] } else { gy[i] };
            assert!((g - fd).abs() <= 1e-6 * scale, "{}: point {i} dim {dim}: {g} vs {fd}", term.name());
        }
    }
}

#[test]
fn stiffening_bending_gradient_matches_finite_differences() {
    let (layout, x0, y0, x, y) = deformed();
    for kappa_s in [0.3, 2.0, 50.0] {
        let terms = stiffening_terms(&layout, &elastic(), Points { x: &x0, y: &y0 }, kappa_s);
        assert_eq!(terms.len(), 6);
        check_gradient(terms[0].as_ref(), &x, &y, 0.137);
    }
}

#[test]
fn stiffening_bending_is_the_quadratic_law_plus_a_quartic() {
    let (layout, x0, y0, x, y) = deformed();
    let rest = Points { x: &x0, y: &y0 };
    let p = Points { x: &x, y: &y };
    let quad = standard_terms(&layout, &elastic(), rest)[0].energy(p, 0.2);
    let stiff = |k| stiffening_terms(&layout, &elastic(), rest, k)[0].energy(p, 0.2);
    assert!(quad > 0.0);
    assert!(((stiff(1e6) - quad) / quad).abs() < 1e-9, "large κ_s gives the quadratic law");
    // The quartic part scales as 1/κ_s²: E(κ_s) − E_quad = c/κ_s².
    let (e1, e2) = (stiff(1.0) - quad, stiff(2.0) - quad);
    assert!(e1 > 0.0 && ((e1 / e2) - 4.0).abs() < 1e-9, "{e1} {e2}");
}

/// The bending loop's index-free chain path gives the bits of its indexed path: the same
/// triples on the points stored in reverse order (no longer a chain).
fn check_chain_matches_indexed<P: Profile + Copy>(profile: P) {
    let (layout, _, _, x, y) = deformed();
    let n = layout.n_flagellum;
    let s: Vec<f64> = (1..n - 1).map(|i| i as f64 * layout.ds()).collect();
    let target = || Box::new(elastic().wave.on_grid(&s));
    let chain =
        Bending::with_profile("chain", (1..n - 1).map(|i| [i - 1, i, i + 1]).collect(), 0.16, profile, target());
    let rev = |i: usize| n - 1 - i;
    let triples = (1..n - 1).map(|i| [rev(i - 1), rev(i), rev(i + 1)]).collect();
    let indexed = Bending::with_profile("indexed", triples, 0.16, profile, target());
    let (xr, yr): (Vec<f64>, Vec<f64>) = (0..n).map(|i| (x[rev(i)], y[rev(i)])).unzip();
    let (mut gx, mut gy, mut hx, mut hy) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    chain.add_gradient(Points { x: &x[..n], y: &y[..n] }, 0.3, &mut Gradient { x: &mut gx, y: &mut gy });
    indexed.add_gradient(Points { x: &xr, y: &yr }, 0.3, &mut Gradient { x: &mut hx, y: &mut hy });
    for i in 0..n {
        assert_eq!((gx[i].to_bits(), gy[i].to_bits()), (hx[rev(i)].to_bits(), hy[rev(i)].to_bits()), "point {i}");
    }
}

#[test]
fn bending_chain_path_is_bitwise_the_indexed_path() {
    check_chain_matches_indexed(Quadratic);
    check_chain_matches_indexed(Stiffening::new(2.0));
}

fn short(extra: &str) -> Box<dyn ModelConfig> {
    toml::from_str(&format!("type = \"swimmer\"\nT = 0.2\ndt_obs = 0.1\n{extra}")).unwrap()
}

fn build(extra: &str) -> Result<Box<dyn ForwardModel>, ModelError> {
    short(extra).build(&BuildContext::default())
}

#[test]
fn stokeslet_fluid_from_config_matches_brinkmanlets_at_alpha_zero() {
    let stokes = build("infer = [\"K_C\", \"delta\"]\n[fluid]\ntype = \"stokeslet\"\ndelta = 0.05\n").unwrap();
    assert_eq!(stokes.nominal(), Some(vec![8.0, 0.05]));
    let brink =
        build("infer = [\"K_C\", \"delta\"]\n[fluid]\ntype = \"brinkmanlet\"\nalpha = 0.0\ndelta = 0.05\n").unwrap();
    let (a, b) = (stokes.evaluate(&[8.0, 0.05]).unwrap(), brink.evaluate(&[8.0, 0.05]).unwrap());
    let scale = max_abs(&b);
    assert!(scale > 0.0);
    for (u, v) in a.iter().zip(&b) {
        assert!((u - v).abs() < 1e-8 * scale, "{u} vs {v}");
    }
    // α = 1 moves differently: the fluid really is selected.
    let one = build("infer = [\"K_C\"]\n[fluid]\ntype = \"brinkmanlet\"\nalpha = 1.0\ndelta = 0.05\n").unwrap();
    let c = one.evaluate(&[8.0]).unwrap();
    assert!(c.iter().zip(&b).any(|(u, v)| (u - v).abs() > 1e-3 * scale));
    // A Stokes fluid has no α to infer; the message lists what is inferable.
    match build("infer = [\"alpha\"]\n[fluid]\ntype = \"stokeslet\"\n") {
        Err(ModelError::Config { field, reason }) => {
            assert_eq!(field, "infer");
            assert!(reason.contains("unknown parameter `alpha`") && reason.contains("delta"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    assert!(toml::from_str::<SwimmerConfig>("[fluid]\ntype = \"stokeslet\"\nalpha = 1.0").is_err());
}

#[test]
fn body_from_config_and_its_parameters_are_inferable() {
    // Default body: the standard one, same outputs as naming it.
    let a = build("infer = [\"K_C\"]\n").unwrap().evaluate(&[8.0]).unwrap();
    let b = build("infer = [\"K_C\"]\n[body]\ntype = \"standard\"\n").unwrap().evaluate(&[8.0]).unwrap();
    assert_eq!(a, b);
    // The stiffening law's κ_s is a parameter like the fluid's.
    let m = build("infer = [\"kappa_s\", \"alpha\"]\n[body]\ntype = \"stiffening\"\nkappa_s = 4.0\n").unwrap();
    assert_eq!(m.param_names(), vec!["kappa_s", "alpha"]);
    assert_eq!(m.nominal(), Some(vec![4.0, 1.0]));
    let stiff = m.evaluate(&[4.0, 1.0]).unwrap();
    let soft = m.evaluate(&[1e6, 1.0]).unwrap();
    let scale = max_abs(&a);
    for (u, v) in soft.iter().zip(&a) {
        assert!((u - v).abs() < 1e-6 * scale, "κ_s → ∞ is the standard body: {u} vs {v}");
    }
    assert!(stiff.iter().zip(&a).any(|(u, v)| (u - v).abs() > 1e-3 * scale), "κ_s = 4 changes the motion");
    assert!(matches!(m.evaluate(&[-1.0, 1.0]), Err(ModelError::Evaluation(msg)) if msg.contains("kappa_s")));
    // Errors name the field; the standard body has no κ_s.
    let field = |extra: &str| match build(extra) {
        Err(ModelError::Config { field, reason }) => (field, reason),
        other => panic!("{other:?}"),
    };
    assert_eq!(field("[body]\ntype = \"stiffening\"\nkappa_s = 0.0\n").0, "kappa_s");
    let (f, reason) = field("infer = [\"kappa_s\"]\n");
    assert_eq!(f, "infer");
    assert!(reason.contains("unknown parameter `kappa_s`"), "{reason}");
    assert!(toml::from_str::<SwimmerConfig>("[body]\ntype = \"stiffening\"\nkapa_s = 1.0").is_err());
    assert!(toml::from_str::<SwimmerConfig>("[body]\ntype = \"rubber\"").is_err());
    let _ = SwimmerModel::new(&SwimmerConfig::default()).unwrap();
}
