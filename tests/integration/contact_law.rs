//! Property tests of the contact law over random contacts: the Coulomb cap and the pair
//! symmetry hold for every input, not only for the cases the physics tests pick.

use planetmill::DashpotMode;
use planetmill::contact::LinearContactLaw;
use planetmill::math::Vec3;
use proptest::prelude::*;

fn vector(scale: f64) -> impl Strategy<Value = Vec3> {
    (-scale..scale, -scale..scale, -scale..scale).prop_map(|(x, y, z)| Vec3::new(x, y, z))
}

fn unit_normal() -> impl Strategy<Value = Vec3> {
    vector(1.0).prop_filter("a direction", |v| v.norm() > 1e-3).prop_map(|v| v.normalize())
}

fn mode() -> impl Strategy<Value = DashpotMode> {
    (0i64..4).prop_map(|k| DashpotMode::from_code(k).expect("0..=3"))
}

prop_compose! {
    fn law()(kn in 1e5..1e10f64, ks_share in 0.1..2.0f64, mu in 0.0..1.5f64, beta_n in 0.0..1.5f64,
             beta_s in 0.0..1.5f64, mass in 1e-4..1.0f64, mode in mode()) -> LinearContactLaw {
        // Per-entity stiffnesses 2k give the contact stiffness k (in series).
        LinearContactLaw::new(2.0 * kn, 2.0 * kn, 2.0 * ks_share * kn, 2.0 * ks_share * kn, mu, beta_n, beta_s, mass, mode)
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// The shear spring never exceeds mu times the normal spring force (PFC caps the spring
    /// part), whatever the stored shear, the overlap, the normal and the relative velocity; a
    /// sliding contact sits on the cap and dissipates >= 0.
    #[test]
    fn shear_spring_stays_within_the_coulomb_cap(
        law in law(), overlap in 0.0..1e-3f64, n in unit_normal(), v_rel in vector(10.0),
        stored in vector(1e3), dt in 1e-9..1e-6f64,
    ) {
        let mut shear = stored;
        let out = law.apply(&mut shear, overlap, &n, &v_rel, dt);
        let cap = law.mu * law.normal.kn * overlap;
        prop_assert!(shear.norm() <= cap * (1.0 + 1e-12) + 1e-300, "|F_s| {} > mu F_n {}", shear.norm(), cap);
        prop_assert!(shear.dot(&n).abs() <= 1e-9 * (shear.norm() + 1e-300) + 1e-300, "the shear spring must lie in the tangent plane");
        prop_assert!(out.friction >= 0.0);
        if out.sliding {
            prop_assert!((shear.norm() - cap).abs() <= 1e-9 * cap + 1e-300);
        }
        prop_assert_eq!(out.normal_spring, law.normal.kn * overlap);
    }

    /// Seen from B (normal, relative velocity and shear history reversed) the contact gives the
    /// exact opposite force and shear, and the same dissipation: the pair forces are equal and
    /// opposite bit for bit, so the charge's momentum changes only by the walls and gravity.
    #[test]
    fn pair_forces_are_equal_and_opposite(
        law in law(), overlap in 0.0..1e-3f64, n in unit_normal(), v_rel in vector(10.0),
        stored in vector(1e3), dt in 1e-9..1e-6f64,
    ) {
        let (mut on_a, mut on_b) = (stored, -stored);
        let a = law.apply(&mut on_a, overlap, &n, &v_rel, dt);
        let b = law.apply(&mut on_b, overlap, &(-n), &(-v_rel), dt);
        prop_assert_eq!(a.force, -b.force);
        prop_assert_eq!(on_a, -on_b);
        prop_assert_eq!((a.friction, a.strain_energy, a.sliding), (b.friction, b.strain_energy, b.sliding));
    }
}
