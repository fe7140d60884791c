//! The paper's mill under Hertz–Mindlin: the ledger closes at the recommended step, serial and
//! threaded steps agree bit for bit (the lanes agree too: tests/integration/lanes.rs).

use planetmill::config::ContactLawKind;
use planetmill::{Mill, MillConfig, Term};

fn hertz_mill(speed_rpm: f64) -> MillConfig {
    MillConfig { contact_law: ContactLawKind::HertzMindlin, speed_rpm, settle_seconds: 0.1, ..MillConfig::default() }
}

#[test]
fn a_hertz_mill_closes_its_ledger_at_the_recommended_step() {
    for speed in [200.0, 400.0] {
        let mut mill = Mill::new(hertz_mill(speed)).unwrap();
        mill.set_keep_impact_log(true);
        mill.run(0.1, 0.0).unwrap();
        let l = mill.ledger().clone();
        let share = l.residual().abs() / l[Term::WallWork];
        let fastest = mill.impacts().log.iter().map(|e| e.approach_speed).fold(0.0, f64::max);
        eprintln!(
            "hertz {speed} r/min: dt {:.3e} s, wall work {:.4} J, friction {:.4} J, viscous {:.4} J, residual {share:.2e}, fastest impact {fastest:.2} m/s",
            mill.config().dt(),
            l[Term::WallWork],
            l[Term::Friction],
            l[Term::ViscousNormal] + l[Term::ViscousShear],
        );
        assert!(l[Term::WallWork] > 0.5, "wall work {}", l[Term::WallWork]);
        assert!(l[Term::ViscousNormal] > 0.0 && l[Term::Friction] > 0.0);
        assert!(share < 0.005, "{speed} r/min: residual {share:.2e} of the wall work");
        // The step is sized for impacts up to hertz_impact_speed: the mill's stay below it.
        assert!(fastest < mill.config().hertz_impact_speed, "fastest impact {fastest} m/s");
    }
}

#[test]
fn serial_and_threaded_hertz_steps_are_bit_identical() {
    // 300 balls: above the size at which the pool shares the phases.
    let base = planetmill::packing::scaled_bowl(&MillConfig { settle_seconds: 0.002, ..hertz_mill(400.0) }, 300, 0.3).unwrap();
    let run = |threads: usize| {
        let positions = planetmill::packing::lattice_pile(&base).unwrap();
        let mut mill = Mill::with_positions(base.clone(), positions).unwrap();
        mill.set_threads(threads).unwrap();
        mill.run(0.002, 0.0).unwrap();
        (mill.state(), mill.ledger().clone())
    };
    let (serial, threaded) = (run(1), run(2));
    assert!(serial.1[Term::WallWork] > 0.0);
    assert_eq!(serial, threaded);
}
