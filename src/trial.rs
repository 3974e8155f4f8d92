//! One grasp trial, end to end: build the world from a scene, let it
//! settle, get a grasp from the model source, execute it, judge it. A
//! panic or a NaN inside the physics becomes an error outcome; it never
//! takes the process down.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::Instant;

use crate::body::{SimCamera, SimRobot};
use crate::eval::judge::{Judge, JudgeCriteria};
use crate::eval::oracle::oracle_grasp;
use crate::eval::outcome::{GraspSummary, Outcome};
use crate::planning::grasp_plan::{PlannerConfig, Search};
use crate::planning::Grasp;
use crate::scene::Scene;
use crate::sim::SimWorld;

pub use crate::episode::GraspEdit;

/// Where the grasp comes from.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum ModelSource {
    /// The grasp planner (F1 + F2 + F3) on the true mesh voxelised into the
    /// planner's model type (baseline for the reconstructed model).
    Oracle,
    /// A direct top-down grasp from the true mesh
    /// (no planner; a check of the simulator).
    OracleDirect,
    /// The robot's own model: laser localisation, wrist-camera observation,
    /// sparse + dense reconstruction, then the planner. No ground truth
    /// reaches perception or planning.
    Reconstructed,
}

impl ModelSource {
    /// The name used in outcome records.
    pub fn name(&self) -> &'static str {
        match self {
            ModelSource::Oracle => "oracle",
            ModelSource::OracleDirect => "oracle_direct",
            ModelSource::Reconstructed => "reconstructed",
        }
    }
}

/// Options of one trial.
pub struct TrialOptions<'a> {
    /// Grasp source.
    pub model: ModelSource,
    /// Overrides the scene's seed.
    pub seed: Option<u64>,
    /// Edits the grasp before execution.
    pub grasp_edit: Option<&'a GraspEdit>,
    /// Overrides the grip force, N.
    pub grip_force_n: Option<f64>,
    /// Grasp search of the planner.
    pub planner: Search,
    /// Planner weights and thresholds.
    pub planner_config: PlannerConfig,
    /// Voxel size of the oracle model, m.
    pub voxel_m: f64,
    /// Write report images of the trial into this folder: `tracks.png`
    /// (a wrist frame with its tracks, reconstructed model only),
    /// `model.png` (the model planned on with the best grasps' finger
    /// planes, object hidden) and `lift.png` (an overview at the end).
    pub artifacts: Option<std::path::PathBuf>,
    /// Record the robot's sensors and commands from the end of settling on
    /// into this folder ([`crate::robot::log`]).
    pub record: Option<std::path::PathBuf>,
    /// Most planned candidates tried when IK or the approach fails.
    /// Default 20 (a one-sided reconstructed model often ranks grasps the
    /// arm cannot take first).
    pub max_attempts: usize,
    /// Execute, instead of the planner's best, the candidate at this
    /// quantile of the ranked feasible ones (0 = the best, 1 = the last;
    /// [`crate::episode::start_at_quantile`]): an evaluation of F's
    /// prediction of the lift over grasps of every rank. None: the best.
    pub candidate_quantile: Option<f64>,
}

impl Default for TrialOptions<'_> {
    fn default() -> Self {
        Self {
            model: ModelSource::Oracle,
            seed: None,
            grasp_edit: None,
            grip_force_n: None,
            planner: Search::Hierarchical,
            planner_config: PlannerConfig::default(),
            voxel_m: 0.003,
            artifacts: None,
            record: None,
            max_attempts: 20,
            candidate_quantile: None,
        }
    }
}

/// The executed grasp's record; the levers of the planner's centre of
/// mass `model_com` and of the true one `true_com` (world, m; the judge's)
/// about its closing axis.
fn summary(
    g: &Grasp,
    r: &crate::planning::motion::ExecReport,
    model_com: Option<crate::math::Point3>,
    true_com: &crate::math::Point3,
) -> GraspSummary {
    let p = g.world_from_tcp.translation.vector;
    let a = g.approach();
    let c = g.closing_axis();
    GraspSummary {
        position_m: [p.x, p.y, p.z],
        approach: [a.x, a.y, a.z],
        closing_axis: [c.x, c.y, c.z],
        width_m: g.width_m,
        ik_status: format!("{:?}", r.ik_status).to_lowercase(),
        ik_position_error_m: r.ik_position_error_m,
        ik_orientation_error_rad: r.ik_orientation_error_rad,
        model_lever_m: model_com.and_then(|c| lever_about_closing_axis(g, &c)),
        true_lever_m: lever_about_closing_axis(g, true_com),
    }
}

/// The lever of a centre of mass `com` (world, m) about `g`'s closing axis
/// through its tcp: the horizontal distance from the vertical plane that
/// holds the axis, m. None for a vertical closing axis.
fn lever_about_closing_axis(g: &Grasp, com: &crate::math::Point3) -> Option<f64> {
    let across = crate::math::Vec3::z().cross(&g.closing_axis());
    let n = across.norm();
    (n > 1e-6).then(|| {
        ((com - g.world_from_tcp.translation.vector)
            .coords
            .dot(&across)
            / n)
            .abs()
    })
}

/// Height of the surface the target object stands on, from the scene's
/// KNOWN map under the task's target hint (the table whose footprint
/// holds it, else the floor). Map knowledge, not simulator truth.
pub fn support_height(scene: &Scene) -> Option<f64> {
    scene.task().support_height()
}

/// The known map as the base planner sees it: furniture inflated by the
/// base's circumscribed radius.
pub fn base_map(scene: &Scene) -> crate::planning::base_path::OccupancyGrid {
    scene.task().base_map()
}

/// The planner settings with the scene's approach and lift distances.
pub fn planner_config(cfg: &PlannerConfig, scene: &Scene) -> PlannerConfig {
    crate::episode::planner_config(cfg, &scene.task())
}

/// The oracle model source: the target's TRUE mesh at its TRUE pose now
/// (simulator truth), voxelised into the planner's model type.
pub fn oracle_voxel_model(
    scene: &Scene,
    sim: &SimWorld,
    voxel_m: f64,
    hierarchy: crate::model::HierarchyConfig,
) -> crate::model::VoxelModel {
    crate::eval::oracle_model::oracle_model(
        &scene.objects[0].mesh,
        &sim.truth_object_pose(0),
        voxel_m,
        support_height(scene),
        hierarchy,
    )
}

/// Why a trial broke (its outcome's `error`); a failed grasp is not an
/// error but a judged outcome.
#[derive(Debug, thiserror::Error)]
pub enum TrialError {
    /// The world, the renderer or the settling failed.
    #[error("{0}")]
    Setup(#[from] crate::body::SetupError),
    /// The world could not be built.
    #[error("{0}")]
    Sim(#[from] crate::sim::SimError),
    /// The physics blew up during the episode.
    #[error("{0}")]
    Body(#[from] crate::robot::interface::BodyError),
    /// A setting of the trial is invalid.
    #[error("{0}")]
    Config(String),
    /// The robot log could not be written.
    #[error("record: {0}")]
    Record(#[from] crate::robot::log::LogError),
}

/// Wall time per stage, added up under each name.
struct StageClock(Instant);

impl StageClock {
    /// Adds the time since the last lap to `name` in `out.stage_s`.
    fn lap(&mut self, out: &mut Outcome, name: &str) {
        let dt = self.0.elapsed().as_secs_f64();
        match out.stage_s.iter_mut().find(|(n, _)| n == name) {
            Some(e) => e.1 += dt,
            None => out.stage_s.push((name.to_string(), dt)),
        }
        self.0 = Instant::now();
    }
}

/// The simulated robot of a trial: the judge watches every step.
type TrialRobot = SimRobot<Judge>;

fn run_inner(scene: &Scene, opts: &TrialOptions, out: &mut Outcome) -> Result<(), TrialError> {
    let mut scene = scene.clone();
    if let Some(s) = opts.seed {
        scene.seed = s;
    }
    if let Some(f) = opts.grip_force_n {
        scene.robot.grip_force_n = f;
    }
    let sim = SimWorld::new(&scene)?;
    let judge = Judge::new(0, JudgeCriteria::default());
    // The wrist camera (renderer) is made when first needed (observation,
    // report images).
    let mut robot = SimRobot::new(sim, None, scene.seed, judge);
    let mut clock = StageClock(Instant::now());
    let mut res = episode_in(&scene, opts, &mut robot, out, &mut clock);
    if let Some(Err(e)) = robot.finish_log() {
        res = res.and(Err(TrialError::Record(e)));
    }
    out.sim_steps = robot.sim().steps();
    out.sim_time_s = robot.sim().time_s();
    if let Some(dir) = &opts.artifacts {
        let poses = crate::render::BodyPoses::from_sim(robot.sim());
        let r = camera_in(&scene, &mut robot)
            .map_err(ArtifactError::from)
            .and_then(|c| {
                let cam = crate::sweep::overview_camera(&scene, 640, 480);
                Ok(c.renderer.render(&c.world, &poses, &cam, None)?.image.rgb)
            });
        save_artifact(out, dir, "lift.png", r);
        clock.lap(out, "images");
    }
    res
}

/// A pose as translation (m) then unit quaternion `[x, y, z, w]`.
pub fn pose7(p: &crate::math::Iso3) -> [f64; 7] {
    let t = p.translation.vector;
    let q = p.rotation.into_inner();
    [t.x, t.y, t.z, q.i, q.j, q.k, q.w]
}

/// The plan's record in the outcome.
pub fn plan_summary(
    p: &crate::planning::grasp_plan::Plan,
    model: &crate::model::VoxelModel,
) -> crate::eval::outcome::PlanSummary {
    crate::eval::outcome::PlanSummary {
        search: p.search.name().into(),
        candidates: p.candidates,
        model_digest: model.digest(),
        feasible: p.feasible(),
        rejected: p.rejected.clone(),
        best: p.best().map(|b| crate::eval::outcome::PlanBest {
            f1: b.f1,
            f2: b.f2,
            f3: b.f3.unwrap_or(f64::NAN),
            f4: b.f4,
            f5: b.f5,
            f6: b.f6,
            load_factor: b.load_factor,
            f: b.f.unwrap_or(f64::NAN),
            width_m: b.width_m,
            s: b.s,
            m: b.m,
            squeeze_deg: b.squeeze_deg,
            base: b.base,
            world_from_tcp: pose7(&b.grasp.world_from_tcp),
        }),
        planning_ms: p.planning_ms,
        surface_voxels: model.surface.len(),
        solid_voxels: model.solid.len(),
        centre_of_mass_m: model.centre_of_mass().coords.into(),
        centre_of_mass_error_m: None,
        p1_visited: p.p1_visited,
        ik_checks: p.ik_checks,
        fallbacks: 0,
        base_moved_m: 0.0,
        normal_tolerance_deg: p.normal_tolerance_deg,
        f_values: p.ranked.iter().filter_map(|c| c.f).take(500).collect(),
        executed_rank: None,
        executed_f: None,
        executed_load_factor: None,
        executed_terms: None,
    }
}

/// The episode on a built world: settle, get the model (truth or the
/// robot's own), plan, execute with fallbacks, judge, deliver. Ok with
/// `out.failure` set when a stage fails; Err when the world broke.
fn episode_in(
    scene: &Scene,
    opts: &TrialOptions,
    robot: &mut TrialRobot,
    out: &mut Outcome,
    clock: &mut StageClock,
) -> Result<(), TrialError> {
    robot
        .settle(scene.physics.settle_s)
        .map_err(crate::body::SetupError::Settle)?;
    clock.lap(out, "settle");
    out.target = Some(crate::eval::outcome::TargetTruth::of(
        &scene.objects[0],
        &robot.sim().truth_object_pose(0),
    ));
    let true_com = robot.sim().truth_object_com(0);
    let task = scene.task();
    if let Some(dir) = &opts.record {
        robot.start_log(start_record(dir, scene, &task, opts, robot)?);
    }
    let target = &scene.objects[0];
    // Candidate grasps (with the base pose each needs), best first.
    let mut queue: Vec<crate::episode::Queued> = Vec::new();
    let mut summary_plan: Option<crate::eval::outcome::PlanSummary> = None;
    // The voxel model (world frame) is built once; a re-plan after a base
    // move reuses it.
    let mut voxel_model: Option<crate::model::VoxelModel> = None;
    match opts.model {
        ModelSource::OracleDirect => {
            out.planner = "none".into();
            match oracle_grasp(
                &target.mesh,
                &robot.sim().truth_object_pose(0),
                &scene.robot.model.gripper,
            ) {
                Ok(g) => queue.push(crate::episode::Queued {
                    grasp: g,
                    base: None,
                    f: None,
                    f_lower: None,
                    load_factor: None,
                    terms: None,
                    rank: 0,
                }),
                Err(reason) => {
                    out.failure = Some(format!("plan: {reason}"));
                    return Ok(());
                }
            }
        }
        ModelSource::Oracle | ModelSource::Reconstructed => {
            out.planner = opts.planner.name().into();
            let (built, eye) = if opts.model == ModelSource::Reconstructed {
                match reconstructed_model(scene, &task, robot, opts, out)? {
                    Some(m) => m,
                    None => return Ok(()),
                }
            } else {
                let m = oracle_voxel_model(scene, robot.sim(), opts.voxel_m, Default::default());
                (m, None)
            };
            clock.lap(out, "model");
            let model = voxel_model.insert(built);
            let p =
                crate::episode::plan_grasp(robot, &task, model, &opts.planner_config, opts.planner);
            clock.lap(out, "plan");
            summary_plan = Some(plan_summary(&p, model));
            // Evaluated candidates first, then the ones the bound pruned
            // (fallbacks when execution finds the best unreachable).
            queue = crate::episode::grasp_queue(&p);
            if let Some(dir) = &opts.artifacts {
                let top: Vec<Grasp> = queue.iter().take(3).map(|q| q.grasp).collect();
                let r = camera_in(scene, robot)
                    .map_err(ArtifactError::from)
                    .and_then(|c| {
                        Ok(crate::reconstruction::model_image(
                            scene,
                            &mut c.renderer,
                            &c.world,
                            model,
                            &top,
                            eye,
                        )?)
                    });
                save_artifact(out, dir, "model.png", r);
                clock.lap(out, "images");
            }
            if queue.is_empty() {
                out.plan = summary_plan;
                out.failure = Some(format!(
                    "plan: no feasible grasp among {} candidates (rejected: {})",
                    p.candidates,
                    p.rejected
                        .iter()
                        .map(|(k, v)| format!("{k} {v}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
                return Ok(());
            }
        }
    }
    let ex = crate::episode::execute_queue(
        robot,
        &task,
        voxel_model.as_ref(),
        queue,
        &opts.planner_config,
        opts.planner,
        opts.max_attempts,
        opts.grasp_edit,
        opts.candidate_quantile,
    )?;
    if let Some((g, r)) = &ex.last {
        let model_com = summary_plan
            .as_ref()
            .map(|p| crate::math::Point3::from(p.centre_of_mass_m));
        out.grasp = Some(summary(g, r, model_com, &true_com));
    }
    if let Some(p) = summary_plan.as_mut() {
        p.fallbacks = ex.fallbacks;
        p.base_moved_m = ex.base_moved_m;
        p.planning_ms += ex.replan_ms;
        p.ik_checks += ex.replan_ik_checks;
        p.executed_rank = ex.executed_rank;
        p.executed_f = ex.executed_f;
        p.executed_load_factor = ex.executed_load_factor;
        p.executed_terms = ex.executed_terms;
        p.centre_of_mass_error_m =
            Some((crate::math::Point3::from(p.centre_of_mass_m) - true_com).norm());
    }
    out.plan = summary_plan;
    let Some(executed) = ex.executed else {
        out.failure = ex.failure;
        return Ok(());
    };
    clock.lap(out, "execute");
    let (lift, shake, failure) = robot.monitor.verdict();
    out.lift = lift;
    out.shake = shake;
    out.success = failure.is_none();
    out.failure = failure;
    if let (true, Some(d)) = (out.success, &task.delivery) {
        let support = task.support_height().unwrap_or(0.0);
        let rep =
            crate::planning::deliver::deliver(robot, d, &task.base_map(), &executed, support)?;
        let j = crate::eval::judge::judge_delivery(robot.sim(), &target.mesh, d, rep);
        if !j.delivered {
            out.success = false;
            out.failure = Some(match &j.report.failure {
                Some(f) => f.clone(),
                None => format!(
                    "deliver: the object ended {:.0} mm from the zone centre (radius {:.0} mm), {:.0} mm above its floor",
                    j.distance_m * 1e3,
                    d.zone_radius_m * 1e3,
                    j.height_m * 1e3
                ),
            });
        }
        out.delivery = Some(j);
        clock.lap(out, "deliver");
    }
    Ok(())
}

/// Opens the robot log of a trial in `dir`: the robot's URDF copied in as
/// `robot.urdf`, the task and the brain's settings in the header.
fn start_record(
    dir: &std::path::Path,
    scene: &Scene,
    task: &crate::task::Task,
    opts: &TrialOptions,
    robot: &TrialRobot,
) -> Result<crate::robot::log::LogWriter, crate::robot::log::LogError> {
    use crate::robot::interface::{Clock, JointTrajectoryClient};
    use crate::robot::log::{LogError, LogHeader, LogWriter, FORMAT, VERSION};
    let io = |path: &std::path::Path, reason: String| LogError::Io {
        path: path.to_path_buf(),
        reason,
    };
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e.to_string()))?;
    let urdf = dir.join("robot.urdf");
    std::fs::copy(&scene.robot.model.path, &urdf).map_err(|e| {
        io(
            &urdf,
            format!("copying {}: {e}", scene.robot.model.path.display()),
        )
    })?;
    let brain = crate::replay::BrainRecord {
        voxel_m: opts.voxel_m,
        planner: opts.planner,
        planner_config: opts.planner_config.clone(),
    };
    let header_path = dir.join("log.json");
    let to_json = |what: &str, v: Result<serde_json::Value, serde_json::Error>| {
        v.map_err(|e| io(&header_path, format!("serialising the {what}: {e}")))
    };
    let header = LogHeader {
        format: FORMAT.into(),
        version: VERSION,
        dt_s: robot.dt_s(),
        start_s: robot.time_s(),
        joint_names: robot.joint_names(),
        task: to_json(
            "task",
            serde_json::to_value(task.record(std::path::Path::new("robot.urdf"))),
        )?,
        brain: to_json("brain settings", serde_json::to_value(brain))?,
    };
    LogWriter::create(dir, &header)
}

/// The trial robot's wrist camera, made on first use (the shared GPU,
/// the scene loaded).
fn camera_in<'a>(
    scene: &Scene,
    robot: &'a mut TrialRobot,
) -> Result<&'a mut SimCamera, crate::body::SetupError> {
    robot.camera_or_try_insert(|| SimCamera::new(scene))
}

/// Why a report image of a trial is missing.
#[derive(Debug, thiserror::Error)]
enum ArtifactError {
    /// The wrist camera (renderer) could not be made.
    #[error("{0}")]
    Setup(#[from] crate::body::SetupError),
    /// The frame could not be rendered.
    #[error("{0}")]
    Render(#[from] crate::render::RenderError),
    /// The reconstruction kept no frames to draw.
    #[error("no frames")]
    NoFrames,
    /// The image could not be written.
    #[error("{path}: {reason}")]
    Write {
        path: std::path::PathBuf,
        reason: String,
    },
}

/// Saves one report image of a trial; the file (or why not) goes into
/// `out.artifacts`. Never fails the trial.
fn save_artifact(
    out: &mut Outcome,
    dir: &std::path::Path,
    name: &str,
    img: Result<image::RgbImage, ArtifactError>,
) {
    let p = dir.join(name);
    let write = |path: &std::path::Path, reason: String| ArtifactError::Write {
        path: path.to_path_buf(),
        reason,
    };
    let r = img.and_then(|img| {
        std::fs::create_dir_all(dir).map_err(|e| write(dir, e.to_string()))?;
        img.save(&p).map_err(|e| write(&p, e.to_string()))
    });
    out.artifacts.push(match r {
        Ok(()) => name.to_string(),
        Err(e) => format!("error: {name}: {e}"),
    });
}

/// A reconstructed model and the first camera's estimated centre; None
/// when a stage failed.
type ReconstructedModel = Option<(crate::model::VoxelModel, Option<crate::math::Point3>)>;

/// The reconstructed model source: observe with the wrist camera from
/// where the robot stands, reconstruct (sparse + dense), keep the metrics
/// (evaluated against the truth for the record only) in `out`. Ok(None)
/// with `out.failure` set when a stage fails (`localise`, `observe`,
/// `reconstruct`); Err only when the renderer cannot start. Returns the
/// model, how many of its surface voxels were seen, and the robot's
/// estimate of its first camera centre (for the model image).
fn reconstructed_model(
    scene: &Scene,
    task: &crate::task::Task,
    robot: &mut TrialRobot,
    opts: &TrialOptions,
    out: &mut Outcome,
) -> Result<ReconstructedModel, TrialError> {
    use crate::perception::dense::{DenseStatus, ModelSource};
    use crate::perception::reconstruct::ReconStatus;
    camera_in(scene, robot)?;
    let mut ropts = crate::reconstruction::ReconOptions {
        observation: task.observation,
        silhouette: task.silhouette,
        ..Default::default()
    };
    ropts.dense.voxel_m = opts.voxel_m;
    ropts
        .dense
        .validate()
        .map_err(|e| TrialError::Config(e.to_string()))?;
    let t0 = Instant::now();
    let run = match crate::reconstruction::reconstruct_in(scene, task, robot, &ropts) {
        Ok(r) => r,
        Err(crate::reconstruction::ReconError::Observation(e)) => {
            // Its message names its stage (`localise: ...`, `observe: ...`).
            out.failure = Some(e.to_string());
            return Ok(None);
        }
        Err(e) => {
            out.failure = Some(format!("observe: {e}"));
            return Ok(None);
        }
    };
    out.reconstruction = Some(run.summary(&scene.name, t0.elapsed().as_secs_f64()));
    if let Some(dir) = &opts.artifacts {
        let mid = run.observation.captures.len() / 2;
        let img = run.tracks_image(mid).ok_or(ArtifactError::NoFrames);
        save_artifact(out, dir, "tracks.png", img);
    }
    let eye = run
        .model
        .world_from_cam
        .first()
        .copied()
        .flatten()
        .map(|c| crate::math::Point3::from(c.translation.vector));
    // The visual hull stands in for a photometric model that failed.
    let hull = run
        .dense
        .as_ref()
        .is_some_and(|d| d.source == ModelSource::SilhouetteHull);
    if let (false, ReconStatus::TooFewFeatures(r) | ReconStatus::Diverged(r)) =
        (hull, &run.model.status)
    {
        out.failure = Some(format!("reconstruct: {}: {r}", run.model.status.name()));
        return Ok(None);
    }
    match run.dense {
        Some(d) if d.status == DenseStatus::Ok => Ok(Some((d.model, eye))),
        Some(d) => {
            let why = match d.status {
                DenseStatus::Failed(r) => r,
                DenseStatus::Ok => String::new(),
            };
            out.failure = Some(format!("reconstruct: dense: {why}"));
            Ok(None)
        }
        None => {
            out.failure = Some("reconstruct: no dense model".into());
            Ok(None)
        }
    }
}

/// The stage a failure string belongs to (its prefix): `localise`,
/// `observe`, `reconstruct`, `plan`, `reach`, `execute` (the grasp was
/// executed and judged a failure), `deliver` or `error`.
pub fn failure_stage(failure: &str) -> &'static str {
    for s in [
        "localise",
        "observe",
        "reconstruct",
        "plan",
        "reach",
        "deliver",
        "error",
    ] {
        if failure.starts_with(s) && failure[s.len()..].starts_with(':') {
            return s;
        }
    }
    "execute"
}

/// Runs one trial. Never panics: a panic or a physics blow-up is returned
/// as an outcome with `error` set.
pub fn run_trial(scene: &Scene, opts: &TrialOptions) -> Outcome {
    let t0 = Instant::now();
    let mut out = Outcome {
        scene: scene.name.clone(),
        object: scene
            .objects
            .first()
            .map(|o| o.name.clone())
            .unwrap_or_default(),
        seed: opts.seed.unwrap_or(scene.seed),
        model: opts.model.name().into(),
        ..Default::default()
    };
    let res = catch_unwind(AssertUnwindSafe(|| {
        let mut o = out.clone();
        let r = run_inner(scene, opts, &mut o);
        (o, r)
    }));
    match res {
        Ok((o, Ok(()))) => out = o,
        Ok((o, Err(e))) => {
            out = o;
            out.success = false;
            out.error = Some(e.to_string());
            out.failure = Some(format!("error: {e}"));
        }
        Err(panic) => {
            let msg = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            out.success = false;
            out.error = Some(format!("panic in the simulation: {msg}"));
            out.failure = Some("error: panic in the simulation".into());
        }
    }
    out.failure_stage = out.failure.as_deref().map(|f| failure_stage(f).to_string());
    out.wall_s = t0.elapsed().as_secs_f64();
    out
}

/// Planning on the oracle model of a scene, both searches, for the paper's
/// Fig. 9 comparison (`graspbed plan`).
pub struct PlanComparison {
    /// The model planned on.
    pub model: crate::model::VoxelModel,
    /// Hierarchical search.
    pub hierarchical: crate::planning::grasp_plan::Plan,
    /// Flat search.
    pub flat: crate::planning::grasp_plan::Plan,
}

/// Settles the scene, builds the oracle voxel model and plans with both
/// searches from where the robot stands. The plans' times are the fastest
/// of 7 (hierarchical) and 3 (flat) identical runs.
pub fn compare_planners(
    scene: &Scene,
    voxel_m: f64,
    cfg: &crate::planning::grasp_plan::PlannerConfig,
) -> Result<PlanComparison, crate::body::SetupError> {
    use crate::planning::grasp_plan::{plan, Search};
    let sim = SimWorld::new(scene)?;
    let mut robot = SimRobot::new(sim, None, scene.seed, crate::truth::NoMonitor);
    robot
        .settle(scene.physics.settle_s)
        .map_err(crate::body::SetupError::Settle)?;
    let model = oracle_voxel_model(scene, robot.sim(), voxel_m, Default::default());
    let task = scene.task();
    let map = task.base_map();
    let ctx = crate::episode::robot_context(&mut robot, &task, Some(&map));
    let cfg = crate::episode::planner_config(cfg, &task);
    // Timings are the fastest of a few identical runs (the plans are
    // deterministic; the machines these run on are noisy).
    let fastest = |search: Search, runs: usize| {
        let mut best = plan(&model, &ctx, &cfg, search);
        for _ in 1..runs {
            let p = plan(&model, &ctx, &cfg, search);
            if p.planning_ms < best.planning_ms {
                best = p;
            }
        }
        best
    };
    let hierarchical = fastest(Search::Hierarchical, 7);
    let flat = fastest(Search::Flat, 3);
    Ok(PlanComparison {
        model,
        hierarchical,
        flat,
    })
}
