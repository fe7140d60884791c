//! Contact laws, composed of sub-models (as LAMMPS' granular sub-models, LIGGGHTS'
//! `ContactModel<Style>` or Yade's Ip2 / Law2 split): a [`normal`] spring, [`damping`] dashpots,
//! a [`tangential`] spring with its history and Coulomb cap, [`rolling`] resistance, and the
//! [`material`] step that turns per-entity materials into the parameters of each kind of
//! contact once per run. Every part is generic over [`Lane`] (one mill, or four in lanes).
//!
//! The laws are compositions of the parts ([`ContactLaw`]): PFC's linear law (SPEC §4-5, the
//! paper's) is [`LinearContactLaw`], Hertz–Mindlin is [`HertzMindlinLaw`]. A mill picks its law
//! once per run ([`ContactLaws`], generated from the list of laws below), and the step is compiled
//! once for each.
//!
//! Convention: a contact joins entity A (always a ball) and entity B (a ball or a wall). `n` is
//! the unit normal from A towards B, `v_rel` the velocity of A relative to B at the contact
//! point, so the approach speed is `v_rel . n` (> 0 while closing). Forces are those on A.

pub mod damping;
pub mod material;
pub mod normal;
#[macro_use]
mod registry;
pub mod rolling;
pub mod tangential;

pub use damping::{Damping, DampingLanes, FixedDashpots, HertzDamping, StiffnessDashpots};
pub use material::{PairLaws, dashpot_coefficient, series_stiffness};
pub use normal::{HertzSpring, LinearSpring, NormalLanes, NormalSpring};
pub use rolling::rolling_torque;
pub use tangential::{ConstantShear, MindlinShear, ShearLanes, ShearSpring};

use crate::config::{CoulombNormal, DashpotMode, MillConfig, ShearHistory, TangentialSpring};
use crate::math::Vec3;
use nalgebra::Vector3;
use simba::simd::{SimdBool, SimdRealField, SimdValue};

// The laws a mill may run, one entry a law (`contact_laws!`, src/contact/registry.rs): its
// `ContactLawKind` variant with its doc, its `contact_law` name, then its law type, the builder
// of its three laws, its stability limit and its accuracy bound, either as paths from here or,
// after `in <module>`, as names in its own file `src/contact/<module>.rs` (which the entry
// declares: a new law is that file and its entry; docs/model.md, "Adding a contact law"). The
// `$` first is for `with_laws!`'s own arguments.
contact_laws! { $;
    /// PFC's linear spring-dashpot law with slip (the paper's; the default).
    Linear = "linear": LinearContactLaw, material::linear_laws, MillConfig::linear_critical_dt, MillConfig::linear_accurate_dt;
    /// Hertz–Mindlin from the entities' materials (EDEM's default, LIGGGHTS' `model hertz tangential history`).
    HertzMindlin = "hertz_mindlin": HertzMindlinLaw, material::hertz_mindlin_laws, MillConfig::hertz_critical_dt, MillConfig::hertz_accurate_dt;
}
pub(crate) use with_laws;

impl ContactLaws {
    /// The laws of the run if they are of type `L` (for code generic over the law that holds
    /// several mills' laws, as the lanes do), else `None`.
    pub fn as_law<L: Copy + 'static>(&self) -> Option<PairLaws<L>> {
        with_laws!(*self, laws => (&laws as &dyn std::any::Any).downcast_ref::<PairLaws<L>>().copied())
    }
}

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

impl Lane for crate::f64x4::F64x4 {
    #[inline(always)]
    fn max_exact(self, other: Self) -> Self {
        // The type's own max is f64::max lane by lane already.
        simba::simd::SimdPartialOrd::simd_max(self, other)
    }
}

#[cfg(target_arch = "x86_64")]
impl Lane for crate::f64x4::avx::F64x4Avx {
    #[inline(always)]
    fn max_exact(self, other: Self) -> Self {
        // f64::max lane by lane already.
        simba::simd::SimdPartialOrd::simd_max(self, other)
    }
}

/// The constant `x` in every lane.
#[inline(always)]
pub fn splat<T: Lane>(x: f64) -> T {
    T::splat(x)
}

/// A contact law of one kind of contact (ball-ball, ball-wall, ball-lid), with the entities'
/// properties already combined: a normal spring `N`, dashpots `D` and a tangential spring `S`,
/// the friction cap and PFC's dashpot mode; `T` = f64 for one mill, or one value per lane.
#[derive(Clone, Copy, Debug)]
pub struct ContactLaw<N, D, S, T = f64> {
    /// The normal spring.
    pub normal: N,
    /// The dashpots.
    pub damping: D,
    /// The tangential spring.
    pub tangential: S,
    /// Friction coefficient of the pair.
    pub mu: T,
    /// PFC dashpot mode.
    pub mode: DashpotMode,
    /// Which normal force caps the shear force (default: the spring part, as PFC).
    pub coulomb_normal: CoulombNormal,
    /// How the stored shear force follows a turning normal (default: rotated, magnitude kept).
    pub shear_history: ShearHistory,
    /// How the shear force follows a k_t that moves with the overlap (default: incremental, the
    /// force kept; a constant k_t ignores it: the two forms are one spring then).
    pub tangential_spring: TangentialSpring,
}

/// PFC's linear law (SPEC §4-5, the paper's): constant k_n and k_s, critical-ratio dashpots.
pub type LinearContactLaw<T = f64> = ContactLaw<LinearSpring<T>, FixedDashpots<T>, ConstantShear<T>, T>;
/// Hertz–Mindlin: k_n = 4/3 Y* sqrt(R* delta), k_t = 8 G* sqrt(R* delta), dashpots that follow
/// the stiffness and give the requested restitution.
pub type HertzMindlinLaw<T = f64> = ContactLaw<HertzSpring<T>, StiffnessDashpots<T>, MindlinShear<T>, T>;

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
        let damping =
            FixedDashpots { cn: dashpot_coefficient(beta_n, reduced_mass, kn), cs: dashpot_coefficient(beta_s, reduced_mass, ks) };
        ContactLaw::of_parts(LinearSpring { kn }, damping, ConstantShear { ks }, mu, mode)
    }
}

impl<N, D, S> ContactLaw<N, D, S> {
    /// The law of these parts, friction `mu` and dashpot mode, with PFC's variants.
    pub fn of_parts(normal: N, damping: D, tangential: S, mu: f64, mode: DashpotMode) -> Self {
        Self {
            normal,
            damping,
            tangential,
            mu,
            mode,
            coulomb_normal: CoulombNormal::Spring,
            shear_history: ShearHistory::Rotate,
            tangential_spring: TangentialSpring::Incremental,
        }
    }

    /// The same law with LIGGGHTS' variants where asked for (docs/peer.md).
    pub fn with_variants(self, coulomb_normal: CoulombNormal, shear_history: ShearHistory) -> Self {
        Self { coulomb_normal, shear_history, ..self }
    }

    /// The same law with shear spring `form` ([`TangentialSpring`]; docs/model.md §4b).
    pub fn with_tangential_spring(self, form: TangentialSpring) -> Self {
        Self { tangential_spring: form, ..self }
    }
}

/// What the step needs of a contact law of one mill: the law over f64 ([`LawIn`]`<f64>`, which
/// every step driver calls: serial, threaded and, gathered over lanes, the lanes'), and what a
/// contact restored from a state without a compliance carries.
pub trait Law: LawIn<f64> + Send + Sync + std::fmt::Debug {
    /// The compliance 1/k_t [m/N] at `overlap` (0 for a constant k_t): what a contact restored
    /// from a state without it carries ([`crate::impacts::ContactHistory::shear_compliance`]).
    fn shear_compliance(&self, overlap: f64) -> f64;
}

impl<N, D, S> Law for ContactLaw<N, D, S>
where
    N: NormalSpring<f64> + Send + Sync + std::fmt::Debug,
    D: Damping<f64> + Send + Sync + std::fmt::Debug,
    S: ShearSpring<f64> + Send + Sync + std::fmt::Debug,
{
    fn shear_compliance(&self, overlap: f64) -> f64 {
        if S::CONSTANT { 0.0 } else { 1.0 / self.tangential.stiffness(overlap) }
    }
}

/// A contact law over the step's number type (`W` = f64 for one mill, or one value per lane):
/// what every step driver needs of it.
pub trait LawIn<W: Lane>: Copy {
    /// Whether the law's tangential stiffness is constant ([`ShearSpring::CONSTANT`]): then
    /// the step carries no compliance and books no [`crate::energy::Term::ShearStiffness`]
    /// (its code is compiled out).
    const CONSTANT_SHEAR: bool;
    /// Advance one contact by one step in every lane (see [`ContactLaw::apply_tracked`]).
    fn apply_tracked(
        &self,
        shear: &mut Vector3<W>,
        change: &mut StiffnessChange<W>,
        overlap: W,
        n: &Vector3<W>,
        v_rel: &Vector3<W>,
        dt: W,
    ) -> ContactForces<W>;
}

impl<W: Lane, N: NormalSpring<W>, D: Damping<W>, S: ShearSpring<W>> LawIn<W> for ContactLaw<N, D, S, W> {
    const CONSTANT_SHEAR: bool = S::CONSTANT;

    #[inline(always)]
    fn apply_tracked(
        &self,
        shear: &mut Vector3<W>,
        change: &mut StiffnessChange<W>,
        overlap: W,
        n: &Vector3<W>,
        v_rel: &Vector3<W>,
        dt: W,
    ) -> ContactForces<W> {
        ContactLaw::apply_tracked(self, shear, change, overlap, n, v_rel, dt)
    }
}

/// A contact law of one mill that also runs in lanes ([`crate::lanes`]): four mills' laws of
/// one code path ([`LaneLaw::path`]), lane l mill l, gather into one law over the lane type,
/// which does in each lane its own mill's operations in the same order.
///
/// Every [`ContactLaw`] whose parts gather ([`NormalLanes`], [`DampingLanes`], [`ShearLanes`])
/// is one: a new law made of existing parts runs in lanes as it is, a new part implements its
/// kind's gather next to its own code.
pub trait LaneLaw: Law + 'static {
    /// The law with one value of each parameter per lane.
    type Lanes<W: Lane>: LawIn<W>;
    /// The laws of four mills (lane l mill l, one [`LaneLaw::path`]) as one law over lanes.
    fn gather<W: Lane + From<[f64; crate::lanes::LANES]>>(laws: [Self; crate::lanes::LANES]) -> Self::Lanes<W>;
    /// What laws must share to run in the lanes of one group: the law (its type, so that two
    /// laws never share a group) and the branches it takes (dashpot mode and variants).
    fn path(&self) -> String;
}

impl<N: NormalLanes, D: DampingLanes, S: ShearLanes> LaneLaw for ContactLaw<N, D, S>
where
    Self: Law + 'static,
{
    type Lanes<W: Lane> = ContactLaw<N::Lanes<W>, D::Lanes<W>, S::Lanes<W>, W>;

    fn gather<W: Lane + From<[f64; crate::lanes::LANES]>>(laws: [Self; crate::lanes::LANES]) -> Self::Lanes<W> {
        ContactLaw {
            normal: N::gather(laws.map(|l| l.normal)),
            damping: D::gather(laws.map(|l| l.damping)),
            tangential: S::gather(laws.map(|l| l.tangential)),
            mu: W::from(laws.map(|l| l.mu)),
            mode: laws[0].mode,
            coulomb_normal: laws[0].coulomb_normal,
            shear_history: laws[0].shear_history,
            tangential_spring: laws[0].tangential_spring,
        }
    }

    fn path(&self) -> String {
        format!(
            "{} {:?} {:?} {:?} {:?}",
            std::any::type_name::<Self>(),
            self.mode,
            self.coulomb_normal,
            self.shear_history,
            self.tangential_spring
        )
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
    /// Strain energy stored after the step, the normal spring's + |F_s|^2 / 2 k_t [J].
    pub strain_energy: T,
    /// Energy dissipated by slip in this step [J] (PFC's definition, SPEC §7).
    pub friction: T,
}

/// What a contact whose tangential stiffness follows the overlap carries beside its stored
/// shear force, and what the change of that stiffness books, over one step (`T` = f64, or one
/// value per lane). A law of constant k_t ([`ShearSpring::CONSTANT`]) leaves it alone.
#[derive(Clone, Copy, Debug, Default)]
pub struct StiffnessChange<T = f64> {
    /// The compliance 1/k_t at which the stored shear force was left [m/N]: the last step's
    /// on the way in, this step's on the way out (0 for a contact that has none yet: its
    /// stored force is 0 then).
    pub compliance: T,
    /// The stored shear energy the change of k_t released this step [J]:
    /// |F_c|^2 / 2 (1/k_old - 1/k_new), F_c the stored force carried onto the tangent plane
    /// ([`crate::energy::Term::ShearStiffness`]); out.
    pub energy: T,
}

impl<T: Lane> StiffnessChange<T> {
    /// A contact's change record before the step: its stored compliance, nothing booked.
    #[inline(always)]
    pub fn at(compliance: T) -> Self {
        Self { compliance, energy: T::zero() }
    }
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

impl<T: Lane, N: NormalSpring<T>, D: Damping<T>, S: ShearSpring<T>> ContactLaw<N, D, S, T> {
    /// Advance one contact by one step, without the bookkeeping of a changing k_t (the step
    /// uses [`ContactLaw::apply_tracked`]; the forces and the stored shear force are the same,
    /// except under [`TangentialSpring::Total`], whose rescaling needs the compliance the force
    /// was left at: from none, this is the incremental step).
    #[inline(always)]
    pub fn apply(&self, shear: &mut Vector3<T>, overlap: T, n: &Vector3<T>, v_rel: &Vector3<T>, dt: T) -> ContactForces<T> {
        self.apply_tracked(shear, &mut StiffnessChange::at(T::zero()), overlap, n, v_rel, dt)
    }

    /// Advance one contact by one step.
    ///
    /// `shear` is the contact's shear spring force on A (its history); it is first carried onto
    /// the current tangent plane (keeping its magnitude; with [`ShearHistory::Project`] only
    /// projected, as LIGGGHTS), then incremented by -k_t v_t dt and capped at mu F_n (spring
    /// part of the normal force, as PFC does; with [`CoulombNormal::Total`] mu |spring +
    /// dashpot|, as LIGGGHTS). The stiffnesses and dashpots are the parts' at this overlap.
    ///
    /// Where k_t follows the overlap ([`ShearSpring::CONSTANT`] false), `change` carries the
    /// compliance 1/k_old the stored force was left at; the step moves the carried force F_c
    /// from k_old to this step's k_new ([`tangential::restiffened_shear`]: kept under
    /// [`TangentialSpring::Incremental`], scaled by k_new / k_old under
    /// [`TangentialSpring::Total`], whose displacement xi = -F_c / k_old is what is held), books
    /// what that releases in `change.energy` (|F_c|^2 / 2 (1/k_old - 1/k_new), or
    /// (k_old - k_new) xi . (xi + v_t dt) / 2), and leaves 1/k_new in `change.compliance`. A
    /// constant k_t leaves `change` alone (and the two spring forms are one).
    ///
    /// Over lanes, every branch is a select, and a branch's work is done only when some lane
    /// takes it (for f64 these are the plain branches).
    #[inline(always)]
    pub fn apply_tracked(
        &self,
        shear: &mut Vector3<T>,
        change: &mut StiffnessChange<T>,
        overlap: T,
        n: &Vector3<T>,
        v_rel: &Vector3<T>,
        dt: T,
    ) -> ContactForces<T> {
        let zero = T::zero();
        let v_n = v_rel.dot(n);
        let v_t = v_rel - n * v_n;
        let mut fs_old = tangential::carried_shear(shear, n, self.shear_history);

        let kn = self.normal.stiffness(overlap);
        let kt = self.tangential.stiffness(overlap);
        if !S::CONSTANT {
            // The carried force (incremental) or displacement (total) held while k_t moves from
            // k_old to k_new: its stored energy changes with no work done.
            let compliance = T::one() / kt;
            let (carried, released) =
                tangential::restiffened_shear(fs_old, change.compliance, compliance, &v_t, dt, self.tangential_spring);
            fs_old = carried;
            change.energy = released;
            change.compliance = compliance;
        }
        let (cn, cs) = self.damping.coefficients(kn, kt);
        let fn_spring = kn * overlap;
        let mut fn_dashpot = cn * v_n;
        if self.mode.limits_tension() {
            let tension = (fn_spring + fn_dashpot).simd_lt(zero);
            fn_dashpot = (-fn_spring).select(tension, fn_dashpot);
        }
        let normal_total = fn_spring + fn_dashpot;
        let limit = self.mu
            * match self.coulomb_normal {
                CoulombNormal::Spring => fn_spring,
                CoulombNormal::Total => normal_total.simd_abs(),
            };
        let spring = tangential::shear_step(fs_old, &v_t, kt, limit, dt);
        let (fs, sliding) = (spring.force, spring.sliding);
        *shear = fs;

        let dashpot = v_t * (-cs);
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
            strain_energy: self.normal.energy(fn_spring, kn, overlap) + half * fs.norm_squared() / kt,
            friction: spring.friction,
        }
    }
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
        assert_eq!(l.normal.kn, 1.4e9);
        assert!((l.damping.cn - 2.0 * 0.5 * (0.00555f64 * 1.4e9).sqrt()).abs() < 1e-9);
    }

    #[test]
    fn normal_force_is_spring_plus_dashpot_and_symmetric() {
        let l = law(0.3, DashpotMode::Full);
        let n = Vec3::new(0.0, 0.0, 1.0);
        let v = Vec3::new(0.0, 0.0, 1.0); // closing at 1 m/s
        let mut s = Vec3::zeros();
        let out = l.apply(&mut s, 1e-6, &n, &v, 1e-7);
        assert!((out.normal_total - (1.4e9 * 1e-6 + l.damping.cn * 1.0)).abs() < 1e-6);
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
        let v_stick = limit / (l.tangential.ks * dt) * 0.999;
        let v_slip = limit / (l.tangential.ks * dt) * 1.5;
        let mut s = Vec3::zeros();
        let out = l.apply(&mut s, overlap, &n, &Vec3::new(v_stick, 0.0, 0.0), dt);
        assert!(!out.sliding && out.friction == 0.0);
        assert!((s.x + v_stick * l.tangential.ks * dt).abs() < 1e-9);
        let mut s = Vec3::zeros();
        let out = l.apply(&mut s, overlap, &n, &Vec3::new(v_slip, 0.0, 0.0), dt);
        assert!(out.sliding);
        assert!((s.norm() - limit).abs() < 1e-9 * limit);
        // Slip = v dt - limit / ks; dissipation = mean force (limit / 2) * slip.
        let expected = 0.5 * limit * (v_slip * dt - limit / l.tangential.ks);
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
}
