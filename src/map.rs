//! The known map: what the robot is told about its surroundings before
//! it starts (the furniture's boxes, the mapped floor area, whether there
//! is a floor), as the paper's robot carries a map of its room. Brain-side
//! knowledge, not simulator truth: the scene file states it, and the
//! simulator builds the same boxes as bodies.
//!
//! World frame, z up, metres. Layer: beside mesh (imports only math).

use crate::math::{Iso3, Point3, Vec3};

/// A validated piece of furniture (a box).
#[derive(Clone, Debug)]
pub struct Furniture {
    /// Name from the scene.
    pub name: String,
    /// Half extents, m.
    pub half_extents: Vec3,
    /// `world_from_box` (box centre).
    pub world_from_box: Iso3,
    /// Friction coefficient.
    pub friction: f64,
    /// Render colour, linear RGB.
    pub colour: [f32; 3],
}

impl Furniture {
    /// Height of the highest point of the box, m.
    pub fn top_z(&self) -> f64 {
        let mut top = f64::MIN;
        for c in 0..8 {
            let s = |k: usize| if c & (1 << k) != 0 { 1.0 } else { -1.0 };
            let p = self.world_from_box
                * Point3::new(
                    s(0) * self.half_extents.x,
                    s(1) * self.half_extents.y,
                    s(2) * self.half_extents.z,
                );
            top = top.max(p.z);
        }
        top
    }

    /// True if the world point lies inside the box, shrunk by `margin` m.
    pub fn contains(&self, p: &Point3, margin: f64) -> bool {
        let l = self.world_from_box.inverse_transform_point(p);
        (0..3).all(|k| l[k].abs() < self.half_extents[k] - margin)
    }
}

/// The known map as the robot is given it.
#[derive(Clone, Debug, Default)]
pub struct KnownMap {
    /// Furniture boxes, world frame.
    pub furniture: Vec<Furniture>,
    /// `[x_min, y_min, x_max, y_max]` of the mapped floor area, m.
    pub bounds_m: [f64; 4],
    /// Cell size of the base planner's occupancy grid, m.
    pub cell_m: f64,
    /// True if there is a floor (objects may stand on it, at z = 0).
    pub floor: bool,
}

impl KnownMap {
    /// Height of the surface an object at `xy` (world, m) stands on: the
    /// highest furniture top whose footprint holds `xy`, else the floor
    /// (0), else None.
    pub fn support_height(&self, xy: [f64; 2]) -> Option<f64> {
        furniture_top_under(&self.furniture, xy).or(self.floor.then_some(0.0))
    }
}

/// The top (world z, m) of the highest of `furniture` whose footprint
/// holds `xy` (world x, y, m); None when none does.
pub fn furniture_top_under(furniture: &[Furniture], xy: [f64; 2]) -> Option<f64> {
    furniture
        .iter()
        .filter(|t| t.contains(&Point3::new(xy[0], xy[1], t.top_z() - 1e-3), 0.0))
        .map(Furniture::top_z)
        .reduce(f64::max)
}
