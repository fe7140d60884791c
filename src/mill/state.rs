//! The full dynamic state of a mill: taken for checkpoints and transfers, restored bit for bit.

use super::Mill;
use crate::contact::with_laws;
use crate::contact::{Law, PairLaws};
use crate::energy::EnergyLedger;
use crate::error::{Error, Result};
use crate::impacts::ContactHistory;
use crate::math::Vec3;
use crate::neighbors::NeighborList;
use crate::walls::{WALLS, Wall};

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
    /// Ball-ball contact histories that are active: (i, j, history). A history's
    /// `shear_compliance` may be NaN (a state saved before it existed): [`Mill::restore`] takes
    /// it from the contact's overlap in the restored positions.
    pub pair_contacts: Vec<(u32, u32, ContactHistory)>,
    /// Ball-wall contact histories, three per ball (cylinder, bottom, lid).
    pub wall_contacts: Vec<ContactHistory>,
    /// Energy sums.
    pub ledger: EnergyLedger,
    /// Whether milling has begun (the ledger counts from then).
    pub milling: bool,
}

impl Mill {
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
        let mut compliances = state.pair_contacts.iter().map(|(_, _, h)| h).chain(&state.wall_contacts).map(|h| h.shear_compliance);
        if !compliances.all(|c| c.is_nan() || (c.is_finite() && c >= 0.0)) {
            return Err(Error::State("shear_compliance must be finite and >= 0 (or NaN: taken from the overlap)".into()));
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
        with_laws!(self.laws, laws => self.fill_missing_compliances(laws));
        Ok(())
    }

    /// Give every restored contact whose compliance is missing (NaN: a state saved before
    /// contacts carried it) the compliance 1/k_t at its overlap in the restored positions, the
    /// overlap the next step's law sees: that step then books no change of k_t for it, as the
    /// code before the compliance was kept booked none. A law of constant k_t carries 0.
    fn fill_missing_compliances<L: Law>(&mut self, laws: PairLaws<L>) {
        let r = self.radius;
        let bowl = self.motion.at(self.time());
        let compliance = |h: &ContactHistory, law: &L, overlap: f64| if h.active { law.shear_compliance(overlap.max(0.0)) } else { 0.0 };
        for (slot, h) in self.neighbors.pairs.iter().zip(self.neighbors.histories.iter_mut()) {
            if h.shear_compliance.is_nan() {
                let overlap = 2.0 * r - (self.x[slot.j as usize] - self.x[slot.i as usize]).norm();
                h.shear_compliance = compliance(h, &laws.ball_ball, overlap);
            }
        }
        for (k, h) in self.wall_history.iter_mut().enumerate() {
            if h.shear_compliance.is_nan() {
                let (i, wall) = (k / 3, WALLS[k % 3]);
                let overlap = self.bowl.contact(wall, &self.x[i], r, &bowl).map_or(0.0, |c| c.overlap);
                let law = if wall == Wall::Lid { &laws.ball_lid } else { &laws.ball_wall };
                h.shear_compliance = compliance(h, law, overlap);
            }
        }
    }
}
