//! Contact dashpots: the normal and shear coefficients c_n, c_s [N s/m] of a contact, given
//! its normal and tangential stiffness at the current overlap. The dashpot modes (SPEC §5: the
//! tension limit, the shear dashpot off while sliding) act on their forces in the law itself.
//!
//! - [`FixedDashpots`]: PFC's critical-ratio dashpots on a constant stiffness,
//!   c = 2 beta sqrt(m_c k), fixed once per contact kind (the linear law).
//! - [`StiffnessDashpots`]: c = a sqrt(m* k(delta)), a dashpot that follows the stiffness (the
//!   Hertz law). With k_n ~ delta^(1/2) it makes the restitution independent of the impact
//!   speed; [`hertz_damping_exact`] chooses `a` so that it equals the requested one, and
//!   [`hertz_damping_liggghts`] is LIGGGHTS' and EDEM's choice, exact only for a linear spring.

use super::Lane;
use crate::error::{Error, Result};
use crate::lanes::LANES;
use std::f64::consts::PI;

/// Dashpot coefficients of a contact at its current stiffnesses.
pub trait Damping<T: Lane>: Copy {
    /// (c_n, c_s) [N s/m] at normal stiffness `kn` and tangential stiffness `kt` [N/m].
    fn coefficients(&self, kn: T, kt: T) -> (T, T);
}

/// Dashpots of one mill (f64) that also run in lanes ([`crate::lanes`]): four mills' dashpots
/// of this kind, lane l mill l, gather into one over the lane type.
pub trait DampingLanes: Damping<f64> {
    /// The dashpots with one value of each parameter per lane.
    type Lanes<W: Lane>: Damping<W>;
    /// The dashpots of four mills (lane l mill l) as one over lanes.
    fn gather<W: Lane + From<[f64; LANES]>>(dashpots: [Self; LANES]) -> Self::Lanes<W>;
}

/// Dashpots of fixed coefficients (PFC's linear law: c = 2 beta sqrt(m_c k), computed once).
#[derive(Clone, Copy, Debug)]
pub struct FixedDashpots<T = f64> {
    /// Normal dashpot coefficient c_n [N s/m].
    pub cn: T,
    /// Shear dashpot coefficient c_s [N s/m].
    pub cs: T,
}

impl<T: Lane> Damping<T> for FixedDashpots<T> {
    #[inline(always)]
    fn coefficients(&self, _kn: T, _kt: T) -> (T, T) {
        (self.cn, self.cs)
    }
}

impl DampingLanes for FixedDashpots {
    type Lanes<W: Lane> = FixedDashpots<W>;
    fn gather<W: Lane + From<[f64; LANES]>>(dashpots: [Self; LANES]) -> FixedDashpots<W> {
        FixedDashpots { cn: W::from(dashpots.map(|d| d.cn)), cs: W::from(dashpots.map(|d| d.cs)) }
    }
}

/// Dashpots that follow the stiffness: c_n = a_n sqrt(m* k_n), c_s = a_s sqrt(m* k_t), stored
/// as a sqrt(m*) (one square root a coefficient per contact and step).
#[derive(Clone, Copy, Debug)]
pub struct StiffnessDashpots<T = f64> {
    /// a_n sqrt(m*) [sqrt(kg)].
    pub normal: T,
    /// a_s sqrt(m*) [sqrt(kg)].
    pub shear: T,
}

impl StiffnessDashpots {
    /// The dashpots of dimensionless coefficients `a_n`, `a_s` on the reduced mass `m` [kg].
    pub fn new(a_n: f64, a_s: f64, reduced_mass: f64) -> Self {
        let root = reduced_mass.sqrt();
        Self { normal: a_n * root, shear: a_s * root }
    }
}

impl<T: Lane> Damping<T> for StiffnessDashpots<T> {
    #[inline(always)]
    fn coefficients(&self, kn: T, kt: T) -> (T, T) {
        (self.normal * kn.simd_sqrt(), self.shear * kt.simd_sqrt())
    }
}

impl DampingLanes for StiffnessDashpots {
    type Lanes<W: Lane> = StiffnessDashpots<W>;
    fn gather<W: Lane + From<[f64; LANES]>>(dashpots: [Self; LANES]) -> StiffnessDashpots<W> {
        StiffnessDashpots { normal: W::from(dashpots.map(|d| d.normal)), shear: W::from(dashpots.map(|d| d.shear)) }
    }
}

/// How a Hertz contact's dashpot follows from the requested restitution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HertzDamping {
    /// The coefficient whose damped Hertz impact rebounds at exactly the requested e (solved
    /// once per run, [`hertz_damping_exact`]; the default).
    Exact,
    /// LIGGGHTS' and EDEM's formula, exact for a linear spring only ([`hertz_damping_liggghts`]).
    Liggghts,
}

impl HertzDamping {
    /// Parse `"exact"` or `"liggghts"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "exact" => Ok(Self::Exact),
            "liggghts" => Ok(Self::Liggghts),
            _ => Err(Error::config("hertz_damping", name, "one of 'exact', 'liggghts'")),
        }
    }

    /// The name used in config files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Exact => "exact",
            Self::Liggghts => "liggghts",
        }
    }

    /// The normal coefficient a_n of c_n = a_n sqrt(m* k_n) for restitution `e` (`no_tension`:
    /// the dashpot may not pull, dashpot modes 1 and 3).
    pub fn normal_coefficient(self, e: f64, no_tension: bool) -> Result<f64> {
        match self {
            Self::Exact => hertz_damping_exact(e, no_tension),
            Self::Liggghts => Ok(hertz_damping_liggghts(e)),
        }
    }
}

/// S_n / k_n of the LIGGGHTS form: S_n = 2 Y* sqrt(R* delta) = 3/2 k_n.
const S_OVER_KN: f64 = 1.5;

/// LIGGGHTS' `model hertz` coefficient: gamma_n = -2 sqrt(5/6) beta sqrt(S_n m*) with
/// beta = ln e / sqrt(ln^2 e + pi^2) and S_n = 3/2 k_n, i.e. a_n = -2 sqrt(5/6) beta sqrt(3/2).
pub fn hertz_damping_liggghts(e: f64) -> f64 {
    let ln_e = e.ln();
    let beta = ln_e / (ln_e * ln_e + PI * PI).sqrt();
    -2.0 * (5.0f64 / 6.0).sqrt() * beta * S_OVER_KN.sqrt()
}

/// Restitution of a head-on Hertz impact with the dashpot c_n = a sqrt(m* k_n): the overlap
/// obeys m* delta'' = -K delta^(3/2) - a sqrt(m* K) delta^(1/4) delta', which in the units
/// delta_0 = overlap scale, t_0 = time scale where delta'(0) = 1 and K = m* reads
/// u'' = -u^(3/2) - a u^(1/4) u', u(0) = 0, u'(0) = 1: e depends on `a` alone, not on the speed or
/// the material (hence a speed-independent restitution). Integrated by RK4 to u = 0; with
/// `no_tension` the total force is kept >= 0 and the surfaces part where it vanishes.
pub fn hertz_restitution(a: f64, no_tension: bool) -> f64 {
    // 40 000 steps over the undamped contact (u'' = -u^(3/2) lasts 3.218 in these units): the
    // restitution is converged to < 1e-6 (unit test; the delta^(1/4) at first touch limits it).
    restitution_with_step(a, no_tension, 8e-5)
}

fn restitution_with_step(a: f64, no_tension: bool, h: f64) -> f64 {
    let accel = |u: f64, du: f64| {
        let u = u.max(0.0);
        let total = u * u.sqrt() + a * u.sqrt().sqrt() * du;
        if no_tension { -total.max(0.0) } else { -total }
    };
    let (mut u, mut du) = (0.0f64, 1.0f64);
    for _ in 0..20_000_000 {
        let (k1u, k1v) = (du, accel(u, du));
        let (k2u, k2v) = (du + 0.5 * h * k1v, accel(u + 0.5 * h * k1u, du + 0.5 * h * k1v));
        let (k3u, k3v) = (du + 0.5 * h * k2v, accel(u + 0.5 * h * k2u, du + 0.5 * h * k2v));
        let (k4u, k4v) = (du + h * k3v, accel(u + h * k3u, du + h * k3v));
        let u_new = u + h / 6.0 * (k1u + 2.0 * k2u + 2.0 * k3u + k4u);
        let du_new = du + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        if u_new <= 0.0 && du_new < 0.0 {
            // The speed at u = 0, between the two steps (the force is ~0 there).
            let share = u / (u - u_new);
            return -(du + share * (du_new - du));
        }
        (u, du) = (u_new, du_new);
    }
    0.0
}

/// The coefficient a of c_n = a sqrt(m* k_n) whose Hertz impact rebounds at restitution `e`
/// (0 < e <= 1), by bisection on [`hertz_restitution`] (decreasing in a) to 1e-12 in a.
pub fn hertz_damping_exact(e: f64, no_tension: bool) -> Result<f64> {
    if !(e > 0.0 && e <= 1.0) {
        return Err(Error::config("restitution", e, "0 < e <= 1"));
    }
    if e == 1.0 {
        return Ok(0.0);
    }
    // Solved once per (e, mode) in a process: a config is validated, and a mill built, many
    // times in a sweep, and each solve takes ~40 ODE runs.
    static SOLVED: std::sync::Mutex<Vec<(u64, bool, f64)>> = std::sync::Mutex::new(Vec::new());
    let key = (e.to_bits(), no_tension);
    let known = |cache: &[(u64, bool, f64)]| cache.iter().find(|(b, t, _)| (*b, *t) == key).map(|(_, _, a)| *a);
    if let Some(a) = known(&SOLVED.lock().unwrap_or_else(|p| p.into_inner())) {
        return Ok(a);
    }
    let a = solve_damping(e, no_tension)?;
    let mut cache = SOLVED.lock().unwrap_or_else(|p| p.into_inner());
    if cache.len() >= 256 {
        cache.clear();
    }
    cache.push((key.0, key.1, a));
    Ok(a)
}

fn solve_damping(e: f64, no_tension: bool) -> Result<f64> {
    let mut hi = 1.0;
    while hertz_restitution(hi, no_tension) > e {
        hi *= 2.0;
        if hi > 1e3 {
            return Err(Error::config("restitution", e, "a restitution the damped Hertz contact can reach in this dashpot mode"));
        }
    }
    let mut lo = 0.0;
    while hi - lo > 1e-12 * hi {
        let mid = 0.5 * (lo + hi);
        if hertz_restitution(mid, no_tension) > e { lo = mid } else { hi = mid }
    }
    Ok(0.5 * (lo + hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_undamped_hertz_impact_is_elastic_and_the_mapping_inverts() {
        assert!((hertz_restitution(0.0, false) - 1.0).abs() < 1e-9);
        for e in [0.5, 0.8, 0.95] {
            let a = hertz_damping_exact(e, false).unwrap();
            assert!((hertz_restitution(a, false) - e).abs() < 1e-9, "e {e}");
        }
    }

    #[test]
    fn the_liggghts_form_is_exact_while_the_dashpot_may_pull_and_misses_when_it_may_not() {
        // Measured here (docs/model.md): with tension allowed the LIGGGHTS coefficient rebounds
        // at the requested e to ~1e-6 over e = 0.05..0.99 (issue 22 expected a miss here);
        // with the dashpot kept from pulling (modes 1, 3) the
        // contact ends early and rebounds faster: e = 0.5 -> 0.550, 0.1 -> 0.253.
        for e in [0.05, 0.1, 0.3, 0.5, 0.8, 0.95, 0.99] {
            let a = hertz_damping_liggghts(e);
            assert!((hertz_restitution(a, false) - e).abs() < 2e-6 * e, "e {e}: {}", hertz_restitution(a, false));
        }
        for (e, realised) in [(0.1, 0.2527), (0.5, 0.5503), (0.8, 0.8081)] {
            assert!((hertz_restitution(hertz_damping_liggghts(e), true) - realised).abs() < 1e-4, "e {e}");
        }
        // The exact mapping hits e in modes 1 and 3 too.
        let a = hertz_damping_exact(0.5, true).unwrap();
        assert!((hertz_restitution(a, true) - 0.5).abs() < 1e-9);
    }

    #[test]
    fn the_restitution_is_converged_in_the_ode_step() {
        for (a, no_tension) in [(0.0, false), (0.3, false), (1.5, false), (0.6, true)] {
            let (coarse, fine) = (hertz_restitution(a, no_tension), restitution_with_step(a, no_tension, 2e-5));
            assert!((coarse - fine).abs() < 1e-6, "a {a}: {coarse} vs {fine}");
        }
        // The undamped contact lasts 3.218 time units: Hertz's 2.868 (m*^2 / (R* Y*^2 v))^(1/5)
        // with K = 4/3 Y* sqrt(R*) = m* and v = 1 is 2.868 (16/9)^(1/5) (the step of 8e-5 puts
        // 40 000 steps in it).
        assert!((2.868f64 * (16.0f64 / 9.0).powf(0.2) - 3.218).abs() < 1e-3);
    }
}
