//! The energy ledger (SPEC §7): cumulative work and dissipation from the start of milling, the
//! current kinetic and strain energy, and the balance residual.
//!
//! Balance: E_w + W_g = dE_k + dE_s + E_f + E_vn + E_vs + E_l + E_r + E_drag + E_charge +
//! E_kt + residual.
//! Powers are integrated with the mid-step velocity v_n = (v_{n-1/2} + v_{n+1/2}) / 2, for which
//! the leapfrog's kinetic energy change equals the work of the forces exactly; the residual is
//! then what the springs and the slip rule leave over, and shrinks with dt.

use std::ops::{AddAssign, Index, IndexMut};

/// The terms of the balance that a step adds up: the two inputs and the sinks. A new sink is a
/// new variant here (its name in [`Term::name`]); the ledger, the series and Python's sink list
/// follow from it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Term {
    /// Work of the walls on the balls, sum F(wall on ball) . v_wall(contact point) dt (Eq. 6),
    /// including the drive of the air and charge that turn with the bowl.
    WallWork,
    /// Work of gravity.
    GravityWork,
    /// Friction (slip) dissipation (Eq. 8).
    Friction,
    /// Normal dashpot dissipation.
    ViscousNormal,
    /// Shear dashpot dissipation.
    ViscousShear,
    /// PFC local damping dissipation.
    LocalDamping,
    /// Rolling resistance dissipation.
    Rolling,
    /// Air drag dissipation.
    AirDrag,
    /// Charge damping dissipation.
    ChargeDamping,
    /// Shear strain energy released by a change of the tangential stiffness k_t under a held
    /// shear force (Hertz–Mindlin's k_t = 8 G* sqrt(R* delta) follows the overlap; a constant
    /// k_s books nothing). Not a dissipation: signed, positive while contacts load (k_t rises),
    /// negative while they unload.
    ///
    /// A contact's stored shear energy is |F|^2 / 2 k_t. A step first carries the stored force
    /// F_c at the stiffness k_old it was stored at, then changes k_t to k_new (the overlap
    /// moved), then adds the increment -k_new v_t dt, whose energy the springs' work accounts
    /// for. The change of k_t alone moves the stored energy from |F_c|^2 / 2 k_old to
    /// |F_c|^2 / 2 k_new with no force doing work; dE_s sees it, so the balance books
    /// E_kt += |F_c|^2 / 2 (1/k_old - 1/k_new) per contact and step, with the other sinks
    /// (residual = inputs - dE_k - dE_s - sinks closes then).
    ///
    /// Under `tangential_spring = "total"` ([`crate::config::TangentialSpring::Total`]) the
    /// step holds the displacement xi = -F_c / k_old instead and loads it at k_new, so the
    /// stored energy k |xi|^2 / 2 moves with k_t: the term books
    /// (k_old - k_new) xi . (xi + v_t dt) / 2, negative while contacts load, positive while
    /// they unload ([`crate::contact::tangential::restiffened_shear`]).
    ShearStiffness,
}

impl Term {
    /// Every term, in the order of [`Terms`] (and of a checkpoint's ledger array).
    pub const ALL: [Term; 10] = [
        Term::WallWork,
        Term::GravityWork,
        Term::Friction,
        Term::ViscousNormal,
        Term::ViscousShear,
        Term::LocalDamping,
        Term::Rolling,
        Term::AirDrag,
        Term::ChargeDamping,
        Term::ShearStiffness,
    ];
    /// Number of terms.
    pub const COUNT: usize = Self::ALL.len();
    /// Number of inputs (the first terms of [`Term::ALL`]); the rest are sinks.
    pub const INPUTS: usize = 2;
    /// The names of the sinks, in order (Python's `SINKS`, the series columns).
    pub const SINK_NAMES: [&'static str; Self::COUNT - Self::INPUTS] = {
        let mut out = [""; Self::COUNT - Self::INPUTS];
        let mut k = 0;
        while k < out.len() {
            out[k] = Self::ALL[k + Self::INPUTS].name();
            k += 1;
        }
        out
    };

    /// The name in dicts, series and summaries.
    pub const fn name(self) -> &'static str {
        match self {
            Term::WallWork => "wall_work",
            Term::GravityWork => "gravity_work",
            Term::Friction => "friction",
            Term::ViscousNormal => "viscous_normal",
            Term::ViscousShear => "viscous_shear",
            Term::LocalDamping => "local_damping",
            Term::Rolling => "rolling",
            Term::AirDrag => "air_drag",
            Term::ChargeDamping => "charge_damping",
            Term::ShearStiffness => "shear_stiffness",
        }
    }

    /// Whether the term is booked on the sinks' side of the balance (all but the two inputs;
    /// [`Term::ShearStiffness`] is signed).
    pub const fn is_sink(self) -> bool {
        self as usize >= Self::INPUTS
    }
}

/// One number per [`Term`] [J], indexed by it: a step's sums or the ledger's running totals
/// (`T` = f64, or one value per lane of a batch stepped in lockstep).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Terms<T = f64>(pub [T; Term::COUNT]);

impl<T> Index<Term> for Terms<T> {
    type Output = T;
    #[inline(always)]
    fn index(&self, t: Term) -> &T {
        &self.0[t as usize]
    }
}

impl<T> IndexMut<Term> for Terms<T> {
    #[inline(always)]
    fn index_mut(&mut self, t: Term) -> &mut T {
        &mut self.0[t as usize]
    }
}

impl<T: Copy + AddAssign> AddAssign for Terms<T> {
    fn add_assign(&mut self, other: Terms<T>) {
        for (a, b) in self.0.iter_mut().zip(other.0) {
            *a += b;
        }
    }
}

impl Terms {
    /// Sum of the sinks [J], in [`Term::ALL`] order.
    pub fn dissipated(&self) -> f64 {
        self.0[Term::INPUTS..].iter().sum()
    }
}

/// Cumulative energy sums [J], all from the start of milling, and the stored energies.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EnergyLedger {
    /// Inputs and sinks from the start of milling, indexed by [`Term`].
    pub terms: Terms,
    /// Strain energy stored in the contacts now.
    pub strain: f64,
    /// Lab-frame kinetic energy (translation + rotation) now.
    pub kinetic: f64,
    /// Strain energy at the start of milling.
    pub strain_start: f64,
    /// Kinetic energy at the start of milling.
    pub kinetic_start: f64,
}

/// The stored energies after the terms, in [`EnergyLedger::values`].
const STORED: [&str; 4] = ["strain", "kinetic", "strain_start", "kinetic_start"];

impl Index<Term> for EnergyLedger {
    type Output = f64;
    fn index(&self, t: Term) -> &f64 {
        &self.terms[t]
    }
}

impl EnergyLedger {
    /// Number of entries of [`EnergyLedger::values`].
    pub const LEN: usize = Term::COUNT + STORED.len();

    /// Names of the entries, in the order of [`EnergyLedger::values`] (checkpoints use it):
    /// the terms, then the stored energies.
    pub const NAMES: [&'static str; Self::LEN] = {
        let mut out = [""; Self::LEN];
        let mut k = 0;
        while k < Term::COUNT {
            out[k] = Term::ALL[k].name();
            k += 1;
        }
        while k < Self::LEN {
            out[k] = STORED[k - Term::COUNT];
            k += 1;
        }
        out
    };

    /// The entries as an array, in the order of [`EnergyLedger::NAMES`].
    pub fn values(&self) -> [f64; Self::LEN] {
        let mut out = [0.0; Self::LEN];
        out[..Term::COUNT].copy_from_slice(&self.terms.0);
        out[Term::COUNT..].copy_from_slice(&[self.strain, self.kinetic, self.strain_start, self.kinetic_start]);
        out
    }

    /// The ledger of a saved array: of [`EnergyLedger::LEN`] entries (this layout), or of
    /// [`EnergyLedger::LEN_BEFORE_SHEAR_STIFFNESS`] (the layout of checkpoints written before
    /// [`Term::ShearStiffness`], the last term, existed: the terms before it, then the stored
    /// energies), whose missing term is 0. `None` for any other length.
    pub fn from_saved(v: &[f64]) -> Option<Self> {
        if let Ok(v) = <[f64; Self::LEN]>::try_from(v) {
            return Some(Self::from_values(v));
        }
        if v.len() != Self::LEN_BEFORE_SHEAR_STIFFNESS {
            return None;
        }
        let mut all = [0.0; Self::LEN];
        let old_terms = Term::ShearStiffness as usize;
        all[..old_terms].copy_from_slice(&v[..old_terms]);
        all[Term::COUNT..].copy_from_slice(&v[old_terms..]);
        Some(Self::from_values(all))
    }

    /// Number of entries of a ledger array saved before [`Term::ShearStiffness`] existed.
    pub const LEN_BEFORE_SHEAR_STIFFNESS: usize = Self::LEN - 1;

    /// The inverse of [`EnergyLedger::values`].
    pub fn from_values(v: [f64; Self::LEN]) -> Self {
        let mut terms = Terms::default();
        terms.0.copy_from_slice(&v[..Term::COUNT]);
        let [strain, kinetic, strain_start, kinetic_start] = [v[Term::COUNT], v[Term::COUNT + 1], v[Term::COUNT + 2], v[Term::COUNT + 3]];
        Self { terms, strain, kinetic, strain_start, kinetic_start }
    }

    /// Sum of all dissipation terms [J].
    pub fn dissipated(&self) -> f64 {
        self.terms.dissipated()
    }

    /// Input minus storage change minus dissipation [J]; zero for exact accounting.
    pub fn residual(&self) -> f64 {
        self[Term::WallWork] + self[Term::GravityWork]
            - (self.kinetic - self.kinetic_start)
            - (self.strain - self.strain_start)
            - self.dissipated()
    }

    /// Restart the sums, keeping the current stored energies as the new reference.
    pub fn restart(&mut self) {
        *self =
            Self { strain: self.strain, kinetic: self.kinetic, strain_start: self.strain, kinetic_start: self.kinetic, ..Self::default() };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn residual_closes_for_consistent_sums() {
        let mut terms = Terms::default();
        terms[Term::WallWork] = 10.0;
        terms[Term::GravityWork] = -1.0;
        terms[Term::Friction] = 2.0;
        terms[Term::ViscousNormal] = 3.0;
        terms[Term::LocalDamping] = 1.5;
        let l = EnergyLedger { terms, strain: 0.5, kinetic: 2.5, kinetic_start: 1.0, ..EnergyLedger::default() };
        // 10 - 1 - 1.5 - 0.5 - 6.5 = 0.5
        assert!((l.residual() - 0.5).abs() < 1e-12);
        let mut r = l.clone();
        r.restart();
        assert_eq!(r.residual(), 0.0);
        assert_eq!(r.kinetic_start, 2.5);
        assert_eq!(EnergyLedger::from_values(l.values()), l);
    }

    #[test]
    fn ledger_entries_keep_the_checkpoint_order() {
        // A checkpoint's `ledger` array is read back by position: this order is its format.
        let written = [
            "wall_work",
            "gravity_work",
            "friction",
            "viscous_normal",
            "viscous_shear",
            "local_damping",
            "rolling",
            "air_drag",
            "charge_damping",
            "shear_stiffness",
            "strain",
            "kinetic",
            "strain_start",
            "kinetic_start",
        ];
        assert_eq!(EnergyLedger::NAMES, written);
        assert_eq!(Term::SINK_NAMES.len(), Term::ALL.iter().filter(|t| t.is_sink()).count());
        // The term added last is the one a ledger saved before it lacks.
        assert_eq!(Term::ALL[Term::COUNT - 1], Term::ShearStiffness);
    }

    #[test]
    fn a_ledger_saved_before_the_shear_stiffness_term_loads_with_it_zero() {
        // The 13 entries of the old layout: 9 terms, then strain, kinetic and their starts.
        let old = [10.0, -1.0, 2.0, 3.0, 0.25, 1.5, 0.125, 0.0625, 0.5, 0.75, 2.5, 0.5, 1.0];
        let l = EnergyLedger::from_saved(&old).expect("the old layout");
        assert_eq!(l[Term::WallWork], 10.0);
        assert_eq!(l[Term::ChargeDamping], 0.5);
        assert_eq!(l[Term::ShearStiffness], 0.0);
        assert_eq!((l.strain, l.kinetic, l.strain_start, l.kinetic_start), (0.75, 2.5, 0.5, 1.0));
        // The new layout round-trips; other lengths are refused.
        assert_eq!(EnergyLedger::from_saved(&l.values()), Some(l));
        assert_eq!(EnergyLedger::from_saved(&[0.0; 12]), None);
        assert_eq!(EnergyLedger::from_saved(&[0.0; 15]), None);
    }

    #[test]
    fn step_sums_add_term_by_term() {
        let mut total = Terms([1.0, -2.0, 3.0, 0.5, 0.25, 0.0, 1e-3, 2e-3, 4e-3, -0.75]);
        total += Terms([0.5; Term::COUNT]);
        assert_eq!(total.0, [1.5, -1.5, 3.5, 1.0, 0.75, 0.5, 0.501, 0.502, 0.504, -0.25]);
        assert_eq!(total[Term::Friction], 3.5);
        // Sinks only: 3.5 + 1.0 + 0.75 + 0.5 + 0.501 + 0.502 + 0.504 - 0.25.
        assert!((total.dissipated() - 7.007).abs() < 1e-12);
    }
}
