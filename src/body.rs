//! The simulated body: [`SimRobot`] puts the rapier world
//! ([`crate::sim::SimWorld`]) and the wrist camera's renderer
//! ([`crate::render::Renderer`]) behind the brain's
//! [`Robot`](crate::robot::interface::Robot) interface. The brain commands
//! it and reads its sensors; nothing it returns through that interface is
//! ground truth. What only the simulator knows (each frame's depth and
//! true camera pose, the target's pose when the frame was taken) is kept
//! here, keyed by the frame's sequence number, for the evaluation; the
//! [`StepMonitor`] (the judge) sees every step through
//! [`crate::truth::Truth`].
//!
//! Layer: world (beside sim, render, eval); never imported by the brain.

use crate::math::camera::Intrinsics;
use crate::math::{Iso3, Pose2};
use crate::render::{BodyPoses, FrameTruth, Renderer, WorldAssets};
use crate::robot::interface::{
    BodyError, CameraFrame, Clock, Gripper, GripperCommand, JointTrajectoryClient, LaserScan,
    LaserScanner, Localization, MoveBase, Phase, Robot, WristCamera,
};
use crate::robot::log::{EventKind, LogError, LogWriter};
use crate::robot::RobotModel;
use crate::scene::Scene;
use crate::sim::lrf::LaserSpec;
use crate::sim::SimWorld;
use crate::truth::{NoMonitor, StepMonitor, Truth};

/// Objects count as still below this speed (simulator truth), m/s.
pub const SETTLE_SPEED_M_S: f64 = 0.005;
/// ... for this long, s.
pub const SETTLE_STILL_S: f64 = 0.25;
/// Settling runs at least this long, s.
pub const SETTLE_MIN_S: f64 = 0.3;

/// Why a simulated robot could not be set up or could not observe.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The world could not be built from the scene.
    #[error("{0}")]
    Sim(#[from] crate::sim::SimError),
    /// The renderer could not start or load the scene.
    #[error("{0}")]
    Render(#[from] crate::render::RenderError),
    /// The world blew up while it settled.
    #[error("settling the scene: {0}")]
    Settle(BodyError),
    /// The observation failed.
    #[error("{0}")]
    Observation(#[from] crate::perception::observe::ObservationError),
}

/// A frame this robot did not take was asked for (evaluation only).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("no truth for frame {0}")]
pub struct MissingFrameTruth(pub u64);

/// What the renderer knew about one wrist frame (evaluation only).
#[derive(Clone, Debug)]
pub struct CaptureTruth {
    /// The frame's sequence number.
    pub seq: u64,
    /// The camera model the frame was rendered with.
    pub intrinsics: Intrinsics,
    /// Depth and the true `world_from_cam`.
    pub frame: FrameTruth,
    /// True `world_from_object` of the target (object 0) when the frame
    /// was taken (a target that moves while it is observed spoils the
    /// reconstruction).
    pub world_from_object: Option<Iso3>,
}

/// The wrist camera of a simulated robot: a renderer with the scene
/// loaded.
pub struct SimCamera {
    /// The renderer.
    pub renderer: Renderer,
    /// The scene's meshes and textures on its device.
    pub world: WorldAssets,
}

impl SimCamera {
    /// Starts the shared renderer and loads `scene` into it.
    pub fn new(scene: &Scene) -> Result<SimCamera, SetupError> {
        let mut renderer = Renderer::shared()?;
        let world = renderer.load_scene(scene)?;
        Ok(SimCamera { renderer, world })
    }
}

/// The simulated robot: the world, an optional wrist camera, and a
/// monitor that sees every step.
pub struct SimRobot<M: StepMonitor = NoMonitor> {
    sim: SimWorld,
    camera: Option<SimCamera>,
    /// Watches every step (the judge).
    pub monitor: M,
    phase: Phase,
    laser: LaserSpec,
    noise_seed: u64,
    scans: u64,
    frames: u64,
    frame_truth: Vec<CaptureTruth>,
    log: Option<LogWriter>,
    logged_phase: Option<Phase>,
}

impl<M: StepMonitor> SimRobot<M> {
    /// The robot of `sim`; sensor noise is seeded by `noise_seed` (the
    /// scene's seed). Without a camera, [`WristCamera::capture`] fails.
    pub fn new(sim: SimWorld, camera: Option<SimCamera>, noise_seed: u64, monitor: M) -> Self {
        SimRobot {
            sim,
            camera,
            monitor,
            phase: Phase::Settle,
            laser: LaserSpec::default(),
            noise_seed,
            scans: 0,
            frames: 0,
            frame_truth: Vec::new(),
            log: None,
            logged_phase: None,
        }
    }

    /// The world (truth side).
    pub fn sim(&self) -> &SimWorld {
        &self.sim
    }

    /// The world, mutably (scenario set-up and tests).
    pub fn sim_mut(&mut self) -> &mut SimWorld {
        &mut self.sim
    }

    /// The camera, if any.
    pub fn camera_mut(&mut self) -> Option<&mut SimCamera> {
        self.camera.as_mut()
    }

    /// The camera, made by `make` if the robot has none yet.
    pub fn camera_or_try_insert<E>(
        &mut self,
        make: impl FnOnce() -> Result<SimCamera, E>,
    ) -> Result<&mut SimCamera, E> {
        match &mut self.camera {
            Some(c) => Ok(c),
            slot @ None => Ok(slot.insert(make()?)),
        }
    }

    /// Gives the robot a camera (or replaces it).
    pub fn set_camera(&mut self, camera: SimCamera) {
        self.camera = Some(camera);
    }

    /// The truth of the wrist frame with sequence number `seq`.
    pub fn frame_truth(&self, seq: u64) -> Option<&CaptureTruth> {
        self.frame_truth
            .binary_search_by_key(&seq, |t| t.seq)
            .ok()
            .map(|i| &self.frame_truth[i])
    }

    /// The truths of the frames `seqs`, in that order (evaluation only).
    /// Errors on a frame this robot did not take.
    pub fn frame_truths(
        &self,
        seqs: impl IntoIterator<Item = u64>,
    ) -> Result<Vec<CaptureTruth>, MissingFrameTruth> {
        seqs.into_iter()
            .map(|s| self.frame_truth(s).cloned().ok_or(MissingFrameTruth(s)))
            .collect()
    }

    /// Scenario set-up, not a robot decision: lets the world settle with
    /// the arm holding its pose until the objects are still
    /// ([`SETTLE_SPEED_M_S`] for [`SETTLE_STILL_S`], read from simulator
    /// truth) or `max_s` passes. The monitor sees it as [`Phase::Settle`].
    pub fn settle(&mut self, max_s: f64) -> Result<(), BodyError> {
        let dt = self.sim.dt();
        let need = (SETTLE_STILL_S / dt).ceil() as usize;
        let max_steps = (max_s / dt).ceil() as usize;
        let min_steps = (SETTLE_MIN_S / dt).ceil() as usize;
        let mut still = 0;
        self.set_phase(Phase::Settle);
        for k in 0..max_steps {
            self.step()?;
            let moving = (0..self.sim.objects.len())
                .any(|i| self.sim.truth_object_speed(i) > SETTLE_SPEED_M_S);
            still = if moving { 0 } else { still + 1 };
            if still >= need && k >= min_steps {
                break;
            }
        }
        self.phase_done(Phase::Settle);
        Ok(())
    }

    /// Records from now on what the robot senses and is commanded into
    /// `log` (see [`crate::robot::log`]).
    pub fn start_log(&mut self, log: LogWriter) {
        self.log = Some(log);
        self.logged_phase = None;
    }

    /// Stops recording; the log's first write error, if any (None: no
    /// log was being written).
    pub fn finish_log(&mut self) -> Option<Result<(), LogError>> {
        self.log.take().map(LogWriter::finish)
    }

    fn log_event(&mut self, kind: EventKind) {
        let t = self.sim.time_s();
        if let Some(l) = self.log.as_mut() {
            l.push(t, kind);
        }
    }

    /// Gives back the world.
    pub fn into_parts(self) -> (SimWorld, Option<SimCamera>, M) {
        (self.sim, self.camera, self.monitor)
    }
}

impl SimRobot<NoMonitor> {
    /// A settled robot of `scene` with no camera and no monitor.
    pub fn settled_without_camera(scene: &Scene) -> Result<Self, SetupError> {
        let sim = SimWorld::new(scene)?;
        let mut r = SimRobot::new(sim, None, scene.seed, NoMonitor);
        r.settle(scene.physics.settle_s)
            .map_err(SetupError::Settle)?;
        Ok(r)
    }

    /// A settled robot of `scene` with the shared renderer as its wrist
    /// camera and no monitor.
    pub fn settled(scene: &Scene) -> Result<Self, SetupError> {
        let mut r = Self::settled_without_camera(scene)?;
        r.set_camera(SimCamera::new(scene)?);
        Ok(r)
    }
}

impl<M: StepMonitor> Clock for SimRobot<M> {
    fn time_s(&self) -> f64 {
        self.sim.time_s()
    }
    fn dt_s(&self) -> f64 {
        self.sim.dt()
    }
    fn step(&mut self) -> Result<(), BodyError> {
        self.sim
            .step()
            .map_err(|e| BodyError::Physics(e.to_string()))?;
        self.monitor.on_step(&self.sim as &dyn Truth, self.phase);
        Ok(())
    }
}

impl<M: StepMonitor> JointTrajectoryClient for SimRobot<M> {
    fn joint_names(&self) -> Vec<String> {
        self.sim.model().arm_joints.clone()
    }
    fn current_joint_positions(&mut self) -> Vec<f64> {
        let q = self.sim.encoders();
        self.log_event(EventKind::JointPositions { q_rad: q.clone() });
        q
    }
    fn send_joint_positions(&mut self, q: &[f64]) {
        self.log_event(EventKind::JointTargets { q_rad: q.to_vec() });
        self.sim.set_arm_targets(q);
    }
}

impl<M: StepMonitor> Gripper for SimRobot<M> {
    fn send_gripper(&mut self, cmd: GripperCommand) {
        self.log_event(EventKind::Gripper { command: cmd });
        self.sim.set_gripper(cmd);
    }
}

impl<M: StepMonitor> MoveBase for SimRobot<M> {
    fn send_velocity(&mut self, v_m_s: f64, w_rad_s: f64) {
        self.log_event(EventKind::BaseVelocity { v_m_s, w_rad_s });
        self.sim.set_base_velocity(v_m_s, w_rad_s);
    }
}

impl<M: StepMonitor> Localization for SimRobot<M> {
    fn current_pose(&mut self) -> Pose2 {
        let p = self.sim.odometry();
        self.log_event(EventKind::Odometry {
            x_m: p.x,
            y_m: p.y,
            yaw_rad: p.yaw,
        });
        p
    }
}

impl<M: StepMonitor> LaserScanner for SimRobot<M> {
    fn scan(&mut self) -> Result<LaserScan, BodyError> {
        let s = self
            .sim
            .laser_scan(&self.laser, self.noise_seed, self.scans);
        self.scans += 1;
        self.log_event(EventKind::Scan(s.clone()));
        Ok(s)
    }
}

impl<M: StepMonitor> WristCamera for SimRobot<M> {
    fn capture(&mut self) -> Result<CameraFrame, BodyError> {
        let Some(cam) = self.camera.as_mut() else {
            return Err(BodyError::Camera(
                "this simulated robot has no renderer".into(),
            ));
        };
        let poses = BodyPoses::from_sim(&self.sim);
        let seq = self.frames;
        let f = cam
            .renderer
            .wrist_frame(&cam.world, &poses, seq)
            .map_err(|e| BodyError::Camera(e.to_string()))?;
        self.frames += 1;
        self.frame_truth.push(CaptureTruth {
            seq,
            intrinsics: f.image.intrinsics,
            frame: f.truth,
            world_from_object: (!self.sim.objects.is_empty())
                .then(|| self.sim.truth_object_pose(0)),
        });
        let stamp_s = self.sim.time_s();
        if let Some(l) = self.log.as_mut() {
            l.frame(stamp_s, seq, &f.image.rgb, f.image.intrinsics);
        }
        Ok(CameraFrame {
            seq,
            stamp_s,
            image: f.image,
        })
    }
}

impl<M: StepMonitor> Robot for SimRobot<M> {
    fn model(&self) -> &RobotModel {
        self.sim.model()
    }
    fn set_phase(&mut self, phase: Phase) {
        self.phase = phase;
        if self.log.is_some() && self.logged_phase != Some(phase) {
            self.logged_phase = Some(phase);
            self.log_event(EventKind::Phase { phase, done: false });
        }
    }
    fn phase_done(&mut self, phase: Phase) {
        self.log_event(EventKind::Phase { phase, done: true });
        self.logged_phase = None;
        self.monitor.on_phase_end(&self.sim as &dyn Truth, phase);
    }
}

/// The observation job on a fresh world: builds and settles `scene`'s
/// robot (shared renderer as its camera) and runs the brain's
/// [`crate::perception::observe::observe`] from where the base stands,
/// with the scene's target hint. Returns the robot as the observation left
/// it (the arm at the path's end; its frames' truths kept).
pub fn observe_scene(
    scene: &Scene,
    cfg: &crate::planning::observe::ObservationConfig,
) -> Result<(SimRobot, crate::perception::observe::Observation), SetupError> {
    let mut robot = SimRobot::settled(scene)?;
    let task = scene.task();
    let o = crate::perception::observe::observe(
        &mut robot,
        task.target_hint_xy,
        &task.map.furniture,
        cfg,
    )?;
    Ok((robot, o))
}
