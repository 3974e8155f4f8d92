//! What the brain is told before it starts: the [`Task`]. It replaces the
//! [`crate::scene::Scene`] (which holds the true mesh, pose and mass of
//! every object) on the brain's side: the known map, a rough hint of where
//! the target stands, the robot's own model and the configurations of
//! observation, execution and delivery.
//!
//! The hint is "roughly given", as in the paper: the placed target's
//! bounding-box centre plus seeded noise (the scene's
//! `target_hint_noise_m`), or the scene's explicit `target_hint`. It is
//! never the exact spawn pose.
//!
//! World frame, z up, metres. Layer: episode (above perception and
//! planning, whose configurations it carries; below the world side, which
//! builds it from a scene).

use std::sync::Arc;

use crate::map::KnownMap;
use crate::planning::deliver::DeliverySpec;
use crate::planning::motion::TrialSpec;
use crate::planning::observe::ObservationConfig;
use crate::robot::RobotModel;

/// The brain's whole brief for one episode.
#[derive(Clone, Debug)]
pub struct Task {
    /// A name for records (the scene's).
    pub name: String,
    /// The known map: furniture, mapped floor area, floor.
    pub map: KnownMap,
    /// Roughly where the target stands, world x, y, m.
    pub target_hint_xy: [f64; 2],
    /// The robot's own model (from its URDF).
    pub robot: Arc<RobotModel>,
    /// The observation path (stations, frames, standoff, arc, elevations).
    pub observation: ObservationConfig,
    /// How to approach, close, lift, hold and shake.
    pub trial: TrialSpec,
    /// Where to deliver the object after the lift, if at all.
    pub delivery: Option<DeliverySpec>,
}

impl Task {
    /// Height of the surface the target stands on, from the known map
    /// under the hint (the highest furniture top whose footprint holds
    /// it, else the floor), m.
    pub fn support_height(&self) -> Option<f64> {
        self.map.support_height(self.target_hint_xy)
    }

    /// The known map as the base planner sees it: furniture inflated by
    /// the base's circumscribed radius.
    pub fn base_map(&self) -> crate::planning::base_path::OccupancyGrid {
        let h = self.robot.base_half_extents;
        crate::planning::base_path::OccupancyGrid::from_map(&self.map, h[0].hypot(h[1]))
    }
}
