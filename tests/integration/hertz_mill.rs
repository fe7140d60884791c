//! The paper's mill under Hertz–Mindlin: the ledger closes at the recommended step, and as the
//! linear law's at the same step; serial and threaded steps agree bit for bit (the lanes agree
//! too: tests/integration/lanes.rs).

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
fn a_hertz_mill_closes_its_ledger_as_the_linear_law_at_the_same_step() {
    // The bound is the linear law's own residual at the same dt and speed (2.5e-7 s, stable for
    // both): the Hertz contacts are softer than PFC's k_n = 1.4e9 N/m (k_n ~ 2e8 N/m at the
    // mill's overlaps), so what the discrete step leaves over is no larger under Hertz. Without
    // Term::ShearStiffness the Hertz residual is 5.4e-4 (200 r/min) and 6.9e-4 (400 r/min) of
    // the wall work at this dt, above the linear law's 9.9e-5 and 1.6e-4, and about as large at
    // dt / 2 (it is a missing term, not the step's error); booked, 8.5e-7 and 1.2e-6.
    for speed in [200.0, 400.0] {
        let share = |law: ContactLawKind| {
            let mut mill = Mill::new(MillConfig { contact_law: law, dt: Some(2.5e-7), ..hertz_mill(speed) }).unwrap();
            mill.run(0.1, 0.0).unwrap();
            let l = mill.ledger().clone();
            (l.residual().abs() / l[Term::WallWork], l[Term::ShearStiffness] / l[Term::WallWork])
        };
        let ((hertz, booked), (linear, none)) = (share(ContactLawKind::HertzMindlin), share(ContactLawKind::Linear));
        eprintln!(
            "{speed} r/min, dt 2.5e-7 s: residual hertz {hertz:.2e}, linear {linear:.2e}; shear stiffness {booked:.2e} of the wall work"
        );
        assert!(hertz < linear, "{speed} r/min: Hertz residual {hertz:.2e} of the wall work, the linear law's {linear:.2e}");
        // The term alone would break the bound (what it books is what the balance missed
        // before: 4-6 times the linear law's residual), and the linear law books none.
        assert!(booked > 2.0 * linear && none == 0.0, "booked {booked:.2e} of the wall work; linear {linear:.2e}, its term {none:e}");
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
    // The changing k_t was booked (in the same order on both paths: the ledgers are equal).
    assert!(serial.1[Term::ShearStiffness] != 0.0);
    assert_eq!(serial, threaded);
}
