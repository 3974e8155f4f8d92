//! The reconstruction job on one scene (paper 3.3, end to end): settle,
//! localise with the laser, observe with the wrist camera, track,
//! reconstruct (sparse, then dense: oriented points, voxels, thinning,
//! solid, hierarchy), and evaluate against the simulator's truth. The
//! perception side ([`crate::perception`]) sees only the sensors; the
//! truth enters in [`crate::eval::recon`] alone.

//! The reconstruction job on one scene (paper 3.3, end to end): settle,
//! then the brain's [`crate::episode::perceive`] through the simulated
//! robot (localise with the laser, observe with the wrist camera, track,
//! reconstruct sparse, then dense), then the evaluation of what it made
//! against the simulator's truth (world side: [`crate::eval::recon`],
//! [`crate::eval::dense`]).

use std::path::Path;

use crate::body::{CaptureTruth, SimCamera, SimRobot};
use crate::eval::dense::{evaluate_dense_samples, DenseEval, SurfaceSample};
use crate::eval::recon::{evaluate, ReconEval};
use crate::perception::dense::{DenseModel, DenseStatus};
use crate::perception::observe::Observation;
use crate::perception::reconstruct::{ReconStatus, SparseModel, Tracked};
use crate::render::Renderer;
use crate::scene::Scene;
use crate::sim::SimWorld;
use crate::truth::StepMonitor;

pub use crate::episode::{fk_consistency_mm, ReconOptions, STATION_FK_RMS_MAX_MM};
use crate::eval::summary::finite;
pub use crate::eval::summary::{
    DenseSummary, ReconSummary, SparseSummary, StationSummary, StationsSummary,
};

/// Why the reconstruction job stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReconError {
    /// The world or the renderer could not be set up.
    #[error("{0}")]
    Setup(#[from] crate::body::SetupError),
    /// Localisation or observation failed (`localise: ...`, `observe: ...`).
    #[error("{0}")]
    Observation(#[from] crate::perception::observe::ObservationError),
    /// The scene has no object to reconstruct.
    #[error("the scene has no target object")]
    NoTarget,
    /// The evaluation lacks a frame's truth.
    #[error("{0}")]
    Truth(#[from] crate::body::MissingFrameTruth),
    /// An output file could not be written.
    #[error("writing {path}: {reason}")]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        reason: String,
    },
}

/// One further observation station (what the robot made of it) with its
/// evaluation.
pub struct StationRun {
    /// The station as the brain observed and reconstructed it.
    pub station: crate::episode::Station,
    /// What the renderer knew of each of its frames (evaluation only).
    pub truths: Vec<CaptureTruth>,
    /// Its sparse model against the truth.
    pub eval: ReconEval,
}

/// Everything the job produced.
pub struct ReconRun {
    /// Frames and the laser's answer.
    pub observation: Observation,
    /// What the renderer knew of each first-station frame (evaluation
    /// only), in capture order.
    pub truths: Vec<CaptureTruth>,
    /// The tracks.
    pub tracked: Tracked,
    /// The model.
    pub model: SparseModel,
    /// Against the truth.
    pub eval: ReconEval,
    /// The planner's model (photometric, or the visual hull standing in;
    /// None: sparse only, or no model).
    pub dense: Option<DenseModel>,
    /// Why the photometric model failed, when the hull stands in for it.
    pub photometric_failure: Option<String>,
    /// The photometric solid's share of the visual hull's volume.
    pub photometric_hull_share: Option<f64>,
    /// The silhouettes, the occupancy grid and the hull.
    pub silhouettes: Option<crate::perception::occupancy::SilhouetteRun>,
    /// The robot's own FK camera poses against the true ones over every
    /// frame: median and max centre error, mm, and median rotation error,
    /// deg (evaluation only).
    pub fk_camera_error: Option<(f64, f64, f64)>,
    /// The dense model against the truth.
    pub dense_eval: Option<DenseEval>,
    /// The true-surface samples that evaluation counted (empty without a
    /// dense model).
    pub dense_samples: Vec<SurfaceSample>,
    /// The first station's camera centres against the arm's own FK path,
    /// RMS mm ([`fk_consistency_mm`]).
    pub fk_rms_mm: Option<f64>,
    /// The further stations observed (empty with one station).
    pub stations: Vec<StationRun>,
    /// Stations that could not be observed: which, and why.
    pub station_failures: Vec<String>,
    /// Observation (simulation + rendering, all stations), s.
    pub observe_s: f64,
    /// Tracking + reconstruction, s.
    pub perception_s: f64,
    /// The target's truth (mesh, scale, settled pose), for re-scoring.
    pub target: crate::eval::outcome::TargetTruth,
    /// Where the further stations and the silhouettes' column were
    /// centred ([`crate::episode::Perceived::centre_xy`]).
    pub centre_xy: Option<[f64; 2]>,
}

/// Runs the job on a fresh world of `scene`: builds and settles it, with
/// the shared renderer as the wrist camera. Errors name the stage
/// (localisation, observation); a reconstruction that fails returns its
/// status in the model instead.
pub fn run_reconstruction(scene: &Scene, opts: &ReconOptions) -> Result<ReconRun, ReconError> {
    let mut robot = SimRobot::settled(scene)?;
    reconstruct_in(scene, &scene.task(), &mut robot, opts)
}

/// The job on a robot whose world has already settled (an episode's): the
/// brain perceives through `robot` (the arm ends where the observation
/// path ends), then what it made is evaluated against the truth. Errors
/// start with the stage (`localise:`, `observe:`).
pub fn reconstruct_in<M: StepMonitor>(
    scene: &Scene,
    task: &crate::task::Task,
    robot: &mut SimRobot<M>,
    opts: &ReconOptions,
) -> Result<ReconRun, ReconError> {
    robot.camera_or_try_insert(|| SimCamera::new(scene))?;
    let p = crate::episode::perceive(robot, task, opts)?;
    let obj = scene.objects.first().ok_or(ReconError::NoTarget)?;
    let sim: &SimWorld = robot.sim();
    let world_from_object = sim.truth_object_pose(0);
    let truths = robot.frame_truths(p.observation.captures.iter().map(|c| c.seq))?;
    // A sparse model against the truth of its frames.
    let eval_sparse = |model: &SparseModel, truths: &[CaptureTruth], tracked: &Tracked| {
        evaluate(
            model,
            truths,
            &tracked.tracker.tracks,
            &tracked.stats,
            &obj.mesh,
            &world_from_object,
        )
    };
    let mut stations = Vec::with_capacity(p.stations.len());
    for station in p.stations {
        let truths = robot.frame_truths(station.observation.captures.iter().map(|c| c.seq))?;
        let eval = eval_sparse(&station.model, &truths, &station.tracked);
        stations.push(StationRun {
            station,
            truths,
            eval,
        });
    }
    let dense_eval_samples = p
        .dense
        .as_ref()
        .filter(|d| d.status == DenseStatus::Ok)
        .map(|d| {
            // Every frame the robot took (a station that failed saw the
            // surface too).
            let all: Vec<&CaptureTruth> = truths
                .iter()
                .chain(stations.iter().flat_map(|s| &s.truths))
                .collect();
            evaluate_dense_samples(d, &all, &obj.mesh, &world_from_object)
        });
    let (dense_eval, dense_samples) = match dense_eval_samples {
        Some((e, s)) => (Some(e), s),
        None => (None, Vec::new()),
    };
    let eval = eval_sparse(&p.model, &truths, &p.tracked);
    let fk_camera_error = fk_camera_error(
        crate::robot::interface::Robot::model(robot),
        p.observation.captures.iter().chain(
            stations
                .iter()
                .flat_map(|s| &s.station.observation.captures),
        ),
        truths.iter().chain(stations.iter().flat_map(|s| &s.truths)),
    );
    Ok(ReconRun {
        photometric_failure: p.photometric_failure,
        photometric_hull_share: p.photometric_hull_share,
        silhouettes: p.silhouettes,
        fk_camera_error,
        target: crate::eval::outcome::TargetTruth::of(obj, &world_from_object),
        observation: p.observation,
        truths,
        tracked: p.tracked,
        model: p.model,
        eval,
        dense: p.dense,
        dense_eval,
        dense_samples,
        fk_rms_mm: p.fk_rms_mm,
        stations,
        station_failures: p.station_failures,
        observe_s: p.observe_s,
        perception_s: p.perception_s,
        centre_xy: p.centre_xy,
    })
}

/// The robot's own FK camera poses of `captures` against the true ones
/// of `truths` (same order): median and max centre error, mm, and median
/// rotation error, deg. None without a pair.
fn fk_camera_error<'a>(
    model: &crate::robot::RobotModel,
    captures: impl Iterator<Item = &'a crate::perception::observe::Capture>,
    truths: impl Iterator<Item = &'a CaptureTruth>,
) -> Option<(f64, f64, f64)> {
    let (mut d, mut a): (Vec<f64>, Vec<f64>) = captures
        .zip(truths)
        .filter_map(|(c, t)| {
            let own = crate::perception::reconstruct::own_camera_pose(model, c)?;
            let truth = t.frame.world_from_cam;
            Some((
                (own.translation.vector - truth.translation.vector).norm() * 1e3,
                own.rotation.angle_to(&truth.rotation).to_degrees(),
            ))
        })
        .unzip();
    if d.is_empty() {
        return None;
    }
    let max = d.iter().copied().fold(0.0, f64::max);
    Some((
        crate::math::median(&mut d),
        max,
        crate::math::median(&mut a),
    ))
}

impl ReconRun {
    /// The planner's model (photometric or the hull) when one was built.
    pub fn planner_model(&self) -> Option<&DenseModel> {
        self.dense.as_ref().filter(|d| d.status == DenseStatus::Ok)
    }

    /// How far the target moved while it was observed, from every station
    /// (truth, evaluation only): the largest displacement of any point of its bounding sphere
    /// of 0.1 m radius from its pose at the first capture, mm.
    pub fn object_moved_mm(&self) -> Option<f64> {
        let poses: Vec<crate::math::Iso3> = self
            .truths
            .iter()
            .chain(self.stations.iter().flat_map(|s| &s.truths))
            .filter_map(|c| c.world_from_object)
            .collect();
        let first = poses.first()?;
        Some(
            poses
                .iter()
                .map(|p| {
                    crate::math::displacement_m(first, p, crate::math::REPORTED_MOVE_RADIUS_M) * 1e3
                })
                .fold(0.0, f64::max),
        )
    }

    /// The scale error (against truth, %) the reconstruction would have had
    /// with another of the scale estimate's factors applied.
    fn alt_scale_error_pct(
        &self,
        factor: impl Fn(&crate::perception::reconstruct::ScaleEstimate) -> Option<f64>,
    ) -> Option<f64> {
        let t = self.eval.trajectory?;
        let s = self.model.scale?;
        let f = factor(&s)?;
        let size = (1.0 + t.scale_error_pct / 100.0) * f / s.correction;
        size.is_finite().then_some((size - 1.0) * 100.0)
    }

    /// The one-line summary printed by `graspbed reconstruct` (and the
    /// outcome line's `reconstruction`).
    pub fn summary(&self, scene: &str, wall_s: f64) -> ReconSummary {
        ReconSummary {
            sparse: self.sparse_summary(scene, wall_s),
            dense: self.dense_summary(scene),
            stations: self.stations_summary(),
        }
    }

    /// The horizontal distance of `xy` (world, m) from the object frame's
    /// origin at the settled pose, mm: the judge's.
    fn horizontal_error_mm(&self, xy: [f64; 2]) -> f64 {
        let t = &self.target.world_from_object;
        1e3 * (xy[0] - t[0]).hypot(xy[1] - t[1])
    }

    fn sparse_summary(&self, scene: &str, wall_s: f64) -> SparseSummary {
        let t = self.eval.trajectory;
        let reason = match &self.model.status {
            ReconStatus::Ok => None,
            ReconStatus::TooFewFeatures(r) | ReconStatus::Diverged(r) => Some(r.clone()),
        };
        let rep = &self.model.report;
        SparseSummary {
            scene: scene.to_string(),
            status: self.model.status.name().to_string(),
            reason,
            frames: self.observation.captures.len(),
            posed_frames: self
                .model
                .world_from_cam
                .iter()
                .filter(|c| c.is_some())
                .count(),
            points: self.model.points.len(),
            ate_mm: t.map(|t| t.ate_mm),
            ate_max_mm: t.map(|t| t.ate_max_mm),
            registered_mm: t.map(|t| t.registered_mm),
            scale_error_pct: t.map(|t| t.scale_error_pct),
            rpe_trans_mm: t.map(|t| t.rpe_trans_mm),
            rpe_rot_deg: t.map(|t| t.rpe_rot_deg),
            points_rms_mm: finite(self.eval.points_rms_mm),
            points_median_mm: finite(self.eval.points_median_mm),
            reprojection_rms_px: finite(self.model.reprojection_rms_px),
            track_error_median_px: finite(self.eval.tracks.median_px),
            track_error_p95_px: finite(self.eval.tracks.p95_px),
            tracks_lost_per_frame: self.eval.tracks.lost_per_frame,
            features_per_frame: self.eval.tracks.features_per_frame,
            scale: self.model.scale,
            scale_source: self.model.scale.map(|s| s.source),
            kinematic_prior: rep.kinematic_prior,
            object_moved_mm: self.object_moved_mm(),
            laser_scale_error_pct: self.alt_scale_error_pct(|s| Some(s.laser_correction)),
            kinematic_scale_error_pct: self.alt_scale_error_pct(|s| s.kinematic_correction),
            klt_ms_per_frame: self.tracked.klt_ms / self.observation.captures.len().max(1) as f64,
            reconstruct_ms: rep.total_ms,
            init_ms: rep.init_ms,
            sequential_ms_per_frame: rep.sequential_ms / rep.sequential_frames.max(1) as f64,
            global_ba_ms: rep.global_ms,
            observe_s: self.observe_s,
            observe_plan_s: self.observation.plan_s,
            observe_capture_s: self.observation.capture_s,
            aim: format!("{:?}", self.observation.aim).to_lowercase(),
            aim_xy: self.observation.target_xy,
            centre_xy: self.centre_xy,
            aim_error_mm: self.horizontal_error_mm(self.observation.target_xy),
            centre_error_mm: self.centre_xy.map(|c| self.horizontal_error_mm(c)),
            wall_s,
        }
    }

    fn dense_summary(&self, scene: &str) -> DenseSummary {
        let d = self.dense.as_ref();
        let e = self.dense_eval.as_ref();
        let ef = |f: &dyn Fn(&DenseEval) -> f64| e.and_then(|e| finite(f(e)));
        let sil = self.silhouettes.as_ref();
        let counts = sil.map(|s| s.occupancy.counts());
        DenseSummary {
            dense_status: d.map(|d| d.status.name().to_string()),
            model_source: d.map(|d| d.source.name().to_string()),
            photometric_failure: self.photometric_failure.clone(),
            occupancy_free: counts.map(|c| c.free),
            occupancy_occupied: counts.map(|c| c.occupied),
            occupancy_unknown: counts.map(|c| c.unknown),
            keep_out_points: d.map(|d| d.model.keep_out.len()),
            photometric_hull_share: self.photometric_hull_share,
            mask_share_median: sil.map(|s| s.mask_share_median),
            background_bins: sil.map(|s| s.background.background_bins),
            silhouette_ms: sil.map(|s| s.ms),
            fk_camera_error_mm: self.fk_camera_error.map(|e| [e.0, e.1]),
            fk_camera_error_deg: self.fk_camera_error.map(|e| e.2),
            dense_reason: d.and_then(|d| match &d.status {
                DenseStatus::Failed(r) => Some(r.clone()),
                DenseStatus::Ok => None,
            }),
            pairs: d.map(|d| d.report.pairs.len()),
            pair_corners: d.map(|d| d.report.pair_corners),
            pair_vertices: d.map(|d| d.report.pair_vertices),
            oriented_points: d.map(|d| d.oriented.len()),
            voted_voxels: d.map(|d| d.report.voted_voxels),
            kept_voxels: d.map(|d| d.report.kept_voxels),
            surface_voxels: d.map(|d| d.observed_surface()),
            closure_voxels: d.map(|d| d.report.closure_voxels),
            hull_confirmed_voxels: d.map(|d| d.report.hull_confirmed_voxels),
            hull_fused_voxels: d.map(|d| d.report.hull_fused_voxels),
            hull_seen_voxels: d.map(|d| d.report.hull_seen_voxels),
            ray_freed_cells: sil.map(|s| s.ray_freed_cells),
            model_surface_voxels: d.map(|d| d.model.surface.len()),
            solid_voxels: d.map(|d| d.model.solid.len()),
            level_b: d.map(|d| d.model.level_b.len()),
            level_c: d.map(|d| d.model.level_c.len()),
            accuracy_mm: ef(&|e| e.accuracy_mm),
            accuracy_p90_mm: ef(&|e| e.accuracy_p90_mm),
            pinned_accuracy_mm: ef(&|e| e.pinned_accuracy_mm),
            pinned_accuracy_p90_mm: ef(&|e| e.pinned_accuracy_p90_mm),
            completeness_pct: ef(&|e| e.completeness_pct),
            completeness_oriented_pct: ef(&|e| e.completeness_oriented_pct),
            completeness_voted_pct: ef(&|e| e.completeness_voted_pct),
            completeness_well_seen_pct: ef(&|e| e.completeness_well_seen_pct),
            completeness_whole_pct: ef(&|e| e.completeness_whole_pct),
            completeness_by_view_angle_pct: e.map(|e| e.completeness_by_view_angle_pct.map(finite)),
            seen_by_view_angle: e.map(|e| e.seen_by_view_angle),
            normal_error_deg: ef(&|e| e.normal_error_deg),
            oriented_median_mm: ef(&|e| e.oriented_median_mm),
            phantom_oriented_pct: ef(&|e| e.phantom_oriented_pct),
            phantom_voted_pct: ef(&|e| e.phantom_voted_pct),
            phantom_surface_pct: ef(&|e| e.phantom_surface_pct),
            solid_cm3: e.map(|e| e.solid_cm3),
            true_cm3: e.map(|e| e.true_cm3),
            paper_points: paper_points(scene),
            dense_ms: d.map(|d| d.report.total_ms),
            dense_patch_ms: d.map(|d| d.report.patch_ms),
            dense_vote_ms: d.map(|d| d.report.vote_ms),
            pair_vertices_ms: d.map(|d| d.report.pair_vertices_ms),
            thin_fill_hierarchy_ms: d
                .map(|d| d.report.thin_ms + d.report.fill_ms + d.report.hierarchy_ms),
        }
    }

    fn stations_summary(&self) -> StationsSummary {
        StationsSummary {
            fk_rms_mm: self.fk_rms_mm,
            station_registrations: self
                .dense
                .as_ref()
                .map(|d| d.report.sequence_registrations.clone()),
            stations: 1 + self.stations.len(),
            stations_merged: 1 + self
                .stations
                .iter()
                .filter(|s| s.station.merged_from.is_some())
                .count(),
            station_failures: self.station_failures.clone(),
            station_details: self
                .stations
                .iter()
                .map(|run| {
                    let s = &run.station;
                    StationSummary {
                        goal: [s.goal.x, s.goal.y, s.goal.yaw],
                        status: s.model.status.name().to_string(),
                        frames: s.observation.captures.len(),
                        posed_frames: s
                            .model
                            .world_from_cam
                            .iter()
                            .filter(|c| c.is_some())
                            .count(),
                        points: s.model.points.len(),
                        ate_mm: run.eval.trajectory.map(|t| t.ate_mm),
                        scale_error_pct: run.eval.trajectory.map(|t| t.scale_error_pct),
                        merged_from: s.merged_from,
                        fk_rms_mm: s.fk_rms_mm,
                        kinematic_prior: s.model.report.kinematic_prior,
                        scale_source: s.model.scale.map(|x| x.source),
                        init_method: s.model.report.init_method,
                        reprojection_rms_px: finite(s.model.reprojection_rms_px),
                        end: s
                            .observation
                            .captures
                            .first()
                            .map(|c| [c.odometry.x, c.odometry.y, c.odometry.yaw]),
                        drive_sim_s: s.drive_sim_s,
                        nbv_gain: s.nbv_gain,
                    }
                })
                .collect(),
        }
    }

    /// Writes points.ply, cameras.json and evaluation.json only.
    pub fn write_data(&self, dir: &Path, summary: &ReconSummary) -> Result<(), ReconError> {
        self.write_files(dir, summary, false)
    }

    /// Writes points.ply, cameras.json, evaluation.json and
    /// tracks_NNN.png (each frame with its tracks: green trails, red
    /// circles for points with a 3-D position, yellow for the rest, blue
    /// crosses where the model reprojects).
    pub fn write(&self, dir: &Path, summary: &ReconSummary) -> Result<(), ReconError> {
        self.write_files(dir, summary, true)
    }

    /// Frame `f` with its tracks drawn: green trails (last 10 frames), red
    /// circles for points with a 3-D position, yellow for the rest, blue
    /// crosses where the model reprojects. None if there is no such frame.
    pub fn tracks_image(&self, f: usize) -> Option<image::RgbImage> {
        use crate::render::overlay::draw2d;
        let c = self.observation.captures.iter().find(|c| c.index == f)?;
        let by_track: std::collections::HashMap<
            usize,
            &crate::perception::reconstruct::SparsePoint,
        > = self.model.points.iter().map(|p| (p.track, p)).collect();
        let mut img = c.image.rgb.clone();
        for t in &self.tracked.tracker.tracks {
            let Ok(i) = t.points.binary_search_by_key(&f, |p| p.0) else {
                continue;
            };
            let trail: Vec<[f64; 2]> = t.points[i.saturating_sub(10)..=i]
                .iter()
                .map(|p| [p.1[0] as f64, p.1[1] as f64])
                .collect();
            for w in trail.windows(2) {
                draw2d::line(&mut img, w[0], w[1], [40, 220, 40]);
            }
            let last = trail[trail.len() - 1];
            let sp = by_track.get(&t.id);
            draw2d::circle(
                &mut img,
                last,
                3.0,
                if sp.is_some() {
                    [230, 30, 30]
                } else {
                    [230, 210, 30]
                },
            );
            if let (Some(sp), Some(Some(cam))) = (sp, self.model.world_from_cam.get(f)) {
                if let Some(uv) = c.image.intrinsics.project(&(cam.inverse() * sp.position)) {
                    draw2d::cross(&mut img, uv, 2.0, [40, 90, 240]);
                }
            }
        }
        Some(img)
    }

    fn write_files(
        &self,
        dir: &Path,
        summary: &ReconSummary,
        images: bool,
    ) -> Result<(), ReconError> {
        let io = |p: &Path, e: &dyn std::fmt::Display| ReconError::Write {
            path: p.to_path_buf(),
            reason: e.to_string(),
        };
        std::fs::create_dir_all(dir).map_err(|e| io(dir, &e))?;
        let ply = dir.join("points.ply");
        self.model.write_ply(&ply).map_err(|e| io(&ply, &e))?;
        let cj = dir.join("cameras.json");
        std::fs::write(
            &cj,
            serde_json::to_string_pretty(&self.model.cameras_json()).unwrap_or_default(),
        )
        .map_err(|e| io(&cj, &e))?;
        let ej = dir.join("evaluation.json");
        std::fs::write(
            &ej,
            serde_json::to_string_pretty(&serde_json::json!({
                "summary": summary,
                "target": self.target,
                "evaluation": self.eval,
                "dense": self.dense_eval,
                "dense_report": self.dense.as_ref().map(|d| &d.report),
                "frame_stats": self.tracked.stats,
            }))
            .unwrap_or_default(),
        )
        .map_err(|e| io(&ej, &e))?;
        if let Some(d) = &self.dense {
            let p = dir.join("oriented_points.ply");
            crate::perception::dense::write_oriented_ply(&d.oriented, &p)
                .map_err(|e| io(&p, &e))?;
            if d.status == DenseStatus::Ok {
                let p = dir.join("voxels.ply");
                d.model.write_surface_ply(&p).map_err(|e| io(&p, &e))?;
                let p = dir.join("completeness.ply");
                crate::eval::dense::write_completeness_ply(&self.dense_samples, &p)
                    .map_err(|e| io(&p, &e))?;
            }
        }
        if let Some(sil) = &self.silhouettes {
            let p = dir.join("occupancy.ply");
            sil.occupancy.write_ply(&p).map_err(|e| io(&p, &e))?;
        }
        if !images {
            return Ok(());
        }
        for c in &self.observation.captures {
            let f = c.index;
            let Some(img) = self.tracks_image(f) else {
                continue;
            };
            let p = dir.join(format!("tracks_{f:03}.png"));
            img.save(&p).map_err(|e| io(&p, &e))?;
        }
        Ok(())
    }
}

/// The paper's "Points" figure (Fig. 9: points after voxelisation) for the
/// catalogue object a scene shows, if the paper has one.
pub fn paper_points(scene: &str) -> Option<u32> {
    let name = Path::new(scene)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or(scene);
    match name {
        "box" => Some(807),
        "cup" => Some(986),
        "toy" => Some(966),
        "stapler" => Some(934),
        "ornament" => Some(1531),
        _ => None,
    }
}

/// Renders the dense model from the first frame's direction (a little
/// closer), with the object itself hidden (see [`model_image`]). None if
/// there is no dense model.
pub fn render_model_image(
    scene: &Scene,
    renderer: &mut Renderer,
    world: &crate::render::WorldAssets,
    run: &ReconRun,
) -> Result<Option<image::RgbImage>, crate::render::RenderError> {
    let Some(d) = run.planner_model() else {
        return Ok(None);
    };
    // The robot's own estimate of the first camera (no truth).
    let eye = run.model.world_from_cam[0].map(|c| crate::math::Point3::from(c.translation.vector));
    model_image(scene, renderer, world, &d.model, &[], eye).map(Some)
}

/// The mean of `model`'s surface points, world frame, m.
fn surface_centre(model: &crate::model::VoxelModel) -> crate::math::Point3 {
    let n = model.surface.len().max(1) as f64;
    let sum: crate::math::Vec3 = model.surface.iter().map(|v| v.position.coords).sum();
    crate::math::Point3::from(sum / n)
}

/// Draws `model`'s seen surface voxels ([`crate::model::VoxelModel::observed`]) orange,
/// the rest (the closure) smaller and grey, and its keep-out points (the visual hull's
/// parts the model lacks, [`crate::model::VoxelModel::keep_out`])
/// translucent violet; returns how many were drawn orange.
fn surface_voxels(
    ov: &mut crate::render::overlay::Overlay,
    model: &crate::model::VoxelModel,
) -> usize {
    let k = model.observed_count();
    let pos = |s: &[crate::model::SurfaceVoxel]| s.iter().map(|v| v.position).collect::<Vec<_>>();
    ov.voxels(
        &pos(&model.surface[..k]),
        model.voxel_m * 0.9,
        [1.0, 0.55, 0.1, 1.0],
    );
    ov.voxels(
        &pos(&model.surface[k..]),
        model.voxel_m * 0.6,
        [0.55, 0.55, 0.55, 1.0],
    );
    ov.voxels(&model.keep_out, model.voxel_m * 0.7, [0.6, 0.3, 0.9, 0.3]);
    k
}

/// The report's view of the observation: the planner's model (seen
/// surface orange, closure grey, keep-out points translucent violet), the
/// occupancy grid's unknown cells within 3 cm of it (translucent grey,
/// every other one) and each station's camera path as the robot's own
/// forward kinematics gives it (one colour per station, a dot every 8th
/// frame), from above and behind the first station. None without a model.
pub fn render_observation_image(
    scene: &Scene,
    renderer: &mut Renderer,
    world: &crate::render::WorldAssets,
    run: &ReconRun,
) -> Result<Option<image::RgbImage>, crate::render::RenderError> {
    use crate::math::{Point3, Vec3};
    let Some(d) = run.planner_model() else {
        return Ok(None);
    };
    let m = &d.model;
    let centre = surface_centre(m);
    let robot = &scene.robot.model;
    let paths: Vec<Vec<Point3>> = std::iter::once(&run.observation)
        .chain(run.stations.iter().map(|s| &s.station.observation))
        .map(|o| {
            o.captures
                .iter()
                .filter_map(|c| crate::perception::reconstruct::own_camera_pose(robot, c))
                .map(|w| Point3::from(w.translation.vector))
                .collect()
        })
        .collect();
    let b = scene.robot.base_start;
    let towards = Vec3::new(b.x - centre.x, b.y - centre.y, 0.0)
        .try_normalize(1e-9)
        .unwrap_or(-Vec3::x());
    let eye = centre + towards * 0.55 + Vec3::new(0.0, 0.0, 0.75);
    let view =
        crate::render::ViewCamera::look_at(eye, centre, Vec3::z(), scene.render.intrinsics, 0.02);
    let mut ov = crate::render::overlay::Overlay::new();
    surface_voxels(&mut ov, m);
    if let Some(sil) = &run.silhouettes {
        let o = &sil.occupancy;
        // Only the unknown cells within 3 cm of the model's box: the dome
        // above the object that no camera looked into says nothing of it.
        let (lo, hi) = m.surface.iter().fold(
            (Vec3::repeat(f64::MAX), Vec3::repeat(f64::MIN)),
            |(lo, hi), v| (lo.inf(&v.position.coords), hi.sup(&v.position.coords)),
        );
        let near = |p: &Point3| (0..3).all(|a| p[a] > lo[a] - 0.03 && p[a] < hi[a] + 0.03);
        let mut unknown = Vec::new();
        for z in 0..o.dims[2] as i32 {
            for y in 0..o.dims[1] as i32 {
                for x in 0..o.dims[0] as i32 {
                    let c = o.centre([x, y, z]);
                    if (x + y + z) % 2 == 0
                        && near(&c)
                        && o.state([x, y, z])
                            == Some(crate::perception::occupancy::CellState::Unknown)
                    {
                        unknown.push(c);
                    }
                }
            }
        }
        ov.voxels(&unknown, o.voxel_m * 0.8, [0.6, 0.6, 0.6, 0.25]);
    }
    let colours = [
        [0.1, 0.3, 1.0, 1.0],
        [0.1, 0.7, 0.2, 1.0],
        [0.8, 0.1, 0.6, 1.0],
        [0.9, 0.8, 0.1, 1.0],
    ];
    for (i, p) in paths.iter().enumerate() {
        let c = colours[i % colours.len()];
        let segs: Vec<(Point3, Point3)> = p.windows(2).map(|w| (w[0], w[1])).collect();
        ov.segments(&segs, c, 2.0);
        let dots: Vec<Point3> = p.iter().step_by(8).copied().collect();
        ov.points(&dots, c, 5.0);
    }
    let poses = crate::render::BodyPoses {
        links: Default::default(),
        objects: vec![crate::math::Iso3::translation(0.0, 0.0, -100.0); scene.objects.len()],
    };
    let f = renderer.render(world, &poses, &view, Some(&ov))?;
    Ok(Some(f.image.rgb))
}

/// Renders a voxel model with the object itself hidden: the seen surface
/// voxels ([`crate::model::VoxelModel::observed`]) orange with blue
/// normals, the rest (the closure of the unseen side) grey, the keep-out
/// points (the visual hull's parts the model lacks) translucent violet,
/// and each grasp's two finger planes (pad-sized rectangles, tcp frame) in
/// blue, the first one filled. The view looks at the model from `eye`
/// (default: from the robot's side, above), 0.8 times as far.
pub fn model_image(
    scene: &Scene,
    renderer: &mut Renderer,
    world: &crate::render::WorldAssets,
    model: &crate::model::VoxelModel,
    grasps: &[crate::planning::Grasp],
    eye: Option<crate::math::Point3>,
) -> Result<image::RgbImage, crate::render::RenderError> {
    use crate::math::{Iso3, Point3, Vec3};
    let m = model;
    let centre = surface_centre(m);
    let b = scene.robot.base_start;
    let eye0 = eye.unwrap_or_else(|| {
        let towards = Vec3::new(b.x - centre.x, b.y - centre.y, 0.0)
            .try_normalize(1e-9)
            .unwrap_or(-Vec3::x());
        centre + towards * 0.25 + Vec3::new(0.0, 0.0, 0.2)
    });
    let back = (eye0 - centre).normalize();
    let eye = centre + back * (0.8 * (eye0 - centre).norm()).max(0.12);
    let view =
        crate::render::ViewCamera::look_at(eye, centre, Vec3::z(), scene.render.intrinsics, 0.02);
    let mut ov = crate::render::overlay::Overlay::new();
    let k = surface_voxels(&mut ov, m);
    let segs: Vec<(Point3, Point3)> = m.surface[..k]
        .iter()
        .step_by(3)
        .map(|v| (v.position, v.position + v.normal * 0.008))
        .collect();
    ov.segments(&segs, [0.1, 0.3, 1.0, 1.0], 1.0);
    let g = scene.robot.model.gripper;
    for (i, gr) in grasps.iter().enumerate() {
        for side in [-1.0, 1.0] {
            let pad = gr.world_from_tcp
                * Iso3::translation(0.0, side * gr.width_m / 2.0, 0.0)
                * Iso3::rotation(Vec3::x() * std::f64::consts::FRAC_PI_2);
            ov.rectangle(
                &pad,
                [g.pad_width_m, g.pad_length_m],
                (i == 0).then_some([0.2, 0.4, 1.0, 0.45]),
                [0.1, 0.2, 0.9, 1.0],
                2.0,
            );
        }
    }
    let poses = crate::render::BodyPoses {
        links: Default::default(),
        objects: vec![Iso3::translation(0.0, 0.0, -100.0); scene.objects.len()],
    };
    let f = renderer.render(world, &poses, &view, Some(&ov))?;
    Ok(f.image.rgb)
}
