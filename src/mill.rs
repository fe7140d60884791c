//! The step loop: a charge of balls in the moving bowl, settled at rest under gravity, then milled.
//!
//! One step: kinematics at t_n -> neighbour list -> ball-ball and ball-wall contacts (forces,
//! shear histories, friction) -> body forces -> local damping and leapfrog update of every ball
//! -> dashpot and rolling dissipation at the mid-step velocities -> ledger.

use crate::config::{MillConfig, check_duration};
use crate::contact::material::with_laws;
use crate::contact::{ContactLaws, Law, PairLaws};
use crate::energy::{EnergyLedger, Term};
use crate::error::{Error, Result};
use crate::impacts::{ContactHistory, ImpactStats};
use crate::kinematics::{BowlMotion, BowlState};
use crate::math::Vec3;
use crate::monitor::Series;
use crate::neighbors::NeighborList;
use crate::step::{Balls, StepParams, Workspace};
use crate::walls::Bowl;
use std::sync::Arc;

/// Local damping used while settling, whatever the milling value (PFC's customary 0.7).
pub const SETTLE_LOCAL_DAMPING: f64 = 0.7;
/// Viscous drag rate on ball rotation while settling [1/s]. Local damping alone cannot stop a
/// ball that rolls freely on the flat bottom (its unbalanced force and moment are zero), so the
/// settle phase adds this drag on spin; friction then stops the translation. Off while milling.
pub const SETTLE_DRAG_RATE: f64 = 30.0;
/// Steps between two checks for an interruption in [`Mill::run_with_check`] (~0.15 s of wall time).
pub const CHECK_STEPS: u64 = 200_000;
/// Energy created without input, as a share of the energy turned over, at which a run is stopped
/// as unstable (the default dt keeps the balance to ~1e-4; a blow-up breaks it by far more).
pub const ENERGY_GROWTH_LIMIT: f64 = 0.05;

/// Smallest charge stepped on the thread pool: below it the phases are too short to share.
pub const PARALLEL_MIN_BALLS: usize = 256;

/// Full dynamic state of a mill, enough to resume a run bit for bit.
#[derive(Clone, Debug, PartialEq)]
pub struct MillState {
    /// Step index: negative while settling, 0 at the start of milling; time = index * dt.
    pub step_index: i64,
    /// Ball centres [m], lab frame.
    pub positions: Vec<Vec3>,
    /// Ball velocities at the last half step [m/s], lab frame.
    pub velocities: Vec<Vec3>,
    /// Ball angular velocities at the last half step [rad/s], lab frame.
    pub spins: Vec<Vec3>,
    /// Ball-ball contact histories that are active: (i, j, history).
    pub pair_contacts: Vec<(u32, u32, ContactHistory)>,
    /// Ball-wall contact histories, three per ball (cylinder, bottom, lid).
    pub wall_contacts: Vec<ContactHistory>,
    /// Energy sums.
    pub ledger: EnergyLedger,
    /// Whether milling has begun (the ledger counts from then).
    pub milling: bool,
}

/// A planetary mill with its charge.
#[derive(Clone, Debug)]
pub struct Mill {
    pub(crate) cfg: MillConfig,
    pub(crate) motion: BowlMotion,
    pub(crate) bowl: Bowl,
    pub(crate) radius: f64,
    pub(crate) mass: f64,
    pub(crate) inertia: f64,
    /// The contact laws of the run, picked once from `contact_law` (the material step).
    pub(crate) laws: ContactLaws,
    pub(crate) step_index: i64,
    pub(crate) milling: bool,
    pub(crate) x: Vec<Vec3>,
    pub(crate) v: Vec<Vec3>,
    pub(crate) w: Vec<Vec3>,
    pub(crate) neighbors: NeighborList,
    pub(crate) wall_history: Vec<ContactHistory>,
    /// Per ball, which of its three wall histories are active (bit k: `wall_history[3 i + k]`).
    pub(crate) wall_open: Vec<u8>,
    pub(crate) workspace: Workspace,
    pub(crate) threads: usize,
    pub(crate) pool: Option<Arc<rayon::ThreadPool>>,
    pub(crate) ledger: EnergyLedger,
    pub(crate) impacts: ImpactStats,
    pub(crate) series: Series,
    pub(crate) wall_seconds: f64,
    /// Steps of the settle phase run by this mill (see [`Mill::settle_steps_run`]).
    pub(crate) settle_steps_run: u64,
    /// Steps run in the lanes of a batch group (see [`Mill::lane_steps`]).
    pub(crate) lane_steps: u64,
}

impl Mill {
    /// Build the mill of `cfg` and place its balls at random, without overlap, in the bowl
    /// (seeded by `cfg.seed`). The balls start at rest; call [`Mill::settle`] next.
    pub fn new(cfg: MillConfig) -> Result<Self> {
        // Validate before placing: the placement sizes its grid from the settings.
        cfg.validate()?;
        let positions = place_balls(&cfg)?;
        Self::with_positions(cfg, positions)
    }

    /// Build the mill of `cfg` with its balls at the given centres in bowl coordinates (e.g.
    /// [`crate::packing::lattice_pile`]): one per ball, inside the bowl, without overlaps.
    pub fn with_positions(cfg: MillConfig, positions: Vec<Vec3>) -> Result<Self> {
        cfg.validate()?;
        let r = cfg.ball_radius;
        if positions.len() != cfg.n_balls {
            return Err(Error::State(format!("{} positions for {} balls", positions.len(), cfg.n_balls)));
        }
        let inside = |p: &Vec3| {
            p.iter().all(|c| c.is_finite())
                && p.x.hypot(p.y) <= (cfg.bowl_radius - r) * (1.0 + 1e-12)
                && p.z >= r
                && p.z <= cfg.bowl_height - r
        };
        if let Some(k) = positions.iter().position(|p| !inside(p)) {
            return Err(Error::State(format!("ball {k} at {:?} is not inside the bowl", positions[k].as_slice())));
        }
        let mut list = NeighborList::default();
        list.rebuild(&positions, r, 0.0);
        if let Some(s) = list.pairs.first() {
            return Err(Error::State(format!("balls {} and {} overlap", s.i, s.j)));
        }
        Ok(Self::assemble(cfg, positions))
    }

    /// The mill of a validated `cfg` with its balls at `positions` (bowl coordinates), at rest
    /// and before its settle, without checking the positions.
    fn assemble(cfg: MillConfig, positions: Vec<Vec3>) -> Self {
        // dt is fixed here: an unset step becomes the recommended one, read at every step.
        let cfg = cfg.resolved();
        let mass = cfg.ball_mass();
        let inertia = cfg.ball_inertia();
        let r = cfg.ball_radius;
        // A validated config has reachable restitutions: the laws build.
        let laws = ContactLaws::of(&cfg).expect("the contact laws of a validated config");
        let n = positions.len();
        let settle_steps = (cfg.settle_seconds / cfg.dt()).round() as i64;
        let motion = BowlMotion::new(&cfg);
        // The bowl sits at its milling start position; shift the charge into it.
        let centre = motion.at(0.0).centre;
        let x: Vec<Vec3> = positions.iter().map(|p| p + centre).collect();
        Self {
            bowl: Bowl { radius: cfg.bowl_radius, height: cfg.bowl_height },
            motion,
            radius: r,
            mass,
            inertia,
            laws,
            step_index: -settle_steps,
            milling: false,
            v: vec![Vec3::zeros(); n],
            w: vec![Vec3::zeros(); n],
            neighbors: NeighborList::default(),
            wall_history: vec![ContactHistory::default(); 3 * n],
            wall_open: vec![0; n],
            workspace: Workspace::default(),
            threads: 1,
            pool: None,
            ledger: EnergyLedger::default(),
            impacts: ImpactStats::default(),
            series: Series::default(),
            wall_seconds: 0.0,
            settle_steps_run: 0,
            lane_steps: 0,
            x,
            cfg,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &MillConfig {
        &self.cfg
    }

    /// Milling time [s] (negative while settling).
    pub fn time(&self) -> f64 {
        self.step_index as f64 * self.cfg.dt()
    }

    /// Steps taken since the start of milling (negative while settling).
    pub fn step_index(&self) -> i64 {
        self.step_index
    }

    /// Whether milling has begun.
    pub fn is_milling(&self) -> bool {
        self.milling
    }

    /// Ball centres [m], lab frame.
    pub fn positions(&self) -> &[Vec3] {
        &self.x
    }

    /// Ball velocities at the last half step [m/s], lab frame.
    pub fn velocities(&self) -> &[Vec3] {
        &self.v
    }

    /// Ball angular velocities at the last half step [rad/s], lab frame.
    pub fn spins(&self) -> &[Vec3] {
        &self.w
    }

    /// The bowl's motion now.
    pub fn bowl_state(&self) -> BowlState {
        self.motion.at(self.time().max(0.0))
    }

    /// Ball centres in bowl coordinates [m].
    pub fn positions_bowl(&self) -> Vec<Vec3> {
        let s = self.bowl_state();
        self.x.iter().map(|x| s.to_bowl(x)).collect()
    }

    /// The energy sums, with the kinetic energy brought up to date.
    pub fn ledger(&mut self) -> &EnergyLedger {
        self.ledger.kinetic = self.kinetic_lab();
        &self.ledger
    }

    /// Impact statistics since the start of milling.
    pub fn impacts(&self) -> &ImpactStats {
        &self.impacts
    }

    /// Keep a full log of impact events (off by default: statistics only).
    pub fn set_keep_impact_log(&mut self, keep: bool) {
        self.impacts.keep_log = keep;
    }

    /// The sampled time series.
    pub fn series(&self) -> &Series {
        &self.series
    }

    /// Mutable access to the series (to choose what is recorded).
    pub fn series_mut(&mut self) -> &mut Series {
        &mut self.series
    }

    /// Ball pairs in the neighbour list now (closer than 2 r + skin at the last build, or
    /// touching).
    pub fn listed_pairs(&self) -> usize {
        self.neighbors.pairs.len()
    }

    /// Neighbour-list rebuilds so far.
    pub fn neighbor_rebuilds(&self) -> u64 {
        self.neighbors.rebuilds
    }

    /// Total kinetic energy, translation + rotation, lab frame [J] (paper Eq. 7).
    pub fn kinetic_lab(&self) -> f64 {
        let t: f64 = self.v.iter().map(|v| v.norm_squared()).sum();
        let r: f64 = self.w.iter().map(|w| w.norm_squared()).sum();
        0.5 * self.mass * t + 0.5 * self.inertia * r
    }

    /// Kinetic energy relative to the bowl's rigid motion [J]: ball velocity minus the bowl
    /// velocity at the ball centre, spin minus the bowl spin.
    pub fn kinetic_bowl(&self) -> f64 {
        let s = self.bowl_state();
        let omega = Vec3::new(0.0, 0.0, s.spin);
        let t: f64 = self.x.iter().zip(&self.v).map(|(x, v)| (v - s.point_velocity(x)).norm_squared()).sum();
        let r: f64 = self.w.iter().map(|w| (w - omega).norm_squared()).sum();
        0.5 * self.mass * t + 0.5 * self.inertia * r
    }

    /// Run the settle phase (if not done yet) and start milling: the bowl is at rest at its start
    /// position, gravity acts and local damping is raised to at least [`SETTLE_LOCAL_DAMPING`].
    pub fn settle(&mut self) -> Result<()> {
        let start = std::time::Instant::now();
        let outcome = self.in_pool(Self::settle_here);
        // Counted here, so that a settle called on its own (as `simulate` does before its
        // progress chunks) is in `wall_seconds` as one inside `run` is.
        self.wall_seconds += start.elapsed().as_secs_f64();
        outcome
    }

    /// Run `f` inside the thread pool (if any): the phases of each step then fork and join
    /// among awake workers, instead of waking the pool five times a step.
    fn in_pool<R: Send>(&mut self, f: impl FnOnce(&mut Self) -> R + Send) -> R {
        match self.pool.clone() {
            // A charge that steps serially runs on the caller's thread: moving it onto a pool
            // worker gains nothing and hands the whole run to another thread.
            Some(pool) if self.x.len() >= PARALLEL_MIN_BALLS => pool.install(|| f(self)),
            _ => f(self),
        }
    }

    fn settle_here(&mut self) -> Result<()> {
        if self.milling {
            return Ok(());
        }
        // The law is matched once here; the settle loop is compiled for each.
        with_laws!(self.laws, laws => self.settle_with(laws))
    }

    fn settle_with<L: Law>(&mut self, laws: PairLaws<L>) -> Result<()> {
        let mut params = self.step_params(self.cfg.local_damping.max(SETTLE_LOCAL_DAMPING), SETTLE_DRAG_RATE, laws);
        let rest_speed = self.cfg.settle_rest_speed;
        if rest_speed > 0.0 {
            // Steps the charge must stay below the rest speed for (at least one).
            let hold = ((self.cfg.settle_rest_seconds / self.cfg.dt()).round() as i64).max(1);
            let mut quiet = 0;
            while self.step_index < 0 {
                self.step(&mut params)?;
                self.settle_steps_run += 1;
                quiet = if self.at_rest(rest_speed) { quiet + 1 } else { 0 };
                if quiet >= hold {
                    // At rest: milling starts now. The disc is at rest for any t <= 0, so
                    // the clock jumps to 0 without moving the bowl.
                    self.step_index = 0;
                }
            }
        } else {
            while self.step_index < 0 {
                self.step(&mut params)?;
                self.settle_steps_run += 1;
            }
        }
        self.begin_milling();
        Ok(())
    }

    /// Whether every ball moves slower than `speed` [m/s] relative to the bowl, in translation
    /// and in spin times its radius (the settle's rest criterion, `settle_rest_speed`).
    fn at_rest(&self, speed: f64) -> bool {
        let s = self.bowl_state();
        let omega = Vec3::new(0.0, 0.0, s.spin);
        let (limit2, r) = (speed * speed, self.radius);
        self.x.iter().zip(&self.v).all(|(x, v)| (v - s.point_velocity(x)).norm_squared() < limit2)
            && self.w.iter().all(|w| ((w - omega) * r).norm_squared() < limit2)
    }

    /// Steps the settle phase ran (fewer than `settle_seconds / dt` when it ended at rest
    /// before its cap, `settle_rest_speed`); 0 before the settle. A copy of a settled mill
    /// ([`Mill::settled_copy_for`]) keeps its source's count; a mill continued in another
    /// process ([`Mill::continue_settled`]) counts 0.
    pub fn settle_steps_run(&self) -> u64 {
        self.settle_steps_run
    }

    /// Steps this mill ran in the lanes of a batch group ([`crate::lanes`], settle and milling)
    /// rather than alone: a diagnostic (the results are the same bit for bit either way).
    pub fn lane_steps(&self) -> u64 {
        self.lane_steps
    }

    /// Restart the energy sums and impact statistics from the current state (done at the start
    /// of milling; useful after [`Mill::restore`] of a hand-made state).
    pub fn reset_ledger(&mut self) {
        self.ledger.kinetic = self.kinetic_lab();
        self.ledger.restart();
        self.impacts.clear();
        // Contacts open now count from now: their dissipation from here on belongs to the new
        // sums, and a resting contact carried over from the settle phase is no impact.
        let now = self.time();
        let restart = |h: &mut ContactHistory| {
            if h.active {
                h.t_start = now;
                h.approach_speed = 0.0;
                h.peak_force = 0.0;
                h.dissipated = 0.0;
            }
        };
        self.neighbors.histories.iter_mut().for_each(restart);
        self.wall_history.iter_mut().for_each(restart);
    }

    pub(crate) fn begin_milling(&mut self) {
        self.milling = true;
        self.reset_ledger();
        self.series.clear();
        self.sample();
    }

    /// Mill for `n_steps` steps, sampling the series every `sample_every` steps (0: never).
    /// Settles first if that has not been done.
    pub fn run_steps(&mut self, n_steps: u64, sample_every: u64) -> Result<()> {
        self.in_pool(|mill| mill.run_steps_here(n_steps, sample_every))
    }

    fn run_steps_here(&mut self, n_steps: u64, sample_every: u64) -> Result<()> {
        let start = std::time::Instant::now();
        self.settle_here()?;
        let outcome = with_laws!(self.laws, laws => self.mill_with(laws, n_steps, sample_every));
        self.wall_seconds += start.elapsed().as_secs_f64();
        outcome
    }

    /// `n_steps` milling steps with the laws `laws`, sampling every `sample_every` steps.
    fn mill_with<L: Law>(&mut self, laws: PairLaws<L>, n_steps: u64, sample_every: u64) -> Result<()> {
        let mut params = self.step_params(self.cfg.local_damping, 0.0, laws);
        let mut outcome = Ok(());
        for _ in 0..n_steps {
            if let Err(e) = self.step(&mut params) {
                outcome = Err(e);
                break;
            }
            if sample_every > 0 && (self.step_index as u64).is_multiple_of(sample_every) {
                self.sample();
                if let Err(e) = self.check_energy() {
                    outcome = Err(e);
                    break;
                }
            }
        }
        // Close the series at the end of the run, so that its last sample is the final state.
        if outcome.is_ok() && sample_every > 0 && n_steps > 0 && !(self.step_index as u64).is_multiple_of(sample_every) {
            self.sample();
        }
        outcome
    }

    /// Stop when the ledger shows energy appearing without input: the stored and dissipated
    /// energy exceed what the walls and gravity supplied by more than [`ENERGY_GROWTH_LIMIT`] of
    /// the energy turned over. Checked at every sample.
    pub(crate) fn check_energy(&self) -> Result<()> {
        let l = &self.ledger;
        let turnover = l[Term::WallWork].abs() + l[Term::GravityWork].abs() + l.kinetic_start + l.strain_start + l.dissipated();
        let created = -l.residual();
        if created > ENERGY_GROWTH_LIMIT * turnover + 1e-9 {
            let ball = (0..self.v.len()).max_by(|&a, &b| self.v[a].norm_squared().total_cmp(&self.v[b].norm_squared())).unwrap_or(0);
            return Err(self.unstable(
                ball,
                format!("{created:.3e} J of energy appeared without input ({turnover:.3e} J turned over); the fastest ball is named"),
            ));
        }
        Ok(())
    }

    /// Wall-clock time spent stepping (settle and milling) [s].
    pub fn wall_seconds(&self) -> f64 {
        self.wall_seconds
    }

    /// Mill for `seconds` of simulated time, sampling every `sample_interval` seconds.
    pub fn run(&mut self, seconds: f64, sample_interval: f64) -> Result<()> {
        self.run_with_check(seconds, sample_interval, || false).map(|_| ())
    }

    /// [`Mill::run`] in chunks of about [`CHECK_STEPS`] steps, calling `interrupted` between
    /// chunks and stopping early when it returns true (the binding checks for Ctrl-C there).
    /// Chunks end on sampling instants, so the series is the same as one uninterrupted call's.
    /// Returns whether the run stopped early.
    pub fn run_with_check(&mut self, seconds: f64, sample_interval: f64, mut interrupted: impl FnMut() -> bool) -> Result<bool> {
        check_duration("seconds", seconds)?;
        check_duration("sample_interval", sample_interval)?;
        let n = (seconds / self.cfg.dt()).round() as u64;
        let every = if sample_interval > 0.0 { ((sample_interval / self.cfg.dt()).round() as u64).max(1) } else { 0 };
        if n == 0 {
            return self.run_steps(0, every).map(|_| false);
        }
        self.settle()?;
        let mut done = 0;
        while done < n {
            let mut chunk = CHECK_STEPS;
            if every > 0 {
                // End the chunk on a sampling instant (step indices count from the start of milling).
                let phase = self.step_index as u64 % every;
                chunk = (every * (CHECK_STEPS / every).max(1)).saturating_sub(phase).max(1);
            }
            let k = chunk.min(n - done);
            self.run_steps(k, every)?;
            done += k;
            if done < n && interrupted() {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// A copy of this settled mill continuing as the mill of `cfg`, which may differ from this
    /// one's config in the disc speed and speed ramp only (the settle reads neither). Refused
    /// if the mill has not settled or the configs differ otherwise.
    pub fn settled_copy_for(&self, cfg: MillConfig) -> Result<Mill> {
        if !self.milling || self.step_index != 0 {
            return Err(Error::State("a settled copy needs a mill settled and not yet milling".into()));
        }
        if cfg.settle_key() != self.cfg.settle_key() {
            return Err(Error::State("a settled copy may change only speed_rpm and ramp_seconds".into()));
        }
        cfg.validate()?;
        let mut copy = self.clone();
        copy.motion = BowlMotion::new(&cfg);
        copy.cfg = cfg.resolved();
        Ok(copy)
    }

    /// [`Mill::settle`] for a charge that other processes continue from (with
    /// [`Mill::continue_settled`], given this mill's [`Mill::state`] afterwards); refused once
    /// milling has begun.
    pub fn settle_for_transfer(&mut self) -> Result<()> {
        if self.milling {
            return Err(Error::State("settle_for_transfer needs a mill that has not settled yet".into()));
        }
        self.settle()
    }

    /// The mill of `cfg` continuing from a charge settled by the mill of `source` in another
    /// process, as [`Mill::settled_copy_for`] of that mill would, bit for bit in every result
    /// but the diagnostic `neighbor_rebuilds` (a timing figure: the list is rebuilt from the
    /// state's positions here, and only its composition beyond the touching pairs, which never
    /// enters a result, depends on when it was built). `state` is the source's [`Mill::state`]
    /// right after [`Mill::settle_for_transfer`], `settle_wall_seconds` its wall time (counted in
    /// this mill's, as in a batch). `prepare` sets up the mill (ball paths, impact log) before
    /// the first sample, taken at t = 0.
    ///
    /// Refused (a state error) if `cfg` differs from `source` in more than speed_rpm and
    /// ramp_seconds, or the state is not one of a charge settled and not yet milling; a config
    /// error if `cfg` is invalid.
    pub fn continue_settled(
        cfg: MillConfig,
        source: &MillConfig,
        state: MillState,
        settle_wall_seconds: f64,
        prepare: impl FnOnce(&mut Mill),
    ) -> Result<Mill> {
        cfg.validate()?;
        let (mine, theirs) = (cfg.settle_key(), source.settle_key());
        if mine != theirs {
            let (here, there) = (mine.values(), theirs.values());
            let differ: Vec<String> = here
                .iter()
                .zip(&there)
                .filter(|(a, b)| a != b)
                .map(|((name, a), (_, b))| format!("{name} = {b} there, {a} here"))
                .collect();
            return Err(Error::State(format!(
                "the settled charge is of another config ({}); only speed_rpm and ramp_seconds may differ",
                differ.join(", ")
            )));
        }
        if !state.milling || state.step_index != 0 {
            return Err(Error::State(format!(
                "not a settled charge: the state of a mill settled and not yet milling is needed (step_index {}, milling {})",
                state.step_index, state.milling
            )));
        }
        // The balls' places come from the state: no pile to pour first.
        let n = cfg.n_balls;
        let mut mill = Mill::assemble(cfg, vec![Vec3::zeros(); n]);
        mill.restore(state)?;
        prepare(&mut mill);
        mill.series.clear();
        mill.sample();
        mill.wall_seconds = settle_wall_seconds;
        Ok(mill)
    }

    /// Record one sample of the series now.
    pub fn sample(&mut self) {
        self.ledger.kinetic = self.kinetic_lab();
        let kinetic_bowl = self.kinetic_bowl();
        let positions = if self.series.record_balls { Some(self.positions_bowl()) } else { None };
        self.series.push(self.time(), &self.ledger, kinetic_bowl, positions.as_deref(), &self.v, &self.w);
    }

    /// Step on `threads` threads (0: all cores; default 1). Charges of fewer than
    /// [`PARALLEL_MIN_BALLS`] balls always step serially. The result is bit-identical for every
    /// thread count: the threads share the work of each phase, never a floating-point sum.
    pub fn set_threads(&mut self, threads: usize) -> Result<()> {
        let threads = if threads == 0 { std::thread::available_parallelism().map_or(1, |n| n.get()) } else { threads };
        self.pool = if threads > 1 {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .map_err(|e| Error::config("threads", threads, &format!("a thread count the system can start ({e})")))?;
            Some(Arc::new(pool))
        } else {
            None
        };
        self.threads = threads;
        Ok(())
    }

    /// Threads used for stepping.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Heap bytes held by the mill now, excluding the sampled series and the impact log (the
    /// only parts that grow with the number of steps).
    pub fn heap_bytes(&self) -> usize {
        let v3 = std::mem::size_of::<Vec3>();
        3 * self.x.capacity() * v3
            + self.wall_history.capacity() * std::mem::size_of::<ContactHistory>()
            + self.wall_open.capacity()
            + self.neighbors.heap_bytes()
            + self.workspace.heap_bytes()
    }

    /// The settings of the steps with local damping `alpha`, a drag of rate `drag_rate` [1/s]
    /// on the balls' rotation (settle phase only) and the contact laws `laws`; [`Mill::step`]
    /// sets the time and the bowl's position of each step.
    pub(crate) fn step_params<L>(&self, alpha: f64, drag_rate: f64, laws: PairLaws<L>) -> StepParams<L> {
        let r = self.radius;
        StepParams {
            dt: self.cfg.dt(),
            t: self.time(),
            bowl: self.motion.at(self.time()),
            geometry: self.bowl,
            radius: r,
            mass: self.mass,
            inertia: self.inertia,
            max_overlap: self.cfg.max_overlap_fraction * r,
            rolling_friction: self.cfg.rolling_friction,
            laws,
            gravity: self.cfg.gravity,
            alpha,
            drag_rate,
            drag_factor: 0.5 * self.cfg.air_density * self.cfg.air_drag_cd * std::f64::consts::PI * r * r,
            charge_rate: self.cfg.charge_damping * self.mass,
        }
    }

    /// One step of the whole charge with `params` from [`Mill::step_params`].
    fn step<L: Law>(&mut self, params: &mut StepParams<L>) -> Result<()> {
        let (dt, r) = (self.cfg.dt(), self.radius);
        params.t = self.time();
        params.bowl = self.motion.at(params.t);
        self.neighbors.update_tracked(&self.x, r, self.cfg.neighbor_skin);
        let parallel = self.pool.is_some() && self.x.len() >= PARALLEL_MIN_BALLS;
        // Several chunks per thread even out the load; the result does not depend on it.
        let chunks = if parallel { 4 * self.threads.max(1) } else { 1 };
        let balls = Balls {
            x: &mut self.x,
            v: &mut self.v,
            w: &mut self.w,
            neighbors: &mut self.neighbors,
            wall_history: &mut self.wall_history,
            wall_open: &mut self.wall_open,
            impacts: &mut self.impacts,
        };
        let sums = crate::step::step(params, balls, &mut self.workspace, self.pool.as_deref(), chunks)
            .map_err(|(ball, what)| self.unstable(ball, what))?;
        let l = &mut self.ledger;
        l.terms += sums.energy;
        l.strain = sums.strain;
        self.neighbors.drifted(sums.max_speed, dt);
        self.step_index += 1;
        Ok(())
    }

    fn unstable(&self, ball: usize, what: String) -> Error {
        // The settle counts from its own start: step_index runs from -settle_steps up to 0.
        let settle_steps = (self.cfg.settle_seconds / self.cfg.dt()).round() as i64;
        let settle = (!self.milling).then(|| {
            let k = (self.step_index + settle_steps).max(0);
            (k as u64, k as f64 * self.cfg.dt())
        });
        Error::Unstable {
            step: self.step_index,
            time: self.time(),
            settle,
            ball,
            what: format!("{what}; likely cause: dt = {:.3e} s too large for the stiffness, or too much damping", self.cfg.dt()),
        }
    }

    /// A copy of the full dynamic state, for checkpoints.
    pub fn state(&self) -> MillState {
        MillState {
            step_index: self.step_index,
            positions: self.x.clone(),
            velocities: self.v.clone(),
            spins: self.w.clone(),
            pair_contacts: self
                .neighbors
                .pairs
                .iter()
                .zip(&self.neighbors.histories)
                .filter(|(_, h)| **h != ContactHistory::default())
                .map(|(p, h)| (p.i, p.j, h.clone()))
                .collect(),
            wall_contacts: self.wall_history.clone(),
            ledger: self.ledger.clone(),
            milling: self.milling,
        }
    }

    /// Restore a state taken with [`Mill::state`] from a mill of the same config.
    ///
    /// The neighbour list is rebuilt from the restored positions; since the list only decides
    /// which pairs are tested, never their order, the continuation is bit-identical.
    pub fn restore(&mut self, state: MillState) -> Result<()> {
        let n = self.x.len();
        let check = |what: &str, len: usize, want: usize| {
            if len == want { Ok(()) } else { Err(Error::State(format!("{what} has {len} entries, the config needs {want}"))) }
        };
        check("positions", state.positions.len(), n)?;
        check("velocities", state.velocities.len(), n)?;
        check("spins", state.spins.len(), n)?;
        check("wall_contacts", state.wall_contacts.len(), 3 * n)?;
        let finite = |v: &[Vec3]| v.iter().all(|p| p.iter().all(|c| c.is_finite()));
        if !(finite(&state.positions) && finite(&state.velocities) && finite(&state.spins)) {
            return Err(Error::State("positions, velocities and spins must be finite".into()));
        }
        for w in state.pair_contacts.windows(2) {
            if (w[0].0, w[0].1) >= (w[1].0, w[1].1) {
                return Err(Error::State("pair contacts must be sorted by (i, j) without repeats".into()));
            }
        }
        if state.pair_contacts.iter().any(|(i, j, _)| i >= j || *j as usize >= n) {
            return Err(Error::State(format!("pair contacts need 0 <= i < j < {n}")));
        }
        self.step_index = state.step_index;
        self.x = state.positions;
        self.v = state.velocities;
        self.w = state.spins;
        self.wall_history = state.wall_contacts;
        self.wall_open =
            self.wall_history.chunks_exact(3).map(|h| h.iter().enumerate().map(|(k, h)| (h.active as u8) << k).sum()).collect();
        self.ledger = state.ledger;
        self.milling = state.milling;
        // The list would be rebuilt at the next step anyway when skin = 0; rebuild it now and
        // carry the histories in.
        self.neighbors = NeighborList::default();
        self.neighbors.rebuild(&self.x, self.radius, self.cfg.neighbor_skin);
        let mut saved = state.pair_contacts.into_iter().peekable();
        for k in 0..self.neighbors.pairs.len() {
            let slot = self.neighbors.pairs[k];
            while saved.peek().is_some_and(|(i, j, _)| (*i, *j) < (slot.i, slot.j)) {
                saved.next();
            }
            if let Some((i, j, h)) = saved.peek()
                && (*i, *j) == (slot.i, slot.j)
            {
                self.neighbors.set_history(k, h.clone());
            }
        }
        Ok(())
    }
}

/// Ball centres in bowl coordinates, deposited one by one: each ball drops at a random (x, y)
/// (seeded by `cfg.seed`) onto the bottom or the balls already there, so the charge starts as a
/// loose pile and the settle phase only has to relax it. O(N) (see [`crate::packing`]).
pub fn place_balls(cfg: &MillConfig) -> Result<Vec<Vec3>> {
    crate::packing::poured_pile(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> MillConfig {
        MillConfig { n_balls: 3, settle_seconds: 0.001, dt: Some(2.5e-7), ..MillConfig::default() }
    }

    #[test]
    fn the_clock_counts_steps_from_the_start_of_milling() {
        // 0.001 s of settle at 2.5e-7 s a step: 4000 steps before t = 0.
        let mut mill = Mill::new(small()).unwrap();
        assert_eq!((mill.step_index(), mill.is_milling()), (-4000, false));
        assert_eq!(mill.time(), -4000.0 * 2.5e-7);
        mill.run(1e-4, 0.0).unwrap();
        assert_eq!((mill.step_index(), mill.is_milling()), (400, true));
        // An unset dt runs the recommended step, fixed when the mill is built.
        let auto = Mill::new(MillConfig { dt: None, ..small() }).unwrap();
        assert_eq!(auto.config().dt, Some(small().recommended_dt()));
    }

    #[test]
    fn run_refuses_bad_durations_naming_them() {
        let mut mill = Mill::new(small()).unwrap();
        for (seconds, interval, field) in [(-1.0, 0.0, "seconds"), (f64::NAN, 0.0, "seconds"), (1e-4, f64::INFINITY, "sample_interval")] {
            match mill.run(seconds, interval) {
                Err(Error::Config { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: expected a config error, got {other:?}"),
            }
        }
        // Nothing ran: the mill has not even settled.
        assert_eq!(mill.step_index(), -4000);
    }

    #[test]
    fn a_settled_copy_may_change_the_speed_only() {
        let mut mill = Mill::new(small()).unwrap();
        assert!(matches!(mill.settled_copy_for(small()), Err(Error::State(_))), "not settled yet");
        mill.settle().unwrap();
        let faster = mill.settled_copy_for(MillConfig { speed_rpm: 600.0, ..small() }).unwrap();
        assert_eq!(faster.config().speed_rpm, 600.0);
        assert_eq!(faster.state().positions, mill.state().positions);
        assert!(matches!(mill.settled_copy_for(MillConfig { seed: 2, ..small() }), Err(Error::State(_))));
    }
}
