//! Milling: runs of steps in chunks that can be interrupted, the series' samples, the energy
//! check, and one step of the whole charge (`crate::step`) with its settings.

use super::{CHECK_STEPS, ENERGY_GROWTH_LIMIT, Mill, PARALLEL_MIN_BALLS};
use crate::config::check_duration;
use crate::contact::with_laws;
use crate::contact::{Law, PairLaws};
use crate::energy::Term;
use crate::error::{Error, Result};
use crate::step::{Balls, StepParams};

impl Mill {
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

    /// Record one sample of the series now.
    pub fn sample(&mut self) {
        self.ledger.kinetic = self.kinetic_lab();
        let kinetic_bowl = self.kinetic_bowl();
        let positions = if self.series.record_balls { Some(self.positions_bowl()) } else { None };
        self.series.push(self.time(), &self.ledger, kinetic_bowl, positions.as_deref(), &self.v, &self.w);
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
    pub(super) fn step<L: Law>(&mut self, params: &mut StepParams<L>) -> Result<()> {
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
        crate::step::book_step(&mut self.ledger, &sums);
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
}
