//! The next observation station (paper 6.2: "plan next camera
//! viewpoint"), chosen by how much of the current model's surface it would
//! see from a new direction.
//!
//! Candidates are base poses on the circle of the first station about the
//! object, every `nbv_step_deg` of azimuth (backed off along their bearing
//! up to `nbv_backoff_m` where furniture of the known map is in the way).
//! Each candidate's camera poses are the nominal observation path from
//! there ([`crate::planning::observe::camera_path`], no IK). Its gain
//! ([`view_gain`]) counts the model's surface voxels that some camera of
//! the candidate sees face-on (within `facing` of the normal, inside the
//! frame) from a direction more than `novelty_deg` away from every camera
//! that has already looked at the voxel. This is a surface-coverage form
//! of the volumetric information gain of Isler, Sabzevari, Delmerico and
//! Scaramuzza (ICRA 2016): on a visual hull the voxels no camera has
//! looked at from near their normal are where the hull stands out of the
//! object (a box's far faces and the roof over its top).
//!
//! Voxels near the best grasps planned on that hull count more
//! ([`grasp_weights`]): where the pads would go is where an unexplained
//! part of the hull costs a grasp, so the next look goes there first
//! (the "near the best grasp candidates").
//!
//! Reads the robot's own model of the object, the known map and the
//! robot's pose: no truth.

use crate::math::{Intrinsics, Iso3, Point3, Pose2, Vec3};
use crate::model::VoxelModel;

/// One candidate station.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StationCandidate {
    /// Its azimuth about the object from the first station, degrees.
    pub azimuth_deg: f64,
    /// The base pose (facing the object as the first station does).
    pub base: Pose2,
}

/// The candidate stations about `centre_xy` (world x, y, m) turned from
/// `first` by every multiple of `step_deg` (0 excluded), each backed off
/// up to `backoff_m` where furniture is in the way
/// ([`crate::planning::observe::turned_station`]); those that find no
/// free place are left out.
pub fn candidates(
    first: Pose2,
    centre_xy: [f64; 2],
    step_deg: f64,
    backoff_m: f64,
    free: &dyn Fn(f64, f64) -> bool,
) -> Vec<StationCandidate> {
    let n = (360.0 / step_deg.max(1.0)).round().max(1.0) as usize;
    (1..n)
        .filter_map(|k| {
            let az = k as f64 * 360.0 / n as f64;
            let az = if az > 180.0 { az - 360.0 } else { az };
            crate::planning::observe::turned_station(first, centre_xy, az, backoff_m, free).map(
                |base| StationCandidate {
                    azimuth_deg: az,
                    base,
                },
            )
        })
        .collect()
}

/// The pad centres (world frame, m) of the first `n` of `ranked` (a
/// plan's feasible candidates, best first): each grasp's tcp plus and
/// minus half its width along its closing axis.
pub fn grasp_pads(ranked: &[crate::planning::grasp_plan::Candidate], n: usize) -> Vec<Point3> {
    ranked
        .iter()
        .take(n)
        .flat_map(|c| {
            let tcp = Point3::from(c.position_m);
            let a = Vec3::from(c.closing_axis) * (c.width_m / 2.0);
            [tcp - a, tcp + a]
        })
        .collect()
}

/// Each surface voxel's weight in [`view_gain`]: 1 + `weight` within
/// `radius_m` (m) of one of `pads` (world frame, m), else 1. A brute-force
/// scan: a few thousand voxels against at most a few dozen pads.
pub fn grasp_weights(model: &VoxelModel, pads: &[Point3], radius_m: f64, weight: f64) -> Vec<f64> {
    let r2 = radius_m * radius_m;
    model
        .surface
        .iter()
        .map(|v| {
            let near = pads.iter().any(|p| (p - v.position).norm_squared() <= r2);
            if near {
                1.0 + weight
            } else {
                1.0
            }
        })
        .collect()
}

/// The summed `weights` (one per surface voxel of `model`) of the voxels a
/// camera of `cams` (`world_from_cam`, intrinsics `k`) sees inside its
/// frame with the voxel's normal within `facing_deg` of the ray to it,
/// from a direction more than `novelty_deg` away from every centre in
/// `seen_from` (the cameras that already looked; world frame, m). With
/// unit weights, the count of those voxels. See the module doc.
pub fn view_gain(
    model: &VoxelModel,
    weights: &[f64],
    seen_from: &[Point3],
    cams: &[Iso3],
    k: &Intrinsics,
    facing_deg: f64,
    novelty_deg: f64,
) -> f64 {
    debug_assert_eq!(weights.len(), model.surface.len());
    let cos_facing = facing_deg.to_radians().cos();
    let cos_novel = novelty_deg.to_radians().cos();
    let views: Vec<(Iso3, Point3)> = cams
        .iter()
        .map(|w| (w.inverse(), Point3::from(w.translation.vector)))
        .collect();
    model
        .surface
        .iter()
        .zip(weights)
        .filter(|(v, _)| {
            views.iter().any(|(cam_from_world, c)| {
                let to: Vec3 = (c - v.position).normalize();
                if to.dot(&v.normal) < cos_facing {
                    return false;
                }
                let q = cam_from_world * v.position;
                if !k.project(&q).is_some_and(|uv| k.contains(uv)) {
                    return false;
                }
                seen_from
                    .iter()
                    .all(|s| (s - v.position).normalize().dot(&to) < cos_novel)
            })
        })
        .map(|(_, w)| w)
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::SurfaceVoxel;

    /// A model of two walls facing +x and -x at x = +-0.03 about (0.5, 0),
    /// 0.7 m high.
    fn walls() -> VoxelModel {
        let mut surface = Vec::new();
        for (i, sx) in [-1.0f64, 1.0].into_iter().enumerate() {
            for j in 0..10 {
                for kz in 0..10 {
                    surface.push(SurfaceVoxel {
                        index: [i as i32, j, kz],
                        position: Point3::new(
                            0.5 + 0.03 * sx,
                            -0.015 + 0.003 * j as f64,
                            0.7 + 0.003 * kz as f64,
                        ),
                        normal: Vec3::new(sx, 0.0, 0.0),
                    });
                }
            }
        }
        VoxelModel::new(
            0.003,
            Point3::origin(),
            surface,
            Vec::new(),
            Default::default(),
            Some(0.7),
        )
    }

    #[test]
    fn a_view_from_the_unseen_side_gains_its_faces_and_a_repeat_gains_nothing() {
        let k = Intrinsics::default();
        let target = Point3::new(0.5, 0.0, 0.71);
        let front = crate::math::look_at(Point3::new(0.25, 0.0, 0.8), target, Vec3::z());
        let back = crate::math::look_at(Point3::new(0.75, 0.0, 0.8), target, Vec3::z());
        let m = walls();
        let ones = vec![1.0; m.surface.len()];
        let seen = [Point3::from(front.translation.vector)];
        // From the front: the -x wall (100 voxels) is new before any look,
        // and nothing is new after the same look.
        assert_eq!(view_gain(&m, &ones, &[], &[front], &k, 75.0, 30.0), 100.0);
        assert_eq!(view_gain(&m, &ones, &seen, &[front], &k, 75.0, 30.0), 0.0);
        // From behind: the +x wall, never looked at from its side.
        assert_eq!(view_gain(&m, &ones, &seen, &[back], &k, 75.0, 30.0), 100.0);
    }

    #[test]
    fn voxels_near_a_grasps_pads_weigh_more_and_tip_the_choice() {
        let k = Intrinsics::default();
        let target = Point3::new(0.5, 0.0, 0.71);
        let front = crate::math::look_at(Point3::new(0.25, 0.0, 0.8), target, Vec3::z());
        let back = crate::math::look_at(Point3::new(0.75, 0.0, 0.8), target, Vec3::z());
        let m = walls();
        // A pad on the +x wall's lower corner: within 10 mm of it, 4 x 4
        // of that wall's 3 mm voxels (x = 0.53, y from -0.015, z from 0.7).
        let pad = Point3::new(0.53, -0.0105, 0.7045);
        let w = grasp_weights(&m, &[pad], 0.0064, 2.0);
        let heavy: Vec<usize> = (0..w.len()).filter(|&i| w[i] > 1.0).collect();
        assert_eq!(heavy.len(), 16);
        assert!(heavy
            .iter()
            .all(|&i| m.surface[i].normal.x > 0.0 && w[i] == 3.0));
        // Unseen, both walls gain their voxels; the +x wall's pad voxels
        // count three times, so the back view now gains more.
        let g_front = view_gain(&m, &w, &[], &[front], &k, 75.0, 30.0);
        let g_back = view_gain(&m, &w, &[], &[back], &k, 75.0, 30.0);
        assert_eq!((g_front, g_back), (100.0, 132.0));
    }

    #[test]
    fn a_grasps_pads_lie_half_its_width_either_side_of_its_tcp() {
        use crate::planning::grasp_plan::Candidate;
        let c = Candidate {
            p1: 0,
            rotation_deg: 0.0,
            grasp: crate::planning::Grasp {
                world_from_tcp: Iso3::identity(),
                width_m: 0.04,
            },
            position_m: [0.5, 0.1, 0.8],
            approach: [0.0, 0.0, -1.0],
            closing_axis: [0.0, 1.0, 0.0],
            width_m: 0.04,
            s_pads: [10, 10],
            s: 20,
            m: 0.0,
            f1: 1.0,
            f2: 1.0,
            f3: None,
            f4: 0.0,
            load_factor: 1.0,
            f5: 0.0,
            f6: 0.0,
            f: None,
            f_lower: 2.0,
            base: None,
            flipped: false,
            arm_aligned: true,
            levelled: false,
            squeeze_deg: 0.0,
            rejected: None,
        };
        let far = Candidate {
            position_m: [0.0, 0.0, 0.0],
            ..c.clone()
        };
        let pads = grasp_pads(&[c, far], 1);
        assert_eq!(pads.len(), 2);
        assert!((pads[0] - Point3::new(0.5, 0.08, 0.8)).norm() < 1e-12);
        assert!((pads[1] - Point3::new(0.5, 0.12, 0.8)).norm() < 1e-12);
    }

    #[test]
    fn candidates_circle_the_object_and_back_off_from_furniture() {
        let first = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        // A table over x in [0.3, 0.8], |y| < 0.4, as the base sees it.
        let free = |x: f64, y: f64| !((0.3..0.8).contains(&x) && y.abs() < 0.4);
        let c = candidates(first, [0.5, 0.0], 90.0, 0.2, &free);
        let az: Vec<f64> = c.iter().map(|c| c.azimuth_deg).collect();
        assert_eq!(az, vec![90.0, 180.0, -90.0]);
        // +90 deg stands at y = -0.5 (0.5 from the centre: free); the far
        // side at x = 1.0; each faces the object.
        assert!((c[0].base.x - 0.5).abs() < 1e-9 && (c[0].base.y + 0.5).abs() < 1e-9);
        assert!((c[1].base.x - 1.0).abs() < 1e-9 && c[1].base.y.abs() < 1e-9);
        assert!((crate::math::wrap_angle(c[1].base.yaw - std::f64::consts::PI)).abs() < 1e-9);
        // Without room to back off, the far side finds no place.
        let tight = |x: f64, y: f64| !((0.3..1.25).contains(&x) && y.abs() < 0.4);
        let c = candidates(first, [0.5, 0.0], 90.0, 0.2, &tight);
        assert_eq!(c.len(), 2);
    }
}
