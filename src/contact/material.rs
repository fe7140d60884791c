//! The material step (Yade's Ip2): per-entity materials and settings become the parameters of
//! each kind of contact (ball-ball, ball-wall, ball-lid) once per run.
//!
//! Ball-wall and ball-lid contacts are ball-plane contacts (R* = r, as LIGGGHTS' and PFC's
//! walls): the cylinder's curvature (its radius is 3.7 times the ball's in the paper's mill) is
//! left out, as those codes do. The walls do not move under contact forces (m* = m).

use super::damping::HertzDamping;
use super::{ContactLaw, HertzMindlinLaw, HertzSpring, LinearContactLaw, MindlinShear, StiffnessDashpots};
use crate::config::MillConfig;
use crate::error::{Error, Result};

/// PFC combines the stiffnesses of two entities in series: k = kA kB / (kA + kB) (SPEC §4).
pub fn series_stiffness(k_a: f64, k_b: f64) -> f64 {
    k_a * k_b / (k_a + k_b)
}

/// Critical-damping dashpot coefficient c = 2 beta sqrt(m_c k) [N s/m] (PFC viscous damping).
pub fn dashpot_coefficient(beta: f64, reduced_mass: f64, stiffness: f64) -> f64 {
    2.0 * beta * (reduced_mass * stiffness).sqrt()
}

/// An elastic material: Young's modulus [Pa] and Poisson's ratio.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Elastic {
    /// Young's modulus E [Pa].
    pub young: f64,
    /// Poisson's ratio nu.
    pub poisson: f64,
}

/// Effective modulus of a Hertz contact, 1 / Y* = (1 - nu_a^2) / E_a + (1 - nu_b^2) / E_b.
pub fn effective_modulus(a: Elastic, b: Elastic) -> f64 {
    1.0 / ((1.0 - a.poisson * a.poisson) / a.young + (1.0 - b.poisson * b.poisson) / b.young)
}

/// Effective shear modulus of Mindlin's tangential stiffness,
/// 1 / G* = 2 (2 - nu_a)(1 + nu_a) / E_a + 2 (2 - nu_b)(1 + nu_b) / E_b (as LIGGGHTS).
pub fn effective_shear_modulus(a: Elastic, b: Elastic) -> f64 {
    let part = |m: Elastic| 2.0 * (2.0 - m.poisson) * (1.0 + m.poisson) / m.young;
    1.0 / (part(a) + part(b))
}

/// The laws of the three kinds of contact of a run.
#[derive(Clone, Copy, Debug)]
pub struct PairLaws<L> {
    /// Ball-ball.
    pub ball_ball: L,
    /// Ball and the cylinder or the bottom.
    pub ball_wall: L,
    /// Ball and the lid.
    pub ball_lid: L,
}

/// PFC's linear laws of `cfg` (SPEC §4-5): per-entity stiffnesses in series, critical-ratio
/// dashpots on the reduced mass (m/2 between balls, m against a wall); the lid is a wall.
pub fn linear_laws(cfg: &MillConfig) -> Result<PairLaws<LinearContactLaw>> {
    let mass = cfg.ball_mass();
    let (beta_wn, beta_ws) = match cfg.liner_viscous {
        Some(b) => (b, b),
        None => (cfg.viscous_normal, cfg.viscous_shear),
    };
    let (kn, ks) = (cfg.ball_kn, cfg.ball_ks);
    let ball_ball =
        LinearContactLaw::new(kn, kn, ks, ks, cfg.ball_friction, cfg.viscous_normal, cfg.viscous_shear, 0.5 * mass, cfg.dashpot_mode)
            .with_variants(cfg.coulomb_normal, cfg.shear_history);
    let ball_wall =
        LinearContactLaw::new(kn, cfg.wall_kn, ks, cfg.wall_ks, cfg.ball_wall_friction(), beta_wn, beta_ws, mass, cfg.dashpot_mode)
            .with_variants(cfg.coulomb_normal, cfg.shear_history);
    Ok(PairLaws { ball_ball, ball_wall, ball_lid: ball_wall })
}

/// The parameters of one kind of Hertz–Mindlin contact before the law is built.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HertzPair {
    /// Effective modulus Y* [Pa].
    pub y_eff: f64,
    /// Effective shear modulus G* [Pa].
    pub g_eff: f64,
    /// Effective radius R* [m].
    pub r_eff: f64,
    /// Reduced mass m* [kg].
    pub m_eff: f64,
    /// Restitution requested of the pair.
    pub restitution: f64,
    /// Its config key (for errors).
    pub restitution_field: &'static str,
    /// Friction coefficient.
    pub mu: f64,
}

impl HertzPair {
    /// The ball-ball, ball-wall and ball-lid pairs of `cfg`.
    pub fn of(cfg: &MillConfig) -> PairLaws<HertzPair> {
        let ball = Elastic { young: cfg.ball_young, poisson: cfg.ball_poisson };
        let wall = Elastic { young: cfg.wall_young, poisson: cfg.wall_poisson };
        let lid = Elastic { young: cfg.lid_young, poisson: cfg.lid_poisson };
        let (r, m) = (cfg.ball_radius, cfg.ball_mass());
        let pair = |other: Elastic, r_eff: f64, m_eff: f64, restitution: f64, restitution_field: &'static str, mu: f64| HertzPair {
            y_eff: effective_modulus(ball, other),
            g_eff: effective_shear_modulus(ball, other),
            r_eff,
            m_eff,
            restitution,
            restitution_field,
            mu,
        };
        let mu_wall = cfg.ball_wall_friction();
        PairLaws {
            ball_ball: pair(ball, 0.5 * r, 0.5 * m, cfg.ball_restitution, "ball_restitution", cfg.ball_friction),
            ball_wall: pair(wall, r, m, cfg.wall_restitution, "wall_restitution", mu_wall),
            ball_lid: pair(lid, r, m, cfg.lid_restitution, "lid_restitution", mu_wall),
        }
    }

    /// The normal dashpot coefficient a_n of c_n = a_n sqrt(m* k_n) for this pair's restitution.
    pub fn damping(&self, form: HertzDamping, no_tension: bool) -> Result<f64> {
        form.normal_coefficient(self.restitution, no_tension).map_err(|e| match e {
            Error::Config { allowed, .. } => {
                Error::Config { field: self.restitution_field.to_string(), value: self.restitution.to_string(), allowed }
            }
            other => other,
        })
    }

    /// Largest overlap of an undamped head-on impact at `speed` [m/s]:
    /// delta_max = (15 m* v^2 / (16 Y* sqrt(R*)))^(2/5) (Hertz; Johnson, Contact Mechanics §11.1).
    pub fn largest_overlap(&self, speed: f64) -> f64 {
        (15.0 * self.m_eff * speed * speed / (16.0 * self.y_eff * self.r_eff.sqrt())).powf(0.4)
    }

    /// Duration of an undamped head-on impact at `speed` [m/s]:
    /// t_c = 2.868 (m*^2 / (R* Y*^2 v))^(1/5) (Hertz; Johnson §11.1).
    pub fn contact_time(&self, speed: f64) -> f64 {
        2.868 * (self.m_eff * self.m_eff / (self.r_eff * self.y_eff * self.y_eff * speed)).powf(0.2)
    }
}

/// S_t / k_t of LIGGGHTS' shear dashpot (S_t = 8 G* sqrt(R* delta) = k_t) over S_n / k_n
/// (3/2): its a_s is a_n / sqrt(3/2), the same beta on both dashpots.
const SHEAR_OVER_NORMAL: f64 = 2.0 / 3.0;

impl HertzMindlinLaw {
    /// The law of pair `p` with normal dashpot coefficient `a_n` (c_n = a_n sqrt(m* k_n); the
    /// shear dashpot has the same beta, a_s = a_n sqrt(2/3)), and `cfg`'s mode and variants.
    pub fn of_pair(p: &HertzPair, a_n: f64, cfg: &MillConfig) -> Self {
        let a_s = a_n * SHEAR_OVER_NORMAL.sqrt();
        let law = ContactLaw::of_parts(
            HertzSpring::new(p.y_eff, p.r_eff),
            StiffnessDashpots::new(a_n, a_s, p.m_eff),
            MindlinShear::new(p.g_eff, p.r_eff),
            p.mu,
            cfg.dashpot_mode,
        );
        law.with_variants(cfg.coulomb_normal, cfg.shear_history).with_tangential_spring(cfg.tangential_spring)
    }
}

/// Hertz–Mindlin laws of `cfg`: Y*, G*, R*, m* of each pair, dashpots for its restitution.
pub fn hertz_mindlin_laws(cfg: &MillConfig) -> Result<PairLaws<HertzMindlinLaw>> {
    let no_tension = cfg.dashpot_mode.limits_tension();
    let build =
        |p: HertzPair| -> Result<HertzMindlinLaw> { Ok(HertzMindlinLaw::of_pair(&p, p.damping(cfg.hertz_damping, no_tension)?, cfg)) };
    let pairs = HertzPair::of(cfg);
    Ok(PairLaws { ball_ball: build(pairs.ball_ball)?, ball_wall: build(pairs.ball_wall)?, ball_lid: build(pairs.ball_lid)? })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn effective_moduli_of_equal_materials() {
        // Y* = E / 2 (1 - nu^2), G* = E / 4 (2 - nu)(1 + nu) for two bodies of one material.
        let m = Elastic { young: 70e9, poisson: 0.2 };
        assert!((effective_modulus(m, m) - 70e9 / (2.0 * 0.96)).abs() < 1e-3);
        assert!((effective_shear_modulus(m, m) - 70e9 / (4.0 * 1.8 * 1.2)).abs() < 1e-3);
    }
}
