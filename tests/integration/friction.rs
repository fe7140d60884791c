//! Coulomb slip: stick below mu F_n, slide above, slip energy = force x slip distance.

use super::common::{free_space, mill_with};
use planetmill::DashpotMode;
use planetmill::contact::LinearContactLaw;
use planetmill::math::Vec3;
use planetmill::{MillConfig, Term};

/// A block (no rotation) held on a plane by a constant normal overlap and pulled by a constant
/// tangential force T, integrated with the leapfrog through the contact law.
fn pull(t_over_mu_n: f64) -> (f64, f64, f64, Vec<f64>) {
    let law = LinearContactLaw::new(2.8e9, 2.8e9, 2.8e9, 2.8e9, 0.3, 0.0, 0.0, 0.0111, DashpotMode::Full);
    let m = 0.0111;
    let overlap = 1e-6;
    let normal = Vec3::new(0.0, 0.0, -1.0); // from the block towards the plane below it
    let mu_n = 0.3 * law.normal.kn * overlap;
    let pull = t_over_mu_n * mu_n;
    let dt = 1e-8;
    let (mut x, mut v, mut shear) = (0.0f64, 0.0f64, Vec3::zeros());
    let (mut friction, mut x_max) = (0.0, 0.0f64);
    let mut velocities = Vec::new();
    for step in 0..20_000 {
        let out = law.apply(&mut shear, overlap, &normal, &Vec3::new(v, 0.0, 0.0), dt);
        friction += out.friction;
        v += (pull + out.force.x) / m * dt;
        x += v * dt;
        x_max = x_max.max(x);
        if step % 10_000 == 0 {
            velocities.push(v);
        }
    }
    velocities.push(v);
    // Slip = the displacement the contact has seen (the last position update comes after the
    // last force evaluation) minus the spring's elastic stretch.
    let slip = (x - v * dt) - shear.norm() / law.tangential.ks;
    (slip, x_max, friction, velocities)
}

#[test]
fn sticks_below_the_coulomb_limit() {
    // Undamped, the spring force swings between 0 and 2 T, so T < mu N / 2 never slips.
    let (slip, x_max, friction, _) = pull(0.45);
    let ks = 1.4e9;
    let mu_n = 0.3 * 1.4e9 * 1e-6;
    assert!(x_max <= 2.0 * 0.45 * mu_n / ks * 1.001, "x_max {x_max}");
    assert_eq!(friction, 0.0);
    assert!(slip.abs() < 1e-15, "slip {slip}");
}

#[test]
fn slides_above_the_limit_and_dissipates_force_times_slip() {
    let (slip, _, friction, v) = pull(1.5);
    let m = 0.0111;
    let mu_n = 0.3 * 1.4e9 * 1e-6;
    // Once sliding, the block accelerates at (T - mu N) / m.
    let acceleration = (v[2] - v[1]) / (10_000.0 * 1e-8);
    let expected = 0.5 * mu_n / m;
    assert!((acceleration - expected).abs() < 1e-3 * expected, "a {acceleration} vs {expected}");
    // PFC's slip energy: the force times the slip distance.
    assert!((friction - mu_n * slip).abs() < 1e-3 * mu_n * slip, "friction {friction} vs {}", mu_n * slip);
}

#[test]
fn ball_sliding_on_the_floor_rolls_at_five_sevenths_and_loses_m_v2_over_7() {
    // A ball launched without spin on the bottom plane slides until v = 5/7 v0 (rolling); friction
    // dissipates m v0^2 / 7 (solid sphere, constant mu m g).
    let cfg = MillConfig { gravity: 9.81, ..free_space(2) };
    let m = cfg.ball_mass();
    let r = cfg.ball_radius;
    let rest = m * 9.81 / planetmill::config::series_stiffness(cfg.ball_kn, cfg.wall_kn);
    let v0 = 1.0;
    let x = [Vec3::new(0.0, 0.0, r - rest), Vec3::new(0.15, 0.0, 0.3)];
    let v = [Vec3::new(v0, 0.0, 0.0), Vec3::zeros()];
    let mut mill = mill_with(cfg, &x, &v, &[Vec3::zeros(); 2]);
    // Sliding lasts 2 v0 / (7 mu g) = 0.097 s; run a little longer.
    mill.run(0.12, 0.0).unwrap();
    let vx = mill.velocities()[0].x;
    let spin = mill.spins()[0].y;
    assert!((vx - 5.0 / 7.0 * v0).abs() < 0.005 * v0, "v {vx}");
    assert!((spin * r - vx).abs() < 0.005 * v0, "rolling: w r {} vs v {vx}", spin * r);
    let ledger = mill.ledger().clone();
    let expected = m * v0 * v0 / 7.0;
    assert!((ledger[Term::Friction] - expected).abs() < 0.01 * expected, "friction {} vs {expected}", ledger[Term::Friction]);
}
