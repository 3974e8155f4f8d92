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
use crate::math::{displacement_m, Iso3, Pose2};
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
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Objects count as still while no point of theirs moves further than
/// this (simulator truth), m ... The solver's resting jitter moves a
/// resting body's points by up to 1.6 mm (measured on a 60 g rounded
/// body); a body that rolls or slides faster than 8 mm/s is not still.
pub const SETTLE_STILL_M: f64 = 0.002;
/// ... for this long, s.
pub const SETTLE_STILL_S: f64 = 0.25;
/// An object that is not still when settling runs out of time but moved
/// less than this over its last [`SETTLE_JITTER_S`] only jitters in place
/// (rocks or creeps on the solver's resting contact), m: it is put to
/// sleep like a still one. Measured: 11 of the unknown suite's 64
/// textured trials jittered so, moving up to 10.6 mm in 4 s.
pub const SETTLE_JITTER_M: f64 = 0.01;
/// See [`SETTLE_JITTER_M`], s.
pub const SETTLE_JITTER_S: f64 = 1.0;
/// Settling runs at least this long, s.
pub const SETTLE_MIN_S: f64 = 0.3;
/// The spin each object is given as settling starts, rad/s, about a
/// horizontal axis drawn from the scene's seed. A placing hand never lets
/// go perfectly; without it an object released on a rounded or narrow
/// face can balance for seconds in the simulator, pass the stillness test
/// and then tip over while the robot observes it (measured: a rounded body
/// of the unknown suite stood 3.4 s before it fell 46 mm, spoiling the
/// model). 0.1 rad/s moves a point 50 mm from the centre of mass at
/// 5 mm/s: it tips an object at the edge of balance and leaves a stable
/// one where it was.
pub const SETTLE_NUDGE_RAD_S: f64 = 0.1;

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

    /// Scenario set-up, not a robot decision: gives each object a small
    /// spin ([`SETTLE_NUDGE_RAD_S`], about a horizontal axis drawn from
    /// the robot's seed), then lets the world settle with the arm holding
    /// its pose until the objects are still or `max_s` passes. Still: for
    /// [`SETTLE_STILL_S`] no point of any object moved more than
    /// [`SETTLE_STILL_M`] (simulator truth). A displacement, not a speed:
    /// the solver's resting jitter reads as centimetres per second on
    /// objects that do not go anywhere.
    ///
    /// Objects that came to rest (or only jitter in place when the time is
    /// up, [`SETTLE_JITTER_M`]) are put to sleep: rapier keeps a sleeping
    /// body where it is until an awake body (the hand) touches it, so the
    /// solver's resting jitter cannot rock or creep it while the robot
    /// observes (measured before this: rounded bodies of the unknown suite
    /// rocked by up to 14 deg or crept 13 mm during the observation); once
    /// touched, it is simulated as before. The monitor sees it as
    /// [`Phase::Settle`].
    pub fn settle(&mut self, max_s: f64) -> Result<(), BodyError> {
        let dt = self.sim.dt();
        let need = (SETTLE_STILL_S / dt).ceil() as usize;
        let max_steps = (max_s / dt).ceil() as usize;
        let min_steps = (SETTLE_MIN_S / dt).ceil() as usize;
        self.set_phase(Phase::Settle);
        let n = self.sim.objects.len();
        let mut rng = ChaCha8Rng::seed_from_u64(self.noise_seed ^ 0x5e77_1e00);
        for i in 0..n {
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            let w = crate::math::Vec3::new(a.cos(), a.sin(), 0.0) * SETTLE_NUDGE_RAD_S;
            self.sim.nudge_object(i, w);
        }
        let radius: Vec<f64> = (0..n).map(|i| self.sim.truth_object_radius(i)).collect();
        let poses =
            |sim: &SimWorld| -> Vec<Iso3> { (0..n).map(|i| sim.truth_object_pose(i)).collect() };
        let mut window = poses(&self.sim);
        let mut still = 0;
        let last_s = (SETTLE_JITTER_S / dt).ceil() as usize;
        let mut before_end = window.clone();
        for k in 0..max_steps {
            if k + last_s == max_steps {
                before_end = poses(&self.sim);
            }
            self.step()?;
            let now = poses(&self.sim);
            let moved = window
                .iter()
                .zip(&now)
                .zip(&radius)
                .any(|((a, b), &r)| displacement_m(a, b, r) > SETTLE_STILL_M);
            if moved {
                window = now;
                still = 0;
            } else {
                still += 1;
            }
            if still >= need && k >= min_steps {
                break;
            }
        }
        if still >= need {
            self.sim.sleep_objects();
        } else {
            // Out of time: objects that only jitter in place (moved less
            // than SETTLE_JITTER_M over the last SETTLE_JITTER_S) sleep
            // too; one that rolls or slides on stays awake.
            let now = poses(&self.sim);
            for i in 0..n {
                if displacement_m(&before_end[i], &now[i], radius[i]) < SETTLE_JITTER_M {
                    self.sim.sleep_object(i);
                }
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
        if phase == Phase::Approach && self.phase != Phase::Approach {
            self.sim.wake_objects();
        }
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
