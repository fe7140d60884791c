//! The step loop: a charge of balls in the moving bowl, settled at rest under gravity, then milled.
//!
//! One step: kinematics at t_n -> neighbour list -> ball-ball and ball-wall contacts (forces,
//! shear histories, friction) -> body forces -> local damping and leapfrog update of every ball
//! -> dashpot and rolling dissipation at the mid-step velocities -> ledger.
//!
//! Here: the mill, its constants and accessors; `build` makes a mill, `settle` settles it (and
//! shares a settled charge), `run` mills it step by step, `state` takes and restores its state.

mod build;
mod run;
mod settle;
mod state;

pub use build::place_balls;
pub use state::MillState;

use crate::config::MillConfig;
use crate::contact::ContactLaws;
use crate::energy::EnergyLedger;
use crate::error::{Error, Result};
use crate::impacts::{ContactHistory, ImpactStats};
use crate::kinematics::{BowlMotion, BowlState};
use crate::math::Vec3;
use crate::monitor::Series;
use crate::neighbors::NeighborList;
use crate::step::Workspace;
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

    /// Steps this mill ran in the lanes of a batch group ([`crate::lanes`], settle and milling)
    /// rather than alone: a diagnostic (the results are the same bit for bit either way).
    pub fn lane_steps(&self) -> u64 {
        self.lane_steps
    }

    /// Wall-clock time spent stepping (settle and milling) [s].
    pub fn wall_seconds(&self) -> f64 {
        self.wall_seconds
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
