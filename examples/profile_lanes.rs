//! Timings of the lanes over mills (`planetmill::lanes`) on one thread: `PLANETMILL_LANES_K`
//! (default 4; 2 or 3 for a group of that width) paper mills at 200-500 r/min (different seeds),
//! settled 0.01 s and milled 0.01 s beforehand, then `PLANETMILL_PROFILE_STEPS` (default
//! 100 000) steps of each, once in lanes (`run_in_lanes`, groups of 4) and once one mill after
//! the other (`Mill::run`), in `PLANETMILL_ROUNDS` (default 5) interleaved rounds, for each
//! contact law of `PLANETMILL_LANES_LAW` (`linear`: PFC's, dt 2.5e-7 s; `hertz`: Hertz–Mindlin
//! at its recommended step; `both`, the default: both, interleaved in each round, and the ratio
//! of their rates). Prints the medians in mill-steps per
//! second of wall time and of the thread's CPU time (Linux: `/proc/thread-self/schedstat`, so
//! that time spent waiting for a core on a loaded machine does not count), the median of the
//! rounds' own ratios, and checks that both give the same ledgers bit for bit. With
//! `PLANETMILL_LANES_EFFECTS=1` the mills have rolling resistance, air drag and charge damping,
//! mixed between them (mill k: mu_r 0.05, 0, 0.02, 0.1; C_d 0, 800, 0, 1600; charge damping 0,
//! 0, 25, 50 1/s, repeating), the loop's design families for those effects.
//!
//!     cargo build --release --example profile_lanes
//!     target/release/examples/profile_lanes
//!     PLANETMILL_LANES_LAW=hertz PLANETMILL_LANES_K=3 target/release/examples/profile_lanes
//!     PLANETMILL_LANES_EFFECTS=1 target/release/examples/profile_lanes
//!     valgrind --tool=callgrind --toggle-collect='*measure*' target/release/examples/profile_lanes

use planetmill::config::ContactLawKind;
use planetmill::lanes::run_in_lanes;
use planetmill::{Mill, MillConfig};
use std::hint::black_box;

fn setting(name: &str, default: u64) -> u64 {
    std::env::var(name).ok().map_or(default, |s| s.parse().unwrap_or_else(|_| panic!("{name} must be a whole number, got {s:?}")))
}

#[inline(never)]
fn measure_lanes(mills: &mut [Mill], seconds: f64) {
    for group in mills.chunks_mut(4) {
        let mut refs: Vec<&mut Mill> = group.iter_mut().collect();
        for r in run_in_lanes(black_box(&mut refs), seconds, 0.0) {
            r.expect("stable");
        }
    }
}

#[inline(never)]
fn measure_plain(mills: &mut [Mill], seconds: f64) {
    for mill in mills.iter_mut() {
        mill.run(black_box(seconds), 0.0).expect("stable");
    }
}

/// Seconds this thread has run on a CPU (Linux), or `None` elsewhere.
fn cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(s.split_whitespace().next()?.parse::<f64>().ok()? * 1e-9)
}

/// Wall and CPU seconds of `f`.
fn timed(f: impl FnOnce()) -> (f64, f64) {
    let (t, c) = (std::time::Instant::now(), cpu_seconds());
    f();
    let cpu = c.zip(cpu_seconds()).map_or(f64::NAN, |(a, b)| b - a);
    (t.elapsed().as_secs_f64(), cpu)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The mills of one law, their step, and the rounds' rates (mill-steps per second: lanes and
/// plain, of wall and CPU time), the last round's end states.
struct Case {
    name: &'static str,
    start: Vec<Mill>,
    dt: f64,
    rates: [Vec<f64>; 4],
    ends: (Vec<Mill>, Vec<Mill>),
}

/// `k` mills of `law` at 200-500 r/min (seeds 1..k; with `effects` the mixed effects), at one
/// step (the linear law's 2.5e-7 s, Hertz–Mindlin's recommended step), settled and milled
/// 0.01 s.
fn case(name: &'static str, k: usize, effects: bool) -> Case {
    let law = if name == "hertz" { ContactLawKind::HertzMindlin } else { ContactLawKind::Linear };
    let base = MillConfig { contact_law: law, settle_seconds: 0.01, ..MillConfig::default() };
    let dt = if law == ContactLawKind::Linear { 2.5e-7 } else { base.recommended_dt() };
    let start: Vec<Mill> = (0..k)
        .map(|i| {
            let speed = 200.0 + 300.0 * i as f64 / (k.max(2) - 1) as f64;
            let mut cfg = MillConfig { speed_rpm: speed, seed: 1 + i as u64, dt: Some(dt), ..base.clone() };
            if effects {
                cfg.rolling_friction = [0.05, 0.0, 0.02, 0.1][i % 4];
                cfg.air_drag_cd = [0.0, 800.0, 0.0, 1600.0][i % 4];
                cfg.charge_damping = [0.0, 0.0, 25.0, 50.0][i % 4];
            }
            let mut mill = Mill::new(cfg).expect("valid");
            mill.run(0.01, 0.0).expect("stable");
            mill
        })
        .collect();
    Case { name, ends: (start.clone(), start.clone()), start, dt, rates: Default::default() }
}

fn main() {
    if std::env::var("PLANETMILL_NO_AVX2").is_ok() {
        planetmill::allow_avx2(false);
    }
    let k = setting("PLANETMILL_LANES_K", 4) as usize;
    let steps = setting("PLANETMILL_PROFILE_STEPS", 100_000);
    let rounds = setting("PLANETMILL_ROUNDS", 5);
    let effects = setting("PLANETMILL_LANES_EFFECTS", 0) != 0;
    let laws: Vec<&'static str> = match std::env::var("PLANETMILL_LANES_LAW").as_deref() {
        Ok("linear") => vec!["linear"],
        Ok("hertz") => vec!["hertz"],
        Ok("both") | Err(_) => vec!["linear", "hertz"],
        Ok(other) => panic!("PLANETMILL_LANES_LAW must be linear, hertz or both, got {other:?}"),
    };
    let mut cases: Vec<Case> = laws.iter().map(|&law| case(law, k, effects)).collect();
    let work = (k as u64 * steps) as f64;
    // Interleaved: in each round every law's lanes, then its plain path.
    for _ in 0..rounds {
        for c in cases.iter_mut() {
            let seconds = steps as f64 * c.dt;
            let mut in_lanes = c.start.clone();
            let (wall, cpu) = timed(|| measure_lanes(&mut in_lanes, seconds));
            c.rates[0].push(work / wall);
            c.rates[2].push(work / cpu);
            let mut alone = c.start.clone();
            let (wall, cpu) = timed(|| measure_plain(&mut alone, seconds));
            c.rates[1].push(work / wall);
            c.rates[3].push(work / cpu);
            c.ends = (in_lanes, alone);
        }
    }
    for c in cases.iter_mut() {
        report(c, k, steps, rounds, effects);
    }
    if cases.len() == 2 {
        let ratio = |i: usize| median(cases[1].rates[i].clone()) / median(cases[0].rates[i].clone());
        println!(
            "hertz / linear mill-steps per second: plain {:.2} (CPU {:.2}), lanes {:.2} (CPU {:.2})",
            ratio(1),
            ratio(3),
            ratio(0),
            ratio(2)
        );
    }
}

fn report(c: &mut Case, k: usize, steps: u64, rounds: u64, effects: bool) {
    let [lanes, plain, lanes_cpu, plain_cpu] = &c.rates;
    let round_ratios: Vec<f64> = lanes.iter().zip(plain).map(|(a, b)| a / b).collect();
    let round_ratios_cpu: Vec<f64> = lanes_cpu.iter().zip(plain_cpu).map(|(a, b)| a / b).collect();
    let (in_lanes, alone) = (&mut c.ends.0, &mut c.ends.1);
    let same = in_lanes
        .iter_mut()
        .zip(alone.iter_mut())
        .all(|(a, b)| a.ledger().values().map(f64::to_bits) == b.ledger().values().map(f64::to_bits));
    let (l, p) = (median(lanes.clone()), median(plain.clone()));
    let lane_steps: u64 = in_lanes.iter().map(|m| m.lane_steps()).sum();
    // Every group of two or more mills (chunks of 4) runs in lanes; a mill left alone does not.
    let in_groups: u64 = (0..k).step_by(4).map(|g| (k - g).min(4) as u64).filter(|&n| n >= 2).sum();
    assert_eq!(lane_steps, in_groups * steps, "the groups of 2 to 4 ran in lanes");
    println!(
        "{} K={k}{}, dt {:.3e} s, {steps} steps each, {rounds} rounds: lanes {:.3} M mill-steps/s, one after the other {:.3} M (ratio {:.2}); rounds lanes {:?}, plain {:?}; ledgers equal bit for bit: {same}",
        c.name,
        if effects { " (rolling, drag, charge damping mixed)" } else { "" },
        c.dt,
        l / 1e6,
        p / 1e6,
        l / p,
        lanes.iter().map(|x| (x / 1e4).round() / 1e2).collect::<Vec<_>>(),
        plain.iter().map(|x| (x / 1e4).round() / 1e2).collect::<Vec<_>>(),
    );
    let (lc, pc) = (median(lanes_cpu.clone()), median(plain_cpu.clone()));
    println!(
        "{} CPU time: lanes {:.3} M mill-steps/s, one after the other {:.3} M (ratio {:.2}); median of the rounds' ratios: wall {:.2}, CPU {:.2}",
        c.name,
        lc / 1e6,
        pc / 1e6,
        lc / pc,
        median(round_ratios),
        median(round_ratios_cpu),
    );
}
