//! Central-difference (leapfrog) update of one ball, with PFC local damping (SPEC §5, §6).
//!
//! Velocities live at half steps: v_{n+1/2} = v_{n-1/2} + (F_n + F_l) / m dt, then
//! x_{n+1} = x_n + v_{n+1/2} dt. Rotation is integrated the same way with the moment of a
//! solid sphere (isotropic inertia, so no gyroscopic term).

use crate::contact::Lane;
use crate::math::Vec3;

/// PFC local damping force for the unbalanced force `f` of a body moving with velocity `v`:
/// component-wise -alpha |f_i| sign(v_i), with sign(0) = 0.
///
/// NOTE: this is PFC's definition, applied to lab-frame components and to the whole unbalanced
/// force, gravity included. It is not frame-invariant: the same motion seen in another frame
/// would be damped differently. It is kept exact because the paper's calibration depends on it.
#[inline]
pub fn local_damping(f: &Vec3, v: &Vec3, alpha: f64) -> Vec3 {
    Vec3::new(local_damping_component(f.x, v.x, alpha), local_damping_component(f.y, v.y, alpha), local_damping_component(f.z, v.z, alpha))
}

/// One component of [`local_damping`]: -alpha |f| sign(v), sign(0) = 0 (f64, or one mill per
/// lane).
#[inline(always)]
pub fn local_damping_component<T: Lane>(f: T, v: T, alpha: T) -> T {
    // Without branches: * 1 and * -1 are exact, so selecting between m, -m and m * 0 (which
    // keeps the sign of the zero) gives the product's bits.
    let zero = T::zero();
    let m = -alpha * f.simd_abs();
    let up = m.select(v.simd_gt(zero), m * zero);
    (-m).select(v.simd_lt(zero), up)
}

/// Advance a velocity by one step under `force` (local damping already included) and return the
/// new half-step velocity.
#[inline]
pub fn kick(v: &Vec3, force: &Vec3, inv_mass: f64, dt: f64) -> Vec3 {
    v + force * (inv_mass * dt)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_damping_opposes_velocity_component_wise() {
        let f = Vec3::new(2.0, -3.0, 4.0);
        let v = Vec3::new(-1.0, -1.0, 0.0);
        let d = local_damping(&f, &v, 0.4);
        assert!((d - Vec3::new(0.8, 1.2, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn free_fall_matches_closed_form() {
        // Leapfrog is exact for constant acceleration: z(t) = z0 - g t^2 / 2 with the half-step
        // start v_{-1/2} = g dt / 2.
        let g = 9.81;
        let dt = 1e-3;
        let mut v = Vec3::new(0.0, 0.0, 0.5 * g * dt);
        let mut z = 1.0;
        for _ in 0..1000 {
            v = kick(&v, &Vec3::new(0.0, 0.0, -g), 1.0, dt);
            z += v.z * dt;
        }
        assert!((z - (1.0 - 0.5 * g * 1.0)).abs() < 1e-12);
    }
}
