//! The PFC linear contact model with slip and viscous dashpots (SPEC §4-5), and the optional
//! constant-directional-torque rolling resistance (SPEC §8).
//!
//! Convention: a contact joins entity A (always a ball) and entity B (a ball or a wall). `n` is
//! the unit normal from A towards B, `v_rel` the velocity of A relative to B at the contact
//! point, so the approach speed is `v_rel . n` (> 0 while closing). Forces are those on A.

use crate::config::{CoulombNormal, DashpotMode, ShearHistory, dashpot_coefficient, series_stiffness};
use crate::math::Vec3;
use nalgebra::Vector3;
use simba::simd::{SimdBool, SimdRealField, SimdValue, WideF64x4};

/// The number type a contact, a ball update or a ledger is computed in: `f64` for one mill, or
/// [`crate::lanes::Lanes`] (4 mills in the lanes of one SIMD register, lane k mill k). The code is
/// written once over it; each lane does the IEEE operations of `f64` in the same order (no fused
/// multiply-add, sums in the same order, branches taken as selects), so a lane's bits are those
/// of its own single run.
pub trait Lane: SimdRealField<Element = f64> + Copy {
    /// [`f64::max`] lane by lane (SIMD max instructions differ from it in the sign of a zero).
    fn max_exact(self, other: Self) -> Self;
}

impl Lane for f64 {
    #[inline(always)]
    fn max_exact(self, other: Self) -> Self {
        self.max(other)
    }
}

impl Lane for WideF64x4 {
    #[inline(always)]
    fn max_exact(self, other: Self) -> Self {
        let (a, b) = (self.into_arr(), other.into_arr());
        WideF64x4::from([a[0].max(b[0]), a[1].max(b[1]), a[2].max(b[2]), a[3].max(b[3])])
    }
}

/// The constant `x` in every lane.
#[inline(always)]
pub fn splat<T: Lane>(x: f64) -> T {
    T::splat(x)
}

/// Contact law of one kind of contact (ball-ball or ball-wall), with the entity properties
/// already combined; `T` = f64 for one mill, or one value per lane (mill) of a batch.
#[derive(Clone, Copy, Debug)]
pub struct LinearContactLaw<T = f64> {
    /// Contact normal stiffness k_n = kA kB / (kA + kB) [N/m].
    pub kn: T,
    /// Contact shear stiffness k_s [N/m].
    pub ks: T,
    /// Normal dashpot coefficient c_n = 2 V_dn sqrt(m_c k_n) [N s/m].
    pub cn: T,
    /// Shear dashpot coefficient c_s = 2 V_ds sqrt(m_c k_s) [N s/m].
    pub cs: T,
    /// Friction coefficient (the smaller of the two entities').
    pub mu: T,
    /// PFC dashpot mode.
    pub mode: DashpotMode,
    /// Which normal force caps the shear force (default: the spring part, as PFC).
    pub coulomb_normal: CoulombNormal,
    /// How the stored shear force follows a turning normal (default: rotated, magnitude kept).
    pub shear_history: ShearHistory,
}

impl LinearContactLaw {
    /// Combine per-entity values: stiffness in series, dashpots on the reduced mass `m_c`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        kn_a: f64,
        kn_b: f64,
        ks_a: f64,
        ks_b: f64,
        mu: f64,
        beta_n: f64,
        beta_s: f64,
        reduced_mass: f64,
        mode: DashpotMode,
    ) -> Self {
        let kn = series_stiffness(kn_a, kn_b);
        let ks = series_stiffness(ks_a, ks_b);
        Self {
            kn,
            ks,
            cn: dashpot_coefficient(beta_n, reduced_mass, kn),
            cs: dashpot_coefficient(beta_s, reduced_mass, ks),
            mu,
            mode,
            coulomb_normal: CoulombNormal::Spring,
            shear_history: ShearHistory::Rotate,
        }
    }

    /// The same law with LIGGGHTS' variants where asked for (docs/peer.md).
    pub fn with_variants(self, coulomb_normal: CoulombNormal, shear_history: ShearHistory) -> Self {
        Self { coulomb_normal, shear_history, ..self }
    }
}

/// What one contact did in one step (`T` = f64, or one value per lane).
#[derive(Clone, Copy, Debug)]
pub struct ContactForces<T: Lane = f64> {
    /// Total force on A: -(F_n spring + F_n dashpot) n + F_s spring + F_s dashpot [N].
    pub force: Vector3<T>,
    /// Normal dashpot force on A [N].
    pub dashpot_normal: Vector3<T>,
    /// Shear dashpot force on A [N].
    pub dashpot_shear: Vector3<T>,
    /// Normal spring force k_n * overlap, compressive positive [N].
    pub normal_spring: T,
    /// Total normal force (spring + dashpot), compressive positive [N].
    pub normal_total: T,
    /// Whether the shear spring sits on the Coulomb limit.
    pub sliding: T::SimdBool,
    /// Strain energy stored after the step, F_n^2 / 2 k_n + |F_s|^2 / 2 k_s [J].
    pub strain_energy: T,
    /// Energy dissipated by slip in this step [J] (PFC's definition, SPEC §7).
    pub friction: T,
}

impl Default for ContactForces {
    fn default() -> Self {
        Self {
            force: Vec3::zeros(),
            dashpot_normal: Vec3::zeros(),
            dashpot_shear: Vec3::zeros(),
            normal_spring: 0.0,
            normal_total: 0.0,
            sliding: false,
            strain_energy: 0.0,
            friction: 0.0,
        }
    }
}

impl<T: Lane> LinearContactLaw<T> {
    /// Advance one contact by one step.
    ///
    /// `shear` is the contact's shear spring force on A (its history); it is first rotated onto
    /// the current tangent plane (keeping its magnitude; with [`ShearHistory::Project`] only
    /// projected, as LIGGGHTS), then incremented by -k_s v_t dt and capped at mu F_n (spring
    /// part of the normal force, as PFC does; with [`CoulombNormal::Total`] mu |spring +
    /// dashpot|, as LIGGGHTS).
    ///
    /// Over lanes, every branch is a select, and a branch's work is done only when some lane
    /// takes it (for f64 these are the plain branches).
    #[inline(always)]
    pub fn apply(&self, shear: &mut Vector3<T>, overlap: T, n: &Vector3<T>, v_rel: &Vector3<T>, dt: T) -> ContactForces<T> {
        let zero = T::zero();
        let v_n = v_rel.dot(n);
        let v_t = v_rel - n * v_n;

        // Rotate the stored shear force onto the new tangent plane, preserving its magnitude.
        let old_magnitude2 = shear.norm_squared();
        let mut fs_old = *shear - n * shear.dot(n);
        let projected2 = fs_old.norm_squared();
        if self.shear_history == ShearHistory::Rotate {
            let turned = projected2.simd_gt(zero) & projected2.simd_ne(old_magnitude2);
            if turned.any() {
                fs_old = (fs_old * (old_magnitude2 / projected2).simd_sqrt()).select(turned, fs_old);
            }
        }

        let fn_spring = self.kn * overlap;
        let mut fn_dashpot = self.cn * v_n;
        if self.mode.limits_tension() {
            let tension = (fn_spring + fn_dashpot).simd_lt(zero);
            fn_dashpot = (-fn_spring).select(tension, fn_dashpot);
        }
        let normal_total = fn_spring + fn_dashpot;
        let mut fs = fs_old - v_t * (self.ks * dt);
        let limit = self.mu
            * match self.coulomb_normal {
                CoulombNormal::Spring => fn_spring,
                CoulombNormal::Total => normal_total.simd_abs(),
            };
        let fs2 = fs.norm_squared();
        let sliding = fs2.simd_gt(limit * limit);
        let mut friction = zero;
        if sliding.any() {
            let scale = (limit / fs2.simd_sqrt()).select(fs2.simd_gt(zero), zero);
            let capped = fs * scale;
            // Slip increment = total shear displacement increment minus the elastic one.
            let slip = v_t * dt + (capped - fs_old) / self.ks;
            let slip_work = (splat::<T>(-0.5) * (fs_old + capped).dot(&slip)).max_exact(zero);
            fs = capped.select(sliding, fs);
            friction = slip_work.select(sliding, zero);
        }
        *shear = fs;

        let dashpot = v_t * (-self.cs);
        let fs_dashpot =
            if self.mode.drops_shear_while_sliding() && sliding.any() { Vector3::zeros().select(sliding, dashpot) } else { dashpot };
        let dashpot_normal = n * (-fn_dashpot);
        let half = splat::<T>(0.5);
        ContactForces {
            force: n * (-normal_total) + fs + fs_dashpot,
            dashpot_normal,
            dashpot_shear: fs_dashpot,
            normal_spring: fn_spring,
            normal_total,
            sliding,
            strain_energy: half * fn_spring * fn_spring / self.kn + half * fs.norm_squared() / self.ks,
            friction,
        }
    }
}

/// Rolling resistance, constant directional torque (LIGGGHTS `rolling_friction cdt`):
/// M_r = -mu_r R* F_n omega_rel / |omega_rel| on A, with R* the effective rolling radius.
///
/// The torque is capped at I* |omega_rel| / dt (I* the reduced moment of inertia) so that it
/// stops the relative rotation instead of reversing it within one step, the usual cure for
/// the model's chatter at rest.
#[inline]
pub fn rolling_torque(mu_r: f64, r_eff: f64, fn_spring: f64, omega_rel: &Vec3, inertia_red: f64, dt: f64) -> Vec3 {
    let w = omega_rel.norm();
    if w == 0.0 || mu_r == 0.0 {
        return Vec3::zeros();
    }
    let magnitude = (mu_r * r_eff * fn_spring).min(inertia_red * w / dt);
    omega_rel * (-magnitude / w)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn law(beta: f64, mode: DashpotMode) -> LinearContactLaw {
        LinearContactLaw::new(2.8e9, 2.8e9, 2.8e9, 2.8e9, 0.3, beta, beta, 0.0111 / 2.0, mode)
    }

    #[test]
    fn combined_stiffness_and_dashpot() {
        let l = law(0.5, DashpotMode::Full);
        assert_eq!(l.kn, 1.4e9);
        assert!((l.cn - 2.0 * 0.5 * (0.00555f64 * 1.4e9).sqrt()).abs() < 1e-9);
    }

    #[test]
    fn normal_force_is_spring_plus_dashpot_and_symmetric() {
        let l = law(0.3, DashpotMode::Full);
        let n = Vec3::new(0.0, 0.0, 1.0);
        let v = Vec3::new(0.0, 0.0, 1.0); // closing at 1 m/s
        let mut s = Vec3::zeros();
        let out = l.apply(&mut s, 1e-6, &n, &v, 1e-7);
        assert!((out.normal_total - (1.4e9 * 1e-6 + l.cn * 1.0)).abs() < 1e-6);
        assert!((out.force.z + out.normal_total).abs() < 1e-9);
        // The same contact seen from B (normal and relative velocity reversed) gives -F.
        let mut s_b = Vec3::zeros();
        let out_b = l.apply(&mut s_b, 1e-6, &(-n), &(-v), 1e-7);
        assert!((out.force + out_b.force).norm() < 1e-9);
    }

    #[test]
    fn tension_limited_in_modes_1_and_3() {
        let n = Vec3::new(1.0, 0.0, 0.0);
        let v = Vec3::new(-5.0, 0.0, 0.0); // separating fast
        for (mode, tensile) in [
            (DashpotMode::Full, true),
            (DashpotMode::NoTension, false),
            (DashpotMode::NoShearWhileSliding, true),
            (DashpotMode::NoTensionNoShearWhileSliding, false),
        ] {
            let mut s = Vec3::zeros();
            let out = law(0.9, mode).apply(&mut s, 1e-8, &n, &v, 1e-7);
            assert_eq!(out.normal_total < 0.0, tensile, "{mode:?}");
            if !tensile {
                assert_eq!(out.normal_total, 0.0);
            }
        }
    }

    #[test]
    fn coulomb_limit_and_stick_slip_transition() {
        let l = law(0.0, DashpotMode::Full);
        let n = Vec3::new(0.0, 0.0, 1.0);
        let overlap = 1e-6;
        let limit = 0.3 * 1.4e9 * overlap;
        let dt = 1e-7;
        // Tangential speed whose one-step increment is just below / above the limit.
        let v_stick = limit / (l.ks * dt) * 0.999;
        let v_slip = limit / (l.ks * dt) * 1.5;
        let mut s = Vec3::zeros();
        let out = l.apply(&mut s, overlap, &n, &Vec3::new(v_stick, 0.0, 0.0), dt);
        assert!(!out.sliding && out.friction == 0.0);
        assert!((s.x + v_stick * l.ks * dt).abs() < 1e-9);
        let mut s = Vec3::zeros();
        let out = l.apply(&mut s, overlap, &n, &Vec3::new(v_slip, 0.0, 0.0), dt);
        assert!(out.sliding);
        assert!((s.norm() - limit).abs() < 1e-9 * limit);
        // Slip = v dt - limit / ks; dissipation = mean force (limit / 2) * slip.
        let expected = 0.5 * limit * (v_slip * dt - limit / l.ks);
        assert!((out.friction - expected).abs() < 1e-9 * expected);
    }

    #[test]
    fn shear_history_rotates_onto_new_tangent_plane() {
        let l = law(0.0, DashpotMode::Full);
        let mut s = Vec3::new(100.0, 0.0, 0.0);
        let tilted = Vec3::new(0.1, 0.0, 1.0).normalize();
        let out = l.apply(&mut s, 1e-6, &tilted, &Vec3::zeros(), 1e-7);
        assert!(s.dot(&tilted).abs() < 1e-9);
        assert!((s.norm() - 100.0).abs() < 1e-9);
        assert!(!out.sliding);
    }

    #[test]
    fn rolling_torque_opposes_relative_spin_and_is_capped() {
        let w = Vec3::new(0.0, 3.0, 4.0);
        let m = rolling_torque(0.01, 0.005, 100.0, &w, 1.0, 1e-7);
        assert!((m + w / 5.0 * 0.01 * 0.005 * 100.0).norm() < 1e-15);
        let capped = rolling_torque(0.01, 0.005, 100.0, &w, 1e-12, 1e-7);
        assert!((capped.norm() - 1e-12 * 5.0 / 1e-7).abs() < 1e-15);
    }
}
