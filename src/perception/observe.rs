//! Observing the object: localise it with the laser near the task's
//! rough hint, plan the observation trajectory, drive the arm along it
//! through the [`Robot`] interface and capture a wrist-camera frame at each
//! view. What perception keeps per frame is the image, the encoder
//! readings and the odometry; the frame's truth (if the body has any)
//! stays with the body, keyed by the frame's sequence number.

use super::localise::{localise, LocaliseConfig, Localised};
use crate::map::Furniture;
use crate::math::{Iso3, Pose2};
use crate::planning::motion::{
    hold, lerp, paced_joint_move, Phase, PREGRASP_MIN_S, PREGRASP_SPEED_RAD_S,
};
use crate::planning::observe::{plan_observation, ObservationConfig, ObservationPlan};
use crate::robot::interface::{BodyError, CameraImage, Robot};

/// Why an observation stopped, by stage: localisation (`localise: ...`)
/// or the observation itself (`observe: ...`). The messages are those the
/// outcome line's `failure` carries.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ObservationError {
    /// The laser found no target near the hint (or gave no scan).
    #[error("localise: {0}")]
    Localise(String),
    /// No observation path could be planned.
    #[error("observe: {0}")]
    Plan(#[from] crate::planning::observe::ObserveError),
    /// The body failed while the arm moved.
    #[error("observe: {0}")]
    Body(#[from] BodyError),
    /// The camera gave no frame.
    #[error("observe: frame {frame}: {source}")]
    Frame {
        /// The frame's index in the path.
        frame: usize,
        /// Why.
        source: BodyError,
    },
    /// The path had no views, so no frame was taken.
    #[error("observe: no frames captured")]
    NoFrames,
}

/// Still time at the observation path's first view before the first
/// frame (the arm's oscillation dies down), s.
pub const FIRST_VIEW_HOLD_S: f64 = 0.4;

/// One captured frame.
#[derive(Clone, Debug)]
pub struct Capture {
    /// Frame index within its observation.
    pub index: usize,
    /// The frame's sequence number on the robot ([`crate::robot::interface::CameraFrame::seq`]).
    pub seq: u64,
    /// Simulated time of capture, s.
    pub time_s: f64,
    /// What the camera saw (perception's input).
    pub image: CameraImage,
    /// Joint encoder readings at capture, rad (perception's input).
    pub encoders: Vec<f64>,
    /// Base odometry at capture (perception's input).
    pub odometry: Pose2,
}

/// Where the observation aimed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AimSource {
    /// The laser cluster's centre.
    Laser,
    /// The scan plane missed the object (one lying below it: a plate, a
    /// ring); a steep wrist-camera view of the hinted spot found it on the
    /// support ([`crate::perception::search_view`]).
    Camera,
    /// Neither found it: the camera looks at the task's hint, on the
    /// support the map has there.
    Hint,
}

/// Everything observation produced.
pub struct Observation {
    /// The laser's answer.
    pub localised: Localised,
    /// Where the camera aimed, world x, y (m): the laser's centre, or the
    /// hint when the laser found nothing.
    pub target_xy: [f64; 2],
    /// Which of the two.
    pub aim: AimSource,
    /// The laser's pose when it scanned, as the robot estimates it
    /// (odometry x mounting), world frame.
    pub world_from_laser: Iso3,
    /// The planned trajectory.
    pub plan: ObservationPlan,
    /// Captured frames in order.
    pub captures: Vec<Capture>,
    /// Wall time of planning the path (IK per view), s.
    pub plan_s: f64,
    /// Wall time of moving the arm and rendering the frames, s.
    pub capture_s: f64,
}

/// Localises the target near `target_hint` (world x, y, m: the task's
/// rough position) with one laser scan, against the known `furniture`,
/// plans the observation and captures the frames. When the scan finds
/// nothing but furniture and the map has a support under the hint below
/// the scan plane, the object may lie under the plane (a plate, a ring):
/// the camera then aims at the hint on that support ([`AimSource::Hint`]).
/// Errors name the stage.
pub fn observe(
    robot: &mut dyn Robot,
    target_hint: [f64; 2],
    furniture: &[Furniture],
    cfg: &ObservationConfig,
) -> Result<Observation, ObservationError> {
    observe_aimed(robot, target_hint, furniture, cfg, None)
}

/// [`observe`], but the camera aims at `aim_xy` (world x, y, m) where
/// given: a centre an earlier station found (the laser's cluster lies on
/// the object's near side, the centre of a long, low tool can be 50-80 mm
/// beyond it). The laser still scans and localises (its outline scales
/// the reconstruction); the aim's height is the scan plane's when the
/// laser found the object, else the support's under the hint (no search
/// view is taken), and [`Observation::aim`] says which.
pub fn observe_aimed(
    robot: &mut dyn Robot,
    target_hint: [f64; 2],
    furniture: &[Furniture],
    cfg: &ObservationConfig,
    aim_xy: Option<[f64; 2]>,
) -> Result<Observation, ObservationError> {
    let model = robot.model().clone();
    let odo = robot.current_pose();
    let world_from_base = odo.to_iso3();
    let world_from_laser = world_from_base * model.base_from_laser;
    let scan = robot
        .scan()
        .map_err(|e| ObservationError::Localise(e.to_string()))?;
    let localised = localise(
        &scan,
        &world_from_laser,
        &world_from_base,
        furniture,
        target_hint,
        &LocaliseConfig::default(),
    );
    let scan_z = world_from_laser.translation.z;
    let (centre, aim_z, aim) = match &localised {
        Localised::Found { centre_xy, .. } => {
            (aim_xy.unwrap_or(*centre_xy), scan_z, AimSource::Laser)
        }
        Localised::NotFound { reason } => {
            match (
                crate::map::furniture_top_under(furniture, target_hint),
                aim_xy,
            ) {
                (Some(top), Some(xy)) if top < scan_z => (xy, top, AimSource::Camera),
                // Nothing above the furniture in the scan plane: the object
                // may lie below it. Look down at the hinted spot.
                (Some(top), None) if top < scan_z => {
                    match search(robot, target_hint, top, furniture, cfg)? {
                        Some(xy) => (xy, top, AimSource::Camera),
                        None => (target_hint, top, AimSource::Hint),
                    }
                }
                _ => return Err(ObservationError::Localise(reason.clone())),
            }
        }
    };
    let q_now = robot.current_joint_positions();
    let t = std::time::Instant::now();
    let plan = plan_observation(&model, odo, &q_now, centre, aim_z, cfg)?;
    let plan_s = t.elapsed().as_secs_f64();
    let t = std::time::Instant::now();
    let captures = capture(robot, &plan, cfg)?;
    Ok(Observation {
        localised,
        target_xy: centre,
        aim,
        world_from_laser,
        plan,
        captures,
        plan_s,
        capture_s: t.elapsed().as_secs_f64(),
    })
}

/// The search view: the camera 0.32 m from the hinted spot on the support
/// (`support_z`), looking down at 75 deg; the object's centre on the
/// support as [`crate::perception::search_view::find_object`] sees it
/// (within 0.15 m of the hint, the localiser's search radius), or None.
fn search(
    robot: &mut dyn Robot,
    hint: [f64; 2],
    support_z: f64,
    furniture: &[Furniture],
    cfg: &ObservationConfig,
) -> Result<Option<[f64; 2]>, ObservationError> {
    let view = ObservationConfig {
        frames: 2,
        standoff_m: 0.32,
        arc_deg: 0.0,
        elevation_low_deg: 75.0,
        elevation_high_deg: 75.0,
        aim_height_m: 0.0,
        ..*cfg
    };
    let model = robot.model().clone();
    let q_now = robot.current_joint_positions();
    let plan = plan_observation(&model, robot.current_pose(), &q_now, hint, support_z, &view)?;
    let captures = capture(robot, &plan, &view)?;
    let Some(last) = captures.last() else {
        return Ok(None);
    };
    let Some(world_from_cam) = crate::perception::reconstruct::own_camera_pose(&model, last) else {
        return Ok(None);
    };
    let on_support = |xy: [f64; 2]| {
        crate::map::furniture_top_under(furniture, xy).is_some_and(|z| (z - support_z).abs() < 1e-6)
    };
    Ok(crate::perception::search_view::find_object(
        &last.image.rgb,
        &last.image.intrinsics,
        &world_from_cam,
        support_z,
        hint,
        0.15,
        &on_support,
    )
    .map(|f| f.centre_xy))
}

/// Moves the arm to the plan's first view (joint space, then a short
/// settle) and along the planned joint trajectory, one view per
/// `frame_interval_s`, capturing a wrist frame at each view.
pub fn capture(
    robot: &mut dyn Robot,
    plan: &ObservationPlan,
    cfg: &ObservationConfig,
) -> Result<Vec<Capture>, ObservationError> {
    let q_now = robot.current_joint_positions();
    let Some(first) = plan.views.first().map(|v| v.q.clone()) else {
        return Ok(Vec::new());
    };
    paced_joint_move(
        robot,
        &q_now,
        &first,
        PREGRASP_SPEED_RAD_S,
        PREGRASP_MIN_S,
        Phase::PreGrasp,
    )?;
    hold(robot, FIRST_VIEW_HOLD_S, Phase::PreGrasp)?;
    let per = ((cfg.frame_interval_s / robot.dt_s()).round() as usize).max(1);
    let mut captures = Vec::with_capacity(plan.views.len());
    for (i, v) in plan.views.iter().enumerate() {
        if i > 0 {
            let prev = &plan.views[i - 1].q;
            for k in 1..=per {
                robot.send_joint_positions(&lerp(prev, &v.q, k as f64 / per as f64));
                robot.step()?;
            }
        }
        let f = robot
            .capture()
            .map_err(|source| ObservationError::Frame { frame: i, source })?;
        captures.push(Capture {
            index: i,
            seq: f.seq,
            time_s: f.stamp_s,
            image: f.image,
            encoders: robot.current_joint_positions(),
            odometry: robot.current_pose(),
        });
    }
    robot.phase_done(Phase::PreGrasp);
    Ok(captures)
}
