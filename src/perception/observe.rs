//! Observing the object: localise it with the laser, plan the observation
//! trajectory, drive the arm along it with the joint motors and capture a
//! wrist-camera frame at each capture time (rendered from the simulated
//! camera's pose at that instant). What perception keeps per frame is the
//! image, the encoder readings and the odometry; the frame's truth travels
//! alongside for evaluation only.

use super::localise::{localise, LocaliseConfig, Localised};
use crate::math::{Iso3, Pose2};
use crate::planning::motion::{hold, lerp, paced_joint_move, ExecObserver, Phase};
use crate::planning::observe::{plan_observation, ObservationConfig, ObservationPlan};
use crate::render::{BodyPoses, CameraImage, FrameTruth, Renderer, WorldAssets};
use crate::scene::Scene;
use crate::sim::lrf::LaserSpec;
use crate::sim::SimWorld;

/// One captured frame.
#[derive(Clone, Debug)]
pub struct Capture {
    /// Frame index.
    pub index: usize,
    /// Simulated time of capture, s.
    pub time_s: f64,
    /// What the camera saw (perception's input).
    pub image: CameraImage,
    /// Joint encoder readings at capture, rad (perception's input).
    pub encoders: Vec<f64>,
    /// Base odometry at capture (perception's input).
    pub odometry: Pose2,
    /// Depth and true pose (evaluation only).
    pub truth: FrameTruth,
    /// True `world_from_object` of the target (scene object 0) at capture
    /// (evaluation only: a target that moves while it is observed spoils
    /// the reconstruction).
    pub truth_world_from_object: Option<Iso3>,
}

/// Everything observation produced.
pub struct Observation {
    /// The laser's answer.
    pub localised: Localised,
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

/// The whole job on a fresh world: builds `scene`'s simulation, lets it
/// settle, loads it into the shared renderer and runs [`observe`]. Returns
/// the world as the observation left it (the arm at the path's end).
pub fn observe_scene(
    scene: &Scene,
    cfg: &ObservationConfig,
) -> Result<(SimWorld, Observation), String> {
    let mut sim = SimWorld::new(scene).map_err(|e| e.to_string())?;
    crate::trial::settle(
        &mut sim,
        scene.physics.settle_s,
        &mut crate::planning::motion::NoObserver,
    )
    .map_err(|e| e.to_string())?;
    let mut r = Renderer::shared().map_err(|e| e.to_string())?;
    let world = r.load_scene(scene).map_err(|e| e.to_string())?;
    let o = observe(
        scene,
        &mut sim,
        &mut r,
        &world,
        cfg,
        &mut crate::planning::motion::NoObserver,
    )?;
    Ok((sim, o))
}

/// Localises the scene's target near its given position, plans the
/// observation and captures the frames. Errors name the stage.
pub fn observe(
    scene: &Scene,
    sim: &mut SimWorld,
    renderer: &mut Renderer,
    world: &WorldAssets,
    cfg: &ObservationConfig,
    obs: &mut dyn ExecObserver,
) -> Result<Observation, String> {
    let model = sim.model().clone();
    let odo = sim.odometry();
    let world_from_base = odo.to_iso3();
    let world_from_laser = world_from_base * model.base_from_laser;
    let scan = sim.laser_scan(&LaserSpec::default(), scene.seed, 0);
    let rough = scene
        .objects
        .first()
        .map(|o| o.world_from_object.translation.vector)
        .ok_or("localise: the scene has no target")?;
    let localised = localise(
        &scan,
        &world_from_laser,
        &world_from_base,
        &scene.tables,
        [rough.x, rough.y],
        &LocaliseConfig::default(),
    );
    let centre = match &localised {
        Localised::Found { centre_xy, .. } => *centre_xy,
        Localised::NotFound { reason } => return Err(format!("localise: {reason}")),
    };
    let scan_z = world_from_laser.translation.z;
    let q_now = sim.encoders();
    let t = std::time::Instant::now();
    let plan = plan_observation(&model, odo, &q_now, centre, scan_z, cfg)
        .map_err(|e| format!("observe: {e}"))?;
    let plan_s = t.elapsed().as_secs_f64();
    let t = std::time::Instant::now();
    let captures = capture(sim, renderer, world, &plan, cfg, obs)?;
    Ok(Observation {
        localised,
        world_from_laser,
        plan,
        captures,
        plan_s,
        capture_s: t.elapsed().as_secs_f64(),
    })
}

/// Moves the arm to the plan's first view (joint space, then a short
/// settle) and along the planned joint trajectory, one view per
/// `frame_interval_s`, capturing a wrist frame at each view.
pub fn capture(
    sim: &mut SimWorld,
    renderer: &mut Renderer,
    world: &WorldAssets,
    plan: &ObservationPlan,
    cfg: &ObservationConfig,
    obs: &mut dyn ExecObserver,
) -> Result<Vec<Capture>, String> {
    let err = |e: crate::sim::SimError| format!("observe: {e}");
    let q_now = sim.encoders();
    let Some(first) = plan.views.first().map(|v| v.q.clone()) else {
        return Ok(Vec::new());
    };
    paced_joint_move(sim, &q_now, &first, 0.6, 1.0, Phase::PreGrasp, obs).map_err(err)?;
    hold(sim, 0.4, Phase::PreGrasp, obs).map_err(err)?;
    let per = ((cfg.frame_interval_s / sim.dt()).round() as usize).max(1);
    let mut captures = Vec::with_capacity(plan.views.len());
    for (i, v) in plan.views.iter().enumerate() {
        if i > 0 {
            let prev = &plan.views[i - 1].q;
            for k in 1..=per {
                sim.set_arm_targets(&lerp(prev, &v.q, k as f64 / per as f64));
                sim.step().map_err(err)?;
                obs.on_step(sim, Phase::PreGrasp);
            }
        }
        let poses = BodyPoses::from_sim(sim);
        let f = renderer
            .wrist_frame(world, &poses, i as u64)
            .map_err(|e| format!("observe: frame {i}: {e}"))?;
        captures.push(Capture {
            index: i,
            time_s: sim.time_s(),
            image: f.image,
            encoders: sim.encoders(),
            odometry: sim.odometry(),
            truth: f.truth,
            truth_world_from_object: (!sim.objects.is_empty()).then(|| sim.truth_object_pose(0)),
        });
    }
    obs.on_phase_end(sim, Phase::PreGrasp);
    Ok(captures)
}
