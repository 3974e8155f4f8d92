//! The sparse-reconstruction job on one scene (paper 3.3, end to end):
//! settle, localise with the laser, observe with the wrist camera, track,
//! reconstruct, and evaluate against the simulator's truth. The
//! perception side ([`crate::perception`]) sees only the sensors; the
//! truth enters in [`crate::eval::recon`] alone.

use std::path::Path;
use std::time::Instant;

use crate::eval::recon::{evaluate, ReconEval};
use crate::perception::klt::KltConfig;
use crate::perception::observe::{observe, Observation};
use crate::perception::reconstruct::{
    input_from_observation, reconstruct, track_observation, ReconStatus, ReconstructConfig,
    SparseModel, Tracked,
};
use crate::planning::motion::NoObserver;
use crate::planning::observe::ObservationConfig;
use crate::render::Renderer;
use crate::scene::Scene;
use crate::sim::SimWorld;

/// Settings of the job.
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
}

/// Everything the job produced.
pub struct ReconRun {
    /// Frames and the laser's answer.
    pub observation: Observation,
    /// The tracks.
    pub tracked: Tracked,
    /// The model.
    pub model: SparseModel,
    /// Against the truth.
    pub eval: ReconEval,
    /// Observation (simulation + rendering), s.
    pub observe_s: f64,
    /// Tracking + reconstruction, s.
    pub perception_s: f64,
}

/// Runs the job on a loaded scene with the given renderer. Errors name the
/// stage (localisation, observation); a reconstruction that fails returns
/// its status in the model instead.
pub fn run_reconstruction(
    scene: &Scene,
    renderer: &mut Renderer,
    opts: &ReconOptions,
) -> Result<ReconRun, String> {
    let t0 = Instant::now();
    let mut sim = SimWorld::new(scene).map_err(|e| e.to_string())?;
    crate::trial::settle(&mut sim, scene.physics.settle_s, &mut NoObserver)
        .map_err(|e| e.to_string())?;
    let world = renderer.load_scene(scene).map_err(|e| e.to_string())?;
    let observation = observe(
        scene,
        &mut sim,
        renderer,
        &world,
        &opts.observation,
        &mut NoObserver,
    )?;
    let observe_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let model_r = sim.model().clone();
    let half = if opts.window_half_px > 0.0 {
        opts.window_half_px
    } else {
        140.0
    };
    let tracked = track_observation(&observation, &model_r, &opts.klt, half);
    let model = match input_from_observation(&observation, &model_r, &tracked.tracker.tracks) {
        Some(input) => reconstruct(&input, &opts.reconstruct),
        None => return Err("observe: no frames captured".into()),
    };
    let perception_s = t1.elapsed().as_secs_f64();
    let obj = scene
        .objects
        .first()
        .ok_or("the scene has no target object")?;
    let eval = evaluate(
        &model,
        &observation.captures,
        &tracked.tracker.tracks,
        &tracked.stats,
        &obj.mesh,
        &sim.truth_object_pose(0),
    );
    Ok(ReconRun {
        observation,
        tracked,
        model,
        eval,
        observe_s,
        perception_s,
    })
}

impl ReconRun {
    /// The one-line JSON summary printed by `graspbed reconstruct`.
    pub fn summary(&self, scene: &str, wall_s: f64) -> serde_json::Value {
        let t = self.eval.trajectory;
        let reason = match &self.model.status {
            ReconStatus::Ok => None,
            ReconStatus::TooFewFeatures(r) | ReconStatus::Diverged(r) => Some(r.clone()),
        };
        let nan_null = |x: f64| if x.is_finite() { Some(x) } else { None };
        serde_json::json!({
            "scene": scene,
            "status": self.model.status.name(),
            "reason": reason,
            "frames": self.observation.captures.len(),
            "posed_frames": self.model.world_from_cam.iter().filter(|c| c.is_some()).count(),
            "points": self.model.points.len(),
            "ate_mm": t.map(|t| t.ate_mm),
            "ate_max_mm": t.map(|t| t.ate_max_mm),
            "registered_mm": t.map(|t| t.registered_mm),
            "scale_error_pct": t.map(|t| t.scale_error_pct),
            "rpe_trans_mm": t.map(|t| t.rpe_trans_mm),
            "rpe_rot_deg": t.map(|t| t.rpe_rot_deg),
            "points_rms_mm": nan_null(self.eval.points_rms_mm),
            "points_median_mm": nan_null(self.eval.points_median_mm),
            "reprojection_rms_px": nan_null(self.model.reprojection_rms_px),
            "track_error_median_px": nan_null(self.eval.tracks.median_px),
            "track_error_p95_px": nan_null(self.eval.tracks.p95_px),
            "tracks_lost_per_frame": self.eval.tracks.lost_per_frame,
            "features_per_frame": self.eval.tracks.features_per_frame,
            "scale": self.model.scale,
            "klt_ms_per_frame": self.tracked.klt_ms / self.observation.captures.len().max(1) as f64,
            "reconstruct_ms": self.model.report.total_ms,
            "init_ms": self.model.report.init_ms,
            "sequential_ms_per_frame": self.model.report.sequential_ms
                / self.model.report.sequential_frames.max(1) as f64,
            "global_ba_ms": self.model.report.global_ms,
            "observe_s": self.observe_s,
            "wall_s": wall_s,
        })
    }

    /// Writes points.ply, cameras.json and evaluation.json only.
    pub fn write_data(&self, dir: &Path, summary: &serde_json::Value) -> Result<(), String> {
        self.write_files(dir, summary, false)
    }

    /// Writes points.ply, cameras.json, evaluation.json and
    /// tracks_NNN.png (each frame with its tracks: green trails, red
    /// circles for points with a 3-D position, yellow for the rest, blue
    /// crosses where the model reprojects).
    pub fn write(&self, dir: &Path, summary: &serde_json::Value) -> Result<(), String> {
        self.write_files(dir, summary, true)
    }

    fn write_files(
        &self,
        dir: &Path,
        summary: &serde_json::Value,
        images: bool,
    ) -> Result<(), String> {
        let io = |p: &Path, e: &dyn std::fmt::Display| format!("writing {}: {e}", p.display());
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
                "evaluation": self.eval,
                "frame_stats": self.tracked.stats,
            }))
            .unwrap_or_default(),
        )
        .map_err(|e| io(&ej, &e))?;
        if !images {
            return Ok(());
        }
        use crate::render::overlay::draw2d;
        let by_track: std::collections::HashMap<
            usize,
            &crate::perception::reconstruct::SparsePoint,
        > = self.model.points.iter().map(|p| (p.track, p)).collect();
        for c in &self.observation.captures {
            let mut img = c.image.rgb.clone();
            let f = c.index;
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
                if let (Some(sp), Some(cam)) = (sp, self.model.world_from_cam[f]) {
                    if let Some(uv) = c.image.intrinsics.project(&(cam.inverse() * sp.position)) {
                        draw2d::cross(&mut img, uv, 2.0, [40, 90, 240]);
                    }
                }
            }
            let p = dir.join(format!("tracks_{f:03}.png"));
            img.save(&p).map_err(|e| io(&p, &e))?;
        }
        Ok(())
    }
}
