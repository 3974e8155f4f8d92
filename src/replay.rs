//! Replay: the brain run on a recorded robot log (see
//! [`crate::robot::log`] for the layout). [`ReplayRobot`] implements the
//! [`Robot`] interface from the log: the clock steps by the log's `dt_s`,
//! and each sensor read returns the log's next reading of that sensor at
//! the current time. [`replay`] runs localisation, observation,
//! reconstruction and grasp planning through it, as `graspbed replay DIR`
//! does; on a log the simulator wrote, it makes the same model and plan as
//! the live run.
//!
//! Which reading a read returns: readings older than half a step are
//! skipped; the next one within half a step of now is returned and used
//! up; without one, an encoder or odometry read holds the last reading
//! (a real log sampled slower than the control loop), while a scan or a
//! frame read is an error (the brain asked for data the log does not
//! have). Commands are accepted and not checked.
//!
//! Layer: world (it builds the brain's task from the log and runs the
//! episode; it reads no truth, there is none in a log).

use std::path::Path;

use crate::math::Pose2;
use crate::robot::interface::{
    BodyError, CameraFrame, CameraImage, Clock, Gripper, GripperCommand, JointTrajectoryClient,
    LaserScan, LaserScanner, Localization, MoveBase, Robot, WristCamera,
};
use crate::robot::log::{EventKind, Log, LogError};
use crate::robot::RobotModel;
use crate::task::{Task, TaskRecord};

/// One sensor's readings in time order, and how far the brain has read.
struct Stream<T> {
    readings: Vec<(f64, T)>,
    cursor: usize,
}

impl<T> Stream<T> {
    fn new() -> Self {
        Stream {
            readings: Vec::new(),
            cursor: 0,
        }
    }

    /// The next reading within `tol` of `now` (used up), skipping older
    /// ones.
    fn take(&mut self, now: f64, tol: f64) -> Option<&T> {
        while self.cursor < self.readings.len() && self.readings[self.cursor].0 < now - tol {
            self.cursor += 1;
        }
        if self.cursor < self.readings.len() && self.readings[self.cursor].0 <= now + tol {
            self.cursor += 1;
            return Some(&self.readings[self.cursor - 1].1);
        }
        None
    }

    /// The last reading passed, else the first (what a read holds when
    /// the log has none at its time).
    fn held(&self) -> Option<&T> {
        self.readings
            .get(self.cursor.saturating_sub(1))
            .map(|r| &r.1)
    }
}

/// A robot that plays a log back.
pub struct ReplayRobot {
    dir: std::path::PathBuf,
    model: RobotModel,
    joint_names: Vec<String>,
    dt_s: f64,
    step0: f64,
    steps: u64,
    joints: Stream<Vec<f64>>,
    odometry: Stream<Pose2>,
    scans: Stream<LaserScan>,
    frames: Stream<(u64, String, crate::math::camera::Intrinsics)>,
    /// Reads that found no reading at their time and held or fell back.
    pub held_reads: usize,
}

impl ReplayRobot {
    /// The robot of `log`, with the robot model `model` (from the log's
    /// task).
    pub fn new(log: &Log, model: RobotModel) -> ReplayRobot {
        let mut r = ReplayRobot {
            dir: log.dir.clone(),
            model,
            joint_names: log.header.joint_names.clone(),
            dt_s: log.header.dt_s,
            step0: (log.header.start_s / log.header.dt_s).round(),
            steps: 0,
            joints: Stream::new(),
            odometry: Stream::new(),
            scans: Stream::new(),
            frames: Stream::new(),
            held_reads: 0,
        };
        for e in &log.events {
            match &e.kind {
                EventKind::JointPositions { q_rad } => {
                    r.joints.readings.push((e.t_s, q_rad.clone()))
                }
                EventKind::Odometry { x_m, y_m, yaw_rad } => r.odometry.readings.push((
                    e.t_s,
                    Pose2 {
                        x: *x_m,
                        y: *y_m,
                        yaw: *yaw_rad,
                    },
                )),
                EventKind::Scan(s) => r.scans.readings.push((e.t_s, s.clone())),
                EventKind::Frame {
                    seq,
                    image,
                    intrinsics,
                } => r
                    .frames
                    .readings
                    .push((e.t_s, (*seq, image.clone(), *intrinsics))),
                _ => {}
            }
        }
        r
    }

    fn tol(&self) -> f64 {
        self.dt_s / 2.0
    }
}

impl Clock for ReplayRobot {
    fn time_s(&self) -> f64 {
        (self.step0 + self.steps as f64) * self.dt_s
    }
    fn dt_s(&self) -> f64 {
        self.dt_s
    }
    fn step(&mut self) -> Result<(), BodyError> {
        self.steps += 1;
        Ok(())
    }
}

impl JointTrajectoryClient for ReplayRobot {
    fn joint_names(&self) -> Vec<String> {
        self.joint_names.clone()
    }
    fn current_joint_positions(&mut self) -> Vec<f64> {
        let (now, tol) = (self.time_s(), self.tol());
        if let Some(q) = self.joints.take(now, tol) {
            return q.clone();
        }
        self.held_reads += 1;
        self.joints
            .held()
            .cloned()
            .unwrap_or_else(|| self.model.home())
    }
    fn send_joint_positions(&mut self, _q: &[f64]) {}
}

impl Gripper for ReplayRobot {
    fn send_gripper(&mut self, _cmd: GripperCommand) {}
}

impl MoveBase for ReplayRobot {
    fn send_velocity(&mut self, _v_m_s: f64, _w_rad_s: f64) {}
}

impl Localization for ReplayRobot {
    fn current_pose(&mut self) -> Pose2 {
        let (now, tol) = (self.time_s(), self.tol());
        if let Some(p) = self.odometry.take(now, tol) {
            return *p;
        }
        self.held_reads += 1;
        self.odometry.held().copied().unwrap_or(Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        })
    }
}

impl LaserScanner for ReplayRobot {
    fn scan(&mut self) -> Result<LaserScan, BodyError> {
        let (now, tol) = (self.time_s(), self.tol());
        self.scans
            .take(now, tol)
            .cloned()
            .ok_or_else(|| BodyError::Replay(format!("the log has no scan at t = {now:.3} s")))
    }
}

impl WristCamera for ReplayRobot {
    fn capture(&mut self) -> Result<CameraFrame, BodyError> {
        let (now, tol) = (self.time_s(), self.tol());
        let Some((seq, name, k)) = self.frames.take(now, tol).cloned() else {
            return Err(BodyError::Replay(format!(
                "the log has no frame at t = {now:.3} s"
            )));
        };
        let stamp_s = self.frames.readings[self.frames.cursor - 1].0;
        let p = self.dir.join(&name);
        let rgb = image::open(&p)
            .map_err(|e| BodyError::Replay(format!("{}: {e}", p.display())))?
            .to_rgb8();
        if (rgb.width(), rgb.height()) != (k.width, k.height) {
            return Err(BodyError::Replay(format!(
                "{}: {} x {} px, its intrinsics say {} x {}",
                p.display(),
                rgb.width(),
                rgb.height(),
                k.width,
                k.height
            )));
        }
        Ok(CameraFrame {
            seq,
            stamp_s,
            image: CameraImage::from_rgb(rgb, k),
        })
    }
}

impl Robot for ReplayRobot {
    fn model(&self) -> &RobotModel {
        &self.model
    }
}

/// Why a log could not be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The log's files are missing or malformed.
    #[error("{0}")]
    Log(#[from] LogError),
    /// A part of `log.json` is not what this build reads.
    #[error("{path}: {field}: {reason}")]
    Header {
        /// `log.json`.
        path: std::path::PathBuf,
        /// `task` or `brain`, or the task's field.
        field: String,
        /// Why.
        reason: String,
    },
    /// Localisation or observation failed on the logged data.
    #[error("{0}")]
    Observation(#[from] crate::perception::observe::ObservationError),
}

/// The brain settings a log records (`log.json`'s `brain`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BrainRecord {
    /// Voxel size of the model, m.
    pub voxel_m: f64,
    /// The grasp search.
    pub planner: crate::planning::grasp_plan::Search,
    /// The planner's weights and thresholds.
    pub planner_config: crate::planning::grasp_plan::PlannerConfig,
}

/// What a replay made.
pub struct Replayed {
    /// The task read from the log.
    pub task: Task,
    /// What perception made.
    pub perceived: crate::episode::Perceived,
    /// The plan on the dense model (None: no dense model).
    pub plan: Option<crate::planning::grasp_plan::Plan>,
    /// Reads that held a reading (see the module doc).
    pub held_reads: usize,
}

/// Reads the log in `dir` and runs the brain on it: perceive (localise,
/// observe, reconstruct) and plan. Errors name the file or the stage.
pub fn replay(dir: &Path) -> Result<Replayed, ReplayError> {
    let log = Log::read(dir)?;
    let header = |field: &str, reason: String| ReplayError::Header {
        path: dir.join("log.json"),
        field: field.to_string(),
        reason,
    };
    let rec: TaskRecord = serde_json::from_value(log.header.task.clone())
        .map_err(|e| header("task", e.to_string()))?;
    let brain: BrainRecord = serde_json::from_value(log.header.brain.clone())
        .map_err(|e| header("brain", e.to_string()))?;
    let task = rec
        .to_task(dir)
        .map_err(|e| header(&format!("task.{}", e.field), e.reason))?;
    let mut robot = ReplayRobot::new(&log, (*task.robot).clone());
    let mut opts = crate::episode::ReconOptions {
        observation: task.observation,
        silhouette: task.silhouette,
        ..Default::default()
    };
    opts.dense.voxel_m = brain.voxel_m;
    let perceived = crate::episode::perceive(&mut robot, &task, &opts)?;
    let plan = perceived
        .dense
        .as_ref()
        .filter(|d| d.status == crate::perception::dense::DenseStatus::Ok)
        .map(|d| {
            crate::episode::plan_grasp(
                &mut robot,
                &task,
                &d.model,
                &brain.planner_config,
                brain.planner,
            )
        });
    Ok(Replayed {
        task,
        perceived,
        plan,
        held_reads: robot.held_reads,
    })
}
