//! The observation trajectory (paper 6.2, step iii): via points for the
//! wrist camera around the localised object at a standoff distance, looking
//! at it, over the sides the arm can reach from where the base stands;
//! interpolated smoothly into one camera pose per frame (default 67 per
//! station, from three stations; the paper takes 134 frames from one) and
//! turned into a joint trajectory by IK with continuity.
//! Planned from the robot's own model, odometry and the LRF estimate; never
//! from simulator truth.

use crate::math::{Iso3, Point3, Pose2, Vec3};
use crate::robot::ik::{solve, IkOptions, IkStatus};
use crate::robot::RobotModel;

/// Shape of the observation path.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObservationConfig {
    /// Frames captured along the path, per station. Default 67: three
    /// stations of 67 frames. The paper's single sweep of 134 frames is
    /// `frames = 134, stations = 1`; from one station, 67 frames
    /// reconstruct more of the surface than 134 do (measured: +2 to +10
    /// points of completeness on five of the six objects).
    pub frames: usize,
    /// Camera distance from the object centre, m. Default 0.22.
    pub standoff_m: f64,
    /// Azimuth span of the path around the object, degrees, centred on the
    /// side facing the robot. Default 30: a yaw-first 5-DOF arm points its
    /// camera along the vertical plane through its yaw axis, so it can
    /// look at the object only from near that plane (the camera's offset
    /// from the tool axis and the wrist roll give some sideways freedom).
    pub arc_deg: f64,
    /// Elevation of the camera at the start, degrees. Default 25.
    pub elevation_low_deg: f64,
    /// Elevation at the end (the path rises over the object), degrees.
    /// Default 80.
    pub elevation_high_deg: f64,
    /// Height of the look-at point above the localised centre, m
    /// (objects stand on the scan plane's table). Default 0.03.
    pub aim_height_m: f64,
    /// Time between frames, s. Default 0.1.
    pub frame_interval_s: f64,
    /// IK is solved for every this-many-th view; the joints of the views
    /// between are interpolated (the camera poses they give are recorded).
    /// Default 1 (every view). IK with roll search for each of 134 views
    /// takes 5-6 s; 4 cuts the observation from 9-11 s to 4-5 s and all
    /// six objects still reconstruct, but the cup's dense normals are then
    /// 67 deg off (median) and the stapler's points 5.3 mm from the
    /// surface (2.8 with 1), so it is not the default yet.
    pub plan_stride: usize,
    /// Stations the base observes from: the first is where it stands; the
    /// others are that pose turned about the localised object centre by
    /// +1, -1, +2, -2, ... times `station_step_deg` (the base drives there
    /// on the known map, arm stowed, and runs the same path again). Each
    /// station's sequence is reconstructed on its own, in the world frame
    /// its odometry gives, and the dense stage votes them together.
    /// Default 3. Measured on the six paper objects (67 frames per
    /// station, 24 deg apart): completeness of the seen surface 40-89 %
    /// against 23-74 % from the first station alone, for about three times
    /// the observation time. A station whose reconstruction disagrees with
    /// the arm's own camera path is left out of the merge.
    pub stations: usize,
    /// Azimuth between neighbouring stations about the object, degrees.
    /// Default 24: beyond that, a turned station of the bundled robot
    /// (a 0.4 m square base, 0.45 m from the object) stands in the table,
    /// backs off and sees the far faces only at grazing angles.
    pub station_step_deg: f64,
    /// How much farther from the object than the first station a station
    /// may stand when its turned pose is blocked by furniture, m. Default
    /// 0.12.
    pub station_backoff_m: f64,
    /// How the further stations are chosen: `fixed` (0, +-`station_step_deg`,
    /// ...), `next_best_view` (each chosen by
    /// [`crate::planning::next_view`] among stations all round the object;
    /// `stations` is then the budget) or `auto` (next-best view when the
    /// first station's tracks failed, as on a texture-less object, else
    /// fixed). Default `auto`: measured on the generated box_07, next-best
    /// view tightens the texture-less variant's hull (mean error 8.0 to
    /// 2.9 mm) but the textured variant's far stations do not
    /// reconstruct from their tracks (completeness 42.7 %, against 78.8 %
    /// from the fixed stations, all three merged).
    pub station_choice: StationChoice,
    /// Azimuth between the next-best-view candidates, degrees. Default 30.
    pub nbv_step_deg: f64,
    /// How far a next-best-view candidate may back off from the object
    /// where furniture is in the way, m. Default 0.4 (the bundled base
    /// beside the bundled table stands 0.7 m from the object and still
    /// reaches every view).
    pub nbv_backoff_m: f64,
    /// Stop when the best candidate would see fewer than this fraction of
    /// the model's surface voxels from a new direction. Default 0.05.
    pub nbv_min_gain: f64,
    /// Cell size of the visual hull that chooses the next station, m.
    /// Default 0.006, with `nbv_carve_every` 4. Measured on the
    /// unknown-objects suite's 64 texture-less trials and the 10 textured
    /// ones of the objects that chose by next-best view on a seed (55
    /// trials chose by it): 46 lifted, as with the planner's 3 mm hull
    /// from every 2nd frame (7 gained, 7 lost); the texture-less bottle's
    /// 3-station episode 1.7 s shorter.
    pub nbv_voxel_m: f64,
    /// The choosing hull carves every this-many-th frame. Default 4 (17
    /// of a station's 67 frames).
    pub nbv_carve_every: usize,
    /// Surface voxels of the choosing hull within `nbv_grasp_radius_m` of
    /// the pads of its `nbv_grasp_candidates` best grasps (planned on that
    /// hull with the default planner settings) count 1 + this in a
    /// candidate's gain ([`crate::planning::next_view::grasp_weights`]).
    /// Default 0: every voxel counts once. Measured with the foam's S in
    /// the planner on 30 texture-less trials of the unknown-objects
    /// suite: weight 1 (with the coarse hull) lifted 11 where weight 0
    /// lifted 16.
    pub nbv_grasp_weight: f64,
    /// See `nbv_grasp_weight`, m. Default 0.03: about a pad's half
    /// diagonal (26 x 36 mm pads) plus a voxel.
    pub nbv_grasp_radius_m: f64,
    /// See `nbv_grasp_weight`. Default 8.
    pub nbv_grasp_candidates: usize,
    /// A time budget for the next-best-view stations, in seconds of the
    /// robot's clock (simulated time, so a run stays deterministic):
    /// no further station is chosen once driving to and observing from
    /// the stations after the first has taken this long. Default none:
    /// only `stations` and `nbv_min_gain` stop it.
    pub nbv_time_budget_s: Option<f64>,
}

impl Default for ObservationConfig {
    fn default() -> Self {
        Self {
            frames: 67,
            standoff_m: 0.22,
            arc_deg: 30.0,
            elevation_low_deg: 25.0,
            elevation_high_deg: 80.0,
            aim_height_m: 0.03,
            frame_interval_s: 0.1,
            plan_stride: 1,
            stations: 3,
            station_step_deg: 24.0,
            station_backoff_m: STATION_BACKOFF_M,
            station_choice: StationChoice::Auto,
            nbv_step_deg: 30.0,
            nbv_backoff_m: 0.4,
            nbv_min_gain: 0.05,
            nbv_voxel_m: 0.006,
            nbv_carve_every: 4,
            nbv_grasp_weight: 0.0,
            nbv_grasp_radius_m: 0.03,
            nbv_grasp_candidates: 8,
            nbv_time_budget_s: None,
        }
    }
}

/// How the further observation stations are chosen
/// ([`ObservationConfig::station_choice`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StationChoice {
    /// Fixed turns of `station_step_deg` about the object.
    Fixed,
    /// Next-best view, always.
    NextBestView,
    /// Next-best view when the first station's tracks failed.
    Auto,
}

/// The default of [`ObservationConfig::station_backoff_m`], m.
pub const STATION_BACKOFF_M: f64 = 0.12;

impl ObservationConfig {
    /// How far station `k` (0 = the first) stands round the object from
    /// the first, degrees: 0, +1, -1, +2, -2, ... times `station_step_deg`.
    pub fn station_azimuth_deg(&self, k: usize) -> f64 {
        let m = k.div_ceil(2) as f64 * if k % 2 == 1 { 1.0 } else { -1.0 };
        m * self.station_step_deg
    }

    /// The base poses of the stations (see [`ObservationConfig::stations`]):
    /// `base` turned about `centre_xy` (world x, y, m) by 0, +1, -1, +2, ...
    /// times `station_step_deg`, so that each sees the object as the first
    /// does, from another side. A turned pose where `free(x, y)` is false
    /// (the base would stand in furniture) backs away from the centre along
    /// its bearing, 5 mm at a time, up to `station_backoff_m`; None where
    /// that finds no free place. The first station is `base` itself.
    pub fn station_poses(
        &self,
        base: Pose2,
        centre_xy: [f64; 2],
        free: &dyn Fn(f64, f64) -> bool,
    ) -> Vec<Option<Pose2>> {
        (0..self.stations.max(1))
            .map(|k| {
                if k == 0 {
                    return Some(base);
                }
                turned_station(
                    base,
                    centre_xy,
                    self.station_azimuth_deg(k),
                    self.station_backoff_m,
                    free,
                )
            })
            .collect()
    }
}

/// `base` turned about `centre_xy` (world x, y, m) by `azimuth_deg`,
/// facing the centre as `base` does; where `free(x, y)` is false it backs
/// away from the centre along its bearing, 5 mm at a time, up to
/// `backoff_m`. None where that finds no free place.
pub fn turned_station(
    base: Pose2,
    centre_xy: [f64; 2],
    azimuth_deg: f64,
    backoff_m: f64,
    free: &dyn Fn(f64, f64) -> bool,
) -> Option<Pose2> {
    let (dx, dy) = (base.x - centre_xy[0], base.y - centre_xy[1]);
    let d0 = dx.hypot(dy).max(1e-9);
    let a = azimuth_deg.to_radians();
    let (s, c) = a.sin_cos();
    let (ux, uy) = ((c * dx - s * dy) / d0, (s * dx + c * dy) / d0);
    (0..=(backoff_m.max(0.0) / 0.005).round() as usize)
        .map(|i| d0 + 0.005 * i as f64)
        .map(|d| Pose2 {
            x: centre_xy[0] + ux * d,
            y: centre_xy[1] + uy * d,
            yaw: crate::math::wrap_angle(base.yaw + a),
        })
        .find(|p| free(p.x, p.y))
}

/// One planned frame.
#[derive(Clone, Debug)]
pub struct PlannedView {
    /// Desired `world_from_cam` (for a view between IK keyframes, the one
    /// its interpolated joints give).
    pub world_from_cam: Iso3,
    /// Joint positions that realise it (IK), rad.
    pub q: Vec<f64>,
    /// IK status (position reached; orientation exact or nearest).
    pub status: IkStatus,
    /// Camera position error of the IK solution, m.
    pub position_error_m: f64,
}

/// The planned observation.
#[derive(Clone, Debug)]
pub struct ObservationPlan {
    /// The point looked at, world frame.
    pub target: Point3,
    /// One view per frame, in order.
    pub views: Vec<PlannedView>,
}

/// Why no observation could be planned.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum ObserveError {
    /// Too few frames reachable.
    #[error("only {reachable} of {wanted} camera poses are reachable from where the base stands")]
    Unreachable {
        /// Frames wanted.
        wanted: usize,
        /// Frames reachable.
        reachable: usize,
    },
}

/// Camera poses along the path: azimuth sweeps the arc while the elevation
/// rises from low to high, at constant speed; the camera looks at
/// `target` with world up at the top of the image.
pub fn camera_path(target: Point3, base: Pose2, cfg: &ObservationConfig) -> Vec<Iso3> {
    let az0 = (base.y - target.y).atan2(base.x - target.x);
    let n = cfg.frames.max(2);
    (0..n)
        .map(|k| {
            let s = k as f64 / (n - 1) as f64;
            // Constant speed along the path (the arm has already moved to
            // the first view and settled), so that the first frames, which
            // the factorisation uses, already see the object turn.
            let u = s;
            let az = az0 + (u - 0.5) * cfg.arc_deg.to_radians();
            let el = cfg.elevation_low_deg + (cfg.elevation_high_deg - cfg.elevation_low_deg) * u;
            let el = el.to_radians();
            let eye = target
                + Vec3::new(az.cos() * el.cos(), az.sin() * el.cos(), el.sin()) * cfg.standoff_m;
            crate::math::look_at(eye, target, Vec3::z())
        })
        .collect()
}

/// Plans the observation of an object localised at `centre_xy` (scan
/// plane height `scan_z`): camera path, then IK per frame seeded by the
/// previous one (rolls about the view axis are searched where the arm
/// cannot take the upright one). Frames whose camera position cannot be
/// reached are dropped; fewer than half reachable is an error.
pub fn plan_observation(
    model: &RobotModel,
    base: Pose2,
    q_now: &[f64],
    centre_xy: [f64; 2],
    scan_z: f64,
    cfg: &ObservationConfig,
) -> Result<ObservationPlan, ObserveError> {
    let target = Point3::new(centre_xy[0], centre_xy[1], scan_z + cfg.aim_height_m);
    let path = camera_path(target, base, cfg);
    let base_from_world = base.to_iso3().inverse();
    let ik = IkOptions {
        random_seeds: 4,
        max_seeds: 16,
        ..IkOptions::default()
    };
    let q0 = model.home();
    let tcp_from_cam = model
        .fk_link(&q0, &model.names.camera_link)
        .map(|b| model.fk(&q0).inverse() * b)
        .unwrap_or_else(Iso3::identity);
    let cam_from_tcp = tcp_from_cam.inverse();
    let mut seed = q_now.to_vec();
    let mut views = Vec::new();
    let mut last_roll = 0.0f64;
    let stride = cfg.plan_stride.max(1);
    let last = path.len().saturating_sub(1);
    let mut keys: Vec<usize> = Vec::new();
    for (i, world_from_cam) in path.iter().copied().enumerate() {
        if i % stride != 0 && i != last {
            continue;
        }
        // Try rolls about the view axis nearest the last one first. After
        // the first view, IK starts from the last view's joints alone (the
        // views are ~1.5 mm apart, and continuity is the point); only if
        // no roll is reachable so are all seeds tried.
        let mut best: Option<(f64, crate::robot::IkResult, Iso3, f64)> = None;
        let continuing = IkOptions { max_seeds: 1, ..ik };
        let tries: &[IkOptions] = if views.is_empty() {
            &[ik]
        } else {
            &[continuing, ik]
        };
        for ik in tries {
            if best.is_some() {
                break;
            }
            for k in 0..24 {
                let off = [
                    0.0, 1.0, -1.0, 2.0, -2.0, 3.0, -3.0, 4.0, -4.0, 5.0, -5.0, 6.0, -6.0, 7.0,
                    -7.0, 8.0, -8.0, 9.0, -9.0, 10.0, -10.0, 11.0, -11.0, 12.0,
                ][k];
                let roll = last_roll + off * 15f64.to_radians();
                let cam = world_from_cam
                    * Iso3::from_parts(
                        nalgebra::Translation3::identity(),
                        nalgebra::UnitQuaternion::from_axis_angle(&Vec3::z_axis(), roll),
                    );
                let want = base_from_world * cam * cam_from_tcp;
                let r = solve(model, &want, &seed, ik);
                if r.status == IkStatus::Unreachable {
                    continue;
                }
                let jump = crate::planning::motion::max_joint_change(&r.q, &seed);
                // Orientation error (the view direction matters, the roll does
                // not) plus a preference for small joint motion.
                let achieved_cam = base.to_iso3() * r.achieved * tcp_from_cam;
                let view_err =
                    (achieved_cam.rotation * Vec3::z()).angle(&(cam.rotation * Vec3::z()));
                // Rolls away from the last one turn the image about its centre
                // between frames (tracking loses everything): they must buy a
                // clearly better view.
                let score = view_err + 0.05 * jump + 0.5 * (roll - last_roll).abs();
                let good_enough = view_err < 0.035 && jump < 0.2;
                if best.as_ref().is_none_or(|b| score < b.0) {
                    best = Some((score, r, cam, roll));
                }
                if good_enough {
                    break;
                }
            }
        }
        let Some((_, r, cam, roll)) = best else {
            continue;
        };
        last_roll = roll;
        seed = r.q.clone();
        keys.push(i);
        views.push(PlannedView {
            world_from_cam: cam,
            q: r.q,
            status: r.status,
            position_error_m: r.position_error_m,
        });
    }
    // The views between keyframes: joints interpolated, camera from FK.
    let mut all = Vec::with_capacity(path.len());
    for (k, v) in views.iter().enumerate() {
        all.push(v.clone());
        let (Some(&i0), Some(&i1), Some(next)) = (keys.get(k), keys.get(k + 1), views.get(k + 1))
        else {
            continue;
        };
        for (i, want) in path.iter().enumerate().take(i1).skip(i0 + 1) {
            let q =
                crate::planning::motion::lerp(&v.q, &next.q, (i - i0) as f64 / (i1 - i0) as f64);
            let cam = model
                .fk_link(&q, &model.names.camera_link)
                .map(|b| base.to_iso3() * b)
                .unwrap_or(*want);
            all.push(PlannedView {
                world_from_cam: cam,
                position_error_m: (cam.translation.vector - want.translation.vector).norm(),
                q,
                status: v.status,
            });
        }
    }
    let views = all;
    if views.len() * 2 < cfg.frames.max(2) {
        return Err(ObserveError::Unreachable {
            wanted: cfg.frames,
            reachable: views.len(),
        });
    }
    Ok(ObservationPlan { target, views })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_path_circles_the_target_at_the_standoff_looking_at_it() {
        let t = Point3::new(0.45, 0.0, 0.33);
        let cfg = ObservationConfig {
            frames: 134,
            ..Default::default()
        };
        let path = camera_path(
            t,
            Pose2 {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            },
            &cfg,
        );
        assert_eq!(path.len(), 134);
        for w in &path {
            let eye = Point3::from(w.translation.vector);
            assert!(((eye - t).norm() - 0.22).abs() < 1e-9);
            let view = w.rotation * Vec3::z();
            assert!(view.angle(&(t - eye)) < 1e-6);
        }
        for p in path.windows(2) {
            let step = (p[1].translation.vector - p[0].translation.vector).norm();
            assert!(step < 0.006, "{step} m between frames");
        }
        // The path starts low on the robot's side of the object and rises.
        let (a, b) = (path[0].translation.vector, path[133].translation.vector);
        assert!(a.x < t.x && b.z > a.z + 0.1);
    }

    #[test]
    fn stations_turn_the_base_pose_about_the_object_centre() {
        let cfg = ObservationConfig {
            stations: 3,
            station_step_deg: 30.0,
            ..Default::default()
        };
        let base = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        let c = [0.45, 0.0];
        let s: Vec<Pose2> = cfg
            .station_poses(base, c, &|_, _| true)
            .into_iter()
            .map(Option::unwrap)
            .collect();
        assert_eq!(s.len(), 3);
        assert_eq!(s[0], base);
        for (p, deg) in s.iter().zip([0.0f64, 30.0, -30.0]) {
            // Same distance, facing the centre as the first does, turned.
            assert!(((p.x - c[0]).hypot(p.y - c[1]) - 0.45).abs() < 1e-12);
            assert!((p.yaw - deg.to_radians()).abs() < 1e-12);
            let bearing = (c[1] - p.y).atan2(c[0] - p.x);
            assert!(crate::math::wrap_angle(bearing - p.yaw).abs() < 1e-12);
        }
        assert!(s[1].y < 0.0 && s[2].y > 0.0);
        // Furniture in front (x > 0 blocked): the turned stations back off
        // along their bearing to the first free place, or give up.
        let b = cfg.station_poses(base, c, &|x, _| x <= 0.0);
        let p = b[1].unwrap();
        assert!(p.x <= 0.0 && p.x > -0.006, "{p:?}");
        let bearing = (c[1] - p.y).atan2(c[0] - p.x);
        assert!(crate::math::wrap_angle(bearing - p.yaw).abs() < 1e-12);
        assert!(cfg.station_poses(base, c, &|x, _| x <= -0.2)[1].is_none());
    }

    #[test]
    fn a_plan_stride_interpolates_the_joints_between_ik_keyframes() {
        let model = crate::robot::RobotModel::load(
            &crate::robot::default_urdf_path(),
            &crate::robot::RobotNames::default(),
        )
        .unwrap();
        let base = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        let q0 = model.home();
        let cfg = ObservationConfig {
            frames: 21,
            plan_stride: 4,
            ..Default::default()
        };
        let p = plan_observation(&model, base, &q0, [0.45, 0.0], 0.3, &cfg).unwrap();
        assert_eq!(p.views.len(), 21);
        for i in [1usize, 2, 3] {
            let t = i as f64 / 4.0;
            for j in 0..q0.len() {
                let want = p.views[0].q[j] * (1.0 - t) + p.views[4].q[j] * t;
                assert!((p.views[i].q[j] - want).abs() < 1e-12);
            }
            // The recorded camera is where those joints put it.
            let cam = model
                .fk_link(&p.views[i].q, &model.names.camera_link)
                .unwrap();
            assert!(
                (cam.translation.vector - p.views[i].world_from_cam.translation.vector).norm()
                    < 1e-12
            );
        }
        // Stride 1 solves every view: the keyframes agree with it.
        let one = plan_observation(
            &model,
            base,
            &q0,
            [0.45, 0.0],
            0.3,
            &ObservationConfig {
                frames: 21,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(one.views[0].q, p.views[0].q);
    }
}
