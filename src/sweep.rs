//! `graspbed render`: an overview image and a simple camera sweep.
//!
//! The sweep moves the real simulated arm along an observation path
//! ([`crate::planning::observe`]) aimed at the object's position *given in
//! the scene* (no laser), with the joint motors, and renders the wrist
//! camera at each capture time. `graspbed observe` is the same with the
//! laser localising the object first.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::body::SimRobot;
use crate::math::camera::Intrinsics;
use crate::math::{Point3, Vec3};
use crate::render::{BodyPoses, RenderError, ViewCamera};
use crate::robot::ik::IkStatus;
use crate::robot::interface::{JointTrajectoryClient, Localization, Robot};
use crate::scene::Scene;

/// Options of a render sweep.
#[derive(Clone, Debug)]
pub struct SweepOptions {
    /// The camera path (frames, standoff, arc, elevations), as for an
    /// observation; aimed at the target's position given in the scene.
    pub observation: crate::planning::observe::ObservationConfig,
    /// Overview image size, pixels.
    pub overview_size: (u32, u32),
    /// Also write 16-bit depth PNGs (mm).
    pub depth: bool,
}

impl Default for SweepOptions {
    fn default() -> Self {
        Self {
            observation: crate::planning::observe::ObservationConfig {
                frames: 24,
                ..Default::default()
            },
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
    pub adapter: crate::render::AdapterSummary,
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
    let mut robot = SimRobot::settled(scene).map_err(|e| RenderError::Config(e.to_string()))?;
    let ov = overview_camera(scene, o.overview_size.0, o.overview_size.1);
    let poses = BodyPoses::from_sim(robot.sim());
    let cam = robot
        .camera_mut()
        .ok_or_else(|| RenderError::Config("no camera".into()))?;
    let frame = cam.renderer.render(&cam.world, &poses, &ov, None)?;
    let adapter = cam.renderer.gpu().summary.clone();
    let ov_path = out.join("overview.png");
    frame
        .image
        .rgb
        .save(&ov_path)
        .map_err(|e| io_err(&ov_path, e))?;

    let model = robot.model().clone();
    let target = scene
        .objects
        .first()
        .map(|ob| ob.world_from_object.translation.vector)
        .unwrap_or(Vec3::new(0.5, 0.0, 0.32));
    let plan = crate::planning::observe::plan_observation(
        &model,
        robot.current_pose(),
        &robot.current_joint_positions(),
        [target.x, target.y],
        target.z,
        &o.observation,
    )
    .map_err(|e| RenderError::Config(format!("camera sweep: {e}")))?;
    let captures = crate::perception::observe::capture(&mut robot, &plan, &o.observation)
        .map_err(|e| RenderError::Config(e.to_string()))?;
    let truths = robot
        .frame_truths(captures.iter().map(|c| c.seq))
        .map_err(|e| RenderError::Config(e.to_string()))?;
    let mut frames = Vec::new();
    for ((c, v), t) in captures.iter().zip(&plan.views).zip(&truths) {
        let k = c.index;
        let name = format!("frame_{k:03}.png");
        let p = out.join(&name);
        c.image.rgb.save(&p).map_err(|e| io_err(&p, e))?;
        let depth = if o.depth {
            let dn = format!("depth_{k:03}.png");
            let dp = out.join(&dn);
            t.frame
                .write_depth_png(c.image.intrinsics.width, c.image.intrinsics.height, &dp)
                .map_err(|e| io_err(&dp, e))?;
            Some(dn)
        } else {
            None
        };
        let cam = ViewCamera {
            intrinsics: c.image.intrinsics,
            world_from_cam: t.frame.world_from_cam,
            near_m: scene.render.near_m,
        };
        frames.push(pose_record(k, name, depth, c.time_s, &cam, v.status));
    }
    let report = SweepReport {
        adapter,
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
