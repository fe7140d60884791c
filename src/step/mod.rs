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
//!
//! Here: the settings, the scratch and the fused loop; `phased` the threaded step; `pairs`
//! and `walls` the ball-ball and ball-wall contacts; `balls` the ball update; `sums` the
//! energy booking.

mod balls;
mod contacts;
mod pairs;
mod phased;
mod sums;
#[cfg(test)]
mod tests;
mod walls;

pub(crate) use balls::{BallRun, BodyParams, BodyScratch, advance_balls};
pub(crate) use contacts::{Contacts, Failure, History, Start, book_dissipation, end_contact, start_contact};
pub(crate) use pairs::{PairContact, pair_contact, pair_dissipation, scatter_pair};
pub(crate) use sums::{BallTerms, Scatter, StepSums, add_ball_energy, add_where, book_step};
pub(crate) use walls::{WallTouch, needs_wall_tests, scatter_wall, wall_dissipation, wall_law, wall_touch};

use crate::contact::{ContactForces, Lane, Law, LinearContactLaw, PairLaws, StiffnessChange, rolling_torque, splat};
use crate::energy::Term;
use crate::impacts::{ContactHistory, ImpactEvent, ImpactStats};
use crate::kinematics::BowlState;
use crate::math::Vec3;
use crate::neighbors::NeighborList;
use crate::walls::Bowl;
use contacts::{Ball, WallBit};
use nalgebra::Vector3;
use phased::step_phased;
use simba::simd::SimdBool;
use sums::add_ball_terms;
use walls::{WallContactOut, WallExtras, wall_extras};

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

/// Aligned to two cache lines: the threads push into neighbouring chunks at once, and chunks
/// sharing a line would pass it to and fro at every push.
#[derive(Clone, Debug, Default)]
#[repr(align(128))]
struct Chunk<C> {
    contacts: Vec<C>,
    /// Beside `contacts`, what the change of each one's k_t released (laws whose k_t follows
    /// the overlap only; empty otherwise).
    stiffness: Vec<f64>,
    events: Vec<ImpactEvent>,
    /// First failure in the chunk: (ball, what).
    error: Option<(usize, String)>,
}

impl<C> Chunk<C> {
    fn clear(&mut self) {
        self.contacts.clear();
        self.stiffness.clear();
        self.events.clear();
        self.error = None;
    }

    /// Run `find` on the chunk's contact and event lists, keeping its failure (the first of
    /// the chunk: `find` stops there).
    fn fill(&mut self, find: impl FnOnce(&mut Vec<C>, &mut Vec<f64>, &mut Vec<ImpactEvent>) -> Result<(), (usize, String)>) {
        if let Err(e) = find(&mut self.contacts, &mut self.stiffness, &mut self.events) {
            self.error = Some(e);
        }
    }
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
    /// their contact-law results and the extras of [`wall_extras`].
    touches: Vec<((u32, u32), WallTouch)>,
    shears: Vec<Vec3>,
    /// Serial path, laws whose k_t follows the overlap only: the wall contacts' compliance in,
    /// and what the change of their k_t released out.
    changes: Vec<StiffnessChange>,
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
            c.contacts.capacity() * std::mem::size_of::<PairContact>()
                + c.stiffness.capacity() * std::mem::size_of::<f64>()
                + c.events.capacity() * std::mem::size_of::<ImpactEvent>()
        };
        let wall_bytes = |c: &Chunk<WallContactOut>| {
            c.contacts.capacity() * std::mem::size_of::<WallContactOut>()
                + c.stiffness.capacity() * std::mem::size_of::<f64>()
                + c.events.capacity() * std::mem::size_of::<ImpactEvent>()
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
            + self.changes.capacity() * std::mem::size_of::<StiffnessChange>()
            + self.laws.capacity() * std::mem::size_of::<ContactForces>()
            + self.extras.capacity() * std::mem::size_of::<WallExtras>()
    }
}

/// What a contact's dissipation is taken at (`T` = f64, or one mill per lane): the balls'
/// mid-step velocities and spins, the bowl's spin vector (about z) and the step dt.
#[derive(Clone, Copy)]
pub(crate) struct MidStep<'a, T: Lane = f64> {
    pub v: &'a [Vector3<T>],
    pub w: &'a [Vector3<T>],
    pub omega_bowl: Vector3<T>,
    pub dt: T,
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

/// a × b, the operations of nalgebra's `cross` in its order (so the bits are its own), forced
/// inline: the lanes' AVX2 copy then keeps it in AVX registers (nalgebra's is left out of
/// line there, and its AVX operations become calls).
#[inline(always)]
pub(crate) fn cross<T: Lane>(a: &Vector3<T>, b: &Vector3<T>) -> Vector3<T> {
    Vector3::new(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x)
}

const NOT_FINITE: &str = "velocity is not finite: dt too large for the stiffness, or a bad setting";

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

/// The plain loop, dispatched to the AVX2 copy when the CPU has it; then, for a k_t that
/// follows the overlap, the wall contacts' changes of k_t ([`keep_wall_changes`]).
fn step_fused<L: Law>(p: &StepParams<L>, s: Balls<'_>, ws: &mut Workspace) -> Result<StepSums, (usize, String)> {
    let Balls { x, v, w, neighbors, wall_history, wall_open, impacts } = s;
    let s = Balls { x, v, w, neighbors, wall_history: &mut *wall_history, wall_open, impacts };
    let c = Contacts::of(p);
    #[cfg(target_arch = "x86_64")]
    let mut sums = if uses_avx2() {
        // SAFETY: the CPU supports AVX2, checked just above.
        unsafe { step_fused_avx2(p, &c, s, ws) }?
    } else {
        fused_loop::<L, false>(p, &c, s, ws)?
    };
    #[cfg(not(target_arch = "x86_64"))]
    let mut sums = fused_loop::<L, false>(p, &c, s, ws)?;
    if !L::CONSTANT_SHEAR {
        keep_wall_changes(&ws.touches, &ws.changes, wall_history, &mut sums.energy[Term::ShearStiffness]);
    }
    Ok(sums)
}

/// Serial path, a k_t that follows the overlap: the step's wall contacts' new compliances
/// (`changes`, beside `touches`) into their histories, and what the changes of their k_t
/// released into `released`, in contact order (walls ball by ball, after the pairs, as the
/// threaded and lane steps book them; the increments are a sum of their own, so booking them
/// after the rest of the step changes no bit). Outside the fused loop: written inside it, this
/// loop (never run for a constant k_t) cost the linear law's step 3 % more instructions
/// (callgrind).
fn keep_wall_changes(
    touches: &[((u32, u32), WallTouch)],
    changes: &[StiffnessChange],
    wall_history: &mut [ContactHistory],
    released: &mut f64,
) {
    for (((i, wi), _), change) in touches.iter().zip(changes) {
        wall_history[3 * *i as usize + *wi as usize].keep_compliance(1, change.compliance);
        *released += change.energy;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn step_fused_avx2<L: Law>(
    p: &StepParams<L>,
    c: &Contacts<'_, f64, L>,
    s: Balls<'_>,
    ws: &mut Workspace,
) -> Result<StepSums, (usize, String)> {
    fused_loop::<L, true>(p, c, s, ws)
}

/// The serial step's ball update ([`advance_balls`]), out of line: inlined into the fused
/// loop, its per-ball loop reloaded six spilled constants a ball (the contact stages before it
/// hold more registers than the old per-driver code did); on its own it keeps them in
/// registers, and the step costs fewer instructions than with it inlined (callgrind,
/// docs/performance.md, "One step pipeline").
#[inline(never)]
fn serial_balls(p: &BodyParams, run: BallRun<'_>, scratch: &mut BodyScratch) -> Result<(), usize> {
    advance_balls(p, run, scratch)
}

/// [`serial_balls`] in the AVX2 copy of the step.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline(never)]
fn serial_balls_avx2(p: &BodyParams, run: BallRun<'_>, scratch: &mut BodyScratch) -> Result<(), usize> {
    advance_balls(p, run, scratch)
}

/// The plain loop: contacts scatter into per-ball force and torque sums as they are found.
/// `AVX`: this is the AVX2 copy ([`step_fused_avx2`]), whose ball update is the AVX2 one.
#[inline(always)]
fn fused_loop<L: Law, const AVX: bool>(
    p: &StepParams<L>,
    c: &Contacts<'_, f64, L>,
    s: Balls<'_>,
    ws: &mut Workspace,
) -> Result<StepSums, (usize, String)> {
    let n = s.x.len();
    let Workspace { force, torque, serial, wall_events, v_mid, w_mid, body, touches, shears, changes, laws, extras, terms, .. } = ws;
    touches.clear();
    shears.clear();
    if !L::CONSTANT_SHEAR {
        changes.clear();
    }
    serial.clear();
    wall_events.clear();
    let weight = Vec3::new(0.0, 0.0, -p.mass * p.gravity);
    force.clear();
    force.resize(n, weight);
    torque.clear();
    torque.resize(n, Vec3::zeros());
    v_mid.resize(n, Vec3::zeros());
    w_mid.resize(n, Vec3::zeros());
    let mut sums = StepSums::default();
    {
        // Cut to n, so that the compiler knows the three have one length (one bounds check
        // for x[i], v[i], w[i]).
        let (x, v, w): (&[Vec3], &[Vec3], &[Vec3]) = (&s.x[..n], &s.v[..n], &s.w[..n]);
        let at = Start { x, v, w };
        let mut to = Scatter { force, torque, rolling: c.rolling.on, sums: &mut sums };
        let list = &mut *s.neighbors;
        for (k, (slot, hist)) in list.pairs.iter_mut().zip(list.histories.iter_mut()).enumerate() {
            let (i, j) = (slot.i as usize, slot.j as usize);
            let found = pair_contact(c, &at, k, i, j, &mut slot.active, hist, &mut serial.events).map_err(Failure::of_mill)?;
            // One mill: a contact found touches (its mask is true).
            let Some((_, (pc, released))) = found else { continue };
            scatter_pair(&pc, true, &mut to);
            if !L::CONSTANT_SHEAR {
                to.sums.energy[Term::ShearStiffness] += released;
            }
            serial.contacts.push(pc);
        }
        // The wall contacts in three passes over the same parts as the other drivers'
        // [`wall_law`]: all of the step's touches, then the contact law over them in one loop
        // without branches between contacts (which keeps several in flight at once), then
        // each contact's history, extras and scatter in order.
        let balls = s.wall_history[..3 * n].as_chunks_mut::<3>().0.iter_mut().zip(&mut s.wall_open[..n]).zip(x.iter().zip(v).zip(w));
        for (i, ((hists, open), ((x, v), w))) in balls.enumerate() {
            if !needs_wall_tests(c, x, *open != 0) {
                continue;
            }
            let ball = Ball { i, x, v, w };
            for (wi, hist) in hists.iter_mut().enumerate() {
                let found =
                    wall_touch(c, &ball, wi, &mut WallBit { flags: open, wall: wi }, hist, wall_events).map_err(Failure::of_mill)?;
                let Some((_, t)) = found else { continue };
                touches.push(((i as u32, wi as u32), t));
                shears.push(History::<f64>::shear(hist));
                if !L::CONSTANT_SHEAR {
                    changes.push(StiffnessChange::at(hist.compliance()));
                }
            }
        }
        laws.clear();
        laws.extend(touches.iter().zip(shears.iter_mut()).enumerate().map(|(k, (((_, wi), t), shear))| {
            // A k_t that follows the overlap takes the contact's compliance along (its new one
            // and what its change released go to the history and the sums after the loop,
            // `keep_wall_changes`).
            let mut unused = StiffnessChange::default();
            let change = if L::CONSTANT_SHEAR { &mut unused } else { &mut changes[k] };
            c.wall_law(*wi as usize).apply_tracked(shear, change, t.overlap, &t.normal, &t.v_rel, c.dt)
        }));
        extras.clear();
        for ((((i, wi), t), shear), o) in touches.iter().zip(shears.iter()).zip(laws.iter()) {
            let (i, wi) = (*i as usize, *wi as usize);
            s.wall_history[3 * i + wi].keep(1, shear, o);
            let e = wall_extras(c, &w[i], t, o);
            scatter_wall(i, true, t, o, &e, &mut to);
            extras.push(e);
        }
    }
    terms.resize(n, BallTerms::default());
    let run = BallRun { force, torque, x: &mut s.x[..n], v: &mut s.v[..n], w: &mut s.w[..n], v_mid, w_mid, terms };
    let bp = BodyParams::of(p);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX is true only in the AVX2 copy, run where the CPU has AVX2.
    let moved = if AVX { unsafe { serial_balls_avx2(&bp, run, body) } } else { serial_balls(&bp, run, body) };
    #[cfg(not(target_arch = "x86_64"))]
    let moved = serial_balls(&bp, run, body);
    moved.map_err(|i| (i, NOT_FINITE.to_string()))?;
    add_ball_terms(p, terms, &mut sums);
    let mid = MidStep { v: v_mid, w: w_mid, omega_bowl: Vec3::new(0.0, 0.0, p.bowl.spin), dt: p.dt };
    for pc in &serial.contacts {
        let e = pair_dissipation(pc, &mid);
        book_dissipation(&mut sums, true, &mut s.neighbors.histories[pc.slot as usize], e);
    }
    for ((((i, wi), t), o), e) in touches.iter().zip(laws.iter()).zip(extras.iter()) {
        let (i, wi) = (*i as usize, *wi as usize);
        let e = wall_dissipation(i, t, &o.dashpot_normal, &o.dashpot_shear, &e.rolling, &mid);
        book_dissipation(&mut sums, true, &mut s.wall_history[3 * i + wi], e);
    }
    serial.events.iter().chain(wall_events.iter()).for_each(|e| s.impacts.record(*e));
    Ok(sums)
}
