//! LIGGGHTS' contact-law variants (docs/peer.md): the Coulomb cap on the total normal force and
//! the shear history projected rather than rotated. Closed forms for what each one changes.

use planetmill::DashpotMode;
use planetmill::config::{CoulombNormal, ShearHistory};
use planetmill::contact::LinearContactLaw;
use planetmill::math::Vec3;

const M: f64 = 0.0111;

fn law(beta: f64, mode: DashpotMode, coulomb: CoulombNormal, shear: ShearHistory) -> LinearContactLaw {
    LinearContactLaw::new(2.8e9, 2.8e9, 2.8e9, 2.8e9, 0.3, beta, beta, M, mode).with_variants(coulomb, shear)
}

/// A block (no rotation) hitting a plane at normal speed `v0` while sliding along it at
/// `u0` (fast enough that one step's shear increment k_s u0 dt exceeds the cap, so it slides
/// from the first step to the last), integrated with the leapfrog through the contact law until it leaves. Returns the
/// normal and the tangential impulse the plane gave it [N s].
fn oblique_impact(l: &LinearContactLaw, v0: f64, u0: f64) -> (f64, f64) {
    let dt = 1e-8;
    let normal = Vec3::new(0.0, 0.0, -1.0); // from the block towards the plane below
    let (mut z, mut vel, mut shear) = (0.0f64, Vec3::new(u0, 0.0, -v0), Vec3::zeros());
    let start = vel;
    for _ in 0..1_000_000 {
        z += vel.z * dt;
        let overlap = -z;
        if overlap <= 0.0 && vel.z > 0.0 {
            break;
        }
        let out = l.apply(&mut shear, overlap.max(0.0), &normal, &vel, dt);
        assert!(out.sliding, "the block must slide throughout");
        vel += out.force / M * dt;
    }
    assert!(z > 0.0, "the block did not leave the plane");
    ((vel.z - start.z) * M, (start.x - vel.x) * M)
}

#[test]
fn spring_cap_gives_mu_times_the_normal_impulse_when_tension_is_allowed() {
    // Mode 2 (tension allowed; no shear dashpot while sliding): the normal dashpot's impulse
    // c (overlap_end - overlap_start) vanishes over a whole contact, so the spring's impulse is the
    // whole normal impulse and the slip impulse is mu times it.
    let l = law(0.3, DashpotMode::NoShearWhileSliding, CoulombNormal::Spring, ShearHistory::Rotate);
    let (jn, jt) = oblique_impact(&l, 0.2, 20.0);
    assert!((jt - 0.3 * jn).abs() < 2e-3 * jt, "J_t {jt} vs mu J_n {}", 0.3 * jn);
}

#[test]
fn total_cap_gives_mu_times_the_normal_impulse_when_tension_is_cut() {
    // Mode 3 keeps the total normal force >= 0: |F_n,total| = F_n,total at every step, so the slip
    // impulse is mu times the normal impulse step by step, to rounding.
    let l = law(0.3, DashpotMode::NoTensionNoShearWhileSliding, CoulombNormal::Total, ShearHistory::Rotate);
    let (jn, jt) = oblique_impact(&l, 0.2, 20.0);
    assert!((jt - 0.3 * jn).abs() < 1e-9 * jt, "J_t {jt} vs mu J_n {}", 0.3 * jn);
    // The spring cap in the same mode: the clip takes away part of the dashpot's negative
    // (restitution) impulse, so the dashpot's net impulse is positive and the spring's impulse,
    // hence the slip impulse, falls short of mu J_n.
    let spring = law(0.3, DashpotMode::NoTensionNoShearWhileSliding, CoulombNormal::Spring, ShearHistory::Rotate);
    let (jn_s, jt_s) = oblique_impact(&spring, 0.2, 20.0);
    assert!(jt_s < 0.3 * jn_s * 0.99, "J_t {jt_s} vs mu J_n {}", 0.3 * jn_s);
}

#[test]
fn total_cap_counts_the_tensile_end_of_a_damped_contact() {
    // Mode 2 (tension allowed, as LIGGGHTS' limitForce off): the cap on |total| adds mu times
    // twice the tensile impulse at the end of the contact to mu J_n.
    let total = law(0.6, DashpotMode::NoShearWhileSliding, CoulombNormal::Total, ShearHistory::Rotate);
    let (jn, jt) = oblique_impact(&total, 0.2, 40.0);
    assert!(jt > 0.3 * jn * 1.01, "J_t {jt} vs mu J_n {}", 0.3 * jn);
}

#[test]
fn one_step_by_hand() {
    // Overlap 1 um closing at 0.5 m/s, sliding fast: the cap is mu k delta (spring) or
    // mu |k delta + c v_n| (total).
    let n = Vec3::new(0.0, 0.0, 1.0);
    let v = Vec3::new(100.0, 0.0, 0.5);
    for (v_n, coulomb) in [(0.5, CoulombNormal::Spring), (0.5, CoulombNormal::Total), (-3.0, CoulombNormal::Total)] {
        let l = law(0.3, DashpotMode::NoShearWhileSliding, coulomb, ShearHistory::Rotate);
        let mut s = Vec3::zeros();
        let out = l.apply(&mut s, 1e-6, &n, &Vec3::new(v.x, 0.0, v_n), 1e-7);
        let cn = 2.0 * 0.3 * (M * 1.4e9f64).sqrt();
        let expected = match coulomb {
            CoulombNormal::Spring => 0.3 * 1.4e9 * 1e-6,
            CoulombNormal::Total => 0.3 * (1.4e9 * 1e-6 + cn * v_n).abs(),
        };
        assert!(out.sliding);
        assert!((s.norm() - expected).abs() < 1e-12 * expected, "{coulomb:?} v_n {v_n}: {} vs {expected}", s.norm());
        assert!((out.normal_total - (1.4e9 * 1e-6 + cn * v_n)).abs() < 1e-9);
    }
}

#[test]
fn projected_history_shrinks_as_cos_to_the_n_while_rotated_keeps_its_size() {
    // A stuck contact (no tangential motion) whose normal turns by theta / N in each of N steps:
    // projecting onto each new tangent plane multiplies the shear force by cos(theta / N) each
    // time; rotating keeps it.
    let (f0, theta, steps) = (100.0, 0.3f64, 50);
    for (mode, expected) in [(ShearHistory::Project, f0 * (theta / steps as f64).cos().powi(steps)), (ShearHistory::Rotate, f0)] {
        let l = law(0.0, DashpotMode::Full, CoulombNormal::Spring, mode);
        let mut s = Vec3::new(f0, 0.0, 0.0);
        for k in 1..=steps {
            let a = theta * k as f64 / steps as f64; // the normal turns in the x-z plane
            let n = Vec3::new(-a.sin(), 0.0, a.cos());
            let out = l.apply(&mut s, 1e-3, &n, &Vec3::zeros(), 1e-7);
            assert!(!out.sliding && s.dot(&n).abs() < 1e-9 * f0);
        }
        assert!((s.norm() - expected).abs() < 1e-9 * f0, "{mode:?}: {} vs {expected}", s.norm());
    }
}
