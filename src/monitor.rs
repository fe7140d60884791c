//! Monitoring: time series of the energy sums (and optionally of the ball states) sampled at a
//! chosen interval. Nothing else grows with the number of steps.

use crate::energy::{EnergyLedger, Term};
use crate::math::Vec3;

/// Columns before the sinks in [`SERIES_NAMES`].
const HEAD: [&str; 5] = ["time", "wall_work", "kinetic", "kinetic_rel", "strain"];
/// Columns after the sinks.
const TAIL: [&str; 3] = ["gravity_work", "residual", "dissipated"];
/// Number of scalar series.
pub const SERIES_LEN: usize = HEAD.len() + Term::SINK_NAMES.len() + TAIL.len();

/// Names of the scalar series, in the order of [`Series::columns`]: time, wall work, the stored
/// energies, every sink of [`Term`], gravity's work, the residual and the dissipated sum.
pub const SERIES_NAMES: [&str; SERIES_LEN] = {
    let mut out = [""; SERIES_LEN];
    let mut k = 0;
    while k < SERIES_LEN {
        let sinks = Term::SINK_NAMES.len();
        out[k] = if k < HEAD.len() {
            HEAD[k]
        } else if k < HEAD.len() + sinks {
            Term::SINK_NAMES[k - HEAD.len()]
        } else {
            TAIL[k - HEAD.len() - sinks]
        };
        k += 1;
    }
    out
};

/// Sampled series; each scalar column has one value per sample.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    /// Scalar columns, named by [`SERIES_NAMES`] [s or J].
    pub columns: [Vec<f64>; SERIES_LEN],
    /// Record ball positions (bowl frame), velocities and spins (lab frame) with each sample.
    pub record_balls: bool,
    /// Ball centres in bowl coordinates per sample, flattened [m].
    pub positions_bowl: Vec<Vec3>,
    /// Ball velocities per sample, flattened [m/s], lab frame.
    pub velocities: Vec<Vec3>,
    /// Ball angular velocities per sample, flattened [rad/s], lab frame.
    pub spins: Vec<Vec3>,
}

impl Series {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.columns[0].len()
    }

    /// Whether nothing was sampled yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Drop all samples.
    pub fn clear(&mut self) {
        self.columns.iter_mut().for_each(Vec::clear);
        self.positions_bowl.clear();
        self.velocities.clear();
        self.spins.clear();
    }

    /// The column called `name`.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        SERIES_NAMES.iter().position(|n| *n == name).map(|k| self.columns[k].as_slice())
    }

    /// Append one sample; the ball arrays only with `positions_bowl` (when recording balls).
    pub fn push(
        &mut self,
        time: f64,
        l: &EnergyLedger,
        kinetic_rel: f64,
        positions_bowl: Option<&[Vec3]>,
        velocities: &[Vec3],
        spins: &[Vec3],
    ) {
        let head = [time, l[Term::WallWork], l.kinetic, kinetic_rel, l.strain];
        let sinks = Term::ALL.iter().filter(|t| t.is_sink()).map(|&t| l[t]);
        let tail = [l[Term::GravityWork], l.residual(), l.dissipated()];
        let values = head.into_iter().chain(sinks).chain(tail);
        for (c, v) in self.columns.iter_mut().zip(values) {
            c.push(v);
        }
        if let Some(p) = positions_bowl {
            self.positions_bowl.extend_from_slice(p);
            self.velocities.extend_from_slice(velocities);
            self.spins.extend_from_slice(spins);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_columns_keep_their_order_and_follow_the_ledger() {
        let before = [
            "time",
            "wall_work",
            "kinetic",
            "kinetic_rel",
            "strain",
            "friction",
            "viscous_normal",
            "viscous_shear",
            "local_damping",
            "rolling",
            "air_drag",
            "charge_damping",
            "shear_stiffness",
            "gravity_work",
            "residual",
            "dissipated",
        ];
        assert_eq!(SERIES_NAMES, before);
        let mut l = EnergyLedger::default();
        for (k, t) in Term::ALL.into_iter().enumerate() {
            l.terms[t] = k as f64 + 1.0;
        }
        let mut s = Series::default();
        s.push(0.5, &l, 0.0, None, &[], &[]);
        for t in Term::ALL {
            assert_eq!(s.column(t.name()), Some(&[l[t]][..]), "{}", t.name());
        }
        assert_eq!(s.column("dissipated"), Some(&[3.0 + 4.0 + 5.0 + 6.0 + 7.0 + 8.0 + 9.0 + 10.0][..]));
    }
}
