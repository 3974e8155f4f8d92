//! Frame conventions, pose types and the only conversions between the
//! project's `nalgebra` (f64) maths and rapier's glam (f32) maths.
//!
//! # Conventions
//!
//! * World frame: z up, metres, radians, kilograms, newtons.
//! * A pose is named by the frames it maps: `world_from_base` maps a point
//!   expressed in the base frame into the world frame
//!   (`p_world = world_from_base * p_base`).
//! * The hand (tool centre point, "TCP") frame: origin midway between the two
//!   pad faces, `+z` is the approach direction (from the palm towards the
//!   object), `+y` is the closing axis pointing at finger 1 (the "left"
//!   finger), `x = y × z`.

pub mod camera;
pub mod grid;
pub mod lm;

pub use camera::Intrinsics;
pub use grid::PointGrid;

use nalgebra as na;

/// A rigid transform in f64 (rotation + translation), metres.
pub type Iso3 = na::Isometry3<f64>;
/// A 3-vector in f64.
pub type Vec3 = na::Vector3<f64>;
/// A 3-D point in f64.
pub type Point3 = na::Point3<f64>;
/// A unit quaternion in f64.
pub type UnitQuat = na::UnitQuaternion<f64>;

/// Converts a project pose into rapier's f32 glam pose.
pub fn to_rapier(pose: &Iso3) -> rapier3d::math::Pose {
    let t = pose.translation.vector;
    let q = pose.rotation.into_inner();
    rapier3d::math::Pose::from_parts(
        rapier3d::math::Vector::new(t.x as f32, t.y as f32, t.z as f32),
        rapier3d::math::Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32)
            .normalize(),
    )
}

/// Converts rapier's f32 glam pose into a project pose.
pub fn from_rapier(pose: &rapier3d::math::Pose) -> Iso3 {
    let t = pose.translation;
    let q = pose.rotation;
    Iso3::from_parts(
        na::Translation3::new(t.x as f64, t.y as f64, t.z as f64),
        UnitQuat::from_quaternion(na::Quaternion::new(
            q.w as f64, q.x as f64, q.y as f64, q.z as f64,
        )),
    )
}

/// The 4-connected neighbours of cell `i` of a `w` x `h` row-major grid
/// (left, right, up, down; those inside the grid).
pub fn neighbours4(i: usize, w: usize, h: usize) -> impl Iterator<Item = usize> {
    let (x, y) = (i % w, i / w);
    [
        (x > 0).then(|| i - 1),
        (x + 1 < w).then(|| i + 1),
        (y > 0).then(|| i - w),
        (y + 1 < h).then(|| i + w),
    ]
    .into_iter()
    .flatten()
}

/// Rotation from roll, pitch, yaw in radians (extrinsic x, then y, then z:
/// `R = Rz(yaw) * Ry(pitch) * Rx(roll)`), the URDF `rpy` convention.
pub fn rot_from_rpy(roll: f64, pitch: f64, yaw: f64) -> UnitQuat {
    UnitQuat::from_euler_angles(roll, pitch, yaw)
}

/// Pose from a translation in metres and roll, pitch, yaw in radians.
pub fn iso_from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Iso3 {
    Iso3::from_parts(
        na::Translation3::new(xyz[0], xyz[1], xyz[2]),
        rot_from_rpy(rpy[0], rpy[1], rpy[2]),
    )
}

/// A planar pose (x, y in metres, yaw in radians), used for the mobile base.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pose2 {
    /// x in metres.
    pub x: f64,
    /// y in metres.
    pub y: f64,
    /// Heading in radians, counter-clockwise from +x.
    pub yaw: f64,
}

impl Pose2 {
    /// Lifts the planar pose into a 3-D pose on the floor (z = 0).
    pub fn to_iso3(&self) -> Iso3 {
        Iso3::from_parts(
            na::Translation3::new(self.x, self.y, 0.0),
            UnitQuat::from_axis_angle(&Vec3::z_axis(), self.yaw),
        )
    }
}

/// Splits the rotation `q` into a twist about `axis` and the remaining swing;
/// returns the swing angle in radians (the tilt away from `axis`).
pub fn swing_angle(q: &UnitQuat, axis: &Vec3) -> f64 {
    let a = axis.normalize();
    let v = q.quaternion().imag();
    let proj = a * v.dot(&a);
    let twist = na::Quaternion::new(q.quaternion().w, proj.x, proj.y, proj.z);
    if twist.norm() < 1e-12 {
        return q.angle();
    }
    let twist = UnitQuat::from_quaternion(twist);
    let swing = q * twist.inverse();
    swing.angle()
}

/// The radius, m, at which [`displacement_m`] weighs an object's rotation
/// when a move is reported without the object's own size
/// (`object_moved_mm`, [`crate::eval::outcome::LiftOutcome::moved_before_approach_m`]):
/// a hand-size object's points within 0.1 m of its origin.
pub const REPORTED_MOVE_RADIUS_M: f64 = 0.1;

/// How far a body moved from pose `a` to pose `b` (both world from
/// body), m: its origin's displacement plus the rotation angle times
/// `radius_m`, which bounds how far any of its points within `radius_m` of
/// the origin moved.
pub fn displacement_m(a: &Iso3, b: &Iso3, radius_m: f64) -> f64 {
    let d = a.inverse() * b;
    d.translation.vector.norm() + radius_m * d.rotation.angle()
}

/// Wraps an angle into (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

/// The `q`-quantile (`q` in [0, 1]) of `v` by nearest rank: the element
/// at index `round((n - 1) q)` of the sorted values (NaN values sort
/// last); NaN when `v` is empty. Sorts `v` in place. The project's one
/// quantile rule: its own code rather than a statistics crate's, whose
/// interpolating quantiles would move every reported median and p90 (and
/// the dense stage's vote threshold) off the figures measured so far.
pub fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize]
}

/// The median of `v` by [`quantile`]'s rule (the upper median for an
/// even count); NaN when empty. Sorts `v` in place.
pub fn median(v: &mut [f64]) -> f64 {
    quantile(v, 0.5)
}

/// `world_from_cam` of an optical-frame camera at `eye` looking at
/// `target`; `up` (world) maps to image up (−y) as far as possible.
pub fn look_at(eye: Point3, target: Point3, up: Vec3) -> Iso3 {
    let z = (target - eye).normalize();
    let mut x = z.cross(&up);
    if x.norm() < 1e-9 {
        x = z.cross(&Vec3::x());
        if x.norm() < 1e-9 {
            x = z.cross(&Vec3::y());
        }
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    Iso3::from_parts(
        nalgebra::Translation3::from(eye.coords),
        nalgebra::UnitQuaternion::from_rotation_matrix(&r),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rapier_round_trip() {
        let p = iso_from_xyz_rpy([0.1, -0.2, 0.3], [0.3, -0.4, 1.2]);
        let q = from_rapier(&to_rapier(&p));
        assert!((p.translation.vector - q.translation.vector).norm() < 1e-6);
        assert!(p.rotation.angle_to(&q.rotation) < 1e-6);
    }

    #[test]
    fn swing_ignores_twist() {
        let twist = UnitQuat::from_axis_angle(&Vec3::z_axis(), 0.7);
        assert!(swing_angle(&twist, &Vec3::z()) < 1e-9);
        let tilt = UnitQuat::from_axis_angle(&Vec3::x_axis(), 0.3);
        assert!((swing_angle(&(tilt * twist), &Vec3::z()) - 0.3).abs() < 1e-9);
    }
}
