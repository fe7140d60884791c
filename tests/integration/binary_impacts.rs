//! Binary impacts against the closed forms of SPEC §5: restitution and contact duration of a
//! linear spring-dashpot contact, ball-ball and ball-plane, in every dashpot mode.

use super::common::{free_space, mill_with, run_until_events};
use planetmill::math::Vec3;
use planetmill::{DashpotMode, MillConfig};
use std::f64::consts::PI;

// 1/10 000 of the contact period: the dashpot's half-step lag then shifts e by < 0.5 % even at
// beta = 0.9, where e ~ 1.5e-3 is most sensitive to it.
const DT: f64 = 5e-10;
const BETAS: [f64; 5] = [0.0, 0.1, 0.3, 0.6, 0.9];

/// Mode 0: e = exp(-pi beta / sqrt(1 - beta^2)); the contact lasts pi / (w sqrt(1 - beta^2)).
fn closed_form_full(beta: f64, w: f64) -> (f64, f64) {
    let s = (1.0 - beta * beta).sqrt();
    ((-PI * beta / s).exp(), PI / (w * s))
}

/// Modes 1 and 3: the damped oscillator m x'' + c x' + k x = 0 from x = 0, x' = v0, solved to
/// the instant the total force k x + c x' returns to zero; the balls then separate freely.
/// With x = v0/wd e^(-beta w t) sin(wd t), that instant has
/// (1 - 2 beta^2) sin(wd t) + 2 beta sqrt(1 - beta^2) cos(wd t) = 0, wd t in (0, pi).
fn closed_form_no_tension(beta: f64, w: f64) -> f64 {
    let s = (1.0 - beta * beta).sqrt();
    let theta = PI - (2.0 * beta * s).atan2(1.0 - 2.0 * beta * beta);
    let t = theta / (w * s);
    let velocity = (-beta * w * t).exp() * (theta.cos() - beta / s * theta.sin());
    -velocity
}

fn config(beta: f64, mode: DashpotMode) -> MillConfig {
    MillConfig { viscous_normal: beta, viscous_shear: beta, dashpot_mode: mode, dt: Some(DT), ..free_space(2) }
}

/// Head-on ball-ball impact at 1 m/s closing speed; returns (restitution, duration).
fn ball_ball(beta: f64, mode: DashpotMode) -> (f64, f64, f64) {
    let cfg = config(beta, mode);
    let r = cfg.ball_radius;
    let centre = Vec3::new(0.0, 0.0, 0.2);
    let gap = 1e-7;
    let x = [centre - Vec3::new(r + gap, 0.0, 0.0), centre + Vec3::new(r + gap, 0.0, 0.0)];
    let v = [Vec3::new(0.5, 0.0, 0.0), Vec3::new(-0.5, 0.0, 0.0)];
    let mut mill = mill_with(cfg.clone(), &x, &v, &[Vec3::zeros(); 2]);
    mill.set_keep_impact_log(true);
    run_until_events(&mut mill, 1, 2_000_000);
    let vel = mill.velocities();
    let e = (vel[1].x - vel[0].x) / 1.0;
    let event = mill.impacts().log[0];
    let m_c = 0.5 * cfg.ball_mass();
    let w = (planetmill::config::series_stiffness(cfg.ball_kn, cfg.ball_kn) / m_c).sqrt();
    (e, event.duration, w)
}

/// A ball hitting the bottom plane at 1 m/s; returns (restitution, duration, w).
fn ball_plane(beta: f64, mode: DashpotMode) -> (f64, f64, f64) {
    let cfg = config(beta, mode);
    let r = cfg.ball_radius;
    let x = [Vec3::new(0.0, 0.0, r + 1e-7), Vec3::new(0.1, 0.0, 0.3)];
    let v = [Vec3::new(0.0, 0.0, -1.0), Vec3::zeros()];
    let mut mill = mill_with(cfg.clone(), &x, &v, &[Vec3::zeros(); 2]);
    mill.set_keep_impact_log(true);
    run_until_events(&mut mill, 1, 2_000_000);
    let e = mill.velocities()[0].z;
    let event = mill.impacts().log[0];
    let w = (planetmill::config::series_stiffness(cfg.ball_kn, cfg.wall_kn) / cfg.ball_mass()).sqrt();
    (e, event.duration, w)
}

fn assert_close(what: &str, got: f64, want: f64, rel: f64) {
    assert!((got - want).abs() <= rel * want.abs(), "{what}: got {got}, closed form {want}");
}

#[test]
fn ball_ball_mode_0_restitution_and_duration() {
    for beta in BETAS {
        let (e, duration, w) = ball_ball(beta, DashpotMode::Full);
        let (e_cf, t_cf) = closed_form_full(beta, w);
        eprintln!("ball-ball beta {beta}: e {e:.5} vs {e_cf:.5}, duration {duration:.4e} vs {t_cf:.4e}");
        assert_close(&format!("e, beta {beta}"), e, e_cf, 0.01);
        assert_close(&format!("duration, beta {beta}"), duration, t_cf, 0.01);
    }
}

#[test]
fn ball_plane_mode_0_restitution_and_duration() {
    for beta in BETAS {
        let (e, duration, w) = ball_plane(beta, DashpotMode::Full);
        let (e_cf, t_cf) = closed_form_full(beta, w);
        assert_close(&format!("e, beta {beta}"), e, e_cf, 0.01);
        assert_close(&format!("duration, beta {beta}"), duration, t_cf, 0.01);
    }
}

#[test]
fn modes_1_and_3_end_when_the_force_vanishes() {
    for mode in [DashpotMode::NoTension, DashpotMode::NoTensionNoShearWhileSliding] {
        for beta in [0.1, 0.3, 0.6, 0.9] {
            let (e_bb, _, w_bb) = ball_ball(beta, mode);
            let (e_bp, _, w_bp) = ball_plane(beta, mode);
            assert_close(&format!("{mode:?} ball-ball e, beta {beta}"), e_bb, closed_form_no_tension(beta, w_bb), 0.01);
            assert_close(&format!("{mode:?} ball-plane e, beta {beta}"), e_bp, closed_form_no_tension(beta, w_bp), 0.01);
            // Ending at zero force returns more energy than mode 0.
            assert!(e_bb > closed_form_full(beta, w_bb).0);
        }
    }
}

#[test]
fn mode_2_head_on_equals_mode_0() {
    // No sliding in a head-on impact, so dropping the shear dashpot while sliding changes nothing.
    let (e0, t0, _) = ball_ball(0.3, DashpotMode::Full);
    let (e2, t2, _) = ball_ball(0.3, DashpotMode::NoShearWhileSliding);
    assert_eq!(e0, e2);
    assert_eq!(t0, t2);
}

#[test]
fn no_tension_closed_form_reduces_to_elastic_and_matches_mode_0_shape() {
    // Independent checks of the helper itself: beta -> 0 gives e -> 1; at beta = 1/sqrt(2) the
    // force vanishes a quarter period in (wd t = pi/2).
    assert!((closed_form_no_tension(1e-9, 1.0) - 1.0).abs() < 1e-6);
    let b = 0.5f64.sqrt();
    let s = (1.0 - b * b).sqrt();
    let expected = (-b * (PI / 2.0) / s).exp() * (b / s);
    assert!((closed_form_no_tension(b, 1.0) - expected).abs() < 1e-12);
}
