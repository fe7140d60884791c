//! The bowl's motion (SPEC §2, paper Eqs. 1-4): its centre on the disc circle, its spin, and the
//! velocity of any point fixed in the bowl.
//!
//! Lab frame: origin on the disc axis, z up along the bowl axis. Milling time t starts at 0.
//! The disc angle is phi(t) = integral of w; the bowl centre is
//! c = R (sin phi, -cos phi, 0), so that its velocity is V (cos phi, sin phi) with V = R w
//! (Eq. 3 with t_1/4 = 15 / n). The bowl's absolute spin is `spin_factor * w`, with
//! spin_factor = -ratio (paper reading) or 1 - ratio (disc-relative reading).

use crate::config::{KinematicsReading, MillConfig};
use crate::contact::Lane;
use crate::math::Vec3;
use nalgebra::Vector3;

/// The bowl's motion at one instant.
#[derive(Clone, Copy, Debug)]
pub struct BowlState {
    /// Bowl centre (on the bottom plane) [m], lab frame.
    pub centre: Vec3,
    /// Velocity of the bowl centre [m/s], lab frame.
    pub velocity: Vec3,
    /// Absolute angular velocity of the bowl about its own axis (z) [rad/s].
    pub spin: f64,
    /// Bowl rotation angle about its axis since the start of milling [rad].
    pub angle: f64,
    /// Disc angle phi [rad].
    pub disc_angle: f64,
}

impl BowlState {
    /// Velocity of the bowl-fixed point at `x` [m/s]: V_c + Omega x (x - c), Omega = (0, 0, spin).
    #[inline]
    pub fn point_velocity(&self, x: &Vec3) -> Vec3 {
        self.frame().point_velocity(x)
    }

    /// What the contacts need of the bowl's motion now.
    #[inline(always)]
    pub fn frame(&self) -> BowlFrame {
        BowlFrame { centre: self.centre, velocity: self.velocity, spin: self.spin }
    }

    /// Transform a lab position into bowl coordinates (origin at the bowl's bottom centre, axes
    /// turning with the bowl).
    pub fn to_bowl(&self, x: &Vec3) -> Vec3 {
        let r = x - self.centre;
        let (s, c) = self.angle.sin_cos();
        Vec3::new(c * r.x + s * r.y, -s * r.x + c * r.y, r.z)
    }

    /// Transform bowl coordinates into a lab position.
    pub fn to_lab(&self, p: &Vec3) -> Vec3 {
        let (s, c) = self.angle.sin_cos();
        self.centre + Vec3::new(c * p.x - s * p.y, s * p.x + c * p.y, p.z)
    }
}

/// The bowl's centre, its velocity and its spin at one instant: what the contacts and the ball
/// update need of its motion (`T` = f64, or one mill per lane).
#[derive(Clone, Copy, Debug)]
pub struct BowlFrame<T: Lane = f64> {
    /// Bowl centre [m], lab frame.
    pub centre: Vector3<T>,
    /// Velocity of the bowl centre [m/s], lab frame.
    pub velocity: Vector3<T>,
    /// Absolute angular velocity of the bowl about its own axis (z) [rad/s].
    pub spin: T,
}

impl<T: Lane> BowlFrame<T> {
    /// Velocity of the bowl-fixed point at `x` [m/s]: V_c + Omega x (x - c), Omega = (0, 0, spin).
    #[inline(always)]
    pub fn point_velocity(&self, x: &Vector3<T>) -> Vector3<T> {
        let r = x - self.centre;
        Vector3::new(self.velocity.x - self.spin * r.y, self.velocity.y + self.spin * r.x, self.velocity.z)
    }
}

/// The prescribed motion of the bowl for one config.
#[derive(Clone, Copy, Debug)]
pub struct BowlMotion {
    /// Disc radius R [m].
    pub disc_radius: f64,
    /// Full disc speed w [rad/s].
    pub omega: f64,
    /// Absolute bowl spin per unit disc speed.
    pub spin_factor: f64,
    /// Linear speed ramp duration [s] (0: full speed from t = 0).
    pub ramp_seconds: f64,
}

impl BowlMotion {
    /// The motion a config prescribes.
    pub fn new(cfg: &MillConfig) -> Self {
        let spin_factor = match cfg.kinematics {
            KinematicsReading::Paper => -cfg.speed_ratio,
            KinematicsReading::DiscRelative => 1.0 - cfg.speed_ratio,
        };
        Self { disc_radius: cfg.disc_radius, omega: cfg.omega_disc(), spin_factor, ramp_seconds: cfg.ramp_seconds }
    }

    /// Disc speed w(t) and angle phi(t). Before milling (t < 0) the disc is at rest at phi = 0.
    pub fn disc(&self, t: f64) -> (f64, f64) {
        if t <= 0.0 {
            (0.0, 0.0)
        } else if t < self.ramp_seconds {
            let w = self.omega * t / self.ramp_seconds;
            (w, 0.5 * w * t)
        } else {
            (self.omega, self.omega * (t - 0.5 * self.ramp_seconds))
        }
    }

    /// The bowl's state at milling time `t` [s].
    #[inline]
    pub fn at(&self, t: f64) -> BowlState {
        let (w, phi) = self.disc(t);
        let (s, c) = phi.sin_cos();
        let r = self.disc_radius;
        BowlState {
            centre: Vec3::new(r * s, -r * c, 0.0),
            velocity: Vec3::new(r * w * c, r * w * s, 0.0),
            spin: self.spin_factor * w,
            angle: self.spin_factor * phi,
            disc_angle: phi,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper(speed: f64) -> BowlMotion {
        BowlMotion::new(&MillConfig { speed_rpm: speed, ..MillConfig::default() })
    }

    #[test]
    fn centre_velocity_follows_eq3_quarter_turns() {
        // Eq. 3-4: at t = k t_1/4 with t_1/4 = 15/n the velocity is (V,0), (0,V), (-V,0), (0,-V).
        let n = 200.0;
        let m = paper(n);
        let v = 0.0625 * n * 2.0 * std::f64::consts::PI / 60.0;
        let quarter = 15.0 / n;
        let expected = [(v, 0.0), (0.0, v), (-v, 0.0), (0.0, -v)];
        for (k, (vx, vy)) in expected.iter().enumerate() {
            let s = m.at(1e-12 + k as f64 * quarter);
            assert!((s.velocity.x - vx).abs() < 1e-9 && (s.velocity.y - vy).abs() < 1e-9, "quarter {k}");
        }
    }

    #[test]
    fn bowl_point_velocity_is_derivative_of_its_path() {
        for reading in [KinematicsReading::Paper, KinematicsReading::DiscRelative] {
            let m = BowlMotion::new(&MillConfig { kinematics: reading, ..MillConfig::default() });
            let p = Vec3::new(0.02, -0.01, 0.03); // a point fixed in the bowl, bowl coordinates
            let t = 0.0123;
            let h = 1e-7;
            let numeric = (m.at(t + h).to_lab(&p) - m.at(t - h).to_lab(&p)) / (2.0 * h);
            let s = m.at(t);
            let analytic = s.point_velocity(&s.to_lab(&p));
            assert!((numeric - analytic).norm() < 1e-6 * analytic.norm(), "{reading:?}");
        }
    }

    #[test]
    fn spin_of_both_readings() {
        let w = 400.0 * 2.0 * std::f64::consts::PI / 60.0;
        assert!((paper(400.0).at(1.0).spin + 1.82 * w).abs() < 1e-9);
        let rel = BowlMotion::new(&MillConfig { kinematics: KinematicsReading::DiscRelative, ..MillConfig::default() });
        assert!((rel.at(1.0).spin + 0.82 * w).abs() < 1e-9);
        // Disc-relative: after one disc turn the bowl has turned -0.82 turns in the lab, i.e.
        // -1.82 turns relative to the disc.
        let t_turn = 60.0 / 400.0;
        let s = rel.at(t_turn);
        assert!((s.angle - s.disc_angle + 1.82 * 2.0 * std::f64::consts::PI).abs() < 1e-9);
    }

    #[test]
    fn ramp_integrates_speed() {
        let m = BowlMotion::new(&MillConfig { ramp_seconds: 0.5, ..MillConfig::default() });
        let (w, phi) = m.disc(0.25);
        assert!((w - 0.5 * m.omega).abs() < 1e-12);
        assert!((phi - 0.5 * 0.5 * m.omega * 0.25).abs() < 1e-12);
        let (_, phi_full) = m.disc(1.0);
        assert!((phi_full - m.omega * 0.75).abs() < 1e-12);
    }

    #[test]
    fn bowl_transform_round_trip() {
        let s = paper(300.0).at(0.07);
        let x = Vec3::new(0.01, 0.02, 0.03);
        assert!((s.to_lab(&s.to_bowl(&x)) - x).norm() < 1e-15);
    }
}
