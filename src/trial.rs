//! One grasp trial, end to end: build the world from a scene, let it
//! settle, get a grasp from the model source, execute it, judge it. A
//! panic or a NaN inside the physics becomes an error outcome; it never
//! takes the process down.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::Instant;

use crate::eval::judge::{Judge, JudgeCriteria};
use crate::eval::oracle::oracle_grasp;
use crate::eval::outcome::{GraspSummary, Outcome};
use crate::planning::grasp_plan::{plan, PlannerConfig, RobotContext, Search};
use crate::planning::motion::{execute_grasp, ExecObserver, Phase};
use crate::planning::Grasp;
use crate::scene::Scene;
use crate::sim::{SimError, SimWorld};

/// Where the grasp comes from.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum ModelSource {
    /// The grasp planner (F1 + F2 + F3) on the true mesh voxelised into the
    /// planner's model type (baseline for the reconstructed model).
    Oracle,
    /// The simulated-world issue's direct top-down grasp from the true mesh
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

/// A hook that changes the planned grasp before execution (tests use it
/// to make deliberately bad grasps).
pub type GraspEdit = dyn Fn(&Grasp) -> Grasp + Sync;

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
    /// Most planned candidates tried when IK or the approach fails.
    /// Default 20 (a one-sided reconstructed model often ranks grasps the
    /// arm cannot take first).
    pub max_attempts: usize,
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
            max_attempts: 20,
        }
    }
}

fn summary(g: &Grasp, r: &crate::planning::motion::ExecReport) -> GraspSummary {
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
    }
}

/// Height of the surface the target object stands on, from the scene's
/// KNOWN map (the table whose footprint holds the object's given position,
/// else the floor). Map knowledge, not simulator truth.
pub fn support_height(scene: &Scene) -> Option<f64> {
    let o = scene.objects.first()?;
    let p = o.world_from_object.translation.vector;
    let mut best: Option<f64> = None;
    for t in &scene.tables {
        let top = t.top_z();
        let probe = crate::math::Point3::new(p.x, p.y, top - 1e-3);
        if t.contains(&probe, 0.0) && top <= p.z + 0.05 {
            best = Some(best.map_or(top, |b: f64| b.max(top)));
        }
    }
    best.or(scene.floor_friction.map(|_| 0.0))
}

/// The known map as the base planner sees it: furniture inflated by the
/// base's circumscribed radius.
pub fn base_map(scene: &Scene) -> crate::planning::base_path::OccupancyGrid {
    let robot = &scene.robot.model;
    let radius = robot.base_half_extents[0].hypot(robot.base_half_extents[1]);
    crate::planning::base_path::OccupancyGrid::from_scene(scene, radius)
}

/// The planner settings with the scene's approach and lift distances.
pub fn planner_config(cfg: &PlannerConfig, scene: &Scene) -> PlannerConfig {
    PlannerConfig {
        approach_m: scene.trial.approach_m,
        lift_m: scene.trial.lift_m,
        ..cfg.clone()
    }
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

/// Scenario set-up, not a robot decision: lets the world settle with the
/// arm holding its pose until the objects are still (0.25 s below 5 mm/s,
/// read from simulator truth) or `max_s` passes.
pub fn settle(sim: &mut SimWorld, max_s: f64, obs: &mut dyn ExecObserver) -> Result<(), SimError> {
    let need = (0.25 / sim.dt()).ceil() as usize;
    let max_steps = (max_s / sim.dt()).ceil() as usize;
    let min_steps = (0.3 / sim.dt()).ceil() as usize;
    let mut still = 0;
    for k in 0..max_steps {
        sim.step()?;
        obs.on_step(sim, Phase::Settle);
        let moving = (0..sim.objects.len()).any(|i| sim.truth_object_speed(i) > 0.005);
        still = if moving { 0 } else { still + 1 };
        if still >= need && k >= min_steps {
            break;
        }
    }
    obs.on_phase_end(sim, Phase::Settle);
    Ok(())
}

fn run_inner(scene: &Scene, opts: &TrialOptions, out: &mut Outcome) -> Result<(), String> {
    let mut scene = scene.clone();
    if let Some(s) = opts.seed {
        scene.seed = s;
    }
    if let Some(f) = opts.grip_force_n {
        scene.robot.grip_force_n = f;
    }
    let mut sim = SimWorld::new(&scene).map_err(|e| e.to_string())?;
    let mut judge = Judge::new(0, JudgeCriteria::default());
    // One renderer per trial, made when first needed (observation, report
    // images).
    let mut renderer: Option<crate::render::Renderer> = None;
    let mut mark = Instant::now();
    // Wall time per stage, added up under each name.
    let mut stage = |out: &mut Outcome, name: &str| {
        let dt = mark.elapsed().as_secs_f64();
        match out.stage_s.iter_mut().find(|(n, _)| n == name) {
            Some(e) => e.1 += dt,
            None => out.stage_s.push((name.to_string(), dt)),
        }
        mark = Instant::now();
    };
    let res = (|| -> Result<(), String> {
        settle(&mut sim, scene.physics.settle_s, &mut judge).map_err(|e| e.to_string())?;
        stage(out, "settle");
        let target = &scene.objects[0];
        // Candidate grasps (with the base pose each needs), best first.
        let mut queue: Vec<(Grasp, Option<[f64; 3]>)> = Vec::new();
        let mut summary_plan: Option<crate::eval::outcome::PlanSummary> = None;
        // The voxel model (world frame) is built once; a re-plan after a
        // base move reuses it.
        let mut voxel_model: Option<crate::model::VoxelModel> = None;
        match opts.model {
            ModelSource::OracleDirect => {
                out.planner = "none".into();
                match oracle_grasp(
                    &target.mesh,
                    &sim.truth_object_pose(0),
                    &scene.robot.model.gripper,
                ) {
                    Ok(g) => queue.push((g, None)),
                    Err(reason) => {
                        out.failure = Some(format!("plan: {reason}"));
                        return Ok(());
                    }
                }
            }
            ModelSource::Oracle | ModelSource::Reconstructed => {
                out.planner = opts.planner.name().into();
                let (built, observed, eye) = if opts.model == ModelSource::Reconstructed {
                    match reconstructed_model(
                        &scene,
                        &mut sim,
                        opts,
                        &mut judge,
                        out,
                        &mut renderer,
                    )? {
                        Some(m) => m,
                        None => return Ok(()),
                    }
                } else {
                    let m = oracle_voxel_model(&scene, &sim, opts.voxel_m, Default::default());
                    let n = m.surface.len();
                    (m, n, None)
                };
                stage(out, "model");
                let model = voxel_model.insert(built);
                let robot = &scene.robot.model;
                let map = base_map(&scene);
                let ctx = RobotContext {
                    model: robot,
                    base: sim.odometry(),
                    q_now: sim.encoders(),
                    map: Some(&map),
                };
                let cfg = planner_config(&opts.planner_config, &scene);
                let p = plan(model, &ctx, &cfg, opts.planner);
                stage(out, "plan");
                summary_plan = Some(crate::eval::outcome::PlanSummary {
                    search: p.search.name().into(),
                    candidates: p.candidates,
                    feasible: p.feasible(),
                    rejected: p.rejected.clone(),
                    best: p.best().map(|b| crate::eval::outcome::PlanBest {
                        f1: b.f1,
                        f2: b.f2,
                        f3: b.f3.unwrap_or(f64::NAN),
                        f: b.f.unwrap_or(f64::NAN),
                        width_m: b.width_m,
                        s: b.s,
                        m: b.m,
                        base: b.base,
                    }),
                    planning_ms: p.planning_ms,
                    surface_voxels: model.surface.len(),
                    solid_voxels: model.solid.len(),
                    p1_visited: p.p1_visited,
                    ik_checks: p.ik_checks,
                    fallbacks: 0,
                    base_moved_m: 0.0,
                    f_values: p.ranked.iter().filter_map(|c| c.f).take(500).collect(),
                });
                // Evaluated candidates first, then the ones the bound pruned
                // (fallbacks when execution finds the best unreachable).
                for c in &p.ranked {
                    let g = if c.flipped {
                        c.grasp.flipped()
                    } else {
                        c.grasp
                    };
                    queue.push((g, c.base));
                }
                if let Some(dir) = &opts.artifacts {
                    let top: Vec<Grasp> = queue.iter().take(3).map(|q| q.0).collect();
                    let r = renderer_in(&mut renderer).and_then(|r| {
                        crate::reconstruction::model_image(&scene, r, model, observed, &top, eye)
                    });
                    save_artifact(out, dir, "model.png", r);
                    stage(out, "images");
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
        let mut fallbacks = 0;
        let mut base_moved = 0.0;
        let mut last_failure = None;
        let mut executed = false;
        let mut executed_grasp: Option<Grasp> = None;
        // The best plan needs the base elsewhere: drive there on the known
        // map, then plan again from where the base really stopped (its
        // odometry), without moving again.
        if let Some(Some(b)) = queue.first().map(|q| q.1) {
            let robot = &scene.robot.model;
            let map = base_map(&scene);
            let start = sim.odometry();
            let goal = crate::math::Pose2 {
                x: b[0],
                y: b[1],
                yaw: b[2],
            };
            match crate::planning::drive::drive_to(
                &mut sim,
                &map,
                goal,
                &Default::default(),
                &mut judge,
            ) {
                Ok(_) => {
                    let end = sim.odometry();
                    base_moved += (end.x - start.x).hypot(end.y - start.y);
                    let model = match voxel_model.take() {
                        Some(m) => m,
                        None => oracle_voxel_model(&scene, &sim, opts.voxel_m, Default::default()),
                    };
                    let ctx = RobotContext {
                        model: robot,
                        base: end,
                        q_now: sim.encoders(),
                        map: None,
                    };
                    let cfg = planner_config(&opts.planner_config, &scene);
                    let p = plan(&model, &ctx, &cfg, opts.planner);
                    if let Some(s) = summary_plan.as_mut() {
                        s.planning_ms += p.planning_ms;
                        s.ik_checks += p.ik_checks;
                    }
                    queue = p
                        .ranked
                        .iter()
                        .map(|c| {
                            (
                                if c.flipped {
                                    c.grasp.flipped()
                                } else {
                                    c.grasp
                                },
                                None,
                            )
                        })
                        .collect();
                    if queue.is_empty() {
                        last_failure = Some(
                            "reach: no reachable grasp from where the base stopped".to_string(),
                        );
                    }
                }
                Err(reason) => {
                    // The base cannot get there: fall back on the grasps
                    // reachable from where it stands.
                    last_failure = Some(format!("reach: drive: {reason}"));
                    queue.retain(|q| q.1.is_none());
                    fallbacks += 1;
                }
            }
        }
        for (grasp, _) in queue.into_iter().take(opts.max_attempts.max(1)) {
            let grasp = match opts.grasp_edit {
                Some(f) => f(&grasp),
                None => grasp,
            };
            let report = execute_grasp(&mut sim, &grasp, &scene.trial, &mut judge)
                .map_err(|e| e.to_string())?;
            out.grasp = Some(summary(&grasp, &report));
            if let Some(r) = &report.reach_failure {
                fallbacks += 1;
                last_failure = Some(format!("reach: {}: {}", r.stage, r.reason));
                continue;
            }
            executed = true;
            executed_grasp = Some(grasp);
            break;
        }
        if let Some(p) = summary_plan.as_mut() {
            p.fallbacks = fallbacks;
            p.base_moved_m = base_moved;
        }
        out.plan = summary_plan;
        if !executed {
            out.failure = last_failure;
            return Ok(());
        }
        stage(out, "execute");
        let (lift, shake, failure) = judge.verdict();
        out.lift = lift;
        out.shake = shake;
        out.success = failure.is_none();
        out.failure = failure;
        if let (true, Some(d), Some(g)) = (out.success, &scene.delivery, executed_grasp) {
            let map = base_map(&scene);
            let support = support_height(&scene).unwrap_or(0.0);
            let rep = crate::planning::deliver::deliver(
                &mut sim,
                d,
                &map,
                &g,
                support,
                &mut crate::planning::motion::NoObserver,
            )
            .map_err(|e| e.to_string())?;
            let j = crate::eval::judge::judge_delivery(&sim, &scene.objects[0].mesh, d, rep);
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
            stage(out, "deliver");
        }
        Ok(())
    })();
    out.sim_steps = sim.steps();
    out.sim_time_s = sim.time_s();
    if let Some(dir) = &opts.artifacts {
        let r = renderer_in(&mut renderer).and_then(|r| {
            let world = r.load_scene(&scene).map_err(|e| e.to_string())?;
            let cam = crate::render::sweep::overview_camera(&scene, 640, 480);
            r.render(
                &world,
                &crate::render::BodyPoses::from_sim(&sim),
                &cam,
                None,
            )
            .map(|f| f.image.rgb)
            .map_err(|e| e.to_string())
        });
        save_artifact(out, dir, "lift.png", r);
        stage(out, "images");
    }
    res
}

/// The trial's renderer, made on first use (on the shared GPU).
fn renderer_in(
    slot: &mut Option<crate::render::Renderer>,
) -> Result<&mut crate::render::Renderer, String> {
    if slot.is_none() {
        *slot = Some(crate::render::Renderer::shared().map_err(|e| e.to_string())?);
    }
    slot.as_mut().ok_or_else(|| "no renderer".to_string())
}

/// Saves one report image of a trial; the file (or why not) goes into
/// `out.artifacts`. Never fails the trial.
fn save_artifact(
    out: &mut Outcome,
    dir: &std::path::Path,
    name: &str,
    img: Result<image::RgbImage, String>,
) {
    let p = dir.join(name);
    let r = img.and_then(|img| {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        img.save(&p).map_err(|e| format!("{}: {e}", p.display()))
    });
    out.artifacts.push(match r {
        Ok(()) => name.to_string(),
        Err(e) => format!("error: {name}: {e}"),
    });
}

/// A reconstructed model, its seen surface voxels, the first camera's
/// estimated centre; None when a stage failed.
type ReconstructedModel = Option<(crate::model::VoxelModel, usize, Option<crate::math::Point3>)>;

/// The reconstructed model source: observe with the wrist camera from
/// where the robot stands, reconstruct (sparse + dense), keep the metrics
/// (evaluated against the truth for the record only) in `out`. Ok(None)
/// with `out.failure` set when a stage fails (`localise`, `observe`,
/// `reconstruct`); Err only when the renderer cannot start. Returns the
/// model, how many of its surface voxels were seen, and the robot's
/// estimate of its first camera centre (for the model image).
fn reconstructed_model(
    scene: &Scene,
    sim: &mut SimWorld,
    opts: &TrialOptions,
    judge: &mut Judge,
    out: &mut Outcome,
    renderer: &mut Option<crate::render::Renderer>,
) -> Result<ReconstructedModel, String> {
    use crate::perception::dense::DenseStatus;
    use crate::perception::reconstruct::ReconStatus;
    let renderer = renderer_in(renderer)?;
    let mut ropts = crate::reconstruction::ReconOptions {
        observation: scene.observation,
        ..Default::default()
    };
    ropts.dense.voxel_m = opts.voxel_m;
    ropts.dense.validate()?;
    let t0 = Instant::now();
    let run = match crate::reconstruction::reconstruct_in(scene, sim, renderer, &ropts, judge) {
        Ok(r) => r,
        Err(e) => {
            out.failure = Some(if e.starts_with("localise:") || e.starts_with("observe:") {
                e
            } else {
                format!("observe: {e}")
            });
            return Ok(None);
        }
    };
    out.reconstruction = Some(run.summary(&scene.name, t0.elapsed().as_secs_f64()));
    if let Some(dir) = &opts.artifacts {
        let mid = run.observation.captures.len() / 2;
        let img = run.tracks_image(mid).ok_or_else(|| "no frames".to_string());
        save_artifact(out, dir, "tracks.png", img);
    }
    let eye = run
        .model
        .world_from_cam
        .first()
        .copied()
        .flatten()
        .map(|c| crate::math::Point3::from(c.translation.vector));
    if let ReconStatus::TooFewFeatures(r) | ReconStatus::Diverged(r) = &run.model.status {
        out.failure = Some(format!("reconstruct: {}: {r}", run.model.status.name()));
        return Ok(None);
    }
    match run.dense {
        Some(d) if d.status == DenseStatus::Ok => Ok(Some((d.model, d.observed_surface, eye))),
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
            out.error = Some(e.clone());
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
) -> Result<PlanComparison, String> {
    use crate::planning::grasp_plan::{plan, RobotContext, Search};
    let mut sim = SimWorld::new(scene).map_err(|e| e.to_string())?;
    settle(
        &mut sim,
        scene.physics.settle_s,
        &mut crate::planning::motion::NoObserver,
    )
    .map_err(|e| e.to_string())?;
    let model = oracle_voxel_model(scene, &sim, voxel_m, Default::default());
    let robot = &scene.robot.model;
    let map = base_map(scene);
    let ctx = RobotContext {
        model: robot,
        base: sim.odometry(),
        q_now: sim.encoders(),
        map: Some(&map),
    };
    let cfg = planner_config(cfg, scene);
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
