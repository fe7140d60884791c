//! The ledger's shear-stiffness term (issue 22): Hertz–Mindlin's k_t = 8 G* sqrt(R* delta)
//! follows the overlap while the stored shear force is held, so |F_s|^2 / 2 k_t changes without
//! work; `Term::ShearStiffness` books |F_c|^2 / 2 (1/k_old - 1/k_new) per contact and step.
//! Here: the term against its closed form on a held force, an oblique impact's ledger, the
//! linear law booking and carrying nothing, and restored states (old ones without the
//! compliance included).

use super::common::{free_space, mill_with};
use planetmill::config::{ContactLawKind, DashpotMode, TangentialSpring};
use planetmill::contact::{ContactLaw, HertzSpring, MindlinShear, ShearSpring, StiffnessChange, StiffnessDashpots};
use planetmill::math::Vec3;
use planetmill::{Mill, MillConfig, Term};

/// Y* of two materials (1 / Y* = sum of (1 - nu^2) / E), written out here.
fn y_eff(e1: f64, nu1: f64, e2: f64, nu2: f64) -> f64 {
    1.0 / ((1.0 - nu1 * nu1) / e1 + (1.0 - nu2 * nu2) / e2)
}

/// G* of two materials (1 / G* = sum of (2 - nu) / G, G = E / (2 (1 + nu))), written out here.
fn g_eff(e1: f64, nu1: f64, e2: f64, nu2: f64) -> f64 {
    1.0 / (2.0 * (2.0 - nu1) * (1.0 + nu1) / e1 + 2.0 * (2.0 - nu2) * (1.0 + nu2) / e2)
}

const E: f64 = 70e9;
const NU: f64 = 0.3;

#[test]
fn a_held_shear_force_books_what_its_changing_stiffness_releases() {
    // A stuck contact with no tangential motion (v_t = 0) holds its force F0 exactly while the
    // overlap goes 10 -> 40 -> 5 um: the stored shear energy F0^2 / 2 k_t moves with k_t and no
    // force does work, so the booked sum is the change of F0^2 / 2 k_t with the sign flipped,
    // F0^2 / 2 (1/k_t(first) - 1/k_t(last)), k_t = 8 G* sqrt(R* delta) computed here. The sum
    // telescopes: round-off only (300 terms of ~1e-9 J: < 1e-13 relative).
    let (g, r) = (g_eff(E, NU, E, NU), 0.005);
    let k_t = |delta: f64| 8.0 * g * (r * delta).sqrt();
    let law = ContactLaw::of_parts(
        HertzSpring::new(y_eff(E, NU, E, NU), r),
        StiffnessDashpots::new(0.0, 0.0, 0.0055),
        MindlinShear::new(g, r),
        0.9,
        DashpotMode::Full,
    );
    let n = Vec3::new(0.0, 0.0, 1.0);
    let f0 = Vec3::new(0.3, -0.4, 0.0);
    let path: Vec<f64> =
        (0..=100).map(|k| 10e-6 + 30e-6 * k as f64 / 100.0).chain((1..=200).map(|k| 40e-6 - 35e-6 * k as f64 / 200.0)).collect();
    let mut shear = f0;
    let mut change = StiffnessChange::at(1.0 / k_t(path[0]));
    let (mut booked, mut loading, mut unloading) = (0.0, 0.0, 0.0);
    for (k, &delta) in path.iter().enumerate().skip(1) {
        let out = law.apply_tracked(&mut shear, &mut change, delta, &n, &Vec3::zeros(), 1e-7);
        assert!(!out.sliding);
        assert_eq!(shear, f0, "the held force is carried unchanged");
        booked += change.energy;
        if k <= 100 {
            loading += change.energy
        } else {
            unloading += change.energy
        }
        assert_eq!(change.compliance, 1.0 / law.tangential.stiffness(delta));
        assert!((change.compliance - 1.0 / k_t(delta)).abs() < 1e-14 * change.compliance);
    }
    let half_f2 = 0.5 * f0.norm_squared();
    let expected = half_f2 * (1.0 / k_t(path[0]) - 1.0 / k_t(*path.last().unwrap()));
    eprintln!("booked {booked:.6e} J, expected {expected:.6e} J (loading {loading:.3e}, unloading {unloading:.3e})");
    assert!((booked - expected).abs() < 1e-13 * expected.abs(), "booked {booked:e} J, closed form {expected:e} J");
    // Loading (k_t rising) releases energy from the spring, unloading gives it back.
    assert!((loading - half_f2 * (1.0 / k_t(10e-6) - 1.0 / k_t(40e-6))).abs() < 1e-13 * loading);
    assert!(loading > 0.0 && unloading < 0.0);
    // The same contact under the linear law: nothing booked, the compliance left alone.
    let linear = planetmill::contact::LinearContactLaw::new(2.8e9, 2.8e9, 2.8e9, 2.8e9, 0.9, 0.0, 0.0, 0.0055, DashpotMode::Full);
    let mut change = StiffnessChange { compliance: 7.0, energy: 3.0 };
    linear.apply_tracked(&mut shear, &mut change, 20e-6, &n, &Vec3::zeros(), 1e-7);
    assert_eq!((change.compliance, change.energy), (7.0, 3.0));
}

/// A ball of like material hitting the bottom at 1 m/s, its contact point's tangential speed
/// set by Psi1 = kappa v_t / (mu v_n) (tests/integration/hertz_oblique.rs), restitution `e` in
/// dashpot mode 0, `steps` steps in Hertz's contact time, shear spring `form`; the mill after
/// the contact ended (tests/integration/total_shear.rs runs it under the total spring).
pub(super) fn oblique_impact(psi1: f64, e: f64, steps: f64, form: TangentialSpring) -> Mill {
    let (mu, v_n) = (0.3, 1.0);
    let (y, g) = (y_eff(E, NU, E, NU), g_eff(E, NU, E, NU));
    let kappa = 4.0 * g / y;
    let probe = MillConfig::default();
    let (r, m) = (probe.ball_radius, probe.ball_mass());
    let t_c = 2.868 * (m * m / (r * y * y * v_n)).powf(0.2);
    let cfg = MillConfig {
        contact_law: ContactLawKind::HertzMindlin,
        tangential_spring: form,
        ball_young: E,
        ball_poisson: NU,
        wall_young: E,
        wall_poisson: NU,
        ball_restitution: e,
        wall_restitution: e,
        ball_friction: mu,
        wall_friction: mu,
        dt: Some(t_c / steps),
        ..free_space(2)
    };
    let x = [Vec3::new(0.0, 0.0, r), Vec3::new(0.1, 0.0, 0.3)];
    let v = [Vec3::new(psi1 * mu * v_n / kappa, 0.0, -v_n), Vec3::zeros()];
    let mut mill = mill_with(cfg, &x, &v, &[Vec3::zeros(); 2]);
    mill.set_keep_impact_log(true);
    while mill.impacts().log.is_empty() {
        mill.run_steps(1, 0).expect("stable");
    }
    mill
}

#[test]
fn an_oblique_hertz_impact_closes_its_ledger() {
    // Elastic and inelastic (e 0.8, dashpot mode 0) ball-wall impacts from stuck (Psi1 0.5)
    // through stick-slip (2) to gross sliding (6). The term itself is exact (the test above);
    // what an impact's ledger leaves over once the contact has ended is the step's own error,
    // which vanishes with dt: measured at 4000 steps a contact |residual| <= 5.0e-8 of the
    // impact's kinetic energy (first order in dt: 1000 steps give 4x as much), against
    // 8.5e-3 (Psi1 2) without the term, which stays there at any dt (4.66e-5 J at 1000 steps,
    // 4.72e-5 J at 4000). The bounds: 1e-7 E_k at 4000 steps, and at least a 2.5-fold fall from
    // 1000 to 4000 steps where the term matters (a missing term would not fall).
    for (psi1, e) in [(0.5, 1.0), (2.0, 1.0), (2.0, 0.8), (6.0, 1.0)] {
        let mut residual = [0.0; 2];
        for (k, steps) in [1000.0, 4000.0].into_iter().enumerate() {
            let mut mill = oblique_impact(psi1, e, steps, TangentialSpring::Incremental);
            let l = mill.ledger();
            let (kinetic, booked) = (l.kinetic_start, l[Term::ShearStiffness]);
            residual[k] = l.residual();
            eprintln!(
                "Psi1 {psi1} e {e}, {steps} steps: residual {:.3e} J ({:.2e} of E_k), {:.3e} J without the term; shear stiffness {booked:.3e} J, friction {:.3e} J",
                l.residual(),
                l.residual() / kinetic,
                l.residual() + booked,
                l[Term::Friction]
            );
            assert_eq!(l.strain, 0.0, "the contact has ended");
            if steps == 4000.0 {
                assert!(l.residual().abs() < 1e-7 * kinetic, "Psi1 {psi1} e {e}: residual {:.3e} J of E_k {kinetic:.3e} J", l.residual());
            }
        }
        assert!(residual[1].abs() < residual[0].abs() / 2.5, "Psi1 {psi1} e {e}: residual {residual:?} J at 1000 and 4000 steps");
    }
    // Head on, no shear force ever: nothing booked.
    assert_eq!(oblique_impact(0.0, 1.0, 1000.0, TangentialSpring::Incremental).ledger()[Term::ShearStiffness], 0.0);
}

/// The paper's mill under Hertz–Mindlin, settled 0.1 s, milled 5 ms.
fn milling_hertz_mill() -> Mill {
    let cfg = MillConfig { contact_law: ContactLawKind::HertzMindlin, settle_seconds: 0.1, ..MillConfig::default() };
    let mut mill = Mill::new(cfg).unwrap();
    mill.run(0.005, 0.0).unwrap();
    mill
}

#[test]
fn a_restored_hertz_state_continues_bit_for_bit() {
    // The compliances travel with the state: restored into a new mill, the run continues as
    // the uninterrupted one, ledger included.
    let mut straight = milling_hertz_mill();
    let state = straight.state();
    let open = state.pair_contacts.iter().map(|c| &c.2).chain(&state.wall_contacts).filter(|h| h.active);
    let bad: Vec<_> = open.clone().filter(|h| h.shear_compliance.is_nan() || h.shear_compliance <= 0.0).collect();
    assert!(open.clone().count() > 5 && bad.is_empty(), "{} open, {bad:?}", open.clone().count());
    let mut resumed = Mill::new(straight.config().clone()).unwrap();
    resumed.restore(state).unwrap();
    straight.run(0.005, 0.0).unwrap();
    resumed.run(0.005, 0.0).unwrap();
    assert_eq!(straight.state(), resumed.state());
    assert_eq!(straight.ledger().values().map(f64::to_bits), resumed.ledger().values().map(f64::to_bits));
}

#[test]
fn a_state_saved_without_compliances_takes_them_from_the_overlap() {
    // States saved before the compliance existed carry NaN for it (an 8-column history read by
    // the binding): the restore gives each open contact 1/k_t at its overlap in the restored
    // positions, k_t = 8 G* sqrt(R* delta) (R* = r/2, like balls). The compliance only enters
    // the ledger: the continuation's motion is the full state's bit for bit, and its ledger
    // differs from it in the shear-stiffness term only.
    let mill = milling_hertz_mill();
    let mut state = mill.state();
    for h in state.pair_contacts.iter_mut().map(|c| &mut c.2).chain(state.wall_contacts.iter_mut()) {
        if h.active {
            h.shear_compliance = f64::NAN;
        }
    }
    let cfg = mill.config().clone();
    let mut old = Mill::new(cfg.clone()).unwrap();
    old.restore(state).unwrap();
    let restored = old.state();
    let g = g_eff(cfg.ball_young, cfg.ball_poisson, cfg.ball_young, cfg.ball_poisson);
    let r = cfg.ball_radius;
    let mut pairs = 0;
    for (i, j, h) in &restored.pair_contacts {
        let delta = 2.0 * r - (restored.positions[*j as usize] - restored.positions[*i as usize]).norm();
        let want = 1.0 / (8.0 * g * (0.5 * r * delta).sqrt());
        assert!((h.shear_compliance - want).abs() < 1e-9 * want, "pair ({i}, {j}): {} vs {want}", h.shear_compliance);
        pairs += 1;
    }
    assert!(pairs > 3);
    assert!(restored.wall_contacts.iter().all(|h| if h.active { h.shear_compliance > 0.0 } else { h.shear_compliance == 0.0 }));
    let mut full = Mill::new(cfg).unwrap();
    full.restore(mill.state()).unwrap();
    old.run(0.005, 0.0).unwrap();
    full.run(0.005, 0.0).unwrap();
    let (a, b) = (old.state(), full.state());
    assert_eq!((&a.positions, &a.velocities, &a.spins), (&b.positions, &b.velocities, &b.spins));
    for t in Term::ALL {
        if t != Term::ShearStiffness {
            assert_eq!(old.ledger()[t].to_bits(), full.ledger()[t].to_bits(), "{}", t.name());
        }
    }
    assert_ne!(old.ledger()[Term::ShearStiffness], full.ledger()[Term::ShearStiffness]);
    // A compliance that is neither NaN nor a compliance is refused.
    let mut bad = mill.state();
    bad.wall_contacts[0].shear_compliance = -1.0;
    let err = Mill::new(mill.config().clone()).unwrap().restore(bad).unwrap_err();
    assert!(err.to_string().contains("shear_compliance"), "{err}");
}

#[test]
fn the_linear_law_books_and_carries_nothing() {
    let mut mill = Mill::new(MillConfig { settle_seconds: 0.1, ..MillConfig::default() }).unwrap();
    mill.run(0.005, 0.0).unwrap();
    assert_eq!(mill.ledger()[Term::ShearStiffness].to_bits(), 0.0f64.to_bits());
    let state = mill.state();
    let histories = || state.pair_contacts.iter().map(|c| &c.2).chain(&state.wall_contacts);
    let open = histories().filter(|h| h.active && h.shear != Vec3::zeros()).count();
    assert!(open > 0, "no open contact with a shear force");
    assert!(histories().all(|h| h.shear_compliance.to_bits() == 0));
}
