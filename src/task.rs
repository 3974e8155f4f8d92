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
use crate::perception::silhouette::SilhouetteConfig;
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
    /// The silhouettes, occupancy and visual hull settings.
    pub silhouette: SilhouetteConfig,
    /// How to approach, close, lift, hold and shake.
    pub trial: TrialSpec,
    /// Where to deliver the object after the lift, if at all.
    pub delivery: Option<DeliverySpec>,
    /// The pads' foam and grip force.
    pub pads: crate::contact::PadPress,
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

/// A field of a [`TaskRecord`] that does not make a task.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct TaskRecordError {
    /// The field (`urdf`, `furniture[2].rotation_xyzw`, ...).
    pub field: String,
    /// Why.
    pub reason: String,
}

/// A piece of furniture as a log records it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FurnitureRecord {
    /// Name.
    pub name: String,
    /// Half extents of the box, m.
    pub half_extents_m: [f64; 3],
    /// Box centre, world frame, m.
    pub translation_m: [f64; 3],
    /// Box orientation, world frame, unit quaternion `[x, y, z, w]`.
    pub rotation_xyzw: [f64; 4],
    /// Friction coefficient.
    pub friction: f64,
    /// Colour, linear RGB (for pictures only).
    pub colour: [f32; 3],
}

/// A [`Task`] as a robot log records it (`log.json`'s `task`). Every
/// field is what the robot was told, never truth.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskRecord {
    /// Name.
    pub name: String,
    /// The robot's URDF, relative to the log's folder (or absolute).
    pub urdf: std::path::PathBuf,
    /// Which URDF links and joints are the tcp, camera, laser, palm,
    /// fingers and pads.
    pub robot_names: crate::robot::RobotNames,
    /// Known furniture boxes.
    pub furniture: Vec<FurnitureRecord>,
    /// Mapped floor area `[x_min, y_min, x_max, y_max]`, m.
    pub map_bounds_m: [f64; 4],
    /// Base planner's grid cell, m.
    pub map_cell_m: f64,
    /// True if there is a floor at z = 0.
    pub floor: bool,
    /// Rough target position, world x, y, m.
    pub target_hint_xy: [f64; 2],
    /// The observation path.
    pub observation: ObservationConfig,
    /// The silhouettes' settings (absent in logs before them: the
    /// defaults).
    #[serde(default)]
    pub silhouette: SilhouetteConfig,
    /// The grasp execution.
    pub trial: TrialSpec,
    /// The delivery, if any.
    pub delivery: Option<DeliverySpec>,
    /// The pads' foam and grip force (absent in logs before it: the
    /// defaults).
    #[serde(default)]
    pub pads: crate::contact::PadPress,
}

impl Task {
    /// The task as a log records it, with the URDF named `urdf`.
    pub fn record(&self, urdf: &std::path::Path) -> TaskRecord {
        TaskRecord {
            name: self.name.clone(),
            urdf: urdf.to_path_buf(),
            robot_names: self.robot.names.clone(),
            furniture: self
                .map
                .furniture
                .iter()
                .map(|f| {
                    let t = f.world_from_box.translation.vector;
                    let q = f.world_from_box.rotation.into_inner();
                    FurnitureRecord {
                        name: f.name.clone(),
                        half_extents_m: [f.half_extents.x, f.half_extents.y, f.half_extents.z],
                        translation_m: [t.x, t.y, t.z],
                        rotation_xyzw: [q.i, q.j, q.k, q.w],
                        friction: f.friction,
                        colour: f.colour,
                    }
                })
                .collect(),
            map_bounds_m: self.map.bounds_m,
            map_cell_m: self.map.cell_m,
            floor: self.map.floor,
            target_hint_xy: self.target_hint_xy,
            observation: self.observation,
            silhouette: self.silhouette,
            trial: self.trial.clone(),
            delivery: self.delivery.clone(),
            pads: self.pads,
        }
    }
}

impl TaskRecord {
    /// The task again, its URDF loaded (relative paths from `dir`).
    /// Errors name the field.
    pub fn to_task(&self, dir: &std::path::Path) -> Result<Task, TaskRecordError> {
        let err = |field: String, reason: String| TaskRecordError { field, reason };
        use crate::math::{Iso3, UnitQuat, Vec3};
        let urdf = if self.urdf.is_absolute() {
            self.urdf.clone()
        } else {
            dir.join(&self.urdf)
        };
        let robot = RobotModel::load(&urdf, &self.robot_names)
            .map_err(|e| err("urdf".into(), e.to_string()))?;
        self.silhouette
            .validate()
            .map_err(|e| err(format!("silhouette.{}", e.field), e.reason))?;
        let mut furniture = Vec::new();
        for (i, f) in self.furniture.iter().enumerate() {
            let [x, y, z, w] = f.rotation_xyzw;
            let q = nalgebra::Quaternion::new(w, x, y, z);
            if !(q.norm() > 0.5 && q.norm() < 1.5) {
                return Err(err(
                    format!("furniture[{i}].rotation_xyzw"),
                    format!("not a unit quaternion ({:?})", f.rotation_xyzw),
                ));
            }
            let t = f.translation_m;
            let h = f.half_extents_m;
            if h.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(err(
                    format!("furniture[{i}].half_extents_m"),
                    format!("must be positive, got {h:?}"),
                ));
            }
            furniture.push(crate::map::Furniture {
                name: f.name.clone(),
                half_extents: Vec3::new(h[0], h[1], h[2]),
                world_from_box: Iso3::from_parts(
                    nalgebra::Translation3::new(t[0], t[1], t[2]),
                    // As recorded (no renormalisation: the replayed map must be
                    // bit for bit the live one).
                    UnitQuat::new_unchecked(q),
                ),
                friction: f.friction,
                colour: f.colour,
            });
        }
        Ok(Task {
            name: self.name.clone(),
            map: KnownMap {
                furniture,
                bounds_m: self.map_bounds_m,
                cell_m: self.map_cell_m,
                floor: self.floor,
            },
            target_hint_xy: self.target_hint_xy,
            robot: Arc::new(robot),
            observation: self.observation,
            silhouette: self.silhouette,
            trial: self.trial.clone(),
            delivery: self.delivery.clone(),
            pads: self.pads,
        })
    }
}
