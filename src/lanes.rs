//! Mills of one shape stepped in lockstep: lane k of a SIMD register holds mill k.
//!
//! A group of up to [`LANES`] mills with the same ball count, ball, bowl, time step, contact law
//! and code path of that law (their speeds, damping, friction, stiffness or materials and
//! restitutions, rolling resistance, air drag, charge damping and seeds may differ) steps
//! together. Walls and ball pairs are the same slots in every lane, so nothing is padded: the
//! pairs of a union of the lanes' Verlet lists are tested in the single mill's (i, j) order, all
//! three walls of every ball near a wall in some lane, and a contact that touches in some lanes
//! only is applied through masks (a select, not an added 0.0, which would turn a -0.0 into +0.0).
//! The group step ([`step_group`]) is the single mill's pipeline: the same stage functions of
//! [`crate::step`] (a pair's or wall's contact from its start or end through the law to its
//! record, the wall pre-test, the scatter, the ball update, the dissipation booked into the sums
//! and the histories, the ledger), generic over the lane type, so that each lane does its own
//! mill's IEEE operations in the same order: every lane is bit-identical to its own single run
//! (tested). What is the lanes' own is how they iterate: the union pair list, one history per
//! lane ([`crate::step::History`] for `[ContactHistory; LANES]`: starts and ends, impact events
//! and histories per lane, in f64), the lane flags of each slot, the per-lane bowl motion, the
//! failing lane, and each lane's sums split out into its own mill's ledger.
//!
//! Rolling resistance, air drag and charge damping run in lanes too, through the same code
//! ([`crate::step::Rolling`], [`crate::step::advance_balls`]): each lane has its own mu_r, drag
//! factor and charge damping rate, zero or not, and where an effect is off in a lane its torque,
//! force and energy terms are not added there (masks, as for contacts that touch in some lanes
//! only), so that lane's sums are those of a mill without the effect bit for bit.
//!
//! Every contact law runs in lanes: the group step is generic over the law ([`LaneLaw`]: four
//! mills' laws gather into one law over the lane type), compiled once per law and picked once
//! per group (PFC's linear law and Hertz–Mindlin today; a mill's law is part of its
//! [`LaneShape`], so mills of two laws never share a group).
//!
//! What runs in lanes ([`lane_shape`]): either contact law, up to [`MAX_LANE_BALLS`] balls,
//! no settle that ends at rest, one thread. Everything else, and
//! a group in which any lane fails (an overlap, a blow-up, the energy check), runs the plain
//! path from the group's start, so that errors and results are the single runs' own.
//!
//! Batches use the lanes by default when the CPU has AVX2 ([`lanes_pay`], decided at run time:
//! the group step's AVX2 copy runs [`Lanes`] as 256-bit instructions), or after
//! [`allow_lanes`]`(true)`; on a CPU without AVX2 they would run as two SSE2 halves, slower
//! than the plain path (docs/performance.md, issues 15 and 23).

use crate::contact::with_laws;
use crate::contact::{ContactForces, Lane, LaneLaw, PairLaws, splat};
use crate::energy::{Term, Terms};
use crate::error::Result;
use crate::f64x4::F64x4;
#[cfg(target_arch = "x86_64")]
use crate::f64x4::avx::F64x4Avx;
use crate::impacts::{ContactHistory, ContactKind, ImpactEvent};
use crate::kinematics::BowlFrame;
use crate::math::Vec3;
use crate::mill::{Mill, SETTLE_DRAG_RATE, SETTLE_LOCAL_DAMPING};
use crate::neighbors::NeighborList;
use crate::step::{
    BallRun, BallTerms, BodyParams, BodyScratch, Contacts, History, MidStep, PairContact, Rolling, Scatter, Start, StepParams, StepSums,
    WallTouch, add_ball_energy, add_where, book_dissipation, book_step, end_contact, needs_wall_tests, pair_contact, pair_dissipation,
    scatter_pair, scatter_wall, start_contact, wall_dissipation, wall_law, wall_touch,
};
use nalgebra::Vector3;
use simba::simd::{SimdBool, SimdValue};

/// The lane type of the baseline copy: four f64 lanes as an array ([`F64x4`], two SSE2 halves
/// per operation). On a CPU with AVX2 the group runs in [`F64x4Avx`] instead (one AVX
/// instruction per operation), chosen at run time; both give the same bits.
pub type Lanes = F64x4;

/// A lane type of four f64 for a group: [`F64x4`] (any CPU) or [`F64x4Avx`] (AVX2 CPUs only:
/// its arithmetic must run inside a function compiled for AVX2, see its docs).
trait Wide: Lane + Default + From<[f64; LANES]> + Into<[f64; LANES]> {
    /// The mask of the lanes where `on` is true, made through memory (no AVX instruction, so
    /// that the settings can be made outside the group step's AVX2 copy).
    fn mask(on: [bool; LANES]) -> <Self as SimdValue>::SimdBool;
}

impl Wide for F64x4 {
    fn mask(on: [bool; LANES]) -> crate::f64x4::M64x4 {
        on.into()
    }
}

#[cfg(target_arch = "x86_64")]
impl Wide for F64x4Avx {
    fn mask(on: [bool; LANES]) -> crate::f64x4::avx::M64x4Avx {
        let mut mask = crate::f64x4::avx::M64x4Avx::splat(false);
        for (l, &b) in on.iter().enumerate() {
            mask.replace(l, b);
        }
        mask
    }
}

/// The lanes of `x` as an array.
#[inline(always)]
fn arr<W: Wide>(x: W) -> [f64; LANES] {
    x.into()
}
/// Mills per group.
pub const LANES: usize = 4;
/// Largest charge stepped in lanes: all n (n - 1) / 2 pairs are tested every step, as the
/// neighbour list's own all-pairs build does up to this size.
pub const MAX_LANE_BALLS: usize = 64;

/// Whether batches step groups of mills in lanes: 0 not set (then [`lanes_pay`] decides),
/// 1 allowed, 2 forbidden ([`allow_lanes`]). Results are bit-identical either way (tested).
static LANES_SETTING: std::sync::atomic::AtomicU8 = std::sync::atomic::AtomicU8::new(0);

/// Whether the lanes are faster than the plain path on this CPU, decided at run time: when the
/// group step runs its AVX2 copy ([`crate::step::uses_avx2`]: the CPU has AVX2 and the copy is
/// allowed), where [`Lanes`] is 256-bit AVX, or in a build for AVX2 CPUs. On a CPU without
/// AVX2 the lanes are two SSE2 halves and slower than the plain path (docs/performance.md).
pub fn lanes_pay() -> bool {
    cfg!(target_feature = "avx2") || crate::step::uses_avx2()
}

/// Allow or forbid lanes in batches (process-wide; default: [`lanes_pay`]).
pub fn allow_lanes(allowed: bool) {
    LANES_SETTING.store(if allowed { 1 } else { 2 }, std::sync::atomic::Ordering::Relaxed);
}

/// Whether batches step groups of mills in lanes now.
pub fn uses_lanes() -> bool {
    match LANES_SETTING.load(std::sync::atomic::Ordering::Relaxed) {
        1 => true,
        2 => false,
        _ => lanes_pay(),
    }
}

/// What mills must share to step in the lanes of one group; `None` for a mill the lanes do not
/// support (it runs the plain path).
#[derive(Clone, Debug, PartialEq)]
pub struct LaneShape {
    n_balls: usize,
    /// Bit patterns of radius, mass, inertia, bowl radius and height, dt, largest overlap.
    sizes: [u64; 7],
    step_index: i64,
    milling: bool,
    /// Code path of the three laws (ball-ball, ball-wall, ball-lid): the law's type, its mode
    /// and variants ([`LaneLaw::path`]), so that mills of two laws never share a group.
    path: String,
}

/// The lane shape of `mill` (see [`LaneShape`]), or `None` if it must run the plain path.
pub fn lane_shape(mill: &Mill) -> Option<LaneShape> {
    with_laws!(mill.laws, laws => shape_with(mill, laws))
}

/// [`lane_shape`] of `mill`, whose laws are `laws`.
fn shape_with<L: LaneLaw>(mill: &Mill, laws: PairLaws<L>) -> Option<LaneShape> {
    let p = mill.step_params(mill.cfg.local_damping, 0.0, laws);
    let supported = mill.x.len() <= MAX_LANE_BALLS && (mill.milling || mill.cfg.settle_rest_speed == 0.0) && mill.pool.is_none();
    if !supported {
        return None;
    }
    let laws = &p.laws;
    Some(LaneShape {
        n_balls: mill.x.len(),
        sizes: [p.radius, p.mass, p.inertia, p.geometry.radius, p.geometry.height, p.dt, p.max_overlap].map(f64::to_bits),
        step_index: mill.step_index,
        milling: mill.milling,
        path: format!("{} | {} | {}", laws.ball_ball.path(), laws.ball_wall.path(), laws.ball_lid.path()),
    })
}

/// Four f64 values as lanes.
#[inline(always)]
fn gather<W: Wide>(values: [f64; LANES]) -> W {
    W::from(values)
}

/// Four vectors as a vector of lanes.
#[inline(always)]
fn gather3<W: Wide>(v: [Vec3; LANES]) -> Vector3<W> {
    Vector3::new(gather(v.map(|c| c.x)), gather(v.map(|c| c.y)), gather(v.map(|c| c.z)))
}

/// The lanes of a vector of lanes as four vectors.
#[inline(always)]
fn split3<W: Wide>(v: &Vector3<W>) -> [Vec3; LANES] {
    let (x, y, z) = (arr(v.x), arr(v.y), arr(v.z));
    std::array::from_fn(|l| Vec3::new(x[l], y[l], z[l]))
}

/// Lane `l` of a vector of lanes.
#[inline(always)]
fn lane3<W: Wide>(v: &Vector3<W>, l: usize) -> Vec3 {
    Vec3::new(v.x.extract(l), v.y.extract(l), v.z.extract(l))
}

/// The lanes whose bit is set in `bits`.
fn lanes_of(bits: u64) -> impl Iterator<Item = usize> {
    (0..LANES).filter(move |l| bits & (1 << l) != 0)
}

/// A contact slot's histories, one per lane: what the step's contact stages
/// ([`crate::step::History`]) do to the single mill's history, done lane by lane in the lanes
/// of `bits`, each lane's value split out of the lanes once per contact.
impl<W: Wide> History<W> for [ContactHistory; LANES] {
    type Events = [Vec<ImpactEvent>; LANES];
    #[inline(always)]
    fn end(&mut self, bits: u64, events: &mut Self::Events, kind: ContactKind, t: f64, reduced_mass: f64) {
        for l in lanes_of(bits) {
            end_contact(&mut events[l], &mut self[l], kind, t, reduced_mass);
        }
    }
    #[inline(always)]
    fn start(&mut self, bits: u64, t: f64, approach: W) {
        let approach = arr(approach);
        for l in lanes_of(bits) {
            start_contact(&mut self[l], t, approach[l]);
        }
    }
    #[inline(always)]
    fn shear(&self) -> Vector3<W> {
        gather3(std::array::from_fn(|l| self[l].shear))
    }
    #[inline(always)]
    fn compliance(&self) -> W {
        gather(std::array::from_fn(|l| self[l].shear_compliance))
    }
    #[inline(always)]
    fn keep(&mut self, bits: u64, shear: &Vector3<W>, o: &ContactForces<W>) {
        let (shears, peaks, frictions) = (split3(shear), arr(o.normal_total), arr(o.friction));
        for l in lanes_of(bits) {
            let h = &mut self[l];
            h.shear = shears[l];
            h.peak_force = h.peak_force.max(peaks[l]);
            h.dissipated += frictions[l];
        }
    }
    #[inline(always)]
    fn keep_compliance(&mut self, bits: u64, compliance: W) {
        let compliances = arr(compliance);
        for l in lanes_of(bits) {
            self[l].shear_compliance = compliances[l];
        }
    }
    #[inline(always)]
    fn add_dissipated(&mut self, bits: u64, [e_n, e_s, e_r]: [W; 3]) {
        let (e_n, e_s, e_r) = (arr(e_n), arr(e_s), arr(e_r));
        for l in lanes_of(bits) {
            self[l].dissipated += e_n[l] + e_s[l] + e_r[l];
        }
    }
}

#[derive(Clone, Copy)]
struct WallSlot<W: Wide> {
    ball: usize,
    wall: usize,
    mask: <W as SimdValue>::SimdBool,
    touch: WallTouch<W>,
    dashpot_normal: Vector3<W>,
    dashpot_shear: Vector3<W>,
    rolling: Vector3<W>,
}

/// The state of a group in lanes and the step's scratch.
struct Group<W: Wide> {
    n: usize,
    x: Vec<Vector3<W>>,
    v: Vec<Vector3<W>>,
    w: Vec<Vector3<W>>,
    /// All pairs i < j in the sorted order of the pair list, with one history per lane.
    pairs: Vec<(u32, u32)>,
    pair_history: Vec<[ContactHistory; LANES]>,
    /// Three per ball (cylinder, bottom, lid), one history per lane.
    wall_history: Vec<[ContactHistory; LANES]>,
    /// Per pair and per wall slot, bit l set when lane l's history is active (a compact copy
    /// of the flags: pairs and walls that touch in no lane cost a byte, not four histories).
    pair_open: Vec<u8>,
    wall_open: Vec<u8>,
    /// The pairs closer than 2 r + skin in some lane at the last build, or touching (indices
    /// into `pairs`, in order), and the positions then: a union of the lanes' Verlet lists.
    listed: Vec<u32>,
    reference: Vec<Vector3<W>>,
    /// Builds of `listed` so far.
    rebuilds: u64,
    force: Vec<Vector3<W>>,
    torque: Vec<Vector3<W>>,
    v_mid: Vec<Vector3<W>>,
    w_mid: Vec<Vector3<W>>,
    terms: Vec<BallTerms<W>>,
    body: BodyScratch<W>,
    pair_contacts: Vec<(<W as SimdValue>::SimdBool, PairContact<W>)>,
    walls: Vec<WallSlot<W>>,
    pair_events: [Vec<ImpactEvent>; LANES],
    wall_events: [Vec<ImpactEvent>; LANES],
}

/// Lane `l`'s mill: the group's mill `l`, or its last for the padding lanes.
fn source(l: usize, k: usize) -> usize {
    l.min(k - 1)
}

impl<W: Wide> Group<W> {
    /// The state of `mills` (1 to [`LANES`], one shape) in lanes; lanes beyond the mills repeat
    /// the last mill (their results are dropped).
    #[allow(clippy::needless_range_loop)] // l indexes the lanes of every history
    fn of(mills: &[&mut Mill]) -> Self {
        let k = mills.len();
        let n = mills[0].x.len();
        let m = |l: usize| &*mills[source(l, k)];
        let per_ball = |f: &dyn Fn(&Mill) -> &Vec<Vec3>| (0..n).map(|i| gather3(std::array::from_fn(|l| f(m(l))[i]))).collect();
        let pairs: Vec<(u32, u32)> = (0..n).flat_map(|i| ((i + 1)..n).map(move |j| (i as u32, j as u32))).collect();
        let mut pair_history = vec![std::array::from_fn(|_| ContactHistory::default()); pairs.len()];
        for l in 0..LANES {
            let list = &m(l).neighbors;
            for (slot, h) in list.pairs.iter().zip(&list.histories) {
                pair_history[pair_index(n, slot.i as usize, slot.j as usize)][l] = h.clone();
            }
        }
        let wall_history: Vec<[ContactHistory; LANES]> =
            (0..3 * n).map(|s| std::array::from_fn(|l| m(l).wall_history[s].clone())).collect();
        let open = |h: &[ContactHistory; LANES]| (0..LANES).map(|l| (h[l].active as u8) << l).sum();
        let pair_open = pair_history.iter().map(open).collect();
        let wall_open = wall_history.iter().map(open).collect();
        Self {
            n,
            x: per_ball(&|mill| &mill.x),
            v: per_ball(&|mill| &mill.v),
            w: per_ball(&|mill| &mill.w),
            pairs,
            pair_history,
            wall_history,
            pair_open,
            wall_open,
            listed: Vec::new(),
            reference: Vec::new(),
            rebuilds: 0,
            force: Vec::new(),
            torque: Vec::new(),
            v_mid: vec![Vector3::zeros(); n],
            w_mid: vec![Vector3::zeros(); n],
            terms: vec![BallTerms::default(); n],
            body: BodyScratch::default(),
            pair_contacts: Vec::new(),
            walls: Vec::new(),
            pair_events: Default::default(),
            wall_events: Default::default(),
        }
    }

    /// Positions, velocities and spins back into the mills.
    fn write_balls(&self, mills: &mut [&mut Mill]) {
        for (l, mill) in mills.iter_mut().enumerate() {
            for i in 0..self.n {
                mill.x[i] = lane3(&self.x[i], l);
                mill.v[i] = lane3(&self.v[i], l);
                mill.w[i] = lane3(&self.w[i], l);
            }
        }
    }

    /// The whole state back into the mills: balls, wall histories and flags, and a neighbour
    /// list rebuilt at the positions with the pair histories carried in (as
    /// [`Mill::restore`] does: the list decides which pairs are tested, never their order).
    fn write_back(&self, mills: &mut [&mut Mill]) {
        self.write_balls(mills);
        for (l, mill) in mills.iter_mut().enumerate() {
            for (s, h) in self.wall_history.iter().enumerate() {
                mill.wall_history[s] = h[l].clone();
            }
            for i in 0..self.n {
                mill.wall_open[i] = (0..3).map(|k| (mill.wall_history[3 * i + k].active as u8) << k).sum();
            }
            let mut list = NeighborList::default();
            list.rebuild(&mill.x, mill.radius, mill.cfg.neighbor_skin);
            // The diagnostic count goes on: the mill's builds, the group's, this one.
            list.rebuilds = mill.neighbors.rebuilds + self.rebuilds + 1;
            for k in 0..list.pairs.len() {
                let slot = list.pairs[k];
                let h = &self.pair_history[pair_index(self.n, slot.i as usize, slot.j as usize)][l];
                if *h != ContactHistory::default() {
                    list.set_history(k, h.clone());
                }
            }
            mill.neighbors = list;
        }
    }
}

/// The skin of the lanes' pair list, as a share of the ball radius (1 mm for the paper's balls).
const SKIN_FRACTION: f64 = 0.1;

impl<W: Wide> Group<W> {
    /// Rebuild the union pair list when some ball has moved more than half the skin since the
    /// last build in some lane (always the first time). A pair left out is farther than 2 r +
    /// skin apart at the build in every lane and not touching, and its balls have moved less
    /// than skin / 2 each since: it cannot touch, so the lanes test the same touching pairs in
    /// the same order as with all pairs.
    #[inline(always)]
    fn update_list(&mut self, radius: f64) {
        let skin = SKIN_FRACTION * radius;
        let limit2 = splat::<W>(0.25 * skin * skin);
        // Negated, so that a NaN position rebuilds.
        // A plain loop, not `Iterator::any`: its closure may be left out of line, compiled
        // without AVX (each lane operation a call; measured: 9 % of the group step).
        let mut moved = self.reference.len() != self.n;
        if !moved {
            for (x, x0) in self.x.iter().zip(&self.reference) {
                if (!(x - x0).norm_squared().simd_le(limit2)).any() {
                    moved = true;
                    break;
                }
            }
        }
        if !moved {
            return;
        }
        let cutoff = 2.0 * radius + skin;
        let cutoff2 = splat::<W>(cutoff * cutoff);
        self.listed.clear();
        for (k, &(i, j)) in self.pairs.iter().enumerate() {
            let d2 = (self.x[j as usize] - self.x[i as usize]).norm_squared();
            if (!d2.simd_ge(cutoff2)).any() || self.pair_open[k] != 0 {
                self.listed.push(k as u32);
            }
        }
        self.reference.clone_from(&self.x);
        self.rebuilds += 1;
    }
}

/// Index of pair (i, j), i < j, among all pairs of `n` balls in (i, j) order.
fn pair_index(n: usize, i: usize, j: usize) -> usize {
    i * n - i * (i + 1) / 2 + (j - i - 1)
}

/// The per-lane settings of a group's steps, whose mills run the law `L`.
struct Settings<W: Wide, L: LaneLaw> {
    params: [StepParams<L>; LANES],
    motion: [crate::kinematics::BowlMotion; LANES],
    /// The lanes' laws of the three kinds of contact (ball-ball, ball-wall, ball-lid).
    laws: PairLaws<L::Lanes<W>>,
    /// The rolling resistance, the ball update's settings (the bowl's frame set at each step)
    /// and the weight -m g.
    rolling: Rolling<W>,
    body: BodyParams<W>,
    weight: W,
}

impl<W: Wide, L: LaneLaw> Settings<W, L> {
    fn of(mills: &[&mut Mill], settle: bool) -> Self {
        let k = mills.len();
        let params: [StepParams<L>; LANES] = std::array::from_fn(|l| {
            let m = &*mills[source(l, k)];
            let laws = m.laws.as_law::<L>().expect("the mills of a lane shape run one law");
            if settle {
                m.step_params(m.cfg.local_damping.max(SETTLE_LOCAL_DAMPING), SETTLE_DRAG_RATE, laws)
            } else {
                m.step_params(m.cfg.local_damping, 0.0, laws)
            }
        });
        // Each lane's settings are its mill's own (BodyParams::of, StepParams::rolling), in lanes.
        let bodies = params.map(|p| BodyParams::of(&p));
        let of_bodies = |f: &dyn Fn(&BodyParams) -> f64| gather(bodies.each_ref().map(f));
        let body = BodyParams {
            dt: of_bodies(&|b| b.dt),
            weight: of_bodies(&|b| b.weight),
            alpha: of_bodies(&|b| b.alpha),
            kick_v: of_bodies(&|b| b.kick_v),
            kick_w: of_bodies(&|b| b.kick_w),
            spin_drag: of_bodies(&|b| b.spin_drag),
            has_spin_drag: bodies.iter().any(|b| b.has_spin_drag),
            drag_factor: of_bodies(&|b| b.drag_factor),
            charge_rate: of_bodies(&|b| b.charge_rate),
            body_forces: W::mask(bodies.map(|b| b.body_forces)),
            has_body_forces: bodies.iter().any(|b| b.has_body_forces),
            bowl: BowlFrame { centre: Vector3::zeros(), velocity: Vector3::zeros(), spin: W::splat(0.0) },
        };
        let rolling = params.map(|p| p.rolling());
        Self {
            rolling: Rolling {
                mu_r: gather(rolling.map(|r| r.mu_r)),
                on: W::mask(rolling.map(|r| r.on)),
                radius: gather(rolling.map(|r| r.radius)),
                inertia: gather(rolling.map(|r| r.inertia)),
                dt: gather(rolling.map(|r| r.dt)),
            },
            laws: PairLaws {
                ball_ball: L::gather(params.map(|p| p.laws.ball_ball)),
                ball_wall: L::gather(params.map(|p| p.laws.ball_wall)),
                ball_lid: L::gather(params.map(|p| p.laws.ball_lid)),
            },
            motion: std::array::from_fn(|l| mills[source(l, k)].motion),
            weight: gather(params.map(|p| -p.mass * p.gravity)),
            body,
            params,
        }
    }
}

/// One step of the group at step index `step_index` (time step_index dt); adds each lane's sums
/// to its mill's ledger and records its events. On failure returns the failing lane.
#[inline(always)]
fn step_group<W: Wide, L: LaneLaw>(
    g: &mut Group<W>,
    s: &mut Settings<W, L>,
    mills: &mut [&mut Mill],
    step_index: i64,
) -> std::result::Result<(), usize> {
    let p0 = s.params[0];
    let t = step_index as f64 * p0.dt;
    let bowl: [crate::kinematics::BowlState; LANES] = std::array::from_fn(|l| s.motion[l].at(t));
    let frame = BowlFrame {
        centre: gather3(bowl.map(|b| b.centre)),
        velocity: gather3(bowl.map(|b| b.velocity)),
        spin: gather(bowl.map(|b| b.spin)),
    };
    s.body.bowl = frame;
    let body = s.body;
    let dt = body.dt;
    let zero = W::splat(0.0);
    let n = g.n;
    g.update_list(p0.radius);
    let Group {
        x,
        v,
        w,
        pairs,
        pair_history,
        wall_history,
        pair_open,
        wall_open,
        listed,
        force,
        torque,
        v_mid,
        w_mid,
        terms,
        body: scratch,
        pair_contacts,
        walls,
        pair_events,
        wall_events,
        ..
    } = g;
    for e in pair_events.iter_mut().chain(wall_events.iter_mut()) {
        e.clear();
    }
    pair_contacts.clear();
    walls.clear();
    let weight = Vector3::new(zero, zero, s.weight);
    force.clear();
    force.resize(n, weight);
    torque.clear();
    torque.resize(n, Vector3::zeros());
    let mut sums = StepSums::<W>::default();
    {
        let (x, v, w) = (&x[..], &v[..], &w[..]);
        let c = Contacts::new(&s.laws, s.rolling, frame, p0.geometry, (p0.radius, p0.mass, p0.max_overlap, t), dt);
        let at = Start { x, v, w };
        let mut to = Scatter { force, torque, rolling: s.rolling.on, sums: &mut sums };

        // Ball-ball contacts: the union list's pairs in the pair list's order.
        for &k in listed.iter() {
            let k = k as usize;
            let (i, j) = (pairs[k].0 as usize, pairs[k].1 as usize);
            let found = pair_contact(&c, &at, k, i, j, &mut pair_open[k], &mut pair_history[k], pair_events).map_err(|f| f.lane)?;
            let Some((touching, (pc, released))) = found else { continue };
            scatter_pair(&pc, touching, &mut to);
            if !L::CONSTANT_SHEAR {
                add_where(&mut to.sums.energy[Term::ShearStiffness], touching, released);
            }
            pair_contacts.push((touching, pc));
        }

        // Ball-wall contacts, ball by ball, wall by wall, each scattered at once: the walls'
        // additions still come after the pairs', in the single mill's order.
        for i in 0..n {
            let open = &mut wall_open[3 * i..3 * i + 3];
            if !needs_wall_tests(&c, &x[i], open.iter().any(|&o| o != 0)) {
                continue;
            }
            let ball = at.ball(i);
            for (wi, open) in open.iter_mut().enumerate() {
                let hist = &mut wall_history[3 * i + wi];
                let Some((touching, touch)) = wall_touch(&c, &ball, wi, open, hist, wall_events).map_err(|f| f.lane)? else { continue };
                let (law, extras, released) = wall_law(&c, &ball, wi, touching, &touch, hist);
                scatter_wall(i, touching, &touch, &law, &extras, &mut to);
                if !L::CONSTANT_SHEAR {
                    add_where(&mut to.sums.energy[Term::ShearStiffness], touching, released);
                }
                let (dashpot_normal, dashpot_shear, rolling) = (law.dashpot_normal, law.dashpot_shear, extras.rolling);
                walls.push(WallSlot { ball: i, wall: wi, mask: touching, touch, dashpot_normal, dashpot_shear, rolling });
            }
        }
    }

    // The ball update and its energy terms.
    let run = BallRun { force, torque, x, v, w, v_mid, w_mid, terms };
    if let Err(ball) = crate::step::advance_balls(&body, run, scratch) {
        // The first lane that is not finite at that ball.
        let bad = |l: usize| !(v[ball].norm_squared() + w[ball].norm_squared()).extract(l).is_finite();
        return Err((0..LANES).find(|&l| bad(l)).unwrap_or(0));
    }
    add_ball_energy(body.body_forces, terms, &mut sums);

    // Dissipation at the mid-step velocities, pairs then walls.
    let mid = MidStep { v: v_mid, w: w_mid, omega_bowl: Vector3::new(zero, zero, frame.spin), dt };
    for (mask, pc) in pair_contacts.iter() {
        let e = pair_dissipation(pc, &mid);
        book_dissipation(&mut sums, *mask, &mut pair_history[pc.slot as usize], e);
    }
    for c in walls.iter() {
        let e = wall_dissipation(c.ball, &c.touch, &c.dashpot_normal, &c.dashpot_shear, &c.rolling, &mid);
        book_dissipation(&mut sums, c.mask, &mut wall_history[3 * c.ball + c.wall], e);
    }

    // Each lane's sums into its mill's ledger, its events into its statistics.
    let lane_sums = split_sums(&sums);
    for (l, mill) in mills.iter_mut().enumerate() {
        book_step(&mut mill.ledger, &lane_sums[l]);
        pair_events[l].iter().chain(wall_events[l].iter()).for_each(|e| mill.impacts.record(*e));
    }
    Ok(())
}

/// A group's step sums as each lane's own.
#[inline(always)]
fn split_sums<W: Wide>(sums: &StepSums<W>) -> [StepSums; LANES] {
    let (energy, strain) = (sums.energy.0.map(arr), arr(sums.strain));
    std::array::from_fn(|l| StepSums { energy: Terms(std::array::from_fn(|k| energy[k][l])), strain: strain[l], max_speed: 0.0 })
}

/// The group of `mills` in lane type `W`: made, stepped `n_steps` times (sampling every
/// `every`, 0: never), written back; on failure the failing lane (the caller restores the
/// mills).
#[inline(always)]
fn run_as<W: Wide, L: LaneLaw>(mills: &mut [&mut Mill], settle: bool, n_steps: u64, every: u64) -> std::result::Result<(), usize> {
    let mut group = Group::<W>::of(mills);
    let mut settings = Settings::<W, L>::of(mills, settle);
    run_group_loop(&mut group, &mut settings, mills, n_steps, every)?;
    group.write_back(mills);
    Ok(())
}

/// [`run_as`] in AVX registers ([`F64x4Avx`]), the group step compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn run_avx2<L: LaneLaw>(mills: &mut [&mut Mill], settle: bool, n_steps: u64, every: u64) -> std::result::Result<(), usize> {
    run_as::<F64x4Avx, L>(mills, settle, n_steps, every)
}

/// The group run at the widest lanes this CPU has: AVX registers when it has AVX2 (and the
/// AVX2 copies are allowed, [`crate::step::uses_avx2`]), else [`F64x4`] in the baseline copy;
/// compiled once per law, the mills' law `L` (`_laws`, the first mill's: one type for all).
fn run_group<L: LaneLaw>(
    _laws: PairLaws<L>,
    mills: &mut [&mut Mill],
    settle: bool,
    n_steps: u64,
    every: u64,
) -> std::result::Result<(), usize> {
    #[cfg(target_arch = "x86_64")]
    if crate::step::uses_avx2() {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { run_avx2::<L>(mills, settle, n_steps, every) };
    }
    run_as::<F64x4, L>(mills, settle, n_steps, every)
}

#[inline(always)]
fn run_group_loop<W: Wide, L: LaneLaw>(
    g: &mut Group<W>,
    s: &mut Settings<W, L>,
    mills: &mut [&mut Mill],
    n_steps: u64,
    sample_every: u64,
) -> std::result::Result<(), usize> {
    let mut step_index = mills[0].step_index;
    let set_index = |mills: &mut [&mut Mill], index: i64| mills.iter_mut().for_each(|m| m.step_index = index);
    for _ in 0..n_steps {
        step_group(g, s, mills, step_index)?;
        step_index += 1;
        if sample_every > 0 && (step_index as u64).is_multiple_of(sample_every) {
            set_index(mills, step_index);
            g.write_balls(mills);
            for (l, mill) in mills.iter_mut().enumerate() {
                mill.sample();
                mill.check_energy().map_err(|_| l)?;
            }
        }
    }
    set_index(mills, step_index);
    g.write_balls(mills);
    if sample_every > 0 && n_steps > 0 && !(step_index as u64).is_multiple_of(sample_every) {
        mills.iter_mut().for_each(|m| m.sample());
    }
    Ok(())
}

/// Settle `mills` (one [`LaneShape`], not yet milling) in lockstep, as [`Mill::settle`] each;
/// a group that fails in any lane settles each mill on the plain path instead.
pub fn settle_in_lanes(mills: &mut [&mut Mill]) -> Vec<Result<()>> {
    in_lanes(mills, true, 0.0, 0.0)
}

/// Mill `mills` (one [`LaneShape`], settled) for `seconds`, sampling every `sample_interval`, in
/// lockstep, as [`Mill::run`] each; a group that fails in any lane runs each mill on the plain
/// path from where the group started instead (so errors are the single runs' own).
pub fn run_in_lanes(mills: &mut [&mut Mill], seconds: f64, sample_interval: f64) -> Vec<Result<()>> {
    in_lanes(mills, false, seconds, sample_interval)
}

fn in_lanes(mills: &mut [&mut Mill], settle: bool, seconds: f64, sample_interval: f64) -> Vec<Result<()>> {
    let plain = |mills: &mut [&mut Mill]| -> Vec<Result<()>> {
        mills.iter_mut().map(|m| if settle { m.settle() } else { m.run(seconds, sample_interval) }).collect()
    };
    let shape = mills.first().and_then(|m| lane_shape(m));
    let valid = crate::config::check_duration("seconds", seconds).is_ok()
        && crate::config::check_duration("sample_interval", sample_interval).is_ok();
    let alike = shape.is_some() && mills.iter().all(|m| lane_shape(m) == shape) && mills.iter().all(|m| m.milling != settle);
    if mills.len() < 2 || mills.len() > LANES || !alike || !valid {
        return plain(mills);
    }
    let start = std::time::Instant::now();
    let saved: Vec<Mill> = mills.iter().map(|m| (**m).clone()).collect();
    let dt = mills[0].cfg.dt();
    let (n_steps, every) = if settle {
        ((-mills[0].step_index).max(0) as u64, 0)
    } else {
        let every = if sample_interval > 0.0 { ((sample_interval / dt).round() as u64).max(1) } else { 0 };
        ((seconds / dt).round() as u64, every)
    };
    // The one match over the laws of a group (its lane shape gave them one law).
    let outcome = with_laws!(mills[0].laws, laws => run_group(laws, mills, settle, n_steps, every));
    if outcome.is_err() {
        for (m, s) in mills.iter_mut().zip(saved) {
            **m = s;
        }
        return plain(mills);
    }
    let elapsed = start.elapsed().as_secs_f64();
    for m in mills.iter_mut() {
        m.wall_seconds += elapsed;
        m.lane_steps += n_steps;
        if settle {
            m.settle_steps_run += n_steps;
            m.begin_milling();
        }
    }
    (0..mills.len()).map(|_| Ok(())).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{CoulombNormal, DashpotMode, ShearHistory, TangentialSpring};
    use crate::contact::{ContactForces, HertzMindlinLaw, HertzSpring, LinearContactLaw, MindlinShear, StiffnessDashpots};
    use crate::contact::{LawIn, StiffnessChange};
    use crate::math::SplitMix64;

    /// The bits of every output of a law's step.
    fn bits(o: &ContactForces, shear: &Vec3) -> Vec<u64> {
        let mut out: Vec<u64> = [o.force, o.dashpot_normal, o.dashpot_shear, *shear]
            .iter()
            .flat_map(|v| v.iter().map(|c| c.to_bits()).collect::<Vec<_>>())
            .collect();
        out.extend([o.normal_spring, o.normal_total, o.strain_energy, o.friction].map(f64::to_bits));
        out.push(o.sliding as u64);
        out
    }

    fn lane_bits<W: Wide>(o: &ContactForces<W>, shear: &Vector3<W>, l: usize) -> Vec<u64> {
        let one = ContactForces {
            force: lane3(&o.force, l),
            dashpot_normal: lane3(&o.dashpot_normal, l),
            dashpot_shear: lane3(&o.dashpot_shear, l),
            normal_spring: o.normal_spring.extract(l),
            normal_total: o.normal_total.extract(l),
            sliding: (o.sliding.bitmask() >> l) & 1 == 1,
            strain_energy: o.strain_energy.extract(l),
            friction: o.friction.extract(l),
        };
        bits(&one, &lane3(shear, l))
    }

    /// Random laws of both kinds: (PFC's linear law, Hertz–Mindlin) of one mode and variants.
    fn random_laws(
        u: &mut impl FnMut(f64, f64) -> f64,
        mode: DashpotMode,
        coulomb: CoulombNormal,
        history: ShearHistory,
    ) -> (LinearContactLaw, HertzMindlinLaw) {
        let k = u(1e8, 3e9);
        let beta = if u(0.0, 1.0) < 0.2 { 0.0 } else { u(0.0, 0.9) };
        let linear = LinearContactLaw::new(k, k, k * u(0.5, 1.0), k, u(0.0, 0.5), beta, beta, u(1e-3, 2e-2), mode);
        // Hertz factors 4/3 Y* sqrt(R*) and 8 G* sqrt(R*) of moduli 1-200 GPa, radii 1-10 mm.
        let (y, r) = (u(1e9, 2e11), u(1e-3, 1e-2));
        let a_n = if u(0.0, 1.0) < 0.2 { 0.0 } else { u(0.0, 2.0) };
        let hertz = HertzMindlinLaw::of_parts(
            HertzSpring::new(y, r),
            StiffnessDashpots::new(a_n, a_n * u(0.5, 1.0), u(1e-3, 2e-2)),
            MindlinShear::new(y * u(0.3, 0.5), r),
            u(0.0, 0.5),
            mode,
        );
        (linear.with_variants(coulomb, history), hertz.with_variants(coulomb, history))
    }

    #[test]
    fn the_laws_in_lanes_equal_the_f64_laws_lane_by_lane_bit_for_bit() {
        laws_in_lanes_equal_the_f64_laws::<F64x4>();
    }

    /// The AVX register type in a function compiled for AVX2, as the group step runs it.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn laws_in_avx_lanes() {
        laws_in_lanes_equal_the_f64_laws::<F64x4Avx>();
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_laws_in_avx_lanes_equal_the_f64_laws_lane_by_lane_bit_for_bit() {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            unsafe { laws_in_avx_lanes() };
        } else {
            eprintln!("no AVX2 on this CPU: the AVX lane type is not tested here");
        }
    }

    #[inline(always)]
    fn laws_in_lanes_equal_the_f64_laws<W: Wide>() {
        // Random contacts through every branch: stuck and sliding, tension limited or not,
        // the stored shear turned onto a new plane or not (zero, parallel, tilted), zero
        // approach speeds and overlaps; every dashpot mode and both variants; four different
        // laws at once, of each kind (linear, Hertz–Mindlin).
        let mut rng = SplitMix64::new(42);
        let mut u = move |lo: f64, hi: f64| lo + (hi - lo) * rng.uniform();
        let mut seen = [[0usize; 4]; 2];
        for mode in [DashpotMode::Full, DashpotMode::NoTension, DashpotMode::NoShearWhileSliding, DashpotMode::NoTensionNoShearWhileSliding]
        {
            for coulomb in [CoulombNormal::Spring, CoulombNormal::Total] {
                for history in [ShearHistory::Rotate, ShearHistory::Project] {
                    for k in 0..500 {
                        let laws: [(LinearContactLaw, HertzMindlinLaw); LANES] =
                            std::array::from_fn(|_| random_laws(&mut u, mode, coulomb, history));
                        let mut shears = [Vec3::zeros(); LANES];
                        let mut args = Vec::new();
                        for (l, shear) in shears.iter_mut().enumerate() {
                            let n = Vec3::new(u(-1.0, 1.0), u(-1.0, 1.0), u(-1.0, 1.0)).normalize();
                            let kind = u(0.0, 4.0) as usize;
                            *shear = match kind {
                                0 => Vec3::zeros(),
                                1 => n * u(-10.0, 10.0),
                                _ => Vec3::new(u(-1.0, 1.0), u(-1.0, 1.0), u(-1.0, 1.0)) * u(0.0, 1e3),
                            };
                            let mut v = Vec3::new(u(-3.0, 3.0), u(-3.0, 3.0), u(-3.0, 3.0));
                            if l == 3 && kind == 0 {
                                v = Vec3::zeros();
                            }
                            let overlap = if l == 2 && kind == 1 { 0.0 } else { u(0.0, 1e-5) };
                            args.push((overlap, n, v));
                        }
                        // Stored compliances about a Hertz contact's 1/k_t (~2e-8 m/N), or 0 (a
                        // contact's first step).
                        let compliances: [f64; LANES] = std::array::from_fn(|l| if l == 1 { 0.0 } else { u(0.0, 1e-7) });
                        // Every other group of Hertz laws with the total-displacement spring.
                        let form = if k % 2 == 0 { TangentialSpring::Incremental } else { TangentialSpring::Total };
                        let (linear, hertz) = (laws.map(|l| l.0), laws.map(|l| l.1.with_tangential_spring(form)));
                        let what = format!("{mode:?} {coulomb:?} {history:?} {form:?}");
                        check_lanes::<W, _>(linear, &shears, compliances, &args, &mut seen[0], &format!("linear {what}"));
                        check_lanes::<W, _>(hertz, &shears, compliances, &args, &mut seen[1], &format!("hertz {what}"));
                    }
                }
            }
        }
        // Every branch was taken by both laws, and lanes disagreed about sliding (the masks
        // were used).
        assert!(seen.iter().flatten().all(|&c| c > 100), "{seen:?}");
    }

    /// Four laws of one kind run as one over lanes `W` on contacts `shears`, `args` (overlap,
    /// normal, relative velocity), each lane against its own law's f64 step, bit for bit (with
    /// the stored compliances `compliances` and what the change of k_t released); the
    /// branches seen counted into `seen` (sliding, stuck, tension limited, lanes that disagree).
    #[inline(always)]
    fn check_lanes<W: Wide, L: LaneLaw>(
        laws: [L; LANES],
        shears: &[Vec3; LANES],
        compliances: [f64; LANES],
        args: &[(f64, Vec3, Vec3)],
        seen: &mut [usize; 4],
        what: &str,
    ) {
        let dt = 2.5e-7;
        let lanes_law = L::gather::<W>(laws);
        let mut shear = gather3(*shears);
        let mut change = StiffnessChange::at(gather::<W>(compliances));
        let o = lanes_law.apply_tracked(
            &mut shear,
            &mut change,
            gather(std::array::from_fn(|l| args[l].0)),
            &gather3(std::array::from_fn(|l| args[l].1)),
            &gather3(std::array::from_fn(|l| args[l].2)),
            splat(dt),
        );
        for l in 0..LANES {
            let mut one = shears[l];
            let mut one_change = StiffnessChange::at(compliances[l]);
            let (overlap, n, v) = args[l];
            let single = crate::contact::LawIn::<f64>::apply_tracked(&laws[l], &mut one, &mut one_change, overlap, &n, &v, dt);
            assert_eq!(lane_bits(&o, &shear, l), bits(&single, &one), "{what} lane {l}");
            let lane_change = [change.compliance.extract(l), change.energy.extract(l)].map(f64::to_bits);
            assert_eq!(lane_change, [one_change.compliance, one_change.energy].map(f64::to_bits), "{what} lane {l}: k_t change");
            seen[0] += single.sliding as usize;
            seen[1] += (!single.sliding) as usize;
            seen[2] += (single.normal_total == 0.0 && single.normal_spring > 0.0) as usize;
            seen[3] += (o.sliding.bitmask() != 0 && o.sliding.bitmask() != 0b1111) as usize;
        }
    }

    /// Four settled paper mills (other speeds and seeds; with `effects`, rolling resistance,
    /// air drag and charge damping on in some lanes, off in others, at other values; with
    /// `hertz`, Hertz–Mindlin with other restitutions of the balls, walls and lid), 5 ms of
    /// milling each in a group (in AVX registers with `avx`), against each mill's own single
    /// run: ledger and state bit for bit.
    fn assert_group_equals_single_runs(effects: bool, hertz: bool, avx: bool) {
        let config = |k: usize| {
            let speed_rpm = 200.0 + 100.0 * k as f64;
            let mut cfg =
                crate::MillConfig { speed_rpm, seed: 1 + k as u64, settle_seconds: 0.005, dt: Some(2.5e-7), ..Default::default() };
            if effects {
                cfg.rolling_friction = [0.05, 0.0, 0.02, 0.1][k];
                cfg.air_drag_cd = [0.0, 800.0, 0.0, 1600.0][k];
                cfg.charge_damping = [0.0, 0.0, 25.0, 50.0][k];
            }
            if hertz {
                cfg.contact_law = crate::config::ContactLawKind::HertzMindlin;
                cfg.ball_restitution = [0.8, 0.5, 0.9, 0.7][k];
                cfg.wall_restitution = [0.6, 0.8, 0.95, 0.7][k];
                cfg.lid_restitution = [0.9, 0.6, 0.8, 0.5][k];
                cfg.dt = None;
            }
            cfg
        };
        // One step for all (mills of other steps do not share lanes): the smallest recommended.
        let dt = (0..4).map(|k| config(k).dt()).fold(f64::INFINITY, f64::min);
        let settled: Vec<Mill> = (0..4)
            .map(|k| {
                let mut m = Mill::new(crate::MillConfig { dt: Some(dt), ..config(k) }).expect("valid");
                m.settle().expect("stable");
                m
            })
            .collect();
        assert!(settled.iter().all(|m| lane_shape(m).is_some() && lane_shape(m) == lane_shape(&settled[0])), "one lane shape");
        let n_steps = (0.005 / dt).round() as u64;
        let state_bits = |m: &mut Mill| {
            let mut out: Vec<u64> = m.ledger().values().map(f64::to_bits).to_vec();
            let s = m.state();
            out.extend(s.positions.iter().chain(&s.velocities).chain(&s.spins).flat_map(|v| v.iter().map(|c| c.to_bits())));
            out
        };
        let mut grouped = settled.clone();
        let mut refs: Vec<&mut Mill> = grouped.iter_mut().collect();
        with_laws!(refs[0].laws, laws => run_typed(laws, &mut refs, n_steps, avx)).expect("stable");
        for (l, (m, start)) in grouped.iter_mut().zip(&settled).enumerate() {
            let mut single = start.clone();
            single.run(n_steps as f64 * dt, 0.0).expect("stable");
            assert_eq!(state_bits(m), state_bits(&mut single), "lane {l}");
            // The effects acted where they are on, and only there.
            let (cfg, ledger) = (&start.cfg, m.ledger());
            assert!(ledger[Term::WallWork] > 0.0 && ledger[Term::Friction] > 0.0, "lane {l}");
            assert_eq!(ledger[Term::Rolling] != 0.0, cfg.rolling_friction > 0.0, "lane {l}");
            assert_eq!(ledger[Term::AirDrag] != 0.0, cfg.air_drag_cd > 0.0, "lane {l}");
            assert_eq!(ledger[Term::ChargeDamping] != 0.0, cfg.charge_damping > 0.0, "lane {l}");
        }
    }

    /// `n_steps` of milling of `mills` (law `L`) in a group, in AVX registers with `avx`.
    fn run_typed<L: LaneLaw>(_laws: PairLaws<L>, mills: &mut [&mut Mill], n_steps: u64, avx: bool) -> std::result::Result<(), usize> {
        if avx {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the caller checked that the CPU has AVX2.
            return unsafe { run_avx2::<L>(mills, false, n_steps, 0) };
        }
        run_as::<F64x4, L>(mills, false, n_steps, 0)
    }

    #[test]
    fn both_lane_types_step_a_group_as_its_single_runs_bit_for_bit() {
        #[cfg(target_arch = "x86_64")]
        let avx2 = std::arch::is_x86_feature_detected!("avx2");
        #[cfg(not(target_arch = "x86_64"))]
        let avx2 = false;
        for (effects, hertz) in [(false, false), (true, false), (false, true), (true, true)] {
            assert_group_equals_single_runs(effects, hertz, false);
            if avx2 {
                assert_group_equals_single_runs(effects, hertz, true);
            }
        }
    }

    #[test]
    fn pair_index_counts_pairs_in_list_order() {
        let n = 6;
        let mut k = 0;
        for i in 0..n {
            for j in (i + 1)..n {
                assert_eq!(pair_index(n, i, j), k);
                k += 1;
            }
        }
    }
}
