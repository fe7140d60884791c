//! The model's settings: the mill, the balls, the contact law, damping, time step and the optional
//! extra effects. Defaults reproduce the seed paper (Guzman et al., Table 1 and 2) at 400 r/min.

use crate::error::{Error, Result};

/// How the manufacturer's speed ratio 1 : -1.82 is read (SPEC §2).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KinematicsReading {
    /// The paper's PFC model: the bowl is translated on the disc circle and spun at
    /// `-ratio * w` in the inertial frame (the default).
    Paper,
    /// The ratio is relative to the disc: absolute bowl spin `(1 - ratio) * w`.
    DiscRelative,
}

impl KinematicsReading {
    /// Parse `"paper"` or `"disc-relative"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::Paper),
            "disc-relative" | "disc_relative" => Ok(Self::DiscRelative),
            _ => Err(Error::config("kinematics", name, "one of 'paper', 'disc-relative'")),
        }
    }

    /// The name used in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::DiscRelative => "disc-relative",
        }
    }
}

/// PFC's `dp_mode`: which parts of the contact dashpots are active (SPEC §5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DashpotMode {
    /// 0: full normal and shear dashpots (PFC's default; the normal force may turn tensile).
    Full = 0,
    /// 1: the normal dashpot may not make the total normal force tensile.
    NoTension = 1,
    /// 2: the shear dashpot is off while the contact slides.
    NoShearWhileSliding = 2,
    /// 3: both 1 and 2.
    NoTensionNoShearWhileSliding = 3,
}

impl DashpotMode {
    /// From PFC's integer code 0..=3.
    pub fn from_code(code: i64) -> Result<Self> {
        match code {
            0 => Ok(Self::Full),
            1 => Ok(Self::NoTension),
            2 => Ok(Self::NoShearWhileSliding),
            3 => Ok(Self::NoTensionNoShearWhileSliding),
            _ => Err(Error::config("dashpot_mode", code, "one of 0, 1, 2, 3 (PFC dp_mode)")),
        }
    }

    /// Whether the total normal force is kept compressive.
    pub fn limits_tension(self) -> bool {
        matches!(self, Self::NoTension | Self::NoTensionNoShearWhileSliding)
    }

    /// Whether the shear dashpot is switched off while sliding.
    pub fn drops_shear_while_sliding(self) -> bool {
        matches!(self, Self::NoShearWhileSliding | Self::NoTensionNoShearWhileSliding)
    }
}

/// All settings of one simulation, SI units throughout.
#[derive(Clone, Debug, PartialEq)]
pub struct MillConfig {
    /// Bowl inner radius [m] (default 0.03725: 74.5 mm diameter).
    pub bowl_radius: f64,
    /// Bowl inner height, bottom to lid [m] (default 0.0867).
    pub bowl_height: f64,
    /// Distance from the disc axis to the bowl axis, R [m] (default 0.0625).
    pub disc_radius: f64,
    /// Magnitude of the bowl-to-disc speed ratio (default 1.82; the bowl turns opposite).
    pub speed_ratio: f64,
    /// Reading of the speed ratio (default [`KinematicsReading::Paper`]).
    pub kinematics: KinematicsReading,
    /// Disc speed n [r/min] (default 400).
    pub speed_rpm: f64,
    /// Linear ramp of the disc speed from 0 to `speed_rpm` at the start of milling [s]
    /// (default 0: the paper starts at full speed).
    pub ramp_seconds: f64,
    /// Number of balls (default 15).
    pub n_balls: usize,
    /// Ball radius [m] (default 0.01).
    pub ball_radius: f64,
    /// Ball density [kg/m^3] (default 2650, agate).
    pub ball_density: f64,
    /// Per-entity normal stiffness of a ball [N/m] (default 2.8e9 = 4 R_p E, paper Eq. 5).
    pub ball_kn: f64,
    /// Per-entity shear stiffness of a ball [N/m] (default 2.8e9, Ks = Kn).
    pub ball_ks: f64,
    /// Per-entity normal stiffness of the walls [N/m] (default 2.8e9).
    pub wall_kn: f64,
    /// Per-entity shear stiffness of the walls [N/m] (default 2.8e9).
    pub wall_ks: f64,
    /// Ball friction coefficient (default 0.3); a contact uses the smaller of its two entities'.
    pub ball_friction: f64,
    /// Wall friction coefficient (default 0.3, agate liner).
    pub wall_friction: f64,
    /// PFC local damping coefficient alpha = L_d, 0 <= alpha < 1 (default 0.4, paper Table 2).
    pub local_damping: f64,
    /// Normal viscous critical-damping ratio V_dn (default 0.6, paper Table 2 at 400 r/min).
    pub viscous_normal: f64,
    /// Shear viscous critical-damping ratio V_ds (default 0.6).
    pub viscous_shear: f64,
    /// PFC dashpot mode (default 0).
    pub dashpot_mode: DashpotMode,
    /// Gravitational acceleration along -z, the bowl axis [m/s^2] (default 9.81).
    pub gravity: f64,
    /// Time step [s] (default 2.5e-7; see docs/model.md for the energy-residual study behind it).
    pub dt: f64,
    /// Settle time at rest under gravity before milling [s] (default 0.3).
    pub settle_seconds: f64,
    /// Seed of the random ball placement (default 1).
    pub seed: u64,
    /// Verlet skin added to the contact distance when listing neighbours [m] (default 1e-3).
    /// 0 gives the plain all-pairs search; results are bit-identical either way.
    pub neighbor_skin: f64,
    /// Overlap, as a share of the ball radius, above which the run is stopped as unstable
    /// (default 0.5).
    pub max_overlap_fraction: f64,
    /// Liner (ball-wall) friction coefficient used instead of min(ball, wall) when set
    /// (default: unset). A candidate missing effect (SPEC §8).
    pub liner_friction: Option<f64>,
    /// Liner (ball-wall) viscous damping ratio, normal and shear, used instead of V_dn/V_ds at
    /// ball-wall contacts when set (default: unset).
    pub liner_viscous: Option<f64>,
    /// Rolling friction coefficient mu_r of the constant directional torque model (default 0: off).
    pub rolling_friction: f64,
    /// Quadratic air-drag coefficient C_d of a ball moving through the air that turns with the
    /// bowl (default 0: off).
    pub air_drag_cd: f64,
    /// Air density [kg/m^3] (default 1.204, 20 °C).
    pub air_density: f64,
    /// Linear damping rate of ball motion relative to the bowl caused by the charge (ground
    /// material) [1/s] (default 0: off).
    pub charge_damping: f64,
}

impl Default for MillConfig {
    fn default() -> Self {
        Self {
            bowl_radius: 0.074_5 / 2.0,
            bowl_height: 0.086_7,
            disc_radius: 0.062_5,
            speed_ratio: 1.82,
            kinematics: KinematicsReading::Paper,
            speed_rpm: 400.0,
            ramp_seconds: 0.0,
            n_balls: 15,
            ball_radius: 0.01,
            ball_density: 2650.0,
            ball_kn: 2.8e9,
            ball_ks: 2.8e9,
            wall_kn: 2.8e9,
            wall_ks: 2.8e9,
            ball_friction: 0.3,
            wall_friction: 0.3,
            local_damping: 0.4,
            viscous_normal: 0.6,
            viscous_shear: 0.6,
            dashpot_mode: DashpotMode::Full,
            gravity: 9.81,
            dt: 2.5e-7,
            settle_seconds: 0.3,
            seed: 1,
            neighbor_skin: 1e-3,
            max_overlap_fraction: 0.5,
            liner_friction: None,
            liner_viscous: None,
            rolling_friction: 0.0,
            air_drag_cd: 0.0,
            air_density: 1.204,
            charge_damping: 0.0,
        }
    }
}

/// Largest charge: ~3 KB a ball, so ten million balls take ~30 GB, more than a workstation has;
/// refusing it up front turns an out-of-memory abort into a clear error.
pub const MAX_BALLS: usize = 10_000_000;

/// Largest ratio of bowl radius to ball radius (a million balls in one layer); beyond it the
/// placement grid alone would not fit in memory.
pub const MAX_BOWL_TO_BALL: f64 = 1000.0;

/// Largest default time step [s]: the energy-residual study in docs/validation.md.
pub const ACCURATE_DT: f64 = 2.5e-7;

/// PFC combines the stiffnesses of two entities in series: k = kA kB / (kA + kB) (SPEC §4).
pub fn series_stiffness(k_a: f64, k_b: f64) -> f64 {
    k_a * k_b / (k_a + k_b)
}

/// Critical-damping dashpot coefficient c = 2 beta sqrt(m_c k) [N s/m] (PFC viscous damping).
pub fn dashpot_coefficient(beta: f64, reduced_mass: f64, stiffness: f64) -> f64 {
    2.0 * beta * (reduced_mass * stiffness).sqrt()
}

impl MillConfig {
    /// Mass of one ball [kg].
    pub fn ball_mass(&self) -> f64 {
        self.ball_density * 4.0 / 3.0 * std::f64::consts::PI * self.ball_radius.powi(3)
    }

    /// Moment of inertia of one solid ball, 2/5 m r^2 [kg m^2].
    pub fn ball_inertia(&self) -> f64 {
        0.4 * self.ball_mass() * self.ball_radius * self.ball_radius
    }

    /// This config with the settings that the settle phase does not read (the disc is at rest
    /// until milling starts) set to fixed values: configs with equal keys settle alike, bit for
    /// bit.
    pub fn settle_key(&self) -> MillConfig {
        MillConfig { speed_rpm: 0.0, ramp_seconds: 0.0, ..self.clone() }
    }

    /// Disc angular speed w at full speed [rad/s].
    pub fn omega_disc(&self) -> f64 {
        self.speed_rpm * 2.0 * std::f64::consts::PI / 60.0
    }

    /// Ball-wall friction coefficient in use.
    pub fn ball_wall_friction(&self) -> f64 {
        self.liner_friction.unwrap_or(self.ball_friction.min(self.wall_friction))
    }

    /// Largest stable time step of the leapfrog for the stiffest single contact mode [s].
    ///
    /// The stiffest mode is the tangential spring of a stuck ball-ball contact, whose effective
    /// mass is m/7 (two solid spheres, each m * 2/7 in series): w_max = sqrt(7 k / m). With a
    /// dashpot of damping ratio zeta the explicit limit is 2 / w_max (sqrt(1 + zeta^2) - zeta).
    /// Several simultaneous contacts lower it further, so this is a necessary bound only.
    pub fn critical_dt(&self) -> f64 {
        let m = self.ball_mass();
        let k_bb = series_stiffness(self.ball_kn, self.ball_kn).max(series_stiffness(self.ball_ks, self.ball_ks));
        let k_bw = series_stiffness(self.ball_kn, self.wall_kn).max(series_stiffness(self.ball_ks, self.wall_ks));
        // Stuck ball-ball shear mode: effective mass m/7, dashpot built on m_c = m/2.
        let beta_bb = self.viscous_normal.max(self.viscous_shear);
        let zeta_bb = beta_bb * (3.5f64).sqrt();
        let w_bb = (7.0 * k_bb / m).sqrt();
        // Stuck ball-wall shear mode: effective mass 2m/7, dashpot built on m_c = m.
        let beta_bw = self.liner_viscous.unwrap_or(beta_bb);
        let zeta_bw = beta_bw * (3.5f64).sqrt();
        let w_bw = (3.5 * k_bw / m).sqrt();
        // A huge damping ratio makes sqrt(1 + z^2) - z inf - inf: no step is stable then.
        let limit = |w: f64, zeta: f64| {
            let dt = 2.0 / w * ((1.0 + zeta * zeta).sqrt() - zeta);
            if dt.is_finite() { dt } else { 0.0 }
        };
        limit(w_bb, zeta_bb).min(limit(w_bw, zeta_bw))
    }

    /// The default time step for these settings [s]: 0.3 of [`MillConfig::critical_dt`] (the
    /// margin covers balls with several stuck, damped contacts at once), and at most
    /// [`ACCURATE_DT`], the step that keeps the energy residual well under 0.1 % of the wall work.
    pub fn recommended_dt(&self) -> f64 {
        (0.3 * self.critical_dt()).min(ACCURATE_DT)
    }

    /// Refuse every setting outside its allowed range, naming the field.
    pub fn validate(&self) -> Result<()> {
        fn finite(field: &str, v: f64) -> Result<()> {
            if v.is_finite() { Ok(()) } else { Err(Error::config(field, v, "a finite number")) }
        }
        fn positive(field: &str, v: f64) -> Result<()> {
            finite(field, v)?;
            if v > 0.0 { Ok(()) } else { Err(Error::config(field, v, "a number > 0")) }
        }
        fn non_negative(field: &str, v: f64) -> Result<()> {
            finite(field, v)?;
            if v >= 0.0 { Ok(()) } else { Err(Error::config(field, v, "a number >= 0")) }
        }
        positive("bowl_radius", self.bowl_radius)?;
        positive("bowl_height", self.bowl_height)?;
        non_negative("disc_radius", self.disc_radius)?;
        non_negative("speed_ratio", self.speed_ratio)?;
        non_negative("speed_rpm", self.speed_rpm)?;
        non_negative("ramp_seconds", self.ramp_seconds)?;
        positive("ball_radius", self.ball_radius)?;
        positive("ball_density", self.ball_density)?;
        positive("ball_kn", self.ball_kn)?;
        positive("ball_ks", self.ball_ks)?;
        positive("wall_kn", self.wall_kn)?;
        positive("wall_ks", self.wall_ks)?;
        non_negative("ball_friction", self.ball_friction)?;
        non_negative("wall_friction", self.wall_friction)?;
        non_negative("local_damping", self.local_damping)?;
        if self.local_damping >= 1.0 {
            return Err(Error::config("local_damping", self.local_damping, "0 <= local_damping < 1"));
        }
        non_negative("viscous_normal", self.viscous_normal)?;
        non_negative("viscous_shear", self.viscous_shear)?;
        non_negative("gravity", self.gravity)?;
        positive("dt", self.dt)?;
        non_negative("settle_seconds", self.settle_seconds)?;
        non_negative("neighbor_skin", self.neighbor_skin)?;
        positive("max_overlap_fraction", self.max_overlap_fraction)?;
        if let Some(mu) = self.liner_friction {
            non_negative("liner_friction", mu)?;
        }
        if let Some(beta) = self.liner_viscous {
            non_negative("liner_viscous", beta)?;
        }
        non_negative("rolling_friction", self.rolling_friction)?;
        non_negative("air_drag_cd", self.air_drag_cd)?;
        non_negative("air_density", self.air_density)?;
        non_negative("charge_damping", self.charge_damping)?;
        if self.n_balls == 0 || self.n_balls > MAX_BALLS {
            return Err(Error::config("n_balls", self.n_balls, &format!("1 to {MAX_BALLS} balls")));
        }
        if 2.0 * self.ball_radius >= 2.0 * self.bowl_radius || 2.0 * self.ball_radius >= self.bowl_height {
            return Err(Error::config(
                "ball_radius",
                self.ball_radius,
                &format!(
                    "a ball diameter smaller than the bowl diameter ({} m) and height ({} m)",
                    2.0 * self.bowl_radius,
                    self.bowl_height
                ),
            ));
        }
        // The placement grids the bowl's cross-section in cells of a ball diameter.
        if self.bowl_radius / self.ball_radius > MAX_BOWL_TO_BALL {
            return Err(Error::config(
                "ball_radius",
                self.ball_radius,
                &format!("at least bowl_radius / {MAX_BOWL_TO_BALL} = {:.3e} m", self.bowl_radius / MAX_BOWL_TO_BALL),
            ));
        }
        // Random loose packings do not exceed ~0.55 solid fraction; refuse more than that.
        let bowl_volume = std::f64::consts::PI * self.bowl_radius.powi(2) * self.bowl_height;
        let ball_volume = self.n_balls as f64 * 4.0 / 3.0 * std::f64::consts::PI * self.ball_radius.powi(3);
        if ball_volume > 0.55 * bowl_volume {
            return Err(Error::config(
                "n_balls",
                self.n_balls,
                &format!(
                    "balls filling at most 55 % of the bowl volume (here {:.0} %); use fewer or smaller balls",
                    100.0 * ball_volume / bowl_volume
                ),
            ));
        }
        let dt_max = self.critical_dt();
        if !(self.dt <= dt_max) {
            return Err(Error::config(
                "dt",
                self.dt,
                &format!("dt <= {dt_max:.3e} s, the stability limit of the stiffest contact mode for these stiffness and damping settings"),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_stiffness_of_equal_entities_is_half() {
        assert_eq!(series_stiffness(2.8e9, 2.8e9), 1.4e9);
    }

    #[test]
    fn default_is_valid_and_matches_table_1() {
        let c = MillConfig::default();
        c.validate().unwrap();
        // m = 2650 * 4/3 pi (0.01)^3 = 0.0111003 kg
        assert!((c.ball_mass() - 0.011_100_294).abs() < 1e-8);
        assert_eq!(c.ball_kn, 4.0 * c.ball_radius * 70e9);
    }

    #[test]
    fn invalid_settings_name_the_field() {
        let cases: Vec<(&str, Box<dyn Fn(&mut MillConfig)>)> = vec![
            ("ball_radius", Box::new(|c| c.ball_radius = -1.0)),
            ("ball_density", Box::new(|c| c.ball_density = 0.0)),
            ("ball_kn", Box::new(|c| c.ball_kn = f64::NAN)),
            ("viscous_normal", Box::new(|c| c.viscous_normal = -0.1)),
            ("local_damping", Box::new(|c| c.local_damping = 1.0)),
            ("ball_friction", Box::new(|c| c.ball_friction = -0.3)),
            ("settle_seconds", Box::new(|c| c.settle_seconds = -1.0)),
            ("dt", Box::new(|c| c.dt = 1e-4)),
            ("dt", Box::new(|c| c.dt = f64::INFINITY)),
            ("n_balls", Box::new(|c| c.n_balls = 100)),
            ("ball_radius", Box::new(|c| c.ball_radius = 0.05)),
            ("ball_radius", Box::new(|c| c.ball_radius = 1e-12)),
            ("n_balls", Box::new(|c| c.n_balls = 20_000_000)),
            ("dt", Box::new(|c| c.viscous_normal = 9.6e307)),
        ];
        for (field, mutate) in cases {
            let mut c = MillConfig::default();
            mutate(&mut c);
            match c.validate() {
                Err(Error::Config { field: f, .. }) => assert_eq!(f, field),
                other => panic!("expected a config error on {field}, got {other:?}"),
            }
        }
    }
}
