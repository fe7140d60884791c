//! Tangential springs and the history they keep: the stored shear force is carried onto the
//! current tangent plane (rotated, or only projected), incremented by -k_t v_t dt, and capped at
//! mu times the normal force (Coulomb), the slip doing work against the cap. PFC's k_t is a
//! constant k_s; Mindlin's no-slip stiffness is k_t = 8 G* sqrt(R* delta).
//!
//! Where k_t follows the overlap, two springs differ ([`TangentialSpring`]): the incremental
//! one keeps its stored force as k_t moves (F_t += -k_t(delta) d xi), the total one
//! ([`restiffened_shear`]) loads the accumulated displacement xi at the current stiffness,
//! F_t = -k_t(delta) xi (LIGGGHTS' `tangential history`). Both keep the same history, the
//! force F and the compliance 1/k_t it was left at, from which xi = -F / k_t.

use super::{Lane, splat};
use crate::config::{ShearHistory, TangentialSpring};
use crate::lanes::LANES;
use nalgebra::Vector3;
use simba::simd::{SimdBool, SimdValue};

/// A tangential spring: its stiffness at an overlap.
pub trait ShearSpring<T: Lane>: Copy {
    /// Whether k_t is the same at every overlap. A spring whose k_t follows the overlap changes
    /// the stored energy |F_s|^2 / 2 k_t of a held shear force without work: the step carries
    /// each contact's compliance 1/k_t from step to step ([`crate::impacts::ContactHistory`])
    /// and books the change ([`crate::energy::Term::ShearStiffness`]). A constant spring
    /// carries and books nothing (the code for it is compiled out).
    const CONSTANT: bool;
    /// Tangential stiffness k_t at `overlap` [N/m].
    fn stiffness(&self, overlap: T) -> T;
}

/// A tangential spring of one mill (f64) that also runs in lanes ([`crate::lanes`]): four
/// mills' springs of this kind, lane l mill l, gather into one spring over the lane type.
pub trait ShearLanes: ShearSpring<f64> {
    /// The spring with one value of each parameter per lane.
    type Lanes<W: Lane>: ShearSpring<W>;
    /// The springs of four mills (lane l mill l) as one spring over lanes.
    fn gather<W: Lane + From<[f64; LANES]>>(springs: [Self; LANES]) -> Self::Lanes<W>;
}

/// PFC's constant shear stiffness k_s (SPEC §4).
#[derive(Clone, Copy, Debug)]
pub struct ConstantShear<T = f64> {
    /// Contact shear stiffness k_s [N/m] (the two entities' in series).
    pub ks: T,
}

impl<T: Lane> ShearSpring<T> for ConstantShear<T> {
    const CONSTANT: bool = true;
    #[inline(always)]
    fn stiffness(&self, _overlap: T) -> T {
        self.ks
    }
}

impl ShearLanes for ConstantShear {
    type Lanes<W: Lane> = ConstantShear<W>;
    fn gather<W: Lane + From<[f64; LANES]>>(springs: [Self; LANES]) -> ConstantShear<W> {
        ConstantShear { ks: W::from(springs.map(|s| s.ks)) }
    }
}

/// Mindlin's no-slip tangential stiffness, k_t = 8 G* sqrt(R* delta) (as LIGGGHTS'
/// `tangential history` with the Hertz model, and EDEM's Hertz–Mindlin).
#[derive(Clone, Copy, Debug)]
pub struct MindlinShear<T = f64> {
    /// 8 G* sqrt(R*) [N/m^(3/2)], with G* the effective shear modulus.
    pub factor: T,
}

impl MindlinShear {
    /// The spring of effective shear modulus `g_eff` [Pa] and effective radius `r_eff` [m].
    pub fn new(g_eff: f64, r_eff: f64) -> Self {
        Self { factor: 8.0 * g_eff * r_eff.sqrt() }
    }
}

/// Overlap below which Mindlin's stiffness is taken at this value [m]: a touching pair whose
/// overlap rounds to 0 (its distance a last bit below 2 r) would have k_t = 0, and the slip
/// increment (capped - F) / k_t of its stored force would not be finite. Far below any physical
/// overlap (1e-15 m), so it changes nothing else.
pub const MINDLIN_MIN_OVERLAP: f64 = 1e-15;

impl<T: Lane> ShearSpring<T> for MindlinShear<T> {
    const CONSTANT: bool = false;
    #[inline(always)]
    fn stiffness(&self, overlap: T) -> T {
        self.factor * overlap.simd_max(splat::<T>(MINDLIN_MIN_OVERLAP)).simd_sqrt()
    }
}

impl ShearLanes for MindlinShear {
    type Lanes<W: Lane> = MindlinShear<W>;
    fn gather<W: Lane + From<[f64; LANES]>>(springs: [Self; LANES]) -> MindlinShear<W> {
        MindlinShear { factor: W::from(springs.map(|s| s.factor)) }
    }
}

/// The stored shear force `shear` carried onto the tangent plane of `n`: projected, and with
/// [`ShearHistory::Rotate`] rescaled to its old magnitude (over lanes, a select done only when
/// some lane turned).
#[inline(always)]
pub fn carried_shear<T: Lane>(shear: &Vector3<T>, n: &Vector3<T>, history: ShearHistory) -> Vector3<T> {
    let zero = T::zero();
    let old_magnitude2 = shear.norm_squared();
    let mut fs_old = *shear - n * shear.dot(n);
    let projected2 = fs_old.norm_squared();
    if history == ShearHistory::Rotate {
        let turned = projected2.simd_gt(zero) & projected2.simd_ne(old_magnitude2);
        if turned.any() {
            fs_old = (fs_old * (old_magnitude2 / projected2).simd_sqrt()).select(turned, fs_old);
        }
    }
    fs_old
}

/// The carried shear force `fs_c`, stored at compliance `c_old` = 1/k_old, moved to this step's
/// stiffness k_new = 1/`c_new` before the increment -k_new v_t dt: the force to increment and
/// the stored shear energy the change of k_t released ([`crate::energy::Term::ShearStiffness`]).
///
/// - [`TangentialSpring::Incremental`]: the force is kept; its energy |F_c|^2 / 2 k goes from
///   |F_c|^2 c_old / 2 to |F_c|^2 c_new / 2, releasing |F_c|^2 / 2 (c_old - c_new) (positive
///   while k_t rises).
/// - [`TangentialSpring::Total`]: the displacement xi = -F_c c_old is kept and loaded at k_new,
///   F = F_c k_new / k_old = F_c c_old / c_new. Its energy k |xi|^2 / 2 changes with k at the
///   step's mean displacement: released (k_old - k_new) xi . (xi + v_t dt) / 2 (negative while
///   k_t rises: the normal motion loads the shear spring). Taking xi . (xi + v_t dt), the old
///   and the new displacement's product, rather than |xi|^2 matches the ledger's work
///   integral, which weighs a step's displacement with the mean of the old and the new force
///   (mid-step velocities, [`crate::energy`]): with |xi|^2 the balance keeps
///   (k_new - k_old) xi . v_t dt / 2 per step, a first-order error in dt. A contact stored at
///   no compliance (c_old = 0: it has carried no force) is kept as the incremental one.
#[inline(always)]
pub fn restiffened_shear<T: Lane>(
    fs_c: Vector3<T>,
    c_old: T,
    c_new: T,
    v_t: &Vector3<T>,
    dt: T,
    form: TangentialSpring,
) -> (Vector3<T>, T) {
    let half = splat::<T>(0.5);
    let incremental = half * fs_c.norm_squared() * (c_old - c_new);
    match form {
        TangentialSpring::Incremental => (fs_c, incremental),
        TangentialSpring::Total => {
            let stored = c_old.simd_gt(T::zero());
            let ratio = (c_old / c_new).select(stored, T::one());
            // (k_old - k_new) |xi|^2 / 2 = -ratio |F_c|^2 (c_old - c_new) / 2, and
            // (k_old - k_new) xi . v_t dt / 2 = (ratio - 1) F_c . v_t dt / 2 (xi = -F_c c_old).
            let released = half * (ratio - T::one()) * fs_c.dot(v_t) * dt - ratio * incremental;
            (fs_c * ratio, released.select(stored, incremental))
        }
    }
}

/// The shear spring after one step.
#[derive(Clone, Copy, Debug)]
pub struct ShearStep<T: Lane> {
    /// The new shear spring force on A [N].
    pub force: Vector3<T>,
    /// Whether it sits on the Coulomb cap.
    pub sliding: T::SimdBool,
    /// Work done by slip against the cap this step [J] (PFC's definition, SPEC §7).
    pub friction: T,
}

/// One step of the shear spring from the carried force `fs_old`: incremented by -k_t v_t dt and
/// capped at `limit` = mu F_n. The slip increment is the tangential displacement v_t dt minus the
/// elastic one, (capped - fs_old) / k_t; the slip works against the mean of the old and new force.
#[inline(always)]
pub fn shear_step<T: Lane>(fs_old: Vector3<T>, v_t: &Vector3<T>, kt: T, limit: T, dt: T) -> ShearStep<T> {
    let zero = T::zero();
    let mut fs = fs_old - v_t * (kt * dt);
    let fs2 = fs.norm_squared();
    let sliding = fs2.simd_gt(limit * limit);
    let mut friction = zero;
    if sliding.any() {
        let scale = (limit / fs2.simd_sqrt()).select(fs2.simd_gt(zero), zero);
        let capped = fs * scale;
        let slip = v_t * dt + (capped - fs_old) / kt;
        let slip_work = (splat::<T>(-0.5) * (fs_old + capped).dot(&slip)).max_exact(zero);
        fs = capped.select(sliding, fs);
        friction = slip_work.select(sliding, zero);
    }
    ShearStep { force: fs, sliding, friction }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Vec3;

    #[test]
    fn mindlin_stiffness_is_8_g_sqrt_r_delta() {
        let s = MindlinShear::new(1.5e10, 0.005);
        let d = 3e-5;
        assert!((s.stiffness(d) - 8.0 * 1.5e10 * (0.005f64 * d).sqrt()).abs() < 1e-6 * s.stiffness(d));
    }

    #[test]
    fn a_contact_whose_overlap_rounds_to_zero_stays_finite() {
        // A touching pair at overlap 0 with a stored shear force: no force, a finite slip work.
        let law = crate::contact::HertzMindlinLaw::of_parts(
            crate::contact::HertzSpring::new(3.6e10, 0.005),
            crate::contact::StiffnessDashpots::new(0.16, 0.13, 0.0055),
            MindlinShear::new(1.5e10, 0.005),
            0.3,
            crate::config::DashpotMode::Full,
        );
        let mut shear = Vec3::new(1e-3, 0.0, 0.0);
        let out = law.apply(&mut shear, 0.0, &Vec3::new(0.0, 0.0, 1.0), &Vec3::new(0.5, 0.0, -0.2), 7.8e-7);
        assert_eq!(shear, Vec3::zeros());
        assert!(out.friction.is_finite() && out.strain_energy == 0.0 && out.force.iter().all(|c| c.is_finite()));
    }

    #[test]
    fn a_projected_history_shrinks_a_rotated_one_keeps_its_magnitude() {
        let shear = Vec3::new(100.0, 0.0, 0.0);
        let tilted = Vec3::new(0.1, 0.0, 1.0).normalize();
        let rotated = carried_shear(&shear, &tilted, ShearHistory::Rotate);
        let projected = carried_shear(&shear, &tilted, ShearHistory::Project);
        assert!((rotated.norm() - 100.0).abs() < 1e-9);
        // |projection| = 100 cos(angle between x and the plane) = 100 / sqrt(1.01).
        assert!((projected.norm() - 100.0 / 1.01f64.sqrt()).abs() < 1e-9);
    }
}
