//! The settle phase (the charge relaxed under gravity in the bowl at rest, up to its cap or
//! until at rest), the start of milling, and the sharing of a settled charge between runs (a
//! copy in this process, or a state continued in another).

use super::{Mill, MillState, SETTLE_DRAG_RATE, SETTLE_LOCAL_DAMPING};
use crate::config::MillConfig;
use crate::contact::with_laws;
use crate::contact::{Law, PairLaws};
use crate::error::{Error, Result};
use crate::impacts::ContactHistory;
use crate::kinematics::BowlMotion;
use crate::math::Vec3;

impl Mill {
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

    pub(super) fn settle_here(&mut self) -> Result<()> {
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
}
