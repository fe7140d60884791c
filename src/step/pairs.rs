//! Ball-ball contacts: the geometry of a listed pair, the contact's start and end, the
//! contact law's result and rolling torque as a record of the step, its scatter into the balls'
//! sums and its dissipation at the mid-step velocities (over f64, and over lanes for
//! `crate::lanes`).

use super::sums::{Scatter, add_where, add3_where, sub3_where};
use super::{Inputs, MidStep, Rolling, cross, end_contact, start_contact};
use crate::contact::{ContactForces, Lane, Law, StiffnessChange, splat};
use crate::energy::Term;
use crate::impacts::{ContactHistory, ContactKind, ImpactEvent};
use crate::neighbors::PairSlot;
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

/// A listed pair up to the contact law: ends a finished contact (its event), starts a new one,
/// and returns the geometry, or `None` when the balls do not touch.
#[inline(always)]
fn pair_touch<L: Law>(
    c: &Inputs<'_, L>,
    slot: &mut PairSlot,
    hist: &mut ContactHistory,
    events: &mut Vec<ImpactEvent>,
) -> Result<Option<PairTouch>, (usize, String)> {
    let Inputs { p, x, v, w } = *c;
    let r = p.radius;
    let contact_distance = 2.0 * r;
    let (i, j) = (slot.i as usize, slot.j as usize);
    let d = x[j] - x[i];
    let dist2 = d.norm_squared();
    if dist2 >= contact_distance * contact_distance {
        // The history is read only here and for touching pairs: far pairs cost 12 bytes.
        if slot.active {
            end_contact(events, hist, ContactKind::BallBall, p.t, 0.5 * p.mass);
            slot.active = false;
        }
        return Ok(None);
    }
    let touch = pair_geometry(r, d, dist2, &v[i], &w[i], &v[j], &w[j]);
    let overlap = touch.overlap;
    if overlap > p.max_overlap || touch.dist == 0.0 {
        return Err((i, format!("ball-ball overlap {overlap:.3e} m with ball {j}")));
    }
    if !hist.active {
        start_contact(hist, p.t, touch.v_rel.dot(&touch.normal));
        slot.active = true;
    }
    Ok(Some(touch))
}

/// A ball-ball contact after the contact law `o`: its history, the rolling torque, and the
/// record of the step.
#[inline(always)]
fn pair_finish<L: Law>(
    c: &Inputs<'_, L>,
    slot: &PairSlot,
    k: usize,
    t: &PairTouch,
    o: &ContactForces,
    hist: &mut ContactHistory,
) -> PairContact {
    let (i, j) = (slot.i as usize, slot.j as usize);
    hist.peak_force = hist.peak_force.max(o.normal_total);
    hist.dissipated += o.friction;
    pair_record(&c.p.rolling(), k, i, j, t, o, c.w)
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

/// One listed pair in one step: its contact, or `None` when the balls do not touch. What the
/// change of its k_t released ([`Term::ShearStiffness`]) is added to `released`, which a law of
/// constant k_t leaves alone (and computes nothing for).
#[inline(always)]
pub(super) fn pair_contact<L: Law>(
    c: &Inputs<'_, L>,
    slot: &mut PairSlot,
    hist: &mut ContactHistory,
    k: usize,
    events: &mut Vec<ImpactEvent>,
    released: &mut f64,
) -> Result<Option<PairContact>, (usize, String)> {
    let p = c.p;
    let Some(t) = pair_touch(c, slot, hist, events)? else { return Ok(None) };
    if L::CONSTANT_SHEAR {
        let o = p.laws.ball_ball.apply_tracked(&mut hist.shear, &mut StiffnessChange::default(), t.overlap, &t.normal, &t.v_rel, p.dt);
        return Ok(Some(pair_finish(c, slot, k, &t, &o, hist)));
    }
    let mut change = StiffnessChange::at(hist.shear_compliance);
    let o = p.laws.ball_ball.apply_tracked(&mut hist.shear, &mut change, t.overlap, &t.normal, &t.v_rel, p.dt);
    hist.shear_compliance = change.compliance;
    *released += change.energy;
    Ok(Some(pair_finish(c, slot, k, &t, &o, hist)))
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
