//! Batches step mills of one shape in lockstep, lane k of the SIMD registers holding mill k
//! (`planetmill::lanes`): every lane's run equals its mill's own single run bit for bit (ledger,
//! full state, series, impact statistics and log), whatever the other lanes do, in whatever
//! order the batch lists them and for every thread count; mills the lanes do not support, and
//! a group in which a lane fails, run the plain path with the single run's result or error.

use planetmill::batch::{run_batch, run_batch_with};
use planetmill::config::{ContactLawKind, DashpotMode, MillConfig};
use planetmill::error::Error;
use planetmill::lanes::{lane_shape, run_in_lanes, settle_in_lanes};
use planetmill::mill::Mill;
use planetmill::{Term, allow_lanes, uses_lanes};

/// Everything a run leaves behind, as bit patterns (the contact histories through their debug
/// text, which tells -0.0 from 0.0 and prints every f64 exactly). The neighbour list's rebuild
/// count is a timing figure (the lanes test all pairs) and is left out.
fn bits(mill: &mut Mill) -> Vec<String> {
    let mut out: Vec<String> = mill.ledger().values().map(|v| v.to_bits().to_string()).to_vec();
    let s = mill.state();
    let v3 = |v: &planetmill::math::Vec3| v.iter().map(|c| c.to_bits().to_string()).collect::<Vec<_>>();
    out.extend(s.positions.iter().chain(&s.velocities).chain(&s.spins).flat_map(v3));
    out.push(format!("{:?} {:?} {} {}", s.pair_contacts, s.wall_contacts, s.step_index, s.milling));
    out.extend(mill.series().columns.iter().flat_map(|c| c.iter().map(|v| v.to_bits().to_string()).collect::<Vec<_>>()));
    out.extend(mill.series().positions_bowl.iter().flat_map(v3));
    out.push(format!("{:?}", mill.impacts()));
    out
}

/// The run of `cfg` alone, as a batch of one runs it.
fn alone(cfg: &MillConfig, seconds: f64, interval: f64, log: bool) -> Mill {
    let mut mill = Mill::new(cfg.clone()).expect("valid");
    mill.set_keep_impact_log(log);
    mill.run(seconds, interval).expect("stable");
    mill
}

/// The paper's mill at a time step of its own: the recommended step depends on the damping,
/// and mills of different steps cannot step in lockstep.
fn paper() -> MillConfig {
    MillConfig { settle_seconds: 0.02, dt: Some(2.5e-7), ..MillConfig::default() }
}

#[test]
fn every_lane_equals_its_single_run_bit_for_bit() {
    // Off by default in the portable build (slower than the plain path there); every test here
    // turns them on, none off, so tests running at once see them on (results are the same bit
    // for bit either way).
    allow_lanes(true);
    assert!(uses_lanes());
    let base = paper();
    // Speeds, damping, friction, stiffness, dashpots, gravity and seeds differ between lanes;
    // runs 0-4 and 6-7 share the default shape (a group of 4 and one of 3 padded to 4 lanes;
    // run 4 has rolling resistance, which the lanes run too), run 5 another ball count (plain
    // path, alone in its shape), run 8 another dashpot mode (its own shape: a group of one, plain).
    let configs = vec![
        MillConfig { speed_rpm: 200.0, ..base.clone() },
        MillConfig { speed_rpm: 500.0, local_damping: 0.0, viscous_normal: 0.3, viscous_shear: 0.1, seed: 2, ..base.clone() },
        MillConfig { speed_rpm: 300.0, ball_friction: 0.1, wall_friction: 0.5, ramp_seconds: 0.003, seed: 3, ..base.clone() },
        MillConfig { speed_rpm: 450.0, wall_kn: 1.4e9, liner_viscous: Some(0.2), gravity: 9.0, seed: 4, ..base.clone() },
        MillConfig { rolling_friction: 0.05, seed: 5, ..base.clone() },
        MillConfig { n_balls: 10, seed: 6, ..base.clone() },
        MillConfig { speed_rpm: 350.0, seed: 7, ..base.clone() },
        MillConfig { speed_rpm: 600.0, local_damping: 0.1, seed: 8, ..base.clone() },
        MillConfig { dashpot_mode: DashpotMode::NoTensionNoShearWhileSliding, seed: 9, ..base.clone() },
    ];
    // Ball paths for run 1 and an impact log for run 6 (they show in the series and the log).
    let prepare = |k: usize, m: &mut Mill| {
        m.series_mut().record_balls = k == 1;
        m.set_keep_impact_log(k == 6);
    };
    let (seconds, interval) = (0.03, 1e-3);
    let batch = run_batch_with(&configs, seconds, interval, 2, prepare);
    for (k, (cfg, out)) in configs.iter().zip(batch).enumerate() {
        let mut single = Mill::new(cfg.clone()).expect("valid");
        prepare(k, &mut single);
        single.run(seconds, interval).expect("stable");
        let mut out = out.expect("stable");
        assert_eq!(bits(&mut out), bits(&mut single), "run {k}");
        let in_lanes = matches!(k, 0 | 1 | 2 | 3 | 4 | 6 | 7);
        assert_eq!(out.lane_steps() > 0, in_lanes, "run {k}: {} lane steps", out.lane_steps());
        if in_lanes {
            // The settle (0.02 s) and the milling (0.03 s), all at dt = 2.5e-7 s.
            assert_eq!(out.lane_steps(), 200_000, "run {k}");
        }
        // The energy ledger closes on every lane: a residual within 1 % of the wall's work.
        let ledger = out.ledger();
        assert!(ledger.residual().abs() < 0.01 * ledger[Term::WallWork].abs(), "run {k}: {ledger:?}");
        assert!(out.impacts().kinds[1].count > 0, "run {k}: the balls hit the walls");
    }
}

#[test]
fn lanes_give_the_same_results_for_every_thread_count_and_order() {
    allow_lanes(true);
    let configs: Vec<MillConfig> = (0..5).map(|k| MillConfig { speed_rpm: 200.0 + 70.0 * k as f64, seed: 1 + k, ..paper() }).collect();
    let one: Vec<Vec<String>> = run_batch(&configs, 0.01, 1e-3, 1).into_iter().map(|m| bits(&mut m.expect("stable"))).collect();
    let two: Vec<Vec<String>> = run_batch(&configs, 0.01, 1e-3, 2).into_iter().map(|m| bits(&mut m.expect("stable"))).collect();
    assert_eq!(one, two);
    // Reversed, the groups are other mills (4 + 1): each run's result is still its own.
    let reversed: Vec<MillConfig> = configs.iter().rev().cloned().collect();
    let back: Vec<Vec<String>> = run_batch(&reversed, 0.01, 1e-3, 2).into_iter().rev().map(|m| bits(&mut m.expect("stable"))).collect();
    assert_eq!(one, back);
}

#[test]
fn runs_sharing_a_settle_share_lanes_and_equal_single_runs() {
    allow_lanes(true);
    // One seed, four speeds: one settle (plain: a group of one), then four mills in lanes.
    let configs: Vec<MillConfig> = [200.0, 300.0, 400.0, 500.0].map(|n| MillConfig { speed_rpm: n, ..paper() }).to_vec();
    for (k, out) in run_batch(&configs, 0.02, 1e-3, 2).into_iter().enumerate() {
        let mut out = out.expect("stable");
        assert_eq!(out.lane_steps(), 80_000, "run {k}: the milling only");
        assert_eq!(bits(&mut out), bits(&mut alone(&configs[k], 0.02, 1e-3, false)), "run {k}");
    }
}

#[test]
fn a_lane_that_fails_leaves_its_group_to_the_plain_path_with_its_own_error() {
    // Run 1's balls may overlap by 1e-4 of their radius only: its first impact stops it. The
    // group then runs each mill alone from the group's start.
    let base = MillConfig { settle_seconds: 0.0, ..paper() };
    let configs =
        [base.clone(), MillConfig { max_overlap_fraction: 1e-4, seed: 2, ..base.clone() }, MillConfig { seed: 3, ..base.clone() }];
    let mut mills: Vec<Mill> = configs.iter().map(|c| Mill::new(c.clone()).expect("valid")).collect();
    let mut refs: Vec<&mut Mill> = mills.iter_mut().collect();
    assert!(settle_in_lanes(&mut refs).iter().all(|r| r.is_ok()), "no settle: nothing can fail");
    let outcomes = run_in_lanes(&mut refs, 0.01, 1e-3);
    let Err(Error::Unstable { what, .. }) = &outcomes[1] else { panic!("run 1 fails: {:?}", outcomes[1]) };
    assert!(what.contains("overlap"), "{what}");
    let mut single = Mill::new(configs[1].clone()).expect("valid");
    let single_error = single.run(0.01, 1e-3).expect_err("fails alone too");
    assert_eq!(format!("{:?}", outcomes[1].as_ref().unwrap_err()), format!("{single_error:?}"));
    for k in [0, 2] {
        assert!(outcomes[k].is_ok());
        assert_eq!(mills[k].lane_steps(), 0, "run {k} ran the plain path");
        assert_eq!(bits(&mut mills[k]), bits(&mut alone(&configs[k], 0.01, 1e-3, false)), "run {k}");
    }
}

/// Rolling resistance (mu_r), air drag (C_d) and charge damping (1/s) of run `k` of the
/// effects tests: each effect on in some runs and off in others, at other values, alone or
/// together (runs 1 and 6 have none).
fn effects(k: usize) -> (f64, f64, f64) {
    [
        (0.05, 0.0, 0.0),
        (0.0, 0.0, 0.0),
        (0.0, 800.0, 0.0),
        (0.0, 0.0, 50.0),
        (0.02, 1600.0, 25.0),
        (0.1, 0.0, 100.0),
        (0.0, 0.0, 0.0),
        (0.05, 400.0, 10.0),
    ][k]
}

fn with_effects(cfg: MillConfig, k: usize) -> MillConfig {
    let (rolling_friction, air_drag_cd, charge_damping) = effects(k);
    MillConfig { rolling_friction, air_drag_cd, charge_damping, ..cfg }
}

#[test]
fn lanes_with_rolling_resistance_air_drag_and_charge_damping_equal_single_runs_bit_for_bit() {
    allow_lanes(true);
    // Eight runs of the paper's mill (other speeds, damping, friction and seeds), the three
    // effects mixed between the lanes: two groups of four, settled and milled in lanes.
    let base = paper();
    let configs: Vec<MillConfig> = (0..8)
        .map(|k| {
            let speed_rpm = 200.0 + 50.0 * k as f64;
            let local_damping = if k % 3 == 0 { 0.0 } else { base.local_damping };
            with_effects(
                MillConfig { speed_rpm, local_damping, ball_friction: 0.1 + 0.05 * k as f64, seed: 1 + k as u64, ..base.clone() },
                k,
            )
        })
        .collect();
    let prepare = |k: usize, m: &mut Mill| m.set_keep_impact_log(k == 4);
    let (seconds, interval) = (0.03, 1e-3);
    let batch = run_batch_with(&configs, seconds, interval, 2, prepare);
    for (k, (cfg, out)) in configs.iter().zip(batch).enumerate() {
        let mut out = out.expect("stable");
        let mut single = alone(cfg, seconds, interval, k == 4);
        assert_eq!(bits(&mut out), bits(&mut single), "run {k}");
        // The settle (0.02 s) and the milling (0.03 s), all at dt = 2.5e-7 s, in lanes.
        assert_eq!(out.lane_steps(), 200_000, "run {k}");
        // Each effect took energy where it is on, and only there.
        let (rolling, drag, charge) = effects(k);
        let ledger = out.ledger();
        assert_eq!(ledger[Term::Rolling] > 0.0, rolling > 0.0, "run {k}: {ledger:?}");
        assert_eq!(ledger[Term::AirDrag] > 0.0, drag > 0.0, "run {k}: {ledger:?}");
        assert_eq!(ledger[Term::ChargeDamping] > 0.0, charge > 0.0, "run {k}: {ledger:?}");
        for (term, on) in [(Term::Rolling, rolling), (Term::AirDrag, drag), (Term::ChargeDamping, charge)] {
            if on == 0.0 {
                assert_eq!(ledger[term], 0.0, "run {k}: {term:?}");
            }
        }
        // The energy ledger closes on every lane: a residual within 1 % of the wall's work.
        assert!(ledger.residual().abs() < 0.01 * ledger[Term::WallWork].abs(), "run {k}: {ledger:?}");
    }
}

#[test]
fn a_failing_lane_with_the_effects_on_leaves_its_group_to_the_plain_path() {
    // As above, with rolling resistance, air drag and charge damping mixed between the lanes:
    // run 1's first impact overlaps too far, and the group runs each mill alone from its start.
    let base = MillConfig { settle_seconds: 0.0, ..paper() };
    let configs: Vec<MillConfig> = (0..4)
        .map(|k| {
            let cfg = MillConfig { seed: 1 + k as u64, speed_rpm: 250.0 + 100.0 * k as f64, ..base.clone() };
            let cfg = if k == 1 { MillConfig { max_overlap_fraction: 1e-4, ..cfg } } else { cfg };
            with_effects(cfg, [4, 5, 0, 3][k])
        })
        .collect();
    let mut mills: Vec<Mill> = configs.iter().map(|c| Mill::new(c.clone()).expect("valid")).collect();
    let mut refs: Vec<&mut Mill> = mills.iter_mut().collect();
    assert!(settle_in_lanes(&mut refs).iter().all(|r| r.is_ok()), "no settle: nothing can fail");
    let outcomes = run_in_lanes(&mut refs, 0.01, 1e-3);
    let Err(Error::Unstable { what, .. }) = &outcomes[1] else { panic!("run 1 fails: {:?}", outcomes[1]) };
    assert!(what.contains("overlap"), "{what}");
    let single_error = Mill::new(configs[1].clone()).expect("valid").run(0.01, 1e-3).expect_err("fails alone too");
    assert_eq!(format!("{:?}", outcomes[1].as_ref().unwrap_err()), format!("{single_error:?}"));
    for k in [0, 2, 3] {
        assert!(outcomes[k].is_ok());
        assert_eq!(mills[k].lane_steps(), 0, "run {k} ran the plain path");
        assert_eq!(bits(&mut mills[k]), bits(&mut alone(&configs[k], 0.01, 1e-3, false)), "run {k}");
    }
}

/// A Hertz–Mindlin paper mill at speed `speed_rpm` (seed `seed`) with restitutions `e` (balls,
/// walls, lid), the lid `lid_young` stiff, at time step `dt`: the mills of one step share lanes.
fn hertz(speed_rpm: f64, seed: u64, e: [f64; 3], lid_young: f64, dt: f64) -> MillConfig {
    MillConfig {
        contact_law: ContactLawKind::HertzMindlin,
        speed_rpm,
        seed,
        ball_restitution: e[0],
        wall_restitution: e[1],
        lid_restitution: e[2],
        lid_young,
        settle_seconds: 0.01,
        dt: Some(dt),
        ..MillConfig::default()
    }
}

/// The Hertz mills of the tests: other speeds, seeds, restitutions (balls, walls, lid) and lid
/// stiffness in each, at the smallest recommended step of the four (the lowest restitution's).
fn hertz_group() -> Vec<MillConfig> {
    let spec =
        [(250.0, [0.8, 0.6, 0.9], 70e9), (600.0, [0.5, 0.8, 0.6], 5e9), (400.0, [0.9, 0.95, 0.8], 70e9), (700.0, [0.7, 0.7, 0.5], 20e9)];
    let dt = spec.iter().map(|&(n, e, y)| MillConfig { dt: None, ..hertz(n, 1, e, y, 1.0) }.dt()).fold(f64::INFINITY, f64::min);
    spec.iter().enumerate().map(|(k, &(n, e, y))| hertz(n, 11 + k as u64, e, y, dt)).collect()
}

#[test]
fn hertz_mindlin_mills_settle_and_mill_in_lanes_as_their_single_runs_bit_for_bit() {
    allow_lanes(true);
    let configs = hertz_group();
    let dt = configs[0].dt();
    // Each settles (0.01 s) and mills (0.01 s) in the lanes of one group of four.
    let (seconds, interval) = (0.01, 1e-3);
    let prepare = |k: usize, m: &mut Mill| m.set_keep_impact_log(k == 2);
    let batch = run_batch_with(&configs, seconds, interval, 2, prepare);
    for (k, (cfg, out)) in configs.iter().zip(batch).enumerate() {
        let mut out = out.expect("stable");
        let mut single = alone(cfg, seconds, interval, k == 2);
        assert_eq!(bits(&mut out), bits(&mut single), "run {k}");
        assert_eq!(out.lane_steps(), (0.02 / dt).round() as u64, "run {k}: settle and milling in lanes");
        let ledger = out.ledger();
        assert!(ledger.residual().abs() < 0.01 * ledger[Term::WallWork].abs(), "run {k}: {ledger:?}");
        // The changing k_t was booked, in the lanes as alone (the ledgers' bits above).
        assert!(ledger[Term::ShearStiffness] != 0.0, "run {k}");
        assert!(out.impacts().kinds[0].count > 0 && out.impacts().kinds[1].count > 0, "run {k}: the balls hit each other and the walls");
    }
}

#[test]
fn the_lanes_apply_each_hertz_mills_own_lid_law() {
    // In a bowl of 6 cm the balls reach the lid: a softer lid changes the run (shown on the
    // plain path), and the lanes, which give each lane its lid law, still equal the single runs.
    allow_lanes(true);
    let configs: Vec<MillConfig> = hertz_group().into_iter().map(|c| MillConfig { bowl_height: 0.06, ..c }).collect();
    let (seconds, interval) = (0.01, 0.0);
    let stiff_lid = MillConfig { lid_young: configs[3].wall_young, lid_restitution: configs[3].wall_restitution, ..configs[3].clone() };
    let (mut soft, mut stiff) = (alone(&configs[3], seconds, interval, false), alone(&stiff_lid, seconds, interval, false));
    assert_ne!(bits(&mut soft), bits(&mut stiff), "the lid was touched");
    let mixed = vec![configs[0].clone(), stiff_lid.clone(), configs[2].clone(), configs[3].clone()];
    for (k, (cfg, out)) in mixed.iter().zip(run_batch(&mixed, seconds, interval, 1)).enumerate() {
        let mut out = out.expect("stable");
        assert!(out.lane_steps() > 0, "run {k} in lanes");
        assert_eq!(bits(&mut out), bits(&mut alone(cfg, seconds, interval, false)), "run {k}");
    }
}

#[test]
fn linear_and_hertz_mills_of_one_batch_step_in_groups_of_their_own_law() {
    allow_lanes(true);
    // Linear and Hertz runs interleaved: a group of three of each law (never one of both).
    let hertz_runs = hertz_group();
    let linear_runs: Vec<MillConfig> =
        (0..3).map(|k| MillConfig { speed_rpm: 300.0 + 100.0 * k as f64, seed: 21 + k, settle_seconds: 0.01, ..paper() }).collect();
    let configs: Vec<MillConfig> =
        (0..6).map(|k| if k % 2 == 0 { linear_runs[k / 2].clone() } else { hertz_runs[k / 2].clone() }).collect();
    let (seconds, interval) = (0.005, 1e-3);
    for (k, (cfg, out)) in configs.iter().zip(run_batch(&configs, seconds, interval, 2)).enumerate() {
        let mut out = out.expect("stable");
        assert_eq!(out.lane_steps(), ((cfg.settle_seconds + seconds) / cfg.dt()).round() as u64, "run {k} in lanes");
        assert_eq!(bits(&mut out), bits(&mut alone(cfg, seconds, interval, false)), "run {k}");
        // A linear mill books no change of k_t and carries no compliance.
        let linear = cfg.contact_law == ContactLawKind::Linear;
        assert_eq!(out.ledger()[Term::ShearStiffness] == 0.0, linear, "run {k}");
        let state = out.state();
        let carried = state.pair_contacts.iter().map(|c| &c.2).chain(&state.wall_contacts).any(|h| h.shear_compliance != 0.0);
        assert_eq!(carried, !linear, "run {k}");
    }
    // The lane shapes of the two laws differ even where everything else is alike.
    let linear = Mill::new(MillConfig { dt: Some(1e-7), ..paper() }).expect("valid");
    let hertz = Mill::new(MillConfig { contact_law: ContactLawKind::HertzMindlin, dt: Some(1e-7), ..paper() }).expect("valid");
    assert!(lane_shape(&linear).is_some() && lane_shape(&hertz).is_some() && lane_shape(&linear) != lane_shape(&hertz));
}
