//! The paper's mill: energy balance at the default time step, determinism, blow-up detection.

use super::common::{free_space, mill_with};
use planetmill::math::Vec3;
use planetmill::{Error, KinematicsReading, Mill, MillConfig, Term};

fn paper_mill(local_damping: f64, kinematics: KinematicsReading) -> MillConfig {
    let mut cfg = MillConfig { speed_rpm: 400.0, local_damping, kinematics, settle_seconds: 0.1, ..MillConfig::default() };
    cfg.dt = Some(cfg.recommended_dt());
    cfg
}

#[test]
fn energy_balance_closes_within_half_a_percent_at_400_rpm() {
    for kinematics in [KinematicsReading::Paper, KinematicsReading::DiscRelative] {
        for local_damping in [0.0, 0.4] {
            let mut mill = Mill::new(paper_mill(local_damping, kinematics)).unwrap();
            mill.run(0.15, 0.0).unwrap();
            let l = mill.ledger().clone();
            let share = l.residual().abs() / l[Term::WallWork];
            eprintln!(
                "400 r/min {kinematics:?} L_d {local_damping}: dt {:.3e}, wall work {:.3} J, residual {share:.2e}",
                mill.config().dt(),
                l[Term::WallWork]
            );
            assert!(l[Term::WallWork] > 1.0, "wall work {}", l[Term::WallWork]);
            assert!(share < 0.005, "{kinematics:?}, L_d {local_damping}: residual {share:.2e} of the wall work");
            if local_damping > 0.0 {
                assert!(l[Term::LocalDamping] > 0.0);
            } else {
                assert_eq!(l[Term::LocalDamping], 0.0);
            }
        }
    }
}

#[test]
fn the_same_run_twice_is_bit_identical() {
    let cfg = MillConfig { settle_seconds: 0.05, ..MillConfig::default() };
    let run = || {
        let mut mill = Mill::new(cfg.clone()).unwrap();
        mill.run(0.02, 1e-3).unwrap();
        (mill.state(), mill.series().clone())
    };
    let (a, sa) = run();
    let (b, sb) = run();
    assert_eq!(a, b);
    assert_eq!(sa, sb);
}

#[test]
fn a_run_restored_from_a_state_continues_bit_identically() {
    // dt pinned to the step this test was written at (the default was 2.5e-7 s before dt became
    // `Option`): 0.01 s is then 40 000 steps exactly, so two halves make the whole run.
    let cfg = MillConfig { settle_seconds: 0.05, dt: Some(2.5e-7), ..MillConfig::default() };
    let mut straight = Mill::new(cfg.clone()).unwrap();
    straight.run(0.02, 0.0).unwrap();
    let mut first = Mill::new(cfg.clone()).unwrap();
    first.run(0.01, 0.0).unwrap();
    let saved = first.state();
    let mut resumed = Mill::new(cfg).unwrap();
    resumed.restore(saved).unwrap();
    resumed.run(0.01, 0.0).unwrap();
    assert_eq!(straight.state(), resumed.state());
}

#[test]
fn a_blow_up_names_the_step_and_the_ball() {
    // Two balls overlapping by 60 % of a radius: stopped at once, naming ball 0 and its partner.
    let cfg = free_space(2);
    let c = Vec3::new(0.0, 0.0, 0.2);
    let x = [c, c + Vec3::new(0.014, 0.0, 0.0)];
    let mut mill = mill_with(cfg, &x, &[Vec3::zeros(); 2], &[Vec3::zeros(); 2]);
    match mill.run_steps(10, 0) {
        Err(Error::Unstable { step, ball, what, .. }) => {
            assert_eq!(step, 0);
            assert_eq!(ball, 0);
            assert!(what.contains("ball 1") && what.contains("dt"), "{what}");
        }
        other => panic!("expected an instability error, got {other:?}"),
    }
}

#[test]
fn a_blow_up_in_the_settle_counts_the_settles_own_steps() {
    // The 60 % overlap of the test above, met 7 steps into a 1 ms settle: the message counts
    // the settle's steps and time from its start, never the negative clock before milling.
    let cfg = MillConfig { settle_seconds: 1e-3, dt: Some(2.5e-7), ..free_space(2) };
    let c = Vec3::new(0.0, 0.0, 0.2);
    let mut mill = Mill::new(cfg).unwrap();
    let mut state = mill.state();
    assert_eq!((state.step_index, state.milling), (-4000, false));
    state.positions = vec![c, c + Vec3::new(0.014, 0.0, 0.0)];
    state.velocities = vec![Vec3::zeros(); 2];
    state.spins = vec![Vec3::zeros(); 2];
    state.pair_contacts.clear();
    state.step_index = -4000 + 7;
    mill.restore(state).unwrap();
    let err = mill.settle().unwrap_err();
    let Error::Unstable { step, settle, .. } = &err else { panic!("expected an instability error, got {err:?}") };
    assert_eq!((*step, *settle), (-3993, Some((7, 7.0 * 2.5e-7))));
    let text = err.to_string();
    assert!(text.contains("during the settle at its step 7 (1.750000e-6 s into the settle"), "{text}");
    assert!(!text.contains("step -"), "{text}");
}

#[test]
fn energy_appearing_without_input_stops_the_run() {
    // Two balls restored 30 % of a radius into each other: the spring releases ~6 kJ that no wall
    // or gravity supplied. The overlap is under the blow-up limit, so the energy guard must act.
    let cfg = free_space(2);
    let c = Vec3::new(0.0, 0.0, 0.2);
    let x = [c, c + Vec3::new(0.017, 0.0, 0.0)];
    let mut mill = mill_with(cfg, &x, &[Vec3::zeros(); 2], &[Vec3::zeros(); 2]);
    match mill.run_steps(100, 10) {
        Err(Error::Unstable { step, what, .. }) => {
            assert_eq!(step, 10);
            assert!(what.contains("appeared without input"), "{what}");
        }
        other => panic!("expected an instability error, got {other:?}"),
    }
}

#[test]
fn bad_states_are_refused_whole() {
    let mut mill = Mill::new(free_space(2)).unwrap();
    let before = mill.state();
    let mut s = before.clone();
    s.velocities[1].x = f64::NAN;
    assert!(matches!(mill.restore(s), Err(Error::State(_))));
    let mut s = before.clone();
    s.positions.pop();
    assert!(matches!(mill.restore(s), Err(Error::State(_))));
    assert_eq!(mill.state(), before, "a refused state leaves the mill untouched");
}

#[test]
fn balls_that_do_not_fit_are_refused() {
    let cfg = MillConfig { n_balls: 40, ..MillConfig::default() };
    match Mill::new(cfg) {
        Err(Error::Config { field, .. }) => assert_eq!(field, "n_balls"),
        other => panic!("expected a config error, got {:?}", other.map(|_| ())),
    }
}

#[test]
fn a_run_in_checked_chunks_equals_one_run() {
    // run() steps in chunks that end on sampling instants; its series and state equal one
    // run_steps call's, also when an earlier run left the step count between two samples.
    let cfg = MillConfig { settle_seconds: 0.02, ..MillConfig::default() };
    let every = (1e-3 / cfg.dt()).round() as u64;
    let first = (0.0123 / cfg.dt()).round() as u64;
    let second = (0.11 / cfg.dt()).round() as u64;
    let mut a = Mill::new(cfg.clone()).unwrap();
    a.run(0.0123, 1e-3).unwrap();
    a.run(0.11, 1e-3).unwrap();
    let mut b = Mill::new(cfg).unwrap();
    b.run_steps(first, every).unwrap();
    b.run_steps(second, every).unwrap();
    assert!(second > planetmill::mill::CHECK_STEPS);
    assert_eq!(a.state(), b.state());
    assert_eq!(a.series(), b.series());
    let mut stops = 0;
    let mut c = Mill::new(MillConfig { settle_seconds: 0.02, ..MillConfig::default() }).unwrap();
    let stopped = c
        .run_with_check(0.11, 1e-3, || {
            stops += 1;
            true
        })
        .unwrap();
    assert!(stopped && stops == 1);
    assert!(c.step_index() as u64 <= planetmill::mill::CHECK_STEPS);
}
