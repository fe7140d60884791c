//! The settle that ends when the charge is at rest (`settle_rest_speed`, capped by
//! `settle_seconds`): it ends early for a pile at rest, never before a falling ball has landed
//! and stopped, holds the cap, and leaves the run bit-identical to today's fixed settle when off.

use planetmill::config::MillConfig;
use planetmill::math::Vec3;
use planetmill::mill::Mill;

const DT: f64 = 2.5e-7;

/// Everything a run leaves behind, as bit patterns.
fn bits(mill: &mut Mill) -> Vec<u64> {
    let mut out: Vec<u64> = mill.ledger().values().map(f64::to_bits).to_vec();
    let s = mill.state();
    out.extend(s.positions.iter().chain(&s.velocities).chain(&s.spins).flat_map(|p| p.iter().map(|c| c.to_bits()).collect::<Vec<_>>()));
    out.extend(mill.series().columns.iter().flat_map(|c| c.iter().map(|v| v.to_bits()).collect::<Vec<_>>()));
    out.push(mill.impacts().kinds[0].count);
    out.push(mill.impacts().kinds[1].count);
    out
}

/// The largest speed relative to the (resting) bowl over the balls, translation and spin x r.
fn largest_speed(mill: &Mill) -> f64 {
    let r = mill.config().ball_radius;
    let v = mill.velocities().iter().map(|v| v.norm());
    let w = mill.spins().iter().map(|w| w.norm() * r);
    v.chain(w).fold(0.0, f64::max)
}

fn paper(settle_seconds: f64) -> MillConfig {
    MillConfig { settle_seconds, dt: Some(DT), ..MillConfig::default() }
}

#[test]
fn a_charge_at_rest_ends_its_settle_early_and_is_at_rest() {
    // Three balls set down on the bottom, apart: they only sink into their static overlap
    // m g / k_n (2e-8 m) and are at rest within a few contact times, far inside the cap.
    let (rest, hold) = (1e-3, 0.01);
    let cfg = MillConfig { n_balls: 3, settle_rest_speed: rest, settle_rest_seconds: hold, ..paper(0.3) };
    let r = cfg.ball_radius;
    let at = |x: f64, y: f64| Vec3::new(x, y, r);
    let mut mill = Mill::with_positions(cfg, vec![at(-0.02, 0.0), at(0.0, 0.0), at(0.0, 0.022)]).expect("inside, apart");
    mill.settle().expect("stable");
    let cap = (0.3 / DT).round() as u64;
    let run = mill.settle_steps_run();
    // It held still for the whole hold time (not less), and then stopped (not much more).
    let hold_steps = (hold / DT).round() as u64;
    assert!(run >= hold_steps && run < hold_steps + cap / 30, "{run} steps, hold {hold_steps}, cap {cap}");
    assert!(largest_speed(&mill) < rest, "{}", largest_speed(&mill));
    // Milling starts at t = 0 with the ledger counting from there.
    assert_eq!((mill.step_index(), mill.is_milling()), (0, true));
    mill.run(0.02, 1e-3).expect("mills");
    assert_eq!(mill.step_index(), (0.02 / DT).round() as i64);
    assert_eq!(mill.series().len(), 21);
    let l = mill.ledger().clone();
    assert!(l.residual().abs() < 1e-3 * l[planetmill::energy::Term::WallWork].abs(), "residual {}", l.residual());
}

#[test]
fn a_falling_ball_is_not_at_rest_until_it_has_landed_and_stopped() {
    // One ball released at rest with its centre 0.05 m above the bottom: it falls for
    // sqrt(2 (0.05 - r) / g) s before it first touches; the settle cannot end before that plus
    // the hold time (its speed exceeds the rest speed from rest_speed / g s after release on).
    let (rest, hold) = (1e-3, 0.005);
    let cfg = MillConfig { n_balls: 1, settle_rest_speed: rest, settle_rest_seconds: hold, ..paper(0.5) };
    let (r, g) = (cfg.ball_radius, cfg.gravity);
    let mut mill = Mill::with_positions(cfg, vec![Vec3::new(0.0, 0.0, 0.05)]).expect("inside the bowl");
    mill.settle().expect("stable");
    let fall = (2.0 * (0.05 - r) / g).sqrt();
    let run = mill.settle_steps_run() as f64 * DT;
    assert!(run >= fall + hold, "settle ended at {run} s, the ball lands at {fall} s");
    assert!(run < 0.5, "the ball comes to rest before the cap: {run} s");
    assert!(largest_speed(&mill) < rest);
    // Resting on the bottom: the centre one radius up, within the static overlap m g / k_n.
    let z = mill.positions_bowl()[0].z;
    let k_n = 0.5 * mill.config().ball_kn;
    assert!((r - z) > 0.0 && (r - z) < 2.0 * mill.config().ball_mass() * g / k_n, "z = {z}");
}

#[test]
fn the_cap_holds_and_an_unmet_criterion_changes_nothing() {
    // A rest speed no pile reaches within 2 ms: the settle runs its whole settle_seconds, and
    // the run is the fixed settle's bit for bit (the criterion only reads the state).
    let fixed = paper(0.002);
    let unmet = MillConfig { settle_rest_speed: 1e-12, settle_rest_seconds: 1e-3, ..fixed.clone() };
    let mut a = Mill::new(fixed).expect("valid");
    let mut b = Mill::new(unmet).expect("valid");
    a.run(0.005, 1e-3).expect("stable");
    b.run(0.005, 1e-3).expect("stable");
    let cap = (0.002 / DT).round() as u64;
    assert_eq!((a.settle_steps_run(), b.settle_steps_run()), (cap, cap));
    assert_eq!(bits(&mut a), bits(&mut b));
    // A criterion met at once but held for longer than the cap: the cap wins.
    let long_hold = MillConfig { settle_rest_speed: 10.0, settle_rest_seconds: 1.0, ..paper(0.002) };
    let mut c = Mill::new(long_hold).expect("valid");
    c.settle().expect("stable");
    assert_eq!(c.settle_steps_run(), cap);
    // Met at once and held one step: the settle takes exactly one step.
    let short = MillConfig { settle_rest_speed: 10.0, settle_rest_seconds: 0.0, ..paper(0.002) };
    let mut d = Mill::new(short).expect("valid");
    d.settle().expect("stable");
    assert_eq!((d.settle_steps_run(), d.step_index()), (1, 0));
}

#[test]
fn runs_sharing_an_early_settle_equal_runs_that_settle_alone() {
    // Three poured balls: at rest at once, so the settle ends after its hold time.
    let base = MillConfig { n_balls: 3, settle_rest_speed: 1e-3, settle_rest_seconds: 0.005, ..paper(0.3) };
    let configs: Vec<MillConfig> = [200.0, 450.0].iter().map(|&s| MillConfig { speed_rpm: s, ..base.clone() }).collect();
    let batch = planetmill::batch::run_batch(&configs, 0.005, 1e-3, 2);
    for (cfg, shared) in configs.iter().zip(batch) {
        let mut alone = Mill::new(cfg.clone()).expect("valid");
        alone.run(0.005, 1e-3).expect("stable");
        let mut shared = shared.expect("stable");
        assert_eq!(alone.settle_steps_run(), (0.005 / DT).round() as u64);
        assert_eq!(bits(&mut shared), bits(&mut alone), "{} r/min", cfg.speed_rpm);
    }
}
