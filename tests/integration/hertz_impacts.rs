//! Hertz–Mindlin binary impacts against Hertz's closed forms (Johnson, Contact Mechanics §11.1):
//! contact time t_c = 2.868 (m*^2 / (R* Y*^2 v))^(1/5) and largest overlap
//! delta_max = (15 m* v^2 / (16 Y* sqrt(R*)))^(2/5), ball-ball and ball-wall, 0.1 to 5 m/s; the
//! realised restitution equal to the requested one at every speed; the gross-sliding limit of an
//! oblique impact (tangential impulse mu (1 + e) m v_n); the ledger of an elastic impact.

use super::common::{free_space, mill_with};
use planetmill::config::{CoulombNormal, DashpotMode, HertzDamping};
use planetmill::math::Vec3;
use planetmill::{Mill, MillConfig, Term};

const SPEEDS: [f64; 5] = [0.1, 0.5, 1.0, 2.0, 5.0];
/// Agate balls on a steel bottom: the wall's material differs from the ball's, so the test
/// checks the mixing of Y* too.
const E_BALL: f64 = 70e9;
const NU_BALL: f64 = 0.17;
const E_WALL: f64 = 200e9;
const NU_WALL: f64 = 0.3;

/// Y* of two materials, written out here (1 / Y* = sum of (1 - nu^2) / E).
fn y_eff(e1: f64, nu1: f64, e2: f64, nu2: f64) -> f64 {
    1.0 / ((1.0 - nu1 * nu1) / e1 + (1.0 - nu2 * nu2) / e2)
}

fn closed_forms(m: f64, r: f64, y: f64, v: f64) -> (f64, f64) {
    let t_c = 2.868 * (m * m / (r * y * y * v)).powf(0.2);
    let delta = (15.0 * m * v * v / (16.0 * y * r.sqrt())).powf(0.4);
    (t_c, delta)
}

fn config(e: f64, dt: f64) -> MillConfig {
    MillConfig {
        contact_law: planetmill::config::ContactLawKind::HertzMindlin,
        ball_young: E_BALL,
        ball_poisson: NU_BALL,
        wall_young: E_WALL,
        wall_poisson: NU_WALL,
        ball_restitution: e,
        wall_restitution: e,
        ball_friction: 0.0,
        wall_friction: 0.0,
        dt: Some(dt),
        ..free_space(2)
    }
}

/// An impact's outcome: restitution, contact duration [s], largest overlap [m] (from the
/// positions), and the mill after it.
struct Impact {
    e: f64,
    duration: f64,
    overlap: f64,
    mill: Mill,
}

/// Step one at a time until the impact event is recorded, tracking the overlap `overlap(mill)`.
fn run_impact(mut mill: Mill, overlap: impl Fn(&Mill) -> f64, rebound: impl Fn(&Mill) -> f64) -> Impact {
    mill.set_keep_impact_log(true);
    let mut largest = 0.0f64;
    for _ in 0..200_000 {
        mill.run_steps(1, 0).expect("stable");
        largest = largest.max(overlap(&mill));
        if !mill.impacts().log.is_empty() {
            let duration = mill.impacts().log[0].duration;
            return Impact { e: rebound(&mill), duration, overlap: largest, mill };
        }
    }
    panic!("no impact within 200 000 steps");
}

/// Head-on ball-ball impact at closing speed `v`.
fn ball_ball(v: f64, e: f64, steps_per_contact: f64) -> (Impact, f64, f64) {
    let probe = config(e, 1.0);
    let (r, m) = (probe.ball_radius, probe.ball_mass());
    let y = y_eff(E_BALL, NU_BALL, E_BALL, NU_BALL);
    let (t_c, delta) = closed_forms(0.5 * m, 0.5 * r, y, v);
    let cfg = config(e, t_c / steps_per_contact);
    let centre = Vec3::new(0.0, 0.0, 0.2);
    // Touching at the first step: the contact starts within one step of t = 0.
    let x = [centre - Vec3::new(r, 0.0, 0.0), centre + Vec3::new(r, 0.0, 0.0)];
    let vel = [Vec3::new(0.5 * v, 0.0, 0.0), Vec3::new(-0.5 * v, 0.0, 0.0)];
    let mill = mill_with(cfg, &x, &vel, &[Vec3::zeros(); 2]);
    let impact =
        run_impact(mill, |m| 2.0 * r - (m.positions()[1] - m.positions()[0]).norm(), |m| (m.velocities()[1].x - m.velocities()[0].x) / v);
    (impact, t_c, delta)
}

/// A ball hitting the (steel) bottom at `v`, the other ball far away.
fn ball_wall(v: f64, e: f64, steps_per_contact: f64) -> (Impact, f64, f64) {
    let probe = config(e, 1.0);
    let (r, m) = (probe.ball_radius, probe.ball_mass());
    let y = y_eff(E_BALL, NU_BALL, E_WALL, NU_WALL);
    let (t_c, delta) = closed_forms(m, r, y, v);
    let cfg = config(e, t_c / steps_per_contact);
    let x = [Vec3::new(0.0, 0.0, r), Vec3::new(0.1, 0.0, 0.3)];
    let vel = [Vec3::new(0.0, 0.0, -v), Vec3::zeros()];
    let mill = mill_with(cfg, &x, &vel, &[Vec3::zeros(); 2]);
    let impact = run_impact(mill, |m| r - m.positions()[0].z, |m| m.velocities()[0].z / v);
    (impact, t_c, delta)
}

fn assert_within(what: &str, got: f64, want: f64, rel: f64) {
    assert!((got - want).abs() <= rel * want.abs(), "{what}: got {got:.6e}, closed form {want:.6e} ({:+.3} %)", 100.0 * (got / want - 1.0));
}

#[test]
fn elastic_impacts_last_and_overlap_as_hertz_says() {
    // 2000 steps a contact: the step's resolution of t_c and delta_max is then ~1e-3.
    for v in SPEEDS {
        for (kind, (impact, t_c, delta)) in [("ball-ball", ball_ball(v, 1.0, 2000.0)), ("ball-wall", ball_wall(v, 1.0, 2000.0))] {
            eprintln!(
                "{kind} v {v}: t_c {:.5e} vs {t_c:.5e}, delta {:.5e} vs {delta:.5e}, e {:.6}",
                impact.duration, impact.overlap, impact.e
            );
            assert_within(&format!("{kind} t_c at {v} m/s"), impact.duration, t_c, 0.01);
            assert_within(&format!("{kind} delta_max at {v} m/s"), impact.overlap, delta, 0.01);
            // No dashpot: the rebound is elastic.
            assert_within(&format!("{kind} e at {v} m/s"), impact.e, 1.0, 1e-3);
        }
    }
}

#[test]
fn the_realised_restitution_is_the_requested_one_at_every_speed() {
    for e in [0.5, 0.7, 0.9, 0.95] {
        for v in [0.1, 1.0, 5.0] {
            let (bb, _, _) = ball_ball(v, e, 1000.0);
            let (bw, _, _) = ball_wall(v, e, 1000.0);
            eprintln!("e {e} v {v}: ball-ball {:.5}, ball-wall {:.5}", bb.e, bw.e);
            assert_within(&format!("ball-ball e at {v} m/s"), bb.e, e, 0.01);
            assert_within(&format!("ball-wall e at {v} m/s"), bw.e, e, 0.01);
        }
    }
}

/// A ball hitting the bottom at `v` with the Hertz dashpot `form` in dashpot mode `mode`;
/// returns the realised restitution.
fn wall_rebound(v: f64, e: f64, form: HertzDamping, mode: DashpotMode) -> f64 {
    let probe = config(e, 1.0);
    let (r, m) = (probe.ball_radius, probe.ball_mass());
    let (t_c, _) = closed_forms(m, r, y_eff(E_BALL, NU_BALL, E_WALL, NU_WALL), v);
    let cfg = MillConfig { hertz_damping: form, dashpot_mode: mode, ..config(e, t_c / 1000.0) };
    let x = [Vec3::new(0.0, 0.0, r), Vec3::new(0.1, 0.0, 0.3)];
    let mill = mill_with(cfg, &x, &[Vec3::new(0.0, 0.0, -v), Vec3::zeros()], &[Vec3::zeros(); 2]);
    run_impact(mill, |m| r - m.positions()[0].z, |m| m.velocities()[0].z / v).e
}

#[test]
fn the_liggghts_damping_is_exact_while_the_dashpot_may_pull_and_misses_when_it_may_not() {
    // Measured (docs/model.md): LIGGGHTS' beta(e) with its sqrt(5/6) rebounds at the requested e
    // on a Hertz spring when the dashpot may pull (mode 0); in mode 1 the contact ends where the
    // force vanishes, and the same dashpot rebounds faster (0.5 -> 0.550), at every speed. The
    // exact mapping (the default) hits e in both.
    for e in [0.5, 0.9] {
        for v in [0.1, 5.0] {
            let full = wall_rebound(v, e, HertzDamping::Liggghts, DashpotMode::Full);
            let liggghts = wall_rebound(v, e, HertzDamping::Liggghts, DashpotMode::NoTension);
            let exact = wall_rebound(v, e, HertzDamping::Exact, DashpotMode::NoTension);
            eprintln!("e {e} v {v}: LIGGGHTS form mode 0 {full:.5}, mode 1 {liggghts:.5}; exact mode 1 {exact:.5}");
            assert_within(&format!("LIGGGHTS form, mode 0, e {e}, {v} m/s"), full, e, 0.01);
            assert_within(&format!("exact form, mode 1, e {e}, {v} m/s"), exact, e, 0.01);
            if e == 0.5 {
                assert_within(&format!("LIGGGHTS form, mode 1, {v} m/s"), liggghts, 0.5503, 0.01);
            }
            assert!(liggghts > exact, "without tension the LIGGGHTS dashpot damps less: {liggghts} vs {exact}");
        }
    }
}

/// A ball hitting the bottom at `v_n` with tangential speed `v_t` and no spin, friction `mu`;
/// returns (tangential velocity change / v_n, spin after x r / v_n, the mill).
fn oblique(v_n: f64, v_t: f64, e: f64, mu: f64, mode: DashpotMode, coulomb: CoulombNormal) -> (f64, f64, f64) {
    let probe = config(e, 1.0);
    let (r, m) = (probe.ball_radius, probe.ball_mass());
    let (t_c, _) = closed_forms(m, r, y_eff(E_BALL, NU_BALL, E_WALL, NU_WALL), v_n);
    let cfg = MillConfig { ball_friction: mu, wall_friction: mu, dashpot_mode: mode, coulomb_normal: coulomb, ..config(e, t_c / 2000.0) };
    let x = [Vec3::new(0.0, 0.0, r), Vec3::new(0.1, 0.0, 0.3)];
    let mill = mill_with(cfg, &x, &[Vec3::new(v_t, 0.0, -v_n), Vec3::zeros()], &[Vec3::zeros(); 2]);
    let impact = run_impact(mill, |m| r - m.positions()[0].z, |m| m.velocities()[0].z / v_n);
    let (vel, spin) = (impact.mill.velocities()[0], impact.mill.spins()[0]);
    ((v_t - vel.x) / v_n, spin.y * r / v_n, impact.e)
}

#[test]
fn a_grossly_sliding_oblique_impact_takes_mu_one_plus_e_of_the_normal_impulse() {
    // Sliding throughout (v_t > 7/2 mu (1 + e) v_n): the friction impulse is mu times the normal
    // impulse (1 + e) m v_n, so the centre loses mu (1 + e) v_n of tangential speed and the ball
    // spins up to 5/2 mu (1 + e) v_n / r (I = 2/5 m r^2). PFC's cap is on the spring force; its
    // impulse is the total's, since the dashpot's, the integral of c(delta) d delta over a contact
    // that ends at delta = 0, vanishes (c depends on the overlap only). Exact with the shear
    // dashpot off while sliding (modes 2; in mode 0 it adds c_s v_t on top of the cap).
    let mu = 0.3;
    for (e, mode) in [(1.0, DashpotMode::Full), (0.8, DashpotMode::NoShearWhileSliding), (0.5, DashpotMode::NoShearWhileSliding)] {
        let coulomb = CoulombNormal::Spring;
        for (v_n, v_t) in [(1.0, 3.0), (2.0, 10.0)] {
            let (dv_t, spin, e_real) = oblique(v_n, v_t, e, mu, mode, coulomb);
            let impulse = mu * (1.0 + e_real);
            eprintln!("e {e} ({e_real:.4}) v_n {v_n} v_t {v_t}: dv_t / v_n {dv_t:.5} vs {impulse:.5}, spin r / v_n {spin:.5}");
            assert_within(&format!("tangential impulse, e {e}, v_t {v_t}"), dv_t, impulse, 0.01);
            assert_within(&format!("spin, e {e}, v_t {v_t}"), spin, 2.5 * impulse, 0.01);
            assert_within(&format!("normal restitution, e {e}"), e_real, e, 0.01);
        }
    }
}

#[test]
fn an_elastic_hertz_impact_stores_its_kinetic_energy_and_closes_the_ledger() {
    // At the largest overlap all of the relative kinetic energy 1/2 m* v^2 sits in the spring
    // (2/5 k_n delta^2); after the rebound it is back in the balls, the ledger closing to ~0.
    let v = 2.0;
    let probe = config(1.0, 1.0);
    let (r, m) = (probe.ball_radius, probe.ball_mass());
    let y = y_eff(E_BALL, NU_BALL, E_BALL, NU_BALL);
    let (t_c, _) = closed_forms(0.5 * m, 0.5 * r, y, v);
    let cfg = config(1.0, t_c / 2000.0);
    let centre = Vec3::new(0.0, 0.0, 0.2);
    let x = [centre - Vec3::new(r, 0.0, 0.0), centre + Vec3::new(r, 0.0, 0.0)];
    let vel = [Vec3::new(0.5 * v, 0.0, 0.0), Vec3::new(-0.5 * v, 0.0, 0.0)];
    let mut mill = mill_with(cfg, &x, &vel, &[Vec3::zeros(); 2]);
    let kinetic = 0.25 * m * v * v;
    let mut stored = 0.0f64;
    for _ in 0..1500 {
        mill.run_steps(1, 0).expect("stable");
        stored = stored.max(mill.ledger().strain);
    }
    assert_within("strain energy at the largest overlap", stored, kinetic, 2e-3);
    mill.run_steps(2000, 0).expect("stable");
    let l = mill.ledger();
    assert!(l.strain == 0.0, "the balls have parted");
    assert!(l.residual().abs() < 1e-6 * kinetic, "residual {:.3e} J of {kinetic:.3e} J", l.residual());
    assert_eq!(l[Term::ViscousNormal], 0.0);
}

#[test]
fn the_lid_contacts_use_the_lids_material() {
    // A ball hitting the lid (steel, 200 GPa) while the cylinder and bottom are agate: the
    // contact lasts as Hertz says for the lid's Y*, not the wall's.
    let v = 1.0;
    let probe = config(1.0, 1.0);
    let (r, m, h) = (probe.ball_radius, probe.ball_mass(), probe.bowl_height);
    let (t_lid, delta_lid) = closed_forms(m, r, y_eff(E_BALL, NU_BALL, E_WALL, NU_WALL), v);
    let (t_wall, _) = closed_forms(m, r, y_eff(E_BALL, NU_BALL, E_BALL, NU_BALL), v);
    let cfg = MillConfig {
        wall_young: E_BALL,
        wall_poisson: NU_BALL,
        lid_young: E_WALL,
        lid_poisson: NU_WALL,
        lid_restitution: 1.0,
        ..config(1.0, t_lid / 2000.0)
    };
    let x = [Vec3::new(0.0, 0.0, h - r), Vec3::new(0.1, 0.0, 0.1)];
    let mill = mill_with(cfg, &x, &[Vec3::new(0.0, 0.0, v), Vec3::zeros()], &[Vec3::zeros(); 2]);
    let impact = run_impact(mill, |m| m.positions()[0].z + r - h, |m| -m.velocities()[0].z / v);
    assert_within("lid t_c", impact.duration, t_lid, 0.01);
    assert_within("lid delta_max", impact.overlap, delta_lid, 0.01);
    assert!((t_wall / t_lid - 1.0).abs() > 0.1, "the two materials give distinguishable contacts");
}
