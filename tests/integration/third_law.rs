//! A third contact law composed from the existing parts in this file alone (issue 22's target
//! "adding a third law touches one new file"): Hertz's normal spring with PFC's constant shear
//! stiffness k_s and dashpots that follow the stiffness. Nothing in `src/` names it. Checked on a
//! binary impact integrated here by leapfrog on the relative coordinate (the step's own
//! scheme): the Hertz contact time t_c = 2.868 (m*^2 / (R* Y*^2 v))^(1/5) (Johnson, Contact
//! Mechanics §11.1) within 1 %, and the energy balance of an oblique, damped impact closing:
//! kinetic energy lost = slip work + dashpot work, with the strain energy back to zero.

use planetmill::config::DashpotMode;
use planetmill::contact::{ConstantShear, ContactLaw, HertzSpring, StiffnessDashpots};
use planetmill::math::Vec3;

/// Hertz normal, constant k_s: the one line where this law is composed.
type HertzLinearShear = ContactLaw<HertzSpring, StiffnessDashpots, ConstantShear>;

/// Agate: Y = 70 GPa, nu = 0.17; balls of 10 mm radius and 11.1 g.
const YOUNG: f64 = 70e9;
const POISSON: f64 = 0.17;
const RADIUS: f64 = 0.01;
const MASS: f64 = 0.0111;

/// Ball-ball: Y* = Y / (2 (1 - nu^2)), R* = r / 2, m* = m / 2.
fn effective() -> (f64, f64, f64) {
    (YOUNG / (2.0 * (1.0 - POISSON * POISSON)), RADIUS / 2.0, MASS / 2.0)
}

fn law(a_n: f64, ks: f64, mu: f64) -> HertzLinearShear {
    let (y, r, m) = effective();
    ContactLaw::of_parts(HertzSpring::new(y, r), StiffnessDashpots::new(a_n, a_n, m), ConstantShear { ks }, mu, DashpotMode::Full)
}

/// The outcome of an impact at relative velocity `v0` (normal +x, closing at v0.x > 0):
/// contact time [s], relative velocity after, kinetic energy lost, slip and dashpot work, and
/// the strain energy left at separation [J].
struct Outcome {
    duration: f64,
    v_end: Vec3,
    lost: f64,
    slip: f64,
    dashpots: f64,
    strain_end: f64,
}

/// Leapfrog on the relative motion of two free balls, as the step does: the law at overlap
/// delta_n and velocity v_{n-1/2}, then v_{n+1/2} = v_{n-1/2} + F / m* dt and delta_{n+1} =
/// delta_n + v_{n+1/2}.n dt; the dashpots' work at the mid-step velocity (as the ledger books
/// it). The contact time is the crossing of delta = 0, interpolated within the last step.
fn impact(law: &HertzLinearShear, v0: Vec3, dt: f64) -> Outcome {
    let (_, _, m) = effective();
    let n = Vec3::new(1.0, 0.0, 0.0);
    let (mut v, mut delta, mut shear) = (v0, 0.0f64, Vec3::zeros());
    let (mut slip, mut dashpots, mut steps) = (0.0, 0.0, 0u64);
    let mut strain;
    // The first step starts at first touch: delta_0 = 0, then the balls close.
    delta += v.dot(&n) * dt;
    let duration = loop {
        let o = law.apply(&mut shear, delta, &n, &v, dt);
        let v_new = v + o.force * (dt / m);
        let v_mid = (v + v_new) * 0.5;
        slip += o.friction;
        dashpots += -(o.dashpot_normal + o.dashpot_shear).dot(&v_mid) * dt;
        strain = o.strain_energy;
        v = v_new;
        let next = delta + v.dot(&n) * dt;
        steps += 1;
        if next <= 0.0 {
            break (steps as f64 + delta / (delta - next)) * dt;
        }
        delta = next;
        assert!(steps < 10_000_000, "the balls never separate");
    };
    let lost = 0.5 * m * (v0.norm_squared() - v.norm_squared());
    Outcome { duration, v_end: v, lost, slip, dashpots, strain_end: strain }
}

#[test]
fn hertz_normal_with_a_constant_shear_stiffness_keeps_hertz_contact_time() {
    let (y, r, m) = effective();
    for speed in [0.1, 1.0, 5.0] {
        let t_c = 2.868 * (m * m / (r * y * y * speed)).powf(0.2);
        // Elastic, frictionless, head on: Hertz's impact exactly.
        let o = impact(&law(0.0, 1e8, 0.0), Vec3::new(speed, 0.0, 0.0), t_c / 2000.0);
        assert!((o.duration / t_c - 1.0).abs() < 0.01, "{speed} m/s: t_c {:.4e} s against Hertz's {t_c:.4e} s", o.duration);
        assert!((o.v_end.x / speed + 1.0).abs() < 1e-3, "{speed} m/s: elastic rebound, got {:?}", o.v_end);
    }
}

#[test]
fn an_oblique_damped_impact_of_the_third_law_closes_its_energy_balance() {
    let (y, r, m) = effective();
    let speed = 1.0;
    let t_c = 2.868 * (m * m / (r * y * y * speed)).powf(0.2);
    // Oblique at 30 degrees from the normal, damped, sliding at first then sticking.
    let v0 = Vec3::new(speed * 0.866, speed * 0.5, 0.0);
    let o = impact(&law(0.3, 2e6, 0.3), v0, t_c / 4000.0);
    assert!(o.slip > 0.0 && o.dashpots > 0.0, "slip {:.3e} J, dashpots {:.3e} J", o.slip, o.dashpots);
    assert!(o.v_end.x < 0.0, "the balls rebound: {:?}", o.v_end);
    let residual = o.lost - o.slip - o.dashpots - o.strain_end;
    let kinetic = 0.5 * m * v0.norm_squared();
    // The scheme's own error is O(dt^2): at t_c / 4000 it is far below 1e-4 of the energy.
    assert!(residual.abs() < 1e-4 * kinetic, "residual {residual:.3e} J of {kinetic:.3e} J (strain left {:.3e} J)", o.strain_end);
}
