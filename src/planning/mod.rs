//! Planning: the grasp representation and the arm motions that execute it
//! ([`motion`]). Later stages add viewpoints, grasp search, reachability
//! and base paths here.

pub mod base_path;
pub mod deliver;
pub mod drive;
pub mod grasp_plan;
pub mod motion;
pub mod next_view;
pub mod observe;

use crate::math::{Iso3, Vec3};

/// A parallel-jaw grasp: the hand pose and the opening to approach with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grasp {
    /// `world_from_tcp` at the grasp (tcp frame: +z approach, +y closing axis).
    pub world_from_tcp: Iso3,
    /// Width of the object between the pads, m (the jaws open wider to approach).
    pub width_m: f64,
}

impl Grasp {
    /// Approach direction, world frame (unit).
    pub fn approach(&self) -> Vec3 {
        self.world_from_tcp.rotation * Vec3::z()
    }

    /// Closing axis, world frame (unit, towards the left finger).
    pub fn closing_axis(&self) -> Vec3 {
        self.world_from_tcp.rotation * Vec3::y()
    }

    /// The same grasp with the fingers swapped (rotated half a turn about
    /// the approach axis): physically equivalent for a symmetric gripper.
    pub fn flipped(&self) -> Grasp {
        Grasp {
            world_from_tcp: self.world_from_tcp * Iso3::rotation(Vec3::z() * std::f64::consts::PI),
            width_m: self.width_m,
        }
    }

    /// The grasp translated by `d` metres (world frame).
    pub fn translated(&self, d: Vec3) -> Grasp {
        Grasp {
            world_from_tcp: Iso3::from_parts(
                (self.world_from_tcp.translation.vector + d).into(),
                self.world_from_tcp.rotation,
            ),
            width_m: self.width_m,
        }
    }
}
