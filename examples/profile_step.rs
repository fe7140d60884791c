//! A driver for profilers and quick timings. By default: settles the paper's mill, mills 0.01 s
//! at 400 r/min, then steps `PLANETMILL_PROFILE_STEPS` (default 200 000) steps inside
//! `measure`, so that callgrind can count only those. With `PLANETMILL_PROFILE_BALLS=n`: a
//! large charge instead, as in `benches/`: a lattice of n balls in a bowl filled to 35 %,
//! settled 1 ms and milled 0.25 ms at dt = 1.5e-7 s, then `PLANETMILL_PROFILE_STEPS` steps
//! (default 2e7 / n) on `PLANETMILL_PROFILE_THREADS` threads (default 1), with a neighbour
//! skin of `PLANETMILL_PROFILE_SKIN` metres (default 1e-3). `PLANETMILL_PROFILE_LAW=hertz_mindlin`
//! runs the paper's mill under Hertz–Mindlin instead (at the same dt).
//!
//!     cargo build --release --example profile_step
//!     target/release/examples/profile_step
//!     PLANETMILL_NO_AVX2=1 target/release/examples/profile_step    # the baseline x86-64 copy
//!     valgrind --tool=callgrind --toggle-collect='*measure*' target/release/examples/profile_step

use planetmill::packing::{lattice_pile, scaled_bowl};
use planetmill::{Mill, MillConfig};
use std::hint::black_box;

#[inline(never)]
fn measure(mill: &mut Mill, steps: u64) {
    mill.run_steps(black_box(steps), 0).expect("the mill steps without error");
}

fn setting(name: &str) -> Option<u64> {
    std::env::var(name).ok().map(|s| s.parse().unwrap_or_else(|_| panic!("{name} must be a whole number, got {s:?}")))
}

fn main() {
    if std::env::var("PLANETMILL_NO_AVX2").is_ok() {
        planetmill::allow_avx2(false);
    }
    let balls = setting("PLANETMILL_PROFILE_BALLS");
    let mut mill = match balls {
        None => {
            // dt pinned to the step docs/performance.md's reference figures were taken at (the
            // default was 2.5e-7 s until dt unset came to mean the recommended 2.43e-7 s).
            let law = std::env::var("PLANETMILL_PROFILE_LAW")
                .map_or(Ok(planetmill::config::ContactLawKind::Linear), |s| planetmill::config::ContactLawKind::parse(&s));
            let contact_law = law.expect("PLANETMILL_PROFILE_LAW: linear or hertz_mindlin");
            let cfg = MillConfig { dt: Some(2.5e-7), contact_law, ..MillConfig::default() };
            let mut mill = Mill::new(cfg).expect("default config is valid");
            mill.run(0.01, 0.0).expect("settle and mill 0.01 s");
            mill
        }
        Some(n) => {
            let skin =
                std::env::var("PLANETMILL_PROFILE_SKIN").ok().map_or(1e-3, |s| s.parse().expect("PLANETMILL_PROFILE_SKIN in metres"));
            let base = MillConfig { settle_seconds: 0.001, dt: Some(1.5e-7), neighbor_skin: skin, ..MillConfig::default() };
            let cfg = scaled_bowl(&base, n as usize, 0.35).expect("a valid filling");
            let positions = lattice_pile(&cfg).expect("a lattice that fits");
            let mut mill = Mill::with_positions(cfg, positions).expect("valid config");
            mill.set_threads(0).expect("a pool");
            mill.run(0.00025, 0.0).expect("settle and mill 0.25 ms");
            mill.set_threads(setting("PLANETMILL_PROFILE_THREADS").unwrap_or(1) as usize).expect("a pool");
            mill
        }
    };
    let n = balls.unwrap_or(15);
    let default_steps = if balls.is_some() { (20_000_000 / n).max(10) } else { 200_000 };
    let steps = setting("PLANETMILL_PROFILE_STEPS").unwrap_or(default_steps);
    let start = std::time::Instant::now();
    measure(&mut mill, steps);
    let seconds = start.elapsed().as_secs_f64();
    let touching = mill.state().pair_contacts.iter().filter(|(_, _, h)| h.active).count();
    println!(
        "listed pairs per ball {:.2}, touching pairs per ball {:.2}, rebuilds {}",
        mill.listed_pairs() as f64 / n as f64,
        touching as f64 / n as f64,
        mill.neighbor_rebuilds()
    );
    let l = mill.ledger();
    println!(
        "N={n}: {steps} steps in {seconds:.3} s: {:.4} M steps/s, {:.1} ns/ball-step; wall work {:?} J, friction {:?} J, residual {:.3e} J",
        steps as f64 / seconds / 1e6,
        seconds / (steps * n) as f64 * 1e9,
        l[planetmill::Term::WallWork],
        l[planetmill::Term::Friction],
        l.residual()
    );
}
