//! The phases of one step, run serially or on a rayon pool with the same result bit for bit.
//!
//! 1. ball-ball contacts, over chunks of the pair list: forces, shear histories, finished
//!    contacts -> a list of active contacts per chunk;
//! 2. ball-wall contacts, over chunks of balls, likewise;
//! 3. serially: the contacts' forces into per-ball sums, pairs in list order then walls ball by
//!    ball (exactly the order in which the plain loop adds them);
//! 4. per ball: body forces, local damping, leapfrog;
//! 5. dashpot and rolling dissipation at the mid-step velocities, per contact;
//! 6. the energy sums, serially over the stored per-contact and per-ball terms in the plain
//!    loop's order.
//!
//! No floating-point sum is split between chunks: every sum is taken in one fixed order, so the
//! result does not depend on the number of chunks or threads at all.
//!
//! With one thread the same per-contact and per-ball kernels run in the fused loop of the plain
//! algorithm (contacts scatter their forces straight into per-ball sums as they are found, the
//! ball update runs in cache-sized blocks over flat components), which is cheaper; each ball
//! receives the same additions in the same order either way.

use crate::contact::{ContactForces, Lane, Law, LinearContactLaw, PairLaws, rolling_torque, splat};
use crate::energy::{Term, Terms};
use crate::impacts::{ContactHistory, ContactKind, ImpactEvent, ImpactStats};
use crate::integrator::local_damping_component;
use crate::kinematics::{BowlFrame, BowlState};
use crate::math::Vec3;
use crate::neighbors::{NeighborList, PairSlot};
use crate::walls::{Bowl, WALLS, Wall, WallContact};
use nalgebra::Vector3;
use rayon::prelude::*;
use simba::simd::{SimdBool, SimdValue};

/// The settings of one step.
#[derive(Clone, Copy, Debug)]
pub(crate) struct StepParams<L = LinearContactLaw> {
    pub dt: f64,
    pub t: f64,
    pub bowl: BowlState,
    pub geometry: Bowl,
    pub radius: f64,
    pub mass: f64,
    pub inertia: f64,
    pub max_overlap: f64,
    pub rolling_friction: f64,
    /// The contact laws of the run (ball-ball, ball-wall, ball-lid).
    pub laws: PairLaws<L>,
    pub gravity: f64,
    pub alpha: f64,
    pub drag_rate: f64,
    pub drag_factor: f64,
    pub charge_rate: f64,
}

impl<L> StepParams<L> {
    /// The law of a ball's contact with wall `wi` (an index into [`WALLS`]).
    #[inline(always)]
    pub fn wall_law(&self, wi: usize) -> &L {
        if wi == Wall::Lid as usize { &self.laws.ball_lid } else { &self.laws.ball_wall }
    }

    /// Whether air drag or charge damping act on the balls (the one place this is decided).
    #[inline(always)]
    pub fn has_body_forces(&self) -> bool {
        self.drag_factor > 0.0 || self.charge_rate > 0.0
    }

    /// What the rolling torque needs of the step's settings.
    #[inline(always)]
    pub fn rolling(&self) -> Rolling {
        let mu_r = self.rolling_friction;
        Rolling { mu_r, on: mu_r > 0.0, radius: self.radius, inertia: self.inertia, dt: self.dt }
    }
}

/// The rolling resistance of a step (`T` = f64, or one mill per lane): the CDT torque
/// ([`rolling_torque`]) of ball-ball and ball-wall contacts, where mu_r > 0 (`on`; for f64 a
/// bool). Where it is off the torque is zero, and the scatters add neither it nor the wall's
/// work against it (`on` is their mask), as a mill without rolling resistance does.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Rolling<T: Lane = f64> {
    pub mu_r: T,
    pub on: T::SimdBool,
    /// Ball radius [m] and moment of inertia [kg m^2] (a ball-ball contact's effective radius
    /// and reduced inertia are half of them).
    pub radius: T,
    pub inertia: T,
    pub dt: T,
}

impl<T: Lane> Rolling<T> {
    /// The rolling torque on ball a of a ball-ball contact with spring normal force
    /// `normal_spring`, spins `w_a` and `w_b`.
    #[inline(always)]
    pub fn pair(&self, normal_spring: T, w_a: &Vector3<T>, w_b: &Vector3<T>) -> Vector3<T> {
        if !self.on.any() {
            return Vector3::zeros();
        }
        let half = splat::<T>(0.5);
        rolling_torque(self.mu_r, half * self.radius, normal_spring, &(w_a - w_b), half * self.inertia, self.dt)
    }

    /// The rolling torque on a ball of spin `w` touching a wall of the bowl turning at `spin`
    /// (about z), and the wall's work against it this step.
    #[inline(always)]
    pub fn wall(&self, normal_spring: T, w: &Vector3<T>, spin: T) -> (Vector3<T>, T) {
        let zero = T::zero();
        if !self.on.any() {
            return (Vector3::zeros(), zero);
        }
        let omega_bowl = Vector3::new(zero, zero, spin);
        let torque = rolling_torque(self.mu_r, self.radius, normal_spring, &(w - omega_bowl), self.inertia, self.dt);
        // The wall turning at the bowl spin does work against the rolling torque.
        (torque, torque.dot(&omega_bowl) * self.dt)
    }
}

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

/// A ball-wall contact active in this step (phased path): its geometry, the contact law's
/// result, the extras of [`wall_finish`] and its dissipation.
#[derive(Clone, Copy, Debug, Default)]
struct WallContactOut {
    ball: u32,
    wall: u32,
    touch: WallTouch,
    law: ContactForces,
    extras: WallExtras,
    dissipation: [f64; 3],
}

/// What a ball-wall contact adds to the contact law's result.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct WallExtras<T: Lane = f64> {
    /// Work of the contact force and of the rolling torque on the ball, this step.
    pub work: [T; 2],
    pub rolling: Vector3<T>,
}

/// Per-ball energy terms of the update.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct BallTerms<T = f64> {
    gravity: T,
    local: T,
    drag: T,
    charge: T,
    body_work: T,
    /// |v_{n+1/2}|^2.
    speed2: T,
}

/// Aligned to two cache lines: the threads push into neighbouring chunks at once, and chunks
/// sharing a line would pass it to and fro at every push.
#[derive(Clone, Debug, Default)]
#[repr(align(128))]
struct Chunk<C> {
    contacts: Vec<C>,
    events: Vec<ImpactEvent>,
    /// First failure in the chunk: (ball, what).
    error: Option<(usize, String)>,
}

impl<C> Chunk<C> {
    fn clear(&mut self) {
        self.contacts.clear();
        self.events.clear();
        self.error = None;
    }

    /// Run `find` on the chunk's contact and event lists, keeping its failure (the first of
    /// the chunk: `find` stops there).
    fn fill(&mut self, find: impl FnOnce(&mut Vec<C>, &mut Vec<ImpactEvent>) -> Result<(), (usize, String)>) {
        if let Err(e) = find(&mut self.contacts, &mut self.events) {
            self.error = Some(e);
        }
    }
}

/// The first failure over the chunks, in chunk order (the plain loop's order).
fn first_failure<C>(chunks: &mut [Chunk<C>]) -> Result<(), (usize, String)> {
    chunks.iter_mut().find_map(|c| c.error.take()).map_or(Ok(()), Err)
}

/// Whether ball `x` needs its wall tests this step: a wall contact of it is open (and must be
/// seen to end), or it is close enough to touch a wall.
#[inline(always)]
fn needs_wall_tests<L: Law>(p: &StepParams<L>, x: &Vec3, open: u8) -> bool {
    open != 0 || p.geometry.may_touch(x, p.radius, &p.bowl)
}

/// Scratch space of the step, reused from step to step (nothing here grows with the steps).
#[derive(Clone, Debug, Default)]
pub(crate) struct Workspace {
    pair_chunks: Vec<Chunk<PairContact>>,
    wall_chunks: Vec<Chunk<WallContactOut>>,
    terms: Vec<BallTerms>,
    /// Forces and torques scattered from the contacts; serial path: the active contacts.
    force: Vec<Vec3>,
    torque: Vec<Vec3>,
    serial: Chunk<PairContact>,
    /// Serial path: the impact events of the wall contacts that ended.
    wall_events: Vec<ImpactEvent>,
    /// Serial path: the ball update's scratch; threaded path: one per chunk of balls.
    body: BodyScratch,
    body_chunks: Vec<BodyScratch>,
    /// Serial path: the wall contacts of the step ((ball, wall), geometry), their shear springs,
    /// their contact-law results and the extras of [`wall_finish`].
    touches: Vec<((u32, u32), WallTouch)>,
    shears: Vec<Vec3>,
    laws: Vec<ContactForces>,
    extras: Vec<WallExtras>,
    /// Mid-step velocities and spins.
    pub v_mid: Vec<Vec3>,
    pub w_mid: Vec<Vec3>,
}

impl Workspace {
    /// Heap bytes in use now.
    pub fn heap_bytes(&self) -> usize {
        let chunk_bytes = |c: &Chunk<PairContact>| {
            c.contacts.capacity() * std::mem::size_of::<PairContact>() + c.events.capacity() * std::mem::size_of::<ImpactEvent>()
        };
        let wall_bytes = |c: &Chunk<WallContactOut>| {
            c.contacts.capacity() * std::mem::size_of::<WallContactOut>() + c.events.capacity() * std::mem::size_of::<ImpactEvent>()
        };
        self.pair_chunks.iter().map(chunk_bytes).sum::<usize>()
            + self.wall_chunks.iter().map(wall_bytes).sum::<usize>()
            + self.terms.capacity() * std::mem::size_of::<BallTerms>()
            + (self.force.capacity() + self.torque.capacity()) * std::mem::size_of::<Vec3>()
            + chunk_bytes(&self.serial)
            + self.wall_events.capacity() * std::mem::size_of::<ImpactEvent>()
            + (self.v_mid.capacity() + self.w_mid.capacity()) * std::mem::size_of::<Vec3>()
            + self.body.heap_bytes()
            + self.body_chunks.iter().map(BodyScratch::heap_bytes).sum::<usize>()
            + self.touches.capacity() * std::mem::size_of::<((u32, u32), WallTouch)>()
            + self.shears.capacity() * std::mem::size_of::<Vec3>()
            + self.laws.capacity() * std::mem::size_of::<ContactForces>()
            + self.extras.capacity() * std::mem::size_of::<WallExtras>()
    }
}

/// Mutable state the step advances.
pub(crate) struct Balls<'a> {
    pub x: &'a mut [Vec3],
    pub v: &'a mut [Vec3],
    pub w: &'a mut [Vec3],
    pub neighbors: &'a mut NeighborList,
    pub wall_history: &'a mut [ContactHistory],
    /// Per ball, bit k set when `wall_history[3 i + k]` is active (a compact copy of the flags,
    /// so that balls away from the walls cost one byte here instead of three histories).
    pub wall_open: &'a mut [u8],
    pub impacts: &'a mut ImpactStats,
}

/// Run `f` on every view, serially in order, or on the pool.
fn drive<V: Send>(pool: Option<&rayon::ThreadPool>, views: impl Iterator<Item = V>, f: impl Fn(usize, V) + Sync + Send) {
    match pool {
        None => views.enumerate().for_each(|(c, v)| f(c, v)),
        Some(pool) => {
            let views: Vec<V> = views.collect();
            pool.install(|| views.into_par_iter().enumerate().for_each(|(c, v)| f(c, v)));
        }
    }
}

pub(crate) fn start_contact(hist: &mut ContactHistory, t: f64, approach_speed: f64) {
    *hist = ContactHistory { active: true, t_start: t, approach_speed, ..ContactHistory::default() };
}

/// End a contact: its impact event (if it began and ended while milling), history cleared.
pub(crate) fn end_contact(events: &mut Vec<ImpactEvent>, hist: &mut ContactHistory, kind: ContactKind, t: f64, reduced_mass: f64) {
    if t >= 0.0 && hist.t_start >= 0.0 {
        let v = hist.approach_speed.max(0.0);
        events.push(ImpactEvent {
            kind,
            t_start: hist.t_start,
            duration: t - hist.t_start,
            approach_speed: v,
            impact_energy: 0.5 * reduced_mass * v * v,
            peak_force: hist.peak_force,
            dissipated: hist.dissipated,
        });
    }
    *hist = ContactHistory::default();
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
/// a × b, the operations of nalgebra's `cross` in its order (so the bits are its own), forced
/// inline: the lanes' AVX2 copy then keeps it in AVX registers (nalgebra's is left out of
/// line there, and its AVX operations become calls).
#[inline(always)]
pub(crate) fn cross<T: Lane>(a: &Vector3<T>, b: &Vector3<T>) -> Vector3<T> {
    Vector3::new(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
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
    p: &StepParams<L>,
    x: &[Vec3],
    v: &[Vec3],
    w: &[Vec3],
    slot: &mut PairSlot,
    hist: &mut ContactHistory,
    events: &mut Vec<ImpactEvent>,
) -> Result<Option<PairTouch>, (usize, String)> {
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
    p: &StepParams<L>,
    w: &[Vec3],
    slot: &PairSlot,
    k: usize,
    t: &PairTouch,
    o: &ContactForces,
    hist: &mut ContactHistory,
) -> PairContact {
    let (i, j) = (slot.i as usize, slot.j as usize);
    hist.peak_force = hist.peak_force.max(o.normal_total);
    hist.dissipated += o.friction;
    pair_record(&p.rolling(), k, i, j, t, o, &w[i], &w[j])
}

/// The record of ball-ball contact `slot` (balls `a` < `b`, spins `w_a`, `w_b`) after the
/// contact law `o`, with its rolling torque (over f64 or lanes).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn pair_record<T: Lane>(
    rolling: &Rolling<T>,
    slot: usize,
    a: usize,
    b: usize,
    t: &PairTouch<T>,
    o: &ContactForces<T>,
    w_a: &Vector3<T>,
    w_b: &Vector3<T>,
) -> PairContact<T> {
    let zero = T::zero();
    PairContact {
        slot: slot as u32,
        a: a as u32,
        b: b as u32,
        lever_a: t.lever_a,
        lever_b: t.lever_b,
        force: o.force,
        rolling: rolling.pair(o.normal_spring, w_a, w_b),
        dashpot_normal: o.dashpot_normal,
        dashpot_shear: o.dashpot_shear,
        friction: o.friction,
        strain: o.strain_energy,
        dissipation: [zero; 3],
    }
}

/// One listed pair in one step: its contact, or `None` when the balls do not touch.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn pair_contact<L: Law>(
    p: &StepParams<L>,
    x: &[Vec3],
    v: &[Vec3],
    w: &[Vec3],
    slot: &mut PairSlot,
    hist: &mut ContactHistory,
    k: usize,
    events: &mut Vec<ImpactEvent>,
) -> Result<Option<PairContact>, (usize, String)> {
    let Some(t) = pair_touch(p, x, v, w, slot, hist, events)? else { return Ok(None) };
    let o = p.laws.ball_ball.apply(&mut hist.shear, t.overlap, &t.normal, &t.v_rel, p.dt);
    Ok(Some(pair_finish(p, w, slot, k, &t, &o, hist)))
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
#[allow(clippy::too_many_arguments)]
fn wall_touch<L: Law>(
    p: &StepParams<L>,
    x: &[Vec3],
    v: &[Vec3],
    w: &[Vec3],
    i: usize,
    wi: usize,
    hist: &mut ContactHistory,
    open: &mut u8,
    events: &mut Vec<ImpactEvent>,
) -> Result<Option<WallTouch>, (usize, String)> {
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
fn wall_finish<L: Law>(p: &StepParams<L>, w: &[Vec3], i: usize, t: &WallTouch, o: &ContactForces, hist: &mut ContactHistory) -> WallExtras {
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

/// One ball-wall contact of one step, or `None` when the ball does not touch the wall.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn wall_contact<L: Law>(
    p: &StepParams<L>,
    x: &[Vec3],
    v: &[Vec3],
    w: &[Vec3],
    i: usize,
    wi: usize,
    hist: &mut ContactHistory,
    open: &mut u8,
    events: &mut Vec<ImpactEvent>,
) -> Result<Option<WallContactOut>, (usize, String)> {
    let Some(touch) = wall_touch(p, x, v, w, i, wi, hist, open, events)? else { return Ok(None) };
    let law = p.wall_law(wi).apply(&mut hist.shear, touch.overlap, &touch.normal, &touch.v_rel, p.dt);
    let extras = wall_finish(p, w, i, &touch, &law, hist);
    Ok(Some(WallContactOut { ball: i as u32, wall: wi as u32, touch, law, extras, dissipation: [0.0; 3] }))
}

/// Scratch of the ball update (one block of balls), reused from step to step.
#[derive(Clone, Debug, Default)]
pub(crate) struct BodyScratch<T: Lane = f64> {
    /// Local damping force and torque of each ball this step.
    f_local: Vec<Vector3<T>>,
    q_local: Vec<Vector3<T>>,
    /// Air drag and charge damping forces, and the medium's velocity at each ball (used only
    /// when those body forces are on).
    drag: Vec<Vector3<T>>,
    charge: Vec<Vector3<T>>,
    medium: Vec<Vector3<T>>,
}

impl<T: Lane> BodyScratch<T> {
    pub(crate) fn heap_bytes(&self) -> usize {
        let b = [&self.f_local, &self.q_local, &self.drag, &self.charge, &self.medium];
        b.iter().map(|v| v.capacity()).sum::<usize>() * std::mem::size_of::<Vector3<T>>()
    }
}

/// The x, y, z components of a slice of vectors as one flat slice.
#[inline(always)]
fn components<T: Lane>(v: &[Vector3<T>]) -> &[T] {
    // SAFETY: Vector3<T> is a #[repr(C)] matrix over a #[repr(transparent)] [[T; 3]; 1]: three
    // T in a row, without padding, at T's alignment (what bytemuck::cast_slice checks for f64).
    unsafe { std::slice::from_raw_parts(v.as_ptr().cast::<T>(), 3 * v.len()) }
}

#[inline(always)]
fn components_mut<T: Lane>(v: &mut [Vector3<T>]) -> &mut [T] {
    // SAFETY: as in `components`; the borrow of `v` is carried over.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr().cast::<T>(), 3 * v.len()) }
}

/// Local damping and the leapfrog kick of one component, over flat components, which the
/// compiler vectorises: v_{n+1/2} = v_{n-1/2} + (f + f_local) dt / m ([`local_damping_component`],
/// the operations of [`crate::integrator::kick`] in its order).
#[inline(always)]
fn kick_components<T: Lane>(f: &[T], v: &mut [T], v_mid: &mut [T], f_local: &mut [T], scale: T, alpha: T) {
    // Equal lengths made plain to the compiler: no bounds checks, one vectorised loop.
    let n = f.len();
    let (v, v_mid, f_local) = (&mut v[..n], &mut v_mid[..n], &mut f_local[..n]);
    let half = splat::<T>(0.5);
    for c in 0..n {
        let damping = local_damping_component(f[c], v[c], alpha);
        let v_new = v[c] + (f[c] + damping) * scale;
        f_local[c] = damping;
        v_mid[c] = (v[c] + v_new) * half;
        v[c] = v_new;
    }
}

/// Balls per block of the update: a block's vectors stay in the L1 cache through all of its
/// passes (with the whole charge in one block, large charges would stream every array from
/// memory once per pass).
const BLOCK: usize = 64;

/// The per-ball slices of a run of balls: contact force and torque sums (weight included; the
/// update adds the body forces), state, mid-step velocities and the energy terms it writes.
pub(crate) struct BallRun<'a, T: Lane = f64> {
    pub force: &'a mut [Vector3<T>],
    pub torque: &'a mut [Vector3<T>],
    pub x: &'a mut [Vector3<T>],
    pub v: &'a mut [Vector3<T>],
    pub w: &'a mut [Vector3<T>],
    pub v_mid: &'a mut [Vector3<T>],
    pub w_mid: &'a mut [Vector3<T>],
    pub terms: &'a mut [BallTerms<T>],
}

/// What the ball update needs of the step's settings (`T` = f64, or one mill per lane).
#[derive(Clone, Copy, Debug)]
pub(crate) struct BodyParams<T: Lane = f64> {
    pub dt: T,
    /// m g [N], for gravity's work.
    pub weight: T,
    /// PFC local damping alpha.
    pub alpha: T,
    /// dt / m and dt / I.
    pub kick_v: T,
    pub kick_w: T,
    /// Drag on the spins, rate x inertia [N m s] (settle only), and whether any lane has it.
    pub spin_drag: T,
    pub has_spin_drag: bool,
    /// Air drag factor and charge damping rate x mass, the lanes that have either
    /// (`body_forces`; for f64 a bool), and whether any lane has them.
    pub drag_factor: T,
    pub charge_rate: T,
    pub body_forces: T::SimdBool,
    pub has_body_forces: bool,
    pub bowl: BowlFrame<T>,
}

impl BodyParams {
    /// The ball update's settings of one mill's step.
    #[inline(always)]
    pub(crate) fn of<L: Law>(p: &StepParams<L>) -> Self {
        Self {
            dt: p.dt,
            weight: p.mass * p.gravity,
            alpha: p.alpha,
            kick_v: (1.0 / p.mass) * p.dt,
            kick_w: (1.0 / p.inertia) * p.dt,
            spin_drag: p.drag_rate * p.inertia,
            has_spin_drag: p.drag_rate > 0.0,
            drag_factor: p.drag_factor,
            charge_rate: p.charge_rate,
            body_forces: p.has_body_forces(),
            has_body_forces: p.has_body_forces(),
            bowl: p.bowl.frame(),
        }
    }
}

/// The ball update, the one every step calls (serially over all balls, on the pool over chunks
/// of balls, over the lanes of a batch): body forces, local damping, kick and drift, in blocks of
/// [`BLOCK`] balls in ball order, each ball's energy terms written to `terms` (summed by
/// [`add_ball_terms`]). Returns the first ball (index in the run) whose velocity or spin is not
/// finite (in some lane).
#[inline(always)]
pub(crate) fn advance_balls<T: Lane>(p: &BodyParams<T>, run: BallRun<'_, T>, scratch: &mut BodyScratch<T>) -> Result<(), usize> {
    let BallRun { force, torque, x, v, w, v_mid, w_mid, terms } = run;
    let n = x.len();
    let block_len = n.min(BLOCK);
    for buffer in [&mut scratch.f_local, &mut scratch.q_local] {
        buffer.resize(block_len, Vector3::zeros());
    }
    if p.has_body_forces {
        for buffer in [&mut scratch.drag, &mut scratch.charge, &mut scratch.medium] {
            buffer.resize(block_len, Vector3::zeros());
        }
    }
    for start in (0..n).step_by(BLOCK) {
        let r = start..(start + BLOCK).min(n);
        let block = BallRun {
            force: &mut force[r.clone()],
            torque: &mut torque[r.clone()],
            x: &mut x[r.clone()],
            v: &mut v[r.clone()],
            w: &mut w[r.clone()],
            v_mid: &mut v_mid[r.clone()],
            w_mid: &mut w_mid[r.clone()],
            terms: &mut terms[r.clone()],
        };
        advance_block(p, block, scratch).map_err(|k| start + k)?;
    }
    Ok(())
}

/// One block: body forces per ball, then local damping, kick and drift over the flat
/// components of the block, then the per-ball energy terms. In lanes the body forces are
/// added in the lanes that have them only (a select: the others' sums keep their bits, as a
/// mill without body forces does not touch them), and so are their energy terms
/// ([`add_ball_energy`]).
#[inline(always)]
fn advance_block<T: Lane>(p: &BodyParams<T>, b: BallRun<'_, T>, scratch: &mut BodyScratch<T>) -> Result<(), usize> {
    let BallRun { force, torque, x, v, w, v_mid, w_mid, terms } = b;
    let n = x.len();
    let body_forces = p.has_body_forces;
    let f_local = &mut scratch.f_local[..n];
    let q_local = &mut scratch.q_local[..n];
    if body_forces {
        let (drag, charge, medium) = (&mut scratch.drag[..n], &mut scratch.charge[..n], &mut scratch.medium[..n]);
        for i in 0..n {
            medium[i] = p.bowl.point_velocity(&x[i]);
            let u = v[i] - medium[i];
            drag[i] = u * (-p.drag_factor * u.norm());
            charge[i] = u * (-p.charge_rate);
            add3_where(&mut force[i], p.body_forces, &(drag[i] + charge[i]));
        }
    }
    if p.has_spin_drag {
        let rate = p.spin_drag;
        for (q, &w) in components_mut(torque).iter_mut().zip(components(w)) {
            *q -= w * rate;
        }
    }
    kick_components(components(force), components_mut(v), components_mut(v_mid), components_mut(f_local), p.kick_v, p.alpha);
    kick_components(components(torque), components_mut(w), components_mut(w_mid), components_mut(q_local), p.kick_w, p.alpha);
    let (xc, vc) = (components_mut(x), components(v));
    let vc = &vc[..xc.len()];
    for c in 0..xc.len() {
        xc[c] += vc[c] * p.dt;
    }
    let infinity = splat::<T>(f64::INFINITY);
    for i in 0..n {
        let speed2 = v[i].norm_squared();
        // |s| < infinity is s.is_finite(), lane by lane.
        if !(speed2 + w[i].norm_squared()).simd_abs().simd_lt(infinity).all() {
            return Err(i);
        }
        let (vm, wm) = (v_mid[i], w_mid[i]);
        let zero = T::zero();
        let mut term = BallTerms {
            gravity: p.weight * vm.z * p.dt,
            local: (f_local[i].dot(&vm) + q_local[i].dot(&wm)) * p.dt,
            speed2,
            drag: zero,
            charge: zero,
            body_work: zero,
        };
        if body_forces {
            let relative = vm - scratch.medium[i];
            term.drag = scratch.drag[i].dot(&relative) * p.dt;
            term.charge = scratch.charge[i].dot(&relative) * p.dt;
            term.body_work = (scratch.drag[i] + scratch.charge[i]).dot(&scratch.medium[i]) * p.dt;
        }
        terms[i] = term;
    }
    Ok(())
}

/// The balls' energy terms into the step's sums, in ball order, and the largest speed.
fn add_ball_terms<L: Law>(p: &StepParams<L>, terms: &[BallTerms], sums: &mut StepSums) {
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
fn add3_where<T: Lane>(acc: &mut Vector3<T>, mask: T::SimdBool, x: &Vector3<T>) {
    *acc = (*acc + x).select(mask, *acc);
}

/// `acc -= x` for vectors, in the lanes of `mask`.
#[inline(always)]
fn sub3_where<T: Lane>(acc: &mut Vector3<T>, mask: T::SimdBool, x: &Vector3<T>) {
    *acc = (*acc - x).select(mask, *acc);
}

/// Add a ball-ball contact's force and torques to its balls' sums, and its slip and strain
/// energy to the step's sums (in the lanes of `mask`; the rolling torque in those of `mask`
/// and `rolling`, [`Rolling::on`]).
#[inline(always)]
pub(crate) fn scatter_pair<T: Lane>(
    pc: &PairContact<T>,
    mask: T::SimdBool,
    force: &mut [Vector3<T>],
    torque: &mut [Vector3<T>],
    rolling: T::SimdBool,
    sums: &mut StepSums<T>,
) {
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

/// Add a ball-wall contact's force and torque to its ball's sums, and its slip and strain
/// energy and the wall's work to the step's sums (in the lanes of `mask`; the rolling torque
/// and the wall's work against it in those of `mask` and `rolling`, [`Rolling::on`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn scatter_wall<T: Lane>(
    i: usize,
    mask: T::SimdBool,
    t: &WallTouch<T>,
    o: &ContactForces<T>,
    e: &WallExtras<T>,
    force: &mut [Vector3<T>],
    torque: &mut [Vector3<T>],
    rolling: T::SimdBool,
    sums: &mut StepSums<T>,
) {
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

const NOT_FINITE: &str = "velocity is not finite: dt too large for the stiffness, or a bad setting";

/// Dashpot and rolling dissipation of a ball-ball contact at the mid-step velocities.
#[inline(always)]
pub(crate) fn pair_dissipation<T: Lane>(pc: &PairContact<T>, v_mid: &[Vector3<T>], w_mid: &[Vector3<T>], dt: T) -> [T; 3] {
    let (a, b) = (pc.a as usize, pc.b as usize);
    let va = v_mid[a] + cross(&w_mid[a], &pc.lever_a);
    let vb = v_mid[b] + cross(&w_mid[b], &pc.lever_b);
    let v_rel = va - vb;
    let e_n = -pc.dashpot_normal.dot(&v_rel) * dt;
    let e_s = -pc.dashpot_shear.dot(&v_rel) * dt;
    let e_r = -pc.rolling.dot(&(w_mid[a] - w_mid[b])) * dt;
    [e_n, e_s, e_r]
}

/// Dashpot and rolling dissipation of ball `a`'s wall contact at the mid-step velocities.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn wall_dissipation<T: Lane>(
    a: usize,
    t: &WallTouch<T>,
    dashpot_normal: &Vector3<T>,
    dashpot_shear: &Vector3<T>,
    rolling: &Vector3<T>,
    v_mid: &[Vector3<T>],
    w_mid: &[Vector3<T>],
    omega_bowl: &Vector3<T>,
    dt: T,
) -> [T; 3] {
    let va = v_mid[a] + cross(&w_mid[a], &t.lever_a);
    let v_rel = va - t.wall_velocity;
    let e_n = -dashpot_normal.dot(&v_rel) * dt;
    let e_s = -dashpot_shear.dot(&v_rel) * dt;
    let e_r = -rolling.dot(&(w_mid[a] - omega_bowl)) * dt;
    [e_n, e_s, e_r]
}

/// The step's dissipation of one contact into the sums, in the lanes of `mask`.
#[inline(always)]
pub(crate) fn add_dissipation<T: Lane>(sums: &mut StepSums<T>, mask: T::SimdBool, [e_n, e_s, e_r]: [T; 3]) {
    add_where(&mut sums.energy[Term::ViscousNormal], mask, e_n);
    add_where(&mut sums.energy[Term::ViscousShear], mask, e_s);
    add_where(&mut sums.energy[Term::Rolling], mask, e_r);
}

/// One step; `chunks` = 1 runs the fused serial loop, more share the phases on the pool. On
/// failure returns (ball, what) of the first failure in the plain loop's order (the state is
/// then not to be continued).
pub(crate) fn step<L: Law>(
    p: &StepParams<L>,
    s: Balls<'_>,
    ws: &mut Workspace,
    pool: Option<&rayon::ThreadPool>,
    chunks: usize,
) -> Result<StepSums, (usize, String)> {
    match pool {
        Some(pool) if chunks > 1 => step_phased(p, s, ws, pool, chunks),
        _ => step_fused(p, s, ws),
    }
}

/// Whether the serial step may use AVX2 where the CPU has it (default: yes). The AVX2 copy is
/// the same code compiled for wider registers: no fused multiply-add, the same operations in
/// the same order, so the results are bit-identical either way (tested); turning it off only
/// serves that test and comparisons of speed.
static AVX2_ALLOWED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);

/// Allow or forbid the AVX2 copy of the serial step (process-wide).
pub fn allow_avx2(allowed: bool) {
    AVX2_ALLOWED.store(allowed, std::sync::atomic::Ordering::Relaxed);
}

/// Whether the serial step runs its AVX2 copy now.
pub fn uses_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        AVX2_ALLOWED.load(std::sync::atomic::Ordering::Relaxed) && std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The plain loop, dispatched to the AVX2 copy when the CPU has it.
fn step_fused<L: Law>(p: &StepParams<L>, s: Balls<'_>, ws: &mut Workspace) -> Result<StepSums, (usize, String)> {
    #[cfg(target_arch = "x86_64")]
    if uses_avx2() {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { step_fused_avx2(p, s, ws) };
    }
    fused_loop(p, s, ws)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn step_fused_avx2<L: Law>(p: &StepParams<L>, s: Balls<'_>, ws: &mut Workspace) -> Result<StepSums, (usize, String)> {
    fused_loop(p, s, ws)
}

/// The plain loop: contacts scatter into per-ball force and torque sums as they are found.
#[inline(always)]
fn fused_loop<L: Law>(p: &StepParams<L>, s: Balls<'_>, ws: &mut Workspace) -> Result<StepSums, (usize, String)> {
    let n = s.x.len();
    let Workspace { force, torque, serial, wall_events, v_mid, w_mid, body, touches, shears, laws, extras, terms, .. } = ws;
    touches.clear();
    shears.clear();
    serial.clear();
    wall_events.clear();
    let weight = Vec3::new(0.0, 0.0, -p.mass * p.gravity);
    force.clear();
    force.resize(n, weight);
    torque.clear();
    torque.resize(n, Vec3::zeros());
    v_mid.resize(n, Vec3::zeros());
    w_mid.resize(n, Vec3::zeros());
    let mu_r = p.rolling_friction;
    let mut sums = StepSums::default();
    {
        let (x, v, w): (&[Vec3], &[Vec3], &[Vec3]) = (s.x, s.v, s.w);
        let list = &mut *s.neighbors;
        for (k, (slot, hist)) in list.pairs.iter_mut().zip(list.histories.iter_mut()).enumerate() {
            let Some(pc) = pair_contact(p, x, v, w, slot, hist, k, &mut serial.events)? else { continue };
            scatter_pair(&pc, true, force, torque, mu_r > 0.0, &mut sums);
            serial.contacts.push(pc);
        }
        let balls = s.wall_history[..3 * n].as_chunks_mut::<3>().0.iter_mut().zip(&mut s.wall_open[..n]).zip(x);
        for (i, ((hists, open), xi)) in balls.enumerate() {
            if !needs_wall_tests(p, xi, *open) {
                continue;
            }
            for (wi, hist) in hists.iter_mut().enumerate() {
                let Some(t) = wall_touch(p, x, v, w, i, wi, hist, open, wall_events)? else { continue };
                touches.push(((i as u32, wi as u32), t));
                shears.push(hist.shear);
            }
        }
        // The contact law over all wall contacts of the step in one loop without branches
        // between contacts, which keeps several in flight at once; then the contacts in order.
        laws.clear();
        laws.extend(
            touches
                .iter()
                .zip(shears.iter_mut())
                .map(|(((_, wi), t), shear)| p.wall_law(*wi as usize).apply(shear, t.overlap, &t.normal, &t.v_rel, p.dt)),
        );
        extras.clear();
        for ((((i, wi), t), shear), o) in touches.iter().zip(shears.iter()).zip(laws.iter()) {
            let (i, wi) = (*i as usize, *wi as usize);
            let hist = &mut s.wall_history[3 * i + wi];
            hist.shear = *shear;
            let e = wall_finish(p, w, i, t, o, hist);
            scatter_wall(i, true, t, o, &e, force, torque, mu_r > 0.0, &mut sums);
            extras.push(e);
        }
    }
    terms.resize(n, BallTerms::default());
    let run = BallRun { force, torque, x: &mut s.x[..n], v: &mut s.v[..n], w: &mut s.w[..n], v_mid, w_mid, terms };
    advance_balls(&BodyParams::of(p), run, body).map_err(|i| (i, NOT_FINITE.to_string()))?;
    add_ball_terms(p, terms, &mut sums);
    let omega_bowl = Vec3::new(0.0, 0.0, p.bowl.spin);
    for pc in &serial.contacts {
        let [e_n, e_s, e_r] = pair_dissipation(pc, v_mid, w_mid, p.dt);
        sums.energy[Term::ViscousNormal] += e_n;
        sums.energy[Term::ViscousShear] += e_s;
        sums.energy[Term::Rolling] += e_r;
        s.neighbors.histories[pc.slot as usize].dissipated += e_n + e_s + e_r;
    }
    for ((((i, wi), t), o), e) in touches.iter().zip(laws.iter()).zip(extras.iter()) {
        let (i, wi) = (*i as usize, *wi as usize);
        let [e_n, e_s, e_r] = wall_dissipation(i, t, &o.dashpot_normal, &o.dashpot_shear, &e.rolling, v_mid, w_mid, &omega_bowl, p.dt);
        sums.energy[Term::ViscousNormal] += e_n;
        sums.energy[Term::ViscousShear] += e_s;
        sums.energy[Term::Rolling] += e_r;
        s.wall_history[3 * i + wi].dissipated += e_n + e_s + e_r;
    }
    serial.events.iter().chain(wall_events.iter()).for_each(|e| s.impacts.record(*e));
    Ok(sums)
}

/// The phases on the pool, each over chunks of pairs or balls.
fn step_phased<L: Law>(
    p: &StepParams<L>,
    s: Balls<'_>,
    ws: &mut Workspace,
    pool: &rayon::ThreadPool,
    chunks: usize,
) -> Result<StepSums, (usize, String)> {
    let pool = Some(pool);
    let n = s.x.len();
    let n_pairs = s.neighbors.pairs.len();
    let pair_len = n_pairs.div_ceil(chunks).max(1);
    let ball_len = n.div_ceil(chunks).max(1);
    let Workspace { pair_chunks, wall_chunks, terms, force, torque, v_mid, w_mid, body_chunks, .. } = ws;
    pair_chunks.resize_with(chunks, Default::default);
    wall_chunks.resize_with(chunks, Default::default);
    pair_chunks.iter_mut().for_each(Chunk::clear);
    wall_chunks.iter_mut().for_each(Chunk::clear);
    terms.resize(n, BallTerms::default());
    v_mid.resize(n, Vec3::zeros());
    w_mid.resize(n, Vec3::zeros());
    let (x, v, w): (&[Vec3], &[Vec3], &[Vec3]) = (s.x, s.v, s.w);
    let mu_r = p.rolling_friction;

    // 1. Ball-ball contacts.
    let list = &mut *s.neighbors;
    let views = list.pairs.chunks_mut(pair_len).zip(list.histories.chunks_mut(pair_len)).zip(pair_chunks.iter_mut());
    type PairView<'v> = ((&'v mut [PairSlot], &'v mut [ContactHistory]), &'v mut Chunk<PairContact>);
    drive(pool, views, |c, ((slots, hists), out): PairView<'_>| {
        let base = c * pair_len;
        out.fill(|contacts, events| {
            for (k, (slot, hist)) in slots.iter_mut().zip(hists.iter_mut()).enumerate() {
                contacts.extend(pair_contact(p, x, v, w, slot, hist, base + k, events)?);
            }
            Ok(())
        });
    });
    first_failure(pair_chunks)?;

    // 2. Ball-wall contacts.
    let views = s.wall_history.chunks_mut(3 * ball_len).zip(s.wall_open.chunks_mut(ball_len)).zip(wall_chunks.iter_mut());
    type WallView<'v> = ((&'v mut [ContactHistory], &'v mut [u8]), &'v mut Chunk<WallContactOut>);
    drive(pool, views, |c, ((hists, open), out): WallView<'_>| {
        let base = c * ball_len;
        out.fill(|contacts, events| {
            for (k, (hists, open)) in hists.as_chunks_mut::<3>().0.iter_mut().zip(open.iter_mut()).enumerate() {
                if !needs_wall_tests(p, &x[base + k], *open) {
                    continue;
                }
                for (wi, hist) in hists.iter_mut().enumerate() {
                    contacts.extend(wall_contact(p, x, v, w, base + k, wi, hist, open, events)?);
                }
            }
            Ok(())
        });
    });
    first_failure(wall_chunks)?;

    // 3. The contacts' forces into per-ball sums, serially in the plain loop's order (pairs in
    //    list order, then walls ball by ball): cheap next to finding them.
    let mut sums = StepSums::default();
    force.clear();
    force.resize(n, Vec3::new(0.0, 0.0, -p.mass * p.gravity));
    torque.clear();
    torque.resize(n, Vec3::zeros());
    for pc in pair_chunks.iter().flat_map(|c| &c.contacts) {
        scatter_pair(pc, true, force, torque, mu_r > 0.0, &mut sums);
    }
    for wc in wall_chunks.iter().flat_map(|c| &c.contacts) {
        scatter_wall(wc.ball as usize, true, &wc.touch, &wc.law, &wc.extras, force, torque, mu_r > 0.0, &mut sums);
    }

    // 4. The ball update over chunks of balls.
    body_chunks.resize_with(chunks, Default::default);
    let views = force
        .chunks_mut(ball_len)
        .zip(torque.chunks_mut(ball_len))
        .zip(s.x.chunks_mut(ball_len))
        .zip(s.v.chunks_mut(ball_len))
        .zip(s.w.chunks_mut(ball_len))
        .zip(v_mid.chunks_mut(ball_len))
        .zip(w_mid.chunks_mut(ball_len))
        .zip(terms.chunks_mut(ball_len))
        .zip(body_chunks.iter_mut());
    let first_failure = std::sync::Mutex::new(None::<usize>);
    let body_params = BodyParams::of(p);
    drive(pool, views, |c, ((((((((force, torque), x), v), w), v_mid), w_mid), terms), scratch)| {
        let run = BallRun { force, torque, x, v, w, v_mid, w_mid, terms };
        if let Err(k) = advance_balls(&body_params, run, scratch) {
            let i = c * ball_len + k;
            let mut first = first_failure.lock().unwrap_or_else(|e| e.into_inner());
            if first.is_none_or(|b| i < b) {
                *first = Some(i);
            }
        }
    });
    if let Some(i) = first_failure.into_inner().unwrap_or_else(|e| e.into_inner()) {
        return Err((i, NOT_FINITE.to_string()));
    }

    // 5. Dashpot and rolling dissipation at the mid-step velocities.
    let (v_mid, w_mid): (&[Vec3], &[Vec3]) = (v_mid, w_mid);
    let omega_bowl = Vec3::new(0.0, 0.0, p.bowl.spin);
    let views = s.neighbors.histories.chunks_mut(pair_len).zip(pair_chunks.iter_mut());
    drive(pool, views, |c, (hists, out): (&mut [ContactHistory], &mut Chunk<PairContact>)| {
        let base = c * pair_len;
        for pc in out.contacts.iter_mut() {
            pc.dissipation = pair_dissipation(pc, v_mid, w_mid, p.dt);
            let [e_n, e_s, e_r] = pc.dissipation;
            hists[pc.slot as usize - base].dissipated += e_n + e_s + e_r;
        }
    });
    let views = s.wall_history.chunks_mut(3 * ball_len).zip(wall_chunks.iter_mut());
    drive(pool, views, |c, (hists, out): (&mut [ContactHistory], &mut Chunk<WallContactOut>)| {
        let base = 3 * c * ball_len;
        for wc in out.contacts.iter_mut() {
            wc.dissipation = wall_dissipation(
                wc.ball as usize,
                &wc.touch,
                &wc.law.dashpot_normal,
                &wc.law.dashpot_shear,
                &wc.extras.rolling,
                v_mid,
                w_mid,
                &omega_bowl,
                p.dt,
            );
            let [e_n, e_s, e_r] = wc.dissipation;
            hists[3 * wc.ball as usize + wc.wall as usize - base].dissipated += e_n + e_s + e_r;
        }
    });

    // 6. The remaining sums, in the plain loop's order: balls, then pairs and walls; events likewise.
    add_ball_terms(p, terms, &mut sums);
    let mut add_dissipation = |[e_n, e_s, e_r]: [f64; 3]| {
        sums.energy[Term::ViscousNormal] += e_n;
        sums.energy[Term::ViscousShear] += e_s;
        sums.energy[Term::Rolling] += e_r;
    };
    for chunk in pair_chunks.iter() {
        chunk.contacts.iter().for_each(|pc| add_dissipation(pc.dissipation));
    }
    for chunk in wall_chunks.iter() {
        chunk.contacts.iter().for_each(|wc| add_dissipation(wc.dissipation));
    }
    for chunk in pair_chunks.iter() {
        chunk.events.iter().for_each(|e| s.impacts.record(*e));
    }
    for chunk in wall_chunks.iter() {
        chunk.events.iter().for_each(|e| s.impacts.record(*e));
    }
    Ok(sums)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::DashpotMode;

    const G: f64 = 9.81;
    const M: f64 = 2.0;
    const DT: f64 = 1e-3;

    fn params(alpha: f64, charge_rate: f64) -> StepParams {
        let law = LinearContactLaw::new(1e6, 1e6, 1e6, 1e6, 0.3, 0.0, 0.0, M, DashpotMode::Full);
        let still = BowlState { centre: Vec3::zeros(), velocity: Vec3::zeros(), spin: 0.0, angle: 0.0, disc_angle: 0.0 };
        StepParams {
            dt: DT,
            t: 0.0,
            bowl: still,
            geometry: Bowl { radius: 1.0, height: 1.0 },
            radius: 0.01,
            mass: M,
            inertia: 1e-4,
            max_overlap: 0.005,
            rolling_friction: 0.0,
            laws: PairLaws { ball_ball: law, ball_wall: law, ball_lid: law },
            gravity: G,
            alpha,
            drag_rate: 0.0,
            drag_factor: 0.0,
            charge_rate,
        }
    }

    /// Balls under their weight only, updated by `advance_balls`; returns (x, v, terms).
    fn update<L: Law>(p: &StepParams<L>, x0: &[Vec3], v0: &[Vec3]) -> (Vec<Vec3>, Vec<Vec3>, Vec<BallTerms>, Result<(), usize>) {
        let n = x0.len();
        let (mut x, mut v, mut w) = (x0.to_vec(), v0.to_vec(), vec![Vec3::zeros(); n]);
        let mut force = vec![Vec3::new(0.0, 0.0, -M * G); n];
        let mut torque = vec![Vec3::zeros(); n];
        let (mut v_mid, mut w_mid, mut terms) = (vec![Vec3::zeros(); n], vec![Vec3::zeros(); n], vec![BallTerms::default(); n]);
        let run = BallRun {
            force: &mut force,
            torque: &mut torque,
            x: &mut x,
            v: &mut v,
            w: &mut w,
            v_mid: &mut v_mid,
            w_mid: &mut w_mid,
            terms: &mut terms,
        };
        let out = advance_balls(&BodyParams::of(p), run, &mut BodyScratch::default());
        (x, v, terms, out)
    }

    #[test]
    fn a_rising_ball_is_kicked_damped_and_its_energy_booked() {
        // Weight -m g along z, v_z > 0: local damping adds -alpha m g, so v_z drops by
        // (1 + alpha) g dt; x and y components carry no force and keep their speed.
        let alpha = 0.4;
        let p = params(alpha, 0.0);
        let (x, v, terms, out) = update(&p, &[Vec3::new(0.1, 0.2, 0.3)], &[Vec3::new(1.0, -2.0, 3.0)]);
        out.unwrap();
        let vz = 3.0 - (1.0 + alpha) * G * DT;
        assert!((v[0] - Vec3::new(1.0, -2.0, vz)).norm() < 1e-15);
        assert!((x[0] - (Vec3::new(0.1, 0.2, 0.3) + v[0] * DT)).norm() < 1e-15);
        let vm_z = 0.5 * (3.0 + vz);
        let mut sums = StepSums::default();
        add_ball_terms(&p, &terms, &mut sums);
        // Gravity does -m g v_z dt on a rising ball; damping takes alpha m g v_z dt.
        assert!((sums.energy[Term::GravityWork] + M * G * vm_z * DT).abs() < 1e-15);
        assert!((sums.energy[Term::LocalDamping] - alpha * M * G * vm_z * DT).abs() < 1e-15);
        assert!((sums.max_speed - v[0].norm()).abs() < 1e-15);
    }

    #[test]
    fn charge_damping_in_a_still_bowl_is_a_linear_drag() {
        // F = -rate v on top of the weight; it dissipates rate v_mid . v_mid dt.
        let rate = 0.5;
        let p = params(0.0, rate);
        let v0 = Vec3::new(2.0, 0.0, -1.0);
        let (_, v, terms, out) = update(&p, &[Vec3::new(0.0, 0.0, 0.5)], &[v0]);
        out.unwrap();
        let expected = v0 + (Vec3::new(0.0, 0.0, -M * G) - v0 * rate) * (DT / M);
        assert!((v[0] - expected).norm() < 1e-14);
        let vm = 0.5 * (v0 + v[0]);
        let mut sums = StepSums::default();
        add_ball_terms(&p, &terms, &mut sums);
        assert!((sums.energy[Term::ChargeDamping] - rate * vm.dot(&v0) * DT).abs() < 1e-15);
        // The bowl is at rest: the charge's drive does no work.
        assert_eq!(sums.energy[Term::WallWork], 0.0);
    }

    #[test]
    fn body_forces_in_some_lanes_only_leave_the_others_bit_for_bit_as_without() {
        // Four lanes: no body forces, air drag, charge damping, both. The balls carry -0.0
        // force components and spins, moving against a bowl in motion, so that adding a lane's
        // zero drag (+0.0 here) would turn them into +0.0: each lane must equal its own f64
        // update, ledger terms included.
        use crate::f64x4::{F64x4, M64x4};
        let lanes: [StepParams; 4] = std::array::from_fn(|l| {
            let mut p = params(0.3 * l as f64, [0.0, 0.0, 0.5, 0.2][l]);
            p.drag_factor = [0.0, 0.01, 0.0, 0.02][l];
            p.bowl.velocity = Vec3::new(1.0 + l as f64, -0.5, 0.25);
            p.bowl.spin = 3.0 * l as f64;
            p
        });
        let n = 3;
        let x0: Vec<Vec3> = (0..n).map(|k| Vec3::new(0.01 * k as f64, -0.02, 0.3)).collect();
        let v0: Vec<Vec3> = (0..n).map(|k| Vec3::new(-0.0, 0.5 * k as f64 - 0.7, -0.0)).collect();
        let f0: Vec<Vec3> = (0..n).map(|k| Vec3::new(-0.0, -0.0, -M * G + k as f64)).collect();
        let t0: Vec<Vec3> = (0..n).map(|_| Vec3::new(-0.0, 0.0, -0.0)).collect();
        // Each lane alone in f64.
        // Per lane: force, velocity and position after the update, and the step's sums.
        type Update = (Vec<Vec3>, Vec<Vec3>, Vec<Vec3>, StepSums);
        let single: Vec<Update> = lanes
            .iter()
            .map(|p| {
                let (mut x, mut v, mut w) = (x0.clone(), v0.clone(), t0.clone());
                let (mut force, mut torque) = (f0.clone(), t0.clone());
                let (mut v_mid, mut w_mid, mut terms) = (vec![Vec3::zeros(); n], vec![Vec3::zeros(); n], vec![BallTerms::default(); n]);
                let run = BallRun {
                    force: &mut force,
                    torque: &mut torque,
                    x: &mut x,
                    v: &mut v,
                    w: &mut w,
                    v_mid: &mut v_mid,
                    w_mid: &mut w_mid,
                    terms: &mut terms,
                };
                advance_balls(&BodyParams::of(p), run, &mut BodyScratch::default()).unwrap();
                let mut sums = StepSums::default();
                add_ball_terms(p, &terms, &mut sums);
                (force, v, x, sums)
            })
            .collect();
        // The four in lanes.
        let b: [BodyParams; 4] = lanes.each_ref().map(BodyParams::of);
        let g = |f: &dyn Fn(&BodyParams) -> f64| F64x4(b.each_ref().map(f));
        let g3 = |v: [Vec3; 4]| Vector3::new(F64x4(v.map(|c| c.x)), F64x4(v.map(|c| c.y)), F64x4(v.map(|c| c.z)));
        let body = BodyParams {
            dt: g(&|b| b.dt),
            weight: g(&|b| b.weight),
            alpha: g(&|b| b.alpha),
            kick_v: g(&|b| b.kick_v),
            kick_w: g(&|b| b.kick_w),
            spin_drag: g(&|b| b.spin_drag),
            has_spin_drag: false,
            drag_factor: g(&|b| b.drag_factor),
            charge_rate: g(&|b| b.charge_rate),
            body_forces: M64x4::from(b.map(|b| b.body_forces)),
            has_body_forces: true,
            bowl: BowlFrame { centre: g3(b.map(|b| b.bowl.centre)), velocity: g3(b.map(|b| b.bowl.velocity)), spin: g(&|b| b.bowl.spin) },
        };
        let wide = |v: &[Vec3]| -> Vec<Vector3<F64x4>> { v.iter().map(|c| g3([*c; 4])).collect() };
        let (mut x, mut v, mut w) = (wide(&x0), wide(&v0), wide(&t0));
        let (mut force, mut torque) = (wide(&f0), wide(&t0));
        let (mut v_mid, mut w_mid, mut terms) = (wide(&t0), wide(&t0), vec![BallTerms::<F64x4>::default(); n]);
        let run = BallRun {
            force: &mut force,
            torque: &mut torque,
            x: &mut x,
            v: &mut v,
            w: &mut w,
            v_mid: &mut v_mid,
            w_mid: &mut w_mid,
            terms: &mut terms,
        };
        advance_balls(&body, run, &mut BodyScratch::default()).unwrap();
        let mut sums = StepSums::<F64x4>::default();
        add_ball_energy(body.body_forces, &terms, &mut sums);
        let bits = |v: &[Vec3]| -> Vec<u64> { v.iter().flat_map(|c| c.iter().map(|x| x.to_bits()).collect::<Vec<_>>()).collect() };
        let lane = |v: &[Vector3<F64x4>], l: usize| -> Vec<Vec3> { v.iter().map(|c| Vec3::new(c.x.0[l], c.y.0[l], c.z.0[l])).collect() };
        for (l, (f1, v1, x1, s1)) in single.iter().enumerate() {
            assert_eq!(bits(&lane(&force, l)), bits(f1), "force, lane {l}");
            assert_eq!(bits(&lane(&v, l)), bits(v1), "velocity, lane {l}");
            assert_eq!(bits(&lane(&x, l)), bits(x1), "position, lane {l}");
            let energy: Vec<u64> = sums.energy.0.iter().map(|t| t.0[l].to_bits()).collect();
            assert_eq!(energy, s1.energy.0.map(f64::to_bits).to_vec(), "ledger terms, lane {l}");
        }
        // The -0.0 components of lane 0 (no body forces) are still -0.0 after the update.
        assert!(single[0].1[0].x.is_sign_negative() && single[0].1[0].x == 0.0);
    }

    #[test]
    fn rolling_torque_in_some_lanes_only_leaves_the_others_bit_for_bit_as_without() {
        // A ball-ball and a ball-wall contact whose forces add -0.0 to torques of -0.0; the
        // rolling torque is on in lanes 0 and 2 only (zero in the others, where adding its
        // +0.0 would make +0.0): each lane must equal the f64 scatter with its own setting.
        use crate::f64x4::{F64x4, M64x4};
        let on = [true, false, true, false];
        let rolling: [Vec3; 4] = std::array::from_fn(|l| if on[l] { Vec3::new(0.1 * (l + 1) as f64, -0.2, 0.3) } else { Vec3::zeros() });
        let pc = |r: Vec3| PairContact {
            a: 0,
            b: 1,
            lever_a: Vec3::new(1.0, 1.0, -1.0),
            lever_b: Vec3::new(-1.0, -1.0, 1.0),
            force: Vec3::new(-0.0, -0.0, -0.0),
            rolling: r,
            ..PairContact::default()
        };
        let touch = WallTouch { lever_a: Vec3::new(1.0, 1.0, -1.0), ..WallTouch::default() };
        let law = ContactForces { force: Vec3::new(-0.0, -0.0, -0.0), ..ContactForces::default() };
        let extras = |r: Vec3| WallExtras { work: [0.0, if r == Vec3::zeros() { 0.0 } else { -0.5 }], rolling: r };
        let single: Vec<(Vec<Vec3>, f64)> = (0..4)
            .map(|l| {
                let (mut force, mut torque) = (vec![Vec3::zeros(); 2], vec![Vec3::new(-0.0, -0.0, -0.0); 2]);
                let mut sums = StepSums::default();
                scatter_pair(&pc(rolling[l]), true, &mut force, &mut torque, on[l], &mut sums);
                scatter_wall(1, true, &touch, &law, &extras(rolling[l]), &mut force, &mut torque, on[l], &mut sums);
                (torque, sums.energy[Term::WallWork])
            })
            .collect();
        let g3 = |v: [Vec3; 4]| Vector3::new(F64x4(v.map(|c| c.x)), F64x4(v.map(|c| c.y)), F64x4(v.map(|c| c.z)));
        let s3 = |v: Vec3| g3([v; 4]);
        let z = F64x4([0.0; 4]);
        let wide_pc = PairContact {
            slot: 0,
            a: 0,
            b: 1,
            lever_a: s3(pc(Vec3::zeros()).lever_a),
            lever_b: s3(pc(Vec3::zeros()).lever_b),
            force: s3(law.force),
            rolling: g3(rolling),
            dashpot_normal: s3(Vec3::zeros()),
            dashpot_shear: s3(Vec3::zeros()),
            friction: z,
            strain: z,
            dissipation: [z; 3],
        };
        let wide_touch = WallTouch {
            normal: s3(touch.normal),
            overlap: z,
            lever_a: s3(touch.lever_a),
            wall_velocity: s3(touch.wall_velocity),
            v_rel: s3(touch.v_rel),
        };
        let wide_law = ContactForces {
            force: s3(law.force),
            dashpot_normal: s3(Vec3::zeros()),
            dashpot_shear: s3(Vec3::zeros()),
            normal_spring: z,
            normal_total: z,
            sliding: M64x4::from([false; 4]),
            strain_energy: z,
            friction: z,
        };
        let e: [WallExtras; 4] = rolling.map(extras);
        let wide_extras = WallExtras { work: [z, F64x4(e.map(|e| e.work[1]))], rolling: g3(rolling) };
        let (mut force, mut torque) = (vec![s3(Vec3::zeros()); 2], vec![s3(Vec3::new(-0.0, -0.0, -0.0)); 2]);
        let mut sums = StepSums::<F64x4>::default();
        let (all, rolls) = (M64x4::from([true; 4]), M64x4::from(on));
        scatter_pair(&wide_pc, all, &mut force, &mut torque, rolls, &mut sums);
        scatter_wall(1, all, &wide_touch, &wide_law, &wide_extras, &mut force, &mut torque, rolls, &mut sums);
        for (l, (t1, work)) in single.iter().enumerate() {
            for b in 0..2 {
                let lane = [torque[b].x.0[l], torque[b].y.0[l], torque[b].z.0[l]].map(f64::to_bits);
                assert_eq!(lane, [t1[b].x, t1[b].y, t1[b].z].map(f64::to_bits), "torque on ball {b}, lane {l}");
            }
            assert_eq!(sums.energy[Term::WallWork].0[l].to_bits(), work.to_bits(), "wall work, lane {l}");
        }
        // A -0.0 the contact left in a lane without rolling resistance is still there.
        assert!(single[1].0[0].x == 0.0 && single[1].0[0].x.is_sign_negative());
    }

    #[test]
    fn blocks_do_not_change_a_ball_and_the_first_bad_ball_is_named() {
        // 150 balls span three blocks of 64; each ball's update depends on itself only, so the
        // threaded step's chunks (whose blocks start elsewhere) give the same bits.
        let p = params(0.7, 0.3);
        let x: Vec<Vec3> = (0..150).map(|k| Vec3::new(0.001 * k as f64, 0.0, 0.5)).collect();
        let v: Vec<Vec3> = (0..150).map(|k| Vec3::new((k as f64).sin(), (k as f64).cos(), 0.1 * k as f64 - 7.0)).collect();
        let (xs, vs, _, out) = update(&p, &x, &v);
        out.unwrap();
        for k in [0, 63, 64, 127, 128, 149] {
            let (xk, vk, _, _) = update(&p, &x[k..k + 1], &v[k..k + 1]);
            assert_eq!((xk[0], vk[0]), (xs[k], vs[k]), "ball {k}");
        }
        let mut bad = v.clone();
        bad[70].y = f64::NAN;
        assert_eq!(update(&p, &x, &bad).3, Err(70));
    }
}
