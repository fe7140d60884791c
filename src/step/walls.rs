//! Ball-wall contacts (cylinder, bottom, lid of the bowl): whether a ball needs the wall tests,
//! the geometry of a touch, the contact's start and end, the wall's work and the rolling torque,
//! the scatter into the ball's sums and the dissipation at the mid-step velocities (over f64,
//! and over lanes for `crate::lanes`). The bowl's shape itself is `crate::walls`.

use super::sums::{Scatter, add_where, add3_where};
use super::{Inputs, MidStep, Rolling, StepParams, cross, end_contact, start_contact};
use crate::contact::{ContactForces, Lane, Law, StiffnessChange, splat};
use crate::energy::Term;
use crate::impacts::{ContactHistory, ContactKind, ImpactEvent};
use crate::kinematics::BowlFrame;
use crate::math::Vec3;
use crate::walls::{WALLS, WallContact};
use nalgebra::Vector3;
use simba::simd::SimdBool;

/// A ball-wall contact active in this step (phased path): its geometry, the contact law's
/// result, the extras of [`wall_finish`] and its dissipation.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct WallContactOut {
    pub(super) ball: u32,
    pub(super) wall: u32,
    pub(super) touch: WallTouch,
    pub(super) law: ContactForces,
    pub(super) extras: WallExtras,
    pub(super) dissipation: [f64; 3],
}

/// What a ball-wall contact adds to the contact law's result.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct WallExtras<T: Lane = f64> {
    /// Work of the contact force and of the rolling torque on the ball, this step.
    pub work: [T; 2],
    pub rolling: Vector3<T>,
}

/// Whether ball `x` needs its wall tests this step: a wall contact of it is open (and must be
/// seen to end), or it is close enough to touch a wall.
#[inline(always)]
pub(super) fn needs_wall_tests<L: Law>(p: &StepParams<L>, x: &Vec3, open: u8) -> bool {
    open != 0 || p.geometry.may_touch(x, p.radius, &p.bowl)
}

/// The geometry of a ball-wall contact before the contact law: where it acts and how fast the
/// surfaces slide there.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct WallTouch<T: Lane = f64> {
    pub normal: Vector3<T>,
    pub overlap: T,
    pub lever_a: Vector3<T>,
    pub wall_velocity: Vector3<T>,
    pub v_rel: Vector3<T>,
}

/// The geometry of ball (x, v, w) of radius `r` touching a wall of the bowl `bowl` (`cw`).
#[inline(always)]
pub(crate) fn wall_geometry<T: Lane>(
    cw: &WallContact<T>,
    r: T,
    x: &Vector3<T>,
    v: &Vector3<T>,
    w: &Vector3<T>,
    bowl: &BowlFrame<T>,
) -> WallTouch<T> {
    let lever_a = cw.normal * (r - splat::<T>(0.5) * cw.overlap);
    let wall_velocity = bowl.point_velocity(&(x + lever_a));
    let v_rel = v + cross(w, &lever_a) - wall_velocity;
    WallTouch { normal: cw.normal, overlap: cw.overlap, lever_a, wall_velocity, v_rel }
}

/// The work of a wall contact's force on the ball this step (the wall's side of it).
#[inline(always)]
pub(crate) fn wall_work<T: Lane>(t: &WallTouch<T>, o: &ContactForces<T>, dt: T) -> T {
    o.force.dot(&t.wall_velocity) * dt
}

/// A ball-wall contact up to the contact law: ends a finished contact (its event), starts a
/// new one, and returns the geometry, or `None` when the ball does not touch the wall.
#[inline(always)]
pub(super) fn wall_touch<L: Law>(
    c: &Inputs<'_, L>,
    i: usize,
    wi: usize,
    hist: &mut ContactHistory,
    open: &mut u8,
    events: &mut Vec<ImpactEvent>,
) -> Result<Option<WallTouch>, (usize, String)> {
    let Inputs { p, x, v, w } = *c;
    let r = p.radius;
    let bowl = &p.bowl;
    let wall = WALLS[wi];
    let Some(cw) = p.geometry.contact(wall, &x[i], r, bowl) else {
        if *open & (1 << wi) != 0 {
            end_contact(events, hist, ContactKind::BallWall, p.t, p.mass);
            *open &= !(1 << wi);
        }
        return Ok(None);
    };
    if cw.overlap > p.max_overlap {
        let overlap = cw.overlap;
        return Err((i, format!("overlap {overlap:.3e} m with the {wall:?} wall")));
    }
    let touch = wall_geometry(&cw, r, &x[i], &v[i], &w[i], &bowl.frame());
    if !hist.active {
        start_contact(hist, p.t, touch.v_rel.dot(&cw.normal));
        *open |= 1 << wi;
    }
    Ok(Some(touch))
}

/// A ball-wall contact after the contact law `o`: its history, the wall's work and the
/// rolling torque.
#[inline(always)]
pub(super) fn wall_finish<L: Law>(c: &Inputs<'_, L>, i: usize, t: &WallTouch, o: &ContactForces, hist: &mut ContactHistory) -> WallExtras {
    let Inputs { p, w, .. } = *c;
    hist.peak_force = hist.peak_force.max(o.normal_total);
    hist.dissipated += o.friction;
    wall_extras(&p.rolling(), t, o, &w[i], p.bowl.spin)
}

/// What a ball-wall contact adds to the contact law's result `o` (over f64 or lanes): the
/// wall's work, and the rolling torque on a ball of spin `w` in a bowl turning at `spin`.
#[inline(always)]
pub(crate) fn wall_extras<T: Lane>(rolling: &Rolling<T>, t: &WallTouch<T>, o: &ContactForces<T>, w: &Vector3<T>, spin: T) -> WallExtras<T> {
    let (torque, rolling_work) = rolling.wall(o.normal_spring, w, spin);
    WallExtras { work: [wall_work(t, o, rolling.dt), rolling_work], rolling: torque }
}

/// One ball-wall contact of one step (phased path) and the energy the change of its k_t
/// released ([`Term::ShearStiffness`]; 0, and not computed, for a law of constant k_t), or
/// `None` when the ball does not touch the wall.
#[inline(always)]
pub(super) fn wall_contact<L: Law>(
    c: &Inputs<'_, L>,
    i: usize,
    wi: usize,
    hist: &mut ContactHistory,
    open: &mut u8,
    events: &mut Vec<ImpactEvent>,
) -> Result<Option<(WallContactOut, f64)>, (usize, String)> {
    let p = c.p;
    let Some(touch) = wall_touch(c, i, wi, hist, open, events)? else { return Ok(None) };
    let mut change = StiffnessChange::at(if L::CONSTANT_SHEAR { 0.0 } else { hist.shear_compliance });
    let law = p.wall_law(wi).apply_tracked(&mut hist.shear, &mut change, touch.overlap, &touch.normal, &touch.v_rel, p.dt);
    if !L::CONSTANT_SHEAR {
        hist.shear_compliance = change.compliance;
    }
    let extras = wall_finish(c, i, &touch, &law, hist);
    Ok(Some((WallContactOut { ball: i as u32, wall: wi as u32, touch, law, extras, dissipation: [0.0; 3] }, change.energy)))
}

/// Add a ball-wall contact's force and torque to its ball's sums, and its slip and strain
/// energy and the wall's work to the step's sums (in the lanes of `mask`; the rolling torque
/// and the wall's work against it in those of `mask` and `rolling`, [`Rolling::on`]).
#[inline(always)]
pub(crate) fn scatter_wall<T: Lane>(
    i: usize,
    mask: T::SimdBool,
    t: &WallTouch<T>,
    o: &ContactForces<T>,
    e: &WallExtras<T>,
    to: &mut Scatter<'_, T>,
) {
    let Scatter { force, torque, rolling, sums } = to;
    let rolling = *rolling;
    add_where(&mut sums.energy[Term::Friction], mask, o.friction);
    add_where(&mut sums.strain, mask, o.strain_energy);
    add3_where(&mut force[i], mask, &o.force);
    add3_where(&mut torque[i], mask, &cross(&t.lever_a, &o.force));
    add_where(&mut sums.energy[Term::WallWork], mask, e.work[0]);
    if rolling.any() {
        let rolls = mask & rolling;
        add3_where(&mut torque[i], rolls, &e.rolling);
        add_where(&mut sums.energy[Term::WallWork], rolls, e.work[1]);
    }
}

/// Dashpot and rolling dissipation of ball `a`'s wall contact at the mid-step velocities.
#[inline(always)]
pub(crate) fn wall_dissipation<T: Lane>(
    a: usize,
    t: &WallTouch<T>,
    dashpot_normal: &Vector3<T>,
    dashpot_shear: &Vector3<T>,
    rolling: &Vector3<T>,
    mid: &MidStep<'_, T>,
) -> [T; 3] {
    let MidStep { v: v_mid, w: w_mid, omega_bowl, dt } = *mid;
    let va = v_mid[a] + cross(&w_mid[a], &t.lever_a);
    let v_rel = va - t.wall_velocity;
    let e_n = -dashpot_normal.dot(&v_rel) * dt;
    let e_s = -dashpot_shear.dot(&v_rel) * dt;
    let e_r = -rolling.dot(&(w_mid[a] - omega_bowl)) * dt;
    [e_n, e_s, e_r]
}
