//! Conservation laws: momentum in free collisions, energy without friction or damping.

use super::common::{free_space, mill_with, run_until_events};
use planetmill::math::Vec3;
use planetmill::{KinematicsReading, Mill, MillConfig};

fn momenta(mill: &Mill) -> (Vec3, Vec3) {
    let cfg = mill.config();
    let (m, inertia) = (cfg.ball_mass(), cfg.ball_inertia());
    let mut p = Vec3::zeros();
    let mut l = Vec3::zeros();
    for ((x, v), w) in mill.positions().iter().zip(mill.velocities()).zip(mill.spins()) {
        p += v * m;
        l += x.cross(&(v * m)) + w * inertia;
    }
    (p, l)
}

#[test]
fn oblique_collision_with_friction_conserves_linear_and_angular_momentum() {
    // Off-centre impact of two spinning balls with friction and both dashpots: every contact
    // force acts at one point on both balls, so the total momentum and the angular momentum about
    // the origin are unchanged by the collision.
    let cfg = MillConfig { viscous_normal: 0.4, viscous_shear: 0.4, ball_friction: 0.3, dt: Some(1e-8), ..free_space(2) };
    let c = Vec3::new(0.0, 0.0, 0.2);
    let x = [c - Vec3::new(0.0102, 0.006, 0.0), c + Vec3::new(0.0102, 0.0, 0.001)];
    let v = [Vec3::new(1.0, 0.2, -0.1), Vec3::new(-0.8, 0.3, 0.05)];
    let w = [Vec3::new(10.0, -40.0, 25.0), Vec3::new(-30.0, 5.0, 60.0)];
    let mut mill = mill_with(cfg, &x, &v, &w);
    let (p0, l0) = momenta(&mill);
    run_until_events(&mut mill, 1, 2_000_000);
    let (p1, l1) = momenta(&mill);
    assert_eq!(mill.impacts().kinds[0].count, 1);
    // The collision did something: velocities and spins changed.
    assert!((mill.velocities()[0] - v[0]).norm() > 0.1 && (mill.spins()[0] - w[0]).norm() > 1.0);
    // Exact in exact arithmetic (see docs/validation.md); what is left is rounding over ~1e6 steps.
    let p_scale: f64 = 0.02;
    let l_scale: f64 = 1e-4;
    assert!((p1 - p0).norm() < 1e-9 * p_scale.max(p0.norm()), "momentum {p0} -> {p1}");
    assert!((l1 - l0).norm() < 1e-9 * l_scale.max(l0.norm()), "angular momentum {l0} -> {l1}");
    // Friction and damping dissipated energy, which the ledger accounts for.
    let ledger = mill.ledger().clone();
    assert!(ledger.viscous_normal > 0.0 && ledger.viscous_shear + ledger.friction > 0.0);
    assert!(ledger.residual().abs() < 1e-4 * ledger.dissipated());
}

fn conservative(cfg: MillConfig) -> MillConfig {
    MillConfig { ball_friction: 0.0, wall_friction: 0.0, viscous_normal: 0.0, viscous_shear: 0.0, local_damping: 0.0, ..cfg }
}

/// Balls dropped in a resting bowl with gravity, no friction, no damping: the ledger's residual
/// is the drift of KE + strain energy + potential energy.
fn resting_bowl_drift(dt: f64) -> (f64, f64) {
    let cfg = conservative(MillConfig { speed_rpm: 0.0, settle_seconds: 0.0, dt: Some(dt), seed: 4, ..MillConfig::default() });
    let mut mill = Mill::new(cfg).unwrap();
    // Lift every ball 5 mm so that they fall and bounce.
    let mut s = mill.state();
    s.positions.iter_mut().for_each(|p| p.z += 0.005);
    mill.restore(s).unwrap();
    mill.settle().unwrap();
    mill.run(0.1, 0.0).unwrap();
    let ledger = mill.ledger().clone();
    (ledger.residual(), -ledger.gravity_work.min(0.0) + ledger.gravity_work.max(0.0))
}

#[test]
fn resting_bowl_conserves_energy_and_drift_shrinks_with_dt() {
    let (r_coarse, scale) = resting_bowl_drift(4e-7);
    let (r_fine, _) = resting_bowl_drift(1e-7);
    eprintln!("resting bowl drift: dt 4e-7 {r_coarse:e} J, dt 1e-7 {r_fine:e} J, gravity work {scale:e} J");
    // Work of gravity over the run is ~ m g h per ball; the drift must be a tiny share of it.
    assert!(scale > 1e-3, "gravity did work: {scale}");
    assert!(r_fine.abs() < 1e-3 * scale, "residual {r_fine} J vs gravity work {scale} J");
    // Central differences are second order: a 4x smaller step cuts the drift ~16x; ask for 8x.
    assert!(r_fine.abs() * 8.0 < r_coarse.abs(), "drift should shrink as dt^2: {r_coarse} -> {r_fine}");
}

fn moving_mill_residual(dt: f64, kinematics: KinematicsReading) -> f64 {
    let cfg = conservative(MillConfig { settle_seconds: 0.05, dt: Some(dt), kinematics, ..MillConfig::default() });
    let mut mill = Mill::new(cfg).unwrap();
    mill.run(0.05, 0.0).unwrap();
    let l = mill.ledger().clone();
    assert!(l.wall_work > 0.1, "the walls must do work: {}", l.wall_work);
    assert_eq!(l.dissipated(), 0.0);
    l.residual() / l.wall_work
}

#[test]
fn frictionless_undamped_mill_conserves_energy_and_error_shrinks_with_dt() {
    for kinematics in [KinematicsReading::Paper, KinematicsReading::DiscRelative] {
        let coarse = moving_mill_residual(5e-7, kinematics);
        let fine = moving_mill_residual(1.25e-7, kinematics);
        eprintln!("frictionless undamped mill {kinematics:?}: residual/wall work dt 5e-7 {coarse:.2e}, dt 1.25e-7 {fine:.2e}");
        assert!(fine.abs() < 1e-3, "{kinematics:?}: residual {fine} of the wall work");
        assert!(fine.abs() < coarse.abs(), "{kinematics:?}: error should shrink with dt: {coarse} -> {fine}");
    }
}
