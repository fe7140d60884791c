//! Making a mill: its balls poured at random or placed by the caller, checked, and the mill
//! assembled at rest before its settle.

use super::Mill;
use crate::config::MillConfig;
use crate::contact::ContactLaws;
use crate::energy::EnergyLedger;
use crate::error::{Error, Result};
use crate::impacts::{ContactHistory, ImpactStats};
use crate::kinematics::BowlMotion;
use crate::math::Vec3;
use crate::monitor::Series;
use crate::neighbors::NeighborList;
use crate::step::Workspace;
use crate::walls::Bowl;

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
    pub(super) fn assemble(cfg: MillConfig, positions: Vec<Vec3>) -> Self {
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
}

/// Ball centres in bowl coordinates, deposited one by one: each ball drops at a random (x, y)
/// (seeded by `cfg.seed`) onto the bottom or the balls already there, so the charge starts as a
/// loose pile and the settle phase only has to relax it. O(N) (see [`crate::packing`]).
pub fn place_balls(cfg: &MillConfig) -> Result<Vec<Vec3>> {
    crate::packing::poured_pile(cfg)
}
