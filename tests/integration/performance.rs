//! The fast paths against the simple ones: the Verlet list (skin > 0) against the all-pairs
//! search (skin = 0), bit for bit, over settle and milling.

use planetmill::{DashpotMode, Mill, MillConfig};

/// Everything a run leaves behind, as bit patterns: ledger, full state, impact statistics and
/// the sampled series.
fn fingerprint(mill: &mut Mill) -> Vec<u64> {
    let mut out = Vec::new();
    let l = mill.ledger().clone();
    out.extend(l.values().map(f64::to_bits));
    let s = mill.state();
    for p in s.positions.iter().chain(&s.velocities).chain(&s.spins) {
        out.extend(p.iter().map(|c| c.to_bits()));
    }
    for h in s.wall_contacts.iter().chain(s.pair_contacts.iter().map(|(_, _, h)| h)) {
        out.extend(h.shear.iter().map(|c| c.to_bits()));
        out.extend([h.t_start, h.approach_speed, h.peak_force, h.dissipated].map(f64::to_bits));
    }
    for k in &mill.impacts().kinds {
        out.push(k.count);
        out.extend([k.impact_energy_sum, k.dissipated_sum, k.approach_speed_sum, k.duration_sum].map(f64::to_bits));
        out.extend(k.energy_hist.iter().chain(&k.speed_hist));
    }
    for column in &mill.series().columns {
        out.extend(column.iter().map(|v| v.to_bits()));
    }
    out
}

fn run(cfg: &MillConfig, seconds: f64) -> (Vec<u64>, u64) {
    let mut mill = Mill::new(cfg.clone()).expect("valid config");
    mill.run(seconds, 1e-3).expect("stable");
    (fingerprint(&mut mill), mill.impacts().kinds[0].count)
}

/// The Verlet list changes which pairs are tested, never the order of the sums.
fn assert_list_equals_all_pairs(cfg: MillConfig, seconds: f64) {
    let (listed, ball_ball_events) = run(&cfg, seconds);
    let (all_pairs, _) = run(&MillConfig { neighbor_skin: 0.0, ..cfg }, seconds);
    assert!(ball_ball_events > 0, "the run must exercise ball-ball contacts");
    assert_eq!(listed.len(), all_pairs.len());
    let first_diff = listed.iter().zip(&all_pairs).position(|(a, b)| a != b);
    assert_eq!(first_diff, None, "skin > 0 and skin = 0 differ");
}

#[test]
fn paper_mill_verlet_list_is_bit_identical_to_all_pairs() {
    let cfg = MillConfig { settle_seconds: 0.05, speed_rpm: 400.0, ..MillConfig::default() };
    assert_list_equals_all_pairs(cfg, 0.02);
}

/// The paper mill with every optional effect on: rolling resistance, air drag, charge damping,
/// dashpot mode 3 and a speed ramp.
fn optional_effects() -> MillConfig {
    MillConfig {
        settle_seconds: 0.02,
        rolling_friction: 0.02,
        air_drag_cd: 0.47,
        charge_damping: 2.0,
        dashpot_mode: DashpotMode::NoTensionNoShearWhileSliding,
        ramp_seconds: 0.005,
        ..MillConfig::default()
    }
}

#[test]
fn optional_effects_verlet_list_is_bit_identical_to_all_pairs() {
    assert_list_equals_all_pairs(optional_effects(), 0.01);
}

#[test]
fn large_charge_verlet_list_is_bit_identical_to_search_every_step() {
    // 200 balls: the cell-list search (N > 64), kept for many steps or redone at every step.
    let mut cfg = MillConfig {
        n_balls: 200,
        ball_radius: 0.005,
        bowl_radius: 0.05,
        bowl_height: 0.08,
        settle_seconds: 0.005,
        ..MillConfig::default()
    };
    cfg.dt = Some(cfg.recommended_dt());
    assert_list_equals_all_pairs(cfg, 0.005);
}

/// A charge large enough to step on the thread pool.
fn pool_sized_charge() -> MillConfig {
    let base = MillConfig { settle_seconds: 0.002, rolling_friction: 0.01, ..MillConfig::default() };
    planetmill::packing::scaled_bowl(&base, 2 * planetmill::mill::PARALLEL_MIN_BALLS, 0.3).expect("valid filling")
}

#[test]
fn threads_give_the_serial_result_bit_for_bit() {
    // The second charge has the body forces on: both paths run the one ball update
    // (`advance_balls`), the threaded one over chunks of balls, whose blocks start elsewhere.
    let with_body_forces = MillConfig { air_drag_cd: 0.47, charge_damping: 2.0, ..pool_sized_charge() };
    for cfg in [pool_sized_charge(), with_body_forces] {
        assert_threads_give_serial_result(cfg);
    }
}

#[test]
fn avx2_copy_is_bit_identical_to_the_baseline_copy() {
    if !planetmill::uses_avx2() {
        eprintln!("this CPU has no AVX2: only the baseline copy runs here, nothing to compare");
        return;
    }
    let cfg = optional_effects();
    let (avx2, events) = run(&cfg, 0.01);
    planetmill::allow_avx2(false);
    let baseline = run(&cfg, 0.01);
    planetmill::allow_avx2(true);
    assert!(events > 0, "the run must exercise ball-ball contacts");
    let first_diff = avx2.iter().zip(&baseline.0).position(|(a, b)| a != b);
    assert_eq!((avx2.len(), first_diff), (baseline.0.len(), None), "AVX2 and baseline copies differ");
}

fn assert_threads_give_serial_result(cfg: MillConfig) {
    let run_on = |threads: usize| {
        let mut mill = Mill::new(cfg.clone()).expect("valid config");
        mill.set_threads(threads).expect("a pool");
        mill.run(0.002, 2e-4).expect("stable");
        (fingerprint(&mut mill), mill.impacts().kinds[0].count)
    };
    let (serial, events) = run_on(1);
    assert!(events > 0, "the run must exercise ball-ball contacts");
    for threads in [2, 3] {
        let (parallel, _) = run_on(threads);
        assert_eq!(parallel.len(), serial.len());
        let first_diff = parallel.iter().zip(&serial).position(|(a, b)| a != b);
        assert_eq!(first_diff, None, "{threads} threads differ from 1");
    }
}

#[test]
fn threaded_failure_is_the_first_in_serial_order() {
    // Three faults in different chunks: a ball pushed into the wall, and two pairs pushed into
    // each other; the serial loop meets the lower pair first and so must the threads.
    let cfg = MillConfig { settle_seconds: 0.0, ..pool_sized_charge() };
    let fail_on = |threads: usize| {
        let mut mill = Mill::new(cfg.clone()).expect("valid config");
        let mut state = mill.state();
        let r = cfg.ball_radius;
        let n = state.positions.len();
        state.positions[5].x += cfg.bowl_radius;
        for (a, b) in [(n - 2, n - 1), (20, 21)] {
            state.positions[b] = state.positions[a] + planetmill::math::Vec3::new(0.5 * r, 0.0, 0.0);
        }
        mill.restore(state).expect("consistent state");
        mill.set_threads(threads).expect("a pool");
        mill.run_steps(1, 0).expect_err("overlaps must stop the run").to_string()
    };
    let serial = fail_on(1);
    assert!(serial.contains("ball-ball overlap"), "{serial}");
    assert_eq!(fail_on(2), serial);
    assert_eq!(fail_on(3), serial);
}

#[test]
fn memory_does_not_grow_with_the_steps() {
    let mut mill = Mill::new(MillConfig { settle_seconds: 0.01, ..MillConfig::default() }).expect("valid config");
    mill.run_steps(2_000, 0).expect("stable");
    let warm = mill.heap_bytes();
    mill.run_steps(100_000, 0).expect("stable");
    // A leak of even 8 bytes a step would add 800 kB to a mill of a few kB.
    assert!(mill.heap_bytes() <= 2 * warm, "{} bytes after warm-up, {} after 100k steps", warm, mill.heap_bytes());
    assert!(warm < 64 * 1024, "{warm} bytes for 15 balls");
}
