//! Oblique Hertz–Mindlin impacts (issue 22), elastic and inelastic: the rebound of the contact
//! point against the impact angle, in the dimensionless groups of Maw, Barber & Fawcett (1976,
//! Wear 38, 101-114) and Thornton, Cummins & Cleary (2011, Powder Technol. 210, 189-197).
//!
//! **Groups.** kappa = k_t / (dF_n / d delta) = 8 G* / (2 Y*) = 4 G* / Y* (= 2 (1 - nu) / (2 - nu)
//! for like materials), K = I / (m R^2) = 2/5 for a solid sphere. The incident angle parameter
//! Psi1 = kappa v_c / (mu v_n) with v_c the contact point's tangential velocity and v_n the normal
//! approach speed at impact; Psi2 = kappa v_c' / (mu v_n) with v_c' the contact point's tangential
//! velocity at separation (same sign as Psi1 when the contact point keeps its direction; papers
//! differ in this sign, so compare shapes with care). e_t = -v_c' / v_c = -Psi2 / Psi1. With
//! e_n = 1 the rebound normal speed is v_n, so Psi2 is also the local rebound angle's group.
//! chi = kappa (1 + 1/K) / 2 (Maw et al.'s (1 - nu)(1 + 1/K) / (2 - nu) for like materials; they
//! quote chi = 1.2558 for a thin diametral slice of a sphere, K = 1/2, nu = 0.28, as it gives).
//!
//! **Gross sliding, closed form.** A ball with no spin hits the plane; friction F_t = -mu F_n
//! throughout. Its centre changes tangential speed by -mu J / m, J = (1 + e) m v_n the normal
//! impulse; its spin by -R mu J / I (torque R F_t about the centre); so the contact point,
//! v_c = v_x - R omega, changes by -mu J (1/m + R^2 / I) = -mu (1 + e) v_n (1 + 1/K). In the
//! groups, with e = 1: Psi2 = Psi1 - kappa 2 (1 + 1/K) = Psi1 - 4 chi (a solid sphere: 1 + 1/K =
//! 7/2, v_c changes by 7 mu v_n). It holds while the contact point slides one way to the end:
//! in the no-slip model the slide stops when kappa |v_c| / mu falls to the separation rate
//! |d delta / dt| (below), which at the end is v_n; and kappa v_c / (mu d delta / dt) - 1 only
//! decreases while sliding (chi > 1/2), so gross sliding throughout iff Psi2 >= -1, i.e.
//! Psi1 >= 4 chi - 1 (Maw et al.'s boundary too). The contact starts sliding iff Psi1 > 1: the
//! stuck spring's force grows as 16/3 G* sqrt(R*) delta^(3/2) v_c / v_n against the cap
//! 4/3 mu Y* sqrt(R*) delta^(3/2).
//!
//! **Stick and the transition: an independent integration.** Between those limits the rebound
//! depends on the stick/slip history; `benches/hertz_oblique_reference.py` integrates the same
//! two-degree-of-freedom impact (Hertz normal, the incremental spring dF_t = -k_t v_c dt with
//! k_t = 8 G* sqrt(R* delta) on the Coulomb cap, rigid rotation) with scipy's DOP853 at rtol
//! 1e-11 and event location at every stick/slip switch, in dimensionless form, where the curve
//! depends on chi alone. Its table, `tests/data/hertz_oblique_reference.csv`, is read here
//! (regenerate: `python benches/hertz_oblique_reference.py --csv
//! tests/data/hertz_oblique_reference.csv`). The kernel steps the same model with central
//! differences at 4000 steps a contact. The table has each curve twice: the textbook one (the
//! contact point at r from the centre) and the kernel's (PFC's contact point at r - delta/2,
//! which adds one group, lam = delta_0 / r, delta_0 = (m* v_n^2 / (Y* sqrt(R*)))^(2/5)).
//!
//! **The model against Maw et al.** MBF solve the contact with micro-slip (Mindlin–Deresiewicz:
//! the tangential stiffness falls as |F_t| nears mu F_n, and a shrinking contact releases the
//! traction of the annulus it leaves); the no-slip spring here has neither, and keeps its stored
//! F_t while k_t falls on unloading. The two share the start of sliding (Psi1 = 1, where the
//! increment ratio dF_t / dF_n reaches mu) and the gross-sliding line (Psi1 >= 4 chi - 1,
//! Psi2 = Psi1 - 4 chi); between them they differ (docs/model.md §4b says by how much this
//! session could tell).

use super::common::{free_space, mill_with};
use planetmill::config::DashpotMode;
use planetmill::math::Vec3;
use planetmill::{Mill, MillConfig};

/// The table of the independent integration: per case kappa, chi, lam = delta_0 / r and the
/// rows (Psi1, Psi2).
const TABLE: &str = include_str!("../data/hertz_oblique_reference.csv");

struct Curve {
    kappa: f64,
    chi: f64,
    lam: f64,
    /// The requested normal restitution (1: no dashpots) and the dashpot mode.
    e_n: f64,
    mode: u32,
    rows: Vec<(f64, f64)>,
}

fn reference(case: &str) -> Curve {
    let mut curve = Curve { kappa: f64::NAN, chi: f64::NAN, lam: f64::NAN, e_n: f64::NAN, mode: 0, rows: Vec::new() };
    for line in TABLE.lines().filter(|l| !l.starts_with('#') && !l.starts_with("case")) {
        let f: Vec<f64> = line.split(',').skip(1).map(|x| x.parse().unwrap()).collect();
        if line.split(',').next() == Some(case) {
            (curve.kappa, curve.chi, curve.lam, curve.e_n, curve.mode) = (f[0], f[1], f[2], f[3], f[4] as u32);
            curve.rows.push((f[5], f[6]));
        }
    }
    assert!(!curve.rows.is_empty(), "case {case} in the table");
    curve
}

/// Y* of two materials (1 / Y* = sum of (1 - nu^2) / E), written out here.
fn y_eff(e1: f64, nu1: f64, e2: f64, nu2: f64) -> f64 {
    1.0 / ((1.0 - nu1 * nu1) / e1 + (1.0 - nu2 * nu2) / e2)
}

/// G* of two materials (1 / G* = sum of (2 - nu) / G, G = E / (2 (1 + nu))), written out here.
fn g_eff(e1: f64, nu1: f64, e2: f64, nu2: f64) -> f64 {
    1.0 / (2.0 * (2.0 - nu1) * (1.0 + nu1) / e1 + 2.0 * (2.0 - nu2) * (1.0 + nu2) / e2)
}

/// Friction and normal impact speed [m/s] of the ball-wall impacts.
const MU: f64 = 0.3;
const V_N: f64 = 1.0;
/// Those of the ball-ball impacts. Between balls the line of centres turns while the contact
/// points slide, by ~ v_t t_c / 2 r, and the relative motion has a centripetal part v_t^2 / 2 r
/// beside the contact's v_n / t_c: effects of the geometry the flat-wall curve has not, of
/// relative size v_t^2 t_c / (2 r v_n) (2.2e-2 at v_n = 1 m/s, mu = 0.3, Psi1 = 8, where the
/// normal rebound read along the final normal measured 0.9974). A slower, less rough impact of
/// the same Psi1 makes them 4e-4 (v_n 10 and v_t 30 times smaller).
const MU_BB: f64 = 0.1;
const V_N_BB: f64 = 0.1;
/// Steps in Hertz's contact time (the step's first-order error stays < 1e-3 Psi1, below).
const STEPS_PER_CONTACT: f64 = 4000.0;

struct Materials {
    e_ball: f64,
    nu_ball: f64,
    e_wall: f64,
    nu_wall: f64,
}

const LIKE: Materials = Materials { e_ball: 70e9, nu_ball: 0.30, e_wall: 70e9, nu_wall: 0.30 };
const AGATE_ON_STEEL: Materials = Materials { e_ball: 70e9, nu_ball: 0.17, e_wall: 200e9, nu_wall: 0.30 };

fn config(m: &Materials, mu: f64, dt: f64) -> MillConfig {
    inelastic(m, mu, 1.0, DashpotMode::Full, dt)
}

/// The impacts' config with restitution `e` (the exact dashpot, docs/model.md §4b) in `mode`.
fn inelastic(m: &Materials, mu: f64, e: f64, mode: DashpotMode, dt: f64) -> MillConfig {
    MillConfig {
        contact_law: planetmill::config::ContactLawKind::HertzMindlin,
        ball_young: m.e_ball,
        ball_poisson: m.nu_ball,
        wall_young: m.e_wall,
        wall_poisson: m.nu_wall,
        ball_restitution: e,
        wall_restitution: e,
        dashpot_mode: mode,
        ball_friction: mu,
        wall_friction: mu,
        dt: Some(dt),
        ..free_space(2)
    }
}

/// Hertz's contact time 2.868 (m*^2 / (R* Y*^2 v))^(1/5) (Johnson §11.1).
fn contact_time(m: f64, r: f64, y: f64, v: f64) -> f64 {
    2.868 * (m * m / (r * y * y * v)).powf(0.2)
}

/// Step until the impact is logged; the mill after it.
fn run_impact(mut mill: Mill) -> Mill {
    mill.set_keep_impact_log(true);
    for _ in 0..100_000 {
        mill.run_steps(1, 0).expect("stable");
        if !mill.impacts().log.is_empty() {
            return mill;
        }
    }
    panic!("no impact within 100 000 steps");
}

/// What a kernel impact gave: Psi2, the normal restitution, and the tangential rebound of the
/// centre (per v_n; between balls the relative velocity of the centres).
struct Rebound {
    psi2: f64,
    e_n: f64,
    centre: f64,
}

/// kappa = 4 G* / Y* of a ball on `m`'s wall (`wall` true) or on another ball.
fn kappa(m: &Materials, wall: bool) -> f64 {
    let (e2, nu2) = if wall { (m.e_wall, m.nu_wall) } else { (m.e_ball, m.nu_ball) };
    4.0 * g_eff(m.e_ball, m.nu_ball, e2, nu2) / y_eff(m.e_ball, m.nu_ball, e2, nu2)
}

/// A ball with no spin hitting the bottom at v_n, its contact point's tangential speed set by
/// Psi1.
fn ball_wall(m: &Materials, psi1: f64, e: f64, mode: DashpotMode) -> Rebound {
    let kappa = kappa(m, true);
    let v_t = psi1 * MU * V_N / kappa;
    let probe = config(m, MU, 1.0);
    let (r, mass) = (probe.ball_radius, probe.ball_mass());
    let t_c = contact_time(mass, r, y_eff(m.e_ball, m.nu_ball, m.e_wall, m.nu_wall), V_N);
    let x = [Vec3::new(0.0, 0.0, r), Vec3::new(0.1, 0.0, 0.3)];
    let vel = [Vec3::new(v_t, 0.0, -V_N), Vec3::zeros()];
    let cfg = inelastic(m, MU, e, mode, t_c / STEPS_PER_CONTACT);
    let mill = run_impact(mill_with(cfg, &x, &vel, &[Vec3::zeros(); 2]));
    let (v, w) = (mill.velocities()[0], mill.spins()[0]);
    // The contact point at -r z moves at v + w x (-r z), whose x component is v_x - r w_y.
    let v_c = v.x - r * w.y;
    Rebound { psi2: kappa * v_c / (MU * V_N), e_n: v.z / V_N, centre: v.x / V_N }
}

/// Two like balls with no spin closing at v_n along x, their contact points sliding past each
/// other along z at the speed set by Psi1. m* = m/2 and the contact points' tangential
/// compliance 2 (1 + 1/K) / m = (1 + 1/K) / m*: the ball-wall equations with m*, so the same
/// curve at the same chi.
fn ball_ball(m: &Materials, psi1: f64, _e: f64, _mode: DashpotMode) -> Rebound {
    let kappa = kappa(m, false);
    let v_t = psi1 * MU_BB * V_N_BB / kappa;
    let probe = config(m, MU_BB, 1.0);
    let (r, mass) = (probe.ball_radius, probe.ball_mass());
    let t_c = contact_time(0.5 * mass, 0.5 * r, y_eff(m.e_ball, m.nu_ball, m.e_ball, m.nu_ball), V_N_BB);
    let centre = Vec3::new(0.0, 0.0, 0.2);
    let x = [centre - Vec3::new(r, 0.0, 0.0), centre + Vec3::new(r, 0.0, 0.0)];
    let vel = [Vec3::new(0.5 * V_N_BB, 0.0, 0.5 * v_t), Vec3::new(-0.5 * V_N_BB, 0.0, -0.5 * v_t)];
    let mill = run_impact(mill_with(config(m, MU_BB, t_c / STEPS_PER_CONTACT), &x, &vel, &[Vec3::zeros(); 2]));
    let (v, w, p) = (mill.velocities(), mill.spins(), mill.positions());
    // The line of centres has turned during the contact (by ~ v_t t_c / 2 r, <= 4e-4 rad here):
    // the rebound is read in the frame of the normal n at separation, t = n x y in the x-z plane (z at the start).
    let n = (p[1] - p[0]).normalize();
    let t = n.cross(&Vec3::new(0.0, 1.0, 0.0));
    // Ball 0's contact point at +r n moves at v + w x (r n), ball 1's at -r n at v - w x (r n).
    let v_rel = (v[0] + w[0].cross(&(n * r))) - (v[1] - w[1].cross(&(n * r)));
    let v_c = v_rel.dot(&t);
    Rebound { psi2: kappa * v_c / (MU_BB * V_N_BB), e_n: -(v[0] - v[1]).dot(&n) / V_N_BB, centre: (v[0] - v[1]).dot(&t) / V_N_BB }
}

/// delta_0 / r of the test's impact, delta_0 = (m* v_n^2 / (Y* sqrt(R*)))^(2/5): the size of
/// the lever arm's effect (the contact point at r - delta/2 from the centre, as PFC).
fn lam(m: &Materials, wall: bool) -> f64 {
    let probe = config(m, MU, 1.0);
    let (r, mass) = (probe.ball_radius, probe.ball_mass());
    let (m_eff, r_eff, v, y) = if wall {
        (mass, r, V_N, y_eff(m.e_ball, m.nu_ball, m.e_wall, m.nu_wall))
    } else {
        (0.5 * mass, 0.5 * r, V_N_BB, y_eff(m.e_ball, m.nu_ball, m.e_ball, m.nu_ball))
    };
    (m_eff * v * v / (y * r_eff.sqrt())).powf(0.4) / r
}

/// Tolerance against the integration of the kernel's model, lever arm included: |Psi2 - ref|
/// <= TOL_MODEL Psi1 (e_t within 0.002). Measured, worst over Psi1 of the ball-wall cases: 1.3e-3
/// at 2000 steps a contact, 6.7e-4 at 4000, 1.7e-4 at 16000 (first order in dt: the step's
/// error, not the model's); between balls 2.6e-4 remains at 16000 steps (the turning line of
/// centres, above); inelastic (e 0.8, 4000 steps) 3.8e-4 in dashpot mode 0, 6.9e-4 in mode 2.
const TOL_MODEL: f64 = 2e-3;
/// Tolerance against the textbook no-slip curve (contact point at r, lam = 0): 1 % of Psi1
/// (e_t within 0.01), "within a few %" as issue 22 asks. Measured: <= 4.0e-3, all of it the
/// lever arm at 1 m/s: PFC's contact point at r - delta/2 turns less of the friction impulse into
/// spin, by (1/K) <delta>_F / 2r with <delta>_F = 0.797 delta_0 the force-weighted mean overlap,
/// which shifts the gross-sliding Psi2 by 2 kappa (1/K) <delta>_F / 2r = +0.0040 (like, nu 0.3).
const TOL_TEXTBOOK: f64 = 1e-2;

/// The kernel's Psi2 at every Psi1 of the table's case `model` (an impact on `m`'s wall or
/// between two of its balls) against the integration of the same model, within TOL_MODEL Psi1;
/// against the textbook curve `textbook` (contact point at r, if given) within TOL_TEXTBOOK
/// Psi1; the normal rebound at the requested restitution; and the centre's tangential rebound as
/// the kinematics of solid spheres make it from Psi2 (the contact point's velocity changes 7/2
/// times as much as the centre's, 1 + 1/K = 7/2, so Delta v_x = 2/7 Delta v_c: this checks the
/// split of the tangential impulse between translation and rotation).
fn check(model: &str, textbook: Option<&str>, m: &Materials, wall: bool) {
    let mu = if wall { MU } else { MU_BB };
    let name = model;
    let model = reference(model);
    let textbook = textbook.map(reference);
    let kappa = kappa(m, wall);
    for c in std::iter::once(&model).chain(textbook.iter()) {
        assert!((c.kappa - kappa).abs() < 1e-9 * kappa, "the table's kappa {} is this case's {kappa}", c.kappa);
    }
    let chi = model.chi;
    assert!((chi - 1.75 * kappa).abs() < 1e-9 * chi);
    assert!((model.lam - lam(m, wall)).abs() < 1e-6 * model.lam, "the table's lam {} is this impact's {}", model.lam, lam(m, wall));
    let (e, mode) = (model.e_n, if model.mode == 2 { DashpotMode::NoShearWhileSliding } else { DashpotMode::Full });
    assert!(model.mode == 0 || model.mode == 2);
    let impact = if wall { ball_wall } else { ball_ball };
    let (mut worst_model, mut worst_textbook) = (0.0f64, 0.0f64);
    for (i, &(psi1, psi2_ref)) in model.rows.iter().enumerate() {
        let got = impact(m, psi1, e, mode);
        let (e_t, e_t_ref) = (-got.psi2 / psi1, -psi2_ref / psi1);
        // Gross sliding: Psi2 = Psi1 - 2 chi (1 + e), exact for the textbook curve without a shear
        // dashpot while sliding (elastic, or mode 2).
        let closed = psi1 - 2.0 * chi * (1.0 + e);
        let gross = if closed >= -1.0 && (e == 1.0 || model.mode == 2) { format!(" (closed form {closed:+.4})") } else { String::new() };
        let psi2_textbook = textbook.as_ref().map(|t| {
            assert_eq!(t.rows[i].0, psi1);
            t.rows[i].1
        });
        eprintln!(
            "{name} Psi1 {psi1:5.2}: Psi2 {:+.4} vs {psi2_ref:+.4}{}{gross}; e_t {e_t:+.4} vs {e_t_ref:+.4}; e_n {:.5}",
            got.psi2,
            psi2_textbook.map(|p| format!(", textbook {p:+.4}")).unwrap_or_default(),
            got.e_n
        );
        worst_model = worst_model.max((got.psi2 - psi2_ref).abs() / psi1);
        assert!(
            (got.psi2 - psi2_ref).abs() <= TOL_MODEL * psi1,
            "{name} Psi1 {psi1}: Psi2 {} against the integration's {psi2_ref} (e_t {e_t} vs {e_t_ref})",
            got.psi2
        );
        if let Some(p) = psi2_textbook {
            worst_textbook = worst_textbook.max((got.psi2 - p).abs() / psi1);
            assert!((got.psi2 - p).abs() <= TOL_TEXTBOOK * psi1, "{name} Psi1 {psi1}: Psi2 {} against the textbook curve's {p}", got.psi2);
        }
        assert!((got.e_n - e).abs() < 2e-3, "{name} Psi1 {psi1}: normal rebound {} for e {e}", got.e_n);
        let (v_c_in, v_c_out) = (psi1 * mu / kappa, psi2_ref * mu / kappa);
        let centre = v_c_in + 2.0 / 7.0 * (v_c_out - v_c_in);
        assert!((got.centre - centre).abs() <= 0.01 * v_c_in, "{name} Psi1 {psi1}: centre {} vs {centre}", got.centre);
    }
    let textbook_note = if textbook.is_some() { format!(", {worst_textbook:.2e} (textbook)") } else { String::new() };
    eprintln!("{name}: worst |Psi2 - reference| / Psi1 = {worst_model:.2e} (model){textbook_note}");
}

#[test]
fn oblique_ball_wall_impacts_follow_the_no_slip_curve_like_materials() {
    check("like_nu030_wall_1ms", Some("like_nu030_rigid"), &LIKE, true);
}

#[test]
fn oblique_ball_wall_impacts_follow_the_no_slip_curve_agate_on_steel() {
    check("agate_on_steel_wall_1ms", Some("agate_on_steel_rigid"), &AGATE_ON_STEEL, true);
}

#[test]
fn oblique_ball_ball_impacts_follow_the_same_curve() {
    // Like balls (nu = 0.3): the same chi as a ball on a wall of its own material.
    check("like_nu030_ball_01ms", Some("like_nu030_rigid"), &LIKE, false);
}

#[test]
fn inelastic_oblique_impacts_with_the_shear_dashpot_follow_the_integration() {
    // e = 0.8 from the exact Hertz dashpot (c_n = a sqrt(m* k_n), a found independently by the
    // reference's bisection: 0.158426), the shear dashpot c_t = a sqrt(2/3) sqrt(m* k_t): in
    // dashpot mode 0 always (on top of the capped spring), in mode 2 not while sliding. Psi2 is
    // over the incident v_n; the mode-2 gross-sliding line is Psi1 - 2 chi (1 + e) (the normal
    // dashpot's impulse over a contact that starts and ends at delta = 0 vanishes). Mode 2's
    // curve jumps at Psi1 = 1 (0.3738 at 0.999, 0.3840 at 1.001: above 1 the contact slides from
    // the first instant and, without its shear dashpot, slides on), so its table steps over 1.
    check("like_nu030_wall_1ms_e08_mode0", None, &LIKE, true);
    check("like_nu030_wall_1ms_e08_mode2", None, &LIKE, true);
}
