//! The bowl's walls: a cylinder and two planes fixed in the bowl frame (SPEC §3).
//!
//! Geometry is computed in the bowl frame. The cylinder is axisymmetric and the planes are
//! normal to the bowl axis, which is the lab z axis, so the bowl's rotation angle never enters:
//! the ball centre relative to the bowl centre gives the overlap and the normal directly.

use crate::contact::Lane;
use crate::kinematics::{BowlFrame, BowlState};
use crate::math::Vec3;
use nalgebra::Vector3;
use simba::simd::SimdBool;

/// Which wall a ball touches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wall {
    /// The cylindrical side wall.
    Cylinder = 0,
    /// The bottom plane, z = 0.
    Bottom = 1,
    /// The lid, z = bowl height.
    Lid = 2,
}

/// The three walls, in the order of the per-ball wall contact slots.
pub const WALLS: [Wall; 3] = [Wall::Cylinder, Wall::Bottom, Wall::Lid];

/// Geometry of a sphere touching a wall (`T` = f64, or one mill per lane).
#[derive(Clone, Copy, Debug)]
pub struct WallContact<T: Lane = f64> {
    /// Overlap [m], > 0.
    pub overlap: T,
    /// Unit normal from the ball centre towards the wall (lab frame).
    pub normal: Vector3<T>,
}

/// The bowl: a cylinder of radius `radius` between the planes z = 0 and z = `height`.
#[derive(Clone, Copy, Debug)]
pub struct Bowl {
    /// Inner radius [m].
    pub radius: f64,
    /// Inner height [m].
    pub height: f64,
}

impl Bowl {
    /// Contact of a sphere (centre `x`, radius `r`, lab frame) with one wall, if they overlap.
    #[inline]
    pub fn contact(&self, wall: Wall, x: &Vec3, r: f64, bowl: &BowlState) -> Option<WallContact> {
        let (touches, contact) = self.contact_lanes(wall, x, r, &bowl.frame());
        touches.then_some(contact)
    }

    /// [`Bowl::contact`] lane by lane: which lanes touch, and their geometry (the other lanes'
    /// values are meaningless; all zero when no lane touches).
    #[inline(always)]
    pub fn contact_lanes<T: Lane>(&self, wall: Wall, x: &Vector3<T>, r: T, bowl: &BowlFrame<T>) -> (T::SimdBool, WallContact<T>) {
        match wall {
            Wall::Cylinder => cylinder_lanes(x, r, bowl, T::splat(self.radius)),
            Wall::Bottom => plane_lanes(x.z - bowl.centre.z, r, -1.0),
            Wall::Lid => plane_lanes(T::splat(self.height) - (x.z - bowl.centre.z), r, 1.0),
        }
    }
}

/// [`contact_sphere_cylinder`] over lanes.
#[inline(always)]
fn cylinder_lanes<T: Lane>(x: &Vector3<T>, r: T, bowl: &BowlFrame<T>, radius: T) -> (T::SimdBool, WallContact<T>) {
    let px = x.x - bowl.centre.x;
    let py = x.y - bowl.centre.y;
    let rho2 = px * px + py * py;
    let reach = radius - r;
    // Negated, so that a NaN position counts as touching.
    let touches = !rho2.simd_le(reach * reach);
    if !touches.any() {
        return (touches, WallContact { overlap: T::zero(), normal: Vector3::zeros() });
    }
    let rho = rho2.simd_sqrt();
    // rho > reach >= 0 where it touches (validated: r < radius), so the normal is well defined.
    (touches, WallContact { overlap: rho - reach, normal: Vector3::new(px / rho, py / rho, T::zero()) })
}

/// [`contact_sphere_plane`] over lanes.
#[inline(always)]
fn plane_lanes<T: Lane>(distance: T, r: T, normal_z: f64) -> (T::SimdBool, WallContact<T>) {
    let touches = !distance.simd_ge(r);
    if !touches.any() {
        return (touches, WallContact { overlap: T::zero(), normal: Vector3::zeros() });
    }
    (touches, WallContact { overlap: r - distance, normal: Vector3::new(T::zero(), T::zero(), T::splat(normal_z)) })
}

impl Bowl {
    /// False only when [`Bowl::contact`] finds no contact with any of the three walls: the same
    /// tests with the same expressions, without the normals. The step skips balls far from all
    /// walls with it (most of the charge at any instant).
    #[inline(always)]
    pub fn may_touch(&self, x: &Vec3, r: f64, bowl: &BowlState) -> bool {
        self.may_touch_lanes(x, r, &bowl.centre)
    }

    /// [`Bowl::may_touch`] lane by lane (the bowl centre `centre` per lane): the lanes where the
    /// ball may touch a wall. Every step driver's pre-test.
    #[inline(always)]
    pub fn may_touch_lanes<T: Lane>(&self, x: &Vector3<T>, r: T, centre: &Vector3<T>) -> T::SimdBool {
        let px = x.x - centre.x;
        let py = x.y - centre.y;
        let reach = T::splat(self.radius) - r;
        let rel_z = x.z - centre.z;
        // Negated forms, so that a NaN position counts as touching, as in `contact`.
        !(px * px + py * py).simd_le(reach * reach) | !rel_z.simd_ge(r) | !(T::splat(self.height) - rel_z).simd_ge(r)
    }
}

/// Sphere inside a cylinder of radius `radius` about the bowl axis: overlap |p_xy| + r - R_bowl.
#[inline]
pub fn contact_sphere_cylinder(x: &Vec3, r: f64, bowl: &BowlState, radius: f64) -> Option<WallContact> {
    let (touches, contact) = cylinder_lanes(x, r, &bowl.frame(), radius);
    touches.then_some(contact)
}

/// Sphere and a plane at signed distance `distance` from its centre, the plane's outward
/// normal being `normal_z` along z.
#[inline]
pub fn contact_sphere_plane(distance: f64, r: f64, normal_z: f64) -> Option<WallContact> {
    let (touches, contact) = plane_lanes(distance, r, normal_z);
    touches.then_some(contact)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MillConfig;
    use crate::kinematics::BowlMotion;

    #[test]
    fn cylinder_overlap_is_radial_distance_plus_radius_minus_bowl_radius() {
        let motion = BowlMotion::new(&MillConfig::default());
        let s = motion.at(0.01);
        let bowl = Bowl { radius: 0.03725, height: 0.0867 };
        // a ball 0.028 m from the axis in an arbitrary direction of the bowl frame
        let x = s.to_lab(&Vec3::new(0.028 * 0.6, 0.028 * 0.8, 0.04));
        let c = bowl.contact(Wall::Cylinder, &x, 0.01, &s).unwrap();
        assert!((c.overlap - (0.028 + 0.01 - 0.03725)).abs() < 1e-12);
        assert!((c.normal.norm() - 1.0).abs() < 1e-12);
        assert!(bowl.contact(Wall::Bottom, &x, 0.01, &s).is_none());
        let inside = s.to_lab(&Vec3::new(0.02, 0.0, 0.04));
        assert!(bowl.contact(Wall::Cylinder, &inside, 0.01, &s).is_none());
    }

    #[test]
    fn may_touch_is_false_only_without_any_contact() {
        let motion = BowlMotion::new(&MillConfig::default());
        let bowl = Bowl { radius: 0.03725, height: 0.0867 };
        let mut rng = crate::math::SplitMix64::new(11);
        let mut touching = 0;
        for k in 0..20_000 {
            let s = motion.at(1e-4 * k as f64);
            // bowl coordinates spread a little beyond the bowl, so that all cases occur
            let p = Vec3::new(rng.uniform() * 0.08 - 0.04, rng.uniform() * 0.08 - 0.04, rng.uniform() * 0.1 - 0.005);
            let x = s.to_lab(&p);
            let any = WALLS.iter().any(|&w| bowl.contact(w, &x, 0.01, &s).is_some());
            assert_eq!(bowl.may_touch(&x, 0.01, &s), any, "{p:?}");
            touching += any as usize;
        }
        assert!(touching > 2_000 && touching < 18_000, "{touching}");
        let s = motion.at(0.0);
        assert!(bowl.may_touch(&Vec3::new(f64::NAN, 0.0, 0.04), 0.01, &s));
    }

    #[test]
    fn planes() {
        let s = BowlMotion::new(&MillConfig::default()).at(0.0);
        let bowl = Bowl { radius: 0.03725, height: 0.0867 };
        let low = s.to_lab(&Vec3::new(0.0, 0.0, 0.0099));
        let c = bowl.contact(Wall::Bottom, &low, 0.01, &s).unwrap();
        assert!((c.overlap - 1e-4).abs() < 1e-12 && c.normal.z == -1.0);
        let high = s.to_lab(&Vec3::new(0.0, 0.0, 0.0867 - 0.0098));
        let c = bowl.contact(Wall::Lid, &high, 0.01, &s).unwrap();
        assert!((c.overlap - 2e-4).abs() < 1e-12 && c.normal.z == 1.0);
    }
}
