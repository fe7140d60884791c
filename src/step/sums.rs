//! The step's energy booking: what a step adds to the ledger (its sums and each ball's terms),
//! summed in one fixed order, where the contacts' scatters add up ([`Scatter`]), and the masked
//! accumulations that leave a lane's bits alone where a term does not act in it (adding 0.0
//! would turn a -0.0 into +0.0).

use super::StepParams;
use crate::contact::{Lane, Law};
use crate::energy::{EnergyLedger, Term, Terms};
use nalgebra::Vector3;
use simba::simd::{SimdBool, SimdValue};

/// What a step added to the energy sums (ledger increments, and the strain energy now); `T` =
/// f64, or one mill per lane.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct StepSums<T = f64> {
    /// The step's inputs and sinks [J].
    pub energy: Terms<T>,
    /// Strain energy stored in the contacts after the step [J].
    pub strain: T,
    /// The largest ball speed |v_{n+1/2}| of the step [m/s] (for the neighbour list).
    pub max_speed: f64,
}

/// Where the contacts of a step add up (`T` = f64, or one mill per lane): the balls' force and
/// torque sums, the step's sums, and the lanes with rolling resistance ([`Rolling::on`](super::Rolling::on), for
/// f64 a bool), whose rolling torque and its work are added.
pub(crate) struct Scatter<'a, T: Lane = f64> {
    pub force: &'a mut [Vector3<T>],
    pub torque: &'a mut [Vector3<T>],
    pub rolling: T::SimdBool,
    pub sums: &'a mut StepSums<T>,
}

/// Per-ball energy terms of the update.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct BallTerms<T = f64> {
    pub(super) gravity: T,
    pub(super) local: T,
    pub(super) drag: T,
    pub(super) charge: T,
    pub(super) body_work: T,
    /// |v_{n+1/2}|^2.
    pub(super) speed2: T,
}

/// The balls' energy terms into the step's sums, in ball order, and the largest speed.
pub(super) fn add_ball_terms<L: Law>(p: &StepParams<L>, terms: &[BallTerms], sums: &mut StepSums) {
    sums.max_speed = terms.iter().fold(0.0f64, |m, t| m.max(t.speed2)).sqrt();
    add_ball_energy(p.has_body_forces(), terms, sums);
}

/// The balls' energy terms into the step's sums, in ball order (the ledger's part of
/// [`add_ball_terms`], over f64 or lanes); the body forces' terms in the lanes of
/// `body_forces` only.
#[inline(always)]
pub(crate) fn add_ball_energy<T: Lane>(body_forces: T::SimdBool, terms: &[BallTerms<T>], sums: &mut StepSums<T>) {
    let any = body_forces.any();
    for term in terms {
        sums.energy[Term::GravityWork] -= term.gravity;
        sums.energy[Term::LocalDamping] -= term.local;
        if any {
            sub_where(&mut sums.energy[Term::AirDrag], body_forces, term.drag);
            sub_where(&mut sums.energy[Term::ChargeDamping], body_forces, term.charge);
            add_where(&mut sums.energy[Term::WallWork], body_forces, term.body_work);
        }
    }
}

/// `acc += x` in the lanes of `mask` (for f64 with `mask` true, plain `+=`): the other lanes
/// keep their bits (adding 0.0 would turn a -0.0 into +0.0).
#[inline(always)]
pub(crate) fn add_where<T: Lane>(acc: &mut T, mask: T::SimdBool, x: T) {
    *acc = (*acc + x).select(mask, *acc);
}

/// `acc -= x` in the lanes of `mask` (for f64 with `mask` true, plain `-=`).
#[inline(always)]
pub(crate) fn sub_where<T: Lane>(acc: &mut T, mask: T::SimdBool, x: T) {
    *acc = (*acc - x).select(mask, *acc);
}

/// `acc += x` for vectors, in the lanes of `mask`.
#[inline(always)]
pub(super) fn add3_where<T: Lane>(acc: &mut Vector3<T>, mask: T::SimdBool, x: &Vector3<T>) {
    *acc = (*acc + x).select(mask, *acc);
}

/// `acc -= x` for vectors, in the lanes of `mask`.
#[inline(always)]
pub(super) fn sub3_where<T: Lane>(acc: &mut Vector3<T>, mask: T::SimdBool, x: &Vector3<T>) {
    *acc = (*acc - x).select(mask, *acc);
}

/// The step's dissipation of one contact into the sums, in the lanes of `mask`.
#[inline(always)]
pub(crate) fn add_dissipation<T: Lane>(sums: &mut StepSums<T>, mask: T::SimdBool, [e_n, e_s, e_r]: [T; 3]) {
    add_where(&mut sums.energy[Term::ViscousNormal], mask, e_n);
    add_where(&mut sums.energy[Term::ViscousShear], mask, e_s);
    add_where(&mut sums.energy[Term::Rolling], mask, e_r);
}

/// A mill's step sums into its ledger: the step's inputs and sinks added, the strain energy
/// now (every driver's last booking; a group in lanes books each lane's own sums).
#[inline(always)]
pub(crate) fn book_step(ledger: &mut EnergyLedger, sums: &StepSums) {
    ledger.terms += sums.energy;
    ledger.strain = sums.strain;
}
