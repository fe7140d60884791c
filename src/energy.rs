//! The energy ledger (SPEC §7): cumulative work and dissipation from the start of milling, the
//! current kinetic and strain energy, and the balance residual.
//!
//! Balance: E_w + W_g = dE_k + dE_s + E_f + E_vn + E_vs + E_l + E_r + E_drag + E_charge + residual.
//! Powers are integrated with the mid-step velocity v_n = (v_{n-1/2} + v_{n+1/2}) / 2, for which
//! the leapfrog's kinetic energy change equals the work of the forces exactly; the residual is
//! then what the springs and the slip rule leave over, and shrinks with dt.

/// Cumulative energy sums [J], all from the start of milling.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EnergyLedger {
    /// Work of the walls on the balls, sum F(wall on ball) . v_wall(contact point) dt (Eq. 6),
    /// including the drive of the air and charge that turn with the bowl.
    pub wall_work: f64,
    /// Work of gravity.
    pub gravity_work: f64,
    /// Friction (slip) dissipation (Eq. 8).
    pub friction: f64,
    /// Normal dashpot dissipation.
    pub viscous_normal: f64,
    /// Shear dashpot dissipation.
    pub viscous_shear: f64,
    /// PFC local damping dissipation.
    pub local_damping: f64,
    /// Rolling resistance dissipation.
    pub rolling: f64,
    /// Air drag dissipation.
    pub air_drag: f64,
    /// Charge damping dissipation.
    pub charge_damping: f64,
    /// Strain energy stored in the contacts now.
    pub strain: f64,
    /// Lab-frame kinetic energy (translation + rotation) now.
    pub kinetic: f64,
    /// Strain energy at the start of milling.
    pub strain_start: f64,
    /// Kinetic energy at the start of milling.
    pub kinetic_start: f64,
}

impl EnergyLedger {
    /// Names of the fields, in the order of [`EnergyLedger::values`] (checkpoints use it).
    pub const NAMES: [&'static str; 13] = [
        "wall_work",
        "gravity_work",
        "friction",
        "viscous_normal",
        "viscous_shear",
        "local_damping",
        "rolling",
        "air_drag",
        "charge_damping",
        "strain",
        "kinetic",
        "strain_start",
        "kinetic_start",
    ];

    /// The fields as an array, in the order of [`EnergyLedger::NAMES`].
    pub fn values(&self) -> [f64; 13] {
        [
            self.wall_work,
            self.gravity_work,
            self.friction,
            self.viscous_normal,
            self.viscous_shear,
            self.local_damping,
            self.rolling,
            self.air_drag,
            self.charge_damping,
            self.strain,
            self.kinetic,
            self.strain_start,
            self.kinetic_start,
        ]
    }

    /// The inverse of [`EnergyLedger::values`].
    pub fn from_values(v: [f64; 13]) -> Self {
        let [
            wall_work,
            gravity_work,
            friction,
            viscous_normal,
            viscous_shear,
            local_damping,
            rolling,
            air_drag,
            charge_damping,
            strain,
            kinetic,
            strain_start,
            kinetic_start,
        ] = v;
        Self {
            wall_work,
            gravity_work,
            friction,
            viscous_normal,
            viscous_shear,
            local_damping,
            rolling,
            air_drag,
            charge_damping,
            strain,
            kinetic,
            strain_start,
            kinetic_start,
        }
    }

    /// Sum of all dissipation terms [J].
    pub fn dissipated(&self) -> f64 {
        self.friction + self.viscous_normal + self.viscous_shear + self.local_damping + self.rolling + self.air_drag + self.charge_damping
    }

    /// Input minus storage change minus dissipation [J]; zero for exact accounting.
    pub fn residual(&self) -> f64 {
        self.wall_work + self.gravity_work - (self.kinetic - self.kinetic_start) - (self.strain - self.strain_start) - self.dissipated()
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
        let l = EnergyLedger {
            wall_work: 10.0,
            gravity_work: -1.0,
            friction: 2.0,
            viscous_normal: 3.0,
            local_damping: 1.5,
            strain: 0.5,
            kinetic: 2.5,
            kinetic_start: 1.0,
            ..EnergyLedger::default()
        };
        // 10 - 1 - 1.5 - 0.5 - 6.5 = 0.5
        assert!((l.residual() - 0.5).abs() < 1e-12);
        let mut r = l.clone();
        r.restart();
        assert_eq!(r.residual(), 0.0);
        assert_eq!(r.kinetic_start, 2.5);
        assert_eq!(EnergyLedger::from_values(l.values()), l);
    }
}
