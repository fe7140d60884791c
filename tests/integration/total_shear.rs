//! LIGGGHTS' total-displacement shear spring, `tangential_spring = "total"` (issue 22, "Peer";
//! docs/model.md §4b): F_t = -k_t(delta) xi with xi the accumulated tangential displacement,
//! against the default incremental F_t += -k_t(delta) d xi. Here: a held contact against the
//! closed forms (F_t = k_t(delta) xi below slip, then sqrt(delta) scaling at a fixed xi under
//! "total" and a kept force under "incremental"), slip at mu F_n under both, the ledger of an
//! oblique impact, the linear law (where the two are one spring), saved states, and the serial,
//! threaded and lanes paths bit for bit.

use super::shear_stiffness::oblique_impact;
use planetmill::batch::run_batch;
use planetmill::config::{ContactLawKind, DashpotMode, TangentialSpring, Value};
use planetmill::contact::{ContactForces, ContactLaw, HertzMindlinLaw, HertzSpring, MindlinShear, StiffnessChange, StiffnessDashpots};
use planetmill::math::Vec3;
use planetmill::{Mill, MillConfig, Term, allow_lanes};

const E: f64 = 70e9;
const NU: f64 = 0.3;
const R: f64 = 0.005;

/// Y* of two like materials (1 / Y* = 2 (1 - nu^2) / E), written out here.
fn y_eff() -> f64 {
    E / (2.0 * (1.0 - NU * NU))
}

/// G* of two like materials (1 / G* = 2 (2 - nu) / G, G = E / (2 (1 + nu))), written out here.
fn g_eff() -> f64 {
    E / (4.0 * (2.0 - NU) * (1.0 + NU))
}

/// Mindlin's k_t = 8 G* sqrt(R* delta).
fn k_t(delta: f64) -> f64 {
    8.0 * g_eff() * (R * delta).sqrt()
}

/// Hertz's normal force 4/3 Y* sqrt(R*) delta^(3/2).
fn f_n(delta: f64) -> f64 {
    4.0 / 3.0 * y_eff() * R.sqrt() * delta.powf(1.5)
}

/// Hertz–Mindlin between like balls (R* = 5 mm), no dashpots, friction `mu`, spring `form`.
fn law(form: TangentialSpring, mu: f64) -> HertzMindlinLaw {
    ContactLaw::of_parts(
        HertzSpring::new(y_eff(), R),
        StiffnessDashpots::new(0.0, 0.0, 0.0055),
        MindlinShear::new(g_eff(), R),
        mu,
        DashpotMode::Full,
    )
    .with_tangential_spring(form)
}

/// One contact's history (the stored force and its compliance) under a law, the normal along z,
/// the overlap set by hand (no normal motion), sheared along x at `v` [m/s] for a step of `DT`.
struct Held {
    law: HertzMindlinLaw,
    shear: Vec3,
    change: StiffnessChange,
    booked: f64,
    friction: f64,
}

const DT: f64 = 1e-7;

impl Held {
    fn new(form: TangentialSpring, mu: f64) -> Self {
        Self { law: law(form, mu), shear: Vec3::zeros(), change: StiffnessChange::default(), booked: 0.0, friction: 0.0 }
    }

    fn step(&mut self, delta: f64, v: f64) -> ContactForces {
        let n = Vec3::new(0.0, 0.0, 1.0);
        let out = self.law.apply_tracked(&mut self.shear, &mut self.change, delta, &n, &Vec3::new(v, 0.0, 0.0), DT);
        self.booked += self.change.energy;
        self.friction += out.friction;
        out
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// An overlap path from `from` to `to` in `steps` equal steps (the first point excluded).
fn path(from: f64, to: f64, steps: usize) -> impl Iterator<Item = f64> {
    (1..=steps).map(move |k| from + (to - from) * k as f64 / steps as f64)
}

#[test]
fn a_held_displacement_loads_at_k_t_and_follows_sqrt_delta_only_under_total() {
    // Sheared at a fixed overlap of 20 um by xi = 1000 steps of 1e-8 m = 1 um, below slip
    // (F_t / F_n = 6 G*/Y* xi / delta = 0.05 at 20 um, 0.25 at 5 um against mu = 0.9): both
    // springs hold F_t = -k_t(20 um) xi (1000 equal increments: round-off only). Then, at a
    // fixed displacement (v_t = 0), the overlap goes 20 -> 5 -> 45 -> 20 um: the total spring's
    // force is k_t(delta) xi = F_0 sqrt(delta / 20 um), back to F_0 at the end; the incremental
    // one keeps F_0 bit for bit. The stored energy moves with no work, and the ledger term
    // books its change with the sign flipped: under "total" k_t xi^2 / 2, so over 20 -> 45 um
    // xi^2 / 2 (k_t(20) - k_t(45)) (negative: the normal motion loads the shear spring); under
    // "incremental" F_0^2 / 2 k_t, F_0^2 / 2 (1/k_t(20) - 1/k_t(45)) (positive).
    let (d0, xi, steps) = (20e-6, 1e-6, 1000);
    let v = xi / (steps as f64 * DT);
    for form in [TangentialSpring::Total, TangentialSpring::Incremental] {
        let mut c = Held::new(form, 0.9);
        for _ in 0..steps {
            assert!(!c.step(d0, v).sliding);
        }
        let f0 = c.shear;
        assert!(rel(f0.x, -k_t(d0) * xi) < 1e-12 && f0.y == 0.0 && f0.z == 0.0, "{form:?}: {f0:?}, want {}", -k_t(d0) * xi);
        assert!(c.friction == 0.0);
        let start = c.booked;
        let check = |c: &mut Held, delta: f64| {
            let out = c.step(delta, 0.0);
            assert!(!out.sliding, "{form:?} at {delta:e} m");
            match form {
                TangentialSpring::Total => {
                    assert!(
                        rel(c.shear.x, f0.x * (delta / d0).sqrt()) < 1e-12,
                        "{form:?} at {delta:e}: {} vs {}",
                        c.shear.x,
                        f0.x * (delta / d0).sqrt()
                    );
                    assert!(rel(c.shear.x, -k_t(delta) * xi) < 1e-12);
                }
                TangentialSpring::Incremental => assert_eq!(c.shear, f0, "the held force is kept"),
            }
            // The stored energy is |F|^2 / 2 k_t under both.
            let normal = f_n(delta) * delta * 0.4;
            assert!(rel(out.strain_energy - normal, 0.5 * c.shear.x * c.shear.x / k_t(delta)) < 1e-9);
        };
        for delta in path(d0, 5e-6, 50).chain(path(5e-6, 45e-6, 100)) {
            check(&mut c, delta);
        }
        let booked = c.booked - start;
        let expected = match form {
            TangentialSpring::Total => 0.5 * xi * xi * (k_t(d0) - k_t(45e-6)),
            TangentialSpring::Incremental => 0.5 * f0.x * f0.x * (1.0 / k_t(d0) - 1.0 / k_t(45e-6)),
        };
        eprintln!("{form:?}: booked {booked:.6e} J over 20 -> 5 -> 45 um, closed form {expected:.6e} J");
        assert!(rel(booked, expected) < 1e-9, "{form:?}: booked {booked:e} J, closed form {expected:e} J");
        assert_eq!(booked < 0.0, form == TangentialSpring::Total);
        for delta in path(45e-6, d0, 50) {
            check(&mut c, delta);
        }
        // Back at 20 um: the total spring's force is F_0 again, and the term has given back
        // what it booked (the stored energy is a function of the state).
        assert!(rel(c.shear.x, f0.x) < 1e-12);
        assert!((c.booked - start).abs() < 1e-9 * expected.abs(), "{form:?}: {:e} J left", c.booked - start);
        assert!(c.friction == 0.0);
    }
}

#[test]
fn a_sliding_contact_sits_on_mu_f_n_under_both_springs() {
    // mu = 0.3 at 20 um: slip once xi > mu F_n / k_t = 4.9 um; 200 steps of 1e-7 m shear it
    // past that. Then at a fixed displacement: unloading to 10 um, the cap mu F_n falls as
    // delta^(3/2), faster than either spring's force, so both slide on the cap; the total
    // spring's slip in a step releases what the cap cuts off its rescaled force,
    // (|F_c|^2 - (mu F_n)^2) / 2 k_t, F_c = mu F_n(delta_old) sqrt(delta / delta_old). Reloading
    // to 30 um the cap rises faster than both: the total spring sticks at
    // mu F_n(10 um) sqrt(delta / 10 um), the incremental one keeps mu F_n(10 um).
    let (d0, mu) = (20e-6, 0.3);
    for form in [TangentialSpring::Total, TangentialSpring::Incremental] {
        let mut c = Held::new(form, mu);
        let mut slid = 0;
        for _ in 0..200 {
            if c.step(d0, 1.0).sliding {
                slid += 1;
            }
        }
        assert!(slid > 100, "{form:?}: {slid} steps on the cap");
        assert!(rel(c.shear.norm(), mu * f_n(d0)) < 1e-12, "{form:?}: |F_t| {} vs mu F_n {}", c.shear.norm(), mu * f_n(d0));
        assert!(c.shear.x < 0.0 && c.friction > 0.0);
        let mut previous = d0;
        for delta in path(d0, 10e-6, 20) {
            let before = c.shear.norm();
            let friction = c.friction;
            let out = c.step(delta, 0.0);
            assert!(out.sliding, "{form:?} at {delta:e}");
            assert!(rel(c.shear.norm(), mu * f_n(delta)) < 1e-12);
            let slip = c.friction - friction;
            let carried = match form {
                TangentialSpring::Total => before * (delta / previous).sqrt(),
                TangentialSpring::Incremental => before,
            };
            let want = 0.5 * (carried * carried - (mu * f_n(delta)).powi(2)) / k_t(delta);
            assert!(rel(slip, want) < 1e-9, "{form:?} at {delta:e}: slip work {slip:e} J, want {want:e} J");
            previous = delta;
        }
        let f1 = c.shear.norm();
        for delta in path(10e-6, 30e-6, 40) {
            assert!(!c.step(delta, 0.0).sliding, "{form:?} at {delta:e}");
            let want = match form {
                TangentialSpring::Total => mu * f_n(10e-6) * (delta / 10e-6).sqrt(),
                TangentialSpring::Incremental => f1,
            };
            assert!(rel(c.shear.norm(), want) < 1e-12, "{form:?} at {delta:e}: {} vs {want}", c.shear.norm());
        }
    }
}

#[test]
fn an_oblique_impact_closes_its_ledger_under_the_total_spring() {
    // As tests/integration/shear_stiffness.rs for the incremental spring: from stuck (Psi1 0.5)
    // through stick-slip (2) to gross sliding (6), elastic and e = 0.8. The term is
    // |xi|^2 / 2 (k_old - k_new) here; the bounds are the incremental spring's: |residual| <
    // 1e-7 of the impact's kinetic energy at 4000 steps, and a fall of at least 2.5 times from
    // 1000 to 4000 steps where the term matters (first order in dt; a missing term would not
    // fall). The two springs give different rebounds where the contact sticks for a while.
    for (psi1, e) in [(0.5, 1.0), (2.0, 1.0), (2.0, 0.8), (6.0, 1.0)] {
        let mut residual = [0.0; 2];
        for (k, steps) in [1000.0, 4000.0].into_iter().enumerate() {
            let mut mill = oblique_impact(psi1, e, steps, TangentialSpring::Total);
            let l = mill.ledger();
            let (kinetic, booked) = (l.kinetic_start, l[Term::ShearStiffness]);
            residual[k] = l.residual();
            eprintln!(
                "total, Psi1 {psi1} e {e}, {steps} steps: residual {:.3e} J ({:.2e} of E_k), {:.3e} J without the term; shear stiffness {booked:.3e} J, friction {:.3e} J",
                l.residual(),
                l.residual() / kinetic,
                l.residual() + booked,
                l[Term::Friction]
            );
            assert_eq!(l.strain, 0.0, "the contact has ended");
            assert!(booked != 0.0);
            if steps == 4000.0 {
                assert!(l.residual().abs() < 1e-7 * kinetic, "Psi1 {psi1} e {e}: residual {:.3e} J of E_k {kinetic:.3e} J", l.residual());
                assert!((l.residual() + booked).abs() > 100.0 * l.residual().abs(), "the term is what closes the ledger");
            }
        }
        assert!(residual[1].abs() < residual[0].abs() / 2.5, "Psi1 {psi1} e {e}: residual {residual:?} J at 1000 and 4000 steps");
        if psi1 < 6.0 {
            let spin = |form| oblique_impact(psi1, e, 1000.0, form).state().spins[0].y;
            let (total, incremental) = (spin(TangentialSpring::Total), spin(TangentialSpring::Incremental));
            assert!(rel(total, incremental) > 1e-3, "Psi1 {psi1}: rebound spin {total} (total) vs {incremental} (incremental)");
        }
    }
}

/// The paper's mill at a short settle and a step of its own, with `form` and `law`.
fn short_mill(law: ContactLawKind, form: TangentialSpring) -> MillConfig {
    MillConfig { contact_law: law, tangential_spring: form, settle_seconds: 0.02, ..MillConfig::default() }
}

fn run(cfg: &MillConfig, seconds: f64) -> Mill {
    let mut mill = Mill::new(cfg.clone()).expect("valid");
    mill.run(seconds, 1e-3).expect("stable");
    mill
}

fn same_bits(a: &mut Mill, b: &mut Mill) -> bool {
    a.state() == b.state()
        && a.ledger().values().map(f64::to_bits) == b.ledger().values().map(f64::to_bits)
        && a.series().columns.iter().flatten().map(|v| v.to_bits()).eq(b.series().columns.iter().flatten().map(|v| v.to_bits()))
}

#[test]
fn under_the_linear_law_the_total_spring_is_the_incremental_one_bit_for_bit() {
    // Constant k_t: F_t = -k_s xi and F_t += -k_s d xi are one spring. The setting is accepted
    // and changes nothing (the linear law's step carries no compliance to rescale by).
    let (mut total, mut incremental) = (
        run(&short_mill(ContactLawKind::Linear, TangentialSpring::Total), 0.01),
        run(&short_mill(ContactLawKind::Linear, TangentialSpring::Incremental), 0.01),
    );
    let state = total.state();
    assert!(state.wall_contacts.iter().any(|h| h.active && h.shear != Vec3::zeros()), "a held shear force");
    assert!(same_bits(&mut total, &mut incremental));
    assert_eq!(total.ledger()[Term::ShearStiffness].to_bits(), 0);
    // Under Hertz–Mindlin the same two settings are two runs.
    let (mut total, mut incremental) = (
        run(&short_mill(ContactLawKind::HertzMindlin, TangentialSpring::Total), 0.01),
        run(&short_mill(ContactLawKind::HertzMindlin, TangentialSpring::Incremental), 0.01),
    );
    assert!(!same_bits(&mut total, &mut incremental));
    let l = total.ledger();
    assert!(l.residual().abs() < 0.01 * l[Term::WallWork].abs(), "{l:?}");
}

#[test]
fn the_setting_is_named_and_a_wrong_value_is_refused_naming_the_field() {
    let mut cfg = MillConfig::default();
    assert_eq!(cfg.tangential_spring, TangentialSpring::Incremental);
    cfg.set("tangential_spring", &Value::Text("total".into())).unwrap();
    assert_eq!(cfg.tangential_spring, TangentialSpring::Total);
    for bad in [Value::Text("totale".into()), Value::Float(1.0)] {
        let err = cfg.set("tangential_spring", &bad).unwrap_err().to_string();
        assert!(err.contains("tangential_spring") && err.contains("'incremental'") && err.contains("'total'"), "{err}");
    }
    assert_eq!(TangentialSpring::parse("incremental").unwrap().name(), "incremental");
}

#[test]
fn a_saved_state_means_the_same_under_either_spring() {
    // The history is the force F and the compliance 1/k_t it was left at under both springs
    // (the total one's displacement is xi = -F / k_t): a state saved by a "total" run continues
    // bit for bit in a new "total" mill, and is a valid state of an "incremental" mill, which
    // restores the same histories and continues with its own spring.
    let cfg = short_mill(ContactLawKind::HertzMindlin, TangentialSpring::Total);
    let mut straight = run(&cfg, 0.005);
    let state = straight.state();
    let mut resumed = Mill::new(cfg.clone()).unwrap();
    resumed.restore(state.clone()).unwrap();
    let mut other = Mill::new(MillConfig { tangential_spring: TangentialSpring::Incremental, ..cfg.clone() }).unwrap();
    other.restore(state.clone()).unwrap();
    assert_eq!(other.state(), state);
    straight.run(0.005, 0.0).unwrap();
    resumed.run(0.005, 0.0).unwrap();
    other.run(0.005, 0.0).unwrap();
    assert_eq!(straight.state(), resumed.state());
    assert_eq!(straight.ledger().values().map(f64::to_bits), resumed.ledger().values().map(f64::to_bits));
    assert_ne!(straight.state(), other.state());
}

#[test]
fn serial_threaded_and_lanes_total_springs_are_bit_identical() {
    // Threads: 300 balls, above the size at which the pool shares the phases.
    let hertz = MillConfig {
        contact_law: ContactLawKind::HertzMindlin,
        tangential_spring: TangentialSpring::Total,
        settle_seconds: 0.002,
        ..MillConfig::default()
    };
    let base = planetmill::packing::scaled_bowl(&hertz, 300, 0.3).unwrap();
    let on = |threads: usize| {
        let positions = planetmill::packing::lattice_pile(&base).unwrap();
        let mut mill = Mill::with_positions(base.clone(), positions).unwrap();
        mill.set_threads(threads).unwrap();
        mill.run(0.002, 0.0).unwrap();
        (mill.state(), mill.ledger().clone())
    };
    let (serial, threaded) = (on(1), on(2));
    assert!(serial.1[Term::ShearStiffness] != 0.0);
    assert_eq!(serial, threaded);

    // Lanes: four Hertz mills, two of each spring, interleaved in one batch: each runs in the
    // lanes of a group of its own spring and equals its single run.
    allow_lanes(true);
    let dt = short_mill(ContactLawKind::HertzMindlin, TangentialSpring::Total).dt();
    let configs: Vec<MillConfig> = (0..4)
        .map(|k| MillConfig {
            speed_rpm: 300.0 + 100.0 * k as f64,
            seed: 31 + k as u64,
            settle_seconds: 0.01,
            dt: Some(dt),
            ..short_mill(ContactLawKind::HertzMindlin, if k % 2 == 0 { TangentialSpring::Total } else { TangentialSpring::Incremental })
        })
        .collect();
    let (seconds, interval) = (0.01, 1e-3);
    for (k, (cfg, out)) in configs.iter().zip(run_batch(&configs, seconds, interval, 1)).enumerate() {
        let mut out = out.expect("stable");
        assert_eq!(out.lane_steps(), ((cfg.settle_seconds + seconds) / dt).round() as u64, "run {k} in lanes");
        let mut single = Mill::new(cfg.clone()).unwrap();
        single.run(seconds, interval).unwrap();
        assert!(same_bits(&mut out, &mut single), "run {k}");
        assert_eq!(format!("{:?}", out.impacts()), format!("{:?}", single.impacts()), "run {k}");
    }
}
