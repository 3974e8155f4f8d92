//! The simulated laser range finder (Hokuyo URG-04LX-like): beams cast in
//! the scan plane of the robot's `laser` link, in the rapier world, against
//! the floor, furniture and objects (never the robot itself), with seeded
//! Gaussian range noise.
//!
//! Mounting (documented choice): the bundled robot carries the laser level
//! on the front of its top plate at 0.32 m, 20 mm above the paper scenes'
//! 0.30 m table top, so its scan plane cuts the objects standing on the
//! table (at their lowest 15 mm, above the table) and passes over the table
//! itself. A robot with a tilted laser link scans a tilted plane.

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rapier3d::geometry::{Group, InteractionGroups, InteractionTestMode, Ray};
use rapier3d::pipeline::QueryFilter;

use super::{SimWorld, GROUP_ENV, GROUP_OBJECT};
use crate::math::{Iso3, Point3, Vec3};
pub use crate::robot::interface::LaserScan;

/// Scanner parameters (defaults: Hokuyo URG-04LX).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LaserSpec {
    /// Field of view, degrees, centred on the link's +x. Default 240.
    pub fov_deg: f64,
    /// Beams across the field of view. Default 683.
    pub beams: usize,
    /// Shortest valid range, m. Default 0.02.
    pub min_range_m: f64,
    /// Longest valid range, m. Default 4.0.
    pub max_range_m: f64,
    /// Range noise, 1 sigma, m. Default 0.01.
    pub noise_m: f64,
}

impl Default for LaserSpec {
    fn default() -> Self {
        Self {
            fov_deg: 240.0,
            beams: 683,
            min_range_m: 0.02,
            max_range_m: 4.0,
            noise_m: 0.01,
        }
    }
}

impl SimWorld {
    /// True `world_from_laser` (the base's true pose times the mounting).
    /// Sensor simulation and evaluation only.
    pub fn truth_world_from_laser(&self) -> Iso3 {
        self.truth_base().to_iso3() * self.model().base_from_laser
    }

    /// Takes one scan from the laser's true pose now. `seed` and `index`
    /// fix the noise (the same scan for the same pair).
    pub fn laser_scan(&self, spec: &LaserSpec, seed: u64, index: u64) -> LaserScan {
        let world_from_laser = self.truth_world_from_laser();
        let n = spec.beams.max(1);
        let fov = spec.fov_deg.to_radians();
        let step = if n > 1 { fov / (n - 1) as f64 } else { 0.0 };
        let a0 = -fov / 2.0;
        let groups = InteractionGroups::new(
            Group::ALL,
            GROUP_ENV | GROUP_OBJECT,
            InteractionTestMode::And,
        );
        let filter = QueryFilter::default().groups(groups);
        let qp = self.world.query_pipeline_with_filter(filter);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
            seed ^ index.wrapping_mul(0xA24B_AED4_963E_E407),
        );
        let noise = Normal::new(0.0, spec.noise_m.max(0.0)).ok();
        let origin = Point3::from(world_from_laser.translation.vector);
        let ranges_m = (0..n)
            .map(|i| {
                let a = a0 + i as f64 * step;
                let d: Vec3 = world_from_laser.rotation * Vec3::new(a.cos(), a.sin(), 0.0);
                let ray = Ray::new(
                    rapier3d::math::Vector::new(origin.x as f32, origin.y as f32, origin.z as f32),
                    rapier3d::math::Vector::new(d.x as f32, d.y as f32, d.z as f32),
                );
                let hit = qp.cast_ray(&ray, spec.max_range_m as f32, true);
                let e = noise.map(|nd| nd.sample(&mut rng)).unwrap_or(0.0);
                match hit {
                    Some((_, toi)) => {
                        let r = toi as f64 + e;
                        if r >= spec.min_range_m && r <= spec.max_range_m {
                            r as f32
                        } else {
                            f32::INFINITY
                        }
                    }
                    None => f32::INFINITY,
                }
            })
            .collect();
        LaserScan {
            angle_min_rad: a0,
            angle_step_rad: step,
            ranges_m,
        }
    }
}
