//! Ball-wall contacts (cylinder, bottom, lid of the bowl): whether a ball needs the wall tests,
//! the geometry of a touch, the contact's start and end, the wall's work and the rolling torque,
//! the scatter into the ball's sums and the dissipation at the mid-step velocities (over f64,
//! and over lanes for `crate::lanes`). The bowl's shape itself is `crate::walls`.

use super::contacts::{Ball, Contacts, Failure, Found, History, Open, contact_law, end_untouched, first_lane, start_touching};
use super::sums::{Scatter, add_where, add3_where};
use super::{MidStep, cross};
use crate::contact::{ContactForces, Lane, LawIn, splat};
use crate::energy::Term;
use crate::impacts::ContactKind;
use crate::kinematics::BowlFrame;
use crate::walls::{WALLS, WallContact};
use nalgebra::Vector3;
use simba::simd::SimdBool;

/// A ball-wall contact active in this step (phased path): its geometry, the contact law's
/// result, the extras of [`wall_extras`] and its dissipation.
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

/// Whether a ball at `x` needs its wall tests this step: a wall contact of it is open in some
/// lane (`any_open`; it must be seen to end), or it is close enough to touch a wall in some lane
/// ([`Bowl::may_touch_lanes`](crate::walls::Bowl::may_touch_lanes)).
#[inline(always)]
pub(crate) fn needs_wall_tests<T: Lane, L>(c: &Contacts<'_, T, L>, x: &Vector3<T>, any_open: bool) -> bool {
    any_open || c.geometry.may_touch_lanes(x, c.r, &c.frame.centre).any()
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

/// Ball `b` and wall `wi` up to the contact law: the contacts of the lanes where they no
/// longer touch end, those where they touch now start (after the overlap check); the lanes that
/// touch and the geometry, or `None` when none does.
#[inline(always)]
pub(crate) fn wall_touch<T: Lane, L, H: History<T>>(
    c: &Contacts<'_, T, L>,
    b: &Ball<'_, T>,
    wi: usize,
    open: &mut impl Open,
    hist: &mut H,
    events: &mut H::Events,
) -> Found<T, WallTouch<T>> {
    let wall = WALLS[wi];
    let (touching, cw) = c.geometry.contact_lanes(wall, b.x, c.r, &c.frame);
    let Some(open_bits) = end_untouched(touching, open, hist, events, ContactKind::BallWall, c.t, c.mass) else { return Ok(None) };
    let bad = cw.overlap.simd_gt(c.max_overlap) & touching;
    if bad.any() {
        let lane = first_lane(bad.bitmask());
        let overlap = cw.overlap.extract(lane);
        return Err(Failure { lane, ball: b.i, what: format!("overlap {overlap:.3e} m with the {wall:?} wall") });
    }
    let touch = wall_geometry(&cw, c.r, b.x, b.v, b.w, &c.frame);
    start_touching(touching, open_bits, open, hist, c.t, touch.v_rel.dot(&cw.normal));
    Ok(Some((touching, touch)))
}

/// What a ball-wall contact adds to the contact law's result `o`: the wall's work, and the
/// rolling torque on a ball of spin `w`.
#[inline(always)]
pub(crate) fn wall_extras<T: Lane, L>(c: &Contacts<'_, T, L>, w: &Vector3<T>, t: &WallTouch<T>, o: &ContactForces<T>) -> WallExtras<T> {
    let (torque, rolling_work) = c.rolling.wall(o.normal_spring, w, c.frame.spin);
    WallExtras { work: [wall_work(t, o, c.rolling.dt), rolling_work], rolling: torque }
}

/// A ball-wall contact of one step after its geometry, in one go (the threaded and lanes
/// drivers; the serial one runs the same parts over all of a step's wall contacts at once):
/// the contact law on its history, the extras; and what the change of its k_t released
/// ([`Term::ShearStiffness`]; 0, and not computed, for a law of constant k_t).
#[inline(always)]
pub(crate) fn wall_law<T: Lane, L: LawIn<T>, H: History<T>>(
    c: &Contacts<'_, T, L>,
    b: &Ball<'_, T>,
    wi: usize,
    touching: T::SimdBool,
    t: &WallTouch<T>,
    hist: &mut H,
) -> (ContactForces<T>, WallExtras<T>, T) {
    let (o, released) = contact_law(c.wall_law(wi), touching.bitmask(), hist, t.overlap, &t.normal, &t.v_rel, c.dt);
    (o, wall_extras(c, b.w, t, &o), released)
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
