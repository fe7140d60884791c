//! The study behind the Hertz–Mindlin time step (docs/validation.md): how many steps the
//! shortest contact needs.
//!
//! 1. A ball-wall impact of agate on agate at 10 m/s (the default `hertz_impact_speed`) with
//!    e = 0.8, at dt = t_c / N: the errors of the contact time, the largest overlap and the
//!    restitution against Hertz's closed forms and the requested e.
//! 2. The paper's mill at 400 r/min under Hertz–Mindlin, 0.1 s after a 0.1 s settle, at the
//!    step that puts N steps in the shortest contact at 10 m/s: the ledger's residual.
//!
//!     cargo run --release --example hertz_step_study

use planetmill::config::ContactLawKind;
use planetmill::contact::material::HertzPair;
use planetmill::math::Vec3;
use planetmill::{Mill, MillConfig, Term};

fn hertz(speed_rpm: f64) -> MillConfig {
    MillConfig { contact_law: ContactLawKind::HertzMindlin, speed_rpm, settle_seconds: 0.1, ..MillConfig::default() }
}

fn main() {
    let v = 10.0;
    let base = MillConfig {
        n_balls: 2,
        bowl_radius: 0.2,
        bowl_height: 0.4,
        disc_radius: 0.0,
        speed_rpm: 0.0,
        gravity: 0.0,
        local_damping: 0.0,
        settle_seconds: 0.0,
        ball_friction: 0.0,
        wall_friction: 0.0,
        ..hertz(0.0)
    };
    let pair = HertzPair::of(&base).ball_wall;
    let (t_c, delta) = (pair.contact_time(v), pair.largest_overlap(v));
    println!("ball-wall at {v} m/s: t_c {t_c:.4e} s, delta_max {delta:.4e} m; Rayleigh time {:.4e} s", base.rayleigh_time());
    println!("{:>5} {:>11} {:>11} {:>11} {:>11}", "N", "dt [s]", "t_c err", "delta err", "e err");
    for n in [10.0, 20.0, 30.0, 50.0, 100.0, 200.0] {
        let (e, duration, overlap) = impact(&base, v, t_c / n);
        // Undamped t_c and delta_max are the closed forms; e = 0.8 damps the contact, so its
        // duration and overlap are compared at e = 1 (a second run).
        let (_, d1, o1) = impact(&MillConfig { wall_restitution: 1.0, ..base.clone() }, v, t_c / n);
        println!("{n:>5} {:>11.3e} {:>+11.2e} {:>+11.2e} {:>+11.2e}", t_c / n, d1 / t_c - 1.0, o1 / delta - 1.0, e / 0.8 - 1.0);
        let _ = (duration, overlap);
    }
    println!();
    let mill_cfg = hertz(400.0);
    let pairs = HertzPair::of(&mill_cfg);
    let shortest = [pairs.ball_ball, pairs.ball_wall, pairs.ball_lid].iter().map(|p| p.contact_time(v)).fold(f64::INFINITY, f64::min);
    println!("mill at 400 r/min: critical dt {:.3e} s, shortest contact {shortest:.3e} s", mill_cfg.critical_dt());
    println!("{:>5} {:>11} {:>11} {:>11} {:>11}", "N", "dt [s]", "wall work", "residual", "share");
    for n in [20.0, 30.0, 50.0, 100.0, 200.0] {
        let dt = shortest / n;
        let mut mill = Mill::new(MillConfig { dt: Some(dt), ..mill_cfg.clone() }).expect("valid");
        let outcome = mill.run(0.1, 0.0);
        let l = mill.ledger();
        match outcome {
            Ok(()) => println!(
                "{n:>5} {dt:>11.3e} {:>11.4} {:>+11.3e} {:>11.2e}",
                l[Term::WallWork],
                l.residual(),
                l.residual().abs() / l[Term::WallWork]
            ),
            Err(e) => println!("{n:>5} {dt:>11.3e} failed: {e}"),
        }
    }
}

/// A ball hitting the bottom at `v` with step `dt`: (restitution, duration, largest overlap).
fn impact(base: &MillConfig, v: f64, dt: f64) -> (f64, f64, f64) {
    let cfg = MillConfig { dt: Some(dt), ..base.clone() };
    let r = cfg.ball_radius;
    let mut mill = Mill::new(cfg).expect("valid");
    let mut state = mill.state();
    state.positions = vec![Vec3::new(0.0, 0.0, r), Vec3::new(0.1, 0.0, 0.3)];
    state.velocities = vec![Vec3::new(0.0, 0.0, -v), Vec3::zeros()];
    state.spins = vec![Vec3::zeros(); 2];
    state.pair_contacts.clear();
    state.wall_contacts.iter_mut().for_each(|h| *h = Default::default());
    state.step_index = 0;
    state.milling = true;
    mill.restore(state).expect("a consistent state");
    mill.reset_ledger();
    mill.set_keep_impact_log(true);
    let mut largest = 0.0f64;
    while mill.impacts().log.is_empty() {
        mill.run_steps(1, 0).expect("stable");
        largest = largest.max(r - mill.positions()[0].z);
    }
    (mill.velocities()[0].z / v, mill.impacts().log[0].duration, largest)
}
