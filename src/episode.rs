//! The brain's episode: what the robot does on its own, given a
//! [`Task`] and a [`Robot`]. Localise the target near the hint, observe
//! it from one or more stations, reconstruct it (sparse, then dense), plan
//! a grasp on a voxel model, drive the base if the plan needs it, and
//! execute the grasp with fallbacks. Nothing here reads ground truth: the
//! world side ([`crate::trial`], [`crate::reconstruction`]) evaluates and
//! judges what comes out.
//!
//! Layer: episode (imports the brain's layers: math, map, mesh, model,
//! robot, perception, planning, task).

use rayon::prelude::*;
use std::time::Instant;

use crate::math::{Iso3, Pose2};
use crate::model::VoxelModel;
use crate::perception::dense::{
    dense, DenseConfig, DenseInput, DenseModel, DenseStatus, ModelSource,
};
use crate::perception::klt::KltConfig;
use crate::perception::observe::{observe, observe_aimed, Observation, ObservationError};
use crate::perception::occupancy::{silhouettes, SilhouetteRun};
use crate::perception::reconstruct::{
    input_from_observation, own_camera_pose, reconstruct, track_observation, ReconStatus,
    ReconstructConfig, SparseModel, Tracked,
};
use crate::perception::silhouette::{SilhouetteConfig, SurfaceClasses, TargetColumn};
use crate::planning::grasp_plan::{plan, Plan, PlannerConfig, RobotContext, Search};
use crate::planning::motion::{execute_grasp, ExecReport, KeepClear};
use crate::planning::observe::ObservationConfig;
use crate::planning::Grasp;
use crate::robot::interface::{BodyError, Robot};
use crate::task::Task;

/// Settings of the perception job.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ReconOptions {
    /// The observation path.
    pub observation: ObservationConfig,
    /// The tracker.
    pub klt: KltConfig,
    /// Half the side of the feature window around the target, px.
    /// 0 means the default 140.
    pub window_half_px: f64,
    /// The reconstruction.
    pub reconstruct: ReconstructConfig,
    /// The dense stage.
    pub dense: DenseConfig,
    /// Skip the dense stage (sparse only).
    pub sparse_only: bool,
    /// The silhouettes, the occupancy grid and the visual hull.
    pub silhouette: SilhouetteConfig,
}

impl ReconOptions {
    /// Half the side of the feature window, px (`window_half_px`, or 140).
    pub fn window_half(&self) -> f64 {
        if self.window_half_px > 0.0 {
            self.window_half_px
        } else {
            140.0
        }
    }
}

/// A further station whose cameras lie farther than this (RMS) from the
/// arm's own FK camera path is not merged, mm: its reconstruction diverged
/// (with the default 2 mm kinematic prior, good sequences stay within a few
/// mm).
pub const STATION_FK_RMS_MAX_MM: f64 = 10.0;

/// RMS distance of a sparse model's camera centres from the robot's own
/// FK camera centres over the frames that have both, mm (None: fewer than
/// three). Robot-side: both come from the robot's sensors, so a station
/// can be checked without the truth.
pub fn fk_consistency_mm(model: &SparseModel, own: &[Option<Iso3>]) -> Option<f64> {
    let d: Vec<f64> = model
        .world_from_cam
        .iter()
        .zip(own)
        .filter_map(|(m, o)| {
            Some((m.as_ref()?.translation.vector - o.as_ref()?.translation.vector).norm_squared())
        })
        .collect();
    (d.len() >= 3).then(|| (d.iter().sum::<f64>() / d.len() as f64).sqrt() * 1e3)
}

/// One further observation station (see [`ObservationConfig::stations`]):
/// where the base went and what it saw there, reconstructed on its own.
pub struct Station {
    /// The pose the base drove to (odometry frame = world frame).
    pub goal: Pose2,
    /// Its frames and the laser's answer there.
    pub observation: Observation,
    /// Its tracks.
    pub tracked: Tracked,
    /// Its sparse model (world frame, from the robot's own camera poses).
    pub model: SparseModel,
    /// First frame of its sequence in the dense stage's merged frames
    /// (None: not merged: its sparse reconstruction failed, or its cameras
    /// left the arm's FK path by more than [`STATION_FK_RMS_MAX_MM`]).
    pub merged_from: Option<usize>,
    /// Simulated time driving there (arm stowed, drive), s.
    pub drive_sim_s: f64,
    /// RMS distance of its reconstructed camera centres from the arm's own
    /// FK camera centres, mm, see [`fk_consistency_mm`].
    pub fk_rms_mm: Option<f64>,
    /// The surface voxels of the hull it was expected to see from a new
    /// direction, when next-best view chose it.
    pub nbv_gain: Option<usize>,
}

/// What perception made of the object (no truth in it).
pub struct Perceived {
    /// The first station's frames and the laser's answer.
    pub observation: Observation,
    /// Its tracks.
    pub tracked: Tracked,
    /// Its sparse model.
    pub model: SparseModel,
    /// The planner's model: the photometric dense model, or the visual
    /// hull when that failed and [`SilhouetteConfig::hull_fallback`] is on
    /// (see [`DenseModel::source`]); None: sparse only, or no model.
    pub dense: Option<DenseModel>,
    /// Why the photometric model failed, when the hull stands in for it
    /// (`too_few_features: ...`, `dense: ...`, `incomplete: ...`).
    pub photometric_failure: Option<String>,
    /// The photometric model's solid volume over the visual hull's (both
    /// built: see [`SilhouetteConfig::min_photometric_share`]).
    pub photometric_hull_share: Option<f64>,
    /// The silhouettes, the occupancy grid and the hull (None: off, or no
    /// support height or background to learn).
    pub silhouettes: Option<SilhouetteRun>,
    /// The first station's camera centres against the arm's own FK path,
    /// RMS mm ([`fk_consistency_mm`]).
    pub fk_rms_mm: Option<f64>,
    /// The further stations observed (empty with one station).
    pub stations: Vec<Station>,
    /// Stations that could not be observed: which, and why.
    pub station_failures: Vec<String>,
    /// Observation (moving the arm and base, capturing; all stations), s.
    pub observe_s: f64,
    /// Tracking + reconstruction, s.
    pub perception_s: f64,
    /// Where the fixed further stations aimed and the silhouettes' column
    /// was centred, world x, y, m: the centre of the object's body in the
    /// first station's visual hull ([`SilhouetteConfig::recentre`]), else
    /// the first station's aim, or, aimed at the hint, the median of the
    /// sparse points above the support.
    pub centre_xy: Option<[f64; 2]>,
}

/// Observes the task's target from where the robot stands (and from the
/// further stations of `opts.observation`), tracks and reconstructs it.
/// Errors name the stage (`localise:`, `observe:`); a reconstruction that
/// fails returns its status in the model instead.
pub fn perceive(
    robot: &mut dyn Robot,
    task: &Task,
    opts: &ReconOptions,
) -> Result<Perceived, ObservationError> {
    let t0 = Instant::now();
    let furniture = &task.map.furniture;
    let observation = observe(robot, task.target_hint_xy, furniture, &opts.observation)?;
    let mut observe_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let model_r = robot.model().clone();
    let half = opts.window_half();
    let tracked = track_observation(&observation, &model_r, &opts.klt, half);
    let Some(input) = input_from_observation(&observation, &model_r, &tracked.tracker.tracks)
    else {
        return Err(ObservationError::NoFrames);
    };
    let model = reconstruct(&input, &opts.reconstruct);
    let fk_rms_mm = fk_consistency_mm(&model, &input.own_cams);
    let mut perception_s = t1.elapsed().as_secs_f64();
    // Aimed at the hint, the further stations aim at what the first one
    // reconstructed above the support instead.
    let aimed = match observation.aim {
        crate::perception::observe::AimSource::Laser
        | crate::perception::observe::AimSource::Camera => observation.target_xy,
        crate::perception::observe::AimSource::Hint => {
            centre_above(&model, task.support_height()).unwrap_or(observation.target_xy)
        }
    };
    // Re-centred on the first station's hull for the fixed stations only:
    // re-centred, the next-best view chose stations across the table from
    // which the planner placed the base nowhere it reached a grasp (4 of
    // the unknown suite's 128 reconstructed trials and the texture-less
    // paper bottle, seed 2, failed at the reach).
    let nbv = chooses_next_best_view(&opts.observation, model.status == ReconStatus::Ok);
    let body = (opts.silhouette.recentre && opts.observation.stations > 1 && !nbv)
        .then(|| {
            let t = Instant::now();
            let body = recentre_on_hull(&model_r, &observation, task, opts, aimed);
            perception_s += t.elapsed().as_secs_f64();
            body
        })
        .flatten();
    let k = observation.captures.first().map(|c| c.image.intrinsics);
    let framed = match (body, k) {
        (Some(b), Some(k)) => framed_options(opts, &k, b.radius_m),
        _ => *opts,
    };
    let found = body.map_or(aimed, |b| b.centre_xy);
    let mut stations = Vec::new();
    let mut station_failures = Vec::new();
    // The further stations observe even when the first station's tracks
    // failed: the silhouettes need every view.
    if opts.observation.stations > 1 {
        let start = observation
            .captures
            .first()
            .map_or_else(|| robot.current_pose(), |c| c.odometry);
        let times = further_stations(
            robot,
            task,
            &framed,
            &observation,
            model.status == ReconStatus::Ok,
            start,
            found,
            body.map(|b| b.centre_xy),
            &mut stations,
            &mut station_failures,
        );
        observe_s += times.0;
        perception_s += times.1;
    }
    let t1 = Instant::now();
    let dense_model = (model.status == ReconStatus::Ok && !opts.sparse_only).then(|| {
        merged_dense(
            &observation,
            &model,
            &mut stations,
            task.support_height(),
            Some(found),
            &opts.dense,
        )
    });
    let column = TargetColumn {
        centre_xy: found,
        support_z: task.support_height().unwrap_or(f64::NAN),
    };
    let sil = (opts.silhouette.enabled && column.support_z.is_finite())
        .then(|| {
            let own = own_frames(&model_r, &observation, &stations);
            let k = observation.captures.first()?.image.intrinsics;
            let seen = dense_model
                .as_ref()
                .filter(|d| d.status == DenseStatus::Ok && d.source == ModelSource::Photometric)
                .map(|d| d.seen_rays())
                .unwrap_or_default();
            carve_silhouettes(
                &own,
                &k,
                &column,
                task,
                opts.dense.hierarchy,
                opts.dense.voxel_m,
                &opts.silhouette,
                &seen,
            )
        })
        .flatten();
    let (dense_model, photometric_failure, photometric_hull_share) =
        planner_model(&model.status, dense_model, sil.as_ref(), opts);
    perception_s += t1.elapsed().as_secs_f64();
    Ok(Perceived {
        observation,
        tracked,
        model,
        dense: dense_model,
        photometric_failure,
        photometric_hull_share,
        silhouettes: sil,
        fk_rms_mm,
        stations,
        station_failures,
        observe_s,
        perception_s,
        centre_xy: Some(found),
    })
}

/// Largest angle between a closure voxel's normal and the visual hull's
/// there for the hull to confirm it ([`VoxelModel::confirm_closure`]),
/// degrees.
const HULL_CONFIRM_MAX_ANGLE_DEG: f64 = 45.0;

/// The planner's model from the photometric one and the silhouettes:
/// the hull stands in when the photometric model failed or holds less
/// than [`SilhouetteConfig::min_photometric_share`] of the hull's volume
/// (it saw too little of the object); a photometric model that is kept
/// gets the hull's parts it lacks as keep-out points
/// ([`crate::perception::occupancy::Occupancy::keep_out`]).
/// Returns the model, why the photometric one was not used, and the
/// photometric solid's share of the hull's volume.
fn planner_model(
    status: &ReconStatus,
    dense_model: Option<DenseModel>,
    sil: Option<&SilhouetteRun>,
    opts: &ReconOptions,
) -> (Option<DenseModel>, Option<String>, Option<f64>) {
    let cfg = &opts.silhouette;
    let hull = sil.and_then(|s| s.hull.as_ref());
    let photometric = dense_model
        .as_ref()
        .filter(|d| d.status == DenseStatus::Ok && d.source == ModelSource::Photometric);
    let share = photometric.zip(hull).map(|(d, h)| {
        let vol = |m: &VoxelModel| m.solid.len() as f64 * m.voxel_m.powi(3);
        vol(&d.model) / vol(h).max(f64::MIN_POSITIVE)
    });
    let failure = match (status, &dense_model) {
        (ReconStatus::TooFewFeatures(r) | ReconStatus::Diverged(r), _) => {
            Some(format!("{}: {r}", status.name()))
        }
        (
            _,
            Some(DenseModel {
                status: DenseStatus::Failed(r),
                ..
            }),
        ) => Some(format!("dense: {r}")),
        _ if photometric.is_none() => Some("no dense model".into()),
        _ => share.filter(|&s| s < cfg.min_photometric_share).map(|s| {
            format!(
                "incomplete: the photometric solid is {:.0} % of the visual hull's volume (< {:.0} %)",
                100.0 * s,
                100.0 * cfg.min_photometric_share
            )
        }),
    };
    if let (Some(why), true, false, Some(hull)) =
        (&failure, cfg.hull_fallback, opts.sparse_only, hull)
    {
        return (
            Some(DenseModel::from_hull(hull.clone())),
            Some(why.clone()),
            share,
        );
    }
    let mut dense_model = dense_model;
    let photometric = dense_model
        .as_mut()
        .filter(|d| d.source == ModelSource::Photometric && d.status == DenseStatus::Ok);
    if let (Some(d), Some(s), Some(h)) = (photometric, sil, hull) {
        let n = d
            .model
            .confirm_closure(&h.surface, cfg.hull_confirm_m, HULL_CONFIRM_MAX_ANGLE_DEG);
        d.report.hull_confirmed_voxels = n;
        d.report.closure_voxels = d.report.closure_voxels.saturating_sub(n);
        let pinned: Vec<bool> = s
            .hull_bounds_m
            .iter()
            .map(|b| *b <= cfg.hull_seen_bound_m)
            .collect();
        if share.is_some_and(|s| s >= cfg.hull_fuse_min_share) {
            let fused = d.model.fuse_hull(h, cfg.hull_fuse_m, &pinned);
            d.report.hull_fused_voxels = fused.joined;
            d.report.hull_seen_voxels = fused.joined_seen;
            d.report.closure_voxels = d.model.surface.len() - d.model.observed_count();
        } else if cfg.hull_join_pinned {
            let n = d.model.join_pinned(h, cfg.hull_fuse_m, &pinned);
            d.report.hull_fused_voxels = n;
            d.report.hull_seen_voxels = n;
        }
        if cfg.keep_out {
            d.model.keep_out = s
                .occupancy
                .keep_out(&h.solid, &d.model, cfg.keep_out_margin_m);
        }
        if cfg.hull_mass {
            d.model.join_mass(h);
        }
    }
    (dense_model, None, share)
}

/// How far from the first station's aim the visual hull's body must
/// reach for [`recentre_on_hull`] to take it as the object's, m: the
/// laser's aim lies on the object's near surface, a camera's on its
/// footprint.
const RECENTRE_REACH_M: f64 = 0.03;

/// The largest shift [`recentre_on_hull`] makes, m: every bundled and
/// generated object lies within 0.10 m of its centre
/// ([`SilhouetteConfig::exclusion_radius_m`]), so a point on it does too.
const RECENTRE_MAX_SHIFT_M: f64 = 0.10;

/// The centre (world x, y, m) of the object's body in the visual hull
/// carved from the first station's frames about `aimed` (cells of
/// `nbv_voxel_m`, every `nbv_carve_every`-th frame, as the next-best view
/// chooses by): the midpoint of the 2nd and 98th percentiles in x and in
/// y of the solid voxels connected to the one nearest the aim
/// ([`VoxelModel::solid_component_at`]). The laser's cluster lies on the
/// object's near side: on the heavy suite's 16 tool trials (168-184 mm
/// long, low) the aim lay 11-78 mm from the tool's centre, this centre
/// 9-35 mm. None without a hull, without a body within
/// [`RECENTRE_REACH_M`] of the aim, when the body's radius (the 98th
/// percentile of its cells' horizontal distances from its centre) exceeds
/// [`SilhouetteConfig::exclusion_radius_m`], or when the centre lies
/// farther than [`RECENTRE_MAX_SHIFT_M`] from the aim.
fn recentre_on_hull(
    model_r: &crate::robot::RobotModel,
    first: &Observation,
    task: &Task,
    opts: &ReconOptions,
    aimed: [f64; 2],
) -> Option<HullBody> {
    let support_z = task.support_height()?;
    let k = first.captures.first()?.image.intrinsics;
    let frames = own_frames(model_r, first, &[]);
    let column = TargetColumn {
        centre_xy: aimed,
        support_z,
    };
    let hull = choosing_hull(&frames, &k, &column, task, opts)?;
    let body = hull.solid_component_at(aimed, RECENTRE_REACH_M);
    if body.is_empty() {
        return None;
    }
    let (mut xs, mut ys): (Vec<f64>, Vec<f64>) = body
        .iter()
        .map(|i| {
            let p = hull.centre(*i);
            (p.x, p.y)
        })
        .unzip();
    use crate::math::quantile;
    let c = [&mut xs, &mut ys].map(|v| 0.5 * (quantile(v, 0.02) + quantile(v, 0.98)));
    let mut r: Vec<f64> = body
        .iter()
        .map(|i| {
            let p = hull.centre(*i);
            (p.x - c[0]).hypot(p.y - c[1])
        })
        .collect();
    let radius_m = quantile(&mut r, 0.98);
    // A body wider than the column no object reaches past is the hull's
    // failure to carve (measured: tool_11 at its scene's pose, the first
    // station's hull filled the grid, radius 0.17 m), not the object.
    let fits = radius_m <= opts.silhouette.exclusion_radius_m;
    (fits && (c[0] - aimed[0]).hypot(c[1] - aimed[1]) <= RECENTRE_MAX_SHIFT_M).then_some(HullBody {
        centre_xy: c,
        radius_m,
    })
}

/// The object's body in the first station's visual hull
/// ([`recentre_on_hull`]).
#[derive(Clone, Copy, Debug)]
struct HullBody {
    /// The centre of its footprint, world x, y (m).
    centre_xy: [f64; 2],
    /// The 98th percentile of its cells' horizontal distances from there, m.
    radius_m: f64,
}

/// The widest half-angle of the view the further stations keep an object
/// in, as a share of the camera's narrower half field of view.
const FRAMING_SHARE: f64 = 0.8;

/// The farthest the further stations stand the camera off, m: the search
/// view's distance ([`crate::perception::observe`]), which the bundled arm
/// reaches.
const FRAMING_MAX_STANDOFF_M: f64 = 0.32;

/// `opts` for the further stations, framed for an object of horizontal
/// `radius_m` (m) seen through `k`: the camera stands off far enough that
/// the object fills at most [`FRAMING_SHARE`] of the narrower half field
/// of view (never nearer than `observation.standoff_m`, never farther than
/// [`FRAMING_MAX_STANDOFF_M`]), and the feature window (`window_half_px`)
/// grows to hold the object at that distance (never beyond the image's
/// half height).
fn framed_options(opts: &ReconOptions, k: &crate::math::Intrinsics, radius_m: f64) -> ReconOptions {
    let half_fov = (k.cx / k.fx).atan().min((k.cy / k.fy).atan());
    let base = opts.observation.standoff_m;
    let standoff =
        (radius_m / (FRAMING_SHARE * half_fov).tan()).clamp(base, FRAMING_MAX_STANDOFF_M.max(base));
    let window = (1.15 * k.fx.min(k.fy) * radius_m / standoff)
        .clamp(opts.window_half(), k.cy.min(k.cx).max(opts.window_half()));
    ReconOptions {
        observation: ObservationConfig {
            standoff_m: standoff,
            ..opts.observation
        },
        window_half_px: window,
        ..*opts
    }
}

/// The median x, y (world, m) of the sparse points above the support
/// (`support_z` + 3 mm); None with fewer than 10 of them.
fn centre_above(model: &SparseModel, support_z: Option<f64>) -> Option<[f64; 2]> {
    let floor = support_z.unwrap_or(f64::NEG_INFINITY) + 0.003;
    let (mut xs, mut ys): (Vec<f64>, Vec<f64>) = model
        .points
        .iter()
        .filter(|p| p.position.z > floor)
        .map(|p| (p.position.x, p.position.y))
        .unzip();
    if xs.len() < 10 {
        return None;
    }
    Some([crate::math::median(&mut xs), crate::math::median(&mut ys)])
}

/// Whether the further stations are chosen by next-best view
/// ([`ObservationConfig::station_choice`]; `first_tracked`: the first
/// station's sparse model is Ok).
fn chooses_next_best_view(cfg: &ObservationConfig, first_tracked: bool) -> bool {
    use crate::planning::observe::StationChoice;
    match cfg.station_choice {
        StationChoice::Fixed => false,
        StationChoice::NextBestView => true,
        StationChoice::Auto => !first_tracked,
    }
}

/// The further stations: stow the arm, drive, observe and reconstruct
/// again at each: the fixed ones of [`ObservationConfig::station_poses`],
/// or each chosen by [`next_best_stations`] (see
/// [`ObservationConfig::station_choice`]; `first_tracked`: the first
/// station's sparse model is Ok). The fixed stations aim at `aim` where
/// given (the first station's hull's centre, [`recentre_on_hull`]), else
/// each at its own laser cluster, as the next-best-view ones do.
/// Returns (observation s, perception s).
#[allow(clippy::too_many_arguments)]
fn further_stations(
    robot: &mut dyn Robot,
    task: &Task,
    opts: &ReconOptions,
    first: &Observation,
    first_tracked: bool,
    start: Pose2,
    centre: [f64; 2],
    aim: Option<[f64; 2]>,
    stations: &mut Vec<Station>,
    failures: &mut Vec<String>,
) -> (f64, f64) {
    if chooses_next_best_view(&opts.observation, first_tracked) {
        if let Some(times) =
            next_best_stations(robot, task, opts, first, start, centre, stations, failures)
        {
            return times;
        }
    }
    let (mut observe_s, mut perception_s) = (0.0, 0.0);
    let map = task.base_map();
    let free = |x: f64, y: f64| map.is_free_at(x, y);
    for (k, goal) in opts
        .observation
        .station_poses(start, centre, &free)
        .into_iter()
        .enumerate()
        .skip(1)
    {
        let Some(goal) = goal else {
            failures.push(format!(
                "station {k}: no free place for the base within {:.0} mm behind its pose {:+.0} deg about the object",
                opts.observation.station_backoff_m * 1e3,
                opts.observation.station_azimuth_deg(k)
            ));
            continue;
        };
        match visit_station(
            robot,
            task,
            opts,
            &map,
            goal,
            aim,
            &mut observe_s,
            &mut perception_s,
        ) {
            Ok(st) => stations.push(st),
            Err(e) => failures.push(format!("station {k}: {e}")),
        }
    }
    (observe_s, perception_s)
}

/// Stows the arm, drives to `goal` on the base's `map`, observes and
/// reconstructs there; the wall times are added to `observe_s` and
/// `perception_s`. Errors say which stage failed (`drive: ...`,
/// `observe: ...`).
#[allow(clippy::too_many_arguments)]
fn visit_station(
    robot: &mut dyn Robot,
    task: &Task,
    opts: &ReconOptions,
    map: &crate::planning::base_path::OccupancyGrid,
    goal: Pose2,
    aim_xy: Option<[f64; 2]>,
    observe_s: &mut f64,
    perception_s: &mut f64,
) -> Result<Station, String> {
    let model_r = robot.model().clone();
    let t = Instant::now();
    let sim_t0 = robot.time_s();
    let drove = crate::planning::motion::stow(robot)
        .map_err(crate::planning::drive::DriveError::from)
        .and_then(|_| {
            crate::planning::drive::drive_to(robot, map, goal, &Default::default()).map(|_| ())
        });
    if let Err(e) = drove {
        *observe_s += t.elapsed().as_secs_f64();
        return Err(format!("drive: {e}"));
    }
    let drive_sim_s = robot.time_s() - sim_t0;
    let obs = observe_aimed(
        robot,
        task.target_hint_xy,
        &task.map.furniture,
        &opts.observation,
        aim_xy,
    );
    *observe_s += t.elapsed().as_secs_f64();
    let obs = obs.map_err(|e| e.to_string())?;
    let t = Instant::now();
    let tracked = track_observation(&obs, &model_r, &opts.klt, opts.window_half());
    let Some(input) = input_from_observation(&obs, &model_r, &tracked.tracker.tracks) else {
        return Err("observe: no frames captured".into());
    };
    let m = reconstruct(&input, &opts.reconstruct);
    let fk_rms_mm = fk_consistency_mm(&m, &input.own_cams);
    *perception_s += t.elapsed().as_secs_f64();
    Ok(Station {
        goal,
        observation: obs,
        tracked,
        model: m,
        merged_from: None,
        drive_sim_s,
        fk_rms_mm,
        nbv_gain: None,
    })
}

/// [`silhouettes`] of `frames` about `column`, the background learnt per
/// surface of the task's known map, the grid's cells `voxel_m` (m) on a
/// side, the hull's voxel groups by `hierarchy`.
#[allow(clippy::too_many_arguments)]
fn carve_silhouettes(
    frames: &[(&image::RgbImage, Iso3)],
    k: &crate::math::Intrinsics,
    column: &TargetColumn,
    task: &Task,
    hierarchy: crate::model::HierarchyConfig,
    voxel_m: f64,
    sil: &SilhouetteConfig,
    seen: &[crate::perception::dense::SeenRay],
) -> Option<SilhouetteRun> {
    let classes = SurfaceClasses::new(&task.map.furniture, task.map.floor);
    silhouettes(frames, k, column, &classes, voxel_m, hierarchy, sil, seen)
}

/// The visual hull the next-best view chooses by (and the first station
/// re-centres on), coarser than the planner's: [`carve_silhouettes`] of `frames` about `column` in
/// cells of `nbv_voxel_m`, every `nbv_carve_every`-th frame, without the
/// photometric stage's rays. None without a hull.
fn choosing_hull(
    frames: &[(&image::RgbImage, Iso3)],
    k: &crate::math::Intrinsics,
    column: &TargetColumn,
    task: &Task,
    opts: &ReconOptions,
) -> Option<VoxelModel> {
    let choosing = SilhouetteConfig {
        carve_every: opts.observation.nbv_carve_every,
        ..opts.silhouette
    };
    carve_silhouettes(
        frames,
        k,
        column,
        task,
        opts.dense.hierarchy,
        opts.observation.nbv_voxel_m,
        &choosing,
        &[],
    )?
    .hull
}

/// The colour frames of `first` and `stations` with the robot's own FK
/// camera poses.
fn own_frames<'a>(
    model: &crate::robot::RobotModel,
    first: &'a Observation,
    stations: &'a [Station],
) -> Vec<(&'a image::RgbImage, Iso3)> {
    first
        .captures
        .iter()
        .chain(stations.iter().flat_map(|s| &s.observation.captures))
        .filter_map(|c| Some((&c.image.rgb, own_camera_pose(model, c)?)))
        .collect()
}

/// Further stations by next-best view ([`crate::planning::next_view`]):
/// before each, the visual hull of every frame so far is carved and the
/// candidate that would see most of its surface from a new direction is
/// visited; a candidate that cannot be driven to or observed from is
/// dropped and the next best tried. Stops at the `stations` budget, when
/// no candidate is left, when the best gain is under `nbv_min_gain` of
/// the hull's (weighted) surface, or once the stations after the first
/// have taken `nbv_time_budget_s` of the robot's clock. Returns
/// (observation s, perception s); None when the first station's frames
/// give no hull to choose by (the fixed stations are then observed
/// instead).
#[allow(clippy::too_many_arguments)]
fn next_best_stations(
    robot: &mut dyn Robot,
    task: &Task,
    opts: &ReconOptions,
    first: &Observation,
    start: Pose2,
    centre: [f64; 2],
    stations: &mut Vec<Station>,
    failures: &mut Vec<String>,
) -> Option<(f64, f64)> {
    use crate::planning::next_view::{candidates, view_gain};
    let (mut observe_s, mut perception_s) = (0.0, 0.0);
    let cfg = &opts.observation;
    let map = task.base_map();
    let free = |x: f64, y: f64| map.is_free_at(x, y);
    let mut cands = candidates(start, centre, cfg.nbv_step_deg, cfg.nbv_backoff_m, &free);
    let (Some(k), Some(support_z)) = (
        first.captures.first().map(|c| c.image.intrinsics),
        task.support_height(),
    ) else {
        return None;
    };
    let column = TargetColumn {
        centre_xy: centre,
        support_z,
    };
    let scan_z = first.plan.target.z - cfg.aim_height_m;
    let model_r = robot.model().clone();
    let t_start = robot.time_s();
    // Each candidate's views as the arm would reach them there (IK at
    // every 8th view, the rest interpolated; None: the arm cannot observe
    // from there, and the candidate gains nothing), planned once for all
    // the choices: they depend on the candidate's base pose and the
    // target, not on the frames. The candidates in parallel: their IK was
    // half of a choice's time (measured on the texture-less bottle: 1.4
    // of 1.8 s, then 1.4 of 2.7 s), and planned again at every choice it
    // was 0.84 s of each choice's 0.97-1.62 s.
    let coarse = ObservationConfig {
        plan_stride: 8,
        ..*cfg
    };
    let home = model_r.home();
    let t = Instant::now();
    let mut cand_cams: Vec<Option<Vec<Iso3>>> = cands
        .par_iter()
        .map(|c| {
            let plan = crate::planning::observe::plan_observation(
                &model_r, c.base, &home, centre, scan_z, &coarse,
            )
            .ok()?;
            Some(
                plan.views
                    .iter()
                    .step_by(4)
                    .map(|v| v.world_from_cam)
                    .collect(),
            )
        })
        .collect();
    perception_s += t.elapsed().as_secs_f64();
    while 1 + stations.len() < cfg.stations && !cands.is_empty() {
        if cfg
            .nbv_time_budget_s
            .is_some_and(|b| robot.time_s() - t_start >= b)
        {
            break;
        }
        let t = Instant::now();
        let frames = own_frames(&model_r, first, stations);
        let hull = choosing_hull(&frames, &k, &column, task, opts);
        let seen_from: Vec<crate::math::Point3> = frames
            .iter()
            .step_by(4)
            .map(|(_, w)| crate::math::Point3::from(w.translation.vector))
            .collect();
        let Some(hull) = hull else {
            if stations.is_empty() {
                return None;
            }
            failures.push("next-best view: no visual hull to choose by".into());
            break;
        };
        let weights = nbv_weights(robot, task, cfg, &hull);
        let gains: Vec<f64> = cand_cams
            .par_iter()
            .map(|cams| {
                cams.as_ref().map_or(0.0, |cams| {
                    view_gain(&hull, &weights, &seen_from, cams, &k, 75.0, 30.0)
                })
            })
            .collect();
        perception_s += t.elapsed().as_secs_f64();
        let Some((best, &gain)) = gains
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(&a.0)))
        else {
            break;
        };
        if gain < cfg.nbv_min_gain * weights.iter().sum::<f64>() {
            break;
        }
        let c = cands.remove(best);
        cand_cams.remove(best);
        match visit_station(
            robot,
            task,
            opts,
            &map,
            c.base,
            None,
            &mut observe_s,
            &mut perception_s,
        ) {
            Ok(mut st) => {
                st.nbv_gain = Some(gain.round() as usize);
                stations.push(st);
            }
            Err(e) => failures.push(format!(
                "station at {:+.0} deg (next-best view): {e}",
                c.azimuth_deg
            )),
        }
    }
    Some((observe_s, perception_s))
}

/// The weight of each surface voxel of the choosing `hull` in the next
/// station's gain: [`crate::planning::next_view::grasp_weights`] (with
/// `cfg`'s `nbv_grasp_*`) about the pads of the best grasps the default
/// planner finds on it from where the robot stands (all 1 when
/// `nbv_grasp_weight` or `nbv_grasp_candidates` is 0, or no grasp is
/// feasible).
fn nbv_weights(
    robot: &mut dyn Robot,
    task: &Task,
    cfg: &ObservationConfig,
    hull: &VoxelModel,
) -> Vec<f64> {
    use crate::planning::next_view::{grasp_pads, grasp_weights};
    if cfg.nbv_grasp_weight <= 0.0 || cfg.nbv_grasp_candidates == 0 {
        return vec![1.0; hull.surface.len()];
    }
    let p = plan_grasp(
        robot,
        task,
        hull,
        &PlannerConfig::default(),
        Search::Hierarchical,
    );
    let pads = grasp_pads(&p.ranked, cfg.nbv_grasp_candidates);
    grasp_weights(hull, &pads, cfg.nbv_grasp_radius_m, cfg.nbv_grasp_weight)
}

/// The dense stage over the first station's sequence and every further
/// station that reconstructed and kept to the arm's FK path (their frames,
/// cameras and points one after another, measurements' frame indices
/// shifted); marks the merged stations' `merged_from`.
fn merged_dense(
    observation: &Observation,
    model: &SparseModel,
    stations: &mut [Station],
    support_z: Option<f64>,
    centre_xy: Option<[f64; 2]>,
    cfg: &DenseConfig,
) -> DenseModel {
    let mut grey: Vec<&image::GrayImage> =
        observation.captures.iter().map(|c| &c.image.gray).collect();
    let mut cams = model.world_from_cam.clone();
    cams.resize(grey.len(), None);
    let mut points = model.points.clone();
    let mut starts = Vec::new();
    for st in stations.iter_mut() {
        if st.model.status != ReconStatus::Ok
            || st.fk_rms_mm.is_none_or(|r| r > STATION_FK_RMS_MAX_MM)
        {
            continue;
        }
        let off = grey.len();
        starts.push(off);
        st.merged_from = Some(off);
        grey.extend(st.observation.captures.iter().map(|c| &c.image.gray));
        cams.extend(st.model.world_from_cam.iter().copied());
        cams.resize(grey.len(), None);
        points.extend(st.model.points.iter().map(|p| {
            let mut p = p.clone();
            for o in &mut p.observations {
                o.0 += off;
            }
            p
        }));
    }
    let input = DenseInput {
        intrinsics: observation.captures[0].image.intrinsics,
        images: &grey,
        world_from_cam: &cams,
        points: &points,
        // The known map's table under the target hint.
        support_z,
        centre_xy,
        sequence_starts: &starts,
    };
    dense(&input, cfg)
}

/// The robot's state a plan starts from.
pub fn robot_context<'a>(
    robot: &mut dyn Robot,
    task: &'a Task,
    map: Option<&'a crate::planning::base_path::OccupancyGrid>,
) -> RobotContext<'a> {
    RobotContext {
        model: &task.robot,
        base: robot.current_pose(),
        q_now: robot.current_joint_positions(),
        map,
        pads: task.pads,
    }
}

/// The planner settings with the task's approach and lift distances.
pub fn planner_config(cfg: &PlannerConfig, task: &Task) -> PlannerConfig {
    PlannerConfig {
        approach_m: task.trial.approach_m,
        lift_m: task.trial.lift_m,
        ..cfg.clone()
    }
}

/// A planned candidate waiting in the execution queue.
#[derive(Clone, Copy, Debug)]
pub struct Queued {
    /// The grasp (fingers swapped where the plan says so).
    pub grasp: Grasp,
    /// The base pose it needs, `[x, y, yaw]` (m, rad; None: from where
    /// the base stands).
    pub base: Option<[f64; 3]>,
    /// Its planner score F (None: not evaluated, the bound pruned it, or
    /// no planner made it).
    pub f: Option<f64>,
    /// w1 F1 + w2 F2 + w4 F4, F's lower bound (F3 >= 0), which is F for
    /// a grasp the arm reaches from where the base stands (F3 = 0); None
    /// when no planner made it.
    pub f_lower: Option<f64>,
    /// Its load factor lambda (which F5 penalises,
    /// [`crate::planning::grasp_plan`]);
    /// None when no planner made it.
    pub load_factor: Option<f64>,
    /// Its other terms of F; None when no planner made it.
    pub terms: Option<crate::eval::outcome::Terms>,
    /// Its index in its plan's ranked list (0: the best).
    pub rank: usize,
}

/// The planned candidates in rank order (fingers swapped where the plan
/// says so), with the base pose each needs (None: from where it stands).
pub fn grasp_queue(p: &Plan) -> Vec<Queued> {
    p.ranked
        .iter()
        .enumerate()
        .map(|(rank, c)| Queued {
            grasp: if c.flipped {
                c.grasp.flipped()
            } else {
                c.grasp
            },
            base: c.base,
            f: c.f,
            f_lower: Some(c.f_lower),
            load_factor: Some(c.load_factor),
            terms: Some(crate::eval::outcome::Terms {
                f1: c.f1,
                f2: c.f2,
                f4: c.f4,
                f5: c.f5,
                f6: c.f6,
                s: c.s,
                m: c.m,
                squeeze_deg: c.squeeze_deg,
            }),
            rank,
        })
        .collect()
}

/// Reorders the queue to start at quantile `q` (0 = the best, 1 = the
/// last) of its feasible candidates: the candidate at `round(q (n - 1))`
/// of the `n` heads it, the worse ones follow as fallbacks, then the
/// better ones, nearest rank first (so that the last one, often out of
/// the arm's reach, falls back on its neighbours). The plan ranks those
/// whose reachability it evaluated by F, then the ones its bound pruned
/// by F's lower bound. An evaluation device: executing grasps of every
/// rank measures how well F predicts the lift. Returns the head's index.
pub fn start_at_quantile(queue: &mut Vec<Queued>, q: f64) -> usize {
    let n = queue.len();
    if n == 0 {
        return 0;
    }
    let k = ((n - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    let better: Vec<Queued> = queue.drain(..k).rev().collect();
    queue.extend(better);
    k
}

/// A hook that changes a planned grasp before execution (tests use it to
/// make deliberately bad grasps).
pub type GraspEdit = dyn Fn(&Grasp) -> Grasp + Sync;

/// What the execution of a queue of grasps did.
#[derive(Debug, Default)]
pub struct Execution {
    /// The grasp executed (reached the lift), if any.
    pub executed: Option<Grasp>,
    /// The last grasp tried, with the executor's report.
    pub last: Option<(Grasp, ExecReport)>,
    /// Candidates given up (unreachable, or the base could not drive).
    pub fallbacks: usize,
    /// How far the base drove, m.
    pub base_moved_m: f64,
    /// The executed candidate's index in its plan's ranked list (the
    /// re-plan's after a base move), if one was executed.
    pub executed_rank: Option<usize>,
    /// The executed candidate's F, if a planner made it: its plan's, or
    /// for one the bound pruned, its lower bound (it was executed from
    /// where the base stood, so F3 = 0 and F is that bound).
    pub executed_f: Option<f64>,
    /// The executed candidate's load factor lambda, if a planner made it.
    pub executed_load_factor: Option<f64>,
    /// The executed candidate's other terms of F, if a planner made it.
    pub executed_terms: Option<crate::eval::outcome::Terms>,
    /// Why nothing was executed (`reach: ...`), if so.
    pub failure: Option<String>,
    /// Planning time of a re-plan after a base move, ms.
    pub replan_ms: f64,
    /// IK checks of a re-plan after a base move.
    pub replan_ik_checks: usize,
}

/// Placements the executor drives to at most in one trial: the plan's
/// best, then (when no grasp there reached the lift) the next ones.
pub const MAX_PLACEMENTS: usize = 3;

/// Executes the best of `queue` the robot can reach: if the best needs
/// the base elsewhere, drives there on the known map and plans again on
/// `model` from where the base stopped (its odometry); then tries the
/// candidates in order (at most `max_attempts`) until one reaches the lift.
/// When none at a placement does, the base drives on to the queue's next
/// placement, at most [`MAX_PLACEMENTS`] in all: the base stops within the
/// drive's tolerance of a placement, and a grasp at the edge of the arm's
/// reach there can then miss (measured: the paper cup, seed 1, its
/// pre-grasp 1.6 deg off against the executor's 1.5). With
/// `from_quantile`, the queue (the re-plan's too) starts at that quantile
/// of its feasible candidates ([`start_at_quantile`]) and is walked to
/// its end, past `max_attempts`, until the arm's IK takes one: the
/// candidates the plan's bound pruned were never checked for reach, and
/// on the robot's models, planned from the last observation station, 20
/// in a row were out of reach there (measured: 44 of 59 failures at
/// quantiles 0.5 and 1, before any grasp of those ranks was tried). A
/// refusal is the arm's own IK before any motion, so walking on costs
/// computation only. Errors are the body's (a physics blow-up).
#[allow(clippy::too_many_arguments)]
pub fn execute_queue(
    robot: &mut dyn Robot,
    task: &Task,
    model: Option<&VoxelModel>,
    mut queue: Vec<Queued>,
    planner: &PlannerConfig,
    search: Search,
    max_attempts: usize,
    edit: Option<&GraspEdit>,
    from_quantile: Option<f64>,
) -> Result<Execution, BodyError> {
    let mut ex = Execution::default();
    let clear = model.and_then(KeepClear::of_model);
    if let Some(q) = from_quantile {
        start_at_quantile(&mut queue, q);
    }
    let at = MoveTo {
        model,
        planner,
        search,
        from_quantile,
    };
    let mut visited: Vec<[f64; 3]> = Vec::new();
    loop {
        let placement = queue.first().and_then(|q| q.base);
        let here = match placement {
            Some(b) => {
                visited.push(b);
                drive_and_replan(robot, task, &at, queue.clone(), b, &mut ex)?
            }
            None => queue.clone(),
        };
        let attempts = match from_quantile {
            Some(_) => usize::MAX,
            None => max_attempts.max(1),
        };
        for c in here.into_iter().take(attempts) {
            let grasp = match edit {
                Some(f) => f(&c.grasp),
                None => c.grasp,
            };
            if from_quantile.is_some() && beyond_reach(robot, &grasp) {
                // A rank trial's walk past candidates beyond the arm's
                // reach: no IK is needed to refuse them (measured: a walk
                // over thousands of them took 90 s of a trial).
                ex.fallbacks += 1;
                ex.failure = Some("reach: grasp: certainly out of the arm's reach".to_string());
                continue;
            }
            let report = execute_grasp(robot, &grasp, &task.trial, clear.as_ref())?;
            let reach = report.reach_failure.clone();
            ex.last = Some((grasp, report));
            if let Some(r) = reach {
                ex.fallbacks += 1;
                ex.failure = Some(format!("reach: {}: {}", r.stage, r.reason));
                continue;
            }
            ex.executed = Some(grasp);
            ex.executed_rank = Some(c.rank);
            ex.executed_f = c.f.or(c.f_lower.filter(|_| c.base.is_none()));
            ex.executed_load_factor = c.load_factor;
            ex.executed_terms = c.terms;
            ex.failure = None;
            break;
        }
        // Every grasp tried from here failed at the reach (grasps the
        // planner left unchecked for reach are queued with no placement:
        // seen where a next-best-view station left the base across the
        // table): the placements queued behind them are still worth
        // driving to.
        if ex.executed.is_some() || visited.len() >= MAX_PLACEMENTS {
            break;
        }
        queue.retain(|q| q.base.is_some_and(|b| !visited.contains(&b)));
        if queue.is_empty() {
            break;
        }
    }
    Ok(ex)
}

/// Whether the arm certainly cannot take `grasp` from where the base
/// stands (its odometry): its tcp lies beyond the arm's reach from the
/// shoulder ([`crate::planning::grasp_plan::certainly_unreachable`]
/// without the planar arm's plane test: orientations are left to the
/// executor's own IK, whose tolerances the plane test does not share).
fn beyond_reach(robot: &mut dyn Robot, grasp: &Grasp) -> bool {
    let base_from_world = robot.current_pose().to_iso3().inverse();
    crate::planning::grasp_plan::certainly_unreachable(
        robot.model(),
        None,
        &(base_from_world * grasp.world_from_tcp),
        crate::robot::ik::IkOptions::default().pos_tol_m,
        crate::planning::motion::EXEC_ROT_TOL_RAD,
    )
}

/// What a re-plan after a base move plans with.
struct MoveTo<'a> {
    model: Option<&'a VoxelModel>,
    planner: &'a PlannerConfig,
    search: Search,
    from_quantile: Option<f64>,
}

/// Drives the base to placement `b` (the head of `queue`) and returns the
/// candidates to try from where it stopped: a re-plan on the model there,
/// or the queue's grasps planned for `b` when the re-plan finds none; the
/// grasps reachable from where the base stood when it cannot drive there.
/// `ex` gets the drive's distance, the re-plan's cost and any failure.
fn drive_and_replan(
    robot: &mut dyn Robot,
    task: &Task,
    at: &MoveTo,
    queue: Vec<Queued>,
    b: [f64; 3],
    ex: &mut Execution,
) -> Result<Vec<Queued>, BodyError> {
    let map = task.base_map();
    let start = robot.current_pose();
    let goal = Pose2 {
        x: b[0],
        y: b[1],
        yaw: b[2],
    };
    // The arm rides stowed, as between observation stations: left in the
    // last observation pose it reached 0.5-0.6 m out at table-top height
    // and swept the table as the base drove (the texture-less bottle,
    // seed 2: the left finger knocked it 219 mm).
    crate::planning::motion::stow(robot)?;
    let Err(reason) = crate::planning::drive::drive_to(robot, &map, goal, &Default::default())
    else {
        let Some(model) = at.model else {
            ex.failure = Some("reach: no model to plan on after the base moved".to_string());
            return Ok(Vec::new());
        };
        let end = robot.current_pose();
        ex.base_moved_m += (end.x - start.x).hypot(end.y - start.y);
        let ctx = robot_context(robot, task, None);
        let p = plan(model, &ctx, &planner_config(at.planner, task), at.search);
        ex.replan_ms += p.planning_ms;
        ex.replan_ik_checks += p.ik_checks;
        let mut replanned: Vec<_> = grasp_queue(&p)
            .into_iter()
            .map(|c| Queued { base: None, ..c })
            .collect();
        if let Some(q) = at.from_quantile {
            start_at_quantile(&mut replanned, q);
        }
        let here: Vec<Queued> = if replanned.is_empty() {
            // The base stops within the drive's tolerance of the
            // placement, and the re-plan's IK can then miss grasps
            // planned there (measured: the paper bottle, seed 1). Try
            // those; the arm's own IK decides.
            ex.fallbacks += 1;
            queue
                .into_iter()
                .filter(|q| q.base == Some(b))
                .map(|c| Queued { base: None, ..c })
                .collect()
        } else {
            replanned
        };
        if here.is_empty() {
            ex.failure = Some("reach: no reachable grasp from where the base stopped".to_string());
        }
        return Ok(here);
    };
    // The base cannot get there: fall back on the grasps reachable from
    // where it stands.
    ex.failure = Some(format!("reach: drive: {reason}"));
    ex.fallbacks += 1;
    Ok(queue.into_iter().filter(|q| q.base.is_none()).collect())
}

/// Plans on `model` from where the robot stands, with the task's known
/// map for base placement.
pub fn plan_grasp(
    robot: &mut dyn Robot,
    task: &Task,
    model: &VoxelModel,
    planner: &PlannerConfig,
    search: Search,
) -> Plan {
    let map = task.base_map();
    let ctx = robot_context(robot, task, Some(&map));
    plan(model, &ctx, &planner_config(planner, task), search)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wide_object_moves_the_further_stations_back_and_widens_their_window() {
        let k = crate::math::Intrinsics::from_hfov(640, 480, 60f64.to_radians());
        let opts = ReconOptions::default();
        // A 4 cm radius fits the default framing: nothing changes.
        let small = framed_options(&opts, &k, 0.04);
        assert_eq!(small.observation.standoff_m, opts.observation.standoff_m);
        assert_eq!(small.window_half(), opts.window_half());
        // A 184 mm tool (radius 9.2 cm) at the default 0.22 m would fill
        // 0.092 / 0.22 = tan 22.7 deg of the 23.4 deg half height.
        let wide = framed_options(&opts, &k, 0.092);
        let s = wide.observation.standoff_m;
        assert!(s > 0.22 && s <= FRAMING_MAX_STANDOFF_M, "{s}");
        let half_v = (k.cy / k.fy).atan();
        assert!(((0.092 / s).atan() - FRAMING_SHARE * half_v).abs() < 1e-9);
        // The window holds the tool at that distance, within the image.
        let w = wide.window_half();
        assert!(w > 140.0 && w <= k.cy, "{w}");
        assert!(w >= k.fy * 0.092 / s, "{w}");
        // Wider than the arm may stand off: the farthest standoff, the
        // whole image height.
        let huge = framed_options(&opts, &k, 0.2);
        assert_eq!(huge.observation.standoff_m, FRAMING_MAX_STANDOFF_M);
        assert_eq!(huge.window_half(), k.cy);
    }

    fn queue(n: usize) -> Vec<Queued> {
        (0..n)
            .map(|rank| Queued {
                grasp: Grasp {
                    world_from_tcp: crate::math::Iso3::identity(),
                    width_m: 0.01 * rank as f64,
                },
                base: None,
                f: (rank < 2).then_some(2.0 + rank as f64),
                f_lower: Some(2.0 + rank as f64),
                load_factor: Some(1.0),
                terms: None,
                rank,
            })
            .collect()
    }

    /// The paper box's settled world (no camera), its robot and task, its
    /// oracle model, the default planner and the best grasp planned from
    /// where the base starts.
    fn box_and_its_best_grasp() -> (
        crate::scene::Scene,
        crate::body::SimRobot,
        Task,
        VoxelModel,
        PlannerConfig,
        Queued,
    ) {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper/box.toml");
        let sc = crate::scene::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let mut robot =
            crate::body::SimRobot::settled_without_camera(&sc).expect("a settled world");
        let task = sc.task();
        let voxel_m = crate::trial::TrialOptions::default().voxel_m;
        let model = crate::trial::oracle_voxel_model(&sc, robot.sim(), voxel_m, Default::default());
        let planner = PlannerConfig::default();
        let p = plan_grasp(&mut robot, &task, &model, &planner, Search::Hierarchical);
        let best = grasp_queue(&p)
            .into_iter()
            .next()
            .expect("a grasp on the box");
        (sc, robot, task, model, planner, best)
    }

    /// [`execute_queue`] with `model` as the keep-clear model, the
    /// hierarchical search, 3 attempts, no edit and no quantile.
    fn run_queue(
        robot: &mut crate::body::SimRobot,
        task: &Task,
        model: &VoxelModel,
        planner: &PlannerConfig,
        queue: Vec<Queued>,
    ) -> Execution {
        run_queue_from(robot, task, model, planner, queue, None)
    }

    /// [`run_queue`] from quantile `q` of the queue.
    fn run_queue_from(
        robot: &mut crate::body::SimRobot,
        task: &Task,
        model: &VoxelModel,
        planner: &PlannerConfig,
        queue: Vec<Queued>,
        q: Option<f64>,
    ) -> Execution {
        execute_queue(
            robot,
            task,
            Some(model),
            queue,
            planner,
            Search::Hierarchical,
            3,
            None,
            q,
        )
        .expect("no blow-up")
    }

    #[test]
    fn a_rank_trial_walks_past_the_attempts_to_the_first_grasp_the_arm_reaches() {
        // Five grasps a metre beyond the box (out of the arm's reach, as
        // the candidates a plan's bound pruned can be), then the box's
        // best. At 3 attempts a trial gives up at the reach; a rank trial
        // (from quantile 0) walks on and executes the sixth, rank 5.
        let (_, mut robot, task, model, planner, best) = box_and_its_best_grasp();
        let far = crate::math::Iso3::translation(1.0, 0.0, 0.0) * best.grasp.world_from_tcp;
        let mut queue: Vec<Queued> = (0..5)
            .map(|rank| Queued {
                grasp: Grasp {
                    world_from_tcp: far,
                    ..best.grasp
                },
                rank,
                ..best
            })
            .collect();
        queue.push(Queued { rank: 5, ..best });
        let ex = run_queue(&mut robot, &task, &model, &planner, queue.clone());
        assert!(ex.executed.is_none(), "3 attempts, all out of reach");
        assert!(ex.failure.is_some_and(|f| f.starts_with("reach: grasp")));
        let ex = run_queue_from(&mut robot, &task, &model, &planner, queue, Some(0.0));
        assert!(ex.executed.is_some(), "{:?}", ex.failure);
        assert_eq!(ex.executed_rank, Some(5));
        assert_eq!(ex.fallbacks, 5);
        assert!(best.terms.is_some());
        assert_eq!(ex.executed_terms, best.terms, "the executed one's terms");
    }

    #[test]
    fn a_placement_that_reaches_nothing_sends_the_base_on_to_the_next() {
        // The box's best grasp queued twice: first at a placement a metre
        // behind the robot, out of the arm's reach of the box, then 6 cm
        // behind its start (the start itself is within the robot's radius
        // of the table on the map). Nothing reaches from the first, so the
        // base drives on to the second and the grasp is executed there.
        let (sc, mut robot, task, model, planner, best) = box_and_its_best_grasp();
        assert_eq!(best.base, None, "the box is in reach from the start");
        let start = {
            use crate::robot::interface::Localization as _;
            robot.current_pose()
        };
        let far = [start.x - 1.0, start.y, start.yaw];
        let queue = vec![
            Queued {
                base: Some(far),
                ..best
            },
            Queued {
                base: Some([start.x - 0.06, start.y, start.yaw]),
                ..best
            },
        ];
        let ex = run_queue(&mut robot, &task, &model, &planner, queue.clone());
        assert!(ex.executed.is_some(), "{:?}", ex.failure);
        assert!(ex.base_moved_m > 1.8, "out and back: {} m", ex.base_moved_m);
        assert!(ex.fallbacks >= 2, "the far placement's re-plan and grasp");
        // With only the far placement queued, the trial fails at the reach.
        let mut robot =
            crate::body::SimRobot::settled_without_camera(&sc).expect("a settled world");
        let ex = run_queue(&mut robot, &task, &model, &planner, queue[..1].to_vec());
        assert!(ex.executed.is_none());
        assert!(ex.failure.is_some_and(|f| f.starts_with("reach:")));
    }

    #[test]
    fn grasps_that_fail_from_where_the_base_stands_give_way_to_a_queued_placement() {
        // The base stands a metre behind its start, out of the arm's reach
        // of the box. The queue holds the box's best grasp planned from
        // there (no placement: it fails at the reach) and the same grasp
        // for a placement 6 cm behind the start: the base drives there and
        // the grasp is executed.
        let (_, mut robot, task, model, planner, best) = box_and_its_best_grasp();
        let start = {
            use crate::robot::interface::Localization as _;
            robot.current_pose()
        };
        let back = Pose2 {
            x: start.x - 1.0,
            ..start
        };
        crate::planning::drive::drive_to(&mut robot, &task.base_map(), back, &Default::default())
            .expect("the base backs off");
        let queue = vec![
            best,
            Queued {
                base: Some([start.x - 0.06, start.y, start.yaw]),
                rank: 1,
                ..best
            },
        ];
        let ex = run_queue(&mut robot, &task, &model, &planner, queue);
        assert!(ex.executed.is_some(), "{:?}", ex.failure);
        assert!(ex.base_moved_m > 0.9, "driven back: {} m", ex.base_moved_m);
        assert!(ex.fallbacks >= 1, "the grasp from a metre back");
    }

    #[test]
    fn a_quantile_heads_the_queue_with_its_rank_and_falls_back_on_the_nearest_ranks() {
        let ranks = |q: f64| {
            let mut v = queue(5);
            let k = start_at_quantile(&mut v, q);
            (k, v.iter().map(|c| c.rank).collect::<Vec<_>>())
        };
        assert_eq!(ranks(0.0), (0, vec![0, 1, 2, 3, 4]));
        // Pruned candidates (no F) count: the median of five is rank 2.
        assert_eq!(ranks(0.5), (2, vec![2, 3, 4, 1, 0]));
        assert_eq!(ranks(0.6), (2, vec![2, 3, 4, 1, 0]));
        assert_eq!(ranks(1.0), (4, vec![4, 3, 2, 1, 0]));
        let mut empty = Vec::new();
        assert_eq!(start_at_quantile(&mut empty, 0.5), 0);
    }
}
