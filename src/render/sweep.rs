//! `graspbed render`: an overview image and a simple camera sweep.
//!
//! The sweep moves the real simulated arm (IK to camera poses on an arc
//! around the object's *given* position, joint motors, no teleport) and
//! renders the wrist camera at each stop. It is a renderer demonstration;
//! the observation trajectory proper belongs to perception.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::{BodyPoses, RenderError, Renderer, ViewCamera};
use crate::math::camera::Intrinsics;
use crate::math::{Iso3, Point3, Vec3};
use crate::robot::ik::{solve, IkOptions, IkStatus};
use crate::scene::Scene;
use crate::sim::SimWorld;

/// Options of a render sweep.
#[derive(Clone, Debug)]
pub struct SweepOptions {
    /// Number of wrist frames.
    pub frames: usize,
    /// Camera distance from the object, m.
    pub radius_m: f64,
    /// Camera elevation above the object, degrees.
    pub elevation_deg: f64,
    /// Total azimuth range of the arc, degrees (centred on the robot side).
    pub arc_deg: f64,
    /// Overview image size, pixels.
    pub overview_size: (u32, u32),
    /// Also write 16-bit depth PNGs (mm).
    pub depth: bool,
}

impl Default for SweepOptions {
    fn default() -> Self {
        Self {
            frames: 24,
            radius_m: 0.25,
            elevation_deg: 50.0,
            arc_deg: 80.0,
            overview_size: (1280, 960),
            depth: true,
        }
    }
}

/// One frame's record in `frames.json`.
#[derive(Clone, Debug, Serialize)]
pub struct FrameRecord {
    /// Frame index.
    pub index: usize,
    /// Image file name.
    pub image: String,
    /// Depth image file name (16-bit PNG, mm, 0 = none), if written.
    pub depth: Option<String>,
    /// Simulated time of capture, s.
    pub time_s: f64,
    /// Intrinsics (pixels; pixel-centre convention of `math::camera`).
    pub intrinsics: Intrinsics,
    /// True `world_from_cam` as a row-major 4 x 4 matrix (evaluation only).
    pub world_from_cam: [[f64; 4]; 4],
    /// Same pose: translation, m.
    pub translation_m: [f64; 3],
    /// Same pose: unit quaternion [x, y, z, w].
    pub quaternion_xyzw: [f64; 4],
    /// IK status of the commanded camera pose.
    pub ik_status: IkStatus,
}

/// What a sweep wrote.
#[derive(Clone, Debug, Serialize)]
pub struct SweepReport {
    /// The adapter used.
    pub adapter: super::AdapterSummary,
    /// Overview image file.
    pub overview: String,
    /// Wrist frames.
    pub frames: Vec<FrameRecord>,
}

/// A camera that shows the robot and the target object from the side and
/// above (for reports).
pub fn overview_camera(scene: &Scene, width: u32, height: u32) -> ViewCamera {
    let b = scene.robot.base_start;
    let target = scene
        .objects
        .first()
        .map(|o| Point3::from(o.world_from_object.translation.vector))
        .unwrap_or(Point3::new(b.x + 0.5, b.y, 0.3));
    let mid = Point3::new((b.x + target.x) / 2.0, (b.y + target.y) / 2.0, 0.35);
    let along = Vec3::new(target.x - b.x, target.y - b.y, 0.0);
    let along = if along.norm() > 1e-6 {
        along.normalize()
    } else {
        Vec3::x()
    };
    let side = Vec3::z().cross(&along);
    let eye = mid - side * 1.5 - along * 0.45 + Vec3::new(0.0, 0.0, 0.95);
    ViewCamera::look_at(
        eye,
        mid,
        Vec3::z(),
        Intrinsics::from_hfov(width, height, 50f64.to_radians()),
        0.02,
    )
}

/// A frame record for `frames.json` from a view camera (true pose).
pub fn pose_record(
    index: usize,
    image: String,
    depth: Option<String>,
    time_s: f64,
    cam: &ViewCamera,
    ik_status: IkStatus,
) -> FrameRecord {
    let m = cam.world_from_cam.to_homogeneous();
    let mut rows = [[0.0; 4]; 4];
    for (r, row) in rows.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
    }
    let t = cam.world_from_cam.translation.vector;
    let q = cam.world_from_cam.rotation.coords;
    FrameRecord {
        index,
        image,
        depth,
        time_s,
        intrinsics: cam.intrinsics,
        world_from_cam: rows,
        translation_m: [t.x, t.y, t.z],
        quaternion_xyzw: [q.x, q.y, q.z, q.w],
        ik_status,
    }
}

/// Camera poses on an arc around `centre`, looking at it, on the side of
/// the base at `base_xy`.
pub fn arc_poses(centre: Point3, base_xy: [f64; 2], o: &SweepOptions) -> Vec<Iso3> {
    let az0 = (base_xy[1] - centre.y).atan2(base_xy[0] - centre.x);
    let el = o.elevation_deg.to_radians();
    let n = o.frames.max(1);
    (0..n)
        .map(|k| {
            let s = if n == 1 {
                0.0
            } else {
                k as f64 / (n - 1) as f64 - 0.5
            };
            let az = az0 + s * o.arc_deg.to_radians();
            let eye =
                centre + Vec3::new(az.cos() * el.cos(), az.sin() * el.cos(), el.sin()) * o.radius_m;
            super::look_at(eye, centre, Vec3::z())
        })
        .collect()
}

fn io_err(p: &Path, e: impl std::fmt::Display) -> RenderError {
    RenderError::Asset {
        path: p.display().to_string(),
        reason: e.to_string(),
    }
}

/// Settles the scene, writes `overview.png`, sweeps the wrist camera and
/// writes `frame_NNN.png` (+ `depth_NNN.png`) and `frames.json` into `out`.
pub fn render_sweep(
    scene: &Scene,
    out: &Path,
    o: &SweepOptions,
) -> Result<SweepReport, RenderError> {
    std::fs::create_dir_all(out).map_err(|e| io_err(out, e))?;
    let mut sim = SimWorld::new(scene).map_err(|e| RenderError::Config(e.to_string()))?;
    crate::trial::settle(
        &mut sim,
        scene.physics.settle_s,
        &mut crate::planning::motion::NoObserver,
    )
    .map_err(|e| RenderError::Config(format!("settling the scene: {e}")))?;
    let mut r = Renderer::shared()?;
    let world = r.load_scene(scene)?;
    let ov = overview_camera(scene, o.overview_size.0, o.overview_size.1);
    let frame = r.render(&world, &BodyPoses::from_sim(&sim), &ov, None)?;
    let ov_path = out.join("overview.png");
    frame
        .image
        .rgb
        .save(&ov_path)
        .map_err(|e| io_err(&ov_path, e))?;

    let model = sim.model().clone();
    let q0 = sim.encoders();
    let tcp_from_cam = model
        .fk_link(&q0, &model.names.camera_link)
        .map(|base_from_cam| model.fk(&q0).inverse() * base_from_cam)
        .ok_or_else(|| {
            RenderError::Config(format!("no camera link '{}'", model.names.camera_link))
        })?;
    let centre = scene
        .objects
        .first()
        .map(|ob| Point3::from(ob.world_from_object.translation.vector))
        .unwrap_or(Point3::new(0.5, 0.0, 0.35));
    let odo = sim.odometry();
    let targets = arc_poses(centre, [odo.x, odo.y], o);
    let ik = IkOptions::default();
    let mut frames = Vec::new();
    let settle_steps = (2.0 / sim.dt()).ceil() as usize;
    for (k, world_from_cam) in targets.iter().enumerate() {
        let base_from_world = sim.odometry().to_iso3().inverse();
        let seed = sim.encoders();
        // A 5-DOF arm cannot take every roll about the view axis: try rolls
        // in 15 degree steps and keep the best reachable one.
        let mut best: Option<(crate::robot::IkResult, Iso3)> = None;
        for r in 0..24 {
            let roll = nalgebra::UnitQuaternion::from_axis_angle(
                &Vec3::z_axis(),
                r as f64 * 15f64.to_radians(),
            );
            let cam = world_from_cam * Iso3::from_parts(nalgebra::Translation3::identity(), roll);
            let want = base_from_world * cam * tcp_from_cam.inverse();
            let sol = solve(&model, &want, &seed, &ik);
            let key = |s: &crate::robot::IkResult| {
                let rank = match s.status {
                    IkStatus::Reached => 0.0,
                    IkStatus::Approximate => 1.0,
                    IkStatus::Unreachable => 2.0,
                };
                rank * 10.0 + s.orientation_error_rad + s.position_error_m * 10.0
            };
            if best.as_ref().is_none_or(|(b, _)| key(&sol) < key(b)) {
                best = Some((sol, cam));
            }
        }
        let Some((sol, _)) = best else {
            unreachable!("24 rolls were tried")
        };
        if sol.status != IkStatus::Unreachable {
            sim.set_arm_targets(&sol.q);
            for _ in 0..settle_steps {
                sim.step().map_err(|e| RenderError::Config(e.to_string()))?;
                let q = sim.encoders();
                let err = q
                    .iter()
                    .zip(&sol.q)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                if err < 2e-3 {
                    break;
                }
            }
        }
        let poses = BodyPoses::from_sim(&sim);
        let f = r.wrist_frame(&world, &poses, k as u64)?;
        let name = format!("frame_{k:03}.png");
        let p = out.join(&name);
        f.image.rgb.save(&p).map_err(|e| io_err(&p, e))?;
        let depth = if o.depth {
            let dn = format!("depth_{k:03}.png");
            let dp = out.join(&dn);
            f.truth
                .write_depth_png(f.image.intrinsics.width, f.image.intrinsics.height, &dp)
                .map_err(|e| io_err(&dp, e))?;
            Some(dn)
        } else {
            None
        };
        let cam = world.wrist_camera(&poses)?;
        frames.push(pose_record(k, name, depth, sim.time_s(), &cam, sol.status));
    }
    let report = SweepReport {
        adapter: r.gpu().summary.clone(),
        overview: "overview.png".into(),
        frames,
    };
    let jp: PathBuf = out.join("frames.json");
    let mut fjson = std::fs::File::create(&jp).map_err(|e| io_err(&jp, e))?;
    let text = serde_json::to_string_pretty(&report).map_err(|e| io_err(&jp, e))?;
    fjson
        .write_all(text.as_bytes())
        .map_err(|e| io_err(&jp, e))?;
    Ok(report)
}
