//! Ball-ball contacts: the geometry of a listed pair, the contact's start and end, the
//! contact law's result and rolling torque as a record of the step, its scatter into the balls'
//! sums and its dissipation at the mid-step velocities (over f64, and over lanes for
//! `crate::lanes`).

use super::contacts::{Contacts, Failure, Found, History, Open, Start, contact_law, end_untouched, first_lane, start_touching};
use super::sums::{Scatter, add_where, add3_where, sub3_where};
use super::{MidStep, Rolling, cross};
use crate::contact::{ContactForces, Lane, LawIn, splat};
use crate::energy::Term;
use crate::impacts::ContactKind;
use nalgebra::Vector3;
use simba::simd::SimdBool;

/// A ball-ball contact active in this step (`T` = f64, or one mill per lane).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct PairContact<T: Lane = f64> {
    /// Slot in the pair list.
    pub slot: u32,
    pub a: u32,
    pub b: u32,
    pub lever_a: Vector3<T>,
    pub lever_b: Vector3<T>,
    pub force: Vector3<T>,
    pub rolling: Vector3<T>,
    pub dashpot_normal: Vector3<T>,
    pub dashpot_shear: Vector3<T>,
    pub friction: T,
    pub strain: T,
    /// Normal dashpot, shear dashpot and rolling dissipation of the step.
    pub dissipation: [T; 3],
}

/// The geometry of a ball-ball contact before the contact law.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PairTouch<T: Lane = f64> {
    pub normal: Vector3<T>,
    pub overlap: T,
    pub dist: T,
    pub lever_a: Vector3<T>,
    pub lever_b: Vector3<T>,
    pub v_rel: Vector3<T>,
}

/// The geometry of two balls of radius `r` closer than 2 r: `d` = x_j - x_i, `dist2` = |d|^2,
/// velocities and spins of i and j.
#[inline(always)]
pub(crate) fn pair_geometry<T: Lane>(
    r: T,
    d: Vector3<T>,
    dist2: T,
    vi: &Vector3<T>,
    wi: &Vector3<T>,
    vj: &Vector3<T>,
    wj: &Vector3<T>,
) -> PairTouch<T> {
    let contact_distance = splat::<T>(2.0) * r;
    let dist = dist2.simd_sqrt();
    let overlap = contact_distance - dist;
    let nrm = d / dist;
    let lever_a = nrm * (r - splat::<T>(0.5) * overlap);
    let lever_b = lever_a - d;
    let v_rel = vi + cross(wi, &lever_a) - vj - cross(wj, &lever_b);
    PairTouch { normal: nrm, overlap, dist, lever_a, lever_b, v_rel }
}

/// A listed pair (balls i < j) up to the contact law: the contacts of the lanes where its balls
/// no longer touch end, those where they touch now start (after the overlap check); the lanes
/// that touch and the geometry, or `None` when none does.
#[inline(always)]
fn pair_touch<T: Lane, L, H: History<T>>(
    c: &Contacts<'_, T, L>,
    at: &Start<'_, T>,
    i: usize,
    j: usize,
    open: &mut impl Open,
    hist: &mut H,
    events: &mut H::Events,
) -> Found<T, PairTouch<T>> {
    let d = at.x[j] - at.x[i];
    let dist2 = d.norm_squared();
    // Negated, so that a NaN distance counts as touching. The history is read only here and
    // for touching pairs: far pairs cost their slot.
    let touching = !dist2.simd_ge(c.contact2);
    let Some(open_bits) = end_untouched(touching, open, hist, events, ContactKind::BallBall, c.t, 0.5 * c.mass) else {
        return Ok(None);
    };
    let touch = pair_geometry(c.r, d, dist2, &at.v[i], &at.w[i], &at.v[j], &at.w[j]);
    let bad = (touch.overlap.simd_gt(c.max_overlap) | touch.dist.simd_eq(T::zero())) & touching;
    if bad.any() {
        let lane = first_lane(bad.bitmask());
        let overlap = touch.overlap.extract(lane);
        return Err(Failure { lane, ball: i, what: format!("ball-ball overlap {overlap:.3e} m with ball {j}") });
    }
    start_touching(touching, open_bits, open, hist, c.t, touch.v_rel.dot(&touch.normal));
    Ok(Some((touching, touch)))
}

/// The record of ball-ball contact `slot` (balls `a` < `b`, spins `w` of all balls) after the
/// contact law `o`, with its rolling torque (over f64 or lanes).
#[inline(always)]
pub(crate) fn pair_record<T: Lane>(
    rolling: &Rolling<T>,
    slot: usize,
    a: usize,
    b: usize,
    t: &PairTouch<T>,
    o: &ContactForces<T>,
    w: &[Vector3<T>],
) -> PairContact<T> {
    let zero = T::zero();
    PairContact {
        slot: slot as u32,
        a: a as u32,
        b: b as u32,
        lever_a: t.lever_a,
        lever_b: t.lever_b,
        force: o.force,
        rolling: rolling.pair(o.normal_spring, &w[a], &w[b]),
        dashpot_normal: o.dashpot_normal,
        dashpot_shear: o.dashpot_shear,
        friction: o.friction,
        strain: o.strain_energy,
        dissipation: [zero; 3],
    }
}

/// One listed pair (pair slot `k`, balls i < j) in one step, in every driver: the lanes where
/// its balls touch, its contact and what the change of its k_t released
/// ([`Term::ShearStiffness`]; 0, and not computed, for a law of constant k_t), or `None` when
/// they touch in no lane.
#[inline(always)]
#[allow(clippy::too_many_arguments)] // the slot's parts: its index, balls, flags, history, events
pub(crate) fn pair_contact<T: Lane, L: LawIn<T>, H: History<T>>(
    c: &Contacts<'_, T, L>,
    at: &Start<'_, T>,
    k: usize,
    i: usize,
    j: usize,
    open: &mut impl Open,
    hist: &mut H,
    events: &mut H::Events,
) -> Found<T, (PairContact<T>, T)> {
    let Some((touching, t)) = pair_touch(c, at, i, j, open, hist, events)? else { return Ok(None) };
    let (o, released) = contact_law(&c.laws.ball_ball, touching.bitmask(), hist, t.overlap, &t.normal, &t.v_rel, c.dt);
    Ok(Some((touching, (pair_record(&c.rolling, k, i, j, &t, &o, at.w), released))))
}

/// Add a ball-ball contact's force and torques to its balls' sums, and its slip and strain
/// energy to the step's sums (in the lanes of `mask`; the rolling torque in those of `mask`
/// and `rolling`, [`Rolling::on`]).
#[inline(always)]
pub(crate) fn scatter_pair<T: Lane>(pc: &PairContact<T>, mask: T::SimdBool, to: &mut Scatter<'_, T>) {
    let Scatter { force, torque, rolling, sums } = to;
    let rolling = *rolling;
    let (i, j) = (pc.a as usize, pc.b as usize);
    add_where(&mut sums.energy[Term::Friction], mask, pc.friction);
    add_where(&mut sums.strain, mask, pc.strain);
    add3_where(&mut force[i], mask, &pc.force);
    sub3_where(&mut force[j], mask, &pc.force);
    add3_where(&mut torque[i], mask, &cross(&pc.lever_a, &pc.force));
    sub3_where(&mut torque[j], mask, &cross(&pc.lever_b, &pc.force));
    if rolling.any() {
        let rolls = mask & rolling;
        add3_where(&mut torque[i], rolls, &pc.rolling);
        sub3_where(&mut torque[j], rolls, &pc.rolling);
    }
}

/// Dashpot and rolling dissipation of a ball-ball contact at the mid-step velocities.
#[inline(always)]
pub(crate) fn pair_dissipation<T: Lane>(pc: &PairContact<T>, mid: &MidStep<'_, T>) -> [T; 3] {
    let MidStep { v: v_mid, w: w_mid, dt, .. } = *mid;
    let (a, b) = (pc.a as usize, pc.b as usize);
    let va = v_mid[a] + cross(&w_mid[a], &pc.lever_a);
    let vb = v_mid[b] + cross(&w_mid[b], &pc.lever_b);
    let v_rel = va - vb;
    let e_n = -pc.dashpot_normal.dot(&v_rel) * dt;
    let e_s = -pc.dashpot_shear.dot(&v_rel) * dt;
    let e_r = -pc.rolling.dot(&(w_mid[a] - w_mid[b])) * dt;
    [e_n, e_s, e_r]
}
