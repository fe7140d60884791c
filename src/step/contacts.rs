//! What every contact of a step reads ([`Contacts`]), and the contact's lifecycle over the
//! step's number type: its start and end, its history in and out of the contact law, its
//! dissipation booked, its failure. Written once for every driver: `T` = f64 with one history
//! per contact slot (the serial and threaded steps), or one mill per lane with one history per
//! lane (`crate::lanes`, which implements [`History`] for `[ContactHistory; LANES]`); a
//! contact's lanes are given as a mask, or as its bits (bit l: lane l; for f64 bit 0).

use super::sums::{StepSums, add_dissipation};
use super::{Rolling, StepParams};
use crate::contact::{ContactForces, Lane, LawIn, PairLaws, StiffnessChange, splat};
use crate::impacts::{ContactHistory, ContactKind, ImpactEvent};
use crate::kinematics::BowlFrame;
use crate::walls::{Bowl, Wall};
use nalgebra::Vector3;
use simba::simd::SimdBool;

/// What every contact of a step reads (`T` = f64, or one mill per lane): the laws, the
/// settings shared by all lanes and each lane's own (rolling resistance, the bowl's motion, dt).
/// The balls' state at the step's start comes beside it ([`Start`], [`Ball`]): the serial
/// driver makes it outside its AVX2 copy and passes it by reference, so that the compiler may
/// keep its fields in registers across the loops (as it did with the step's settings).
pub(crate) struct Contacts<'a, T: Lane, L> {
    pub laws: &'a PairLaws<L>,
    pub rolling: Rolling<T>,
    pub frame: BowlFrame<T>,
    pub geometry: Bowl,
    /// Ball radius, (2 r)^2, the largest overlap allowed [m, m^2, m], dt [s].
    pub r: T,
    pub contact2: T,
    pub max_overlap: T,
    pub dt: T,
    /// Time [s] and ball mass [kg] (the same in every lane).
    pub t: f64,
    pub mass: f64,
}

/// The balls' positions, velocities and spins at the step's start.
#[derive(Clone, Copy)]
pub(crate) struct Start<'a, T: Lane> {
    pub x: &'a [Vector3<T>],
    pub v: &'a [Vector3<T>],
    pub w: &'a [Vector3<T>],
}

// Not derived: a derive would ask L: Clone, which the borrow does not need.
impl<T: Lane, L> Clone for Contacts<'_, T, L> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T: Lane, L> Copy for Contacts<'_, T, L> {}

impl<'a, T: Lane, L> Contacts<'a, T, L> {
    /// The contacts' view of a step: `radius`, `mass`, `max_overlap` and `t` are every lane's.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub fn new(
        laws: &'a PairLaws<L>,
        rolling: Rolling<T>,
        frame: BowlFrame<T>,
        geometry: Bowl,
        (radius, mass, max_overlap, t): (f64, f64, f64, f64),
        dt: T,
    ) -> Self {
        let contact_distance = 2.0 * radius;
        Contacts {
            laws,
            rolling,
            frame,
            geometry,
            r: splat(radius),
            contact2: splat(contact_distance * contact_distance),
            max_overlap: splat(max_overlap),
            dt,
            t,
            mass,
        }
    }

    /// The law of a ball's contact with wall `wi` (an index into [`crate::walls::WALLS`]).
    #[inline(always)]
    pub fn wall_law(&self, wi: usize) -> &'a L {
        if wi == Wall::Lid as usize { &self.laws.ball_lid } else { &self.laws.ball_wall }
    }
}

/// One ball's position, velocity and spin at the step's start (index `i`), taken once for its
/// wall contacts.
#[derive(Clone, Copy)]
pub(crate) struct Ball<'a, T: Lane> {
    pub i: usize,
    pub x: &'a Vector3<T>,
    pub v: &'a Vector3<T>,
    pub w: &'a Vector3<T>,
}

impl<'a, T: Lane> Start<'a, T> {
    /// Ball `i`.
    #[inline(always)]
    pub fn ball(&self, i: usize) -> Ball<'a, T> {
        Ball { i, x: &self.x[i], v: &self.v[i], w: &self.w[i] }
    }
}

impl<'a, L> Contacts<'a, f64, L> {
    /// One mill's step `p`.
    #[inline(always)]
    pub fn of(p: &'a StepParams<L>) -> Self {
        let scalars = (p.radius, p.mass, p.max_overlap, p.t);
        Self::new(&p.laws, p.rolling(), p.bowl.frame(), p.geometry, scalars, p.dt)
    }
}

/// Why a contact failed: in which lane (0 for f64), at which ball, what.
#[derive(Debug)]
pub(crate) struct Failure {
    pub lane: usize,
    pub ball: usize,
    pub what: String,
}

impl Failure {
    /// One mill's (ball, what).
    #[cold]
    pub fn of_mill(self) -> (usize, String) {
        (self.ball, self.what)
    }
}

/// What a contact stage returns: the lanes that touch and what it found, `None` when no lane
/// touches, or why it failed.
pub(crate) type Found<T, C> = Result<Option<(<T as simba::simd::SimdValue>::SimdBool, C)>, Failure>;

/// The first lane set in `bits`.
#[inline(always)]
pub(crate) fn first_lane(bits: u64) -> usize {
    bits.trailing_zeros() as usize
}

/// Where a contact slot keeps whether its contact is open, lane by lane (bit l: lane l).
pub(crate) trait Open {
    fn bits(&self) -> u64;
    fn set(&mut self, bits: u64);
}

/// A listed pair's flag ([`crate::neighbors::PairSlot::active`]), one mill.
impl Open for bool {
    #[inline(always)]
    fn bits(&self) -> u64 {
        *self as u64
    }
    #[inline(always)]
    fn set(&mut self, bits: u64) {
        *self = bits != 0;
    }
}

/// A slot's lane flags (lanes: bit l set when lane l's contact is open).
impl Open for u8 {
    #[inline(always)]
    fn bits(&self) -> u64 {
        *self as u64
    }
    #[inline(always)]
    fn set(&mut self, bits: u64) {
        *self = bits as u8;
    }
}

/// One wall's bit (`wall`) of a ball's byte of wall flags, one mill.
pub(crate) struct WallBit<'a> {
    pub flags: &'a mut u8,
    pub wall: usize,
}

impl Open for WallBit<'_> {
    #[inline(always)]
    fn bits(&self) -> u64 {
        ((*self.flags >> self.wall) & 1) as u64
    }
    #[inline(always)]
    fn set(&mut self, bits: u64) {
        if bits != 0 {
            *self.flags |= 1 << self.wall;
        } else {
            *self.flags &= !(1 << self.wall);
        }
    }
}

/// The history of one contact slot over the step's number type: the single mill's
/// [`ContactHistory`] (f64, where every call has bit 0 set), or one per lane. Each method acts
/// in the lanes of `bits` only.
pub(crate) trait History<T: Lane> {
    /// Where ended contacts' impact events go (one list, or one per lane).
    type Events;
    /// End the contacts of `bits`: their impact events, their histories cleared.
    fn end(&mut self, bits: u64, events: &mut Self::Events, kind: ContactKind, t: f64, reduced_mass: f64);
    /// Start contacts at time `t` with normal approach speed `approach`.
    fn start(&mut self, bits: u64, t: f64, approach: T);
    /// The stored shear force and compliance (every lane's).
    fn shear(&self) -> Vector3<T>;
    fn compliance(&self) -> T;
    /// After the contact law: the new shear force, the peak force and the slip work.
    fn keep(&mut self, bits: u64, shear: &Vector3<T>, o: &ContactForces<T>);
    /// After the contact law, a k_t that follows the overlap: the new compliance.
    fn keep_compliance(&mut self, bits: u64, compliance: T);
    /// The step's dashpot and rolling dissipation (normal, shear, rolling).
    fn add_dissipated(&mut self, bits: u64, e: [T; 3]);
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

impl History<f64> for ContactHistory {
    type Events = Vec<ImpactEvent>;
    #[inline(always)]
    fn end(&mut self, _: u64, events: &mut Vec<ImpactEvent>, kind: ContactKind, t: f64, reduced_mass: f64) {
        end_contact(events, self, kind, t, reduced_mass);
    }
    #[inline(always)]
    fn start(&mut self, _: u64, t: f64, approach: f64) {
        start_contact(self, t, approach);
    }
    #[inline(always)]
    fn shear(&self) -> Vector3<f64> {
        self.shear
    }
    #[inline(always)]
    fn compliance(&self) -> f64 {
        self.shear_compliance
    }
    #[inline(always)]
    fn keep(&mut self, _: u64, shear: &Vector3<f64>, o: &ContactForces) {
        self.shear = *shear;
        self.peak_force = self.peak_force.max(o.normal_total);
        self.dissipated += o.friction;
    }
    #[inline(always)]
    fn keep_compliance(&mut self, _: u64, compliance: f64) {
        self.shear_compliance = compliance;
    }
    #[inline(always)]
    fn add_dissipated(&mut self, _: u64, [e_n, e_s, e_r]: [f64; 3]) {
        self.dissipated += e_n + e_s + e_r;
    }
}

/// A contact slot whose entities touch in the lanes of `touching`: the contacts of the lanes
/// that no longer touch ended (their flags cleared); `None` when no lane touches, else the
/// lanes open before this step (for [`start_touching`]).
#[inline(always)]
pub(crate) fn end_untouched<T: Lane, H: History<T>>(
    touching: T::SimdBool,
    open: &mut impl Open,
    hist: &mut H,
    events: &mut H::Events,
    kind: ContactKind,
    t: f64,
    reduced_mass: f64,
) -> Option<u64> {
    // No lane touches (most tests): only the slot's flags are read.
    if !touching.any() {
        let open_bits = open.bits();
        if open_bits != 0 {
            hist.end(open_bits, events, kind, t, reduced_mass);
            open.set(0);
        }
        return None;
    }
    let open_bits = open.bits();
    let ended = open_bits & !touching.bitmask();
    if ended != 0 {
        hist.end(ended, events, kind, t, reduced_mass);
    }
    Some(open_bits)
}

/// The contacts of the lanes of `touching` that were not open before (`open_bits`) start, at
/// normal approach speed `approach`; the slot's flags become `touching`.
#[inline(always)]
pub(crate) fn start_touching<T: Lane, H: History<T>>(
    touching: T::SimdBool,
    open_bits: u64,
    open: &mut impl Open,
    hist: &mut H,
    t: f64,
    approach: T,
) {
    let touch_bits = touching.bitmask();
    let started = touch_bits & !open_bits;
    if started != 0 {
        hist.start(started, t, approach);
    }
    if touch_bits != open_bits {
        open.set(touch_bits);
    }
}

/// The contact law `law` of a contact touching in the lanes of `bits`, on its stored shear
/// force (and compliance): the history keeps the new ones, the peak force and the slip work.
/// Returns the law's result and what the change of k_t released (0, not computed, for a
/// constant k_t).
#[inline(always)]
pub(crate) fn contact_law<T: Lane, L: LawIn<T>, H: History<T>>(
    law: &L,
    bits: u64,
    hist: &mut H,
    overlap: T,
    normal: &Vector3<T>,
    v_rel: &Vector3<T>,
    dt: T,
) -> (ContactForces<T>, T) {
    let mut shear = hist.shear();
    let mut change = StiffnessChange::at(if L::CONSTANT_SHEAR { T::zero() } else { hist.compliance() });
    let o = law.apply_tracked(&mut shear, &mut change, overlap, normal, v_rel, dt);
    hist.keep(bits, &shear, &o);
    if !L::CONSTANT_SHEAR {
        hist.keep_compliance(bits, change.compliance);
    }
    (o, change.energy)
}

/// A contact's dissipation of the step `e` (normal, shear, rolling) booked in the lanes of
/// `mask`: into the step's sums and into its history.
#[inline(always)]
pub(crate) fn book_dissipation<T: Lane, H: History<T>>(sums: &mut StepSums<T>, mask: T::SimdBool, hist: &mut H, e: [T; 3]) {
    add_dissipation(sums, mask, e);
    hist.add_dissipated(mask.bitmask(), e);
}
