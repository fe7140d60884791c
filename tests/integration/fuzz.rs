//! Property tests: random settings and random states reach the kernel's entry points; only
//! the documented errors come out, never a panic.

use planetmill::math::Vec3;
use planetmill::{Error, Mill, MillConfig};
use proptest::prelude::*;

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(-f64::INFINITY), Just(0.0), -1e3..1e3f64, -1.0..1.0f64, 1e-12..1e-3f64,]
}

prop_compose! {
    fn random_config()(
        ball_radius in any_f64(), ball_density in any_f64(), ball_kn in any_f64(),
        viscous_normal in any_f64(), viscous_shear in any_f64(), local_damping in any_f64(),
        ball_friction in any_f64(), dt in any_f64(), speed_rpm in any_f64(), bowl_radius in any_f64(),
        n_balls in 0usize..60, rolling in any_f64(), drag in any_f64(), charge in any_f64(),
    ) -> MillConfig {
        MillConfig {
            ball_radius, ball_density, ball_kn, viscous_normal, viscous_shear, local_damping, ball_friction,
            dt: Some(dt), speed_rpm, bowl_radius, n_balls, rolling_friction: rolling, air_drag_cd: drag,
            charge_damping: charge, settle_seconds: 0.0, ..MillConfig::default()
        }
    }
}

proptest! {
    // A fixed seed keeps CI deterministic; the cases still cover the whole range of each strategy.
    #![proptest_config(ProptestConfig { cases: 200, rng_seed: proptest::test_runner::RngSeed::Fixed(20261214), ..ProptestConfig::default() })]

    #[test]
    fn random_configs_are_accepted_or_refused_by_name(cfg in random_config()) {
        match Mill::new(cfg) {
            Ok(mut mill) => {
                // A valid config must also step; a blow-up is reported, not panicked.
                match mill.run_steps(50, 10) {
                    Ok(()) | Err(Error::Unstable { .. }) => {}
                    Err(e) => prop_assert!(false, "unexpected error {e}"),
                }
            }
            Err(Error::Config { field, .. }) => prop_assert!(!field.is_empty()),
            Err(e) => prop_assert!(false, "unexpected error {e}"),
        }
    }

    #[test]
    fn random_states_are_restored_or_refused(
        coords in proptest::collection::vec(any_f64(), 0..60),
        pairs in proptest::collection::vec((0u32..20, 0u32..20), 0..6),
        step in any::<i64>(),
    ) {
        let cfg = MillConfig { n_balls: 5, settle_seconds: 0.0, ..MillConfig::default() };
        let mut mill = Mill::new(cfg).unwrap();
        let before = mill.state();
        let mut s = before.clone();
        let vecs: Vec<Vec3> = coords.chunks_exact(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect();
        s.positions = vecs.iter().take(5).copied().collect();
        s.velocities = vecs.iter().skip(5).take(5).copied().collect();
        s.pair_contacts = pairs.iter().map(|&(i, j)| (i, j, Default::default())).collect();
        s.step_index = step;
        match mill.restore(s) {
            Ok(()) => {
                match mill.run_steps(5, 0) {
                    Ok(()) | Err(Error::Unstable { .. }) => {}
                    Err(e) => prop_assert!(false, "unexpected error {e}"),
                }
            }
            Err(Error::State(_)) => prop_assert_eq!(mill.state(), before),
            Err(e) => prop_assert!(false, "unexpected error {e}"),
        }
    }
}
