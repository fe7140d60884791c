//! The two phases every run pays, timed apart: the settle (a dense pile, 15-20 contacts a
//! step) and steady milling (past the start-up, after 0.1 s at 400 r/min). `profile_step`
//! times early milling, when the balls are spread out and contacts are fewest; this is what a
//! run costs. `PLANETMILL_ISSUE_SETTINGS=1`: issue 15's command (L_d 0, V_d 0.3, dashpot mode 3).
//!
//!     cargo build --release --example profile_phases
//!     target/release/examples/profile_phases

use planetmill::{DashpotMode, Mill, MillConfig, Term};
use std::time::Instant;

fn main() {
    let mut cfg = MillConfig { dt: Some(2.5e-7), ..MillConfig::default() };
    if std::env::var("PLANETMILL_ISSUE_SETTINGS").is_ok() {
        cfg.local_damping = 0.0;
        cfg.viscous_normal = 0.3;
        cfg.viscous_shear = 0.3;
        cfg.dashpot_mode = DashpotMode::from_code(3).expect("a PFC dashpot mode");
    }
    let settle_steps = (cfg.settle_seconds / 2.5e-7).round();
    let mut mill = Mill::new(cfg).expect("a valid config");
    let start = Instant::now();
    mill.settle().expect("the settle runs");
    let settle = start.elapsed().as_secs_f64();
    mill.run_steps(400_000, 0).expect("the start-up runs");
    let steps = 2_000_000;
    let start = Instant::now();
    mill.run_steps(steps, 0).expect("milling runs");
    let milling = start.elapsed().as_secs_f64();
    println!(
        "settle {:.3} M steps/s, steady milling {:.3} M steps/s; wall work {:?} J",
        settle_steps / settle / 1e6,
        steps as f64 / milling / 1e6,
        mill.ledger()[Term::WallWork]
    );
}
