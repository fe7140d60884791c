//! Rolling resistance, constant directional torque (LIGGGHTS `rolling_friction cdt`, SPEC §8):
//! M_r = -mu_r R* F_n omega_rel / |omega_rel| on A, with R* the effective rolling radius.

use super::Lane;
use nalgebra::Vector3;
use simba::simd::{SimdBool, SimdValue};

/// The rolling torque on A of a contact with spring normal force `fn_spring` [N], relative spin
/// `omega_rel` [rad/s] (A's minus B's), rolling friction `mu_r` and effective radius `r_eff` [m].
///
/// The torque is capped at I* |omega_rel| / dt (I* the reduced moment of inertia) so that it
/// stops the relative rotation instead of reversing it within one step, the usual cure for
/// the model's chatter at rest. Zero where the spin or mu_r is zero (lane by lane).
///
/// Forced inline: the lanes' AVX2 copy then keeps it in AVX registers (left out of line, it is
/// compiled without AVX and each of its lane operations becomes a call).
#[inline(always)]
pub fn rolling_torque<T: Lane>(mu_r: T, r_eff: T, fn_spring: T, omega_rel: &Vector3<T>, inertia_red: T, dt: T) -> Vector3<T> {
    let zero = T::zero();
    let w = omega_rel.norm();
    let acts = w.simd_ne(zero) & mu_r.simd_ne(zero);
    if !acts.any() {
        return Vector3::zeros();
    }
    let magnitude = (mu_r * r_eff * fn_spring).simd_min(inertia_red * w / dt);
    (omega_rel * (-magnitude / w)).select(acts, Vector3::zeros())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Vec3;

    #[test]
    fn rolling_torque_opposes_relative_spin_and_is_capped() {
        let w = Vec3::new(0.0, 3.0, 4.0);
        let m = rolling_torque(0.01, 0.005, 100.0, &w, 1.0, 1e-7);
        assert!((m + w / 5.0 * 0.01 * 0.005 * 100.0).norm() < 1e-15);
        let capped = rolling_torque(0.01, 0.005, 100.0, &w, 1e-12, 1e-7);
        assert!((capped.norm() - 1e-12 * 5.0 / 1e-7).abs() < 1e-15);
        assert_eq!(rolling_torque(0.01, 0.005, 100.0, &Vec3::zeros(), 1.0, 1e-7), Vec3::zeros());
    }
}
