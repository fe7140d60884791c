//! Normal springs: the force k_n(delta) delta of an overlap delta, and the strain energy it
//! stores. PFC's linear spring has a constant k_n; Hertz's has k_n = 4/3 Y* sqrt(R* delta).

use super::{Lane, splat};
use crate::lanes::LANES;

/// A normal spring: its secant stiffness at an overlap, and the energy it stores there.
pub trait NormalSpring<T: Lane>: Copy {
    /// Secant stiffness k_n at `overlap` [N/m]: the spring force is k_n * overlap.
    fn stiffness(&self, overlap: T) -> T;
    /// Strain energy stored at `overlap` [J], given the spring force `force` = k_n * overlap and
    /// `stiffness` = k_n there (the law has both at hand).
    fn energy(&self, force: T, stiffness: T, overlap: T) -> T;
}

/// A normal spring of one mill (f64) that also runs in lanes ([`crate::lanes`]): four mills'
/// springs of this kind, lane l mill l, gather into one spring over the lane type.
pub trait NormalLanes: NormalSpring<f64> {
    /// The spring with one value of each parameter per lane.
    type Lanes<W: Lane>: NormalSpring<W>;
    /// The springs of four mills (lane l mill l) as one spring over lanes.
    fn gather<W: Lane + From<[f64; LANES]>>(springs: [Self; LANES]) -> Self::Lanes<W>;
}

/// PFC's linear spring (SPEC §4): constant k_n, energy F_n^2 / 2 k_n.
#[derive(Clone, Copy, Debug)]
pub struct LinearSpring<T = f64> {
    /// Contact normal stiffness k_n [N/m] (the two entities' in series).
    pub kn: T,
}

impl<T: Lane> NormalSpring<T> for LinearSpring<T> {
    #[inline(always)]
    fn stiffness(&self, _overlap: T) -> T {
        self.kn
    }

    #[inline(always)]
    fn energy(&self, force: T, stiffness: T, _overlap: T) -> T {
        splat::<T>(0.5) * force * force / stiffness
    }
}

impl NormalLanes for LinearSpring {
    type Lanes<W: Lane> = LinearSpring<W>;
    fn gather<W: Lane + From<[f64; LANES]>>(springs: [Self; LANES]) -> LinearSpring<W> {
        LinearSpring { kn: W::from(springs.map(|s| s.kn)) }
    }
}

/// Hertz's spring between elastic spheres: F_n = 4/3 Y* sqrt(R*) delta^(3/2), i.e. the secant
/// stiffness k_n = 4/3 Y* sqrt(R* delta); the energy is the integral of F_n, 2/5 k_n delta^2.
#[derive(Clone, Copy, Debug)]
pub struct HertzSpring<T = f64> {
    /// 4/3 Y* sqrt(R*) [N/m^(3/2)], with Y* the effective and R* the effective radius.
    pub factor: T,
}

impl HertzSpring {
    /// The spring of effective modulus `y_eff` [Pa] and effective radius `r_eff` [m].
    pub fn new(y_eff: f64, r_eff: f64) -> Self {
        Self { factor: 4.0 / 3.0 * y_eff * r_eff.sqrt() }
    }
}

impl<T: Lane> NormalSpring<T> for HertzSpring<T> {
    #[inline(always)]
    fn stiffness(&self, overlap: T) -> T {
        self.factor * overlap.simd_sqrt()
    }

    #[inline(always)]
    fn energy(&self, force: T, _stiffness: T, overlap: T) -> T {
        splat::<T>(0.4) * force * overlap
    }
}

impl NormalLanes for HertzSpring {
    type Lanes<W: Lane> = HertzSpring<W>;
    fn gather<W: Lane + From<[f64; LANES]>>(springs: [Self; LANES]) -> HertzSpring<W> {
        HertzSpring { factor: W::from(springs.map(|s| s.factor)) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hertz_energy_is_the_integral_of_its_force() {
        // F = c delta^(3/2): the work from 0 to d is 2/5 c d^(5/2), by quadrature here.
        let s = HertzSpring::new(3.6e10, 0.005);
        let d = 4e-5;
        let steps = 200_000;
        let h = d / steps as f64;
        let work: f64 = (0..steps)
            .map(|k| {
                let x = (k as f64 + 0.5) * h;
                s.stiffness(x) * x * h
            })
            .sum();
        let k = s.stiffness(d);
        assert!((s.energy(k * d, k, d) - work).abs() < 1e-7 * work);
        assert!((k - 4.0 / 3.0 * 3.6e10 * (0.005f64 * d).sqrt()).abs() < 1e-6 * k);
    }
}
